"""The compiled asynchronous event loop and the synchronized-state evaluation.

One event of subsystem K at time t (Lew, Marsden, Ortiz and West 2003):

1. drift: x_a += v_a (t - t_a), t_a = t for every particle a of K (piecewise-linear paths);
2. force: F = -dV_K/dx at the drifted positions (the subsystem's kernel);
3. kick: v_a += w F_a / m_a with w = h_K, or (phase_K + 1/2) h_K for K's first event;
4. reschedule: t_K = (j + 1 + phase_K) h_K, computed from the tick count j, never accumulated.

A forcing subsystem (``kinds[k] <= -2``: friction, a thermostat) replaces steps 2-3 by its
kernel's update of its particles' velocities (:mod:`potentials.forcing`). Its events are at
(j + phase_K) h_K too; a phase of 1/2 puts a thermostat between the kicks of a force on the same
step, which is BAOAB.

The loop returns to Python only when it is done, when a Python potential is due, when a kernel asks
for a larger workspace (neighbor-list overflow), when a force is non-finite, when a drift moves a
particle farther than ``max_dx`` (a run blowing up), or after ``max_events`` events (Python sizes
that count to a wall-clock budget, so long runs stay interruptible and can report progress). Each
event also stores its energy and forces, for reports at its time.

Whatever makes the loop return, the event that stopped it has not been applied and its subsystem
is still in the queue at its time. An exception raised by a kernel (a user kernel's bounds check)
leaves the loop with that subsystem taken off the queue: Python rebuilds the queue from
``next_t`` (:meth:`avimd.Simulation._advance`), which holds the same keys.

Speed (benchmarks/dispatch.py): the arrays are owner-free views (no reference counting per
event), kernels sit in local slots, and with many subsystems each event prefetches the data of
the next one (LOOKAHEAD_SUBSYSTEMS).
"""

import math

import numpy as np
from numba import njit, vectorize

from ._borrowed import borrow, matrix, prefetch
from potentials.function_table import forcing_at, kernel_at
from potentials.registry import direct_kernels

from . import _threaded_steps as threaded_steps
from . import clusters, schedule
from .schedule import bucket, earlier, insert, peek, remove_first, successor
from .subsystems import Packed, Work

DONE = 0
PYTHON_EVENT = 1
OVERFLOW = 2
NONFINITE = 3
PAUSED = 4
RUNAWAY = 5
CONSTRAINT = 6

#: ``Packed.kinds`` values: k >= 0 is a force kernel's slot (its events kick), PYTHON a potential
#: evaluated in Python, and k <= FORCING the forcing kernel of slot FORCING - k (its events
#: update velocities, ``potentials.forcing``). One array, read once per event, says both what an
#: event does and which kernel does it.
PYTHON = -1
FORCING = -2


def forcing_kind(slot):
    """The ``kinds`` value of forcing slot ``slot``."""
    return FORCING - slot

#: From this many subsystems on, each event prefetches the next event's data.
LOOKAHEAD_SUBSYSTEMS = 2000

#: Cheap built-in kernels the loop calls directly (code i + 1) rather than through a function
#: pointer, which costs more than the kernel itself on small subsystems (benchmarks/README.md,
#: "Design measurements"). The registry says which (``potentials.registry.SPECS``,
#: ``direct=True``), not this module.
DIRECT_KERNELS = direct_kernels()
_D1, _D2 = DIRECT_KERNELS


def direct_code(kernel):
    """The loop's code for ``kernel``: 1 + its place in DIRECT_KERNELS, or 0 (via pointer)."""
    for i, direct in enumerate(DIRECT_KERNELS):
        if kernel is direct:
            return i + 1
    return 0


@njit(cache=True, inline="always")
def _terms(pk, k):
    return matrix(pk.idx, pk.idx_ptr[k], pk.idx_rows[k], pk.idx_cols[k])


@njit(cache=True, inline="always")
def _params(pk, k):
    return matrix(pk.par, pk.par_ptr[k], pk.par_rows[k], pk.par_cols[k])


