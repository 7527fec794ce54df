"""Forced and stochastic subsystems: Damping, Langevin, PairwiseLangevin, phases, the naive twin
with velocity-update events, reproducibility and checkpoints of the random state."""

import math

import numpy as np
import pytest
from ase import Atoms, units
from ase.build import bulk

from avimd import Damping, InputError, Langevin, PairwiseLangevin, Simulation, Subsystem
from potentials import CustomPotential, HarmonicBond, LennardJones
from potentials.noise import normal3, subsystem_key

from conftest import ARGON, chain_cluster, lj_cluster, trap_kernel
from reference import bond_energy_forces, lj_energy_forces, naive_avi


def trap(k):
    """V = k/2 |x|^2 on every particle of the subsystem."""
    return CustomPotential(trap_kernel, params=[[k, 0.0, 0.0, 0.0]],
                           translation_invariant=False, rotation_invariant=False)


def particles(n, seed=0, spread=0.3, speed=0.02):
    rng = np.random.default_rng(seed)
    atoms = Atoms(f"Ar{n}", positions=rng.normal(scale=spread, size=(n, 3)))
    atoms.set_velocities(rng.normal(scale=speed, size=(n, 3)))
    return atoms


# ------------------------------------------------------------------------------ Damping
def test_damped_oscillator_follows_the_forced_del_recurrence_to_round_off():
    """Force and Damping on one step: the recurrence written out here, the lecture's
    f+ = -lambda (q_{k+1} - q_k) / h with lambda = friction m h."""
    k_spring, friction, h, steps = 0.7, 0.02 / units.fs, 0.9 * units.fs, 400
    atoms = particles(5)
    sim = Simulation(atoms, [Subsystem(trap(k_spring), h, name="trap"),
                             Damping(friction, h, name="friction")])
    sim.run(steps * h)
    x, v, m = atoms.get_positions(), atoms.get_velocities(), atoms.get_masses()[:, None]
    v = v + 0.5 * h * (-k_spring * x) / m  # t = 0: the half kick; Damping stores q_0
    q_prev = x.copy()
    for n in range(1, steps + 1):
        x = x + v * (n * h - (n - 1) * h)  # the loop's drift: the difference of event times
        v = v + h * (-k_spring * x) / m  # the force's kick
        v = v - friction * (x - q_prev)  # m (v+ - v-) = f+ = -friction m (q_k - q_{k-1})
        q_prev = x
    v_report = v - 0.5 * h * (-k_spring * x) / m  # the force's pending half impulse
    assert np.allclose(sim.get_positions(), x, rtol=0, atol=1e-13 * np.abs(x).max())
    assert np.allclose(sim.get_velocities(), v_report, rtol=0, atol=1e-13 * np.abs(v).max())
    assert sim.state.velocities == pytest.approx(v, abs=1e-13 * np.abs(v).max())


def test_damping_decays_at_the_continuous_rate_to_first_order_in_h():
    """Free particles: speed ~ (1 - friction h)^k; the rate's error halves with h."""
    friction = 0.05 / units.fs
    errors = []
    for h in (1.0 * units.fs, 0.5 * units.fs, 0.25 * units.fs):
        atoms = particles(4, seed=2)
        sim = Simulation(atoms, [Damping(friction, h)], max_displacement=None)
        t = 40 * units.fs
        sim.run(t)
        v0, vt = atoms.get_velocities(), sim.get_velocities()
        rate = -np.log(np.linalg.norm(vt, axis=1) / np.linalg.norm(v0, axis=1)) / t
        assert np.allclose(rate, rate[0], rtol=1e-9)  # one rate for every particle
        errors.append(rate[0] / friction - 1.0)
    assert 0 < errors[0] < 0.05
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.1)
    assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.1)


def test_damping_work_balances_the_energy():
    """E(t) - W_friction(t) stays at E(0) (up to the integrator's own energy error)."""
    atoms = particles(6, seed=3)
    h = 0.5 * units.fs
    sim = Simulation(atoms, [Subsystem(trap(0.5), h), Damping(0.01 / units.fs, h)])
    e0 = sim.total_energy()
    sim.run(300 * units.fs)
    work = sim.forcing_work()
    assert list(work) == ["damping1"] and work["damping1"] < -0.5 * e0
    # the reported energy differs from the AVI one by O(h^2): compare within that
    assert sim.total_energy() - work["damping1"] == pytest.approx(e0, rel=2e-2)


