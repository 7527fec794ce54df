"""Virtual sites (potentials.VirtualSites): TIP4P-Ew water imported from OpenMM equals OpenMM's
Reference platform per force and under its VerletIntegrator; rigid TIP4P-Ew runs on SETTLE
with its M sites placed in every report and file; a two-parent site under an asynchronous
plan conserves both momenta to round-off; checkpoints rebuild the wrapper; what avimd does
not place is refused by name."""

import numpy as np
import pytest
from ase import units

from avimd import InputError, Simulation, Subsystem
from potentials import LJCoulomb, VirtualSites

openmm = pytest.importorskip("openmm", reason="OpenMM is not installed")
from openmm import app  # noqa: E402
from openmm import unit as u  # noqa: E402

from avimd.forcefield import from_openmm  # noqa: E402
from test_forcefield import openmm_parts, reference_context  # noqa: E402

NM_PER_PS = 10.0 / (1000 * units.fs)  # Å / ASE time in one nm/ps


def tip4pew_box(rigid, tol=5e-4, model="tip4pew", xml="amber14/tip4pew.xml"):
    """About 180 TIP4P-Ew (or ``model``) waters in a 1.8 nm box (OpenMM's Modeller), PME with
    a 0.7 nm cutoff, relaxed by OpenMM's minimizer (the Modeller's box clashes across its
    edges), the sites placed by OpenMM (rigid: on the constraints)."""
    ff = app.ForceField(xml)
    modeller = app.Modeller(app.Topology(), [])
    modeller.addSolvent(ff, model=model, boxSize=openmm.Vec3(1.8, 1.8, 1.8) * u.nanometer)
    system = ff.createSystem(modeller.topology, nonbondedMethod=app.PME,
                             nonbondedCutoff=0.7 * u.nanometer, rigidWater=rigid,
                             ewaldErrorTolerance=tol)
    ctx = reference_context(system, modeller.positions)
    openmm.LocalEnergyMinimizer.minimize(ctx, 10.0, 100)
    if rigid:
        ctx.applyConstraints(1e-12)
    ctx.computeVirtualSites()
    pos = ctx.getState(getPositions=True).getPositions(asNumpy=True)._value
    return system, modeller.topology, pos


def test_tip4pew_equals_openmm_reference_per_force():
    """Energies and forces of each force against OpenMM's Reference platform: the M sites'
    forces folded onto O and H as OpenMM distributes them (OpenMM's rows for the sites keep
    the undistributed force; avimd's read 0)."""
    system, top, pos = tip4pew_box(rigid=False, tol=1e-6)
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs, topology=top)
    sites = np.array([i for i in range(system.getNumParticles()) if system.isVirtualSite(i)])
    assert len(sites) == 178 and (atoms.get_masses()[sites] == 0).all()
    assert (atoms.numbers[sites] == 0).all()
    assert {type(s.potential).__name__ for s in subs if s.name.startswith("Nonbonded")} == \
        {"VirtualSites"}
    ref = openmm_parts(system, pos)
    x = atoms.get_positions()
    box = np.diag(atoms.cell.array).copy()
    real = np.setdiff1d(np.arange(len(atoms)), sites)
    for label in ("NonbondedForce", "HarmonicBondForce", "HarmonicAngleForce"):
        parts = [s for s in subs if s.name.split(".")[0] == label]
        e = sum(s.potential.evaluate(x, box)[0] for s in parts)
        f = sum(s.potential.evaluate(x, box)[1] for s in parts)
        e0, f0 = ref[label]
        rms = np.sqrt((f0[real] ** 2).sum(axis=1).mean())
        assert abs(e - e0) < 1e-9 * abs(e0), (label, e, e0)
        assert np.abs(f[real] - f0[real]).max() < 1e-7 * rms, label
        assert not f[sites].any()
    # the imported parts as one ASE calculator (EwaldSum's wrapper was refused as having no
    # kernel); no stress with sites, said by name
    from avimd import PotentialCalculator

    atoms.calc = PotentialCalculator(subs)
    total = sum(ref[k][0] for k in ref if k != "CMMotionRemover")
    assert abs(atoms.get_potential_energy() - total) < 1e-9 * abs(total)
    with pytest.raises(InputError, match="VirtualSites has no virial .*virtual sites"):
        atoms.get_stress()


