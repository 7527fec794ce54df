"""The integrator against independent numpy references and the discrete Noether theorem."""

import numpy as np
import pytest
from ase import units

from avimd import Simulation, Subsystem
from potentials import HarmonicBond, LennardJones, UniformField

from conftest import (ARGON, K_ANGLE, K_BOND, R0, RC, TH0, chain_cluster, chain_subsystems,
                      lj_cluster)
from reference import (bond_energy_forces, impulse_mts, lj_energy_forces, numerical_forces,
                       angle_energy, velocity_verlet)



def chain_forces(bonds, angles):
    def fn(x):
        f = lj_energy_forces(x, ARGON["epsilon"], ARGON["sigma"], RC)[1]
        f += bond_energy_forces(x, bonds, K_BOND, R0)[1]
        f += numerical_forces(lambda y: angle_energy(y, angles, K_ANGLE, TH0), x, h=1e-6)
        return f
    return fn


def rel_err(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def test_equal_steps_is_velocity_verlet_lj_cluster():
    atoms = lj_cluster()
    dt = 2 * units.fs  # 1000 steps = 2 ps, short of the cluster's chaotic error growth
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=RC, **ARGON), dt)])
    sim.run(1000 * dt)
    m = atoms.get_masses()
    x, v = velocity_verlet(atoms.positions, atoms.get_velocities(), m,
                           lambda y: lj_energy_forces(y, ARGON["epsilon"], ARGON["sigma"], RC)[1],
                           dt, 1000)
    assert rel_err(sim.get_positions(), x) < 1e-12
    assert rel_err(sim.get_velocities(), v) < 1e-12


def test_equal_steps_is_velocity_verlet_bonded_molecule():
    # one chain: bonds and LJ as two subsystems on the same step (the angle via an analytic-free
    # numpy reference would need finite differences, so bonds + LJ only here)
    atoms, bonds, _ = chain_cluster(n_chains=1, n_beads=6)
    dt = 4 * units.fs
    subs = [Subsystem(HarmonicBond(bonds, K_BOND, R0), dt),
            Subsystem(LennardJones(cutoff=RC, **ARGON), dt)]
    sim = Simulation(atoms, subs)
    sim.run(1000 * dt)

    def forces(y):
        return (lj_energy_forces(y, ARGON["epsilon"], ARGON["sigma"], RC)[1]
                + bond_energy_forces(y, bonds, K_BOND, R0)[1])

    x, v = velocity_verlet(atoms.positions, atoms.get_velocities(), atoms.get_masses(), forces,
                           dt, 1000)
    assert rel_err(sim.get_positions(), x) < 1e-12
    assert rel_err(sim.get_velocities(), v) < 1e-12


def test_nested_steps_are_impulse_respa():
    atoms, bonds, _ = chain_cluster(n_chains=2, n_beads=4)
    h_slow, n_inner = 8 * units.fs, 4
    subs = [Subsystem(HarmonicBond(bonds, K_BOND, R0), h_slow / n_inner),
            Subsystem(LennardJones(cutoff=RC, **ARGON), h_slow)]
    sim = Simulation(atoms, subs)
    sim.run(200 * h_slow)
    x, v = impulse_mts(atoms.positions, atoms.get_velocities(), atoms.get_masses(),
                       lambda y: bond_energy_forces(y, bonds, K_BOND, R0)[1],
                       lambda y: lj_energy_forces(y, ARGON["epsilon"], ARGON["sigma"], RC)[1],
                       h_slow, n_inner, 200)
    assert rel_err(sim.get_positions(), x) < 1e-11
    assert rel_err(sim.get_velocities(), v) < 1e-11


@pytest.fixture(scope="module")
def incommensurate_run():
    """A molecular cluster on steps 1 : sqrt(2) : pi with net momentum and spin."""
    atoms, bonds, angles = chain_cluster(n_chains=3, n_beads=5)
    com = atoms.get_center_of_mass()
    spin = np.cross([0.0, 0.0, 2e-4], atoms.positions - com)
    atoms.set_velocities(atoms.get_velocities() + spin + [3e-3, -1e-3, 2e-3])
    h = 2.0 * units.fs
    sim = Simulation(atoms, chain_subsystems(bonds, angles, h, np.sqrt(2) * h, np.pi * h))
    p0, l0 = sim.linear_momentum(), sim.angular_momentum()
    sim.run(50_000 * h)
    return sim, p0, l0


