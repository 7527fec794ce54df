"""in.lj against the peers, from the same initial state, in one process.

32,000 atoms, fcc at reduced density 0.8442, T = 1.44, cutoff 2.5 sigma (energy shifted to zero
there in every code), skin 0.3 sigma, dt = 0.005 tau, 100 steps. Prints the time per atom-step
of avimd (serial and threaded), LAMMPS ``lj/cut`` (with the safe displacement check and with
in.lj's ``every 20 check no``), OpenMM's CPU platform and ASAP3, the ratios to LAMMPS, and the
final energies (avimd and LAMMPS agree to 6 digits).

    pip install ".[bench]"   # lammps[mpi], openmm, asap3
    python benchmarks/peers_lj.py [--cells 20] [--threads 1]
"""

import argparse
import ctypes
import os
import platform
import sys
import tempfile
import time

parser = argparse.ArgumentParser()
parser.add_argument("--cells", type=int, default=20)
parser.add_argument("--steps", type=int, default=100)
parser.add_argument("--threads", type=int, default=1)
args = parser.parse_args()
os.environ["NUMBA_NUM_THREADS"] = str(args.threads)
os.environ["OMP_NUM_THREADS"] = str(args.threads)

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from lj import lj_liquid  # noqa: E402
from part_times import evaluation_seconds  # noqa: E402

from avimd import Simulation, Subsystem, __version__  # noqa: E402
from potentials import LennardJones  # noqa: E402

DT = 0.005
atoms = lj_liquid(args.cells)
n = len(atoms)
x0, v0, box = atoms.positions.copy(), atoms.get_velocities().copy(), atoms.cell.lengths()
rows = []


breakdowns = []  # avimd's: (threads, wall, builds, build s, pair s)
lammps_tables = []  # LAMMPS's own: (label, {section: seconds}, builds)


def part_times(sim):
    """(one list build [s], one pair call with a valid list [s]) of the simulation's LJ kernel
    at its final positions, best of 5 each (the run's own workspace is not touched)."""
    x = sim.get_positions()
    pair, = evaluation_seconds(sim.subsystems, sim.names, x, sim.box, best=True).values()
    both, = evaluation_seconds(sim.subsystems, sim.names, x, sim.box, best=True,
                               rebuild=True).values()
    return both - pair, pair


def lammps_table(path):
    """LAMMPS's timing breakdown ({section: seconds}) and its neighbour list builds, read
    from its log file."""
    sections, builds = {}, None
    for line in open(path):
        cells = [c.strip() for c in line.split("|")]
        if len(cells) == 6 and cells[0] in ("Pair", "Neigh", "Comm", "Output", "Modify",
                                             "Other"):
            sections[cells[0]] = float(cells[2])  # the average over tasks
        if line.startswith("Neighbor list builds"):
            builds = int(line.split("=")[1])
    return sections, builds


def report(name, seconds, energy=None):
    ns = seconds / (n * args.steps) * 1e9
    rows.append((name, ns, energy))
    e = "" if energy is None else f"  E/N = {energy:.7f}"
    print(f"{name:<44} {ns:8.1f} ns/atom-step{e}", flush=True)


print(f"machine: {platform.machine()} {platform.processor()}, {os.cpu_count()} cores, "
      f"threads = {args.threads}; Python {platform.python_version()}, avimd {__version__}")
print(f"in.lj: {n} atoms, {args.steps} steps")

# ---- avimd
for threads in ((False, True) if args.threads > 1 else (False,)):
    warm = lj_liquid(4)
    Simulation(warm, [Subsystem(LennardJones(1.0, 1.0, 2.5, 0.3, threads=threads), DT)]).run(DT)
    sim = Simulation(atoms, [Subsystem(LennardJones(1.0, 1.0, 2.5, 0.3, threads=threads), DT)])
    builds0 = sum(sim.neighbor_list_builds().values())
    t0 = time.perf_counter()
    sim.run(args.steps * DT)
    wall = time.perf_counter() - t0
    report(f"avimd LennardJones{' (threads)' if threads else ''}", wall, sim.total_energy() / n)
    breakdowns.append((threads, wall, sum(sim.neighbor_list_builds().values()) - builds0,
                       *part_times(sim)))
avimd_e = rows[0][2]

