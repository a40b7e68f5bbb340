"""Frontier goals (volexplore.frontier): the wavefront and the step towards the nearest goal."""

import numpy as np

import volexplore as vx
from volexplore.config import Config
from volexplore.frontier import build_global_goals, wavefront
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


def test_global_layer_turns_the_robot_towards_the_frontier_behind_it():
    """Free space ahead (+x) ends 2 m out in unseen space; the robot faces away (-x) and
    its short tree cannot see the frontier: the global layer's step turns it, its goal is
    the cluster ahead with viewpoints within ``reach`` of it, and once the cluster has had
    its tries there is no cluster left."""
    row = vx.RowSensor(121, 120.0, min_range=0.1, max_range=2.0)
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3, slice_height=0.5)
    T_body = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0)
    tsdf.integrate(np.full(row.shape, np.inf, np.float32), row, T_body @ T_BODY_CAMERA)
    tsdf.mark_free(T_body[:3, 3][None], 0.3)
    bounds = (np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 1.0]))
    pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
    prims = differential_drive_primitives([0.0, 0.5], [-0.8, 0.0, 0.8], 1.0)
    config = Config()
    goals = build_global_goals(config, pred, prims, planar=True)
    facing_away = pose_from_xyz_yaw(0.0, 0.0, 0.5, np.pi)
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