def test_incommensurate_steps_conserve_momenta_to_round_off(incommensurate_run):
    sim, p0, l0 = incommensurate_run
    assert sim.n_events >= 100_000
    p, l = sim.linear_momentum(), sim.angular_momentum()
    assert np.linalg.norm(p - p0) / np.linalg.norm(p0) <= 1e-11
    assert np.linalg.norm(l - l0) / np.linalg.norm(l0) <= 1e-11


def test_incommensurate_run_is_not_trivial(incommensurate_run):
    # the conservation above must not come from atoms that never moved or never interacted
    sim, _, _ = incommensurate_run
    ev = sim.force_evaluations
    assert ev["bonds"] > ev["angles"] > ev["lj"] > 10_000
    e_sub = sim.potential_energy(per_subsystem=True)
    assert all(abs(e) > 1e-6 for e in e_sub.values())


def test_second_order_convergence_with_asynchronous_steps():
    atoms, bonds, angles = chain_cluster(n_chains=2, n_beads=4, spread=0.01)
    t_end = 400 * units.fs
    ratios = (1.0, np.sqrt(2), np.pi)

    def final_positions(h):
        sim = Simulation(atoms, chain_subsystems(bonds, angles, *(r * h for r in ratios)))
        sim.run(t_end)
        return sim.get_positions()

    reference = final_positions(0.02 * units.fs)
    steps = np.array([8.0, 4.0, 2.0, 1.0, 0.5])
    errors = [np.abs(final_positions(h * units.fs) - reference).max() for h in steps]
    # the error constant wobbles with the event interleaving; the fitted order must be 2
    order = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert 1.8 < order < 2.2, (errors, order)
    assert errors[-1] < errors[0] / 50


def test_energy_bounded_without_drift_on_non_resonant_steps():
    # steps 1 : 3/2 : 5/2 meet every 15 h (a sync point), where the energy is VV's energy
    atoms, bonds, angles = chain_cluster(n_chains=3, n_beads=5)
    h = 2.0 * units.fs
    sim = Simulation(atoms, chain_subsystems(bonds, angles, h, 1.5 * h, 2.5 * h))
    sync = 15 * h
    e0 = sim.total_energy()
    energies = []
    for _ in range(2000):
        sim.run(sync)
        energies.append(sim.total_energy())
    e = np.array(energies) - e0
    t = np.arange(1, len(e) + 1) * sync
    slope = np.polyfit(t, e, 1)[0]
    ke = sim.kinetic_energy()
    assert np.abs(e).max() < 0.02 * ke  # bounded, small fluctuation
    # no secular drift: the fitted trend over ~6 ps stays below the fluctuation itself
    assert abs(slope * t[-1]) < e.std()


def test_velocities_at_sync_points_are_vv_full_step_velocities():
    # at t = 0 the reported velocities are the input velocities (the half kicks undone)
    atoms = lj_cluster()
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=RC, **ARGON), 3 * units.fs)])
    assert rel_err(sim.get_velocities(), atoms.get_velocities()) < 1e-14
    assert sim.time == 0.0


def test_split_runs_are_bit_identical_and_deterministic():
    atoms, bonds, angles = chain_cluster(n_chains=2, n_beads=5)
    h = 1.7 * units.fs
    steps = (h, np.sqrt(2) * h, np.e * h)

    def state(sim):
        s = sim.state
        return [s.positions, s.velocities, s.clocks, s.ticks, s.next_times]

    one = Simulation(atoms, chain_subsystems(bonds, angles, *steps))
    one.run(1234.5 * units.fs)
    two = Simulation(atoms, chain_subsystems(bonds, angles, *steps))
    for d in (100.0, 0.5, 334.0, 800.0):  # sums to 1234.5 fs, with reports in between
        two.run(d * units.fs)
        two.total_energy()
    again = Simulation(atoms, chain_subsystems(bonds, angles, *steps))
    again.run(1234.5 * units.fs)
    for a, b, c in zip(state(one), state(two), state(again)):
        assert np.array_equal(a, b)
        assert np.array_equal(a, c)
    assert np.array_equal(one.get_positions(), two.get_positions())


