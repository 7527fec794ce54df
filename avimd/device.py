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
numba.cuda is first imported; slow, for tests on small systems).
"""

import math
import os
import time as wallclock

import numpy as np

from .errors import InputError, where
from .io.atomic import uninterrupted

#: Device kinds a Simulation accepts.
DEVICES = ("cpu", "cuda")

#: Wall time [s] of one round of launches before the host reads the error word and the
#: kinetic energy (and Ctrl-C is honoured); the event count per round follows the rate.
ROUND_SECONDS = 0.1

#: The potentials with device kernels (potentials.cuda_kernels).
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


def simulator_enabled():
    """True when numba.cuda is Numba's CUDA simulator (after :func:`cuda_module`)."""
    cuda_module()
    from potentials.cuda_kernels import simulated

    return simulated()


def device_name():
    """The GPU's name, or that of the simulator."""
    cuda = cuda_module()
    if simulator_enabled():
        return "Numba's CUDA simulator"
    name = cuda.get_current_device().name
    return name.decode() if isinstance(name, bytes) else str(name)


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
    return None


class _Events:
    """One subsystem's device arrays and the launches of its event."""

    def __init__(self, engine, sim, k, iws):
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
        self.groups = None
        if self.name in ("LennardJones", "Morse", "NonBonded"):
            from potentials import cuda_kernels as ck
            from potentials import nonbonded as nb_parts

            part = pk.part[p0:p1]
            iw = iws[k]  # the CPU's list at the same positions: the first width
            if self.name == "NonBonded":
                head = params[0]
                self.part_code = int(idx[0, 0])
                m = int(idx[0, 1])  # groups (0: split by atom distance)
                near = self.part_code in (nb_parts.PART_NEAR, nb_parts.PART_MID)
                r_pair = head[7] if near else head[0]  # no pair counts beyond
                skin = float(head[1])
                rc, alpha, ke = head[0], head[2], head[3]
                if self.part_code in (nb_parts.PART_ALL, nb_parts.PART_FAR):
                    erfc_rc = math.erfc(alpha * rc)
                    coef = -(0.5 * erfc_rc / rc + alpha / math.sqrt(math.pi)) * ke
                    self.self_energy = coef * float(np.sum(params[1:, 0] ** 2))
                pairs = idx[1 + (self.n + m if m else 0):, :2]
                if len(pairs):
                    self.pairs14 = cuda.to_device(np.ascontiguousarray(pairs))
                if m:
                    self.groups = _Groups(engine, idx, self.n, m, skin)
                    self.list = _List(engine, sim.box, m, float(r_pair), skin, None, iw)
                    return
                csr = pot.exclusion_csr(part)
            else:
                r_pair, skin = params[0, 0], float(params[0, 1])
                self.form = ck.FORM_MORSE if self.name == "Morse" else (
                    ck.FORM_LJ_MDF if getattr(pot, "switch", None) is not None else ck.FORM_LJ)
                csr = pot.exclusion_csr(part)
            self.list = _List(engine, sim.box, self.n, float(r_pair), skin, csr, iw)

    def launch(self, engine, t, w, seq, with_energy=False):
        """Drift to t, build the list if due, force, check, kick with weight w (w = 0: no
        kick, for an evaluation)."""
        from potentials import cuda_kernels as ck

        g, lst = engine.shape(self.n), self.list
        own_list = lst is not None and self.groups is None  # a list over these particles
        xb, half_skin2, flag = (lst.xb, lst.half_skin2, lst.flag) if own_list else \
            (engine.dummy_xb, -1.0, engine.dummy_flag)
        ck.drift_kernel[g](self.part, t, engine.x, engine.v, engine.t_last, self.xl, self.fl,
                           engine.max_dx2, xb, half_skin2, flag, engine.err, seq, self.k)
        if own_list:
            lst.build(engine, self.xl, seq, self.k)
        elif self.groups is not None:
            self.groups.prepare(engine, self, seq)
        self.force(engine, with_energy)
        if w != 0.0:
            ck.finite_kernel[g](self.part, self.fl, engine.err, seq, self.k)
            ck.kick_kernel[g](self.part, w, engine.v, engine.inv_m, self.fl, engine.err)

    def force(self, engine, with_energy):
        from potentials import cuda_kernels as ck

        e = engine.energy[self.k:self.k + 1]
        box, err = engine.box, engine.err
        term = {"HarmonicBond": ck.TERM_BOND, "HarmonicAngle": ck.TERM_ANGLE,
                "Dihedral": ck.TERM_TORSION}.get(self.name)
        lst = self.list
        if term is not None:
            ck.term_kernel[engine.shape(self.rows)](term, self.xl, box, self.idx, self.params,
                                                    self.fl, e, with_energy, err)
        elif self.name == "NonBonded":
            gr = self.groups
            if gr is None:
                ck.list_kernel[engine.shape(self.n)](ck.FORM_NONBONDED, self.part_code, self.xl,
                                                     box, self.params, lst.nb, lst.cnt, self.fl,
                                                     e, with_energy, err)
            else:
                ck.groups_kernel[engine.shape(gr.m)](self.part_code, self.xl, box, self.params,
                                                     gr.xc, gr.u, gr.state, gr.members, gr.size,
                                                     lst.nb, lst.cnt, self.fl, e, with_energy,
                                                     err)
            if self.pairs14 is not None:
                ck.pairs14_kernel[engine.shape(len(self.pairs14))](
                    self.part_code, gr is not None, self.xl, box, self.params, self.pairs14,
                    self.fl, e, with_energy, err)
        else:
            ck.list_kernel[engine.shape(self.n)](self.form, 0, self.xl, box, self.params, lst.nb,
                                                 lst.cnt, self.fl, e, with_energy, err)


