"""How far two threads can go on this machine, beside what they give in.lj.

Target 2 of issue 17 asks for in.lj on two threads at 1.85x one thread. Whether a machine can
give that depends on its cores: two loops of the same work run on one thread and on two at once
(``numba.prange`` over two blocks, the same threading layer as avimd's kernels):

* latency-bound: one long dependency chain (a sine series), which two threads sharing one
  physical core (SMT siblings) run nearly as fast as two cores would;
* throughput-bound: a vectorised polynomial over an array in L1, which fills a core's
  execution units, so two threads on SMT siblings share them (near 1x) and two real cores
  double it.

Then in.lj's parts (32,000 atoms after 10 steps): the pair call with a valid list and the list
build, ``LennardJones(threads=True)`` on one thread and on two (``numba.set_num_threads``),
and the whole 100-step run, the serial kernel against the threaded one on two threads (the
issue's comparison), with its set-up and without (the loop alone, 99 steps after a first).
Each pair of calls is alternated so that the machine's drift falls on both; the speed-up is
per pair, the median, quartiles and range of ``--rounds``.

    python benchmarks/thread_scaling.py [--rounds 15]
"""

import argparse
import os
import sys
import time

parser = argparse.ArgumentParser()
parser.add_argument("--rounds", type=int, default=15)
args = parser.parse_args()
os.environ["NUMBA_NUM_THREADS"] = "2"

import numba  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from lj import lj_liquid  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from potentials import LennardJones  # noqa: E402


@njit(parallel=True)
def latency_bound(blocks, reps):
    out = np.zeros(blocks.shape[0])
    for t in numba.prange(blocks.shape[0]):
        acc = 0.0
        for r in range(reps):
            for i in range(blocks.shape[1]):
                acc += np.sin(blocks[t, i] + acc * 1e-9)
        out[t] = acc
    return out.sum()


@njit(parallel=True, fastmath=True)
def throughput_bound(blocks, reps):
    out = np.zeros(blocks.shape[0])
    for t in numba.prange(blocks.shape[0]):
        acc = 0.0
        for r in range(reps):
            for i in range(blocks.shape[1]):
                y = blocks[t, i]
                acc += ((y * 1.1 + 0.3) * y + 0.7) * y + 1.3
        out[t] = acc
    return out.sum()


def scaling(calls, rounds):
    """Per-round speed-up of each call in ``calls`` (name: (one, two, work ratio)): t(one, on
    one thread) / t(two, on two threads) x (two's work / one's), the two alternated; returns
    {name: speed-ups}."""
    ratios = {name: [] for name in calls}
    for _ in range(rounds):
        for name, (one, two, work_ratio) in calls.items():
            t = []
            for call, threads in ((one, 1), (two, 2)):
                numba.set_num_threads(threads)
                t0 = time.perf_counter()
                call()
                t.append(time.perf_counter() - t0)
            ratios[name].append(t[0] / t[1] * work_ratio)
    numba.set_num_threads(2)
    return ratios


one_block, two_blocks = np.random.rand(1, 2000), np.random.rand(2, 2000)
for f in (latency_bound, throughput_bound):
    f(one_block, 1)
    f(two_blocks, 1)
# the same work per thread: two threads on two blocks in the time of one on one is 2x
probes = {"latency-bound loop": (lambda: latency_bound(one_block, 300),
                                 lambda: latency_bound(two_blocks, 300), 2.0),
          "throughput-bound loop": (lambda: throughput_bound(one_block, 20000),
                                    lambda: throughput_bound(two_blocks, 20000), 2.0)}

DT = 0.005
atoms = lj_liquid(20)
sim = Simulation(atoms, [Subsystem(LennardJones(1.0, 1.0, 2.5, 0.3, threads=True), DT)])
sim.run(10 * DT)
x = np.ascontiguousarray(sim.get_positions())
box = np.ascontiguousarray(sim.box, dtype=np.float64)
pot = LennardJones(1.0, 1.0, 2.5, 0.3, threads=True)
forces = np.zeros_like(x)
kernel = pot.kernel_for(box)
work = {}
for threads in (1, 2):
    numba.set_num_threads(threads)
    work[threads] = pot.kernel_arrays(np.arange(len(x)), x, box)  # blocks = threads
    kernel(x, box, *work[threads], forces)
numba.set_num_threads(2)


def pair_call(threads):
    def call():
        forces[:] = 0.0
        kernel(x, box, *work[threads], forces)
    return call


def build_and_pair(threads):
    def call():
        work[threads][2][3] = 0  # the list invalid: the call builds it
        forces[:] = 0.0
        kernel(x, box, *work[threads], forces)
    return call


probes["in.lj pair call (valid list)"] = (pair_call(1), pair_call(2), 1.0)
probes["in.lj list build + pair call"] = (build_and_pair(1), build_and_pair(2), 1.0)


def whole_run(threads):
    """in.lj's 100 steps: the serial kernel on one thread, or LennardJones(threads=True)."""
    def call():
        Simulation(atoms, [Subsystem(LennardJones(1.0, 1.0, 2.5, 0.3, threads=threads),
                                     DT)]).run(100 * DT)
    return call


def loop_only(threads):
    """in.lj's loop alone: 99 steps after a first one, the Simulation and its first list built
    outside the timing (what LAMMPS's loop time counts)."""
    def call():
        sim = Simulation(atoms, [Subsystem(LennardJones(1.0, 1.0, 2.5, 0.3, threads=threads),
                                           DT)])
        sim.run(DT)
        t0 = time.perf_counter()
        sim.run(99 * DT)
        return time.perf_counter() - t0
    return call


def loop_scaling(rounds):
    """Per-round speed-up of the loop alone, the serial kernel on one thread against the
    threaded one on two, alternated."""
    ratios = []
    for _ in range(rounds):
        numba.set_num_threads(1)
        one = loop_only(False)()
        numba.set_num_threads(2)
        ratios.append(one / loop_only(True)())
    return ratios


for threads in (False, True):  # compiled before timing
    Simulation(lj_liquid(4), [Subsystem(LennardJones(1.0, 1.0, 2.5, 0.3, threads=threads),
                                        DT)]).run(DT)

print(f"{os.cpu_count()} cores, threading layer {numba.threading_layer()}; speed-up of two "
      f"threads over one, alternating rounds (median, quartiles, range):")
results = scaling(probes, args.rounds)
results["in.lj 100 steps (serial kernel)"] = scaling(
    {"run": (whole_run(False), whole_run(True), 1.0)}, max(3, args.rounds // 3))["run"]
results["in.lj loop alone (99 steps)"] = loop_scaling(max(3, args.rounds // 2))
for name, r in results.items():
    q1, med, q3 = np.percentile(r, [25, 50, 75])
    print(f"  {name:<34} {med:5.2f}x  (quartiles {q1:.2f}-{q3:.2f}, range {min(r):.2f}-"
          f"{max(r):.2f}, {len(r)} rounds)")
