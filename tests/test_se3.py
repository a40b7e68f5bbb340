"""Tests for volexplore.se3: SO(3)/SE(3) maps and the kinematics of eq. (1)-(2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from volexplore.errors import InputError
from volexplore.se3 import (
    check_pose,
    check_pose_batch,
    hat,
    pose_from_xyz_yaw,
    propagate,
    propagate_batch,
    se3_exp,
    se3_log,
    so3_exp,
    so3_left_jacobian,
    so3_left_jacobian_inv,
    so3_log,
    vee,
)

RNG_SEED = 12345

unit_floats = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
vectors = st.tuples(unit_floats, unit_floats, unit_floats).map(np.array)


def _random_axis(rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(size=3)
    return a / np.linalg.norm(a)


def _axis_from(a: np.ndarray) -> np.ndarray | None:
    n = np.linalg.norm(a)
    return None if n < 1e-3 else a / n


# Angles covering 0, tiny, the small-angle switch, generic, and the approach to pi.
ANGLES = [0.0, 1e-12, 1e-8, 1e-5, 9.99e-3, 1e-2, 1.01e-2, 0.3, 1.0, 2.0, 3.0]
ANGLES += [np.pi - 10.0**-k for k in range(1, 13)] + [np.pi]


# --------------------------------------------------------------------------- hat / vee


@given(vectors, vectors)
def test_hat_is_cross_product_and_vee_inverts(w: np.ndarray, u: np.ndarray) -> None:
    W = hat(w)
    np.testing.assert_allclose(W, -W.T)
    np.testing.assert_allclose(W @ u, np.cross(w, u), atol=1e-15)
    np.testing.assert_array_equal(vee(W), w)


def test_hat_vee_batch_shapes() -> None:
    w = np.random.default_rng(RNG_SEED).normal(size=(5, 2, 3))
    assert hat(w).shape == (5, 2, 3, 3)
    np.testing.assert_array_equal(vee(hat(w)), w)
    with pytest.raises(InputError):
        hat(np.zeros(4))


# --------------------------------------------------------------------------- exp / log


@pytest.mark.parametrize("angle", ANGLES)
def test_so3_exp_log_round_trip_across_angles(angle: float) -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        w = angle * _random_axis(rng)
        R = so3_exp(w)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        w_back = so3_log(R)
        np.testing.assert_allclose(so3_exp(w_back), R, atol=1e-12)
        if angle < np.pi:
            np.testing.assert_allclose(w_back, w, atol=1e-9)
        else:  # at exactly pi, w and -w give the same rotation
            assert min(np.abs(w_back - w).max(), np.abs(w_back + w).max()) < 1e-9


def test_so3_exp_matches_rotation_about_z() -> None:
    t = 0.7
    c, s = np.cos(t), np.sin(t)
    np.testing.assert_allclose(so3_exp([0, 0, t]), [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)


def test_so3_log_of_exact_pi_rotations() -> None:
    # 180 deg about the coordinate axes: exactly representable, vee(R - R^T) = 0.
    for k in range(3):
        R = -np.eye(3)
        R[k, k] = 1.0
        w = so3_log(R)
        assert np.linalg.norm(w) == pytest.approx(np.pi)
        np.testing.assert_allclose(np.abs(w), np.pi * np.eye(3)[k], atol=1e-15)
    np.testing.assert_array_equal(so3_log(np.eye(3)), np.zeros(3))


@settings(max_examples=200, deadline=None)
@given(vectors, st.floats(0.0, np.pi, allow_nan=False))
def test_so3_log_exp_round_trip_hypothesis(direction: np.ndarray, angle: float) -> None:
    axis = _axis_from(direction)
    if axis is None:
        return
    w = angle * axis
    R = so3_exp(w)
    w_back = so3_log(R)
    assert np.linalg.norm(w_back) <= np.pi + 1e-12
    np.testing.assert_allclose(so3_exp(w_back), R, atol=1e-12)
    if angle < np.pi - 1e-6:
        np.testing.assert_allclose(w_back, w, atol=1e-9)


def test_so3_exp_log_batched_matches_single() -> None:
    rng = np.random.default_rng(RNG_SEED)
    w = rng.normal(size=(50, 3))
    w *= (rng.uniform(0, np.pi, size=50) / np.linalg.norm(w, axis=1))[:, None]
    w[:5] *= 1e-9  # small angles in the batch
    w[5:10] *= (np.pi - 1e-7) / np.linalg.norm(w[5:10], axis=1)[:, None]  # near pi
    R = so3_exp(w)
    assert R.shape == (50, 3, 3)
    for i in range(50):
        np.testing.assert_allclose(R[i], so3_exp(w[i]), atol=1e-15)
    np.testing.assert_allclose(so3_log(R), w, atol=1e-9)


# --------------------------------------------------------------------------- left Jacobian


def _jl_by_quadrature(w: np.ndarray) -> np.ndarray:
    """J_L(w) = int_0^1 exp(s w_x) ds by 40-point Gauss-Legendre (exact to rounding here)."""
    x, wts = np.polynomial.legendre.leggauss(40)
    s = 0.5 * (x + 1.0)
    return 0.5 * np.einsum("k,kij->ij", wts, so3_exp(s[:, None] * w[None, :]))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 9e-3, 1.1e-2, 0.5, 1.5, 3.0, np.pi, 4.0, 6.0])
def test_left_jacobian_equals_integral_definition(angle: float) -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        w = angle * _random_axis(rng)
        np.testing.assert_allclose(so3_left_jacobian(w), _jl_by_quadrature(w), atol=1e-13)


def test_left_jacobian_is_derivative_of_exp() -> None:
    # exp((w + d)_x) ~= exp((J_L(w) d)_x) exp(w_x) for small d (the left-Jacobian property).
    rng = np.random.default_rng(RNG_SEED)
    h = 1e-6
    for angle in [1e-6, 0.3, 2.5]:
        w = angle * _random_axis(rng)
        J = so3_left_jacobian(w)
        J_num = np.empty((3, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            J_num[:, k] = (so3_log(so3_exp(w + d) @ so3_exp(w).T) - so3_log(so3_exp(w - d) @ so3_exp(w).T)) / (2 * h)
        np.testing.assert_allclose(J, J_num, atol=1e-8)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-3, 9.9e-3, 1.01e-2, 0.2, 1.0, 2.5, np.pi - 1e-6, np.pi, 4.5])
def test_left_jacobian_times_inverse_is_identity(angle: float) -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        w = angle * _random_axis(rng)
        J, Jinv = so3_left_jacobian(w), so3_left_jacobian_inv(w)
        np.testing.assert_allclose(J @ Jinv, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(Jinv, np.linalg.inv(J), atol=1e-11)


def test_left_jacobian_batched() -> None:
    w = np.random.default_rng(RNG_SEED).normal(size=(4, 3))
    w[0] = 1e-9
    J = so3_left_jacobian(w)
    Jinv = so3_left_jacobian_inv(w)
    for i in range(4):
        np.testing.assert_allclose(J[i], so3_left_jacobian(w[i]), atol=1e-15)
        np.testing.assert_allclose(J[i] @ Jinv[i], np.eye(3), atol=1e-12)


# --------------------------------------------------------------------------- SE(3)


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = so3_exp(rng.uniform(0, np.pi) * _random_axis(rng))
    T[:3, 3] = rng.normal(scale=3.0, size=3)
    return T


def test_se3_exp_log_round_trip() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for angle in [0.0, 1e-10, 1e-3, 0.5, 2.0, 3.0, np.pi - 1e-4]:
        for _ in range(10):
            xi = np.concatenate([rng.normal(scale=2.0, size=3), angle * _random_axis(rng)])
            T = se3_exp(xi)
            assert T.shape == (4, 4)
            np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
            np.testing.assert_allclose(se3_log(T), xi, atol=1e-9)
            np.testing.assert_allclose(se3_exp(se3_log(T)), T, atol=1e-11)
    for _ in range(20):
        T = _random_pose(rng)
        np.testing.assert_allclose(se3_exp(se3_log(T)), T, atol=1e-11)


def test_se3_exp_pure_translation() -> None:
    T = se3_exp([1.0, -2.0, 3.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(T[:3, :3], np.eye(3))
    np.testing.assert_array_equal(T[:3, 3], [1.0, -2.0, 3.0])
    with pytest.raises(InputError):
        se3_exp(np.zeros(5))


# --------------------------------------------------------------------------- eq. (1)-(2)


def _integrate_eq1(T0: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Numerically integrate p' = R v, R' = R omega_x (eq. 1) over [0, dt]."""
    W = hat(omega)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        R = y[3:].reshape(3, 3)
        return np.concatenate([R @ v, (R @ W).ravel()])

    y0 = np.concatenate([T0[:3, 3], T0[:3, :3].ravel()])
    sol = solve_ivp(rhs, (0.0, dt), y0, method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    T = np.eye(4)
    T[:3, 3] = sol.y[:3, -1]
    T[:3, :3] = sol.y[3:, -1].reshape(3, 3)
    return T


def test_propagate_matches_numerical_integration_of_eq1() -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(15):
        T0 = _random_pose(rng)
        v = rng.normal(scale=1.0, size=3)
        omega = rng.normal(scale=1.0, size=3)
        dt = rng.uniform(0.05, 2.0)
        np.testing.assert_allclose(propagate(T0, v, omega, dt), _integrate_eq1(T0, v, omega, dt), atol=1e-9)


def test_propagate_includes_dt_on_velocity() -> None:
    # Straight line: p' = p + dt * R v (the factor dt that eq. (2) as printed omits).
    T0 = pose_from_xyz_yaw(1.0, 2.0, 0.5, np.pi / 2)
    T1 = propagate(T0, [2.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.25)
    np.testing.assert_allclose(T1[:3, 3], [1.0, 2.5, 0.5], atol=1e-15)
    np.testing.assert_allclose(T1[:3, :3], T0[:3, :3])


def test_propagate_composes_and_reverses() -> None:
    rng = np.random.default_rng(RNG_SEED)
    T0 = _random_pose(rng)
    v, omega = rng.normal(size=3), rng.normal(size=3)
    T_half = propagate(propagate(T0, v, omega, 0.4), v, omega, 0.6)
    np.testing.assert_allclose(T_half, propagate(T0, v, omega, 1.0), atol=1e-13)
    np.testing.assert_allclose(propagate(propagate(T0, v, omega, 0.7), v, omega, -0.7), T0, atol=1e-13)


def test_propagate_rejects_bad_inputs() -> None:
    T0 = np.eye(4)
    with pytest.raises(InputError, match="v"):
        propagate(T0, [1.0, 0.0], [0.0, 0.0, 0.0], 1.0)
    with pytest.raises(InputError, match="omega"):
        propagate(T0, [1.0, 0.0, 0.0], [0.0, np.nan, 0.0], 1.0)
    with pytest.raises(InputError, match="dt"):
        propagate(T0, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], np.inf)
    with pytest.raises(InputError, match="T"):
        propagate(np.eye(3), [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], 1.0)


def test_propagate_batch_matches_single() -> None:
    rng = np.random.default_rng(RNG_SEED)
    N, M = 4, 7
    T = np.stack([_random_pose(rng) for _ in range(N)])
    v = rng.normal(size=(M, 3))
    omega = rng.normal(size=(M, 3))
    omega[0] = 0.0  # straight line in the batch
    dt = rng.uniform(0.1, 1.5, size=M)
    out = propagate_batch(T, v, omega, dt)
    assert out.shape == (N, M, 4, 4)
    for n in range(N):
        for m in range(M):
            np.testing.assert_allclose(out[n, m], propagate(T[n], v[m], omega[m], dt[m]), atol=1e-13)
    scalar = propagate_batch(T, v, omega, 0.5)
    np.testing.assert_allclose(scalar[2, 3], propagate(T[2], v[3], omega[3], 0.5), atol=1e-13)


def test_propagate_batch_rejects_bad_shapes() -> None:
    T = np.eye(4)[None]
    with pytest.raises(InputError, match="T"):
        propagate_batch(np.eye(4), np.zeros((1, 3)), np.zeros((1, 3)), 1.0)
    with pytest.raises(InputError, match="omega"):
        propagate_batch(T, np.zeros((2, 3)), np.zeros((3, 3)), 1.0)
    with pytest.raises(InputError, match="dt"):
        propagate_batch(T, np.zeros((2, 3)), np.zeros((2, 3)), np.ones(3))
    with pytest.raises(InputError, match="finite"):
        propagate_batch(T, np.full((2, 3), np.nan), np.zeros((2, 3)), 1.0)


# --------------------------------------------------------------------------- check_pose


def test_check_pose_accepts_and_copies() -> None:
    T = pose_from_xyz_yaw(1.0, 2.0, 3.0, 0.4)
    out = check_pose(T.tolist())
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, T)
    out2 = check_pose(T)
    out2[0, 3] = 99.0
    assert T[0, 3] == 1.0