@njit(cache=True, inline="always")
def event_time(pk, k, j):
    """Time of event j (0, 1, ...) of subsystem k: (j + phase_K) h_K, from the count, never
    accumulated."""
    return (j + pk.phase[k]) * pk.h[k]


@njit(cache=True, inline="always")
def drift(pk, k, t, x, v, t_last, xl, fl, max_dx2):
    """Step 1: drift subsystem k's particles to t, gather them into xl and zero fl.

    Returns ``(n, a)``: their count and the first particle (global index) that moved farther
    than sqrt(max_dx2) in this drift, or -1 (the test is a never-taken branch per particle)."""
    p0 = pk.part_ptr[k]
    n = pk.part_ptr[k + 1] - p0
    if n >= threaded_steps.MIN_PARTICLES:  # on the threads, where armed (avimd._threaded_steps)
        far = threaded_steps.drift_slot(pk.part, p0, n, t, x, v, t_last, xl, fl, max_dx2)
        if far != threaded_steps.UNARMED:
            return n, far
    far = -1
    for i in range(n):
        a = pk.part[p0 + i]
        if threaded_steps.drift_particle(a, i, t, x, v, t_last, xl, fl) > max_dx2 and far < 0:
            far = a
    return n, far


@njit(cache=True, inline="always")
def first_nonfinite(pk, k, fl, n):
    """The first particle (global index) of k whose row in fl[:n] is not finite, or -1."""
    if threaded_steps.nonfinite_probe(fl, 0, n) != 0.0:
        return threaded_steps.first_nonfinite_row(pk.part, pk.part_ptr[k], fl, 0, n)
    return -1


@njit(cache=True, inline="always")
def kick(pk, k, v, inv_m, j, fl, n):
    """Step 3: kick subsystem k's particles with the forces in fl[:n]; return the first
    non-finite particle (global index) or -1, in which case nothing was changed. The weight is
    h_K, or (phase_K + 1/2) h_K at K's first event (the impulse of [0, t_0 + h_K / 2])."""
    p0 = pk.part_ptr[k]
    w = pk.h[k] if j[k] > 0 else (pk.phase[k] + 0.5) * pk.h[k]
    if n >= threaded_steps.MIN_PARTICLES:  # on the threads, where armed
        bad = threaded_steps.kick_slot(pk.part, p0, n, w, v, inv_m, fl)
        if bad != threaded_steps.UNARMED:
            return bad
    bad = first_nonfinite(pk, k, fl, n)
    if bad >= 0:
        return bad
    for i in range(n):
        threaded_steps.kick_particle(pk.part[p0 + i], i, w, v, inv_m, fl)
    return -1


@njit(cache=True, inline="always")
def gather_velocities(pk, k, v, inv_m, vl, ml, n):
    """Copy subsystem k's velocities and inverse masses into vl[:n] and ml[:n]."""
    p0 = pk.part_ptr[k]
    for i in range(n):
        a = pk.part[p0 + i]
        ml[i] = inv_m[a]
        for d in range(3):
            vl[i, d] = v[a, d]


@njit(cache=True, inline="always")
def scatter_velocities(pk, k, v, vl, n):
    """Write vl[:n] back as subsystem k's velocities; the first non-finite particle (global
    index) or -1, in which case nothing was changed."""
    bad = first_nonfinite(pk, k, vl, n)
    if bad >= 0:
        return bad
    p0 = pk.part_ptr[k]
    for i in range(n):
        a = pk.part[p0 + i]
        for d in range(3):
            v[a, d] = vl[i, d]
    return -1


@njit(cache=True, inline="always")
def keep(pk, k, energy, fl, n, last_e, last_f):
    """Store an event's energy and forces (for reports at its time)."""
    last_e[k] = energy
    p0 = pk.part_ptr[k]
    for i in range(n):
        for d in range(3):
            last_f[p0 + i, d] = fl[i, d]


