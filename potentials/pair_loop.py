"""The loops over a Verlet list's pairs, written once for every kernel that walks a list.

A kernel supplies what one pair does, these functions the walk (rows in the list's cell order,
minimum-image separations, forces summed per row and written to the row's atom once). In a
rectangular box each row's near partners come first (:mod:`potentials.neighbors`: their raw
separation is the minimum image until the next build) and are taken without rounding:

* :func:`pair_rows` sums a conservative pair energy and adds its central forces. The kernel
  gives two functions, inlined into the loop:

  - ``row(consts, params, i) -> ctx``: what the row's atom i brings (its charge...) together
    with the kernel's constants, read once per row;
  - ``pair(ctx, params, j, r2) -> (e, fr)``: the energy of the pair (i, j) at squared distance
    r2 and fr = -dV/dr / r; (0.0, 0.0) for a listed pair out of range.

  Used by :mod:`potentials.pair` (LJ, tapered LJ, Morse: one pair function each, serial or
  threaded) and :mod:`potentials.nonbonded` (LJ + DSF Coulomb and its distance-split parts).
  :func:`pair_rows_virial` is the same walk also summing the virial (:mod:`potentials.virial`).
* :func:`all_pairs` is the same sum over every pair of an open system without a list (the
  kernels of OpenMM's NoCutoff: :mod:`potentials.lj_coulomb`).
* :func:`visit_pairs` calls ``visit(ctx, i, j, dx, dy, dz, r2) -> float`` on every listed
  pair in the same order and sums what it returns: for updates that act on both atoms of a pair
  at once, in sequence, as the pairwise thermostat's (:mod:`potentials.forcing`).

The row and pair functions are compile-time arguments (Numba specialises the inlined loop for
each), so a kernel pays no call per pair. Pass them from a cached kernel as globals; a parallel
function must name them itself (Numba cannot cache a parallel function given a function
argument), see :mod:`potentials.pair`'s threaded kernels.
"""

from numba import njit

from .kernel import add_force, add_pair_virial, image, minimum_image, row_pair_force
from .neighbors import layout, split_start


@njit(cache=True, inline="always")
def same_row(consts, params, i):
    """The ``row`` function of a potential whose pairs all share one parameter set."""
    return consts


@njit(cache=True, inline="always")
def pair_step(pair, ctx, params, j, dx, dy, dz, forces, w, with_virial, fxi, fyi, fzi):
    """One listed pair (i, j) of a row, d = x_i - x_j: its energy, forces[j] -= f d and, when
    ``with_virial``, w += f d d^T; returns ``(e, fxi, fyi, fzi)``, the row's running force
    plus f d (every walk below takes its pairs through this)."""
    e, fr = pair(ctx, params, j, dx * dx + dy * dy + dz * dz)
    fxi, fyi, fzi = row_pair_force(forces, j, fr, dx, dy, dz, fxi, fyi, fzi)
    if with_virial:
        add_pair_virial(w, fr, dx, dy, dz)
    return e, fxi, fyi, fzi


@njit(cache=True, inline="always")
def pair_rows(row, pair, consts, x, box, params, iwork, off0, order0, nb0, r_start, r_stop,
              forces):
    """Energy of list rows r_start..r_stop of the list in ``iwork`` (CSR row offsets at off0,
    row order at order0, neighbours at nb0: :func:`potentials.neighbors.layout`), adding their
    forces into ``forces``; a rectangular box."""
    return pair_rows_virial(row, pair, consts, x, box, params, iwork, off0, order0, nb0,
                            r_start, r_stop, forces, forces, False)


