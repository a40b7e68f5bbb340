"""Closed surfaces at any incidence (the normal-corrected distance of the Gaussian TSDF,
see ``volexplore.kernels.integration.integrate_blocks``, and the mesh extraction's linear
extension of the field into the unknown voxels behind a surface, ``GaussianTSDF.extract_mesh``),
measured on generated furnished rooms whose floors and tables lie off the voxel-centre planes
and are seen at grazing angles."""

import math

import numpy as np
import pytest

import volexplore as vx
from volexplore.kernels import integration as K
from volexplore.kernels.voxels import FACE_STEPS
from volexplore.mapping import map_views, scripted_views
from volexplore.robot import T_BODY_CAMERA
from volexplore.scene import furnished_room
from volexplore.tsdf import sensor_params

VOXEL = 0.05


def plane_scene(normal, offset):
    """A large square plane n . x = offset (two triangles)."""
    n = np.asarray(normal, dtype=np.float64)
    n /= np.linalg.norm(n)
    a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    c = n * offset
    corners = np.array([c + 50 * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    import open3d as o3d
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(corners),
                                     o3d.utility.Vector3iVector(np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)))
    return vx.Scene.from_mesh(mesh, "plane"), n


@pytest.mark.parametrize("normal", [(0.0, 0.0, -1.0), (0.0, -0.5, -1.0), (0.8, 0.0, -0.6), (0.3, -2.0, -0.4)])
def test_incidence_factor_is_the_normal_dot_the_homogeneous_ray(normal):
    """c = |n . rho| / |n| (rho = (x/z, y/z, 1)): the perpendicular distance per metre of
    z-depth difference, computed from a noise-free depth image of a plane seen from the
    origin, against the plane's own normal; 1 on a fronto-parallel plane."""
    cam = vx.PinholeCamera.from_fov(64, 48, 58.0, min_range=0.1, max_range=50.0)
    scene, n = plane_scene(normal, -2.0)  # the camera at the origin looks along +z
    depth = scene.render_depth(cam, np.eye(4))
    kind, params = sensor_params(cam)
    c, normals = K.incidence_factors(kind, params, depth, VOXEL, 0.0, 0.0)
    rays = cam.ray_directions().reshape(cam.height, cam.width, 3)
    expected = np.abs(rays @ n)
    ok = np.isfinite(depth)
    assert ok.mean() > 0.5
    np.testing.assert_allclose(c[ok], expected[ok], rtol=2e-3)
    # The unit normals: the plane's own, turned to face the camera.
    np.testing.assert_allclose(np.abs(normals[ok] @ n), 1.0, atol=2e-3)
    points = rays * depth[..., None]
    assert np.all(np.einsum("ij,ij->i", normals[ok], points[ok]) < 0.0)
    if abs(n[2]) == 1.0:
        np.testing.assert_allclose(c, 1.0, rtol=1e-6)


def test_incidence_factor_of_the_row_sensor_and_its_floor():
    """The row sensor: a wall at 60 degrees to the optical axis; and no factor below the floor."""
    row = vx.RowSensor(181, 90.0, min_range=0.1, max_range=50.0)
    T = T_BODY_CAMERA.copy()  # body at the origin: the row looks along world +x, camera x = -world y
    scene, n = plane_scene((math.cos(math.radians(60)), math.sin(math.radians(60)), 0.0), 3.0)
    depth = scene.render_depth(row, T)
    kind, params = sensor_params(row)
    c = K.incidence_factors(kind, params, depth.reshape(1, -1), VOXEL, 0.0, 0.0)[0][0]
    n_cam = T[:3, :3].T @ n
    expected = np.abs(row.ray_directions() @ n_cam)
    ok = np.isfinite(depth)
    np.testing.assert_allclose(c[ok], expected[ok], rtol=2e-3)
    floored = K.incidence_factors(kind, params, depth.reshape(1, -1), VOXEL, 0.7, 0.0)[0][0]
    assert floored.min() >= 0.7 and np.any(c < 0.7)


