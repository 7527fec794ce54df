"""Energy-conserving time adaptation (avimd.energy_steps): the discrete energy equation solved
per event, checked against a plain-numpy Kane-Marsden-Ortiz integrator, the fixed-step AVI, the
bookkeeping energy and the momenta."""

import numpy as np
import pytest
from ase import Atoms, units
from numba import njit
from scipy.optimize import brentq

from avimd import InputError, Langevin, Simulation, SimulationError, Subsystem
from avimd.energy_steps import EnergySteppingAVI
from potentials import KERNEL_SIGNATURE, CustomPotential, LJCoulombPairs

EPS, SIG = 0.0104, 3.4  # argon [eV], [Å]
PAIRS = [(0, 1), (0, 2), (1, 2)]


def trimer():
    atoms = Atoms("Ar3", positions=[(0, 0, 0), (3.9, 0, 0), (1.7, 3.3, 0.4)])
    atoms.set_velocities(np.random.default_rng(3).normal(0.0, 0.004, (3, 3)))
    return atoms


def lj(pairs):
    return LJCoulombPairs(pairs, 0.0, SIG, EPS)


def split(h1, h2):
    """Pair (0, 1) on h1, the pairs of atom 2 on h2: every atom shared by the two."""
    return [Subsystem(lj([(0, 1)]), h1, name="a"), Subsystem(lj([(0, 2), (1, 2)]), h2, name="b")]


def lj_numpy(x):
    """V and forces of the three argon pairs, plain numpy."""
    energy, forces = 0.0, np.zeros_like(x)
    for i, j in PAIRS:
        d = x[j] - x[i]
        r2 = d @ d
        s6 = (SIG * SIG / r2) ** 3
        energy += 4 * EPS * (s6 * s6 - s6)
        f = 24 * EPS * (2 * s6 * s6 - s6) / r2 * d  # force on j
        forces[j] += f
        forces[i] -= f
    return energy, forces


def kmo_reference(atoms, h0, t_end):
    """Kane, Marsden and Ortiz's energy-momentum integrator for the Verlet discrete Lagrangian,
    one subsystem: v_{j+1/2} = v_{j-1/2} + (h_{j-1} + h_j)/2 F_j / m, x_{j+1} = x_j + h_j
    v_{j+1/2}, with h_j the root nearest h_{j-1} of E_d(j) = E_d(0),
    E_d = m |v_{j+1/2}|^2 / 2 + (V_j + V_{j+1}) / 2 (brentq). Returns x and v at t_end."""
    m = atoms.get_masses()[:, None]
    x, v = atoms.get_positions(), atoms.get_velocities()
    e, f = lj_numpy(x)
    v = v + 0.5 * h0 * f / m
    e0 = 0.5 * np.sum(m * v * v) + 0.5 * (e + lj_numpy(x + h0 * v)[0])
    t, h_prev = h0, h0
    x = x + h0 * v
    while True:
        e, f = lj_numpy(x)

        def g(h):
            vp = v + 0.5 * (h_prev + h) * f / m
            return 0.5 * np.sum(m * vp * vp) + 0.5 * (e + lj_numpy(x + h * vp)[0]) - e0

        lo = hi = h_prev
        while np.sign(g(lo)) == np.sign(g(hi)):
            lo, hi = lo / 1.01, hi * 1.01
            assert hi < 2 * h0, "no root near the previous step"
        h = brentq(g, lo, hi, xtol=1e-15 * h0, rtol=1e-15)
        v = v + 0.5 * (h_prev + h) * f / m
        if t + h > t_end:
            return x + (t_end - t) * v, v
        x, t, h_prev = x + h * v, t + h, h


def test_one_subsystem_is_kane_marsden_ortiz_and_conserves_its_discrete_energy():
    h = 2 * units.fs
    run = EnergySteppingAVI(trimer(), [Subsystem(lj(PAIRS), h, name="lj")], tol=1e-13)
    drift = []
    for _ in range(20):
        run.run(10 * units.fs)
        drift.append(run.discrete_energy() - run.initial_energy)
    assert run.fallbacks == {"lj": 0}  # every event found its step (checked, not assumed)
    assert max(map(abs, drift)) < 10 * run.tolerance
    # the steps moved: this is not the fixed-step run
    lo, hi = run.step_range["lj"]
    assert hi - lo > 0.05 * h
    x_ref, v_ref = kmo_reference(trimer(), h, run.time)
    assert np.abs(run.get_positions() - x_ref).max() < 1e-7  # Å, over 100 events
    assert np.abs(run._sim._v - v_ref).max() < 1e-9


def test_shared_particles_keep_the_bookkeeping_energy_and_momenta_exact():
    atoms = trimer()
    run = EnergySteppingAVI(atoms, split(2 * units.fs, 2 * 1.37 * units.fs), tol=1e-13)
    p0 = atoms.get_momenta().sum(axis=0)
    l0 = np.cross(atoms.positions, atoms.get_momenta()).sum(axis=0)
    worst = 0.0
    for _ in range(20):  # 140 fs: before the first turning point without a step (150 fs)
        run.run(7 * units.fs)
        worst = max(worst, abs(run.discrete_energy() - run.initial_energy))
        # momenta of the AVI velocities: exact whatever the solver chose
        assert np.abs(run.linear_momentum() - p0).max() < 1e-15
        assert np.abs(run.angular_momentum() - l0).max() < 1e-13
    assert run.fallbacks == {"a": 0, "b": 0}
    assert worst < 10 * run.tolerance
    # the incremental energy the solver aims with equals the one recomputed from the state
    assert abs(run._energy_state[1] - run.discrete_energy()) < 1e-14


