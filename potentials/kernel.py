"""The calling convention shared by every potential kernel.

A kernel is a Numba function compiled for :data:`KERNEL_SIGNATURE`::

    energy = kernel(x, box, idx, params, iwork, fwork, forces)

=========  ====================  ==========================================================
argument   type                  meaning
=========  ====================  ==========================================================
x          float64[:, ::1]       (n, 3) positions [Å] of the subsystem's own particles, in
                                 the order of ``Subsystem.particles`` (local indices 0..n-1)
box        float64[::1]          (3,) periodic box lengths [Å], 0.0 marking a non-periodic
                                 axis; or (6,) a triclinic box, periodic on all axes, in
                                 OpenMM's reduced form: a = (a_x, 0, 0), b = (b_x, b_y, 0),
                                 c = (c_x, c_y, c_z) stored as [a_x, b_y, c_z, b_x, c_x, c_y]
                                 with |b_x|, |c_x| <= a_x / 2 and |c_y| <= b_y / 2, or a slab
                                 periodic along a and b only (c_z = c_x = c_y = 0: z open).
                                 Take separations with :func:`image`, which handles all
idx        int64[:, ::1]         the potential's integer data: (m, arity) terms in *local*
                                 indices (bonds, angles...) with any whole-number parameters
                                 after the atoms, a row of settings (a pair potential's
                                 thread blocks and share), or a (0, 0) array
params     float64[:, ::1]       (m, p) float parameters, one row per term (or one row in
                                 all); integers never ride here
iwork      int64[::1]            integer workspace owned by the subsystem; ``iwork[0]`` is the
                                 status word (0 = fine; :data:`STATUS_OVERFLOW` asks Python to
                                 grow the workspace and call again)
fwork      float64[::1]          float workspace owned by the subsystem (e.g. neighbor-list
                                 reference positions)
forces     float64[:, ::1]       (n, 3) zeroed on entry; the kernel *adds* -dV/dx [eV/Å]
=========  ====================  ==========================================================

It returns the potential energy V [eV]. A kernel must be a pure function of ``x`` (given its
workspaces), must not allocate per call in the common path, and is called once per event of its
subsystem from inside the compiled event loop: it is never wrapped in Python.

Kernels are called through first-class function pointers, so the event loop is compiled (and cached
on disk) once, whatever kernels a simulation uses, built-in or the user's own.
"""

import numpy as np
from numba import njit, types

KERNEL_SIGNATURE = types.float64(
    types.float64[:, ::1],  # x
    types.float64[::1],  # box
    types.int64[:, ::1],  # idx
    types.float64[:, ::1],  # params
    types.int64[::1],  # iwork
    types.float64[::1],  # fwork
    types.float64[:, ::1],  # forces
)
KERNEL_TYPE = types.FunctionType(KERNEL_SIGNATURE)

#: LLVM fast-math flags for the pair kernels: fused multiply-add, reciprocal for division and
#: no signed zeros. No reassociation ("reassoc") and no finite-math assumptions ("nnan",
#: "ninf"): sums keep their order, so results stay deterministic and non-finite forces are still
#: caught. Faster on the LJ pair loop (benchmarks/README.md, "Design measurements").
FASTMATH = {"contract", "arcp", "nsz"}

#: iwork[0] value asking Python to enlarge the subsystem's workspace and retry the event.
STATUS_OVERFLOW = 1


@njit(cache=True, inline="always")
def taper(r, r_lo, inv_width):
    """The C2 switch from 1 at r_lo to 0 at r_lo + 1 / inv_width, and its derivative over r:
    ``(S, dS/dr / r)`` with S = (1 - x)^3 (1 + 3x + 6x^2) = 1 - x^3 (10 - 15x + 6x^2),
    x = (r - r_lo) inv_width (LAMMPS lj/mdf's taper, r-RESPA's distance switch). Below r_lo x
    is clamped to 0, where S = 1 and dS/dr = 0 exactly, so callers need no branch there.
    Products are written out: numba lowers float ** int to a pow call."""
    x = max((r - r_lo) * inv_width, 0.0)
    omx = 1.0 - x
    omx2 = omx * omx
    return omx2 * omx * (1.0 + 3.0 * x + 6.0 * x * x), -30.0 * x * x * omx2 * inv_width / r


@njit(cache=True, inline="always")
def add_pair_force(forces, i, j, f, dx, dy, dz):
    """A central pair force: forces[i] += f d and forces[j] -= f d, with f = -dV/dr / r and
    d = x_i - x_j."""
    forces[i, 0] += f * dx
    forces[i, 1] += f * dy
    forces[i, 2] += f * dz
    forces[j, 0] -= f * dx
    forces[j, 1] -= f * dy
    forces[j, 2] -= f * dz


