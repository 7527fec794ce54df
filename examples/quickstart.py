"""Bead-spring chains on three incommensurate steps: momenta stay exact, energy stays bounded.

    python examples/quickstart.py [--chains 4] [--ps 10]
"""

import argparse

import numpy as np
from ase import units

from avimd import Simulation, Subsystem
from avimd.build import polymer_cluster
from potentials import HarmonicAngle, HarmonicBond, LennardJones

parser = argparse.ArgumentParser()
parser.add_argument("--chains", type=int, default=4)
parser.add_argument("--ps", type=float, default=10.0)
args = parser.parse_args()

atoms, bonds, angles = polymer_cluster(n_chains=args.chains, n_beads=10)
sim = Simulation(atoms, [
    # bonds are the fastest motion: the shortest step; ratios 1 : sqrt(2) : pi never line up
    Subsystem(HarmonicBond(bonds, k=2.0, r0=3.8), dt=4 * units.fs, name="bonds"),
    Subsystem(HarmonicAngle(angles, k=0.5, theta0=2.8), dt=4 * np.sqrt(2) * units.fs,
              name="angles"),
    Subsystem(LennardJones(epsilon=0.0104, sigma=3.4, cutoff=8.5), dt=4 * np.pi * units.fs,
              name="lj"),
])
p0, l0, e0 = sim.linear_momentum(), sim.angular_momentum(), sim.total_energy()
sim.run(args.ps * 1000 * units.fs)
print(f"events: {sim.force_evaluations}")
print(f"|dP| / |P0| = {np.linalg.norm(sim.linear_momentum() - p0) / np.linalg.norm(p0):.2e}")
print(f"|dL| / |L0| = {np.linalg.norm(sim.angular_momentum() - l0) / np.linalg.norm(l0):.2e}")
print(f"energy change = {sim.total_energy() - e0:+.2e} eV (between sync points: an estimate)")
