"""The long-range part of an Ewald sum in a periodic box (orthorhombic or triclinic in OpenMM's
reduced form, :mod:`potentials.kernel`): smooth particle-mesh
Ewald (Essmann et al., J. Chem. Phys. 103, 8577, 1995) or the plain Ewald k-space sum, with the
terms that go with it, as OpenMM defines them for its NonbondedForce:

    E = E_recip + E_self + E_excl + E_net
    E_recip = k_e / (2 pi V) sum_{m != 0} exp(-pi^2 m^2 / alpha^2) / m^2 |S(m)|^2
    E_self = -k_e alpha / sqrt(pi) sum_i q_i^2
    E_excl = -k_e sum_{excluded (i, j)} q_i q_j erf(alpha r_ij) / r_ij
    E_net = -k_e pi Q^2 / (2 V alpha^2)          (Q = sum_i q_i: the neutralising background)

With the real-space part erfc(alpha r)/r (:class:`potentials.lj_coulomb.LJCoulomb`, method
"ewald") this is the Coulomb energy of the periodic system with the excluded pairs taken out.
E_excl can be a potential of its own (:class:`EwaldExclusions`, ``exclusions=None`` here), as
OpenMM computes it, with the direct space. For a multiple-time-step plan that puts this
potential on a long step, that is the better place: E_excl is a pair force along each
molecule's bonds (its own share of the reciprocal sum), larger there than what the reciprocal
sum leaves once the molecule's own share cancels part of its surroundings', and an impulse on
a slow step excites the stiff modes it pushes along. On villin with flexible water (PME at 4
fs, the rest at 0.5 fs) the energy fluctuates 3.6 times less with E_excl on the fast step
(benchmarks/README.md, "Where the excluded pairs' correction goes"); both are smooth in time.

PME: charges spread on an (n_x, n_y, n_z) grid with cardinal B-splines of ``order`` (OpenMM: 5),
a forward real FFT (scipy.fft), the influence function exp(-pi^2 m^2 / alpha^2) / (pi V m^2
B(m)) with B the Euler exponential spline moduli (a modulus below 1e-7 replaced by its two
neighbours' mean, as OpenMM's reference platform does), the inverse FFT, and forces gathered
with the splines' derivatives. The spreading and gathering are compiled; the FFTs are
scipy's. The subsystem is evaluated in Python per event (its kernel is None), which costs
about 50 µs besides the work. Ewald: the k-space sum over |n_d| < kmax_d, compiled.
"""

import math

import numpy as np
from numba import njit

from .base import (CoulombPairs, Potential, check_charge_count, index_array, number,
                   per_atom_values, to_local)
from .errors import InputError
from .kernel import add_pair_force, add_pair_virial, box_matrix, image

_SQRT_PI = math.sqrt(math.pi)


def reciprocal(box):
    """(R, V): the inverse of the cell matrix (rows a, b, c) of a kernel box (3,) or (6,), so
    that the fractional coordinates are s = x R and the reciprocal vectors R's columns, and
    the volume V = a_x b_y c_z [Å³]."""
    box = np.asarray(box, dtype=np.float64)
    return np.ascontiguousarray(np.linalg.inv(box_matrix(box))), float(np.prod(box[:3]))


@njit(cache=True)
def _splines(frac, order, theta, dtheta, i, d):
    """Cardinal B-spline weights M_order(frac + order - 1 - a) (a = 0..order-1, the grid
    points floor(u) + a) and their derivatives, by the recursion M_n(u) = (u M_{n-1}(u) +
    (n - u) M_{n-1}(u - 1)) / (n - 1), into theta[i, d] and dtheta[i, d] (indexed, not
    viewed: a view per atom and axis costs reference counts)."""
    for a in range(order):
        theta[i, d, a] = 0.0
    theta[i, d, 0] = 1.0 - frac
    theta[i, d, 1] = frac
    for k in range(3, order + 1):
        if k == order:  # the derivative from order - 1
            dtheta[i, d, 0] = -theta[i, d, 0]
            for a in range(1, order):
                dtheta[i, d, a] = theta[i, d, a - 1] - theta[i, d, a]
        div = 1.0 / (k - 1.0)
        theta[i, d, k - 1] = div * frac * theta[i, d, k - 2]
        for a in range(k - 2, 0, -1):
            theta[i, d, a] = div * ((frac + k - 1 - a) * theta[i, d, a - 1] +
                                    (a + 1 - frac) * theta[i, d, a])
        theta[i, d, 0] = div * (1.0 - frac) * theta[i, d, 0]


