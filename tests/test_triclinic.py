"""Triclinic boxes (OpenMM's reduced form): a triclinic system is the same periodic system as an
orthorhombic supercell of its lattice, so energies, forces, virials, trajectories and pressures
must equal the supercell's (which runs the orthorhombic code); the neighbour list against brute
force over lattice images; H5MD and .traj keep the cell; what cannot be done is refused."""

import numpy as np
import pytest
from ase import Atoms, units
from ase.io import read

from avimd import InputError, Simulation, Subsystem
from avimd.build import water_box, water_molecules, water_subsystems
from avimd.system import box_lengths, box_matrix, minimum_images
from potentials import CustomPotential, KERNEL_SIGNATURE, LennardJones, neighbors

L = 14.0


def lj_system(tilt=0.5, seed=0):
    """Argon-like atoms on a jittered grid of the cell a = (L, 0, 0), b = (tilt L, L, 0),
    c = (0, 0, L), and the orthorhombic supercell (L, 2 L, L) holding it twice (tilt = 1/2)."""
    rng = np.random.default_rng(seed)
    cell = np.array([[L, 0, 0], [tilt * L, L, 0], [0, 0, L]])
    g = (np.arange(4) + 0.5) / 4
    frac = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = frac @ cell + rng.normal(0, 0.2, frac.shape)
    v = rng.normal(0, 0.003, x.shape)
    tri = Atoms(f"Ar{len(x)}", positions=x, cell=cell, pbc=True, velocities=v)
    sup = Atoms(f"Ar{2 * len(x)}", positions=np.concatenate([x, x + cell[1]]),
                cell=np.diag([L, 2 * L, L]), pbc=True, velocities=np.concatenate([v, v]))
    return tri, sup


def test_lj_in_a_triclinic_box_is_its_orthorhombic_supercell():
    tri, sup = lj_system()
    n = len(tri)
    bt, bs = box_lengths(tri.cell.array, True), box_lengths(sup.cell.array, True)
    assert bt.tolist() == [L, L, L, 0.5 * L, 0.0, 0.0] and len(bs) == 3
    lj = LennardJones(0.0104, 3.4, cutoff=6.5, skin=0.5)
    e1, f1, w1 = lj.evaluate_virial(tri.positions, bt)
    e2, f2, w2 = lj.evaluate_virial(sup.positions, bs)
    assert np.isclose(e1, e2 / 2, rtol=1e-13)
    assert np.abs(f1 - f2[:n]).max() < 1e-13 * np.abs(f1).max()
    assert np.abs(w1 - w2 / 2).max() < 1e-13 * np.abs(w1).max()
    runs = []
    for atoms in (tri, sup):
        sim = Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, cutoff=6.5, skin=0.5),
                                           5 * units.fs, name="lj")])
        sim.run(1000 * units.fs)
        runs.append(sim)
    a, b = runs
    assert a.neighbor_list_builds()["lj"] > 5
    assert np.abs(minimum_images(a.get_positions() - b.get_positions()[:n], bs)).max() < 1e-10
    assert np.isclose(a.pressure(), b.pressure(), rtol=1e-10)
    assert np.isclose(a.total_energy(), b.total_energy() / 2, rtol=1e-12)


def test_a_cell_not_in_reduced_form_is_reduced_without_changing_the_lattice():
    """b = (0.9 L, L, 0) and b - a = (-0.1 L, L, 0) span one lattice: one box, one energy."""
    tri, _ = lj_system(tilt=-0.1)
    skewed = tri.copy()
    skewed.set_cell([[L, 0, 0], [0.9 * L, L, 0], [0, 0, L]], scale_atoms=False)
    box = box_lengths(skewed.cell.array, True)
    assert np.allclose(box, [L, L, L, -0.1 * L, 0, 0], rtol=0, atol=1e-12)
    lj = LennardJones(0.0104, 3.4, cutoff=6.5)
    assert np.isclose(lj.evaluate(skewed.positions, box)[0],
                      lj.evaluate(tri.positions, box_lengths(tri.cell.array, True))[0],
                      rtol=1e-13)


