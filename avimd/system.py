"""Particle data taken from an :class:`ase.Atoms`: positions, velocities, masses and the box.

The box's helpers (:func:`box_lengths`, the standard frame's rotation, the stress of a virial)
are :mod:`potentials.cell`'s, named here too; so is :func:`check_finite`
(:mod:`potentials.base`).
"""

import numpy as np

from potentials.base import check_finite
from potentials.kernel import box_matrix
from potentials.cell import (box_lengths, frame_dependent, refuse_frame_dependent,
                             standard_frame_rotation, stress_from_virial)

from .errors import InputError

__all__ = ["maxwell_boltzmann", "at_rest", "box_lengths", "stress_from_virial",
           "standard_frame_rotation", "frame_dependent", "refuse_frame_dependent", "turned",
           "turned_constraints", "in_standard_form", "minimum_images", "inverse_masses",
           "kinetic_energy_of", "arrays_from_atoms", "check_kinetic", "check_finite"]


def maxwell_boltzmann(masses, temperature_K, rng, zero_momentum=False):
    """(n, 3) momenta [amu Å / ASE time] drawn from the Maxwell-Boltzmann distribution at
    ``temperature_K``: p = xi sqrt(k_B T m), xi standard normal from ``rng`` (a
    ``numpy.random.Generator``; one (n, 3) draw, so a seed gives the same momenta everywhere).
    ``zero_momentum`` removes the total momentum afterwards (the centre of mass at rest)."""
    from ase import units

    m = np.asarray(masses, dtype=np.float64)[:, None]
    p = rng.normal(size=(len(m), 3)) * np.sqrt(units.kB * float(temperature_K) * m)
    if zero_momentum:
        p -= m * (p.sum(axis=0) / m.sum())
    return p


def at_rest(masses, velocities):
    """``velocities`` (n, 3) less their centre of mass's: zero total momentum (what ASE's
    FixCom makes of new momenta)."""
    m = np.asarray(masses, dtype=np.float64)
    return velocities - (m[:, None] * velocities).sum(axis=0) / m.sum()


def turned(atoms, rotation):
    """A copy of ``atoms`` with its cell, positions and momenta turned by ``rotation``
    (vectors ``v @ rotation``), and the ASE constraints that name directions or points in
    space turned with them (:func:`turned_constraints`); the rest as ``atoms.copy()`` keeps
    it, which leaves the calculator out: its results are the other frame's."""
    out = atoms.copy()
    out.set_cell(atoms.cell.array @ rotation, scale_atoms=False)
    out.set_positions(atoms.get_positions() @ rotation, apply_constraint=False)
    out.set_momenta(atoms.get_momenta() @ rotation, apply_constraint=False)
    out.set_constraint(turned_constraints(out.constraints, rotation))
    return out


def turned_constraints(constraints, rotation):
    """ASE ``constraints`` as they read in the frame turned by ``rotation`` (vectors ``v @
    rotation``): a FixedPlane's normal and a FixedLine's direction turned; a FixCartesian's
    held axes, which are the old frame's axes, as FixedPlane (one held), FixedLine (two) or
    FixAtoms (three); a Hookean's point or plane turned. Those that name no direction
    (FixAtoms, FixBondLengths, FixCom, a Hookean between two atoms, FixScaled, whose
    directions are the cell's) stay as they are; the list is new, the constraints in it
    copies where turned."""
    from ase.constraints import FixAtoms, FixCartesian, FixedLine, FixedPlane, Hookean

    r = np.asarray(rotation, dtype=np.float64)
    out = []
    for c in constraints:
        if isinstance(c, FixedPlane):
            out.append(FixedPlane(c.index, np.asarray(c.dir, dtype=np.float64) @ r))
        elif isinstance(c, FixedLine):
            out.append(FixedLine(c.index, np.asarray(c.dir, dtype=np.float64) @ r))
        elif isinstance(c, FixCartesian):
            index = np.asarray(c.index, dtype=np.int64).ravel()
            mask = np.broadcast_to(np.asarray(c.mask, dtype=bool), (len(index), 3))
            for a, m in zip(index, mask):
                held = np.flatnonzero(m)
                if len(held) == 3:
                    out.append(FixAtoms([a]))
                elif len(held) == 2:  # free along the one axis left
                    out.append(FixedLine([a], np.eye(3)[np.flatnonzero(~m)[0]] @ r))
                elif len(held) == 1:  # held along one axis: free in the plane across it
                    out.append(FixedPlane([a], np.eye(3)[held[0]] @ r))
        elif isinstance(c, Hookean) and c._type == "point":
            out.append(Hookean(int(c.index), np.asarray(c.origin, dtype=np.float64) @ r,
                               c.spring, c.threshold))
        elif isinstance(c, Hookean) and c._type == "plane":
            normal = np.asarray(c.plane[:3], dtype=np.float64) @ r
            out.append(Hookean(int(c.index), (*normal.tolist(), float(c.plane[3])), c.spring))
        else:
            out.append(c)
    return out


