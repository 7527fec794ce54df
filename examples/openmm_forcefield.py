"""An OpenMM force field as avimd subsystems: OpenMM's water box (tip3p.pdb, 2,685 atoms) with
amber14's TIP3P-FB, PME, rigid water, the reciprocal part on twice the direct part's step.

    python examples/openmm_forcefield.py [--fs 40] [--pdb my.pdb --forcefield amber14-all.xml
                                          amber14/tip3pfb.xml]

Prints the subsystems and their steps, the energies at the start against OpenMM's own (the
Reference platform, double precision), then runs and prints the conservation. CHARMM's water
(its Lennard-Jones by type pair as a CustomNonbondedForce, a subsystem of its own):
``--forcefield charmm36.xml charmm36/water.xml``.
"""

import argparse
import os

import numpy as np
import openmm
from ase import units
from openmm import app
from openmm import unit as u

from avimd import Simulation, Subsystem
from avimd.forcefield import KJ_PER_MOL, from_openmm_files

parser = argparse.ArgumentParser()
parser.add_argument("--pdb", default=os.path.join(os.path.dirname(openmm.__file__), "app",
                                                   "data", "tip3p.pdb"))
parser.add_argument("--forcefield", nargs="+", default=["amber14/tip3pfb.xml"])
parser.add_argument("--fs", type=float, default=40.0, help="simulated time [fs]")
args = parser.parse_args()

cutoff_nm = 0.8 if os.path.basename(args.pdb) == "tip3p.pdb" else 0.9  # its box is 1.86 nm
atoms, parts = from_openmm_files(args.pdb, args.forcefield, 2 * units.fs, nonbonded="PME",
                                 cutoff_nm=cutoff_nm, constraints="HBonds", rigid_water=True)
# the plan: the reciprocal part on 4 fs, bonds (H bonds constrained) on 1 fs, the rest on 2
step = {"NonbondedForce.reciprocal": 4 * units.fs, "HarmonicBondForce": 1 * units.fs}
subsystems = [Subsystem(s.potential, step.get(s.name, 2 * units.fs), name=s.name)
              for s in parts]
for note in atoms.info["openmm_notes"]:
    print("note:", note)
for s in subsystems:
    print(f"{s.name:28s} {s.dt / units.fs:4g} fs  {type(s.potential).__name__}")

# OpenMM's energy of the same system, for comparison
pdb = app.PDBFile(args.pdb)
system = app.ForceField(*args.forcefield).createSystem(
    pdb.topology, nonbondedMethod=app.PME,
    nonbondedCutoff=cutoff_nm * u.nanometer,
    constraints=app.HBonds, rigidWater=True)
rng = np.random.default_rng(0)
m = atoms.get_masses()
# (not through ASE's FixBondLengths, whose Python projection takes half a minute here)
atoms.set_momenta(rng.normal(size=(len(atoms), 3)) * np.sqrt(units.kB * 300 * m)[:, None],
                  apply_constraint=False)
sim = Simulation(atoms, subsystems)  # puts positions and velocities on the constraints
ctx = openmm.Context(system, openmm.VerletIntegrator(1e-3),
                     openmm.Platform.getPlatformByName("Reference"))
ctx.setPositions(sim.get_positions() / 10)  # the same positions, in nm
e_openmm = ctx.getState(getEnergy=True).getPotentialEnergy().value_in_unit(
    u.kilojoule_per_mole) * KJ_PER_MOL
print(f"potential energy: avimd {sim.potential_energy():.9f} eV, OpenMM Reference "
      f"{e_openmm:.9f} eV (relative difference "
      f"{abs(sim.potential_energy() - e_openmm) / abs(e_openmm):.1e})")
p0, e0 = sim.linear_momentum(), sim.potential_energy() + sim.kinetic_energy()
sim.run(args.fs * units.fs)
e1 = sim.potential_energy() + sim.kinetic_energy()
print(f"after {args.fs:g} fs: T = {sim.temperature():.1f} K (dof {sim.degrees_of_freedom}), "
      f"total energy change {e1 - e0:+.4f} eV, force evaluations {sim.force_evaluations}")
print(f"|P - P0| = {np.linalg.norm(sim.linear_momentum() - p0):.2e} amu Å / ASE time "
      "(PME's grid breaks translation invariance at its interpolation error)")
