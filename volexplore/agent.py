"""The agent: map, predictor, planner and the global layer (Sec. V, Algorithm 1).

Given a depth image and the pose it was taken from, the agent fuses it into its map;
given its current pose, it returns the next motion.  It reads nothing but its own map:
it never holds or imports the world (the simulated scene) or the evaluation
(tests/test_architecture.py).  Its exploration bounds are an input (the runner's).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .config import Config, mode_default
from .frontier import GoalView, build_global_goals
from .planner import Plan
from .planners import build_planner
from .predictor import build_predictor
from .robot import T_BODY_CAMERA, MotionPrimitive, build_primitives, full_turn, turn_about_vertical
from .sensors import Sensor
from .tsdf import MapStatistics, build_tsdf


#: m: the robot stands still where it keeps its position within this (turns in place only)
_STILL = 1e-3


@dataclass
class Decision:
    """The agent's next motion and why."""

    primitive: MotionPrimitive | None  #: the motion to execute; None: exploration ends here
    plan: Plan | None  #: the planner's plan; None for a look-around turn (no plan)
    towards_frontier: bool = False  #: the global layer chose it: heading for a frontier cluster
    goal: GoalView | None = None  #: the global layer's clusters, target and viewpoints, where it chose
    stop_reason: str = ""  #: why ``primitive`` is None


