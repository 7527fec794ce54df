"""ASE ``.traj`` output of a simulation, with the overwrite and append rules of every avimd output.

Each frame is ``Simulation.get_atoms()``: synchronized positions and velocities, energy and
forces, the time in ``info["avimd_time"]``, and what the input atoms carried (charges, tags,
bonds), so a written frame can be fed back as input. ASE syncs the file after every frame.
"""

import os

from ..errors import InputError
from ..units import TIME_TOLERANCE
from .atomic import uninterrupted
from .paths import check_format_name, check_output_path


def complete_frames(path):
    """``(frames, cut)``: the frames of an ASE trajectory up to the first that cannot be read
    (a write cut short by a kill), and whether one was cut. Raises InputError when not even
    the file's header can be read."""
    from ase.io.trajectory import Trajectory

    try:
        reader = Trajectory(str(path))
    except Exception as err:
        raise InputError(f"trajectory {str(path)!r} cannot be read: {err}") from err
    frames, cut = [], False
    with reader:
        for i in range(len(reader)):
            try:
                frames.append(reader[i])
            except Exception:
                cut = True
                break
    return frames, cut


class TrajWriter:
    """Append frames of a :class:`~avimd.Simulation` to an ASE trajectory.

    Parameters
    ----------
    path : str or Path
        The ``.traj`` file.
    sim : avimd.Simulation
        What to sample (``write()`` takes its state at that moment).
    overwrite : bool
        Replace an existing file (default: an existing file is an error).
    append : bool
        Continue an existing file (a restart): frames later than the simulation's current time
        (written after the checkpoint it was loaded from) are dropped first.
    """

    def __init__(self, path, sim, overwrite=False, append=False):
        check_format_name(path, "TrajWriter: trajectory", "traj",
                          "for an H5MD file use H5MDWriter({name!r}, ...)")
        self.path = check_output_path(path, "trajectory", overwrite=overwrite or append)
        self.sim = sim
        self._writer = None
        self._closed = False
        self._mode = "w"
        if append and self.path.exists():
            self._trim_after(sim.time)
            self._mode = "a"

    def _trim_after(self, time):
        from ase.io.trajectory import Trajectory

        tol = TIME_TOLERANCE * max(abs(time), 1.0)
        frames, cut = complete_frames(self.path)
        keep = [a for a in frames if a.info.get("avimd_time", 0.0) <= time + tol]
        if len(keep) == len(frames) and not cut:
            return
        tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        try:
            with Trajectory(str(tmp), "w") as out:
                for a in keep:
                    out.write(a)
            os.replace(tmp, self.path)
        finally:
            if tmp.exists():
                tmp.unlink()

    def write(self):
        """Append the current state as one frame (ASE syncs it to disk)."""
        if self._closed:
            raise InputError(f"trajectory {str(self.path)!r}: write() after close()")
        if self._writer is None:
            from ase.io.trajectory import Trajectory

            self._writer = Trajectory(str(self.path), self._mode)
        atoms = self.sim.get_atoms()
        with uninterrupted():  # a Ctrl-C waits for the frame to be whole
            self._writer.write(atoms)

    def __call__(self):
        self.write()

    def close(self):
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
