"""ASE integration: AVI as a MolecularDynamics, ASE calculators as subsystems, and the project's
potentials as an ASE calculator, all checked against ASE itself."""

import numpy as np
import pytest
from ase import units
from ase.build import bulk
from ase.calculators.emt import EMT
from ase.calculators.fd import calculate_numerical_forces
from ase.calculators.lj import LennardJones as AseLJ
from ase.io import read
from ase.md.verlet import VelocityVerlet
from ase.optimize import BFGS

from avimd import AVI, InputError, Simulation, Subsystem
from avimd.calculator import PotentialCalculator
from potentials import ASECalculator, HarmonicBond, LennardJones

from conftest import ARGON, lj_cluster


class CountingEMT(EMT):
    calls = 0

    def calculate(self, *args, **kwargs):
        CountingEMT.calls += 1
        super().calculate(*args, **kwargs)


def copper(seed=0):
    atoms = bulk("Cu", cubic=True).repeat((2, 2, 2))
    atoms.rattle(0.05, seed=seed)
    atoms.set_velocities(np.random.default_rng(seed).normal(scale=0.01, size=(len(atoms), 3)))
    return atoms


def test_avi_with_ase_calculator_matches_velocity_verlet_step_by_step(tmp_path):
    dt = 5 * units.fs
    ref = copper()
    ref.calc = EMT()
    ours = copper()
    CountingEMT.calls = 0
    ours.calc = CountingEMT()
    vv = VelocityVerlet(ref, timestep=dt)
    dyn = AVI(ours, timestep=dt, trajectory=str(tmp_path / "md.traj"),
              logfile=str(tmp_path / "md.log"))
    for _ in range(15):
        vv.run(1)
        dyn.run(1)
        assert np.allclose(ours.positions, ref.positions, rtol=0, atol=1e-12)
        assert np.allclose(ours.get_momenta(), ref.get_momenta(), rtol=0, atol=1e-12)
        assert np.isclose(ours.get_potential_energy(), ref.get_potential_energy(), atol=1e-10)
    # one force evaluation per step (and one at t = 0): nothing extra for logging or writing
    assert CountingEMT.calls == 15 + 1
    frames = read(tmp_path / "md.traj", index=":")
    assert len(frames) == 16
    assert np.allclose(frames[-1].positions, ref.positions, atol=1e-12)
    assert np.allclose(frames[-1].get_forces(), ref.get_forces(), atol=1e-10)
    log = (tmp_path / "md.log").read_text().splitlines()
    assert log[0].split()[:2] == ["Time[ps]", "Etot[eV]"] and len(log) == 17
    assert dyn.get_time() == pytest.approx(15 * dt)


def test_ase_calculator_on_a_subset_beside_compiled_subsystems():
    # LJ from ASE's own calculator on atoms 0..5 must equal avimd's LJ kernel on the same atoms
    atoms = lj_cluster(n_side=2)
    sub = list(range(6))
    ase_lj = ASECalculator(AseLJ(epsilon=ARGON["epsilon"], sigma=ARGON["sigma"], rc=8.0,
                                 smooth=False))
    bond = Subsystem(HarmonicBond([(5, 6), (6, 7)], 0.5, 3.9), 0.7 * units.fs, name="bond")
    a = Simulation(atoms, [Subsystem(ase_lj, 2.3 * units.fs, particles=sub, name="nb"), bond])
    b = Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2.3 * units.fs,
                                     particles=sub, name="nb"),
                           Subsystem(HarmonicBond([(5, 6), (6, 7)], 0.5, 3.9), 0.7 * units.fs,
                                     name="bond")])
    p0 = a.linear_momentum()
    a.run(400 * units.fs)
    b.run(400 * units.fs)
    assert np.allclose(a.get_positions(), b.get_positions(), rtol=0, atol=1e-10)
    assert np.allclose(a.get_velocities(), b.get_velocities(), rtol=0, atol=1e-12)
    assert np.abs(a.linear_momentum() - p0).max() < 1e-14
    assert a.force_evaluations == b.force_evaluations


def test_potential_calculator_passes_ases_numerical_force_check():
    atoms = bulk("Ar", "fcc", a=5.3, cubic=True).repeat(2)
    atoms.rattle(0.1, seed=1)
    atoms.calc = PotentialCalculator([LennardJones(cutoff=5.0, **ARGON)])
    f = atoms.get_forces()
    fd = calculate_numerical_forces(atoms, eps=1e-4)
    assert np.abs(f).max() > 1e-3
    assert np.allclose(f, fd, atol=1e-7)


def test_potential_calculator_drives_ase_optimizer_and_ase_md():
    atoms = lj_cluster(n_side=2)
    atoms.calc = PotentialCalculator([LennardJones(cutoff=8.0, **ARGON)])
    assert BFGS(atoms, logfile=None).run(fmax=1e-4, steps=500)
    assert np.abs(atoms.get_forces()).max() < 1e-4
    # ASE's own VelocityVerlet with our calculator = avimd with the same potential
    start = lj_cluster(n_side=2)
    ref = start.copy()
    ref.calc = PotentialCalculator(LennardJones(cutoff=8.0, **ARGON))
    VelocityVerlet(ref, timestep=4 * units.fs).run(50)
    sim = Simulation(start, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 4 * units.fs)])
    sim.run(50 * 4 * units.fs)
    assert np.allclose(sim.get_positions(), ref.positions, rtol=0, atol=1e-11)
    assert np.isclose(sim.potential_energy(), ref.get_potential_energy(), atol=1e-12)



