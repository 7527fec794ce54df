"""Forcing kernels: events that update velocities (friction, thermostats) instead of kicking.

A forcing kernel is a Numba function compiled for :data:`FORCING_SIGNATURE`::

    work = kernel(x, v, inv_m, box, idx, params, iwork, fwork, t, h, tick, key)

=========  ====================  ==========================================================
argument   type                  meaning
=========  ====================  ==========================================================
x          float64[:, ::1]       (n, 3) positions [Å] of the subsystem's particles at ``t``
                                 (drifted there by the loop; read only)
v          float64[:, ::1]       (n, 3) their velocities [Å / ASE time], updated in place
inv_m      float64[::1]          (n,) inverse masses [1/amu]; 0 for a frozen atom, whose
                                 velocity must stay 0
box        float64[::1]          (3,) periodic lengths [Å], 0.0 on an open axis
idx        int64[:, ::1]         terms in local indices, or (0, 0)
params     float64[:, ::1]       parameter rows
iwork      int64[::1]            integer workspace (``iwork[0]`` the status word, as for a
                                 potential kernel: STATUS_OVERFLOW asks for a larger one)
fwork      float64[::1]          float workspace (kept across events and in checkpoints)
t          float64               the event's time [ASE time]
h          float64               the subsystem's step [ASE time]
tick       int64                 the event's count, 0 for the first: with ``key`` it selects
                                 the random numbers (:mod:`potentials.noise`)
key        int64                 the subsystem's random key (its seed and place)
=========  ====================  ==========================================================

It returns the work done on the particles, the change of their kinetic energy [eV] (a
thermostat's heat with the opposite sign). The loop gathers ``v`` and ``inv_m``, calls the
kernel, checks that the new velocities are finite and writes them back.

The built-in forcings (each is a subsystem: :class:`avimd.Damping`, :class:`avimd.Langevin`,
:class:`avimd.PairwiseLangevin` put them on a step and a phase):

* :class:`LinearDamping`: the discrete Lagrange-d'Alembert force of linear friction;
* :class:`OrnsteinUhlenbeck`: the exact Ornstein-Uhlenbeck velocity update (the "O" of BAOAB);
* :class:`PairwiseOrnsteinUhlenbeck`: the exact Ornstein-Uhlenbeck update of each close pair's
  relative velocity along its separation (a DPD-type thermostat that conserves momentum);
* :class:`StochasticRescaling`: Bussi, Donadio and Parrinello's canonical velocity rescaling
  (GROMACS's v-rescale, ASE's ``Bussi``, LAMMPS's ``temp/csvr``);
* :class:`NoseHooverChain`: the deterministic Nose-Hoover chain's flow over the step (ASE's
  ``NoseHooverChainNVT`` operator, LAMMPS's ``fix nvt``).
"""

import math

import numpy as np
from numba import njit, types

from . import neighbors
from .base import Potential, number
from .errors import InputError
from .kernel import add_force
from .noise import normal1, normal3, normal_pair, stream, uniform
from .pair_loop import visit_pairs

#: ase.units.kB [eV/K] (ASE's CODATA 2014 value; written out so that this layer needs no ase).
KB_EV_PER_K = 8.617330337217213e-05

FORCING_SIGNATURE = types.float64(
    types.float64[:, ::1],  # x
    types.float64[:, ::1],  # v
    types.float64[::1],  # inv_m
    types.float64[::1],  # box
    types.int64[:, ::1],  # idx
    types.float64[:, ::1],  # params
    types.int64[::1],  # iwork
    types.float64[::1],  # fwork
    types.float64,  # t
    types.float64,  # h
    types.int64,  # tick
    types.int64,  # key
)
FORCING_TYPE = types.FunctionType(FORCING_SIGNATURE)


@njit(cache=True)
def null_forcing(x, v, inv_m, box, idx, params, iwork, fwork, t, h, tick, key):
    """Changes nothing. Fills the loop's forcing table when no subsystem has a forcing."""
    return 0.0


