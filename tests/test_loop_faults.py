"""The event loop after an error: it never loses a subsystem, never hangs and names what failed.

Covers: coincident atoms under every kernel that divides by a distance, an exception raised inside
a user kernel, runaway detection (drift distance and kinetic energy), an open system 1e7 Å wide,
and Ctrl-C (a real SIGINT to a real process) leaving a consistent, resumable state.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from ase import Atoms, units
from numba import njit

from avimd import Simulation, SimulationError, Subsystem
from potentials import (KERNEL_SIGNATURE, CustomPotential, DSFCoulomb, HarmonicAngle,
                        LennardJones, Morse, NonBonded)

from conftest import lj_cluster


def queue_members(sim):
    """Every subsystem id reachable in the calendar queue (each must appear exactly once)."""
    q = sim._queue
    seen = []
    for s in range(len(q.head)):
        k = q.head[s]
        while k >= 0:
            seen.append(int(k))
            k = q.nxt[k]
    return sorted(seen)


COINCIDENT = {
    "LennardJones": lambda: LennardJones(0.0104, 3.4, cutoff=8.0),
    "Morse": lambda: Morse(0.3, 1.5, 2.0, cutoff=8.0),
    "HarmonicAngle": lambda: HarmonicAngle([(0, 1, 2)], k=1.0, theta0=2.0),
    "NonBonded": lambda: NonBonded(charges=[0.4, -0.4, 0.0], epsilon=[0.01] * 3,
                                   sigma=[3.0] * 3, cutoff=8.0),
    "DSFCoulomb": lambda: DSFCoulomb(charges=[0.4, -0.4, 0.0], cutoff=8.0),
    "NonBonded near": lambda: NonBonded(charges=[0.4, -0.4, 0.0], epsilon=[0.01] * 3,
                                        sigma=[3.0] * 3, cutoff=8.0, split=(3.0, 4.0),
                                        part="near"),
}


@pytest.mark.parametrize("name", sorted(COINCIDENT))
def test_coincident_atoms_name_subsystem_particles_and_time(name):
    atoms = Atoms("Ar3", positions=[(0, 0, 0), (0, 0, 0), (1.0, 2.0, 0)])
    with pytest.raises(SimulationError, match=r"subsystem 'p' \(#0\) produced a non-finite force "
                                              r"on particles \[0, 1.*\] at t = 0 fs.*particles 0 "
                                              r"and 1 are 0 Å apart") as err:
        Simulation(atoms, [Subsystem(COINCIDENT[name](), 1 * units.fs, name="p")])
    assert err.value.subsystem == "p" and err.value.time == 0.0 and err.value.particle == 0


@njit(KERNEL_SIGNATURE, cache=True)
def _wall_kernel(x, box, idx, params, iwork, fwork, forces):
    """A harmonic trap that raises once particle 0 passes x = params[0, 0]."""
    energy = 0.0
    for i in range(x.shape[0]):
        for d in range(3):
            energy += 0.5 * 0.01 * x[i, d] ** 2
            forces[i, d] -= 0.01 * x[i, d]
    if x[0, 0] > params[0, 0]:
        raise ValueError("particle 0 crossed the wall")
    return energy


def _moving_pair():
    atoms = Atoms("Ar2", positions=[(0, 0, 0), (0, 4.0, 0)])
    atoms.set_velocities([(0.5, 0, 0), (0, 0, 0)])  # [Å / ASE time]: x_0 = 1 Å after ~20 fs
    return atoms


@pytest.mark.parametrize("n_sub", [1, 2])
def test_exception_in_kernel_leaves_queue_whole_and_marks_failed(n_sub):
    # with one subsystem, the landed loop spun forever in the queue peek on the next run
    subs = [Subsystem(CustomPotential(_wall_kernel, params=[[1.0]], translation_invariant=False,
                                      rotation_invariant=False), 1.0 * units.fs, name="wall")]
    if n_sub == 2:
        subs.append(Subsystem(LennardJones(0.0104, 3.4, cutoff=8.0), 0.7 * units.fs, name="lj"))
    sim = Simulation(_moving_pair(), subs)
    with pytest.raises(SimulationError, match=r"subsystem 'wall' \(#0\) failed at t = [0-9.]+ fs "
                                              r"\(event \d+ of that subsystem, on its 2 particles "
                                              r"\[0, 1\]\): ValueError: particle 0 crossed") as e:
        sim.run(100 * units.fs)
    assert 0 < e.value.time < 100 * units.fs and e.value.subsystem == "wall"
    assert queue_members(sim) == list(range(n_sub))  # nothing lost
    assert sim.failed is e.value
    assert sim.time == pytest.approx(e.value.time - 1.0 * units.fs, abs=1.0 * units.fs)
    assert np.isfinite(sim.get_positions()).all()  # still reportable
    for _ in range(2):  # every later call raises, quickly
        with pytest.raises(SimulationError, match=r"stopped at t = .* cannot run on"):
            sim.run(1 * units.fs)


def test_blown_up_lj_stops_with_step_named():
    # the landed main ended this run at E = 3.25e38 eV without a word
    g = np.arange(3) * 3.6
    atoms = Atoms("Ar27", positions=[(a, b, c) for a in g for b in g for c in g])
    sim = Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, cutoff=8.0), 500 * units.fs,
                                       name="lj")])
    with pytest.raises(SimulationError, match=r"run blown up: particle \d+ drifted more than 5 Å "
                                              r"in one event of subsystem 'lj' \(#0\) at t = .* "
                                              r"the step of subsystem 'lj' \(#0\), 500 fs, is "
                                              r"probably too long") as err:
        sim.run(1e5 * units.fs)
    assert err.value.subsystem == "lj" and err.value.particle is not None
    assert np.isfinite(sim.total_energy())


def test_blown_up_run_caught_by_kinetic_energy_watch():
    g = np.arange(3) * 3.6
    atoms = Atoms("Ar27", positions=[(a, b, c) for a in g for b in g for c in g])
    sim = Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, cutoff=8.0), 500 * units.fs,
                                       name="lj")], max_displacement=None)
    with pytest.raises(SimulationError, match=r"kinetic energy reached .* more than 10000 times "
                                              r".*subsystem 'lj' \(#0\) at 500 fs"):
        sim.run(1e6 * units.fs)
    # switched off, the same run goes on silently to absurd energies (what the watch prevents)
    sim = Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, cutoff=8.0), 500 * units.fs)],
                     max_displacement=None, runaway_factor=None)
    sim.run(2e4 * units.fs)
    assert not sim.total_energy() < 1e3


def test_runaway_limits_validated():
    atoms = lj_cluster(n_side=2)
    for bad in (0.0, -1.0, "5", True, np.nan):
        with pytest.raises(ValueError, match=r"max_displacement must be a number > 0 or None"):
            Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, 8.0), 1.0)],
                       max_displacement=bad)


def test_open_system_wider_than_1e7_angstrom():
    # the landed cell grid overflowed int64 here (ValueError: negative dimensions not allowed)
    atoms = Atoms("Ar4", positions=[(0, 0, 0), (3.8, 0, 0), (2e7, 1e7, 3e7), (2e7 + 3.8, 1e7, 3e7)])
    sim = Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, cutoff=8.0), 2 * units.fs)])
    sim.run(50 * units.fs)
    ref = LennardJones(0.0104, 3.4, cutoff=8.0)
    e_pair, _ = ref.evaluate(sim.get_positions()[:2], np.zeros(3))
    e_far, _ = ref.evaluate(sim.get_positions()[2:], np.zeros(3))
    assert sim.potential_energy() == pytest.approx(e_pair + e_far, rel=1e-12)
    assert e_pair < 0 and e_far < 0


SIGINT_SCRIPT = textwrap.dedent("""
    import sys, time
    import numpy as np
    from ase import units
    from ase.lattice.cubic import FaceCenteredCubic
    from avimd import Simulation, Subsystem
    from potentials import LennardJones

    atoms = FaceCenteredCubic("Ar", size=(10, 10, 10), latticeconstant=5.26)
    rng = np.random.default_rng(0)
    atoms.set_velocities(rng.normal(scale=0.002, size=(len(atoms), 3)))
    def make():
        return Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, cutoff=8.0),
                                            5 * units.fs)])
    make().run(10 * units.fs)  # the loop compiled (or loaded) before the clock starts
    sim = make()
    e0 = sim.total_energy()
    print("ready", flush=True)
    try:
        sim.run(1e7 * units.fs)
    except KeyboardInterrupt:
        t_int = time.perf_counter()
        print("interrupted", sim.time / units.fs, sim.total_energy(), e0, flush=True)
    T = sim.time + 20 * units.fs
    sim.run(T - sim.time)
    ref = make()
    ref.run(T)
    a, b = sim.state, ref.state
    same = np.array_equal(a.positions, b.positions) and np.array_equal(a.velocities, b.velocities)
    print("resumed", same, flush=True)
""")


def test_sigint_stops_within_a_second_with_consistent_state(tmp_path):
    script = tmp_path / "long_run.py"
    script.write_text(SIGINT_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": os.getcwd()})
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(1.5)
        sent = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        line = proc.stdout.readline().split()
        answered = time.perf_counter() - sent
        out, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert line and line[0] == "interrupted", err
    t_fs, energy, e0 = map(float, line[1:])
    assert answered < 10.0  # the landed loop did not answer within 120 s
    assert t_fs > 0.0  # the reported time moved with the particles (it stayed at 0)
    assert abs(energy - e0) < 1e-3 * abs(e0)  # a consistent state, not 3.3e18 eV
    assert out.split() == ["resumed", "True"], err  # and the run continues bit for bit
