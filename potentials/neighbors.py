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

``fwork[:3n]`` holds the positions at the last build. The list is rebuilt when any particle has
moved by more than half the skin since then (so no pair can cross the cutoff unseen). Excluded
pairs (bonded neighbours) never enter the list; without exclusions the check is skipped.
"""

import numpy as np
from numba import njit

from .kernel import STATUS_OVERFLOW, minimum_image

HEADER = 6


def list_size(n, capacity, n_excluded=0):
    """Length of the iwork array holding a list of ``capacity`` pairs over ``n`` particles."""
    return HEADER + 2 * (n + 1) + n + n_excluded + capacity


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


@njit(cache=True)
def needs_rebuild(x, fwork, half_skin):
    """True if any particle moved more than ``half_skin`` since the last build."""
    lim2 = half_skin * half_skin
    for i in range(x.shape[0]):
        d0 = x[i, 0] - fwork[3 * i]
        d1 = x[i, 1] - fwork[3 * i + 1]
        d2 = x[i, 2] - fwork[3 * i + 2]
        if d0 * d0 + d1 * d1 + d2 * d2 > lim2:
            return True
    return False


@njit(cache=True)
def _grid(x, box, r_list):
    """Cell grid for a list radius: (lo, width, nc). Periodic axes span the box (at least 3
    cells, else 1: fewer would visit a cell twice), open axes the particles' extent."""
    n = x.shape[0]
    lo = np.zeros(3)
    width = np.ones(3)
    nc = np.ones(3, np.int64)
    for d in range(3):
        if box[d] > 0.0:
            extent = box[d]
        else:
            lo[d] = x[:, d].min() if n else 0.0
            extent = (x[:, d].max() - lo[d]) if n else 0.0
        c = int(extent / r_list) if r_list > 0.0 else 1
        if box[d] > 0.0 and c < 3:
            c = 1
        nc[d] = max(c, 1)
    # keep the grid no larger than a few cells per particle (sparse open systems)
    while nc[0] * nc[1] * nc[2] > 4 * n + 27:
        for d in range(3):
            if nc[d] > 1:
                nc[d] = max(nc[d] // 2, 1)
                if box[d] > 0.0 and nc[d] < 3:
                    nc[d] = 1
    for d in range(3):
        extent = box[d] if box[d] > 0.0 else ((x[:, d].max() - lo[d]) if n else 0.0)
        width[d] = extent / nc[d] if extent > 0.0 else 1.0
    return lo, width, nc


@njit(cache=True)
def build_verlet_list(x, box, r_list, iwork, fwork):
    """Rebuild the half list of pairs closer than ``r_list`` (minimum image); False on overflow.

    Particles are counting-sorted by cell; each cell is paired with itself (later members
    only) and with its 13 forward neighbours, so every pair is examined once."""
    n = x.shape[0]
    cap = iwork[1]
    ex_off0, ex0, off0, order0, nb0 = layout(iwork, n)
    any_excluded = iwork[5] > 0
    lo, width, nc = _grid(x, box, r_list)
    ncells = nc[0] * nc[1] * nc[2]
    # wrapped coordinates, cell of each particle, then a counting sort by cell
    xw = np.empty((n, 3))
    cell = np.empty(n, np.int64)
    for i in range(n):
        c = 0
        for d in range(3):
            s = x[i, d] - lo[d]
            if box[d] > 0.0:
                s -= box[d] * np.floor(s / box[d])
            xw[i, d] = s
            k = min(max(int(s / width[d]), 0), nc[d] - 1)
            c = c * nc[d] + k
        cell[i] = c
    start = np.zeros(ncells + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(ncells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(n, np.int64)
    xs = np.empty((n, 3))
    for i in range(n):
        q = fill[cell[i]]
        members[q] = i
        xs[q, 0] = xw[i, 0]
        xs[q, 1] = xw[i, 1]
        xs[q, 2] = xw[i, 2]
        fill[cell[i]] += 1
    # forward half stencil (offsets restricted to 0 on single-cell axes)
    stencil = np.zeros((13, 3), np.int64)
    ns = 0
    for a in range(-1, 2):
        for b in range(-1, 2):
            for g in range(-1, 2):
                if (g > 0 or (g == 0 and b > 0) or (g == 0 and b == 0 and a > 0)) and not (
                        (nc[0] == 1 and a != 0) or (nc[1] == 1 and b != 0)
                        or (nc[2] == 1 and g != 0)):
                    stencil[ns, 0] = a
                    stencil[ns, 1] = b
                    stencil[ns, 2] = g
                    ns += 1
    # a periodic axis with a single cell needs the minimum image; others use cell shifts
    mi = np.zeros(3)
    for d in range(3):
        if box[d] > 0.0 and nc[d] == 1:
            mi[d] = box[d]
    m0, m1, m2 = mi[0], mi[1], mi[2]
    use_mi = m0 > 0.0 or m1 > 0.0 or m2 > 0.0
    rl2 = r_list * r_list
    count = 0
    shift = np.zeros((ns + 1, 3))
    neigh = np.zeros(ns + 1, np.int64)
    cc = np.empty(3, np.int64)
    for c in range(ncells):
        cc[2] = c % nc[2]
        cc[1] = (c // nc[2]) % nc[1]
        cc[0] = c // (nc[1] * nc[2])
        # the cell itself, then its forward neighbours with their periodic shifts
        m = 0
        for s_ in range(-1, ns):
            c2 = c
            shift[m, 0] = shift[m, 1] = shift[m, 2] = 0.0
            if s_ >= 0:
                c2 = 0
                inside = True
                for d in range(3):
                    k = cc[d] + stencil[s_, d]
                    if k < 0 or k >= nc[d]:
                        if box[d] <= 0.0:
                            inside = False
                            break
                        shift[m, d] = -box[d] if k < 0 else box[d]
                        k %= nc[d]
                    c2 = c2 * nc[d] + k
                if not inside:
                    continue
            neigh[m] = c2
            m += 1
        for p in range(start[c], start[c + 1]):
            iwork[off0 + p] = min(count, cap)
            iwork[order0 + p] = members[p]
            for u in range(m):
                c2 = neigh[u]
                x0 = xs[p, 0] - shift[u, 0]
                x1 = xs[p, 1] - shift[u, 1]
                x2 = xs[p, 2] - shift[u, 2]
                q0 = p + 1 if u == 0 else start[c2]
                for q in range(q0, start[c2 + 1]):
                    d0 = x0 - xs[q, 0]
                    d1 = x1 - xs[q, 1]
                    d2 = x2 - xs[q, 2]
                    if use_mi:
                        d0 = minimum_image(d0, m0)
                        d1 = minimum_image(d1, m1)
                        d2 = minimum_image(d2, m2)
                    if d0 * d0 + d1 * d1 + d2 * d2 < rl2:
                        j = members[q]
                        if any_excluded and _excluded(iwork, ex_off0, ex0, members[p], j):
                            continue
                        if count < cap:
                            iwork[nb0 + count] = j
                        count += 1
    iwork[off0 + n] = min(count, cap)
    iwork[4] = count
    if count > cap:
        iwork[3] = 0
        iwork[0] = STATUS_OVERFLOW
        return False
    for i in range(n):
        for d in range(3):
            fwork[3 * i + d] = x[i, d]
    iwork[2] += 1
    iwork[3] = 1
    return True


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


@njit(cache=True, inline="always")
def ensure(x, box, cutoff, skin, iwork, fwork):
    """Rebuild the list when it is invalid or a particle moved more than half the skin;
    False (with STATUS_OVERFLOW set) when it did not fit."""
    if iwork[3] == 0 or needs_rebuild(x, fwork, 0.5 * skin):
        if not build_verlet_list(x, box, cutoff + skin, iwork, fwork):
            iwork[0] = STATUS_OVERFLOW
            return False
    return True


def allocate(x, box, r_list, exclusions=None, slack=1.25):
    """Size a neighbor workspace for positions ``x``: returns ``(iwork, fwork)``."""
    n = len(x)
    probe = fresh(n, 0, exclusions)
    fwork = np.zeros(3 * n)
    build_verlet_list(np.ascontiguousarray(x, dtype=np.float64), box, float(r_list), probe, fwork)
    return fresh(n, int(probe[4] * slack) + 16, exclusions), fwork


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


def grow(iwork, n, slack=1.25):
    """A larger, invalid workspace after an overflow (keeps exclusions and the build count)."""
    return fresh(n, int(iwork[4] * slack) + 16, exclusions_of(iwork, n), builds=iwork[2])
