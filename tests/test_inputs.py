"""Inputs from other programs: LAMMPS data files (numeric types, their masses) and water read
from PDB (O H H order, no topology) go to the water split; a scalar water step."""

import ase.io
import numpy as np
import pytest
from ase import units

from avimd import InputError, Simulation
from avimd.build import water_box, water_subsystems
from avimd.config import Config, ConfigError

RUN = """
[system]
{system}

[water]
dt_fs = {{ bonds = 0.25, angles = 0.5, nonbonded = 1.0 }}
cutoff = 4.0

[run]
duration_ps = 0.004
sync_fs = 1.0
"""


def _energies(atoms):
    sim = Simulation(atoms, water_subsystems(atoms, dt={"bonds": 0.25 * units.fs, "angles":
                                                        0.5 * units.fs, "nonbonded": 1.0 *
                                                        units.fs}, cutoff=4.0))
    return sim.potential_energy(per_subsystem=True)


@pytest.fixture
def box():
    return water_box(27, seed=0)


def test_lammps_data_file_types_and_masses(tmp_path, box):
    ase.io.write(tmp_path / "w.data", box, format="lammps-data", atom_style="full",
                 masses=True, specorder=["O", "H"])
    text = RUN.format(system='structure = "w.data"\ntopology = "w.data"')
    cfg = Config.from_string(text, base=tmp_path)
    atoms, _, _ = cfg.build_atoms()
    assert list(atoms.get_chemical_symbols()[:3]) == ["O", "H", "H"]  # types 1, 2 by mass
    assert np.allclose(atoms.get_masses(), box.get_masses(), atol=1e-6)
    sim, _, _ = cfg.run(quiet=True)
    ref = _energies(box)
    for name, e in Simulation(atoms, sim.subsystems).potential_energy(True).items():
        assert e == pytest.approx(ref[name], rel=1e-8, abs=1e-9)
    # a types table overrides the masses; a type with neither is refused by name
    cfg = Config.from_string(text.replace('topology = "w.data"',
                                          'topology = "w.data"\ntypes = { 1 = "O", 2 = "H" }'),
                             base=tmp_path)
    assert cfg.build_atoms()[0].get_chemical_symbols()[:2] == ["O", "H"]
    bad = Config.from_string(text.replace('topology = "w.data"',
                                          'topology = "w.data"\ntypes = { 1 = "Oxygen" }'),
                             base=tmp_path)
    with pytest.raises(ConfigError, match=r"system.types = \{'1': 'Oxygen'\}"):
        bad.build_atoms()


def test_lammps_data_type_without_mass_or_table(tmp_path, box):
    ase.io.write(tmp_path / "w.data", box, format="lammps-data", atom_style="full",
                 masses=True, specorder=["O", "H"])
    text = (tmp_path / "w.data").read_text().replace("15.998999995884349", "77.7")
    (tmp_path / "odd.data").write_text(text)
    cfg = Config.from_string(RUN.format(system='structure = "odd.data"\ntopology = "odd.data"'),
                             base=tmp_path)
    with pytest.raises(ConfigError, match=r"atom type '1' \(mass 77.7 amu matches no element"):
        cfg.build_atoms()


def test_water_from_pdb_without_topology_or_charges(tmp_path, box):
    ase.io.write(tmp_path / "w.pdb", box)
    atoms = ase.io.read(tmp_path / "w.pdb")
    assert "bonds" not in atoms.info and not atoms.get_initial_charges().any()
    got, ref = _energies(atoms), _energies(box)
    for name in ref:  # the PDB keeps 3 decimals of the positions
        assert got[name] == pytest.approx(ref[name], rel=2e-2, abs=2e-3)
    assert got["nonbonded"] < -10  # the model's charges, not silent zeros
    sim, _, _ = Config.from_string(RUN.format(system='structure = "w.pdb"'),
                                   base=tmp_path).run(quiet=True)
    assert sim.names == ["bonds", "angles", "nonbonded"]
    hoh = atoms[[1, 0, 2] + list(range(3, len(atoms)))]
    with pytest.raises(InputError, match=r"atom 0 is H, expected O: a water system without a "
                                         r"topology must list its atoms as O H H"):
        water_subsystems(hoh, dt=0.5 * units.fs)


