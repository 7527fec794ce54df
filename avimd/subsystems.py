"""Subsystems (a potential, its particles and its own time step) and their compiled form.

:func:`pack` flattens a list of subsystems into the struct-of-arrays the event loop reads
(:class:`Packed`): kinds, steps, CSR particle lists and the kernels' arrays, all concatenated.
"""

import math
from typing import NamedTuple

import numpy as np

from .errors import InputError, where
from .units import is_quantity, time_from_quantity


def _as_potential(calc, label):
    """An ASE calculator given as a subsystem's potential, as one
    (:class:`potentials.ASECalculator`: evaluated in Python per event, on the subsystem's
    atoms); anything else refused by name."""
    from potentials import ASECalculator

    from .calculator import PotentialCalculator

    if isinstance(calc, PotentialCalculator):
        raise InputError(f"subsystem {label}: a PotentialCalculator holds compiled potentials; "
                         "give each of them a Subsystem of its own (Subsystem(p, dt) for p, _ "
                         "in calc.terms) rather than the calculator, which would run them in "
                         "Python")
    try:
        return ASECalculator(calc)  # (which refuses what is not an ASE calculator)
    except InputError:
        raise InputError(f"subsystem {label}: potential must be a potentials.Potential or an "
                         f"ASE calculator, got {type(calc).__name__}") from None


