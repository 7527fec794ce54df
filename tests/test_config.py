"""`avimd run CONFIG`: TOML runs from builders and structure files, and config errors."""

import MDAnalysis as mda
import numpy as np
import pytest
from ase.io import read, write

from avimd import Simulation
from avimd.build import polymer_cluster
from avimd.cli import main
from avimd.config import Config, ConfigError

WATER = """
[system]
builder = "water_box"
options = {{ n_molecules = 8, seed = 2 }}

[velocities]
temperature_K = 300.0
seed = 4

[water]
dt_fs = {{ bonds = 0.25, angles = 0.5, nonbonded = 1.0 }}
cutoff = 3.0

[[subsystems]]
name = "push"
potential = "UniformField"
dt_fs = 0.7
select = {{ element = "O" }}
parameters = {{ force = [0.0, 0.0, 0.001] }}

[run]
duration_ps = 0.05
sync_fs = 1.0

[output]
traj = "{d}/w.traj"
h5md = "{d}/w.h5md"
interval_fs = 10.0
checkpoint = "{d}/w.npz"
checkpoint_interval_fs = 25.0
"""


def write_config(tmp_path, text, name="run.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_water_config_runs_with_outputs_and_checkpoint(tmp_path):
    cfg = Config.from_file(write_config(tmp_path, WATER.format(d=tmp_path)))
    sim, t, series = cfg.run(quiet=True)
    assert sim.names == ["bonds", "angles", "nonbonded", "push"]
    o = np.flatnonzero(sim.numbers == 8)
    assert np.array_equal(sim.subsystems[3].particles, o)
    assert np.isclose(sim.time / 1000 / 0.09822694788464063, 0.05, rtol=1e-6)
    assert len(t) == 51
    frames = read(tmp_path / "w.traj", index=":")
    assert len(frames) == 6 and len(mda.Universe(str(tmp_path / "w.h5md")).trajectory) == 6
    back = Simulation.from_checkpoint(tmp_path / "w.npz")  # written at 25 and 50 fs
    assert np.isclose(back.time, sim.time)
    # velocities: Maxwell-Boltzmann at 300 K with zero net momentum
    p = frames[0].get_momenta()
    assert np.abs(p.sum(axis=0)).max() < 1e-12
    assert 150 < frames[0].get_temperature() < 450


def test_structure_files_with_topology_and_selections(tmp_path):
    atoms, bonds, angles = polymer_cluster(n_chains=2, n_beads=5)
    u = mda.Universe.empty(len(atoms), trajectory=True)
    u.add_TopologyAttr("names", ["C"] * len(atoms))
    u.add_TopologyAttr("elements", ["C"] * len(atoms))
    u.add_TopologyAttr("resids", [1])
    u.atoms.positions = atoms.positions
    u.add_TopologyAttr("bonds", [tuple(b) for b in bonds])
    u.atoms.write(str(tmp_path / "chains.pdb"), bonds="conect")
    write(tmp_path / "chains.xyz", atoms)
    text = """
[system]
structure = "chains.pdb"
topology = "chains.pdb"

[[subsystems]]
potential = "HarmonicBond"
dt_fs = 2.0
parameters = { pairs = "bonds", k = 2.0, r0 = 3.8 }

[[subsystems]]
potential = "HarmonicAngle"
dt_fs = 3.0
parameters = { triples = "angles", k = 0.5, theta0 = 2.8 }

[[subsystems]]
potential = "LennardJones"
dt_fs = 5.0
select = { mdanalysis = "index 0:4" }
parameters = { epsilon = 0.0104, sigma = 3.4, cutoff = 8.5, exclusions = "exclusions" }

[run]
duration_ps = 0.09
sync_fs = 30.0
"""
    sim, t, series = Config.from_file(write_config(tmp_path, text)).run(quiet=True)
    assert {tuple(sorted(b)) for b in sim.subsystems[0].potential.terms.tolist()} == \
        {tuple(sorted(b)) for b in bonds.tolist()}
    assert len(sim.subsystems[1].potential.terms) == len(angles)
    assert sim.subsystems[2].particles.tolist() == [0, 1, 2, 3, 4]
    assert np.abs(series["linear_momentum"] - series["linear_momentum"][0]).max() < 1e-13
    # an ase-readable structure with an index-range selection
    text2 = """
[system]
structure = "chains.xyz"

[[subsystems]]
potential = "LennardJones"
dt_fs = 5.0
select = { range = [2, 8] }
parameters = { epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }
"""
    sim2, _, _ = Config.from_file(write_config(tmp_path, text2, "b.toml")).run(quiet=True)
    assert sim2.subsystems[0].particles.tolist() == list(range(2, 8))


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("[run]", "[run]\nlength = 3"), r"unknown key run.length"),
    (lambda s: s.replace("duration_ps = 0.05", 'duration_ps = "long"'),
     r"run.duration_ps = 'long': expected a finite number"),
    (lambda s: s.replace("dt_fs = 0.7", "dt_fs = -0.7"),
     r"subsystems\[0\].dt_fs = -0.7: expected a number > 0"),
    (lambda s: s.replace('{ element = "O" }', '{ element = "Xe" }'),
     r"subsystems\[0\].select = \{'element': 'Xe'\}: expected a selection matching at least "
     r"one atom"),
    (lambda s: s.replace('builder = "water_box"', 'structure = "nowhere.pdb"'),
     r"system.structure = 'nowhere.pdb': expected an existing file"),
    (lambda s: s.replace('"UniformField"', '"Gravity"'),
     r"subsystems\[0\].potential = 'Gravity': expected one of"),
    (lambda s: s.replace("interval_fs = 10.0", "interval_fs = 2.5"),
     r"output.interval_fs = 2.5: expected a multiple of run.sync_fs = 1 fs$"),
    # sync_fs never set: the message says it is a default and what to set
    (lambda s: s.replace("sync_fs = 1.0", "").replace("interval_fs = 10.0", "interval_fs = 8.0"),
     r"output.interval_fs = 8.0: expected a multiple of run.sync_fs = 10 fs \(the default: set "
     r"\[run\] sync_fs\)"),
    (lambda s: s + "\n[barostat]\nP = 3\n", r"unknown section \[barostat\]"),
    # combinations that were accepted, or failed only after a file was created
    (lambda s: s.replace("[output]", '[output]\noverwrite = "false"'),
     r"output.overwrite = 'false': expected true or false \(a TOML boolean"),
    (lambda s: s.replace("w.h5md", "w.traj"), r"output.traj and output.h5md are the same file"),
    (lambda s: s.replace("w.npz", "w.h5md"), r"output.h5md and output.checkpoint are the same"),
    (lambda s: s.replace('w.traj"', 'x.h5md"'),
     r"output.traj '.*x.h5md' would be ASE's .traj format \(ase.io.Trajectory\) under an H5MD "
     r"name: for an H5MD file set output.h5md = '.*x.h5md', or name it '.*x.traj'"),
    (lambda s: s.replace('w.h5md"', 'x.traj"'),
     r"output.h5md '.*x.traj' would be an H5MD \(HDF5\) file under the name of ASE's .traj "
     r"format: for ASE's format set output.traj"),
    (lambda s: "\n".join(l for l in s.splitlines() if not l.startswith("checkpoint =")),
     r"output.checkpoint_interval_fs needs output.checkpoint"),
    (lambda s: "\n".join(l for l in s.splitlines() if not l.startswith(("traj =", "h5md ="))),
     r"output.interval_fs needs output.traj or output.h5md"),
    (lambda s: s.replace("sync_fs = 1.0", "sync_fs = 70.0"),
     r"run.sync_fs = 70.0: expected at most run.duration_ps = 0.05 ps"),
    (lambda s: s.replace("duration_ps = 0.05", "duration_ps = 0.0505"),
     r"run.duration_ps = 0.0505: expected a whole number of run.sync_fs = 1 fs intervals "
     r"\(e.g. 0.05 or 0.051 ps\)"),
    (lambda s: s.replace('{ element = "O" }', "{ range = [0, 30] }"),
     r"subsystems\[0\].select.range = \[0, 30\]: expected .*stop <= 24 \(the system has 24"),
    (lambda s: s.replace('{ element = "O" }', "{ range = [5, 2] }"),
     r"subsystems\[0\].select.range = \[5, 2\]"),
    (lambda s: s.replace("duration_ps = 0.05", "duration_ps = 1e20").replace(
        "sync_fs = 1.0", "sync_fs = 1e19").replace("interval_fs = 10.0", "interval_fs = 1e19")
        .replace("checkpoint_interval_fs = 25.0", "checkpoint_interval_fs = 1e19"),
     r"run.duration_ps = 1e\+20: expected a run the event queue can hold"),
    (lambda s: s.replace("interval_fs = 10.0", "interval_fs = 100.0"),
     r"output.interval_fs = 100.0: expected at most the run, 50 fs"),
    (lambda s: s.replace("cutoff = 3.0", 'cutoff = 3.0\nmodel = "spc/e"'),
     r"water.dt_fs = .*expected a table with nonbonded \(the rigid model 'spc/e' has no bonds "
     r"or angles: constraints hold them\)"),
])
def test_config_errors_name_key_value_and_expectation(tmp_path, edit, message):
    path = write_config(tmp_path, edit(WATER.format(d=tmp_path)))
    with pytest.raises(ConfigError, match=message):
        Config.from_file(path).run(quiet=True)
    assert not list(tmp_path.glob("w.*"))  # nothing was started or written


