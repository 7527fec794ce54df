"""avimd: asynchronous variational integrators for particle and molecular dynamics.

Particles are grouped into subsystems, each a potential with its own particles and time step;
a compiled event loop advances them asynchronously (Lew, Marsden, Ortiz and West 2003).

The names below load on first use (PEP 562), so ``avimd --help`` and ``import avimd`` cost no
Numba compilation; the public submodules (``avimd.build``, ``avimd.topology``,
``avimd.calculator``, ``avimd.compare``, ...) are reachable as attributes of the package.
"""

__version__ = "0.1.0"

import importlib  # noqa: E402
import importlib.util  # noqa: E402
from pathlib import Path  # noqa: E402


def _check_potentials_package():
    """A user's own ``potentials.py`` (or folder) ahead on sys.path hides avimd's kernels
    package: say so instead of failing later with an unrelated AttributeError."""
    spec = importlib.util.find_spec("potentials")
    if spec is None:
        raise ImportError("avimd: the 'potentials' package (installed with avimd) is missing; "
                          "reinstall with python -m pip install avimd")
    locations = list(spec.submodule_search_locations or [])
    ours = any((Path(loc) / "kernel.py").is_file() and (Path(loc) / "pair.py").is_file()
               for loc in locations)
    if not ours:
        where = spec.origin or (locations[0] if locations else "?")
        raise ImportError(f"avimd: {where} shadows avimd's 'potentials' package (it comes "
                          "first on sys.path, e.g. a potentials.py in the current folder); "
                          "rename that file or folder")


_check_potentials_package()

from potentials import _cache_guard  # noqa: E402, F401  (checks the caches: see its module)

from .errors import InputError, SimulationError  # noqa: E402

#: Public names and the submodule that defines each.
_EXPORTS = {"Simulation": "simulation", "Subsystem": "subsystems", "AVI": "integrator",
            "PotentialCalculator": "calculator", "H5MDWriter": "io.h5md",
            "Damping": "thermostats", "Langevin": "thermostats", "Bussi": "thermostats",
            "NoseHoover": "thermostats",
            "PairwiseLangevin": "thermostats", "BondConstraints": "holonomic",
            "RigidBodies": "holonomic", "LinearConstraints": "holonomic",
            "EnergySteppingAVI": "energy_steps"}
#: Public submodules, importable as attributes (``avimd.build.water_box``).
_SUBMODULES = ("build", "topology", "calculator", "compare", "config", "diagnostics", "io",
               "simulation", "subsystems", "integrator", "schedule", "system", "cli", "errors",
               "thermostats", "holonomic", "clusters", "constraints", "rigid", "forcefield",
               "energy_steps")

__all__ = ["Simulation", "Subsystem", "AVI", "PotentialCalculator", "H5MDWriter", "Damping",
           "Langevin", "Bussi", "NoseHoover", "PairwiseLangevin", "BondConstraints", "RigidBodies",
           "LinearConstraints", "EnergySteppingAVI", "InputError", "SimulationError",
           "__version__"]


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'avimd' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | set(_SUBMODULES))
