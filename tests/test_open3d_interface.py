"""GaussianTSDF.integrate in Open3D's form (depth, intrinsic, extrinsic, depth_scale, depth_max):
the same map as volexplore's own form, Open3D's pixel convention measured on Open3D itself,
and the surface against Open3D's native integration."""

import numpy as np
import open3d as o3d
import pytest

import volexplore as vx
from volexplore.demo_sequence import demo_camera, demo_poses, demo_room
from volexplore.errors import InputError
from volexplore.evaluation import distance_to_mesh, mesh_samples
from volexplore.open3d_interface import open3d_intrinsic, rigid_inverse
from volexplore.tsdf import VoxelState

o3c = o3d.core


def native_grid(voxel):
    return o3d.t.geometry.VoxelBlockGrid(["tsdf", "weight"], [o3c.float32, o3c.float32], [1, 1], voxel, 8, 20000,
                                         o3c.Device("CPU:0"))


def native_integrate(grid, depth_mm, K, extrinsic, depth_max, trunc_multiplier):
    d = o3d.t.geometry.Image(o3c.Tensor(depth_mm))
    k, e = o3c.Tensor(K, o3c.float64), o3c.Tensor(extrinsic, o3c.float64)
    blocks = grid.compute_unique_block_coordinates(d, k, e, 1000.0, depth_max, trunc_multiplier)
    grid.integrate(blocks, d, k, e, 1000.0, depth_max, trunc_multiplier)


def sorted_voxels(tsdf):
    centres, mean, var, state = tsdf.voxels()
    order = np.lexsort(np.round(centres / tsdf.voxel_size).astype(np.int64).T[::-1])
    return centres[order], mean[order], var[order], state[order]


def rendered_frames(camera, n, noise=True, seed=1):
    scene = vx.Scene.from_mesh(demo_room())
    poses = demo_poses(n)
    depth = scene.render_depth_batch(camera, poses, np.random.default_rng(seed) if noise else None)
    mm = np.round(np.nan_to_num(depth, nan=0.0) * 1000.0).astype(np.uint16)
    return scene, poses, mm


def test_open3d_reads_pixel_int_u_so_its_pixel_centres_are_at_u_plus_half():
    """Measured on VoxelBlockGrid.integrate: a 1 m wall with one column of pixels (u = 8) at 2 m.
    On the plane z = 1.99 m a voxel gets a weight iff int(u) == 8 (Open3D's u, K as given), and the
    Gaussian TSDF's Open3D form makes exactly those voxels TSDF voxels (its nearest ray at the
    depth jump is pixel round(u - 0.5) = int(u))."""
    W, H, voxel = 16, 12, 0.01
    depth = np.full((H, W), 1000, np.uint16)
    depth[:, 8] = 2000
    K = np.array([[10.0, 0.0, 7.0], [0.0, 10.0, 5.0], [0.0, 0.0, 1.0]])
    grid = native_grid(voxel)
    native_integrate(grid, depth, K, np.eye(4), 3.0, 4.0)
    xyz, flat = grid.voxel_coordinates_and_flattened_indices(grid.hashmap().active_buf_indices())
    xyz = xyz.numpy().astype(np.float64)
    weight = grid.attribute("weight").numpy().reshape(-1)[flat.numpy()]
    idx = np.round(xyz / voxel).astype(np.int64)
    plane = idx[:, 2] == 199
    pts = idx[plane] * voxel
    u = 10.0 * pts[:, 0] / pts[:, 2] + 7.0
    v = 10.0 * pts[:, 1] / pts[:, 2] + 5.0
    inside = (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1) & (np.abs(u - np.round(u)) > 1e-3)
    reads_column = inside & (u.astype(np.int64) == 8)
    assert reads_column.sum() >= 10 and (inside & ~reads_column).sum() >= 10
    np.testing.assert_array_equal(weight[plane][inside] > 0, reads_column[inside])

    tsdf = vx.GaussianTSDF(voxel, trunc_pos=0.04, depth_jump=0.5)
    tsdf.integrate(depth, K, np.eye(4), 1000.0, 3.0)
    # volexplore's view ends at its outermost pixel centres: half a pixel in from Open3D's.
    ours = inside & (u >= 0.5) & (u <= W - 1.5) & (v >= 0.5) & (v <= H - 1.5)
    _, _, state = tsdf.query(pts[ours])
    np.testing.assert_array_equal(state == VoxelState.TSDF, reads_column[ours])


@pytest.mark.parametrize("form", ["uint16-tensors", "float32-numpy"])
def test_the_same_frames_both_ways_give_identical_maps(form):
    camera = demo_camera(64, 48)
    _, poses, mm = rendered_frames(camera, 4)
    depth_max = 2.0  # some readings lie beyond: they clear space up to 2 m (REP 117 +inf)
    assert (mm > 2000).any() and (mm == 0).sum() == 0
    ours = vx.GaussianTSDF(0.05, trunc_pos=0.2, noise_coeff=2e-3)
    theirs = vx.GaussianTSDF(0.05, trunc_pos=0.2, noise_coeff=2e-3)
    cam = vx.PinholeCamera(64, 48, camera.fx, camera.fy, camera.cx, camera.cy, min_range=0.0, max_range=depth_max,
                           noise_coeff=2e-3)
    K = open3d_intrinsic(camera)
    assert K[0, 2] == camera.cx + 0.5
    for T, d in zip(poses, mm):
        metres = d.astype(np.float32) / np.float32(1000.0)
        metres[d == 0] = np.nan
        metres[metres > depth_max] = np.inf
        ours.integrate(metres, cam, T)  # world from camera
        extrinsic = rigid_inverse(T)  # camera from world
        if form == "uint16-tensors":
            theirs.integrate(o3d.t.geometry.Image(o3c.Tensor(d)), o3c.Tensor(K), o3c.Tensor(extrinsic), 1000.0,
                             depth_max)
        else:
            theirs.integrate(d.astype(np.float32) / np.float32(1000.0), K, extrinsic, depth_scale=1.0,
                             depth_max=depth_max)
    a, b = sorted_voxels(ours), sorted_voxels(theirs)
    assert len(a[0]) == len(b[0]) and ours.num_tsdf_cells > 1000
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[3], b[3])
    # Bit for bit: the conversion is exact (R^T of R^T is R; the translation's rounding of the
    # rigid inverse does not reach float32 voxel values here).
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[2], b[2])


