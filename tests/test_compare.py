"""The MTS comparison suite: plans, table, plots, and Dask-distributed scans."""

import re

import numpy as np
import pytest
from ase import units

from avimd.cli import main
from avimd.compare import analyse, compare, format_rows, plan_kind, scan_plans, start_configs
from avimd.config import Config, ConfigError

from conftest import WATER_8_TOML

CONFIG = WATER_8_TOML + """
[compare]
duration_ps = 0.03
sample_fs = 3.0
plans = [
  { name = "VV 0.25", dt_fs = { bonds = 0.25, angles = 0.25, nonbonded = 0.25 } },
  { name = "VV 0.5", dt_fs = { bonds = 0.5, angles = 0.5, nonbonded = 0.5 } },
  { name = "RESPA 0.25/0.5/1", dt_fs = { bonds = 0.25, angles = 0.5, nonbonded = 1.0 } },
  { name = "AVI 2:3", dt_fs = { bonds = 0.25, angles = 0.375, nonbonded = 1.5 } },
]

[compare.scan]
subsystem = "nonbonded"
dt_fs = [0.5, 0.75, 1.0]
fast_period_fs = 9.0
"""


@pytest.fixture(scope="module")
def rows():
    return compare(Config.from_string(CONFIG))


def test_plans_count_force_evaluations_and_keep_momentum(rows):
    by = {r["plan"]: r for r in rows}
    assert list(by) == ["VV 0.25", "VV 0.5", "RESPA 0.25/0.5/1", "AVI 2:3"]
    assert by["VV 0.25"]["force_evaluations"] == {"bonds": 121, "angles": 121, "nonbonded": 121}
    assert by["RESPA 0.25/0.5/1"]["force_evaluations"] == {"bonds": 121, "angles": 61,
                                                           "nonbonded": 31}
    assert by["AVI 2:3"]["force_evaluations"] == {"bonds": 121, "angles": 81, "nonbonded": 21}
    assert all(r["momentum_error"] < 1e-12 for r in rows)
    # halving every step shrinks the fluctuation (second order: about 4x)
    assert by["VV 0.25"]["energy_std"] < 0.5 * by["VV 0.5"]["energy_std"]
    table = format_rows(rows)
    assert "evaluations (bonds/angles/nonbonded)" in table and len(table.splitlines()) >= 1 + 4 + 3
    assert "P: Pareto-optimal" in table and "x nest:" in table
    # the momentum changes are printed per ps (the rows hold ASE units), as the note says
    assert "|dP| |dL|: change of the total linear momentum [amu Å/ps] and angular momentum " \
           "[amu Å²/ps]" in table
    respa = next(line for line in table.splitlines()
                 if line.split()[1:3] == ["RESPA", "0.25/0.5/1"]).split()
    ps = 1000.0 * units.fs
    assert respa[-2:] == [f"{by['RESPA 0.25/0.5/1']['momentum_error'] * ps:.1e}", "n/c"]


def test_long_subsystem_names_head_the_evaluations_column_by_number(rows):
    # an imported force field's parts (HarmonicBondForce, NonbondedForce.direct...) made the
    # column's head alone 150 characters wide: numbered, and named in a note
    long = {"bonds": "HarmonicBondForce", "angles": "HarmonicAngleForce",
            "nonbonded": "NonbondedForce.direct"}
    renamed = [dict(r, force_evaluations={long[n]: c for n, c in r["force_evaluations"].items()})
               for r in rows]
    lines = format_rows(renamed).splitlines()
    assert "evaluations (1/2/3)" in lines[0] and "HarmonicBondForce" not in lines[0]
    assert "evaluations: subsystems 1 HarmonicBondForce, 2 HarmonicAngleForce, " \
           "3 NonbondedForce.direct" in lines
    row = next(line for line in lines if line.split()[1:3] == ["RESPA", "0.25/0.5/1"])
    assert "121/61/31" in row
    assert len(lines[0]) <= len(format_rows(rows).splitlines()[0])  # no wider than short names


