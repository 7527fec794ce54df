"""A periodic cell in any orientation (ASE's fcc primitive cell, a box a cell filter relaxed):
the AVI integrator and `avimd run` turn it into its standard form (a along x, b in the xy
plane), which the kernels take. The AVI reports in the atoms' own frame: checked against ASE's
VelocityVerlet on the same atoms (PotentialCalculator evaluates in the turned frame itself),
through its trajectory, H5MD file and checkpoint; a frame-dependent potential is refused."""

import h5py
import numpy as np
import pytest
from ase import units
from ase.build import bulk
from ase.io import read, write
from ase.md.verlet import VelocityVerlet

from avimd import AVI, InputError, Subsystem
from avimd.calculator import PotentialCalculator
from avimd.config import Config, ConfigError
from avimd.system import standard_frame_rotation
from potentials import LennardJones, UniformField

DT = 5 * units.fs


def primitive_argon(seed=0):
    """Argon in ASE's fcc primitive cell (rows (0, a/2, a/2), (a/2, 0, a/2), (a/2, a/2, 0): not
    lower triangular), repeated 4 times, jittered, with velocities."""
    atoms = bulk("Ar", "fcc", a=5.26).repeat(4)
    rng = np.random.default_rng(seed)
    atoms.positions += rng.normal(0, 0.05, atoms.positions.shape)
    atoms.set_velocities(rng.normal(0, 0.004, atoms.positions.shape))
    return atoms


def lj():
    return LennardJones(0.0104, 3.4, cutoff=6.0, skin=0.5)


def test_the_fcc_primitive_cell_is_not_in_standard_form():
    atoms = primitive_argon()
    r = standard_frame_rotation(atoms.cell.array, True, "test")
    assert r is not None and np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) > 0
    turned = atoms.cell.array @ r
    assert np.abs(turned[np.triu_indices(3, 1)]).max() < 1e-12
    assert (np.diag(turned) > 0).all()
    # for scripts: the turned atoms a Simulation takes (distances and speeds unchanged)
    from avimd import Simulation
    from avimd.system import in_standard_form

    with pytest.raises(InputError, match="in_standard_form"):
        Simulation(atoms, [Subsystem(lj(), DT)])
    inner, rot = in_standard_form(atoms)
    assert np.array_equal(rot, r) and np.allclose(inner.cell.array, turned)
    assert np.allclose(inner.get_all_distances(mic=True), atoms.get_all_distances(mic=True))
    assert np.allclose(np.linalg.norm(inner.get_velocities(), axis=1),
                       np.linalg.norm(atoms.get_velocities(), axis=1))
    Simulation(inner, [Subsystem(lj(), DT)]).run(DT)
    cubic = bulk("Ar", "fcc", a=5.26, cubic=True)
    assert in_standard_form(cubic) == (cubic, None)


def test_avi_on_a_turned_cell_is_ase_velocity_verlet_in_the_atoms_frame():
    atoms = primitive_argon()
    cell = atoms.cell.array.copy()
    peer = atoms.copy()
    peer.calc = PotentialCalculator(lj())
    VelocityVerlet(peer, timestep=DT).run(40)
    dyn = AVI(atoms, DT, subsystems=[Subsystem(lj(), DT, name="lj")])
    assert dyn.frame_rotation is not None
    dyn.run(40)
    assert dyn.sim.neighbor_list_builds()["lj"] > 1
    assert np.array_equal(atoms.cell.array, cell)  # the atoms keep their cell
    scale = np.abs(peer.positions).max()
    assert np.abs(atoms.positions - peer.positions).max() < 1e-11 * scale
    p = np.abs(peer.get_momenta()).max()
    assert np.abs(atoms.get_momenta() - peer.get_momenta()).max() < 1e-9 * p
    f = np.abs(peer.get_forces()).max()
    assert np.abs(atoms.get_forces() - peer.get_forces()).max() < 1e-9 * f
    assert np.isclose(atoms.get_potential_energy(), peer.get_potential_energy(), rtol=1e-11)
    # an observer's change in the atoms' frame is taken over in the simulation's
    atoms.set_momenta(-atoms.get_momenta())
    peer.set_momenta(-peer.get_momenta())
    dyn.run(10)
    VelocityVerlet(peer, timestep=DT).run(10)
    assert np.abs(atoms.positions - peer.positions).max() < 1e-10 * scale