def test_run_end_on_an_event_within_round_off():
    # 0.1 + 0.2 != 0.3 in floating point: the event at 3 h must still belong to the run
    dt = 0.1
    atoms = lj_cluster(n_side=2)
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=RC, **ARGON), dt)])
    sim.run(0.1)
    sim.run(0.2)
    assert sim.force_evaluations["lennardjones0"] == 4  # t = 0, 0.1, 0.2, 0.3
    ref = Simulation(atoms, [Subsystem(LennardJones(cutoff=RC, **ARGON), dt)])
    ref.run(3 * dt)
    assert np.array_equal(sim.get_velocities(), ref.get_velocities())


def test_uncovered_particle_drifts_freely():
    atoms = lj_cluster(n_side=2)
    v7 = atoms.get_velocities()[7].copy()
    x7 = atoms.positions[7].copy()
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=RC, **ARGON), 2 * units.fs,
                                       particles=range(7))])
    sim.run(123.0)
    assert np.allclose(sim.get_positions()[7], x7 + 123.0 * v7, rtol=1e-14, atol=1e-12)
    assert np.array_equal(sim.get_velocities()[7], v7)


def test_reports_reuse_tick_forces_only_where_they_are_exact():
    # at 6 fs bonds (1 fs) and lj (3 fs) ticked and reuse their events' forces; angles (4 fs,
    # last tick 4 fs) are evaluated afresh at the drifted positions. Both must equal the
    # independent numpy forces at the reported positions.
    atoms, bonds, angles = chain_cluster()
    sim = Simulation(atoms, chain_subsystems(bonds, angles, 1 * units.fs, 4 * units.fs,
                                             3 * units.fs))
    for t_fs in (6.0, 8.0, 9.5):  # 9.5: nobody ticked, everything fresh
        sim.run(t_fs * units.fs - sim.time)
        x = sim.get_positions()
        assert rel_err(sim.get_forces(), chain_forces(bonds, angles)(x)) < 1e-7  # FD angles
        e_ref = (lj_energy_forces(x, ARGON["epsilon"], ARGON["sigma"], RC)[0]
                 + bond_energy_forces(x, bonds, K_BOND, R0)[0]
                 + angle_energy(x, angles, K_ANGLE, TH0))
        assert abs(sim.potential_energy() - e_ref) < 1e-12 * abs(e_ref)


def test_many_subsystems_with_lookahead_and_a_retried_event_match_one_subsystem():
    # >= LOOKAHEAD_SUBSYSTEMS subsystems switch on the loop's prefetching; an LJ list that
    # overflows makes an event fail, go back into the queue and be retried
    from avimd._loop import LOOKAHEAD_SUBSYSTEMS
    from avimd.subsystems import split_work, work_from
    from potentials import neighbors

    atoms, bonds, _ = chain_cluster(n_chains=4, n_beads=6)
    n_copies = LOOKAHEAD_SUBSYSTEMS // len(bonds) + 1
    h_bond, h_lj = 2 * units.fs, 6 * units.fs
    lj = Subsystem(LennardJones(cutoff=RC, **ARGON), h_lj, name="lj")
    # each bond n_copies times at 1/n_copies of the stiffness, all on the same step: the same
    # forces as one bond subsystem, summed in another order
    many = [Subsystem(HarmonicBond([b], K_BOND / n_copies, R0), h_bond, name=f"b{i}_{c}")
            for c in range(n_copies) for i, b in enumerate(bonds)]
    assert len(many) + 1 >= LOOKAHEAD_SUBSYSTEMS
    one = Simulation(atoms, [Subsystem(HarmonicBond(bonds, K_BOND, R0), h_bond), lj])
    # a zero field on a tiny step is often the next event again right after its own
    zero = Subsystem(UniformField([0.0, 0.0, 0.0]), 0.1 * units.fs, name="zero")
    sim = Simulation(atoms, [*many, zero, Subsystem(LennardJones(cutoff=RC, **ARGON), h_lj,
                                                    name="lj")])
    iws, fws = split_work(sim._work)
    iws[-1] = neighbors.fresh(len(atoms), 3)  # too small: the next LJ event overflows
    sim._work = work_from(iws, fws)
    one.run(600 * units.fs)
    sim.run(600 * units.fs)
    assert sim._work.iw[sim._work.span[-1, 0] + 1] > 3  # the list was grown and the event redone
    assert sim.force_evaluations["lj"] == one.force_evaluations["lj"]
    assert sim.force_evaluations["zero"] == 6001
    assert rel_err(sim.get_positions(), one.get_positions()) < 1e-12
    assert rel_err(sim.get_velocities(), one.get_velocities()) < 1e-11
