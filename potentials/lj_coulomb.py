"""Lennard-Jones plus Coulomb in the forms of OpenMM's ``NonbondedForce``: the direct part
(:class:`LJCoulomb`) and the listed pairs that replace it (:class:`LJCoulombPairs`, OpenMM's
exceptions); and CHARMM's Lennard-Jones by type pair (:class:`TabulatedLJ`, OpenMM's
CustomNonbondedForce of a type table).

Per atom i: charge q_i [e], sigma_i [Å], epsilon_i [eV]; Lorentz-Berthelot mixing,
sigma_ij = (sigma_i + sigma_j) / 2, eps_ij = sqrt(eps_i eps_j). Pair energy
4 eps_ij [(sigma_ij/r)^12 - (sigma_ij/r)^6] + k_e q_i q_j c(r) with, by ``method``:

===============  ==========================================================================
``"nocutoff"``   c = 1/r over every pair (no cutoff, no periodic box)
``"cutoff"``     reaction field inside r_c: c = 1/r + k_rf r^2 - c_rf, k_rf = (eps_s - 1) /
                 ((2 eps_s + 1) r_c^3), c_rf = 3 eps_s / ((2 eps_s + 1) r_c) (eps_s: the
                 solvent's dielectric, ``dielectric``); OpenMM's CutoffNonPeriodic and
                 CutoffPeriodic (periodic when the box is)
``"ewald"``      the real-space part of an Ewald sum, c = erfc(alpha r)/r inside r_c (OpenMM's
                 Ewald and PME; the rest is :mod:`potentials.ewald`)
===============  ==========================================================================

With a cutoff, both terms are truncated at r_c and not shifted, as OpenMM does (energy jumps
where a pair crosses r_c). ``switch`` = r_s multiplies the LJ term by OpenMM's switch
S = 1 - 10 x^3 + 15 x^4 - 6 x^5, x = (r - r_s)/(r_c - r_s). ``dispersion_correction`` adds
OpenMM's long-range LJ correction, a constant C / V for the box volume V, with C from the
atom classes (:func:`dispersion_coefficient`).

Excluded pairs (``exclusions``: OpenMM's exceptions, every one of them) have no direct term
here: their interaction, if any, is a :class:`LJCoulombPairs` term (plain 1/r and LJ, no
cutoff, as OpenMM computes exceptions).
"""

import math

import numpy as np
from numba import njit

from . import neighbors, registry
from .base import (CoulombPairs, check_charge_count, flag, number, numeric_array,
                   per_atom_values)
from .errors import InputError
from .kernel import FASTMATH, add_pair_force, image
from .nonbonded import COULOMB, PART_ALL, PART_FAR, PART_NEAR, _switched
from .pair import PairPotential
from .pair_loop import all_pairs, pair_rows_triclinic, pair_rows_virial

METHOD_NOCUTOFF = 0
METHOD_CUTOFF = 1
METHOD_EWALD = 2
METHODS = {"nocutoff": METHOD_NOCUTOFF, "cutoff": METHOD_CUTOFF, "ewald": METHOD_EWALD}

_TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)


@njit(cache=True, inline="always")
def lj_switched(e, fr, r, r_s, r_c):
    """(S e, -d(S U)/dr / r) of a pair's LJ energy e and fr = -dU/dr / r at r in [r_s, r_c]:
    OpenMM's switch S = 1 - 10 x^3 + 15 x^4 - 6 x^5, x = (r - r_s)/(r_c - r_s)."""
    x = (r - r_s) / (r_c - r_s)
    x2 = x * x
    s = 1.0 + x2 * x * (-10.0 + x * (15.0 - 6.0 * x))
    ds = x2 * (-30.0 + x * (60.0 - 30.0 * x)) / (r_c - r_s)  # dS/dr
    return e * s, fr * s - e * ds / r


@njit(cache=True, inline="always")
def _lj_coulomb(r2, qq, eps, sig, method, k_rf, c_rf, r_s, r_c):
    """Energy and -dV/dr / r of one pair (qq = k_e q_i q_j, eps and sig mixed) for the methods
    without Ewald (``method`` METHOD_CUTOFF: the reaction field; else plain Coulomb); the
    Ewald direct part is :func:`_ewald_pair`'s."""
    energy = 0.0
    fr = 0.0
    if eps != 0.0:
        sr2 = sig * sig / r2
        sr6 = sr2 * sr2 * sr2
        e_lj = 4.0 * eps * (sr6 * sr6 - sr6)
        f_lj = 24.0 * eps * (2.0 * sr6 * sr6 - sr6) / r2
        if r_s > 0.0 and r2 > r_s * r_s:
            e_lj, f_lj = lj_switched(e_lj, f_lj, math.sqrt(r2), r_s, r_c)
        energy += e_lj
        fr += f_lj
    if qq != 0.0:
        r = math.sqrt(r2)
        if method == METHOD_CUTOFF:
            energy += qq * (1.0 / r + k_rf * r2 - c_rf)
            fr += qq * (1.0 / (r2 * r) - 2.0 * k_rf)
        else:
            energy += qq / r
            fr += qq / (r2 * r)
    return energy, fr


