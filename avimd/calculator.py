"""The project's potentials as an ASE calculator (for ASE optimizers, ASE's own MD, tests)."""

import numpy as np
from ase.calculators.calculator import Calculator, all_changes

from .errors import InputError
from .subsystems import Subsystem
from .system import box_lengths


class PotentialCalculator(Calculator):
    """Sum of avimd potentials as an ASE calculator (energy, forces, per-potential energies).

    Parameters
    ----------
    potentials : potentials.Potential or Subsystem, or a list of them
        Compiled potentials, or PME (:class:`potentials.EwaldSum`, evaluated in Python); for
        subsystems, their particles are used and steps ignored.

    Examples
    --------
    >>> from ase.build import bulk
    >>> from avimd.calculator import PotentialCalculator
    >>> from potentials import LennardJones
    >>> atoms = bulk("Ar", "fcc", a=5.26, cubic=True).repeat(2)
    >>> atoms.calc = PotentialCalculator(LennardJones(0.0104, 3.4, cutoff=5.0))
    >>> round(atoms.get_potential_energy(), 6) < 0
    True
    """

    implemented_properties = ["energy", "free_energy", "forces", "energies_by_potential"]

    def __init__(self, potentials, **kwargs):
        super().__init__(**kwargs)
        items = potentials if isinstance(potentials, (list, tuple)) else [potentials]
        self.terms = []
        for item in items:
            pot, part = (item.potential, item.particles) if isinstance(item, Subsystem) \
                else (item, None)
            if getattr(pot, "kernel", None) is None and not hasattr(pot, "energy_forces"):
                raise InputError(f"PotentialCalculator: {pot!r} has no compiled kernel (an "
                                 "ASE calculator is used directly, not through this one)")
            self.terms.append((pot, part))

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        box = box_lengths(self.atoms.cell.array, self.atoms.pbc)
        x = self.atoms.get_positions()
        energy, forces, parts = 0.0, np.zeros_like(x), []
        for pot, part in self.terms:
            where = f"PotentialCalculator term {type(pot).__name__}"
            p = pot.default_particles(len(x)) if part is None else part
            pot.validate(np.asarray(p, dtype=np.int64), len(x), box, where)
            e, f = pot.evaluate(x, box, p)
            energy += e
            forces += f
            parts.append(e)
        self.results = {"energy": energy, "free_energy": energy, "forces": forces,
                        "energies_by_potential": np.array(parts)}
