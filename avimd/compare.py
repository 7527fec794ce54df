"""The MTS comparison suite: the same system under several step plans.

``compare(config, plans)`` runs one simulation per plan from the same initial state and returns
a row per plan: force evaluations per subsystem, wall time (of the integration; the energy
samples' time apart), energy fluctuation (standard deviation of the total energy at the sample
times) and drift per ns (least-squares slope), each with its standard error from the samples'
autocorrelation (:func:`avimd.diagnostics.energy_statistics`), and the linear and angular
momentum errors.
``avimd compare CONFIG`` prints the table and draws cost against accuracy; ``--scan`` sweeps
one subsystem's step and plots the energy drift against it, marking the fast mode's half and
third periods (the linear and nonlinear resonance limits of impulse MTS: Fong, Darve and Lew
2008; Ma, Izaguirre and Skeel 2003). Plans are independent runs: with ``--dask`` (or
``scheduler=``) they run on a dask.distributed cluster.

Config section::

    [compare]
    duration_ps = 1.0
    sample_fs = 3.0              # a common multiple of the plans' rational steps (default:
                                 #   each plan its own sync points from 10 fs on)
    plans = [
      { name = "VV 0.25", dt_fs = { bonds = 0.25, angles = 0.25, nonbonded = 0.25 } },
      { name = "AVI 2:3", dt_fs = { bonds = 0.25, angles = 0.375, nonbonded = 1.5 } },
      { name = "AVI 4:7", sample_fs = 7.0, dt_fs = { bonds = 0.25, angles = 0.25,
        nonbonded = 1.75 } },     # its own sync points
    ]
    [compare.scan]
    subsystem = "nonbonded"
    dt_fs = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]
    fast_period_fs = 9.0
    sample_fs = 6.0              # optional: the scan's own sample interval
"""

import copy
import math
import time as wallclock
from fractions import Fraction

import numpy as np

from .build import split_parts
from .config import Config, ConfigError
from .diagnostics import energy_statistics, mark_periodic
from .errors import SimulationError
from .subsystems import Subsystem, by_prefix, default_name
from .units import FS, NS, PS, TIME_TOLERANCE

#: Without a sample interval (plan, [compare] or argument), a plan samples at the first
#: multiple of its sync interval from this many fs on (or every this many fs, marked as
#: samples between sync points, when its steps sync less often than MAX_SYNC_FS).
DEFAULT_SAMPLE_FS = 10.0
MAX_SYNC_FS = 24.0
#: The longest list of subsystem names the table's evaluations column is headed by; beyond it
#: the column is headed by their numbers, named in a note below the table.
EVALUATION_NAMES = 40


def sync_interval(steps_fs, max_fs=MAX_SYNC_FS):
    """The shortest time [fs] that every step divides (the steps read as fractions with
    denominators up to 1000), or None when it exceeds ``max_fs``: a plan's energies compare
    with velocity Verlet's only at such sync points (:func:`run_plan`)."""
    fr = [Fraction(h).limit_denominator(1000) for h in steps_fs]
    num = math.lcm(*(f.numerator for f in fr))
    den = math.gcd(*(f.denominator for f in fr))
    t = num / den
    return t if t <= max_fs * (1 + 1e-12) else None


def sync_sample_fs(sync_fs, from_fs):
    """The first multiple [fs] of the sync interval ``sync_fs`` from ``from_fs`` on."""
    return sync_fs * max(1, math.ceil(from_fs / sync_fs - 1e-9))


def default_sample_fs(steps_fs):
    """A plan's sample interval [fs] when none is given: the first multiple of its sync
    interval from DEFAULT_SAMPLE_FS on, or DEFAULT_SAMPLE_FS where its steps do not sync
    within MAX_SYNC_FS (samples between sync points, marked so)."""
    sync = sync_interval(steps_fs)
    return DEFAULT_SAMPLE_FS if sync is None else sync_sample_fs(sync, DEFAULT_SAMPLE_FS)


#: The keys a plan may have (anything else is refused, naming the plan).
PLAN_KEYS = {"name", "dt_fs", "split", "near_skin", "split_by", "sample_fs",
             "steps_per_period"}


