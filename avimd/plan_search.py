"""A systematic search of multiple-time-step plans: candidates in two families, their frontiers.

Issue 17 asks for the AVI's step freedom to be searched rather than tried by hand. The search
here works on plans of :func:`avimd.compare.run_plan` (``dt_fs`` per subsystem) for a ladder of
subsystems from the fastest to the slowest (e.g. water's bonds, angles, near, mid, far):

* :func:`ladder_plans` lays out candidates in both families on one grid of slow steps: the
  nested family (r-RESPA: every step divides the next) and the non-nested one (the AVI: the
  same slow steps, reached by ratios that are not whole numbers), so that the two compare at
  like cost;
* it leaves out the plans with a slow step near a resonance of the fastest mode
  (:func:`resonant`: impulse MTS is unstable where an outer step nears T/2 of a fast mode of
  period T, the linear resonance, and near "a third or possibly a fourth of the period", the
  nonlinear ones, with a systematic energy drift: Ma, Izaguirre and Skeel 2003, SIAM J. Sci.
  Comput. 24, 1951);
* :func:`frontier` and :func:`leads` read the compared rows: each family's Pareto front in
  (cost, fluctuation), and each non-nested plan against the cheapest nested plan that is at
  least as steady and drifts no more (within the drifts' standard errors);
* :func:`avimd.compare.combine_starts` makes one row of a plan's runs from several
  independent starts, with the errors from the spread between the starts (``compare(...,
  starts=...)``).

The figures of a search of the water box are in benchmarks/README.md
(``benchmarks/water_plan_search.py``).
"""

import math

from .compare import (MAX_SYNC_FS, _as_config, completed, dominated, plan_kind,
                      sync_interval, sync_sample_fs)
from .config import ConfigError

#: Keys of ``[compare.search]`` (:func:`search_plans`); ``split``, ``split_by`` and
#: ``near_skin`` go into every plan as in ``[compare] plans``.
SEARCH_KEYS = {"fast_fs", "slow_fs", "fast_period_fs", "ratios", "tolerance", "max_sync_fs",
               "min_sample_fs", "split", "split_by", "near_skin"}


def resonant(step_fs, period_fs, orders=(2, 3, 4), tol=0.06):
    """True when ``step_fs`` lies within ``tol`` (relative) of ``period_fs / n`` for an ``n`` in
    ``orders``: the linear (n = 2) and the strongest nonlinear resonances of impulse MTS."""
    return any(abs(step_fs / (period_fs / n) - 1.0) < tol for n in orders)


def _fmt(h):
    return f"{h:.4g}"


def ladder_plans(names, fast, slow_grid, period_fs, nested_ratios=(2, 3, 4),
                 extra=None, tol=0.06, max_sync_fs=MAX_SYNC_FS, min_sample_fs=2.0):
    """Candidate plans for the subsystems ``names`` (fastest first).

    ``fast`` gives the steps [fs] of the fast subsystems, shared by every plan (a dict of
    name: step, the last of them the base of the ladder); the remaining names take their steps
    from ``slow_grid``, a list of allowed steps [fs] per slow subsystem, each larger than the one
    before it in the ladder. A combination is nested when each slow step is a whole multiple (in
    ``nested_ratios``) of the step below it, non-nested otherwise. Plans with a slow step
    :func:`resonant` with ``period_fs`` are left out, and so are those whose steps sync less
    often than every ``max_sync_fs`` (:func:`sync_interval`); each plan samples its energies at
    the first multiple of its sync interval from ``min_sample_fs`` on
    (:func:`avimd.compare.sync_sample_fs`). ``extra`` (a dict) is merged into every plan
    (split radii...). Returns ``(plans, left_out)``: the plans, each with a ``name`` saying
    its family and steps, and the names of those left out."""
    slow_names = [n for n in names if n not in fast]
    if len(slow_grid) != len(slow_names):
        raise ValueError(f"ladder_plans: {len(slow_names)} slow subsystems {slow_names} but "
                         f"{len(slow_grid)} lists of steps")
    base = list(fast.values())[-1]
    combos = [[]]
    for grid in slow_grid:
        combos = [c + [h] for c in combos for h in grid]
    plans, left_out = [], []
    for combo in combos:
        ladder = [base] + combo
        if any(b <= a for a, b in zip(ladder, ladder[1:])):
            continue
        dt = dict(fast)
        dt.update(zip(slow_names, combo))
        kind = plan_kind({"dt_fs": dt})
        if kind == "nested" and not all(
                any(math.isclose(b / a, r, rel_tol=1e-9) for r in nested_ratios)
                for a, b in zip(ladder, ladder[1:])):
            continue
        label = ("RESPA " if kind == "nested" else "AVI ") + "/".join(_fmt(h) for h in
                                                                     dt.values())
        sync = sync_interval(dt.values(), max_sync_fs)
        if sync is None or any(resonant(h, period_fs, tol=tol) for h in combo):
            left_out.append(label)
            continue
        sample = sync_sample_fs(sync, min_sample_fs)
        plans.append({"name": label, "dt_fs": dt, "sample_fs": sample, **(extra or {})})
    return plans, left_out