class Subsystem:
    """A potential acting on a set of particles with its own time step.

    Parameters
    ----------
    potential : potentials.Potential or ASE calculator
        What acts: its energy V_K and forces -dV_K/dx. An ASE calculator is taken as
        ``potentials.ASECalculator(calc)`` (evaluated in Python per event on the subsystem's
        atoms, translation and rotation invariant; use ASECalculator itself to say otherwise).
    dt : float or "auto"
        The subsystem's time step h_K [ASE time units; use ``ase.units.fs``]. Steps of different
        subsystems need not be commensurate. ``"auto"``: chosen by the first Simulation built
        with it, from the subsystem's own fastest mode, and moved off resonances with faster
        modes it touches (:mod:`avimd.auto_steps`; the reason in ``step_note`` and the
        ``repr``); a checkpoint restores the step it chose.
    steps_per_period : float, optional
        With ``dt="auto"``: h = T / steps_per_period for the fastest own mode T (default
        :data:`avimd.auto_steps.STEPS_PER_PERIOD`, 20), before the resonance rule.
    particles : array_like of int or bool, optional
        Global indices of the particles V_K depends on, or a boolean mask over the atoms
        (``atoms.symbols == "O"``). ``None`` means all particles, except for
        potentials over explicit terms (bonds, angles...), whose default is the atoms the terms
        reference.
    name : str, optional
        A unique name used in reports and errors (default: potential class and position).
    phase : float, optional
        Events at (j + phase) h_K, j = 0, 1, ... (default 0), with 0 <= phase < 1. A force's
        first kick then has the weight (phase + 1/2) h_K, the impulse of [0, t_0 + h_K / 2].
        A thermostat at phase 1/2 on the step of the force is BAOAB (:class:`avimd.Langevin`).

    Examples
    --------
    >>> from ase import units
    >>> from avimd import Subsystem
    >>> from potentials import HarmonicBond
    >>> bonds = Subsystem(HarmonicBond([(0, 1)], k=30.0, r0=1.0), dt=0.25 * units.fs)
    """

    def __init__(self, potential, dt, particles=None, name=None, phase=0.0,
                 steps_per_period=None):
        from potentials import Potential

        label = repr(name) if name is not None else "(unnamed)"
        if not isinstance(potential, Potential):
            potential = _as_potential(potential, label)
        #: True for dt="auto": the step is chosen when a Simulation is built
        #: (:mod:`avimd.auto_steps`), with the reason in ``step_note``
        self.auto = isinstance(dt, str) and dt == "auto"
        self.step_note = None
        if steps_per_period is not None:
            if not self.auto:
                raise InputError(f"subsystem {label}: steps_per_period goes with dt='auto'")
            if isinstance(steps_per_period, bool) or not isinstance(
                    steps_per_period, (int, float, np.integer, np.floating)) or \
                    not math.isfinite(steps_per_period) or not steps_per_period >= 1.0:
                raise InputError(f"subsystem {label}: steps_per_period must be a number >= 1 "
                                 f"(steps per period of the fastest own mode), got "
                                 f"{steps_per_period!r}")
        #: steps per period of the fastest own mode (dt="auto"; None: the module default)
        self.steps_per_period = None if steps_per_period is None else float(steps_per_period)
        if self.auto:
            dt = math.inf  # (validated below; the real step comes with the Simulation)
        elif is_quantity(dt):  # OpenMM's 2 * unit.femtosecond, as from_openmm takes it
            dt = time_from_quantity(dt, f"subsystem {label}: dt")
        not_a_number = (f"subsystem {label}: dt must be a number [ASE time units, e.g. "
                        f"0.5 * ase.units.fs], got {dt!r}")
        if isinstance(dt, (str, bytes, bool, np.bool_)) or not np.isscalar(dt) and \
                np.ndim(dt) != 0:
            raise InputError(not_a_number)
        try:
            h = float(dt)
        except (TypeError, ValueError):
            raise InputError(not_a_number) from None
        if (not math.isfinite(h) and not self.auto) or h <= 0.0:
            raise InputError(f"subsystem {label}: dt = {dt!r} must be finite and > 0 "
                             "(ASE time units: e.g. 0.5 * ase.units.fs)")
        if name is not None and (not isinstance(name, str) or not name.strip()):
            raise InputError(f"subsystem {label}: name must be a non-empty string, got "
                             f"{name!r}")
        if isinstance(phase, (str, bytes, bool, np.bool_)) or not np.isscalar(phase) or \
                not isinstance(phase, (int, float, np.integer, np.floating)) or \
                not 0.0 <= float(phase) < 1.0:
            raise InputError(f"subsystem {label}: phase must be a number in [0, 1) (events at "
                             f"(j + phase) dt), got {phase!r}")
        check_step = getattr(potential, "check_step", None)
        if check_step is not None and not self.auto:
            check_step(h, f"subsystem {label}")
        self.potential = potential
        self.dt = None if self.auto else h
        self.phase = float(phase)
        self.name = name
        #: the length of a boolean mask given as ``particles`` (it must be the atoms' number)
        self.mask_length = None
        if isinstance(particles, slice):
            raise InputError(f"subsystem {label}: particles is a slice, which needs the atoms' "
                             f"number, not known here: give range({particles.start or 0}, "
                             f"stop) or np.arange(len(atoms))[{particles.start}:"
                             f"{particles.stop}:{particles.step}] (or a boolean mask)")
        if particles is not None:
            p = np.asarray(particles)
            if p.ndim == 1 and p.dtype == bool:  # a mask over the atoms, as numpy and ASE take
                self.mask_length = p.size
                p = np.flatnonzero(p)
                if p.size == 0:
                    raise InputError(f"subsystem {label}: the particles mask selects no "
                                     "particle")
            if p.ndim != 1 or (p.size and not np.issubdtype(p.dtype, np.integer)):
                raise InputError(f"subsystem {label}: particles must be a 1-D sequence of "
                                 f"integer indices or a boolean mask, got {p.dtype} array of "
                                 f"shape {p.shape}")
            if p.size == 0:
                raise InputError(f"subsystem {label}: particles is empty; give at least one "
                                 "index (or None for all)")
            if p.dtype.kind == "u" and p.max() > np.iinfo(np.int64).max:
                raise InputError(f"subsystem {label}: particle index {p.max()} is too large")
            p = p.astype(np.int64)
            uniq, counts = np.unique(p, return_counts=True)
            if (counts > 1).any():
                raise InputError(f"subsystem {label}: particle {uniq[counts > 1][0]} is listed "
                                 "more than once")
            particles = p
        self.particles = particles

    def __repr__(self):
        n = "all" if self.particles is None else len(self.particles)
        phase = f", phase={self.phase!r}" if self.phase else ""
        dt = repr(self.dt)
        if self.auto:  # 'auto' until a Simulation chose it, then the step and why
            dt = "'auto'" if self.dt is None else f"{self.dt!r} [{self.step_note}]"
        return (f"{type(self).__name__}({self.potential!r}, dt={dt}, particles={n}, "
                f"name={self.name!r}{phase})")


class Packed(NamedTuple):
    """The compiled, flattened description of all subsystems (read-only in the loop)."""

    kinds: np.ndarray  # (K,) int64 kernel slot >= 0, -1 Python, <= -2 forcing (avimd._loop)
    h: np.ndarray  # (K,) float64 steps
    phase: np.ndarray  # (K,) float64 phases: events at (j + phase) h
    key: np.ndarray  # (K,) int64 random keys of forcings (potentials.noise)
    part_ptr: np.ndarray  # (K+1,) int64 CSR offsets into part
    part: np.ndarray  # (P,) int64 global particle indices
    idx_ptr: np.ndarray  # (K+1,) offsets into idx (flattened)
    idx_rows: np.ndarray  # (K,) rows (terms) of each subsystem's idx
    idx_cols: np.ndarray  # (K,) columns of each subsystem's idx
    idx: np.ndarray  # flattened int64 terms (local indices)
    par_ptr: np.ndarray
    par_rows: np.ndarray
    par_cols: np.ndarray
    par: np.ndarray  # flattened float64 parameter rows
    box: np.ndarray  # (3,) periodic lengths, 0 = open axis, or (6,) triclinic (potentials.kernel)


