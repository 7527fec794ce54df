"""The device path (``Simulation(..., device="cuda")``) against the CPU path, in one process.

1. in.lj (LAMMPS bench/in.lj, see benchmarks/lj.py) at 32,000 and at 1,000,188 atoms: atom-steps
   per second on the device and on one CPU thread (the CPU runs fewer steps at the large size),
   their ratio, the list builds, and how far the two final energies are apart.
2. The 512-molecule SPC/Fw water box (examples/water_512.traj): velocity Verlet at 0.25 fs and
   the best AVI plan of examples/water_compare.toml (molecule split 3-4 / 6.5-7.5 Å, steps
   0.15 / 0.3 / 0.3 / (6/7) / 2.4 fs), both on the device: wall time and the total energy's
   fluctuation at the plans' sync points.

Issue 18's targets: at least 1e8 atom-steps/s on one H100 for in.lj. Run on a GPU:

    python benchmarks/gpu.py                      # both parts, full sizes
    python benchmarks/gpu.py --quick              # tiny sizes (works on Numba's CUDA simulator)

Compilation (the first launch of each kernel) is paid on a small copy before anything is timed.
"""

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from ase import units  # noqa: E402
from ase.io import read  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from avimd.build import water_box, water_subsystems  # noqa: E402
from avimd.device import device_name, simulator_enabled  # noqa: E402
from potentials import LennardJones  # noqa: E402

from lj import lj_liquid  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def lj_run(atoms, steps, device):
    """(seconds for ``steps`` steps, final total energy, list builds) of in.lj's one subsystem."""
    dt = 0.005
    sim = Simulation(atoms, [Subsystem(LennardJones(1.0, 1.0, cutoff=2.5, skin=0.3), dt,
                                       name="lj")], device=device)
    start = time.perf_counter()
    sim.run(steps * dt)
    wall = time.perf_counter() - start
    return wall, sim.total_energy(), sim.neighbor_list_builds()["lj"]


def part_lj(cells, steps, cpu_steps):
    atoms = lj_liquid(cells)
    n = len(atoms)
    if not simulator_enabled():  # compile the device kernels (the simulator compiles nothing)
        lj_run(lj_liquid(4), 2, "cuda")
    lj_run(lj_liquid(4), 2, "cpu")
    wall_d, e_d, builds_d = lj_run(atoms, steps, "cuda")
    rate_d = n * steps / wall_d
    print(f"in.lj {n} atoms, {steps} steps on the device: {wall_d:.3f} s -> {rate_d:.3e} "
          f"atom-steps/s ({builds_d} list builds)")
    wall_c, e_c, builds_c = lj_run(atoms, cpu_steps, "cpu")
    rate_c = n * cpu_steps / wall_c
    print(f"in.lj {n} atoms, {cpu_steps} steps on one CPU thread: {wall_c:.3f} s -> "
          f"{rate_c:.3e} atom-steps/s ({builds_c} list builds)")
    print(f"ratio device / CPU: {rate_d / rate_c:.2f}")
    if cpu_steps == steps:
        print(f"final total energy: device {e_d:.12g} eV, CPU {e_c:.12g} eV, relative "
              f"difference {abs(e_d - e_c) / abs(e_c):.2e}")


def energy_std(sim, duration, every):
    energies = []
    start = time.perf_counter()
    for _ in range(int(round(duration / every))):
        sim.run(every)
        energies.append(sim.total_energy())
    return time.perf_counter() - start, float(np.std(energies))


def part_water(quick, duration_fs):
    if quick:
        atoms, cutoff, split = water_box(27, seed=3), 4.6, (1.5, 2.5, 3.0, 3.8)
    else:
        atoms, cutoff, split = read(ROOT / "examples" / "water_512.traj"), 9.0, (3.0, 4.0, 6.5,
                                                                                 7.5)
    fs = units.fs
    vv = {"bonds": 0.25 * fs, "angles": 0.25 * fs, "nonbonded": 0.25 * fs}
    avi = {"bonds": 0.15 * fs, "angles": 0.3 * fs, "near": 0.3 * fs, "mid": 6 / 7 * fs,
           "far": 2.4 * fs}
    plans = [("VV 0.25", dict(dt=vv), 2.0 * fs),
             ("AVI mol .15/.3/.3/(6/7)/2.4", dict(dt=avi, split=split, split_by="molecule",
                                                  near_skin=0.5), 12.0 * fs)]
    print(f"water: {len(atoms) // 3} molecules, {duration_fs:g} fs per plan on the device")
    for name, kw, every in plans:
        every = min(every, duration_fs * fs / 2)  # (--quick: two samples)
        subs = water_subsystems(atoms, cutoff=cutoff, alpha=0.2, **kw)
        if not simulator_enabled():  # compile what this plan launches
            Simulation(atoms, water_subsystems(atoms, cutoff=cutoff, alpha=0.2, **kw),
                       device="cuda").run(every)
        sim = Simulation(atoms, subs, device="cuda")
        wall, std = energy_std(sim, duration_fs * fs, every)
        print(f"  {name}: {wall:.2f} s, std E {std:.3e} eV over {duration_fs / (every / fs):g} "
              f"samples, {sum(sim.force_evaluations.values())} force evaluations")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes (the simulator)")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--part", choices=("lj", "water", "both"), default="both")
    parser.add_argument("--water-fs", type=float, default=240.0)
    args = parser.parse_args()
    print(f"device: {device_name()}")
    if args.part in ("lj", "both"):
        if args.quick:
            part_lj(3, 5, 5)
        else:
            part_lj(20, args.steps, args.steps)
            part_lj(63, args.steps, max(args.steps // 20, 2))
    if args.part in ("water", "both"):
        part_water(args.quick, 4.0 if args.quick else args.water_fs)


if __name__ == "__main__":
    main()