@njit(cache=True, inline="always")
def _splines5(f, theta, dtheta, i, d):
    """:func:`_splines` for order 5 (OpenMM's), the recursion unrolled in locals."""
    g = 1.0 - f
    w0, w1 = g, f  # order 2
    w0, w1, w2 = 0.5 * g * w0, 0.5 * ((f + 1.0) * w0 + (2.0 - f) * w1), 0.5 * f * w1
    w0, w1, w2, w3 = (g * w0 / 3.0, ((f + 2.0) * w0 + (2.0 - f) * w1) / 3.0,
                      ((f + 1.0) * w1 + (3.0 - f) * w2) / 3.0, f * w2 / 3.0)  # order 4
    dtheta[i, d, 0] = -w0
    dtheta[i, d, 1] = w0 - w1
    dtheta[i, d, 2] = w1 - w2
    dtheta[i, d, 3] = w2 - w3
    dtheta[i, d, 4] = w3
    theta[i, d, 0] = 0.25 * g * w0
    theta[i, d, 1] = 0.25 * ((f + 3.0) * w0 + (2.0 - f) * w1)
    theta[i, d, 2] = 0.25 * ((f + 2.0) * w1 + (3.0 - f) * w2)
    theta[i, d, 3] = 0.25 * ((f + 1.0) * w2 + (4.0 - f) * w3)
    theta[i, d, 4] = 0.25 * f * w3


@njit(cache=True)
def _grid_points(x, recip, ngrid, order, base, theta, dtheta):
    """Per atom and axis: the order grid points it spreads to, wrapped (base[i, d, a] =
    (floor(u) + a) mod n_d: no modulo in the spreading and gathering loops), and their weights
    and derivatives (theta, dtheta), from the fractional coordinate wrapped into [0, 1).
    Returns the first atom with a non-finite coordinate, or -1."""
    n = x.shape[0]
    for i in range(n):
        for d in range(3):
            s = x[i, 0] * recip[0, d] + x[i, 1] * recip[1, d] + x[i, 2] * recip[2, d]
            if not math.isfinite(s):
                return i  # a blown-up position: no grid point (int(nan) would index anywhere)
            t = (s - math.floor(s)) * ngrid[d]
            ti = min(int(t), ngrid[d] - 1)  # t = n_d exactly when s - floor(s) rounds to 1
            for a in range(order):  # ti + a < 2 n_d (the grid has >= order points)
                g = ti + a
                base[i, d, a] = g - ngrid[d] if g >= ngrid[d] else g
            if order == 5:
                _splines5(t - ti, theta, dtheta, i, d)
            else:
                _splines(t - ti, order, theta, dtheta, i, d)
    return -1


