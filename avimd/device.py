"""The GPU path: a simulation's state on a CUDA device, its events launched from the host.

``Simulation(..., device="cuda")`` keeps positions, velocities, particle clocks and every
subsystem's arrays (terms, parameters, neighbour list) on the device. The schedule stays on the
host: events are planned in rounds (every event time up to a horizon, in the (t, subsystem)
order of the CPU queue, from the tick counts: t = (j + phase) h), and each event launches its
subsystem's kernels (:mod:`potentials.cuda_kernels`): drift, the list build when the never-miss
rule asks for one, the force, a finiteness check and the kick. Nothing is copied per event: one
error word and the kinetic energy come back per round, the state when the run returns (reports,
writers and checkpoints sample the host copy, which is the CPU's state format).

A failing event (a list that outgrew its width, a non-finite force, a runaway drift) sets the
error word and every later kernel does nothing, so the host rewinds the round's tick counts to
that event: the state is the CPU loop's at the same failure (drift applied, nothing after it).
List overflows grow the arrays and retry the event; the others stop the run as on the CPU.

With no GPU, Numba's CUDA simulator runs the same kernels (``NUMBA_ENABLE_CUDASIM=1`` set before
Numba is imported; slow, for tests on small systems).
"""

import math
import os
import time as wallclock

import numpy as np

from .errors import InputError, SimulationError, where
from .io.atomic import uninterrupted

#: Device kinds a Simulation accepts.
DEVICES = ("cpu", "cuda")

#: Wall time [s] of one round of launches before the host reads the error word and the
#: kinetic energy (and Ctrl-C is honoured); the event count per round follows the rate.
ROUND_SECONDS = 0.1

#: What runs on the device: potential class -> the kernels its events launch.
SUPPORTED = ("HarmonicBond", "HarmonicAngle", "Dihedral", "LennardJones", "Morse", "NonBonded")


def check_device(device):
    """Validate ``device`` ("cpu" or "cuda") and return it."""
    if not isinstance(device, str) or device not in DEVICES:
        raise InputError(f"device must be one of {', '.join(map(repr, DEVICES))}, got "
                         f"{device!r}")
    return device


def cuda_module():
    """numba.cuda, or an InputError saying what is missing. ``NUMBA_ENABLE_CUDASIM`` is read
    here, when numba.cuda is first imported (Numba's own configuration may predate it)."""
    import sys

    if "numba.cuda" not in sys.modules:
        from numba.core import config

        config.reload_config()  # the environment as it is now
    try:
        from numba import cuda
    except ImportError as err:  # pragma: no cover - numba-cuda is a dependency of the extra
        raise InputError("device='cuda' needs the numba-cuda package (pip install "
                         f"'avimd[cuda]'): {err}") from None
    if not cuda.is_available():
        late = os.environ.get("NUMBA_ENABLE_CUDASIM", "") not in ("", "0")
        raise InputError("device='cuda': no CUDA GPU is available to Numba (numba.cuda."
                         "is_available() is False" + (
                             "; NUMBA_ENABLE_CUDASIM was set after numba.cuda was imported"
                             if late else "; for Numba's CUDA simulator (slow, for tests), set "
                             "NUMBA_ENABLE_CUDASIM=1") + ")")
    return cuda


#: Threads of a launch on Numba's CUDA simulator, which runs each in a Python thread (the
#: kernels are grid-stride: any count gives the same result).
SIMULATOR_THREADS = 4


def _unsupported(sim):
    """Why this simulation cannot run on the device (a message), or None."""
    if sim.box.shape[0] == 6:
        return "a triclinic box (device kernels take orthorhombic and open boxes)"
    if sim._clusters.kind.size:
        return f"constraints or rigid bodies ({sim._cluster_labels[0]})"
    for k, s in enumerate(sim.subsystems):
        pot = s.potential
        name = type(pot).__name__
        here = where(sim.names[k], k)
        if name not in SUPPORTED or sim._packed.kinds[k] < 0:
            return (f"{here}: {name} has no device kernel (the device runs "
                    f"{', '.join(SUPPORTED)})")
        if getattr(pot, "share", None) is not None:
            return f"{here}: a share of a pair potential (split by distance instead)"
        if name == "NonBonded" and getattr(pot, "groups", None) is not None:
            return f"{here}: NonBonded split by groups (split by atom distance on the device)"
    return None


