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


def _block_mean(x, n_blocks=10):
    x = np.asarray(x)
    blocks = np.array([b.mean() for b in np.array_split(x, n_blocks)])
    return x.mean(), blocks.std(ddof=1) / np.sqrt(n_blocks)


def test_langevin_lj_liquid_matches_openmm_langevin_middle_averages():
    """BAOAB (a force on h, avimd.Langevin on h at phase 1/2) against OpenMM's
    LangevinMiddleIntegrator at the same state point: the same mean temperature and potential
    energy within statistical error (108 argon atoms, T* = 1, rho* = 0.8)."""
    from ase.lattice.cubic import FaceCenteredCubic

    from avimd import Langevin
    from avimd.system import maxwell_boltzmann

    temp, h_fs, friction_ps, eps, sig = 120.0, 4.0, 5.0, ARGON["epsilon"], ARGON["sigma"]
    a = (4 / (0.8 / sig ** 3)) ** (1 / 3)
    atoms = FaceCenteredCubic("Ar", size=(3, 3, 3), latticeconstant=a)
    n, box = len(atoms), atoms.cell[0, 0]
    rc = 0.49 * box
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), temp, np.random.default_rng(0)))
    equil, samples, every = 2500, 1500, 10  # steps
    h = h_fs * units.fs
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=rc, **ARGON), h),
                             Langevin(temp, friction_ps / PS, h, seed=3)])
    sim.run(equil * h)
    ours_t, ours_pe = [], []
    for _ in range(samples):
        sim.run(every * h)
        ours_t.append(2 * sim.kinetic_energy() / (3 * n * units.kB))
        ours_pe.append(sim.potential_energy() / n)

    system = openmm.System()
    system.setDefaultPeriodicBoxVectors(*(np.eye(3) * box / 10))
    for m in atoms.get_masses():
        system.addParticle(m * AMU)
    s, e, r = sig / 10, eps * EV, rc / 10
    shift = 4 * e * ((s / r) ** 12 - (s / r) ** 6)
    lj = openmm.CustomNonbondedForce(f"4*{e}*(({s}/r)^12-({s}/r)^6) - {shift}")
    lj.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffPeriodic)
    lj.setCutoffDistance(r)
    for _ in range(n):
        lj.addParticle([])
    system.addForce(lj)
    integrator = openmm.LangevinMiddleIntegrator(temp, friction_ps, h_fs / 1000)
    integrator.setRandomNumberSeed(7)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(atoms.positions / 10)
    context.setVelocities(atoms.get_velocities() / 10 * PS)
    integrator.step(equil)
    peer_t, peer_pe = [], []
    kj = openmm.unit.kilojoule_per_mole
    for _ in range(samples):
        integrator.step(every)
        state = context.getState(getEnergy=True)
        peer_t.append(2 * state.getKineticEnergy().value_in_unit(kj) / EV / (3 * n * units.kB))
        peer_pe.append(state.getPotentialEnergy().value_in_unit(kj) / EV / n)

    (t1, dt1), (t2, dt2) = _block_mean(ours_t), _block_mean(peer_t)
    (e1, de1), (e2, de2) = _block_mean(ours_pe), _block_mean(peer_pe)
    assert max(de1, de2) < 0.01 * abs(e1)  # the averages are sharp enough to mean something
    assert abs(e1 - e2) < 4 * np.hypot(de1, de2), (e1, de1, e2, de2)
    for t, dt in ((t1, dt1), (t2, dt2)):
        assert abs(t - temp) < 4 * dt + 0.01 * temp, (t, dt)


