"""Receding-horizon tree search over motion primitives (Sec. V, Algorithm 1).

From the current pose the planner grows a tree of motion primitives level by
level.  A new node is admitted only if the map knows the robot's ball to be free
along the whole primitive (unknown space is not free) and no node of the tree
already sits in the same pose cell (the overlap pruning of Sec. V).  Every node's
view is predicted from the map (:mod:`volexplore.predictor`); the value of a
node is the information of the path from the root to it (eq. 22), computed by
a depth-first search with branch-and-bound.  While the best value is at most
``info_min`` the horizon grows by one level (Algorithm 1, lines 15-16).  The
first primitive towards the best node is returned.

Every planner has one small interface (:class:`Planner`: the current body pose in, a
:class:`Plan` with its first motion out, reading only the map through its predictor) and
grows its tree with :class:`PrimitiveTree` (the same primitives and collision rule for
all); :func:`volexplore.planners.build_planner` builds the one ``[planner] kind`` names.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .config import PlannerConfig, mode_default
from .errors import ConfigError
from .kernels.prediction import sort_by_key, tree_values
from .predictor import MeasurementBuffer, MeasurementPredictor, PathPrecision
from .robot import MotionPrimitive
from .se3 import propagate_batch, so3_log


@dataclass
class Plan:
    """The result of one planning step."""

    first_step: MotionPrimitive | None  #: the primitive to execute, None if none is admissible
    best_value: float  #: information of the best path, nats (eq. 22); a baseline's own score (see its docs)
    best_path: np.ndarray  #: (K, 4, 4) body poses from the root to the best node
    node_poses: np.ndarray  #: (N, 4, 4) body poses of all tree nodes (node 0 = root)
    parent: np.ndarray  #: (N,) parent node, -1 for the root
    values: np.ndarray  #: (N,) path information (NaN where branch-and-bound skipped the node)
    horizon: int  #: the horizon finally used
    num_measurements: int  #: predicted voxel measurements over all nodes
    predict_time_s: float
    plan_time_s: float
    visited: int  #: nodes whose path value was evaluated, the root's (0) included
    primitive: np.ndarray  #: (N,) index of the primitive that leads to each node, -1 for the root
    stop_reason: str = ""  #: why ``first_step`` is None, where the planner says (e.g. no frontier cluster left)
    #: seconds per stage of the tree planner's step: "expand" (eq. 2 and the collision rule),
    #: "depths" (eq. 12-13), "band" (eq. 14), "values" (eq. 21-22 with branch-and-bound)
    stage_times_s: dict = field(default_factory=dict)
    expanded: int | None = None  #: nodes whose children the tree generated (the tree planner; None for others)
    predicted: int | None = None  #: nodes whose views were predicted (eq. 12-14; the tree planner)

    @property
    def num_nodes(self) -> int:
        return len(self.parent)

    @property
    def num_pruned(self) -> int:
        """Nodes whose path values branch-and-bound skipped (their views were predicted)."""
        return self.num_nodes - self.visited

    def tree_segments(self) -> np.ndarray:
        """(N - 1, 2, 3) parent-to-child position segments, for logging."""
        child = np.arange(1, self.num_nodes)
        return np.stack([self.node_poses[self.parent[child], :3, 3], self.node_poses[child, :3, 3]], axis=1)


class Planner(Protocol):
    """What the agent needs of a planner: the primitives it moves by, and a plan from the
    current body pose (world from body) that reads only the map.  A planner without a tree
    (a baseline) returns a :class:`Plan` whose nodes are the root and its chosen path.
    Register a new one in :data:`PLANNERS` under its ``[planner] kind``."""

    primitives: tuple[MotionPrimitive, ...]
    #: whether the agent's global layer (frontier clusters with viewpoints) supplies the goal
    #: when its plans find too little (the information planners)
    uses_global_goals: bool

    def plan(self, T_world_body: np.ndarray) -> Plan:
        """A plan from ``T_world_body``; ``Plan.first_step`` is the motion to execute
        (None: no admissible motion)."""
        ...

    def moved(self, along: np.ndarray) -> None:
        """The robot went through body poses ``along`` (K, 4, 4), world from body."""
        ...


class PrimitiveTree:
    """The motion-primitive tree every planner grows: poses reached from a parent pose by
    one primitive of U (eq. 2), admitted only where the map knows the robot's ball free
    along the whole primitive (the collision rule of Sec. VI, unknown space is not free)
    and, in 3D, the body stays within ``max_tilt_deg`` of upright; at most one node per
    pose cell (the overlap pruning of Sec. V).  Poses are world from body."""

    def __init__(self, config: PlannerConfig, primitives: tuple[MotionPrimitive, ...],
                 predictor: MeasurementPredictor, clearance: float, planar: bool) -> None:
        if not primitives:
            raise ConfigError("the planner needs at least one motion primitive")
        self.config = config
        self.primitives = tuple(primitives)
        self.predictor = predictor
        self.clearance = float(clearance)  # the robot radius: trunc_pos adds the safety margin (Sec. VI)
        self.planar = planar
        self.v = np.array([p.v for p in self.primitives], dtype=np.float64)
        self.w = np.array([p.omega for p in self.primitives], dtype=np.float64)
        self.dt = np.array([p.duration for p in self.primitives], dtype=np.float64)
        self.length = np.array([p.length for p in self.primitives], dtype=np.float64)

    def pose_keys(self, poses: np.ndarray) -> list[tuple]:
        """Overlap-pruning cells of body poses: position, heading (and in 3D pitch/roll)."""
        c = self.config
        pos = np.round(poses[:, :3, 3] / c.prune_distance).astype(np.int64)
        angle = math.radians(c.prune_angle_deg)
        if self.planar:
            yaw = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
            bins = np.round(yaw / angle).astype(np.int64) % max(1, int(round(2 * math.pi / angle)))
            return [tuple(p[:2]) + (int(b),) for p, b in zip(pos, bins)]
        rotvec = np.round(so3_log(poses[:, :3, :3]) / angle).astype(np.int64)
        return [tuple(p) + tuple(r) for p, r in zip(pos, rotvec)]

    def admissible(self, parent_poses: np.ndarray, body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End poses (Np, M, 4, 4) of every primitive from each parent pose (eq. 2), and
        whether each is admissible (Np, M); ``body``: where the robot stands now."""
        c = self.config
        end = propagate_batch(parent_poses, self.v, self.w, self.dt)  # (Np, M, 4, 4), eq. (2)
        n_par, n_prim = end.shape[:2]
        ok = np.ones((n_par, n_prim), dtype=bool)
        # Collision: the robot's ball must be known free along the whole primitive.
        for k in range(1, c.collision_samples + 1):
            mid = end if k == c.collision_samples else propagate_batch(
                parent_poses, self.v, self.w, self.dt * (k / c.collision_samples))
            ok &= self.predictor.known_free(mid[:, :, :3, 3].reshape(-1, 3), self.clearance,
                                            body=body).reshape(n_par, n_prim)
        if not self.planar:
            tilt = np.degrees(np.arccos(np.clip(end[:, :, 2, 2], -1.0, 1.0)))
            ok &= tilt <= c.max_tilt_deg
        return end, ok

    def admits(self, T_world_body: np.ndarray, primitive: MotionPrimitive) -> bool:
        """Whether ``primitive`` is admissible from ``T_world_body`` (world from body), the
        robot standing there."""
        _, ok = self.admissible(np.asarray(T_world_body, dtype=np.float64)[None], T_world_body[:3, 3])
        return bool(ok[0, self.primitives.index(primitive)])

    def expand(self, parents: np.ndarray, poses: list[np.ndarray], seen: set) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Children of ``parents`` (indices into ``poses``, ``poses[0]`` the root): (parent
        ids, primitive ids, end poses), admissible and in pose cells not in ``seen`` (which
        takes their cells)."""
        end, ok = self.admissible(np.stack([poses[i] for i in parents]), poses[0][:3, 3])
        pi, mi = np.nonzero(ok)
        cand = end[pi, mi]
        keep = []
        for idx, key in enumerate(self.pose_keys(cand)):
            if key not in seen:
                seen.add(key)
                keep.append(idx)
        keep = np.asarray(keep, dtype=np.int64)
        return parents[pi[keep]], mi[keep], cand[keep] if len(keep) else np.zeros((0, 4, 4))

    def grow(self, T_world_body: np.ndarray, depth: int, max_nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tree ``depth`` primitives deep from ``T_world_body``, breadth first, at most
        ``max_nodes`` nodes: (node poses (N, 4, 4), parent (N,), primitive (N,)), node 0 the
        root (parent and primitive -1)."""
        poses = [np.asarray(T_world_body, dtype=np.float64)]
        parent, prim = [-1], [-1]
        seen = set(self.pose_keys(poses[0][None]))
        level = np.array([0], dtype=np.int64)
        for _ in range(depth):
            if not len(level) or len(poses) >= max_nodes:
                break
            par, mi, child = self.expand(level, poses, seen)
            child = child[: max_nodes - len(poses)]
            level = np.arange(len(poses), len(poses) + len(child), dtype=np.int64)
            poses.extend(child)
            parent.extend(par[: len(child)].tolist())
            prim.extend(mi[: len(child)].tolist())
        return np.stack(poses), np.asarray(parent, dtype=np.int64), np.asarray(prim, dtype=np.int64)