def test_cli_run_config_and_errors(tmp_path, capsys):
    path = write_config(tmp_path, WATER.format(d=tmp_path))
    assert main(["run", str(path), "--quiet"]) == 0
    out = capsys.readouterr().out
    # the field breaks translation invariance: reported, and not held against the tolerance
    assert "not conserved: push not translation invariant" in out
    bad = write_config(tmp_path, "[system]\nbuilder = 'water_box'\n", "bad.toml")
    assert main(["run", str(bad), "--quiet"]) == 2
    assert "no subsystems" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "missing.toml")]) == 2


def test_the_report_says_what_box_the_run_had():
    # a plain .xyz has no cell: the run was open, which the report did not say
    from ase import Atoms

    from avimd import Simulation, Subsystem
    from avimd.cli import _box
    from potentials import LennardJones

    def box(cell, pbc):
        atoms = Atoms("Ar2", positions=[(1, 1, 1), (4, 4, 4)], cell=cell, pbc=pbc)
        return _box(Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, 4.0), 1.0)]))

    assert box(None, False) == "open boundaries (no periodic axis)"
    assert box([10, 11, 12.5], True) == "periodic box 10 x 11 x 12.5 Å"
    assert box([10, 11, 0], (True, True, False)) == \
        "periodic along xy (10, 11 Å), open along the others"
    tilted = box([[10, 0, 0], [3, 10, 0], [0, 0, 10]], True)
    assert tilted.startswith("triclinic periodic cell 10 x 10.44 x 10 Å, angles 90, 90, 73.3")