def test_surface_agrees_with_open3d_native_integration_on_noise_free_frames():
    """Same uint16 frames, same K and extrinsics into Open3D's VoxelBlockGrid and into the Gaussian
    TSDF: each mesh lies within half a voxel of the other on average, both ways."""
    voxel = 0.04
    camera = demo_camera(160, 120)
    scene, poses, mm = rendered_frames(camera, 6, noise=False)
    K = open3d_intrinsic(camera)
    grid = native_grid(voxel)
    tsdf = vx.GaussianTSDF(voxel, trunc_pos=4 * voxel)
    for T, d in zip(poses, mm):
        native_integrate(grid, d, K, rigid_inverse(T), 3.0, 4.0)
        tsdf.integrate(d, K, rigid_inverse(T), 1000.0, 3.0)
    native = grid.extract_triangle_mesh(weight_threshold=0.5).to_legacy()  # voxels seen once count
    ours = tsdf.extract_mesh()
    a_to_b = distance_to_mesh(native, mesh_samples(ours, 20000))
    b_to_a = distance_to_mesh(ours, mesh_samples(native, 20000))
    assert np.median(a_to_b) < 0.5 * voxel and np.median(b_to_a) < 0.5 * voxel
    assert a_to_b.mean() < 0.5 * voxel and b_to_a.mean() < 0.5 * voxel
    # ... and the ground truth agrees with ours (an independent reference).
    assert np.mean(scene.distance(mesh_samples(ours, 5000))) < 0.25 * voxel


def test_bad_open3d_form_inputs_are_clear_errors():
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.2)
    d = np.full((48, 64), 1500, np.uint16)
    K = np.array([[50.0, 0, 32.0], [0, 50.0, 24.0], [0, 0, 1]])
    with pytest.raises(InputError, match="uint16.*float32.*uint8"):
        tsdf.integrate(d.astype(np.uint8), K, np.eye(4))
    with pytest.raises(InputError, match="single-channel"):
        tsdf.integrate(np.zeros((48, 64, 3), np.uint16), K, np.eye(4))
    with pytest.raises(InputError, match="no skew"):
        tsdf.integrate(d, K + np.array([[0, 1.0, 0], [0, 0, 0], [0, 0, 0]]), np.eye(4))
    with pytest.raises(InputError, match="3x3"):
        tsdf.integrate(d, np.eye(4), np.eye(4))
    with pytest.raises(InputError, match="principal point.*outside"):
        tsdf.integrate(d, np.array([[50.0, 0, 319.5], [0, 50.0, 239.5], [0, 0, 1]]), np.eye(4))
    with pytest.raises(InputError, match="camera from world.*orthonormal"):
        tsdf.integrate(d, K, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(InputError, match="camera from world.*finite"):
        tsdf.integrate(d, K, np.full((4, 4), np.nan))
    with pytest.raises(InputError, match="depth_scale"):
        tsdf.integrate(d, K, np.eye(4), 0.0)
    with pytest.raises(InputError, match="negative"):
        tsdf.integrate(np.full((48, 64), -1.0, np.float32), K, np.eye(4), 1.0)
    with pytest.raises(InputError, match="depth_scale and depth_max belong"):
        tsdf.integrate(np.ones((48, 64), np.float32), vx.PinholeCamera(64, 48, 50, 50, 32, 24), np.eye(4), 1.0)
    with pytest.raises(InputError, match="depth_min"):
        vx.GaussianTSDF(0.05, depth_min=-1.0)
    with pytest.raises(InputError, match="noise_coeff"):
        vx.GaussianTSDF(0.05, noise_coeff=0.0)
    assert tsdf.num_blocks == 0


def test_depth_min_and_noise_coeff_of_the_map_apply():
    """Readings closer than depth_min say nothing; the measurement variance is noise_coeff * z^2
    squared times the bilinear sum of alpha^2 (eq. 7), here at a pixel centre: alpha = (1, 0, 0, 0)."""
    K = np.array([[50.0, 0, 32.5], [0, 50.0, 24.5], [0, 0, 1]])  # volexplore's cx = 32, cy = 24
    near = vx.GaussianTSDF(0.05, trunc_pos=0.2, depth_min=1.0)
    near.integrate(np.full((48, 64), 800, np.uint16), K, np.eye(4))
    assert near.num_seen_cells == 0
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.2, noise_coeff=3e-3)
    tsdf.integrate(np.full((48, 64), 2000, np.uint16), K, np.eye(4))
    mean, var, state = tsdf.query(np.array([[0.0, 0.0, 1.9]]))  # projects to volexplore's pixel (32, 24)
    assert state[0] == VoxelState.TSDF
    np.testing.assert_allclose(mean, [0.1], atol=1e-6)
    np.testing.assert_allclose(var, [(3e-3 * 2.0 ** 2) ** 2], rtol=1e-5)
