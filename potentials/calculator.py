"""Potentials as an ASE calculator (for ASE's optimizers, cell filters and integrators, its
trajectories and ``avimd.AVI``).

Every :class:`potentials.Potential` is one itself (``atoms.calc = LennardJones(...)``: it
answers through a :class:`PotentialCalculator` of its own); a sum of several is
``PotentialCalculator([...])``. Also ``avimd.PotentialCalculator`` (the same class).
"""

import numpy as np
from ase.calculators.calculator import Calculator, all_changes

from .base import Potential, check_finite
from .cell import box_lengths, refuse_frame_dependent, standard_frame_rotation, stress_from_virial
from .errors import InputError
from .neighbors import ListWorkspace
from .virial import virial_on_arrays


class PotentialCalculator(Calculator):
    """Sum of avimd potentials as an ASE calculator (energy, forces, stress, per-potential
    energies).

    The stress [eV/Å³, ASE's Voigt order xx, yy, zz, yz, xz, xy] is -W / V from each
    potential's virial W (:mod:`potentials.virial`), so ASE's cell filters relax boxes with it;
    with open axes (a slab, a cluster in a cell) V is the cell's volume, as ASE's own
    calculators take it (a slab's in-plane relaxation: a filter's mask); the ideal-gas part
    is ASE's to add
    (``atoms.get_stress(include_ideal_gas=True)``). Asking for it raises an error naming a
    potential that has no virial (an external field, a user's kernel).

    Parameters
    ----------
    potentials : potentials.Potential or avimd.Subsystem, or a list of them
        Compiled potentials, or PME (:class:`potentials.EwaldSum`, evaluated in Python); for
        subsystems (anything with ``potential`` and ``particles``), their particles are used
        and steps ignored.

    Examples
    --------
    >>> from ase.build import bulk
    >>> from potentials.calculator import PotentialCalculator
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
            pot, part = (item, None) if isinstance(item, Potential) or \
                not hasattr(item, "potential") else (item.potential, item.particles)
            inner = getattr(pot, "potential", pot)  # (a wrapper's, VirtualSites': its own)
            if getattr(inner, "kernel", None) is None and not hasattr(inner, "energy_forces"):
                raise InputError(f"PotentialCalculator: {pot!r} has no compiled kernel (an "
                                 "ASE calculator is used directly, not through this one)")
            self.terms.append((pot, part))
        self._kept = {}  # term index: the workspaces its last call left (list potentials)
        self._frame_key = self._frame_value = None  # the last cell's frame (_frame)

    @property
    def name(self):
        """The one potential's class name in lower case (what ASE's trajectories record as the
        calculator: "lennardjones"), or "potentialcalculator" for a sum of several."""
        if len(self.terms) == 1:
            return type(self.terms[0][0]).__name__.lower()
        return "potentialcalculator"

    def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
        super().calculate(atoms, properties, system_changes)
        cell, x = self.atoms.cell.array, self.atoms.get_positions()
        try:
            check_finite(x, "position")
        except InputError as err:
            raise InputError(f"PotentialCalculator: {err}") from None
        rotation, cell, box = self._frame(cell, self.atoms.pbc)
        if rotation is not None:  # evaluated in the frame where the cell is lower triangular
            x = x @ rotation
        want_stress = "stress" in properties
        volume = None  # a_x b_y c_z of the box
        if want_stress and not (box[:3] > 0).all():  # open axes: ASE's own convention, -W / V
            volume = abs(float(np.linalg.det(cell)))  # with V the cell's (a slab's vacuum in)
            if not volume > 0.0:
                raise InputError("PotentialCalculator: the stress of atoms with open axes is "
                                 "-W / V with V the cell's volume, as ASE's calculators take "
                                 f"it, and this cell has none (cell = {cell.tolist()}, pbc = "
                                 f"{np.asarray(self.atoms.pbc).tolist()}): give the cell "
                                 "its vectors")
        energy, forces, parts, virial = 0.0, np.zeros_like(x), [], np.zeros((3, 3))
        for k, (pot, part) in enumerate(self.terms):
            where = f"PotentialCalculator term {type(pot).__name__}"
            p = pot.default_particles(len(x)) if part is None else part
            pot.validate(np.asarray(p, dtype=np.int64), len(x), box, where)
            if isinstance(pot, ListWorkspace) and pot.kernel is not None:
                e, f, w = self._evaluate_kept(k, pot, x, box, p, want_stress)
                virial += w
            elif want_stress:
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
            self.results["stress"] = stress_from_virial(virial, box, volume)

    def _frame(self, cell, pbc):
        """``(rotation or None, cell in the kernels' frame, kernel box)`` of an ASE cell and
        pbc, kept from the last call while they stay the same (every step of an MD run or an
        optimizer: 0.05-0.1 ms a call saved on a few hundred atoms)."""
        key = (np.asarray(cell, dtype=np.float64).tobytes(), tuple(bool(p) for p in pbc))
        if self._frame_key == key:
            return self._frame_value
        cell = np.array(cell, dtype=np.float64)  # (kept: a copy of the atoms' own)
        rotation = standard_frame_rotation(cell, pbc, "PotentialCalculator")
        if rotation is not None:
            refuse_frame_dependent((p for p, _ in self.terms),
                                   f"PotentialCalculator: the triclinic cell {cell.tolist()}")
            cell = cell @ rotation
        value = (rotation, cell, box_lengths(cell, pbc))
        self._frame_key, self._frame_value = key, value
        return value

    def _evaluate_kept(self, k, pot, x, box, p, with_virial):
        """``(energy, forces, virial)`` of ``pot`` at ``x`` (the virial zero unless
        ``with_virial``) on the workspaces term ``k``'s last call left: its neighbour list is
        then rebuilt only when a displacement since the build calls for it (the kernels' own
        rule, as in a simulation), not at every call. In another box of the same kind (a cell
        filter's or a barostat's step) the list is built again in the workspace it had, the
        box's parameter rows renewed (``params_in_box``); fresh workspaces when the particle
        set or the kind of box changed."""
        p = np.ascontiguousarray(p, dtype=np.int64)
        kept = self._kept.get(k)
        if kept is None or kept["n"] != len(x) or len(kept["box"]) != len(box) or \
                not np.array_equal(kept["particles"], p):
            idx, params, iw, fw = pot.kernel_arrays(p, x, box)
            kept = {"n": len(x), "box": box.copy(), "particles": p.copy(), "idx": idx,
                    "params": params, "iw": iw, "fw": fw}
            self._kept[k] = kept
        elif not np.array_equal(kept["box"], box):
            kept["params"] = pot.params_in_box(kept["params"], box)
            kept["iw"][3] = 0  # (the list's valid flag, potentials.neighbors: built at the call)
            kept["box"] = box.copy()
        xl = np.ascontiguousarray(x[p])
        w = np.zeros((3, 3))
        if with_virial:
            energy, fl, w = virial_on_arrays(pot, xl, box, kept["idx"], kept["params"],
                                             kept["iw"], kept["fw"])
            if kept["iw"][0] != 0:  # it grew a copy of the list: fresh ones next call
                del self._kept[k]
        else:
            energy, fl, kept["iw"], kept["fw"] = pot.run_kernel(
                xl, box, kept["idx"], kept["params"], kept["iw"], kept["fw"])
        forces = np.zeros_like(x)
        forces[p] = fl
        return float(energy), forces, w