# ---- LAMMPS
try:
    ctypes.CDLL(os.path.join(sys.prefix, "lib", "libmpi.so.12"), mode=ctypes.RTLD_GLOBAL)
    from lammps import lammps

    for label, neigh in (("every 1 check yes", "neigh_modify every 1 delay 0 check yes"),
                         ("every 20 check no (in.lj)", "neigh_modify every 20 delay 0 check no")):
        log = os.path.join(tempfile.mkdtemp(), "log.lammps")
        lmp = lammps(cmdargs=["-screen", "none", "-log", log, "-sf", "omp", "-pk", "omp",
                              str(args.threads)] if args.threads > 1 else
                     ["-screen", "none", "-log", log])
        lmp.commands_string(f"""
            units lj
            atom_style atomic
            atom_modify map array
            region box block 0 {box[0]} 0 {box[1]} 0 {box[2]} units box
            create_box 1 box
            mass 1 1.0
            pair_style lj/cut 2.5
            pair_coeff 1 1 1.0 1.0 2.5
            pair_modify shift yes
            neighbor 0.3 bin
            {neigh}
            timestep {DT}
            fix 1 all nve
        """)
        lmp.create_atoms(n, list(range(1, n + 1)), [1] * n, x0.ravel().tolist(),
                         v0.ravel().tolist())
        lmp.command("run 0")
        t0 = time.perf_counter()
        lmp.command(f"run {args.steps}")
        wall = time.perf_counter() - t0
        report(f"LAMMPS lj/cut, {label}", wall, lmp.get_thermo("etotal"))
        lmp.close()
        lammps_tables.append((label, *lammps_table(log)))
except ImportError as err:
    print(f"LAMMPS not available ({err})")

# ---- OpenMM (CPU platform; LJ via NonbondedForce, timing only: no cutoff shift there)
try:
    import openmm

    sigma, eps, mass = 0.34, 0.996, 39.948  # nm, kJ/mol, amu (argon-like reduced mapping)
    tau = np.sqrt(mass * sigma ** 2 / eps)  # ps
    system = openmm.System()
    system.setDefaultPeriodicBoxVectors(*(np.eye(3) * box * sigma))
    nb = openmm.NonbondedForce()
    nb.setNonbondedMethod(openmm.NonbondedForce.CutoffPeriodic)
    nb.setCutoffDistance(2.5 * sigma)
    nb.setUseDispersionCorrection(False)
    for _ in range(n):
        system.addParticle(mass)
        nb.addParticle(0.0, sigma, eps)
    system.addForce(nb)
    integ = openmm.VerletIntegrator(DT * tau)
    platform_ = openmm.Platform.getPlatformByName("CPU")
    ctx = openmm.Context(system, integ, platform_, {"Threads": str(args.threads)})
    ctx.setPositions(x0 * sigma)
    ctx.setVelocities(v0 * sigma / tau)
    integ.step(1)
    t0 = time.perf_counter()
    integ.step(args.steps)
    ctx.getState(getEnergy=True)
    report("OpenMM CPU VerletIntegrator", time.perf_counter() - t0)
except ImportError as err:
    print(f"OpenMM not available ({err})")

# ---- ASAP3 with ASE's VelocityVerlet
try:
    from asap3 import LennardJones as AsapLJ
    from ase.md.verlet import VelocityVerlet

    a = atoms.copy()
    a.calc = AsapLJ([a.numbers[0]], [1.0], [1.0], rCut=2.5, modified=True)
    dyn = VelocityVerlet(a, timestep=DT)
    dyn.run(1)
    t0 = time.perf_counter()
    dyn.run(args.steps)
    report("ASAP3 LennardJones + ASE VelocityVerlet", time.perf_counter() - t0,
           a.get_total_energy() / n)
except ImportError as err:
    print(f"ASAP3 not available ({err})")

ref = next((r for r in rows if r[0].startswith("LAMMPS lj/cut, every 1")), None)
if ref is not None:
    print(f"\nratios to LAMMPS lj/cut (every 1 check yes, {ref[1]:.1f} ns/atom-step):")
    for name, ns, _ in rows:
        print(f"  {name:<44} {ns / ref[1]:5.2f}x")
    print(f"avimd vs LAMMPS final E/N: {avimd_e:.7f} vs {ref[2]:.7f} "
          f"(relative difference {abs(avimd_e - ref[2]) / abs(ref[2]):.1e})")

print("\nwhere the time goes, seconds of the 100-step run (avimd: builds counted in the run, "
      "each timed alone at the final state, best of 5; pair calls likewise, one a step; the "
      "rest is drift, kick, the loop and the rebuild checks)")
for threads, wall, builds, build, pair in breakdowns:
    name = "avimd (threads)" if threads else "avimd"
    pairs = args.steps * pair
    print(f"  {name:<34} total {wall:6.3f}: pair {pairs:6.3f}, list builds {builds} x "
          f"{build * 1e3:.1f} ms = {builds * build:6.3f}, drift/kick/rest "
          f"{wall - pairs - builds * build:6.3f}")
for label, table, builds in lammps_tables:
    parts = ", ".join(f"{k} {v:.3f}" for k, v in table.items())
    print(f"  LAMMPS {label:<27} total {sum(table.values()):6.3f}: {parts} "
          f"(neighbour list builds {builds})")
