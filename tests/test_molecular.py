"""Topology sources, exclusions and the flexible-water builder."""

import MDAnalysis as mda
import numpy as np
import pytest
from ase import units
from ase.io import write

from avimd import InputError, Simulation
from avimd.build import WATER_MODELS, water_box, water_subsystems
from avimd.topology import Topology


@pytest.fixture(scope="module")
def water():
    return water_box(27, seed=3)


def test_water_box_geometry_density_and_charges(water):
    p = WATER_MODELS["spc/fw"]
    assert len(water) == 81 and water.pbc.all()
    rho = water.get_masses().sum() / water.get_volume() / 0.602214076
    assert np.isclose(rho, 1.0, rtol=1e-6)
    assert abs(water.get_initial_charges().sum()) < 1e-12
    x = water.positions
    b = water.info["bonds"]
    assert np.allclose(np.linalg.norm(x[b[:, 0]] - x[b[:, 1]], axis=1), p["r0"])
    a = water.info["angles"]
    u, w = x[a[:, 0]] - x[a[:, 1]], x[a[:, 2]] - x[a[:, 1]]
    cos = (u * w).sum(1) / np.linalg.norm(u, axis=1) / np.linalg.norm(w, axis=1)
    assert np.allclose(np.arccos(cos), p["theta0"])
    # no two atoms of different molecules closer than the minimum distance
    d = x[:, None] - x[None]
    d -= water.cell.lengths() * np.round(d / water.cell.lengths())
    r = np.linalg.norm(d, axis=-1)
    other = water.get_tags()[:, None] != water.get_tags()[None]
    assert r[other].min() > 1.7
    # orientations are random: the HOH bisectors point in many directions
    bis = (x[a[:, 0]] + x[a[:, 2]]) / 2 - x[a[:, 1]]
    assert np.linalg.norm(bis.mean(axis=0)) < 0.5 * np.linalg.norm(bis, axis=1).mean()


def test_water_box_is_reproducible_and_validates():
    assert np.array_equal(water_box(8, seed=1).positions, water_box(8, seed=1).positions)
    assert not np.array_equal(water_box(8, seed=1).positions, water_box(8, seed=2).positions)
    with pytest.raises(InputError, match="water model 'tip9p' is not known"):
        water_box(8, model="tip9p")
    with pytest.raises(InputError, match="density must be > 0"):
        water_box(8, density=0)


def test_topology_from_bonds_derives_angles_dihedrals_and_exclusions():
    # butane-like chain 0-1-2-3 with a branch 1-4
    top = Topology.from_bonds([(0, 1), (1, 2), (2, 3), (1, 4)], n_atoms=5)
    assert {tuple(a) for a in top.angles} == {(0, 1, 2), (0, 1, 4), (2, 1, 4), (1, 2, 3)}
    assert {tuple(d) for d in top.dihedrals} == {(0, 1, 2, 3), (4, 1, 2, 3)}
    assert {tuple(p) for p in top.exclusions()} == {(0, 1), (1, 2), (2, 3), (1, 4), (0, 2),
                                                    (0, 4), (2, 4), (1, 3)}
    assert {tuple(p) for p in top.pairs14()} == {(0, 3), (3, 4)}
    with pytest.raises(InputError, match="out of range for 5 atoms"):
        Topology.from_bonds([(0, 5)], n_atoms=5)


def test_topology_from_mdanalysis_conect_and_guessed_bonds(water, tmp_path):
    pdb = tmp_path / "w.pdb"
    write(pdb, water)
    u = mda.Universe(str(pdb))
    u.add_TopologyAttr("bonds", [tuple(b) for b in water.info["bonds"]])
    u.atoms.write(str(tmp_path / "conect.pdb"), bonds="conect")
    expected = {tuple(sorted(b)) for b in water.info["bonds"].tolist()}
    top = Topology.from_universe(mda.Universe(str(tmp_path / "conect.pdb")))
    assert {tuple(sorted(b)) for b in top.bonds.tolist()} == expected
    assert {tuple(a) for a in top.angles.tolist()} == {tuple(a) for a in
                                                       water.info["angles"].tolist()}
    guessed = Topology.from_universe(mda.Universe(str(pdb)), guess_bonds=True)
    assert {tuple(sorted(b)) for b in guessed.bonds.tolist()} == expected
    with pytest.raises(InputError, match="has no bonds"):
        Topology.from_universe(mda.Universe(str(pdb)))


def test_flexible_water_on_three_steps_conserves_momentum(water):
    atoms = water.copy()
    rng = np.random.default_rng(0)
    atoms.set_momenta(rng.normal(size=(len(atoms), 3))
                      * np.sqrt(units.kB * 300 * atoms.get_masses()[:, None]))
    subs = water_subsystems(atoms, cutoff=4.5, dt={"bonds": 0.25 * units.fs,
                                                   "angles": 0.25 * np.sqrt(2) * units.fs,
                                                   "nonbonded": 0.25 * np.pi * units.fs})
    sim = Simulation(atoms, subs)
    p0 = sim.linear_momentum()
    sim.run(200 * units.fs)
    scale = np.abs(atoms.get_momenta()).sum()
    assert np.abs(sim.linear_momentum() - p0).max() < 1e-13 * scale
    e = sim.potential_energy(per_subsystem=True)
    assert e["nonbonded"] < 0 < e["bonds"]  # cohesive liquid, stretched bonds
    # intramolecular pairs are excluded: the non-bonded list has no O-H pair of one molecule
    nb = subs[2].potential
    assert len(nb.exclusions) == 3 * 27


def test_water_subsystems_need_all_three_steps(water):
    with pytest.raises(InputError, match=r"missing \['angles'\]"):
        water_subsystems(water, dt={"bonds": 1.0, "nonbonded": 1.0})


def test_a_thinner_near_skin_rebuilds_more_and_changes_no_force(water):
    atoms = water.copy()
    rng = np.random.default_rng(2)
    atoms.set_momenta(rng.normal(size=(len(atoms), 3))
                      * np.sqrt(units.kB * 300 * atoms.get_masses()[:, None]))
    dt = {"bonds": 0.25 * units.fs, "angles": 0.25 * units.fs, "near": 0.5 * units.fs,
          "far": 1.0 * units.fs}
    runs = {}
    for near_skin in (None, 0.2):
        subs = water_subsystems(atoms, dt, cutoff=4.5, split=(2.5, 3.5), near_skin=near_skin)
        skins = {s.name: s.potential.skin for s in subs if s.name in ("near", "far")}
        assert skins == {"near": 1.0 if near_skin is None else 0.2, "far": 1.0}
        sim = Simulation(atoms, subs)
        sim.run(100 * units.fs)
        runs[near_skin] = sim
    thick, thin = runs[None], runs[0.2]
    assert thin.neighbor_list_builds()["near"] > thick.neighbor_list_builds()["near"] >= 1
    assert thin.neighbor_list_builds()["far"] == thick.neighbor_list_builds()["far"]
    # the list holds every pair inside the cutoff either way: the same forces to round-off
    assert np.allclose(thin.get_positions(), thick.get_positions(), rtol=0, atol=1e-10)
    with pytest.raises(InputError, match="near_skin needs a split"):
        water_subsystems(atoms, {"bonds": 1.0, "angles": 1.0, "nonbonded": 1.0}, near_skin=0.5)
