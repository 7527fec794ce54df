"""The event queue: an array-based binary min-heap of (time, subsystem id) keys.

The keys live in the heap arrays themselves (``heap_t``, ``heap_k``), not behind an index, so a
sift touches contiguous memory. Keys are unique (one pending event per subsystem, ties broken by
the smaller id), so the order in which events leave the heap is fully determined by the keys,
whatever the heap's internal layout: runs split at any time replay the same event sequence.
"""

from numba import njit


@njit(cache=True, inline="always")
def earlier(ta, ka, tb, kb):
    """True when the event (ta, ka) comes before (tb, kb)."""
    return ta < tb or (ta == tb and ka < kb)


@njit(cache=True, inline="always")
def sift_down(heap_t, heap_k, i, t, k):
    """Place the key (t, k) at position i and sift it down to restore the heap property."""
    n = heap_t.size
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and earlier(heap_t[c + 1], heap_k[c + 1], heap_t[c], heap_k[c]):
            c += 1
        if earlier(heap_t[c], heap_k[c], t, k):
            heap_t[i] = heap_t[c]
            heap_k[i] = heap_k[c]
            i = c
        else:
            break
    heap_t[i] = t
    heap_k[i] = k


@njit(cache=True)
def heapify(heap_t, heap_k):
    """Arrange the keys (heap_t[i], heap_k[i]) into a heap in place."""
    for i in range(heap_t.size // 2 - 1, -1, -1):
        sift_down(heap_t, heap_k, i, heap_t[i], heap_k[i])
