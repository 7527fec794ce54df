"""An ASE workflow: build, run the AVI as an ASE integrator, read the trajectory back, plot.

    python examples/ase_workflow.py [--steps 200] [--out .]
"""

import argparse
from pathlib import Path

import numpy as np
from ase import units
from ase.io import read

from avimd import AVI
from avimd.build import polymer_cluster, polymer_subsystems
from avimd.diagnostics import plot_series

parser = argparse.ArgumentParser()
parser.add_argument("--steps", type=int, default=200, help="ASE steps of 60 fs")
parser.add_argument("--out", default=".", help="folder for md.traj, md.log and md.png")
args = parser.parse_args()
out = Path(args.out)

# 1. build: bead-spring chains; bonds, angles and LJ on 4, 6 and 10 fs (they meet every 60 fs)
atoms, bonds, angles = polymer_cluster(n_chains=6, n_beads=10)

# 2. run: one ASE step = 60 fs of simulated time, all events inside it in compiled code
dyn = AVI(atoms, timestep=60 * units.fs, subsystems=polymer_subsystems(bonds, angles),
          trajectory=str(out / "md.traj"), logfile=str(out / "md.log"), loginterval=5,
          overwrite=True)  # a re-run replaces its own outputs (the default refuses)
dyn.run(args.steps)

# 3. read the trajectory back with plain ASE
frames = read(out / "md.traj", index=":")
t_ps = np.array([f.info["avimd_time"] for f in frames]) / (1000 * units.fs)
series = {
    "linear_momentum": np.array([f.get_momenta().sum(axis=0) for f in frames]),
    "angular_momentum": np.array([np.cross(f.positions, f.get_momenta()).sum(axis=0)
                                  for f in frames]),
    "total_energy": np.array([f.get_total_energy() for f in frames]),
}

# 4. plot the deviations from the initial values against time
plot_series(t_ps, series, out / "md.png")
p, e = series["linear_momentum"], series["total_energy"]
print(f"{len(frames)} frames over {t_ps[-1]:g} ps")
print(f"max |P - P0| / |P0| = {np.linalg.norm(p - p[0], axis=1).max() / np.linalg.norm(p[0]):.2e}")
print(f"energy: std {e.std():.3e} eV, max |E - E0| {np.abs(e - e[0]).max():.3e} eV")
print(f"plot: {out / 'md.png'}")
