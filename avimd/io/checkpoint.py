"""Checkpoints: the full integrator state as data (a numpy .npz archive, never a pickle).

Stored: particle state (x, v and each particle's last event time t_a), masses, numbers, cell and
pbc; every subsystem's name, step, phase, particles, potential class and parameters (JSON, the
seeds of stochastic ones included), tick count, next event time and a forcing's work so far
(the event queue is rebuilt from these); the potentials' workspaces (neighbor lists); the
constraints (JSON) with the rigid bodies' state and shapes; simulated time.
"""

import json
import os
import zipfile
from pathlib import Path

import numpy as np
from ase import Atoms, units

from .. import schedule
from ..errors import InputError
from ..subsystems import Subsystem, Work
from .atomic import uninterrupted
from ..units import TIME_TOLERANCE
from .paths import check_output_path

FORMAT = "avimd-checkpoint-3"  # 2: workspaces by span (shared neighbour lists); 3: phases,
# forcings' work. The event queue is rebuilt; the last events' energies and forces serve reports
# at tick times. The random state of stochastic subsystems is their tick counts and seeds
# (counter-based noise, potentials.noise), so it is restored bit for bit with them.
STATE = ("_x", "_v", "_t_last", "_j", "_next_t", "_last_e", "_last_f", "_work_done")


def _jsonable(value):
    a = np.asarray(value)
    return a.tolist() if a.ndim else a.item()


def save(sim, path, overwrite=False, extra=None):
    path = check_output_path(path, "checkpoint", overwrite=overwrite)
    pk = sim._packed
    specs = [{"potential": type(s.potential).__name__,
              "parameters": {k: _jsonable(v) for k, v in s.potential.parameters().items()}}
             for s in sim.subsystems]
    state = sim.state
    arrays = {"x": state.positions, "v": state.velocities, "t_last": state.clocks,
              "j": state.ticks, "next_t": state.next_times, "work_done": state.work,
              "last_e": sim._last_e, "last_f": sim._last_f, "keys": state.keys}
    arrays.update(
        format=np.array(FORMAT), time=np.array(state.time), numbers=sim.numbers,
        masses=sim.masses, cell=sim.cell, pbc=sim.pbc, names=np.array(sim.names),
        dt=pk.h, phase=pk.phase, part_ptr=pk.part_ptr, part=pk.part, specs=np.array(json.dumps(specs)),
        span=sim._work.span, iw=sim._work.iw, fw=sim._work.fw,
        extra=np.array(json.dumps(extra or {})), unkept=np.array(sim._unkept),
        fixed=sim.fixed, fix_com=np.array(sim.fix_com),
        constraints=np.array(json.dumps([c.to_dict() for c in sim.constraints])))
    cl = sim._clusters
    if cl.body.size and (cl.body >= 0).any():  # rigid bodies: their state and shapes
        arrays.update(body_com=cl.com, body_vcom=cl.vcom, body_quat=cl.quat, body_ang=cl.ang,
                      body_local=cl.local, body_inertia=cl.inertia)
    _remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with uninterrupted():  # a Ctrl-C waits for the save to end
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)  # atomic: the previous checkpoint survives a crash before
    finally:
        if tmp.exists():
            tmp.unlink()