@njit(cache=True, error_model="numpy")
def damping_kernel(x, v, inv_m, box, idx, params, iwork, fwork, t, h, tick, key):
    """v_a -= friction (q_a - q_a^prev) at each event but the first; stores q in fwork.

    ``iwork[1]`` is 1 once a previous position is stored (cleared by a restart of the state)."""
    friction = params[0, 0]
    n = x.shape[0]
    work = 0.0
    if iwork[1] != 0:
        for i in range(n):
            if inv_m[i] == 0.0:
                continue
            v2 = 0.0
            w2 = 0.0
            for d in range(3):
                old = v[i, d]
                new = old - friction * (x[i, d] - fwork[3 * i + d])
                v[i, d] = new
                v2 += old * old
                w2 += new * new
            work += 0.5 * (w2 - v2) / inv_m[i]
    for i in range(n):
        for d in range(3):
            fwork[3 * i + d] = x[i, d]
    iwork[1] = 1
    return work


@njit(cache=True, error_model="numpy")
def ornstein_uhlenbeck_kernel(x, v, inv_m, box, idx, params, iwork, fwork, t, h, tick, key):
    """v <- a v + sqrt((1 - a^2) kT / m) xi, a = exp(-friction h); params row [friction, kT];
    fwork[0] is set to 2 KE [eV] of the particles after the update (sum m v^2)."""
    friction, kt = params[0, 0], params[0, 1]
    a = math.exp(-friction * h)
    s = math.sqrt(-math.expm1(-2.0 * friction * h) * kt)  # sqrt((1 - a^2) kT), accurate
    work = 0.0
    two_ke = 0.0
    for i in range(x.shape[0]):
        im = inv_m[i]
        if im == 0.0:
            continue
        sig = s * math.sqrt(im)
        z0, z1, z2 = normal3(key, tick, i)
        v0, v1, v2 = v[i, 0], v[i, 1], v[i, 2]
        n0, n1, n2 = a * v0 + sig * z0, a * v1 + sig * z1, a * v2 + sig * z2
        v[i, 0], v[i, 1], v[i, 2] = n0, n1, n2
        work += 0.5 * ((n0 * n0 + n1 * n1 + n2 * n2) - (v0 * v0 + v1 * v1 + v2 * v2)) / im
        two_ke += (n0 * n0 + n1 * n1 + n2 * n2) / im
    fwork[0] = two_ke
    return work


@njit(cache=True, inline="always")
def _pair_ou(ctx, i, j, dx, dy, dz, r2):
    """The OU update of one pair (:func:`pairwise_ou_kernel`); returns its work."""
    v, inv_m, rc2, rc, friction, kt, h, key, tick, n = ctx
    mu_inv = inv_m[i] + inv_m[j]
    if r2 >= rc2 or r2 == 0.0 or mu_inv == 0.0:
        return 0.0
    dist = math.sqrt(r2)
    ex, ey, ez = dx / dist, dy / dist, dz / dist
    w = 1.0 - dist / rc
    rate = friction * w * w * h
    a = math.exp(-rate)
    s = math.sqrt(-math.expm1(-2.0 * rate) * kt * mu_inv)
    u = ex * (v[i, 0] - v[j, 0]) + ey * (v[i, 1] - v[j, 1]) + ez * (v[i, 2] - v[j, 2])
    lo, hi = (i, j) if i < j else (j, i)
    du = (a - 1.0) * u + s * normal1(key, tick, lo * n + hi)
    dp = du / mu_inv  # the impulse on i along e [amu Å / ASE time]; -dp on j
    ci, cj = dp * inv_m[i], -dp * inv_m[j]
    add_force(v, i, ci * ex, ci * ey, ci * ez)  # the impulses' velocity changes
    add_force(v, j, cj * ex, cj * ey, cj * ez)
    return dp * u + 0.5 * dp * dp * mu_inv


@njit(cache=True, error_model="numpy")
def pairwise_ou_kernel(x, v, inv_m, box, idx, params, iwork, fwork, t, h, tick, key):
    """For each pair closer than the cutoff, in list order: the exact OU update of its relative
    velocity u = e . (v_i - v_j) along e = (x_i - x_j) / r with rate friction w(r)^2,
    w = 1 - r / cutoff, and the equal and opposite impulses that make it.
    params row [cutoff, skin, friction, kT]."""
    p = params[0]
    rc, skin, friction, kt = p[0], p[1], p[2], p[3]
    n = x.shape[0]
    if not neighbors.ensure(x, box, rc, skin, iwork, fwork, box.shape[0] == 6):
        return 0.0
    _, _, off0, order0, nb0 = neighbors.layout(iwork, n)
    ctx = (v, inv_m, rc * rc, rc, friction, kt, h, key, tick, n)
    return visit_pairs(_pair_ou, ctx, x, box, iwork, off0, order0, nb0, n)