#: The table of the Ewald real-space part, in y = (alpha r)^2 so that its lookup waits for
#: neither a square root nor a division: erfc(alpha r) / r = 1/r - alpha E(y) with
#: E(y) = erf(sqrt y) / sqrt y, entire in y, and -d/dr / r of it = 1/r^3 + 2 alpha^3 E'(y).
#: E and E' are ERFC_PIECES polynomials of degree ERFC_DEGREE on equal pieces of [0, y_max]
#: (y_max = (alpha times the list's reach)^2), each fitted at Chebyshev nodes; relative error
#: 1.1e-15 (2e4 random y). One branch-free lookup instead of libm's piecewise erfc (whose
#: branches on x a liquid's random distances mispredict) and exp; in y rather than in alpha r,
#: the lookup runs beside the square root and division instead of after them (villin's direct
#: part 25% faster, benchmarks/README.md "Force field").
ERFC_PIECES = 64
ERFC_DEGREE = 7


def erf_over_root(y):
    """(E(y), E'(y)) for E(y) = erf(sqrt y) / sqrt y, y >= 0 (an array): the Taylor series
    below y = 2 (where E' in closed form cancels), the closed form above."""
    from scipy.special import erf

    y = np.asarray(y, dtype=float)
    small = np.minimum(y, 2.0)
    series, d_series = np.zeros_like(y), np.zeros_like(y)
    for m in range(40, 0, -1):  # Horner in y; terms 2^m / m! past m = 40: below 1e-30
        a = (-1.0) ** m / (math.factorial(m) * (2 * m + 1))
        series = (series + a) * small
        d_series = d_series * small + m * a
    series += 1.0
    large = np.maximum(y, 2.0)
    root = np.sqrt(large)
    e_large = erf(root) / root
    de_large = (_TWO_OVER_SQRT_PI * np.exp(-large) - e_large) / (2.0 * large)
    return (np.where(y < 2.0, _TWO_OVER_SQRT_PI * series, e_large),
            np.where(y < 2.0, _TWO_OVER_SQRT_PI * d_series, de_large))


def real_space_table(y_max):
    """(2 ERFC_PIECES, ERFC_DEGREE + 1) power-basis coefficients in t = y / h - (k + 1/2) on
    the pieces [k h, (k + 1) h] of [0, y_max]: E(y) in rows 0..P-1, E'(y) in rows P..2P-1
    (:func:`erf_over_root`)."""
    h = y_max / ERFC_PIECES
    nodes = np.cos(np.pi * (np.arange(4 * ERFC_DEGREE) + 0.5) / (4 * ERFC_DEGREE)) / 2
    vander = np.vander(nodes, ERFC_DEGREE + 1, increasing=True)
    e, de = erf_over_root((np.arange(ERFC_PIECES)[:, None] + 0.5 + nodes) * h)
    return np.linalg.lstsq(vander, np.concatenate([e, de]).T, rcond=None)[0].T


@njit(cache=True, inline="always")
def _erf_over_root(u, params, row0):
    """(E(y), E'(y)) from the table in params rows row0.. (:func:`real_space_table`) at
    u = y / h; y beyond the table is clamped to its last piece (those pairs lie past the
    cutoff: masked)."""
    k = min(int(u), ERFC_PIECES - 1)
    t = u - (k + 0.5)
    c = params[row0 + k]
    g = params[row0 + ERFC_PIECES + k]
    p = c[7]
    q = g[7]
    for d in range(6, -1, -1):
        p = p * t + c[d]
        q = q * t + g[d]
    return p, q


@njit(cache=True, inline="always")
def _ewald_pair(ctx, params, j, r2):
    """LJ + erfc(alpha r)/r Coulomb without branches on the pair (masked past the cutoff):
    the Ewald direct part, the hot loop of a PME system."""
    qi, ei, si, rc2, row0, alpha, inv_h, r_s, r_c, part, r_in, r_out = ctx
    qq = qi * params[1 + j, 0]
    eps = ei * params[1 + j, 1]
    sig = si + params[1 + j, 2]
    inv_r2 = 1.0 / r2
    r = math.sqrt(r2)  # beside the division, not after it
    e_lj = 0.0
    f_lj = 0.0
    if ei != 0.0:  # the same for the whole row (its atom): water's H rows skip LJ
        sr2 = sig * sig * inv_r2
        sr6 = sr2 * sr2 * sr2
        e_lj = 4.0 * eps * (sr6 * sr6 - sr6)
        f_lj = 24.0 * eps * (2.0 * sr6 * sr6 - sr6) * inv_r2
    if r_s > 0.0 and r2 > r_s * r_s:
        e_lj, f_lj = lj_switched(e_lj, f_lj, r, r_s, r_c)
    inv_r = r * inv_r2
    e_y, de_y = _erf_over_root(r2 * inv_h, params, row0)
    e = e_lj + qq * (inv_r - alpha * e_y)
    fr = f_lj + qq * (inv_r * inv_r2 + 2.0 * alpha * alpha * alpha * de_y)
    e, fr = _switched(part, r2, e, fr, r_in, r_out, 0.0, 0.0)
    inside = 1.0 * (r2 < rc2)  # a product, not a select: LLVM made the select a branch
    return e * inside, fr * inside


@njit(cache=True, inline="always")
def _ewald_row(c, params, i):
    return (c[0] * params[1 + i, 0], params[1 + i, 1], params[1 + i, 2]) + c[1:]


@njit(cache=True, inline="always")
def _row(c, params, i):
    """The row function (potentials.pair_loop): atom i's k_e q, sqrt(eps), sigma / 2, then the
    kernel's constants."""
    return (c[0] * params[1 + i, 0], params[1 + i, 1], params[1 + i, 2]) + c[1:]


