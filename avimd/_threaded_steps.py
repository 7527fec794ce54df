"""Drift and kick of a large subsystem's event on all Numba threads.

The event loop (:mod:`avimd._loop`) is one serial compiled function; these two parallel
functions are called from it through slots (:func:`potentials.linkage.deferred`), so the loop
carries none of their code and compiles as before. A slot is armed (:func:`arm`) by a
simulation whose threaded kernels (``threads=True``) cover at least :data:`MIN_PARTICLES`
particles, when Numba has more than one thread; from then on every event of a subsystem that
large drifts and kicks on the threads. Each particle's update is the serial one (the same
operations in the same order), so the results are the same bits with or without threads; the
runaway and non-finite checks report the same first particle.

In in.lj (32,000 atoms, two threads; benchmarks/README.md "Two threads") a drift takes 165-168
us on the threads against 441-662 serial, a kick 148-160 against 235-302: 0.4-0.6 ms a step,
5-8% of a threaded step.
"""

import numba
import numpy as np
from numba import njit, types

from potentials import linkage

#: The smallest subsystem whose drift and kick run on the threads (below it the parallel
#: region's start costs more than it saves).
MIN_PARTICLES = 16384
#: What an unarmed slot returns: the loop then drifts or kicks serially.
UNARMED = -2
#: Blocks of particles the parallel loops share among the threads (a constant: asking Numba
#: for its thread count inside a function keeps it out of the cache).
BLOCKS = 32

_ARRAY = types.float64[:, ::1]
DRIFT_SIGNATURE = types.int64(types.int64[::1], types.int64, types.int64, types.float64,
                              _ARRAY, _ARRAY, types.float64[::1], _ARRAY, _ARRAY, types.float64)
KICK_SIGNATURE = types.int64(types.int64[::1], types.int64, types.int64, types.float64, _ARRAY,
                             types.float64[::1], _ARRAY)
DRIFT_SLOT = "avimd_slot_drift_threads"
KICK_SLOT = "avimd_slot_kick_threads"


@njit(cache=True, inline="always")
def drift_particle(a, i, t, x, v, t_last, xl, fl):
    """Drift particle a (row i of the event's arrays) to t, gather it into xl[i] and zero
    fl[i]; its squared displacement."""
    dt = t - t_last[a]
    d2 = 0.0
    for d in range(3):
        dx = v[a, d] * dt
        d2 += dx * dx
        x[a, d] += dx
        xl[i, d] = x[a, d]
        fl[i, d] = 0.0
    t_last[a] = t
    return d2


@njit(cache=True, inline="always")
def kick_particle(a, i, w, v, inv_m, fl):
    """Kick particle a with weight w and the force in fl[i]."""
    c = w * inv_m[a]
    for d in range(3):
        v[a, d] += c * fl[i, d]


@njit(cache=True, inline="always")
def nonfinite_probe(fl, lo, hi):
    """0.0 when rows lo..hi of fl are all finite, NaN otherwise (f * 0 is 0 for finite f and
    NaN otherwise: one branch for all components, after the loop)."""
    s = 0.0
    for i in range(lo, hi):
        for d in range(3):
            s += fl[i, d] * 0.0
    return s


@njit(cache=True, inline="always")
def first_nonfinite_row(part, p0, fl, lo, hi):
    """The first particle ``part[p0 + i]``, lo <= i < hi, whose row fl[i] is not finite, or
    -1."""
    for i in range(lo, hi):
        for d in range(3):
            if not np.isfinite(fl[i, d]):
                return part[p0 + i]
    return -1


@njit(cache=True, inline="always")
def _block(b, blocks, n):
    return b * n // blocks, (b + 1) * n // blocks


@njit(cache=True, parallel=True)
def drift_threads(part, p0, n, t, x, v, t_last, xl, fl, max_dx2):
    """:func:`avimd._loop.drift` of particles ``part[p0:p0 + n]`` on the threads: the first
    of them (global index) that moved farther than sqrt(max_dx2), or -1."""
    blocks = BLOCKS
    far = np.empty(blocks, np.int64)
    for b in numba.prange(blocks):
        lo, hi = _block(b, blocks, n)
        first = -1
        for i in range(lo, hi):
            a = part[p0 + i]
            if drift_particle(a, i, t, x, v, t_last, xl, fl) > max_dx2 and first < 0:
                first = a
        far[b] = first
    for b in range(blocks):
        if far[b] >= 0:
            return far[b]
    return -1


@njit(cache=True, parallel=True)
def kick_threads(part, p0, n, w, v, inv_m, fl):
    """:func:`avimd._loop.kick` of particles ``part[p0:p0 + n]`` with weight w on the threads:
    the first whose force row in fl is not finite (global index; nothing is changed then), or
    -1."""
    blocks = BLOCKS
    probe = np.zeros(blocks)
    for b in numba.prange(blocks):
        lo, hi = _block(b, blocks, n)
        probe[b] = nonfinite_probe(fl, lo, hi)
    for b in range(blocks):
        if probe[b] != 0.0:
            return first_nonfinite_row(part, p0, fl, 0, n)
    for b in numba.prange(blocks):
        lo, hi = _block(b, blocks, n)
        for i in range(lo, hi):
            kick_particle(part[p0 + i], i, w, v, inv_m, fl)
    return -1


drift_slot = linkage.deferred(DRIFT_SLOT, DRIFT_SIGNATURE, UNARMED)
kick_slot = linkage.deferred(KICK_SLOT, KICK_SIGNATURE, UNARMED)


def arm():
    """Compile (or load) the threaded drift and kick and let the event loop call them for
    subsystems of MIN_PARTICLES particles or more."""
    linkage.arm(drift_threads, DRIFT_SIGNATURE, DRIFT_SLOT)
    linkage.arm(kick_threads, KICK_SIGNATURE, KICK_SLOT)
