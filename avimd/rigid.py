"""Free rigid-body flights on SO(3): the building blocks of rigid molecules in the AVI
(:mod:`avimd.clusters` flies avimd.RigidBodies with them between events).

A body has a diagonal inertia tensor I = diag(I1, I2, I3) [amu Å²] in its principal frame, an
orientation (a unit quaternion q = (q0, q1, q2, q3), scalar first, or a rotation matrix Q, both
mapping body to space coordinates: x_space = Q x_body) and its angular momentum. Between the
events that kick it (torque kicks, M_body += w tau_body), a body follows the free rigid-body
flow, integrated here in one of two ways:

* :func:`no_squish_free` (Miller, Eleftheriou, Pattnaik, Ndirango, Newns and Martyna, J. Chem.
  Phys. 116, 8649, 2002), the splitting R3(h/2) R2(h/2) R1(h) R2(h/2) R3(h/2) of the free
  rotor into exact rotations about the body axes, on the quaternion and its conjugate
  4-momentum p = 2 S(q) (0, M). Explicit, norm-preserving, symplectic, time-reversible, as
  LAMMPS's ``MathExtra::no_squish_rotate`` (fix rigid/nve).
* :func:`moser_veselov_free`, the discrete rigid body of Moser and Veselov (Commun. Math. Phys.
  139, 217, 1991) from the discrete Lagrangian L_d = tr((F - 1) J_d) / h with F = Q_k^T Q_{k+1}
  and J_d = tr(I)/2 - I: h Pi^ = F J_d - J_d F^T is solved for F (Newton on its Cayley
  parameter, as Lee, Leok and McClamroch, Comput. Methods Appl. Mech. Eng. 196, 2907, 2007),
  then Q <- Q F and Pi <- F^T Pi. Implicit, symplectic, momentum and energy preserving.

Both conserve the spatial angular momentum Q M exactly (so the Casimir |M|), up to round-off,
and both are second order. NO_SQUISH keeps the energy within a bounded error; Moser-Veselov
keeps it exactly: its orbits are the exact polhodes, run through at a slightly different rate
(McLachlan and Zanna, Found. Comput. Math. 5, 87, 2005; examples/polhodes.py shows both). P_k q = q (x) e_k is the
quaternion product with the k-th body axis: a rotation by angle phi about body axis k maps q to
cos(phi/2) q + sin(phi/2) P_k q.
"""

import math

import numpy as np
from numba import njit


