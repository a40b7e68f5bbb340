"""The baselines and the ablation (issue 10, part 2): classic frontier exploration
(Yamauchi 1997), next-best-view exploration (NBVP, Bircher et al. 2016) and the
horizon-1 information planner, on the same sensor, map, primitives and collision rule."""

import math

import numpy as np
import pytest

import volexplore as vx
from volexplore.config import PLANNER_KINDS, Config, config_from_dict, load_config
from volexplore.coverage import ObservableSet
from volexplore.errors import ConfigError
from volexplore.explorer import Explorer
from volexplore.frontier import FrontierPlanner, cluster_frontiers
from volexplore.nbv import NBVPlanner
from volexplore.planner import PrimitiveTree, TreePlanner
from volexplore.planners import PLANNERS
from volexplore.predictor import MeasurementPredictor
from volexplore.robot import T_BODY_CAMERA, differential_drive_primitives
from volexplore.scene import Scene, random_circles_map
from volexplore.se3 import pose_from_xyz_yaw
from volexplore.world import World, exploration_bounds

VOXEL = 0.05
PRIMS = differential_drive_primitives([0.0, 0.5], [-0.8, 0.0, 0.8], 1.0)


# ------------------------------------------------------------------ configuration
def test_every_configured_kind_is_registered():
    assert tuple(PLANNERS) == PLANNER_KINDS


@pytest.mark.parametrize("table, message", [
    ({"planner": {"kind": "rrt"}}, "planner.kind must be one of mi_tree, mi_greedy, frontier, nbv, got 'rrt'"),
    ({"frontier_planner": {"max_tries": 0}}, "frontier_planner.max_tries must be >= 1"),
    ({"frontier_planner": {"min_cluster": 0}}, "frontier_planner.min_cluster must be >= 1, got 0"),
    ({"frontier_planner": {"reach": -1.0}}, "frontier_planner.reach must be > 0"),
    ({"frontier_planner": {"escape_nodes": -1}}, "frontier_planner.escape_nodes must be >= 0"),
    ({"frontier": {"min_reveal": -0.5}}, "frontier.min_reveal must be >= 0"),
    ({"nbv_planner": {"degressive_coeff": -0.1}}, "nbv_planner.degressive_coeff must be >= 0"),
    ({"nbv_planner": {"initial_iterations": 50, "cutoff_iterations": 10}}, "nbv_planner: need 1 <= initial_iterations"),
    ({"nbv_planner": {"gain_stride": 0}}, "nbv_planner.gain_stride must be >= 1"),
    ({"nbv_planner": {"lambda": 0.5}}, "unknown key(s) in nbv_planner: lambda"),
    ({"frontier": {"order": "shortest"}}, "frontier.order must be one of nearest, tour, got 'shortest'"),
    ({"frontier": {"stall_steps": 0}}, "frontier.stall_steps must be >= 1"),
    ({"frontier": {"unreachable_steps": 0}}, "frontier.unreachable_steps must be >= 1"),
    ({"frontier": {"standstill_steps": 0}}, "frontier.standstill_steps must be >= 1"),
])
def test_config_errors_name_the_key(table, message):
    with pytest.raises(ConfigError) as err:
        config_from_dict(table)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_planner_is_chosen_by_config():
    for kind in PLANNER_KINDS:
        assert config_from_dict({"planner": {"kind": kind}}).planner.kind == kind


# ------------------------------------------------------------------- clustering
def test_frontier_voxels_cluster_by_face_edge_and_corner_contact():
    idx = np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0],  # a row, then a diagonal (corner) step: one cluster
                    [10, 10, 0], [10, 11, 0],  # a second one
                    [20, 0, 0], [22, 0, 0]])  # a gap of one voxel: two more
    labels = cluster_frontiers(idx * VOXEL, VOXEL)
    assert labels[0] == labels[1] == labels[2] == 0  # the largest first
    assert labels[3] == labels[4] == 1
    assert len(set(labels.tolist())) == 4 and labels[5] != labels[6]
    assert len(cluster_frontiers(np.zeros((0, 3)), VOXEL)) == 0


