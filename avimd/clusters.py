"""Units of drift: constrained clusters and rigid bodies inside the asynchronous event loop.

Without constraints the unit of drift is the particle: an event drifts each particle of its
subsystem on its straight path. A **cluster** (the atoms joined by bond constraints, a rigid
three-site water, a rigid body) moves only as a whole. An event of subsystem K therefore

1. drifts every cluster touching K's particles to the event time t, as a whole, on the
   constrained free flight (the cluster's atoms share one clock):

   * bond constraints (RATTLE): x' = x + dt v, projected back onto |x_i - x_j| = d_ij along the
     bond vectors of x (SHAKE, :func:`avimd.constraints.shake`), with v' = (x' - x) / dt;
   * rigid water (SETTLE): the same projection in closed form (:func:`avimd.constraints.settle`);
   * a rigid body: its centre of mass on its straight line and its orientation by the free
     rigid-body flow (NO_SQUISH or Moser-Veselov, :mod:`avimd.rigid`), the atoms at
     X + Q b_a with velocities V + w x (x_a - X);
   * an atom confined to a plane or a line, or with Cartesian components held (ASE's
     FixedPlane, FixedLine, FixCartesian: :class:`avimd.holonomic.LinearConstraints`): its
     straight line, less the displacement along its forbidden directions n (ASE's own
     adjust_positions);

2. applies K's kick (or velocity update) to its particles as usual;
3. projects the velocities of every cluster it touched onto the constraint manifold's tangent
   space, the M-orthogonal projection: RATTLE's second multiplier for bonds
   (:func:`avimd.constraints.rattle_velocities`); for a rigid body its linear and angular
   momentum taken from the kicked atoms (P = sum m v, L = sum m (x - X) x v: the force and
   torque kick) and the atoms' velocities set back to the rigid ones; for a confined atom
   v - sum (v . n) n over its orthonormal forbidden directions.

**As a constrained variational integrator** (Lew's thesis, chapter 7; Marsden and West 2001,
section 3.5). Take the AVI's discrete action: kinetic terms m |x_a^{i+1} - x_a^i|^2 / (2 dt)
over each particle's own time intervals, minus h_K V_K at each event of K. Add a Lagrange
multiplier term lambda . g(x) for the constraints g(x) = 0 of each cluster, wherever the
cluster's configuration is a node of the discrete path. All of a cluster's atoms must then
share their nodes: a constraint couples their positions at one time, so the cluster drifts as
one. Varying the action gives the discrete Euler-Lagrange equations. At a node of the cluster
at time t they read

    p^+ = p^- - h_K grad V_K - G(x)^T mu,      g(x) = 0,

with p^- = M (x - x_prev) / dt_prev and p^+ = M (x_next - x) / dt_next. The multiplier
splits in two. The part that puts x_next on the manifold is SHAKE's, applied along G(x), the
old bond vectors. The part that makes p^+ tangent, G(x) M^-1 p^+ = 0 (the hidden constraint,
as in RATTLE's position-momentum form), is the projection after the kick. This is RATTLE with
asynchronous kicks, symplectic on the constraint manifold (tests/test_constrained_dynamics.py
checks that at sync points). For a rigid body the constraints are the body's distances. Its
free flight between nodes is then the discrete rigid body: exactly, for Moser-Veselov (equal
to RATTLE on the distance constraints), or its NO_SQUISH splitting.

Each correction of a molecule is an internal force (a central pair impulse, or a rigid body's
own reaction), so the linear and angular momenta of invariant potentials are conserved to
round-off for any steps. A confined atom's is not (a wall's reaction: the simulation marks the
momenta not conserved). Since the projection is linear at fixed positions, two events at
one time project as one: with a single step this is velocity Verlet with RATTLE (SHAKE
positions, RATTLE velocities) and, for rigid bodies, LAMMPS's ``fix rigid/nve`` splitting
(half kicks of P and L around a NO_SQUISH flight).

Where it differs from r-RESPA RATTLE: LAMMPS's ``fix rattle`` under ``run_style respa``
constrains at every level of the nested loop and OpenMM's MTS integrators only around the
innermost step; here there are no levels, and the constraint is enforced wherever the cluster
is touched: the positions at every drift (any event of any subsystem acting on one of its
atoms) and the velocities after every kick or velocity update.
"""

