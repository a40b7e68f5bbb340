"""Frontier goals (volexplore.frontier): the wavefront and the step towards the nearest goal."""

import numpy as np
import pytest

import volexplore as vx
from volexplore.config import Config
from volexplore.frontier import FrontierPlanner, build_global_goals, wavefront
from volexplore.predictor import MeasurementPredictor
from volexplore.robot import T_BODY_CAMERA, differential_drive_primitives
from volexplore.se3 import pose_from_xyz_yaw


def test_wavefront_is_the_breadth_first_distance_through_free_cells():
    free = np.ones((5, 4, 1), dtype=bool)
    free[2, :3, 0] = False  # a wall with a gap at y = 3
    goal = np.zeros_like(free)
    goal[4, 0, 0] = True
    dist = wavefront(free, goal)
    assert dist[4, 0, 0] == 0 and dist[4, 3, 0] == 3
    assert dist[0, 0, 0] == 4 + 3 + 3  # around the wall through the gap: 3 up, 4 across, 3 down
    assert np.isinf(dist[2, 0, 0])  # a wall cell is never reached


def test_the_drive_prefers_a_node_nearer_the_goal_to_a_turn_that_faces_it():
    """``WavefrontGrid.nearest_node``: the heading only orders equally near nodes.  A turn
    in place that faces the goal must not beat a node one cell nearer that faces away (a
    robot that reversed into a spot turned to face a way it could not drive, and back,
    for 900 steps on Intel seed 2)."""
    from volexplore.frontier import WavefrontGrid

    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3, slice_height=0.5)
    bounds = (np.array([0.0, 0.0, 0.0]), np.array([4.0, 4.0, 1.0]))
    pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
    grid = WavefrontGrid(pred, 0.2, 0.2, planar=True)
    goal = np.zeros(grid.shape, dtype=bool)
    goal[18, 10, 0] = True  # at x = 3.7 m, y = 2.1 m
    dist = wavefront(np.ones(grid.shape, dtype=bool), goal)
    root = pose_from_xyz_yaw(1.1, 2.1, 0.5, np.pi / 2)  # cell (5, 10), facing +y
    turned = pose_from_xyz_yaw(1.1, 2.1, 0.5, 0.0)  # the same cell, facing the goal
    nearer = pose_from_xyz_yaw(1.3, 2.1, 0.5, np.pi)  # one cell nearer, facing away
    poses = np.stack([root, turned, nearer])
    assert dist[5, 10, 0] == 13 and dist[6, 10, 0] == 12
    assert grid.nearest_node(poses, dist, leave_root=True) == 2
    # Equally near: the one facing the goal.
    level = pose_from_xyz_yaw(1.1, 2.1, 0.5, np.pi)
    assert grid.nearest_node(np.stack([root, level, turned]), dist, leave_root=True) == 2


def _wedge_layer(config=None):
    """The scene of the first global-layer test: a seen wedge ahead (+x) of a robot at the
    origin, unseen space 2 m out; the robot faces away from it.  ``config``: the layer's
    (default: the library's)."""
    row = vx.RowSensor(121, 120.0, min_range=0.1, max_range=2.0)
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3, slice_height=0.5)
    T_body = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0)
    tsdf.integrate(np.full(row.shape, np.inf, np.float32), row, T_body @ T_BODY_CAMERA)
    tsdf.mark_free(T_body[:3, 3][None], 0.3)
    bounds = (np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 1.0]))
    pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
    prims = differential_drive_primitives([0.0, 0.5], [-0.8, 0.0, 0.8], 1.0)
    return build_global_goals(config or Config(), pred, prims, planar=True), pose_from_xyz_yaw(0.0, 0.0, 0.5, np.pi)


def test_global_layer_turns_the_robot_towards_the_frontier_behind_it():
    """Free space ahead (+x) ends 2 m out in unseen space; the robot faces away (-x) and
    its short tree cannot see the frontier: the global layer's step turns it, its goal is
    the cluster ahead with viewpoints within ``reach`` of it, and once the cluster has had
    its tries there is no cluster left."""
    goals, facing_away = _wedge_layer()
    config = Config()
    plan = goals.plan(facing_away)
    assert plan.first_step is not None and plan.stop_reason == ""
    # It cannot drive forward into unknown space: it turns.
    assert plan.first_step.omega[2] != 0.0
    # The goal: the cluster that reaches 2 m ahead (the seen wedge's edge), and viewpoints
    # within reach of its cells.
    view = goals.goal
    assert len(view.frontiers) > 0 and view.frontiers[:, 0].max() > 1.5
    assert len(view.target) > 0 and view.target[:, 0].max() > 1.5
    reach = config.frontier_planner.reach + goals.grid.cell
    gap = np.abs(view.viewpoints[:, None, :2] - view.target[None, :, :2]).max(axis=2).min(axis=1)
    assert len(view.viewpoints) > 0 and np.all(gap <= reach + 1e-9)
    # Every cluster tried max_tries times: none is left, and the give-up says why.
    goals.interrupt()  # a look-around under way is void
    goals.tries[:] = config.frontier_planner.max_tries
    assert goals.plan(facing_away).stop_reason == "no frontier cluster left"
    goals.tries[:] = 0
    goals._tried(np.ones(goals.grid.shape, dtype=bool), "a reason")
    assert goals.given_up == []  # one try is not a give-up
    for _ in range(config.frontier_planner.max_tries - 1):
        goals._tried(np.ones(goals.grid.shape, dtype=bool), "a reason")
    assert goals.given_up == [(int(np.prod(goals.grid.shape)), "a reason")]