@njit(cache=True)
def reschedule(pk, k, j, next_t, queue):
    """Step 4 for an event run outside the loop: count it, advance k's tick count and
    schedule its next event."""
    j[k] += 1
    schedule.reschedule(queue, next_t, k, event_time(pk, k, j[k]))


@njit(cache=True, inline="always")
def _borrowed(pk, wk, xl, fl):
    """Owner-free views of the loop's read-mostly arrays (see avimd._borrowed)."""
    bp = Packed(borrow(pk.kinds), borrow(pk.h), borrow(pk.phase), borrow(pk.key), borrow(pk.part_ptr), borrow(pk.part),
                borrow(pk.idx_ptr), borrow(pk.idx_rows), borrow(pk.idx_cols), borrow(pk.idx),
                borrow(pk.par_ptr), borrow(pk.par_rows), borrow(pk.par_cols), borrow(pk.par),
                borrow(pk.box))
    bw = Work(borrow(wk.span), borrow(wk.iw), borrow(wk.fw))
    return bp, bw, borrow(xl), borrow(fl)


@njit(cache=True, inline="always")
def _prefetch_event(pk, wk, x_flat, v_flat, t_last, inv_m, j, k):
    """Start loading what subsystem k's event will read: its metadata, terms, parameters,
    workspace status word and first particle. A prefetch never faults, even past an end."""
    prefetch(pk.kinds, k)
    prefetch(pk.h, k)
    prefetch(pk.phase, k)
    prefetch(pk.idx_ptr, k)
    prefetch(pk.par_ptr, k)
    prefetch(wk.span, 4 * k)
    prefetch(j, k)
    p0 = pk.part_ptr[k]
    if pk.part_ptr[k + 1] > p0:
        a = pk.part[p0]
        prefetch(x_flat, 3 * a)
        prefetch(v_flat, 3 * a)
        prefetch(t_last, a)
        prefetch(inv_m, a)
    prefetch(pk.idx, pk.idx_ptr[k])
    prefetch(pk.par, pk.par_ptr[k])
    prefetch(wk.iw, wk.span[k, 0])


@njit(cache=True, inline="always")
def first_kernels(kernels):
    """The table's first four kernels (the first repeated where there are fewer), taken once
    per call into locals (``kernels``: the rows of a
    :class:`potentials.function_table.FunctionTable`): reading a kernel from its table per event
    costs more than a direct kernel call (benchmarks/README.md, "Design measurements")."""
    n = kernels.shape[0]  # >= 1 (Simulation adds potentials.kernel.null_kernel if needed)
    k0 = kernel_at(kernels, 0)
    return (k0, kernel_at(kernels, 1) if n > 1 else k0, kernel_at(kernels, 2) if n > 2 else k0,
            kernel_at(kernels, 3) if n > 3 else k0)


@njit(cache=True, inline="always")
def first_kernel(kind, k0, k1, k2, k3):
    """Kernel ``kind`` (< 4) of :func:`first_kernels`' locals."""
    if kind == 0:
        return k0
    if kind == 1:
        return k1
    if kind == 2:
        return k2
    return k3


@njit(cache=True, inline="always")
def force_and_kick(kernel, code, pk, wk, v, inv_m, j, xl, fl, n, last_e, last_f, k, t, t_keep):
    """Steps 2 and 3 of an event of a force subsystem k at time t, its particles drifted into
    xl[:n]: F = -dV_K/dx (the kernel, or a built-in one called directly when ``code`` > 0),
    then the kick v_a += w F_a / m_a. Returns ``(status, particle)``: DONE, or why the event
    was not applied (OVERFLOW, NONFINITE: nothing after the drift changed)."""
    iw = wk.iw[wk.span[k, 0]:wk.span[k, 1]]
    fw = wk.fw[wk.span[k, 2]:wk.span[k, 3]]
    terms, params = _terms(pk, k), _params(pk, k)
    if code == 1:
        energy = _D1(xl[:n], pk.box, terms, params, iw, fw, fl[:n])
    elif code == 2:
        energy = _D2(xl[:n], pk.box, terms, params, iw, fw, fl[:n])
    else:
        energy = kernel(xl[:n], pk.box, terms, params, iw, fw, fl[:n])
    if iw[0] != 0:
        return OVERFLOW, -1
    if not math.isfinite(energy):
        return NONFINITE, -1
    bad = kick(pk, k, v, inv_m, j, fl, n)
    if bad >= 0:
        return NONFINITE, bad
    if t >= t_keep:
        keep(pk, k, energy, fl, n, last_e, last_f)
    return DONE, -1


