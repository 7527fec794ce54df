"""Bonded potentials over explicit terms: harmonic and flat-bottomed bonds, harmonic angles,
periodic and Ryckaert-Bellemans torsions (OpenMM's forms).

Terms are given in global atom indices; the kernels see local indices (:mod:`potentials.kernel`).
Displacements use the minimum image on periodic axes, so molecules may straddle the box.
"""

import math

import numpy as np
from numba import njit

from .base import Potential, TermPotential, index_array, numeric_array, to_local
from .errors import InputError
from .kernel import add_pair_force, image_of


@njit(cache=True, inline="always")
def _bonds(x, box, idx, params, forces, tri, quartic=False):
    """Harmonic bonds, or with ``quartic`` (a constant at each call site) GROMOS's 1/4 k (r^2 -
    r0^2)^2."""
    energy = 0.0
    for m in range(idx.shape[0]):
        i = idx[m, 0]
        j = idx[m, 1]
        k = params[m, 0]
        r0 = params[m, 1]
        dx, dy, dz = image_of(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box, tri)
        if quartic:
            d2 = dx * dx + dy * dy + dz * dz - r0 * r0
            energy += 0.25 * k * d2 * d2
            add_pair_force(forces, i, j, -k * d2, dx, dy, dz)
            continue
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        dr = r - r0
        energy += 0.5 * k * dr * dr
        if r > 0.0:
            fr = -k * dr / r
            add_pair_force(forces, i, j, fr, dx, dy, dz)
    return energy


@njit(cache=True, error_model="numpy")
def harmonic_bond_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum 1/2 k (r - r0)^2; idx rows (i, j), params rows (k, r0)."""
    return _bonds(x, box, idx, params, forces, False)


@njit(cache=True, error_model="numpy")
def harmonic_bond_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`harmonic_bond_kernel` in a triclinic box (compiled on first use)."""
    return _bonds(x, box, idx, params, forces, True)