@pytest.mark.parametrize("scene_name, steps", [("furnished", 45), ("circles", 60)])
def test_the_kept_answers_of_the_global_layer_are_those_of_the_whole_map(scene_name, steps):
    """``WavefrontGrid.free_centres`` keeps its answers and asks again only the cells near the
    blocks changed since (``GaussianTSDF.changed_blocks``) and near the robot's old and new
    positions, and ``GaussianTSDF.frontiers`` scans again only the changed blocks and their
    neighbours, and ``FrontierPlanner._reveals`` (the small-cluster tier's look-around gains)
    asks again only the cells within the sensor's range of the changed blocks, and
    ``FrontierPlanner._sees`` (the viewpoint test's counts) asks again only where a changed
    block meets the box of its targets and cells: at every step of a 3D and a 2D
    exploration, the same cells as a new grid that asks every cell, the same frontier voxels
    as a scan of the whole map, the same gains as asking each cell anew (a fixed sample of
    cells), and the same counts as the ray cast asked anew (two fixed target sets, one far
    from the robot's changes, one in the middle of them); the grid asks far fewer cells, in
    2D the gains are asked again for fewer cells than the sample holds, and the counts of
    the far set are asked again for fewer."""
    from volexplore.config import config_from_dict
    from volexplore.explorer import Explorer
    from volexplore.frontier import WavefrontGrid
    from volexplore.world import World

    config = config_from_dict({"explore": {"max_steps": steps}})
    explorer = Explorer(World(vx.Scene.load(scene_name), 0), config)
    goals = explorer.agent.global_goals
    grid = goals.grid
    asked, regained = [], []
    real = grid.predictor.known_free
    sample = np.random.default_rng(0).integers(0, grid.shape, size=(24 if grid.planar else 6, 3))
    gain = goals.look_around_gain
    rng = np.random.default_rng(1)
    lo, hi = grid.predictor.lo, grid.predictor.hi
    middle = (lo + hi) / 2
    target_sets = [middle + rng.uniform(-0.5, 0.5, (40, 3)) * (hi - lo) / 2,  # around the middle
                   np.array(hi) - rng.uniform(0.0, 0.2, (40, 3)) * (hi - lo)]  # at a corner of the bounds
    if grid.planar:
        for t in target_sets:
            t[:, 2] = middle[2]
    every = np.argwhere(np.ones(grid.shape, dtype=bool))
    corner = every[np.all((grid.centres(every) >= np.array(hi) - 0.3 * (hi - lo))[:, :2], axis=1)]
    sight_cells = [every[::max(1, len(every) // 300)], corner[::max(1, len(corner) // 100)]]
    counted = []
    here = type("Here", (), {})()

    def on_step(rec, plan, depth):
        grid.predictor.refresh()
        counting = lambda pts, *a, **k: (asked.append(len(pts)), real(pts, *a, **k))[1]
        grid.predictor.known_free = counting
        kept = grid.free_centres(rec.T_world_body)
        del grid.predictor.known_free
        fresh = WavefrontGrid(grid.predictor, grid.cell, grid.clearance, grid.planar).free_centres(rec.T_world_body)
        assert np.array_equal(kept, fresh), rec.step
        checked.append(int(fresh.sum()))
        tsdf, lo, hi = grid.predictor.tsdf, grid.predictor.lo, grid.predictor.hi
        assert np.array_equal(tsdf.frontiers(lo, hi), tsdf.frontiers(lo, hi, rescan=True)), rec.step
        z = rec.T_world_body[2, 3]
        goals.look_around_gain = lambda cells, z: (regained.append(len(cells)), gain(cells, z))[1]
        kept_gains = goals._reveals(sample, z)
        del goals.look_around_gain
        assert np.array_equal(kept_gains, gain(sample, z)), rec.step
        here.root = rec.T_world_body
        real_targets = goals.predictor.visible_targets
        for k, targets in enumerate(target_sets):
            goals.predictor.visible_targets = lambda o, t: (counted.append((k, len(o))), real_targets(o, t))[1]
            kept_counts = goals._sees(sight_cells[k], targets, here)
            del goals.predictor.visible_targets
            origins = grid.centres(sight_cells[k])
            if grid.planar:
                origins[:, 2] = z
            assert np.array_equal(kept_counts, real_targets(origins, targets)), (rec.step, k)

    checked = []
    explorer.run(on_step)
    assert len(checked) == steps + 1 and checked[-1] > checked[0] > 0  # the free cells grew
    assert np.median(asked[1:]) < 0.5 * np.prod(grid.shape)
    if grid.planar:  # (the furnished rooms lie within the sensor's range of every change)
        assert sum(regained) < 0.9 * len(sample) * (steps + 1)
    far = sum(n for k, n in counted if k == 1)
    assert far < 0.9 * len(sight_cells[1]) * (steps + 1)  # the far set's counts were kept


def test_a_change_in_the_next_block_reaches_a_cells_answer():
    """The margin of ``WavefrontGrid.free_centres``' kept answers: a cell whose ball of known
    free voxels reaches 0.21 m into the next block of the map, more than a cell (0.2 m) from its
    centre, is free; once a voxel there lies on a surface (a change of that block alone:
    ``mu + e`` 0.21 m, less than the strict rule's need of 0.219 m), it is not, and the kept
    answers say so (the test fails with the margin cut to nothing)."""
    from volexplore.frontier import WavefrontGrid

    tsdf = vx.GaussianTSDF(0.05)
    vs = 0.05
    c = np.array([1.39, 1.39, 1.39])  # a cell centre of the grid below, 0.21 m from block x = 4 (x >= 1.6)
    g = np.stack(np.meshgrid(*(np.arange(-7, 8),) * 3, indexing="ij"), -1).reshape(-1, 3) * vs + np.round(c / vs) * vs
    tsdf.mark_free(g[np.linalg.norm(g - c, axis=1) <= 0.3], 0.01)  # every voxel within reach: seen free
    pred = MeasurementPredictor(tsdf, vx.RowSensor(10, 60.0), sigma0=1.0, bounds=(np.full(3, 0.09), np.full(3, 2.49)))
    grid = WavefrontGrid(pred, 0.2, 0.2, planar=False)
    far = pose_from_xyz_yaw(0.2, 0.2, 0.2, 0.0)  # the robot stands far away
    cell = tuple(grid.cells(c[None])[0])
    assert np.allclose(grid.centres(np.array([cell]))[0], c)
    assert grid.free_centres(far)[cell]
    version = tsdf.version
    w = np.array([[32, 28, 28]])  # the voxel at (1.60, 1.40, 1.40): e = 0.2105 m, in block (4, 3, 3)
    buf = tsdf._allocate(w // 8)  # a change of that block (every change goes through _allocate)
    mean, _, state = tsdf._buffers()
    flat, _ = tsdf._flat_indices(w)
    mean[flat], state[flat] = 0.0, vx.VoxelState.TSDF
    assert buf.shape == (1,) and np.array_equal(tsdf.changed_blocks(version), [[4, 3, 3]])
    pred.refresh()
    assert not WavefrontGrid(pred, 0.2, 0.2, planar=False).free_centres(far)[cell]
    assert not grid.free_centres(far)[cell]


def test_the_global_layer_ends_a_run_when_no_cluster_is_left():
    """A closed 2D room explored with the library defaults ends by itself ("no frontier
    cluster left") well before its budget; with the global layer off (the paper's planner
    alone, as ``volexplore reproduce`` runs it) the same room runs on to the patience rule
    or the budget."""
    from volexplore.config import config_from_dict
    from volexplore.explorer import Explorer
    from volexplore.world import World

    scene = vx.Scene.load("circles")
    config = config_from_dict({"explore": {"max_steps": 300}})
    result = Explorer(World(scene, 0), config).run()
    assert result.stop_reason == "no frontier cluster left", result.stop_reason
    assert len(result.steps) < 300
    paper = config_from_dict({"explore": {"max_steps": len(result.steps) + 20}, "frontier": {"enabled": False}})
    alone = Explorer(World(scene, 0), paper).run()
    assert alone.stop_reason != "no frontier cluster left"
    assert len(alone.steps) > len(result.steps)


def test_agent_calls_a_map_that_stopped_growing_stalled():
    import numpy as np

    from volexplore.agent import Agent
    from volexplore.config import Config
    from volexplore.sensors import build_sensor

    config = Config()
    agent = Agent(config, build_sensor(config.sensor, planar=True), (np.zeros(3), np.full(3, 10.0)), planar=True,
                  slice_height=0.5)
    f = config.frontier
    agent.seen_cells = [1000 + 100 * k for k in range(f.stall_steps + 1)]  # growing
    assert not agent.stalled()
    agent.seen_cells = [100_000 + k for k in range(f.stall_steps + 1)]  # flat
    assert agent.stalled()
    agent.seen_cells = agent.seen_cells[: f.stall_steps]  # too short to tell
    assert not agent.stalled()

def test_open_tour_visits_the_far_side_first_when_that_is_shorter():
    """The global tour (issue 11, after FUEL): the robot at 0 on a line, clusters at -2, +1,
    +5, +6.  Nearest first goes +1, -2, +5, +6 (1 + 3 + 7 + 1 = 12); the tour goes -2 first
    (2 + 3 + 4 + 1 = 10).  On random symmetric costs it is never longer than the
    nearest-neighbour tour and is the brute-force optimum on most small instances."""
    import itertools

    from volexplore.frontier import open_tour

    x = np.array([0.0, -2.0, 1.0, 5.0, 6.0])
    cost = np.abs(x[:, None] - x[None, :])
    assert open_tour(cost) == [1, 2, 3, 4]

    def length(order, c):
        stops = [0] + list(order)
        return sum(c[a, b] for a, b in zip(stops, stops[1:]))

    rng = np.random.default_rng(0)
    optimal = 0
    for _ in range(200):
        n = int(rng.integers(2, 7))
        pts = rng.uniform(0, 10, size=(n + 1, 2))
        c = np.linalg.norm(pts[:, None] - pts[None, :], axis=-1)
        c[0, 1:] += rng.uniform(0, 3, size=n)  # the first leg's turn: asymmetric
        order = open_tour(c)
        assert sorted(order) == list(range(1, n + 1))
        nn, left = [0], set(range(1, n + 1))
        while left:
            k = min(left, key=lambda j: (c[nn[-1], j], j))
            nn.append(k)
            left.remove(k)
        assert length(order, c) <= length(nn[1:], c) + 1e-9
        best = min(length(p, c) for p in itertools.permutations(range(1, n + 1)))
        optimal += abs(length(order, c) - best) < 1e-9
    assert optimal >= 180


def test_ways_closed_by_stalled_drives_reopen_when_nothing_is_reachable():
    """Cells a stalled drive closed were closed from elsewhere: where no cluster is reachable
    without them, the global layer reopens them (a narrow door may be the only way out)."""
    goals, _ = _wedge_layer()
    inside = pose_from_xyz_yaw(1.2, 0.0, 0.5, np.pi)  # in the wedge, no frontier within reach
    robot_cell = goals.grid.cells(inside[:3, 3])
    only_here = np.zeros(goals.grid.shape, dtype=bool)
    only_here[tuple(robot_cell.T)] = True
    goals.grid.tree_cells = lambda node_poses, parent=None: only_here.copy()  # the tree links nothing
    plan = goals.plan(inside)  # nothing closed: a drive
    assert plan.first_step is not None and goals.reopened == 0
    goals._closed[:] = True  # every way closed: nothing reachable from the robot's cell
    goals._closed[tuple(robot_cell.T)] = False
    plan = goals.plan(inside)
    assert plan.first_step is not None and plan.first_step.length + abs(plan.first_step.omega[2]) > 0
    assert goals.reopened == 1 and not goals._closed.any()


def _agent_with_no_reachable_cluster(**frontier):
    """A 2D agent (``frontier`` settings over the defaults) whose tree promises plenty and
    steps by a turn in place, whose global layer finds clusters but none reachable, and
    whose map has stopped growing: (agent, its pose, the turn)."""
    from dataclasses import replace

    from volexplore.agent import Agent
    from volexplore.config import config_from_dict

    config = config_from_dict({"frontier": frontier}).for_mode(planar=True)
    row = vx.RowSensor(121, 120.0, min_range=0.1, max_range=2.0)
    bounds = (np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 1.0]))
    agent = Agent(config, row, bounds, planar=True, slice_height=0.5)
    T = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0)
    agent.start(T)
    agent.integrate(np.full(row.shape, np.inf, np.float32), T @ T_BODY_CAMERA)
    turn = agent.primitives[0]
    real = agent.planner.plan(T)
    tree_step = replace(real, first_step=turn, best_value=1e6)  # the tree promises plenty
    unreachable = replace(real, first_step=None, stop_reason="no reachable frontier cluster left")
    agent.planner.plan = lambda pose: tree_step
    agent.global_goals.plan = lambda pose: unreachable
    agent.seen_cells = [1000] * 20  # the map has stopped growing
    return agent, T, turn


def test_the_run_ends_when_no_cluster_is_reachable_and_the_map_stops_growing():
    """A run never spends its budget on tree steps that add nothing: clusters are left but
    none is reachable, and the map has stopped growing, for ``frontier.unreachable_steps``
    steps in a row: the agent stops and says why."""
    agent, T, turn = _agent_with_no_reachable_cluster(unreachable_steps=3)
    decisions, counts = [], []
    for _ in range(3):
        decisions.append(agent.next_motion(T))
        counts.append(agent.unreachable_steps)  # what the recording's metrics/unreachable_steps shows
    assert [d.primitive for d in decisions[:2]] == [turn, turn]  # the tree's step meanwhile
    assert counts == [1, 2, 3]
    assert decisions[2].primitive is None
    assert decisions[2].stop_reason == ("no reachable frontier cluster left, and the map did not grow in 3 steps")
    agent.seen_cells.append(2000)  # the map grows again: the count starts over
    assert agent.next_motion(T).primitive is turn and agent.unreachable_steps == 0


def test_the_run_ends_when_the_robot_stands_still_with_no_cluster_reachable():
    """``frontier.standstill_steps``: clusters are left but none is reachable, the map has
    stopped growing, and the tree's steps only turn the robot in place (the Intel map, seed
    0, with the ray-cast viewpoints before their fallback: left and right from step 1690 to
    the budget's end).  After that many steps in a row the agent stops and says why; while
    the robot still moves, or the map grows, the tree's steps go on (the count starts over)."""
    from volexplore.config import config_from_dict

    agent, T, turn = _agent_with_no_reachable_cluster(standstill_steps=3)
    assert agent.config.frontier.unreachable_steps == 300  # the 2D default, beyond this test's steps
    # The robot moves on each step (a new position each time): the tree's steps go on.
    moving = [agent.next_motion(pose_from_xyz_yaw(0.1 * k, 0.0, 0.5, 0.0)).primitive for k in range(6)]
    assert moving == [turn] * 6
    # It stands still (turns in place only): the third such step in a row ends the run.
    still = [agent.next_motion(pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.4 * k)) for k in range(3)]
    assert [d.primitive for d in still[:2]] == [turn, turn]
    assert still[2].primitive is None
    assert still[2].stop_reason == ("the robot stood still for 3 steps with no reachable frontier cluster, "
                                    "and the map did not grow")
    agent.seen_cells.append(2000)  # the map grows again: the count starts over
    assert agent.next_motion(T).primitive is turn
    agent.seen_cells.extend([2000] * 20)
    assert [agent.next_motion(T).primitive for _ in range(2)] == [turn, turn]
    assert agent.next_motion(T).primitive is None
    # Off (None): the turns go on.
    agent.config = config_from_dict({"frontier": {"standstill_steps": None}}).for_mode(planar=True)
    assert [agent.next_motion(T).primitive for _ in range(5)] == [turn] * 5
    assert config_from_dict({}).frontier.standstill_steps == 100  # the library's default


