"""The GPU path (avimd.device) against the CPU path, on Numba's CUDA simulator where there is no
GPU (tests/conftest.py sets NUMBA_ENABLE_CUDASIM=1 before Numba is imported).

The simulator runs every thread in Python (about 0.1 s an event here), so the systems are
small and the runs short; what is checked is the device code itself: each kernel's energy and
forces against the CPU kernel, AVI trajectories against the CPU's, momentum to round-off, the
list build and its overflow recovery, failures, checkpoints across devices and refusals.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from ase import Atoms, units

from avimd import InputError, Simulation, SimulationError, Subsystem
from avimd.build import polymer_cluster, water_box
from potentials import (CustomPotential, Dihedral, HarmonicAngle, HarmonicBond, LennardJones,
                        Morse, NonBonded)

from conftest import lj_cluster, trap_kernel

pytestmark = pytest.mark.skipif(
    os.environ.get("NUMBA_ENABLE_CUDASIM") != "1" and not os.path.exists("/dev/nvidia0"),
    reason="neither a GPU nor Numba's CUDA simulator")

ROOT = Path(__file__).resolve().parents[1]


def polymer(n_chains=2, n_beads=8):
    """Bead-spring chains with bonds, angles, torsions and LJ on four incommensurate steps."""
    atoms, bonds, angles = polymer_cluster(n_chains=n_chains, n_beads=n_beads)
    torsions = np.array([(a, b, c, d) for a, b, c in angles for d in [c + 1]
                         if (c, d) in {tuple(p) for p in bonds}])

    def subsystems():
        return [Subsystem(HarmonicBond(bonds, k=2.0, r0=3.8), 4 * units.fs, name="bonds"),
                Subsystem(HarmonicAngle(angles, k=0.5, theta0=2.8), 4 * np.sqrt(2) * units.fs,
                          name="angles"),
                Subsystem(Dihedral(torsions, k=0.05, n=3, phi0=0.3), 7.1 * units.fs,
                          name="torsions"),
                Subsystem(LennardJones(epsilon=0.0104, sigma=3.4, cutoff=8.5),
                          4 * np.pi * units.fs, name="lj")]
    return atoms, subsystems


def small_water(n=27, split=(2.0, 2.8, 3.2, 4.0)):
    """27 flexible waters (a 9.3 Å box) with NonBonded in its four parts, exclusions and two
    1-4 pairs, and the bonds and angles."""
    atoms = water_box(n, seed=3)
    q = atoms.get_initial_charges()
    eps = np.where(atoms.numbers == 8, 0.006738, 0.0)
    sig = np.where(atoms.numbers == 8, 3.1655, 0.0)
    bonds, angles = np.array(atoms.info["bonds"]), np.array(atoms.info["angles"])
    intra = np.concatenate([bonds, angles[:, [0, 2]]])
    pairs14 = np.array([(0, 3), (4, 8)])  # two made-up inter-molecular 1-4 pairs

    def nb(part, split_=split):
        return NonBonded(q, eps, sig, cutoff=4.5, alpha=0.25, skin=0.4, exclusions=intra,
                         pairs14=pairs14, split=None if part == "all" else split_, part=part)

    return atoms, bonds, angles, nb


def cpu_energies_forces(atoms, subsystems):
    sim = Simulation(atoms, subsystems)
    return np.array(list(sim.potential_energy(per_subsystem=True).values())), sim.get_forces()


def device_energies_forces(atoms, subsystems):
    sim = Simulation(atoms, subsystems, device="cuda")
    return sim._device.energies_forces(sim, sim._x)


def test_device_kernels_equal_the_cpu_kernels_open_cluster():
    atoms, subsystems = polymer()
    lj = lj_cluster(n_side=3)
    cases = [(atoms, subsystems()),
             (lj, [Subsystem(LennardJones(epsilon=0.0104, sigma=3.4, cutoff=7.0, switch=5.5),
                             units.fs, name="lj_mdf"),
                   Subsystem(Morse(D=0.01, alpha=1.2, r0=3.9, cutoff=7.0), units.fs,
                             name="morse")])]
    for system, subs in cases:
        e_cpu, f_cpu = cpu_energies_forces(system, subs)
        e_dev, f_dev = device_energies_forces(system, subs)
        assert np.allclose(e_dev, e_cpu, rtol=1e-12, atol=1e-14), (e_dev, e_cpu)
        assert np.abs(f_dev - f_cpu).max() <= 1e-12 * np.abs(f_cpu).max()
        assert np.abs(f_cpu).max() > 0.01  # the forces are not trivially zero


def test_device_nonbonded_parts_equal_the_cpu_in_a_periodic_box():
    atoms, bonds, angles, nb = small_water()
    parts = ["all", "near", "mid", "far"]
    subs = [Subsystem(nb(p), units.fs, name=p) for p in parts] + [
        Subsystem(HarmonicBond(bonds, k=45.0, r0=1.012), units.fs, name="bonds"),
        Subsystem(HarmonicAngle(angles, k=3.2, theta0=1.97), units.fs, name="angles")]
    e_cpu, f_cpu = cpu_energies_forces(atoms, subs)
    e_dev, f_dev = device_energies_forces(atoms, subs)
    assert np.allclose(e_dev, e_cpu, rtol=1e-11, atol=1e-12), (e_dev, e_cpu)
    assert np.abs(f_dev - f_cpu).max() <= 1e-11 * np.abs(f_cpu).max()
    # the parts sum to the whole, on the device too
    assert e_dev[1:4].sum() == pytest.approx(e_dev[0], rel=1e-12)


def test_device_nonbonded_split_by_molecules_equals_the_cpu():
    """The water box's molecule split (near, middle band, far on the oxygens' distance, as the
    best AVI plan of examples/water_compare.toml): energies and forces, then a short AVI run."""
    from avimd.build import water_subsystems

    atoms = water_box(27, seed=3)
    steps = {"bonds": 0.15 * units.fs, "angles": 0.3 * units.fs, "near": 0.3 * units.fs,
             "mid": 6 / 7 * units.fs, "far": 2.4 * units.fs}

    def subs():
        return water_subsystems(atoms, steps, cutoff=4.6, alpha=0.25, skin=0.5,
                                split=(1.5, 2.5, 3.0, 3.8), split_by="molecule")
    e_cpu, f_cpu = cpu_energies_forces(atoms, subs())
    e_dev, f_dev = device_energies_forces(atoms, subs())
    assert np.allclose(e_dev, e_cpu, rtol=1e-11, atol=1e-12), (e_dev, e_cpu)
    assert np.abs(f_dev - f_cpu).max() <= 1e-11 * np.abs(f_cpu).max()
    cpu = Simulation(atoms, subs())
    dev = Simulation(atoms, subs(), device="cuda")
    cpu.run(2.4 * units.fs)
    dev.run(2.4 * units.fs)
    assert np.array_equal(cpu._j, dev._j)
    assert np.abs(dev.get_positions() - cpu.get_positions()).max() < 1e-11
    assert np.abs(dev.linear_momentum() - cpu.linear_momentum()).max() < 1e-12


def test_device_avi_trajectory_follows_the_cpu_and_conserves_momentum():
    atoms, subsystems = polymer()
    cpu = Simulation(atoms, subsystems())
    dev = Simulation(atoms, subsystems(), device="cuda")
    assert dev.device == "cuda" and cpu.device == "cpu"
    p0, l0 = dev.linear_momentum(), dev.angular_momentum()
    for _ in range(2):  # run(a); run(b): the host schedule continues across calls
        cpu.run(100 * units.fs)
        dev.run(100 * units.fs)
    assert np.array_equal(cpu._j, dev._j) and dev.time == cpu.time
    assert np.abs(dev.get_positions() - cpu.get_positions()).max() < 1e-10
    assert np.abs(dev._v - cpu._v).max() < 1e-12
    scale = np.abs(atoms.get_momenta()).sum()
    assert np.abs(dev.linear_momentum() - p0).max() < 1e-13 * scale
    assert np.abs(dev.angular_momentum() - l0).max() < 1e-12 * scale * 30
    assert dev.total_energy() == pytest.approx(cpu.total_energy(), rel=1e-10)
    assert dev.neighbor_list_builds()["lj"] >= 1


def test_device_periodic_lists_rebuild_and_grow_and_match_the_cpu():
    """A hot periodic Morse liquid (rebuilds every few events), with the device list and cell
    rows made too narrow: the overflow rewinds the round, grows them and retries."""
    atoms, _, _, _ = small_water()
    rng = np.random.default_rng(1)
    liquid = Atoms(f"Ar{len(atoms)}", positions=atoms.positions, cell=atoms.cell, pbc=True)
    liquid.set_velocities(rng.normal(scale=0.1, size=(len(liquid), 3)))

    def subs():
        return [Subsystem(Morse(D=0.01, alpha=1.5, r0=2.4, cutoff=4.0, skin=0.3),
                          0.5 * units.fs, name="morse"),
                Subsystem(LennardJones(epsilon=0.002, sigma=2.0, cutoff=3.0, skin=0.2),
                          0.5 * np.sqrt(3) * units.fs, name="lj")]
    cpu = Simulation(liquid, subs())
    dev = Simulation(liquid, subs(), device="cuda")
    lst = dev._device.events[0].list
    lst.width = 2
    lst.nb = dev._device.cuda.to_device(np.zeros((2, lst.n), np.int64))
    lst.cell_width = 1
    lst.members = dev._device.cuda.to_device(np.zeros((lst.max_cells, 1), np.int64))
    lst.rebuild()  # (its rows were built at t = 0 for the wide list)
    cpu.run(6 * units.fs)
    dev.run(6 * units.fs)
    assert lst.width > 2 and lst.cell_width > 1
    assert np.array_equal(cpu._j, dev._j)
    assert np.abs(dev.get_positions() - cpu.get_positions()).max() < 1e-10
    assert dev.neighbor_list_builds()["morse"] >= 2


def test_device_checkpoints_continue_on_the_cpu_and_back(tmp_path):
    atoms, subsystems = polymer(n_chains=1, n_beads=8)
    ref = Simulation(atoms, subsystems())
    ref.run(120 * units.fs)
    dev = Simulation(atoms, subsystems(), device="cuda")
    dev.run(40 * units.fs)
    dev.save_checkpoint(tmp_path / "dev.npz")
    cpu = Simulation.from_checkpoint(tmp_path / "dev.npz")
    assert cpu.device == "cpu"
    cpu.run(40 * units.fs)
    cpu.save_checkpoint(tmp_path / "cpu.npz")
    back = Simulation.from_checkpoint(tmp_path / "cpu.npz", device="cuda")
    assert back.device == "cuda"
    back.run(40 * units.fs)
    assert back.time == pytest.approx(ref.time) and np.array_equal(back._j, ref._j)
    assert np.abs(back.get_positions() - ref.get_positions()).max() < 1e-10


def test_ase_integrator_runs_on_the_device(tmp_path):
    from ase.io import read

    from avimd import AVI

    atoms, subsystems = polymer(n_chains=1, n_beads=6)
    ref = atoms.copy()
    for system, device in ((atoms, "cuda"), (ref, "cpu")):
        dyn = AVI(system, 4 * units.fs, subsystems(), device=device,
                  trajectory=str(tmp_path / f"{device}.traj"))
        dyn.run(5)
        assert dyn.sim.device == device
    assert np.abs(atoms.positions - ref.positions).max() < 1e-10
    assert len(read(tmp_path / "cuda.traj", ":")) == 6


def test_device_run_writes_h5md_that_avimd_check_passes(tmp_path):
    from avimd import H5MDWriter
    from avimd.cli import main

    atoms, subsystems = polymer(n_chains=1, n_beads=8)
    sim = Simulation(atoms, subsystems(), device="cuda")
    with H5MDWriter(tmp_path / "dev.h5md", sim) as writer:
        sim.run(60 * units.fs, writers=[writer], interval=20 * units.fs)
    assert main(["check", str(tmp_path / "dev.h5md"), "--tol-momentum", "1e-12"]) == 0


def test_device_set_state_restarts_as_on_the_cpu():
    atoms, subsystems = polymer(n_chains=1, n_beads=8)
    sims = [Simulation(atoms, subsystems()), Simulation(atoms, subsystems(), device="cuda")]
    for sim in sims:
        sim.run(20 * units.fs)
        sim.set_velocities(0.5 * sim.get_velocities())
        sim.run(20 * units.fs)
    assert np.abs(sims[0].get_positions() - sims[1].get_positions()).max() < 1e-10


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the simulator's numpy scalars at r = 0
def test_device_runaway_and_nonfinite_stop_like_the_cpu():
    atoms, subsystems = polymer(n_chains=1, n_beads=8)
    fast = atoms.copy()
    v = fast.get_velocities()
    v[5] = [2.0, 0.0, 0.0]  # 2 Å per ASE time unit: 20 Å in 10 fs
    fast.set_velocities(v)
    errors = []
    for device in ("cpu", "cuda"):
        sim = Simulation(fast, subsystems(), device=device)
        with pytest.raises(SimulationError, match="particle 5 drifted more than") as err:
            sim.run(100 * units.fs)
        errors.append((err.value.subsystem, err.value.particle, sim.time, sim._j.copy()))
        assert sim.failed is not None
        with pytest.raises(SimulationError, match="cannot run on"):
            sim.run(units.fs)
    assert errors[0][:3] == errors[1][:3] and np.array_equal(errors[0][3], errors[1][3])
    # two beads on top of each other: a non-finite LJ force at the first event, the half kick
    # of t = 0 that the constructor applies
    overlap = atoms.copy()
    overlap.positions[3] = overlap.positions[6]
    for device in ("cpu", "cuda"):
        with pytest.raises(SimulationError, match="non-finite force on particles") as err:
            Simulation(overlap, subsystems()[3:], device=device)
        assert err.value.subsystem == "lj" and err.value.particle in (3, 6)
        assert "(event 0 of that subsystem)" in str(err.value)


def test_device_refuses_what_it_cannot_run_by_name():
    atoms, subsystems = polymer(n_chains=1, n_beads=4)
    trap = CustomPotential(trap_kernel, params=[[0.1, 0.0, 0.0, 0.0]],
                           translation_invariant=False)
    with pytest.raises(InputError, match="'trap'.*CustomPotential has no device kernel"):
        Simulation(atoms, subsystems() + [Subsystem(trap, units.fs, name="trap")],
                   device="cuda")
    water = water_box(8)
    tri = Atoms(water.numbers, positions=water.positions, pbc=True,
                cell=[[6.3, 0, 0], [1.0, 6.3, 0], [0, 0, 6.3]])
    with pytest.raises(InputError, match="triclinic box"):
        Simulation(tri, [Subsystem(HarmonicBond(water.info["bonds"], 45.0, 1.0), units.fs)],
                   device="cuda")
    with pytest.raises(InputError, match="device must be one of 'cpu', 'cuda', got 'gpu'"):
        Simulation(atoms, subsystems(), device="gpu")
    a, b = LennardJones(0.01, 3.4, 8.5).shares(2)
    with pytest.raises(InputError, match="share of a pair potential"):
        Simulation(atoms, [Subsystem(a, units.fs), Subsystem(b, units.fs)], device="cuda")


def test_device_without_a_gpu_or_simulator_says_so():
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="0", CUDA_VISIBLE_DEVICES="")
    code = ("from ase import Atoms, units\n"
            "from avimd import Simulation, Subsystem, InputError\n"
            "from potentials import HarmonicBond\n"
            "a = Atoms('H2', positions=[(0, 0, 0), (0.8, 0, 0)])\n"
            "try:\n"
            "    Simulation(a, [Subsystem(HarmonicBond([(0, 1)], 30.0, 0.74), units.fs)],"
            " device='cuda')\n"
            "except InputError as err:\n"
            "    print(err)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, cwd=ROOT, timeout=300)
    if os.path.exists("/dev/nvidia0"):
        pytest.skip("a GPU is present: device='cuda' is available here")
    assert "no CUDA GPU is available" in out.stdout and "NUMBA_ENABLE_CUDASIM=1" in out.stdout, \
        out.stdout + out.stderr


def test_config_runs_on_the_device(tmp_path, capsys):
    from avimd.config import Config, ConfigError

    text = ('[system]\nbuilder = "polymer_cluster"\noptions = { n_chains = 1, n_beads = 6 }\n'
            '[[subsystems]]\nname = "bonds"\npotential = "HarmonicBond"\ndt_fs = 1.0\n'
            'parameters = { pairs = "bonds", k = 2.0, r0 = 3.8 }\n'
            '[run]\nduration_ps = 0.02\nsync_fs = 10.0\ndevice = "cuda"\n')
    config = Config.from_string(text)
    sim, _, _ = config.run(quiet=True)
    assert sim.device == "cuda" and sim.time == pytest.approx(20 * units.fs)
    from avimd.cli import main

    path = tmp_path / "device.toml"
    path.write_text(text)
    assert main(["run", str(path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "on cuda (" in out and "ran 0.02 ps" in out, out
    with pytest.raises(ConfigError, match='run.device = \'gpu\': expected "cpu" or "cuda"'):
        Config.from_string(text.replace('"cuda"', '"gpu"')).run(quiet=True)


PTX_CHECK = """
from numba import cuda
from potentials import cuda_kernels as ck
names = sorted(n for n in dir(ck) if n.endswith("_kernel"))
assert names == sorted(ck.SIGNATURES), (names, sorted(ck.SIGNATURES))
for name, args in ck.SIGNATURES.items():
    cuda.compile_ptx(getattr(ck, name).py_func, "void(" + ", ".join(args) + ")", cc=(9, 0))
    print(name, "ok")
