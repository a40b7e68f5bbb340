"""Gaussian TSDF update (Sec. III-A, III-C) against hand computations."""

import math

import numpy as np
import pytest

import volexplore as vx
from volexplore.errors import InputError, MapFileError
from volexplore.robot import T_BODY_CAMERA
from volexplore.tsdf import VoxelState

VOXEL = 0.05
LAMBDA = 1.425e-3  # eq. (23)


def small_camera():
    return vx.PinholeCamera.from_fov(64, 48, 58.0, min_range=0.3, max_range=6.0)


def wall(camera, r):
    return np.full(camera.shape, r, dtype=np.float32)


def bilinear_alpha_sq(camera, points_cam):
    """sum_k alpha_k^2 of the bilinear association of camera-frame points (eq. 7)."""
    u = camera.fx * points_cam[:, 0] / points_cam[:, 2] + camera.cx
    v = camera.fy * points_cam[:, 1] / points_cam[:, 2] + camera.cy
    fu, fv = u - np.floor(u), v - np.floor(v)
    return ((1 - fu) ** 2 + fu ** 2) * ((1 - fv) ** 2 + fv ** 2)


def column_points(z_values, xy=((0.0, 0.0), (0.1, 0.05), (-0.2, 0.15), (0.35, -0.3))):
    return np.array([[x, y, z] for x, y in xy for z in z_values])


def test_fronto_parallel_wall_variance_is_alpha_weighted_over_K():
    """K views of a wall at range r: sigma^2 = (sum_k alpha_k^2) lambda(r^2)^2 / K (eq. 7, 10)."""
    cam = small_camera()
    r, K = 2.0, 7
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    for _ in range(K):
        tsdf.integrate(wall(cam, r), cam, np.eye(4))
    pts = column_points([1.75, 1.8, 1.9, 1.95, 2.0])  # h = 0.25 .. 0 in front of the wall
    mean, var, state = tsdf.query(pts)
    assert np.all(state == VoxelState.TSDF)
    lam2 = (LAMBDA * r * r) ** 2
    expected = bilinear_alpha_sq(cam, pts) * lam2 / K
    np.testing.assert_allclose(var, expected, rtol=1e-5)
    assert np.all(var >= 0.25 * lam2 / K * (1 - 1e-6)) and np.all(var <= lam2 / K * (1 + 1e-6))
    np.testing.assert_allclose(mean, r - pts[:, 2], atol=1e-6)


def test_constant_noise_model_variance_does_not_grow_with_depth():
    """noise_model = "constant": lambda = noise_coeff at every depth (eq. 5 without eq. 23):
    K views of a wall give sigma^2 = (sum_k alpha_k^2) noise_coeff^2 / K at 1 m and at 4 m."""
    cam = vx.PinholeCamera.from_fov(64, 48, 58.0, min_range=0.3, max_range=6.0, noise_coeff=0.01,
                                    noise_model="constant")
    for r, K in ((1.0, 3), (4.0, 3)):
        tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
        for _ in range(K):
            tsdf.integrate(wall(cam, r), cam, np.eye(4))
        pts = column_points([r - 0.2, r - 0.1, r])
        _, var, state = tsdf.query(pts)
        assert np.all(state == VoxelState.TSDF)
        np.testing.assert_allclose(var, bilinear_alpha_sq(cam, pts) * 0.01 ** 2 / K, rtol=1e-5)
    with pytest.raises(InputError, match="noise_model"):
        vx.PinholeCamera.from_fov(64, 48, 58.0, noise_model="gaussian")


def test_row_sensor_wall_variance_between_half_and_one():
    row = vx.RowSensor(181, 90.0, min_range=0.3, max_range=6.0)
    T = T_BODY_CAMERA.copy()
    T[2, 3] = 0.5  # 2D robot at the origin, sensor plane at z = 0.5, looking along +x
    r, K = 2.0, 5
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=0.5)
    for _ in range(K):
        tsdf.integrate(np.full(row.shape, r, np.float32), row, T)
    lam2 = (LAMBDA * r * r) ** 2
    ys = np.array([0.0, 0.1, -0.35, 0.6])
    pts = np.array([[x, y, 0.5] for y in ys for x in (1.8, 1.9, 2.0)])
    mean, var, state = tsdf.query(pts)
    assert np.all(state == VoxelState.TSDF)
    # Hand computation: the two rays bracketing the voxel in the image plane (eq. 6).
    tan_j = np.tan(row.angles)
    u = -pts[:, 1] / pts[:, 0]  # camera x = -world y, camera z = world x
    j1 = np.searchsorted(tan_j, u, side="right") - 1
    alpha = (tan_j[j1 + 1] - u) / (tan_j[j1 + 1] - tan_j[j1])
    expected = (alpha ** 2 + (1 - alpha) ** 2) * lam2 / K
    np.testing.assert_allclose(var, expected, rtol=1e-5)
    assert np.all(var >= 0.5 * lam2 / K * (1 - 1e-6)) and np.all(var <= lam2 / K * (1 + 1e-6))
    # The centre voxel lies on ray 90 exactly: alpha = 1.
    np.testing.assert_allclose(var[0:3], lam2 / K, rtol=1e-5)


