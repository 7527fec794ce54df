"""The AVI as an ASE :class:`~ase.md.md.MolecularDynamics`."""

import numpy as np
from ase import units
from ase.calculators.calculator import PropertyNotImplementedError
from ase.calculators.singlepoint import SinglePointCalculator
from ase.md.md import MolecularDynamics

from potentials.base import flag, number
from potentials.forcing import Forcing

from .errors import InputError
from .io.h5md import H5MDWriter
from .io.paths import check_distinct, check_format_name, check_output_path, is_path
from .simulation import Simulation
from .subsystems import Subsystem
from .system import (kinetic_energy_of, refuse_frame_dependent, standard_frame_rotation,
                     stress_from_virial, turned)


class AVI(MolecularDynamics):
    """Asynchronous variational integrator with ASE's MD interface.

    One ASE step advances simulated time by ``timestep`` (the reporting interval); every event
    inside it is processed by the compiled loop. After each step the atoms hold the synchronized
    positions and momenta, and ``atoms.calc`` is a SinglePointCalculator with the energy and
    forces at that time, so ``MDLogger``, ``Trajectory`` and observers need no extra force
    evaluation; it gives the stress [eV/Å³] on request (``MDLogger(..., stress=True)``,
    ``atoms.get_stress()``: one extra evaluation of every potential's virial,
    :class:`PublishedState`).

    Parameters
    ----------
    atoms : ase.Atoms
        The system; with ``subsystems=None`` its calculator is the single subsystem (a
        potential as the calculator, or a
        :class:`~avimd.calculator.PotentialCalculator`'s potentials, are compiled subsystems,
        all on ``timestep``).
    timestep : float
        ASE step = output interval [ASE time units]. With ``subsystems=None`` (or forcings
        alone) it is also the calculator's step, fixed when the AVI is made: a changed
        ``dyn.dt`` (which ASE's integrators take as their next step) is refused by name; with
        subsystems it is the publishing interval only, and may change.
    subsystems : list of avimd.Subsystem, optional
        The subsystems. ``None``: the attached ASE calculator on all atoms with step
        ``timestep``, which is then exactly ASE's VelocityVerlet. Forcings alone
        (``Langevin``, ``Damping``): the attached calculator as with ``None``, and the
        forcings beside it.
    trajectory, logfile, loginterval :
        As for any ASE MolecularDynamics.
    h5md : str or Path, optional
        Attach an :class:`~avimd.H5MDWriter` every ``loginterval`` steps.
    h5md_options : dict, optional
        Keyword arguments of the H5MD writer (fields, compression, precision).
    overwrite : bool
        Replace existing ``trajectory``, ``h5md`` and ``logfile`` files. Default False: an
        existing output file is an error, raised before any file is opened (the rule of every
        avimd output: ``.traj``, H5MD and checkpoints), unless it is appended to: ASE's
        ``append_trajectory=True`` appends to the trajectory and the logfile, and
        ``h5md_options={"append": True}`` to the H5MD file (dropping its frames after the
        simulation's time first: a run continued from a checkpoint).
    constraints : list of avimd.BondConstraints and avimd.RigidBodies, optional
        Constrained molecules and rigid bodies (added to the ASE ``FixBondLengths`` the atoms
        carry), as for :class:`avimd.Simulation`.
    simulation : avimd.Simulation, optional
        Continue an existing simulation (used by :meth:`from_checkpoint`).
    device : {"cpu", "cuda"}
        Where the events run (:class:`avimd.Simulation`'s ``device``).
    frame_rotation : (3, 3) array, optional
        With ``simulation``: the rotation from the atoms' frame into the simulation's
        (what :meth:`from_checkpoint` restores; see below).

    A triclinic cell in any orientation is taken (a cell filter's relaxed box, say): the
    simulation runs in the frame where the cell is lower triangular (a along x, b in the xy
    plane, what the kernels take), ``x @ R`` for the rotation ``R`` (:attr:`frame_rotation`),
    and the atoms, the trajectory and the H5MD file get positions, momenta and forces turned
    back into the atoms' own frame; ``dyn.sim`` reports in its own frame. A potential that
    depends on the frame (an external field) is refused there.

    Examples
    --------
    >>> from ase.calculators.emt import EMT
    >>> from ase.build import bulk
    >>> atoms = bulk("Cu", cubic=True)
    >>> atoms.calc = EMT()
    >>> dyn = AVI(atoms, timestep=5 * units.fs, trajectory="md.traj")   # doctest: +SKIP
    >>> dyn.run(10)                                                     # doctest: +SKIP
    """

    def __init__(self, atoms, timestep, subsystems=None, trajectory=None, logfile=None,
                 loginterval=1, h5md=None, h5md_options=None, simulation=None, overwrite=False,
                 constraints=(), device="cpu", frame_rotation=None, **kwargs):
        flag(overwrite, "overwrite", "AVI")
        timestep = number(timestep, "timestep", "AVI", positive=True, unit="ASE time units")
        options = dict(h5md_options or {})
        if "overwrite" in options:
            raise InputError("AVI: give overwrite to AVI itself (one rule for every output), "
                             "not in h5md_options")
        log = logfile if isinstance(logfile, str) and logfile != "-" else None
        check_distinct({"trajectory": trajectory, "h5md": h5md, "logfile": log})
        check_format_name(trajectory, "AVI: trajectory", "traj",
                          "for an H5MD file pass h5md={name!r}")
        check_format_name(h5md, "AVI: h5md", "h5md", "for ASE's format pass trajectory={name!r}")
        # ASE's append_trajectory appends to the trajectory and the log (ASE's MDLogger
        # appends), h5md_options' append to the H5MD file: those may exist
        append = flag(kwargs.get("append_trajectory", False), "append_trajectory", "AVI")
        h5md_append = flag(options.get("append", False), "h5md_options append", "AVI")
        for path, what, extend in ((trajectory, "trajectory", append),
                                   (h5md, "H5MD file", h5md_append), (log, "logfile", append)):
            if is_path(path):
                check_output_path(path, what, overwrite=overwrite or extend)
        calculator = None  # the ASECalculator running the atoms' own calculator
        # only forcings given (a thermostat, friction) beside atoms with a calculator: the
        # calculator is the force, as ASE's integrators take it (it was left out, silently)
        forcings = subsystems is not None and simulation is None and \
            atoms.calc is not None and len(subsystems) > 0 and \
            all(isinstance(s, Subsystem) and isinstance(s.potential, Forcing)
                for s in subsystems)
        from_calculator = (subsystems is None or forcings) and simulation is None
        hookean = []  # the subsystems of ASE Hookean restraints on the atoms (their names)
        if simulation is None:
            if frame_rotation is not None:
                raise InputError("AVI: frame_rotation is the frame of a given simulation "
                                 "(from_checkpoint's); without one it follows from the cell")
            if from_calculator:
                given = list(subsystems) if forcings else []
                subsystems, calculator = self._calculator_subsystems(atoms, timestep)
                subsystems += given
            frame_rotation = standard_frame_rotation(atoms.cell.array, atoms.pbc, "AVI")
            inner = atoms
            if frame_rotation is not None:  # (the constraints' directions and points too)
                refuse_frame_dependent((s.potential for s in subsystems),
                                       f"AVI: the triclinic cell {atoms.cell.array.tolist()}")
                inner = turned(atoms, frame_rotation)
            # ASE's Hookean restraints: subsystems of their own on the shortest step (the
            # timestep itself where the AVI runs the atoms' calculator: ASE's dynamics), made
            # in the simulation's frame
            hookeans = [c for c in inner.constraints if type(c).__name__ == "Hookean"]
            if hookeans:
                from .holonomic import hookean_potential

                steps = [s.dt for s in subsystems if s.dt is not None and
                         getattr(s.potential, "action", "kick") == "kick"]
                step = float(timestep) if from_calculator or not steps else min(steps)
                subsystems = list(subsystems)
                for i, c in enumerate(hookeans):
                    hookean.append(f"hookean{i}")
                    subsystems.append(Subsystem(hookean_potential(c)[1], step,
                                                name=hookean[-1]))
                # the simulation's atoms: the restraints are subsystems
                inner = atoms.copy() if inner is atoms else inner
                inner.set_constraint([c for c in inner.constraints
                                      if type(c).__name__ != "Hookean"])
            simulation = Simulation(inner, subsystems, constraints=constraints, device=device)
        else:
            if frame_rotation is not None:
                frame_rotation = _rotation(frame_rotation)
            changed = _mismatch(atoms, simulation)
            if changed is not None:
                raise InputError(f"AVI: the atoms given do not match the simulation: {changed}")
            if any(type(c).__name__ == "Hookean" for c in atoms.constraints):
                # (a checkpoint of an AVI that mapped them: their subsystems by name)
                hookean = [n for n in simulation.names if n.startswith("hookean")]
        #: the rotation R from the atoms' frame into the simulation's (x_sim = x @ R), or None
        self.frame_rotation = frame_rotation
        self.sim = simulation
        self._hookean = hookean
        self._calculator = calculator
        #: the subsystems' step where it is the timestep by construction (made from the atoms'
        #: calculator: velocity Verlet on ``timestep``), else None (the timestep only sets
        #: how often the atoms are published)
        self._step = float(timestep) if from_calculator else None
        #: the atoms' own calculator this AVI runs (made from it), which also evaluates the
        #: atoms once they have left the published state (PublishedState)
        self._user_calc = atoms.calc if from_calculator else None
        #: what the simulation was built on, which an observer must not change
        self._built_on = (atoms.cell.array.copy(), list(atoms.constraints))
        self._publish(atoms)
        sites = int(simulation._sites.sum())
        super().__init__(atoms, timestep, trajectory=trajectory,
                         logfile=None if sites else logfile, loginterval=loginterval, **kwargs)
        if sites and logfile:  # ASE's MDLogger on atoms that count the sites right
            from ase.md import MDLogger

            logger = self.closelater(MDLogger(dyn=self, atoms=_WithSites(atoms, sites),
                                              logfile=logfile, comm=self.comm))
            self.attach(logger, loginterval)
        self.h5md = None
        if h5md is not None:
            self.h5md = H5MDWriter(h5md, self, overwrite=overwrite, **options)
            self.attach(self.h5md, interval=loginterval)

    @staticmethod
    def _calculator_subsystems(atoms, timestep):
        """``(subsystems, calculator)`` running the atoms' own calculator on ``timestep``
        (velocity Verlet): a potential or a PotentialCalculator's potentials compiled, any
        other calculator as one Python subsystem (``calculator``: its ASECalculator, else
        None)."""
        if atoms.calc is None:
            raise InputError("AVI: the atoms have no calculator and no subsystems were given")
        from .calculator import PotentialCalculator

        if isinstance(atoms.calc, PublishedState):
            if atoms.calc._calc is None:
                raise InputError("AVI: the atoms' calculator is the state an earlier AVI of "
                                 "its own subsystems left on them (one step's energy and "
                                 "forces, it cannot evaluate others): attach a calculator or "
                                 "give the subsystems of the forces")
            # an earlier AVI made from a calculator: this one runs that calculator
            atoms.calc = atoms.calc._calc
        from potentials import ASECalculator, Potential

        calc = atoms.calc
        if isinstance(calc, Potential):  # attached itself: as its own PotentialCalculator
            if calc.not_a_calculator:
                raise InputError(f"AVI: the atoms' calculator, {type(calc).__name__}, is not "
                                 f"an ASE calculator: {calc.not_a_calculator}")
            calc = calc.calculator
        if isinstance(calc, PotentialCalculator):
            # its potentials run compiled, each a subsystem on the one step (velocity Verlet
            # still), not through Python per event
            return [Subsystem(pot, timestep, particles=part) for pot, part in calc.terms], None
        calculator = ASECalculator(atoms.calc)
        return [Subsystem(calculator, timestep, name="calculator")], calculator

    def close(self):
        """Close the files this AVI opened: ASE's trajectory and log, and the H5MD file
        (``with AVI(...) as dyn:`` closes them on leaving the block)."""
        try:
            if self.h5md is not None:
                self.h5md.close()
        finally:
            super().close()

    def _publish(self, atoms=None):
        """Put the synchronized state into the atoms (no force evaluation, but the ASE
        Hookean restraints' few terms: ASE adds those itself to what the atoms read, so the
        published energy and forces leave them out)."""
        atoms = self.atoms if atoms is None else atoms
        sim = self.sim
        energy = sim.potential_energy()
        forces = sim.get_forces()
        if self._hookean:
            per, x = sim.potential_energy(per_subsystem=True), sim.get_positions()
            for name in self._hookean:
                energy -= per[name]
                forces = forces - sim.subsystems[sim.names.index(name)].potential.evaluate(
                    x, sim.box)[1]
        out = self.to_atoms_frame
        atoms.set_positions(out(sim.get_positions()), apply_constraint=False)
        atoms.set_momenta(out(sim.masses[:, None] * sim.get_velocities()),
                          apply_constraint=False)
        atoms.info["avimd_time"] = sim.time
        if sim.not_conserved:  # for avimd check on the trajectory
            import json

            atoms.info["avimd_not_conserved"] = json.dumps(sim.not_conserved)
        atoms.calc = self._published_calc = PublishedState(
            atoms, self, calc=self._user_calc, energy=energy, free_energy=energy,
            forces=out(forces))
        self._published = (atoms.get_positions().copy(), atoms.get_momenta().copy())

    def _stress(self, time):
        """ASE's stress [eV/Å³, Voigt order] of the potentials at ``time``, -W / V from the
        simulation's virial W (:meth:`avimd.Simulation.virial`), in the atoms' frame."""
        sim = self.sim
        if sim.time != time:
            raise PropertyNotImplementedError(
                f"AVI: the stress of the state at t = {time / units.fs:g} fs was asked for after "
                f"the run went on to t = {sim.time / units.fs:g} fs; ask for it in an observer "
                "(it is evaluated on request, not kept)")
        why = sim.virial_unavailable(self._hookean)  # (ASE leaves a Hookean out of it)
        if why is not None:
            raise PropertyNotImplementedError(f"AVI: no stress: {why}")
        volume = None  # the box's
        if not (sim.box[:3] > 0).all():  # open axes: ASE's convention, V the cell's volume
            volume = abs(float(np.linalg.det(sim.cell)))
            if not volume > 0.0:
                raise PropertyNotImplementedError(
                    "AVI: no stress: with open axes it is -W / V with V the cell's volume, as "
                    f"ASE's calculators take it, and the cell {sim.cell.tolist()} has none")
        w = sim.virial(self._hookean)
        r = self.frame_rotation
        if r is not None:
            w = r @ w @ r.T
        return stress_from_virial(w, sim.box, volume)

    def to_atoms_frame(self, vectors):
        """Vectors (..., 3) of the simulation's frame in the atoms' (unchanged when the two
        are one, :attr:`frame_rotation` None)."""
        r = self.frame_rotation
        return vectors if r is None else np.asarray(vectors) @ r.T

    def step(self):
        """Advance simulated time by one ``timestep``.

        Changes an observer made to the atoms since the last step (moved atoms, rescaled
        momenta, a new calculator where the AVI runs the atoms' own) are taken over first: the
        integrator is re-initialised from the changed state (:meth:`avimd.Simulation.set_state`;
        exact at a sync point), as every ASE integrator honours them. A change to what the
        simulation is built on (the atoms' number, elements, masses, cell, pbc or ASE
        constraints; a calculator where it runs compiled potentials or given subsystems) is
        refused by name, before anything moves: make a new AVI for it."""
        self._refuse_step_change()
        recalculated = self._take_over_changes()
        x, p = self.atoms.get_positions(), self.atoms.get_momenta()
        x0, p0 = self._published
        moved, kicked = not np.array_equal(x, x0), not np.array_equal(p, p0)
        if moved or kicked or recalculated:
            r = self.frame_rotation
            if r is not None:  # into the simulation's frame
                x, p = x @ r, p @ r
            self.sim.set_state(positions=x if moved or recalculated else None,
                               velocities=p / self.sim.masses[:, None] if kicked else None)
        self.sim.run(self.dt)
        self._publish()

    def _refuse_step_change(self):
        """ASE's integrators take a changed ``dyn.dt`` as the next step's; where this AVI's
        timestep is its subsystems' step (made from the atoms' calculator) a change would only
        change how often the atoms are published, so it is refused by name. With subsystems of
        their own steps the timestep is that interval, and may change."""
        if self._step is None or self.dt == self._step:
            return
        raise InputError(
            f"AVI: the timestep was changed from {self._step / units.fs:g} fs to "
            f"{self.dt / units.fs:g} fs since the last step, but this AVI was made from the "
            f"atoms' calculator, where the timestep is the step of its subsystems, fixed when "
            f"it was made (velocity Verlet on {self._step / units.fs:g} fs); "
            f"{self._way_out('with the new timestep')}")

    def _way_out(self, what):
        """A refusal's way out: a new AVI ``what`` (which runs the calculator this one was made
        from; a calculator must be attached first where this one ran its own subsystems)."""
        calc = self.atoms.calc
        return f"make a new AVI {what}" + (
            " (attach a calculator first: the one on them now is the state this AVI left, of "
            "its own subsystems)" if isinstance(calc, PublishedState) and calc._calc is None
            else "")

    def _take_over_changes(self):
        """Refuse changes to what the simulation is built on (the atoms' number, elements,
        masses, cell, pbc, ASE constraints: ASE's integrators would use them, this one would
        not); take over a new ASE calculator where the AVI runs the atoms' own (made without
        subsystems): True then, and the pending impulses are recomputed from its forces
        (velocity Verlet continued with the new forces, as ASE's would be)."""
        atoms = self.atoms

        def again():  # the way out, in a refusal only (not built at every step)
            return self._way_out("for the changed atoms")

        cell, constraints = self._built_on
        changed = _mismatch(atoms, self.sim)
        if changed is None and not np.array_equal(atoms.cell.array, cell):
            changed = (f"the cell: {np.round(atoms.cell.array, 6).tolist()} Å on the atoms, "
                       f"{np.round(cell, 6).tolist()} when the AVI was made (the "
                       "simulation's box is set then)")
        if changed is None and (len(atoms.constraints) != len(constraints) or any(
                a is not b for a, b in zip(atoms.constraints, constraints))):
            changed = ("the atoms' ASE constraints (the simulation took them when the AVI was "
                       "made)")
        if changed is not None:
            raise InputError(f"AVI: changed since the last step: {changed}; {again()}")
        calc = atoms.calc
        if calc is self._published_calc:
            return False
        name = "removed" if calc is None else f"replaced by {type(calc).__name__}"
        if self._calculator is None or calc is None or isinstance(calc, PublishedState):
            runs = ("the compiled potentials of the calculator it was made with"
                    if self._calculator is None and self._step is not None
                    else "its subsystems")
            raise InputError(f"AVI: the atoms' calculator was {name} since the last step, but "
                             f"this AVI runs {runs}, not the atoms' calculator; {again()}")
        if not hasattr(calc, "get_forces"):
            raise InputError(f"AVI: the atoms' calculator was {name}, which is not an ASE "
                             "calculator (no get_forces)")
        self._calculator.calc = self._user_calc = calc
        self._calculator._atoms = None  # the subsystem's atoms take the new calculator
        return True

    def _refresh_properties(self):
        """Nothing to do: :meth:`step` already published energies and forces."""

    def todict(self):
        d = super().todict()
        d["subsystems"] = [{"name": n, "dt": s.dt, "potential": type(s.potential).__name__}
                           for n, s in zip(self.sim.names, self.sim.subsystems)]
        return d

    def save_checkpoint(self, path, overwrite=False):
        """Write the integrator state (and ASE step count) atomically to ``path``."""
        extra = {"nsteps": self.nsteps, "timestep": self.dt}
        if self._step is not None:
            extra["integration_step"] = self._step
        if self.frame_rotation is not None:
            extra["frame_rotation"] = self.frame_rotation.tolist()
        self.sim.save_checkpoint(path, overwrite=overwrite, extra=extra)

    @classmethod
    def from_checkpoint(cls, path, atoms=None, timestep=None, subsystems=None, **kwargs):
        """Continue from :meth:`save_checkpoint`; ``timestep`` defaults to the stored one."""
        from .io.checkpoint import load

        sim, extra = load(Simulation, path, subsystems=subsystems, atoms=atoms)
        if timestep is None:
            timestep = extra.get("timestep")
            if timestep is None:
                raise InputError(f"AVI.from_checkpoint: checkpoint {str(path)!r} was written by "
                                 "a Simulation or avimd run, which has no ASE step: pass "
                                 "timestep=... [ASE time units]")
        rotation = extra.get("frame_rotation")
        if rotation is not None:
            rotation = _rotation(rotation, f"checkpoint {str(path)!r}: ")
        if atoms is None:
            atoms = sim.get_atoms()
            if rotation is not None:  # back into the frame the run was started in
                atoms = turned(atoms, rotation.T)
        step = extra.get("integration_step")
        if step is not None and subsystems is None:
            # made from the atoms' calculator: the stored timestep is the subsystems' step
            if not isinstance(step, float) or not step > 0:
                raise InputError(f"AVI.from_checkpoint: checkpoint {str(path)!r}: its stored "
                                 f"integration step {step!r} is not a positive number")
            if timestep != step:
                raise InputError(
                    f"AVI.from_checkpoint: checkpoint {str(path)!r} was written by an AVI made "
                    f"from the atoms' calculator, whose timestep is the step of its subsystems "
                    f"({_fs(step)}); timestep={_fs(timestep)} would only change how often the "
                    "atoms are published: leave it out (or pass the subsystems to make the "
                    "timestep a publishing interval)")
        else:
            step = None
        dyn = cls(atoms, timestep, simulation=sim, frame_rotation=rotation, **kwargs)
        dyn.nsteps = int(extra.get("nsteps", 0))
        dyn._step = step
        return dyn