def test_default_run_is_the_embedded_config(capsys):
    assert main(["run", "--quiet", "--duration", "3"]) == 0
    out = capsys.readouterr().out
    assert "96 atoms, 3 subsystems (bonds 4 fs, angles 6 fs, lj 10 fs), on cpu; open " \
        "boundaries (no periodic axis)" in out
    row = next(line for line in out.splitlines() if line.startswith("linear_momentum"))
    assert row.split()[1:3] == ["amu", "Å/ps"]
    assert float(row.split()[5]) < 1e-12  # max deviation relative to sum |m v|


def test_progress_bar_ends_at_the_run_length_without_warnings(capsys, recwarn):
    # the main job: 1666 sync intervals of 60 fs (99.96 ps), whose summed time passes the bar's
    # total by round-off
    assert main(["run"]) == 0
    err = capsys.readouterr().err
    assert "100%" in err and "100/100 ps" in err
    assert not [w for w in recwarn if "clamping" in str(w.message)]
    assert "-00:00" not in err


def test_progress_bar_fills_when_the_summed_time_ends_short_by_round_off():
    # a run of 0.02 ps whose sampled times end at 0.019999999999999997 ps (as `avimd run` of
    # the tip3p box did): the bar is full, not 99.99%
    import io

    from avimd._progress import Progress

    stream = io.StringIO()
    bar = Progress(0.02, stream=stream)
    bar.update(0.01, 1.0, None)
    bar.update(0.019999999999999997, 1.0, None)
    assert bar.bar.n == bar.bar.total == 0.02
    bar.close()
    assert "100%|##########| 0.02/0.02 ps" in stream.getvalue()


