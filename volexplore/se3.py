"""SO(3) / SE(3) utilities and the robot kinematics of Sec. II (eq. 1-2).

Conventions
-----------
* Poses are 4x4 homogeneous world-from-body (or world-from-sensor) rigid
  transforms ``T = [[R, p], [0, 1]]`` with ``R`` in SO(3), ``p`` in R^3.
* A twist is ``xi = (v, omega)`` (linear part first, as ``u_k`` in Sec. II),
  expressed in the **body** frame.
* ``hat`` is the paper's ``(.)_x`` operator; ``so3_exp``/``so3_log`` are the
  exponential and logarithm maps of SO(3); ``J_L`` is the left Jacobian of
  SO(3) (Barfoot, *State Estimation for Robotics*, Ch. 10 -- the paper's [18]).

All functions work in float64.  The rotation helpers (``hat``, ``vee``,
``so3_exp``, ``so3_log``, ``so3_left_jacobian``, ``so3_left_jacobian_inv``)
also broadcast over leading batch axes, e.g. ``so3_exp(w)`` with ``w`` of
shape ``(N, 3)`` returns ``(N, 3, 3)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputError

__all__ = [
    "hat",
    "vee",
    "so3_exp",
    "so3_log",
    "so3_left_jacobian",
    "so3_left_jacobian_inv",
    "se3_exp",
    "se3_log",
    "propagate",
    "propagate_batch",
    "check_pose",
    "check_pose_batch",
    "pose_from_xyz_yaw",
]

#: Below this rotation angle (rad) the closed forms are replaced by Taylor series.
_SMALL_ANGLE = 1e-2
#: Above this cosine distance from pi, ``so3_log`` extracts the axis from the
#: symmetric part of R instead of dividing by ``sin(theta)``.
_NEAR_PI_COS = -0.99
#: Tolerances used by :func:`check_pose`.
_LAST_ROW_TOL = 1e-6
_ORTHO_TOL = 1e-5


# --------------------------------------------------------------------------- SO(3)


def hat(w: ArrayLike) -> np.ndarray:
    """Skew-symmetric matrix ``w_x`` with ``hat(w) @ u == cross(w, u)`` (the ``(.)_x`` of eq. 1).

    ``w`` has shape ``(..., 3)``; the result has shape ``(..., 3, 3)``.
    """
    w = np.asarray(w, dtype=np.float64)
    if w.shape[-1:] != (3,):
        raise InputError(f"w must have shape (..., 3), got {w.shape}")
    W = np.zeros(w.shape + (3,), dtype=np.float64)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    W[..., 0, 1], W[..., 0, 2] = -z, y
    W[..., 1, 0], W[..., 1, 2] = z, -x
    W[..., 2, 0], W[..., 2, 1] = -y, x
    return W


def vee(W: ArrayLike) -> np.ndarray:
    """Inverse of :func:`hat`: the vector of a ``(..., 3, 3)`` skew matrix.

    Only the skew-symmetric part of ``W`` is used, so ``vee(W) == vee((W - W^T) / 2)``.
    """
    W = np.asarray(W, dtype=np.float64)
    if W.shape[-2:] != (3, 3):
        raise InputError(f"W must have shape (..., 3, 3), got {W.shape}")
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]],
        axis=-1,
    )


def _angle_coefficients(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(t, sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3)`` for ``t = |w|``.

    The three coefficients use Taylor series below ``_SMALL_ANGLE`` (truncation
    error ~ t^6 / 5040 < 1e-16 there), closed forms above.
    """
    t = np.linalg.norm(w, axis=-1)
    small = t < _SMALL_ANGLE
    ts = np.where(small, 1.0, t)  # safe denominator
    t2 = t * t
    t4 = t2 * t2
    a = np.where(small, 1.0 - t2 / 6.0 + t4 / 120.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24.0 + t4 / 720.0, (1.0 - np.cos(ts)) / (ts * ts))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t4 / 5040.0, (ts - np.sin(ts)) / (ts**3))
    return t, a, b, c


def _as_vectors(w: ArrayLike, name: str) -> np.ndarray:
    w = np.asarray(w, dtype=np.float64)
    if w.ndim == 0 or w.shape[-1] != 3:
        raise InputError(f"{name} must have shape (..., 3), got {w.shape}")
    return w