@njit(cache=True, inline="always")
def _pair(ctx, params, j, r2):
    qi, ei, si, rc2, method, k_rf, c_rf, r_s, r_c, part, r_in, r_out = ctx
    if r2 < rc2:
        e, fr = _lj_coulomb(r2, qi * params[1 + j, 0], ei * params[1 + j, 1],
                            si + params[1 + j, 2], method, k_rf, c_rf, r_s, r_c)
        return _switched(part, r2, e, fr, r_in, r_out, 0.0, 0.0)
    return 0.0, 0.0


#: The parts of a distance split, numbered as :mod:`potentials.nonbonded`'s (whose switch
#: weighting, ``_switched``, serves both).
PARTS = {"all": PART_ALL, "near": PART_NEAR, "far": PART_FAR}


@njit(cache=True, inline="always")
def _nocutoff_pair(ctx, params, j, r2):
    """The pair function of method "nocutoff" (every pair, plain Coulomb)."""
    qi, ei, si, _, method, k_rf, c_rf, r_s, r_c = ctx
    return _lj_coulomb(r2, qi * params[1 + j, 0], ei * params[1 + j, 1], si + params[1 + j, 2],
                       method, k_rf, c_rf, r_s, r_c)


@njit(cache=True, inline="always")
def _listed(x, box, params, iwork, fwork, w, with_virial, tri, part):
    """What every listed method does first: the list made valid (False when the workspace
    overflowed) and, with the virial, the dispersion correction's. Returns ``(ok, off0,
    order0, nb0)`` (:func:`potentials.neighbors.layout`)."""
    rc, skin = params[0, 0], params[0, 1]
    reach = params[0, 9] if part == PART_NEAR else rc  # the near part's list ends at r_out + skin
    n = x.shape[0]
    if not neighbors.ensure(x, box, reach, skin, iwork, fwork, tri):
        return False, 0, 0, 0
    _, _, off0, order0, nb0 = neighbors.layout(iwork, n)
    if with_virial:  # the dispersion correction C / V: its virial -V dE/dV is E on the diagonal
        for a in range(3):
            w[a, a] += params[0, 7]
    return True, off0, order0, nb0


@njit(cache=True, inline="always")
def _ewald(x, box, idx, params, iwork, fwork, forces, w, with_virial, tri, walker):
    """The body of the Ewald (and PME) direct-part kernels: the erfc table follows the
    particle rows."""
    g = params[0]
    rc, skin, alpha, ke, r_s, e_const, r_in, r_out = g[0], g[1], g[2], g[3], g[6], g[7], g[8], \
        g[9]
    part = idx[0, 1]
    n = x.shape[0]
    ok, off0, order0, nb0 = _listed(x, box, params, iwork, fwork, w, with_virial, tri, part)
    if not ok:
        return 0.0
    consts = (ke, rc * rc, 1 + n, alpha, ERFC_PIECES / (rc + skin) ** 2, r_s, rc, part, r_in,
              r_out)
    return e_const + walker(_ewald_row, _ewald_pair, consts, x, box, params, iwork, off0,
                            order0, nb0, 0, n, forces, w, with_virial)


@njit(cache=True, inline="always")
def _cutoff(x, box, idx, params, iwork, fwork, forces, w, with_virial, tri, walker):
    """The body of the reaction-field (method "cutoff") kernels."""
    g = params[0]
    rc, ke, k_rf, c_rf, r_s, e_const, r_in, r_out = g[0], g[3], g[4], g[5], g[6], g[7], g[8], \
        g[9]
    part = idx[0, 1]
    ok, off0, order0, nb0 = _listed(x, box, params, iwork, fwork, w, with_virial, tri, part)
    if not ok:
        return 0.0
    consts = (ke, rc * rc, METHOD_CUTOFF, k_rf, c_rf, r_s, rc, part, r_in, r_out)
    return e_const + walker(_row, _pair, consts, x, box, params, iwork, off0, order0, nb0, 0,
                            x.shape[0], forces, w, with_virial)


@njit(cache=True, inline="always")
def _no_cutoff(x, box, idx, params, iwork, fwork, forces, w, with_virial):
    """The body of the kernels of method "nocutoff" (every pair, no list)."""
    g = params[0]
    consts = (g[3], 0.0, METHOD_NOCUTOFF, g[4], g[5], g[6], g[0])
    return all_pairs(_row, _nocutoff_pair, consts, x, params, iwork, fwork, forces, w,
                     with_virial)


# One kernel per method (the registry's variants, chosen by LJCoulomb for its method), so a run
# compiles the method it uses: the three in one kernel compiled every pair function in every
# variant (38 s for the kernel, 54 s for its triclinic twin on a cold cache in the test suite).

