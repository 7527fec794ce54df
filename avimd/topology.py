"""Molecular topology: bonds, angles and proper dihedrals as int arrays, and the non-bonded
exclusions they imply (1-2 and 1-3 pairs excluded, 1-4 pairs scaled).

Sources: explicit index lists (with an :class:`ase.Atoms`), or an MDAnalysis Universe (PSF, LAMMPS
data, GROMACS TPR, PDB with CONECT records, or bonds guessed from distances). Angles and dihedrals
missing from the source are derived from the bond graph.
"""

from itertools import combinations

import numpy as np

from .errors import InputError


#: The ``atoms.info`` keys that carry a topology as index rows (avimd's builders set them).
INFO_ROWS = ("bonds", "angles", "dihedrals")
#: The ``atoms.info`` key saying how many atoms those rows were made for. ASE's ``repeat``
#: (``atoms * n``), ``+`` and slicing copy ``info`` unchanged, so rows that no longer describe
#: the atoms (a repeated water box bonded in its first copy only) are caught by the count.
INFO_N_ATOMS = "topology_n_atoms"


def record_in_info(atoms, **rows):
    """Store topology rows in ``atoms.info`` (keys of :data:`INFO_ROWS`) with the number of
    atoms they describe."""
    for key, value in rows.items():
        if key not in INFO_ROWS:
            raise ValueError(f"record_in_info: {key!r} is not one of {INFO_ROWS}")
        atoms.info[key] = np.asarray(value, dtype=np.int64)
    atoms.info[INFO_N_ATOMS] = len(atoms)


def check_info(atoms, where):
    """Refuse ``atoms.info``'s topology when it was made for another number of atoms."""
    made_for = atoms.info.get(INFO_N_ATOMS)
    if made_for is not None and int(made_for) != len(atoms):
        keys = "/".join(f"info[{k!r}]" for k in INFO_ROWS if k in atoms.info) or "info"
        raise InputError(f"{where}: the atoms' topology ({keys}) was made for {int(made_for)} "
                         f"atoms, but there are {len(atoms)}: ASE's repeat, + and slicing copy "
                         "atoms.info unchanged. avimd.build.repeated(atoms, (nx, ny, nz)) "
                         "repeats the bonds, angles and molecule tags with the atoms; for a "
                         "slice or a sum, store the rows that describe it with "
                         "avimd.topology.record_in_info(atoms, bonds=..., angles=..., "
                         "dihedrals=...)")


def _rows(a, width, what):
    a = np.asarray(a if a is not None else np.zeros((0, width)), dtype=np.int64)
    if a.size == 0:
        return np.zeros((0, width), np.int64)
    if a.ndim != 2 or a.shape[1] != width:
        raise InputError(f"topology: {what} must have shape (m, {width}), got {a.shape}")
    return a


class Topology:
    """Bonds (m, 2), angles (m, 3) with the vertex in the middle, and dihedrals (m, 4).

    Examples
    --------
    >>> top = Topology.from_bonds([(0, 1), (1, 2), (2, 3)], n_atoms=4)
    >>> top.angles.tolist(), top.dihedrals.tolist()
    ([[0, 1, 2], [1, 2, 3]], [[0, 1, 2, 3]])
    """

    def __init__(self, n_atoms, bonds=None, angles=None, dihedrals=None):
        self.n_atoms = int(n_atoms)
        self.bonds = _rows(bonds, 2, "bonds")
        self.angles = _rows(angles, 3, "angles")
        self.dihedrals = _rows(dihedrals, 4, "dihedrals")
        for what, arr in (("bond", self.bonds), ("angle", self.angles),
                          ("dihedral", self.dihedrals)):
            bad = np.flatnonzero((arr < 0) | (arr >= self.n_atoms))
            if bad.size:
                m = bad[0] // arr.shape[1]
                raise InputError(f"topology: {what} {m} {tuple(arr[m].tolist())} has an atom "
                                 f"index out of range for {self.n_atoms} atoms")

    # ------------------------------------------------------------ constructors
    @classmethod
    def from_bonds(cls, bonds, n_atoms, angles=None, dihedrals=None):
        """A topology from bonds, deriving angles and dihedrals that are not given."""
        top = cls(n_atoms, bonds)
        neighbours = top.neighbours()
        if angles is None:
            angles = [(i, j, k) for j in range(n_atoms)
                      for i, k in combinations(sorted(neighbours[j]), 2)]
        if dihedrals is None:
            dihedrals = []
            for j, k in top.bonds:
                for i in sorted(neighbours[j] - {k}):
                    for l in sorted(neighbours[k] - {j}):  # noqa: E741
                        if i != l:
                            dihedrals.append((i, j, k, l))
        return cls(n_atoms, top.bonds, angles, dihedrals)

    @classmethod
    def from_atoms(cls, atoms, bonds=None, angles=None, dihedrals=None):
        """From explicit index lists, or those carried in ``atoms.info`` (``bonds``, ``angles``,
        ``dihedrals``, as :func:`avimd.build.water_box` leaves them: refused when they were made
        for another number of atoms, :func:`check_info`)."""
        info = atoms.info
        if bonds is None or angles is None or dihedrals is None:
            check_info(atoms, "topology")
        bonds = info.get("bonds") if bonds is None else bonds
        if bonds is None:
            raise InputError("topology: no bonds given and none in atoms.info['bonds']")
        return cls.from_bonds(bonds, len(atoms),
                              info.get("angles") if angles is None else angles,
                              info.get("dihedrals") if dihedrals is None else dihedrals)

    @classmethod
    def from_universe(cls, universe, guess_bonds=False):
        """From an MDAnalysis Universe; ``guess_bonds`` guesses bonds from distances first."""
        atoms = universe.atoms
        if guess_bonds:
            atoms.guess_bonds()
        if not hasattr(universe, "bonds") or len(universe.bonds) == 0:
            raise InputError("topology: the Universe has no bonds (use a file with bond records, "
                             "or guess_bonds=True)")

        def indices(name):
            group = getattr(universe, name, None) if hasattr(universe, name) else None
            return group.indices if group is not None and len(group) else None

        return cls.from_bonds(universe.bonds.indices, len(atoms), indices("angles"),
                              indices("dihedrals"))

    # ------------------------------------------------------------ derived data
    def neighbours(self):
        """List of bonded-neighbour sets, one per atom."""
        out = [set() for _ in range(self.n_atoms)]
        for i, j in self.bonds:
            out[i].add(int(j))
            out[j].add(int(i))
        return out

    def pairs(self, separation):
        """Sorted unique (i < j) pairs separated by exactly ``separation`` bonds (1, 2 or 3),
        through the shortest path in the bond graph."""
        neighbours = self.neighbours()
        found = set()
        for start in range(self.n_atoms):
            frontier, seen = {start}, {start}
            for _ in range(separation):
                frontier = {n for a in frontier for n in neighbours[a]} - seen
                seen |= frontier
            found |= {(start, j) for j in frontier if j > start}
        return np.array(sorted(found), dtype=np.int64).reshape(-1, 2)

    def exclusions(self, exclude_12=True, exclude_13=True, exclude_14=False):
        """Pairs that get no non-bonded interaction."""
        parts = [self.pairs(s) for s, on in ((1, exclude_12), (2, exclude_13), (3, exclude_14))
                 if on]
        return np.concatenate(parts) if parts else np.zeros((0, 2), np.int64)

    def pairs14(self):
        """1-4 pairs (three bonds apart, not closer through another path) for scaled terms."""
        return self.pairs(3)
