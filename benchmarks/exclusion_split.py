"""Where the Ewald excluded pairs' correction goes in a multiple-time-step plan: with the direct
part (OpenMM's split, ``from_openmm``'s default ``exclusion_correction="direct"``) or with the
reciprocal part (``"reciprocal"``), with PME on a long step.

The villin headpiece in flexible water (8,867 atoms, amber14-all + amber14/tip3pfb, no
constraints, PME 0.9 nm, tolerance 5e-4), first equilibrated by OpenMM (200 minimizer
iterations, then ``LangevinMiddleIntegrator`` 300 K, 5/ps, 0.5 fs, ``--equilibrate-ps``; a
start straight from the PDB's rigid-water geometry sets every O-H bond ringing in phase),
written to a PDB; then ``avimd compare`` plans from it with velocities drawn at 300 K:

* bonded / direct (with the exceptions) / reciprocal steps in fs, each plan with both splits
  (``--plans``, default ``0.5/0.5/0.5,0.5/0.5/4,0.5/0.5/6,0.5/2/4,0.5/2/6``);
* std E [eV] at the samples (every 12 fs), one thread.

Then, along 60 fs of velocity Verlet at 0.5 fs, what each split leaves on the slow step: the
force along the water O-H bonds (relative acceleration of H against O, as a force on H) and
its second difference in time.

    pip install ".[bench]"
    python benchmarks/exclusion_split.py [--duration 1.0] [--seed 1] [--equilibrate-ps 2.0]
"""

import argparse
import json
import os
import tempfile

parser = argparse.ArgumentParser()
parser.add_argument("--duration", type=float, default=1.0, help="ps per plan")
parser.add_argument("--seed", type=int, default=1, help="the velocities' seed")
parser.add_argument("--equilibrate-ps", type=float, default=2.0)
parser.add_argument("--plans", default="0.5/0.5/0.5,0.5/0.5/4,0.5/0.5/6,0.5/2/4,0.5/2/6")
args = parser.parse_args()
os.environ["NUMBA_NUM_THREADS"] = "1"
os.environ["OMP_NUM_THREADS"] = "1"

import numpy as np  # noqa: E402
import openmm  # noqa: E402
from ase import units  # noqa: E402
from openmm import app  # noqa: E402
from openmm import unit as u  # noqa: E402

from avimd import Simulation  # noqa: E402
from avimd.compare import compare, format_rows  # noqa: E402
from avimd.config import Config  # noqa: E402
from avimd.forcefield import from_openmm_files  # noqa: E402
from avimd.system import maxwell_boltzmann  # noqa: E402

PDB = os.path.join(os.path.dirname(openmm.__file__), "app", "data", "test.pdb")
FORCEFIELD = ["amber14-all.xml", "amber14/tip3pfb.xml"]
BONDED = ("HarmonicBondForce", "HarmonicAngleForce", "PeriodicTorsionForce")


def equilibrated(path):
    """The PDB's system in flexible water after OpenMM's minimizer and Langevin dynamics."""
    pdb = app.PDBFile(PDB)
    system = app.ForceField(*FORCEFIELD).createSystem(pdb.topology, nonbondedMethod=app.PME,
                                                      nonbondedCutoff=0.9 * u.nanometer)
    integrator = openmm.LangevinMiddleIntegrator(300 * u.kelvin, 5 / u.picosecond,
                                                 0.5 * u.femtoseconds)
    ctx = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("CPU"),
                         {"Threads": "1"})
    ctx.setPositions(pdb.positions)
    openmm.LocalEnergyMinimizer.minimize(ctx, 10.0, 200)
    ctx.setVelocitiesToTemperature(300 * u.kelvin, 1)
    integrator.step(int(round(args.equilibrate_ps * 2000)))
    with open(path, "w") as f:
        app.PDBFile.writeFile(pdb.topology, ctx.getState(getPositions=True).getPositions(), f)


