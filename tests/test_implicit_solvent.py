"""Generalized Born implicit solvent (potentials.GeneralizedBorn): against a plain numpy
evaluation of the model and its finite differences, against OpenMM's Reference platform
(GBSAOBCForce and the CustomGBForce of implicit/hct.xml, obc1.xml, obc2.xml), in a velocity
Verlet run against OpenMM's VerletIntegrator, and in an AVI run (momenta conserved)."""

import math
import os

import numpy as np
import pytest
from ase import Atoms, units

from avimd import InputError, Simulation, Subsystem
from potentials import GeneralizedBorn, HarmonicBond

KE = 14.399645  # k_e [eV Å / e²] for the model tests (any positive number)
SURFACE = 0.005  # [eV/Å²]


def numpy_gb(x, q, radii, scales, model, eps_in=1.0, eps_out=78.5, offset=0.09, kappa=0.0,
             cutoff=None, inside=True, box=None, surface=SURFACE, probe=1.4, neck=None):
    """The model's energy [eV] written out with whole matrices (no loops shared with the
    kernel): the descreening integral of every ordered pair (and GBn's neck integral: ``neck``
    = (types, m0, d0, scale, cutoff)), the Born radii, the three sums; ``model`` a name or
    per-atom (alpha, beta, gamma)."""
    d = x[:, None, :] - x[None, :, :]
    if box is not None:
        d -= box * np.rint(d / box)
    r = np.linalg.norm(d, axis=2)
    n = len(x)
    within = ~np.eye(n, dtype=bool)
    if cutoff is not None:
        within &= r <= cutoff
    rr = np.where(within, r, 1.0)
    rho = radii - offset
    s = scales * rho
    rho_i, s_j = rho[:, None], s[None, :]
    upper = rr + s_j
    lower = np.maximum(rho_i, np.abs(rr - s_j))
    g = 0.5 * (1 / lower - 1 / upper + 0.25 * (rr - s_j ** 2 / rr) * (upper ** -2 - lower ** -2)
               + 0.5 * np.log(lower / upper) / rr)
    if inside:
        g += np.where(rho_i < s_j - rr, 1 / rho_i - 1 / lower, 0.0)
    g = np.where(within & (rr + s_j >= rho_i), g, 0.0)
    if neck is not None:
        types, m0, d0, neck_scale, neck_cut = neck
        ab = np.ix_(types, types)
        u = rr - d0[ab]
        bump = m0[ab] / (1 + u ** 2 + 0.3 * u ** 6)
        g += np.where(within & (rr < radii[:, None] + radii[None, :] + neck_cut),
                      neck_scale * bump, 0.0)
    big_i = g.sum(axis=1)
    if isinstance(model, str) and model == "HCT":
        born = 1 / (1 / rho - big_i)
    else:
        a, b, c = {"OBC1": (0.8, 0.0, 2.909125), "OBC2": (1.0, 0.8, 4.85)}[model] if \
            isinstance(model, str) else model
        psi = big_i * rho
        born = 1 / (1 / rho - np.tanh(a * psi - b * psi ** 2 + c * psi ** 3) / radii)

    def screen(y):
        return -KE * (1 / eps_in - np.exp(-kappa * y) / eps_out)

    energy = np.sum(0.5 * q ** 2 * screen(born) / born)
    bb = born[:, None] * born[None, :]
    f = np.sqrt(rr ** 2 + bb * np.exp(-rr ** 2 / (4 * bb)))
    shift = 0.0 if cutoff is None else 1.0 / cutoff
    pair = q[:, None] * q[None, :] * screen(f) * (1 / f - shift)
    energy += np.sum(np.triu(np.where(within, pair, 0.0), 1))
    energy += np.sum(4 * math.pi * surface * (radii + probe) ** 2 * (radii / born) ** 6)
    return energy, born