def _remove_stale_temporaries(path):
    """Delete ``.NAME.tmp-PID`` files that saves killed before their rename left behind (the
    PID no longer runs); a save in progress elsewhere keeps its own."""
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        pid = tmp.name.rsplit("-", 1)[-1]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            tmp.unlink(missing_ok=True)
        except (PermissionError, OverflowError):
            pass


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
    from potentials.registry import rebuildable

    data = _read(path)
    missing = [k for k in ("numbers", "x", "v", "t_last", "j", "next_t", "last_e", "last_f",
                           "work_done", "masses", "cell", "pbc", "names", "dt", "phase",
                           "part_ptr", "part", "span", "iw", "fw", "time") if k not in data]
    if missing:
        raise InputError(f"checkpoint {str(path)!r} is incomplete: it has no {missing[0]!r}")
    n = len(data["numbers"])
    for key in ("x", "v"):
        if data[key].shape != (n, 3):
            raise InputError(f"checkpoint {str(path)!r} is inconsistent: {key} has shape "
                             f"{data[key].shape}, expected {(n, 3)}")
    if data["masses"].shape != (n,):
        raise InputError(f"checkpoint {str(path)!r} is inconsistent: masses has shape "
                         f"{data['masses'].shape}, expected {(n,)}")
    if len(data["part_ptr"]) != len(data["names"]) + 1 or len(data["specs"]) != len(
            data["names"]) or data["phase"].shape != data["dt"].shape or len(
            data["dt"]) != len(data["names"]) or not np.issubdtype(data["phase"].dtype,
                                                                   np.floating) or \
            not ((data["phase"] >= 0) & (data["phase"] < 1)).all() or len(data["specs"]) != len(
            data["names"]) or (np.diff(data["part_ptr"]) < 0).any() or \
            data["part_ptr"][-1] != len(data["part"]) or data["part_ptr"][0] != 0:
        raise InputError(f"checkpoint {str(path)!r} is inconsistent: its subsystem tables "
                         "do not agree")
    names = [str(x) for x in data["names"]]
    parts = [data["part"][data["part_ptr"][k]:data["part_ptr"][k + 1]]
             for k in range(len(names))]
    if atoms is not None and len(atoms) != n:
        raise InputError(f"checkpoint {str(path)!r} is from a different system: it has {n} "
                         f"atoms, the atoms given have {len(atoms)}")
    if subsystems is None:
        subsystems = []
        for name, dt, phase, p, spec in zip(names, data["dt"], data["phase"], parts,
                                            data["specs"]):
            pot_cls = rebuildable(spec["potential"])
            if pot_cls is None:
                raise InputError(f"checkpoint {str(path)!r}: subsystem {name!r} uses "
                                 f"{spec['potential']}, which cannot be rebuilt from data; pass "
                                 "the subsystems (all of them) with subsystems=[...]")
            try:
                pot = pot_cls(**spec["parameters"])
            except (TypeError, ValueError) as err:
                raise InputError(f"checkpoint {str(path)!r}: subsystem {name!r}'s stored "
                                 f"{spec['potential']} parameters are invalid: {err}") from err
            subsystems.append(Subsystem(pot, float(dt), particles=p, name=name,
                                        phase=float(phase)))
    else:
        subsystems = list(subsystems)
        if len(subsystems) != len(names):
            raise InputError(f"checkpoint {str(path)!r} is from a different system: it has "
                             f"{len(names)} subsystems ({', '.join(names)}), "
                             f"{len(subsystems)} were given")
        for s, dt in zip(subsystems, data["dt"]):
            if s.auto and s.dt is None:  # dt="auto": the step the run chose, not a new one
                s.dt = float(dt)
                s.step_note = f"auto {float(dt) / units.fs:.4g} fs (restored from the checkpoint)"
    system = Atoms(numbers=data["numbers"], positions=data["x"], cell=data["cell"],
                   pbc=data["pbc"], masses=data["masses"])
    from ..holonomic import from_dict

    try:
        stored = json.loads(str(data["constraints"])) if "constraints" in data else []
        if not isinstance(stored, list):
            raise InputError("not a list")
        constraints = [from_dict(c) for c in stored]
    except (ValueError, InputError) as err:
        raise InputError(f"checkpoint {str(path)!r}: its constraints are invalid: {err}") \
            from None
    sim = cls.__new__(cls)
    sim._setup(system, subsystems, constraints)
    for k, (name, dt, phase, p, spec) in enumerate(zip(names, data["dt"], data["phase"], parts,
                                                        data["specs"])):
        here = sim.subsystems[k]
        mine = sim._packed.part[sim._packed.part_ptr[k]:sim._packed.part_ptr[k + 1]]
        differs = [f"{what} {a} here, {b} in the checkpoint" for what, a, b, same in (
            ("name", repr(sim.names[k]), repr(name), sim.names[k] == name),
            ("potential", type(here.potential).__name__, spec["potential"],
             type(here.potential).__name__ == spec["potential"]),
            ("step", f"{here.dt / units.fs:.6g} fs", f"{float(dt) / units.fs:.6g} fs",
             here.dt == float(dt)),
            ("phase", f"{here.phase:g}", f"{float(phase):g}", here.phase == float(phase)),
            ("particles", f"{len(mine)}", f"{len(p)} (others)" if len(mine) == len(p) else
             f"{len(p)}", np.array_equal(mine, p))) if not same]
        if differs:
            steps = here.dt != float(dt) or here.phase != float(phase)
            raise InputError(f"checkpoint {str(path)!r} is from a different system: subsystem "
                             f"#{k} {sim.names[k]!r}: {'; '.join(differs)}. A checkpoint "
                             "continues the run that wrote it" + (
                                 "; to go on with other steps, start a new simulation from "
                                 "its state: Simulation(Simulation.from_checkpoint(path)"
                                 ".get_atoms(), subsystems)" if steps else ""))
    where = f"checkpoint {str(path)!r}"
    _check_state(data, sim, where)
    keys = data.get("keys", sim._packed.key)
    if keys.shape != sim._packed.key.shape:
        raise InputError(f"{where} is inconsistent: keys has shape {keys.shape}")
    if not np.array_equal(keys, sim._packed.key):
        k = int(np.flatnonzero(keys != sim._packed.key)[0])
        raise InputError(f"{where}: subsystem {sim.names[k]!r}'s random key differs from the "
                         "stored one (another seed or subsystem order): the run would not "
                         "continue the same noise")
    for name in STATE:
        getattr(sim, name)[...] = data[name.lstrip("_")]
    sim._time = float(data["time"])
    sim._unkept = bool(data["unkept"]) if "unkept" in data else False
    if "fixed" in data:  # FixAtoms of the run that wrote it
        fixed = data["fixed"]
        if fixed.shape != (sim.n_atoms,) or fixed.dtype != bool:
            raise InputError(f"{where}: its frozen-atom mask has shape {fixed.shape}, dtype "
                             f"{fixed.dtype}")
        sim.fixed = fixed.copy()
        sim._inv_m[fixed] = 0.0
    fix_com = data.get("fix_com", np.array(False))
    if fix_com.shape != () or fix_com.dtype != bool:
        raise InputError(f"{where}: its FixCom flag has shape {fix_com.shape}, dtype "
                         f"{fix_com.dtype}")
    if bool(fix_com) and not sim.fix_com:  # ASE's FixCom of the run that wrote it
        from ..simulation import _keep_centre_of_mass

        _keep_centre_of_mass(sim.subsystems, sim.names, sim.fixed & ~sim._sites,
                             sim.constraints,
                             [sim._particles_of(k) for k in range(len(sim.subsystems))])
        sim.fix_com = True
        sim._removed_dof += 3
    sim._count_thermostat_dof()  # (with the frozen atoms and FixCom restored)
    _restore_bodies(data, sim, where)
    sim._queue = schedule.build(sim._packed.h, sim._next_t)
    sim._work, rebuilt = _trusted_work(data, sim, specs=data["specs"], where=where)
    if rebuilt:
        sim._unkept = True  # the stored last forces belong to other parameters or lists
    sim.rebuilt_workspaces = rebuilt
    sim._report = None
    return sim, data["extra"]


