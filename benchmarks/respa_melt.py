"""Bead-spring melt: avimd against LAMMPS ``run_style respa`` from the same state.

96 chains of 32 beads at number density 0.85 (reduced units), harmonic bonds (LAMMPS
K = 2500 epsilon/sigma^2, i.e. k = 5000 in avimd's 1/2 k convention, r0 = 1), LJ smoothly
tapered between 2.0 and 2.5 sigma (LAMMPS ``lj/mdf 2.0 2.5``, avimd ``switch=2.0``), bonded
pairs excluded from LJ (``special_bonds lj 0 1 1``). Bonds on dt = 0.002 tau, LJ on 4 dt, 10 tau
of NVE. Prints wall time and the standard deviation of the total energy sampled every 0.04 tau,
for velocity Verlet at dt and the two-level split, in each code, one thread.

OpenMM (CPU platform, one thread) runs the same state with ``VerletIntegrator`` and
``MTSIntegrator`` (LJ in force group 0 on 4 dt, bonds in group 1 on dt). Its ``NonbondedForce``
has no MDF taper, so it uses OpenMM's own switch over the same 2.0-2.5 sigma range: the same cost
class, not the same trajectory.

    python benchmarks/respa_melt.py [--tau 10]
"""

import argparse
import ctypes
import os
import sys
import tempfile
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from avimd.build import bead_spring_melt  # noqa: E402
from potentials import HarmonicBond, LennardJones  # noqa: E402

parser = argparse.ArgumentParser()
parser.add_argument("--tau", type=float, default=10.0)
parser.add_argument("--chains", type=int, default=96)
args = parser.parse_args()
DT, SAMPLE = 0.002, 0.04
atoms = bead_spring_melt(n_chains=args.chains)
bonds = atoms.info["bonds"]
n_samples = int(round(args.tau / SAMPLE))
print(f"melt: {len(atoms)} beads, {len(bonds)} bonds, box {np.round(atoms.cell.lengths(), 3)}, "
      f"{args.tau:g} tau, one thread")


def avimd_run(h_pair):
    subs = [Subsystem(HarmonicBond(bonds, 5000.0, 1.0), DT, name="bonds"),
            Subsystem(LennardJones(1.0, 1.0, 2.5, skin=0.4, switch=2.0, exclusions=bonds), h_pair,
                      name="lj")]
    sim = Simulation(atoms, subs)
    e = [sim.total_energy()]
    t0 = time.perf_counter()
    for _ in range(n_samples):
        sim.run(SAMPLE)
        e.append(sim.total_energy())
    return time.perf_counter() - t0, np.std(e), sim.force_evaluations


def lammps_run(respa):
    ctypes.CDLL(os.path.join(sys.prefix, "lib", "libmpi.so.12"), mode=ctypes.RTLD_GLOBAL)
    from lammps import lammps

    L = atoms.cell.lengths()
    with tempfile.NamedTemporaryFile("w", suffix=".data", delete=False) as fh:
        fh.write(f"melt\n\n{len(atoms)} atoms\n{len(bonds)} bonds\n1 atom types\n1 bond types\n"
                 f"0 {L[0]} xlo xhi\n0 {L[1]} ylo yhi\n0 {L[2]} zlo zhi\n\nMasses\n\n1 1.0\n\n"
                 "Atoms # bond\n\n")
        mol = np.arange(len(atoms)) // 32 + 1
        for i, (x, y, z) in enumerate(atoms.positions):
            fh.write(f"{i + 1} {mol[i]} 1 {x:.17g} {y:.17g} {z:.17g}\n")
        fh.write("\nVelocities\n\n")
        for i, (vx, vy, vz) in enumerate(atoms.get_velocities()):
            fh.write(f"{i + 1} {vx:.17g} {vy:.17g} {vz:.17g}\n")
        fh.write("\nBonds\n\n")
        for k, (i, j) in enumerate(bonds):
            fh.write(f"{k + 1} 1 {i + 1} {j + 1}\n")
        data = fh.name
    log = data + ".log"
    lmp = lammps(cmdargs=["-screen", "none", "-log", log])
    lmp.commands_string(f"""
        units lj
        atom_style bond
        read_data {data}
        pair_style lj/mdf 2.0 2.5
        pair_coeff 1 1 1.0 1.0
        bond_style harmonic
        bond_coeff 1 2500.0 1.0
        special_bonds lj 0.0 1.0 1.0
        neighbor 0.4 bin
        neigh_modify every 1 delay 0 check yes
        fix 1 all nve
        thermo_style custom step etotal
        thermo_modify norm no format float %.15g
    """)
    if respa:
        lmp.commands_string(f"timestep {4 * DT}\nrun_style respa 2 4 bond 1 pair 2")
        per_sample = int(round(SAMPLE / (4 * DT)))
    else:
        lmp.command(f"timestep {DT}")
        per_sample = int(round(SAMPLE / DT))
    lmp.command(f"thermo {per_sample}")
    t0 = time.perf_counter()
    lmp.command(f"run {n_samples * per_sample}")  # one run; energies read from the log
    wall = time.perf_counter() - t0
    lmp.close()
    e = []
    for line in open(log):
        words = line.split()
        if len(words) == 2 and words[0].isdigit():
            try:
                e.append(float(words[1]))
            except ValueError:
                pass
    os.unlink(data)
    os.unlink(log)
    assert len(e) == n_samples + 1, len(e)
    return wall, np.std(e)