def test_water_scalar_step_is_velocity_verlet(box):
    subs = water_subsystems(box, dt=0.5 * units.fs, cutoff=4.0)
    assert [s.dt for s in subs] == [0.5 * units.fs] * 3
    with pytest.raises(InputError, match=r"dt must be one step or a dict of steps"):
        water_subsystems(box, dt="0.5")


def test_named_charges_missing_fail_loudly(tmp_path):
    from avimd.build import polymer_cluster

    atoms, _, _ = polymer_cluster(n_chains=1, n_beads=4)
    ase.io.write(tmp_path / "c.xyz", atoms)
    text = """
[system]
structure = "c.xyz"

[[subsystems]]
potential = "DSFCoulomb"
dt_fs = 1.0
parameters = { charges = "charges", cutoff = 5.0 }
"""
    with pytest.raises(ConfigError, match=r"parameters.charges = 'charges': expected charges "
                                          r"carried by the atoms, but the system has none"):
        Config.from_string(text, base=tmp_path).run(quiet=True)


LJ_RUN = """
[system]
{system}

[[subsystems]]
potential = "LennardJones"
dt_fs = 5.0
parameters = {{ epsilon = 0.0104, sigma = 3.4, cutoff = 6.5 }}
"""


def test_lammps_data_file_as_a_structure_alone(tmp_path):
    """`structure = "ar.data"` (no topology) was refused as a file ase.io cannot read, with
    an empty reason "()"; `format = "lammps-data"` read it, but made type 1 hydrogen where the
    file has no Masses (ase.io's Z = type), and ignored [system] types, silently."""
    from ase.build import bulk

    argon = bulk("Ar", "fcc", a=5.26, cubic=True).repeat(3)
    argon.rattle(0.02, seed=0)
    ase.io.write(tmp_path / "bare.data", argon, format="lammps-data", atom_style="atomic")
    ase.io.write(tmp_path / "massed.data", argon, format="lammps-data", atom_style="atomic",
                 masses=True)
    (tmp_path / "bare.lmpdat").write_text((tmp_path / "bare.data").read_text())

    def built(system):
        return Config.from_string(LJ_RUN.format(system=system), base=tmp_path).build_atoms()[0]

    for system in ('structure = "massed.data"',  # elements from the file's Masses
                   'structure = "bare.data"\ntypes = { 1 = "Ar" }',
                   'structure = "bare.lmpdat"\nformat = "lammps-data"\ntypes = { 1 = "Ar" }'):
        atoms = built(system)
        assert set(atoms.get_chemical_symbols()) == {"Ar"}, system
        assert np.allclose(atoms.get_masses(), argon.get_masses(), rtol=1e-9), system
        assert np.allclose(atoms.positions, argon.positions, atol=1e-9), system
        assert np.allclose(atoms.cell.array, argon.cell.array, atol=1e-9), system
    # a type with neither a mass in the file nor a types entry is refused by name
    for system in ('structure = "bare.data"',
                   'structure = "bare.lmpdat"\nformat = "lammps-data"'):
        with pytest.raises(ConfigError, match=r"an element for atom type '1' \(the file gives "
                                              r"it no mass: give \[system\] types"):
            built(system)
    # a types table where the structure has elements of its own is refused, not ignored
    ase.io.write(tmp_path / "ar.xyz", argon)
    with pytest.raises(ConfigError, match=r"system.types = \{'1': 'Ar'\}: expected no types "
                                          r"table: it maps the numeric atom types"):
        built('structure = "ar.xyz"\ntypes = { 1 = "Ar" }')
    # a file ase.io cannot place: the reason is named even where ase's message is empty
    (tmp_path / "ar.weird").write_text("nothing here\n")
    with pytest.raises(ConfigError, match=r"ase.io.read can read \(\w+.*name its format with "
                                          r"\[system\] format"):
        built('structure = "ar.weird"')