def test_damping_restarts_after_set_state():
    """After set_positions the stored previous positions belong to the old state: the next
    Damping event applies no friction instead of a huge impulse."""
    atoms = particles(3, seed=4)
    h = 1.0 * units.fs
    sim = Simulation(atoms, [Damping(0.1 / units.fs, h)], max_displacement=None)
    sim.run(5 * h)
    v_before = sim.get_velocities()
    sim.set_positions(sim.get_positions() + 50.0)
    sim.run(h)
    assert np.allclose(sim.get_velocities(), v_before)


def test_damping_refuses_a_step_that_overshoots():
    with pytest.raises(InputError, match=r"friction \* dt = 2 must be < 1"):
        Damping(2.0, 1.0)


# ---------------------------------------------------------------------------- Langevin
def _trap_samples(phase, h_omega=1.5, n=1000, samples=150, seed=1):
    """<x^2> / (kT / k), and the mean temperature of the synchronized velocities and of the
    thermostat's, over 1000 harmonic traps under a force on h and Langevin on h at ``phase``,
    all divided by the target."""
    k_spring, temperature = 1.0, 300.0
    atoms = particles(n, seed=seed, spread=0.1, speed=0.0)
    m = atoms.get_masses()[0]
    h = h_omega / math.sqrt(k_spring / m)
    sim = Simulation(atoms, [Subsystem(trap(k_spring), h),
                             Langevin(temperature, 1.0 / h, h, phase=phase, seed=seed)],
                     max_displacement=None)
    sim.run(100 * h)
    xs, t_sync, t_bath = [], [], []
    for _ in range(samples):
        sim.run(4 * h)
        xs.append(sim.get_positions())
        t_sync.append(sim.temperature())
        t_bath.append(sim.thermostat_temperature())
    return (np.var(xs) / (units.kB * temperature / k_spring), np.mean(t_sync) / temperature,
            np.mean(t_bath) / temperature)


def test_baoab_samples_the_exact_position_variance_at_h_omega_1_5():
    """A force on h and Langevin on h at phase 1/2 is BAOAB, exact for the configurations of a
    harmonic trap at any stable step; the thermostat at the kick times is biased. BAOAB's
    full-step velocities read (1 - h^2 w^2 / 4) of the temperature, the ones its thermostat
    leaves (thermostat_temperature, OpenMM LangevinMiddle's) the temperature itself."""
    baoab, t_sync, t_bath = _trap_samples(0.5)
    at_kicks, _, _ = _trap_samples(0.0)
    assert baoab == pytest.approx(1.0, abs=0.03)  # 450k samples, correlated over ~1 h
    assert at_kicks > 1.3  # tens of percent off (about 2.6 here)
    assert t_sync == pytest.approx(1.0 - 1.5 ** 2 / 4, rel=0.03)
    assert t_bath == pytest.approx(1.0, abs=0.02)


def test_thermostat_temperature_names_its_bath_and_restarts(tmp_path):
    atoms = particles(20, seed=2, spread=0.1, speed=0.0)
    h = 1.0 * units.fs
    subs = [Subsystem(trap(1.0), h), Langevin(300.0, 0.1 / h, h, name="a"),
            Langevin(300.0, 0.1 / h, h, particles=[0, 1], name="b")]
    sim = Simulation(atoms, subs, max_displacement=None)
    assert math.isnan(sim.thermostat_temperature("a"))  # no event yet
    with pytest.raises(InputError, match="2 Langevin subsystems \\(a, b\\); name one"):
        sim.thermostat_temperature()
    with pytest.raises(InputError, match="no Langevin subsystem named 'c'"):
        sim.thermostat_temperature("c")
    sim.run(3 * h)
    assert np.isfinite(sim.thermostat_temperature("b"))
    sim.save_checkpoint(tmp_path / "bath.npz")  # the record is part of the workspace
    again = Simulation.from_checkpoint(tmp_path / "bath.npz", subsystems=subs)
    assert again.thermostat_temperature("b") == sim.thermostat_temperature("b")
    sim.set_state(velocities=sim.get_velocities())
    assert math.isnan(sim.thermostat_temperature("b"))
    with pytest.raises(InputError, match="no Langevin subsystem"):
        Simulation(atoms, subs[:1], max_displacement=None).thermostat_temperature()
    # with nothing else acting, the velocities its last update left are the current ones
    alone = Simulation(atoms, [Langevin(300.0, 0.1 / h, h)], max_displacement=None)
    alone.run(3 * h)
    assert alone.thermostat_temperature() == pytest.approx(alone.temperature(), rel=1e-13)


