"""Flexible SPC/Fw water with bonds, angles and non-bonded (LJ + DSF Coulomb) on three steps.

    python examples/flexible_water.py [--molecules 216] [--ps 1]
"""

import argparse

import numpy as np
from ase import units

from ase.optimize import FIRE

from avimd import Simulation
from avimd.build import water_box, water_subsystems
from avimd.calculator import PotentialCalculator
from avimd.system import maxwell_boltzmann

parser = argparse.ArgumentParser()
parser.add_argument("--molecules", type=int, default=216)
parser.add_argument("--ps", type=float, default=1.0)
parser.add_argument("--cutoff", type=float, default=9.0)
args = parser.parse_args()

atoms = water_box(args.molecules, density=1.0, seed=0)
cutoff = min(args.cutoff, 0.5 * atoms.cell.lengths().min())
steps = {"bonds": 0.25 * units.fs, "angles": 0.5 * units.fs, "nonbonded": 1.5 * units.fs}

# relax the lattice start with ASE's FIRE on the same potentials (as an ASE calculator),
# so the run does not begin by releasing the lattice's excess energy as heat
atoms.calc = PotentialCalculator(water_subsystems(atoms, steps, cutoff=cutoff))
FIRE(atoms, logfile=None).run(fmax=0.1, steps=300)
rng = np.random.default_rng(1)
# 600 K from the relaxed minimum: equipartition brings it to about 300 K
atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), 600.0, rng, zero_momentum=True))

# O-H stretches (period ~9 fs) on 0.25 fs, bends on 0.5 fs, intermolecular forces on 1.5 fs:
# steps 1 : 2 : 6, meeting every 1.5 fs; the non-bonded step stays under a third of the
# stretch period (the nonlinear resonance limit of impulse MTS).
sim = Simulation(atoms, water_subsystems(atoms, steps, cutoff=cutoff))
p0, e0 = sim.linear_momentum(), sim.total_energy()
energies = []
for _ in range(int(round(args.ps * 1000 / 15))):
    sim.run(15 * units.fs)  # a multiple of every step: energies are velocity Verlet's
    energies.append(sim.total_energy())
e = np.array(energies)
n_mol = len(atoms) // 3
print(f"{n_mol} molecules, box {atoms.cell.lengths()[0]:.2f} Å, cutoff {cutoff:.2f} Å")
print(f"force evaluations: {sim.force_evaluations}")
print(f"temperature {sim.get_atoms().get_temperature():.0f} K")
print(f"|P - P0| = {np.abs(sim.linear_momentum() - p0).max():.2e} amu Å / ASE time")
print(f"energy per molecule: std {e.std() / n_mol:.2e} eV, drift {(e[-1] - e0) / n_mol:+.2e} eV")
