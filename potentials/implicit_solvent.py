"""Implicit solvent: the generalized Born model with the HCT and OBC Born radii and the ACE
surface term, as OpenMM's ``GBSAOBCForce`` and its ``implicit/*.xml`` force fields compute them
(:class:`GeneralizedBorn`).

Per atom i: charge q_i [e], offset radius rho_i = R_i - offset and scaled offset radius
s_i = S_i rho_i [Å] (R_i the intrinsic radius, S_i the HCT scale factor). The pairwise
descreening integral (Hawkins, Cramer and Truhlar 1996)

    I_i = sum_{j != i} g(r_ij; rho_i, s_j),
    g = 1/2 [1/L - 1/U + (r - s^2/r)(1/U^2 - 1/L^2)/4 + ln(L/U)/(2r)]   where r + s >= rho,
    U = r + s, L = max(rho, |r - s|), and 0 otherwise

(``inside=True`` adds 1/rho - 1/L where atom i lies wholly inside j's scaled sphere, rho < s -
r, as OpenMM's GBSAOBCForce does; its ``implicit/*.xml`` CustomGBForce forms do not) gives the
Born radius

    HCT:  B_i = 1 / (1/rho_i - I_i)
    OBC:  B_i = 1 / (1/rho_i - tanh(alpha psi - beta psi^2 + gamma psi^3) / R_i),
          psi = I_i rho_i  (Onufriev, Bashford and Case 2004: OBC1 0.8, 0, 2.909125;
          OBC2 1, 0.8, 4.85; GBn2 per atom)

GBn and GBn2 (Mongan, Simmerling, McCammon, Case and Onufriev 2007; Nguyen, Roe and Simmerling
2013) add to I_i the neck integral of each pair closer than R_i + R_j + r_neck, with its
tabulated height m0 and position d0 by the two atoms' neck types a, b:

    I_i += s_neck m0_ab / (1 + (r - d0_ab)^2 / Å^2 + 0.3 (r - d0_ab)^6 / Å^6)

and the energy

    V = sum_i 1/2 q_i^2 c(B_i) / B_i + sum_{i<j} q_i q_j c(f_ij) (1/f_ij - 1/r_c)
        + sum_i A (R_i + r_probe)^2 (R_i / B_i)^6,
    f_ij = sqrt(r_ij^2 + B_i B_j exp(-r_ij^2 / (4 B_i B_j))),
    c(x) = -k_e (1/eps_solute - exp(-kappa x) / eps_solvent)

(Still's pair term over every pair, bonded ones too; kappa the Debye screening of salt; the last
sum the ACE non-polar term, A = 4 pi times the surface energy). With a cutoff r_c every sum runs
over the pairs within it (minimum image in a periodic box) and the pair term is shifted by
1/r_c; without one that shift is 0. The forces follow by the chain rule through the Born radii:
a pair's force is central, -dV/dr_ij along r_ij, with the share dV/dB_i dB_i/dI_i dg/dr of
each end's radius. Three passes over the pairs (radii; energies and dV/dB; forces), all pairs
(O(n^2)): the model is used on solutes alone, hundreds to a few thousand atoms. The virial is
therefore the pairs' sum of f d d^T.
"""

import math

import numba
import numpy as np
from ase import units
from numba import njit, prange

from .base import Potential, number, per_atom_values, check_charge_count, flag
from .errors import InputError
from .kernel import FASTMATH, add_pair_virial, image
from .nonbonded import COULOMB

MODEL_OBC = 0
MODEL_HCT = 1
#: (alpha, beta, gamma) of the OBC models (Onufriev, Bashford and Case 2004, eqs. 6-8)
OBC1 = (0.8, 0.0, 2.909125)
OBC2 = (1.0, 0.8, 4.85)
MODELS = ("OBC1", "OBC2", "HCT")
#: OpenMM's default surface energy of the ACE term, 2.25936 kJ/mol/nm², in eV/Å²
SURFACE_ENERGY = 2.25936 * units.kJ / units.mol / 100.0

#: Up to this many pairs (about 2,800 atoms: 64 MB) the kernel keeps each pair's radius
#: derivatives from its first pass for its last (which then computes no logarithm)
PAIR_CACHE = 4_000_000

