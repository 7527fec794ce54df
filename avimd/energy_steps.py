"""Energy-conserving time adaptation for small systems (Kane, Marsden and Ortiz 1999).

The fixed-step AVI chooses every subsystem's times in advance; here each event of subsystem K
also solves a discrete energy equation for K's next time, so that a discrete energy is
conserved to the solver's tolerance. It is the lecture's "energy-conserving AVI" (solving
D_{t_K} S_d = 0 for the times), which it calls implicit and hard; this module says where it
works and where it does not (``EnergySteppingAVI``'s notes).

**The discrete action.** Each subsystem's potential enters with the trapezoidal rule over its own
intervals, S_d = sum kinetic - sum_K sum_j (t_K^{j+1} - t_K^j) (V_K^j + V_K^{j+1}) / 2, which for
fixed steps is the AVI (velocity Verlet for one subsystem). Stationarity in the positions gives
the kick of event j with the weight w = (h_{j-1} + h_j) / 2, h_j = t_K^{j+1} - t_K^j;
stationarity in the time t_K^j gives the local energy balance

    sum_{a in K} m_a (|v_a^+|^2 - |v_a^-|^2) / 2 + (V_K(x_K^{j+1}) - V_K(x_K^{j-1})) / 2 = 0,

v^- and v^+ the velocities of K's particles just before and after the kick. Both involve h_j:
the kick weight and the position x_K^{j+1} = x_K^j + h_j v^+ where K is next evaluated. For one
subsystem (or subsystems on disjoint particles) that position is exact and this is Kane, Marsden
and Ortiz's energy-momentum integrator with the Verlet discrete Lagrangian. Where other
subsystems kick K's particles before t_K^{j+1}, x_K^{j+1} is predicted by K's own drift and the
equation of K's next event carries the prediction's error (V_K^{j+1} - its prediction) / 2, so the
bookkeeping energy

    E_d = sum_a m_a |v_a|^2 / 2 + sum_K (V_K(last event) + V_K(predicted next event)) / 2

changes at no event that solves its equation (the exact variational equations of a shared
particle couple every subsystem's next time: a global implicit system, not attempted).

**The solver.** Each event solves g(h) = E_d(after the event, step h) - E_0 = 0 for h in
``band`` times K's nominal step: Newton from the previous step (g' from the forces at the trial
position), then, if Newton leaves the band or stalls, a scan of the band for sign changes and
bisection in the one nearest the previous step. Each trial costs one evaluation of K's kernel.
Targeting E_0 (not the energy before the event) lets later events repay an earlier event's
defect.

**The fallback.** When g has no root in the band, the event takes K's nominal step (the
fixed-step AVI's) and its residual |g| is added to ``energy_defect``: the run goes on, the
discrete energy is off by that much until a later event repays it, and ``fallbacks`` counts such
events per subsystem. Kicks are always along -dV_K/dx with one scalar weight, so linear and
angular momentum stay exact for invariant potentials whatever the solver does.

**Where it fails** (benchmarks/README, "Energy-conserving time adaptation"): along the discrete
flow E_d depends on h only at O(h) (the exact flow conserves energy, so the discrete energy's
sensitivity to the step vanishes with the step), while the step's own error in E_d is O(h^2)
and changes sign with the state. Wherever the power sum v . dF/dt vanishes (turning points,
inflection points of V) no step in a bounded band balances the energy, and the fallback takes
over; keeping E_d exact elsewhere makes the steps wander over the band.
"""

import math

import numpy as np
from ase import units
from numba import njit

from . import _loop
from ._borrowed import matrix
from .errors import InputError, SimulationError
from .simulation import Simulation
from .subsystems import Work, grown
from potentials.function_table import kernel_at

DONE, OVERFLOW, NONFINITE, RUNAWAY, PAUSED = 0, 2, 3, 5, 4

#: Default band of steps, as multiples of each subsystem's nominal step.
BAND = (0.5, 2.0)
#: Default tolerance on the discrete energy, relative to the system's energy scale.
TOLERANCE = 1e-12
#: Points of the band scanned for a sign change when Newton fails.
SCAN_POINTS = 24
#: Newton and bisection iterations at most per event.
MAX_ITERATIONS = 60
#: Events per compiled call (Ctrl-C and progress between calls).
EVENTS_PER_CALL = 20000


