"""Short end-to-end runs of every user-facing command, and their error handling."""

import json

import numpy as np
import pytest

import volexplore as vx
from volexplore.cli import main
from volexplore.errors import ConfigError
from volexplore.report import read_recording


def test_map_command_writes_mesh_and_reports_accuracy(tmp_path, capsys):
    out = tmp_path / "office.ply"
    summary = tmp_path / "map.json"
    assert main(["map", "office", "--views", "4", "--save-mesh", str(out), "--summary", str(summary),
                 "--save-map", str(tmp_path / "map.npz")]) == 0
    assert out.stat().st_size > 1000
    data = json.loads(summary.read_text())
    assert data["views"] == 4 and data["gaussian_tsdf"]["accuracy_m"] < 0.025
    assert "accuracy" in capsys.readouterr().out


def test_explore_2d_writes_recording_summary_and_map(tmp_path):
    rrd, summary = tmp_path / "run.rrd", tmp_path / "run.json"
    assert main(["explore", "circles", "--steps", "6", "--seed", "3", "--record", str(rrd), "--summary",
                 str(summary), "--save-map", str(tmp_path / "map.npz"), "--quiet"]) == 0
    data = json.loads(summary.read_text())
    for key in ("steps", "sim_time_s", "path_length_m", "coverage", "entropy", "tsdf_cells", "seen_cells",
                "plan_time_s", "stop_reason", "seed", "trajectory"):
        assert key in data
    assert data["steps"] == 6 and data["seed"] == 3 and len(data["trajectory"]) == 7
    T = np.array(data["trajectory"][0]).reshape(4, 4)
    assert T[2, 3] == pytest.approx(0.5)  # the slice height
    rec = read_recording(rrd)
    assert rec.complete and rec.config["config"]["seed"] == 3
    assert len(rec.metrics["entropy"].values) == 7
    # where each planning step's time went, and what branch-and-bound skipped (issue 12)
    for name in ("plan_expand_s", "plan_depths_s", "plan_band_s", "plan_values_s", "nodes_pruned"):
        assert len(rec.metrics[name].values) == len(data["plan_time_s"])
    assert all(rec.metrics["nodes_pruned"].values < rec.metrics["tree_nodes"].values)
    assert data["min_clearance_m"] >= 0.2 - 0.025  # ground truth: radius less half a voxel (2D)


def test_explore_is_reproducible(tmp_path):
    runs = []
    for k in range(2):
        summary = tmp_path / f"run{k}.json"
        main(["explore", "hallway", "--steps", "4", "--record", str(tmp_path / f"r{k}.rrd"),
              "--summary", str(summary), "--quiet"])
        runs.append(json.loads(summary.read_text()))
    assert runs[0]["trajectory"] == runs[1]["trajectory"] and runs[0]["entropy"] == runs[1]["entropy"]


def test_report_command(tmp_path):
    rrd = tmp_path / "run.rrd"
    main(["explore", "circles", "--steps", "4", "--record", str(rrd), "--quiet"])
    assert main(["report", str(rrd), "--out", str(tmp_path / "fig")]) == 0
    for name in ("fig5.png", "coverage.png", "snapshots.png", "summary.md"):
        assert (tmp_path / "fig" / name).stat().st_size > 0


def test_reproduce_command_short(tmp_path):
    assert main(["reproduce", "--out", str(tmp_path), "--steps", "3", "--quiet"]) == 0
    table = (tmp_path / "summary.md").read_text()
    for name in ("circles", "hallway", "intel"):
        assert name in table and (tmp_path / f"{name}.rrd").is_file() and (tmp_path / name / "fig5.png").is_file()
    runs = json.loads((tmp_path / "summary.json").read_text())["runs"]
    assert all(r["clearance_kept"] and r["min_clearance_m"] >= 0.2 - 0.025 for r in runs)  # 2D: radius - half a voxel


def test_view_missing_file_is_a_clear_error(tmp_path, capsys):
    assert main(["view", str(tmp_path / "missing.rrd")]) == 2
    assert "missing.rrd" in capsys.readouterr().err


def test_bad_inputs_are_clear_errors(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[planner]\nhorizn = 3\n")
    assert main(["explore", "circles", "--config", str(bad), "--quiet"]) == 2
    assert "horizn" in capsys.readouterr().err
    assert main(["explore", "circles", "--start", "0.0,0.0", "--quiet"]) == 2
    assert "collision" in capsys.readouterr().err
    assert main(["explore", "circles", "--start", "50,50", "--quiet"]) == 2
    assert "outside" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["explore", "circles", "--record", str(blocker / "run.rrd"), "--quiet"]) == 2
    assert "run.rrd" in capsys.readouterr().err
    assert main(["explore", str(tmp_path / "nope.ply"), "--quiet"]) == 2
    assert "nope.ply" in capsys.readouterr().err
    # Command-line overrides go through the same validation as a file's values.
    assert main(["explore", "circles", "--steps", "0", "--quiet"]) == 2
    assert "explore.max_steps must be >= 1" in capsys.readouterr().err


