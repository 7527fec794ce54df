"""Virtual sites: massless interaction sites placed from their parent atoms (TIP4P's and OPC's
M site, OpenMM's ``TwoParticleAverageSite`` and ``ThreeParticleAverageSite``; TIP5P's lone
pairs, ``OutOfPlaneSite``).

A site s sits at x_s = x_a + w_b d_b + w_c d_c + w_x d_b x d_c, with d_b, d_c the minimum
images of x_b - x_a and x_c - x_a; without the cross term (w_x = 0) that is w_a x_a + w_b x_b
+ w_c x_c, w_a = 1 - w_b - w_c, for a molecule whole in the box. A potential V(x, x_s(x))
acting on sites is a potential of the real atoms alone; its force on a site is folded onto
the parents by the chain rule of that map (F_p += w_p F_s for an average site), and the site
itself never moves by itself (avimd keeps it at rest with no degree of freedom and puts it
where its parents say whenever the state is reported). The map commutes with translations
and rotations: linear and angular momentum stay conserved for an invariant potential, and
the asynchronous integrator is unchanged, each subsystem's event seeing its own sites placed
from its own drifted atoms.

:class:`VirtualSites` wraps any potential whose particles include sites: its kernel places
the sites into the positions it is handed (the loop's scratch copy), calls the wrapped
kernel through its function pointer and folds the forces; a potential evaluated in Python
(``EwaldSum``) is wrapped the same way in numpy.
"""

import numpy as np
from numba import njit

from .base import CALCULATOR_NAMES, Potential, to_local
from .errors import InputError
from .function_table import FunctionTable, _kernel_from_words
from .kernel import KERNEL_SIGNATURE, KERNEL_TYPE, image

#: the wrapper's integer row: sites, the wrapped kernel's idx shape and params shape, its
#: three entry words, then 4 integers per site (site, a, b, c; c = -1 for two parents) and the
#: wrapped idx flattened; its float row: 4 weights per site (w_a, w_b, w_c, w_x), then the
#: wrapped params flattened
HEADER = 8


@njit(cache=True, inline="always")
def _arms(x, box, a, b, c):
    """d(x_b - x_a) and d(x_c - x_a) (zero without a third parent), minimum images."""
    bx, by, bz = image(x[b, 0] - x[a, 0], x[b, 1] - x[a, 1], x[b, 2] - x[a, 2], box)
    cx, cy, cz = 0.0, 0.0, 0.0
    if c >= 0:
        cx, cy, cz = image(x[c, 0] - x[a, 0], x[c, 1] - x[a, 1], x[c, 2] - x[a, 2], box)
    return bx, by, bz, cx, cy, cz


@njit(cache=True, inline="always")
def place_sites(x, box, table, weights, n_sites):
    """Put each site of ``table`` (rows site, a, b, c; local) at x_a + w_b d_b + w_c d_c +
    w_x d_b x d_c in ``x`` (weights rows w_a, w_b, w_c, w_x; d_b, d_c the minimum images of
    x_b - x_a and x_c - x_a)."""
    for s in range(n_sites):
        site, a, b, c = table[4 * s], table[4 * s + 1], table[4 * s + 2], table[4 * s + 3]
        wb, wc, wx = weights[4 * s + 1], weights[4 * s + 2], weights[4 * s + 3]
        bx, by, bz, cx, cy, cz = _arms(x, box, a, b, c)
        x[site, 0] = x[a, 0] + wb * bx + wc * cx + wx * (by * cz - bz * cy)
        x[site, 1] = x[a, 1] + wb * by + wc * cy + wx * (bz * cx - bx * cz)
        x[site, 2] = x[a, 2] + wb * bz + wc * cz + wx * (bx * cy - by * cx)


@njit(cache=True, inline="always")
def fold_forces(x, box, forces, table, weights, n_sites):
    """Move each site's force F onto its parents by the chain rule of its placement, F_b = w_b
    F + w_x d_c x F, F_c = w_c F + w_x F x d_b, F_a = F - F_b - F_c, and clear it."""
    for s in range(n_sites):
        site, a, b, c = table[4 * s], table[4 * s + 1], table[4 * s + 2], table[4 * s + 3]
        wb, wc, wx = weights[4 * s + 1], weights[4 * s + 2], weights[4 * s + 3]
        fx, fy, fz = forces[site, 0], forces[site, 1], forces[site, 2]
        bx, by, bz, cx, cy, cz = _arms(x, box, a, b, c)
        gx = wb * fx + wx * (cy * fz - cz * fy)
        gy = wb * fy + wx * (cz * fx - cx * fz)
        gz = wb * fz + wx * (cx * fy - cy * fx)
        hx = wc * fx + wx * (fy * bz - fz * by)
        hy = wc * fy + wx * (fz * bx - fx * bz)
        hz = wc * fz + wx * (fx * by - fy * bx)
        forces[b, 0] += gx
        forces[b, 1] += gy
        forces[b, 2] += gz
        if c >= 0:
            forces[c, 0] += hx
            forces[c, 1] += hy
            forces[c, 2] += hz
        else:
            hx, hy, hz = 0.0, 0.0, 0.0
        forces[a, 0] += fx - gx - hx
        forces[a, 1] += fy - gy - hy
        forces[a, 2] += fz - gz - hz
        forces[site, 0] = 0.0
        forces[site, 1] = 0.0
        forces[site, 2] = 0.0


