"""The explorer: one loop of sense, integrate, plan, move (Sec. V).

The same loop runs the paper's 2D slice mode (row sensor, differential drive,
one voxel layer) and full 3D (pinhole camera, SE(3) primitives); the scene
decides which.  The planner only ever sees the map; the ground-truth scene is
used to simulate the sensor and, separately, to evaluate coverage.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .config import Config, build_tsdf
from .errors import VolexploreError
from .frontier import FrontierNavigator
from .planner import Plan, TreePlanner
from .predictor import MeasurementPredictor, planning_sensor
from .robot import T_BODY_CAMERA
from .scene import Scene
from .se3 import check_pose, pose_from_xyz_yaw


@dataclass
class StepRecord:
    """What happened in one step of the loop."""

    step: int
    sim_time_s: float
    path_length_m: float
    T_world_body: np.ndarray
    T_world_sensor: np.ndarray
    best_value: float
    plan_time_s: float
    tree_nodes: int
    horizon: int
    entropy: float
    average_entropy: float
    tsdf_cells: int
    seen_cells: int
    coverage: float
    clearance_m: float  #: evaluation only: ground-truth clearance of the robot along the last motion
    frontier_step: bool = False  #: the step headed for a frontier goal (the tree found too little)
    planned: bool = True  #: False for the start's look-around turns (no plan)


@dataclass
class ExplorationResult:
    steps: list[StepRecord] = field(default_factory=list)
    stop_reason: str = ""

    def summary(self, seed: int) -> dict:
        last = self.steps[-1] if self.steps else None
        return {
            "steps": len(self.steps) - 1 if self.steps else 0,
            "sim_time_s": last.sim_time_s if last else 0.0,
            "path_length_m": last.path_length_m if last else 0.0,
            "coverage": last.coverage if last else 0.0,
            "entropy": [s.entropy for s in self.steps],
            "average_entropy": [s.average_entropy for s in self.steps],
            "coverage_per_step": [s.coverage for s in self.steps],
            "tsdf_cells": last.tsdf_cells if last else 0,
            "seen_cells": last.seen_cells if last else 0,
            "plan_time_s": [s.plan_time_s for s in self.steps[1:] if s.planned],
            "best_value": [s.best_value for s in self.steps[1:] if s.planned],
            "tree_nodes": [s.tree_nodes for s in self.steps[1:] if s.planned],
            "look_around_steps": sum(not s.planned for s in self.steps[1:]),
            "stop_reason": self.stop_reason,
            "seed": seed,
            "trajectory": [s.T_world_sensor.reshape(-1).tolist() for s in self.steps],
            "min_clearance_m": min((s.clearance_m for s in self.steps), default=math.nan),
            "frontier_steps": sum(s.frontier_step for s in self.steps),
        }


def resolve_bounds(scene: Scene, config: Config) -> tuple[np.ndarray, np.ndarray]:
    """Exploration bounds: the config's box, or the scene's bounding box."""
    lo, hi = (np.asarray(b, dtype=np.float64).copy() for b in scene.bounds)
    e = config.explore
    if e.bounds_min is not None:
        lo = np.asarray(e.bounds_min, dtype=np.float64)
    if e.bounds_max is not None:
        hi = np.asarray(e.bounds_max, dtype=np.float64)
    if np.any(hi <= lo):
        raise VolexploreError(f"exploration bounds are empty: min {lo.tolist()}, max {hi.tolist()}")
    return lo, hi


def resolve_start(scene: Scene, config: Config, start: list[float] | None = None,
                  bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Start body pose: ``start`` (x, y[, z[, yaw]]), the config's, or one derived from the scene."""
    start = start if start is not None else config.explore.start
    clearance = config.robot.radius + config.robot.safety_margin
    if start is None:
        # Prefer a start from which the walls are beyond the sensor's minimum range
        # (else the first readings are all "too close" and nothing is known free).
        try:
            T = scene.free_start(max(clearance, config.sensor.min_range + config.map.voxel_size), bounds)
        except VolexploreError:
            T = scene.free_start(clearance, bounds)
        return T
    vals = [float(v) for v in start]
    if len(vals) < 2 or len(vals) > 4 or not all(math.isfinite(v) for v in vals):
        raise VolexploreError(f"start must be X,Y[,Z[,YAW]] with finite numbers, got {start!r}")
    if scene.is_2d:
        z = scene.slice_height  # the 2D robot lives in the slice plane
    else:
        z = vals[2] if len(vals) > 2 else scene.bounds[0][2] + config.robot.sensor_height
    yaw = vals[3] if len(vals) > 3 else 0.0
    return pose_from_xyz_yaw(vals[0], vals[1], z, yaw)