def test_sync_that_no_step_divides_is_said_and_runaway_limits_configurable(tmp_path, capsys):
    import io

    text = """
[system]
builder = "polymer_cluster"
options = { n_chains = 2, n_beads = 4, seed = 0 }

[[subsystems]]
name = "lj"
potential = "LennardJones"
dt_fs = 7.0
parameters = { epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }

[run]
duration_ps = 0.1
sync_fs = 10.0
max_displacement = 0.001
"""
    stream = io.StringIO()
    cfg = Config.from_file(write_config(tmp_path, text))
    with pytest.raises(Exception, match=r"run blown up: particle \d+ drifted more than 0.001 Å"):
        cfg.run(stream=stream)
    assert "note: run.sync_fs = 10 fs is not a multiple of the step of lj (7 fs)" in \
        stream.getvalue()
    off = write_config(tmp_path, text.replace("max_displacement = 0.001",
                                              "max_displacement = false"), "off.toml")
    sim, _, _ = Config.from_file(off).run(quiet=True)
    assert sim._max_dx2 == float("inf")


RIGID = """
[system]
builder = "water_box"
options = {{ n_molecules = 27, seed = 2, model = "spc/e" }}

[velocities]
temperature_K = 300.0
seed = 4

[water]
dt_fs = {{ nonbonded = 2.0 }}
cutoff = 4.0

[run]
duration_ps = 0.04
sync_fs = 2.0

[output]
traj = "{d}/w.traj"
interval_fs = 20.0
checkpoint = "{d}/w.npz"
"""


def test_system_repeat_copies_builders_and_structures_with_their_topology(tmp_path):
    # LAMMPS's replicate: each copy of a periodic box sees what the box saw (the cutoff below
    # half of it), so every part's energy doubles; the water parts need the copies' bonds
    from avimd.build import water_box

    text = WATER.format(d=tmp_path).replace("[output]", "[unused]").split("[unused]")[0]
    one = Config.from_string(text)
    two = Config.from_string(text.replace("seed = 2 }", "seed = 2 }\nrepeat = [2, 1, 1]"))
    sim1, sim2 = one.prepare()[0], two.prepare()[0]
    assert sim2.n_atoms == 2 * sim1.n_atoms == 48
    lengths = np.linalg.norm(sim1.cell, axis=1) * [2, 1, 1]
    assert two.notes[0] == ("[system] repeat [2, 1, 1]: 48 atoms, 24 in each of 2 copies; cell "
                            "lengths " + ", ".join(f"{v:.6g}" for v in lengths) + " Å")
    e1, e2 = sim1.potential_energy(True), sim2.potential_energy(True)
    assert set(e1) == {"bonds", "angles", "nonbonded", "push"}
    for name in e1:
        assert np.isclose(e2[name], 2 * e1[name], rtol=1e-12, atol=1e-12), name
    # a structure read by MDAnalysis: its universe (bonds, residues) is copied too, each
    # copy's residues numbered after the last copy's, so a resid names one copy
    box = water_box(8, seed=2)
    u = mda.Universe.empty(24, n_residues=8, atom_resindex=np.repeat(np.arange(8), 3),
                           trajectory=True)
    u.add_TopologyAttr("names", list("OHH") * 8)
    u.add_TopologyAttr("elements", list("OHH") * 8)
    u.add_TopologyAttr("resids", np.arange(1, 9))
    u.add_TopologyAttr("resnames", ["HOH"] * 8)
    u.add_TopologyAttr("bonds", [tuple(b) for b in box.info["bonds"]])
    u.atoms.positions = box.positions
    u.dimensions = list(box.cell.lengths()) + [90.0, 90.0, 90.0]
    u.atoms.write(str(tmp_path / "w.pdb"), bonds="conect")
    structure = text.replace('builder = "water_box"\noptions = { n_molecules = 8, seed = 2 }',
                             'structure = "w.pdb"\ntopology = "w.pdb"\nrepeat = [1, 2, 1]')
    structure = structure.replace('select = { element = "O" }',
                                  'select = { mdanalysis = "resid 9 and name O" }')
    cfg = Config.from_file(write_config(tmp_path, structure))
    sim = cfg.prepare()[0]
    assert sim.n_atoms == 48
    assert sim.subsystems[3].particles.tolist() == [24]  # the first O of the second copy
    bonds = {tuple(sorted(b)) for b in sim.subsystems[0].potential.terms.tolist()}
    assert bonds == {tuple(sorted(b)) for b in np.concatenate([box.info["bonds"],
                                                               box.info["bonds"] + 24]).tolist()}
    assert np.allclose(sim.get_positions()[24:], np.round(box.positions, 3) +
                       [0.0, box.cell[1, 1], 0.0], atol=2e-3)  # (a PDB's 3 decimals)