def test_frontier_clusters_are_the_connected_components_of_scipys_label():
    """The union-find over the voxels (no box of the whole map) gives ``ndimage.label``'s
    26-connected components of the voxels' box, ranked by size as before (ties by their first
    voxel in raster order): 200 random sets, 2D and 3D, with repeated voxels."""
    from scipy import ndimage

    def by_label(centres):
        idx = np.round(centres / VOXEL).astype(np.int64)
        idx -= idx.min(axis=0)
        occupied = np.zeros(idx.max(axis=0) + 1, dtype=bool)
        occupied[tuple(idx.T)] = True
        labels, _ = ndimage.label(occupied, structure=np.ones((3, 3, 3), dtype=bool))
        of_voxel = labels[tuple(idx.T)] - 1
        sizes = np.bincount(of_voxel)
        rank = np.empty(len(sizes), dtype=np.int64)
        rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
        return rank[of_voxel]

    rng = np.random.default_rng(0)
    for trial in range(200):
        extent = rng.integers(1, 12, 3)
        if trial % 3 == 0:
            extent[2] = 1  # the 2D slice
        idx = rng.integers(0, extent, (int(rng.integers(1, 400)), 3)) + rng.integers(-50, 50, 3)
        assert np.array_equal(cluster_frontiers(idx * VOXEL, VOXEL), by_label(idx * VOXEL)), trial


# --------------------------------------------------------------------- NBV gain
def slice_map(free_radius=0.2, slice_height=0.5, wall_z=(0.5,)):
    """A 2D slice map: seen free around the origin (``free_radius``), and an occupied wall
    (TSDF voxels behind a surface, mean -1 cm) across x = 0.4 m from y = -1.5 to 1.5 m, at
    heights ``wall_z``; 3D where ``slice_height`` is None."""
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=slice_height)
    tsdf.mark_free(np.array([[0.0, 0.0, 0.5]]), free_radius)
    wall = np.array([[0.4, y * VOXEL, z] for y in range(-30, 31) for z in wall_z])
    tsdf.mark_free(wall, 0.01)  # allocates the wall's blocks
    flat, _ = tsdf._flat_indices(np.round(wall / VOXEL).astype(np.int64))
    mean, precision, state = tsdf._buffers()
    mean[flat], precision[flat], state[flat] = -0.01, 1e4, vx.VoxelState.TSDF
    return tsdf


def test_nbv_gain_counts_the_unknown_voxels_in_view_in_front_of_the_wall():
    tsdf = slice_map()
    bounds = (np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 1.0]))
    row = vx.RowSensor(9, 80.0, min_range=0.12, max_range=0.82)  # depth limits off the voxel centres
    pred = MeasurementPredictor(tsdf, row, sigma0=1.0, bounds=bounds)
    T = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0) @ T_BODY_CAMERA  # looking along +x
    # By hand: the slice's voxels at a z-depth (x) of 0.12 .. 0.82 m within 40 degrees of
    # the axis, unknown, and in front of the wall (all of the wall's shadow is hidden).
    ix, iy = np.meshgrid(np.arange(-40, 41), np.arange(-40, 41), indexing="ij")
    x, y = ix * VOXEL, iy * VOXEL
    in_view = (x >= 0.12) & (x <= 0.82) & (np.abs(np.degrees(np.arctan2(y, x))) <= 40.0)
    pts = np.stack([x, y, np.full_like(x, 0.5)], axis=-1).reshape(-1, 3)
    unknown = (tsdf.query(pts)[2] == vx.VoxelState.UNKNOWN).reshape(x.shape)
    front = ix < 8
    assert np.abs(np.abs(np.degrees(np.arctan2(y, x)))[in_view] - 40.0).min() > 1e-6  # no voxel on the edge
    expected = int((in_view & unknown & front).sum())
    assert 20 < expected < (in_view & unknown).sum()
    assert pred.visible_unknown(T[None])[0] == expected
    # Turned away (-x) there is no wall: every unknown voxel in view counts.
    back = pose_from_xyz_yaw(0.0, 0.0, 0.5, math.pi) @ T_BODY_CAMERA
    mirrored = int((in_view & (tsdf.query(pts * [-1, -1, 1])[2] == vx.VoxelState.UNKNOWN).reshape(x.shape)).sum())
    assert pred.visible_unknown(back[None])[0] == mirrored
    # A coarser lattice estimates the same count.
    assert abs(pred.visible_unknown(T[None], stride=2)[0] - expected) < 0.25 * expected


def nbv_planner(tsdf, seed):
    bounds = (np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 1.0]))
    pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
    tree = PrimitiveTree(Config().planner, PRIMS, pred, 0.2, planar=True)
    return NBVPlanner(Config().nbv_planner, tree, T_BODY_CAMERA, seed=seed)