def test_avi_runs_a_potential_calculators_potentials_compiled():
    """AVI(atoms, dt) on atoms whose calculator is a PotentialCalculator takes its potentials as
    compiled subsystems on dt (no Python per event): still ASE's VelocityVerlet with that
    calculator, and the potential's own list (rebuilt when due, not every step)."""
    bonds = [(0, 1), (2, 3)]
    start = lj_cluster(n_side=2)
    terms = [LennardJones(cutoff=8.0, **ARGON), HarmonicBond(bonds, k=0.5, r0=3.8)]
    ref = start.copy()
    ref.calc = PotentialCalculator(terms)
    VelocityVerlet(ref, timestep=4 * units.fs).run(50)
    atoms = start.copy()
    atoms.calc = PotentialCalculator(terms)
    dyn = AVI(atoms, 4 * units.fs)
    assert [type(s.potential) for s in dyn.sim.subsystems] == [LennardJones, HarmonicBond]
    assert all(s.dt == 4 * units.fs for s in dyn.sim.subsystems)
    dyn.run(50)
    assert np.allclose(atoms.positions, ref.positions, rtol=0, atol=1e-11)
    assert np.isclose(atoms.get_potential_energy(), ref.get_potential_energy(), atol=1e-12)
    assert 1 <= dyn.sim.neighbor_list_builds()["lennardjones0"] < 50


def test_potential_calculator_keeps_its_list_between_calls():
    """Driven by ASE's own VelocityVerlet, PotentialCalculator keeps each list potential's
    workspace from call to call: its list is rebuilt when the displacements call for it, not
    at every call, and every step's energy and forces equal a fresh evaluation's (and ASE's
    LJ calculator's, the stress too); a jump to another configuration and a change of the
    cell (a cell filter's or a barostat's step: the workspace kept, its list built again)
    are taken too."""
    atoms = bulk("Ar", "fcc", a=5.4, cubic=True).repeat(3)
    atoms.rattle(0.1, seed=2)
    atoms.set_velocities(np.random.default_rng(2).normal(0, 0.006, atoms.positions.shape))
    pot = LennardJones(cutoff=7.5, skin=0.4, **ARGON)
    calc = PotentialCalculator(pot)
    atoms.calc = calc
    peer = AseLJ(epsilon=ARGON["epsilon"], sigma=ARGON["sigma"], rc=7.5, smooth=False)
    box = np.diag(atoms.cell.array).copy()

    def agrees(step=None):
        e, f = pot.evaluate(atoms.positions, np.diag(atoms.cell.array).copy())
        assert np.isclose(atoms.get_potential_energy(), e, rtol=1e-13), step
        assert np.abs(atoms.get_forces() - f).max() < 1e-12 * np.abs(f).max(), step

    steps = []
    dyn = VelocityVerlet(atoms, timestep=10 * units.fs)
    dyn.attach(lambda: (agrees(dyn.nsteps), steps.append(dyn.nsteps)))
    dyn.run(60)
    assert len(steps) == 61
    builds = int(calc._kept[0]["iw"][2])
    assert 1 < builds < 30  # rebuilt when due, far from every call
    other = atoms.copy()
    other.calc = peer
    assert np.isclose(atoms.get_potential_energy(), other.get_potential_energy(), rtol=1e-12)
    ref = other.get_stress()  # the stress on the kept list too
    assert np.allclose(atoms.get_stress(), ref, rtol=0, atol=1e-11 * np.abs(ref).max())
    assert int(calc._kept[0]["iw"][2]) == builds
    atoms.positions = np.random.default_rng(5).uniform(0, box, atoms.positions.shape)
    agrees("jump")
    kept = calc._kept[0]["iw"]
    builds = int(kept[2])
    atoms.set_cell(atoms.cell.array * 1.02, scale_atoms=True)
    agrees("cell")
    # (the workspace kept, its list built again in the new cell: one build, no fresh arrays)
    assert calc._kept[0]["iw"] is kept and int(kept[2]) == builds + 1
    atoms.set_cell(atoms.cell.array * 0.93, scale_atoms=True)  # more pairs than it holds
    agrees("smaller cell")
    bad = atoms.copy()
    bad.positions[5, 1] = np.nan
    bad.calc = calc
    with pytest.raises(InputError, match=r"PotentialCalculator: particle 5 has a non-finite "
                                         r"position \[.*nan"):
        bad.get_forces()
    other = atoms.copy()
    other.calc = peer
    assert np.abs(atoms.get_forces() - other.get_forces()).max() < \
        1e-11 * np.abs(other.get_forces()).max()

