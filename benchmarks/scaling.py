"""Time per atom-step and memory per atom of the in.lj liquid from 1e3 to 1e6 atoms.

Each size runs in its own process (so peak RSS belongs to that size alone), one thread.

    python benchmarks/scaling.py [--sizes 6 14 29 63] [--steps 20]
"""

import argparse
import json
import os
import subprocess
import sys

CHILD = r"""
import json, os, resource, sys, time
os.environ["NUMBA_NUM_THREADS"] = "1"
sys.path.insert(0, {here!r})
from lj import lj_liquid
from avimd import Simulation, Subsystem
from potentials import LennardJones
Simulation(lj_liquid(4), [Subsystem(LennardJones(1, 1, 2.5, 0.3), 0.005)]).run(0.005)
atoms = lj_liquid({cells})
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
sim = Simulation(atoms, [Subsystem(LennardJones(1, 1, 2.5, 0.3), 0.005)])
sim.run(0.005)
t0 = time.perf_counter()
sim.run({steps} * 0.005)
wall = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps(dict(n=len(atoms), ns=wall / (len(atoms) * {steps}) * 1e9,
                      rss_mb=peak / 1024, bytes_per_atom=(peak - base) * 1024 / len(atoms))))
"""


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[6, 14, 29, 63])
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args()
    here = os.path.dirname(os.path.abspath(__file__))
    rows = []
    for cells in args.sizes:
        out = subprocess.run([sys.executable, "-c", CHILD.format(here=here, cells=cells,
                                                                 steps=args.steps)],
                             capture_output=True, text=True, check=True).stdout
        row = json.loads(out.strip().splitlines()[-1])
        rows.append(row)
        print(f"{row['n']:>9} atoms: {row['ns']:7.1f} ns/atom-step, peak RSS {row['rss_mb']:8.1f} "
              f"MB, {row['bytes_per_atom']:6.0f} bytes/atom above the setup", flush=True)
    ns = [r["ns"] for r in rows]
    print(f"spread of time per atom-step: max/min = {max(ns) / min(ns):.2f}")


if __name__ == "__main__":
    main()