@njit(cache=True, error_model="numpy")
def quartic_bond_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum 1/4 k (r^2 - r0^2)^2 (GROMOS's bonds); idx rows (i, j), params rows (k, r0)."""
    return _bonds(x, box, idx, params, forces, box.shape[0] == 6, True)


@njit(cache=True, error_model="numpy")
def flat_bottom_bond_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum 1/2 k (r - r0)^2 over the pairs farther apart than r0, 0 closer; idx rows
    (i, j), params rows (k, r0); either kind of box."""
    tri = box.shape[0] == 6
    energy = 0.0
    for m in range(idx.shape[0]):
        i = idx[m, 0]
        j = idx[m, 1]
        k = params[m, 0]
        dx, dy, dz = image_of(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box, tri)
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        dr = r - params[m, 1]
        if dr > 0.0:
            energy += 0.5 * k * dr * dr
            add_pair_force(forces, i, j, -k * dr / r, dx, dy, dz)
    return energy


@njit(cache=True, inline="always")
def _angles(x, box, idx, params, forces, tri, cosine=False):
    """Harmonic angles, or with ``cosine`` (a constant at each call site) GROMOS's 1/2 k
    (cos theta - cos theta0)^2 (params then (k, cos theta0))."""
    energy = 0.0
    for m in range(idx.shape[0]):
        i = idx[m, 0]
        j = idx[m, 1]
        l = idx[m, 2]  # noqa: E741
        kth = params[m, 0]
        th0 = params[m, 1]
        ux, uy, uz = image_of(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box, tri)
        wx, wy, wz = image_of(x[l, 0] - x[j, 0], x[l, 1] - x[j, 1], x[l, 2] - x[j, 2], box, tri)
        ru2 = ux * ux + uy * uy + uz * uz
        rw2 = wx * wx + wy * wy + wz * wz
        ruw = math.sqrt(ru2 * rw2)
        c = (ux * wx + uy * wy + uz * wz) / ruw
        c = min(1.0, max(-1.0, c))
        if cosine:  # th0 holds cos theta0; F_i = -k (cos th - cos th0) d(cos th)/dx_i
            dc = c - th0
            energy += 0.5 * kth * dc * dc
            g = -kth * dc
        else:
            th = math.acos(c)
            dth = th - th0
            energy += 0.5 * kth * dth * dth
            s = math.sqrt(max(1.0 - c * c, 1e-24))
            # F_i = k (th - th0) / sin(th) * d(cos th)/dx_i, and likewise for l; F_j balances
            g = kth * dth / s
        fix = g * (wx / ruw - c * ux / ru2)
        fiy = g * (wy / ruw - c * uy / ru2)
        fiz = g * (wz / ruw - c * uz / ru2)
        flx = g * (ux / ruw - c * wx / rw2)
        fly = g * (uy / ruw - c * wy / rw2)
        flz = g * (uz / ruw - c * wz / rw2)
        forces[i, 0] += fix
        forces[i, 1] += fiy
        forces[i, 2] += fiz
        forces[l, 0] += flx
        forces[l, 1] += fly
        forces[l, 2] += flz
        forces[j, 0] -= fix + flx
        forces[j, 1] -= fiy + fly
        forces[j, 2] -= fiz + flz
    return energy


@njit(cache=True, error_model="numpy")
def harmonic_angle_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum 1/2 k (theta - theta0)^2; idx rows (i, j, k) with j the vertex, params (k, theta0)."""
    return _angles(x, box, idx, params, forces, False)


@njit(cache=True, error_model="numpy")
def harmonic_angle_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`harmonic_angle_kernel` in a triclinic box (compiled on first use)."""
    return _angles(x, box, idx, params, forces, True)


@njit(cache=True, error_model="numpy")
def cosine_angle_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum 1/2 k (cos theta - cos theta0)^2 (GROMOS's angles); idx rows (i, j, k) with j the
    vertex, params rows (k, cos theta0)."""
    return _angles(x, box, idx, params, forces, box.shape[0] == 6, True)


@njit(cache=True, inline="always")
def _cross(a, b):
    """a x b of two 3-tuples (written out: ``np.cross`` allocates, and compiled for one
    signature it costs seconds of compilation for its error messages)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def _dot(a, b):
    """a . b of two 3-tuples."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True, inline="always")
def _torsion_forces(ddphi, rij, rkj, rkl, mv, nv, m2, n2, rkj2, i, j, k, l, forces):  # noqa: E741
    """Add the forces of a torsion energy with dV/dphi = ``ddphi`` (GROMACS's do_dih_fup);
    the vectors are 3-tuples from :func:`_dihedral`."""
    nrkj = math.sqrt(rkj2)
    ci = -ddphi * nrkj / m2
    cl = ddphi * nrkj / n2
    p = _dot(rij, rkj) / rkj2
    q = _dot(rkl, rkj) / rkj2
    for d in range(3):
        fi = ci * mv[d]
        fl = cl * nv[d]
        svec = p * fi - q * fl
        forces[i, d] += fi
        forces[j, d] -= fi - svec
        forces[k, d] -= fl + svec
        forces[l, d] += fl


@njit(cache=True, inline="always")
def _dihedral(x, box, i, j, k, l, tri):  # noqa: E741
    """(phi, rij, rkj, rkl, m, n, |m|^2, |n|^2, |rkj|^2) of the dihedral (i, j, k, l), the
    vectors as 3-tuples, phi as in :func:`periodic_torsion_kernel` (phi = 0 and |m|^2 = 0 when
    it is undefined)."""
    rij = image_of(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box, tri)
    rkj = image_of(x[k, 0] - x[j, 0], x[k, 1] - x[j, 1], x[k, 2] - x[j, 2], box, tri)
    rkl = image_of(x[k, 0] - x[l, 0], x[k, 1] - x[l, 1], x[k, 2] - x[l, 2], box, tri)
    mv = _cross(rij, rkj)
    nv = _cross(rkj, rkl)
    m2 = _dot(mv, mv)
    n2 = _dot(nv, nv)
    rkj2 = _dot(rkj, rkj)
    if m2 == 0.0 or n2 == 0.0 or rkj2 == 0.0:
        return 0.0, rij, rkj, rkl, mv, nv, 0.0, n2, rkj2
    return math.atan2(math.sqrt(rkj2) * _dot(rij, nv), _dot(mv, nv)), rij, rkj, rkl, mv, nv, \
        m2, n2, rkj2


@njit(cache=True, inline="always")
def _torsions(x, box, idx, params, forces, tri):
    energy = 0.0
    for m in range(idx.shape[0]):
        i, j, k, l = idx[m, 0], idx[m, 1], idx[m, 2], idx[m, 3]  # noqa: E741
        kd, mult, phi0 = params[m, 0], float(idx[m, 4]), params[m, 1]
        phi, rij, rkj, rkl, mv, nv, m2, n2, rkj2 = _dihedral(x, box, i, j, k, l, tri)
        if m2 == 0.0:
            continue  # collinear atoms: phi undefined, no torque
        energy += kd * (1.0 + math.cos(mult * phi - phi0))
        _torsion_forces(-kd * mult * math.sin(mult * phi - phi0), rij, rkj, rkl, mv, nv, m2,
                        n2, rkj2, i, j, k, l, forces)
    return energy


@njit(cache=True, error_model="numpy")
def periodic_torsion_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum k (1 + cos(n phi - phi0)); idx rows (i, j, k, l, n), params (k, phi0).

    phi is the IUPAC dihedral (trans = pi), forces as in GROMACS's ``do_dih_fup``."""
    return _torsions(x, box, idx, params, forces, False)


@njit(cache=True, error_model="numpy")
def periodic_torsion_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`periodic_torsion_kernel` in a triclinic box (compiled on first use)."""
    return _torsions(x, box, idx, params, forces, True)


@njit(cache=True, error_model="numpy")
def rb_torsion_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum_n C_n cos^n(psi), psi = phi - pi, n = 0..5 (Ryckaert-Bellemans, OpenMM's
    RBTorsionForce; phi as in :func:`periodic_torsion_kernel`); idx rows (i, j, k, l), params
    rows (C_0..C_5)."""
    tri = box.shape[0] == 6
    energy = 0.0
    for m in range(idx.shape[0]):
        i, j, k, l = idx[m, 0], idx[m, 1], idx[m, 2], idx[m, 3]  # noqa: E741
        phi, rij, rkj, rkl, mv, nv, m2, n2, rkj2 = _dihedral(x, box, i, j, k, l, tri)
        if m2 == 0.0:
            continue
        c = math.cos(phi - math.pi)
        s = math.sin(phi - math.pi)
        power = 1.0  # cos^n psi
        dv_dc = 0.0
        for n in range(6):
            if n > 0:
                dv_dc += n * params[m, n] * power
                power *= c
            energy += params[m, n] * power
        _torsion_forces(-dv_dc * s, rij, rkj, rkl, mv, nv, m2, n2, rkj2, i, j, k, l, forces)
    return energy


@njit(cache=True, error_model="numpy")
def harmonic_improper_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum k d^2 with d = phi - phi0 (wrap_at 0), or d = min(|phi - phi0|, 2 w -
    |phi - phi0|) folded at w = wrap_at (CHARMM's harmonic impropers in OpenMM's
    CustomTorsionForce forms; phi in (-pi, pi] as in :func:`periodic_torsion_kernel`); idx
    rows (i, j, k, l), params rows (k, phi0, wrap_at)."""
    tri = box.shape[0] == 6
    energy = 0.0
    for m in range(idx.shape[0]):
        i, j, k, l = idx[m, 0], idx[m, 1], idx[m, 2], idx[m, 3]  # noqa: E741
        phi, rij, rkj, rkl, mv, nv, m2, n2, rkj2 = _dihedral(x, box, i, j, k, l, tri)
        d = phi - params[m, 1]
        w = params[m, 2]
        if w > 0.0:  # fold |d| at w: dd/dphi is sign(d) below it, -sign(d) above
            a = abs(d)
            s = 1.0 if d >= 0.0 else -1.0
            d = a * s if a <= 2.0 * w - a else (a - 2.0 * w) * s
        energy += params[m, 0] * d * d
        if m2 == 0.0:
            continue  # collinear atoms: phi undefined (0), no torque
        _torsion_forces(2.0 * params[m, 0] * d, rij, rkj, rkl, mv, nv, m2, n2, rkj2, i, j, k,
                        l, forces)
    return energy


@njit(cache=True, error_model="numpy")
def cmap_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum E_map(phi, psi), the bicubic patch of the term's map (OpenMM's
    CMAPTorsionForce); idx rows (a1..a4, b1..b4, map size, first patch row), params rows: the
    16 coefficients c[4 p + q] of u^p v^q of every patch (maps one after another, patch (s, t)
    at row first + s size + t), u, v the local coordinates in the patch."""
    tri = box.shape[0] == 6
    energy = 0.0
    two_pi = 2.0 * math.pi
    for m in range(idx.shape[0]):
        phi, aij, akj, akl, am, an, am2, an2, akj2 = _dihedral(x, box, idx[m, 0], idx[m, 1],
                                                              idx[m, 2], idx[m, 3], tri)
        psi, bij, bkj, bkl, bm, bn, bm2, bn2, bkj2 = _dihedral(x, box, idx[m, 4], idx[m, 5],
                                                              idx[m, 6], idx[m, 7], tri)
        size = idx[m, 8]
        delta = two_pi / size
        phi = phi % two_pi
        psi = psi % two_pi
        s = min(int(phi / delta), size - 1)
        t = min(int(psi / delta), size - 1)
        u = phi / delta - s
        v = psi / delta - t
        c = params[idx[m, 9] + s * size + t]
        e = 0.0
        de_du = 0.0
        de_dv = 0.0
        for p in range(3, -1, -1):  # Horner in u over the cubics in v
            row = ((c[4 * p + 3] * v + c[4 * p + 2]) * v + c[4 * p + 1]) * v + c[4 * p]
            drow = (3.0 * c[4 * p + 3] * v + 2.0 * c[4 * p + 2]) * v + c[4 * p + 1]
            de_du = de_du * u + e
            e = e * u + row
            de_dv = de_dv * u + drow
        energy += e
        if am2 > 0.0:
            _torsion_forces(de_du / delta, aij, akj, akl, am, an, am2, an2, akj2, idx[m, 0],
                            idx[m, 1], idx[m, 2], idx[m, 3], forces)
        if bm2 > 0.0:
            _torsion_forces(de_dv / delta, bij, bkj, bkl, bm, bn, bm2, bn2, bkj2, idx[m, 4],
                            idx[m, 5], idx[m, 6], idx[m, 7], forces)
    return energy


def check_rest_angles(theta0, owner):
    """Refuse a rest angle outside [0, pi] [rad], naming it (and its value in radians where it
    reads as degrees)."""
    theta = numeric_array(theta0, "theta0", owner)
    outside = np.flatnonzero(~((theta >= 0.0) & (theta <= np.pi)).ravel())
    if outside.size:
        bad = float(theta.ravel()[outside[0]])
        hint = (f" (degrees? {bad:g}° is {np.radians(bad):.6g} rad)"
                if np.pi < bad <= 180.0 else "")
        raise InputError(f"{owner}: theta0 = {bad:g} rad is outside [0, pi]{hint}")


class HarmonicBond(TermPotential):
    """Harmonic bonds V = sum 1/2 k (r - r0)^2 (OpenMM's HarmonicBondForce convention).

    Parameters
    ----------
    pairs : array_like of int, shape (m, 2)
        Bonded atoms, global indices.
    k : float or array_like, shape (m,)
        Force constants [eV/Å²] (note: LAMMPS's K is k/2).
    r0 : float or array_like, shape (m,)
        Rest lengths [Å].

    Examples
    --------
    >>> from potentials import HarmonicBond
    >>> bonds = HarmonicBond([(0, 1), (0, 2)], k=45.93, r0=1.012)
    """

    arity = 2
    terms_name = "pairs"
    ranges = {"k": dict(minimum=0.0, unit="eV/Å²"), "r0": dict(minimum=0.0, unit="Å")}

    def __init__(self, pairs, k, r0):
        super().__init__(pairs, k=k, r0=r0)


class FlatBottomBond(TermPotential):
    """Flat-bottomed springs V = sum 1/2 k (r - r0)^2 between atoms farther apart than r0, no
    force closer (ASE's ``Hookean(a1, a2, k, rt)``, with r0 = rt; openmmtools' flat-bottom
    restraint ``step(r-r0)*(K/2)*(r-r0)^2``).

    Parameters
    ----------
    pairs : array_like of int, shape (m, 2)
        The tethered atoms, global indices.
    k : float or array_like, shape (m,)
        Spring constants [eV/Å²].
    r0 : float or array_like, shape (m,)
        Distances [Å] up to which the springs are slack.

    Examples
    --------
    >>> from potentials import FlatBottomBond
    >>> tether = FlatBottomBond([(0, 1)], k=5.0, r0=1.4)
    """

    arity = 2
    terms_name = "pairs"
    ranges = {"k": dict(minimum=0.0, unit="eV/Å²"), "r0": dict(minimum=0.0, unit="Å")}

    def __init__(self, pairs, k, r0):
        super().__init__(pairs, k=k, r0=r0)


class QuarticBond(TermPotential):
    """GROMOS's bonds V = sum 1/4 k (r^2 - r0^2)^2 (GROMACS bond type 2, OpenMM's
    GromacsTopFile CustomBondForce ``0.25*k*(r^2-r0^2)^2``).

    Parameters
    ----------
    pairs : array_like of int, shape (m, 2)
        Bonded atoms, global indices.
    k : float or array_like, shape (m,)
        Force constants [eV/Å⁴].
    r0 : float or array_like, shape (m,)
        Rest lengths [Å].
    """

    arity = 2
    terms_name = "pairs"
    ranges = {"k": dict(minimum=0.0, unit="eV/Å⁴"), "r0": dict(minimum=0.0, unit="Å")}

    def __init__(self, pairs, k, r0):
        super().__init__(pairs, k=k, r0=r0)


class CosineAngle(TermPotential):
    """GROMOS's angles V = sum 1/2 k (cos theta - cos theta0)^2 (GROMACS angle type 2,
    OpenMM's GromacsTopFile CustomAngleForce ``0.5*k*(cos(theta)-cos(theta0))^2``).

    Parameters
    ----------
    triples : array_like of int, shape (m, 3)
        (i, j, k) global indices, j the vertex.
    k : float or array_like, shape (m,)
        Force constants [eV].
    theta0 : float or array_like, shape (m,)
        Rest angles [rad] (the kernel takes their cosines).
    """

    arity = 3
    terms_name = "triples"
    ranges = {"k": dict(minimum=0.0, unit="eV")}

    def __init__(self, triples, k, theta0):
        check_rest_angles(theta0, "CosineAngle")
        super().__init__(triples, k=k, theta0=theta0)

    def arrays(self, particles, positions, box):
        idx, params, iwork, fwork = super().arrays(particles, positions, box)
        params = params.copy()
        if len(params):
            params[:, 1] = np.cos(params[:, 1])
        return idx, params, iwork, fwork


class HarmonicAngle(TermPotential):
    """Harmonic angles V = sum 1/2 k (theta - theta0)^2 (OpenMM's HarmonicAngleForce convention).

    Parameters
    ----------
    triples : array_like of int, shape (m, 3)
        (i, j, k) global indices, j the vertex.
    k : float or array_like, shape (m,)
        Force constants [eV/rad²].
    theta0 : float or array_like, shape (m,)
        Rest angles [rad].
    """

    arity = 3
    terms_name = "triples"
    ranges = {"k": dict(minimum=0.0, unit="eV/rad²")}

    def __init__(self, triples, k, theta0):
        check_rest_angles(theta0, "HarmonicAngle")
        super().__init__(triples, k=k, theta0=theta0)


class Dihedral(TermPotential):
    """Periodic (cosine) proper dihedrals V = sum k (1 + cos(n phi - phi0)), OpenMM's
    PeriodicTorsionForce and CHARMM/AMBER's form.

    Parameters
    ----------
    quads : array_like of int, shape (m, 4)
        (i, j, k, l) global indices; phi is the angle between the (i, j, k) and (j, k, l) planes
        (IUPAC: trans = pi).
    k : float or array_like, shape (m,)
        Barrier heights [eV].
    n : int or array_like, shape (m,)
        Multiplicities (whole numbers, usually 1..6).
    phi0 : float or array_like, shape (m,)
        Phase [rad].
    """

    arity = 4
    terms_name = "quads"
    integer_params = ("n",)

    ranges = {"n": dict(minimum=0.0)}

    def __init__(self, quads, k, n, phi0):
        mult = numeric_array(n, "n", "Dihedral")
        odd = np.flatnonzero((mult != np.round(mult)).ravel())
        if odd.size:
            raise InputError(f"Dihedral: multiplicity n = {mult.ravel()[odd[0]]:g} must be a "
                             "whole number (the periodicity of the torsion)")
        super().__init__(quads, k=k, n=n, phi0=phi0)


class RBTorsion(TermPotential):
    """Ryckaert-Bellemans torsions V = sum_{n=0}^{5} C_n cos^n(psi), psi = phi - pi (OpenMM's
    RBTorsionForce, GROMACS's dihedral type 3; phi as for :class:`Dihedral`, IUPAC).

    Parameters
    ----------
    quads : array_like of int, shape (m, 4)
        (i, j, k, l) global indices.
    c0, c1, c2, c3, c4, c5 : float or array_like, shape (m,)
        The coefficients [eV].
    """

    arity = 4
    terms_name = "quads"

    def __init__(self, quads, c0, c1, c2, c3, c4, c5):
        super().__init__(quads, c0=c0, c1=c1, c2=c2, c3=c3, c4=c4, c5=c5)


class HarmonicImproper(TermPotential):
    """Harmonic impropers V = sum k d^2, d the distance of phi from phi0 (CHARMM's form, no
    1/2; phi as for :class:`Dihedral`, in (-pi, pi]). OpenMM writes them as CustomTorsionForces
    in two ways, both evaluated here as OpenMM does: ``k*(theta-theta0)^2`` (charmm36.xml: d =
    phi - phi0, not wrapped, ``wrap_at=0``) and ``k*min(dtheta, 2*pi-dtheta)^2; dtheta =
    abs(theta-theta0)`` (CHARMM PSF and AMBER prmtop files: |phi - phi0| folded at pi,
    ``wrap_at`` = the pi the expression writes, 3.141593 in a PSF's).

    Parameters
    ----------
    quads : array_like of int, shape (m, 4)
        (i, j, k, l) global indices (CHARMM: i the central atom).
    k : float or array_like, shape (m,)
        Force constants [eV/rad²].
    phi0 : float or array_like, shape (m,)
        Rest angles [rad].
    wrap_at : float or array_like, shape (m,)
        w [rad]: d = min(|phi - phi0|, 2 w - |phi - phi0|); 0 leaves phi - phi0 unwrapped.
    """

    arity = 4
    terms_name = "quads"
    ranges = {"k": dict(minimum=0.0, unit="eV/rad²"), "wrap_at": dict(minimum=0.0, unit="rad")}

    def __init__(self, quads, k, phi0, wrap_at=0.0):
        super().__init__(quads, k=k, phi0=phi0, wrap_at=wrap_at)


def cmap_coefficients(energy):
    """The bicubic patches of one periodic map: ``energy[i, j]`` [eV] at phi = 2 pi i / n, psi
    = 2 pi j / n; returns (n * n, 16) coefficients c[4 p + q] of u^p v^q, patch (s, t) at row
    s n + t. Derivatives at the grid points from periodic cubic splines along each axis (the
    cross derivative along the second axis of the first's), as OpenMM's
    ``CMAPTorsionForceImpl::calcMapDerivatives``; each patch is then the bicubic Hermite
    interpolant of the values and derivatives at its corners."""
    from scipy.interpolate import CubicSpline

    e = np.asarray(energy, dtype=np.float64)
    n = e.shape[0]
    delta = 2.0 * np.pi / n
    grid = np.arange(n + 1) * delta

    def derivative(values, axis):
        closed = np.concatenate([values, np.take(values, [0], axis=axis)], axis=axis)
        spline = CubicSpline(grid, closed, axis=axis, bc_type="periodic")
        return np.take(spline(grid, 1), np.arange(n), axis=axis)

    d1 = derivative(e, 0)
    d2 = derivative(e, 1)
    d12 = derivative(d1, 1)
    hermite = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [-3, 3, -2, -1], [2, -2, 1, 1]])
    out = np.zeros((n * n, 16))
    for s in range(n):
        for t in range(n):
            a, b = (s, (s + 1) % n), (t, (t + 1) % n)
            f = np.zeros((4, 4))
            f[:2, :2] = e[np.ix_(a, b)]
            f[:2, 2:] = d2[np.ix_(a, b)] * delta
            f[2:, :2] = d1[np.ix_(a, b)] * delta
            f[2:, 2:] = d12[np.ix_(a, b)] * delta * delta
            out[s * n + t] = (hermite @ f @ hermite.T).ravel()
    return out