class Forcing(Potential):
    """Base of the velocity-update subsystems' potentials: ``kernel`` follows
    :data:`FORCING_SIGNATURE`; they have no energy and exert no conservative force.

    What a forcing leaves exactly conserved is said, for ``avimd check``, by the flags every
    potential has: ``translation_invariant`` (linear momentum) and ``rotation_invariant``
    (angular momentum in an open system); both False by default.

    Attributes
    ----------
    seed : int
        The random seed (0 for deterministic forcings).
    label : str
        The kind's name in reports and default subsystem names ("Langevin").
    """

    action = "velocity"
    translation_invariant = False
    rotation_invariant = False
    virial_kind = None
    no_virial_reason = "a forcing (a velocity update) has no energy"
    not_a_calculator = ("a forcing (a velocity update) has no energy or forces; run it as a "
                        "subsystem beside the forces (AVI(atoms, dt, subsystems=[...]) with "
                        "the atoms' calculator)")
    seed = 0
    label = "forcing"

    def evaluate(self, positions, box, particles=None):
        raise InputError(f"{type(self).__name__} is a forcing (a velocity update): it has no "
                         "energy or forces to evaluate")

    def restarted(self, iwork, fwork):
        """The workspaces after the state was replaced (``Simulation.set_state``)."""
        return iwork, fwork


def _seed(value, owner):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{owner}: seed must be a non-negative integer, got {value!r}")
    if not 0 <= int(value) < 2 ** 63:
        raise InputError(f"{owner}: seed = {value} must be in [0, 2**63)")
    return int(value)


class LinearDamping(Forcing):
    """Linear friction as the discrete Lagrange-d'Alembert force of the lecture (slides 33-34).

    On each interval [t_k, t_{k+1}] of the subsystem's events (step h) the discrete forces are
    ``f+(q_k, q_{k+1}) = -lambda (q_{k+1} - q_k) / (t_{k+1} - t_k)`` and ``f- = 0``, with
    ``lambda = friction m h``. The forced discrete Euler-Lagrange equations

        D2 L_d(q_{k-1}, q_k) + D1 L_d(q_k, q_{k+1}) + f+(q_{k-1}, q_k) + f-(q_k, q_{k+1}) = 0

    read, in the AVI's momentum form, as the jump of each particle's momentum at event k of
    this subsystem (whose own Lagrangian has no potential):

        m (v_k+ - v_k-) = f+(q_{k-1}, q_k) = -friction m (q_k - q_{k-1}),

    that is ``v <- v - friction (q_k - q_{k-1})``, explicit in the positions at this and the
    previous event. The first event has no previous interval: it only stores q_0. A free
    particle's speed then decays as (1 - friction h)^k, the continuous rate ``friction`` to
    first order in h.

    Parameters
    ----------
    friction : float
        Damping rate [1/ASE time], as ASE's ``Langevin(friction=...)``; ``friction * h`` must
        be below 1.
    """

    label = "Damping"

    def __init__(self, friction):
        self.friction = number(friction, "friction", "Damping", minimum=0.0,
                               unit="1/ASE time")

    def arrays(self, particles, positions, box):
        n = len(particles)
        return np.zeros((0, 0), np.int64), np.array([[self.friction]]), \
            np.zeros(2, np.int64), np.zeros(3 * n)

    def validate(self, particles, n_atoms, box, where):
        pass

    def check_step(self, h, where):
        if self.friction * h >= 1.0:
            raise InputError(f"{where}: friction * dt = {self.friction * h:g} must be < 1 "
                             "(the explicit friction update overshoots)")

    def restarted(self, iwork, fwork):
        iwork = iwork.copy()
        iwork[1] = 0  # the stored positions belong to the old state
        return iwork, fwork

    def parameters(self):
        return {"friction": self.friction}


#: fwork[0] of an Ornstein-Uhlenbeck subsystem before its first update (a kinetic energy is
#: never negative, and the value stays finite for the checkpoint check)
NO_UPDATE = -1.0