def so3_exp(w: ArrayLike) -> np.ndarray:
    """Rodrigues' formula ``exp(w_x) = I + sin t/t W + (1 - cos t)/t^2 W^2`` (t = |w|, W = hat(w)).

    ``w`` is a rotation vector (axis * angle), shape ``(..., 3)``; returns ``(..., 3, 3)``.
    """
    w = _as_vectors(w, "w")
    _, a, b, _ = _angle_coefficients(w)
    W = hat(w)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def so3_log(R: ArrayLike) -> np.ndarray:
    """Logarithm map of SO(3): the rotation vector ``w`` (|w| <= pi) with ``so3_exp(w) == R``.

    Robust over the whole range:

    * the angle is ``atan2(|vee(R - R^T)| / 2, (tr R - 1) / 2)``, accurate near 0 and pi;
    * away from pi, ``w = t / sin(t) * vee(R - R^T) / 2`` (series for t/sin t near 0);
    * near pi (``cos t < -0.99``), the axis ``a`` comes from the symmetric part,
      ``a a^T = ((R + R^T)/2 - cos t I) / (1 - cos t)``, with its sign fixed by
      ``vee(R - R^T) = 2 sin t a``.  At exactly ``t = pi`` either sign is valid.

    ``R`` has shape ``(..., 3, 3)`` and should be a rotation matrix (not checked).
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise InputError(f"R must have shape (..., 3, 3), got {R.shape}")
    s_vec = vee(R)  # = sin(t) * a
    sin_t = np.linalg.norm(s_vec, axis=-1)
    cos_t = np.clip(0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    t = np.arctan2(sin_t, cos_t)

    # Generic branch: w = t / sin t * s_vec, with t/sin t = 1 + t^2/6 + 7 t^4/360 near 0.
    small = t < _SMALL_ANGLE
    safe_sin = np.where(small | (sin_t == 0.0), 1.0, sin_t)
    scale = np.where(small, 1.0 + t * t / 6.0 + 7.0 * t**4 / 360.0, t / safe_sin)
    w = scale[..., None] * s_vec

    near_pi = cos_t < _NEAR_PI_COS
    if np.any(near_pi):
        Rp = R[near_pi]
        cp = cos_t[near_pi]
        S = 0.5 * (Rp + np.swapaxes(Rp, -1, -2))
        aaT = (S - cp[:, None, None] * np.eye(3)) / (1.0 - cp)[:, None, None]
        k = np.argmax(np.diagonal(aaT, axis1=-2, axis2=-1), axis=-1)
        idx = np.arange(len(k))
        axis = aaT[idx, :, k]  # column k = a_k * a
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ni,ni->n", axis, s_vec[near_pi]) < 0.0, -1.0, 1.0)
        w[near_pi] = (sign * t[near_pi])[:, None] * axis
    return w


def so3_left_jacobian(w: ArrayLike) -> np.ndarray:
    """Left Jacobian of SO(3), ``J_L(w) = I + (1 - cos t)/t^2 W + (t - sin t)/t^3 W^2``.

    Equivalently ``J_L(w) = int_0^1 exp(s W) ds``; it maps the body twist to the
    translation in eq. (2).  Taylor series for small ``t = |w|``.  Shape ``(..., 3)`` -> ``(..., 3, 3)``.
    """
    w = _as_vectors(w, "w")
    _, _, b, c = _angle_coefficients(w)
    W = hat(w)
    return np.eye(3) + b[..., None, None] * W + c[..., None, None] * (W @ W)


def so3_left_jacobian_inv(w: ArrayLike) -> np.ndarray:
    """Inverse left Jacobian ``J_L^{-1}(w) = I - W/2 + (1/t^2 - (1 + cos t)/(2 t sin t)) W^2``.

    The W^2 coefficient is evaluated as ``1/t^2 - cot(t/2)/(2t)`` (same value,
    finite at t = pi) and by its series ``1/12 + t^2/720 + t^4/30240`` for small t.
    Singular at ``t = 2 pi k`` (k >= 1), where J_L is not invertible.
    """
    w = _as_vectors(w, "w")
    t = np.linalg.norm(w, axis=-1)
    small = t < _SMALL_ANGLE
    ts = np.where(small, 1.0, t)
    t2 = t * t
    half = 0.5 * ts
    d = np.where(
        small,
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0,
        1.0 / (ts * ts) - np.cos(half) / (2.0 * ts * np.sin(half)),
    )
    W = hat(w)
    return np.eye(3) - 0.5 * W + d[..., None, None] * (W @ W)


# --------------------------------------------------------------------------- SE(3)


def _as_twist(xi: ArrayLike) -> np.ndarray:
    xi = np.asarray(xi, dtype=np.float64)
    if xi.ndim == 0 or xi.shape[-1] != 6:
        raise InputError(f"twist xi must have shape (..., 6) ordered (v, omega), got {xi.shape}")
    return xi


def se3_exp(xi: ArrayLike) -> np.ndarray:
    """Exponential map of SE(3) for a twist ``xi = (v, omega)``.

    ``exp(xi^) = [[exp(omega_x), J_L(omega) v], [0, 1]]``.  Shape ``(..., 6)`` -> ``(..., 4, 4)``.
    """
    xi = _as_twist(xi)
    v, omega = xi[..., :3], xi[..., 3:]
    T = np.zeros(xi.shape[:-1] + (4, 4), dtype=np.float64)
    T[..., :3, :3] = so3_exp(omega)
    T[..., :3, 3] = np.einsum("...ij,...j->...i", so3_left_jacobian(omega), v)
    T[..., 3, 3] = 1.0
    return T


def se3_log(T: ArrayLike) -> np.ndarray:
    """Logarithm map of SE(3): ``(J_L^{-1}(omega) p, omega)`` with ``omega = so3_log(R)``.

    Inverse of :func:`se3_exp` for rotation angles ``|omega| < pi``.  Shape ``(..., 4, 4)`` -> ``(..., 6)``.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        raise InputError(f"T must have shape (..., 4, 4), got {T.shape}")
    omega = so3_log(T[..., :3, :3])
    v = np.einsum("...ij,...j->...i", so3_left_jacobian_inv(omega), T[..., :3, 3])
    return np.concatenate([v, omega], axis=-1)


