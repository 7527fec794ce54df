"""The event queue: a calendar queue (Brown 1988) of (time, subsystem id) keys.

Every subsystem has exactly one pending event, at ``next_t[k]``. Time is cut into buckets of
width W; bucket b holds the events with ``int(t / W) == b`` and lives in slot ``b mod NB`` of a
ring of NB slots (a power of two). Each slot is a singly linked list kept sorted by (t, k), so the
earliest event is the head of the first slot whose head falls in the current bucket. W is a
quarter of the mean time between events (1 / sum_K 1/h_K; :data:`BUCKETS_PER_EVENT`), so a
bucket rarely holds more than one event and popping, peeking and inserting are O(1) on average;
NB covers the longest step, so a slot rarely holds events of later turns of the ring. Events
of the same time (steps in common) arrive in id order and are appended at the tail in O(1).

Keys are unique (ties broken by the smaller id), so events leave the queue in the exact (t, k)
order whatever the bucket width: runs split at any time, or rebuilt from ``next_t`` after a
restart, replay the same event sequence. It replaced a binary heap, at a third of its cost per
pop and re-insert with 10,000 subsystems (benchmarks/README.md, "Design measurements").
"""

from typing import NamedTuple

import numpy as np
from numba import njit

#: Buckets per mean time between events: narrower buckets hold fewer events each, so inserts
#: rarely walk a list, at the price of skipping empty buckets (sequential and cheap); 4 beat 1
#: and 8 (benchmarks/README.md, "Design measurements").
BUCKETS_PER_EVENT = 4

#: Most slots in the ring (the horizon is capped for extreme step ratios; order stays exact).
MAX_SLOTS = 1 << 20


class Queue(NamedTuple):
    """Calendar-queue state; the keys themselves are the simulation's ``next_t``."""

    head: np.ndarray  # (NB,) int64 first subsystem of each slot, -1 when empty
    tail: np.ndarray  # (NB,) int64 last subsystem of each slot
    nxt: np.ndarray  # (K,) int64 next subsystem in the same slot, -1 at the tail
    cursor: np.ndarray  # (1,) int64 the current bucket index
    inv_width: np.ndarray  # (1,) float64 1 / W


@njit(cache=True, inline="always")
def earlier(ta, ka, tb, kb):
    """True when the event (ta, ka) comes before (tb, kb)."""
    return ta < tb or (ta == tb and ka < kb)


@njit(cache=True, inline="always")
def bucket(inv_width, t):
    """The bucket index of time t."""
    return np.int64(t * inv_width)


@njit(cache=True, inline="always")
def insert(head, tail, nxt, next_t, inv_width, k, t):
    """Schedule subsystem k (not in the queue) at time t."""
    next_t[k] = t
    s = bucket(inv_width, t) & (head.size - 1)
    first = head[s]
    if first < 0:
        head[s] = k
        tail[s] = k
        nxt[k] = -1
        return
    last = tail[s]
    if not earlier(t, k, next_t[last], last):
        nxt[last] = k
        nxt[k] = -1
        tail[s] = k
        return
    if earlier(t, k, next_t[first], first):
        nxt[k] = first
        head[s] = k
        return
    p = first
    c = nxt[p]
    while earlier(next_t[c], c, t, k):
        p = c
        c = nxt[c]
    nxt[p] = k
    nxt[k] = c


@njit(cache=True, inline="always")
def peek(head, next_t, inv_width, b):
    """``(k, b)``: the subsystem with the earliest event and its bucket, searching from the
    current bucket b."""
    mask = head.size - 1
    while True:
        first = head[b & mask]
        if first >= 0 and bucket(inv_width, next_t[first]) <= b:
            return first, b
        b += 1


@njit(cache=True, inline="always")
def successor(head, nxt, next_t, inv_width, k, b):
    """``(k2, b2)``: the event right after k, the earliest event (at the head of bucket b's
    slot), and its bucket. Needs a second event in the queue."""
    c = nxt[k]
    if c >= 0 and bucket(inv_width, next_t[c]) <= b:
        return c, b
    return peek(head, next_t, inv_width, b + 1)


@njit(cache=True, inline="always")
def remove_first(head, tail, nxt, b):
    """Remove the earliest event, the head of bucket b's slot (as found by :func:`peek`)."""
    s = b & (head.size - 1)
    k = head[s]
    head[s] = nxt[k]
    if nxt[k] < 0:
        tail[s] = -1


@njit(cache=True)
def reschedule(q, next_t, k, t):
    """Move the earliest event, k's, to time t (for events run outside the compiled loop)."""
    first, b = peek(q.head, next_t, q.inv_width[0], q.cursor[0])
    assert first == k
    remove_first(q.head, q.tail, q.nxt, b)
    insert(q.head, q.tail, q.nxt, next_t, q.inv_width[0], k, t)
    q.cursor[0] = b


@njit(cache=True)
def _fill(q, next_t, order):
    """Insert every subsystem, in ``order`` (by (t, k): appends stay O(1)); the cursor goes to
    the earliest, ``order[0]`` (not ``next_t.min()``: a reduction compiles for half a second)."""
    q.head[:] = -1
    q.tail[:] = -1
    for k in order:
        insert(q.head, q.tail, q.nxt, next_t, q.inv_width[0], k, next_t[k])
    q.cursor[0] = bucket(q.inv_width[0], next_t[order[0]])


def build(steps, next_t):
    """A queue holding every subsystem k at ``next_t[k]`` (``steps`` are the h_K)."""
    steps = np.asarray(steps, dtype=np.float64)
    inv_width = BUCKETS_PER_EVENT * float(np.sum(1.0 / steps))  # W: see BUCKETS_PER_EVENT
    horizon = float(steps.max()) * inv_width + 2.0
    n_slots = 1 << int(np.ceil(np.log2(min(horizon, MAX_SLOTS))))
    q = Queue(head=np.full(n_slots, -1, np.int64), tail=np.full(n_slots, -1, np.int64),
              nxt=np.full(len(steps), -1, np.int64), cursor=np.zeros(1, np.int64),
              inv_width=np.array([inv_width]))
    next_t = np.ascontiguousarray(next_t, dtype=np.float64)
    # the stable sort in numpy: Numba's mergesort costs 2 s of compilation on a cold cache
    _fill(q, next_t, np.argsort(next_t, kind="mergesort"))
    return q
