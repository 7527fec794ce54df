"""Bussi, Donadio and Parrinello's stochastic velocity rescaling (avimd.Bussi): one update's
kinetic-energy law against its analytic moments and, where it is a pure resampling, against
scipy's chi-squared law; canonical sampling in a run (the mean and the spread of the
temperature); the conserved effective energy; zero momentum kept; the degrees of freedom of
constrained and frozen atoms; reproducible and restartable noise; configs; bad inputs named."""

import numpy as np
import pytest
from ase import units
from ase.build import bulk
from scipy import stats

from avimd import BondConstraints, Bussi, InputError, Simulation, Subsystem
from potentials import LennardJones
from potentials.forcing import KB_EV_PER_K, NO_UPDATE, stochastic_rescaling_kernel

from test_forcing import CHAIN_CONFIG


def updates(ke, n_f, c, kt, n_draws, seed=7):
    """The kinetic energies one update draws from ``ke`` (n_f / 3 unit-mass particles moving
    along x), one draw per tick; c = exp(-h / tau)."""
    n = max(1, -(-n_f // 3))
    h = 1.0
    tau = np.inf if c == 1.0 else -h / np.log(c) if c > 0 else 1e-300
    params = np.array([[tau, kt, float(n_f)]])
    out = np.empty(n_draws)
    for tick in range(n_draws):
        v = np.zeros((n, 3))
        v[:, 0] = np.sqrt(2.0 * ke / n)
        fwork = np.full(1, NO_UPDATE)
        work = stochastic_rescaling_kernel(np.zeros((n, 3)), v, np.ones(n), np.zeros(3),
                                           np.zeros((0, 0), np.int64), params,
                                           np.zeros(1, np.int64), fwork, 0.0, h, tick, seed)
        out[tick] = 0.5 * (v ** 2).sum()
        assert np.isclose(work, out[tick] - ke, rtol=1e-12, atol=1e-15)
        assert np.isclose(fwork[0], 2.0 * out[tick], rtol=1e-12)
    return out


@pytest.mark.parametrize("n_f", [1, 2, 3, 30, 301])
def test_a_pure_resampling_draws_the_canonical_kinetic_energy(n_f):
    # c = 0 (tau << h): K' = K_t (s + r^2) / N_f, a chi-squared of N_f degrees of freedom
    # scaled by kT / 2, whatever K was (each branch of the chi-squared sampler: N_f - 1 = 0,
    # 1, even, odd)
    kt = 0.0258
    draws = updates(ke=5.0, n_f=n_f, c=0.0, kt=kt, n_draws=4000)
    result = stats.kstest(2.0 * draws / kt, stats.chi2(n_f).cdf)
    assert result.pvalue > 1e-3, result


@pytest.mark.parametrize("c, ke", [(0.9, 0.2), (0.5, 3.0), (0.99, 1.0)])
def test_one_update_has_the_analytic_mean_and_variance(c, ke):
    # E K' = K + (1 - c)(K_t - K); Var K' = 2 (1 - c)^2 K_t^2 / N_f + 4 c (1 - c) K K_t / N_f
    n_f, kt, n = 60, 0.03, 20000
    target = 0.5 * n_f * kt
    draws = updates(ke=ke, n_f=n_f, c=c, kt=kt, n_draws=n)
    mean = ke + (1 - c) * (target - ke)
    var = 2 * (1 - c) ** 2 * target ** 2 / n_f + 4 * c * (1 - c) * ke * target / n_f
    assert abs(draws.mean() - mean) < 5 * np.sqrt(var / n)
    assert abs(draws.var() / var - 1) < 5 * np.sqrt(2.0 / n) + 0.02


def argon(seed=0):
    """108 argon atoms (fcc, jittered), moving, with zero total momentum."""
    atoms = bulk("Ar", "fcc", a=5.26, cubic=True).repeat(3)
    atoms.rattle(0.05, seed=seed)
    v = np.random.default_rng(seed).normal(0, 0.002, atoms.positions.shape)
    atoms.set_velocities(v - v.mean(axis=0))
    return atoms


def lj():
    return LennardJones(0.0104, 3.4, cutoff=7.0)


def test_a_run_samples_the_canonical_temperature_and_conserves_its_effective_energy():
    """LJ argon at 80 K from 10 K: the mean temperature is the bath's, its spread the
    canonical T sqrt(2 / N_f); the total energy less the thermostat's work stays put while the
    energy itself moves by the heat exchanged; a total momentum of zero stays zero."""
    h, target = 10 * units.fs, 80.0
    sim = Simulation(argon(), [Subsystem(lj(), h), Bussi(target, 200 * units.fs, h, seed=3)])
    n_f = sim.degrees_of_freedom
    assert sim._packed.par[sim._packed.par_ptr[1] + 2] == n_f == 3 * 108
    temps, effective, energy = [], [], []
    for _ in range(400):
        sim.run(100 * units.fs)
        temps.append(sim.temperature())
        energy.append(sim.total_energy())
        effective.append(energy[-1] - sum(sim.forcing_work().values()))
    temps = np.array(temps[50:])
    assert abs(temps.mean() - target) < 3.0
    assert abs(temps.std() / (target * np.sqrt(2.0 / n_f)) - 1) < 0.25
    assert np.ptp(energy) > 1.0 and np.ptp(effective) < 0.005 * np.ptp(energy)
    assert np.abs(sim.linear_momentum()).max() < 1e-12
    assert "Bussi" in sim.not_conserved["total_energy"]


def test_constrained_and_frozen_atoms_are_counted():
    """Rigid argon dimers (BondConstraints): N_f is the simulation's (5 per dimer), and the
    temperature that count gives reaches the bath's; FixAtoms' atoms are not rescaled. A part
    of the atoms holding constrained ones, a part beside FixCom and a bath of frozen atoms
    only are refused by name."""
    from ase.constraints import FixAtoms, FixCom

    atoms = argon(seed=1)
    pairs = [(a, a + 1) for a in range(0, 100, 2)]
    x = atoms.positions
    for a, b in pairs:  # dimers 3.7 Å long
        x[b] = x[a] + 3.7 * (x[b] - x[a]) / np.linalg.norm(x[b] - x[a])
    atoms.positions = x
    atoms.set_constraint(FixAtoms([104, 105]))
    h = 5 * units.fs
    sim = Simulation(atoms, [Subsystem(lj(), h), Bussi(60.0, 100 * units.fs, h, seed=1)],
                     constraints=[BondConstraints(pairs)])
    assert sim.degrees_of_freedom == 3 * 106 - 50
    assert sim._packed.par[sim._packed.par_ptr[1] + 2] == sim.degrees_of_freedom
    x0 = sim.get_positions()[[104, 105]].copy()
    temps = []
    for _ in range(250):
        sim.run(50 * units.fs)
        temps.append(sim.temperature())
    assert abs(np.mean(temps[50:]) - 60.0) < 4.0
    assert np.array_equal(sim.get_positions()[[104, 105]], x0)
    # a part of the atoms: 3 per atom not frozen, so no constrained atom may be in it
    part = Simulation(argon(), [Subsystem(lj(), h), Bussi(60.0, 100 * units.fs, h,
                                                          particles=range(50))])
    assert part._packed.par[part._packed.par_ptr[1] + 2] == 150
    with pytest.raises(InputError, match=r"subsystem 'bussi1' .*: StochasticRescaling acts on "
                                         r"20 of the 108 atoms, some of them constrained"):
        Simulation(atoms, [Subsystem(lj(), h), Bussi(60.0, 100 * units.fs, h,
                                                     particles=range(20))],
                   constraints=[BondConstraints(pairs)])
    # FixCom beside a bath on every atom (a zero momentum stays zero), not on a part
    com = argon()
    com.set_momenta(com.get_momenta() + 0.01)
    com.set_constraint(FixCom())
    kept = Simulation(com, [Subsystem(lj(), h), Bussi(60.0, 100 * units.fs, h)])
    assert kept._packed.par[kept._packed.par_ptr[1] + 2] == 3 * 108 - 3
    kept.run(1000 * units.fs)
    assert np.abs(kept.linear_momentum()).max() < 1e-12
    with pytest.raises(InputError, match=r"FixCom.*linear momentum is not conserved: Bussi"):
        Simulation(com, [Subsystem(lj(), h), Bussi(60.0, 100 * units.fs, h, particles=[0, 1])])
    with pytest.raises(InputError, match="no degree of freedom to rescale"):
        Simulation(atoms, [Subsystem(lj(), h), Bussi(60.0, 100 * units.fs, h,
                                                     particles=[104, 105])])


def test_runs_are_reproducible_and_a_checkpoint_continues_the_same_noise(tmp_path):
    h = 10 * units.fs

    def make():
        return Simulation(argon(), [Subsystem(lj(), h), Bussi(50.0, 50 * units.fs, h, seed=9)])

    whole, split = make(), make()
    whole.run(2000 * units.fs)
    split.run(800 * units.fs)
    split.save_checkpoint(tmp_path / "b.npz")
    split.run(1200 * units.fs)
    assert np.array_equal(whole.get_velocities(), split.get_velocities())
    back = Simulation.from_checkpoint(tmp_path / "b.npz")
    back.run(1200 * units.fs)
    assert np.array_equal(back.get_positions(), whole.get_positions())
    assert back.forcing_work() == whole.forcing_work()
    other = Simulation(argon(), [Subsystem(lj(), h), Bussi(50.0, 50 * units.fs, h, seed=8)])
    other.run(2000 * units.fs)
    assert not np.array_equal(other.get_velocities(), whole.get_velocities())
    # a checkpoint restores the frozen atoms and FixCom after the simulation is made: the
    # degrees of freedom are counted again with them
    from ase.constraints import FixAtoms, FixCom

    for constraint, n_f in ((FixAtoms([0, 1, 2]), 3 * 105), (FixCom(), 3 * 108 - 3)):
        atoms = argon()
        atoms.set_constraint(constraint)
        run = Simulation(atoms, [Subsystem(lj(), h), Bussi(50.0, 50 * units.fs, h, seed=9)])
        run.run(500 * units.fs)
        run.save_checkpoint(tmp_path / "c.npz", overwrite=True)
        run.run(500 * units.fs)
        back = Simulation.from_checkpoint(tmp_path / "c.npz")
        assert back._packed.par[back._packed.par_ptr[1] + 2] == n_f == back.degrees_of_freedom
        back.run(500 * units.fs)
        assert np.array_equal(back.get_positions(), run.get_positions()), constraint


@pytest.mark.parametrize("kwargs, message", [
    (dict(temperature_K=-1.0, tau=1.0), "temperature_K = -1 K must be >= 0"),
    (dict(temperature_K=300.0, tau=0.0), "tau = 0 ASE time must be > 0"),
    (dict(temperature_K=300.0, tau=1.0, seed=-2), "seed = -2 must be in"),
])
def test_bad_inputs_are_named(kwargs, message):
    with pytest.raises(InputError, match=f"Bussi: {message}"):
        Bussi(dt=units.fs, **kwargs)


def test_config_bussi_thermostat(tmp_path):
    from avimd.config import Config, ConfigError

    extra = """
[thermostat]
kind = "bussi"
temperature_K = 120.0
tau_ps = 0.2
dt_fs = 10.0
seed = 4
"""
    sim, _, _, _ = Config.from_string(CHAIN_CONFIG.format(extra=extra), base=tmp_path).prepare()
    bath = sim.subsystems[-1]
    assert type(bath.potential).__name__ == "StochasticRescaling"
    assert bath.phase == 0.5 and bath.potential.seed == 4
    assert bath.potential.tau == pytest.approx(200 * units.fs)
    assert np.isclose(sim._packed.par[sim._packed.par_ptr[len(sim.subsystems) - 1] + 1],
                      KB_EV_PER_K * 120.0)
    with pytest.raises(ConfigError, match="thermostat .bussi. needs tau_ps"):
        Config.from_string(CHAIN_CONFIG.format(extra=extra.replace("tau_ps = 0.2\n", "")),
                           base=tmp_path).prepare()
