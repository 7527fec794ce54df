"""Holonomic bond constraints |x_i - x_j| = d_ij: the SHAKE position projection and the RATTLE
velocity projection (Andersen, J. Comput. Phys. 52, 24, 1983), the building blocks of
constrained molecules in the AVI (not yet wired into the event loop).

RATTLE is velocity Verlet with Lagrange multipliers, a constrained variational integrator
(symplectic on the constraint manifold: Leimkuhler and Skeel, J. Comput. Phys. 112, 117, 1994).
After the drift the positions are projected back onto the manifold along the bond vectors of
the start of the step (:func:`shake`: the constraint force -G(x_k)^T lambda); after the kick the
velocities are projected onto its tangent space along the current bond vectors
(:func:`rattle_velocities`). Every correction is a pair of equal and opposite impulses along a
bond: the linear momentum is unchanged, and so, the velocity correction being central, is the
angular momentum of an open system.

Separations use the minimum image on periodic axes (box > 0).
"""

import numpy as np
from numba import njit

from potentials.kernel import minimum_image


@njit(cache=True, inline="always")
def _bond(x, box, i, j):
    return (minimum_image(x[i, 0] - x[j, 0], box[0]), minimum_image(x[i, 1] - x[j, 1], box[1]),
            minimum_image(x[i, 2] - x[j, 2], box[2]))


@njit(cache=True)
def shake(x, ref, v, h, pairs, lengths, inv_m, box, tol=1e-10, max_iter=500):
    """Project the positions ``x`` (drifted from ``ref``) onto |x_i - x_j| = d for every pair,
    moving each pair along its bond vector in ``ref`` (Ryckaert, Ciccotti and Berendsen 1977),
    and add the correction over h to the velocities ``v`` (v += dx / h). Iterates until every
    relative error | |r|^2 / d^2 - 1 | / 2 is below ``tol``; returns the sweeps taken, or -1
    without convergence."""
    for sweep in range(1, max_iter + 1):
        done = True
        for c in range(pairs.shape[0]):
            i, j = pairs[c, 0], pairs[c, 1]
            d2 = lengths[c] * lengths[c]
            rx, ry, rz = _bond(x, box, i, j)
            diff = d2 - (rx * rx + ry * ry + rz * rz)
            if abs(diff) > 2.0 * tol * d2:
                done = False
                sx, sy, sz = _bond(ref, box, i, j)
                w = inv_m[i] + inv_m[j]
                dot = rx * sx + ry * sy + rz * sz
                if dot <= 0.0 or w == 0.0:
                    return -1  # the bond turned by 90 degrees or more in one step
                g = diff / (2.0 * w * dot)
                for d, s in ((0, sx), (1, sy), (2, sz)):
                    x[i, d] += g * inv_m[i] * s
                    x[j, d] -= g * inv_m[j] * s
                    v[i, d] += g * inv_m[i] * s / h
                    v[j, d] -= g * inv_m[j] * s / h
        if done:
            return sweep
    return -1


@njit(cache=True)
def rattle_velocities(x, v, pairs, inv_m, box, tol=1e-10, max_iter=500):
    """Remove from ``v`` every pair's relative velocity along its bond, so that
    (x_i - x_j) . (v_i - v_j) = 0 for each constraint to ``tol`` (relative to |r| times the
    largest relative speed seen); returns the sweeps taken, or -1 without convergence."""
    scale = 0.0
    for c in range(pairs.shape[0]):
        i, j = pairs[c, 0], pairs[c, 1]
        for d in range(3):
            scale = max(scale, abs(v[i, d] - v[j, d]))
    for sweep in range(1, max_iter + 1):
        done = True
        for c in range(pairs.shape[0]):
            i, j = pairs[c, 0], pairs[c, 1]
            rx, ry, rz = _bond(x, box, i, j)
            r2 = rx * rx + ry * ry + rz * rz
            rv = rx * (v[i, 0] - v[j, 0]) + ry * (v[i, 1] - v[j, 1]) + rz * (v[i, 2] - v[j, 2])
            if abs(rv) > tol * np.sqrt(r2) * scale:
                done = False
                w = inv_m[i] + inv_m[j]
                if w == 0.0:
                    return -1
                k = rv / (r2 * w)
                for d, s in ((0, rx), (1, ry), (2, rz)):
                    v[i, d] -= k * inv_m[i] * s
                    v[j, d] += k * inv_m[j] * s
        if done:
            return sweep
    return -1