class Agent:
    """Map, predictor, planner and global layer over one map.

    Args:
        config: the run's configuration (each component builds itself from its part).
        sensor: the mapping sensor (the planner predicts with a reduced copy).
        bounds: exploration bounds ``(lo (3,), hi (3,))``, world frame.
        planar: a 2D run (row sensor, differential drive, one voxel layer).
        slice_height: a planar map's voxel layer, m.
    """

    def __init__(self, config: Config, sensor: Sensor, bounds: tuple[np.ndarray, np.ndarray], planar: bool,
                 slice_height: float | None = None) -> None:
        self.config = config
        self.sensor = sensor
        self.planar = planar
        self.bounds = bounds
        self.T_body_sensor = T_BODY_CAMERA
        self.tsdf = build_tsdf(config, slice_height=slice_height if planar else None, exploring=True)
        self.predictor = build_predictor(config, self.tsdf, sensor, bounds)
        self.primitives = build_primitives(config.motion, planar)
        self.planner = build_planner(config, self.predictor, self.primitives, planar)
        # The global layer (frontier clusters with viewpoints) helps the information planners
        # only; the baselines run as their authors describe them.
        self.global_goals = build_global_goals(config, self.predictor, self.planner.primitives, planar) \
            if self.planner.uses_global_goals else None
        self.seen_cells: list[int] = []  #: the map's seen cells after each integration
        self._looking: list[MotionPrimitive] = []
        self._unreachable_for = 0  # steps in a row with clusters left, none reachable, the map not growing
        self._standing: tuple[np.ndarray, int] | None = None  # where, and for how many such steps, the robot stood
        # the global layer's tries when a stall handed it the motion (frontier.hold_visit), else None
        self._held_at: int | None = None

    def start(self, T_world_body: np.ndarray) -> None:
        """The robot stands at ``T_world_body`` (world from body): its ball is free space."""
        self.tsdf.mark_free(T_world_body[:3, 3], self.config.robot.radius)

    def integrate(self, depth: np.ndarray, T_world_sensor: np.ndarray) -> MapStatistics:
        """Fuse a depth reading taken at ``T_world_sensor`` (world from sensor) into the map
        (eq. 6-11); returns the map's statistics after it."""
        self.tsdf.integrate(depth, self.sensor, T_world_sensor)
        stats = self.tsdf.statistics()
        self.seen_cells.append(stats.seen_cells)
        return stats

    def moved(self, along: np.ndarray) -> None:
        """The robot went through body poses ``along`` (K, 4, 4), world from body: its ball
        was free all the way (the planners keep the path they need)."""
        self.tsdf.mark_free(along[:, :3, 3], self.config.robot.radius)
        self.planner.moved(along)
        if self.global_goals is not None:
            self.global_goals.moved(along)

    def look_around(self, T_world_body: np.ndarray) -> list[MotionPrimitive]:
        """The start's look-around from ``T_world_body`` (world from body), in the order it
        is executed: a full turn in place in 2D; in 3D a full turn at each of three tilts:
        two tilts up (about 40 degrees with the default pitch rate), level, two tilts down,
        and back.  The tilted turns are made about the world's vertical
        (:func:`~volexplore.robot.turn_about_vertical`): the primitives' yaw turns about
        the body's own z axis (eq. 2), and a turn while tilted would swing the camera's
        pitch from plus to minus the tilt instead of keeping it.  With a 45 degree vertical
        field of view that shows every heading from -62 to +62 degrees of elevation, which
        covers the voxels next to the robot's ball that its first motions sweep.  It stops
        as soon as a motion that moves the robot is admissible."""
        by_name = {p.name: p for p in self.primitives}
        turn = full_turn(self.primitives)
        if not turn or self.planar or "pitch_up" not in by_name:
            return turn
        up, down = by_name["pitch_up"], by_name["pitch_down"]
        sequence: list[MotionPrimitive] = []
        T = np.asarray(T_world_body, dtype=np.float64)
        for stage in ([up, up], "turn", [down, down], "turn", [down, down], "turn", [up, up]):
            for primitive in (turn if stage == "turn" else stage):
                if stage == "turn":  # about the world's vertical, at the tilt reached here
                    primitive = turn_about_vertical(T, primitive)
                sequence.append(primitive)
                T = primitive.end_pose(T)
        return sequence

    def begin_look_around(self, T_world_body: np.ndarray) -> None:
        """Queue the look-around from ``T_world_body`` before the first motion
        (``explore.look_around``)."""
        self._looking = self.look_around(T_world_body)

    def next_motion(self, T_world_body: np.ndarray) -> Decision:
        """The next motion from ``T_world_body`` (world from body)."""
        if self._looking and not self.can_move(T_world_body):
            # Look around before the first motion (no plan: the step is a fixed turn).
            return Decision(self._looking.pop(0), None)
        self._looking = []
        held = None
        if self._holding():
            # The global layer holds the motion (a stall handed it over and its visit has not
            # ended): the tree is not asked.  The step's plan is the global layer's, with no
            # information value (it is not the tree's).
            held = self._global_step(T_world_body, stalled=True)
            if held.first_step is not None:
                return self._towards_goal(T_world_body, held, dataclasses.replace(held, best_value=math.nan))
        # The local layer: the paper's tree (Algorithm 1, lines 1-21).
        plan = self.planner.plan(T_world_body)
        if plan.first_step is None:
            return Decision(None, plan, stop_reason=plan.stop_reason or "no admissible motion primitive "
                            "from the current pose")
        if self.global_goals is None:
            return Decision(plan.first_step, plan)
        little = plan.best_value <= self.planner.info_min  # INFOMIN (Algorithm 1, line 15)
        stalled = held is not None or self.stalled()
        if not (little or stalled):
            self.global_goals.interrupt()  # the tree found enough: it chooses the motion
            self._unreachable_for, self._standing = 0, None
            return Decision(plan.first_step, plan)
        # The global layer: nothing worth INFOMIN within the tree's reach (or what it
        # promises does not come): head for the nearest frontier cluster's viewpoints.
        goal = held if held is not None else self._global_step(T_world_body, stalled)
        if goal.first_step is not None:
            self._unreachable_for, self._standing = 0, None
            return self._towards_goal(T_world_body, goal, plan)
        if goal.stop_reason == "no frontier cluster left":
            return Decision(None, plan, stop_reason="no frontier cluster left")  # explored
        # No cluster reachable now: the tree's step, for as long as the map still grows, or
        # (the map not growing) for as long as the robot still moves.
        self._unreachable_for = self._unreachable_for + 1 if stalled else 0
        limit = mode_default(self.config.frontier.unreachable_steps, "frontier.unreachable_steps", self.planar)
        if limit is not None and self._unreachable_for >= limit:
            return Decision(None, plan, stop_reason=f"no reachable frontier cluster left, and the map did not "
                                                    f"grow in {limit} steps")
        here = T_world_body[:3, 3]
        if not stalled:
            self._standing = None
        elif self._standing is not None and np.linalg.norm(here - self._standing[0]) < _STILL:
            self._standing = (self._standing[0], self._standing[1] + 1)
        else:
            self._standing = (here.copy(), 1)
        limit = self.config.frontier.standstill_steps
        if limit is not None and self._standing is not None and self._standing[1] >= limit:
            return Decision(None, plan, stop_reason=f"the robot stood still for {limit} steps with no reachable "
                                                    f"frontier cluster, and the map did not grow")
        return Decision(plan.first_step, plan)

    @property
    def unreachable_steps(self) -> int:
        """Steps in a row with frontier clusters left, none reachable, and the map not growing
        (what ``frontier.unreachable_steps`` stops the run at)."""
        return self._unreachable_for

    def _global_step(self, T_world_body: np.ndarray, stalled: bool) -> Plan:
        """The global layer's plan from ``T_world_body``; a hand-over by a stall starts a hold
        (``frontier.hold_visit``), which ends with the visit (a try counted) or with no step."""
        tries = self.global_goals.visits
        if stalled and self._held_at is None and mode_default(self.config.frontier.hold_visit,
                                                             "frontier.hold_visit", self.planar):
            self._held_at = tries
        goal = self.global_goals.plan(T_world_body)
        if goal.first_step is None or self.global_goals.visits != tries:
            self._held_at = None  # the visit ended (or none began): the tree may choose again
        return goal

    def _towards_goal(self, T_world_body: np.ndarray, step: Plan, recorded: Plan) -> Decision:
        """The step towards the global layer's goal: the tree's under the progress term where
        its best node gets nearer (:meth:`_guided`), else the first step of the global layer's
        ``step``, with ``recorded`` as the step's plan."""
        guided = self._guided(T_world_body)
        if guided is not None:
            step = recorded = guided
        return Decision(step.first_step, recorded, towards_frontier=True, goal=self.global_goals.goal)

    def _guided(self, T_world_body: np.ndarray) -> Plan | None:
        """The tree's plan with the progress term (``frontier.progress_weight``): each node's
        value gains the weight times how much nearer the global layer's drive target it stands
        (m along the wavefront), where the global layer's step is a drive; the plan where its
        best node is nearer than the robot, else None (the drive's step stands)."""
        weight = self.config.frontier.progress_weight
        if not weight or self.global_goals.drive_distance is None:
            return None
        progress = self.global_goals.progress
        plan = self.planner.plan(T_world_body, bonus=lambda poses: weight * progress(poses))
        if plan.first_step is None or not progress(plan.best_path[[0, -1]])[1] > 0.0:
            return None
        return plan

    def can_move(self, T_world_body: np.ndarray) -> bool:
        """Whether some primitive that moves the robot is admissible from ``T_world_body``."""
        n = self.config.planner.collision_samples
        body = T_world_body[:3, 3]
        self.predictor.refresh()
        for primitive in self.primitives:
            if primitive.length > 0.0:
                along = primitive.poses(T_world_body, n)[:, :3, 3]
                if self.predictor.known_free(along, self.config.robot.radius, body=body).all():
                    return True
        return False

    def _holding(self) -> bool:
        """A stall handed the global layer the motion and its visit has not ended yet (no try
        counted since, ``frontier.hold_visit``): the map that its drive grows does not hand the
        motion back to the tree, which would re-view what it stalled on (the office, seed 0:
        the tree took the motion back after 4-11 steps each time, nine times in 240 steps)."""
        return self._held_at is not None and self.global_goals.visits == self._held_at

    def stalled(self) -> bool:
        """The map's seen cells grew by less than ``frontier.stall_gain`` (a fraction) over
        the last ``frontier.stall_steps`` integrations: the tree keeps choosing views that do
        not add to the map (unseen voxels it predicts visible that the sensor never reaches)."""
        f = self.config.frontier
        if len(self.seen_cells) <= f.stall_steps:
            return False
        now, before = self.seen_cells[-1], self.seen_cells[-1 - f.stall_steps]
        return now - before < f.stall_gain * now
