"""Compiling the event loop ahead in a second process on a cold cache (avimd.compile_ahead):
when it spawns, and that the run then loads that process's loop instead of compiling its own."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from ase import Atoms, units

from avimd import Simulation, Subsystem, compile_ahead
from avimd._loop import LOOKAHEAD_SUBSYSTEMS
from potentials import HarmonicBond


def _warm_simulation():
    atoms = Atoms("H2", positions=[[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]])
    return Simulation(atoms, [Subsystem(HarmonicBond([[0, 1]], k=1.0, r0=0.74),
                                        dt=0.5 * units.fs)])


def test_it_is_on_only_where_asked(monkeypatch):
    monkeypatch.delenv(compile_ahead.ENV, raising=False)
    assert not compile_ahead.enabled()
    with compile_ahead.enabled_here():
        assert compile_ahead.enabled()
        monkeypatch.setenv(compile_ahead.ENV, "0")  # the environment's word wins
        assert not compile_ahead.enabled()
    monkeypatch.setenv(compile_ahead.ENV, "1")
    assert compile_ahead.enabled()
    monkeypatch.delenv(compile_ahead.ENV)
    assert not compile_ahead.enabled()  # the block's setting ended with it


def test_it_never_spawns_where_it_cannot_help(monkeypatch):
    monkeypatch.setenv(compile_ahead.ENV, "1")
    _warm_simulation()  # the loop is in the cache now: nothing to compile ahead
    assert not compile_ahead.start()
    assert compile_ahead._pending is None
    monkeypatch.setattr("potentials._cache_guard.cold", lambda root=None: True)
    for kwargs in (dict(device="cuda"),
                   dict(n_subsystems=LOOKAHEAD_SUBSYSTEMS)):  # another variant of the loop
        assert not compile_ahead.start(**kwargs), kwargs
    monkeypatch.setenv(compile_ahead.ENV, "0")
    assert not compile_ahead.start()
    assert compile_ahead._pending is None and compile_ahead.join() is None


def _water_run(rigid=False):
    """An OH2 molecule, bonds and angle on steps of 0.3 and 0.7 fs, and a Lennard-Jones
    pair on 1 fs between it and an argon atom (a neighbour list), after 20 fs; ``rigid``: the
    water held rigid (bond constraints on its three pairs: RATTLE, not the second process's
    SETTLE) and only the pair."""
    from avimd import BondConstraints
    from potentials import HarmonicAngle, LennardJones

    atoms = Atoms("OH2Ar", positions=[[0, 0, 0], [0.96, 0, 0], [-0.24, 0.93, 0], [3.5, 0, 0]])
    atoms.set_velocities(np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.0], [0.01, 0.0, 0.0],
                                   [-0.001, 0.0, 0.0]]))
    pair = Subsystem(LennardJones(0.0104, 3.4, 6.0), particles=[0, 3], dt=1.0 * units.fs)
    if rigid:
        sim = Simulation(atoms, [pair], constraints=[
            BondConstraints([[0, 1], [0, 2], [1, 2]], settle=False)])
    else:
        sim = Simulation(atoms, [
            Subsystem(HarmonicBond([[0, 1], [0, 2]], k=40.0, r0=0.96), dt=0.3 * units.fs),
            Subsystem(HarmonicAngle([[1, 0, 2]], k=4.0, theta0=1.82), dt=0.7 * units.fs), pair])
    sim.run(20 * units.fs)
    return sim


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="compiling ahead needs a second core")
@pytest.mark.parametrize("rigid", [False, True])
def test_a_cold_run_loads_the_loop_the_second_process_compiled(tmp_path, rigid):
    """On an empty cache a simulation spawns the second process; its run waits for it and
    then loads the loop and the report's evaluation from the cache (no compilation of its
    own), and runs the same as a simulation on a warm cache. (Its kernels it compiles itself:
    it needs them before the other process has them.) The neighbour list's miss check is
    compiled once, by whichever process claimed it, and the claims are cleared. A constrained
    run loads the constrained loop, which the second process compiled for another kind of
    cluster."""
    script = textwrap.dedent(f"""
        import json, sys
        sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r})
        from avimd import compile_ahead, _loop
        from potentials import neighbors
        from test_compile_ahead import _water_run

        sim = _water_run({rigid})
        energy = sim.total_energy()
        stats = {{f.__name__: [sum(f.stats.cache_hits.values()),
                               sum(f.stats.cache_misses.values())]
                  for f in (_loop.run_events_plain, _loop.evaluate, _loop.positions_at,
                            neighbors.misses_a_pair)}}
        print(json.dumps(dict(stats=stats, x=sim.get_positions().tolist(), energy=energy,
                              claims=compile_ahead._claims)))
    """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               **{compile_ahead.ENV: "1"})
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    check = out["stats"].pop("misses_a_pair")
    for name, (hits, misses) in out["stats"].items():
        assert misses == 0 and hits >= 1, (name, hits, misses)
    assert check in ([1, 0], [0, 1]), check  # loaded (the other process's) or compiled here
    assert out["claims"] is None
    sim = _water_run(rigid)  # the same run in this process (a warm cache), bit for bit
    assert np.array_equal(np.array(out["x"]), sim.get_positions())
    assert out["energy"] == sim.total_energy()


def test_the_second_process_imports_the_files_this_one_runs(tmp_path):
    """A checkout run beside an installed copy (CI's `pip install .`): the second process is
    given this process's import roots first, so it compiles into the same Numba cache."""
    import avimd
    import potentials
    from avimd.compile_ahead import _import_path

    env = dict(os.environ, PYTHONPATH=_import_path(""))
    out = subprocess.run([sys.executable, "-c", "import avimd, potentials; "
                          "print(avimd.__file__); print(potentials.__file__)"],
                         env=env, cwd=tmp_path, capture_output=True, text=True, check=True).stdout
    assert out.split() == [avimd.__file__, potentials.__file__]
    assert _import_path("/x" + os.pathsep + "/y").endswith(os.pathsep.join(["/x", "/y"]))


def test_a_task_is_claimed_by_one_process(tmp_path, monkeypatch):
    """compile_ahead.claim: with no second process every task is this one's; with one, the
    first to ask gets it (the claims directory the two share), whichever process asks."""
    monkeypatch.setattr(compile_ahead, "_claims", None)
    monkeypatch.delenv(compile_ahead.CLAIMS_ENV, raising=False)
    assert compile_ahead.claim("x") and compile_ahead.claim("x")
    monkeypatch.setenv(compile_ahead.CLAIMS_ENV, str(tmp_path))  # as the second process
    assert compile_ahead.claim("x") and not compile_ahead.claim("x")
    monkeypatch.setattr(compile_ahead, "_claims", str(tmp_path))  # as this one
    assert not compile_ahead.claim("x") and compile_ahead.claim("y")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x", "y"]
    monkeypatch.setattr(compile_ahead, "_claims", str(tmp_path / "gone"))
    assert compile_ahead.claim("x")  # no directory: compile here


def test_the_wait_compiles_the_reports_virials_and_changes_nothing(monkeypatch):
    """While the second process still compiles, this one compiles what the first report calls
    (the pressure's virial functions, PME's Python part among them) on copies of the state:
    the run's positions, velocities and pressure are bit for bit those of a run without."""
    openmm = pytest.importorskip("openmm")
    from avimd.forcefield import from_openmm_files
    from potentials.virial import virial_function

    pdb = os.path.join(os.path.dirname(openmm.__file__), "app", "data", "tip3p.pdb")

    def run(waiting):
        atoms, subs = from_openmm_files(pdb, ["amber14/tip3pfb.xml"], 1.0 * units.fs,
                                        nonbonded="PME", cutoff_nm=0.8, rigid_water=True)
        monkeypatch.setattr(compile_ahead, "running", lambda: waiting)
        calls = []  # the events run when the virials were asked for
        real = Simulation._virial_at

        def counted(self, x, **kw):
            calls.append(int(self._j.sum()))
            return real(self, x, **kw)

        monkeypatch.setattr(Simulation, "_virial_at", counted)
        sim = Simulation(atoms, subs)
        sim.run(10 * units.fs)
        monkeypatch.setattr(Simulation, "_virial_at", real)
        return sim, calls

    plain, none = run(False)
    warmed, calls = run(True)
    assert none == [] and calls == [0]  # once, before any event
    assert np.array_equal(plain.get_positions(), warmed.get_positions())
    assert np.array_equal(plain.get_velocities(), warmed.get_velocities())
    assert plain.pressure() == warmed.pressure()
    direct = next(s.potential for s in warmed.subsystems if s.name == "NonbondedForce.direct")
    assert virial_function(direct, warmed.box).signatures  # compiled (or loaded) by the wait


def test_the_wait_leaves_an_ase_calculators_stress_to_the_report(monkeypatch):
    """An ASE calculator's stress is its own computation (a DFT code's, maybe), not a
    compilation: the wait does not ask for it."""
    from ase.build import bulk
    from ase.calculators.emt import EMT

    from potentials import ASECalculator

    asked = []
    real = ASECalculator.python_virial

    def counted(self, *args):
        asked.append(len(asked))
        return real(self, *args)

    monkeypatch.setattr(ASECalculator, "python_virial", counted)
    monkeypatch.setattr(compile_ahead, "running", lambda: True)
    atoms = bulk("Cu", "fcc", a=3.6, cubic=True).repeat(2)
    sim = Simulation(atoms, [Subsystem(ASECalculator(EMT()), 2 * units.fs)])
    sim.run(2 * units.fs)
    assert asked == []
    assert sim.pressure_unavailable() is None and np.isfinite(sim.pressure())
    assert asked == [0]  # the report's own
