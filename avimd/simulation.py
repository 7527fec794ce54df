"""The simulation: particle state, subsystems and the run/report cycle around the event loop."""

import math
import time as wallclock

import numba
import numpy as np
from ase import Atoms, units
from ase.calculators.singlepoint import SinglePointCalculator

from potentials.forcing import FORCING_TYPE, OrnsteinUhlenbeck, null_forcing
from potentials.function_table import FunctionTable
from potentials.kernel import KERNEL_SIGNATURE, KERNEL_TYPE, null_kernel
from potentials.neighbors import arm_miss_check, arm_miss_check_threads
from potentials.noise import subsystem_key
from potentials.virtual_sites import merged_sites, place_all

from . import _loop, auto_steps, clusters, compile_ahead, holonomic, schedule
from . import _threaded_steps as threaded_steps
from .device import check_device
from .errors import InputError, SimulationError, where
from .io.atomic import uninterrupted
from .subsystems import Work, grown, pack, resolve, split_work, work_from
from .system import arrays_from_atoms, at_rest, box_lengths, inverse_masses, minimum_images

#: Wall-clock time [s] the compiled loop runs before Python gets control back (Ctrl-C, progress,
#: the kinetic-energy watch): the event count of each call is sized from the rate of the last
#: ones, between MIN_EVENTS_PER_CALL and MAX_EVENTS_PER_CALL.
CALL_SECONDS = 0.1
MIN_EVENTS_PER_CALL = 64
MAX_EVENTS_PER_CALL = 1 << 24

#: Default of ``Simulation(max_displacement=...)`` [Å]: a particle drifting farther than this in
#: one event stops the run (a step far too long for its forces).
MAX_DISPLACEMENT = 5.0

#: Default of ``Simulation(runaway_factor=...)``: a run stops when the kinetic energy exceeds
#: this many times its value at the start of the run (or the kinetic energy of
#: RUNAWAY_FLOOR_K kelvin, if larger: a run started at rest).
RUNAWAY_FACTOR = 1e4
RUNAWAY_FLOOR_K = 10.0

#: Relative tolerance (of the smallest step) under which an event time counts as equal to the
#: end of a run: such an event is processed in that run, and the subsystem counts as synchronized.
from .units import TIME_TOLERANCE  # noqa: E402  (one tolerance for every module)


def _nonnegative(value, what):
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise InputError(f"run: {what} must be a number [ASE time units], got {value!r}")
    try:
        d = float(value)
    except (TypeError, ValueError):
        raise InputError(f"run: {what} must be a number, got {value!r}") from None
    if not math.isfinite(d) or d < 0.0:
        raise InputError(f"run: {what} = {value!r} must be finite and >= 0")
    return d


def _keep_centre_of_mass(subsystems, names, fixed, constraints, particles):
    """ASE's FixCom keeps the centre of mass still: the AVI does so itself, exactly, where
    every subsystem conserves linear momentum (and its initial momentum is removed), or
    scales every atom's velocity by one factor (Bussi's rescaling of all atoms keeps a zero
    momentum zero); refused by name otherwise."""
    from .diagnostics import broken_symmetries

    confined = sum(len(c.normals) for c in constraints
                   if isinstance(c, holonomic.LinearConstraints))
    keep = [k for k, (s, p) in enumerate(zip(subsystems, particles))
            if not (getattr(s.potential, "scales_velocities", False) and
                    np.unique(p).size == len(fixed))]
    why = broken_symmetries([subsystems[k] for k in keep], [names[k] for k in keep],
                            int(fixed.sum()), confined).get("linear_momentum")
    if why is not None:
        raise InputError(
            f"atoms carry ASE's FixCom, which keeps the centre of mass still; the AVI keeps it "
            f"itself where every subsystem conserves linear momentum, but here linear momentum "
            f"is {why}; remove FixCom (del atoms.constraints) or make the run conserve it "
            "(PairwiseLangevin thermostats conserve momentum)")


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


def _list(indices, most=8):
    """``[3, 7, 9]`` or ``[3, 7, ... (120 in all)]``: particle indices for a message."""
    idx = [int(i) for i in np.asarray(indices).ravel()]
    if len(idx) <= most:
        return str(idx)
    return "[" + ", ".join(map(str, idx[:most])) + f", ... ({len(idx)} in all)]"


