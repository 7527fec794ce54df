"""A systematic search of step plans on the water box: the nested and the AVI family's fronts.

Issue 17 (target 6): a non-nested plan at least 1.25x cheaper than the best nested plan at
equal fluctuation and drift, found by a search rather than by hand. The candidates
(:func:`avimd.plan_search.ladder_plans`) share the fast steps of the best nested plan so far
(bonds 0.125, angles and near 0.25 fs; the molecule split at 3-4 and 6.5-7.5 A) and take the
middle band's and the far part's steps from one grid, in both families, and the nested family
also gets ladders on two other fast steps (0.15/0.3/0.3 and 0.1/0.2/0.2 fs); plans with a slow step
near T/2, T/3 or T/4 of the O-H stretch (T = 9 fs) are left out, and so are plans that sync
less often than every 24 fs (their energies are sampled at sync points).

1. Screen: every candidate for ``--screen-ps``, one after another in this process.
2. Cost: one evaluation of each subsystem timed apart (``part_times.evaluation_seconds``,
   ``--cost-rounds`` alternating rounds: median and range), and each plan's model cost, its
   evaluation counts times those (:func:`avimd.plan_search.model_cost`): wall times of plans
   run minutes apart carry the machine's drift, the model cost does not.
3. Confirm: the plans :func:`avimd.plan_search.to_confirm` picks from the screen (every AVI plan
   at least ``--min-lead`` cheaper than its nested rival by model cost, the rivals, the
   cheapest nested plan) for ``--confirm-ps``, long enough to resolve drift, on two processes.

Prints each stage's table, both families' fronts and, for every AVI plan, the cheapest nested
plan at least as steady (std E, and drift within the standard errors) with the cost ratio, by
wall time and by model cost.

    python benchmarks/water_plan_search.py [--screen-ps 2] [--confirm-ps 10] [--json rows.json]
    python benchmarks/water_plan_search.py --from-json rows.json   (costs and fronts again)
    python benchmarks/water_plan_search.py --extended --screen-ps 0 \
        --max-cost-of 0.84 "RESPA 0.1/0.2/0.2/0.8/1.6" \
        --known benchmarks/results/water_plan_search_2026-12-24.json   (the extension)
    python benchmarks/water_plan_search.py --extended --screen-ps 0 --confirm-ps 30 \
        --seed 1 --only PLAN PLAN   (another start: the same liquid, velocities drawn anew)
    python benchmarks/water_plan_search.py --extended --combine A.json B.json ...
        (the confirm rows of several starts, one row per plan: avimd.compare.combine_starts)
"""

import argparse
import json
import os
import sys

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from part_times import evaluation_seconds  # noqa: E402

from avimd import Simulation  # noqa: E402
from avimd.compare import combine_starts, compare, format_rows, plan_system  # noqa: E402
from avimd.config import Config  # noqa: E402
from avimd.plan_search import (format_fronts, ladder_plans, model_cost,  # noqa: E402
                                to_confirm)

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(HERE, "..", "examples", "water_compare.toml")
NAMES = ["bonds", "angles", "near", "mid", "far"]
FAST = {"bonds": 0.125, "angles": 0.25, "near": 0.25}
SLOW_GRID = [[0.5, 0.6, 0.75, 0.8, 1.0], [1.5, 1.6, 2.0, 2.4]]
SPLIT = {"split": [3.0, 4.0, 6.5, 7.5], "split_by": "molecule"}
PERIOD_FS = 9.0  # SPC/Fw's O-H stretch
START_K = 330.0  # the temperature of water_512.traj's velocities (examples/prepare_water.py)


#: nested plans on other fast steps (the nested family's freedom in the fast part; without
#: them the nested front has gaps that any AVI plan between them would lead by)
NESTED_BASES = [({"bonds": 0.15, "angles": 0.3, "near": 0.3}, [[0.6, 0.9, 1.2], [1.8, 2.4]]),
                ({"bonds": 0.1, "angles": 0.2, "near": 0.2}, [[0.6, 0.8], [1.6, 2.4]])]


#: ``--extended``: both families on all three fast bases, the middle band also at 0.9 fs and
#: the far part also at 2.7 fs (below T/3 by 10%)
EXTENDED = [(FAST, [[0.5, 0.6, 0.75, 0.8, 0.9, 1.0], [1.5, 1.6, 2.0, 2.4, 2.7]]),
            ({"bonds": 0.15, "angles": 0.3, "near": 0.3},
             [[0.6, 0.75, 0.8, 0.9, 1.0, 1.2], [1.8, 2.0, 2.4, 2.7]]),
            ({"bonds": 0.1, "angles": 0.2, "near": 0.2}, [[0.6, 0.75, 0.8, 1.0], [1.6, 2.0, 2.4]])]