def test_nbv_tree_is_admissible_and_reproducible_with_a_seed():
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=0.5)
    tsdf.mark_free(np.array([[0.0, 0.0, 0.5]]), 1.2)  # a known free disc in unknown space
    root = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.3)
    plans = [nbv_planner(tsdf, seed).plan(root) for seed in (7, 7, 8)]
    a, b, c = plans
    np.testing.assert_array_equal(a.node_poses, b.node_poses)
    assert a.first_step == b.first_step and a.best_value == b.best_value
    assert a.node_poses.shape != c.node_poses.shape or not np.array_equal(a.node_poses, c.node_poses)
    # Every node lies in the known free disc (its ball too), the branch value is the
    # discounted gain and the best branch sees unknown space.
    assert np.linalg.norm(a.node_poses[:, :2, 3], axis=1).max() <= 1.2 - 0.2 + 1e-9
    assert a.num_nodes > 10 and a.best_value > 0 and a.first_step is not None
    assert a.values[0] == 0 and np.all(a.values[1:] >= a.values[a.parent[1:]] - 1e-12)


def test_frontier_planner_stops_when_no_cluster_is_left():
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=0.5)
    bounds = (np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]))
    tsdf.mark_free(np.array([[0.0, 0.0, 0.5]]), 2.0)  # everything in the bounds is known free
    pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
    tree = PrimitiveTree(Config().planner, PRIMS, pred, 0.2, planar=True)
    plan = FrontierPlanner(Config().frontier_planner, tree, 1000).plan(pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0))
    assert plan.first_step is None and plan.stop_reason == "no frontier cluster left"


def test_a_diagonal_tree_edge_connects_the_robot_to_its_node_across_cell_faces():
    """The wavefront steps across cell faces only: a tree edge at 45 degrees (its chord's
    cells meet at corners) must still connect the robot's cell to the node's, even where no
    cell centre is known free (an unknown map: the office run's frontier robot never moved)."""
    from volexplore.frontier import WavefrontGrid, wavefront
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    bounds = (np.array([0.0, 0.0, 0.0]), np.array([2.0, 2.0, 1.0]))
    pred = MeasurementPredictor(tsdf, vx.PinholeCamera.from_fov(16, 12, 58.0, 45.0, min_range=0.3, max_range=4.0), sigma0=1.0,
                                bounds=bounds)
    grid = WavefrontGrid(pred, 0.2, 0.2, planar=False)
    nodes = np.stack([pose_from_xyz_yaw(0.5, 0.5, 0.5, 0.0), pose_from_xyz_yaw(1.1, 1.1, 0.5, 0.0)])
    free = grid.free_centres(nodes[0]) | grid.tree_cells(nodes, np.array([-1, 0]))
    here = np.zeros(grid.shape, dtype=bool)
    here[tuple(grid.cells(nodes[0, :3, 3])[0])] = True
    dist = wavefront(free, here)
    assert np.isfinite(dist[tuple(grid.cells(nodes[1, :3, 3])[0])])
    assert free.sum() <= 12  # only the chord's cells and the steps between them


