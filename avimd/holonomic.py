"""Holonomic constraints as users give them: :class:`BondConstraints`, :class:`RigidBodies`
and :class:`LinearConstraints` (``Simulation(atoms, subsystems, constraints=[...])``), ASE's
``FixBondLengths``, ``FixedPlane``, ``FixedLine`` and ``FixCartesian`` mapped onto them, and
their compiled form (:class:`avimd.clusters.Clusters`) with the degrees of freedom they
remove.
"""

import numpy as np

from . import clusters as cm
from .constraints import shake
from .errors import InputError
from .rigid import matrix_quaternion, principal_frame, quaternion_matrix
from .system import inverse_masses, minimum_images

#: Relative size of a principal moment under which a rigid body counts as linear (that axis
#: carries no rotation, and the body has 5 degrees of freedom).
LINEAR_MOMENT = 1e-10

ROTATIONS = {"no_squish": cm.NO_SQUISH, "moser-veselov": cm.MOSER_VESELOV}


def _index_array(values, n_atoms, what, shape_last=None):
    try:
        a = np.asarray(values)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be an array of atom indices") from None
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise InputError(f"{what} must hold integer atom indices, got dtype {a.dtype}")
    a = a.astype(np.int64).reshape(-1, shape_last) if shape_last else a.astype(np.int64)
    if n_atoms is not None:
        bad = np.flatnonzero((a.ravel() < 0) | (a.ravel() >= n_atoms))
        if bad.size:
            raise InputError(f"{what}: atom index {int(a.ravel()[bad[0]])} is out of range for "
                             f"{n_atoms} atoms")
    return a


class BondConstraints:
    """Fixed distances |x_i - x_j| = d_ij, held by RATTLE (SHAKE on the positions at every
    drift, the tangent projection of the velocities after every kick); the atoms joined by
    constraints drift as one cluster (:mod:`avimd.clusters`).

    Parameters
    ----------
    pairs : (m, 2) array_like of int
        The constrained atom pairs.
    lengths : (m,) array_like of float, optional
        Their lengths [Å]; default: the distances in the atoms given to the simulation.
    tol : float
        Relative tolerance of SHAKE (| |r|^2 / d^2 - 1 | / 2) and of RATTLE's velocity
        projection.
    settle : bool
        Clusters that are rigid three-site water (an apex bonded to two atoms of equal mass at
        equal distances, those two also constrained) drift by SETTLE, SHAKE's closed form.
    """

    def __init__(self, pairs, lengths=None, tol=1e-10, settle=True):
        self.pairs = _index_array(pairs, None, "BondConstraints: pairs", 2)
        if self.pairs.shape[0] == 0:
            raise InputError("BondConstraints: no pairs given")
        same = np.flatnonzero(self.pairs[:, 0] == self.pairs[:, 1])
        if same.size:
            raise InputError(f"BondConstraints: pair {int(same[0])} constrains atom "
                             f"{int(self.pairs[same[0], 0])} to itself")
        key = np.sort(self.pairs, axis=1)
        _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
        if (counts > 1).any():
            dup = key[first[np.argmax(counts > 1)]]
            raise InputError(f"BondConstraints: the pair ({int(dup[0])}, {int(dup[1])}) is given "
                             "twice")
        if lengths is not None:
            d = np.asarray(lengths, dtype=np.float64).ravel()
            if d.shape != (self.pairs.shape[0],):
                raise InputError(f"BondConstraints: {d.size} lengths for "
                                 f"{self.pairs.shape[0]} pairs")
            bad = np.flatnonzero(~np.isfinite(d) | (d <= 0.0))
            if bad.size:
                i, j = (int(a) for a in self.pairs[bad[0]])
                raise InputError(f"BondConstraints: length {float(d[bad[0]])!r} of pair "
                                 f"({i}, {j}) must be finite and > 0 [Å]")
            self.lengths = d
        else:
            self.lengths = None
        if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) or \
                not 0.0 < float(tol) < 1e-2:
            raise InputError(f"BondConstraints: tol must be a number in (0, 0.01), got {tol!r}")
        self.tol = float(tol)
        self.settle = bool(settle)

    def __repr__(self):
        return f"BondConstraints({len(self.pairs)} pairs, tol={self.tol:g})"

    def to_dict(self):
        """The constraints as JSON-able data (checkpoints)."""
        return {"type": "BondConstraints", "pairs": self.pairs.tolist(),
                "lengths": None if self.lengths is None else self.lengths.tolist(),
                "tol": self.tol, "settle": self.settle}


