"""Cell-list built Verlet (neighbor) lists kept inside a subsystem's integer workspace.

Layout of ``iwork`` for a pair potential over n particles (jax-md's allocate/update split: Python
allocates with head-room, the kernel updates in place and reports overflow)::

    iwork[0]         status word (STATUS_OVERFLOW when the list did not fit)
    iwork[1]         capacity (number of neighbor slots)
    iwork[2]         number of list builds so far
    iwork[3]         1 when the list is valid, 0 to force a rebuild
    iwork[4]         pairs needed by the last build
    iwork[5]         e, the length of the exclusion list (0: no exclusions)
    then             exclusion CSR offsets (n + 1) and partners (e), both directions, sorted
    then             list CSR offsets (n + 1) over rows r, and the row order (n): row r belongs
                     to particle i = order[r] (rows follow the cell grid, for locality)
    then             neighbor indices (capacity), local: the partners j of row r are
                     nb[off[r]:off[r+1]], each pair stored once
    then             one spill slot (the search writes every candidate, see _search)
    then             row splits (n): row r's partners nb[off[r]:split[r]] are *near* (their
                     raw separation is its own minimum image until the next build, so a
                     rectangular walk takes it without rounding: about 15% of an LJ pair
                     evaluation, benchmarks/README.md), nb[split[r]:off[r+1]] may cross a periodic
                     boundary (:func:`_search`; in a triclinic box every partner is here)

``fwork[:3n]`` holds the positions at the last build. Once the two largest displacements since
then add up to more than the skin (:func:`needs_rebuild`) a pair may have crossed the cutoff
unseen; in a rectangular box the particles that moved enough are then searched for one
(:func:`misses_a_pair`) and the list is rebuilt only when there is one (or when the two add up
to twice the skin), in a triclinic box at once. Excluded
pairs (bonded neighbours) never enter the list; without exclusions the check is skipped.
"""

import math

import numba
import numpy as np
from numba import njit, types

from . import linkage
from .kernel import STATUS_OVERFLOW, image, minimum_image

HEADER = 6


def list_size(n, capacity, n_excluded=0):
    """Length of the iwork array holding a list of ``capacity`` pairs over ``n`` particles."""
    return HEADER + 2 * (n + 1) + 2 * n + n_excluded + capacity + 1


@njit(cache=True, inline="always")
def split_start(iwork, nb0):
    """Start of the row splits in ``iwork``, whose neighbours start at ``nb0``."""
    return nb0 + iwork[1] + 1


@njit(cache=True, inline="always")
def layout(iwork, n):
    """Start of the exclusion offsets, exclusion partners, row offsets, row order and
    neighbors."""
    ex_off0 = HEADER
    ex0 = ex_off0 + n + 1
    off0 = ex0 + iwork[5]
    order0 = off0 + n + 1
    return ex_off0, ex0, off0, order0, order0 + n


@njit(cache=True, inline="always")
def _excluded(iwork, ex_off0, ex0, i, j):
    for q in range(iwork[ex_off0 + i], iwork[ex_off0 + i + 1]):
        if iwork[ex0 + q] == j:
            return True
    return False


@njit(cache=True, inline="always")
def _keep_two(r2, first, second):
    """The two largest of ``first`` >= ``second`` and ``r2`` (repeats kept)."""
    if r2 > first:
        return r2, first
    if r2 > second:
        return first, r2
    return first, second


@njit(cache=True, inline="always")
def two_largest(x, fwork, skin):
    """The two largest displacements [Å] since the last build (positions at the build in
    ``fwork[:3n]``); once one exceeds the skin, ``(inf, inf)`` (the list is rebuilt anyway)."""
    skin2 = skin * skin
    first = 0.0  # the largest squared displacement, and the second
    second = 0.0
    for i in range(x.shape[0]):
        d0 = x[i, 0] - fwork[3 * i]
        d1 = x[i, 1] - fwork[3 * i + 1]
        d2 = x[i, 2] - fwork[3 * i + 2]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        if r2 > second:  # rare after the first particles: a predictable branch
            if r2 > skin2:
                return np.inf, np.inf
            first, second = _keep_two(r2, first, second)
    return math.sqrt(first), math.sqrt(second)