def test_slice_mode_updates_one_layer_only():
    row = vx.RowSensor(181, 90.0)
    T = T_BODY_CAMERA.copy()
    T[2, 3] = 0.5
    tsdf = vx.GaussianTSDF(VOXEL, slice_height=0.5)
    tsdf.integrate(np.full(row.shape, 2.0, np.float32), row, T)
    _, _, state = tsdf.query(np.array([[1.9, 0, 0.5], [1.9, 0, 0.55], [1.9, 0, 0.45], [1.0, 0, 0.5]]))
    assert list(state) == [VoxelState.TSDF, VoxelState.UNKNOWN, VoxelState.UNKNOWN, VoxelState.SEEN_FREE]
    centres, _, _, st = tsdf.voxels()
    assert np.allclose(centres[:, 2], 0.5)
    # A pinhole camera feeding a slice map also updates that layer only.
    cam = small_camera()
    sliced = vx.GaussianTSDF(VOXEL, slice_height=0.5)
    sliced.integrate(wall(cam, 2.0), cam, T)
    centres, _, _, _ = sliced.voxels()
    assert len(centres) > 0 and np.allclose(centres[:, 2], 0.5)


def test_first_observation_initialises_with_measurement():
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    r = 2.02
    tsdf.integrate(wall(cam, r), cam, np.eye(4))
    pts = column_points([1.8, 1.9, 2.0])
    mean, var, _ = tsdf.query(pts)
    np.testing.assert_allclose(mean, r - pts[:, 2], atol=1e-6)
    np.testing.assert_allclose(var, bilinear_alpha_sq(cam, pts) * (LAMBDA * r * r) ** 2, rtol=1e-5)


def test_kalman_update_matches_eq10_by_hand():
    """Two views from different ranges: eq. (10) (gain form) computed by hand."""
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    r1, r2 = 2.0, 3.0
    T2 = np.eye(4)
    T2[2, 3] = -1.0  # the second view from one metre farther back: same wall at z = 2
    tsdf.integrate(wall(cam, r1), cam, np.eye(4))
    depth2 = wall(cam, r2)
    tsdf.integrate(depth2, cam, T2)
    p = np.array([[0.0, 0.0, 1.9]])
    mean, var, _ = tsdf.query(p)
    pc1, pc2 = p, p - T2[:3, 3]
    z1 = bilinear_alpha_sq(cam, pc1) * (LAMBDA * r1 ** 2) ** 2
    z2 = bilinear_alpha_sq(cam, pc2) * (LAMBDA * r2 ** 2) ** 2
    mu, s2 = 0.1, z1  # first observation
    k = s2 / (s2 + z2)
    mu = mu + k * (0.1 - mu)
    s2 = (1 - k) * s2
    np.testing.assert_allclose(var, s2, rtol=1e-5)
    np.testing.assert_allclose(mean, mu, atol=1e-6)


def test_mean_error_shrinks_like_sigma_over_sqrt_K():
    cam = vx.PinholeCamera.from_fov(160, 120, 58.0, min_range=0.3, max_range=6.0)
    r = 3.0
    rng = np.random.default_rng(3)
    pts = np.stack(np.meshgrid(np.arange(-0.6, 0.61, 0.05), np.arange(-0.4, 0.41, 0.05),
                               [2.8, 2.85, 2.9, 2.95], indexing="ij"), -1).reshape(-1, 3)
    errors = {}
    for K in (1, 16):
        tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
        for _ in range(K):
            noisy = (r + rng.normal(0.0, LAMBDA * r * r, cam.shape)).astype(np.float32)
            tsdf.integrate(noisy, cam, np.eye(4))
        mean, var, state = tsdf.query(pts)
        assert np.all(state == VoxelState.TSDF)
        err = mean - (r - pts[:, 2])
        predicted = bilinear_alpha_sq(cam, pts) * (LAMBDA * r * r) ** 2 / K
        # Normalised squared error averages to one: the stored variance is honest.
        assert 0.75 < np.mean(err ** 2 / predicted) < 1.3
        errors[K] = math.sqrt(np.mean(err ** 2))
    assert 3.2 < errors[1] / errors[16] < 4.8  # sqrt(16) = 4


