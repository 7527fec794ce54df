"""The plan search's pieces (avimd.plan_search) against brute-force references."""

import itertools
import math

import numpy as np
import pytest

from avimd.cli import main
from avimd.compare import combine_starts, plan_kind
from avimd.config import Config, ConfigError
from avimd.diagnostics import energy_statistics
from avimd.plan_search import (frontier, ladder_plans, leads, model_cost, resonant,
                               search_plans, sync_interval, to_confirm)

from conftest import WATER_8_TOML


def test_resonant_near_half_third_and_quarter_of_the_period_only():
    period = 9.0
    for n in (2, 3, 4):
        assert resonant(period / n * 1.03, period)
        assert resonant(period / n * 0.97, period)
    assert not resonant(2.0, period)  # 11% below T/4
    assert not resonant(1.5, period)  # T/6: not among the orders asked for
    assert resonant(1.5, period, orders=(6,))


def _brute_sync(steps, max_fs):
    h = max(steps)
    for m in range(1, 100000):
        t = m * h
        if t > max_fs * (1 + 1e-12):
            return None
        if all(abs(t / s - round(t / s)) < 1e-9 for s in steps):
            return t
    return None


@pytest.mark.parametrize("steps", [(0.125, 0.25, 0.8), (0.25, 0.6), (0.25, 6 / 7), (0.25, 2.4),
                                   (0.125, 0.25, 0.6, 1.6), (0.3, 0.7), (1.0,), (0.25, 0.77)])
def test_sync_interval_is_the_smallest_common_multiple(steps):
    expect = _brute_sync(steps, 24.0)
    got = sync_interval(steps, 24.0)
    assert (got is None) == (expect is None)
    if expect is not None:
        assert got == pytest.approx(expect, rel=1e-12)


def test_ladder_plans_cover_the_grid_in_both_families():
    names = ["bonds", "angles", "near", "mid", "far"]
    fast = {"bonds": 0.125, "angles": 0.25, "near": 0.25}
    grid = [[0.5, 0.6, 0.75, 1.0], [1.5, 2.0, 2.25, 3.0, 4.0]]
    plans, left_out = ladder_plans(names, fast, grid, 9.0, extra={"split": [1, 2, 3, 4]})
    seen = {p["name"] for p in plans} | set(left_out)
    for mid, far in itertools.product(*grid):
        dt = {**fast, "mid": mid, "far": far}
        kind = plan_kind({"dt_fs": dt})
        ratios = [mid / 0.25, far / mid]
        whole = all(abs(r - round(r)) < 1e-9 and round(r) in (2, 3, 4) for r in ratios)
        label = ("RESPA " if kind == "nested" else "AVI ") + "/".join(
            f"{h:.4g}" for h in dt.values())
        if kind == "nested" and not whole:
            assert label not in seen  # nested, but a ratio outside 2-4: not a candidate
            continue
        assert label in seen
        is_resonant = any(abs(h / (9.0 / n) - 1) < 0.06 for h in (mid, far) for n in (2, 3, 4))
        rare = _brute_sync(list(dt.values()), 24.0) is None
        assert (label in left_out) == (is_resonant or rare)
    for p in plans:
        assert p["split"] == [1, 2, 3, 4]
        assert p["name"].startswith("RESPA" if plan_kind(p) == "nested" else "AVI")
        assert p["sample_fs"] >= 2.0
        for h in p["dt_fs"].values():  # every step divides the sample interval
            assert abs(p["sample_fs"] / h - round(p["sample_fs"] / h)) < 1e-9
    assert any(plan_kind(p) == "nested" for p in plans)
    assert any(plan_kind(p) == "AVI" for p in plans)
    assert "RESPA 0.125/0.25/0.25/0.75/2.25" in left_out  # T/4 of 9 fs


def _row(name, dt, wall, std, drift=0.0, err=0.01, sync=True):
    return {"plan": name, "dt_fs": dt, "wall_s": wall, "energy_std": std,
            "drift_per_ns": drift, "drift_error_per_ns": err, "sync_samples": sync}


NESTED = {"a": 0.25, "b": 0.5}
AVI = {"a": 0.25, "b": 0.6}


def test_frontier_is_the_pareto_front_of_each_family():
    rng = np.random.default_rng(5)
    rows = [_row(f"p{i}", NESTED if i % 2 else AVI, float(w), float(s))
            for i, (w, s) in enumerate(rng.uniform(1, 10, size=(40, 2)))]
    rows.append(_row("vv", {"a": 0.25, "b": 0.25}, 3.0, 3.0))
    rows.append(_row("off sync", NESTED, 0.1, 0.1, sync=False))
    for kind in ("nested", "AVI"):
        fam = [r for r in rows if r["sync_samples"] and
               plan_kind(r) in ((kind, "VV") if kind == "nested" else (kind,))]
        expect = sorted((r for r in fam if all(not (o["wall_s"] <= r["wall_s"] and
                                                    o["energy_std"] <= r["energy_std"]) or o is r
                                               for o in fam)), key=lambda r: r["wall_s"])
        assert [r["plan"] for r in frontier(rows, kind)] == [r["plan"] for r in expect]
        walls = [r["wall_s"] for r in expect]
        stds = [r["energy_std"] for r in expect]
        assert walls == sorted(walls) and stds == sorted(stds, reverse=True)