def cluster():
    """14 atoms at random in a 7 Å cube (no two closer than 1.2 Å) and two pairs built for
    the integral's other branches: a small atom inside a large atom's scaled sphere (rho_i <
    s_j - r) and a small scaled sphere inside a large atom's (r + s_j < rho_i)."""
    rng = np.random.default_rng(3)
    pts = []
    while len(pts) < 10:
        p = rng.uniform(0, 7, 3)
        if all(np.linalg.norm(p - o) > 1.2 for o in pts):
            pts.append(p)
    pts += [pts[0] + [0.35, 0.1, -0.05], pts[1] + [0.0, 0.4, 0.2],
            pts[2] + [0.9, -0.3, 0.2], pts[3] + [-0.5, 0.6, 0.8]]
    x = np.array(pts)
    radii = rng.uniform(1.2, 1.9, len(x))
    scales = rng.uniform(0.7, 0.9, len(x))
    radii[0], scales[0] = 1.9, 1.6  # atom 10 (R 1.0) lies inside 0's scaled sphere
    radii[10] = 1.0
    radii[2], scales[12] = 2.0, 0.3  # atom 12's small scaled sphere lies inside atom 2
    q = rng.normal(scale=0.5, size=len(x))
    return x, q, radii, scales


def neck_tables(n_types=3, seed=8):
    """GBn-like neck tables: heights [1/Å] and positions [Å] by type pair (not symmetric)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.01, 0.03, (n_types, n_types)), rng.uniform(2.5, 3.5, (n_types, n_types))


@pytest.mark.parametrize("model,kappa,cutoff,inside,neck", [
    ("OBC2", 0.0, None, True, False), ("OBC1", 0.05, None, False, False),
    ("HCT", 0.0, 5.5, True, False), ("per atom", 0.0, None, False, True)])
def test_energy_and_forces_equal_numpy_and_its_finite_differences(model, kappa, cutoff, inside,
                                                                  neck):
    """Each model, salt, the cutoff, both kinds of descreening integral; GBn2's form (the
    neck integrals by type, alpha, beta and gamma per atom)."""
    x, q, radii, scales = cluster()
    if model == "per atom":
        rng = np.random.default_rng(9)
        model = tuple(rng.uniform(lo, hi, len(x)) for lo, hi in ((0.5, 1.1), (0.3, 0.8),
                                                                 (0.2, 4.0)))
    extra, neck_args = {}, None
    if neck:
        m0, d0 = neck_tables()
        types = np.arange(len(x)) % 3
        extra = dict(neck_types=types, neck_m0=m0, neck_d0=d0, neck_scale=0.83, neck_cutoff=3.2)
        neck_args = (types, m0, d0, 0.83, 3.2)
    kw = dict(model=model, kappa=kappa, cutoff=cutoff, inside=inside)
    gb = GeneralizedBorn(q, radii, scales, solvent_dielectric=78.5, surface_energy=SURFACE,
                         coulomb=KE, **kw, **extra)
    e, forces = gb.evaluate(x, np.zeros(3))
    e_ref, born = numpy_gb(x, q, radii, scales, **kw, neck=neck_args)
    if neck:  # the neck's reach (R_i + R_j + r_neck) cuts some pairs and not others
        r = np.linalg.norm(x[:, None] - x[None], axis=2)
        reach = radii[:, None] + radii[None, :] + 3.2 - r
        assert (reach[np.triu_indices(len(x), 1)] > 0).any() and \
            (reach[np.triu_indices(len(x), 1)] < 0).any()
        assert np.abs(reach[np.triu_indices(len(x), 1)]).min() > 1e-3
        plain = GeneralizedBorn(q, radii, scales, solvent_dielectric=78.5, coulomb=KE,
                                surface_energy=SURFACE, **kw).evaluate(x, np.zeros(3))[0]
        assert abs(plain - e) > 1e-4 * abs(e)  # the neck counts
    rho = radii - 0.09
    r = np.linalg.norm(x[:, None] - x[None], axis=2) + np.diag(np.full(len(x), np.inf))
    assert (rho[:, None] < (scales * rho)[None, :] - r).any()  # the branches are exercised
    assert (r + (scales * rho)[None, :] < rho[:, None]).any()
    assert abs(e - e_ref) < 1e-12 * abs(e_ref), (e, e_ref)
    assert np.allclose(gb.born_radii(x), born, rtol=1e-13, atol=0)
    # without the pair cache (a workspace of 3 n: systems of more than PAIR_CACHE pairs) the
    # last pass computes the radius derivatives again
    idx, params, iw, fw = gb.kernel_arrays(np.arange(len(x)), x, np.zeros(3))
    assert len(fw) == 3 * len(x) + len(x) * (len(x) - 1)
    uncached = np.zeros_like(x)
    assert gb.kernel(x, np.zeros(3), idx, params, iw, fw[:3 * len(x)].copy(), uncached) == \
        pytest.approx(e, rel=1e-14)
    assert np.abs(uncached - forces).max() < 1e-13 * np.abs(forces).max()
    if cutoff is not None:  # no pair near the cutoff, where the energy jumps
        assert np.abs(r[np.triu_indices(len(x), 1)] - cutoff).min() > 1e-3
    h = 1e-5
    fd = np.zeros_like(x)
    for a in range(len(x)):
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[a, d] += h
            xm[a, d] -= h
            fd[a, d] = -(numpy_gb(xp, q, radii, scales, **kw, neck=neck_args)[0] -
                         numpy_gb(xm, q, radii, scales, **kw, neck=neck_args)[0]) / (2 * h)
    scale = np.abs(fd).max()
    assert np.abs(forces - fd).max() < 1e-8 * scale, np.abs(forces - fd).max() / scale
    assert np.abs(forces.sum(axis=0)).max() < 1e-12 * scale  # central pair forces


@pytest.mark.parametrize("blocks", [1, 2, 3, 7])
def test_threaded_kernel_agrees_with_serial_in_any_block_count(blocks):
    """threads=True cuts the pairs' rows into blocks of equal pair counts, each with buffers
    of its own: the serial kernel's energy and forces to round-off for every block count
    (forced, whatever the machine's threads), the same bits from a second call; the blocks'
    first rows (a binary search) against a pass over the rows; a run with it against the
    serial run."""
    from potentials.implicit_solvent import _row_start

    x, q, radii, scales = cluster()
    m0, d0 = neck_tables()
    kw = dict(coulomb=KE, surface_energy=SURFACE, cutoff=5.5, neck_types=np.arange(14) % 3,
              neck_m0=m0, neck_d0=d0, neck_scale=0.8, neck_cutoff=3.2)
    serial = GeneralizedBorn(q, radii, scales, **kw)
    threaded = GeneralizedBorn(q, radii, scales, threads=True, **kw)
    e0, f0 = serial.evaluate(x, np.zeros(3))
    idx, params, iw, fw = threaded.kernel_arrays(np.arange(len(x)), x, np.zeros(3))
    idx[0, 3] = blocks
    held = np.random.default_rng(4).normal(size=x.shape)  # a kernel adds to the forces
    out = []
    for _ in range(2):
        f = held.copy()
        out.append((threaded.kernel(x, np.zeros(3), idx, params, iw, fw.copy(), f), f))
    (e1, f1), (e2, f2) = out
    assert e1 == e2 and np.array_equal(f1, f2)
    assert e1 == pytest.approx(e0, rel=1e-13)
    assert np.abs(f1 - held - f0).max() < 1e-13 * np.abs(f0).max()
    for n in (14, 100, 581):
        counts = np.arange(n - 1, -1, -1)  # row i's pairs (i, j > i)
        before = np.concatenate([[0], np.cumsum(counts)])
        total = before[-1]
        for b in range(blocks + 1):
            want = int(np.argmax(before >= total * b // blocks))
            assert _row_start(n, total * b // blocks) == want, (n, b)
    atoms = Atoms("C14", positions=x)
    atoms.set_velocities(np.random.default_rng(5).normal(scale=0.01, size=x.shape))
    bonds = HarmonicBond([(i, i + 1) for i in range(13)], k=5.0,
                         r0=np.linalg.norm(np.diff(x, axis=0), axis=1))
    runs = []
    for gb in (serial, threaded):
        sim = Simulation(atoms.copy(), [Subsystem(bonds, 0.7 * units.fs),
                                        Subsystem(gb, 1.9 * units.fs)])
        sim.run(50 * units.fs)
        runs.append(sim.get_positions())
    assert np.abs(runs[1] - runs[0]).max() < 1e-10


def test_checkpoint_rebuilds_gbn2_like_potentials_and_continues_bit_for_bit(tmp_path):
    """Per-atom coefficients, neck tables and the threaded kernel are stored as plain data
    (potentials.registry rebuilds them): a run continued from a checkpoint equals the run
    that went on."""
    x, q, radii, scales = cluster()
    m0, d0 = neck_tables()
    rng = np.random.default_rng(6)
    model = tuple(rng.uniform(0.4, 1.0, len(x)) for _ in range(3))
    gb = GeneralizedBorn(q, radii, scales, model=model, coulomb=KE, surface_energy=SURFACE,
                         neck_types=np.arange(14) % 3, neck_m0=m0, neck_d0=d0, neck_scale=0.8,
                         neck_cutoff=3.2, threads=True)
    atoms = Atoms("C14", positions=x)
    atoms.set_velocities(rng.normal(scale=0.01, size=x.shape))
    bonds = HarmonicBond([(i, i + 1) for i in range(13)], k=5.0,
                         r0=np.linalg.norm(np.diff(x, axis=0), axis=1))
    sim = Simulation(atoms, [Subsystem(bonds, 0.7 * units.fs), Subsystem(gb, 1.9 * units.fs)])
    sim.run(20 * units.fs)
    sim.save_checkpoint(tmp_path / "gb.npz")
    sim.run(30 * units.fs)
    again = Simulation.from_checkpoint(tmp_path / "gb.npz")
    rebuilt = again.subsystems[1].potential
    assert isinstance(rebuilt, GeneralizedBorn) and rebuilt is not gb and rebuilt.threads
    assert np.array_equal(rebuilt.neck_m0, m0) and np.array_equal(rebuilt.model[2], model[2])
    again.run(30 * units.fs)
    assert np.array_equal(again.get_positions(), sim.get_positions())
    assert np.array_equal(again.get_velocities(), sim.get_velocities())


def test_periodic_box_takes_the_minimum_image():
    x, q, radii, scales = cluster()
    box = np.array([9.0, 9.5, 10.0])
    gb = GeneralizedBorn(q, radii, scales, cutoff=4.4, coulomb=KE, surface_energy=SURFACE,
                         solvent_dielectric=78.5)
    moved = x + np.array([[9.0, 0.0, 0.0]] * 7 + [[0.0, -9.5, 10.0]] * 7)  # whole images
    e, f = gb.evaluate(x, box)
    e2, f2 = gb.evaluate(moved, box)
    e_ref, _ = numpy_gb(x, q, radii, scales, "OBC2", cutoff=4.4, box=box)
    assert abs(e - e_ref) < 1e-12 * abs(e_ref)
    assert abs(e2 - e) < 1e-12 * abs(e) and np.abs(f2 - f).max() < 1e-12 * np.abs(f).max()
    e_open, _ = gb.evaluate(moved, np.zeros(3))
    assert abs(e_open - e) > 1e-6 * abs(e)  # the box made the difference
    with pytest.raises(InputError, match="without a cutoff is for open boundaries"):
        Simulation(Atoms("H14", positions=x, cell=box, pbc=True),
                   [Subsystem(GeneralizedBorn(q, radii, scales), 1.0)])
    with pytest.raises(InputError, match="exceeds half the shortest box length"):
        Simulation(Atoms("H14", positions=x, cell=box, pbc=True),
                   [Subsystem(GeneralizedBorn(q, radii, scales, cutoff=4.8), 1.0)])


def test_bad_parameters_are_refused_by_name():
    with pytest.raises(InputError, match="atom 1: radius 0.05 Å must exceed the offset"):
        GeneralizedBorn([0.1, 0.2], [1.5, 0.05], [0.8, 0.8])
    with pytest.raises(InputError, match="model must be one of"):
        GeneralizedBorn([0.1], [1.5], [0.8], model="GBn")
    with pytest.raises(InputError, match=r"scales\[0\] = nan is not finite"):
        GeneralizedBorn([0.1], [1.5], [np.nan])
    with pytest.raises(InputError, match="a neck needs neck_types, neck_m0 and neck_d0"):
        GeneralizedBorn([0.1], [1.5], [0.8], neck_types=[0])
    with pytest.raises(InputError, match=r"neck_m0 and neck_d0 must be \(T, T\) tables for "
                                         r"the neck types 0..3"):
        GeneralizedBorn([0.1, 0.1], [1.5, 1.5], [0.8, 0.8], neck_types=[0, 3],
                        neck_m0=np.ones((2, 2)), neck_d0=np.ones((2, 2)))
    with pytest.raises(InputError, match="has 2 charges for 3 atoms"):
        Simulation(Atoms("H3", positions=np.eye(3) * 3),
                   [Subsystem(GeneralizedBorn([0.1, 0.2], [1.5, 1.5], [0.8, 0.8]), 1.0)])


def test_avi_run_conserves_momenta_with_incommensurate_steps():
    """GB is invariant under translations and rotations (no cutoff, open space): the AVI
    keeps both momenta to round-off with the solvation on a step incommensurate with the
    bonds', a chain of bonds along the cluster holding it together."""
    x, q, radii, scales = cluster()
    atoms = Atoms("C14", positions=x)
    rng = np.random.default_rng(5)
    atoms.set_velocities(rng.normal(scale=0.01, size=x.shape))
    bonds = HarmonicBond([(i, i + 1) for i in range(13)], k=5.0,
                         r0=np.linalg.norm(np.diff(x, axis=0), axis=1))
    gb = GeneralizedBorn(q, radii, scales, coulomb=KE, surface_energy=SURFACE)
    sim = Simulation(atoms, [Subsystem(bonds, 0.7 * units.fs),
                             Subsystem(gb, 1.9 * units.fs)])
    m = sim.masses[:, None]

    def momenta():
        xs, vs = sim.get_positions(), sim.get_velocities()
        return (m * vs).sum(axis=0), (m * np.cross(xs, vs)).sum(axis=0)

    p0, l0 = momenta()
    sim.run(200 * units.fs)
    p1, l1 = momenta()
    assert np.abs(sim.get_positions() - x).max() > 0.1
    assert np.abs(p1 - p0).max() < 1e-12 and np.abs(l1 - l0).max() < 1e-11, (p1 - p0, l1 - l0)


# ---- against OpenMM -------------------------------------------------------------------------

openmm_missing = "openmm is not installed (pip install .[test])"


def _openmm():
    return pytest.importorskip("openmm", reason=openmm_missing)


def peptide():
    """The villin headpiece of OpenMM's test.pdb without its water and ions (582 atoms)."""
    openmm = _openmm()
    from openmm import app

    pdb = app.PDBFile(os.path.join(os.path.dirname(openmm.__file__), "app", "data",
                                   "test.pdb"))
    modeller = app.Modeller(pdb.topology, pdb.positions)
    modeller.delete([r for r in modeller.topology.residues()
                     if r.name.upper() in ("HOH", "CL", "NA")])
    return modeller.topology, modeller.positions


def _reference(system, positions, integrator=None):
    openmm = _openmm()
    ctx = openmm.Context(system, integrator or openmm.VerletIntegrator(1e-3),
                         openmm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(positions)
    return ctx


@pytest.mark.parametrize("xml,options", [
    (("amber99sb.xml", "amber99_obc.xml"), {}),
    (("amber99sb.xml", "amber99_obc.xml"), {"cutoff": 1.5}),
    (("amber14-all.xml", "implicit/obc2.xml"), {}),
    (("amber14-all.xml", "implicit/obc1.xml"), {"kappa": 0.8}),
    (("amber14-all.xml", "implicit/hct.xml"), {"cutoff": 1.5}),
    (("amber14-all.xml", "implicit/gbn.xml"), {}),
    (("amber14-all.xml", "implicit/gbn2.xml"), {"cutoff": 1.5})])
def test_gb_forces_equal_openmm_reference(xml, options):
    """The GB force alone, each form: energy and forces equal OpenMM Reference's to 1e-12."""
    _openmm()
    from openmm import app, unit

    from avimd.forcefield import KJ_PER_MOL, from_openmm

    top, pos = peptide()
    kw = {}
    if "cutoff" in options:
        kw = dict(nonbondedMethod=app.CutoffNonPeriodic,
                  nonbondedCutoff=options["cutoff"] * unit.nanometer)
    if "kappa" in options:
        kw["implicitSolventKappa"] = options["kappa"] / unit.nanometer
    system = app.ForceField(*xml).createSystem(top, **kw)
    atoms, subs = from_openmm(system, pos, 1.0, topology=top)
    (k, force), = [(k, f) for k, f in enumerate(system.getForces())
                   if "GB" in type(f).__name__]
    for g, f in enumerate(system.getForces()):
        f.setForceGroup(g)
    state = _reference(system, pos).getState(getEnergy=True, getForces=True, groups={k})
    e_ref = state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole) * KJ_PER_MOL
    f_ref = state.getForces(asNumpy=True)._value * KJ_PER_MOL / 10
    sub, = [s for s in subs if s.name == type(force).__name__]
    assert isinstance(sub.potential, GeneralizedBorn)
    e, f = sub.potential.evaluate(atoms.positions, np.zeros(3))
    rms = np.sqrt((f_ref ** 2).mean())
    assert abs(e - e_ref) < 1e-12 * abs(e_ref), (e, e_ref)  # measured 5e-14 to 3e-13
    assert np.abs(f - f_ref).max() < 1e-12 * rms  # measured 3e-14


def test_velocity_verlet_with_obc2_matches_openmm_verlet_integrator():
    """amber14 with implicit/obc2.xml, no cutoff: every part on 1 fs (velocity Verlet) against
    OpenMM's VerletIntegrator (leapfrog from v(-h/2)) without its CMMotionRemover, 20 steps:
    equal to round-off, the whole force field's forces being OpenMM's."""
    _openmm()
    from openmm import app

    from avimd.forcefield import from_openmm
    from test_virtual_sites import verlet_against_openmm

    top, pos = peptide()
    system = app.ForceField("amber14-all.xml", "implicit/obc2.xml").createSystem(top)
    h = 1.0 * units.fs
    atoms, subs = from_openmm(system, pos, h, topology=top)
    moved, diff = verlet_against_openmm(system, atoms, subs, h, 20, seed=0, speed=0.005,
                                        rigid=False)
    assert moved > 0.02
    assert diff < 1e-11, (diff, moved)  # measured 2.3e-13 Å


def test_config_runs_and_compares_implicit_solvent_plans(tmp_path):
    """[system] openmm with implicit/obc2.xml and NoCutoff: the solvation is a part of its own
    (CustomGBForce), which an AVI plan puts on a step of its own; momentum stays (no cutoff,
    no box)."""
    _openmm()
    from openmm import app

    from avimd.compare import compare
    from avimd.config import Config

    top, pos = peptide()
    bonded = "HarmonicBondForce = 1.0, HarmonicAngleForce = 1.0, PeriodicTorsionForce = 1.0"
    pdb = tmp_path / "villin_peptide.pdb"
    with open(pdb, "w") as out:
        app.PDBFile.writeFile(top, pos, out)
    text = f"""
[system]
openmm = {{ pdb = "{pdb}", forcefield = ["amber14-all.xml", "implicit/obc2.xml"], \
nonbonded = "NoCutoff", constraints = "HBonds", dt_fs = 1.0 }}
[velocities]
temperature_K = 300.0
seed = 4
[run]
duration_ps = 0.006
sync_fs = 2.0
[compare]
duration_ps = 0.006
sample_fs = 2.0
plans = [
  {{ name = "VV 1", dt_fs = {{ {bonded}, NonbondedForce = 1.0, CustomGBForce = 1.0 }} }},
  {{ name = "AVI GB 1.5", dt_fs = {{ {bonded}, NonbondedForce = 1.0, CustomGBForce = 1.5 }} }},
]
"""
    cfg = Config.from_string(text, base=tmp_path)
    sim = cfg.prepare()[0]
    assert "CustomGBForce" in sim.names
    # salt (createSystem's implicitSolventKappa): the Debye screening, OpenMM's energy
    from openmm import unit

    from avimd.forcefield import KJ_PER_MOL
    from avimd.config import ConfigError

    salted = Config.from_string(text.replace('dt_fs = 1.0 }', 'dt_fs = 1.0, kappa_per_nm = 0.927 }',
                                             1), base=tmp_path).prepare()[0]
    gb = salted.subsystems[salted.names.index("CustomGBForce")].potential
    assert gb.kappa == pytest.approx(0.0927, rel=1e-12)  # [1/Å]
    system = app.ForceField("amber14-all.xml", "implicit/obc2.xml").createSystem(
        top, constraints=app.HBonds, implicitSolventKappa=0.927 / unit.nanometer)
    k = next(i for i, f in enumerate(system.getForces()) if "GB" in type(f).__name__)
    system.getForce(k).setForceGroup(31)
    ctx = _reference(system, salted.get_positions() / 10)
    e_ref = ctx.getState(getEnergy=True, groups={31}).getPotentialEnergy().value_in_unit(
        unit.kilojoule_per_mole) * KJ_PER_MOL
    assert gb.evaluate(salted.get_positions(), np.zeros(3))[0] == pytest.approx(e_ref,
                                                                               rel=1e-12)
    with pytest.raises(ConfigError, match=r"system.openmm.kappa_per_nm"):
        Config.from_string(text.replace('dt_fs = 1.0 }', 'dt_fs = 1.0, kappa_per_nm = "high" }',
                                        1), base=tmp_path).prepare()
    assert isinstance(sim.subsystems[sim.names.index("CustomGBForce")].potential,
                      GeneralizedBorn)
    rows = compare(cfg)
    assert [r["plan"] for r in rows] == ["VV 1", "AVI GB 1.5"]
    assert rows[1]["force_evaluations"]["CustomGBForce"] < \
        rows[0]["force_evaluations"]["CustomGBForce"]
    assert all(r["energy_std"] < 0.05 for r in rows), [r["energy_std"] for r in rows]


def test_gb_forms_avimd_does_not_compile_are_refused_by_name():
    """GBn2 with its neck scale changed, GBn with a per-particle parameter more and a
    CustomGBForce of the user's: refused, naming what they have; a periodic GB force whose
    cutoff exceeds half its box likewise (when the run is built)."""
    openmm = _openmm()
    from openmm import app, unit

    from avimd.forcefield import from_openmm

    top, pos = peptide()
    system = app.ForceField("amber14-all.xml", "implicit/gbn2.xml").createSystem(top)
    gb = next(f for f in system.getForces() if isinstance(f, openmm.CustomGBForce))
    name, expression, kind = gb.getComputedValueParameters(0)
    gb.setComputedValueParameters(0, name, expression.replace("Ivdw+neckScale*Ineck",
                                                              "Ivdw+2*neckScale*Ineck"), kind)
    with pytest.raises(InputError, match=r"CustomGBForce with the descreening sum I = "
                                         r"'Ivdw\+2\*neckScale.*implicit/hct.xml.*gbn2.xml"):
        from_openmm(system, pos, 1.0)
    system = app.ForceField("amber14-all.xml", "implicit/gbn.xml").createSystem(top)
    gb = next(f for f in system.getForces() if isinstance(f, openmm.CustomGBForce))
    gb.addPerParticleParameter("extra")
    for i in range(gb.getNumParticles()):
        gb.setParticleParameters(i, list(gb.getParticleParameters(i)) + [0.0])
    with pytest.raises(InputError, match=r"per-particle parameters \['charge', 'or', 'sr', "
                                         r"'radindex', 'extra'\]"):
        from_openmm(system, pos, 1.0)
    system = openmm.System()
    for _ in range(2):
        system.addParticle(1.0)
    gb = openmm.CustomGBForce()
    for name in ("charge", "or", "sr"):
        gb.addPerParticleParameter(name)
    gb.addComputedValue("I", "step(r+sr2-or1)*r", openmm.CustomGBForce.ParticlePairNoExclusions)
    gb.addComputedValue("B", "1/(1/or-I)", openmm.CustomGBForce.SingleParticle)
    gb.addEnergyTerm("charge^2/B", openmm.CustomGBForce.SingleParticle)
    for _ in range(2):
        gb.addParticle([0.1, 0.15, 0.12])
    system.addForce(gb)
    with pytest.raises(InputError, match=r"force #0 is a CustomGBForce with the descreening "
                                         r"sum I = 'step\(r\+sr2-or1\)\*r'"):
        from_openmm(system, np.eye(2, 3), 1.0)
    system = openmm.System()
    system.addParticle(1.0)
    obc = openmm.GBSAOBCForce()
    obc.addParticle(0.1, 0.15, 0.8)
    obc.setNonbondedMethod(openmm.GBSAOBCForce.CutoffPeriodic)
    obc.setCutoffDistance(1.2 * unit.nanometer)
    system.addForce(obc)  # (in OpenMM's default box, 2 nm)
    atoms, subs = from_openmm(system, np.zeros((1, 3)), 1.0)
    with pytest.raises(InputError, match="GBSAOBCForce.*cutoff 12 Å exceeds half the "
                                         "shortest box length"):
        Simulation(atoms, subs)
