"""The ``avimd`` command line.

``avimd run [CONFIG]`` runs a TOML run description (:mod:`avimd.config`); with no CONFIG, the
embedded default: an open cluster of bead-spring chains whose bonds, angles and pair (LJ) terms
are three subsystems on steps of 4, 6 and 10 fs (2 : 3 : 5, a non-nested ratio that r-RESPA cannot
express). It ends with the conservation report of ``avimd check``.

Exit status (every command): 0 success; 1 a conservation tolerance was exceeded; 2 bad input (a
config, a file, an option or a value); 3 the simulation failed (non-finite forces, a blown-up run,
a failing potential); 4 an I/O error while writing or reading; 5 out of memory; 130 interrupted
(Ctrl-C); 141 the output's reader closed it (a pipe into ``head``), quietly. Each failure
prints one line naming it on stderr, never a traceback.

Nothing here imports Numba code until a command needs it: ``avimd --help`` answers at once.
"""

import argparse
import sys

EXIT_OK, EXIT_TOLERANCE, EXIT_INPUT, EXIT_SIMULATION, EXIT_IO, EXIT_MEMORY = 0, 1, 2, 3, 4, 5
EXIT_INTERRUPTED = 130
#: The reader of the output went away (``avimd run --print-config | head``): the shell's status
#: of a process ended by SIGPIPE, without a message (its stdout is gone too).
EXIT_PIPE = 141



def _cmd_run(args):
    from ase import units

    from potentials import _cache_guard

    from . import compile_ahead
    from .config import DEFAULT_CONFIG, Config
    from .units import FS_PER_PS
    from .diagnostics import conservation_table, exceeded, format_table

    if args.print_config:
        from .errors import InputError

        if args.config:
            raise InputError("--print-config prints the embedded default run's config; leave "
                             f"out CONFIG ({args.config!r})")
        print(f"# avimd {_version()}: the embedded default run (`avimd run` with no CONFIG); "
              "edit and run it with `avimd run FILE`.\n# Every key: the docstring of "
              "avimd/config.py (python -c \"import avimd.config; help(avimd.config)\")."
              f"{DEFAULT_CONFIG}", end="")
        return 0
    config = Config.from_file(args.config) if args.config else \
        Config.from_string(DEFAULT_CONFIG)
    if args.duration is not None:
        config.data.setdefault("run", {})["duration_ps"] = args.duration
    if not args.quiet:
        print(f"avimd {_version()}: {config.source}", file=sys.stderr)
        if _cache_guard.cold():
            print("compiling kernels (first run only: about 20 s for the default job, up to "
                  "a minute for a force field with PME and constraints)...",
                  file=sys.stderr, flush=True)
    with compile_ahead.enabled_here():  # a cold cache: the loop compiles in a second process
        sim, t, series = config.run(quiet=args.quiet, stream=sys.stderr, restart=args.restart)
    steps = ", ".join(f"{n} {s.dt / units.fs:g} fs" for n, s in zip(sim.names, sim.subsystems))
    evals = ", ".join(f"{k} {v}" for k, v in sim.force_evaluations.items())
    wall, events = config.integration_seconds, config.integration_events
    from .device import describe

    print(f"{sim.n_atoms} atoms, {len(sim.subsystems)} subsystems ({steps}), on "
          f"{describe(sim._device)}; {_box(sim)}")
    for name, s in zip(sim.names, sim.subsystems):
        if s.auto:
            print(f"step of {name}: {s.step_note}")
    print(f"ran {sim.time / units.fs / FS_PER_PS:g} ps: {events} events in {wall:.2f} s of "
          f"integration ({events / max(wall, 1e-9):.3g} events/s, set-up and compilation "
          f"excluded); force evaluations: {evals}")
    if len(series.get("kinetic_energy", ())):
        temps = sim.temperature(series["kinetic_energy"])
        print(f"temperature: mean {temps.mean():.4g} K, last {temps[-1]:.4g} K (2 KE / "
              f"(k_B dof), dof = {sim.degrees_of_freedom}, at the {len(temps)} sampled "
              "times)")
    if len(series.get("pressure", ())):
        p = series["pressure"]
        molecular = " (molecular: constrained clusters at their centres of mass)" \
            if sim.molecular_pressure else ""
        print(f"pressure: mean {p.mean():.4g} bar, last {p[-1]:.4g} bar{molecular}, at the "
              f"{len(p)} sampled times")
    rows = conservation_table(t, series, periodic=bool(sim.box[:3].any()),
                              broken=sim.not_conserved)
    print(_TABLE_HEADER)
    print(format_table(rows))
    bad = exceeded(rows, {"linear_momentum": args.tol_momentum,
                          "angular_momentum": args.tol_momentum,
                          "total_energy": args.tol_energy})
    if bad:
        print(f"avimd run: tolerance exceeded: {', '.join(bad)}", file=sys.stderr)
        return EXIT_TOLERANCE
    return EXIT_OK