def candidates(extended=False):
    if extended:
        plans, left_out = [], []
        for fast, grid in EXTENDED:
            more, out = ladder_plans(NAMES, fast, grid, PERIOD_FS, extra=SPLIT)
            plans += more
            left_out += out
        return plans, left_out
    plans, left_out = ladder_plans(NAMES, FAST, SLOW_GRID, PERIOD_FS, extra=SPLIT)
    for fast, grid in NESTED_BASES:
        more, out = ladder_plans(NAMES, fast, grid, PERIOD_FS, extra=SPLIT)
        plans += [p for p in more if p["name"].startswith("RESPA")]
        left_out += out
    return plans, left_out


def model_cost_of_plan(plan, seconds, duration_ps):
    """A plan's model cost before it runs (:func:`avimd.plan_search.model_cost` of the
    evaluations it will make: one per step of each subsystem in ``duration_ps``)."""
    counts = {n: duration_ps * 1000.0 / dt for n, dt in plan["dt_fs"].items()}
    return model_cost({"force_evaluations": counts}, seconds)


def evaluation_costs(plan, rounds):
    """``({name: median s}, {name: (min, max)})`` of one evaluation of each subsystem of
    ``plan``'s split, over ``rounds`` rounds that each time every subsystem in turn."""
    cfg = Config.from_file(CONFIG)
    _, atoms, names, subs = plan_system(cfg.data, plan, cfg.source, str(cfg.base.resolve()))
    sim = Simulation(atoms, subs)
    x, box = sim.get_positions(), sim.box
    evaluation_seconds(sim.subsystems, names, x, box, repeats=1)  # compile, size the lists
    runs = [evaluation_seconds(sim.subsystems, names, x, box, repeats=5) for _ in range(rounds)]
    med = {n: float(np.median([r[n] for r in runs])) for n in names}
    spread = {n: (min(r[n] for r in runs), max(r[n] for r in runs)) for n in names}
    return med, spread