def test_the_small_cluster_tier_and_the_unreachable_stop_are_the_2d_global_layers_defaults():
    """``frontier.min_reveal`` 1 m^2 and ``frontier.unreachable_steps`` 300 in 2D (ROS map 2
    seed 1 drove to its budget without them), off in 3D; the ``frontier`` baseline keeps
    Yamauchi's tiers (no small clusters) in both modes."""
    from volexplore.config import config_from_dict, mode_default
    from volexplore.planners import build_planner

    goals, _ = _wedge_layer()
    assert goals.min_reveal == 1.0
    assert mode_default(Config().frontier.unreachable_steps, "frontier.unreachable_steps", True) == 300
    assert mode_default(Config().frontier.min_reveal, "frontier.min_reveal", False) == 0.0
    assert mode_default(Config().frontier.unreachable_steps, "frontier.unreachable_steps", False) is None
    baseline = build_planner(config_from_dict({"planner": {"kind": "frontier"}}).for_mode(planar=True),
                             goals.predictor, goals.primitives, planar=True)
    assert baseline.min_reveal == 0.0


def test_a_small_cluster_is_a_goal_only_where_its_look_around_reveals_enough():
    """``frontier.min_reveal``: once no cluster of ``min_cluster`` voxels is left, a
    smaller one is a goal where the look-around on arrival would reveal ``min_reveal`` m^2
    of unseen space (Intel seed 2 left the south-east room unexplored: the door, seen only
    at a grazing angle, left a cluster of 9 voxels).  The wedge's cluster, made "small" by a
    large ``min_cluster``, reveals the unseen space beyond it: it is a goal at 1 m^2, and none
    (the run is over) at 0 (never) or above what it reveals.  The area is the
    volumetric gain of the best heading, checked against a count by hand of the unseen
    lattice voxels in that heading's field of view (nothing occludes in the wedge)."""
    import math

    from volexplore.config import config_from_dict
    from volexplore.frontier import Replan

    def layer(min_reveal):
        return _wedge_layer(config_from_dict({"frontier_planner": {"min_cluster": 10_000},
                                              "frontier": {"min_reveal": min_reveal}}))

    goals, facing_away = layer(1.0)
    plan = goals.plan(facing_away)
    assert plan.first_step is not None and plan.stop_reason == ""
    assert len(goals.goal.target) > 0 and goals.goal.target[:, 0].max() > 1.5  # the wedge's far edge
    for off in (0.0, 1e4):  # never (3D's default), and above what it reveals
        goals, facing_away = layer(off)
        assert goals.plan(facing_away).stop_reason == "no frontier cluster left", off

    # The revealed area, by hand: the best of the look-around's headings at the viewpoint.
    goals, facing_away = layer(1.0)
    cell = goals.grid.cells(np.array([1.85, 0.05, 0.5]))[0]  # a viewpoint cell by the wedge's edge
    goal = np.zeros(goals.grid.shape, dtype=bool)
    goal[tuple(cell)] = True
    from_robot = np.where(goal, 0.0, np.inf)
    here = Replan(facing_away, facing_away[None], np.array([-1]), np.array([-1]), goal, goal, from_robot, cell,
                  goal, goal, 0.0)
    revealed = goals._reveals(cell[None], 0.5)[0]
    sensor = goals.predictor.sensor
    vs = goals.predictor.tsdf.voxel_size
    centre = goals.grid.centres(cell[None])[0]
    lo, hi = goals.predictor.lo, goals.predictor.hi
    ii, jj = np.meshgrid(np.arange(math.ceil(lo[0] / vs), math.floor(hi[0] / vs) + 1),
                         np.arange(math.ceil(lo[1] / vs), math.floor(hi[1] / vs) + 1), indexing="ij")
    keep = (ii % 2 == 0) & (jj % 2 == 0)  # the lattice of the 0.1 m wavefront cells
    pts = np.stack([ii[keep] * vs, jj[keep] * vs, np.full(keep.sum(), round(0.5 / vs) * vs)], axis=1)
    _, _, state = goals.predictor.tsdf.query(pts)
    unseen = pts[state == 0]
    best = 0.0
    for k in range(8):
        yaw = k * 2.0 * math.pi / 8
        rel = unseen[:, :2] - centre[:2]
        depth = rel @ [math.cos(yaw), math.sin(yaw)]
        side = rel @ [-math.sin(yaw), math.cos(yaw)]
        inside = (depth >= sensor.min_range) & (depth <= sensor.max_range) \
            & (np.abs(np.arctan2(side, depth)) <= math.radians(sensor.hfov_deg) / 2)
        best = max(best, inside.sum() * 4 * vs ** 2)  # each lattice voxel stands for 2 x 2
    assert best > 1.0
    assert abs(revealed - best) <= 0.03 * best, (revealed, best)