def verlet_against_openmm(system, atoms, subs, h, steps, seed, speed, rigid):
    """``(moved, difference)`` [Å]: ``steps`` of velocity Verlet on ``h`` from random
    velocities (the sites at rest), avimd against OpenMM's VerletIntegrator (Reference, from
    v(-h/2) as leapfrog takes it, its CMMotionRemover removed as avimd drops it; with
    ``rigid`` both SETTLE to 1e-10)."""
    sites = atoms.get_masses() == 0
    v = np.random.default_rng(seed).normal(scale=speed, size=(len(atoms), 3))
    v[sites] = 0.0
    atoms.set_velocities(v)
    sim = Simulation(atoms, subs)
    for k in reversed(range(system.getNumForces())):
        if isinstance(system.getForce(k), openmm.CMMotionRemover):
            system.removeForce(k)
    x0, v0 = sim.get_positions(), sim.get_velocities()
    a0 = np.zeros_like(x0)
    a0[~sites] = sim.get_forces()[~sites] / sim.masses[~sites, None]
    sim.run(steps * h)
    integrator = openmm.VerletIntegrator(h / (1000 * units.fs))
    integrator.setConstraintTolerance(1e-10)
    ctx = reference_context(system, x0 / 10, integrator)
    ctx.setVelocities((v0 - 0.5 * h * a0) / NM_PER_PS)
    if rigid:
        ctx.applyVelocityConstraints(1e-10)
    integrator.step(steps)
    x = ctx.getState(getPositions=True).getPositions(asNumpy=True)._value * 10
    return np.abs(x - x0)[~sites].max(), np.abs(sim.get_positions() - x).max()


def test_velocity_verlet_with_sites_matches_openmm_verlet_integrator():
    """Flexible TIP4P-Ew, 10 steps of 0.5 fs, every part on one step, against OpenMM's
    VerletIntegrator: equal to round-off, the sites too (OpenMM places them)."""
    system, top, pos = tip4pew_box(rigid=False)
    h = 0.5 * units.fs
    atoms, subs = from_openmm(system, pos, h, topology=top)
    sites = atoms.get_masses() == 0
    assert Simulation(atoms, subs).degrees_of_freedom == 3 * int((~sites).sum())
    moved, difference = verlet_against_openmm(system, atoms, subs, h, 10, seed=1, speed=0.005,
                                              rigid=False)
    assert moved > 0.01 and difference < 1e-10  # measured 2e-14 Å


