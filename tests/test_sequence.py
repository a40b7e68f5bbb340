"""``volexplore map DIR`` on small sequences that the tests write themselves (rendered from a
generated room, 16-bit PNGs) in Open3D's layout and in TUM RGB-D's, and its errors."""

import json
import shutil

import numpy as np
import open3d as o3d
import pytest

import volexplore as vx
from volexplore.cli import main
from volexplore.demo_sequence import write_demo_sequence, write_log
from volexplore.evaluation import mesh_samples
from volexplore.tsdf import VoxelState

FRAMES = 8
VOXEL = 0.04


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    root = tmp_path_factory.mktemp("sequences")
    return {layout: (root / layout, write_demo_sequence(root / layout, layout, num_frames=FRAMES))
            for layout in ("open3d", "tum")}


def reference_map(info, scale, every=1):
    """The frames fused by hand through volexplore's own form (world-from-camera poses,
    float32 metres, NaN for no return), with the camera moved to volexplore's pixel convention."""
    cam = info["camera"]
    camera = vx.PinholeCamera(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, min_range=0.0, max_range=3.0)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=4 * VOXEL)
    for T, d in list(zip(info["poses"], info["depth"]))[::every]:
        units = np.round(np.nan_to_num(d, nan=0.0) * scale).astype(np.uint16)
        metres = units.astype(np.float32) / np.float32(scale)
        metres[units == 0] = np.nan
        metres[metres > 3.0] = np.inf
        tsdf.integrate(metres, camera, T)
    return tsdf