def _has_virial(pot):
    """Whether potential ``pot`` gives a virial (:mod:`potentials.virial`)."""
    mode = getattr(pot, "virial_kind", None)
    if mode == "kernel":
        from potentials.virial import virial_function

        return virial_function(pot) is not None
    return mode is not None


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
    * velocity updates (the events of :class:`avimd.Damping`, :class:`avimd.Langevin`, any
      forcing) are not spread: the reported velocities hold every update at or before
      ``time`` and none after it. With BAOAB (a force on h, Langevin on h at phase 1/2) the
      reported velocities at multiples of h are BAOAB's full-step velocities.

    Reporting never changes the state: ``run(a); run(b)`` is bit-identical to ``run(a + b)``.
    An event whose time is within ``TIME_TOLERANCE * min(h)`` of the end of a run is processed in
    that run.

    Parameters
    ----------
    atoms : ase.Atoms
        Positions [Å], velocities (from momenta) [Å / ASE time], masses [amu], cell and pbc.
        A periodic cell may be triclinic (lower triangular); with open axes each periodic
        vector lies along its axis, or a slab (pbc=(True, True, False)) has a along x and b
        in the xy plane (:func:`potentials.cell.box_lengths`). Positions are never wrapped.
    subsystems : list of avimd.Subsystem
        The potentials with their particles and steps.
    constraints : list of avimd.BondConstraints, avimd.RigidBodies, avimd.LinearConstraints
        Constrained molecules, rigid bodies and atoms confined to planes or lines
        (:mod:`avimd.clusters`: each drifts as a whole, on its own clock). ASE's
        ``FixBondLengths``, ``FixedPlane``, ``FixedLine``, ``FixCartesian`` and ``FixScaled``
        (VASP's selective dynamics) on the atoms are
        added to them, ``FixAtoms`` freezes atoms and ``FixCom`` keeps the centre of mass;
        any other ASE constraint is refused.
    device : {"cpu", "cuda"}, optional
        Where the events run. ``"cuda"`` keeps the state on a GPU and launches each event's
        kernels there (:mod:`avimd.device`; numba-cuda, or Numba's CUDA simulator with
        ``NUMBA_ENABLE_CUDASIM=1``): HarmonicBond, HarmonicAngle, Dihedral, LennardJones, Morse
        and NonBonded (DSF, split by distance or by groups) in orthorhombic or open boxes,
        without constraints; anything else is refused by name. Reports, writers and
        checkpoints read the state copied back when ``run`` returns.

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

    def __init__(self, atoms, subsystems, *, constraints=(), max_displacement=MAX_DISPLACEMENT,
                 runaway_factor=RUNAWAY_FACTOR, device="cpu"):
        device = check_device(device)
        self._setup(atoms, subsystems, constraints, device)
        self.set_runaway_limits(max_displacement, runaway_factor)
        self._attach(device)
        self._advance(0.0)  # the half kicks at t = 0

    def _attach(self, device):
        """Move the state to ``device`` ("cuda": a :class:`avimd.device.DeviceEngine`)."""
        if check_device(device) == "cuda":
            from .device import DeviceEngine

            self._device = DeviceEngine(self)

    @property
    def device(self):
        """Where the events run: "cpu", or "cuda" (:mod:`avimd.device`)."""
        return "cpu" if self._device is None else "cuda"

    def set_runaway_limits(self, max_displacement=MAX_DISPLACEMENT,
                           runaway_factor=RUNAWAY_FACTOR):
        """How a run that blows up is detected (each limit ``None`` to switch it off).

        Parameters
        ----------
        max_displacement : float or None
            Largest distance [Å] a particle may drift in one event; farther stops the run
            before that event's forces are applied.
        runaway_factor : float or None
            Largest growth of the kinetic energy within one ``run`` call, relative to its value
            at the start of the call (or to the kinetic energy of ``RUNAWAY_FLOOR_K`` kelvin).
        """
        for value, what in ((max_displacement, "max_displacement"),
                            (runaway_factor, "runaway_factor")):
            if value is not None and (isinstance(value, bool) or not isinstance(
                    value, (int, float, np.integer, np.floating)) or not value > 0.0):
                raise InputError(f"Simulation: {what} must be a number > 0 or None, "
                                 f"got {value!r}")
        self._max_dx2 = math.inf if max_displacement is None else float(max_displacement) ** 2
        self._runaway_factor = math.inf if runaway_factor is None else float(runaway_factor)
        if self._device is not None:
            self._device.max_dx2 = self._max_dx2

    def _setup(self, atoms, subsystems, constraints=(), device="cpu"):
        """Validate and compile; the state is at t = 0 before any event."""
        if not isinstance(atoms, Atoms):
            raise InputError(f"atoms must be an ase.Atoms, got {type(atoms).__name__}")
        if len(atoms) == 0:
            raise InputError("atoms: the system has no atoms")
        fixed, from_ase, fix_com = holonomic.from_ase(atoms)
        if isinstance(constraints, (holonomic.BondConstraints, holonomic.RigidBodies,
                                    holonomic.LinearConstraints)):
            constraints = [constraints]
        try:
            constraints = from_ase + list(constraints if constraints is not None else ())
        except TypeError:
            raise InputError("constraints must be a list of avimd.BondConstraints, "
                             "avimd.RigidBodies and avimd.LinearConstraints, got "
                             f"{type(constraints).__name__}") from None
        # virtual sites (potentials.VirtualSites): massless, at rest, placed from their
        # parents; frozen as FixAtoms' atoms are (no drift, no kick, no degree of freedom)
        self._site_table = merged_sites(subsystems, len(atoms))
        sites = np.zeros(len(atoms), bool)
        sites[self._site_table[0]] = True
        self._sites = sites
        x, v, m = arrays_from_atoms(atoms, massless=sites)
        fixed_atoms = fixed.copy()  # ASE's FixAtoms alone (a wall: the momenta's notes)
        fixed |= sites
        v[fixed] = 0.0
        self._numbers = atoms.get_atomic_numbers().copy()
        # what the atoms carried besides the state (charges, tags, bonds in info...): reported
        # atoms and trajectories keep it, so their output can be fed back as input
        state = {"numbers", "positions", "momenta", "masses"}
        self._carried_arrays = {k: np.array(a) for k, a in atoms.arrays.items()
                                if k not in state}
        self._carried_info = {k: (np.array(val) if isinstance(val, np.ndarray) else val)
                              for k, val in atoms.info.items()
                              if k not in ("avimd_time", "avimd_not_conserved")}
        self._cell = atoms.get_cell().array.copy()
        self._pbc = atoms.get_pbc().copy()
        self.box = box_lengths(self._cell, self._pbc)
        self.subsystems, self.names, particles = resolve(subsystems, len(atoms), self.box)
        if fix_com:
            _keep_centre_of_mass(self.subsystems, self.names, fixed_atoms, constraints,
                                 particles)
            v = at_rest(m, v)  # as ASE's FixCom's first step makes them
        # on a cold cache the loop compiles in another process meanwhile (avimd.compile_ahead)
        # list kernels in a rectangular box ask the miss check (armed in _compiled_ready)
        self._asks_miss_check = len(self.box) == 3 and \
            any(hasattr(s.potential, "neighbor_builds") for s in self.subsystems)
        compile_ahead.start(constrained=bool(constraints), n_subsystems=len(self.subsystems),
                            device=None if device == "cpu" else device,
                            lists=self._asks_miss_check)
        for k, (s, p) in enumerate(zip(self.subsystems, particles)):
            check = getattr(s.potential, "self_check", None)  # CustomPotential(check=True)
            if check is not None:
                check(p, x, self.box, where(self.names[k], k))
        inv_m = inverse_masses(m, fixed)  # FixAtoms and sites: never kicked, never drifted
        # dt="auto": steps from the modes of the checked kernels (avimd.auto_steps)
        auto_steps.resolve(self.subsystems, self.names, particles, inv_m, x, self.box,
                           velocities=v)
        # two kernel tables: force kernels (kicks) and forcing kernels (velocity updates)
        kernels, forcings = [], []
        slots, kinds, keys = {}, [], []
        for k, s in enumerate(self.subsystems):
            forcing = s.potential.action == "velocity"
            kern = s.potential.kernel if forcing or s.potential.kernel is None else \
                s.potential.kernel_for(self.box)  # a triclinic box: the kernel's twin
            keys.append(subsystem_key(getattr(s.potential, "seed", 0), k))
            if kern is None:
                kinds.append(_loop.PYTHON)
                continue
            table = forcings if forcing else kernels
            if (forcing, id(kern)) not in slots:
                slots[(forcing, id(kern))] = len(table)
                table.append(kern)
            slot = slots[(forcing, id(kern))]
            kinds.append(_loop.forcing_kind(slot) if forcing else slot)
        # the loop's own compilation compiles the kernels it calls directly: those last, so
        # that a process compiling the loop ahead (avimd.compile_ahead) has cached them by then
        for kern in sorted(kernels, key=lambda f: _loop.direct_code(f) > 0):
            if getattr(kern, "_can_compile", False):  # (not a kernel of fixed signatures)
                kern.compile(KERNEL_SIGNATURE.args)  # (the key the loop and FunctionTable use)
        # only Python potentials (or no forcings): the loop still needs a kernel to call
        self._kernel_table = FunctionTable(kernels or [null_kernel], KERNEL_TYPE)
        self._forcing_table = FunctionTable(forcings or [null_forcing], FORCING_TYPE)
        self._kernels, self._forcings = self._kernel_table.rows, self._forcing_table.rows
        self._codes = np.array([_loop.direct_code(k) for k in self._kernel_table.functions],
                               np.int64)
        self._packed, self._work = pack(self.subsystems, self.names, particles, kinds, keys, x,
                                        self.box)
        self._python = [k for k, kind in enumerate(kinds) if kind == _loop.PYTHON]
        n, nk = len(atoms), len(self.subsystems)
        if constraints:  # x and v are put on the constraints here
            self._clusters, self._removed_dof, self._cluster_labels, self.constraints = \
                holonomic.build(constraints, x, v, m, fixed, self.box, particles)
        else:
            self._clusters, self._removed_dof, self._cluster_labels, self.constraints = \
                clusters.no_clusters(nk), 0, [], []
        self.masses = m
        self._inv_m = inv_m
        self.fixed = fixed
        #: ASE's FixCom on the atoms: the centre of mass stays still (its momentum is zero and
        #: every subsystem conserves it; set_state removes it from new velocities)
        self.fix_com = fix_com
        self._removed_dof += 3 if fix_com else 0
        self._count_thermostat_dof()
        self._x, self._v = place_all(x, self.box, self._site_table), v
        self._t_last = np.zeros(n)
        self._j = np.zeros(nk, np.int64)
        self._next_t = self._packed.phase * self._packed.h  # event 0 of each subsystem
        self._work_done = np.zeros(nk)  # each forcing's work on its particles so far [eV]
        self._queue = schedule.build(self._packed.h, self._next_t)
        self._last_e = np.zeros(nk)  # each subsystem's last event: energy and forces
        self._last_f = np.zeros((len(self._packed.part), 3))
        nmax = max(1, int(np.diff(self._packed.part_ptr).max()))
        self._xl = np.zeros((nmax, 3))
        self._fl = np.zeros((nmax, 3))
        self._ml = np.zeros(nmax)
        self._tol = TIME_TOLERANCE * float(self._packed.h.min())
        self._time = 0.0
        self._report = None
        self._failed = None  # the SimulationError that stopped the run, if one did
        self._not_conserved = None  # what the subsystems do not conserve (computed once)
        self._unkept = False  # True: the events at ``time`` did not keep their forces
        self._events_per_call = 4096  # resized to CALL_SECONDS of wall time per call
        self._max_dx2 = MAX_DISPLACEMENT ** 2
        self._runaway_factor = RUNAWAY_FACTOR
        self._device = None  # the DeviceEngine of a device="cuda" simulation
        self._slots_settled = False  # _compiled_ready's arming done

    def _count_thermostat_dof(self):
        """Put the degrees of freedom of each forcing that needs them (Bussi's rescaling,
        ``dof_column``) into its parameter row: the simulation's own where it acts on every
        atom (constraints and FixCom counted), else 3 per atom not frozen, which constrained
        atoms would make wrong (refused by name; FixCom takes such a bath on every atom
        only, :func:`_keep_centre_of_mass`). Counted again when a checkpoint restores the
        frozen atoms and FixCom (:mod:`avimd.io.checkpoint`)."""
        pk = self._packed
        for k, s in enumerate(self.subsystems):
            column = getattr(s.potential, "dof_column", None)
            if column is None:
                continue
            part = self._particles_of(k)
            label = f"{where(self.names[k], k)}: {type(s.potential).__name__}"
            if np.unique(part).size == len(self.masses):
                dof = self.degrees_of_freedom
            elif self._clusters.sub_ptr[k + 1] > self._clusters.sub_ptr[k]:
                raise InputError(f"{label} acts on {len(part)} of the {len(self.masses)} "
                                 "atoms, some of them constrained: its degrees of freedom "
                                 "are counted for all atoms only (give it every atom)")
            else:
                dof = 3 * int((~self.fixed[part]).sum())
            if dof <= 0:
                raise InputError(f"{label} has no degree of freedom to rescale (its atoms "
                                 "are all frozen)")
            pk.par[pk.par_ptr[k] + column] = float(dof)

    def __repr__(self):
        """The system and its subsystems at a glance (steps in fs)."""
        pk = self._packed
        rows = [f"  {name}: {type(s.potential).__name__}, dt = {s.dt / units.fs:g} fs"
                + (f" (phase {s.phase:g})" if s.phase else "")
                + f", {pk.part_ptr[k + 1] - pk.part_ptr[k]} particles"
                for k, (name, s) in enumerate(zip(self.names, self.subsystems))]
        held = len(self.constraints)
        extra = f", {held} constraint set{'s' if held != 1 else ''}" if held else ""
        k = len(self.subsystems)
        return (f"Simulation({self.n_atoms} atoms, t = {self.time / units.fs:g} fs, "
                f"{self.device}{extra}, {k} subsystem{'s' if k != 1 else ''}:\n"
                + "\n".join(rows) + ")")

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
        writers = list(writers) if writers is not None else []
        for w in writers:  # before anything runs
            if not (getattr(w, "sim", None) is self or hasattr(w, "write") or callable(w)):
                raise InputError(f"run: writer {w!r} has no write() method and is not callable")
        if interval is None:
            self._advance(self._time + d)
            _write_all(writers, self)
            return
        every = _nonnegative(interval, "interval")
        if every <= 0.0:
            raise InputError(f"run: interval = {interval!r} must be > 0")
        start, n_out = self._time, int(math.floor(d / every + TIME_TOLERANCE))
        for i in range(1, n_out + 1):
            self._advance(start + i * every)
            _write_all(writers, self)
        if self._time < start + d - self._tol:
            self._advance(start + d)
            _write_all(writers, self)

    @property
    def failed(self):
        """The :class:`~avimd.SimulationError` that stopped this simulation, or None.

        A failed simulation can still be reported and checkpointed (its state is the one just
        before the failing event), but every later :meth:`run` raises."""
        return self._failed

    def _advance(self, t_end):
        if self._failed is not None:
            raise SimulationError(f"this simulation stopped at t = {self._time / units.fs:.6g} fs "
                                  f"after an error and cannot run on: {self._failed}; build a "
                                  "new one (or load a checkpoint)", time=self._failed.time,
                                  subsystem=self._failed.subsystem,
                                  particle=self._failed.particle)
        t_stop = t_end + self._tol
        limit = 2.0 ** 62 / self._queue.inv_width[0]  # the queue's bucket indices are int64
        if t_stop >= limit:
            raise InputError(f"run: t = {t_end / units.fs:.6g} fs is beyond the longest run "
                             f"the event queue can hold for these steps, "
                             f"{limit / units.fs:.3g} fs")
        # the kinetic-energy watch (not for the t = 0 half kicks: nothing is integrated yet)
        ke_limit = self._runaway_factor * max(self._kinetic_avi(), 1.5 * self.n_atoms *
                                              units.kB * RUNAWAY_FLOOR_K) if t_end > 0 else \
            math.inf
        try:
            if self._device is not None:  # the device's rounds
                self._device.advance(self, t_stop, ke_limit)
            else:
                self._advance_compiled(t_end, t_stop, ke_limit)
        except SimulationError as err:  # a Python potential's, or one of the above
            if self._failed is None:
                self._fail(err)
            raise
        except KeyboardInterrupt:
            # stop at the last event processed: the state is consistent there, and a later run
            # continues the same event sequence
            self._time = max(self._time, self._last_event_time())
            self._report = None
            self._unkept = True  # the last events ran before t_keep: their forces were not kept
            raise
        self._time = t_end
        self._report = None
        self._unkept = self._device is not None  # the device keeps no event's forces

    def _compiled_ready(self):
        """Before the loop or the report's evaluation calls the kernels: arm the slots the
        compiled code calls through (:func:`potentials.linkage.deferred`) and wait for the
        second process of a cold first run (the loop may be compiling there,
        avimd.compile_ahead). The list kernels of a rectangular box get the miss check
        (:func:`potentials.neighbors.arm_miss_check`: compiled here first unless that process
        has claimed it, then loaded from the cache after the wait; a threaded list kernel
        also gets its threaded twin, :func:`potentials.neighbors.arm_miss_check_threads`); a
        threaded kernel over at
        least ``_threaded_steps.MIN_PARTICLES`` particles, with more than one Numba thread,
        gets the loop's drift and kick on the threads (:mod:`avimd._threaded_steps`)."""
        settle = not self._slots_settled and self._device is None
        lists = settle and self._asks_miss_check
        if lists and compile_ahead.claim(compile_ahead.MISS_CHECK):
            arm_miss_check()
        if settle and compile_ahead.running():
            self._compile_report()
        compile_ahead.join()
        if lists:
            arm_miss_check()  # (a no-op if done above)
        if lists and any(getattr(s.potential, "threads", False) is True
                         for s in self.subsystems):
            arm_miss_check_threads()
        if settle and numba.get_num_threads() > 1:
            counts = np.diff(self._packed.part_ptr)
            if any(getattr(s.potential, "threads", False) is True and
                   n >= threaded_steps.MIN_PARTICLES for s, n in zip(self.subsystems, counts)):
                threaded_steps.arm()
        self._slots_settled = True

    def _advance_compiled(self, t_end, t_stop, ke_limit):
        """The compiled event loop's calls up to t_stop (see :meth:`_advance`)."""
        self._compiled_ready()
        while True:
            n_call = self._events_per_call
            start = wallclock.perf_counter()
            try:
                # a Ctrl-C while Numba unboxes the arguments would surface as a TypeError
                # from inside the call: it is held until the call returns (<= ~0.1 s)
                with uninterrupted():
                    status, k, a, done = _loop.run_events(
                        self._kernels, self._forcings, self._codes, self._packed,
                        self._work, self._x, self._v, self._t_last, self._inv_m, self._j,
                        self._next_t, self._queue,
                        self._clusters if self._clusters.kind.size else None, self._xl,
                        self._fl, self._ml,
                        self._last_e, self._last_f, self._work_done, t_end - self._tol,
                        t_stop, n_call, self._max_dx2)
            except Exception as err:  # raised in a kernel: the queue lost that subsystem
                raise self._fail(self._kernel_exception(err)) from err
            if status == _loop.PAUSED:
                wall = wallclock.perf_counter() - start
                rate = done / max(wall, 1e-6)
                self._events_per_call = int(min(max(rate * CALL_SECONDS, MIN_EVENTS_PER_CALL),
                                                MAX_EVENTS_PER_CALL))
            if math.isfinite(ke_limit) and done and self._kinetic_avi() > ke_limit:
                raise self._fail(self._runaway_energy(ke_limit))
            if status == _loop.DONE:
                break
            if status == _loop.PAUSED:
                continue
            if status == _loop.OVERFLOW:  # the event is retried with a larger workspace
                self._grow(k)
            elif status == _loop.PYTHON_EVENT:
                self._python_event(k)
            elif status == _loop.RUNAWAY:
                raise self._fail(self._runaway_drift(k, a))
            elif status == _loop.CONSTRAINT:
                raise self._fail(self._constraint_failure(k, a))
            else:
                raise self._fail(self._nonfinite(k, a, self._next_t[k]))

    def _last_event_time(self):
        ticked = self._j > 0
        pk = self._packed
        return float(((self._j[ticked] - 1 + pk.phase[ticked]) * pk.h[ticked]).max()) if \
            ticked.any() else 0.0

    def _kinetic_avi(self):
        return 0.5 * float(np.einsum("a,ad,ad->", self.masses, self._v, self._v))

    def _fail(self, err):
        """Mark the simulation failed (every later run raises ``err``); its reported time is
        its last event's, where the state is consistent."""
        self._failed = err
        self._time = max(self._time, self._last_event_time())
        self._report = None
        self._unkept = True
        return err

    def _earliest(self):
        """The subsystem with the earliest pending event (the (t, k) order of the queue)."""
        return int(np.lexsort((np.arange(len(self._next_t)), self._next_t))[0])

    def _kernel_exception(self, err):
        # the failing subsystem was taken off the queue; its key is still in next_t, so a
        # rebuilt queue is the one before the failing event
        self._queue = schedule.build(self._packed.h, self._next_t)
        k = self._earliest()
        t = float(self._next_t[k])
        part = self._particles_of(k)
        return SimulationError(
            f"{where(self.names[k], k)} failed at t = {t / units.fs:.6g} fs (event "
            f"{self._j[k]} of that subsystem, on its {len(part)} particles "
            f"{_list(part)}): {type(err).__name__}: {err}", time=t, subsystem=self.names[k],
            particle=None)

    def _particles_of(self, k):
        return self._packed.part[self._packed.part_ptr[k]:self._packed.part_ptr[k + 1]]

    def _nonfinite(self, k, a, t):
        part = self._particles_of(k)
        bad = part[~np.isfinite(self._fl[:len(part)]).all(axis=1)]
        velocity = self._packed.kinds[k] <= _loop.FORCING
        if bad.size:
            what = (f"non-finite velocities of particles {_list(bad)}" if velocity else
                    f"a non-finite force on particles {_list(bad)}")
        else:
            what = "a non-finite energy"
        close = self._closest_pair(part)
        hint = (f" (particles {close[0]} and {close[1]} are {close[2]:.3g} Å apart)"
                if close is not None and close[2] < 0.5 else "")
        return SimulationError(
            f"{where(self.names[k], k)} produced {what} at t = {t / units.fs:.6g} fs (event "
            f"{self._j[k]} of that subsystem){hint}: the run stopped before applying it (step "
            "too large, overlapping atoms or bad parameters?)",
            time=float(t), subsystem=self.names[k],
            particle=int(bad[0]) if bad.size else (int(a) if a >= 0 else None))

    def _closest_pair(self, part):
        """(a, b, distance [Å]) of the closest pair among ``part`` (minimum image), if small."""
        if len(part) < 2 or len(part) > 4000:
            return None
        x = self._x[part]
        with np.errstate(all="ignore"):  # a blown-up state may overflow here
            d = minimum_images(x[:, None, :] - x[None, :, :], self.box)
            r = np.sqrt((d * d).sum(-1))
        r[~np.isfinite(r)] = np.inf
        r[np.diag_indices(len(part))] = np.inf
        i, j = np.unravel_index(np.argmin(r), r.shape)
        return int(part[min(i, j)]), int(part[max(i, j)]), float(r[i, j])

    def _steps_on(self, a):
        """``[(h, k)]`` of the subsystems acting on particle a, longest step first."""
        pk = self._packed
        on = [k for k in range(len(self.subsystems))
              if a in pk.part[pk.part_ptr[k]:pk.part_ptr[k + 1]]]
        return sorted(((float(pk.h[k]), k) for k in on), reverse=True)

    def _runaway_drift(self, k, a):
        t = float(self._next_t[k])
        limit = math.sqrt(self._max_dx2)
        speed = float(np.linalg.norm(self._v[a]))
        steps = self._steps_on(a)
        h, kl = steps[0]
        return SimulationError(
            f"run blown up: particle {a} drifted more than {limit:g} Å in one event of "
            f"{where(self.names[k], k)} at t = {t / units.fs:.6g} fs (speed {speed / units.fs:.3g}"
            f" Å/fs); the step of {where(self.names[kl], kl)}, {h / units.fs:g} fs, is probably "
            "too long (the longest acting on it). Raise the limit with "
            "Simulation(max_displacement=...) if such moves are real.",
            time=t, subsystem=self.names[k], particle=int(a))

    def _runaway_energy(self, ke_limit):
        ke = self._kinetic_avi()
        t = self._last_event_time()
        k = int(np.argmax(self._packed.h))
        a = int(np.argmax(np.einsum("ad,ad->a", self._v, self._v) * self.masses))
        return SimulationError(
            f"run blown up: the kinetic energy reached {ke:.4g} eV by t = {t / units.fs:.6g} fs, "
            f"more than {self._runaway_factor:g} times its value at the start of the run "
            f"(limit {ke_limit:.4g} eV; fastest particle {a}); a step is probably too long, "
            f"most likely the longest, {where(self.names[k], k)} at "
            f"{self._packed.h[k] / units.fs:g} fs. Raise the limit with "
            "Simulation(runaway_factor=...) if the heating is real.",
            time=t, subsystem=self.names[k], particle=a)

    def _constraint_failure(self, k, a):
        t = float(self._next_t[k])
        owner = self._cluster_of(a)
        return SimulationError(
            f"{self._cluster_labels[owner]} could not be drifted to t = {t / units.fs:.6g} fs "
            f"for an event of {where(self.names[k], k)}: the projection onto its constraints "
            "did not converge (a bond turned by 90 degrees or more in one drift: a step far "
            "too long, or overlapping atoms); the run stopped before that event",
            time=t, subsystem=self.names[k], particle=int(a))

    def _cluster_of(self, a):
        cl = self._clusters
        place = int(np.flatnonzero(cl.atoms == a)[0])
        return int(np.searchsorted(cl.atom_ptr, place, side="right") - 1)

    def _grow(self, k):
        """Enlarge subsystem k's workspace after a kernel overflow (the event is then retried)."""
        self._work = grown(self._work, k, self.subsystems[k].potential)

    def _python_event(self, k):
        """An event of a Python potential (ASE calculator): drift, evaluate, kick, reschedule."""
        t = float(self._next_t[k])
        status, a = _loop.drift_clusters(self._clusters, self._packed, k, t, self._x, self._v,
                                         self._t_last, self._inv_m, self._max_dx2) if \
            self._clusters.kind.size else (_loop.DONE, -1)
        if status == _loop.RUNAWAY:
            raise self._fail(self._runaway_drift(k, a))
        if status == _loop.CONSTRAINT:
            raise self._fail(self._constraint_failure(k, a))
        n, far = _loop.drift(self._packed, k, t, self._x, self._v, self._t_last, self._xl,
                             self._fl, self._max_dx2)
        if far >= 0:
            raise self._fail(self._runaway_drift(k, far))
        energy, forces = self._python_energy_forces(k, self._xl[:n])
        self._fl[:n] = forces
        bad = _loop.kick(self._packed, k, self._v, self._inv_m, self._j, self._fl, n)
        if bad >= 0 or not math.isfinite(energy):
            raise self._fail(self._nonfinite(k, bad, t))
        if self._clusters.kind.size:
            _loop.project_clusters(self._clusters, self._packed, k, self._x, self._v,
                                   self._inv_m)
        _loop.keep(self._packed, k, energy, self._fl, n, self._last_e, self._last_f)
        _loop.reschedule(self._packed, k, self._j, self._next_t, self._queue)

    def _python_energy_forces(self, k, positions):
        pot = self.subsystems[k].potential
        part = self._packed.part[self._packed.part_ptr[k]:self._packed.part_ptr[k + 1]]
        try:
            energy, forces = pot.python_energy_forces(np.array(positions), part, self)
        except Exception as err:
            raise SimulationError(f"{where(self.names[k], k)}: Python potential failed at "
                                  f"t = {self._next_t[k] / units.fs:.6g} fs: {err}",
                                  time=float(self._next_t[k]), subsystem=self.names[k]) from err
        forces = np.asarray(forces, dtype=np.float64)
        if forces.shape != (len(part), 3):
            raise SimulationError(f"{where(self.names[k], k)}: Python potential returned forces "
                                  f"of shape {forces.shape}, expected {(len(part), 3)}",
                                  subsystem=self.names[k])
        return float(energy), forces

    def set_state(self, positions=None, velocities=None):
        """Replace the synchronized positions [Å] and/or velocities [Å / ASE time] at
        ``time`` (what an ASE observer does between steps: rescaling momenta, moving an atom).

        The integrator is re-initialised from the new state: every particle's clock is set to
        ``time`` and the AVI velocities are chosen so that the reported velocities are exactly
        the ones given, with each subsystem's pending half impulse recomputed from the forces
        at the new positions. At a sync point (a time that is a multiple of every step) this is
        exactly velocity Verlet restarted from the new state. Frozen atoms (FixAtoms) keep
        zero velocity. Either argument left out keeps the current value.
        """
        from .system import check_finite, check_kinetic

        xr, vr, _, _ = self._state()
        x_new = xr if positions is None else self._per_atom(positions, "positions")
        v_new = vr if velocities is None else self._per_atom(velocities, "velocities")
        check_finite(x_new, "position")
        check_finite(v_new, "velocity")
        check_kinetic(self.masses, v_new)
        v_new = v_new.copy()
        v_new[self.fixed] = 0.0
        if self.fix_com:  # as ASE's FixCom does to new momenta
            v_new = at_rest(self.masses, v_new)
        x_old, v_old, t_old = self._x.copy(), self._v.copy(), self._t_last.copy()
        unkept_old = self._unkept
        cl = self._clusters
        bodies_old = tuple(a.copy() for a in (cl.com, cl.vcom, cl.quat, cl.ang))
        self._x[...] = x_new
        self._t_last[...] = self._time
        self._unkept = True  # the kept forces belong to the old positions
        self._report = None
        try:
            if positions is not None and self._clusters.kind.size:
                holonomic.refit(self._clusters, self._x, self.masses, self._inv_m, self.box,
                                self._cluster_labels)
            _, v_reported, _, _ = self._state()
        except Exception:
            self._x[...], self._v[...], self._t_last[...] = x_old, v_old, t_old
            for a, a0 in zip((cl.com, cl.vcom, cl.quat, cl.ang), bodies_old):
                a[...] = a0
            self._unkept = unkept_old
            self._report = None
            raise
        self._v += v_new - v_reported  # so that the reported velocities are v_new
        if self._clusters.kind.size:  # (their tangent part, for constrained atoms)
            clusters.project_all(self._clusters, self._x, self._v, self._inv_m, self.box)
        self._report = None
        self._restart_forcings()
        if self._device is not None:
            self._device.upload_state(self)

    def _restart_forcings(self):
        """Forcings whose workspace remembers the old state (Damping's previous positions)
        start afresh from the new one."""
        pk = self._packed
        forcing = [k for k in range(len(self.subsystems)) if pk.kinds[k] <= _loop.FORCING]
        if not forcing:
            return
        iws, fws = split_work(self._work)
        for k in forcing:
            iws[k], fws[k] = self.subsystems[k].potential.restarted(iws[k], fws[k])
        self._work = work_from(iws, fws)

    def set_positions(self, positions):
        """:meth:`set_state` with new positions [Å] only."""
        self.set_state(positions=positions)

    def set_velocities(self, velocities):
        """:meth:`set_state` with new velocities [Å / ASE time] only."""
        self.set_state(velocities=velocities)

    def _per_atom(self, values, what):
        try:
            a = np.array(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"set_state: {what} must be a numeric (n, 3) array") from None
        if a.shape != (self.n_atoms, 3):
            raise InputError(f"set_state: {what} must have shape {(self.n_atoms, 3)}, "
                             f"got {a.shape}")
        return a

    # ---------------------------------------------------------------- reporting
    def _state(self):
        """(positions, velocities, forces, per-subsystem energies) at ``time``, cached."""
        if self._report is not None:
            return self._report
        self._compiled_ready()
        xr = _loop.positions_at(self._x, self._v, self._t_last, self._time, self._tol)
        cl = self._clusters
        vb = self._v  # the velocities the positions at ``time`` moved with
        if cl.kind.size:  # clusters on their constrained flights to ``time``
            vb = self._v.copy()
            com_t, quat_t = np.empty_like(cl.com), np.empty_like(cl.quat)
            c = clusters.synchronized_paths(cl, self._x, self._v, self._t_last, self._time,
                                            self._tol, self._inv_m, self.box, xr, vb, com_t,
                                            quat_t)
            if c >= 0:
                raise SimulationError(f"{self._cluster_labels[c]} could not be drifted to "
                                      f"t = {self._time / units.fs:.6g} fs for a report: the "
                                      "projection onto its constraints did not converge",
                                      time=self._time)
        place_all(xr, self.box, self._site_table)  # the sites where their parents are now
        pk = self._packed
        nk = len(self.subsystems)
        # subsystems that ticked at this time reuse their event's energy and forces
        stale = ~_loop.ticked_at(pk.h, pk.phase, self._j, self._time, self._tol) | self._unkept
        compiled_stale = bool((stale & (pk.kinds >= 0)).any())
        # a fresh evaluation must not touch the run's neighbor lists: it gets copies (a device
        # run's lists are on the device: the host ones serve reports only)
        work = Work(*(a.copy() for a in self._work)) if compiled_stale and \
            self._device is None else self._work
        while True:
            energies = np.zeros(nk)
            forces = np.zeros_like(xr)
            dv = np.zeros_like(xr)
            try:
                with uninterrupted():  # as for run_events: Ctrl-C waits for the call
                    k = _loop.evaluate(self._kernels, pk, work, xr, self._inv_m, self._j,
                                       self._time, self._tol, stale, self._last_e,
                                       self._last_f, energies, forces, dv, self._xl, self._fl)
            except Exception as err:  # raised in a kernel: nothing of the run was changed
                raise SimulationError(f"evaluating the state at t = {self._time / units.fs:.6g} "
                                      f"fs failed in a kernel: {type(err).__name__}: {err}",
                                      time=self._time) from err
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
            c = _loop.smear_weight(pk.h[k], pk.phase[k], self._j[k], self._time, self._tol)
            dv[part] += c * f * self._inv_m[part, None]
        vr = vb - dv
        if cl.kind.size:  # synchronized velocities are tangent to the constraints
            clusters.synchronized_velocities(cl, xr, vr, self._inv_m, self.box, com_t, quat_t)
        self._report = (xr, vr, forces, energies)
        self._moved_with = vb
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
        SinglePointCalculator holding the potential energy and forces, and everything else the
        input atoms carried (charges, tags, ``info`` such as bonds and angles); the time
        [ASE time units] is in ``info["avimd_time"]``."""
        xr, vr, forces, energies = self._state()
        atoms = Atoms(numbers=self._numbers, positions=xr, cell=self._cell, pbc=self._pbc,
                      masses=self.masses)
        for key, value in getattr(self, "_carried_arrays", {}).items():
            atoms.arrays[key] = value.copy()
        atoms.info.update({k: (v.copy() if isinstance(v, np.ndarray) else v)
                           for k, v in getattr(self, "_carried_info", {}).items()})
        atoms.set_velocities(vr)
        atoms.info["avimd_time"] = self._time
        if self.not_conserved:  # for avimd check on a trajectory of these frames
            import json

            atoms.info["avimd_not_conserved"] = json.dumps(self.not_conserved)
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

    @property
    def degrees_of_freedom(self):
        """3 N over the N atoms not frozen, less what the constraints remove: one per
        independent bond constraint, 3 n - 6 per rigid body of n atoms (3 n - 5 if linear),
        3 for ASE's FixCom. The centre of mass is counted otherwise (as ASE's
        ``Atoms.get_temperature`` does)."""
        return 3 * int((~self.fixed).sum()) - self._removed_dof

    def temperature(self, kinetic_energy=None):
        """Kinetic temperature [K], 2 KE / (k_B dof) with dof the :attr:`degrees_of_freedom`
        (constraints and frozen atoms removed, centre of mass included), of the synchronized
        velocities or of the kinetic energies [eV] given (a number or an array of samples);
        0 when nothing can move."""
        ke = self.kinetic_energy() if kinetic_energy is None else np.asarray(kinetic_energy)
        dof = self.degrees_of_freedom
        return 2.0 * ke / (dof * units.kB) if dof else 0.0 * ke

    def thermostat_temperature(self, name=None):
        """Kinetic temperature [K] of a Langevin thermostat's particles right after its last
        event, 2 KE / (3 N k_B) over its N particles not frozen: the velocities the exact OU
        update leaves, BAOAB's midpoint ones, which OpenMM's LangevinMiddleIntegrator reports.

        For a harmonic mode these are thermal at any stable step, while the synchronized
        (full-step) velocities of :meth:`temperature` read (1 - h^2 w^2 / 4) of it: flexible
        water under BAOAB at 1 fs reads about 9 K cold from its O-H stretches. ``name`` picks
        the thermostat (needed when there are several). NaN before its first event and after
        :meth:`set_state`."""
        baths = [k for k, s in enumerate(self.subsystems)
                 if isinstance(s.potential, OrnsteinUhlenbeck)]
        names = [self.names[k] for k in baths]
        if not baths:
            raise InputError("thermostat_temperature: no Langevin subsystem")
        if name is None and len(baths) > 1:
            raise InputError(f"thermostat_temperature: {len(baths)} Langevin subsystems "
                             f"({', '.join(names)}); name one")
        if name is not None and name not in names:
            raise InputError(f"thermostat_temperature: no Langevin subsystem named {name!r} "
                             f"(there are: {', '.join(names)})")
        k = baths[0] if name is None else baths[names.index(name)]
        pk = self._packed
        if self._clusters.sub_ptr[k + 1] > self._clusters.sub_ptr[k]:
            raise InputError(f"thermostat_temperature: {where(self.names[k], k)} acts on "
                             "constrained atoms, whose velocities are projected after its "
                             "update; use temperature() (it counts the constraints)")
        _, fws = split_work(self._work)
        ke = self.subsystems[k].potential.kinetic_energy_after_update(fws[k])
        part = pk.part[pk.part_ptr[k]:pk.part_ptr[k + 1]]
        dof = 3 * int((self._inv_m[part] > 0).sum())
        return math.nan if ke is None or dof == 0 else 2.0 * ke / (dof * units.kB)

    def pressure_unavailable(self):
        """Why :meth:`pressure` cannot be computed here (a sentence), or None when it can: it
        needs a box periodic on all three axes and a virial from every potential."""
        if not (self.box[:3] > 0).all():
            return "the box is not periodic on all three axes"
        return self.virial_unavailable()

    def virial_unavailable(self, exclude=()):
        """Why :meth:`virial` cannot be computed here (a sentence naming the subsystem), or
        None when every force subsystem (but those named in ``exclude``) has a virial (in any
        box: with open axes, the stress ASE's convention makes of it divides by the cell's
        volume)."""
        for k, sub in enumerate(self.subsystems):
            pot = sub.potential
            if pot.action == "kick" and not _has_virial(pot) and self.names[k] not in exclude:
                reason = pot.no_virial_reason or "it has no virial"
                return f"{where(self.names[k], k)} ({type(pot).__name__}) has no virial: {reason}"
        return None

    def virial(self, exclude=()):
        """(3, 3) virial W [eV] of all the potentials at ``time``, the sum over subsystems of
        -dV/d(strain) (:mod:`potentials.virial`), on fresh workspaces (the run is left
        untouched); the subsystems named in ``exclude`` left out. Forcings (thermostats,
        friction) have none."""
        return self._virial(exclude)[0]

    def _compile_report(self):
        """While a cold run waits for its second process (avimd.compile_ahead), compile what
        it will call after the wait: the functions of a Python subsystem's events
        (:meth:`_python_event`: PME's reciprocal part, an ASE calculator), compiled for the
        arguments they get there, and the virial functions of the pressure, by a trial
        evaluation on copies of the workspaces (its result dropped; an ASE calculator's stress
        left to the report). On villin with PME 11 s of compilation after a 13-s wait. It never
        fails a run (what goes wrong is the run's or the report's to say)."""
        try:
            if (self._packed.kinds == _loop.PYTHON).any():
                p, x, v = self._packed, self._x, self._v
                events = [(_loop.drift, (p, 0, 0.0, x, v, self._t_last, self._xl, self._fl,
                                         self._max_dx2)),
                          (_loop.kick, (p, 0, v, self._inv_m, self._j, self._fl, 0)),
                          (_loop.keep, (p, 0, 0.0, self._fl, 0, self._last_e, self._last_f)),
                          (_loop.reschedule, (p, 0, self._j, self._next_t, self._queue))]
                if self._clusters.kind.size:
                    cl = self._clusters
                    events += [(_loop.drift_clusters, (cl, p, 0, 0.0, x, v, self._t_last,
                                                       self._inv_m, self._max_dx2)),
                               (_loop.project_clusters, (cl, p, 0, x, v, self._inv_m))]
                for function, args in events:
                    function.compile(tuple(numba.typeof(a) for a in args))
            if self.pressure_unavailable() is None:
                self._virial_at(np.ascontiguousarray(self._x), compiled_only=True)
        except Exception:  # noqa: BLE001 - a warm-up: the run and report raise what they must
            pass

    def _virial(self, exclude=()):
        why = self.virial_unavailable(exclude)
        if why is not None:
            raise InputError(f"virial: {why}")
        return self._virial_at(self._state()[0], exclude=exclude)

    def _virial_at(self, xr, compiled_only=False, exclude=()):
        """(virial, forces) of every force subsystem at positions ``xr`` (but those named in
        ``exclude``), on copies of the run's workspaces; with ``compiled_only`` the Python
        potentials whose virial is not compiled (an ASE calculator's stress) are left out."""
        from potentials.virial import virial_on_arrays

        pk = self._packed
        w, forces = np.zeros((3, 3)), np.zeros_like(xr)
        iws, fws = split_work(self._work)  # copies: the run's lists stay as they are
        for k, sub in enumerate(self.subsystems):
            pot = sub.potential
            if pot.action != "kick" or self.names[k] in exclude:
                continue
            part = pk.part[pk.part_ptr[k]:pk.part_ptr[k + 1]]
            if compiled_only and hasattr(pot, "python_virial"):
                continue
            try:
                if hasattr(pot, "python_virial"):
                    f, wk = pot.python_virial(np.array(xr[part]), part, self)
                elif pot.kernel is None:  # PME: evaluated in Python
                    _, f, wk = pot.evaluate_virial(xr, self.box, part)
                    f = f[part]
                else:  # the run's own kernel arrays and (copied) list: no fresh build
                    i0, p0 = pk.idx_ptr[k], pk.par_ptr[k]
                    idx = pk.idx[i0:i0 + pk.idx_rows[k] * pk.idx_cols[k]].reshape(
                        pk.idx_rows[k], pk.idx_cols[k])
                    params = pk.par[p0:p0 + pk.par_rows[k] * pk.par_cols[k]].reshape(
                        pk.par_rows[k], pk.par_cols[k])
                    _, f, wk = virial_on_arrays(pot, np.ascontiguousarray(xr[part]),
                                                self.box, idx, params, iws[k], fws[k])
                forces[part] += f
            except InputError:
                raise
            except Exception as err:
                raise SimulationError(f"{where(self.names[k], k)}: its virial failed at "
                                      f"t = {self._time / units.fs:.6g} fs: "
                                      f"{type(err).__name__}: {err}", time=self._time,
                                      subsystem=self.names[k]) from err
            w += wk
        return w, forces

    @property
    def molecular_pressure(self):
        """True when :meth:`pressure` is the molecular one (there are constrained clusters)."""
        return bool(self._clusters.kind.size)

    def pressure(self, tensor=False):
        """Pressure [eV/Å³; divide by ``ase.units.bar`` for bar] at ``time``:
        P = (2 K + tr W) / (3 V) from the synchronized velocities' kinetic energy K, the
        :meth:`virial` W and the box volume V; with ``tensor``, the (3, 3)
        (sum m v v^T + W) / V.

        With constraints or rigid bodies this is the molecular pressure: each constrained
        cluster counts as one particle at its centre of mass (its kinetic energy that of the
        centre, its virial less sum (x_i - R) F_i over its atoms), so the constraint forces,
        internal to the clusters, drop out. Its average equals the atomic pressure's (Ciccotti
        and Ryckaert 1986); instantaneous values differ."""
        why = self.pressure_unavailable()
        if why is not None:
            raise InputError(f"pressure: {why}")
        w, forces = self._virial()
        xr, vr = self._state()[:2]
        m = self.masses
        kin = np.einsum("a,ap,aq->pq", m, vr, vr)
        cl = self._clusters
        for c in range(len(cl.kind)):
            atoms = cl.atoms[cl.atom_ptr[c]:cl.atom_ptr[c + 1]]
            mc = m[atoms]
            u = xr[atoms] - xr[atoms[0]]
            minimum_images(u, self.box)
            r = mc @ u / mc.sum()
            vc = mc @ vr[atoms] / mc.sum()
            kin -= np.einsum("a,ap,aq->pq", mc, vr[atoms], vr[atoms])
            kin += mc.sum() * np.outer(vc, vc)
            w -= (u - r).T @ forces[atoms]
        p = (kin + w) / float(np.prod(self.box[:3]))  # a_x b_y c_z
        return p if tensor else float(np.trace(p)) / 3.0

    def total_energy(self):
        """Kinetic plus potential energy [eV] at ``time``."""
        return self.kinetic_energy() + self.potential_energy()

    def linear_momentum(self):
        """(3,) total linear momentum sum m_a v_a [amu Å / ASE time] of the AVI velocities.
        (Not conserved when atoms are frozen with FixAtoms: their reaction force is missing.)"""
        return self.masses @ self._v

    def angular_momentum(self):
        """(3,) angular momentum about the origin, sum x_a(t) x m_a v_a, of the AVI velocities
        (conserved only without periodic boundaries). A constrained molecule or rigid body
        whose clock is behind ``time`` counts with the velocities of its free flight to
        ``time`` (for a free particle: its own)."""
        xr = self._state()[0]
        return np.cross(xr, self.masses[:, None] * self._moved_with).sum(axis=0)

    @property
    def force_evaluations(self):
        """``{name: number of events}`` per subsystem so far (the t = 0 half kick included)."""
        return {name: int(c) for name, c in zip(self.names, self._j)}  # one per tick

    @property
    def not_conserved(self):
        """``{quantity: reason}`` for the momenta and energy this simulation does not conserve
        (an external field, a thermostat, atoms held by FixAtoms), as ``avimd check`` reports
        them."""
        from .diagnostics import broken_symmetries

        if self._not_conserved is None:
            self._not_conserved = broken_symmetries(
                self.subsystems, self.names, int((self.fixed & ~self._sites).sum()),
                int((self._clusters.kind == clusters.LINEAR).sum()))
        return self._not_conserved

    @property
    def state(self):
        """The integrator's raw state (:class:`avimd.state.State`: positions at each
        particle's clock, AVI velocities, clocks, tick counts, pending event times, random
        keys, forcing work), as read-only views."""
        from .state import State, read_only

        return State(self._time, read_only(self._x), read_only(self._v),
                     read_only(self._t_last), read_only(self._j), read_only(self._next_t),
                     read_only(self._packed.key), read_only(self._work_done))

    def forcing_work(self):
        """``{name: work [eV]}``: what each forcing subsystem (friction, thermostat) has done
        on its particles' kinetic energy since t = 0 (a thermostat's heat with the opposite
        sign). With only Damping, ``total_energy() - sum(forcing_work().values())`` is
        conserved as the energy of a conservative run is."""
        pk = self._packed
        return {name: float(w) for k, (name, w) in enumerate(zip(self.names, self._work_done))
                if pk.kinds[k] <= _loop.FORCING}

    @property
    def n_events(self):
        """Total number of events processed."""
        return int(self._j.sum())

    def neighbor_list_builds(self):
        """``{name: builds}`` for subsystems with a neighbor list."""
        if self._device is not None:
            return {self.names[k]: b for k, b in self._device.neighbor_builds().items()}
        iws, _ = split_work(self._work)
        return {name: s.potential.neighbor_builds(iw) for name, s, iw in
                zip(self.names, self.subsystems, iws) if hasattr(s.potential, "neighbor_builds")}

    # --------------------------------------------------------------- checkpoints
    def save_checkpoint(self, path, overwrite=False, extra=None):
        """Write the full integrator state to ``path`` atomically (numpy .npz, no pickle)."""
        from .io.checkpoint import save

        save(self, path, overwrite=overwrite, extra=extra)

    @classmethod
    def from_checkpoint(cls, path, subsystems=None, atoms=None, device="cpu"):
        """Rebuild a simulation from :meth:`save_checkpoint` output.

        Built-in potentials are rebuilt from their stored parameters; subsystems with other
        potentials (custom kernels, ASE calculators) must be handed back in ``subsystems`` (the
        whole list, checked against the stored one). ``atoms``, if given, must have the stored
        atom count. Continuing is bit-identical to the uninterrupted run (on the same device;
        a checkpoint of a ``device="cuda"`` run continues on the CPU and back, ``device``).
        """
        from .io.checkpoint import load

        device = check_device(device)
        sim = load(cls, path, subsystems=subsystems, atoms=atoms)[0]
        sim._attach(device)
        return sim
