"""Tests for volexplore.robot: motion primitives (Sec. II, VI) and the camera mount."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from volexplore.errors import InputError
from volexplore.robot import (
    T_BODY_CAMERA,
    MotionPrimitive,
    differential_drive_primitives,
    se3_primitives,
    sensor_pose,
    turn_about_vertical,
)
from volexplore.se3 import check_pose, pose_from_xyz_yaw


def _arc(v: float, w: float, t: float) -> tuple[float, float, float]:
    """Analytic differential-drive arc from the origin facing +x: (x, y, yaw)."""
    if w == 0.0:
        return v * t, 0.0, 0.0
    return v / w * np.sin(w * t), v / w * (1.0 - np.cos(w * t)), w * t


@pytest.mark.parametrize("v,w", [(0.5, 0.8), (0.5, -0.8), (1.0, 0.0), (0.0, 1.2), (-0.3, 0.4), (0.7, 3.0)])
def test_differential_drive_end_pose_is_analytic_arc(v: float, w: float) -> None:
    t = 1.5
    prim = MotionPrimitive((v, 0.0, 0.0), (0.0, 0.0, w), t)
    T = prim.end_pose(np.eye(4))
    x, y, yaw = _arc(v, w, t)
    np.testing.assert_allclose(T, pose_from_xyz_yaw(x, y, 0.0, yaw), atol=1e-12)


def test_end_pose_from_a_general_start_pose() -> None:
    v, w, t = 0.6, -0.5, 2.0
    T0 = pose_from_xyz_yaw(3.0, -1.0, 0.4, 0.9)
    x, y, yaw = _arc(v, w, t)
    expected = T0 @ pose_from_xyz_yaw(x, y, 0.0, yaw)
    np.testing.assert_allclose(MotionPrimitive((v, 0, 0), (0, 0, w), t).end_pose(T0), expected, atol=1e-12)


@pytest.mark.parametrize("w", [0.9, 0.0])
def test_poses_lie_on_the_arc_and_end_at_end_pose(w: float) -> None:
    v, duration, num = 0.8, 2.0, 10
    prim = MotionPrimitive((v, 0.0, 0.0), (0.0, 0.0, w), duration)
    poses = prim.poses(np.eye(4), num)
    assert poses.shape == (num, 4, 4)
    for k in range(1, num + 1):
        x, y, yaw = _arc(v, w, duration * k / num)
        np.testing.assert_allclose(poses[k - 1], pose_from_xyz_yaw(x, y, 0.0, yaw), atol=1e-12)
    np.testing.assert_allclose(poses[-1], prim.end_pose(np.eye(4)), atol=1e-14)
    np.testing.assert_allclose(prim.poses(np.eye(4), 1)[0], prim.end_pose(np.eye(4)), atol=1e-14)


def test_poses_rejects_bad_num() -> None:
    prim = MotionPrimitive((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(InputError, match="num"):
            prim.poses(np.eye(4), bad)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="T_world_body"):
        prim.end_pose(np.diag([1.0, 1.0, -1.0, 1.0]))


def test_length_and_twist() -> None:
    prim = MotionPrimitive((3.0, 0.0, 4.0), (0.0, 0.1, 0.0), 2.0, "x")
    assert prim.length == pytest.approx(10.0)
    np.testing.assert_array_equal(prim.twist, [3.0, 0.0, 4.0, 0.0, 0.1, 0.0])
    assert MotionPrimitive((0, 0, 0), (0, 0, 1.0), 1.0).length == 0.0


def test_primitive_is_frozen_hashable_and_normalised() -> None:
    prim = MotionPrimitive(np.array([1, 0, 0]), [0, 0, 1], 2)  # type: ignore[arg-type]
    assert prim.v == (1.0, 0.0, 0.0) and isinstance(prim.v, tuple)
    assert prim.omega == (0.0, 0.0, 1.0)
    assert isinstance(prim.duration, float)
    assert hash(prim) == hash(MotionPrimitive((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), 2.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        prim.duration = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(v=(1.0, 0.0), omega=(0.0, 0.0, 0.0), duration=1.0), "v"),
        (dict(v=(np.nan, 0.0, 0.0), omega=(0.0, 0.0, 0.0), duration=1.0), "v"),
        (dict(v=(1.0, 0.0, 0.0), omega=(0.0, np.inf, 0.0), duration=1.0), "omega"),
        (dict(v=(1.0, 0.0, 0.0), omega=("a", 0.0, 0.0), duration=1.0), "omega"),
        (dict(v=(1.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), duration=0.0), "duration"),
        (dict(v=(1.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), duration=-1.0), "duration"),
        (dict(v=(1.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), duration=np.nan), "duration"),
        (dict(v=(1.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), duration=1.0, name=3), "name"),
    ],
)
def test_invalid_primitive_raises(kwargs: dict, field: str) -> None:
    with pytest.raises(InputError, match=field):
        MotionPrimitive(**kwargs)


def test_differential_drive_set_sizes_and_names() -> None:
    prims = differential_drive_primitives([0.0, 0.5], [-0.8, 0.0, 0.8], 1.0)
    assert len(prims) == 5  # 2 x 3 minus the (0, 0) no-op
    names = [p.name for p in prims]
    assert names == ["v0.00_w-0.80", "v0.00_w0.80", "v0.50_w-0.80", "v0.50_w0.00", "v0.50_w0.80"]
    for p in prims:
        assert p.v[1:] == (0.0, 0.0) and p.omega[:2] == (0.0, 0.0)
        assert p.duration == 1.0
    assert len(differential_drive_primitives([0.2, 0.4, 0.6], [-1.0, 0.0, 1.0], 2.0)) == 9


def test_differential_drive_rejects_bad_input() -> None:
    with pytest.raises(InputError, match="duration"):
        differential_drive_primitives([0.5], [0.0], 0.0)
    with pytest.raises(InputError, match="speeds"):
        differential_drive_primitives([np.nan], [0.0], 1.0)
    with pytest.raises(InputError, match="yaw_rates"):
        differential_drive_primitives([0.5], [np.inf], 1.0)
    with pytest.raises(InputError, match="no motion primitive"):
        differential_drive_primitives([0.0], [0.0], 1.0)


def test_se3_primitive_set() -> None:
    prims = se3_primitives(speed=1.0, climb_rate=0.5, yaw_rate=0.7, pitch_rate=0.3, duration=1.0)
    by_name = {p.name: p for p in prims}
    assert list(by_name) == [
        "forward", "climb", "descend", "yaw_left", "yaw_right",
        "forward_yaw_left", "forward_yaw_right", "pitch_up", "pitch_down",
    ]  # fmt: skip
    assert by_name["forward"].v == (1.0, 0.0, 0.0)
    assert by_name["climb"].v == (0.0, 0.0, 0.5) and by_name["descend"].v == (0.0, 0.0, -0.5)
    assert by_name["yaw_left"].omega == (0.0, 0.0, 0.7)
    assert by_name["forward_yaw_right"].v == (1.0, 0.0, 0.0)
    assert by_name["forward_yaw_right"].omega == (0.0, 0.0, -0.7)
    # pitch_up raises the nose: body +x gains a world +z component.
    nose = by_name["pitch_up"].end_pose(np.eye(4))[:3, 0]
    assert nose[2] > 0.0
    assert by_name["pitch_down"].end_pose(np.eye(4))[2, 0] < 0.0
    # climbing from a yawed start goes straight up; yaw_left turns counter-clockwise.
    assert by_name["climb"].end_pose(pose_from_xyz_yaw(0, 0, 1, 0.3))[2, 3] == pytest.approx(1.5)
    assert by_name["yaw_left"].end_pose(np.eye(4))[1, 0] > 0.0


def test_se3_primitives_skip_zero_rates() -> None:
    names = [p.name for p in se3_primitives(1.0, 0.5, 0.7, 0.0, 1.0)]
    assert len(names) == 7 and not any(n.startswith("pitch") for n in names)
    names = [p.name for p in se3_primitives(1.0, 0.0, 0.0, 0.0, 1.0)]
    assert names == ["forward"]
    names = [p.name for p in se3_primitives(0.0, 0.0, 0.7, 0.0, 1.0)]
    assert names == ["yaw_left", "yaw_right"]
    with pytest.raises(InputError, match="zero"):
        se3_primitives(0.0, 0.0, 0.0, 0.0, 1.0)
    with pytest.raises(InputError, match="climb_rate"):
        se3_primitives(1.0, -0.5, 0.0, 0.0, 1.0)
    with pytest.raises(InputError, match="duration"):
        se3_primitives(1.0, 0.5, 0.0, 0.0, -1.0)


def test_body_camera_mount() -> None:
    check_pose(T_BODY_CAMERA)  # proper rigid transform, det +1
    R = T_BODY_CAMERA[:3, :3]
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_array_equal(R @ [0, 0, 1], [1, 0, 0])  # camera +z -> body +x (forward)
    np.testing.assert_array_equal(R @ [1, 0, 0], [0, -1, 0])  # camera +x -> body -y (right)
    np.testing.assert_array_equal(R @ [0, 1, 0], [0, 0, -1])  # camera +y -> body -z (down)
    np.testing.assert_array_equal(T_BODY_CAMERA[:3, 3], 0.0)
    with pytest.raises(ValueError):
        T_BODY_CAMERA[0, 0] = 2.0  # read-only constant


def test_sensor_pose() -> None:
    T_wb = pose_from_xyz_yaw(1.0, 2.0, 0.3, np.pi / 2)
    T_ws = sensor_pose(T_wb)
    np.testing.assert_allclose(T_ws[:3, 2], [0.0, 1.0, 0.0], atol=1e-15)  # optical axis = body forward
    np.testing.assert_array_equal(T_ws[:3, 3], [1.0, 2.0, 0.3])
    stack = sensor_pose(np.stack([T_wb, np.eye(4)]))
    assert stack.shape == (2, 4, 4)
    np.testing.assert_allclose(stack[0], T_ws)
    np.testing.assert_allclose(stack[1], T_BODY_CAMERA)
    with pytest.raises(InputError, match="T_world_body"):
        sensor_pose(np.full((4, 4), np.nan))
    with pytest.raises(InputError, match="T_body_sensor"):
        sensor_pose(T_wb, np.eye(3))


def _camera_elevation_deg(T_world_body: np.ndarray) -> float:
    """Elevation of the camera's optical axis (body +x) above the horizontal."""
    x = T_world_body[:3, 0]
    return float(np.degrees(np.arcsin(np.clip(x[2], -1.0, 1.0))))


