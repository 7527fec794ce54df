"""Outputs and reports: one overwrite rule, append on restart, kept atom data, H5MD that
MDAnalysis reads with masses and dt, write errors raised at the frame that failed, `avimd check`
tolerances relative to the momentum and energy scales, and distinct CLI exit codes."""

import os
import re
import shutil
import subprocess
import sys
from contextlib import contextmanager

import h5py
import MDAnalysis as mda
import numpy as np
import pytest
from ase import units
from ase.io import read
from ase.md.verlet import VelocityVerlet

from avimd import AVI, H5MDWriter, InputError, Simulation, Subsystem
from avimd.build import polymer_cluster, polymer_subsystems, water_box, water_subsystems
from avimd.cli import main
from avimd.config import Config
from avimd.io.traj import TrajWriter
from potentials import LennardJones

from conftest import ARGON, lj_cluster


def small_water():
    atoms = water_box(27, density=1.0, seed=0)
    subs = water_subsystems(atoms, dt={"bonds": 0.25 * units.fs, "angles": 0.5 * units.fs,
                                       "nonbonded": 1.0 * units.fs}, cutoff=4.0)
    return atoms, subs


def test_avi_run_twice_refuses_before_touching_either_file(tmp_path):
    atoms, bonds, angles = polymer_cluster(n_chains=2, n_beads=5)
    traj, h5 = tmp_path / "run.traj", tmp_path / "run.h5md"
    dyn = AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles),
              trajectory=str(traj), h5md=h5)
    dyn.run(3)
    dyn.h5md.close()
    dyn.close()
    size = traj.stat().st_size
    frames = len(read(traj, index=":"))
    with pytest.raises(InputError, match=r"trajectory .*run.traj' already exists; pass "
                                         r"overwrite=True"):
        AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles),
            trajectory=str(traj), h5md=h5)
    assert traj.stat().st_size == size and len(read(traj, index=":")) == frames
    with pytest.raises(InputError, match=r"H5MD file .*run.h5md' already exists"):
        AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles), h5md=h5)
    with pytest.raises(InputError, match=r"trajectory and h5md are the same file"):
        AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles),
            trajectory=str(tmp_path / "x"), h5md=tmp_path / "x")
    with pytest.raises(InputError, match=r"overwrite must be True or False \(a boolean\)"):
        AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles),
            trajectory=str(traj), overwrite="false")
    dyn = AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles),
              trajectory=str(traj), h5md=h5, overwrite=True)
    dyn.run(1)
    dyn.h5md.close()
    assert len(read(traj, index=":")) == 2  # replaced: frames 0 and 1


def test_reported_atoms_and_traj_keep_charges_tags_and_bonds(tmp_path):
    atoms, subs = small_water()
    sim = Simulation(atoms, subs)
    sim.run(5 * units.fs)
    out = sim.get_atoms()
    assert np.array_equal(out.get_initial_charges(), atoms.get_initial_charges())
    assert np.array_equal(out.get_tags(), atoms.get_tags())
    assert np.array_equal(out.info["bonds"], atoms.info["bonds"])
    w = TrajWriter(tmp_path / "w.traj", sim)
    w.write()
    w.close()
    back = read(tmp_path / "w.traj")
    assert np.array_equal(back.get_initial_charges(), atoms.get_initial_charges())
    # fed back to the water split, it gives the same forces as the original atoms
    again = Simulation(back, water_subsystems(back, dt={"bonds": 0.25 * units.fs,
                                                        "angles": 0.5 * units.fs,
                                                        "nonbonded": 1.0 * units.fs},
                                              cutoff=4.0))
    assert again.potential_energy() == pytest.approx(sim.potential_energy(), rel=1e-9)
    with pytest.raises(InputError, match="write\\(\\) after close\\(\\)"):
        w.write()