@njit(cache=True)
def _spread(q, ngrid, order, base, theta, grid):
    """The charges on the grid, atom by atom.
    Order 5 (OpenMM's) has its own loop with the z points and weights held in locals: in the
    general loop every add to the grid may alias them, so each is loaded again after each
    store (villin: 5.1 ms against 1.2 ms, benchmarks/README.md "Force field")."""
    grid[:] = 0.0
    for i in range(len(q)):
        qi = q[i]
        if qi == 0.0:
            continue
        if order == 5:
            c0, c1, c2, c3, c4 = base[i, 2, 0], base[i, 2, 1], base[i, 2, 2], base[i, 2, 3], \
                base[i, 2, 4]
            t0, t1, t2, t3, t4 = theta[i, 2, 0], theta[i, 2, 1], theta[i, 2, 2], \
                theta[i, 2, 3], theta[i, 2, 4]
            for a in range(5):
                ia = base[i, 0, a]
                wa = qi * theta[i, 0, a]
                for b in range(5):
                    ib = base[i, 1, b]
                    wab = wa * theta[i, 1, b]
                    grid[ia, ib, c0] += wab * t0
                    grid[ia, ib, c1] += wab * t1
                    grid[ia, ib, c2] += wab * t2
                    grid[ia, ib, c3] += wab * t3
                    grid[ia, ib, c4] += wab * t4
            continue
        for a in range(order):
            ia = base[i, 0, a]
            wa = qi * theta[i, 0, a]
            for b in range(order):
                ib = base[i, 1, b]
                wab = wa * theta[i, 1, b]
                for c in range(order):  # no view of the row: a view costs reference counts
                    grid[ia, ib, base[i, 2, c]] += wab * theta[i, 2, c]


@njit(cache=True)
def _gather(q, recip, ngrid, order, base, theta, dtheta, phi, forces):
    """The forces from the potential grid ``phi`` (order 5 with its z points, weights and
    derivatives in locals, as in :func:`_spread`)."""
    for i in range(len(q)):
        qi = q[i]
        if qi == 0.0:
            continue
        fx = 0.0
        fy = 0.0
        fz = 0.0
        if order == 5:
            c0, c1, c2, c3, c4 = base[i, 2, 0], base[i, 2, 1], base[i, 2, 2], base[i, 2, 3], \
                base[i, 2, 4]
            t0, t1, t2, t3, t4 = theta[i, 2, 0], theta[i, 2, 1], theta[i, 2, 2], \
                theta[i, 2, 3], theta[i, 2, 4]
            d0, d1, d2, d3, d4 = dtheta[i, 2, 0], dtheta[i, 2, 1], dtheta[i, 2, 2], \
                dtheta[i, 2, 3], dtheta[i, 2, 4]
            for a in range(5):
                ia = base[i, 0, a]
                ta = theta[i, 0, a]
                da = dtheta[i, 0, a]
                for b in range(5):
                    ib = base[i, 1, b]
                    tb = theta[i, 1, b]
                    db = dtheta[i, 1, b]
                    p0 = phi[ia, ib, c0]
                    p1 = phi[ia, ib, c1]
                    p2 = phi[ia, ib, c2]
                    p3 = phi[ia, ib, c3]
                    p4 = phi[ia, ib, c4]
                    sx = ((t0 * p0 + t1 * p1) + (t2 * p2 + t3 * p3)) + t4 * p4
                    sz = ((d0 * p0 + d1 * p1) + (d2 * p2 + d3 * p3)) + d4 * p4
                    fx += da * tb * sx
                    fy += ta * db * sx
                    fz += ta * tb * sz
        else:
            for a in range(order):
                ia = base[i, 0, a]
                ta = theta[i, 0, a]
                da = dtheta[i, 0, a]
                for b in range(order):
                    ib = base[i, 1, b]
                    tb = theta[i, 1, b]
                    db = dtheta[i, 1, b]
                    sx = 0.0  # sums over c of theta_c phi and dtheta_c phi
                    sz = 0.0
                    for c in range(order):
                        p = phi[ia, ib, base[i, 2, c]]
                        sx += theta[i, 2, c] * p
                        sz += dtheta[i, 2, c] * p
                    fx += da * tb * sx
                    fy += ta * db * sx
                    fz += ta * tb * sz
        g0 = qi * fx * ngrid[0]  # dE/ds_d, to Cartesian through the reciprocal vectors
        g1 = qi * fy * ngrid[1]
        g2 = qi * fz * ngrid[2]
        for k in range(3):
            forces[i, k] -= g0 * recip[k, 0] + g1 * recip[k, 1] + g2 * recip[k, 2]