def test_normal_corrected_mean_is_the_distance_to_an_oblique_plane():
    """Noise-free views of a floor seen at 20-40 degrees: the TSDF means are the signed
    distances perpendicular to it (not the z-depth differences, which overstate them by up
    to 1 / c), and the voxels just below the floor are updated (the negative band is two
    voxels thick perpendicular to it)."""
    cam = vx.PinholeCamera.from_fov(160, 120, 58.0, 45.0, min_range=0.3, max_range=6.0)
    floor_z = 0.19
    scene, _ = plane_scene((0.0, 0.0, 1.0), floor_z)
    T = np.eye(4)  # camera at 1.2 m looking along +x, tilted 30 degrees down
    tilt = math.radians(30)
    T[:3, :3] = np.array([[0, -math.sin(tilt), math.cos(tilt)], [-1, 0, 0], [0, -math.cos(tilt), -math.sin(tilt)]])
    T[:3, 3] = (0.0, 0.0, 1.2)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    tsdf.integrate(scene.render_depth(cam, T), cam, T)
    centres, mean, _, _ = tsdf.voxels(vx.VoxelState.TSDF)
    near = (centres[:, 0] > 1.0) & (centres[:, 0] < 2.5) & (np.abs(centres[:, 1]) < 0.5)
    assert near.sum() > 100
    np.testing.assert_allclose(mean[near], centres[near, 2] - floor_z, atol=2e-3)
    below = near & (centres[:, 2] < floor_z) & (centres[:, 2] > floor_z - VOXEL)
    assert below.sum() > 20  # the voxel layer under the floor's zero crossing


def no_extension(monkeypatch):
    """The mutation: mesh extraction without the linear extension into unknown voxels."""
    closure = vx.GaussianTSDF._mesh_closure
    monkeypatch.setattr(vx.GaussianTSDF, "_mesh_closure",
                        lambda self, idx, mean: closure(self, idx, mean)[:2] + (np.zeros(0, np.int64), np.zeros(0)))


def closure_by_array_ops(tsdf):
    """The mesh closure (:meth:`GaussianTSDF._mesh_closure`) as whole-array operations, looking
    the neighbours up in Open3D's hash map: the independent reference of the kernel."""
    centres, mean, _, _ = tsdf.voxels(vx.VoxelState.TSDF)
    vs, steps = tsdf.voxel_size, FACE_STEPS
    mean_buf, _, state_buf = tsdf._buffers()

    def neighbours(keys, sign):
        flat, found = tsdf._flat_indices((keys[:, None, :] + sign * steps[None]).reshape(-1, 3))
        flat = np.where(found, flat, 0)
        return flat, found, np.where(found, state_buf[flat], vx.VoxelState.UNKNOWN)

    near = (mean <= 0.0) & (mean > -vs)
    keys = np.round(centres[near] / vs).astype(np.int64)
    mu = np.repeat(mean[near], len(steps))
    front, _, front_state = neighbours(keys, 1)
    back, _, back_state = neighbours(keys, -1)
    facing = ((back_state == vx.VoxelState.UNKNOWN) | ((back_state == vx.VoxelState.TSDF) & (mean_buf[back] < mu))
              | ((back_state == vx.VoxelState.SEEN_FREE) & (mu > -0.75 * vs)))
    is_free = (front_state == vx.VoxelState.SEEN_FREE) & facing
    free, free_value = front[is_free], vs + mu[is_free]
    ahead = np.abs(mean) < 0.5 * tsdf.trunc_pos
    keys = np.round(centres[ahead] / vs).astype(np.int64)
    mu = np.repeat(mean[ahead], len(steps))
    under, under_found, under_state = neighbours(keys, -1)
    over, _, over_state = neighbours(keys, 1)
    if tsdf.normal_corrected:
        rise = np.where(over_state == vx.VoxelState.TSDF, mean_buf[over] - mu, vs)
        near_crossing = np.abs(mu) < 0.5 * vs
    else:
        rise = np.where(over_state == vx.VoxelState.TSDF, mean_buf[over] - mu, np.maximum(vs, tsdf.trunc_pos - mu))
        near_crossing = np.abs(mu) < 0.5 * rise
    extended = mu - rise
    is_unknown = (under_found & (under_state == vx.VoxelState.UNKNOWN) & (extended < 0.0) & near_crossing
                  & ((over_state == vx.VoxelState.TSDF) | (over_state == vx.VoxelState.SEEN_FREE)))
    return (*mean_by_index(free, free_value), *mean_by_index(under[is_unknown], extended[is_unknown]))


