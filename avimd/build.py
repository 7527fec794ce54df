"""Builders of ready-to-run systems (no input files needed)."""

import numpy as np
from ase import Atoms, units

from .subsystems import Subsystem

#: Argon-like bead parameters: LJ epsilon [eV], sigma [Å]; bond k [eV/Å²], r0 [Å]; angle k
#: [eV/rad²], theta0 [rad].
BEAD = dict(epsilon=0.0104, sigma=3.40, cutoff=8.5, k_bond=2.0, r0=3.8, k_angle=0.5, theta0=2.8)


def polymer_cluster(n_chains=8, n_beads=12, temperature_K=30.0, seed=0):
    """An open cluster of bead-spring chains (argon-like beads, harmonic bonds and angles).

    Returns ``(atoms, bonds, angles)``: an :class:`ase.Atoms` with Maxwell-Boltzmann velocities
    and the (m, 2) bond and (m, 3) angle index arrays.
    """
    rng = np.random.default_rng(seed)
    b = BEAD
    half = 0.5 * (np.pi - b["theta0"])  # zigzag that starts the chains at their rest angle
    step = np.array([b["r0"] * np.cos(half), b["r0"] * np.sin(half), 0.0])
    side = int(np.ceil(np.sqrt(n_chains)))
    pos, bonds, angles = [], [], []
    for c in range(n_chains):
        origin = np.array([0.0, 4.6 * (c % side), 4.6 * (c // side)])
        first = len(pos)
        for i in range(n_beads):
            pos.append(origin + [step[0] * i, step[1] * (i % 2), 0.0])
            if i > 0:
                bonds.append((first + i - 1, first + i))
            if i > 1:
                angles.append((first + i - 2, first + i - 1, first + i))
    pos = np.array(pos) + rng.normal(scale=0.05, size=(len(pos), 3))
    atoms = Atoms(f"Ar{len(pos)}", positions=pos)
    kt = units.kB * temperature_K
    masses = atoms.get_masses()[:, None]
    atoms.set_momenta(rng.normal(size=pos.shape) * np.sqrt(kt * masses))  # Maxwell-Boltzmann
    return atoms, np.array(bonds), np.array(angles)


def polymer_subsystems(bonds, angles, dt_bonds=4 * units.fs, dt_angles=6 * units.fs,
                       dt_pair=10 * units.fs):
    """Bonds, angles and LJ between all beads as three subsystems on their own steps."""
    from potentials import HarmonicAngle, HarmonicBond, LennardJones

    b = BEAD
    return [Subsystem(HarmonicBond(bonds, b["k_bond"], b["r0"]), dt_bonds, name="bonds"),
            Subsystem(HarmonicAngle(angles, b["k_angle"], b["theta0"]), dt_angles, name="angles"),
            Subsystem(LennardJones(b["epsilon"], b["sigma"], b["cutoff"]), dt_pair, name="lj")]