def _as_steady(a, b):
    """True when row ``a`` is at least as steady as row ``b``: no larger std E and no larger
    drift in magnitude beyond their combined standard errors."""
    excess = abs(a["drift_per_ns"]) - abs(b["drift_per_ns"])
    return a["energy_std"] <= b["energy_std"] and \
        excess <= math.hypot(a["drift_error_per_ns"], b["drift_error_per_ns"])


def model_cost(row, seconds):
    """A plan's cost from its evaluation counts: sum over subsystems of evaluations times
    ``seconds[name]``, one evaluation's time measured apart (benchmarks/part_times.py). Free of
    the machine's drift between plans, unlike their wall times; leaves out the loop and list
    builds (a few percent on the water box)."""
    return sum(n * seconds[name] for name, n in row["force_evaluations"].items())


def frontier(rows, kind, cost="wall_s"):
    """The rows of family ``kind`` (``"nested"``, ``"AVI"``; VV counts as nested) on the Pareto
    front of (``row[cost]``, std E): none of the family both cheaper and steadier. Sorted by
    cost. Failed plans (blown up) are left out."""
    fam = [r for r in completed(rows) if r["sync_samples"] and
           (plan_kind(r) == kind or (kind == "nested" and plan_kind(r) == "VV"))]
    return sorted((r for r in fam if not dominated(r, fam, cost)), key=lambda r: r[cost])


def leads(rows, cost="wall_s"):
    """For each non-nested row sampled at sync points: ``(row, rival, ratio)``, the cheapest
    nested (or VV) row at least as steady as it (:func:`_as_steady`: std E and drift) and the
    rival's cost over its own (> 1: the AVI plan is cheaper), or ``(row, None, None)`` where no
    nested row is that steady. Failed plans (blown up) are left out."""
    rows = completed(rows)
    nested = [r for r in rows if r["sync_samples"] and plan_kind(r) in ("nested", "VV")]
    out = []
    for r in rows:
        if not r["sync_samples"] or plan_kind(r) != "AVI":
            continue
        steadier = [n for n in nested if _as_steady(n, r)]
        if not steadier:
            out.append((r, None, None))
            continue
        rival = min(steadier, key=lambda n: n[cost])
        out.append((r, rival, rival[cost] / r[cost]))
    return out


def to_confirm(rows, min_lead=1.15, cost="wall_s"):
    """The plans (names) worth a longer run after a screening run: every non-nested plan with a
    :func:`leads` ratio of at least ``min_lead``, the nested plan it was compared with, and the
    cheapest nested plan; in the rows' order."""
    rows = completed(rows)
    keep = set()
    for r, rival, ratio in leads(rows, cost):
        if rival is not None and ratio >= min_lead:
            keep.update((r["plan"], rival["plan"]))
    nested = [r for r in rows if r["sync_samples"] and plan_kind(r) in ("nested", "VV")]
    if nested:
        keep.add(min(nested, key=lambda r: r[cost])["plan"])
    return [r["plan"] for r in rows if r["plan"] in keep]


