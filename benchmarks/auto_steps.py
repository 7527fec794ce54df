"""Automatic steps against the best hand-tuned plan on the 512-molecule water box.

The molecule split of ``examples/water_compare.toml`` (bonds / angles / near / mid / far,
switches at 3-4 and 6.5-7.5 Å), 0.6 ps a plan: the best hand-tuned AVI plan
(.15/.3/.3/(6/7)/2.4 fs) and every step "auto" at T/N (``avimd.auto_steps``: the fastest
mode's T/N, the slower subsystems by force balance with it), all sampled by the same
estimator (reported-state energies every 1.7 fs: a sync point of none of them). The plans
alternate, ``--repeats`` rounds. Prints each plan's steps, wall, force evaluations and std E,
then the cost of each evaluation of each part (timed on the starting state) and each plan's
modelled cost (evaluations x that), which the machine's drift moves less than the wall.

    python benchmarks/auto_steps.py [--steps-per-period 60 70 80] [--repeats 3]
        [--duration 0.6]
"""

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")


from avimd.compare import compare  # noqa: E402
from avimd.config import Config  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from part_times import evaluation_seconds  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / "examples" / "water_compare.toml"
SPLIT = dict(split=[3.0, 4.0, 6.5, 7.5], split_by="molecule")
SAMPLE_FS = 1.7
HAND = {"name": "hand AVI .15/.3/.3/(6/7)/2.4", "sample_fs": SAMPLE_FS, **SPLIT,
        "dt_fs": dict(bonds=0.15, angles=0.3, near=0.3, mid=6 / 7, far=2.4)}


def evaluation_costs():
    """Seconds of one evaluation of each part of the split (best of 10), on the start state."""
    from avimd.simulation import Simulation

    cfg2 = Config.from_file(CONFIG)
    water = cfg2.data["water"]
    dt = dict(water["dt_fs"])
    dt.pop("nonbonded")
    water["dt_fs"] = {**dt, "near": 1.0, "mid": 1.0, "far": 1.0}
    water.update(SPLIT)
    atoms, topology, universe = cfg2.build_atoms()
    subs = cfg2.subsystems(atoms, topology, universe)
    sim = Simulation(atoms, subs)
    return evaluation_seconds(sim.subsystems, sim.names, sim.get_positions(), sim.box,
                              repeats=10, best=True)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps-per-period", type=float, nargs="+", default=[60, 70, 80])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=0.6, help="ps per plan")
    args = parser.parse_args()
    cfg = Config.from_file(CONFIG)
    plans = []
    for r in range(args.repeats):
        plans.append(dict(HAND, name=f"{HAND['name']} #{r + 1}"))
        for n in args.steps_per_period:
            plans.append({"name": f"auto T/{n:g} #{r + 1}", "dt_fs": "auto",
                          "steps_per_period": n, "sample_fs": SAMPLE_FS, **SPLIT})

    def progress(i, n, row):
        steps = "/".join(f"{v:.3g}" for v in row["dt_fs"].values())
        print(f"{row['plan']:34s} steps {steps:28s} wall {row['wall_s']:6.2f} s  std E "
              f"{row['energy_std']:.3e} +- {row['energy_std_error']:.1e} eV", flush=True)

    rows = compare(cfg, plans=plans, duration_ps=args.duration, sample_fs=SAMPLE_FS,
                   progress=progress)
    costs = evaluation_costs()
    print("one evaluation [ms]: " + ", ".join(f"{k} {v * 1e3:.3g}" for k, v in costs.items()))
    hand_cost = None
    print(f"{'plan':34s} {'evaluations b/a/n/m/f':32s} {'model s':>8s} {'x hand':>7s} "
          f"{'wall x hand':>11s}")
    hand_wall = {}
    for row in rows:
        model = sum(costs[k] * v for k, v in row["force_evaluations"].items())
        r = row["plan"].split("#")[1]
        if row["plan"].startswith("hand"):
            hand_cost, hand_wall[r] = model, row["wall_s"]
        evals = "/".join(str(v) for v in row["force_evaluations"].values())
        print(f"{row['plan']:34s} {evals:32s} {model:8.2f} {model / hand_cost:7.2f} "
              f"{row['wall_s'] / hand_wall[r]:11.2f}")


if __name__ == "__main__":
    main()