def test_a_band_of_one_is_the_fixed_step_avi_with_every_event_a_fallback():
    h1, h2 = 4 * units.fs, 4 * 1.37 * units.fs  # incommensurate: no tied event times
    run = EnergySteppingAVI(trimer(), split(h1, h2), band=(1.0, 1.0))
    sim = Simulation(trimer(), split(h1, h2))
    run.run(300 * units.fs)
    sim.run(300 * units.fs)
    assert run.n_events == sim.n_events
    assert np.abs(run.get_positions() - sim.get_positions()).max() < 1e-12
    assert np.abs(run.get_velocities() - sim.get_velocities()).max() < 1e-14
    assert abs(run.total_energy() - sim.total_energy()) < 1e-14
    assert sum(run.fallbacks.values()) == run.n_events - 2  # all but the t = 0 half kicks
    assert run.energy_defect > 0.0
    assert run.step_range == {"a": (h1, h1), "b": (h2, h2)}


def test_fallbacks_are_counted_and_the_run_goes_on_with_exact_momenta():
    # long enough for the turning points where no step balances the energy
    atoms = trimer()
    run = EnergySteppingAVI(atoms, split(4 * units.fs, 4 * 1.37 * units.fs))
    run.run(1500 * units.fs)
    assert sum(run.fallbacks.values()) > 0
    assert run.energy_defect > 0.0
    assert np.abs(run.linear_momentum() - atoms.get_momenta().sum(axis=0)).max() < 1e-15
    lo, hi = run.band
    for name, (a, b) in run.step_range.items():
        h = {"a": 4 * units.fs, "b": 4 * 1.37 * units.fs}[name]
        assert lo * h * (1 - 1e-12) <= a <= b <= hi * h * (1 + 1e-12)
    # each event costs its evaluation plus its solver's trials
    assert sum(run.force_evaluations.values()) > 2 * run.n_events
    assert "fallbacks" in repr(run)


def test_reports_do_not_change_the_run():
    one = EnergySteppingAVI(trimer(), split(3 * units.fs, 4.1 * units.fs))
    one.run(150 * units.fs)
    two = EnergySteppingAVI(trimer(), split(3 * units.fs, 4.1 * units.fs))
    two.run(70 * units.fs)
    two.total_energy(), two.get_velocities()
    two.run(80 * units.fs)
    assert np.array_equal(one.get_positions(), two.get_positions())
    assert np.array_equal(one._sim._v, two._sim._v)


def test_a_run_blowing_up_stops_with_a_message_naming_the_subsystem():
    atoms = Atoms("Ar2", positions=[(0, 0, 0), (1.5, 0, 0)])  # deep in the wall
    run = EnergySteppingAVI(atoms, [Subsystem(lj([(0, 1)]), 5 * units.fs, name="wall")])
    with pytest.raises(SimulationError, match="subsystem 'wall'"):
        run.run(200 * units.fs)
    with pytest.raises(SimulationError):  # and stays failed
        run.run(1.0)


@njit(KERNEL_SIGNATURE, cache=True)
def _wall_that_raises(x, box, idx, params, iwork, fwork, forces):
    """A harmonic well in x that raises once its particle is past params[0, 0] Å."""
    if x[0, 0] > params[0, 0]:
        raise ValueError("past the wall")
    forces[0, 0] -= 0.1 * x[0, 0]
    return 0.05 * x[0, 0] ** 2


def test_an_exception_in_a_kernel_names_the_subsystem_and_leaves_the_run_failed():
    atoms = Atoms("Ar", positions=[(0.0, 0.0, 0.0)])
    atoms.set_velocities([(0.05, 0.0, 0.0)])  # amplitude 0.05 sqrt(m / k) = 1 Å
    pot = CustomPotential(_wall_that_raises, params=[[0.5]], translation_invariant=False,
                          rotation_invariant=False)
    run = EnergySteppingAVI(atoms, [Subsystem(pot, 5 * units.fs, name="well")])
    with pytest.raises(SimulationError, match="subsystem 'well' failed.*past the wall"):
        run.run(500 * units.fs)
    assert run.time <= 500 * units.fs and np.isfinite(run.get_positions()).all()
    with pytest.raises(SimulationError, match="past the wall"):
        run.run(1.0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(band=(1.5, 2.0)), "band"), (dict(band=(0.5,)), "band"), (dict(band="x"), "band"),
    (dict(tol=0.0), "tol"), (dict(tol="1e-12"), "tol"), (dict(tol=np.nan), "tol"),
])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(InputError, match=match):
        EnergySteppingAVI(trimer(), split(2 * units.fs, 3 * units.fs), **kwargs)


def test_what_it_cannot_do_is_refused_by_name():
    with pytest.raises(InputError, match="'t'.*forcing"):
        EnergySteppingAVI(trimer(), split(2 * units.fs, 3 * units.fs) + [
            Langevin(30.0, 0.01 / units.fs, dt=2 * units.fs, phase=0.0, name="t")])
    with pytest.raises(InputError, match="phase"):
        EnergySteppingAVI(trimer(), [Subsystem(lj(PAIRS), 2 * units.fs, name="p", phase=0.5)])
    with pytest.raises(InputError, match="duration"):
        EnergySteppingAVI(trimer(), split(2 * units.fs, 3 * units.fs)).run(-1.0)