_TABLE_HEADER = ("conservation at the sampled times (momenta in amu Å/ps and amu Å²/ps, energy "
                 "in eV; 'max rel' is relative to the scale named in 'relative to')")


def _cmd_check(args):
    from .diagnostics import (conservation_table, exceeded, format_table, plot_series,
                              read_not_conserved, read_series)

    from .io.paths import check_plot_path

    if args.plot:  # before the file is read (a long trajectory takes a while)
        check_plot_path(args.plot)
    notes = []
    t, series, periodic = read_series(args.file, dt_fs=args.dt, notes=notes)
    rows = conservation_table(t, series, periodic=periodic,
                              broken=read_not_conserved(args.file))
    print(f"{args.file}: {len(t)} frames, {t[-1] - t[0]:g} ps")
    for note in notes:
        print(f"note: {note}")
    print(_TABLE_HEADER)
    print(format_table(rows))
    if args.plot:
        plot_series(t, series, args.plot)
        print(f"plot written to {args.plot}")
    tolerances = {"linear_momentum": args.tol_momentum, "angular_momentum": args.tol_momentum,
                  "total_energy": args.tol_energy}
    bad = exceeded(rows, {k: v for k, v in tolerances.items() if v is not None})
    if bad:
        print(f"avimd check: tolerance exceeded: {', '.join(bad)}", file=sys.stderr)
        return EXIT_TOLERANCE
    return EXIT_OK


def _cmd_compare(args):
    from . import compare as cmp
    from . import compile_ahead
    from .config import Config

    from .io.paths import check_plot_path

    scheduler = args.scheduler or ("local" if args.dask else None)
    if args.plot:  # before the plans run
        check_plot_path(args.plot)
    config = Config.from_file(args.config)
    def progress(i, n, row):
        done = f"failed ({row['failed']})" if cmp.failed(row) else f"{row['wall_s']:.2f} s"
        print(f"avimd compare: plan {i}/{n} {row['plan']!r}: {done}", file=sys.stderr,
              flush=True)

    starts = None
    if args.starts is not None:  # seeds from the config's own on (1 where it has none)
        first = (config.data.get("velocities") or {}).get("seed", 1)
        if isinstance(first, bool) or not isinstance(first, int):
            raise config.error("velocities.seed", first, "an integer (the first start's seed)")
        starts = list(range(first, first + args.starts))
    options = dict(scheduler=scheduler, duration_ps=args.duration, only=args.plans,
                   repeat=args.repeat, progress=None if args.quiet else progress, starts=starts)
    with compile_ahead.enabled_here():  # a cold cache: the loop compiles in a second process
        if args.scan:
            plans, scan = cmp.scan_plans(config)
            rows = cmp.compare(config, plans, **options)
        elif args.search:
            from .plan_search import search_plans

            plans, left_out = search_plans(config)
            if left_out:
                print(f"avimd compare --search: left out (near a resonance or rarely in sync): "
                      f"{', '.join(left_out)}", file=sys.stderr)
            rows = cmp.compare(config, plans, **options)
        else:
            plans = None
            if args.auto is not None:
                plans = list(config.data.get("compare", {}).get("plans", [])) + \
                    cmp.auto_plans(config, args.auto or (20, 40, 80))
            rows = cmp.compare(config, plans, **options)
    print(cmp.format_rows(rows))
    if args.search:
        from .plan_search import format_fronts

        print(format_fronts(rows))
    for row in rows:
        for name, note in row.get("step_notes", {}).items():
            print(f"{row['plan']}: {name} {note}")
    if args.plot:
        (cmp.plot_scan(rows, scan, args.plot) if args.scan else cmp.plot_rows(rows, args.plot))
        print(f"plot written to {args.plot}")
    return EXIT_OK


