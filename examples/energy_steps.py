"""Energy-conserving time adaptation on the pendulum and a 13-atom argon cluster: each event
solves the discrete energy equation for its subsystem's next time (avimd.EnergySteppingAVI,
Kane, Marsden and Ortiz 1999), against the fixed-step AVI on the same nominal steps and on the
step that costs as many force evaluations.

* **Pendulum**: a bob of 1 amu on a 1 Å rod under m g = 1 eV/Å, in its arc-length coordinate s
  (a particle on a line, V = m g l (1 - cos(s / l)), a ``CustomPotential``), released at rest
  from theta0 (small-swing period 2 pi ASE time units, 64.3 fs).
* **Ar13**: an icosahedral argon cluster (Lennard-Jones pairs, eps 0.0104 eV, sigma 3.4 Å) at
  about 30 K, its pairs split at 1.3 sigma into a near subsystem on h and a far one on
  h * golden ratio (an AVI plan with shared atoms).

Printed per system: the largest reported-state energy error |E - E0| [eV] and its drift, the
discrete energy E_d's largest deviation, fallbacks (events with no step in the band), force
evaluations, wall time and the momenta. The figure: energy error against time for both
integrators and the steps the energy equation chose.

    python examples/energy_steps.py [--periods 20] [--cluster-ps 10] [--out energy_steps.png]
"""

import argparse
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from ase import Atoms, units  # noqa: E402
from ase.cluster import Icosahedron  # noqa: E402
from numba import njit  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from avimd.energy_steps import EnergySteppingAVI  # noqa: E402
from potentials import KERNEL_SIGNATURE, CustomPotential, LJCoulombPairs  # noqa: E402

EPS, SIG = 0.0104, 3.4  # argon [eV], [Å]
PERIOD = 2 * np.pi  # small-swing period of the pendulum [ASE time]


@njit(KERNEL_SIGNATURE, cache=True)
def pendulum_kernel(x, box, idx, params, iwork, fwork, forces):
    """V = m g l (1 - cos(s / l)) of the arc length s = x[0, 0]; params [[m g l, l]]."""
    mgl, length = params[0, 0], params[0, 1]
    forces[0, 0] -= mgl / length * np.sin(x[0, 0] / length)
    return mgl * (1.0 - np.cos(x[0, 0] / length))


def pendulum(theta0, h):
    atoms = Atoms("X", positions=[(theta0, 0.0, 0.0)], masses=[1.0])
    pot = CustomPotential(pendulum_kernel, params=[[1.0, 1.0]], translation_invariant=False,
                          rotation_invariant=False, name="pendulum")
    return atoms, [Subsystem(pot, h, name="pendulum")]


def cluster(h):
    atoms = Icosahedron("Ar", 2, latticeconstant=5.26)
    atoms.positions -= atoms.get_center_of_mass()
    rng = np.random.default_rng(1)
    v = rng.normal(0.0, np.sqrt(units.kB * 30.0 / atoms.get_masses()[:, None]), (len(atoms), 3))
    v -= v.mean(axis=0)  # equal masses: no drift
    atoms.set_velocities(v)
    # no spin: subtract the rigid rotation that carries the angular momentum
    x = atoms.positions
    inertia = np.einsum("a,ab->", atoms.get_masses(), x * x) * np.eye(3) - \
        np.einsum("a,ai,aj->ij", atoms.get_masses(), x, x)
    omega = np.linalg.solve(inertia, np.cross(x, atoms.get_momenta()).sum(axis=0))
    atoms.set_velocities(v - np.cross(omega, x))
    n = len(atoms)
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    d = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    near = d < 1.3 * SIG
    golden = (1 + 5 ** 0.5) / 2
    return atoms, [Subsystem(LJCoulombPairs(pairs[near], 0.0, SIG, EPS), h, name="near"),
                   Subsystem(LJCoulombPairs(pairs[~near], 0.0, SIG, EPS), golden * h, name="far")]


def sample(make, duration, samples):
    """Run in ``samples`` pieces; the reported-state energy (and E_d) after each. The wall
    time [s] is a second, fresh run's in one call (no reports)."""
    run = make()
    t, e, ed = [], [], []
    for _ in range(samples):
        run.run(duration / samples)
        t.append(run.time)
        e.append(run.total_energy())
        ed.append(run.discrete_energy() if hasattr(run, "discrete_energy") else np.nan)
    timed = make()
    start = time.perf_counter()
    timed.run(duration)
    return run, np.array(t), np.array(e), np.array(ed), time.perf_counter() - start


def evaluations(run):
    return sum(run.force_evaluations.values())


