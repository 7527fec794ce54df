"""Topology sources, exclusions and the flexible-water builder."""

import MDAnalysis as mda
import numpy as np
import pytest
from ase import Atoms, units
from ase.io import write

from avimd import InputError, Simulation
from avimd.build import WATER_MODELS, repeated, water_box, water_subsystems
from avimd.system import maxwell_boltzmann
from avimd.topology import Topology, record_in_info
from potentials import COULOMB
from reference import nonbonded_energy, numerical_forces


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


def test_a_repeated_water_box_is_its_copies_with_their_bonds(water):
    # every copy of a periodic box sees the same surroundings as the box itself (the cutoff
    # below half the small box): twice the energy of each part, the forces tiled
    big = repeated(water, (2, 1, 1))
    n = len(water)
    assert len(big) == 2 * n and np.allclose(big.cell.lengths(), water.cell.lengths() * [2, 1, 1])
    assert np.array_equal(big.positions[n:], water.positions + water.cell[0])
    for key in ("bonds", "angles"):
        assert np.array_equal(big.info[key], np.concatenate([water.info[key],
                                                             water.info[key] + n]))
    assert np.array_equal(big.get_tags(), np.concatenate([water.get_tags(),
                                                          water.get_tags() + 27]))
    dt = {"bonds": 0.25 * units.fs, "angles": 0.5 * units.fs, "nonbonded": 1.0 * units.fs}
    small_sim = Simulation(water.copy(), water_subsystems(water, dt, cutoff=4.5))
    big_sim = Simulation(big, water_subsystems(big, dt, cutoff=4.5))
    e_small = small_sim.potential_energy(per_subsystem=True)
    e_big = big_sim.potential_energy(per_subsystem=True)
    for name in dt:
        assert np.isclose(e_big[name], 2 * e_small[name], rtol=1e-12, atol=1e-12), name
    f = small_sim.get_forces()
    assert np.allclose(big_sim.get_forces(), np.concatenate([f, f]), rtol=0, atol=1e-11)
    assert len(big_sim.subsystems[2].potential.exclusions) == 2 * 3 * 27
    # and so is split_by="molecule", which groups atoms by those tags
    split = {"bonds": dt["bonds"], "angles": dt["angles"], "near": dt["nonbonded"],
             "far": dt["nonbonded"]}
    e_split = Simulation(big.copy(), water_subsystems(big, split, cutoff=4.5, split=(3.0, 4.0),
                                                      split_by="molecule")).potential_energy()
    e_split_small = Simulation(water.copy(), water_subsystems(
        water, split, cutoff=4.5, split=(3.0, 4.0), split_by="molecule")).potential_energy()
    assert np.isclose(e_split, 2 * e_split_small, rtol=1e-12)
    # a molecule-free system: positions and per-atom arrays as ASE's repeat, no topology added
    from ase.build import bulk

    argon = bulk("Ar", "fcc", a=5.26, cubic=True)
    assert np.array_equal(repeated(argon, 2).positions, argon.repeat(2).positions)
    assert "bonds" not in repeated(argon, 2).info
    for bad in (0, (2, 2), (1, 1.5, 1), True, "2"):
        with pytest.raises(InputError, match=r"repeated: rep = .*: expected a whole number >= 1"):
            repeated(water, bad)
    with pytest.raises(InputError, match=r"repeated: rep = \(1, 2, 1\): expected copies only "
                                         r"along the cell's vectors \(the system has no cell "
                                         r"vector 1"):
        repeated(Atoms("OHH", cell=[5.0, 0.0, 5.0]), (1, 2, 1))


