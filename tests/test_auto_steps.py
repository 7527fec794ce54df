"""Automatic steps (Subsystem(dt="auto"), avimd.auto_steps) against independent references:
the analytic period of a bond and of a trap, the largest eigenvalue of a mass-weighted Hessian
built column by column in numpy, and the resonance rule by hand."""

import math

import numpy as np
import pytest
from ase import Atoms, units

from avimd import InputError, Langevin, Simulation, Subsystem, auto_steps
from avimd.build import water_box, water_subsystems
from potentials import CustomPotential, HarmonicBond, LennardJones, UniformField

from conftest import trap_kernel


def test_bond_step_is_its_period_over_steps_per_period():
    atoms = Atoms("OH", positions=[(0, 0, 0), (1.05, 0.1, 0)])
    k = 45.0
    sub = Subsystem(HarmonicBond([(0, 1)], k=k, r0=1.0), "auto", name="oh")
    assert sub.dt is None and "'auto'" in repr(sub)
    Simulation(atoms, [sub])
    m = atoms.get_masses()
    period = 2 * math.pi * math.sqrt(m[0] * m[1] / (m[0] + m[1]) / k)  # exact: harmonic
    assert sub.dt == pytest.approx(period / auto_steps.STEPS_PER_PERIOD, rel=1e-6)
    assert f"own mode T = {period / units.fs:.3g} fs: T/20" in sub.step_note
    assert "auto" in repr(sub) and "own mode" in repr(sub)
    fine = Subsystem(HarmonicBond([(0, 1)], k=k, r0=1.0), "auto", steps_per_period=50)
    Simulation(atoms, [fine])
    assert fine.dt == pytest.approx(period / 50, rel=1e-6)


