"""Tests of volexplore.scene: ROS map conventions, extrusion, depth rendering, builtins."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from PIL import Image

from volexplore.errors import InputError, SceneError
from volexplore.scene import (
    BUILTIN_SCENES,
    SCENES_DIR,
    OccupancyMap,
    Scene,
    extrude_occupancy,
    hallway_map,
    load_mesh,
    load_ros_map,
    parse_map_yaml,
    random_circles_map,
)
from volexplore.sensors import KINECT_NOISE_COEFF, PinholeCamera, RowSensor

GOOD_YAML = {
    "image": "map.pgm",
    "resolution": "0.1",
    "origin": "[1.0, 2.0, 0.0]",
    "negate": "0",
    "occupied_thresh": "0.65",
    "free_thresh": "0.196",
}


def write_map(tmp_path: Path, pixels: np.ndarray | None, image: str | None = "map.pgm", **fields: str) -> Path:
    """Write ``pixels`` to ``image`` and a ROS map YAML naming it (GOOD_YAML overridden by
    ``fields``; a None value, ``image`` included, drops the key)."""
    if pixels is not None:
        Image.fromarray(pixels).save(tmp_path / (image or "map.pgm"))
    meta = {**GOOD_YAML, "image": image, **fields}
    text = "# test map\n" + "".join(f"{k}: {v}\n" for k, v in meta.items() if v is not None)
    path = tmp_path / "map.yaml"
    path.write_text(text)
    return path


def pattern() -> np.ndarray:
    """3 x 4 image: black (occupied) at image row 0 col 0, mid grey (unknown) at row 1 col 2."""
    img = np.full((3, 4), 254, dtype=np.uint8)
    img[0, 0] = 0
    img[1, 2] = 128  # p = 127/255 = 0.498: between the thresholds
    return img


def plane_mesh(z: float, half: float = 50.0) -> o3d.geometry.TriangleMesh:
    """The square |x|, |y| <= half at height z."""
    mesh = o3d.geometry.TriangleMesh()
    mesh.vertices = o3d.utility.Vector3dVector(
        np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]]))
    mesh.triangles = o3d.utility.Vector3iVector(np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32))
    return mesh


def horizontal_pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """World-from-camera pose of a camera looking horizontally along world yaw (camera y down)."""
    forward = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    right = np.cross(down, forward)
    T = np.eye(4)
    T[:3, :3] = np.stack([right, down, forward], axis=1)
    T[:3, 3] = [x, y, z]
    return T


# --------------------------------------------------------------------------- ROS conventions


def test_ros_top_left_pixel_maps_to_top_left_cell(tmp_path: Path) -> None:
    occ = load_ros_map(write_map(tmp_path, pattern()))
    rows, cols = occ.shape
    assert (rows, cols) == (3, 4)
    assert occ.resolution == 0.1 and occ.origin == (1.0, 2.0, 0.0)
    # image row 0 is the top of the map -> stored row rows-1
    assert occ.occupied[rows - 1, 0]
    x, y = 1.0 + 0.5 * 0.1, 2.0 + (rows - 0.5) * 0.1
    np.testing.assert_allclose(occ.cell_centers()[rows - 1, 0], [x, y])
    assert occ.world_to_cell(np.array([[x, y]])).tolist() == [[rows - 1, 0]]
    assert occ.is_occupied(np.array([[x, y], [1.35, 2.05]])).tolist() == [True, False]
    # the unknown pixel (image row 1, col 2) counts as occupied by default
    assert occ.unknown.sum() == 1 and occ.unknown[1, 2] and occ.occupied[1, 2]
    assert occ.occupied.sum() == 2


def test_ros_unknown_can_be_free(tmp_path: Path) -> None:
    occ = load_ros_map(write_map(tmp_path, pattern()), unknown_is_occupied=False)
    assert occ.occupied.sum() == 1 and not occ.occupied[1, 2] and occ.unknown[1, 2]
    assert occ.free.sum() == 11


def test_ros_outside_map_is_occupied(tmp_path: Path) -> None:
    occ = load_ros_map(write_map(tmp_path, pattern()))
    pts = np.array([[0.99, 2.1], [1.41, 2.1], [1.2, 1.99], [1.2, 2.31]])
    assert occ.is_occupied(pts).all()


def test_ros_negate(tmp_path: Path) -> None:
    occ = load_ros_map(write_map(tmp_path, pattern(), negate="1"))
    # with negate, p = value / 255: black is free, 254 is occupied, 128 stays unknown
    assert not occ.occupied[2, 0]
    assert occ.occupied.sum() == 12 - 1
    assert occ.unknown[1, 2]


@pytest.mark.parametrize("occ_t, free_t, expect", [
    ("0.65", "0.196", "unknown"), ("0.4", "0.196", "occupied"), ("0.9", "0.6", "free")])
def test_ros_thresholds(tmp_path: Path, occ_t: str, free_t: str, expect: str) -> None:
    occ = load_ros_map(write_map(tmp_path, pattern(), occupied_thresh=occ_t, free_thresh=free_t),
                       unknown_is_occupied=False)
    cell = (1, 2)  # the grey pixel, p = 0.498
    got = "unknown" if occ.unknown[cell] else ("occupied" if occ.occupied[cell] else "free")
    assert got == expect


def test_ros_png_rgb_uses_channel_mean(tmp_path: Path) -> None:
    img = np.full((2, 2, 4), 254, dtype=np.uint8)
    img[..., 3] = 255
    img[0, 1] = [255, 255, 0, 0]  # mean 170 -> p = 0.333: unknown (luma would say free); alpha ignored
    img[1, 0] = [0, 0, 0, 255]
    occ = load_ros_map(write_map(tmp_path, img, image="map.png"), unknown_is_occupied=False)
    assert occ.unknown[1, 1] and occ.unknown.sum() == 1
    assert occ.occupied[0, 0] and occ.occupied.sum() == 1


def test_ros_scale_and_raw_modes(tmp_path: Path) -> None:
    img = np.array([[0, 100, 160, 254]], dtype=np.uint8)  # p = 1, 0.61, 0.37, 0.004
    occ = load_ros_map(write_map(tmp_path, img, mode="scale"), unknown_is_occupied=False)
    assert occ.occupied[0].tolist() == [True, True, False, False] and not occ.unknown.any()
    raw = np.array([[0, 100, 50, 255]], dtype=np.uint8)  # ROS values 0, 100, 50, -1
    occ = load_ros_map(write_map(tmp_path, raw, mode="raw"), unknown_is_occupied=False)
    assert occ.occupied[0].tolist() == [False, True, False, False]
    assert occ.unknown[0].tolist() == [False, False, True, True]


def test_yaml_subset_parser() -> None:
    meta = parse_map_yaml("---\nimage: 'a b.png'  # comment\nname: \"x#y\"\norigin: [-1, 2.5e0, .5]\n"
                          "negate: 0\nflag: true\nplain: some/path.pgm\n")
    assert meta == {"image": "a b.png", "name": "x#y", "origin": [-1, 2.5, 0.5], "negate": 0,
                    "flag": True, "plain": "some/path.pgm"}


# --------------------------------------------------------------------------- bad map inputs


@pytest.mark.parametrize("field", ["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"])
def test_ros_missing_field(tmp_path: Path, field: str) -> None:
    path = write_map(tmp_path, pattern(), **({"image": None} if field == "image" else {field: None}))
    with pytest.raises(SceneError, match=f"map.yaml.*missing required field '{field}'"):
        load_ros_map(path)


@pytest.mark.parametrize("field, value, problem", [
    ("resolution", "abc", "'resolution' must be a positive number"),
    ("resolution", "-0.05", "'resolution' must be a positive number"),
    ("resolution", "0", "'resolution' must be a positive number"),
    ("origin", "[1.0, 2.0]", "'origin' must be a list of 3"),
    ("origin", "zero", "'origin' must be a list of 3"),
    ("origin", "[0.0, 0.0, 0.5]", "yaw.*not supported"),
    ("negate", "2", "'negate' must be 0 or 1"),
    ("occupied_thresh", "1.5", r"'occupied_thresh' must be a number in \[0, 1\]"),
    ("free_thresh", "-0.1", r"'free_thresh' must be a number in \[0, 1\]"),
    ("free_thresh", "0.7", "'free_thresh' .* must be smaller than 'occupied_thresh'"),
    ("mode", "fancy", "'mode' must be one of"),
])
def test_ros_bad_field(tmp_path: Path, field: str, value: str, problem: str) -> None:
    path = write_map(tmp_path, pattern(), **{field: value})
    with pytest.raises(SceneError, match=f"map.yaml.*{problem}"):
        load_ros_map(path)


def test_ros_image_missing_or_corrupt(tmp_path: Path) -> None:
    path = write_map(tmp_path, None, image="nothere.pgm")
    with pytest.raises(SceneError, match="'image'.*nothere.pgm does not exist"):
        load_ros_map(path)
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n this is not a png")
    path = write_map(tmp_path, None, image="bad.png")
    with pytest.raises(SceneError, match="'image'.*cannot read image.*bad.png"):
        load_ros_map(path)


@pytest.mark.parametrize("text, problem", [
    ("image: map.pgm\n  resolution: 0.1\n", "indented"),
    ("image map.pgm\n", "expected 'key: value'"),
    ("origin: [0, [1, 2], 0]\n", "nested list"),
    ("image: map.pgm\nimage: other.pgm\n", "duplicate key"),
    ("origin:\n  - 0\n", "no value"),
    ("image: 'map.pgm\n", "badly quoted"),
    ("meta: {a: 1}\n", "unsupported YAML"),
])
def test_ros_yaml_not_parseable(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(SceneError, match=f"bad.yaml line .*{problem}"):
        load_ros_map(path)


def test_ros_yaml_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="nope.yaml does not exist"):
        load_ros_map(tmp_path / "nope.yaml")


# --------------------------------------------------------------------------- bad scene sources


def test_load_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="missing.ply does not exist"):
        Scene.load(tmp_path / "missing.ply")


def test_load_unknown_extension(tmp_path: Path) -> None:
    path = tmp_path / "scene.xyz"
    path.write_text("0 0 0\n")
    with pytest.raises(SceneError, match=r"scene.xyz: unknown extension '\.xyz'"):
        Scene.load(path)


def test_load_unknown_builtin() -> None:
    with pytest.raises(SceneError, match="unknown scene 'atlantis'.*intel, office, building, circles, hallway"):
        Scene.load("atlantis")


def test_load_corrupt_mesh(tmp_path: Path) -> None:
    path = tmp_path / "corrupt.ply"
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 10\ngarbage" + bytes(7))
    with pytest.raises(SceneError, match="corrupt.ply.*(empty|corrupt)"):
        Scene.load(path)
    path = tmp_path / "empty.obj"
    path.write_text("")
    with pytest.raises(SceneError, match="empty.obj.*empty"):
        load_mesh(path)


def test_load_mesh_without_triangles(tmp_path: Path) -> None:
    path = tmp_path / "points.ply"  # a point cloud: vertices, no faces
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                    "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(SceneError, match="points.ply.*no triangles"):
        Scene.load(path)


def test_load_mesh_with_nan_vertex(tmp_path: Path) -> None:
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(SceneError, match="nan.obj.*NaN"):
        Scene.load(path)
    mesh = plane_mesh(1.0)
    np.asarray(mesh.vertices)[0, 0] = np.inf
    with pytest.raises(SceneError, match="NaN or infinite"):
        Scene.from_mesh(mesh, "bad")


def test_load_mesh_file_roundtrip(tmp_path: Path) -> None:
    path = tmp_path / "plane.ply"
    o3d.io.write_triangle_mesh(str(path), plane_mesh(2.0))
    scene = Scene.load(path)
    assert scene.name == "plane" and not scene.is_2d and len(scene.mesh.triangles) == 2


# --------------------------------------------------------------------------- extrusion


def small_map() -> OccupancyMap:
    """6 x 8 cells of 0.5 m, origin (-1, 2): a 2 x 2-cell block at rows 2..3, cols 4..5."""
    occ = np.zeros((6, 8), dtype=bool)
    occ[2:4, 4:6] = True
    return OccupancyMap(occ, 0.5, (-1.0, 2.0, 0.0))


def test_extrusion_hits_wall_faces() -> None:
    scene = Scene.from_occupancy(small_map(), "small")
    h = scene.slice_height
    assert h == 0.5 and scene.wall_height == 1.0
    # block: x in [-1 + 4*0.5, -1 + 6*0.5] = [1, 2], y in [2 + 2*0.5, 2 + 4*0.5] = [3, 4]
    origins = np.array([[0.0, 3.5, h], [2.75, 3.5, h], [1.5, 2.25, h], [1.5, 4.75, h],
                        [0.0, 2.5, h], [0.0, 2.5, h]])
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0],
                     [-1, 0, 0], [0, 1, 0]], dtype=np.float64)
    # expected: block faces x=1, x=2, y=3, y=4, then the map border x=-1 and y=5
    expected = [1.0, 0.75, 0.75, 0.75, 1.0, 2.5]
    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    t = scene.raycasting_scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    np.testing.assert_allclose(t, expected, atol=1e-5)
    # above the walls nothing is hit
    up = np.array([[0.0, 3.5, 1.5, 1, 0, 0]], dtype=np.float32)
    assert np.isinf(scene.raycasting_scene.cast_rays(o3d.core.Tensor(up))["t_hit"].numpy()[0])
    np.testing.assert_allclose(scene.bounds[0], [-1, 2, 0])
    np.testing.assert_allclose(scene.bounds[1], [3, 5, 1])


def test_extrusion_distance_and_normals() -> None:
    occ = small_map()
    mesh = extrude_occupancy(occ, 1.0)
    mesh.compute_triangle_normals()
    v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    normals = np.asarray(mesh.triangle_normals)
    centres = v[t].mean(axis=1)
    side = np.abs(normals[:, 2]) < 0.5
    assert not occ.is_occupied(centres[side] + 0.01 * normals[side]).any()  # normals point to free space
    scene = Scene.from_occupancy(occ, "small")
    d = scene.distance(np.array([[0.0, 3.5, 0.5], [1.5, 4.5, 0.5], [2.5, 2.5, 0.5]]))
    np.testing.assert_allclose(d, [1.0, 0.5, 0.5], atol=1e-5)


def test_occupied_and_surface_samples_2d() -> None:
    scene = Scene.from_occupancy(small_map(), "small")
    assert scene.occupied(np.array([[1.5, 3.5, 0.5], [0.0, 3.5, 0.5], [10.0, 0.0, 0.5]])).tolist() == [
        True, False, True]
    pts = scene.sample_surface(500, seed=3)
    assert pts.shape == (500, 3) and np.all(pts[:, 2] == scene.slice_height)
    assert np.all(scene.distance(pts) < 1e-4)
    np.testing.assert_array_equal(pts, scene.sample_surface(500, seed=3))


# --------------------------------------------------------------------------- rendering


@pytest.fixture(scope="module")
def plane_scene() -> Scene:
    return Scene.from_mesh(plane_mesh(2.0), "plane")


def test_render_pinhole_gives_z_depth(plane_scene: Scene) -> None:
    cam = PinholeCamera.from_fov(64, 48, 90.0)
    depth = plane_scene.render_depth(cam, np.eye(4))
    assert depth.dtype == np.float32 and depth.shape == (48, 64)
    np.testing.assert_allclose(depth, 2.0, atol=1e-5)  # z-depth, not range (corners are at ~2.9 m range)
    # a camera 1 m off the plane, rolled about its axis: still z-depth 1 everywhere
    T = np.eye(4)
    c, s = math.cos(0.7), math.sin(0.7)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [3.0, -1.0, 1.0]
    np.testing.assert_allclose(plane_scene.render_depth(cam, T), 1.0, atol=1e-5)


def test_render_range_limits_and_misses(plane_scene: Scene) -> None:
    cam = PinholeCamera.from_fov(16, 12, 90.0, min_range=0.5, max_range=4.5)
    T = np.eye(4)
    T[2, 3] = 2.0 - 0.3  # plane 0.3 m away: below min_range
    assert np.isnan(plane_scene.render_depth(cam, T)).all()
    T[2, 3] = 2.0 - 5.0  # 5 m away: beyond max_range
    assert np.isnan(plane_scene.render_depth(cam, T)).all()
    T = np.diag([1.0, -1.0, -1.0, 1.0])  # looking away from the plane: misses
    assert np.isnan(plane_scene.render_depth(cam, T)).all()
    # a camera looking at the plane's edge: half the image misses
    T = np.eye(4)
    T[:3, 3] = [50.0, 0.0, 0.0]
    depth = plane_scene.render_depth(cam, T)
    assert np.isnan(depth[:, 8:]).all() and np.allclose(depth[:, :8], 2.0, atol=1e-5)


def test_row_sensor_rays_in_camera_xz_plane() -> None:
    # a strip only 2 cm tall in camera y: every ray of the row sensor must still hit it
    strip = o3d.geometry.TriangleMesh()
    strip.vertices = o3d.utility.Vector3dVector(
        np.array([[-20, -0.01, 3.0], [20, -0.01, 3.0], [20, 0.01, 3.0], [-20, 0.01, 3.0]]))
    strip.triangles = o3d.utility.Vector3iVector(np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32))
    sensor = RowSensor(101, 120.0)
    depth = Scene.from_mesh(strip, "strip").render_depth(sensor, np.eye(4))
    assert depth.shape == (101,)
    np.testing.assert_allclose(depth, 3.0, atol=1e-5)


def test_row_sensor_in_2d_scene() -> None:
    scene = Scene.from_occupancy(small_map(), "small")
    sensor = RowSensor(5, 10.0)
    depth = scene.render_depth(sensor, horizontal_pose(0.0, 3.5, scene.slice_height, 0.0))
    np.testing.assert_allclose(depth, 1.0, atol=1e-5)  # the block face x = 1 is fronto-parallel


def test_render_noise_statistics(plane_scene: Scene) -> None:
    cam = PinholeCamera.from_fov(200, 200, 60.0)
    clean = plane_scene.render_depth(cam, np.eye(4))
    noisy = plane_scene.render_depth(cam, np.eye(4), rng=np.random.default_rng(7))
    expected = KINECT_NOISE_COEFF * 2.0 ** 2  # eq. (23): sigma = 1.425e-3 z^2
    assert abs(np.std(noisy - clean) / expected - 1.0) < 0.05
    assert abs(np.mean(noisy - clean)) < 3 * expected / 200
    again = plane_scene.render_depth(cam, np.eye(4), rng=np.random.default_rng(7))
    np.testing.assert_array_equal(noisy, again)
    other = plane_scene.render_depth(cam, np.eye(4), rng=np.random.default_rng(8))
    assert not np.array_equal(noisy, other)
    np.testing.assert_array_equal(clean, plane_scene.render_depth(cam, np.eye(4)))


def test_render_batch_matches_single(plane_scene: Scene) -> None:
    cam = PinholeCamera.from_fov(20, 10, 70.0)
    poses = np.stack([np.eye(4)] * 3)
    poses[1, 2, 3] = 0.5
    poses[2, :3, :3] = np.diag([1.0, -1.0, -1.0])
    batch = plane_scene.render_depth_batch(cam, poses)
    assert batch.shape == (3, 10, 20)
    for k in range(3):
        np.testing.assert_array_equal(batch[k], plane_scene.render_depth(cam, poses[k]))
    assert plane_scene.render_depth_batch(cam, np.empty((0, 4, 4))).shape == (0, 10, 20)


@pytest.mark.parametrize("bad", [
    np.full((4, 4), np.nan),
    np.diag([2.0, 1.0, 1.0, 1.0]),
    np.diag([1.0, 1.0, -1.0, 1.0]),
    np.eye(3),
])
def test_render_bad_pose(plane_scene: Scene, bad: np.ndarray) -> None:
    cam = PinholeCamera.from_fov(4, 4, 60.0)
    with pytest.raises(InputError, match="T_world_sensor"):
        plane_scene.render_depth(cam, bad)
    with pytest.raises(InputError, match="poses"):
        plane_scene.render_depth_batch(cam, bad[None] if bad.shape == (4, 4) else bad)


def test_distance_and_occupied_3d(plane_scene: Scene) -> None:
    pts = np.array([[0.0, 0.0, 0.0], [1.0, -3.0, 2.5], [0.0, 0.0, 2.01]])
    np.testing.assert_allclose(plane_scene.distance(pts), [2.0, 0.5, 0.01], atol=1e-5)
    assert plane_scene.occupied(pts, tol=0.05).tolist() == [False, False, True]
    with pytest.raises(InputError, match="points"):
        plane_scene.distance(np.array([[0.0, np.nan, 1.0]]))
    samples = plane_scene.sample_surface(1000, seed=1)
    assert np.allclose(samples[:, 2], 2.0) and np.all(np.abs(samples[:, :2]) <= 50.0)
    # uniform over the area: both triangles get about half the samples
    assert abs(np.mean(samples[:, 0] > samples[:, 1]) - 0.5) < 0.06


# --------------------------------------------------------------------------- builtins and generators


def test_builtin_names() -> None:
    assert BUILTIN_SCENES == ("intel", "office", "building", "circles", "hallway", "furnished")
    assert (SCENES_DIR / "intel" / "intel.yaml").is_file()
    assert (SCENES_DIR / "office" / "willowgarage.ply").is_file()
    assert (SCENES_DIR / "building" / "explore.toml").is_file()


def test_builtin_intel() -> None:
    occ = load_ros_map(SCENES_DIR / "intel" / "intel.yaml", unknown_is_occupied=False)
    occupied, unknown = occ.occupied.sum(), occ.unknown.sum()
    assert (occupied, occ.free.sum() - unknown, unknown) == (20_517, 192_848, 123_034)
    scene = Scene.load("intel")
    assert scene.is_2d and scene.occupancy.occupied.sum() == 20_517 + 123_034
    np.testing.assert_allclose(scene.bounds[1], [28.95, 29.05, 1.0])
    T = scene.free_start(0.3)
    assert scene.distance(T[None, :3, 3])[0] >= 0.3 - 1e-4
    assert not scene.occupied(T[None, :3, 3])[0]


def test_builtin_office() -> None:
    scene = Scene.load("office")
    assert not scene.is_2d and scene.slice_height is None
    assert len(scene.mesh.triangles) == 13_839 and len(scene.mesh.vertices) == 21_831
    np.testing.assert_allclose(scene.bounds[0], [0.02, -3.79, 0.0], atol=0.006)
    np.testing.assert_allclose(scene.bounds[1], [58.64, 44.83, 2.84], atol=0.006)
    T = scene.free_start(0.4)
    np.testing.assert_array_equal(T[:3, :3], np.eye(3))
    assert T[2, 3] == 1.0 and scene.distance(T[None, :3, 3])[0] >= 0.4 - 1e-4


def test_circles_generator() -> None:
    a, b = random_circles_map(seed=0), random_circles_map(seed=0)
    np.testing.assert_array_equal(a.occupied, b.occupied)
    assert not np.array_equal(a.occupied, random_circles_map(seed=1).occupied)
    assert a.shape == (200, 200) and a.resolution == 0.05
    assert a.occupied[:2].all() and a.occupied[:, -2:].all()  # border wall, 2 cells
    # the centre keeps 0.6 m clearance
    scene = Scene.load("circles")
    assert scene.distance(np.array([[5.0, 5.0, 0.5]]))[0] >= 0.6 - 0.05
    T = scene.free_start(0.6)
    assert scene.distance(T[None, :3, 3])[0] >= 0.6 - 1e-4 and T[2, 3] == 0.5
    with pytest.raises(InputError, match="could not place"):
        random_circles_map(num_circles=200)


def test_hallway_generator() -> None:
    a, b = hallway_map(seed=0), hallway_map(seed=0)
    np.testing.assert_array_equal(a.occupied, b.occupied)
    assert not np.array_equal(a.occupied, hallway_map(seed=1).occupied)
    assert a.shape == (200, 280)
    scene = Scene.load("hallway")
    T = scene.free_start(0.6)
    assert scene.distance(T[None, :3, 3])[0] >= 0.6 - 1e-4
    # the free space is one connected hallway network
    from scipy import ndimage
    assert ndimage.label(a.free)[1] == 1
    with pytest.raises(SceneError, match="no free pose with clearance 2.0"):
        scene.free_start(2.0)


@settings(max_examples=25, deadline=None)
@given(grid=arrays(np.bool_, st.tuples(st.integers(2, 9), st.integers(2, 9))), data=st.data())
def test_extrusion_rays_match_grid(grid: np.ndarray, data: st.DataObject) -> None:
    """From every free cell centre, axis-aligned rays at slice height stop at the first
    occupied cell (or the map border), whatever the merging of faces did."""
    if grid.all():
        return
    res = data.draw(st.sampled_from([0.05, 0.1, 0.5]))
    occ = OccupancyMap(grid, res, (0.3, -1.2, 0.0))
    scene = Scene.from_occupancy(occ, "random")
    solid = np.pad(grid, 1, constant_values=True)
    iy, ix = np.nonzero(~grid)
    centres = occ.cell_centers()[iy, ix]
    rays, expected = [], []
    for d in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        steps = np.ones(iy.shape[0], dtype=int)
        while True:  # walk cells until a solid one (vectorised over the free cells)
            hit = solid[iy + 1 + d[1] * steps, ix + 1 + d[0] * steps]
            if hit.all():
                break
            steps = np.where(hit, steps, steps + 1)
        expected.append((steps - 0.5) * res)
        rays.append(np.concatenate([centres, np.full((iy.shape[0], 1), scene.slice_height),
                                    np.tile([d[0], d[1], 0.0], (iy.shape[0], 1))], axis=1))
    t = scene.raycasting_scene.cast_rays(o3d.core.Tensor(np.concatenate(rays).astype(np.float32)))
    np.testing.assert_allclose(t["t_hit"].numpy(), np.concatenate(expected), atol=1e-4)