# --------------------------------------------------------------------------- kinematics


def _check_finite_vector(x: ArrayLike, name: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be numeric, got {x!r}") from exc
    if arr.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr!r}")
    return arr


def propagate(T: ArrayLike, v: ArrayLike, omega: ArrayLike, dt: float) -> np.ndarray:
    """Pose after holding the body twist ``(v, omega)`` for ``dt`` seconds (exact solution of eq. 1).

    Discrete-time kinematics of eq. (2)::

        p' = p + R J_L(dt omega) (dt v)
        R' = R exp(dt omega_x)

    i.e. ``T' = T se3_exp(dt (v, omega))``.  Note: eq. (2) as printed reads
    ``p_k + R_k J_L((t_{k+1} - t_k) omega_k) v_k`` -- it omits the ``dt``
    factor on ``v_k`` (the two agree for unit time steps).  The form here is the
    exact solution of eq. (1) for any ``dt``.

    ``T`` is a 4x4 world-from-body pose (validated with :func:`check_pose`),
    ``v``/``omega`` are body-frame linear/angular velocities, ``dt`` may be
    negative (backward propagation) but must be finite.
    """
    T = check_pose(T, "T")
    v = _check_finite_vector(v, "v", (3,))
    omega = _check_finite_vector(omega, "omega", (3,))
    dt_arr = _check_finite_vector(dt, "dt", ())
    return T @ se3_exp(np.concatenate([v, omega]) * float(dt_arr))