def _bad_poses() -> dict[str, tuple[object, str]]:
    nan = np.eye(4)
    nan[1, 3] = np.nan
    inf = np.eye(4)
    inf[0, 0] = np.inf
    skew = np.eye(4)
    skew[0, 1] = 0.1
    scaled = np.eye(4)
    scaled[:3, :3] *= 1.01
    reflection = np.diag([1.0, 1.0, -1.0, 1.0])
    last_row = np.eye(4)
    last_row[3, 0] = 1e-3
    return {
        "nan": (nan, "finite"),
        "inf": (inf, "finite"),
        "non_orthonormal": (skew, "orthonormal"),
        "scaled": (scaled, "orthonormal"),
        "reflection": (reflection, "det"),
        "wrong_shape": (np.eye(3), "shape"),
        "flat": (np.zeros(16), "shape"),
        "last_row": (last_row, "last row"),
        "not_numeric": ([["a"] * 4] * 4, "numeric"),
    }


@pytest.mark.parametrize("case", list(_bad_poses()))
def test_check_pose_rejects_with_named_message(case: str) -> None:
    T, reason = _bad_poses()[case]
    with pytest.raises(InputError) as info:
        check_pose(T, name="T_world_cam")
    msg = str(info.value)
    assert "T_world_cam" in msg
    assert reason in msg


def test_check_pose_tolerates_tiny_noise() -> None:
    T = pose_from_xyz_yaw(0.0, 0.0, 0.0, 1.0)
    T[:3, :3] += 1e-7
    T[3, 3] += 1e-7
    check_pose(T)


def test_check_pose_batch_reports_index() -> None:
    T = np.stack([np.eye(4)] * 3)
    assert check_pose_batch(T).shape == (3, 4, 4)
    T[2, 2, 2] = -1.0
    with pytest.raises(InputError, match=r"poses\[2\].*det"):
        check_pose_batch(T)


def test_pose_from_xyz_yaw() -> None:
    T = pose_from_xyz_yaw(1.0, -2.0, 0.5, np.pi / 2)
    np.testing.assert_allclose(T[:3, 0], [0.0, 1.0, 0.0], atol=1e-15)  # body x faces world +y
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(T[:3, 3], [1.0, -2.0, 0.5])
    check_pose(T)
    with pytest.raises(InputError):
        pose_from_xyz_yaw(0.0, 0.0, np.nan, 0.0)