import math
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, types

from potentials import linkage

from ._borrowed import borrow
from .constraints import rattle_velocities, rattle_velocities3, settle, shake, tangent_solve
from .rigid import conjugate_momentum, no_squish_free, moser_veselov_free, quaternion_matrix

#: ``Clusters.kind`` values.
RATTLE = 0  # bond constraints
SETTLE = 1  # rigid three-site water (O, H, H): pairs O-H, O-H, H-H
NO_SQUISH = 2  # rigid body, NO_SQUISH free flight
MOSER_VESELOV = 3  # rigid body, Moser-Veselov free flight
LINEAR = 4  # one atom confined to a plane or a line (forbidden directions in ``normals``)

#: Sweeps SHAKE and RATTLE may take before a cluster counts as failed.
MAX_SWEEPS = 1000

#: Status of :func:`drift_clusters` and of a cluster's flight (:func:`_flight`).
OK = 0
NOT_CONVERGED = 1
TOO_FAR = 2

_WATER = np.array([[0, 1, 2]], np.int64)


class Clusters(NamedTuple):
    """Every cluster of a simulation, flattened (``atom_ptr``, ``con_ptr`` and ``sub_ptr`` are
    CSR offsets). ``com``, ``vcom``, ``quat`` and ``ang`` are the rigid bodies' state at their
    clock (the clock of their atoms); ``xs``, ``rs``, ``vs``, ``ms`` are scratch. A
    constraint row (``con_ptr``) is a constrained pair with its length (RATTLE, SETTLE) or a
    confined atom's forbidden unit direction in ``normals`` (LINEAR, orthonormal)."""

    kind: np.ndarray  # (nc,) int64, RATTLE, SETTLE, NO_SQUISH, MOSER_VESELOV or LINEAR
    atom_ptr: np.ndarray  # (nc+1,) int64
    atoms: np.ndarray  # global indices of each cluster's atoms
    con_ptr: np.ndarray  # (nc+1,) int64
    pairs: np.ndarray  # (ncon, 2) int64 constrained pairs, local to the cluster's atoms
    lengths: np.ndarray  # (ncon,) float64 [Å]
    tol: np.ndarray  # (nc,) float64 relative tolerance of SHAKE and RATTLE
    body: np.ndarray  # (nc,) int64 row of the rigid-body arrays, or -1
    com: np.ndarray  # (nb, 3) centre of mass [Å]
    vcom: np.ndarray  # (nb, 3) its velocity [Å / ASE time]
    quat: np.ndarray  # (nb, 4) orientation, body to space (scalar first)
    ang: np.ndarray  # (nb, 3) angular momentum about the centre of mass, space frame
    inertia: np.ndarray  # (nb, 3) principal moments [amu Å²]
    mass: np.ndarray  # (nb,) [amu]
    local: np.ndarray  # (len(atoms), 3) body-frame coordinates of rigid bodies' atoms [Å]
    sub_ptr: np.ndarray  # (K+1,) int64
    sub: np.ndarray  # the clusters touching each subsystem's particles
    xs: np.ndarray  # (nmax, 3) scratch
    rs: np.ndarray
    vs: np.ndarray
    ms: np.ndarray  # (nmax,)
    normals: np.ndarray  # (ncon, 3) forbidden directions of LINEAR clusters (else zeros)


def no_clusters(n_subsystems):
    """The empty :class:`Clusters` (a simulation without constraints)."""
    z3 = np.zeros((0, 3))
    return Clusters(np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros(0, np.int64),
                    np.zeros(1, np.int64), np.zeros((0, 2), np.int64), np.zeros(0),
                    np.zeros(0), np.zeros(0, np.int64), z3.copy(), z3.copy(), np.zeros((0, 4)),
                    z3.copy(), z3.copy(), np.zeros(0), z3.copy(),
                    np.zeros(n_subsystems + 1, np.int64), np.zeros(0, np.int64),
                    np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1),
                    z3.copy())