def test_a_topology_copied_unchanged_by_ase_is_refused_by_name(water):
    # ASE's repeat, + and slicing keep atoms.info as it is: the bonds of the first copy only
    for stale, n in ((water.repeat((2, 1, 1)), 162), (water + water, 162), (water[:30], 30)):
        with pytest.raises(InputError, match=rf"water_subsystems: the atoms' topology "
                                             rf"\(info\['bonds'\]/info\['angles'\]\) was made for "
                                             rf"81 atoms, but there are {n}: .*"
                                             r"avimd.build.repeated\(atoms, \(nx, ny, nz\)\)"
                                             r".*; for a slice or a sum, store the rows that "
                                             r"describe it with avimd.topology.record_in_info"):
            water_subsystems(stale, 1.0, cutoff=3.0)
        with pytest.raises(InputError, match="topology: the atoms' topology"):
            Topology.from_atoms(stale)
    # the slice's remedy: the rows of its own molecules (the first ten waters)
    part = water[:30]
    keep = lambda rows: rows[(rows < 30).all(axis=1)]  # noqa: E731
    record_in_info(part, bonds=keep(water.info["bonds"]), angles=keep(water.info["angles"]))
    assert len(Topology.from_atoms(part).bonds) == 20
    assert [s.name for s in water_subsystems(part, 1.0, cutoff=3.0)][:2] == ["bonds", "angles"]
    # explicit bonds for all of them are taken (the stale rows are not read)
    big = water.repeat((2, 1, 1))
    bonds = np.concatenate([water.info["bonds"], water.info["bonds"] + 81])
    angles = np.concatenate([water.info["angles"], water.info["angles"] + 81])
    assert len(Topology.from_atoms(big, bonds=bonds, angles=angles, dihedrals=[]).bonds) == 108
    with pytest.raises(InputError, match="was made for 81 atoms"):
        Topology.from_atoms(big, bonds=bonds)  # its angles would come from the stale info


def test_flexible_water_on_three_steps_conserves_momentum(water):
    atoms = water.copy()
    rng = np.random.default_rng(0)
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), 300, rng))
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
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), 300, rng))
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


SPLITS = {"two": (2.5, 3.5), "three": (2.6, 3.2, 3.4, 4.0)}


@pytest.mark.parametrize("box_size", ["small", "large"])
@pytest.mark.parametrize("radii", SPLITS.values(), ids=SPLITS.keys())
def test_split_by_molecule_matches_the_reference_and_sums_to_the_unsplit_terms(water, radii,
                                                                               box_size):
    # switched on O-O distances: each part against the formula written out, its forces against
    # finite differences, and the parts' sum against the unsplit non-bonded terms. Molecules
    # shifted off their grid, so that O-O distances fill every part's range. In the small box
    # an atom pair's separation is not its centres' plus the offsets (the cutoff plus two O-H
    # lengths exceeds half the box), so both take their own minimum image; in the large one
    # the kernels derive one from the other
    if box_size == "large":
        water = water_box(64, seed=3)
    cutoff = 4.5 if box_size == "small" else 4.0
    shift = np.random.default_rng(5).uniform(-0.5, 0.5, (len(water) // 3, 3))
    x = water.get_positions() + np.repeat(shift, 3, axis=0)
    box = np.diag(water.cell).copy()
    o_h = np.linalg.norm(x[1::3] - x[::3], axis=1).max()
    assert (cutoff + 2 * o_h < 0.5 * box.min()) == (box_size == "large")
    names = ("near", "far") if len(radii) == 2 else ("near", "mid", "far")
    dt = dict.fromkeys(("bonds", "angles") + names, 1.0)
    parts = water_subsystems(water, dt, cutoff=cutoff, split=radii, split_by="molecule")[2:]
    full = water_subsystems(water, dict.fromkeys(("bonds", "angles", "nonbonded"), 1.0),
                            cutoff=cutoff)[2].potential
    e_full, f_full = full.evaluate(x, box)
    oxygen = 3 * (np.arange(len(water)) // 3)
    assert (parts[0].potential.groups == oxygen).all()
    pot0 = parts[0].potential
    e_sum, f_sum = 0.0, np.zeros_like(x)
    for sub in parts:
        pot = sub.potential
        e, f = pot.evaluate(x, box)
        ref = nonbonded_energy(x, pot0.charges, pot0.epsilon, pot0.sigma, cutoff, pot0.alpha,
                               COULOMB, box, pot0.user_exclusions, split=radii, part=sub.name,
                               groups=oxygen)
        assert np.isclose(e, ref, rtol=1e-11, atol=1e-12), sub.name
        assert np.abs(f).max() > 1e-2 and np.abs(f.sum(axis=0)).max() < 1e-12
        some = [0, 1, 2, 40, 41, 79]  # the O and both H of one molecule, and three more

        def energy_of(y, pot=pot, some=some):
            moved = x.copy()
            moved[some] = y
            return pot.evaluate(moved, box)[0]

        fd = numerical_forces(energy_of, x[some], h=1e-5)
        assert np.allclose(f[some], fd, rtol=1e-6, atol=1e-7 * np.abs(f).max()), sub.name
        e_sum += e
        f_sum += f
    assert np.isclose(e_sum, e_full, rtol=1e-13)
    assert np.allclose(f_sum, f_full, rtol=0, atol=1e-12 * np.abs(f_full).max())
    # the switch is not the atoms' own: by atom distances the near part differs
    by_atom = water_subsystems(water, dt, cutoff=cutoff, split=radii)[2].potential
    assert abs(by_atom.evaluate(x, box)[0] - parts[0].potential.evaluate(x, box)[0]) > 1e-2


def test_split_by_molecule_runs_the_unsplit_trajectory_on_one_step(water):
    atoms = water.copy()
    rng = np.random.default_rng(4)
    atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), 300, rng))
    h = 0.25 * units.fs
    names = ("near", "mid", "far")
    split = water_subsystems(atoms, dict.fromkeys(("bonds", "angles") + names, h), cutoff=4.5,
                             split=SPLITS["three"], split_by="molecule", near_skin=0.3)
    whole = water_subsystems(atoms, dict.fromkeys(("bonds", "angles", "nonbonded"), h),
                             cutoff=4.5)
    sims = [Simulation(atoms, subs) for subs in (split, whole)]
    for sim in sims:
        sim.run(60 * units.fs)
    assert np.allclose(sims[0].get_positions(), sims[1].get_positions(), rtol=0, atol=1e-10)
    builds = sims[0].neighbor_list_builds()
    assert builds["near"] >= 2 and builds["mid"] >= 2  # the centres' lists were rebuilt
    # on three unrelated steps momentum still holds to round-off
    steps = {"bonds": h, "angles": 0.2 * units.fs, "near": 0.3 * units.fs,
             "mid": 0.3 * np.pi * units.fs, "far": 2.0 * units.fs}
    sim = Simulation(atoms, water_subsystems(atoms, steps, cutoff=4.5, split=SPLITS["three"],
                                             split_by="molecule"))
    p0 = sim.linear_momentum()
    sim.run(100 * units.fs)
    assert np.abs(sim.linear_momentum() - p0).max() < 1e-13 * np.abs(atoms.get_momenta()).sum()