def mean_by_index(index, values):
    unique, inverse = np.unique(index, return_inverse=True)
    return unique, np.bincount(inverse, values, len(unique)) / np.bincount(inverse, minlength=len(unique))


@pytest.mark.parametrize("normal_corrected", [True, False])
def test_the_mesh_closure_kernel_is_its_array_formulation(normal_corrected):
    """The voxels that take part in mesh extraction beside the TSDF voxels, and their values:
    the kernel (dense block table, one pass) against whole-array operations on Open3D's hash
    map, exactly, on a furnished room seen from 16 views, both maps."""
    tsdf = furnished_mapping(4, normal_corrected=normal_corrected).tsdf
    centres, mean, _, _ = tsdf.voxels(vx.VoxelState.TSDF)
    got = tsdf._mesh_closure(np.round(centres / tsdf.voxel_size).astype(np.int64), mean)
    want = closure_by_array_ops(tsdf)
    assert len(got[0]) > 100 and len(got[2]) > 100
    for g, w in zip(got, want):
        assert g.dtype.kind == w.dtype.kind
        np.testing.assert_array_equal(g, w)


def furnished_mapping(seed, monkeypatch=None, ones=False, views=16, normal_corrected=True):
    cam = vx.PinholeCamera.from_fov(320, 240, 58.0, 45.0, min_range=0.5, max_range=4.5)
    scene = vx.Scene.from_mesh(furnished_room(seed), "furnished")
    if ones:
        monkeypatch.setattr(K, "incidence_factors", lambda kind, params, d, vs, floor, noise: (np.ones(d.shape, np.float32),
                                                                              np.zeros(d.shape + (3,), np.float32)))
        no_extension(monkeypatch)
    poses = scripted_views(scene, views, seed=seed)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, normal_corrected=normal_corrected)
    return map_views(scene, cam, poses, tsdf, np.random.default_rng(seed))


def test_a_grazing_floor_of_an_eq7_map_is_closed_by_the_linear_extension(monkeypatch):
    """Eq. (7) as printed (exploration's map), a floor at z = 0.19 m seen only at 15-25
    degrees: the voxels below its zero crossing lie outside the negative band along the
    ray.  The extracted mesh still covers the floor, within a few millimetres of it (the
    field extended linearly across the last voxel is exact for a plane); without the
    extension most of it is missing."""
    cam = vx.PinholeCamera.from_fov(160, 120, 58.0, 45.0, min_range=0.3, max_range=8.0)
    floor_z = 0.19
    scene, _ = plane_scene((0.0, 0.0, 1.0), floor_z)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, normal_corrected=False)
    for yaw in np.radians([-30.0, 0.0, 30.0]):
        T = np.eye(4)
        tilt = math.radians(20)
        R = np.array([[0, -math.sin(tilt), math.cos(tilt)], [-1, 0, 0], [0, -math.cos(tilt), -math.sin(tilt)]])
        Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        T[:3, :3], T[:3, 3] = Rz @ R, (0.0, 0.0, 1.2)
        tsdf.integrate(scene.render_depth(cam, T), cam, T)
    # Floor patch 3-5 m ahead (15 degrees down at 4 m): every sample near the mesh.
    samples = np.stack(np.meshgrid(np.linspace(3.0, 5.0, 21), np.linspace(-0.8, 0.8, 17), [floor_z]),
                       axis=-1).reshape(-1, 3)

    def gaps(mesh):
        import open3d as o3d
        rc = o3d.t.geometry.RaycastingScene()
        rc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        return rc.compute_distance(o3d.core.Tensor(samples.astype(np.float32))).numpy()

    mesh = tsdf.extract_mesh()
    assert np.mean(gaps(mesh) <= 0.05) >= 0.95 and np.mean(gaps(mesh) <= 0.01) >= 0.85
    v = np.asarray(mesh.vertices)
    patch = (v[:, 0] > 3.0) & (v[:, 0] < 5.0) & (np.abs(v[:, 1]) < 0.8)
    assert np.abs(v[patch, 2] - floor_z).mean() < 0.005
    no_extension(monkeypatch)
    tsdf._mesh = None  # the cached extraction
    assert np.mean(gaps(tsdf.extract_mesh()) <= 0.05) < 0.3