@njit(cache=True, inline="always")
def _erf_pair(qq, alpha, r2):
    """``(e, fr)`` of one excluded pair: e = -qq erf(alpha r) / r (its limit -qq 2 alpha /
    sqrt(pi) at r = 0, where fr = 0) and fr = -de/dr / r."""
    c = 2.0 * alpha / _SQRT_PI
    if r2 == 0.0:
        return -qq * c, 0.0
    r = math.sqrt(r2)
    erf_r = math.erf(alpha * r)
    return -qq * erf_r / r, qq * (c * math.exp(-alpha * alpha * r2) / r - erf_r / r2) / r


@njit(cache=True)
def _excluded_pairs(x, box, pairs, qq, alpha, forces, w):
    """E_excl / k_e over the excluded pairs (qq = q_i q_j), adding its forces and its virial
    into ``w`` (both over k_e)."""
    energy = 0.0
    for m in range(pairs.shape[0]):
        i = pairs[m, 0]
        j = pairs[m, 1]
        dx, dy, dz = image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box)
        e, fr = _erf_pair(qq[m], alpha, dx * dx + dy * dy + dz * dz)
        energy += e
        add_pair_force(forces, i, j, fr, dx, dy, dz)
        add_pair_virial(w, fr, dx, dy, dz)
    return energy


@njit(cache=True, error_model="numpy")
def ewald_exclusions_kernel(x, box, idx, params, iwork, fwork, forces):
    """:class:`EwaldExclusions`: V = -k_e qq erf(alpha r) / r over the listed pairs; idx rows
    (i, j), params rows (k_e qq, alpha)."""
    energy = 0.0
    for m in range(idx.shape[0]):
        i = idx[m, 0]
        j = idx[m, 1]
        dx, dy, dz = image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box)
        e, fr = _erf_pair(params[m, 0], params[m, 1], dx * dx + dy * dy + dz * dz)
        energy += e
        add_pair_force(forces, i, j, fr, dx, dy, dz)
    return energy


@njit(cache=True)
def _ewald_kspace(x, recip, volume, q, alpha, kmax, forces, w):
    """E_recip / k_e of the Ewald sum over the k = 2 pi (n_x / L_x, ...) with |n_d| < kmax_d,
    n != 0 (half the space, doubled), adding its forces and its virial into ``w`` (over k_e):
    each k's energy E_k times delta_ab - 2 (1 / k^2 + 1 / (4 alpha^2)) k_a k_b."""
    n = x.shape[0]
    kx_n, ky_n, kz_n = kmax[0], kmax[1], kmax[2]
    ex = np.empty((n, kx_n), np.complex128)
    ey = np.empty((n, 2 * ky_n - 1), np.complex128)
    ez = np.empty((n, 2 * kz_n - 1), np.complex128)
    s = x @ recip  # fractional coordinates
    for i in range(n):
        for a in range(kx_n):
            ex[i, a] = np.exp(1j * 2.0 * math.pi * a * s[i, 0])
        for b in range(-ky_n + 1, ky_n):
            ey[i, b + ky_n - 1] = np.exp(1j * 2.0 * math.pi * b * s[i, 1])
        for c in range(-kz_n + 1, kz_n):
            ez[i, c + kz_n - 1] = np.exp(1j * 2.0 * math.pi * c * s[i, 2])
    energy = 0.0
    phase = np.empty(n, np.complex128)
    for a in range(kx_n):
        for b in range(-ky_n + 1, ky_n):
            for c in range(-kz_n + 1, kz_n):
                if a == 0 and b == 0 and c == 0:
                    continue
                kx = 2.0 * math.pi * (a * recip[0, 0] + b * recip[0, 1] + c * recip[0, 2])
                ky = 2.0 * math.pi * (a * recip[1, 0] + b * recip[1, 1] + c * recip[1, 2])
                kz = 2.0 * math.pi * (a * recip[2, 0] + b * recip[2, 1] + c * recip[2, 2])
                k2 = kx * kx + ky * ky + kz * kz
                weight = 2.0 if a > 0 else 1.0
                ak = weight * 4.0 * math.pi / k2 * math.exp(-k2 / (4.0 * alpha * alpha)) / volume
                s = 0.0 + 0.0j
                for i in range(n):
                    phase[i] = ex[i, a] * ey[i, b + ky_n - 1] * ez[i, c + kz_n - 1]
                    s += q[i] * phase[i]
                e_k = 0.5 * ak * (s.real * s.real + s.imag * s.imag)
                energy += e_k
                c = 2.0 * (1.0 / k2 + 0.25 / (alpha * alpha))
                kv = (kx, ky, kz)
                for p in range(3):
                    w[p, p] += e_k
                    for r in range(3):
                        w[p, r] -= e_k * c * kv[p] * kv[r]
                for i in range(n):
                    im = (phase[i] * s.conjugate()).imag
                    g = ak * q[i] * im
                    forces[i, 0] += g * kx
                    forces[i, 1] += g * ky
                    forces[i, 2] += g * kz
    return energy