def test_weight_taper_and_truncations():
    """Sec. III-C taper and the asymmetric truncation band (-trunc_neg, trunc_pos]."""
    cam = small_camera()
    trunc_pos, trunc_neg, eps = 0.3, 0.1, 0.05
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=trunc_pos, trunc_neg=trunc_neg, taper_eps=eps)
    r = 2.02
    tsdf.integrate(wall(cam, r), cam, np.eye(4))
    zs = [1.0, 1.7, 1.75, 2.0, 2.05, 2.1, 2.15, 2.5]
    pts = column_points(zs, xy=((0.0, 0.0),))
    mean, var, state = tsdf.query(pts)
    h = r - np.array(zs)  # 1.02, 0.32, 0.27, 0.02, -0.03, -0.08, -0.13, -0.48
    expected_state = [VoxelState.SEEN_FREE, VoxelState.SEEN_FREE, VoxelState.TSDF, VoxelState.TSDF,
                      VoxelState.TSDF, VoxelState.TSDF, VoxelState.UNKNOWN, VoxelState.UNKNOWN]
    assert list(state) == expected_state
    assert np.isnan(mean[[0, 1, 6, 7]]).all() and np.isnan(var[[0, 1, 6, 7]]).all()
    zeta2 = bilinear_alpha_sq(cam, pts) * (LAMBDA * r * r) ** 2
    # w = 1 for -eps < h < trunc_pos; w = (delta - eps) / (h + delta) for -delta < h < -eps.
    w = np.array([1.0, 1.0, (trunc_neg - eps) / (h[5] + trunc_neg)])
    np.testing.assert_allclose(var[[2, 3, 4, 5]], zeta2[[2, 3, 4, 5]] * np.r_[1.0, w], rtol=1e-5)
    assert w[2] == pytest.approx(2.5)