def test_langevin_matches_the_naive_twin_with_every_event_kind():
    """Forces, Damping and Langevin at phases on incommensurate steps: the compiled loop against
    tests/reference.naive_avi, with the OU update written out in numpy (the noise taken from
    the same counter-based stream)."""
    atoms, bonds, _ = chain_cluster(n_chains=2, n_beads=4)
    n = len(atoms)
    half = np.arange(0, n, 2)
    steps = (1.1 * units.fs, math.pi * units.fs, math.sqrt(2) * units.fs, 0.7 * units.fs)
    friction, temperature, seed = 0.05 / units.fs, 250.0, 7
    subs = [Subsystem(HarmonicBond(bonds, k=2.0, r0=3.8), steps[0], name="bonds", phase=0.25),
            Subsystem(LennardJones(cutoff=8.5, **ARGON), steps[1], name="lj"),
            Langevin(temperature, friction, steps[2], particles=half, seed=seed, name="bath"),
            Damping(0.01 / units.fs, steps[3], particles=[1, 2, 5], phase=0.6, name="drag")]
    key = subsystem_key(seed, 2)
    kt = units.kB * temperature

    def ou(y, u, mm, tick):
        a = math.exp(-friction * steps[2])
        z = np.array([normal3(key, tick, i) for i in range(len(u))])
        return a * u + np.sqrt((1 - a * a) * kt / mm)[:, None] * z

    prev = {}

    def drag(y, u, mm, tick):
        out = u - 0.01 / units.fs * (y - prev["q"]) if "q" in prev else u
        prev["q"] = y.copy()
        return out

    everyone = np.arange(n)
    parts = [
        (lambda y: bond_energy_forces(y, bonds, 2.0, 3.8)[1], everyone, steps[0], 0.25, "force"),
        (lambda y: lj_energy_forces(y, ARGON["epsilon"], ARGON["sigma"], 8.5)[1], everyone,
         steps[1]),
        (ou, half, steps[2], 0.5, "velocity"),
        (drag, np.array([1, 2, 5]), steps[3], 0.6, "velocity"),
    ]
    sim = Simulation(atoms, subs)
    x0, v0, m = atoms.get_positions(), atoms.get_velocities(), atoms.get_masses()
    t_end = 97.3 * units.fs
    sim.run(t_end)
    xr, vr, v_avi = naive_avi(x0, v0, m, parts, t_end)
    assert np.allclose(sim.get_positions(), xr, rtol=0, atol=1e-12 * np.abs(xr).max())
    assert np.allclose(sim.get_velocities(), vr, rtol=0, atol=1e-12 * np.abs(vr).max())
    assert np.allclose(sim.state.velocities, v_avi, rtol=0, atol=1e-12 * np.abs(v_avi).max())


def test_phase_of_a_force_matches_the_naive_twin_before_and_after_its_first_event():
    atoms = lj_cluster(n_side=2)
    h = 2.0 * units.fs
    lj = LennardJones(cutoff=8.0, **ARGON)
    parts = [(lambda y: lj_energy_forces(y, ARGON["epsilon"], ARGON["sigma"], 8.0)[1],
              np.arange(len(atoms)), h, 0.75, "force")]
    sim = Simulation(atoms, [Subsystem(lj, h, phase=0.75)])
    x0, v0, m = atoms.get_positions(), atoms.get_velocities(), atoms.get_masses()
    for t_end in (0.6 * units.fs, 1.5 * units.fs, 9.1 * units.fs):
        sim.run(t_end - sim.time)
        xr, vr, _ = naive_avi(x0, v0, m, parts, t_end)
        assert np.allclose(sim.get_positions(), xr, rtol=0, atol=1e-13 * np.abs(xr).max())
        assert np.allclose(sim.get_velocities(), vr, rtol=0, atol=1e-12 * np.abs(vr).max())