class Explorer:
    """Composes sensor, map, predictor and planner into the exploration loop.

    Args:
        scene: the simulated world (renders depth; the planner never reads it).
        config: the run's configuration.
        start: optional start override (x, y[, z[, yaw]]).
        coverage: optional evaluator with ``coverage(tsdf) -> float`` (ground truth, evaluation only).
    """

    def __init__(self, scene: Scene, config: Config, start: list[float] | None = None, coverage=None) -> None:
        self.scene = scene
        self.config = config
        self.two_d = scene.is_2d
        self.sensor = config.sensor.build(two_d=self.two_d)
        self.tsdf = build_tsdf(config, slice_height=scene.slice_height if self.two_d else None)
        self.bounds = resolve_bounds(scene, config)
        self.T_body_sensor = T_BODY_CAMERA
        self.T_world_body = resolve_start(scene, config, start, self.bounds)
        self._check_start()
        self.predictor = MeasurementPredictor(self.tsdf, planning_sensor(self.sensor, config.sensor.planning_factor(self.sensor)),
                                              config.planner.sigma0, self.bounds,
                                              strict_clearance=config.planner.strict_clearance)
        self.planner = TreePlanner(config.planner, config.motion.build(self.two_d), self.predictor,
                                   self.T_body_sensor, config.robot.radius, planar=self.two_d)
        self.navigator = FrontierNavigator(config.frontier, self.predictor, config.robot.radius,
                                           self.planner.primitives, self.two_d) if config.frontier.enabled else None
        self.coverage = coverage
        self.rng = np.random.default_rng(config.seed)
        self.sim_time = 0.0
        self.path_length = 0.0
        self.stop_requested = False  #: set (e.g. from a signal handler) to end the run after this step

    def _check_start(self) -> None:
        """The start must be inside the bounds and (ground truth: it is the simulator
        placing the robot) clear of obstacles by the robot radius."""
        p = self.T_world_body[:3, 3]
        lo, hi = self.bounds
        if np.any(p < lo) or np.any(p > hi):
            raise VolexploreError(f"start position {p.round(3).tolist()} is outside the exploration bounds "
                                  f"{lo.round(3).tolist()} .. {hi.round(3).tolist()}")
        clearance = float(self.scene.distance(p[None])[0])
        if self.scene.is_2d and self.scene.occupancy is not None:
            if bool(self.scene.occupancy.is_occupied(p[None, :2])[0]):
                clearance = 0.0
        if clearance < self.config.robot.radius:
            raise VolexploreError(f"start position {p.round(3).tolist()} is in collision: {clearance:.3f} m from "
                                  f"the nearest surface, robot radius {self.config.robot.radius} m")

    def look_around(self) -> list:
        """The start's look-around, in the order it is executed: a full turn in place in 2D;
        in 3D a full turn at each of three tilts: two tilts up (about 40 degrees with the
        default pitch rate), level, two tilts down, and back.  With a 45 degree vertical field
        of view that shows every direction from -62 to +62 degrees of elevation, which covers
        the voxels next to the robot's ball that its first motions sweep.  The explorer stops
        it as soon as a motion that moves the robot is admissible."""
        by_name = {p.name: p for p in self.planner.primitives}
        turn = [p for p in self.planner.primitives if p.length == 0.0 and p.omega[2] > 0.0]
        if not turn:
            return []
        yaw = turn[0]
        full_turn = [yaw] * int(math.ceil(2.0 * math.pi / (yaw.omega[2] * yaw.duration)))
        if self.two_d or "pitch_up" not in by_name:
            return full_turn
        up, down = by_name["pitch_up"], by_name["pitch_down"]
        return [up, up] + full_turn + [down, down] + full_turn + [down, down] + full_turn + [up, up]

    def _can_move(self) -> bool:
        """Whether some primitive that moves the robot is admissible from the current pose."""
        n = self.config.planner.collision_samples
        body = self.T_world_body[:3, 3]
        self.predictor.refresh()
        for primitive in self.planner.primitives:
            if primitive.length > 0.0:
                along = primitive.poses(self.T_world_body, n)[:, :3, 3]
                if self.predictor.known_free(along, self.config.robot.radius, body=body).all():
                    return True
        return False

    def _stalled(self, result: ExplorationResult) -> bool:
        """The map's seen cells grew by less than ``frontier.stall_gain`` (a fraction) over
        the last ``frontier.stall_steps`` steps: the tree keeps choosing views that do not
        add to the map (unseen voxels it predicts visible that the sensor never reaches)."""
        f = self.config.frontier
        if len(result.steps) <= f.stall_steps:
            return False
        now, before = result.steps[-1].seen_cells, result.steps[-1 - f.stall_steps].seen_cells
        return now - before < f.stall_gain * now

    @property
    def T_world_sensor(self) -> np.ndarray:
        return self.T_world_body @ self.T_body_sensor

    def sense(self) -> np.ndarray:
        """Take a (noisy) reading at the current pose and fuse it into the map."""
        # REP 117 readings: rays that see nothing within range clear the space in front.
        depth = self.scene.render_depth(self.sensor, self.T_world_sensor, rng=self.rng, rep117=True)
        self.tsdf.integrate(depth, self.sensor, self.T_world_sensor)
        return depth

    def record(self, step: int, plan: Plan | None, along: np.ndarray | None = None) -> StepRecord:
        t = self.tsdf
        stats = t.statistics()
        positions = (along if along is not None else self.T_world_body[None])[:, :3, 3]
        clearance = float(np.min(self.scene.distance(positions)))  # ground truth, for evaluation only
        return StepRecord(
            step=step, sim_time_s=self.sim_time, path_length_m=self.path_length,
            T_world_body=self.T_world_body.copy(), T_world_sensor=self.T_world_sensor.copy(),
            best_value=plan.best_value if plan else math.nan, plan_time_s=plan.plan_time_s if plan else 0.0,
            tree_nodes=plan.num_nodes if plan else 0, horizon=plan.horizon if plan else 0,
            entropy=stats.entropy, average_entropy=stats.average_entropy, tsdf_cells=stats.tsdf_cells,
            seen_cells=stats.seen_cells,
            coverage=self.coverage.coverage(t) if self.coverage is not None else math.nan,
            clearance_m=clearance)

    def run(self, callback=None) -> ExplorationResult:
        """Explore until the information runs out or a budget is spent.

        ``callback(record, plan, depth)`` is called after every step (the recorder
        hooks in here).  A KeyboardInterrupt ends the run cleanly with stop
        reason ``"interrupted"``."""
        cfg = self.config.explore
        result = ExplorationResult()
        radius = self.config.robot.radius
        self.tsdf.mark_free(self.T_world_body[:3, 3], radius)  # the robot stands in free space
        depth = self.sense()
        rec = self.record(0, None)
        result.steps.append(rec)
        if callback:
            callback(rec, None, depth)
        uninformative = 0
        looking = self.look_around() if cfg.look_around else []
        try:
            for step in range(1, cfg.max_steps + 1):
                if looking and not self._can_move():
                    # Look around before the first motion (no plan: the step is a fixed turn).
                    plan, primitive, towards_frontier = None, looking.pop(0), False
                    uninformative = 0
                else:
                    looking = []
                    plan = self.planner.plan(self.T_world_body)
                    if plan.first_step is None:
                        result.stop_reason = "no admissible motion primitive from the current pose"
                        break
                    primitive = plan.first_step
                    towards_frontier = False
                if plan is not None and self.navigator is not None and (
                        plan.best_value <= self.config.planner.info_min or self._stalled(result)):
                    # Nothing worth seeing within the tree's reach (or what it promises does
                    # not materialise): head for the nearest frontier.
                    step_to_goal = self.navigator.first_step(plan, self.tsdf.frontiers(*self.bounds))
                    if step_to_goal is not None:
                        primitive, towards_frontier = step_to_goal, True
                if plan is not None:
                    informative = plan.best_value >= cfg.stop_info or towards_frontier
                    uninformative = 0 if informative else uninformative + 1
                along = primitive.poses(self.T_world_body, self.config.planner.collision_samples)
                self.T_world_body = along[-1]
                self.sim_time += primitive.duration
                self.path_length += primitive.length
                self.tsdf.mark_free(along[:, :3, 3], radius)
                if self.navigator is not None:
                    self.navigator.visit(self.T_world_body[:3, 3])
                depth = self.sense()
                rec = self.record(step, plan, along)
                rec.frontier_step = towards_frontier
                rec.planned = plan is not None
                result.steps.append(rec)
                if callback:
                    callback(rec, plan, depth)
                if self.stop_requested:
                    result.stop_reason = "interrupted"
                    break
                if uninformative >= cfg.patience:
                    result.stop_reason = (f"information exhausted: best path below {cfg.stop_info} nats "
                                          f"for {cfg.patience} replans")
                    break
                if self.sim_time >= cfg.max_sim_time:
                    result.stop_reason = f"simulated time budget of {cfg.max_sim_time} s spent"
                    break
            else:
                result.stop_reason = f"step budget of {cfg.max_steps} steps spent"
        except KeyboardInterrupt:
            result.stop_reason = "interrupted"
        return result