def _check_state(data, sim, where):
    """Validate the stored particle and schedule state before the loop reads it unchecked."""
    n, nk = sim.n_atoms, len(sim.subsystems)
    shapes = {"x": (n, 3), "v": (n, 3), "t_last": (n,), "j": (nk,), "next_t": (nk,),
              "last_e": (nk,), "last_f": sim._last_f.shape, "work_done": (nk,)}
    for key, shape in shapes.items():
        if data[key].shape != shape:
            raise InputError(f"{where} is inconsistent: {key} has shape {data[key].shape}, "
                             f"expected {shape}")
    time = data["time"]
    if time.shape != () or not np.isfinite(time) or time < 0:
        raise InputError(f"{where}: time = {time!r} must be a finite number >= 0")
    for key in ("x", "v", "t_last", "next_t", "work_done"):
        bad = np.flatnonzero(~np.isfinite(np.asarray(data[key], dtype=float)).reshape(
            len(data[key]), -1).all(axis=1))
        if bad.size:
            raise InputError(f"{where}: {key}[{bad[0]}] is not finite")
    from ..system import check_kinetic

    check_kinetic(sim.masses, data["v"])
    j = data["j"]
    if not np.issubdtype(j.dtype, np.integer) or (j < 0).any():
        raise InputError(f"{where}: the tick counts j must be integers >= 0")
    h, phase = sim._packed.h, sim._packed.phase
    due = (j + phase) * h
    off = np.flatnonzero(data["next_t"] != due)
    if off.size:
        k = off[0]
        raise InputError(f"{where}: subsystem {sim.names[k]!r} is scheduled at "
                         f"{float(data['next_t'][k])!r}, not at its tick count plus its phase, "
                         f"times its step (({int(j[k])} + {float(phase[k])!r}) x "
                         f"{float(h[k])!r})")
    tol = TIME_TOLERANCE * float(h.min()) + 1e-12 * float(time)
    if (data["t_last"] > float(time) + tol).any() or float(time) > due.min() + tol:
        raise InputError(f"{where}: the particle clocks, the schedule and the time "
                         f"{float(time)!r} do not agree")


