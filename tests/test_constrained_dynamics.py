"""Constrained molecules and rigid bodies in the event loop (avimd.clusters): the discrete
Noether theorem under incommensurate steps, shapes held to round-off, RATTLE against a plain
numpy RATTLE, Moser-Veselov bodies against RATTLE triangles (the two are one integrator), the
free asymmetric top in the loop against the exact flow, second order, degrees of freedom in a
Langevin run, ASE's FixBondLengths, set_state and checkpoints."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from ase import Atoms, units
from ase.constraints import FixAtoms, FixBondLengths, FixCartesian
from scipy.spatial.transform import Rotation

from avimd import (AVI, BondConstraints, InputError, Langevin, RigidBodies, Simulation,
                   Subsystem)
from avimd import clusters
from avimd.rigid import quaternion_matrix
from potentials import HarmonicBond, LennardJones

from reference import free_rigid_body

THETA = np.radians(109.47)
SHAPE = np.array([[0, 0, 0], [1.0, 0, 0], [np.cos(THETA), np.sin(THETA), 0]])  # O, H, H [Å]
STEPS = np.array([1.0, np.sqrt(2.0), np.pi]) * units.fs


def waters(n_side=2, spacing=3.2, speed=0.01, seed=0):
    """n_side^3 three-site molecules of rigid-water shape on a lattice, random orientations
    and velocities [Å / ASE time]."""
    rng = np.random.default_rng(seed)
    grid = np.array([[i, j, k] for i in range(n_side) for j in range(n_side)
                     for k in range(n_side)]) * spacing
    pos = np.concatenate([g + SHAPE @ Rotation.random(random_state=seed + k).as_matrix().T
                          for k, g in enumerate(grid)])
    atoms = Atoms("OH2" * len(grid), positions=pos)
    atoms.set_velocities(rng.normal(scale=speed, size=pos.shape))
    return atoms


def bonds_of(n):
    return np.concatenate([np.array([[0, 1], [0, 2], [1, 2]]) + 3 * k for k in range(n)])


def groups_of(n):
    return [list(range(3 * k, 3 * k + 3)) for k in range(n)]


def constraints(kind, n):
    if kind == "rattle":
        return [BondConstraints(bonds_of(n), settle=False)]
    if kind == "settle":
        return [BondConstraints(bonds_of(n))]
    return [RigidBodies(groups_of(n), rotation=kind)]


def subsystems(n_atoms, steps=STEPS):
    """Three LJ subsystems on overlapping particle sets (oxygens, hydrogens, every other atom),
    none acting within a molecule's own atoms more than the constraints absorb."""
    o = np.arange(0, n_atoms, 3)
    h = np.setdiff1d(np.arange(n_atoms), o)
    return [Subsystem(LennardJones(epsilon=0.01, sigma=2.8, cutoff=7.0), dt=steps[0],
                      particles=o, name="oo"),
            Subsystem(LennardJones(epsilon=0.005, sigma=1.5, cutoff=7.0), dt=steps[1],
                      particles=h, name="hh"),
            Subsystem(LennardJones(epsilon=0.002, sigma=1.5, cutoff=7.0), dt=steps[2],
                      particles=np.arange(0, n_atoms, 2), name="even")]


def shape_error(x, n):
    """Largest relative change of the three intramolecular distances."""
    b = bonds_of(n)
    r = np.linalg.norm(x[b[:, 0]] - x[b[:, 1]], axis=1)
    d = np.tile([1.0, 1.0, np.linalg.norm(SHAPE[1] - SHAPE[2])], n)
    return np.abs(r / d - 1.0).max()


KINDS = ["rattle", "settle", "no_squish", "moser-veselov"]
CODES = {"rattle": clusters.RATTLE, "settle": clusters.SETTLE,
         "no_squish": clusters.NO_SQUISH, "moser-veselov": clusters.MOSER_VESELOV}
SHAPE_TOL = {"rattle": 3e-10, "settle": 1e-12, "no_squish": 1e-13, "moser-veselov": 1e-13}