@njit(cache=True)
def quaternion_matrix(q):
    """The rotation matrix (body to space) of the unit quaternion q = (q0, q1, q2, q3)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out = np.empty((3, 3))
    out[0, 0] = w * w + x * x - y * y - z * z
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = w * w - x * x + y * y - z * z
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = w * w - x * x - y * y + z * z
    return out


@njit(cache=True, inline="always")
def _permuted(k, a):
    """P_k a (k = 1, 2, 3): the quaternion product a (x) e_k."""
    out = np.empty(4)
    if k == 1:
        out[0], out[1], out[2], out[3] = -a[1], a[0], a[3], -a[2]
    elif k == 2:
        out[0], out[1], out[2], out[3] = -a[2], -a[3], a[0], a[1]
    else:
        out[0], out[1], out[2], out[3] = -a[3], a[2], -a[1], a[0]
    return out


@njit(cache=True)
def body_momentum(q, p):
    """The body angular momentum M_k = (p . P_k q) / 2 [amu Å² / ASE time] of (q, p)."""
    out = np.empty(3)
    for k in range(1, 4):
        out[k - 1] = 0.5 * np.dot(p, _permuted(k, q))
    return out


@njit(cache=True)
def conjugate_momentum(q, m_body):
    """The NO_SQUISH 4-momentum p = 2 S(q) (0, M) = 2 sum_k M_k P_k q of a body angular
    momentum M."""
    p = np.zeros(4)
    for k in range(1, 4):
        p += 2.0 * m_body[k - 1] * _permuted(k, q)
    return p


@njit(cache=True, inline="always")
def _rotate(k, q, p, inertia, h):
    """R_k(h): the exact flow of M_k^2 / (2 I_k), a rotation about body axis k."""
    kq = _permuted(k, q)
    kp = _permuted(k, p)
    zeta = 0.0 if inertia[k - 1] == 0.0 else h * np.dot(p, kq) / (4.0 * inertia[k - 1])
    c, s = math.cos(zeta), math.sin(zeta)
    for i in range(4):
        q[i], p[i] = c * q[i] + s * kq[i], c * p[i] + s * kp[i]


@njit(cache=True)
def no_squish_free(q, p, inertia, h):
    """Advance (q, p) in place by the free flight of step h: R3(h/2) R2(h/2) R1(h) R2(h/2)
    R3(h/2). An axis of zero inertia (a linear body) does not rotate about itself."""
    _rotate(3, q, p, inertia, 0.5 * h)
    _rotate(2, q, p, inertia, 0.5 * h)
    _rotate(1, q, p, inertia, h)
    _rotate(2, q, p, inertia, 0.5 * h)
    _rotate(3, q, p, inertia, 0.5 * h)


@njit(cache=True, inline="always")
def _hat(v):
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2] = -v[2], v[1]
    out[1, 0], out[1, 2] = v[2], -v[0]
    out[2, 0], out[2, 1] = -v[1], v[0]
    return out


@njit(cache=True)
def cayley(f):
    """The rotation (1 + f^)(1 - f^)^-1 of the Cayley parameter f (a rotation by 2 atan|f|
    about f)."""
    eye = np.eye(3)
    return (eye + _hat(f)) @ np.linalg.inv(eye - _hat(f))


@njit(cache=True)
def moser_veselov_free(rot, pi_body, inertia, h, tol=1e-14, max_iter=50):
    """Advance the orientation ``rot`` (3x3, body to space) and the body angular momentum
    ``pi_body`` in place by one step h of the discrete rigid body. Returns the Newton
    iterations taken, or -1 when they did not converge (nothing is changed then).

    The step's F solves h Pi^ = F J_d - J_d F^T, J_d = tr(I)/2 - I; with F = cayley(f) that is
    G(f) = h Pi + h Pi x f + (h Pi . f) f - 2 I f = 0 (I the inertia tensor)."""
    g = h * pi_body
    inert = np.diag(inertia)
    f = np.zeros(3)
    for i in range(3):  # the explicit first guess, exact to first order
        f[i] = 0.0 if inertia[i] == 0.0 else g[i] / (2.0 * inertia[i])
    scale = max(np.abs(g).max(), 1e-300)
    for it in range(1, max_iter + 1):
        resid = g + np.cross(g, f) + np.dot(g, f) * f - 2.0 * inert @ f
        if np.abs(resid).max() <= tol * scale:
            step = cayley(f)
            rot[:, :] = rot @ step
            pi_body[:] = step.T @ pi_body
            return it
        jac = _hat(g) + np.dot(g, f) * np.eye(3) + np.outer(f, g) - 2.0 * inert
        f = f - np.linalg.solve(jac, resid)
    return -1


def principal_frame(positions, masses):
    """(centre of mass [Å], principal moments I1 <= I2 <= I3 [amu Å²], rotation Q (body to
    space, det +1), body coordinates (n, 3)) of a group of atoms."""
    x = np.asarray(positions, dtype=np.float64)
    m = np.asarray(masses, dtype=np.float64)
    com = m @ x / m.sum()
    d = x - com
    tensor = np.einsum("a,ab,ac->bc", m, d, d)
    tensor = np.trace(tensor) * np.eye(3) - tensor
    moments, axes = np.linalg.eigh(tensor)
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return com, moments, axes, d @ axes


def matrix_quaternion(rot):
    """The unit quaternion (scalar first, q0 >= 0) of a rotation matrix (Shepperd's method)."""
    a = np.asarray(rot, dtype=np.float64)
    tr = np.trace(a)
    cands = np.array([tr, a[0, 0], a[1, 1], a[2, 2]])
    i = int(np.argmax(cands))
    q = np.empty(4)
    if i == 0:
        s = math.sqrt(1.0 + tr) * 2.0
        q[:] = (0.25 * s, (a[2, 1] - a[1, 2]) / s, (a[0, 2] - a[2, 0]) / s,
                (a[1, 0] - a[0, 1]) / s)
    elif i == 1:
        s = math.sqrt(1.0 + a[0, 0] - a[1, 1] - a[2, 2]) * 2.0
        q[:] = ((a[2, 1] - a[1, 2]) / s, 0.25 * s, (a[0, 1] + a[1, 0]) / s,
                (a[0, 2] + a[2, 0]) / s)
    elif i == 2:
        s = math.sqrt(1.0 + a[1, 1] - a[0, 0] - a[2, 2]) * 2.0
        q[:] = ((a[0, 2] - a[2, 0]) / s, (a[0, 1] + a[1, 0]) / s, 0.25 * s,
                (a[1, 2] + a[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + a[2, 2] - a[0, 0] - a[1, 1]) * 2.0
        q[:] = ((a[1, 0] - a[0, 1]) / s, (a[0, 2] + a[2, 0]) / s, (a[1, 2] + a[2, 1]) / s,
                0.25 * s)
    return q if q[0] >= 0 else -q