@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_kernel(x, box, idx, params, iwork, fwork, forces):
    """LJ + Coulomb (OpenMM's direct forms) over a Verlet list with the reaction field
    (method "cutoff"). params row 0: [cutoff, skin, alpha, k_e, k_rf, c_rf, switch, constant
    energy (the dispersion correction), r_in, r_out], rows 1..n: [q, sqrt(eps), sigma / 2];
    idx row 0: [method, part]. :func:`lj_coulomb_ewald_kernel` and
    :func:`lj_coulomb_nocutoff_kernel` are the other methods'."""
    return _cutoff(x, box, idx, params, iwork, fwork, forces, forces, False, False,
                   pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_ewald_kernel(x, box, idx, params, iwork, fwork, forces):
    """:func:`lj_coulomb_kernel` with the Ewald direct part erfc(alpha r)/r (method "ewald");
    params rows after the particles' hold the real-space table (:func:`real_space_table`)."""
    return _ewald(x, box, idx, params, iwork, fwork, forces, forces, False, False,
                  pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_nocutoff_kernel(x, box, idx, params, iwork, fwork, forces):
    """:func:`lj_coulomb_kernel` over all pairs without a cutoff (method "nocutoff", open
    boundaries); iwork holds the exclusions, fwork[3n:4n] their marks."""
    return _no_cutoff(x, box, idx, params, iwork, fwork, forces, forces, False)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`lj_coulomb_kernel` in a triclinic box (compiled on first use)."""
    return _cutoff(x, box, idx, params, iwork, fwork, forces, forces, False, True,
                   pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_ewald_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`lj_coulomb_ewald_kernel` in a triclinic box (compiled on first use)."""
    return _ewald(x, box, idx, params, iwork, fwork, forces, forces, False, True,
                  pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_coulomb_kernel`, adding its virial into ``w`` (potentials.virial)."""
    return _cutoff(x, box, idx, params, iwork, fwork, forces, w, True, False, pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_virial_triclinic(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_coulomb_virial` in a triclinic box."""
    return _cutoff(x, box, idx, params, iwork, fwork, forces, w, True, True,
                   pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_ewald_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_coulomb_ewald_kernel`, adding its virial into ``w``."""
    return _ewald(x, box, idx, params, iwork, fwork, forces, w, True, False, pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_ewald_virial_triclinic(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_coulomb_ewald_virial` in a triclinic box."""
    return _ewald(x, box, idx, params, iwork, fwork, forces, w, True, True,
                  pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_coulomb_nocutoff_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_coulomb_nocutoff_kernel`, adding its virial into ``w``."""
    return _no_cutoff(x, box, idx, params, iwork, fwork, forces, w, True)


#: The kernel of each method (the registry's LJCoulomb variants, in its order).
METHOD_KERNELS = {"cutoff": "lj_coulomb_kernel", "ewald": "lj_coulomb_ewald_kernel",
                  "nocutoff": "lj_coulomb_nocutoff_kernel"}


@njit(cache=True, error_model="numpy")
def lj_coulomb_pairs_kernel(x, box, idx, params, iwork, fwork, forces):
    """Listed pairs: V = k_e qq / r + 4 eps [(sigma/r)^12 - (sigma/r)^6], no cutoff; idx rows
    (i, j), params rows (k_e qq, sigma, eps)."""
    energy = 0.0
    for m in range(idx.shape[0]):
        i = idx[m, 0]
        j = idx[m, 1]
        dx, dy, dz = image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box)
        e, fr = _lj_coulomb(dx * dx + dy * dy + dz * dz, params[m, 0], params[m, 2],
                            params[m, 1], METHOD_NOCUTOFF, 0.0, 0.0, 0.0, 0.0)
        energy += e
        add_pair_force(forces, i, j, fr, dx, dy, dz)
    return energy


@njit(cache=True, inline="always")
def _table_row(c, params, i):
    """The row function of :class:`TabulatedLJ`: the first params row of atom i's type's
    table row, then the constants (the types array first)."""
    types = c[0]
    return (1 + types[i] * c[1],) + c


@njit(cache=True, inline="always")
def _table_pair(ctx, params, j, r2):
    """A_ab / r^12 - B_ab / r^6 of the pair's types (a, b), OpenMM's switch past r_s, none
    past the cutoff."""
    base, types, n_types, rc2, r_s, r_c = ctx
    if r2 >= rc2:
        return 0.0, 0.0
    ab = params[base + types[j]]
    inv_r2 = 1.0 / r2
    inv_r6 = inv_r2 * inv_r2 * inv_r2
    e = (ab[0] * inv_r6 - ab[1]) * inv_r6
    fr = (12.0 * ab[0] * inv_r6 - 6.0 * ab[1]) * inv_r6 * inv_r2
    if r_s > 0.0 and r2 > r_s * r_s:
        e, fr = lj_switched(e, fr, math.sqrt(r2), r_s, r_c)
    return e, fr


@njit(cache=True, inline="always")
def _tabulated(x, box, idx, params, iwork, fwork, forces, w, with_virial, tri, walker):
    """The body of the :class:`TabulatedLJ` kernels: params row 0 [cutoff, skin, switch,
    constant energy (the long-range correction)], row 1 + a T + b [A_ab, B_ab]; idx row 0 [T],
    rows 1..n the atoms' types."""
    rc, skin, r_s, e_const = params[0, 0], params[0, 1], params[0, 2], params[0, 3]
    n = x.shape[0]
    if not neighbors.ensure(x, box, rc, skin, iwork, fwork, tri):
        return 0.0
    _, _, off0, order0, nb0 = neighbors.layout(iwork, n)
    if with_virial:  # the long-range correction C / V: its virial -V dE/dV is E on the diagonal
        for a in range(3):
            w[a, a] += e_const
    consts = (idx[1:, 0], idx[0, 0], rc * rc, r_s, rc)
    return e_const + walker(_table_row, _table_pair, consts, x, box, params, iwork, off0,
                            order0, nb0, 0, n, forces, w, with_virial)


@njit(cache=True, inline="always")
def _tabulated_all_pairs(x, box, idx, params, iwork, fwork, forces, w, with_virial):
    """Every pair i < j not excluded, no cutoff and no switch (OpenMM's NoCutoff)."""
    consts = (idx[1:, 0], idx[0, 0], math.inf, 0.0, 1.0)  # no cutoff, no switch
    return all_pairs(_table_row, _table_pair, consts, x, params, iwork, fwork, forces, w,
                     with_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def tabulated_lj_nocutoff_kernel(x, box, idx, params, iwork, fwork, forces):
    """:func:`tabulated_lj_kernel` over all pairs, no cutoff (open boundaries); iwork holds
    the exclusions, fwork[3n:4n] their marks."""
    return _tabulated_all_pairs(x, box, idx, params, iwork, fwork, forces, forces, False)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def tabulated_lj_nocutoff_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`tabulated_lj_nocutoff_kernel`, adding its virial into ``w``."""
    return _tabulated_all_pairs(x, box, idx, params, iwork, fwork, forces, w, True)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def tabulated_lj_kernel(x, box, idx, params, iwork, fwork, forces):
    """LJ by atom-type pair over a Verlet list (:class:`TabulatedLJ`)."""
    return _tabulated(x, box, idx, params, iwork, fwork, forces, forces, False, False,
                      pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def tabulated_lj_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`tabulated_lj_kernel` in a triclinic box (compiled on first use)."""
    return _tabulated(x, box, idx, params, iwork, fwork, forces, forces, False, True,
                      pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def tabulated_lj_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`tabulated_lj_kernel`, adding its virial into ``w`` (potentials.virial)."""
    return _tabulated(x, box, idx, params, iwork, fwork, forces, w, True, False,
                      pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def tabulated_lj_virial_triclinic(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`tabulated_lj_virial` in a triclinic box."""
    return _tabulated(x, box, idx, params, iwork, fwork, forces, w, True, True,
                      pair_rows_triclinic)


def switch_integral(power, r_s, r_c):
    """J_n = int_{r_s}^{r_c} (1 - S(r)) r^(2-n) dr + r_c^(3-n) / (n - 3): the part of
    int r^(2-n) dr over [r_s, inf) that the switched, truncated potential leaves out (r_s =
    r_c: no switch). Gauss-Legendre with 64 nodes (the integrand is smooth on the interval)."""
    tail = r_c ** (3 - power) / (power - 3)
    if r_s >= r_c:
        return tail
    t, w = np.polynomial.legendre.leggauss(64)
    r = r_s + (r_c - r_s) * (t + 1.0) / 2.0
    x = (r - r_s) / (r_c - r_s)
    s = 1.0 - 10.0 * x ** 3 + 15.0 * x ** 4 - 6.0 * x ** 5
    return float(np.sum(w * (1.0 - s) * r ** (2.0 - power)) * (r_c - r_s) / 2.0) + tail


def dispersion_coefficient(sigma, epsilon, cutoff, switch=None):
    """OpenMM's long-range dispersion correction as a coefficient C [eV Å³] (energy C / V).

    Atoms fall into classes of equal (sigma, epsilon), mixed by Lorentz-Berthelot into the
    A = 4 eps sigma^12, B = 4 eps sigma^6 of each pair of classes
    (:func:`class_dispersion_coefficient`; OpenMM's
    ``NonbondedForceImpl::calcDispersionCorrection``)."""
    sigma = np.asarray(sigma, float)
    epsilon = np.asarray(epsilon, float)
    classes, counts = np.unique(np.column_stack([sigma, epsilon]), axis=0, return_counts=True)
    s6 = (0.5 * (classes[:, None, 0] + classes[None, :, 0])) ** 6
    e4 = 4.0 * np.sqrt(classes[:, None, 1] * classes[None, :, 1])
    return class_dispersion_coefficient(counts, e4 * s6 * s6, e4 * s6, cutoff, switch)


def class_dispersion_coefficient(counts, acoef, bcoef, cutoff, switch=None):
    """The long-range correction C [eV Å³] (energy C / V) of A_ab / r^12 - B_ab / r^6 between
    classes of atoms (``counts`` atoms each; A, B [eV Å¹²], [eV Å⁶] per pair of classes): the
    average of A J_12 - B J_6 over the N (N + 1) / 2 pairs of atoms (a class with itself
    n (n + 1) / 2 times, two classes n_a n_b times) times 2 pi N^2 (OpenMM's rule for
    NonbondedForce and CustomNonbondedForce; J_n from :func:`switch_integral`)."""
    counts = np.asarray(counts, float)
    n = counts.sum()
    r_s = cutoff if switch is None else switch
    j12, j6 = switch_integral(12, r_s, cutoff), switch_integral(6, r_s, cutoff)
    pairs = np.outer(counts, counts)
    np.fill_diagonal(pairs, counts * (counts + 1) / 2.0)
    pairs = np.triu(pairs)  # each pair of classes once
    total = np.sum(pairs * (np.asarray(acoef) * j12 - np.asarray(bcoef) * j6))
    return 2.0 * math.pi * n * n * total / (n * (n + 1) / 2.0)


class LJCoulomb(PairPotential):
    """Lennard-Jones plus Coulomb in OpenMM's direct forms (module docstring).

    Parameters
    ----------
    charges, sigma, epsilon : array_like, shape (n_atoms,)
        Per-atom charge [e], sigma [Å] and epsilon [eV] of every atom of the system.
    method : {"nocutoff", "cutoff", "ewald"}
        The Coulomb form (module docstring).
    cutoff : float
        r_c [Å] (ignored by "nocutoff").
    coulomb : float
        k_e [eV Å / e²]; :data:`potentials.nonbonded.COULOMB` by default (OpenMM imports pass
        OpenMM's own value, converted).
    alpha : float
        Ewald splitting parameter [1/Å] ("ewald").
    dielectric : float
        eps_s of the reaction field ("cutoff"; OpenMM's default 78.3).
    switch : float, optional
        r_s [Å] of the LJ switch (below the cutoff).
    dispersion_correction : bool
        Add OpenMM's long-range LJ correction C / V (periodic box only).
    exclusions : array_like of int, shape (m, 2), optional
        Pairs with no direct term (global indices).
    skin : float
        Verlet-list skin [Å].
    split : (float, float), optional
        (r_in, r_out) [Å] of a distance split for multiple time steps, with ``part``: "near"
        is S(r) U(r) over a list reaching r_out only, "far" (1 - S(r)) U(r) plus the
        dispersion correction, S the C2 switch from 1 at r_in to 0 at r_out; near + far is the
        whole potential (to round-off).
    part : {"all", "near", "far"}
    """

    can_share = False

    def __init__(self, charges, sigma, epsilon, method="cutoff", cutoff=10.0, coulomb=None,
                 alpha=0.0, dielectric=78.3, switch=None, dispersion_correction=False,
                 exclusions=None, skin=1.0, split=None, part="all"):
        name = type(self).__name__
        if method not in METHODS:
            raise InputError(f"{name}: method must be one of {sorted(METHODS)}, got {method!r}")
        self.method = method
        self.kernel = registry.kernel("LJCoulomb", METHOD_KERNELS[method])
        super().__init__(cutoff, skin, exclusions)
        self.charges, per_atom = per_atom_values(name, charges, sigma=sigma, epsilon=epsilon)
        self.sigma, self.epsilon = per_atom["sigma"], per_atom["epsilon"]
        for key, arr in (("sigma", self.sigma), ("epsilon", self.epsilon)):
            bad = np.flatnonzero(arr < 0)
            if bad.size:
                raise InputError(f"{name}: {key}[{bad[0]}] = {arr[bad[0]]:g} must be >= 0")
        self.coulomb = COULOMB if coulomb is None else number(coulomb, "coulomb", name,
                                                              positive=True)
        self.alpha = number(alpha, "alpha", name, minimum=0.0, unit="1/Å")
        if method == "ewald" and self.alpha <= 0.0:
            raise InputError(f"{name}: method 'ewald' needs alpha > 0 [1/Å], got {alpha!r}")
        self.dielectric = number(dielectric, "dielectric", name, minimum=1.0)
        self.switch = None if switch is None else number(switch, "switch", name, positive=True,
                                                         unit="Å")
        if self.switch is not None and self.switch >= self.cutoff:
            raise InputError(f"{name}: switch {self.switch:g} Å must be below the cutoff "
                             f"{self.cutoff:g} Å")
        self.dispersion_correction = flag(dispersion_correction, "dispersion_correction", name)
        if self.dispersion_correction and method == "nocutoff":
            raise InputError(f"{name}: the dispersion correction needs a cutoff and a periodic "
                             "box (method 'nocutoff' has neither)")
        if part not in PARTS:
            raise InputError(f"{name}: part must be one of {sorted(PARTS)}, got {part!r}")
        self.part = part
        self.split = None
        if part != "all" or split is not None:
            try:
                radii = tuple(float(v) for v in split)
            except (TypeError, ValueError):
                radii = ()
            if part == "all" or len(radii) != 2 or not 0.0 < radii[0] < radii[1] <= \
                    self.cutoff or method == "nocutoff":
                raise InputError(f"{name}: a distance split needs split=(r_in, r_out) with 0 < "
                                 f"r_in < r_out <= cutoff ({self.cutoff:g} Å), part 'near' or "
                                 f"'far' and a cutoff method; got split={split!r}, "
                                 f"part={part!r}, method={method!r}")
            self.split = radii
        self.translation_invariant = True
        self.rotation_invariant = True

    def validate(self, particles, n_atoms, box, where):
        name = type(self).__name__
        check_charge_count(self, n_atoms, where)
        if self.method == "nocutoff" and (np.asarray(box)[:3] > 0).any():
            raise InputError(f"{where}: {name} method 'nocutoff' is for open boundaries; the "
                             f"box is periodic ({np.asarray(box).tolist()} Å): use 'cutoff' "
                             "or 'ewald'")
        if self.dispersion_correction and not (np.asarray(box)[:3] > 0).all():
            raise InputError(f"{where}: {name}: the dispersion correction needs a box periodic "
                             f"on all three axes, got {np.asarray(box).tolist()} Å")
        if self.method != "nocutoff":
            super().validate(particles, n_atoms, box, where)

    def list_reach(self):
        reach = self.split[1] if self.part == "near" else self.cutoff
        return reach + self.skin

    def reaction_field(self):
        """(k_rf [1/Å³], c_rf [1/Å]) of the reaction field (zeros unless method "cutoff")."""
        if self.method != "cutoff":
            return 0.0, 0.0
        e, rc = self.dielectric, self.cutoff
        return (e - 1.0) / ((2.0 * e + 1.0) * rc ** 3), 3.0 * e / ((2.0 * e + 1.0) * rc)

    def dispersion_energy(self, box):
        """The dispersion correction [eV] in a box of lengths ``box`` [Å] (0 without it)."""
        if not self.dispersion_correction or self.part == "near":
            return 0.0
        return dispersion_coefficient(self.sigma, self.epsilon, self.cutoff,
                                      self.switch) / float(np.prod(box[:3]))

    def params_in_box(self, params, box):
        out = params.copy()
        out[0, 7] = self.dispersion_energy(box)  # (1/V)
        return out

    def arrays(self, particles, positions, box):
        n = len(particles)
        params = np.zeros((1 + n, 10))
        k_rf, c_rf = self.reaction_field()
        r_in, r_out = self.split if self.split is not None else (0.0, 0.0)
        params[0, 8:] = r_in, r_out
        params[0, :8] = [self.cutoff, self.skin, self.alpha, self.coulomb, k_rf, c_rf,
                     0.0 if self.switch is None else self.switch, self.dispersion_energy(box)]
        params[1:, 0] = self.charges[particles]
        params[1:, 1] = np.sqrt(self.epsilon[particles])
        params[1:, 2] = 0.5 * self.sigma[particles]
        if self.method == "ewald":  # E(y) on [0, (alpha (cutoff + skin))^2]: the list's reach
            table = real_space_table((self.alpha * (self.cutoff + self.skin)) ** 2)
            params = np.concatenate([params, np.pad(table, ((0, 0), (0, 2)))])
        idx = np.array([[METHODS[self.method], PARTS[self.part]]], np.int64)
        if self.method == "nocutoff":
            iwork = neighbors.fresh(n, 0, self.exclusion_csr(particles))
            return idx, params, iwork, np.zeros(4 * n)
        reach = self.split[1] if self.part == "near" else self.cutoff
        iwork, fwork = neighbors.allocate(positions[particles], box, reach + self.skin,
                                          self.exclusion_csr(particles))
        return idx, params, iwork, fwork

    def check_workspace(self, iwork, fwork, fresh_iwork, fresh_fwork):
        if self.method == "nocutoff":
            if not np.array_equal(iwork, fresh_iwork) or len(fwork) != len(fresh_fwork):
                return "its exclusion table differs from this potential's"
            return None
        return super().check_workspace(iwork, fwork, fresh_iwork, fresh_fwork)

    def parameters(self):
        return {"charges": self.charges, "sigma": self.sigma, "epsilon": self.epsilon,
                "method": self.method, "cutoff": self.cutoff, "coulomb": self.coulomb,
                "alpha": self.alpha, "dielectric": self.dielectric, "switch": self.switch,
                "dispersion_correction": self.dispersion_correction,
                "exclusions": self.exclusions, "skin": self.skin, "split": self.split,
                "part": self.part}


class LJCoulombPairs(CoulombPairs):
    """Listed pairs with their own parameters, V = k_e qq / r + 4 eps [(sigma/r)^12 -
    (sigma/r)^6], no cutoff (OpenMM's NonbondedForce exceptions: scaled 1-4 pairs).

    Parameters
    ----------
    pairs : array_like of int, shape (m, 2)
        Global atom indices.
    charge_products : float or array_like, shape (m,)
        qq [e²] (already scaled: OpenMM's chargeProd).
    sigma : float or array_like, shape (m,)
        [Å].
    epsilon : float or array_like, shape (m,)
        [eV] (already mixed and scaled).
    coulomb : float
        k_e [eV Å / e²] (default :data:`potentials.nonbonded.COULOMB`).
    """

    ranges = {"sigma": dict(minimum=0.0, unit="Å"), "epsilon": dict(minimum=0.0, unit="eV")}

    def __init__(self, pairs, charge_products, sigma, epsilon, coulomb=None):
        super().__init__(pairs, coulomb, charge_products=charge_products, sigma=sigma,
                         epsilon=epsilon)


class TabulatedLJ(PairPotential):
    """Lennard-Jones by atom-type pair, V = sum A_ab / r^12 - B_ab / r^6 over the pairs within
    the cutoff, a and b the two atoms' types: CHARMM's Lennard-Jones with its pair-specific
    NBFIX values, as OpenMM builds it (a CustomNonbondedForce ``acoef(type1, type2)/r^12 -
    bcoef(type1, type2)/r^6`` with two Discrete2DFunction tables). Truncated at the cutoff and
    not shifted; ``switch`` = r_s multiplies V by OpenMM's switch S (module docstring).

    Parameters
    ----------
    types : array_like of int, shape (n_atoms,)
        The type of every atom of the system, 0 .. T - 1.
    acoef, bcoef : array_like, shape (T, T)
        A [eV Å¹²] and B [eV Å⁶] of each pair of types (symmetric).
    cutoff : float or None
        r_c [Å]; None: every pair, no cutoff (OpenMM's NoCutoff, open boundaries only).
    switch : float, optional
        r_s [Å] of the switch (below the cutoff).
    exclusions : array_like of int, shape (m, 2), optional
        Pairs with no term (global indices).
    skin : float
        Verlet-list skin [Å].
    dispersion_correction : bool
        Add the long-range correction C / V for the box volume V (periodic box only), OpenMM's
        for a CustomNonbondedForce (:func:`class_dispersion_coefficient`, the types as the
        classes).
    """

    can_share = False

    def __init__(self, types, acoef, bcoef, cutoff, switch=None, exclusions=None, skin=1.0,
                 dispersion_correction=False):
        name = type(self).__name__
        self.method = "nocutoff" if cutoff is None else "cutoff"
        self.dispersion_correction = flag(dispersion_correction, "dispersion_correction", name)
        if cutoff is None:
            if switch is not None:
                raise InputError(f"{name}: a switch needs a cutoff")
            if self.dispersion_correction:
                raise InputError(f"{name}: the long-range correction needs a cutoff")
            self.kernel = registry.kernel("TabulatedLJ", "tabulated_lj_nocutoff_kernel")
        super().__init__(1.0 if cutoff is None else cutoff, skin, exclusions)
        t = np.asarray(types)
        if t.ndim != 1 or (t.size and not np.issubdtype(t.dtype, np.integer)):
            raise InputError(f"{name}: types must be one integer per atom (1-D), got "
                             f"{t.dtype} array of shape {t.shape}")
        self.types = t.astype(np.int64)
        tables = {}
        for key, value in (("acoef", acoef), ("bcoef", bcoef)):
            a = numeric_array(value, key, name)
            if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
                raise InputError(f"{name}: {key} must be a square (T, T) table, got shape "
                                 f"{a.shape}")
            if not np.isfinite(a).all():
                raise InputError(f"{name}: {key} holds non-finite values")
            if not np.array_equal(a, a.T):
                i, j = np.argwhere(a != a.T)[0]
                raise InputError(f"{name}: {key} is not symmetric: [{i}, {j}] = {a[i, j]:g}, "
                                 f"[{j}, {i}] = {a[j, i]:g}")
            tables[key] = a
        if tables["acoef"].shape != tables["bcoef"].shape:
            raise InputError(f"{name}: acoef {tables['acoef'].shape} and bcoef "
                             f"{tables['bcoef'].shape} must have the same shape")
        self.acoef, self.bcoef = tables["acoef"], tables["bcoef"]
        n_types = self.acoef.shape[0]
        bad = np.flatnonzero((self.types < 0) | (self.types >= n_types))
        if bad.size:
            raise InputError(f"{name}: atom {bad[0]} has type {self.types[bad[0]]}, but the "
                             f"tables have {n_types} types (0 .. {n_types - 1})")
        self.switch = None if switch is None else number(switch, "switch", name, positive=True,
                                                         unit="Å")
        if self.switch is not None and self.switch >= self.cutoff:
            raise InputError(f"{name}: switch {self.switch:g} Å must be below the cutoff "
                             f"{self.cutoff:g} Å")
        self.translation_invariant = True
        self.rotation_invariant = True

    def validate(self, particles, n_atoms, box, where):
        if len(self.types) != n_atoms:
            raise InputError(f"{where}: TabulatedLJ has {len(self.types)} types for {n_atoms} "
                             "atoms (give one per atom of the system)")
        if self.method == "nocutoff":
            if (np.asarray(box)[:3] > 0).any():
                raise InputError(f"{where}: TabulatedLJ without a cutoff is for open "
                                 f"boundaries; the box is periodic ({np.asarray(box).tolist()} "
                                 "Å): give a cutoff")
            return
        if self.dispersion_correction and not (np.asarray(box)[:3] > 0).all():
            raise InputError(f"{where}: TabulatedLJ: the long-range correction needs a box "
                             f"periodic on all three axes, got {np.asarray(box).tolist()} Å")
        super().validate(particles, n_atoms, box, where)

    def dispersion_energy(self, box):
        """The long-range correction [eV] in a box of lengths ``box`` [Å] (0 without it)."""
        if not self.dispersion_correction:
            return 0.0
        counts = np.bincount(self.types, minlength=self.acoef.shape[0])
        return class_dispersion_coefficient(counts, self.acoef, self.bcoef, self.cutoff,
                                            self.switch) / float(np.prod(box[:3]))

    def params_in_box(self, params, box):
        out = params.copy()
        out[0, 3] = self.dispersion_energy(box)  # (1/V)
        return out

    def arrays(self, particles, positions, box):
        n_types = self.acoef.shape[0]
        params = np.zeros((1 + n_types * n_types, 4))
        params[0] = [self.cutoff, self.skin, 0.0 if self.switch is None else self.switch,
                     self.dispersion_energy(box)]
        params[1:, 0] = self.acoef.ravel()
        params[1:, 1] = self.bcoef.ravel()
        idx = np.zeros((1 + len(particles), 1), np.int64)
        idx[0, 0] = n_types
        idx[1:, 0] = self.types[particles]
        n = len(particles)
        if self.method == "nocutoff":
            return idx, params, neighbors.fresh(n, 0, self.exclusion_csr(particles)), \
                np.zeros(4 * n)
        iwork, fwork = neighbors.allocate(positions[particles], box, self.cutoff + self.skin,
                                          self.exclusion_csr(particles))
        return idx, params, iwork, fwork

    def check_workspace(self, iwork, fwork, fresh_iwork, fresh_fwork):
        if self.method == "nocutoff":
            if not np.array_equal(iwork, fresh_iwork) or len(fwork) != len(fresh_fwork):
                return "its exclusion table differs from this potential's"
            return None
        return super().check_workspace(iwork, fwork, fresh_iwork, fresh_fwork)

    def parameters(self):
        return {"types": self.types, "acoef": self.acoef, "bcoef": self.bcoef,
                "cutoff": None if self.method == "nocutoff" else self.cutoff,
                "switch": self.switch, "exclusions": self.exclusions, "skin": self.skin,
                "dispersion_correction": self.dispersion_correction}


__all__ = ["LJCoulomb", "LJCoulombPairs", "TabulatedLJ", "lj_coulomb_kernel",
           "lj_coulomb_ewald_kernel", "lj_coulomb_nocutoff_kernel", "lj_coulomb_pairs_kernel",
           "tabulated_lj_kernel", "tabulated_lj_nocutoff_kernel", "dispersion_coefficient",
           "class_dispersion_coefficient", "switch_integral"]