def test_no_return_and_out_of_view_leave_voxels_unknown():
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL)
    depth = wall(cam, 2.0)
    depth[:, : cam.width // 2] = np.nan  # left half: no return
    tsdf.integrate(depth, cam, np.eye(4))
    _, _, state = tsdf.query(np.array([[-0.5, 0.0, 1.0], [0.5, 0.0, 1.0], [0.0, 0.0, -1.0], [5.0, 0, 1.0]]))
    assert list(state) == [VoxelState.UNKNOWN, VoxelState.SEEN_FREE, VoxelState.UNKNOWN, VoxelState.UNKNOWN]


def test_depth_discontinuity_does_not_create_mid_air_surface():
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    depth = wall(cam, 3.0)
    depth[:, cam.width // 2:] = 1.0  # a box edge in front of a far wall
    tsdf.integrate(depth, cam, np.eye(4))
    centres, mean, _, state = tsdf.voxels(VoxelState.TSDF)
    # No TSDF voxel may sit halfway between the two surfaces (z in (1.2, 2.6)).
    assert not np.any((centres[:, 2] > 1.2) & (centres[:, 2] < 2.6))


def test_statistics_and_entropy():
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL)
    assert tsdf.num_tsdf_cells == 0 and tsdf.entropy() == 0.0
    tsdf.integrate(wall(cam, 2.0), cam, np.eye(4))
    centres, mean, var, state = tsdf.voxels()
    n_tsdf = int(np.sum(state == VoxelState.TSDF))
    assert tsdf.num_tsdf_cells == n_tsdf > 0
    assert tsdf.num_seen_cells == len(state) > n_tsdf
    v = var[state == VoxelState.TSDF]
    assert tsdf.entropy() == pytest.approx(np.sum(0.5 * np.log(2 * np.pi * np.e * v)), rel=1e-9)
    assert tsdf.average_entropy() == pytest.approx(tsdf.entropy() / n_tsdf)


def test_the_kept_statistics_are_those_of_one_pass_over_the_map_bit_for_bit(tmp_path):
    """``statistics`` keeps its totals (Fig. 5; the entropy of eq. 20 as an exact integer sum)
    and reads again only the blocks changed since its last call: after every change of a
    run of integrations and markings of the body as free (some calls skipped, so that a
    block changes twice between two calls), they are those of a fresh copy of the map read in
    one pass, bit for bit, and the entropy is fsum's over the voxels' variances."""
    from volexplore.mapping import scripted_views

    scene = vx.Scene.load("office")
    cam = vx.PinholeCamera.from_fov(80, 60, 58.0, min_range=0.5, max_range=4.5)
    rng = np.random.default_rng(5)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    poses = scripted_views(scene, 8)
    for i, T in enumerate(poses):
        tsdf.integrate(scene.render_depth(cam, T, rng=rng), cam, T)
        tsdf.mark_free(T[None, :3, 3], 0.3)
        if i % 3 == 1:
            continue  # this change and the next one wait for the same call
        kept = tsdf.statistics()
        fresh = vx.GaussianTSDF.load(tsdf.save(tmp_path / f"map{i}.npz")).statistics()
        assert kept == fresh, i
        _, _, var, state = tsdf.voxels()
        assert kept.seen_cells == len(state) and kept.tsdf_cells == int(np.sum(state == VoxelState.TSDF))
        terms = 0.5 * np.log(2 * np.pi * np.e * var[state == VoxelState.TSDF])
        assert kept.entropy == pytest.approx(math.fsum(terms), rel=1e-12, abs=1e-9)
    assert tsdf.num_blocks > 100


def test_a_box_of_block_keys_changed_since_a_version_as_the_changed_blocks_say():
    """``GaussianTSDF.changed_between`` (a box of block keys, inclusive) against
    ``changed_blocks``: after each of a run of integrations, for every earlier version and
    random boxes (inside, across and outside the blocks seen so far)."""
    from volexplore.mapping import scripted_views

    scene = vx.Scene.load("office")
    cam = vx.PinholeCamera.from_fov(80, 60, 58.0, min_range=0.5, max_range=4.5)
    rng = np.random.default_rng(3)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    answers = set()
    for T in scripted_views(scene, 5):
        tsdf.integrate(scene.render_depth(cam, T, rng=rng), cam, T)
        for since in range(tsdf.version + 1):
            changed = tsdf.changed_blocks(since)
            for _ in range(20):
                lo = rng.integers(-10, 130, 3) if not len(changed) else changed[rng.integers(len(changed))] - \
                    rng.integers(-3, 6, 3)
                hi = lo + rng.integers(-1, 8, 3)
                inside = np.all((changed >= lo) & (changed <= hi), axis=1).any() if len(changed) else False
                assert tsdf.changed_between(lo, hi, since) == inside, (since, lo, hi)
                answers.add(bool(inside))
    assert answers == {True, False}


def test_the_views_seen_free_blocks_are_those_whose_every_voxel_is_seen_free():
    """``MapView.block_free`` (``kernels.voxels.blocks_seen_free``, the blocks the depth
    prediction skips) against its array formulation over the blocks' voxels, on a map of
    the office after views and the body marked free (blocks all free, mixed, and buffer slots
    with no block)."""
    from volexplore.mapping import scripted_views

    scene = vx.Scene.load("office")
    cam = vx.PinholeCamera.from_fov(80, 60, 58.0, min_range=0.5, max_range=4.5)
    rng = np.random.default_rng(2)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    for T in scripted_views(scene, 6):
        tsdf.integrate(scene.render_depth(cam, T, rng=rng), cam, T)
        tsdf.mark_free(T[None, :3, 3], 0.6)
        view = tsdf.view()
        buf = view.table[view.table >= 0]  # the blocks' buffer slots
        expected = np.zeros(len(view.state) // tsdf.block_resolution ** 3, dtype=bool)
        expected[buf] = np.all(view.state.reshape(-1, tsdf.block_resolution ** 3)[buf] == VoxelState.SEEN_FREE,
                               axis=1)
        assert np.array_equal(view.block_free, expected)
    assert 0 < expected.sum() < len(buf) < len(expected)


def test_extracted_mesh_lies_on_the_wall():
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL)
    r = 2.02
    tsdf.integrate(wall(cam, r), cam, np.eye(4))
    mesh = tsdf.extract_mesh()
    v = np.asarray(mesh.vertices)
    assert len(mesh.triangles) > 100
    np.testing.assert_allclose(v[:, 2], r, atol=1e-4)


def test_save_load_round_trip(tmp_path):
    cam = small_camera()
    rng = np.random.default_rng(0)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.25, trunc_neg=0.12, taper_eps=0.04)
    for k in range(3):
        T = np.eye(4)
        T[0, 3] = 0.1 * k
        tsdf.integrate((2.0 + rng.normal(0, 0.01, cam.shape)).astype(np.float32), cam, T)
    path = tsdf.save(tmp_path / "map.npz")
    loaded = vx.GaussianTSDF.load(path)
    assert loaded.config() == tsdf.config()
    a, b = tsdf.voxels(), loaded.voxels()
    order_a, order_b = np.lexsort(a[0].T), np.lexsort(b[0].T)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x[order_a], y[order_b])
    assert loaded.entropy() == tsdf.entropy()
    assert loaded.num_seen_cells == tsdf.num_seen_cells