@pytest.mark.parametrize("kind", KINDS)
def test_momenta_exact_and_shapes_held_under_incommensurate_steps(kind):
    atoms = waters()
    n = len(atoms) // 3
    sim = Simulation(atoms, subsystems(len(atoms)), constraints=constraints(kind, n))
    assert (sim._clusters.kind == CODES[kind]).all()
    p0, l0 = sim.linear_momentum(), sim.angular_momentum()
    scale_p = np.abs(sim.masses[:, None] * sim.get_velocities()).sum()
    scale_l = np.abs(np.cross(sim.get_positions(), sim.masses[:, None] *
                              sim.get_velocities())).sum()
    for t_end in (97.3, 333.3, 500.0):  # reports between sync points too
        sim.run(t_end * units.fs - sim.time)
        assert np.abs(sim.linear_momentum() - p0).max() <= 1e-12 * scale_p
        assert np.abs(sim.angular_momentum() - l0).max() <= 1e-12 * scale_l
        x, v = sim.get_positions(), sim.get_velocities()
        assert shape_error(x, n) <= SHAPE_TOL[kind]
        # the reported velocities are tangent: no bond stretches at this time
        b = bonds_of(n)
        stretch = np.einsum("ad,ad->a", x[b[:, 0]] - x[b[:, 1]], v[b[:, 0]] - v[b[:, 1]])
        assert np.abs(stretch).max() <= 1e-9 * np.abs(v).max()
    assert sim.degrees_of_freedom == 6 * n
    # the clusters really moved and turned: a run that kept them still would pass the above
    assert np.abs(sim.get_positions() - atoms.get_positions()).max() > 0.5


def numpy_rattle(x, v, m, pairs, d, force, h, steps, tol=1e-13):
    """Velocity Verlet with SHAKE and RATTLE, written plainly (the reference)."""
    x, v = x.copy(), v.copy()
    f = force(x)
    for _ in range(steps):
        vh = v + 0.5 * h * f / m[:, None]
        xn = x + h * vh
        for _ in range(1000):  # SHAKE along the old bonds
            worst = 0.0
            for (i, j), dij in zip(pairs, d):
                r = xn[i] - xn[j]
                diff = dij ** 2 - r @ r
                worst = max(worst, abs(diff) / dij ** 2)
                s = x[i] - x[j]
                g = diff / (2 * (1 / m[i] + 1 / m[j]) * (r @ s))
                xn[i] += g * s / m[i]
                xn[j] -= g * s / m[j]
                vh[i] += g * s / m[i] / h
                vh[j] -= g * s / m[j] / h
            if worst < tol:
                break
        x = xn
        f = force(x)
        v = vh + 0.5 * h * f / m[:, None]
        for _ in range(1000):  # RATTLE: no relative velocity along a bond
            worst = 0.0
            for (i, j), dij in zip(pairs, d):
                r = x[i] - x[j]
                rv = r @ (v[i] - v[j])
                worst = max(worst, abs(rv))
                k = rv / ((r @ r) * (1 / m[i] + 1 / m[j]))
                v[i] -= k * r / m[i]
                v[j] += k * r / m[j]
            if worst < 1e-16:
                break
    return x, v


def test_one_step_rattle_is_velocity_verlet_with_rattle():
    atoms = waters()
    n = len(atoms) // 3
    o = np.arange(0, len(atoms), 3)
    lj = LennardJones(epsilon=0.01, sigma=2.8, cutoff=7.0)
    h = 1.0 * units.fs
    sim = Simulation(atoms, [Subsystem(lj, dt=h, particles=o)],
                     constraints=[BondConstraints(bonds_of(n), tol=1e-13, settle=False)])
    x0, v0 = sim.get_positions(), sim.get_velocities()
    sim.run(50 * h)

    from reference import lj_energy_forces

    def force(x):
        f = np.zeros_like(x)
        f[o] = lj_energy_forces(x[o], 0.01, 2.8, 7.0)[1]
        return f

    b = bonds_of(n)
    d = np.linalg.norm(x0[b[:, 0]] - x0[b[:, 1]], axis=1)
    x, v = numpy_rattle(x0, v0, sim.masses, b, d, force, h, 50)
    assert np.abs(sim.get_positions() - x).max() < 1e-10
    assert np.abs(sim.get_velocities() - v).max() < 1e-10 * np.abs(v).max() + 1e-14