def test_the_global_layers_mode_defaults_the_goal_order_viewpoints_and_least_cluster():
    """``frontier.order`` unset: the 2D slice takes the tour, 3D the nearest cluster (the
    measurements in MODE_DEFAULTS); a value given is kept in either mode."""
    from volexplore.config import config_from_dict

    assert Config().frontier.order is None
    assert Config().for_mode(planar=True).frontier.order == "tour"
    assert Config().for_mode(planar=False).frontier.order == "nearest"
    given = config_from_dict({"frontier": {"order": "nearest"}})
    assert given.for_mode(planar=True).frontier.order == "nearest"
    goals, _ = _wedge_layer()  # a 2D layer built from the library's config
    assert goals.order == "tour"
    # The viewpoints' ray cast likewise: off in 2D, on in 3D.
    assert Config().for_mode(planar=True).frontier.ray_cast_viewpoints is False
    assert Config().for_mode(planar=False).frontier.ray_cast_viewpoints is True
    assert goals.ray_cast_viewpoints is False
    # The viewpoints within the sensor's range for clusters the robot cannot reach: off in 2D.
    assert Config().for_mode(planar=True).frontier.range_viewpoints is False
    assert Config().for_mode(planar=False).frontier.range_viewpoints is True
    assert goals.range_viewpoints is False
    # The least cluster that is a goal: 10 cells in 2D, 100 voxels in 3D; a value given is kept.
    assert Config().frontier_planner.min_cluster is None
    assert Config().for_mode(planar=True).frontier_planner.min_cluster == 10
    assert Config().for_mode(planar=False).frontier_planner.min_cluster == 100
    assert goals.min_cluster == 10
    given = config_from_dict({"frontier_planner": {"min_cluster": 7}})
    assert given.for_mode(planar=False).frontier_planner.min_cluster == 7
    _, agent = _agent_3d()
    assert agent.global_goals.min_cluster == 100


def _agent_3d(**frontier):
    """A 3D agent of the library's defaults with ``frontier`` settings over them, in a 10 m box
    (for stand-ins of its tree and global layer): (config, agent)."""
    import dataclasses

    from volexplore.agent import Agent
    from volexplore.sensors import build_sensor

    config = Config().for_mode(planar=False)
    config = dataclasses.replace(config, frontier=dataclasses.replace(config.frontier, **frontier))
    return config, Agent(config, build_sensor(config.sensor, planar=False), (np.zeros(3), np.full(3, 10.0)),
                         planar=False)