def report(rows, title):
    print(f"\n## {title}\n")
    if all("momentum_error" in r for r in rows):  # (rows read back from a table may lack it)
        print(format_rows(rows))
    for cost in ("wall_s", "model_s"):
        if not all(cost in r for r in rows):
            continue
        print(f"\nby {cost}:")
        print(format_fronts(rows, cost))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--screen-ps", type=float, default=2.0,
                        help="0: no screen, every plan runs for --confirm-ps")
    parser.add_argument("--confirm-ps", type=float, default=10.0)
    parser.add_argument("--min-lead", type=float, default=1.15)
    parser.add_argument("--cost-rounds", type=int, default=5)
    parser.add_argument("--json", help="write every row here")
    parser.add_argument("--from-json", help="read the rows of an earlier run: costs and fronts")
    parser.add_argument("--extended", action="store_true",
                        help="both families on all three fast bases (EXTENDED)")
    parser.add_argument("--known", help="an earlier run's JSON: the plans of its confirm "
                        "stage are not run again, their rows join this run's confirm table")
    parser.add_argument("--max-cost-of", nargs=2, metavar=("FRACTION", "PLAN"),
                        help="leave out AVI plans whose model cost is above FRACTION of nested "
                        "PLAN's (named as in the tables: they cannot lead it by the target; "
                        "the costs are this run's, so the cut does not move with the "
                        "machine's speed); nested plans always run")
    parser.add_argument("--only", nargs="+", metavar="PLAN",
                        help="run only these candidates (named as in the tables)")
    parser.add_argument("--combine", nargs="+", metavar="JSON",
                        help="read the confirm rows of these runs (--json, one start each) and "
                        "report one row per plan: means over the starts, errors from their "
                        "spread (combine_starts), model costs of this run")
    parser.add_argument("--seed", type=int,
                        help="start from the same positions with velocities drawn with this "
                        f"seed at {START_K:g} K (compare's starts); default: the file's own")
    args = parser.parse_args()
    config = Config.from_file(CONFIG)
    starts = None  # --seed: one start of compare's (the same positions, velocities drawn anew)
    if args.seed is not None:
        config.data["velocities"] = {"temperature_K": START_K}
        starts = [args.seed]
    plans, left_out = candidates(args.extended)
    if args.only:
        missing = set(args.only) - {p["name"] for p in plans}
        if missing:
            parser.error(f"not among the candidates: {sorted(missing)}")
        plans = [p for p in plans if p["name"] in args.only]
    if args.max_cost_of:  # the plan whose cost sets the cut, before anything is measured
        refs = [p for p in candidates(args.extended)[0] + candidates()[0]
                if p["name"] == args.max_cost_of[1]]
        if not refs:
            parser.error(f"--max-cost-of: {args.max_cost_of[1]!r} is not among the candidates")
        ref = refs[0]
    print(f"{len(plans)} candidates; left out (resonant or rarely in sync): {left_out}")
    med, spread = evaluation_costs(plans[0], args.cost_rounds)
    print("one evaluation [ms], median (range) of", args.cost_rounds, "rounds: " + ", ".join(
        f"{n} {med[n] * 1e3:.3f} ({spread[n][0] * 1e3:.3f}-{spread[n][1] * 1e3:.3f})"
        for n in med))
    known = []
    if args.known:
        with open(args.known) as f:
            known = next(rows for title, rows in json.load(f).items()
                         if title.startswith("confirm"))
        names = {r["plan"] for r in known}
        print(f"known from {args.known}: {len(names)} plans, not run again")
        plans = [p for p in plans if p["name"] not in names]
    if args.max_cost_of:
        fraction, name = float(args.max_cost_of[0]), args.max_cost_of[1]
        cut = fraction * model_cost_of_plan(ref, med, args.confirm_ps)
        dear = [p["name"] for p in plans if not p["name"].startswith("RESPA")
                and model_cost_of_plan(p, med, args.confirm_ps) > cut]
        print(f"left out, model cost above {fraction:g} x {name}'s ({cut:.1f} s): {dear}")
        plans = [p for p in plans if p["name"] not in dear]
    print(f"{len(plans)} plans to run")
    if args.combine:
        runs = []
        for path in args.combine:
            with open(path) as f:
                runs += [r for title, rows in json.load(f).items() if "confirm" in title
                         for r in rows if not args.only or r["plan"] in args.only]
        rows = combine_starts(runs)
        for r in rows:
            r["model_s"] = model_cost(r, med)
        print(f"\n## {len(runs)} runs of {len(rows)} plans combined over their starts\n")
        for r in rows:
            print(f"{r['plan']}: {r['n_starts']} starts, std E {r['energy_std']:.3e} +- "
                  f"{r['energy_std_error']:.1e} eV, drift {r['drift_per_ns']:+.3f} +- "
                  f"{r['drift_error_per_ns']:.3f} eV/ns (per start: " +
                  ", ".join(f"{d:+.3f}" for d in r["drift_per_start"]) + ")")
        report(rows, "combined over starts")
        return 0
    if args.from_json:
        with open(args.from_json) as f:
            stages = json.load(f)
        for title, rows in stages.items():
            for r in rows:
                r["model_s"] = model_cost(r, med)
            report(rows, title)
        return 0

    def progress(i, n, row):
        print(f"  {i}/{n} {row['plan']}: {row['wall_s']:.1f} s, std E {row['energy_std']:.3e}",
              flush=True)

    rows = []
    if args.screen_ps > 0:
        rows = compare(config, plans=plans, duration_ps=args.screen_ps, progress=progress,
                       starts=starts)
        for r in rows:
            r["model_s"] = model_cost(r, med)
        report(rows, f"screen: {args.screen_ps} ps each")
        chosen = to_confirm(rows, args.min_lead, cost="model_s")
    else:  # no screen: every plan runs for --confirm-ps
        chosen = [p["name"] for p in plans]
    rows2 = compare(config, plans=[p for p in plans if p["name"] in chosen],
                    duration_ps=args.confirm_ps, scheduler="local", starts=starts)
    rows2 += known
    for r in rows2:
        r["model_s"] = model_cost(r, med)
    start = "" if args.seed is None else f", velocities of seed {args.seed}"
    report(rows2, f"confirm: {args.confirm_ps} ps each (two processes: compare by model "
           f"cost{start})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({f"screen {args.screen_ps} ps{start}": rows,
                       f"confirm {args.confirm_ps} ps{start}": rows2}, f, indent=1, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
