"""An MDAnalysis topology parser for H5MD files: elements, masses and charges from
``particles/trajectory/{species,mass,charge}`` (the H5MD 1.1 places; avimd writes them).

MDAnalysis registers a parser by its ``format`` when the class is defined, so importing this
module (which :mod:`avimd.io.h5md` does) makes ``MDAnalysis.Universe("run.h5md")`` carry masses.
Files without these datasets get what MDAnalysis gave before: atoms with no masses.
"""

import numpy as np
from ase.data import chemical_symbols
from MDAnalysis.core.topology import Topology
from MDAnalysis.core.topologyattrs import (Atomids, Atomtypes, Charges, Elements, Masses,
                                           Resids, Resnums, Segids)
from MDAnalysis.topology.base import TopologyReaderBase


class H5MDParser(TopologyReaderBase):
    """Species (atomic numbers), masses [amu] and charges [e] of an H5MD file's particles."""

    format = "H5MD"

    def parse(self, **kwargs):
        from .h5md import open_for_reading, particle_properties

        f, _ = open_for_reading(self.filename)
        with f:
            group = f["particles/trajectory"]
            n = group["position/value"].shape[1]
            species, masses, charges = particle_properties(group)
        attrs = [Atomids(np.arange(1, n + 1)), Resids(np.array([1])), Resnums(np.array([1])),
                 Segids(np.array(["SYSTEM"], dtype=object))]
        if species is not None and len(species) == n:
            symbols = np.array([chemical_symbols[int(z)] if 0 < z < len(chemical_symbols)
                                else "X" for z in species], dtype=object)
            attrs += [Elements(symbols), Atomtypes(symbols.copy())]
        if masses is not None and len(masses) == n:
            attrs.append(Masses(np.asarray(masses, dtype=np.float64)))
        if charges is not None and len(charges) == n:
            attrs.append(Charges(np.asarray(charges, dtype=np.float64)))
        return Topology(n, 1, 1, attrs=attrs)