def test_a_stall_holds_the_global_layer_until_its_visit_ends():
    """``frontier.hold_visit`` (the 3D default): a stall hands the global layer the motion,
    and its own drive makes the map grow again; the hand-over holds until the global layer
    counts a try (its visit ended), then the tree chooses again.  Without the hold the tree
    takes the motion back as soon as the map grows (the office, seed 0: nine hand-overs of
    1-29 steps each between steps 107 and 406).  While the global layer holds the motion the
    tree is not asked (its plan would be discarded).  The tree and the global layer are
    stand-ins here."""
    import math

    from volexplore.planner import Plan

    def plan_with(step, value):
        return Plan(step, value, np.eye(4)[None], np.eye(4)[None], np.array([-1]), np.zeros(1), 3, 0, 0.0, 0.0, 1,
                    np.array([-1]))

    class GlobalLayer:  # counts a try at the given calls (the visit ends there)
        def __init__(self, ends_at):
            self.visits, self.calls, self.ends_at, self.goal = 0, 0, ends_at, None

        def plan(self, T):
            self.calls += 1
            if self.calls in self.ends_at:
                self.visits += 1
            return plan_with("global", 10.0)

        def interrupt(self):
            pass

    def run(hold, growth):
        config, agent = _agent_3d(hold_visit=hold)
        asked = []  # the steps at which the tree was asked for a plan
        agent.planner.plan = lambda T: asked.append(len(chosen)) or plan_with("tree", 1e4)  # never "little"
        agent.global_goals = GlobalLayer(ends_at={4})
        chosen = []
        agent.seen_cells = [100_000] * (config.frontier.stall_steps + 1)  # flat: stalled
        for grows in growth:
            if grows:  # the map grew by 1 % since stall_steps integrations ago: not stalled
                agent.seen_cells.append(agent.seen_cells[-1 - config.frontier.stall_steps] + 1000)
            decision = agent.next_motion(np.eye(4))
            chosen.append(decision.primitive)
            if decision.primitive == "global" and asked[-1:] != [len(chosen) - 1]:
                assert math.isnan(decision.plan.best_value)  # held: the global layer's plan, no information value
        return chosen, asked

    growth = [False, True, True, True, True, True]
    # a try at the global layer's fourth call; while it holds the motion the tree is not asked
    assert run(True, growth) == (["global", "global", "global", "global", "tree", "tree"], [0, 4, 5])
    assert run(False, growth) == (["global", "tree", "tree", "tree", "tree", "tree"], [0, 1, 2, 3, 4, 5])
    assert run(None, growth) == run(True, growth)  # the 3D default


def _walled_map(slice_height=0.5):
    """Seen free space round the origin (radius 0.6 m) and a wall across x = 0.4 m (TSDF
    voxels behind a surface, mean -1 cm) from y = -1.5 to 1.5 m; 2D where ``slice_height``
    is a number, else 3D (the wall from z = 0.25 to 0.55 m)."""
    from test_baselines import slice_map

    return slice_map(0.6, slice_height, [0.5] if slice_height is not None else np.arange(5, 12) * 0.05)


def _walled_layer(tsdf, **frontier):
    """The global layer with the ray-cast viewpoint test over ``tsdf`` (2D, a 16-ray row
    sensor; ``frontier`` settings added), and one replan of it from (-0.3, 0) m facing +x with
    no tree (the wavefront over the known-free cell centres): (config, predictor, primitives,
    global layer, replan)."""
    from volexplore.config import config_from_dict

    config = config_from_dict({"frontier": {"ray_cast_viewpoints": True, **frontier}})
    return (config, *_layer(tsdf, config, (-0.3, 0.0)))


def _layer(tsdf, config, xy):
    """The global layer of ``config`` over the 2D map ``tsdf`` (a 16-ray row sensor, bounds
    +-3 m) and one replan of it from ``xy`` facing +x with no tree (the wavefront over the
    known-free cell centres): (predictor, primitives, global layer, replan)."""
    from volexplore.frontier import Replan

    bounds = (np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 1.0]))
    pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
    prims = differential_drive_primitives([0.0, 0.5], [-0.8, 0.0, 0.8], 1.0)
    goals = build_global_goals(config, pred, prims, planar=True)
    robot = pose_from_xyz_yaw(*xy, 0.5, 0.0)
    free = goals.grid.free_centres(robot)
    start = np.zeros(goals.grid.shape, dtype=bool)
    cell = goals.grid.cells(robot[:3, 3])[0]
    start[tuple(cell)] = True
    here = Replan(robot, robot[None], np.array([-1]), np.array([-1]), free, free, wavefront(free, start), cell,
                  start, start, 0.0)
    return pred, prims, goals, here


def test_a_viewpoint_sees_the_voxels_in_range_and_view_that_no_surface_hides():
    """``MeasurementPredictor.visible_targets`` (the global layer's viewpoint test): a level
    turn in place at the origin sees a voxel at a horizontal distance within the sensor's
    range, inside its vertical half field of view (3D) and with no occupied voxel on the line
    of sight; unknown voxels do not hide (NBVP's and FUEL's rule).  Counted by hand."""
    bounds = (np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 1.0]))
    origin = np.array([[0.0, 0.0, 0.5]])
    # 2D: the row sensor's 0.12-1.02 m.
    pred = MeasurementPredictor(_walled_map(), vx.RowSensor(9, 80.0, 0.12, 1.02), sigma0=1.0, bounds=bounds)
    seen = [[0.2, 0.0, 0.5], [0.0, -0.3, 0.5], [-0.9, 0.0, 0.5],  # in range, free or unknown on the way
            [0.4, 0.0, 0.5]]  # the wall's own voxel (it hides what lies behind it)
    hidden = [[0.6, 0.0, 0.5], [0.9, 0.3, 0.5]]  # behind the wall
    out_of_range = [[0.1, 0.0, 0.5], [0.0, 1.1, 0.5]]
    targets = np.array(seen + hidden + out_of_range)
    assert pred.visible_targets(origin, targets)[0] == len(seen)
    near = MeasurementPredictor(pred.tsdf, vx.RowSensor(9, 80.0, 0.12, 0.5), sigma0=1.0, bounds=bounds)
    assert near.visible_targets(origin, targets)[0] == 3  # a 0.5 m range: the wall at 0.4 m, and 0.2, 0.3
    # From beyond the wall's end (y = 2 m) the voxel behind it is in sight.
    assert pred.visible_targets(np.array([[0.6, 2.0, 0.5]]), np.array([[0.6, 1.6, 0.5]]))[0] == 1
    # 3D: a camera of 45 degrees vertical field of view (tan 22.5 deg = 0.414), 0.12-1.02 m.
    camera = vx.PinholeCamera.from_fov(64, 48, 58.0, 45.0, min_range=0.12, max_range=1.02)
    pred = MeasurementPredictor(_walled_map(None), camera, sigma0=1.0, bounds=bounds)
    targets = np.array([[-0.5, 0.0, 0.7],    # 0.2 m up at 0.5 m: inside (0.207 m allowed)
                        [-0.5, 0.0, 0.75],   # 0.25 m up: above the field of view
                        [0.6, 0.0, 0.5],     # behind the wall
                        [1.0, 0.0, 0.9],     # 0.4 m up at 1 m, over the wall (z 0.66 at x 0.4, top 0.575)
                        [0.0, 0.7, 0.3]])    # 0.2 m down at 0.7 m: inside
    assert pred.visible_targets(origin, targets)[0] == 3
    # Target by target (after a look-around, the global layer's dormant voxels): the same rule.
    assert pred.targets_in_sight(origin[0], targets).tolist() == [True, False, False, True, True]