@njit(cache=True, inline="always")
def _evaluate(kernels, pk, wk, k, xs, fs, n):
    """V_K at the positions xs[:n] (K's particles, in its order); forces into fs[:n]. Returns
    (energy, overflowed)."""
    for i in range(n):
        for d in range(3):
            fs[i, d] = 0.0
    iw = wk.iw[wk.span[k, 0]:wk.span[k, 1]]
    fw = wk.fw[wk.span[k, 2]:wk.span[k, 3]]
    terms = matrix(pk.idx, pk.idx_ptr[k], pk.idx_rows[k], pk.idx_cols[k])
    params = matrix(pk.par, pk.par_ptr[k], pk.par_rows[k], pk.par_cols[k])
    energy = kernel_at(kernels, pk.kinds[k])(xs[:n], pk.box, terms, params, iw, fw, fs[:n])
    return energy, iw[0] != 0


@njit(cache=True)
def _trial(kernels, pk, wk, k, p0, n, inv_m, v, xl, fl, h_prev, h, xt, ft, vt):
    """K's state after its event with the step h: vt = v^+ (kick weight (h_prev + h) / 2),
    xt = the predicted next positions, V_K there (forces in ft). Returns (kinetic energy change,
    V_K(xt), dg/dh without its constant part, overflowed)."""
    w = 0.5 * (h_prev + h)
    dke = 0.0
    for i in range(n):
        a = pk.part[p0 + i]
        c = inv_m[a]
        for d in range(3):
            vp = v[a, d] + w * c * fl[i, d]
            dke += 0.5 * (vp * vp - v[a, d] * v[a, d]) / c if c > 0.0 else 0.0
            vt[i, d] = vp
            xt[i, d] = xl[i, d] + h * vp
    e_next, over = _evaluate(kernels, pk, wk, k, xt, ft, n)
    # dg/dh = (1/2) sum v+ . F - (1/2) sum F(xt) . (v+ + (h/2) F / m)
    slope = 0.0
    for i in range(n):
        c = inv_m[pk.part[p0 + i]]
        for d in range(3):
            slope += 0.5 * vt[i, d] * fl[i, d] - 0.5 * ft[i, d] * (vt[i, d] +
                                                                  0.5 * h * c * fl[i, d])
    return dke, e_next, slope, over


@njit(cache=True, inline="always")
def _residual(kernels, pk, wk, k, p0, n, inv_m, v, xl, fl, h_prev, h, xt, ft, vt, const,
              stats):
    """g(h) = E_d after K's event with step h - E_0 (``const`` holds the rest of the balance),
    counting the trial's evaluation: (g, the kinetic energy change, V_K at the predicted next
    positions, dg/dh, overflowed)."""
    dke, e_next, slope, over = _trial(kernels, pk, wk, k, p0, n, inv_m, v, xl, fl, h_prev, h,
                                      xt, ft, vt)
    stats[k, 1] += 1
    return dke + 0.5 * e_next + const, dke, e_next, slope, over


