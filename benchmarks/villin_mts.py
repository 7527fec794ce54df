"""MTS plans on a real force field: the villin headpiece in water (8,867 atoms, amber14-all +
amber14/tip3pfb, PME 0.9 nm, H bonds constrained, rigid water), velocity Verlet against nested
plans as OpenMM's MTSIntegrator splits them (the reciprocal part slow) and non-nested AVI plans,
through ``avimd compare``; then the nested plan 2/4 fs run by OpenMM's CPU platform
(``MTSIntegrator(4 fs, [(reciprocal, 1), (rest, 2)])``, mixed precision, one thread) from the
same positions, sampled the same way, as one more row.

    pip install ".[bench]"
    python benchmarks/villin_mts.py [--duration 1.0] [--repeat 1] [--split]

``--split`` runs the plans with the direct part split at 5-7 Å (``direct_split``): near (with
the exceptions) / far steps, r-RESPA's distance split, nested and not.

``--auto`` runs automatic plans (``avimd.auto_steps``: every compiled part ``dt="auto"`` at
T/N, the slower ones by force balance with the fastest they touch; the reciprocal part, a
Python potential, on a given step) beside the nested plans of the same direct step, all
sampled every 4 fs, a sync point of none of them (the same estimator for every row), and
prints each automatic plan's lead over the nested front at its fluctuation.

``--starts N`` runs each plan from N independent starts (seeds 1..N) and combines them
(``compare(..., starts=...)``): errors from the spread between the starts.

Accuracy is the standard deviation of the total energy at the sample times (every plan's sync
points); cost the wall time of the integration. One thread.
"""

import argparse
import os
import time

parser = argparse.ArgumentParser()
parser.add_argument("--duration", type=float, default=1.0, help="ps per plan")
parser.add_argument("--repeat", type=int, default=1)
parser.add_argument("--only", nargs="*", default=None)
parser.add_argument("--auto", action="store_true",
                    help="automatic plans beside the nested plans of the same direct steps")
parser.add_argument("--starts", type=int, default=None, metavar="N",
                    help="each plan from N independent starts (velocities drawn anew at 300 K "
                         "with seeds 1..N): std E and drift with errors from their spread")
parser.add_argument("--split", action="store_true",
                    help="the direct part split at 5-7 Å into near and far subsystems "
                         "(plans with near/far steps)")
args = parser.parse_args()
os.environ["NUMBA_NUM_THREADS"] = "1"
os.environ["OMP_NUM_THREADS"] = "1"

import numpy as np  # noqa: E402
import openmm  # noqa: E402
from openmm import app  # noqa: E402
from openmm import unit as u  # noqa: E402

from avimd.compare import compare, dominated, format_rows, plan_kind  # noqa: E402
from avimd.config import Config  # noqa: E402

PDB = os.path.join(os.path.dirname(openmm.__file__), "app", "data", "test.pdb")
BONDED = ("HarmonicBondForce", "HarmonicAngleForce", "PeriodicTorsionForce")
DIRECT = ("NonbondedForce.direct", "NonbondedForce.exceptions")
RECIP = "NonbondedForce.reciprocal"


def plan(name, bonded, direct, recip, sample=None, far=None):
    """Steps [fs] of the bonded terms, the direct part (its near part under --split, with
    the exceptions), the far part (--split) and the reciprocal part."""
    if far is None:
        steps = {**{k: bonded for k in BONDED}, **{k: direct for k in DIRECT}, RECIP: recip}
    else:
        steps = {**{k: bonded for k in BONDED}, "NonbondedForce.direct.near": direct,
                 "NonbondedForce.exceptions": direct, "NonbondedForce.direct.far": far,
                 "NonbondedForce.direct.exclusions": direct, RECIP: recip}
    out = {"name": name, "dt_fs": steps}
    if sample is not None:
        out["sample_fs"] = sample
    return out


