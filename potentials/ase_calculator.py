"""An ASE calculator as the potential of a subsystem (evaluated in Python, per event)."""

import numpy as np
from ase import Atoms

from .base import Potential
from .errors import InputError


class ASECalculator(Potential):
    """Any ASE calculator as a subsystem's potential, evaluated on that subsystem's atoms only
    (with the simulation's cell and pbc).

    This is the one kind of subsystem that calls Python per event: the compiled loop returns to
    Python when such an event is due, and compiled subsystems keep running compiled in between.
    Expect the calculator's own cost plus about 50 µs per event.

    Parameters
    ----------
    calc : ase.calculators.calculator.Calculator
        Must provide ``energy`` and ``forces``.
    translation_invariant, rotation_invariant : bool
        What the calculator's energy is invariant under (used by diagnostics). A calculator
        that is not rotation invariant (an external field) is also taken to depend on the
        frame: a cell in another orientation is then not turned into its standard form for it
        (``frame_independent``, as for a CustomPotential).

    Examples
    --------
    >>> from ase.calculators.emt import EMT
    >>> from potentials import ASECalculator
    >>> pot = ASECalculator(EMT())
    """

    kernel = None
    not_a_calculator = ("it runs an ASE calculator inside a simulation: attach that calculator "
                        "itself")

    def __init__(self, calc, translation_invariant=True, rotation_invariant=True):
        if isinstance(calc, Potential):  # (which is an ASE calculator too)
            raise InputError(f"ASECalculator: {calc!r} is a compiled potential: give it to "
                             "the subsystem itself, which runs it compiled, not in Python")
        if not hasattr(calc, "get_potential_energy") or not hasattr(calc, "get_forces"):
            raise InputError(f"ASECalculator: {calc!r} is not an ASE calculator")
        self.calc = calc
        self.translation_invariant = translation_invariant
        self.rotation_invariant = rotation_invariant
        self.frame_independent = bool(rotation_invariant)
        self._atoms = None
        self._particles = None

    def python_energy_forces(self, positions, particles, sim):
        """Energy and (n, 3) forces of the calculator on ``positions`` of ``particles``."""
        if self._atoms is None or not np.array_equal(self._particles, particles):
            self._atoms = Atoms(numbers=sim.numbers[particles], positions=positions,
                                cell=sim.cell, pbc=sim.pbc, masses=sim.masses[particles])
            self._particles = np.array(particles)
            self._atoms.calc = self.calc
        else:
            self._atoms.set_positions(positions)
        return self._atoms.get_potential_energy(), self._atoms.get_forces()

    @property
    def virial_kind(self):
        """"calculator" when the calculator computes the stress (its virial is -stress V),
        else None (:mod:`potentials.virial`)."""
        return "calculator" if "stress" in getattr(self.calc, "implemented_properties",
                                                   ()) else None

    @property
    def no_virial_reason(self):
        return f"the ASE calculator {type(self.calc).__name__} does not compute the stress"

    def python_virial(self, positions, particles, sim):
        """(forces, virial W = -stress x volume [eV]) of the calculator on ``positions``."""
        _, forces = self.python_energy_forces(positions, particles, sim)
        stress = self._atoms.get_stress(voigt=False)
        return forces, -stress * self._atoms.get_volume()

    def parameters(self):
        return {"calc": type(self.calc).__name__}