def test_bad_inputs_raise_clear_errors(tmp_path):
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL)
    with pytest.raises(InputError, match="shape"):
        tsdf.integrate(np.ones((10, 10), np.float32), cam, np.eye(4))
    with pytest.raises(InputError, match="dtype"):
        tsdf.integrate(np.ones(cam.shape, np.int32), cam, np.eye(4))
    bad = np.eye(4)
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="T_world_sensor"):
        tsdf.integrate(wall(cam, 2.0), cam, bad)
    with pytest.raises(InputError, match="T_world_sensor"):
        tsdf.integrate(wall(cam, 2.0), cam, np.diag([2.0, 1, 1, 1]))
    for voxel in (0.0, -0.1, float("nan")):
        with pytest.raises(InputError, match="voxel_size"):
            vx.GaussianTSDF(voxel)
    with pytest.raises(InputError, match="taper_eps"):
        vx.GaussianTSDF(VOXEL, trunc_neg=0.1, taper_eps=0.1)
    with pytest.raises(MapFileError, match="does not exist"):
        vx.GaussianTSDF.load(tmp_path / "missing.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a map")
    with pytest.raises(MapFileError, match="not a readable"):
        vx.GaussianTSDF.load(garbage)
    with pytest.raises(InputError, match="points"):
        tsdf.query(np.zeros((3, 2)))


def test_rep117_far_rays_clear_free_space_and_close_rays_say_nothing():
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL)
    depth = wall(cam, 2.0)
    depth[:, : cam.width // 3] = np.inf  # left third: nothing within max_range (6 m)
    depth[:, cam.width // 3: 2 * cam.width // 3] = -np.inf  # middle: too close
    tsdf.integrate(depth, cam, np.eye(4))
    # Left: free up to the maximum range, nothing beyond; middle: unknown; right: wall.
    left = np.array([[-0.6, 0.0, 1.5], [-2.0, 0.0, 5.0], [-2.2, 0.0, 6.5]])
    middle = np.array([[0.0, 0.0, 1.0]])
    right = np.array([[0.5, 0.0, 1.0], [0.5, 0.0, 2.0]])
    _, _, state = tsdf.query(np.vstack([left, middle, right]))
    assert list(state) == [VoxelState.SEEN_FREE, VoxelState.SEEN_FREE, VoxelState.UNKNOWN,
                           VoxelState.UNKNOWN, VoxelState.SEEN_FREE, VoxelState.TSDF]


@pytest.mark.parametrize("planar", [False, True])
def test_frontiers_are_unseen_voxels_next_to_seen_free_ones(planar):
    """Sec. V frontiers against a brute-force scan of every seen-free voxel's face neighbours."""
    if planar:
        sensor = vx.RowSensor(61, 58.0, min_range=0.3, max_range=2.0)
        tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3, slice_height=0.5)
        depth = np.full(sensor.shape, np.inf, np.float32)
        depth[20:30] = 1.2
        T = T_BODY_CAMERA.copy()
        T[2, 3] = 0.5
    else:
        sensor = vx.PinholeCamera.from_fov(32, 24, 58.0, min_range=0.3, max_range=2.0)
        tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3)
        depth = np.full(sensor.shape, np.inf, np.float32)
        depth[:, :12] = 1.2
        T = np.eye(4)
    tsdf.integrate(depth, sensor, T)
    lo, hi = np.full(3, -1.0), np.array([1.0, 1.0, 1.5])
    found, expected = tsdf.frontiers(lo, hi), brute_force_frontiers(tsdf, lo, hi, planar)
    assert len(expected) > 20
    key = lambda p: set(map(tuple, np.round(p / tsdf.voxel_size).astype(np.int64)))
    assert key(found) == key(expected) and len(found) == len(expected)


