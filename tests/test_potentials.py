"""Every potential: energy against an independent numpy reference, forces against finite
differences of the energy, periodic and open, plus the neighbor-list machinery."""

import numpy as np
import pytest
from ase import Atoms, units

from avimd import InputError, Simulation, Subsystem
from potentials import (COULOMB, REGISTRY, CMAPTorsion, CosineAngle, Dihedral, DSFCoulomb,
                        GeneralizedBorn,
                        EwaldExclusions, HarmonicAngle, HarmonicBond, HarmonicImproper, LennardJones, LJCoulomb,
                        LJCoulombPairs, Morse, NonBonded, QuarticBond, RBTorsion, TabulatedLJ,
                        FlatBottomBond,
                        PlaneWall, PositionRestraint, UniformField, neighbors)
from potentials.kernel import KERNEL_SIGNATURE
from potentials.pair import I_THREADS

from reference import (angle_energy, bond_energy_forces, dihedral_angles, dihedral_energy,
                       lj_energy_forces, min_image, morse_energy_forces, nonbonded_energy,
                       numerical_forces)

BOX = np.array([12.0, 11.0, 13.0])


def random_positions(n=14, seed=3, box=BOX, min_dist=2.2):
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        p = rng.uniform(0, 1, 3) * box
        if all(np.linalg.norm(_mi(p - q, box)) > min_dist for q in pts):
            pts.append(p)
    return np.array(pts)


def _mi(d, box):
    return d - box * np.round(d / box)


def evaluate(potential, x, box):
    """Energy and forces straight from the kernel, outside any simulation."""
    return potential.evaluate(x, np.asarray(box, dtype=float))


def cases():
    pairs = [(0, 1), (1, 2), (2, 3), (4, 5), (6, 7), (3, 9)]
    triples = [(0, 1, 2), (1, 2, 3), (4, 5, 6), (2, 3, 9)]
    return {
        "LennardJones": LennardJones(0.0104, 3.4, cutoff=5.4),
        "Morse": Morse(D=0.3, alpha=1.2, r0=2.9, cutoff=5.0),
        "HarmonicBond": HarmonicBond(pairs, k=np.linspace(1, 3, len(pairs)), r0=2.5),
        "HarmonicAngle": HarmonicAngle(triples, k=0.8, theta0=np.linspace(1.5, 2.2, 4)),
        "UniformField": UniformField([0.1, -0.2, 0.3]),
        "Dihedral": Dihedral(QUADS, k=[0.1, 0.2, 0.05], n=[1, 2, 3], phi0=[0.0, 0.5, np.pi]),
        "NonBonded": NonBonded(CHARGES, EPS, SIG, cutoff=5.4, alpha=0.25, exclusions=EXCL,
                               pairs14=P14),
        "DSFCoulomb": DSFCoulomb(CHARGES, cutoff=5.4, alpha=0.2),
        "RBTorsion": RBTorsion(QUADS, *RB.T),
        "CMAPTorsion": CMAPTorsion(CMAP_TERMS, [cmap_grid(12), cmap_grid(9, 1)], [0, 1]),
        # the Ewald real space with the LJ switch, the far part of a distance split
        "LJCoulomb": LJCoulomb(CHARGES, SIG, EPS, method="ewald", cutoff=5.4, alpha=0.3,
                               switch=4.6, exclusions=EXCL, split=(3.0, 4.5), part="far"),
        "LJCoulombPairs": LJCoulombPairs(EXCL + P14, [0.1, -0.3, 0.2, 0.15], 3.0,
                                         [0.0, 0.01, 0.0, 0.02]),
        "EwaldExclusions": EwaldExclusions(EXCL + P14, [0.1, -0.3, 0.2, 0.15], [0.3, 0.3, 0.3,
                                                                                 0.25]),
        "HarmonicImproper": HarmonicImproper(QUADS, k=[0.3, 0.5, 0.2], phi0=[0.0, 0.4, -2.5]),
        "QuarticBond": QuarticBond(pairs, k=np.linspace(0.1, 0.3, len(pairs)), r0=2.5),
        # slack below r0: the last pair's never pulls
        "FlatBottomBond": FlatBottomBond(pairs, k=np.linspace(1, 3, len(pairs)),
                                         r0=[1.0, 2.0, 0.5, 1.5, 0.0, 100.0]),
        "CosineAngle": CosineAngle(triples, k=0.8, theta0=np.linspace(1.5, 2.2, 4)),
        "TabulatedLJ": TabulatedLJ(TYPES, *LJ_TABLES, cutoff=5.4, switch=4.2, exclusions=EXCL),
        # the points far from the atoms held (across the box: the minimum image counts)
        "PositionRestraint": PositionRestraint([0, 3, 7, 12], k=[0.5, 1.0, 0.2, 2.0],
                                               x0=[1.0, 11.5, 6.0, 0.2], y0=[10.5, 2.0, 5.0, 3.0],
                                               z0=[0.5, 6.5, 12.8, 7.0],
                                               r0=[0.0, 1.5, 0.0, 0.3]),  # two flat bottoms
        # two atoms pushed (the planes' normals of any length), one on the slack side
        "PlaneWall": PlaneWall([1, 5, 9], k=[0.5, 2.0, 1.0], nx=[0.0, 1.0, 0.3],
                               ny=[0.0, -2.0, 0.1], nz=[1.0, 0.5, -1.0], c=[-1.0, 0.5, -50.0]),
        # implicit solvent with a cutoff (periodic boxes take one)
        "GeneralizedBorn": GeneralizedBorn(CHARGES, np.linspace(1.2, 1.9, 14), 0.8,
                                           cutoff=5.4),
    }


#: Three atom types and their A, B tables [eV Å^12, eV Å^6]: Lorentz-Berthelot but for one
#: pair of types (an NBFIX), so no per-atom rule gives them.
TYPES = np.arange(14) % 3
_S = np.array([[3.2, 3.0, 2.9], [3.0, 2.8, 3.3], [2.9, 3.3, 2.6]])
_E = np.array([[0.010, 0.007, 0.004], [0.007, 0.005, 0.012], [0.004, 0.012, 0.002]])
LJ_TABLES = (4 * _E * _S ** 12, 4 * _E * _S ** 6)


RB = np.array([[0.3, -0.2, 0.5, 0.1, -0.05, 0.02], [0.1, 0.4, -0.3, 0.2, 0.1, -0.1],
               [-0.2, 0.1, 0.2, -0.4, 0.3, 0.05]])  # C0..C5 [eV] per quad
CMAP_TERMS = [(0, 1, 2, 3, 1, 2, 3, 9), (4, 5, 6, 7, 5, 6, 7, 8)]


def cmap_grid(n, shift=0):
    """A smooth periodic map [eV] on an n x n grid (phi_i, psi_j = 2 pi i / n, 2 pi j / n)."""
    phi = 2 * np.pi * np.arange(n) / n
    a, b = np.meshgrid(phi, phi, indexing="ij")
    return 0.05 * np.cos(a + shift) + 0.03 * np.sin(2 * b) + 0.02 * np.cos(a - b)


QUADS = [(0, 1, 2, 3), (4, 5, 6, 7), (1, 2, 3, 9)]
CHARGES = np.array([0.4, -0.8, 0.4, 0.3, -0.3, 0.41, -0.82, 0.41, 0.2, -0.2, 0.1, -0.1, 0.5,
                    -0.5])
EPS = np.where(np.arange(14) % 3 == 0, 0.0, 0.0067)  # some atoms without LJ, like water's H
SIG = np.where(np.arange(14) % 3 == 0, 0.0, 3.1655)
EXCL = [(0, 1), (1, 2), (0, 2)]
P14 = [(4, 7)]


#: the registered force potentials (the forcings, which have no energy, are tested in
#: test_forcing.py)
FORCE_POTENTIALS = sorted(n for n, c in REGISTRY.items() if c.action == "kick")


def test_every_registered_potential_has_a_case():
    assert set(cases()) == set(FORCE_POTENTIALS)
    assert set(REGISTRY) - set(FORCE_POTENTIALS) == {"LinearDamping", "OrnsteinUhlenbeck",
                                                      "PairwiseOrnsteinUhlenbeck",
                                                      "StochasticRescaling",
                                                      "NoseHooverChain"}


@pytest.mark.parametrize("name", FORCE_POTENTIALS)
@pytest.mark.parametrize("periodic", [False, True], ids=["open", "periodic"])
def test_forces_are_minus_energy_gradient(name, periodic):
    pot = cases()[name]
    box = BOX if periodic else np.zeros(3)
    x = random_positions()
    e, f = evaluate(pot, x, box)
    fd = numerical_forces(lambda y: evaluate(pot, y, box)[0], x, h=1e-5)
    assert np.abs(f).max() > 1e-4, "the test configuration must exercise the potential"
    assert np.allclose(f, fd, rtol=1e-6, atol=1e-7 * np.abs(f).max())


def pairs_within(x, box, cutoff, excluded):
    """(i, j, r) of every pair i < j closer than ``cutoff`` under the minimum image, but the
    ``excluded`` ones."""
    for i in range(len(x)):
        for j in range(i + 1, len(x)):
            r = np.linalg.norm(min_image(x[i] - x[j], box))
            if (i, j) not in excluded and r < cutoff:
                yield i, j, r