@njit(cache=True)
def quaternion_of(rot):
    """The unit quaternion (scalar first) of a rotation matrix (Shepperd's method)."""
    tr = rot[0, 0] + rot[1, 1] + rot[2, 2]
    q = np.empty(4)
    if tr >= rot[0, 0] and tr >= rot[1, 1] and tr >= rot[2, 2]:
        s = math.sqrt(1.0 + tr) * 2.0
        q[0], q[1] = 0.25 * s, (rot[2, 1] - rot[1, 2]) / s
        q[2], q[3] = (rot[0, 2] - rot[2, 0]) / s, (rot[1, 0] - rot[0, 1]) / s
    elif rot[0, 0] >= rot[1, 1] and rot[0, 0] >= rot[2, 2]:
        s = math.sqrt(1.0 + rot[0, 0] - rot[1, 1] - rot[2, 2]) * 2.0
        q[0], q[1] = (rot[2, 1] - rot[1, 2]) / s, 0.25 * s
        q[2], q[3] = (rot[0, 1] + rot[1, 0]) / s, (rot[0, 2] + rot[2, 0]) / s
    elif rot[1, 1] >= rot[2, 2]:
        s = math.sqrt(1.0 + rot[1, 1] - rot[0, 0] - rot[2, 2]) * 2.0
        q[0], q[1] = (rot[0, 2] - rot[2, 0]) / s, (rot[0, 1] + rot[1, 0]) / s
        q[2], q[3] = 0.25 * s, (rot[1, 2] + rot[2, 1]) / s
    else:
        s = math.sqrt(1.0 + rot[2, 2] - rot[0, 0] - rot[1, 1]) * 2.0
        q[0], q[1] = (rot[1, 0] - rot[0, 1]) / s, (rot[0, 2] + rot[2, 0]) / s
        q[2], q[3] = (rot[1, 2] + rot[2, 1]) / s, 0.25 * s
    return q / np.sqrt(np.dot(q, q))


@njit(cache=True, inline="always")
def _angular_velocity(rot, inertia, ang):
    """w = Q I^-1 Q^T L (a zero moment, the axis of a linear body, gives no rotation)."""
    mb = rot.T @ ang
    for i in range(3):
        mb[i] = 0.0 if inertia[i] == 0.0 else mb[i] / inertia[i]
    return rot @ mb


@njit(cache=True, inline="always")
def _gather(cl, c, x, v, inv_m, xs):
    """Copy cluster c's positions into xs, its velocities into ``cl.vs`` and its inverse
    masses into ``cl.ms`` (rows 0..n-1, local order)."""
    a0, n = cl.atom_ptr[c], cl.atom_ptr[c + 1] - cl.atom_ptr[c]
    for i in range(n):
        a = cl.atoms[a0 + i]
        cl.ms[i] = inv_m[a]
        for d in range(3):
            xs[i, d] = x[a, d]
            cl.vs[i, d] = v[a, d]


@njit(cache=True, inline="always")
def _free_positions(cl, c, dt, x, v, inv_m):
    """Cluster c's unconstrained step: its old positions into ``cl.rs``, x + dt v into
    ``cl.xs``, its velocities into ``cl.vs`` and inverse masses into ``cl.ms``."""
    n = cl.atom_ptr[c + 1] - cl.atom_ptr[c]
    xs, rs, vs = cl.xs, cl.rs, cl.vs
    _gather(cl, c, x, v, inv_m, rs)
    for i in range(n):
        for d in range(3):
            xs[i, d] = rs[i, d] + vs[i, d] * dt
    return n


