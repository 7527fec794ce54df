"""The stress and the pressure: PotentialCalculator's stress against ASE's own LJ calculator
and in ASE's cell relaxation, the AVI integrator's stress on request against it too,
Simulation.pressure against ASE's stress with the ideal gas,
the molecular pressure of rigid water against numpy, and the pressure in ``avimd run``."""

import numpy as np
import pytest
from ase import Atoms, units
from ase.build import bulk
from ase.calculators.lj import LennardJones as ASELennardJones
from ase.filters import FrechetCellFilter
from ase.optimize import BFGS
from scipy.optimize import minimize_scalar

from avimd import InputError, Simulation, Subsystem
from avimd.build import water_box, water_molecules, water_subsystems
from avimd.calculator import PotentialCalculator
from potentials import LennardJones, UniformField

EPS, SIG, CUT = 0.0104, 3.4, 7.5


def argon(a=5.4, repeat=3, jitter=0.0, seed=0):
    atoms = bulk("Ar", "fcc", a=a, cubic=True).repeat(repeat)
    atoms.positions += np.random.default_rng(seed).normal(0, jitter, atoms.positions.shape)
    return atoms


def cubic_lattice_constant(pot):
    """The fcc lattice constant [Å] minimising the energy, from energies alone (scipy)."""
    def energy(a):
        atoms = argon(a)
        atoms.calc = PotentialCalculator(pot)
        return atoms.get_potential_energy()

    return minimize_scalar(energy, bracket=(5.0, 5.3, 5.6), tol=1e-12).x


