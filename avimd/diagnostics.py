"""Conservation diagnostics: pure array functions over sampled series, and their report.

A series is sampled at times ``t`` (n,) with values (n,) or (n, 3) (vectors are judged by their
norm of the deviation from the first sample).
"""

import numpy as np

from .io.paths import file_format
from .system import kinetic_energy_of


#: What each quantity's relative deviation is measured against (the series key holding it, and
#: the name the report prints). A momentum is judged against its scale, sum |m v| or
#: sum |x × m v|, not its initial value (zero for a run with zero net momentum); the energy
#: against the mean kinetic energy, so the energy zero does not matter.
SCALES = {"linear_momentum": ("momentum_scale", "sum|m v|"),
          "angular_momentum": ("angular_momentum_scale", "sum|x×m v|"),
          "total_energy": ("kinetic_energy", "mean KE")}


def momentum_scales(positions, masses, velocities):
    """``(sum_a |m_a v_a|, sum_a |x_a × m_a v_a|)``: the scales of the total momenta, against
    which their round-off is judged."""
    p = masses[:, None] * velocities
    return (float(np.linalg.norm(p, axis=1).sum()),
            float(np.linalg.norm(np.cross(positions, p), axis=1).sum()))


def deviation(t, values, scale=None):
    """Statistics of a conserved quantity's deviation from its first sample.

    Returns a dict with ``initial`` (value at t[0]), ``max_abs`` (max |x(t) - x(t0)|, norm for
    vectors), ``max_rel`` (max_abs / scale, NaN without a positive scale), ``scale`` and
    ``drift_rate`` (slope of a least-squares line through the deviation, per unit of t; for
    vectors the norm of the per-component slopes). ``scale`` defaults to |x(t0)|.
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    if len(t) == 0 or len(v) != len(t):
        from .errors import InputError

        raise InputError(f"a series needs one value per sample time: {len(v)} values for "
                         f"{len(t)} times")
    dev = v - v[0]
    absdev = np.linalg.norm(dev, axis=1) if v.ndim == 2 else np.abs(dev)
    if scale is None:
        scale = np.linalg.norm(v[0]) if v.ndim == 2 else abs(v[0])
    if len(t) > 1 and np.ptp(t) > 0:
        slope = np.polyfit(t - t[0], dev, 1)[0]
        drift = float(np.linalg.norm(slope)) if v.ndim == 2 else float(slope)
    else:
        drift = 0.0
    return {"initial": v[0].copy() if v.ndim == 2 else float(v[0]),
            "max_abs": float(absdev.max()),
            "max_rel": float(absdev.max() / scale) if scale > 0 else float("nan"),
            "scale": float(scale), "drift_rate": drift}


def autocorrelation_time(x, c=5.0):
    """Integrated autocorrelation time of the series ``x`` [in samples]: tau = 1 + 2 sum_k rho_k,
    summed up to the first window M >= c tau(M) (Sokal's automatic window; 1 for white noise).
    Also returns tau2 = 1 + 2 sum_k rho_k^2 over the same window, which sets the variance of a
    Gaussian series' sample variance. ``(1.0, 1.0)`` for fewer than 4 samples or a constant."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    x = x - x.mean()
    var = float(x @ x) / n if n else 0.0
    if n < 4 or var == 0.0:
        return 1.0, 1.0
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n] / (var * n)  # rho_k, biased (1/n) estimate
    taus = 1.0 + 2.0 * np.cumsum(acf[1:])  # tau(M) for the windows M = 1 .. n - 1
    windows = np.arange(1, n)
    m = int(np.argmax(windows >= c * taus)) if (windows >= c * taus).any() else n - 2
    tau = taus[m]
    tau2 = 1.0 + 2.0 * (acf[1:m + 2] ** 2).sum()
    return max(float(tau), 1.0), max(float(tau2), 1.0)