def test_avi_needs_a_calculator_or_subsystems():
    atoms = lj_cluster(n_side=2)
    for bad, match in ((0.0, r"AVI: timestep = 0 ASE time units must be > 0"),
                       (-1.0, r"AVI: timestep = -1 ASE time units must be > 0"),
                       (float("nan"), r"AVI: timestep = nan is not finite"),
                       ("2", r"AVI: timestep must be a number .*got '2'"),
                       (None, r"AVI: timestep must be a number .*got None"),
                       (True, r"AVI: timestep must be a number .*got True")):
        with pytest.raises(InputError, match=match):  # named as AVI's, not a subsystem's
            AVI(atoms, bad, subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    with pytest.raises(InputError, match="no calculator and no subsystems"):
        AVI(atoms, 1.0)
    calc = PotentialCalculator(LennardJones(cutoff=8.0, **ARGON))
    atoms.calc = calc
    AVI(atoms, 1.0).run(1)  # leaves its published state on the atoms
    again = AVI(atoms, 0.5)  # runs the calculator the earlier one ran (it was refused)
    assert again._user_calc is calc
    again.run(2)
    assert again.sim.time == pytest.approx(1.0)
    # an earlier AVI of its own subsystems left no calculator to run
    dyn = AVI(atoms, 1.0, subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    dyn.run(1)
    with pytest.raises(InputError, match="the atoms' calculator is the state an earlier AVI "
                                         "of its own subsystems left on them"):
        AVI(atoms, 1.0)


def test_a_thermostat_alone_runs_beside_the_atoms_calculator():
    # AVI(atoms, dt, subsystems=[Langevin(...)]) on atoms with a calculator ran free particles
    # under the thermostat, silently (energy 0, forces 0): the calculator is the force, as in
    # ASE's Langevin(atoms, dt, ...)
    from avimd import Damping, Langevin

    def copper():
        atoms = bulk("Cu", cubic=True).repeat(2)
        atoms.rattle(0.05, seed=1)
        atoms.calc = EMT()
        return atoms

    dt = 2 * units.fs
    thermostat = [Langevin(300.0, friction=0.01 / units.fs, dt=dt, seed=3)]
    a = copper()
    dyn = AVI(a, dt, subsystems=thermostat)
    dyn.run(5)
    b = copper()  # the same, the calculator's subsystem written out
    AVI(b, dt, subsystems=[Subsystem(ASECalculator(b.calc), dt, name="calculator"),
                           Langevin(300.0, friction=0.01 / units.fs, dt=dt, seed=3)]).run(5)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.get_momenta(), b.get_momenta())
    ref = a.copy()
    ref.calc = EMT()
    assert a.get_potential_energy() == pytest.approx(ref.get_potential_energy(), rel=1e-12)
    assert np.allclose(a.get_forces(), ref.get_forces(), rtol=0, atol=1e-12)
    # friction alone (Damping, the discrete Lagrange-d'Alembert drag) on a PotentialCalculator
    c = lj_cluster(n_side=2)
    c.calc = PotentialCalculator(LennardJones(cutoff=8.0, **ARGON))
    dyn = AVI(c, 1.0, subsystems=[Damping(friction=0.01, dt=1.0)])
    assert [type(s.potential).__name__ for s in dyn.sim.subsystems] == ["LennardJones",
                                                                        "LinearDamping"]
    # an earlier AVI of its own subsystems left nothing to run beside the thermostat
    d = lj_cluster(n_side=2)
    AVI(d, 1.0, subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)]).run(1)
    with pytest.raises(InputError, match="give the subsystems of the forces"):
        AVI(d, 1.0, subsystems=[Damping(friction=0.01, dt=1.0)])


def test_avi_with_subsystems_and_observers():
    atoms = lj_cluster(n_side=2)
    subs = [Subsystem(LennardJones(cutoff=8.0, **ARGON), 3 * units.fs)]
    dyn = AVI(atoms, 12 * units.fs, subsystems=subs)
    seen = []
    dyn.attach(lambda: seen.append(dyn.atoms.get_total_energy()), interval=2)
    dyn.run(10)
    assert len(seen) == 6  # steps 0, 2, ..., 10
    assert np.ptp(seen) < 1e-4 * abs(seen[0])
    assert dyn.sim.force_evaluations["lennardjones0"] == 10 * 4 + 1


# ---------------------------------------------------------------- observers and constraints
def test_observer_changes_are_honoured_as_by_ase_velocity_verlet():
    # an observer that rescales momenta and moves an atom; the landed AVI undid both silently
    dt = 5 * units.fs

    def observer(atoms):
        def act():
            atoms.set_momenta(0.9 * atoms.get_momenta())
            pos = atoms.get_positions()
            pos[3] += (0.01, 0.0, -0.02)
            atoms.set_positions(pos)
        return act

    ref = copper()
    ref.calc = EMT()
    vv = VelocityVerlet(ref, timestep=dt)
    vv.attach(observer(ref), interval=3)
    ours = copper()
    ours.calc = EMT()
    dyn = AVI(ours, timestep=dt)
    dyn.attach(observer(ours), interval=3)
    vv.run(12)
    dyn.run(12)
    assert np.allclose(ours.positions, ref.positions, rtol=0, atol=1e-11)
    assert np.allclose(ours.get_momenta(), ref.get_momenta(), rtol=0, atol=1e-11)


def test_a_new_calculator_is_taken_over_as_by_ase_velocity_verlet():
    # the landed AVI went on with the calculator it was made with, silently
    dt = 5 * units.fs
    runs = []
    for make in (lambda a: VelocityVerlet(a, timestep=dt), lambda a: AVI(a, timestep=dt)):
        atoms = copper()
        atoms.calc = EMT()
        dyn = make(atoms)
        dyn.run(4)
        atoms.calc = AseLJ(sigma=2.3, epsilon=0.4, rc=5.0, smooth=True)
        dyn.run(4)
        runs.append((atoms.positions.copy(), atoms.get_momenta(),
                     atoms.get_potential_energy()))
    (x_ref, p_ref, e_ref), (x, p, e) = runs
    assert np.allclose(x, x_ref, rtol=0, atol=1e-11)
    assert np.allclose(p, p_ref, rtol=0, atol=1e-11)
    assert e == pytest.approx(e_ref, abs=1e-10)


