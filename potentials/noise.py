"""Counter-based random numbers for stochastic kernels (no state to carry, save or restore).

A draw is a pure function of ``(key, tick, slot)``: the subsystem's key (its seed and place),
its event count and a slot (a particle, or a pair) are hashed with the splitmix64 finaliser
(Steele, Lea and Flood 2014), the way HOOMD-blue and OpenMM's DPD draw per-pair noise. So the
random state of a run *is* its tick counts: ``run(a); run(b)`` equals ``run(a + b)``, a restart
from a checkpoint continues the same sequence, and a pair draws the same number whichever of its
atoms is visited first. Normal deviates come from Marsaglia's polar method on such uniforms.
"""

import math

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_KEY_BITS = 62  # keys are non-negative int64


@njit(cache=True, inline="always")
def mix(z):
    """The splitmix64 finaliser of the uint64 z (a bijection with full avalanche)."""
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def stream(key, tick, slot):
    """The uint64 root of the draws of ``slot`` at event ``tick`` of the subsystem ``key``."""
    z = mix(np.uint64(key) + _GOLDEN * np.uint64(tick + 1))
    return mix(z + _GOLDEN * np.uint64(slot + 1))


@njit(cache=True, inline="always")
def uniform(root, n):
    """The n-th uniform deviate in (0, 1) of a stream (53 random bits, never 0 or 1)."""
    z = mix(root + _GOLDEN * np.uint64(n + 1))
    return (np.float64(z >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def normal_pair(root, n):
    """Two independent standard normal deviates from a stream, by Marsaglia's polar method
    (one log and one square root, no trigonometry; faster than Box-Muller, see
    benchmarks/README.md, "Design measurements"):
    uniform pairs (2u - 1, 2w - 1) from draws n, n + 1, then n + 2, n + 3, ... until one falls
    inside the unit disc (probability pi / 4 each). Returns ``(z0, z1, next n)``."""
    while True:
        a = 2.0 * uniform(root, n) - 1.0
        b = 2.0 * uniform(root, n + 1) - 1.0
        n += 2
        s = a * a + b * b
        if 0.0 < s < 1.0:
            f = math.sqrt(-2.0 * math.log(s) / s)
            return a * f, b * f, n


@njit(cache=True, inline="always")
def normal3(key, tick, slot):
    """Three independent standard normal deviates for ``slot`` at event ``tick``."""
    root = stream(key, tick, slot)
    z0, z1, n = normal_pair(root, 0)
    z2, _, _ = normal_pair(root, n)
    return z0, z1, z2


@njit(cache=True, inline="always")
def normal1(key, tick, slot):
    """One standard normal deviate for ``slot`` at event ``tick``."""
    z, _, _ = normal_pair(stream(key, tick, slot), 0)
    return z


def subsystem_key(seed, k):
    """The key of subsystem number k seeded with ``seed`` (a non-negative int): two subsystems
    of one seed draw independent numbers."""
    m = (1 << 64) - 1

    def finalise(z):
        z = ((z ^ (z >> 30)) * int(_M1)) & m
        z = ((z ^ (z >> 27)) * int(_M2)) & m
        return z ^ (z >> 31)

    z = finalise((int(seed) * int(_GOLDEN) + k + 1) & m)
    return z >> (64 - _KEY_BITS)
