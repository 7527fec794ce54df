"""The simulation: particle state, subsystems and the run/report cycle around the event loop."""

import math

import numpy as np
from ase import Atoms
from ase.calculators.singlepoint import SinglePointCalculator
from numba.typed import List

from potentials.kernel import KERNEL_TYPE, null_kernel

from . import _loop, schedule
from .errors import InputError, SimulationError, where
from .subsystems import Work, grown, pack, resolve, split_work
from .system import arrays_from_atoms, box_lengths

#: Events processed per call into compiled code before Python gets control back (interrupts,
#: progress); large enough that the return costs nothing measurable.
EVENTS_PER_CALL = 1 << 20

#: Relative tolerance (of the smallest step) under which an event time counts as equal to the
#: end of a run: such an event is processed in that run, and the subsystem counts as synchronized.
TIME_TOLERANCE = 1e-9


def _nonnegative(value, what):
    try:
        d = float(value)
    except (TypeError, ValueError):
        raise InputError(f"run: {what} must be a number, got {value!r}") from None
    if not math.isfinite(d) or d < 0.0:
        raise InputError(f"run: {what} = {value!r} must be finite and >= 0")
    return d


def _write_all(writers, sim):
    """Bound writers (``writer.sim is sim``) sample the simulation themselves; ASE trajectory
    writers get ``sim.get_atoms()``; anything else is called."""
    for w in writers:
        if getattr(w, "sim", None) is sim:
            w.write()
        elif hasattr(w, "write"):
            w.write(sim.get_atoms())
        else:
            w()