@njit(cache=True, error_model="numpy")
def virtual_sites_kernel(x, box, idx, params, iwork, fwork, forces):
    """The wrapped kernel with the sites placed from their parents in ``x`` first and their
    forces folded onto the parents after (layout: :data:`HEADER`); its workspaces are the
    wrapped kernel's own."""
    h = idx[0]
    n_sites, ir, ic, pr, pc = h[0], h[1], h[2], h[3], h[4]
    inner = _kernel_from_words(h[5], h[6], h[7])
    table = h[HEADER:HEADER + 4 * n_sites]
    w = params[0]
    weights = w[:4 * n_sites]
    place_sites(x, box, table, weights, n_sites)
    start = HEADER + 4 * n_sites
    inner_idx = h[start:start + ir * ic].reshape((ir, ic))
    inner_params = w[4 * n_sites:4 * n_sites + pr * pc].reshape((pr, pc))
    energy = inner(x, box, inner_idx, inner_params, iwork, fwork, forces)
    fold_forces(x, box, forces, table, weights, n_sites)
    return energy


def site_table(sites, parents, weights, cross=None):
    """Validated ``(sites (s,), parents (s, 3), weights (s, 4))``: global indices, the third
    parent -1 for a two-parent site, weights w_a, w_b, w_c summing to 1 (w_c = 0 without a
    third) and the cross weight w_x [1/Å] of an out-of-plane site (``cross``, default 0; it
    needs three parents)."""
    s = np.asarray(sites, dtype=np.int64).ravel()
    p = np.asarray(parents, dtype=np.int64).reshape(-1, 3)
    w3 = np.asarray(weights, dtype=np.float64).reshape(-1, 3)
    wx = np.zeros(len(s)) if cross is None else np.asarray(cross, dtype=np.float64).ravel()
    if not (len(s) == len(p) == len(w3) == len(wx)) or len(s) == 0:
        raise InputError(f"VirtualSites: {len(s)} sites, {len(p)} parent rows, {len(w3)} "
                         f"weight rows and {len(wx)} cross weights (one each, at least one "
                         "site)")
    if np.unique(s).size != s.size:
        raise InputError("VirtualSites: a site is listed twice")
    for i in range(len(s)):
        if (p[i, :2] < 0).any() or p[i, 2] < -1 or s[i] < 0:
            raise InputError(f"VirtualSites: site {int(s[i])} has a negative index "
                             f"{p[i].tolist()}")
        real = p[i][p[i] >= 0]
        if np.isin(real, s).any() or np.unique(real).size != real.size or s[i] in real:
            raise InputError(f"VirtualSites: site {int(s[i])}'s parents {p[i].tolist()} must be "
                             "distinct real atoms (not sites)")
        if not np.isfinite(w3[i]).all() or abs(w3[i].sum() - 1.0) > 1e-12 or \
                (p[i, 2] < 0 and w3[i, 2] != 0.0):
            raise InputError(f"VirtualSites: site {int(s[i])}'s weights {w3[i].tolist()} must be "
                             "finite and sum to 1 (the third 0 with two parents): only then "
                             "does the site move with its molecule")
        if not np.isfinite(wx[i]) or (p[i, 2] < 0 and wx[i] != 0.0):
            raise InputError(f"VirtualSites: site {int(s[i])}'s cross weight {wx[i]} must be "
                             "finite, and 0 with two parents")
    return s, p, np.column_stack([w3, wx])


#: names the wrapper never answers with the wrapped potential's: its own state, and what
#: would evaluate or lay out the wrapped potential without the sites placed
_NOT_DELEGATED = frozenset({"potential", "sites", "parents", "weights", "_tables",
                            "energy_forces", "python_virial", "params_in_box"})


