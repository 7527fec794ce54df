"""The ``avimd`` command line.

``avimd run`` runs the embedded default: an open cluster of bead-spring chains whose bonds, angles
and pair (LJ) terms are three subsystems on steps of 4, 6 and 10 fs (2 : 3 : 5, a non-nested
ratio that r-RESPA cannot express), and prints a conservation report at the sync points.
"""

import argparse
import sys
import time as wallclock

import numpy as np
from ase import units

from . import __version__
from .build import polymer_cluster, polymer_subsystems
from .diagnostics import conservation_table, exceeded, format_table, plot_series, read_series
from .errors import InputError
from .simulation import Simulation

PS = 1000 * units.fs


def run_default(duration_ps=100.0, sync_fs=60.0, quiet=False, out=sys.stdout):
    """Run the embedded default system; return ``(simulation, times_ps, series)``."""
    atoms, bonds, angles = polymer_cluster()
    sim = Simulation(atoms, polymer_subsystems(bonds, angles))
    if not quiet:
        print(f"avimd {__version__}: embedded default, {len(atoms)} beads in an open cluster",
              file=out)
        for s, name in zip(sim.subsystems, sim.names):
            print(f"  subsystem {name:<7} {type(s.potential).__name__:<14} "
                  f"dt = {s.dt / units.fs:g} fs", file=out)
    n_sync = max(1, int(round(duration_ps * 1000.0 / sync_fs)))
    times, series = [0.0], {"linear_momentum": [sim.linear_momentum()],
                            "angular_momentum": [sim.angular_momentum()],
                            "total_energy": [sim.total_energy()]}
    start = wallclock.perf_counter()
    for _ in range(n_sync):
        sim.run(sync_fs * units.fs)
        times.append(sim.time / PS)
        series["linear_momentum"].append(sim.linear_momentum())
        series["angular_momentum"].append(sim.angular_momentum())
        series["total_energy"].append(sim.total_energy())
    wall = wallclock.perf_counter() - start
    if not quiet:
        evals = ", ".join(f"{k} {v}" for k, v in sim.force_evaluations.items())
        print(f"ran {sim.time / PS:g} ps: {sim.n_events} events in {wall:.2f} s "
              f"({sim.n_events / wall:.3g} events/s); force evaluations: {evals}", file=out)
    return sim, np.array(times), {k: np.array(v) for k, v in series.items()}


def _cmd_run(args):
    sim, t, series = run_default(args.duration, quiet=args.quiet)
    rows = conservation_table(t, series, periodic=bool(sim.box.any()))
    print("conservation at sync points (momenta in amu Å / ASE time, energy in eV):")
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


def build_parser():
    parser = argparse.ArgumentParser(prog="avimd", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"avimd {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run the embedded default system and report conservation")
    run.add_argument("--duration", type=float, default=100.0, help="simulated time [ps]")
    run.add_argument("--quiet", action="store_true", help="print only the report")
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
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
