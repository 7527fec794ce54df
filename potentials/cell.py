"""The periodic cell as the kernels take it: an ASE cell and pbc turned into the kernels' box
(:mod:`potentials.kernel`), the rotation that brings a triclinic cell into its standard form,
and the stress of a virial in that box.

Both :class:`potentials.calculator.PotentialCalculator` and :mod:`avimd` (its simulations take
their box here) use these, so they live in the layer below both.
"""

import numpy as np

from .errors import InputError


def box_lengths(cell, pbc):
    """The kernels' box (:mod:`potentials.kernel`) of an ASE cell: (3,) periodic lengths [Å]
    with 0.0 on open axes for a rectangular cell, or (6,) ``[a_x, b_y, c_z, b_x, c_x, c_y]``
    for a triclinic cell periodic on all three axes, or for a slab periodic along a and b
    only (``pbc=(True, True, False)``, a hexagonal surface cell, LAMMPS's ``boundary p p f``
    with an xy tilt): then ``c_z = c_x = c_y = 0``, the open axis.

    A triclinic cell must be lower triangular (a along x, b in the xy plane: OpenMM's and
    LAMMPS's orientation, ``atoms.cell.standard_form()``); it is brought to OpenMM's reduced
    form (|b_x|, |c_x| <= a_x / 2, |c_y| <= b_y / 2) by adding lattice vectors, which leaves
    the lattice, and so the periodic system, unchanged. The vector of an open axis plays no
    part (nothing repeats along it), so its direction is free.
    """
    cell = np.asarray(cell, dtype=np.float64).reshape(3, 3)
    pbc = np.broadcast_to(np.asarray(pbc, dtype=bool), (3,))
    if not np.isfinite(cell).all():
        raise InputError(f"the cell holds non-finite values (cell = {cell.tolist()})")
    scale = max(float(np.abs(cell).max()), 1.0)
    tilted = np.abs(cell - np.diag(np.diag(cell))) > 1e-12 * scale
    box = np.zeros(3)
    if pbc.all() and tilted.any():
        if tilted[np.triu_indices(3, 1)].any():
            raise InputError(f"the triclinic cell {cell.tolist()} is not lower triangular: "
                             "rotate the system so that a lies along x and b in the xy plane "
                             "(avimd.system.in_standard_form(atoms) gives the turned atoms and "
                             "the rotation; avimd.AVI, PotentialCalculator and `avimd run` "
                             "turn it themselves)")
        a, b, c = cell[0].copy(), cell[1].copy(), cell[2].copy()
        for d, v in ((0, a[0]), (1, b[1]), (2, c[2])):
            if v <= 0.0:
                raise InputError(f"periodic axis {d}: the cell's diagonal entry {v} must be "
                                 f"> 0 (cell = {cell.tolist()})")
        c -= b * np.round(c[1] / b[1])
        c -= a * np.round(c[0] / a[0])
        b -= a * np.round(b[0] / a[0])
        return np.array([a[0], b[1], c[2], b[0], c[0], c[1]])
    # only the periodic vectors matter: each must lie along its own axis, except a slab's b,
    # which may lean in the xy plane
    slab = bool(pbc[0] and pbc[1] and not pbc[2])
    for d in range(3):
        if not pbc[d]:
            continue
        leaning = tilted[d] & pbc  # components along the other periodic axes
        if slab and d == 1:
            leaning[0] = False  # b_x: the slab's tilt
        if leaning.any() or (tilted[d] & ~pbc).any():
            remedy = ("rotate the slab: avimd.system.in_standard_form(atoms) gives the "
                      "turned atoms and the rotation; avimd.AVI, PotentialCalculator and "
                      "`avimd run` turn it themselves") if slab else \
                "rotate the system or make every axis periodic"
            raise InputError(
                f"periodic axis {d}: the cell vector {cell[d].tolist()} does not lie along "
                f"axis {d} (cell = {cell.tolist()}, pbc = {pbc.tolist()}); with open axes "
                "each periodic vector must lie along its own axis, or, for a slab periodic "
                "along a and b (pbc=(True, True, False)), a along x and b in the xy plane "
                f"(ASE's surface builders give that form): {remedy}")
        if cell[d, d] <= 0.0:
            raise InputError(f"periodic axis {d}: box length {cell[d, d]} must be > 0")
        box[d] = cell[d, d]
    if slab and tilted[1, 0]:
        b_x = cell[1, 0] - box[0] * np.round(cell[1, 0] / box[0])  # reduced: |b_x| <= a_x / 2
        return np.array([box[0], box[1], 0.0, b_x, 0.0, 0.0])
    return box