def test_moser_veselov_bodies_are_rattle_triangles():
    """RATTLE on a rigid body's distance constraints is the Moser-Veselov discrete rigid body
    (McLachlan and Scovel 1995; Reich 1994): two independent code paths, one trajectory."""
    atoms = waters()
    n = len(atoms) // 3
    out = {}
    for kind, cons in (("rattle", [BondConstraints(bonds_of(n), tol=1e-13, settle=False)]),
                       ("mv", [RigidBodies(groups_of(n), rotation="moser-veselov")]),
                       ("ns", [RigidBodies(groups_of(n), rotation="no_squish")])):
        sim = Simulation(atoms.copy(), subsystems(len(atoms)), constraints=cons)
        sim.run(300 * units.fs)
        out[kind] = sim.get_positions()
    assert np.abs(out["mv"] - out["rattle"]).max() < 1e-9
    # NO_SQUISH is another second-order splitting: close, but not the same trajectory
    assert 1e-7 < np.abs(out["ns"] - out["rattle"]).max() < 1e-2


INERTIA_SHAPE = np.array([[0.0, 0, 0], [1.2, 0, 0], [0, 0.8, 0], [0.3, 0.2, 0.9]])


def top_run(rotation, h, t_end):
    """One asymmetric rigid body whose only forces are internal (no torque): every event is
    a free flight of step h."""
    atoms = Atoms("C4", positions=INERTIA_SHAPE)
    atoms.set_masses([12.0, 4.0, 7.0, 3.0])
    rng = np.random.default_rng(3)
    atoms.set_velocities(rng.normal(scale=0.02, size=(4, 3)))
    pairs = [(0, 1), (1, 2), (2, 3)]
    internal = Subsystem(HarmonicBond(pairs, k=1.0, r0=0.5), dt=h)
    sim = Simulation(atoms, [internal], constraints=[RigidBodies([[0, 1, 2, 3]],
                                                                rotation=rotation)])
    cl = sim._clusters
    rot0, m0 = quaternion_matrix(cl.quat[0]), quaternion_matrix(cl.quat[0]).T @ cl.ang[0]
    sim.run(t_end)
    return sim, cl, rot0, m0


@pytest.mark.parametrize("rotation", ["no_squish", "moser-veselov"])
def test_free_asymmetric_top_in_the_loop_against_the_exact_flow(rotation):
    t_end = 200 * units.fs
    errors = []
    for h in (4 * units.fs, 2 * units.fs, 1 * units.fs):
        sim, cl, rot0, m0 = top_run(rotation, h, t_end)
        rot_exact, m_exact = free_rigid_body(rot0, m0, cl.inertia[0], t_end)
        rot = quaternion_matrix(cl.quat[0])
        errors.append(np.abs(rot - rot_exact).max())
        m_body = rot.T @ cl.ang[0]
        assert abs(np.linalg.norm(m_body) / np.linalg.norm(m0) - 1) < 1e-13  # Casimir |M|
        energy = 0.5 * (m_body ** 2 / cl.inertia[0]).sum()
        energy0 = 0.5 * (m0 ** 2 / cl.inertia[0]).sum()
        assert abs(energy / energy0 - 1) < (1e-12 if rotation == "moser-veselov" else 1e-2)
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert errors[0] > 1e-6  # the flight is not exact at these steps
    assert ((ratios > 3.5) & (ratios < 4.5)).all(), (errors, ratios)


@pytest.mark.parametrize("kind", ["rattle", "no_squish"])
def test_second_order_under_incommensurate_steps(kind):
    atoms = waters(speed=0.02)
    n = len(atoms) // 3
    t_end = 60 * units.fs

    def run(scale):
        sim = Simulation(atoms.copy(), subsystems(len(atoms), STEPS * scale),
                         constraints=constraints(kind, n))
        sim.run(t_end)
        return sim.get_positions()

    ref = run(1 / 32)
    e = [np.abs(run(s) - ref).max() for s in (1.0, 0.5, 0.25)]
    # incommensurate steps give the error constant a jitter from step to step (where the last
    # events fall): the order over the whole range, not each ratio, is the claim
    order = np.log2(e[0] / e[2]) / 2
    assert 1.7 < order < 2.4, (e, order)