def _thermostatted(seed=0, temperature=200.0):
    atoms = lj_cluster(n_side=3)
    h = 2.0 * units.fs
    return Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), h),
                              Langevin(temperature, 0.02 / units.fs, h, seed=seed),
                              Langevin(temperature, 0.02 / units.fs, 3 * h, seed=seed,
                                       particles=np.arange(9))])


def test_langevin_is_reproducible_and_split_runs_are_bit_identical():
    a, b, c = _thermostatted(), _thermostatted(), _thermostatted(seed=1)
    a.run(200 * units.fs)
    b.run(73.1 * units.fs)
    b.run(126.9 * units.fs)
    c.run(200 * units.fs)
    assert np.array_equal(a.state.velocities, b.state.velocities)
    assert np.array_equal(a.get_positions(), b.get_positions())
    assert not np.allclose(a.state.velocities, c.state.velocities)


def test_langevin_checkpoint_restart_continues_the_same_noise(tmp_path):
    whole = _thermostatted()
    whole.run(150 * units.fs)
    part = _thermostatted()
    part.run(61.0 * units.fs)
    part.save_checkpoint(tmp_path / "c.npz")
    resumed = Simulation.from_checkpoint(tmp_path / "c.npz")
    assert [s.phase for s in resumed.subsystems] == [0.0, 0.5, 0.5]
    assert [type(s.potential).__name__ for s in resumed.subsystems][1] == "OrnsteinUhlenbeck"
    resumed.run(89.0 * units.fs)
    assert np.array_equal(resumed.state.velocities, whole.state.velocities)
    assert np.array_equal(resumed.state.ticks, whole.state.ticks)
    assert resumed.forcing_work() == whole.forcing_work()


def test_checkpoint_of_another_seed_is_refused(tmp_path):
    sim = _thermostatted(seed=3)
    sim.run(10 * units.fs)
    sim.save_checkpoint(tmp_path / "c.npz")
    other = _thermostatted(seed=4).subsystems
    with pytest.raises(InputError, match="random key differs"):
        Simulation.from_checkpoint(tmp_path / "c.npz", subsystems=other)


def test_two_baths_of_one_seed_draw_independent_noise():
    atoms = particles(400, seed=5, speed=0.0)
    h = 1.0 * units.fs
    sim = Simulation(atoms, [Langevin(300, 1.0 / h, h, particles=np.arange(200)),
                             Langevin(300, 1.0 / h, h, particles=np.arange(200, 400))],
                     max_displacement=None)
    sim.run(h)
    v = sim.get_velocities()
    r = np.corrcoef(v[:200].ravel(), v[200:].ravel())[0, 1]
    assert abs(r) < 0.1  # 600 pairs: independent within 2.5 sigma


def test_langevin_reaches_its_temperature_and_leaves_frozen_atoms_alone():
    from ase.constraints import FixAtoms

    atoms = lj_cluster(n_side=3)
    atoms.set_constraint(FixAtoms([0, 1]))
    h = 2.0 * units.fs
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), h),
                             Langevin(40.0, 0.05 / units.fs, h, seed=2)])
    temps = []
    for _ in range(40):
        sim.run(50 * units.fs)
        v = sim.get_velocities()
        temps.append((sim.masses[2:] * (v[2:] ** 2).sum(1)).sum() / (3 * 25 * units.kB))
    assert np.mean(temps[10:]) == pytest.approx(40.0, rel=0.12)
    assert np.array_equal(sim.state.velocities[:2], np.zeros((2, 3)))


