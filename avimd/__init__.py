"""avimd: asynchronous variational integrators for particle and molecular dynamics.

Particles are grouped into subsystems, each a potential with its own particles and time step;
a compiled event loop advances them asynchronously (Lew, Marsden, Ortiz and West 2003).
"""

from .errors import InputError, SimulationError
from .simulation import Simulation
from .subsystems import Subsystem

__version__ = "0.1.0"

__all__ = ["Simulation", "Subsystem", "InputError", "SimulationError", "__version__"]
