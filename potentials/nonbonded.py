"""Non-bonded molecular interactions: Lennard-Jones with Lorentz-Berthelot mixing plus damped
shifted force (DSF) Coulomb (Fennell and Gezelter, J. Chem. Phys. 124, 234104, 2006).

DSF is pairwise and truncated at the cutoff with energy and force both going to zero there, so
it conserves momentum like any pair potential (no Ewald sum). For r < Rc::

    U_ij = k_e q_i q_j [erfc(a r)/r - erfc(a Rc)/Rc + (erfc(a Rc)/Rc^2
                        + 2a/sqrt(pi) exp(-a^2 Rc^2)/Rc) (r - Rc)]

plus the constant self term -(erfc(a Rc)/(2 Rc) + a/sqrt(pi)) k_e q_i^2 per atom (as in
LAMMPS ``coul/dsf``). With ``alpha = 0`` this is the plain shifted-force Coulomb.

Exclusions: excluded pairs (bonded 1-2 and 1-3 neighbours) have no LJ and no Coulomb at all, not
even the damped remainder LAMMPS keeps; 1-4 pairs listed in ``pairs14`` interact with both terms
scaled (``scale14_lj``, ``scale14_coulomb``).

Distance split for multiple time steps (r-RESPA's inner/outer pair split): with
``split=(r_in, r_out)`` and ``part="near"`` the potential is S(r) U(r), with S = 1 below r_in,
S = 1 - x^3 (10 - 15 x + 6 x^2), x = (r - r_in)/(r_out - r_in), in between and 0 beyond r_out
(a C2 switch); ``part="far"`` is (1 - S(r)) U(r) plus the self term. Near and far sum to the
unsplit potential, so the short-range part can run on a small step over a short neighbour list
and the smooth remainder on a long one. Two switches, ``split=(r_in, r_out, r_in2, r_out2)``,
give three parts: near S1 U, a middle band (S2 - S1) U (``part="mid"``) and far (1 - S2) U.

Split by groups (``groups``: each atom's group centre, for water its oxygen): the switches
measure the distance R of the two atoms' group centres instead of r, so a whole molecule pair
moves from one part to the next at once and the far part is the field of whole, neutral
molecules. Split by atoms, a water pair at 4-6 Å leaves single charges of +-0.4 e in the far
part, switched on and off as the hydrogens librate: a far force that changes on the fast
time scale and limits the far step. The derivative of S(R) acts on the two centres. Every
part loops over a Verlet list of the centres (all atom pairs of every two groups in range),
which the slow centres keep valid for long, and skips the centre pairs it gives no weight.
"""

import math

import numpy as np
from ase import units
from numba import njit

from . import neighbors
from .base import check_charge_count, index_array, number, per_atom_values, to_local
from .errors import InputError
from .kernel import (FASTMATH, add_force, add_pair_force, add_pair_virial,
                     image_of, row_pair_force, taper)
from .pair import PairPotential
from .pair_loop import pair_rows_triclinic, pair_rows_virial

#: Coulomb constant k_e [eV Å / e^2].
COULOMB = units.Hartree * units.Bohr
_TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)


@njit(cache=True, inline="always")
def _nb_pair(r2, qq, eps, sig, rc, alpha, e_shift, f_shift):
    """Energy and -dV/dr / r of one LJ + DSF pair (eps already mixed, qq = k_e q_i q_j)."""
    energy = 0.0
    fr = 0.0
    if eps != 0.0:
        sr2 = sig * sig / r2
        sr6 = sr2 * sr2 * sr2
        sc2 = sig * sig / (rc * rc)
        sc6 = sc2 * sc2 * sc2
        energy += 4.0 * eps * (sr6 * sr6 - sr6 - sc6 * sc6 + sc6)
        fr += 24.0 * eps * (2.0 * sr6 * sr6 - sr6) / r2
    if qq != 0.0:
        r = math.sqrt(r2)
        erfc_r = math.erfc(alpha * r)
        energy += qq * (erfc_r / r - e_shift + f_shift * (r - rc))
        fr += qq * (erfc_r / r2 + _TWO_OVER_SQRT_PI * alpha * math.exp(-alpha * alpha * r2) / r
                    - f_shift) / r
    return energy, fr


PART_ALL = 0
PART_NEAR = 1
PART_FAR = 2
PART_MID = 3