PLANS = [
    plan("VV 1", 1.0, 1.0, 1.0),
    plan("VV 2", 2.0, 2.0, 2.0),
    plan("RESPA 2/4 (OpenMM split)", 2.0, 2.0, 4.0),
    plan("RESPA 2/6", 2.0, 2.0, 6.0, sample=12.0),
    plan("RESPA 1/2/4", 1.0, 2.0, 4.0),
    plan("RESPA 1/2/6", 1.0, 2.0, 6.0, sample=12.0),
    plan("VV 2.5", 2.5, 2.5, 2.5, sample=5.0),
    plan("RESPA 2.5/5", 2.5, 2.5, 5.0, sample=5.0),
    plan("RESPA 1.25/2.5/5", 1.25, 2.5, 5.0, sample=5.0),
    plan("AVI 2/5", 2.0, 2.0, 5.0, sample=20.0),
    plan("AVI 1.5/2.5/5", 1.5, 2.5, 5.0, sample=15.0),
    plan("AVI 2/2.5/5", 2.0, 2.5, 5.0, sample=10.0),
]
SPLIT_PLANS = [
    plan("VV 2 (split)", 2.0, 2.0, 2.0, far=2.0),
    plan("RESPA 2/4/4", 2.0, 2.0, 4.0, far=4.0),
    plan("RESPA 2/4/8", 2.0, 2.0, 8.0, far=4.0, sample=8.0),
    plan("RESPA 1/2/4/4", 1.0, 2.0, 4.0, far=4.0),
    plan("AVI 2/5/5", 2.0, 2.0, 5.0, far=5.0, sample=10.0),
    plan("AVI 2/2.5/5/5", 2.0, 2.5, 5.0, far=5.0, sample=10.0),
    plan("AVI 1.5/2.5/5/7.5", 1.5, 2.5, 7.5, far=5.0, sample=15.0),
]
SAMPLE_FS = 4.0


def auto_plan(per, recip):
    """Every compiled part automatic at T/per, the reciprocal part on ``recip`` fs."""
    steps = {**{k: "auto" for k in BONDED + DIRECT}, RECIP: recip}
    return {"name": f"auto T/{per:g}, reciprocal {recip:g}", "dt_fs": steps,
            "steps_per_period": per, "sample_fs": SAMPLE_FS}


AUTO_PLANS = [  # sampled every 4 fs: between the sync points of each
    plan("RESPA 1.25/2.5/5 (sampled 4)", 1.25, 2.5, 5.0, sample=SAMPLE_FS),
    # the nested rival that, as the automatic plans do, puts the exceptions (the 1-4 pairs)
    # on the bonded terms' inner step rather than on the direct part's
    {**plan("RESPA 1.25/2.5/5, exceptions 1.25", 1.25, 2.5, 5.0, sample=SAMPLE_FS),
     "dt_fs": {**plan("", 1.25, 2.5, 5.0)["dt_fs"], "NonbondedForce.exceptions": 1.25}},
    auto_plan(22.8, 5.0),  # its direct step 2.5 fs
    # a shorter direct step, so that the nested plans bracket the automatic plan's fluctuation
    {**plan("RESPA 1.15/2.3/4.6, exceptions 1.15", 1.15, 2.3, 4.6, sample=SAMPLE_FS),
     "dt_fs": {**plan("", 1.15, 2.3, 4.6)["dt_fs"], "NonbondedForce.exceptions": 1.15}},
    plan("RESPA .95/2.85/5.7 (sampled 4)", 0.95, 2.85, 5.7, sample=SAMPLE_FS),
    auto_plan(20, 5.69),  # its direct step 2.85 fs
]
CONFIG = f"""
[system]
openmm = {{ pdb = "{PDB}", forcefield = ["amber14-all.xml", "amber14/tip3pfb.xml"], \
nonbonded = "PME", cutoff_nm = 0.9, constraints = "HBonds", rigid_water = true, dt_fs = 2.0 }}
[velocities]
temperature_K = 300.0
seed = 1
zero_momentum = true
"""


def _scaled_cost(cost, std, to_std):
    """A plan's cost scaled to fluctuation ``to_std`` along its own step: std E grows as h^2
    for these second-order splittings and the cost as 1/h, so the cost goes as std E^(-1/2)."""
    return cost * (std / to_std) ** 0.5


