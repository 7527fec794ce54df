"""The Nose-Hoover chain thermostat (avimd.NoseHoover): its event is ASE's chain operator
(NoseHooverChainThermostat.integrate_nhc) to round-off, the chain's state and energy
included; a run reaches the target temperature with the total energy less the thermostat's
work conserved to the integration error (second order in the step); zero momentum kept;
restarts bit for bit; configs; bad inputs named."""

import numpy as np
import pytest
from ase import units
from ase.md.nose_hoover_chain import NoseHooverChainThermostat

from avimd import InputError, NoseHoover, Simulation, Subsystem
from potentials.forcing import KB_EV_PER_K, NO_UPDATE, NoseHooverChain, \
    nose_hoover_chain_kernel

from test_bussi import argon, lj
from test_forcing import CHAIN_CONFIG


@pytest.mark.parametrize("chain, loops", [(3, 1), (1, 1), (4, 3)])
def test_an_event_is_ases_chain_operator(chain, loops):
    rng = np.random.default_rng(chain + loops)
    n = 20
    m = rng.uniform(1.0, 40.0, n)
    v = rng.normal(0.0, 0.01, (n, 3))
    temperature, tau, h = 300.0, 50 * units.fs, 2 * units.fs
    ndof = 3 * n - 3
    ase_chain = NoseHooverChainThermostat(ndof=ndof, masses=m[:, None],
                                          temperature_K=temperature, tdamp=tau, tchain=chain,
                                          tloop=loops)
    p = v * m[:, None]
    mine = NoseHooverChain(temperature, tau, chain=chain, loops=loops)
    idx, params, iwork, fwork = mine.arrays(np.arange(n), np.zeros((n, 3)), np.zeros(3))
    assert fwork[0] == NO_UPDATE
    params[0, mine.dof_column] = ndof
    for tick in range(60):
        p = ase_chain.integrate_nhc(p, h)
        ke = 0.5 * (m[:, None] * v ** 2).sum()
        work = nose_hoover_chain_kernel(np.zeros((n, 3)), v, 1.0 / m, np.zeros(3), idx, params,
                                        iwork, fwork, 0.0, h, tick, 0)
        assert np.isclose(work, 0.5 * (m[:, None] * v ** 2).sum() - ke, rtol=1e-10,
                          atol=1e-16)
    scale = np.abs(p).max()
    assert np.abs(v * m[:, None] - p).max() < 1e-13 * scale
    assert np.allclose(fwork[1:1 + chain], ase_chain._eta, rtol=1e-12, atol=1e-14)
    assert np.allclose(fwork[1 + chain:], ase_chain._p_eta, rtol=1e-12, atol=1e-14)
    assert np.isclose(mine.chain_energy(fwork, ndof), ase_chain.get_thermostat_energy(),
                      rtol=1e-11, atol=1e-15)
    assert np.isclose(fwork[0], (m[:, None] * v ** 2).sum(), rtol=1e-12)
    assert abs(ase_chain._p_eta[0]) > 1e-3  # the chain moved


def run(h, duration, sample):
    sim = Simulation(argon(), [Subsystem(lj(), h), NoseHoover(80.0, 250 * units.fs, h)])
    temps, effective, energy = [], [], []
    for _ in range(int(round(duration / sample))):
        sim.run(sample)
        temps.append(sim.temperature())
        energy.append(sim.total_energy())
        effective.append(energy[-1] - sum(sim.forcing_work().values()))
    return sim, np.array(temps), np.array(energy), np.array(effective)


def test_a_run_reaches_its_temperature_and_conserves_its_extended_energy():
    """LJ argon at 80 K from about 10 K: the mean temperature (after the chain settles) is
    the target's; the total energy less the chain's work on the atoms stays put while the
    energy moves by the heat exchanged, with a fluctuation that falls as h^2; a total
    momentum of zero stays zero."""
    sim, temps, energy, effective = run(10 * units.fs, 40000 * units.fs, 100 * units.fs)
    assert sim._packed.par[sim._packed.par_ptr[1] + 2] == sim.degrees_of_freedom == 3 * 108
    assert abs(temps[100:].mean() - 80.0) < 4.0
    assert np.ptp(energy) > 1.0 and np.ptp(effective) < 0.01 * np.ptp(energy)
    assert np.abs(sim.linear_momentum()).max() < 1e-12
    assert "NoseHoover" in sim.not_conserved["total_energy"]
    # second order: halving the step quarters the extended energy's fluctuation
    coarse = run(10 * units.fs, 4000 * units.fs, 50 * units.fs)[3]
    fine = run(5 * units.fs, 4000 * units.fs, 50 * units.fs)[3]
    ratio = coarse.std() / fine.std()
    assert 3.0 < ratio < 5.5, ratio


def test_a_checkpoint_continues_the_chain_bit_for_bit(tmp_path):
    h = 10 * units.fs

    def make():
        return Simulation(argon(), [Subsystem(lj(), h), NoseHoover(50.0, 100 * units.fs, h,
                                                                    chain=4, loops=2)])

    whole, split = make(), make()
    whole.run(2000 * units.fs)
    split.run(800 * units.fs)
    split.save_checkpoint(tmp_path / "n.npz")
    back = Simulation.from_checkpoint(tmp_path / "n.npz")
    back.run(1200 * units.fs)
    assert np.array_equal(back.get_positions(), whole.get_positions())
    assert back.forcing_work() == whole.forcing_work()
    assert back.subsystems[1].potential.parameters() == {"temperature_K": 50.0,
                                                         "tau": 100 * units.fs, "chain": 4,
                                                         "loops": 2}


@pytest.mark.parametrize("kwargs, message", [
    (dict(temperature_K=300.0, tau=0.0), "tau = 0 ASE time must be > 0"),
    (dict(temperature_K=300.0, tau=1.0, chain=0), "chain must be a whole number from 1"),
    (dict(temperature_K=300.0, tau=1.0, loops=1.5), "loops must be a whole number from 1"),
    (dict(temperature_K=-3.0, tau=1.0), "temperature_K = -3 K must be >= 0"),
])
def test_bad_inputs_are_named(kwargs, message):
    with pytest.raises(InputError, match=f"NoseHoover: {message}"):
        NoseHoover(dt=units.fs, **kwargs)


def test_zero_kelvin_is_refused_by_name():
    with pytest.raises(InputError, match=r"subsystem 'nosehoover1' .*NoseHoover at 0 K"):
        Simulation(argon(), [Subsystem(lj(), units.fs), NoseHoover(0.0, 100.0, units.fs)])


def test_config_nose_hoover_thermostat(tmp_path):
    from avimd.config import Config, ConfigError

    extra = """
[thermostat]
kind = "nose_hoover"
temperature_K = 120.0
tau_ps = 0.5
chain = 5
dt_fs = 10.0
"""
    sim, _, _, _ = Config.from_string(CHAIN_CONFIG.format(extra=extra), base=tmp_path).prepare()
    bath = sim.subsystems[-1].potential
    assert isinstance(bath, NoseHooverChain) and bath.chain == 5 and bath.loops == 1
    assert bath.tau == pytest.approx(500 * units.fs)
    assert np.isclose(sim._packed.par[sim._packed.par_ptr[len(sim.subsystems) - 1] + 1],
                      KB_EV_PER_K * 120.0)
    with pytest.raises(ConfigError, match="thermostat.chain"):
        Config.from_string(CHAIN_CONFIG.format(extra=extra.replace("chain = 5", 'chain = "5"')),
                           base=tmp_path).prepare()