@pytest.mark.parametrize("value, message", [
    ("0", r"system.repeat = 0: expected a whole number >= 1 or three of them"),
    ("[2, 2]", r"system.repeat = \[2, 2\]: expected a whole number >= 1 or three"),
    ("[1, 1.5, 1]", r"system.repeat = \[1, 1.5, 1\]: expected a whole number"),
    ("true", r"system.repeat = True: expected a whole number"),
])
def test_system_repeat_is_checked(tmp_path, value, message):
    text = WATER.format(d=tmp_path).replace("seed = 2 }", f"seed = 2 }}\nrepeat = {value}")
    with pytest.raises(ConfigError, match=message):
        Config.from_string(text).prepare()


def test_system_repeat_needs_a_cell_and_no_openmm(tmp_path):
    text = """
[system]
builder = "polymer_cluster"
options = { n_chains = 2, n_beads = 5 }
repeat = [1, 1, 2]

[[subsystems]]
potential = "HarmonicBond"
dt_fs = 2.0
parameters = { pairs = "bonds", k = 2.0, r0 = 3.8 }
"""
    with pytest.raises(ConfigError, match=r"system.repeat = \[1, 1, 2\]: expected copies only "
                                          r"along the cell's vectors \(the system has no cell "
                                          r"vector 2"):
        Config.from_string(text).prepare()
    openmm_text = """
[system]
openmm = { pdb = "x.pdb", forcefield = ["amber14-all.xml"], dt_fs = 1.0 }
repeat = 2
"""
    with pytest.raises(ConfigError, match=r"system.repeat = 2: expected no repeat with openmm"):
        Config.from_string(openmm_text).prepare()


def test_a_water_cutoff_longer_than_half_the_box_names_the_config_key(tmp_path):
    # 27 molecules and no cutoff: the default 9 Å was refused by the potential, naming
    # atoms.repeat (Python's remedy) and a box length that looked longer than the cutoff
    from avimd.build import water_box

    half = 0.5 * water_box(8, seed=2).cell.lengths().min()
    text = WATER.format(d=tmp_path).replace("cutoff = 3.0\n", "")
    with pytest.raises(ConfigError, match=r"water.cutoff = 9 Å \(the default\) is longer than "
                                          r"half the box \(.* Å for 8 molecules\): set \[water\] "
                                          rf"cutoff to at most {half:.4g}, or more molecules"):
        Config.from_string(text).prepare()
    with pytest.raises(ConfigError, match=r"water.cutoff = 3.5 Å is longer"):
        Config.from_string(text.replace("[water]\n", "[water]\ncutoff = 3.5\n")).prepare()
    assert half < 3.5 and half > 3.0


def test_rigid_water_config_runs_under_its_constraints_and_compares(tmp_path):
    from avimd import clusters
    from avimd.compare import run_plan

    cfg = Config.from_file(write_config(tmp_path, RIGID.format(d=tmp_path)))
    sim, t, series = cfg.run(quiet=True)
    assert sim.names == ["nonbonded"]
    assert (sim._clusters.kind == clusters.SETTLE).all() and sim.degrees_of_freedom == 6 * 27
    x = read(tmp_path / "w.traj", index=-1).positions
    assert np.allclose(np.linalg.norm(x[1::3] - x[0::3], axis=1), 1.0, rtol=0, atol=1e-12)
    back = Simulation.from_checkpoint(tmp_path / "w.npz")
    assert back.degrees_of_freedom == sim.degrees_of_freedom
    row = run_plan(Config.from_file(write_config(tmp_path, RIGID.format(d=tmp_path))).data,
                   {"name": "VV 1", "dt_fs": {"nonbonded": 1.0}}, 0.01, 2.0)
    assert row["momentum_error"] < 1e-10 and 150 < row["temperature_K"] < 1500