@pytest.mark.parametrize("kind", ["settle", "no_squish"])
def test_langevin_temperature_counts_the_constrained_degrees_of_freedom(kind):
    atoms = waters(n_side=3, spacing=3.1, speed=0.005)
    n = len(atoms) // 3
    o = np.arange(0, len(atoms), 3)
    h = 1.0 * units.fs
    subs = [Subsystem(LennardJones(epsilon=0.005, sigma=2.8, cutoff=6.0), dt=h, particles=o),
            Langevin(300.0, friction=20 / (1000 * units.fs), dt=h, seed=4, name="bath")]
    sim = Simulation(atoms, subs, constraints=constraints(kind, n))
    assert sim.degrees_of_freedom == 6 * n  # 3 translations and 3 rotations a molecule
    sim.run(2000 * units.fs)
    temps = []
    for _ in range(300):
        sim.run(40 * units.fs)
        temps.append(sim.temperature())
    mean, sem = np.mean(temps), np.std(temps) / np.sqrt(len(temps) / 4)  # ~4 samples / tau
    # equipartition over 6 n degrees of freedom (3 per atom would read 2/3 of it: 200 K)
    assert abs(mean - 300.0) < max(4 * sem, 6.0), (mean, sem)
    with pytest.raises(InputError, match="constrained atoms"):
        sim.thermostat_temperature()


def test_fix_bond_lengths_maps_onto_bond_constraints():
    atoms = waters()
    n = len(atoms) // 3
    plain = Simulation(atoms.copy(), subsystems(len(atoms)),
                       constraints=[BondConstraints(bonds_of(n), tol=1e-13)])
    fixed = atoms.copy()
    fixed.set_constraint(FixBondLengths(bonds_of(n), tolerance=1e-13))
    mapped = Simulation(fixed, subsystems(len(atoms)))
    for sim in (plain, mapped):
        sim.run(100 * units.fs)
    assert np.array_equal(plain.get_positions(), mapped.get_positions())
    assert mapped.degrees_of_freedom == 6 * n
    # ASE's own temperature agrees on the degrees of freedom
    assert mapped.get_atoms().get_kinetic_energy() == pytest.approx(mapped.kinetic_energy())
    # and the ASE integrator runs it, FixAtoms and FixBondLengths together
    both = atoms.copy()
    both.set_constraint([FixAtoms([0]), FixBondLengths([(3, 4), (3, 5), (4, 5)])])
    dyn = AVI(both, 1.0 * units.fs, subsystems=subsystems(len(atoms)))
    dyn.run(20)
    x = both.get_positions()
    assert np.linalg.norm(x[3] - x[4]) == pytest.approx(1.0, abs=1e-9)
    assert np.array_equal(x[0], atoms.positions[0])
    assert dyn.sim.degrees_of_freedom == 3 * len(atoms) - 3 - 3


def test_other_ase_constraints_are_refused():
    from ase.constraints import FixInternals

    atoms = waters()
    atoms.set_constraint(FixInternals(bonds=[(1.0, [0, 1])]))
    with pytest.raises(InputError, match="ASE constraint FixInternals"):
        Simulation(atoms, subsystems(len(atoms)))


def _copper(constraints, seed=1):
    """32 copper atoms (EMT), jittered and moving, carrying ASE ``constraints``."""
    from ase.build import bulk
    from ase.calculators.emt import EMT

    atoms = bulk("Cu", cubic=True).repeat(2)
    atoms.rattle(0.05, seed=seed)
    atoms.set_velocities(np.random.default_rng(seed).normal(0, 0.02, (len(atoms), 3)))
    atoms.set_constraint(constraints)
    atoms.calc = EMT()
    return atoms


def test_planes_lines_and_held_components_are_ases_velocity_verlet():
    """ASE's FixCartesian, FixedPlane and FixedLine (avimd.LinearConstraints): the AVI equals
    ASE's VelocityVerlet on the same atoms; each confined atom's displacement stays off its
    forbidden directions; the degrees of freedom and the momenta's note say so; a FixCartesian
    holding all three components is FixAtoms."""
    from ase.constraints import FixedLine, FixedPlane
    from ase.md.verlet import VelocityVerlet

    plane, line = np.array([1.0, 1.0, 1.0]) / np.sqrt(3), np.array([1.0, 2.0, 0.0]) / np.sqrt(5)

    def constraints():
        return [FixCartesian([0, 1], mask=(False, False, True)), FixedPlane([2, 3], plane),
                FixedLine([4, 5], line), FixCartesian(6), FixAtoms([7])]

    atoms, ref = _copper(constraints()), _copper(constraints())
    x0 = atoms.positions.copy()
    dyn = AVI(atoms, 2 * units.fs)
    dyn.run(40)
    VelocityVerlet(ref, 2 * units.fs).run(40)
    assert np.abs(atoms.positions - ref.positions).max() < 1e-10
    assert np.abs(atoms.get_velocities() - ref.get_velocities()).max() < 1e-11
    moved = atoms.positions - x0
    assert (moved[[0, 1], 2] == 0.0).all() and np.abs(moved[[0, 1], :2]).min() > 1e-3
    assert np.abs(moved[[2, 3]] @ plane).max() < 1e-13 and np.abs(moved[[2, 3]]).min() > 1e-4
    assert np.abs(np.cross(moved[[4, 5]], line)).max() < 1e-13
    assert np.abs(moved[[4, 5]] @ line).min() > 1e-3
    assert (moved[[6, 7]] == 0.0).all()
    # 3 N less 2 x 1 (z), 2 x 1 (planes), 2 x 2 (lines), 2 x 3 (held)
    assert dyn.sim.degrees_of_freedom == 3 * len(atoms) - 2 - 2 - 4 - 6
    note = dyn.sim.not_conserved["linear_momentum"]
    assert "FixAtoms holds 2 atoms still" in note and "6 atoms confined" in note
    assert "total_energy" not in dyn.sim.not_conserved