def spline_moduli(n, order):
    """|sum_{k=0}^{n-1} M_order(k + 1) exp(2 pi i m k / n)|^2 for m = 0..n-1 (the B-spline
    Euler factors), moduli below 1e-7 replaced by their neighbours' mean."""
    theta, dtheta = np.zeros((1, 1, order)), np.zeros((1, 1, order))
    _splines(0.0, order, theta, dtheta, 0, 0)  # M_order(order - 1 - a) at a = 0..order-1
    values = np.zeros(n)
    values[1:min(order + 1, n)] = theta[0, 0, :min(order, n - 1)]
    m = np.arange(n)
    arg = 2.0 * np.pi * np.outer(m, np.arange(n)) / n
    mod = (values * np.cos(arg)).sum(axis=1) ** 2 + (values * np.sin(arg)).sum(axis=1) ** 2
    small = np.flatnonzero(mod < 1e-7)
    mod[small] = 0.5 * (mod[(small - 1) % n] + mod[(small + 1) % n])
    return mod


def pme_parameters(cutoff, tolerance, box):
    """OpenMM's rule for PME: alpha = sqrt(-ln(2 tol)) / r_c and n_d = ceil(2 alpha L_d / (3
    tol^(1/5))), at least 6 (units of ``cutoff`` and ``box``)."""
    alpha = math.sqrt(-math.log(2.0 * tolerance)) / cutoff
    grid = [max(int(math.ceil(2.0 * alpha * length / (3.0 * tolerance ** 0.2))), 6)
            for length in box]
    return alpha, tuple(grid)


def ewald_parameters(cutoff, tolerance, box):
    """OpenMM's rule for the Ewald sum: alpha as for PME, and per axis the smallest kmax with
    0.05 sqrt(L alpha) kmax exp(-(pi kmax / (L alpha))^2) below the tolerance, made odd."""
    alpha = math.sqrt(-math.log(2.0 * tolerance)) / cutoff

    def error(width, k):
        t = k * math.pi / (width * alpha)
        return tolerance - 0.05 * math.sqrt(width * alpha) * k * math.exp(-t * t)

    kmax = []
    for width in box:
        k = 10
        if error(width, k) > 0.0:
            while error(width, k) > 0.0 and k > 0:
                k -= 1
            k += 1
        else:
            while error(width, k) < 0.0:
                k += 1
        kmax.append(k + 1 if k % 2 == 0 else k)
    return alpha, tuple(kmax)