@njit(cache=True, inline="always")
def pair_rows_virial(row, pair, consts, x, box, params, iwork, off0, order0, nb0, r_start,
                     r_stop, forces, w, with_virial):
    """:func:`pair_rows`, also adding each pair's virial fr d d^T into the 3x3 ``w`` when
    ``with_virial`` (a constant at every call site: the force kernels pass False and
    ``forces`` for ``w``, and the branch is compiled away); a rectangular box."""
    bx, by, bz = box[0], box[1], box[2]
    split0 = split_start(iwork, nb0)
    energy = 0.0
    for r in range(r_start, r_stop):
        i = iwork[order0 + r]
        ctx = row(consts, params, i)
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        fxi = 0.0
        fyi = 0.0
        fzi = 0.0
        split = iwork[split0 + r]
        # the near partners: the raw separation is the minimum image (neighbors._split_rows)
        for q in range(iwork[off0 + r], split):
            j = iwork[nb0 + q]
            dx = xi - x[j, 0]
            dy = yi - x[j, 1]
            dz = zi - x[j, 2]
            e, fxi, fyi, fzi = pair_step(pair, ctx, params, j, dx, dy, dz, forces, w, with_virial,
                                         fxi, fyi, fzi)
            energy += e
        for q in range(split, iwork[off0 + r + 1]):
            j = iwork[nb0 + q]
            dx = minimum_image(xi - x[j, 0], bx)
            dy = minimum_image(yi - x[j, 1], by)
            dz = minimum_image(zi - x[j, 2], bz)
            e, fxi, fyi, fzi = pair_step(pair, ctx, params, j, dx, dy, dz, forces, w, with_virial,
                                         fxi, fyi, fzi)
            energy += e
        add_force(forces, i, fxi, fyi, fzi)
    return energy


@njit(cache=True, inline="always")
def pair_rows_triclinic(row, pair, consts, x, box, params, iwork, off0, order0, nb0, r_start,
                        r_stop, forces, w, with_virial):
    """:func:`pair_rows_virial` in a triclinic box (separations by
    :func:`potentials.kernel.image`): the triclinic twins' walk. Written apart from the
    rectangular one, which must hold no trace of it: with the kind of box a parameter of one
    walk, in.lj's pair kernel read 12% slower (benchmarks/README.md)."""
    energy = 0.0
    for r in range(r_start, r_stop):
        i = iwork[order0 + r]
        ctx = row(consts, params, i)
        fxi = 0.0
        fyi = 0.0
        fzi = 0.0
        for q in range(iwork[off0 + r], iwork[off0 + r + 1]):
            j = iwork[nb0 + q]
            dx, dy, dz = image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box)
            e, fxi, fyi, fzi = pair_step(pair, ctx, params, j, dx, dy, dz, forces, w, with_virial,
                                         fxi, fyi, fzi)
            energy += e
        add_force(forces, i, fxi, fyi, fzi)
    return energy


@njit(cache=True, inline="always")
def all_pairs(row, pair, consts, x, params, iwork, fwork, forces, w, with_virial):
    """:func:`pair_rows_virial` over every pair i < j of an open system, no list and no
    cutoff, but the excluded ones: row i's excluded partners are marked in fwork[3n:4n] (with
    i + 1) from the exclusion CSR in iwork (:func:`potentials.neighbors.fresh`)."""
    n = x.shape[0]
    ex_off0, ex0, _, _, _ = layout(iwork, n)
    mark = fwork[3 * n:4 * n]
    energy = 0.0
    for i in range(n):
        for q in range(iwork[ex_off0 + i], iwork[ex_off0 + i + 1]):
            mark[iwork[ex0 + q]] = i + 1.0
        ctx = row(consts, params, i)
        fxi = 0.0
        fyi = 0.0
        fzi = 0.0
        for j in range(i + 1, n):
            if mark[j] == i + 1.0:
                continue
            dx = x[i, 0] - x[j, 0]
            dy = x[i, 1] - x[j, 1]
            dz = x[i, 2] - x[j, 2]
            e, fxi, fyi, fzi = pair_step(pair, ctx, params, j, dx, dy, dz, forces, w, with_virial,
                                         fxi, fyi, fzi)
            energy += e
        add_force(forces, i, fxi, fyi, fzi)
    return energy


@njit(cache=True, inline="always")
def visit_pairs(visit, ctx, x, box, iwork, off0, order0, nb0, n):
    """Sum of ``visit(ctx, i, j, dx, dy, dz, r2)`` over every pair of the list's n rows, in
    list order, (dx, dy, dz) = x_i - x_j under the minimum image."""
    total = 0.0
    for r in range(n):
        i = iwork[order0 + r]
        for q in range(iwork[off0 + r], iwork[off0 + r + 1]):
            j = iwork[nb0 + q]
            dx, dy, dz = image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2], box)
            total += visit(ctx, i, j, dx, dy, dz, dx * dx + dy * dy + dz * dz)
    return total