def test_trajectory_h5md_and_checkpoint_of_a_turned_cell_are_in_the_atoms_frame(tmp_path):
    atoms = primitive_argon(seed=1)
    cell = atoms.cell.array.copy()
    dyn = AVI(atoms, DT, subsystems=[Subsystem(lj(), DT, name="lj")],
              trajectory=str(tmp_path / "t.traj"), h5md=tmp_path / "t.h5md", loginterval=5)
    dyn.run(10)
    dyn.save_checkpoint(tmp_path / "c.npz")
    dyn.run(10)
    dyn.close()
    frames = read(tmp_path / "t.traj", index=":")
    assert len(frames) == 5
    with h5py.File(tmp_path / "t.h5md", "r") as f:
        traj = f["particles/trajectory"]
        x = traj["position/value"][:]
        v = traj["velocity/value"][:]
        edges = traj["box/edges/value"][:]
        p = f["observables/linear_momentum/value"][:]
    for k, frame in enumerate(frames):
        assert np.abs(x[k] - frame.positions).max() < 1e-12 * np.abs(x).max()
        assert np.abs(v[k] / 1000 / units.fs - frame.get_velocities()).max() < \
            1e-10 * np.abs(v).max() / 1000 / units.fs
        # the written cell spans the atoms' lattice: an integer matrix of determinant 1 apart
        m = edges[k] @ np.linalg.inv(cell)
        assert np.abs(m - np.rint(m)).max() < 1e-9 and np.isclose(abs(np.linalg.det(m)), 1)
        assert np.allclose(p[k] / 1000 / units.fs, frame.get_momenta().sum(axis=0), rtol=0,
                           atol=1e-9)
    import MDAnalysis as mda

    u = mda.Universe(str(tmp_path / "t.h5md"))  # MDAnalysis keeps float32
    assert np.allclose(u.trajectory[-1].dimensions, atoms.cell.cellpar(), rtol=1e-5)
    assert np.abs(u.trajectory[-1].positions - frames[-1].positions).max() < 1e-4
    # the checkpoint continues in the frame the run was started in, bit for bit
    back = AVI.from_checkpoint(tmp_path / "c.npz")
    assert np.allclose(back.frame_rotation, dyn.frame_rotation, rtol=0, atol=1e-15)
    assert np.allclose(back.atoms.cell.array, cell, rtol=0, atol=1e-12)
    assert np.abs(back.atoms.positions - frames[2].positions).max() < 1e-12 * np.abs(x).max()
    back.run(10)
    assert np.array_equal(back.sim.get_positions(), dyn.sim.get_positions())
    assert np.abs(back.atoms.positions - atoms.positions).max() < 1e-12 * np.abs(x).max()
    # a checkpoint whose stored rotation is not one is refused by name, before it is used
    import json

    with np.load(tmp_path / "c.npz") as data:
        fields = {k: data[k] for k in data.files}
    for bad in (2 * np.eye(3), [[0, 1, 0], [1, 0, 0], [0, 0, 1]], "turn"):
        extra = json.loads(str(fields["extra"]))
        extra["frame_rotation"] = bad.tolist() if isinstance(bad, np.ndarray) else bad
        np.savez(tmp_path / "bad.npz", **{**fields, "extra": np.array(json.dumps(extra))})
        with pytest.raises(InputError, match="checkpoint .*bad.npz.*: frame_rotation must be "
                                             "a \\(3, 3\\) rotation matrix"):
            AVI.from_checkpoint(tmp_path / "bad.npz")


