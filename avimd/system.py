"""Particle data taken from an :class:`ase.Atoms`: positions, velocities, masses and the box."""

import numpy as np

from .errors import InputError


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


def box_lengths(cell, pbc):
    """(3,) periodic box lengths [Å] with 0.0 on open axes.

    Periodic axes need an orthorhombic cell (the kernels use the orthorhombic minimum image).
    """
    cell = np.asarray(cell, dtype=np.float64).reshape(3, 3)
    pbc = np.broadcast_to(np.asarray(pbc, dtype=bool), (3,))
    box = np.zeros(3)
    for d in range(3):
        if not pbc[d]:
            continue
        off = np.delete(cell[d], d)
        if np.any(np.abs(off) > 1e-12 * max(abs(cell[d, d]), 1.0)) or \
                np.any(np.abs(np.delete(cell[:, d], d)) > 1e-12 * max(abs(cell[d, d]), 1.0)):
            raise InputError(f"periodic axis {d}: the cell is not orthorhombic (cell = "
                             f"{cell.tolist()}); only rectangular periodic boxes are supported")
        if not np.isfinite(cell[d, d]) or cell[d, d] <= 0.0:
            raise InputError(f"periodic axis {d}: box length {cell[d, d]} must be > 0")
        box[d] = cell[d, d]
    return box


def minimum_images(d, box):
    """Displacements ``d`` (..., 3) [Å] wrapped to their minimum images on the periodic axes
    (box length > 0), in place; returns ``d``."""
    per = np.asarray(box) > 0
    d[..., per] -= box[per] * np.rint(d[..., per] / box[per])
    return d


def arrays_from_atoms(atoms):
    """Validated ``(x, v, masses)`` copies from ``atoms`` [Å, Å/ASE time, amu]."""
    m = np.array(atoms.get_masses(), dtype=np.float64)
    bad = np.flatnonzero(~(m > 0.0) | ~np.isfinite(m))
    if bad.size:
        a = bad[0]
        raise InputError(f"particle {a} ({atoms[a].symbol}) has mass {m[a]}; masses must be "
                         "finite and > 0 (set them with atoms.set_masses)")
    x = np.array(atoms.get_positions(), dtype=np.float64, order="C")
    v = np.array(atoms.get_momenta(), dtype=np.float64, order="C") / m[:, None]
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


def check_finite(arr, what):
    """Raise naming the first particle whose row of ``arr`` is not finite."""
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        a = bad[0]
        raise InputError(f"particle {a} has a non-finite {what} {arr[a].tolist()}")
