"""Thermostats as subsystems: cost of a Langevin event, BAOAB's exactness on harmonic traps, and
an LJ liquid against OpenMM's LangevinMiddleIntegrator at the same state point.

    python benchmarks/langevin.py --part cost      # ns per particle per Langevin event
    python benchmarks/langevin.py --part baoab     # position variance at h omega = 1.5
    python benchmarks/langevin.py --part lj        # T and <PE> against OpenMM (if installed)

``cost``: avimd's Langevin event on N particles (a simulation of that subsystem alone: drift and
the exact OU update, counter-based noise) against ASE's ``Langevin.step`` with a force-free
calculator and OpenMM's CPU ``LangevinMiddleIntegrator`` on a system without forces, in the same
process, best of ``--repeats``; the ratios are per run.

``lj``: 256 argon atoms at a liquid state point (T* = 1, rho* = 0.8, cutoff 2.5 sigma, shifted),
a force on h and Langevin on h at phase 1/2 (BAOAB, as OpenMM's LangevinMiddleIntegrator), same
h, friction and temperature; mean kinetic temperature and potential energy with their standard
errors (block averages of 20 blocks).
"""

import argparse
import math
import time

import numpy as np
from ase import Atoms, units

PS = 1000 * units.fs
EV = units.mol / units.kJ  # kJ/mol per eV
AMU = units._amu * units._Nav * 1e3  # g/mol per amu (ASE's constants)


def cost(n, events, repeats):
    from ase.calculators.calculator import Calculator, all_changes
    from ase.md.langevin import Langevin as AseLangevin

    from avimd import Langevin, Simulation

    rng = np.random.default_rng(0)
    atoms = Atoms(f"Ar{n}", positions=rng.uniform(0, 100, (n, 3)))
    atoms.set_velocities(rng.normal(scale=0.003, size=(n, 3)))
    h = 2 * units.fs

    class Zero(Calculator):
        implemented_properties = ["energy", "forces"]

        def calculate(self, atoms=None, properties=("energy",), system_changes=all_changes):
            super().calculate(atoms, properties, system_changes)
            self.results = {"energy": 0.0, "forces": np.zeros((len(self.atoms), 3))}

    rows = {}
    for r in range(repeats):
        sim = Simulation(atoms, [Langevin(300.0, 1.0 / PS, h)], max_displacement=None)
        sim.run(10 * h)
        t0 = time.perf_counter()
        sim.run(events * h)
        rows.setdefault("avimd Langevin event", []).append(
            (time.perf_counter() - t0) / events / n * 1e9)

        a = atoms.copy()
        a.calc = Zero()
        dyn = AseLangevin(a, h, temperature_K=300.0, friction=1.0 / PS, rng=np.random)
        dyn.run(2)
        t0 = time.perf_counter()
        dyn.run(events)
        total = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(events):
            a.calc.results = {}
            a.calc.calculate(a, ["forces"])
        forces = time.perf_counter() - t0
        rows.setdefault("ASE Langevin.step - forces", []).append(
            (total - forces) / events / n * 1e9)
        try:
            import openmm
        except ImportError:
            continue
        system = openmm.System()
        for _ in range(n):
            system.addParticle(39.948)
        integ = openmm.LangevinMiddleIntegrator(300.0, 1.0, h / PS)
        ctx = openmm.Context(system, integ, openmm.Platform.getPlatformByName("CPU"),
                             {"Threads": "1"})
        ctx.setPositions(atoms.positions / 10)
        ctx.setVelocitiesToTemperature(300.0)
        integ.step(10)
        ctx.getState(getPositions=True)
        t0 = time.perf_counter()
        integ.step(events)
        ctx.getState(getPositions=True)  # the steps are done when the state is read
        rows.setdefault("OpenMM CPU LangevinMiddle step (no forces)", []).append(
            (time.perf_counter() - t0) / events / n * 1e9)
    ours = rows["avimd Langevin event"]
    print(f"Langevin on {n} particles, {events} events, {repeats} repeats "
          "(ns per particle per event; min / max over repeats; ratio to avimd per repeat):")
    for name, ns in rows.items():
        ratio = [x / y for x, y in zip(ns, ours)]
        print(f"  {name:<44} {min(ns):7.2f} / {max(ns):7.2f}   x{min(ratio):.2f}-{max(ratio):.2f}")


def _trap(n, h_omega, phase, samples, seed=1):
    from numba import njit

    from avimd import Langevin, Simulation, Subsystem
    from potentials import KERNEL_SIGNATURE, CustomPotential

    @njit(KERNEL_SIGNATURE)
    def trap(x, box, idx, params, iw, fw, f):
        e = 0.0
        for i in range(x.shape[0]):
            for d in range(3):
                e += 0.5 * params[0, 0] * x[i, d] ** 2
                f[i, d] -= params[0, 0] * x[i, d]
        return e

    k, temp = 1.0, 300.0
    rng = np.random.default_rng(seed)
    atoms = Atoms(f"Ar{n}", positions=rng.normal(scale=0.1, size=(n, 3)))
    m = atoms.get_masses()[0]
    h = h_omega / math.sqrt(k / m)
    pot = CustomPotential(trap, params=[[k]], translation_invariant=False,
                          rotation_invariant=False)
    sim = Simulation(atoms, [Subsystem(pot, h), Langevin(temp, 1.0 / h, h, phase=phase,
                                                         seed=seed)], max_displacement=None)
    sim.run(100 * h)
    xs = []
    for _ in range(samples):
        sim.run(4 * h)
        xs.append(sim.get_positions())
    xs = np.array(xs)
    ratio = xs.var() / (units.kB * temp / k)
    blocks = np.array([b.var() for b in np.array_split(xs, 10)]) / (units.kB * temp / k)
    return ratio, blocks.std() / math.sqrt(len(blocks))