def test_the_lists_of_a_split_by_molecule_grow_on_overflow(water):
    from potentials import neighbors

    x = water.get_positions()
    box = np.diag(water.cell).copy()
    dt = dict.fromkeys(("bonds", "angles", "near", "far"), 1.0)
    near, far = (s.potential for s in water_subsystems(water, dt, cutoff=4.5, split=(2.5, 3.5),
                                                       split_by="molecule")[2:])
    # the near part's list is over the 27 centres, the far part's over the 81 atoms
    for pot, n_listed in ((near, 27), (far, 81)):
        e, f = pot.evaluate(x, box)
        idx, params, iw, fw = pot.kernel_arrays(np.arange(len(x)), x, box)
        small = neighbors.fresh(n_listed, 4, neighbors.exclusions_of(iw, n_listed))
        forces = np.zeros_like(x)
        pot.kernel(x, box, idx, params, small, fw, forces)
        assert small[0] != 0  # overflow reported
        grown, fw = pot.grow(small, fw)
        forces[:] = 0.0
        assert np.isclose(pot.kernel(x, box, idx, params, grown, fw, forces), e, rtol=1e-13)
        assert np.allclose(forces, f, rtol=0, atol=1e-13)


def test_group_splits_are_checked(water):
    from potentials import NonBonded

    q = water.get_initial_charges()
    n = len(q)
    o = 3 * (np.arange(n) // 3)
    intra = Topology.from_atoms(water).exclusions()
    kw = dict(cutoff=4.5, exclusions=intra)
    for args, msg in (
            (dict(groups=o), "groups shape the near/far switch"),
            (dict(split=(2.5, 3.5), part="near", groups=o[:-1]), "one integer per atom"),
            (dict(split=(2.5, 3.5), part="near", groups=np.where(np.arange(n) == 0, 1, o)),
             "a centre must be its own group's centre"),
            (dict(split=(2.5, 3.5), part="near", groups=o, exclusions=intra[3:]),
             r"atoms \d+ and \d+ share the group of centre 0 but interact"),
            (dict(split=(2.5, 3.5), part="near", groups=o,
                  exclusions=np.concatenate([intra, [[0, 3]]])), r"pair \(0, 3\) joins two"),
            (dict(split=(2.5, 3.5), part="mid"), "part='mid' needs two switches"),
            (dict(split=(2.5, 3.5, 3.0, 4.0), part="mid"), r"r_out \(<= r_in2 < r_out2\)"),
            (dict(split=(2.5, 3.5, 4.0), part="far"), "split must be")):
        with pytest.raises(InputError, match=msg):
            NonBonded(q, 0.0, 0.0, **{**kw, **args})
    with pytest.raises(InputError, match="split_by must be 'atom' or 'molecule'"):
        water_subsystems(water, dict.fromkeys(("bonds", "angles", "near", "far"), 1.0),
                         split=(2.5, 3.5), split_by="oxygen")


def test_the_far_centres_list_reaches_farther_when_an_atom_strays(water):
    # the far part's list of centres reaches rc + 2 (reach + margin); a hydrogen pulled out
    # of its molecule past that margin forces a rebuild that reaches farther, and no pair is
    # lost: the same energy as a fresh evaluation
    from potentials.nonbonded import REACH_MARGIN

    x = water.get_positions()
    box = np.diag(water.cell).copy()
    dt = dict.fromkeys(("bonds", "angles", "near", "far"), 1.0)
    far = water_subsystems(water, dt, cutoff=4.5, split=(2.5, 3.5),
                           split_by="molecule")[3].potential
    idx, params, iw, fw = far.kernel_arrays(np.arange(len(x)), x, box)
    forces = np.zeros_like(x)
    far.kernel(x, box, idx, params, iw, fw, forces)
    reach, builds = fw[-1], iw[2]
    stretched = x.copy()
    bond = stretched[1] - stretched[0]
    stretched[1] = stretched[0] + bond * (reach + 2 * REACH_MARGIN) / np.linalg.norm(bond)
    forces[:] = 0.0
    e = far.kernel(stretched, box, idx, params, iw, fw, forces)
    assert iw[2] == builds + 1 and fw[-1] > reach + REACH_MARGIN
    e_fresh, f_fresh = far.evaluate(stretched, box)
    assert np.isclose(e, e_fresh, rtol=1e-13) and np.allclose(forces, f_fresh, atol=1e-13)


@pytest.mark.parametrize("cutoff, radii, gap", [(4.5, SPLITS["three"], None),
                                                 (2.5, (1.6, 2.0, 2.1, 2.4), 2.2)],
                         ids=["own images", "derived separations"])
def test_groups_of_different_sizes_split_exactly(water, cutoff, radii, gap):
    # ions are groups of one atom beside the three-atom waters; one ion comes first, so the
    # groups are neither equal in size nor in atom order. With the short cutoff the box allows
    # the separations derived from the centres' (rc + 2 reach < L/2), and each ion sits about
    # `gap` from its nearest atom, inside the cutoff; else as far from every atom as it can.
    from potentials import NonBonded

    rng = np.random.default_rng(7)
    box = np.diag(water.cell).copy()
    assert (cutoff + 2 * 1.02 < 0.5 * box.min()) == (gap is not None)
    spots = rng.uniform(0.0, box, size=(400, 3))
    d = spots[:, None] - water.positions[None]
    d -= box * np.round(d / box)
    nearest = np.linalg.norm(d, axis=-1).min(axis=1)
    ions = spots[np.argsort(-nearest if gap is None else np.abs(nearest - gap))[:2]]
    x = np.concatenate([ions[:1], water.get_positions(), ions[1:]])
    n = len(x)
    q = np.concatenate([[1.0], water.get_initial_charges(), [-1.0]])
    eps = np.concatenate([[0.01], np.where(q[1:-1] < 0, 0.0067, 0.0), [0.005]])
    sig = np.concatenate([[2.5], np.where(q[1:-1] < 0, 3.166, 0.0), [4.0]])
    groups = np.concatenate([[0], 1 + 3 * (np.arange(n - 2) // 3), [n - 1]])
    intra = Topology.from_atoms(water).exclusions() + 1
    kw = dict(cutoff=cutoff, exclusions=intra, groups=groups, split=radii)
    full = NonBonded(q, eps, sig, cutoff=cutoff, exclusions=intra)
    e_full, f_full = full.evaluate(x, box)
    assert np.abs(f_full[[0, n - 1]]).max() > 1e-2  # the ions are inside the cutoff of some atom
    e_sum, f_sum = 0.0, np.zeros_like(x)
    for part in ("near", "mid", "far"):
        pot = NonBonded(q, eps, sig, part=part, **kw)
        e, f = pot.evaluate(x, box)
        ref = nonbonded_energy(x, q, eps, sig, cutoff, pot.alpha, COULOMB, box, intra,
                               split=radii, part=part, groups=groups)
        assert np.isclose(e, ref, rtol=1e-11, atol=1e-12), part
        some = [0, n - 1, 1, 2, 3]  # both ions and one water

        def energy_of(y, pot=pot, some=some):
            moved = x.copy()
            moved[some] = y
            return pot.evaluate(moved, box)[0]

        fd = numerical_forces(energy_of, x[some], h=1e-5)
        assert np.allclose(f[some], fd, rtol=1e-6, atol=1e-7 * np.abs(f).max()), part
        e_sum += e
        f_sum += f
    assert np.isclose(e_sum, e_full, rtol=1e-13)
    assert np.allclose(f_sum, f_full, rtol=0, atol=1e-12 * np.abs(f_full).max())


@pytest.mark.parametrize("n", [16, 10, 100, 250])
def test_water_box_of_any_size_at_the_default_density(n):
    # the landed builder failed for any n that is not a cube (16: 27 sites too close)
    from avimd.build import water_box

    atoms = water_box(n)
    assert len(atoms) == 3 * n
    density = atoms.get_masses().sum() / atoms.get_volume() / 0.602214076
    assert density == pytest.approx(1.0, rel=1e-6)
    d = atoms.get_all_distances(mic=True)
    other = atoms.get_tags()[:, None] != atoms.get_tags()[None, :]
    assert d[other].min() > 1.7  # min_distance between molecules


@pytest.mark.parametrize("model", ["spc/e", "tip3p"])
def test_rigid_water_models_run_under_settle(model):
    from avimd import BondConstraints, Simulation
    from avimd import clusters
    from avimd.build import WATER_MODELS, water_constraints

    p = WATER_MODELS[model]
    atoms = water_box(64, model=model, seed=2)
    x = atoms.positions
    r = np.linalg.norm(x[1::3] - x[0::3], axis=1)
    cos = np.einsum("ad,ad->a", x[1::3] - x[0::3], x[2::3] - x[0::3]) / r ** 2
    assert np.allclose(r, p["r0"], rtol=1e-12) and np.allclose(np.arccos(cos), p["theta0"])
    subs, cons = water_subsystems(atoms, 2 * units.fs, cutoff=5.0)
    assert [s.name for s in subs] == ["nonbonded"]
    assert isinstance(cons[0], BondConstraints)
    sim = Simulation(atoms, subs, constraints=cons)
    assert (sim._clusters.kind == clusters.SETTLE).all() and sim.degrees_of_freedom == 6 * 64
    p0 = sim.linear_momentum()
    sim.run(100 * units.fs)
    y = sim.get_positions()
    b = np.linalg.norm(y[1::3] - y[0::3], axis=1)
    hh = np.linalg.norm(y[1::3] - y[2::3], axis=1)
    assert np.abs(b / p["r0"] - 1).max() < 1e-12
    assert np.abs(hh / (2 * p["r0"] * np.sin(p["theta0"] / 2)) - 1).max() < 1e-12
    assert np.abs(sim.linear_momentum() - p0).max() < 1e-12 * np.abs(
        sim.masses[:, None] * sim.get_velocities()).sum()
    assert sim.temperature() > 10  # it moved
    with pytest.raises(InputError, match="no bond or angle terms"):
        water_subsystems(atoms, {"bonds": units.fs, "angles": units.fs, "nonbonded": units.fs})
    with pytest.raises(InputError, match="flexible model"):
        water_constraints(water_box(8))


@pytest.mark.parametrize("model, xml", [("spc/e", "spce.xml"), ("tip3p", "tip3p.xml")])
def test_rigid_water_parameters_are_openmm_s(model, xml):
    openmm_app = pytest.importorskip("openmm.app", reason="openmm is not installed")
    import os
    import xml.etree.ElementTree as ET

    from avimd.build import WATER_MODELS

    p = WATER_MODELS[model]
    root = ET.parse(os.path.join(os.path.dirname(openmm_app.__file__), "data", xml)).getroot()
    bond = root.find("HarmonicBondForce/Bond").attrib
    angle = root.find("HarmonicAngleForce/Angle").attrib
    o, h = root.findall("NonbondedForce/Atom")
    assert float(bond["length"]) * 10 == pytest.approx(p["r0"], rel=1e-12)
    assert float(angle["angle"]) == pytest.approx(p["theta0"], rel=1e-12)
    assert float(o.attrib["charge"]) == p["q_o"] and float(h.attrib["charge"]) == p["q_h"]
    assert float(o.attrib["sigma"]) * 10 == pytest.approx(p["sigma_o"], rel=1e-12)
    assert float(o.attrib["epsilon"]) * units.kJ / units.mol == pytest.approx(p["epsilon_o"],
                                                                              rel=1e-12)
    assert float(h.attrib["epsilon"]) == 0.0