@pytest.mark.parametrize("kwargs, message", [
    (dict(temperature_K=-1.0, friction=0.01, dt=1.0), "temperature_K = -1 K must be >= 0"),
    (dict(temperature_K="300", friction=0.01, dt=1.0), "temperature_K must be a number"),
    (dict(temperature_K=300.0, friction=math.nan, dt=1.0), "friction = nan is not finite"),
    (dict(temperature_K=300.0, friction=0.01, dt=1.0, seed=-2), r"seed = -2 must be in"),
    (dict(temperature_K=300.0, friction=0.01, dt=1.0, seed=1.5), "seed must be a non-negative"),
    (dict(temperature_K=300.0, friction=0.01, dt=1.0, phase=1.0), r"phase must be a number in"),
    (dict(temperature_K=300.0, friction=0.01, dt=1.0, phase=True), r"phase must be a number in"),
])
def test_langevin_bad_inputs_are_named(kwargs, message):
    with pytest.raises(InputError, match=message):
        Langevin(**kwargs)


# -------------------------------------------------------------------- PairwiseLangevin
def test_pairwise_langevin_conserves_momentum_to_round_off_while_thermostatting():
    """1e5 events of LJ and the pairwise thermostat: P (and, open, L) conserved to round-off
    while the temperature reaches the target; a Langevin bath does not conserve P."""
    atoms = lj_cluster(n_side=4, temperature_scale=0.002)  # an open cluster of 64 atoms
    n, target = len(atoms), 60.0
    h = 4.0 * units.fs
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), h),
                             PairwiseLangevin(target, 0.05 / units.fs, 6.0, 0.7 * h, seed=1)])
    p0, l0 = sim.linear_momentum(), sim.angular_momentum()
    t0 = sim.kinetic_energy() / (1.5 * n * units.kB)
    temps = []
    while sim.n_events < 100_000:
        sim.run(400 * units.fs)
        temps.append(sim.kinetic_energy() / (1.5 * n * units.kB))
    # momentum scales: sum of |m v| and |x x m v| over the particles
    v = sim.state.velocities
    p_scale = (sim.masses * np.linalg.norm(v, axis=1)).sum()
    l_scale = (sim.masses * np.linalg.norm(np.cross(sim.get_positions(), v), axis=1)).sum()
    assert np.abs(sim.linear_momentum() - p0).max() < 1e-12 * p_scale
    assert np.abs(sim.angular_momentum() - l0).max() < 1e-11 * l_scale
    # an open cluster evaporates a little; the bound atoms sit near the target
    assert np.mean(temps[len(temps) // 2:]) == pytest.approx(target, rel=0.25)
    assert t0 < 0.5 * target  # it did heat up


def test_pairwise_langevin_pair_update_is_exact_ou_of_the_relative_velocity():
    """Two atoms: one event is u' = a u + sqrt((1 - a^2) kT / mu) xi along the separation, with
    the noise of pair (0, 1); the centre-of-mass velocity is untouched."""
    atoms = Atoms("ArHe", positions=[(0, 0, 0), (2.0, 1.0, 0.5)])
    atoms.set_velocities([(0.01, 0.0, -0.02), (-0.03, 0.02, 0.0)])
    friction, cutoff, temperature, h, seed = 0.1 / units.fs, 4.0, 500.0, 1.0 * units.fs, 9
    sim = Simulation(atoms, [PairwiseLangevin(temperature, friction, cutoff, h, seed=seed,
                                              phase=0.0)], max_displacement=None)
    x, v, m = atoms.get_positions(), atoms.get_velocities(), atoms.get_masses()
    d = x[0] - x[1]
    r = np.linalg.norm(d)
    e = d / r
    mu_inv = 1 / m[0] + 1 / m[1]
    a = math.exp(-friction * (1 - r / cutoff) ** 2 * h)
    from potentials.noise import normal1

    z = normal1(subsystem_key(seed, 0), 0, 0 * 2 + 1)
    u = e @ (v[0] - v[1])
    dp = ((a - 1) * u + math.sqrt((1 - a * a) * units.kB * temperature * mu_inv) * z) / mu_inv
    expected = v + np.array([dp / m[0] * e, -dp / m[1] * e])
    assert np.allclose(sim.state.velocities, expected, rtol=0, atol=1e-15)
    assert np.allclose(m @ sim.state.velocities, m @ v, rtol=0, atol=1e-15)


def test_pairwise_langevin_in_a_periodic_box_and_its_checkpoint(tmp_path):
    atoms = bulk("Ar", "fcc", a=5.26, cubic=True).repeat((2, 2, 2))
    atoms.rattle(0.05, seed=1)
    h = 5 * units.fs

    def make():
        return [Subsystem(LennardJones(cutoff=5.0, **ARGON), h),
                PairwiseLangevin(100.0, 0.05 / units.fs, 4.5, 2 * h, seed=2)]

    whole = Simulation(atoms, make())
    whole.run(400 * units.fs)
    part = Simulation(atoms, make())
    part.run(170 * units.fs)
    part.save_checkpoint(tmp_path / "c.npz")
    resumed = Simulation.from_checkpoint(tmp_path / "c.npz")
    assert resumed.rebuilt_workspaces == []
    resumed.run(230 * units.fs)
    assert np.array_equal(resumed.state.velocities, whole.state.velocities)
    assert np.abs(whole.linear_momentum()).max() < 1e-12 * (
        whole.masses * np.linalg.norm(whole.state.velocities, axis=1)).sum()
    assert whole.neighbor_list_builds()["pairwiselangevin1"] >= 1


def test_pairwise_langevin_cutoff_must_fit_the_box():
    atoms = bulk("Ar", "fcc", a=5.26, cubic=True)
    with pytest.raises(InputError, match="exceeds half the smallest periodic length"):
        Simulation(atoms, [PairwiseLangevin(100.0, 0.01, 4.0, 1.0)])


def test_state_object_is_read_only_and_names_the_raw_state():
    sim = _thermostatted()
    sim.run(31 * units.fs)
    s = sim.state
    with pytest.raises(ValueError):
        s.velocities[0, 0] = 1.0
    h = np.array([x.dt for x in sim.subsystems])
    phase = np.array([x.phase for x in sim.subsystems])
    assert np.array_equal(s.next_times, (s.ticks + phase) * h)
    assert s.time == sim.time and (s.clocks <= s.time + 1e-9).all()
    assert len(set(s.keys.tolist())) == 3


# ------------------------------------------------------------------- config, CLI, check
CHAIN_CONFIG = """
[system]
builder = "polymer_cluster"
options = {{ n_chains = 2, n_beads = 6, temperature_K = 30.0, seed = 0 }}

[[subsystems]]
name = "bonds"
potential = "HarmonicBond"
dt_fs = 4.0
parameters = {{ pairs = "bonds", k = 2.0, r0 = 3.8 }}

[[subsystems]]
name = "lj"
potential = "LennardJones"
dt_fs = 10.0
parameters = {{ epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }}
{extra}
[run]
duration_ps = 3.0
sync_fs = 60.0

[output]
h5md = "run.h5md"
traj = "run.traj"
overwrite = true
"""


def test_config_thermostat_section_and_forcing_entries(tmp_path):
    from avimd.config import Config

    extra = """
[[subsystems]]
potential = "damping"
dt_fs = 5.0
parameters = { friction_per_ps = 0.5 }

[thermostat]
temperature_K = 120.0
friction_per_ps = 2.0
dt_fs = 10.0
seed = 4
"""
    config = Config.from_string(CHAIN_CONFIG.format(extra=extra), base=tmp_path)
    sim, _, _, _ = config.prepare()
    names = sim.names
    assert names[-1] == "thermostat" and names[-2] == "damping2"
    bath = sim.subsystems[-1]
    assert bath.phase == 0.5 and bath.potential.seed == 4
    assert bath.potential.friction == pytest.approx(2.0 / (1000 * units.fs))
    assert sim.subsystems[-2].phase == 0.0
    assert set(sim.not_conserved) == {"linear_momentum", "angular_momentum", "total_energy"}
    assert "Langevin (thermostat)" in sim.not_conserved["linear_momentum"]


@pytest.mark.parametrize("extra, message", [
    ('[thermostat]\nkind = "nose"\ntemperature_K = 1.0\nfriction_per_ps = 1.0\ndt_fs = 2.0\n',
     "thermostat.kind"),
    ('[thermostat]\ntemperature_K = 1.0\ndt_fs = 2.0\n', "needs friction_per_ps"),
    ('[thermostat]\ntemperature_K = 1.0\nfriction_per_ps = 1.0\n', "thermostat.dt_fs"),
    ('[thermostat]\ntemperature_K = 1.0\nfriction_per_ps = 1.0\ndt_fs = 2.0\nseed = "a"\n',
     "thermostat.seed"),
    ('[thermostat]\ntemperature_K = 1.0\nfriction_per_ps = 1.0\ndt_fs = 2.0\nphase = 1.5\n',
     "phase must be a number in"),
    ('[[subsystems]]\npotential = "langevin"\ndt_fs = 2.0\n'
     'parameters = { temperature_K = 1.0, friction_per_ps = 1.0, cutoff = 3.0 }\n',
     r"subsystems\[2\].cutoff"),
])
def test_config_thermostat_errors_are_named(tmp_path, extra, message):
    from avimd.config import Config
    from avimd.errors import InputError as Err

    with pytest.raises(Err, match=message):
        Config.from_string(CHAIN_CONFIG.format(extra=extra), base=tmp_path).prepare()


def _run_then_check(tmp_path, monkeypatch, capsys, extra, checked):
    """``avimd run`` of CHAIN_CONFIG with ``extra``, then ``avimd check`` of each file in
    ``checked``: the run's report and ``{file: {quantity: its table line}}``."""
    from avimd.cli import main

    (tmp_path / "run.toml").write_text(CHAIN_CONFIG.format(extra=extra))
    monkeypatch.chdir(tmp_path)
    assert main(["run", "run.toml", "--quiet"]) == 0
    report = capsys.readouterr().out
    tables = {}
    for name in checked:
        assert main(["check", name, "--tol-momentum", "1e-12"]) == 0, name
        out = capsys.readouterr().out
        tables[name] = {line.split()[0]: line for line in out.splitlines() if line.strip()}
    return report, tables


def test_avimd_run_and_check_mark_momentum_not_conserved_under_langevin(tmp_path, monkeypatch,
                                                                         capsys):
    extra = """
[thermostat]
temperature_K = 80.0
friction_per_ps = 5.0
dt_fs = 10.0
"""
    report, tables = _run_then_check(tmp_path, monkeypatch, capsys, extra,
                                     ("run.h5md", "run.traj"))
    assert "temperature: mean" in report
    assert "not conserved: Langevin (thermostat)" in report
    for name, lines in tables.items():
        assert "not conserved: Langevin (thermostat)" in lines["linear_momentum"], name
        assert "not conserved: Langevin (thermostat)" in lines["total_energy"], name
    import shutil

    from avimd.cli import main

    for name in ("run.h5md", "run.traj"):  # a suffix in any case is the same format
        shutil.copy(tmp_path / name, tmp_path / name.upper())
        assert main(["check", name.upper(), "--tol-momentum", "1e-12"]) == 0, name
        lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()
                 if line.strip()}
        for quantity in ("linear_momentum", "total_energy"):
            assert "not conserved: Langevin (thermostat)" in lines[quantity], name


def test_pairwise_langevin_run_passes_a_round_off_momentum_check(tmp_path, monkeypatch, capsys):
    """The momentum-conserving thermostat: avimd check finds P and L conserved to round-off
    (no note) while the energy is marked."""
    extra = """
[thermostat]
kind = "pairwise_langevin"
temperature_K = 80.0
friction_per_ps = 20.0
cutoff = 6.0
dt_fs = 10.0
"""
    _, tables = _run_then_check(tmp_path, monkeypatch, capsys, extra, ("run.h5md",))
    lines = tables["run.h5md"]
    assert "not conserved" not in lines["linear_momentum"]
    assert "not conserved" not in lines["angular_momentum"]
    assert "PairwiseLangevin (thermostat)" in lines["total_energy"]


def test_boltzmann_constant_matches_ase():
    from potentials.forcing import KB_EV_PER_K

    assert KB_EV_PER_K == units.kB


def test_ase_workflow_with_a_calculator_subsystem_and_a_langevin_bath(tmp_path):
    """An ASE calculator (EMT) drives the force subsystem of an AVI ASE dynamics with a
    Langevin bath on its own step: reproducible, and the bath heats the crystal."""
    from ase.build import bulk
    from ase.calculators.emt import EMT
    from ase.io import read

    from avimd import AVI
    from potentials import ASECalculator

    def run(path):
        atoms = bulk("Cu", cubic=True).repeat((2, 2, 2))
        atoms.rattle(0.01, seed=1)
        h = 2 * units.fs
        subs = [Subsystem(ASECalculator(EMT()), h, name="emt"),
                Langevin(600.0, 0.05 / units.fs, 2 * h, seed=5, name="bath")]
        dyn = AVI(atoms, 10 * units.fs, subsystems=subs, trajectory=str(path))
        dyn.run(30)
        dyn.close()
        return atoms, dyn

    a, dyn = run(tmp_path / "a.traj")
    b, _ = run(tmp_path / "b.traj")
    assert np.array_equal(a.get_momenta(), b.get_momenta())
    assert a.get_temperature() > 150.0  # from ~0 K towards 600 K in 300 fs
    frames = read(tmp_path / "a.traj", index=":")
    assert len(frames) == 31 and "Langevin (bath)" in frames[-1].info["avimd_not_conserved"]


def test_compare_plans_with_a_thermostat_step_report_temperature_and_potential_energy(tmp_path):
    """A plan gives the thermostat's step like any subsystem's; NVT rows carry T, <PE> and
    std PE, and are marked as not conserving energy."""
    from avimd.compare import compare

    extra = """
[thermostat]
temperature_K = 60.0
friction_per_ps = 10.0
dt_fs = 10.0

[compare]
duration_ps = 0.6
sample_fs = 60.0
plans = [
  { name = "nested", dt_fs = { bonds = 2.0, lj = 10.0, thermostat = 10.0 } },
  { name = "AVI", dt_fs = { bonds = 3.0, lj = 12.0, thermostat = 5.0 } },
]
"""
    rows = compare(CHAIN_CONFIG.format(extra=extra))
    assert [r["plan"] for r in rows] == ["nested", "AVI"]
    for r in rows:
        assert r["dt_fs"]["thermostat"] in (10.0, 5.0)
        assert 0 < r["temperature_K"] < 1000 and r["potential_energy_std"] > 0
        assert "Langevin (thermostat)" in r["not_conserved"]["total_energy"]
    assert rows[0]["force_evaluations"]["thermostat"] == 60  # at (j + 1/2) 10 fs
    assert rows[1]["force_evaluations"]["thermostat"] == 120  # at (j + 1/2) 5 fs up to 600 fs


def test_counter_based_noise_is_standard_normal_and_independent():
    """potentials.noise against scipy's normal distribution: moments, a KS test, and no
    correlation between components, neighbouring slots, ticks and keys."""
    from numba import njit
    from scipy import stats

    @njit
    def draw(key, tick, n):
        out = np.empty((n, 3))
        for i in range(n):
            out[i, 0], out[i, 1], out[i, 2] = normal3(key, tick, i)
        return out

    z = draw(subsystem_key(3, 0), 5, 200_000)
    assert np.allclose(z.mean(axis=0), 0.0, atol=0.01)
    assert np.allclose(z.var(axis=0), 1.0, atol=0.015)
    assert np.allclose((z ** 4).mean(axis=0), 3.0, atol=0.06)
    for d in range(3):
        assert stats.kstest(z[:, d], "norm").pvalue > 1e-3
    others = [z[1:, 0], draw(subsystem_key(3, 0), 6, 200_000)[:-1, 0],
              draw(subsystem_key(3, 1), 5, 200_000)[:-1, 0],
              draw(subsystem_key(4, 0), 5, 200_000)[:-1, 0], z[:-1, 1], z[:-1, 2]]
    for other in others:
        assert abs(np.corrcoef(z[:-1, 0], other)[0, 1]) < 0.01
    assert np.array_equal(draw(7, 2, 10), draw(7, 2, 10))  # a pure function of its counters