@njit(cache=True, inline="always")
def velocity_update(forcing, pk, wk, v, inv_m, j, xl, vl, ml, n, work_done, k, t):
    """Steps 2 and 3 of an event of a forcing subsystem k (friction, a thermostat): its kernel
    updates the velocities of its particles (drifted into xl[:n]), which are written back.
    Returns ``(status, particle)`` as :func:`force_and_kick`."""
    iw = wk.iw[wk.span[k, 0]:wk.span[k, 1]]
    fw = wk.fw[wk.span[k, 2]:wk.span[k, 3]]
    gather_velocities(pk, k, v, inv_m, vl, ml, n)
    work = forcing(xl[:n], vl[:n], ml[:n], pk.box, _terms(pk, k), _params(pk, k), iw, fw, t,
                   pk.h[k], j[k], pk.key[k])
    if iw[0] != 0:
        return OVERFLOW, -1
    bad = scatter_velocities(pk, k, v, vl, n)
    if bad >= 0:
        return NONFINITE, bad
    work_done[k] += work
    return DONE, -1


@njit(cache=True, inline="always")
def drift_clusters(cl, pk, k, t, x, v, t_last, inv_m, max_dx2):
    """Step 1 for the clusters (constrained molecules, rigid bodies) touching subsystem k: each
    drifts as a whole (:mod:`avimd.clusters`). Returns ``(status, particle)``: DONE, or
    CONSTRAINT (SHAKE did not converge) or RUNAWAY, with an atom of the cluster concerned."""
    if cl.sub_ptr[k + 1] == cl.sub_ptr[k]:
        return DONE, -1
    status, c, a = clusters.drift_clusters(cl, k, t, x, v, t_last, inv_m, pk.box, max_dx2)
    if status == clusters.OK:
        return DONE, -1
    return (CONSTRAINT if status == clusters.NOT_CONVERGED else RUNAWAY), a


@njit(cache=True, inline="always")
def project_clusters(cl, pk, k, x, v, inv_m):
    """Step 3's end for the clusters touching subsystem k: their velocities projected onto the
    tangent space after its kick or velocity update (never fails)."""
    if cl.sub_ptr[k + 1] > cl.sub_ptr[k]:
        clusters.project_clusters(cl, k, x, v, inv_m, pk.box)


def run_events(kernels, forcings, codes, pk, wk, x, v, t_last, inv_m, j, next_t, queue, cl, xl, fl,
               ml, last_e, last_f, work_done, t_keep, t_stop, max_events, max_dx2):
    """Process events with t <= t_stop in (t, id) order.

    Events at t >= t_keep (those at the end time of the run, up to round-off) leave their energy
    in ``last_e[k]`` and their forces in ``last_f`` (rows ``part_ptr[k]:part_ptr[k+1]``): a
    report at K's tick time reuses them instead of evaluating. A forcing's event adds the work
    it did to ``work_done[k]``.

    ``codes[kind]`` (:func:`direct_code`) says which kernels are called directly.

    A drift that moves a particle farther than sqrt(max_dx2) [Å] returns RUNAWAY before the
    forces are evaluated (the drift itself stays: positions are on their straight paths).

    Returns ``(status, k, particle, n_done)``: the status code, the subsystem concerned (or -1),
    the offending particle for NONFINITE and RUNAWAY (or -1) and the number of events
    processed. With LOOKAHEAD_SUBSYSTEMS subsystems or more the variant that prefetches the next
    events runs (:func:`run_events_lookahead`); both process the same events in the same order.
    The choice is made here, in Python, so that a run compiles only the variant it uses (each
    is a whole event loop: about 15 s of compilation on a cold cache).
    """
    if pk.kinds.size >= LOOKAHEAD_SUBSYSTEMS:
        return run_events_lookahead(kernels, forcings, codes, pk, wk, x, v, t_last, inv_m, j,
                                    next_t, queue, cl, xl, fl, ml, last_e, last_f, work_done, t_keep,
                                    t_stop, max_events, max_dx2)
    return run_events_plain(kernels, forcings, codes, pk, wk, x, v, t_last, inv_m, j, next_t,
                            queue, cl, xl, fl, ml, last_e, last_f, work_done, t_keep, t_stop,
                            max_events, max_dx2)


