"""The uncertainty as output: the variance mesh (PLY with the scalar), voxel point clouds,
the trilinear signed-distance lookup, and versioned map files."""

import json
import zipfile

import numpy as np
import open3d as o3d
import pytest

import volexplore as vx
from volexplore.errors import InputError, MapFileError
from volexplore.tsdf import VoxelState, write_variance_ply

VOXEL = 0.05


def camera():
    return vx.PinholeCamera.from_fov(64, 48, 58.0, min_range=0.3, max_range=6.0)


def tilted_map():
    """A wall at z = 2.013 (between voxel centres) seen from three poses: variances differ from
    voxel to voxel."""
    cam = camera()
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.2)
    for dx, r in ((0.0, 2.0), (0.1, 1.9), (-0.2, 2.1)):
        T = np.eye(4)
        T[0, 3] = dx
        T[2, 3] = 2.013 - r
        tsdf.integrate(np.full(cam.shape, r, np.float32), cam, T)
    return tsdf


def voxel_table(tsdf):
    centres, mean, var, state = tsdf.voxels(VoxelState.TSDF)
    keys = np.round(centres / tsdf.voxel_size).astype(np.int64)
    return {tuple(k): (m, v) for k, m, v in zip(keys, mean, var)}


def brute_force(table, p, voxel):
    """Trilinear interpolation by the definition, corner by corner."""
    g = p / voxel
    b = np.floor(g).astype(np.int64)
    f = g - b
    dist = var = 0.0
    for corner in np.ndindex(2, 2, 2):
        w = np.prod([f[a] if corner[a] else 1.0 - f[a] for a in range(3)])
        if w == 0.0:
            continue
        key = tuple(b + np.array(corner))
        if key not in table:
            return np.nan, np.nan, False
        dist += w * table[key][0]
        var += w * w * table[key][1]
    return dist, var, True


def test_signed_distance_is_the_trilinear_interpolation_of_the_means():
    tsdf = tilted_map()
    table = voxel_table(tsdf)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, 300), rng.uniform(-0.4, 0.4, 300), rng.uniform(1.6, 2.3, 300)])
    dist, var, valid = tsdf.signed_distance(pts)
    expected = np.array([brute_force(table, p, VOXEL) for p in pts])
    np.testing.assert_array_equal(valid, expected[:, 2].astype(bool))
    assert 50 < valid.sum() < 300  # points inside and outside the band
    np.testing.assert_allclose(dist[valid], expected[valid, 0], atol=1e-6)
    np.testing.assert_allclose(var[valid], expected[valid, 1], rtol=1e-6)
    assert np.isnan(dist[~valid]).all() and np.isnan(var[~valid]).all()


def test_signed_distance_of_a_wall_is_the_distance_to_it():
    """One noise-free view of a wall at z = 2: every voxel's mean is 2 - z, so the trilinear
    lookup is exact anywhere in the band (a hand computation)."""
    cam = camera()
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.2)
    tsdf.integrate(np.full(cam.shape, 2.0, np.float32), cam, np.eye(4))
    pts = np.array([[0.013, -0.021, 1.87], [0.2, 0.1, 1.951], [-0.1, 0.05, 2.04]])
    dist, var, valid = tsdf.signed_distance(pts)
    assert valid.all()
    np.testing.assert_allclose(dist, 2.0 - pts[:, 2], atol=1e-6)
    assert (var > 0).all()
    with pytest.raises(InputError, match="shape"):
        tsdf.signed_distance(np.zeros(3))