# The kernels' data. params (float) row 0: [cutoff, skin, alpha, k_e, scale14_lj,
# scale14_coulomb, r_in, r_out, r_in2, r_out2]; rows 1..n: per particle [q, sqrt(eps),
# sigma / 2]. idx (int, two columns) row 0: [part, m groups (0: no groups)]; with groups, rows
# 1..n: per particle [its centre, the next atom of its group (-1 ends the chain, which starts at
# the centre)] and rows n+1..n+m: [the centre of group c, -1]; then the 1-4 pairs.


@njit(cache=True, inline="always")
def first_pair14(idx, n):
    """The idx row of the first 1-4 pair (after the header and the group rows)."""
    m = idx[0, 1]
    return 1 + (n + m if m > 0 else 0)


@njit(cache=True, inline="always")
def _weight(part, r, r_in, r_out, r_in2, r_out2):
    """(w, dw/dr / r) of a part of the split at distance r: S for the near part, 1 - S for the
    far part, S - S2 for the middle band (S switching over [r_in, r_out], S2 over [r_in2,
    r_out2], the inner switch)."""
    s, ds_over_r = taper(min(max(r, r_in), r_out), r_in, 1.0 / (r_out - r_in))  # S' = 0 outside
    if part == PART_FAR:
        return 1.0 - s, -ds_over_r
    if part == PART_MID:
        s2, ds2_over_r = taper(min(max(r, r_in2), r_out2), r_in2, 1.0 / (r_out2 - r_in2))
        return s - s2, ds_over_r - ds2_over_r
    return s, ds_over_r


@njit(cache=True, inline="always")
def _switched(part, r2, e, fr, r_in, r_out, r_in2, r_out2):
    """(w e, -d(w U)/dr / r) of the pair in its part of the split (:func:`_weight`)."""
    if part == PART_ALL:
        return e, fr
    if part == PART_MID:
        if r2 <= r_in2 * r_in2 or r2 >= r_out * r_out:
            return 0.0, 0.0
    else:
        if r2 <= r_in * r_in:
            return (e, fr) if part == PART_NEAR else (0.0, 0.0)
        if r2 >= r_out * r_out:
            return (0.0, 0.0) if part == PART_NEAR else (e, fr)
    w, dw_over_r = _weight(part, math.sqrt(r2), r_in, r_out, r_in2, r_out2)
    return w * e, w * fr - e * dw_over_r


@njit(cache=True, inline="always")
def _dsf_constants(alpha, rc, ke, params, n):
    """The DSF shifts (e_shift, f_shift) at the cutoff and the self energy of the n atoms'
    charges (params rows 1..n, column 0)."""
    erfc_rc = math.erfc(alpha * rc)
    e_shift = erfc_rc / rc
    f_shift = erfc_rc / (rc * rc) + _TWO_OVER_SQRT_PI * alpha * math.exp(
        -alpha * alpha * rc * rc) / rc
    self_coef = -(0.5 * erfc_rc / rc + 0.5 * _TWO_OVER_SQRT_PI * alpha) * ke
    self_energy = 0.0
    for i in range(n):
        self_energy += self_coef * params[1 + i, 0] * params[1 + i, 0]
    return e_shift, f_shift, self_energy


@njit(cache=True, inline="always")
def _pairs14(part, by_groups, x, box, idx, params, rc, alpha, e_shift, f_shift, r_in, r_out,
             r_in2, r_out2, forces, w, with_virial, tri):
    """The scaled 1-4 pairs of ``idx`` in this part of the split: weighted on their distance,
    or by groups at R = 0 (both atoms in one group); returns their energy."""
    g = params[0]
    ke, s_lj, s_c = g[3], g[4], g[5]
    energy = 0.0
    for t in range(first_pair14(idx, x.shape[0]), idx.shape[0]):
        i = idx[t, 0]
        j = idx[t, 1]
        dx, dy, dz = image_of(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box, tri)
        r2 = dx * dx + dy * dy + dz * dz
        if r2 < rc * rc:
            e, fr = _nb_pair(r2, s_c * ke * params[1 + i, 0] * params[1 + j, 0],
                             s_lj * params[1 + i, 1] * params[1 + j, 1],
                             params[1 + i, 2] + params[1 + j, 2], rc, alpha, e_shift, f_shift)
            if by_groups:
                s14, _ = _weight(part, 0.0, r_in, r_out, r_in2, r_out2)
                e *= s14
                fr *= s14
            else:
                e, fr = _switched(part, r2, e, fr, r_in, r_out, r_in2, r_out2)
            energy += e
            add_pair_force(forces, i, j, fr, dx, dy, dz)
            if with_virial:
                add_pair_virial(w, fr, dx, dy, dz)
    return energy


