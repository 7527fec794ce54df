"""H5MD 1.1 trajectories (h5py) that MDAnalysis reads with or without a topology.

Layout (what MDAnalysis 2.x's H5MDReader accepts, see its module docs):

* ``h5md`` with ``version = [1, 1]``, ``author`` and ``creator``;
* ``particles/trajectory/{position,velocity,force}`` with ``value`` (frames, n, 3), ``step`` and
  ``time``: one sampling, hard-linked ``step``/``time`` datasets;
* ``particles/trajectory/box`` with ``dimension = 3`` and ``boundary``; on periodic systems a
  time-dependent ``edges`` (frames, 3), or (frames, 3, 3) the cell's rows for a triclinic box;
* ``observables/<name>`` (kinetic, potential and total energy, one potential energy per subsystem,
  linear and angular momentum, simulated time) sampled with the particles;
* ``particles/trajectory/{species,mass,charge}``: time-independent per-particle data (atomic
  numbers, masses [amu], charges [e]) where the H5MD specification puts them;
* ``connectivity/bonds`` (m, 2) when the simulation has bonds, and ``parameters/avimd`` with the
  subsystems' names, steps and particle counts.

MDAnalysis's H5MD reader takes positions, velocities, forces, box and time, and the
observables into ``ts.data``; ``observables/dt`` (the time since the previous frame [ps]) gives
it ``dt``. It has no H5MD topology parser, so masses need one: importing :mod:`avimd.io.h5md`
(``import avimd.io.h5md``, done by any avimd run) registers a parser for the H5MD format that
reads species, masses and charges from these datasets, so that ``MDAnalysis.Universe("run.h5md")``
has elements, masses and charges without a topology file.

A restarted run appends (``append=True``): the file is rewritten through a fresh copy (a killed
run's file may have stale free-space records that HDF5 would allocate over), then frames written
after the checkpoint's time are dropped. Before every frame the free disk space is checked, and
any error while writing raises an OSError naming the frame that failed (the frames before it
stay readable); ``write()`` after ``close()`` is refused.

Units: positions Å, velocities Å/ps, forces kJ/(mol Å) (MDAnalysis accepts no eV-based force unit),
time ps, energies eV, momenta in amu Å/ps and amu Å²/ps. Every frame is flushed to disk, so a run
killed at any point leaves a file holding every frame written before.
"""

import numpy as np

from potentials.base import flag

from .. import __version__
from ..errors import InputError
from ..units import KJ_PER_MOL, PS  # noqa: F401  (also this module's names)
from .atomic import uninterrupted
from .paths import check_format_name, check_output_path
FIELDS = ("position", "velocity", "force")
UNITS = {"position": "Angstrom", "velocity": "Angstrom ps-1", "force": "kJ mol-1 Angstrom-1"}