@njit(cache=True, inline="always")
def _linear_flight(cl, c, dt, x, v, inv_m, box):
    """:func:`_flight` of a confined atom: x + dt v less its displacement along each forbidden
    direction n (v is already tangent: this removes the round-off, as ASE's FixedPlane does)."""
    _free_positions(cl, c, dt, x, v, inv_m)
    for r in range(cl.con_ptr[c], cl.con_ptr[c + 1]):
        s = 0.0
        for d in range(3):
            s += (cl.xs[0, d] - cl.rs[0, d]) * cl.normals[r, d]
        for d in range(3):
            cl.xs[0, d] -= s * cl.normals[r, d]
    return OK


@njit(cache=True, inline="always")
def _linear_project(cl, c, v):
    """:func:`_project` of a confined atom: v - sum (v . n) n (orthonormal n). Returns OK."""
    a = cl.atoms[cl.atom_ptr[c]]
    for r in range(cl.con_ptr[c], cl.con_ptr[c + 1]):
        s = 0.0
        for d in range(3):
            s += v[a, d] * cl.normals[r, d]
        for d in range(3):
            v[a, d] -= s * cl.normals[r, d]
    return OK


@njit(cache=True)
def _bonds_flight(cl, c, dt, x, v, inv_m, box):
    """:func:`_flight` of a bond-constraint cluster (RATTLE): SHAKE's positions."""
    n = _free_positions(cl, c, dt, x, v, inv_m)
    p0, p1 = cl.con_ptr[c], cl.con_ptr[c + 1]
    # (np.int64: the constant alone is typed Literal[int](1000), a second signature of shake
    # beside Python's, compiled twice, once in each of a cold run's two processes)
    if shake(cl.xs[:n], cl.rs[:n], cl.vs[:n], dt, cl.pairs[p0:p1], cl.lengths[p0:p1],
             cl.ms[:n], box, cl.tol[c], np.int64(MAX_SWEEPS)) < 0:
        return NOT_CONVERGED
    return OK


@njit(cache=True, inline="always")
def _water_flight(cl, c, dt, x, v, inv_m, box):
    """:func:`_flight` of a rigid water (SETTLE): the projection in closed form."""
    _free_positions(cl, c, dt, x, v, inv_m)
    p0 = cl.con_ptr[c]
    xs, ms = cl.xs, cl.ms
    settle(xs[:3], cl.rs[:3], cl.vs[:3], dt, _WATER, 1.0 / ms[0], 1.0 / ms[1],
           cl.lengths[p0], cl.lengths[p0 + 2], box)
    for i in range(3):
        for d in range(3):
            if not math.isfinite(xs[i, d]):
                return NOT_CONVERGED  # the molecule turned too far for SETTLE
    return OK


@njit(cache=True, inline="always")
def _place_body(cl, c, dt, com, quat):
    """A rigid body's atoms at X + Q b with velocities V + w x (Q b) into ``cl.xs`` and
    ``cl.vs``, after its centre ``com`` moved on for dt (its orientation ``quat`` is the
    new one)."""
    a0, n = cl.atom_ptr[c], cl.atom_ptr[c + 1] - cl.atom_ptr[c]
    b = cl.body[c]
    rot = quaternion_matrix(quat)
    omega = _angular_velocity(rot, cl.inertia[b], cl.ang[b])
    for d in range(3):
        com[d] += cl.vcom[b, d] * dt
    for i in range(n):
        r = rot @ cl.local[a0 + i]
        w = np.cross(omega, r)
        for d in range(3):
            cl.xs[i, d] = com[d] + r[d]
            cl.vs[i, d] = cl.vcom[b, d] + w[d]


@njit(cache=True)
def _no_squish_flight(cl, c, dt, x, v, inv_m, box, com, quat):
    """:func:`_flight` of a rigid body, its rotation by NO_SQUISH's free flow."""
    b = cl.body[c]
    q = quat.copy()
    p = conjugate_momentum(q, quaternion_matrix(quat).T @ cl.ang[b])
    no_squish_free(q, p, cl.inertia[b], dt)
    q /= np.sqrt(np.dot(q, q))
    quat[:] = q
    _place_body(cl, c, dt, com, quat)
    return OK