def test_h5md_has_species_masses_charges_and_dt_for_mdanalysis(tmp_path):
    atoms, subs = small_water()
    sim = Simulation(atoms, subs)
    w = H5MDWriter(tmp_path / "w.h5md", sim)
    w.write()
    sim.run(10 * units.fs, writers=[w], interval=2 * units.fs)
    w.close()
    with h5py.File(tmp_path / "w.h5md", "r") as f:
        traj = f["particles/trajectory"]
        assert np.array_equal(traj["species"][()], atoms.numbers)
        assert np.allclose(traj["mass"][()], atoms.get_masses())
        assert np.allclose(traj["charge"][()], atoms.get_initial_charges())
    u = mda.Universe(str(tmp_path / "w.h5md"))
    assert np.allclose(u.atoms.masses, atoms.get_masses())
    assert np.allclose(u.atoms.charges, atoms.get_initial_charges())
    assert list(u.atoms.elements[:3]) == ["O", "H", "H"]
    assert u.trajectory.dt == pytest.approx(0.002)  # ps
    assert len(u.trajectory) == 6
    u.trajectory.close()
    with pytest.raises(InputError, match=r"write\(\) after close\(\) \(it would replace"):
        w.write()


def test_h5md_append_drops_frames_after_the_restart_time(tmp_path):
    atoms, subs = small_water()
    sim = Simulation(atoms, subs)
    ckpt = tmp_path / "c.npz"
    w = H5MDWriter(tmp_path / "w.h5md", sim)
    w.write()
    sim.run(4 * units.fs, writers=[w], interval=2 * units.fs)
    sim.save_checkpoint(ckpt)
    sim.run(4 * units.fs, writers=[w], interval=2 * units.fs)  # frames a crash would leave
    w.close()
    full = {k: v.copy() for k, v in _h5(tmp_path / "w.h5md").items()}
    # restart from the checkpoint and append: frames after 4 fs are rewritten, not doubled
    again = Simulation.from_checkpoint(ckpt, subsystems=small_water()[1], atoms=atoms)
    w2 = H5MDWriter(tmp_path / "w.h5md", again, append=True)
    again.run(4 * units.fs, writers=[w2], interval=2 * units.fs)
    w2.close()
    appended = _h5(tmp_path / "w.h5md")
    assert np.allclose(appended["time"], [0, 0.002, 0.004, 0.006, 0.008])
    assert np.array_equal(appended["position"], full["position"])  # bit for bit



def test_avi_continued_from_a_checkpoint_appends_as_ase_does(tmp_path):
    """ASE's append_trajectory=True and h5md_options append: the continued AVI writes on
    into the files of the first (they exist: no overwrite needed, nothing lost); the H5MD
    file equals the uninterrupted run's, bit for bit, and the .traj holds ASE's append."""
    atoms, subs = small_water()
    paths = {"trajectory": str(tmp_path / "a.traj"), "h5md": tmp_path / "a.h5md",
             "logfile": str(tmp_path / "a.log")}
    dyn = AVI(atoms, 2 * units.fs, subsystems=subs, **paths)
    dyn.run(2)
    dyn.save_checkpoint(tmp_path / "c.npz")
    dyn.run(2)  # frames a crash would leave after the checkpoint
    dyn.close()
    full = {k: v.copy() for k, v in _h5(paths["h5md"]).items()}
    with pytest.raises(InputError, match="trajectory .* already exists"):
        AVI.from_checkpoint(tmp_path / "c.npz", subsystems=small_water()[1], **paths)
    again = AVI.from_checkpoint(tmp_path / "c.npz", subsystems=small_water()[1],
                                append_trajectory=True, h5md_options={"append": True},
                                **paths)
    again.run(2)
    again.close()
    appended = _h5(paths["h5md"])
    assert np.allclose(appended["time"], [0, 0.002, 0.004, 0.006, 0.008])
    assert np.array_equal(appended["position"], full["position"])
    frames = read(paths["trajectory"], index=":")
    assert len(frames) == 7  # 0..4 of the first run, 3 and 4 again (ASE appends)
    assert np.array_equal(frames[-1].positions, frames[4].positions)
    log = open(paths["logfile"]).read().splitlines()
    assert len(log) == 9 and log[6] == log[0]  # ASE's MDLogger heads its appended lines

