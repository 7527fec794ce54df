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


def test_implicit_solvent_benchmark_prints_both_forms_and_their_ratios():
    import pytest

    pytest.importorskip("openmm", reason="openmm is not installed")
    out = run("implicit_solvent.py", "--rounds", "2")
    for form in (r"GBSAOBCForce \(amber99_obc", r"CustomGBForce \(implicit/obc2",
                 r"CustomGBForce \(implicit/gbn2"):
        assert re.search(rf"{form}.*582 atoms, 1 thread, 2 rounds: avimd \S+ ms best.*ratio \d",
                         out), out
    out = run("implicit_solvent.py", "--rounds", "1", "--threads", "2")
    assert re.search(r"GBSAOBCForce.*582 atoms, 2 threads, 1 rounds: avimd \S+ ms best", out), out
    out = run("implicit_solvent.py", "--mts", "--duration", "0.048", "--only", "VV 1",
              "AVI 1/2.4")
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^. (VV 1|AVI 1/2\.4) +\w+ +(\S+)",
                                                        out, re.M)}
    assert rows == {"VV 1": "49/49/49/49/49/49", "AVI 1/2.4": "49/49/49/49/49/21"}, out


def test_gpu_benchmark_runs_both_parts_on_the_device():
    """benchmarks/gpu.py at its tiny size: on Numba's CUDA simulator where there is no GPU (the
    environment of tests/conftest.py), the same energies as the CPU."""
    out = run("gpu.py", "--quick")
    assert re.search(r"in\.lj 108 atoms, 5 steps on the device: .* atom-steps/s", out), out
    diff = float(re.search(r"relative difference (\S+)", out).group(1))
    assert diff < 1e-12, out
    assert "VV 0.25:" in out and "AVI mol .15/.3/.3/(6/7)/2.4:" in out, out


def test_villin_mts_lead_at_equal_fluctuation_against_numpy(monkeypatch):
    """villin_mts.py --auto's lead line: the cheapest nested plan's cost scaled to the
    automatic plan's std E (cost ~ std E^-1/2), over the automatic plan's, and its range over
    one standard error of either std E; computed here by brute force."""
    import itertools

    import numpy as np
    import pytest

    pytest.importorskip("openmm", reason="openmm is not installed")
    for key in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS"):  # the script sets them at import
        monkeypatch.setenv(key, os.environ.get(key, "1"))
    monkeypatch.setattr(sys, "argv", ["villin_mts.py"])
    text = (BENCHMARKS / "villin_mts.py").read_text().split('if __name__ == "__main__":')[0]
    script = {"__name__": "villin_mts"}
    exec(compile(text, "villin_mts.py", "exec"), script)
    rows = [{"plan": "RESPA a", "model_s": 15.0, "energy_std": 4.6e-2, "energy_std_error": 1e-3,
             "dt_fs": {"fast": 1.25, "slow": 2.5}},  # nested and non-nested by their steps
            {"plan": "RESPA b", "model_s": 13.5, "energy_std": 5.2e-2, "energy_std_error": 2e-3,
             "dt_fs": {"fast": 1.0, "slow": 3.0}},
            {"plan": "auto", "model_s": 15.2, "energy_std": 4.1e-2, "energy_std_error": 1.5e-3,
             "dt_fs": {"fast": 0.9, "slow": 2.5}}]
    out = script["nested_front_leads"](rows, "model_s")
    scaled = {r["plan"]: r["model_s"] * np.sqrt(r["energy_std"] / 4.1e-2) for r in rows[:2]}
    rival = min(scaled, key=scaled.get)
    assert rival == "RESPA b"  # (13.5 * sqrt(52/41) = 15.20 against 15.89)
    ratio = scaled[rival] / 15.2
    span = [13.5 * np.sqrt((5.2e-2 + dn) / (4.1e-2 + da)) / 15.2
            for dn, da in itertools.product((-2e-3, 0, 2e-3), (-1.5e-3, 0, 1.5e-3))]
    line = [s for s in out.splitlines() if s.strip().startswith("auto:")][0]
    assert f"({rival}, 5.200e-02 +- 2.0e-03, scaled) costs {ratio:.2f}x its model_s" in line, out
    assert f"({min(span):.2f}-{max(span):.2f}x over" in line, out
    expo = np.log(13.5 / 15.0) / np.log(5.2 / 4.6)
    assert f"RESPA a to RESPA b): {expo:.2f} (-0.5 used)" in out, out
    assert "interpolated" not in out  # 4.1e-2 is steadier than both: no bracket
    rows[2].update(energy_std=4.9e-2)  # between them: the front interpolated in log-log
    out = script["nested_front_leads"](rows, "model_s")
    w = np.log(4.9 / 4.6) / np.log(5.2 / 4.6)
    front = np.exp((1 - w) * np.log(15.0) + w * np.log(13.5))
    assert (f"between RESPA a and RESPA b, interpolated (log cost against log std E) to its "
            f"std E: {front / 15.2:.2f}x") in out, out