def test_leads_compare_with_the_cheapest_nested_plan_as_steady_in_fluctuation_and_drift():
    avi = _row("avi", AVI, 10.0, 1.0, drift=0.05, err=0.02)
    rows = [avi,
            _row("too unsteady", NESTED, 5.0, 1.1),
            _row("drifts more", NESTED, 6.0, 0.9, drift=0.5, err=0.02),
            _row("rival", NESTED, 12.5, 0.95, drift=-0.06, err=0.02),
            _row("dearer", NESTED, 20.0, 0.5),
            _row("alone", AVI, 4.0, 0.1)]
    out = {r["plan"]: (rival and rival["plan"], ratio) for r, rival, ratio in leads(rows)}
    assert out["avi"] == ("rival", pytest.approx(1.25))
    assert out["alone"] == (None, None)  # steadier than every nested plan
    assert set(out) == {"avi", "alone"}
    assert math.isclose(12.5 / 10.0, out["avi"][1])


def test_combine_starts_takes_means_and_the_spread_between_starts():
    rng = np.random.default_rng(5)
    drifts, stds = rng.normal(0.1, 0.2, 4), rng.uniform(3e-3, 5e-3, 4)
    runs = [_row("avi", AVI, 10.0 + i, s, drift=d, err=0.01) for i, (s, d) in
            enumerate(zip(stds, drifts))]
    for r, m, dp in zip(runs, (100.0, 101.0, 99.0, 104.0), (1e-13, 4e-13, 2e-13, 3e-13)):
        r.update(model_s=m, force_evaluations={"a": 40, "b": 17}, momentum_error=dp,
                 energy_std_per_atom=r["energy_std"] / 24)
    alone = {**_row("once", NESTED, 5.0, 2e-3, drift=0.3, err=0.05),
             "force_evaluations": {"a": 40, "b": 20}}
    out = combine_starts([runs[0], alone] + runs[1:])
    assert [r["plan"] for r in out] == ["avi", "once"]
    avi, once = out
    assert avi["n_starts"] == 4 and avi["drift_per_start"] == list(drifts)
    assert avi["drift_per_ns"] == pytest.approx(np.mean(drifts))
    assert avi["drift_error_per_ns"] == pytest.approx(np.std(drifts, ddof=1) / 2.0)
    assert avi["energy_std"] == pytest.approx(np.mean(stds))
    assert avi["energy_std_error"] == pytest.approx(np.std(stds, ddof=1) / 2.0)
    assert avi["wall_s"] == pytest.approx(11.5) and avi["model_s"] == pytest.approx(101.0)
    assert avi["wall_spread_s"] == (10.0, 13.0)  # the starts' fastest and slowest
    runs[1]["wall_spread_s"] = (9.5, 11.5)  # a start's repeats widen it
    assert combine_starts(runs)[0]["wall_spread_s"] == (9.5, 13.0)
    del runs[1]["wall_spread_s"]
    assert avi["energy_std_per_atom"] == pytest.approx(np.mean(stds) / 24)
    assert avi["momentum_error"] == 4e-13  # the worst start's
    assert once == {**alone, "n_starts": 1, "drift_per_start": [0.3]}
    runs[2]["force_evaluations"] = {"bonds": 3}
    with pytest.raises(ValueError, match="runs of plan 'avi' differ"):
        combine_starts(runs)


def test_one_run_s_drift_error_is_far_too_small_for_a_wandering_energy():
    """Why combine_starts takes the spread between starts: on an energy that wanders (a random
    walk, plus white noise), one run's drift error underestimates the spread of the fitted
    drifts over independent runs several times; on a steady drift with white noise it holds."""
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 1.0, 600)
    for wander, low, high in ((True, 3.0, 10.0), (False, 0.7, 1.4)):
        fits = [energy_statistics(t, 0.5 * t + (np.cumsum(rng.normal(size=t.size)) / 25.0
                                                if wander else 0.0)
                                  + 0.05 * rng.normal(size=t.size)) for _ in range(200)]
        spread = np.std([f["drift"] for f in fits], ddof=1)
        assert low < spread / np.median([f["drift_error"] for f in fits]) < high


def test_model_cost_weights_each_subsystem_s_evaluations():
    row = {"force_evaluations": {"bonds": 8001, "near": 4001, "far": 501}}
    seconds = {"bonds": 1e-4, "near": 2e-3, "far": 8e-3, "unused": 1.0}
    assert model_cost(row, seconds) == pytest.approx(8001e-4 + 4001 * 2e-3 + 501 * 8e-3)
    with pytest.raises(KeyError):
        model_cost(row, {"bonds": 1e-4})