def compare(label, build, h, duration, samples, e0, momenta=True):
    """Fixed-step AVI at h, energy steps at nominal h, fixed-step AVI at the step of equal cost."""
    Simulation(*build(h)).run(2 * h)  # compiled before the clocks start
    EnergySteppingAVI(*build(h)).run(2 * h)
    atoms, subs = build(h)
    p0 = atoms.get_momenta().sum(axis=0)
    l0 = np.cross(atoms.positions, atoms.get_momenta()).sum(axis=0)
    fixed, t_f, e_f, _, wall_f = sample(lambda: Simulation(*build(h)), duration, samples)
    adaptive, t_a, e_a, ed_a, wall_a = sample(lambda: EnergySteppingAVI(*build(h)), duration,
                                              samples)
    ratio = evaluations(adaptive) / evaluations(fixed)
    cheap, _, e_c, _, wall_c = sample(lambda: Simulation(*build(h / ratio)), duration, samples)
    drift = lambda e: e[-max(1, samples // 10):].mean() - e[:max(1, samples // 10)].mean()  # noqa
    print(f"{label}: nominal step {h / units.fs:.4g} fs, {duration / units.fs:.4g} fs")
    print(f"  {'':28s} {'max|E-E0| eV':>13s} {'drift eV':>10s} {'evaluations':>12s} "
          f"{'wall ms':>8s}")
    for name, e, run, wall in (("fixed-step AVI", e_f, fixed, wall_f),
                               ("energy steps", e_a, adaptive, wall_a),
                               (f"fixed-step AVI at h/{ratio:.1f}", e_c, cheap, wall_c)):
        print(f"  {name:28s} {np.abs(e - e0).max():13.3e} {drift(e):10.2e} "
              f"{evaluations(run):12d} {1e3 * wall:8.2f}")
    events = adaptive.n_events
    fallbacks = sum(adaptive.fallbacks.values())
    print(f"  energy steps: max|E_d - E_d(0)| = {np.abs(ed_a - adaptive.initial_energy).max():.3e}"
          f" eV (solver tolerance {adaptive.tolerance:.1e} eV), fallbacks {fallbacks} of "
          f"{events} events ({100 * fallbacks / events:.0f}%), energy defect "
          f"{adaptive.energy_defect:.3e} eV")
    print("  steps taken (x nominal): " + ", ".join(
        f"{n} {a / s.dt:.2f}-{b / s.dt:.2f}" for (n, (a, b)), s in
        zip(adaptive.step_range.items(), subs)))
    if momenta:
        print(f"  |P - P0| = {np.abs(adaptive.linear_momentum() - p0).max():.1e} amu Å / ASE "
              f"time, |L - L0| = {np.abs(adaptive.angular_momentum() - l0).max():.1e} amu Å² / "
              "ASE time (energy steps)")
    return t_f, e_f, t_a, e_a


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=float, default=20.0, help="pendulum periods")
    parser.add_argument("--theta0", type=float, default=2.6, help="pendulum release [rad]")
    parser.add_argument("--step", type=float, default=0.1, help="pendulum step [ASE time]")
    parser.add_argument("--cluster-ps", type=float, default=10.0, help="Ar13 run [ps]")
    parser.add_argument("--cluster-step-fs", type=float, default=5.0, help="Ar13 step [fs]")
    parser.add_argument("--samples", type=int, default=400)
    parser.add_argument("--out", default="energy_steps.png")
    args = parser.parse_args(argv)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    e0 = 1.0 - np.cos(args.theta0)
    t_f, e_f, t_a, e_a = compare(f"pendulum, theta0 = {args.theta0} rad",
                                 lambda h: pendulum(args.theta0, h), args.step,
                                 args.periods * PERIOD, args.samples, e0, momenta=False)
    axes[0].plot(t_f / units.fs, e_f - e0, label="fixed-step AVI")
    axes[0].plot(t_a / units.fs, e_a - e0, label="energy steps")
    axes[0].set(title=f"pendulum, theta0 = {args.theta0}", xlabel="t [fs]", ylabel="E - E0 [eV]")
    axes[0].legend()
    atoms, subs = cluster(args.cluster_step_fs * units.fs)
    e0 = Simulation(atoms, subs).total_energy()
    t_f, e_f, t_a, e_a = compare("Ar13, near/far split", cluster, args.cluster_step_fs * units.fs,
                                 args.cluster_ps * 1000 * units.fs, args.samples, e0)
    axes[1].plot(t_f / units.fs / 1000, e_f - e0, label="fixed-step AVI")
    axes[1].plot(t_a / units.fs / 1000, e_a - e0, label="energy steps")
    axes[1].set(title="Ar13, near h / far 1.618 h", xlabel="t [ps]", ylabel="E - E0 [eV]")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