def test_interrupted_run_leaves_a_complete_recording(tmp_path):
    """Ctrl-C (SIGINT) mid-run: the recording is closed, loadable, and its path is printed."""
    import signal
    import subprocess
    import sys
    import time

    rrd = tmp_path / "run.rrd"
    proc = subprocess.Popen([sys.executable, "-m", "volexplore.cli", "explore", "hallway", "--steps", "100000",
                             "--record", str(rrd), "--summary", str(tmp_path / "s.json")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (rrd.exists() and rrd.stat().st_size > 50_000):
        time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert str(rrd) in err
    rec = read_recording(rrd)
    assert rec.complete and len(rec.metrics["entropy"].values) > 1
    assert json.loads((tmp_path / "s.json").read_text())["stop_reason"] == "interrupted"


def test_a_builtin_2d_scene_adds_nothing_to_the_library_defaults_but_its_scene():
    """The library's 2D defaults are the ones that explore any map (the Intel map's settings
    and the global layer); a builtin's ``explore.toml`` adds only what belongs to its scene, so
    ``volexplore explore scenes/intel/intel.yaml`` (a file: the library defaults) runs as the
    builtin ``intel`` does.  The reproduction keeps the paper's planner alone."""
    from volexplore.config import Config, load_config
    from volexplore.reproduce import environment_config
    from volexplore.scene import SCENES_DIR

    defaults = Config().for_mode(planar=True).to_dict()
    for name in ("intel", "hallway", "circles"):
        scene = load_config(SCENES_DIR / name / "explore.toml").for_mode(planar=True).to_dict()
        differ = {f"{t}.{k}" for t in defaults if isinstance(defaults[t], dict)
                  for k in defaults[t] if defaults[t][k] != scene[t][k]}
        assert differ <= {"explore.map_log_every", "sensor.kind"}, (name, differ)  # kind: "row", as "auto" in 2D
        assert defaults["frontier"]["enabled"] and not environment_config(name).frontier.enabled
    assert defaults["planner"]["info_min"] == 200.0 and defaults["sensor"]["min_range"] == 0.1
    assert defaults["frontier_planner"]["cell"] == 0.1
    volume = Config().for_mode(planar=False)
    assert volume.planner.info_min == 1.0 and volume.sensor.min_range == 0.5 and volume.planner.strict_clearance
    assert volume.frontier_planner.cell == 0.2


def test_the_default_step_budget_scales_with_the_bounds():
    from volexplore.config import ExploreConfig
    from volexplore.explorer import step_budget

    box = (np.zeros(3), np.array([28.95, 29.05, 1.0]))  # the Intel map's bounds: 841 m^2
    assert step_budget(ExploreConfig(), box, planar=True) == 3533  # ceil(4.2 steps per m^2)
    office = (np.array([36.0, 17.0, 0.0]), np.array([48.9, 27.05, 2.5]))  # 324 m^3
    assert step_budget(ExploreConfig(), office, planar=False) == 811  # ceil(2.5 steps per m^3)
    assert step_budget(ExploreConfig(max_steps=7), box, planar=True) == 7


def test_the_simulated_time_budget_is_off_by_default_and_stops_a_run_when_set():
    """No simulated-time cap by default (a fixed one would cut big maps' scaled step budgets:
    the building's 20 000 at 3600 one-second steps); set, it stops the run with its reason."""
    from volexplore.config import ExploreConfig, config_from_dict
    from volexplore.explorer import Explorer
    from volexplore.world import World

    assert ExploreConfig().max_sim_time is None
    config = config_from_dict({"explore": {"max_steps": 40, "max_sim_time": 6.0}})
    result = Explorer(World(vx.Scene.load("circles"), 0), config).run()
    assert result.stop_reason == "simulated time budget of 6.0 s spent"
    assert 6.0 <= result.steps[-1].sim_time_s < 6.0 + config.motion.duration + 1e-9
    with pytest.raises(ConfigError, match=r"explore.max_sim_time must be > 0 s, got -1"):
        ExploreConfig(max_sim_time=-1)


def test_the_building_is_the_office_mesh_without_bounds():
    """``volexplore explore building`` (issue 11): the whole Willow Garage mesh, the office's
    robot and camera, no bounds, so the mesh's bounding box is explored and the step budget
    scales with it; its map is logged every 250 steps instead of 25."""
    from volexplore.explorer import step_budget
    from volexplore.runner import scene_config
    from volexplore.scene import Scene
    from volexplore.world import World, exploration_bounds

    building, office = scene_config("building", None), scene_config("office", None)
    assert building.explore.bounds_min is None and building.explore.bounds_max is None
    as_dict = building.to_dict()
    assert building.explore.map_log_every == 250
    as_dict["explore"].update(bounds_min=office.explore.bounds_min, bounds_max=office.explore.bounds_max,
                              map_log_every=office.explore.map_log_every)
    assert as_dict == office.to_dict()  # nothing else differs
    world = World(Scene.load("building"), building.seed)
    (lo, hi), source = exploration_bounds(building, world)
    assert source == "scene" and np.all(hi - lo > [58.0, 48.0, 2.8])  # about 58 x 48 m of one floor
    assert step_budget(building.explore, (lo, hi), planar=False) > 10000


def test_a_command_says_when_it_will_compile_the_kernels(tmp_path, capsys, monkeypatch):
    """Before its first steps, a command that runs the kernels says on stderr when their
    cache is cold (one line); with a warm cache, or for a command that only reads results,
    it says nothing."""
    import volexplore.kernels as kernels

    monkeypatch.setattr(kernels, "uncached_kernels", lambda: ["volexplore.kernels.prediction:tree_values"])
    assert main(["view", str(tmp_path / "missing.rrd")]) == 2  # reads a recording: no kernels
    assert "numba" not in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[planner]\nhorizn = 3\n")  # fails fast, after the notice
    assert main(["explore", "circles", "--config", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 2 and "1 of" in err and "not in their cache yet" in err and "horizn" in err
    monkeypatch.setattr(kernels, "uncached_kernels", lambda: [])
    assert main(["explore", "circles", "--config", str(bad), "--quiet"]) == 2
    assert "numba" not in capsys.readouterr().err
