"""Trajectories (.traj and H5MD) read back by ASE, h5py and MDAnalysis, and `avimd check`."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import MDAnalysis as mda
import numpy as np
import pytest
from ase import units
from ase.io import Trajectory, read, write

from avimd import AVI, H5MDWriter, InputError, Simulation, Subsystem
from avimd.cli import main
from avimd.build import polymer_cluster, polymer_subsystems
from potentials import LennardJones

from conftest import ARGON, lj_cluster

PS = 1000 * units.fs


@pytest.fixture
def polymer_run(tmp_path):
    atoms, bonds, angles = polymer_cluster(n_chains=2, n_beads=6)
    traj, h5 = tmp_path / "run.traj", tmp_path / "run.h5md"
    dyn = AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles),
              trajectory=str(traj), h5md=h5, loginterval=2)
    dyn.run(10)
    dyn.h5md.close()
    return dyn, traj, h5, atoms


def test_traj_and_h5md_hold_the_same_frames(polymer_run):
    dyn, traj, h5, _ = polymer_run
    frames = read(traj, index=":")
    u = mda.Universe(str(h5))  # no topology file
    assert len(frames) == len(u.trajectory) == 6
    for atoms, ts in zip(frames, u.trajectory):
        assert np.allclose(ts.positions, atoms.positions, rtol=0, atol=1e-5)
        assert np.allclose(ts.velocities, atoms.get_velocities() * PS, rtol=1e-6, atol=1e-6)
        assert np.isclose(ts.time, atoms.info["avimd_time"] / PS)
        assert np.isclose(ts.data["total_energy"],
                          atoms.get_kinetic_energy() + atoms.get_potential_energy(), atol=1e-10)
        # forces written in kJ/(mol Å), read back by MDAnalysis in its own kJ/(mol Å)
        assert np.allclose(ts.forces, atoms.get_forces() * units.mol / units.kJ, rtol=1e-5,
                           atol=1e-5)
    assert ts.dimensions is None  # open system: no box edges


def test_ase_reads_h5md_frames_as_the_traj_holds_them(polymer_run, tmp_path):
    """`ase.io.read("run.h5md", ":")` (and `ase gui run.h5md`): the ase.ioformats entry point
    of setup.cfg. Each frame equals the .traj's of the same run: positions, momenta, energy,
    forces, species, masses, time; a periodic triclinic one its cell and pbc."""
    from ase.build import bulk

    from avimd.calculator import PotentialCalculator

    dyn, traj, h5, _ = polymer_run
    frames, back = read(traj, index=":"), read(h5, index=":")
    assert len(back) == len(frames) == 6
    for ref, got in zip(frames, back):
        assert np.array_equal(got.numbers, ref.numbers)
        assert np.allclose(got.get_masses(), ref.get_masses(), rtol=1e-12)
        assert np.allclose(got.positions, ref.positions, rtol=0, atol=1e-12)
        assert np.allclose(got.get_momenta(), ref.get_momenta(), rtol=1e-12, atol=1e-14)
        assert got.get_potential_energy() == pytest.approx(ref.get_potential_energy(),
                                                           abs=1e-12)
        assert np.allclose(got.get_forces(), ref.get_forces(), rtol=1e-12, atol=1e-13)
        assert got.info["avimd_time"] == pytest.approx(ref.info["avimd_time"], rel=1e-12)
        assert not got.pbc.any()
    assert read(h5).info["avimd_time"] == pytest.approx(frames[-1].info["avimd_time"])
    from ase.io import iread

    first = next(iread(h5, index=":"))  # one frame at a time
    assert np.allclose(first.positions, frames[0].positions, rtol=0, atol=1e-12)
    assert [a.info["avimd_time"] for a in read(h5, index="1:4")] == \
        pytest.approx([a.info["avimd_time"] for a in frames[1:4]])
    # a triclinic periodic run: the cell matrix and pbc, while the writer still has it open
    atoms = bulk("Ar", "fcc", a=5.26).repeat(4)
    atoms.rattle(0.05, seed=1)
    atoms.set_initial_charges(np.linspace(-0.1, 0.1, len(atoms)))
    atoms.calc = PotentialCalculator(LennardJones(0.0104, 3.4, cutoff=5.5))
    dyn = AVI(atoms, 2 * units.fs, h5md=tmp_path / "tri.h5md",
              trajectory=str(tmp_path / "tri.traj"))
    dyn.run(3)
    got, ref = read(tmp_path / "tri.h5md"), read(tmp_path / "tri.traj")
    assert np.allclose(got.cell.array, ref.cell.array, rtol=0, atol=1e-12) and got.pbc.all()
    assert np.allclose(got.positions, ref.positions, rtol=0, atol=1e-12)
    assert np.allclose(got.get_initial_charges(), atoms.get_initial_charges())
    dyn.h5md.close()
    dyn.close()
    # not an H5MD trajectory: said so, by name
    with h5py.File(tmp_path / "other.h5md", "w") as f:
        f.create_group("something")
    with pytest.raises(InputError, match=r"other.h5md' is not an H5MD trajectory avimd reads"):
        read(tmp_path / "other.h5md")


def test_h5md_opens_with_a_topology_file(polymer_run, tmp_path):
    dyn, traj, h5, atoms = polymer_run
    pdb = tmp_path / "top.pdb"
    write(pdb, atoms)
    u = mda.Universe(str(pdb), str(h5))
    assert len(u.trajectory) == 6 and u.atoms.n_atoms == len(atoms)
    u.trajectory[-1]
    last = read(traj, index=-1)
    assert np.allclose(u.atoms.positions, last.positions, atol=1e-5)


def test_h5md_layout_follows_the_spec(polymer_run):
    dyn, _, h5, atoms = polymer_run
    with h5py.File(h5, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "avimd"
        assert "name" in f["h5md/author"].attrs
        box = f["particles/trajectory/box"]
        assert box.attrs["dimension"] == 3 and list(box.attrs["boundary"]) == [b"none"] * 3
        pos = f["particles/trajectory/position"]
        assert pos["value"].attrs["unit"] == "Angstrom" and pos["time"].attrs["unit"] == "ps"
        assert f["particles/trajectory/velocity/step"] == pos["step"]  # hard links
        assert list(pos["step"][()]) == [0, 2, 4, 6, 8, 10]
        bonds = f["connectivity/bonds"][()]
        assert bonds.shape == (10, 2)
        assert f[f["connectivity/bonds"].attrs["particles_group"]] == f["particles/trajectory"]
        obs = f["observables"]
        for name in ("kinetic_energy", "potential_energy", "total_energy", "linear_momentum",
                     "angular_momentum", "time", "potential_energy_bonds",
                     "potential_energy_angles", "potential_energy_lj"):
            assert obs[name]["value"].shape[0] == 6, name
        parts = sum(obs[f"potential_energy_{n}"]["value"][()] for n in ("bonds", "angles", "lj"))
        assert np.allclose(parts, obs["potential_energy"]["value"][()], rtol=1e-12)


def test_periodic_h5md_has_time_dependent_edges_and_options(tmp_path):
    atoms = lj_cluster(n_side=3)
    atoms.set_cell([24.0, 25.0, 26.0])
    atoms.pbc = True
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 5 * units.fs)])
    w = H5MDWriter(tmp_path / "p.h5md", sim, fields=("position",), precision="single",
                   compression="gzip")
    sim.run(100 * units.fs, writers=[w], interval=20 * units.fs)
    w.close()
    with h5py.File(tmp_path / "p.h5md", "r") as f:
        traj = f["particles/trajectory"]
        assert set(traj) == {"box", "position", "species", "mass"}
        assert traj["position/value"].dtype == np.float32
        assert traj["position/value"].compression == "gzip"
        assert traj["box/edges/value"].shape == (5, 3)
    u = mda.Universe(str(tmp_path / "p.h5md"))
    assert len(u.trajectory) == 5
    assert np.allclose(u.trajectory[0].dimensions[:3], [24.0, 25.0, 26.0])


def test_simulation_run_takes_ase_and_h5md_writers(tmp_path):
    sim = Simulation(lj_cluster(n_side=2), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 3.0)])
    h = H5MDWriter(tmp_path / "s.h5md", sim)
    with Trajectory(str(tmp_path / "s.traj"), "w") as t:
        sim.run(100.0, writers=[h, t], interval=25.0)
    h.close()
    frames = read(tmp_path / "s.traj", index=":")
    assert len(frames) == 4 and len(mda.Universe(str(tmp_path / "s.h5md")).trajectory) == 4
    assert np.isclose(frames[-1].info["avimd_time"], 100.0)


def test_h5md_survives_sigkill_with_every_frame_written(tmp_path):
    path = tmp_path / "killed.h5md"
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from conftest import lj_cluster, ARGON
        from avimd import Simulation, Subsystem, H5MDWriter
        from potentials import LennardJones
        sim = Simulation(lj_cluster(), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 3.0)])
        w = H5MDWriter({str(path)!r}, sim)
        while True:
            sim.run(3.0)
            w.write()
            print(w.frames, flush=True)
            time.sleep(0.002)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    written = 0
    deadline = time.time() + 120
    while written < 25 and time.time() < deadline:
        written = int(proc.stdout.readline())
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert written >= 25
    with h5py.File(path, "r") as f:
        n = f["particles/trajectory/position/value"].shape[0]
    assert n >= written  # every frame reported before the kill is there
    u = mda.Universe(str(path))
    assert len(u.trajectory) == n
    u.trajectory[-1]
    assert np.isfinite(u.atoms.positions).all()


def test_a_file_being_written_reads_consistently_while_frames_arrive(tmp_path):
    """`avimd check` on a file a run is writing as fast as it can: every read gives whole
    frames (observables at least as long as the times, read first), never an error."""
    from avimd.io.h5md import read_h5md_observables

    path = tmp_path / "live.h5md"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from conftest import lj_cluster, ARGON
        from avimd import Simulation, Subsystem, H5MDWriter
        from potentials import LennardJones
        sim = Simulation(lj_cluster(), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 3.0)])
        w = H5MDWriter({str(path)!r}, sim)
        for i in range(100000):
            sim.run(3.0)
            w.write()
            if i == 2:
                print("ready", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        counts = []
        for _ in range(40):
            notes = []
            t, series, _ = read_h5md_observables(path, notes)
            assert all(len(v) == len(t) for v in series.values())
            assert np.all(np.diff(t) > 0) and notes  # said to be in progress
            counts.append(len(t))
            time.sleep(0.01)
        assert counts[-1] > counts[0]  # frames arrived while it read
    finally:
        proc.kill()
        proc.wait()


def test_bad_output_paths(tmp_path):
    sim = Simulation(lj_cluster(n_side=2), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 3.0)])
    with pytest.raises(InputError, match=r"folder .*nowhere.* does not exist"):
        H5MDWriter(tmp_path / "nowhere" / "x.h5md", sim)
    with pytest.raises(InputError, match="is a folder, not a file"):
        H5MDWriter(tmp_path, sim)
    (tmp_path / "old.h5md").write_bytes(b"precious")
    with pytest.raises(InputError, match="already exists; pass overwrite=True"):
        H5MDWriter(tmp_path / "old.h5md", sim)
    assert (tmp_path / "old.h5md").read_bytes() == b"precious"
    H5MDWriter(tmp_path / "old.h5md", sim, overwrite=True).write()
    atoms = lj_cluster(n_side=2)
    with pytest.raises(InputError, match=r"trajectory .*missing.* does not exist"):
        AVI(atoms, 1.0, subsystems=[Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)],
            trajectory=str(tmp_path / "missing" / "a.traj"))
    with pytest.raises(InputError, match="fields must be"):
        H5MDWriter(tmp_path / "f.h5md", sim, fields=("position", "charge"))
    # appending to a file that is not HDF5: refused naming it, the file left as it was and
    # no copy left beside it (a restart rewrites the file through a fresh copy)
    (tmp_path / "junk.h5md").write_bytes(b"not hdf5 at all")
    with pytest.raises(InputError, match=r"junk.h5md.* cannot be opened to append"):
        H5MDWriter(tmp_path / "junk.h5md", sim, append=True)
    assert (tmp_path / "junk.h5md").read_bytes() == b"not hdf5 at all"
    assert sorted(p.name for p in tmp_path.iterdir() if "junk" in p.name) == ["junk.h5md"]


def test_check_command_reports_and_fails_on_tolerance(polymer_run, tmp_path, capsys):
    _, traj, h5, _ = polymer_run
    assert main(["check", str(traj), "--tol-momentum", "1e-12"]) == 0
    out = capsys.readouterr().out
    assert "linear_momentum" in out and "angular_momentum" in out and "total_energy" in out
    assert main(["check", str(h5), "--tol-energy", "1e-9", "--plot",
                 str(tmp_path / "c.png")]) == 1
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad.h5md"
    bad.write_bytes(b"not hdf5 at all")
    assert main(["check", str(bad)]) == 2
    assert "corrupt, truncated" in capsys.readouterr().err


def test_check_refuses_a_plot_path_before_reading_and_says_what_it_ignores(polymer_run,
                                                                           tmp_path, capsys):
    _, traj, h5, _ = polymer_run
    # a plot into a missing folder, or without an image suffix (matplotlib would add .png to
    # the name, and the report named the file it did not write), came after the whole read:
    # now before it, so even a file that is not there is not reached
    assert main(["check", str(tmp_path / "nothere.traj"), "--plot",
                 str(tmp_path / "nodir" / "c.png")]) == 2
    err = capsys.readouterr().err
    assert "--plot" in err and "nodir' does not exist" in err and "nothere" not in err
    assert main(["check", str(h5), "--plot", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "name the image with a suffix matplotlib writes" in err and ".png" in err
    assert not (tmp_path / "c.png").exists()
    # --dt for a file that stores its frames' times: said, not silently dropped
    for path in (traj, h5):
        assert main(["check", str(path), "--dt", "5"]) == 0
        assert "the time between frames given (5 fs) is not used" in capsys.readouterr().out
    # a file of no trajectory format: ase.io's bare 'toml' said in words
    (tmp_path / "run.toml").write_text("[run]\nduration_ps = 1.0\n")
    assert main(["check", str(tmp_path / "run.toml")]) == 2
    assert "is not a trajectory: ase.io knows no format 'toml'" in capsys.readouterr().err


def test_check_marks_the_energy_of_ases_thermostats_as_not_conserved(tmp_path, capsys):
    # a .traj of ASE's Langevin read as a run whose energy drifted (and failed --tol-energy),
    # and later whose momentum did (--tol-momentum: friction and noise change it); its
    # description names the integrator: marked, as avimd marks its own thermostats
    from ase.calculators.emt import EMT
    from ase.md.langevin import Langevin
    from ase.md.verlet import VelocityVerlet

    def copper():
        atoms = lj_cluster(n_side=2)
        atoms.set_chemical_symbols(["Cu"] * len(atoms))
        atoms.positions *= 2.55 / 3.8
        atoms.calc = EMT()
        return atoms

    Langevin(copper(), 2 * units.fs, temperature_K=300, friction=0.02, fixcm=False,
             trajectory=str(tmp_path / "nvt.traj"), loginterval=2,
             rng=np.random.default_rng(0)).run(20)
    VelocityVerlet(copper(), 2 * units.fs, trajectory=str(tmp_path / "nve.traj"),
                   loginterval=2).run(20)
    frames = read(tmp_path / "nvt.traj", ":")
    p = np.array([f.get_momenta().sum(axis=0) for f in frames])
    assert np.abs(p - p[0]).max() > 1e-3 * np.abs(frames[0].get_momenta()).sum()  # it moved
    assert main(["check", str(tmp_path / "nvt.traj"), "--tol-energy", "1e-12",
                 "--tol-momentum", "1e-12"]) == 0
    rows = capsys.readouterr().out.splitlines()
    for quantity in ("linear_momentum", "angular_momentum", "total_energy"):
        row = next(line for line in rows if line.startswith(quantity))
        assert "not conserved: written by ASE's Langevin (a thermostat or barostat" in row
    assert main(["check", str(tmp_path / "nve.traj"), "--tol-energy", "1e-12"]) == 1
    rows = capsys.readouterr().out.splitlines()
    assert not any("not conserved" in line for line in rows)
    assert main(["check", str(tmp_path / "nve.traj"), "--tol-momentum", "1e-12"]) == 0


def test_atoms_held_by_fixatoms_mark_the_momenta_not_conserved(tmp_path, capsys,
                                                               monkeypatch):
    """A slab with its bottom layer held (ASE's FixAtoms: a wall) does not conserve momentum,
    run by ASE's VelocityVerlet or by avimd: both .traj are marked by avimd check (and
    --tol-momentum passes), the energy is not marked (and still checked); `avimd run` on the
    structure reports the momenta as not conserved instead of failing its tolerance."""
    from ase.build import fcc111
    from ase.calculators.emt import EMT
    from ase.constraints import FixAtoms
    from ase.md.verlet import VelocityVerlet

    from avimd import AVI

    def slab():
        atoms = fcc111("Cu", (3, 3, 3), vacuum=6.0)
        atoms.set_constraint(FixAtoms(mask=atoms.get_tags() == 3))
        atoms.set_velocities(np.random.default_rng(1).normal(0, 0.02, (len(atoms), 3)))
        atoms.calc = EMT()
        return atoms

    VelocityVerlet(slab(), 2 * units.fs, trajectory=str(tmp_path / "vv.traj")).run(20)
    dyn = AVI(slab(), 2 * units.fs, trajectory=str(tmp_path / "avi.traj"))
    dyn.run(20)
    assert dyn.sim.not_conserved == {
        q: "not conserved: FixAtoms holds 9 atoms still"
        for q in ("linear_momentum", "angular_momentum")}
    frames = read(tmp_path / "vv.traj", ":")
    p = np.array([f.get_momenta().sum(axis=0) for f in frames])
    assert np.abs(p - p[0]).max() > 1e-2 * np.abs(frames[0].get_momenta()).sum()  # it moved
    for name, why in (("vv.traj", "not conserved: the atoms carry ASE's FixAtoms"),
                      ("avi.traj", "not conserved: FixAtoms holds 9 atoms still")):
        assert main(["check", str(tmp_path / name), "--tol-momentum", "1e-12"]) == 0, name
        rows = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()
                if line.strip()}
        assert why in rows["linear_momentum"] and why in rows["angular_momentum"], name
        assert "not conserved" not in rows["total_energy"], name
        assert main(["check", str(tmp_path / name), "--tol-energy", "1e-12"]) == 1, name
        capsys.readouterr()
    monkeypatch.chdir(tmp_path)
    frames[0].write("slab.traj")
    (tmp_path / "run.toml").write_text("""