@njit(cache=True)
def run_events_plain(kernels, forcings, codes, pk, wk, x, v, t_last, inv_m, j, next_t, queue,
                     cl, xl, fl, ml, last_e, last_f, work_done, t_keep, t_stop, max_events,
                     max_dx2):
    """:func:`run_events` for up to a few thousand subsystems: take the earliest event, apply
    it (drift, then :func:`force_and_kick` or :func:`velocity_update`) and reschedule it
    (step 4)."""
    pk, wk, xl, fl = _borrowed(pk, wk, xl, fl)
    x, v, t_last, inv_m = borrow(x), borrow(v), borrow(t_last), borrow(inv_m)
    j, next_t, ml, codes = borrow(j), borrow(next_t), borrow(ml), borrow(codes)
    last_e, last_f, work_done = borrow(last_e), borrow(last_f), borrow(work_done)
    head, tail, nxt = borrow(queue.head), borrow(queue.tail), borrow(queue.nxt)
    inv_width = queue.inv_width[0]
    cursor = queue.cursor
    k0, k1, k2, k3 = first_kernels(kernels)
    done = 0
    while done < max_events:
        k, b = peek(head, next_t, inv_width, cursor[0])
        cursor[0] = b
        t = next_t[k]
        if t > t_stop:
            return DONE, -1, -1, done
        kind = pk.kinds[k]
        if kind == PYTHON:
            return PYTHON_EVENT, k, -1, done
        remove_first(head, tail, nxt, b)
        # the event: 1. drift, 2. force (or velocity update), 3. kick
        status, bad = DONE, -1
        if cl is not None:  # (a None cl prunes the clusters' code at compile time)
            status, bad = drift_clusters(cl, pk, k, t, x, v, t_last, inv_m, max_dx2)
        if status == DONE:
            n, far = drift(pk, k, t, x, v, t_last, xl, fl, max_dx2)
            if far >= 0:
                status, bad = RUNAWAY, far
            elif kind >= 0:
                kernel = first_kernel(kind, k0, k1, k2, k3) if kind < 4 else \
                    kernel_at(kernels, kind)
                status, bad = force_and_kick(kernel, codes[kind], pk, wk, v, inv_m, j, xl, fl,
                                             n, last_e, last_f, k, t, t_keep)
            else:
                status, bad = velocity_update(forcing_at(forcings, FORCING - kind), pk, wk, v,
                                              inv_m, j, xl, fl, ml, n, work_done, k, t)
            if cl is not None:
                if status == DONE:
                    project_clusters(cl, pk, k, x, v, inv_m)
        if status != DONE:  # k goes back at its time, still the earliest
            insert(head, tail, nxt, next_t, inv_width, k, t)
            return status, k, bad, done
        j[k] += 1  # also K's event count
        insert(head, tail, nxt, next_t, inv_width, k, event_time(pk, k, j[k]))
        done += 1
    return PAUSED, -1, -1, done