@njit(cache=True, inline="always")
def _group_offsets(x, box, idx, u, rc, tri):
    """u[i] = x_i - x_c under the minimum image (c: atom i's group centre, idx row 1 + i).
    Returns (derive, reach): reach = max |u|, and derive = rc + 2 reach < L/2 on every periodic
    axis, where an atom pair closer than rc has the separation D + u_i - u_j of its centres'
    (D) as its minimum image; else each takes its own."""
    reach2 = 0.0
    for i in range(x.shape[0]):
        c = idx[1 + i, 0]
        u0, u1, u2 = image_of(x[i, 0] - x[c, 0], x[i, 1] - x[c, 1], x[i, 2] - x[c, 2], box,
                              tri)
        u[i, 0] = u0
        u[i, 1] = u1
        u[i, 2] = u2
        reach2 = max(reach2, u0 * u0 + u1 * u1 + u2 * u2)
    reach = math.sqrt(reach2)
    derive = True
    for d in range(3):
        if box[d] > 0.0 and rc + 2.0 * reach >= 0.5 * box[d]:
            derive = False
    return derive, reach


@njit(cache=True, inline="always")
def _group_major(x, idx, params, u, derive, m):
    """The m groups' atoms in group-major arrays, so that a pair of groups reads two short
    contiguous runs instead of chasing its chains through params: size[c], member[c, a] (the
    chain of group c, its centre first), gq[c, a] = (q, sqrt(eps), sigma / 2), gu[c, a] = the
    offset u from the centre (when ``derive``) or else the position, and zeroed forces gf."""
    n = x.shape[0]
    size = np.zeros(m, np.int64)
    for c in range(m):
        i = idx[1 + n + c, 0]
        while i >= 0:
            size[c] += 1
            i = idx[1 + i, 1]
    g_max = size.max() if m > 0 else 1
    member = np.empty((m, g_max), np.int64)
    gq = np.empty((m, g_max, 3))
    gu = np.empty((m, g_max, 3))
    gf = np.zeros((m, g_max, 3))
    for c in range(m):
        i = idx[1 + n + c, 0]
        a = 0
        while i >= 0:
            member[c, a] = i
            for d in range(3):
                gq[c, a, d] = params[1 + i, d]
                gu[c, a, d] = u[i, d] if derive else x[i, d]
            a += 1
            i = idx[1 + i, 1]
    return size, member, gq, gu, gf


#: Head-room [Å] on the group reach (the farthest atom from its centre) that the far part's
#: list of centres allows for: the list is rebuilt, reaching farther, past it.
REACH_MARGIN = 0.25


