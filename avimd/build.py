"""Builders of ready-to-run systems (no input files needed)."""

import numpy as np
from ase import Atoms, units

from .errors import InputError

from .subsystems import Subsystem
from .system import maxwell_boltzmann
from .topology import INFO_N_ATOMS, INFO_ROWS, check_info, record_in_info

#: Argon-like bead parameters: LJ epsilon [eV], sigma [Å]; bond k [eV/Å²], r0 [Å]; angle k
#: [eV/rad²], theta0 [rad].
BEAD = dict(epsilon=0.0104, sigma=3.40, cutoff=8.5, k_bond=2.0, r0=3.8, k_angle=0.5, theta0=2.8)


def polymer_cluster(n_chains=8, n_beads=12, temperature_K=30.0, seed=0):
    """An open cluster of bead-spring chains (argon-like beads, harmonic bonds and angles).

    Returns ``(atoms, bonds, angles)``: an :class:`ase.Atoms` with Maxwell-Boltzmann velocities
    and the (m, 2) bond and (m, 3) angle index arrays (also in ``atoms.info``).
    """
    rng = np.random.default_rng(seed)
    b = BEAD
    half = 0.5 * (np.pi - b["theta0"])  # zigzag that starts the chains at their rest angle
    step = np.array([b["r0"] * np.cos(half), b["r0"] * np.sin(half), 0.0])
    side = int(np.ceil(np.sqrt(n_chains)))
    pos, bonds, angles = [], [], []
    for c in range(n_chains):
        origin = np.array([0.0, 4.6 * (c % side), 4.6 * (c // side)])
        first = len(pos)
        for i in range(n_beads):
            pos.append(origin + [step[0] * i, step[1] * (i % 2), 0.0])
            if i > 0:
                bonds.append((first + i - 1, first + i))
            if i > 1:
                angles.append((first + i - 2, first + i - 1, first + i))
    pos = np.array(pos) + rng.normal(scale=0.05, size=(len(pos), 3))
    atoms = Atoms(f"Ar{len(pos)}", positions=pos)
    record_in_info(atoms, bonds=bonds, angles=angles)
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), temperature_K, rng))
    return atoms, np.array(bonds), np.array(angles)


def polymer_subsystems(bonds, angles, dt_bonds=4 * units.fs, dt_angles=6 * units.fs,
                       dt_pair=10 * units.fs):
    """Bonds, angles and LJ between all beads as three subsystems on their own steps."""
    from potentials import HarmonicAngle, HarmonicBond, LennardJones

    b = BEAD
    return [Subsystem(HarmonicBond(bonds, b["k_bond"], b["r0"]), dt_bonds, name="bonds"),
            Subsystem(HarmonicAngle(angles, b["k_angle"], b["theta0"]), dt_angles, name="angles"),
            Subsystem(LennardJones(b["epsilon"], b["sigma"], b["cutoff"]), dt_pair, name="lj")]


_KCAL = units.kcal / units.mol  # kcal/mol in eV

#: Water models in ASE units: flexible ones (Wu, Tepper and Voth 2006; Paesani et al. 2006) with
#: bond and angle force constants for 1/2 k (x - x0)^2 [eV/Å², eV/rad²], and rigid ones
#: (``rigid=True``); r0 [Å], theta0 [rad], charges [e], O-O LJ [eV, Å] (no LJ on H).
WATER_MODELS = {
    "spc/fw": dict(k_bond=1059.162 * _KCAL, r0=1.012, k_angle=75.90 * _KCAL,
                   theta0=np.radians(113.24), q_o=-0.82, q_h=0.41,
                   epsilon_o=0.1554253 * _KCAL, sigma_o=3.165492),
    "q-spc/fw": dict(k_bond=1059.162 * _KCAL, r0=1.000, k_angle=75.90 * _KCAL,
                     theta0=np.radians(112.0), q_o=-0.84, q_h=0.42,
                     epsilon_o=0.1554252 * _KCAL, sigma_o=3.165492),
    # rigid models: geometry held by constraints (SETTLE), no bond or angle terms. SPC/E:
    # Berendsen, Grigera and Straatsma, J. Phys. Chem. 91, 6269 (1987); TIP3P: Jorgensen,
    # Chandrasekhar, Madura, Impey and Klein, J. Chem. Phys. 79, 926 (1983). The LJ values are
    # those of OpenMM's spce.xml and tip3p.xml (SPC/E's published 0.1554 kcal/mol and 3.166 Å
    # differ from them by 0.06% and 0.004%), so that results compare to OpenMM's exactly.
    "spc/e": dict(rigid=True, r0=1.0, theta0=1.91061193216, q_o=-0.8476, q_h=0.4238,
                  epsilon_o=0.6497752 * units.kJ / units.mol, sigma_o=3.1657195050398818),
    "tip3p": dict(rigid=True, r0=0.9572, theta0=1.82421813418, q_o=-0.834, q_h=0.417,
                  epsilon_o=0.635968 * units.kJ / units.mol, sigma_o=3.1507524065751241),
}
_WATER_MASS = 15.999 + 2 * 1.008  # amu
_AMU_PER_A3 = 0.602214076  # 1 g/cm^3 in amu/Å^3