def test_frontier_goal_cells_are_where_a_level_look_around_sees_the_cluster():
    """3D: a goal cell is one from which a level turn in place sees a cluster voxel: its
    horizontal distance from the camera's minimum range (no reading nearer) to that plus
    ``reach``, inside the vertical half field of view.  Hand values for 0.2 m cells, a
    0.5 m minimum range, reach 0.5 m, a 45 degree vertical field (tan 22.5 = 0.414).  2D:
    the box of ``reach``."""
    from volexplore.frontier import WavefrontGrid
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    bounds = (np.array([0.0, 0.0, 0.0]), np.array([4.0, 4.0, 2.0]))
    camera = vx.PinholeCamera.from_fov(16, 12, 58.0, 45.0, min_range=0.5, max_range=4.0)
    grid = WavefrontGrid(MeasurementPredictor(tsdf, camera, sigma0=1.0, bounds=bounds), 0.2, 0.2, planar=False)
    sight = grid.sight(0.5, camera)
    k, kz = sight.shape[0] // 2, sight.shape[2] // 2
    assert (k, kz) == (5, 3)

    def seen(dx, dy, dz):
        return bool(sight[k + dx, k + dy, kz + dz])

    assert not seen(0, 0, 0) and not seen(2, 0, 0) and not seen(1, 2, 0)  # 0.4, 0.45 m: nearer than 0.5 m
    assert seen(3, 0, 0) and seen(0, -5, 0) and seen(3, 4, 0) and not seen(4, 4, 0)  # 0.6, 1.0, 1.0, 1.13 m
    assert seen(5, 0, 2) and seen(3, 0, -1) and not seen(3, 0, 2) and not seen(5, 0, 3)  # 0.4 <= 0.414, ...
    assert np.array_equal(sight, sight[::-1, ::-1, ::-1])  # symmetric: "sees" and "is seen from" agree
    # Goal cells of one voxel cell: a ring round it, nothing above or below it.
    mask = np.zeros(grid.shape, dtype=bool)
    mask[10, 10, 5] = True
    goal = grid.within(mask, sight)
    assert goal[13, 10, 5] and goal[10, 15, 4] and not goal[10, 10, 3] and not goal[11, 10, 5]
    flat = WavefrontGrid(MeasurementPredictor(tsdf, camera, sigma0=1.0, bounds=bounds), 0.2, 0.2, planar=True)
    assert flat.sight(0.5, camera).shape == (7, 7, 1) and flat.sight(0.5, camera).all()


def test_goal_cells_stamped_from_the_clusters_cells_equal_the_whole_grids_filter():
    """``WavefrontGrid.within`` stamps the footprint at each cell of the mask; on random masks
    (up to 200 cells, at the grid's edges too) and footprints, symmetric or not, it equals
    ndimage's maximum filter over the whole grid, with and without the cells given (each
    once, or repeated as a cluster's cells come, one per voxel)."""
    from scipy import ndimage
    from volexplore.frontier import WavefrontGrid
    rng = np.random.default_rng(0)
    for trial in range(120):
        footprint = rng.random((11, 11, 7) if trial % 2 else (5, 9, 3)) < 0.5
        if trial % 3:
            footprint |= footprint[::-1, ::-1, ::-1]
        mask = np.zeros((30, 25, 12), dtype=bool)
        count = int(rng.integers(0, 200 if trial % 4 == 0 else 6))
        mask[tuple(rng.integers(0, (30, 25, 12), size=(count, 3)).T)] = True
        whole = ndimage.maximum_filter(mask.astype(np.uint8), footprint=footprint, mode="constant") > 0
        assert np.array_equal(WavefrontGrid.within(mask, footprint), whole)
        assert np.array_equal(WavefrontGrid.within(mask, footprint, np.argwhere(mask)), whole)
        cells = np.argwhere(mask)
        repeated = np.concatenate([cells, cells[rng.integers(0, max(len(cells), 1), 3 * len(cells))]])
        assert np.array_equal(WavefrontGrid.within(mask, footprint, repeated[rng.permutation(len(repeated))]),
                              whole)  # every cell, some many times, in any order


def corridor_tree(direction_deg: float, half_width: float = 0.22) -> PrimitiveTree:
    """The robot's ball at the origin and a straight corridor 3 m long leaving it at
    ``direction_deg`` known free; everything else unknown (its edges are frontier voxels)."""
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=0.5)
    axis = np.array([math.cos(math.radians(direction_deg)), math.sin(math.radians(direction_deg)), 0.0])
    tsdf.mark_free(np.array([0.0, 0.0, 0.5]) + np.linspace(0.0, 3.0, 61)[:, None] * axis, half_width)
    tsdf.mark_free(np.array([[0.0, 0.0, 0.5]]), 0.24)
    bounds = (np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 1.0]))
    pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
    return PrimitiveTree(Config().planner, PRIMS, pred, 0.2, planar=True)


def drive(planner, root: np.ndarray, steps: int) -> np.ndarray:
    """Execute the planner's first steps from ``root``; the pose it ends at."""
    for _ in range(steps):
        plan = planner.plan(root)
        if plan.first_step is None:
            break
        along = plan.first_step.poses(root, 4)
        planner.moved(along)
        root = along[-1]
    return root