class VirtualSites(Potential):
    """``potential`` acting on particles some of which are virtual sites, each placed from its
    parents at x_s = sum_p w_p x_p (minimum images from the first parent), with an
    out-of-plane term w_x d_b x d_c where given, its force folded onto them
    (:mod:`potentials.virtual_sites`).

    Parameters
    ----------
    potential : Potential
        The wrapped potential (a compiled kernel, or ``EwaldSum``'s Python evaluation); its
        particles include the sites.
    sites : (s,) array_like of int
        The sites' global indices.
    parents : (s, 3) array_like of int
        Each site's parents (global indices; the third -1 for a two-parent site).
    weights : (s, 3) array_like of float
        Each site's weights w_a, w_b, w_c, summing to 1.
    cross : (s,) array_like of float, optional
        Out-of-plane weights w_x [1/Å] (OpenMM's ``OutOfPlaneSite``: the site at x_a + w_b
        d_b + w_c d_c + w_x d_b x d_c, TIP5P's lone pairs); default 0.
    """

    def __init__(self, potential, sites, parents, weights, cross=None):
        if isinstance(potential, dict):  # as parameters() gives it (checkpoints)
            potential = _rebuilt(potential)
        if not isinstance(potential, Potential) or potential.action != "kick" or \
                isinstance(potential, VirtualSites):
            raise InputError(f"VirtualSites: wraps a potential, got {type(potential).__name__}")
        self.potential = potential
        self.sites, self.parents, self.weights = site_table(sites, parents, weights, cross)
        self.kernel = None if potential.kernel is None else virtual_sites_kernel
        self.translation_invariant = potential.translation_invariant
        self.rotation_invariant = potential.rotation_invariant
        self.frame_independent = potential.frame_independent
        self._tables = {}  # the wrapped kernels' entry points (this process's), kept alive

    virial_kind = None
    no_virial_reason = ("its virtual sites are placed from their molecules' atoms, which a "
                        "strain of the box does not move as it moves them")

    def _local(self, particles):
        """The sites among ``particles`` as local rows (site, a, b, c) and their weights."""
        particles = np.asarray(particles, dtype=np.int64)
        inside = np.isin(self.sites, particles)
        sites, parents = self.sites[inside], self.parents[inside]
        table = np.full((len(sites), 4), -1, np.int64)
        if len(sites):
            table[:, 0] = to_local(sites, particles)
            table[:, 1:3] = to_local(parents[:, :2], particles)
            three = parents[:, 2] >= 0
            table[three, 3] = to_local(parents[three, 2], particles)
        return table, self.weights[inside]

    def default_particles(self, n_atoms):
        own = np.asarray(self.potential.default_particles(n_atoms), dtype=np.int64)
        inside = np.isin(self.sites, own)
        parents = self.parents[inside].ravel()
        return np.union1d(own, parents[parents >= 0])

    def validate(self, particles, n_atoms, box, where):
        bad = np.flatnonzero((self.sites >= n_atoms) | (self.parents.max(axis=1) >= n_atoms))
        if bad.size:
            raise InputError(f"{where}: VirtualSites: site {int(self.sites[bad[0]])} or its "
                             f"parents are out of range for {n_atoms} atoms")
        inside = np.isin(self.sites, particles)
        for s, p in zip(self.sites[inside], self.parents[inside]):
            missing = np.setdiff1d(p[p >= 0], particles)
            if missing.size:
                raise InputError(f"{where}: VirtualSites: site {int(s)}'s parent "
                                 f"{int(missing[0])} is not among the subsystem's particles")
        self.potential.validate(particles, n_atoms, box, where)

    def kernel_for(self, box):
        return self.kernel

    def arrays(self, particles, positions, box):
        table, weights = self._local(particles)
        idx, params, iwork, fwork = self.potential.kernel_arrays(particles, positions, box)
        inner = self.potential.kernel_for(box)
        tables = self.__dict__.setdefault("_tables", {})
        entry = tables.get(id(inner))
        if entry is None:
            if getattr(inner, "_can_compile", False):
                inner.compile(KERNEL_SIGNATURE.args)
            entry = tables[id(inner)] = FunctionTable([inner], KERNEL_TYPE)
        head = [len(table), *idx.shape, *params.shape, *entry.rows[0]]
        row_i = np.concatenate([np.array(head, np.int64), table.ravel(), idx.ravel()])
        row_f = np.concatenate([weights.ravel(), params.ravel()])
        return row_i.reshape(1, -1), row_f.reshape(1, -1), iwork, fwork

    # the workspaces are the wrapped potential's own
    def grow(self, iwork, fwork):
        return self.potential.grow(iwork, fwork)

    def workspace_key(self):
        key = self.potential.workspace_key()
        return None if key is None else ("virtual sites", key)

    def check_workspace(self, iwork, fwork, fresh_iwork, fresh_fwork):
        return self.potential.check_workspace(iwork, fwork, fresh_iwork, fresh_fwork)

    def __getattr__(self, name):
        # what the wrapped potential answers for itself (neighbour-list counts, charges...);
        # ASE's calculator names are this potential's own calculator's
        if name in CALCULATOR_NAMES:
            return super().__getattr__(name)
        if name in _NOT_DELEGATED or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.potential, name)

    def __getstate__(self):
        state = super().__getstate__()
        state.pop("_tables", None)  # entry points of this process only
        return state

    # a potential evaluated in Python (EwaldSum): the same placing and folding in numpy
    def _placed(self, positions, particles, box):
        table, weights = self._local(particles)
        x = np.array(positions, dtype=np.float64)
        place_sites(x, np.ascontiguousarray(box, dtype=np.float64), table.ravel(),
                    weights.ravel(), len(table))
        return x, table, weights

    def python_energy_forces(self, positions, particles, sim):
        x, table, weights = self._placed(positions, particles, sim.box)
        energy, forces = self.potential.python_energy_forces(x, particles, sim)
        forces = np.array(forces, dtype=np.float64)
        fold_forces(x, np.ascontiguousarray(sim.box, dtype=np.float64), forces, table.ravel(),
                    weights.ravel(), len(table))
        return energy, forces

    def evaluate(self, positions, box, particles=None):
        x = np.ascontiguousarray(positions, dtype=np.float64)
        p = self.default_particles(len(x)) if particles is None else \
            np.ascontiguousarray(particles, dtype=np.int64)
        if self.kernel is not None:
            return super().evaluate(x, box, p)
        xl, table, weights = self._placed(x[p], p, box)
        placed = x.copy()
        placed[p] = xl
        energy, forces = self.potential.evaluate(placed, box, p)
        fl = np.ascontiguousarray(forces[p])
        fold_forces(xl, np.ascontiguousarray(box, dtype=np.float64), fl, table.ravel(),
                    weights.ravel(), len(table))
        forces = np.zeros_like(x)
        forces[p] = fl
        return energy, forces

    def parameters(self):
        inner = {k: (np.asarray(v).tolist() if np.ndim(v) else np.asarray(v).item())
                 for k, v in self.potential.parameters().items()}
        return {"potential": {"class": type(self.potential).__name__, "parameters": inner},
                "sites": self.sites, "parents": self.parents, "weights": self.weights[:, :3],
                "cross": self.weights[:, 3]}