#: the columns of the parameters' header row (cutoff 0: none; A = 4 pi surface energy)
HEADER = ("cutoff", "k_e", "1/eps_solute", "1/eps_solvent", "kappa", "offset", "A",
          "probe radius", "neck scale", "neck cutoff")
#: the columns of a particle's row (R = rho + offset, the intrinsic radius)
PER_PARTICLE = ("q", "rho", "s", "alpha", "beta", "gamma", "R")


@njit(cache=True, inline="always")
def _descreening(r, rho, s, inside):
    """g(r; rho, s) of the module docstring and dg/dr."""
    if r + s < rho:
        return 0.0, 0.0
    u = r + s
    d = r - s
    if abs(d) > rho:
        big_l = abs(d)
        dl = 1.0 if d > 0.0 else -1.0
    else:
        big_l = rho
        dl = 0.0
    inv_l, inv_u = 1.0 / big_l, 1.0 / u
    inv_r = 1.0 / r
    q = r - s * s * inv_r
    diff = inv_u * inv_u - inv_l * inv_l
    log_lu = math.log(big_l * inv_u)
    g = 0.5 * (inv_l - inv_u + 0.25 * q * diff + 0.5 * log_lu * inv_r)
    dg = 0.5 * (-dl * inv_l * inv_l + inv_u * inv_u
                + 0.25 * (1.0 + s * s * inv_r * inv_r) * diff
                + 0.5 * q * (dl * inv_l * inv_l * inv_l - inv_u * inv_u * inv_u)
                + 0.5 * (dl * inv_l - inv_u) * inv_r - 0.5 * log_lu * inv_r * inv_r)
    if inside and rho < s - r:  # atom i wholly inside j's scaled sphere (L = s - r here)
        g += 1.0 / rho - inv_l
        dg += dl * inv_l * inv_l
    return g, dg


@njit(cache=True, inline="always")
def _screened(x, k_e, inv_in, inv_out, kappa):
    """c(x) of the module docstring and dc/dx."""
    e = math.exp(-kappa * x) if kappa > 0.0 else 1.0
    return -k_e * (inv_in - e * inv_out), -k_e * kappa * e * inv_out


@njit(cache=True, inline="always")
def _neck(r, m0, d0):
    """The neck integral m0 / (1 + (r - d0)^2 + 0.3 (r - d0)^6) [Å] and its r-derivative."""
    u = r - d0
    u2 = u * u
    u5 = u2 * u2 * u
    den = 1.0 + u2 + 0.3 * u5 * u
    return m0 / den, -m0 * (2.0 * u + 1.8 * u5) / (den * den)


@njit(cache=True, inline="always")
def _integrals(r, i, j, params, idx, inside, neck, neck_cut, neck_scale, table, n_types):
    """(g_ij, dg_ij/dr, g_ji, dg_ji/dr): both ends' descreening (and neck) integrals of a
    pair at distance r (one direction's helper called twice cost a third more, 13.8 against
    10.2 ms on the 582-atom peptide: the radii and the neck's test are read once here)."""
    rho_i, s_i = params[1 + i, 1], params[1 + i, 2]
    rho_j, s_j = params[1 + j, 1], params[1 + j, 2]
    g_ij, dg_ij = _descreening(r, rho_i, s_j, inside)
    g_ji, dg_ji = _descreening(r, rho_j, s_i, inside)
    if neck and r < params[1 + i, 6] + params[1 + j, 6] + neck_cut:
        a, b = idx[1 + i, 0], idx[1 + j, 0]
        row_ab = table + a * n_types + b
        row_ba = table + b * n_types + a
        e_ij, de_ij = _neck(r, params[row_ab, 0], params[row_ab, 1])
        e_ji, de_ji = _neck(r, params[row_ba, 0], params[row_ba, 1])
        g_ij += neck_scale * e_ij
        dg_ij += neck_scale * de_ij
        g_ji += neck_scale * e_ji
        dg_ji += neck_scale * de_ji
    return g_ij, dg_ij, g_ji, dg_ji