def test_changes_the_simulation_cannot_take_over_are_refused_by_name():
    from ase.constraints import FixAtoms

    dt = 5 * units.fs

    def started():
        atoms = copper()
        atoms.calc = EMT()
        dyn = AVI(atoms, timestep=dt)
        dyn.run(2)
        return atoms, dyn

    def refused(change, match):
        atoms, dyn = started()
        x, t = atoms.positions.copy(), dyn.sim.time
        change(atoms)
        with pytest.raises(InputError, match=match):
            dyn.run(1)
        assert dyn.sim.time == t and np.array_equal(dyn.sim.get_positions(), x)  # untouched

    refused(lambda a: a.set_cell(1.01 * a.cell, scale_atoms=True),
            r"changed since the last step: the cell: \[\[7\.2922")
    refused(lambda a: a.set_masses(np.where(np.arange(len(a)) == 5, 65.0, a.get_masses())),
            r"particle 5's mass: 65 amu on the atoms, 63\.546 in the simulation")
    refused(lambda a: a.numbers.__setitem__(3, 28), r"particle 3: Z = 28 on the atoms, 29")
    refused(lambda a: a.set_pbc((True, True, False)), r"pbc \[True, True, False\]")
    refused(lambda a: a.set_constraint(FixAtoms(indices=[0])), r"ASE constraints")
    refused(lambda a: setattr(a, "calc", None), r"calculator was removed")
    # the way out: a new AVI for the changed atoms, which runs the same calculator
    atoms, dyn = started()
    atoms.set_cell(1.01 * atoms.cell, scale_atoms=True)
    with pytest.raises(InputError, match=r"make a new AVI for the changed atoms$"):
        dyn.run(1)
    AVI(atoms, timestep=dt).run(1)  # as the message says
    # an AVI that runs compiled potentials or given subsystems does not run a new calculator
    atoms = lj_cluster(n_side=2)
    atoms.calc = PotentialCalculator(LennardJones(cutoff=8.0, **ARGON))
    dyn = AVI(atoms, 1.0)
    dyn.run(1)
    atoms.calc = EMT()
    with pytest.raises(InputError, match="replaced by EMT since the last step, but this AVI "
                                         "runs the compiled potentials"):
        dyn.run(1)
    atoms = lj_cluster(n_side=2)
    dyn = AVI(atoms, 1.0, subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    dyn.run(1)
    atoms.calc = EMT()
    with pytest.raises(InputError, match="runs its subsystems, not the atoms' calculator"):
        dyn.run(1)


def test_a_changed_timestep_is_refused_where_it_is_the_integration_step(tmp_path):
    # ASE's VelocityVerlet takes a changed dyn.dt as its next step; the landed AVI made from
    # the atoms' calculator kept its step and only published more often, silently
    atoms = copper()
    atoms.calc = EMT()
    dyn = AVI(atoms, timestep=5 * units.fs)
    dyn.run(2)
    x, t = atoms.positions.copy(), dyn.sim.time
    dyn.dt = 2 * units.fs
    with pytest.raises(InputError, match=r"timestep was changed from 5 fs to 2 fs since the "
                                         r"last step.*make a new AVI with the new timestep$"):
        dyn.run(1)
    assert dyn.sim.time == t and np.array_equal(dyn.sim.get_positions(), x)  # untouched
    dyn.dt = 5 * units.fs  # back: it goes on
    dyn.run(1)
    assert dyn.sim.time == pytest.approx(15 * units.fs, abs=1e-12)
    # the way out the message names gives ASE's velocity Verlet on the new step
    ref = atoms.copy()
    ref.calc = EMT()
    new = AVI(atoms, timestep=2 * units.fs)
    new.run(3)
    VelocityVerlet(ref, timestep=2 * units.fs).run(3)
    assert np.allclose(atoms.positions, ref.positions, rtol=0, atol=1e-11)
    # the rule survives a checkpoint (of compiled potentials: an ASE calculator's run needs
    # its subsystems given again, whose steps are their own)
    atoms = lj_cluster(n_side=2)
    atoms.calc = PotentialCalculator(LennardJones(cutoff=8.0, **ARGON))
    AVI(atoms, 2 * units.fs).save_checkpoint(tmp_path / "c.npz")
    with pytest.raises(InputError, match=r"made from the atoms' calculator, whose timestep is "
                                         r"the step of its subsystems \(2 fs\); timestep=1 fs"):
        AVI.from_checkpoint(tmp_path / "c.npz", timestep=1 * units.fs)
    dyn = AVI.from_checkpoint(tmp_path / "c.npz")
    dyn.dt = 1 * units.fs
    with pytest.raises(InputError, match="timestep was changed from 2 fs to 1 fs"):
        dyn.run(1)
    # given subsystems, the timestep is the publishing interval, and may change
    atoms = lj_cluster(n_side=2)
    dyn = AVI(atoms, 4.0, subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    dyn.run(1)
    dyn.dt = 2.0
    dyn.run(2)
    assert dyn.sim.time == pytest.approx(8.0, abs=1e-12) and dyn.sim.n_events == 9


def test_atoms_given_with_a_simulation_must_match_it(tmp_path):
    atoms = lj_cluster(n_side=2)
    dyn = AVI(atoms, 1.0, subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    dyn.run(2)
    dyn.save_checkpoint(tmp_path / "c.npz")
    other = lj_cluster(n_side=2)
    other.set_masses(np.full(len(other), 40.0))
    with pytest.raises(InputError, match=r"do not match the simulation: particle 0's mass: 40 "
                                         r"amu on the atoms, 39\.9"):
        AVI.from_checkpoint(tmp_path / "c.npz", atoms=other,
                            subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])


def test_set_state_at_a_sync_point_is_a_velocity_verlet_restart():
    atoms = lj_cluster(n_side=3)
    subs = lambda: [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2 * units.fs, name="a"),  # noqa: E731
                    Subsystem(HarmonicBond([(0, 1)], k=0.5, r0=3.9), 1 * units.fs, name="b")]
    sim = Simulation(atoms, subs())
    sim.run(40 * units.fs)  # a sync point of 2 and 1 fs
    x = sim.get_positions() + 0.01
    v = 0.5 * sim.get_velocities()
    sim.set_state(positions=x, velocities=v)
    assert np.array_equal(sim.get_positions(), x) and np.allclose(sim.get_velocities(), v,
                                                                  rtol=0, atol=1e-15)
    fresh_atoms = atoms.copy()
    fresh_atoms.set_positions(x)
    fresh_atoms.set_velocities(v)
    fresh = Simulation(fresh_atoms, subs())
    sim.run(100 * units.fs)
    fresh.run(100 * units.fs)
    assert np.allclose(sim.get_positions(), fresh.get_positions(), rtol=0, atol=1e-12)
    assert np.allclose(sim.get_velocities(), fresh.get_velocities(), rtol=0, atol=1e-14)
    with pytest.raises(InputError, match=r"set_state: positions must have shape \(27, 3\)"):
        sim.set_positions(np.zeros((3, 3)))
    with pytest.raises(InputError, match=r"particle 2 has a non-finite velocity"):
        bad = sim.get_velocities()
        bad[2, 0] = np.nan
        sim.set_velocities(bad)


def test_fix_atoms_are_frozen_and_unknown_constraints_refused():
    from ase.constraints import FixAtoms, FixBondLengths

    atoms = lj_cluster(n_side=3)
    atoms.set_constraint(FixAtoms(indices=[0, 5]))
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2 * units.fs)])
    sim.run(500 * units.fs)
    assert np.array_equal(sim.get_positions()[[0, 5]], atoms.positions[[0, 5]])
    assert not sim.get_velocities()[[0, 5]].any()
    assert not np.allclose(sim.get_positions()[1], atoms.positions[1])
    # the others move as under ASE's VelocityVerlet with the same FixAtoms
    ref = atoms.copy()
    ref.set_constraint(FixAtoms(indices=[0, 5]))
    ref.calc = PotentialCalculator(LennardJones(cutoff=8.0, **ARGON))
    VelocityVerlet(ref, timestep=2 * units.fs).run(250)
    assert np.allclose(sim.get_positions(), ref.positions, rtol=0, atol=1e-10)
    # FixBondLengths is honoured (tests/test_constrained_dynamics.py); what avimd has no
    # counterpart for is refused, naming what it does map
    from ase.constraints import FixInternals

    bonded = lj_cluster(n_side=2)
    bonded.set_constraint([FixBondLengths([(0, 1)]), FixInternals(bonds=[(4.0, [2, 3])])])
    with pytest.raises(InputError, match=r"ASE constraint FixInternals, which avimd cannot "
                                         r"honour \(FixAtoms, FixBondLengths, FixCartesian, "
                                         r"FixScaled, FixedPlane, FixedLine and FixCom are "
                                         r"mapped onto its "
                                         r"own, Hookean runs as a subsystem in avimd.AVI"):
        Simulation(bonded, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2 * units.fs)])


