"""Seconds of one evaluation of each subsystem's potential, for the benchmarks' per-part splits."""

import time

import numpy as np


def evaluation_seconds(subsystems, names, x, box, repeats=5, best=False, rebuild=False):
    """``{name: seconds}`` of one evaluation of each subsystem's potential at positions ``x``
    [Å] in ``box``, its workspace kept from a first call (so no list build is timed): the mean
    of ``repeats`` calls, or with ``best`` the fastest. With ``rebuild`` each call of a list
    potential first marks its list invalid (``iwork[3] = 0``, :mod:`potentials.neighbors`), so
    a build and an evaluation are timed. A Python potential is timed through its
    ``energy_forces``."""
    out = {}
    for s, name in zip(subsystems, names):
        pot = s.potential
        p = np.asarray(pot.default_particles(len(x)) if s.particles is None else s.particles)
        xl = np.ascontiguousarray(x[p])
        if pot.kernel is None:
            def call():
                pot.energy_forces(xl, box, p)
        else:
            idx, params, iw, fw = pot.kernel_arrays(p, x, box)
            kernel = pot.kernel_for(box)
            f = np.zeros_like(xl)

            def call():
                if rebuild:
                    iw[3] = 0
                f[:] = 0.0
                kernel(xl, box, idx, params, iw, fw, f)
        call()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            call()
            times.append(time.perf_counter() - t0)
        out[name] = min(times) if best else sum(times) / repeats
    return out