def check_plans(plans, source="<compare>"):
    """Refuse plans that would not be what their table row says: unknown keys (a typo such as
    ``dtfs`` was ignored), missing names or steps, duplicate names."""
    if not isinstance(plans, list) or not plans:
        raise ConfigError(f"config {source}: [compare] plans must be a non-empty array of "
                          "plan tables")
    seen = set()
    for i, plan in enumerate(plans):
        if not isinstance(plan, dict):
            raise ConfigError(f"config {source}: plan #{i} must be a table, got {plan!r}")
        name = plan.get("name")
        label = f"plan #{i}" + (f" {name!r}" if name is not None else "")
        if not isinstance(name, str) or not name:
            raise ConfigError(f"config {source}: {label} needs a name (a string)")
        unknown = sorted(set(plan) - PLAN_KEYS)
        if unknown:
            raise ConfigError(f"config {source}: {label} has unknown key {unknown[0]!r}; a plan "
                              f"takes {', '.join(sorted(PLAN_KEYS))}")
        if name in seen:
            raise ConfigError(f"config {source}: {label}: the name is used by another plan; "
                              "plan names must be unique")
        seen.add(name)
        steps = plan.get("dt_fs")
        if steps == "auto":  # every subsystem's step automatic (avimd.auto_steps)
            continue
        if not isinstance(steps, dict) or not steps:
            raise ConfigError(f"config {source}: {label} needs dt_fs, a table of steps [fs] "
                              'by subsystem, or "auto"')
        for sub, h in steps.items():
            if h == "auto":
                continue
            if isinstance(h, bool) or not isinstance(h, (int, float)) or not h > 0 or \
                    h == float("inf"):
                raise ConfigError(f"config {source}: {label}: dt_fs.{sub} = {h!r} must be a "
                                  'number > 0 [fs] or "auto"')
    return plans


def plan_system(config_data, plan, source="<compare>", base="."):
    """``(config, atoms, names, subsystems)`` of a plan (:func:`run_plan`'s set-up, also for
    timing a plan's parts apart from a run): the config's system with the plan's split and
    steps, velocities drawn as the config says."""
    cfg = Config(copy.deepcopy(config_data), source, base)
    if "split" in plan:
        water = cfg.data.get("water")
        if water is None:
            raise ConfigError(f"config {source}: plan {plan['name']!r} gives a split, which "
                              "needs a [water] section")
        dt = dict(water["dt_fs"])
        slow = dt.pop("nonbonded", None)
        water["dt_fs"] = {**dt, **{part: slow for part in split_parts(plan["split"])}}
        water["split"] = plan["split"]
    for key in ("near_skin", "split_by"):  # what shapes a split
        if key in plan:
            if "split" not in plan:
                raise ConfigError(f"config {source}: plan {plan['name']!r} gives {key} "
                                  "without a split")
            cfg.data["water"][key] = plan[key]
    water = cfg.data.get("water")
    if water is not None and "split" not in water:
        for key in ("near_skin", "split_by"):  # [water]'s serve the split plans only
            water.pop(key, None)
    atoms, topology, universe = cfg.build_atoms()
    cfg.velocities(atoms)
    base = cfg.subsystems(atoms, topology, universe)
    cfg.check_frame(base)
    names = [default_name(s, k) for k, s in enumerate(base)]
    steps = plan["dt_fs"]
    if steps == "auto":
        steps = {n: "auto" for n in names}
    # a key sets the subsystem of its name and every subsystem it is a dotted prefix of (an
    # imported force's class, "NonbondedForce", for all its parts), the most specific winning
    steps, unknown = by_prefix(steps, names)
    if unknown:
        raise ConfigError(f"config {source}: plan {plan['name']!r} names unknown subsystems "
                          f"{unknown}; the subsystems are {names} (a key may also be a dotted "
                          "prefix of their names, such as a force's class)")
    left_out = [n for n in names if n not in steps]
    if left_out:
        raise ConfigError(f"config {source}: plan {plan['name']!r} gives no step for "
                          f"{', '.join(left_out)}; a plan must give every subsystem's step "
                          f"(the subsystems are {names})")
    per = plan.get("steps_per_period")
    subs = [Subsystem(s.potential, "auto" if steps[n] == "auto" else steps[n] * FS,
                      particles=s.particles, name=n, phase=s.phase,
                      steps_per_period=per if steps[n] == "auto" else None)
            for s, n in zip(base, names)]
    return cfg, atoms, names, subs