class H5MDWriter:
    """Append frames of a :class:`~avimd.Simulation` (or an :class:`~avimd.AVI`) to an H5MD file.

    ``write()`` takes the state of the simulation at that moment, so ``dyn.attach(writer,
    interval=n)`` works as with ASE's Trajectory.

    Parameters
    ----------
    path : str or Path
        The ``.h5md`` file to create. Its folder must exist.
    source : avimd.Simulation or avimd.AVI
        What to sample.
    fields : sequence of str
        Which of ``"position"``, ``"velocity"``, ``"force"`` to write (default all three).
    compression : str or None
        h5py compression filter (e.g. ``"gzip"``) for the per-particle arrays.
    precision : {"double", "single"}
        float64 or float32 for the per-particle arrays (observables stay float64).
    overwrite : bool
        Replace an existing file (otherwise that is an error).
    author : str
        The ``h5md/author`` name.

    Examples
    --------
    >>> writer = H5MDWriter("run.h5md", sim)                # doctest: +SKIP
    >>> sim.run(1000 * units.fs, writers=[writer], interval=10 * units.fs)  # doctest: +SKIP
    """

    def __init__(self, path, source, fields=FIELDS, compression=None, precision="double",
                 overwrite=False, author="N/A", append=False):
        fields = tuple(fields)
        unknown = [f for f in fields if f not in FIELDS]
        if unknown or not fields:
            raise InputError(f"H5MDWriter: fields must be a non-empty subset of {FIELDS}, "
                             f"got {fields}")
        if precision not in ("double", "single"):
            raise InputError(f"H5MDWriter: precision must be 'double' or 'single', "
                             f"got {precision!r}")
        flag(overwrite, "overwrite", "H5MDWriter")
        flag(append, "append", "H5MDWriter")
        check_format_name(path, "H5MDWriter: H5MD file", "h5md",
                          "for ASE's format use TrajWriter({name!r}, ...)")
        self.path = check_output_path(path, "H5MD file", overwrite=overwrite or append)
        self.append = bool(append) and self.path.exists()
        self.dyn = source if hasattr(source, "sim") else None
        self.sim = source.sim if self.dyn is not None else source
        # an AVI on a cell turned into its standard form writes in the atoms' frame, the
        # cell as its three rows
        turned = getattr(self.dyn, "frame_rotation", None) is not None
        self._out = self.dyn.to_atoms_frame if turned else (lambda vectors: vectors)
        self._triclinic = len(self.sim.box) == 6 or turned
        self.fields = fields
        self.compression = compression
        self.dtype = np.float64 if precision == "double" else np.float32
        self.author = author
        self._file = None
        self._closed = False
        self.frames = 0
        names = getattr(self.sim, "names", [])
        bad = [n for n in names if "/" in n or not n.isascii() or not n.isprintable() or
               n in (".", "..")]
        if bad:
            raise InputError(f"H5MDWriter: subsystem name {bad[0]!r} cannot name an H5MD "
                             "observable (use printable ASCII without '/')")
        if self.append:  # now: the frames after the simulation's present time are dropped
            self._open()

    # -------------------------------------------------------------- writing
    def _open(self):
        import h5py

        if self.append:
            return self._reopen()
        try:
            f = h5py.File(self.path, "w")
        except OSError as err:
            raise InputError(f"H5MD file {str(self.path)!r} cannot be created: {err}") from err
        n = self.sim.n_atoms
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1], dtype=np.int32)
        h.create_group("author").attrs["name"] = self.author
        c = h.create_group("creator")
        c.attrs["name"] = "avimd"
        c.attrs["version"] = __version__
        traj = f.create_group("particles/trajectory")
        box = traj.create_group("box")
        box.attrs["dimension"] = 3
        box.attrs["boundary"] = np.array([b"periodic" if p else b"none" for p in self.sim.pbc])
        first = None
        for name in self.fields:
            g = traj.create_group(name)
            g.create_dataset("value", (0, n, 3), maxshape=(None, n, 3), chunks=(1, n, 3),
                             dtype=self.dtype, compression=self.compression)
            g["value"].attrs["unit"] = UNITS[name]
            if first is None:
                first = g
                g.create_dataset("step", (0,), maxshape=(None,), dtype=np.int64, chunks=(1024,))
                g.create_dataset("time", (0,), maxshape=(None,), dtype=np.float64,
                                 chunks=(1024,))
                g["time"].attrs["unit"] = "ps"
            else:
                g["step"] = first["step"]
                g["time"] = first["time"]
        if self.sim.pbc.any():
            e = box.create_group("edges")
            shape = (3, 3) if self._triclinic else (3,)  # H5MD: a matrix for a triclinic box
            e.create_dataset("value", (0, *shape), maxshape=(None, *shape), dtype=np.float64,
                             chunks=(1024, *shape))
            e["value"].attrs["unit"] = "Angstrom"
            e["step"] = first["step"]
            e["time"] = first["time"]
        obs = f.create_group("observables")
        broken = getattr(self.sim, "not_conserved", {})
        if broken:  # for avimd check: what this run does not conserve, and why
            import json

            obs.attrs["avimd_not_conserved"] = json.dumps(broken)
        for name, shape, unit in self._observable_specs():
            g = obs.create_group(name)
            g.create_dataset("value", (0, *shape), maxshape=(None, *shape), dtype=np.float64,
                             chunks=(1024, *shape))
            g["value"].attrs["unit"] = unit
            g["step"] = first["step"]
            g["time"] = first["time"]
        bonds = self._bonds()
        if bonds is not None:
            con = f.create_group("connectivity")
            con.create_dataset("bonds", data=bonds)
            con["bonds"].attrs["particles_group"] = traj.ref
        par = f.create_group("parameters/avimd")
        par.create_dataset("subsystem_names", data=np.array(self.sim.names, dtype="S"))
        par.create_dataset("subsystem_dt_ps", data=np.array([s.dt / PS for s in
                                                             self.sim.subsystems]))
        par.create_dataset("subsystem_potentials", data=np.array(
            [type(s.potential).__name__ for s in self.sim.subsystems], dtype="S"))
        par.create_dataset("masses", data=self.sim.masses)
        par.create_dataset("species", data=self.sim.numbers)
        traj.create_dataset("species", data=self.sim.numbers.astype(np.int32))
        traj.create_dataset("mass", data=self.sim.masses)
        traj["mass"].attrs["unit"] = "amu"
        charges = getattr(self.sim, "_carried_arrays", {}).get("initial_charges")
        if charges is not None:
            traj.create_dataset("charge", data=np.asarray(charges, dtype=np.float64))
            traj["charge"].attrs["unit"] = "e"
        f.flush()
        self._file = f

    def _reopen(self):
        """Continue an existing avimd H5MD file of this system at the simulation's time.

        The file is first copied object by object into a fresh file that then replaces it
        (``os.replace``: the old one stays if the copy fails): a run killed while writing can
        leave a file whose frames read back but whose free-space records are stale, and
        writing into it in place made HDF5 allocate over live data and crash the restarted
        run (a segmentation fault; ``tests/test_fault_injection.py``). The copy is written by
        this process alone, so its records are whole."""
        import os

        import h5py

        where = f"H5MD file {str(self.path)!r}"
        fresh = self.path.with_name(self.path.name + ".restart")
        try:
            with h5py.File(self.path, "r") as old, h5py.File(fresh, "w") as new:
                for key, value in old.attrs.items():
                    new.attrs[key] = value
                for key in old:
                    old.copy(old[key], new, name=key)
            os.replace(fresh, self.path)
            f = h5py.File(self.path, "a")
        except (OSError, RuntimeError, KeyError) as err:
            fresh.unlink(missing_ok=True)
            raise InputError(f"{where} cannot be opened to append: {err}") from err
        try:
            traj = f["particles/trajectory"]
            first = traj[self.fields[0]]
            shape = first["value"].shape
            names = [x.decode() for x in f["parameters/avimd/subsystem_names"][()]]
            if shape[1:] != (self.sim.n_atoms, 3) or names != list(self.sim.names) or \
                    any(name not in traj for name in self.fields):
                raise InputError(f"{where} is from another system or written with other fields "
                                 f"({shape[1]} particles, subsystems {names}, fields "
                                 f"{[k for k in FIELDS if k in traj]}): cannot append")
            times = first["time"][()]
        except (KeyError, OSError) as err:
            f.close()
            raise InputError(f"{where} is not an avimd H5MD file: cannot append "
                             f"({err})") from err
        except InputError:
            f.close()
            raise
        keep = int(np.count_nonzero(times <= self.sim.time / PS * (1 + 1e-12) + 1e-15))
        resizable = [traj[name]["value"] for name in self.fields] + \
            [first["step"], first["time"]] + \
            ([traj["box/edges/value"]] if "edges" in traj["box"] else []) + \
            [f["observables"][name]["value"] for name in f["observables"]]
        for d in resizable:
            d.resize(keep, axis=0)
        f.flush()
        self._file = f
        self.frames = keep
    def _observable_specs(self):
        specs = [("kinetic_energy", (), "eV"), ("potential_energy", (), "eV"),
                 ("total_energy", (), "eV"), ("linear_momentum", (3,), "amu Angstrom ps-1"),
                 ("angular_momentum", (3,), "amu Angstrom2 ps-1"), ("time", (), "ps"),
                 ("dt", (), "ps"), ("momentum_scale", (), "amu Angstrom ps-1"),
                 ("angular_momentum_scale", (), "amu Angstrom2 ps-1")]
        specs += [(f"potential_energy_{name}", (), "eV") for name in self.sim.names]
        return specs

    def _bonds(self):
        from potentials import HarmonicBond, QuarticBond

        found = [s.potential.terms for s in self.sim.subsystems
                 if isinstance(s.potential, (HarmonicBond, QuarticBond))
                 and len(s.potential.terms)]
        return np.concatenate(found) if found else None

    def write(self):
        """Append the simulation's current (synchronized) state as one frame and flush.

        Raises OSError naming the frame if it cannot be written (no space left, an I/O error):
        the frames before it stay readable."""
        if self._closed:
            raise InputError(f"H5MD file {str(self.path)!r}: write() after close() (it would "
                             "replace the frames written); open a new writer with append=True")
        if self._file is None:
            self._open()
        self._check_space()
        try:
            with uninterrupted():  # a Ctrl-C waits for the frame to be whole
                self._write_frame()
        except Exception as err:
            self._abandon()
            raise OSError(f"H5MD file {str(self.path)!r}: frame {self.frames} could not be "
                          f"written ({type(err).__name__}: {err}); frames 0..{self.frames - 1} "
                          "were written before it") from err

    def _frame_bytes(self):
        n = self.sim.n_atoms
        return len(self.fields) * n * 3 * np.dtype(self.dtype).itemsize + \
            8 * (16 + len(self.sim.names))

    def _check_space(self):
        """Refuse a frame that the disk cannot hold (HDF5 does not always say, and a file whose
        last flush failed can be unreadable)."""
        import os

        try:
            st = os.statvfs(self.path.parent if str(self.path.parent) else ".")
        except OSError:
            return
        free = st.f_bavail * st.f_frsize
        need = 2 * self._frame_bytes() + (256 << 10)
        if free < need:
            raise OSError(f"H5MD file {str(self.path)!r}: no space left for frame {self.frames} "
                          f"({free} bytes free, {need} needed); frames 0..{self.frames - 1} "
                          "are on disk")

    def _abandon(self):
        """After a failed frame: close what can be closed and refuse further writes."""
        f, self._file = self._file, None
        self._closed = True
        if f is not None:
            try:
                f.close()
            except Exception:
                pass

    def _write_frame(self):
        f, sim = self._file, self.sim
        i = self.frames
        step = self.dyn.nsteps if self.dyn is not None else i
        out = self._out
        data = {"position": out(sim.get_positions()), "velocity": out(sim.get_velocities()) * PS,
                "force": out(sim.get_forces()) / KJ_PER_MOL}
        traj = f["particles/trajectory"]
        first = traj[self.fields[0]]
        for name in self.fields:
            d = traj[name]["value"]
            d.resize(i + 1, axis=0)
            d[i] = data[name]
        if "edges" in traj["box"]:
            d = traj["box/edges/value"]
            d.resize(i + 1, axis=0)
            d[i] = out(sim.cell) if self._triclinic else np.diag(sim.cell)
        ke, energies = sim.kinetic_energy(), sim.potential_energy(per_subsystem=True)
        pe = sum(energies.values())
        values = {"kinetic_energy": ke, "potential_energy": pe, "total_energy": ke + pe,
                  "linear_momentum": out(sim.linear_momentum()) * PS,
                  "angular_momentum": out(sim.angular_momentum()) * PS, "time": sim.time / PS}
        from ..diagnostics import momentum_scales

        p_scale, l_scale = momentum_scales(data["position"], sim.masses,
                                          out(sim.state.velocities))
        values["momentum_scale"] = p_scale * PS
        values["angular_momentum_scale"] = l_scale * PS
        values.update({f"potential_energy_{k}": e for k, e in energies.items()})
        # the time since the previous frame: MDAnalysis reads observables into ts.data, where
        # ts.dt finds it (the first frame gets the second's interval when that is written)
        times = first["time"]
        values["dt"] = float(sim.time / PS - times[i - 1]) if i > 0 else 0.0
        if i == 1:
            obs_dt = f["observables/dt/value"]
            obs_dt[0] = values["dt"]
        obs = f["observables"]
        for name, value in values.items():
            d = obs[name]["value"]
            d.resize(i + 1, axis=0)
            d[i] = value
        # the shared step and time go last, after the rest is on disk: a frame counts once its
        # time is written, so a write cut short (a kill) leaves at most a partial row beyond the
        # frames that count. One flush would not do: HDF5 writes its cached chunks in no set
        # order, and a kill inside that flush could leave the time on disk but not the positions
        f.flush()
        for key in ("step", "time"):
            first[key].resize(i + 1, axis=0)
        first["step"][i] = step
        first["time"][i] = sim.time / PS
        f.flush()
        self.frames += 1

    def __call__(self):
        self.write()

    def close(self):
        """Close the file; later writes are refused."""
        self._closed = True
        if self._file is not None:
            f, self._file = self._file, None
            try:
                f.close()
            except Exception as err:
                raise OSError(f"H5MD file {str(self.path)!r}: closing failed ({err}); the "
                              f"{self.frames} frames were flushed before") from err

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