def test_to_confirm_keeps_the_leaders_their_rivals_and_the_cheapest_nested_plan():
    rows = [_row("cheap nested", NESTED, 3.0, 5.0),
            _row("avi lead", AVI, 10.0, 1.0),
            _row("rival", NESTED, 12.5, 0.95),
            _row("avi small lead", AVI, 12.0, 0.9),
            _row("rival 2", NESTED, 13.0, 0.85),
            _row("dear nested", NESTED, 30.0, 0.5)]
    # "avi small lead": rival 2 at 13.0 / 12.0 = 1.08 < 1.15
    assert to_confirm(rows) == ["cheap nested", "avi lead", "rival"]
    assert to_confirm(rows, min_lead=1.05) == ["cheap nested", "avi lead", "rival",
                                               "avi small lead", "rival 2"]
    for r in rows:
        r["model_s"] = 2 * r["wall_s"] if r["plan"] == "rival" else r["wall_s"]
    # by that cost "rival" is dearer than "rival 2", which becomes the lead's rival
    (lead, rival, ratio), _ = leads(rows, cost="model_s")
    assert lead["plan"] == "avi lead" and rival["plan"] == "rival 2"
    assert ratio == pytest.approx(13.0 / 10.0)


SEARCH_CONFIG = WATER_8_TOML + """
[compare]
duration_ps = 0.03

[compare.search]
fast_fs = { bonds = 0.25, angles = 0.5 }
slow_fs = { nonbonded = [1.0, 1.25, 1.5, 2.25] }
fast_period_fs = 9.0
"""


def test_search_plans_read_compare_search():
    plans, left_out = search_plans(Config.from_string(SEARCH_CONFIG))
    assert [p["name"] for p in plans] == ["RESPA 0.25/0.5/1", "AVI 0.25/0.5/1.25",
                                          "RESPA 0.25/0.5/1.5"]
    assert left_out == ["AVI 0.25/0.5/2.25"]  # T/4 of 9 fs
    assert [p["sample_fs"] for p in plans] == [2.0, 2.5, 3.0]
    assert plans[1]["dt_fs"] == {"bonds": 0.25, "angles": 0.5, "nonbonded": 1.25}


@pytest.mark.parametrize("edit, message", [
    (("fast_period_fs = 9.0\n", ""), r"missing key compare.search.fast_period_fs"),
    (("fast_period_fs = 9.0", "fast_period_fs = 9.0\nwidth = 3"),
     r"unknown key compare.search.width; allowed: fast_fs, fast_period_fs"),
    (("angles = 0.5", "angles = -0.5"),
     r"compare.search.fast_fs.angles = -0.5: expected a number > 0"),
    (("[1.0, 1.25, 1.5, 2.25]", "1.0"), r"slow_fs.nonbonded = 1.0 must be a list"),
    (("slow_fs = { nonbonded", "slow_fs = { angles = [1.0], nonbonded"),
     r"'angles' is in both fast_fs and slow_fs"),
    (("fast_period_fs = 9.0", "fast_period_fs = 9.0\nratios = [1, 2]"),
     r"ratios = \[1, 2\] must be a list of whole numbers >= 2"),
    (("[1.0, 1.25, 1.5, 2.25]", "[0.5, 2.25]"),
     r"no plan left: .*the base 0.5 fs first.*left out: AVI 0.25/0.5/2.25\)"),
])
def test_search_plans_name_what_is_wrong(edit, message):
    text = SEARCH_CONFIG.replace(*edit)
    assert text != SEARCH_CONFIG
    with pytest.raises(ConfigError, match=message):
        search_plans(Config.from_string(text))


def test_search_plans_need_the_section():
    with pytest.raises(ConfigError, match=r"\[compare.search\] is missing"):
        search_plans(Config.from_string(SEARCH_CONFIG.split("[compare.search]")[0]))


def test_cli_compare_search_runs_both_families_and_prints_the_fronts(tmp_path, capsys):
    path = tmp_path / "search.toml"
    path.write_text(SEARCH_CONFIG)
    assert main(["compare", str(path), "--search", "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert "left out (near a resonance or rarely in sync): AVI 0.25/0.5/2.25" in err
    for name in ("RESPA 0.25/0.5/1", "AVI 0.25/0.5/1.25", "RESPA 0.25/0.5/1.5"):
        assert name in out
    assert "nested front (wall_s" in out and "AVI front (wall_s" in out
    assert "  AVI 0.25/0.5/1.25: " in out  # its lead, or that it is steadier than every one
    with pytest.raises(SystemExit):  # one kind of plan list at a time
        main(["compare", str(path), "--search", "--scan"])
