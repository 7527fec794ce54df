"""Rigid SPC/E water (SETTLE), 512 molecules, DSF electrostatics: velocity Verlet at several
steps against nested (r-RESPA) and non-nested AVI plans of the molecule-split non-bonded part.

The start is equilibrated here: the builder's lattice, thermalized by Langevin dynamics at
300 K (friction 5/ps) for ``--equil-ps`` with the non-bonded part on 2 fs. Every plan then
runs NVE from that state for ``--ps``, sampling the total energy every 24 fs (a sync point
of every plan: each sample is velocity Verlet's energy at a common time). Printed per plan:
wall time per ps, the energy fluctuation (std of the detrended total energy) and the drift
(slope of a linear fit), both per molecule, and the cost relative to VV at 2 fs measured in
the same process.

    python benchmarks/rigid_water.py [--molecules 512] [--ps 5] [--equil-ps 5]
"""

import argparse
import time

import numpy as np
from ase import units

from avimd import Langevin, Simulation
from avimd.build import water_box, water_subsystems
from avimd.system import maxwell_boltzmann

SPLIT = (4.0, 5.5)  # near/far switch [Å] on the oxygen-oxygen distance (split_by molecule)
SAMPLE_FS = 24.0
PLANS = [  # name, steps [fs]: one for "nonbonded", or (near, far)
    ("VV 1", 1.0), ("VV 2", 2.0), ("VV 2.4", 2.4), ("VV 3", 3.0), ("VV 4", 4.0),
    ("RESPA 2/4", (2.0, 4.0)), ("RESPA 2/6", (2.0, 6.0)), ("RESPA 2/8", (2.0, 8.0)),
    ("AVI 2.4/4", (2.4, 4.0)), ("AVI 2.4/6", (2.4, 6.0)), ("AVI 3/8", (3.0, 8.0)),
    ("AVI 2.4/8", (2.4, 8.0)), ("RESPA 3/6", (3.0, 6.0)), ("AVI 3/4.8", (3.0, 4.8)),
    ("AVI 4/6", (4.0, 6.0)),
]


def subsystems(atoms, steps, cutoff):
    if isinstance(steps, tuple):
        dt = {"near": steps[0] * units.fs, "far": steps[1] * units.fs}
        return water_subsystems(atoms, dt, cutoff=cutoff, split=SPLIT, split_by="molecule",
                                near_skin=0.5)
    return water_subsystems(atoms, steps * units.fs, cutoff=cutoff)


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--molecules", type=int, default=512)
    parser.add_argument("--ps", type=float, default=5.0)
    parser.add_argument("--equil-ps", type=float, default=5.0)
    parser.add_argument("--cutoff", type=float, default=9.0)
    parser.add_argument("--only", nargs="*", help="plan names to run (default: all)")
    args = parser.parse_args(argv)
    n = args.molecules
    atoms = water_box(n, model="spc/e", seed=0)
    cutoff = min(args.cutoff, 0.49 * atoms.cell.lengths().min())
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), 300.0, np.random.default_rng(1),
                                        zero_momentum=True))
    subs, cons = subsystems(atoms, 2.0, cutoff)
    bath = Langevin(300.0, 5.0 / (1000 * units.fs), 2.0 * units.fs, seed=2, name="bath")
    sim = Simulation(atoms, subs + [bath], constraints=cons)
    t0 = time.perf_counter()
    sim.run(args.equil_ps * 1000 * units.fs)
    print(f"# {n} rigid SPC/E molecules (SETTLE), DSF cutoff {cutoff:g} Å, split "
          f"{SPLIT[0]}-{SPLIT[1]} Å by molecule; equilibrated {args.equil_ps:g} ps at 300 K "
          f"(Langevin 5/ps): T = {sim.temperature():.1f} K, PE = "
          f"{sim.potential_energy() / n:.4f} eV/molecule ({time.perf_counter() - t0:.0f} s)")
    atoms.set_positions(sim.get_positions())
    atoms.set_velocities(sim.get_velocities())
    print(f"# NVE {args.ps:g} ps per plan, samples every {SAMPLE_FS:g} fs (sync points)")
    print(f"{'plan':<12} {'wall s/ps':>9} {'E std meV/mol':>14} {'drift meV/mol/ps':>17} "
          f"{'T K':>6} {'cost / VV 2':>11}")
    rows = {}
    for name, steps in PLANS:
        if args.only and name not in args.only:
            continue
        subs, cons = subsystems(atoms, steps, cutoff)
        sim = Simulation(atoms.copy(), subs, constraints=cons)
        sim.run(0.0)
        n_samples = int(round(args.ps * 1000 / SAMPLE_FS))
        t, e, temps = [0.0], [sim.total_energy()], []
        wall = 0.0
        for _ in range(n_samples):
            start = time.perf_counter()
            sim.run(SAMPLE_FS * units.fs)
            wall += time.perf_counter() - start
            t.append(sim.time / (1000 * units.fs))
            e.append(sim.total_energy())
            temps.append(sim.temperature())
        t, e = np.array(t), np.array(e) / n
        slope, icpt = np.polyfit(t, e, 1)
        std = (e - (slope * t + icpt)).std()
        rows[name] = wall / args.ps
        ratio = f"{rows[name] / rows['VV 2']:.2f}" if "VV 2" in rows else "-"
        print(f"{name:<12} {wall / args.ps:9.2f} {std * 1e3:14.4f} {slope * 1e3:17.4f} "
              f"{np.mean(temps):6.1f} {ratio:>11}", flush=True)


if __name__ == "__main__":
    main()