def in_standard_form(atoms):
    """``(atoms turned, R)``: a copy of ``atoms`` whose periodic cell is in its standard form
    (a along x, b in the xy plane, what :class:`avimd.Simulation` takes), vectors turned as
    ``v @ R``, and the rotation R (None, and ``atoms`` itself, when the cell already is or
    has open axes, except a slab's, :func:`potentials.cell.standard_frame_rotation`);
    ``v @ R.T`` turns results back."""
    rotation = standard_frame_rotation(atoms.cell.array, atoms.pbc, "in_standard_form")
    return (atoms, None) if rotation is None else (turned(atoms, rotation), rotation)


def minimum_images(d, box):
    """Displacements ``d`` (..., 3) [Å] wrapped to their minimum images in the kernel box
    ``box`` ((3,) lengths, 0 = open axis, or (6,) triclinic as
    :func:`potentials.kernel.image`), in place; returns ``d``."""
    box = np.asarray(box, dtype=np.float64)
    if len(box) == 6:
        cell = box_matrix(box)
        for axis in (2, 1, 0):
            if cell[axis, axis] > 0.0:  # c_z = 0: a slab's open axis
                d -= np.rint(d[..., axis] / cell[axis, axis])[..., None] * cell[axis]
        return d
    per = box > 0
    d[..., per] -= box[per] * np.rint(d[..., per] / box[per])
    return d


def inverse_masses(masses, held):
    """1 / m, 0 where ``held`` (FixAtoms' atoms and massless virtual sites, whose mass may be
    0: never kicked, so never drifted)."""
    m = np.asarray(masses, dtype=np.float64)
    return np.where(held, 0.0, 1.0 / np.where(held, 1.0, m))


def kinetic_energy_of(momenta, masses):
    """sum p^2 / 2 m [eV] over the particles with mass (a massless virtual site is at rest,
    where ASE's p / m reads 0 / 0), and the velocities p / m (0 there)."""
    p = np.asarray(momenta, dtype=np.float64)
    m = np.asarray(masses, dtype=np.float64)[:, None]
    v = np.divide(p, m, out=np.zeros_like(p), where=m > 0)
    return 0.5 * float(np.vdot(p, v)), v


def arrays_from_atoms(atoms, massless=None):
    """Validated ``(x, v, masses)`` copies from ``atoms`` [Å, Å/ASE time, amu]; the particles
    of the mask ``massless`` (virtual sites) may have mass 0, and are at rest."""
    m = np.array(atoms.get_masses(), dtype=np.float64)
    sites = np.zeros(len(m), bool) if massless is None else massless
    bad = np.flatnonzero((~(m > 0.0) & ~(sites & (m == 0.0))) | ~np.isfinite(m))
    if bad.size:
        a = bad[0]
        raise InputError(f"particle {a} ({atoms[a].symbol}) has mass {m[a]}; masses must be "
                         "finite and > 0 (set them with atoms.set_masses; 0 only for a virtual "
                         "site)")
    x = np.array(atoms.get_positions(), dtype=np.float64, order="C")
    v = np.array(atoms.get_momenta(), dtype=np.float64, order="C") / np.where(sites, 1.0,
                                                                               m)[:, None]
    v[sites] = 0.0
    check_finite(x, "position")
    check_finite(v, "velocity")
    check_kinetic(m, v)
    return x, v, m


def check_kinetic(m, v):
    """Raise naming the first particle whose kinetic energy is not a finite number (a speed
    such as 1e306 Å/ASE time passes the finiteness test but its energy overflows)."""
    with np.errstate(over="ignore", invalid="ignore"):
        ke = 0.5 * m * np.einsum("ad,ad->a", v, v)
    bad = np.flatnonzero(~np.isfinite(ke))
    if bad.size:
        a = bad[0]
        raise InputError(f"particle {a} has a velocity {v[a].tolist()} [Å / ASE time] whose "
                         "kinetic energy is not finite")