def same_map(a, b):
    ca, ma, va, sa = a.voxels()
    cb, mb, vb, sb = b.voxels()
    oa = np.lexsort(np.round(ca / VOXEL).astype(np.int64).T[::-1])
    ob = np.lexsort(np.round(cb / VOXEL).astype(np.int64).T[::-1])
    np.testing.assert_array_equal(ca[oa], cb[ob])
    np.testing.assert_array_equal(sa[oa], sb[ob])
    np.testing.assert_allclose(ma[oa], mb[ob], atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(va[oa], vb[ob], rtol=1e-5, equal_nan=True)


@pytest.mark.parametrize("layout", ["open3d", "tum"])
def test_map_dir_round_trip_in_both_layouts(sequences, layout, tmp_path, capsys):
    root, info = sequences[layout]
    out = tmp_path / "out"
    args = ["map", str(root), "--intrinsic", str(info["intrinsic_path"]), "--voxel-size", str(VOXEL),
            "--save-mesh", str(out / "mesh.ply"), "--save-map", str(out / "map.npz"),
            "--summary", str(out / "summary.json"), "--record", str(out / "run.rrd"), "--quiet"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert f"fused {FRAMES} of {FRAMES} frames" in text and f"({layout} layout)" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["layout"] == layout and summary["fused"] == FRAMES
    assert summary["depth_scale"] == (1000.0 if layout == "open3d" else 5000.0)

    # The saved map is the one fused by hand from the same frames and poses (TUM: the nearest
    # ground-truth pose in time, not the stray poses written between the frames).
    tsdf = vx.GaussianTSDF.load(out / "map.npz")
    same_map(tsdf, reference_map(info, summary["depth_scale"]))
    assert summary["tsdf_cells"] == tsdf.num_tsdf_cells > 10_000

    # The mesh is the room's surface, within a quarter voxel on average, and carries the variance.
    mesh = o3d.io.read_triangle_mesh(str(out / "mesh.ply"))
    assert len(mesh.triangles) == summary["mesh_triangles"] > 1000
    assert np.mean(info["scene"].distance(mesh_samples(mesh, 5000))) < 0.25 * VOXEL
    variance = o3d.t.io.read_point_cloud(str(out / "mesh.ply")).point["variance"].numpy().reshape(-1)
    np.testing.assert_allclose(variance, tsdf.interpolated_variance(np.asarray(mesh.vertices)), rtol=1e-5)
    lo, mid, hi = summary["vertex_std_mm_percentiles_5_50_95"]
    assert 0 < lo < mid < hi and mid == pytest.approx(np.median(np.sqrt(variance)) * 1000, rel=1e-3)

    # The recording holds the fused frames, the poses and the mesh.
    from rerun.chunk import RrdReader

    entities = {c.entity_path for c in RrdReader(str(out / "run.rrd")).stream()}
    assert {"/world/sensor", "/world/sensor/depth", "/world/map/mesh", "/world/map/tsdf_points"} <= entities


def test_every_and_the_intrinsic_flags(sequences, tmp_path, capsys):
    root, info = sequences["open3d"]
    K = info["intrinsic"]
    out = tmp_path / "s.json"
    assert main(["map", str(root), "--fx", str(K[0, 0]), "--fy", str(K[1, 1]), "--cx", str(K[0, 2]),
                 "--cy", str(K[1, 2]), "--voxel-size", str(VOXEL), "--every", "3", "--save-map",
                 str(tmp_path / "m.npz"), "--summary", str(out), "--quiet"]) == 0
    summary = json.loads(out.read_text())
    assert summary["fused"] == 3 and summary["frames"] == FRAMES and summary["every"] == 3
    same_map(vx.GaussianTSDF.load(tmp_path / "m.npz"), reference_map(info, 1000.0, every=3))
    assert main(["map", str(root), "--intrinsic", str(info["intrinsic_path"]), "--voxel-size", "0.05",
                 "--trunc-pos", "0.15", "--trunc-neg", "0.07", "--depth-min", "0.9", "--depth-max", "1.8",
                 "--noise", "3e-3", "--depth-scale", "1000", "--save-map", str(tmp_path / "m2.npz"), "--quiet"]) == 0
    m = vx.GaussianTSDF.load(tmp_path / "m2.npz")
    assert (m.voxel_size, m.trunc_pos, m.trunc_neg, m.depth_min, m.noise_coeff) == (0.05, 0.15, 0.07, 0.9, 3e-3)
    centres, *_ = m.voxels(VoxelState.TSDF)
    assert len(centres) > 0
    # A depth-independent noise: every voxel in front of a surface (no taper) has a variance of
    # at least (alpha-weighted) 0.02^2 / frames and at most 0.02^2, whatever its depth (eq. 7,
    # 10 with lambda = 0.02; the Kinect model gives 1.4e-3 z^2 instead).
    assert main(["map", str(root), "--intrinsic", str(info["intrinsic_path"]), "--noise", "constant:0.02",
                 "--save-map", str(tmp_path / "m3.npz"), "--quiet"]) == 0
    m = vx.GaussianTSDF.load(tmp_path / "m3.npz")
    assert (m.noise_model, m.noise_coeff) == ("constant", 0.02)
    _, mean, var, _ = m.voxels(VoxelState.TSDF)
    var = var[mean >= 0.0]
    assert var.max() <= 0.02 ** 2 * (1 + 1e-5) and var.min() >= 0.25 * 0.02 ** 2 / FRAMES * (1 - 1e-5)


def copy_sequence(sequences, layout, tmp_path):
    root = tmp_path / layout
    shutil.copytree(sequences[layout][0], root)
    return root


def run_error(capsys, args):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("volexplore: error: ") and "\n" not in err
    return err


def test_bad_sequences_are_one_line_errors_naming_the_file(sequences, tmp_path, capsys):
    info = sequences["open3d"][1]
    intr = ["--intrinsic", str(info["intrinsic_path"]), "--quiet"]

    root = copy_sequence(sequences, "open3d", tmp_path / "a")
    write_log(root / "trajectory.log", info["poses"][:5])
    err = run_error(capsys, ["map", str(root)] + intr)
    assert "trajectory.log: 5 poses for 8 depth frames" in err

    bad = info["poses"].copy()
    bad[3, 0, 0] = np.nan
    write_log(root / "trajectory.log", bad)
    assert "trajectory.log line 16: pose 3 must be finite" in run_error(capsys, ["map", str(root)] + intr)
    bad = info["poses"].copy()
    bad[2, :3, :3] *= 1.1
    write_log(root / "trajectory.log", bad)
    assert "trajectory.log line 11: pose 2 rotation block is not orthonormal" in \
        run_error(capsys, ["map", str(root)] + intr)
    write_log(root / "trajectory.log", info["poses"])

    (root / "depth" / "000004.png").write_bytes(b"garbage")
    assert "000004.png: not a readable image" in run_error(capsys, ["map", str(root)] + intr)
    o3d.t.io.write_image(str(root / "depth" / "000004.png"),
                         o3d.t.geometry.Image(o3d.core.Tensor(np.zeros((120, 160), np.uint8))))
    assert "000004.png: depth images must be 16-bit single-channel, got uint8" in \
        run_error(capsys, ["map", str(root)] + intr)
    o3d.t.io.write_image(str(root / "depth" / "000004.png"),
                         o3d.t.geometry.Image(o3d.core.Tensor(np.zeros((60, 80), np.uint16))))
    err = run_error(capsys, ["map", str(root)] + intr)
    assert "000004.png: 80x60 depth image, but the intrinsics of" in err and "camera.json are for 160x120" in err
    K = info["intrinsic"]
    flags = ["--fx", str(K[0, 0]), "--fy", str(K[1, 1]), "--cx", str(K[0, 2]), "--cy", str(K[1, 2]), "--quiet"]
    err = run_error(capsys, ["map", str(root)] + flags)
    assert "000004.png: 80x60 depth image, but the intrinsics given" in err
    assert "and the first frame open3d/depth/000000.png are for 160x120" in err
    # The PrimeSense defaults (cx = 319.5) do not fit 160 x 120 images.
    err = run_error(capsys, ["map", str(root), "--quiet"])
    assert "000000.png: 160x120 depth image, but the principal point (319.5, 239.5)" in err and "PrimeSense" in err

    root = copy_sequence(sequences, "tum", tmp_path / "b")
    first = sorted((root / "depth").glob("*.png"))[0]
    first.unlink()
    assert f"{first.name}: depth frame missing" in run_error(capsys, ["map", str(root)] + intr)
    gt = (root / "groundtruth.txt").read_text().splitlines()
    fields = gt[4].split()
    fields[7] = "0.9"  # qw: not a unit quaternion
    (root / "groundtruth.txt").write_text("\n".join(gt[:4] + [" ".join(fields)] + gt[5:]) + "\n")
    assert "groundtruth.txt line 5: the rotation is not a unit quaternion" in \
        run_error(capsys, ["map", str(root)] + intr)
    fields[7] = "nan"
    (root / "groundtruth.txt").write_text("\n".join(gt[:4] + [" ".join(fields)] + gt[5:]) + "\n")
    assert "groundtruth.txt line 5: non-finite pose" in run_error(capsys, ["map", str(root)] + intr)
    (root / "groundtruth.txt").unlink()
    assert "depth.txt but no groundtruth.txt" in run_error(capsys, ["map", str(root)] + intr)

    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no sequence found" in run_error(capsys, ["map", str(empty)])
    assert "give --intrinsic or --fx/--fy/--cx/--cy, not both" in \
        run_error(capsys, ["map", str(root), "--intrinsic", "x.json", "--fx", "500"])
    assert "x.json: intrinsic file missing" in run_error(capsys, ["map", str(root), "--intrinsic", "x.json"])
    (tmp_path / "bad.json").write_text("{")
    assert "bad.json: not an Open3D PinholeCameraIntrinsic JSON" in \
        run_error(capsys, ["map", str(root), "--intrinsic", str(tmp_path / "bad.json")])
    assert "--every must be >= 1" in run_error(capsys, ["map", str(root), "--every", "0"])
    assert "--noise must be" in run_error(capsys, ["map", str(root), "--noise", "-1"])
    assert "--fx, --every apply only when SCENE is a sequence folder" in \
        run_error(capsys, ["map", "office", "--fx", "500", "--every", "2"])
    assert "--views applies to scenes, not to the sequence folder" in run_error(capsys, ["map", str(root), "--views", "3"])


def test_tum_associations_and_skipped_frames(sequences, tmp_path, capsys):
    """associations.txt (rgb first, then depth) is read; frames without a ground-truth pose within
    20 ms are skipped and counted, not matched to a far pose."""
    root = copy_sequence(sequences, "tum", tmp_path)
    lines = [ln.split() for ln in (root / "depth.txt").read_text().splitlines() if not ln.startswith("#")]
    assoc = [f"{t} rgb/{t}.png {t} {name}" for t, name in lines]
    assoc.append("2000.0 rgb/late.png 2000.0 depth/late.png")  # no pose near t = 2000
    (root / "associations.txt").write_text("\n".join(assoc) + "\n")
    (root / "depth.txt").unlink()
    out = tmp_path / "s.json"
    assert main(["map", str(root), "--intrinsic", str(sequences["tum"][1]["intrinsic_path"]),
                 "--voxel-size", str(VOXEL), "--summary", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "note: 1 frames of associations.txt have no ground-truth pose within 0.02 s: skipped" in text
    assert json.loads(out.read_text())["fused"] == FRAMES


def test_the_log_reader_agrees_with_open3ds_own(sequences):
    """Open3D's read_pinhole_camera_trajectory turns the .log's world-from-camera matrices into
    camera-from-world extrinsics: the inverses of the poses this reader returns."""
    from volexplore.sequence import read_log

    root, info = sequences["open3d"]
    poses = read_log(root / "trajectory.log")
    np.testing.assert_allclose(np.array(poses), info["poses"], atol=1e-15)
    trajectory = o3d.io.read_pinhole_camera_trajectory(str(root / "trajectory.log"))
    assert len(trajectory.parameters) == FRAMES
    for T, params in zip(poses, trajectory.parameters):
        np.testing.assert_allclose(params.extrinsic @ T, np.eye(4), atol=1e-12)