class _Events:
    """One subsystem's device arrays and the launches of its event."""

    def __init__(self, engine, sim, k):
        cuda = engine.cuda
        pk = sim._packed
        self.k = k
        p0, p1 = int(pk.part_ptr[k]), int(pk.part_ptr[k + 1])
        self.n = p1 - p0
        self.part = engine.part[p0:p1]
        self.xl = engine.xl[p0:p1]
        self.fl = engine.fl[p0:p1]
        pot = sim.subsystems[k].potential
        self.name = type(pot).__name__
        i0, ir, ic = int(pk.idx_ptr[k]), int(pk.idx_rows[k]), int(pk.idx_cols[k])
        f0, fr, fc = int(pk.par_ptr[k]), int(pk.par_rows[k]), int(pk.par_cols[k])
        idx = np.ascontiguousarray(pk.idx[i0:i0 + ir * ic].reshape(ir, ic))
        params = np.ascontiguousarray(pk.par[f0:f0 + fr * fc].reshape(fr, fc))
        self.idx = cuda.to_device(idx if idx.size else np.zeros((1, 1), np.int64))
        self.rows = ir
        self.params = cuda.to_device(params)
        self.self_energy = 0.0
        self.pairs14 = None
        self.list = None
        if self.name in ("LennardJones", "Morse", "NonBonded"):
            from potentials import cuda_kernels as ck

            if self.name == "NonBonded":
                head = params[0]
                self.part_code = int(idx[0, 0])
                r_pair = head[7] if self.part_code in (ck.PART_NEAR, ck.PART_MID) else head[0]
                skin = head[1]
                rc, alpha, ke = head[0], head[2], head[3]
                if self.part_code in (ck.PART_ALL, ck.PART_FAR):
                    erfc_rc = math.erfc(alpha * rc)
                    coef = -(0.5 * erfc_rc / rc + alpha / math.sqrt(math.pi)) * ke
                    self.self_energy = coef * float(np.sum(params[1:, 0] ** 2))
                pairs = idx[1:, :2]
                if len(pairs):
                    self.pairs14 = cuda.to_device(np.ascontiguousarray(pairs))
            else:
                r_pair, skin = params[0, 0], params[0, 1]
                self.form = ck.FORM_MORSE if self.name == "Morse" else (
                    ck.FORM_LJ_MDF if getattr(pot, "switch", None) is not None else ck.FORM_LJ)
            self.list = _List(engine, sim, k, pot, float(r_pair), float(skin))

    def launch(self, engine, t, w, seq, with_energy=False):
        """Drift to t, build the list if due, force, check, kick with weight w (w = 0: no
        kick, for an evaluation)."""
        from potentials import cuda_kernels as ck

        g, lst = engine.shape(self.n), self.list
        xb, half_skin2, flag = (engine.dummy_xb, -1.0, engine.dummy_flag) if lst is None \
            else (lst.xb, lst.half_skin2, lst.flag)
        ck.drift_kernel[g](self.part, t, engine.x, engine.v, engine.t_last, self.xl, self.fl,
                           engine.max_dx2, xb, half_skin2, flag, engine.err, seq, self.k)
        if lst is not None:
            lst.build(engine, self.xl, seq, self.k)
        self.force(engine, with_energy)
        if w != 0.0:
            ck.finite_kernel[g](self.part, self.fl, engine.err, seq, self.k)
            ck.kick_kernel[g](self.part, w, engine.v, engine.inv_m, self.fl, engine.err)

    def force(self, engine, with_energy):
        from potentials import cuda_kernels as ck

        e = engine.energy[self.k:self.k + 1]
        box, err = engine.box, engine.err
        terms = {"HarmonicBond": ck.bond_kernel, "HarmonicAngle": ck.angle_kernel,
                 "Dihedral": ck.torsion_kernel}.get(self.name)
        lst = self.list
        if terms is not None:
            terms[engine.shape(self.rows)](self.xl, box, self.idx, self.params, self.fl, e,
                                           with_energy, err)
        elif self.name == "NonBonded":
            ck.nonbonded_kernel[engine.shape(self.n)](self.part_code, self.xl, box, self.params,
                                                      lst.nb, lst.cnt, self.fl, e, with_energy,
                                                      err)
            if self.pairs14 is not None:
                ck.pairs14_kernel[engine.shape(len(self.pairs14))](
                    self.part_code, self.xl, box, self.params, self.pairs14, self.fl, e,
                    with_energy, err)
        else:
            ck.pair_kernel[engine.shape(self.n)](self.form, self.xl, box, self.params, lst.nb,
                                                 lst.cnt, self.fl, e, with_energy, err)


