"""Exceptions raised by avimd (defined in :mod:`potentials.errors`, the layer below, so that the
kernels package imports nothing from avimd; these are the same classes).

Every error names what is wrong: the subsystem (by name and position in the list), the particle,
the offending value and, where there is one, the likely fix.
"""

from potentials.errors import InputError, SimulationError, where

__all__ = ["InputError", "SimulationError", "where"]
