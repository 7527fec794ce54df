"""The MTS comparison suite: the same system under several step plans.

``compare(config, plans)`` runs one simulation per plan from the same initial state and returns
a row per plan: force evaluations per subsystem, wall time (of the integration; the energy
samples' time apart), energy fluctuation (standard deviation of the total energy at the sample
times) and drift per ns (least-squares slope), and the linear and angular momentum errors.
``avimd compare CONFIG`` prints the table and draws cost against accuracy; ``--scan`` sweeps
one subsystem's step and plots the energy drift against it, marking the fast mode's half and
third periods (the linear and nonlinear resonance limits of impulse MTS: Fong, Darve and Lew
2008; Ma, Izaguirre and Skeel 2003). Plans are independent runs: with ``--dask`` (or
``scheduler=``) they run on a dask.distributed cluster.

Config section::

    [compare]
    duration_ps = 1.0
    sample_fs = 3.0              # a common multiple of the plans' rational steps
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

import time as wallclock

import numpy as np
from ase import units

from .build import split_parts
from .config import Config, ConfigError
from .diagnostics import broken_symmetries, mark_periodic
from .subsystems import Subsystem

FS = units.fs
NS = 1e6 * units.fs


def run_plan(config_text, plan, duration_ps, sample_fs, source="<compare>", base="."):
    """One plan: ``plan = {"name": ..., "dt_fs": {subsystem: step}}``; returns its row (a dict).

    A plan may also give ``"split": [r_in, r_out]``: the [water] non-bonded subsystem becomes
    ``near`` and ``far`` (:func:`avimd.build.water_subsystems`; with four radii ``near``,
    ``mid`` and ``far``) for this plan only, so split and unsplit plans compare on the same
    system (each at its own cost). ``"near_skin"`` and ``"split_by"`` (``"atom"`` or
    ``"molecule"``) go with a split; those of [water] apply to the split plans only.

    ``"sample_fs"`` in a plan replaces the config's sample interval for that plan. The
    fluctuation is meant at sync points (times that every step divides), where each energy is
    velocity Verlet's; ``sync_samples`` says whether every sample is one. Between sync points
    the energies follow the reported-state rule of :class:`avimd.Simulation`, which smooths the
    last impulses: on the water box its fluctuation came out a third to a half lower than at
    the sync points of the same run (benchmarks/water_sampling.py), so such rows do not compare
    with the others.

    ``wall_s`` is the time of the integration alone; ``report_s`` that of the energy samples,
    kept apart because a sample between a plan's sync points evaluates every subsystem that did
    not tick at its time afresh: a cost of the diagnostic, not of the step plan.

    Takes the config as TOML text so that it can run in another process (Dask workers); file
    paths in it are relative to ``base`` (the config file's folder, which workers on other
    machines must see at the same absolute path)."""
    cfg = Config.from_string(config_text, source, base)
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
    from .simulation import Simulation

    names = [s.name or f"{type(s.potential).__name__.lower()}{k}" for k, s in enumerate(base)]
    steps = plan["dt_fs"]
    unknown = set(steps) - set(names)
    if unknown:
        raise ConfigError(f"config {source}: plan {plan['name']!r} names unknown subsystems "
                          f"{sorted(unknown)}; the subsystems are {names}")
    subs = [Subsystem(s.potential, steps.get(n, s.dt / FS) * FS, particles=s.particles, name=n)
            for s, n in zip(base, names)]
    sample_fs = plan.get("sample_fs", sample_fs)
    if not (isinstance(sample_fs, (int, float)) and sample_fs > 0):
        raise ConfigError(f"config {source}: plan {plan['name']!r}: sample_fs = {sample_fs!r} "
                          "must be a positive number [fs]")
    sync = all(_divides(s.dt / FS, sample_fs) for s in subs)
    sim = Simulation(atoms, subs)
    p0, l0 = sim.linear_momentum(), sim.angular_momentum()
    n_samples = max(2, int(round(duration_ps * 1000 / sample_fs)))
    t, e = np.zeros(n_samples + 1), np.zeros(n_samples + 1)
    e[0] = sim.total_energy()
    sim.run(0.0)  # the t = 0 half kicks, untimed: they compile the loop if Numba's cache is cold
    wall = report = 0.0  # the integration's time, and the samples' (apart: see the docstring)
    for i in range(1, n_samples + 1):
        start = wallclock.perf_counter()
        sim.run(sample_fs * FS)
        middle = wallclock.perf_counter()
        t[i] = sim.time
        e[i] = sim.total_energy()
        report += wallclock.perf_counter() - middle
        wall += middle - start
    n_mol = max(1, len(atoms))
    return {"plan": plan["name"], "dt_fs": {n: s.dt / FS for n, s in zip(names, subs)},
            "force_evaluations": sim.force_evaluations, "wall_s": wall, "report_s": report,
            "sample_fs": float(sample_fs), "sync_samples": sync,
            "energy_std": float(e.std()), "energy_std_per_atom": float(e.std() / n_mol),
            "drift_per_ns": float(np.polyfit(t / NS, e, 1)[0]),
            "momentum_error": float(np.linalg.norm(sim.linear_momentum() - p0)),
            "angular_momentum_error": float(np.linalg.norm(sim.angular_momentum() - l0)),
            "not_conserved": mark_periodic(broken_symmetries(sim.subsystems, sim.names),
                                           bool(sim.box.any()))}


def _divides(step_fs, interval_fs, rel=1e-9):
    """True if ``interval_fs`` is a whole multiple of ``step_fs`` (to ``rel``)."""
    k = round(interval_fs / step_fs)
    return k >= 1 and abs(k * step_fs - interval_fs) <= rel * interval_fs


def compare(config, plans=None, duration_ps=None, sample_fs=None, scheduler=None):
    """Run every plan; return the rows in plan order.

    ``config`` is a :class:`~avimd.config.Config`, a path or TOML text; ``plans`` default to
    ``[compare].plans``. ``scheduler``: None runs here, ``"local"`` starts a dask LocalCluster,
    anything else is a dask scheduler address (or a ``distributed.Client``)."""
    cfg = _as_config(config)
    section = cfg.data.get("compare", {})
    plans = plans if plans is not None else section.get("plans")
    if not plans:
        raise ConfigError(f"config {cfg.source}: no plans ([compare] plans = [...])")
    duration = duration_ps if duration_ps is not None else section.get("duration_ps", 1.0)
    sample = sample_fs if sample_fs is not None else section.get("sample_fs", 10.0)
    text = _to_toml_text(cfg)
    base = str(cfg.base.resolve())
    if scheduler is None:
        return [run_plan(text, p, duration, sample, cfg.source, base) for p in plans]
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
        futures = [client.submit(run_plan, text, p, duration, sample, cfg.source, base,
                                 pure=False) for p in plans]
        return client.gather(futures)
    finally:
        if own is not None:
            client.close()
            own.close()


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
    names = list(dict.fromkeys(n for r in rows for n in r["force_evaluations"]))
    head = (f"{'plan':<28} {'evaluations (' + '/'.join(names) + ')':>34} {'wall s':>8} "
            f"{'report s':>8} {'sample fs':>9} {'std E [eV]':>11} {'drift eV/ns':>12} "
            f"{'|dP|':>8} {'|dL|':>8}")
    lines = [head]
    notes = {}
    for r in rows:
        ev = "/".join(str(r["force_evaluations"].get(n, "-")) for n in names)
        broken = r.get("not_conserved", {})
        errors = []
        for key, label in (("momentum_error", "linear_momentum"),
                           ("angular_momentum_error", "angular_momentum")):
            errors.append(f"{r[key]:8.1e}" if label not in broken else f"{'n/c':>8}")
            if label in broken:
                notes[label] = broken[label]
        sample = f"{r['sample_fs']:g}" + ("" if r["sync_samples"] else "*")
        if not r["sync_samples"]:
            notes["*"] = ("samples between sync points: energies by the reported-state rule, "
                          "smoother than at sync points (not comparable)")
        lines.append(f"{r['plan']:<28} {ev:>34} {r['wall_s']:8.2f} {r['report_s']:8.2f} "
                     f"{sample:>9} {r['energy_std']:11.3e} "
                     f"{r['drift_per_ns']:12.3e} {errors[0]} {errors[1]}")
    for label, reason in notes.items():
        if label == "*":
            lines.append(f"*: {reason}")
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
    for i, r in enumerate(rows):  # a legend, not labels by the points: close plans overlap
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

    h = [r["dt_fs"][scan["subsystem"]] for r in rows]
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.semilogy(h, [abs(r["drift_per_ns"]) + 1e-30 for r in rows], "o-")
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


def _to_toml_text(cfg):
    """The config as TOML again (workers rebuild the system from it)."""
    return _dump(cfg.data)


def _dump(data, prefix=""):
    scalars, tables, arrays = [], [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(e, dict) for e in v):
            arrays.append((k, v))
        else:
            scalars.append(f"{k} = {_value(v)}")
    out = []
    if scalars:
        if prefix:
            out.append(f"[{prefix}]")
        out += scalars
    for k, v in tables:
        out.append(_dump(v, f"{prefix}.{k}" if prefix else k))
    for k, v in arrays:
        for e in v:
            out.append(f"[[{prefix + '.' if prefix else ''}{k}]]")
            out += [f"{kk} = {_value(vv)}" for kk, vv in e.items()]
    return "\n".join(out)


def _value(v):
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)
