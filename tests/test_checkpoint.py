"""Checkpoints: data only, atomic, and bit-for-bit continuation."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from ase import units

from avimd import AVI, InputError, Simulation, Subsystem
from avimd.build import polymer_cluster, polymer_subsystems
from potentials import CustomPotential, LennardJones

from conftest import ARGON, chain_cluster, lj_cluster
from test_custom_potential import trap_kernel
from test_integrator import chain_subsystems

STATE = ("_x", "_v", "_t_last", "_j", "_next_t", "_last_e", "_last_f")


def periodic_chains():
    atoms, bonds, angles = chain_cluster(n_chains=3, n_beads=5)
    atoms.set_cell([40.0, 40.0, 40.0])
    atoms.pbc = True
    return atoms, bonds, angles


def assert_same_state(a, b):
    for name in STATE:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a._work.iw, b._work.iw) and np.array_equal(a._work.fw, b._work.fw)
    assert a.time == b.time


def test_continuation_from_checkpoint_is_bit_identical(tmp_path):
    atoms, bonds, angles = periodic_chains()
    steps = (1.1 * units.fs, np.sqrt(2) * units.fs, np.pi * units.fs)
    whole = Simulation(atoms, chain_subsystems(bonds, angles, *steps))
    whole.run(3000 * units.fs)
    first = Simulation(atoms, chain_subsystems(bonds, angles, *steps))
    first.run(1234 * units.fs)
    first.save_checkpoint(tmp_path / "c.npz")
    again = Simulation.from_checkpoint(tmp_path / "c.npz")  # built-ins rebuilt from data
    assert again.names == first.names
    assert_same_state(first, again)
    again.run(1766 * units.fs)
    assert_same_state(whole, again)
    assert np.array_equal(whole.get_velocities(), again.get_velocities())


def test_user_potentials_are_handed_back(tmp_path):
    atoms = lj_cluster(n_side=2)

    def subs():
        return [Subsystem(CustomPotential(trap_kernel, params=[[0.01, 0, 0, 0]]), 2.0,
                          name="trap"),
                Subsystem(LennardJones(cutoff=8.0, **ARGON), 3.0, name="lj")]

    sim = Simulation(atoms, subs())
    sim.run(50.0)
    sim.save_checkpoint(tmp_path / "c.npz")
    with pytest.raises(InputError, match="'trap' uses CustomPotential, which cannot be rebuilt"):
        Simulation.from_checkpoint(tmp_path / "c.npz")
    back = Simulation.from_checkpoint(tmp_path / "c.npz", subsystems=subs())
    sim.run(50.0)
    back.run(50.0)
    assert_same_state(sim, back)


def test_avi_checkpoint_keeps_step_count(tmp_path):
    atoms, bonds, angles = polymer_cluster(n_chains=2, n_beads=5)
    dyn = AVI(atoms, 60 * units.fs, subsystems=polymer_subsystems(bonds, angles))
    dyn.run(5)
    dyn.save_checkpoint(tmp_path / "a.npz")
    dyn.run(5)
    back = AVI.from_checkpoint(tmp_path / "a.npz")
    assert back.nsteps == 5 and back.dt == dyn.dt
    back.run(5)
    assert back.nsteps == 10
    assert np.array_equal(back.atoms.positions, dyn.atoms.positions)
    assert np.array_equal(back.atoms.get_momenta(), dyn.atoms.get_momenta())


def test_checkpoint_from_a_different_system(tmp_path):
    atoms, bonds, angles = chain_cluster(n_chains=2, n_beads=4)
    sim = Simulation(atoms, chain_subsystems(bonds, angles, 1.0, 1.5, 2.0))
    sim.save_checkpoint(tmp_path / "c.npz")
    other, b2, a2 = chain_cluster(n_chains=3, n_beads=4)
    with pytest.raises(InputError, match=r"different system: it has 8 atoms, the atoms given "
                                         r"have 12"):
        Simulation.from_checkpoint(tmp_path / "c.npz", atoms=other)
    with pytest.raises(InputError, match="different system: it has 3 subsystems"):
        Simulation.from_checkpoint(tmp_path / "c.npz",
                                   subsystems=chain_subsystems(bonds, angles, 1, 1.5, 2)[:2])
    with pytest.raises(InputError, match=r"different system: subsystem #1"):
        Simulation.from_checkpoint(tmp_path / "c.npz",
                                   subsystems=chain_subsystems(bonds, angles, 1.0, 1.6, 2.0))


def test_corrupt_truncated_and_existing_checkpoints(tmp_path):
    sim = Simulation(lj_cluster(n_side=2), [Subsystem(LennardJones(cutoff=8.0, **ARGON), 3.0)])
    path = tmp_path / "c.npz"
    sim.save_checkpoint(path)
    with pytest.raises(InputError, match="already exists; pass overwrite=True"):
        sim.save_checkpoint(path)
    sim.save_checkpoint(path, overwrite=True)
    data = path.read_bytes()
    (tmp_path / "t.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"checkpoint .*t.npz.* is corrupt or truncated"):
        Simulation.from_checkpoint(tmp_path / "t.npz")
    (tmp_path / "junk.npz").write_bytes(b"\x00" * 100)
    with pytest.raises(InputError, match="corrupt or truncated"):
        Simulation.from_checkpoint(tmp_path / "junk.npz")
    with pytest.raises(InputError, match="does not exist"):
        Simulation.from_checkpoint(tmp_path / "none.npz")


def test_a_crash_while_saving_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "c.npz"
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from conftest import lj_cluster, ARGON
        from avimd import Simulation, Subsystem
        from potentials import UniformField
        sim = Simulation(lj_cluster(n_side=40), [Subsystem(UniformField([0, 0, 1e-3]), 3.0)])
        sim.save_checkpoint({str(path)!r})
        print("first", flush=True)
        while True:
            sim.run(3.0)
            sim.save_checkpoint({str(path)!r}, overwrite=True)
    """)
    for delay in (0.05, 0.13, 0.31):
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                                text=True)
        assert proc.stdout.readline().strip() == "first"
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        sim = Simulation.from_checkpoint(path)  # whichever version: complete and loadable
        assert sim.n_atoms == 64000
        path.unlink()


@pytest.mark.parametrize("split", [None, (1.8, 2.2, 2.4, 2.9)], ids=["whole", "by-molecule"])
def test_molecular_potentials_are_rebuilt_from_data(tmp_path, split):
    # NonBonded (charges, per-atom LJ, exclusions, a split by molecule in three parts) and the
    # bonded terms round-trip through JSON
    from avimd.build import water_box, water_subsystems

    atoms = water_box(8, seed=1)
    steps = {"bonds": 0.25 * units.fs, "angles": 0.5 * units.fs, "nonbonded": 1.0 * units.fs}
    if split is not None:
        steps.update(near=steps.pop("nonbonded"), mid=1.5 * units.fs, far=3.0 * units.fs)
    sim = Simulation(atoms, water_subsystems(atoms, steps, cutoff=3.0, split=split,
                                             split_by="molecule" if split else "atom"))
    sim.run(10 * units.fs)
    sim.save_checkpoint(tmp_path / "w.npz")
    back = Simulation.from_checkpoint(tmp_path / "w.npz")
    assert [type(s.potential).__name__ for s in back.subsystems] == \
        ["HarmonicBond", "HarmonicAngle"] + ["NonBonded"] * (1 if split is None else 3)
    if split is not None:
        assert (back.subsystems[2].potential.groups == 3 * (np.arange(24) // 3)).all()
    sim.run(5 * units.fs)
    back.run(5 * units.fs)
    assert_same_state(sim, back)
