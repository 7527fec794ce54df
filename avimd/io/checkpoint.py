"""Checkpoints: the full integrator state as data (a numpy .npz archive, never a pickle).

Stored: particle state (x, v and each particle's last event time t_a), masses, numbers, cell and
pbc; every subsystem's name, step, particles, potential class and parameters (JSON), tick count
and next event time (the event queue is rebuilt from these); the potentials' workspaces (neighbor
lists); simulated time.
"""

import json
import os
import zipfile
from pathlib import Path

import numpy as np
from ase import Atoms

from .. import schedule
from ..errors import InputError
from ..subsystems import Subsystem, Work
from .paths import check_output_path

FORMAT = "avimd-checkpoint-2"  # 2: workspaces by span (shared neighbour lists)
# the event queue is rebuilt; the last events' energies and forces serve reports at tick times
STATE = ("_x", "_v", "_t_last", "_j", "_next_t", "_last_e", "_last_f")


def _jsonable(value):
    a = np.asarray(value)
    return a.tolist() if a.ndim else a.item()


def save(sim, path, overwrite=False, extra=None):
    path = check_output_path(path, "checkpoint", overwrite=overwrite)
    pk = sim._packed
    specs = [{"potential": type(s.potential).__name__,
              "parameters": {k: _jsonable(v) for k, v in s.potential.parameters().items()}}
             for s in sim.subsystems]
    arrays = {name.lstrip("_"): getattr(sim, name) for name in STATE}
    arrays.update(
        format=np.array(FORMAT), time=np.array(sim.time), numbers=sim.numbers,
        masses=sim.masses, cell=sim.cell, pbc=sim.pbc, names=np.array(sim.names),
        dt=pk.h, part_ptr=pk.part_ptr, part=pk.part, specs=np.array(json.dumps(specs)),
        span=sim._work.span, iw=sim._work.iw, fw=sim._work.fw,
        extra=np.array(json.dumps(extra or {})), unkept=np.array(sim._unkept))
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)  # atomic: the previous checkpoint survives any crash before this
    finally:
        if tmp.exists():
            tmp.unlink()


def _read(path):
    path = Path(path)
    if not path.is_file():
        raise InputError(f"checkpoint {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        if str(data["format"]) != FORMAT:
            raise InputError(f"checkpoint {str(path)!r} has format {data['format']!s}, "
                             f"expected {FORMAT}")
        data["specs"] = json.loads(str(data["specs"]))
        data["extra"] = json.loads(str(data["extra"]))
    except InputError:
        raise
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
        raise InputError(f"checkpoint {str(path)!r} is corrupt or truncated "
                         f"({type(err).__name__}: {err})") from err
    return data


def load(cls, path, subsystems=None, atoms=None):
    """Return ``(simulation, extra)`` from the checkpoint at ``path``."""
    from potentials import REGISTRY

    data = _read(path)
    n = len(data["numbers"])
    names = [str(x) for x in data["names"]]
    parts = [data["part"][data["part_ptr"][k]:data["part_ptr"][k + 1]]
             for k in range(len(names))]
    if atoms is not None and len(atoms) != n:
        raise InputError(f"checkpoint {str(path)!r} is from a different system: it has {n} "
                         f"atoms, the atoms given have {len(atoms)}")
    if subsystems is None:
        subsystems = []
        for name, dt, p, spec in zip(names, data["dt"], parts, data["specs"]):
            pot_cls = REGISTRY.get(spec["potential"])
            if pot_cls is None:
                raise InputError(f"checkpoint {str(path)!r}: subsystem {name!r} uses "
                                 f"{spec['potential']}, which cannot be rebuilt from data; pass "
                                 "the subsystems (all of them) with subsystems=[...]")
            subsystems.append(Subsystem(pot_cls(**spec["parameters"]), float(dt), particles=p,
                                        name=name))
    else:
        subsystems = list(subsystems)
        if len(subsystems) != len(names):
            raise InputError(f"checkpoint {str(path)!r} is from a different system: it has "
                             f"{len(names)} subsystems ({', '.join(names)}), "
                             f"{len(subsystems)} were given")
    system = Atoms(numbers=data["numbers"], positions=data["x"], cell=data["cell"],
                   pbc=data["pbc"], masses=data["masses"])
    sim = cls.__new__(cls)
    sim._setup(system, subsystems)
    for k, (name, dt, p, spec) in enumerate(zip(names, data["dt"], parts, data["specs"])):
        here = sim.subsystems[k]
        got = (sim.names[k], here.dt, type(here.potential).__name__)
        want = (name, float(dt), spec["potential"])
        same_particles = np.array_equal(sim._packed.part[sim._packed.part_ptr[k]:
                                                         sim._packed.part_ptr[k + 1]], p)
        if got != want or not same_particles:
            raise InputError(f"checkpoint {str(path)!r} is from a different system: subsystem "
                             f"#{k} there is {want} on {len(p)} particles, here {got} on "
                             f"{sim._packed.part_ptr[k + 1] - sim._packed.part_ptr[k]}")
    for name in STATE:
        getattr(sim, name)[...] = data[name.lstrip("_")]
    sim._queue = schedule.build(sim._packed.h, sim._next_t)
    sim._work = Work(data["span"].copy(), data["iw"].copy(), data["fw"].copy())
    sim._time = float(data["time"])
    sim._unkept = bool(data["unkept"]) if "unkept" in data else False
    sim._report = None
    return sim, data["extra"]
