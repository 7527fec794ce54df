"""Generalized Born implicit solvent: avimd's kernel against OpenMM's CPU platform, one thread.

The villin peptide of OpenMM's test.pdb without water and ions (582 atoms), no cutoff, in three
forms: amber99sb + amber99_obc.xml (OpenMM's GBSAOBCForce, its hand-optimised single-precision
kernel), amber14-all + implicit/obc2.xml and + implicit/gbn2.xml (CustomGBForce, OpenMM's
generic path; GBn2 adds the neck integrals). Each
round times one force evaluation of the GB part alone, avimd's and OpenMM's alternating (the
machine's speed drifts); the best and median of the rounds and the ratio per round.

    python benchmarks/implicit_solvent.py [--rounds 15] [--threads N]

``--threads N`` runs avimd's threaded kernel (``GeneralizedBorn(..., threads=True)``) on N
Numba threads against OpenMM's CPU platform on N threads.

``--mts`` runs MTS plans on the peptide instead (amber14 + implicit/obc2.xml, H bonds
constrained, 300 K) through ``avimd compare``: velocity Verlet at 1 fs against the GB part
alone on a longer step, nested (2, 3, 4 fs: r-RESPA) and not (2.4, 24/9, 24/7, 4.8 fs: the
AVI), the bonded and Coulomb/LJ parts on 1 fs; every plan sampled every 24 fs, a sync point
of all of them (the same estimator for every row).

    python benchmarks/implicit_solvent.py --mts [--duration 4.0] [--starts N]
"""

import argparse
import os
import sys
import time

THREADS = int(sys.argv[sys.argv.index("--threads") + 1]) if "--threads" in sys.argv else 1
os.environ["NUMBA_NUM_THREADS"] = str(THREADS)

import numpy as np  # noqa: E402
import openmm  # noqa: E402
from openmm import app  # noqa: E402

from avimd.forcefield import from_openmm  # noqa: E402

FORMS = [("GBSAOBCForce", ("amber99sb.xml", "amber99_obc.xml")),
         ("CustomGBForce", ("amber14-all.xml", "implicit/obc2.xml")),
         ("CustomGBForce", ("amber14-all.xml", "implicit/gbn2.xml"))]


def peptide():
    pdb = app.PDBFile(os.path.join(os.path.dirname(openmm.__file__), "app", "data",
                                   "test.pdb"))
    modeller = app.Modeller(pdb.topology, pdb.positions)
    modeller.delete([r for r in modeller.topology.residues()
                     if r.name.upper() in ("HOH", "CL", "NA")])
    return modeller.topology, modeller.positions


#: the GB part's step [fs] in each plan of --mts (the others on 1 fs)
MTS_PLANS = [("VV 1", 1.0), ("RESPA 1/2", 2.0), ("RESPA 1/3", 3.0), ("RESPA 1/4", 4.0),
             ("AVI 1/2.4", 2.4), ("AVI 1/2.667", 24 / 9), ("AVI 1/3.429", 24 / 7),
             ("AVI 1/4.8", 4.8)]
FAST = ("HarmonicBondForce", "HarmonicAngleForce", "PeriodicTorsionForce", "NonbondedForce")


def mts(duration, starts, only):
    import tempfile

    from avimd.compare import compare, format_rows
    from avimd.config import Config

    top, pos = peptide()
    with tempfile.TemporaryDirectory() as tmp:
        pdb = os.path.join(tmp, "villin_peptide.pdb")
        with open(pdb, "w") as out:
            app.PDBFile.writeFile(top, pos, out)
        plans = "".join(
            f'  {{ name = "{name}", dt_fs = {{ {", ".join(f"{k} = 1.0" for k in FAST)}, '
            f'CustomGBForce = {step!r} }} }},\n' for name, step in MTS_PLANS)
        text = f"""
[system]
openmm = {{ pdb = "{pdb}", forcefield = ["amber14-all.xml", "implicit/obc2.xml"], \
nonbonded = "NoCutoff", constraints = "HBonds", dt_fs = 1.0 }}
[velocities]
temperature_K = 300.0
seed = 1
[compare]
duration_ps = {duration!r}
sample_fs = 24.0
plans = [
{plans}]
"""
        rows = compare(Config.from_string(text, base=tmp), only=only,
                       starts=list(range(1, starts + 1)) if starts else None,
                       progress=lambda i, n, row: print(f"plan {i}/{n} {row['plan']!r}: "
                                                        f"{row.get('wall_s', 0):.1f} s",
                                                        flush=True))
    print(format_rows(rows))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--mts", action="store_true", help="MTS plans through avimd compare")
    parser.add_argument("--duration", type=float, default=4.0, help="ps per plan (--mts)")
    parser.add_argument("--starts", type=int, default=None,
                        help="independent starts per plan (--mts)")
    parser.add_argument("--only", nargs="*", default=None, help="plans by name (--mts)")
    parser.add_argument("--threads", type=int, default=1,
                        help="threads of both codes (avimd: threads=True above 1)")
    args = parser.parse_args()
    if args.mts:
        mts(args.duration, args.starts, args.only)
        return
    top, pos = peptide()
    for name, xmls in FORMS:
        system = app.ForceField(*xmls).createSystem(top)
        atoms, subs = from_openmm(system, pos, 1.0, topology=top)
        gb = next(s.potential for s in subs if s.name == name)
        if THREADS > 1:
            gb = type(gb)(**dict(gb.parameters(), threads=True))
        x = np.ascontiguousarray(atoms.positions)
        box = np.zeros(3)
        idx, params, iw, fw = gb.kernel_arrays(np.arange(len(x)), x, box)
        forces = np.zeros_like(x)
        gb.kernel(x, box, idx, params, iw, fw, forces)  # compiled (or loaded) here
        group = next(k for k, f in enumerate(system.getForces()) if type(f).__name__ == name)
        for k, f in enumerate(system.getForces()):
            f.setForceGroup(k)
        ctx = openmm.Context(system, openmm.VerletIntegrator(1e-3),
                             openmm.Platform.getPlatformByName("CPU"), {"Threads": str(THREADS)})
        ctx.setPositions(pos)
        ctx.getState(getForces=True, groups={group})
        ours, theirs = [], []
        for _ in range(args.rounds):
            forces[:] = 0.0
            t0 = time.perf_counter()
            gb.kernel(x, box, idx, params, iw, fw, forces)
            t1 = time.perf_counter()
            ctx.getState(getForces=True, groups={group})
            t2 = time.perf_counter()
            ours.append(1e3 * (t1 - t0))
            theirs.append(1e3 * (t2 - t1))
        ratio = np.array(ours) / np.array(theirs)
        print(f"{name} ({xmls[1]}), {len(x)} atoms, {THREADS} thread{'s' * (THREADS > 1)}, "
              f"{args.rounds} rounds: avimd "
              f"{min(ours):.2f} ms best, {np.median(ours):.2f} median; OpenMM CPU "
              f"{min(theirs):.2f} best, {np.median(theirs):.2f} median; ratio "
              f"{np.median(ratio):.2f} median ({ratio.min():.2f}-{ratio.max():.2f})")


if __name__ == "__main__":
    main()