class RigidBodies:
    """Groups of atoms that move as rigid bodies: each keeps its centre of mass, orientation
    and angular momentum; kicks on its atoms become force and torque kicks, and between events
    it follows the free rigid-body flow (:mod:`avimd.rigid`) on its own clock.

    Parameters
    ----------
    groups : sequence of sequences of int
        The atoms of each body (two or more each; a body's shape is the one in the atoms given
        to the simulation).
    rotation : {"no_squish", "moser-veselov"}
        The free flight: NO_SQUISH (Miller et al. 2002, explicit, as LAMMPS's fix rigid/nve) or
        the Moser-Veselov discrete rigid body (implicit, exact energy of the free flight).
    name : str, optional
        A label for messages.
    """

    def __init__(self, groups, rotation="no_squish", name=None):
        if rotation not in ROTATIONS:
            raise InputError(f"RigidBodies: rotation must be one of {sorted(ROTATIONS)}, got "
                             f"{rotation!r}")
        try:
            groups = [np.asarray(g) for g in groups]
        except TypeError:
            raise InputError("RigidBodies: groups must be a sequence of atom index lists") \
                from None
        if not groups:
            raise InputError("RigidBodies: no groups given")
        self.groups = []
        for i, g in enumerate(groups):
            g = _index_array(g, None, f"RigidBodies: group {i}").ravel()
            if g.size < 2:
                raise InputError(f"RigidBodies: group {i} has {g.size} atom(s); a rigid body "
                                 "needs two or more")
            if np.unique(g).size != g.size:
                raise InputError(f"RigidBodies: group {i} lists an atom twice")
            self.groups.append(g)
        self.rotation = rotation
        self.name = name

    def __repr__(self):
        return f"RigidBodies({len(self.groups)} bodies, rotation={self.rotation!r})"

    def to_dict(self):
        """The bodies as JSON-able data (checkpoints)."""
        return {"type": "RigidBodies", "groups": [g.tolist() for g in self.groups],
                "rotation": self.rotation, "name": self.name}


