"""The benchmark scripts run at a small size, and what they check of the engine holds (their
timings are not asserted: speed targets live in the scripts' output, see benchmarks/README.md)."""

import os
import re
import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def run(name, *args):
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    return subprocess.run([sys.executable, str(BENCHMARKS / name), *args], capture_output=True,
                          text=True, check=True, env=env).stdout


def test_event_benchmark_counts_one_event_per_tick():
    out = run("events.py", "--bonds", "300", "--duration-fs", "40", "--repeats", "2")
    assert "equal: True" in out, out
    assert len(re.findall(r"events/s", out)) == 3


def test_split_benchmark_shares_and_second_subsystem_agree_with_one():
    out = run("split_lj.py", "--cells", "4", "--steps", "20", "--repeats", "1")
    assert "second vs one identical: True" in out, out
    rel = float(re.search(r"\(relative (\S+)\)", out).group(1))
    dx = float(re.search(r"max \|dx\| (\S+) sigma", out).group(1))
    assert rel < 1e-12 and dx < 1e-10, out


def test_dispatch_breakdown_times_the_loop_s_own_work():
    # the stripped copy with the direct bond call must do exactly what the loop does
    out = run("dispatch.py", "--sizes", "100", "2100", "--events", "20000")
    assert out.count("the loop ends where the direct-call copy does: True") == 2, out


def test_langevin_benchmark_prints_its_cost_and_baoab_tables():
    out = run("langevin.py", "--part", "cost", "--particles", "500", "--events", "5",
              "--repeats", "1")
    assert "avimd Langevin event" in out and "ASE Langevin.step - forces" in out, out
    out = run("langevin.py", "--part", "baoab", "--samples", "20")
    rows = re.findall(r"^\s+(\d\.\d\d)\s+(\S+) \+- \S+\s+(\S+) \+- ", out, re.M)
    assert [r[0] for r in rows] == ["0.50", "1.00", "1.50"], out
    for _, baoab, at_kicks in rows:  # 20 samples: loose, but the kick-time bias is large
        assert abs(float(baoab) - 1.0) < 0.1 and float(at_kicks) > 1.5, out


def test_force_field_benchmark_prints_its_ratio_and_split():
    import pytest

    pytest.importorskip("openmm", reason="openmm is not installed")
    out = run("openmm_villin.py", "--steps", "2", "--repeats", "1")
    assert re.search(r"ratio avimd / OpenMM CPU over 1 runs: \d", out), out
    assert re.search(r"bonded \S+, direct \S+, reciprocal \S+", out), out


def test_gpu_benchmark_runs_both_parts_on_the_device():
    """benchmarks/gpu.py at its tiny size: on Numba's CUDA simulator where there is no GPU (the
    environment of tests/conftest.py), the same energies as the CPU."""
    out = run("gpu.py", "--quick")
    assert re.search(r"in\.lj 108 atoms, 5 steps on the device: .* atom-steps/s", out), out
    diff = float(re.search(r"relative difference (\S+)", out).group(1))
    assert diff < 1e-12, out
    assert "VV 0.25:" in out and "AVI mol .15/.3/.3/(6/7)/2.4:" in out, out
