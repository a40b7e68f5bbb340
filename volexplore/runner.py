"""One exploration run end to end: it composes the world (the scene), the agent (through
the exploration loop of :mod:`volexplore.explorer`), the evaluation (coverage,
clearance, reconstruction quality), the recorder, progress and outputs.

This is what ``volexplore explore`` and ``volexplore reproduce`` call.  It makes
sure that a run which stops for any reason (budget, exhausted information,
Ctrl-C, an error) still closes its recording and writes its summary.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import open3d as o3d

from .config import Config, config_from_dict, load_config
from .coverage import ObservableSet
from .errors import VolexploreError
from .evaluation import reconstruction_quality
from .explorer import Explorer, StepRecord
from .frontier import cluster_frontiers
from .planner import Plan
from .recorder import Recorder
from .scene import BUILTIN_SCENES, SCENES_DIR, Scene
from .world import World, exploration_bounds
from .sensors import PinholeCamera
from .tsdf import VoxelState, map_file_path


def check_writable(path: Path | None, what: str) -> None:
    """Fail before a long run, not after it, when an output cannot be written."""
    if path is None:
        return
    parent = Path(path).parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VolexploreError(f"cannot create the folder of {what} {path}: {exc.strerror or exc}") from exc
    if Path(path).is_dir():
        raise VolexploreError(f"{what} {path} is a folder")
    probe = parent / f".volexplore-write-test-{Path(path).name}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise VolexploreError(f"{what} {path} is not writable: {exc.strerror or exc}") from exc


def scene_config(scene_name: str, path: Path | None) -> Config:
    """The run configuration: a builtin scene's own defaults (scenes/NAME/explore.toml),
    then the user's TOML file on top."""
    config = Config()
    own = SCENES_DIR / scene_name / "explore.toml"
    if scene_name in BUILTIN_SCENES and own.is_file():
        config = load_config(own)
    if path is not None:
        config = load_config(path, base=config)
    return config


def explore_planned(scene_name: str, warmup: int, steps: int, on_plan, overrides: dict | None = None,
                    setup=None) -> Explorer:
    """Explore the builtin ``scene_name`` with its own configuration (``overrides``, a
    nested dict, on top) for ``warmup + steps`` planned steps, for the benchmarks of
    ``tools/``: ``on_plan(plan, counted)`` gets every plan, ``counted`` for the last
    ``steps`` of them (the start's look-around has no plans).  ``setup(explorer)`` runs
    before the first step."""
    explore = {"max_steps": warmup + steps + 40, "patience": 10 ** 6}
    config = config_from_dict({**(overrides or {}), "explore": {**(overrides or {}).get("explore", {}), **explore}},
                              base=scene_config(scene_name, None))
    explorer = Explorer(World(Scene.load(scene_name), config.seed), config)
    if setup is not None:
        setup(explorer)
    planned = [0]

    def on_step(rec, plan, depth):
        if plan is not None:
            planned[0] += 1
            on_plan(plan, warmup < planned[0] <= warmup + steps)
            if planned[0] == warmup + steps:
                explorer.stop_requested = True

    explorer.run(on_step)
    return explorer


def write_json(path: Path, data: dict) -> None:
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=1) + "\n")
    except OSError as exc:
        raise VolexploreError(f"cannot write {path}: {exc.strerror or exc}") from exc