@pytest.mark.parametrize("box", [
    [15.0, 16.0, 17.0, 5.0, -6.0, 4.0],  # several cells on every axis
    [6.5, 16.0, 17.0, 3.0, -3.0, 7.5],  # a single cell across a
    [15.0, 16.0, 6.2, -7.0, 2.0, -3.0],  # a single cell across c
    [15.0, 13.0, 0.0, 7.5, 0.0, 0.0],  # a hexagonal slab, z open
    [15.0, 6.2, 0.0, -4.0, 0.0, 0.0],  # a slab of a single cell across b
])
def test_triclinic_neighbor_list_holds_exactly_the_pairs_within_range(box):
    """Against brute force over the 125 nearest lattice images of every pair (a slab's c is
    zero: its images are those along a and b alone)."""
    box = np.array(box)
    rng = np.random.default_rng(4)
    cell = box_matrix(box)
    x = rng.uniform(-0.2, 1.2, (150, 3)) @ cell  # some outside the cell
    if box[2] == 0.0:
        x[:, 2] = rng.uniform(-1.0, 11.0, len(x))  # the slab's thickness (4 cells), no period
    r_list = 3.0
    iwork, fwork = neighbors.allocate(x, box, r_list)
    assert neighbors.build_verlet_list(x, box, r_list, iwork, fwork, 0.3)
    pairs = {tuple(sorted(p)) for p in neighbors.neighbor_pairs(iwork, len(x)).tolist()}
    shifts = np.array([(a, b, c) for a in range(-2, 3) for b in range(-2, 3)
                       for c in range(-2, 3)]) @ cell
    d = x[:, None, None, :] - x[None, :, None, :] + shifts[None, None, :, :]
    nearest = np.linalg.norm(d, axis=3).min(axis=2)
    i, j = np.nonzero(np.triu(nearest < r_list, 1))
    assert pairs == set(zip(i.tolist(), j.tolist())) and len(pairs) > 50


def sheared_water(tilt_over_l=0.2, copies=5):
    """Rigid water in the cell a, b = (tilt, L, 0) (molecules moved rigidly to follow the
    shear of their centres), and the orthorhombic supercell (L, copies L, L) of that lattice,
    copies = 1 / (tilt / L)."""
    atoms = water_box(27, model="spc/e", seed=2)
    side = atoms.cell.array[0, 0]
    cell = np.array([[side, 0, 0], [tilt_over_l * side, side, 0], [0, 0, side]])
    mol = water_molecules(atoms)
    x = atoms.positions.copy()
    for m in np.unique(mol):
        idx = np.flatnonzero(mol == m)
        x[idx, 0] += tilt_over_l * x[idx[0], 1]
    atoms.positions = x
    atoms.set_cell(cell, scale_atoms=False)
    atoms.set_velocities(np.random.default_rng(3).normal(0, 0.004, x.shape))
    big = atoms.repeat((1, copies, 1))  # rows: the images along b, b = (tilt, L, 0)
    big.set_cell(np.diag([side, copies * side, side]), scale_atoms=False)
    big.set_tags(np.arange(len(big)) // 3)  # one molecule per O H H (repeat copies tags)
    del big.info["bonds"], big.info["angles"]
    return atoms, big


def test_rigid_water_in_a_triclinic_box_is_its_orthorhombic_supercell():
    """SETTLE, the DSF non-bonded split by molecules, the molecular pressure."""
    tri, sup = sheared_water()
    n = len(tri)
    runs = []
    for atoms in (tri, sup):
        subs, constraints = water_subsystems(atoms, {"near": 1.0 * units.fs,
                                                     "far": 2.0 * units.fs}, cutoff=4.0,
                                             split=(2.5, 3.5), split_by="molecule")
        sim = Simulation(atoms, subs, constraints=constraints)
        sim.run(20 * units.fs)
        runs.append(sim)
    a, b = runs
    box = box_lengths(sup.cell.array, True)
    assert np.abs(minimum_images(a.get_positions() - b.get_positions()[:n], box)).max() < 1e-10
    assert np.isclose(a.pressure(), b.pressure(), rtol=1e-9)
    x = a.get_positions()
    r = np.linalg.norm(minimum_images(x[1::3] - x[0::3], box_lengths(tri.cell.array, True)),
                       axis=1)
    assert np.abs(r - 1.0).max() < 1e-12


def written(stem, atoms, cutoff):
    """Run ``atoms`` under LJ argon for 20 fs, writing ``stem``.h5md and ``stem``.traj frames
    at 10 and 20 fs."""
    from avimd.io.h5md import H5MDWriter
    from avimd.io.traj import TrajWriter

    sim = Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, cutoff=cutoff), 5 * units.fs)])
    h5 = H5MDWriter(f"{stem}.h5md", sim)
    tj = TrajWriter(f"{stem}.traj", sim)
    sim.run(20 * units.fs, writers=[h5, tj], interval=10 * units.fs)
    h5.close()
    tj.close()