def test_a_turned_cell_with_a_frame_dependent_potential_is_refused(tmp_path):
    atoms = primitive_argon()
    field = UniformField([0.0, 0.0, 1e-3])
    with pytest.raises(InputError, match="AVI: the triclinic cell .* not lower triangular and "
                                         "UniformField depends on the frame"):
        AVI(atoms, DT, subsystems=[Subsystem(lj(), DT), Subsystem(field, DT)])
    from ase.calculators.emt import EMT

    from potentials import ASECalculator

    with pytest.raises(InputError, match="ASECalculator depends on the frame"):
        AVI(atoms, DT, subsystems=[Subsystem(ASECalculator(EMT(), rotation_invariant=False),
                                             DT)])
    sim_atoms = atoms.copy()
    sim_atoms.set_cell(sim_atoms.cell.array @ standard_frame_rotation(atoms.cell.array, True,
                                                                      "test"))
    from avimd import Simulation

    sim = Simulation(sim_atoms, [Subsystem(lj(), DT)])
    with pytest.raises(InputError, match="frame_rotation must be a \\(3, 3\\) rotation"):
        AVI(sim_atoms, DT, simulation=sim, frame_rotation=-np.eye(3))
    with pytest.raises(InputError, match="frame_rotation is the frame of a given simulation"):
        AVI(atoms, DT, subsystems=[Subsystem(lj(), DT)], frame_rotation=np.eye(3))
    write(tmp_path / "argon.traj", atoms)
    text = f"""
[system]
structure = "{tmp_path / 'argon.traj'}"

[[subsystems]]
name = "lj"
potential = "LennardJones"
dt_fs = 5.0
parameters = {{ epsilon = 0.0104, sigma = 3.4, cutoff = 6.0 }}
FIELD
[run]
duration_ps = 0.05
sync_fs = 10.0
"""
    field_entry = """
[[subsystems]]
name = "push"
potential = "UniformField"
dt_fs = 5.0
parameters = { force = [0.0, 0.0, 0.001] }
"""
    with pytest.raises(ConfigError, match="triclinic cell is not lower triangular and "
                                          "UniformField depends on the frame"):
        Config.from_string(text.replace("FIELD", field_entry)).run(quiet=True)
    from avimd.compare import compare

    with pytest.raises(ConfigError, match="UniformField depends on the frame"):
        compare(text.replace("FIELD", field_entry), plans=[
            {"name": "VV", "dt_fs": {"lj": 5.0, "push": 5.0}}], duration_ps=0.01)
    import io

    stream = io.StringIO()
    cfg = Config.from_string(text.replace("FIELD", ""))
    sim, _, _ = cfg.run(stream=stream)
    assert "turned into its standard form" in stream.getvalue()
    assert len(sim.box) == 6  # the turned fcc cell stays triclinic
    # the same lattice in the turned frame: the same energy as in the file's
    start = Config.from_string(text.replace("FIELD", "")).prepare()[0]
    peer = atoms.copy()
    peer.calc = PotentialCalculator(LennardJones(0.0104, 3.4, cutoff=6.0))
    assert np.isclose(start.potential_energy(), peer.get_potential_energy(), rtol=1e-12)


def test_rigid_water_in_a_turned_box_is_the_box_run_and_turned():
    """SETTLE-held SPC/E water in a cubic box seen in another orientation (the cell turned by
    a rotation): the AVI's run is the unturned box's run, turned, to round-off."""
    from scipy.spatial.transform import Rotation

    from avimd.build import water_box, water_subsystems

    atoms = water_box(32, density=1.0, seed=0, model="spc/e")
    atoms.set_velocities(np.random.default_rng(0).normal(0, 0.002, atoms.positions.shape))
    r = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    seen = atoms.copy()
    seen.set_cell(atoms.cell.array @ r)
    seen.positions = atoms.positions @ r
    seen.set_velocities(atoms.get_velocities() @ r)
    runs = []
    for system in (atoms, seen):
        subs, constraints = water_subsystems(atoms, dt={"nonbonded": 2 * units.fs}, cutoff=4.5)
        dyn = AVI(system, 2 * units.fs, subsystems=subs, constraints=constraints)
        dyn.run(10)
        runs.append(dyn)
    assert runs[0].frame_rotation is None and runs[1].frame_rotation is not None
    assert np.abs(seen.positions - atoms.positions @ r).max() < 1e-11
    assert np.abs(seen.get_velocities() - atoms.get_velocities() @ r).max() < 1e-11
    assert np.isclose(seen.get_potential_energy(), atoms.get_potential_energy(), rtol=1e-11)


def test_a_turned_slab_runs_in_its_standard_form():
    """A slab (pbc (True, True, False)) whose a and b leave the xy plane: AVI and
    PotentialCalculator turn it (a along x, b in the xy plane) and give results in the atoms'
    frame, equal to ASE's own LJ and VelocityVerlet on the same atoms; Simulation is told
    how."""
    from ase.build import fcc111
    from ase.calculators.lj import LennardJones as ASELJ

    from avimd import Simulation
    from avimd.system import in_standard_form

    atoms = fcc111("Ar", (8, 8, 4), a=5.26, vacuum=6.0)
    atoms.rattle(0.1, seed=1)
    atoms.set_velocities(np.random.default_rng(0).normal(0, 0.003, (len(atoms), 3)))
    atoms.rotate(25, "z", rotate_cell=True)
    atoms.rotate(10, "x", rotate_cell=True)
    with pytest.raises(InputError, match="periodic axis 0.*in_standard_form"):
        Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, cutoff=8.5), DT)])
    inner, rotation = in_standard_form(atoms)
    assert np.abs(inner.cell.array[:2][np.triu_indices(2, 1, 3)]).max() < 1e-12  # a_y, a_z, b_z
    peer = atoms.copy()
    peer.calc = ASELJ(epsilon=0.0104, sigma=3.4, rc=8.5, smooth=False)
    atoms.calc = LennardJones(0.0104, 3.4, cutoff=8.5)
    assert np.isclose(atoms.get_potential_energy(), peer.get_potential_energy(), rtol=1e-13)
    assert np.abs(atoms.get_forces() - peer.get_forces()).max() < 1e-12
    dyn = AVI(atoms, DT)
    assert np.array_equal(dyn.frame_rotation, rotation)
    dyn.run(40)
    VelocityVerlet(peer, DT).run(40)
    assert np.abs(atoms.positions - peer.positions).max() < 1e-10
    assert np.abs(atoms.get_velocities() - peer.get_velocities()).max() < 1e-11