class _List:
    """A full Verlet list of n points on the device and the arrays of its cell-list build.

    ``csr``: the exclusions (local offsets, partners) or None; ``iw``: the CPU's list workspace
    at the same positions, whose longest row sets the first width."""

    def __init__(self, engine, box, n, r_pair, skin, csr, iw):
        from potentials import neighbors

        cuda = engine.cuda
        self.n = n
        r_list = r_pair + skin
        self.radius = cuda.to_device(np.array([r_list, r_list * r_list]))
        self.half_skin2 = (0.5 * skin) ** 2
        if (box > 0.0).all():  # the grid is the box's: its exact size
            nc = np.floor(box / r_list)
            nc[nc < 3] = 1
            self.max_cells = int(min(np.prod(nc), 4 * n + 125))
        else:
            self.max_cells = 4 * n + 125
        ex_off, ex = np.zeros(n + 1, np.int64), np.zeros(1, np.int64)
        if csr is not None:
            ex_off, ex = csr[0], (csr[1] if len(csr[1]) else ex)
        self.ex_off, self.ex = cuda.to_device(ex_off), cuda.to_device(ex)
        pairs = neighbors.neighbor_pairs(iw, n)
        rows = np.bincount(pairs.ravel(), minlength=n) if len(pairs) else np.zeros(n, np.int64)
        self.width = int(1.25 * (rows.max() if n else 0)) + 8
        self.nb = cuda.to_device(np.zeros((self.width, max(n, 1)), np.int64))  # nb[s, i]
        self.cnt = cuda.to_device(np.zeros(max(n, 1), np.int64))
        self.xb = cuda.to_device(np.zeros((max(n, 1), 3)))
        self.cell_of = cuda.to_device(np.zeros(max(n, 1), np.int64))
        self.grid = cuda.to_device(np.zeros(9))
        self.count = cuda.to_device(np.zeros(self.max_cells, np.int64))
        self.cell_width = 8
        self.members = cuda.to_device(np.zeros((self.max_cells, self.cell_width), np.int64))
        self.flag = cuda.to_device(np.array([1, 0], np.int64))  # [rebuild, builds]

    def build(self, engine, xl, seq, k):
        """The build's launches over the points xl; each does nothing unless the flag asks
        for a rebuild."""
        from potentials import cuda_kernels as ck

        err, g, box = engine.err, engine.shape(self.n), engine.box
        ck.grid_kernel[engine.shape(self.max_cells)](xl, box, self.radius, self.max_cells,
                                                     self.grid, self.count, self.flag, err)
        ck.bin_kernel[g](xl, box, self.grid, self.count, self.members, self.cell_of,
                         self.flag, err, seq, k)
        ck.build_kernel[g](xl, box, self.grid, self.count, self.members, self.cell_of,
                           self.radius, self.ex_off, self.ex, self.nb, self.cnt, self.xb,
                           self.flag, err, seq, k)
        ck.list_done_kernel[1, 1](self.flag, err)

    def grow_cells(self, engine, need):
        self.cell_width = int(max(need, self.cell_width) * 1.5) + 1
        self.members = engine.cuda.to_device(np.zeros((self.max_cells, self.cell_width),
                                                      np.int64))
        self.rebuild()

    def grow_width(self, engine, need):
        self.width = int(max(need, self.width) * 1.25) + 4
        self.nb = engine.cuda.to_device(np.zeros((self.width, max(self.n, 1)), np.int64))
        self.rebuild()

    def rebuild(self):
        """Ask for a build at the next event."""
        flag = self.flag.copy_to_host()
        flag[0] = 1
        self.flag.copy_to_device(flag)

    def builds(self):
        return int(self.flag.copy_to_host()[1])


