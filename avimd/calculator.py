"""The project's potentials as an ASE calculator: :class:`PotentialCalculator`, defined in
:mod:`potentials.calculator` (the layer below, where every potential gets its own) and named
here for avimd's users (``avimd.PotentialCalculator``)."""

from potentials.calculator import PotentialCalculator

__all__ = ["PotentialCalculator"]