@njit(cache=True)
def run_energy_events(kernels, pk, wk, x, v, t_last, inv_m, t_next, h_prev, e_last, e_pred,
                      energy, stats, h_range, xl, fl, xt, ft, vt, lo, hi, tol, t_stop,
                      max_events, max_dx2):
    """Events with t <= t_stop in (t, k) order, each solving its energy equation for its step.

    ``energy`` = [E_0, E_d now, energy defect]; ``stats`` = (nk, 3) int64 per subsystem:
    events, kernel evaluations, fallbacks; ``h_range`` = (nk, 2) smallest and largest step taken.
    Returns (status, k, particle, events done). An event that does not complete (OVERFLOW,
    NONFINITE, RUNAWAY) changed nothing but the drift of K's particles to its time (repeating it
    at that time is a no-op), so it is retried or reported as in :mod:`avimd._loop`.
    """
    nk = t_next.size
    done = 0
    while done < max_events:
        k = 0
        for q in range(1, nk):
            if t_next[q] < t_next[k]:
                k = q
        t = t_next[k]
        if t > t_stop:
            return DONE, -1, -1, done
        n, far = _loop.drift(pk, k, t, x, v, t_last, xl, fl, max_dx2)
        if far >= 0:
            return RUNAWAY, k, far, done
        p0 = pk.part_ptr[k]
        e_now, over = _evaluate(kernels, pk, wk, k, xl, fl, n)
        stats[k, 1] += 1
        if over:
            return OVERFLOW, k, -1, done
        bad = _loop.first_nonfinite(pk, k, fl, n)
        if not math.isfinite(e_now) or bad >= 0:
            return NONFINITE, k, bad, done
        # g(h) = dke(h) + (e_now + e_next(h) - e_last - e_pred) / 2 - (E_0 - E_d)
        const = 0.5 * (e_now - e_last[k] - e_pred[k]) - (energy[0] - energy[1])
        h0 = pk.h[k]
        h_lo, h_hi = lo * h0, hi * h0
        # Newton from the previous step
        h = min(max(h_prev[k], h_lo), h_hi)
        found = False
        g = 0.0
        e_next = 0.0
        for it in range(MAX_ITERATIONS):
            g, dke, e_next, slope, over = _residual(kernels, pk, wk, k, p0, n, inv_m, v, xl,
                                                    fl, h_prev[k], h, xt, ft, vt, const, stats)
            if over:
                return OVERFLOW, k, -1, done
            if abs(g) <= tol and math.isfinite(e_next):
                found = True
                break
            if slope == 0.0 or not math.isfinite(g):
                break
            h_new = h - g / slope
            if not (h_lo <= h_new <= h_hi):
                break
            h = h_new
        if not found:
            # scan the band (geometric points) for the sign change nearest h_prev, bisect it
            best_a, best_b, best_d = -1.0, -1.0, np.inf
            g_a = 0.0
            ratio = (h_hi / h_lo) ** (1.0 / (SCAN_POINTS - 1)) if h_hi > h_lo else 1.0
            h_a = h_lo
            g_prev = 0.0
            for s in range(SCAN_POINTS if h_hi > h_lo else 1):
                hs = h_lo * ratio ** s if s < SCAN_POINTS - 1 else h_hi
                gs, dke, e_next, slope, over = _residual(kernels, pk, wk, k, p0, n, inv_m, v,
                                                         xl, fl, h_prev[k], hs, xt, ft, vt,
                                                         const, stats)
                if over:
                    return OVERFLOW, k, -1, done
                if s > 0 and math.isfinite(gs) and math.isfinite(g_prev) and \
                        (gs > 0.0) != (g_prev > 0.0):
                    dist = abs(math.log(math.sqrt(h_a * hs) / h_prev[k]))
                    if dist < best_d:
                        best_a, best_b, best_d, g_a = h_a, hs, dist, g_prev
                h_a, g_prev = hs, gs
            if best_a > 0.0:
                a_, b_ = best_a, best_b
                for it in range(MAX_ITERATIONS):
                    h = 0.5 * (a_ + b_)
                    g, dke, e_next, slope, over = _residual(kernels, pk, wk, k, p0, n, inv_m,
                                                            v, xl, fl, h_prev[k], h, xt, ft,
                                                            vt, const, stats)
                    if over:
                        return OVERFLOW, k, -1, done
                    if abs(g) <= tol:
                        found = True
                        break
                    if (g > 0.0) == (g_a > 0.0):
                        a_, g_a = h, g
                    else:
                        b_ = h
                    if b_ - a_ <= 1e-15 * b_:
                        break
        if not found:  # no root in the band: the nominal step; its residual is the defect
            h = h0
            g, dke, e_next, slope, over = _residual(kernels, pk, wk, k, p0, n, inv_m, v, xl,
                                                    fl, h_prev[k], h, xt, ft, vt, const, stats)
            if over:
                return OVERFLOW, k, -1, done
            stats[k, 2] += 1
            energy[2] += abs(g)
        if not math.isfinite(e_next):
            return NONFINITE, k, -1, done
        bad = _loop.first_nonfinite(pk, k, vt, n)
        if bad >= 0:
            return NONFINITE, k, bad, done
        # apply: the kick (vt = v^+ of the chosen h), K's energies, clock and step
        for i in range(n):
            a = pk.part[p0 + i]
            for d in range(3):
                v[a, d] = vt[i, d]
        energy[1] += dke + 0.5 * (e_now + e_next - e_last[k] - e_pred[k])
        e_last[k] = e_now
        e_pred[k] = e_next
        h_prev[k] = h
        t_next[k] = t + h
        h_range[k, 0] = min(h_range[k, 0], h)
        h_range[k, 1] = max(h_range[k, 1], h)
        stats[k, 0] += 1
        done += 1
    return PAUSED, -1, -1, done


