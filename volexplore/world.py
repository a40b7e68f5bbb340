"""The simulated world: a ground-truth scene that renders the agent's depth readings,
places the robot at its start, and answers the evaluation's ground-truth questions.

Nothing on the agent's side (map, predictor, planner, global layer: see
:mod:`volexplore.agent`) imports this module or holds a :class:`Scene`; the runner
takes depth from the world and hands it to the agent (tests/test_architecture.py).
"""

from __future__ import annotations

import math

import numpy as np

from .config import Config, mode_default
from .errors import VolexploreError
from .scene import Scene
from .se3 import pose_from_xyz_yaw
from .sensors import Sensor


class World:
    """A scene to explore, with the seeded noise of the simulated sensor.

    Args:
        scene: the ground truth (a mesh; a 2D scene adds its occupancy map and slice plane).
        seed: seeds the depth noise (the run's ``config.seed``).
    """

    def __init__(self, scene: Scene, seed: int) -> None:
        self.scene = scene
        self.rng = np.random.default_rng(seed)

    @property
    def planar(self) -> bool:
        """A 2D scene: the robot lives in the slice plane ``z = slice_height``."""
        return self.scene.is_2d

    @property
    def slice_height(self) -> float | None:
        return self.scene.slice_height if self.planar else None

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The scene's bounding box (lo (3,), hi (3,)), world frame."""
        lo, hi = self.scene.bounds
        return np.asarray(lo, dtype=np.float64).copy(), np.asarray(hi, dtype=np.float64).copy()

    def render(self, sensor: Sensor, T_world_sensor: np.ndarray) -> np.ndarray:
        """A noisy reading of ``sensor`` at ``T_world_sensor`` (world from sensor), eq. (5).
        REP 117: rays that see nothing within range read +inf (they clear the space in front)."""
        return self.scene.render_depth(sensor, T_world_sensor, rng=self.rng, rep117=True)

    def clearance(self, positions: np.ndarray) -> float:
        """Ground truth, for evaluation only: the smallest distance (m) from ``positions``
        (N, 3), world frame, to the nearest surface."""
        return float(np.min(self.scene.distance(positions)))

    def start_pose(self, config: Config, bounds: tuple[np.ndarray, np.ndarray],
                   start: list[float] | None = None) -> np.ndarray:
        """The start body pose (world from body), checked: ``start`` (x, y[, z[, yaw]]), the
        config's, or one the scene offers inside ``bounds`` (the simulator places the robot)."""
        T_world_body = self._start(config, bounds, start)
        self._check_start(T_world_body[:3, 3], config.robot.radius, bounds)
        return T_world_body

    def _start(self, config: Config, bounds, start) -> np.ndarray:
        scene = self.scene
        start = start if start is not None else config.explore.start
        clearance = config.robot.radius + config.robot.safety_margin
        if start is None:
            # Prefer a start from which the walls are beyond the sensor's minimum range
            # (else the first readings are all "too close" and nothing is known free).
            try:
                min_range = mode_default(config.sensor.min_range, "sensor.min_range", self.planar)
                return scene.free_start(max(clearance, min_range + config.map.voxel_size), bounds)
            except VolexploreError:
                return scene.free_start(clearance, bounds)
        vals = [float(v) for v in start]
        if len(vals) < 2 or len(vals) > 4 or not all(math.isfinite(v) for v in vals):
            raise VolexploreError(f"start must be X,Y[,Z[,YAW]] with finite numbers, got {start!r}")
        if scene.is_2d:
            z = scene.slice_height  # the 2D robot lives in the slice plane
        else:
            z = vals[2] if len(vals) > 2 else scene.bounds[0][2] + config.robot.sensor_height
        yaw = vals[3] if len(vals) > 3 else 0.0
        return pose_from_xyz_yaw(vals[0], vals[1], z, yaw)

    def _check_start(self, p: np.ndarray, radius: float, bounds) -> None:
        """The start must be inside the bounds and (ground truth) clear of obstacles by the radius."""
        lo, hi = bounds
        if np.any(p < lo) or np.any(p > hi):
            raise VolexploreError(f"start position {p.round(3).tolist()} is outside the exploration bounds "
                                  f"{lo.round(3).tolist()} .. {hi.round(3).tolist()}")
        clearance = float(self.scene.distance(p[None])[0])
        if self.scene.is_2d and self.scene.occupancy is not None:
            if bool(self.scene.occupancy.is_occupied(p[None, :2])[0]):
                clearance = 0.0
        if clearance < radius:
            raise VolexploreError(f"start position {p.round(3).tolist()} is in collision: {clearance:.3f} m from "
                                  f"the nearest surface, robot radius {radius} m")


def exploration_bounds(config: Config, world: World) -> tuple[tuple[np.ndarray, np.ndarray], str]:
    """The exploration bounds the runner gives the agent, and where they came from:
    ``explore.bounds_min``/``bounds_max`` where the config sets them, else the scene's
    bounding box ("config", "scene", or "config+scene" for one corner each)."""
    lo, hi = world.bounds
    e = config.explore
    if e.bounds_min is not None:
        lo = np.asarray(e.bounds_min, dtype=np.float64)
    if e.bounds_max is not None:
        hi = np.asarray(e.bounds_max, dtype=np.float64)
    if np.any(hi <= lo):
        raise VolexploreError(f"exploration bounds are empty: min {lo.tolist()}, max {hi.tolist()}")
    given = (e.bounds_min is not None) + (e.bounds_max is not None)
    return (lo, hi), ("scene", "config+scene", "config")[given]