class _Groups:
    """NonBonded split by groups: the m groups' members (group-major, centre first), each
    atom's centre, the centres' positions and the atoms' offsets from them; the list is over
    the centres (potentials.nonbonded._groups_part)."""

    def __init__(self, engine, idx, n, m, skin):
        cuda = engine.cuda
        self.m, self.skin = m, skin
        centre_of = idx[1:1 + n, 0].copy()
        nxt = idx[1:1 + n, 1]
        centre = idx[1 + n:1 + n + m, 0].copy()
        chains = []
        for c in centre:
            chain, i = [], int(c)
            while i >= 0:
                chain.append(i)
                i = int(nxt[i])
            chains.append(chain)
        width = max(len(ch) for ch in chains)
        members = np.zeros((m, width), np.int64)
        for c, chain in enumerate(chains):
            members[c, :len(chain)] = chain
        self.centre_of = cuda.to_device(centre_of)
        self.centre = cuda.to_device(centre)
        self.members = cuda.to_device(members)
        self.size = cuda.to_device(np.array([len(ch) for ch in chains], np.int64))
        self.xc = cuda.to_device(np.zeros((m, 3)))
        self.u = cuda.to_device(np.zeros((n, 3)))
        self.reach2 = cuda.to_device(np.zeros(1))
        self.state = cuda.to_device(np.zeros(4))  # [build reach, derive, -, reach now]

    def prepare(self, engine, ev, seq):
        """Offsets, centres, the reach rule, then the centres' list build (when due)."""
        from potentials import cuda_kernels as ck

        lst, err = ev.list, engine.err
        ck.group_offsets_kernel[engine.shape(ev.n)](ev.xl, engine.box, self.centre_of, self.u,
                                                    self.reach2, err)
        ck.group_centres_kernel[engine.shape(self.m)](ev.xl, self.centre, self.xc, lst.xb,
                                                      lst.half_skin2, lst.flag, err)
        ck.group_list_kernel[1, 1](ev.part_code, engine.box, ev.params, self.skin,
                                   self.reach2, self.state, lst.radius, lst.flag, err)
        lst.build(engine, self.xc, seq, ev.k)


class DeviceEngine:
    """A :class:`avimd.Simulation`'s state and events on a CUDA device (see the module notes).

    Made by ``Simulation(..., device="cuda")``; refuses, by name, what has no device kernel."""

    def __init__(self, sim):
        why = _unsupported(sim)
        if why is not None:
            raise InputError(f"device='cuda' cannot run this simulation: {why}")
        self.cuda = cuda_module()
        self.simulated = simulator_enabled()
        cuda = self.cuda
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
        from .subsystems import split_work

        iws = split_work(sim._work)[0]  # the CPU's workspaces, once for all subsystems
        self.events = [_Events(self, sim, k, iws) for k in range(len(sim.subsystems))]
        self.events_per_round = 16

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
                ev.list.rebuild()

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
                    ev.list.rebuild()
                while True:
                    ev.launch(self, 0.0, 0.0, 0, with_energy=True)
                    code, _, _, need = self.err.copy_to_host()
                    if code == 0:
                        break
                    if not self._recover(ev, code, need):  # pragma: no cover (no drift here)
                        raise RuntimeError(f"device evaluation failed with code {code}")
                part = pk.part[pk.part_ptr[ev.k]:pk.part_ptr[ev.k + 1]]
                np.add.at(forces, part, ev.fl.copy_to_host())
            energies = self.energy.copy_to_host() + np.array([ev.self_energy
                                                              for ev in self.events])
        finally:
            for a, host in zip((self.x, self.v, self.t_last), saved):
                a.copy_to_device(host)
            for ev in self.events:
                if ev.list is not None:
                    ev.list.rebuild()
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
    return f"cuda ({device_name()})"


__all__ = ["DeviceEngine", "check_device", "describe", "device_name", "simulator_enabled"]