def _h5(path):
    with h5py.File(path, "r") as f:
        return {"time": f["particles/trajectory/position/time"][()],
                "position": f["particles/trajectory/position/value"][()]}


@contextmanager
def small_disk(folder, size):
    """A real filesystem of ``size`` (a tmpfs, e.g. "1m") mounted at ``folder``; skips without
    root. Unmounted lazily, so a handle a failing test left open cannot keep it mounted."""
    folder.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)])


def test_h5md_on_a_full_disk_raises_at_the_frame_that_failed(tmp_path):
    with small_disk(tmp_path / "small", "1m") as mount:
        atoms = lj_cluster(n_side=5)  # 125 atoms: ~9 kB a frame
        sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 5 * units.fs)])
        w = H5MDWriter(mount / "full.h5md", sim)
        with pytest.raises(OSError, match=r"frame (\d+)") as err:
            for _ in range(400):
                sim.run(5 * units.fs)
                w.write()
        failed = int(re.search(r"frame (\d+)", str(err.value)).group(1))
        assert w.frames > 5
        with pytest.raises(OSError, match=f"frame {w.frames}"):  # still refused, still named
            w.write()
        w.close()
        # every frame before the failing one is on disk and readable, none is zeros
        with h5py.File(mount / "full.h5md", "r") as f:
            pos = f["particles/trajectory/position/value"][()]
        assert len(pos) == w.frames
        assert failed == w.frames
        assert (np.abs(pos).sum(axis=(1, 2)) > 0).all()


def test_check_uses_momentum_and_energy_scales(tmp_path, capsys):
    # zero net momentum (the default [velocities]) made every correct run "fail"
    atoms, bonds, angles = polymer_cluster(n_chains=2, n_beads=6)
    p = atoms.get_momenta()
    atoms.set_momenta(p - p.mean(axis=0))
    h5 = tmp_path / "w.h5md"
    dyn = AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles), h5md=h5,
              trajectory=str(tmp_path / "w.traj"))
    dyn.run(20)
    dyn.h5md.close()
    dyn.close()
    assert main(["check", str(h5), "--tol-momentum", "1e-10"]) == 0
    out = capsys.readouterr().out
    assert "sum|m v|" in out and "mean KE" in out and "amu Å/ps" in out
    assert main(["check", str(tmp_path / "w.traj"), "--tol-momentum", "1e-10"]) == 0
    out_traj = capsys.readouterr().out
    # the same numbers (momenta in amu Å/ps) from the .traj and the H5MD file of one run
    row_h5 = next(line for line in out.splitlines() if line.startswith("total_energy"))
    row_traj = next(line for line in out_traj.splitlines() if line.startswith("total_energy"))
    assert row_h5.split()[2:4] == row_traj.split()[2:4]
    # the energy tolerance does not depend on where the energy zero lies
    assert main(["check", str(h5), "--tol-energy", "1e-9"]) == 1


def test_check_on_plain_ase_traj_finds_its_time_or_asks_for_it(tmp_path, capsys):
    """ASE's MD writes its step and the frames' interval into the .traj's description: the
    time between frames is their product (said in a note); frames written without one (by
    ase.io.write) need --dt."""
    from ase.io import write

    from avimd.calculator import PotentialCalculator

    atoms = lj_cluster(n_side=2)
    atoms.calc = PotentialCalculator(LennardJones(cutoff=8.0, **ARGON))
    dyn = VelocityVerlet(atoms, 2 * units.fs, trajectory=str(tmp_path / "vv.traj"),
                         loginterval=10)
    dyn.run(100)
    dyn.close()
    assert main(["check", str(tmp_path / "vv.traj")]) == 0
    out = capsys.readouterr().out
    assert "11 frames, 0.2 ps" in out
    assert "the time between frames, 20 fs, is the trajectory's own ASE description (10 steps " \
        "of 2 fs)" in out
    rows = [line for line in out.splitlines() if line.startswith("total_energy")]
    assert main(["check", str(tmp_path / "vv.traj"), "--dt", "20"]) == 0
    out_dt = capsys.readouterr().out
    assert "note:" not in out_dt
    assert rows == [line for line in out_dt.splitlines() if line.startswith("total_energy")]
    write(tmp_path / "bare.traj", read(tmp_path / "vv.traj", index=":"))
    assert main(["check", str(tmp_path / "bare.traj")]) == 2
    assert "stores no time in its frames" in capsys.readouterr().err


