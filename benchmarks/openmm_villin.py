"""The full amber14 force field with PME against OpenMM's CPU platform, in one process.

The villin headpiece in water shipped with OpenMM (``openmm/app/data/test.pdb``, 8,867 atoms),
amber14-all + amber14/tip3pfb, flexible water, PME with a 0.9 nm cutoff and
ewaldErrorTolerance 5e-4 (alpha and grid by OpenMM's rule, the same in both codes), velocity
Verlet at 0.5 fs. Prints the time per step of avimd (every part on one step) and of OpenMM's
CPU platform (``VerletIntegrator``, mixed single precision with hand-written SIMD; one thread),
their ratio, OpenMM's Reference platform (double precision) for scale, and avimd's split
between bonded, direct (LJ + erfc Coulomb over the Verlet list,
with the exceptions) and reciprocal (PME) parts, each timed by five evaluations of its own at
the final state (list kept: no rebuild in them; the step's time includes the rebuilds).

With ``--forcefield charmm36``: charmm36.xml + charmm36/water.xml, CHARMM's own cutoff 1.2 nm
with the Lennard-Jones switch from 1.0 nm (its LJ by type pair a CustomNonbondedForce in both
codes, :class:`potentials.TabulatedLJ` here; the direct part then counts it and the 1-4 LJ
pairs too).

    pip install ".[bench]"
    python benchmarks/openmm_villin.py [--steps 40] [--threads 1] [--forcefield charmm36]
"""

import argparse
import os
import platform
import sys
import time

parser = argparse.ArgumentParser()
parser.add_argument("--steps", type=int, default=40)
parser.add_argument("--threads", type=int, default=1)
parser.add_argument("--repeats", type=int, default=3)
parser.add_argument("--forcefield", choices=("amber14", "charmm36"), default="amber14")
args = parser.parse_args()
os.environ["NUMBA_NUM_THREADS"] = str(args.threads)
os.environ["OMP_NUM_THREADS"] = str(args.threads)

import numpy as np  # noqa: E402
import openmm  # noqa: E402
from ase import units  # noqa: E402
from openmm import app  # noqa: E402
from openmm import unit as u  # noqa: E402

from avimd import Simulation, __version__  # noqa: E402
from avimd.forcefield import from_openmm  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from part_times import evaluation_seconds  # noqa: E402

H = 0.5  # fs
DATA = os.path.join(os.path.dirname(openmm.__file__), "app", "data")
pdb = app.PDBFile(os.path.join(DATA, "test.pdb"))
if args.forcefield == "amber14":
    ff = app.ForceField("amber14-all.xml", "amber14/tip3pfb.xml")
    CUTOFF, SWITCH = 0.9, {}
else:
    ff = app.ForceField("charmm36.xml", "charmm36/water.xml")
    CUTOFF, SWITCH = 1.2, {"switchDistance": 1.0 * u.nanometer}
system = ff.createSystem(pdb.topology, nonbondedMethod=app.PME,
                         nonbondedCutoff=CUTOFF * u.nanometer, constraints=None,
                         rigidWater=False, **SWITCH)
#: the parts of the direct (pair) work: the non-bonded direct sum, its exceptions, and CHARMM's
#: Lennard-Jones by type pair and 1-4 LJ pairs
DIRECT = ("NonbondedForce.direct", "NonbondedForce.exceptions",
          "NonbondedForce.direct.exclusions", "CustomNonbondedForce",
          "CustomBondForce")
print(f"machine: {platform.machine()}, {os.cpu_count()} cores, threads = {args.threads}; "
      f"Python {platform.python_version()}, avimd {__version__}, OpenMM "
      f"{openmm.version.version}")
print(f"villin in water, {args.forcefield}: {system.getNumParticles()} atoms, PME {CUTOFF} nm"
      f"{', LJ switch from 1.0 nm' if SWITCH else ''}, tolerance 5e-4, velocity Verlet {H} fs, "
      f"{args.steps} steps")


def openmm_step_seconds():
    integrator = openmm.VerletIntegrator(H * u.femtoseconds)
    platform_ = openmm.Platform.getPlatformByName("CPU")
    ctx = openmm.Context(system, integrator, platform_, {"Threads": str(args.threads)})
    ctx.setPositions(pdb.positions)
    ctx.setVelocitiesToTemperature(300 * u.kelvin, 1)
    integrator.step(5)
    ctx.getState(getEnergy=True)
    t0 = time.perf_counter()
    integrator.step(args.steps)
    ctx.getState(getEnergy=True)  # waits for the steps
    return (time.perf_counter() - t0) / args.steps


def reference_step_seconds(steps=2):
    """OpenMM's Reference platform (double precision, no SIMD) for scale: a few steps."""
    integrator = openmm.VerletIntegrator(H * u.femtoseconds)
    ctx = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(pdb.positions)
    integrator.step(1)
    t0 = time.perf_counter()
    integrator.step(steps)
    return (time.perf_counter() - t0) / steps


def avimd_step_seconds():
    atoms, subs = from_openmm(system, pdb.positions, H * units.fs, topology=pdb.topology)
    rng = np.random.default_rng(1)
    m = atoms.get_masses()
    atoms.set_velocities(rng.normal(size=(len(atoms), 3)) * np.sqrt(units.kB * 300 / m)[:, None])
    sim = Simulation(atoms, subs)
    sim.run(5 * H * units.fs)
    t0 = time.perf_counter()
    sim.run(args.steps * H * units.fs)
    per_step = (time.perf_counter() - t0) / args.steps
    x, box = sim.get_positions(), sim.box
    # each part's own evaluations, its workspace kept (no list build)
    parts = evaluation_seconds(subs, [s.name for s in subs], x, box, repeats=5)
    return per_step, parts


rows = []
for r in range(args.repeats):
    t_omm = openmm_step_seconds()
    t_avi, parts = avimd_step_seconds()
    rows.append((t_avi, t_omm))
    recip = parts["NonbondedForce.reciprocal"]
    direct = sum(parts.get(k, 0.0) for k in DIRECT)
    bonded = sum(v for k, v in parts.items()) - direct - recip
    print(f"run {r + 1}: avimd {t_avi * 1e3:7.1f} ms/step, OpenMM CPU {t_omm * 1e3:7.1f} "
          f"ms/step, ratio {t_avi / t_omm:.2f}; avimd parts (ms an evaluation): bonded "
          f"{bonded * 1e3:.1f}, direct {direct * 1e3:.1f}, reciprocal {recip * 1e3:.1f}",
          flush=True)
t_ref = reference_step_seconds()
print(f"OpenMM Reference (double precision) {t_ref * 1e3:.0f} ms/step: avimd takes "
      f"{np.median([a for a, _ in rows]) / t_ref:.2f} of its time")
ratios = [a / b for a, b in rows]
print(f"ratio avimd / OpenMM CPU over {len(rows)} runs: {min(ratios):.2f}-{max(ratios):.2f} "
      f"(median {np.median(ratios):.2f})")