class OrnsteinUhlenbeck(Forcing):
    """The exact Ornstein-Uhlenbeck velocity update at temperature T, the "O" step of BAOAB:
    ``v <- a v + sqrt((1 - a^2) k_B T / m) xi``, ``a = exp(-friction h)``, xi standard normal
    from a counter-based generator (:mod:`potentials.noise`).

    Parameters
    ----------
    temperature_K : float
        Target temperature [K].
    friction : float
        Friction [1/ASE time] (as ASE's ``Langevin``; e.g. ``0.01 / ase.units.fs``).
    seed : int
        Random seed.
    """

    label = "Langevin"

    def __init__(self, temperature_K, friction, seed=0):
        self.temperature_K = number(temperature_K, "temperature_K", "Langevin", minimum=0.0,
                                    unit="K")
        self.friction = number(friction, "friction", "Langevin", minimum=0.0,
                               unit="1/ASE time")
        self.seed = _seed(seed, "Langevin")

    def arrays(self, particles, positions, box):
        # fwork[0]: 2 KE after the last update (NO_UPDATE before the first)
        return np.zeros((0, 0), np.int64), \
            np.array([[self.friction, KB_EV_PER_K * self.temperature_K]]), \
            np.zeros(1, np.int64), np.full(1, NO_UPDATE)

    def restarted(self, iwork, fwork):
        fwork = fwork.copy()
        fwork[0] = NO_UPDATE  # the velocities it left were replaced
        return iwork, fwork

    @staticmethod
    def kinetic_energy_after_update(fwork):
        """Kinetic energy [eV] of the particles right after the last update (from the
        subsystem's float workspace), or None before the first update or after a restart."""
        return None if fwork[0] == NO_UPDATE else 0.5 * float(fwork[0])

    def parameters(self):
        return {"temperature_K": self.temperature_K, "friction": self.friction,
                "seed": self.seed}


class PairwiseOrnsteinUhlenbeck(neighbors.ListWorkspace, Forcing):
    """A DPD-type pairwise thermostat: for each pair closer than ``cutoff``, in neighbour-list
    order, the exact Ornstein-Uhlenbeck update of its relative velocity along its separation,
    ``u <- a u + sqrt((1 - a^2) k_B T / mu) xi`` with ``a = exp(-friction w(r)^2 h)``,
    ``w = 1 - r / cutoff`` and mu the pair's reduced mass (a sequential, Shardlow-type
    splitting), applied as equal and opposite impulses along the separation. Linear momentum
    is conserved exactly, and, the impulses being central, angular momentum in an open system;
    the Maxwell distribution of velocities is left invariant by every pair update.

    Parameters
    ----------
    temperature_K : float
        Target temperature [K].
    friction : float
        Relaxation rate [1/ASE time] of a pair's relative velocity at zero separation.
    cutoff : float
        Pair range [Å].
    skin : float, optional
        Verlet-list skin [Å] (default 0.1 cutoff).
    seed : int
        Random seed.
    """

    label = "PairwiseLangevin"
    translation_invariant = True
    rotation_invariant = True

    def __init__(self, temperature_K, friction, cutoff, skin=None, seed=0):
        owner = "PairwiseLangevin"
        self.temperature_K = number(temperature_K, "temperature_K", owner, minimum=0.0,
                                    unit="K")
        self.friction = number(friction, "friction", owner, minimum=0.0, unit="1/ASE time")
        self.cutoff = number(cutoff, "cutoff", owner, positive=True, unit="Å")
        self.skin = number(0.1 * self.cutoff if skin is None else skin, "skin", owner,
                           minimum=0.0, unit="Å")
        self.seed = _seed(seed, owner)

    def validate(self, particles, n_atoms, box, where):
        per = box[:3] > 0
        if per.any() and (self.cutoff + self.skin) * 2 > box[:3][per].min():
            raise InputError(f"{where}: cutoff + skin = {self.cutoff + self.skin:g} Å exceeds "
                             f"half the smallest periodic length {box[:3][per].min():g} Å")

    def arrays(self, particles, positions, box):
        iwork, fwork = neighbors.allocate(positions[particles], box, self.cutoff + self.skin)
        row = [self.cutoff, self.skin, self.friction, KB_EV_PER_K * self.temperature_K]
        return np.zeros((0, 0), np.int64), np.array([row]), iwork, fwork

    def parameters(self):
        return {"temperature_K": self.temperature_K, "friction": self.friction,
                "cutoff": self.cutoff, "skin": self.skin, "seed": self.seed}


