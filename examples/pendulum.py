"""The simple pendulum under explicit Euler, implicit Euler and a variational integrator: the
lecture's three phase portraits and energies in one figure.

A bob of mass m = 1 amu hangs from a fixed pivot on a rod of length l = 1 Å, in a uniform field
F = m g = 1 eV/Å (g = 1 Å per ASE time unit squared, so sqrt(g / l) = 1 per ASE time unit and
the small-swing period is 2 pi ASE time units, 64.3 fs). Explicit and implicit Euler integrate
theta'' = -(g / l) sin(theta) in plain numpy; the variational one is avimd itself: the bob in
a ``UniformField`` subsystem, held on its circle by a ``BondConstraints`` to the pivot (frozen
by ASE's ``FixAtoms``), which is RATTLE, the discrete Lagrange-d'Alembert flow on the
constraint manifold. Explicit Euler's orbits spiral out and its energy grows, implicit Euler's
spiral in and decay, the variational orbits close and its energy error stays bounded; its
period is checked against the exact one, 4 sqrt(l / g) K(sin^2(theta0 / 2)).

    python examples/pendulum.py [--step 0.1] [--time 30] [--out pendulum.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from ase import Atoms, units  # noqa: E402
from ase.constraints import FixAtoms  # noqa: E402
from scipy.special import ellipk  # noqa: E402

from avimd import BondConstraints, Simulation, Subsystem  # noqa: E402
from potentials import UniformField  # noqa: E402

LENGTH, MASS, FORCE = 1.0, 1.0, 1.0  # Å, amu, eV/Å
OMEGA2 = FORCE / (MASS * LENGTH)  # g / l [1 / ASE time^2]
STARTS = (0.6, 1.5, 2.6)  # theta0 [rad], released at rest


def energy(theta, omega):
    """E = m l^2 omega^2 / 2 + m g l (1 - cos theta) [eV]."""
    return MASS * LENGTH ** 2 * (0.5 * omega ** 2 + OMEGA2 * (1.0 - np.cos(theta)))


def explicit_euler(theta0, h, steps):
    th, om = np.empty(steps + 1), np.empty(steps + 1)
    th[0], om[0] = theta0, 0.0
    for n in range(steps):
        th[n + 1] = th[n] + h * om[n]
        om[n + 1] = om[n] - h * OMEGA2 * np.sin(th[n])
    return th, om


def implicit_euler(theta0, h, steps):
    """theta_{n+1} = theta_n + h omega_{n+1}, omega_{n+1} = omega_n - h (g/l) sin theta_{n+1},
    solved by Newton's method for theta_{n+1} to round-off."""
    th, om = np.empty(steps + 1), np.empty(steps + 1)
    th[0], om[0] = theta0, 0.0
    for n in range(steps):
        x = th[n] + h * om[n]
        for _ in range(50):
            f = x - th[n] - h * om[n] + h * h * OMEGA2 * np.sin(x)
            dx = f / (1.0 + h * h * OMEGA2 * np.cos(x))
            x -= dx
            if abs(dx) < 1e-15:
                break
        th[n + 1] = x
        om[n + 1] = (x - th[n]) / h
    return th, om


def variational(theta0, h, steps):
    """avimd: the bob under the field on its rod (RATTLE), sampled at every step. Returns
    theta, omega, avimd's own total energy and the largest rod-length error [Å]."""
    atoms = Atoms("XH", positions=[(0, 0, 0), (LENGTH * np.sin(theta0), 0,
                                                -LENGTH * np.cos(theta0))])
    atoms.set_masses([1.0, MASS])
    atoms.set_constraint(FixAtoms(indices=[0]))
    sim = Simulation(atoms, [Subsystem(UniformField([0.0, 0.0, -FORCE]), h, particles=[1],
                                       name="gravity")],
                     constraints=[BondConstraints([(0, 1)], lengths=[LENGTH], tol=1e-13)])
    th, om, e, rod = [], [], [], 0.0
    for n in range(steps + 1):
        if n:
            sim.run(h)
        x, v = sim.get_positions()[1], sim.get_velocities()[1]
        th.append(np.arctan2(x[0], -x[2]))
        om.append((-x[2] * v[0] + x[0] * v[2]) / (x[0] ** 2 + x[2] ** 2))
        e.append(sim.total_energy() + FORCE * LENGTH)  # V = F z: zero at the bottom
        rod = max(rod, abs(np.linalg.norm(x) - LENGTH))
    return np.unwrap(th), np.array(om), np.array(e), rod