def run_plan(config_data, plan, duration_ps, sample_fs, source="<compare>", base="."):
    """One plan: ``plan = {"name": ..., "dt_fs": {subsystem: step}}``; returns its row (a dict).

    A plan may also give ``"split": [r_in, r_out]``: the [water] non-bonded subsystem becomes
    ``near`` and ``far`` (:func:`avimd.build.water_subsystems`; with four radii ``near``,
    ``mid`` and ``far``) for this plan only, so split and unsplit plans compare on the same
    system (each at its own cost). ``"near_skin"`` and ``"split_by"`` (``"atom"`` or
    ``"molecule"``) go with a split; those of [water] apply to the split plans only.

    ``"sample_fs"`` in a plan replaces the config's sample interval for that plan; with
    neither (``sample_fs`` None) the plan samples at its own sync points
    (:func:`default_sample_fs`). The fluctuation is meant at sync points (times that every
    step divides), where each energy is velocity Verlet's; ``sync_samples`` says whether
    every sample is one. Between sync points the energies follow the reported-state rule of
    :class:`avimd.Simulation`, which smooths the last impulses: on the water box its
    fluctuation came out a third to a half lower than at the sync points of the same run
    (benchmarks/water_sampling.py), so such rows do not compare with the others.

    ``momentum_error`` and ``angular_momentum_error`` are the norms of the change of the total
    linear and angular momentum over the run [amu Å / ASE time, amu Å² / ASE time] (the table
    prints them per ps). ``wall_s`` is the time of the integration alone; ``report_s`` that of
    the energy samples, kept apart because a sample between a plan's sync points evaluates
    every subsystem that did not tick at its time afresh: a cost of the diagnostic, not of the
    step plan.

    Takes the config as its parsed data (a dict of plain values: Dask sends it to other
    processes as it is) and copies it before a plan edits it; file paths in it are relative to
    ``base`` (the config file's folder, which workers on other machines must see at the same
    absolute path).

    With a thermostat the row also has the mean kinetic temperature and the mean and standard
    deviation of the potential energy over the samples (``temperature_K``,
    ``potential_energy_mean``, ``potential_energy_std``): the configurational averages that
    NVT plans compare on."""
    from .simulation import Simulation

    cfg, atoms, names, subs = plan_system(config_data, plan, source, base)
    sample_fs = plan.get("sample_fs", sample_fs)
    if sample_fs is not None and not (isinstance(sample_fs, (int, float)) and sample_fs > 0):
        raise ConfigError(f"config {source}: plan {plan['name']!r}: sample_fs = {sample_fs!r} "
                          "must be a positive number [fs]")
    sim = Simulation(atoms, subs, constraints=cfg.constraints)  # (chooses the "auto" steps)
    if sample_fs is None:
        sample_fs = default_sample_fs([s.dt / FS for s in subs])
    sync = all(_divides(s.dt / FS, sample_fs) for s in subs)
    p0, l0 = sim.linear_momentum(), sim.angular_momentum()
    n_samples = max(2, int(round(duration_ps * 1000 / sample_fs)))
    t, e = np.zeros(n_samples + 1), np.zeros(n_samples + 1)
    ke, pe = np.zeros(n_samples + 1), np.zeros(n_samples + 1)
    ke[0], pe[0] = sim.kinetic_energy(), sim.potential_energy()
    e[0] = ke[0] + pe[0]
    sim.run(0.0)  # the t = 0 half kicks, untimed: they compile the loop if Numba's cache is cold
    wall = report = 0.0  # the integration's time, and the samples' (apart: see the docstring)
    for i in range(1, n_samples + 1):
        start = wallclock.perf_counter()
        sim.run(sample_fs * FS)
        middle = wallclock.perf_counter()
        t[i] = sim.time
        ke[i], pe[i] = sim.kinetic_energy(), sim.potential_energy()
        e[i] = ke[i] + pe[i]
        report += wallclock.perf_counter() - middle
        wall += middle - start
    n_mol = max(1, len(atoms))
    stats = energy_statistics(t / NS, e)
    return {"temperature_K": float(sim.temperature(ke[1:].mean())),
            "potential_energy_mean": float(pe[1:].mean()),
            "potential_energy_std": float(pe[1:].std()),
            "plan": plan["name"], "dt_fs": {n: s.dt / FS for n, s in zip(names, subs)},
            "step_notes": {n: s.step_note for n, s in zip(names, subs) if s.auto},
            "force_evaluations": sim.force_evaluations, "wall_s": wall, "report_s": report,
            "sample_fs": float(sample_fs), "sync_samples": sync, "n_samples": int(n_samples + 1),
            "energy_std": stats["std"], "energy_std_per_atom": stats["std"] / n_mol,
            "energy_std_error": stats["std_error"], "drift_per_ns": stats["drift"],
            "drift_error_per_ns": stats["drift_error"],
            "energy_autocorrelation_samples": stats["tau"],
            "momentum_error": float(np.linalg.norm(sim.linear_momentum() - p0)),
            "angular_momentum_error": float(np.linalg.norm(sim.angular_momentum() - l0)),
            "not_conserved": mark_periodic(sim.not_conserved,
                                           bool(sim.box[:3].any()))}