def test_frontier_planner_turns_round_to_leave_a_spot_it_cannot_drive_from_within_its_horizon(monkeypatch):
    """The benchmark's Intel seed 2 stopped at 16 % coverage: the robot had driven into a
    spot from which only turns in place were admissible within the 3-primitive horizon, so
    no cluster was reachable through the tree.  Here the way out (a corridor behind the
    robot, 5 degrees off its axis, barely wider than the robot) needs four turns first.  The
    planner grows its tree deep enough to face any way; the mutation (no deeper tree) stops
    where it stands.  The clusters' far parts count after the one around the robot was
    tried (the corridor's edges are one cluster).  At the 3D cell size, 0.2 m (at the 2D
    default, 0.1 m, the robot also gets out by turning one replan at a time)."""
    import dataclasses

    import volexplore.frontier as frontier
    tree = corridor_tree(175.0)
    root = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0)
    nodes, _, _ = tree.grow(root, Config().frontier_planner.horizon, 1000)
    assert np.allclose(nodes[:, :3, 3], root[:3, 3])  # the trap: only turns within the horizon
    config = dataclasses.replace(Config().frontier_planner, look_around=False, cell=0.2)
    end = drive(FrontierPlanner(config, tree, 1000), root, 30)
    assert np.linalg.norm(end[:3, 3] - root[:3, 3]) > 0.5
    monkeypatch.setattr(frontier, "full_turn", lambda primitives: [])
    end = drive(FrontierPlanner(config, corridor_tree(175.0), 1000), root, 30)
    assert np.linalg.norm(end[:3, 3] - root[:3, 3]) < 1e-9


def test_the_robots_own_path_keeps_a_passage_narrower_than_the_cell_centres_connected():
    """The wavefront's cells (20 cm) are coarser than the primitives: in a passage only a
    little wider than the robot no cell centre is known free, so the benchmark's Intel seed 4
    robot found every cluster beyond the one it had come through unreachable (18 %).  The
    cells of the robot's own path (admissible when it drove them) join the wavefront.  At
    the 3D cell size, 0.2 m (the 2D default is 0.1 m since)."""
    import dataclasses

    from volexplore.frontier import wavefront
    tree = corridor_tree(0.0)
    planner = FrontierPlanner(dataclasses.replace(Config().frontier_planner, cell=0.2), tree, 1000)
    grid = planner.grid
    far, near = pose_from_xyz_yaw(2.8, 0.0, 0.5, 0.0), pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0)
    free = grid.free_centres(far)
    cells = [tuple(grid.cells(p[:3, 3])[0]) for p in (far, near)]
    start = np.zeros(grid.shape, dtype=bool)
    start[cells[0]] = True
    assert not np.isfinite(wavefront(free, start)[cells[1]])  # no way by the cell centres
    for x in np.linspace(0.0, 2.8, 7):  # the robot drove the corridor
        planner.moved(pose_from_xyz_yaw(x, 0.0, 0.5, 0.0)[None])
    assert np.isfinite(wavefront(free | planner.driven, start)[cells[1]])


def test_a_drive_that_keeps_the_robot_within_two_cells_is_hemmed_in():
    """The office's frontier robot cycled for 250 of its 400 steps between two cells 0.25 m
    apart: each step towards one goal brought the other nearer, the progress count is per goal
    and it left its cell every step, so no stall was seen.  A drive that keeps the robot
    within two cells (0.4 m at 0.2 m cells, the office's) of where it stood
    ``progress_steps`` replans ago is one."""
    import dataclasses

    planner = FrontierPlanner(dataclasses.replace(Config().frontier_planner, cell=0.2), corridor_tree(0.0), 1000)
    n = planner.config.progress_steps
    a, b = np.array([1.0, 0.0, 0.5]), np.array([1.2, 0.15, 0.5])
    for i in range(n):
        planner._recent.append(pose_from_xyz_yaw(*(a if i % 2 else b), 0.0))
        assert not planner._hemmed_in()  # too few replans to say
    planner._recent.append(pose_from_xyz_yaw(*a, 0.0))  # progress_steps replans after the first
    assert planner._hemmed_in()
    planner._recent.clear()
    for i in range(n + 1):  # a slow drive: 0.06 m a replan, 0.48 m in all
        planner._recent.append(pose_from_xyz_yaw(*(a + [0.06 * i, 0.0, 0.0]), 0.0))
    assert not planner._hemmed_in()