def energy_statistics(t, e):
    """The fluctuation and drift of a sampled energy with their standard errors.

    ``t`` [any unit], ``e`` [eV]. Returns ``std`` (of e about its mean), ``drift`` (the
    least-squares slope, eV per unit of t), ``std_error`` and ``drift_error``, and ``tau``
    (the residuals' integrated autocorrelation time, in samples). Samples are correlated, so the
    errors are the independent-sample formulas inflated by the autocorrelation of the residuals
    about the fitted line (:func:`autocorrelation_time`): drift_error = sqrt(tau) s_r /
    sqrt(sum (t - mean t)^2) (the OLS slope error); std^2 = V_T + s2 + 2 C (the fitted trend's
    variance, the residuals', their covariance), so std_error = sqrt(2 s2^2 tau2 / n +
    4 V_T s2 tau / n) / (2 std) (a Gaussian series' sample variance and the covariance's). Both are estimates from one series, biased low by the window for
    strongly correlated series (AR(1) with rho = 0.9 over 1000 samples: tau 14.6 for 19,
    errors about 15% low; tests/test_diagnostics.py): a run that holds few autocorrelation
    times has an uncertain uncertainty. An energy that wanders (a random walk) has no
    autocorrelation time, and the drift error is then several times too small (about 6x on a
    pure random walk with white noise: tests/test_plan_search.py); the spread of the drift
    over independent starts is the honest error there (:func:`avimd.compare.combine_starts`)."""
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
    n = len(e)
    std = float(e.std())
    if n < 3:
        return {"std": std, "drift": 0.0, "std_error": np.inf, "drift_error": np.inf,
                "tau": 1.0}
    slope, intercept = np.polyfit(t, e, 1)
    residual = e - (slope * t + intercept)
    tau, tau2 = autocorrelation_time(residual)
    s_r = np.sqrt((residual @ residual) / (n - 2))
    spread = np.sqrt(((t - t.mean()) ** 2).sum())
    s2 = float(residual @ residual) / n
    v_trend = float(slope * slope * t.var())
    var_of_var = 2.0 * s2 * s2 * tau2 / n + 4.0 * v_trend * s2 * tau / n
    return {"std": std, "drift": float(slope),
            "std_error": float(np.sqrt(var_of_var) / (2.0 * std)) if std > 0 else 0.0,
            "drift_error": float(np.sqrt(tau) * s_r / spread), "tau": float(tau)}


def conservation_table(t, series, periodic=False, broken=None):
    """Rows ``(name, stats, note)`` for the standard conserved quantities in ``series``
    (a dict with any of 'linear_momentum', 'angular_momentum', 'total_energy').

    ``broken`` maps a quantity to the reason it is not conserved (e.g. an external field);
    angular momentum is marked as not conserved under periodic boundaries. Marked rows are
    reported but never fail a tolerance."""
    broken = mark_periodic(broken, periodic)
    rows = []
    for name in ("linear_momentum", "angular_momentum", "total_energy"):
        if name not in series:
            continue
        key, _ = SCALES[name]
        scale = float(np.mean(series[key])) if key in series and len(series[key]) else None
        rows.append((name, deviation(t, series[name], scale=scale), broken.get(name, "")))
    return rows


def mark_periodic(broken, periodic):
    """A copy of ``broken`` (``{quantity: reason}``) with angular momentum marked as not
    conserved when the box is periodic."""
    broken = dict(broken or {})
    if periodic:
        broken.setdefault("angular_momentum", "not conserved under periodic boundaries")
    return broken


def broken_symmetries(subsystems, names, fixed=0, confined=0):
    """``{quantity: reason}`` for the momenta (and energy) that the subsystems do not conserve:
    potentials that are not translation or rotation invariant, and forcings (friction,
    thermostats), named by kind and subsystem (``"not conserved: Langevin (bath)"``), and
    ``fixed`` atoms held still (ASE's FixAtoms: a wall, whose reaction the momenta do not
    see; the energy stays conserved) and ``confined`` atoms (to a plane, a line: avimd's
    LinearConstraints, ASE's FixedPlane, FixedLine, FixCartesian), likewise."""
    out = {}
    forcings = [(n, s.potential) for n, s in zip(names, subsystems)
                if s.potential.action == "velocity"]
    for quantity, attr, what in (("linear_momentum", "translation_invariant", "translation"),
                                 ("angular_momentum", "rotation_invariant", "rotation")):
        forced = [f"{p.label} ({n})" for n, p in forcings if not getattr(p, attr, False)]
        odd = [n for n, s in zip(names, subsystems) if not getattr(s.potential, attr, True)
               and s.potential.action != "velocity"]
        reasons = ([", ".join(forced)] if forced else []) + \
            ([f"{', '.join(odd)} not {what} invariant"] if odd else []) + \
            ([f"FixAtoms holds {fixed} atoms still"] if fixed else []) + \
            ([f"{confined} atoms confined to planes or lines (LinearConstraints)"]
             if confined else [])
        if reasons:
            out[quantity] = "not conserved: " + "; ".join(reasons)
    if forcings:
        out["total_energy"] = "not conserved: " + ", ".join(f"{p.label} ({n})"
                                                            for n, p in forcings)
    return out