def run_plan_or_failure(config_data, plan, duration_ps, sample_fs, source="<compare>",
                        base="."):
    """:func:`run_plan`, or where the plan's run fails (blows up, non-finite forces, a
    constraint that does not converge: :class:`avimd.SimulationError`) its row as a failure,
    ``{"plan": name, "dt_fs": ..., "failed": why}``: an unstable plan is a result of the
    comparison (its steps are too long), not the end of it. Bad input still raises."""
    try:
        return run_plan(config_data, plan, duration_ps, sample_fs, source, base)
    except SimulationError as err:
        return {"plan": plan["name"], "dt_fs": dict(plan.get("dt_fs", {})), "failed": str(err)}


def failed(row):
    """Whether ``row`` is a plan whose run failed (:func:`run_plan_or_failure`)."""
    return "failed" in row


def completed(rows):
    """The rows of the plans whose runs did not fail: what the analysis, the fronts and the
    plots compare."""
    return [r for r in rows if not failed(r)]


def _divides(step_fs, interval_fs, rel=TIME_TOLERANCE):
    """True if ``interval_fs`` is a whole multiple of ``step_fs`` (to ``rel``)."""
    k = round(interval_fs / step_fs)
    return k >= 1 and abs(k * step_fs - interval_fs) <= rel * interval_fs


def auto_plans(config, steps_per_period=(20, 40, 80), sample_fs=None):
    """Plans with every step "auto" (:mod:`avimd.auto_steps`; ``avimd compare --auto``): for
    each of ``steps_per_period``, one unsplit and one per distinct split of the [compare] plans
    (split, split_by, near_skin), sampled every ``sample_fs`` (automatic steps rarely sync:
    their energies then follow the reported-state rule and are marked *)."""
    cfg = _as_config(config)
    section = cfg.data.get("compare", {})
    sample = sample_fs if sample_fs is not None else section.get("sample_fs",
                                                                  DEFAULT_SAMPLE_FS)
    shapes = [()]
    for plan in section.get("plans", []):
        shape = tuple((key, plan[key]) for key in ("split", "split_by", "near_skin")
                      if key in plan)
        if shape not in shapes:
            shapes.append(shape)
    return [{"name": f"auto T/{per:g}" + "".join(f" {v}" for k, v in shape if k != "near_skin"),
             "dt_fs": "auto", "sample_fs": sample, "steps_per_period": per, **dict(shape)}
            for per in steps_per_period for shape in shapes]