@njit(cache=True, inline="always")
def _born_radius(sum_i, params, i, model, offset):
    """(B_i, dB_i/dI_i) from the descreening sum I_i."""
    rho = params[1 + i, 1]
    if model == MODEL_HCT:
        b = 1.0 / (1.0 / rho - sum_i)
        return b, b * b
    alpha, beta, gamma = params[1 + i, 3], params[1 + i, 4], params[1 + i, 5]
    radius = rho + offset
    psi = sum_i * rho
    t = math.tanh(alpha * psi - beta * psi * psi + gamma * psi * psi * psi)
    b = 1.0 / (1.0 / rho - t / radius)
    return b, b * b * (1.0 - t * t) * (alpha - 2.0 * beta * psi + 3.0 * gamma * psi * psi) * \
        rho / radius


@njit(cache=True, inline="always")
def _self_terms(params, i, b, k_e, inv_in, inv_out, kappa, area, probe):
    """(V, dV/dB): particle i's self and surface terms at Born radius b."""
    q = params[1 + i, 0]
    c, dc = _screened(b, k_e, inv_in, inv_out, kappa)
    energy = 0.5 * q * q * c / b
    dvdb = 0.5 * q * q * (dc / b - c / (b * b))
    if area > 0.0 and b > 0.0:
        radius = params[1 + i, 6]
        ratio = radius / b
        ratio3 = ratio * ratio * ratio
        sa = area * (radius + probe) * (radius + probe) * ratio3 * ratio3
        energy += sa
        dvdb -= 6.0 * sa / b
    return energy, dvdb


@njit(cache=True, inline="always")
def _pair_term(qq, r2, b_i, b_j, k_e, inv_in, inv_out, kappa, shift):
    """(V, dV/dr / r at fixed radii, dV/d(B_i B_j)): Still's pair term."""
    bb = b_i * b_j
    dd = r2 / (4.0 * bb)
    ex = math.exp(-dd)
    f2 = r2 + bb * ex
    f = math.sqrt(f2)
    c, dc = _screened(f, k_e, inv_in, inv_out, kappa)
    dv_df = qq * (dc * (1.0 / f - shift) - c / f2)
    return qq * c * (1.0 / f - shift), dv_df * (1.0 - 0.25 * ex) / f, \
        dv_df * ex * (1.0 + dd) / (2.0 * f)


@njit(cache=True, inline="always")
def _separation(x, i, j, box):
    """(dx, dy, dz, r^2) of x_i - x_j, the minimum image in a periodic box."""
    dx, dy, dz = image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box)
    return dx, dy, dz, dx * dx + dy * dy + dz * dz


@njit(cache=True, inline="always")
def _central(pushes, b, i, j, fr, dx, dy, dz, w, with_virial):
    """The central pair force -fr d on i (and +fr d on j) into block b's buffer, its virial
    into w ``with_virial``."""
    if with_virial:
        add_pair_virial(w, -fr, dx, dy, dz)
    pushes[b, i, 0] -= fr * dx
    pushes[b, i, 1] -= fr * dy
    pushes[b, i, 2] -= fr * dz
    pushes[b, j, 0] += fr * dx
    pushes[b, j, 1] += fr * dy
    pushes[b, j, 2] += fr * dz


@njit(cache=True, inline="always")
def _pairs_before(n, i):
    """How many pairs (k, j > k) the rows k < i hold."""
    return i * (n - 1) - i * (i - 1) // 2


@njit(cache=True, inline="always")
def _cache_offset(n, i):
    """Where the pair cache (2 floats a pair i < j, row by row) holds row i's first pair."""
    return 3 * n + 2 * _pairs_before(n, i)