#: ASE's MolecularDynamics whose runs conserve the energy (``md-type`` in a .traj's
#: description); the others thermostat or barostat (Langevin, NVTBerendsen, Andersen, Bussi,
#: NPT, ...).
ENERGY_CONSERVING_MD = ("VelocityVerlet", "AVI")


def _ase_md_not_conserved(path):
    """``{quantity: reason}`` for a .traj that an ASE MolecularDynamics other than
    :data:`ENERGY_CONSERVING_MD` wrote (its description names it), else {}: the energy, and
    the momenta, which friction, noise and velocity scaling change (``fixcm`` keeps only a
    zero total momentum at zero), as avimd marks its own thermostats'."""
    from ase.io.trajectory import Trajectory

    try:
        with Trajectory(str(path)) as tr:
            description = tr.description or {}
    except Exception:  # (no description: nothing to say)
        return {}
    kind = description.get("md-type")
    if description.get("type") != "molecular-dynamics" or not isinstance(kind, str) or \
            kind in ENERGY_CONSERVING_MD:
        return {}
    reason = (f"not conserved: written by ASE's {kind} (a thermostat or barostat, says the "
              "trajectory's description)")
    return {q: reason for q in ("linear_momentum", "angular_momentum", "total_energy")}


#: ASE constraints that hold atoms, or some of their coordinates, against the outside (a
#: wall, a spring to a point or a plane): the momenta do not see the reaction. FixBondLengths,
#: FixCom, a Hookean between two atoms and the internal-coordinate constraints keep them.
ASE_EXTERNAL_CONSTRAINTS = ("FixAtoms", "FixCartesian", "FixScaled", "FixedPlane", "FixedLine",
                            "FixedMode", "Hookean", "ExternalForce")


def _holds_against_outside(c):
    """Whether the ASE constraint ``c`` is one of :data:`ASE_EXTERNAL_CONSTRAINTS` that acts
    (not an empty FixAtoms, not a Hookean between two atoms)."""
    name = type(c).__name__
    if name == "FixAtoms":
        return len(c.index) > 0
    if name == "Hookean":
        return getattr(c, "_type", None) != "two atoms"
    return name in ASE_EXTERNAL_CONSTRAINTS


def _ase_constraints_not_conserved(atoms):
    """``{momentum: reason}`` for the ASE constraints on ``atoms`` (a .traj frame) that hold
    atoms against the outside (:func:`_holds_against_outside`), else {}."""
    held = [type(c).__name__ for c in getattr(atoms, "constraints", ())
            if _holds_against_outside(c)]
    if not held:
        return {}
    reason = f"not conserved: the atoms carry ASE's {', '.join(dict.fromkeys(held))}"
    return {"linear_momentum": reason, "angular_momentum": reason}