def period(t, theta):
    """Mean time between successive upward zero crossings of theta (interpolated)."""
    up = np.flatnonzero((theta[:-1] < 0) & (theta[1:] >= 0))
    times = t[up] - theta[up] * (t[up + 1] - t[up]) / (theta[up + 1] - theta[up])
    return float(np.mean(np.diff(times))) if len(times) > 1 else float("nan")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.1, help="step h [ASE time units]")
    parser.add_argument("--time", type=float, default=30.0, help="duration [ASE time units]")
    parser.add_argument("--out", default="pendulum.png", help="figure file")
    args = parser.parse_args()
    h, steps = args.step, int(round(args.time / args.step))
    t = np.arange(steps + 1) * h
    print(f"pendulum: l = {LENGTH} Å, m = {MASS} amu, g = {OMEGA2} Å/t² (t = ASE time unit, "
          f"{1 / units.fs:.2f} fs), h = {h} t ({h / units.fs:.3f} fs), {steps} steps")
    names = ("explicit Euler", "implicit Euler", "variational (avimd RATTLE)")
    fig, axes = plt.subplots(2, 2, figsize=(10, 8))
    ax_phase = dict(zip(names, axes.ravel()[:3]))
    ax_energy = axes[1, 1]
    colours = dict(zip(names, ("tab:red", "tab:blue", "tab:green")))
    print(f"{'integrator':28s} {'theta0':>6s} {'E_end / E0 - 1':>15s} {'max |E/E0 - 1|':>15s}")
    for k, theta0 in enumerate(STARTS):
        runs = {"explicit Euler": explicit_euler(theta0, h, steps),
                "implicit Euler": implicit_euler(theta0, h, steps)}
        th, om, e_avimd, rod = variational(theta0, h, steps)
        runs["variational (avimd RATTLE)"] = (th, om)
        e0 = energy(theta0, 0.0)
        for name, (th_i, om_i) in runs.items():
            e = e_avimd if name.startswith("variational") else energy(th_i, om_i)
            rel = e / e0 - 1.0
            print(f"{name:28s} {theta0:6.2f} {rel[-1]:+15.3e} {np.abs(rel).max():15.3e}")
            wrapped = np.angle(np.exp(1j * th_i))  # theta on (-pi, pi]: the cylinder
            ax_phase[name].plot(wrapped, om_i, ".", ms=1.5, color=f"C{k}")
            if k == 1:
                ax_energy.plot(t, e, color=colours[name], label=name)
        exact = 4.0 * np.sqrt(1.0 / OMEGA2) * ellipk(np.sin(theta0 / 2.0) ** 2)
        print(f"  variational period {period(t, th):.5f} t against the exact {exact:.5f} t "
              f"(relative {period(t, th) / exact - 1.0:+.2e}); rod length error "
              f"{rod:.1e} Å")
    for name, ax in ax_phase.items():
        ax.set(xlabel="θ [rad]", ylabel="dθ/dt [1 / ASE time unit]", xlim=(-np.pi, np.pi),
               title=f"{name}, θ0 = {', '.join(str(s) for s in STARTS)}")
    ax_energy.set(xlabel="t [ASE time units]", ylabel="E [eV]",
                  title=f"energy, θ0 = {STARTS[1]}, h = {h}")
    ax_energy.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