class PublishedState(SinglePointCalculator):
    """The calculator :class:`AVI` puts on the atoms after each step: the energy and forces of
    that state, and its stress when asked for while the simulation is still at that time
    (the potentials' virial -W / V, as :class:`avimd.calculator.PotentialCalculator` gives it;
    an extra evaluation of every potential, made only on request). The ideal-gas part is
    ASE's to add (``atoms.get_stress(include_ideal_gas=True)``).

    Atoms moved since (an optimizer after the run, as after ASE's VelocityVerlet, which leaves
    the atoms' calculator on them) are evaluated by the calculator the AVI was made from, where
    it was made from one; otherwise the refusal says what to attach."""

    def __init__(self, atoms, dyn, calc=None, **results):
        super().__init__(atoms, **results)
        self._dyn, self._time, self._calc = dyn, dyn.sim.time, calc

    def get_property(self, name, atoms=None, allow_calculation=True):
        atoms = self.atoms if atoms is None else atoms
        if not self.check_state(atoms):  # the published state
            if name == "stress" and name not in self.results and allow_calculation and \
                    self._dyn is not None:
                self.results["stress"] = self._dyn._stress(self._time)
            return super().get_property(name, atoms, allow_calculation)
        if not allow_calculation:
            return None
        if self._calc is not None:  # the calculator this AVI runs, on the changed atoms
            return self._calc.get_property(name, atoms, allow_calculation)
        raise PropertyNotImplementedError(
            f"the atoms' calculator holds the state an AVI published at t = "
            f"{self._time / units.fs:g} fs (its energy and forces); the atoms changed since "
            f"({', '.join(self.check_state(atoms))}), and that AVI runs its own subsystems: "
            f"attach a calculator to evaluate them ({name!r} was asked for)")

    def __getstate__(self):
        """Pickled (atoms sent to another process) without the integrator and the calculator
        it runs: what it holds is a SinglePointCalculator's."""
        state = self.__dict__.copy()
        state["_dyn"] = state["_calc"] = None
        return state