def brute_force_frontiers(tsdf, lo, hi, planar):
    """The unseen face neighbours of every seen-free voxel, inside ``lo..hi``."""
    centres, _, _, _ = tsdf.voxels(VoxelState.SEEN_FREE)
    idx = np.round(centres / tsdf.voxel_size).astype(np.int64)
    steps = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)] + ([] if planar else [(0, 0, 1), (0, 0, -1)])
    cand = np.unique((idx[:, None, :] + np.array(steps)[None]).reshape(-1, 3), axis=0) * tsdf.voxel_size
    cand = cand[np.all((cand >= lo) & (cand <= hi), axis=1)]
    return cand[tsdf.query(cand)[2] == VoxelState.UNKNOWN]


def test_frontiers_of_a_block_just_inside_the_bounds():
    """A ball of free voxels inside block (0, 0, 0), the bounds its eight voxels a side and a
    centimetre: the frontier voxels on the block's faces are in, those of the shell around it
    (voxel -1 and 8 on an axis: the next blocks) are out, though every voxel of the block is
    inside the bounds (the test fails where the kernel takes the block for one whose face
    neighbours are all inside)."""
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3)
    tsdf.mark_free(np.array([[0.2, 0.2, 0.2]]), 0.17)
    lo, hi = np.full(3, -0.01), np.full(3, 0.36)
    found, expected = tsdf.frontiers(lo, hi), brute_force_frontiers(tsdf, lo, hi, False)
    shell = brute_force_frontiers(tsdf, lo - 0.05, hi + 0.05, False)
    assert len(expected) > 20 and len(shell) > len(expected)
    key = lambda p: set(map(tuple, np.round(p / tsdf.voxel_size).astype(np.int64)))
    assert key(found) == key(expected) and len(found) == len(expected)


def test_unique_keys_is_numpys_unique():
    from volexplore.kernels.voxels import unique_keys

    rng = np.random.default_rng(0)
    for x in (np.zeros(0, np.int64), np.array([5]), rng.integers(-50, 50, 1000), rng.integers(0, 2 ** 62, 5000)):
        assert np.array_equal(unique_keys(x), np.unique(x)) and unique_keys(x).dtype == np.int64


def test_unique_indices_is_numpys_unique_of_rows():
    """Sorted by x, then y, then z, negative indices and the packing's range ends included."""
    from volexplore.kernels.voxels import KEY_OFFSET, unique_indices

    rng = np.random.default_rng(0)
    ends = np.array([[-KEY_OFFSET, KEY_OFFSET - 1, 0], [KEY_OFFSET - 1, -KEY_OFFSET, -1], [0, 0, KEY_OFFSET - 1]])
    for x in (np.zeros((0, 3), np.int64), np.array([[1, -2, 3]]), rng.integers(-4, 4, (500, 3)),
              rng.integers(-3000, 3000, (5000, 3)), np.vstack([ends, ends[::-1]])):
        got = unique_indices(x)
        assert np.array_equal(got, np.unique(x, axis=0).reshape(-1, 3)) and got.dtype == np.int64


def test_kept_frontiers_follow_a_change_in_the_next_block():
    """``frontiers`` keeps each block's frontier voxels and scans again the changed blocks and
    their face neighbours: voxel (7, 0, 0), the last of block 0 along x, seen free, borders
    the unseen (8, 0, 0) of block 1; once that one is seen free (a change of block 1 alone) it
    is no frontier, though block 0 did not change.  The versions count the changes."""
    tsdf = vx.GaussianTSDF(0.05)
    vs = 0.05
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    assert tsdf.version == 0 and len(tsdf.changed_blocks(0)) == 0
    tsdf.mark_free(np.array([[7 * vs, 0.0, 0.0]]), 0.01)
    assert tsdf.version == 1 and np.array_equal(tsdf.changed_blocks(0), [[0, 0, 0]])
    keys = lambda p: set(map(tuple, np.round(p / vs).astype(np.int64)))
    assert (8, 0, 0) in keys(tsdf.frontiers(lo, hi)) and len(tsdf.frontiers(lo, hi)) == 6
    tsdf.mark_free(np.array([[8 * vs, 0.0, 0.0]]), 0.01)
    assert tsdf.version == 2 and np.array_equal(tsdf.changed_blocks(1), [[1, 0, 0]])
    found = keys(tsdf.frontiers(lo, hi))
    assert (8, 0, 0) not in found and (7, 0, 0) not in found and (9, 0, 0) in found and len(found) == 10