def _box(sim):
    """The simulation's box in words: open, periodic along some axes, or its cell."""
    if not sim.pbc.any():
        return "open boundaries (no periodic axis)"
    from ase.cell import Cell

    cell = Cell(sim.cell)
    lengths = cell.lengths()
    if len(sim.box) == 6 and not sim.pbc.all():  # a slab, periodic along a and b
        return (f"slab periodic along a and b ({lengths[0]:.4g} x {lengths[1]:.4g} Å, angle "
                f"{cell.angles()[2]:.4g} deg), open along z")
    if len(sim.box) == 6:
        angles = cell.angles()
        return (f"triclinic periodic cell {' x '.join(f'{v:.4g}' for v in lengths)} Å, angles "
                f"{', '.join(f'{v:.4g}' for v in angles)} deg")
    if sim.pbc.all():
        return f"periodic box {' x '.join(f'{v:.4g}' for v in lengths)} Å"
    axes = "".join(a for a, p in zip("xyz", sim.pbc) if p)
    periodic = ", ".join(f"{v:.4g}" for v, p in zip(lengths, sim.pbc) if p)
    return f"periodic along {axes} ({periodic} Å), open along the others"


def _version():
    from . import __version__

    return __version__


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return value


def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0.0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value


def build_parser():
    parser = argparse.ArgumentParser(
        prog="avimd",
        description="Asynchronous variational (multiple-time-step) molecular dynamics: run a "
                    "TOML config or the embedded example, check the conservation in a "
                    "trajectory, compare step plans. Units: Å, eV, amu; times in fs and ps.",
        epilog="exit status: 0 ok, 1 tolerance exceeded, 2 bad input, 3 simulation failed, "
               "4 I/O error, 5 out of memory, 130 interrupted, 141 output pipe closed")
    parser.add_argument("--version", action="version", version=f"avimd {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a TOML config (default: the embedded system) and "
                                     "report conservation")
    run.add_argument("config", nargs="?", help="TOML run description (see avimd.config)")
    run.add_argument("--duration", type=_positive_float, default=None,
                     help="simulated time [ps], overriding the config")
    run.add_argument("--restart", metavar="CHECKPOINT", default=None,
                     help="continue from a checkpoint of this config's run (bit for bit) up to "
                          "the run's duration; outputs are appended to")
    run.add_argument("--quiet", action="store_true", help="no progress bar, only the report")
    run.add_argument("--print-config", action="store_true",
                     help="print the embedded default run's TOML and exit (a start for a "
                          "config of your own: avimd run --print-config > my.toml)")
    run.add_argument("--tol-momentum", type=_positive_float, default=1e-10,
                     help="max momentum deviation relative to sum |m v| (and sum |x × m v|) "
                          "before exit status 1")
    run.add_argument("--tol-energy", type=_positive_float, default=1e-2,
                     help="max energy deviation relative to the mean kinetic energy before "
                          "exit status 1")
    run.set_defaults(func=_cmd_run)
    check = sub.add_parser("check", help="conservation report of a .traj or .h5md trajectory")
    check.add_argument("file", help="an ASE .traj or an avimd .h5md file")
    check.add_argument("--tol-momentum", type=_positive_float, default=None,
                       help="fail if a momentum's deviation relative to sum |m v| (or "
                            "sum |x × m v|) exceeds this")
    check.add_argument("--tol-energy", type=_positive_float, default=None,
                       help="fail if the energy's deviation relative to the mean kinetic "
                            "energy exceeds this")
    check.add_argument("--dt", type=_positive_float, default=None, metavar="FS",
                       help="time between frames [fs], for a .traj that stores no times")
    check.add_argument("--plot", metavar="PNG", help="draw the deviations against time")
    check.set_defaults(func=_cmd_check)
    comp = sub.add_parser("compare", help="the same system under several step plans "
                                          "([compare] section of CONFIG)")
    comp.add_argument("config", help="TOML config with a [compare] section")
    which = comp.add_mutually_exclusive_group()
    which.add_argument("--scan", action="store_true",
                       help="sweep the step of [compare.scan] and plot the energy drift")
    which.add_argument("--search", action="store_true",
                       help="run the nested and non-nested plans of [compare.search] (a grid "
                            "of slow steps, resonant ones left out) and print both families' "
                            "fronts and each AVI plan's lead")
    comp.add_argument("--plot", metavar="PNG", help="cost vs accuracy (or drift vs step) plot")
    comp.add_argument("--duration", type=_positive_float, default=None,
                      help="simulated time per plan [ps], overriding [compare] duration_ps")
    comp.add_argument("--plans", nargs="+", metavar="NAME", default=None,
                      help="run only the plans of these names")
    comp.add_argument("--repeat", type=int, default=1, metavar="N",
                      help="time each plan N times: median wall time and its spread")
    comp.add_argument("--starts", type=_positive_int, default=None, metavar="N",
                      help="run each plan from N independent starts (the same positions, "
                           "velocities drawn with N seeds from [velocities] seed on, at its "
                           "temperature_K or the structure's): std E and drift as means, their "
                           "errors from the spread between the starts")
    which.add_argument("--auto", nargs="*", type=_positive_float, metavar="N", default=None,
                       help='add plans with every step "auto" at T/N of each subsystem\'s '
                            "fastest own mode (default N = 20 40 80), one per split of the "
                            "plans, and print why each automatic step was chosen")
    comp.add_argument("--quiet", action="store_true", help="no per-plan progress lines")
    comp.add_argument("--dask", action="store_true", help="run the plans on a dask LocalCluster")
    comp.add_argument("--scheduler", metavar="ADDRESS",
                      help="run the plans on an existing dask scheduler")
    comp.set_defaults(func=_cmd_compare)
    return parser


