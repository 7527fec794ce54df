"""The classic LJ liquid (LAMMPS bench/in.lj): 32,000 atoms, fcc at reduced density 0.8442,
T = 1.44, cutoff 2.5 sigma, skin 0.3 sigma, dt = 0.005 tau, 100 steps, one subsystem.

Reduced units map onto ASE units with epsilon = 1 eV, sigma = 1 Å and m = 1 amu (tau = 1 ASE time
unit). Prints atom-steps per second single-threaded, and the ratio to ASE's own VelocityVerlet with
ase.calculators.lj.LennardJones (run for a few steps only, in the same process).

    python benchmarks/lj.py [--cells 20] [--steps 100]
"""

import argparse
import os
import platform
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from ase import Atoms  # noqa: E402
from ase.lattice.cubic import FaceCenteredCubic  # noqa: E402

import avimd  # noqa: E402
from avimd import Simulation, Subsystem  # noqa: E402
from potentials import LennardJones  # noqa: E402


def lj_liquid(cells=20, density=0.8442, temperature=1.44, seed=87287):
    a = (4.0 / density) ** (1.0 / 3.0)
    atoms = FaceCenteredCubic("Ar", size=(cells, cells, cells), latticeconstant=a)
    atoms = Atoms(numbers=atoms.numbers, positions=atoms.positions, cell=atoms.cell, pbc=True)
    atoms.set_masses(np.ones(len(atoms)))
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(len(atoms), 3))
    v -= v.mean(axis=0)
    v *= np.sqrt(3 * (len(atoms) - 1) * temperature / (v ** 2).sum())  # sum m v^2 = 3(N-1) T
    atoms.set_velocities(v)
    return atoms


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--cells", type=int, default=20)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--ase-steps", type=int, default=2)
    args = parser.parse_args()
    atoms = lj_liquid(args.cells)
    n = len(atoms)
    dt = 0.005
    pot = LennardJones(1.0, 1.0, cutoff=2.5, skin=0.3)
    # warm-up on a small copy compiles (or loads from cache) everything
    warm = lj_liquid(5)
    Simulation(warm, [Subsystem(LennardJones(1.0, 1.0, 2.5, skin=0.3), dt)]).run(5 * dt)

    t0 = time.perf_counter()
    sim = Simulation(atoms, [Subsystem(pot, dt, name="lj")])
    t1 = time.perf_counter()
    e0 = sim.total_energy()
    t2 = time.perf_counter()
    sim.run(args.steps * dt)
    t3 = time.perf_counter()
    e1 = sim.total_energy()
    run_s = t3 - t2
    rate = n * args.steps / run_s
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"threads = 1; avimd {avimd.__version__}, numpy {np.__version__}")
    print(f"LJ liquid: {n} atoms, {args.steps} steps, setup {t1 - t0:.2f} s, "
          f"first report {t2 - t1:.2f} s")
    print(f"avimd: {run_s:.3f} s  ->  {rate:.3e} atom-steps/s  "
          f"({1e9 / rate:.1f} ns per atom-step); neighbor builds "
          f"{sim.neighbor_list_builds()['lj']}")
    print(f"energy per atom: start {e0 / n:.6f}, end {e1 / n:.6f} (drift {(e1 - e0) / n:.2e})")

    if args.ase_steps > 0:
        from ase.calculators.lj import LennardJones as AseLJ
        from ase.md.verlet import VelocityVerlet

        ref = atoms.copy()
        ref.calc = AseLJ(epsilon=1.0, sigma=1.0, rc=2.5, smooth=False)
        dyn = VelocityVerlet(ref, timestep=dt)
        ref.get_forces()
        t4 = time.perf_counter()
        dyn.run(args.ase_steps)
        ase_s = (time.perf_counter() - t4) / args.ase_steps
        ase_rate = n / ase_s
        print(f"ASE VelocityVerlet + ase.calculators.lj ({args.ase_steps} steps): "
              f"{ase_rate:.3e} atom-steps/s; avimd is {rate / ase_rate:.1f}x faster")


if __name__ == "__main__":
    main()