class CMAPTorsion(TermPotential):
    """Correction maps on pairs of dihedrals, V = sum E_map(phi, psi) (OpenMM's
    CMAPTorsionForce, CHARMM's CMAP): bicubic interpolation of periodic energy grids.

    Parameters
    ----------
    terms : array_like of int, shape (m, 8)
        (a1, a2, a3, a4, b1, b2, b3, b4): phi is the dihedral of the a's, psi of the b's
        (as :class:`Dihedral`'s phi).
    maps : list of array_like, each (n, n)
        Energies [eV], ``maps[k][i, j]`` at phi = 2 pi i / n, psi = 2 pi j / n.
    map_index : array_like of int, shape (m,)
        The map of each term.
    """

    arity = 8
    terms_name = "terms"
    per_term_params = False

    def __init__(self, terms, maps, map_index):
        t = np.asarray(terms)
        self.maps = []
        for k, grid in enumerate(maps):
            g = numeric_array(grid, f"maps[{k}]", "CMAPTorsion")
            if g.ndim != 2 or g.shape[0] != g.shape[1] or g.shape[0] < 4:
                raise InputError(f"CMAPTorsion: maps[{k}] must be a square grid of at least "
                                 f"4 x 4 energies, got shape {g.shape}")
            if not np.isfinite(g).all():
                raise InputError(f"CMAPTorsion: maps[{k}] holds non-finite energies")
            self.maps.append(g)
        index = np.asarray(map_index)
        if index.shape != (len(t),) or (index.size and not np.issubdtype(index.dtype,
                                                                         np.integer)):
            raise InputError(f"CMAPTorsion: map_index must be one integer per term "
                             f"({len(t)}), got {index.dtype} array of shape {index.shape}")
        bad = np.flatnonzero((index < 0) | (index >= len(self.maps)))
        if bad.size:
            raise InputError(f"CMAPTorsion: term {bad[0]} uses map {index[bad[0]]}, but there "
                             f"are {len(self.maps)} maps")
        self.map_index = index.astype(np.int64)
        self._coefficients = [cmap_coefficients(g) for g in self.maps]
        self._first = np.cumsum([0] + [len(c) for c in self._coefficients])[:-1]
        # the two dihedrals may share atoms: TermPotential's degenerate-term check is per
        # dihedral here
        for half in (t[:, :4], t[:, 4:]) if t.size else ():
            for a in range(4):
                for b in range(a + 1, 4):
                    same = np.flatnonzero(half[:, a] == half[:, b])
                    if same.size:
                        raise InputError(f"CMAPTorsion: term {same[0]} "
                                         f"{tuple(t[same[0]].tolist())} has a degenerate "
                                         "dihedral (an atom twice)")
        Potential.__init__(self)
        owner = "CMAPTorsion"
        self.terms = index_array(t if t.size else np.zeros((0, 8), np.int64), "terms", owner, 8)
        self._params = {}
        self._atoms = np.unique(self.terms)

    def arrays(self, particles, positions, box):
        m = len(self.terms)
        local = to_local(self.terms, particles) if m else np.zeros((0, 8), np.int64)
        sizes = np.array([len(g) for g in self.maps], np.int64)
        idx = np.column_stack([local, sizes[self.map_index], self._first[self.map_index]]) \
            if m else np.zeros((0, 10), np.int64)
        params = np.concatenate(self._coefficients) if self._coefficients else np.zeros((0, 16))
        return idx, params, np.zeros(1, np.int64), np.zeros(0)

    def parameters(self):
        return {"terms": self.terms, "maps": self.maps, "map_index": self.map_index}


__all__ = ["HarmonicBond", "QuarticBond", "HarmonicAngle", "CosineAngle", "Dihedral", "RBTorsion",
           "HarmonicImproper", "CMAPTorsion", "harmonic_bond_kernel", "harmonic_angle_kernel",
           "periodic_torsion_kernel", "rb_torsion_kernel", "cmap_kernel", "cmap_coefficients",
           "harmonic_improper_kernel", "quartic_bond_kernel", "cosine_angle_kernel"]