class _List:
    """A subsystem's full Verlet list on the device and the arrays of its cell-list build."""

    def __init__(self, engine, sim, k, pot, r_pair, skin):
        from potentials import neighbors

        cuda = engine.cuda
        pk = sim._packed
        part = pk.part[pk.part_ptr[k]:pk.part_ptr[k + 1]]
        n = len(part)
        self.n = n
        self.r_list = r_pair + skin
        self.half_skin2 = (0.5 * skin) ** 2
        box = sim.box
        periodic = box > 0.0
        if periodic.all():  # the grid is the box's: its exact size
            nc = np.floor(box / self.r_list)
            nc[nc < 3] = 1
            self.max_cells = int(min(np.prod(nc), 4 * n + 125))
        else:
            self.max_cells = 4 * n + 125
        ex_off, ex = np.zeros(n + 1, np.int64), np.zeros(1, np.int64)
        csr = pot.exclusion_csr(part)
        if csr is not None:
            ex_off, ex = csr[0], (csr[1] if len(csr[1]) else ex)
        self.ex_off, self.ex = cuda.to_device(ex_off), cuda.to_device(ex)
        # the first width from the CPU's list at the same positions (built with the workspace)
        iws, _ = _split(sim)
        pairs = neighbors.neighbor_pairs(iws[k], n)
        rows = np.bincount(pairs.ravel(), minlength=n) if len(pairs) else np.zeros(n, np.int64)
        self.width = int(1.25 * (rows.max() if n else 0)) + 8
        self.nb = cuda.to_device(np.zeros((max(n, 1), self.width), np.int64))
        self.cnt = cuda.to_device(np.zeros(max(n, 1), np.int64))
        self.xb = cuda.to_device(np.zeros((max(n, 1), 3)))
        self.cell_of = cuda.to_device(np.zeros(max(n, 1), np.int64))
        self.grid = cuda.to_device(np.zeros(9))
        self.count = cuda.to_device(np.zeros(self.max_cells, np.int64))
        self.cell_width = 8
        self.members = cuda.to_device(np.zeros((self.max_cells, self.cell_width), np.int64))
        self.flag = cuda.to_device(np.array([1, 0], np.int64))  # [rebuild, builds]

    def build(self, engine, xl, seq, k):
        """The build's launches; each does nothing unless the flag asks for a rebuild."""
        from potentials import cuda_kernels as ck

        err, g = engine.err, engine.shape(self.n)
        ck.grid_kernel[engine.shape(self.max_cells)](xl, engine.box, self.r_list,
                                                     self.max_cells, self.grid, self.count,
                                                     self.flag, err)
        ck.bin_kernel[g](xl, engine.box, self.grid, self.count, self.members,
                                self.cell_of, self.flag, err, seq, k)
        ck.build_kernel[g](xl, engine.box, self.grid, self.count, self.members,
                                  self.cell_of, self.r_list ** 2, self.ex_off, self.ex, self.nb,
                                  self.cnt, self.xb, self.flag, err, seq, k)
        ck.list_done_kernel[1, 1](self.flag, err)

    def grow_cells(self, engine, need):
        self.cell_width = int(max(need, self.cell_width) * 1.5) + 1
        self.members = engine.cuda.to_device(np.zeros((self.max_cells, self.cell_width),
                                                      np.int64))
        self.rebuild(engine)

    def grow_width(self, engine, need):
        self.width = int(max(need, self.width) * 1.25) + 4
        self.nb = engine.cuda.to_device(np.zeros((max(self.n, 1), self.width), np.int64))
        self.rebuild(engine)

    def rebuild(self, engine):
        flag = self.flag.copy_to_host()
        flag[0] = 1
        self.flag.copy_to_device(flag)

    def builds(self):
        return int(self.flag.copy_to_host()[1])


def _split(sim):
    from .subsystems import split_work

    return split_work(sim._work)


