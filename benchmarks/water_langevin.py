"""MTS Langevin on flexible water: OpenMM's MTSLangevinIntegrator against avimd plans with the
thermostat as a subsystem of its own.

SPC/Fw water (``avimd.build.water_box``, periodic), bonds and angles fast, LJ + DSF Coulomb
(cutoff 9 Å, alpha 0.2 / Å) slow, 300 K, friction 1/ps. OpenMM gets the same potential:
``HarmonicBondForce``, ``HarmonicAngleForce`` and a ``CustomNonbondedForce`` with avimd's DSF
and shifted LJ expression (1-2 and 1-3 pairs excluded; the DSF self term, a constant, is added
to its energy). Every run starts from the same state, equilibrated here first.

Plans (steps in fs; evaluations per ps in brackets in the table):

* OpenMM ``MTSLangevinIntegrator(300 K, 1/ps, 2 fs, [(nonbonded, 1), (bonded, 8)])``
  (BAOAB-RESPA, CPU platform, one thread);
* avimd reference: bonds 0.25, angles 0.25, nonbonded 0.5, Langevin 0.5 (four times the
  nested plan's non-bonded evaluations: the averages of small steps, which every plan's bias is
  measured against);
* avimd nested: bonds 0.25, angles 0.25, nonbonded 2, Langevin 2 at phase 1/2;
* avimd AVI: bonds 0.25, angles 0.3, nonbonded 2.25, Langevin 2.25 (11% fewer non-bonded
  evaluations), and bonds 0.25, angles 0.375, nonbonded 2.5, Langevin 2.5 (20% fewer): not
  nested (the angle step divides neither the bond's multiple nor the non-bonded step);
* avimd AVI 0.3/0.45/2: the nested plan's non-bonded step, the bonded steps not dividing it
  (bonds 0.3, angles 0.45; 17% and 44% fewer bonded evaluations);
* avimd nested split: bonds 0.25, angles 0.25, the non-bonded part split by molecule at
  4-5.5 Å, near 2 and far 4, Langevin 2 (r-RESPA's own distance split);
* avimd AVI split: bonds 0.25, angles 0.25 or 0.375, the non-bonded part split by molecule at
  4-5.5 Å, near 2 and far 2.5, 3 or 3.5 with Langevin 2, or near 1.5 and far 3 with Langevin
  1.5 (the far step not a multiple of the near one).

Printed per plan: wall time of the sampled part, mean temperature (of the synchronized
velocities, and "T bath" of the velocities the thermostat leaves, ``thermostat_temperature``:
BAOAB's midpoint ones, which LangevinMiddle reports), mean and standard deviation
of the potential energy per molecule (standard errors from 10 blocks), its difference from the
reference plan's (with ``--middle-fs``, OpenMM's) in combined standard errors, and the RMS
difference of the O-O g(r) (0-8.5 Å, 0.1 Å bins) from OpenMM's (from the reference plan's
without OpenMM). ``--json PATH`` also writes the rows.

    python benchmarks/water_langevin.py [--molecules 216] [--ps 20] [--no-openmm]
                                        [--plans WORD...] [--json PATH]
    python benchmarks/water_langevin.py --middle-fs 1 --molecules 64 --cutoff 6 --ps 40

With ``--middle-fs H`` it runs one plan instead, every force and Langevin on the one step H, the
BAOAB of OpenMM's ``LangevinMiddleIntegrator``, against that integrator at the same state point
(the same stationary distribution, the same step's bias: the averages must agree).

OpenMM has no DSF Coulomb: its CustomNonbondedForce (a compiled expression with erfc) on the CPU
platform is far slower than its native NonbondedForce, so its wall time here says nothing about
OpenMM's speed on its own force field; the averages are what this comparison is for.
"""

import argparse
import json
import math
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from ase import units  # noqa: E402

from avimd import Langevin, Simulation  # noqa: E402
from avimd.build import water_box, water_subsystems  # noqa: E402
from avimd.units import KJ_PER_MOL, PS  # noqa: E402

