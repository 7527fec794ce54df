"""Where an event's time goes: the event loop's pieces, added one at a time.

On N bond subsystems with distinct steps (the events.py system), the same event sequence is run
by stripped-down copies of the loop body:

1. the queue alone (peek, remove, re-insert);
2. + drift, gather and kick of the subsystem's particles;
3. + the bond kernel called directly (as a loop specialised on one kernel would);
4. avimd's own compiled loop, ``avimd._loop.run_events`` (kernels through function pointers,
   status checks).

    python benchmarks/dispatch.py [--sizes 100 1000 10000] [--events 3000000]

Every variant runs the same events from the same state; the direct-call copy (3) and the loop
(4) must end in the same state, bit for bit (printed).
"""

import argparse
import os
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from ase import units  # noqa: E402
from numba import njit  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from avimd import _loop  # noqa: E402
from avimd._borrowed import borrow  # noqa: E402
from avimd._loop import _borrowed, _params, _terms, drift, kick  # noqa: E402
from avimd.schedule import insert, peek, remove_first  # noqa: E402
from potentials import HarmonicBond  # noqa: E402
from potentials.bonded import harmonic_bond_kernel  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from events import dimers  # noqa: E402


@njit(cache=True)
def _events(pk, wk, x, v, t_last, inv_m, j, next_t, q, xl, fl, n_events, level):
    pk, wk, xl, fl = _borrowed(pk, wk, xl, fl)  # as the loop does
    x, v, t_last, inv_m = borrow(x), borrow(v), borrow(t_last), borrow(inv_m)
    energy = 0.0
    b = q.cursor[0]
    w = q.inv_width[0]
    for _ in range(n_events):
        k, b = peek(q.head, next_t, w, b)
        if level >= 2:
            n, _ = drift(pk, k, next_t[k], x, v, t_last, xl, fl, np.inf)
            if level >= 3:
                iw = wk.iw[wk.span[k, 0]:wk.span[k, 1]]
                fw = wk.fw[wk.span[k, 2]:wk.span[k, 3]]
                energy += harmonic_bond_kernel(xl[:n], pk.box, _terms(pk, k), _params(pk, k),
                                               iw, fw, fl[:n])
            kick(pk, k, v, inv_m, j, fl, n)
        remove_first(q.head, q.tail, q.nxt, b)
        j[k] += 1
        insert(q.head, q.tail, q.nxt, next_t, w, k, j[k] * pk.h[k])
    q.cursor[0] = b
    return energy


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10_000])
    parser.add_argument("--events", type=int, default=3_000_000)
    args = parser.parse_args()
    labels = {1: "queue only", 2: "+ drift, gather, kick", 3: "+ bond kernel, direct call"}
    n = args.events
    for n_bonds in args.sizes:
        rng = np.random.default_rng(1)
        steps = (0.2 + 0.3 * rng.random(n_bonds)) * units.fs
        sim = Simulation(dimers(n_bonds), [
            Subsystem(HarmonicBond([(2 * b, 2 * b + 1)], k=30.0, r0=1.0), steps[b])
            for b in range(n_bonds)])
        state = (sim._x, sim._v, sim._t_last, sim._j, sim._next_t, *sim._queue)
        start = [a.copy() for a in state]

        def restart():  # every variant runs the same n events from the same state
            for a, a0 in zip(state, start):
                a[...] = a0

        args = (sim._packed, sim._work, sim._x, sim._v, sim._t_last, sim._inv_m, sim._j,
                sim._next_t, sim._queue, sim._xl, sim._fl)
        for level in (1, 2, 3):
            _events(*args, 1000, level)
            restart()
            t0 = time.perf_counter()
            _events(*args, n, level)
            ns = (time.perf_counter() - t0) / n * 1e9
            print(f"{n_bonds:>6} subsystems, {labels[level]:<28}: {ns:6.0f} ns/event")
        copy_end = (sim._x.copy(), sim._v.copy())
        loop_args = (sim._kernels, sim._forcings, sim._codes, sim._packed, sim._work, sim._x,
                     sim._v, sim._t_last, sim._inv_m, sim._j, sim._next_t, sim._queue,
                     None, sim._xl, sim._fl, sim._ml, sim._last_e, sim._last_f, sim._work_done, np.inf, np.inf)
        _loop.run_events(*loop_args, 1000, np.inf)
        restart()
        t0 = time.perf_counter()
        status, _, _, done = _loop.run_events(*loop_args, n, np.inf)
        ns = (time.perf_counter() - t0) / done * 1e9
        assert status == _loop.PAUSED and done == n
        print(f"{n_bonds:>6} subsystems, {'avimd event loop':<28}: {ns:6.0f} ns/event")
        same = np.array_equal(sim._x, copy_end[0]) and np.array_equal(sim._v, copy_end[1])
        print(f"{n_bonds:>6} subsystems: the loop ends where the direct-call copy does: {same}")


if __name__ == "__main__":
    main()
