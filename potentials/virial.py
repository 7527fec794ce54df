"""The virial of a potential, from which the stress and the pressure follow.

For a potential V of positions x in a box of lengths L, the virial is the 3x3 tensor

    W_ab = -dV/d eps_ab   under the homogeneous strain x -> (1 + eps) x, L -> (1 + eps) L,

in eV. For pair forces it is sum over pairs of d (x) F (d = x_i - x_j under the minimum image, F
the force on i); in an open system of a translation invariant potential it is sum_i x_i (x) F_i.
ASE's stress is sigma = -W / V [eV/Å³] for the box volume V, and the pressure
P = (2 K + tr W) / (3 V) with the kinetic energy K (:mod:`avimd.pressure`).

How each kind of potential computes it (:attr:`potentials.Potential.virial_kind`):

* ``"kernel"``, the list potentials (LennardJones, Morse, NonBonded, DSFCoulomb, LJCoulomb):
  their kernel's own walk, summing each pair's fr d d^T as it adds the forces
  (:func:`potentials.pair_loop.pair_rows_virial`), together with the switch's forces on group
  centres and the dispersion correction (C / V: E on the diagonal). The compiled function is
  named in the registry beside the kernel (``Spec.virials``) and compiled on first use.
* ``"terms"``, the term potentials (bonds, angles, torsions, CMAP, exception pairs): one
  generic loop, :func:`term_virial`, that calls the kernel on each term alone, its atoms
  unwrapped (each the minimum image of the one before it) in an open box, and sums
  x_k (x) F_k over the term's atoms. Exact when a term spans less than half a box, the
  bonded kernels' own convention.
* :class:`potentials.EwaldSum` has its own: the reciprocal space from the influence function
  (Essmann et al. 1995, eq. 2.52), the excluded pairs' erf terms, and the net-charge term.
* ``None``: :class:`potentials.UniformField` (an external field's virial depends on the
  origin) and :class:`potentials.CustomPotential` (a user's kernel does not say what its terms
  are): asking raises an error naming the potential.
"""

import importlib

import numpy as np
from numba import njit

from .errors import InputError
from .function_table import kernel_at
from .kernel import image


@njit(cache=True)
def term_virial(kernels, x, box, idx, params, iwork, fwork, arity, per_term, w):
    """Sum of the terms' energies; adds each term's virial into ``w``.

    ``kernels`` holds the term kernel (the rows of a one-kernel
    :class:`potentials.function_table.FunctionTable`, so this loop is compiled once for every
    kernel); ``idx`` its (m, columns) terms with the atoms in the first ``arity``
    columns; ``per_term``: params row t belongs to term t (else the kernel indexes params
    through the term's other columns, as CMAP's patches)."""
    kernel = kernel_at(kernels, 0)
    m, columns = idx.shape[0], idx.shape[1]
    xl = np.zeros((arity, 3))
    fl = np.zeros((arity, 3))
    il = np.zeros((1, columns), np.int64)
    pl = np.zeros((1, params.shape[1]))
    open_box = np.zeros(3)
    for a in range(arity):
        il[0, a] = a
    energy = 0.0
    for t in range(m):
        first = idx[t, 0]
        for d in range(3):
            xl[0, d] = x[first, d]
        for a in range(1, arity):
            i = idx[t, a]
            b = idx[t, a - 1]
            dx, dy, dz = image(x[i, 0] - x[b, 0], x[i, 1] - x[b, 1], x[i, 2] - x[b, 2], box)
            xl[a, 0] = xl[a - 1, 0] + dx
            xl[a, 1] = xl[a - 1, 1] + dy
            xl[a, 2] = xl[a - 1, 2] + dz
        for c in range(arity, columns):
            il[0, c] = idx[t, c]
        fl[:, :] = 0.0
        if per_term:
            pl[0, :] = params[t]
            energy += kernel(xl, open_box, il, pl, iwork, fwork, fl)
        else:
            energy += kernel(xl, open_box, il, params, iwork, fwork, fl)
        for a in range(arity):
            for p in range(3):
                for q in range(3):
                    w[p, q] += xl[a, p] * fl[a, q]
    return energy


def virial_function(potential, box=None):
    """The compiled virial of ``potential``'s kernel (``virial = "kernel"``): the registry's
    ``Spec.virials`` entry beside the kernel in use (its ``Spec.triclinic_virials`` twin
    where ``box`` is a triclinic (6,) one), or None."""
    from .registry import SPECS

    for base in type(potential).__mro__:
        spec = SPECS.get(base.__name__)
        if spec is None or base.__module__ != f"potentials.{spec.module}":
            continue
        module = importlib.import_module(base.__module__)
        virials = spec.virials
        if box is not None and len(box) == 6 and spec.triclinic_virials:
            virials = spec.triclinic_virials
        for name, virial in zip(spec.kernels, virials):
            if getattr(module, name) is potential.kernel:
                return getattr(module, virial)
        return None
    return None


def evaluate_virial(potential, positions, box, particles=None):
    """Energy [eV], (n, 3) forces [eV/Å] on all ``positions`` and the 3x3 virial [eV] of a
    compiled potential, outside any simulation (fresh workspaces). ``box`` is the kernel box
    (:mod:`potentials.kernel`)."""
    if potential.virial_kind is None:
        raise InputError(f"{type(potential).__name__} has no virial (stress): "
                         f"{potential.no_virial_reason}")
    x = np.ascontiguousarray(positions, dtype=np.float64)
    box = np.ascontiguousarray(box, dtype=np.float64)
    p = potential.default_particles(len(x)) if particles is None else \
        np.ascontiguousarray(particles, dtype=np.int64)
    idx, params, iw, fw = potential.kernel_arrays(p, x, box)
    energy, fl, w = virial_on_arrays(potential, np.ascontiguousarray(x[p]), box, idx, params,
                                     iw, fw)
    forces = np.zeros_like(x)
    forces[p] = fl
    return energy, forces, w


def virial_on_arrays(potential, x, box, idx, params, iwork, fwork):
    """``(energy, forces, virial)`` of a compiled potential on its own particles' positions
    ``x`` with the kernel arrays given (a simulation's, whose workspaces the caller copies:
    they are updated here as by an event)."""
    name = type(potential).__name__
    mode = potential.virial_kind
    if mode is None:
        raise InputError(f"{name} has no virial (stress): {potential.no_virial_reason}")
    w = np.zeros((3, 3))
    if mode == "terms":
        fl = np.zeros((len(x), 3))
        energy = potential.kernel_for(box)(x, box, idx, params, iwork, fwork, fl)
        from .function_table import FunctionTable
        from .kernel import KERNEL_TYPE

        table = FunctionTable([potential.kernel], KERNEL_TYPE)
        term_virial(table.rows, x, box, idx, params, iwork, fwork, potential.arity,
                    potential.per_term_params, w)
        return float(energy), fl, w
    function = virial_function(potential, box)
    if function is None:
        raise InputError(f"{name}: its kernel {getattr(potential.kernel, '__name__', '?')} has "
                         "no virial function in the registry")
    while True:
        fl = np.zeros((len(x), 3))
        w[:] = 0.0
        energy = function(x, box, idx, params, iwork, fwork, fl, w)
        if iwork[0] == 0:
            break
        iwork, fwork = potential.grow(iwork, fwork)
    return float(energy), fl, w