def branch(parent: np.ndarray, node: int) -> list[int]:
    """The nodes from the root's child to ``node`` (empty for the root)."""
    path = []
    while node > 0:
        path.append(node)
        node = int(parent[node])
    return path[::-1]


class _GrownTree:
    """A plan's tree as far as it has grown: node poses (world from body), parents,
    primitives and levels in creation order (level by level), the overlap-pruning cells
    taken, and each level's predicted views packed in ``measured`` one level after another.
    ``ends[b]``: (nodes, measurements, whether the tree grows past level b) once b levels
    are built, so that the tree at any horizon is a prefix.  It depends on the pose it grew
    from, the map and the planner's configuration only; a plan from the same pose on the same
    map version with the same configuration reuses it."""

    def __init__(self, T_world_body: np.ndarray, map_version: int, config: PlannerConfig, pose_keys,
                 measured: MeasurementBuffer) -> None:
        root = np.array(T_world_body, dtype=np.float64)
        self._key = (map_version, root.tobytes(), config)
        self.poses, self.parent, self.prim, self.level = [root], [-1], [-1], [0]
        self.seen = set(pose_keys(root[None]))
        self.offsets = [np.zeros(2, dtype=np.int64)]  # per level: its views' measurement offsets (the root has none)
        self.keys, self.meas, self.gain = [], [], [np.zeros(1)]  # per level (the path recursion sorts them)
        self.sorted_parts = []  # per level: its measurements sorted by key (path recursion)
        self.measured = measured
        measured.clear()  # every level's measurements, packed one after another
        self.n_meas = 0
        self.built = 0
        self.ends = [(1, 0, True)]
        self.expanded = self.predicted = 0  # nodes expanded, views predicted, over its plans

    def grew_from(self, T_world_body: np.ndarray, map_version: int, config: PlannerConfig) -> bool:
        """Whether this tree grew from ``T_world_body`` on the map at ``map_version`` with
        ``config``."""
        return self._key == (map_version, np.asarray(T_world_body, dtype=np.float64).tobytes(), config)


