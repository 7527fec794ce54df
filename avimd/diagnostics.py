"""Conservation diagnostics: pure array functions over sampled series, and their report.

A series is sampled at times ``t`` (n,) with values (n,) or (n, 3) (vectors are judged by their
norm of the deviation from the first sample).
"""

import numpy as np


def deviation(t, values):
    """Statistics of a conserved quantity's deviation from its first sample.

    Returns a dict with ``initial`` (value at t[0]), ``max_abs`` (max |x(t) - x(t0)|, norm for
    vectors), ``max_rel`` (max_abs / |x(t0)|, NaN when the initial value is zero) and
    ``drift_rate`` (slope of a least-squares line through the deviation, per unit of t; for
    vectors the norm of the per-component slopes).
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    dev = v - v[0]
    absdev = np.linalg.norm(dev, axis=1) if v.ndim == 2 else np.abs(dev)
    scale = np.linalg.norm(v[0]) if v.ndim == 2 else abs(v[0])
    if len(t) > 1 and np.ptp(t) > 0:
        slope = np.polyfit(t - t[0], dev, 1)[0]
        drift = float(np.linalg.norm(slope)) if v.ndim == 2 else float(slope)
    else:
        drift = 0.0
    return {"initial": v[0].copy() if v.ndim == 2 else float(v[0]),
            "max_abs": float(absdev.max()),
            "max_rel": float(absdev.max() / scale) if scale > 0 else float("nan"),
            "drift_rate": drift}


def conservation_table(t, series, periodic=False, time_unit="ps"):
    """Rows ``(name, stats, note)`` for the standard conserved quantities in ``series``
    (a dict with any of 'linear_momentum', 'angular_momentum', 'total_energy')."""
    rows = []
    for name in ("linear_momentum", "angular_momentum", "total_energy"):
        if name not in series:
            continue
        note = "not conserved under periodic boundaries" if (
            name == "angular_momentum" and periodic) else ""
        rows.append((name, deviation(t, series[name]), note))
    return rows


def format_table(rows, time_unit="ps"):
    """A plain-text report of :func:`conservation_table` rows."""
    lines = [f"{'quantity':<18} {'initial':>14} {'max |dev|':>11} {'max rel':>10} "
             f"{'drift / ' + time_unit:>12}  note"]
    for name, s, note in rows:
        init = s["initial"]
        init_s = f"{np.linalg.norm(init):14.6g}" if np.ndim(init) else f"{init:14.8g}"
        rel = "-" if np.isnan(s["max_rel"]) else f"{s['max_rel']:10.2e}"
        lines.append(f"{name:<18} {init_s} {s['max_abs']:11.3e} {rel:>10} "
                     f"{s['drift_rate']:12.3e}  {note}".rstrip())
    return "\n".join(lines)


def exceeded(rows, tolerances):
    """Names whose max relative deviation exceeds ``tolerances[name]`` (skipping notes)."""
    bad = []
    for name, s, note in rows:
        tol = tolerances.get(name)
        if tol is None or note:
            continue
        value = s["max_rel"] if not np.isnan(s["max_rel"]) else s["max_abs"]
        if value > tol:
            bad.append(name)
    return bad