def test_variance_mesh_vertices_interpolate_their_edge_voxels_and_the_ply_keeps_the_scalar(tmp_path):
    tsdf = tilted_map()
    table = voxel_table(tsdf)
    mesh = tsdf.extract_variance_mesh()
    plain = tsdf.extract_mesh()
    v = mesh.vertex.positions.numpy().astype(np.float64)
    assert len(v) == len(plain.vertices) > 100
    variance = mesh.vertex["variance"].numpy().reshape(-1)
    # A marching-cubes vertex lies on the edge between two voxel centres: linear interpolation.
    for p, got in zip(v[::7], variance[::7]):
        g = p / VOXEL
        axis = int(np.argmax(np.abs(g - np.round(g))))
        lo = np.round(g).astype(np.int64)
        lo[axis] = int(np.floor(g[axis]))
        hi = lo.copy()
        hi[axis] += 1
        t = g[axis] - lo[axis]
        expected = (1 - t) * table[tuple(lo)][1] + t * table[tuple(hi)][1]
        assert got == pytest.approx(expected, rel=1e-4)
    colours = mesh.vertex.colors.numpy()
    assert colours.shape == (len(v), 3) and colours.min() >= 0 and colours.max() <= 1
    darkest, brightest = np.argmin(variance), np.argmax(variance)
    assert colours[darkest].sum() < colours[brightest].sum()  # viridis: dark = certain

    path = write_variance_ply(tmp_path / "var.ply", mesh)
    back = o3d.t.io.read_point_cloud(str(path))  # Open3D's reader keeps the custom property
    np.testing.assert_array_equal(back.point["variance"].numpy().reshape(-1), variance)
    np.testing.assert_allclose(back.point.positions.numpy(), v, atol=1e-6)
    legacy = o3d.io.read_triangle_mesh(str(path))
    assert len(legacy.triangles) == len(plain.triangles) and legacy.has_vertex_colors()


def test_an_empty_map_gives_empty_outputs(tmp_path):
    tsdf = vx.GaussianTSDF(VOXEL)
    mesh = tsdf.extract_variance_mesh()
    assert len(mesh.vertex.positions) == 0 and len(mesh.vertex["variance"]) == 0
    back = o3d.io.read_triangle_mesh(str(write_variance_ply(tmp_path / "empty.ply", mesh)))
    assert len(back.vertices) == 0 and len(back.triangles) == 0
    dist, var, valid = tsdf.signed_distance(np.zeros((2, 3)))
    assert np.isnan(dist).all() and np.isnan(var).all() and not valid.any()
    assert len(tsdf.signed_distance(np.zeros((0, 3)))[0]) == 0
    for which in ("tsdf", "free", "frontier"):
        assert len(tsdf.point_cloud(which).point.positions) == 0


def test_voxel_point_clouds_of_each_state():
    cam = camera()
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.2)
    tsdf.integrate(np.full(cam.shape, 2.0, np.float32), cam, np.eye(4))
    stats = tsdf.statistics()
    pcd = tsdf.point_cloud("tsdf")
    assert isinstance(pcd, o3d.t.geometry.PointCloud)
    centres, mean, var, _ = tsdf.voxels(VoxelState.TSDF)
    assert len(pcd.point.positions) == stats.tsdf_cells
    np.testing.assert_allclose(pcd.point.positions.numpy(), centres, atol=1e-6)
    np.testing.assert_allclose(pcd.point["mean"].numpy().reshape(-1), mean, atol=1e-7)
    np.testing.assert_allclose(pcd.point["variance"].numpy().reshape(-1), var, rtol=1e-6)
    assert (pcd.point["state"].numpy() == VoxelState.TSDF).all()
    free = tsdf.point_cloud("free")
    assert len(free.point.positions) == stats.seen_cells - stats.tsdf_cells > 0
    assert "variance" not in free.point and (free.point["state"].numpy() == VoxelState.SEEN_FREE).all()
    lo, hi = np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 3.0])
    frontier = tsdf.point_cloud("frontier", lo, hi)
    expected = tsdf.frontiers(lo, hi)
    assert len(frontier.point.positions) == len(expected) > 0
    np.testing.assert_allclose(np.sort(frontier.point.positions.numpy(), axis=0), np.sort(expected, axis=0),
                               atol=1e-6)
    _, _, st = tsdf.query(expected)
    assert (st == VoxelState.UNKNOWN).all()
    assert len(tsdf.point_cloud("frontier").point.positions) > 0  # default box: the allocated blocks
    with pytest.raises(InputError, match="which"):
        tsdf.point_cloud("occupied")