def propagate_batch(T: ArrayLike, v: ArrayLike, omega: ArrayLike, dt: ArrayLike) -> np.ndarray:
    """Vectorised eq. (2): every pose ``T[n]`` propagated by every twist ``(v[m], omega[m])`` for ``dt[m]``.

    Parameters
    ----------
    T:
        ``(N, 4, 4)`` world-from-body poses (shape and finiteness checked).
    v, omega:
        ``(M, 3)`` body-frame linear and angular velocities.
    dt:
        ``(M,)`` durations or a scalar shared by all twists.

    Returns
    -------
    ``(N, M, 4, 4)`` poses ``T[n] @ se3_exp(dt[m] (v[m], omega[m]))`` -- the
    same exact solution of eq. (1) as :func:`propagate`.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise InputError(f"T must have shape (N, 4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise InputError("T must be finite")
    v = np.asarray(v, dtype=np.float64)
    omega = np.asarray(omega, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"v must have shape (M, 3), got {v.shape}")
    if omega.shape != v.shape:
        raise InputError(f"omega must have the same shape as v {v.shape}, got {omega.shape}")
    dt = np.asarray(dt, dtype=np.float64)
    if dt.ndim == 0:
        dt = np.full(v.shape[0], float(dt))
    if dt.shape != (v.shape[0],):
        raise InputError(f"dt must be a scalar or have shape ({v.shape[0]},), got {dt.shape}")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(omega)) and np.all(np.isfinite(dt))):
        raise InputError("v, omega and dt must be finite")
    G = se3_exp(np.concatenate([v, omega], axis=1) * dt[:, None])  # (M, 4, 4)
    return T[:, None] @ G[None, :]


# --------------------------------------------------------------------------- pose helpers


def _pose_problem(T: np.ndarray) -> np.ndarray:
    """Boolean mask over a stack ``(..., 4, 4)`` of poses that are *not* rigid transforms."""
    finite = np.all(np.isfinite(T), axis=(-2, -1))
    Tf = np.where(finite[..., None, None], T, 0.0)
    last_ok = np.all(np.abs(Tf[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])) <= _LAST_ROW_TOL, axis=-1)
    R = Tf[..., :3, :3]
    ortho_ok = np.all(np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)) <= _ORTHO_TOL, axis=(-2, -1))
    det_ok = np.abs(np.linalg.det(R) - 1.0) <= _ORTHO_TOL
    return ~(finite & last_ok & ortho_ok & det_ok)


def check_pose(T: ArrayLike, name: str = "pose") -> np.ndarray:
    """Validate a 4x4 world-from-sensor rigid transform and return a float64 copy.

    Checks: array-like of shape (4, 4); all entries finite; last row
    ``[0, 0, 0, 1]`` (tol 1e-6); rotation block orthonormal (``|R^T R - I| <= 1e-5``)
    with ``det R = +1`` (tol 1e-5, so reflections are rejected).  Raises
    :class:`InputError` naming ``name`` and the failed check.
    """
    try:
        arr = np.array(T, dtype=np.float64)  # always a copy
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric 4x4 array, got {type(T).__name__}") from exc
    if arr.shape != (4, 4):
        raise InputError(f"{name} must have shape (4, 4), got {arr.shape}")
    # On the 16 entries as Python floats: numpy's per-call overhead on a 4x4 array was most
    # of the time of every integration's pose check.
    m = arr.tolist()
    if not all(math.isfinite(x) for row in m for x in row):
        raise InputError(f"{name} must be finite (contains NaN or inf)")
    last = m[3]
    if max(abs(last[0]), abs(last[1]), abs(last[2]), abs(last[3] - 1.0)) > _LAST_ROW_TOL:
        raise InputError(f"{name} last row must be [0, 0, 0, 1], got {last}")
    cols = [(m[0][j], m[1][j], m[2][j]) for j in range(3)]  # the columns of R
    err = max(abs(sum(a * b for a, b in zip(cols[i], cols[j])) - (1.0 if i == j else 0.0))
              for i in range(3) for j in range(3))  # max |R^T R - I|
    if err > _ORTHO_TOL:
        raise InputError(f"{name} rotation block is not orthonormal (max |R^T R - I| = {err:.3g})")
    (a, b, c), (d, e, f), (g, h, i) = m[0][:3], m[1][:3], m[2][:3]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if abs(det - 1.0) > _ORTHO_TOL:
        raise InputError(f"{name} rotation block must have det +1 (got {det:.6g}; a reflection?)")
    return arr


def check_pose_batch(T: ArrayLike, name: str = "poses") -> np.ndarray:
    """Vectorised :func:`check_pose` for a stack of poses ``(..., 4, 4)``; returns a float64 copy.

    Raises :class:`InputError` naming ``name`` and the index of the first bad pose.
    """
    try:
        arr = np.array(T, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric (..., 4, 4) array, got {type(T).__name__}") from exc
    if arr.ndim < 2 or arr.shape[-2:] != (4, 4):
        raise InputError(f"{name} must have shape (..., 4, 4), got {arr.shape}")
    bad = _pose_problem(arr)
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        label = f"{name}[{', '.join(map(str, idx))}]"
        check_pose(arr[idx], label)  # raises with the reason
        raise InputError(f"{label} is not a rigid transform")  # pragma: no cover - defensive
    return arr


def pose_from_xyz_yaw(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """World-from-body pose at ``(x, y, z)`` rotated by ``yaw`` (rad) about world +z.

    Body frame: x forward, y left, z up; ``yaw = 0`` faces world +x.
    """
    vals = _check_finite_vector([x, y, z, yaw], "(x, y, z, yaw)", (4,))
    c, s = np.cos(vals[3]), np.sin(vals[3])
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = vals[:3]
    return T