class Progress:
    """A one-line progress bar on stderr (a line every 25 steps when not a terminal)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total = total
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def update(self, rec: StepRecord) -> None:
        if not self.enabled or rec.step == 0:
            return
        width = 24
        done = int(width * rec.step / max(1, self.total))
        cov = "  n/a" if math.isnan(rec.coverage) else f"{rec.coverage * 100:5.1f}%"
        line = (f"[{'#' * done}{'.' * (width - done)}] step {rec.step}/{self.total}  coverage {cov}  "
                f"plan {rec.plan_time_s * 1000:6.1f} ms  nodes {rec.tree_nodes:5d}  "
                f"t_sim {rec.sim_time_s:6.0f} s  wall {time.perf_counter() - self.t0:5.0f} s")
        if self.tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        elif rec.step % 25 == 0:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr)


def observable_set(scene: Scene, explorer: Explorer) -> ObservableSet:
    """Evaluation only: the observable surface of ``scene`` for ``explorer``'s start, robot
    radius, sensor range, voxel size, bounds and seed (what coverage and completeness count)."""
    config = explorer.config
    return ObservableSet.compute(
        scene, start_xyz=explorer.T_world_body[:3, 3], robot_radius=config.robot.radius,
        max_range=config.sensor.max_range, voxel_size=config.map.voxel_size, bounds=explorer.bounds,
        seed=config.seed)


def run_exploration(scene: Scene, config: Config, *, scene_label: str, start: list[float] | None = None,
                    record: Path | None = None, summary: Path | None = None, save_map: Path | None = None,
                    save_mesh: Path | None = None, progress: bool = True) -> dict:
    """Explore ``scene`` with ``config``; returns the summary dict (also written to ``summary``)."""
    for path, what in ((record, "recording"), (summary, "summary file"), (save_map, "map file"),
                       (save_mesh, "mesh file")):
        check_writable(path, what)
    # Compose: the world, the bounds the runner derives for the agent, the loop, the evaluation.
    world = World(scene, config.seed)
    bounds, bounds_from = exploration_bounds(config, world)
    explorer = Explorer(world, config, start=start, bounds=bounds)
    agent = explorer.agent
    observable = observable_set(scene, explorer)
    explorer.coverage = observable
    run_info = {"scene": scene_label, "mode": "2d" if explorer.planar else "3d", "config": explorer.config.to_dict(),
                "start": explorer.T_world_body.tolist(), "bounds": [b.tolist() for b in bounds],
                "bounds_from": bounds_from}
    recorder = Recorder(record, config=run_info, two_d=explorer.planar) if record else None
    bar = Progress(explorer.max_steps, progress)
    trajectory: list[np.ndarray] = []
    quality: list[dict] = []  # 3D: reconstruction quality at the map rate (evaluation only)

    def evaluate(step: int) -> None:
        if explorer.planar or (quality and quality[-1]["step"] == step):
            return
        q = reconstruction_quality(agent.tsdf, scene, observable.surface_points, seed=config.seed)
        quality.append({"step": step, "sim_time_s": explorer.sim_time, **q.metrics()})
        if recorder:
            recorder.log_metrics(step, explorer.sim_time, q.metrics())
    t0 = time.perf_counter()
    result = None
    try:
        if recorder:
            recorder.log_scene(np.asarray(scene.mesh.vertices), np.asarray(scene.mesh.triangles))

        logged = [0, 0]  # the global layer's give-ups and ways out logged so far

        def on_step(rec: StepRecord, plan: Plan | None, depth: np.ndarray) -> None:
            trajectory.append(rec.T_world_body[:3, 3].copy())
            bar.update(rec)
            if recorder:
                _log_step(recorder, explorer, rec, plan, depth, np.array(trajectory))
                _log_goal(recorder, explorer, rec, logged)
            if rec.step % config.explore.map_log_every == 0:
                evaluate(rec.step)

        with _stop_on_sigint(explorer):
            result = explorer.run(on_step)
            if result.steps:
                evaluate(result.steps[-1].step)
    finally:
        bar.close()
        if recorder:
            _close_recording(recorder, explorer, result, record)
    out = {"scene": scene_label, "mode": run_info["mode"], **result.summary(config.seed),
           "observable": int(observable.num_observable), "wall_time_s": time.perf_counter() - t0,
           "map_blocks": agent.tsdf.num_blocks, "map_bytes": agent.tsdf.memory_bytes,
           "seen_volume_m3": agent.tsdf.num_seen_cells * agent.tsdf.voxel_size ** 3,
           "bounds": [b.tolist() for b in bounds], "bounds_from": bounds_from}
    if quality:  # 3D: the final reconstruction quality, and its history
        out.update(accuracy_m=quality[-1]["accuracy_m"], completeness=quality[-1]["completeness"],
                   **{k: v for k, v in quality[-1].items() if k.startswith("completeness_")}, quality=quality)
    outputs = []
    if save_map:
        out["map_file"] = str(map_file_path(save_map))
        outputs.append(("map file", save_map, lambda: agent.tsdf.save(save_map)))
    if save_mesh:
        out["mesh_file"] = str(save_mesh)
        outputs.append(("mesh file", save_mesh, lambda: write_mesh(save_mesh, agent.tsdf.extract_mesh())))
    write_outputs(out, summary, outputs)
    return out


def write_mesh(path: Path, mesh: o3d.geometry.TriangleMesh) -> None:
    if not o3d.io.write_triangle_mesh(str(path), mesh):
        raise VolexploreError(f"cannot write mesh file {path}")


def write_outputs(summary_data: dict, summary: Path | None, outputs: list[tuple[str, Path, object]]) -> dict:
    """Write the summary first, then each of ``outputs`` ``(what, path, write)`` on its own:
    a failure of one is reported (on stderr, and in the summary's ``output_errors``) and
    does not stop the others.  Returns the errors (output path -> message)."""
    errors = {}
    if summary:
        try:
            write_json(summary, summary_data)
        except VolexploreError as exc:
            errors[str(summary)] = str(exc)
            print(f"volexplore: error: {exc}", file=sys.stderr)
            summary = None
    for what, path, write in outputs:
        try:
            write()
        except Exception as exc:  # noqa: BLE001 - any failure of one output must not lose the others
            errors[str(path)] = f"{what} {path} not written: {exc}"
            print(f"volexplore: error: {errors[str(path)]}", file=sys.stderr)
    if errors:
        summary_data["output_errors"] = errors
        if summary:
            write_json(summary, summary_data)
    return errors


def _close_recording(recorder: Recorder, explorer: Explorer, result, path: Path) -> None:
    """Log the final map and the stop reason, then close the recording; a failure of the
    final logging is reported and the recording still closed (it holds every step)."""
    try:
        if result is not None and result.steps:
            _log_map(recorder, explorer, result.steps[-1].step)
            recorder.log_text(f"stopped: {result.stop_reason}")
    except Exception as exc:  # noqa: BLE001 - the steps already recorded must not be lost
        print(f"volexplore: error: the final map was not recorded: {exc}", file=sys.stderr)
    finally:
        recorder.close()
        print(f"recording written to {path}", file=sys.stderr)


@contextlib.contextmanager
def _stop_on_sigint(explorer: Explorer):
    """Ctrl-C ends the run cleanly after the current step (a second one aborts at once):
    interrupting inside a JIT-compiled kernel would not unwind cleanly."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if explorer.stop_requested:
            raise KeyboardInterrupt
        explorer.stop_requested = True
        print("\nvolexplore: stopping after this step (Ctrl-C again to abort)", file=sys.stderr)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _log_map(recorder: Recorder, explorer: Explorer, step: int) -> None:
    tsdf = explorer.agent.tsdf
    lo, hi = explorer.bounds
    if explorer.planar:
        mean, var, state, extent = tsdf.slice_grid(lo, hi)
        recorder.log_map_2d(mean, var, state, extent)
    else:
        mesh = tsdf.extract_mesh()
        centres, _, var, _ = tsdf.voxels(VoxelState.TSDF)
        recorder.log_map_3d(np.asarray(mesh.vertices), np.asarray(mesh.triangles), centres, var)
    frontiers = tsdf.frontiers(lo, hi)
    recorder.log_frontiers(frontiers, cluster_frontiers(frontiers, tsdf.voxel_size))


def _log_goal(recorder: Recorder, explorer: Explorer, rec: StepRecord, logged: list[int]) -> None:
    """The global layer's goal on the steps it chose (empty on the tree's), each give-up on
    a cluster with its reason, and each way on found where the drive's tree had none."""
    goals = explorer.agent.global_goals
    if goals is None:
        return
    if rec.frontier_step:
        recorder.log_goal(goals.goal.target, goals.goal.viewpoints, goals.goal.tour)
    else:
        recorder.log_goal(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    for cells, reason in goals.given_up[logged[0]:]:
        recorder.log_text(f"global layer: gave up on {cells} frontier cells ({reason})")
    logged[0] = len(goals.given_up)
    for motions, how in goals.ways_out[logged[1]:]:
        recorder.log_text(f"global layer: no motion of the drive's tree got closer; {how} found a way on "
                          f"of {motions} motions")
    logged[1] = len(goals.ways_out)


def _log_step(recorder: Recorder, explorer: Explorer, rec: StepRecord, plan: Plan | None, depth: np.ndarray,
              trajectory: np.ndarray) -> None:
    metrics = {"entropy": rec.entropy, "average_entropy": rec.average_entropy, "tsdf_cells": rec.tsdf_cells,
               "seen_cells": rec.seen_cells, "coverage": rec.coverage, "path_length_m": rec.path_length_m,
               "unreachable_steps": rec.unreachable_steps}
    if plan is not None:
        metrics.update(plan_time_s=rec.plan_time_s, best_value=rec.best_value, tree_nodes=rec.tree_nodes,
                       horizon=rec.horizon, frontier_step=float(rec.frontier_step),
                       nodes_pruned=plan.num_pruned, nodes_expanded=plan.expanded, nodes_predicted=plan.predicted)
        metrics.update({f"plan_{stage}_s": t for stage, t in plan.stage_times_s.items()})
    metrics = {k: float(v) for k, v in metrics.items() if v is not None and np.isfinite(v)}
    recorder.log_step(rec.step, rec.sim_time_s, T_world_body=rec.T_world_body, T_world_sensor=rec.T_world_sensor,
                      trajectory=trajectory, metrics=metrics)
    sensor = explorer.agent.sensor
    every = explorer.config.explore.map_log_every
    if isinstance(sensor, PinholeCamera):
        if rec.step % every == 0:
            recorder.log_depth(np.where(np.isfinite(depth), depth, np.nan), sensor.intrinsic_matrix,
                               sensor.max_range)
    else:
        rays = sensor.ray_directions().astype(np.float64)
        ok = np.isfinite(depth)
        pts = (rays[ok] * depth[ok, None]) @ rec.T_world_sensor[:3, :3].T + rec.T_world_sensor[:3, 3]
        recorder.log_returns(pts)
    if rec.step % every == 0:  # big entities are logged at the map rate to keep files small
        if plan is not None:
            recorder.log_plan(plan.tree_segments(), plan.best_path[:, :3, 3])
        _log_map(recorder, explorer, rec.step)