class Simulation:
    """Asynchronous variational integration of an :class:`ase.Atoms` under several subsystems.

    Each subsystem K kicks its particles with its own step h_K at times 0, h_K, 2 h_K, ...
    (half a kick at t = 0); particles drift on straight lines in between. With one subsystem, or
    all steps equal, this is velocity Verlet; with commensurate steps it is impulse r-RESPA.

    **Reported state.** ``get_atoms()`` and the energy methods report the state at ``time``:

    * positions: each particle's straight path evaluated at ``time`` (exact);
    * velocities: the AVI velocity v minus, for every subsystem, the part of its last impulse that
      falls after ``time`` when each impulse h_K F_K is spread over [t_K - h_K/2, t_K + h_K/2],
      with F_K evaluated at the reported positions. When K ticked exactly at ``time`` this is half
      its kick: at a time that is a multiple of every step (a sync point) the velocities are
      velocity Verlet's full-step velocities and the energy is VV's energy. Between sync points
      it is a continuous, second-order estimate.
    * ``linear_momentum()`` and ``angular_momentum()`` use the AVI velocities themselves, which is
      what the discrete Noether theorem conserves to round-off.

    Reporting never changes the state: ``run(a); run(b)`` is bit-identical to ``run(a + b)``.
    An event whose time is within ``TIME_TOLERANCE * min(h)`` of the end of a run is processed in
    that run.

    Parameters
    ----------
    atoms : ase.Atoms
        Positions [Å], velocities (from momenta) [Å / ASE time], masses [amu], cell and pbc.
        Periodic axes need an orthorhombic cell. Positions are never wrapped.
    subsystems : list of avimd.Subsystem
        The potentials with their particles and steps.

    Examples
    --------
    >>> from ase import Atoms, units
    >>> from avimd import Simulation, Subsystem
    >>> from potentials import HarmonicBond
    >>> atoms = Atoms("H2", positions=[(0, 0, 0), (0.8, 0, 0)])
    >>> sim = Simulation(atoms, [Subsystem(HarmonicBond([(0, 1)], k=30.0, r0=0.74),
    ...                                    dt=0.5 * units.fs)])
    >>> sim.run(100 * units.fs)
    >>> abs(sim.linear_momentum()).max() < 1e-12
    True
    """

    def __init__(self, atoms, subsystems):
        self._setup(atoms, subsystems)
        self._advance(0.0)  # the half kicks at t = 0

    def _setup(self, atoms, subsystems):
        """Validate and compile; the state is at t = 0 before any event."""
        if not isinstance(atoms, Atoms):
            raise InputError(f"atoms must be an ase.Atoms, got {type(atoms).__name__}")
        x, v, m = arrays_from_atoms(atoms)
        self._numbers = atoms.get_atomic_numbers().copy()
        self._cell = atoms.get_cell().array.copy()
        self._pbc = atoms.get_pbc().copy()
        self.box = box_lengths(self._cell, self._pbc)
        self.subsystems, self.names, particles = resolve(subsystems, len(atoms), self.box)
        self._kernels = List.empty_list(KERNEL_TYPE)
        slots, kinds = {}, []
        for s in self.subsystems:
            kern = s.potential.kernel
            if kern is None:
                kinds.append(-1)
                continue
            if id(kern) not in slots:
                slots[id(kern)] = len(self._kernels)
                self._kernels.append(kern)
            kinds.append(slots[id(kern)])
        if not self._kernels:  # only Python potentials: the loop still needs a kernel to type
            self._kernels.append(null_kernel)
        self._codes = np.array([_loop.direct_code(k) for k in self._kernels], np.int64)
        self._packed, self._work = pack(self.subsystems, self.names, particles, kinds, x, self.box)
        self._python = [k for k, kind in enumerate(kinds) if kind < 0]
        n, nk = len(atoms), len(self.subsystems)
        self.masses = m
        self._inv_m = 1.0 / m
        self._x, self._v = x, v
        self._t_last = np.zeros(n)
        self._j = np.zeros(nk, np.int64)
        self._next_t = np.zeros(nk)
        self._queue = schedule.build(self._packed.h, self._next_t)
        self._last_e = np.zeros(nk)  # each subsystem's last event: energy and forces
        self._last_f = np.zeros((len(self._packed.part), 3))
        nmax = max(1, int(np.diff(self._packed.part_ptr).max()))
        self._xl = np.zeros((nmax, 3))
        self._fl = np.zeros((nmax, 3))
        self._tol = TIME_TOLERANCE * float(self._packed.h.min())
        self._time = 0.0
        self._report = None

    # ------------------------------------------------------------------ running
    @property
    def time(self):
        """Simulated time [ASE time units]."""
        return self._time

    @property
    def n_atoms(self):
        return len(self._x)

    @property
    def numbers(self):
        """(n,) atomic numbers."""
        return self._numbers

    @property
    def cell(self):
        """(3, 3) cell [Å]."""
        return self._cell

    @property
    def pbc(self):
        """(3,) periodic flags."""
        return self._pbc

    def run(self, duration, writers=(), interval=None):
        """Advance simulated time by ``duration`` [ASE time units] (>= 0).

        Parameters
        ----------
        duration : float
            Simulated time to add [ASE time units].
        writers : sequence, optional
            Objects with a ``write()`` method (:class:`avimd.H5MDWriter`) or ASE trajectory
            writers (given ``get_atoms()``), written every ``interval`` and at the end.
        interval : float, optional
            Output interval [ASE time units] (default: only at the end of the run).
        """
        d = _nonnegative(duration, "duration")
        if interval is None:
            self._advance(self._time + d)
            _write_all(writers, self)
            return
        every = _nonnegative(interval, "interval")
        if every <= 0.0:
            raise InputError(f"run: interval = {interval!r} must be > 0")
        start, n_out = self._time, int(math.floor(d / every + 1e-9))
        for i in range(1, n_out + 1):
            self._advance(start + i * every)
            _write_all(writers, self)
        if self._time < start + d - self._tol:
            self._advance(start + d)
            _write_all(writers, self)

    def _advance(self, t_end):
        t_stop = t_end + self._tol
        limit = 2.0 ** 62 / self._queue.inv_width[0]  # the queue's bucket indices are int64
        if t_stop >= limit:
            raise InputError(f"run: t = {t_end:.6g} (ASE time units) is beyond the longest run "
                             f"the event queue can hold for these steps, {limit:.3g}")
        while True:
            status, k, a, _ = _loop.run_events(
                self._kernels, self._codes, self._packed, self._work, self._x, self._v,
                self._t_last, self._inv_m, self._j, self._next_t, self._queue, self._xl, self._fl,
                self._last_e, self._last_f, t_end - self._tol, t_stop, EVENTS_PER_CALL)
            if status == _loop.DONE:
                break
            if status == _loop.PAUSED:
                continue
            if status == _loop.OVERFLOW:  # the event is retried with a larger workspace
                self._grow(k)
            elif status == _loop.PYTHON_EVENT:
                self._python_event(k)
            else:
                self._report = None
                raise self._nonfinite(k, a, self._next_t[k])
        self._time = t_end
        self._report = None

    def _nonfinite(self, k, a, t):
        part = f" on particle {a}" if a >= 0 else ""
        return SimulationError(
            f"{where(self.names[k], k)} produced a non-finite force or energy{part} at "
            f"t = {t:.6g} (ASE time units; event {self._j[k]} of that subsystem): the run "
            "stopped before applying it (step too large, overlapping atoms or bad parameters?)",
            time=float(t), subsystem=self.names[k], particle=int(a) if a >= 0 else None)

    def _grow(self, k):
        """Enlarge subsystem k's workspace after a kernel overflow (the event is then retried)."""
        self._work = grown(self._work, k, self.subsystems[k].potential)

    def _python_event(self, k):
        """An event of a Python potential (ASE calculator): drift, evaluate, kick, reschedule."""
        t = float(self._next_t[k])
        n = _loop.drift(self._packed, k, t, self._x, self._v, self._t_last, self._xl, self._fl)
        energy, forces = self._python_energy_forces(k, self._xl[:n])
        self._fl[:n] = forces
        bad = _loop.kick(self._packed, k, self._v, self._inv_m, self._j, self._fl, n)
        if bad >= 0 or not math.isfinite(energy):
            raise self._nonfinite(k, bad, t)
        _loop.keep(self._packed, k, energy, self._fl, n, self._last_e, self._last_f)
        _loop.reschedule(self._packed, k, self._j, self._next_t, self._queue)

    def _python_energy_forces(self, k, positions):
        pot = self.subsystems[k].potential
        part = self._packed.part[self._packed.part_ptr[k]:self._packed.part_ptr[k + 1]]
        try:
            energy, forces = pot.python_energy_forces(np.array(positions), part, self)
        except Exception as err:
            raise SimulationError(f"{where(self.names[k], k)}: Python potential failed at "
                                  f"t = {self._next_t[k]:.6g}: {err}", time=float(self._next_t[k]),
                                  subsystem=self.names[k]) from err
        forces = np.asarray(forces, dtype=np.float64)
        if forces.shape != (len(part), 3):
            raise SimulationError(f"{where(self.names[k], k)}: Python potential returned forces "
                                  f"of shape {forces.shape}, expected {(len(part), 3)}",
                                  subsystem=self.names[k])
        return float(energy), forces

    # ---------------------------------------------------------------- reporting
    def _state(self):
        """(positions, velocities, forces, per-subsystem energies) at ``time``, cached."""
        if self._report is not None:
            return self._report
        xr = _loop.positions_at(self._x, self._v, self._t_last, self._time, self._tol)
        pk = self._packed
        nk = len(self.subsystems)
        # subsystems that ticked at this time reuse their event's energy and forces
        stale = ~_loop.ticked_at(pk.h, self._j, self._time, self._tol)
        compiled_stale = bool((stale & (pk.kinds >= 0)).any())
        # a fresh evaluation must not touch the run's neighbor lists: it gets copies
        work = Work(*(a.copy() for a in self._work)) if compiled_stale else self._work
        while True:
            energies = np.zeros(nk)
            forces = np.zeros_like(xr)
            dv = np.zeros_like(xr)
            k = _loop.evaluate(self._kernels, pk, work, xr, self._inv_m, self._j, self._time,
                               self._tol, stale, self._last_e, self._last_f, energies, forces,
                               dv, self._xl, self._fl)
            if k < 0:
                break
            work = grown(work, k, self.subsystems[k].potential)
        for k in self._python:
            part = pk.part[pk.part_ptr[k]:pk.part_ptr[k + 1]]
            if stale[k]:
                e, f = self._python_energy_forces(k, xr[part])
            else:
                e, f = self._last_e[k], self._last_f[pk.part_ptr[k]:pk.part_ptr[k + 1]]
            energies[k] = e
            forces[part] += f
            c = _loop.smear_weight(pk.h[k], self._j[k], self._time, self._tol)
            dv[part] += c * f * self._inv_m[part, None]
        self._report = (xr, self._v - dv, forces, energies)
        return self._report

    def get_positions(self):
        """(n, 3) positions [Å] at ``time``."""
        return self._state()[0].copy()

    def get_velocities(self):
        """(n, 3) synchronized velocities [Å / ASE time] at ``time`` (see the class notes)."""
        return self._state()[1].copy()

    def get_forces(self):
        """(n, 3) total forces [eV/Å] at the positions of ``time``."""
        return self._state()[2].copy()

    def get_atoms(self):
        """An :class:`ase.Atoms` of the synchronized state at ``time``, with a
        SinglePointCalculator holding the potential energy and forces."""
        xr, vr, forces, energies = self._state()
        atoms = Atoms(numbers=self._numbers, positions=xr, cell=self._cell, pbc=self._pbc,
                      masses=self.masses)
        atoms.set_velocities(vr)
        atoms.info["avimd_time"] = self._time
        atoms.calc = SinglePointCalculator(atoms, energy=float(energies.sum()),
                                           forces=forces.copy())
        return atoms

    def kinetic_energy(self):
        """Kinetic energy [eV] of the synchronized velocities."""
        vr = self._state()[1]
        return 0.5 * float(np.einsum("a,ad,ad->", self.masses, vr, vr))

    def potential_energy(self, per_subsystem=False):
        """Potential energy [eV] at ``time``; a ``{name: energy}`` dict if ``per_subsystem``."""
        energies = self._state()[3]
        if per_subsystem:
            return {name: float(e) for name, e in zip(self.names, energies)}
        return float(energies.sum())

    def total_energy(self):
        """Kinetic plus potential energy [eV] at ``time``."""
        return self.kinetic_energy() + self.potential_energy()

    def linear_momentum(self):
        """(3,) total linear momentum sum m_a v_a [amu Å / ASE time] of the AVI velocities."""
        return self.masses @ self._v

    def angular_momentum(self):
        """(3,) angular momentum about the origin, sum x_a(t) x m_a v_a, of the AVI velocities
        (conserved only without periodic boundaries)."""
        xr = self._state()[0]
        return np.cross(xr, self.masses[:, None] * self._v).sum(axis=0)

    @property
    def force_evaluations(self):
        """``{name: number of events}`` per subsystem so far (the t = 0 half kick included)."""
        return {name: int(c) for name, c in zip(self.names, self._j)}  # one per tick

    @property
    def n_events(self):
        """Total number of events processed."""
        return int(self._j.sum())

    def neighbor_list_builds(self):
        """``{name: builds}`` for subsystems with a neighbor list."""
        iws, _ = split_work(self._work)
        return {name: s.potential.neighbor_builds(iw) for name, s, iw in
                zip(self.names, self.subsystems, iws) if hasattr(s.potential, "neighbor_builds")}

    # --------------------------------------------------------------- checkpoints
    def save_checkpoint(self, path, overwrite=False, extra=None):
        """Write the full integrator state to ``path`` atomically (numpy .npz, no pickle)."""
        from .io.checkpoint import save

        save(self, path, overwrite=overwrite, extra=extra)

    @classmethod
    def from_checkpoint(cls, path, subsystems=None, atoms=None):
        """Rebuild a simulation from :meth:`save_checkpoint` output.

        Built-in potentials are rebuilt from their stored parameters; subsystems with other
        potentials (custom kernels, ASE calculators) must be handed back in ``subsystems`` (the
        whole list, checked against the stored one). ``atoms``, if given, must have the stored
        atom count. Continuing is bit-identical to the uninterrupted run.
        """
        from .io.checkpoint import load

        return load(cls, path, subsystems=subsystems, atoms=atoms)[0]
