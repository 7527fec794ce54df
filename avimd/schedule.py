"""The event queue: an array-based binary min-heap of subsystem ids keyed on (next_t, id).

Keys are unique (one pending event per subsystem and ties broken by id), so the order in which
events leave the heap is fully determined by the keys, whatever the heap's internal layout: runs
split at any time replay the same event sequence, bit for bit.
"""

from numba import njit


@njit(cache=True, inline="always")
def earlier(next_t, a, b):
    """True when subsystem a's next event comes before b's (ties broken by the smaller id)."""
    ta = next_t[a]
    tb = next_t[b]
    return ta < tb or (ta == tb and a < b)


@njit(cache=True)
def sift_down(heap, next_t, i):
    """Restore the heap property below position i (after the key at i grew)."""
    n = heap.size
    item = heap[i]
    while True:
        c = 2 * i + 1
        if c >= n:
            break
        if c + 1 < n and earlier(next_t, heap[c + 1], heap[c]):
            c += 1
        if earlier(next_t, heap[c], item):
            heap[i] = heap[c]
            i = c
        else:
            break
    heap[i] = item


@njit(cache=True)
def heapify(heap, next_t):
    """Arrange ``heap`` (a permutation of subsystem ids) into a heap on ``next_t``."""
    for i in range(heap.size // 2 - 1, -1, -1):
        sift_down(heap, next_t, i)