class LinearConstraints:
    """Atoms confined to a plane or a line through where they are, or with some Cartesian
    components held: each may not move along its forbidden directions (ASE's ``FixedPlane``,
    ``FixedLine`` and ``FixCartesian`` are mapped onto this). Between events a confined atom
    drifts on its straight line less any displacement along them; after every kick or
    velocity update its velocity loses its components along them (the exact multiplier of a
    linear constraint, as ASE's integrators apply it). A wall's reaction: the momenta are not
    conserved.

    Parameters
    ----------
    atoms : (m,) array_like of int
        The confined atoms; an atom may be listed more than once (two directions: a line).
    directions : (m, 3) array_like of float
        For each entry its forbidden direction (any length > 0); an atom's directions are made
        orthonormal, and must leave it a line or a plane to move in (three: use FixAtoms).
    name : str, optional
        A label for messages ("FixedPlane" when mapped from ASE).
    """

    def __init__(self, atoms, directions, name=None):
        self.atoms = _index_array(atoms, None, "LinearConstraints: atoms").ravel()
        try:
            d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        except (TypeError, ValueError):
            raise InputError("LinearConstraints: directions must be an (m, 3) array of "
                             "numbers") from None
        if len(d) != len(self.atoms) or len(d) == 0:
            raise InputError(f"LinearConstraints: {len(d)} directions for {len(self.atoms)} "
                             "atoms (one each, at least one)")
        norm = np.linalg.norm(d, axis=1)
        bad = np.flatnonzero(~np.isfinite(norm) | ~(norm > 0.0))
        if bad.size:
            raise InputError(f"LinearConstraints: direction {d[bad[0]].tolist()} of atom "
                             f"{int(self.atoms[bad[0]])} must be finite and nonzero")
        self.directions = d
        self.name = name
        self.normals = {}  # atom: (k, 3) orthonormal forbidden directions
        for a in np.unique(self.atoms):
            rows = d[self.atoms == a]
            q, r = np.linalg.qr(rows.T)
            rank = int((np.abs(np.diag(r)) > 1e-12 * np.abs(r).max()).sum())
            if rank >= 3:
                raise InputError(f"{self.label}: atom {int(a)} may not move along three "
                                 "independent directions; hold it with FixAtoms")
            self.normals[int(a)] = np.ascontiguousarray(q[:, :rank].T)

    @property
    def label(self):
        return self.name or "LinearConstraints"

    def __repr__(self):
        return f"LinearConstraints({len(self.normals)} atoms, name={self.name!r})"

    @classmethod
    def from_ase(cls, constraint, cell=None):
        """The confinement of ASE's ``FixCartesian`` (its mask's axes held; atoms with all
        three held are left out, FixAtoms holds them: :func:`from_ase`), ``FixScaled`` (its
        mask's scaled coordinates held in ``cell``, :func:`fix_scaled_directions`; likewise),
        ``FixedPlane`` (its normal) or ``FixedLine`` (the two directions across its line);
        None when it confines no atom."""
        name = type(constraint).__name__
        index = np.asarray(constraint.index, dtype=np.int64).ravel()
        if name in ("FixCartesian", "FixScaled"):
            mask = np.broadcast_to(np.asarray(constraint.mask, dtype=bool), (len(index), 3))
            atoms, dirs = [], []
            for a, m in zip(index, mask):
                if m.all() or not m.any():
                    continue  # held whole: FixAtoms (from_ase); or not held at all
                held = np.eye(3)[m] if name == "FixCartesian" else \
                    fix_scaled_directions(cell, m, a)
                atoms += [a] * len(held)
                dirs += list(held)
            if not atoms:
                return None
            return cls(atoms, dirs, name=name)
        direction = np.asarray(constraint.dir, dtype=np.float64).ravel()
        if direction.shape != (3,) or not np.isfinite(direction).all() or \
                not np.abs(direction).max() > 0.0:
            raise InputError(f"{name}: direction {direction.tolist()} of atom {int(index[0])} "
                             "must be finite and nonzero (three numbers)")
        if name == "FixedPlane":
            return cls(index, np.tile(direction, (len(index), 1)), name=name)
        across = np.linalg.svd(direction.reshape(1, 3))[2][1:]  # the two normal to the line
        return cls(np.repeat(index, 2), np.tile(across, (len(index), 1)), name=name)

    def to_dict(self):
        """The constraints as JSON-able data (checkpoints)."""
        return {"type": "LinearConstraints", "atoms": self.atoms.tolist(),
                "directions": self.directions.tolist(), "name": self.name}


def fix_scaled_directions(cell, mask, atom):
    """The directions ASE's ``FixScaled`` forbids atom ``atom`` to move along: the reciprocal
    vectors of the cell axes its ``mask`` holds (a held scaled coordinate s_i = x . b_i with
    b_i the i-th column of the inverse cell). ASE moves such an atom along the cell vectors
    (it keeps s_i of the new positions and rebuilds them from the cell), which is a
    constraint's orthogonal projection only when the held cell vectors are perpendicular to
    the free ones; a cell where they are not is refused by name, as is one of no volume."""
    c = np.asarray(cell, dtype=np.float64).reshape(3, 3)
    lengths = np.linalg.norm(c, axis=1)
    where = f"FixScaled of atom {int(atom)} (mask {np.asarray(mask, bool).tolist()})"
    volume = abs(np.linalg.det(c))
    if not (lengths > 0.0).all() or not volume > 1e-9 * np.prod(lengths):
        raise InputError(f"{where}: holds scaled coordinates, which need a cell of three "
                         f"independent vectors; the cell {c.tolist()} has none")
    m = np.asarray(mask, dtype=bool)
    for i in np.flatnonzero(m):
        for j in np.flatnonzero(~m):
            cos = abs(c[i] @ c[j]) / (lengths[i] * lengths[j])
            if cos > 1e-10:
                angle = np.degrees(np.arccos(min(cos, 1.0)))
                raise InputError(
                    f"{where}: the held cell vector {'abc'[i]} is not perpendicular to the "
                    f"free one {'abc'[j]} ({90.0 - angle:.6g} degrees off), so ASE moves "
                    "the atom along the cell vectors, which no constraint force does; hold "
                    "Cartesian components instead (FixCartesian, FixedPlane, FixedLine) or "
                    "all three (FixAtoms)")
    return np.linalg.inv(c)[:, m].T