def _stdout_is_a_pipe():
    """Whether standard output is a pipe (a closed one ends a command quietly)."""
    import os
    import stat

    try:
        return stat.S_ISFIFO(os.fstat(sys.stdout.fileno()).st_mode)
    except (OSError, ValueError, AttributeError):  # (no descriptor: pytest's capture...)
        return False


def main(argv=None):
    args = build_parser().parse_args(argv)
    command = f"avimd {args.command}"
    from .errors import InputError, SimulationError

    try:
        return args.func(args)
    except KeyboardInterrupt:
        print(f"{command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SimulationError as err:
        print(f"{command}: simulation failed: {err}", file=sys.stderr)
        return EXIT_SIMULATION
    except (InputError, UnicodeDecodeError, OverflowError) as err:
        print(f"{command}: {err}", file=sys.stderr)
        return EXIT_INPUT
    except MemoryError:
        print(f"{command}: out of memory (a system or a run too large for this machine?)",
              file=sys.stderr)
        return EXIT_MEMORY
    except BrokenPipeError as err:  # stdout's reader went away: stop quietly, as a pipe's
        if not _stdout_is_a_pipe():  # tools do (another pipe: an I/O error like any)
            print(f"{command}: I/O error: {err}", file=sys.stderr)
            return EXIT_IO
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # (Python's exit would flush into it again)
        return EXIT_PIPE
    except OSError as err:
        print(f"{command}: I/O error: {err}", file=sys.stderr)
        return EXIT_IO
    except ValueError as err:
        print(f"{command}: bad input: {err}", file=sys.stderr)
        return EXIT_INPUT


def entry():
    """The ``avimd`` command: :func:`main`, and its exit code as the process's. A Ctrl-C that
    lands after the command's own handler (the run just ended, files closed) is not turned into
    Python's uncaught-KeyboardInterrupt exit (-SIGINT): it counts as an interruption if the
    command had not returned, and changes nothing if it had."""
    import signal

    try:
        try:
            code = main()
        except KeyboardInterrupt:
            print("avimd: interrupted", file=sys.stderr)
            code = EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(code)


if __name__ == "__main__":
    entry()
