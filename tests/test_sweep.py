"""Sweeps (volexplore.sweep) through Ray and in-process, and the comparison (volexplore.compare).

A tiny sweep: two small 2D scenes, the planners under test, two seeds, a few steps.  Ray
starts once for the module (several seconds on two cores).
"""

import time

import numpy as np
import pytest

from volexplore import sweep
from volexplore.cli import main
from volexplore.compare import mean_std, time_to_coverage, write_comparison
from volexplore.errors import VolexploreError
from volexplore.sweep import (PROGRESS_FILE, RUN_SCHEMA, RUNS_FILE, parse_seeds, plan_sweep, read_table,
                              run_sweep)

SCENES = ["circles", "hallway"]
SEEDS = [0, 1]
STEPS = 6
#: The paper's planner and its horizon-1 ablation (the cheapest two).
PLANNERS_UNDER_TEST = ["mi_tree", "mi_greedy"]
#: What differs between two executions of the same run: timings and the code's description.
NOT_DETERMINISTIC = {"wall_time_s", "plan_time_median_s", "plan_time_p95_s", "code_version"}


def deterministic(rows: list[dict]) -> dict[str, dict]:
    return {r["run_id"]: {k: v for k, v in r.items() if k not in NOT_DETERMINISTIC} for r in rows}


def progress_rows(folder) -> list[tuple]:
    return sorted(tuple(sorted(r.items())) for r in read_table(folder / PROGRESS_FILE))


@pytest.fixture(scope="module")
def tasks():
    return plan_sweep(SCENES, PLANNERS_UNDER_TEST, SEEDS, steps=STEPS)


@pytest.fixture(scope="module")
def sequential_sweep(tasks, tmp_path_factory):
    folder = tmp_path_factory.mktemp("sequential")
    return folder, run_sweep(tasks, folder, workers="sequential", progress=False)


@pytest.fixture(scope="module")
def ray_session():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def failing_task(tasks):
    """A task whose configuration passes validation but fails inside the run: a start in collision."""
    from volexplore.config import config_from_dict

    config = config_from_dict({"explore": {"start": [0.0, 0.0]}}, base=config_from_dict(tasks[0].config)).to_dict()
    chash = sweep.config_hash(config)
    return sweep.Task(sweep.make_run_id("circles", "mi_tree", 0, chash), "circles", "mi_tree", 0, config, chash,
                      tasks[0].code_version)


@pytest.fixture(scope="module")
def ray_sweep(ray_session, tasks, failing_task, tmp_path_factory):
    folder = tmp_path_factory.mktemp("ray")
    return folder, run_sweep(tasks + [failing_task], folder, workers="ray", progress=False)


def test_ray_and_sequential_give_the_same_rows(sequential_sweep, ray_sweep, tasks, failing_task):
    (seq_dir, seq), (ray_dir, ray_report) = sequential_sweep, ray_sweep
    assert seq.ran == len(tasks) == len(SCENES) * len(PLANNERS_UNDER_TEST) * len(SEEDS) and seq.failed == 0
    ray_rows = deterministic(ray_report.rows)
    ray_rows.pop(failing_task.run_id)
    assert ray_rows == deterministic(seq.rows)
    failing = {failing_task.run_id}
    assert [r for r in progress_rows(ray_dir) if dict(r)["run_id"] not in failing] == progress_rows(seq_dir)
    # The columns, and the files of each run.
    for row in seq.rows:
        assert set(row) == set(RUN_SCHEMA.names) and row["status"] == "ok" and row["steps"] == STEPS
        assert row["scene"] in SCENES and row["planner"] in PLANNERS_UNDER_TEST and row["seed"] in SEEDS
        assert row["completeness"] is None and row["accuracy_m"] is None  # 2D: not measured
        assert (seq_dir / row["recording"]).is_file() and (seq_dir / row["summary"]).is_file()
        assert 0 < row["coverage"] <= 1 and row["sim_time_s"] == STEPS and row["code_version"].startswith("0.")
    assert len(read_table(seq_dir / PROGRESS_FILE)) == len(tasks) * (STEPS + 1)


def test_the_tiny_sweep_compares_two_planners(sequential_sweep):
    _, report = sequential_sweep
    assert {r["planner"] for r in report.rows} == {"mi_tree", "mi_greedy"}
    # Each (scene, configuration) once: the two 2D builtins may share a configuration.
    assert len({(r["scene"], r["config_hash"]) for r in report.rows}) == len(report.rows)