@pytest.mark.parametrize("periodic", [False, True], ids=["open", "periodic"])
def test_openmm_forms_match_numpy_references(periodic):
    """RB torsions, exception pairs, OpenMM's reaction field and Ewald real space, and CMAP at
    its grid points (where the bicubic patches interpolate the map exactly)."""
    import math

    box = BOX if periodic else np.zeros(3)
    x = random_positions()
    pot = cases()
    psi = dihedral_angles(x, QUADS, box) - np.pi
    e_rb = sum(RB[m, n] * np.cos(psi[m]) ** n for m in range(len(QUADS)) for n in range(6))
    assert np.isclose(evaluate(pot["RBTorsion"], x, box)[0], e_rb, rtol=1e-12)
    pairs, qq, eps = EXCL + P14, [0.1, -0.3, 0.2, 0.15], [0.0, 0.01, 0.0, 0.02]
    e_ex = 0.0
    for (i, j), c, e in zip(pairs, qq, eps):
        r = np.linalg.norm(min_image(x[i] - x[j], box))
        e_ex += COULOMB * c / r + 4 * e * ((3.0 / r) ** 12 - (3.0 / r) ** 6)
    assert np.isclose(evaluate(pot["LJCoulombPairs"], x, box)[0], e_ex, rtol=1e-12)
    e_erf = 0.0  # the excluded pairs' share of a reciprocal sum, taken out
    for (i, j), c, a in zip(pairs, qq, [0.3, 0.3, 0.3, 0.25]):
        r = np.linalg.norm(min_image(x[i] - x[j], box))
        e_erf -= COULOMB * c * math.erf(a * r) / r
    assert np.isclose(evaluate(pot["EwaldExclusions"], x, box)[0], e_erf, rtol=1e-12)
    excluded = {tuple(sorted(p)) for p in EXCL}
    for method in ("cutoff", "ewald"):
        direct = LJCoulomb(CHARGES, SIG, EPS, method=method, cutoff=5.4, alpha=0.3,
                           exclusions=EXCL)
        k_rf, c_rf = direct.reaction_field()
        e_ref = 0.0
        for i, j, r in pairs_within(x, box, 5.4, excluded):
            s, e = (SIG[i] + SIG[j]) / 2, np.sqrt(EPS[i] * EPS[j])
            c = (math.erfc(0.3 * r) / r if method == "ewald" else
                 1 / r + k_rf * r * r - c_rf)
            e_ref += 4 * e * ((s / r) ** 12 - (s / r) ** 6) + COULOMB * CHARGES[i] * \
                CHARGES[j] * c
        assert np.isclose(evaluate(direct, x, box)[0], e_ref, rtol=1e-12), method
    # GROMOS's quartic bonds and cosine angles
    bond_pairs = [(0, 1), (1, 2), (2, 3), (4, 5), (6, 7), (3, 9)]
    r2 = np.array([np.sum(min_image(x[i] - x[j], box) ** 2) for i, j in bond_pairs])
    kq = np.linspace(0.1, 0.3, len(bond_pairs))
    assert np.isclose(evaluate(pot["QuarticBond"], x, box)[0],
                      np.sum(0.25 * kq * (r2 - 2.5 ** 2) ** 2), rtol=1e-12)
    cos_th = []
    for i, j, k in [(0, 1, 2), (1, 2, 3), (4, 5, 6), (2, 3, 9)]:
        u, w = min_image(x[i] - x[j], box), min_image(x[k] - x[j], box)
        cos_th.append(u @ w / np.linalg.norm(u) / np.linalg.norm(w))
    assert np.isclose(evaluate(pot["CosineAngle"], x, box)[0],
                      np.sum(0.4 * (np.array(cos_th) - np.cos(np.linspace(1.5, 2.2, 4))) ** 2),
                      rtol=1e-12)
    # CHARMM's impropers (the difference not wrapped) and LJ by type pair, switched
    phi = dihedral_angles(x, QUADS, box)
    k_imp, phi0 = np.array([0.3, 0.5, 0.2]), np.array([0.0, 0.4, -2.5])
    assert np.isclose(evaluate(pot["HarmonicImproper"], x, box)[0],
                      np.sum(k_imp * (phi - phi0) ** 2), rtol=1e-12)
    for w in (np.pi, 3.141593):  # folded at pi (a PSF's pi has 7 digits)
        folded = HarmonicImproper(QUADS, k=k_imp, phi0=phi0, wrap_at=w)
        d = np.abs(phi - phi0)
        e, f = evaluate(folded, x, box)
        assert np.isclose(e, np.sum(k_imp * np.minimum(d, 2 * w - d) ** 2), rtol=1e-12)
        fd = numerical_forces(lambda y: evaluate(folded, y, box)[0], x, h=1e-6)
        assert np.allclose(f, fd, rtol=1e-6, atol=1e-7 * np.abs(f).max())
    e_tab = 0.0
    for i, j, r in pairs_within(x, box, 5.4, excluded):
        a, b = LJ_TABLES[0][TYPES[i], TYPES[j]], LJ_TABLES[1][TYPES[i], TYPES[j]]
        t = max(r - 4.2, 0.0) / (5.4 - 4.2)
        e_tab += (a / r ** 12 - b / r ** 6) * (1 - 10 * t ** 3 + 15 * t ** 4 - 6 * t ** 5)
    assert e_tab != 0.0
    assert np.isclose(evaluate(pot["TabulatedLJ"], x, box)[0], e_tab, rtol=1e-12)
    if not periodic:  # without a cutoff: every pair but the excluded, unswitched
        every = TabulatedLJ(TYPES, *LJ_TABLES, cutoff=None, exclusions=EXCL)
        e_all = sum(LJ_TABLES[0][TYPES[i], TYPES[j]] / r ** 12 -
                    LJ_TABLES[1][TYPES[i], TYPES[j]] / r ** 6
                    for i, j, r in pairs_within(x, box, np.inf, excluded))
        e, f = evaluate(every, x, box)
        assert np.isclose(e, e_all, rtol=1e-12)
        fd = numerical_forces(lambda y: evaluate(every, y, box)[0], x, h=1e-5)
        assert np.allclose(f, fd, rtol=1e-6, atol=1e-7 * np.abs(f).max())
        with pytest.raises(InputError, match="a switch needs a cutoff"):
            TabulatedLJ(TYPES, *LJ_TABLES, cutoff=None, switch=4.0)
    # CMAP: the bicubic Hermite patches with spline derivatives are the tensor-product periodic
    # cubic spline of the map, written here with scipy's splines one axis after the other
    from scipy.interpolate import CubicSpline

    grid = cmap_grid(12)
    knots = 2 * np.pi * np.arange(13) / 12
    phi = dihedral_angles(x, [(0, 1, 2, 3)], box)[0] % (2 * np.pi)
    psi = dihedral_angles(x, [(1, 2, 3, 9)], box)[0] % (2 * np.pi)
    closed = np.vstack([grid, grid[:1]])
    along_phi = CubicSpline(knots, closed, bc_type="periodic")(phi)
    e_map = CubicSpline(knots, np.append(along_phi, along_phi[0]), bc_type="periodic")(psi)
    cmap = CMAPTorsion([(0, 1, 2, 3, 1, 2, 3, 9)], [grid], [0])
    assert np.isclose(evaluate(cmap, x, box)[0], e_map, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("alpha", [0.2, 0.292, 0.35])
def test_ewald_direct_pair_equals_erfc_over_its_whole_reach(alpha):
    """The Ewald direct part's table (in y = (alpha r)^2) against math.erfc and exp for one
    pair at 4,000 distances from 0.5 Å to past the list's reach: energy and force to 1e-13 of
    the pair's plain Coulomb scale (q q / r, q q / r^2), zero past the cutoff."""
    import math

    from potentials.lj_coulomb import erf_over_root

    y = np.linspace(0.0, 9.0, 1001)
    e, de = erf_over_root(y)
    root = np.sqrt(y[1:])
    assert np.allclose(e[1:], [math.erf(v) / v for v in root], rtol=2e-16 * 4, atol=0)
    assert np.isclose(e[0], 2 / math.sqrt(math.pi), rtol=1e-15)
    step = 1e-5  # central differences of the closed form, away from y = 0
    for yv, dv in zip(y[10::100], de[10::100]):
        up, down = math.sqrt(yv + step), math.sqrt(yv - step)
        fd = (math.erf(up) / up - math.erf(down) / down) / (2 * step)
        assert abs(dv - fd) < 1e-9 * abs(fd)
    cutoff, skin, q = 9.0, 1.0, (0.8, -0.6)
    pot = LJCoulomb(list(q), [0.0, 0.0], [0.0, 0.0], method="ewald", cutoff=cutoff,
                    alpha=alpha, skin=skin)
    box = np.full(3, 40.0)
    qq = COULOMB * q[0] * q[1]
    x = np.array([[10.0, 10.0, 10.0], [10.0, 10.0, 10.0]])
    particles = pot.default_particles(2)
    idx, params, iwork, fwork = pot.kernel_arrays(particles, x, box)
    for r in np.linspace(0.5, cutoff + 0.99 * skin, 4000):
        x[1] = 10.0 + r * 0.6, 10.0 - r * 0.8, 10.0
        f = np.zeros_like(x)  # the kernel rebuilds its list when the pair has moved
        e_pair = pot.kernel(x, box, idx, params, iwork, fwork, f)
        if r >= cutoff:
            assert e_pair == 0.0 and not f.any(), r
            continue
        e_ref = qq * math.erfc(alpha * r) / r
        fr_ref = qq * (math.erfc(alpha * r) / r + 2 * alpha / math.sqrt(math.pi) *
                       math.exp(-(alpha * r) ** 2)) / r ** 2
        assert abs(e_pair - e_ref) < 1e-13 * abs(qq) / r, r
        assert np.abs(f[0] - fr_ref * (x[0] - x[1])).max() < 1e-13 * abs(qq) / r ** 2, r


@pytest.mark.parametrize("periodic", [False, True], ids=["open", "periodic"])
def test_energies_match_numpy_references(periodic):
    box = BOX if periodic else np.zeros(3)
    x = random_positions()
    pot = cases()
    e, f = evaluate(pot["LennardJones"], x, box)
    e_ref, f_ref = lj_energy_forces(x, 0.0104, 3.4, 5.4, box)
    assert np.isclose(e, e_ref, rtol=1e-12) and np.allclose(f, f_ref, rtol=1e-10, atol=1e-14)
    e, f = evaluate(pot["Morse"], x, box)
    e_ref, f_ref = morse_energy_forces(x, 0.3, 1.2, 2.9, 5.0, box)
    assert np.isclose(e, e_ref, rtol=1e-12) and np.allclose(f, f_ref, rtol=1e-10, atol=1e-14)
    b = pot["HarmonicBond"]
    e, f = evaluate(b, x, box)
    e_ref, f_ref = bond_energy_forces(x, b.terms, np.linspace(1, 3, 6), 2.5, box)
    assert np.isclose(e, e_ref, rtol=1e-12) and np.allclose(f, f_ref, rtol=1e-10)
    a = pot["HarmonicAngle"]
    assert np.isclose(evaluate(a, x, box)[0],
                      angle_energy(x, a.terms, 0.8, np.linspace(1.5, 2.2, 4), box), rtol=1e-12)
    d = pot["Dihedral"]
    assert np.isclose(evaluate(d, x, box)[0],
                      dihedral_energy(x, QUADS, [0.1, 0.2, 0.05], [1, 2, 3], [0, 0.5, np.pi], box),
                      rtol=1e-12)
    e_nb = nonbonded_energy(x, CHARGES, EPS, SIG, 5.4, 0.25, COULOMB, box, EXCL, P14)
    assert np.isclose(evaluate(pot["NonBonded"], x, box)[0], e_nb, rtol=1e-12)
    e_c = nonbonded_energy(x, CHARGES, 0 * EPS, SIG, 5.4, 0.2, COULOMB, box)
    assert np.isclose(evaluate(pot["DSFCoulomb"], x, box)[0], e_c, rtol=1e-12)


def test_dsf_energy_and_force_vanish_at_the_cutoff():
    pot = DSFCoulomb([1.0, -1.0], cutoff=9.0, alpha=0.2)
    self_energy = evaluate(pot, np.array([[0.0, 0, 0], [20.0, 0, 0]]), np.zeros(3))[0]
    for r in (9.0 - 1e-6, 9.0 + 1e-6):
        e, f = evaluate(pot, np.array([[0.0, 0, 0], [r, 0, 0]]), np.zeros(3))
        assert abs(e - self_energy) < 1e-7 and np.abs(f).max() < 1e-6


def test_exclusions_remove_exactly_the_excluded_pairs():
    x = random_positions()
    full = evaluate(LennardJones(0.0104, 3.4, cutoff=5.4), x, BOX)[0]
    excl = [(0, 1), (2, 5), (7, 3)]
    part = evaluate(LennardJones(0.0104, 3.4, cutoff=5.4, exclusions=excl), x, BOX)[0]
    pair = sum(lj_energy_forces(x[list(p)], 0.0104, 3.4, 5.4, BOX)[0] for p in excl)
    assert abs(pair) > 1e-5 and np.isclose(part, full - pair, rtol=1e-12)


def test_lj_energy_is_zero_at_cutoff_and_force_truncated():
    lj = LennardJones(0.01, 3.0, cutoff=7.0)
    for r, zero in ((6.999999, False), (7.000001, True)):
        e, f = evaluate(lj, np.array([[0.0, 0, 0], [r, 0, 0]]), np.zeros(3))
        assert abs(e) < 1e-7
        assert (np.abs(f).max() == 0.0) == zero


def test_angle_forces_near_linear_geometry_are_finite():
    x = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 1e-9, 0]])
    e, f = evaluate(HarmonicAngle([(0, 1, 2)], k=1.0, theta0=2.0), x, np.zeros(3))
    assert np.isfinite(f).all() and np.isclose(e, 0.5 * (np.pi - 2.0) ** 2, rtol=1e-8)


