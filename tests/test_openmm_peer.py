"""Nested steps against a real peer: OpenMM's MTSIntegrator (Reference platform, double)."""

import numpy as np
import pytest
from ase import units

from avimd import Simulation, Subsystem
from potentials import HarmonicBond, LennardJones

from conftest import ARGON, chain_cluster

openmm = pytest.importorskip("openmm", reason="openmm is not installed (pip install .[bench])")

EV = units.mol / units.kJ  # kJ/mol per eV, with ASE's own constants
PS = 1000 * units.fs  # ASE time units per ps
# g/mol per amu with ASE's CODATA 2014 constants: 1 - 2.6e-10, not 1. ASE's time unit is built
# from amu, and kJ/mol from N_A, so this factor keeps the two unit systems consistent (without it
# accelerations differ by 2.6e-10 relative and velocities drift apart at ~2e-9).
AMU = units._amu * units._Nav * 1e3
K_BOND, R0, RC = 2.0, 3.8, 8.5


def openmm_trajectory(atoms, bonds, h_outer_ps, n_inner, steps):
    from openmm import MTSIntegrator

    system = openmm.System()
    for m in atoms.get_masses():
        system.addParticle(m * AMU)
    bond = openmm.HarmonicBondForce()
    for i, j in bonds:
        bond.addBond(int(i), int(j), R0 / 10, K_BOND * EV * 100)
    bond.setForceGroup(1)
    sig, eps, rc = ARGON["sigma"] / 10, ARGON["epsilon"] * EV, RC / 10
    shift = 4 * eps * ((sig / rc) ** 12 - (sig / rc) ** 6)
    lj = openmm.CustomNonbondedForce(f"4*{eps}*(({sig}/r)^12-({sig}/r)^6) - {shift}")
    lj.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    lj.setCutoffDistance(rc)
    for _ in range(len(atoms)):
        lj.addParticle([])
    lj.setForceGroup(0)
    system.addForce(bond)
    system.addForce(lj)
    integrator = MTSIntegrator(h_outer_ps, [(0, 1), (1, n_inner)])
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(atoms.positions / 10)
    context.setVelocities(atoms.get_velocities() / 10 * PS)
    integrator.step(steps)
    state = context.getState(getPositions=True, getVelocities=True)
    x = np.array(state.getPositions(asNumpy=True)._value) * 10
    v = np.array(state.getVelocities(asNumpy=True)._value) * 10 / PS
    return x, v


def test_nested_steps_equal_openmm_mts_integrator():
    atoms, bonds, _ = chain_cluster(n_chains=3, n_beads=5)
    h_outer, n_inner, steps = 8 * units.fs, 4, 100
    sim = Simulation(atoms, [Subsystem(HarmonicBond(bonds, K_BOND, R0), h_outer / n_inner),
                             Subsystem(LennardJones(cutoff=RC, **ARGON), h_outer)])
    sim.run(steps * h_outer)
    x, v = openmm_trajectory(atoms, bonds, h_outer / PS, n_inner, steps)
    moved = np.abs(sim.get_positions() - atoms.positions).max()
    assert moved > 0.1  # the comparison is over a real trajectory
    # measured here: positions 1.3e-15, velocities 6.9e-14 relative after 100 outer steps (the
    # issue asks for 1e-9)
    assert np.abs(sim.get_positions() - x).max() / np.abs(x).max() < 1e-12
    assert np.abs(sim.get_velocities() - v).max() / np.abs(v).max() < 1e-12