@njit(cache=True, inline="always")
def add_pair_virial(w, f, dx, dy, dz):
    """The virial of a central pair force f d (d = x_i - x_j, f = -dV/dr / r) into the 3x3
    ``w``: w += f d d^T (:mod:`potentials.virial`)."""
    w[0, 0] += f * dx * dx
    w[0, 1] += f * dx * dy
    w[0, 2] += f * dx * dz
    w[1, 0] += f * dy * dx
    w[1, 1] += f * dy * dy
    w[1, 2] += f * dy * dz
    w[2, 0] += f * dz * dx
    w[2, 1] += f * dz * dy
    w[2, 2] += f * dz * dz


@njit(cache=True, inline="always")
def row_pair_force(forces, j, f, dx, dy, dz, fxi, fyi, fzi):
    """One pair of a list row: forces[j] -= f d, and the row's running force (fxi, fyi, fzi)
    plus f d returned (written to its atom once, after the row, with :func:`add_force`)."""
    forces[j, 0] -= f * dx
    forces[j, 1] -= f * dy
    forces[j, 2] -= f * dz
    return fxi + f * dx, fyi + f * dy, fzi + f * dz


@njit(cache=True, inline="always")
def add_force(forces, i, fx, fy, fz):
    """forces[i] += (fx, fy, fz)."""
    forces[i, 0] += fx
    forces[i, 1] += fy
    forces[i, 2] += fz


@njit(cache=True, inline="always")
def minimum_image(d, length):
    """Wrap one displacement component into [-L/2, L/2] when the axis is periodic (L > 0)."""
    if length > 0.0:
        d -= length * np.rint(d / length)
    return d


@njit(cache=True, inline="always")
def image(dx, dy, dz, box):
    """The minimum image of the separation (dx, dy, dz) [Å] in ``box`` (the kernel
    convention's (3,) lengths or (6,) triclinic box). Triclinic: c, then b, then a are taken
    off by rounding, as OpenMM does; the nearest image for separations shorter than half the
    smallest of a_x, b_y, c_z (what cutoffs are checked against). For code outside the hot
    loops; those take :func:`image_of` with the kind of box as a constant."""
    if box.shape[0] == 6:
        return triclinic_image(dx, dy, dz, box)
    return minimum_image(dx, box[0]), minimum_image(dy, box[1]), minimum_image(dz, box[2])


@njit(cache=True, inline="always")
def image_of(dx, dy, dz, box, triclinic):
    """:func:`image` with the kind of box a compile-time constant (``True`` / ``False`` at the
    call site, through inlined helpers): every built-in kernel is compiled for rectangular
    boxes and has a triclinic twin compiled on first use
    (:func:`potentials.registry.triclinic_kernel`), so two copies of each loop are never
    compiled together (they doubled the kernels' compile time)."""
    if triclinic:
        return triclinic_image(dx, dy, dz, box)
    return minimum_image(dx, box[0]), minimum_image(dy, box[1]), minimum_image(dz, box[2])


@njit(cache=True)
def triclinic_image(dx, dy, dz, box):
    """The minimum image in the triclinic box (6,) (see :func:`image`); c_z = 0 is a slab's
    open axis (:func:`potentials.cell.box_lengths`), where nothing is taken off."""
    if box[2] > 0.0:
        s = np.rint(dz / box[2])
        dx -= s * box[4]
        dy -= s * box[5]
        dz -= s * box[2]
    s = np.rint(dy / box[1])
    dx -= s * box[3]
    dy -= s * box[1]
    dx -= box[0] * np.rint(dx / box[0])
    return dx, dy, dz


def box_matrix(box):
    """The cell [Å] (rows a, b, c) of a kernel box (3,) or (6,); zero rows on open axes."""
    box = np.asarray(box, dtype=np.float64)
    cell = np.diag(box[:3])
    if len(box) == 6:
        cell[1, 0], cell[2, 0], cell[2, 1] = box[3], box[4], box[5]
    return cell


def as_kernel_arrays(idx, params, iwork, fwork):
    """Coerce a potential's arrays to the exact dtypes and layouts of :data:`KERNEL_SIGNATURE`."""
    idx = np.ascontiguousarray(idx, dtype=np.int64)
    if idx.ndim != 2:
        raise ValueError(f"kernel terms must be a 2-D (m, arity) array, got shape {idx.shape}")
    params = np.ascontiguousarray(params, dtype=np.float64)
    if params.ndim == 1:
        params = params.reshape(1, -1)
    iwork = np.ascontiguousarray(iwork, dtype=np.int64).ravel()
    if iwork.size == 0:
        iwork = np.zeros(1, np.int64)
    fwork = np.ascontiguousarray(fwork, dtype=np.float64).ravel()
    return idx, params, iwork, fwork


@njit(KERNEL_SIGNATURE, cache=True)
def null_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = 0. Fills the event loop's kernel table when no subsystem has a compiled kernel."""
    return 0.0