@njit(cache=True, inline="always")
def _two_kinetic(v, inv_m):
    """sum m v^2 [eV] over the particles that move (inverse mass not 0)."""
    two_ke = 0.0
    for i in range(v.shape[0]):
        im = inv_m[i]
        if im != 0.0:
            two_ke += (v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]) / im
    return two_ke


@njit(cache=True, inline="always")
def _scale(v, inv_m, factor):
    """Every moving particle's velocity times ``factor`` (a global thermostat's update)."""
    for i in range(v.shape[0]):
        if inv_m[i] != 0.0:
            for d in range(3):
                v[i, d] *= factor


@njit(cache=True, inline="always")
def _gamma(shape, root, n):
    """A Gamma(shape, 1) deviate, shape >= 1, from a noise stream by Marsaglia and Tsang's
    squeeze method (ACM TOMS 26, 363, 2000); returns ``(deviate, next n)``."""
    d = shape - 1.0 / 3.0
    c = 1.0 / math.sqrt(9.0 * d)
    while True:
        z, _, n = normal_pair(root, n)
        t = 1.0 + c * z
        if t <= 0.0:
            continue
        t = t * t * t
        u = uniform(root, n)
        n += 1
        if math.log(u) < 0.5 * z * z + d - d * t + d * math.log(t):
            return d * t, n


@njit(cache=True, inline="always")
def _chi2(k, root, n):
    """A chi-squared deviate of k >= 0 degrees of freedom (a sum of k squared standard
    normals, 2 Gamma(k / 2, 1) for k >= 2); returns ``(deviate, next n)``."""
    if k <= 0:
        return 0.0, n
    if k == 1:
        z, _, n = normal_pair(root, n)
        return z * z, n
    g, n = _gamma(0.5 * k, root, n)
    return 2.0 * g, n


@njit(cache=True, error_model="numpy")
def stochastic_rescaling_kernel(x, v, inv_m, box, idx, params, iwork, fwork, t, h, tick, key):
    """Bussi, Donadio and Parrinello's canonical rescaling (J. Chem. Phys. 126, 014101, 2007):
    the kinetic energy K of the particles is drawn anew from the exact solution over h of its
    stochastic equation, K' = K + (1 - c)(K_t (s + r^2) / N_f - K) + 2 r sqrt(c (1 - c) K K_t /
    N_f), c = exp(-h / tau), K_t = N_f kT / 2, r standard normal and s chi-squared of N_f - 1
    degrees of freedom, and every velocity is scaled by sqrt(K' / K). params row [tau, kT,
    N_f]; fwork[0] is set to 2 K' [eV] (sum m v^2 after the update)."""
    tau, kt, n_f = params[0, 0], params[0, 1], params[0, 2]
    two_ke = _two_kinetic(v, inv_m)
    ke = 0.5 * two_ke
    nf = int(n_f)
    if nf <= 0 or not ke > 0.0:  # nothing moves: no direction to scale along
        fwork[0] = two_ke
        return 0.0
    c = math.exp(-h / tau)
    target = 0.5 * n_f * kt
    root = stream(key, tick, 0)
    r, _, n = normal_pair(root, 0)
    s, n = _chi2(nf - 1, root, n)
    new = ke + (1.0 - c) * (target * (s + r * r) / n_f - ke) + \
        2.0 * r * math.sqrt(ke * target / n_f * (1.0 - c) * c)
    _scale(v, inv_m, math.sqrt(new / ke))
    fwork[0] = 2.0 * new
    return new - ke