AMU = units._amu * units._Nav * 1e3  # g/mol per amu with ASE's constants
EV = 1.0 / KJ_PER_MOL  # kJ/mol per eV
CUTOFF, ALPHA, TEMP, FRICTION_PS = 9.0, 0.2, 300.0, 1.0  # --cutoff replaces CUTOFF
BINS = np.arange(0.0, 8.55, 0.1)


def gr_oo(frames, box, oxygens):
    """O-O radial distribution function of the frames (minimum image, cubic box)."""
    hist = np.zeros(len(BINS) - 1)
    n = len(oxygens)
    for x in frames:
        o = x[oxygens]
        d = o[:, None, :] - o[None, :, :]
        d -= box * np.rint(d / box)
        r = np.sqrt((d * d).sum(-1))[np.triu_indices(n, 1)]
        hist += np.histogram(r, BINS)[0]
    shell = 4.0 / 3.0 * math.pi * (BINS[1:] ** 3 - BINS[:-1] ** 3)
    ideal = shell * (n / box ** 3) * n / 2 * len(frames)
    return hist / ideal


def block_se(x, n_blocks=10):
    blocks = np.array([b.mean() for b in np.array_split(np.asarray(x), n_blocks)])
    return float(blocks.std(ddof=1) / math.sqrt(n_blocks))


def avimd_plan(atoms, dt_fs, thermostat_fs, duration_ps, every_fs, seed=1):
    """One avimd plan; ``dt_fs`` with ``near`` and ``far`` steps splits the non-bonded part by
    molecule at 4.0-5.5 Å (r-RESPA's distance split, :class:`potentials.NonBonded`)."""
    split = {"split": (4.0, 5.5), "split_by": "molecule"} if "near" in dt_fs else {}
    subs = water_subsystems(atoms, {k: h * units.fs for k, h in dt_fs.items()}, cutoff=CUTOFF,
                            alpha=ALPHA, **split)
    subs.append(Langevin(TEMP, FRICTION_PS / PS, thermostat_fs * units.fs, seed=seed,
                         name="thermostat"))
    sim = Simulation(atoms, subs)
    sim.run(0.0)
    n_mol = len(atoms) // 3
    ts, pes, frames, mids = [], [], [], []
    wall = 0.0
    for _ in range(int(round(duration_ps * 1000 / every_fs))):
        t0 = time.perf_counter()
        sim.run(every_fs * units.fs)
        wall += time.perf_counter() - t0
        ts.append(sim.temperature())
        mids.append(sim.thermostat_temperature())
        pes.append(sim.potential_energy() / n_mol)
        frames.append(sim.get_positions())
    evals = {k: v / duration_ps for k, v in sim.force_evaluations.items()}
    return wall, np.array(ts), np.array(pes), frames, evals, np.array(mids)


