"""External fields: potentials that are not translation invariant."""

import numpy as np
from numba import njit

from .base import Potential
from .errors import InputError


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