@njit(cache=True)
def _moser_veselov_flight(cl, c, dt, x, v, inv_m, box, com, quat):
    """:func:`_flight` of a rigid body, its rotation by Moser-Veselov's discrete flow."""
    b = cl.body[c]
    rot = quaternion_matrix(quat)
    pi = rot.T @ cl.ang[b]
    if moser_veselov_free(rot, pi, cl.inertia[b], dt) < 0:
        return NOT_CONVERGED
    quat[:] = quaternion_of(rot)
    _place_body(cl, c, dt, com, quat)
    return OK


@njit(cache=True)
def _bonds_solve(cl, c, box):
    """RATTLE's velocity multipliers of bond cluster c by a direct solve (where the sweeps
    are slow), on its positions and velocities gathered into ``cl.xs`` and ``cl.vs``.
    Returns OK."""
    n = cl.atom_ptr[c + 1] - cl.atom_ptr[c]
    p0, p1 = cl.con_ptr[c], cl.con_ptr[c + 1]
    tangent_solve(cl.xs[:n], cl.vs[:n], cl.pairs[p0:p1], cl.ms[:n], box)
    return OK


@njit(cache=True, inline="always")
def _bonds_project(cl, c, x, v, inv_m, box):
    """:func:`_project` of a bond-constraint cluster or a rigid water: RATTLE's velocity
    multipliers (a triangle, a water's included, in closed form; a direct solve where the
    sweeps are slow, :func:`_bonds_solve`). Returns OK, or UNARMED where the direct solve was
    needed and not armed."""
    a0, n = cl.atom_ptr[c], cl.atom_ptr[c + 1] - cl.atom_ptr[c]
    xs, vs, ms = cl.xs, cl.vs, cl.ms
    _gather(cl, c, x, v, inv_m, xs)
    p0, p1 = cl.con_ptr[c], cl.con_ptr[c + 1]
    status = OK
    if p1 - p0 == 3:  # a rigid triangle: the closed form
        rattle_velocities3(xs[:n], vs[:n], cl.pairs[p0:p1], ms[:n], box)
    elif rattle_velocities(xs[:n], vs[:n], cl.pairs[p0:p1], ms[:n], box, cl.tol[c],
                           np.int64(MAX_SWEEPS)) < 0:  # (int64: as shake's, above)
        status = _bonds_solve_slot(cl, c, box)
    for i in range(n):
        a = cl.atoms[a0 + i]
        for d in range(3):
            v[a, d] = vs[i, d]
    return status


@njit(cache=True)
def _body_project(cl, c, x, v, inv_m, box, com, quat, vcom, ang):
    """:func:`_project` of a rigid body: its momenta from the kicked atoms, the atoms'
    velocities set back to the rigid ones. Returns OK."""
    a0, n = cl.atom_ptr[c], cl.atom_ptr[c + 1] - cl.atom_ptr[c]
    b = cl.body[c]
    p = np.zeros(3)
    lr = np.zeros(3)
    for i in range(n):
        a = cl.atoms[a0 + i]
        m = 1.0 / inv_m[a]
        r = x[a] - com
        mv = m * v[a]
        p += mv
        lr += np.cross(r, mv)
    for d in range(3):
        vcom[d] = p[d] / cl.mass[b]
        ang[d] = lr[d]
    omega = _angular_velocity(quaternion_matrix(quat), cl.inertia[b], ang)
    for i in range(n):
        a = cl.atoms[a0 + i]
        w = np.cross(omega, x[a] - com)
        for d in range(3):
            v[a, d] = vcom[d] + w[d]
    return OK