def test_langevin_water_matches_openmm_langevin_middle_averages(tmp_path):
    """SPC/Fw water (32 molecules, DSF Coulomb): bonds, angles and non-bonded on one step with
    avimd.Langevin at its middle, against OpenMM's LangevinMiddleIntegrator on that step from
    the same equilibrated start (benchmarks/water_langevin.py --middle-fs, the same potential in
    OpenMM): mean temperature (of the velocities the thermostat leaves, which LangevinMiddle
    reports) and potential energy agree within statistical error."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "benchmarks" / "water_langevin.py"
    out = tmp_path / "rows.json"
    subprocess.run([sys.executable, str(script), "--middle-fs", "1", "--molecules", "32",
                    "--cutoff", "4.5", "--ps", "20", "--equil-ps", "5", "--json", str(out)],
                   check=True, capture_output=True, text=True,
                   env=dict(os.environ, NUMBA_NUM_THREADS="1"))
    peer, ours = json.loads(out.read_text())
    assert peer["plan"].startswith("OpenMM") and ours["plan"].startswith("avimd one step")
    assert max(peer["pe_se"], ours["pe_se"]) < 0.005  # eV/molecule: sharp enough to test
    assert abs(ours["pe"] - peer["pe"]) < 4 * np.hypot(ours["pe_se"], peer["pe_se"]), (ours, peer)
    # LangevinMiddle reports the velocities its O step leaves: thermostat_temperature's (the
    # synchronized full-step velocities read cold on the O-H stretches, about 9 K at 1 fs)
    assert abs(ours["T_bath_K"] - peer["T_K"]) < 4 * np.hypot(ours["T_bath_se"], peer["T_se"]), \
        (ours, peer)
    for t, se in ((ours["T_bath_K"], ours["T_bath_se"]), (peer["T_K"], peer["T_se"])):
        assert abs(t - 300.0) < 4 * se + 3.0, (ours, peer)


def test_constrained_water_equals_openmm_verlet_with_constraints():
    """One step, rigid three-site molecules: SHAKE/SETTLE positions with RATTLE velocities
    against OpenMM's VerletIntegrator with constraints (leapfrog: the same positions from the
    same half-step velocity), Reference platform, constraint tolerance 1e-12, 100 steps."""
    from scipy.spatial.transform import Rotation

    from avimd import BondConstraints

    theta = np.radians(109.47)
    shape = np.array([[0, 0, 0], [1.0, 0, 0], [np.cos(theta), np.sin(theta), 0]])
    grid = np.array([[i, j, k] for i in range(2) for j in range(2) for k in range(2)]) * 3.0
    pos = np.concatenate([g + shape @ Rotation.random(random_state=k).as_matrix().T
                          for k, g in enumerate(grid)])
    from ase import Atoms

    atoms = Atoms("OH2" * 8, positions=pos)
    atoms.set_velocities(np.random.default_rng(2).normal(scale=0.02, size=pos.shape))
    n = len(atoms)
    rigid = np.concatenate([np.array([[0, 1], [0, 2], [1, 2]]) + 3 * k for k in range(8)])
    springs = np.array([(3 * a, 3 * b) for a in range(8) for b in range(a + 1, 8)
                        if np.linalg.norm(grid[a] - grid[b]) < 3.1])  # O-O, lattice edges
    k_spring, r0 = 1.5, 2.6
    h, steps = 1.0 * units.fs, 100
    out = {}
    for settle in (True, False):
        sim = Simulation(atoms.copy(), [Subsystem(HarmonicBond(springs, k_spring, r0), h)],
                         constraints=[BondConstraints(rigid, tol=1e-13, settle=settle)])
        x0, v0 = sim.get_positions(), sim.get_velocities()
        a0 = sim.get_forces() / sim.masses[:, None]
        sim.run(steps * h)
        out[settle] = sim.get_positions()

    system = openmm.System()
    for m in atoms.get_masses():
        system.addParticle(m * AMU)
    for i, j in rigid:
        system.addConstraint(int(i), int(j), float(np.linalg.norm(x0[i] - x0[j])) / 10)
    bond = openmm.HarmonicBondForce()
    for i, j in springs:
        bond.addBond(int(i), int(j), r0 / 10, k_spring * EV * 100)
    system.addForce(bond)
    integrator = openmm.VerletIntegrator(h / PS)
    integrator.setConstraintTolerance(1e-12)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(x0 / 10)
    context.setVelocities((v0 - 0.5 * h * a0) / 10 * PS)  # leapfrog's v(-h/2)
    integrator.step(steps)
    x = np.array(context.getState(getPositions=True).getPositions(asNumpy=True)._value) * 10
    moved = np.abs(x - x0).max()
    assert moved > 0.3  # molecules moved and turned
    # OpenMM's Reference platform holds these constraints only to 1.5e-8 relative (2^-26, the
    # square root of the double epsilon: its SETTLE and CCMA here, whatever the tolerance set),
    # so that is the agreement to expect: measured 2.8e-8 Å after one step, 9.8e-8 Å after
    # 100, the same for our SETTLE and SHAKE paths (which agree with each other to 5e-13 Å)
    r = np.linalg.norm(x[rigid[:, 0]] - x[rigid[:, 1]], axis=1)
    d = np.linalg.norm(x0[rigid[:, 0]] - x0[rigid[:, 1]], axis=1)
    peer_tol = np.abs(r / d - 1).max()
    assert 1e-9 < peer_tol < 1e-7
    for settle in (True, False):
        assert np.abs(out[settle] - x).max() < 2e-7, (settle, np.abs(out[settle] - x).max())
    assert np.abs(out[True] - out[False]).max() < 1e-10
    assert n == 24
