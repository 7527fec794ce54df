"""External fields: potentials that are not translation invariant (a uniform force, atoms
restrained to fixed points)."""

import math

import numpy as np
from numba import njit

from .base import Potential, TermPotential
from .errors import InputError
from .kernel import image


@njit(cache=True, error_model="numpy")
def uniform_field_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = -sum_a F_a . x_a with one force row for all particles or one row per particle."""
    per_particle = params.shape[0] > 1
    energy = 0.0
    for i in range(x.shape[0]):
        r = i if per_particle else 0
        for d in range(3):
            energy -= params[r, d] * x[i, d]
            forces[i, d] += params[r, d]
    return energy


class UniformField(Potential):
    """A constant force on every particle of the subsystem, V = -sum_a F . x_a.

    Parameters
    ----------
    force : array_like, shape (3,) or (n, 3)
        Force [eV/Å] on each particle (one row for all, or one row per subsystem particle). For
        gravity use ``force = m * g`` per particle (g in Å per ASE time unit squared).

    Examples
    --------
    >>> from potentials import UniformField
    >>> field = UniformField([0.0, 0.0, -0.01])
    """

    translation_invariant = False
    rotation_invariant = False
    virial_kind = None
    frame_independent = False
    no_virial_reason = "an external field's virial depends on the origin of coordinates"

    def __init__(self, force):
        f = np.asarray(force, dtype=np.float64)
        if f.ndim == 1:
            f = f.reshape(1, -1)
        if f.ndim != 2 or f.shape[1] != 3:
            raise InputError(f"UniformField: force must have shape (3,) or (n, 3), got {f.shape}")
        if not np.isfinite(f).all():
            raise InputError("UniformField: force must be finite")
        self.force = f

    def validate(self, particles, n_atoms, box, where):
        if self.force.shape[0] not in (1, len(particles)):
            raise InputError(f"{where}: UniformField has {self.force.shape[0]} force rows for "
                             f"{len(particles)} particles")

    def arrays(self, particles, positions, box):
        return np.zeros((0, 0), np.int64), self.force, np.zeros(1, np.int64), np.zeros(0)

    def parameters(self):
        return {"force": self.force}


@njit(cache=True, error_model="numpy")
def position_restraint_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum_t 1/2 k_t |d_t|^2, d_t the minimum image of x[i_t] - (x0, y0, z0)_t, or with a
    flat bottom r0_t > 0, 1/2 k_t (|d_t| - r0_t)^2 beyond r0_t and 0 within (rows of params:
    k, x0, y0, z0, r0); either kind of box."""
    energy = 0.0
    for t in range(idx.shape[0]):
        i = idx[t, 0]
        k = params[t, 0]
        dx, dy, dz = image(x[i, 0] - params[t, 1], x[i, 1] - params[t, 2],
                           x[i, 2] - params[t, 3], box)
        r0 = params[t, 4]
        if r0 > 0.0:  # flat bottomed: the spring acts beyond r0 only
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            if r <= r0:
                continue
            energy += 0.5 * k * (r - r0) * (r - r0)
            g = k * (r - r0) / r
        else:
            energy += 0.5 * k * (dx * dx + dy * dy + dz * dz)
            g = k
        forces[i, 0] -= g * dx
        forces[i, 1] -= g * dy
        forces[i, 2] -= g * dz
    return energy


class PositionRestraint(TermPotential):
    """Atoms held near fixed points by springs, V = sum 1/2 k |d|^2, d the minimum image of x -
    x0 (OpenMM's ``CustomExternalForce("k*periodicdistance(x, y, z, x0, y0, z0)^2")`` is this
    with 2 k); with a flat bottom r0 > 0, 1/2 k (|d| - r0)^2 beyond r0 and no force within
    (ASE's ``Hookean(a, point, k, rt)``, with r0 = rt).

    Parameters
    ----------
    indices : array_like of int, shape (m,) or (m, 1)
        The restrained atoms, global indices.
    k : float or array_like, shape (m,)
        Spring constants [eV/Å²].
    x0, y0, z0 : float or array_like, shape (m,)
        The points [Å] they are held near.
    r0 : float or array_like, shape (m,)
        The radius [Å] of each spring's flat bottom (default 0: harmonic everywhere).

    Examples
    --------
    >>> from potentials import PositionRestraint
    >>> hold = PositionRestraint([0, 5], k=1.0, x0=[0.0, 3.0], y0=0.0, z0=0.0)
    """

    arity = 1
    terms_name = "indices"
    ranges = {"k": dict(minimum=0.0, unit="eV/Å²"), "x0": dict(unit="Å"),
              "y0": dict(unit="Å"), "z0": dict(unit="Å"), "r0": dict(minimum=0.0, unit="Å")}
    translation_invariant = False
    rotation_invariant = False
    frame_independent = False
    virial_kind = None
    no_virial_reason = ("a position restraint holds atoms near fixed points, which do not move "
                        "with the box")

    def __init__(self, indices, k, x0, y0, z0, r0=0.0):
        a = np.asarray(indices)
        super().__init__(a.reshape(-1, 1) if a.ndim == 1 else a, k=k, x0=x0, y0=y0, z0=z0,
                         r0=r0)