def test_a_cluster_that_no_viewpoint_sees_is_given_up_on_at_once():
    """FUEL's viewpoint test (``frontier.ray_cast_viewpoints``): unseen voxels just behind
    the wall (x = 0.45 m) are within the sight footprint of the known-free cells in front of
    it, but every line of sight from there crosses the wall.  With the test the cluster has
    no viewpoint and is given up on at once, with its reason; without it the cells in front
    of the wall are its goal.  Unseen voxels beyond the free disc's rim in -x are seen from
    the cells beside them: their goal is those cells."""
    from volexplore.config import config_from_dict

    config, pred, prims, goals, here = _walled_layer(_walled_map())
    grid, free, from_robot = goals.grid, here.free, here.from_robot

    def cluster(points):
        voxels = np.array(points, dtype=np.float64)
        cells = grid.cells(voxels)
        mask = np.zeros(grid.shape, dtype=bool)
        mask[tuple(cells.T)] = True
        return cells, voxels, grid.within(mask, goals._sight) & free

    behind = [[0.45, y * 0.05, 0.5] for y in range(-10, 11)]
    cells, voxels, footprint = cluster(behind)
    assert np.isfinite(from_robot[footprint]).any()  # reachable cells in its sight footprint
    assert goals._seeing(footprint, voxels, here) is None
    plan, tried = goals._visit_nearest([(cells, voxels)], here)
    assert plan is None and tried
    assert goals.given_up == [(len(np.unique(cells, axis=0)), "no viewpoint sees it (ray cast through the map)")]
    assert (goals.tries[tuple(cells.T)] >= config.frontier_planner.max_tries).all()
    # Without the test the cells in front of the wall are its goal: headed for (this replan has
    # no tree to drive by, so the drive counts one try, no give-up).
    plain = build_global_goals(config_from_dict({"frontier": {"ray_cast_viewpoints": False}}), pred, prims,
                               planar=True)
    plan, tried = plain._visit_nearest([(cells, voxels)], here)
    assert tried and plain.given_up == [] and plain.tries[tuple(cells.T)].max() == 1
    # Unseen voxels beyond the disc's rim on the open side: seen, their goal the cells that see them.
    rim = [[-0.65, y * 0.05, 0.5] for y in range(-5, 6)]
    cells, voxels, footprint = cluster(rim)
    seeing = goals._seeing(footprint, voxels, here)
    assert seeing is not None and seeing.any() and not (seeing & ~footprint).any()
    origins = grid.centres(np.argwhere(seeing))
    origins[:, 2] = 0.5
    assert (pred.visible_targets(origins, voxels) >= goals.min_cluster).all()


def test_a_cluster_seen_only_from_where_the_robot_cannot_reach_keeps_its_reachable_cells():
    """``frontier.ray_cast_viewpoints``: the unseen voxels just behind the wall are seen from
    a patch of known free space beyond it (an island the wavefront cannot reach from the
    robot), and from no cell in front of it.  The cluster is neither given up on nor left
    unranked for ever (the Intel map, seed 0: 25 such clusters, none of them ever tried, left
    the robot turning in place from step 1690 to the end): its goal is the reachable cells of
    its sight footprint, as without the test, and the drive heads for them."""
    tsdf = _walled_map()
    tsdf.mark_free(np.array([[0.85, 0.0, 0.5]]), 0.35)  # the island: x from 0.5 m on
    config, pred, prims, goals, here = _walled_layer(tsdf)
    grid, free, from_robot = goals.grid, here.free, here.from_robot
    voxels = np.array([[0.45, y * 0.05, 0.5] for y in range(-10, 11)])
    cells = grid.cells(voxels)
    mask = np.zeros(grid.shape, dtype=bool)
    mask[tuple(cells.T)] = True
    footprint = grid.within(mask, goals._sight) & free
    reachable = footprint & np.isfinite(from_robot)
    island = footprint & ~np.isfinite(from_robot)
    assert reachable.any() and island.any()
    need = goals.min_cluster
    assert (goals._sees(np.argwhere(island), voxels, here) >= need).any()  # seen from the island ...
    assert (goals._sees(np.argwhere(reachable), voxels, here) < need).all()  # ... and from no reachable cell
    goal = goals._seeing(footprint, voxels, here)
    assert goal is not None and np.array_equal(goal, reachable)
    plan, tried = goals._visit_nearest([(cells, voxels)], here)
    assert tried and goals.given_up == [] and goals.tries[tuple(cells.T)].max() == 1  # headed for (no tree: a try)


def _room_with_a_door():
    """A seen-free room, x and y in [-1, 1] m (2D, 5 cm voxels), walled round (TSDF voxels behind
    a surface, one voxel thick at +-1.05 m) but for a door 0.3 m wide at x 0.5-0.8 m in its +y
    wall, unseen space beyond: the door's unseen voxels are a cluster of 7 (under
    ``min_cluster``).  The global layer over it, and one replan from (-0.6, -0.6) m facing +x
    (the wavefront over the known-free cell centres)."""
    from volexplore.config import config_from_dict

    vs = 0.05
    tsdf = vx.GaussianTSDF(vs, trunc_pos=0.3, slice_height=0.5)
    ii, jj = np.meshgrid(np.arange(-20, 21), np.arange(-20, 21), indexing="ij")
    tsdf.mark_free(np.stack([ii.ravel() * vs, jj.ravel() * vs, np.full(ii.size, 0.5)], axis=1), 0.01)
    ring = [(i, j) for i in range(-21, 22) for j in range(-21, 22) if max(abs(i), abs(j)) == 21
            and not (j == 21 and 10 <= i <= 16)]
    wall = np.array([[i * vs, j * vs, 0.5] for i, j in ring])
    tsdf.mark_free(wall, 0.01)  # allocates the wall's blocks
    flat, _ = tsdf._flat_indices(np.round(wall / vs).astype(np.int64))
    mean, precision, state = tsdf._buffers()
    mean[flat], precision[flat], state[flat] = -0.01, 1e4, vx.VoxelState.TSDF
    _, _, goals, here = _layer(tsdf, config_from_dict({}), (-0.6, -0.6))
    return tsdf, goals, here


def test_a_small_clusters_viewpoints_are_the_reachable_cells_nearest_it_that_reveal_enough():
    """The small-cluster tier's viewpoints: the reachable cells of a cluster's sight footprint
    nearest its voxels (within a cell of the least distance), not the first the drive enters
    (ROS map 2, seed 1: a strip's mouth revealed 0.69 m^2 from its footprint's first cell at
    the wall's corner and 3.65 m^2 from those in front of it, so the strip was never
    visited), and of those only the ones whose look-around reveals ``min_reveal`` (seed 0:
    0.45 m^2 from the nearest cell the drive entered first, beside a wall's end, 3.6 m^2 from
    one 0.25 m aside).  The door of a walled room: the nearest cells by hand (a brute-force
    distance); the first of them on the drive reveals less than others; with ``min_reveal``
    between, the door is the goal, its viewpoints the cells that reveal enough (with the first
    cell's reveal alone it would be passed over); above all of them, no cluster is left."""
    from scipy.spatial import cKDTree

    from volexplore.frontier import cluster_frontiers

    tsdf, goals, here = _room_with_a_door()
    frontiers = tsdf.frontiers(goals.predictor.lo, goals.predictor.hi)
    labels = cluster_frontiers(frontiers, tsdf.voxel_size)
    cells = goals.grid.cells(frontiers)
    assert goals._candidates(frontiers, cells, labels) == []  # nothing of min_cluster voxels
    (mine, voxels), = goals._candidates(frontiers, cells, labels, small=True)
    assert len(voxels) == 7 and np.allclose(voxels[:, 1], 1.05) and np.ptp(voxels[:, 0]) == pytest.approx(0.3)
    mask = np.zeros(goals.grid.shape, dtype=bool)
    mask[tuple(mine.T)] = True
    footprint = goals.grid.within(mask, goals._sight, mine) & here.free
    box = goals.grid.box(mine, goals._sight, footprint.shape)
    chosen = goals._nearest_viewpoints(footprint, voxels, here, box)
    # By hand: the reachable footprint cells within a cell of the least distance to the voxels.
    idx = np.argwhere(footprint & np.isfinite(here.from_robot))
    gap = np.linalg.norm(goals.grid.centres(idx)[:, None, :2] - voxels[None, :, :2], axis=2).min(axis=1)
    expected = np.zeros_like(footprint)
    expected[tuple(idx[gap <= gap.min() + goals.grid.cell].T)] = True
    assert chosen.any() and np.array_equal(chosen, expected)
    assert cKDTree(voxels[:, :2]).query(goals.grid.centres(np.argwhere(chosen))[:, :2])[0].max() < 0.45
    # The reveals (the best heading's unseen area): at the footprint's first cell on the drive,
    # at the nearest cells' first on the drive, and at each of the nearest cells.
    first = goals._reveals(here.entry(footprint, here.from_robot[footprint].min())[None], 0.5)[0]
    entry = goals._reveals(here.entry(chosen, here.from_robot[chosen].min())[None], 0.5)[0]
    near = goals._reveals(np.argwhere(chosen), 0.5)
    assert near.max() > 1.2 * first and near.max() > 1.1 * entry, (first, entry, near)  # 1.68, 2.19, 2.86 m^2
    goals.min_reveal = 0.5 * (entry + near.max())
    plan = goals.plan(here.root)
    assert plan.first_step is not None and plan.stop_reason == ""
    vp = np.unique(goals.grid.cells(goals.goal.viewpoints), axis=0)
    assert np.array_equal(vp, np.argwhere(chosen)[near >= goals.min_reveal])
    goals.min_reveal = 1.01 * near.max()
    assert goals.plan(here.root).stop_reason == "no frontier cluster left"