@njit(cache=True, inline="always")
def _groups_part(x, box, idx, params, iwork, fwork, forces, w, with_virial, tri):
    """One part of a split by groups: every atom pair (closer than the cutoff) of every two
    groups, weighted by the part's switch of the distance R of their centres, over a Verlet
    list of the m group centres. The list is valid while the centres move less than half the
    skin, whatever the atoms do inside their groups. It reaches r_out for the near part and
    the middle band, and rc + 2 (reach + REACH_MARGIN) for the far part, where reach is the
    farthest any atom was from its centre at the build (no pair closer than rc is further
    apart in R); centre pairs with zero weight are skipped before their atoms.

    params and idx as described above (the group rows of idx in use). fwork: [3m list
    positions | 3m centre positions | 3n offsets from the centres | reach at the build]."""
    g = params[0]
    rc, skin, alpha, ke = g[0], g[1], g[2], g[3]
    r_in, r_out, r_in2, r_out2 = g[6], g[7], g[8], g[9]
    part, m = idx[0, 0], idx[0, 1]
    n = x.shape[0]
    xc = fwork[3 * m:6 * m].reshape((m, 3))
    u = fwork[6 * m:6 * m + 3 * n].reshape((n, 3))
    k_reach = 6 * m + 3 * n
    for c in range(m):
        a = idx[1 + n + c, 0]
        xc[c, 0] = x[a, 0]
        xc[c, 1] = x[a, 1]
        xc[c, 2] = x[a, 2]
    derive, reach = _group_offsets(x, box, idx, u, rc, tri)
    r_list = r_out
    if part == PART_FAR:
        if reach > fwork[k_reach] + REACH_MARGIN:
            iwork[3] = 0  # an atom strayed farther from its centre: rebuild, reaching farther
        if iwork[3] == 0:
            fwork[k_reach] = reach
        r_list = rc + 2.0 * (fwork[k_reach] + REACH_MARGIN)
    if not neighbors.ensure(xc, box, r_list, skin, iwork, fwork, tri):
        return 0.0
    _, _, off0, order0, nb0 = neighbors.layout(iwork, m)
    e_shift, f_shift, self_energy = _dsf_constants(alpha, rc, ke, params, n)
    rc2 = rc * rc
    energy = self_energy if part == PART_FAR else 0.0
    # centre pairs closer than r_lo or as far as r_hi have no weight here, or no atom pair
    # inside the cutoff
    r_lo = r_in if part == PART_FAR else (r_in2 if part == PART_MID else 0.0)
    r_hi = rc + 2.0 * reach if part == PART_FAR else r_out
    lo2 = r_lo * r_lo if r_lo > 0.0 else -1.0
    hi2 = r_hi * r_hi
    size, member, gq, gu, gf = _group_major(x, idx, params, u, derive, m)
    for r in range(m):
        gi = iwork[order0 + r]
        wxi = 0.0
        wyi = 0.0
        wzi = 0.0
        for q in range(iwork[off0 + r], iwork[off0 + r + 1]):
            gj = iwork[nb0 + q]
            gx, gy, gz = image_of(xc[gi, 0] - xc[gj, 0], xc[gi, 1] - xc[gj, 1],
                                  xc[gi, 2] - xc[gj, 2], box, tri)
            big_r2 = gx * gx + gy * gy + gz * gz
            if big_r2 >= hi2 or big_r2 <= lo2:
                continue
            s, ds_over_r = _weight(part, math.sqrt(big_r2), r_in, r_out, r_in2, r_out2)
            e_groups = 0.0
            for a in range(size[gi]):
                qi = ke * gq[gi, a, 0]
                ei = gq[gi, a, 1]
                si = gq[gi, a, 2]
                fxi = 0.0
                fyi = 0.0
                fzi = 0.0
                for b in range(size[gj]):
                    if derive:
                        dx = gx + gu[gi, a, 0] - gu[gj, b, 0]
                        dy = gy + gu[gi, a, 1] - gu[gj, b, 1]
                        dz = gz + gu[gi, a, 2] - gu[gj, b, 2]
                    else:
                        dx, dy, dz = image_of(gu[gi, a, 0] - gu[gj, b, 0],
                                              gu[gi, a, 1] - gu[gj, b, 1],
                                              gu[gi, a, 2] - gu[gj, b, 2], box, tri)
                    r2 = dx * dx + dy * dy + dz * dz
                    if r2 < rc2:
                        e, fr = _nb_pair(r2, qi * gq[gj, b, 0], ei * gq[gj, b, 1],
                                         si + gq[gj, b, 2], rc, alpha, e_shift, f_shift)
                        e_groups += e
                        fxi, fyi, fzi = row_pair_force(gf[gj], b, s * fr, dx, dy, dz, fxi,
                                                       fyi, fzi)
                        if with_virial:
                            add_pair_virial(w, s * fr, dx, dy, dz)
                add_force(gf[gi], a, fxi, fyi, fzi)
            energy += s * e_groups
            w_s = -e_groups * ds_over_r  # the switch's force, on the two centres (member 0)
            wxi, wyi, wzi = row_pair_force(gf[gj], 0, w_s, gx, gy, gz, wxi, wyi, wzi)
            if with_virial:
                add_pair_virial(w, w_s, gx, gy, gz)
        add_force(gf[gi], 0, wxi, wyi, wzi)
    for c in range(m):
        for a in range(size[c]):
            add_force(forces, member[c, a], gf[c, a, 0], gf[c, a, 1], gf[c, a, 2])
    # 1-4 pairs lie inside groups: R = 0, all in the near part
    energy += _pairs14(part, True, x, box, idx, params, rc, alpha, e_shift, f_shift, r_in, r_out,
                       r_in2, r_out2, forces, w, with_virial, tri)
    return energy


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def nonbonded_groups_kernel(x, box, idx, params, iwork, fwork, forces):
    """One part of a split by groups (:func:`_groups_part`)."""
    return _groups_part(x, box, idx, params, iwork, fwork, forces, forces, False, False)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def nonbonded_groups_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`nonbonded_groups_kernel` in a triclinic box (compiled on first use)."""
    return _groups_part(x, box, idx, params, iwork, fwork, forces, forces, False, True)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def nonbonded_groups_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`nonbonded_groups_kernel`, adding its virial into ``w`` (potentials.virial): each
    atom pair's s fr d d^T and the switch's force on the centres times their separation."""
    return _groups_part(x, box, idx, params, iwork, fwork, forces, w, True, False)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def nonbonded_groups_virial_triclinic(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`nonbonded_groups_virial` in a triclinic box."""
    return _groups_part(x, box, idx, params, iwork, fwork, forces, w, True, True)


@njit(cache=True, inline="always")
def _atom_row(c, params, i):
    """The row function of :func:`nonbonded_kernel` (potentials.pair_loop): atom i's charge
    times k_e, sqrt(eps) and sigma / 2, with the kernel's constants c."""
    return (c[0] * params[1 + i, 0], params[1 + i, 1], params[1 + i, 2]) + c[1:]


@njit(cache=True, inline="always")
def _atom_pair(ctx, params, j, r2):
    """The pair function of :func:`nonbonded_kernel`: LJ + DSF in the part of the split, zero
    beyond the list's reach or closer than where the part begins."""
    qi, ei, si, rc2, skip2, rc, alpha, e_shift, f_shift, part, r_in, r_out, r_in2, r_out2 = ctx
    if r2 < rc2 and r2 > skip2:
        e, fr = _nb_pair(r2, qi * params[1 + j, 0], ei * params[1 + j, 1],
                         si + params[1 + j, 2], rc, alpha, e_shift, f_shift)
        return _switched(part, r2, e, fr, r_in, r_out, r_in2, r_out2)
    return 0.0, 0.0


@njit(cache=True, inline="always")
def _atoms_part(x, box, idx, params, iwork, fwork, forces, w, with_virial, tri, walker):
    g = params[0]
    rc, skin, alpha, ke = g[0], g[1], g[2], g[3]
    r_in, r_out, r_in2, r_out2 = g[6], g[7], g[8], g[9]
    part = idx[0, 0]
    n = x.shape[0]
    r_pair = r_out if part == PART_NEAR or part == PART_MID else rc  # none contribute beyond
    if not neighbors.ensure(x, box, r_pair, skin, iwork, fwork, tri):
        return 0.0
    _, _, off0, order0, nb0 = neighbors.layout(iwork, n)
    e_shift, f_shift, self_energy = _dsf_constants(alpha, rc, ke, params, n)
    skip2 = -1.0  # pairs closer than this contribute nothing
    if part == PART_FAR:
        skip2 = r_in * r_in
    elif part == PART_MID:
        skip2 = r_in2 * r_in2
    energy = self_energy if part == PART_ALL or part == PART_FAR else 0.0
    consts = (ke, r_pair * r_pair, skip2, rc, alpha, e_shift, f_shift, part, r_in, r_out, r_in2,
              r_out2)
    energy += walker(_atom_row, _atom_pair, consts, x, box, params, iwork, off0, order0, nb0,
                     0, n, forces, w, with_virial)
    energy += _pairs14(part, False, x, box, idx, params, rc, alpha, e_shift, f_shift, r_in,
                       r_out, r_in2, r_out2, forces, w, with_virial, tri)
    return energy


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def nonbonded_kernel(x, box, idx, params, iwork, fwork, forces):
    """LJ + DSF Coulomb over the Verlet list, plus the scaled 1-4 pairs of ``idx`` (params and
    idx as described above). The near part's and the middle band's lists reach r_out + skin
    only."""
    return _atoms_part(x, box, idx, params, iwork, fwork, forces, forces, False, False,
                       pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def nonbonded_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`nonbonded_kernel` in a triclinic box (compiled on first use)."""
    return _atoms_part(x, box, idx, params, iwork, fwork, forces, forces, False, True,
                       pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def nonbonded_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`nonbonded_kernel`, adding its virial into ``w`` (potentials.virial)."""
    return _atoms_part(x, box, idx, params, iwork, fwork, forces, w, True, False,
                       pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def nonbonded_virial_triclinic(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`nonbonded_virial` in a triclinic box."""
    return _atoms_part(x, box, idx, params, iwork, fwork, forces, w, True, True,
                       pair_rows_triclinic)


class NonBonded(PairPotential):
    """Lennard-Jones (Lorentz-Berthelot mixing) plus DSF Coulomb, with exclusions and scaled 1-4.

    Parameters
    ----------
    charges : array_like, shape (n_atoms,)
        Partial charges [e] of every atom of the system (indexed by global atom index).
    epsilon, sigma : array_like, shape (n_atoms,), or float
        Per-atom LJ parameters [eV], [Å]; eps_ij = sqrt(eps_i eps_j), sigma_ij = (s_i + s_j)/2.
        An atom with epsilon 0 has no LJ (e.g. water hydrogens).
    cutoff : float
        Cutoff [Å] of both terms (energy and force zero there).
    alpha : float
        DSF damping [1/Å] (0 gives plain shifted-force Coulomb).
    skin : float
        Verlet-list skin [Å].
    exclusions : array_like of int, shape (m, 2), optional
        Pairs with no non-bonded interaction (global indices).
    pairs14 : array_like of int, shape (m, 2), optional
        1-4 pairs, interacting with scaled LJ and Coulomb (they are excluded from the list).
    scale14_lj, scale14_coulomb : float
        The 1-4 scale factors (AMBER: 0.5 and 1/1.2).
    split : (float, float) or (float, float, float, float), optional
        (r_in, r_out) [Å] of the near/far switch (module docstring), or two switches (r_in,
        r_out, r_in2, r_out2) with r_out <= r_in2 for three parts, near, mid and far; needs
        ``part``.
    part : {"all", "near", "mid", "far"}
        Which part of the split this potential is (default "all": no split).
    groups : array_like of int, shape (n_atoms,), optional
        Split by groups: for each atom, the index of its group's centre atom (for water, the
        molecule's oxygen). The switch then measures the distance R between the two groups'
        centres, so that whole molecules go from one part to the next together (group-based
        switching, as CHARMM's group cutoffs): the far part is the smooth field of whole,
        neutral molecules instead of the sharp remainder of single charges. Every pair inside
        a group must be excluded (or 1-4) and no exclusion may join two groups. The near part
        and the middle band run over a list of group centres.

    Examples
    --------
    The r-RESPA distance split of one non-bonded potential into two subsystems::

        near = NonBonded(q, eps, sig, cutoff=9.0, split=(4.0, 6.0), part="near")
        far = NonBonded(q, eps, sig, cutoff=9.0, split=(4.0, 6.0), part="far")

    The same split by water molecules (``groups``: each atom's oxygen), in three parts::

        groups = 3 * (np.arange(n_atoms) // 3)  # O H H, O H H, ...
        parts = [NonBonded(q, eps, sig, cutoff=9.0, split=(3.5, 4.5, 6.0, 7.5), part=p,
                           groups=groups, exclusions=intramolecular) for p in
                 ("near", "mid", "far")]
    """

    can_share = False  # its 1-4 terms would be repeated by every share
    PARTS = {"all": PART_ALL, "near": PART_NEAR, "mid": PART_MID, "far": PART_FAR}

    def __init__(self, charges, epsilon, sigma, cutoff, alpha=0.2, skin=1.0, exclusions=None,
                 pairs14=None, scale14_lj=0.5, scale14_coulomb=1 / 1.2, split=None, part="all",
                 groups=None):
        name = type(self).__name__
        p14 = index_array(np.zeros((0, 2), np.int64) if pairs14 is None else pairs14,
                          "pairs14", name, 2)
        ex = index_array(np.zeros((0, 2), np.int64) if exclusions is None else exclusions,
                         "exclusions", name, 2)
        super().__init__(cutoff, skin, np.concatenate([ex, p14]).astype(np.int64))
        self.user_exclusions = ex
        self.pairs14 = p14
        self.charges, per_atom = per_atom_values(name, charges, epsilon=epsilon, sigma=sigma)
        n = len(self.charges)
        self.epsilon, self.sigma = per_atom["epsilon"], per_atom["sigma"]
        if (self.epsilon < 0).any() or (self.sigma < 0).any():
            raise InputError(f"{name}: epsilon and sigma must be >= 0")
        self.alpha = number(alpha, "alpha", name)
        if self.alpha < 0:
            raise InputError(f"{name}: alpha must be >= 0, got {alpha!r}")
        self.scale14_lj = number(scale14_lj, "scale14_lj", name, minimum=0.0, maximum=1.0)
        self.scale14_coulomb = number(scale14_coulomb, "scale14_coulomb", name, minimum=0.0,
                                      maximum=1.0)
        if part not in self.PARTS:
            raise InputError(f"{name}: part must be one of {sorted(self.PARTS)}, got {part!r}")
        self.part = part
        self.split = None
        if part != "all" or split is not None:
            if split is None or part == "all":
                raise InputError(f"{name}: split=(r_in, r_out) and part='near' or 'far' go "
                                 f"together, got split={split!r}, part={part!r}")
            try:
                radii = tuple(float(v) for v in split)
            except (TypeError, ValueError):
                radii = ()
            if len(radii) not in (2, 4):
                raise InputError(f"{name}: split must be (r_in, r_out) or (r_in, r_out, r_in2, "
                                 f"r_out2), got {split!r}")
            ordered = 0.0 < radii[0] < radii[1] and radii[-1] <= self.cutoff
            if len(radii) == 4:
                ordered = ordered and radii[1] <= radii[2] < radii[3]
            if not ordered:
                raise InputError(f"{name}: split needs 0 < r_in < r_out (<= r_in2 < r_out2) "
                                 f"<= cutoff ({self.cutoff}), got {split!r}")
            if part == "mid" and len(radii) != 4:
                raise InputError(f"{name}: part='mid' needs two switches, split=(r_in, r_out, "
                                 f"r_in2, r_out2); got {split!r}")
            self.split = radii
        self.groups = None
        if groups is not None:
            if self.split is None:
                raise InputError(f"{name}: groups shape the near/far switch; give them with "
                                 "split=(r_in, r_out)")
            gr = np.asarray(groups)
            if gr.shape != (n,) or not np.issubdtype(gr.dtype, np.integer):
                raise InputError(f"{name}: groups must be one integer per atom ({n}), the "
                                 f"index of its group's centre atom; got {gr.dtype} array of "
                                 f"shape {gr.shape}")
            bad = np.flatnonzero((gr < 0) | (gr >= n))
            if bad.size:
                raise InputError(f"{name}: groups[{bad[0]}] = {gr[bad[0]]} is not an atom index "
                                 f"(0..{n - 1})")
            bad = np.flatnonzero(gr[gr] != gr)
            if bad.size:
                a = int(np.flatnonzero(gr[gr] != gr)[0])
                raise InputError(f"{name}: atom {a}'s group centre {gr[a]} is in group "
                                 f"{gr[gr[a]]}: a centre must be its own group's centre")
            self.groups = gr.astype(np.int64)
            self._check_groups(name)
            self.kernel = nonbonded_groups_kernel

    def _check_groups(self, name):
        """A split by groups sees a pair only between groups (the near list is over centres),
        so every pair inside a group must be excluded or 1-4, and no exclusion may join two
        groups."""
        gr = self.groups
        listed = np.concatenate([self.user_exclusions, self.pairs14])
        across = np.flatnonzero(gr[listed[:, 0]] != gr[listed[:, 1]])
        if across.size:
            a, b = listed[across[0]]
            raise InputError(f"{name}: excluded or 1-4 pair ({a}, {b}) joins two groups "
                             f"(centres {gr[a]} and {gr[b]}); a split by groups needs "
                             "every excluded pair inside one group")
        known = set(map(tuple, np.sort(listed, axis=1).tolist()))
        order = np.argsort(gr, kind="stable")
        bounds = np.flatnonzero(np.diff(gr[order])) + 1
        for members in np.split(order, bounds):
            for p in range(len(members)):
                for q in range(p + 1, len(members)):
                    pair = tuple(sorted((int(members[p]), int(members[q]))))
                    if pair not in known:
                        raise InputError(
                            f"{name}: atoms {pair[0]} and {pair[1]} share the group of centre "
                            f"{gr[pair[0]]} but interact; a split by groups needs every pair "
                            "inside a group excluded (or 1-4)")

    def validate(self, particles, n_atoms, box, where):
        check_charge_count(self, n_atoms, where)
        super().validate(particles, n_atoms, box, where)
        if len(self.pairs14) and not np.isin(self.pairs14, particles).all():
            raise InputError(f"{where}: {type(self).__name__} pairs14 reference atoms outside "
                             "the subsystem's particles")
        if self.groups is not None:
            outside = np.flatnonzero(~np.isin(self.groups[particles], particles))
            if outside.size:
                a = int(particles[outside[0]])
                raise InputError(f"{where}: {type(self).__name__} atom {a}'s group centre "
                                 f"{self.groups[a]} is not among the subsystem's particles")

    def _switches(self):
        """(r_in, r_out, r_in2, r_out2) as the kernels read them: the part's switch, then the
        inner switch the middle band subtracts (the near part's and the far part's are the
        first and the second of a three-part split)."""
        if self.split is None:
            return self.cutoff, self.cutoff, 0.0, 0.0
        if len(self.split) == 2:
            return self.split + (0.0, 0.0)
        a, b, c, d = self.split
        return {"near": (a, b, 0.0, 0.0), "mid": (c, d, a, b), "far": (c, d, 0.0, 0.0)}[self.part]

    def list_reach(self):
        """The radius [Å] of the atom pairs this part evaluates: the near and middle parts end
        at their outer switch radius, the others at the cutoff (plus the skin)."""
        if self.part in ("all", "far"):
            return self.cutoff + self.skin
        return self._switches()[1] + self.skin

    def arrays(self, particles, positions, box):
        n = len(particles)
        params = np.zeros((1 + n, 10))
        r_in, r_out, r_in2, r_out2 = self._switches()
        params[0] = [self.cutoff, self.skin, self.alpha, COULOMB, self.scale14_lj,
                     self.scale14_coulomb, r_in, r_out, r_in2, r_out2]
        params[1:, 0] = self.charges[particles]
        params[1:, 1] = np.sqrt(self.epsilon[particles])
        params[1:, 2] = 0.5 * self.sigma[particles]
        header = np.array([[self.PARTS[self.part], 0]], np.int64)
        pairs14 = to_local(self.pairs14, particles) if len(self.pairs14) else \
            np.zeros((0, 2), np.int64)
        x = positions[particles]
        if self.groups is None:
            r_list = (self.cutoff if self.part in ("all", "far") else r_out) + self.skin
            iwork, fwork = neighbors.allocate(x, box, r_list, self.exclusion_csr(particles))
            return np.concatenate([header, pairs14]), params, iwork, fwork
        centre = to_local(self.groups[particles], particles)
        heads = np.unique(centre)  # group c's centre atom, c = 0..m-1
        m = len(heads)
        header[0, 1] = m
        chain = np.full(n, -1, np.int64)  # each group: its centre, then the others
        last = heads.copy()
        group = np.searchsorted(heads, centre)
        for a in np.flatnonzero(centre != np.arange(n)):
            chain[last[group[a]]] = a
            last[group[a]] = a
        idx = np.concatenate([header, np.column_stack([centre, chain]),
                              np.column_stack([heads, np.full(m, -1)]), pairs14])
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        _, reach = _group_offsets(np.ascontiguousarray(x, dtype=np.float64),
                                  np.asarray(box, dtype=np.float64), idx, np.empty((n, 3)),
                                  self.cutoff, len(box) == 6)
        r_list = r_out if self.part != "far" else self.cutoff + 2.0 * (reach + REACH_MARGIN)
        iwork, fwork = neighbors.allocate(x[heads], box, r_list + self.skin)
        return idx, params, iwork, np.concatenate([fwork, np.zeros(3 * m + 3 * n), [reach]])

    def parameters(self):
        return {"charges": self.charges, "epsilon": self.epsilon, "sigma": self.sigma,
                "cutoff": self.cutoff, "alpha": self.alpha, "skin": self.skin,
                "exclusions": self.user_exclusions, "pairs14": self.pairs14,
                "scale14_lj": self.scale14_lj, "scale14_coulomb": self.scale14_coulomb,
                "split": self.split, "part": self.part, "groups": self.groups}


class DSFCoulomb(NonBonded):
    """Damped shifted force Coulomb alone (no LJ): :class:`NonBonded` with epsilon = 0."""

    def __init__(self, charges, cutoff, alpha=0.2, skin=1.0, exclusions=None, pairs14=None,
                 scale14_coulomb=1 / 1.2, split=None, part="all"):
        super().__init__(charges, 0.0, 0.0, cutoff, alpha=alpha, skin=skin,
                         exclusions=exclusions, pairs14=pairs14, scale14_lj=0.0,
                         scale14_coulomb=scale14_coulomb, split=split, part=part)

    def parameters(self):
        p = super().parameters()
        return {k: p[k] for k in ("charges", "cutoff", "alpha", "skin", "exclusions", "pairs14",
                                  "scale14_coulomb", "split", "part")}
