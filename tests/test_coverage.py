"""ObservableSet and coverage (evaluation ground truth) on hand-made scenes."""

import math

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

import volexplore as vx
from volexplore.coverage import ObservableSet, fibonacci_sphere
from volexplore.errors import InputError, MapFileError, VolexploreError
from volexplore.kernels.queries import near_tsdf
from volexplore.robot import sensor_pose
from volexplore.scene import OccupancyMap, Scene
from volexplore.se3 import pose_from_xyz_yaw
from volexplore.tsdf import VoxelState

RES = 0.05  # map resolution = voxel size
RADIUS = 0.2
RANGE = 4.5

# Room A: free cells ix 2..61, iy 2..41 (3 m x 2 m).  A 0.2 m wall (ix 62..65), then
# room B: free cells ix 66..85, iy 2..41 (1 m x 2 m), closed off; outer walls 2 cells.
A_X, A_Y = (2, 62), (2, 42)
B_X = (66, 86)
ROWS, COLS = 44, 88


def two_rooms(slit_cells: int = 0) -> Scene:
    occ = np.ones((ROWS, COLS), dtype=bool)
    occ[A_Y[0]:A_Y[1], A_X[0]:A_X[1]] = False
    occ[A_Y[0]:A_Y[1], B_X[0]:B_X[1]] = False
    if slit_cells:  # an opening in the separating wall, centred at y = 1.1 m
        occ[22 - slit_cells // 2:22 - slit_cells // 2 + slit_cells, A_X[1]:B_X[0]] = False
    return Scene.from_occupancy(OccupancyMap(occ, RES), "two_rooms")


START_2D = (1.6, 1.1, 0.5)


@pytest.fixture(scope="module")
def rooms():
    scene = two_rooms()
    obs = ObservableSet.compute(scene, start_xyz=START_2D, robot_radius=RADIUS, max_range=RANGE,
                                voxel_size=RES)
    return scene, obs


def test_fibonacci_sphere_is_unit_and_balanced():
    d = fibonacci_sphere(512)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert np.all(np.abs(d.mean(axis=0)) < 0.01)


def test_2d_reachable_positions_have_clearance_and_stay_in_room_a(rooms):
    scene, obs = rooms
    R = obs.reachable_positions
    assert R.shape[1] == 3 and np.all(R[:, 2] == pytest.approx(10 * RES))  # layer round(0.5 / 0.05)
    ix, iy = np.rint(R[:, 0] / RES).astype(int), np.rint(R[:, 1] / RES).astype(int)
    # Clearance >= 0.2 m from the walls of room A (inner faces at x = 0.1, 3.1; y = 0.1, 2.1):
    # voxel centres x = i * 0.05 with 0.3 <= x <= 2.9 and 0.3 <= y <= 1.9.
    assert ix.min() == 6 and ix.max() == 58 and iy.min() == 6 and iy.max() == 38
    assert len(R) == (58 - 6 + 1) * (38 - 6 + 1)
    assert 0 < len(obs.view_positions) <= len(R)


def test_2d_observable_set_is_the_free_cells_of_room_a(rooms):
    scene, obs = rooms
    v = obs.voxels
    assert obs.num_observable == len(v) and v.shape[1] == 3 and obs.layer == 10 and np.all(v[:, 2] == 10)
    # Voxel centre i * 0.05 lies on the edge between map cells i - 1 and i and is
    # assigned to cell i, so room A's free voxels are ix 2..61, iy 2..41: 60 x 40.
    in_a = (v[:, 0] >= A_X[0]) & (v[:, 0] < A_X[1]) & (v[:, 1] >= A_Y[0]) & (v[:, 1] < A_Y[1])
    assert np.all(in_a), "observable voxels outside room A (room B is closed off)"
    n_free = (A_X[1] - A_X[0]) * (A_Y[1] - A_Y[0])
    boundary = 2 * (A_X[1] - A_X[0]) + 2 * (A_Y[1] - A_Y[0]) - 4
    assert n_free - boundary <= obs.num_observable <= n_free
    # Interior (non-boundary) voxels of a convex room are all seen.
    inner = (v[:, 0] > A_X[0]) & (v[:, 0] < A_X[1] - 1) & (v[:, 1] > A_Y[0]) & (v[:, 1] < A_Y[1] - 1)
    assert np.count_nonzero(inner) == (A_X[1] - A_X[0] - 2) * (A_Y[1] - A_Y[0] - 2)
    assert not np.any(scene.occupied(obs.points))


def test_2d_closed_room_contributes_nothing_but_a_slit_lets_the_sensor_see_in():
    scene = two_rooms(slit_cells=6)  # 0.3 m opening: too narrow for a 0.4 m robot
    obs = ObservableSet.compute(scene, start_xyz=START_2D, robot_radius=RADIUS, max_range=RANGE,
                                voxel_size=RES)
    assert np.all(obs.reachable_positions[:, 0] < A_X[1] * RES)  # the robot cannot pass
    in_b = obs.voxels[:, 0] >= B_X[0]
    assert 0 < np.count_nonzero(in_b) < (B_X[1] - B_X[0]) * (A_Y[1] - A_Y[0])  # seen through the slit
    # A 0.5 m opening lets the robot in: then room B is fully observable.
    wide = ObservableSet.compute(two_rooms(slit_cells=10), start_xyz=START_2D, robot_radius=RADIUS,
                                 max_range=RANGE, voxel_size=RES)
    assert np.any(wide.reachable_positions[:, 0] > B_X[0] * RES)
    assert np.count_nonzero(wide.voxels[:, 0] >= B_X[0]) >= 0.9 * (B_X[1] - B_X[0]) * (A_Y[1] - A_Y[0])


def test_2d_bounds_restrict_the_set(rooms):
    scene, _ = rooms
    obs = ObservableSet.compute(scene, start_xyz=START_2D, robot_radius=RADIUS, max_range=RANGE,
                                voxel_size=RES, bounds=((0.0, 0.0, 0.0), (2.0, 3.0, 1.0)))
    assert obs.voxels[:, 0].max() <= 40 and obs.reachable_positions[:, 0].max() <= 2.0 + 1e-9
    assert obs.num_observable >= 0.9 * (40 - 2 + 1) * 40


def test_2d_coverage_rises_to_full_with_a_360_degree_turn(rooms):
    scene, obs = rooms
    sensor = vx.RowSensor(181, 58.0, min_range=0.5, max_range=RANGE)
    tsdf = vx.GaussianTSDF(RES, trunc_pos=0.3, slice_height=scene.slice_height)
    assert obs.coverage(tsdf) == 0.0
    values = []
    for yaw_deg in range(0, 360, 30):
        T = sensor_pose(pose_from_xyz_yaw(START_2D[0], START_2D[1], scene.slice_height, math.radians(yaw_deg)))
        tsdf.integrate(scene.render_depth(sensor, T), sensor, T)
        values.append(obs.coverage(tsdf))
    assert 0.05 < values[0] < 0.5
    assert all(b >= a for a, b in zip(values, values[1:]))
    assert values[-1] > 0.9
    mask = obs.observed_mask(tsdf)
    assert mask.shape == (obs.num_observable,) and mask.mean() == pytest.approx(values[-1])


def test_2d_coverage_checks_the_tsdf_layout(rooms):
    _, obs = rooms
    with pytest.raises(InputError, match="voxel_size"):
        obs.coverage(vx.GaussianTSDF(0.1, slice_height=0.5))
    with pytest.raises(InputError, match="slice"):
        obs.coverage(vx.GaussianTSDF(RES))
    with pytest.raises(InputError, match="GaussianTSDF"):
        obs.coverage("map")


def test_2d_start_in_collision_is_an_error():
    scene = two_rooms()
    with pytest.raises(VolexploreError, match="in collision"):
        ObservableSet.compute(scene, start_xyz=(0.05, 1.0, 0.5), robot_radius=RADIUS, max_range=RANGE,
                              voxel_size=RES)  # inside the outer wall
    with pytest.raises(VolexploreError, match=r"clearance .* < robot_radius"):
        ObservableSet.compute(scene, start_xyz=(0.2, 1.0, 0.5), robot_radius=RADIUS, max_range=RANGE,
                              voxel_size=RES)  # free, 0.1 m from the wall
    with pytest.raises(VolexploreError, match="outside the bounds"):
        ObservableSet.compute(scene, start_xyz=START_2D, robot_radius=RADIUS, max_range=RANGE,
                              voxel_size=RES, bounds=((2.0, 0.0, 0.0), (3.0, 2.0, 1.0)))
    with pytest.raises(InputError, match="max_range"):
        ObservableSet.compute(scene, start_xyz=START_2D, robot_radius=RADIUS, max_range=0.0, voxel_size=RES)


def test_save_load_roundtrip(rooms, tmp_path):
    scene, obs = rooms
    path = obs.save(tmp_path / "obs")
    assert path.suffix == ".npz"
    back = ObservableSet.load(path)
    assert back.is_2d and back.layer == obs.layer and back.num_observable == obs.num_observable
    np.testing.assert_array_equal(back.voxels, obs.voxels)
    np.testing.assert_array_equal(back.reachable_positions, obs.reachable_positions)
    assert back.params == obs.params
    tsdf = vx.GaussianTSDF(RES, slice_height=scene.slice_height)
    tsdf.mark_free(np.array([START_2D]), 0.5)
    assert back.coverage(tsdf) == pytest.approx(obs.coverage(tsdf)) and obs.coverage(tsdf) > 0
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(MapFileError):
        ObservableSet.load(tmp_path / "bad.npz")
    with pytest.raises(MapFileError, match="does not exist"):
        ObservableSet.load(tmp_path / "missing.npz")


def test_compute_is_seeded(rooms):
    scene, obs = rooms
    again = ObservableSet.compute(scene, start_xyz=START_2D, robot_radius=RADIUS, max_range=RANGE,
                                  voxel_size=RES)
    np.testing.assert_array_equal(again.voxels, obs.voxels)
    np.testing.assert_array_equal(again.view_positions, obs.view_positions)


# --------------------------------------------------------------------------- 3D

BOX = (4.0, 3.0, 2.5)
VOX3 = 0.1
CENTRE = np.array(BOX) / 2


@pytest.fixture(scope="module")
def box_room():
    mesh = o3d.geometry.TriangleMesh.create_box(*BOX)  # closed box: the rays hit its inside
    scene = Scene.from_mesh(mesh, "box_room")
    obs = ObservableSet.compute(scene, start_xyz=CENTRE, robot_radius=0.3, max_range=RANGE,
                                voxel_size=VOX3, pose_spacing=0.2)
    return scene, obs


def test_3d_observable_surface_points_cover_the_walls(box_room):
    scene, obs = box_room
    assert not obs.is_2d and obs.layer is None
    pts = obs.surface_points
    assert np.all(scene.distance(pts) < 1e-3)
    keys = np.rint(pts / VOX3).astype(int)
    assert len(np.unique(keys, axis=0)) == len(pts)  # one point per voxel
    area = 2 * (BOX[0] * BOX[1] + BOX[0] * BOX[2] + BOX[1] * BOX[2])
    assert 0.8 * area / VOX3 ** 2 <= obs.num_observable <= 1.2 * area / VOX3 ** 2
    R = obs.reachable_positions
    assert np.all(scene.distance(R) >= 0.3 - 1e-6)
    assert R.min(axis=0) == pytest.approx([0.4, 0.4, 0.4]) and R.max(axis=0) == pytest.approx([3.6, 2.6, 2.2])


def cube_views(scene, camera, tsdf, centre, which=range(6)):
    """Integrate the six 90-degree cube-map views from ``centre``."""
    views = []
    for yaw in (0, 90, 180, 270):
        views.append(pose_from_xyz_yaw(*centre, math.radians(yaw)))
    for pitch in (90, -90):  # body x down / up
        T = pose_from_xyz_yaw(*centre, 0.0)
        c, s = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
        T[:3, :3] = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        views.append(T)
    for k in which:
        T = sensor_pose(views[k])
        tsdf.integrate(scene.render_depth(camera, T), camera, T)


def test_3d_coverage_of_a_box_room(box_room):
    scene, obs = box_room
    camera = vx.PinholeCamera.from_fov(64, 64, 90.0, 90.0, min_range=0.3, max_range=RANGE)
    tsdf = vx.GaussianTSDF(VOX3, trunc_pos=0.3)
    assert obs.coverage(tsdf) == 0.0
    cube_views(scene, camera, tsdf, CENTRE, which=[0])
    one = obs.coverage(tsdf)
    assert 0.05 < one < 0.4
    # The candidate-voxel search (its offsets trimmed to the reach, its block skip) equals a
    # KD-tree query over the TSDF voxel centres, at the default tolerance and others, on the
    # surface points and on points moved off them by up to half a voxel.
    centres = tsdf.voxels(state=VoxelState.TSDF)[0]
    d, _ = cKDTree(centres).query(obs.surface_points, distance_upper_bound=2 * VOX3 + 1e-9)
    np.testing.assert_array_equal(obs.observed_mask(tsdf), np.isfinite(d))
    moved = obs.surface_points + np.random.default_rng(0).uniform(-0.5, 0.5, obs.surface_points.shape) * VOX3
    for tol in (0.7 * VOX3, 1.5 * VOX3, 3.2 * VOX3):
        d, _ = cKDTree(centres).query(moved, distance_upper_bound=tol)
        near = near_tsdf(moved, tol, tsdf.view())
        assert 0 < near.sum() < near.size
        np.testing.assert_array_equal(near, np.isfinite(d))
    cube_views(scene, camera, tsdf, CENTRE, which=range(1, 6))
    full = obs.coverage(tsdf)
    assert full > 0.95 and full > one


def test_the_kept_answer_is_the_whole_maps_after_every_change(box_room, rooms, tmp_path):
    """``observed_mask`` keeps its answer and asks again only the unobserved elements near the
    blocks changed since (a voxel's state never goes back to unknown): after each view of the
    box room (3D, at two tolerances, on points moved off the surface) and of the two rooms
    (2D), the mask equals a fresh copy's, which asks the whole map, and in 3D a KD-tree query
    of the TSDF voxel centres.  A map that is not the kept one is asked in full."""
    scene, box_obs = box_room
    camera = vx.PinholeCamera.from_fov(48, 48, 90.0, 90.0, min_range=0.3, max_range=RANGE)
    rng = np.random.default_rng(1)
    obs = ObservableSet.load(box_obs.save(tmp_path / "box.npz"))  # a copy, its points moved
    obs.surface_points = obs.surface_points + rng.uniform(-0.5, 0.5, obs.surface_points.shape) * VOX3
    fresh = lambda o, t, **kw: ObservableSet.load(o.save(tmp_path / "obs.npz")).observed_mask(t, **kw)
    centres = CENTRE + rng.uniform(-0.5, 0.5, (6, 3))
    for tol in (None, 1.5 * VOX3):
        tsdf = vx.GaussianTSDF(VOX3, trunc_pos=0.3)
        for k in range(6):
            cube_views(scene, camera, tsdf, centres[k], which=[k])
            kept = obs.observed_mask(tsdf, tol)
            np.testing.assert_array_equal(kept, fresh(obs, tsdf, tolerance=tol))
            d, _ = cKDTree(tsdf.voxels(state=VoxelState.TSDF)[0]).query(
                obs.surface_points, distance_upper_bound=(tol or 2 * VOX3) + 1e-9)
            np.testing.assert_array_equal(kept, np.isfinite(d))
            assert 0 < kept.sum() < kept.size
    # Narrow views change a few blocks each: an element whose own block is not among them
    # is observed by a voxel of the next block.
    narrow = vx.PinholeCamera.from_fov(4, 4, 6.0, 6.0, min_range=0.3, max_range=RANGE)
    tsdf = vx.GaussianTSDF(VOX3, trunc_pos=0.3)
    for k in range(40):
        T = pose_from_xyz_yaw(*(CENTRE + rng.uniform(-0.5, 0.5, 3)), rng.uniform(0, 2 * math.pi))
        T = sensor_pose(T)
        tsdf.integrate(scene.render_depth(narrow, T), narrow, T)
        np.testing.assert_array_equal(obs.observed_mask(tsdf), fresh(obs, tsdf))
    assert 0 < obs.observed_mask(tsdf).sum()
    assert not obs.observed_mask(vx.GaussianTSDF(VOX3, trunc_pos=0.3)).any()
    scene2, obs2 = rooms
    sensor = vx.RowSensor(181, 58.0, min_range=0.5, max_range=RANGE)
    tsdf2 = vx.GaussianTSDF(RES, trunc_pos=0.3, slice_height=scene2.slice_height)
    for yaw_deg in range(0, 360, 45):
        x, y = START_2D[0] + 0.3 * math.cos(yaw_deg), START_2D[1] + 0.2 * math.sin(yaw_deg)
        T = sensor_pose(pose_from_xyz_yaw(x, y, scene2.slice_height, math.radians(yaw_deg)))
        tsdf2.integrate(scene2.render_depth(sensor, T), sensor, T)
        np.testing.assert_array_equal(obs2.observed_mask(tsdf2), fresh(obs2, tsdf2))


def test_3d_start_in_collision_is_an_error(box_room):
    scene, _ = box_room
    with pytest.raises(VolexploreError, match=r"in collision: its distance to the surface is 0.100 m"):
        ObservableSet.compute(scene, start_xyz=(0.1, 1.5, 1.25), robot_radius=0.3, max_range=RANGE,
                              voxel_size=VOX3)