def nested_front_leads(rows, cost="wall_s"):
    """Each non-nested plan (:func:`avimd.compare.plan_kind` "AVI": here the automatic ones)
    against the nested (and VV) plans at equal fluctuation, by ``cost`` (``"wall_s"`` or
    ``"model_s"``): the cheapest nested plan's cost scaled to the plan's std E
    (:func:`_scaled_cost`) over the plan's own (> 1: the non-nested plan is cheaper), and the
    range that one standard error of either std E gives (their errors are
    the spread between starts under ``--starts``); where two nested plans on their front
    bracket the plan's std E, also the front interpolated there (:func:`_bracket`), which
    needs no exponent. Also the exponent the nested plans give themselves (log cost against
    log std E between the two most different), to set beside the -1/2 used."""
    nested = [r for r in rows if plan_kind(r) in ("nested", "VV")]
    lines = [f"by {cost}: nested plans (cost, std E eV): " + "; ".join(
        f"{r['plan']} {r[cost]:.2f} {r['energy_std']:.3e}" for r in nested)]
    if len(nested) >= 2:
        a = min(nested, key=lambda r: r["energy_std"])
        b = max(nested, key=lambda r: r["energy_std"])
        lines.append(f"  their exponent d log cost / d log std E ({a['plan']} to {b['plan']}): "
                     f"{np.log(b[cost] / a[cost]) / np.log(b['energy_std'] / a['energy_std']):.2f}"
                     " (-0.5 used)")
    for r in rows:
        if plan_kind(r) != "AVI" or not nested:
            continue
        s, e = r["energy_std"], r["energy_std_error"]
        rival = min(nested, key=lambda n: _scaled_cost(n[cost], n["energy_std"], s))
        sn, en = rival["energy_std"], rival["energy_std_error"]
        ratios = [_scaled_cost(rival[cost], sn + dn, s + da) / r[cost]
                  for dn in (-en, 0.0, en) for da in (-e, 0.0, e)]
        lines.append(f"  {r['plan']}: std E {s:.3e} +- {e:.1e}; the cheapest nested plan at "
                     f"that fluctuation ({rival['plan']}, {sn:.3e} +- {en:.1e}, scaled) costs "
                     f"{ratios[4]:.2f}x its {cost} ({min(ratios):.2f}-{max(ratios):.2f}x over "
                     "+-1 standard error of either)")
        between = _bracket(nested, s, cost)
        if between is not None:
            lo, hi, c = between
            lines.append(f"    the nested front between {lo['plan']} and {hi['plan']}, "
                         "interpolated (log cost against log std E) to its std E: "
                         f"{c / r[cost]:.2f}x")
    return "\n".join(lines)


def _bracket(nested, std, cost):
    """``(steadier, less steady, cost at std)`` of the nested front (no plan both cheaper and
    steadier) where two of its plans bracket fluctuation ``std``: the nearest pair, the cost
    interpolated linearly in log cost against log std E; None where none bracket it."""
    front = sorted((n for n in nested if not dominated(n, nested, cost)),
                   key=lambda n: n["energy_std"])
    for a, b in zip(front, front[1:]):
        if a["energy_std"] <= std <= b["energy_std"]:
            w = np.log(std / a["energy_std"]) / np.log(b["energy_std"] / a["energy_std"])
            return a, b, float(np.exp((1 - w) * np.log(a[cost]) + w * np.log(b[cost])))
    return None


def with_model_cost(rows, cfg, rounds=3):
    """Each row with ``model_s``: its evaluations times each part's time of one evaluation
    (``benchmarks/part_times.py``, the median of ``rounds`` rounds of five, measured here on
    the start's positions; :func:`avimd.plan_search.model_cost`). Free of the machine's drift
    between the plans' runs; leaves out the loop, the constraints and the list builds. Also
    returns the per-part seconds."""
    from part_times import evaluation_seconds

    from avimd import Simulation
    from avimd.compare import plan_system
    from avimd.plan_search import model_cost

    _, atoms, names, subs = plan_system(cfg.data, PLANS[1], cfg.source, str(cfg.base.resolve()))
    sim = Simulation(atoms, subs)
    x, box = sim.get_positions(), sim.box
    evaluation_seconds(sim.subsystems, names, x, box, repeats=1)  # compile, size the lists
    runs = [evaluation_seconds(sim.subsystems, names, x, box, repeats=5) for _ in range(rounds)]
    seconds = {n: float(np.median([r[n] for r in runs])) for n in names}
    return [{**r, "model_s": model_cost(r, seconds)} for r in rows], seconds