@pytest.mark.parametrize("planar, corrected", [(False, True), (False, False), (True, False)])
def test_block_culling_changes_no_voxel(planar, corrected, monkeypatch):
    """The integration visits only the blocks that the frustum and depth bounds let
    through (candidate blocks, their modes and per-block depth bounds), and bounds a
    camera block's octants by the tiles of their own footprints.  Integrating with every
    block of the frustum's bounding box in full mode, without depth bounds (every tile
    from 0 to infinity, none all valid: no octant is skipped, marked at once or taken as
    in front), must give exactly the same map."""
    from volexplore.kernels import integration as K
    from volexplore.mapping import scripted_views
    from volexplore.se3 import se3_exp

    scene = vx.Scene.load("circles") if planar else vx.Scene.load("office")
    rng = np.random.default_rng(3)
    if planar:
        sensor = vx.RowSensor(90, 120.0, min_range=0.3, max_range=4.0)
        make = lambda: vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=scene.slice_height)
        poses = [scene.free_start(0.3) @ se3_exp(np.r_[0, 0, 0, 0, 0, yaw]) @ T_BODY_CAMERA
                 for yaw in (0.0, 2.0, 4.0)]
    else:
        sensor = vx.PinholeCamera.from_fov(160, 120, 58.0, min_range=0.5, max_range=4.5)
        make = lambda: vx.GaussianTSDF(VOXEL, trunc_pos=0.3, normal_corrected=corrected)
        poses = scripted_views(scene, 6)
    frames = [scene.render_depth(sensor, T, rng=rng) for T in poses]
    culled = make()
    for depth, T in zip(frames, poses):
        culled.integrate(depth, sensor, T)

    def every_block(self, kind, params, sensor, pose, rot, trans, depth2d, tiles, z_max):
        reach = sensor.max_range * 1.5 + self.trunc_neg
        lo = np.floor((pose[:3, 3] - reach) / self.block_size).astype(np.int32)
        hi = np.floor((pose[:3, 3] + reach) / self.block_size).astype(np.int32)
        grid = np.stack(np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(lo, hi)], indexing="ij"), -1)
        keys = grid.reshape(-1, 3).astype(np.int32)
        depth = np.tile([-np.inf, np.inf, np.inf], (len(keys), 1))
        return keys, np.full(len(keys), K.FULL, np.uint8), depth

    depth_tiles = K.depth_tiles

    def unbounded_tiles(depth2d, factors, corrected, free_range):
        tmin, tmax, tall, tfactor = depth_tiles(depth2d, factors, corrected, free_range)
        return np.zeros_like(tmin), np.full_like(tmax, np.inf), np.zeros_like(tall), tfactor

    monkeypatch.setattr(vx.GaussianTSDF, "_candidate_keys", every_block)
    monkeypatch.setattr(K, "depth_tiles", unbounded_tiles)
    full = make()
    for depth, T in zip(frames, poses):
        full.integrate(depth, sensor, T)
    assert full.num_blocks > culled.num_blocks
    a, b = culled.voxels(), full.voxels()
    order_a, order_b = np.lexsort(a[0].T), np.lexsort(b[0].T)
    assert len(a[0]) == len(b[0]) > 1000
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x[order_a], y[order_b])


def test_view_and_mesh_follow_every_change_of_the_map():
    """view() and extract_mesh() are built once per state of the map: every integration
    and every mark_free must drop them, and a caller's edits of a mesh stay its own."""
    cam = small_camera()
    tsdf = vx.GaussianTSDF(VOXEL)
    tsdf.integrate(wall(cam, 2.0), cam, np.eye(4))
    view, mesh = tsdf.view(), tsdf.extract_mesh()
    assert tsdf.view() is view and len(mesh.triangles) > 0
    np.asarray(mesh.vertices)[:] = 0.0  # the caller's copy
    assert np.abs(np.asarray(tsdf.extract_mesh().vertices)[:, 2] - 2.0).max() < VOXEL
    turned = np.eye(4)
    turned[:3, :3] = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # looking along +x
    tsdf.integrate(wall(cam, 2.0), cam, turned)
    assert tsdf.view() is not view
    assert len(tsdf.extract_mesh().triangles) > len(mesh.triangles)
    view = tsdf.view()
    tsdf.mark_free(np.array([[0.0, 0.0, -1.0]]), 0.3)
    assert tsdf.view() is not view