@pytest.mark.parametrize("periodic", [False, True], ids=["open", "periodic"])
def test_verlet_list_holds_exactly_the_pairs_within_range(periodic):
    box = np.array([15.0, 16.0, 17.0]) if periodic else np.zeros(3)
    x = random_positions(n=200, seed=5, box=np.array([15.0, 16.0, 17.0]), min_dist=1.0)
    r_list = 4.0
    iw, fw = neighbors.allocate(x, box, r_list)
    assert neighbors.build_verlet_list(x, box, r_list, iw, fw, 0.3)
    n = len(x)
    pairs = neighbors.neighbor_pairs(iw, n)
    found = {(min(i, j), max(i, j)) for i, j in pairs.tolist()}
    assert len(found) == len(pairs)  # each pair once
    d = x[:, None] - x[None]
    if periodic:
        d = _mi(d, box)
    r = np.linalg.norm(d, axis=-1)
    expected = {(i, j) for i in range(n) for j in range(i + 1, n) if r[i, j] < r_list}
    assert found == expected and len(expected) > 300


@pytest.mark.parametrize("box, r_list, n, divisions", [
    ([15.0, 16.0, 17.0], 2.9, 300, 2),  # many cells on every axis, strips wrap the last one
    ([15.0, 0.0, 17.0], 3.7, 300, 2),  # an open axis among periodic ones
    ([6.0, 16.0, 7.0], 3.1, 300, 2),  # single-cell periodic axes: the minimum image
    ([15.0, 16.0, 5.0], 2.3, 300, 2),  # a single cell on the strips' axis
    ([0.0, 0.0, 0.0], 5.0, 300, 2),  # open: the grid spans the particles
    # dense enough for the fine grid (neighbors.cell_divisions: >= 2 particles a fine cell)
    ([15.0, 16.0, 17.0], 5.2, 1600, 3),
    ([15.0, 0.0, 17.0], 5.2, 1600, 3),
    ([15.0, 16.0, 5.0], 5.2, 1600, 2),  # no room for 7 fine cells on the last axis
    ([0.0, 0.0, 0.0], 5.2, 1600, 3),
])
def test_cell_search_finds_the_brute_force_pairs_in_every_geometry(box, r_list, n, divisions):
    box = np.array(box)
    span = np.where(box > 0, box, 14.0)
    x = np.random.default_rng(11).uniform(0, 1, (n, 3)) * span
    assert neighbors.cell_divisions(x, box, r_list) == divisions
    x[::7] += span * np.array([1.0, -1.0, 2.0])  # some positions outside the box
    excl = [(i, i + 1) for i in range(0, n - 1, 3)]
    for exclusions in (None, neighbors.exclusion_arrays(n, excl)):
        iw, fw = neighbors.allocate(x, box, r_list, exclusions)
        assert neighbors.build_verlet_list(x, box, r_list, iw, fw, 0.3)
        pairs = neighbors.neighbor_pairs(iw, n)
        found = {(min(i, j), max(i, j)) for i, j in pairs.tolist()}
        assert len(found) == len(pairs)  # each pair once
        d = x[:, None] - x[None]
        d = np.where(box > 0, d - box * np.round(d / np.where(box > 0, box, 1.0)), d)
        r = np.linalg.norm(d, axis=-1)
        skip = set(excl) if exclusions is not None else set()
        expected = {(i, j) for i in range(n) for j in range(i + 1, n)
                    if r[i, j] < r_list and (i, j) not in skip}
        assert found == expected and len(expected) > 100


def _row_splits(iw, n):
    """Per list pair (neighbor_pairs' order): True where it lies before its row's split."""
    _, _, off0, order0, nb0 = neighbors.layout(iw, n)
    off = iw[off0:off0 + n + 1]
    split = iw[neighbors.split_start(iw, nb0):][:n]
    return np.concatenate([np.arange(off[r], off[r + 1]) < split[r] for r in range(n)])


@pytest.mark.parametrize("box, r_list", [
    ([15.0, 16.0, 17.0], 2.9), ([15.0, 0.0, 17.0], 3.7), ([6.0, 16.0, 7.0], 3.1),
    ([0.0, 0.0, 0.0], 5.0)])
def test_list_rows_put_the_partners_whose_raw_separation_is_the_image_first(box, r_list):
    # the walk takes a near partner's raw separation without the minimum image: near must
    # mean every raw component is below half the box less twice the skin (so it stays the
    # image until the next build: a list is kept while the two largest displacements add up to
    # at most twice the skin), and every other partner must come after the row's split
    box = np.array(box)
    span = np.where(box > 0, box, 14.0)
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, (300, 3)) * span
    x += span * rng.integers(-3, 4, (300, 3)) * (rng.uniform(size=(300, 1)) < 0.3)
    n, skin = len(x), 0.4
    iw, fw = neighbors.allocate(x, box, r_list)
    assert neighbors.build_verlet_list(x, box, r_list, iw, fw, skin)
    pairs = neighbors.neighbor_pairs(iw, n)
    raw = np.abs(x[pairs[:, 0]] - x[pairs[:, 1]])
    near = np.where(box > 0, raw < 0.5 * box - 2.0 * skin, True).all(axis=1)
    assert np.array_equal(_row_splits(iw, n), near)
    if box.any():
        assert 0 < near.sum() < len(near)  # both kinds occur
    # the rows' pairs are the serial search's, only ordered
    assert neighbors.check_list(iw, n, neighbors.allocate(x, box, r_list)[0]) is None


def test_pair_kernels_on_unwrapped_positions_equal_the_wrapped_run():
    # particles many boxes from their wrapped images, moving across faces while the list
    # lives: the near partners' raw separations must stay the image until each rebuild
    box = 16.0
    wrapped = _liquid(n=90, seed=4, side=box)
    wrapped.set_velocities(wrapped.get_velocities() * 6.0)  # fast: many rebuilds
    unwrapped = wrapped.copy()
    k = np.random.default_rng(2).integers(-5, 6, (len(wrapped), 3))
    unwrapped.positions += box * k
    runs = []
    for atoms in (wrapped, unwrapped):
        sim = Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, 5.4, skin=0.6),
                                           2 * units.fs, name="lj")])
        sim.run(400 * units.fs)
        runs.append(sim)
    builds = runs[0].neighbor_list_builds()["lj"]
    assert builds > 10 and runs[1].neighbor_list_builds()["lj"] == builds
    d = runs[1].get_positions() - runs[0].get_positions() - box * k
    assert np.abs(d).max() < 1e-9
    assert np.isclose(runs[1].potential_energy(), runs[0].potential_energy(), rtol=1e-10)