@njit(cache=True)
def run_events_lookahead(kernels, forcings, codes, pk, wk, x, v, t_last, inv_m, j, next_t,
                         queue, cl, xl, fl, ml, last_e, last_f, work_done, t_keep, t_stop,
                         max_events, max_dx2):
    """:func:`run_events_plain` with the next two events found one event ahead and their data
    prefetched: once the subsystems' data outgrows the caches this pays (from about
    LOOKAHEAD_SUBSYSTEMS on: benchmarks/README.md, "Design measurements")."""
    pk, wk, xl, fl = _borrowed(pk, wk, xl, fl)
    x, v, t_last, inv_m = borrow(x), borrow(v), borrow(t_last), borrow(inv_m)
    j, next_t, ml, codes = borrow(j), borrow(next_t), borrow(ml), borrow(codes)
    last_e, last_f, work_done = borrow(last_e), borrow(last_f), borrow(work_done)
    head, tail, nxt = borrow(queue.head), borrow(queue.tail), borrow(queue.nxt)
    inv_width = queue.inv_width[0]
    cursor = queue.cursor
    k0, k1, k2, k3 = first_kernels(kernels)
    x_flat, v_flat = x.reshape(-1), v.reshape(-1)
    # the next two events, found during the previous one
    k_next, b_next, k_after, b_after = -1, 0, -1, 0
    done = 0
    while done < max_events:
        if k_next >= 0:
            k, b = k_next, b_next
        else:
            k, b = peek(head, next_t, inv_width, cursor[0])
            k_after, b_after = successor(head, nxt, next_t, inv_width, k, b)
        cursor[0] = b
        t = next_t[k]
        if t > t_stop:
            return DONE, -1, -1, done
        kind = pk.kinds[k]
        if kind == PYTHON:
            return PYTHON_EVENT, k, -1, done
        remove_first(head, tail, nxt, b)
        # the likely next event: its loads overlap this event's work
        slot = bucket(inv_width, event_time(pk, k, j[k] + 1)) & (head.size - 1)
        prefetch(head, slot)  # where k will be re-inserted
        prefetch(tail, slot)
        # the earliest event now is the one found after k last time (or k's own previous
        # re-insertion, put there by the check at the end of the last event)
        k_next, b_next = k_after, b_after
        # and the one after it: its metadata, so that the deeper loads above hit next time
        k_after, b_after = successor(head, nxt, next_t, inv_width, k_next, b_next)
        prefetch(pk.part_ptr, k_after)
        prefetch(pk.idx_ptr, k_after)
        prefetch(pk.par_ptr, k_after)
        prefetch(wk.span, 4 * k_after)
        _prefetch_event(pk, wk, x_flat, v_flat, t_last, inv_m, j, k_next)
        # the event: 1. drift, 2. force (or velocity update), 3. kick. The same body as
        # run_events_plain's, written out on purpose: one @njit(inline="always") helper for
        # both cost 78-80 against 68 ns an event (benchmarks/events.py --bonds 3000, 2026-12-15)
        status, bad = DONE, -1
        if cl is not None:  # (a None cl prunes the clusters' code at compile time)
            status, bad = drift_clusters(cl, pk, k, t, x, v, t_last, inv_m, max_dx2)
        if status == DONE:
            n, far = drift(pk, k, t, x, v, t_last, xl, fl, max_dx2)
            if far >= 0:
                status, bad = RUNAWAY, far
            elif kind >= 0:
                kernel = first_kernel(kind, k0, k1, k2, k3) if kind < 4 else \
                    kernel_at(kernels, kind)
                status, bad = force_and_kick(kernel, codes[kind], pk, wk, v, inv_m, j, xl, fl,
                                             n, last_e, last_f, k, t, t_keep)
            else:
                status, bad = velocity_update(forcing_at(forcings, FORCING - kind), pk, wk, v,
                                              inv_m, j, xl, fl, ml, n, work_done, k, t)
            if cl is not None:
                if status == DONE:
                    project_clusters(cl, pk, k, x, v, inv_m)
        if status != DONE:
            insert(head, tail, nxt, next_t, inv_width, k, t)
            return status, k, bad, done
        j[k] += 1
        t_new = event_time(pk, k, j[k])
        insert(head, tail, nxt, next_t, inv_width, k, t_new)
        # k may come back before the two events found above (a tiny step)
        if earlier(t_new, k, next_t[k_next], k_next):
            k_after, b_after = k_next, b_next
            k_next, b_next = k, bucket(inv_width, t_new)
        elif earlier(t_new, k, next_t[k_after], k_after):
            k_after, b_after = k, bucket(inv_width, t_new)
        done += 1
    return PAUSED, -1, -1, done