def search_plans(config):
    """``(plans, left_out)`` of a config's ``[compare.search]`` (``avimd compare --search``):

    .. code-block:: toml

        [compare.search]
        fast_fs = { bonds = 0.25, angles = 0.5 }          # shared; the last is the base
        slow_fs = { nonbonded = [1.0, 1.25, 1.5] }        # each slow subsystem's steps
        fast_period_fs = 9.0                              # the fastest mode's period
        # optional: ratios = [2, 3, 4], tolerance = 0.06, max_sync_fs = 24.0,
        # min_sample_fs = 2.0, and split / split_by / near_skin as in a plan

    The subsystems run from the fastest to the slowest in the order written
    (:func:`ladder_plans`)."""
    cfg = _as_config(config)
    section = cfg.data.get("compare", {}).get("search")
    where = f"config {cfg.source}: [compare.search]"
    if not isinstance(section, dict):
        raise ConfigError(f"{where} is missing (or not a table); it needs fast_fs, slow_fs and "
                          "fast_period_fs")
    cfg.keys_of("compare.search", section, SEARCH_KEYS, ("fast_fs", "slow_fs", "fast_period_fs"))

    def step(label, value):
        return cfg.number(f"compare.search.{label}", value)

    fast, slow = section["fast_fs"], section["slow_fs"]
    if not isinstance(fast, dict) or not fast:
        raise ConfigError(f"{where}: fast_fs = {fast!r} must be a table of steps [fs]")
    if not isinstance(slow, dict) or not slow:
        raise ConfigError(f"{where}: slow_fs = {slow!r} must be a table of step lists [fs]")
    fast = {n: step(f"fast_fs.{n}", h) for n, h in fast.items()}
    grid = []
    for n, hs in slow.items():
        if n in fast:
            raise ConfigError(f"{where}: {n!r} is in both fast_fs and slow_fs")
        if not isinstance(hs, list) or not hs:
            raise ConfigError(f"{where}: slow_fs.{n} = {hs!r} must be a list of steps [fs]")
        grid.append([step(f"slow_fs.{n}", h) for h in hs])
    period = step("fast_period_fs", section["fast_period_fs"])
    ratios = section.get("ratios", [2, 3, 4])
    if not isinstance(ratios, list) or not ratios or any(
            isinstance(r, bool) or not isinstance(r, int) or r < 2 for r in ratios):
        raise ConfigError(f"{where}: ratios = {ratios!r} must be a list of whole numbers >= 2")
    tol = section.get("tolerance", 0.06)
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0.0 <= tol < 1.0:
        raise ConfigError(f"{where}: tolerance = {tol!r} must be a number in [0, 1)")
    extra = {k: section[k] for k in ("split", "split_by", "near_skin") if k in section}
    max_sync = step("max_sync_fs", section.get("max_sync_fs", MAX_SYNC_FS))
    plans, left_out = ladder_plans(list(fast) + list(slow), fast, grid, period, tuple(ratios),
                                   extra=extra, tol=float(tol), max_sync_fs=max_sync,
                                   min_sample_fs=step("min_sample_fs",
                                                      section.get("min_sample_fs", 2.0)))
    if not plans:
        raise ConfigError(f"{where}: no plan left: every combination has a slow step not above "
                          f"the one before it (the base {list(fast.values())[-1]:g} fs first), "
                          f"a whole ratio outside ratios = {ratios}, a step near T/2, T/3 or "
                          f"T/4 of {period:g} fs, or no sync point within max_sync_fs = "
                          f"{max_sync:g} fs (left out: {', '.join(left_out) or 'none'})")
    return plans, left_out


def format_fronts(rows, cost="wall_s"):
    """Both families' fronts and every AVI plan's lead (:func:`frontier`, :func:`leads`), by
    ``cost``, as lines of text."""
    lines = []
    for kind in ("nested", "AVI"):
        lines.append(f"{kind} front ({cost}, std E eV, drift eV/ns): " + ("; ".join(
            f"{r['plan']} {r[cost]:.1f} {r['energy_std']:.3e} "
            f"{r['drift_per_ns']:+.2f}+-{r['drift_error_per_ns']:.2f}"
            for r in frontier(rows, kind, cost)) or "none"))
    for r, rival, ratio in leads(rows, cost):
        lines.append(f"  {r['plan']}: " + (
            f"{ratio:.2f}x cheaper than {rival['plan']}, the cheapest nested plan as steady "
            "(std E and drift)" if rival else "steadier than every nested plan"))
    return "\n".join(lines)
