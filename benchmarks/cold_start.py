"""A new user's first ``avimd run``: time to its first line and to its end on a cold cache,
with the event loop compiled ahead in a second process (avimd.compile_ahead) and without.

Every run gets an empty NUMBA_CACHE_DIR (a fresh install's cache is empty; Numba then keeps
every cache there), so each one compiles what the default job needs. The runs alternate
between the two settings, so the machine's drift falls on both; the ratio is taken per pair.
Also ``avimd --help`` (which must never compile) and a warm second run.

    python benchmarks/cold_start.py [--repeats 3]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

parser = argparse.ArgumentParser()
parser.add_argument("--repeats", type=int, default=3)
args = parser.parse_args()


def timed(command, env):
    """(seconds to the first line on stderr, seconds to the end) of ``command``."""
    start = time.perf_counter()
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    process.stderr.readline()
    first = time.perf_counter() - start
    out, err = process.communicate()
    total = time.perf_counter() - start
    if process.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({process.returncode}):\n{err[-2000:]}")
    return first, total


def run(ahead, cache):
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, AVIMD_COMPILE_AHEAD="1" if ahead else "0")
    return timed(["avimd", "run"], env)


print(f"cold first `avimd run` (the embedded default job), {os.cpu_count()} cores; seconds")
print(f"{'round':>5} {'ahead: first line':>18} {'end':>6} {'alone: first line':>18} {'end':>6} "
      f"{'ahead / alone':>14}")
ratios, ends = [], []
for r in range(args.repeats):
    with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
        first_a, end_a = run(True, a)
        first_b, end_b = run(False, b)
        if r == args.repeats - 1:
            warm = run(True, a)
    ratios.append(end_a / end_b)
    ends.append(end_a)
    print(f"{r + 1:>5} {first_a:>18.2f} {end_a:>6.2f} {first_b:>18.2f} {end_b:>6.2f} "
          f"{end_a / end_b:>14.2f}")
help_s = timed(["avimd", "--help"], dict(os.environ))[1]
print(f"compiling ahead: end {min(ends):.1f}-{max(ends):.1f} s, {min(ratios):.2f}-"
      f"{max(ratios):.2f}x the time without; a warm second run {warm[1]:.2f} s; "
      f"`avimd --help` {help_s:.2f} s")