def _water_model(model):
    key = str(model).lower()
    if key not in WATER_MODELS:
        raise InputError(f"water model {model!r} is not known; choose one of "
                         f"{sorted(WATER_MODELS)}")
    return WATER_MODELS[key]


def _random_rotation(rng):
    q = rng.normal(size=4)
    a, b, c, d = q / np.linalg.norm(q)
    return np.array([[a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
                     [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
                     [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d]])


def water_box(n_molecules, density=1.0, model="spc/fw", seed=0, min_distance=1.7):
    """A periodic cubic box of water at ``density`` [g/cm³]: flexible (``"spc/fw"``,
    ``"q-spc/fw"``) or rigid (``"spc/e"``, ``"tip3p"``; :func:`water_subsystems` then also
    returns the constraints that hold them), molecules at the model's geometry.

    Molecules sit on a shuffled cubic grid with random orientations, redrawn until no two atoms of
    different molecules are closer than ``min_distance`` [Å]. The returned atoms carry their
    charges (``initial_charges``), molecule index (``tags``) and topology in
    ``atoms.info["bonds"]`` and ``atoms.info["angles"]``.

    Examples
    --------
    >>> atoms = water_box(64)
    >>> len(atoms), round(atoms.get_masses().sum() / atoms.get_volume() / 0.602214, 3)
    (192, 1.0)
    """
    n = int(n_molecules)
    if n < 1:
        raise InputError(f"water_box: n_molecules must be >= 1, got {n_molecules!r}")
    if not (float(density) > 0):
        raise InputError(f"water_box: density must be > 0 g/cm^3, got {density!r}")
    p = _water_model(model)
    rng = np.random.default_rng(seed)
    length = (n * _WATER_MASS / (float(density) * _AMU_PER_A3)) ** (1.0 / 3.0)
    sites = _lattice_sites(n, length)
    sites = sites[rng.permutation(len(sites))[:n]]
    half = 0.5 * p["theta0"]
    local = p["r0"] * np.array([[0.0, 0.0, 0.0], [np.sin(half), np.cos(half), 0.0],
                                [-np.sin(half), np.cos(half), 0.0]])
    # only molecules on sites closer than this can come within min_distance of each other
    from scipy.spatial import cKDTree

    reach = 2.0 * p["r0"] + min_distance + 1e-9
    tree = cKDTree(np.mod(sites, length), boxsize=length)
    near = tree.query_ball_point(np.mod(sites, length), reach)
    pos = np.zeros((3 * n, 3))
    from tqdm import tqdm

    for w in tqdm(range(n), desc="water_box", unit="molecule", disable=n < 100_000):
        site = sites[w]
        placed = [u for u in near[w] if u < w]
        others = pos[np.concatenate([3 * np.array(placed, np.int64)[:, None] +
                                     np.arange(3)]).ravel()] if placed else np.zeros((0, 3))
        for _ in range(200):
            trial = site + local @ _random_rotation(rng).T
            if w == 0 or not placed:
                break
            d = trial[:, None, :] - others[None, :, :]
            d -= length * np.round(d / length)
            if np.sqrt((d ** 2).sum(-1)).min() > min_distance:
                break
        else:
            raise InputError(f"water_box: could not place molecule {w} without overlap at "
                             f"density {density}; lower the density or min_distance")
        pos[3 * w:3 * w + 3] = trial
    atoms = Atoms(("OHH" * n), positions=pos, cell=[length] * 3, pbc=True)
    atoms.set_initial_charges(np.tile([p["q_o"], p["q_h"], p["q_h"]], n))
    atoms.set_tags(np.repeat(np.arange(n), 3))
    o = 3 * np.arange(n)
    record_in_info(atoms, bonds=np.concatenate([np.column_stack([o, o + 1]),
                                                np.column_stack([o, o + 2])]),
                   angles=np.column_stack([o + 1, o, o + 2]))
    atoms.info["water_model"] = str(model).lower()
    return atoms


def water_molecules(atoms):
    """(n,) molecule index of each atom of a water system, checked: atoms from
    :func:`water_box` (their tags), or any system whose atoms come as O H H, O H H, ... (a PDB
    or LAMMPS data file of water). Raises naming the first atom out of that order."""
    z = atoms.numbers
    if "bonds" in atoms.info and atoms.get_tags().any():
        check_info(atoms, "water_subsystems")
        return atoms.get_tags()
    if len(z) == 0 or len(z) % 3:
        raise InputError(f"water_subsystems: {len(z)} atoms are not whole O H H molecules")
    want = np.tile([8, 1, 1], len(z) // 3)
    bad = np.flatnonzero(z != want)
    if bad.size:
        a = int(bad[0])
        raise InputError(f"water_subsystems: atom {a} is {atoms[a].symbol}, expected "
                         f"{'O' if want[a] == 8 else 'H'}: a water system without a topology "
                         "must list its atoms as O H H per molecule")
    return np.repeat(np.arange(len(z) // 3), 3)


def repeated(atoms, rep):
    """``atoms.repeat(rep)`` with the topology in ``atoms.info`` repeated too.

    ASE's repeat copies positions, per-atom arrays and ASE constraints into each copy but
    keeps ``atoms.info`` as it is, so the bonds, angles and dihedrals avimd's builders leave
    there would describe the first copy only. Here copy c (ASE's order: the blocks of
    ``len(atoms)`` atoms) gets the rows shifted by ``c * len(atoms)``, and the molecule
    indices in the tags (:func:`water_box`'s) are shifted past the previous copy's.

    Parameters
    ----------
    atoms : ase.Atoms
    rep : int or (int, int, int)
        Copies along each cell vector (LAMMPS's ``replicate nx ny nz``); each >= 1, and 1
        along a cell vector of zero length.

    Examples
    --------
    >>> box = repeated(water_box(8, seed=0), (2, 1, 1))
    >>> len(box), len(box.info["bonds"]), int(box.get_tags().max())
    (48, 32, 15)
    """
    try:
        counts = repeat_counts(rep, atoms.cell.array)
    except ValueError as err:
        raise InputError(f"repeated: rep = {rep!r}: expected {err}") from None
    check_info(atoms, "repeated")
    n, copies = len(atoms), int(np.prod(counts))
    out = atoms.repeat(counts)
    shift = n * np.arange(copies)
    rows = {key: (np.asarray(atoms.info[key], np.int64)[None, :, :]
                  + shift[:, None, None]).reshape(-1, np.shape(atoms.info[key])[1])
            for key in INFO_ROWS if key in atoms.info and len(atoms.info[key])}
    if rows or INFO_N_ATOMS in atoms.info:
        record_in_info(out, **rows)
    tags = atoms.get_tags()
    if "bonds" in atoms.info and tags.any():  # molecule indices (water_molecules' rule)
        out.set_tags((tags[None, :] + (int(tags.max()) + 1) * np.arange(copies)[:, None])
                     .ravel())
    return out


def repeat_counts(rep, cell):
    """``rep`` (an int or three) as three ints >= 1, 1 along a zero cell vector; otherwise a
    ValueError saying what was expected."""
    def whole(v):
        return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1

    if whole(rep):
        counts = (int(rep),) * 3
    elif (isinstance(rep, (list, tuple, np.ndarray)) and len(rep) == 3
          and all(whole(v) for v in rep)):
        counts = tuple(int(v) for v in rep)
    else:
        raise ValueError("a whole number >= 1 or three of them, e.g. [2, 2, 2] (copies along "
                         "each cell vector)")
    for axis, (m, vec) in enumerate(zip(counts, np.asarray(cell))):
        if m > 1 and not np.any(vec):
            raise ValueError(f"copies only along the cell's vectors (the system has no cell "
                             f"vector {axis} to repeat along)")
    return counts


def _lattice_sites(n, length):
    """Sites for n molecules in a cube of side ``length``: the simple cubic grid when n is a
    cube (m^3 sites), else the simple, body- or face-centred cubic lattice with at least n
    sites whose nearest sites are farthest apart (16 molecules: bcc, 2 x 2^3 sites, instead of
    27 simple cubic sites 25% closer together, where the landed builder could not place
    them)."""
    m = int(round(n ** (1.0 / 3.0)))
    if m ** 3 != n:
        m = int(np.ceil(n ** (1.0 / 3.0) - 1e-9))
    options = [(1.0, np.zeros((1, 3)))]
    if m ** 3 != n:
        options += [(np.sqrt(3.0) / 2.0, np.array([[0, 0, 0], [0.5, 0.5, 0.5]])),
                    (1.0 / np.sqrt(2.0), np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5],
                                                   [0, 0.5, 0.5]]))]
    best = None
    for factor, basis in options:
        k = int(np.ceil((n / len(basis)) ** (1.0 / 3.0) - 1e-9))
        while len(basis) * k ** 3 < n:
            k += 1
        spacing = length / k * factor
        if best is None or spacing > best[0] + 1e-12:
            best = (spacing, k, basis)
    _, k, basis = best
    cells = np.indices((k, k, k)).reshape(3, -1).T
    offset = 0.5 if len(basis) == 1 else 0.25  # inside the box, away from its faces
    return ((cells[:, None, :] + basis[None, :, :]).reshape(-1, 3) + offset) * (length / k)


#: What a water split's switch can measure (:func:`water_subsystems`' ``split_by``).
SPLIT_BY = ("atom", "molecule")


def split_parts(split):
    """The non-bonded subsystems a water ``split`` makes: none without one, ``near`` and
    ``far`` for (r_in, r_out), and ``near``, ``mid`` and ``far`` for four radii."""
    if split is None:
        return ()
    four = not isinstance(split, str) and hasattr(split, "__len__") and len(split) == 4
    return ("near", "mid", "far") if four else ("near", "far")


def water_subsystems(atoms, dt, cutoff=9.0, alpha=0.2, model=None, skin=1.0, split=None,
                     near_skin=None, split_by="atom"):
    """The usual split of flexible water into three subsystems, each on its own step (four or
    five with a distance split of the non-bonded terms).

    Parameters
    ----------
    atoms : ase.Atoms
        From :func:`water_box` (charges and ``info["bonds"]``/``info["angles"]``).
    dt : dict, float or "auto"
        Steps [ASE time units] (or "auto") for ``"bonds"``, ``"angles"`` and ``"nonbonded"`` (with
        ``split``: ``"near"`` and ``"far"`` instead of ``"nonbonded"``, and ``"mid"`` for a
        split in three).
    cutoff, alpha : float
        Non-bonded cutoff [Å] and DSF damping [1/Å].
    model : str, optional
        Water model (default: the one the atoms were built with).
    split : (float, float) or (float, float, float, float), optional
        (r_in, r_out) [Å]: the non-bonded terms become ``near`` (switched off between r_in and
        r_out, over a short neighbour list) and ``far`` (the smooth remainder), as r-RESPA's
        distance split (:class:`potentials.NonBonded`). With four radii (r_in, r_out, r_in2,
        r_out2) a middle band ``mid`` (switched on over the first switch and off over the
        second) goes between them.
    split_by : {"atom", "molecule"}
        What the split's switch measures: each atom pair's own distance, or the distance of
        the two molecules' oxygens, so that whole molecules go from near to far together
        (group-based switching: the far part is then the smooth field of neutral molecules).
    skin, near_skin : float
        Verlet-list skins [Å] of the non-bonded list and of the near part's and middle band's
        lists (default: the same). Those lists are short and evaluated often, so a thinner skin
        (more frequent, cheaper rebuilds) can pay.

    Returns
    -------
    list of Subsystem, or (list of Subsystem, list of BondConstraints) for a rigid model
        ``bonds`` (HarmonicBond), ``angles`` (HarmonicAngle) and ``nonbonded`` (LJ on O-O plus
        DSF Coulomb, intramolecular pairs excluded), or ``near`` (``mid``) and ``far``. A rigid
        model (``"spc/e"``, ``"tip3p"``) has no bond or angle subsystems (nor ``dt`` keys for
        them): it returns the non-bonded ones with the constraints to pass as
        ``Simulation(atoms, subsystems, constraints=constraints)`` (SETTLE,
        :func:`water_constraints`).
    """
    from potentials import HarmonicAngle, HarmonicBond, NonBonded

    from .topology import Topology

    parts = split_parts(split)
    p = _water_model(model or atoms.info.get("water_model", "spc/fw"))
    rigid = p.get("rigid", False)
    keys = (() if rigid else ("bonds", "angles")) + (parts or ("nonbonded",))
    if isinstance(dt, (int, float, np.integer, np.floating)) and not isinstance(dt, bool):
        dt = {k: float(dt) for k in keys}  # one step for every part: velocity Verlet
    elif isinstance(dt, str) and dt == "auto":
        dt = {k: "auto" for k in keys}  # every step automatic (avimd.auto_steps)
    if not isinstance(dt, dict):
        raise InputError(f"water_subsystems: dt must be one step or a dict of steps [ASE time "
                         f"units] with the keys {', '.join(keys)}; got {dt!r}")
    missing = set(keys) - set(dt)
    if missing:
        raise InputError(f"water_subsystems: dt needs the keys {', '.join(keys)}; "
                         f"missing {sorted(missing)}")
    extra = set(dt) - set(keys)
    if rigid and extra & {"bonds", "angles"}:
        raise InputError(f"water_subsystems: the rigid model {model or atoms.info['water_model']!r} "
                         "has no bond or angle terms (its constraints hold the geometry); "
                         f"drop the steps {sorted(extra & {'bonds', 'angles'})}")
    molecule = water_molecules(atoms)
    if "bonds" in atoms.info:
        top = Topology.from_atoms(atoms)
    else:  # any O H H water (a PDB, a LAMMPS data file): the topology from the atom order
        o = 3 * np.arange(len(atoms) // 3)
        top = Topology.from_bonds(np.concatenate([np.column_stack([o, o + 1]),
                                                  np.column_stack([o, o + 2])]), len(atoms),
                                  angles=np.column_stack([o + 1, o, o + 2]))
    is_o = atoms.numbers == 8
    charges = atoms.get_initial_charges()
    if not charges.any():  # none carried: the model's
        charges = np.where(is_o, p["q_o"], p["q_h"])
    if near_skin is not None and split is None:
        raise InputError("water_subsystems: near_skin needs a split (there is no near part)")
    if split_by not in SPLIT_BY:
        raise InputError(f"water_subsystems: split_by must be "
                         f"{' or '.join(repr(v) for v in SPLIT_BY)}, got {split_by!r}")
    groups = None
    if split is not None and split_by == "molecule":
        tags = atoms.get_tags() if "bonds" in atoms.info else molecule
        oxygen = np.full(tags.max() + 1, -1, np.int64)
        oxygen[tags[is_o]] = np.flatnonzero(is_o)
        groups = oxygen[tags]
        if (groups < 0).any():
            raise InputError(f"water_subsystems: molecule {tags[groups < 0][0]} (atom tags) "
                             "has no oxygen to centre its group on")

    def nonbonded(skin, **kw):
        return NonBonded(charges, np.where(is_o, p["epsilon_o"], 0.0),
                         np.where(is_o, p["sigma_o"], 0.0), cutoff=cutoff, alpha=alpha,
                         skin=skin, exclusions=top.exclusions(), **kw)

    if split is None:
        pair_terms = [Subsystem(nonbonded(skin), dt["nonbonded"], name="nonbonded")]
    else:
        short = skin if near_skin is None else near_skin
        pair_terms = [Subsystem(nonbonded(skin if part == "far" else short, split=split,
                                          part=part, groups=groups), dt[part], name=part)
                      for part in parts]
    if rigid:
        return pair_terms, water_constraints(atoms, model)
    return [Subsystem(HarmonicBond(top.bonds, p["k_bond"], p["r0"]), dt["bonds"], name="bonds"),
            Subsystem(HarmonicAngle(top.angles, p["k_angle"], p["theta0"]), dt["angles"],
                      name="angles"), *pair_terms]


def water_constraints(atoms, model=None):
    """[BondConstraints] holding every molecule of a water system at its rigid model's
    geometry (O-H, O-H and H-H distances): SETTLE drifts them (:mod:`avimd.clusters`)."""
    from .holonomic import BondConstraints

    name = model or atoms.info.get("water_model", "spc/fw")
    p = _water_model(name)
    if not p.get("rigid", False):
        raise InputError(f"water_constraints: {name!r} is a flexible model (its bonds and "
                         "angles are potentials); use a rigid one: "
                         f"{sorted(k for k, v in WATER_MODELS.items() if v.get('rigid'))}")
    molecule = water_molecules(atoms)
    is_o = atoms.numbers == 8
    pairs = []
    for m in np.unique(molecule):
        atoms_m = np.flatnonzero(molecule == m)
        o = atoms_m[is_o[atoms_m]]
        h = atoms_m[~is_o[atoms_m]]
        if len(o) != 1 or len(h) != 2:
            raise InputError(f"water_constraints: molecule {m} has {len(o)} O and {len(h)} "
                             "other atoms, not O H H")
        pairs += [(o[0], h[0]), (o[0], h[1]), (h[0], h[1])]
    d_hh = 2.0 * p["r0"] * np.sin(0.5 * p["theta0"])
    lengths = np.tile([p["r0"], p["r0"], d_hh], len(pairs) // 3)
    return [BondConstraints(np.array(pairs, np.int64), lengths=lengths)]


def bead_spring_melt(n_chains=96, n_beads=32, density=0.85, temperature=1.0, seed=0):
    """A periodic bead-spring melt in reduced (LJ) units (sigma = epsilon = m = 1 mapped on
    Å, eV and amu, so tau is one ASE time unit).

    Beads sit on a simple cubic lattice at the number ``density``, visited along a serpentine
    path so that consecutive beads are lattice neighbours; the path is cut into chains. The box
    is orthorhombic, with as many lattice sites as beads. Velocities are Maxwell-Boltzmann at
    ``temperature`` (in epsilon / k_B) with zero net momentum; bonds are in ``atoms.info``.
    """
    n = n_chains * n_beads
    # lattice dimensions (nx, ny, nz) with nx * ny * nz == n, as cubic as possible
    best = None
    for nz in range(1, int(round(n ** (1 / 3))) + 2):
        if n % nz:
            continue
        for ny in range(1, int(np.sqrt(n // nz)) + 1):
            if (n // nz) % ny:
                continue
            dims = sorted((n // nz // ny, ny, nz))
            if best is None or dims[-1] / dims[0] < best[-1] / best[0]:
                best = dims
    nx, ny, nz = best[2], best[1], best[0]
    a = (1.0 / density) ** (1.0 / 3.0)
    sites = []
    for k in range(nz):
        js = range(ny) if k % 2 == 0 else range(ny - 1, -1, -1)
        for row, j in enumerate(js):
            forward = (row + k * ny) % 2 == 0
            for i in (range(nx) if forward else range(nx - 1, -1, -1)):
                sites.append((i, j, k))
    pos = (np.array(sites, float) + 0.5) * a
    atoms = Atoms(f"C{n}", positions=pos, cell=[nx * a, ny * a, nz * a], pbc=True)
    atoms.set_masses(np.ones(n))
    first = np.arange(n_chains) * n_beads
    bonds = np.concatenate([np.column_stack([first + b, first + b + 1])
                            for b in range(n_beads - 1)])
    record_in_info(atoms, bonds=bonds[np.lexsort((bonds[:, 1], bonds[:, 0]))])
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3)) * np.sqrt(temperature)
    atoms.set_velocities(v - v.mean(axis=0))
    return atoms