def test_a_cluster_with_no_reachable_cell_in_its_footprint_is_visited_from_within_the_sensors_range():
    """The global layer's last tier (:meth:`FrontierPlanner._seeing_in_range`; FUEL samples
    its viewpoints over the sensor's range): an island of known free space 1.6 m beyond the
    seen disc, unseen space between, leaves a cluster on its rim whose sight footprint
    (``reach``, 0.5 m) holds no cell the robot can reach (Intel seed 1 ended with 34 such
    clusters, 0.6-2.4 m from reachable space).  Once the disc's own clusters are given up on,
    its goal is the reachable cells within the sensor's 4.5 m that see ``min_cluster`` of its
    voxels by a ray cast through the map, nearest first: the robot's own cell.  The robot
    looks around there (a full turn); the visit is a try at the whole cluster, not only at
    the part within the footprint of where it stands, so that after ``max_tries`` visits the
    cluster is given up on, with its reason, and no cluster is left.  Unseen voxels behind
    the wall, which no reachable cell sees, get no goal and are not given up on."""
    from volexplore.frontier import cluster_frontiers

    tsdf = _walled_map()
    tsdf.mark_free(np.array([[-2.2, 0.0, 0.5]]), 0.3)  # the island, 1.6 m beyond the disc (radius 0.6 m)
    config, pred, prims, goals, here = _walled_layer(tsdf, range_viewpoints=True)
    frontiers = tsdf.frontiers(pred.lo, pred.hi)
    labels = cluster_frontiers(frontiers, tsdf.voxel_size)
    on_island = frontiers[:, 0] < -1.5
    rim = labels[on_island][0]
    assert (labels[on_island] == rim).all() and (labels[~on_island] != rim).all()
    cells = goals.grid.cells(frontiers)
    voxels = frontiers[on_island]
    mask = np.zeros(goals.grid.shape, dtype=bool)
    mask[tuple(cells[on_island].T)] = True
    assert not np.isfinite(here.from_robot[goals.grid.within(mask, goals._sight) & here.free]).any()
    # Its goal: reachable cells within range that see enough of it, the robot's cell first.
    goal = goals._seeing_in_range(voxels, here)
    assert goal is not None and goal[tuple(here.cell)] and np.isfinite(here.from_robot[goal]).all()
    origins = goals.grid.centres(np.argwhere(goal))
    origins[:, 2] = 0.5
    need = goals.min_cluster
    assert (pred.visible_targets(origins, voxels) >= need).all()
    gap = np.linalg.norm(origins[:, None, :2] - voxels[None, :, :2], axis=2).min(axis=1)
    assert (gap > config.frontier_planner.reach).all() and (gap <= pred.sensor.max_range).all()
    behind = np.array([[2.0, y * 0.05, 0.5] for y in range(-10, 11)])  # every line of sight crosses the wall
    assert goals._seeing_in_range(behind, here) is None
    # The visits: the disc's clusters given up on, the robot looks around at the rim from afar.
    goals.tries[tuple(cells[~on_island].T)] = config.frontier_planner.max_tries
    robot = here.root
    turns = [goals.plan(robot) for _ in range(8)]  # 8 x 0.8 rad: a full turn
    assert all(p.first_step is not None and p.first_step.length == 0.0 for p in turns)
    assert (goals.far_tries[tuple(cells[on_island].T)] == 1).all()  # the whole cluster: one try from afar
    assert not goals.tries[tuple(cells[on_island].T)].any()
    # Looked around here, with the map unchanged: the viewpoint test says it saw the rim, which
    # stays unseen, so the cluster is given up on from afar at once (3D's rule with the ray
    # cast: FUEL's dormant viewpoints) ...
    assert goals.plan(robot).stop_reason == "no reachable frontier cluster left"
    assert [reason for _, reason in goals.given_up] == ["a look-around had it in view, it stays (from afar)"]
    assert (goals.far_tries[tuple(cells[on_island].T)] == config.frontier_planner.max_tries).all()
    # ... not from its footprint: once a way there opens (a corridor of free space), its goal again.
    tsdf.mark_free(np.stack([np.linspace(-1.9, -0.6, 27), np.zeros(27), np.full(27, 0.5)], axis=1), 0.3)
    plan = goals.plan(robot)
    assert plan.first_step is not None and goals.goal.target[:, 0].min() < -1.5
    # Off (``frontier.range_viewpoints = false``, the 2D default; the ``frontier`` baseline,
    # Yamauchi's, has no such tier): the cluster is no goal, and nothing is reachable.
    from volexplore.config import config_from_dict

    tsdf = _walled_map()
    tsdf.mark_free(np.array([[-2.2, 0.0, 0.5]]), 0.3)
    _, pred, prims, _, _ = _walled_layer(tsdf)
    off = build_global_goals(config_from_dict({}), pred, prims, planar=True)  # the 2D default: off
    off.tries[tuple(cells[~on_island].T)] = config.frontier_planner.max_tries
    assert off.plan(robot).stop_reason == "no reachable frontier cluster left"
    assert not FrontierPlanner(config.frontier_planner, off.tree, 1000).range_viewpoints


