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
and the smooth remainder on a long one.
"""

import math

import numpy as np
from ase import units
from numba import njit

from avimd.errors import InputError

from . import neighbors
from .base import to_local
from .kernel import FASTMATH, KERNEL_SIGNATURE, minimum_image, taper
from .pair import PairPotential, _finite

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


@njit(cache=True, inline="always")
def _switched(part, r2, e, fr, r_in, r_out):
    """(S e, -d(S U)/dr / r) for the near part, or with 1 - S for the far part."""
    if part == PART_ALL:
        return e, fr
    if r2 <= r_in * r_in:
        return (e, fr) if part == PART_NEAR else (0.0, 0.0)
    if r2 >= r_out * r_out:
        return (0.0, 0.0) if part == PART_NEAR else (e, fr)
    s, ds_over_r = taper(math.sqrt(r2), r_in, 1.0 / (r_out - r_in))
    if part == PART_FAR:
        s = 1.0 - s
        ds_over_r = -ds_over_r
    return s * e, s * fr - e * ds_over_r


@njit(KERNEL_SIGNATURE, cache=True, fastmath=FASTMATH)
def nonbonded_kernel(x, box, idx, params, iwork, fwork, forces):
    """LJ + DSF Coulomb over the Verlet list, plus scaled 1-4 pairs from ``idx``.

    params rows: 0 = [cutoff, skin, alpha, k_e, scale14_lj, scale14_coulomb, part, r_in,
    r_out]; 1..n = per particle [q, sqrt(eps), sigma / 2, 0, 0, 0, 0, 0, 0]. The near part's
    list reaches r_out + skin only."""
    g = params[0]
    rc, skin, alpha, ke = g[0], g[1], g[2], g[3]
    part = int(g[6])
    r_in, r_out = g[7], g[8]
    n = x.shape[0]
    r_pair = r_out if part == PART_NEAR else rc  # pairs beyond it contribute nothing
    if not neighbors.ensure(x, box, r_pair, skin, iwork, fwork):
        return 0.0
    _, _, off0, order0, nb0 = neighbors.layout(iwork, n)
    erfc_rc = math.erfc(alpha * rc)
    e_shift = erfc_rc / rc
    f_shift = erfc_rc / (rc * rc) + _TWO_OVER_SQRT_PI * alpha * math.exp(
        -alpha * alpha * rc * rc) / rc
    rc2 = r_pair * r_pair
    skip2 = r_in * r_in if part == PART_FAR else -1.0  # the far part is zero inside r_in
    energy = 0.0
    if part != PART_NEAR:
        self_coef = -(0.5 * erfc_rc / rc + 0.5 * _TWO_OVER_SQRT_PI * alpha) * ke
        for i in range(n):
            energy += self_coef * params[1 + i, 0] * params[1 + i, 0]
    for r in range(n):
        i = iwork[order0 + r]
        qi = ke * params[1 + i, 0]
        ei = params[1 + i, 1]
        si = params[1 + i, 2]
        fxi = 0.0
        fyi = 0.0
        fzi = 0.0
        for q in range(iwork[off0 + r], iwork[off0 + r + 1]):
            j = iwork[nb0 + q]
            dx = minimum_image(x[i, 0] - x[j, 0], box[0])
            dy = minimum_image(x[i, 1] - x[j, 1], box[1])
            dz = minimum_image(x[i, 2] - x[j, 2], box[2])
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < rc2 and r2 > skip2:
                e, fr = _nb_pair(r2, qi * params[1 + j, 0], ei * params[1 + j, 1],
                                 si + params[1 + j, 2], rc, alpha, e_shift, f_shift)
                e, fr = _switched(part, r2, e, fr, r_in, r_out)
                energy += e
                fxi += fr * dx
                fyi += fr * dy
                fzi += fr * dz
                forces[j, 0] -= fr * dx
                forces[j, 1] -= fr * dy
                forces[j, 2] -= fr * dz
        forces[i, 0] += fxi
        forces[i, 1] += fyi
        forces[i, 2] += fzi
    s_lj, s_c = g[4], g[5]
    for m in range(idx.shape[0]):
        i = idx[m, 0]
        j = idx[m, 1]
        dx = minimum_image(x[i, 0] - x[j, 0], box[0])
        dy = minimum_image(x[i, 1] - x[j, 1], box[1])
        dz = minimum_image(x[i, 2] - x[j, 2], box[2])
        r2 = dx * dx + dy * dy + dz * dz
        if r2 < rc2:
            e, fr = _nb_pair(r2, s_c * ke * params[1 + i, 0] * params[1 + j, 0],
                             s_lj * params[1 + i, 1] * params[1 + j, 1],
                             params[1 + i, 2] + params[1 + j, 2], rc, alpha, e_shift, f_shift)
            e, fr = _switched(part, r2, e, fr, r_in, r_out)
            energy += e
            forces[i, 0] += fr * dx
            forces[i, 1] += fr * dy
            forces[i, 2] += fr * dz
            forces[j, 0] -= fr * dx
            forces[j, 1] -= fr * dy
            forces[j, 2] -= fr * dz
    return energy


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
    split : (float, float), optional
        (r_in, r_out) [Å] of the near/far switch (module docstring); needs ``part``.
    part : {"all", "near", "far"}
        Which part of the split this potential is (default "all": no split).

    Examples
    --------
    The r-RESPA distance split of one non-bonded potential into two subsystems::

        near = NonBonded(q, eps, sig, cutoff=9.0, split=(4.0, 6.0), part="near")
        far = NonBonded(q, eps, sig, cutoff=9.0, split=(4.0, 6.0), part="far")
    """

    kernel = staticmethod(nonbonded_kernel)
    can_share = False  # its 1-4 terms would be repeated by every share
    PARTS = {"all": PART_ALL, "near": PART_NEAR, "far": PART_FAR}

    def __init__(self, charges, epsilon, sigma, cutoff, alpha=0.2, skin=1.0, exclusions=None,
                 pairs14=None, scale14_lj=0.5, scale14_coulomb=1 / 1.2, split=None, part="all"):
        p14 = np.zeros((0, 2), np.int64) if pairs14 is None else \
            np.asarray(pairs14, dtype=np.int64).reshape(-1, 2)
        ex = np.zeros((0, 2), np.int64) if exclusions is None else \
            np.asarray(exclusions).reshape(-1, 2)
        super().__init__(cutoff, skin, np.concatenate([ex, p14]).astype(np.int64))
        self.user_exclusions = ex.astype(np.int64)
        self.pairs14 = p14
        name = type(self).__name__
        self.charges = np.atleast_1d(np.asarray(charges, dtype=np.float64))
        n = len(self.charges)
        self.epsilon = np.broadcast_to(np.asarray(epsilon, dtype=np.float64), (n,)).copy()
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=np.float64), (n,)).copy()
        for key, arr in (("charges", self.charges), ("epsilon", self.epsilon),
                         ("sigma", self.sigma)):
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise InputError(f"{name}: {key}[{bad[0]}] = {arr[bad[0]]} is not finite")
        if (self.epsilon < 0).any() or (self.sigma < 0).any():
            raise InputError(f"{name}: epsilon and sigma must be >= 0")
        self.alpha = _finite(alpha, "alpha", name)
        if self.alpha < 0:
            raise InputError(f"{name}: alpha must be >= 0, got {alpha!r}")
        self.scale14_lj = _finite(scale14_lj, "scale14_lj", name)
        self.scale14_coulomb = _finite(scale14_coulomb, "scale14_coulomb", name)
        if part not in self.PARTS:
            raise InputError(f"{name}: part must be one of {sorted(self.PARTS)}, got {part!r}")
        self.part = part
        self.split = None
        if part != "all" or split is not None:
            if split is None or part == "all":
                raise InputError(f"{name}: split=(r_in, r_out) and part='near' or 'far' go "
                                 f"together, got split={split!r}, part={part!r}")
            try:
                r_in, r_out = (float(v) for v in split)
            except (TypeError, ValueError):
                raise InputError(f"{name}: split must be (r_in, r_out), got {split!r}") from None
            if not (0.0 < r_in < r_out <= self.cutoff):
                raise InputError(f"{name}: split needs 0 < r_in < r_out <= cutoff "
                                 f"({self.cutoff}), got {split!r}")
            self.split = (r_in, r_out)

    def validate(self, particles, n_atoms, box, where):
        if len(self.charges) != n_atoms:
            raise InputError(f"{where}: {type(self).__name__} has {len(self.charges)} charges "
                             f"for {n_atoms} atoms (give one per atom of the system)")
        super().validate(particles, n_atoms, box, where)
        if len(self.pairs14) and not np.isin(self.pairs14, particles).all():
            raise InputError(f"{where}: {type(self).__name__} pairs14 reference atoms outside "
                             "the subsystem's particles")

    def arrays(self, particles, positions, box):
        n = len(particles)
        params = np.zeros((1 + n, 9))
        r_in, r_out = self.split if self.split is not None else (self.cutoff, self.cutoff)
        params[0] = [self.cutoff, self.skin, self.alpha, COULOMB, self.scale14_lj,
                     self.scale14_coulomb, self.PARTS[self.part], r_in, r_out]
        params[1:, 0] = self.charges[particles]
        params[1:, 1] = np.sqrt(self.epsilon[particles])
        params[1:, 2] = 0.5 * self.sigma[particles]
        r_list = (r_out if self.part == "near" else self.cutoff) + self.skin
        iwork, fwork = neighbors.allocate(positions[particles], box, r_list,
                                          self.exclusion_csr(particles))
        idx = to_local(self.pairs14, particles) if len(self.pairs14) else \
            np.zeros((0, 2), np.int64)
        return idx, params, iwork, fwork

    def parameters(self):
        return {"charges": self.charges, "epsilon": self.epsilon, "sigma": self.sigma,
                "cutoff": self.cutoff, "alpha": self.alpha, "skin": self.skin,
                "exclusions": self.user_exclusions, "pairs14": self.pairs14,
                "scale14_lj": self.scale14_lj, "scale14_coulomb": self.scale14_coulomb,
                "split": self.split, "part": self.part}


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