class StochasticRescaling(Forcing):
    """Bussi, Donadio and Parrinello's canonical velocity rescaling (GROMACS's ``v-rescale``,
    ASE's ``Bussi``, LAMMPS's ``fix temp/csvr``): at each event the kinetic energy of the
    particles is drawn from the exact solution, over the step, of a stochastic equation whose
    stationary law is canonical, and all their velocities are scaled by one factor (a global
    thermostat: the trajectories are disturbed far less than by Langevin's per-atom noise, and
    a total momentum of zero stays zero). Its degrees of freedom N_f are the simulation's
    (constraints and ASE's FixCom counted): :class:`avimd.Simulation` puts them in the
    parameter row, column :attr:`dof_column`.

    Parameters
    ----------
    temperature_K : float
        Target temperature [K].
    tau : float
        Relaxation time of the kinetic energy [ASE time] (e.g. ``100 * ase.units.fs``, ASE's
        ``taut``; GROMACS's ``tau-t`` in ps is ``tau * 1000 * ase.units.fs``).
    seed : int
        Random seed.
    """

    label = "Bussi"
    #: the parameter row's column that :class:`avimd.Simulation` fills with N_f
    dof_column = 2
    #: every velocity scaled by one factor: on all atoms a zero total momentum stays zero
    #: (ASE's FixCom may stay beside it)
    scales_velocities = True

    def __init__(self, temperature_K, tau, seed=0):
        self.temperature_K = number(temperature_K, "temperature_K", "Bussi", minimum=0.0,
                                    unit="K")
        self.tau = number(tau, "tau", "Bussi", positive=True, unit="ASE time")
        self.seed = _seed(seed, "Bussi")

    def arrays(self, particles, positions, box):
        # fwork[0]: 2 KE after the last update (NO_UPDATE before the first); N_f -1 until the
        # simulation counts it
        return np.zeros((0, 0), np.int64), \
            np.array([[self.tau, KB_EV_PER_K * self.temperature_K, -1.0]]), \
            np.zeros(1, np.int64), np.full(1, NO_UPDATE)

    def restarted(self, iwork, fwork):
        fwork = fwork.copy()
        fwork[0] = NO_UPDATE  # the velocities it left were replaced
        return iwork, fwork

    def parameters(self):
        return {"temperature_K": self.temperature_K, "tau": self.tau, "seed": self.seed}


#: Suzuki-Yoshida's fourth-order weights, as ASE's NoseHooverChainThermostat applies them.
_W1 = 1.0 / (2.0 - 2.0 ** (1.0 / 3.0))
_W2 = -(2.0 ** (1.0 / 3.0)) / (2.0 - 2.0 ** (1.0 / 3.0))


@njit(cache=True, inline="always")
def _chain_momentum(p_eta, q0, qj, j, m, two_ke, n_f, kt, d2, d4):
    """One chain momentum's half update (Martyna, Tuckerman and Klein's operator, in ASE's
    order): scaled by the next one's quarter step around its force's half step."""
    if j < m - 1:
        p_eta[j] *= math.exp(-d4 * p_eta[j + 1] / qj)
    if j == 0:
        g = two_ke - n_f * kt
    else:
        g = p_eta[j - 1] * p_eta[j - 1] / (q0 if j == 1 else qj) - kt
    p_eta[j] += d2 * g
    if j < m - 1:
        p_eta[j] *= math.exp(-d4 * p_eta[j + 1] / qj)


@njit(cache=True, error_model="numpy")
def nose_hoover_chain_kernel(x, v, inv_m, box, idx, params, iwork, fwork, t, h, tick, key):
    """The Nose-Hoover chain's flow exp(i L_NHC h) on the particles' velocities (Martyna, Klein
    and Tuckerman 1992; Tuckerman et al. 2006): ``loops`` sub-steps of Suzuki-Yoshida's
    fourth-order weights, each a sweep of the chain momenta down and up around the thermostat
    positions and the velocities' scaling, as ASE's ``NoseHooverChainThermostat.integrate_nhc``.
    params row [tau, kT, N_f] (Q_0 = N_f kT tau^2, Q_j = kT tau^2); idx row [chain, loops];
    fwork: [2 KE after the update, eta_0..eta_{M-1}, p_eta_0..p_eta_{M-1}]."""
    tau, kt, n_f = params[0, 0], params[0, 1], params[0, 2]
    m, loops = idx[0, 0], idx[0, 1]
    q0 = n_f * kt * tau * tau
    qj = kt * tau * tau
    two_ke = _two_kinetic(v, inv_m)
    start = two_ke
    eta = fwork[1:1 + m]
    p_eta = fwork[1 + m:1 + 2 * m]
    scale = 1.0
    for _ in range(loops):
        for c in range(3):
            delta = (_W2 if c == 1 else _W1) * h / loops
            d2, d4 = 0.5 * delta, 0.25 * delta
            for jj in range(m):
                _chain_momentum(p_eta, q0, qj, m - 1 - jj, m, two_ke, n_f, kt, d2, d4)
            for j in range(m):
                eta[j] += delta * p_eta[j] / (q0 if j == 0 else qj)
            f = math.exp(-delta * p_eta[0] / q0)
            scale *= f
            two_ke *= f * f
            for j in range(m):
                _chain_momentum(p_eta, q0, qj, j, m, two_ke, n_f, kt, d2, d4)
    _scale(v, inv_m, scale)
    fwork[0] = two_ke
    return 0.5 * (two_ke - start)