def baoab(n, samples):
    print(f"harmonic traps, {n} particles, force on h and Langevin on h (friction 1/h): "
          "<x^2> / (kT/k), exact = 1")
    print(f"  {'h omega':>7} {'phase 1/2 (BAOAB)':>22} {'phase 0 (at the kicks)':>26}")
    for h_omega in (0.5, 1.0, 1.5):
        a, ea = _trap(n, h_omega, 0.5, samples)
        b, eb = _trap(n, h_omega, 0.0, samples)
        print(f"  {h_omega:7.2f} {a:14.4f} +- {ea:.4f} {b:18.4f} +- {eb:.4f}")


def _block_mean(x, n_blocks=20):
    blocks = np.array([b.mean() for b in np.array_split(np.asarray(x), n_blocks)])
    return float(np.mean(x)), float(blocks.std(ddof=1) / math.sqrt(n_blocks))


def lj_state(cells=4, temp=120.0, h_fs=4.0, friction_ps=1.0, equil_ps=20.0, sample_ps=200.0,
             every_fs=40.0, seed=0):
    """``{"avimd": (T, dT, PE/atom, dPE), "OpenMM": ...}`` of the LJ liquid."""
    from ase.lattice.cubic import FaceCenteredCubic

    from avimd import Langevin, Simulation, Subsystem
    from avimd.system import maxwell_boltzmann
    from potentials import LennardJones

    eps, sig = 0.0104, 3.40
    rho = 0.8 / sig ** 3
    a = (4 / rho) ** (1 / 3)
    atoms = FaceCenteredCubic("Ar", size=(cells,) * 3, latticeconstant=a)
    n = len(atoms)
    rc = min(2.5 * sig, 0.49 * atoms.cell[0, 0])
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), temp, np.random.default_rng(seed)))
    h = h_fs * units.fs
    out = {}
    sim = Simulation(atoms, [Subsystem(LennardJones(epsilon=eps, sigma=sig, cutoff=rc), h),
                             Langevin(temp, friction_ps / PS, h, seed=seed)])
    sim.run(equil_ps * PS)
    ts, pes = [], []
    for _ in range(int(round(sample_ps * 1000 / every_fs))):
        sim.run(every_fs * units.fs)
        ts.append(2 * sim.kinetic_energy() / (3 * n * units.kB))
        pes.append(sim.potential_energy() / n)
    out["avimd BAOAB"] = _block_mean(ts) + _block_mean(pes)
    try:
        import openmm
    except ImportError:
        return out, n
    system = openmm.System()
    system.setDefaultPeriodicBoxVectors(*(np.eye(3) * atoms.cell[0, 0] / 10))
    for m in atoms.get_masses():
        system.addParticle(m * AMU)
    s, e, r = sig / 10, eps * EV, rc / 10
    shift = 4 * e * ((s / r) ** 12 - (s / r) ** 6)
    lj = openmm.CustomNonbondedForce(f"4*{e}*(({s}/r)^12-({s}/r)^6) - {shift}")
    lj.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffPeriodic)
    lj.setCutoffDistance(r)
    for _ in range(n):
        lj.addParticle([])
    system.addForce(lj)
    integ = openmm.LangevinMiddleIntegrator(temp, friction_ps, h_fs / 1000)
    integ.setRandomNumberSeed(seed + 1)
    ctx = openmm.Context(system, integ, openmm.Platform.getPlatformByName("CPU"))
    ctx.setPositions(atoms.positions / 10)
    ctx.setVelocities(atoms.get_velocities() / 10 * PS)
    integ.step(int(round(equil_ps * 1000 / h_fs)))
    ts, pes = [], []
    per = int(round(every_fs / h_fs))
    dof = 3 * n  # OpenMM's own temperature removes 3 with a CMMotionRemover: there is none
    for _ in range(int(round(sample_ps * 1000 / every_fs))):
        integ.step(per)
        st = ctx.getState(getEnergy=True)
        ke = st.getKineticEnergy().value_in_unit(openmm.unit.kilojoule_per_mole) / EV
        ts.append(2 * ke / (dof * units.kB))
        pes.append(st.getPotentialEnergy().value_in_unit(openmm.unit.kilojoule_per_mole)
                   / EV / n)
    out["OpenMM LangevinMiddle"] = _block_mean(ts) + _block_mean(pes)
    return out, n


def lj(sample_ps):
    out, n = lj_state(sample_ps=sample_ps)
    print(f"LJ liquid, {n} argon atoms, T = 120 K, rho* = 0.8, h = 4 fs, friction 1/ps, "
          f"{sample_ps:g} ps sampled (standard errors from 20 blocks):")
    print(f"  {'integrator':<24} {'T [K]':>16} {'PE [eV/atom]':>24}")
    for name, (t, dt, pe, dpe) in out.items():
        print(f"  {name:<24} {t:9.2f} +- {dt:4.2f} {pe:14.5f} +- {dpe:.5f}")
    if len(out) == 2:
        (a, b) = out.values()
        z = (a[2] - b[2]) / math.hypot(a[3], b[3])
        print(f"  PE difference: {a[2] - b[2]:+.5f} eV/atom = {z:+.2f} combined standard errors")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("cost", "baoab", "lj", "all"), default="all")
    ap.add_argument("--particles", type=int, default=100_000)
    ap.add_argument("--events", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--sample-ps", type=float, default=200.0)
    args = ap.parse_args()
    if args.part in ("cost", "all"):
        cost(args.particles, args.events, args.repeats)
    if args.part in ("baoab", "all"):
        baoab(1000, args.samples)
    if args.part in ("lj", "all"):
        lj(args.sample_ps)


if __name__ == "__main__":
    main()