def test_the_map_statistics_kernel_matches_a_numpy_reference():
    """``kernels.queries.seen_and_precisions`` (the voxel counts and TSDF precisions behind
    ``GaussianTSDF.statistics``, eq. 20) against plain numpy over random states, in the
    order of the given slots (a block left out is not counted)."""
    from volexplore.kernels.queries import seen_and_precisions

    rng = np.random.default_rng(3)
    r3, capacity = 8 ** 3, 12
    state = rng.integers(0, 3, size=capacity * r3).astype(np.uint8)
    precision = rng.uniform(1.0, 1e4, size=capacity * r3).astype(np.float32)
    slots = np.array([7, 2, 9, 0, 11], dtype=np.int64)  # not in buffer order; slots 1, 3-6, 8, 10 unused
    seen, prec = seen_and_precisions(slots, r3, state, precision)
    flat = (slots[:, None] * r3 + np.arange(r3)[None, :]).reshape(-1)
    assert seen == np.count_nonzero(state[flat] != VoxelState.UNKNOWN)
    assert np.array_equal(prec, precision[flat][state[flat] == VoxelState.TSDF])
    assert prec.dtype == np.float32


def test_the_exact_sum_is_fsum_bit_for_bit():
    """``kernels.queries.exact_sum`` (the entropy total of ``GaussianTSDF.statistics``, eq. 20)
    against ``math.fsum``, both correctly rounded: values over the whole exponent range,
    cancellations, subnormals, the largest finite values, a million entropy terms, and
    non-finite values (left to fsum)."""
    import math

    from volexplore.kernels.queries import exact_sum

    rng = np.random.default_rng(5)
    for trial in range(120):
        n = int(rng.integers(1, 3000))
        x = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
        if trial % 3 == 0:
            x = np.concatenate([x, -x[: n // 2]])  # cancellations
        if trial % 4 == 0:
            x = np.concatenate([x, [5e-324, -5e-324, 2.2250738585072014e-308, 1e308, -1e308, 0.0]])
        assert exact_sum(x) == math.fsum(x), trial
    terms = 0.5 * np.log(2.0 * math.pi * math.e / rng.uniform(1.0, 1e4, 1_000_000))
    assert exact_sum(terms) == math.fsum(terms)
    assert exact_sum(np.array([1e16, 1.0, -1e16])) == 1.0  # by hand (left to right in float64: 0.0)
    assert exact_sum(np.zeros(0)) == 0.0
    assert math.isnan(exact_sum(np.array([1.0, np.nan]))) and exact_sum(np.array([1.0, np.inf])) == math.inf


def test_the_voxel_selection_kernel_matches_a_numpy_reference():
    """``kernels.queries.select_voxels`` (behind ``GaussianTSDF.voxels``): the voxel indices and
    flat buffer indices of the voxels in a state (or seen at all), block by block in the given
    order, against the plain numpy selection over random states."""
    from volexplore.kernels.queries import select_voxels

    rng = np.random.default_rng(5)
    res, capacity = 8, 10
    r3 = res ** 3
    state = rng.integers(0, 3, size=capacity * r3).astype(np.uint8)
    slots = np.array([4, 0, 8, 2], dtype=np.int64)
    keys = np.array([[3, -2, 0], [0, 0, 0], [-5, 7, 1], [1, 1, -1]], dtype=np.int64)
    flat_all = (slots[:, None] * r3 + np.arange(r3)[None, :]).reshape(-1)
    local = np.stack(np.unravel_index(np.arange(r3), (res, res, res))[::-1], axis=1)  # (x, y, z)
    idx_all = (keys[:, None, :] * res + local[None]).reshape(-1, 3)
    for which in (-1, int(VoxelState.SEEN_FREE), int(VoxelState.TSDF)):
        st = state[flat_all]
        keep = st != VoxelState.UNKNOWN if which < 0 else st == which
        idx, flat = select_voxels(keys, slots, res, state, which)
        assert np.array_equal(idx, idx_all[keep]) and np.array_equal(flat, flat_all[keep])