def read_not_conserved(path):
    """The ``{quantity: reason}`` that avimd stored in a trajectory (.traj frames' info, H5MD
    observables' attribute) for what its run did not conserve; for a .traj of ASE's own
    thermostats and barostats the energy and the momenta (:func:`_ase_md_not_conserved`), and
    the momenta where its frames carry ASE constraints that hold atoms still
    (:func:`_ase_constraints_not_conserved`); {} if none."""
    import json
    from pathlib import Path

    path = Path(path)
    try:
        if file_format(path) == "h5md":
            from .io.h5md import open_for_reading

            f, _ = open_for_reading(path)
            with f:
                raw = f["observables"].attrs.get("avimd_not_conserved") if \
                    "observables" in f else None
        elif file_format(path) == "traj":
            from .io.traj import CompleteFrames

            first = next(iter(CompleteFrames(path)), None)  # what the run stored, in frame 0
            raw = first.info.get("avimd_not_conserved") if first is not None else None
            if raw is None:  # another program's run: what ASE's description says of it,
                # and what the constraints its frames carry hold
                held = _ase_constraints_not_conserved(first) if first is not None else {}
                return {**held, **_ase_md_not_conserved(path)}
        else:
            return {}
        if raw is None:
            return {}
        data = json.loads(raw if isinstance(raw, str) else raw.decode())
    except (OSError, ValueError, KeyError):
        return {}
    if not isinstance(data, dict):
        return {}
    return {str(k): str(v) for k, v in data.items()
            if k in ("linear_momentum", "angular_momentum", "total_energy")}


def format_table(rows, time_unit="ps"):
    """A plain-text report of :func:`conservation_table` rows."""
    lines = [f"{'quantity':<18} {'unit':<12} {'initial':>14} {'max |dev|':>11} {'max rel':>10} "
             f"{'relative to':>12} {'drift / ' + time_unit:>12}  note"]
    units = {"linear_momentum": "amu Å/ps", "angular_momentum": "amu Å²/ps",
             "total_energy": "eV"}
    for name, s, note in rows:
        init = s["initial"]
        init_s = f"{np.linalg.norm(init):14.6g}" if np.ndim(init) else f"{init:14.8g}"
        rel = "-" if np.isnan(s["max_rel"]) else f"{s['max_rel']:10.2e}"
        against = SCALES[name][1] if name in SCALES else "|initial|"
        lines.append(f"{name:<18} {units.get(name, ''):<12} {init_s} {s['max_abs']:11.3e} "
                     f"{rel:>10} {against:>12} {s['drift_rate']:12.3e}  {note}".rstrip())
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


def _unused_dt(dt_fs, notes):
    """Say in ``notes`` that a time between frames was given for a file that stores its times."""
    if dt_fs is not None and notes is not None:
        notes.append(f"the time between frames given ({float(dt_fs):g} fs) is not used: the "
                     "file stores its frames' times")