def test_the_progress_term_lets_the_tree_drive_towards_the_global_goal():
    """``frontier.progress_weight``: where the global layer's step is a drive towards a
    cluster, the tree plans with a bonus of the weight times each node's progress towards it
    (m along the wavefront), and its step is taken where its best node is nearer the goal than
    the robot; else (or with the weight 0, the default) the drive's step.  Stand-ins for the
    tree and the global layer; the global layer gets the motion because the tree finds at
    most INFOMIN."""
    from volexplore.planner import Plan

    def plan_with(step, value, end_x=0.0):
        end = np.eye(4)
        end[0, 3] = end_x
        path = np.stack([np.eye(4), end])
        return Plan(step, value, path, path, np.array([-1, 0]), np.zeros(2), 3, 0, 0.0, 0.0, 2, np.array([-1, 0]))

    class GlobalLayer:  # drives towards x = 5 m: progress is how much a pose's x exceeds the root's
        visits, goal = 0, None
        drive_distance = np.zeros(1)

        def plan(self, T):
            return plan_with("drive", 10.0)

        def progress(self, poses):
            return poses[:, 0, 3] - poses[0, 0, 3]

        def interrupt(self):
            pass

    def decide(weight, tree_end_x):
        _, agent = _agent_3d(progress_weight=weight)
        bonuses = []

        def plan(T, bonus=None):
            if bonus is None:
                return plan_with("tree", 0.0)  # at most INFOMIN: the global layer is asked
            bonuses.append(bonus(np.stack([np.eye(4), plan_with(None, 0.0, 2.0).best_path[1]])))
            return plan_with("guided", 5.0, tree_end_x)

        agent.planner.plan = plan
        agent.global_goals = GlobalLayer()
        decision = agent.next_motion(np.eye(4))
        return decision.primitive, decision.towards_frontier, bonuses

    assert decide(0.0, 1.0) == ("drive", True, [])  # off: the drive alone, the tree not asked again
    step, towards, bonuses = decide(100.0, 1.0)
    assert (step, towards) == ("guided", True)
    assert np.allclose(bonuses[0], [0.0, 200.0])  # the weight times 2 m of progress
    assert decide(100.0, -0.5)[0] == "drive"  # the tree's best node is farther: the drive's step
    assert decide(100.0, 0.0)[0] == "drive"  # no nearer


def _corridor(frontier):
    """A seen-free corridor along x (2D, 5 cm voxels): x in [-1.5, 1.5] m, y in [-0.4, 0.4] m,
    walled at y = +-0.45 m (TSDF voxels behind a surface) and open at both ends onto unseen
    space, whose voxels are the two clusters, at x = +-1.55 m.  The global layer over it with
    the library's config and ``frontier`` settings on top."""
    from volexplore.config import config_from_dict

    vs = 0.05
    tsdf = vx.GaussianTSDF(vs, trunc_pos=0.3, slice_height=0.5)
    ii, jj = np.meshgrid(np.arange(-30, 31), np.arange(-8, 9), indexing="ij")
    tsdf.mark_free(np.stack([ii.ravel() * vs, jj.ravel() * vs, np.full(ii.size, 0.5)], axis=1), 0.01)
    wall = np.array([[i * vs, j * vs, 0.5] for i in range(-30, 31) for j in (-9, 9)])
    tsdf.mark_free(wall, 0.01)  # allocates the walls' blocks
    flat, _ = tsdf._flat_indices(np.round(wall / vs).astype(np.int64))
    mean, precision, state = tsdf._buffers()
    mean[flat], precision[flat], state[flat] = -0.01, 1e4, vx.VoxelState.TSDF
    _, _, goals, _ = _layer(tsdf, config_from_dict({"frontier": frontier}), (0.0, 0.0))
    return goals


def test_the_cluster_a_drive_heads_for_stays_the_goal_within_the_commit_margin():
    """``frontier.commit_margin`` (3D's default 1 m; the building's robot changed its goal at
    nearly every step between a cranny's floor and its ceiling): with the nearest cluster as
    the goal, the one the last drive headed for stays the goal while the other is nearer by
    at most the margin, and not once it is nearer by more.  A corridor open at both ends, the
    robot on its axis facing the wall: at x = +0.3 m the +x end is nearer; at -0.2 m the -x end
    is nearer by about 0.4 m (the goal stays at +x with the margin, not without); at -0.7 m
    by about 1.4 m (the -x end with either)."""
    def goal_end(goals, x):
        plan = goals.plan(pose_from_xyz_yaw(x, 0.0, 0.5, np.pi / 2))
        assert plan.first_step is not None
        return np.sign(goals.goal.target[:, 0].mean())

    committed = _corridor({"order": "nearest", "commit_margin": 1.0})
    assert committed.commit_margin == 1.0
    assert [goal_end(committed, x) for x in (0.3, -0.2, -0.7)] == [1, 1, -1]
    nearest = _corridor({"order": "nearest"})
    assert nearest.commit_margin == 0.0  # the 2D default
    assert [goal_end(nearest, x) for x in (0.3, -0.2, -0.7)] == [1, -1, -1]
    # 3D's default margin, and the tour (2D's default order) is not reordered by it.
    assert Config().for_mode(planar=False).frontier.commit_margin == 1.0
    assert Config().for_mode(planar=True).frontier.commit_margin == 0.0


def test_the_turn_to_a_cluster_is_the_fewest_turns_that_bring_each_of_its_voxels_into_view():
    """``frontier.turn_to_cluster`` (FUEL's viewpoint yaw): the look-around on arrival turns
    left or right only as far as puts every voxel of the visited part within the sensor's
    horizontal half field of view (29 degrees) at one of the headings faced; turns of 0.8 rad.
    Counted by hand from (-0.3, 0) m facing +x: 90 degrees left needs ceil((pi/2 - 0.506) /
    0.8) = 2 left turns (6 right); 100 degrees right, 2 right turns; 10 degrees, one turn;
    four voxels 90 degrees apart, 6 turns (4.8 rad); voxels every 30 degrees, 7 turns, whose
    headings (5.6 rad and 2 x 0.506) cover the circle (a full look-around in 7 steps instead
    of Yamauchi's 8).  The dormant-voxel check after a part turn reads only the voxels that
    were in view (``_in_span``)."""
    import dataclasses
    import math

    config = Config()
    config.frontier.turn_to_cluster = True
    pred, prims, goals, here = _layer(_walled_map(), config, (-0.3, 0.0))
    left, right = (next(p for p in prims if p.length == 0.0 and s * p.omega[2] > 0.0) for s in (1, -1))

    def turns(*bearings_deg):
        pts = np.array([[-0.3 + math.cos(math.radians(b)), math.sin(math.radians(b)), 0.5] for b in bearings_deg])
        cells = goals.grid.cells(pts)
        part = np.zeros(goals.grid.shape, dtype=bool)
        part[tuple(cells.T)] = True
        return goals._arrival_turns(dataclasses.replace(here, frontiers=pts, frontier_cells=cells), part)

    assert turns(90.0) == [left, left] and goals._turn_span == pytest.approx((0.0, 1.0, 1.6))
    assert turns(80.0, 95.0) == [left, left]
    assert turns(-100.0) == [right, right] and goals._turn_span == pytest.approx((0.0, -1.0, 1.6))
    assert turns(10.0) == [left] and turns(-10.0) == [left]
    assert turns(0.0, 90.0, 180.0, 270.0) == [left] * 6 and goals._turn_span == pytest.approx((0.0, 1.0, 4.8))
    assert turns(*range(0, 360, 30)) == [left] * 7 and goals._turn_span is None
    config.frontier.turn_to_cluster = False  # Yamauchi's full turn
    assert len(_layer(_walled_map(), config, (-0.3, 0.0))[2]._arrival_turns(here, np.ones(goals.grid.shape, bool))) == 8
    # In view during the two left turns from 0 rad (headings 0, 0.8, 1.6 rad, +-0.506 rad):
    # bearings -29 to 121 degrees.
    pts = np.array([[math.cos(math.radians(b)), math.sin(math.radians(b)), 0.5] for b in (90, 170, -20, -40, 120)])
    assert goals._in_span(np.zeros(3), (0.0, 1.0, 1.6), pts).tolist() == [True, False, True, False, True]
    assert goals._in_span(np.zeros(3), (0.0, -1.0, 1.6), pts).tolist() == [False, False, True, True, False]