def _rewrite(path, out, **changes):
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    for key, value in changes.items():
        if key == "meta":
            meta.update(value)
        else:
            arrays[key] = value
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez_compressed(out, **arrays)
    return out


def test_map_files_are_versioned_and_damaged_files_are_clear_errors(tmp_path):
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.2, depth_min=0.4, noise_coeff=2e-3)
    cam = camera()
    tsdf.integrate(np.full(cam.shape, 2.0, np.float32), cam, np.eye(4))
    path = tsdf.save(tmp_path / "map.npz")
    loaded = vx.GaussianTSDF.load(path)
    assert loaded.config() == tsdf.config() and loaded.depth_min == 0.4 and loaded.noise_coeff == 2e-3
    assert loaded.statistics() == tsdf.statistics()
    with np.load(path) as data:
        assert json.loads(str(data["meta"]))["version"] == 2

    # Version 1 files (before depth_min and noise_coeff were saved) still load, with the defaults.
    meta1 = {k: v for k, v in tsdf.config().items() if k not in ("depth_min", "noise_coeff")}
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["meta"] = np.array(json.dumps({"format": "volexplore-gaussian-tsdf", "version": 1, **meta1}))
    np.savez_compressed(tmp_path / "v1.npz", **arrays)
    old = vx.GaussianTSDF.load(tmp_path / "v1.npz")
    assert old.depth_min == 0.0 and old.noise_coeff == 1.425e-3 and old.statistics() == tsdf.statistics()

    with pytest.raises(MapFileError, match=r"v99\.npz.*format version 99.*reads versions 1, 2"):
        vx.GaussianTSDF.load(_rewrite(path, tmp_path / "v99.npz", meta={"version": 99}))
    with pytest.raises(MapFileError, match="not a volexplore map file.*'other'"):
        vx.GaussianTSDF.load(_rewrite(path, tmp_path / "other.npz", meta={"format": "other"}))
    with pytest.raises(MapFileError, match="unknown map settings.*'colour'"):
        vx.GaussianTSDF.load(_rewrite(path, tmp_path / "extra.npz", meta={"colour": 1}))
    with pytest.raises(MapFileError, match="bad map settings.*voxel_size"):
        vx.GaussianTSDF.load(_rewrite(path, tmp_path / "neg.npz", meta={"voxel_size": -1.0}))
    with np.load(path) as data:
        state = data["state"].copy()
        mean = data["mean"].copy()
    state.reshape(-1)[0] = 7
    with pytest.raises(MapFileError, match="states must be 0, 1 or 2"):
        vx.GaussianTSDF.load(_rewrite(path, tmp_path / "state.npz", state=state))
    with pytest.raises(MapFileError, match="mean must be a float32 array of shape"):
        vx.GaussianTSDF.load(_rewrite(path, tmp_path / "shape.npz", mean=mean[:, :2]))
    np.savez_compressed(tmp_path / "partial.npz", meta=np.array("{}"))
    with pytest.raises(MapFileError, match="no keys, mean, precision, state"):
        vx.GaussianTSDF.load(tmp_path / "partial.npz")

    raw = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(MapFileError, match=r"cut\.npz is not a readable volexplore map file"):
        vx.GaussianTSDF.load(tmp_path / "cut.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(MapFileError, match=r"junk\.npz is not a readable"):
        vx.GaussianTSDF.load(tmp_path / "junk.npz")
    # A member's compressed bytes damaged inside an intact zip directory.
    with zipfile.ZipFile(path) as z:
        infos = {i.filename: i for i in z.infolist()}
    damaged = bytearray(raw)
    info = infos["mean.npy"]
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 10
    damaged[start: start + 20] = b"\x00" * 20
    (tmp_path / "bits.npz").write_bytes(bytes(damaged))
    with pytest.raises(MapFileError, match=r"bits\.npz"):
        vx.GaussianTSDF.load(tmp_path / "bits.npz")
