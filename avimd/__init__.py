"""avimd: asynchronous variational integrators for particle and molecular dynamics.

Particles are grouped into subsystems, each a potential with its own particles and time step;
a compiled event loop advances them asynchronously (Lew, Marsden, Ortiz and West 2003).
"""

__version__ = "0.1.0"

from . import _cache_guard  # noqa: E402

_cache_guard.check()  # before any cached kernel loads: see avimd/_cache_guard.py

from .errors import InputError, SimulationError  # noqa: E402
from .simulation import Simulation  # noqa: E402
from .subsystems import Subsystem  # noqa: E402
from .io.h5md import H5MDWriter  # noqa: E402
from .integrator import AVI  # noqa: E402

__all__ = ["Simulation", "Subsystem", "AVI", "H5MDWriter", "InputError", "SimulationError",
           "__version__"]
