"""The project's potentials as an ASE calculator (for ASE optimizers, ASE's own MD, tests)."""

import numpy as np
from ase.calculators.calculator import Calculator, all_changes

from .errors import InputError
from .subsystems import Subsystem
from .system import box_lengths, frame_dependent, standard_frame_rotation


class PotentialCalculator(Calculator):
    """Sum of avimd potentials as an ASE calculator (energy, forces, stress, per-potential
    energies).

    The stress [eV/Å³, ASE's Voigt order xx, yy, zz, yz, xz, xy] is -W / V from each
    potential's virial W (:mod:`potentials.virial`) in a cell periodic on all three axes, so
    ASE's cell filters relax boxes with it; the ideal-gas part is ASE's to add
    (``atoms.get_stress(include_ideal_gas=True)``). Asking for it raises an error naming a
    potential that has no virial (an external field, a user's kernel).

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

    implemented_properties = ["energy", "free_energy", "forces", "stress",
                              "energies_by_potential"]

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
        cell, x = self.atoms.cell.array, self.atoms.get_positions()
        rotation = standard_frame_rotation(cell, self.atoms.pbc, "PotentialCalculator")
        if rotation is not None:  # evaluated in the frame where the cell is lower triangular
            fixed = frame_dependent(p for p, _ in self.terms)
            if fixed is not None:
                raise InputError(f"PotentialCalculator: the triclinic cell {cell.tolist()} is "
                                 f"not lower triangular and {fixed} depends on the frame "
                                 "(it cannot be evaluated in a rotated one): give the cell in "
                                 "ASE's standard form (a along x, b in the xy plane)")
            cell, x = cell @ rotation, x @ rotation
        box = box_lengths(cell, self.atoms.pbc)
        want_stress = "stress" in properties
        if want_stress and not (box[:3] > 0).all():
            raise InputError("PotentialCalculator: the stress needs a cell periodic on all "
                             f"three axes (pbc = {np.asarray(self.atoms.pbc).tolist()})")
        energy, forces, parts, virial = 0.0, np.zeros_like(x), [], np.zeros((3, 3))
        for pot, part in self.terms:
            where = f"PotentialCalculator term {type(pot).__name__}"
            p = pot.default_particles(len(x)) if part is None else part
            pot.validate(np.asarray(p, dtype=np.int64), len(x), box, where)
            if want_stress:
                e, f, w = pot.evaluate_virial(x, box, p)
                virial += w
            else:
                e, f = pot.evaluate(x, box, p)
            energy += e
            forces += f
            parts.append(e)
        if rotation is not None:  # back to the atoms' frame
            forces = forces @ rotation.T
            virial = rotation @ virial @ rotation.T
        self.results = {"energy": energy, "free_energy": energy, "forces": forces,
                        "energies_by_potential": np.array(parts)}
        if want_stress:
            sigma = -virial / float(np.prod(box[:3]))  # a_x b_y c_z
            self.results["stress"] = np.array([sigma[0, 0], sigma[1, 1], sigma[2, 2],
                                               sigma[1, 2], sigma[0, 2], sigma[0, 1]])

