"""Full 3D SE(3) exploration of mesh scenes: a short run on a small generated scene
(floor at z = 0, no ceiling) in the default suite, and the default office run (slow)."""

import json

import numpy as np
import open3d as o3d
import pytest

from volexplore.cli import main
from volexplore.report import read_recording


def _box(lo, hi):
    box = o3d.geometry.TriangleMesh.create_box(*(np.subtract(hi, lo)))
    box.translate(lo)
    return box


def two_rooms(path):
    """Two 3 x 4 m rooms joined by a 1 m door, 2 m walls, a crate in the first room;
    the floor's top is z = 0 and there is no ceiling."""
    parts = [_box((0, 0, -0.1), (6, 4, 0)),  # floor
             _box((0, -0.1, 0), (6, 0, 2)), _box((0, 4, 0), (6, 4.1, 2)),  # long walls
             _box((-0.1, 0, 0), (0, 4, 2)), _box((6, 0, 0), (6.1, 4, 2)),  # end walls
             _box((2.95, 0, 0), (3.05, 1.5, 2)), _box((2.95, 2.5, 0), (3.05, 4, 2)),  # partition with a door
             _box((0.8, 2.6, 0), (1.4, 3.2, 0.8))]  # a crate
    mesh = parts[0]
    for p in parts[1:]:
        mesh += p
    o3d.io.write_triangle_mesh(str(path), mesh)
    return path


SMALL = """
[sensor]
kind = "camera"
width = 160
height = 120
planning_scale = 0.25
[planner]
horizon = 2
max_horizon = 3
"""


def _seen_directions(poses, hfov_deg, vfov_deg, directions):
    """Which unit directions (N, 3), world frame from the camera's centre, lie inside the
    camera's field of view at one of ``poses`` (world from body)."""
    from volexplore.robot import T_BODY_CAMERA

    tx, ty = np.tan(np.radians(hfov_deg / 2)), np.tan(np.radians(vfov_deg / 2))
    seen = np.zeros(len(directions), dtype=bool)
    for T in poses:
        d = directions @ (T @ T_BODY_CAMERA)[:3, :3]  # camera from world (RDF), row vectors
        seen |= (d[:, 2] > 0) & (np.abs(d[:, 0]) <= tx * d[:, 2]) & (np.abs(d[:, 1]) <= ty * d[:, 2])
    return seen


def test_the_look_around_sees_every_heading_from_minus_60_to_plus_60_degrees_of_elevation():
    """The start's look-around (Agent.look_around): full turns at three tilts, the tilted
    ones about the world's vertical, so that every heading is seen between -62 and +62
    degrees of elevation (45 degree vertical field of view, tilts of 40 degrees).  The
    primitives' own yaw, tilted, swings the pitch (eq. 2) and leaves directions unseen."""
    from volexplore.agent import Agent
    from volexplore.config import Config
    from volexplore.robot import full_turn
    from volexplore.se3 import pose_from_xyz_yaw
    from volexplore.sensors import build_sensor

    config = Config().for_mode(planar=False)
    sensor = build_sensor(config.sensor, planar=False)
    agent = Agent(config, sensor, (np.zeros(3), np.full(3, 10.0)), planar=False)
    T0 = pose_from_xyz_yaw(5.0, 5.0, 1.0, 0.7)
    sequence = agent.look_around(T0)
    assert len(sequence) == 32 and all(p.length == 0.0 for p in sequence)
    poses = [T0]
    for primitive in sequence:
        poses.append(primitive.end_pose(poses[-1]))
    elevation = np.degrees(np.arcsin([T[2, 0] for T in poses]))  # camera axis = body +x
    np.testing.assert_allclose(poses[-1][:3, :3] @ poses[-1][:3, :3].T, np.eye(3), atol=1e-12)
    assert abs(elevation[-1]) < 1e-9  # level again at the end
    turning = [k for k, p in enumerate(sequence, start=1) if "yaw" in p.name]
    assert len(turning) == 3 * len(full_turn(agent.primitives))
    assert sorted({round(e, 6) for e in elevation[turning]}) == pytest.approx([-40.1070, 0.0, 40.1070], abs=1e-3)
    az, el = np.meshgrid(np.radians(np.arange(0, 360, 3)), np.radians(np.arange(-60, 61, 3)))
    directions = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    assert _seen_directions(poses, config.sensor.hfov_deg, config.sensor.vfov_deg, directions).all()
    # the same stages with the body's own yaw: the tilted turns swing the pitch
    by_name = {p.name: p for p in agent.primitives}
    turn = full_turn(agent.primitives)
    up, down = by_name["pitch_up"], by_name["pitch_down"]
    plain = [up, up] + turn + [down, down] + turn + [down, down] + turn + [up, up]
    cone = [T0]
    for primitive in plain:
        cone.append(primitive.end_pose(cone[-1]))
    assert not _seen_directions(cone, config.sensor.hfov_deg, config.sensor.vfov_deg, directions).all()


