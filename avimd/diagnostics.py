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


def conservation_table(t, series, periodic=False, broken=None):
    """Rows ``(name, stats, note)`` for the standard conserved quantities in ``series``
    (a dict with any of 'linear_momentum', 'angular_momentum', 'total_energy').

    ``broken`` maps a quantity to the reason it is not conserved (e.g. an external field);
    angular momentum is marked as not conserved under periodic boundaries. Marked rows are
    reported but never fail a tolerance."""
    broken = mark_periodic(broken, periodic)
    return [(name, deviation(t, series[name]), broken.get(name, ""))
            for name in ("linear_momentum", "angular_momentum", "total_energy") if name in series]


def mark_periodic(broken, periodic):
    """A copy of ``broken`` (``{quantity: reason}``) with angular momentum marked as not
    conserved when the box is periodic."""
    broken = dict(broken or {})
    if periodic:
        broken.setdefault("angular_momentum", "not conserved under periodic boundaries")
    return broken


def broken_symmetries(subsystems, names):
    """``{quantity: reason}`` for momenta that the subsystems' potentials do not conserve."""
    out = {}
    for quantity, attr, what in (("linear_momentum", "translation_invariant", "translation"),
                                 ("angular_momentum", "rotation_invariant", "rotation")):
        odd = [n for n, s in zip(names, subsystems) if not getattr(s.potential, attr, True)]
        if odd:
            out[quantity] = f"not conserved: {', '.join(odd)} not {what} invariant"
    return out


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


def read_series(path):
    """``(time_ps, series, periodic)`` of the conserved quantities stored in a ``.traj`` or
    ``.h5md`` file (momenta from the stored momenta / observables, energy kinetic + potential)."""
    from pathlib import Path

    from .errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{str(path)!r} does not exist")
    if path.suffix in (".h5md", ".h5", ".hdf5"):
        from .io.h5md import read_h5md_observables

        t, obs, periodic = read_h5md_observables(path)
        series = {k: obs[k] for k in ("linear_momentum", "angular_momentum", "total_energy")
                  if k in obs}
        return t, series, periodic
    import ase.io
    from ase import units

    try:
        frames = ase.io.read(path, index=":")
    except Exception as err:
        raise InputError(f"{str(path)!r} cannot be read as a trajectory: {err}") from err
    if not frames:
        raise InputError(f"{str(path)!r} holds no frames")
    t = np.array([f.info.get("avimd_time", i) for i, f in enumerate(frames)]) / (1000 * units.fs)
    p = np.array([f.get_momenta().sum(axis=0) for f in frames])
    ang = np.array([np.cross(f.positions, f.get_momenta()).sum(axis=0) for f in frames])
    series = {"linear_momentum": p, "angular_momentum": ang}
    if all(f.calc is not None and "energy" in f.calc.results for f in frames):
        series["total_energy"] = np.array([f.get_kinetic_energy() + f.calc.results["energy"]
                                           for f in frames])
    return t, series, bool(frames[0].pbc.any())


def plot_series(t, series, path):
    """Deviation of each conserved quantity from its initial value against time, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(series), 1, figsize=(7, 2.4 * len(series)), sharex=True,
                             squeeze=False)
    for ax, (name, v) in zip(axes[:, 0], series.items()):
        v = np.asarray(v)
        dev = np.linalg.norm(v - v[0], axis=1) if v.ndim == 2 else v - v[0]
        ax.plot(t, dev, lw=1)
        ax.set_ylabel(f"{name}\n- initial" if v.ndim == 1 else f"|{name}\n- initial|")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [ps]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