def test_vasp_selective_dynamics_is_ases_velocity_verlet(tmp_path):
    """A POSCAR with selective dynamics (``ase.io.read`` gives FixScaled for the partly held
    atoms and FixAtoms for the held ones) on a hexagonal (111) slab: the AVI equals ASE's
    VelocityVerlet; the atoms free along c only keep their scaled a and b; the degrees of
    freedom are ASE's. A FixScaled whose held cell vector leans on a free one (ASE moves the
    atom along the cell vectors then) and one in a cell of no volume are refused by name."""
    from ase.build import fcc111
    from ase.calculators.emt import EMT
    from ase.constraints import FixScaled
    from ase.io import read, write
    from ase.md.verlet import VelocityVerlet

    slab = fcc111("Cu", (2, 2, 3), vacuum=5.0)
    slab.set_constraint([FixAtoms([0, 1, 2, 3])] +
                        [FixScaled(a, (True, True, False)) for a in range(4, 8)])
    write(tmp_path / "POSCAR", slab, format="vasp", direct=True)
    assert "Selective dynamics" in (tmp_path / "POSCAR").read_text()
    start = read(tmp_path / "POSCAR")
    assert {type(c).__name__ for c in start.constraints} == {"FixAtoms", "FixScaled"}
    start.set_momenta(np.random.default_rng(4).normal(0, 0.4, (len(start), 3)))
    atoms, ref = start.copy(), start.copy()
    atoms.calc, ref.calc = EMT(), EMT()
    dyn = AVI(atoms, 2 * units.fs)
    dyn.run(25)
    VelocityVerlet(ref, 2 * units.fs).run(25)
    assert np.abs(atoms.positions - ref.positions).max() < 1e-10
    assert np.abs(atoms.get_velocities() - ref.get_velocities()).max() < 1e-11
    scaled = atoms.get_scaled_positions(wrap=False) - start.get_scaled_positions(wrap=False)
    assert np.abs(scaled[4:8, :2]).max() < 1e-13 and np.abs(scaled[4:8, 2]).min() > 1e-5
    assert (atoms.positions[:4] == start.positions[:4]).all()
    assert dyn.sim.degrees_of_freedom == start.get_number_of_degrees_of_freedom()
    leaning = start.copy()
    leaning.set_constraint(FixScaled([5], (True, False, False)))
    leaning.calc = EMT()
    with pytest.raises(InputError, match="FixScaled of atom 5 .*: the held cell vector a is "
                                         "not perpendicular to the free one b .30 degrees"):
        AVI(leaning, units.fs)
    cluster = _copper([FixScaled([2], (False, False, True))])
    cluster.pbc, cluster.cell = False, np.zeros((3, 3))
    with pytest.raises(InputError, match="FixScaled of atom 2 .*cell of three independent"):
        AVI(cluster, units.fs)


