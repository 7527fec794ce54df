"""Pair potentials over all particle pairs of a subsystem, truncated at a cutoff.

Energies are shifted to zero at the cutoff and forces truncated there (LAMMPS ``lj/cut`` with
``pair_modify shift yes``). Distances use the minimum image on periodic axes. Pairs come from a
Verlet list (cell-list build, skin, displacement-triggered rebuild: :mod:`potentials.neighbors`).
"""

import copy
import math

import numba
import numpy as np
from numba import njit

from . import neighbors
from .base import Potential, flag, index_array, number, to_local
from .errors import InputError
from .kernel import FASTMATH, taper
from .pair_loop import pair_rows, pair_rows_triclinic, pair_rows_virial, same_row

#: Columns of a pair potential's integer row (its ``idx``, one row): how many thread blocks
#: (1 unless ``threads``), and which share of how many (0 of 1 unless :meth:`shares`).
I_THREADS, I_SHARE, I_SHARES = 0, 1, 2


@njit(cache=True, inline="always")
def lj_pair_energy(r2, eps, sig):
    """Lennard-Jones energy (unshifted) and -dV/dr / r at squared distance r2."""
    sr2 = sig * sig / r2
    sr6 = sr2 * sr2 * sr2
    return 4.0 * eps * (sr6 * sr6 - sr6), 24.0 * eps * (2.0 * sr6 * sr6 - sr6) / r2


@njit(cache=True, inline="always")
def morse_pair_energy(r2, d, alpha, r0):
    """Morse energy (unshifted) and -dV/dr / r at squared distance r2."""
    r = math.sqrt(r2)
    ex = math.exp(-alpha * (r - r0))
    return d * (ex * ex - 2.0 * ex), 2.0 * alpha * d * (ex * ex - ex) / r


# The pair functions of potentials.pair_loop.pair_rows. Their constants c (pair_consts): cutoff
# squared, the energy at the cutoff, the three parameters of the params row, the cutoff. Every
# listed pair is evaluated and the ones beyond the cutoff masked to zero (a select, not a
# branch): in a liquid about 30% of list pairs lie in the skin, at random, and the mispredicted
# branch cost more than the wasted arithmetic (benchmarks/README.md, "What made the difference").

@njit(cache=True, inline="always")
def _masked(c, r2, e, fr):
    """The pair's shifted energy and fr inside the cutoff, zeros beyond it, as a product with
    0 or 1: written as a select (``e if inside else 0.0``) LLVM compiled a branch, which a
    liquid's random distances mispredict (in.lj's pair call 14.7-16.0 -> 9.0-9.8 ms; a perfect
    lattice, predictable, went 9 -> 12 ms)."""
    inside = 1.0 * (r2 < c[0])
    return (e - c[1]) * inside, fr * inside


@njit(cache=True, inline="always")
def _lj_pair(c, params, j, r2):
    e, fr = lj_pair_energy(r2, c[2], c[3])
    return _masked(c, r2, e, fr)


@njit(cache=True, inline="always")
def _lj_mdf_pair(c, params, j, r2):
    """LJ tapered from r_m = c[4] to the cutoff; inside r_m the taper is exactly 1 without a
    branch on r_m, whose outcome is random in a liquid."""
    e, fr = lj_pair_energy(r2, c[2], c[3])
    f, dfdr_over_r = taper(math.sqrt(r2), c[4], 1.0 / (c[5] - c[4]))
    return _masked(c, r2, e * f, fr * f - e * dfdr_over_r)


@njit(cache=True, inline="always")
def _morse_pair(c, params, j, r2):
    e, fr = morse_pair_energy(r2, c[2], c[3], c[4])
    return _masked(c, r2, e, fr)


@njit(cache=True, inline="always")
def pair_consts(p):
    """The pair functions' constants from a params row [cutoff, skin, p1, p2, p3, shift]."""
    return (p[0] * p[0], p[5], p[2], p[3], p[4], p[0])