def numpy_hessian_top(potential, atoms, particles, eps=1e-5):
    """The largest eigenvalue of M^-1/2 H M^-1/2, H by central differences of the forces,
    one coordinate at a time, and numpy's eigvalsh."""
    x0 = atoms.positions.copy()
    box = np.where(atoms.pbc, np.diag(atoms.cell), 0.0)
    n = len(particles)
    h = np.zeros((3 * n, 3 * n))
    for c in range(3 * n):
        a, d = particles[c // 3], c % 3
        plus, minus = x0.copy(), x0.copy()
        plus[a, d] += eps
        minus[a, d] -= eps
        fp = potential.evaluate(plus, box, particles)[1][particles]
        fm = potential.evaluate(minus, box, particles)[1][particles]
        h[:, c] = -(fp - fm).ravel() / (2 * eps)
    w = 1.0 / np.sqrt(np.repeat(atoms.get_masses()[particles], 3))
    return np.linalg.eigvalsh(0.5 * (h + h.T) * np.outer(w, w)).max()


@pytest.mark.parametrize("which", ["bonds", "angles", "nonbonded"])
def test_fastest_mode_is_the_top_eigenvalue_of_the_hessian(which):
    atoms = water_box(8, seed=2)
    subs = {s.name: s for s in water_subsystems(atoms, units.fs, cutoff=3.0)}
    pot = subs[which].potential
    p = np.unique(np.asarray(pot.default_particles(len(atoms))))
    box = np.where(atoms.pbc, np.diag(atoms.cell), 0.0)
    omega2, its = auto_steps.fastest_mode(pot, p, 1.0 / atoms.get_masses(), atoms.positions,
                                          box)
    assert omega2 == pytest.approx(numpy_hessian_top(pot, atoms, p), rel=1e-4)
    assert its < auto_steps.MAX_ITERATIONS


def test_custom_kernel_trap_period_and_frozen_atoms():
    atoms = Atoms("Ar2", positions=[(0.3, 0, 0), (2.0, 0.1, 0)])
    k = 0.2
    trap = CustomPotential(trap_kernel, params=[[k, 0.0, 0.0, 0.0]],
                           translation_invariant=False)
    sub = Subsystem(trap, "auto")
    Simulation(atoms, [sub])
    period = 2 * math.pi * math.sqrt(atoms.get_masses()[0] / k)
    assert sub.dt == pytest.approx(period / 20, rel=1e-6)


def test_resonance_rule_moves_a_step_off_the_faster_mode():
    """Two bonds on the same atoms: a stiff one (T_f) on a fixed step and a soft one whose own
    step would land on T_f / 3, then one whose step would pass T_f / 2."""
    atoms = Atoms("OH", positions=[(0, 0, 0), (1.0, 0.0, 0)])
    m = atoms.get_masses()
    mu = m[0] * m[1] / (m[0] + m[1])
    k_fast = 45.0
    t_fast = 2 * math.pi * math.sqrt(mu / k_fast)
    for target, edge, words in ((t_fast / 3 * 1.05, 0.85 * t_fast / 3, "moved below T/3"),
                                (t_fast / 2 * 1.6, 0.85 * t_fast / 2, "cut to 0.85 T/2")):
        t_slow = 20 * target  # its own step, T_slow / 20, lands on the resonance
        k_slow = mu * (2 * math.pi / t_slow) ** 2
        fast = Subsystem(HarmonicBond([(0, 1)], k=k_fast, r0=1.0), 0.1 * units.fs, name="fast")
        slow = Subsystem(HarmonicBond([(0, 1)], k=k_slow, r0=0.9), "auto", name="slow")
        Simulation(atoms, [fast, slow])
        assert slow.dt == pytest.approx(edge, rel=1e-6), slow.step_note
        assert words in slow.step_note and "'fast'" in slow.step_note


def _scale(forces, masses):
    return np.sqrt(np.mean(np.sum(forces ** 2, axis=1) / masses))


def test_force_balance_sets_the_slow_step_from_forces_and_work():
    """A slow LJ subsystem on the atoms of fast bonds (fixed step h_f) takes
    h_f ((c_lj / c_b) (a_b / a_lj)^2)^(1/5): a = rms |F| / sqrt(m) from the potentials' own
    forces, c the work counted here by brute force (pairs in reach, terms, particles)."""
    rng = np.random.default_rng(4)
    n = 16
    grid = np.array([(i, j, k) for i in range(2) for j in range(2) for k in range(4)], float)
    pos = grid * 3.9 + rng.normal(scale=0.15, size=(n, 3))
    atoms = Atoms(f"Ar{n}", positions=pos)
    bonds = [(2 * i, 2 * i + 1) for i in range(n // 2)]
    h_f = 2.0 * units.fs
    lj = LennardJones(0.0104, 3.4, cutoff=8.0, skin=0.5)
    bond = HarmonicBond(bonds, k=5.0, r0=3.7)
    fast = Subsystem(bond, h_f, name="bonds")
    slow = Subsystem(lj, "auto", name="lj")
    Simulation(atoms, [fast, slow])
    m = atoms.get_masses()
    box = np.zeros(3)
    a_b = _scale(bond.evaluate(pos, box)[1], m)
    a_lj = _scale(lj.evaluate(pos, box)[1], m)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    pairs = np.sum(np.triu(d < 8.5, 1))
    c_b = len(bonds) * auto_steps.TERM_WORK[2] + auto_steps.PARTICLE_WORK * n
    c_lj = pairs * auto_steps.PAIR_WORK + auto_steps.PARTICLE_WORK * n
    factor = ((c_lj / c_b) * (a_b / a_lj) ** 2) ** 0.2
    omega2, _ = auto_steps.fastest_mode(lj, np.arange(n), 1.0 / m, pos, box)
    own = 2 * math.pi / math.sqrt(omega2) / auto_steps.STEPS_PER_PERIOD
    assert h_f * factor < auto_steps.OWN_MODE_SLACK * own  # the balance, not the cap
    assert slow.dt == pytest.approx(h_f * factor, rel=1e-9), slow.step_note
    assert "force balance" in slow.step_note and "'bonds'" in slow.step_note
    assert "own mode T" in slow.step_note
    # two shares of the list: each half the pair work
    half = auto_steps.evaluation_work(lj.shares(2)[0], np.arange(n), pos, box)
    assert half == pytest.approx(pairs * auto_steps.PAIR_WORK / 2 + auto_steps.PARTICLE_WORK * n)
    # the fast bonds at rest: nothing to balance, the slow step is its own mode's
    rest = pos.copy()
    for i, j in bonds:
        u = (rest[j] - rest[i]) / np.linalg.norm(rest[j] - rest[i])
        rest[j] = rest[i] + 3.7 * u
    atoms.positions = rest
    slow = Subsystem(lj, "auto", name="lj")
    Simulation(atoms, [Subsystem(bond, h_f, name="bonds"), slow])
    omega2, _ = auto_steps.fastest_mode(lj, np.arange(n), 1.0 / m, rest, box)
    assert slow.dt == pytest.approx(2 * math.pi / math.sqrt(omega2) / 20, rel=1e-9)
    assert "force balance" not in slow.step_note


def test_work_counts_the_pairs_each_part_of_a_split_evaluates():
    """The pair work of a distance split's parts: pairs within the part's outer switch radius
    (near, mid) or the cutoff (far), plus the skin, counted by brute force."""
    from potentials import LJCoulomb, NonBonded

    rng = np.random.default_rng(5)
    n, side = 60, 14.0
    pos = rng.uniform(0, side, size=(n, 3))
    box = np.full(3, side)
    q = rng.normal(scale=0.3, size=n)
    sig, eps = np.full(n, 3.0), np.full(n, 0.01)

    def in_reach(r):
        d = pos[:, None] - pos[None]
        d -= side * np.round(d / side)
        return int(np.sum(np.triu(np.linalg.norm(d, axis=2) < r, 1)))

    extra = auto_steps.PARTICLE_WORK * n
    for part, reach in (("near", 3.5), ("mid", 5.0), ("far", 6.0)):
        pot = NonBonded(q, sig, eps, cutoff=6.0, skin=0.4, split=(2.5, 3.5, 4.0, 5.0),
                        part=part)
        work = auto_steps.evaluation_work(pot, np.arange(n), pos, box)
        assert work == auto_steps.PAIR_WORK * in_reach(reach + 0.4) + extra, part
    for part, reach in (("near", 4.0), ("far", 6.0)):
        pot = LJCoulomb(q, sig, eps, method="cutoff", cutoff=6.0, skin=0.3, split=(3.0, 4.0),
                        part=part)
        work = auto_steps.evaluation_work(pot, np.arange(n), pos, box)
        assert work == auto_steps.PAIR_WORK * in_reach(reach + 0.3) + extra, part


def test_auto_refusals_name_the_subsystem():
    atoms = Atoms("Ar2", positions=[(0, 0, 0), (3.8, 0, 0)])
    with pytest.raises(InputError, match="'field'.*no curvature"):
        Simulation(atoms, [Subsystem(UniformField([0.0, 0.0, -0.01]), "auto", name="field")])
    with pytest.raises(InputError, match="'heat'.*a forcing: give its step"):
        Simulation(atoms, [Subsystem(HarmonicBond([(0, 1)], 1.0, 3.8), units.fs),
                           Langevin(300.0, 1.0 / (1000 * units.fs), "auto", name="heat")])
    with pytest.raises(InputError, match="steps_per_period goes with dt='auto'"):
        Subsystem(HarmonicBond([(0, 1)], 1.0, 3.8), units.fs, steps_per_period=10)
    with pytest.raises(InputError, match="steps_per_period must be a number >= 1"):
        Subsystem(HarmonicBond([(0, 1)], 1.0, 3.8), "auto", steps_per_period=0.5)
    with pytest.raises(InputError, match="dt must be a number"):
        Subsystem(HarmonicBond([(0, 1)], 1.0, 3.8), "automatic")


def test_water_plan_steps_follow_the_modes_and_conserve_momentum():
    atoms = water_box(27, seed=3)
    rng = np.random.default_rng(3)  # velocities at 300 K
    atoms.set_velocities(rng.normal(size=(len(atoms), 3))
                         * np.sqrt(units.kB * 300 / atoms.get_masses())[:, None])
    subs = water_subsystems(atoms, "auto", cutoff=4.5, split=(2.5, 3.5))
    sim = Simulation(atoms, subs)
    steps = {s.name: s.dt / units.fs for s in sim.subsystems}
    t_oh = float(sim.subsystems[0].step_note.split("T = ")[1].split(" fs")[0])
    assert 8.5 < t_oh < 9.7  # SPC/Fw's coupled O-H stretches, about 3600 cm^-1
    assert steps["bonds"] < steps["angles"] < steps["far"]
    assert steps["far"] <= 0.85 * t_oh / 2 + 1e-9
    # the near forces kick the hydrogens: their step is balanced against the O-H stretch's
    # (at rest in the built box: a thermal mode's forces at the drawn velocities), shorter
    # than their own mode's T/20 (on the 512-molecule box that rule gave 4.3x the bond step
    # where the best hand-tuned plans take 2x; the balance gives 2.6x)
    near = sim.subsystems[2]
    assert near.name == "near" and "force balance" in near.step_note
    assert "from the velocities" in near.step_note
    t_near = float(near.step_note.split("own mode T = ")[1].split(" fs")[0])
    assert steps["near"] < 0.95 * t_near / 20
    p0 = sim.linear_momentum()
    sim.run(20 * units.fs)
    assert np.abs(sim.linear_momentum() - p0).max() < 1e-12


def test_config_and_compare_take_auto(tmp_path, capsys):
    from avimd import compare as cmp
    from avimd.config import Config

    text = ('[system]\nbuilder = "polymer_cluster"\noptions = { n_chains = 2, n_beads = 6 }\n'
            '[[subsystems]]\nname = "bonds"\npotential = "HarmonicBond"\ndt_fs = "auto"\n'
            'parameters = { pairs = "bonds", k = 2.0, r0 = 3.8 }\n'
            '[[subsystems]]\nname = "lj"\npotential = "LennardJones"\ndt_fs = 10.0\n'
            'parameters = { epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }\n'
            '[run]\nduration_ps = 0.06\nsync_fs = 30.0\n'
            '[compare]\nduration_ps = 0.06\nsample_fs = 6.0\n'
            'plans = [ { name = "fixed", dt_fs = { bonds = 4.0, lj = 10.0 } } ]\n')
    sim, _, _ = Config.from_string(text).run(quiet=True)
    assert sim.subsystems[0].auto and "own mode" in sim.subsystems[0].step_note
    from avimd.cli import main

    path = tmp_path / "auto.toml"
    path.write_text(text)
    assert main(["run", str(path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "step of bonds: auto" in out and "own mode T =" in out, out
    plans = cmp.auto_plans(Config.from_string(text), (20, 40))
    assert [p["name"] for p in plans] == ["auto T/20", "auto T/40"]
    rows = cmp.compare(Config.from_string(text), plans)
    assert rows[1]["dt_fs"]["bonds"] == pytest.approx(rows[0]["dt_fs"]["bonds"] / 2)
    assert set(rows[0]["step_notes"]) == {"bonds", "lj"}


def test_the_resonance_cut_keeps_a_run_that_the_resonant_step_blows_up():
    """Impulse splitting is unstable at half the fast period: a soft bond kicked at T/2 of the
    stiff bond's mode (on the same atoms) blows the run up, the automatic step stays bounded
    over a thousand fast periods. Its own T/20 would land there; the force balance with the
    stiff bond (both stretched at the start) gives a step far below (the resonance cut on
    its own: test_resonance_rule_moves_a_step_off_the_faster_mode)."""
    from avimd import SimulationError

    atoms = Atoms("OH", positions=[(0, 0, 0), (1.05, 0, 0)])
    atoms.set_velocities([[0, 0, 0], [0.0, 0.01, 0]])
    m = atoms.get_masses()
    mu = m[0] * m[1] / (m[0] + m[1])
    k_fast = 45.0
    t_fast = 2 * math.pi * math.sqrt(mu / k_fast)
    k_slow = mu * (2 * math.pi / (20 * 0.497 * t_fast)) ** 2  # its own T/20: 0.497 T_f
    t_mode = 2 * math.pi * math.sqrt(mu / (k_fast + k_slow))  # the pair's one mode

    def run(dt_slow):
        sim = Simulation(atoms, [Subsystem(HarmonicBond([(0, 1)], k_fast, 1.0), t_fast / 40,
                                           name="fast"),
                                 Subsystem(HarmonicBond([(0, 1)], k_slow, 0.8), dt_slow,
                                           name="slow")])
        e0 = sim.total_energy()
        sim.run(1000 * t_fast)
        return sim, abs(sim.total_energy() - e0) / abs(e0)

    sim, error = run("auto")
    assert sim.subsystems[1].dt < 0.85 * t_fast / 3  # below both resonance bands
    assert "force balance" in sim.subsystems[1].step_note
    assert error < 0.5
    with pytest.raises(SimulationError, match="run blown up"):
        run(t_mode / 2)


def test_a_checkpoint_restores_the_automatic_steps(tmp_path):
    """Handing dt="auto" subsystems back to from_checkpoint (as `avimd run --restart` does)
    keeps the steps the run chose at its start: the run continues bit for bit."""
    atoms = water_box(8, seed=2)

    def subs():
        return water_subsystems(atoms, "auto", cutoff=3.0)
    ref = Simulation(atoms, subs())
    ref.run(30 * units.fs)
    first = Simulation(atoms, subs())
    first.run(12 * units.fs)
    first.save_checkpoint(tmp_path / "auto.npz")
    again = subs()
    rest = Simulation.from_checkpoint(tmp_path / "auto.npz", subsystems=again)
    assert [s.dt for s in again] == [s.dt for s in first.subsystems]
    assert "restored from the checkpoint" in again[0].step_note
    rest.run(18 * units.fs)
    assert np.array_equal(rest.state.positions, ref.state.positions)