"""


def test_every_device_kernel_compiles_to_ptx_for_sm90():
    """The simulator runs the kernels as Python; NVVM types and compiles them as a GPU would
    (no GPU needed: a CUDA toolkit's NVVM and NVRTC)."""
    cuda_home = os.environ.get("CUDA_HOME", "/usr/local/cuda")
    if not (Path(cuda_home) / "nvvm").is_dir():
        pytest.skip(f"no CUDA toolkit (NVVM) at {cuda_home}: cannot compile to PTX here")
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="0", CUDA_HOME=cuda_home)
    out = subprocess.run([sys.executable, "-c", PTX_CHECK], env=env, capture_output=True,
                         text=True, cwd=ROOT, timeout=600)
    if "libnvrtc" in out.stderr and "Failure finding" in out.stderr:
        pytest.skip("NVRTC is not installed (pip install nvidia-cuda-nvrtc): cannot compile "
                    "to PTX here")
    from potentials import cuda_kernels

    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.count(" ok") == len(cuda_kernels.SIGNATURES)


SIGINT_SCRIPT = textwrap.dedent("""
    import numpy as np
    from ase import units
    from avimd import Simulation
    from test_device import polymer

    atoms, subsystems = polymer(n_chains=1, n_beads=6)
    sim = Simulation(atoms, subsystems(), device="cuda")
    sim.run(8 * units.fs)
    print("ready", flush=True)
    try:
        sim.run(1e6 * units.fs)
    except KeyboardInterrupt:
        print("interrupted", sim.time / units.fs, flush=True)
    end = sim.time + 10 * units.fs
    sim.run(end - sim.time)
    ref = Simulation(atoms, subsystems())
    ref.run(end)
    print("resumed", np.array_equal(sim._j, ref._j),
          float(np.abs(sim.get_positions() - ref.get_positions()).max()), flush=True)
""")


def test_device_sigint_stops_at_a_round_and_the_run_continues():
    """A Ctrl-C lands between rounds of launches (held during one, which lasts about
    ROUND_SECONDS): the tick counts, the device state and its host copy agree, and the run
    continues to the CPU's trajectory."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    import threading

    proc = subprocess.Popen([sys.executable, "-c", SIGINT_SCRIPT], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    watchdog = threading.Timer(300.0, proc.kill)  # a Ctrl-C that never lands fails, not hangs
    watchdog.start()
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        line = proc.stdout.readline().split()
        out, err = proc.communicate(timeout=300)
    finally:
        watchdog.cancel()
        proc.kill()
    assert line and line[0] == "interrupted", err
    assert float(line[1]) > 8.0
    resumed = out.split()
    assert resumed[:2] == ["resumed", "True"] and float(resumed[2]) < 1e-10, out + err