def test_a_drive_that_comes_back_to_a_pose_cycles():
    """Intel seed 5 (0.1 m cells) shuttled 0.5 m along one heading for 2900 steps between two
    clusters: forward 0.5 m towards one, back 0.25 m twice towards the other, each nearest in
    turn.  The per-goal progress count restarted at every switch, and the span is five cells,
    so the robot was not hemmed in.  It comes back to a pose of two of its last
    ``progress_steps`` drive replans: the drive went round the same cycle twice."""
    import dataclasses

    planner = FrontierPlanner(dataclasses.replace(Config().frontier_planner, cell=0.1), corridor_tree(0.0), 1000)
    yaw = math.radians(54.2)
    shuttle = [pose_from_xyz_yaw(24.11 + x * math.cos(yaw), 25.63 + x * math.sin(yaw), 0.5, math.degrees(yaw))
               for x in (0.0, 0.25, 0.5)]
    for pose in shuttle:
        planner._recent.append(pose)
        assert not planner._cycles() and not planner._hemmed_in()  # new poses so far
    planner._recent.append(shuttle[0].copy())  # the forward 0.5 m: back where it was
    assert not planner._cycles()  # once round: the map may show another way now
    for pose in shuttle[1:] + shuttle[:1]:  # round again
        planner._recent.append(pose.copy())
    assert planner._cycles() and not planner._hemmed_in()
    planner._recent.clear()
    # A drive that makes progress, one that turns in place, and the same place at another
    # heading (a turn on the way) do not cycle.
    for i in range(planner._recent.maxlen):
        planner._recent.append(pose_from_xyz_yaw(1.0 + 0.25 * max(0, i - 4), 0.0, 0.5, 45.0 * min(i, 4)))
        assert not planner._cycles()


def test_a_cycle_longer_than_the_progress_window_is_seen():
    """ROS map 2 (seed 0): the tour's first cluster alternated between two as the first
    leg's cost changed with the pose, and the robot's poses repeated every nine drive
    replans, one more than ``progress_steps``, the window the cycle check had.  A return to
    a pose of two of the last ``cycle_replans`` replans is a cycle; with the window at
    ``progress_steps`` (the mutation) the same drive never cycles."""
    import dataclasses

    period = 9
    loop = [pose_from_xyz_yaw(14.5 + 0.25 * math.cos(2 * math.pi * k / period),
                              13.7 + 0.25 * math.sin(2 * math.pi * k / period), 0.5, 40.0 * k)
            for k in range(period)]
    base = dataclasses.replace(Config().frontier_planner, cell=0.1)
    assert base.progress_steps < period <= base.cycle_replans // 2
    for window, expected in ((base.cycle_replans, True), (base.progress_steps, False)):
        planner = FrontierPlanner(dataclasses.replace(base, cycle_replans=window), corridor_tree(0.0), 1000)
        seen = []
        for i in range(2 * period + 1):
            planner._recent.append(loop[i % period].copy())
            seen.append(planner._cycles())
            assert not planner._hemmed_in()  # the loop spans five cells
        assert not any(seen[:-1])  # once round is no cycle
        assert seen[-1] is expected
    # The window is ``cycle_replans`` even where it is shorter than ``progress_steps``: a
    # loop of four poses comes back twice only within eight replans, beyond a window of four.
    planner = FrontierPlanner(dataclasses.replace(base, cycle_replans=4), corridor_tree(0.0), 1000)
    for i in range(9):
        planner._recent.append(loop[i % 4].copy())
    assert not planner._cycles()


def test_a_finer_tree_finds_the_way_out_that_the_overlap_pruning_cells_cut():
    """Intel seed 9 turned left and right in place for 400 steps in a corner: its way out
    needed a heading 13 degrees off those its 46-degree turns reach from there, and at the
    overlap pruning's cells (0.2 m, 30 degrees) the tree merged the poses from which a
    back-and-turn gets there.  Here: a round room 0.45 m in radius, the robot in its
    middle, and a corridor barely wider than the robot leaving it 2 degrees off the robot's
    heading.  No node of the tree gets closer to the corridor's far end; a finer tree (half
    the cells, a full turn deeper) does, and the robot follows it out.  The mutation (no
    finer tree, ``escape_nodes = 0``) stays in the room."""
    import dataclasses

    prims = differential_drive_primitives([-0.25, 0.0, 0.5], [-0.8, 0.0, 0.8], 1.0)
    root = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0)

    def room_planner(escape_nodes):
        tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=0.5)
        axis = np.array([math.cos(math.radians(2.0)), math.sin(math.radians(2.0)), 0.0])
        tsdf.mark_free(np.array([0.0, 0.0, 0.5]) + np.linspace(0.0, 3.0, 61)[:, None] * axis, 0.22)
        tsdf.mark_free(np.array([[0.0, 0.0, 0.5]]), 0.45)
        bounds = (np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 1.0]))
        pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
        tree = PrimitiveTree(Config().planner, prims, pred, 0.2, planar=True)
        config = dataclasses.replace(Config().frontier_planner, look_around=False, cell=0.1,
                                     escape_nodes=escape_nodes)
        return FrontierPlanner(config, tree, 1000)

    planner = room_planner(2000)
    nodes, _, _ = planner.tree.grow(root, planner.config.horizon + 8, 2000)
    assert np.linalg.norm(nodes[:, :2, 3], axis=1).max() <= 0.5 + 1e-9  # the trap at the pruning's cells
    end = drive(planner, root, 120)
    assert len(planner.ways_out) >= 1 and np.linalg.norm(end[:2, 3]) > 2.5  # down the corridor
    end = drive(room_planner(0), root, 120)
    assert np.linalg.norm(end[:2, 3]) <= 0.5 + 1e-9


