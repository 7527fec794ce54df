"""A new user's first ``avimd run``: time to its first line and to its end.

Default: on a cold cache, with the event loop compiled ahead in a second process
(avimd.compile_ahead) and without. ``--job rigid-water`` runs a constrained job instead (216
SPC/E waters held rigid by SETTLE, 0.2 ps on 2 fs: ``RIGID_WATER`` below, the config written to a
temporary folder), whose loop is another variant and whose clusters compile their own
functions. Every run gets an empty NUMBA_CACHE_DIR (Numba then keeps
every cache there), so each one compiles what the default job needs: what a first run costs
where no compiled kernels came with the install (an editable install, a wheel built on another
machine or beside another Numba). The runs alternate between the two settings, so the machine's
drift falls on both; the ratio is taken per pair. Also ``avimd --help`` (which must never
compile) and a warm second run.

``--install``: a fresh install's first run, as the README's first command does it. Two wheels
are built from this checkout by ``pip wheel`` (build isolation, as ``pip install .``): one as
the build backend makes it (the default job's kernels precompiled into it,
buildtools/avimd_backend.py) and one with ``AVIMD_PRECOMPILE=0``. Each round installs each
wheel into a fresh virtual environment (``--system-site-packages``, so the dependencies come
from this one) and times its first ``avimd run``, with no NUMBA_CACHE_DIR, alternating.

``--against DIR`` adds, in each round, the same cold run of another checkout of avimd (DIR put
first on PYTHONPATH, compiling ahead on as for the first column): an A/B of two versions in
one process, alternating, so the machine's drift falls on both.

    python benchmarks/cold_start.py [--repeats 3] [--install] [--job default|rigid-water]
                                    [--against DIR]
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = str(Path(__file__).resolve().parent.parent)


def timed(command, env, cwd=None):
    """(seconds to the first line on stderr, seconds to the end) of ``command``."""
    start = time.perf_counter()
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, cwd=cwd)
    process.stderr.readline()
    first = time.perf_counter() - start
    out, err = process.communicate()
    total = time.perf_counter() - start
    if process.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({process.returncode}):\n{err[-2000:]}")
    return first, total


#: ``--job rigid-water``: a constrained first run (``avimd run`` on this config).
RIGID_WATER = """
[system]
builder = "water_box"
options = { n_molecules = 216, seed = 2, model = "spc/e" }

[velocities]
temperature_K = 300.0
seed = 4

[water]
dt_fs = { nonbonded = 2.0 }
cutoff = 8.0

