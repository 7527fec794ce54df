"""Holonomic bond constraints |x_i - x_j| = d_ij: the SHAKE position projection, its closed form
SETTLE for rigid water, and the RATTLE velocity projection (Andersen, J. Comput. Phys. 52, 24,
1983), the building blocks of constrained molecules in the AVI (:mod:`avimd.clusters` uses them in
the event loop).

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
def bond_vector(x, box, i, j):
    """x_i - x_j as three numbers, minimum image on periodic axes."""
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
            rx, ry, rz = bond_vector(x, box, i, j)
            diff = d2 - (rx * rx + ry * ry + rz * rz)
            if abs(diff) > 2.0 * tol * d2:
                done = False
                sx, sy, sz = bond_vector(ref, box, i, j)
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
    largest relative speed of a pair at the start of the sweep, so that a large normal part
    of the input does not loosen the test); returns the sweeps taken, or -1 without
    convergence."""
    for sweep in range(1, max_iter + 1):
        scale = 0.0
        for c in range(pairs.shape[0]):
            i, j = pairs[c, 0], pairs[c, 1]
            for d in range(3):
                scale = max(scale, abs(v[i, d] - v[j, d]))
        done = True
        for c in range(pairs.shape[0]):
            i, j = pairs[c, 0], pairs[c, 1]
            rx, ry, rz = bond_vector(x, box, i, j)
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


@njit(cache=True, inline="always")
def _image(d, box):
    out = np.empty(3)
    for k in range(3):
        out[k] = minimum_image(d[k], box[k])
    return out


@njit(cache=True)
def _along_old_bonds(dx, b0, c0, m_o, m_h):
    """Replace the displacements dx (O, H1, H2) of a water by the pair impulses along its old
    bonds (O-H1 b0 = H1 - O, O-H2 c0, H1-H2 c0 - b0) that fit them best (least squares in
    the multipliers): equal and opposite along each bond, so the molecule's linear and
    angular momentum are unchanged to round-off."""
    s = (b0, c0, c0 - b0)
    # dx_O = -(l0 b0 + l1 c0) / m_o, dx_H1 = (l0 b0 - l2 s2) / m_h, dx_H2 = (l1 c0 + l2 s2) / m_h
    cols = np.zeros((9, 3))
    for d in range(3):
        cols[d, 0], cols[d, 1] = -b0[d] / m_o, -c0[d] / m_o
        cols[3 + d, 0], cols[3 + d, 2] = b0[d] / m_h, -s[2][d] / m_h
        cols[6 + d, 1], cols[6 + d, 2] = c0[d] / m_h, s[2][d] / m_h
    lam = np.linalg.solve(cols.T @ cols, cols.T @ dx.ravel())
    out = cols @ lam
    for i in range(3):
        for d in range(3):
            dx[i, d] = out[3 * i + d]


@njit(cache=True)
def settle(x, ref, v, h, waters, m_o, m_h, d_oh, d_hh, box):
    """SETTLE (Miyamoto and Kollman, J. Comput. Chem. 13, 952, 1992): the closed-form solution
    of :func:`shake`'s problem for rigid three-site water. ``waters`` (m, 3) holds each
    molecule's (O, H, H) indices, ``ref`` the positions at the start of the step (on the
    constraints), ``x`` the drifted ones, corrected in place with v += dx / h. The centre of
    mass of each molecule is kept; the displacements are those a fully converged SHAKE makes."""
    wohh = m_o + 2.0 * m_h
    rc = 0.5 * d_hh
    height = np.sqrt(d_oh * d_oh - rc * rc)
    ra = 2.0 * m_h * height / wohh
    rb = height - ra
    for w in range(waters.shape[0]):
        o, b, c = waters[w, 0], waters[w, 1], waters[w, 2]
        b0 = _image(ref[b] - ref[o], box)  # the old bond vectors
        c0 = _image(ref[c] - ref[o], box)
        b1r = _image(x[b] - x[o], box)
        c1r = _image(x[c] - x[o], box)
        com_rel = m_h * (b1r + c1r) / wohh  # from the oxygen
        com = x[o] + com_rel
        a1, b1, c1 = -com_rel, b1r - com_rel, c1r - com_rel
        # a frame with z normal to the old plane and x normal to z and the new oxygen
        zax = np.cross(b0, c0)
        xax = np.cross(a1, zax)
        yax = np.cross(zax, xax)
        zax /= np.linalg.norm(zax)
        xax /= np.linalg.norm(xax)
        yax /= np.linalg.norm(yax)
        xb0d, yb0d = np.dot(xax, b0), np.dot(yax, b0)
        xc0d, yc0d = np.dot(xax, c0), np.dot(yax, c0)
        za1d = np.dot(zax, a1)
        xb1d, yb1d, zb1d = np.dot(xax, b1), np.dot(yax, b1), np.dot(zax, b1)
        xc1d, yc1d, zc1d = np.dot(xax, c1), np.dot(yax, c1), np.dot(zax, c1)
        sinphi = za1d / ra
        cosphi = np.sqrt(1.0 - sinphi * sinphi)
        sinpsi = (zb1d - zc1d) / (2.0 * rc * cosphi)
        cospsi = np.sqrt(1.0 - sinpsi * sinpsi)
        ya2d = ra * cosphi
        xb2d = -rc * cospsi
        t1 = -rb * cosphi
        t2 = rc * sinpsi * sinphi
        yb2d = t1 - t2
        yc2d = t1 + t2
        alpa = xb2d * (xb0d - xc0d) + yb0d * yb2d + yc0d * yc2d
        beta = xb2d * (yc0d - yb0d) + xb0d * yb2d + xc0d * yc2d
        gama = xb0d * yb1d - xb1d * yb0d + xc0d * yc1d - xc1d * yc0d
        al2be2 = alpa * alpa + beta * beta
        sinthe = (alpa * gama - beta * np.sqrt(al2be2 - gama * gama)) / al2be2
        costhe = np.sqrt(1.0 - sinthe * sinthe)
        local = ((o, -ya2d * sinthe, ya2d * costhe, za1d),
                 (b, xb2d * costhe - yb2d * sinthe, xb2d * sinthe + yb2d * costhe, zb1d),
                 (c, -xb2d * costhe - yc2d * sinthe, -xb2d * sinthe + yc2d * costhe, zc1d))
        dx = np.empty((3, 3))
        for i, (a, lx, ly, lz) in enumerate(local):
            dx[i] = _image(com + lx * xax + ly * yax + lz * zax - x[a], box)
        # as impulses along the old bonds (what SETTLE's displacements are, exactly): then no
        # round-off of the absolute positions above reaches the momenta
        _along_old_bonds(dx, b0, c0, m_o, m_h)
        for i, a in enumerate((o, b, c)):
            x[a] += dx[i]
            v[a] += dx[i] / h
