"""Potential kernels for avimd.

Every potential is a Python object that validates its parameters (:class:`Potential`) plus a Numba
kernel following one calling convention (:mod:`potentials.kernel`), so built-in and user-written
potentials run inside the same compiled event loop.

This package is the layer below :mod:`avimd`: it imports nothing from it (its errors live in
:mod:`potentials.errors`, the cache guard in :mod:`potentials._cache_guard`, the cache's lock in
:mod:`potentials._cache_lock`, the inliner's shortcut in :mod:`potentials._inline_copies`). The
names below load on first use (PEP 562), so importing the package compiles nothing until a
kernel is needed.
"""

import importlib

from . import _cache_guard, _cache_lock, _inline_copies

_cache_guard.check()  # first: cached kernels load when their modules import
_cache_lock.install()  # Numba's cache saves and loads under a lock (numba issue #4807)
_inline_copies.install()  # Numba's inliner without its copies of fresh IR (compile time)

#: Public names and the submodule that defines each.
_EXPORTS = {
    "ASECalculator": "ase_calculator", "Potential": "base", "TermPotential": "base",
    "CustomPotential": "base", "Dihedral": "bonded", "HarmonicAngle": "bonded",
    "HarmonicBond": "bonded", "RBTorsion": "bonded", "CMAPTorsion": "bonded",
    "HarmonicImproper": "bonded", "QuarticBond": "bonded", "CosineAngle": "bonded",
    "FlatBottomBond": "bonded",
    "LJCoulomb": "lj_coulomb", "TabulatedLJ": "lj_coulomb",
    "LJCoulombPairs": "lj_coulomb", "EwaldSum": "ewald", "EwaldExclusions": "ewald",
    "UniformField": "field", "PositionRestraint": "field", "PlaneWall": "field",
    "PotentialCalculator": "calculator",
    "KERNEL_SIGNATURE": "kernel", "KERNEL_TYPE": "kernel", "STATUS_OVERFLOW": "kernel",
    "minimum_image": "kernel", "COULOMB": "nonbonded", "DSFCoulomb": "nonbonded",
    "NonBonded": "nonbonded", "LennardJones": "pair", "Morse": "pair", "PairPotential": "pair",
    "InputError": "errors", "SimulationError": "errors", "Forcing": "forcing",
    "LinearDamping": "forcing", "OrnsteinUhlenbeck": "forcing",
    "PairwiseOrnsteinUhlenbeck": "forcing", "StochasticRescaling": "forcing",
    "NoseHooverChain": "forcing", "VirtualSites": "virtual_sites",
    "GeneralizedBorn": "implicit_solvent",
    "FORCING_SIGNATURE": "forcing",
    "FORCING_TYPE": "forcing",
}



def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    if name == "REGISTRY":
        # built-in potentials by name (checkpoints and configs rebuild them from data): the
        # table of potentials.registry, the one place a built-in is registered
        from .registry import registry

        table = registry()
        globals()["REGISTRY"] = table
        return table
    raise AttributeError(f"module 'potentials' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | {"REGISTRY"})


__all__ = ["ASECalculator", "Potential", "TermPotential", "PairPotential", "CustomPotential",
           "LennardJones", "Morse", "HarmonicBond", "HarmonicAngle", "Dihedral", "RBTorsion",
           "HarmonicImproper", "QuarticBond", "FlatBottomBond", "CosineAngle", "CMAPTorsion",
           "NonBonded",
           "TabulatedLJ", "LJCoulomb", "LJCoulombPairs", "EwaldSum", "EwaldExclusions",
           "DSFCoulomb", "COULOMB",
           "UniformField", "PositionRestraint", "PlaneWall", "PotentialCalculator",
           "KERNEL_SIGNATURE", "KERNEL_TYPE", "STATUS_OVERFLOW", "minimum_image",
           "REGISTRY", "Forcing", "LinearDamping", "OrnsteinUhlenbeck", "PairwiseOrnsteinUhlenbeck",
           "StochasticRescaling", "NoseHooverChain", "VirtualSites", "GeneralizedBorn",
           "FORCING_SIGNATURE", "FORCING_TYPE"]