class DeviceEngine:
    """A :class:`avimd.Simulation`'s state and events on a CUDA device (see the module notes).

    Made by ``Simulation(..., device="cuda")``; refuses, by name, what has no device kernel."""

    def __init__(self, sim):
        why = _unsupported(sim)
        if why is not None:
            raise InputError(f"device='cuda' cannot run this simulation: {why}")
        cuda = cuda_module()
        try:  # numba-cuda's own configuration, else Numba's (its built-in CUDA target)
            from numba.cuda.core import config
        except ImportError:  # pragma: no cover
            from numba.core import config
        self.cuda = cuda
        self.simulated = bool(config.ENABLE_CUDASIM)
        pk = sim._packed
        n = sim.n_atoms
        self.x = cuda.to_device(sim._x)
        self.v = cuda.to_device(sim._v)
        self.t_last = cuda.to_device(sim._t_last)
        self.inv_m = cuda.to_device(sim._inv_m)
        self.masses = cuda.to_device(sim.masses)
        self.box = cuda.to_device(np.ascontiguousarray(sim.box, dtype=np.float64))
        self.part = cuda.to_device(pk.part if len(pk.part) else np.zeros(1, np.int64))
        rows = max(len(pk.part), 1)
        self.xl = cuda.to_device(np.zeros((rows, 3)))
        self.fl = cuda.to_device(np.zeros((rows, 3)))
        self.err = cuda.to_device(np.zeros(4, np.int64))
        self.energy = cuda.to_device(np.zeros(len(sim.subsystems)))
        self.ke = cuda.to_device(np.zeros(1))
        self.dummy_xb = cuda.to_device(np.zeros((1, 3)))
        self.dummy_flag = cuda.to_device(np.zeros(2, np.int64))
        self.max_dx2 = float(sim._max_dx2)
        self.n = n
        self.events = [_Events(self, sim, k) for k in range(len(sim.subsystems))]
        self.events_per_round = 16
        self.n_rounds = 0

    def shape(self, n):
        """(blocks, threads) of a launch over n items (grid-stride kernels)."""
        from potentials.cuda_kernels import BLOCK

        if self.simulated:
            return 1, SIMULATOR_THREADS
        return max(1, (int(n) + BLOCK - 1) // BLOCK), BLOCK

    # ------------------------------------------------------------------ state
    def upload_state(self, sim):
        """Host state -> device (after set_state or a checkpoint load)."""
        self.x.copy_to_device(sim._x)
        self.v.copy_to_device(sim._v)
        self.t_last.copy_to_device(sim._t_last)
        self.inv_m.copy_to_device(sim._inv_m)
        for ev in self.events:
            if ev.list is not None:
                ev.list.rebuild(self)

    def download_state(self, sim):
        """Device state -> the host arrays of ``sim`` (what reports and checkpoints read)."""
        self.x.copy_to_host(sim._x)
        self.v.copy_to_host(sim._v)
        self.t_last.copy_to_host(sim._t_last)

    def kinetic_energy(self):
        from potentials import cuda_kernels as ck

        self.ke.copy_to_device(np.zeros(1))
        blocks = 1 if self.simulated else max(1, (self.n + ck.BLOCK - 1) // ck.BLOCK)
        ck.kinetic_kernel[blocks, ck.BLOCK](self.masses, self.v, self.ke)
        return float(self.ke.copy_to_host()[0])

    def neighbor_builds(self):
        """``{k: builds}`` of the device lists."""
        return {ev.k: ev.list.builds() for ev in self.events if ev.list is not None}

    def energies_forces(self, sim, positions):
        """Per-subsystem energies [eV] and total forces [eV/Å] at ``positions`` by the device
        kernels (each list rebuilt for them); the run's state is left as it was."""
        saved = [a.copy_to_host() for a in (self.x, self.v, self.t_last)]
        self.x.copy_to_device(np.ascontiguousarray(positions, dtype=np.float64))
        self.t_last.copy_to_device(np.zeros(self.n))
        self.v.copy_to_device(np.zeros((self.n, 3)))
        self.energy.copy_to_device(np.zeros(len(self.events)))
        forces = np.zeros((self.n, 3))
        pk = sim._packed
        try:
            for ev in self.events:
                if ev.list is not None:
                    ev.list.rebuild(self)
                while True:
                    ev.launch(self, 0.0, 0.0, 0, with_energy=True)
                    code, _, _, need = self.err.copy_to_host()
                    if code == 0:
                        break
                    self._recover(ev, code, need)
                part = pk.part[pk.part_ptr[ev.k]:pk.part_ptr[ev.k + 1]]
                np.add.at(forces, part, ev.fl.copy_to_host())
            energies = self.energy.copy_to_host() + np.array([ev.self_energy
                                                              for ev in self.events])
        finally:
            for a, host in zip((self.x, self.v, self.t_last), saved):
                a.copy_to_device(host)
            for ev in self.events:
                if ev.list is not None:
                    ev.list.rebuild(self)
        return energies, forces

    def _recover(self, ev, code, need):
        """Grow a list after an overflow and clear the error word; False for other errors."""
        from potentials import cuda_kernels as ck

        if code == ck.ERR_CELLS:
            ev.list.grow_cells(self, int(need))
        elif code == ck.ERR_LIST:
            ev.list.grow_width(self, int(need))
        else:
            return False
        self.err.copy_to_device(np.zeros(4, np.int64))
        return True

    # ------------------------------------------------------------------ running
    def plan(self, sim, t_stop, most):
        """The next events up to t_stop, at most about ``most``: (subsystems, times, ticks) in
        the (t, k) order of the CPU queue, from the tick counts."""
        pk = sim._packed
        h, phase, j = pk.h, pk.phase, sim._j
        t0 = float(((j + phase) * h).min())
        if t0 > t_stop:
            return None
        horizon = min(t_stop, t0 + most / float(np.sum(1.0 / h)))
        last = np.floor(horizon / h - phase).astype(np.int64) + 1  # one past, then trimmed
        count = np.maximum(last - j + 1, 0)
        ks = np.repeat(np.arange(len(h)), count)
        ticks = j[ks] + (np.arange(len(ks)) - np.repeat(np.cumsum(count) - count, count))
        ts = (ticks + phase[ks]) * h[ks]
        keep = ts <= horizon
        ks, ticks, ts = ks[keep], ticks[keep], ts[keep]
        order = np.lexsort((ks, ts))
        return ks[order], ts[order], ticks[order]

    def advance(self, sim, t_stop, ke_limit):
        """Run every event with t <= t_stop; raise the SimulationError of a failing event (the
        simulation's state at that event, as the CPU loop leaves it)."""
        from potentials import cuda_kernels as ck

        pk = sim._packed
        try:
            while True:
                planned = self.plan(sim, t_stop, self.events_per_round)
                if planned is None:
                    return
                ks, ts, ticks = planned
                start = wallclock.perf_counter()
                with uninterrupted():
                    for q in range(len(ks)):
                        k = int(ks[q])
                        w = pk.h[k] if ticks[q] > 0 else (pk.phase[k] + 0.5) * pk.h[k]
                        self.events[k].launch(self, float(ts[q]), float(w), q)
                    code, seq, k_bad, value = self.err.copy_to_host()
                    done = len(ks) if code == 0 else int(seq)
                    np.add.at(sim._j, ks[:done], 1)
                    sim._next_t[...] = (sim._j + pk.phase) * pk.h
                    self.n_rounds += 1
                wall = wallclock.perf_counter() - start
                if code == 0:
                    self.events_per_round = int(min(max(len(ks) / max(wall, 1e-6) *
                                                        ROUND_SECONDS, 16), 1 << 20))
                    if math.isfinite(ke_limit) and self.kinetic_energy() > ke_limit:
                        self.download_state(sim)
                        raise sim._fail(sim._runaway_energy(ke_limit))
                    continue
                if self._recover(self.events[int(k_bad)], code, value):
                    continue
                self.download_state(sim)
                ev = self.events[int(k_bad)]
                sim._fl[:ev.n] = ev.fl.copy_to_host()  # what CPU's message reads
                if code == ck.ERR_RUNAWAY:
                    raise sim._fail(sim._runaway_drift(int(k_bad), int(value)))
                raise sim._fail(sim._nonfinite(int(k_bad), int(value),
                                               float(sim._next_t[int(k_bad)])))
        finally:
            self.download_state(sim)
            from . import schedule

            sim._queue = schedule.build(pk.h, sim._next_t)


def describe(engine):
    """One line on the device a simulation runs on (for run summaries)."""
    if engine is None:
        return "cpu"
    return "cuda (Numba's CUDA simulator)" if engine.simulated else "cuda"


__all__ = ["DeviceEngine", "SimulationError", "check_device", "describe"]