def test_confined_atoms_under_several_steps_restart_exactly(tmp_path):
    """avimd.LinearConstraints given directly, two subsystems on incommensurate steps (the
    AVI proper): the confinement holds to round-off, the energy stays near its start, and a
    checkpoint continues bit for bit (the constraints stored and rebuilt)."""
    from avimd import LinearConstraints

    grid = np.array([[i, j, k] for i in range(3) for j in range(3) for k in range(3)])
    atoms = Atoms("Ar27", positions=3.9 * grid)
    atoms.set_velocities(np.random.default_rng(2).normal(0, 0.004, (27, 3)))
    n = len(atoms)
    normal = np.array([0.0, 0.6, 0.8])
    confined = LinearConstraints(np.arange(0, n, 3), np.tile(normal, (n // 3, 1)),
                                 name="every third")
    sim = Simulation(atoms, [Subsystem(LennardJones(0.0104 / 2, 3.4, cutoff=8.0), dt=h)
                             for h in STEPS[:2] * 2], constraints=[confined])
    x0, e0 = sim.get_positions().copy(), sim.total_energy()
    sim.run(200 * units.fs)
    moved = sim.get_positions() - x0
    assert np.abs(moved[::3] @ normal).max() < 1e-12 and np.abs(moved[::3]).max() > 1e-2
    assert abs(sim.total_energy() - e0) < 1e-2 * sim.kinetic_energy()
    assert sim.degrees_of_freedom == 3 * n - n // 3
    sim.save_checkpoint(tmp_path / "c.npz")
    sim.run(100 * units.fs)
    back = Simulation.from_checkpoint(tmp_path / "c.npz")
    back.run(100 * units.fs)
    assert np.array_equal(back.get_positions(), sim.get_positions())
    assert repr(back.constraints[0]) == repr(confined)


def test_confinements_that_cannot_be_are_refused():
    from ase.constraints import FixCom, FixedPlane

    from avimd import LinearConstraints

    atoms = waters()
    n = len(atoms)
    for make, message in (
            (lambda: LinearConstraints([0, 0, 0], np.eye(3)),
             "atom 0 may not move along three independent directions; hold it with FixAtoms"),
            (lambda: LinearConstraints([0, 1], [[0, 0, 1]]), "1 directions for 2 atoms"),
            (lambda: Simulation(atoms, subsystems(n), constraints=[
                BondConstraints(bonds_of(n // 3)), LinearConstraints([1], [[0, 0, 1]])]),
             "LinearConstraints on atom 1: atom 1 is already in the bond constraints"),
            (lambda: Simulation(atoms, subsystems(n), constraints=[
                LinearConstraints([n], [[0, 0, 1]])]), f"atom index {n} is out of range")):
        with pytest.raises(InputError, match=message):
            make()
    atoms.set_constraint([FixCom(), FixedPlane(0, [0, 0, 1])])
    with pytest.raises(InputError, match="FixCom.*1 atoms confined to planes or lines"):
        Simulation(atoms, subsystems(n))


BAD = [
    (lambda n: [BondConstraints([(0, 1)]), BondConstraints([(1, 2)])], r"already in"),
    (lambda n: [BondConstraints([(0, 1)]), RigidBodies([[1, 2, 0]])],
     r"rigid body 0 \(atoms \[1, 2, 0\]\): atom 1 is already in the bond constraints"),
    (lambda n: [BondConstraints([(0, 99)])], r"out of range"),
    (lambda n: [BondConstraints([(0, 0)])], r"to itself"),
    (lambda n: [BondConstraints([(0, 1), (1, 0)])], r"given twice"),
    (lambda n: [BondConstraints([(0, 1)], lengths=[-1.0])], r"must be finite and > 0"),
    (lambda n: [BondConstraints([(0, 1)], tol=0.5)], r"tol must be"),
    (lambda n: [RigidBodies([[0]])], r"two or more"),
    (lambda n: [RigidBodies([[0, 1, 1]])], r"lists an atom twice"),
    (lambda n: [RigidBodies([[0, 1, 2]], rotation="euler")], r"rotation must be one of"),
    (lambda n: ["bonds"], r"expected avimd.BondConstraints"),
]


@pytest.mark.parametrize("make, message", BAD)
def test_bad_constraints_are_named(make, message):
    atoms = waters()
    with pytest.raises(InputError, match=message):
        Simulation(atoms, subsystems(len(atoms)), constraints=make(len(atoms) // 3))


def test_redundant_constraints_and_frozen_bodies_are_refused():
    line = Atoms("C3", positions=[(0, 0, 0), (1, 0, 0), (2, 0, 0)])
    sub = [Subsystem(HarmonicBond([(0, 1)], k=1.0, r0=1.0), dt=units.fs)]
    with pytest.raises(InputError, match="not independent"):
        Simulation(line, sub, constraints=[BondConstraints([(0, 1), (1, 2), (0, 2)])])
    frozen = waters()
    frozen.set_constraint(FixAtoms([1]))
    with pytest.raises(InputError, match="frozen by FixAtoms"):
        Simulation(frozen, subsystems(len(frozen)), constraints=[RigidBodies([[0, 1, 2]])])
    # a linear body is fine, with 5 degrees of freedom
    sim = Simulation(line, sub, constraints=[RigidBodies([[0, 1, 2]])])
    assert sim.degrees_of_freedom == 5


@pytest.mark.parametrize("kind", ["settle", "no_squish"])
def test_set_state_keeps_the_constraints(kind):
    atoms = waters()
    n = len(atoms) // 3
    sim = Simulation(atoms, subsystems(len(atoms)), constraints=constraints(kind, n))
    sim.run(10 * units.fs)
    v = sim.get_velocities()
    sim.set_velocities(1.1 * v)  # a rescaling thermostat's move: tangent velocities stay
    # (to the tolerance of the velocity projection, 1e-10 relative)
    assert np.allclose(sim.get_velocities(), 1.1 * v, rtol=0, atol=1e-9 * np.abs(v).max())
    x = sim.get_positions()
    sim.set_positions(x + np.array([0.5, -0.2, 0.1]))  # molecules moved as a whole
    sim.run(10 * units.fs)
    assert shape_error(sim.get_positions(), n) < 1e-12
    state = sim.state.positions.copy()
    bent = sim.get_positions()
    bent[1] += 0.05
    with pytest.raises(InputError, match="off its"):
        sim.set_positions(bent)
    assert np.array_equal(sim.state.positions, state)  # nothing changed
    sim.run(5 * units.fs)


@pytest.mark.parametrize("kind", ["rattle", "no_squish"])
def test_checkpoint_continues_bit_for_bit(kind, tmp_path):
    atoms = waters()
    n = len(atoms) // 3
    sim = Simulation(atoms, subsystems(len(atoms)), constraints=constraints(kind, n))
    sim.run(33.3 * units.fs)
    sim.save_checkpoint(tmp_path / "c.npz")
    sim.run(40 * units.fs)
    back = Simulation.from_checkpoint(tmp_path / "c.npz")
    back.run(40 * units.fs)
    assert np.array_equal(back.state.positions, sim.state.positions)
    assert np.array_equal(back.get_velocities(), sim.get_velocities())
    assert back.degrees_of_freedom == sim.degrees_of_freedom


def test_a_drift_that_cannot_be_constrained_stops_the_run_with_a_message():
    atoms = waters(speed=0.0)
    n = len(atoms) // 3
    v = np.zeros((len(atoms), 3))
    v[1] = [0, 0, 30.0]  # a hydrogen thrown out of its plane: 15 Å per step on a 1 Å bond
    atoms.set_velocities(v)
    sim = Simulation(atoms, subsystems(len(atoms), STEPS * 5),
                     constraints=[BondConstraints(bonds_of(n), settle=False)],
                     max_displacement=None)
    from avimd import SimulationError

    with pytest.raises(SimulationError, match="bond constraints on atoms"):
        sim.run(100 * units.fs)
    x = sim.get_positions()  # the state before the failing event is reportable and whole
    assert shape_error(x, n) < 1e-9


def _rigid_nudge(x, groups, eps, rng_state):
    """x with each molecule moved rigidly by eps (a translation and an exact rotation about
    its centre, directions fixed by rng_state): the shape is exact, so the perturbed state is
    on the constraint manifold for bonds and bodies alike."""
    rng = np.random.default_rng(rng_state)
    out = x.copy()
    for g in groups:
        shift, turn = rng.normal(size=3), rng.normal(size=3)
        c = x[g].mean(axis=0)
        rot = Rotation.from_rotvec(eps * turn).as_matrix()
        out[g] = c + (x[g] - c) @ rot.T + eps * shift
    return out


@pytest.mark.parametrize("kind, damped", [("rattle", False), ("no_squish", False),
                                          ("rattle", True)])
def test_the_map_between_sync_points_is_symplectic(kind, damped):
    """Phi*omega = omega on the constrained phase space: omega(DPhi a, DPhi b) = omega(a, b)
    for tangent vectors a, b of the constraint manifold (central differences of rigid moves of
    the molecules and of velocity kicks, projected by the simulation itself), over 4 sync
    periods of the AVI steps 1, 2, 3 fs. With friction (Damping) the same test must fail."""
    atoms = waters(n_side=2, spacing=3.0, speed=0.02)
    atoms = atoms[:6]  # two molecules
    n = 2
    groups = groups_of(n)
    steps = np.array([1.0, 2.0, 3.0]) * units.fs
    eps = 1e-5

    def flow(x, v):
        a = atoms.copy()
        a.positions = x
        a.set_velocities(v)
        subs = subsystems(6, steps)
        if damped:
            from avimd import Damping

            subs.append(Damping(0.05 / units.fs, dt=units.fs))
        sim = Simulation(a, subs, constraints=constraints(kind, n))
        start = np.concatenate([sim.get_positions().ravel(),
                                (sim.masses[:, None] * sim.get_velocities()).ravel()])
        sim.run(24 * units.fs)
        end = np.concatenate([sim.get_positions().ravel(),
                              (sim.masses[:, None] * sim.get_velocities()).ravel()])
        return start, end

    x0, v0 = atoms.positions, atoms.get_velocities()
    tangents = []
    for k in range(6):
        w = np.random.default_rng(100 + k).normal(scale=0.02, size=v0.shape)
        plus = flow(_rigid_nudge(x0, groups, eps, k), v0 + eps * w)
        minus = flow(_rigid_nudge(x0, groups, -eps, k), v0 - eps * w)
        tangents.append([(p - m) / (2 * eps) for p, m in zip(plus, minus)])

    def omega(a, b):
        d = a.size // 2
        return a[:d] @ b[d:] - a[d:] @ b[:d]

    before = np.array([[omega(a[0], b[0]) for b in tangents] for a in tangents])
    after = np.array([[omega(a[1], b[1]) for b in tangents] for a in tangents])
    change = np.abs(after - before).max() / np.abs(before).max()
    # measured: 2e-8 (RATTLE, its tolerance 1e-10 over eps), 2e-9 (NO_SQUISH), 0.71 damped
    if damped:
        assert change > 1e-2  # friction contracts phase space: the test can fail
    else:
        assert change < 1e-6, change


def test_only_the_cluster_kinds_a_run_has_are_compiled():
    """A fresh process running rigid water (SETTLE, whose code is inlined into the clusters'
    drift and projection) arms and compiles none of the other kinds' functions
    (avimd.clusters.arm, their slots), and the run equals this process's, where every kind
    may be armed. Clusters that were never armed raise a clear error instead of moving."""
    script = textwrap.dedent(f"""
        import json, sys
        sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r})
        import numpy as np
        from ase import units
        from avimd import Simulation, clusters
        from test_constrained_dynamics import constraints, subsystems, waters

        sim = Simulation(waters(2), subsystems(24), constraints=constraints("settle", 8))
        sim.run(20 * units.fs)
        compiled = {{f.__name__: len(f.signatures) for f in (
            clusters._bonds_flight, clusters._bonds_solve, clusters._no_squish_flight,
            clusters._moser_veselov_flight, clusters._body_project)}}
        armed = [clusters.armed(k) for k in range(4)]
        cl = sim._clusters._replace(kind=np.full_like(sim._clusters.kind, clusters.RATTLE))
        try:  # (a copy of the state: the drift would move it)
            clusters.drift_clusters(cl, 0, sim._t_last.max() + 1.0, sim._x.copy(),
                                    sim._v.copy(), sim._t_last.copy(), sim._inv_m, sim.box,
                                    1e6)
            error = None
        except RuntimeError as err:
            error = str(err)
        print(json.dumps(dict(compiled=compiled, armed=armed, error=error,
                              x=sim.get_positions().tolist(), energy=sim.total_energy())))
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["compiled"] == {"_bonds_flight": 0, "_bonds_solve": 0, "_no_squish_flight": 0,
                               "_moser_veselov_flight": 0, "_body_project": 0}
    assert out["armed"] == [False, True, False, False]
    assert "avimd.clusters.arm was not called" in out["error"]
    sim = Simulation(waters(2), subsystems(24), constraints=constraints("settle", 8))
    sim.run(20 * units.fs)
    assert np.array_equal(np.array(out["x"]), sim.get_positions())
    assert out["energy"] == sim.total_energy()