def from_dict(d):
    """:class:`BondConstraints`, :class:`RigidBodies` or :class:`LinearConstraints` from
    ``to_dict`` data (validated as a user's input is)."""
    if not isinstance(d, dict) or d.get("type") not in ("BondConstraints", "RigidBodies",
                                                        "LinearConstraints"):
        raise InputError(f"not a stored constraint: {str(d)[:80]!r}")
    try:
        if d["type"] == "BondConstraints":
            return BondConstraints(d["pairs"], lengths=d["lengths"], tol=d["tol"],
                                   settle=d["settle"])
        if d["type"] == "LinearConstraints":
            return LinearConstraints(d["atoms"], d["directions"], name=d["name"])
        return RigidBodies(d["groups"], rotation=d["rotation"], name=d["name"])
    except KeyError as err:
        raise InputError(f"stored {d['type']} has no {err.args[0]!r}") from None


def from_ase(atoms):
    """(fixed (n,) bool, [BondConstraints, LinearConstraints], fix_com) from the ASE
    constraints ``atoms`` carry: ``FixAtoms``, ``FixBondLengths`` (and ``FixBondLength``),
    ``FixCartesian``, ``FixScaled`` (VASP's selective dynamics, as ``ase.io.read`` gives it),
    ``FixedPlane``, ``FixedLine`` and ``FixCom`` (True: the caller keeps the
    centre of mass, :meth:`avimd.Simulation._setup`); any other is refused."""
    from ase.constraints import FixAtoms, FixBondLengths, FixCartesian, FixCom, FixedLine, \
        FixedPlane, FixScaled

    fixed = np.zeros(len(atoms), bool)
    out = []
    fix_com = False
    for c in atoms.constraints:
        if isinstance(c, FixAtoms):
            fixed[c.get_indices()] = True
        elif isinstance(c, FixCom):
            fix_com = True
        elif isinstance(c, (FixCartesian, FixScaled, FixedPlane, FixedLine)):
            if isinstance(c, (FixCartesian, FixScaled)):  # all three held: FixAtoms
                mask = np.broadcast_to(np.asarray(c.mask, dtype=bool), (len(c.index), 3))
                fixed[np.asarray(c.index)[mask.all(axis=1)]] = True
            confined = LinearConstraints.from_ase(c, atoms.cell.array)
            if confined is not None:  # (a FixCartesian of no partial mask confines nothing)
                out.append(confined)
        elif isinstance(c, FixBondLengths):
            lengths = None if c.bondlengths is None else np.asarray(c.bondlengths, float)
            tol = float(getattr(c, "tolerance", 1e-13))
            out.append(BondConstraints(np.asarray(c.pairs), lengths=lengths,
                                       tol=min(max(tol, 1e-14), 1e-3)))
        elif type(c).__name__ == "Hookean":
            raise InputError(
                f"atoms carry ASE's Hookean ({hookean_potential(c)[0]}): a Simulation takes "
                "it as a subsystem of its own, Subsystem(FlatBottomBond(...), "
                "PositionRestraint(..., r0=rt) or PlaneWall(...), dt) (potentials; avimd.AVI "
                "maps it itself), or "
                "remove it (del atoms.constraints)")
        else:
            raise InputError(f"atoms carry the ASE constraint {type(c).__name__}, which avimd "
                             "cannot honour (FixAtoms, FixBondLengths, FixCartesian, "
                             "FixScaled, FixedPlane, FixedLine and FixCom are mapped onto its own, "
                             "Hookean runs as a subsystem in avimd.AVI; for "
                             "rigid molecules pass avimd.RigidBodies or "
                             "avimd.BondConstraints as Simulation(constraints=...)); remove it "
                             "(del atoms.constraints) or constrain otherwise")
    return fixed, out, fix_com


