"""SHAKE and RATTLE projections (avimd.constraints): constraints held to their tolerance, the
momenta they must not change, and velocity Verlet with RATTLE on a free rigid triangle against
the exact rigid-body flow (tests/reference.free_rigid_body)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from avimd.constraints import rattle_velocities, settle, shake
from avimd.rigid import principal_frame

from reference import free_rigid_body

# rigid water (SPC/E geometry): O-H 1.0 Å twice and the H-H distance of 109.47 degrees
R_OH = 1.0
R_HH = 2 * R_OH * np.sin(np.radians(109.47) / 2)
MASSES = np.array([15.999, 1.008, 1.008])


def molecules(n, seed=0, box=20.0):
    rng = np.random.default_rng(seed)
    base = np.array([[0, 0, 0], [R_OH, 0, 0],
                     [R_OH * np.cos(np.radians(109.47)), R_OH * np.sin(np.radians(109.47)), 0]])
    x = np.concatenate([rng.uniform(0, box, 3) + base @ Rotation.random(random_state=seed + k)
                        .as_matrix().T for k in range(n)])
    pairs = np.concatenate([np.array([[0, 1], [0, 2], [1, 2]]) + 3 * k for k in range(n)])
    lengths = np.tile([R_OH, R_OH, R_HH], n)
    inv_m = 1.0 / np.tile(MASSES, n)
    return x, pairs.astype(np.int64), lengths, inv_m


def momenta(x, v, inv_m):
    m = 1.0 / inv_m
    return m @ v, np.cross(x, m[:, None] * v).sum(axis=0)


def bond_errors(x, pairs, lengths):
    r = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    return np.abs(r / lengths - 1.0)


@pytest.mark.parametrize("box", [0.0, 20.0])
def test_shake_puts_drifted_molecules_back_on_their_constraints(box):
    x0, pairs, lengths, inv_m = molecules(10)
    rng = np.random.default_rng(1)
    v = rng.normal(scale=0.05, size=x0.shape)
    h = 1.0
    x = x0 + h * v
    assert bond_errors(x, pairs, lengths).max() > 1e-3  # the drift left the manifold
    v_before, x_drifted = v.copy(), x.copy()
    sweeps = shake(x, x0, v, h, pairs, lengths, inv_m, np.full(3, box), 1e-12)
    assert sweeps > 0
    assert bond_errors(x, pairs, lengths).max() < 2e-12
    # the correction: along the old bonds, equal and opposite (no net momentum), and in v / h
    p0, _ = momenta(x0, v_before, inv_m)
    p1, _ = momenta(x0, v, inv_m)
    assert np.abs(p1 - p0).max() < 1e-14 * np.abs(1 / inv_m).sum()
    assert np.allclose(v - v_before, (x - x_drifted) / h, rtol=0, atol=1e-13)  # x ~ 20 Å


def test_rattle_velocities_are_tangent_and_keep_both_momenta():
    x, pairs, lengths, inv_m = molecules(10, seed=3)
    v = np.random.default_rng(2).normal(scale=0.05, size=x.shape)
    p0, l0 = momenta(x, v, inv_m)
    assert rattle_velocities(x, v, pairs, inv_m, np.zeros(3), 1e-13) > 0
    r = x[pairs[:, 0]] - x[pairs[:, 1]]
    rel = v[pairs[:, 0]] - v[pairs[:, 1]]
    assert np.abs((r * rel).sum(axis=1)).max() < 1e-12 * 0.05
    p1, l1 = momenta(x, v, inv_m)
    m = 1.0 / inv_m
    p_scale = np.abs(m[:, None] * v).sum()
    l_scale = np.linalg.norm(np.cross(x, m[:, None] * v), axis=1).sum()
    assert np.abs(p1 - p0).max() < 1e-14 * p_scale
    assert np.abs(l1 - l0).max() < 1e-14 * l_scale


def velocity_verlet_rattle(x, v, pairs, lengths, inv_m, h, steps):
    """Force-free velocity Verlet with RATTLE: drift, SHAKE, (no kick), RATTLE."""
    box = np.zeros(3)
    for _ in range(steps):
        ref = x.copy()
        x += h * v
        assert shake(x, ref, v, h, pairs, lengths, inv_m, box, 1e-13) > 0
        assert rattle_velocities(x, v, pairs, inv_m, box, 1e-13) > 0
        assert bond_errors(x, pairs, lengths).max() < 1e-12
    return x, v


def test_rattle_on_a_free_rigid_triangle_is_second_order_against_the_rigid_flow():
    """A rigid three-site molecule under no force is a free asymmetric top: RATTLE's positions
    converge to the exact rigid-body flow at second order, with both momenta kept."""
    x0, pairs, lengths, inv_m = molecules(1, seed=5)
    m = 1.0 / inv_m
    com, inertia, rot0, body = principal_frame(x0, m)
    omega = np.array([0.02, -0.05, 0.035])  # [rad / ASE time], space frame
    v0 = np.array([1e-3, -2e-3, 0.5e-3]) + np.cross(omega, x0 - com)
    m_body = inertia * (rot0.T @ omega)
    t_end = 200.0
    rot, _ = free_rigid_body(rot0, m_body, inertia, t_end)
    exact = com + (m @ v0 / m.sum()) * t_end + body @ rot.T
    p0, l0 = momenta(x0, v0, inv_m)
    errors = []
    for steps in (100, 200, 400):
        x, v = velocity_verlet_rattle(x0.copy(), v0.copy(), pairs, lengths, inv_m,
                                      t_end / steps, steps)
        errors.append(np.abs(x - exact).max())
        p1, l1 = momenta(x, v, inv_m)
        assert np.abs(p1 - p0).max() < 1e-13 * np.abs(p0).max()
        assert np.abs(l1 - l0).max() < 1e-12 * np.abs(l0).max()  # measured 1-3e-14
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(np.abs(ratios - 4.0) < 0.5), (errors, ratios)
    assert errors[-1] < 3e-3  # [Å]; measured 1.6e-3 at 400 steps


@pytest.mark.parametrize("box", [0.0, 8.0])
def test_settle_is_the_converged_shake_of_rigid_water(box):
    x0, pairs, lengths, inv_m = molecules(10, seed=4, box=max(box, 20.0))
    if box:  # wrap every atom into the box: molecules straddle its faces
        x0 = x0 % box
    v = np.random.default_rng(1).normal(scale=0.02, size=x0.shape)
    b = np.full(3, box)
    x = x0 + v
    xs, vs, xt, vt = x.copy(), v.copy(), x.copy(), v.copy()
    assert shake(xs, x0, vs, 1.0, pairs, lengths, inv_m, b, 1e-14, 5000) > 0
    waters = np.arange(len(x0)).reshape(-1, 3)
    settle(xt, x0, vt, 1.0, waters, MASSES[0], MASSES[1], R_OH, R_HH, b)
    assert np.abs(xt - xs).max() < 1e-12 and np.abs(vt - vs).max() < 1e-12
    m = 1.0 / inv_m
    assert np.abs(m @ vt - m @ v).max() < 1e-13 * np.abs(m[:, None] * v).sum()


def test_closed_form_velocity_projection_equals_converged_rattle():
    from avimd.constraints import rattle_velocities3, tangent_solve

    x, pairs, lengths, inv_m = molecules(6)
    rng = np.random.default_rng(5)
    v = rng.normal(scale=0.05, size=x.shape)
    for box in (0.0, 20.0):
        ref, fast = v.copy(), v.copy()
        assert rattle_velocities(x, ref, pairs, inv_m, np.full(3, box), 1e-15, 10000) > 0
        for k in range(6):
            rattle_velocities3(x, fast, pairs[3 * k:3 * k + 3], inv_m, np.full(3, box))
        assert np.abs(fast - ref).max() < 1e-13 * np.abs(v).max()
        stretch = np.einsum("ad,ad->a", x[pairs[:, 0]] - x[pairs[:, 1]],
                            fast[pairs[:, 0]] - fast[pairs[:, 1]])
        assert np.abs(stretch).max() < 1e-14
        # the direct solve (RATTLE's fallback) for all 18 constraints at once
        direct = v.copy()
        tangent_solve(x, direct, pairs, inv_m, np.full(3, box))
        assert np.abs(direct - ref).max() < 1e-13 * np.abs(v).max()
