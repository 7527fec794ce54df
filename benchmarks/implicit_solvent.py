"""Generalized Born implicit solvent: avimd's kernel against OpenMM's CPU platform, one thread.

The villin peptide of OpenMM's test.pdb without water and ions (582 atoms), no cutoff, in three
forms: amber99sb + amber99_obc.xml (OpenMM's GBSAOBCForce, its hand-optimised single-precision
kernel), amber14-all + implicit/obc2.xml and + implicit/gbn2.xml (CustomGBForce, OpenMM's
generic path; GBn2 adds the neck integrals). Each
round times one force evaluation of the GB part alone, avimd's and OpenMM's alternating (the
machine's speed drifts); the best and median of the rounds and the ratio per round.

    python benchmarks/implicit_solvent.py [--rounds 15]
"""

import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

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


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args()
    top, pos = peptide()
    for name, xmls in FORMS:
        system = app.ForceField(*xmls).createSystem(top)
        atoms, subs = from_openmm(system, pos, 1.0, topology=top)
        gb = next(s.potential for s in subs if s.name == name)
        x = np.ascontiguousarray(atoms.positions)
        box = np.zeros(3)
        idx, params, iw, fw = gb.kernel_arrays(np.arange(len(x)), x, box)
        forces = np.zeros_like(x)
        gb.kernel(x, box, idx, params, iw, fw, forces)  # compiled (or loaded) here
        group = next(k for k, f in enumerate(system.getForces()) if type(f).__name__ == name)
        for k, f in enumerate(system.getForces()):
            f.setForceGroup(k)
        ctx = openmm.Context(system, openmm.VerletIntegrator(1e-3),
                             openmm.Platform.getPlatformByName("CPU"), {"Threads": "1"})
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
        print(f"{name} ({xmls[1]}), {len(x)} atoms, {args.rounds} rounds: avimd "
              f"{min(ours):.2f} ms best, {np.median(ours):.2f} median; OpenMM CPU "
              f"{min(theirs):.2f} best, {np.median(theirs):.2f} median; ratio "
              f"{np.median(ratio):.2f} median ({ratio.min():.2f}-{ratio.max():.2f})")


if __name__ == "__main__":
    main()