[system]
structure = "slab.traj"
repeat = [2, 2, 1]

[[subsystems]]
potential = "LennardJones"
dt_fs = 2.0
parameters = { epsilon = 0.1, sigma = 2.27, cutoff = 5.0 }

[run]
duration_ps = 0.05
sync_fs = 10.0
""")
    assert main(["run", "run.toml"]) == 0
    out = capsys.readouterr().out
    assert "linear_momentum" in out and "not conserved: FixAtoms holds 36 atoms still" in out


def test_a_hookean_between_two_atoms_keeps_the_momenta_one_to_a_point_does_not(tmp_path):
    """avimd check's reading of a .traj's ASE constraints: a spring between two atoms is
    internal (equal and opposite forces along their line), a spring to a point is not."""
    from ase.constraints import Hookean
    from ase.io import write

    from avimd.diagnostics import read_not_conserved

    atoms = lj_cluster(n_side=2)
    atoms.set_constraint(Hookean(0, 1, k=1.0, rt=3.0))
    write(tmp_path / "pair.traj", atoms)
    assert read_not_conserved(tmp_path / "pair.traj") == {}
    atoms.set_constraint(Hookean(0, [0.0, 0.0, 0.0], k=1.0, rt=3.0))
    write(tmp_path / "point.traj", atoms)
    assert read_not_conserved(tmp_path / "point.traj") == {
        q: "not conserved: the atoms carry ASE's Hookean"
        for q in ("linear_momentum", "angular_momentum")}


def test_check_flags_angular_momentum_under_pbc(tmp_path, capsys):
    atoms = lj_cluster(n_side=3)
    atoms.set_cell([24.0, 25.0, 26.0])
    atoms.pbc = True
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 5 * units.fs)])
    with Trajectory(str(tmp_path / "p.traj"), "w") as t:
        sim.run(200 * units.fs, writers=[t], interval=20 * units.fs)
    assert main(["check", str(tmp_path / "p.traj"), "--tol-momentum", "1e-12"]) == 0
    out = capsys.readouterr().out
    assert "not conserved under periodic boundaries" in out


def _long_trajectory(path, n_frames, n_atoms=3000, fmt="traj", cut=False, every=PS):
    """``n_frames`` frames of ``n_atoms`` random atoms with momenta, an energy and avimd's time
    (0, 1, 2, ... times ``every``); ``cut`` leaves the last frame's write cut short, as a kill
    would."""
    from ase import Atoms
    from ase.calculators.singlepoint import SinglePointCalculator

    rng = np.random.default_rng(1)
    frames = []
    for i in range(n_frames):
        a = Atoms(f"Ar{n_atoms}", positions=rng.uniform(0, 40, (n_atoms, 3)))
        a.set_velocities(rng.normal(scale=0.01, size=(n_atoms, 3)))
        a.calc = SinglePointCalculator(a, energy=-0.5 * i, forces=np.zeros((n_atoms, 3)))
        a.info["avimd_time"] = i * every
        frames.append(a)
    write(path, frames, format="traj" if fmt == "traj" else "extxyz")
    if cut:
        with open(path, "r+b") as f:
            f.truncate(os.path.getsize(path) - 1000)
    return frames


def _peak_bytes(call):
    """Peak of the memory numpy and Python allocate during ``call()`` (tracemalloc)."""
    import tracemalloc

    tracemalloc.start()
    try:
        call()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("fmt, n_atoms", [("traj", 3000), ("extxyz", 500)])  # (text: slow)
def test_check_reads_a_long_trajectory_a_frame_at_a_time(tmp_path, fmt, n_atoms):
    """`avimd check` holds one frame of an ASE trajectory at a time (its memory does not grow
    with the file: a long run's .traj is many times the machine's memory), and its series are
    what plain numpy gives from the frames."""
    from avimd.diagnostics import read_series

    suffix = "traj" if fmt == "traj" else "extxyz"
    short, long_ = tmp_path / f"short.{suffix}", tmp_path / f"long.{suffix}"
    _long_trajectory(short, 2, n_atoms, fmt=fmt)
    _long_trajectory(long_, 30, n_atoms, fmt=fmt)
    frames = read(long_, index=":")  # as stored (extxyz: as text)
    frame_bytes = n_atoms * 3 * 8 * 3  # positions, momenta, forces
    peaks = [_peak_bytes(lambda p=p: read_series(p)) for p in (short, long_)]
    assert peaks[1] < peaks[0] + 4 * frame_bytes, (peaks, frame_bytes)  # all 30: 90 frames'
    t, series, periodic = read_series(long_)
    assert np.allclose(t, np.arange(30)) and not periodic
    p = np.array([a.get_momenta().sum(axis=0) for a in frames]) * PS
    ang = np.array([np.cross(a.positions, a.get_momenta()).sum(axis=0) for a in frames]) * PS
    ke = np.array([0.5 * (a.get_masses()[:, None] * a.get_velocities() ** 2).sum()
                   for a in frames])
    assert np.allclose(series["linear_momentum"], p, rtol=1e-12, atol=1e-9)
    assert np.allclose(series["angular_momentum"], ang, rtol=1e-12, atol=1e-7)
    assert np.allclose(series["total_energy"], ke - 0.5 * np.arange(30), rtol=1e-12)
    scale = [np.linalg.norm(a.get_masses()[:, None] * a.get_velocities(), axis=1).sum() * PS
             for a in frames]
    assert np.allclose(series["momentum_scale"], scale, rtol=1e-12)


def test_trajectory_appended_after_a_restart_is_trimmed_a_frame_at_a_time(tmp_path):
    """A restart's TrajWriter(append=True) drops the frames after the checkpoint's time and a
    last frame a kill cut short, reading one frame at a time."""
    from avimd.io.traj import CompleteFrames, TrajWriter

    path = tmp_path / "run.traj"
    frames = _long_trajectory(path, 30, cut=True, every=units.fs)
    kept = CompleteFrames(path)
    assert len(list(kept)) == 29 and kept.cut  # the cut frame is not read
    sim = Simulation(lj_cluster(n_side=2), [Subsystem(LennardJones(cutoff=8.0, **ARGON),
                                                      units.fs)])
    sim.run(25 * units.fs)  # where the checkpoint stood, on the frames' clock
    frame_bytes = 3000 * 3 * 8 * 3
    peak = _peak_bytes(lambda: TrajWriter(path, sim, append=True).close())
    assert peak < 6 * frame_bytes, peak  # all 29: 87 frames' worth
    back = read(path, index=":")
    assert [a.info["avimd_time"] / units.fs for a in back] == pytest.approx(range(26))
    assert np.array_equal(back[7].positions, frames[7].positions)
    again = CompleteFrames(path)
    assert len(list(again)) == 26 and not again.cut
    assert _peak_bytes(lambda: TrajWriter(path, sim, append=True).close()) < 6 * frame_bytes
    assert len(read(path, index=":")) == 26  # nothing to drop: the file is left as it is