# What costs most to compile is called through slots (potentials.linkage.deferred) that
# :func:`arm` fills for the kinds a simulation has: the bond clusters' SHAKE flight and their
# direct solve, the rigid bodies' flights (Moser-Veselov 6 s on a cold cache) and projection,
# so the event loop and the functions below load without them (benchmarks/README.md "Cold
# start"). Rigid water's code (SETTLE) and RATTLE's velocity sweeps stay inlined: through a
# slot the call per molecule made rigid water's drift and projection 3-15% slower and a
# triangle's RATTLE projection 45% (50-140 ns a molecule). Inlined, the drifts run as before
# the slots or faster and rigid water's projection within 2-5% of before (2000 waters,
# alternating processes).
_CLUSTERS = numba.typeof(no_clusters(1))
_F2, _F1 = types.float64[:, ::1], types.float64[::1]
_FLIGHT = types.int64(_CLUSTERS, types.int64, types.float64, _F2, _F2, _F1, _F1)
_BODY_FLIGHT = types.int64(*_FLIGHT.args, _F1, _F1)
_PROJECT = types.int64(_CLUSTERS, types.int64, _F2, _F2, _F1, _F1)
_SOLVE = types.int64(_CLUSTERS, types.int64, _F1)
_BODY_PROJECT = types.int64(*_PROJECT.args, _F1, _F1, _F1, _F1)
#: What an empty slot returns: never seen where :func:`arm` ran for the clusters at hand.
UNARMED = -1
#: kind: its (function, signature, slot) entries (none for SETTLE: its code is inlined).
_SLOTS = {
    RATTLE: ((_bonds_flight, _FLIGHT, "avimd_slot_bonds_flight"),
             (_bonds_solve, _SOLVE, "avimd_slot_bonds_solve")),
    SETTLE: (),
    LINEAR: (),
    NO_SQUISH: ((_no_squish_flight, _BODY_FLIGHT, "avimd_slot_no_squish_flight"),
                (_body_project, _BODY_PROJECT, "avimd_slot_body_project")),
    MOSER_VESELOV: ((_moser_veselov_flight, _BODY_FLIGHT, "avimd_slot_moser_veselov_flight"),
                    (_body_project, _BODY_PROJECT, "avimd_slot_body_project")),
}
_bonds_flight_slot = linkage.deferred("avimd_slot_bonds_flight", _FLIGHT, UNARMED)
_no_squish_flight_slot = linkage.deferred("avimd_slot_no_squish_flight", _BODY_FLIGHT, UNARMED)
_moser_veselov_flight_slot = linkage.deferred("avimd_slot_moser_veselov_flight", _BODY_FLIGHT,
                                              UNARMED)
_bonds_solve_slot = linkage.deferred("avimd_slot_bonds_solve", _SOLVE, UNARMED)
_body_project_slot = linkage.deferred("avimd_slot_body_project", _BODY_PROJECT, UNARMED)


def arm(kinds):
    """Compile (or load from the cache) the functions each cluster kind in ``kinds``
    (``Clusters.kind`` values) calls through slots (``_SLOTS``) and put them there;
    idempotent. What :func:`avimd.holonomic.build` does for the clusters it makes, before they
    first move."""
    for kind in sorted(set(int(k) for k in kinds)):
        for function, signature, symbol in _SLOTS[kind]:
            linkage.arm(function, signature, symbol)


def armed(kind):
    """Whether the slotted functions of cluster kind ``kind`` are in their slots."""
    return all(linkage.armed(symbol) for _, _, symbol in _SLOTS[kind])


