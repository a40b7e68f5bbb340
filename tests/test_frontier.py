"""Frontier goals (volexplore.frontier): the wavefront and the step towards the nearest goal."""

import numpy as np

import volexplore as vx
from volexplore.config import FrontierConfig
from volexplore.frontier import FrontierNavigator, wavefront
from volexplore.planner import PlannerConfig, TreePlanner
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


def test_navigator_turns_the_robot_towards_the_frontier_behind_it():
    """Free space ahead (+x) ends 2 m out in unseen space; the robot faces away (-x) and
    its short tree cannot see the frontier: the navigator's step brings it closer."""
    row = vx.RowSensor(121, 120.0, min_range=0.1, max_range=2.0)
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3, slice_height=0.5)
    T_body = pose_from_xyz_yaw(0.0, 0.0, 0.5, 0.0)
    for yaw in (0.0, 0.0):
        tsdf.integrate(np.full(row.shape, np.inf, np.float32), row, pose_from_xyz_yaw(0, 0, 0.5, yaw) @ T_BODY_CAMERA)
    tsdf.mark_free(T_body[:3, 3][None], 0.3)
    bounds = (np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 1.0]))
    pred = MeasurementPredictor(tsdf, vx.RowSensor(16, 58.0, 0.1, 4.5), sigma0=1.0, bounds=bounds)
    prims = differential_drive_primitives([0.0, 0.5], [-0.8, 0.0, 0.8], 1.0)
    planner = TreePlanner(PlannerConfig(horizon=2, max_horizon=2), prims, pred, T_BODY_CAMERA, 0.2, planar=True)
    facing_away = pose_from_xyz_yaw(0.0, 0.0, 0.5, np.pi)
    plan = planner.plan(facing_away)
    nav = FrontierNavigator(FrontierConfig(), pred, 0.2, prims, planar=True)
    frontiers = tsdf.frontiers(*bounds)
    assert len(frontiers) > 0 and frontiers[:, 0].max() > 1.5
    step = nav.first_step(plan, frontiers)
    assert step is not None
    # Its first step turns (it cannot drive forward into unknown space) and the chosen
    # node lies closer, along the wavefront, to the frontier goals than where it stands.
    assert step.omega[2] != 0.0
    assert np.isfinite(nav.last_distance)
    # Once every goal cell has been visited there is nowhere left to go.
    nav.visited[:] = True
    assert nav.first_step(plan, frontiers) is None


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