def config(pdb, where):
    return Config.from_string(f"""
[system]
openmm = {{ pdb = "{pdb}", forcefield = {json.dumps(FORCEFIELD)}, nonbonded = "PME", \
cutoff_nm = 0.9, dt_fs = 0.5, exclusion_correction = "{where}" }}
[velocities]
temperature_K = 300.0
seed = {args.seed}
zero_momentum = true
""")


def along_bonds(pdb):
    """rms force along the water O-H bonds and rms second difference over 0.5 fs [eV/Å] of
    PME alone and of PME with the correction, along 60 fs of velocity Verlet."""
    atoms, subs = from_openmm_files(pdb, FORCEFIELD, 0.5 * units.fs, nonbonded="PME",
                                    cutoff_nm=0.9)
    names = [s.name for s in subs]
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), 300.0,
                                        np.random.default_rng(args.seed)))
    sim = Simulation(atoms, subs)
    pme = subs[names.index("NonbondedForce.reciprocal")].potential
    excl = subs[names.index("NonbondedForce.direct.exclusions")].potential
    box = np.diag(atoms.cell.array).copy()
    z, m = atoms.numbers, atoms.get_masses()
    x = sim.get_positions()
    o = [i for i in np.flatnonzero(z == 8)[:-2] if z[i + 1] == 1 and z[i + 2] == 1
         and np.linalg.norm(x[i + 1] - x[i]) < 1.2]  # water: O H H
    bonds = np.array([(i, i + h) for i in o for h in (1, 2)])
    f_pme, f_excl, axes = [], [], []
    for _ in range(120):
        x = sim.get_positions()
        f_pme.append(pme.evaluate(x, box)[1])
        f_excl.append(excl.evaluate(x, box)[1])
        d = x[bonds[:, 1]] - x[bonds[:, 0]]
        axes.append(d / np.linalg.norm(d, axis=1)[:, None])
        sim.run(0.5 * units.fs)
    f_pme, f_excl, axes = np.array(f_pme), np.array(f_excl), np.array(axes)
    out = {}
    for label, f in (("PME alone (correction with the direct part)", f_pme),
                     ("PME with the correction (in the reciprocal part)", f_pme + f_excl)):
        rel = f[:, bonds[:, 1]] / m[bonds[:, 1], None] - f[:, bonds[:, 0]] / m[bonds[:, 0], None]
        along = (rel * axes).sum(-1) * m[bonds[:, 1]].mean()
        d2 = along[2:] - 2 * along[1:-1] + along[:-2]
        out[label] = (float(np.sqrt((along ** 2).mean())), float(np.sqrt((d2 ** 2).mean())))
    return out, len(bonds)


if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        pdb = os.path.join(tmp, "villin_flexible.pdb")
        equilibrated(pdb)
        plans = args.plans.split(",")
        for where in ("direct", "reciprocal"):
            rows = []
            for p in plans:
                b, d, r = (float(v) for v in p.split("/"))
                steps = {**{k: b for k in BONDED}, "NonbondedForce.direct": d,
                         "NonbondedForce.exceptions": d, "NonbondedForce.reciprocal": r}
                rows.append({"name": f"{where} {p}", "dt_fs": steps, "sample_fs": 12.0})
            print(f"exclusion_correction = {where!r} (steps bonded/direct/reciprocal in fs; "
                  f"seed {args.seed}, {args.duration:g} ps a plan):", flush=True)
            print(format_rows(compare(config(pdb, where), plans=rows,
                                      duration_ps=args.duration, sample_fs=12.0)), flush=True)
        forces, n = along_bonds(pdb)
        print(f"what the slow step carries along the {n} water O-H bonds (as a force on H), "
              "over 60 fs of velocity Verlet at 0.5 fs:")
        for label, (rms, d2) in forces.items():
            print(f"  {label:50} rms {rms:.4e} eV/Å, second difference over 0.5 fs {d2:.4e}")
        (a, _), (b, _) = forces.values()
        print(f"  ratio squared (reciprocal / direct) {(b / a) ** 2:.2f}")