@njit(cache=True)
def _flight(cl, c, dt, x, v, inv_m, box, com, quat):
    """Cluster c's constrained free flight over dt from its state (x, v at its clock; a rigid
    body's from ``com``, ``quat`` and its stored velocity and angular momentum): its new
    positions and velocities go to ``cl.xs`` and ``cl.vs`` (rows 0..n-1), a rigid body's new
    centre and orientation to ``com`` and ``quat`` (overwritten). Returns OK or
    NOT_CONVERGED (SHAKE, SETTLE turned too far, or Moser-Veselov's Newton solve)."""
    kind = cl.kind[c]
    if kind == SETTLE:
        return _water_flight(cl, c, dt, x, v, inv_m, box)
    if kind == LINEAR:
        return _linear_flight(cl, c, dt, x, v, inv_m, box)
    if kind == RATTLE:
        status = _bonds_flight_slot(cl, c, dt, x, v, inv_m, box)
    elif kind == NO_SQUISH:
        status = _no_squish_flight_slot(cl, c, dt, x, v, inv_m, box, com, quat)
    else:
        status = _moser_veselov_flight_slot(cl, c, dt, x, v, inv_m, box, com, quat)
    if status == UNARMED:
        raise RuntimeError("avimd: a cluster kind's flight was never compiled "
                           "(avimd.clusters.arm was not called for these clusters)")
    return status


@njit(cache=True, inline="always")
def _borrowed(cl):
    """The table as owner-free views (avimd._borrowed): no reference counting per access in
    the per-cluster loops below."""
    return Clusters(borrow(cl.kind), borrow(cl.atom_ptr), borrow(cl.atoms), borrow(cl.con_ptr),
                    borrow(cl.pairs), borrow(cl.lengths), borrow(cl.tol), borrow(cl.body),
                    borrow(cl.com), borrow(cl.vcom), borrow(cl.quat), borrow(cl.ang),
                    borrow(cl.inertia), borrow(cl.mass), borrow(cl.local), borrow(cl.sub_ptr),
                    borrow(cl.sub), borrow(cl.xs), borrow(cl.rs), borrow(cl.vs), borrow(cl.ms),
                    borrow(cl.normals))


@njit(cache=True)
def drift_clusters(cl, k, t, x, v, t_last, inv_m, box, max_dx2):
    """Step 1 for subsystem k's clusters: drift each (as a whole) to t. Returns
    ``(status, cluster, particle)``: OK, or NOT_CONVERGED / TOO_FAR (an atom would move
    farther than sqrt(max_dx2)) for the cluster named, which is then left where it was (the
    clusters before it stay drifted: each is on its own path)."""
    cl, x, v, t_last, inv_m = _borrowed(cl), borrow(x), borrow(v), borrow(t_last), borrow(inv_m)
    com, quat = np.empty(3), np.empty(4)
    for s in range(cl.sub_ptr[k], cl.sub_ptr[k + 1]):
        c = cl.sub[s]
        a0, n = cl.atom_ptr[c], cl.atom_ptr[c + 1] - cl.atom_ptr[c]
        dt = t - t_last[cl.atoms[a0]]
        if dt == 0.0:
            continue
        b = cl.body[c]
        if b >= 0:
            com[:] = cl.com[b]
            quat[:] = cl.quat[b]
        if _flight(cl, c, dt, x, v, inv_m, box, com, quat) != OK:
            return NOT_CONVERGED, c, cl.atoms[a0]
        for i in range(n):
            a = cl.atoms[a0 + i]
            d2 = 0.0
            for d in range(3):
                dx = cl.xs[i, d] - x[a, d]
                d2 += dx * dx
            if d2 > max_dx2:
                return TOO_FAR, c, a
        for i in range(n):
            a = cl.atoms[a0 + i]
            t_last[a] = t
            for d in range(3):
                x[a, d] = cl.xs[i, d]
                v[a, d] = cl.vs[i, d]
        if b >= 0:
            cl.com[b] = com
            cl.quat[b] = quat
    return OK, -1, -1


@njit(cache=True)
def _body_project_by_slot(cl, c, x, v, inv_m, box, com, quat, vcom, ang):
    """The rigid bodies' projection through its slot, apart from :func:`_project`: a slot
    call there, even on a branch not taken, made rigid water's projection 7% slower."""
    return _body_project_slot(cl, c, x, v, inv_m, box, com, quat, vcom, ang)


