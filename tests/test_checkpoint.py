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

from conftest import ARGON, chain_cluster, chain_subsystems, lj_cluster, trap_kernel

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
    # what differs, in the user's units, and the way to go on with other steps
    said = (rf"different system: subsystem #1 'angles': step {1.6 / units.fs:.6g} fs here, "
            rf"{1.5 / units.fs:.6g} fs in the checkpoint\. A checkpoint continues the run that "
            r"wrote it; .*Simulation\(Simulation\.from_checkpoint\(path\)\.get_atoms\(\), "
            r"subsystems\)")
    with pytest.raises(InputError, match=said):
        Simulation.from_checkpoint(tmp_path / "c.npz",
                                   subsystems=chain_subsystems(bonds, angles, 1.0, 1.6, 2.0))
    subs = chain_subsystems(bonds, angles, 1.0, 1.5, 2.0)
    subs[2] = Subsystem(subs[2].potential, subs[2].dt, particles=np.arange(1, 8), name="lj")
    with pytest.raises(InputError, match=r"subsystem #2 .*: particles 7 here, 8 in the "
                                         r"checkpoint"):
        Simulation.from_checkpoint(tmp_path / "c.npz", subsystems=subs)
    # the way out: a new simulation from the checkpoint's state, on the new steps
    state = Simulation.from_checkpoint(tmp_path / "c.npz").get_atoms()
    new = Simulation(state, chain_subsystems(bonds, angles, 1.0, 1.6, 2.0))
    assert np.array_equal(new.get_positions(), sim.get_positions())
    assert np.allclose(new.get_velocities(), sim.get_velocities(), rtol=1e-15, atol=0)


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


# ------------------------------------------------------ a loaded file is validated, not trusted
def _saved(tmp_path):
    atoms = lj_cluster(n_side=3)
    sim = Simulation(atoms, [Subsystem(LennardJones(cutoff=8.0, **ARGON), 2 * units.fs,
                                       name="lj")])
    sim.run(100 * units.fs)
    path = tmp_path / "c.npz"
    sim.save_checkpoint(path)
    return sim, path


def _tampered(path, out, **changes):
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    for key, edit in changes.items():
        data[key] = edit(data[key].copy())
    with open(out, "wb") as fh:
        np.savez(fh, **data)
    return out


def _neighbour_slot(iw):
    iw = iw.copy()
    iw[-2] = 10 ** 9  # inside the neighbour array of the (valid) list
    return iw


def test_crafted_neighbour_indices_are_rebuilt_not_trusted(tmp_path):
    sim, path = _saved(tmp_path)
    # a list marked valid whose every neighbour index points far outside the system
    n = sim.n_atoms

    def poison(iw):
        from potentials import neighbors

        _, _, off0, order0, nb0 = neighbors.layout(iw, n)
        iw[nb0:nb0 + iw[4]] = 10 ** 9
        return iw

    bad = _tampered(path, tmp_path / "bad.npz", iw=poison)
    again = Simulation.from_checkpoint(bad)
    assert again.rebuilt_workspaces == ["lj"]
    again.run(50 * units.fs)  # the landed loader segfaulted here
    ref = Simulation.from_checkpoint(path)
    ref.run(50 * units.fs)
    assert again.total_energy() == pytest.approx(ref.total_energy(), rel=1e-10)
    assert Simulation.from_checkpoint(path).rebuilt_workspaces == []


@pytest.mark.parametrize("key, edit, message", [
    ("time", lambda a: np.array(np.nan), r"time = .*nan.* must be a finite number"),
    ("time", lambda a: np.array(1e9), r"do not agree"),
    ("next_t", lambda a: a + 1.0, r"is scheduled at .* not at its tick count"),
    ("j", lambda a: a - 10 ** 6, r"tick counts j must be integers >= 0"),
    ("x", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 4, np.inf, a),
     r"particle 1 has a non-finite position"),
    ("x", lambda a: a[:-1], r"x has shape \(26, 3\), expected \(27, 3\)"),
    ("part_ptr", lambda a: a[:1], r"subsystem tables do not agree"),
    ("specs", lambda a: np.array("[{]"), r"corrupt or truncated"),
    ("masses", lambda a: -a, r"particle 0 \(Ar\) has mass -"),
    ("v", lambda a: a * 1e306, r"particle 0 has a velocity .* whose kinetic energy is not finite"),
])
def test_inconsistent_checkpoints_are_refused_by_name(tmp_path, key, edit, message):
    _, path = _saved(tmp_path)
    bad = _tampered(path, tmp_path / "bad.npz", **{key: edit})
    with pytest.raises(InputError, match=message):
        Simulation.from_checkpoint(bad)


def test_reloading_with_another_cutoff_rebuilds_the_list(tmp_path):
    sim, path = _saved(tmp_path)
    longer = [Subsystem(LennardJones(cutoff=11.0, **ARGON), 2 * units.fs, name="lj")]
    again = Simulation.from_checkpoint(path, subsystems=longer)
    assert again.rebuilt_workspaces == ["lj"]
    x = sim.get_positions()
    e_ref, _ = LennardJones(cutoff=11.0, **ARGON).evaluate(x, np.zeros(3))
    # the landed loader reused the stored list: E = 0 eV against the real energy
    assert again.potential_energy() == pytest.approx(e_ref, rel=1e-12)


def test_avi_from_a_simulation_checkpoint_asks_for_its_step(tmp_path):
    _, path = _saved(tmp_path)
    with pytest.raises(InputError, match=r"written by a Simulation or avimd run.*pass "
                                         r"timestep="):
        AVI.from_checkpoint(path)
    dyn = AVI.from_checkpoint(path, timestep=10 * units.fs)
    dyn.run(2)
    assert dyn.sim.time == pytest.approx(120 * units.fs)


def test_temporaries_of_killed_saves_are_cleared(tmp_path):
    sim, path = _saved(tmp_path)
    stale = tmp_path / ".c.npz.tmp-999999999"  # no such process
    stale.write_bytes(b"half a checkpoint")
    live = tmp_path / f".c.npz.tmp-{os.getppid()}"  # a running process: not ours to delete
    live.write_bytes(b"in progress")
    sim.save_checkpoint(path, overwrite=True)
    assert not stale.exists() and live.exists()
