"""The robot and its motion primitives (Sec. II, Sec. VI).

The robot follows the kinematics of eq. (1) under piecewise-constant body
twists ``u_k = (v_k, omega_k)`` selected from a finite set ``U`` (Sec. II).  A
:class:`MotionPrimitive` is one such twist held for a fixed duration; its end
pose is given by the discrete-time kinematics of eq. (2).

Body frame: x forward, y left, z up.  The depth camera uses the OpenCV optical
frame (x right, y down, z forward), mounted by :data:`T_BODY_CAMERA`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from .config import MotionConfig
from .errors import ConfigError, InputError
from .se3 import check_pose, check_pose_batch, propagate, propagate_batch

__all__ = [
    "MotionPrimitive",
    "differential_drive_primitives",
    "se3_primitives",
    "T_BODY_CAMERA",
    "sensor_pose",
    "full_turn",
    "in_place_turn",
]


def _finite_triple(value: Sequence[float], name: str) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be 3 numbers, got {value!r}") from exc
    if arr.shape != (3,):
        raise InputError(f"{name} must have 3 components, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _finite_number(value: float, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(out):
        raise InputError(f"{name} must be finite, got {out!r}")
    return out


def _positive_duration(duration: float) -> float:
    out = _finite_number(duration, "duration")
    if out <= 0.0:
        raise InputError(f"duration must be > 0 seconds, got {out!r}")
    return out


@dataclass(frozen=True)
class MotionPrimitive:
    """A constant body twist ``u = (v, omega)`` held for ``duration`` seconds (Sec. II, VI).

    ``v`` is the body-frame linear velocity (m/s), ``omega`` the body-frame
    angular velocity (rad/s).  Inputs are validated (finite, ``duration > 0``)
    and stored as float tuples, so primitives are hashable.
    """

    v: tuple[float, float, float]
    omega: tuple[float, float, float]
    duration: float
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "v", _finite_triple(self.v, "v"))
        object.__setattr__(self, "omega", _finite_triple(self.omega, "omega"))
        object.__setattr__(self, "duration", _positive_duration(self.duration))
        if not isinstance(self.name, str):
            raise InputError(f"name must be a str, got {type(self.name).__name__}")

    @property
    def twist(self) -> np.ndarray:
        """The twist ``u = (v, omega)`` as a (6,) float64 array."""
        return np.array(self.v + self.omega, dtype=np.float64)

    @property
    def length(self) -> float:
        """Path length ``|v| * duration`` (m) travelled along the primitive."""
        return float(np.linalg.norm(self.v)) * self.duration

    def end_pose(self, T_world_body: ArrayLike) -> np.ndarray:
        """World-from-body pose after executing the primitive from ``T_world_body`` (eq. 2)."""
        return propagate(check_pose(T_world_body, "T_world_body"), self.v, self.omega, self.duration)

    def poses(self, T_world_body: ArrayLike, num: int) -> np.ndarray:
        """The ``(num, 4, 4)`` poses at times ``duration * k / num``, ``k = 1..num``.

        Each pose is exact (eq. 2 evaluated at that time, not accumulated), and
        the last equals :meth:`end_pose`.  Used for collision checking along the primitive.
        """
        if isinstance(num, bool) or not isinstance(num, (int, np.integer)) or num < 1:
            raise InputError(f"num must be an integer >= 1, got {num!r}")
        T = check_pose(T_world_body, "T_world_body")
        num = int(num)
        times = self.duration * np.arange(1, num + 1, dtype=np.float64) / num
        v = np.broadcast_to(np.asarray(self.v), (num, 3))
        omega = np.broadcast_to(np.asarray(self.omega), (num, 3))
        return propagate_batch(T[None], v, omega, times)[0]


def differential_drive_primitives(
    speeds: Sequence[float], yaw_rates: Sequence[float], duration: float
) -> tuple[MotionPrimitive, ...]:
    """The paper's 2D primitive set (Sec. VI): ``v = [v, 0, 0]``, ``omega = [0, 0, w]``.

    Every combination of ``speeds`` x ``yaw_rates`` (in that order), skipping the
    ``(0, 0)`` no-op; names like ``"v0.50_w-0.80"``.  Raises :class:`InputError`
    for non-finite values, ``duration <= 0``, or an empty resulting set.
    """
    speeds_f = [_finite_number(s, "speeds[i]") for s in speeds]
    rates_f = [_finite_number(w, "yaw_rates[i]") for w in yaw_rates]
    duration = _positive_duration(duration)
    prims = tuple(
        MotionPrimitive((s, 0.0, 0.0), (0.0, 0.0, w), duration, f"v{s:.2f}_w{w:.2f}")
        for s, w in itertools.product(speeds_f, rates_f)
        if not (s == 0.0 and w == 0.0)
    )
    if not prims:
        raise InputError("speeds and yaw_rates give no motion primitive other than the (0, 0) no-op")
    return prims


def se3_primitives(
    speed: float, climb_rate: float, yaw_rate: float, pitch_rate: float, duration: float
) -> tuple[MotionPrimitive, ...]:
    """A 3D primitive set for a free-flying robot (body frame x forward, y left, z up).

    In order: ``forward`` (v = [s, 0, 0]), ``climb`` (v = [0, 0, c]),
    ``descend`` (v = [0, 0, -c]), ``yaw_left``/``yaw_right`` (omega = [0, 0, +-y]),
    ``forward_yaw_left``/``forward_yaw_right`` (both), ``pitch_up``/``pitch_down``
    (omega = [0, -p, 0] / [0, +p, 0]: a positive rotation about body +y, which
    points left, tips the nose (+x) down).  Primitives whose rate is zero are
    skipped.  All rates must be finite and >= 0; ``duration > 0``.
    """
    s = _finite_number(speed, "speed")
    c = _finite_number(climb_rate, "climb_rate")
    y = _finite_number(yaw_rate, "yaw_rate")
    p = _finite_number(pitch_rate, "pitch_rate")
    for name, value in (("speed", s), ("climb_rate", c), ("yaw_rate", y), ("pitch_rate", p)):
        if value < 0.0:
            raise InputError(f"{name} must be >= 0 (direction is set by the primitive), got {value!r}")
    duration = _positive_duration(duration)
    zero = (0.0, 0.0, 0.0)
    candidates: list[tuple[bool, str, tuple[float, float, float], tuple[float, float, float]]] = [
        (s > 0, "forward", (s, 0.0, 0.0), zero),
        (c > 0, "climb", (0.0, 0.0, c), zero),
        (c > 0, "descend", (0.0, 0.0, -c), zero),
        (y > 0, "yaw_left", zero, (0.0, 0.0, y)),
        (y > 0, "yaw_right", zero, (0.0, 0.0, -y)),
        (s > 0 and y > 0, "forward_yaw_left", (s, 0.0, 0.0), (0.0, 0.0, y)),
        (s > 0 and y > 0, "forward_yaw_right", (s, 0.0, 0.0), (0.0, 0.0, -y)),
        (p > 0, "pitch_up", zero, (0.0, -p, 0.0)),
        (p > 0, "pitch_down", zero, (0.0, p, 0.0)),
    ]
    prims = tuple(MotionPrimitive(v, w, duration, name) for keep, name, v, w in candidates if keep)
    if not prims:
        raise InputError("all of speed, climb_rate, yaw_rate and pitch_rate are zero: no primitives")
    return prims


def _body_camera() -> np.ndarray:
    # Columns are the camera axes in body coordinates:
    # camera x = -body y, camera y = -body z, camera z = +body x.
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T.setflags(write=False)
    return T


#: Body-from-camera transform mounting the OpenCV optical frame (x right, y down,
#: z forward) at the body origin, looking along body +x.  Read-only.
T_BODY_CAMERA: np.ndarray = _body_camera()


def sensor_pose(T_world_body: ArrayLike, T_body_sensor: ArrayLike = T_BODY_CAMERA) -> np.ndarray:
    """World-from-sensor pose ``T_world_body @ T_body_sensor``.

    ``T_world_body`` may be one pose ``(4, 4)`` or a stack ``(..., 4, 4)``; both
    inputs are validated as rigid transforms.
    """
    T_wb = check_pose_batch(T_world_body, "T_world_body")
    T_bs = check_pose(T_body_sensor, "T_body_sensor")
    return T_wb @ T_bs


def in_place_turn(primitives: Sequence[MotionPrimitive], direction: float = 1.0) -> MotionPrimitive | None:
    """The first primitive that yaws without moving, left (``direction`` > 0) or right
    (< 0); None where there is none."""
    return next((p for p in primitives if p.length == 0.0 and direction * p.omega[2] > 0.0), None)


def full_turn(primitives: Sequence[MotionPrimitive]) -> list[MotionPrimitive]:
    """A full turn in place: the first primitive that yaws left without moving, repeated
    until it has turned 360 degrees (empty where there is none)."""
    turn = in_place_turn(primitives)
    if turn is None:
        return []
    return [turn] * int(math.ceil(2.0 * math.pi / (turn.omega[2] * turn.duration)))


def turn_about_vertical(T_world_body: ArrayLike, yaw: MotionPrimitive) -> MotionPrimitive:
    """The in-place turn ``yaw`` (a yaw about the body's z axis) made about the world's
    vertical instead, from ``T_world_body`` (world from body): the constant body twist
    ``omega = omega_z R^T e_z`` (eq. 2).  A rotation about world z leaves ``R^T e_z``
    unchanged, so the twist stays constant along it and a tilted camera keeps its tilt;
    ``yaw`` itself, from a tilted pose, would swing the camera's pitch between plus and
    minus the tilt.  From a level pose it is ``yaw``."""
    if yaw.length > 0.0 or yaw.omega[0] != 0.0 or yaw.omega[1] != 0.0:
        raise InputError(f"turn_about_vertical needs an in-place yaw, got primitive {yaw.name!r}")
    up_in_body = check_pose(T_world_body, "T_world_body")[2, :3]  # R^T e_z: world z in body axes
    return MotionPrimitive((0.0, 0.0, 0.0), tuple(yaw.omega[2] * up_in_body), yaw.duration, f"{yaw.name}_about_vertical")


def build_primitives(config: MotionConfig, planar: bool) -> tuple[MotionPrimitive, ...]:
    """The motion primitives U that ``config`` describes: differential drive for a planar
    run (Sec. VI), the SE(3) set otherwise."""
    try:
        if planar:
            return differential_drive_primitives(config.speeds, config.yaw_rates, config.duration)
        return se3_primitives(config.speed, config.climb_rate, config.yaw_rate, config.pitch_rate, config.duration)
    except ValueError as exc:
        raise ConfigError(f"motion: {exc}") from exc