def test_tip5p_out_of_plane_sites_equal_openmm_reference_and_its_verlet_integrator():
    """TIP5P's two lone pairs (OpenMM's OutOfPlaneSite, x_a + w_b d_b + w_c d_c + w_x d_b x
    d_c): energies and forces on the atoms against OpenMM's Reference platform, and rigid
    TIP5P on SETTLE under velocity Verlet against OpenMM's VerletIntegrator with its
    constraints (SETTLE both; their tolerances bound the agreement)."""
    system, top, pos = tip4pew_box(rigid=True, tol=1e-6, model="tip5p", xml="tip5p.xml")
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs, topology=top)
    sites = atoms.get_masses() == 0
    wrapper = next(s.potential for s in subs if isinstance(s.potential, VirtualSites))
    assert sites.sum() == 2 * (len(atoms) // 5) and np.abs(wrapper.weights[:, 3]).min() > 0
    ref = openmm_parts(system, pos)
    x = atoms.get_positions()
    box = np.diag(atoms.cell.array).copy()
    e = sum(s.potential.evaluate(x, box)[0] for s in subs)
    f = sum(s.potential.evaluate(x, box)[1] for s in subs)
    e0, f0 = ref["NonbondedForce"]
    rms = np.sqrt((f0[~sites] ** 2).sum(axis=1).mean())
    assert abs(e - e0) < 1e-9 * abs(e0)
    assert np.abs(f[~sites] - f0[~sites]).max() < 1e-7 * rms
    # dynamics: 10 steps of 1 fs with both codes' SETTLE
    moved, difference = verlet_against_openmm(system, atoms, subs, 1.0 * units.fs, 10, seed=4,
                                              speed=0.004, rigid=True)
    assert moved > 0.01 and difference < 1e-6  # measured 5e-8 Å


def test_rigid_tip4pew_runs_on_settle_with_its_sites_placed(tmp_path):
    """Rigid TIP4P-Ew (SETTLE on O-H-H, M massless): 6 degrees of freedom a water, the energy
    held over 100 fs of 1 fs, each M where its weights put it in the reports, the trajectory
    and the H5MD file (mass 0 there), and a checkpoint rebuilt from its data continues bit for
    bit."""
    from ase.io import read

    import h5py

    from avimd.io.h5md import H5MDWriter

    system, top, pos = tip4pew_box(rigid=True)
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs, topology=top)
    sites = np.flatnonzero(atoms.get_masses() == 0)
    wrapper = next(s.potential for s in subs if isinstance(s.potential, VirtualSites))
    rng = np.random.default_rng(2)
    v = rng.normal(scale=0.003, size=(len(atoms), 3))
    v[sites] = 0.0
    atoms.set_velocities(v)
    sim = Simulation(atoms, subs)
    assert sim.degrees_of_freedom == 6 * len(sites)
    e0 = sim.total_energy()
    writer = H5MDWriter(tmp_path / "w.h5md", sim, overwrite=True)
    frames = []
    for _ in range(10):
        sim.run(10 * units.fs)
        writer.write()
        frames.append(sim.get_atoms())
    writer.close()
    assert abs(sim.total_energy() - e0) < 0.01 * sim.kinetic_energy()

    def placed(x):
        w, p = wrapper.weights, wrapper.parents
        return (w[:, :1] * x[p[:, 0]] + w[:, 1:2] * x[p[:, 1]] + w[:, 2:3] * x[p[:, 2]])

    x = sim.get_positions()
    moved = np.abs(x[sites] - pos[sites] * 10).max()
    assert moved > 0.01 and np.abs(x[wrapper.sites] - placed(x)).max() < 1e-12
    assert not sim.get_velocities()[sites].any() and not sim.get_forces()[sites].any()
    with h5py.File(tmp_path / "w.h5md", "r") as f:
        xs = f["particles/trajectory/position/value"][-1]
        masses = f["particles/trajectory/mass"][...]
    assert np.abs(xs - x).max() < 1e-12 and (masses[sites] == 0).all()
    from ase.io import write

    write(tmp_path / "w.traj", frames)
    last = read(tmp_path / "w.traj")
    assert np.abs(last.positions[wrapper.sites] - placed(last.positions)).max() < 1e-12
    # avimd check counts the massless sites as at rest (ASE's p / m reads 0 / 0 there)
    from avimd.diagnostics import read_series

    for path in (tmp_path / "w.traj", tmp_path / "w.h5md"):
        energy = read_series(str(path))[1]["total_energy"]
        assert np.isfinite(energy).all() and np.isclose(energy[-1], sim.total_energy(),
                                                         rtol=1e-9), path
    sim.save_checkpoint(tmp_path / "c.npz")
    sim.run(20 * units.fs)
    back = Simulation.from_checkpoint(tmp_path / "c.npz")  # the wrapper rebuilt from data
    assert type(back.subsystems[0].potential).__name__ == "VirtualSites"
    back.run(20 * units.fs)
    assert np.array_equal(back.get_positions(), sim.get_positions())


