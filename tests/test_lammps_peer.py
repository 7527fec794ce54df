"""Constrained molecules against a real peer: LAMMPS (pip install "lammps[mpi]"), metal units.

LAMMPS's metal units convert force to acceleration with its own constant, mvv2e =
1.0364269e-4 eV / (g/mol (Å/ps)^2), 5.5e-8 above the value ASE's CODATA constants give: the LJ
energy here is scaled by that ratio, so both codes integrate the same equations and any
difference left is the integrators' (the same compensation the OpenMM test makes for amu).
"""

import ctypes
import os
import sys

import numpy as np
import pytest
from ase import units

from avimd import BondConstraints, RigidBodies, Simulation, Subsystem
from potentials import LennardJones

from test_constrained_dynamics import bonds_of, groups_of, waters


def _lammps():
    lib = os.path.join(sys.prefix, "lib", "libmpi.so.12")  # lammps[mpi]'s MPICH, not on the
    if os.path.exists(lib):                                # loader's path by default
        ctypes.CDLL(lib, mode=ctypes.RTLD_GLOBAL)
    try:
        from lammps import lammps

        return lammps(cmdargs=["-screen", "none", "-log", "none"])
    except (ImportError, OSError) as err:
        pytest.skip(f"LAMMPS is not usable here ({err}); pip install 'lammps[mpi]'")


PS = 1000 * units.fs  # ASE time units per ps
EPS, SIG, RC = 0.01, 2.8, 7.0
LAMMPS_SCALE = units._amu * 1e4 / units._e / 1.0364269e-4  # ASE's mvv2e over LAMMPS's
SHIFT = 50.0  # the molecules sit in the middle of a 100 Å periodic box (open, in effect)