def test_ase_hookean_restraints_run_as_flat_bottomed_springs(tmp_path):
    """ASE's Hookean between two atoms, of an atom to a point and of an atom to a plane:
    FlatBottomBond, a flat-bottomed PositionRestraint and PlaneWall give its energy and forces
    (adjust_potential_energy, adjust_forces), the AVI runs them as subsystems of their own
    and equals ASE's VelocityVerlet on the same atoms, energy and forces as the atoms read
    them (ASE adds the restraints: the AVI publishes without them) included, also after a
    checkpoint; a Simulation names what to give."""
    from ase.constraints import FixAtoms, Hookean

    from potentials import FlatBottomBond, PlaneWall, PositionRestraint
    from potentials.cell import box_lengths

    normal = np.array([0.3, -0.2, 1.0])

    def restrained():
        atoms = copper(seed=2)
        atoms.set_velocities(atoms.get_velocities() * 3)
        # the plane 0.05 Å below atom 3 (its normal not a unit vector), pushing it down
        d = 0.05 * np.linalg.norm(normal) - normal @ atoms.positions[3]
        atoms.set_constraint([Hookean(0, 1, k=5.0, rt=1.5),
                              Hookean(2, atoms.positions[2] + [0.05, 0, 0], k=3.0, rt=0.02),
                              Hookean(3, (*normal, d), k=4.0),
                              FixAtoms([5])])
        atoms.calc = EMT()
        return atoms

    atoms = restrained()
    pair, point, plane = atoms.constraints[:3]
    f_ase = np.zeros((len(atoms), 3))
    for c in (pair, point, plane):
        c.adjust_forces(atoms, f_ase)
    box = box_lengths(atoms.cell.array, atoms.pbc)
    e1, f1 = FlatBottomBond([(0, 1)], k=5.0, r0=1.5).evaluate(atoms.positions, box)
    e2, f2 = PositionRestraint([2], k=3.0, x0=point.origin[0],
                               y0=point.origin[1], z0=point.origin[2],
                               r0=0.02).evaluate(atoms.positions, box)
    e3, f3 = PlaneWall([3], k=4.0, nx=normal[0], ny=normal[1], nz=normal[2],
                       c=plane.plane[3]).evaluate(atoms.positions, box)
    e_ase = sum(c.adjust_potential_energy(atoms) for c in (pair, point, plane))
    assert e1 > 0.1 and e2 > 1e-4 and e3 > 1e-3
    assert np.isclose(e1 + e2 + e3, e_ase, rtol=1e-13)
    assert np.abs(f1 + f2 + f3 - f_ase).max() < 1e-13
    # across the plane, on the side its normal points away from, no force
    below = atoms.positions.copy()
    below[3] -= 0.1 * normal / np.linalg.norm(normal)
    e0, f0 = PlaneWall([3], k=4.0, nx=normal[0], ny=normal[1], nz=normal[2],
                       c=plane.plane[3]).evaluate(below, box)
    assert e0 == 0.0 and not f0.any()
    ref = restrained()
    dyn = AVI(atoms, 2 * units.fs)
    assert dyn.sim.names == ["calculator", "hookean0", "hookean1", "hookean2"]
    dyn.run(20)
    dyn.save_checkpoint(tmp_path / "h.npz")
    dyn.run(20)
    VelocityVerlet(ref, 2 * units.fs).run(40)
    assert np.abs(atoms.positions - ref.positions).max() < 1e-10
    assert np.isclose(atoms.get_potential_energy(), ref.get_potential_energy(), rtol=1e-11)
    assert np.abs(atoms.get_forces() - ref.get_forces()).max() < 1e-10
    # the stress: ASE leaves a Hookean out of it (the calculator's alone)
    assert np.abs(atoms.get_stress() - ref.get_stress()).max() < 1e-10 * np.abs(
        ref.get_stress()).max()
    assert pair.adjust_potential_energy(atoms) > 0.1  # still pulling
    back = restrained()
    back.calc = EMT()
    again = AVI.from_checkpoint(tmp_path / "h.npz", back,
                                subsystems=[Subsystem(ASECalculator(EMT()), 2 * units.fs,
                                                      name="calculator")] +
                                dyn.sim.subsystems[1:])
    again.run(20)
    assert np.abs(back.positions - ref.positions).max() < 1e-10
    assert np.isclose(back.get_potential_energy(), ref.get_potential_energy(), rtol=1e-11)
    with pytest.raises(InputError, match=r"Hookean \(atoms 0 and 1, k = 5 eV/Å², rt = 1.5 Å\): "
                                         r"a Simulation takes it as a subsystem"):
        Simulation(restrained(), [Subsystem(ASECalculator(EMT()), units.fs)])


