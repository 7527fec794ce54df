"""Unit constants and time tolerances, in one place (ASE units inside: Å, eV, amu, ASE time).

Every module that converts to or from what a user reads (fs and ps in configs and reports, ps
and kJ/mol in H5MD) takes its factors from here, and every comparison of event times uses the
one tolerance below.
"""

from ase import units

from .errors import InputError

FS = units.fs  #: one femtosecond in ASE time units
PS = 1000.0 * units.fs  #: one picosecond in ASE time units
NS = 1e6 * units.fs  #: one nanosecond in ASE time units
FS_PER_PS = 1000.0
KJ_PER_MOL = units.kJ / units.mol  #: one kJ/mol in eV
BAR = units.bar  #: one bar in eV/Å³ (pressures are reported in bar, as LAMMPS metal and OpenMM)

#: Relative tolerance under which two times (or a time and a whole number of steps or
#: intervals) count as equal: of the smallest step for event times (an event within it of the
#: end of a run is processed in that run), of the interval for sampling and output intervals.
TIME_TOLERANCE = 1e-9


def whole_multiple(ratio, rel=TIME_TOLERANCE):
    """True when ``ratio`` (an interval over a step) is a whole number >= 1, to ``rel``."""
    k = round(ratio)
    return k >= 1 and abs(ratio - k) <= rel * max(1.0, abs(ratio))


def is_quantity(value):
    """True for a unit-carrying quantity of OpenMM (``openmm.unit.Quantity``) or its
    forerunner simtk, told by its methods so that OpenMM need not be imported to ask."""
    return hasattr(value, "value_in_unit") and hasattr(value, "unit")


def time_from_quantity(value, what):
    """A Quantity of time (``2 * openmm.unit.femtosecond``) in ASE time units; InputError,
    naming ``what``, for a Quantity of anything else."""
    from openmm import unit

    try:
        return float(value.value_in_unit(unit.femtosecond)) * FS
    except TypeError:
        raise InputError(f"{what} is {value}, not a time (give a Quantity in femtoseconds or "
                         "picoseconds, or a number in ASE time units: 2 * ase.units.fs)") \
            from None