class Work(NamedTuple):
    """Per-subsystem workspaces, mutable in the loop (neighbor lists...).

    Subsystem k's integer workspace is ``iw[span[k, 0]:span[k, 1]]`` and its float workspace
    ``fw[span[k, 2]:span[k, 3]]`` (one row: one cache line per event). Subsystems whose
    potentials share a neighbour list (:meth:`potentials.PairPotential.shares`) have equal
    spans: they read and rebuild the same list.
    """

    span: np.ndarray  # (K, 4) int64
    iw: np.ndarray
    fw: np.ndarray


def default_name(subsystem, k):
    """The subsystem's name, or for subsystem number k without one its potential's kind and k
    (``langevin3``, ``lennardjones1``)."""
    if subsystem.name is not None:
        return subsystem.name
    label = getattr(subsystem.potential, "label", type(subsystem.potential).__name__)
    return f"{label.lower()}{k}"


def name_prefixes(name):
    """"A.b.c" -> ["A.b.c", "A.b", "A"]: the keys a subsystem's step may be given under, most
    specific first (an imported force's class name sets all its parts)."""
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(len(parts), 0, -1)]


def by_prefix(steps, names):
    """``({name: value}, unknown keys)``: each of ``names`` with the value of the most specific
    of its :func:`name_prefixes` that ``steps`` holds (names without one left out), and the
    keys of ``steps`` that are no name's prefix, sorted."""
    known = {p for n in names for p in name_prefixes(n)}
    out = {}
    for name in names:
        for key in name_prefixes(name):
            if key in steps:
                out[name] = steps[key]
                break
    return out, sorted(set(steps) - known)


def resolve(subsystems, n_atoms, box):
    """Validate ``subsystems`` against a system; return names and particle arrays."""
    if isinstance(subsystems, Subsystem):
        subsystems = [subsystems]
    subsystems = list(subsystems) if subsystems is not None else []
    if not subsystems:
        raise InputError("the subsystem list is empty: give at least one avimd.Subsystem")
    names, particles, seen, objects = [], [], {}, {}
    for k, s in enumerate(subsystems):
        if not isinstance(s, Subsystem):
            raise InputError(f"subsystem #{k}: expected avimd.Subsystem, got {type(s).__name__}")
        if id(s) in objects:
            raise InputError(f"subsystem #{k} is the same Subsystem object as #{objects[id(s)]}: "
                             "its forces would be applied twice; make a second Subsystem")
        objects[id(s)] = k
        name = default_name(s, k)
        if name in seen:
            raise InputError(f"subsystem #{k}: name {name!r} is already used by subsystem "
                             f"#{seen[name]}; names must be unique")
        seen[name] = k
        names.append(name)
        if s.mask_length is not None and s.mask_length != n_atoms:
            raise InputError(f"{where(name, k)}: particles is a boolean mask of "
                             f"{s.mask_length} entries for {n_atoms} atoms")
        p = s.particles if s.particles is not None else s.potential.default_particles(n_atoms)
        p = np.ascontiguousarray(p, dtype=np.int64)
        s.potential.validate(p, n_atoms, box, where(name, k))  # names bad terms first
        bad = np.flatnonzero((p < 0) | (p >= n_atoms))
        if bad.size:
            raise InputError(f"{where(name, k)}: particle index {p[bad[0]]} is out of range for "
                             f"{n_atoms} atoms")
        particles.append(p)
    return subsystems, names, particles


def _concat(arrays, dtype):
    sizes = [a.size for a in arrays]
    ptr = np.zeros(len(arrays) + 1, np.int64)
    np.cumsum(sizes, out=ptr[1:])
    flat = np.concatenate([a.ravel() for a in arrays]).astype(dtype) if arrays else \
        np.zeros(0, dtype)
    return ptr, np.ascontiguousarray(flat)