def test_fix_com_is_kept_as_by_ase_velocity_verlet(tmp_path):
    """ASE's FixCom (which ASE 3.28 asks Langevin users to put on their atoms) was refused as
    a constraint avimd cannot honour. The AVI keeps the centre of mass itself where every
    subsystem conserves linear momentum: FixCom removes the initial momentum, and the run is
    ASE's VelocityVerlet with FixCom on the same atoms."""
    from ase.constraints import FixAtoms, FixCom

    from avimd import Langevin, PairwiseLangevin

    def started():
        atoms = copper(seed=3)
        atoms.set_velocities(atoms.get_velocities() + [0.004, -0.002, 0.001])  # a drift
        atoms.set_constraint(FixCom())
        atoms.calc = EMT()
        return atoms

    ref, atoms = started(), started()
    com0 = ref.get_center_of_mass()
    VelocityVerlet(ref, timestep=5 * units.fs).run(6)
    dyn = AVI(atoms, timestep=5 * units.fs)
    dyn.run(6)
    assert np.allclose(atoms.positions, ref.positions, rtol=0, atol=1e-11)
    assert np.allclose(atoms.get_momenta(), ref.get_momenta(), rtol=0, atol=1e-11)
    assert np.allclose(atoms.get_center_of_mass(), com0, rtol=0, atol=1e-12)
    # 3 N - 3 degrees of freedom, as ASE counts them
    assert dyn.sim.degrees_of_freedom == 3 * len(atoms) - 3
    assert dyn.sim.temperature() == pytest.approx(ref.get_temperature(), rel=1e-9)
    # new velocities lose their centre-of-mass part, as ASE's FixCom takes new momenta
    v = dyn.sim.get_velocities() + 0.01
    dyn.sim.set_velocities(v)
    assert np.allclose(dyn.sim.linear_momentum(), 0.0, rtol=0, atol=1e-12)
    # kept through a checkpoint (of compiled potentials)
    lj = lj_cluster(n_side=2)
    lj.set_constraint(FixCom())
    sim = Simulation(lj, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2 * units.fs)])
    sim.run(10 * units.fs)
    sim.save_checkpoint(tmp_path / "c.npz")
    back = Simulation.from_checkpoint(tmp_path / "c.npz")
    assert back.fix_com and back.degrees_of_freedom == 3 * len(lj) - 3
    # refused by name where the run does not conserve the momentum FixCom keeps
    lj = lj_cluster(n_side=2)
    lj.set_constraint(FixCom())
    with pytest.raises(InputError, match=r"FixCom.*here linear momentum is not conserved: "
                                         r"Langevin \(langevin1\); remove FixCom"):
        Simulation(lj, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2 * units.fs),
                        Langevin(100.0, friction=0.01, dt=2 * units.fs)])
    lj.set_constraint([FixCom(), FixAtoms(indices=[0])])
    with pytest.raises(InputError, match="not conserved: FixAtoms holds 1 atoms still"):
        Simulation(lj, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2 * units.fs)])
    lj.set_constraint(FixCom())  # a momentum-conserving thermostat keeps it
    sim = Simulation(lj, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2 * units.fs),
                          PairwiseLangevin(100.0, friction=0.01, cutoff=6.0, dt=2 * units.fs)])
    sim.run(20 * units.fs)
    assert np.allclose(sim.linear_momentum(), 0.0, rtol=0, atol=1e-12)