class EwaldSum(Potential):
    """The long-range part of an Ewald sum (module docstring): PME or the plain k-space sum,
    with the self term, the excluded pairs' correction and the neutralising background.

    Parameters
    ----------
    charges : array_like, shape (n_atoms,)
        [e], every atom of the system.
    alpha : float
        The splitting parameter [1/Å] (the real-space part's erfc(alpha r)).
    method : {"pme", "ewald"}
    grid : (int, int, int)
        PME grid points per axis (method "pme").
    kmax : (int, int, int)
        Ewald wave vectors per axis, |n_d| < kmax_d (method "ewald").
    order : int
        PME B-spline order (OpenMM: 5).
    exclusions : array_like of int, shape (m, 2), optional
        Pairs whose reciprocal-space interaction is taken out (global indices; OpenMM: every
        exception).
    coulomb : float
        k_e [eV Å / e²] (default :data:`potentials.nonbonded.COULOMB`).
    """

    kernel = None  # evaluated in Python per event (scipy's FFT), see the module docstring
    virial_kind = "own"  # EwaldSum.evaluate_virial (potentials.virial)
    rotation_invariant = False  # periodic

    def __init__(self, charges, alpha, method="pme", grid=None, kmax=None, order=5,
                 exclusions=None, coulomb=None):
        name = type(self).__name__
        self.charges, _ = per_atom_values(name, charges)
        self.alpha = number(alpha, "alpha", name, positive=True, unit="1/Å")
        if method not in ("pme", "ewald"):
            raise InputError(f"{name}: method must be 'pme' or 'ewald', got {method!r}")
        self.method = method
        # the k-space sum's forces cancel exactly; PME's grid breaks translation invariance
        # at its interpolation error (its forces sum to ~1e-5 of a force, not to round-off)
        self.translation_invariant = method == "ewald"
        sizes = grid if method == "pme" else kmax
        what = "grid" if method == "pme" else "kmax"
        try:
            sizes = tuple(sizes)
        except TypeError:
            sizes = ()
        if len(sizes) != 3 or not all(isinstance(v, (int, np.integer)) and not isinstance(
                v, bool) and v >= 1 for v in sizes):
            raise InputError(f"{name}: method {method!r} needs {what} = three whole numbers "
                             f">= 1, got {grid if method == 'pme' else kmax!r}")
        self.grid = tuple(int(v) for v in sizes) if method == "pme" else None
        self.kmax = tuple(int(v) for v in sizes) if method == "ewald" else None
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or \
                not 3 <= order <= 12:
            raise InputError(f"{name}: order must be a whole number in 3..12, got {order!r}")
        self.order = int(order)
        if self.grid is not None and min(self.grid) < self.order:
            raise InputError(f"{name}: grid {self.grid} must have at least order "
                             f"({self.order}) points per axis")
        self.exclusions = index_array(np.zeros((0, 2), np.int64) if exclusions is None else
                                      exclusions, "exclusions", name, 2)
        from .nonbonded import COULOMB

        self.coulomb = COULOMB if coulomb is None else number(coulomb, "coulomb", name,
                                                              positive=True)
        self._cache = None

    def validate(self, particles, n_atoms, box, where):
        name = type(self).__name__
        check_charge_count(self, n_atoms, where)
        if not (np.asarray(box)[:3] > 0).all():
            raise InputError(f"{where}: {name} needs a box periodic on all three axes, got "
                             f"{np.asarray(box).tolist()} Å")
        if self.exclusions.size and self.exclusions.max() >= n_atoms:
            raise InputError(f"{where}: {name} exclusions name atom {self.exclusions.max()}, "
                             f"beyond the {n_atoms} of the system")

    def _setup(self, particles):
        key = particles.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        q = np.ascontiguousarray(self.charges[particles])
        inside = np.isin(self.exclusions, particles).all(axis=1)
        pairs = to_local(self.exclusions[inside], particles) if inside.any() else \
            np.zeros((0, 2), np.int64)
        pairs = np.ascontiguousarray(pairs, dtype=np.int64).reshape(-1, 2)
        qq = np.ascontiguousarray(q[pairs[:, 0]] * q[pairs[:, 1]]) if len(pairs) else \
            np.zeros(0)
        n = len(particles)
        tables = dict(q=q, pairs=pairs, qq=qq, q2=float(q @ q), total=float(q.sum()))
        if self.method == "pme":
            tables.update(base=np.zeros((n, 3, self.order), np.int64),
                          theta=np.zeros((n, 3, self.order)),
                          dtheta=np.zeros((n, 3, self.order)),
                          grid=np.zeros(self.grid), ngrid=np.array(self.grid, np.int64),
                          moduli=[spline_moduli(g, self.order) for g in self.grid])
        self._cache = (key, tables)
        return tables

    def _m_vectors(self, box):
        """The Cartesian components [1/Å] of m = sum_d m_d (reciprocal vector d) on the
        real-FFT half grid, broadcastable (m_d = 0, 1, ..., -1 on the first two axes,
        0..n_z/2 on the last), and the volume."""
        recip, volume = reciprocal(box)
        nz = self.grid[2]
        m = [np.fft.fftfreq(self.grid[0], 1.0 / self.grid[0])[:, None, None],
             np.fft.fftfreq(self.grid[1], 1.0 / self.grid[1])[None, :, None],
             np.arange(nz // 2 + 1)[None, None, :].astype(np.float64)]
        # the cell is lower triangular, and so is its inverse: component k takes m_0..m_k
        mv = [sum(m[d] * recip[k, d] for d in range(k + 1)) for k in range(3)]
        return mv, volume

    def _influence(self, box, t):
        """exp(-pi^2 m^2 / alpha^2) / (pi V m^2 B(m)) on the real-FFT half grid (0 at m = 0),
        cached per box."""
        key = tuple(float(b) for b in box)
        if t.get("box") == key:
            return t["influence"]
        nz = self.grid[2]
        mv, volume = self._m_vectors(box)
        m2 = mv[0] * mv[0] + mv[1] * mv[1] + mv[2] * mv[2]
        mod = t["moduli"][0][:, None, None] * t["moduli"][1][None, :, None] * \
            t["moduli"][2][None, None, :nz // 2 + 1]
        m2[0, 0, 0] = 1.0
        g = np.exp(-np.pi ** 2 * m2 / self.alpha ** 2) / (np.pi * volume * m2 * mod)
        g[0, 0, 0] = 0.0
        t["box"], t["influence"] = key, g
        return g

    def _pme_virial(self, box, spectrum):
        """The reciprocal-space virial (over k_e) from the charge grid's spectrum
        (``rfftn`` of the grid): sum over m of E_m [delta_ab - 2 (1 / m^2 + pi^2 / alpha^2)
        m_a m_b], E_m = g(m) |F(m)|^2 / 2 on the whole grid (Essmann et al. 1995, eq. 2.52;
        the moduli B(m) do not depend on the box)."""
        t = self._cache[1]
        g = self._influence(box, t)
        nz = self.grid[2]
        weight = np.full(nz // 2 + 1, 2.0)
        weight[0] = 1.0
        if nz % 2 == 0:
            weight[-1] = 1.0
        e_m = 0.5 * g * weight[None, None, :] * (spectrum.real ** 2 + spectrum.imag ** 2)
        mv, _ = self._m_vectors(box)
        m2 = mv[0] ** 2 + mv[1] ** 2 + mv[2] ** 2
        m2[0, 0, 0] = 1.0  # E_m = 0 there
        c = 2.0 * (1.0 / m2 + np.pi ** 2 / self.alpha ** 2) * e_m
        w = np.eye(3) * e_m.sum()
        for a in range(3):
            for b in range(a, 3):
                w[a, b] -= float(np.sum(c * mv[a] * mv[b]))
                w[b, a] = w[a, b]
        return w

    def energy_forces(self, x, box, particles, virial=None):
        """Energy [eV] and (n, 3) forces [eV/Å] on the positions ``x`` [Å] of ``particles``
        in the kernel box ``box`` (:mod:`potentials.kernel`); with ``virial`` (a 3x3 array), its
        virial [eV] is added there (:mod:`potentials.virial`)."""
        import scipy.fft

        t = self._setup(np.ascontiguousarray(particles, dtype=np.int64))
        x = np.ascontiguousarray(x, dtype=np.float64)
        box = np.ascontiguousarray(box, dtype=np.float64)
        forces = np.zeros_like(x)
        w = np.zeros((3, 3))
        recip, volume = reciprocal(box)
        bad = np.flatnonzero(~np.isfinite(x).all(axis=1))
        if bad.size:
            raise FloatingPointError(f"{type(self).__name__}: particle {int(bad[0])} (local) has "
                                     f"a non-finite position {x[bad[0]].tolist()}")
        if self.method == "pme":
            _grid_points(x, recip, t["ngrid"], self.order, t["base"], t["theta"], t["dtheta"])
            _spread(t["q"], t["ngrid"], self.order, t["base"], t["theta"], t["grid"])
            g = self._influence(box, t)
            spectrum = scipy.fft.rfftn(t["grid"])
            if virial is not None:
                w += self._pme_virial(box, spectrum)
            phi = scipy.fft.irfftn(g * spectrum, s=t["grid"].shape)
            phi *= phi.size
            energy = 0.5 * float(np.sum(t["grid"] * phi))
            _gather(t["q"], recip, t["ngrid"], self.order, t["base"], t["theta"], t["dtheta"],
                    phi, forces)
        else:
            energy = _ewald_kspace(x, recip, volume, t["q"], self.alpha,
                                   np.array(self.kmax, np.int64), forces, w)
        energy += _excluded_pairs(x, box, t["pairs"], t["qq"], self.alpha, forces, w)
        energy -= self.alpha / _SQRT_PI * t["q2"]
        background = -math.pi * t["total"] ** 2 / (2.0 * volume * self.alpha ** 2)
        energy += background
        forces *= self.coulomb
        if virial is not None:  # the background ~ 1 / V: its virial is itself on the diagonal
            virial += self.coulomb * (w + background * np.eye(3))
        return self.coulomb * energy, forces

    def python_energy_forces(self, positions, particles, sim):
        """The event's evaluation (avimd calls it with the subsystem's positions)."""
        return self.energy_forces(positions, sim.box, particles)

    def evaluate(self, positions, box, particles=None):
        x = np.ascontiguousarray(positions, dtype=np.float64)
        p = np.arange(len(x)) if particles is None else np.asarray(particles, np.int64)
        energy, fl = self.energy_forces(x[p], box, p)
        forces = np.zeros_like(x)
        forces[p] = fl
        return energy, forces

    def evaluate_virial(self, positions, box, particles=None):
        x = np.ascontiguousarray(positions, dtype=np.float64)
        p = np.arange(len(x)) if particles is None else np.asarray(particles, np.int64)
        w = np.zeros((3, 3))
        energy, fl = self.energy_forces(x[p], box, p, virial=w)
        forces = np.zeros_like(x)
        forces[p] = fl
        return energy, forces, w

    def parameters(self):
        return {"charges": self.charges, "alpha": self.alpha, "method": self.method,
                "grid": self.grid, "kmax": self.kmax, "order": self.order,
                "exclusions": self.exclusions, "coulomb": self.coulomb}


class EwaldExclusions(CoulombPairs):
    """The excluded pairs' correction of an Ewald sum on its own: V = -k_e q_i q_j erf(alpha
    r) / r over the pairs, the share of each pair that the reciprocal sum holds, taken out
    (E_excl of the module docstring). :class:`EwaldSum` includes it when given the exclusions;
    given ``exclusions=None`` there, this makes it a subsystem of its own, which a
    multiple-time-step plan can put on any step: OpenMM's MTSIntegrator evaluates it with the
    direct space, as ``avimd.forcefield.from_openmm`` does by default
    (``NonbondedForce.direct.exclusions``).

    Parameters
    ----------
    pairs : array_like of int, shape (m, 2)
        Global atom indices.
    charge_products : float or array_like, shape (m,)
        q_i q_j [e²] (the unscaled charges' product: OpenMM's exceptions take out the whole
        reciprocal share, whatever their own chargeProd).
    alpha : float or array_like, shape (m,)
        The Ewald splitting parameter [1/Å] of the sum the pairs belong to.
    coulomb : float
        k_e [eV Å / e²] (default :data:`potentials.nonbonded.COULOMB`).
    """

    ranges = {"alpha": dict(minimum=0.0, unit="1/Å")}

    def __init__(self, pairs, charge_products, alpha, coulomb=None):
        super().__init__(pairs, coulomb, charge_products=charge_products, alpha=alpha)


__all__ = ["EwaldSum", "EwaldExclusions", "pme_parameters", "ewald_parameters",
           "spline_moduli"]
