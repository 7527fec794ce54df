"""in.lj (32,000 atoms, 100 steps, one thread) split into two subsystems on the same step,
against the same run as one subsystem.

Three runs from the same state, interleaved and repeated (best of N each):

- ``one``: one LennardJones subsystem (the in.lj run of ``lj.py``);
- ``shares``: the LJ pair sum split into two subsystems, ``LennardJones(...).shares(2)``: each
  computes half of the neighbour list's pairs, and the list is built once per rebuild for both.
  The same forces summed in another order, so the trajectory agrees to round-off;
- ``second``: the LJ subsystem plus a second subsystem over all atoms that does no work (a zero
  ``UniformField``): what the event loop alone adds per subsystem (the drift and gather of every
  particle, the kernel call, the finite check and the kick). The trajectory is bit-identical.

    python benchmarks/split_lj.py [--cells 20] [--steps 100] [--repeats 3]
"""

import argparse
import os
import platform
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numba  # noqa: E402
import numpy as np  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from potentials import LennardJones, UniformField  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from lj import lj_liquid  # noqa: E402

DT = 0.005
RUNS = ("one", "shares", "second")


def subsystems(run):
    lj = LennardJones(1.0, 1.0, cutoff=2.5, skin=0.3)
    if run == "shares":
        return [Subsystem(s, DT, name=f"lj{i}") for i, s in enumerate(lj.shares(2))]
    subs = [Subsystem(lj, DT, name="lj")]
    if run == "second":
        subs.append(Subsystem(UniformField([0.0, 0.0, 0.0]), DT, name="second"))
    return subs


def timed(atoms, run, steps):
    sim = Simulation(atoms, subsystems(run))
    t0 = time.perf_counter()
    sim.run(steps * DT)
    wall = time.perf_counter() - t0
    return wall, sim.get_positions(), sim.total_energy()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--cells", type=int, default=20)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    for run in RUNS:  # compile or load from the cache
        Simulation(lj_liquid(4), subsystems(run)).run(3 * DT)
    atoms = lj_liquid(args.cells)
    n = len(atoms)
    best = dict.fromkeys(RUNS, np.inf)
    out = {}
    for _ in range(args.repeats):  # interleaved, best of N: the machine's noise hits all
        for run in RUNS:
            wall, x, e = timed(atoms, run, args.steps)
            best[run] = min(best[run], wall)
            out[run] = (x, e)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, "
          f"{numba.get_num_threads()} thread; numba {numba.__version__}, numpy {np.__version__}")
    print(f"{n} atoms, {args.steps} steps, best of {args.repeats}")
    labels = {"one": "one subsystem (LJ)", "shares": "LJ split in two shares",
              "second": "LJ + empty second"}
    for run in RUNS:
        ns = best[run] / (n * args.steps) * 1e9
        print(f"{labels[run]:<24}: {best[run]:.3f} s  ({ns:.1f} ns per atom-step)  "
              f"ratio {best[run] / best['one']:.3f}")
    x1, e1 = out["one"]
    xs, es = out["shares"]
    print(f"shares vs one: max |dx| {np.abs(xs - x1).max():.2e} sigma, total energy "
          f"{es:.9f} vs {e1:.9f} (relative {abs(es - e1) / abs(e1):.1e}); second vs one "
          f"identical: {np.array_equal(out['second'][0], x1)}")


if __name__ == "__main__":
    main()