@njit(cache=True, inline="always")
def _share_rows(settings, iwork, off0, n):
    """The list rows of share ``settings[I_SHARE]`` of ``settings[I_SHARES]`` (all rows for one
    share): blocks of about equal pair counts, so shares get equal work."""
    count = settings[I_SHARES]
    if count <= 1:
        return 0, n
    s = settings[I_SHARE]
    off = iwork[off0:off0 + n + 1]
    total = off[n]
    lo = _first_at_least(off, s * total // count) if s > 0 else 0
    hi = _first_at_least(off, (s + 1) * total // count) if s + 1 < count else n
    return min(lo, n), min(hi, n)


@njit(cache=True, inline="always")
def _first_at_least(a, value):
    """The first index i of the non-decreasing ``a`` with a[i] >= value (a.size if none):
    ``np.searchsorted(a, value)``, by bisection written out (numpy's compiles for a second)."""
    lo, hi = 0, a.size
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, inline="always")
def _pair_energy_forces(pair, x, box, idx, params, iwork, fwork, forces, w, with_virial,
                        triclinic, walker):
    p = params[0]
    n = x.shape[0]
    if not neighbors.ensure(x, box, p[0], p[1], iwork, fwork, triclinic):
        return 0.0
    _, _, off0, order0, nb0 = neighbors.layout(iwork, n)
    r0, r1 = _share_rows(idx[0], iwork, off0, n)
    return walker(same_row, pair, pair_consts(p), x, box, params, iwork, off0, order0, nb0, r0,
                  r1, forces, w, with_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_kernel(x, box, idx, params, iwork, fwork, forces):
    """Lennard-Jones kernel; params row: [cutoff, skin, epsilon, sigma, unused, shift]; idx
    row: [thread blocks, share, shares]. (Each kernel names its box kind twice: the flag for
    its list's builder, the walk for its pairs. A flag for the kind, even a literal one,
    reaches the inlined helpers as a plain bool, so a walk chosen by it typed and lowered both
    walks into the kernel: in.lj's kernel compiled in 5.2-5.9 s against 2.5-3.3 with one.)"""
    return _pair_energy_forces(_lj_pair, x, box, idx, params, iwork, fwork, forces, forces,
                               False, False, pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_mdf_kernel(x, box, idx, params, iwork, fwork, forces):
    """Tapered LJ kernel; params row: [cutoff, skin, epsilon, sigma, switch, 0]; idx as
    :func:`lj_kernel`'s."""
    return _pair_energy_forces(_lj_mdf_pair, x, box, idx, params, iwork, fwork, forces, forces,
                               False, False, pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def morse_kernel(x, box, idx, params, iwork, fwork, forces):
    """Morse kernel; params row: [cutoff, skin, D, alpha, r0, shift]; idx as
    :func:`lj_kernel`'s."""
    return _pair_energy_forces(_morse_pair, x, box, idx, params, iwork, fwork, forces, forces,
                               False, False, pair_rows_virial)


# The triclinic twins (potentials.registry.triclinic_kernel), compiled on first use.

@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`lj_kernel` in a triclinic box (either variant of threads: this one is serial)."""
    return _pair_energy_forces(_lj_pair, x, box, idx, params, iwork, fwork, forces, forces,
                               False, True, pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_mdf_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`lj_mdf_kernel` in a triclinic box."""
    return _pair_energy_forces(_lj_mdf_pair, x, box, idx, params, iwork, fwork, forces, forces,
                               False, True, pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def morse_kernel_triclinic(x, box, idx, params, iwork, fwork, forces):
    """:func:`morse_kernel` in a triclinic box."""
    return _pair_energy_forces(_morse_pair, x, box, idx, params, iwork, fwork, forces, forces,
                               False, True, pair_rows_triclinic)


# The virials (potentials.virial): the kernels' walk, also summing fr d d^T into w, one per
# kind of box as the kernels (they run at reports, not per event). Compiled on first use (no
# signature), so a run that never asks for the stress never compiles them, and a rectangular
# box's never compiles the triclinic walk and list builder (``Spec.triclinic_virials``).

@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_kernel` (either variant of threads), adding its virial into ``w``."""
    return _pair_energy_forces(_lj_pair, x, box, idx, params, iwork, fwork, forces, w, True,
                               False, pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_virial_triclinic(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_virial` in a triclinic box."""
    return _pair_energy_forces(_lj_pair, x, box, idx, params, iwork, fwork, forces, w, True,
                               True, pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_mdf_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_mdf_kernel`, adding its virial into ``w``."""
    return _pair_energy_forces(_lj_mdf_pair, x, box, idx, params, iwork, fwork, forces, w, True,
                               False, pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lj_mdf_virial_triclinic(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`lj_mdf_virial` in a triclinic box."""
    return _pair_energy_forces(_lj_mdf_pair, x, box, idx, params, iwork, fwork, forces, w, True,
                               True, pair_rows_triclinic)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def morse_virial(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`morse_kernel`, adding its virial into ``w``."""
    return _pair_energy_forces(_morse_pair, x, box, idx, params, iwork, fwork, forces, w, True,
                               False, pair_rows_virial)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def morse_virial_triclinic(x, box, idx, params, iwork, fwork, forces, w):
    """:func:`morse_virial` in a triclinic box."""
    return _pair_energy_forces(_morse_pair, x, box, idx, params, iwork, fwork, forces, w, True,
                               True, pair_rows_triclinic)


class PairPotential(neighbors.ListWorkspace, Potential):
    """Common part of the cutoff pair potentials (cutoff, skin, neighbor workspace)."""

    threaded_kernel = None

    #: whether :meth:`shares` may split this potential's pairs (False where a kernel has terms
    #: besides the list, which every share would repeat)
    can_share = True

    def __init__(self, cutoff, skin, exclusions=None, threads=False, share=None):
        name = type(self).__name__
        self.share = _share(share, name)
        self._list_key = None
        self.threads = flag(threads, "threads", name)
        if self.threads:
            if self.threaded_kernel is None:
                raise InputError(f"{name}: no threaded kernel")
            self.kernel = self.threaded_kernel
        self.cutoff = number(cutoff, "cutoff", name, positive=True)
        self.skin = number(skin, "skin", name, minimum=0.0, unit="Å")
        ex = np.zeros((0, 2), np.int64) if exclusions is None else exclusions
        self.exclusions = index_array(ex, "exclusions", name, 2)

    def _row(self):
        """[cutoff, skin, p1, p2, p3, energy at the cutoff]."""
        raise NotImplementedError

    def params_row(self):
        """The kernel's float parameters, [cutoff, skin, p1, p2, p3, energy at the cutoff]."""
        return np.asarray(self._row(), dtype=np.float64)

    def settings_row(self):
        """The kernel's integer settings (its ``idx``, one row): [thread blocks, share,
        shares]."""
        row = np.zeros(3, np.int64)
        row[I_THREADS] = numba.get_num_threads() if self.threads else 1
        row[I_SHARE], row[I_SHARES] = self.share if self.share is not None else (0, 1)
        return row

    def shares(self, n):
        """``n`` copies of this potential that split its pairs between ``n`` subsystems over
        one neighbour list, built once per rebuild and read by all of them.

        Share s computes the s-th of ``n`` blocks of list rows (blocks of equal pair counts);
        together they hold every pair once, so their sum is this potential (to round-off: the
        forces are summed in another order). Give each share its own subsystem, all on the same
        particles with the same step (checked): a pair can change block when the list is
        rebuilt, so the shares are one potential split for bookkeeping or load, not an MTS
        split (for that, split by distance).

        Examples
        --------
        >>> from avimd import Subsystem
        >>> from potentials import LennardJones
        >>> a, b = LennardJones(1.0, 1.0, cutoff=2.5).shares(2)
        >>> subsystems = [Subsystem(a, 0.005, name="lj_a"), Subsystem(b, 0.005, name="lj_b")]
        """
        name = type(self).__name__
        if not self.can_share:
            raise InputError(f"{name} cannot be split into shares (its kernel has terms "
                             "besides the pair list)")
        if self.share is not None:
            raise InputError(f"{name}: this potential is already share {self.share[0]} of "
                             f"{self.share[1]}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"{name}.shares: n must be an integer >= 1, got {n!r}")
        count = int(n)
        key = object()  # one list for the whole group (see avimd.subsystems.pack)
        out = []
        for s in range(count):
            part = copy.copy(self)
            part.share = (s, count)
            part._list_key = key
            out.append(part)
        return out

    def workspace_key(self):
        """The object naming the neighbour list this potential shares with others (None: its
        own)."""
        return self._list_key

    def validate(self, particles, n_atoms, box, where):
        if self.exclusions.size and self.exclusions.max() >= n_atoms:
            m = int(np.argmax(self.exclusions.max(axis=1)))
            raise InputError(f"{where}: {type(self).__name__} exclusion {m} "
                             f"{tuple(self.exclusions[m].tolist())} names an atom beyond the "
                             f"{n_atoms} of the system")
        periodic = box[:3][box[:3] > 0]  # a triclinic box: a_x, b_y, c_z, as OpenMM
        if periodic.size and self.cutoff > 0.5 * periodic.min():
            # the copies along each periodic axis that make it at least twice the cutoff
            reps = tuple(int(math.ceil(2.0 * self.cutoff / length - 1e-12)) if length > 0 else 1
                         for length in box[:3])
            raise InputError(f"{where}: {type(self).__name__} cutoff {self.cutoff:g} Å is longer "
                             f"than half the shortest periodic box length ({periodic.min():.6g} "
                             f"Å, half {0.5 * periodic.min():.6g} Å); use a smaller cutoff or a "
                             f"larger box ({reps} copies along the cell vectors are at least "
                             f"twice the cutoff wide: atoms.repeat({reps}); "
                             f"avimd.build.repeated(atoms, {reps}) copies a topology in "
                             f"atoms.info too, [system] repeat = {list(reps)} in a config)")

    def list_reach(self):
        """The radius [Å] of this potential's neighbour list: how far apart its pairs can be
        (the size of its work, for :mod:`avimd.auto_steps`)."""
        return self.cutoff + self.skin

    def exclusion_csr(self, particles):
        """The exclusions in local indices, as the CSR stored in the list workspace. Pairs with
        an atom outside the subsystem are dropped: they never interact here anyway (so a whole
        system's exclusion list can serve a subsystem on a subset)."""
        inside = np.isin(self.exclusions, particles).all(axis=1)
        if not inside.any():
            return None
        return neighbors.exclusion_arrays(len(particles),
                                          to_local(self.exclusions[inside], particles))

    def arrays(self, particles, positions, box):
        iwork, fwork = neighbors.allocate(positions[particles], box, self.cutoff + self.skin,
                                          self.exclusion_csr(particles))
        return self.settings_row().reshape(1, -1), self.params_row().reshape(1, -1), iwork, fwork


class LennardJones(PairPotential):
    """Lennard-Jones pair potential V(r) = 4 eps [(sigma/r)^12 - (sigma/r)^6] - V(cutoff).

    Parameters
    ----------
    epsilon : float
        Well depth [eV].
    sigma : float
        Zero-crossing distance [Å].
    cutoff : float
        Cutoff radius [Å]; energy shifted to zero and force truncated there.
    skin : float, optional
        Verlet-list skin [Å] (default 0.3 sigma, LAMMPS's default in LJ units).
    exclusions : array_like of int, shape (m, 2), optional
        Atom pairs (global indices) that do not interact (bonded neighbours); pairs with an atom
        outside the subsystem are ignored.
    threads : bool
        Compute on all Numba threads (``NUMBA_NUM_THREADS``; per-thread force buffers). Forces
        agree with the serial kernel to round-off, not bit for bit.
    switch : float, optional
        Inner radius r_m [Å] of a smooth taper to zero at the cutoff instead of the shift:
        V = V_LJ (1 - x)^3 (1 + 3x + 6x^2), x = (r - r_m)/(cutoff - r_m), as LAMMPS ``lj/mdf``
        (Mei, Davenport and Fernando): energy and force continuous, no shift.
    share : (int, int), optional
        (index, count): compute only that block of the neighbour list's rows. Made by
        :meth:`~PairPotential.shares`, which also makes the shares read one list.

    Examples
    --------
    >>> from potentials import LennardJones
    >>> lj = LennardJones(epsilon=0.0104, sigma=3.40, cutoff=8.5)
    """

    def __init__(self, epsilon, sigma, cutoff, skin=None, exclusions=None, threads=False,
                 switch=None, share=None):
        self.epsilon = number(epsilon, "epsilon", "LennardJones", minimum=0.0, unit="eV")
        self.sigma = number(sigma, "sigma", "LennardJones", positive=True)
        super().__init__(cutoff, 0.3 * self.sigma if skin is None else skin, exclusions,
                         threads, share)
        self.switch = None if switch is None else number(switch, "switch", "LennardJones",
                                                         positive=True)
        if self.switch is not None:
            if self.switch >= self.cutoff:
                raise InputError(f"LennardJones: switch {switch!r} must be below the cutoff "
                                 f"{self.cutoff}")
            self.kernel = lj_mdf_kernel_threads if self.threads else lj_mdf_kernel

    def _row(self):
        shift = 0.0 if self.switch is not None else \
            lj_pair_energy(self.cutoff ** 2, self.epsilon, self.sigma)[0]  # the taper ends at 0
        return [self.cutoff, self.skin, self.epsilon, self.sigma,
                0.0 if self.switch is None else self.switch, shift]

    def parameters(self):
        return {"epsilon": self.epsilon, "sigma": self.sigma, "cutoff": self.cutoff,
                "skin": self.skin, "exclusions": self.exclusions, "threads": self.threads,
                "switch": self.switch, "share": self.share}


class Morse(PairPotential):
    """Morse pair potential V(r) = D [exp(-2 alpha (r - r0)) - 2 exp(-alpha (r - r0))] - V(cutoff).

    Parameters
    ----------
    D : float
        Well depth [eV] (V(r0) = -D before the shift).
    alpha : float
        Width parameter [1/Å].
    r0 : float
        Equilibrium distance [Å].
    cutoff : float
        Cutoff radius [Å].
    skin : float, optional
        Verlet-list skin [Å] (default 0.1 cutoff).
    exclusions : array_like of int, shape (m, 2), optional
        Atom pairs (global indices) that do not interact.
    threads, share
        As for :class:`LennardJones`.
    """

    def __init__(self, D, alpha, r0, cutoff, skin=None, exclusions=None, threads=False,
                 share=None):
        self.D = number(D, "D", "Morse", minimum=0.0, unit="eV")
        self.alpha = number(alpha, "alpha", "Morse", positive=True)
        self.r0 = number(r0, "r0", "Morse", positive=True)
        cutoff = number(cutoff, "cutoff", "Morse", positive=True)
        super().__init__(cutoff, 0.1 * cutoff if skin is None else skin, exclusions, threads,
                         share)

    def _row(self):
        return [self.cutoff, self.skin, self.D, self.alpha, self.r0,
                morse_pair_energy(self.cutoff ** 2, self.D, self.alpha, self.r0)[0]]

    def parameters(self):
        return {"D": self.D, "alpha": self.alpha, "r0": self.r0, "cutoff": self.cutoff,
                "skin": self.skin, "exclusions": self.exclusions, "threads": self.threads,
                "share": self.share}


def _share(share, owner):
    """Validate ``share=(index, count)``; None stays None."""
    if share is None:
        return None
    try:
        s, count = (int(v) for v in share)
        ok = all(float(v) == int(v) for v in share)
    except (TypeError, ValueError):
        ok = False
    if not ok or count < 1 or not 0 <= s < count:
        raise InputError(f"{owner}: share must be (index, count) with integers "
                         f"0 <= index < count, got {share!r}")
    return (s, count)


@njit(cache=True, inline="always")
def threaded_blocks(x, box, idx, params, iwork, fwork):
    """The set-up of a threaded pair kernel: the list (built on the threads), the share's rows
    cut into blocks of equal pair counts, one per thread (``idx[0, I_THREADS]``, set from
    numba.get_num_threads() in Python, so the kernel stays cacheable), and a private force
    buffer for each block after the first, which adds into the kernel's own ``forces`` (no
    shared writes: Numba does not detect prange races). Returns (ok, off0, order0, nb0,
    starts, buffers, energies); ok is False when the list overflowed."""
    p = params[0]
    n = x.shape[0]
    n_blocks = max(idx[0, I_THREADS], 1)
    starts = np.zeros(n_blocks + 1, np.int64)
    buffers = np.empty((n_blocks - 1, n, 3))  # each zeroed by its thread (_block_forces)
    energies = np.zeros(n_blocks)
    if not neighbors.ensure_threads(x, box, p[0], p[1], iwork, fwork, n_blocks):
        return False, 0, 0, 0, starts, buffers, energies
    _, _, off0, order0, nb0 = neighbors.layout(iwork, n)
    r0, r1 = _share_rows(idx[0], iwork, off0, n)
    first = iwork[off0 + r0]
    total = iwork[off0 + r1] - first
    starts[:] = r1
    starts[0] = r0
    # block b starts at the first row after block b - 1's start (from r0 for block 1) whose
    # offset reaches b / n of the pairs: a binary search each (the offsets do not decrease)
    for b in range(1, n_blocks):
        lo = r0 if b == 1 else starts[b - 1] + 1
        hi = r1
        target = first + b * total // n_blocks
        while lo < hi:
            mid = (lo + hi) // 2
            if iwork[off0 + mid] >= target:
                hi = mid
            else:
                lo = mid + 1
        starts[b] = min(lo, r1)
    return True, off0, order0, nb0, starts, buffers, energies


@njit(cache=True, inline="always")
def _block_forces(forces, buffers, t):
    """Where block t adds its forces: block 0 into the kernel's ``forces`` itself, block t > 0
    into its buffer, set to zero here by the thread that fills it (one buffer fewer to zero
    and to add than a buffer per block: 1.5 MB less memory traffic a call on in.lj)."""
    if t == 0:
        return forces
    buffer = buffers[t - 1]
    buffer[:, :] = 0.0
    return buffer


@njit(cache=True, parallel=True, error_model="numpy")
def _sum_blocks(forces, buffers, energies):
    """Add the buffers of blocks 1, 2, ... into ``forces`` (which holds block 0's); the total
    of the blocks' energies."""
    for i in numba.prange(forces.shape[0]):
        for t in range(buffers.shape[0]):
            forces[i, 0] += buffers[t, i, 0]
            forces[i, 1] += buffers[t, i, 1]
            forces[i, 2] += buffers[t, i, 2]
    return energies.sum()


# One parallel loop over the blocks per pair function: it names its pair function itself, as
# Numba cannot cache a parallel function that is given one (potentials.pair_loop).

@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _lj_blocks(x, box, params, iwork, off0, order0, nb0, starts, forces, buffers, energies):
    c = pair_consts(params[0])
    for t in numba.prange(len(energies)):
        energies[t] = pair_rows(same_row, _lj_pair, c, x, box, params, iwork, off0, order0, nb0,
                                starts[t], starts[t + 1], _block_forces(forces, buffers, t))


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _lj_mdf_blocks(x, box, params, iwork, off0, order0, nb0, starts, forces, buffers,
                   energies):
    c = pair_consts(params[0])
    for t in numba.prange(len(energies)):
        energies[t] = pair_rows(same_row, _lj_mdf_pair, c, x, box, params, iwork, off0, order0,
                                nb0, starts[t], starts[t + 1], _block_forces(forces, buffers, t))


@njit(cache=True, parallel=True, fastmath=FASTMATH, error_model="numpy")
def _morse_blocks(x, box, params, iwork, off0, order0, nb0, starts, forces, buffers,
                  energies):
    c = pair_consts(params[0])
    for t in numba.prange(len(energies)):
        energies[t] = pair_rows(same_row, _morse_pair, c, x, box, params, iwork, off0, order0,
                                nb0, starts[t], starts[t + 1], _block_forces(forces, buffers, t))


@njit(cache=True, inline="always")
def _threaded(blocks, x, box, idx, params, iwork, fwork, forces):
    ok, off0, order0, nb0, starts, buffers, energies = threaded_blocks(x, box, idx, params,
                                                                       iwork, fwork)
    if not ok:
        return 0.0
    blocks(x, box, params, iwork, off0, order0, nb0, starts, forces, buffers, energies)
    return _sum_blocks(forces, buffers, energies)


@njit(cache=True, error_model="numpy")
def lj_kernel_threads(x, box, idx, params, iwork, fwork, forces):
    """Lennard-Jones on all Numba threads (``LennardJones(..., threads=True)``)."""
    return _threaded(_lj_blocks, x, box, idx, params, iwork, fwork, forces)


@njit(cache=True, error_model="numpy")
def lj_mdf_kernel_threads(x, box, idx, params, iwork, fwork, forces):
    """Tapered Lennard-Jones on all Numba threads."""
    return _threaded(_lj_mdf_blocks, x, box, idx, params, iwork, fwork, forces)


@njit(cache=True, error_model="numpy")
def morse_kernel_threads(x, box, idx, params, iwork, fwork, forces):
    """Morse on all Numba threads (``Morse(..., threads=True)``)."""
    return _threaded(_morse_blocks, x, box, idx, params, iwork, fwork, forces)


LennardJones.threaded_kernel = staticmethod(lj_kernel_threads)
Morse.threaded_kernel = staticmethod(morse_kernel_threads)