def openmm_system(atoms):
    import openmm

    from potentials import COULOMB

    q = atoms.get_initial_charges()
    system = openmm.System()
    system.setDefaultPeriodicBoxVectors(*(np.diag(atoms.cell.lengths()) / 10))
    for m in atoms.get_masses():
        system.addParticle(m * AMU)
    subs = water_subsystems(atoms, {"bonds": 1.0, "angles": 1.0, "nonbonded": 1.0},
                            cutoff=CUTOFF, alpha=ALPHA)
    par = {s.name: s.potential.parameters() for s in subs}
    bp, ap, nb = par["bonds"], par["angles"], par["nonbonded"]
    bonds = openmm.HarmonicBondForce()
    kb = np.broadcast_to(bp["k"], (len(bp["pairs"]),))
    r0 = np.broadcast_to(bp["r0"], (len(bp["pairs"]),))
    for (i, j), k, r in zip(bp["pairs"], kb, r0):
        bonds.addBond(int(i), int(j), r / 10, k * EV * 100)
    angles = openmm.HarmonicAngleForce()
    ka = np.broadcast_to(ap["k"], (len(ap["triples"]),))
    th = np.broadcast_to(ap["theta0"], (len(ap["triples"]),))
    for (i, j, k), kk, t in zip(ap["triples"], ka, th):
        angles.addAngle(int(i), int(j), int(k), t, kk * EV)
    ke = COULOMB * EV / 10  # kJ/mol nm / e^2
    rc, a = CUTOFF / 10, ALPHA * 10
    e_shift = math.erfc(a * rc) / rc
    f_shift = math.erfc(a * rc) / rc ** 2 + 2 * a / math.sqrt(math.pi) * math.exp(
        -a * a * rc * rc) / rc
    expr = (f"4*eps*((sig/r)^12-(sig/r)^6-(sig/{rc})^12+(sig/{rc})^6)"
            f"+{ke}*q1*q2*(erfc({a}*r)/r-{e_shift}+{f_shift}*(r-{rc}));"
            "eps=sqrt(eps1*eps2); sig=0.5*(sig1+sig2)")
    pair = openmm.CustomNonbondedForce(expr)
    for name in ("q", "eps", "sig"):
        pair.addPerParticleParameter(name)
    eps = np.broadcast_to(nb["epsilon"], (len(atoms),))
    sig = np.broadcast_to(nb["sigma"], (len(atoms),))
    for qi, ei, si in zip(q, eps, sig):
        pair.addParticle([qi, ei * EV, si / 10])
    for i, j in nb["exclusions"]:
        pair.addExclusion(int(i), int(j))
    pair.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffPeriodic)
    pair.setCutoffDistance(rc)
    self_energy = -(0.5 * math.erfc(ALPHA * CUTOFF) / CUTOFF + ALPHA / math.sqrt(math.pi)) * \
        COULOMB * float((q * q).sum())  # eV, the DSF self term avimd includes
    pair.setForceGroup(0)
    bonds.setForceGroup(1)
    angles.setForceGroup(1)
    for f in (pair, bonds, angles):
        system.addForce(f)
    return system, self_energy