def openmm_mts_row(duration_ps, sample_fs):
    """The nested plan 2/4 fs by OpenMM's MTSIntegrator, CPU platform, one thread, from the
    same positions (and velocities drawn at 300 K by avimd's config, converted)."""
    from avimd.forcefield import KJ_PER_MOL

    cfg = Config.from_string(CONFIG)
    atoms, _, _ = cfg.build_atoms()
    cfg.velocities(atoms)
    pdb = app.PDBFile(PDB)
    ff = app.ForceField("amber14-all.xml", "amber14/tip3pfb.xml")
    system = ff.createSystem(pdb.topology, nonbondedMethod=app.PME,
                             nonbondedCutoff=0.9 * u.nanometer, constraints=app.HBonds,
                             rigidWater=True)
    for k in reversed(range(system.getNumForces())):
        force = system.getForce(k)
        if isinstance(force, openmm.CMMotionRemover):
            system.removeForce(k)
        elif isinstance(force, openmm.NonbondedForce):
            force.setReciprocalSpaceForceGroup(1)
    integrator = openmm.MTSIntegrator(4 * u.femtoseconds, [(1, 1), (0, 2)])
    ctx = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("CPU"),
                         {"Threads": "1"})
    ctx.setPositions(pdb.positions)
    ctx.applyConstraints(1e-10)
    from ase import units

    ctx.setVelocities(atoms.get_velocities() / 10 * 1000 * units.fs)  # Å/ASE-time -> nm/ps
    ctx.applyVelocityConstraints(1e-10)
    n = int(round(duration_ps * 1000 / sample_fs))
    per = int(round(sample_fs / 4.0))
    energies = []

    def total():
        s = ctx.getState(getEnergy=True)
        return (s.getPotentialEnergy() + s.getKineticEnergy()).value_in_unit(
            u.kilojoule_per_mole) * KJ_PER_MOL

    energies.append(total())
    wall = 0.0
    for _ in range(n):
        t0 = time.perf_counter()
        integrator.step(per)
        ctx.getState()  # waits
        wall += time.perf_counter() - t0
        energies.append(total())
    e = np.array(energies)
    t = np.arange(len(e)) * sample_fs * 1e-6  # ns
    return {"plan": "OpenMM CPU MTS 2/4", "wall_s": wall, "energy_std": float(e.std()),
            "energy_std_per_atom": float(e.std() / len(atoms)),
            "drift_per_ns": float(np.polyfit(t, e, 1)[0]), "n_samples": len(e)}


if __name__ == "__main__":
    chosen = SPLIT_PLANS if args.split else AUTO_PLANS if args.auto else PLANS
    plans = [p for p in chosen if args.only is None or p["name"] in args.only]
    split = "rigid_water = true, direct_split = [5.0, 7.0],"
    text = CONFIG.replace("rigid_water = true,", split) if args.split else CONFIG
    cfg = Config.from_string(text)

    def progress(i, n, row):
        steps = "/".join(f"{v:.3g}" for v in row["dt_fs"].values())
        print(f"  plan {i}/{n} {row['plan']}: wall {row['wall_s']:.1f} s, std E "
              f"{row['energy_std']:.3e} +- {row['energy_std_error']:.1e} eV, steps {steps} "
              f"({'/'.join(row['dt_fs'])})", flush=True)

    starts = None if args.starts is None else list(range(1, args.starts + 1))
    rows = compare(cfg, plans=plans, duration_ps=args.duration, sample_fs=SAMPLE_FS,
                   repeat=args.repeat, progress=progress, starts=starts)
    print(format_rows(rows))
    if args.auto:
        rows, seconds = with_model_cost(rows, cfg)
        print("one evaluation [ms]: " + ", ".join(f"{n} {1e3 * t:.2f}"
                                                  for n, t in seconds.items()))
        print(nested_front_leads(rows, "wall_s"))
        print(nested_front_leads(rows, "model_s"))
    if args.split or args.auto:
        raise SystemExit(0)  # the OpenMM row is the unsplit run's
    row = openmm_mts_row(args.duration, SAMPLE_FS)
    print(f"  {row['plan']:<28} wall {row['wall_s']:8.2f} s  std E {row['energy_std']:11.3e} eV "
          f"(per atom {row['energy_std_per_atom']:.2e})  drift {row['drift_per_ns']:.3e} eV/ns "
          f" samples {row['n_samples']} every {SAMPLE_FS:g} fs (mixed precision; constraint "
          "tolerance 1e-5, OpenMM's default)")