def start_configs(cfg, starts):
    """The config data of each independent start: the config's positions with velocities
    drawn anew (Maxwell-Boltzmann, zero total momentum) with each seed of ``starts`` (a list of
    integers), at ``[velocities] temperature_K`` where the config has it, else at the
    structure's own kinetic temperature. Raises ConfigError for a seed that is not an integer,
    a seed given twice, or a structure at rest with no temperature to draw at."""
    if not isinstance(starts, (list, tuple)) or not starts or any(
            isinstance(s, bool) or not isinstance(s, int) for s in starts):
        raise ConfigError(f"compare: starts must be a list of integer seeds, got {starts!r}")
    if len(set(starts)) != len(starts):
        raise ConfigError(f"compare: starts {list(starts)} name a seed twice (the same start)")
    velocities = dict(cfg.data.get("velocities") or {})
    if "temperature_K" not in velocities:
        atoms = cfg.build_atoms()[0]
        temp = float(atoms.get_temperature()) if len(atoms) else 0.0
        if not temp > 0.0:
            raise ConfigError(f"config {cfg.source}: starts draw velocities, but the structure is "
                              "at rest; give [velocities] temperature_K")
        velocities["temperature_K"] = temp
    out = []
    for seed in starts:
        data = copy.deepcopy(cfg.data)
        data["velocities"] = {**velocities, "seed": seed}
        out.append(data)
    return out


def compare(config, plans=None, duration_ps=None, sample_fs=None, scheduler=None, only=None,
            repeat=1, progress=None, starts=None):
    """Run every plan; return the rows in plan order.

    ``config`` is a :class:`~avimd.config.Config`, a path or TOML text; ``plans`` default to
    ``[compare].plans``; ``only`` keeps the plans of those names. ``repeat`` runs each plan that
    many times: the row's ``wall_s`` is the median, ``wall_spread_s`` (min, max). ``starts`` (a
    list of seeds) runs each plan from that many independent starts (:func:`start_configs`) and
    combines them (:func:`combine_starts`: std E and drift as means, their errors from the
    spread between starts, the drifts per start). ``progress`` is called as ``progress(i, n,
    row)`` after each plan (and start). A plan whose run fails (a blow-up) is a row saying so
    (:func:`run_plan_or_failure`), and the others run on. ``scheduler``: None runs here,
    ``"local"`` starts a dask LocalCluster, anything else is a dask scheduler address (or a
    ``distributed.Client``)."""
    cfg = _as_config(config)
    section = cfg.data.get("compare", {})
    plans = plans if plans is not None else section.get("plans")
    if not plans:
        raise ConfigError(f"config {cfg.source}: no plans ([compare] plans = [...])")
    check_plans(plans, cfg.source)
    if only:
        names = [p["name"] for p in plans]
        missing = [n for n in only if n not in names]
        if missing:
            raise ConfigError(f"config {cfg.source}: no plan named {missing[0]!r}; the plans "
                              f"are {names}")
        plans = [p for p in plans if p["name"] in only]
    if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
        raise ConfigError(f"compare: repeat must be an integer >= 1, got {repeat!r}")
    duration = duration_ps if duration_ps is not None else section.get("duration_ps", 1.0)
    sample = sample_fs if sample_fs is not None else section.get("sample_fs")  # None: per plan
    datas = [cfg.data] if starts is None else start_configs(cfg, starts)
    jobs = [(data, p) for p in plans for data in datas]  # a plan's starts side by side
    merged = combine_starts if starts is not None else (lambda rows: rows)
    base = str(cfg.base.resolve())
    if scheduler is None:
        rows = []
        for i, (data, p) in enumerate(jobs):
            runs = [run_plan_or_failure(data, p, duration, sample, cfg.source, base)
                    for _ in range(repeat)]
            rows.append(_merge_repeats(runs))
            if progress is not None:
                progress(i + 1, len(jobs), rows[-1])
        return merged(rows)
    from distributed import Client, LocalCluster

    own = None
    if isinstance(scheduler, Client):
        client = scheduler
    elif scheduler == "local":
        own = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None)
        client = Client(own)
    else:
        client = Client(scheduler)
    try:
        futures = [[client.submit(run_plan_or_failure, data, p, duration, sample, cfg.source,
                                  base, pure=False) for _ in range(repeat)] for data, p in jobs]
        return merged([_merge_repeats(client.gather(f)) for f in futures])
    finally:
        if own is not None:
            client.close()
            own.close()