def test_calculator_stress_equals_ases_lennard_jones():
    """The whole Voigt stress of a disordered LJ solid, in a box that is not cubic, against
    ase.calculators.lj (smooth=False: the same shifted, truncated LJ)."""
    atoms = argon(jitter=0.15)
    atoms.set_cell(atoms.cell.array * [1.0, 1.05, 0.97], scale_atoms=True)
    ours = atoms.copy()
    ours.calc = PotentialCalculator(LennardJones(EPS, SIG, cutoff=CUT))
    peer = atoms.copy()
    peer.calc = ASELennardJones(epsilon=EPS, sigma=SIG, rc=CUT, smooth=False)
    s, ref = ours.get_stress(), peer.get_stress()
    assert np.abs(ref[3:]).max() > 1e-3 * np.abs(ref[:3]).max()  # shear stress present
    assert np.allclose(s, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert np.isclose(ours.get_potential_energy(), peer.get_potential_energy(), rtol=1e-12)


def test_ase_cell_filter_relaxes_an_lj_crystal_to_its_energy_minimum():
    """BFGS on FrechetCellFilter (box lengths free, no shear) reaches the lattice constant
    that minimises the energy per atom, found from energies alone by scipy."""
    pot = LennardJones(EPS, SIG, cutoff=CUT)
    a_ref = cubic_lattice_constant(pot)
    atoms = argon(5.55)
    atoms.calc = PotentialCalculator(pot)
    BFGS(FrechetCellFilter(atoms, mask=[1, 1, 1, 0, 0, 0]), logfile=None).run(fmax=1e-7,
                                                                             steps=200)
    lengths = np.diag(atoms.cell.array) / 3
    assert np.allclose(lengths, a_ref, rtol=1e-6)
    assert np.abs(atoms.get_stress()).max() < 1e-7


def test_a_general_cell_relaxes_its_shape_to_the_cubic_minimum():
    """The primitive fcc cell (not lower triangular: PotentialCalculator evaluates in the
    frame where it is, and rotates forces and stress back): the stress equals ASE's LJ, and
    UnitCellFilter with shear free relaxes the rattled cell to fcc at scipy's lattice
    constant, 60-degree angles."""
    from ase.filters import UnitCellFilter

    cut = 6.0
    pot = LennardJones(EPS, SIG, cutoff=cut)
    a_ref = cubic_lattice_constant(pot)
    atoms = bulk("Ar", "fcc", a=5.45).repeat(4)
    atoms.rattle(0.05, seed=1)
    atoms.set_cell(atoms.cell.array @ (np.eye(3) + [[0, 0.02, 0], [0, 0, 0.01], [0, 0, 0]]),
                   scale_atoms=True)
    peer = atoms.copy()
    peer.calc = ASELennardJones(epsilon=EPS, sigma=SIG, rc=cut, smooth=False)
    atoms.calc = PotentialCalculator(pot)
    ref = peer.get_stress()
    assert np.abs(atoms.get_stress() - ref).max() < 1e-12 * np.abs(ref).max()
    assert np.abs(atoms.get_forces() - peer.get_forces()).max() < 1e-12
    BFGS(UnitCellFilter(atoms), logfile=None).run(fmax=1e-7, steps=400)
    lengths_angles = atoms.cell.cellpar()
    assert np.allclose(lengths_angles[:3], 4 * a_ref / np.sqrt(2), rtol=1e-6)
    assert np.allclose(lengths_angles[3:], 60.0, atol=1e-4)


def test_simulation_pressure_is_ases_stress_with_the_ideal_gas():
    """At t = 0 and after a run (two subsystems on different steps, at a common time):
    (sum m v v^T + W) / V equals -ASE's stress with include_ideal_gas of the reported atoms."""
    atoms = argon(jitter=0.1)
    atoms.set_velocities(np.random.default_rng(1).normal(0, 0.004, atoms.positions.shape))
    a, b = LennardJones(EPS, SIG, cutoff=CUT).shares(2)
    sim = Simulation(atoms, [Subsystem(a, 4 * units.fs, name="a"),
                             Subsystem(b, 4 * units.fs, name="b")])
    for t in (0.0, 40 * units.fs):
        sim.run(t - sim.time)
        frame = sim.get_atoms()
        frame.calc = PotentialCalculator(LennardJones(EPS, SIG, cutoff=CUT))
        ref = -frame.get_stress(voigt=False, include_ideal_gas=True)
        p = sim.pressure(tensor=True)
        assert np.allclose(p, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
        assert np.isclose(sim.pressure(), np.trace(ref) / 3, rtol=1e-12)
        assert np.allclose(sim.virial(), -frame.get_stress(voigt=False) * frame.get_volume(),
                           rtol=0, atol=1e-12 * np.abs(ref).max() * frame.get_volume())



@pytest.mark.parametrize("primitive", [False, True], ids=["box", "turned fcc cell"])
def test_the_avi_integrator_gives_ases_stress_on_request(tmp_path, primitive):
    """After AVI steps, atoms.get_stress() (what MDLogger(stress=True) asks for) equals ASE's
    own LJ calculator on the same atoms, in a sheared box and in ASE's fcc primitive cell (run
    in its standard form, reported in the atoms' frame); with the ideal gas it is minus the
    simulation's pressure tensor. It is evaluated on request only: a trajectory frame does not
    carry it, and asked for after the run went on it is refused by name."""
    import io

    from ase.calculators.calculator import PropertyNotImplementedError
    from ase.io import read
    from ase.md import MDLogger

    from avimd import AVI

    if primitive:
        atoms = bulk("Ar", "fcc", a=5.4).repeat(5)
    else:
        atoms = argon()
        atoms.set_cell(atoms.cell.array * [1.0, 1.05, 0.97], scale_atoms=True)
    rng = np.random.default_rng(3)
    atoms.positions += rng.normal(0, 0.1, atoms.positions.shape)
    atoms.set_velocities(rng.normal(0, 0.004, atoms.positions.shape))
    dyn = AVI(atoms, 4 * units.fs, subsystems=[Subsystem(LennardJones(EPS, SIG, cutoff=CUT),
                                                         4 * units.fs)],
              trajectory=str(tmp_path / "t.traj"))
    assert (dyn.frame_rotation is not None) == primitive
    log = io.StringIO()
    dyn.attach(MDLogger(dyn, atoms, log, stress=True), interval=2)
    dyn.run(6)
    peer = atoms.copy()
    peer.calc = ASELennardJones(epsilon=EPS, sigma=SIG, rc=CUT, smooth=False)
    ref = peer.get_stress()
    assert np.abs(ref[3:]).max() > 1e-3 * np.abs(ref[:3]).max()  # shear stress present
    assert np.allclose(atoms.get_stress(), ref, rtol=0, atol=1e-11 * np.abs(ref).max())
    with_gas = atoms.get_stress(voigt=False, include_ideal_gas=True)
    p = dyn.sim.pressure(tensor=True)
    if primitive:
        p = dyn.frame_rotation @ p @ dyn.frame_rotation.T
    assert np.allclose(-with_gas, p, rtol=0, atol=1e-11 * np.abs(p).max())
    assert len(log.getvalue().splitlines()) == 5  # header and 4 lines with the stress
    assert "stress" in log.getvalue()
    frames = read(tmp_path / "t.traj", index=":")
    assert "stress" not in frames[-1].calc.results
    import pickle

    sent = pickle.loads(pickle.dumps(atoms))  # to another process: without the integrator
    assert sent.calc._dyn is None and len(pickle.dumps(atoms)) < 4 * atoms.positions.nbytes + 8000
    assert np.isclose(sent.get_potential_energy(), atoms.get_potential_energy(), rtol=0)
    held = atoms.calc
    dyn.run(1)
    held.results.pop("stress")
    with pytest.raises(PropertyNotImplementedError, match="t = 24 fs was asked for after the "
                                                          "run went on to t = 28 fs"):
        held.get_property("stress", held.atoms)

def test_an_ase_calculator_subsystem_gives_its_stress_to_the_pressure():
    """A subsystem driven by ASE's LJ calculator: its virial is -stress V from the calculator,
    the same pressure as the compiled LJ on the same atoms."""
    from potentials import ASECalculator

    atoms = argon(jitter=0.1)
    atoms.set_velocities(np.random.default_rng(2).normal(0, 0.004, atoms.positions.shape))
    peer = ASECalculator(ASELennardJones(epsilon=EPS, sigma=SIG, rc=CUT, smooth=False))
    ours = Simulation(atoms, [Subsystem(LennardJones(EPS, SIG, cutoff=CUT), 4 * units.fs)])
    theirs = Simulation(atoms, [Subsystem(peer, 4 * units.fs)])
    assert np.allclose(theirs.pressure(tensor=True), ours.pressure(tensor=True), rtol=0,
                       atol=1e-12 * abs(ours.pressure()))


def test_molecular_pressure_of_rigid_water_against_numpy():
    """SETTLE water: each molecule counts at its centre of mass. The reference, in numpy from
    the reported frame: W_mol = W - sum (x_i - R) F_i, K_mol = sum M V V^T."""
    atoms = water_box(27, model="spc/e", seed=2)
    atoms.set_velocities(np.random.default_rng(4).normal(0, 0.005, atoms.positions.shape))
    subs, constraints = water_subsystems(atoms, {"nonbonded": 1.0 * units.fs}, cutoff=4.0)
    sim = Simulation(atoms, subs, constraints=constraints)
    sim.run(10 * units.fs)
    assert sim.molecular_pressure
    frame = sim.get_atoms()
    frame.calc = PotentialCalculator(subs)
    w = -frame.get_stress(voigt=False) * frame.get_volume()
    f, x, v, m = frame.get_forces(), frame.positions, frame.get_velocities(), frame.get_masses()
    box = np.diag(frame.cell.array)
    kin = np.zeros((3, 3))
    for mol in np.unique(water_molecules(frame)):
        idx = np.flatnonzero(water_molecules(frame) == mol)
        u = x[idx] - x[idx[0]]
        u -= box * np.round(u / box)
        mm = m[idx]
        r = mm @ u / mm.sum()
        vc = mm @ v[idx] / mm.sum()
        kin += mm.sum() * np.outer(vc, vc)
        w -= (u - r).T @ f[idx]
    ref = (kin + w) / frame.get_volume()
    p = sim.pressure(tensor=True)
    assert np.allclose(p, ref, rtol=0, atol=1e-11 * np.abs(ref).max())
    # and not the atomic formula, which would need the constraint forces
    atomic = -frame.get_stress(voigt=False, include_ideal_gas=True)
    assert np.abs(atomic - ref).max() > 1e-3 * np.abs(ref).max()


def test_pressure_unavailable_says_why():
    open_atoms = Atoms("Ar2", positions=[[0, 0, 0], [3.8, 0, 0]])
    sim = Simulation(open_atoms, [Subsystem(LennardJones(EPS, SIG, cutoff=CUT), units.fs)])
    assert "not periodic" in sim.pressure_unavailable()
    with pytest.raises(InputError, match="not periodic"):
        sim.pressure()
    atoms = argon()
    field = Subsystem(UniformField([0.0, 0.0, -0.01]), units.fs, name="gravity")
    sim = Simulation(atoms, [Subsystem(LennardJones(EPS, SIG, cutoff=CUT), units.fs), field])
    with pytest.raises(InputError, match="gravity.*UniformField.*no virial.*origin"):
        sim.virial()
    atoms.calc = PotentialCalculator(UniformField([0.0, 0.0, -0.01]))
    with pytest.raises(InputError, match="UniformField has no virial"):
        atoms.get_stress()
    with pytest.raises(InputError, match="V the cell's volume.*this cell has none"):
        open_atoms.calc = PotentialCalculator(LennardJones(EPS, SIG, cutoff=CUT))
        open_atoms.get_stress()  # no cell at all


def test_stress_with_open_axes_is_ases_with_the_cells_volume():
    """A slab (hexagonal and rectangular) and a cluster in a cell: -W / V with V the cell's
    volume, vacuum included, as ASE's LJ gives it; from the calculator and from the AVI's
    published state (an MD logger's stress); a slab's in-plane lattice relaxes with a
    filter's mask to where ASE's LJ relaxes it."""
    from ase.build import fcc100, fcc111

    from avimd import AVI

    hexagonal, square = fcc111("Ar", (8, 8, 4), a=5.26, vacuum=6.0), \
        fcc100("Ar", (6, 6, 4), a=5.26, vacuum=6.0)
    cluster = fcc111("Ar", (3, 3, 3), a=5.26)
    cluster.pbc = False
    cluster.center(vacuum=5.0)
    for atoms in (hexagonal, square, cluster):
        atoms.rattle(0.1, seed=1)
        peer = atoms.copy()
        peer.calc = ASELennardJones(epsilon=EPS, sigma=SIG, rc=CUT, smooth=False)
        atoms.calc = LennardJones(EPS, SIG, cutoff=CUT)
        ref = peer.get_stress()
        assert np.abs(ref).max() > 1e-5
        assert np.abs(atoms.get_stress() - ref).max() < 1e-12 * np.abs(ref).max()
        dyn = AVI(atoms, 2 * units.fs)  # t = 0: the state given
        assert np.abs(atoms.get_stress() - ref).max() < 1e-12 * np.abs(ref).max()
        dyn.run(2)
        peer.positions = atoms.positions
        assert np.abs(atoms.get_stress() - peer.get_stress()).max() < 1e-12 * np.abs(ref).max()
    cells = []
    for calc in (LennardJones(EPS, SIG, cutoff=CUT),
                 ASELennardJones(epsilon=EPS, sigma=SIG, rc=CUT, smooth=False)):
        atoms = fcc111("Ar", (6, 6, 2), a=5.6, vacuum=6.0)  # stretched in the plane
        atoms.calc = calc
        BFGS(FrechetCellFilter(atoms, mask=[1, 1, 0, 0, 0, 1]), logfile=None).run(fmax=1e-5)
        cells.append(atoms.cell.array.copy())
    assert abs(cells[0][0, 0] - 6 * 5.6 / np.sqrt(2)) > 0.1  # it moved
    assert np.abs(cells[0] - cells[1]).max() < 1e-4


RUN = """
[system]
builder = "water_box"
options = { n_molecules = 27, seed = 2, model = "spc/e" }

[velocities]
temperature_K = 300.0
seed = 4

[water]
dt_fs = { nonbonded = 2.0 }
cutoff = 4.0

[run]
duration_ps = 0.02
sync_fs = 4.0
"""


def test_avimd_run_reports_the_pressure_in_bar(tmp_path, monkeypatch, capsys):
    from avimd.cli import main
    from avimd.config import Config

    (tmp_path / "run.toml").write_text(RUN)
    monkeypatch.chdir(tmp_path)
    # a random start heats in 20 fs: the energy tolerance is not what is tested here
    assert main(["run", "run.toml", "--quiet", "--tol-energy", "1"]) == 0
    report = capsys.readouterr().out
    line = next(s for s in report.splitlines() if s.startswith("pressure:"))
    assert "bar" in line and "molecular" in line and "at the 6 sampled times" in line
    sim, _, series = Config.from_file(tmp_path / "run.toml").run(quiet=True)
    assert np.isclose(series["pressure"][-1], sim.pressure() / units.bar, rtol=1e-12)
    assert f"last {series['pressure'][-1]:.4g} bar" in line