class EnergySteppingAVI:
    """The AVI with each event's next time solved from the discrete energy equation.

    For small systems: each event of subsystem K costs one evaluation of its kernel plus one per
    solver trial (2 to 5 where Newton converges, up to ``SCAN_POINTS`` + 60 where it does not),
    and the next event is found by a scan over the subsystems. See the module notes for the
    action, the solver, the fallback and where it fails.

    Parameters
    ----------
    atoms : ase.Atoms
        As for :class:`avimd.Simulation` (open or orthorhombic periodic boxes).
    subsystems : list of avimd.Subsystem
        Compiled force potentials; each ``dt`` is the nominal step (the first step, the
        fallback, and the centre of the band). No thermostats, Python potentials, constraints or
        phases.
    band : (float, float)
        Steps allowed, as multiples of each nominal step (default ``BAND``).
    tol : float
        Tolerance on the discrete energy, relative to the energy scale
        sum |V_K| + kinetic energy at t = 0 (default ``TOLERANCE``).

    After ``run(duration)``: ``discrete_energy()`` (the conserved E_d), ``total_energy()`` (the
    reported-state estimate of :class:`avimd.Simulation`: positions on their paths, each last
    impulse spread over [t - h_{j-1}/2, t + h_j/2]), ``linear_momentum()``,
    ``angular_momentum()``, ``steps``, ``step_range``, ``fallbacks``, ``energy_defect``,
    ``force_evaluations`` and ``n_events``.
    """

    def __init__(self, atoms, subsystems, *, band=BAND, tol=TOLERANCE):
        lo, hi = _band(band)
        tol = _number(tol, "tol")
        if not 0.0 < tol < 1e-2:
            raise InputError(f"EnergySteppingAVI: tol must be in (0, 0.01) (relative to the "
                             f"energy scale), got {tol!r}")
        for s in subsystems if isinstance(subsystems, (list, tuple)) else ():
            if getattr(s, "phase", 0.0):
                raise InputError(f"EnergySteppingAVI: subsystem {s.name!r} has phase "
                                 f"{s.phase}: energy steps start every subsystem at t = 0")
        sim = Simulation(atoms, subsystems)  # validates; applies the half kicks at t = 0
        pk = sim._packed
        for k, kind in enumerate(pk.kinds):
            if kind < 0:
                what = "a Python potential" if kind == _loop.PYTHON else "a forcing (thermostat)"
                raise InputError(f"EnergySteppingAVI: subsystem {sim.names[k]!r} is {what}; "
                                 "energy steps need compiled force kernels")
        if sim._clusters.kind.size:
            raise InputError("EnergySteppingAVI: constraints and rigid bodies are not supported "
                             "(their drift is not a straight line)")
        if sim.fixed.any():
            raise InputError("EnergySteppingAVI: FixAtoms is not supported")
        if len(sim.box) == 6:
            raise InputError("EnergySteppingAVI: triclinic boxes are not supported")
        self._sim = sim
        self.names = sim.names
        self.band = (lo, hi)
        nk = len(pk.h)
        self._t_next = pk.h.copy()  # event 1 of every subsystem at its nominal step
        self._h_prev = pk.h.copy()
        self._e_last = sim._last_e.copy()  # V_K at t = 0 (the half kicks' evaluations)
        self._stats = np.zeros((nk, 3), np.int64)
        self._stats[:, 0] = 1  # the t = 0 events
        self._stats[:, 1] = 1
        self._h_range = np.column_stack([pk.h, pk.h])
        nmax = sim._xl.shape[0]
        self._xt, self._ft, self._vt = np.zeros((nmax, 3)), np.zeros((nmax, 3)), \
            np.zeros((nmax, 3))
        # V_K at its first predicted event: x + h_K v
        self._e_pred = np.zeros(nk)
        for k in range(nk):
            part = sim._particles_of(k)
            xs = sim._x[part] + pk.h[k] * sim._v[part]
            self._e_pred[k] = self._energy(k, xs)
            self._stats[k, 1] += 1
        kinetic = sim._kinetic_avi()
        e0 = kinetic + 0.5 * float((self._e_last + self._e_pred).sum())
        self._energy_state = np.array([e0, e0, 0.0])
        self._tol = tol * (kinetic + float(np.abs(self._e_last).sum()) + 1e-300)
        self._time = 0.0
        self._report = None

    # ------------------------------------------------------------------ running
    def _energy(self, k, xs):
        sim = self._sim
        n = len(xs)
        while True:
            xl = np.ascontiguousarray(xs, dtype=np.float64)
            e, over = _evaluate(sim._kernels, sim._packed, sim._work, k, xl, sim._fl, n)
            if not over:
                return float(e)
            sim._grow(k)

    def run(self, duration):
        """Advance by ``duration`` [ASE time units]: every event at or before the end."""
        duration = _number(duration, "duration")
        if duration < 0:
            raise InputError(f"EnergySteppingAVI.run: duration must be >= 0, got {duration!r}")
        sim = self._sim
        if sim._failed is not None:
            raise sim._failed
        t_end = self._time + duration
        while True:
            try:
                status, k, a, _ = run_energy_events(
                    sim._kernels, sim._packed, sim._work, sim._x, sim._v, sim._t_last,
                    sim._inv_m, self._t_next, self._h_prev, self._e_last, self._e_pred,
                    self._energy_state, self._stats, self._h_range, sim._xl, sim._fl, self._xt,
                    self._ft, self._vt, self.band[0], self.band[1], self._tol, t_end,
                    EVENTS_PER_CALL, sim._max_dx2)
            except Exception as err:  # raised in a kernel: the event applied nothing but its
                k = int(np.argmin(self._t_next))  # drift, its subsystem keeps its time
                t = float(self._t_next[k])
                self._time = float(sim._t_last.max())
                self._report = None
                sim._failed = SimulationError(
                    f"subsystem {self.names[k]!r} failed at t = {t / units.fs:.6g} fs: "
                    f"{type(err).__name__}: {err}", time=t, subsystem=self.names[k])
                raise sim._failed from err
            if status == DONE:
                break
            if status == PAUSED:
                continue
            if status == OVERFLOW:
                sim._grow(k)
                continue
            t = float(self._t_next[k])
            self._time = float(sim._t_last.max())
            self._report = None
            if status == RUNAWAY:
                err = SimulationError(
                    f"subsystem {self.names[k]!r}: particle {a} moved farther than "
                    f"{math.sqrt(sim._max_dx2):.3g} Å in one drift at t = {t / units.fs:.6g} "
                    "fs: the run is blowing up (step too long for the forces)", time=t,
                    subsystem=self.names[k], particle=int(a) if a >= 0 else None)
            else:
                err = SimulationError(
                    f"subsystem {self.names[k]!r}: non-finite energy or force at t = "
                    f"{t / units.fs:.6g} fs" + (f" on particle {a}" if a >= 0 else ""),
                    time=t, subsystem=self.names[k], particle=int(a) if a >= 0 else None)
            sim._failed = err
            raise err
        self._time = t_end
        self._report = None

    # ---------------------------------------------------------------- reports
    @property
    def time(self):
        """Simulated time [ASE time units]."""
        return self._time

    def _state(self):
        """(positions, synchronized velocities, per-subsystem energies) at ``time``, cached."""
        if self._report is not None:
            return self._report
        sim = self._sim
        xr = _loop.positions_at(sim._x, sim._v, sim._t_last, self._time, 0.0)
        nk = len(self.names)
        energies, dv = np.zeros(nk), np.zeros_like(xr)
        # a report must not touch the run's neighbor lists: it evaluates with copies
        work = Work(*(a.copy() for a in sim._work))
        for k in range(nk):
            part = sim._particles_of(k)
            xl = np.ascontiguousarray(xr[part])
            fl = np.zeros_like(xl)
            while True:
                try:
                    e, over = _evaluate(sim._kernels, sim._packed, work, k, xl, fl, len(part))
                except Exception as err:  # raised in a kernel: nothing of the run changed
                    raise SimulationError(
                        f"evaluating subsystem {self.names[k]!r} at t = "
                        f"{self._time / units.fs:.6g} fs for a report failed in its kernel: "
                        f"{type(err).__name__}: {err}", time=self._time,
                        subsystem=self.names[k]) from err
                if not over:
                    break
                work = grown(work, k, sim.subsystems[k].potential)
            energies[k] = e
            # the part of K's last impulse, spread over [t - h_{j-1}/2, t + h_j/2], after time
            c = self._t_next[k] - 0.5 * self._h_prev[k] - self._time
            dv[part] += c * fl * sim._inv_m[part, None]
        self._report = (xr, sim._v - dv, energies)
        return self._report

    def get_positions(self):
        """(n, 3) positions [Å] at ``time`` (each particle on its straight path)."""
        return self._state()[0].copy()

    def get_velocities(self):
        """(n, 3) synchronized velocities [Å / ASE time] at ``time`` (the reported-state rule of
        :class:`avimd.Simulation`, with each subsystem's variable steps)."""
        return self._state()[1].copy()

    def potential_energy(self):
        """sum_K V_K at the positions at ``time`` [eV]."""
        return float(self._state()[2].sum())

    def kinetic_energy(self):
        """Kinetic energy of the synchronized velocities [eV]."""
        v = self._state()[1]
        return 0.5 * float(np.einsum("a,ad,ad->", self._sim.masses, v, v))

    def total_energy(self):
        """Reported-state energy [eV]: what :meth:`avimd.Simulation.total_energy` estimates."""
        return self.kinetic_energy() + self.potential_energy()

    def discrete_energy(self):
        """The bookkeeping energy E_d [eV] recomputed from the state: kinetic energy of the AVI
        velocities plus, per subsystem, the mean of V_K at its last event and at its predicted
        next event. Conserved to ``tol`` at every event that finds its step."""
        return self._sim._kinetic_avi() + 0.5 * float((self._e_last + self._e_pred).sum())

    @property
    def initial_energy(self):
        """E_d after the t = 0 half kicks [eV]: the energy every event aims at."""
        return float(self._energy_state[0])

    @property
    def energy_defect(self):
        """Sum of |residual| [eV] of the events that found no step in the band."""
        return float(self._energy_state[2])

    @property
    def tolerance(self):
        """The solver's tolerance on E_d [eV]."""
        return self._tol

    def linear_momentum(self):
        """(3,) sum m_a v_a of the AVI velocities [amu Å / ASE time]."""
        return self._sim.masses @ self._sim._v

    def angular_momentum(self):
        """(3,) sum x_a(t) x m_a v_a about the origin, positions at ``time``."""
        xr = self._state()[0]
        return np.cross(xr, self._sim.masses[:, None] * self._sim._v).sum(axis=0)

    @property
    def steps(self):
        """``{name: the step [ASE time] its last event chose}``."""
        return {n: float(h) for n, h in zip(self.names, self._h_prev)}

    @property
    def step_range(self):
        """``{name: (smallest, largest) step taken [ASE time]}``."""
        return {n: (float(a), float(b)) for n, (a, b) in zip(self.names, self._h_range)}

    @property
    def fallbacks(self):
        """``{name: events that found no step in the band}``."""
        return {n: int(c) for n, c in zip(self.names, self._stats[:, 2])}

    @property
    def force_evaluations(self):
        """``{name: kernel evaluations}`` (events plus solver trials)."""
        return {n: int(c) for n, c in zip(self.names, self._stats[:, 1])}

    @property
    def n_events(self):
        """Events processed (the t = 0 half kicks included)."""
        return int(self._stats[:, 0].sum())

    def __repr__(self):
        return (f"EnergySteppingAVI({len(self.names)} subsystems, t = "
                f"{self._time / units.fs:.6g} fs, band {self.band}, {self.n_events} events, "
                f"{sum(self.fallbacks.values())} fallbacks)")


def _number(value, what):
    if isinstance(value, (bool, np.bool_, str, bytes)) or not np.isscalar(value):
        raise InputError(f"EnergySteppingAVI: {what} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"EnergySteppingAVI: {what} must be finite, got {value!r}")
    return value


def _band(band):
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise InputError(f"EnergySteppingAVI: band must be (smallest, largest) multiples of the "
                         f"nominal step, got {band!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= 1.0 <= hi):
        raise InputError(f"EnergySteppingAVI: band must satisfy 0 < smallest <= 1 <= largest "
                         f"(multiples of the nominal step), got {band!r}")
    return lo, hi


__all__ = ["EnergySteppingAVI", "run_energy_events", "BAND", "TOLERANCE"]