def combine_starts(rows):
    """One row per plan from runs of several independent starts (the same plan from different
    initial states: :func:`compare`'s ``starts``, velocities drawn with other seeds), in the
    order the plans first appear.

    std E and the drift are the means over the starts, and their errors the standard errors of
    those means from the spread between the starts (sample variance, n - 1), which hold
    whatever the energy does within a run: a steady drift, or a wander (a random walk), for
    which one run's own error estimate is far too small (its residuals' autocorrelation is cut
    off by the window: :func:`avimd.diagnostics.energy_statistics`; on a pure random walk the
    spread of the slopes is about six times the estimate). ``energy_std_per_atom``, ``wall_s``
    and ``model_s`` (where every run has it) are means, ``wall_spread_s`` the (min, max) over
    the starts' walls (and their repeats'), the momentum errors the largest;
    ``force_evaluations`` and ``sync_samples`` must agree. Adds ``n_starts`` and
    ``drift_per_start`` (eV/ns, in the order given). A plan run from one start keeps its row
    and its own errors (``n_starts`` 1). A plan that failed from any start is a failed row
    (:func:`run_plan_or_failure`), naming the start."""
    groups = {}
    for r in rows:
        groups.setdefault(r["plan"], []).append(r)
    out = []
    for name, runs in groups.items():
        broken = [i for i, r in enumerate(runs) if failed(r)]
        if broken:  # the plan failed from one start at least: it is not stable
            row = dict(runs[broken[0]])
            row["failed"] = f"start {broken[0] + 1} of {len(runs)}: {row['failed']}"
            out.append(row)
            continue
        first = runs[0]
        for r in runs[1:]:
            if r["force_evaluations"] != first["force_evaluations"] or \
                    r["sync_samples"] != first["sync_samples"]:
                raise ValueError(f"combine_starts: the runs of plan {name!r} differ in their "
                                 f"evaluations or sampling ({first['force_evaluations']} against "
                                 f"{r['force_evaluations']}): not the same plan and duration")
        row = dict(first)
        row["n_starts"] = len(runs)
        row["drift_per_start"] = [r["drift_per_ns"] for r in runs]
        if len(runs) > 1:
            n = len(runs)
            for key, err in (("energy_std", "energy_std_error"),
                             ("drift_per_ns", "drift_error_per_ns")):
                values = [r[key] for r in runs]
                mean = sum(values) / n
                row[key] = mean
                row[err] = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1) / n)
            for key in ("energy_std_per_atom", "wall_s", "model_s"):
                if all(key in r for r in runs):
                    row[key] = sum(r[key] for r in runs) / n
            lows = [r.get("wall_spread_s", (r["wall_s"],) * 2)[0] for r in runs]
            highs = [r.get("wall_spread_s", (r["wall_s"],) * 2)[1] for r in runs]
            row["wall_spread_s"] = (min(lows), max(highs))
            for key in ("momentum_error", "angular_momentum_error"):
                if all(key in r for r in runs):
                    row[key] = max(r[key] for r in runs)
        out.append(row)
    return out


def _merge_repeats(runs):
    """One row from repeated runs of a plan: the median wall time and its spread (the physics
    of every repeat is the same, bit for bit; a failure is the plan's)."""
    if any(failed(r) for r in runs):
        return next(r for r in runs if failed(r))
    row = dict(runs[0])
    walls = sorted(r["wall_s"] for r in runs)
    row["wall_s"] = float(np.median(walls))
    row["wall_spread_s"] = (walls[0], walls[-1])
    row["repeats"] = len(runs)
    return row


def plan_kind(row):
    """``"VV"`` (one step for all), ``"nested"`` (each step divides the next larger: r-RESPA)
    or ``"AVI"`` (anything else)."""
    steps = sorted(set(round(h, 12) for h in row["dt_fs"].values()))
    if len(steps) == 1:
        return "VV"
    for a, b in zip(steps, steps[1:]):
        if not _divides(a, b):
            return "AVI"
    return "nested"


def dominated(row, rows, cost="wall_s"):
    """True when another of ``rows`` is both cheaper (``cost``) and steadier (std E), at least
    as good in one and better in the other."""
    return any(o is not row and o[cost] <= row[cost] and o["energy_std"] <= row["energy_std"] and
               (o[cost] < row[cost] or o["energy_std"] < row["energy_std"]) for o in rows)


