"""Momentum maps of N particles with pair forces on incommensurate steps: the AVI keeps both,
a non-variational asynchronous scheme loses the angular one, velocity Verlet keeps both.

Six atoms (argon masses) joined by a spring between every pair (15 ``HarmonicBond``
subsystems, central forces: V is invariant under translations and rotations), each pair on
its own step h_k = h (1 + frac(k phi)) with phi the golden ratio (no two steps commensurate),
start with a random drift and spin. Three runs over the same time, each written as an ASE
``.traj`` and read back through ``avimd check``:

* **AVI** (avimd): at an event of pair K at time t its two atoms are drifted to t, the force
  is evaluated there and both are kicked: linear and angular momentum exact (discrete Noether);
* **asynchronous, undrifted** (plain numpy, the same steps): each event evaluates the pair's
  force at the atoms' positions as they were last updated (each at its own time), then drifts
  and kicks them. The impulses stay equal and opposite, so P is still kept, but they no longer
  point along the pair's separation at the kick's time: L drifts;
* **velocity Verlet** (avimd, every pair on the smallest step h): both exact.

    python examples/momentum_maps.py [--time-fs 2000] [--out momentum_maps.png]
"""

import argparse
import heapq
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from ase import Atoms, units  # noqa: E402
from ase.io.trajectory import Trajectory  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from avimd.cli import main as avimd_cli  # noqa: E402
from avimd.diagnostics import read_series  # noqa: E402
from avimd.io.traj import TrajWriter  # noqa: E402
from potentials import HarmonicBond  # noqa: E402

N, K_SPRING, R0 = 6, 0.05, 3.8  # atoms, eV/Å², Å
H = 2.0 * units.fs  # the smallest step
PAIRS = [(i, j) for i in range(N) for j in range(i + 1, N)]
STEPS = [H * (1.0 + (k * 0.5 * (1.0 + 5 ** 0.5)) % 1.0) for k in range(len(PAIRS))]


def cluster(seed=3):
    """An octahedron of argon atoms, jittered, with a random drift and spin."""
    rng = np.random.default_rng(seed)
    x = np.array([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)],
                 float) * R0 / np.sqrt(2.0) + rng.normal(scale=0.2, size=(N, 3))
    atoms = Atoms(f"Ar{N}", positions=x)
    v = rng.normal(scale=0.01, size=(N, 3)) + np.cross([0.0, 0.0, 0.004], x)
    atoms.set_velocities(v)
    return atoms


def springs(one_step=False):
    return [Subsystem(HarmonicBond([p], K_SPRING, R0), H if one_step else h, name=f"{p[0]}-{p[1]}")
            for p, h in zip(PAIRS, STEPS)]


def run_avimd(atoms, subsystems, duration, interval, path):
    sim = Simulation(atoms, subsystems)
    writer = TrajWriter(path, sim, overwrite=True)
    writer.write()
    sim.run(duration, writers=[writer], interval=interval)
    writer.close()


def run_undrifted(atoms, duration, interval, path):
    """The asynchronous scheme without the drift before the force (see the module docstring),
    written at every interval with positions drifted to the frame's time."""
    x, v = atoms.positions.copy(), atoms.get_velocities()
    inv_m = 1.0 / atoms.get_masses()
    t_last = np.zeros(N)
    queue = [(0.0, k) for k in range(len(PAIRS))]
    ticks = [0] * len(PAIRS)
    with Trajectory(str(path), "w") as traj:
        for n in range(int(round(duration / interval)) + 1):
            t_frame = n * interval
            while queue[0][0] <= t_frame + 1e-9 * H:
                t, k = heapq.heappop(queue)
                i, j = PAIRS[k]
                d = x[i] - x[j]  # where the atoms were last left, each at its own time
                r = np.linalg.norm(d)
                f = -K_SPRING * (r - R0) * d / r
                for a in (i, j):  # drift, then kick with the stale force
                    x[a] += v[a] * (t - t_last[a])
                    t_last[a] = t
                w = 0.5 * STEPS[k] if ticks[k] == 0 else STEPS[k]
                v[i] += w * f * inv_m[i]
                v[j] -= w * f * inv_m[j]
                ticks[k] += 1
                heapq.heappush(queue, (ticks[k] * STEPS[k], k))
            frame = atoms.copy()
            frame.positions = x + v * (t_frame - t_last)[:, None]
            frame.set_velocities(v)
            frame.info["time"] = t_frame
            traj.write(frame)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-fs", type=float, default=2000.0, help="duration [fs]")
    parser.add_argument("--out", default="momentum_maps.png", help="figure file")
    args = parser.parse_args()
    duration, interval = args.time_fs * units.fs, 20.0 * units.fs
    print(f"{N} atoms, {len(PAIRS)} spring subsystems on steps "
          f"{min(STEPS) / units.fs:.3f}..{max(STEPS) / units.fs:.3f} fs (h (1 + frac(k phi))), "
          f"{args.time_fs:g} fs, frames every {interval / units.fs:g} fs")
    runs = {"AVI (avimd)": "avi.traj", "asynchronous, undrifted forces": "undrifted.traj",
            "velocity Verlet (avimd, h)": "verlet.traj"}
    fig, (ax_p, ax_l) = plt.subplots(1, 2, figsize=(11, 4.2))
    with tempfile.TemporaryDirectory() as tmp:
        paths = {name: Path(tmp) / file for name, file in runs.items()}
        run_avimd(cluster(), springs(), duration, interval, paths["AVI (avimd)"])
        run_undrifted(cluster(), duration, interval, paths["asynchronous, undrifted forces"])
        run_avimd(cluster(), springs(one_step=True), duration, interval,
                  paths["velocity Verlet (avimd, h)"])
        for name, path in paths.items():
            print(f"\n{name}: avimd check {path.name}")
            status = avimd_cli(["check", str(path), "--tol-momentum", "1e-10"])
            t, series, _ = read_series(path)
            dp = np.linalg.norm(series["linear_momentum"] - series["linear_momentum"][0],
                                axis=1) / series["momentum_scale"][0]
            dl = np.linalg.norm(series["angular_momentum"] - series["angular_momentum"][0],
                                axis=1) / series["angular_momentum_scale"][0]
            print(f"{name}: max |P - P0| / sum|m v| = {dp.max():.2e}, "
                  f"max |L - L0| / sum|x × m v| = {dl.max():.2e}, avimd check exit {status}")
            ax_p.semilogy(t * 1000.0, np.maximum(dp, 1e-17), label=name)
            ax_l.semilogy(t * 1000.0, np.maximum(dl, 1e-17), label=name)
    ax_p.set(xlabel="t [fs]", ylabel="|P - P0| / Σ|m v|", title="linear momentum")
    ax_l.set(xlabel="t [fs]", ylabel="|L - L0| / Σ|x × m v|", title="angular momentum")
    ax_l.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
