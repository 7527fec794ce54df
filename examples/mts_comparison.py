"""Velocity Verlet vs nested (r-RESPA-like) vs non-nested and incommensurate AVI steps on the
same flexible water box: cost (force evaluations, wall time) against energy fluctuation.

    python examples/mts_comparison.py [--molecules 125] [--ps 1]

Energies are sampled every 3 fs, a multiple of every rational step below, where they are the
velocity-Verlet energies of the scheme; for the irrational steps there is no such time, and the
sampled energy is the smeared-impulse estimate (see avimd.Simulation).
"""

import argparse
import time

import numpy as np
from ase import units
from ase.optimize import FIRE

from avimd import Simulation
from avimd.build import water_box, water_subsystems
from avimd.calculator import PotentialCalculator
from avimd.system import maxwell_boltzmann

PLANS = {  # steps in fs for bonds, angles, non-bonded
    "VV 0.25": (0.25, 0.25, 0.25),
    "VV 0.5": (0.5, 0.5, 0.5),
    "RESPA 0.25/0.5/1": (0.25, 0.5, 1.0),
    "RESPA 0.25/0.25/1.5": (0.25, 0.25, 1.5),
    "AVI 0.25/0.375/1.5 (2:3)": (0.25, 0.375, 1.5),
    "AVI 0.25/0.25*sqrt2/0.25*2pi": (0.25, 0.25 * np.sqrt(2), 0.5 * np.pi),
}

parser = argparse.ArgumentParser()
parser.add_argument("--molecules", type=int, default=125)
parser.add_argument("--ps", type=float, default=1.0)
parser.add_argument("--cutoff", type=float, default=7.0)
args = parser.parse_args()

start = water_box(args.molecules, seed=0)
cutoff = min(args.cutoff, 0.5 * start.cell.lengths().min())
start.calc = PotentialCalculator(water_subsystems(start, dict.fromkeys(
    ("bonds", "angles", "nonbonded"), 1.0), cutoff=cutoff))
FIRE(start, logfile=None).run(fmax=0.1, steps=300)
rng = np.random.default_rng(1)
start.set_momenta(maxwell_boltzmann(start.get_masses(), 600.0, rng, zero_momentum=True))
start.calc = None

n_mol = len(start) // 3
print(f"{n_mol} SPC/Fw molecules, cutoff {cutoff:.2f} Å, {args.ps:g} ps per plan")
print(f"{'plan':<30} {'evals bonds/angles/nb':>23} {'wall s':>7} {'std E/mol [eV]':>15} "
      f"{'|dP| [amu Å/ps]':>16}")
for name, (hb, ha, hn) in PLANS.items():
    subs = water_subsystems(start, {"bonds": hb * units.fs, "angles": ha * units.fs,
                                    "nonbonded": hn * units.fs}, cutoff=cutoff)
    sim = Simulation(start, subs)
    p0 = sim.linear_momentum()
    energies = []
    t0 = time.perf_counter()
    for _ in range(int(round(args.ps * 1000 / 3))):
        sim.run(3 * units.fs)
        energies.append(sim.total_energy())
    wall = time.perf_counter() - t0
    ev = "/".join(str(v) for v in sim.force_evaluations.values())
    dp = np.abs(sim.linear_momentum() - p0).max() * 1000.0 * units.fs  # per ASE time -> per ps
    print(f"{name:<30} {ev:>23} {wall:7.2f} {np.std(energies) / n_mol:15.3e} {dp:16.1e}")