def _data_file(path, atoms, x, v, bonds=None):
    """A LAMMPS data file (atom_style molecular, molecule = 3 consecutive atoms); with
    ``bonds``, bond type 1 for O-H and angle type 1 for H-O-H."""
    n = len(atoms)
    m = atoms.get_masses()
    lines = ["water", "", f"{n} atoms", "2 atom types"]
    if bonds is not None:
        lines += [f"{2 * n // 3} bonds", "1 bond types", f"{n // 3} angles", "1 angle types"]
    lines += ["", "0 100 xlo xhi", "0 100 ylo yhi", "0 100 zlo zhi", "", "Masses", "",
              f"1 {float(m[0])!r}", f"2 {float(m[1])!r}", "", "Atoms # molecular", ""]
    for i in range(n):
        lines.append(f"{i + 1} {i // 3 + 1} {1 if i % 3 == 0 else 2} "
                     + " ".join(repr(float(c + SHIFT)) for c in x[i]))
    lines += ["", "Velocities", ""]
    for i in range(n):
        lines.append(f"{i + 1} " + " ".join(repr(float(c * PS)) for c in v[i]))
    if bonds is not None:
        lines += ["", "Bonds", ""]
        for k in range(n // 3):
            o = 3 * k + 1
            lines += [f"{2 * k + 1} 1 {o} {o + 1}", f"{2 * k + 2} 1 {o} {o + 2}"]
        lines += ["", "Angles", ""]
        lines += [f"{k + 1} 1 {3 * k + 2} {3 * k + 1} {3 * k + 3}" for k in range(n // 3)]
    path.write_text("\n".join(lines) + "\n")


def _run_lammps(tmp_path, atoms, x0, v0, fix, steps, h, bonds=None, styles=""):
    n = len(atoms)
    _data_file(tmp_path / "w.data", atoms, x0, v0, bonds)
    lmp = _lammps()
    lmp.commands_string(f"""
        units metal
        atom_style molecular
        atom_modify map array sort 0 0
        boundary p p p
        {styles}
        read_data {tmp_path / 'w.data'}
        pair_style lj/cut {RC}
        pair_coeff 1 1 {EPS} {SIG}
        pair_coeff 1 2 0.0 1.0
        pair_coeff 2 2 0.0 1.0
        neighbor 2.0 bin
        neigh_modify every 1 delay 0 check yes exclude molecule/intra all
        {fix}
        timestep {h / PS!r}
        run {steps}
        """)
    x = np.ctypeslib.as_array(lmp.gather_atoms("x", 1, 3)).reshape(n, 3) - SHIFT
    v = np.ctypeslib.as_array(lmp.gather_atoms("v", 1, 3)).reshape(n, 3) / PS
    lmp.close()
    return x, v


def _ours(atoms, constraints, steps, h):
    o = np.arange(0, len(atoms), 3)
    sim = Simulation(atoms.copy(), [Subsystem(LennardJones(epsilon=EPS * LAMMPS_SCALE,
                                                           sigma=SIG, cutoff=RC), h,
                                              particles=o)], constraints=constraints)
    x0, v0 = sim.get_positions(), sim.get_velocities()
    sim.run(steps * h)
    return x0, v0, sim.get_positions(), sim.get_velocities()


def test_rigid_bodies_equal_lammps_fix_rigid_nve(tmp_path):
    """NO_SQUISH bodies under one step are LAMMPS's fix rigid/nve (Miller et al.'s splitting,
    half kicks of P and L around it): equal to round-off. Measured here (LAMMPS 2025.7.22):
    2.9e-13 Å and 5.5e-13 relative in velocity after 200 steps of 1 fs, 2.8e-12 Å after 1000
    (without the unit compensation: 1.8e-9 Å after 100)."""
    atoms = waters(spacing=3.2, speed=0.02)
    h, steps = 1.0 * units.fs, 200
    x0, v0, x, v = _ours(atoms, [RigidBodies(groups_of(len(atoms) // 3))], steps, h)
    xl, vl = _run_lammps(tmp_path, atoms, x0, v0, "fix 1 all rigid/nve molecule", steps, h)
    assert np.abs(xl - x0).max() > 0.5  # molecules moved and turned
    assert np.abs(x - xl).max() < 1e-11
    assert np.abs(v - vl).max() < 1e-10 * np.abs(vl).max()


def test_rattle_equals_lammps_fix_rattle(tmp_path):
    """Bond constraints under one step against LAMMPS's fix rattle (SHAKE positions, RATTLE
    velocities under velocity Verlet), the water's H-H distance held by the angle constraint,
    both at tolerance 1e-13: equal to round-off. Measured here: 2.8e-13 Å and 3.1e-13 relative
    in velocity after 200 steps of 1 fs, 2.3e-12 Å after 1000."""
    atoms = waters(spacing=3.2, speed=0.02)
    h, steps = 1.0 * units.fs, 200
    x0, v0, x, v = _ours(atoms, [BondConstraints(bonds_of(len(atoms) // 3), tol=1e-13,
                                                 settle=False)], steps, h)
    theta = float(np.degrees(np.arccos(np.dot(x0[1] - x0[0], x0[2] - x0[0]) /
                                 np.linalg.norm(x0[1] - x0[0]) / np.linalg.norm(x0[2] - x0[0]))))
    r_oh = float(np.linalg.norm(x0[1] - x0[0]))
    styles = "bond_style zero\nangle_style zero"
    fix = (f"bond_coeff 1 {r_oh!r}\nangle_coeff 1 {theta!r}\nfix 1 all nve\n"
           "fix 2 all rattle 1e-13 500 0 b 1 a 1")
    xl, vl = _run_lammps(tmp_path, atoms, x0, v0, fix, steps, h, bonds=True, styles=styles)
    assert np.abs(xl - x0).max() > 0.5
    err_x, err_v = np.abs(x - xl).max(), np.abs(v - vl).max() / np.abs(vl).max()
    assert err_x < 1e-11 and err_v < 1e-11, (err_x, err_v)


def _spce_run(tmp_path, charged, steps):
    """(ours, LAMMPS's) positions, velocities and t = 0 forces of 64 rigid SPC/E molecules
    (periodic, LJ and DSF Coulomb, or LJ alone) after ``steps`` of 1 fs: NO_SQUISH bodies
    against lj/cut/coul/dsf with fix rigid/nve. LAMMPS's force constants (qqrd2e, mvv2e) are
    compensated on its side, in the charges and epsilon."""
    from avimd.build import WATER_MODELS, water_box, water_subsystems
    from avimd.system import maxwell_boltzmann
    from potentials import COULOMB

    p = WATER_MODELS["spc/e"]
    atoms = water_box(64, model="spc/e", seed=3)
    if not charged:
        atoms.set_initial_charges(np.full(len(atoms), 1e-30))  # (all zero reads: the model's)
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), 300.0, np.random.default_rng(4),
                                        zero_momentum=True))
    n, box = len(atoms), atoms.cell.lengths()
    h, rc, alpha = 1.0 * units.fs, 6.0, 0.2
    subs, _ = water_subsystems(atoms, h, cutoff=rc, alpha=alpha)
    sim = Simulation(atoms, subs, constraints=[RigidBodies(groups_of(n // 3))])
    x0, v0, f0 = sim.get_positions(), sim.get_velocities(), sim.get_forces()
    sim.run(steps * h)
    qqrd2e = 14.399645  # LAMMPS metal units
    q = atoms.get_initial_charges() * np.sqrt(COULOMB / (qqrd2e * LAMMPS_SCALE))
    m = atoms.get_masses()
    lines = ["spce", "", f"{n} atoms", "2 atom types", ""]
    lines += [f"0 {float(box[k])!r} {c}lo {c}hi" for k, c in enumerate("xyz")]
    lines += ["", "Masses", "", f"1 {float(m[0])!r}", f"2 {float(m[1])!r}", "",
              "Atoms # full", ""]
    for i in range(n):
        lines.append(f"{i + 1} {i // 3 + 1} {1 if i % 3 == 0 else 2} {float(q[i])!r} "
                     + " ".join(repr(float(c)) for c in x0[i]))
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} " + " ".join(repr(float(c * PS)) for c in v0[i]) for i in range(n)]
    (tmp_path / "w.data").write_text("\n".join(lines) + "\n")
    lmp = _lammps()
    setup = f"""
        units metal
        atom_style full
        atom_modify map array sort 0 0
        boundary p p p
        read_data {tmp_path / 'w.data'}
        pair_style lj/cut/coul/dsf {alpha} {rc}
        pair_coeff 1 1 {p['epsilon_o'] / LAMMPS_SCALE!r} {p['sigma_o']!r}
        pair_coeff 1 2 0.0 1.0
        pair_coeff 2 2 0.0 1.0
        neighbor 2.0 bin
        neigh_modify every 1 delay 0 check yes exclude molecule/intra all
        fix 1 all rigid/nve molecule
        timestep {h / PS!r}
        run 0
        """
    lmp.commands_string(setup)
    fl = np.ctypeslib.as_array(lmp.gather_atoms("f", 1, 3)).reshape(n, 3) * LAMMPS_SCALE
    lmp.command(f"run {steps}")
    xl = np.ctypeslib.as_array(lmp.gather_atoms("x", 1, 3)).reshape(n, 3)
    vl = np.ctypeslib.as_array(lmp.gather_atoms("v", 1, 3)).reshape(n, 3) / PS
    lmp.close()
    return (x0, sim.get_positions(), sim.get_velocities(), f0), (xl, vl, fl), box


def test_rigid_spce_water_equals_lammps_fix_rigid_nve(tmp_path):
    """Rigid SPC/E under one step against LAMMPS fix rigid/nve. With its LJ alone the two are
    equal to round-off (measured: 6.2e-13 Å after 100 steps), so the integrators are the same.
    With the DSF Coulomb, LAMMPS's lj/cut/coul/dsf evaluates erfc by a polynomial
    approximation (Abramowitz-Stegun, error up to 1.5e-7): its forces differ from ours by 2.1e-7
    of the largest force at t = 0, and the trajectories drift apart from that (5e-10 Å after
    one step, 7e-6 Å after 100, as a 1e-7 force difference does in a liquid); the test holds
    that agreement to the force difference it starts from."""
    from avimd.system import minimum_images

    (x0, x, v, _), (xl, vl, _), box = _spce_run(tmp_path, charged=False, steps=100)
    assert np.abs(minimum_images(xl - x0, box)).max() > 0.3  # molecules moved and turned
    assert np.abs(minimum_images(x - xl, box)).max() < 1e-11
    assert np.abs(v - vl).max() < 1e-11 * np.abs(vl).max()
    (x0, x, v, f0), (xl, vl, fl), box = _spce_run(tmp_path, charged=True, steps=1)
    force_gap = np.abs(f0 - fl).max() / np.abs(f0).max()
    assert 1e-9 < force_gap < 5e-7  # LAMMPS's erfc approximation, not round-off
    assert np.abs(minimum_images(x - xl, box)).max() < 1e-8
