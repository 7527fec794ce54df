"""Free rigid-body flights (avimd.rigid) against an independent reference: Euler's equations and
the orientation's kinematics integrated by scipy's DOP853 at tight tolerance."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from avimd.rigid import (body_momentum, cayley, conjugate_momentum, matrix_quaternion,
                         moser_veselov_free, no_squish_free, principal_frame,
                         quaternion_matrix)

from reference import free_rigid_body

INERTIA = np.array([1.0, 2.0, 3.5])  # an asymmetric top [amu Å²]
M0 = np.array([0.3, 1.1, -0.4])  # body angular momentum [amu Å² / ASE time], near axis 2
Q0 = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()


def exact(t_end):
    return free_rigid_body(Q0, M0, INERTIA, t_end)


def run_no_squish(h, steps):
    q = matrix_quaternion(Q0)
    p = conjugate_momentum(q, M0)
    for _ in range(steps):
        no_squish_free(q, p, INERTIA, h)
    return q, p


def run_moser_veselov(h, steps):
    rot, pi = Q0.copy(), M0.copy()
    for _ in range(steps):
        assert moser_veselov_free(rot, pi, INERTIA, h) > 0
    return rot, pi


def test_quaternions_and_matrices_agree_with_scipy():
    for seed in range(5):
        r = Rotation.random(random_state=seed)
        q = matrix_quaternion(r.as_matrix())
        assert np.allclose(quaternion_matrix(q), r.as_matrix(), atol=1e-14)
        x, y, z, w = r.as_quat()  # scipy: scalar last
        assert np.allclose(q, np.sign(w) * np.array([w, x, y, z]), atol=1e-14)
    # p and M: the 4-momentum holds the body angular momentum
    q = matrix_quaternion(Q0)
    assert np.allclose(body_momentum(q, conjugate_momentum(q, M0)), M0, atol=1e-15)


def test_cayley_is_a_rotation_by_twice_atan_of_its_parameter():
    f = np.array([0.2, -0.1, 0.3])
    angle = 2 * np.arctan(np.linalg.norm(f))
    expect = Rotation.from_rotvec(angle * f / np.linalg.norm(f)).as_matrix()
    assert np.allclose(cayley(f), expect, atol=1e-14)


@pytest.mark.parametrize("scheme", ["no_squish", "moser_veselov"])
def test_free_asymmetric_top_is_second_order_against_the_exact_flow(scheme):
    t_end = 5.0
    q_ref, m_ref = exact(t_end)
    errors = []
    for steps in (250, 500, 1000):
        h = t_end / steps
        if scheme == "no_squish":
            q, p = run_no_squish(h, steps)
            rot, m = quaternion_matrix(q), body_momentum(q, p)
        else:
            rot, m = run_moser_veselov(h, steps)
        errors.append(np.abs(rot - q_ref).max() + np.abs(m - m_ref).max() / np.abs(M0).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(np.abs(ratios - 4.0) < 0.4), (errors, ratios)  # second order
    assert errors[-1] < 1e-4


@pytest.mark.parametrize("scheme", ["no_squish", "moser_veselov"])
def test_spatial_angular_momentum_is_exact_and_energy_bounded_or_exact(scheme):
    h, steps = 0.05, 20000  # 1000 time units, about 300 tumbling periods
    energy = lambda m: 0.5 * np.sum(m * m / INERTIA)  # noqa: E731
    l0, e0 = Q0 @ M0, energy(M0)
    if scheme == "no_squish":
        q, p = matrix_quaternion(Q0), conjugate_momentum(matrix_quaternion(Q0), M0)
    else:
        rot, pi = Q0.copy(), M0.copy()
    drift = []
    for _ in range(steps // 100):
        for _ in range(100):
            if scheme == "no_squish":
                no_squish_free(q, p, INERTIA, h)
            else:
                moser_veselov_free(rot, pi, INERTIA, h)
        if scheme == "no_squish":
            rot, m = quaternion_matrix(q), body_momentum(q, p)
            assert abs(np.dot(q, q) - 1.0) < 1e-13  # norm kept
        else:
            m = pi
            assert np.abs(rot.T @ rot - np.eye(3)).max() < 1e-13
        assert np.abs(rot @ m - l0).max() < 1e-12 * np.linalg.norm(l0)
        assert abs(np.linalg.norm(m) - np.linalg.norm(M0)) < 1e-12  # the Casimir |M|
        drift.append(energy(m) / e0 - 1.0)
    drift = np.abs(drift)
    half = len(drift) // 2
    if scheme == "no_squish":
        assert 1e-6 < drift.max() < 2e-3
        assert drift[half:].max() < 1.5 * drift[:half].max()  # bounded, not growing
    else:  # Moser-Veselov keeps the energy itself (McLachlan and Zanna 2005)
        assert drift.max() < 1e-12


def test_moser_veselov_step_solves_its_discrete_equation():
    rot, pi = Q0.copy(), M0.copy()
    h = 0.1
    pi_before = pi.copy()
    assert moser_veselov_free(rot, pi, INERTIA, h) > 0
    f = Q0.T @ rot  # the step's relative rotation
    jd = 0.5 * INERTIA.sum() * np.eye(3) - np.diag(INERTIA)
    g = h * pi_before
    hat = np.array([[0, -g[2], g[1]], [g[2], 0, -g[0]], [-g[1], g[0], 0]])
    assert np.abs(f @ jd - jd @ f.T - hat).max() < 1e-13
    assert np.allclose(pi, f.T @ pi_before, atol=1e-15)


def test_principal_frame_of_a_water_molecule():
    x = np.array([[0.0, 0.0, 0.0], [0.7570, 0.5859, 0.0], [-0.7570, 0.5859, 0.0]])
    m = np.array([15.999, 1.008, 1.008])
    com, moments, rot, body = principal_frame(x, m)
    assert np.isclose(np.linalg.det(rot), 1.0)
    assert np.allclose(com + body @ rot.T, x, atol=1e-14)
    d = x - com
    tensor = sum(mi * (di @ di * np.eye(3) - np.outer(di, di)) for mi, di in zip(m, d))
    assert np.allclose(rot @ np.diag(moments) @ rot.T, tensor, atol=1e-12)
    assert np.all(np.diff(moments) >= 0)
