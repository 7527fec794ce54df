"""Fault injection: a running `avimd run` killed with SIGKILL or interrupted with SIGINT at
random moments leaves an H5MD file, a .traj and a checkpoint that all open with every flushed
frame, and a restart from that checkpoint ends bit for bit where the uninterrupted run does."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from avimd import Simulation
from avimd.config import Config
from avimd.diagnostics import read_series
from avimd.io.traj import CompleteFrames

CONFIG = """
[system]
builder = "polymer_cluster"
options = {{ n_chains = 6, n_beads = 10, temperature_K = 30.0, seed = 0 }}

[[subsystems]]
name = "bonds"
potential = "HarmonicBond"
dt_fs = 4.0
parameters = {{ pairs = "bonds", k = 2.0, r0 = 3.8 }}

[[subsystems]]
name = "angles"
potential = "HarmonicAngle"
dt_fs = 6.0
parameters = {{ triples = "angles", k = 0.5, theta0 = 2.8 }}

[[subsystems]]
name = "lj"
potential = "LennardJones"
dt_fs = 10.0
parameters = {{ epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }}

[run]
duration_ps = {duration}
sync_fs = 60.0

[output]
traj = "run.traj"
h5md = "run.h5md"
interval_fs = 120.0
checkpoint = "run.npz"
checkpoint_interval_fs = 1200.0
"""
DURATION_PS = 30.0


def _cli(*args, cwd):
    return subprocess.Popen([sys.executable, "-m", "avimd", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": os.getcwd()})


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("whole")
    (folder / "run.toml").write_text(CONFIG.format(duration=DURATION_PS))
    start = time.perf_counter()
    sim, _, _ = Config.from_file(folder / "run.toml").run(quiet=True)
    return sim, time.perf_counter() - start


def _check_outputs(folder):
    """Every output opens; the frames on disk are whole, in time order, at the interval."""
    with h5py.File(folder / "run.h5md", "r") as f:
        times = f["particles/trajectory/position/time"][()]  # a frame counts once timed
        pos = f["particles/trajectory/position/value"][:len(times)]
        for name in f["observables"]:  # at most one partial row of a write cut short
            assert len(times) <= len(f["observables"][name]["value"]) <= len(times) + 1, name
    assert len(times) >= 1 and np.allclose(np.diff(times), 0.12)  # ps
    assert np.isfinite(pos).all() and (np.abs(pos).sum(axis=(1, 2)) > 0).all()
    t, series, _ = read_series(folder / "run.h5md")
    assert len(t) == len(times) and all(len(v) == len(t) for v in series.values())
    readable = CompleteFrames(folder / "run.traj")
    frames = list(readable)
    cut = readable.cut
    assert len(frames) >= 1 and all(np.isfinite(a.positions).all() for a in frames)
    times_traj = [a.info["avimd_time"] for a in frames]
    assert np.allclose(np.diff(times_traj), times_traj[1] - times_traj[0]) if len(frames) > 2 \
        else True
    return len(times), len(frames), cut


@pytest.mark.parametrize("sig, seed", [(signal.SIGKILL, 1), (signal.SIGKILL, 2),
                                       (signal.SIGKILL, 3), (signal.SIGINT, 4),
                                       (signal.SIGINT, 5), (signal.SIGINT, 6)])
def test_killed_run_leaves_readable_files_and_restarts_bit_for_bit(tmp_path, reference, sig,
                                                                    seed):
    whole, wall = reference
    (tmp_path / "run.toml").write_text(CONFIG.format(duration=DURATION_PS))
    delay = np.random.default_rng(seed).uniform(0.0, 0.4 * wall)
    for attempt in range(3):  # a run that ends before the signal is retried sooner
        for name in ("run.traj", "run.h5md", "run.npz"):
            (tmp_path / name).unlink(missing_ok=True)
        proc = _cli("run", "run.toml", cwd=tmp_path)
        # a random moment after the first checkpoint (1.2 ps) and before the end
        for _ in range(600):
            if (tmp_path / "run.npz").exists() or proc.poll() is not None:
                break
            time.sleep(0.05)
        time.sleep(delay / 3 ** attempt)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
        if proc.returncode != 0:
            break
    else:
        pytest.skip("the run finished before the signal three times (a fast machine)")
    assert proc.returncode == (130 if sig == signal.SIGINT else -signal.SIGKILL), err
    if sig == signal.SIGINT:
        assert "avimd run: interrupted" in err and "Traceback" not in err
    if not (tmp_path / "run.npz").exists():
        pytest.skip("killed before the first checkpoint")
    _check_outputs(tmp_path)
    saved = Simulation.from_checkpoint(tmp_path / "run.npz")
    assert 0 < saved.time < whole.time
    proc = _cli("run", "run.toml", "--restart", "run.npz", "--quiet", cwd=tmp_path)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    resumed = Simulation.from_checkpoint(tmp_path / "run.npz")
    assert resumed.time == whole.time
    assert np.array_equal(resumed.state.positions, whole.state.positions)
    assert np.array_equal(resumed.state.velocities, whole.state.velocities)
    n_h5, n_traj, cut = _check_outputs(tmp_path)
    expected = int(round(DURATION_PS / 0.12)) + 1  # frames at 0, 0.12, ... ps
    assert n_h5 == expected and n_traj == expected and not cut