@pytest.mark.parametrize("table, dof_per_molecule", [('bonds = "hydrogen"', 9 - 2),
                                                     ('rigid = "molecules"', 6)])
def test_constraints_tables_of_a_config(tmp_path, table, dof_per_molecule):
    text = WATER.format(d=tmp_path) + f"\n[[constraints]]\n{table}\n"
    sim, _, _ = Config.from_file(write_config(tmp_path, text)).run(quiet=True)
    assert sim.degrees_of_freedom == 8 * dof_per_molecule
    x = sim.get_positions()
    start = Config.from_file(write_config(tmp_path, text, "again.toml")).build_atoms()[0]
    r0 = np.linalg.norm(start.positions[1::3] - start.positions[0::3], axis=1)
    assert np.abs(np.linalg.norm(x[1::3] - x[0::3], axis=1) - r0).max() < 1e-8


def test_a_config_freezes_and_confines_atoms(tmp_path):
    """[[constraints]] freeze = <selection> (ASE's FixAtoms) and confine = <selection> with
    plane_normal or line (avimd.LinearConstraints): the frozen atoms stay, the confined ones
    move in their plane or along their line, the degrees of freedom count them, and the
    momenta are marked as not conserved."""
    text = WATER.format(d=tmp_path) + """
[[constraints]]
freeze = { range = [0, 3] }

[[constraints]]
confine = { range = [3, 6] }
plane_normal = [0.0, 0.0, 2.0]

[[constraints]]
confine = { mdanalysis = "index 6:8" }
line = [1.0, 1.0, 0.0]
"""
    config = Config.from_file(write_config(tmp_path, text))
    start = config.build_atoms()[0].positions.copy()
    sim, _, _ = config.run(quiet=True)
    moved = sim.get_positions() - start
    assert (moved[:3] == 0.0).all() and np.abs(moved[3:6, 2]).max() < 1e-13
    assert np.abs(moved[3:6, :2]).max() > 1e-3
    assert np.abs(moved[6:9, 0] - moved[6:9, 1]).max() < 1e-13
    assert np.abs(moved[6:9, 2]).max() < 1e-13 and np.abs(moved[6:9]).max() > 1e-3
    assert sim.degrees_of_freedom == 3 * 24 - 9 - 3 - 6
    assert "FixAtoms holds 3 atoms still; 6 atoms confined" in \
        sim.not_conserved["linear_momentum"]


@pytest.mark.parametrize("table, message", [
    ('bonds = "all"', r'constraints\[0\].bonds = .all.: expected "hydrogen"'),
    ('rigid = "molecules"\npairs = [[0, 1]]', r"not bond constraints \(bonds or pairs\) "
                                            r"and rigid bodies"),
    ('freeze = "all"\nline = [1, 0, 0]', r"not frozen atoms \(freeze\) and confined atoms"),
    ('confine = "all"', r"needs confine = <selection> and one of plane_normal"),
    ('confine = "all"\nline = [0, 0]', r"constraints\[0\].line = \[0, 0\]: expected three "
                                       r"numbers"),
    ('confine = { element = "Xe" }\nline = [0, 0, 1]', r"a selection matching at least one"),
    ('pairs = [[0, 0]]', r"constraints\[0\]: BondConstraints: pair 0 constrains atom 0 to "
                         r"itself"),
    ('rotation = "euler"\ngroups = [[0, 1, 2]]', r"rotation must be one of"),
])
def test_constraints_table_errors(tmp_path, table, message):
    text = WATER.format(d=tmp_path) + f"\n[[constraints]]\n{table}\n"
    with pytest.raises(ConfigError, match=message):
        Config.from_file(write_config(tmp_path, text)).run(quiet=True)