def read_series(path, dt_fs=None, notes=None):
    """``(time_ps, series, periodic)`` of the conserved quantities stored in a ``.traj`` or
    ``.h5md`` file (momenta from the stored momenta / observables, energy kinetic + potential),
    with their scales (:data:`SCALES`). Momenta are in amu Å/ps (and amu Å²/ps) from either
    format. The time comes from the file (avimd's ``avimd_time``, ASE MD's ``time`` in the
    frame info), else from ``dt_fs``, the time between frames, else from the ASE description
    an MD run writes into its ``.traj`` (its ``timestep`` times the ``interval`` of its
    frames, counted from the first frame: a trajectory appended to after a restart needs
    ``dt_fs``); how it was found is appended to the list ``notes`` when one is given."""
    from pathlib import Path

    from .errors import InputError

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{str(path)!r} does not exist")
    if file_format(path) == "h5md":
        from .io.h5md import read_h5md_observables

        t, obs, periodic = read_h5md_observables(path, notes)
        _unused_dt(dt_fs, notes)
        wanted = ("linear_momentum", "angular_momentum", "total_energy") + tuple(
            key for key, _ in SCALES.values())
        series = {k: obs[k] for k in wanted if k in obs}
        return t, series, periodic
    import ase.io
    from ase import units

    if file_format(path) == "traj":  # up to a last frame that a kill cut short
        from .io.traj import CompleteFrames

        frames = CompleteFrames(path)
    else:
        frames = ase.io.iread(path, index=":")
    from .io.traj import one_at_a_time

    from ase.io.formats import UnknownFileTypeError

    try:  # a frame at a time: memory for one frame, whatever the file's length
        rows = [_frame_row(f) for f in one_at_a_time(frames)]
    except InputError:
        raise
    except UnknownFileTypeError as err:  # (its message is the bare suffix: 'toml')
        raise InputError(f"{str(path)!r} is not a trajectory: ase.io knows no format {str(err)!r} "
                         "(avimd check reads .traj, .h5md and the formats of ase.io.read, "
                         ".extxyz...)") from err
    except Exception as err:
        raise InputError(f"{str(path)!r} cannot be read as a trajectory: {err}") from err
    if not rows:
        raise InputError(f"{str(path)!r} holds no frames")
    from .units import PS as ps
    info_time = [r["time"] for r in rows]
    if all(x is not None for x in info_time):
        t = np.array(info_time, dtype=float) / ps
        _unused_dt(dt_fs, notes)
    elif dt_fs is not None:
        t = np.arange(len(rows)) * float(dt_fs) / 1000.0
    else:
        step, every = None, None
        try:
            from ase.io.trajectory import Trajectory

            with Trajectory(str(path)) as tr:
                description = tr.description or {}
            step, every = description.get("timestep"), description.get("interval")
        except Exception:
            pass
        def ok(v):
            return isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0

        if not (ok(step) and ok(every) and float(every) == int(every)):
            hint = (f" (its MD step is {step / units.fs:g} fs, but frames may be written every "
                    "few steps)") if ok(step) else ""
            raise InputError(f"{str(path)!r} stores no time in its frames (neither avimd_time "
                             f"nor ASE's time){hint}: give the time between frames with --dt "
                             "FS")
        dt = int(every) * float(step)
        t = np.arange(len(rows)) * dt / ps
        if notes is not None:
            notes.append(f"the time between frames, {dt / units.fs:g} fs, is the trajectory's "
                         f"own ASE description ({int(every)} steps of {step / units.fs:g} fs), "
                         "counted from its first frame (a trajectory appended to after a "
                         "restart needs --dt)")
    series = {key: np.array([r[key] for r in rows]) * (ps if key != "kinetic_energy" else 1.0)
              for key in ("linear_momentum", "angular_momentum", "momentum_scale",
                          "angular_momentum_scale", "kinetic_energy")}
    if all(r["potential_energy"] is not None for r in rows):
        series["total_energy"] = np.array([r["kinetic_energy"] + r["potential_energy"]
                                           for r in rows])
    return t, series, rows[0]["periodic"]


def _frame_row(atoms):
    """What :func:`read_series` keeps of one frame of an ASE trajectory (momenta in ASE units,
    energies in eV)."""
    p, m = atoms.get_momenta(), atoms.get_masses()
    kinetic, v = kinetic_energy_of(p, m)  # (a massless site at rest: ASE's p / m reads 0 / 0)
    scales = momentum_scales(atoms.positions, m, v)
    calc = atoms.calc
    return {"time": atoms.info.get("avimd_time", atoms.info.get("time")),
            "linear_momentum": p.sum(axis=0),
            "angular_momentum": np.cross(atoms.positions, p).sum(axis=0),
            "momentum_scale": scales[0], "angular_momentum_scale": scales[1],
            "kinetic_energy": kinetic,
            "potential_energy": calc.results["energy"]
            if calc is not None and "energy" in calc.results else None,
            "periodic": bool(atoms.pbc.any())}


def plot_series(t, series, path):
    """Deviation of each conserved quantity from its initial value against time, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    units = {"linear_momentum": "amu Å/ps", "angular_momentum": "amu Å²/ps",
             "total_energy": "eV"}
    shown = {k: v for k, v in series.items() if k in units}
    fig, axes = plt.subplots(len(shown), 1, figsize=(7, 2.4 * len(shown)), sharex=True,
                             squeeze=False)
    for ax, (name, v) in zip(axes[:, 0], shown.items()):
        v = np.asarray(v)
        dev = np.linalg.norm(v - v[0], axis=1) if v.ndim == 2 else v - v[0]
        ax.plot(t, dev, lw=1)
        label = f"{name}\n- initial" if v.ndim == 1 else f"|{name}\n- initial|"
        ax.set_ylabel(f"{label} [{units[name]}]")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [ps]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
