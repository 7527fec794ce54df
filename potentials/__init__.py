"""Potential kernels for avimd.

Every potential is a Python object that validates its parameters (:class:`Potential`) plus a Numba
kernel following one calling convention (:mod:`potentials.kernel`), so built-in and user-written
potentials run inside the same compiled event loop.
"""

from avimd import _cache_guard  # first: cached kernels load at import (avimd/_cache_guard.py)

_cache_guard.check()

from .ase_calculator import ASECalculator  # noqa: E402
from .base import CustomPotential, Potential, TermPotential  # noqa: E402
from .bonded import Dihedral, HarmonicAngle, HarmonicBond  # noqa: E402
from .field import UniformField  # noqa: E402
from .kernel import KERNEL_SIGNATURE, KERNEL_TYPE, STATUS_OVERFLOW, minimum_image  # noqa: E402
from .nonbonded import COULOMB, DSFCoulomb, NonBonded  # noqa: E402
from .pair import LennardJones, Morse, PairPotential  # noqa: E402

#: Built-in potentials by name (used by checkpoints and configs to rebuild them from data).
REGISTRY = {cls.__name__: cls for cls in
            (LennardJones, Morse, HarmonicBond, HarmonicAngle, Dihedral, NonBonded, DSFCoulomb,
             UniformField)}

__all__ = ["ASECalculator", "Potential", "TermPotential", "PairPotential", "CustomPotential", "LennardJones",
           "Morse", "HarmonicBond", "HarmonicAngle", "Dihedral", "NonBonded", "DSFCoulomb",
           "COULOMB", "UniformField", "KERNEL_SIGNATURE",
           "KERNEL_TYPE", "STATUS_OVERFLOW", "minimum_image", "REGISTRY"]
