"""The calendar event queue against a plain heapq of (t, k) keys."""

import heapq

import numpy as np
import pytest
from numba import njit

from avimd import schedule


@njit(cache=True)
def _pop_order(q, next_t, steps, j, n_events):
    order = np.empty(n_events, np.int64)
    times = np.empty(n_events)
    b = q.cursor[0]
    for e in range(n_events):
        k, b = schedule.peek(q.head, next_t, q.inv_width[0], b)
        order[e] = k
        times[e] = next_t[k]
        schedule.remove_first(q.head, q.tail, q.nxt, b)
        j[k] += 1
        schedule.insert(q.head, q.tail, q.nxt, next_t, q.inv_width[0], k, j[k] * steps[k])
    q.cursor[0] = b
    return order, times


def _reference(steps, n_events):
    heap = [(0.0, k) for k in range(len(steps))]
    heapq.heapify(heap)
    j = np.zeros(len(steps), np.int64)
    order, times = [], []
    for _ in range(n_events):
        t, k = heapq.heappop(heap)
        order.append(k)
        times.append(t)
        j[k] += 1
        heapq.heappush(heap, (j[k] * steps[k], k))
    return np.array(order), np.array(times)


rng = np.random.default_rng(3)
CASES = {
    "distinct": 0.2 + 0.3 * rng.random(500),
    "equal (ties by id)": np.full(64, 0.37),
    "commensurate": np.array([0.1, 0.2, 0.4, 0.1, 0.8, 0.2]),
    "irrational": np.array([1.0, np.sqrt(2.0), np.pi, np.e]),
    "1 : 1e9 (capped ring)": np.concatenate([np.full(50, 1e-3), [1e6], 1e-3 * (1 + rng.random(20))]),
    "one subsystem": np.array([0.25]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_events_leave_in_exact_time_then_id_order(name):
    steps = CASES[name]
    n_events = 4000
    next_t = np.zeros(steps.size)
    q = schedule.build(steps, next_t)
    order, times = _pop_order(q, next_t, steps, np.zeros(steps.size, np.int64), n_events)
    ref_order, ref_times = _reference(steps, n_events)
    assert np.array_equal(times, ref_times)
    assert np.array_equal(order, ref_order)


def test_a_queue_rebuilt_mid_run_continues_the_same_sequence():
    steps = CASES["distinct"]
    next_t = np.zeros(steps.size)
    q = schedule.build(steps, next_t)
    j = np.zeros(steps.size, np.int64)
    first, _ = _pop_order(q, next_t, steps, j, 1500)
    rebuilt_t = j * steps  # what a checkpoint restores
    assert np.array_equal(rebuilt_t, next_t)
    q2 = schedule.build(steps, rebuilt_t)
    rest, _ = _pop_order(q2, rebuilt_t, steps, j, 1500)
    ref, _ = _reference(steps, 3000)
    assert np.array_equal(np.concatenate([first, rest]), ref)