def hookean_potential(c):
    """``(description, potential)`` of ASE's ``Hookean`` restraint ``c``: between two atoms a
    :class:`potentials.FlatBottomBond`, to a point a flat-bottomed
    :class:`potentials.PositionRestraint` (both slack up to its threshold rt, 1/2 k (r -
    rt)^2 beyond, ASE's energy and forces), to a plane a :class:`potentials.PlaneWall`
    (1/2 k d^2 on the side the plane's normal points to)."""
    from potentials import FlatBottomBond, PlaneWall, PositionRestraint

    kind = getattr(c, "_type", None)
    k, rt = float(c.spring), c.threshold
    if kind == "two atoms":
        i, j = (int(a) for a in c.indices)
        return (f"atoms {i} and {j}, k = {k:g} eV/Å², rt = {rt:g} Å",
                FlatBottomBond([(i, j)], k=k, r0=float(rt)))
    if kind == "point":
        a, (x0, y0, z0) = int(c.index), (float(v) for v in c.origin)
        return (f"atom {a} to the point ({x0:g}, {y0:g}, {z0:g}) Å, k = {k:g} eV/Å², rt = "
                f"{rt:g} Å", PositionRestraint([a], k=k, x0=x0, y0=y0, z0=z0, r0=float(rt)))
    if kind == "plane":
        a, (nx, ny, nz, d) = int(c.index), (float(v) for v in c.plane)
        return (f"atom {a} below the plane {nx:g} x + {ny:g} y + {nz:g} z + {d:g} = 0, k = "
                f"{k:g} eV/Å²", PlaneWall([a], k=k, nx=nx, ny=ny, nz=nz, c=d))
    raise InputError(f"atoms carry an ASE Hookean of unknown kind {kind!r}; remove it (del "
                     "atoms.constraints)")