def analyse(rows):
    """Per row: cost relative to the velocity Verlet baseline (the first plan with one step for
    all, or None), relative to the cheapest nested (or VV) plan at least as accurate (the
    nested frontier at equal fluctuation), and whether it is Pareto-optimal (no plan both
    cheaper and steadier). Only rows sampled at sync points enter the comparison."""
    vv = next((r for r in rows if plan_kind(r) == "VV" and r["sync_samples"]), None)
    frontier = [r for r in rows if plan_kind(r) in ("VV", "nested") and r["sync_samples"]]
    out = []
    for r in rows:
        info = {"kind": plan_kind(r), "vs_vv": None, "vs_nested": None, "pareto": False}
        if r["sync_samples"]:
            if vv is not None:
                info["vs_vv"] = r["wall_s"] / vv["wall_s"]
            ok = [f for f in frontier if f["energy_std"] <= r["energy_std"] and f is not r]
            if ok:
                info["vs_nested"] = r["wall_s"] / min(f["wall_s"] for f in ok)
            info["pareto"] = not dominated(r, [o for o in rows if o["sync_samples"]])
        out.append(info)
    return out


def scan_plans(config):
    """The plans of ``[compare.scan]``: the base plan with one subsystem's step swept."""
    cfg = _as_config(config)
    scan = cfg.data.get("compare", {}).get("scan")
    if not scan:
        raise ConfigError(f"config {cfg.source}: no [compare.scan] section")
    base = dict(cfg.data["compare"].get("plans", [{"dt_fs": {}}])[0]["dt_fs"])
    name = scan["subsystem"]
    own = {"sample_fs": scan["sample_fs"]} if "sample_fs" in scan else {}  # else [compare]'s
    return [{"name": f"{name} {h:g} fs", "dt_fs": {**base, name: float(h)}, **own}
            for h in scan["dt_fs"]], scan