@njit(cache=True, inline="always")
def _row_start(n, pairs):
    """The first row i whose pairs (i, j > i) begin at or after pair number ``pairs``."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if _pairs_before(n, mid) < pairs:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, inline="always")
def _generalized_born(x, box, idx, params, fwork, forces, w, with_virial):
    """V and forces of :class:`GeneralizedBorn` (module docstring), the virial into ``w``
    ``with_virial``. ``params[0]`` the header (:data:`HEADER`), ``params[1 + i]`` particle
    i's row (:data:`PER_PARTICLE`), then with a neck the T x T rows (m0, d0) of type pair
    (a, b) at ``1 + n + a T + b``; ``idx[0]`` = (model, inside, T, blocks), ``idx[1 + i, 0]``
    particle i's neck type; ``fwork``: B, dB/dI, then dV/dB times dB/dI (3 n), and, when it
    has room, (dg_ij/dr / r, dg_ji/dr / r) of each pair i < j in order (:data:`PAIR_CACHE`).

    The rows i of the pairs (i, j > i) are cut into ``blocks`` of equal pair counts (1 for
    the serial kernel, the thread count for the threaded one: read in Python when the arrays
    were made), each summing into buffers of its own that are added in block order: a given
    block count gives the same bits however the threads run (in a parallel caller the
    blocks' loops are ``prange``)."""
    n = x.shape[0]
    h = params[0]
    cutoff, k_e, inv_in, inv_out, kappa = h[0], h[1], h[2], h[3], h[4]
    offset, area, probe, neck_scale, neck_cut = h[5], h[6], h[7], h[8], h[9]
    model, inside, n_types, blocks = idx[0, 0], idx[0, 1] != 0, idx[0, 2], max(idx[0, 3], 1)
    neck = n_types > 0
    table = 1 + n
    cut2 = cutoff * cutoff if cutoff > 0.0 else np.inf
    shift = 1.0 / cutoff if cutoff > 0.0 else 0.0
    born = fwork[0:n]
    chain = fwork[n:2 * n]
    dvdb = fwork[2 * n:3 * n]
    cached = fwork.size >= 3 * n + n * (n - 1)
    total = n * (n - 1) // 2
    starts = np.empty(blocks + 1, np.int64)
    for b in range(blocks + 1):
        starts[b] = _row_start(n, (total * b) // blocks)
    starts[blocks] = n
    sums = np.zeros((blocks, n))
    energies = np.zeros(blocks)
    pushes = np.zeros((blocks, n, 3))
    # 1. the descreening sums (per block), then the Born radii
    for b in prange(blocks):
        p = _cache_offset(n, starts[b])
        for i in range(starts[b], starts[b + 1]):
            for j in range(i + 1, n):
                dx, dy, dz, r2 = _separation(x, i, j, box)
                p += 2
                if r2 > cut2:
                    continue
                r = math.sqrt(r2)
                g_ij, dg_ij, g_ji, dg_ji = _integrals(r, i, j, params, idx, inside, neck,
                                                      neck_cut, neck_scale, table, n_types)
                sums[b, i] += g_ij
                sums[b, j] += g_ji
                if cached:
                    fwork[p - 2] = dg_ij / r
                    fwork[p - 1] = dg_ji / r
    for i in range(n):
        sum_i = 0.0
        for b in range(blocks):
            sum_i += sums[b, i]
        born[i], chain[i] = _born_radius(sum_i, params, i, model, offset)
    # 2. the energy, the pair forces at fixed radii and dV/dB (per block)
    sums[:, :] = 0.0
    for b in prange(blocks):
        e_b = 0.0
        for i in range(starts[b], starts[b + 1]):
            e, dv = _self_terms(params, i, born[i], k_e, inv_in, inv_out, kappa, area, probe)
            e_b += e
            sums[b, i] += dv
            q_i, b_i = params[1 + i, 0], born[i]
            for j in range(i + 1, n):
                dx, dy, dz, r2 = _separation(x, i, j, box)
                if r2 > cut2:
                    continue
                e, fr, dv_dbb = _pair_term(q_i * params[1 + j, 0], r2, b_i, born[j], k_e,
                                           inv_in, inv_out, kappa, shift)
                e_b += e
                sums[b, i] += dv_dbb * born[j]
                sums[b, j] += dv_dbb * b_i
                _central(pushes, b, i, j, fr, dx, dy, dz, w, with_virial)
        energies[b] = e_b
    for i in range(n):
        dv = 0.0
        for b in range(blocks):
            dv += sums[b, i]
        dvdb[i] = dv * chain[i]
    # 3. the forces through the radii (per block)
    for b in prange(blocks):
        p = _cache_offset(n, starts[b])
        for i in range(starts[b], starts[b + 1]):
            for j in range(i + 1, n):
                dx, dy, dz, r2 = _separation(x, i, j, box)
                p += 2
                if r2 > cut2:
                    continue
                if cached:
                    fr = dvdb[i] * fwork[p - 2] + dvdb[j] * fwork[p - 1]
                else:
                    r = math.sqrt(r2)
                    _, dg_ij, _, dg_ji = _integrals(r, i, j, params, idx, inside, neck,
                                                    neck_cut, neck_scale, table, n_types)
                    fr = (dvdb[i] * dg_ij + dvdb[j] * dg_ji) / r
                _central(pushes, b, i, j, fr, dx, dy, dz, w, with_virial)
    energy = 0.0
    for b in range(blocks):
        energy += energies[b]
        for i in range(n):
            for d in range(3):
                forces[i, d] += pushes[b, i, d]
    return energy


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def generalized_born_kernel(x, box, idx, params, iwork, fwork, forces):
    """V and forces of :class:`GeneralizedBorn` (:func:`_generalized_born`, its blocks in
    turn)."""
    return _generalized_born(x, box, idx, params, fwork, forces, np.zeros((3, 3)), False)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def generalized_born_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`generalized_born_kernel` adding the virial into ``w`` (the blocks in turn):
    every force of the model is a central pair force, so W = sum over pairs of f d d^T
    (:mod:`potentials.virial`)."""
    return _generalized_born(x, box, idx, params, fwork, forces, w, True)


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def generalized_born_kernel_threads(x, box, idx, params, iwork, fwork, forces):
    """:func:`generalized_born_kernel` on all Numba threads (``GeneralizedBorn(...,
    threads=True)``): the blocks of :func:`_generalized_born` run in parallel."""
    return _generalized_born(x, box, idx, params, fwork, forces, np.zeros((3, 3)), False)


class GeneralizedBorn(Potential):
    """Generalized Born implicit solvent with the HCT or OBC Born radii, optionally GBn's neck
    integrals, and the ACE surface term (module docstring): OpenMM's ``GBSAOBCForce`` and the
    CustomGBForce forms of its ``implicit/hct.xml``, ``obc1.xml``, ``obc2.xml``, ``gbn.xml``
    and ``gbn2.xml``.

    Parameters
    ----------
    charges : array_like, shape (n_atoms,)
        Charge of every atom of the system [e].
    radii : array_like, shape (n_atoms,)
        Intrinsic radii R_i [Å] (OpenMM's GBSAOBCForce radius; the offset radius plus the
        offset).
    scales : array_like, shape (n_atoms,)
        HCT scale factors S_i (s_i = S_i (R_i - offset)); GBn2 gives sulfur a negative one.
    model : {"OBC2", "OBC1", "HCT"} or (alpha, beta, gamma)
        How the descreening sum becomes a Born radius; alpha, beta and gamma each one number
        or one per atom (GBn2).
    solute_dielectric, solvent_dielectric : float
        eps_solute and eps_solvent (OpenMM's GBSAOBCForce defaults 1 and 78.3).
    surface_energy : float
        The ACE term's surface energy [eV/Å²] (A = 4 pi times it); 0 leaves the term out.
    probe_radius : float
        r_probe [Å].
    offset : float
        The dielectric offset [Å] (OpenMM: 0.09 Å; GBn2 0.195141 Å).
    kappa : float
        The Debye screening parameter [1/Å] (salt; 0: none).
    cutoff : float, optional
        r_c [Å]; None sums over every pair.
    coulomb : float
        k_e [eV Å / e²]; :data:`potentials.nonbonded.COULOMB` by default (OpenMM imports pass
        the constant of the force, converted).
    inside : bool
        Count the part of atom j's scaled sphere beyond atom i's when i lies wholly inside it
        (module docstring; True for GBSAOBCForce, False for the CustomGBForce forms).
    neck_types : array_like of int, shape (n_atoms,), optional
        Each atom's neck type (0 .. T-1); with ``neck_m0`` and ``neck_d0`` the neck integrals
        of GBn and GBn2 are added to the descreening sums.
    neck_m0, neck_d0 : array_like, shape (T, T)
        The neck integral's height [1/Å] and position [Å] by (type of i, type of j).
    neck_scale : float
        s_neck (GBn 0.361825, GBn2 0.826836).
    neck_cutoff : float
        r_neck [Å] (6.8 Å in both).
    threads : bool
        Compute on all Numba threads (``NUMBA_NUM_THREADS``, blocks of pairs with buffers of
        their own: :func:`generalized_born_kernel_threads`): the serial kernel's forces to
        round-off, not bit for bit.

    Examples
    --------
    >>> from potentials import GeneralizedBorn
    >>> gb = GeneralizedBorn([0.4, -0.4], radii=[1.5, 1.7], scales=[0.8, 0.85])
    """

    def __init__(self, charges, radii, scales, model="OBC2", solute_dielectric=1.0,
                 solvent_dielectric=78.3, surface_energy=SURFACE_ENERGY,
                 probe_radius=1.4, offset=0.09, kappa=0.0, cutoff=None, coulomb=None,
                 inside=True, neck_types=None, neck_m0=None, neck_d0=None, neck_scale=0.0,
                 neck_cutoff=0.0, threads=False):
        name = type(self).__name__
        self.threads = flag(threads, "threads", name)
        if self.threads:
            self.kernel = generalized_born_kernel_threads
        self.charges, per_atom = per_atom_values(name, charges, radii=radii, scales=scales)
        self.radii, self.scales = per_atom["radii"], per_atom["scales"]
        n = len(self.charges)
        if isinstance(model, str):
            if model not in MODELS:
                raise InputError(f"{name}: model must be one of {MODELS} or (alpha, beta, "
                                 f"gamma), got {model!r}")
            self.model = model
        else:
            try:
                ok = len(model) == 3
            except TypeError:
                ok = False
            if not ok:
                raise InputError(f"{name}: model must be one of {MODELS} or (alpha, beta, "
                                 f"gamma), each a number or one per atom, got {model!r}")
            _, coefficients = per_atom_values(name, self.charges, alpha=model[0],
                                              beta=model[1], gamma=model[2])
            self.model = tuple(coefficients[k] for k in ("alpha", "beta", "gamma"))
        self.solute_dielectric = number(solute_dielectric, "solute_dielectric", name,
                                        positive=True)
        self.solvent_dielectric = number(solvent_dielectric, "solvent_dielectric", name,
                                         positive=True)
        self.surface_energy = number(surface_energy, "surface_energy", name, minimum=0.0,
                                     unit="eV/Å²")
        self.probe_radius = number(probe_radius, "probe_radius", name, minimum=0.0, unit="Å")
        self.offset = number(offset, "offset", name, minimum=0.0, unit="Å")
        self.kappa = number(kappa, "kappa", name, minimum=0.0, unit="1/Å")
        self.cutoff = None if cutoff is None else number(cutoff, "cutoff", name,
                                                         positive=True, unit="Å")
        self.coulomb = COULOMB if coulomb is None else number(coulomb, "coulomb", name,
                                                              positive=True)
        self.inside = flag(inside, "inside", name)
        rho = self.radii - self.offset
        bad = np.flatnonzero(~(rho > 0.0))
        if bad.size:
            i = bad[0]
            raise InputError(f"{name}: atom {i}: radius {self.radii[i]:g} Å must exceed the "
                             f"offset {self.offset:g} Å")
        self.neck_scale = number(neck_scale, "neck_scale", name, minimum=0.0)
        self.neck_cutoff = number(neck_cutoff, "neck_cutoff", name, minimum=0.0, unit="Å")
        self.neck_types = self.neck_m0 = self.neck_d0 = None
        given = [v is not None for v in (neck_types, neck_m0, neck_d0)]
        if any(given) and not all(given):
            raise InputError(f"{name}: a neck needs neck_types, neck_m0 and neck_d0 together")
        if all(given):
            types = np.asarray(neck_types)
            if types.shape != (n,) or types.dtype.kind not in "iu" or (types < 0).any():
                raise InputError(f"{name}: neck_types must be one integer >= 0 per atom ({n}),"
                                 f" got {np.asarray(neck_types)!r:.80}")
            tables = {}
            for key, table in (("neck_m0", neck_m0), ("neck_d0", neck_d0)):
                t = np.asarray(table, dtype=np.float64)
                if t.ndim != 2 or t.shape[0] != t.shape[1] or not np.isfinite(t).all():
                    raise InputError(f"{name}: {key} must be a finite square (T, T) table, "
                                     f"got shape {t.shape}")
                tables[key] = t
            n_types = len(tables["neck_m0"])
            if tables["neck_d0"].shape != (n_types, n_types) or types.max() >= n_types:
                raise InputError(f"{name}: neck_m0 and neck_d0 must be (T, T) tables for the "
                                 f"neck types 0..{types.max()}, got shapes "
                                 f"{tables['neck_m0'].shape} and {tables['neck_d0'].shape}")
            self.neck_types = types.astype(np.int64)
            self.neck_m0, self.neck_d0 = tables["neck_m0"], tables["neck_d0"]

    def validate(self, particles, n_atoms, box, where):
        check_charge_count(self, n_atoms, where)
        box = np.asarray(box, dtype=np.float64)
        periodic = box[:3] > 0.0
        if periodic.any() and self.cutoff is None:
            raise InputError(f"{where}: GeneralizedBorn without a cutoff is for open "
                             f"boundaries; the box is periodic ({box.tolist()} Å): give a "
                             "cutoff")
        if periodic.any():
            shortest = float(box[:3][periodic].min())  # (a_x, b_y, c_z of a triclinic box)
            if 2.0 * self.cutoff > shortest:
                raise InputError(f"{where}: GeneralizedBorn cutoff {self.cutoff:g} Å exceeds "
                                 f"half the shortest box length ({shortest:g} Å)")

    def _coefficients(self):
        """(model code, (alpha, beta, gamma) per atom)."""
        n = len(self.charges)
        if self.model == "HCT":
            return MODEL_HCT, (np.zeros(n),) * 3
        abc = {"OBC1": OBC1, "OBC2": OBC2}[self.model] if isinstance(self.model, str) else \
            self.model
        return MODEL_OBC, tuple(np.broadcast_to(np.asarray(v, float), (n,)) for v in abc)

    def arrays(self, particles, positions, box):
        n = len(particles)
        code, (alpha, beta, gamma) = self._coefficients()
        n_types = 0 if self.neck_types is None else len(self.neck_m0)
        params = np.zeros((1 + n + n_types ** 2, len(HEADER)))
        params[0] = [0.0 if self.cutoff is None else self.cutoff, self.coulomb,
                     1.0 / self.solute_dielectric, 1.0 / self.solvent_dielectric, self.kappa,
                     self.offset, 4.0 * math.pi * self.surface_energy, self.probe_radius,
                     self.neck_scale, self.neck_cutoff]
        rho = self.radii[particles] - self.offset
        rows = params[1:1 + n]
        rows[:, 0] = self.charges[particles]
        rows[:, 1] = rho
        rows[:, 2] = self.scales[particles] * rho
        rows[:, 3], rows[:, 4], rows[:, 5] = alpha[particles], beta[particles], gamma[particles]
        rows[:, 6] = self.radii[particles]
        idx = np.zeros((1 + n, 4), np.int64)
        # (the threads' blocks: read here, in Python, so that the kernel stays cacheable)
        idx[0] = code, int(self.inside), n_types, numba.get_num_threads() if self.threads else 1
        if n_types:
            params[1 + n:, 0] = self.neck_m0.ravel()
            params[1 + n:, 1] = self.neck_d0.ravel()
            idx[1:, 0] = self.neck_types[particles]
        pairs = n * (n - 1) // 2
        cache = 2 * pairs if pairs <= PAIR_CACHE else 0
        return idx, params, np.zeros(1, np.int64), np.zeros(3 * n + cache)

    def born_radii(self, positions, box=None):
        """The Born radii B_i [Å] of all atoms at ``positions`` (open space unless ``box``)."""
        x = np.ascontiguousarray(positions, dtype=np.float64)
        box = np.zeros(3) if box is None else np.ascontiguousarray(box, dtype=np.float64)
        idx, params, iw, fw = self.kernel_arrays(np.arange(len(x)), x, box)
        self.kernel(x, box, idx, params, iw, fw, np.zeros_like(x))
        return fw[:len(x)].copy()

    def parameters(self):
        model = self.model if isinstance(self.model, str) else [np.asarray(v) for v in
                                                                 self.model]
        return {"charges": self.charges, "radii": self.radii, "scales": self.scales,
                "model": model, "solute_dielectric": self.solute_dielectric,
                "solvent_dielectric": self.solvent_dielectric,
                "surface_energy": self.surface_energy, "probe_radius": self.probe_radius,
                "offset": self.offset, "kappa": self.kappa, "cutoff": self.cutoff,
                "coulomb": self.coulomb, "inside": self.inside, "neck_types": self.neck_types,
                "neck_m0": self.neck_m0, "neck_d0": self.neck_d0,
                "neck_scale": self.neck_scale, "neck_cutoff": self.neck_cutoff,
                "threads": self.threads}
