"""The integrator's state, as one documented, read-only object (:attr:`Simulation.state`).

This is the raw AVI state, not the synchronized one that ``get_positions()`` and
``get_velocities()`` report: every particle sits at its own clock, and the velocities are the
piecewise-constant AVI velocities (those the discrete Noether theorem conserves). Together with
the subsystems it determines the run bit for bit: checkpoints store exactly these fields.
"""

from typing import NamedTuple

import numpy as np


class State(NamedTuple):
    """The integrator's state at :attr:`time` (read-only views; copy to keep them).

    Attributes
    ----------
    time : float
        Simulated time [ASE time units].
    positions : (n, 3) float64
        x_a at particle a's clock t_a [Å] (x_a(t) = x_a + v_a (t - t_a) on its straight path).
    velocities : (n, 3) float64
        AVI velocities v_a [Å / ASE time] (every impulse up to the particle's last event).
    clocks : (n,) float64
        t_a, each particle's last event time [ASE time].
    ticks : (K,) int64
        j_K, each subsystem's event count: its next event is at (j_K + phase_K) h_K.
    next_times : (K,) float64
        (j_K + phase_K) h_K, the pending event of each subsystem (the queue's keys).
    keys : (K,) int64
        Each subsystem's random key (from its seed and place, :mod:`potentials.noise`). The
        random state of a stochastic subsystem is its key and tick count: the noise of event j
        is a function of them, so nothing else needs saving to continue bit for bit.
    work : (K,) float64
        Each forcing subsystem's work on its particles so far [eV] (0 for the others).
    """

    time: float
    positions: np.ndarray
    velocities: np.ndarray
    clocks: np.ndarray
    ticks: np.ndarray
    next_times: np.ndarray
    keys: np.ndarray
    work: np.ndarray


def read_only(a):
    """A read-only view of ``a``."""
    v = a.view()
    v.flags.writeable = False
    return v