@pytest.mark.parametrize("seed", [0, 3])
def test_floors_and_tables_off_the_voxel_planes_come_out_closed(seed, monkeypatch):
    """Completeness at 1, 2.5, 5 and 10 cm of the surface the views saw, on rooms whose
    floor lies off the voxel-centre planes (seed 0: z = 0.19 m, table top 0.735 m), against
    Open3D's native TSDF at weight threshold 0.5 (observed at least once) on the same
    frames; and the same frames with the z-depth difference of eq. (7) truncated as it is
    (every incidence factor 1): the mutation that leaves the holes."""
    result = furnished_mapping(seed)
    ours, native = result.quality, result.native_quality[0.5]
    at = ours.completeness_at
    # One voxel: within 1.5 points of Open3D (thin poles, table legs and door jambs still miss, see the README)
    assert at[0.05] >= native.completeness_at[0.05] - 0.015
    assert at[0.10] >= 0.97  # two voxels
    assert at[0.01] >= 0.80 and at[0.025] >= 0.90
    # What is there is more accurate than Open3D's (at 640 x 480: under half, see the README).
    assert ours.accuracy_m <= 0.75 * native.accuracy_m
    holes = furnished_mapping(seed, monkeypatch, ones=True).quality.completeness_at
    assert holes[0.05] < at[0.05] - 0.015 and holes[0.01] < at[0.01] - 0.015


def box_mesh(lo, hi):
    import open3d as o3d
    b = o3d.geometry.TriangleMesh.create_box(*np.subtract(hi, lo))
    b.translate(lo)
    return b


def test_no_false_lid_past_the_end_of_a_grazing_table_top(monkeypatch):
    """A table top (z = 0.735 m) seen at 15 degrees ends 38 cm before a partition.  The
    widened negative band (``trunc_neg / c`` along the ray, about 0.4 m here) reaches past
    the table's end into the gap, where no ray passes; without the foot check it closes a
    false lid over the gap.  The check (``foot_seen_free``: the voxel's foot on the table's
    plane is seen through by the ray there) keeps it off.  The mutation: no normals, so no
    foot is ever seen free."""
    from volexplore.evaluation import mesh_samples
    floor = box_mesh((-1.0, -3.0, 0.14), (5.0, 3.0, 0.19))
    table = box_mesh((0.8, -0.6, 0.70), (2.0, 0.6, 0.735))
    partition = box_mesh((2.38, -1.5, 0.19), (2.43, 1.5, 1.8))
    scene = vx.Scene.from_mesh(floor + table + partition, "table and partition")
    cam = vx.PinholeCamera.from_fov(320, 240, 58.0, 45.0, min_range=0.3, max_range=6.0)
    tilt = math.radians(15)
    R = np.array([[0, -math.sin(tilt), math.cos(tilt)], [-1, 0, 0], [0, -math.cos(tilt), -math.sin(tilt)]])

    def lid():
        tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
        for yaw in np.radians([-20.0, 0.0, 20.0]):
            for x0 in (-0.6, -0.3):
                Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = Rz @ R, (x0, 0.0, 1.2)
                tsdf.integrate(scene.render_depth(cam, T), cam, T)
        samples = mesh_samples(tsdf.extract_mesh(), 100_000)
        in_gap = (samples[:, 0] > 2.05) & (samples[:, 0] < 2.33) & (np.abs(samples[:, 1]) < 0.5) & (samples[:, 2] > 0.5)
        return np.mean(in_gap), np.mean(scene.distance(samples))

    area, accuracy = lid()
    assert area < 0.006 and accuracy < 0.0015
    real = K.incidence_factors
    monkeypatch.setattr(K, "incidence_factors",
                        lambda *args: (real(*args)[0], np.zeros(real(*args)[1].shape, np.float32)))
    area_without, accuracy_without = lid()
    assert area_without > 3 * area and accuracy_without > 2 * accuracy