def test_a_plan_that_blows_up_is_a_failed_row_and_the_others_run_on(tmp_path, capsys):
    # one unstable plan (the O-H stretch, T = 9 fs, at a 6 fs step) ended the whole
    # comparison with "simulation failed": it is a row saying why, left out of the analysis,
    # the table, the fronts and the plots, and the plans after it still run
    from avimd.compare import combine_starts, failed, plot_rows, plot_scan
    from avimd.plan_search import format_fronts, leads

    unstable = {"name": "VV 6", "dt_fs": {"bonds": 6.0, "angles": 6.0, "nonbonded": 6.0}}
    plans = [unstable] + Config.from_string(CONFIG).data["compare"]["plans"][2:]
    rows = compare(CONFIG, plans)
    assert [r["plan"] for r in rows] == ["VV 6", "RESPA 0.25/0.5/1", "AVI 2:3"]
    assert failed(rows[0]) and not any(failed(r) for r in rows[1:])
    assert rows[0]["failed"].startswith("run blown up") or "non-finite" in rows[0]["failed"]
    assert rows[0]["dt_fs"] == unstable["dt_fs"]
    table = format_rows(rows)
    assert re.search(r"^x VV 6 +failed: ", table, re.M) and "x: the plan's run failed" in table
    assert [i["kind"] for i in analyse([r for r in rows if not failed(r)])] == ["nested", "AVI"]
    assert "VV 6" not in format_fronts(rows) and [r["plan"] for r, _, _ in leads(rows)] == \
        ["AVI 2:3"]
    plot_rows(rows, tmp_path / "c.png")
    plot_scan(rows, {"subsystem": "nonbonded", "fast_period_fs": 9.0}, tmp_path / "s.png")
    assert (tmp_path / "c.png").stat().st_size > 0 and (tmp_path / "s.png").stat().st_size > 0
    # a plan that fails from one start fails, naming the start
    merged = combine_starts([rows[1], dict(rows[0], plan="RESPA 0.25/0.5/1")])
    assert failed(merged[0]) and merged[0]["failed"].startswith("start 2 of 2: ")
    # the command prints the table and says which plan failed, and exits 0
    path = tmp_path / "c.toml"
    path.write_text(CONFIG.replace('  { name = "VV 0.5"', '  { name = "VV 6", dt_fs = { bonds '
                                   '= 6.0, angles = 6.0, nonbonded = 6.0 } },\n  { name = '
                                   '"VV 0.5"'))
    assert main(["compare", str(path), "--plans", "VV 6", "VV 0.5"]) == 0
    out = capsys.readouterr()
    assert "plan 1/2 'VV 6': failed (" in out.err and re.search(r"^x VV 6 +failed", out.out,
                                                                 re.M)


def test_scan_on_a_two_worker_dask_cluster_matches_the_serial_run():
    plans, scan = scan_plans(Config.from_string(CONFIG))
    assert [p["dt_fs"]["nonbonded"] for p in plans] == [0.5, 0.75, 1.0]
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        distributed = compare(CONFIG, plans, scheduler=client)
    serial = compare(CONFIG, plans)
    for a, b in zip(distributed, serial):  # same bits, wherever a plan ran
        assert a["plan"] == b["plan"] and a["energy_std"] == b["energy_std"]
        assert a["drift_per_ns"] == b["drift_per_ns"]