def test_a_task_that_raises_inside_ray_is_recorded_as_failed(ray_sweep, failing_task, tasks):
    folder, report = ray_sweep
    rows = {r["run_id"]: r for r in read_table(folder / RUNS_FILE)}
    assert report.failed == 1 and rows[failing_task.run_id]["status"] == "failed"
    assert "collision" in rows[failing_task.run_id]["error"]
    assert all(rows[t.run_id]["status"] == "ok" for t in tasks)


def test_ray_kills_a_task_over_its_time_limit(ray_session, tmp_path):
    # The scene's full budget (400 steps, over a minute), so that no host finishes it inside
    # the limit (the tiny sweep's 6 steps did, on an idle host with warm kernel caches).
    (long_task,) = plan_sweep(["circles"], ["mi_tree"], [0])
    t0 = time.perf_counter()
    report = run_sweep([long_task], tmp_path, workers="ray", time_limit_s=0.5, progress=False)
    (row,) = report.rows
    assert row["status"] == "failed" and row["error"] == "time limit of 0.5 s exceeded"
    assert time.perf_counter() - t0 < 10


def test_a_failed_task_in_the_sequential_backend_does_not_stop_the_sweep(tasks, tmp_path, monkeypatch):
    real = sweep.run_exploration

    def flaky(scene, config, *, scene_label, **kwargs):
        if scene_label == "hallway":
            raise RuntimeError("injected failure")
        return real(scene, config, scene_label=scene_label, **kwargs)

    monkeypatch.setattr(sweep, "run_exploration", flaky)
    report = run_sweep(tasks, tmp_path, workers="sequential", progress=False)
    for row in report.rows:
        expected = "failed" if row["scene"] == "hallway" else "ok"
        assert row["status"] == expected
        if expected == "failed":
            assert row["error"] == "RuntimeError: injected failure" and row["coverage"] is None
    # A second run retries the failed runs only.
    monkeypatch.setattr(sweep, "run_exploration", real)
    again = run_sweep(tasks, tmp_path, workers="sequential", progress=False)
    assert again.ran == report.failed == sum(t.scene == "hallway" for t in tasks)
    assert all(r["status"] == "ok" for r in again.rows) and len(again.rows) == len(tasks)


def test_the_sequential_time_limit(tasks, tmp_path, monkeypatch):
    monkeypatch.setattr(sweep, "run_exploration", lambda *a, **k: time.sleep(30))
    t0 = time.perf_counter()
    report = run_sweep(tasks[:1], tmp_path, workers="sequential", time_limit_s=0.2, progress=False)
    assert time.perf_counter() - t0 < 5
    assert report.rows[0]["status"] == "failed" and report.rows[0]["error"] == "time limit of 0.2 s exceeded"


def test_a_second_run_resumes(sequential_sweep, tasks, monkeypatch):
    folder, first = sequential_sweep
    monkeypatch.setattr(sweep, "run_exploration", lambda *a, **k: pytest.fail("a finished run ran again"))
    again = run_sweep(tasks, folder, workers="sequential", progress=False)
    assert (again.ran, again.skipped) == (0, len(tasks))
    assert read_table(folder / RUNS_FILE) == first.rows  # wall times included: nothing was rerun


def test_run_ids_are_deterministic_and_follow_the_configuration(tasks):
    assert [t.run_id for t in plan_sweep(SCENES, PLANNERS_UNDER_TEST, SEEDS, steps=STEPS)] == [t.run_id for t in tasks]
    other = plan_sweep(SCENES[:1], ["mi_tree"], [0], steps=STEPS + 1)[0]
    assert other.config_hash != tasks[0].config_hash and other.run_id != tasks[0].run_id
    assert len({t.run_id for t in tasks}) == len(tasks)


def test_seed_lists():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0,2,5") == [0, 2, 5]
    assert parse_seeds("3,0-1,3") == [3, 0, 1]
    for bad in ("4-2", "a", "1,,2", "-1", "0-x"):
        with pytest.raises(VolexploreError, match="seeds"):
            parse_seeds(bad)


