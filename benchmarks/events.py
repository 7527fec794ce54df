"""Event-loop cost: 10,000 bond subsystems (one per dimer), each on its own step.

Prints events per second and the overhead per event beyond the force work, where the force work
is the same bond kernel called in a compiled loop on the same data (measured in this process).

    python benchmarks/events.py [--bonds 10000] [--duration-fs 2000] [--repeats 4]

The run is timed in equal segments (the machine's speed drifts by tens of percent between
minutes): each segment's rate is printed, then the best and the median.
"""

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from ase import Atoms, units  # noqa: E402
from numba import njit  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from potentials import HarmonicBond  # noqa: E402
from potentials.bonded import harmonic_bond_kernel  # noqa: E402


def dimers(n_bonds, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 100.0 * n_bonds ** (1 / 3), size=(n_bonds, 3))
    axis = rng.normal(size=(n_bonds, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    pos = np.empty((2 * n_bonds, 3))
    pos[0::2] = centres - 0.5 * axis
    pos[1::2] = centres + 0.55 * axis
    atoms = Atoms(f"H{2 * n_bonds}", positions=pos)
    atoms.set_velocities(rng.normal(scale=0.005, size=pos.shape))
    return atoms


@njit(cache=True)
def _kernel_only(n_calls, x, box, idx, params, iw, fw, f):
    e = 0.0
    for _ in range(n_calls):
        f[:] = 0.0
        e += harmonic_bond_kernel(x, box, idx, params, iw, fw, f)
    return e


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--bonds", type=int, default=10_000)
    parser.add_argument("--duration-fs", type=float, default=2000.0)
    parser.add_argument("--repeats", type=int, default=4,
                        help="the run is timed in this many equal segments")
    args = parser.parse_args()
    rng = np.random.default_rng(1)
    atoms = dimers(args.bonds)
    steps = (0.2 + 0.3 * rng.random(args.bonds)) * units.fs  # all distinct
    t0 = time.perf_counter()
    subs = [Subsystem(HarmonicBond([(2 * b, 2 * b + 1)], k=30.0, r0=1.0), steps[b])
            for b in range(args.bonds)]
    t1 = time.perf_counter()
    sim = Simulation(atoms, subs)  # the loop is compiled (or loaded from cache) here
    t2 = time.perf_counter()

    x = np.ascontiguousarray(atoms.positions[:2])
    idx = np.array([[0, 1]], np.int64)
    params = np.array([[30.0, 1.0]])
    f = np.zeros((2, 3))
    iw, fw = np.zeros(1, np.int64), np.zeros(0)
    _kernel_only(10, x, np.zeros(3), idx, params, iw, fw, f)
    n_calls = 2_000_000
    print(f"{args.bonds} bond subsystems: create {t1 - t0:.2f} s, Simulation() {t2 - t1:.2f} s")
    rates, overheads, total, run_total = [], [], 0, 0.0
    segment = args.duration_fs / args.repeats * units.fs
    for _ in range(args.repeats):  # each segment with the kernel alone timed right after it
        n0 = sim.n_events
        t3 = time.perf_counter()
        sim.run(segment)
        run_s = time.perf_counter() - t3
        n_ev = sim.n_events - n0
        t4 = time.perf_counter()
        _kernel_only(n_calls, x, np.zeros(3), idx, params, iw, fw, f)
        kernel_ns = (time.perf_counter() - t4) / n_calls * 1e9
        rates.append(n_ev / run_s)
        overheads.append(1e9 / rates[-1] - kernel_ns)
        total += n_ev
        run_total += run_s
        print(f"  {n_ev} events in {run_s:.3f} s  ->  {rates[-1]:.3e} events/s "
              f"({1e9 / rates[-1]:.0f} ns/event); bond kernel alone {kernel_ns:.1f} ns/call")
    best, median = max(rates), float(np.median(rates))
    print(f"{total} events in {run_total:.3f} s: best {best:.3e} events/s "
          f"({1e9 / best:.0f} ns/event), median {median:.3e}, all {total / run_total:.3e}")
    print(f"loop overhead beyond the bond kernel: {min(overheads):.0f} ns/event best, "
          f"{np.median(overheads):.0f} median (queue, drift, gather, kick)")
    # every subsystem ticks at t = j h_K, j = 0, 1, ... (the t = 0 half kick included)
    expected = int(np.sum(np.floor(sim.time / steps + 1e-9) + 1))
    print(f"events: {sim.n_events}, from the steps: {expected}, "
          f"equal: {sim.n_events == expected}")


if __name__ == "__main__":
    main()