def openmm_run(mts):
    import openmm
    from ase import units

    ev = units.mol / units.kJ  # kJ/mol per eV
    ps = 1000 * units.fs  # ASE time units per ps
    amu = units._amu * units._Nav * 1e3  # g/mol per amu with ASE's constants
    system = openmm.System()
    L = atoms.cell.lengths() / 10
    system.setDefaultPeriodicBoxVectors(*(openmm.Vec3(*(np.eye(3)[d] * L[d])) for d in range(3)))
    for m in atoms.get_masses():
        system.addParticle(m * amu)
    bond = openmm.HarmonicBondForce()
    for i, j in bonds:
        bond.addBond(int(i), int(j), 0.1, 5000.0 * ev * 100)
    bond.setForceGroup(1)
    lj = openmm.NonbondedForce()
    lj.setNonbondedMethod(openmm.NonbondedForce.CutoffPeriodic)
    lj.setCutoffDistance(0.25)
    lj.setUseSwitchingFunction(True)
    lj.setSwitchingDistance(0.20)
    lj.setUseDispersionCorrection(False)
    for _ in range(len(atoms)):
        lj.addParticle(0.0, 0.1, 1.0 * ev)
    for i, j in bonds:
        lj.addException(int(i), int(j), 0.0, 0.1, 0.0)
    lj.setForceGroup(0)
    system.addForce(bond)
    system.addForce(lj)
    h = DT / ps  # DT ASE time units, in ps
    if mts:
        integrator = openmm.MTSIntegrator(4 * h, [(0, 1), (1, 4)])
        per_sample = int(round(SAMPLE / (4 * DT)))
    else:
        integrator = openmm.VerletIntegrator(h)
        per_sample = int(round(SAMPLE / DT))
    platform = openmm.Platform.getPlatformByName("CPU")
    context = openmm.Context(system, integrator, platform, {"Threads": "1"})
    context.setPositions(atoms.positions / 10)
    context.setVelocities(atoms.get_velocities() / 10 * ps)

    def energy():
        st = context.getState(getEnergy=True)
        return (st.getPotentialEnergy()._value + st.getKineticEnergy()._value) / ev

    e = [energy()]
    t0 = time.perf_counter()
    for _ in range(n_samples):
        integrator.step(per_sample)
        e.append(energy())
    return time.perf_counter() - t0, np.std(e)


Simulation(bead_spring_melt(24, 16), [Subsystem(LennardJones(1, 1, 2.5, switch=2.0), DT)]).run(DT)
rows = []
for name, h in (("avimd VV dt", DT), ("avimd bonds dt / LJ 4 dt", 4 * DT)):
    wall, std, ev = avimd_run(h)
    rows.append((name, wall, std))
    print(f"{name:<34} wall {wall:7.2f} s   std E {std:.4e}   evaluations {ev}", flush=True)
peers = (("LAMMPS", lammps_run, (("LAMMPS verlet dt", False),
                                 ("LAMMPS respa 2 4 bond 1 pair 2", True))),
         ("OpenMM", openmm_run, (("OpenMM CPU Verlet dt", False),
                                 ("OpenMM CPU MTSIntegrator 4 dt/dt", True))))
for peer, run, variants in peers:
    try:
        for name, mts in variants:
            wall, std = run(mts)
            rows.append((name, wall, std))
            print(f"{name:<34} wall {wall:7.2f} s   std E {std:.4e}", flush=True)
    except ImportError as err:
        print(f"{peer} not available ({err})")
names = {r[0]: r[1:] for r in rows}
if "OpenMM CPU Verlet dt" in names:
    (ov, ovs), (om, oms) = names["OpenMM CPU Verlet dt"], names["OpenMM CPU MTSIntegrator 4 dt/dt"]
    am, ams = names["avimd bonds dt / LJ 4 dt"]
    print(f"OpenMM MTS / Verlet wall: {om / ov:.2f}, fluctuation ratio {oms / ovs:.2f}")
    print(f"avimd MTS wall / OpenMM CPU MTS wall: {am / om:.2f}")
if "LAMMPS verlet dt" in names:
    (av, avs), (am, ams) = names["avimd VV dt"], names["avimd bonds dt / LJ 4 dt"]
    (lv, lvs), (lr, lrs) = names["LAMMPS verlet dt"], names["LAMMPS respa 2 4 bond 1 pair 2"]
    print(f"\nLAMMPS respa / verlet wall: {lr / lv:.2f}, fluctuation ratio {lrs / lvs:.2f}")
    print(f"avimd MTS / VV wall: {am / av:.2f}, fluctuation ratio {ams / avs:.2f}")
    print(f"avimd MTS wall / LAMMPS respa wall: {am / lr:.2f}; "
          f"fluctuation avimd / LAMMPS: {ams / lrs:.2f}")