#: Reads of a file a run in progress is writing, 0.2 s apart, before giving up (a read that
#: meets the writer mid-frame fails; the next one finds the frame done).
IN_PROGRESS_TRIES = 3


def open_for_reading(path):
    """``(file, in_progress)``: an H5MD file opened read-only. A file that another process
    holds open for writing (a run in progress, whose HDF5 lock refuses every other opener) is
    opened without the lock, ``in_progress`` True: the writer flushes every frame and writes
    its time last, so the frames it finished are on disk and one it is writing is left out."""
    import h5py

    try:
        return h5py.File(path, "r"), False
    except OSError as err:
        if "lock" not in str(err):  # (HDF5: "unable to lock file, errno = 11")
            _refuse_ase_trajectory(path)
            raise
    try:
        return h5py.File(path, "r", locking=False), True
    except OSError as err:  # met the writer mid-frame
        raise BeingWritten(str(err)) from err


def _refuse_ase_trajectory(path):
    """Name an ASE trajectory under an H5MD name (ASE's Trajectory, and MolecularDynamics'
    ``trajectory=``, write their own format whatever the name) for what it is."""
    from pathlib import Path

    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return
    if head == b"- of Ulm":  # ASE's ULM format (ase.io.ulm)
        raise InputError(f"{str(path)!r} is an ASE trajectory (ase.io.Trajectory's format, "
                         f"which ASE writes under any name), not an H5MD file: rename it "
                         f"{str(Path(path).with_suffix('.traj'))!r} and read it there")


