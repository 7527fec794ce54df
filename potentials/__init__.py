"""Potential kernels for avimd.

Every potential is a Python object that validates its parameters (:class:`Potential`) plus a Numba
kernel following one calling convention (:mod:`potentials.kernel`), so built-in and user-written
potentials run inside the same compiled event loop.
"""

from .ase_calculator import ASECalculator
from .base import CustomPotential, Potential, TermPotential
from .bonded import Dihedral, HarmonicAngle, HarmonicBond
from .field import UniformField
from .kernel import KERNEL_SIGNATURE, KERNEL_TYPE, STATUS_OVERFLOW, minimum_image
from .nonbonded import COULOMB, DSFCoulomb, NonBonded
from .pair import LennardJones, Morse, PairPotential

#: Built-in potentials by name (used by checkpoints and configs to rebuild them from data).
REGISTRY = {cls.__name__: cls for cls in
            (LennardJones, Morse, HarmonicBond, HarmonicAngle, Dihedral, NonBonded, DSFCoulomb,
             UniformField)}

__all__ = ["ASECalculator", "Potential", "TermPotential", "PairPotential", "CustomPotential", "LennardJones",
           "Morse", "HarmonicBond", "HarmonicAngle", "Dihedral", "NonBonded", "DSFCoulomb",
           "COULOMB", "UniformField", "KERNEL_SIGNATURE",
           "KERNEL_TYPE", "STATUS_OVERFLOW", "minimum_image", "REGISTRY"]
