"""Recorder -> .rrd -> report round trip on small synthetic runs (fast, no Open3D)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from volexplore.errors import InputError, VolexploreError
from volexplore.recorder import Recorder
from volexplore.report import read_recording, view, write_report

H, W = 40, 60
EXTENT = (-3.0, 3.0, -2.0, 2.0)
CONFIG_2D = {"scene": "intel", "seed": 7, "voxel_size": 0.05, "planner": {"horizon": 3, "samples": [1, 2]}}
CONFIG_3D = {"scene": "office", "seed": 1, "camera": {"width": 640, "height": 480}}


def metrics_at(k: int) -> dict[str, float]:
    rng = np.random.default_rng(k)
    return {
        "entropy": 1000.0 * 0.9 ** k + rng.random(),
        "average_entropy": 1.5 - 0.03 * k + 0.01 * rng.random(),
        "tsdf_cells": float(100 + 37 * k),
        "seen_cells": float(400 + 211 * k),
        "coverage": min(1.0, k / 19.0) * 0.9,
        "plan_time_s": 0.05 + 0.01 * rng.random(),
        "path_length_m": 0.25 * k,
        "mutual_information": 1.0 / (k + 1),
    }


def sim_time_at(k: int) -> float:
    return 1.7 * k


def pose(x: float, y: float, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def box_mesh(size=(6.0, 4.0, 2.5)):
    v = np.array([[x, y, z] for x in (0, size[0]) for y in (0, size[1]) for z in (0, size[2])], float)
    t = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, t


def random_map(rng, k: int):
    yy, xx = np.mgrid[0:H, 0:W]
    radius = 5 + 2 * k
    seen = np.hypot(xx - W / 2, yy - H / 2) < radius
    state = np.where(seen, 1, 0).astype(np.uint8)
    state[seen & (rng.random((H, W)) < 0.3)] = 2
    mean = rng.uniform(-0.1, 0.1, (H, W))
    variance = 10 ** rng.uniform(-4, -1, (H, W))
    return mean, variance, state


def write_2d(path: Path, steps: int = 20) -> Path:
    rng = np.random.default_rng(0)
    with Recorder(path, config=CONFIG_2D, recording_name="synthetic-2d", two_d=True) as rec:
        v, t = box_mesh()
        occ = np.zeros((H, W), bool)
        occ[[0, -1]] = True
        rec.log_scene(v, t, occupancy_image=occ)
        traj = []
        for k in range(steps):
            T = pose(-2.0 + 0.2 * k, 0.3 * np.sin(k))
            traj.append(T[:3, 3])
            rec.log_step(k, sim_time_at(k), T_world_body=T, T_world_sensor=T @ pose(0.1, 0, 0.2),
                         trajectory=np.array(traj), metrics=metrics_at(k))
            rec.log_returns(rng.normal(size=(30, 3)))
            rec.log_depth(rng.uniform(0.3, 4.0, 64), None, 5.0)
            if k % 4 == 0 or k == steps - 1:
                rec.log_map_2d(*random_map(rng, k), EXTENT)
            rec.log_frontiers(rng.normal(size=(10, 3)))
            rec.log_plan(rng.normal(size=(40, 2, 3)), np.array(traj[-3:]))
            rec.log_text(f"step {k}", level="info")
    return path


def write_3d(path: Path, steps: int = 12) -> Path:
    rng = np.random.default_rng(1)
    K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
    with Recorder(path, config=CONFIG_3D, two_d=False) as rec:
        rec.log_scene(*box_mesh())
        traj = []
        for k in range(steps):
            T = pose(1.0 + 0.3 * k, 2.0, 1.0)
            traj.append(T[:3, 3])
            rec.log_step(k, sim_time_at(k), T_world_body=T, T_world_sensor=T, trajectory=np.array(traj),
                         metrics=metrics_at(k))
            if k % 6 == 0:
                depth = rng.uniform(0.5, 5.0, (480, 640))
                depth[:5] = np.nan
                rec.log_depth(depth, K, 6.0)
            if k == steps - 1:
                n = 60_000  # above the 50k cap
                pts = np.c_[rng.uniform(0, 6, n), rng.uniform(0, 4, n), rng.uniform(0, 2.5, n)]
                mv = rng.uniform(0, 4, (300, 3))
                mt = rng.integers(0, 300, (100, 3))
                rec.log_map_3d(mv, mt, pts, 10 ** rng.uniform(-4, -1, n))
    return path


@pytest.fixture(scope="module")
def run2d(tmp_path_factory) -> Path:
    return write_2d(tmp_path_factory.mktemp("rec2d") / "sub" / "run2d.rrd")


@pytest.fixture(scope="module")
def run3d(tmp_path_factory) -> Path:
    return write_3d(tmp_path_factory.mktemp("rec3d") / "run3d.rrd")


def check_png(path: Path, min_w: int = 300, min_h: int = 200) -> None:
    assert path.is_file() and path.stat().st_size > 5_000, path
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        w, h = im.size
        assert min_w <= w <= 4000 and min_h <= h <= 4000, (path, im.size)
        assert len(set(np.asarray(im.convert("L")).ravel()[::97].tolist())) > 3  # not blank


# ---------------------------------------------------------------------- round trip


def test_metrics_round_trip_exactly(run2d):
    rec = read_recording(run2d)
    assert rec.complete and rec.two_d is True
    assert rec.application_id == "volexplore"
    assert set(rec.metrics) == set(metrics_at(0))
    for name in metrics_at(0):
        s = rec.metrics[name]
        np.testing.assert_array_equal(s.step, np.arange(20))
        np.testing.assert_array_equal(s.values, [metrics_at(k)[name] for k in range(20)])
        np.testing.assert_allclose(s.sim_time, [sim_time_at(k) for k in range(20)], rtol=0, atol=1e-9)


def test_config_round_trips_and_id_is_deterministic(run2d, tmp_path):
    rec = read_recording(run2d)
    assert rec.config == CONFIG_2D
    other = Recorder(tmp_path / "again.rrd", config=dict(reversed(list(CONFIG_2D.items()))), two_d=True)
    different = Recorder(tmp_path / "other.rrd", config={**CONFIG_2D, "seed": 8}, two_d=True)
    other.close()
    different.close()
    assert other.recording_id == rec.recording_id
    assert different.recording_id != rec.recording_id


def test_map_snapshots_and_poses(run2d):
    rec = read_recording(run2d)
    assert [s.step for s in rec.snapshots] == [0, 4, 8, 12, 16, 19]
    s = rec.snapshots[-1]
    assert s.mean_rgb.shape == (H, W, 3) and s.mean_rgb.dtype == np.uint8
    assert s.variance_rgb.shape == (H, W, 3)
    assert s.extent == EXTENT
    assert s.robot_xy == pytest.approx((-2.0 + 0.2 * 19, 0.3 * np.sin(19)))
    assert s.sim_time == pytest.approx(sim_time_at(19))
    assert s.log10_variance_range[0] < s.log10_variance_range[1]
    # unknown cells are grey; the image is flipped so that row 0 is the top (largest y)
    assert (rec.snapshots[0].mean_rgb[0, 0] == 128).all()
    assert (rec.snapshots[0].variance_rgb[0, 0] == 128).all()
    assert rec.robot.values.shape == (20, 3)
    np.testing.assert_array_equal(rec.robot.step, np.arange(20))


def test_frontier_clusters_and_the_global_goal_round_trip(tmp_path):
    """The frontier points keep their cluster colours, and each map snapshot carries the
    global layer's goal (target cluster, viewpoints, tour) logged last at or before its step:
    the report draws them on the snapshot."""
    from volexplore.recorder import CLUSTER_COLORS
    path = tmp_path / "goal.rrd"
    frontiers = np.array([[0.0, 0.0, 0.5], [1.0, 0.0, 0.5], [2.0, 1.0, 0.5]])
    tour = np.array([[0.0, 0.0, 0.5], [0.5, 0.5, 0.5], [3.0, 2.0, 0.5]])  # the robot, two stops
    with Recorder(path, config={}, two_d=True) as rec:
        for k in range(3):
            rec.log_step(k, float(k), metrics={"entropy": 1.0})
            if k == 1:  # the global layer chose step 1 (the tree chose 0 and 2: empty goals)
                rec.log_goal(frontiers[:2], np.array([[0.5, 0.5, 0.5]]), tour)
            else:
                rec.log_goal(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
            rec.log_map_2d(*random_map(np.random.default_rng(k), k), EXTENT)
            rec.log_frontiers(frontiers, np.array([0, 0, 9]))
    snaps = read_recording(path).snapshots
    assert [len(s.viewpoints) for s in snaps] == [0, 1, 0]
    np.testing.assert_allclose(snaps[1].target, frontiers[:2])
    np.testing.assert_allclose(snaps[1].viewpoints, [[0.5, 0.5, 0.5]])
    np.testing.assert_allclose(snaps[1].tour, tour)
    assert [len(s.tour) for s in snaps] == [0, 3, 0]
    np.testing.assert_array_equal(snaps[1].frontier_colors, CLUSTER_COLORS[[0, 0, 1]])
    with pytest.raises(InputError, match="frontier clusters"):
        with Recorder(tmp_path / "bad.rrd", config={}, two_d=True) as rec:
            rec.log_frontiers(frontiers, np.array([0, 1]))


def test_colour_convention_flip(tmp_path):
    """A TSDF cell in the bottom row of the array (smallest y) lands in the last image row."""
    mean = np.zeros((4, 5))
    var = np.ones((4, 5))
    state = np.zeros((4, 5), np.uint8)
    state[0, 2] = 2
    with Recorder(tmp_path / "flip.rrd", config={}, two_d=True) as rec:
        rec.log_step(0, 0.0, metrics={"entropy": 1.0})
        rec.log_map_2d(mean, var, state, (0, 5, 0, 4))
    img = read_recording(tmp_path / "flip.rrd").snapshots[0].mean_rgb
    not_grey = np.argwhere((img != 128).any(axis=2))
    assert not_grey.tolist() == [[3, 2]]


def test_3d_run_points_are_capped_and_read_back(run3d):
    rec = read_recording(run3d)
    assert rec.two_d is False and rec.config == CONFIG_3D
    assert rec.snapshots == []
    assert rec.points is not None and rec.points.step == 11
    assert rec.points.positions.shape == (50_000, 3)
    assert rec.points.variances.shape == (50_000,) and (rec.points.variances > 0).all()
    assert rec.points.colors.shape == (50_000, 3)


def test_write_report_2d(run2d, tmp_path):
    files = write_report(run2d, tmp_path / "report")
    assert set(files) == {"fig5", "coverage", "snapshots", "summary_md", "summary_json"}
    check_png(files["fig5"], 1000, 300)
    check_png(files["coverage"])
    check_png(files["snapshots"], 800, 400)
    summary = json.loads(files["summary_json"].read_text())
    last = metrics_at(19)
    assert summary["steps"] == 19  # motions: step 0 is the start, as in a run's summary
    assert summary["sim_time_s"] == pytest.approx(sim_time_at(19))
    assert summary["coverage"] == last["coverage"]
    assert summary["entropy"] == last["entropy"]
    assert summary["average_entropy"] == last["average_entropy"]
    assert summary["tsdf_cells"] == int(last["tsdf_cells"])
    assert summary["seen_cells"] == int(last["seen_cells"])
    assert summary["median_plan_time_s"] == pytest.approx(np.median([metrics_at(k)["plan_time_s"] for k in range(20)]))
    md = files["summary_md"].read_text()
    assert "| Steps (an exploration's motions; a sequence's frames) | 19 |" in md and f"{int(last['seen_cells'])}" in md


def test_write_report_3d(run3d, tmp_path):
    files = write_report(run3d, tmp_path)
    assert set(files) == {"fig5", "coverage", "topdown", "summary_md", "summary_json"}
    for key in ("fig5", "coverage", "topdown"):
        check_png(files[key])
    assert json.loads(files["summary_json"].read_text())["steps"] == 11


def test_the_report_counts_an_explorations_motions_and_a_sequences_frames(tmp_path):
    """An exploration's step 0 is its start (the first reading, before any motion): the
    report's step count is its run summary's, the last step's index.  A sequence's records
    (``volexplore map``, config ``command = "map"``) are its frames, all counted."""
    from volexplore.report import summarize

    for config, expected in (({"command": "map"}, 5), (CONFIG_3D, 4)):
        path = tmp_path / f"{expected}.rrd"
        with Recorder(path, config=config, two_d=False) as rec:
            for k in range(5):
                rec.log_step(k, sim_time_at(k), metrics=metrics_at(k))
        assert summarize(read_recording(path))["steps"] == expected


def test_recordings_stay_small(run2d, run3d):
    assert run2d.stat().st_size < 1_000_000
    # 2 depth images (halved to 320x240 uint16) + 50k coloured points with variances
    assert run3d.stat().st_size < 3_000_000


# ---------------------------------------------------------------------- completeness


def test_close_completes_file_and_is_idempotent(tmp_path):
    path = tmp_path / "partial.rrd"
    rec = Recorder(path, config={"a": 1}, two_d=False)
    for k in range(5):
        rec.log_step(k, float(k), metrics={"entropy": float(10 - k)})
    rec.flush()
    partial = read_recording(path)  # readable while open, but has no footer yet
    assert not partial.complete
    assert partial.metrics["entropy"].values.tolist() == [10.0, 9.0, 8.0, 7.0, 6.0]
    rec.close()
    rec.close()
    assert rec.closed
    done = read_recording(path)
    assert done.complete
    assert len(done.metrics["entropy"]) == 5
    with pytest.raises(VolexploreError, match="closed"):
        rec.log_step(5, 5.0, metrics={"entropy": 1.0})


def test_killed_writer_leaves_readable_incomplete_file(tmp_path):
    path = tmp_path / "killed.rrd"
    code = textwrap.dedent(f"""
        import os
        from volexplore.recorder import Recorder
        rec = Recorder({str(path)!r}, config={{"k": 1}}, two_d=True)
        for k in range(8):
            rec.log_step(k, 0.5 * k, metrics={{"entropy": 100.0 - k, "coverage": k / 10}})
        rec.flush()
        os._exit(3)  # no atexit hooks: the stream is never closed
    """)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    env.pop("RERUN", None)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=120)
    assert proc.returncode == 3, proc.stderr.decode()
    rec = read_recording(path)
    assert not rec.complete
    assert rec.metrics["entropy"].values.tolist() == [100.0 - k for k in range(8)]
    assert rec.config == {"k": 1}


def test_truncated_file_is_partial_or_clean_error(run2d, tmp_path):
    data = run2d.read_bytes()
    for frac in (0.3, 0.7, 0.95):
        cut = tmp_path / f"cut{frac}.rrd"
        cut.write_bytes(data[: int(len(data) * frac)])
        try:
            rec = read_recording(cut)
        except VolexploreError as exc:
            assert str(cut) in str(exc)
        else:
            assert not rec.complete


# ---------------------------------------------------------------------- errors


def test_missing_and_garbage_files(tmp_path):
    with pytest.raises(VolexploreError, match="does not exist"):
        read_recording(tmp_path / "nope.rrd")
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(VolexploreError, match="garbage.rrd"):
        read_recording(garbage)
    fake = tmp_path / "fake.rrd"
    fake.write_bytes(b"RRF2" + b"\x00" * 100)  # right magic, nonsense after it
    with pytest.raises(VolexploreError, match="fake.rrd"):
        read_recording(fake)
    empty = tmp_path / "empty.rrd"
    empty.touch()
    with pytest.raises(VolexploreError, match="empty.rrd"):
        write_report(empty, tmp_path / "out")
    with pytest.raises(VolexploreError, match="is not a file"):
        read_recording(tmp_path)
    with pytest.raises(VolexploreError, match="does not exist"):
        view(tmp_path / "nope.rrd")


def test_recording_without_metrics(tmp_path):
    path = tmp_path / "nometrics.rrd"
    with Recorder(path, config={"x": 1}, two_d=False) as rec:
        rec.log_text("started")
    with pytest.raises(VolexploreError, match="no metrics"):
        read_recording(path)


def test_unwritable_path_fails_at_construction(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("I am a file")
    with pytest.raises(VolexploreError, match="file.txt"):
        Recorder(blocker / "run.rrd", config={}, two_d=True)
    with pytest.raises(VolexploreError, match=str(tmp_path.name)):
        Recorder(tmp_path, config={}, two_d=True)  # a directory


def test_bad_inputs(tmp_path):
    with pytest.raises(InputError, match="JSON"):
        Recorder(tmp_path / "x.rrd", config={"f": object()}, two_d=True)
    with Recorder(tmp_path / "bad.rrd", config={}, two_d=True) as rec:
        with pytest.raises(InputError, match="T_world_body"):
            rec.log_step(0, 0.0, T_world_body=np.eye(3))
        with pytest.raises(InputError, match="metric"):
            rec.log_step(0, 0.0, metrics={"bad name": 1.0})
        with pytest.raises(InputError, match="step"):
            rec.log_step(-1, 0.0)
        with pytest.raises(InputError, match="intrinsics"):
            rec.log_depth(np.ones((4, 4)), None, 5.0)
        with pytest.raises(InputError, match="state"):
            rec.log_map_2d(np.zeros((3, 3)), np.ones((3, 3)), np.full((3, 3), 7), (0, 1, 0, 1))
        with pytest.raises(InputError, match="variance"):
            rec.log_map_2d(np.zeros((3, 3)), np.ones((2, 3)), np.zeros((3, 3)), (0, 1, 0, 1))
        with pytest.raises(InputError, match="tree_segments"):
            rec.log_plan(np.zeros((3, 3)), np.zeros((2, 3)))
        rec.log_step(0, 0.0, metrics={"entropy": 1.0})


def test_rerun_off_writes_nothing(tmp_path):
    path = tmp_path / "off.rrd"
    code = textwrap.dedent(f"""
        from volexplore.recorder import Recorder
        with Recorder({str(path)!r}, config={{}}, two_d=True) as rec:
            rec.log_step(0, 0.0, metrics={{"entropy": 1.0}})
            assert not rec.enabled
    """)
    env = {**os.environ, "RERUN": "off", "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()
    assert not path.exists()


def test_state_numbers_match_tsdf():
    tsdf = pytest.importorskip("volexplore.tsdf")
    from volexplore import recorder

    assert (recorder.UNKNOWN, recorder.SEEN_FREE, recorder.TSDF) == (
        tsdf.VoxelState.UNKNOWN, tsdf.VoxelState.SEEN_FREE, tsdf.VoxelState.TSDF)