def _fs(value):
    """A time in fs for a message (what came, if it is not a number)."""
    try:
        return f"{float(value) / units.fs:g} fs"
    except (TypeError, ValueError):
        return repr(value)


class _WithSites:
    """The published atoms as ASE's MDLogger reads them where massless virtual sites are
    among them: ASE's kinetic energy divides momenta by masses (0 / 0 at a site) and its
    temperature counts 3 degrees of freedom a site; here a site is at rest with none."""

    def __init__(self, atoms, n_sites):
        self._atoms, self._n_sites = atoms, n_sites

    def __getattr__(self, name):
        return getattr(self._atoms, name)

    def __len__(self):
        return len(self._atoms)

    def get_kinetic_energy(self):
        return kinetic_energy_of(self._atoms.get_momenta(), self._atoms.get_masses())[0]

    def get_temperature(self):
        from ase import units

        dof = self._atoms.get_number_of_degrees_of_freedom() - 3 * self._n_sites
        return 2.0 * self.get_kinetic_energy() / (dof * units.kB) if dof > 0 else 0.0


def _mismatch(atoms, sim):
    """What of the atoms' number, elements, masses and pbc differs from the simulation's
    (a phrase), or None."""
    if len(atoms) != sim.n_atoms:
        return f"{len(atoms)} atoms, the simulation {sim.n_atoms}"
    changed = np.flatnonzero(atoms.numbers != sim.numbers)
    if changed.size:
        i = int(changed[0])
        return f"particle {i}: Z = {atoms.numbers[i]} on the atoms, {sim.numbers[i]} in the " \
            "simulation"
    masses = atoms.get_masses()
    changed = np.flatnonzero(masses != sim.masses)
    if changed.size:
        i = int(changed[0])
        return f"particle {i}'s mass: {masses[i]:g} amu on the atoms, {sim.masses[i]:g} in " \
            "the simulation (its masses are set when it is made)"
    if not np.array_equal(atoms.pbc, sim.pbc):
        return f"pbc {atoms.pbc.tolist()} on the atoms, {sim.pbc.tolist()} in the simulation"
    return None


def _rotation(value, where=""):
    """``value`` as a (3, 3) proper rotation matrix, or an InputError."""
    try:
        r = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        r = None
    if r is None or r.shape != (3, 3) or not np.isfinite(r).all() or \
            not np.allclose(r @ r.T, np.eye(3), rtol=0, atol=1e-12) or np.linalg.det(r) <= 0.0:
        raise InputError(f"AVI: {where}frame_rotation must be a (3, 3) rotation matrix, got "
                         f"{value!r}")
    return r
