"""Every output flag of `volexplore explore`, in every combination, in 2D and 3D: each
file is written and reads back (the recording through Rerun's own reader), the summary
first, and a failing output loses none of the others."""

import itertools
import json

import numpy as np
import open3d as o3d
import pytest

import volexplore as vx
from volexplore import runner
from volexplore.cli import main
from volexplore.report import read_recording

from test_explore3d import SMALL, two_rooms

COMBOS = list(itertools.product([False, True], repeat=3))  # summary, map, mesh


def scene_args(mode, tmp_path):
    if mode == "2d":
        return ["circles", "--steps", "2"]
    config = tmp_path / "small.toml"
    config.write_text(SMALL)
    return [str(two_rooms(tmp_path / "rooms.ply")), "--config", str(config), "--steps", "2"]


@pytest.mark.parametrize("mode", ["2d", "3d"])
def test_every_combination_of_output_flags(mode, tmp_path):
    base = scene_args(mode, tmp_path)
    for k, (summary, save_map, save_mesh) in enumerate(COMBOS):
        out = tmp_path / f"run{k}"
        args = ["explore"] + base + ["--record", str(out / "run.rrd"), "--quiet"]
        args += ["--summary", str(out / "run.json")] if summary else []
        args += ["--save-map", str(out / "map")] if save_map else []
        args += ["--save-mesh", str(out / "mesh.ply")] if save_mesh else []
        assert main(args) == 0, args
        rec = read_recording(out / "run.rrd")
        assert list(rec.metrics["coverage"].step) == [0, 1, 2]
        if summary:
            data = json.loads((out / "run.json").read_text())
            assert data["mode"] == mode and data["steps"] == 2 and "output_errors" not in data
            # Ground truth: the clearance kept (3D: the radius; 2D: the radius less half a voxel).
            assert data["min_clearance_m"] >= (0.2 - 0.025 if mode == "2d" else 0.2)
            assert data.get("map_file") == (str(out / "map.npz") if save_map else None)
        if save_map:
            loaded = vx.GaussianTSDF.load(out / "map.npz")
            assert loaded.num_blocks > 0 and loaded.num_seen_cells > 0
            assert (loaded.slice_height is not None) == (mode == "2d")
        if save_mesh:
            mesh = o3d.io.read_triangle_mesh(str(out / "mesh.ply"))
            assert len(mesh.triangles) > 10
            z = np.asarray(mesh.vertices)[:, 2]
            if mode == "2d":  # the slice's contour extruded one voxel high around z = 0.5
                assert 0.45 < z.min() and z.max() < 0.55
        assert (out / "map.npz").exists() == save_map and (out / "mesh.ply").exists() == save_mesh


def test_a_failing_output_loses_none_of_the_others(tmp_path, monkeypatch, capsys):
    def broken(path, mesh):
        raise OSError("disk full")

    monkeypatch.setattr(runner, "write_mesh", broken)
    out = tmp_path / "run"
    code = main(["explore", "circles", "--steps", "2", "--quiet",
                 "--record", str(out / "run.rrd"), "--summary", str(out / "run.json"),
                 "--save-map", str(out / "map.npz"), "--save-mesh", str(out / "mesh.ply")])
    assert code == 1
    data = json.loads((out / "run.json").read_text())
    assert data["steps"] == 2 and "disk full" in data["output_errors"][str(out / "mesh.ply")]
    assert vx.GaussianTSDF.load(out / "map.npz").num_blocks > 0
    assert read_recording(out / "run.rrd").metrics
    assert "mesh file" in capsys.readouterr().err


def test_mesh_of_a_map_without_a_surface_is_empty():
    """No zero crossing (only free space seen, or nothing at all): an empty mesh, not a crash."""
    cam = vx.PinholeCamera.from_fov(64, 48, 58.0, min_range=0.3, max_range=6.0)
    for slice_height in (None, 0.5):
        tsdf = vx.GaussianTSDF(0.05, slice_height=slice_height)
        assert len(tsdf.extract_mesh().triangles) == 0
        tsdf.mark_free(np.zeros((1, 3)), 0.3)
        assert len(tsdf.extract_mesh().triangles) == 0
    tsdf = vx.GaussianTSDF(0.05)
    tsdf.integrate(np.full(cam.shape, np.inf, np.float32), cam, np.eye(4))  # REP 117: nothing within range
    assert tsdf.num_seen_cells > 0 and len(tsdf.extract_mesh().triangles) == 0