def test_turns_in_place_reach_the_one_heading_a_narrow_neck_admits(monkeypatch):
    """Intel seed 2 stood for its last 1400 steps where only one heading let it move: 11
    left turns away, since 8 turns of 0.8 rad are 367 degrees, and the tree's 30-degree
    heading cells keep only the first of the headings 6.7 degrees apart.  Here the robot
    stands where only turns are admissible, and the one way on is a neck barely wider than
    the robot, 8 degrees off its heading, into a room.  Turns in place and a motion into
    the neck (4 turns and reversing, then 7 turns and reversing while turning) get it into
    the room; the mutation (no turning out) stays where it stands."""
    import dataclasses

    import volexplore.frontier as frontier
    prims = differential_drive_primitives([-0.25, 0.0, 0.5], [-0.8, 0.0, 0.8], 1.0)
    root = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0)

    def neck_planner():
        tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=0.5)
        axis = np.array([math.cos(math.radians(8.0)), math.sin(math.radians(8.0)), 0.0])
        tsdf.mark_free(np.array([0.0, 0.0, 0.5]) + np.linspace(0.0, 0.8, 17)[:, None] * axis, 0.22)
        tsdf.mark_free(np.array([[0.0, 0.0, 0.5]]), 0.24)
        tsdf.mark_free(np.array([0.0, 0.0, 0.5])[None] + 1.7 * axis[None], 1.0)
        bounds = (np.array([-4.0, -4.0, 0.0]), np.array([4.0, 4.0, 1.0]))
        pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
        tree = PrimitiveTree(Config().planner, prims, pred, 0.2, planar=True)
        return FrontierPlanner(dataclasses.replace(Config().frontier_planner, look_around=False, cell=0.1), tree, 1000)

    planner = neck_planner()
    nodes, _, _ = planner._finer.grow(root, planner.config.horizon + 8, 2000)
    assert np.allclose(nodes[:, :3, 3], root[:3, 3])  # only turns, even at the finer cells
    end = drive(planner, root, 60)
    assert np.linalg.norm(end[:2, 3]) > 1.0  # in the room
    monkeypatch.setattr(frontier.FrontierPlanner, "_turn_out", lambda self, root, dist: [])
    end = drive(neck_planner(), root, 60)
    assert np.linalg.norm(end[:2, 3]) < 1e-9


# ---------------------------------------------------------------- exploration
def small_room_run(kind: str, steps: int):
    """A generated 5 m x 5 m room with two round obstacles, the 2D scenes' settings."""
    scene = Scene.from_occupancy(random_circles_map(size=5.0, num_circles=2, seed=1), "room")
    config = config_from_dict({"planner": {"kind": kind}, "explore": {"max_steps": steps}},
                              base=load_config(vx.__path__[0] + "/../scenes/circles/explore.toml"))
    world = World(scene, config.seed)
    explorer = Explorer(world, config, bounds=exploration_bounds(config, world)[0])
    explorer.coverage = ObservableSet.compute(
        scene, start_xyz=explorer.T_world_body[:3, 3], robot_radius=config.robot.radius,
        max_range=config.sensor.max_range, voxel_size=config.map.voxel_size, bounds=explorer.bounds, seed=0)
    return explorer, explorer.run()


