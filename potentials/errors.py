"""Exceptions raised by avimd.

Every error names what is wrong: the subsystem (by name and position in the list), the particle,
the offending value and, where there is one, the likely fix.
"""


class InputError(ValueError):
    """Bad input detected before anything runs (a step, an index, a mass, a cutoff...)."""


class SimulationError(RuntimeError):
    """A run that cannot continue (non-finite forces or velocities, a failing Python potential).

    Attributes
    ----------
    time : float
        Simulated time [ASE time units] of the event that failed.
    subsystem : str or None
        Name of the subsystem whose event failed.
    particle : int or None
        Global index of the first offending particle, where one is known.
    """

    def __init__(self, message, time=None, subsystem=None, particle=None):
        super().__init__(message)
        self.time = time
        self.subsystem = subsystem
        self.particle = particle


def where(name, index):
    """The standard way errors name a subsystem: ``subsystem 'bonds' (#0)``."""
    return f"subsystem {name!r} (#{index})"