@njit(cache=True, parallel=True)
def two_largest_threads(x, fwork, skin, n_threads):
    """:func:`two_largest` with the particles in ``n_threads`` blocks on the threads (the
    threaded kernels' displacement pass, once a step)."""
    n = x.shape[0]
    blocks = max(1, min(n_threads, n))
    tops = np.zeros((blocks, 2))
    for t in numba.prange(blocks):
        first = 0.0
        second = 0.0
        for i in range(t * n // blocks, (t + 1) * n // blocks):
            d0 = x[i, 0] - fwork[3 * i]
            d1 = x[i, 1] - fwork[3 * i + 1]
            d2 = x[i, 2] - fwork[3 * i + 2]
            r2 = d0 * d0 + d1 * d1 + d2 * d2
            if r2 > second:
                first, second = _keep_two(r2, first, second)
        tops[t, 0] = first
        tops[t, 1] = second
    first = 0.0
    second = 0.0
    for t in range(blocks):
        first, second = _keep_two(tops[t, 0], first, second)
        first, second = _keep_two(tops[t, 1], first, second)
    if first > skin * skin:
        return np.inf, np.inf
    return math.sqrt(first), math.sqrt(second)


@njit(cache=True)
def needs_rebuild(x, fwork, half_skin):
    """True when the two largest displacements since the last build add up to more than the
    skin (2 ``half_skin``).

    A pair missing from the list was at least cutoff + skin apart at the build, so it can have
    come within the cutoff only if |d_i| + |d_j| > skin, and no pair's sum exceeds the two
    largest displacements' (the rule "any particle farther than half the skin" bounds it by
    twice the largest). Past this bound :func:`ensure` looks for such a pair
    (:func:`misses_a_pair`) before rebuilding. The device path keeps the half-skin rule
    (:mod:`potentials.cuda_kernels`)."""
    first, second = two_largest(x, fwork, 2.0 * half_skin)
    return first + second > 2.0 * half_skin


@njit(cache=True, inline="always")
def _grid_cell(k, nc, length):
    """Cell coordinate k of an axis of nc cells: ``(k on the grid, the shift of its particles'
    images, False past the end of an open axis)``; a periodic axis wraps k around, its
    particles one box length (``length``) away."""
    if 0 <= k < nc:
        return k, 0.0, True
    if length <= 0.0:
        return k, 0.0, False
    return k % nc, (-length if k < 0 else length), True


@njit(cache=True, inline="always")
def _miss_setup(x, box, cutoff, skin, fwork, first):
    """What :func:`misses_a_pair` searches: ``(cand, xw, place, start, members, xs, ds, nc,
    fast)``, the candidates (particles that can be in a missed pair) on a cell grid, and
    ``fast`` the rows (in cell order) of those that can be its faster particle, empty when
    none moved enough (nothing can be missing)."""
    n = x.shape[0]
    r_list = cutoff + skin
    tol = 1e-9 * r_list
    lim = max(0.5 * skin, skin - first) - tol  # the pair's larger displacement exceeds both
    lim2 = lim * lim
    # and its smaller one exceeds skin - first: only such candidates are binned (early in a
    # list's life a few percent of the particles, late nearly all)
    low = skin - first - 3.0 * tol
    low2 = low * low if low > 0.0 else -1.0
    moved2 = np.empty(n)
    m = 0
    mc = 0
    for i in range(n):
        d0 = x[i, 0] - fwork[3 * i]
        d1 = x[i, 1] - fwork[3 * i + 1]
        d2 = x[i, 2] - fwork[3 * i + 2]
        r2 = d0 * d0 + d1 * d1 + d2 * d2
        moved2[i] = r2
        m += 1 if r2 > lim2 else 0
        mc += 1 if r2 > low2 else 0
    if m == 0:  # no fast particle: nothing to search
        mc = 0
    cand = np.empty(mc, np.int64)  # the candidates (the fast particles among them)
    xc = np.empty((mc, 3))
    q = 0
    for i in range(n):
        if q < mc and moved2[i] > low2:
            cand[q] = i
            for d in range(3):
                xc[q, d] = x[i, d]
            q += 1
    # (an int64, not the literal: the signature _bin compiles _grid for, not a second one;
    # the grid spans every particle, so an open axis's cells are the build's)
    lo, width, nc = _grid(x, box, cutoff, np.int64(CELL_DIVISIONS))
    xw, cell, place = _cells_of(xc, box, lo, width, nc)
    start, members = _counting_sort(cell, nc[0] * nc[1] * nc[2])
    xs = np.empty((mc, 3))  # wrapped positions in cell order, their displacements beside them
    ds = np.empty((mc, 3))
    fast = np.empty(m if mc > 0 else 0, np.int64)
    f = 0
    for q in range(mc):
        j = cand[members[q]]
        for d in range(3):
            xs[q, d] = xw[members[q], d]
            ds[q, d] = x[j, d] - fwork[3 * j + d]
        if moved2[j] > lim2:
            fast[f] = q
            f += 1
    return cand, xw, place, start, members, xs, ds, nc, fast


@njit(cache=True, inline="always")
def _at_risk(own, x, box, cutoff, skin, iwork, fwork, cand, xw, place, start, members, xs, ds,
             nc):
    """Whether the fast candidate ``own`` (a row of :func:`_miss_setup`'s arrays) has a
    partner within the cutoff that the list may be missing (see :func:`misses_a_pair`)."""
    n = x.shape[0]
    r_list = cutoff + skin
    tol = 1e-9 * r_list
    ex_off0, ex0, _, _, _ = layout(iwork, n)
    any_excluded = iwork[5] > 0
    near2 = (cutoff + tol) * (cutoff + tol)
    listed2 = (r_list - tol) * (r_list - tol)
    apart2 = (skin - tol) * (skin - tol)
    reach = CELL_DIVISIONS  # cells of at least cutoff / reach: reach cells out cover the cutoff
    s_0 = 0 if nc[0] == 1 else reach
    s_1 = 0 if nc[1] == 1 else reach
    s_2 = 0 if nc[2] == 1 else reach
    # a periodic axis of one cell (the grid: one or >= 5) takes the image
    m0 = box[0] if box[0] > 0.0 and nc[0] == 1 else 0.0
    m1 = box[1] if box[1] > 0.0 and nc[1] == 1 else 0.0
    m2 = box[2] if box[2] > 0.0 and nc[2] == 1 else 0.0
    i = cand[own]
    di0 = x[i, 0] - fwork[3 * i]
    di1 = x[i, 1] - fwork[3 * i + 1]
    di2 = x[i, 2] - fwork[3 * i + 2]
    for a in range(-s_0, s_0 + 1):
        k0, s0, inside = _grid_cell(place[own, 0] + a, nc[0], box[0])
        if not inside:
            continue
        for b in range(-s_1, s_1 + 1):
            k1, s1, inside = _grid_cell(place[own, 1] + b, nc[1], box[1])
            if not inside:
                continue
            row = (k0 * nc[1] + k1) * nc[2]
            g_lo = place[own, 2] - s_2
            g_hi = place[own, 2] + s_2
            # the cells along the last axis are adjacent in cell order: one run of candidates
            # inside the grid, one more on each side past a periodic boundary
            for part in range(3):
                s2 = 0.0
                if part == 0:
                    c_lo, c_hi = max(g_lo, 0), min(g_hi, nc[2] - 1)
                elif part == 1:  # below the first cell: the last ones, one box down
                    if g_lo >= 0 or box[2] <= 0.0:
                        continue
                    c_lo, c_hi, s2 = g_lo + nc[2], nc[2] - 1, -box[2]
                else:  # past the last cell: the first ones, one box up
                    if g_hi < nc[2] or box[2] <= 0.0:
                        continue
                    c_lo, c_hi, s2 = 0, g_hi - nc[2], box[2]
                if c_hi < c_lo:
                    continue
                y0 = xw[own, 0] - s0
                y1 = xw[own, 1] - s1
                y2 = xw[own, 2] - s2
                for q in range(start[row + c_lo], start[row + c_hi + 1]):
                    d0 = minimum_image(y0 - xs[q, 0], m0)
                    d1 = minimum_image(y1 - xs[q, 1], m1)
                    d2 = minimum_image(y2 - xs[q, 2], m2)
                    if d0 * d0 + d1 * d1 + d2 * d2 >= near2:
                        continue
                    # within the cutoff: unlisted only if the two moved apart by a skin
                    r0 = di0 - ds[q, 0]
                    r1 = di1 - ds[q, 1]
                    r2 = di2 - ds[q, 2]
                    if r0 * r0 + r1 * r1 + r2 * r2 <= apart2:
                        continue  # (i itself: 0)
                    j = cand[members[q]]
                    e0 = minimum_image(fwork[3 * i] - fwork[3 * j], box[0])
                    e1 = minimum_image(fwork[3 * i + 1] - fwork[3 * j + 1], box[1])
                    e2 = minimum_image(fwork[3 * i + 2] - fwork[3 * j + 2], box[2])
                    if e0 * e0 + e1 * e1 + e2 * e2 < listed2:
                        continue  # listed at the build
                    if any_excluded and _excluded(iwork, ex_off0, ex0, i, j):
                        continue
                    return True
    return False


@njit(cache=True)
def misses_a_pair(x, box, cutoff, skin, iwork, fwork, first):
    """True when a pair closer than ``cutoff`` (minimum image, not excluded) may be missing
    from the list: one whose separation at the build was not below cutoff + skin (within
    1e-9 relative of it counts as missing). Rectangular boxes; ``first`` is the largest
    displacement since the build.

    Such a pair needs |d_i| + |d_j| > skin, so one of its particles moved more than half the
    skin and more than skin - ``first``, and the other more than skin - ``first``: only the
    first kind's neighbourhoods are searched, for the second kind, on a cell grid of their
    present positions (cells of half the cutoff). In in.lj the displacement
    bound passes the skin about 7 steps after a build while the first pair would go missing
    11-15 steps after it (benchmarks/README.md): this check, run from then on each step, costs
    2-13% of a build."""
    cand, xw, place, start, members, xs, ds, nc, fast = _miss_setup(
        x, box, cutoff, skin, fwork, first)
    for f in range(fast.shape[0]):  # in cell order: their neighbourhoods overlap in cache
        if _at_risk(members[fast[f]], x, box, cutoff, skin, iwork, fwork, cand, xw, place,
                    start, members, xs, ds, nc):
            return True
    return False


@njit(cache=True, parallel=True)
def misses_a_pair_threads(x, box, cutoff, skin, iwork, fwork, first, n_threads):
    """:func:`misses_a_pair` with the fast particles' search on ``n_threads`` threads (the
    threaded kernels'): 1 when a pair may be missing, else 0. The same answer: each block
    of fast particles (in cell order) is searched as the serial check searches it."""
    cand, xw, place, start, members, xs, ds, nc, fast = _miss_setup(
        x, box, cutoff, skin, fwork, first)
    n_fast = fast.shape[0]
    blocks = max(1, min(n_threads, n_fast))
    found = np.zeros(blocks, np.int64)
    for t in numba.prange(blocks):
        for f in range(t * n_fast // blocks, (t + 1) * n_fast // blocks):
            if _at_risk(members[fast[f]], x, box, cutoff, skin, iwork, fwork, cand, xw,
                        place, start, members, xs, ds, nc):
                found[t] = 1
                break
    return 1 if found.sum() > 0 else 0


#: Cells per list radius along each axis: cells of width >= r_list / k, searched over a stencil
#: reaching k cells out (finer cells waste fewer distance checks: the stencil covers about 2.3
#: list spheres at k = 2 instead of 6.4 with cells of width r_list, and fewer at k = 3, but
#: its runs of candidates get shorter). k = CELL_DIVISIONS, or FINE_DIVISIONS where a fine
#: cell would still hold FINE_MIN_PER_CELL particles on average (:func:`cell_divisions`):
#: villin in water (10 Å list, 0.1 atoms/Å³: 4.6 a fine cell) builds in 79-88 ms at k = 3
#: against 105-109 at k = 2, in.lj (2.8 sigma, 0.84: 0.7 a fine cell) in 70 against 56-59.
CELL_DIVISIONS = 2
FINE_DIVISIONS = 3
FINE_MIN_PER_CELL = 2.0


@njit(cache=True, inline="always")
def _axis_range(x, d):
    """(min, max) of column d of x (0, 0 when empty), by a plain loop: numpy's reductions on a
    strided column compile for seconds."""
    if x.shape[0] == 0:
        return 0.0, 0.0
    lo = x[0, d]
    hi = x[0, d]
    for i in range(1, x.shape[0]):
        lo = min(lo, x[i, d])
        hi = max(hi, x[i, d])
    return lo, hi


@njit(cache=True)
def cell_divisions(x, box, r_list):
    """k of the cell grid (module constants above): FINE_DIVISIONS when the particles' mean
    number per fine cell (over the box, or the particles' extent on an open axis) is at least
    FINE_MIN_PER_CELL and every periodic axis has room for 2 FINE_DIVISIONS + 1 fine cells;
    else CELL_DIVISIONS."""
    n = x.shape[0]
    if r_list <= 0.0 or n == 0:
        return CELL_DIVISIONS
    fine = r_list / FINE_DIVISIONS
    volume = 1.0
    for d in range(3):
        if box[d] > 0.0:
            if box[d] < (2 * FINE_DIVISIONS + 1) * fine:
                return CELL_DIVISIONS
            extent = box[d]
        else:
            lo, hi = _axis_range(x, d)
            extent = hi - lo
        volume *= max(extent, fine)  # a flat open axis counts one cell thick
    if n / volume * fine ** 3 >= FINE_MIN_PER_CELL:
        return FINE_DIVISIONS
    return CELL_DIVISIONS


@njit(cache=True)
def _grid(x, box, r_list, divisions):
    """Cell grid for a list radius with ``divisions`` cells per list radius: (lo, width, nc).
    Periodic axes span the box (at least 2 divisions + 1 cells, else 1: fewer would visit a
    cell twice), open axes the particles' extent."""
    n = x.shape[0]
    lo = np.zeros(3)
    width = np.ones(3)
    nc = np.ones(3, np.int64)
    min_cells = 2 * divisions + 1
    # at most a few cells per particle (sparse open systems): counted in floating point, so an
    # open system 1e7 Å wide (1e21 cells at the list radius) cannot overflow int64
    max_cells = 4.0 * n + 125.0
    for d in range(3):
        if box[d] > 0.0:
            extent = box[d]
        else:
            lo[d], hi = _axis_range(x, d)
            extent = hi - lo[d]
        width[d] = extent  # (divided by the cell count below)
        c = min(extent * divisions / r_list, max_cells) if r_list > 0.0 else 1.0
        c = max(math.floor(c), 1.0)
        if box[d] > 0.0 and c < min_cells:
            c = 1.0
        nc[d] = np.int64(c)
    while float(nc[0]) * float(nc[1]) * float(nc[2]) > max_cells:
        for d in range(3):
            if nc[d] > 1:
                nc[d] = max(nc[d] // 2, 1)
                if box[d] > 0.0 and nc[d] < min_cells:
                    nc[d] = 1
    for d in range(3):
        width[d] = width[d] / nc[d] if width[d] > 0.0 else 1.0
    return lo, width, nc


#: _cells_of, _counting_sort and _split_rows are called, not inlined (``inline="always"``
#: inlines at Numba's IR level, where each copy is typed and lowered again): once per build
#: or check the call costs nothing, and on a cold cache the rectangular builder and the miss
#: check compile in 9.4-11.4 s instead of 13.5-15.7 (two processes each; builds unchanged,
#: 37-38 ms in in.lj).
@njit(cache=True)
def _cells_of(x, box, lo, width, nc):
    """(xw, cell, place): each particle's position wrapped into the box (periodic axes, from
    the grid's corner ``lo``), its cell's index and its cell's coordinates on the grid."""
    n = x.shape[0]
    xw = np.empty((n, 3))
    cell = np.empty(n, np.int64)
    place = np.empty((n, 3), np.int64)
    for i in range(n):
        c = 0
        for d in range(3):
            s = x[i, d] - lo[d]
            if box[d] > 0.0:
                s -= box[d] * np.floor(s / box[d])
            xw[i, d] = s
            k = min(max(int(s / width[d]), 0), nc[d] - 1)
            place[i, d] = k
            c = c * nc[d] + k
        cell[i] = c
    return xw, cell, place


@njit(cache=True)
def _counting_sort(cell, ncells):
    """(start, members): the particles by cell, in index order within a cell; cell c holds
    members[start[c]:start[c + 1]]."""
    n = cell.shape[0]
    start = np.zeros(ncells + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(ncells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        members[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return start, members


@njit(cache=True)
def _bin(x, box, r_list):
    """Cell grid, particles counting-sorted by cell (start, members, sorted wrapped positions),
    the forward half stencil as strips and the minimum-image lengths for single-cell periodic
    axes."""
    n = x.shape[0]
    divisions = cell_divisions(x, box, r_list)
    lo, width, nc = _grid(x, box, r_list, divisions)
    ncells = nc[0] * nc[1] * nc[2]
    xw, cell, _ = _cells_of(x, box, lo, width, nc)
    start, members = _counting_sort(cell, ncells)
    xs = np.empty((n, 3))
    for q in range(n):
        i = members[q]
        xs[q, 0] = xw[i, 0]
        xs[q, 1] = xw[i, 1]
        xs[q, 2] = xw[i, 2]
    # the forward half stencil as strips along the last axis, whose cells are adjacent in
    # memory: strip (a, b, g0, g1) is the cells at offsets (a, b, g0..g1). Offsets reach
    # ``divisions`` cells out; a cell whose nearest point is r_list or more away is left out
    # (restricted to 0 on single-cell axes). Strip 0, (0, 0, 0..), starts with the cell itself.
    reach = divisions
    side = 2 * reach + 1
    strips = np.zeros((side * side, 4), np.int64)
    ns = 0
    rl2 = r_list * r_list
    for a in range(-reach, reach + 1):
        for b in range(-reach, reach + 1):
            if (nc[0] == 1 and a != 0) or (nc[1] == 1 and b != 0):
                continue
            g0 = 0 if (b > 0 or (b == 0 and a >= 0)) else 1  # (0, 0, 0) is the cell itself
            g1 = g0 - 1
            for g in range(g0, (0 if nc[2] == 1 else reach) + 1):
                gap2 = 0.0
                for d, o in ((0, a), (1, b), (2, g)):
                    gap = (abs(o) - 1) * width[d] if o != 0 else 0.0
                    gap2 += gap * gap
                if gap2 < rl2:
                    g1 = g
            if g1 < g0:
                continue
            strips[ns, 0] = a
            strips[ns, 1] = b
            strips[ns, 2] = g0
            strips[ns, 3] = g1
            ns += 1
    own = -1
    for t in range(ns):
        if strips[t, 0] == 0 and strips[t, 1] == 0:
            own = t
    if own > 0:  # the strip holding the cell itself goes first
        for d in range(4):
            strips[0, d], strips[own, d] = strips[own, d], strips[0, d]
    # a periodic axis with a single cell needs the minimum image; others use cell shifts
    mi = np.zeros(3)
    for d in range(3):
        if box[d] > 0.0 and nc[d] == 1:
            mi[d] = box[d]
    return nc, start, members, xs, strips[:ns], mi


@njit(cache=True, inline="always")
def _search(c0, c1, nc, box, start, members, xs, strips, mi, rl2, iwork, any_excluded,
            dest, dest0, cap, row_off, order0):
    """Pairs of the rows of cells c0..c1 (each cell with itself, later members only, and its
    forward neighbours). Row p's first slot goes to ``row_off[p]`` and its partners to
    ``dest[dest0 + count]`` while count < cap (``dest[dest0 + cap]`` is a spill slot that
    receives rejected candidates and overflow); the particle of row p to
    ``iwork[order0 + p]``. Returns the number of pairs found (which may exceed cap).

    A strip of cells adjacent along the last axis is one range of ``members``, split in two
    where it crosses a periodic boundary: a particle's candidates come in a few long runs
    rather than one short loop per cell (whose exits the branch predictor misses)."""
    ex_off0, ex0, _, _, _ = layout(iwork, members.size)
    # exclusions without a branch per candidate: before row p, its particle's excluded
    # partners are stamped with p at their places in cell order, and a candidate q is kept
    # only if stamp[q] != p (villin's build: the stamps cost 4-11 ms where a test on each kept
    # candidate, behind a branch on "in range" that the predictor loses, took 9-16)
    stamp = np.full(members.size if any_excluded else 0, -1, np.int64)
    place = np.empty(members.size if any_excluded else 0, np.int64)
    if any_excluded:
        for q in range(members.size):
            place[members[q]] = q
    ns = strips.shape[0]
    m0, m1, m2 = mi[0], mi[1], mi[2]
    use_mi = m0 > 0.0 or m1 > 0.0 or m2 > 0.0
    count = 0
    lo = np.zeros(2 * ns, np.int64)
    hi = np.zeros(2 * ns, np.int64)
    shift = np.zeros((2 * ns, 3))
    cc = np.empty(3, np.int64)
    n2 = nc[2]
    for c in range(c0, c1):
        cc[2] = c % n2
        cc[1] = (c // n2) % nc[1]
        cc[0] = c // (nc[1] * n2)
        # the cell's runs of candidates: per strip, the part before and after the boundary
        m = 0
        for t in range(ns):
            inside = True
            base = 0
            s0 = 0.0
            s1 = 0.0
            for d in range(2):
                k = cc[d] + strips[t, d]
                sh = 0.0
                if k < 0 or k >= nc[d]:
                    if box[d] <= 0.0:
                        inside = False
                        break
                    sh = -box[d] if k < 0 else box[d]
                    k %= nc[d]
                base = base * nc[d] + k
                if d == 0:
                    s0 = sh
                else:
                    s1 = sh
            if not inside:
                continue
            base *= n2
            k_lo = cc[2] + strips[t, 2]
            k_hi = cc[2] + strips[t, 3]
            if k_lo < n2:  # the cells before the boundary
                lo[m] = start[base + k_lo]
                hi[m] = start[base + min(k_hi, n2 - 1) + 1]
                shift[m, 0] = s0
                shift[m, 1] = s1
                shift[m, 2] = 0.0
                m += 1
            if k_hi >= n2 and box[2] > 0.0:  # and past it, one box over
                lo[m] = start[base + max(k_lo, n2) - n2]
                hi[m] = start[base + k_hi - n2 + 1]
                shift[m, 0] = s0
                shift[m, 1] = s1
                shift[m, 2] = box[2]
                m += 1
        for p in range(start[c], start[c + 1]):
            row_off[p] = min(count, cap)
            iwork[order0 + p] = members[p]
            if any_excluded:
                i = members[p]
                for e in range(iwork[ex_off0 + i], iwork[ex_off0 + i + 1]):
                    stamp[place[iwork[ex0 + e]]] = p
            for u in range(m):
                x0 = xs[p, 0] - shift[u, 0]
                x1 = xs[p, 1] - shift[u, 1]
                x2 = xs[p, 2] - shift[u, 2]
                q0 = p + 1 if u == 0 else lo[u]  # run 0 starts with the cell itself
                for q in range(q0, hi[u]):
                    d0 = x0 - xs[q, 0]
                    d1 = x1 - xs[q, 1]
                    d2 = x2 - xs[q, 2]
                    if use_mi:
                        d0 = minimum_image(d0, m0)
                        d1 = minimum_image(d1, m1)
                        d2 = minimum_image(d2, m2)
                    # branch-free compaction: every candidate is written at the next free
                    # slot (or the spill slot past cap) and kept by counting it. Whether a
                    # candidate is in range is a coin toss the branch predictor loses; without
                    # exclusions nothing else is tested (in.lj's liquid: see the README)
                    keep = d0 * d0 + d1 * d1 + d2 * d2 < rl2
                    if any_excluded:  # the same for every candidate: unswitched
                        keep = keep & (stamp[q] != p)
                    dest[dest0 + min(count, cap)] = members[q]
                    count += 1 if keep else 0
    return count


@njit(cache=True)
def _split_rows(x, near_lim, iwork, off0, order0, nb0, r_start, r_stop):
    """Order the partners of rows r_start..r_stop near first, then those that may cross a
    periodic boundary (each part in search order), and record where the second part starts.

    A partner is near when each component of its raw separation from the row's particle is
    below ``near_lim`` (:func:`_near_limits`: half the box less twice the skin). Until the
    next build no two particles move more than twice the skin together (:func:`_due`), so the raw
    separation stays under half the box: it is its own minimum image, and a rectangular walk
    takes it without rounding (about 15% of an LJ pair evaluation, benchmarks/README.md). A
    pass of its own after the search, with a branch (rare and in runs, so predicted): folded
    into the search (a second position array in cache beside the wrapped one) or written
    branch-free it cost more (in.lj's build 60-64 ms against 53-56 with this pass, 47-49
    without a split)."""
    l0, l1, l2 = near_lim[0], near_lim[1], near_lim[2]
    split0 = split_start(iwork, nb0)
    longest = 0
    for r in range(r_start, r_stop):
        longest = max(longest, iwork[off0 + r + 1] - iwork[off0 + r])
    far = np.empty(longest, np.int64)
    for r in range(r_start, r_stop):
        i = iwork[order0 + r]
        xi, yi, zi = x[i, 0], x[i, 1], x[i, 2]
        k = iwork[off0 + r]
        m = 0
        for q in range(iwork[off0 + r], iwork[off0 + r + 1]):
            j = iwork[nb0 + q]
            if abs(xi - x[j, 0]) < l0 and abs(yi - x[j, 1]) < l1 and abs(zi - x[j, 2]) < l2:
                iwork[nb0 + k] = j  # k <= q: in place
                k += 1
            else:  # rare, and in runs (the search's strips): predictable
                far[m] = j
                m += 1
        iwork[split0 + r] = k
        for t in range(m):
            iwork[nb0 + k + t] = far[t]


@njit(cache=True, inline="always")
def _finish(x, iwork, fwork, off0, count, split):
    """Record a build of ``count`` pairs; False (overflow status set) if it did not fit.
    Without ``split`` (a constant: the triclinic search) every partner is marked as needing
    the image."""
    n = x.shape[0]
    cap = iwork[1]
    iwork[off0 + n] = min(count, cap)
    nb0 = layout(iwork, n)[4]
    iwork[nb0 + min(count, cap)] = 0  # the search's scratch slot: no stale value
    iwork[4] = count
    if count > cap:
        iwork[3] = 0
        iwork[0] = STATUS_OVERFLOW
        return False
    if not split:
        split0 = split_start(iwork, nb0)
        for r in range(n):
            iwork[split0 + r] = iwork[off0 + r]
    for i in range(n):
        for d in range(3):
            fwork[3 * i + d] = x[i, d]
    iwork[2] += 1
    iwork[3] = 1
    return True


def triclinic_widths(box):
    """The distances between opposite faces [Å] of the triclinic box (6,) (kernel
    convention): a cell list needs cells at least the list radius wide across them. A slab's
    open axis (c_z = 0) has no faces: infinity there."""
    ax, by, cz, bx, cx, cy = box[0], box[1], box[2], box[3], box[4], box[5]
    if cz <= 0.0:  # a = (ax, 0, 0), b = (bx, by, 0): the lines of a and b in the plane
        return ax * by / math.sqrt(bx * bx + by * by), by, math.inf
    volume = ax * by * cz
    # |b x c| and |c x a| for a = (ax, 0, 0), b = (bx, by, 0), c = (cx, cy, cz)
    bc = math.sqrt((by * cz) ** 2 + (bx * cz) ** 2 + (bx * cy - by * cx) ** 2)
    ca = ax * math.sqrt(cz * cz + cy * cy)
    return volume / bc, volume / ca, cz


_triclinic_widths = njit(cache=True)(triclinic_widths)


@njit(cache=True)
def _build_triclinic(x, box, r_list, iwork, fwork, skin):
    """The list in a triclinic box: cells in fractional coordinates at least r_list wide
    across their faces (a periodic axis with fewer than 3 such cells has one; a slab's open c
    axis is cut over the particles' extent along z, not wrapped), each row's particle paired
    with the later members (in cell order) of its own and its 26 neighbouring cells (each
    distinct cell once), separations by :func:`potentials.kernel.image`."""
    n = x.shape[0]
    _, _, off0, order0, nb0 = layout(iwork, n)
    ex_off0, ex0, _, _, _ = layout(iwork, n)
    any_excluded = iwork[5] > 0
    cap = iwork[1]
    ax, by, cz, bx, cx, cy = box[0], box[1], box[2], box[3], box[4], box[5]
    widths = _triclinic_widths(box)
    nc = np.ones(3, np.int64)
    max_cells = 4.0 * n + 125.0
    for d in range(3):
        c = max(math.floor(min(widths[d] / r_list, max_cells)), 1.0) if r_list > 0.0 else 1.0
        nc[d] = np.int64(c) if c >= 3.0 else 1
    open_c = cz <= 0.0  # a slab's open axis: cells over the particles' extent along z
    z_lo, z_span = 0.0, 1.0
    if open_c:
        z_lo, z_hi = np.inf, -np.inf
        for i in range(n):
            z_lo = min(z_lo, x[i, 2])
            z_hi = max(z_hi, x[i, 2])
        z_span = max(z_hi - z_lo, 0.0) * (1.0 + 1e-12) + 1e-300  # every z below z_lo + span
        c = max(math.floor(min(z_span / r_list, max_cells)), 1.0) if r_list > 0.0 else 1.0
        nc[2] = np.int64(c) if c >= 3.0 else 1
    while float(nc[0]) * float(nc[1]) * float(nc[2]) > max_cells:
        for d in range(3):
            nc[d] = nc[d] // 2 if nc[d] // 2 >= 3 else 1
    ncells = nc[0] * nc[1] * nc[2]
    cell = np.empty(n, np.int64)
    for i in range(n):
        # (open c: the fraction of the extent, in [0, 1); c_x = c_y = 0 leave s1, s0 as they are)
        s2 = (x[i, 2] - z_lo) / z_span if open_c else x[i, 2] / cz
        s1 = (x[i, 1] - s2 * cy) / by
        s0 = (x[i, 0] - s1 * bx - s2 * cx) / ax
        c = 0
        for d, s in ((0, s0), (1, s1), (2, s2)):
            k = int(math.floor((s - math.floor(s)) * nc[d]))
            c = c * nc[d] + min(max(k, 0), nc[d] - 1)
        cell[i] = c
    start, members = _counting_sort(cell, ncells)
    rl2 = r_list * r_list
    near = np.empty(27, np.int64)
    cc = np.empty(3, np.int64)
    count = 0
    for c in range(ncells):
        cc[2] = c % nc[2]
        cc[1] = (c // nc[2]) % nc[1]
        cc[0] = c // (nc[1] * nc[2])
        m = 0
        for a in range(-1, 2):
            for b in range(-1, 2):
                for g in range(-1, 2):
                    if (nc[0] == 1 and a != 0) or (nc[1] == 1 and b != 0) or \
                            (nc[2] == 1 and g != 0):
                        continue
                    if open_c and not 0 <= cc[2] + g < nc[2]:  # no image along an open c
                        continue
                    k = (((cc[0] + a) % nc[0]) * nc[1] + (cc[1] + b) % nc[1]) * nc[2] + \
                        (cc[2] + g) % nc[2]
                    near[m] = k
                    m += 1
        for p in range(start[c], start[c + 1]):
            i = members[p]
            iwork[off0 + p] = min(count, cap)
            iwork[order0 + p] = i
            for t in range(m):
                k = near[t]
                for q in range(max(start[k], p + 1), start[k + 1]):
                    j = members[q]
                    d0, d1, d2 = image(x[i, 0] - x[j, 0], x[i, 1] - x[j, 1],
                                       x[i, 2] - x[j, 2], box)
                    keep = d0 * d0 + d1 * d1 + d2 * d2 < rl2
                    if any_excluded and keep:
                        keep = not _excluded(iwork, ex_off0, ex0, i, j)
                    iwork[nb0 + min(count, cap)] = j
                    count += 1 if keep else 0
    return _finish(x, iwork, fwork, off0, count, False)


@njit(cache=True)
def build_verlet_list(x, box, r_list, iwork, fwork, skin):
    """Rebuild the half list of pairs closer than ``r_list`` (minimum image); False on overflow.
    ``skin`` bounds how far a pair's separation moves before the next build (the rebuild
    rule: no particle moves half of it): it decides which partners are near.

    Particles are counting-sorted by cell; each cell is paired with itself (later members
    only) and with the forward half of its stencil, so every pair is examined once. A
    triclinic box has its own, simpler search (:func:`_build_triclinic`)."""
    if box.shape[0] == 6:
        return _build_triclinic(x, box, r_list, iwork, fwork, skin)
    return _build_rectangular(x, box, r_list, iwork, fwork, skin)


@njit(cache=True, inline="always")
def _near_limits(box, skin):
    """Per axis, the largest separation component of a near partner: half the box less twice
    the skin (periodic), unbounded (open). A list is kept only while the two largest
    displacements add up to at most twice the skin (:func:`_due`), so no listed pair's
    separation moves more than that before the next build."""
    lim = np.empty(3)
    for d in range(3):
        lim[d] = 0.5 * box[d] - 2.0 * skin if box[d] > 0.0 else np.inf
    return lim


@njit(cache=True)
def _build_rectangular(x, box, r_list, iwork, fwork, skin):
    """:func:`build_verlet_list` in a rectangular box."""
    n = x.shape[0]
    _, _, off0, order0, nb0 = layout(iwork, n)
    nc, start, members, xs, strips, mi = _bin(x, box, r_list)
    ncells = nc[0] * nc[1] * nc[2]
    count = _search(0, ncells, nc, box, start, members, xs, strips, mi, r_list * r_list,
                    iwork, iwork[5] > 0, iwork, nb0, iwork[1], iwork[off0:off0 + n], order0)
    if count <= iwork[1]:
        iwork[off0 + n] = count
        _split_rows(x, _near_limits(box, skin), iwork, off0, order0, nb0, np.int64(0), n)
    return _finish(x, iwork, fwork, off0, count, True)


@njit(cache=True, parallel=True)
def build_verlet_list_threads(x, box, r_list, iwork, fwork, skin, n_threads):
    """:func:`build_verlet_list` with the pair search on ``n_threads`` threads.

    Each thread searches a block of cells (blocks of equal particle counts) into a private
    buffer; the buffers are then copied in block order, so the list is identical to the serial
    build's. A thread that overflows its buffer makes the whole build run serially."""
    if box.shape[0] == 6:
        return _build_triclinic(x, box, r_list, iwork, fwork, skin)
    n = x.shape[0]
    _, _, off0, order0, nb0 = layout(iwork, n)
    cap = iwork[1]
    nc, start, members, xs, strips, mi = _bin(x, box, r_list)
    ncells = nc[0] * nc[1] * nc[2]
    n_threads = max(1, min(n_threads, ncells))
    bounds = np.zeros(n_threads + 1, np.int64)
    c = 0
    for t in range(1, n_threads):
        while c < ncells and start[c] < t * n // n_threads:
            c += 1
        bounds[t] = c
    bounds[n_threads] = ncells
    cap_t = cap // n_threads + cap // (2 * n_threads) + 1024
    buffers = np.empty((n_threads, cap_t + 1), np.int64)  # + the spill slot
    counts = np.zeros(n_threads, np.int64)
    row_off = np.empty(n, np.int64)
    any_excluded = iwork[5] > 0
    rl2 = r_list * r_list
    for t in numba.prange(n_threads):
        counts[t] = _search(bounds[t], bounds[t + 1], nc, box, start, members, xs, strips, mi,
                            rl2, iwork, any_excluded, buffers[t], 0, cap_t, row_off, order0)
    if (counts > cap_t).any():
        return build_verlet_list(x, box, r_list, iwork, fwork, skin)
    total = counts.sum()
    bases = np.zeros(n_threads, np.int64)  # where each block's pairs go
    for t in range(1, n_threads):
        bases[t] = bases[t - 1] + counts[t - 1]
    for t in numba.prange(n_threads):  # each block copied by its thread
        base = bases[t]
        for p in range(start[bounds[t]], start[bounds[t + 1]]):
            iwork[off0 + p] = min(row_off[p] + base, cap)
        m = min(counts[t], max(cap - base, 0))
        iwork[nb0 + base:nb0 + base + m] = buffers[t, :m]
    if total <= cap:
        iwork[off0 + n] = total
        near_lim = _near_limits(box, skin)
        for t in numba.prange(n_threads):
            _split_rows(x, near_lim, iwork, off0, order0, nb0, start[bounds[t]],
                        start[bounds[t + 1]])
    return _finish(x, iwork, fwork, off0, total, True)


def exclusion_arrays(n, pairs):
    """Symmetric CSR ``(offsets, partners)`` of excluded local pairs (m, 2), sorted per atom."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    both = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), np.int64)
    both = np.unique(both, axis=0)
    offsets = np.zeros(n + 1, np.int64)
    np.add.at(offsets, both[:, 0] + 1, 1)
    return np.cumsum(offsets), np.ascontiguousarray(both[:, 1])


def fresh(n, capacity, exclusions=None, builds=0):
    """An empty (invalid) list workspace of the given capacity and exclusions (from
    :func:`exclusion_arrays`)."""
    ex_off, ex = exclusions if exclusions is not None else (np.zeros(n + 1, np.int64),
                                                             np.zeros(0, np.int64))
    iwork = np.zeros(list_size(n, capacity, len(ex)), np.int64)
    iwork[1] = capacity
    iwork[2] = builds
    iwork[5] = len(ex)
    iwork[HEADER:HEADER + n + 1] = ex_off
    iwork[HEADER + n + 1:HEADER + n + 1 + len(ex)] = ex
    return iwork


#: The list builders as the kernels call them: by symbol (:mod:`potentials.linkage`), so that no
#: kernel carries a copy of their code (the rectangular, triclinic and threaded builders: about
#: 12 s of compilation on a cold cache, once per kernel before), each exported (compiled or
#: loaded) when the first kernel calling it is: a rectangular run never compiles the triclinic
#: search, a serial run never the threaded one.
BUILD_SIGNATURE = types.boolean(types.float64[:, ::1], types.float64[::1], types.float64,
                                types.int64[::1], types.float64[::1], types.float64)
BUILD_THREADS_SIGNATURE = types.boolean(*BUILD_SIGNATURE.args, types.int64)
MISS_SIGNATURE = types.boolean(types.float64[:, ::1], types.float64[::1], types.float64,
                               types.float64, types.int64[::1], types.float64[::1],
                               types.float64)
MISS_THREADS_SIGNATURE = types.int64(*MISS_SIGNATURE.args, types.int64)
_exported = set()


def _provide(name, function, signature):
    if name not in _exported:
        linkage.export(function, signature, f"avimd_build_{name}")
        _exported.add(name)


def provide_rectangular_builder():
    _provide("rectangular", _build_rectangular, BUILD_SIGNATURE)


def provide_triclinic_builder():
    _provide("triclinic", _build_triclinic, BUILD_SIGNATURE)


def provide_threaded_builder():
    _provide("threads", build_verlet_list_threads, BUILD_THREADS_SIGNATURE)


_build_rect = linkage.extern("avimd_build_rectangular", BUILD_SIGNATURE,
                             provide_rectangular_builder)
_build_tri = linkage.extern("avimd_build_triclinic", BUILD_SIGNATURE, provide_triclinic_builder)
_build_threads = linkage.extern("avimd_build_threads", BUILD_THREADS_SIGNATURE,
                                provide_threaded_builder)


#: The miss check's slot (:func:`potentials.linkage.deferred`): the kernels load without it
#: and, until :func:`arm_miss_check`, rebuild where they would have asked it (True: "may miss").
MISS_SLOT = "avimd_slot_misses"
_misses = linkage.deferred(MISS_SLOT, MISS_SIGNATURE, True)


def arm_miss_check():
    """Compile (or load) :func:`misses_a_pair` and let the kernels call it: what a
    simulation does before its event loop first runs (on a cold cache about 5 s, which
    avimd.compile_ahead can spend in its second process instead)."""
    linkage.arm(misses_a_pair, MISS_SIGNATURE, MISS_SLOT)


#: The threaded kernels' miss check (:func:`misses_a_pair_threads`): until
#: :func:`arm_miss_check_threads` they ask the serial one (-1: "not armed").
MISS_THREADS_SLOT = "avimd_slot_misses_threads"
_misses_threads = linkage.deferred(MISS_THREADS_SLOT, MISS_THREADS_SIGNATURE, -1)


def arm_miss_check_threads():
    """Compile (or load) :func:`misses_a_pair_threads` for the threaded list kernels: what a
    simulation with one does before its loop first runs."""
    linkage.arm(misses_a_pair_threads, MISS_THREADS_SIGNATURE, MISS_THREADS_SLOT)


@njit(cache=True, inline="always")
def _by_bound(x, fwork, skin, triclinic):
    """What the displacement bound alone says of a valid list: ``(answer, first)``, answer 0
    (keep it: the two largest displacements add up to no more than the skin), 1 (rebuild: a
    triclinic box, or more than twice the skin, the bound under which a near partner's raw
    separation stays its minimum image, :func:`_near_limits`) or -1 (the miss check
    decides); ``first`` the largest displacement."""
    first, second = two_largest(x, fwork, skin)
    return _verdict(first, second, skin, triclinic)


@njit(cache=True, inline="always")
def _verdict(first, second, skin, triclinic):
    """:func:`_by_bound`'s answer from the two largest displacements."""
    if first + second <= skin:
        return 0, first
    if triclinic or first + second > 2.0 * skin:
        return 1, first
    return -1, first


@njit(cache=True, inline="always")
def _due(x, box, cutoff, skin, iwork, fwork, triclinic):
    """Whether a valid list must be rebuilt: the two largest displacements add up to more
    than the skin (:func:`needs_rebuild`) and, in a rectangular box, :func:`misses_a_pair`
    finds a pair at risk or they add up to more than twice the skin (:func:`_by_bound`)."""
    answer, first = _by_bound(x, fwork, skin, triclinic)
    if answer >= 0:
        return answer == 1
    return _misses(x, box, float(cutoff), float(skin), iwork, fwork, first)


@njit(cache=True, inline="always")
def _due_threads(x, box, cutoff, skin, iwork, fwork, n_threads):
    """:func:`_due` with the miss check on ``n_threads`` threads (the serial one while
    that slot is unarmed)."""
    first, second = two_largest_threads(x, fwork, skin, n_threads)
    answer, first = _verdict(first, second, skin, box.shape[0] == 6)
    if answer >= 0:
        return answer == 1
    found = _misses_threads(x, box, float(cutoff), float(skin), iwork, fwork, first,
                            n_threads)
    if found < 0:  # unarmed
        return _misses(x, box, float(cutoff), float(skin), iwork, fwork, first)
    return found > 0


@njit(cache=True, inline="always")
def ensure(x, box, cutoff, skin, iwork, fwork, triclinic):
    """Rebuild the list when it is invalid or :func:`_due` says so; False
    (with STATUS_OVERFLOW set) when it did not fit. ``triclinic``: the box is (6,); a literal
    True or False at a kernel's call site (through inlined helpers) leaves the other builder
    out of the kernel, a runtime value keeps both."""
    if iwork[3] == 0 or _due(x, box, cutoff, skin, iwork, fwork, triclinic):
        if triclinic:
            ok = _build_tri(x, box, float(cutoff + skin), iwork, fwork, float(skin))
        else:
            ok = _build_rect(x, box, float(cutoff + skin), iwork, fwork, float(skin))
        if not ok:
            iwork[0] = STATUS_OVERFLOW
            return False
    return True


@njit(cache=True, inline="always")
def ensure_threads(x, box, cutoff, skin, iwork, fwork, n_threads):
    """:func:`ensure`, building the list on ``n_threads`` threads (the threaded kernels')."""
    if iwork[3] == 0 or _due_threads(x, box, cutoff, skin, iwork, fwork, n_threads):
        if not _build_threads(x, box, float(cutoff + skin), iwork, fwork, float(skin),
                              n_threads):
            iwork[0] = STATUS_OVERFLOW
            return False
    return True


def allocate(x, box, r_list, exclusions=None, slack=1.25):
    """Size a neighbor workspace for positions ``x``: returns ``(iwork, fwork)``."""
    n = len(x)
    probe = fresh(n, 0, exclusions)
    fwork = np.zeros(3 * n)
    box = np.ascontiguousarray(box, dtype=np.float64)
    build = _build_triclinic if box.shape[0] == 6 else _build_rectangular  # not both compiled
    build(np.ascontiguousarray(x, dtype=np.float64), box, float(r_list), probe, fwork,
          float(r_list))
    return fresh(n, int(probe[4] * slack) + 16, exclusions), fwork


def count_pairs(x, box, r_list):
    """How many pairs of positions ``x`` lie closer than ``r_list`` [Å] (minimum image in
    ``box``): the size of their half list, without keeping it."""
    n = len(x)
    probe = fresh(n, 0)
    box = np.ascontiguousarray(box, dtype=np.float64)
    build = _build_triclinic if box.shape[0] == 6 else _build_rectangular
    build(np.ascontiguousarray(x, dtype=np.float64), box, float(r_list), probe,
          np.zeros(3 * n), float(r_list))
    return int(probe[4])


def rows_of(iwork):
    """How many particles (list rows) the list workspace ``iwork`` is laid out for, from its
    length and header (:func:`list_size`)."""
    return (len(iwork) - list_size(0, int(iwork[1]), int(iwork[5]))) // 4


def exclusions_of(iwork, n):
    """The exclusion CSR stored in ``iwork``."""
    e = int(iwork[5])
    return (iwork[HEADER:HEADER + n + 1].copy(), iwork[HEADER + n + 1:HEADER + n + 1 + e].copy())


def neighbor_pairs(iwork, n):
    """The (m, 2) pairs (i, j) of the current list, for inspection and tests."""
    _, _, off0, order0, nb0 = layout(iwork, n)
    off = iwork[off0:off0 + n + 1]
    rows = np.repeat(iwork[order0:order0 + n], np.diff(off))
    return np.column_stack([rows, iwork[nb0:nb0 + off[-1]]])


def grow(iwork, slack=1.25):
    """A larger, invalid workspace after an overflow (keeps exclusions and the build count)."""
    n = rows_of(iwork)
    return fresh(n, int(iwork[4] * slack) + 16, exclusions_of(iwork, n), builds=iwork[2])


def check_list(iwork, n, reference):
    """Why the list workspace ``iwork`` over ``n`` particles cannot be trusted, or None.

    ``reference`` is a fresh workspace of the same potential (:func:`allocate`): the exclusions
    must be its own; the list, if marked valid, must hold row offsets that rise from 0 to its
    count, a row order that is a permutation of 0..n-1 and neighbours in 0..n-1. Used on
    workspaces loaded from a checkpoint before the loop reads them unchecked."""
    iwork = np.asarray(iwork)
    if iwork.ndim != 1 or len(iwork) < list_size(n, 0):
        return f"the list workspace has {len(iwork)} entries, too few for {n} particles"
    e = int(iwork[5])
    if e != int(reference[5]) or not np.array_equal(iwork[HEADER:HEADER + n + 1 + e],
                                                    reference[HEADER:HEADER + n + 1 + e]):
        return "its exclusions differ from the potential's"
    capacity = len(iwork) - list_size(n, 0, e)
    if int(iwork[1]) != capacity or iwork[0] != 0 or int(iwork[2]) < 0:
        return "its header is inconsistent (capacity, status or build count)"
    if iwork[3] == 0:
        return None  # marked invalid: rebuilt at the next event
    count = int(iwork[4])
    _, _, off0, order0, nb0 = layout(iwork, n)
    off = iwork[off0:off0 + n + 1]
    if not 0 <= count <= capacity or off[0] != 0 or off[-1] != count or (np.diff(off) < 0).any():
        return "its row offsets are inconsistent"
    if not np.array_equal(np.sort(iwork[order0:order0 + n]), np.arange(n)):
        return "its row order is not a permutation of the particles"
    nb = iwork[nb0:nb0 + count]
    if count and (nb.min() < 0 or nb.max() >= n):
        return "it lists a neighbour index out of range"
    split = iwork[split_start(iwork, nb0):][:n]
    if (split < off[:-1]).any() or (split > off[1:]).any():
        return "its row splits lie outside their rows"
    return None


class ListWorkspace:
    """The workspace methods of a potential whose ``iwork`` is one neighbour list (mixed into
    :class:`potentials.base.Potential` subclasses): growing it after an overflow, checking a
    loaded one against a fresh one, counting its builds."""

    def grow(self, iwork, fwork):
        return grow(iwork), fwork

    def check_workspace(self, iwork, fwork, fresh_iwork, fresh_fwork):
        if len(fwork) != len(fresh_fwork) or not np.isfinite(fwork).all():
            return "its float workspace does not fit this potential's"
        return check_list(iwork, rows_of(fresh_iwork), fresh_iwork)

    def neighbor_builds(self, iwork):
        """How many times the list in ``iwork`` has been built."""
        return int(iwork[2])

    def params_in_box(self, params, box):
        """The kernel's float parameter rows ``params`` (:meth:`arrays`'s) for the same
        particles in another box ``box`` [Å] of the same kind, their list to be built again
        there (:class:`potentials.calculator.PotentialCalculator` after a cell filter's or a
        barostat's step): ``params`` itself, where no row depends on the box."""
        return params