def _restore_bodies(data, sim, where):
    """The rigid bodies' stored state (centre, its velocity, orientation, angular momentum,
    shape, moments), validated, in place of the one rebuilt from the stored positions."""
    cl = sim._clusters
    fields = {"body_com": cl.com, "body_vcom": cl.vcom, "body_quat": cl.quat,
              "body_ang": cl.ang, "body_local": cl.local, "body_inertia": cl.inertia}
    if not (cl.body >= 0).any():
        return
    for key, target in fields.items():
        if key not in data:
            raise InputError(f"{where} is incomplete: it has rigid bodies but no {key!r}")
        a = data[key]
        if a.shape != target.shape or not np.issubdtype(a.dtype, np.floating) or \
                not np.isfinite(a).all():
            raise InputError(f"{where}: {key} has shape {a.shape} (expected {target.shape}) "
                             "or values that are not finite")
    if np.abs(np.linalg.norm(data["body_quat"], axis=1) - 1.0).max() > 1e-10:
        raise InputError(f"{where}: body_quat holds quaternions that are not unit ones")
    if (data["body_inertia"] < 0).any():
        raise InputError(f"{where}: body_inertia holds negative moments")
    for key, target in fields.items():
        target[...] = data[key]


def _spec_parameters(potential):
    return {k: _jsonable(v) for k, v in potential.parameters().items()}


def _trusted_work(data, sim, specs, where):
    """The workspaces to continue with: the stored ones where they are proven consistent with
    the potential (same parameters, a valid structure), fresh ones built from the stored
    positions elsewhere. Returns ``(work, names of the subsystems rebuilt)``."""
    from ..subsystems import split_work, work_from

    fresh = sim._work
    span, iw, fw = data["span"], data["iw"], data["fw"]
    nk = len(sim.subsystems)
    ok_spans = (span.shape == (nk, 4) and np.issubdtype(span.dtype, np.integer)
                and (span >= 0).all() and (span[:, 0] <= span[:, 1]).all()
                and (span[:, 2] <= span[:, 3]).all() and (span[:, 1] <= len(iw)).all()
                and (span[:, 3] <= len(fw)).all() and np.issubdtype(iw.dtype, np.integer))
    fresh_iws, fresh_fws = split_work(fresh)
    if not ok_spans:
        return fresh, list(sim.names)
    stored_iws, stored_fws = split_work(Work(span, iw.astype(np.int64), fw.astype(np.float64)))
    choice = {}
    for k, s in enumerate(sim.subsystems):
        key = id(fresh_iws[k])
        pot = s.potential
        same = specs[k]["parameters"] == json.loads(json.dumps(_spec_parameters(pot)))
        reason = None if same else "its parameters differ from the stored ones"
        if reason is None and pot.kernel is not None:
            reason = pot.check_workspace(stored_iws[k], stored_fws[k], fresh_iws[k],
                                         fresh_fws[k])
        stored = (stored_iws[k], stored_fws[k]) if reason is None else None
        if key in choice and (choice[key] is None or stored is None
                              or choice[key][0] is not stored_iws[k]):
            stored = None
        choice[key] = stored
    iws, fws, rebuilt = [], [], []
    for k in range(nk):
        c = choice[id(fresh_iws[k])]
        if c is None:
            iws.append(fresh_iws[k])
            fws.append(fresh_fws[k])
            rebuilt.append(sim.names[k])
        else:
            iws.append(c[0])
            fws.append(c[1])
    return work_from(iws, fws), rebuilt
