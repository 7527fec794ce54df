"""Prepare an equilibrated flexible-water start for ``avimd compare`` (water_compare.toml).

The builder places molecules on a lattice. Comparing integrators from there measures how they
release the lattice's excess energy, not how they hold a liquid's, so this script:

1. relaxes the box with ASE's FIRE on the same potentials (through PotentialCalculator);
2. draws Maxwell-Boltzmann velocities at twice the target temperature (equipartition with the
   potential energy roughly halves it) and runs NVE with avimd;
3. rescales the velocities to the target temperature and runs NVE again;
4. writes the state (positions, momenta, charges, bonds and angles in ``info``) as an ASE .traj.

    python examples/prepare_water.py [--molecules 512] [--ps 1.0] [--out water_512.traj]

The output goes to the current folder unless --out says otherwise (the shipped
examples/water_512.traj was written with --out examples/water_512.traj); an existing file is
not replaced without --overwrite.
"""

import argparse
import os
import sys

import ase.io
import numpy as np
from ase import units
from ase.optimize import FIRE

from avimd import Simulation
from avimd.build import water_box, water_subsystems
from avimd.calculator import PotentialCalculator
from avimd.system import maxwell_boltzmann


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--molecules", type=int, default=512)
    parser.add_argument("--ps", type=float, default=1.0, help="NVE equilibration, in total")
    parser.add_argument("--temperature", type=float, default=300.0)
    parser.add_argument("--cutoff", type=float, default=9.0)
    parser.add_argument("--out", default=None,
                        help="output .traj (default: water_<molecules>.traj here)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)

    atoms = water_box(args.molecules, density=1.0, seed=0)
    cutoff = min(args.cutoff, 0.5 * atoms.cell.lengths().min())
    steps = {"bonds": 0.2 * units.fs, "angles": 0.2 * units.fs, "nonbonded": 0.4 * units.fs}
    atoms.calc = PotentialCalculator(water_subsystems(atoms, steps, cutoff=cutoff))
    FIRE(atoms, logfile=None).run(fmax=0.1, steps=300)
    atoms.calc = None
    rng = np.random.default_rng(1)
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), 2 * args.temperature, rng,
                                        zero_momentum=True))
    half = 0.5 * args.ps * 1000 * units.fs
    for stage in range(2):
        sim = Simulation(atoms, water_subsystems(atoms, steps, cutoff=cutoff))
        sim.run(half)
        atoms.set_positions(sim.get_positions())  # atoms keeps its charges, bonds and angles
        atoms.set_velocities(sim.get_velocities())
        temperature = atoms.get_temperature()
        print(f"stage {stage + 1}: {temperature:.0f} K after {half / units.fs / 1000:.2f} ps")
        if stage == 0:
            atoms.set_velocities(atoms.get_velocities() * np.sqrt(args.temperature / temperature))
    out = args.out or f"water_{args.molecules}.traj"
    if os.path.exists(out) and not args.overwrite:
        sys.exit(f"prepare_water.py: {out} exists; pass --overwrite to replace it")
    args.out = out
    ase.io.write(args.out, atoms)
    print(f"wrote {args.out}: {len(atoms) // 3} molecules at {atoms.get_temperature():.0f} K")


if __name__ == "__main__":
    main()
