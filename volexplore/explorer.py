"""The exploration loop: sense, integrate, plan, move (Sec. V, Algorithm 1).

It composes the three parts of a run: the world (:mod:`volexplore.world`: the scene
renders depth and places the start), the agent (:mod:`volexplore.agent`: map, predictor,
planner, global layer; it sees only depth and poses) and the evaluation (ground-truth
clearance, and coverage when given).  The same loop runs the paper's 2D slice mode (row
sensor, differential drive, one voxel layer) and full 3D (pinhole camera, SE(3)
primitives); the scene decides which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .agent import Agent
from .config import Config, ExploreConfig
from .planner import Plan
from .sensors import build_sensor
from .tsdf import MapStatistics
from .world import World, exploration_bounds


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
    frontier_step: bool = False  #: the global layer chose the step (the tree found too little, or the map stopped growing)
    planned: bool = True  #: False for the start's look-around turns (no plan)
    #: steps in a row with frontier clusters left, none reachable, the map not growing (Agent.unreachable_steps)
    unreachable_steps: int = 0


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
            # per step (index = step, 0 = the start), for progress curves (volexplore.sweep)
            "sim_time_per_step": [s.sim_time_s for s in self.steps],
            "path_length_per_step": [s.path_length_m for s in self.steps],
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
            # per step: how long no frontier cluster had been reachable with the map not growing
            "unreachable_per_step": [s.unreachable_steps for s in self.steps],
        }


def step_budget(config: ExploreConfig, bounds: tuple[np.ndarray, np.ndarray], planar: bool) -> int:
    """``explore.max_steps``, or where unset a budget that scales with the map: the bounds'
    area (2D) or volume (3D) times ``steps_per_area`` or ``steps_per_volume``."""
    if config.max_steps is not None:
        return config.max_steps
    extent = np.asarray(bounds[1], dtype=np.float64) - np.asarray(bounds[0], dtype=np.float64)
    size = float(extent[0] * extent[1]) if planar else float(np.prod(extent))
    return max(1, math.ceil(size * (config.steps_per_area if planar else config.steps_per_volume)))


class Explorer:
    """One exploration run: the world, the agent, and the loop between them.

    Args:
        world: the simulated world (renders depth; the agent never reads it).
        config: the run's configuration.
        start: optional start override (x, y[, z[, yaw]]).
        bounds: the exploration bounds given to the agent (lo (3,), hi (3,)); default:
            :func:`volexplore.world.exploration_bounds` (the config's, else the scene's box).
        coverage: optional evaluator with ``coverage(tsdf) -> float`` (ground truth, evaluation only).
    """

    def __init__(self, world: World, config: Config, start: list[float] | None = None,
                 bounds: tuple[np.ndarray, np.ndarray] | None = None, coverage=None) -> None:
        self.world = world
        self.planar = world.planar
        self.config = config = config.for_mode(self.planar)  # the mode's defaults filled in
        self.bounds = bounds if bounds is not None else exploration_bounds(config, world)[0]
        self.max_steps = step_budget(config.explore, self.bounds, self.planar)
        self.T_world_body = world.start_pose(config, self.bounds, start)  # world from body
        self.agent = Agent(config, build_sensor(config.sensor, self.planar), self.bounds, self.planar,
                           slice_height=world.slice_height)
        self.coverage = coverage
        self.sim_time = 0.0
        self.path_length = 0.0
        self.stop_requested = False  #: set (e.g. from a signal handler) to end the run after this step

    @property
    def T_world_sensor(self) -> np.ndarray:
        """World from sensor at the current pose."""
        return self.T_world_body @ self.agent.T_body_sensor

    def sense(self) -> tuple[np.ndarray, MapStatistics]:
        """The world renders a (noisy) reading at the current pose; the agent fuses it (eq. 6-11)."""
        depth = self.world.render(self.agent.sensor, self.T_world_sensor)
        return depth, self.agent.integrate(depth, self.T_world_sensor)

    def record(self, step: int, stats: MapStatistics, plan: Plan | None, along: np.ndarray | None = None) -> StepRecord:
        positions = (along if along is not None else self.T_world_body[None])[:, :3, 3]
        return StepRecord(
            step=step, sim_time_s=self.sim_time, path_length_m=self.path_length,
            T_world_body=self.T_world_body.copy(), T_world_sensor=self.T_world_sensor.copy(),
            best_value=plan.best_value if plan else math.nan, plan_time_s=plan.plan_time_s if plan else 0.0,
            tree_nodes=plan.num_nodes if plan else 0, horizon=plan.horizon if plan else 0,
            entropy=stats.entropy, average_entropy=stats.average_entropy, tsdf_cells=stats.tsdf_cells,
            seen_cells=stats.seen_cells,
            coverage=self.coverage.coverage(self.agent.tsdf) if self.coverage is not None else math.nan,
            clearance_m=self.world.clearance(positions))  # ground truth, for evaluation only

    def run(self, callback=None) -> ExplorationResult:
        """Explore until the information runs out or a budget is spent.

        ``callback(record, plan, depth)`` is called after every step (the recorder
        hooks in here).  A KeyboardInterrupt ends the run cleanly with stop
        reason ``"interrupted"``."""
        cfg = self.config.explore
        result = ExplorationResult()
        agent = self.agent
        # Start: the robot stands in free space; the first reading.
        agent.start(self.T_world_body)
        depth, stats = self.sense()
        rec = self.record(0, stats, None)
        result.steps.append(rec)
        if callback:
            callback(rec, None, depth)
        uninformative = 0
        if cfg.look_around:
            agent.begin_look_around(self.T_world_body)
        try:
            for step in range(1, self.max_steps + 1):
                # Plan: the tree's first step (Algorithm 1, lines 1-21), a look-around turn,
                # or the global layer's step towards a frontier cluster.
                decision = agent.next_motion(self.T_world_body)
                plan, primitive = decision.plan, decision.primitive
                if primitive is None:
                    result.stop_reason = decision.stop_reason
                    break
                if plan is None:
                    uninformative = 0
                else:
                    informative = plan.best_value >= cfg.stop_info or decision.towards_frontier
                    uninformative = 0 if informative else uninformative + 1
                # Move: execute that one primitive (receding horizon: Algorithm 1, line 21).
                along = primitive.poses(self.T_world_body, self.config.planner.collision_samples)
                self.T_world_body = along[-1]
                self.sim_time += primitive.duration
                self.path_length += primitive.length
                agent.moved(along)
                # Sense and integrate at the new pose (eq. 5-11).
                depth, stats = self.sense()
                # Evaluate and record (ground truth: clearance along the motion, coverage).
                rec = self.record(step, stats, plan, along)
                rec.frontier_step = decision.towards_frontier
                rec.planned = plan is not None
                rec.unreachable_steps = agent.unreachable_steps
                result.steps.append(rec)
                if callback:
                    callback(rec, plan, depth)
                # Stop: interrupted, information exhausted, or a budget spent.
                if self.stop_requested:
                    result.stop_reason = "interrupted"
                    break
                if uninformative >= cfg.patience:
                    result.stop_reason = (f"information exhausted: best path below {cfg.stop_info} nats "
                                          f"for {cfg.patience} replans")
                    break
                if cfg.max_sim_time is not None and self.sim_time >= cfg.max_sim_time:
                    result.stop_reason = f"simulated time budget of {cfg.max_sim_time} s spent"
                    break
            else:
                result.stop_reason = f"step budget of {self.max_steps} steps spent"
        except KeyboardInterrupt:
            result.stop_reason = "interrupted"
        return result
