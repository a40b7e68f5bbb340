"""Frontier goals: leaving explored rooms for unexplored ones (Sec. V).

The tree planner sees information only as far as its horizon and the sensor's
range reach.  When the best path it finds is worth at most ``info_min`` (after
the horizon extension of Algorithm 1), every frontier within reach has been
looked at, and the robot would wander.  In 3D it also happens that the tree keeps
promising information that never comes (unseen voxels the prediction deems
visible that the sensor does not reach, e.g. at grazing angles): the agent then
sees the map stop growing (:meth:`volexplore.agent.Agent.stalled`).  The
navigator then steers it towards the nearest place from which many frontier
voxels (unseen voxels next to seen free
space, which the predictor treats as surfaces with the pseudo-prior of Sec. V)
lie within sensor range: a breadth-first wavefront over the cells of the
exploration bounds that the map knows free (the same collision rule as the
planner), from those goal cells out to the robot.  The first primitive of the
tree path to the node nearest the goals (along the wavefront) is executed.  Only
the map is read; places the robot has already stood at are no goals (a frontier
that persists there cannot be seen from there).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy import ndimage

from .config import Config, FrontierConfig
from .planner import Plan
from .predictor import MeasurementPredictor
from .robot import MotionPrimitive


class FrontierNavigator:
    """Chooses a first step towards the nearest frontier goal over known free space."""

    def __init__(self, config: FrontierConfig, predictor: MeasurementPredictor, clearance: float,
                 primitives: tuple[MotionPrimitive, ...], planar: bool) -> None:
        self.config = config
        self.predictor = predictor
        self.clearance = float(clearance)
        self.primitives = primitives
        self.planar = planar
        lo, hi = predictor.lo, predictor.hi
        self.shape = np.maximum(1, np.ceil((hi - lo) / config.cell).astype(np.int64))  # wavefront cells
        if planar:
            self.shape[2] = 1  # one layer of cells: the slice
        self.visited = np.zeros(self.shape, dtype=bool)
        self.last_distance: float = math.nan  #: wavefront distance (cells) of the chosen node, for logging

    def _cells(self, points: np.ndarray) -> np.ndarray:
        idx = np.floor((points - self.predictor.lo) / self.config.cell).astype(np.int64)
        return np.clip(idx, 0, self.shape - 1)

    def visit(self, position: np.ndarray) -> None:
        """The robot stood at ``position``: no goal there from now on."""
        self.visited[tuple(self._cells(np.asarray(position, dtype=np.float64).reshape(1, 3))[0])] = True

    def first_step(self, plan: Plan, frontiers: np.ndarray) -> MotionPrimitive | None:
        """The first primitive of the tree path towards the nearest frontier goal, or None
        when no goal is reachable through known free space (or no node gets closer)."""
        c = self.config
        shape = self.shape
        if len(frontiers) == 0 or plan.num_nodes < 2:
            return None
        # Known-free cells (the planner's collision rule at the cell centres).
        ii = np.stack(np.meshgrid(*(np.arange(n) for n in shape), indexing="ij"), axis=-1).reshape(-1, 3)
        centres = self.predictor.lo + (ii + 0.5) * c.cell
        if self.planar:
            centres[:, 2] = plan.node_poses[0, 2, 3]
        free = self.predictor.known_free(centres, self.clearance, body=plan.node_poses[0, :3, 3]).reshape(shape)
        node_cells = self._cells(plan.node_poses[:, :3, 3])
        free[tuple(node_cells.T)] = True  # tree nodes are admissible poses
        # Goal cells: many frontier voxels within reach, not where the robot already stood.
        counts = np.zeros(shape, dtype=np.float64)
        np.add.at(counts, tuple(self._cells(frontiers).T), 1.0)
        k = int(math.ceil(c.reach / c.cell))
        size = (2 * k + 1, 2 * k + 1, 1 if self.planar else 2 * k + 1)
        near = ndimage.uniform_filter(counts, size=size, mode="constant") * np.prod(size)
        goal = free & (near >= c.min_voxels - 0.5) & ~self.visited
        if not goal.any():
            return None
        dist = _wavefront(free, goal)
        d_nodes = dist[tuple(node_cells.T)]
        if not np.isfinite(d_nodes[0]):
            return None  # no goal reachable through known free space
        # Nearest node along the wavefront; among equally near ones, the one heading
        # most nearly down the wavefront from where the robot stands (turn before going).
        root = node_cells[0]
        around = root + np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
        inside = np.all((around >= 0) & (around < shape), axis=1)
        around = around[inside]
        downhill = around[np.argmin(dist[tuple(around.T)])] - root
        heading = plan.node_poses[:, :3, 0]  # body x axes
        score = d_nodes - 0.9 * (heading @ downhill.astype(np.float64))
        best = int(np.argmin(score))
        if best == 0 or not np.isfinite(score[best]):
            return None
        self.last_distance = float(d_nodes[best])
        node = best
        while plan.parent[node] > 0:
            node = plan.parent[node]
        return self.primitives[plan.primitive[node]]


@njit(cache=True)
def _wavefront(free, goal):
    """Breadth-first distance (in 6-connected cell steps) from the goal cells through free cells."""
    nx, ny, nz = free.shape
    dist = np.full(free.shape, np.inf)
    queue = np.empty((nx * ny * nz, 3), dtype=np.int64)
    head = 0
    tail = 0
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if goal[i, j, k]:
                    dist[i, j, k] = 0.0
                    queue[tail, 0], queue[tail, 1], queue[tail, 2] = i, j, k
                    tail += 1
    steps = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    while head < tail:
        i, j, k = queue[head, 0], queue[head, 1], queue[head, 2]
        head += 1
        for s in range(6):
            a, b, e = i + steps[s, 0], j + steps[s, 1], k + steps[s, 2]
            if 0 <= a < nx and 0 <= b < ny and 0 <= e < nz and free[a, b, e] and dist[a, b, e] == np.inf:
                dist[a, b, e] = dist[i, j, k] + 1.0
                queue[tail, 0], queue[tail, 1], queue[tail, 2] = a, b, e
                tail += 1
    return dist


def build_navigator(config: Config, predictor: MeasurementPredictor, primitives: tuple[MotionPrimitive, ...],
                    planar: bool) -> FrontierNavigator | None:
    """The frontier navigator that ``config.frontier`` describes, or None where it is off."""
    if not config.frontier.enabled:
        return None
    return FrontierNavigator(config.frontier, predictor, config.robot.radius, primitives, planar)
