"""Forced and stochastic subsystems: friction and thermostats on their own steps.

Each is a :class:`avimd.Subsystem` whose events update velocities (a forcing,
:mod:`potentials.forcing`) instead of kicking with a force; it takes part in the asynchronous
event loop like any other subsystem, with its own step and phase.

With a force on step h and :class:`Langevin` on the same step at phase 1/2, one subsystem pair
is exactly BAOAB (Leimkuhler and Matthews 2013): the force's kick (B), a half drift (A), the
Ornstein-Uhlenbeck update (O), a half drift (A), the next kick (B). On a multiple-time-step plan
the thermostat may take any step of its own: every r-RESPA Langevin splitting, and non-nested
ones besides.
"""

from .subsystems import Subsystem


class Damping(Subsystem):
    """Linear friction, the discrete Lagrange-d'Alembert force of the lecture: at each event of
    this subsystem ``v <- v - friction (q_k - q_{k-1})`` on its particles
    (:class:`potentials.forcing.LinearDamping` derives it).

    Parameters
    ----------
    friction : float
        Damping rate [1/ASE time] (e.g. ``0.01 / ase.units.fs``); ``friction * dt < 1``.
    dt : float
        The subsystem's step [ASE time].
    particles : array_like of int, optional
        The damped particles (default all).
    name : str, optional
    phase : float, optional
        Events at (j + phase) dt (default 0).
    """

    def __init__(self, friction, dt, particles=None, name=None, phase=0.0):
        from potentials.forcing import LinearDamping

        super().__init__(LinearDamping(friction), dt, particles=particles, name=name,
                         phase=phase)


class Langevin(Subsystem):
    """A Langevin thermostat: at each of its events the exact Ornstein-Uhlenbeck update
    ``v <- a v + sqrt((1 - a^2) k_B T / m) xi``, ``a = exp(-friction dt)``, of its particles
    (drifted to the event's time first).

    Parameters
    ----------
    temperature_K : float
        Target temperature [K].
    friction : float
        Friction [1/ASE time], as ASE's ``Langevin`` (e.g. ``0.01 / ase.units.fs``; OpenMM's
        1/ps is ``friction / (1000 * ase.units.fs)``).
    dt : float
        The thermostat's step [ASE time].
    particles : array_like of int, optional
        The thermostatted particles (default all).
    seed : int, optional
        Random seed. The noise is a function of (seed, subsystem, event, particle): runs are
        reproducible, ``run(a); run(b)`` equals ``run(a + b)`` and restarts continue exactly.
    phase : float, optional
        Events at (j + phase) dt; the default 1/2 puts them halfway between the kicks of a
        force on the same step (BAOAB).
    name : str, optional

    Examples
    --------
    >>> from ase import units
    >>> from avimd import Langevin
    >>> bath = Langevin(300.0, 0.01 / units.fs, dt=1.0 * units.fs)
    """

    def __init__(self, temperature_K, friction, dt, particles=None, seed=0, phase=0.5,
                 name=None):
        from potentials.forcing import OrnsteinUhlenbeck

        super().__init__(OrnsteinUhlenbeck(temperature_K, friction, seed=seed), dt,
                         particles=particles, name=name, phase=phase)


class Bussi(Subsystem):
    """Bussi, Donadio and Parrinello's stochastic velocity rescaling (J. Chem. Phys. 126,
    014101, 2007; GROMACS's ``v-rescale``, ASE's ``Bussi``, LAMMPS's ``fix temp/csvr``): at
    each event the kinetic energy of its particles (drifted to the event's time first) is
    drawn anew from the exact solution over ``dt`` of its stochastic equation, relaxing with
    time ``tau`` towards the canonical law, and their velocities are all scaled by one factor
    (:class:`potentials.StochasticRescaling`). Canonical sampling that disturbs the dynamics
    far less than Langevin's per-atom noise; a total momentum of zero stays zero. Its work on
    the atoms (:meth:`avimd.Simulation.forcing_work`) gives the conserved effective energy
    (total energy less that work, GROMACS's "Conserved En.").

    Parameters
    ----------
    temperature_K : float
        Target temperature [K].
    tau : float
        Relaxation time [ASE time] (e.g. ``100 * ase.units.fs``; ASE's ``taut``).
    dt : float
        The thermostat's step [ASE time].
    particles : array_like of int, optional
        The thermostatted particles (default all; the degrees of freedom are then the
        simulation's, constraints and FixCom counted; a part of the atoms may hold no
        constrained atom).
    seed : int, optional
        Random seed (as :class:`Langevin`'s: reproducible, restarts continue exactly).
    phase : float, optional
        Events at (j + phase) dt (default 1/2, between the kicks of a force on the same step).
    name : str, optional

    Examples
    --------
    >>> from ase import units
    >>> from avimd import Bussi
    >>> bath = Bussi(300.0, tau=100 * units.fs, dt=2.0 * units.fs)
    """

    def __init__(self, temperature_K, tau, dt, particles=None, seed=0, phase=0.5, name=None):
        from potentials.forcing import StochasticRescaling

        super().__init__(StochasticRescaling(temperature_K, tau, seed=seed), dt,
                         particles=particles, name=name, phase=phase)