def test_atoms_moved_after_a_run_are_evaluated_by_the_calculator_the_avi_runs():
    """After ASE's VelocityVerlet the atoms keep their calculator, so an optimizer can follow
    the run; after the landed AVI they held its published state, and BFGS failed with 'The
    property "forces" is not available'. Now the calculator the AVI was made from evaluates
    the moved atoms (and a following AVI step takes the relaxed positions over)."""
    from ase.optimize import BFGS

    runs = []
    for make in (lambda a: VelocityVerlet(a, timestep=5 * units.fs),
                 lambda a: AVI(a, timestep=5 * units.fs)):
        atoms = copper()
        atoms.calc = EMT()
        dyn = make(atoms)
        dyn.run(3)
        BFGS(atoms, logfile=None).run(fmax=0.02, steps=30)
        runs.append((atoms.positions.copy(), atoms.get_forces(), atoms.get_potential_energy()))
        dyn.run(2)  # and the run goes on from the relaxed atoms
        runs[-1] += (atoms.positions.copy(),)
    (x_ref, f_ref, e_ref, after_ref), (x, f, e, after) = runs
    assert np.allclose(x, x_ref, rtol=0, atol=1e-9)
    assert np.allclose(f, f_ref, rtol=0, atol=1e-9) and e == pytest.approx(e_ref, abs=1e-9)
    assert np.allclose(after, after_ref, rtol=0, atol=1e-9)
    # an AVI of its own subsystems has no calculator of the atoms': the refusal says so
    atoms = lj_cluster(n_side=2)
    dyn = AVI(atoms, 1.0, subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    dyn.run(1)
    atoms.positions[0] += 0.1
    from ase.calculators.calculator import PropertyNotImplementedError

    with pytest.raises(PropertyNotImplementedError, match=r"the atoms changed since "
                                                          r"\(positions\), and that AVI runs "
                                                          r"its own subsystems: attach"):
        atoms.get_forces()


def test_an_ase_calculator_is_a_subsystems_potential_as_it_is():
    # Subsystem(EMT(), dt) was refused ("must be a potentials.Potential, got EMT") although
    # ASE calculators drive subsystems: it is taken as ASECalculator(calc), bit for bit
    dt = 2 * units.fs
    sim_b = Simulation(copper(3), [Subsystem(ASECalculator(EMT()), dt)])
    sim_b.run(4 * dt)
    sim_a = Simulation(copper(3), [Subsystem(EMT(), dt)])
    sim_a.run(4 * dt)
    assert type(sim_a.subsystems[0].potential) is ASECalculator
    assert np.array_equal(sim_a.get_positions(), sim_b.get_positions())
    assert np.array_equal(sim_a.get_velocities(), sim_b.get_velocities())
    # avimd's own calculator holds compiled potentials: each wants a subsystem, not Python
    calc = PotentialCalculator(LennardJones(cutoff=8.0, **ARGON))
    with pytest.raises(InputError, match="subsystem 'lj': a PotentialCalculator holds compiled "
                                         r"potentials; give each of them a Subsystem"):
        Subsystem(calc, dt, name="lj")
    with pytest.raises(InputError, match="must be a potentials.Potential or an ASE calculator, "
                                         "got str"):
        Subsystem("lj", dt)


def test_every_potential_is_an_ase_calculator(tmp_path):
    """``atoms.calc = LennardJones(...)`` (the mission's "our potentials are ASE calculators";
    ASE's own error, "'LennardJones' object has no attribute 'get_potential_energy'", before):
    energy, forces and stress equal ASE's LJ (smooth=False: the same shifted, truncated LJ);
    ASE's cell filter, trajectories and extxyz take it; a bond's energy is 1/2 k (r - r0)^2."""
    import pickle

    from ase.calculators.lj import LennardJones as ASELennardJones
    from ase.filters import FrechetCellFilter
    from ase.io import Trajectory, write

    atoms = bulk("Ar", "fcc", a=5.3, cubic=True).repeat(3)
    atoms.rattle(0.05, seed=2)
    pot = LennardJones(cutoff=6.5, **ARGON)
    atoms.calc = pot
    peer = atoms.copy()
    peer.calc = ASELennardJones(rc=6.5, smooth=False, **ARGON)
    assert np.isclose(atoms.get_potential_energy(), peer.get_potential_energy(), rtol=1e-12)
    assert np.abs(atoms.get_forces() - peer.get_forces()).max() < 1e-12
    ref = peer.get_stress()
    assert np.abs(atoms.get_stress() - ref).max() < 1e-12 * np.abs(ref).max()
    assert isinstance(pot.calculator, PotentialCalculator) and pot.calculator is pot.calculator
    assert {"get_forces", "get_stress", "results"} <= set(dir(pot))  # (tab completion)
    # ASE's writers ask the calculator for its results
    with Trajectory(tmp_path / "a.traj", "w") as traj:
        traj.write(atoms)
    write(tmp_path / "a.xyz", atoms)
    assert read(tmp_path / "a.traj").calc.name == "lennardjones"
    for name, digits in (("a.traj", 1e-12), ("a.xyz", 1e-7)):  # (extxyz: 8 digits)
        back = read(tmp_path / name)
        assert np.isclose(back.get_potential_energy(), peer.get_potential_energy(),
                          rtol=digits)
        assert np.abs(back.get_forces() - peer.get_forces()).max() < digits * 0.1
    # a copy or a pickle leaves the calculator (its atoms and lists) behind, and still is one
    again = pickle.loads(pickle.dumps(pot))
    assert "_calculator" not in again.__dict__
    assert np.isclose(again.get_potential_energy(peer), peer.get_potential_energy(), rtol=1e-12)
    # a cell relaxation with the potential as the calculator
    BFGS(FrechetCellFilter(atoms), logfile=None).run(fmax=1e-6, steps=300)
    assert np.abs(atoms.get_stress()).max() < 1e-6
    # a bonded potential: its terms index the atoms it is given
    from ase import Atoms

    dimer = Atoms("H2", positions=[(0, 0, 0), (0, 0, 1.2)])
    dimer.calc = HarmonicBond([(0, 1)], k=30.0, r0=1.0)
    assert np.isclose(dimer.get_potential_energy(), 0.5 * 30.0 * 0.2 ** 2, rtol=1e-14)
    assert np.allclose(dimer.get_forces(), [[0, 0, 6.0], [0, 0, -6.0]], rtol=1e-14)


def test_avi_runs_a_potential_attached_as_the_calculator_compiled():
    """AVI(atoms, dt) with ``atoms.calc = LennardJones(...)`` runs it as a compiled subsystem
    on dt (it was refused: "ASECalculator: LennardJones(...) is not an ASE calculator"):
    ASE's VelocityVerlet with ASE's own LJ on the same atoms, to round-off."""
    from ase.calculators.lj import LennardJones as ASELennardJones

    start = lj_cluster(n_side=2)
    ref = start.copy()
    ref.calc = ASELennardJones(rc=8.0, smooth=False, **ARGON)
    VelocityVerlet(ref, timestep=4 * units.fs).run(50)
    atoms = start.copy()
    pot = LennardJones(cutoff=8.0, **ARGON)
    atoms.calc = pot
    dyn = AVI(atoms, 4 * units.fs)
    assert [s.potential for s in dyn.sim.subsystems] == [pot]  # compiled, no Python subsystem
    dyn.run(50)
    assert np.allclose(atoms.positions, ref.positions, rtol=0, atol=1e-10)
    assert np.isclose(atoms.get_potential_energy(), ref.get_potential_energy(), rtol=1e-11)
    atoms.positions[0, 0] += 0.1  # moved after the run: evaluated by the potential itself
    peer = atoms.copy()
    peer.calc = ASELennardJones(rc=8.0, smooth=False, **ARGON)
    assert np.isclose(atoms.get_potential_energy(), peer.get_potential_energy(), rtol=1e-12)


def test_forcings_and_the_calculator_wrapper_are_no_calculators():
    """A thermostat's potential or an ASECalculator attached as ``atoms.calc`` says why it
    cannot be one (an AttributeError, so ``hasattr`` stays False), and ASECalculator refuses a
    compiled potential, which a subsystem runs compiled."""
    from ase import Atoms

    from avimd import Langevin

    atoms = Atoms("Ar2", positions=[(0, 0, 0), (0, 0, 3.8)])
    atoms.calc = Langevin(300.0, 0.01 / units.fs, dt=units.fs).potential
    assert not hasattr(atoms.calc, "get_forces") and "get_forces" not in dir(atoms.calc)
    with pytest.raises(AttributeError, match="OrnsteinUhlenbeck is not an ASE calculator .* a "
                                             "forcing .* has no energy or forces"):
        atoms.get_potential_energy()
    atoms.calc = ASECalculator(EMT())
    with pytest.raises(AttributeError, match="attach that calculator itself"):
        atoms.get_forces()
    with pytest.raises(InputError, match="is a compiled potential: give it to the subsystem"):
        ASECalculator(LennardJones(cutoff=8.0, **ARGON))
    # nor does an AVI take one as the atoms' calculator (a thermostat alone ran, no force)
    atoms.calc = Langevin(300.0, 0.01 / units.fs, dt=units.fs).potential
    with pytest.raises(InputError, match="AVI: the atoms' calculator, OrnsteinUhlenbeck, is not "
                                         "an ASE calculator: a forcing"):
        AVI(atoms, units.fs)
    with pytest.raises(AttributeError, match="'LennardJones' object has no attribute 'nothing'"):
        LennardJones(cutoff=8.0, **ARGON).nothing