def test_compare_cli_table_plot_and_errors(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text(CONFIG)
    assert main(["compare", str(path), "--plot", str(tmp_path / "c.png")]) == 0
    assert "AVI 2:3" in capsys.readouterr().out
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["compare", str(path), "--scan", "--plot", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad.toml"
    bad.write_text(CONFIG.replace("angles = 0.375", "torsions = 0.375"))
    assert main(["compare", str(bad)]) == 2
    assert "names unknown subsystems ['torsions']" in capsys.readouterr().err
    # a plot that cannot be written is refused before any plan runs (not after all of them)
    assert main(["compare", str(path), "--plot", str(tmp_path / "c.txt")]) == 2
    out = capsys.readouterr()
    assert "name the image with a suffix matplotlib writes" in out.err and "plan" not in out.out
    with pytest.raises(ConfigError, match="no plans"):
        compare(CONFIG.split("[compare]")[0])


def test_the_water_example_config_runs_briefly(tmp_path, monkeypatch):
    from pathlib import Path

    monkeypatch.chdir(tmp_path)  # the structure file is found next to the config, not in cwd
    cfg = Config.from_file(Path(__file__).resolve().parent.parent / "examples" /
                           "water_compare.toml")
    rows = compare(cfg, cfg.data["compare"]["plans"][:2], duration_ps=0.012)  # 6 samples
    assert [r["plan"] for r in rows] == ["VV 0.25", "VV 0.5"]
    assert rows[0]["force_evaluations"]["nonbonded"] == 49
    # the best AVI plan of the table, at its own 12 fs sync points
    best = [p for p in cfg.data["compare"]["plans"] if p["name"] == "AVI mol .15/.3/.3/(6/7)/2.4"]
    row, = compare(cfg, best, duration_ps=0.024)
    assert row["force_evaluations"] == {"bonds": 161, "angles": 81, "near": 81, "mid": 29,
                                        "far": 11}
    assert row["sample_fs"] == 12.0 and row["sync_samples"]


def test_a_plan_can_split_the_nonbonded_terms_near_and_far():
    plans = [{"name": "VV", "dt_fs": {"bonds": 0.25, "angles": 0.25, "nonbonded": 0.25}},
             {"name": "VV split", "split": [1.8, 2.6],
              "dt_fs": {"bonds": 0.25, "angles": 0.25, "near": 0.25, "far": 0.25}},
             {"name": "near/far", "split": [1.8, 2.6],
              "dt_fs": {"bonds": 0.25, "angles": 0.25, "near": 0.5, "far": 1.5}}]
    rows = compare(Config.from_string(CONFIG), plans, duration_ps=0.012)
    vv, vv_split, mts = rows
    assert mts["force_evaluations"] == {"bonds": 49, "angles": 49, "near": 25, "far": 9}
    # near + far on one step is the unsplit potential: the same energies to round-off
    assert abs(vv_split["energy_std"] - vv["energy_std"]) < 1e-9 * vv["energy_std"]
    assert mts["momentum_error"] < 1e-12
    table = format_rows(rows)
    assert "bonds/angles/nonbonded/near/far" in table
    # the water box is periodic: |dL| is marked, not printed as an error
    assert all(r["not_conserved"] == {"angular_momentum": "not conserved under periodic "
                                      "boundaries"} for r in rows)
    assert table.splitlines()[1].split()[-1] == "n/c"
    assert table.splitlines()[-1] == ("n/c: angular momentum not conserved under periodic "
                                      "boundaries")


def test_near_skin_applies_to_split_plans_only():
    # [water] near_skin serves the split plans; the unsplit plan runs as before
    text = CONFIG.replace("cutoff = 3.0", "cutoff = 3.0\nnear_skin = 0.3")
    plans = [{"name": "VV", "dt_fs": {"bonds": 0.25, "angles": 0.25, "nonbonded": 0.25}},
             {"name": "split", "split": [1.8, 2.6], "near_skin": 0.2,
              "dt_fs": {"bonds": 0.25, "angles": 0.25, "near": 0.5, "far": 1.5}}]
    rows = compare(Config.from_string(text), plans, duration_ps=0.006)
    assert rows[1]["force_evaluations"]["far"] == 5
    with pytest.raises(ConfigError, match="plan 'bad' gives near_skin without a split"):
        compare(Config.from_string(CONFIG), [{"name": "bad", "near_skin": 0.2, "dt_fs": {
            "bonds": 0.25, "angles": 0.25, "nonbonded": 0.25}}], duration_ps=0.003)


def test_the_melt_example_config_runs_briefly():
    from pathlib import Path

    cfg = Config.from_file(Path(__file__).resolve().parent.parent / "examples" /
                           "melt_compare.toml")
    cfg.data["system"]["options"].update(n_chains=24, n_beads=16)  # 384 beads
    plans = [p for p in cfg.data["compare"]["plans"] if p["name"] in ("VV 0.02",
                                                                       "RESPA 0.02/0.08")]
    rows = compare(cfg, plans, duration_ps=0.0048)
    assert [r["force_evaluations"] for r in rows] == [{"bonds": 241, "lj": 241},
                                                      {"bonds": 241, "lj": 61}]
    assert all(r["momentum_error"] < 1e-11 for r in rows)
    assert 0 < rows[0]["energy_std"] < rows[1]["energy_std"]


def test_a_plan_can_split_by_molecule_in_three_parts():
    plans = [{"name": "VV", "dt_fs": {"bonds": 0.25, "angles": 0.25, "nonbonded": 0.25}},
             {"name": "VV split", "split": [1.8, 2.2, 2.4, 2.9], "split_by": "molecule",
              "dt_fs": {"bonds": 0.25, "angles": 0.25, "near": 0.25, "mid": 0.25,
                        "far": 0.25}},
             {"name": "AVI", "split": [1.8, 2.2, 2.4, 2.9], "split_by": "molecule",
              "dt_fs": {"bonds": 0.25, "angles": 0.25, "near": 0.5, "mid": 0.75, "far": 1.5}}]
    rows = compare(Config.from_string(CONFIG), plans, duration_ps=0.012)
    vv, vv_split, avi = rows
    assert avi["force_evaluations"] == {"bonds": 49, "angles": 49, "near": 25, "mid": 17,
                                        "far": 9}
    assert abs(vv_split["energy_std"] - vv["energy_std"]) < 1e-9 * vv["energy_std"]
    assert avi["momentum_error"] < 1e-12
    assert "bonds/angles/nonbonded/near/mid/far" in format_rows(rows)
    for plan, msg in (({"split_by": "molecule"}, "gives split_by without a split"),
                      ({"split": [1.8, 2.6], "split_by": "oxygen"},
                       'water.split_by = .oxygen.: expected "atom" or "molecule"')):
        steps = {"bonds": 0.25, "angles": 0.25, "nonbonded": 0.25} if "split" not in plan \
            else {"bonds": 0.25, "angles": 0.25, "near": 0.25, "far": 0.25}
        with pytest.raises(ConfigError, match=msg):
            compare(Config.from_string(CONFIG), [{"name": "bad", **plan, "dt_fs": steps}],
                    duration_ps=0.003)


def test_samples_off_the_sync_points_are_flagged_and_a_plan_can_set_its_own_interval():
    steps = {"bonds": 0.25, "angles": 0.25, "nonbonded": 1.75}
    plans = [{"name": "off", "dt_fs": steps},  # 1.75 fs does not divide the 3 fs samples
             {"name": "own", "sample_fs": 3.5, "dt_fs": steps}]
    off, own = compare(Config.from_string(CONFIG), plans, duration_ps=0.021)  # 7 or 6 samples
    assert (off["sample_fs"], off["sync_samples"]) == (3.0, False)
    assert (own["sample_fs"], own["sync_samples"]) == (3.5, True)
    # the same trajectory either way: sampling never changes the state
    assert off["force_evaluations"] == own["force_evaluations"] == {
        "bonds": 85, "angles": 85, "nonbonded": 13}
    table = format_rows([off, own]).splitlines()
    assert table[1].split()[-9] == "3*" and table[2].split()[-9] == "3.5"
    assert table[-1].startswith("*: samples between sync points")
    # each fluctuation and drift with its standard error, printed beside it
    for row, line in ((off, table[1]), (own, table[2])):
        assert 0 < row["energy_std_error"] < row["energy_std"]
        assert 0 < row["drift_error_per_ns"] < np.inf
        assert line.split()[-6] == f"{row['energy_std_error']:.1e}"
        assert line.split()[-3] == f"{row['drift_error_per_ns']:.1e}"
    assert any(line.startswith("+-: standard errors") for line in table)
    with pytest.raises(ConfigError, match="plan 'bad': sample_fs = -1.0 must be a positive"):
        compare(Config.from_string(CONFIG), [{"name": "bad", "sample_fs": -1.0, "dt_fs": steps}],
                duration_ps=0.003)


def test_without_a_sample_interval_each_plan_samples_at_its_own_sync_points():
    """The landed default, every 10 fs for every plan, put VV 4 fs and an AVI 3/7 plan
    between their sync points: every row marked, no comparison in the table at all."""
    from avimd.compare import default_sample_fs

    # the first multiple of the plan's sync interval from 10 fs on; 10 fs, marked, when the
    # steps do not sync within 24 fs
    assert default_sample_fs([4.0]) == 12.0 and default_sample_fs([0.25, 0.375, 1.5]) == 10.5
    assert default_sample_fs([3.0, 7.0]) == 21.0 and default_sample_fs([0.25]) == 10.0
    assert default_sample_fs([1.0, 2 ** 0.5]) == 10.0
    text = CONFIG.replace("sample_fs = 3.0\n", "")
    plans = [{"name": "VV 0.4", "dt_fs": {"bonds": 0.4, "angles": 0.4, "nonbonded": 0.4}},
             {"name": "AVI 2:3", "dt_fs": {"bonds": 0.25, "angles": 0.375, "nonbonded": 1.5}},
             {"name": "AVI pi", "dt_fs": {"bonds": 0.25, "angles": 0.25,
                                          "nonbonded": 0.25 * np.pi}}]
    vv, avi, irrational = compare(Config.from_string(text), plans, duration_ps=0.021)
    assert (vv["sample_fs"], vv["sync_samples"]) == (10.0, True)
    assert (avi["sample_fs"], avi["sync_samples"]) == (10.5, True)
    assert (irrational["sample_fs"], irrational["sync_samples"]) == (10.0, False)
    assert vv["force_evaluations"]["bonds"] == 51  # 2 samples of 10 fs: t = 0 and 50 steps
    info = analyse([vv, avi, irrational])
    assert info[1]["vs_vv"] is not None and info[2]["vs_vv"] is None  # compared where synced


def test_a_scan_can_set_its_own_sample_interval():
    plans, _ = scan_plans(Config.from_string(CONFIG))
    assert all("sample_fs" not in p for p in plans)  # [compare] sample_fs serves them
    text = CONFIG.replace("fast_period_fs = 9.0", "fast_period_fs = 9.0\nsample_fs = 1.5")
    plans, _ = scan_plans(Config.from_string(text))
    assert [p["sample_fs"] for p in plans] == [1.5, 1.5, 1.5]



# ------------------------------------------------- plans that are not what their row says
@pytest.mark.parametrize("plan, message", [
    ('{ name = "VV 0.04", dt_fs = { bonds = 0.04, angles = 0.04 } }',
     r"plan 'VV 0.04' gives no step for nonbonded; a plan must give every subsystem's step"),
    ('{ name = "typo", dtfs = { bonds = 0.25 } }', r"plan #3 'typo' has unknown key 'dtfs'"),
    ('{ name = "VV 0.25", dt_fs = { bonds = 0.25, angles = 0.25, nonbonded = 0.25 } }',
     r"plan #3 'VV 0.25': the name is used by another plan"),
    ('{ dt_fs = { bonds = 0.25, angles = 0.25, nonbonded = 0.25 } }',
     r"plan #3 needs a name"),
    ('{ name = "neg", dt_fs = { bonds = -0.25, angles = 0.25, nonbonded = 0.25 } }',
     r"plan #3 'neg': dt_fs.bonds = -0.25 must be a number > 0"),
    ('{ name = "odd", dt_fs = { bonds = 0.25, angles = 0.25, nonbonded = 0.25, lj = 1.0 } }',
     r"plan 'odd' names unknown subsystems \['lj'\]"),
])
def test_plans_are_refused_naming_the_plan(plan, message):
    text = CONFIG.replace('  { name = "AVI 2:3"', f"  {plan},\n  {{ name = \"AVI 2:3\"")
    with pytest.raises(ConfigError, match=message):
        compare(Config.from_string(text))


def _row(name, steps, wall, std, sync=True):
    return {"plan": name, "dt_fs": steps, "wall_s": wall, "energy_std": std,
            "sync_samples": sync}


def test_analysis_relative_costs_frontier_and_pareto():
    rows = [_row("VV", {"a": 0.25, "b": 0.25}, 10.0, 1.0),
            _row("nested fast", {"a": 0.25, "b": 0.5}, 6.0, 2.0),
            _row("nested slow", {"a": 0.25, "b": 1.0}, 4.0, 5.0),
            _row("AVI", {"a": 0.25, "b": 0.6}, 5.0, 1.8),
            _row("AVI bad", {"a": 0.3, "b": 0.7}, 7.0, 3.0),
            _row("unsynced", {"a": 0.25, "b": 0.25 * 2 ** 0.5}, 1.0, 0.1, sync=False)]
    assert [plan_kind(r) for r in rows] == ["VV", "nested", "nested", "AVI", "AVI", "AVI"]
    info = {r["plan"]: i for r, i in zip(rows, analyse(rows))}
    assert info["VV"]["vs_vv"] == 1.0 and info["AVI"]["vs_vv"] == 0.5
    # the cheapest nested or VV plan at least as steady as the AVI (1.8): VV itself (10 s)
    assert info["AVI"]["vs_nested"] == pytest.approx(0.5)
    assert info["AVI bad"]["vs_nested"] == pytest.approx(7.0 / 6.0)
    assert info["VV"]["vs_nested"] is None  # nothing else is as steady
    pareto = [n for n, i in info.items() if i["pareto"]]
    assert pareto == ["VV", "AVI", "nested slow"] or set(pareto) == {"VV", "AVI", "nested slow"}
    assert info["unsynced"]["vs_vv"] is None and not info["unsynced"]["pareto"]


def test_cli_compare_takes_plans_duration_and_repeat(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text(CONFIG)
    assert main(["compare", str(path), "--plans", "VV 0.5", "AVI 2:3", "--duration", "0.012",
                 "--repeat", "3"]) == 0
    captured = capsys.readouterr()
    out = captured.out.splitlines()
    assert [line.split()[1] for line in out[1:3]] == ["VV", "AVI"]
    assert "plan 1/2 'VV 0.5'" in captured.err and "plan 2/2 'AVI 2:3'" in captured.err
    row = out[2].split()
    assert "-" in row[row.index("AVI") + 5]  # the wall time's spread over the three runs
    assert " 5 " in out[2]  # 0.012 ps sampled every 3 fs: 5 samples
    assert main(["compare", str(path), "--plans", "nope"]) == 2
    assert "no plan named 'nope'" in capsys.readouterr().err


def test_starts_run_each_plan_from_independent_starts_and_combine_them():
    seeds = [1, 2, 5]
    rows = compare(CONFIG, only=["VV 0.5", "AVI 2:3"], duration_ps=0.03, starts=seeds)
    assert [r["plan"] for r in rows] == ["VV 0.5", "AVI 2:3"]
    for row in rows:
        alone = []  # each start run by itself: the config with that velocity seed
        for seed in seeds:
            cfg = Config.from_string(CONFIG)
            cfg.data["velocities"]["seed"] = seed
            alone += compare(cfg, only=[row["plan"]], duration_ps=0.03)
        drifts = np.array([r["drift_per_ns"] for r in alone])
        stds = np.array([r["energy_std"] for r in alone])
        assert row["n_starts"] == 3 and row["drift_per_start"] == list(drifts)
        assert len(set(drifts)) == 3  # the starts differ
        assert row["drift_per_ns"] == pytest.approx(drifts.mean(), rel=1e-12)
        assert row["drift_error_per_ns"] == pytest.approx(drifts.std(ddof=1) / np.sqrt(3))
        assert row["energy_std"] == pytest.approx(stds.mean(), rel=1e-12)
        assert row["energy_std_error"] == pytest.approx(stds.std(ddof=1) / np.sqrt(3))
        assert row["force_evaluations"] == alone[0]["force_evaluations"]
    table = format_rows(rows)
    assert "over each plan's independent starts (3)" in table
    lo, hi = rows[0]["wall_spread_s"]
    assert lo <= rows[0]["wall_s"] <= hi and f"{lo:.2f}-{hi:.2f}" in table.splitlines()[1]
    assert "spread s: the fastest and slowest wall time" in table
    assert "(--starts N)" in format_rows(alone) and "spread s:" not in format_rows(alone)


def test_starts_draw_at_the_config_s_or_the_structure_s_temperature():
    from pathlib import Path

    cfg = Config.from_string(CONFIG)
    datas = start_configs(cfg, [3, 4])
    assert [d["velocities"] for d in datas] == [{"temperature_K": 200.0, "seed": 3},
                                                {"temperature_K": 200.0, "seed": 4}]
    assert cfg.data["velocities"]["seed"] == 1  # the config itself is left alone
    traj = Path(__file__).resolve().parent.parent / "examples" / "water_512.traj"
    from ase.io import read

    own = Config.from_string(f"[system]\nstructure = '{traj}'\n[water]\ncutoff = 9.0\n")
    datas = start_configs(own, [1])
    assert datas[0]["velocities"]["temperature_K"] == pytest.approx(read(traj).get_temperature())
    at_rest = Config.from_string(CONFIG.replace("[velocities]\ntemperature_K = 200.0\nseed = 1\n",
                                                ""))
    assert "velocities" not in at_rest.data
    with pytest.raises(ConfigError, match="structure is at rest; give \\[velocities\\] "
                                          "temperature_K"):
        start_configs(at_rest, [1, 2])
    for bad, message in (([1, 1], "a seed twice"), ([1.5], "integer seeds"),
                         ([], "integer seeds"), ([True], "integer seeds")):
        with pytest.raises(ConfigError, match=message):
            start_configs(cfg, bad)


def test_cli_compare_starts(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text(CONFIG)
    assert main(["compare", str(path), "--plans", "VV 0.5", "--duration", "0.012",
                 "--starts", "2"]) == 0
    captured = capsys.readouterr()
    assert "plan 1/2 'VV 0.5'" in captured.err and "plan 2/2 'VV 0.5'" in captured.err
    assert "independent starts (2)" in captured.out
    with pytest.raises(SystemExit):
        main(["compare", str(path), "--starts", "0"])
    assert "must be at least 1" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"  # the seeds count from the config's: a bad one is named
    assert "temperature_K = 200.0\nseed = 1\n" in CONFIG
    bad.write_text(CONFIG.replace("temperature_K = 200.0\nseed = 1\n",
                                  'temperature_K = 200.0\nseed = "one"\n'))
    assert main(["compare", str(bad), "--plans", "VV 0.5", "--duration", "0.012",
                 "--starts", "2"]) == 2
    assert "velocities.seed = 'one'" in capsys.readouterr().err


def test_shipped_compare_config_says_which_command_runs_it(capsys):
    from pathlib import Path

    config = Path(__file__).resolve().parent.parent / "examples" / "water_compare.toml"
    assert main(["run", str(config), "--quiet"]) == 2
    assert "it is for avimd compare" in capsys.readouterr().err