class NoseHoover(Subsystem):
    """A Nose-Hoover chain thermostat (Martyna, Klein and Tuckerman 1992; ASE's
    ``NoseHooverChainNVT``, LAMMPS's ``fix nvt``): deterministic and time reversible; at each
    event the chain's flow over ``dt`` scales the velocities of its particles by one factor
    (:class:`potentials.NoseHooverChain`, integrated as ASE integrates it). At phase 1/2 on
    the step of a force a step is kick, half drift, chain, half drift. Total energy less
    :meth:`avimd.Simulation.forcing_work` (or plus the chain's energy) is conserved to the
    integration error. Degrees of freedom as :class:`Bussi`'s.

    Parameters
    ----------
    temperature_K : float
        Target temperature [K] (above 0).
    tau : float
        The chain's characteristic time [ASE time] (ASE's ``tdamp``; about 100 steps).
    dt : float
        The thermostat's step [ASE time].
    chain : int, optional
        Chain length (default 3, ASE's ``tchain``).
    loops : int, optional
        Sub-steps of the chain's integration per event (default 1, ASE's ``tloop``).
    particles : array_like of int, optional
        The thermostatted particles (default all).
    phase : float, optional
        Events at (j + phase) dt (default 1/2).
    name : str, optional

    Examples
    --------
    >>> from ase import units
    >>> from avimd import NoseHoover
    >>> bath = NoseHoover(300.0, tau=100 * units.fs, dt=1.0 * units.fs)
    """

    def __init__(self, temperature_K, tau, dt, chain=3, loops=1, particles=None, phase=0.5,
                 name=None):
        from potentials.forcing import NoseHooverChain

        super().__init__(NoseHooverChain(temperature_K, tau, chain=chain, loops=loops), dt,
                         particles=particles, name=name, phase=phase)


class PairwiseLangevin(Subsystem):
    """A momentum-conserving (DPD-type) thermostat: at each event, for every pair closer than
    ``cutoff``, the exact Ornstein-Uhlenbeck update of the pair's relative velocity along its
    separation, applied as equal and opposite central impulses
    (:class:`potentials.forcing.PairwiseOrnsteinUhlenbeck`). Linear momentum is conserved to
    round-off, and angular momentum in an open system, while the temperature relaxes to its
    target.

    Parameters
    ----------
    temperature_K : float
        Target temperature [K].
    friction : float
        Relaxation rate [1/ASE time] of a pair's relative velocity at zero separation (it falls
        as (1 - r / cutoff)^2).
    cutoff : float
        Pair range [Å].
    dt : float
        The thermostat's step [ASE time].
    particles : array_like of int, optional
    seed : int, optional
    phase : float, optional
        Default 1/2, as :class:`Langevin`.
    skin : float, optional
        Verlet-list skin [Å] (default 0.1 cutoff).
    name : str, optional
    """

    def __init__(self, temperature_K, friction, cutoff, dt, particles=None, seed=0, phase=0.5,
                 skin=None, name=None):
        from potentials.forcing import PairwiseOrnsteinUhlenbeck

        super().__init__(PairwiseOrnsteinUhlenbeck(temperature_K, friction, cutoff, skin=skin,
                                                   seed=seed), dt, particles=particles,
                         name=name, phase=phase)


__all__ = ["Damping", "Langevin", "PairwiseLangevin"]
