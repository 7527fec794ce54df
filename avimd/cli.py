"""The ``avimd`` command line.

``avimd run [CONFIG]`` runs a TOML run description (:mod:`avimd.config`); with no CONFIG, the
embedded default: an open cluster of bead-spring chains whose bonds, angles and pair (LJ) terms
are three subsystems on steps of 4, 6 and 10 fs (2 : 3 : 5, a non-nested ratio that r-RESPA cannot
express). It ends with the conservation report of ``avimd check``.
"""

import argparse
import sys
import time as wallclock

from ase import units

from . import __version__
from .config import DEFAULT_CONFIG, Config
from .diagnostics import (broken_symmetries, conservation_table, exceeded, format_table,
                          plot_series, read_series)
from .errors import InputError

PS = 1000 * units.fs


def _cmd_run(args):
    try:
        config = Config.from_file(args.config) if args.config else \
            Config.from_string(DEFAULT_CONFIG)
        if args.duration is not None:
            config.data.setdefault("run", {})["duration_ps"] = args.duration
        if not args.quiet:
            print(f"avimd {__version__}: {config.source}", file=sys.stderr)
        start = wallclock.perf_counter()
        sim, t, series = config.run(quiet=args.quiet, stream=sys.stderr)
    except InputError as err:
        print(f"avimd run: {err}", file=sys.stderr)
        return 2
    wall = wallclock.perf_counter() - start
    steps = ", ".join(f"{n} {s.dt / units.fs:g} fs" for n, s in zip(sim.names, sim.subsystems))
    evals = ", ".join(f"{k} {v}" for k, v in sim.force_evaluations.items())
    print(f"{sim.n_atoms} atoms, {len(sim.subsystems)} subsystems ({steps})")
    print(f"ran {sim.time / PS:g} ps: {sim.n_events} events in {wall:.2f} s "
          f"({sim.n_events / wall:.3g} events/s); force evaluations: {evals}")
    rows = conservation_table(t, series, periodic=bool(sim.box.any()),
                              broken=broken_symmetries(sim.subsystems, sim.names))
    print("conservation at the sampled times (momenta in amu Å / ASE time, energy in eV):")
    print(format_table(rows))
    bad = exceeded(rows, {"linear_momentum": args.tol_momentum,
                          "angular_momentum": args.tol_momentum,
                          "total_energy": args.tol_energy})
    if bad:
        print(f"tolerance exceeded: {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


def _cmd_check(args):
    try:
        t, series, periodic = read_series(args.file)
    except InputError as err:
        print(f"avimd check: {err}", file=sys.stderr)
        return 2
    rows = conservation_table(t, series, periodic=periodic)
    print(f"{args.file}: {len(t)} frames, {t[-1] - t[0]:g} ps")
    print(format_table(rows))
    if args.plot:
        plot_series(t, series, args.plot)
        print(f"plot written to {args.plot}")
    tolerances = {"linear_momentum": args.tol_momentum, "angular_momentum": args.tol_momentum,
                  "total_energy": args.tol_energy}
    bad = exceeded(rows, {k: v for k, v in tolerances.items() if v is not None})
    if bad:
        print(f"tolerance exceeded: {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


def _cmd_compare(args):
    from . import compare as cmp

    scheduler = args.scheduler or ("local" if args.dask else None)
    try:
        config = Config.from_file(args.config)
        if args.scan:
            plans, scan = cmp.scan_plans(config)
            rows = cmp.compare(config, plans, scheduler=scheduler)
        else:
            rows = cmp.compare(config, scheduler=scheduler)
    except InputError as err:
        print(f"avimd compare: {err}", file=sys.stderr)
        return 2
    print(cmp.format_rows(rows))
    if args.plot:
        (cmp.plot_scan(rows, scan, args.plot) if args.scan else cmp.plot_rows(rows, args.plot))
        print(f"plot written to {args.plot}")
    return 0


def build_parser():
    parser = argparse.ArgumentParser(prog="avimd", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"avimd {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a TOML config (default: the embedded system) and "
                                     "report conservation")
    run.add_argument("config", nargs="?", help="TOML run description (see avimd.config)")
    run.add_argument("--duration", type=float, default=None,
                     help="simulated time [ps], overriding the config")
    run.add_argument("--quiet", action="store_true", help="no progress bar, only the report")
    run.add_argument("--tol-momentum", type=float, default=1e-10,
                     help="max relative momentum deviation before a nonzero exit")
    run.add_argument("--tol-energy", type=float, default=1e-2,
                     help="max relative energy deviation before a nonzero exit")
    run.set_defaults(func=_cmd_run)
    check = sub.add_parser("check", help="conservation report of a .traj or .h5md trajectory")
    check.add_argument("file", help="an ASE .traj or an avimd .h5md file")
    check.add_argument("--tol-momentum", type=float, default=None,
                       help="fail if a momentum's max relative deviation exceeds this")
    check.add_argument("--tol-energy", type=float, default=None,
                       help="fail if the energy's max relative deviation exceeds this")
    check.add_argument("--plot", metavar="PNG", help="draw the deviations against time")
    check.set_defaults(func=_cmd_check)
    comp = sub.add_parser("compare", help="the same system under several step plans "
                                          "([compare] section of CONFIG)")
    comp.add_argument("config", help="TOML config with a [compare] section")
    comp.add_argument("--scan", action="store_true",
                      help="sweep the step of [compare.scan] and plot the energy drift")
    comp.add_argument("--plot", metavar="PNG", help="cost vs accuracy (or drift vs step) plot")
    comp.add_argument("--dask", action="store_true", help="run the plans on a dask LocalCluster")
    comp.add_argument("--scheduler", metavar="ADDRESS",
                      help="run the plans on an existing dask scheduler")
    comp.set_defaults(func=_cmd_compare)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
