"""A potential written in your own script: a soft spherical wall that keeps a cluster together,
compiled by Numba and run inside avimd's event loop beside built-in potentials.

    python examples/custom_potential.py
"""

import numpy as np
from ase import units
from numba import njit

from avimd import Simulation, Subsystem
from avimd.build import polymer_cluster, polymer_subsystems
from potentials import KERNEL_SIGNATURE, CustomPotential


@njit(KERNEL_SIGNATURE, cache=True)
def spherical_wall(x, box, idx, params, iwork, fwork, forces):
    """V = 1/2 k (|x| - R)^2 for |x| > R, zero inside. params row: (k [eV/Å²], R [Å])."""
    k, radius = params[0, 0], params[0, 1]
    energy = 0.0
    for i in range(x.shape[0]):
        r = np.sqrt(x[i, 0] ** 2 + x[i, 1] ** 2 + x[i, 2] ** 2)
        if r > radius:
            energy += 0.5 * k * (r - radius) ** 2
            for d in range(3):
                forces[i, d] -= k * (r - radius) * x[i, d] / r
    return energy


atoms, bonds, angles = polymer_cluster(n_chains=4, n_beads=8, temperature_K=300.0)
atoms.positions -= atoms.get_center_of_mass()
radius = 12.0
# the wall is not translation invariant (linear momentum is not conserved), but it is
# rotation invariant about the origin: angular momentum still is, to round-off
wall = CustomPotential(spherical_wall, params=[[0.5, radius]], translation_invariant=False)
subs = polymer_subsystems(bonds, angles) + [Subsystem(wall, 7 * units.fs, name="wall")]
sim = Simulation(atoms, subs)
l0 = sim.angular_momentum()
sim.run(20_000 * units.fs)
r = np.linalg.norm(sim.get_positions(), axis=1)
print(f"force evaluations: {sim.force_evaluations}")
print(f"max distance from the centre: {r.max():.2f} Å (wall at {radius} Å)")
print(f"|L - L0| / |L0| = {np.linalg.norm(sim.angular_momentum() - l0) / np.linalg.norm(l0):.2e}")
print(f"wall energy now: {sim.potential_energy(per_subsystem=True)['wall']:.3e} eV")