def test_check_and_mdanalysis_read_a_file_a_run_is_writing(tmp_path):
    """`avimd check run.h5md` while the run goes on (HDF5 locks a file open for writing
    against every other process): the landed check called it "corrupt, truncated or not an
    avimd H5MD file". Now it reads the frames the run has finished, and says so; MDAnalysis's
    own reader does too with HDF5's lock switched off (HDF5_USE_FILE_LOCKING=FALSE)."""
    atoms, bonds, angles = polymer_cluster(n_chains=2, n_beads=6)
    h5 = tmp_path / "live.h5md"
    dyn = AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles), h5md=h5)
    dyn.run(5)  # the writer holds the file open
    try:
        r = _cli("check", str(h5), "--tol-momentum", "1e-10")
        assert r.returncode == 0, r.stderr
        assert "6 frames" in r.stdout and "open for writing in another process (a run in " \
            "progress): these are the frames it has finished" in r.stdout
        dyn.run(3)
        script = ("import MDAnalysis as mda, avimd.io.h5md; u = mda.Universe(%r); "
                  "print(len(u.trajectory), round(float(u.atoms.masses.sum()), 6))" % str(h5))
        r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                           timeout=120, env={**os.environ, "PYTHONPATH": os.getcwd(),
                                             "HDF5_USE_FILE_LOCKING": "FALSE"})
        assert r.returncode == 0, r.stderr
        frames, mass = r.stdout.split()
        assert int(frames) == 9 and float(mass) == pytest.approx(atoms.get_masses().sum())
    finally:
        dyn.h5md.close()
        dyn.close()
    r = _cli("check", str(h5))  # closed: as any file
    assert r.returncode == 0 and "9 frames" in r.stdout and "in progress" not in r.stdout


def test_closing_the_avi_closes_its_h5md_file(tmp_path):
    """`dyn.close()` and `with AVI(...) as dyn:` closed ASE's trajectory and log but left the
    H5MD file the AVI opened itself open (and locked against other processes) until the
    process ended."""
    atoms, bonds, angles = polymer_cluster(n_chains=2, n_beads=6)
    h5 = tmp_path / "with.h5md"
    with AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles), h5md=h5,
             trajectory=str(tmp_path / "with.traj")) as dyn:
        dyn.run(4)
    assert dyn.h5md._closed
    script = ("import h5py; f = h5py.File(%r, 'r'); "
              "print(f['particles/trajectory/position/value'].shape[0])" % str(h5))
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "HDF5_USE_FILE_LOCKING": "TRUE"})
    assert r.returncode == 0 and r.stdout.split() == ["5"], r.stderr  # no lock left on it
    dyn = AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles),
              h5md=tmp_path / "close.h5md")
    dyn.run(1)
    dyn.close()
    assert dyn.h5md._closed


def test_check_rejects_empty_and_uneven_files(tmp_path, capsys):
    with h5py.File(tmp_path / "empty.h5md", "w") as f:
        f.create_group("observables/time").create_dataset("value", data=np.zeros(0))
        f.create_group("particles/trajectory/box")
    assert main(["check", str(tmp_path / "empty.h5md")]) == 2
    assert "holds no frames" in capsys.readouterr().err
    with h5py.File(tmp_path / "uneven.h5md", "w") as f:
        f.create_group("observables/time").create_dataset("value", data=np.arange(3.0))
        f.create_group("observables/total_energy").create_dataset("value", data=np.arange(2.0))
        f.create_group("particles/trajectory/box")
    assert main(["check", str(tmp_path / "uneven.h5md")]) == 2
    assert "'total_energy' has 2 frames, time has 3" in capsys.readouterr().err


