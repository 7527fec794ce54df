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

A subsystem whose particles also feel a faster subsystem's forces takes its step from a
balance with that subsystem (the fastest one it touches, f) rather than from its own mode. The
leading error of splitting a slow force off a fast one (Strang splitting, the modified
Hamiltonian's H^2 terms) is the cross term H^2 F_k . M^-1 F_f / 12, whose size per particle
is a_k a_f with a = rms |F| / sqrt(m) over the shared particles (f's own error,
h_f^2 omega_f^2 kT, is a_f^2 in the same measure: a thermal mode has |F|^2 / m = omega^2 kT).
With independent errors adding in variance, the plan of least cost (c_k / H_k summed) at a
given total error takes (Lagrange)

    H_k = h_f ((c_k / c_f) (a_f / a_k)^2)^(1/5)

for c the work of one evaluation (:func:`evaluation_work`: a count, so the steps do not depend
on the machine's speed), the forces taken at the starting positions. The balance gives at
least h_f and at most OWN_MODE_SLACK times the subsystem's own-mode step
T / steps_per_period; it is not used where either subsystem has no force at the start (below
those of a REST_DISPLACEMENT along its fastest mode: a state at rest in a minimum says nothing
of the thermal forces), and that step is its own mode's; where only the faster one is at rest
(a built water box with velocities drawn, its bonds at their rest lengths), its forces are a
thermal mode's, |F| / sqrt(m) = omega sqrt(kT), kT from the velocities of the shared particles.
Then the resonance rule above.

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

#: The exponent of the force balance (module notes): errors adding in variance, H^4 each.
BALANCE_POWER = 0.2

#: The longest step the force balance may give, in units of the subsystem's own-mode step.
OWN_MODE_SLACK = 2.0

#: Forces below those of a displacement of this size [Å] along a subsystem's fastest mode
#: (m omega^2 u) count as none: a state at rest in a minimum, with nothing to balance.
REST_DISPLACEMENT = 1e-6

#: The work of one evaluation (:func:`evaluation_work`) in units of one harmonic bond term:
#: per term of a bonded potential by its arity (2: bond, 3: angle, 4: torsion...), per pair
#: within a pair potential's list reach, and per particle of an event (drift and kick). Rough
#: costs measured on the water box (2-core VM): bond 14 ns a term, angle 51 ns, the DSF
#: parts about 32 ns a pair in reach; the balance takes their fifth root.
TERM_WORK = {2: 1.0, 3: 3.0, 4: 4.0}
PAIR_WORK = 2.0
PARTICLE_WORK = 0.25

#: Largest displacement [Å] of a finite-difference Hessian-vector product.
PROBE = 1e-4

#: Power iterations at most, and their relative tolerance on omega^2.
MAX_ITERATIONS = 300
TOLERANCE = 1e-6


def _force_function(potential, particles, positions, box):
    """y -> the forces [eV/Å] of ``potential`` on ``particles`` at their positions y, through
    its kernel (the workspace grown when its list overflows)."""
    box = np.ascontiguousarray(box, dtype=np.float64)
    idx, params, iw, fw = potential.kernel_arrays(particles, np.asarray(positions, np.float64),
                                                  box)
    kernel = potential.kernel_for(box)

    def forces(y):
        nonlocal iw, fw
        while True:
            f = np.zeros_like(y)
            kernel(np.ascontiguousarray(y), box, idx, params, iw, fw, f)
            if iw[0] == 0:
                return f
            iw, fw = potential.grow(iw, fw)
    return forces


def evaluation_work(potential, particles, positions, box):
    """The work of one evaluation of ``potential`` on ``particles`` in units of a bond term
    (TERM_WORK, PAIR_WORK, PARTICLE_WORK): its terms, or the pairs of its particles within its
    list's reach at ``positions`` (split between its shares), plus the event's drift and kick
    of every particle. A count, not a timing: the same steps on every machine."""
    from potentials import neighbors

    n = len(particles)
    terms = getattr(potential, "terms", None)
    reach = getattr(potential, "list_reach", None)
    if terms is not None:
        work = len(terms) * TERM_WORK.get(int(getattr(potential, "arity", 2)), 4.0)
    elif reach is not None:
        x = np.asarray(positions, np.float64)[particles]
        work = PAIR_WORK * neighbors.count_pairs(x, box, reach())
        share = getattr(potential, "share", None)
        if share is not None:
            work /= share[1]
    else:
        work = float(n)  # a custom kernel: one unit per particle
    return work + PARTICLE_WORK * n


def force_scale(forces, inv_masses):
    """rms |F| / sqrt(m) [eV / (Å amu^1/2)] over the particles that move (``inv_masses`` >
    0); 0.0 when none does."""
    moving = inv_masses > 0
    if not moving.any():
        return 0.0
    return float(np.sqrt(np.mean(np.sum(forces[moving] ** 2, axis=1) * inv_masses[moving])))


def fastest_mode(potential, particles, inv_masses, positions, box, seed=0):
    """omega^2 [1/(ASE time)^2] of the fastest mode of ``potential`` on ``particles`` at
    ``positions``: the largest eigenvalue of its mass-weighted Hessian, by power iteration
    (shifted when the largest in size is negative: a saddle's unstable direction). Particles
    with ``inv_masses`` 0 (FixAtoms) do not move. Returns (omega^2, iterations)."""
    x = np.ascontiguousarray(positions[particles], dtype=np.float64)
    forces = _force_function(potential, particles, positions, box)
    inv_sqrt_m = np.sqrt(inv_masses[particles])[:, None]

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


def resolve(subsystems, names, particles, inv_masses, positions, box, velocities=None):
    """Give every ``dt="auto"`` subsystem that has none yet its step (``dt``) and
    ``step_note`` (module notes); ``inv_masses`` 0 for frozen atoms. A subsystem keeps the
    step it was given (by its first Simulation, or by a checkpoint). Where the fastest
    subsystem a slower one touches has no force at the start, its forces in the balance are a
    thermal mode's, omega sqrt(kT), at the kinetic temperature of ``velocities``."""
    auto = [k for k, s in enumerate(subsystems) if s.auto and s.dt is None]
    if not auto:
        return
    sets = [set(p.tolist()) for p in particles]
    period, forces, work = {}, {}, {}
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
        forces[k] = _force_function(pot, particles[k], positions, box)(
            np.ascontiguousarray(positions[particles[k]], dtype=np.float64))
        work[k] = evaluation_work(pot, particles[k], positions, box)

    def shared_scales(k, f):
        """(a_k, a_f, the shared particles)."""
        common, in_k, in_f = np.intersect1d(particles[k], particles[f], return_indices=True)
        inv = inv_masses[common]
        return force_scale(forces[k][in_k], inv), force_scale(forces[f][in_f], inv), common

    for k in sorted(auto, key=lambda j: period[j]):  # the faster ones' steps first
        s = subsystems[k]
        t_own = period[k]
        per = s.steps_per_period or STEPS_PER_PERIOD
        own = t_own / per
        h = own
        note = f"own mode T = {t_own / units.fs:.3g} fs: T/{per:g}"
        faster = sorted((period[j], j) for j in period
                        if j != k and period[j] < t_own and sets[j] & sets[k])
        if faster:
            f = faster[0][1]
            a_k, a_f, common = shared_scales(k, f)
            h_f = subsystems[f].dt
            inv = inv_masses[common]
            mass = 1.0 / inv[inv > 0]
            root_m = math.sqrt(mass.mean()) if len(mass) else 0.0
            felt = [a > REST_DISPLACEMENT * (2.0 * math.pi / period[j]) ** 2 * root_m
                    for a, j in ((a_k, k), (a_f, f))]
            thermal = ""
            if felt[0] and not felt[1] and velocities is not None and len(mass):
                v2 = np.sum(np.asarray(velocities)[common][inv > 0] ** 2, axis=1)
                kt = float(np.mean(mass * v2)) / 3.0
                if kt > 0.0:  # the fast mode at rest, the atoms not: a thermal mode's forces
                    a_f = 2.0 * math.pi / period[f] * math.sqrt(kt)
                    felt[1] = True
                    thermal = f" (omega sqrt(kT) at kT = {kt:.3g} eV from the velocities)"
            if h_f is not None and all(felt):
                factor = max(1.0, ((work[k] / work[f]) * (a_f / a_k) ** 2) ** BALANCE_POWER)
                h = min(h_f * factor, OWN_MODE_SLACK * own)
                note = (f"{factor:.3g} x the step of {names[f]!r} ({h_f / units.fs:.4g} fs), "
                        f"the fastest it touches, by force balance: rms |F|/sqrt(m) "
                        f"{a_k:.3g} against {a_f:.3g}{thermal}, work "
                        f"{work[k] / work[f]:.3g}x"
                        + (f"; capped at {OWN_MODE_SLACK:g} x own mode" if h < h_f * factor
                           else "") + f"; {note}")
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
