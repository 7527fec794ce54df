"""The compiled event loop against a naive AVI twin (tests/reference.py: plain numpy and heapq)
on incommensurate steps, so the reference no longer rests on invariants alone."""

import numpy as np
from ase import units

from avimd import Simulation, Subsystem
from potentials import HarmonicBond, LennardJones, UniformField

from conftest import ARGON, chain_cluster
from reference import bond_energy_forces, lj_energy_forces, naive_avi


def test_compiled_loop_matches_the_naive_twin_on_incommensurate_steps():
    atoms, bonds, _ = chain_cluster(n_chains=3, n_beads=5)
    n = len(atoms)
    subset = np.arange(0, n, 2)
    field = np.array([0.0, 0.002, -0.001])
    steps = (1.1 * units.fs, np.pi * units.fs, np.sqrt(2) * units.fs, 0.7 * units.fs)
    subs = [Subsystem(HarmonicBond(bonds, k=2.0, r0=3.8), steps[0], name="bonds"),
            Subsystem(LennardJones(cutoff=8.5, **ARGON), steps[1], name="lj"),
            Subsystem(LennardJones(cutoff=6.0, epsilon=0.002, sigma=3.0), steps[2],
                      particles=subset, name="lj_subset"),
            Subsystem(UniformField(field), steps[3], particles=[1, 4, 7], name="field")]

    everyone = np.arange(n)
    parts = [  # (forces on the particles from their positions, particles, step)
        (lambda y: bond_energy_forces(y, bonds, 2.0, 3.8)[1], everyone, steps[0]),
        (lambda y: lj_energy_forces(y, ARGON["epsilon"], ARGON["sigma"], 8.5)[1], everyone,
         steps[1]),
        (lambda y: lj_energy_forces(y, 0.002, 3.0, 6.0)[1], subset, steps[2]),
        (lambda y: np.broadcast_to(field, y.shape).copy(), np.array([1, 4, 7]), steps[3]),
    ]
    sim = Simulation(atoms, subs)
    x0, v0, m = atoms.get_positions(), atoms.get_velocities(), atoms.get_masses()
    for t_end in (37.3 * units.fs, 400 * units.fs):  # between ticks, and further on
        sim.run(t_end - sim.time)
        xr, vr, v_avi = naive_avi(x0, v0, m, parts, t_end)
        assert np.allclose(sim.get_positions(), xr, rtol=0, atol=1e-12 * np.abs(xr).max())
        assert np.allclose(sim.get_velocities(), vr, rtol=0, atol=1e-12 * np.abs(vr).max())
        assert np.allclose(sim.linear_momentum(), m @ v_avi, rtol=0, atol=1e-12)
        assert sim.force_evaluations == {
            name: int(np.floor(t_end / h + 1e-9)) + 1 for name, h in zip(sim.names, steps)}