def format_rows(rows):
    """The comparison table: per plan its cost (force evaluations, wall time, and relative to
    velocity Verlet and to the nested frontier at equal fluctuation), its accuracy (std E per
    atom over the samples, drift, momentum errors) and a mark on the Pareto-optimal plans."""
    failures = [r for r in rows if failed(r)]
    rows = completed(rows)
    names = list(dict.fromkeys(n for r in rows for n in r["force_evaluations"]))
    numbered = len("/".join(names)) > EVALUATION_NAMES  # (an imported force field's parts)
    parts = "/".join(str(i + 1) for i in range(len(names))) if numbered else "/".join(names)
    head = (f"{'P':1} {'plan':<28} {'kind':>6} {'evaluations (' + parts + ')':>34} "
            f"{'wall s':>8} {'spread s':>11} {'x VV':>6} {'x nest':>6} {'report s':>8} "
            f"{'sample fs':>9} {'n':>5} {'std E [eV]':>11} {'+-':>8} {'per atom':>9} "
            f"{'drift eV/ns':>12} {'+-':>8} {'|dP|':>8} {'|dL|':>8}")
    lines = [head]
    notes = {"P": "Pareto-optimal: no other plan is both cheaper and steadier (sync samples)",
             "x VV": "wall time relative to the velocity Verlet plan (one step for all)",
             "x nest": "wall time relative to the cheapest nested (r-RESPA) or VV plan that is "
                       "at least as steady",
             "|dP| |dL|": "change of the total linear momentum [amu Å/ps] and angular "
                          "momentum [amu Å²/ps] from the start to the end of the run",
             "+-": "standard errors of std E and of the drift within this run, from the "
                   "samples' autocorrelation (avimd.diagnostics.energy_statistics); a drift "
                   "that wanders from start to start is not in them (--starts N)"}
    starts = sorted({r.get("n_starts", 1) for r in rows})
    if starts != [1]:
        notes["+-"] = (f"standard errors of the means of std E and of the drift over each "
                       f"plan's independent starts ({'/'.join(map(str, starts))}), from their "
                       f"spread (avimd.compare.combine_starts)")
    if numbered:
        notes["evaluations"] = "subsystems " + ", ".join(f"{i + 1} {n}"
                                                         for i, n in enumerate(names))
    for r, info in zip(rows, analyse(rows)):
        ev = "/".join(str(r["force_evaluations"].get(n, "-")) for n in names)
        broken = r.get("not_conserved", {})
        errors = []
        for key, label in (("momentum_error", "linear_momentum"),
                           ("angular_momentum_error", "angular_momentum")):
            # (rows hold them in ASE units: amu Å / ASE time)
            errors.append(f"{r[key] * PS:8.1e}" if label not in broken else f"{'n/c':>8}")
            if label in broken:
                notes[label] = broken[label]
        sample = f"{r['sample_fs']:g}" + ("" if r["sync_samples"] else "*")
        if not r["sync_samples"]:
            notes["*"] = ("samples between sync points: energies by the reported-state rule, "
                          "smoother than at sync points (not comparable)")
        spread = r.get("wall_spread_s")
        several = r.get("repeats", 1) > 1 or r.get("n_starts", 1) > 1
        spread_s = f"{spread[0]:.2f}-{spread[1]:.2f}" if spread and several else "-"
        if spread and several:
            notes["spread s"] = ("the fastest and slowest wall time over the plan's repeats "
                                 "(--repeat) and starts (--starts); wall s is their "
                                 "median (repeats) and mean (starts)")
        rel = [f"{v:6.2f}" if v is not None else f"{'-':>6}"
               for v in (info["vs_vv"], info["vs_nested"])]
        mark = "P" if info["pareto"] else "."
        lines.append(f"{mark:1} {r['plan']:<28} {info['kind']:>6} {ev:>34} {r['wall_s']:8.2f} "
                     f"{spread_s:>11} {rel[0]} {rel[1]} {r['report_s']:8.2f} {sample:>9} "
                     f"{r.get('n_samples', 0):5d} {r['energy_std']:11.3e} "
                     f"{r.get('energy_std_error', np.nan):8.1e} "
                     f"{r['energy_std_per_atom']:9.2e} {r['drift_per_ns']:12.3e} "
                     f"{r.get('drift_error_per_ns', np.nan):8.1e} {errors[0]} {errors[1]}")
    for r in failures:
        lines.append(f"{'x':1} {r['plan']:<28} failed: {r['failed']}")
    if failures:
        notes["x"] = ("the plan's run failed (its steps are too long for this system): no "
                      "figures, and it is left out of the comparison")
    for label, reason in notes.items():
        if label in ("*", "P", "x VV", "x nest", "|dP| |dL|", "+-", "spread s", "x",
                     "evaluations"):
            lines.append(f"{label}: {reason}")
        else:
            lines.append(f"n/c: {label.replace('_', ' ')} {reason}")
    return "\n".join(lines)


def plot_rows(rows, path):
    """Cost (wall time) against accuracy (energy fluctuation), one point per plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    markers = "osD^vP*Xh<>"
    for i, r in enumerate(completed(rows)):  # a legend, not labels by the points: close
        # plans overlap
        ax.scatter(r["wall_s"], r["energy_std"], marker=markers[i % len(markers)], s=40,
                   label=r["plan"])
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("std of total energy [eV]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_scan(rows, scan, path):
    """Energy drift against the swept step, with the fast mode's half and third periods."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = completed(rows)
    h = [r["dt_fs"][scan["subsystem"]] for r in ok]
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.semilogy(h, [abs(r["drift_per_ns"]) + 1e-30 for r in ok], "o-")
    for r in rows:  # the steps whose runs failed, along the bottom
        if failed(r):
            ax.plot(r["dt_fs"][scan["subsystem"]], 0.0, "rx", clip_on=False,
                    transform=ax.get_xaxis_transform())
    period = scan.get("fast_period_fs")
    if period:
        for frac, label in ((0.5, "T/2"), (1 / 3, "T/3")):
            ax.axvline(frac * period, ls="--", color="gray")
            ax.text(frac * period, ax.get_ylim()[1], label, va="top", ha="right")
    ax.set_xlabel(f"{scan['subsystem']} step [fs]")
    ax.set_ylabel("|energy drift| [eV/ns]")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _as_config(config):
    from pathlib import Path

    if isinstance(config, Config):
        return config
    if isinstance(config, Path) or (isinstance(config, str) and "\n" not in config):
        return Config.from_file(config)
    return Config.from_string(config)