def _directional_constraints(atoms):
    """ASE constraints naming directions or points in the atoms' frame, on distinct atoms (the
    Hookean's point 0.5 Å from its atom, beyond its slack; its plane 0.05 Å below its atom)."""
    from ase.constraints import FixCartesian, FixedLine, FixedPlane, Hookean

    return [FixedPlane([0, 1], [1.0, 2.0, 3.0]), FixedLine([2], [0.0, 1.0, 1.0]),
            FixCartesian([3], [True, False, False]), FixCartesian([4], [False, True, True]),
            FixCartesian([5], [True, True, True]),
            Hookean(6, atoms.positions[6] + (0.3, -0.4, 0.0), 0.5, 0.2),
            Hookean(8, (0.0, 1.0, 1.0, 0.05 * np.sqrt(2) - atoms.positions[8] @ (0, 1, 1)),
                    0.5)]


def test_turned_constraints_act_in_the_turned_frame_as_the_originals_in_theirs():
    # ASE itself is the reference: adjusting turned positions with the turned constraints
    # equals adjusting the originals and turning the result
    from avimd.system import turned, turned_constraints

    atoms = primitive_argon()
    atoms.set_constraint(_directional_constraints(atoms))
    r = standard_frame_rotation(atoms.cell.array, True, "test")
    inner = turned(atoms, r)
    assert len(inner.constraints) == len(atoms.constraints)
    rng = np.random.default_rng(3)
    new = atoms.positions + rng.normal(0, 0.3, atoms.positions.shape)
    forces = rng.normal(0, 1.0, atoms.positions.shape)
    mine, inner_new, inner_f = new.copy(), new @ r, forces @ r
    for c, c_in in zip(atoms.constraints, inner.constraints):
        c.adjust_positions(atoms, mine)
        c_in.adjust_positions(inner, inner_new)
        f = forces.copy()
        c.adjust_forces(atoms, f)
        c_in.adjust_forces(inner, inner_f)
        forces = f
        if hasattr(c, "adjust_potential_energy"):
            assert np.isclose(c_in.adjust_potential_energy(inner),
                              c.adjust_potential_energy(atoms), rtol=1e-12, atol=0)
    assert np.abs(inner_new - mine @ r).max() < 1e-12
    assert np.abs(inner_f - forces @ r).max() < 1e-12
    # the originals are left as they were; constraints naming no direction pass through
    assert atoms.constraints[0].dir.tolist() != inner.constraints[0].dir.tolist()
    from ase.constraints import FixAtoms

    kept = FixAtoms([7])
    assert turned_constraints([kept], r)[0] is kept


def test_avi_with_directional_constraints_on_a_turned_cell_is_ase_velocity_verlet():
    # FixedPlane, FixedLine and FixCartesian were applied in the simulation's frame unturned
    # (millimetres off ASE after ten steps); a Hookean to a point or a plane was refused
    atoms = primitive_argon(seed=2)
    atoms.set_constraint(_directional_constraints(atoms))
    peer = atoms.copy()
    peer.calc = PotentialCalculator(lj())
    atoms.calc = PotentialCalculator(lj())
    VelocityVerlet(peer, timestep=DT).run(20)
    dyn = AVI(atoms, DT)
    assert dyn.frame_rotation is not None
    dyn.run(20)
    scale = np.abs(peer.positions).max()
    assert np.abs(atoms.positions - peer.positions).max() < 1e-10 * scale
    p = np.abs(peer.get_momenta()).max()
    assert np.abs(atoms.get_momenta() - peer.get_momenta()).max() < 1e-9 * p
    assert np.isclose(atoms.get_potential_energy(), peer.get_potential_energy(), rtol=1e-10)
