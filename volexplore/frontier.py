"""Frontier clusters with viewpoints: the global layer of exploration, and classic
frontier exploration, over one wavefront of known-free cells.

The paper's tree (Algorithm 1) is a receding horizon: it sees information only as far as
its horizon and the sensor's range reach.  When the best path it finds is worth at most
``info_min`` (after the horizon extension), every frontier within reach has been looked
at, and the robot would wander; in 3D it also happens that the tree keeps promising
information that never comes (the agent sees the map stop growing,
:meth:`volexplore.agent.Agent.stalled`).  The global layer then supplies the goal: the
frontier voxels (unseen voxels next to seen free space) are clustered, each cluster's
viewpoints are the known-free cells from which a look-around sees part of it
(:meth:`WavefrontGrid.sight`; with ``frontier.ray_cast_viewpoints``, those from which a ray
cast through the map sees enough of it, :meth:`FrontierPlanner._seeing`), and the robot
drives to the cluster nearest by path length over known free space (a breadth-first
wavefront), or to the first of the shortest tour through all of them (``frontier.order =
"tour"``, after FUEL: :func:`open_tour`; the 2D default, the nearest the 3D one,
:data:`volexplore.config.MODE_DEFAULTS`).  Once none of those is reachable, a cluster whose
viewpoints all lie where the robot cannot reach is looked at from afar: from the reachable
cells within the sensor's range that see it by a ray cast
(:meth:`FrontierPlanner._seeing_in_range`, as FUEL samples its viewpoints).  A cluster that
stays after the robot stood at its viewpoints, or that no drive reaches, is given up on after
``max_tries``.  When no cluster is left, exploration is over.

The same machinery, driving on its own, is the ``frontier`` baseline (Yamauchi 1997):
:class:`FrontierPlanner` is both.

Only the map is read.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy import ndimage
from scipy.spatial import cKDTree

from .config import Config, FrontierPlannerConfig, mode_default
from .kernels.voxels import FACE_STEPS
from .planner import Plan, PrimitiveTree, branch
from .predictor import MeasurementPredictor
from .robot import T_BODY_CAMERA, MotionPrimitive, full_turn, in_place_turn
from .se3 import pose_from_xyz_yaw

#: cos(2 degrees): two headings this close are one (:meth:`FrontierPlanner._cycles`).
_COS_2_DEG = math.cos(math.radians(2.0))



class WavefrontGrid:
    """Cells of ``cell`` metres over the predictor's exploration bounds (one layer, the
    slice, in the planar mode): which of them the robot may stand at (the collision rule,
    :meth:`MeasurementPredictor.known_free`, at the cell centres) and breadth-first
    wavefront distances through them; the tree node nearest a goal along the wavefront."""

    def __init__(self, predictor: MeasurementPredictor, cell: float, clearance: float, planar: bool) -> None:
        self.predictor = predictor
        self.cell = float(cell)
        self.clearance = float(clearance)
        self.planar = planar
        lo, hi = predictor.lo, predictor.hi
        self.shape = np.maximum(1, np.ceil((hi - lo) / cell).astype(np.int64))
        if planar:
            self.shape[2] = 1  # one layer of cells: the slice
        # free_centres' last answer: (the map, its version, where the robot stood, the cells)
        self._free: tuple | None = None

    def cells(self, points: np.ndarray) -> np.ndarray:
        """The (N, 3) cell indices of world points (N, 3), clipped to the grid."""
        idx = np.floor((np.asarray(points, dtype=np.float64).reshape(-1, 3) - self.predictor.lo) / self.cell)
        return np.clip(idx.astype(np.int64), 0, self.shape - 1)

    def centres(self, idx: np.ndarray) -> np.ndarray:
        """World centres (N, 3) of the cells ``idx`` (N, 3)."""
        return self.predictor.lo + (idx + 0.5) * self.cell

    def free_centres(self, T_world_body: np.ndarray) -> np.ndarray:
        """Cells whose centres the robot may stand at (the planner's collision rule), the
        robot standing at ``T_world_body`` (world from body).

        The answers of the last call are kept, and only the cells the map's changes since
        then can reach are asked again (:meth:`GaussianTSDF.changed_blocks`): a cell's answer
        depends on the voxels within the rule's reach of its centre (and their face
        neighbours, and the blocks of its fast path), and on where the robot stands (its own
        ball is exempt), so the cells near the changed blocks and near the robot's old and
        new positions are the ones that can differ.  The same cells as asking every one."""
        predictor = self.predictor
        if predictor.map_version is None:
            predictor.refresh()
        tsdf, version = predictor.tsdf, predictor.map_version  # the snapshot's answers
        body = np.asarray(T_world_body, dtype=np.float64)[:3, 3].copy()
        last = self._free
        if last is None or last[0] is not tsdf or (self.planar and last[2][2] != body[2]):
            ask = np.ones(self.shape, dtype=bool)
            free = np.zeros(self.shape, dtype=bool)
        else:
            free = last[3].copy()
            ask = self._reached(tsdf.changed_blocks(last[1]), tsdf, last[2], body)
        idx = np.argwhere(ask)
        if len(idx):
            centres = self.centres(idx)
            if self.planar:
                centres[:, 2] = body[2]
            free[tuple(idx.T)] = self.predictor.known_free(centres, self.clearance, body=body)
        self._free = (tsdf, version, body, free)
        return free.copy()

    def _reached(self, blocks: np.ndarray, tsdf, was: np.ndarray, body: np.ndarray) -> np.ndarray:
        """The cells whose answer the changed ``blocks`` (M, 3 keys) or the robot's move from
        ``was`` to ``body`` can change: those whose centre lies within the rule's reach and
        two voxels more (a face neighbour, the fast path's blocks, rounding) of them."""
        vs = tsdf.voxel_size
        reach = self.clearance + 0.5 * math.sqrt(3.0) * vs  # the rule's: the radius and half a voxel diagonal
        margin = (2.0 + math.ceil(reach / vs)) * vs
        ask = self.near_blocks(blocks, tsdf, margin)
        for p in (was, body):  # the robot's own ball (exempt), around where it stood and stands
            self._mark(ask, p[None] - self.clearance - margin, p[None] + self.clearance + margin)
        return ask

    def near_blocks(self, blocks: np.ndarray, tsdf, margin: float) -> np.ndarray:
        """The cells whose centre lies within ``margin`` (m, along each axis; 2D: in x and y) of
        a voxel centre of the ``blocks`` (M, 3 keys of ``tsdf``'s blocks)."""
        vs, res = tsdf.voxel_size, tsdf.block_resolution
        near = np.zeros(self.shape, dtype=bool)
        if len(blocks):
            self._mark(near, blocks * res * vs - margin, (blocks * res + res - 1) * vs + margin)
        return near

    def _mark(self, mask: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
        """Set ``mask`` over the cells of the boxes from ``a`` to ``b`` (M, 3 world corners),
        and a cell more each way (rounding)."""
        lo_cell = self.predictor.lo
        first = np.clip(np.floor((a - lo_cell) / self.cell - 0.5).astype(np.int64), 0, self.shape - 1)
        last = np.clip(np.ceil((b - lo_cell) / self.cell - 0.5).astype(np.int64), 0, self.shape - 1)
        if self.planar:
            first[:, 2], last[:, 2] = 0, 0
        mark_boxes(mask, first, last)

    def tree_cells(self, node_poses: np.ndarray, parent: np.ndarray | None = None) -> np.ndarray:
        """The cells of the tree's nodes (admissible poses); given the tree's ``parent``s,
        also the cells on the chord of every edge (admissible all along), which keeps the
        tree connected where cell centres are not known free."""
        mask = np.zeros(self.shape, dtype=bool)
        mask[tuple(self.cells(node_poses[:, :3, 3]).T)] = True
        if parent is not None and len(parent) > 1:
            self.mark_chords(mask, node_poses[parent[1:], :3, 3], node_poses[1:, :3, 3])
        return mask

    def mark_chords(self, mask: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
        """Set in ``mask`` the cells on the chords from points ``a`` (N, 3) to ``b`` (N, 3),
        face-connected (the wavefront steps across faces only)."""
        k = int(math.ceil(np.linalg.norm(b - a, axis=1).max() / (0.5 * self.cell))) + 1
        t = np.linspace(0.0, 1.0, k)[None, :, None]
        chord = self.cells((a[:, None] + t * (b - a)[:, None]).reshape(-1, 3)).reshape(len(a), k, 3)
        # Between two samples a cell apart diagonally, the cells that change one axis at a time.
        p, q = chord[:, :-1], chord[:, 1:]
        steps = [np.concatenate([q[..., :1], p[..., 1:]], axis=-1),
                 np.concatenate([q[..., :2], p[..., 2:]], axis=-1)]
        for cells in [chord] + steps:
            mask[tuple(cells.reshape(-1, 3).T)] = True

    def neighbours(self, cell: np.ndarray) -> np.ndarray:
        """The face neighbours (K, 3) of ``cell`` inside the grid (the wavefront's steps)."""
        around = cell + FACE_STEPS
        return around[np.all((around >= 0) & (around < self.shape), axis=1)]

    def near(self, mask: np.ndarray, reach: float) -> np.ndarray:
        """Cells within ``reach`` metres (per axis) of a cell of ``mask``."""
        k = int(math.ceil(reach / self.cell))
        size = (2 * k + 1, 2 * k + 1, 1 if self.planar else 2 * k + 1)
        return ndimage.maximum_filter(mask.astype(np.uint8), size=size, mode="constant") > 0

    def sight(self, reach: float, sensor) -> np.ndarray:
        """The cell offsets at which a level turn in place sees a cell (a footprint for
        :meth:`within`).  3D: horizontal distance from ``sensor.min_range`` to
        ``min_range + reach``, and inside the vertical half field of view (a camera's
        nearer depths are no readings, and a turn does not look up or down).  2D: within
        ``reach`` per axis (the slice has no elevation, and a row sensor's minimum range
        lies inside a cell)."""
        if self.planar:
            k = int(math.ceil(reach / self.cell))
            return np.ones((2 * k + 1, 2 * k + 1, 1), dtype=bool)
        near, far = sensor.min_range, sensor.min_range + reach
        slope = sensor.vertical_slope  # tan of the vertical half field of view
        k = int(math.ceil(far / self.cell))
        kz = int(math.ceil(far * slope / self.cell))
        o = np.mgrid[-k:k + 1, -k:k + 1, -kz:kz + 1] * self.cell
        h = np.hypot(o[0], o[1])
        return (h >= near) & (h <= far) & (np.abs(o[2]) <= h * slope)

    @staticmethod
    def within(mask: np.ndarray, footprint: np.ndarray, cells: np.ndarray | None = None) -> np.ndarray:
        """Cells with a cell of ``mask`` at an offset of ``footprint`` (a grey dilation):
        the footprint stamped at each of ``mask``'s cells, a cost that follows the cluster's
        cells (the 3D footprint has ~850 cells), not the box it spans.  ``cells``: the (N, 3)
        indices of ``mask``'s cells (all of them, repeats allowed: a cluster's come one per
        voxel, and each is stamped once), where the caller has them (spares a search of the
        whole grid)."""
        out = np.zeros(mask.shape, dtype=bool)
        idx = np.argwhere(mask) if cells is None else cells
        if not len(idx):
            return out
        if cells is not None:  # each cell once (a cluster's cells come one per voxel)
            lo = idx.min(axis=0)
            hi = idx.max(axis=0) + 1
            idx = np.argwhere(mask[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]) + lo
        # ndimage.maximum_filter's answer (mode "constant"): cell i is set where mask has a
        # cell at i + o for an offset o of the footprint, so each cell c stamps c - o.
        offsets = np.argwhere(footprint) - np.array(footprint.shape) // 2
        stamp(out, np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(-offsets, dtype=np.int64))
        return out

    @staticmethod
    def box(cells: np.ndarray, footprint: np.ndarray, shape) -> tuple[slice, ...]:
        """The box of grid ``shape`` that holds ``cells`` (N, 3; N > 0) grown by ``footprint``:
        where :meth:`within` can mark cells."""
        half = np.array(footprint.shape) // 2
        lo = np.maximum(cells.min(axis=0) - half, 0)
        hi = np.minimum(cells.max(axis=0) + half + 1, shape)
        return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))

    def nearest_node(self, node_poses: np.ndarray, dist: np.ndarray, leave_root: bool = False) -> int:
        """The tree node nearest the goals along the wavefront ``dist`` (cell steps from the
        goal cells); among equally near ones, the one heading most nearly down the
        wavefront from where the robot stands (turn before going).  0 (the root) where no
        node gets closer (with ``leave_root``: where the tree has no other node that can
        reach a goal; the best of the others otherwise), or the root cannot reach a goal."""
        node_cells = self.cells(node_poses[:, :3, 3])
        d_nodes = dist[tuple(node_cells.T)]
        if not np.isfinite(d_nodes[0]):
            return 0  # no goal reachable through known free space
        root = node_cells[0]
        around = self.neighbours(root)
        downhill = around[np.argmin(dist[tuple(around.T)])] - root
        heading = node_poses[:, :3, 0]  # body x axes
        score = d_nodes - 0.45 * (heading @ downhill.astype(np.float64))  # swings < 1 cell: ties only
        if leave_root:
            score[0] = np.inf
        best = int(np.argmin(score))
        return best if np.isfinite(score[best]) else 0


def cluster_frontiers(centres: np.ndarray, voxel_size: float) -> np.ndarray:
    """Connected components of frontier voxels (centres (N, 3)): voxels that touch by a
    face, an edge or a corner (8-connected in the slice, 26 in 3D) share a cluster.
    Returns the cluster of each voxel (N,), 0..K-1, the largest first."""
    if len(centres) == 0:
        return np.zeros(0, dtype=np.int64)
    idx = np.round(np.asarray(centres, dtype=np.float64) / voxel_size).astype(np.int64)
    idx -= idx.min(axis=0)
    extent = idx.max(axis=0) + 1
    # The components by union-find over the voxels sorted in raster order (their box's C
    # order), numbered by their first voxel in that order, as ``ndimage.label`` of the box
    # numbers them; without the box (the whole building's is 67 million voxels).
    lin = np.ravel_multi_index(tuple(idx.T), tuple(int(e) for e in extent))
    order = np.argsort(lin, kind="stable")
    of_voxel = np.empty(len(lin), dtype=np.int64)
    of_voxel[order] = connected_voxels(lin[order], extent)
    sizes = np.bincount(of_voxel)
    rank = np.empty(len(sizes), dtype=np.int64)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
    return rank[of_voxel]


@njit(cache=True)
def connected_voxels(lin, extent):
    """26-connected components of voxels given by their raster indices ``lin`` (sorted,
    repeats allowed) into the box ``extent``: each voxel's component, numbered 0.. by its
    first voxel in raster order.  Each voxel joins the 13 neighbours after it in raster
    order; the first entry at or after a neighbour's index is found by a cursor per
    neighbour offset, which only moves forward (the indices grow with the voxel's), as a
    binary search of ``lin`` would find it."""
    n = lin.shape[0]
    root = np.arange(n)
    ny, nz = extent[1], extent[2]
    delta = np.empty(13, dtype=np.int64)  # the 13 neighbours after a voxel in raster order
    step = np.empty((13, 3), dtype=np.int64)
    m = 0
    for dx in range(0, 2):
        for dy in range(-1, 2):
            for dz in range(-1, 2):
                if dx == 0 and (dy < 0 or (dy == 0 and dz <= 0)):
                    continue
                delta[m] = (dx * ny + dy) * nz + dz
                step[m, 0], step[m, 1], step[m, 2] = dx, dy, dz
                m += 1
    cursor = np.zeros(13, dtype=np.int64)
    for i in range(n):
        x, rest = divmod(lin[i], ny * nz)
        y, z = divmod(rest, nz)
        for k in range(13):
            want = lin[i] + delta[k]
            j = cursor[k]
            while j < n and lin[j] < want:
                j += 1
            cursor[k] = j
            a, b, c = x + step[k, 0], y + step[k, 1], z + step[k, 2]
            if a >= extent[0] or b < 0 or b >= ny or c < 0 or c >= nz:
                continue
            if j < n and lin[j] == want:
                _union(root, i, j)
        if i + 1 < n and lin[i + 1] == lin[i]:
            _union(root, i, i + 1)  # the same voxel twice
    label = np.full(n, -1, dtype=np.int64)
    out = np.empty(n, dtype=np.int64)
    count = 0
    for i in range(n):
        r = _find(root, i)
        if label[r] < 0:
            label[r] = count
            count += 1
        out[i] = label[r]
    return out


@njit(cache=True, inline="always")
def _find(root, i):
    while root[i] != i:
        root[i] = root[root[i]]
        i = root[i]
    return i


@njit(cache=True, inline="always")
def _union(root, i, j):
    a, b = _find(root, i), _find(root, j)
    if a != b:
        root[max(a, b)] = min(a, b)


@dataclass
class GoalView:
    """The global layer's last replan, world frame, for the recording."""

    frontiers: np.ndarray  #: (N, 3) frontier voxel centres
    labels: np.ndarray  #: (N,) the cluster of each (0 the largest)
    target: np.ndarray  #: (M, 3) centres of the wavefront cells of the cluster headed for
    viewpoints: np.ndarray  #: (K, 3) centres of its viewpoint cells (a look-around there sees it)
    #: (T, 3) the tour's stops (``order = "tour"``): the robot, then each cluster's nearest
    #: viewpoint cell in the order of the tour; empty when the nearest cluster is the goal
    tour: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @staticmethod
    def empty() -> "GoalView":
        return GoalView(np.zeros((0, 3)), np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)))