def pack(subsystems, names, particles, kinds, keys, positions, box):
    """Flatten validated subsystems into :class:`Packed` and :class:`Work`."""
    idxs, pars, iws, fws = [], [], [], []
    owners = {}  # shared workspace key -> first subsystem using it
    for k, (s, p, kind) in enumerate(zip(subsystems, particles, kinds)):
        key = s.potential.workspace_key() if kind >= 0 else None
        if kind == -1:  # Python potential: nothing for the kernels
            idx, par, iw, fw = np.zeros((0, 0), np.int64), np.zeros((1, 0)), \
                np.zeros(1, np.int64), np.zeros(0)
        else:
            idx, par, iw, fw = s.potential.kernel_arrays(p, positions, box)
        if key is not None and id(key) in owners:
            first = owners[id(key)]
            _check_sharing(subsystems, names, particles, first, k)
            iw, fw = iws[first], fws[first]  # the same objects: one span in the Work
        elif key is not None:
            owners[id(key)] = k
        idxs.append(idx)
        pars.append(par)
        iws.append(iw)
        fws.append(fw)
    part_ptr, part = _concat(particles, np.int64)
    idx_ptr, idx = _concat(idxs, np.int64)
    par_ptr, par = _concat(pars, np.float64)
    packed = Packed(
        kinds=np.asarray(kinds, np.int64), h=np.array([s.dt for s in subsystems]),
        phase=np.array([s.phase for s in subsystems], np.float64),
        key=np.asarray(keys, np.int64),
        part_ptr=part_ptr, part=part,
        idx_ptr=idx_ptr, idx_rows=np.array([a.shape[0] for a in idxs], np.int64),
        idx_cols=np.array([a.shape[1] for a in idxs], np.int64), idx=idx,
        par_ptr=par_ptr, par_rows=np.array([a.shape[0] for a in pars], np.int64),
        par_cols=np.array([a.shape[1] for a in pars], np.int64), par=par,
        box=np.ascontiguousarray(box, dtype=np.float64))
    return packed, work_from(iws, fws)


def _check_sharing(subsystems, names, particles, first, k):
    """Subsystems sharing a neighbour list must act on the same particles with the same step
    (a pair can move to another share when the list is rebuilt)."""
    a, b = subsystems[first], subsystems[k]
    here, there = where(names[k], k), where(names[first], first)
    if not np.array_equal(particles[first], particles[k]):
        raise InputError(f"{here} shares a neighbour list with {there} but acts on "
                         f"other particles ({len(particles[k])} against {len(particles[first])}); "
                         "shares of one pair potential must act on the same particles")
    if b.dt != a.dt:
        raise InputError(f"{here} shares a neighbour list with {there} but has "
                         f"dt = {b.dt!r} against {a.dt!r}; shares of one pair potential split "
                         "its pairs by list row, which changes when the list is rebuilt, so "
                         "they must have the same step")


def work_from(iws, fws):
    """Concatenate per-subsystem workspaces into a :class:`Work`. Entries that are the same
    objects (``iws[a] is iws[b]``: a shared neighbour list) get one copy and equal spans."""
    span = np.zeros((len(iws), 4), np.int64)
    seen = {}
    iparts, fparts = [], []
    i_end = f_end = 0
    for k, (iw, fw) in enumerate(zip(iws, fws)):
        first = seen.setdefault(id(iw), k)
        if first != k:
            span[k] = span[first]
            continue
        span[k] = (i_end, i_end + iw.size, f_end, f_end + fw.size)
        i_end += iw.size
        f_end += fw.size
        iparts.append(iw.ravel())
        fparts.append(fw.ravel())
    iw = np.concatenate(iparts).astype(np.int64) if iparts else np.zeros(0, np.int64)
    fw = np.concatenate(fparts).astype(np.float64) if fparts else np.zeros(0)
    return Work(span, np.ascontiguousarray(iw), np.ascontiguousarray(fw))


def split_work(work):
    """The per-subsystem workspaces of a :class:`Work` (copies; subsystems with equal spans get
    the same copy, so :func:`work_from` keeps them shared)."""
    iws, fws, copies = [], [], {}
    for row in work.span:
        key = tuple(row)
        if key not in copies:
            copies[key] = (work.iw[row[0]:row[1]].copy(), work.fw[row[2]:row[3]].copy())
        iws.append(copies[key][0])
        fws.append(copies[key][1])
    return iws, fws


def grown(work, k, potential):
    """``work`` with subsystem k's workspace (and every subsystem sharing it) enlarged after an
    overflow (``potential.grow``); the status word is cleared."""
    iws, fws = split_work(work)
    old = iws[k]
    iw, fw = potential.grow(iws[k], fws[k])
    iw[0] = 0
    for m in range(len(iws)):
        if iws[m] is old:
            iws[m], fws[m] = iw, fw
    return work_from(iws, fws)
