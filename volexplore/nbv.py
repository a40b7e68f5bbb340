"""The ``nbv`` baseline: receding-horizon next-best-view exploration in the manner of NBVP
(A. Bircher, M. Kamel, K. Alexis, H. Oleynikova, R. Siegwart, "Receding Horizon
'Next-Best-View' Planner for 3D Exploration", ICRA 2016), on the same sensor, map, motion
primitives and collision rule as the information planners.

Every replan grows a random tree (RRT-like) of body poses from the current one: a point
drawn uniformly in the exploration bounds (in the slice plane in the planar mode), the
tree node nearest it, and from that node the admissible primitive whose end comes nearest
the point (:class:`volexplore.planner.PrimitiveTree`: known-free edges only, one node per
pose cell).  Each node's gain ``G(n)`` is the number of unknown voxels its view would see
(the volumetric gain: a ray cast through the map to every voxel in the field of view,
:meth:`MeasurementPredictor.visible_unknown`); along a branch the gains add up, discounted
by the path cost as NBVP does:

    Gain(n) = Gain(parent(n)) + G(n) exp(-lambda c(n)),

with ``c(n)`` the path length from the root to ``n`` (m) and ``lambda`` the
``degressive_coeff``.  The tree grows ``initial_iterations`` nodes, and on while no node
has gain, up to ``cutoff_iterations``.  The first edge of the branch to the best node is
executed (receding horizon) and the rest of that branch seeds the next tree.  The random
draws come from a generator seeded with the run's seed: runs are reproducible.

``Plan.best_value`` is ``Gain`` of the best node (unknown voxels, discounted).
"""

from __future__ import annotations

import time

import numpy as np

from .config import NBVPlannerConfig
from .planner import Plan, PrimitiveTree, branch


class NBVPlanner:
    """NBVP's receding-horizon random tree of views with the volumetric gain."""

    #: the agent's frontier-goal fallback does not apply: it runs as its authors describe
    uses_global_goals = False  #: it runs as its authors describe it, without the global layer

    def moved(self, along: np.ndarray) -> None:
        """The robot went through ``along`` (nothing to keep: the next tree is seeded from
        the executed branch)."""

    def __init__(self, config: NBVPlannerConfig, tree: PrimitiveTree, T_body_sensor: np.ndarray, seed: int) -> None:
        self.config = config
        self.tree = tree
        self.primitives = tree.primitives
        self.predictor = tree.predictor
        self.T_body_sensor = np.asarray(T_body_sensor, dtype=np.float64)
        self.stride = config.gain_stride if config.gain_stride is not None else (1 if tree.planar else 2)
        self.rng = np.random.default_rng(seed)
        self._rest: list[int] = []  # primitives of the last best branch after its executed first edge

    def plan(self, T_world_body: np.ndarray) -> Plan:
        """One replan from ``T_world_body`` (world from body)."""
        c = self.config
        t_start = time.perf_counter()
        self.predictor.refresh()
        root = np.asarray(T_world_body, dtype=np.float64)
        poses, parent, prim, cost = [root], [-1], [-1], [0.0]
        seen = set(self.tree.pose_keys(root[None]))
        # Seed: the rest of the last best branch, as far as it is still admissible.
        rest, self._rest = (self._rest if c.keep_branch else []), []
        for m in rest:
            end, ok = self.tree.admissible(poses[-1][None], root[:3, 3])
            if not ok[0, m] or not self._add(end[0, m], len(poses) - 1, m, poses, parent, prim, cost, seen):
                break
        # Grow the random tree in batches; the gains of each batch in one call.
        gain = np.zeros(1)
        t_gain = 0.0
        samples = 0
        target = c.initial_iterations
        while True:
            while len(poses) - 1 < target and samples < c.max_samples:
                samples += 1
                self._extend(self._sample(root), poses, parent, prim, cost, seen, root[:3, 3])
            t0 = time.perf_counter()
            new = np.stack(poses[len(gain):]) if len(poses) > len(gain) else np.zeros((0, 4, 4))
            gain = np.concatenate([gain, self.predictor.visible_unknown(new @ self.T_body_sensor, self.stride)])
            t_gain += time.perf_counter() - t0
            if gain[1:].max(initial=0.0) > 0 or target >= c.cutoff_iterations or samples >= c.max_samples:
                break
            target = min(c.cutoff_iterations, target + c.initial_iterations)
        # Branch values: Gain(n) = Gain(parent) + G(n) exp(-lambda c(n)); the best node's first edge.
        parent_a = np.asarray(parent, dtype=np.int64)
        value = np.zeros(len(poses))
        for n in range(1, len(poses)):  # parents precede their children
            value[n] = value[parent_a[n]] + gain[n] * np.exp(-c.degressive_coeff * cost[n])
        best = int(np.argmax(value[1:])) + 1 if len(poses) > 1 else 0
        path = branch(parent_a, best)
        prim_a = np.asarray(prim, dtype=np.int64)
        self._rest = [int(prim_a[n]) for n in path[1:]]
        node_poses = np.stack(poses)
        first = self.primitives[prim_a[path[0]]] if path else None
        return Plan(first, float(value[best]), node_poses[[0] + path], node_poses, parent_a, value, len(path), 0,
                    t_gain, time.perf_counter() - t_start, len(poses), prim_a)

    def _sample(self, root: np.ndarray) -> np.ndarray:
        """A point drawn uniformly in the exploration bounds (the slice plane when planar)."""
        q = self.rng.uniform(self.predictor.lo, self.predictor.hi)
        if self.tree.planar:
            q[2] = root[2, 3]
        return q

    def _extend(self, q, poses, parent, prim, cost, seen, body) -> None:
        """RRT extension: from the node nearest ``q`` (ties drawn at random), the admissible
        primitive whose end comes nearest ``q`` and lands in a new pose cell."""
        d = np.linalg.norm(np.stack([p[:3, 3] for p in poses]) - q, axis=1)
        nearest = np.flatnonzero(d <= d.min() + 1e-9)
        node = int(nearest[self.rng.integers(len(nearest))]) if len(nearest) > 1 else int(nearest[0])
        end, ok = self.tree.admissible(poses[node][None], body)
        reach = np.linalg.norm(end[0, :, :3, 3] - q, axis=1)
        for m in np.argsort(reach, kind="stable"):
            if ok[0, m] and self._add(end[0, m], node, int(m), poses, parent, prim, cost, seen):
                return

    def _add(self, pose, node, m, poses, parent, prim, cost, seen) -> bool:
        key = self.tree.pose_keys(pose[None])[0]
        if key in seen:
            return False
        seen.add(key)
        poses.append(pose)
        parent.append(node)
        prim.append(m)
        cost.append(cost[node] + self.tree.length[m])
        return True