def _rebuilt(spec):
    """The wrapped potential from ``parameters()``' data ({"class", "parameters"})."""
    from .registry import rebuildable

    cls = rebuildable(spec.get("class", "")) if isinstance(spec.get("class"), str) else None
    if cls is None or not isinstance(spec.get("parameters"), dict):
        raise InputError(f"VirtualSites: cannot rebuild the wrapped potential from "
                         f"{str(spec)[:80]!r}")
    return cls(**spec["parameters"])


def merged_sites(subsystems, n_atoms):
    """``(sites, table, weights)`` of every :class:`VirtualSites` among the ``subsystems``'
    potentials, merged: global rows (site, a, b, c) and weight rows; a site defined twice
    differently is refused by name."""
    rows = {}
    for sub in subsystems:
        pot = getattr(sub, "potential", None)
        if not isinstance(pot, VirtualSites):
            continue
        for s, p, w in zip(pot.sites, pot.parents, pot.weights):
            old = rows.setdefault(int(s), (p, w))
            if not (np.array_equal(old[0], p) and np.array_equal(old[1], w)):
                raise InputError(f"virtual site {int(s)} is placed from {old[0].tolist()} "
                                 f"with weights {old[1].tolist()} in one subsystem and from "
                                 f"{p.tolist()} with {w.tolist()} in another")
    sites = np.array(sorted(rows), np.int64)
    bad = sites[sites >= n_atoms]
    if bad.size:
        raise InputError(f"virtual site {int(bad[0])} is out of range for {n_atoms} atoms")
    table = np.zeros((len(sites), 4), np.int64)
    weights = np.zeros((len(sites), 4))
    for i, s in enumerate(sites):
        table[i, 0] = s
        table[i, 1:] = rows[int(s)][0]
        weights[i] = rows[int(s)][1]
    return sites, table, weights


def place_all(x, box, merged):
    """Put every site of ``merged`` (:func:`merged_sites`) into the global positions ``x``
    (in place) from its parents there."""
    sites, table, weights = merged
    if len(sites):
        place_sites(x, np.ascontiguousarray(box, dtype=np.float64), table.ravel(),
                    weights.ravel(), len(sites))
    return x