def test_bad_inputs_fail_before_any_run(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    cases = [(["--scenes", "circles,atlantis"], "atlantis"), (["--planners", "mi_tree,teleport"], "teleport"),
             (["--seeds", "5-1"], "5-1"), (["--out", str(blocker / "out")], str(blocker / "out")),
             (["--steps", "0"], "explore.max_steps")]
    for extra, named in cases:
        args = {"--scenes": "circles", "--planners": "mi_tree", "--seeds": "0", "--out": str(tmp_path / "out")}
        args.update(dict(zip(extra[::2], extra[1::2])))
        argv = ["sweep", "--workers", "sequential", "--quiet"] + [x for kv in args.items() for x in kv]
        assert main(argv) == 2, extra
        err = capsys.readouterr().err
        assert named in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out" / RUNS_FILE).exists()


def test_compare_writes_figures_and_table(sequential_sweep, tmp_path):
    folder, report = sequential_sweep
    files = write_comparison(folder, tmp_path / "fig")
    for scene in SCENES:
        assert (tmp_path / "fig" / f"coverage_{scene}.png").stat().st_size > 10_000
    table = (tmp_path / "fig" / "summary.md").read_text()
    for scene in SCENES:
        for planner in PLANNERS_UNDER_TEST:
            assert f"| {scene} | {planner} | {len(SEEDS)}/{len(SEEDS)} | not reached ({len(SEEDS)}/{len(SEEDS)}) |" in table
    assert files["summary"] == tmp_path / "fig" / "summary.md"
    assert not list((tmp_path / "fig").glob("completeness_*"))  # 2D runs measure no completeness


def test_compare_draws_the_completeness_of_3d_runs(sequential_sweep, tmp_path):
    """A 3D run's progress holds the completeness at its map logs (None between them): the
    comparison draws it against simulated time and path length beside the coverage, each
    run's curve the best value measured by then (NaN before the first)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from volexplore.compare import reached_by

    rows = [{"step": k, "sim_time_s": float(k), "path_length_m": 0.5 * k, "coverage": 0.1 * k,
             "completeness": {2: 0.3, 4: 0.6, 6: 0.5}.get(k)} for k in range(8)]
    best = reached_by(rows, "sim_time_s", np.array([-1.0, 1.0, 2.5, 4.0, 6.5, 9.0]), "completeness")
    np.testing.assert_array_equal(best, [np.nan, np.nan, 0.3, 0.6, 0.6, 0.6])
    np.testing.assert_allclose(reached_by(rows, "path_length_m", np.array([0.0, 1.6])), [0.0, 0.3])
    folder, _ = sequential_sweep
    runs = [dict(r, scene="room3d") for r in read_table(folder / RUNS_FILE)]
    progress = [dict(r, completeness=(0.1 * r["step"] if r["step"] % 2 == 0 else None))
                for r in read_table(folder / PROGRESS_FILE)]
    out = tmp_path / "sweep3d"
    out.mkdir()
    pq.write_table(pa.Table.from_pylist(runs), out / RUNS_FILE)
    pq.write_table(pa.Table.from_pylist(progress), out / PROGRESS_FILE)
    files = write_comparison(out, tmp_path / "fig")
    assert files["completeness_room3d"].stat().st_size > 10_000 and files["coverage_room3d"].is_file()


def test_time_to_coverage_and_spread():
    progress = [{"sim_time_s": float(t), "coverage": c} for t, c in enumerate([0.1, 0.5, 0.91, 0.95])]
    assert time_to_coverage(progress) == 2.0 and time_to_coverage(progress, 0.99) is None
    assert mean_std([1.0, 3.0]) == "2.0 ± 1.4" and mean_std([2.0]) == "2.0 ± 0.0" and mean_std([None]) == "-"


def test_sweep_and_compare_commands(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["sweep", "--scenes", "circles", "--planners", "mi_tree", "--seeds", "0-1", "--steps", "4", "--out",
            str(out), "--workers", "sequential", "--no-record", "--quiet"]
    assert main(argv) == 0
    assert "2 runs done (0 failed)" in capsys.readouterr().out
    rows = read_table(out / RUNS_FILE)
    assert [r["seed"] for r in rows] == [0, 1] and all(r["recording"] is None for r in rows)
    assert main(argv) == 0 and "0 runs done (0 failed), 2 already finished" in capsys.readouterr().out
    assert main(["compare", str(out), "--out", str(tmp_path / "fig")]) == 0
    assert (tmp_path / "fig" / "coverage_circles.png").is_file() and (tmp_path / "fig" / "summary.md").is_file()
    assert main(["compare", str(tmp_path / "nothing")]) == 2
    assert "runs.parquet" in capsys.readouterr().err


def test_ctrl_c_in_a_sequential_run_ends_the_sweep_and_the_run_is_retried(tasks, tmp_path, monkeypatch):
    real = sweep.run_exploration

    def interrupted(*args, **kwargs):  # what the runner returns after Ctrl-C: the run cut short
        return {**real(*args, **kwargs), "stop_reason": "interrupted"}

    monkeypatch.setattr(sweep, "run_exploration", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(tasks[:2], tmp_path, workers="sequential", progress=False)
    (row,) = read_table(tmp_path / RUNS_FILE)
    assert row["run_id"] == tasks[0].run_id and row["status"] == "failed" and row["error"] == sweep.INTERRUPTED
