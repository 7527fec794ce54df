"""Per-event cost of the two ways to call a kernel from the compiled loop.

avimd calls kernels through first-class function pointers held in a typed list, so the loop is
compiled and cached on disk once whatever kernels are used (a loop specialised on a tuple of
dispatchers, e.g. with ``literal_unroll``, cannot be cached: numba misses its cache in every new
process). This prints the events/s of the same loop body calling the bond kernel directly (as a
specialised loop would) and through the pointer, on N bond subsystems with distinct steps.

    python benchmarks/dispatch.py
"""

import os
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from ase import units  # noqa: E402
from numba import njit  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from avimd._loop import _params, _terms, drift, kick, reschedule  # noqa: E402
from potentials import HarmonicBond  # noqa: E402
from potentials.bonded import harmonic_bond_kernel  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from events import dimers  # noqa: E402


@njit(cache=True)
def _events(kernels, pk, wk, x, v, t_last, inv_m, j, next_t, heap_t, heap_k, n_evals, xl, fl,
            n_events, direct):
    energy = 0.0
    for _ in range(n_events):
        k = heap_k[0]
        n = drift(pk, k, heap_t[0], x, v, t_last, xl, fl)
        iw = wk.iw[wk.iw_ptr[k]:wk.iw_ptr[k + 1]]
        fw = wk.fw[wk.fw_ptr[k]:wk.fw_ptr[k + 1]]
        if direct:
            energy += harmonic_bond_kernel(xl[:n], pk.box, _terms(pk, k), _params(pk, k), iw,
                                           fw, fl[:n])
        else:
            energy += kernels[pk.kinds[k]](xl[:n], pk.box, _terms(pk, k), _params(pk, k), iw,
                                           fw, fl[:n])
        kick(pk, k, v, inv_m, j, fl, n)
        reschedule(pk, k, j, next_t, heap_t, heap_k, n_evals)
    return energy


def main():
    for n_bonds in (100, 10_000):
        rng = np.random.default_rng(1)
        steps = (0.2 + 0.3 * rng.random(n_bonds)) * units.fs
        sim = Simulation(dimers(n_bonds), [
            Subsystem(HarmonicBond([(2 * b, 2 * b + 1)], k=30.0, r0=1.0), steps[b])
            for b in range(n_bonds)])
        args = (sim._kernels, sim._packed, sim._work, sim._x, sim._v, sim._t_last, sim._inv_m,
                sim._j, sim._next_t, sim._heap_t, sim._heap_k, sim._n_evals, sim._xl, sim._fl)
        for direct in (True, False):
            _events(*args, 1000, direct)
            n = 3_000_000
            t0 = time.perf_counter()
            _events(*args, n, direct)
            ns = (time.perf_counter() - t0) / n * 1e9
            how = "direct call (specialised loop)" if direct else "function pointer (avimd)"
            print(f"{n_bonds:>6} subsystems, {how:<31}: {ns:6.0f} ns/event")


if __name__ == "__main__":
    main()
