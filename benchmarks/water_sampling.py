"""Where the energy of an MTS plan is sampled changes its measured fluctuation (512 SPC/Fw
waters, DSF, split by molecule at 3-4 and 6.5-7.5 Å, 0.6 ps, one thread).

Each plan is sampled every 0.5 fs. Its std of the total energy is then taken over three sets
of the same run's samples:

- ``sync``: the samples at its sync points, where every subsystem ticks and the energy is
  velocity Verlet's;
- ``between``: the others, whose energies follow the reported-state rule of
  ``avimd.Simulation`` (each last impulse spread over its step);
- ``every 6 fs, offset k``: the sync points 6 fs apart, from each of the three 2 fs offsets (the
  sparse sampling the water compare used before): how far one sparse sample set strays.

    python benchmarks/water_sampling.py [--duration 600]
"""

import argparse
import os
import platform
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import ase  # noqa: E402
import ase.io  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402
from ase import units  # noqa: E402

from avimd import Simulation  # noqa: E402
from avimd.build import water_subsystems  # noqa: E402

STRUCTURE = Path(__file__).resolve().parent.parent / "examples" / "water_512.traj"
SPLIT = (3.0, 4.0, 6.5, 7.5)
#: (name, steps in fs, sync interval in fs)
PLANS = (("nested .125/.25/.25/1/2", (0.125, 0.25, 0.25, 1.0, 2.0), 2.0),
         ("non-nested .125/.25/.25/1.3/2", (0.125, 0.25, 0.25, 1.3, 2.0), 26.0))
EVERY = 0.5  # fs


def sampled(steps, duration_fs):
    atoms = ase.io.read(STRUCTURE)
    names = ("bonds", "angles", "near", "mid", "far")
    subs = water_subsystems(atoms, {n: h * units.fs for n, h in zip(names, steps)},
                            split=SPLIT, split_by="molecule", near_skin=0.5)
    sim = Simulation(atoms, subs)
    n = int(round(duration_fs / EVERY))
    t, e = np.zeros(n + 1), np.zeros(n + 1)
    e[0] = sim.total_energy()
    for i in range(1, n + 1):
        sim.run(EVERY * units.fs)
        t[i], e[i] = sim.time / units.fs, sim.total_energy()
    return t, e


def on_grid(t, interval, offset=0.0):
    k = (t - offset) / interval
    return np.abs(k - np.round(k)) < 1e-6


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="fs")
    args = ap.parse_args(argv)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, threads "
          f"{numba.get_num_threads()}; numba {numba.__version__}, numpy {np.__version__}, "
          f"ase {ase.__version__}; {args.duration:g} fs, samples every {EVERY:g} fs")
    for name, steps, sync in PLANS:
        t, e = sampled(steps, args.duration)
        at = on_grid(t, sync)
        print(f"{name} (sync every {sync:g} fs): sync {e[at].std():.3e} eV ({at.sum()} "
              f"samples), between {e[~at].std():.3e} eV ({(~at).sum()})")
        if sync == 2.0:
            sparse = [e[on_grid(t, 6.0, k)].std() for k in (0.0, 2.0, 4.0)]
            print("  every 6 fs, offsets 0/2/4 fs: " + " / ".join(f"{s:.3e}" for s in sparse))
    return 0


if __name__ == "__main__":
    sys.exit(main())