def test_triclinic_cell_survives_h5md_and_traj(tmp_path):
    import MDAnalysis as mda

    tri, _ = lj_system()
    written(tmp_path / "t", tri, cutoff=6.5)
    import h5py

    with h5py.File(tmp_path / "t.h5md") as f:
        edges = f["particles/trajectory/box/edges/value"][()]
    assert edges.shape == (2, 3, 3) and (edges == tri.cell.array).all()  # t = 10, 20 fs
    u = mda.Universe(str(tmp_path / "t.h5md"))  # MDAnalysis keeps boxes in float32
    for ts in u.trajectory:
        assert np.allclose(ts.triclinic_dimensions, tri.cell.array, rtol=0, atol=1e-5)
    assert np.allclose(read(tmp_path / "t.traj", index=-1).cell.array, tri.cell.array)


def test_what_a_triclinic_box_cannot_take_is_refused():
    tri, _ = lj_system()
    with pytest.raises(InputError, match="not lower triangular"):
        box_lengths(tri.cell.array.T, True)
    with pytest.raises(InputError, match="periodic axis 1: the cell vector.*does not lie"):
        box_lengths(tri.cell.array, [False, True, True])  # b leans along an open axis
    with pytest.raises(InputError, match="periodic axis 1: the cell vector.*does not lie"):
        box_lengths(tri.cell.array @ [[1, 0, 0], [0, 0.8, 0.6], [0, -0.6, 0.8]],
                    [True, True, False])  # a slab turned about x: b out of the xy plane

    from numba import njit

    @njit(KERNEL_SIGNATURE, cache=True)
    def nothing(x, box, idx, params, iwork, fwork, forces):
        return 0.0

    with pytest.raises(InputError, match="triclinic box.*triclinic=True"):
        Simulation(tri, [Subsystem(CustomPotential(nothing), units.fs)])
    Simulation(tri, [Subsystem(CustomPotential(nothing, triclinic=True), units.fs)])


# ------------------------------------------------------------------ slabs: pbc (True, True, False)
def argon_slab(size=(8, 8, 4), seed=2):
    """An fcc(111) argon slab (ASE's builder: a hexagonal cell, z open), rattled."""
    from ase.build import fcc111

    atoms = fcc111("Ar", size, a=5.26, vacuum=6.0)
    atoms.rattle(0.1, seed=seed)
    return atoms


def test_a_hexagonal_slab_is_periodic_along_a_and_b_and_open_along_z():
    """Energy and forces against ASE's own Lennard-Jones (its neighbour list takes any cell),
    the box's numbers, and minimum images against brute force over the in-plane images."""
    from ase.calculators.lj import LennardJones as ASELJ

    atoms = argon_slab()
    a_x, b_x, b_y = atoms.cell[0, 0], atoms.cell[1, 0], atoms.cell[1, 1]
    box = box_lengths(atoms.cell.array, atoms.pbc)
    assert b_x != 0.0 and box.tolist() == [a_x, b_y, 0.0, b_x - a_x * round(b_x / a_x), 0.0, 0.0]
    peer = atoms.copy()
    peer.calc = ASELJ(epsilon=0.0104, sigma=3.4, rc=8.5, smooth=False)
    atoms.calc = LennardJones(0.0104, 3.4, cutoff=8.5)
    for _ in range(3):
        e, f = atoms.get_potential_energy(), atoms.get_forces()
        assert np.isclose(e, peer.get_potential_energy(), rtol=1e-13, atol=0)
        assert np.abs(f - peer.get_forces()).max() < 1e-12 * np.abs(f).max()
        atoms.positions[:, 2] += np.linspace(0, 40.0, len(atoms))  # the open axis: no image
        peer.positions = atoms.positions
    d = np.random.default_rng(5).uniform(-40, 40, (200, 3))
    shifts = np.array([(i, j, 0) for i in range(-3, 4) for j in range(-3, 4)]) @ atoms.cell.array
    images = d[:, None, :] + shifts[None, :, :]
    nearest = images[np.arange(len(d)), np.linalg.norm(images, axis=2).argmin(axis=1)]
    got = minimum_images(d.copy(), box)
    short = np.linalg.norm(nearest[:, :2], axis=1) < 0.5 * min(a_x, b_y)  # where it is exact
    assert short.sum() > 20 and np.abs(got - nearest)[short].max() < 1e-12
    assert (got[:, 2] == d[:, 2]).all()