def _unlisted_within(iw, x, box, cutoff):
    """The pairs (i < j) closer than ``cutoff`` (minimum image: scipy's k-d tree in the
    periodic box) that the list in ``iw`` does not hold."""
    from scipy.spatial import cKDTree

    n = len(x)
    pairs = np.sort(neighbors.neighbor_pairs(iw, n), axis=1)
    near = cKDTree(x % box, boxsize=box).query_pairs(cutoff, output_type="ndarray")
    near = np.sort(near, axis=1)
    missing = np.setdiff1d(near[:, 0] * n + near[:, 1], pairs[:, 0] * n + pairs[:, 1])
    return {(int(k // n), int(k % n)) for k in missing}


def test_the_list_is_rebuilt_when_two_displacements_add_up_to_the_skin_and_never_misses_a_pair():
    """needs_rebuild is the bound |d_i| + |d_j| <= d_1 + d_2 (the two largest displacements)
    against the skin, checked against numpy's sort; and a list it keeps holds every pair
    within the cutoff: pairs placed just beyond the list radius and moved straight at each
    other, one particle by 0.9 of the skin (the half-skin rule would have rebuilt)."""
    rng = np.random.default_rng(5)
    skin = 0.4
    for trial in range(200):
        n = int(rng.integers(2, 40))
        x0 = rng.uniform(0.0, 20.0, (n, 3))
        d = rng.normal(size=(n, 3))
        d *= (rng.uniform(0.0, 0.8 * skin, n) * rng.uniform(size=n) ** 3 /
              np.linalg.norm(d, axis=1))[:, None]
        top = np.sort(np.linalg.norm(d, axis=1))[::-1]
        expect = top[0] + top[1] > skin
        assert neighbors.needs_rebuild(x0 + d, x0.ravel().copy(), 0.5 * skin) == expect, trial
    box, cutoff = np.full(3, 30.0), 5.0
    r_list = cutoff + skin
    seen_kept = 0
    for trial in range(50):
        x = random_positions(n=80, seed=trial, box=box, min_dist=1.0)
        iw, fw = neighbors.allocate(x, box, r_list)
        assert neighbors.build_verlet_list(x, box, r_list, iw, fw, skin)
        # a pair just beyond the list radius, closing by 0.99 skin: 0.9 of it one atom's
        i, j = 0, 1
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        x[j] = x[i] + (r_list + 1e-9) * u
        iw, fw = neighbors.allocate(x, box, r_list)
        assert neighbors.build_verlet_list(x, box, r_list, iw, fw, skin)
        moved = x.copy()
        moved[j] -= 0.9 * skin * u
        moved[i] += 0.09 * skin * u
        others = rng.normal(size=(len(x) - 2, 3))
        moved[2:] += 0.009 * skin * others / np.linalg.norm(others, axis=1)[:, None]
        closer = moved.copy()
        closer[j] -= 0.02 * skin * u  # 1.01 skin together: now within the cutoff, unlisted
        assert neighbors.needs_rebuild(closer, fw, 0.5 * skin)
        if neighbors.needs_rebuild(moved, fw, 0.5 * skin):
            continue
        seen_kept += 1
        assert not _unlisted_within(iw, moved, box, cutoff), trial
    assert seen_kept == 50  # 0.9 + 0.09 < 1 skin: the list stays, and holds every pair


def test_the_miss_check_finds_the_pair_at_risk_and_nothing_else():
    """misses_a_pair: a listed configuration where the two largest displacements pass the skin
    far apart (nothing at risk: the list stays), a pair closing from beyond the list radius to
    within the cutoff (found, also across the periodic boundary), the same pair excluded (not
    a miss), and an open box. The threaded check (on 1 and 2 blocks) gives the same answers."""

    def misses(*args):
        answer = neighbors.misses_a_pair(*args)
        for blocks in (1, 2):
            assert neighbors.misses_a_pair_threads(*args, blocks) == int(answer), blocks
        return answer

    skin, cutoff = 0.4, 5.0
    r_list = cutoff + skin
    for box in (np.full(3, 30.0), np.zeros(3)):
        for trial in range(20):
            rng = np.random.default_rng(trial)
            x = random_positions(n=80, seed=trial, box=np.full(3, 30.0), min_dist=1.0)
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            i, j = 0, 1
            x[j] = x[i] + (r_list + 1e-6) * u
            if box[0] > 0 and trial % 2:  # the pair straddles a face of the box
                x[i] = [0.2, 15.0, 15.0] - 0.5 * r_list * u
                x[j] = x[i] + (r_list + 1e-6) * u
                x %= box
            iw, fw = neighbors.allocate(x, box, r_list)
            assert neighbors.build_verlet_list(x, box, r_list, iw, fw, skin)
            # two particles far from each other move 0.6 skin each: the bound passes, no pair
            # is at risk (their partners barely moved)
            apart = x.copy()
            far = int(np.argmax(np.linalg.norm(x - x[2], axis=1)))
            apart[2] += 0.6 * skin * u
            apart[far] -= 0.6 * skin * u
            first = 0.6 * skin
            assert neighbors.needs_rebuild(apart, fw, 0.5 * skin)
            assert not misses(apart, box, cutoff, skin, iw, fw, first), trial
            # i and j close by 1.01 skin, 0.51 of it each: within the cutoff, unlisted
            closer = x.copy()
            closer[j] -= 0.51 * skin * u
            closer[i] += 0.51 * skin * u
            assert misses(closer, box, cutoff, skin, iw, fw, 0.51 * skin)
            # by 0.99 skin: still beyond the cutoff, nothing missing
            short = x.copy()
            short[j] -= 0.495 * skin * u
            short[i] += 0.495 * skin * u
            assert not misses(short, box, cutoff, skin, iw, fw, 0.495 * skin)
            # excluded, the closing pair is no miss
            ex = neighbors.exclusion_arrays(len(x), [(i, j)])
            iwx, fwx = neighbors.allocate(x, box, r_list, ex)
            assert neighbors.build_verlet_list(x, box, r_list, iwx, fwx, skin)
            assert not misses(closer, box, cutoff, skin, iwx, fwx, 0.51 * skin)


def test_the_kernels_rebuild_until_the_miss_check_is_armed():
    """The kernels call the miss check through a slot (potentials.linkage.deferred), so they
    load without its code: while the slot is empty a list past the displacement bound is
    rebuilt (the safe answer), once armed (neighbors.arm_miss_check, as a simulation does
    before its loop) the check is asked and the list kept where no pair is at risk; the
    energies equal a fresh evaluation's either way."""
    from potentials import linkage

    skin, cutoff = 0.4, 5.0
    box = np.full(3, 30.0)
    x = random_positions(n=80, seed=3, box=box, min_dist=1.0)
    u = np.array([1.0, 0.0, 0.0])
    apart = x.copy()  # two particles far apart move 0.6 skin each: past the bound, no risk
    far = int(np.argmax(np.linalg.norm(x - x[2], axis=1)))
    apart[2] += 0.6 * skin * u
    apart[far] -= 0.6 * skin * u
    pot = LennardJones(0.0104, 3.4, cutoff, skin=skin)
    e_fresh, f_fresh = pot.evaluate(apart, box)
    idx, params, iw, fw = pot.kernel_arrays(np.arange(len(x)), x, box)
    cell = linkage.slot(neighbors.MISS_SLOT)
    saved = cell.value
    try:
        for armed in (False, True):
            cell.value = saved if armed else None
            if armed:
                neighbors.arm_miss_check()
            assert linkage.armed(neighbors.MISS_SLOT) == armed
            iw[3] = 0
            pot.kernel(x, box, idx, params, iw, fw, np.zeros_like(x))  # built at x
            builds = iw[2]
            f = np.zeros_like(x)
            e = pot.kernel(apart, box, idx, params, iw, fw, f)
            assert iw[2] == builds + (0 if armed else 1), armed
            assert e == pytest.approx(e_fresh, rel=1e-12)
            assert np.allclose(f, f_fresh, rtol=1e-10, atol=1e-14)
    finally:
        cell.value = saved


@pytest.mark.parametrize("threads", [False, True], ids=["serial", "threaded"])
def test_a_list_kept_past_the_displacement_bound_holds_every_pair_in_the_cutoff(threads):
    """An LJ liquid (in.lj's density and temperature, 864 atoms) over 100 steps: after every
    step each pair within the cutoff is in the simulation's list (brute force), the energy
    equals a fresh evaluation's, and the list outlives the displacement bound (steps after
    which needs_rebuild says the bound is passed, the list kept: misses_a_pair found nothing;
    with the threaded kernel, misses_a_pair_threads)."""
    from potentials import linkage

    from ase.lattice.cubic import FaceCenteredCubic

    from avimd.subsystems import split_work

    fcc = FaceCenteredCubic("Ar", size=(6, 6, 6), latticeconstant=(4.0 / 0.8442) ** (1 / 3))
    atoms = Atoms(numbers=fcc.numbers, positions=fcc.positions, cell=fcc.cell, pbc=True)
    atoms.set_masses(np.ones(len(atoms)))  # 864 atoms, box 10.1 sigma, T = 1.44 (in.lj's)
    v = np.random.default_rng(87287).normal(size=(len(atoms), 3))
    v -= v.mean(axis=0)
    atoms.set_velocities(v * np.sqrt(3 * (len(atoms) - 1) * 1.44 / (v ** 2).sum()))
    cutoff, skin, dt = 2.5, 0.3, 0.005
    pot = LennardJones(1.0, 1.0, cutoff, skin=skin, threads=threads)
    sim = Simulation(atoms, [Subsystem(pot, dt, name="lj")])
    box = sim.box.copy()
    builds0 = sim.neighbor_list_builds()["lj"]
    kept_past_bound = 0
    sim.run(0.0)  # the slots armed
    assert linkage.armed(neighbors.MISS_THREADS_SLOT) or not threads
    for step in range(100):
        sim.run(dt)
        (iw,), (fw,) = split_work(sim._work)
        x = sim.get_positions()
        if neighbors.needs_rebuild(x, fw, 0.5 * skin):
            kept_past_bound += 1
        assert not _unlisted_within(iw, x, box, cutoff), step
        e_fresh, _ = pot.evaluate(x, box)
        assert sim.potential_energy() == pytest.approx(e_fresh, rel=1e-12, abs=1e-12), step
    builds = sim.neighbor_list_builds()["lj"] - builds0
    assert kept_past_bound > 0 and builds >= 1, (builds, kept_past_bound)


def test_neighbor_list_rebuilds_on_displacement_and_grows_on_overflow():
    # a periodic LJ liquid compressed while running: the list must rebuild and outgrow its slots
    rng = np.random.default_rng(0)
    box = 14.0
    x = random_positions(n=60, seed=7, box=np.full(3, box), min_dist=3.0)
    atoms = Atoms(f"Ar{len(x)}", positions=x, cell=[box] * 3, pbc=True)
    atoms.set_velocities(rng.normal(scale=0.02, size=x.shape))
    pot = LennardJones(0.0104, 3.4, cutoff=6.5, skin=0.5)
    sim = Simulation(atoms, [Subsystem(pot, 5 * units.fs, name="lj")])
    cap0 = sim._work.iw[1]
    # shrink the capacity by hand so the next build overflows and Python must grow it
    iws, fws = neighbors.fresh(len(x), 5), sim._work.fw.copy()
    from avimd.subsystems import work_from
    sim._work = work_from([iws], [fws])
    sim.run(2000 * units.fs)
    assert sim._work.iw[1] > 5 and sim._work.iw[1] >= sim._work.iw[4]
    assert sim.neighbor_list_builds()["lj"] > 2
    # forces with the grown, rebuilt list still match the all-pairs reference
    e_ref, f_ref = lj_energy_forces(sim.get_positions(), 0.0104, 3.4, 6.5, np.full(3, box))
    assert np.isclose(sim.potential_energy(), e_ref, rtol=1e-10)
    assert np.allclose(sim.get_forces(), f_ref, rtol=1e-9, atol=1e-12)
    assert cap0 > 5


def test_kernels_compile_once_for_the_convention_on_first_use():
    # built-in kernels compile when a table (the loop's) first takes them, not at import, and
    # only for the convention's signature, whatever called them before
    from potentials.forcing import FORCING_SIGNATURE, FORCING_TYPE, Forcing
    from potentials.function_table import FunctionTable
    from potentials.kernel import KERNEL_TYPE

    for cls in REGISTRY.values():
        forcing = issubclass(cls, Forcing)
        kernel = cls.kernel
        FunctionTable([kernel], FORCING_TYPE if forcing else KERNEL_TYPE)
        expected = (FORCING_SIGNATURE if forcing else KERNEL_SIGNATURE).args
        assert [tuple(s) for s in kernel.signatures] == [tuple(expected)], cls


@pytest.mark.parametrize("cls, args", [(LennardJones, (0.0104, 3.4, 5.4)),
                                       (Morse, (0.3, 1.2, 2.9, 5.0))])
@pytest.mark.parametrize("blocks", [1, 2, 3])
def test_threaded_pair_kernels_agree_with_serial(cls, args, blocks):
    x = random_positions(n=120, seed=9, box=np.full(3, 16.0), min_dist=2.0)
    box = np.full(3, 16.0)
    serial, threaded = cls(*args), cls(*args, threads=True)
    e0, f0 = evaluate(serial, x, box)
    p = np.arange(len(x))
    idx, params, iw, fw = threaded.kernel_arrays(p, x, box)
    idx[0, I_THREADS] = blocks  # force several blocks, whatever the machine's thread count
    # a kernel adds its forces to what the array holds (block 0 straight into it, the others
    # through their buffers)
    held = np.random.default_rng(2).normal(size=x.shape)
    f1 = held.copy()
    e1 = threaded.kernel(np.ascontiguousarray(x), box, idx, params, iw, fw, f1)
    assert np.isclose(e1, e0, rtol=1e-13)
    assert np.allclose(f1 - held, f0, rtol=1e-12, atol=1e-13 * np.abs(f0).max())


@pytest.mark.parametrize("blocks", [2, 3, 5, 40])
def test_threaded_blocks_split_the_rows_as_a_pass_over_them(blocks):
    # the blocks' first rows found by binary search, against the pass over the rows they
    # replaced: block b starts at the first row after block b - 1's start whose offset has b/n
    # of the pairs before it (a few atoms in a large box: rows without pairs, few pairs)
    from potentials.pair import threaded_blocks

    for n, side in ((120, 16.0), (12, 40.0)):
        x = random_positions(n=n, seed=3, box=np.full(3, side), min_dist=2.0)
        box = np.full(3, side)
        pot = LennardJones(0.0104, 3.4, 5.4, threads=True)
        idx, params, iw, fw = pot.kernel_arrays(np.arange(n), x, box)
        idx[0, I_THREADS] = blocks
        ok, off0, _, _, starts, buffers, _ = threaded_blocks(np.ascontiguousarray(x), box, idx,
                                                             params, iw, fw)
        assert ok and buffers.shape == (blocks - 1, n, 3)  # block 0 adds into the forces
        offsets = iw[off0:off0 + n + 1]
        total = offsets[n] - offsets[0]
        expected = np.full(blocks + 1, n)
        expected[0] = 0
        b = 1
        for r in range(n):
            if b < blocks and offsets[r] - offsets[0] >= b * total // blocks:
                expected[b] = r
                b += 1
        assert np.array_equal(starts, expected), (n, blocks)


def test_the_threaded_displacement_pass_equals_the_serial_one():
    rng = np.random.default_rng(5)
    n = 1001
    ref = rng.uniform(0.0, 10.0, 3 * n)
    for case in range(4):
        d = rng.normal(scale=0.02, size=(n, 3))
        if case == 1:  # ties: the two largest equal, in different blocks
            d[7] = d[900] = (0.05, 0.0, 0.0)
        if case == 2:  # one particle past the skin
            d[500] = (0.31, 0.0, 0.0)
        x = ref.reshape(n, 3) + d
        r2 = np.sort(((x - ref.reshape(n, 3)) ** 2).sum(axis=1))[::-1]
        expected = (np.inf, np.inf) if r2[0] > 0.3 ** 2 else tuple(np.sqrt(r2[:2]))
        for n_threads in (1, 2, 3, 7):
            assert neighbors.two_largest_threads(x, ref, 0.3, n_threads) == expected


def test_threaded_lj_runs_the_same_trajectory():
    x = random_positions(n=80, seed=9, box=np.full(3, 16.0), min_dist=3.0)
    atoms = Atoms(f"Ar{len(x)}", positions=x, cell=[16.0] * 3, pbc=True)
    atoms.set_velocities(np.random.default_rng(1).normal(scale=0.02, size=x.shape))
    runs = []
    for threads in (False, True):
        sim = Simulation(atoms, [Subsystem(LennardJones(0.0104, 3.4, 5.4, threads=threads),
                                           2 * units.fs)])
        sim.run(200 * units.fs)
        runs.append(sim.get_positions())
    assert np.allclose(runs[0], runs[1], rtol=0, atol=1e-9)


def test_drift_and_kick_on_the_threads_give_the_same_bits():
    """avimd._threaded_steps: the threaded drift and kick against numpy (the first runaway
    and the first non-finite particle in the subsystem's order, nothing kicked then), and a
    threaded LJ run over MIN_PARTICLES atoms bit for bit the same with the loop's drift and
    kick on the threads (the slots armed, as a simulation with such a kernel arms them when
    Numba has more than one thread) and serial (the slots emptied)."""
    import numba
    from ase.lattice.cubic import FaceCenteredCubic

    from avimd import _threaded_steps as steps
    from potentials import linkage

    rng = np.random.default_rng(4)
    n_all, n = 50, 40
    part = rng.permutation(n_all).astype(np.int64)
    p0 = 5
    x = rng.normal(size=(n_all, 3))
    v = rng.normal(size=(n_all, 3))
    t_last = rng.uniform(0.0, 1.0, n_all)
    inv_m = rng.uniform(0.5, 2.0, n_all)
    a = part[p0:p0 + n]
    x_ref, d2 = x.copy(), ((v[a] * (2.0 - t_last[a])[:, None]) ** 2).sum(axis=1)
    x_ref[a] += v[a] * (2.0 - t_last[a])[:, None]
    max_dx2 = float(np.sort(d2)[-3])  # two particles move farther
    xl, fl = np.full((n, 3), 7.0), np.full((n, 3), 7.0)
    far = steps.drift_threads(part, p0, n, 2.0, x, v, t_last, xl, fl, max_dx2)
    assert far == a[np.flatnonzero(d2 > max_dx2)[0]]
    assert np.array_equal(x, x_ref) and np.array_equal(xl, x_ref[a]) and not fl.any()
    assert np.all(t_last[a] == 2.0)
    fl = rng.normal(size=(n, 3))
    v_ref = v.copy()
    v_ref[a] += 0.3 * inv_m[a][:, None] * fl
    assert steps.kick_threads(part, p0, n, 0.3, v, inv_m, fl) == -1
    assert np.array_equal(v, v_ref)
    fl[[7, 30], 1] = np.nan
    assert steps.kick_threads(part, p0, n, 0.3, v, inv_m, fl) == a[7]
    assert np.array_equal(v, v_ref)  # nothing kicked

    fcc = FaceCenteredCubic("Ar", size=(16, 16, 16), latticeconstant=(4.0 / 0.8442) ** (1 / 3))
    atoms = Atoms(numbers=fcc.numbers, positions=fcc.positions, cell=fcc.cell, pbc=True)
    assert len(atoms) >= steps.MIN_PARTICLES
    atoms.set_masses(np.ones(len(atoms)))
    atoms.set_velocities(np.random.default_rng(3).normal(scale=1.2, size=(len(atoms), 3)))
    cells = [linkage.slot(steps.DRIFT_SLOT), linkage.slot(steps.KICK_SLOT)]
    saved = [c.value for c in cells]
    runs = []
    try:
        for threaded in (False, True):
            sim = Simulation(atoms, [Subsystem(LennardJones(1.0, 1.0, 2.5, 0.3, threads=True),
                                               0.005)])
            assert linkage.armed(steps.DRIFT_SLOT) == (numba.get_num_threads() > 1)
            if threaded:
                steps.arm()
            else:
                for c in cells:
                    c.value = None
            sim.run(0.05)
            runs.append((sim.get_positions(), sim.get_velocities()))
    finally:
        for c, value in zip(cells, saved):
            c.value = value
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_tapered_lj_matches_the_mdf_formula_and_finite_differences():
    x = random_positions()
    lj = LennardJones(0.0104, 3.4, cutoff=5.4, switch=4.4)
    e, f = evaluate(lj, x, BOX)
    d = x[:, None] - x[None]
    d -= BOX * np.round(d / BOX)
    r = np.linalg.norm(d, axis=-1)[np.triu_indices(len(x), 1)]
    r = r[r < 5.4]
    xx = np.clip((r - 4.4) / 1.0, 0, 1)
    taper = (1 - xx) ** 3 * (1 + 3 * xx + 6 * xx ** 2)
    ref = (4 * 0.0104 * ((3.4 / r) ** 12 - (3.4 / r) ** 6) * taper).sum()
    assert np.isclose(e, ref, rtol=1e-12) and np.any((r > 4.4) & (r < 5.4))
    fd = numerical_forces(lambda y: evaluate(lj, y, BOX)[0], x, h=1e-5)
    assert np.allclose(f, fd, rtol=1e-6, atol=1e-7 * np.abs(f).max())
    threaded = LennardJones(0.0104, 3.4, cutoff=5.4, switch=4.4, threads=True)
    assert np.isclose(evaluate(threaded, x, BOX)[0], e, rtol=1e-13)
    with pytest.raises(InputError, match="switch 6.0 must be below the cutoff"):
        LennardJones(0.0104, 3.4, cutoff=5.4, switch=6.0)


@pytest.mark.parametrize("periodic", [False, True], ids=["open", "periodic"])
def test_near_far_split_sums_to_the_full_nonbonded(periodic):
    box = BOX if periodic else np.zeros(3)
    x = random_positions()
    kw = dict(cutoff=5.4, alpha=0.25, exclusions=EXCL, pairs14=P14)
    full = NonBonded(CHARGES, EPS, SIG, **kw)
    e, f = evaluate(full, x, box)
    parts = {}
    for part in ("near", "far"):
        pot = NonBonded(CHARGES, EPS, SIG, split=(3.0, 4.5), part=part, **kw)
        parts[part] = evaluate(pot, x, box)
        ref = nonbonded_energy(x, CHARGES, EPS, SIG, 5.4, 0.25, COULOMB, box, EXCL, P14,
                               split=(3.0, 4.5), part=part)
        assert np.isclose(parts[part][0], ref, rtol=1e-12)
        fd = numerical_forces(lambda y: evaluate(pot, y, box)[0], x, h=1e-5)
        assert np.abs(parts[part][1]).max() > 1e-3
        assert np.allclose(parts[part][1], fd, rtol=1e-6, atol=1e-7 * np.abs(f).max())
    assert np.isclose(parts["near"][0] + parts["far"][0], e, rtol=1e-13)
    assert np.allclose(parts["near"][1] + parts["far"][1], f, rtol=0, atol=1e-13 * np.abs(f).max())
    # the near list only reaches r_out + skin
    near = NonBonded(CHARGES, EPS, SIG, split=(3.0, 4.5), part="near", skin=0.5, **kw)
    idx, params, iw, fw = near.kernel_arrays(np.arange(len(x)), x, box)
    near.kernel(x, np.asarray(box, float), idx, params, iw, fw, np.zeros_like(x))
    pairs = neighbors.neighbor_pairs(iw, len(x))
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    d = np.linalg.norm(_mi(d, box) if periodic else d, axis=1)
    assert len(pairs) and d.max() < 5.0


def test_split_arguments_are_checked():
    for kw, msg in ((dict(split=(3.0, 4.5)), "go together"), (dict(part="near"), "go together"),
                    (dict(split=(4.5, 3.0), part="far"), "r_in < r_out"),
                    (dict(split=(3.0, 6.0), part="far"), "<= cutoff"),
                    (dict(split=(3.0, 4.0), part="middle"), "part must be one of")):
        with pytest.raises(InputError, match=msg):
            NonBonded(CHARGES, EPS, SIG, cutoff=5.4, **kw)


@pytest.mark.parametrize("periodic", [False, True], ids=["open", "periodic"])
@pytest.mark.parametrize("n, r_list", [(400, 3.0), (1600, 5.0)], ids=["coarse", "fine"])
def test_threaded_list_build_equals_the_serial_build(periodic, n, r_list):
    rng = np.random.default_rng(7)
    box = np.array([14.0, 15.0, 16.0]) if periodic else np.zeros(3)
    x = rng.uniform(0, 14.0, size=(n, 3))
    assert neighbors.cell_divisions(x, box, r_list) == (2 if n == 400 else 3)
    excl = neighbors.exclusion_arrays(n, [(i, i + 1) for i in range(0, n - 2, 2)])
    for n_threads in (2, 3, 7):
        serial = neighbors.allocate(x, box, r_list, excl)
        threaded = (serial[0].copy(), serial[1].copy())
        assert neighbors.build_verlet_list(x, box, r_list, *serial, 0.3)
        assert neighbors.build_verlet_list_threads(x, box, r_list, *threaded, 0.3, n_threads)
        assert np.array_equal(serial[0], threaded[0]) and np.array_equal(serial[1], threaded[1])
    # too small a list: both report the overflow and the number of pairs needed
    small = neighbors.fresh(n, 10, excl)
    assert not neighbors.build_verlet_list_threads(x, box, r_list, small, np.zeros(3 * n), 0.3,
                                                   2)
    assert small[0] == neighbors.STATUS_OVERFLOW and small[4] == serial[0][4]


def _liquid(n=80, seed=9, side=16.0):
    x = random_positions(n=n, seed=seed, box=np.full(3, side), min_dist=3.0)
    atoms = Atoms(f"Ar{len(x)}", positions=x, cell=[side] * 3, pbc=True)
    atoms.set_velocities(np.random.default_rng(1).normal(scale=0.02, size=x.shape))
    return atoms


@pytest.mark.parametrize("cls, args", [(LennardJones, (0.0104, 3.4, 5.4)),
                                       (Morse, (0.3, 1.2, 2.9, 5.0))])
@pytest.mark.parametrize("count, threads", [(2, False), (3, False), (2, True)])
def test_shares_split_the_pairs_exactly(cls, args, count, threads):
    x = random_positions(n=120, seed=9, box=np.full(3, 16.0), min_dist=2.0)
    box = np.full(3, 16.0)
    e_ref, f_ref = (lj_energy_forces(x, *args, box) if cls is LennardJones else
                    morse_energy_forces(x, *args, box))
    p = np.arange(len(x))
    shares = cls(*args, threads=threads).shares(count)
    iw, fw = shares[0].kernel_arrays(p, x, box)[2:]  # one list, read by every share
    e, f, pairs = [], [], []
    for s in shares:
        idx, params, _, _ = s.kernel_arrays(p, x, box)
        idx[0, I_THREADS] = 2 if threads else 1  # two blocks, whatever the thread count
        fs = np.zeros_like(x)
        e.append(s.kernel(np.ascontiguousarray(x), box, idx, params, iw, fw, fs))
        f.append(fs)
    assert iw[2] == 1  # built once, by the first share
    assert np.isclose(sum(e), e_ref, rtol=1e-12)
    assert np.allclose(sum(f), f_ref, rtol=1e-11, atol=1e-13 * np.abs(f_ref).max())
    # blocks of about equal pair counts: every share has work
    off = iw[neighbors.layout(iw, len(x))[2]:][:len(x) + 1]
    for s, es in zip(shares, e):
        rows = np.array([s.share[0] * off[-1] // count, (s.share[0] + 1) * off[-1] // count])
        pairs.append(np.diff(off[np.searchsorted(off, rows)])[0])
        assert es != 0.0
    assert sum(pairs) == off[-1] and min(pairs) > 0.5 * off[-1] / count


def test_shares_on_one_step_run_the_unsplit_trajectory_and_checkpoint(tmp_path):
    atoms = _liquid()
    pot = LennardJones(0.0104, 3.4, 5.4, skin=0.6)
    one = Simulation(atoms, [Subsystem(pot, 2 * units.fs, name="lj")])
    a, b = pot.shares(2)
    two = Simulation(atoms, [Subsystem(a, 2 * units.fs, name="a"),
                             Subsystem(b, 2 * units.fs, name="b")])
    assert np.array_equal(two._work.span[0], two._work.span[1])  # one workspace
    # a list too small for the next build: the shared list overflows, grows, stays shared
    from avimd.subsystems import Work
    iw = neighbors.fresh(len(atoms), 5)
    fw = two._work.fw.copy()
    two._work = Work(np.array([[0, iw.size, 0, fw.size]] * 2), iw, fw)
    one.run(250 * units.fs)  # four builds (the list outlives the displacement bound)
    two.run(250 * units.fs)
    assert np.array_equal(two._work.span[0], two._work.span[1]) and two._work.iw[1] > 5
    assert two.neighbor_list_builds() == {"a": one.neighbor_list_builds()["lj"],
                                          "b": one.neighbor_list_builds()["lj"]}
    assert one.neighbor_list_builds()["lj"] > 2
    assert np.allclose(two.get_positions(), one.get_positions(), rtol=0, atol=1e-10)
    assert np.allclose(two.get_velocities(), one.get_velocities(), rtol=0, atol=1e-12)
    e = two.potential_energy(per_subsystem=True)
    assert np.isclose(e["a"] + e["b"], one.potential_energy(), rtol=1e-11)
    assert min(e.values()) < 0.6 * one.potential_energy()  # both shares hold pairs
    # a checkpoint keeps the shares on one list and continues bit for bit
    two.save_checkpoint(tmp_path / "c.npz")
    back = Simulation.from_checkpoint(tmp_path / "c.npz")
    assert np.array_equal(back._work.span[0], back._work.span[1])
    two.run(100 * units.fs)
    back.run(100 * units.fs)
    assert np.array_equal(back.get_positions(), two.get_positions())


def test_shares_are_checked():
    atoms = _liquid(n=20)
    a, b = LennardJones(0.0104, 3.4, 5.4).shares(2)
    with pytest.raises(InputError, match=r"subsystem 'b' \(#1\) shares a neighbour list with "
                                         r"subsystem 'a' \(#0\) but has dt"):
        Simulation(atoms, [Subsystem(a, 2 * units.fs, name="a"),
                           Subsystem(b, 3 * units.fs, name="b")])
    with pytest.raises(InputError, match="'b' \\(#1\\) shares .* other particles"):
        Simulation(atoms, [Subsystem(a, 2 * units.fs, name="a"),
                           Subsystem(b, 2 * units.fs, particles=range(10), name="b")])
    with pytest.raises(InputError, match="already share 0 of 2"):
        a.shares(2)
    with pytest.raises(InputError, match="n must be an integer >= 1, got 0"):
        Morse(0.3, 1.2, 2.9, 5.0).shares(0)
    with pytest.raises(InputError, match=r"share must be \(index, count\).*got \(2, 2\)"):
        LennardJones(0.0104, 3.4, 5.4, share=(2, 2))
    with pytest.raises(InputError, match="NonBonded cannot be split into shares"):
        cases()["NonBonded"].shares(2)


def test_the_registry_is_the_one_place_a_potential_is_registered():
    """potentials.registry.SPECS gives REGISTRY, each class's kernel, the loop's direct-call
    kernels and the parameter columns; a user's subclass inherits its kernel."""
    from avimd import _loop
    from potentials import registry
    from potentials.bonded import (harmonic_angle_kernel, harmonic_bond_kernel,
                                   periodic_torsion_kernel)

    assert set(REGISTRY) == set(registry.SPECS)
    assert _loop.DIRECT_KERNELS == (harmonic_bond_kernel, harmonic_angle_kernel)
    assert _loop.direct_code(periodic_torsion_kernel) == 0
    for name, pot in cases().items():
        spec = registry.SPECS[name]
        assert REGISTRY[name].kernel is registry.kernel(name)
        assert pot.kernel in [registry.kernel(name, k) for k in spec.kernels]
        idx, params, _, _ = pot.kernel_arrays(np.arange(14), random_positions(), BOX)
        if spec.rows in ("one", "per term"):
            assert params.shape[1] == len(spec.columns), name
        if spec.integer_rows in ("one", "per term"):
            assert idx.shape[1] == len(spec.integers), name
        assert params.dtype == np.float64 and idx.dtype == np.int64

    class Stiffer(HarmonicBond):
        pass

    assert Stiffer([(0, 1)], k=1.0, r0=1.0).kernel is harmonic_bond_kernel
    assert _loop.direct_code(Stiffer.kernel) == 1


def virial_cases():
    """The registry's cases (without the external potentials, which have no virial) and the
    kernels' variants the virial has its own code for: the tapered LJ, the split by groups,
    the dispersion correction with the reaction field."""
    out = {k: v for k, v in cases().items() if v.virial_kind is not None}
    assert set(cases()) - set(out) == {"UniformField", "PositionRestraint", "PlaneWall"}
    out["LennardJones switch"] = LennardJones(0.0104, 3.4, cutoff=5.4, switch=4.4)
    groups = 3 * (np.arange(14) // 3)
    groups[12:] = 12
    intra = [(a, b) for a in range(14) for b in range(a + 1, 14) if groups[a] == groups[b]]
    out["NonBonded groups far"] = NonBonded(CHARGES, EPS, SIG, cutoff=5.4, alpha=0.25,
                                            exclusions=intra, groups=groups, split=(3.0, 4.5),
                                            part="far")
    out["LJCoulomb cutoff dispersion"] = LJCoulomb(CHARGES, SIG, EPS, method="cutoff",
                                                   cutoff=5.4, exclusions=EXCL,
                                                   dispersion_correction=True)
    return out


def strain_derivative(pot, x, box, h=1e-4):
    """-dV/d eps_aa for the homogeneous strain of positions and box along each axis, by
    Richardson's fourth-order central difference."""
    out = np.zeros(3)
    for a in range(3):
        def energy(s):
            scale = np.ones(3)
            scale[a] += s
            return pot.evaluate(x * scale, box * scale)[0]
        out[a] = -(8 * (energy(h) - energy(-h)) - (energy(2 * h) - energy(-2 * h))) / (12 * h)
    return out


@pytest.mark.parametrize("name", sorted(virial_cases()))
def test_virial_is_minus_the_strain_derivative_in_a_periodic_box(name):
    """W_aa = -dV/d eps_aa under x -> (1 + eps) x, L -> (1 + eps) L (terms straddle the box,
    pairs cross it); the energy and forces are the kernel's."""
    pot = virial_cases()[name]
    x = random_positions()
    e, f, w = pot.evaluate_virial(x, BOX)
    e0, f0 = evaluate(pot, x, BOX)
    # the virial function is compiled apart (fused multiply-adds may differ): to round-off
    assert np.isclose(e, e0, rtol=1e-14, atol=1e-14)
    assert np.allclose(f, f0, rtol=0, atol=1e-13 * np.abs(f0).max())
    ref = strain_derivative(pot, x, BOX)
    assert np.abs(ref).max() > 1e-3, "the configuration must exercise the potential"
    assert np.allclose(np.diag(w), ref, rtol=1e-8, atol=1e-9 * np.abs(ref).max())
    assert np.allclose(w, w.T, rtol=0, atol=1e-13 * np.abs(w).max())  # central forces


@pytest.mark.parametrize("name", sorted(n for n, p in virial_cases().items()
                                         if p.virial_kind == "kernel"))
def test_each_kind_of_box_has_its_own_virial_and_they_agree(name):
    """A list potential's virial is compiled per kind of box (Spec.triclinic_virials, as its
    kernels): the rectangular box's never holds the triclinic walk (but for a potential without
    a list, whose one kernel takes either box). The same box given as a
    triclinic one with zero tilts takes the triclinic twin and gives the same energy, forces
    and virial to round-off."""
    from potentials.registry import SPECS
    from potentials.virial import virial_function

    pot = virial_cases()[name]
    spec = SPECS[type(pot).__name__]
    tilted = np.concatenate([BOX, np.zeros(3)])  # [a_x, b_y, c_z, b_x, c_x, c_y]
    rect, tri = virial_function(pot, BOX), virial_function(pot, tilted)
    if spec.triclinic:
        assert len(spec.triclinic_virials) == len(spec.virials) == len(spec.kernels)
        assert rect.__name__ in spec.virials and tri.__name__ in spec.triclinic_virials
        assert (tri is rect) == (rect.__name__.endswith("nocutoff_virial"))  # (no walk)
    else:  # a kernel and virial that take either kind of box themselves (GeneralizedBorn)
        assert not spec.triclinic_virials and tri is rect and rect.__name__ in spec.virials
    x = random_positions()
    e, f, w = pot.evaluate_virial(x, BOX)
    e6, f6, w6 = pot.evaluate_virial(x, tilted)
    assert np.abs(w).max() > 1e-3
    assert np.isclose(e6, e, rtol=1e-13, atol=1e-14)
    assert np.allclose(f6, f, rtol=0, atol=1e-12 * np.abs(f).max())
    assert np.allclose(w6, w, rtol=0, atol=1e-12 * np.abs(w).max())


@pytest.mark.parametrize("name", sorted(set(virial_cases()) - {"LJCoulomb cutoff dispersion"}))
def test_virial_of_an_open_system_is_the_sum_of_x_outer_f(name):
    """Without a box, W = sum_i x_i (x) F_i for a translation invariant potential: the whole
    tensor, off the diagonal too."""
    pot = virial_cases()[name]
    x = random_positions() + np.array([3.0, -2.0, 5.0])  # off the origin
    _, f, w = pot.evaluate_virial(x, np.zeros(3))
    ref = x.T @ f
    assert np.abs(ref).max() > 1e-3
    assert np.allclose(w, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_potentials_without_a_virial_say_why():
    with pytest.raises(InputError, match="UniformField has no virial.*origin"):
        UniformField([0.1, 0.0, 0.0]).evaluate_virial(random_positions(), BOX)


def test_tabulated_lj_long_range_correction_is_the_lorentz_berthelot_one_on_mixed_tables():
    """TabulatedLJ's long-range correction on tables mixed by Lorentz-Berthelot equals
    LJCoulomb's dispersion correction (OpenMM's NonbondedForce rule, tested against OpenMM) for
    the same atoms, with and without the switch; the virial holds it as E on the diagonal."""
    sig, eps = np.array([3.2, 2.8, 2.6]), np.array([0.010, 0.005, 0.002])
    s = 0.5 * (sig[:, None] + sig[None, :])
    e = np.sqrt(eps[:, None] * eps[None, :])
    tables = (4 * e * s ** 12, 4 * e * s ** 6)
    box = np.array([14.0, 15.0, 16.0])
    for switch in (None, 4.2):
        tab = TabulatedLJ(TYPES, *tables, cutoff=5.4, switch=switch, dispersion_correction=True)
        lb = LJCoulomb(np.zeros(14), sig[TYPES], eps[TYPES], cutoff=5.4, switch=switch,
                       dispersion_correction=True)
        assert tab.dispersion_energy(box) < 0
        assert tab.dispersion_energy(box) == pytest.approx(lb.dispersion_energy(box), rel=1e-12)
        x = random_positions(box=box)
        plain = TabulatedLJ(TYPES, *tables, cutoff=5.4, switch=switch)
        assert evaluate(tab, x, box)[0] - evaluate(plain, x, box)[0] == pytest.approx(
            tab.dispersion_energy(box), rel=1e-12)
        w = tab.evaluate_virial(x, box)[-1] - plain.evaluate_virial(x, box)[-1]
        assert np.allclose(w, tab.dispersion_energy(box) * np.eye(3), rtol=1e-10, atol=1e-14)
    with pytest.raises(InputError, match="long-range correction needs a cutoff"):
        TabulatedLJ(TYPES, *tables, cutoff=None, dispersion_correction=True)


def test_the_potentials_package_imports_nothing_from_avimd():
    """The layering rule (potentials is the layer below avimd): every module of the package,
    PotentialCalculator included, imports in a fresh process without loading avimd."""
    import pkgutil
    import subprocess
    import sys

    import potentials

    names = sorted(m.name for m in pkgutil.iter_modules(potentials.__path__)
                   if m.name != "cuda_kernels")  # (numba-cuda's, imported by avimd.device)
    assert {"calculator", "cell", "base"} <= set(names)
    code = ("import importlib, sys\n"
            f"for name in {names!r}:\n"
            "    importlib.import_module('potentials.' + name)\n"
            "from potentials import LennardJones, PotentialCalculator\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'avimd'))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_a_list_potentials_parameters_in_another_box_are_a_fresh_evaluations():
    """``params_in_box`` (what PotentialCalculator renews after a cell change, keeping the
    workspace) gives every list potential's parameter rows exactly as a fresh ``arrays`` in
    the new box does (the dispersion correction's 1/V included), so no box-dependent row is
    left behind."""
    from potentials.neighbors import ListWorkspace

    x = random_positions()
    listed = {name: pot for name, pot in cases().items() if isinstance(pot, ListWorkspace)}
    listed["LJCoulomb dispersion"] = LJCoulomb(CHARGES, SIG, EPS, method="ewald", cutoff=5.4,
                                               alpha=0.3, dispersion_correction=True)
    listed["TabulatedLJ dispersion"] = TabulatedLJ(TYPES, *LJ_TABLES, cutoff=5.4,
                                                   dispersion_correction=True)
    assert {"LennardJones", "Morse", "NonBonded", "DSFCoulomb", "LJCoulomb",
            "TabulatedLJ"} <= set(listed)
    other = BOX * np.array([1.03, 0.99, 1.01])
    p = np.arange(len(x))
    for name, pot in listed.items():
        before = pot.kernel_arrays(p, x, BOX)[1]
        after = pot.kernel_arrays(p, x * other / BOX, other)[1]
        assert np.array_equal(pot.params_in_box(before, other), after), name
    changed = listed["LJCoulomb dispersion"]
    assert not np.array_equal(changed.kernel_arrays(p, x, BOX)[1],
                              changed.kernel_arrays(p, x, other)[1])  # (the guard can fail)
    # through the calculator, whose workspace is kept across the cell change
    from potentials.calculator import PotentialCalculator

    atoms = Atoms("H14", positions=x, cell=BOX, pbc=True)
    atoms.calc = PotentialCalculator(changed)
    atoms.get_potential_energy()
    atoms.set_cell(other, scale_atoms=True)
    e, f = changed.evaluate(atoms.positions, other)
    assert np.isclose(atoms.get_potential_energy(), e, rtol=1e-14)
    assert np.abs(atoms.get_forces() - f).max() <= 1e-14 * np.abs(f).max()


def test_position_restraints_against_numpy_in_both_kinds_of_box():
    """V = sum 1/2 k |d|^2, d the minimum image of x - x0, against plain numpy (the image
    by brute force over the neighbouring cells) in a rectangular, a triclinic and an open
    box; forces by finite differences; no virial, said by name; not invariant."""
    from avimd.system import box_lengths

    rng = np.random.default_rng(7)
    x = rng.uniform(0, 10, (6, 3))
    held = np.array([0, 2, 5])
    k = np.array([0.7, 1.3, 2.0])
    cells = {"rectangular": (np.diag([10.0, 11.0, 12.0]), True),
             "triclinic": (np.array([[10.0, 0, 0], [2.5, 11.0, 0], [-1.5, 3.0, 12.0]]), True),
             "open": (np.zeros((3, 3)), False)}
    # each point within 4 Å of its atom (less than half the box: the nearest image is then
    # the one every convention takes), moved by whole cell vectors on the periodic boxes
    near = rng.uniform(-2.3, 2.3, (3, 3))
    lattice = np.array([(1, 0, -1), (0, -1, 0), (-1, 1, 1)])
    shifts = np.array([(a, b, c) for a in range(-2, 3) for b in range(-2, 3)
                       for c in range(-2, 3)])
    for name, (cell, periodic) in cells.items():
        box = box_lengths(cell, periodic)
        x0 = x[held] + near + (lattice @ cell if periodic else 0.0)
        pot = PositionRestraint(held, k=k, x0=x0[:, 0], y0=x0[:, 1], z0=x0[:, 2])
        d = x[held] - x0
        if periodic:  # the shortest of the images over the neighbouring cells
            images = d[:, None, :] + shifts @ cell
            d = images[np.arange(3), np.argmin((images ** 2).sum(axis=2), axis=1)]
        e, f = pot.evaluate(x, box, np.arange(6))
        assert np.isclose(e, 0.5 * (k * (d ** 2).sum(axis=1)).sum(), rtol=1e-13), name
        expected = np.zeros_like(x)
        expected[held] = -k[:, None] * d
        assert np.allclose(f, expected, rtol=0, atol=1e-13), name
        fd = numerical_forces(lambda y: pot.evaluate(y, box, np.arange(6))[0], x)
        assert np.allclose(f, fd, rtol=0, atol=1e-6), name
    assert not (pot.translation_invariant or pot.rotation_invariant or pot.frame_independent)
    with pytest.raises(InputError, match="PositionRestraint has no virial .* fixed points"):
        pot.evaluate_virial(x, np.array([10.0, 11.0, 12.0]))
    with pytest.raises(InputError, match=r"PositionRestraint: k\[0\] = -1 eV/Å² must be >= 0"):
        PositionRestraint([0], k=-1.0, x0=0.0, y0=0.0, z0=0.0)


def test_plane_wall_against_numpy():
    """PlaneWall (ASE's Hookean to a plane): 1/2 k d^2 with d the distance on the normal's
    side, nothing on the other, from raw positions (no periodic image, as ASE); a zero normal
    and a negative k are named; no virial."""
    rng = np.random.default_rng(8)
    x = rng.uniform(-5.0, 5.0, (6, 3))
    normal = np.array([[0.0, 0.0, 2.0], [1.0, 1.0, 0.0], [0.2, -0.3, 0.9]])
    c = np.array([-1.0, 0.5, 0.0])
    k = np.array([0.5, 2.0, 1.0])
    held = np.array([0, 2, 5])
    pot = PlaneWall(held, k=k, nx=normal[:, 0], ny=normal[:, 1], nz=normal[:, 2], c=c)
    for box in (np.zeros(3), np.array([4.0, 4.0, 4.0])):  # the box plays no part
        e, f = pot.evaluate(x, box, np.arange(6))
        unit = normal / np.linalg.norm(normal, axis=1)[:, None]
        d = (x[held] * unit).sum(axis=1) + c / np.linalg.norm(normal, axis=1)
        on = d > 0
        assert 0 < on.sum() < 3  # both sides met
        assert np.isclose(e, 0.5 * (k * np.where(on, d, 0.0) ** 2).sum(), rtol=1e-13)
        expected = np.zeros_like(x)
        expected[held] = -(k * np.where(on, d, 0.0))[:, None] * unit
        assert np.allclose(f, expected, rtol=0, atol=1e-13)
    assert not (pot.translation_invariant or pot.rotation_invariant or pot.frame_independent)
    with pytest.raises(InputError, match="PlaneWall has no virial .* fixed in space"):
        pot.evaluate_virial(x, np.array([10.0, 11.0, 12.0]))
    with pytest.raises(InputError, match=r"PlaneWall: the normal of term 1 .* must be nonzero"):
        PlaneWall([0, 1], k=1.0, nx=[1.0, 0.0], ny=0.0, nz=0.0, c=0.0)
    with pytest.raises(InputError, match=r"PlaneWall: k\[0\] = -1 eV/Å² must be >= 0"):
        PlaneWall([0], k=-1.0, nx=0.0, ny=0.0, nz=1.0, c=0.0)
