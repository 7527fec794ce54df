"""Polhodes of a free asymmetric top: the body angular momentum on its sphere |M| = const,
discrete (NO_SQUISH and Moser-Veselov, avimd.rigid) against the exact flow (Euler's equations
integrated by scipy at tight tolerance).

Each scheme keeps |M| (the Casimir) to round-off and the energy within a bounded error, so its
orbits stay on the sphere and close; the exact polhodes are the sphere's intersections with the
energy ellipsoids. Prints the largest change of |M| and of the energy per scheme, and writes a
plot of the orbits.

    python examples/polhodes.py [--step 0.2] [--time 60] [--out polhodes.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from avimd.rigid import (body_momentum, conjugate_momentum, moser_veselov_free,  # noqa: E402
                         no_squish_free)

INERTIA = np.array([1.0, 2.0, 3.0])  # [amu Å²]
STARTS = [np.array(m) for m in ([0.2, 0.98, 0.05], [0.9, 0.3, 0.3], [0.1, 0.3, 0.95],
                                [0.6, 0.75, 0.28])]


def energy(m):
    return 0.5 * np.sum(m * m / INERTIA)


def exact(m0, t_end, n):
    sol = solve_ivp(lambda _, m: np.cross(m, m / INERTIA), (0, t_end), m0, method="DOP853",
                    rtol=1e-12, atol=1e-14, t_eval=np.linspace(0, t_end, n))
    return sol.y.T


def discrete(scheme, m0, h, steps):
    out = np.empty((steps + 1, 3))
    out[0] = m0
    if scheme == "NO_SQUISH":
        q = np.array([1.0, 0.0, 0.0, 0.0])
        p = conjugate_momentum(q, m0)
        for s in range(steps):
            no_squish_free(q, p, INERTIA, h)
            out[s + 1] = body_momentum(q, p)
    else:
        rot, pi = np.eye(3), m0.copy()
        for s in range(steps):
            if moser_veselov_free(rot, pi, INERTIA, h) < 0:
                raise SystemExit(f"Moser-Veselov: no convergence at step {s} (h = {h})")
            out[s + 1] = pi
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=0.2, help="time step [ASE time]")
    ap.add_argument("--time", type=float, default=60.0, help="duration [ASE time]")
    ap.add_argument("--out", default="polhodes.png")
    args = ap.parse_args()
    steps = int(round(args.time / args.step))
    fig = plt.figure(figsize=(9, 4.5))
    for col, scheme in enumerate(("NO_SQUISH", "Moser-Veselov")):
        ax = fig.add_subplot(1, 2, col + 1, projection="3d")
        worst_m, worst_e = 0.0, 0.0
        for m0 in STARTS:
            m0 = m0 / np.linalg.norm(m0)
            ref = exact(m0, args.time, 2000)
            orbit = discrete(scheme, m0, args.step, steps)
            worst_m = max(worst_m, np.abs(np.linalg.norm(orbit, axis=1) - 1.0).max())
            worst_e = max(worst_e, np.abs([energy(m) / energy(m0) - 1 for m in orbit]).max())
            ax.plot(*ref.T, color="0.6", lw=2.5)
            ax.plot(*orbit.T, ".", ms=2)
        ax.set_title(f"{scheme}, h = {args.step:g}")
        ax.set_xlabel("M1")
        ax.set_ylabel("M2")
        ax.set_zlabel("M3")
        print(f"{scheme}: {steps} steps of {args.step:g}; max ||M| - |M0|| / |M0| = "
              f"{worst_m:.1e}; max |E / E0 - 1| = {worst_e:.1e}")
    fig.suptitle("body angular momentum: exact polhodes (grey) and discrete orbits (dots)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