@pytest.mark.parametrize("kind, steps", [("frontier", 120), ("nbv", 30), ("mi_greedy", 30)])
def test_each_planner_explores_a_small_room(kind, steps):
    explorer, result = small_room_run(kind, steps)
    coverage = result.steps[-1].coverage
    assert coverage >= 0.9, (kind, coverage, result.stop_reason)
    # The same collision rule held: the plain rule of Sec. VI (the 2D default) keeps the
    # radius less half a voxel (it tests the voxel centres)
    assert min(s.clearance_m for s in result.steps) >= 0.2 - 0.5 * 0.05 - 1e-6
    # The global layer applies to the information planners only.
    assert explorer.agent.planner.uses_global_goals == (kind == "mi_greedy")
    assert (explorer.agent.global_goals is None) == (kind != "mi_greedy")
    if kind == "frontier":  # it ends by its own rule
        assert result.stop_reason in ("no frontier cluster left", "no reachable frontier cluster left")
    if kind == "mi_greedy":
        assert isinstance(explorer.agent.planner, TreePlanner)
        assert all(s.horizon == 1 for s in result.steps[1:] if s.planned)


def small_room_3d_run(kind: str, steps: int):
    """A generated 3 m x 3 m room in 3D (1.5 m walls, a crate, no ceiling), a small camera."""
    import open3d as o3d

    def box(lo, hi):
        b = o3d.geometry.TriangleMesh.create_box(*np.subtract(hi, lo))
        return b.translate(lo)

    mesh = box((0, 0, -0.1), (3, 3, 0))
    for lo, hi in [((0, -0.1, 0), (3, 0, 1.5)), ((0, 3, 0), (3, 3.1, 1.5)), ((-0.1, 0, 0), (0, 3, 1.5)),
                   ((3, 0, 0), (3.1, 3, 1.5)), ((1.8, 1.8, 0), (2.3, 2.3, 0.6))]:
        mesh += box(lo, hi)
    scene = Scene.from_mesh(mesh, "room3d")
    config = config_from_dict({"sensor": {"kind": "camera", "width": 160, "height": 120, "planning_scale": 0.25},
                               "planner": {"kind": kind, "horizon": 2, "max_horizon": 3},
                               "explore": {"max_steps": steps, "start": [0.8, 0.8, 0.6, 0.5]}})
    world = World(scene, config.seed)
    explorer = Explorer(world, config, bounds=exploration_bounds(config, world)[0])
    explorer.coverage = ObservableSet.compute(
        scene, start_xyz=explorer.T_world_body[:3, 3], robot_radius=config.robot.radius,
        max_range=config.sensor.max_range, voxel_size=config.map.voxel_size, bounds=explorer.bounds, seed=0)
    return explorer.run()


@pytest.mark.parametrize("kind", ["frontier", "nbv", "mi_greedy"])
def test_each_planner_explores_a_small_room_in_3d(kind):
    result = small_room_3d_run(kind, 50)
    assert result.steps[-1].coverage >= 0.9, (kind, result.steps[-1].coverage, result.stop_reason)
    assert result.steps[-1].path_length_m > 0.5  # it left the start after the look-around
    assert min(s.clearance_m for s in result.steps) >= 0.2 - 1e-6


def test_frontier_explores_the_hallway_past_its_shadow_edges(monkeypatch):
    """The hallway's corridor mouths leave long frontier clusters along the shadow edges of
    their corners, whose near end the robot reaches first.  A visit tries the part of a
    cluster around the robot only, so the robot drives on along the edge until it sees round
    the corner.  The mutation, a visit counted as a try at the whole cluster, gave up on the
    corridors at 58.9 % (the benchmark's figure before the change), at the 0.2 m cells of
    that time; at the 2D default since, 0.1 m, it still loses 15 points of coverage."""
    from volexplore.runner import run_exploration, scene_config

    def run(cell=None):
        d = scene_config("hallway", None).to_dict()
        d["planner"]["kind"] = "frontier"
        d["frontier_planner"]["cell"] = cell
        return run_exploration(Scene.load("hallway"), config_from_dict(d), scene_label="hallway", progress=False)

    out = run()
    assert out["coverage"] >= 0.95, out["stop_reason"]
    monkeypatch.setattr(FrontierPlanner, "_seen_from", lambda self, cell: np.ones(self.grid.shape, dtype=bool))
    assert run()["coverage"] < 0.85
    assert run(cell=0.2)["coverage"] < 0.7
