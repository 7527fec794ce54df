"""Every example runs (at a smaller size) and prints what it promises."""

import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run(name, *args, cwd=None):
    return subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True,
                          text=True, check=True, cwd=cwd).stdout


def value(pattern, text):
    return float(re.search(pattern, text).group(1))


def test_every_example_is_tested():
    here = Path(__file__).read_text()
    assert all(f'"{p.name}"' in here for p in EXAMPLES.glob("*.py"))


def test_quickstart_conserves_momenta():
    out = run("quickstart.py", "--chains", "2", "--ps", "2")
    assert value(r"\|dP\| / \|P0\| = (\S+)", out) < 1e-12
    assert value(r"\|dL\| / \|L0\| = (\S+)", out) < 1e-12


def test_ase_workflow_writes_reads_and_plots(tmp_path):
    out = run("ase_workflow.py", "--steps", "20", "--out", str(tmp_path))
    assert value(r"max \|P - P0\| / \|P0\| = (\S+)", out) < 1e-12
    assert int(re.search(r"(\d+) frames", out).group(1)) == 5
    assert (tmp_path / "md.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "md.log").read_text().count("\n") == 6


def test_flexible_water_on_three_steps():
    out = run("flexible_water.py", "--molecules", "27", "--ps", "0.06", "--cutoff", "4.5")
    assert "'bonds': 241, 'angles': 121, 'nonbonded': 41" in out
    assert value(r"\|P - P0\| = (\S+)", out) < 1e-12
    assert value(r"std (\S+) eV", out) < 1e-3


def test_mts_comparison_prints_cost_against_fluctuation():
    out = run("mts_comparison.py", "--molecules", "27", "--ps", "0.03", "--cutoff", "4.5")
    rows = {line[:30].strip(): line[30:].split() for line in out.splitlines()[2:]}
    assert len(rows) == 6
    assert rows["VV 0.25"][0] == "121/121/121" and rows["RESPA 0.25/0.5/1"][0] == "121/61/31"
    std = {k: float(v[2]) for k, v in rows.items()}
    assert std["VV 0.25"] < std["VV 0.5"]  # smaller steps, smaller fluctuation
    assert all(float(v[3]) < 1e-12 for v in rows.values())  # momentum, every plan


def test_custom_potential_keeps_the_cluster_inside_its_wall():
    out = run("custom_potential.py")
    assert value(r"max distance from the centre: (\S+) Å", out) < 13.0
    assert value(r"\|L - L0\| / \|L0\| = (\S+)", out) < 1e-12


def test_prepare_water_writes_a_relaxed_liquid_the_water_config_can_read(tmp_path):
    import ase.io
    import numpy as np

    from avimd.build import water_box

    # without --out it writes into the current folder (it overwrote the shipped file before)
    out = run("prepare_water.py", "--molecules", "27", "--ps", "0.02", "--cutoff", "4.5",
              cwd=tmp_path)
    out_file = tmp_path / "water_27.traj"
    assert "wrote water_27.traj" in out and out_file.is_file()
    again = subprocess.run([sys.executable, str(EXAMPLES / "prepare_water.py"), "--molecules",
                            "27", "--ps", "0.02", "--cutoff", "4.5"], capture_output=True,
                           text=True, cwd=tmp_path)
    assert again.returncode != 0 and "pass --overwrite" in again.stderr
    atoms = ase.io.read(out_file)
    lattice = water_box(27, density=1.0, seed=0)
    assert len(atoms) == 81 and np.array_equal(atoms.info["bonds"], lattice.info["bonds"])
    assert np.array_equal(atoms.get_initial_charges(), lattice.get_initial_charges())
    assert np.abs(atoms.positions - lattice.positions).max() > 0.01  # relaxed and moved
    assert 100 < atoms.get_temperature() < 900  # thermal velocities came with it


def test_polhodes_stay_on_the_sphere(tmp_path):
    out = run("polhodes.py", "--time", "20", "--out", str(tmp_path / "p.png"))
    casimir = [float(v) for v in re.findall(r"max \|\|M\| - \|M0\|\| / \|M0\| = (\S+);", out)]
    energies = [float(v) for v in re.findall(r"max \|E / E0 - 1\| = (\S+)", out)]
    assert len(casimir) == 2 and max(casimir) < 1e-12
    assert 1e-5 < energies[0] < 1e-2 and energies[1] < 1e-12  # NO_SQUISH bounded, MV exact
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


def test_openmm_forcefield_example_equals_openmm_and_runs():
    import pytest

    pytest.importorskip("openmm", reason="openmm is not installed")
    out = run("openmm_forcefield.py", "--fs", "4")
    assert value(r"relative difference (\S+)\)", out) < 1e-10
    assert "NonbondedForce.reciprocal       4 fs" in out
    assert "'NonbondedForce.direct': 3, 'NonbondedForce.reciprocal': 2" in out


def _pendulum_rows(out):
    rows = {}
    for line in out.splitlines():
        m = re.match(r"(explicit Euler|implicit Euler|variational \(avimd RATTLE\))\s+(\S+)"
                     r"\s+(\S+)\s+(\S+)$", line)
        if m:
            rows[(m.group(1).split()[0], float(m.group(2)))] = (float(m.group(3)),
                                                                 float(m.group(4)))
    periods = [float(p) for p in re.findall(r"\(relative (\S+)\)", out)]
    rods = [float(r) for r in re.findall(r"rod length error (\S+) Å", out)]
    return rows, periods, rods


def test_pendulum_euler_spirals_and_the_variational_orbit_closes(tmp_path):
    out = run("pendulum.py", "--step", "0.1", "--time", "20", "--out", str(tmp_path / "p.png"))
    rows, periods, rods = _pendulum_rows(out)
    assert len(rows) == 9 and len(periods) == len(rods) == 3
    for (scheme, _), (end, worst) in rows.items():
        if scheme == "explicit":
            assert end > 0.3  # energy grows
        elif scheme == "implicit":
            assert end < -0.3  # and decays
        else:
            assert worst < 0.01  # bounded: O(h^2), no drift
    assert all(abs(p) < 5e-3 for p in periods)  # against 4 sqrt(l/g) K(sin^2(theta0/2))
    assert all(r < 1e-11 for r in rods)  # RATTLE holds the rod
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    # second order: half the step, a quarter of the period and energy errors
    finer, fine_periods, _ = _pendulum_rows(run("pendulum.py", "--step", "0.05", "--time", "20",
                                                "--out", str(tmp_path / "q.png")))
    for coarse, fine in zip(periods, fine_periods):
        assert 3.0 < coarse / fine < 5.0, (coarse, fine)
    for key, (_, worst) in rows.items():
        if key[0] == "variational":
            assert 3.0 < worst / finer[key][1] < 5.0, (key, worst, finer[key])


def test_momentum_maps_avi_and_verlet_exact_undrifted_scheme_loses_l(tmp_path):
    out = run("momentum_maps.py", "--time-fs", "600", "--out", str(tmp_path / "m.png"))
    found = {m.group(1): (float(m.group(2)), float(m.group(3)), int(m.group(4))) for m in
             re.finditer(r"^(.+): max \|P - P0\| / sum\|m v\| = (\S+), max \|L - L0\| / "
                         r"sum\|x × m v\| = (\S+), avimd check exit (\d)$", out, re.M)}
    assert set(found) == {"AVI (avimd)", "asynchronous, undrifted forces",
                          "velocity Verlet (avimd, h)"}
    for name in ("AVI (avimd)", "velocity Verlet (avimd, h)"):
        dp, dl, status = found[name]
        assert dp < 1e-13 and dl < 1e-13 and status == 0, (name, found[name])
    dp, dl, status = found["asynchronous, undrifted forces"]
    assert dp < 1e-13  # equal and opposite impulses still
    assert dl > 1e-5 and status == 1  # but not along the separation at the kick: L drifts
    assert (tmp_path / "m.png").read_bytes()[:4] == b"\x89PNG"


def test_thin_shell_steps_per_element_and_what_the_avi_saves(tmp_path):
    out = run("thin_shell.py", "--time-fs", "600", "--out", str(tmp_path / "s.png"))
    m = re.search(r"(\d+) elements \((\d+) subsystems\), element steps (\S+)\.\.(\S+) fs "
                  r"\((\d+) on the smallest\)", out)
    n_el, n_sub, h_min, h_max, n_small = (int(m.group(1)), int(m.group(2)), float(m.group(3)),
                                          float(m.group(4)), int(m.group(5)))
    assert n_el == 230 and n_sub == 2 * n_el + 1  # stretching + bending per element, gravity
    assert h_max / h_min > 4.0 and n_small < 0.25 * n_el  # a few small among many large
    avi = re.search(r"^AVI, per-element steps\s+(.+)$", out, re.M).group(1).split()
    one = re.search(r"^every element on the smallest\s+(.+)$", out, re.M).group(1).split()
    assert int(one[0]) / int(avi[0]) > 2.5  # force evaluations saved
    assert float(avi[2]) < 2e-2 and float(one[2]) < float(avi[2])  # bounded; smaller steps
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"



def test_energy_steps_keeps_momenta_and_prints_what_the_energy_equation_cost(tmp_path):
    out = run("energy_steps.py", "--periods", "4", "--cluster-ps", "1", "--samples", "40",
              "--out", str(tmp_path / "e.png"))
    tables = re.findall(r"^  (fixed-step AVI|energy steps|fixed-step AVI at h/\S+) +(\S+) +(\S+) "
                        r"+(\d+) +\S+$", out, re.M)
    assert len(tables) == 6  # three rows per system
    for system in (tables[:3], tables[3:]):
        fixed, adaptive, equal_cost = (int(row[3]) for row in system)
        assert adaptive > 2 * fixed  # the solver's trials cost evaluations
        assert abs(equal_cost - adaptive) < 0.01 * adaptive  # the equal-cost run is that
    fallbacks = [int(f) for f in re.findall(r"fallbacks (\d+) of \d+ events", out)]
    assert len(fallbacks) == 2
    assert value(r"\|P - P0\| = (\S+) amu Å / ASE time,", out) < 1e-13  # momenta exact
    assert value(r"\|L - L0\| = (\S+) amu", out) < 1e-13
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"


def test_implicit_solvent_runs_gbn2_on_its_own_step():
    import pytest

    pytest.importorskip("openmm", reason="openmm is not installed")
    out = run("implicit_solvent.py", "--fs", "48")
    assert "CustomGBForce                GeneralizedBorn  dt = 2.667 fs" in out
    assert value(r"relative difference (\S+)", out) < 1e-12
    assert "'CustomGBForce': 19" in out and "'HarmonicBondForce': 49" in out
    assert value(r"\|dP\| = ([^,]+),", out) < 1e-11
    assert value(r"\|dL\| = (\S+) ", out) < 1e-9
    assert value(r"std (\S+) eV", out) < 0.05