def stress_from_virial(w, box, volume=None):
    """ASE's stress [eV/Å³, Voigt order xx, yy, zz, yz, xz, xy] of the virial ``w`` (3x3
    [eV], -dV/d(strain)) in the kernel box ``box`` (its volume a_x b_y c_z): -W / V; or in
    ``volume`` [Å³] where given (a cell with open axes: ASE's calculators divide by the
    cell's volume, vacuum included)."""
    sigma = -w / float(np.prod(box[:3]) if volume is None else volume)
    return np.array([sigma[0, 0], sigma[1, 1], sigma[2, 2], sigma[1, 2], sigma[0, 2],
                     sigma[0, 1]])


def standard_frame_rotation(cell, pbc, owner):
    """The rotation R that makes a periodic triclinic ``cell`` (rows a, b, c) lower triangular,
    ``cell @ R`` (a along x, b in the xy plane: what the kernels take; positions turn as
    ``x @ R``, and back as ``x @ R.T``), or None when the cell already is or has open axes
    (:func:`box_lengths` judges those). A slab (``pbc=(True, True, False)``) is turned so
    that its a lies along x and b in the xy plane (its open c turns with it and plays no
    part). A left-handed cell (negative volume) is an error naming ``owner``."""
    cell = np.asarray(cell, dtype=np.float64).reshape(3, 3)
    pbc = np.broadcast_to(np.asarray(pbc, dtype=bool), (3,))
    if not np.isfinite(cell).all():
        return None
    scale = max(float(np.abs(cell).max()), 1.0)
    if pbc.tolist() == [True, True, False]:  # a slab: a along x, b in the xy plane
        if max(abs(cell[0, 1]), abs(cell[0, 2]), abs(cell[1, 2])) <= 1e-12 * scale:
            return None
        frame = np.array([cell[0], cell[1], np.cross(cell[0], cell[1])])  # c plays no part
        if np.abs(frame[2]).max() <= 0.0:
            return None  # a and b parallel: box_lengths says so
    elif not pbc.all():
        return None
    elif np.abs(cell[np.triu_indices(3, 1)]).max() <= 1e-12 * scale:
        return None
    else:
        frame = cell
    q, r = np.linalg.qr(frame.T)  # frame^T = Q R, so frame Q = R^T, lower triangular
    signs = np.where(np.diag(r) < 0, -1.0, 1.0)  # a positive diagonal
    rotation = q * signs[None, :]
    if np.linalg.det(rotation) < 0:
        raise InputError(f"{owner}: the cell {cell.tolist()} is left-handed (negative volume)")
    return rotation


def frame_dependent(potentials):
    """The class name of the first potential in ``potentials`` whose energy changes when the
    whole system, box included, is rotated (``frame_independent`` False: an external field),
    or None."""
    for pot in potentials:
        if not getattr(pot, "frame_independent", True):
            return type(pot).__name__
    return None


def refuse_frame_dependent(potentials, cell, error=InputError):
    """Raise ``error`` when one of ``potentials`` depends on the frame, so that the system
    with the triclinic cell ``cell`` (a phrase naming it, "AVI: the triclinic cell ...")
    cannot be turned into the cell's standard form for it."""
    fixed = frame_dependent(potentials)
    if fixed is not None:
        raise error(f"{cell} is not lower triangular and {fixed} depends on the frame (it "
                    "cannot be turned into the cell's standard form): give the cell in ASE's "
                    "standard form (a along x, b in the xy plane)")
