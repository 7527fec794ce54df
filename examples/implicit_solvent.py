"""A protein in implicit solvent: the villin headpiece of OpenMM's test.pdb (its water and ions
removed, 582 atoms) with amber14 and GBn2 (``implicit/gbn2.xml``, AMBER's igb=8), H bonds
constrained, no cutoff, the generalized Born part on a step of its own that the 1-fs steps of
the bonded and Coulomb/LJ parts do not divide (an AVI plan).

    python examples/implicit_solvent.py [--fs 200] [--gb-fs 2.667] [--xml implicit/obc2.xml]

Prints the subsystems and their steps, the start energies against OpenMM's own (the Reference
platform, double precision), the Born radii, then runs and prints the energy's spread and the
momenta's change (no cutoff and no box: both conserved to round-off).
"""

import argparse
import os

import numpy as np
import openmm
from ase import units
from openmm import app
from openmm import unit as u

from avimd import Simulation, Subsystem
from avimd.forcefield import KJ_PER_MOL, from_openmm

parser = argparse.ArgumentParser()
parser.add_argument("--fs", type=float, default=200.0, help="simulated time [fs]")
parser.add_argument("--gb-fs", type=float, default=24 / 9, help="the GB part's step [fs]")
parser.add_argument("--xml", default="implicit/gbn2.xml", help="OpenMM's implicit-solvent file")
args = parser.parse_args()

pdb = app.PDBFile(os.path.join(os.path.dirname(openmm.__file__), "app", "data", "test.pdb"))
modeller = app.Modeller(pdb.topology, pdb.positions)
modeller.delete([r for r in modeller.topology.residues() if r.name.upper() in ("HOH", "CL",
                                                                               "NA")])
system = app.ForceField("amber14-all.xml", args.xml).createSystem(
    modeller.topology, nonbondedMethod=app.NoCutoff, constraints=app.HBonds)
steps = {"CustomGBForce": args.gb_fs * units.fs}
atoms, parts = from_openmm(system, modeller.positions, 1.0 * units.fs, topology=modeller.topology)
subsystems = [Subsystem(s.potential, steps.get(s.name, 1.0 * units.fs), name=s.name)
              for s in parts]
for s in subsystems:
    print(f"{s.name:28s} {type(s.potential).__name__:16s} dt = {s.dt / units.fs:.4g} fs")

sim = Simulation(atoms, subsystems)  # (the positions put on the constraints' bond lengths)
ctx = openmm.Context(system, openmm.VerletIntegrator(1e-3),
                     openmm.Platform.getPlatformByName("Reference"))
ctx.setPositions(sim.get_positions() / 10.0)  # the same positions, in nm
e_openmm = ctx.getState(getEnergy=True).getPotentialEnergy().value_in_unit(
    u.kilojoule_per_mole) * KJ_PER_MOL
e_avimd = sim.potential_energy()
print(f"potential energy at the start: avimd {e_avimd:.10f} eV, OpenMM Reference "
      f"{e_openmm:.10f} eV, relative difference {abs(e_avimd - e_openmm) / abs(e_openmm):.1e}")
gb = next(s.potential for s in subsystems if s.name == "CustomGBForce")
born = gb.born_radii(sim.get_positions())
print(f"Born radii: {born.min():.2f}-{born.max():.2f} Å (median {np.median(born):.2f})")

rng = np.random.default_rng(1)
m = sim.masses
v = rng.normal(size=(len(m), 3)) * np.sqrt(units.kB * 300.0 / m)[:, None]
sim.set_velocities(v - (m[:, None] * v).sum(axis=0) / m.sum())  # (projected onto the
x0 = sim.get_positions()                                         # constraints)


def momenta():
    x, vel = sim.get_positions(), sim.get_velocities()
    return (m[:, None] * vel).sum(axis=0), (m[:, None] * np.cross(x, vel)).sum(axis=0)


p0, l0 = momenta()
energies = []
sync = 24.0  # fs: a sync point of every step (1 and 24/9)
for _ in range(max(1, int(round(args.fs / sync)))):
    sim.run(sync * units.fs)
    energies.append(sim.total_energy())
p1, l1 = momenta()
print(f"{sim.time / units.fs:.0f} fs, force evaluations {sim.force_evaluations}")
print(f"total energy: std {np.std(energies):.3e} eV over {len(energies)} sync points, "
      f"T = {sim.temperature():.0f} K, moved up to {np.abs(sim.get_positions() - x0).max():.2f} Å")
print(f"|dP| = {np.abs(p1 - p0).max():.1e}, |dL| = {np.abs(l1 - l0).max():.1e} (amu Å and "
      "amu Å² per ASE time unit)")
