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

from potentials.kernel import image


@njit(cache=True, inline="always")
def bond_vector(x, box, i, j):
    """x_i - x_j as three numbers, minimum image on periodic axes."""
    return image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box)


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


# three-vectors as tuples: no array is allocated per molecule
@njit(cache=True, inline="always")
def _row(x, i):
    return (x[i, 0], x[i, 1], x[i, 2])


@njit(cache=True, inline="always")
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True, inline="always")
def _axpy(s, a, b):
    """s a + b."""
    return (s * a[0] + b[0], s * a[1] + b[1], s * a[2] + b[2])


@njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def _unit(a):
    r = np.sqrt(_dot(a, a))
    return (a[0] / r, a[1] / r, a[2] / r)


@njit(cache=True, inline="always")
def _image(d, box):
    return image(d[0], d[1], d[2], box)


@njit(cache=True, inline="always")
def _solve3(a00, a01, a02, a11, a12, a22, r0, r1, r2):
    """The solution of the symmetric 3x3 system A l = r (Cramer's rule)."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    return ((c00 * r0 + c01 * r1 + c02 * r2) / det, (c01 * r0 + c11 * r1 + c12 * r2) / det,
            (c02 * r0 + c12 * r1 + c22 * r2) / det)


@njit(cache=True, inline="always")
def _along_old_bonds(dx_o, dx_b, dx_c, b0, c0, m_o, m_h):
    """The pair impulses along a water's old bonds (O-H1 b0 = H1 - O, O-H2 c0, H1-H2
    s = c0 - b0) that fit its displacements (dx_o, dx_b, dx_c) best (least squares in the
    three multipliers l): dx_O = -(l0 b0 + l1 c0) / m_o, dx_H1 = (l0 b0 - l2 s) / m_h,
    dx_H2 = (l1 c0 + l2 s) / m_h. Equal and opposite along each bond, so the molecule's
    linear and angular momentum are unchanged to round-off."""
    sv = _sub(c0, b0)
    io2, ih2 = 1.0 / (m_o * m_o), 1.0 / (m_h * m_h)
    l0, l1, l2 = _solve3(_dot(b0, b0) * (io2 + ih2), _dot(b0, c0) * io2, -_dot(b0, sv) * ih2,
                         _dot(c0, c0) * (io2 + ih2), _dot(c0, sv) * ih2, 2.0 * _dot(sv, sv) * ih2,
                         _dot(b0, dx_b) / m_h - _dot(b0, dx_o) / m_o,
                         _dot(c0, dx_c) / m_h - _dot(c0, dx_o) / m_o,
                         (_dot(sv, dx_c) - _dot(sv, dx_b)) / m_h)
    o = _axpy(-l1 / m_o, c0, _axpy(-l0 / m_o, b0, (0.0, 0.0, 0.0)))
    b = _axpy(-l2 / m_h, sv, _axpy(l0 / m_h, b0, (0.0, 0.0, 0.0)))
    c = _axpy(l2 / m_h, sv, _axpy(l1 / m_h, c0, (0.0, 0.0, 0.0)))
    return o, b, c


@njit(cache=True)
def settle(x, ref, v, h, waters, m_o, m_h, d_oh, d_hh, box):
    """SETTLE (Miyamoto and Kollman, J. Comput. Chem. 13, 952, 1992): the closed-form solution
    of :func:`shake`'s problem for rigid three-site water. ``waters`` (m, 3) holds each
    molecule's (O, H, H) indices, ``ref`` the positions at the start of the step (on the
    constraints), ``x`` the drifted ones, corrected in place with v += dx / h. The centre of
    mass of each molecule is kept; the displacements are those a fully converged SHAKE makes,
    applied as pair impulses along the old bonds (:func:`_along_old_bonds`), so that no
    round-off of the absolute positions reaches the momenta."""
    wohh = m_o + 2.0 * m_h
    rc = 0.5 * d_hh
    height = np.sqrt(d_oh * d_oh - rc * rc)
    ra = 2.0 * m_h * height / wohh
    rb = height - ra
    for w in range(waters.shape[0]):
        o, b, c = waters[w, 0], waters[w, 1], waters[w, 2]
        xo = _row(x, o)
        b0 = _image(_sub(_row(ref, b), _row(ref, o)), box)  # the old bond vectors
        c0 = _image(_sub(_row(ref, c), _row(ref, o)), box)
        b1r = _image(_sub(_row(x, b), xo), box)
        c1r = _image(_sub(_row(x, c), xo), box)
        f = m_h / wohh
        com_rel = (f * (b1r[0] + c1r[0]), f * (b1r[1] + c1r[1]), f * (b1r[2] + c1r[2]))
        a1, b1, c1 = _sub((0.0, 0.0, 0.0), com_rel), _sub(b1r, com_rel), _sub(c1r, com_rel)
        # a frame with z normal to the old plane and x normal to z and the new oxygen
        zax = _cross(b0, c0)
        xax = _cross(a1, zax)
        yax = _unit(_cross(zax, xax))
        zax, xax = _unit(zax), _unit(xax)
        xb0d, yb0d = _dot(xax, b0), _dot(yax, b0)
        xc0d, yc0d = _dot(xax, c0), _dot(yax, c0)
        za1d = _dot(zax, a1)
        xb1d, yb1d, zb1d = _dot(xax, b1), _dot(yax, b1), _dot(zax, b1)
        xc1d, yc1d, zc1d = _dot(xax, c1), _dot(yax, c1), _dot(zax, c1)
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
        # the new positions about the centre of mass, in the frame above
        new_o = _frame(xax, yax, zax, -ya2d * sinthe, ya2d * costhe, za1d)
        new_b = _frame(xax, yax, zax, xb2d * costhe - yb2d * sinthe,
                       xb2d * sinthe + yb2d * costhe, zb1d)
        new_c = _frame(xax, yax, zax, -xb2d * costhe - yc2d * sinthe,
                       -xb2d * sinthe + yc2d * costhe, zc1d)
        # each atom's displacement, measured from the drifted oxygen (its images' own)
        dx_o = _axpy(1.0, com_rel, new_o)
        dx_b = _sub(_axpy(1.0, com_rel, new_b), b1r)
        dx_c = _sub(_axpy(1.0, com_rel, new_c), c1r)
        dx_o, dx_b, dx_c = _along_old_bonds(dx_o, dx_b, dx_c, b0, c0, m_o, m_h)
        for a, d in ((o, dx_o), (b, dx_b), (c, dx_c)):
            for k in range(3):
                x[a, k] += d[k]
                v[a, k] += d[k] / h


@njit(cache=True, inline="always")
def _frame(xax, yax, zax, lx, ly, lz):
    return (lx * xax[0] + ly * yax[0] + lz * zax[0], lx * xax[1] + ly * yax[1] + lz * zax[1],
            lx * xax[2] + ly * yax[2] + lz * zax[2])


@njit(cache=True, inline="always")
def _coupling(pairs, inv_m, c, e):
    """How constraint e's impulse along its bond moves constraint c's relative velocity."""
    i, j, k, l = pairs[c, 0], pairs[c, 1], pairs[e, 0], pairs[e, 1]
    return ((inv_m[i] if i == k else 0.0) - (inv_m[i] if i == l else 0.0)
            - (inv_m[j] if j == k else 0.0) + (inv_m[j] if j == l else 0.0))


@njit(cache=True)
def rattle_velocities3(x, v, pairs, inv_m, box):
    """:func:`rattle_velocities` for exactly three independent constraints (rigid water, a
    rigid triangle) in closed form: one 3x3 solve of (G M^-1 G^T) mu = G v, exact to
    round-off, no sweeps."""
    g = (bond_vector(x, box, pairs[0, 0], pairs[0, 1]),
         bond_vector(x, box, pairs[1, 0], pairs[1, 1]),
         bond_vector(x, box, pairs[2, 0], pairs[2, 1]))
    r = [0.0, 0.0, 0.0]
    for c in range(3):
        i, j = pairs[c, 0], pairs[c, 1]
        r[c] = _dot(g[c], _sub(_row(v, i), _row(v, j)))
    mu = _solve3(_coupling(pairs, inv_m, 0, 0) * _dot(g[0], g[0]),
                 _coupling(pairs, inv_m, 0, 1) * _dot(g[0], g[1]),
                 _coupling(pairs, inv_m, 0, 2) * _dot(g[0], g[2]),
                 _coupling(pairs, inv_m, 1, 1) * _dot(g[1], g[1]),
                 _coupling(pairs, inv_m, 1, 2) * _dot(g[1], g[2]),
                 _coupling(pairs, inv_m, 2, 2) * _dot(g[2], g[2]), r[0], r[1], r[2])
    for c in range(3):
        i, j = pairs[c, 0], pairs[c, 1]
        for d in range(3):
            v[i, d] -= inv_m[i] * mu[c] * g[c][d]
            v[j, d] += inv_m[j] * mu[c] * g[c][d]


@njit(cache=True)
def tangent_solve(x, v, pairs, inv_m, box):
    """The tangent projection by one linear solve, (G M^-1 G^T) mu = G v, v -= M^-1 G^T mu:
    the fallback where RATTLE's sweeps converge slowly (the constraints are independent, which
    avimd.holonomic.build checks, so the matrix is positive definite)."""
    m = pairs.shape[0]
    g = np.empty((m, 3))
    for c in range(m):
        g[c, 0], g[c, 1], g[c, 2] = bond_vector(x, box, pairs[c, 0], pairs[c, 1])
    a = np.zeros((m, m))
    rhs = np.zeros(m)
    for c in range(m):
        i, j = pairs[c, 0], pairs[c, 1]
        for d in range(3):
            rhs[c] += g[c, d] * (v[i, d] - v[j, d])
        for e in range(m):
            w = _coupling(pairs, inv_m, c, e)
            if w != 0.0:
                a[c, e] = w * (g[c, 0] * g[e, 0] + g[c, 1] * g[e, 1] + g[c, 2] * g[e, 2])
    mu = np.linalg.solve(a, rhs)
    for c in range(m):
        i, j = pairs[c, 0], pairs[c, 1]
        for d in range(3):
            v[i, d] -= inv_m[i] * mu[c] * g[c, d]
            v[j, d] += inv_m[j] * mu[c] * g[c, d]