class BeingWritten(OSError):
    """An H5MD file another process is writing could not be opened at this moment."""


def particle_properties(traj):
    """``(species, masses, charges)``: the time-independent per-particle datasets of an H5MD
    ``particles/trajectory`` group, each None where the file has none."""
    return tuple(traj[name][()] if name in traj else None
                 for name in ("species", "mass", "charge"))


def periodic_axes(traj):
    """The three periodic flags of an H5MD ``particles/trajectory`` group's box (its
    ``boundary``: "periodic" or "none", as bytes or str; none where it has no boundary)."""
    boundary = traj["box"].attrs.get("boundary", [b"none"] * 3)
    return [b in (b"periodic", "periodic") for b in boundary]


def read_h5md_observables(path, notes=None):
    """``(time_ps, {name: values}, periodic)`` from an avimd H5MD file's observables: for a
    file a run in progress is writing, the frames it has finished (said in the list ``notes``
    when one is given)."""
    import time

    for attempt in range(IN_PROGRESS_TRIES):
        in_progress = False
        try:
            f, in_progress = open_for_reading(path)
            with f:
                # the times first: the writer writes them last, so every observable then has
                # at least as many rows, even in a file a run in progress goes on writing
                obs = f["observables"]
                traj = f["particles/trajectory"]
                field = next((name for name in FIELDS if name in traj), None)
                t = traj[field]["time"][()] if field is not None else obs["time"]["value"][()]
                series = {name: obs[name]["value"][()] for name in obs}
                periodic = any(periodic_axes(traj))
            break
        except InputError:  # (a ValueError) said already what the file is
            raise
        except (OSError, KeyError, TypeError, ValueError) as err:
            if not (in_progress or isinstance(err, BeingWritten)):
                raise InputError(f"H5MD file {str(path)!r} is corrupt, truncated or not an "
                                 f"avimd H5MD file: {err}") from err
            if attempt + 1 == IN_PROGRESS_TRIES:  # caught mid-frame each time
                raise InputError(f"H5MD file {str(path)!r} is open for writing in another "
                                 f"process (a run in progress) and could not be read while it "
                                 f"writes: {err}; try again, or when the run has finished") \
                    from err
            time.sleep(0.2)
    if len(t) == 0:
        raise InputError(f"H5MD file {str(path)!r} holds no frames")
    if in_progress and notes is not None:
        notes.append("the file is open for writing in another process (a run in progress): "
                     "these are the frames it has finished")
    # a frame counts once its time is written (the writer's last step): a row beyond that is
    # a write cut short by a kill, and is left out; fewer rows than times is corruption
    short = {name: len(v) for name, v in series.items() if len(v) < len(t)}
    if short:
        name = sorted(short)[0]
        raise InputError(f"H5MD file {str(path)!r} is inconsistent: observable {name!r} has "
                         f"{short[name]} frames, time has {len(t)}")
    return t, {name: v[:len(t)] for name, v in series.items()}, periodic


def _register_mdanalysis_parser():
    """Teach MDAnalysis to read species, masses and charges of H5MD files (its own H5MD support
    has no topology parser: a Universe of an .h5md alone has no masses)."""
    try:
        from .h5md_topology import H5MDParser  # noqa: F401  (registers itself by its format)
    except ImportError:  # MDAnalysis absent or changed: the files stay plain H5MD
        pass


_register_mdanalysis_parser()