def openmm_plan(atoms, duration_ps, every_fs, seed=2, middle_fs=None):
    """OpenMM's MTSLangevinIntegrator (2 fs, bonded forces 8 times per step), or with
    ``middle_fs`` its LangevinMiddleIntegrator on that one step."""
    import openmm
    from openmm.mtsintegrator import MTSLangevinIntegrator

    system, self_energy = openmm_system(atoms)
    if middle_fs is None:
        integ = MTSLangevinIntegrator(TEMP, FRICTION_PS, 0.002, [(0, 1), (1, 8)])
        step_fs = 2.0
    else:
        integ = openmm.LangevinMiddleIntegrator(TEMP, FRICTION_PS, middle_fs / 1000)
        step_fs = middle_fs
    integ.setRandomNumberSeed(seed)
    ctx = openmm.Context(system, integ, openmm.Platform.getPlatformByName("CPU"),
                         {"Threads": "1"})
    ctx.setPositions(atoms.positions / 10)
    ctx.setVelocities(atoms.get_velocities() / 10 * PS)
    kj = openmm.unit.kilojoule_per_mole
    e_peer = ctx.getState(getEnergy=True).getPotentialEnergy().value_in_unit(kj) / EV + \
        self_energy
    ours = Simulation(atoms, water_subsystems(atoms, 1.0, cutoff=CUTOFF, alpha=ALPHA))
    print(f"the same potential: at the start avimd {ours.potential_energy():.6f} eV, OpenMM "
          f"{e_peer:.6f} eV (relative difference {e_peer / ours.potential_energy() - 1:.1e}, "
          "OpenMM's CPU platform sums in single precision)")
    n_mol = len(atoms) // 3
    per = int(round(every_fs / step_fs))
    ts, pes, frames = [], [], []
    wall = 0.0
    for _ in range(int(round(duration_ps * 1000 / every_fs))):
        t0 = time.perf_counter()
        integ.step(per)
        st = ctx.getState(getEnergy=True, getPositions=True)
        wall += time.perf_counter() - t0
        ts.append(2 * st.getKineticEnergy().value_in_unit(kj) / EV /
                  (3 * len(atoms) * units.kB))
        pes.append((st.getPotentialEnergy().value_in_unit(kj) / EV + self_energy) / n_mol)
        frames.append(np.array(st.getPositions(asNumpy=True)._value) * 10)
    per_ps = 1000.0 / step_fs
    evals = {"nonbonded": per_ps, "bonds+angles": per_ps * (8 if middle_fs is None else 1)}
    # LangevinMiddle's velocities are the ones its O step leaves (thermostat_temperature's)
    return wall, np.array(ts), np.array(pes), frames, evals, \
        None if middle_fs is None else np.array(ts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--molecules", type=int, default=216)
    ap.add_argument("--ps", type=float, default=20.0, help="sampled time per plan [ps]")
    ap.add_argument("--equil-ps", type=float, default=10.0)
    ap.add_argument("--every-fs", type=float, default=20.0)
    ap.add_argument("--cutoff", type=float, default=9.0, help="[Å] (a small box needs less)")
    ap.add_argument("--plans", nargs="+", metavar="WORD",
                    help="only the avimd plans whose names contain one of these words")
    ap.add_argument("--middle-fs", type=float, metavar="H",
                    help="instead of the MTS plans: every force and Langevin on one step H "
                         "[fs] against OpenMM's LangevinMiddleIntegrator (both BAOAB)")
    ap.add_argument("--json", metavar="PATH", help="also write the table's rows to PATH")
    ap.add_argument("--no-openmm", action="store_true",
                    help="avimd plans only (the g(r) reference is then the reference plan)")
    args = ap.parse_args()
    global CUTOFF
    CUTOFF = args.cutoff
    atoms = water_box(args.molecules, seed=0)
    box = atoms.cell.lengths()[0]
    oxygens = np.flatnonzero(atoms.get_atomic_numbers() == 8)
    # a common, equilibrated start: small steps and a strong thermostat, then the plans
    start = atoms.copy()
    subs = water_subsystems(start, 0.25 * units.fs, cutoff=CUTOFF, alpha=ALPHA)
    sim = Simulation(start, subs + [Langevin(TEMP, 10.0 / PS, 0.25 * units.fs, seed=9)])
    sim.run(args.equil_ps * PS)
    start = sim.get_atoms()
    start.calc = None
    print(f"SPC/Fw water, {args.molecules} molecules, box {box:.3f} Å, {TEMP:g} K, friction "
          f"{FRICTION_PS:g}/ps, cutoff {CUTOFF:g} Å (DSF alpha {ALPHA:g}/Å); {args.ps:g} ps "
          f"sampled every {args.every_fs:g} fs per plan after {args.equil_ps:g} ps of common "
          "equilibration")
    rows = []
    middle = args.middle_fs
    try:
        if not args.no_openmm:
            wall, ts, pes, frames, evals, mids = openmm_plan(start, args.ps, args.every_fs,
                                                             middle_fs=middle)
            name = "OpenMM MTSLangevin 2/0.25" if middle is None else \
                f"OpenMM LangevinMiddle {middle:g}"
            rows.append((name, wall, ts, pes, frames, evals, mids))
    except ImportError:
        print("(openmm is not installed: its row is left out)")
    plans = [("avimd reference 0.25/0.25/0.5, Langevin 0.5",
              {"bonds": 0.25, "angles": 0.25, "nonbonded": 0.5}, 0.5),
             ("avimd nested 0.25/0.25/2, Langevin 2",
              {"bonds": 0.25, "angles": 0.25, "nonbonded": 2.0}, 2.0),
             ("avimd AVI 0.25/0.3/2.25, Langevin 2.25",
              {"bonds": 0.25, "angles": 0.3, "nonbonded": 2.25}, 2.25),
             ("avimd AVI 0.25/0.375/2.5, Langevin 2.5",
              {"bonds": 0.25, "angles": 0.375, "nonbonded": 2.5}, 2.5),
             ("avimd AVI 0.3/0.45/2, Langevin 2",
              {"bonds": 0.3, "angles": 0.45, "nonbonded": 2.0}, 2.0),
             ("avimd nested split 0.25/0.25/near 2/far 4",
              {"bonds": 0.25, "angles": 0.25, "near": 2.0, "far": 4.0}, 2.0),
             ("avimd AVI split 0.25/0.25/near 2/far 3",
              {"bonds": 0.25, "angles": 0.25, "near": 2.0, "far": 3.0}, 2.0),
             ("avimd AVI split 0.25/0.25/near 2/far 3.5",
              {"bonds": 0.25, "angles": 0.25, "near": 2.0, "far": 3.5}, 2.0),
             ("avimd AVI split 0.25/0.375/near 2/far 2.5",
              {"bonds": 0.25, "angles": 0.375, "near": 2.0, "far": 2.5}, 2.0),
             ("avimd AVI split 0.25/0.375/near 2/far 3",
              {"bonds": 0.25, "angles": 0.375, "near": 2.0, "far": 3.0}, 2.0),
             ("avimd AVI split 0.25/0.375/near 2/far 3.5",
              {"bonds": 0.25, "angles": 0.375, "near": 2.0, "far": 3.5}, 2.0),
             ("avimd AVI split 0.25/0.375/near 1.5/far 3",
              {"bonds": 0.25, "angles": 0.375, "near": 1.5, "far": 3.0}, 1.5)]
    if args.plans:
        plans = [p for p in plans if any(word in p[0] for word in args.plans)]
    if middle is not None:  # one step for every force, Langevin at its middle: BAOAB
        plans = [(f"avimd one step {middle:g}, Langevin {middle:g}",
                  dict.fromkeys(("bonds", "angles", "nonbonded"), middle), middle)]
    for name, dt, th in plans:
        rows.append((name, *avimd_plan(start, dt, th, args.ps, args.every_fs)))
    ref = gr_oo(rows[0][4], box, oxygens)
    # the bias of <PE> against the small-step plan, or with --middle-fs against OpenMM's
    small = [r for r in rows if "reference" in r[0] or (middle is not None and "OpenMM" in r[0])]
    pe_ref = (small[0][3].mean(), block_se(small[0][3])) if small else None
    print(f"{'plan':<44} {'wall s':>7} {'T [K]':>15} {'T bath [K]':>15} "
          f"{'<PE> [eV/molecule]':>22} {'std PE':>8} {'vs ref [sigma]':>14} "
          f"{'g(r) RMS diff':>13}  evaluations per ps")
    table = []
    for name, wall, ts, pes, frames, evals, mids in rows:
        g = gr_oo(frames, box, oxygens)
        diff = float(np.sqrt(np.mean((g - ref) ** 2)))
        ev = ", ".join(f"{k} {v:.0f}" for k, v in evals.items() if k != "thermostat")
        bias = "-"
        if pe_ref is not None:
            d = pes.mean() - pe_ref[0]
            bias = f"{d:+.5f} ({d / math.hypot(block_se(pes), pe_ref[1]):+.1f})"
        bath = "-" if mids is None else f"{mids.mean():8.2f} +- {block_se(mids):4.2f}"
        print(f"{name:<44} {wall:7.1f} {ts.mean():8.2f} +- {block_se(ts):4.2f} {bath:>15} "
              f"{pes.mean():12.5f} +- {block_se(pes):.5f} {pes.std():8.5f} {bias:>18} "
              f"{diff:13.4f}  {ev}")
        table.append({"plan": name, "wall_s": wall, "T_K": ts.mean(), "T_se": block_se(ts),
                      "T_bath_K": None if mids is None else mids.mean(),
                      "T_bath_se": None if mids is None else block_se(mids),
                      "pe": pes.mean(), "pe_se": block_se(pes), "pe_std": pes.std(),
                      "gr_rms_diff": diff, "evaluations_per_ps": evals})
    if args.json:
        with open(args.json, "w") as f:
            json.dump(table, f, indent=1)


if __name__ == "__main__":
    main()