def test_a_turn_about_the_vertical_keeps_the_tilt_and_turns_the_heading() -> None:
    # eq. (2): the constant body twist omega = omega_z R^T e_z, from a pose tilted 40 degrees
    # nose up; a plain yaw about the body's z swings the pitch from +40 to -40 degrees.
    yaw = MotionPrimitive((0.0, 0.0, 0.0), (0.0, 0.0, 0.8), 1.0, "yaw_left")
    tilt = MotionPrimitive((0.0, 0.0, 0.0), (0.0, -np.radians(40.0), 0.0), 1.0, "pitch_up")
    T0 = tilt.end_pose(pose_from_xyz_yaw(1.0, 2.0, 1.5, 0.3))
    assert _camera_elevation_deg(T0) == pytest.approx(40.0)
    turn = turn_about_vertical(T0, yaw)
    assert np.linalg.norm(turn.omega) == pytest.approx(0.8) and turn.length == 0.0
    poses = turn.poses(T0, 8)
    for k, T in enumerate(poses, start=1):
        assert _camera_elevation_deg(T) == pytest.approx(40.0, abs=1e-9)
        heading = np.arctan2(T[1, 0], T[0, 0])
        assert np.angle(np.exp(1j * (heading - 0.3 - 0.8 * k / 8))) == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(T[:3, 3], T0[:3, 3])
    # the body's own yaw does not keep the tilt: after a quarter turn the camera is level
    quarter = MotionPrimitive((0.0, 0.0, 0.0), (0.0, 0.0, np.pi / 2), 1.0, "yaw_left")
    assert _camera_elevation_deg(quarter.end_pose(T0)) == pytest.approx(0.0, abs=1e-9)
    assert _camera_elevation_deg(turn_about_vertical(T0, quarter).end_pose(T0)) == pytest.approx(40.0)
    # from a level pose it is the yaw itself
    level = turn_about_vertical(pose_from_xyz_yaw(0.0, 0.0, 1.0, 1.0), yaw)
    np.testing.assert_allclose(level.omega, yaw.omega, atol=1e-15)
    with pytest.raises(InputError, match="in-place yaw"):
        turn_about_vertical(T0, tilt)
