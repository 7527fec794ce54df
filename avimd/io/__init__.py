"""Trajectory and checkpoint input/output.

The names load on first use (PEP 562): ASE imports :mod:`avimd.io.ase_format` (its H5MD
reader, through the ``ase.ioformats`` entry point) whenever ``ase.io`` is imported, which must
not cost the writers' imports."""

import importlib

_EXPORTS = {"H5MDWriter": "h5md", "read_h5md_observables": "h5md"}

__all__ = ["H5MDWriter", "read_h5md_observables"]


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'avimd.io' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
