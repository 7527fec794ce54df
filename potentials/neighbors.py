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
    then             list CSR offsets (n + 1): the neighbors j > i of i are nb[off[i]:off[i+1]]
    then             neighbor indices (capacity), local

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
    return HEADER + 2 * (n + 1) + n_excluded + capacity


@njit(cache=True, inline="always")
def layout(iwork, n):
    """Start of the exclusion offsets, exclusion partners, list offsets and neighbors."""
    ex_off0 = HEADER
    ex0 = ex_off0 + n + 1
    off0 = ex0 + iwork[5]
    return ex_off0, ex0, off0, off0 + n + 1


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
def build_verlet_list(x, box, r_list, iwork, fwork):
    """Rebuild the half list of pairs closer than ``r_list`` (minimum image); False on overflow."""
    n = x.shape[0]
    cap = iwork[1]
    ex_off0, ex0, off0, nb0 = layout(iwork, n)
    any_excluded = iwork[5] > 0
    # cell grid: periodic axes span the box, open axes the particles' extent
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
            c = 1  # fewer than 3 periodic cells would visit one cell twice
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
    ncells = nc[0] * nc[1] * nc[2]
    head = np.full(ncells, -1, np.int64)
    nxt = np.empty(n, np.int64)
    cell = np.empty((n, 3), np.int64)
    for i in range(n):
        for d in range(3):
            s = x[i, d] - lo[d]
            if box[d] > 0.0:
                s -= box[d] * np.floor(s / box[d])
            c = int(s / width[d])
            if c >= nc[d]:
                c = nc[d] - 1
            elif c < 0:
                c = 0
            cell[i, d] = c
        c = (cell[i, 0] * nc[1] + cell[i, 1]) * nc[2] + cell[i, 2]
        nxt[i] = head[c]
        head[c] = i
    rl2 = r_list * r_list
    count = 0
    for i in range(n):
        iwork[off0 + i] = count
        for a in range(-1, 2):
            ca = cell[i, 0] + a
            if nc[0] == 1:
                if a != 0:
                    continue
            elif box[0] > 0.0:
                ca %= nc[0]
            elif ca < 0 or ca >= nc[0]:
                continue
            for b in range(-1, 2):
                cb = cell[i, 1] + b
                if nc[1] == 1:
                    if b != 0:
                        continue
                elif box[1] > 0.0:
                    cb %= nc[1]
                elif cb < 0 or cb >= nc[1]:
                    continue
                for g in range(-1, 2):
                    cg = cell[i, 2] + g
                    if nc[2] == 1:
                        if g != 0:
                            continue
                    elif box[2] > 0.0:
                        cg %= nc[2]
                    elif cg < 0 or cg >= nc[2]:
                        continue
                    j = head[(ca * nc[1] + cb) * nc[2] + cg]
                    while j >= 0:
                        if j > i:
                            d0 = minimum_image(x[i, 0] - x[j, 0], box[0])
                            d1 = minimum_image(x[i, 1] - x[j, 1], box[1])
                            d2 = minimum_image(x[i, 2] - x[j, 2], box[2])
                            if d0 * d0 + d1 * d1 + d2 * d2 < rl2 and not (
                                    any_excluded and _excluded(iwork, ex_off0, ex0, i, j)):
                                if count < cap:
                                    iwork[nb0 + count] = j
                                count += 1
                        j = nxt[j]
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


def neighbor_lists(iwork, n):
    """``(offsets, neighbors)`` of the current list (copies), for inspection and tests."""
    _, _, off0, nb0 = layout(iwork, n)
    off = iwork[off0:off0 + n + 1].copy()
    return off, iwork[nb0:nb0 + off[-1]].copy()


def grow(iwork, n, slack=1.25):
    """A larger, invalid workspace after an overflow (keeps exclusions and the build count)."""
    return fresh(n, int(iwork[4] * slack) + 16, exclusions_of(iwork, n), builds=iwork[2])
