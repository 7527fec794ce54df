"""Automatic steps: ``Subsystem(potential, dt="auto")``.

A subsystem's step comes from its own stiffness: the fastest mode its forces drive at the
starting positions, the largest eigenvalue omega^2 of the mass-weighted Hessian M^-1/2 H M^-1/2
of its potential alone (power iteration on Hessian-vector products, each a central difference
of the subsystem's own forces: for a bond term that is k / m_reduced, for a water molecule's
two O-H bonds their coupled stretch, for a pair potential the stiffest contact present), so
T = 2 pi / omega and

    h = T / STEPS_PER_PERIOD

(velocity Verlet is stable up to T / pi; STEPS_PER_PERIOD = 20 is the usual accuracy rule for
the fastest mode, about 0.45 fs for an O-H stretch). Then the step is moved off the resonances
with the faster modes it touches (Fong, Darve and Lew 2008: an impulse that repeats at half or
a third of a fast period pumps that mode): for every other subsystem sharing a particle with
it whose own period T_f is shorter than this subsystem's, a step within RESONANCE_BAND of
T_f / 2 or T_f / 3 goes to the band's lower edge, and a step beyond the band under T_f / 2 is
cut to that edge (impulses are resonant at T_f / 2 and at each of its multiples, so no longer
step is safe).
Fixed steps of other subsystems are taken as given; their modes count as the faster ones an
automatic step must stay off.

Each automatic subsystem gets ``step_note``, the why of its step ("own mode T = 9.07 fs: T/20;
below T/3 of 'bonds'"), shown in its ``repr``, in ``avimd run``'s summary and in
``avimd compare --auto``.
"""

import math

import numpy as np
from ase import units

from .errors import InputError, where

#: h = T / STEPS_PER_PERIOD for the fastest mode of a subsystem's own forces.
STEPS_PER_PERIOD = 20.0

#: Relative half-width of the resonance bands around T_f / 2 and T_f / 3.
RESONANCE_BAND = 0.15

#: The resonant fractions of a faster period that an automatic step is moved off.
RESONANCES = (2, 3)

#: Largest displacement [Å] of a finite-difference Hessian-vector product.
PROBE = 1e-4

#: Power iterations at most, and their relative tolerance on omega^2.
MAX_ITERATIONS = 300
TOLERANCE = 1e-6


def fastest_mode(potential, particles, inv_masses, positions, box, seed=0):
    """omega^2 [1/(ASE time)^2] of the fastest mode of ``potential`` on ``particles`` at
    ``positions``: the largest eigenvalue of its mass-weighted Hessian, by power iteration
    (shifted when the largest in size is negative: a saddle's unstable direction). Particles
    with ``inv_masses`` 0 (FixAtoms) do not move. Returns (omega^2, iterations)."""
    x = np.ascontiguousarray(positions[particles], dtype=np.float64)
    box = np.ascontiguousarray(box, dtype=np.float64)
    idx, params, iw, fw = potential.kernel_arrays(particles, np.asarray(positions, np.float64),
                                                  box)
    kernel = potential.kernel_for(box)
    inv_sqrt_m = np.sqrt(inv_masses[particles])[:, None]

    def forces(y):
        nonlocal iw, fw
        while True:
            f = np.zeros_like(y)
            kernel(np.ascontiguousarray(y), box, idx, params, iw, fw, f)
            if iw[0] == 0:
                return f
            iw, fw = potential.grow(iw, fw)

    def hessian_times(u):
        """M^-1/2 H M^-1/2 u by a central difference of the forces."""
        y = inv_sqrt_m * u
        size = np.abs(y).max()
        if size == 0.0:
            return np.zeros_like(u)
        eps = PROBE / size
        return -inv_sqrt_m * (forces(x + eps * y) - forces(x - eps * y)) / (2.0 * eps)

    def iterate(shift):
        rng = np.random.default_rng(seed)
        u = rng.normal(size=x.shape) * (inv_sqrt_m > 0)
        u /= max(np.linalg.norm(u), 1e-300)
        lam = 0.0
        for it in range(1, MAX_ITERATIONS + 1):
            w = hessian_times(u) + shift * u
            new = float(u.ravel() @ w.ravel())
            norm = np.linalg.norm(w)
            if norm == 0.0:
                return 0.0, it
            u = w / norm
            if it > 5 and abs(new - lam) <= TOLERANCE * abs(new):
                return new - shift, it
            lam = new
        return lam - shift, MAX_ITERATIONS

    lam, its = iterate(0.0)
    if lam < 0.0:  # the largest in size is a negative curvature: shift it to the bottom
        lam, more = iterate(-lam)
        its += more
    return max(lam, 0.0), its


def resolve(subsystems, names, particles, inv_masses, positions, box):
    """Give every ``dt="auto"`` subsystem that has none yet its step (``dt``) and
    ``step_note`` (module notes); ``inv_masses`` 0 for frozen atoms. A subsystem keeps the
    step it was given (by its first Simulation, or by a checkpoint)."""
    auto = [k for k, s in enumerate(subsystems) if s.auto and s.dt is None]
    if not auto:
        return
    sets = [set(p.tolist()) for p in particles]
    period = {}
    for k, s in enumerate(subsystems):
        touches = any(sets[k] & sets[a] for a in auto)
        if k not in auto and not touches:
            continue
        pot = s.potential
        here = where(names[k], k)
        if pot.kernel is None or pot.action != "kick":
            if k in auto:
                what = "a Python potential" if pot.kernel is None else "a forcing"
                raise InputError(f"{here}: dt='auto' needs a compiled force kernel to find its "
                                 f"modes; {type(pot).__name__} is {what}: give its step")
            continue
        omega2, _ = fastest_mode(pot, particles[k], inv_masses, positions, box)
        if omega2 <= 0.0:
            if k in auto:
                raise InputError(f"{here}: dt='auto': {type(pot).__name__} has no curvature at "
                                 "these positions (no mode sets a step): give its step")
            continue
        period[k] = 2.0 * math.pi / math.sqrt(omega2)
    for k in auto:
        s = subsystems[k]
        t_own = period[k]
        per = s.steps_per_period or STEPS_PER_PERIOD
        h = t_own / per
        note = f"own mode T = {t_own / units.fs:.3g} fs: T/{per:g}"
        faster = sorted((period[j], j) for j in period
                        if j != k and period[j] < t_own and sets[j] & sets[k])
        for t_f, j in faster:
            edge = (1.0 - RESONANCE_BAND) * t_f / 2.0
            if h > edge:
                h = edge
                note += (f"; cut to {1 - RESONANCE_BAND:g} T/2 of {names[j]!r} "
                         f"({t_f / units.fs:.3g} fs)")
            for r in RESONANCES:
                centre = t_f / r
                if abs(h - centre) < RESONANCE_BAND * centre:
                    h = (1.0 - RESONANCE_BAND) * centre
                    note += f"; moved below T/{r} of {names[j]!r} ({t_f / units.fs:.3g} fs)"
        check_step = getattr(s.potential, "check_step", None)
        if check_step is not None:
            check_step(h, f"subsystem {names[k]!r}")
        s.dt = float(h)
        s.step_note = f"auto {h / units.fs:.4g} fs ({note})"