def bond_components(pairs, n_atoms):
    """Connected components of the constraint graph: (atoms, pair indices) each, atoms in
    increasing order."""
    parent = np.arange(n_atoms)

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in pairs:
        ri, rj = root(i), root(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([root(a) for a in range(n_atoms)])
    groups = {}
    for c, (i, _) in enumerate(pairs):
        groups.setdefault(roots[i], []).append(c)
    out = []
    for r, cons in sorted(groups.items()):
        atoms = np.flatnonzero(roots == r)
        out.append((atoms, np.asarray(cons)))
    return out


def _water_order(atoms, local_pairs, lengths, masses):
    """For a three-atom, three-constraint cluster that SETTLE can take: the order (apex, b, c)
    of its atoms (indices into ``atoms``), else None."""
    if len(atoms) != 3 or len(local_pairs) != 3:
        return None
    d = {frozenset((int(i), int(j))): length for (i, j), length in zip(local_pairs, lengths)}
    for apex in range(3):
        b, c = [i for i in range(3) if i != apex]
        d_ab, d_ac = d[frozenset((apex, b))], d[frozenset((apex, c))]
        if abs(d_ab - d_ac) <= 1e-12 * d_ab and masses[b] == masses[c]:
            return apex, b, c
    return None


def _rank(x, pairs, free):
    """Rank of the constraint Jacobian over the free atoms (the degrees of freedom removed)."""
    n = x.shape[0]
    g = np.zeros((len(pairs), 3 * n))
    for c, (i, j) in enumerate(pairs):
        r = x[i] - x[j]
        g[c, 3 * i:3 * i + 3] = r
        g[c, 3 * j:3 * j + 3] = -r
    cols = np.repeat(free, 3)
    return int(np.linalg.matrix_rank(g[:, cols])) if cols.any() else 0


def _images(x, box):
    """Positions of one molecule made whole: each atom at its minimum image from the first."""
    x = np.array(x, dtype=np.float64)
    return x[0] + minimum_images(x - x[0], box)


def build(constraints, x, v, masses, fixed, box, particles):
    """Validate ``constraints`` against the system and compile them.

    Puts ``x`` on the constraints and ``v`` on their tangent space, in place (the start of the
    run). Returns ``(Clusters, removed degrees of freedom, labels, resolved)`` with
    ``labels[c]`` a description of cluster c for messages and ``resolved`` the constraints
    with every length made explicit (what a checkpoint stores)."""
    n = len(x)
    owner = np.full(n, -1, np.int64)  # cluster of each atom
    kinds, atom_lists, pair_lists, length_lists, tols, bodies = [], [], [], [], [], []
    normal_lists = []  # per cluster: (its constraint rows, 3) forbidden directions (LINEAR)
    labels, removed, resolved = [], 0, []
    body_rows = []  # (com, vcom, quat, ang, inertia, mass)
    local_rows = []

    def claim(atoms, label):
        taken = atoms[owner[atoms] >= 0]
        if taken.size:
            raise InputError(f"{label}: atom {int(taken[0])} is already in "
                             f"{labels[owner[taken[0]]]};"
                             " an atom can be in one cluster of constraints or one rigid body")
        owner[atoms] = len(kinds)

    for spec in constraints:
        if isinstance(spec, BondConstraints):
            pairs = spec.pairs
            bad = np.flatnonzero((pairs.ravel() < 0) | (pairs.ravel() >= n))
            if bad.size:
                raise InputError(f"{spec!r}: atom index {int(pairs.ravel()[bad[0]])} is out of "
                                 f"range for {n} atoms")
            lengths = spec.lengths if spec.lengths is not None else np.linalg.norm(
                minimum_images(x[pairs[:, 0]] - x[pairs[:, 1]], box), axis=1)
            resolved.append(BondConstraints(pairs, lengths, spec.tol, spec.settle))
            both = np.flatnonzero(fixed[pairs[:, 0]] & fixed[pairs[:, 1]])
            if both.size:
                raise InputError(f"{spec!r}: pair {tuple(int(a) for a in pairs[both[0]])} joins "
                                 "two atoms "
                                 "frozen by FixAtoms")
            for atoms, cons in bond_components(pairs, n):
                label = (f"the bond constraints on atoms {[int(a) for a in atoms[:6]]}"
                         f"{' ...' if len(atoms) > 6 else ''}")
                claim(atoms, label)
                where = {a: i for i, a in enumerate(atoms)}
                local = np.array([[where[i], where[j]] for i, j in pairs[cons]], np.int64)
                d = lengths[cons]
                kind = cm.RATTLE
                order = _water_order(atoms, local, d, masses[atoms]) if spec.settle and \
                    not fixed[atoms].any() else None
                if order is not None:
                    atoms = atoms[list(order)]
                    inv = {old: new for new, old in enumerate(order)}
                    dist = {frozenset((inv[i], inv[j])): length for (i, j), length in
                            zip(local, d)}
                    local = np.array([[0, 1], [0, 2], [1, 2]], np.int64)
                    d = np.array([dist[frozenset((0, 1))], dist[frozenset((0, 2))],
                                  dist[frozenset((1, 2))]])
                    kind = cm.SETTLE
                kinds.append(kind)
                atom_lists.append(atoms)
                pair_lists.append(local)
                length_lists.append(d)
                normal_lists.append(np.zeros((len(local), 3)))
                tols.append(spec.tol)
                bodies.append(-1)
                labels.append(label)
                local_rows.append(np.zeros((len(atoms), 3)))
                rank = _rank(_images(x[atoms], box), local, ~fixed[atoms])
                if rank < len(local):
                    raise InputError(f"{label}: its {len(local)} constraints are not "
                                     f"independent (they fix only {rank} distances: a "
                                     "redundant or collinear set); drop the redundant ones or "
                                     "make the molecule an avimd.RigidBodies")
                removed += rank
        elif isinstance(spec, RigidBodies):
            resolved.append(spec)
            for g, atoms in enumerate(spec.groups):
                label = (f"rigid body {g}{f' of {spec.name}' if spec.name else ''} (atoms "
                         f"{[int(a) for a in atoms[:6]]}{' ...' if len(atoms) > 6 else ''})")
                bad = atoms[(atoms < 0) | (atoms >= n)]
                if bad.size:
                    raise InputError(f"{label}: atom index {int(bad[0])} is out of range for {n} "
                                     "atoms")
                if fixed[atoms].any():
                    raise InputError(f"{label}: atom {int(atoms[fixed[atoms]][0])} is frozen by "
                                     "FixAtoms; a rigid body cannot hold a frozen atom")
                claim(atoms, label)
                whole = _images(x[atoms], box)
                com, moments, axes, body = principal_frame(whole, masses[atoms])
                if moments[2] <= 0.0:
                    raise InputError(f"{label}: its atoms all sit at one point")
                linear = moments[0] <= LINEAR_MOMENT * moments[2]
                if linear:
                    moments[0] = 0.0
                    body[:, 1:] = 0.0
                quat = matrix_quaternion(axes)
                kinds.append(ROTATIONS[spec.rotation])
                atom_lists.append(atoms)
                pair_lists.append(np.zeros((0, 2), np.int64))
                length_lists.append(np.zeros(0))
                normal_lists.append(np.zeros((0, 3)))
                tols.append(0.0)
                bodies.append(len(body_rows))
                body_rows.append((com, np.zeros(3), quat, np.zeros(3), moments,
                                  masses[atoms].sum()))
                local_rows.append(body)
                labels.append(label)
                removed += 3 * len(atoms) - (5 if linear else 6)
        elif isinstance(spec, LinearConstraints):
            resolved.append(spec)
            for a, normals in sorted(spec.normals.items()):
                if not 0 <= a < n:
                    raise InputError(f"{spec.label}: atom index {a} is out of range for {n} "
                                     "atoms")
                if fixed[a]:
                    continue  # FixAtoms holds it already
                label = f"{spec.label} on atom {a}"
                claim(np.array([a]), label)
                kinds.append(cm.LINEAR)
                atom_lists.append(np.array([a], np.int64))
                pair_lists.append(np.zeros((len(normals), 2), np.int64))
                length_lists.append(np.zeros(len(normals)))
                normal_lists.append(normals)
                tols.append(0.0)
                bodies.append(-1)
                labels.append(label)
                local_rows.append(np.zeros((1, 3)))
                removed += len(normals)
        else:
            raise InputError(f"constraints: expected avimd.BondConstraints, "
                             f"avimd.RigidBodies or avimd.LinearConstraints, got "
                             f"{type(spec).__name__}")
    nc = len(kinds)
    if nc == 0:  # (every confined atom also held by FixAtoms)
        return cm.no_clusters(len(particles)), removed, labels, resolved
    sub_lists = [np.unique(owner[p][owner[p] >= 0]) for p in particles]
    atom_ptr = np.zeros(nc + 1, np.int64)
    np.cumsum([len(a) for a in atom_lists], out=atom_ptr[1:])
    con_ptr = np.zeros(nc + 1, np.int64)
    np.cumsum([len(p) for p in pair_lists], out=con_ptr[1:])
    sub_ptr = np.zeros(len(particles) + 1, np.int64)
    np.cumsum([len(s) for s in sub_lists], out=sub_ptr[1:])
    nmax = max([len(a) for a in atom_lists] + [1])
    rows = list(zip(*body_rows)) if body_rows else [[]] * 6

    def stack(i, shape):
        return np.ascontiguousarray(np.array(rows[i], np.float64).reshape(shape))

    nb = len(body_rows)
    cl = cm.Clusters(
        kind=np.array(kinds, np.int64), atom_ptr=atom_ptr,
        atoms=np.concatenate(atom_lists).astype(np.int64),
        con_ptr=con_ptr, pairs=np.ascontiguousarray(np.concatenate(pair_lists), np.int64),
        lengths=np.concatenate(length_lists).astype(np.float64), tol=np.array(tols),
        body=np.array(bodies, np.int64), com=stack(0, (nb, 3)), vcom=stack(1, (nb, 3)),
        quat=stack(2, (nb, 4)), ang=stack(3, (nb, 3)), inertia=stack(4, (nb, 3)),
        mass=stack(5, (nb,)), local=np.ascontiguousarray(np.concatenate(local_rows)),
        sub_ptr=sub_ptr,
        sub=np.concatenate(sub_lists).astype(np.int64) if sub_lists else np.zeros(0, np.int64),
        xs=np.zeros((nmax, 3)), rs=np.zeros((nmax, 3)), vs=np.zeros((nmax, 3)),
        ms=np.zeros(nmax), normals=np.ascontiguousarray(
            np.concatenate(normal_lists) if normal_lists else np.zeros((0, 3))))
    cm.arm(cl.kind)  # the costly code of only the kinds at hand (avimd.clusters)
    inv_m = inverse_masses(masses, fixed)
    status = place(cl, x, v, inv_m, box)
    if status >= 0:
        raise InputError(f"{labels[status]}: the starting positions cannot be put on the "
                         "constraints (SHAKE did not converge: lengths far from the geometry?)")
    return cl, removed, labels, resolved


def place(cl, x, v, inv_m, box):
    """Put every cluster of ``cl`` on its constraints, in place: bond clusters' positions by
    SHAKE from themselves, rigid bodies' atoms at X + Q b (their centre, orientation and
    shape from their stored state); then project the velocities (and set the bodies'
    momenta). Returns -1, or the first cluster that failed."""
    for c in range(cl.kind.size):
        atoms = cl.atoms[cl.atom_ptr[c]:cl.atom_ptr[c + 1]]
        if cl.body[c] >= 0:
            b = cl.body[c]
            x[atoms] = cl.com[b] + cl.local[cl.atom_ptr[c]:cl.atom_ptr[c + 1]] @ \
                quaternion_matrix(cl.quat[b]).T
            continue
        if cl.kind[c] == cm.LINEAR:  # a confinement through where the atom is
            continue
        p0, p1 = cl.con_ptr[c], cl.con_ptr[c + 1]
        xs = x[atoms].copy()
        scratch = np.zeros_like(xs)
        if shake(xs, xs.copy(), scratch, 1.0, cl.pairs[p0:p1], cl.lengths[p0:p1],
                 inv_m[atoms], box, cl.tol[c], cm.MAX_SWEEPS) < 0:
            return c
        x[atoms] = xs
    cm.project_all(cl, x, v, inv_m, box)
    return -1


#: Largest deviation [Å] from a cluster's shape that :func:`refit` puts back silently.
REFIT_TOLERANCE = 1e-6


def refit(cl, x, masses, inv_m, box, labels):
    """Put every cluster back on its constraints after new positions were set, in place: rigid
    bodies get the centre and orientation that fit their atoms best (Kabsch, mass-weighted) and
    their atoms the exact shape; bond clusters are SHAKEn from themselves. Raises InputError
    naming the first cluster whose atoms are farther than REFIT_TOLERANCE from its shape."""
    for c in range(cl.kind.size):
        a0, a1 = cl.atom_ptr[c], cl.atom_ptr[c + 1]
        atoms = cl.atoms[a0:a1]
        if cl.kind[c] == cm.LINEAR:  # confined from where it is now on
            continue
        whole = _images(x[atoms], box)
        if cl.body[c] >= 0:
            b = cl.body[c]
            m = masses[atoms]
            com = m @ whole / m.sum()
            body = cl.local[a0:a1]
            u, _, vt = np.linalg.svd(body.T @ (m[:, None] * (whole - com)))
            flip = np.sign(np.linalg.det(u @ vt))  # (a planar body: either, equally good)
            rot = (u @ np.diag([1.0, 1.0, flip]) @ vt).T
            fitted = com + body @ rot.T
            off = float(np.abs(fitted - whole).max())
            quat = matrix_quaternion(rot)
            if off > REFIT_TOLERANCE:
                raise InputError(f"set_state: {labels[c]} is off its rigid shape by "
                                 f"{off:.3g} Å in the new positions (at most "
                                 f"{REFIT_TOLERANCE:g} Å; move it as a whole)")
            cl.com[b], cl.quat[b] = com, quat
            x[atoms] = com + body @ quaternion_matrix(quat).T
            continue
        p0, p1 = cl.con_ptr[c], cl.con_ptr[c + 1]
        pairs, lengths = cl.pairs[p0:p1], cl.lengths[p0:p1]
        r = np.linalg.norm(whole[pairs[:, 0]] - whole[pairs[:, 1]], axis=1)
        off = float(np.abs(r - lengths).max())
        if off > REFIT_TOLERANCE:
            raise InputError(f"set_state: {labels[c]} is off its constrained lengths by "
                             f"{off:.3g} Å in the new positions (at most "
                             f"{REFIT_TOLERANCE:g} Å)")
        xs = x[atoms].copy()
        if shake(xs, xs.copy(), np.zeros_like(xs), 1.0, pairs, lengths, inv_m[atoms], box,
                 cl.tol[c], cm.MAX_SWEEPS) < 0:
            raise InputError(f"set_state: {labels[c]} cannot be put back on its constraints")
        x[atoms] = xs