class NoseHooverChain(Forcing):
    """The deterministic Nose-Hoover chain thermostat (Martyna, Klein and Tuckerman 1992): at
    each event the chain's own flow over the step, exp(i L_NHC h), integrated as ASE's
    ``NoseHooverChainNVT`` integrates it (Suzuki-Yoshida's fourth order, ``loops`` sub-steps),
    scales all the particles' velocities by one factor. With a force on the same step and the
    thermostat at phase 1/2 a step is kick, half drift, thermostat, half drift: the
    time-reversible splitting of velocity Verlet with the chain in its middle. Its degrees of
    freedom N_f are the simulation's, as for :class:`StochasticRescaling`.

    Parameters
    ----------
    temperature_K : float
        Target temperature [K].
    tau : float
        The chain's characteristic time [ASE time] (ASE's ``tdamp``, e.g. 100 steps): masses
        Q_0 = N_f k_B T tau^2 and Q_j = k_B T tau^2.
    chain : int
        The chain's length M (ASE's ``tchain``, default 3).
    loops : int
        Sub-steps of the chain's integration per event (ASE's ``tloop``, default 1).
    """

    label = "NoseHoover"
    dof_column = 2
    scales_velocities = True

    def __init__(self, temperature_K, tau, chain=3, loops=1):
        owner = "NoseHoover"
        self.temperature_K = number(temperature_K, "temperature_K", owner, minimum=0.0,
                                    unit="K")
        self.tau = number(tau, "tau", owner, positive=True, unit="ASE time")
        for name, value in (("chain", chain), ("loops", loops)):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
                    or not 1 <= value <= 64:
                raise InputError(f"{owner}: {name} must be a whole number from 1 to 64, got "
                                 f"{value!r}")
        self.chain, self.loops = int(chain), int(loops)

    def validate(self, particles, n_atoms, box, where):
        if self.temperature_K == 0.0:
            raise InputError(f"{where}: NoseHoover at 0 K has chain masses of zero; give a "
                             "temperature above 0 K (or use Damping to cool)")

    def arrays(self, particles, positions, box):
        # fwork: 2 KE after the last update (NO_UPDATE before the first), the chain's
        # positions and momenta (zero: the chain at rest); N_f -1 until the simulation counts
        # it
        fwork = np.zeros(1 + 2 * self.chain)
        fwork[0] = NO_UPDATE
        return np.array([[self.chain, self.loops]], np.int64), \
            np.array([[self.tau, KB_EV_PER_K * self.temperature_K, -1.0]]), \
            np.zeros(1, np.int64), fwork

    def chain_energy(self, fwork, n_f):
        """The chain's own energy [eV], N_f kT eta_0 + kT sum eta_j + sum p_eta^2 / 2 Q (ASE's
        ``get_thermostat_energy``): the total energy plus it is the conserved quantity."""
        kt = KB_EV_PER_K * self.temperature_K
        m = self.chain
        eta, p_eta = np.asarray(fwork[1:1 + m]), np.asarray(fwork[1 + m:1 + 2 * m])
        q = np.full(m, kt * self.tau ** 2)
        q[0] *= n_f
        return float(n_f * kt * eta[0] + kt * eta[1:].sum() + (0.5 * p_eta ** 2 / q).sum())

    def parameters(self):
        return {"temperature_K": self.temperature_K, "tau": self.tau, "chain": self.chain,
                "loops": self.loops}