class TreePlanner:
    """Algorithm 1 with overlap pruning and branch-and-bound."""

    #: the agent's global layer supplies the goal when the tree finds too little
    #: (see :class:`volexplore.agent.Agent`)
    uses_global_goals = True

    def moved(self, along: np.ndarray) -> None:
        """The robot went through ``along`` (the tree is grown afresh at every replan)."""

    def __init__(self, config: PlannerConfig, primitives: tuple[MotionPrimitive, ...],
                 predictor: MeasurementPredictor, T_body_sensor: np.ndarray, clearance: float,
                 planar: bool) -> None:
        self.config = config
        self.info_min = mode_default(config.info_min, "planner.info_min", planar)  #: INFOMIN, nats
        self.tree = PrimitiveTree(config, primitives, predictor, clearance, planar)
        self.primitives = self.tree.primitives
        self.predictor = predictor
        self.T_body_sensor = np.asarray(T_body_sensor, dtype=np.float64)
        self.planar = planar
        self._measured = MeasurementBuffer()  # a plan's predicted measurements (reused)
        self._grown: _GrownTree | None = None  # the last plan's tree, its views in _measured

    # -------------------------------------------------------------- planning
    def plan(self, T_world_body: np.ndarray, bonus=None) -> Plan:
        """One planning step from the current body pose (Algorithm 1).  ``bonus``: a function
        of the tree's node poses (N, 4, 4) giving each node a value (nats) added to its path
        information when the best node is chosen (the global layer's progress term); with it,
        branch-and-bound is off (its bound knows nothing of the bonus) and ``best_value`` stays
        the best path's information.

        A plan from the pose and map of the previous plan (the progress term's plan after the
        tree's own) values the views that plan predicted instead of predicting them again: the
        tree and its views depend on the pose and the map only, so the plan is the same."""
        c = self.config
        t_start = time.perf_counter()
        self.predictor.refresh()
        tree = self._grown
        if tree is None or not tree.grew_from(T_world_body, self.predictor.map_version, c):
            tree = self._grown = _GrownTree(T_world_body, self.predictor.map_version, c, self.tree.pose_keys,
                                            self._measured)
        stages = dict.fromkeys(("expand", "depths", "band", "values"), 0.0)
        expanded, predicted = tree.expanded, tree.predicted
        horizon = c.horizon
        while True:
            # Grow the tree to the horizon, predicting each new level's views (lines 3-6, 12-13).
            self._grow(tree, horizon, stages)
            b = min(horizon, tree.built)  # the levels the tree has at this horizon
            n_nodes, n_meas, grows = tree.ends[b]
            # Path values by depth-first search, with branch-and-bound (lines 7-11, eq. 21-22).
            t0 = time.perf_counter()
            values, best, visited = self._evaluate(tree, b, bonus is None and c.branch_and_bound)
            if bonus is not None and n_nodes > 1:
                total = values + bonus(np.stack(tree.poses[:n_nodes]))
                best = int(np.argmax(total[1:])) + 1 if np.isfinite(total[1:]).any() else 0
            stages["values"] += time.perf_counter() - t0
            best_value = float(values[best]) if best > 0 else 0.0
            if best_value > self.info_min or horizon >= c.max_horizon or not grows:
                break
            horizon += 1  # Algorithm 1, line 16: look one primitive further
        parent_a = np.asarray(tree.parent[:n_nodes], dtype=np.int64)
        path = branch(parent_a, best)
        node_poses = np.stack(tree.poses[:n_nodes])
        prim = tree.prim[:n_nodes]
        first = self.primitives[prim[path[0]]] if path else None
        return Plan(first, best_value, node_poses[[0] + path], node_poses, parent_a, values, horizon, n_meas,
                    stages["depths"] + stages["band"], time.perf_counter() - t_start, visited + 1,  # + the root
                    np.asarray(prim, dtype=np.int64), stage_times_s=stages, expanded=tree.expanded - expanded,
                    predicted=tree.predicted - predicted)

    def _grow(self, tree: _GrownTree, horizon: int, stages: dict) -> None:
        """Grow ``tree`` level by level up to ``horizon`` levels (while it has open nodes and
        fewer than ``max_nodes``), predicting each new level's views: the children of the
        last level's nodes (eq. 2, the collision rule, overlap pruning), their predicted
        depths (eq. 12-13) and band measurements (eq. 14)."""
        c = self.config
        while tree.built < horizon and tree.ends[tree.built][2]:
            t0 = time.perf_counter()
            open_nodes = np.arange(tree.ends[tree.built - 1][0] if tree.built else 0, len(tree.poses), dtype=np.int64)
            par, mi, child = self.tree.expand(open_nodes, tree.poses, tree.seen)
            stages["expand"] += time.perf_counter() - t0
            tree.expanded += len(open_nodes)
            child = child[: max(0, c.max_nodes - len(tree.poses))]
            par, mi = par[: len(child)], mi[: len(child)]
            tree.built += 1
            tree.poses.extend(child)
            tree.parent.extend(par.tolist())
            tree.prim.extend(mi.tolist())
            tree.level.extend([tree.built] * len(child))
            if len(child):
                t0 = time.perf_counter()
                path = self._path_precision(par, tree) if c.path_recursion and tree.built > 1 else None
                stages["depths"] += time.perf_counter() - t0  # (the recursion's part of eq. 13)
                views = self.predictor.predict(child @ self.T_body_sensor, path, into=tree.measured)
                tree.predicted += len(child)
                stages["depths"] += views.depth_time_s
                stages["band"] += views.band_time_s
                tree.offsets.append(views.offsets[1:] + tree.n_meas)
                tree.n_meas += views.num_measurements
                tree.keys.append(views.keys)
                tree.meas.append(views.meas_precision)
                tree.gain.append(views.gain)
                tree.sorted_parts.append(None)  # sorted by key when a later level needs it
            tree.ends.append((len(tree.poses), tree.n_meas, len(child) > 0 and len(tree.poses) < c.max_nodes))

    def _path_precision(self, par, tree: _GrownTree):
        """The earlier views of each new view's path (its parent ``par`` and up to the root)
        and their predicted precisions, for the recursion after eq. (21)."""
        offsets, sorted_parts = tree.offsets, tree.sorted_parts
        for i, part in enumerate(sorted_parts):
            if part is None:
                local = np.concatenate([[0], offsets[i + 1] - offsets[i][-1]])  # the level's own
                sorted_parts[i] = sort_by_key(local, tree.keys[i], tree.meas[i])
        earlier = np.full((len(par), len(sorted_parts)), -1, dtype=np.int64)
        parent_a = np.asarray(tree.parent, dtype=np.int64)
        node = np.asarray(par, dtype=np.int64)
        for i in range(len(sorted_parts)):  # parent first, then up the path
            earlier[:, i] = np.where(node > 0, node, -1)
            node = np.where(node > 0, parent_a[np.maximum(node, 0)], 0)
        return PathPrecision(np.concatenate([p[0] for p in sorted_parts]),
                             np.concatenate([p[1] for p in sorted_parts]), np.concatenate(offsets), earlier)

    def _evaluate(self, tree: _GrownTree, max_level: int, branch_and_bound: bool):
        """The path values of ``tree``'s nodes down to level ``max_level`` (a prefix of it)."""
        n_nodes, n_meas, _ = tree.ends[max_level]
        parent_a = np.asarray(tree.parent[:n_nodes], dtype=np.int64)
        first_child = np.full(n_nodes, -1, dtype=np.int64)
        next_sibling = np.full(n_nodes, -1, dtype=np.int64)
        for node in range(n_nodes - 1, 0, -1):  # children keep their creation order
            p = parent_a[node]
            next_sibling[node] = first_child[p]
            first_child[p] = node
        measured = tree.measured
        return tree_values(parent_a, first_child, next_sibling, np.asarray(tree.level[:n_nodes], dtype=np.int64),
                           np.concatenate(tree.offsets[:max_level + 1]), measured.keys[:n_meas],
                           measured.prior_var[:n_meas], measured.meas_precision[:n_meas],
                           np.concatenate(tree.gain[:max_level + 1]), max_level, branch_and_bound,
                           self.predictor.tsdf.block_resolution)