@njit(cache=True)
def _project(cl, c, x, v, inv_m, box, com, quat, vcom, ang):
    """Project cluster c's velocities ``v`` (at positions ``x``) in place onto the tangent
    space; a rigid body's centre ``com`` and orientation ``quat`` are given, its new centre
    velocity and angular momentum written to ``vcom`` and ``ang``. It cannot fail: RATTLE's
    sweeps, or a direct solve where they are slow."""
    kind = cl.kind[c]
    if kind == RATTLE or kind == SETTLE:
        status = _bonds_project(cl, c, x, v, inv_m, box)
    elif kind == LINEAR:
        status = _linear_project(cl, c, v)
    else:
        status = _body_project_by_slot(cl, c, x, v, inv_m, box, com, quat, vcom, ang)
    if status == UNARMED:
        raise RuntimeError("avimd: a cluster kind's projection was never compiled "
                           "(avimd.clusters.arm was not called for these clusters)")


@njit(cache=True)
def _project_state(cl, c, x, v, inv_m, box):
    """:func:`_project` of cluster c of the state (a rigid body's momenta updated)."""
    b = cl.body[c]
    if b >= 0:
        _project(cl, c, x, v, inv_m, box, cl.com[b], cl.quat[b], cl.vcom[b], cl.ang[b])
    else:
        _project(cl, c, x, v, inv_m, box, cl.ms[:0], cl.ms[:0], cl.ms[:0], cl.ms[:0])


@njit(cache=True)
def project_clusters(cl, k, x, v, inv_m, box):
    """Step 3 for subsystem k's clusters, after its kick: project their velocities onto the
    tangent space (a rigid body's momenta become the kicked ones)."""
    cl, x, v, inv_m = _borrowed(cl), borrow(x), borrow(v), borrow(inv_m)
    for s in range(cl.sub_ptr[k], cl.sub_ptr[k + 1]):
        _project_state(cl, cl.sub[s], x, v, inv_m, box)


@njit(cache=True)
def project_all(cl, x, v, inv_m, box):
    """Project every cluster's velocities (and set the rigid bodies' momenta from them)."""
    for c in range(cl.kind.size):
        _project_state(cl, c, x, v, inv_m, box)


@njit(cache=True)
def synchronized_paths(cl, x, v, t_last, time, tol, inv_m, box, xr, vb, com_t, quat_t):
    """For reports at ``time``: every cluster's positions and velocities after its free flight
    to ``time`` into xr and vb (rows of its atoms; the state is not changed), rigid bodies'
    centre and orientation into com_t and quat_t. The first cluster whose flight did not
    converge, or -1."""
    for c in range(cl.kind.size):
        a0, n = cl.atom_ptr[c], cl.atom_ptr[c + 1] - cl.atom_ptr[c]
        b = cl.body[c]
        if b >= 0:
            com_t[b] = cl.com[b]
            quat_t[b] = cl.quat[b]
        dt = time - t_last[cl.atoms[a0]]
        if abs(dt) <= tol:
            for i in range(n):
                a = cl.atoms[a0 + i]
                xr[a] = x[a]
                vb[a] = v[a]
            continue
        if b >= 0:
            status = _flight(cl, c, dt, x, v, inv_m, box, com_t[b], quat_t[b])
        else:
            status = _flight(cl, c, dt, x, v, inv_m, box, cl.ms[:0], cl.ms[:0])
        if status != OK:
            return c
        for i in range(n):
            a = cl.atoms[a0 + i]
            xr[a] = cl.xs[i]
            vb[a] = cl.vs[i]
    return -1


@njit(cache=True)
def synchronized_velocities(cl, xr, vr, inv_m, box, com_t, quat_t):
    """Project the reported velocities vr (at the reported positions xr) of every cluster onto
    its tangent space (the state is not changed)."""
    vcom, ang = np.empty(3), np.empty(3)
    for c in range(cl.kind.size):
        b = cl.body[c]
        if b >= 0:
            _project(cl, c, xr, vr, inv_m, box, com_t[b], quat_t[b], vcom, ang)
        else:
            _project(cl, c, xr, vr, inv_m, box, cl.ms[:0], cl.ms[:0], vcom, ang)
