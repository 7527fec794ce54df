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


class CompleteFrames:
    """The frames of an ASE trajectory, iterated one at a time (memory for one frame, whatever
    the file's length), up to the first that cannot be read (a write cut short by a kill);
    after an iteration, ``cut`` says whether one was cut. Iterating raises InputError when not
    even the file's header can be read."""

    def __init__(self, path):
        self.path, self.cut = path, False

    def __iter__(self):
        from ase.io.trajectory import Trajectory

        try:
            reader = Trajectory(str(self.path))
        except Exception as err:
            raise InputError(f"trajectory {str(self.path)!r} cannot be read: {err}") from err
        self.cut = False
        with reader:
            for i in range(len(reader)):
                try:
                    atoms = reader[i]
                except Exception:
                    self.cut = True
                    return
                yield atoms


def one_at_a_time(frames):
    """``frames`` (ASE Atoms read one at a time), each freed when the next is asked for. A
    frame read with its energy or forces would be cyclic garbage once dropped (every ASE
    calculator refers to itself through a bound method it keeps), which Python frees only at a
    full collection: dozens of frames' arrays would pile up between two. So the frame's
    calculator is emptied and detached when the consumer asks for the next frame: the frame
    is the consumer's until then."""
    for atoms in frames:
        yield atoms
        calc, atoms.calc = atoms.calc, None
        if calc is not None:
            vars(calc).clear()  # its results, its copy of the atoms and its self-reference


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
        """Drop the frames later than ``time`` (and one a kill cut short), reading the file a
        frame at a time (twice where frames are dropped): a long trajectory is never held in
        memory."""
        from ase.io.trajectory import Trajectory

        tol = TIME_TOLERANCE * max(abs(time), 1.0)

        def kept(atoms):
            return atoms.info.get("avimd_time", 0.0) <= time + tol

        frames, n_keep, n_read = CompleteFrames(self.path), 0, 0
        for atoms in one_at_a_time(frames):
            n_read += 1
            n_keep += kept(atoms)
        if n_keep == n_read and not frames.cut:
            return
        tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        try:
            with Trajectory(str(tmp), "w") as out:
                for atoms in one_at_a_time(CompleteFrames(self.path)):
                    if kept(atoms):
                        out.write(atoms)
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