def test_a_bond_across_a_slabs_slanted_edge_takes_the_image_in_the_plane():
    from potentials import HarmonicBond

    cell = [[10.0, 0, 0], [5.0, 8.66, 0], [0, 0, 30.0]]
    x = np.array([[0.5, 0.5, 1.0], [14.4, 8.5, 2.0]])  # 0 near the origin, 1 near a + b
    atoms = Atoms("Ar2", positions=x, cell=cell, pbc=[True, True, False])
    atoms.calc = HarmonicBond([[0, 1]], k=2.0, r0=1.0)
    d = x[1] - x[0] - np.array(cell[0]) - np.array(cell[1])  # the image at -(a + b)
    r = np.linalg.norm(d)
    assert r < 2.0 and np.isclose(atoms.get_potential_energy(), 0.5 * 2.0 * (r - 1.0) ** 2,
                                  rtol=1e-13)
    assert np.allclose(atoms.get_forces()[1], -2.0 * (r - 1.0) * d / r, rtol=1e-12, atol=0)


def test_avi_on_a_slab_is_ases_velocity_verlet():
    """ASE's surface set-up (EMT copper, fcc111, its bottom layer held by FixAtoms), and argon
    with the compiled LJ, whose list is rebuilt in the run, against ASE's VelocityVerlet."""
    from ase.build import fcc111
    from ase.calculators.emt import EMT
    from ase.calculators.lj import LennardJones as ASELJ
    from ase.constraints import FixAtoms
    from ase.md.verlet import VelocityVerlet

    from avimd import AVI
    from avimd.system import maxwell_boltzmann

    cu = fcc111("Cu", (3, 3, 3), vacuum=6.0)
    bottom = np.flatnonzero(cu.positions[:, 2] < cu.positions[:, 2].min() + 0.1)
    cu.set_constraint(FixAtoms(indices=bottom))
    held = cu.positions[bottom].copy()
    ar = argon_slab(seed=3)
    dyns = []
    for atoms, ours, theirs, kelvin, dt, steps in (
            (cu, EMT(), EMT(), 300, 2.0, 15),
            (ar, LennardJones(0.0104, 3.4, cutoff=8.5, skin=0.5),
             ASELJ(epsilon=0.0104, sigma=3.4, rc=8.5, smooth=False), 60, 10.0, 100)):
        atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), kelvin,
                                            np.random.default_rng(1)))
        peer = atoms.copy()
        atoms.calc, peer.calc = ours, theirs
        dyns.append(AVI(atoms, dt * units.fs))
        dyns[-1].run(steps)
        VelocityVerlet(peer, dt * units.fs).run(steps)
        assert np.abs(atoms.positions - peer.positions).max() < 1e-9
        assert np.abs(atoms.get_velocities() - peer.get_velocities()).max() < 1e-10
    assert (cu.positions[bottom] == held).all()
    assert dyns[1].sim.neighbor_list_builds()["lennardjones0"] >= 2


def test_a_slab_survives_h5md_and_traj(tmp_path):
    import h5py
    import MDAnalysis as mda

    atoms = argon_slab()
    written(tmp_path / "s", atoms, cutoff=8.5)
    with h5py.File(tmp_path / "s.h5md") as f:
        box = f["particles/trajectory/box"]
        assert [b.decode() for b in box.attrs["boundary"]] == ["periodic", "periodic", "none"]
        assert (box["edges/value"][()] == atoms.cell.array).all()
    u = mda.Universe(str(tmp_path / "s.h5md"))
    assert np.allclose(u.trajectory[-1].triclinic_dimensions, atoms.cell.array, atol=1e-5)
    back = read(tmp_path / "s.traj", index=-1)
    assert back.pbc.tolist() == [True, True, False]
    assert np.allclose(back.cell.array, atoms.cell.array)
