"""Trajectory and checkpoint input/output."""

from .h5md import H5MDWriter, read_h5md_observables

__all__ = ["H5MDWriter", "read_h5md_observables"]
