"""The cost of a second subsystem on the same step: in.lj (32,000 atoms, 100 steps) run as one
LennardJones subsystem, then with a second subsystem over all 32,000 atoms on the same step.

The second subsystem is a zero ``UniformField``: it changes no force, so its whole cost is what
the event loop adds per subsystem (the drift and gather of every particle, the kernel call, the
finite check and the kick). The trajectories must be identical. Both runs happen in this process
from the same state; the ratio is printed.

    python benchmarks/split_lj.py [--cells 20] [--steps 100] [--repeats 3]
"""

import argparse
import os
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from potentials import LennardJones, UniformField  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from lj import lj_liquid  # noqa: E402

DT = 0.005


def subsystems(second):
    subs = [Subsystem(LennardJones(1.0, 1.0, cutoff=2.5, skin=0.3), DT, name="lj")]
    if second:
        subs.append(Subsystem(UniformField([0.0, 0.0, 0.0]), DT, name="second"))
    return subs


def timed(atoms, second, steps):
    sim = Simulation(atoms, subsystems(second))
    t0 = time.perf_counter()
    sim.run(steps * DT)
    return time.perf_counter() - t0, sim.get_positions()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--cells", type=int, default=20)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    for second in (False, True):  # compile or load from the cache
        Simulation(lj_liquid(4), subsystems(second)).run(3 * DT)
    atoms = lj_liquid(args.cells)
    n = len(atoms)
    best = {False: np.inf, True: np.inf}
    positions = {}
    for _ in range(args.repeats):  # interleaved, best of N: the machine's noise hits both
        for second in (False, True):
            wall, positions[second] = timed(atoms, second, args.steps)
            best[second] = min(best[second], wall)
    same = np.array_equal(positions[False], positions[True])
    for second, label in ((False, "one subsystem (LJ)"), (True, "LJ + second subsystem")):
        ns = best[second] / (n * args.steps) * 1e9
        print(f"{label:<24}: {best[second]:.3f} s  ({ns:.1f} ns per atom-step)")
    print(f"{n} atoms, {args.steps} steps, best of {args.repeats}; trajectories identical: "
          f"{same}; ratio {best[True] / best[False]:.3f}")


if __name__ == "__main__":
    main()