@njit(cache=True)
def positions_at(x, v, t_last, time, tol):
    """Positions of every particle on its straight path at ``time`` (the state is not changed)."""
    out = np.empty_like(x)
    for a in range(x.shape[0]):
        dt = time - t_last[a]
        if abs(dt) <= tol:
            dt = 0.0
        for d in range(3):
            out[a, d] = x[a, d] + v[a, d] * dt
    return out


@njit(cache=True)
def evaluate(kernels, pk, wk, xr, inv_m, j, time, tol, stale, last_e, last_f, energies, forces,
             dv, xl, fl):
    """Energies and forces of every compiled subsystem at the positions ``xr`` (time ``time``).

    Adds each subsystem's forces into ``forces`` and ``c_K F_K / m`` into ``dv``, with
    c_K = t_K + h_K / 2 - time where t_K is K's last tick (c_K = h_K / 2 when it ticked at
    ``time``): the synchronized velocity is ``v - dv``. Subsystems with ``stale[k]`` False
    ticked at ``time``, at these very positions: their event's stored energy and forces are
    used. ``wk`` must be a copy of the run's workspaces whenever any compiled subsystem is
    stale. Returns -1, or the first subsystem whose workspace overflowed.
    """
    for k in range(pk.kinds.size):
        kind = pk.kinds[k]
        if kind < 0:  # Python potentials (done by the caller); forcings have no energy
            continue
        p0 = pk.part_ptr[k]
        n = pk.part_ptr[k + 1] - p0
        if stale[k]:
            for i in range(n):
                a = pk.part[p0 + i]
                for d in range(3):
                    xl[i, d] = xr[a, d]
                    fl[i, d] = 0.0
            iw = wk.iw[wk.span[k, 0]:wk.span[k, 1]]
            fw = wk.fw[wk.span[k, 2]:wk.span[k, 3]]
            energies[k] = kernel_at(kernels, kind)(xl[:n], pk.box, _terms(pk, k),
                                                   _params(pk, k), iw, fw, fl[:n])
            if iw[0] != 0:
                return k
        else:
            energies[k] = last_e[k]
            for i in range(n):
                for d in range(3):
                    fl[i, d] = last_f[p0 + i, d]
        c = smear_weight(pk.h[k], pk.phase[k], j[k], time, tol)
        for i in range(n):
            a = pk.part[p0 + i]
            for d in range(3):
                forces[a, d] += fl[i, d]
                dv[a, d] += c * inv_m[a] * fl[i, d]
    return -1


@njit(cache=True)
def smear_weight(h, phase, j, time, tol):
    """Part of K's last impulse that lies after ``time`` when each impulse h F is spread evenly
    over [t_K - h/2, t_K + h/2]: c = t_K + h/2 - time (exactly h/2 when K ticked at ``time``).
    Before K's first event (a phase > 0) the first impulse, of [0, t_0 + h/2], is still to
    come: c = -time adds its part up to ``time``."""
    if ticked_at(h, phase, j, time, tol):
        return 0.5 * h
    if j == 0:
        return -time
    return (j - 1 + phase) * h + 0.5 * h - time


@vectorize(["boolean(float64, float64, int64, float64, float64)"], cache=True)
def ticked_at(h, phase, j, time, tol):
    """True when a subsystem of step h and phase ``phase`` whose tick count is j had its last
    event at ``time`` (within tol). A ufunc: scalars in compiled code, arrays in
    :meth:`Simulation._state`."""
    return j > 0 and abs((j - 1 + phase) * h - time) <= tol