[run]
duration_ps = 0.2
"""


def run(ahead, cache, config=None, against=None):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, AVIMD_COMPILE_AHEAD="1" if ahead else "0")
    if against is not None:
        env["PYTHONPATH"] = os.pathsep.join([against] + [p for p in env.get(
            "PYTHONPATH", "").split(os.pathsep) if p])
    return timed([sys.executable, "-m", "avimd", "run"] + ([config] if config else []), env)


def cold_cache(repeats, job="default", against=None):
    with tempfile.TemporaryDirectory() as folder:
        config = None
        if job == "rigid-water":
            config = os.path.join(folder, "rigid_water.toml")
            Path(config).write_text(RIGID_WATER)
        _cold_cache(repeats, config, against)


def _cold_cache(repeats, config, against):
    what = "the embedded default job" if config is None else \
        "216 rigid SPC/E waters, 0.2 ps (--job rigid-water)"
    print(f"cold first `avimd run` ({what}), {os.cpu_count()} cores; seconds")
    print(f"{'round':>5} {'ahead: first line':>18} {'end':>6} {'alone: first line':>18} {'end':>6} "
          f"{'ahead / alone':>14}" + (f" {'--against: end':>15} {'ahead / it':>11}"
                                       if against else ""))
    ratios, ends, versus = [], [], []
    for r in range(repeats):
        with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
            first_a, end_a = run(True, a, config)
            first_b, end_b = run(False, b, config)
            if r == repeats - 1:
                warm = run(True, a, config)
        other = ""
        if against:
            with tempfile.TemporaryDirectory() as c:
                end_c = run(True, c, config, against)[1]
            versus.append(end_a / end_c)
            other = f" {end_c:>15.2f} {end_a / end_c:>11.2f}"
        ratios.append(end_a / end_b)
        ends.append(end_a)
        print(f"{r + 1:>5} {first_a:>18.2f} {end_a:>6.2f} {first_b:>18.2f} {end_b:>6.2f} "
              f"{end_a / end_b:>14.2f}" + other)
    help_s = timed(["avimd", "--help"], dict(os.environ))[1]
    print(f"compiling ahead: end {min(ends):.1f}-{max(ends):.1f} s, {min(ratios):.2f}-"
          f"{max(ratios):.2f}x the time without; a warm second run {warm[1]:.2f} s; "
          f"`avimd --help` {help_s:.2f} s")
    if against:
        print(f"against {against}: {min(versus):.2f}-{max(versus):.2f}x its time (this "
              f"checkout's, compiled ahead, over its)")


def build_wheel(out, precompile):
    env = dict(os.environ, AVIMD_PRECOMPILE="1" if precompile else "0")
    env.pop("NUMBA_CACHE_DIR", None)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", out, ROOT],
                   env=env, check=True, capture_output=True, text=True)
    (wheel,) = Path(out).glob("avimd-*.whl")
    return wheel, time.perf_counter() - start


def fresh_install(wheel, venv):
    """Seconds to install ``wheel`` into a new environment at ``venv`` (checked to be the avimd
    that environment imports)."""
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", venv], check=True)
    start = time.perf_counter()
    subprocess.run([f"{venv}/bin/python", "-m", "pip", "install", "-q", "--no-deps",
                    "--force-reinstall", str(wheel)], check=True, capture_output=True)
    seconds = time.perf_counter() - start
    where = subprocess.run([f"{venv}/bin/python", "-c", "import avimd; print(avimd.__file__)"],
                           cwd=venv, check=True, capture_output=True, text=True).stdout
    if not where.startswith(str(venv)):
        sys.exit(f"the new environment imports another avimd: {where}")
    return seconds


def installs(repeats):
    env = dict(os.environ)
    env.pop("NUMBA_CACHE_DIR", None)
    with tempfile.TemporaryDirectory() as tmp:
        wheels = {}
        for label, precompile in (("precompiled", True), ("plain", False)):
            wheel, seconds = build_wheel(f"{tmp}/{label}", precompile)
            wheels[label] = wheel
            print(f"{label} wheel: built in {seconds:.1f} s (pip wheel, build isolation), "
                  f"{wheel.stat().st_size / 2**20:.2f} MiB")
        print(f"fresh install's first `avimd run` (the embedded default job), "
              f"{os.cpu_count()} cores; seconds")
        print(f"{'round':>5} {'wheel':>12} {'install':>8} {'first line':>11} {'end':>6}")
        ends = {label: [] for label in wheels}
        for r in range(repeats):
            for label, wheel in wheels.items():
                venv = f"{tmp}/venv-{label}-{r}"
                install = fresh_install(wheel, venv)
                first, end = timed([f"{venv}/bin/avimd", "run"], env, cwd=tmp)
                ends[label].append(end)
                print(f"{r + 1:>5} {label:>12} {install:>8.2f} {first:>11.2f} {end:>6.2f}")
                shutil.rmtree(venv)
    ratios = [a / b for a, b in zip(ends["precompiled"], ends["plain"])]
    print(f"precompiled: end {min(ends['precompiled']):.1f}-{max(ends['precompiled']):.1f} s, "
          f"plain {min(ends['plain']):.1f}-{max(ends['plain']):.1f} s; "
          f"{min(ratios):.2f}-{max(ratios):.2f}x per round")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--install", action="store_true",
                        help="fresh installs of a precompiled and a plain wheel")
    parser.add_argument("--job", choices=("default", "rigid-water"), default="default",
                        help="the cold run's job (not with --install)")
    parser.add_argument("--against", metavar="DIR",
                        help="another checkout's cold run beside, each round (not with --install)")
    args = parser.parse_args()
    if args.install:
        installs(args.repeats)
    else:
        cold_cache(args.repeats, args.job,
                   os.path.abspath(args.against) if args.against else None)