def _cli(*args, cwd=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "avimd", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": os.getcwd()})


def test_cli_exit_codes_are_distinct_and_messages_one_line(tmp_path):
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe\x00garbage")
    r = _cli("run", str(tmp_path / "binary.toml"), cwd=tmp_path)
    assert r.returncode == 2 and "not a text (UTF-8 TOML) file" in r.stderr
    assert "Traceback" not in r.stderr
    (tmp_path / "huge.toml").write_text("[system]\nbuilder = 'polymer_cluster'\n"
                                        "[[subsystems]]\npotential = 'LennardJones'\n"
                                        "dt_fs = 10.0\nparameters = { epsilon = 0.01, "
                                        "sigma = 3.4, cutoff = 8.5 }\n[run]\n"
                                        "duration_ps = 1e308\nsync_fs = 1e307\n")
    r = _cli("run", str(tmp_path / "huge.toml"), "--quiet", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    (tmp_path / "blow.toml").write_text("[system]\nbuilder = 'polymer_cluster'\n"
                                        "[[subsystems]]\npotential = 'LennardJones'\n"
                                        "dt_fs = 500.0\nparameters = { epsilon = 0.0104, "
                                        "sigma = 3.4, cutoff = 8.5 }\n[run]\n"
                                        "duration_ps = 200.0\nsync_fs = 1000.0\n")
    r = _cli("run", str(tmp_path / "blow.toml"), "--quiet", cwd=tmp_path)
    assert r.returncode == 3 and "simulation failed: run blown up" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_out_of_memory_exits_5(tmp_path):
    (tmp_path / "mem.toml").write_text("[system]\nbuilder = 'water_box'\n"
                                       "options = { n_molecules = 1000000000000 }\n[water]\n"
                                       "dt_fs = { bonds = 0.25, angles = 0.5, nonbonded = 1.0 }\n")
    r = subprocess.run(["bash", "-c", f"ulimit -v 8000000; {sys.executable} -m avimd run "
                        "mem.toml --quiet"], capture_output=True, text=True, cwd=tmp_path,
                       env={**os.environ, "PYTHONPATH": os.getcwd()}, timeout=120)
    assert r.returncode == 5 and "avimd run: out of memory" in r.stderr, r.stderr


def test_cold_start_is_detected(tmp_path):
    from potentials import _cache_guard

    root = tmp_path / "copy"
    for pkg in ("avimd", "potentials"):
        shutil.copytree(os.path.join(os.getcwd(), pkg), root / pkg,
                        ignore=shutil.ignore_patterns("__pycache__"))
    assert _cache_guard.cold(root)  # no compiled loop on disk: the CLI says it compiles
    sim = Simulation(lj_cluster(n_side=2), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    sim.run(1.0)
    assert not _cache_guard.cold()  # this checkout's loop is cached now


def test_cli_help_imports_no_numba():
    r = subprocess.run([sys.executable, "-c", "import sys; from avimd.cli import main\n"
                        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
                        "print('numba' in sys.modules)"], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": os.getcwd()}, timeout=60)
    assert r.stdout.strip().splitlines()[-1] == "False", r.stderr
    assert "exit status: 0 ok, 1 tolerance exceeded, 2 bad input" in r.stdout


def test_cli_prints_the_default_config_to_start_from(tmp_path, capsys):
    # a new user had no way to see the embedded default's TOML, to make a config of their own
    from avimd.config import DEFAULT_CONFIG

    r = _cli("run", "--print-config", cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == ""
    assert Config.from_string(r.stdout).data == Config.from_string(DEFAULT_CONFIG).data
    (tmp_path / "mine.toml").write_text(r.stdout.replace("dt_fs = 10.0", "dt_fs = 5.0"))
    assert main(["run", str(tmp_path / "mine.toml"), "--quiet", "--duration", "0.6"]) == 0
    assert "(bonds 4 fs, angles 6 fs, lj 5 fs)" in capsys.readouterr().out
    r = _cli("run", "mine.toml", "--print-config", cwd=tmp_path)
    assert r.returncode == 2 and "leave out CONFIG ('mine.toml')" in r.stderr
    # its reader gone before it wrote (a pipe into head): no message, the status of SIGPIPE
    p = subprocess.Popen([sys.executable, "-m", "avimd", "run", "--print-config"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": os.getcwd()})
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=60) == 141 and err == b"", err


def test_public_submodules_reachable_and_shadowing_potentials_named(tmp_path):
    import avimd

    assert callable(avimd.build.water_box) and hasattr(avimd.topology, "Topology")
    assert hasattr(avimd.compare, "compare") and hasattr(avimd.calculator,
                                                         "PotentialCalculator")
    # every public name loads, from the package itself (``from avimd import X``)
    for name in avimd.__all__:
        assert getattr(avimd, name) is not None, name
    from avimd import PotentialCalculator  # the potentials as an ASE calculator (README)
    assert PotentialCalculator is avimd.calculator.PotentialCalculator
    (tmp_path / "potentials.py").write_text("x = 1\n")
    r = subprocess.run([sys.executable, "-c", "import avimd"], capture_output=True, text=True,
                       cwd=tmp_path, env={**os.environ, "PYTHONPATH": f"{tmp_path}:{os.getcwd()}"})
    assert r.returncode != 0
    assert "potentials.py shadows avimd's 'potentials' package" in r.stderr


def test_an_output_named_for_the_other_format_is_refused_and_read_for_what_it_is(tmp_path,
                                                                                capsys):
    # ASE's Trajectory (and so MolecularDynamics' trajectory=) writes its own format under any
    # name: AVI(trajectory="run.h5md") wrote a ULM file that avimd check, MDAnalysis and the
    # H5MD readers then called corrupt. Refused before anything is written, with the way out;
    # such a file (ASE's VelocityVerlet writes one) is named for what it is.
    from ase.calculators.emt import EMT
    from ase.build import bulk

    from avimd.io.h5md import read_h5md_observables

    atoms = bulk("Cu", cubic=True)
    atoms.calc = EMT()
    h5, traj = tmp_path / "run.h5md", tmp_path / "run.traj"
    with pytest.raises(InputError, match=r"AVI: trajectory '.*run.h5md' would be ASE's .traj "
                                         r"format .* for an H5MD file pass h5md='.*run.h5md', "
                                         r"or name it '.*run.traj'"):
        AVI(atoms, 2 * units.fs, trajectory=str(h5))
    with pytest.raises(InputError, match=r"AVI: h5md '.*run.traj' would be an H5MD \(HDF5\) "
                                         r"file .* pass trajectory='.*run.traj'"):
        AVI(atoms, 2 * units.fs, h5md=traj)
    sim = Simulation(lj_cluster(n_side=2), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    with pytest.raises(InputError, match=r"TrajWriter: .* use H5MDWriter\('.*run.h5md'"):
        TrajWriter(h5, sim)
    with pytest.raises(InputError, match=r"H5MDWriter: .* use TrajWriter\('.*run.traj'"):
        H5MDWriter(traj, sim)
    assert not list(tmp_path.iterdir())
    with VelocityVerlet(atoms, 2 * units.fs, trajectory=str(h5)) as dyn:  # ASE does write it
        dyn.run(2)
    said = r"'.*run.h5md' is an ASE trajectory .* not an H5MD file: rename it '.*run.traj'"
    with pytest.raises(InputError, match=said):
        read_h5md_observables(h5)
    assert main(["check", str(h5)]) == 2
    assert re.search(said, capsys.readouterr().err)
    with pytest.raises(ValueError, match=said):  # MDAnalysis wraps the parser's error
        mda.Universe(str(h5))
    shutil.copy(h5, traj)  # renamed as it says, it reads
    assert main(["check", str(traj)]) == 0


def test_run_refuses_bad_writers_and_durations_before_advancing():
    sim = Simulation(lj_cluster(n_side=2), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    for bad in ("10", True, None, -1.0, float("nan")):
        with pytest.raises(InputError, match=r"run: duration"):
            sim.run(bad)
    with pytest.raises(InputError, match=r"writer <object .*> has no write\(\) method"):
        sim.run(10.0, writers=[object()])
    assert sim.time == 0.0


def test_restart_continues_bit_for_bit_and_appends(tmp_path):
    text = f"""
[system]
builder = "polymer_cluster"
options = {{ n_chains = 2, n_beads = 6, seed = 0 }}

[[subsystems]]
potential = "HarmonicBond"
dt_fs = 4.0
parameters = {{ pairs = "bonds", k = 2.0, r0 = 3.8 }}

[[subsystems]]
potential = "LennardJones"
dt_fs = 10.0
parameters = {{ epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }}

[run]
duration_ps = 1.2
sync_fs = 20.0

[output]
traj = "{tmp_path}/r.traj"
h5md = "{tmp_path}/r.h5md"
interval_fs = 40.0
checkpoint = "{tmp_path}/r.npz"
checkpoint_interval_fs = 400.0
"""
    (tmp_path / "r.toml").write_text(text)
    full, _, _ = Config.from_file(tmp_path / "r.toml").run(quiet=True)
    h5_full = _h5(tmp_path / "r.h5md")
    n_traj = len(read(tmp_path / "r.traj", index=":"))
    # keep the checkpoint written at 0.8 ps and the outputs as a kill after it leaves them
    half = tmp_path / "half"
    half.mkdir()
    short = text.replace("duration_ps = 1.2", "duration_ps = 0.96").replace(str(tmp_path),
                                                                             str(half))
    (half / "r.toml").write_text(short)
    Config.from_file(half / "r.toml").run(quiet=True)
    assert main(["run", str(half / "r.toml"), "--quiet"]) == 2  # outputs exist: refused
    (half / "full.toml").write_text(short.replace("duration_ps = 0.96", "duration_ps = 1.2"))
    code = main(["run", str(half / "full.toml"), "--quiet", "--restart", str(half / "r.npz")])
    assert code == 0
    resumed = Simulation.from_checkpoint(half / "r.npz", subsystems=full.subsystems)
    assert resumed.time == pytest.approx(full.time)
    assert np.array_equal(resumed.state.positions, full.state.positions)
    assert np.array_equal(resumed.state.velocities, full.state.velocities)
    h5_half = _h5(half / "r.h5md")
    assert np.array_equal(h5_half["time"], h5_full["time"])
    assert np.array_equal(h5_half["position"], h5_full["position"])
    assert len(read(half / "r.traj", index=":")) == n_traj
    shutil.rmtree(half)


def test_cli_run_on_a_full_disk_exits_4_naming_the_frame(tmp_path):
    with small_disk(tmp_path / "small", "600k") as mount:
        (tmp_path / "full.toml").write_text(f"""
[system]
builder = "polymer_cluster"
options = {{ n_chains = 8, n_beads = 12, seed = 0 }}

[[subsystems]]
potential = "LennardJones"
dt_fs = 10.0
parameters = {{ epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }}

[run]
duration_ps = 20.0
sync_fs = 20.0

[output]
h5md = "{mount}/run.h5md"
""")
        r = _cli("run", str(tmp_path / "full.toml"), "--quiet", cwd=tmp_path)
        assert r.returncode == 4, r.stderr
        assert re.search(r"avimd run: I/O error: H5MD file .*no space left for frame (\d+)",
                         r.stderr) and "Traceback" not in r.stderr
        n = int(re.search(r"frame (\d+)", r.stderr).group(1))
        with h5py.File(mount / "run.h5md", "r") as f:  # every frame before it is there
            assert len(f["particles/trajectory/position/time"]) == n


def test_a_sigint_during_a_frame_write_waits_for_the_frame(tmp_path):
    import signal as sig

    from avimd.io.atomic import uninterrupted

    done = []
    with pytest.raises(KeyboardInterrupt):
        with uninterrupted():
            os.kill(os.getpid(), sig.SIGINT)  # arrives mid-"write"
            done.append("the rest of the frame")
    assert done == ["the rest of the frame"]
    assert sig.getsignal(sig.SIGINT) is sig.default_int_handler
    sim = Simulation(lj_cluster(n_side=2), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 1.0)])
    w = TrajWriter(tmp_path / "a.traj", sim)
    w.write()
    w.close()
    assert read(tmp_path / "a.traj").info["avimd_time"] == 0.0