def two_parent_site_system():
    """Two charged dimers whose charge sits on a site between their atoms (OpenMM's
    TwoParticleAverageSite, weights 0.3 and 0.7) and a fifth atom, no cutoff."""
    system = openmm.System()
    for mass in (12.0, 16.0, 0.0, 12.0, 16.0, 0.0, 14.0):
        system.addParticle(mass)
    system.setVirtualSite(2, openmm.TwoParticleAverageSite(0, 1, 0.3, 0.7))
    system.setVirtualSite(5, openmm.TwoParticleAverageSite(3, 4, 0.3, 0.7))
    nb = openmm.NonbondedForce()
    nb.setNonbondedMethod(openmm.NonbondedForce.NoCutoff)
    for q, sig, eps in ((0.0, 0.3, 0.4), (0.0, 0.3, 0.4), (0.8, 0.1, 0.0),
                        (0.0, 0.3, 0.4), (0.0, 0.3, 0.4), (-0.5, 0.1, 0.0), (-0.3, 0.32, 0.5)):
        nb.addParticle(q, sig, eps)
    for a, b in ((0, 1), (0, 2), (1, 2), (3, 4), (3, 5), (4, 5)):
        nb.addException(a, b, 0.0, 0.1, 0.0)
    system.addForce(nb)
    bonds = openmm.HarmonicBondForce()
    bonds.addBond(0, 1, 0.12, 2.0e5)
    bonds.addBond(3, 4, 0.12, 2.0e5)
    system.addForce(bonds)
    pos = np.array([[0.0, 0.0, 0.0], [0.12, 0.0, 0.0], [0.0, 0.0, 0.0],
                    [0.4, 0.3, 0.1], [0.4, 0.42, 0.1], [0.0, 0.0, 0.0], [0.1, 0.5, 0.4]])
    ctx = reference_context(system, pos)
    ctx.computeVirtualSites()
    return system, ctx.getState(getPositions=True).getPositions(asNumpy=True)._value


def test_a_two_parent_site_equals_openmm_and_conserves_both_momenta():
    system, pos = two_parent_site_system()
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs)
    ref = openmm_parts(system, pos)
    x = atoms.get_positions()
    nonbonded = [s for s in subs if s.name.startswith("NonbondedForce")]
    e = sum(s.potential.evaluate(x, np.zeros(3))[0] for s in nonbonded)
    f = sum(s.potential.evaluate(x, np.zeros(3))[1] for s in nonbonded)
    e0, f0 = ref["NonbondedForce"]
    real = [0, 1, 3, 4, 6]
    assert abs(e0) > 0.1 and abs(e - e0) < 1e-12 * abs(e0)
    assert np.abs(f[real] - f0[real]).max() < 1e-11 * np.abs(f0[real]).max()
    # the AVI proper: the parts on incommensurate steps; the sites' map commutes with
    # translations and rotations, so both momenta stay put to round-off
    steps = {"HarmonicBondForce": 0.37 * units.fs, "NonbondedForce.direct": 1.1 * units.fs,
             "NonbondedForce.exceptions": 0.9 * units.fs}
    atoms, subs = from_openmm(system, pos, {k: v for k, v in steps.items()
                                            if k in [s.name for s in subs]})
    rng = np.random.default_rng(3)
    v = rng.normal(scale=0.01, size=(7, 3))
    v[[2, 5]] = 0.0
    atoms.set_velocities(v)
    sim = Simulation(atoms, subs)
    p0, l0 = sim.linear_momentum(), sim.angular_momentum()
    sim.run(300 * units.fs)
    assert np.abs(sim.get_positions() - x).max() > 0.1
    assert np.abs(sim.linear_momentum() - p0).max() < 1e-12
    assert np.abs(sim.angular_momentum() - l0).max() < 1e-11
    assert "linear_momentum" not in sim.not_conserved


