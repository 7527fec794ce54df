"""External fields: potentials that are not translation invariant (a uniform force, atoms
restrained to fixed points, walls)."""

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


@njit(cache=True, error_model="numpy")
def plane_wall_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = sum_t 1/2 k_t d_t^2 where d_t = n_t . x[i_t] + c_t > 0 is the signed distance to the
    plane on the side its unit normal n_t points to, and 0 on the other (rows of params: k,
    nx, ny, nz, c); positions as they are, no periodic image (ASE's Hookean to a plane)."""
    energy = 0.0
    for t in range(idx.shape[0]):
        i = idx[t, 0]
        nx, ny, nz = params[t, 1], params[t, 2], params[t, 3]
        d = nx * x[i, 0] + ny * x[i, 1] + nz * x[i, 2] + params[t, 4]
        if d > 0.0:
            k = params[t, 0]
            energy += 0.5 * k * d * d
            forces[i, 0] -= k * d * nx
            forces[i, 1] -= k * d * ny
            forces[i, 2] -= k * d * nz
    return energy


class PlaneWall(TermPotential):
    """Atoms pushed back across planes by springs: V = sum 1/2 k d^2 for an atom on the side
    of its plane n . x + c = 0 that the normal n points to, d = (n . x + c) / |n| its distance
    there, and no force on the other side (ASE's ``Hookean(a, (A, B, C, D), k)``; a harmonic
    wall, LAMMPS's ``fix wall/harmonic`` with the wall at the plane). Positions are taken as
    they are (no periodic image), as ASE does.

    Parameters
    ----------
    indices : array_like of int, shape (m,) or (m, 1)
        The atoms, global indices.
    k : float or array_like, shape (m,)
        Spring constants [eV/Å²].
    nx, ny, nz : float or array_like, shape (m,)
        Each plane's normal (any length > 0; it is made a unit vector, c with it), pointing to
        the side where the spring acts.
    c : float or array_like, shape (m,)
        Each plane's offset [Å times the normal's length]: the plane is n . x + c = 0.

    Examples
    --------
    >>> from potentials import PlaneWall
    >>> ceiling = PlaneWall([3, 4], k=5.0, nx=0.0, ny=0.0, nz=1.0, c=-20.0)  # z <= 20 Å
    """

    arity = 1
    terms_name = "indices"
    ranges = {"k": dict(minimum=0.0, unit="eV/Å²"), "c": dict(unit="Å")}
    translation_invariant = False
    rotation_invariant = False
    frame_independent = False
    virial_kind = None
    no_virial_reason = "a wall is fixed in space; it does not move with the box"

    def __init__(self, indices, k, nx, ny, nz, c):
        a = np.asarray(indices)
        super().__init__(a.reshape(-1, 1) if a.ndim == 1 else a, k=k, nx=nx, ny=ny, nz=nz, c=c)
        n = self._normals()
        bad = np.flatnonzero(~(np.linalg.norm(n, axis=1) > 0.0))
        if bad.size:
            raise InputError(f"PlaneWall: the normal of term {bad[0]} ({n[bad[0]].tolist()}) "
                             "must be nonzero")

    def _normals(self):
        return np.column_stack([self._params[k] for k in ("nx", "ny", "nz")]).reshape(-1, 3)

    def arrays(self, particles, positions, box):
        # the kernel takes unit normals, c with them (the parameters stay as given, so that a
        # checkpoint rebuilds the same numbers)
        idx, params, iwork, fwork = super().arrays(particles, positions, box)
        length = np.linalg.norm(self._normals(), axis=1)
        params = params.copy()
        params[:, 1:5] /= length[:, None]
        return idx, params, iwork, fwork