@dataclass
class Replan:
    """What one replan of :class:`FrontierPlanner` knows: the robot, its primitive tree and
    the wavefront over known free space from the robot's cell."""

    root: np.ndarray  #: world from body, the robot now
    node_poses: np.ndarray  #: the tree's poses (world from body), the root first
    parent: np.ndarray
    prim: np.ndarray  #: the primitive into each node
    free: np.ndarray  #: known-free cells of the wavefront
    tree: np.ndarray  #: the tree's cells (admissible now)
    from_robot: np.ndarray  #: wavefront distance from the robot's cell, cells
    cell: np.ndarray  #: the robot's cell
    around: np.ndarray  #: the cells within ``reach`` of the robot (a look-around there covers here)
    seen: np.ndarray  #: the cells a look-around from here sees: what a visit from here tries
    t_start: float
    #: (N, 3) the frontier voxels' centres and (N, 3) their wavefront cells, this replan's
    frontiers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    frontier_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))

    def entry(self, goal: np.ndarray, d: float) -> np.ndarray:
        """The first cell (3,) of ``goal`` the drive reaches: one ``d`` cells from the robot,
        the nearest of them."""
        return np.argwhere(goal & (self.from_robot == d))[0]


class FrontierPlanner:
    """Classic frontier exploration (B. Yamauchi, "A frontier-based approach for autonomous
    exploration", CIRA 1997), on the same sensor, map, motion primitives and collision rule
    as the information planners.

    Every replan: the frontier voxels (unseen voxels face-adjacent to seen free ones,
    :meth:`GaussianTSDF.frontiers`) are clustered into connected components; a cluster of
    at least ``min_cluster`` voxels is a candidate, its goal the known-free cells from which
    the look-around on arrival sees some of its voxels (:meth:`WavefrontGrid.sight`: within
    ``reach`` in 2D; in 3D from the camera's minimum range to ``reach`` beyond it, inside the
    vertical half field of view).  The goal is the candidate nearest by path length over known
    free space (the wavefront from the robot's cell); with ``order = "tour"`` (the global
    layer's ``frontier.order``), the first of the shortest open tour through all candidates
    (:meth:`_tour`).  Known free for the wavefront: the
    cells whose centres pass the collision rule, the cells of the robot's own path (it was
    admissible; at the cell size a passage little wider than the robot has no free centre),
    and the cells of the tree.  The robot drives there by the primitives: the first
    primitive towards the node of a ``horizon``-deep primitive tree nearest the goal along
    the wavefront, the least far one where none gets
    closer (the heading orders only equally near nodes); where only turns in place are
    admissible within the horizon, or the wavefront from the robot hardly leaves the tree's
    own cells (a narrow spot that only motions link to the rest), the tree grows a full
    turn deeper; where no node of the tree gets closer, a finer tree (half the overlap
    pruning's cells, a full turn deeper, at most ``escape_nodes`` nodes), else up to four
    full turns in place before one motion, look for a way on, and the robot follows the way
    found to its end (:meth:`_escape`).  A drive that stalls closes the wavefront's way on from the robot's
    cell (cells no tree node reaches), so that the next goal is routed round.  On arrival
    (the robot's cell is a goal cell) it turns a full circle in place (Yamauchi's sensor
    sweep), unless it has already turned within ``reach`` of here (it saw what it could);
    with ``turn_to_cluster`` (the global layer's ``frontier.turn_to_cluster``), only as far
    left or right as brings the visited part of the cluster into view (:meth:`_arrival_turns`).
    A visit is one try at the part of the cluster the look-around sees from there (a long
    cluster, a shadow edge whose near end the robot stands at, keeps its far part); a drive
    that gets no closer for ``progress_steps`` replans (or that keeps the robot within two
    cells of where it stood ``progress_steps`` replans ago, or brings it back to a pose of
    two of its last ``cycle_replans`` replans, whichever goals it heads for), and a robot
    that cannot move, are a try at the whole cluster.  Tries are counted per wavefront cell of a cluster's
    voxels; voxels whose cells have had ``max_tries`` tries are given up on, and a cluster
    with fewer than ``min_cluster`` voxels left is no candidate, unless no larger one is
    reachable and the look-around at one of its viewpoints (its footprint's reachable cells
    nearest its voxels, :meth:`_nearest_viewpoints`) would reveal ``min_reveal`` (the
    global layer's ``frontier.min_reveal``; 0, never, for the baseline) of
    unseen space (m^2 in 2D, m^3 in 3D, :meth:`_reveals`: a door seen only at a grazing
    angle leaves a few frontier voxels in front of a whole room); its goal then those of the
    viewpoints that would (:meth:`_revealing`).  With ``ray_cast_viewpoints``
    (the global layer's ``frontier.ray_cast_viewpoints``) a goal cell must also see
    ``min_cluster`` of the cluster's voxels by a ray cast through the map (FUEL's viewpoint
    test, :meth:`_seeing`; where only cells the robot cannot reach see it, its reachable
    footprint cells), and a cluster that no known-free cell sees is given up on at once.
    Last, where no way is closed (they are reopened first) and nothing else is reachable, a
    cluster of ``min_cluster`` voxels with no reachable cell in its footprint is a goal from
    the reachable cells within the sensor's range that see ``min_cluster`` of its voxels by
    that ray cast (:meth:`_seeing_in_range`); a visit there is a try at the whole cluster,
    counted apart (:attr:`far_tries`: given up on from afar, it is still a goal once its
    footprint is reachable), and a cluster that no reachable cell sees waits (the map may
    open a way to it).
    After tries, the candidates
    are ranked again in the same replan (the far part of a cluster tried around the robot
    is still one).  With no candidate left, or none reachable, the plan has no first step
    and says why.

    ``Plan.best_value`` is the chosen cluster's size (frontier voxels).
    """

    #: it is the global layer itself, driving on its own (as its author describes it)
    uses_global_goals = False

    def __init__(self, config: FrontierPlannerConfig, tree: PrimitiveTree, max_nodes: int,
                 order: str = "nearest", ray_cast_viewpoints: bool = False, range_viewpoints: bool = False,
                 min_reveal: float = 0.0, commit_margin: float = 0.0, turn_to_cluster: bool = False) -> None:
        self.config = config
        #: "nearest": the nearest cluster first (Yamauchi); "tour": the first of the shortest
        #: open tour through all clusters (:meth:`_tour`, after FUEL)
        self.order = order
        #: a viewpoint is a cell from which a ray cast through the map sees enough of its
        #: cluster (:meth:`_seeing`); a cluster that none sees is given up on at once
        self.ray_cast_viewpoints = ray_cast_viewpoints
        #: the last tier: clusters whose footprint holds no reachable cell, from the reachable
        #: cells within the sensor's range that see them (:meth:`_seeing_in_range`)
        self.range_viewpoints = range_viewpoints
        #: once no cluster of ``min_cluster`` voxels is reachable, a smaller one is a goal where
        #: its look-around would reveal this much unseen space (:meth:`_reveals`); 0: never
        self.min_reveal = float(min_reveal)
        #: m: with ``order = "nearest"``, the cluster the last drive headed for stays the goal
        #: while no other is nearer along the wavefront by more than this (:meth:`_committed`)
        self.commit_margin = float(commit_margin)
        #: the look-around on arrival turns only as far as brings the visited part of the
        #: cluster into the sensor's horizontal field of view (FUEL's viewpoint yaw), not a
        #: full turn (:meth:`_arrival_turns`)
        self.turn_to_cluster = bool(turn_to_cluster)
        #: frontier voxels a cluster needs to be a goal
        self.min_cluster = int(mode_default(config.min_cluster, "frontier_planner.min_cluster", tree.planar))
        self.tree = tree
        self.primitives = tree.primitives
        self.predictor = tree.predictor
        self.max_nodes = int(max_nodes)
        self.grid = WavefrontGrid(tree.predictor, mode_default(config.cell, "frontier_planner.cell", tree.planar),
                                  tree.clearance, tree.planar)
        self._sight = self.grid.sight(config.reach, tree.predictor.sensor)  # offsets a look-around sees
        self.tries = np.zeros(self.grid.shape, dtype=np.int64)  #: tries at the clusters with voxels in each cell
        #: tries from viewpoints within the sensor's range (:meth:`_seeing_in_range`), kept apart:
        #: a cluster given up on from afar is still a goal once its footprint is reachable
        self.far_tries = np.zeros(self.grid.shape, dtype=np.int64)
        self._turns: list[MotionPrimitive] = []  # the look-around on arrival still to execute
        # the headings the look-around under way covers, (yaw at its start, +1 left or -1
        # right, the yaw it turns); None for a full turn (:meth:`_arrival_turns`)
        self._turn_span: tuple[float, float, float] | None = None
        self._escaping: list[MotionPrimitive] = []  # the rest of the way on that _escape found
        # the finer tree that looks for a way out where the drive's tree gets no closer
        self._finer = PrimitiveTree(dataclasses.replace(
            tree.config, prune_distance=tree.config.prune_distance / 2.0,
            prune_angle_deg=tree.config.prune_angle_deg / 2.0), tree.primitives, tree.predictor, tree.clearance,
            tree.planar)
        #: (motions, how) of each way on found where the drive's tree had none (:meth:`_escape`)
        self.ways_out: list[tuple[int, str]] = []
        self._target = np.zeros(self.grid.shape, dtype=bool)  # cells of the cluster being visited
        self._driving: np.ndarray | None = None  # cells of the cluster the last drive headed for
        self._closest = math.inf  # the nearest the drive to the target has come (cells)
        self._no_progress = 0
        self._target_size = 0.0  # its frontier voxels when the robot arrived
        # what the look-around under way tries, the reason kept where that gives it up, and
        # whether it looks from afar (the try counts in far_tries)
        self._visit: tuple[np.ndarray, str, bool] = (self._target, "", False)
        self._looked = np.zeros(self.grid.shape, dtype=bool)  # the cells of past look-arounds
        # where the last look-around was, whether from afar and the headings it covered, until
        # its check (:meth:`_give_up_unrevealed`)
        self._looked_from: tuple[np.ndarray, bool, tuple | None] | None = None
        self._revealed: tuple | None = None  # the look-around gains kept (:meth:`_reveals`)
        # the viewpoint test's counts kept per set of targets (:meth:`_sees`), and the sets
        # asked for since the last replan began
        self._sight_counts: dict = {}
        self._sight_asked: set = set()
        self.driven = np.zeros(self.grid.shape, dtype=bool)  #: the cells of the robot's own path
        self._closed = np.zeros(self.grid.shape, dtype=bool)  # cells a stalled drive could not enter
        self.reopened = 0  #: times the closed cells were reopened (nothing was reachable without them)
        self._last_position: np.ndarray | None = None
        #: (cells, reason) of each give-up: frontier cells whose clusters had ``max_tries`` tries
        self.given_up: list[tuple[int, str]] = []
        #: the last replan's goal: the target cluster's frontier cells and its viewpoints
        #: (the cells a look-around sees it from), for the recording
        self.goal = GoalView.empty()
        #: the last replan's wavefront distance to its target's viewpoints (cells), where that
        #: replan's step is a drive towards them; None otherwise (a turn, a way out, no step)
        self.drive_distance: np.ndarray | None = None
        # where the robot stood at its last drive replans (world from body): a drive that
        # keeps it within two cells of where it was ``progress_steps`` replans ago is hemmed
        # in (it cannot get out), one that brings it back to two of the poses of its last
        # ``cycle_replans`` cycles (between goals)
        self._recent: deque[np.ndarray] = deque(maxlen=max(config.progress_steps, config.cycle_replans) + 1)

    def plan(self, T_world_body: np.ndarray) -> Plan:
        """The next step from ``T_world_body`` (world from body) towards the nearest
        reachable frontier cluster, a look-around turn, or none (no cluster left)."""
        t_start = time.perf_counter()
        root = np.asarray(T_world_body, dtype=np.float64)
        self.predictor.refresh()
        self.drive_distance = None
        if self._last_position is None:
            self._last_position = root[:3, 3].copy()
            self.driven[tuple(self.grid.cells(root[:3, 3])[0])] = True
        # Look around on arrival: turns in place, then the visit counts as a try.
        if self._turns:
            return self._in_place(root, self._next_turn(root), self._target_size, t_start)
        # Follow the way out that the finer tree found, while its next motion stays admissible.
        if self._escaping:
            step = self._escaping.pop(0)
            if self.tree.admits(root, step):
                return self._in_place(root, step, self._target_size, t_start)
            self._escaping = []
        # Clusters: connected frontier voxels, large enough, not given up on.
        self._sight_counts = {k: v for k, v in self._sight_counts.items() if k in self._sight_asked}
        self._sight_asked = set()
        tsdf = self.predictor.tsdf
        frontiers = tsdf.frontiers(self.predictor.lo, self.predictor.hi)
        labels = cluster_frontiers(frontiers, tsdf.voxel_size)
        cells = self.grid.cells(frontiers)
        if self._looked_from is not None and self.ray_cast_viewpoints:
            self._give_up_unrevealed(*self._looked_from, frontiers, cells)
        self._looked_from = None
        self.goal = GoalView(frontiers, labels, np.zeros((0, 3)), np.zeros((0, 3)))
        if not self._candidates(frontiers, cells, labels) \
                and not (self.min_reveal > 0 and self._candidates(frontiers, cells, labels, True)):
            return self._stop(root, "no frontier cluster left", t_start)
        cell = self.grid.cells(root[:3, 3])[0]
        self._recent.append(root.copy())
        step = self._drive(root, cell, frontiers, cells, labels, t_start)
        if step is None and self._closed.any() and self._candidates(frontiers, cells, labels):
            # Nothing reachable through the ways that stalled drives closed: they were closed
            # from elsewhere (a narrow door the robot failed to pass may be the only way out
            # of where it is now).  Reopen them; the clusters' tries still count each stall.
            self._closed[:] = False
            self.reopened += 1
            step = self._drive(root, cell, frontiers, cells, labels, t_start)
        if step is not None:
            return step
        if not self._candidates(frontiers, cells, labels):  # tries used them up (or small ones reveal too little)
            return self._stop(root, "no frontier cluster left", t_start)
        return self._stop(root, "no reachable frontier cluster left", t_start)

    def _drive(self, root: np.ndarray, cell: np.ndarray, frontiers: np.ndarray, cells: np.ndarray,
               labels: np.ndarray, t_start: float) -> Plan | None:
        """The step towards the nearest reachable cluster (or the tour's first), or a
        look-around on arrival; None where no cluster is reachable or tries used them up."""
        c = self.config
        # The wavefront over known free space from the robot, and the tree it drives by.
        node_poses, parent, prim, free, tree, from_robot = self._reach(root, cell, c.horizon)
        deeper = c.horizon + len(full_turn(self.primitives))
        if np.all(np.linalg.norm(node_poses[:, :3, 3] - root[:3, 3], axis=1) < 1e-9) \
                or np.count_nonzero(np.isfinite(from_robot) & ~tree) < np.count_nonzero(tree):
            # Only turns in place are admissible within the horizon (the robot drove into a
            # spot it cannot reverse out of), or the wavefront from the robot hardly leaves
            # the tree's own cells (at the wavefront's cell size a narrow spot is linked to
            # the rest only by motions, and from this heading the tree has none that link
            # it): grow deep enough to face any way and go.
            node_poses, parent, prim, free, tree, from_robot = self._reach(root, cell, deeper)
        # The nearest reachable cluster by path length; after a try at one that fails here
        # (looked at from nearby already, or unreached), the next; after tries, the clusters
        # again (a cluster tried around the robot may have a far part left).
        here = Replan(root, node_poses, parent, prim, free, tree, from_robot, cell, self._around(cell),
                      self._seen_from(cell), t_start, frontiers, cells)
        # Once no large cluster is reachable, the small ones whose look-around reveals enough;
        # then the large ones with no reachable cell in their footprint, from the reachable
        # cells within the sensor's range that see them (:meth:`_seeing_in_range`), once no
        # way is closed (reopened first: a visit from afar tries the whole cluster).
        tiers = ("footprint", "small") if self.min_reveal > 0 else ("footprint",)
        for tier in tiers if self._closed.any() or not self.range_viewpoints else tiers + ("range",):
            while candidates := self._candidates(frontiers, cells, labels, small=tier == "small", far=tier == "range"):
                step, tried = self._visit_nearest(candidates, here, tier)
                if step is not None:
                    return step
                if not tried:
                    break
        return None

    def _reach(self, root: np.ndarray, cell: np.ndarray, depth: int) -> tuple:
        """The primitive tree of ``depth`` levels from ``root``, the known-free cells and
        the wavefront from the robot's ``cell`` through them: (node_poses, parent, prim,
        free, tree cells, distance from the robot)."""
        node_poses, parent, prim = self.tree.grow(root, depth, self.max_nodes)
        # Known free: cell centres by the collision rule and where the robot drove (its own
        # path was admissible; it keeps narrow passages connected at the cell size), less
        # the cells a drive could not enter; and the tree's cells (admissible now).
        tree = self.grid.tree_cells(node_poses, parent)
        free = ((self.grid.free_centres(root) | self.driven) & ~self._closed) | tree
        start = np.zeros(self.grid.shape, dtype=bool)
        start[tuple(cell)] = True
        return node_poses, parent, prim, free, tree, wavefront(free, start)

    def _visit_nearest(self, candidates: list[tuple[np.ndarray, np.ndarray]], here: Replan,
                       tier: str = "footprint") -> tuple[Plan | None, bool]:
        """The step towards (or the look-around at) the nearest candidate cluster that is
        still to visit from ``here``, or None; and whether tries were counted on the way (at
        clusters visited or unreached from here: the caller ranks the clusters again).

        ``tier``: ``"footprint"``, clusters of ``min_cluster`` voxels, their goal the cells
        of their sight footprint (:meth:`WavefrontGrid.sight`); ``"small"``, clusters of
        fewer voxels, their goal those of the reachable cells of that footprint nearest their
        voxels (:meth:`_nearest_viewpoints`) where the look-around would reveal ``min_reveal``
        (:meth:`_revealing`, evaluated nearest first as the visits need them); ``"range"``,
        clusters of ``min_cluster`` voxels whose footprint has no cell the robot can reach,
        their goal the reachable cells within the sensor's range that see them
        (:meth:`_seeing_in_range`): a visit there is a try at the whole cluster (the
        footprint of the cell the robot looks around at need not cover it), counted apart
        (:attr:`far_tries`), so that a cluster given up on from afar is still a goal once
        its footprint is reachable."""
        c = self.config
        tries = self.visits
        far = tier == "range"
        ranked = []
        for mine, voxels in candidates:
            mask = np.zeros(self.grid.shape, dtype=bool)
            mask[tuple(mine.T)] = True
            goal = self.grid.within(mask, self._sight, mine) & here.free
            box = self.grid.box(mine, self._sight, goal.shape)  # where the footprint's goal cells lie
            if tier == "range":
                if np.isfinite(here.from_robot[box][goal[box]]).any():
                    continue  # the footprint tier's: it has reachable cells there
                goal = self._seeing_in_range(voxels, here)
                if goal is None:
                    continue  # no reachable cell sees it now: left for later (the map grows)
                box = (slice(None),) * 3
            elif tier == "small" and goal[box].any():
                goal = self._nearest_viewpoints(goal, voxels, here, box)  # where its reveal is weighed
            elif self.ray_cast_viewpoints and tier == "footprint" and goal[box].any():  # (small: their own ray cast)
                goal = self._seeing(goal, voxels, here, box)
                if goal is None:  # no known-free cell sees it: given up on at once
                    self._tried(mask, "no viewpoint sees it (ray cast through the map)", give_up=True)
                    continue
            inside = goal[box]
            d = here.from_robot[box][inside].min() if inside.any() else math.inf
            if math.isfinite(d):
                ranked.append((d, len(mine), mask, goal))
        ranked.sort(key=lambda r: (r[0], -r[1]))
        if self.order == "nearest" and self.commit_margin > 0:
            ranked = self._committed(ranked)
        self._driving = None  # (set again where this replan drives)
        if tier == "small":
            ranked = self._revealing(ranked, here)
        elif tier == "footprint" and self.order == "tour":
            ranked = self._tour(ranked, here)
        for d, size, mask, goal in ranked:
            if goal[tuple(here.cell)]:
                # Arrived: look around (Yamauchi's sensor sweep), or count the visit at once
                # where the robot has already looked around nearby (it saw what it could).
                # The visit tries the part of the cluster a look-around here sees; from a
                # viewpoint within the sensor's range, the whole cluster.
                self._target, self._closest, self._no_progress = mask, math.inf, 0
                part, where = (mask, "a viewpoint within the sensor's range") if tier == "range" \
                    else (mask & here.seen, "a viewpoint")
                if not c.look_around or (self._looked & here.around).any():
                    self._tried(part, f"at {where} where the robot has looked around", far=far)
                    continue
                self._visit = (part, f"looked around at {where}, it stays", far)
                self._target_size = float(size)
                self._show(mask, goal)
                self._turns = self._arrival_turns(here, part)
                self._recent.clear()  # the turn ends where it began: no cycle
                return self._in_place(here.root, self._next_turn(here.root), float(size), here.t_start), True
            # Drive: the first primitive towards the tree node nearest the goal.
            if not (mask & self._target).any():
                self._target, self._closest, self._no_progress = mask, math.inf, 0
            if d < self._closest:
                self._closest, self._no_progress = d, 0
            else:
                self._no_progress += 1
            # (Where no node gets closer, the least bad one: the wavefront's cells are coarser
            # than the primitives, so a way round can take a step back first.)
            dist = wavefront(here.free, goal)
            best = self.grid.nearest_node(here.node_poses, dist, leave_root=True)
            stalled = self._no_progress >= c.progress_steps or self._hemmed_in() or self._cycles()
            if stalled:
                # The drive stalled (no closer, or not two cells from where it stood
                # ``progress_steps`` replans ago, or twice back at a pose of its last
                # ``cycle_replans``, whichever goals it headed for: a cycle between two
                # goals, each step towards one bringing the other nearer, ends here too):
                # the wavefront's way on from here is not one the robot can
                # take (a passage that narrowed in the map since it drove it, or one that
                # needs a heading it cannot turn to there).  Close those cells.
                self._close_way_on(here.cell, dist, here.tree)
            if not stalled and best > 0 and c.escape_nodes and not self._closer(here.node_poses, best, dist):
                # No node gets closer: the tree's overlap-pruning cells may cut the way on
                # (a passage that needs a heading between those the tree keeps).  A finer
                # tree, else turns in place, look for one; the robot follows it to its end.
                way, how = self._escape(here.root, dist)
                if way:
                    self._show(mask, goal)
                    self._driving = mask
                    self._target_size, self._escaping = float(size), way[1:]
                    self.ways_out.append((len(way), how))
                    return self._in_place(here.root, way[0], float(size), here.t_start), True
            if best == 0 or stalled:
                # unreached: the robot cannot move, or the drive stalled
                self._tried(mask, "the drive to it stalled" if stalled else "no motion gets closer to it", far=far)
                self._closest, self._no_progress = math.inf, 0
                self._recent.clear()
                continue
            path = branch(here.parent, best)
            step = self.primitives[here.prim[path[0]]]
            self._show(mask, goal)
            self._driving = mask
            self.drive_distance = dist
            return self._plan(here.node_poses, here.parent, here.prim, best, step, float(size), here.t_start), True
        return None, self.visits > tries

    def progress(self, node_poses: np.ndarray) -> np.ndarray | None:
        """How much nearer (m, along the wavefront) each of ``node_poses`` (N, 4, 4, world from
        body; the root first) stands to the last drive's target than the root does, -inf
        where the wavefront does not reach it; None where the last replan was no drive."""
        if self.drive_distance is None:
            return None
        d = self.drive_distance[tuple(self.grid.cells(node_poses[:, :3, 3]).T)] * self.grid.cell
        return np.where(np.isfinite(d), d[0] - d, -np.inf)

    def _closer(self, node_poses: np.ndarray, node: int, dist: np.ndarray) -> bool:
        """Whether ``node`` is nearer the goal along ``dist`` than the root."""
        cells = self.grid.cells(node_poses[[0, node], :3, 3])
        return bool(dist[tuple(cells[1])] < dist[tuple(cells[0])])

    def _escape(self, root: np.ndarray, dist: np.ndarray) -> tuple[list[MotionPrimitive], str]:
        """A way on from ``root`` towards the goal along ``dist``, where the drive's tree
        has none, and how it was found: the primitives to the node nearest the goal of a
        finer tree (half the overlap-pruning cells, ``horizon`` plus a full turn deep, at
        most ``escape_nodes`` nodes), else turns in place and one motion
        (:meth:`_turn_out`); empty where neither gets closer than the root.

        The tree's cells cut such ways: a full turn of the primitives is not 360 degrees
        (8 x 0.8 rad is 367), so the headings that k turns reach from a pose are 6.7 degrees
        apart after every eighth turn, and the pruning's 30-degree cells keep only the first
        of them.  Intel seed 9 turned left and right for 400 steps in a corner whose way out
        needed a heading 13 degrees off those the tree kept; at half the cells an 11-deep
        tree of 416 nodes gets out (backing and turning).  Intel seed 2 stood 1400 steps
        where only one heading, 11 left turns away, let it move."""
        depth = self.config.horizon + len(full_turn(self.primitives))
        node_poses, parent, prim = self._finer.grow(root, depth, self.config.escape_nodes)
        best = self.grid.nearest_node(node_poses, dist, leave_root=True)
        if best > 0 and self._closer(node_poses, best, dist):
            return [self.primitives[prim[k]] for k in branch(parent, best)], "the finer tree"
        return self._turn_out(root, dist), "turns in place"

    def _turn_out(self, root: np.ndarray, dist: np.ndarray) -> list[MotionPrimitive]:
        """The fewest turns in place (one way, at most four full turns) after which one
        motion that moves the robot is admissible and ends nearer the goal along ``dist``
        than ``root``, and that motion; empty where there is none."""
        turns = [p for p in self.primitives if p.length == 0.0 and p.omega[2] != 0.0]
        moves = np.array([p.length > 0.0 for p in self.primitives])
        most = 4 * len(full_turn(self.primitives))
        if not turns or not most:
            return []
        here = dist[tuple(self.grid.cells(root[:3, 3])[0])]
        # Stage: the headings k = 1..most turns reach, each way (world from body).
        headed = []
        for turn in turns:
            pose = root
            for _ in range(most):
                pose = turn.poses(pose, 1)[-1]
                headed.append(pose)
        headed = np.stack(headed)
        # Stage: from each, the admissible motions that end nearer the goal.
        end, ok = self.tree.admissible(headed, root[:3, 3])
        nearer = dist[tuple(self.grid.cells(end[..., :3, 3].reshape(-1, 3)).T)].reshape(ok.shape) < here
        good = ok & moves[None, :] & nearer
        if not good.any():
            return []
        k = np.arange(len(headed)) % most + 1  # turns before the motion
        rows = np.flatnonzero(good.any(axis=1))
        row = rows[np.argmin(k[rows])]  # the first of the fewest
        turn = turns[row // most]
        return [turn] * int(k[row]) + [self.primitives[int(np.flatnonzero(good[row])[0])]]

    def _tour(self, ranked: list, here: Replan) -> list:
        """``ranked`` (distance, size, cluster mask, viewpoint mask) in the order of the
        shortest open tour from the robot through the viewpoints of every cluster (FUEL's
        global tour, B. Zhou et al., RA-L 2021, there solved as an ATSP with LKH).  A leg's cost
        is its time: the wavefront path over known free space between the two viewpoint sets
        at the fastest primitive's speed, and on the first leg also the turn from the robot's
        heading towards the nearest viewpoint at the fastest yaw rate (:func:`open_tour`)."""
        n = len(ranked)
        if n < 2:
            self.goal.tour = np.zeros((0, 3))
            return ranked
        speed = max(float(np.linalg.norm(p.v)) for p in self.primitives)
        yaw_rate = max(abs(p.omega[2]) for p in self.primitives)
        seconds = self.grid.cell / speed  # per wavefront cell
        # Stage: leg costs; node 0 is the robot, node k + 1 the cluster ranked[k].
        cost = np.zeros((n + 1, n + 1))
        flat = [np.flatnonzero(goal) for *_, goal in ranked]
        for i in range(n):
            dist = wavefront(here.free, ranked[i][3]).ravel()
            for j in range(n):
                if j != i:
                    cost[i + 1, j + 1] = dist[flat[j]].min() * seconds
        heading = math.atan2(here.root[1, 0], here.root[0, 0])  # the body's x axis, world frame
        stops = np.zeros((n + 1, 3))
        stops[0] = here.root[:3, 3]
        for j, (d, _, _, goal) in enumerate(ranked):
            stops[j + 1] = self.grid.centres(here.entry(goal, d)[None])[0]
            off = stops[j + 1, :2] - here.root[:2, 3]
            turn = abs(math.remainder(math.atan2(off[1], off[0]) - heading, 2.0 * math.pi)) if d > 0 else 0.0
            cost[0, j + 1] = d * seconds + turn / yaw_rate
        # Stage: the tour (nearest neighbour, then 2-opt).
        order = open_tour(cost)
        self.goal.tour = stops[[0] + order]
        if self.grid.planar:
            self.goal.tour[:, 2] = here.root[2, 3]
        return [ranked[k - 1] for k in order]

    def _committed(self, ranked: list) -> list:
        """``ranked`` (distance, size, cluster mask, viewpoint mask; nearest first) with the
        cluster the last replan's drive headed for (the nearest candidate that shares cells
        with it: the map splits and shrinks clusters) moved before every other not nearer by
        more than ``commit_margin``; the clusters whose viewpoints the robot stands at stay
        first (an arrival looks around, or counts its try, there).  Without it the nearest of
        two clusters over one spot, a cranny's floor and its ceiling, changed at nearly every
        step as the robot climbed towards one and descended towards the other."""
        if self._driving is None:
            return ranked
        kept = next((i for i, r in enumerate(ranked) if (r[2] & self._driving).any()), None)
        if kept is None:
            return ranked
        first = next(i for i, r in enumerate(ranked) if r[0] > 0 or i == kept)  # after the arrivals
        if ranked[kept][0] <= ranked[first][0] + self.commit_margin / self.grid.cell:
            ranked.insert(first, ranked.pop(kept))
        return ranked

    def _candidates(self, frontiers: np.ndarray, cells: np.ndarray, labels: np.ndarray,
                    small: bool = False, far: bool = False) -> list[tuple[np.ndarray, np.ndarray]]:
        """The wavefront cells and the centres of each cluster's voxels not yet given up on
        (``frontiers`` (N, 3), their ``cells`` and cluster ``labels``), for the clusters
        with at least ``min_cluster`` such voxels (``small``: with some, but fewer; ``far``:
        not given up on from afar either, :attr:`far_tries`)."""
        out = []
        order = np.argsort(labels, kind="stable")  # each cluster's voxels, in their order
        ends = np.cumsum(np.bincount(labels)) if len(labels) else np.zeros(0, dtype=np.int64)
        for k in range(len(ends)):
            mine = order[ends[k - 1] if k else 0:ends[k]]
            live = mine[self.tries[tuple(cells[mine].T)] < self.config.max_tries]
            if far:
                live = live[self.far_tries[tuple(cells[live].T)] < self.config.max_tries]
            if (0 < len(live) < self.min_cluster) if small else len(live) >= self.min_cluster:
                out.append((cells[live], frontiers[live]))
        return out

    def _seeing(self, goal: np.ndarray, voxels: np.ndarray, here: Replan,
                box: tuple[slice, ...] | None = None) -> np.ndarray | None:
        """The cells of ``goal`` (the known-free cells within the look-around's sight of a
        cluster) from which a level turn in place sees at least ``min_cluster`` of its voxels
        (centres ``voxels``; all of them where fewer) by a ray cast through the map
        (:meth:`MeasurementPredictor.visible_targets`: in range and vertical field of view,
        no surface on the line of sight): FUEL's viewpoint test.  Reachable cells are tested
        nearest first, ``_SEE_CHUNK`` at a time, and the first that see enough are the goal;
        where the reachable ones see too little but an unreachable one sees enough, the
        reachable ones all (as without the test); None where no cell of ``goal`` sees
        enough.  At most ``_SEE_CELLS`` cells of each kind are tested (spread over the rest
        beyond the nearest), each against at most ``_SEE_VOXELS`` of the voxels (evenly
        spread, the count scaled up).  ``box``: the part of the grid that holds ``goal``'s cells."""
        box = (slice(None),) * 3 if box is None else box
        idx = np.argwhere(goal[box]) + [b.start or 0 for b in box]
        d = here.from_robot[tuple(idx.T)]
        reachable = np.isfinite(d)
        near = idx[reachable][np.argsort(d[reachable], kind="stable")]
        out = np.zeros(goal.shape, dtype=bool)
        seeing = self._first_seeing(near, voxels, here)
        if len(seeing):
            out[tuple(seeing.T)] = True
            return out
        if len(self._first_seeing(idx[~reachable], voxels, here)):
            # Seen from a cell the robot cannot reach now: the reachable cells of the
            # footprint stay its goal (a visit there grows the map towards the one that
            # sees it, and counts a try), so that it is not left for ever unvisited.
            out[tuple(near.T)] = True
            return out
        return None

    def _seeing_in_range(self, voxels: np.ndarray, here: Replan) -> np.ndarray | None:
        """For a cluster (voxel centres ``voxels``) whose sight footprint has no cell the
        robot can reach: the reachable known-free cells within the sensor's range of it
        (horizontal distance to its nearest voxel at most ``max_range``; 3D, within the
        vertical field of view's reach at that range) from which a level turn in place sees
        at least ``min_cluster`` of its voxels by a ray cast through the map, nearest to the
        robot first as in :meth:`_seeing` (FUEL samples its viewpoints over the sensor's
        range; the Intel map, seed 1, ended with 34 clusters 0.6-2.4 m from the nearest
        reachable cell, seen only from islands of known free space).  None where no
        reachable cell sees enough."""
        sensor = self.predictor.sensor
        idx = np.argwhere(np.isfinite(here.from_robot))
        centres = self.grid.centres(idx)
        # Stage: the reachable cells in the box of the cluster grown by the range.
        grow = np.full(3, sensor.max_range)
        grow[2] = math.inf if self.grid.planar else sensor.max_range * sensor.vertical_slope + self.grid.cell
        box = np.all((centres >= voxels.min(axis=0) - grow) & (centres <= voxels.max(axis=0) + grow), axis=1)
        idx, centres = idx[box], centres[box]
        if not len(idx):
            return None
        # Stage: those within range of the cluster's nearest voxel, nearest to the robot first.
        h, _ = cKDTree(voxels[:, :2]).query(centres[:, :2], distance_upper_bound=sensor.max_range)
        idx = idx[np.isfinite(h)]
        idx = idx[np.argsort(here.from_robot[tuple(idx.T)], kind="stable")]
        # Stage: the first that see enough (FUEL's viewpoint test).
        seeing = self._first_seeing(idx, voxels, here)
        if not len(seeing):
            return None
        out = np.zeros(self.grid.shape, dtype=bool)
        out[tuple(seeing.T)] = True
        return out

    def _first_seeing(self, cells: np.ndarray, voxels: np.ndarray, here: Replan) -> np.ndarray:
        """Of ``cells`` (K, 3; in the order to test them, :func:`_spread`), those of the
        first batch from which a level turn in place sees at least ``min_cluster`` of
        ``voxels`` (all of them where fewer), each tested against at most ``_SEE_VOXELS``
        of them (evenly spread, the count scaled up); (0, 3) where none does."""
        pick = np.unique(np.linspace(0, len(voxels) - 1, min(len(voxels), _SEE_VOXELS)).round().astype(np.int64))
        targets, scale = voxels[pick], len(voxels) / len(pick)
        need = min(self.min_cluster, len(voxels))
        for chunk in _spread(len(cells)):
            ok = self._sees(cells[chunk], targets, here) * scale >= need
            if ok.any():
                return cells[chunk][ok]
        return np.zeros((0, 3), dtype=np.int64)

    def _sees(self, cells: np.ndarray, targets: np.ndarray, here: Replan) -> np.ndarray:
        """How many of ``targets`` a look-around at each cell's centre sees (2D: at the
        robot's height).

        The counts are kept per set of targets and asked again only where the map changed
        in a block that meets the box of the targets and the cells counted (a line of sight
        from a cell to a target stays in that box): the same counts as asking every cell.
        Target sets not asked for in a replan are dropped at the next."""
        origins = self.grid.centres(cells)
        if self.grid.planar:
            origins[:, 2] = here.root[2, 3]
        tsdf, version = self.predictor.tsdf, self.predictor.map_version
        key = (targets.tobytes(), float(origins[0, 2]) if self.grid.planar else 0.0)
        kept = self._sight_counts.get(key)
        if kept is not None and (kept[0] is not tsdf or kept[1] != version and self._changed_in(kept, targets)):
            kept = None
        counts, lo, hi = ({}, np.full(3, np.inf), np.full(3, -np.inf)) if kept is None else kept[2:]
        lin = np.ravel_multi_index(tuple(cells.T), self.grid.shape).tolist()
        have = np.array([counts.get(i, -1) for i in lin], dtype=np.int64)
        ask = have < 0
        if ask.any():
            have[ask] = self.predictor.visible_targets(origins[ask], targets)
            counts.update(zip(np.asarray(lin)[ask].tolist(), have[ask].tolist()))
            lo, hi = np.minimum(lo, origins[ask].min(axis=0)), np.maximum(hi, origins[ask].max(axis=0))
        self._sight_counts[key] = (tsdf, version, counts, lo, hi)
        self._sight_asked.add(key)
        return have

    def _changed_in(self, kept: tuple, targets: np.ndarray) -> bool:
        """Whether a block changed since ``kept``'s version meets the box of ``targets`` and
        the cells ``kept`` counted (:meth:`_sees`; a voxel looked up on a line of sight lies
        within a voxel of it).  In the slice the line's voxels lie in the targets' layer,
        inside the box too."""
        tsdf = self.predictor.tsdf
        vs, res = tsdf.voxel_size, tsdf.block_resolution
        lo = np.floor(np.minimum(kept[3], targets.min(axis=0)) / vs).astype(np.int64) - 1
        hi = np.ceil(np.maximum(kept[4], targets.max(axis=0)) / vs).astype(np.int64) + 1
        return tsdf.changed_between(lo // res, hi // res, kept[1])

    def _nearest_viewpoints(self, goal: np.ndarray, voxels: np.ndarray, here: Replan,
                            box: tuple[slice, ...]) -> np.ndarray:
        """The reachable cells of ``goal`` (a small cluster's sight footprint, known free; in
        ``box``) nearest the cluster's voxels (centres ``voxels``; horizontally in 2D): within
        one cell of the least distance.  A small cluster is the mouth of a corridor or a door
        seen at a grazing angle, and the look-around that reveals what lies behind it stands
        in front of it, not where the drive first enters its footprint (ROS map 2's strip
        mouth: 0.69 m^2 from the footprint's first cell at the wall's corner, 3.65 m^2 from
        the nearest, 0.2 m from its voxels; :meth:`_revealing` keeps those that reveal
        enough).  Empty where none is reachable."""
        idx = np.argwhere(goal[box]) + [b.start or 0 for b in box]
        idx = idx[np.isfinite(here.from_robot[tuple(idx.T)])]
        out = np.zeros(goal.shape, dtype=bool)
        if len(idx):
            dims = slice(0, 2) if self.grid.planar else slice(0, 3)
            h, _ = cKDTree(voxels[:, dims]).query(self.grid.centres(idx)[:, dims])
            near = idx[h <= h.min() + self.grid.cell]
            out[tuple(near.T)] = True
        return out

    def _revealing(self, ranked, here: Replan):
        """The small clusters of ``ranked`` (``(d, size, mask, viewpoints)``, nearest first),
        each where the look-around at one of its viewpoints would reveal ``min_reveal``, its
        viewpoints narrowed to the cells where it would (so that the drive arrives at one:
        ROS map 2's strip mouth, 0.45 m^2 from the nearest cell the drive entered first
        beside a wall's end, 3.6 m^2 from one 0.25 m aside), ``d`` their nearest; evaluated
        lazily, as the visits need them."""
        for d, size, mask, goal in ranked:
            cells = np.argwhere(goal)  # (reachable: :meth:`_nearest_viewpoints`)
            enough = cells[self._reveals(cells, here.root[2, 3]) >= self.min_reveal]
            if len(enough):
                goal = np.zeros(goal.shape, dtype=bool)
                goal[tuple(enough.T)] = True
                yield float(here.from_robot[goal].min()), size, mask, goal

    def _reveals(self, cells: np.ndarray, z: float) -> np.ndarray:
        """The unseen area (2D, m^2) or volume (3D, m^3) that the look-around at each of the
        wavefront ``cells`` (K, 3) would reveal (:meth:`look_around_gain`; 2D: at height ``z``).

        The answers are kept, and only the cells the map's changes since can reach are asked
        again (:meth:`GaussianTSDF.changed_blocks`): a view's gain reads the voxels within the
        sensor's range of its origin along each axis (the lattice box of
        :func:`~volexplore.kernels.queries.visible_unknown`), and the origins lie within the
        camera's offset from the cell's centre.  The same answers as asking every cell."""
        predictor = self.predictor
        tsdf, version = predictor.tsdf, predictor.map_version
        kept = self._revealed
        if kept is None or kept[0] is not tsdf or (self.grid.planar and kept[2] != z):
            gains = np.full(self.grid.shape, np.nan)
        else:
            gains = kept[3]
            if kept[1] != version:
                margin = predictor.sensor.max_range + float(np.linalg.norm(T_BODY_CAMERA[:3, 3])) \
                    + 2.0 * tsdf.voxel_size
                gains[self.grid.near_blocks(tsdf.changed_blocks(kept[1]), tsdf, margin)] = np.nan
        ask = cells[np.isnan(gains[tuple(cells.T)])]
        if len(ask):
            gains[tuple(ask.T)] = self.look_around_gain(ask, z)
        self._revealed = (tsdf, version, z, gains)
        return gains[tuple(cells.T)]

    def look_around_gain(self, cells: np.ndarray, z: float) -> np.ndarray:
        """The unseen area (2D, m^2) or volume (3D, m^3) that the look-around at each of the
        wavefront ``cells`` (K, 3) would reveal: the volumetric gain (:meth:`MeasurementPredictor.
        visible_unknown`, ray cast through the map, on the lattice of the wavefront's cells)
        of its best heading, the body level at the cell's centre (2D: at height ``z``)."""
        centres = self.grid.centres(cells)
        if self.grid.planar:
            centres[:, 2] = z
        turns = max(1, len(full_turn(self.primitives)))
        yaws = np.arange(turns) * (2.0 * math.pi / turns)
        # world from body: a level body at each cell centre, at each of the look-around's headings
        poses = np.stack([pose_from_xyz_yaw(*c, yaw) for c in centres for yaw in yaws]).reshape(-1, 4, 4)
        vs = self.predictor.tsdf.voxel_size
        stride = max(1, int(round(self.grid.cell / vs)))
        voxels = self.predictor.visible_unknown(poses @ T_BODY_CAMERA, stride)  # world from sensor
        return voxels.reshape(len(cells), turns).max(axis=1, initial=0.0) * vs ** (2 if self.grid.planar else 3)

    def moved(self, along: np.ndarray) -> None:
        """The robot went through body poses ``along`` (K, 4, 4), world from body: the cells
        on the chord of the motion are its path (known free at the wavefront's cell size)."""
        end = along[-1, :3, 3]
        last = end if self._last_position is None else self._last_position
        self.grid.mark_chords(self.driven, last[None], end[None])
        self._last_position = end.copy()

    def interrupt(self) -> None:
        """Another planner chose this step (the tree found enough to see): a look-around on
        arrival still under way is void (the visit is not counted), and so is a way out."""
        self._turns = []
        self._escaping = []

    def _close_way_on(self, cell: np.ndarray, dist: np.ndarray, tree: np.ndarray) -> None:
        """Close the neighbours of ``cell`` closer to the goal along ``dist`` that no tree
        node reaches: the wavefront goes on from there no more."""
        around = self.grid.neighbours(cell)
        on = around[(dist[tuple(around.T)] < dist[tuple(cell)]) & ~tree[tuple(around.T)]]
        self._closed[tuple(on.T)] = True

    def _hemmed_in(self) -> bool:
        """The robot is within two cells of where it stood ``progress_steps`` drive replans
        ago, and has been at every replan since."""
        n = self.config.progress_steps + 1
        if len(self._recent) < n:
            return False
        last = list(self._recent)[-n:]
        return max(float(np.linalg.norm(p[:3, 3] - last[0][:3, 3])) for p in last) < 2.0 * self.grid.cell

    def _cycles(self) -> bool:
        """The robot stands where it stood at two of its last ``cycle_replans`` drive
        replans (within 1 cm and 2 degrees of heading): its drives went round the same
        cycle twice (once may be a way round that the map, changed since, now shows).
        Intel seed 5 shuttled 0.5 m for 2900 steps between two clusters, forward 0.5 m
        towards one, reversing 0.25 m twice towards the other, each goal nearest in turn
        (the per-goal progress count restarts at every switch, and the span is more than
        two cells).  On ROS map 2 (seed 0) the tour's first cluster alternated between two
        as the first leg's cost changed with the pose, and the poses repeated every nine
        drive replans: more than ``progress_steps``, the window this check had before."""
        if not self._recent:
            return False
        *before, now = list(self._recent)[-(self.config.cycle_replans + 1):]
        returns = sum(np.linalg.norm(p[:3, 3] - now[:3, 3]) < 0.01 and p[:3, 0] @ now[:3, 0] > _COS_2_DEG
                      for p in before)
        return bool(returns >= 2)

    def _show(self, target: np.ndarray, viewpoints: np.ndarray) -> None:
        """Keep the cluster headed for and its viewpoints (cell masks) in :attr:`goal`."""
        self.goal.target = self.grid.centres(np.argwhere(target))
        self.goal.viewpoints = self.grid.centres(np.argwhere(viewpoints))
        if self.grid.planar:
            self.goal.target[:, 2] = self.goal.viewpoints[:, 2] = self._last_position[2]

    @property
    def visits(self) -> int:
        """The tries counted so far, from footprints and from afar: it grows when a visit
        ends (the agent's clock of the global layer's visits)."""
        return int(self.tries.sum() + self.far_tries.sum())

    def _tried(self, mask: np.ndarray, reason: str, give_up: bool = False, far: bool = False) -> None:
        """One try at the clusters with voxels in ``mask``'s cells (``give_up``: all of
        them at once; ``far``: a try from afar, :attr:`far_tries`); cells that reach
        ``max_tries`` are given up on, and the reason is kept (:attr:`given_up`)."""
        tries = self.far_tries if far else self.tries
        done = tries >= self.config.max_tries
        if give_up:
            tries[mask] = np.maximum(tries[mask], self.config.max_tries)
        else:
            tries[mask] += 1
        newly = mask & ~done & (tries >= self.config.max_tries)
        if newly.any():
            self.given_up.append((int(newly.sum()), reason + (" (from afar)" if far else "")))

    def _arrival_turns(self, here: Replan, part: np.ndarray) -> list[MotionPrimitive]:
        """The look-around on arrival ``here`` for the cluster's cells ``part`` (those a
        look-around here sees): a full turn in place (Yamauchi's sensor sweep); with
        ``turn_to_cluster``, the fewest turns left or right (at least one) after which the
        headings the robot faced, each within the sensor's horizontal half field of view,
        hold the bearing of every frontier voxel in ``part``'s cells (FUEL's viewpoint yaw),
        or the full turn where that is no fewer.  Sets the headings covered (:attr:`_turn_span`;
        None where they cover the circle)."""
        full = full_turn(self.primitives)
        self._turn_span = None
        if not self.turn_to_cluster or not full or not len(here.frontiers):
            return full
        voxels = here.frontiers[part[tuple(here.frontier_cells.T)]]
        if not len(voxels):
            return full
        yaw = math.atan2(here.root[1, 0], here.root[0, 0])  # the body's heading (x axis, world frame)
        origin, half = here.root[:3, 3], self.predictor.sensor.horizontal_half_fov
        best = None
        for sign in (1.0, -1.0):
            turn = in_place_turn(self.primitives, sign)
            if turn is None:
                continue
            step = abs(turn.omega[2]) * turn.duration
            ahead = self._ahead(origin, yaw, sign, voxels).max()
            k = max(1, math.ceil((ahead - half) / step - 1e-9))
            if best is None or k < best[0]:
                best = (k, sign, turn, step)
        if best is None or best[0] >= len(full):
            return full
        k, sign, turn, step = best
        if k * step + 2.0 * half < 2.0 * math.pi:  # (else its headings cover the circle: a full look-around)
            self._turn_span = (yaw, sign, k * step)
        return [turn] * k

    def _ahead(self, origin: np.ndarray, yaw: float, sign: float, points: np.ndarray) -> np.ndarray:
        """How far (rad, in [-h, 2 pi - h), h the sensor's horizontal half field of view) a turn
        from heading ``yaw`` in the direction ``sign`` (+1 left) must go until each of
        ``points`` (K, 3) lies on its heading, from ``origin`` (the world's horizontal plane)."""
        half = self.predictor.sensor.horizontal_half_fov
        bearing = sign * (np.arctan2(points[:, 1] - origin[1], points[:, 0] - origin[0]) - yaw)
        return np.mod(bearing + half, 2.0 * math.pi) - half

    def _in_span(self, origin: np.ndarray, span: tuple, points: np.ndarray) -> np.ndarray:
        """Which of ``points`` (K, 3) a part turn ``span`` (:attr:`_turn_span`) at ``origin``
        had within the sensor's horizontal field of view at one of its headings."""
        return self._ahead(origin, span[0], span[1], points) <= span[2] + self.predictor.sensor.horizontal_half_fov

    def _next_turn(self, root: np.ndarray) -> MotionPrimitive:
        """The look-around's next turn from ``root``; with its last, the visit counts as a try
        (its views are in the map at the next replan, :meth:`_give_up_unrevealed`), and a full
        turn marks the robot's cell as looked around (it saw what it could from here)."""
        step = self._turns.pop(0)
        if not self._turns:
            if self._turn_span is None:
                self._looked[tuple(self.grid.cells(root[:3, 3])[0])] = True
            part, reason, far = self._visit
            self._tried(part, reason, far=far)
            self._looked_from = (root[:3, 3].copy(), far, self._turn_span)
        return step

    def _give_up_unrevealed(self, origin: np.ndarray, far: bool, span: tuple | None, frontiers: np.ndarray,
                            cells: np.ndarray) -> None:
        """After a look-around at ``origin`` (with ``ray_cast_viewpoints``; ``far``: a visit
        from afar, :attr:`far_tries`; ``span``: the headings a part turn covered,
        :meth:`_arrival_turns`, None for a full turn): the frontier voxels (centres
        ``frontiers``, wavefront ``cells``) within those headings that the viewpoint test says
        it saw (:meth:`MeasurementPredictor.targets_in_sight`) and that are still unseen, in
        the map with all its views, cannot be seen from there; their cells are given up on at
        once (FUEL's dormant viewpoints),
        besides the one try at the cells of the cluster the visit was for.  Without it the
        whole building's robot gave up such crannies a cell at a time: 93 of 116 give-ups in
        2200 steps were "at a viewpoint where the robot has looked around", most of one to
        six cells (README, "Global exploration")."""
        live = (self.far_tries if far else self.tries)[tuple(cells.T)] < self.config.max_tries
        reach = self.predictor.sensor.max_range
        near = np.flatnonzero(live & np.all(np.abs(frontiers[:, :2] - origin[:2]) <= reach, axis=1))
        if span is not None:
            near = near[self._in_span(origin, span, frontiers[near])]
        seen = near[self.predictor.targets_in_sight(origin, frontiers[near])]
        if len(seen):
            mask = np.zeros(self.grid.shape, dtype=bool)
            mask[tuple(cells[seen].T)] = True
            self._tried(mask, "a look-around had it in view, it stays", give_up=True, far=far)

    def _seen_from(self, cell: np.ndarray) -> np.ndarray:
        """The cells a look-around at ``cell`` sees: the part of a cluster a visit there tried."""
        mask = np.zeros(self.grid.shape, dtype=bool)
        mask[tuple(cell)] = True
        return self.grid.within(mask, self._sight, np.asarray(cell).reshape(1, 3))

    def _around(self, cell: np.ndarray) -> np.ndarray:
        """The cells within ``reach`` of ``cell`` (per axis): a look-around there covers them."""
        mask = np.zeros(self.grid.shape, dtype=bool)
        mask[tuple(cell)] = True
        return self.grid.near(mask, self.config.reach)

    def _plan(self, node_poses, parent, prim, best, step, value, t_start) -> Plan:
        path = [0] + branch(parent, best)
        return Plan(step, value, node_poses[path], node_poses, parent, np.full(len(parent), np.nan),
                    len(path) - 1, 0, 0.0, time.perf_counter() - t_start, len(parent), prim)

    def _in_place(self, root: np.ndarray, step: MotionPrimitive | None, value: float, t_start: float) -> Plan:
        """A plan of one step from ``root`` without a tree (a queued turn or way on)."""
        return self._plan(root[None], np.array([-1]), np.array([-1]), 0, step, value, t_start)

    def _stop(self, root: np.ndarray, reason: str, t_start: float) -> Plan:
        plan = self._in_place(root, None, 0.0, t_start)
        plan.stop_reason = reason
        return plan


#: The viewpoint test's budget (:meth:`FrontierPlanner._seeing`): cells tested a batch at a
#: time, cells tested per cluster and kind at most, voxels of a cluster tested at most.
_SEE_CHUNK, _SEE_CELLS, _SEE_VOXELS = 32, 512, 128


def _spread(n: int) -> list[np.ndarray]:
    """Batches of indices into ``n`` items ordered nearest first: the nearest
    ``_SEE_CHUNK`` at a time, and beyond the first two batches, where more than
    ``_SEE_CELLS`` are left, an even spread of the rest up to that many."""
    idx = np.arange(n)
    head = 2 * _SEE_CHUNK
    if n > _SEE_CELLS:
        rest = idx[head:]
        idx = np.concatenate([idx[:head], rest[np.linspace(0, len(rest) - 1, _SEE_CELLS - head).round()
                                               .astype(np.int64)]])
        idx = np.unique(idx)
    return [idx[i:i + _SEE_CHUNK] for i in range(0, len(idx), _SEE_CHUNK)]


def open_tour(cost: np.ndarray) -> list[int]:
    """The order of nodes ``1..n`` of a short open tour from node 0 through all of them,
    ``cost[i, j]`` the leg from ``i`` to ``j`` (symmetric between nodes ``1..n``; the legs
    from node 0 need not be).  The tour ends anywhere: it is the cycle closed by free legs
    back to node 0.  Nearest-neighbour construction (ties to the lower index), then 2-opt:
    reversing a stretch of the tour changes only its two end legs, since the legs inside it
    are symmetric; reversals are taken while one shortens the tour."""
    n = cost.shape[0] - 1
    closed = np.array(cost, dtype=np.float64)
    closed[1:, 0] = 0.0  # the free legs back
    order, left = [0], set(range(1, n + 1))
    while left:
        k = min(left, key=lambda j: (closed[order[-1], j], j))
        order.append(k)
        left.remove(k)
    order.append(0)
    improved = True
    while improved:
        improved = False
        for a in range(1, n):
            for b in range(a + 1, n + 1):
                p, q, r, t = order[a - 1], order[a], order[b], order[b + 1]
                if closed[p, r] + closed[q, t] < closed[p, q] + closed[r, t] - 1e-9:
                    order[a:b + 1] = order[a:b + 1][::-1]
                    improved = True
    return order[1:-1]


@njit(cache=True)
def stamp(mask, cells, offsets):
    """Set ``mask`` at every cell ``cells[i] + offsets[k]`` inside it ((N, 3) and (K, 3))."""
    nx, ny, nz = mask.shape
    for i in range(cells.shape[0]):
        for k in range(offsets.shape[0]):
            a, b, c = cells[i, 0] + offsets[k, 0], cells[i, 1] + offsets[k, 1], cells[i, 2] + offsets[k, 2]
            if 0 <= a < nx and 0 <= b < ny and 0 <= c < nz:
                mask[a, b, c] = True


@njit(cache=True)
def mark_boxes(mask, first, last):
    """Set ``mask`` over each box of cells ``first[i]..last[i]`` (inclusive, (M, 3))."""
    for i in range(first.shape[0]):
        mask[first[i, 0]:last[i, 0] + 1, first[i, 1]:last[i, 1] + 1, first[i, 2]:last[i, 2] + 1] = True


@njit(cache=True)
def wavefront(free, goal):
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
    steps = FACE_STEPS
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


def build_global_goals(config: Config, predictor: MeasurementPredictor, primitives: tuple[MotionPrimitive, ...],
                       planar: bool) -> FrontierPlanner | None:
    """The global layer (frontier clusters with viewpoints, ``[frontier_planner]``) that the
    information planners hand over to when their tree finds too little, moving by
    ``primitives`` under the planners' collision rule; None where ``frontier.enabled`` is off
    (the paper's planner alone)."""
    if not config.frontier.enabled:
        return None
    tree = PrimitiveTree(config.planner, primitives, predictor, config.robot.radius, planar)
    return FrontierPlanner(config.frontier_planner, tree, config.planner.max_nodes,
                           order=mode_default(config.frontier.order, "frontier.order", planar),
                           ray_cast_viewpoints=mode_default(config.frontier.ray_cast_viewpoints,
                                                            "frontier.ray_cast_viewpoints", planar),
                           range_viewpoints=mode_default(config.frontier.range_viewpoints,
                                                         "frontier.range_viewpoints", planar),
                           min_reveal=mode_default(config.frontier.min_reveal, "frontier.min_reveal", planar),
                           commit_margin=mode_default(config.frontier.commit_margin, "frontier.commit_margin", planar),
                           turn_to_cluster=mode_default(config.frontier.turn_to_cluster, "frontier.turn_to_cluster",
                                                        planar))
