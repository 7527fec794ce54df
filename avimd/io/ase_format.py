"""ASE reads H5MD files: ``ase.io.read("run.h5md", ":")``, ``ase gui run.h5md``.

Registered with ASE through the ``ase.ioformats`` entry point (``setup.cfg``), so any ASE in an
environment where avimd is installed knows the format by its ``.h5md`` extension. This module
is what that entry point loads whenever ``ase.io`` is imported: it imports nothing heavy until
a file is read.

Each frame becomes an :class:`ase.Atoms` with the file's species, masses and charges, its
positions [Å], momenta (from the velocities: Å/ps into ASE units), cell and pbc, and a
SinglePointCalculator with its potential energy [eV] and forces (kJ/(mol Å) into eV/Å) where
the file has them; ``atoms.info["avimd_time"]`` is its time in ASE units (what avimd's own
``.traj`` frames carry). A frame counts once its time is written (the writer's last step), so a
file a run in progress is writing reads up to the frames it has finished
(:func:`avimd.io.h5md.open_for_reading`). The layout read is H5MD 1.1's
``particles/trajectory`` as avimd writes it (:mod:`avimd.io.h5md`).
"""

from ase.io.formats import ExternalIOFormat

#: What the ``ase.ioformats`` entry point hands ASE: many frames, read from a file name.
H5MD = ExternalIOFormat(desc="H5MD trajectory (avimd)", code="+S",
                        module="avimd.io.ase_format", ext="h5md")


def read_h5md(filename, index=-1):
    """The frames ``index`` (an int or a slice) of the H5MD file ``filename`` as Atoms, one at
    a time (``ase.io.iread`` holds one frame in memory, not the file)."""
    import numpy as np
    from ase import Atoms
    from ase.calculators.singlepoint import SinglePointCalculator

    from ..errors import InputError
    from ..units import KJ_PER_MOL, PS
    from .h5md import open_for_reading, particle_properties, periodic_axes

    f, _ = open_for_reading(filename)
    with f:
        try:
            traj = f["particles/trajectory"]
            position = traj["position"]
            times = position["time"][()]
            n = position["value"].shape[1]
            numbers, masses, charges = particle_properties(traj)
            if numbers is None:
                numbers = np.zeros(n, int)
            pbc = periodic_axes(traj)
            edges = traj["box/edges/value"] if "edges" in traj["box"] else None
            velocity = traj["velocity/value"] if "velocity" in traj else None
            force = traj["force/value"] if "force" in traj else None
            obs = f["observables"] if "observables" in f else {}
            energy = obs["potential_energy/value"] if "potential_energy" in obs else None
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"H5MD file {str(filename)!r} is not an H5MD trajectory avimd "
                             f"reads (particles/trajectory/position with its time): "
                             f"{err}") from err
        frames = range(len(times))  # rows beyond the times: a frame cut short
        if isinstance(index, slice):
            frames = frames[index]
        else:
            try:
                frames = [frames[index]]
            except IndexError:
                raise IndexError(f"H5MD file {str(filename)!r}: frame {index} is not among "
                                 f"its {len(times)} frames") from None
        for i in frames:
            cell = None
            if edges is not None:
                e = np.asarray(edges[i], dtype=np.float64)
                cell = e if e.ndim == 2 else np.diag(e)
            atoms = Atoms(numbers=numbers, positions=position["value"][i], cell=cell, pbc=pbc)
            if masses is not None:
                atoms.set_masses(masses)
            if charges is not None:
                atoms.set_initial_charges(charges)
            if velocity is not None:
                atoms.set_momenta(atoms.get_masses()[:, None] * velocity[i] / PS,
                                  apply_constraint=False)
            atoms.info["avimd_time"] = float(times[i]) * PS
            results = {}
            if energy is not None and len(energy) > i:
                results["energy"] = results["free_energy"] = float(energy[i])
            if force is not None:
                results["forces"] = np.asarray(force[i], dtype=np.float64) * KJ_PER_MOL
            if results:
                atoms.calc = SinglePointCalculator(atoms, **results)
            yield atoms