@pytest.mark.parametrize("given", [False, True], ids=["derived-bounds-and-start", "toml-bounds-and-start"])
def test_short_3d_exploration_of_a_mesh_file(tmp_path, given):
    scene = two_rooms(tmp_path / "rooms.ply")
    config = tmp_path / "run.toml"
    extra = "\n[explore]\nbounds_min = [0.0, 0.0, 0.0]\nbounds_max = [6.0, 4.0, 2.0]\nstart = [1.5, 1.2, 0.6, 0.5]\n"
    config.write_text(SMALL + (extra if given else ""))
    rrd, summary, mesh = tmp_path / "run.rrd", tmp_path / "run.json", tmp_path / "map.ply"
    assert main(["explore", str(scene), "--config", str(config), "--steps", "40", "--record", str(rrd),
                 "--summary", str(summary), "--save-mesh", str(mesh), "--quiet"]) == 0
    data = json.loads(summary.read_text())
    assert data["mode"] == "3d" and data["steps"] == 40 and data["look_around_steps"] <= 32
    # Entropy (a sum of 1/2 log(2 pi e sigma^2) over TSDF cells, negative for cm-level
    # variances) falls as the map grows and sharpens; coverage rises.
    assert data["entropy"][-1] < data["entropy"][0]
    assert data["coverage_per_step"][-1] > data["coverage_per_step"][0] > 0
    assert len(data["unreachable_per_step"]) == 41
    # The robot moved, only through space the map knew free (ground-truth clearance).
    assert data["path_length_m"] > 0.5
    assert data["min_clearance_m"] >= 0.2
    # Reconstruction quality and memory at the end, and in the recording.
    assert 0 < data["accuracy_m"] < 0.025 and 0 < data["completeness"] <= 1
    assert data["map_bytes"] == data["map_blocks"] * 512 * 9 and data["seen_volume_m3"] > 1
    rec = read_recording(rrd)
    for name in ("accuracy_m", "completeness", "map_bytes", "seen_volume_m3"):
        assert name in rec.metrics
    # The count the unreachable stop uses: the same per step in the recording as in the summary.
    unreachable = rec.series("unreachable_steps")
    assert unreachable.step.tolist() == list(range(41))  # the start (step 0) too
    assert unreachable.values.tolist() == data["unreachable_per_step"]
    assert len(o3d.io.read_triangle_mesh(str(mesh)).triangles) > 100
    if given:
        start = np.array(data["trajectory"][0]).reshape(4, 4)
        assert abs(start[0, 3] - 1.5) < 0.2 and abs(start[1, 3] - 1.2) < 0.2


def test_short_3d_exploration_of_a_furnished_room_off_the_voxel_planes(tmp_path):
    """The generated furnished room (floor at z = 0.19 m, a 0.7 m door, a thin pole, no
    ceiling), bounds and start derived: the robot looks around, moves, keeps its radius from
    every surface (ground truth), and the map's surface is accurate."""
    config = tmp_path / "run.toml"
    config.write_text(SMALL)
    summary = tmp_path / "run.json"
    assert main(["explore", "furnished", "--config", str(config), "--steps", "70", "--summary", str(summary),
                 "--record", str(tmp_path / "run.rrd"), "--quiet"]) == 0
    data = json.loads(summary.read_text())
    assert data["look_around_steps"] <= 32 and data["path_length_m"] > 0.5
    assert data["min_clearance_m"] >= 0.2
    assert 0 < data["accuracy_m"] < 0.01 and data["completeness"] > 0.3
    # Completeness within 1, 2.5, 5 and 10 cm, growing with the threshold; 10 cm is two voxels.
    within = [data[f"completeness_{mm}mm"] for mm in ("10", "25", "50", "100")]
    assert within == sorted(within) and within[-1] == data["completeness"]


def test_the_furnished_room_with_the_library_defaults_moves_after_its_look_around(tmp_path):
    """`volexplore explore furnished` (640 x 480 camera, no ceiling, library defaults): with
    the look-around's tilted turns about the body's own z axis no translation was ever
    admissible (0.0 m of path in 117 steps, seeds 0 and 2); about the world's vertical the
    robot moves after its 32 look-around steps."""
    summary = tmp_path / "run.json"
    assert main(["explore", "furnished", "--steps", "45", "--summary", str(summary),
                 "--record", str(tmp_path / "run.rrd"), "--quiet"]) == 0
    data = json.loads(summary.read_text())
    assert data["look_around_steps"] == 32 and data["path_length_m"] > 1.0
    assert data["min_clearance_m"] >= 0.2


@pytest.mark.slow
def test_default_office_run_meets_the_quality_targets(tmp_path):
    """The README's main command: the default office run (about 10 minutes)."""
    summary = tmp_path / "office.json"
    assert main(["explore", "office", "--summary", str(summary), "--quiet"]) == 0
    data = json.loads(summary.read_text())
    assert data["completeness"] >= 0.80
    assert data["accuracy_m"] <= 0.5 * 0.05
    assert data["wall_time_s"] <= 15 * 60