def test_what_avimd_does_not_place_is_refused_by_name():
    system, pos = two_parent_site_system()
    system.setVirtualSite(2, openmm.TwoParticleAverageSite(0, 1, 0.3, 0.8))
    with pytest.raises(InputError, match=r"virtual site 2's weights \[0.3, 0.8"):
        from_openmm(system, pos, 1.0)
    system.setVirtualSite(2, openmm.LocalCoordinatesSite(
        0, 1, 6, openmm.Vec3(1, 0, 0), openmm.Vec3(-1, 1, 0), openmm.Vec3(-1, 0, 1),
        openmm.Vec3(0.1, 0.0, 0.0)))
    with pytest.raises(InputError, match="particle 2 is a virtual site of kind "
                                         "LocalCoordinatesSite"):
        from_openmm(system, pos, 1.0)
    lj = LJCoulomb(np.zeros(3), np.full(3, 3.0), np.full(3, 0.01), method="nocutoff")
    bad = [(([2], [[0, 1, -1]], [[0.5, 0.6, 0.0]]), "must be finite and sum to 1"),
           (([2], [[0, 2, -1]], [[0.5, 0.5, 0.0]]), "must be distinct real atoms"),
           (([2, 2], [[0, 1, -1]] * 2, [[0.5, 0.5, 0.0]] * 2), "listed twice")]
    for args, message in bad:
        with pytest.raises(InputError, match=message):
            VirtualSites(lj, *args)
    from ase import Atoms

    atoms = Atoms("ArArX", positions=[[0, 0, 0], [3.5, 0, 0], [0, 0, 0]],
                  masses=[40.0, 40.0, 0.0])
    with pytest.raises(InputError, match=r"particle 2 \(X\) has mass 0.0; .*0 only for a virtual"):
        Simulation(atoms, [Subsystem(lj, units.fs)])
    wrapped = VirtualSites(lj, [2], [[0, 1, -1]], [[0.5, 0.5, 0.0]])
    sim = Simulation(atoms, [Subsystem(wrapped, units.fs)])
    assert np.allclose(sim.get_positions()[2], [1.75, 0, 0])


def test_an_avi_logfile_counts_the_sites_as_at_rest(tmp_path):
    """ASE's MDLogger reads the kinetic energy as sum p^2 / m (0 / 0 at a massless site) and
    counts 3 degrees of freedom a site: the AVI's logfile gives it the atoms as avimd counts
    them, so the logged temperature is the simulation's."""
    from ase import Atoms

    from avimd import AVI

    charged = LJCoulomb([0.3, -0.3, 0.0, 0.5, -0.5], np.full(5, 3.0),
                        [0.01, 0.01, 0.0, 0.01, 0.01], method="nocutoff")
    atoms = Atoms("ArArXArAr", positions=[[0, 0, 0], [3.6, 0, 0], [0, 0, 0], [0, 4.0, 0],
                                          [3.6, 4.2, 0.5]], masses=[40.0, 40.0, 0.0, 40.0, 40.0])
    atoms.set_velocities(np.random.default_rng(5).normal(0, 0.002, (5, 3)) *
                         [[1], [1], [0], [1], [1]])
    wrapped = VirtualSites(charged, [2], [[0, 1, -1]], [[0.5, 0.5, 0.0]])
    with pytest.warns(UserWarning, match="Zero mass"):  # (ASE's own, for any massless atom)
        dyn = AVI(atoms, units.fs, subsystems=[Subsystem(wrapped, units.fs)],
                  logfile=str(tmp_path / "md.log"), loginterval=5)
    dyn.run(10)
    dyn.close()
    rows = np.loadtxt(tmp_path / "md.log", skiprows=1)
    assert np.isfinite(rows).all() and len(rows) == 3
    # (the log's precision: 4 decimals of eV, 1 of K)
    assert abs(rows[-1, 3] - dyn.sim.kinetic_energy()) <= 5.1e-5
    assert dyn.sim.temperature() > 1.0 and abs(rows[-1, 4] - dyn.sim.temperature()) <= 0.051
    assert np.isclose(dyn.atoms.positions[2], atoms.positions[:2].mean(axis=0)).all()
