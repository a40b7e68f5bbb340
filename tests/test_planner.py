"""Prediction from the map (Sec. III-B, V) and the tree-search planner (Algorithm 1)."""

import dataclasses
import math

import numpy as np
import pytest

import volexplore as vx
from volexplore.kernels import prediction as P
from volexplore.kernels.voxels import lookup, unpack_voxel_keys
from volexplore.config import Config
from volexplore.explorer import Explorer
from volexplore.world import World
from volexplore.planner import PlannerConfig, TreePlanner
from volexplore.information import path_information
from volexplore.predictor import MeasurementPredictor, PathPrecision
from volexplore.robot import T_BODY_CAMERA, differential_drive_primitives
from volexplore.se3 import pose_from_xyz_yaw

VOXEL = 0.05
BOUNDS = (np.array([-10.0, -10.0, -10.0]), np.array([10.0, 10.0, 10.0]))


def wall_map(r=2.0, views=3):
    cam = vx.PinholeCamera.from_fov(64, 48, 58.0, min_range=0.3, max_range=6.0)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    for _ in range(views):
        tsdf.integrate(np.full(cam.shape, r, np.float32), cam, np.eye(4))
    return tsdf, cam


def test_predicted_depth_is_the_mapped_surface_eq12_13():
    tsdf, cam = wall_map(2.0)
    pred = MeasurementPredictor(tsdf, cam.scaled(0.5), sigma0=1.0, bounds=BOUNDS)
    views = pred.predict(np.eye(4)[None])
    inner = views.depth.reshape(24, 32)[6:-6, 8:-8]
    assert np.all(views.kind.reshape(24, 32)[6:-6, 8:-8] == P.SURFACE)
    np.testing.assert_allclose(inner, 2.0, atol=0.01)
    # Moving the camera 0.5 m closer moves the predicted surface with it.
    T = np.eye(4)
    T[2, 3] = 0.5
    closer = pred.predict(T[None])
    kind = closer.kind.reshape(24, 32)[6:-6, 8:-8]
    assert np.all(kind == P.SURFACE)
    np.testing.assert_allclose(closer.depth.reshape(24, 32)[6:-6, 8:-8], 1.5, atol=0.01)
    # Moved back instead, the camera looks through unseen space first: a frontier at the
    # minimum range (0.3 m), not the wall behind it.
    T[2, 3] = -0.5
    back = pred.predict(T[None])
    assert np.all(back.kind == P.FRONTIER)
    np.testing.assert_allclose(back.depth, 0.3, atol=0.05)


def test_predictions_packed_into_one_buffer_equal_those_of_their_own():
    """``MeasurementPredictor.predict(..., into=buffer)`` (the tree packs every level into one
    reused buffer): the same measurements as a prediction with arrays of its own, batch after
    batch, while the buffer grows past its first capacity and after it is cleared."""
    from volexplore.predictor import MeasurementBuffer

    tsdf, cam = wall_map(2.0)
    pred = MeasurementPredictor(tsdf, cam.scaled(0.5), sigma0=1.0, bounds=BOUNDS)
    shifts = [np.eye(4) for _ in range(3)]
    for k, T in enumerate(shifts):
        T[0, 3] = 0.1 * k
    buffer = MeasurementBuffer()
    for _ in range(2):  # the second round after clear(): the grown arrays are reused
        buffer.clear()
        packed = [pred.predict(T[None], into=buffer) for T in shifts]
        own = [pred.predict(T[None]) for T in shifts]
        assert buffer.size == sum(v.num_measurements for v in own) > 0
        start = 0
        for a, b in zip(packed, own):
            for name in ("keys", "prior_var", "meas_precision"):
                assert np.array_equal(getattr(a, name), getattr(b, name))
                assert np.array_equal(getattr(buffer, name)[start:start + b.num_measurements], getattr(b, name))
            np.testing.assert_array_equal(a.offsets, b.offsets)
            start += b.num_measurements


def test_predicted_variance_update_eq14_for_mapped_voxels():
    tsdf, cam = wall_map(2.0, views=1)
    pred = MeasurementPredictor(tsdf, cam, sigma0=1.0, bounds=BOUNDS)
    views = pred.predict(np.eye(4)[None])
    assert views.num_measurements > 0
    # Every measured voxel is a TSDF voxel whose prior is the map's variance; the predicted
    # precision is that of the same view (1 / zeta^2 with depth 2): re-observing from the
    # same pose halves the variance, so each voxel gains 1/2 log 2 (eq. 21).
    centres = voxel_centres(views.keys)
    # In front of the wall (no taper: w = 1 on both sides of the comparison).
    central = (np.abs(centres[:, 0]) < 0.3) & (np.abs(centres[:, 1]) < 0.2) & (centres[:, 2] < 1.97)
    assert central.sum() > 100
    ratio = (views.prior_var * views.meas_precision)[central]
    np.testing.assert_allclose(ratio, 1.0, rtol=0.05)
    info = 0.5 * np.log1p(ratio)
    np.testing.assert_allclose(info, 0.5 * math.log(2.0), rtol=0.05)


def voxel_centres(keys):
    """Unpack the predictor's int64 voxel keys (21 bits per axis, offset 2^20)."""
    return unpack_voxel_keys(keys) * VOXEL


def test_frontier_is_predicted_with_the_pseudo_prior():
    """Seen free space, then unknown: the first unknown voxel is a surface N(0, sigma0^2)."""
    row = vx.RowSensor(91, 60.0, min_range=0.3, max_range=4.5)
    T = T_BODY_CAMERA.copy()
    T[2, 3] = 0.5
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3, slice_height=0.5)
    depth = np.full(row.shape, np.inf, np.float32)  # REP 117: nothing within 2 m ...
    far = vx.RowSensor(91, 60.0, min_range=0.3, max_range=2.0)
    tsdf.integrate(depth, far, T)  # ... so the fan is free up to z = 2 m and unknown beyond
    sigma0 = 0.7
    pred = MeasurementPredictor(tsdf, row, sigma0=sigma0, bounds=BOUNDS)
    views = pred.predict(T[None])
    centre = slice(30, 61)
    assert np.all(views.kind[0, centre] == P.FRONTIER)
    np.testing.assert_allclose(views.depth[0, centre], 2.05, atol=0.06)
    assert views.num_measurements > 0 and np.allclose(views.prior_var, sigma0 ** 2)


def test_no_return_through_known_free_space():
    row = vx.RowSensor(91, 60.0, min_range=0.3, max_range=4.5)
    T = T_BODY_CAMERA.copy()
    T[2, 3] = 0.5
    tsdf = vx.GaussianTSDF(VOXEL, slice_height=0.5)
    tsdf.integrate(np.full(row.shape, np.inf, np.float32), row, T)  # free out to 4.5 m
    views = MeasurementPredictor(tsdf, row, sigma0=1.0, bounds=BOUNDS).predict(T[None])
    assert np.all(np.isnan(views.depth[0, 10:-10])) and views.num_measurements == 0


def noisy_wall_map():
    """A wall 2 m ahead, seen from two poses through noisy depths: the means along a ray
    are not one straight line, so eq. (13)'s weights move the predicted surface."""
    cam = vx.PinholeCamera.from_fov(64, 48, 58.0, min_range=0.3, max_range=6.0)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    rng = np.random.default_rng(3)
    for x in (0.0, 0.4):
        T = np.eye(4)
        T[0, 3] = x
        tsdf.integrate((2.0 + rng.normal(0.0, 0.03, cam.shape)).astype(np.float32), cam, T)
    return tsdf, cam


def sorted_path(*views):
    """The :class:`PathPrecision` of one view whose path held ``views`` (nearest first),
    sorted by key with numpy (an independent layout of the planner's)."""
    keys, prec, offsets = [], [], [0]
    for v in views:
        order = np.argsort(v.keys)
        keys.append(v.keys[order])
        prec.append(v.meas_precision[order])
        offsets.append(offsets[-1] + len(order))
    return PathPrecision(np.concatenate(keys), np.concatenate(prec), np.asarray(offsets, np.int64),
                         np.arange(len(views), dtype=np.int64)[None])


def test_path_recursion_weighs_eq13_with_the_earlier_views_precision():
    """After eq. (21): a later view of a path predicts its depths from sigma_{t-1}^2, the map's
    variances updated by the earlier views (eq. 14).  Independent check: the same map with
    the earlier views' predicted precisions added to its voxels by hand, predicted alone."""
    tsdf, cam = noisy_wall_map()
    sensor = cam.scaled(0.5)
    pred = MeasurementPredictor(tsdf, sensor, sigma0=1.0, bounds=BOUNDS)
    poses = [np.eye(4) for _ in range(3)]
    poses[0][:3, 3] = (0.1, 0.0, 1.3)   # close to the wall: precise measurements
    poses[1][:3, 3] = (-0.2, 0.1, 0.6)
    poses[2][:3, 3] = (0.2, -0.1, 0.2)  # the view whose depths the recursion changes
    first = pred.predict(poses[0][None])
    second = pred.predict(poses[1][None], sorted_path(first))
    alone = pred.predict(poses[2][None])
    recursive = pred.predict(poses[2][None], sorted_path(second, first))

    by_hand, _ = noisy_wall_map()  # the same map (the same seeded frames) ...
    v = by_hand.view()
    for views in (first, second):  # ... with eq. (14)'s precisions of the earlier views added
        for key, p in zip(unpack_voxel_keys(views.keys), views.meas_precision):
            idx = lookup(v, *key)
            if idx >= 0 and v.state[idx] == vx.VoxelState.TSDF:
                v.precision[idx] += p
    expected = MeasurementPredictor(by_hand, sensor, sigma0=1.0, bounds=BOUNDS).predict(poses[2][None])
    hit = ~np.isnan(expected.depth)
    assert hit.sum() > 100
    np.testing.assert_array_equal(np.isnan(recursive.depth), ~hit)
    np.testing.assert_allclose(recursive.depth[hit], expected.depth[hit], rtol=0, atol=1e-5)
    # The recursion matters here: the map alone predicts other depths (by up to millimetres).
    assert np.abs(recursive.depth[hit] - alone.depth[hit]).max() > 1e-3
    # A path with no earlier views is the map alone.
    none = pred.predict(poses[2][None], PathPrecision.none(1))
    np.testing.assert_array_equal(none.depth, alone.depth)


def test_collision_check_treats_unknown_as_blocked():
    tsdf, _ = wall_map(2.0)
    pred = MeasurementPredictor(tsdf, vx.RowSensor(10, 60.0), sigma0=1.0, bounds=BOUNDS)
    pts = np.array([[0.0, 0.0, 1.0],   # seen free, 1 m from the wall
                    [0.0, 0.0, 1.75],  # TSDF, mean 0.25 >= radius, no occupied voxel in the ball
                    [0.0, 0.0, 1.85],  # TSDF, mean 0.15: within the radius of the wall
                    [0.0, 0.0, 2.5],   # behind the wall: unknown
                    [5.0, 5.0, 1.0],   # never seen
                    [0.0, 0.0, 20.0]])  # outside the bounds
    assert list(pred.known_free(pts, 0.2)) == [True, True, False, False, False, False]
    # A (noisy) occupied voxel inside the robot's own body does not trap it.
    flat, _ = tsdf._flat_indices(np.array([[0, 0, 30]]))  # the voxel at z = 1.5, seen free
    mean, precision, state = tsdf._buffers()
    mean[flat], precision[flat], state[flat] = -0.05, 1e4, vx.VoxelState.TSDF
    pred.refresh()
    here = np.array([[0.0, 0.0, 1.4]])
    assert not pred.known_free(here, 0.2)[0]
    assert pred.known_free(here, 0.2, body=np.array([0.0, 0.0, 1.45]))[0]


def explorer_after(seed, sensing_steps):
    """A circles map explored for a few random steps: a random partial map."""
    scene = vx.Scene.load("circles", seed=seed)
    cfg = Config(seed=seed)
    cfg.explore.max_steps = sensing_steps
    ex = Explorer(World(scene, cfg.seed), cfg)
    ex.run()
    return ex


@pytest.mark.parametrize("seed", range(8))
def test_branch_and_bound_returns_the_exhaustive_best_first_step(seed):
    ex = explorer_after(seed, 3 + seed % 4)
    rng = np.random.default_rng(seed)
    pose = ex.T_world_body
    results = []
    for bnb in (False, True):
        cfg = PlannerConfig(horizon=3 + int(rng.integers(0, 2)) if bnb is False else results[0][3],
                            branch_and_bound=bnb)
        planner = TreePlanner(cfg, ex.agent.planner.primitives, ex.agent.predictor, T_BODY_CAMERA, 0.2, planar=True)
        plan = planner.plan(pose)
        results.append((plan.first_step, plan.best_value, plan.visited, cfg.horizon, plan.num_nodes, plan.num_pruned))
    (first_ex, value_ex, visited_ex, _, n_ex, pruned_ex), (first_bb, value_bb, visited_bb, _, n_bb, pruned_bb) = results
    assert pruned_ex == 0 and visited_ex == n_ex  # the exhaustive search evaluates every node, the root too
    assert pruned_bb == n_bb - visited_bb
    assert n_ex == n_bb
    assert first_bb == first_ex
    assert value_bb == value_ex
    assert visited_bb <= visited_ex


def path_value(pred, poses, recursion):
    """Eq. (22) of one path of body ``poses`` (root excluded), recomputed view by view: each
    view predicted with its earlier views' precisions (the recursion) or from the map alone,
    then per voxel the closed form of eq. (18)/(22) over its measurements."""
    views = []
    for T in poses:
        path = sorted_path(*views[::-1]) if recursion and views else None
        views.append(pred.predict((T @ T_BODY_CAMERA)[None], path))
    prior, zeta2 = {}, {}
    for v in views:
        for key, var, p in zip(v.keys.tolist(), v.prior_var, v.meas_precision):
            prior.setdefault(key, var)  # the map's (or the pseudo-prior) before the path
            zeta2.setdefault(key, []).append(1.0 / p)
    return sum(path_information(prior[k], zeta2[k]) for k in prior)


@pytest.mark.parametrize("seed", range(3))
def test_the_tree_predicts_each_node_with_its_own_path(seed):
    """With ``path_recursion`` the tree's best path is valued as its views predicted one
    after another along the path (each with its own earlier views, not a sibling's), and
    branch-and-bound keeps the exhaustive search's choice."""
    ex = explorer_after(seed, 4 + seed)
    pose = ex.T_world_body
    plans = {}
    for recursion in (False, True):
        for bnb in (False, True):
            cfg = PlannerConfig(horizon=3, branch_and_bound=bnb, path_recursion=recursion)
            planner = TreePlanner(cfg, ex.agent.planner.primitives, ex.agent.predictor, T_BODY_CAMERA, 0.2,
                                  planar=True)
            plans[recursion, bnb] = planner.plan(pose)
    for recursion in (False, True):
        exhaustive, bounded = plans[recursion, False], plans[recursion, True]
        assert bounded.first_step == exhaustive.first_step and bounded.best_value == exhaustive.best_value
        assert len(exhaustive.best_path) == 4  # three views after the root
        assert exhaustive.best_value == pytest.approx(
            path_value(ex.agent.predictor, exhaustive.best_path[1:], recursion), rel=1e-9)
    # The same tree either way; the values of paths longer than one step may differ.
    assert plans[True, False].num_nodes == plans[False, False].num_nodes
    level1 = plans[True, False].parent == 0
    np.testing.assert_array_equal(plans[True, False].values[level1], plans[False, False].values[level1])


def test_a_plan_says_where_its_time_went():
    """Each stage of a planning step (the tree's expansion with the collision rule, depth
    prediction, band measurements, path values) is timed; together they are the step less
    its bookkeeping, and the prediction's time is the depths' and the band's."""
    ex = explorer_after(2, 4)
    plan = ex.agent.planner.plan(ex.T_world_body)
    stages = plan.stage_times_s
    assert set(stages) == {"expand", "depths", "band", "values"}
    assert all(t > 0.0 for t in stages.values())
    assert sum(stages.values()) <= plan.plan_time_s
    assert plan.predict_time_s == stages["depths"] + stages["band"]


@pytest.mark.parametrize("seed", range(3))
def test_a_plan_counts_its_expanded_predicted_and_skipped_nodes(seed):
    """Per planning step: the nodes the tree expanded (children generated: every node above
    the last level, or every node where the last expansion added none), the nodes whose
    views were predicted (all but the root, as long as pruning comes after prediction) and
    those whose values branch-and-bound skipped."""
    ex = explorer_after(seed, 3 + seed)
    plan = ex.agent.planner.plan(ex.T_world_body)
    level = np.zeros(plan.num_nodes, dtype=np.int64)
    for k in range(1, plan.num_nodes):
        level[k] = level[plan.parent[k]] + 1
    assert plan.num_nodes > 20 and level.max() >= 2
    assert plan.expanded in (int((level < level.max()).sum()), plan.num_nodes)
    assert plan.expanded >= len(set(plan.parent[1:].tolist()))
    assert plan.predicted == plan.num_nodes - 1
    assert 0 <= plan.num_pruned < plan.num_nodes


def test_horizon_extends_while_information_is_below_info_min():
    ex = explorer_after(0, 3)
    prims = ex.agent.planner.primitives
    low = TreePlanner(PlannerConfig(horizon=1, max_horizon=4, info_min=1e12), prims, ex.agent.predictor,
                      T_BODY_CAMERA, 0.2, planar=True).plan(ex.T_world_body)
    high = TreePlanner(PlannerConfig(horizon=1, max_horizon=4, info_min=0.0), prims, ex.agent.predictor,
                       T_BODY_CAMERA, 0.2, planar=True).plan(ex.T_world_body)
    assert high.horizon == 1 and low.horizon == 4
    assert low.num_nodes > high.num_nodes


def test_overlap_pruning_keeps_one_node_per_pose_cell():
    ex = explorer_after(1, 6)
    plan = ex.agent.planner.plan(ex.T_world_body)
    keys = ex.agent.planner.tree.pose_keys(plan.node_poses)
    assert len(set(keys)) == len(keys)



def test_clearance_rule_keeps_the_radius_from_a_wall_between_voxel_centres():
    """A wall at z = 2.01 (noise-free views, off the voxel-centre planes).  The rule
    mu_v + e >= radius keeps the radius itself from the wall at any position, not only
    at voxel centres (the old centre-voxel rule admitted positions up to half a voxel
    nearer); the strict rule adds its sampling margin 2 s^2 / radius."""
    tsdf, _ = wall_map(2.01)
    z = np.arange(1.5, 1.95, 0.001)
    pts = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    s = 0.5 * math.sqrt(3.0) * VOXEL
    for strict, need in ((False, 0.2), (True, 0.2 + 2 * s * s / 0.2)):
        pred = MeasurementPredictor(tsdf, vx.RowSensor(10, 60.0), sigma0=1.0, bounds=BOUNDS, strict_clearance=strict)
        ok = pred.known_free(pts, 0.2)
        assert ok[:100].all()  # 0.3 m and more from the wall: known free
        clearance = (2.01 - z[ok]).min()
        assert need - 1e-6 <= clearance <= need + 0.002


def test_a_voxel_seen_free_beside_the_surface_counts_as_possible_surface():
    """Seen free voxels lie more than trunc_pos in front of every surface along their rays;
    one next to a TSDF voxel within a voxel of the surface was carved at a silhouette edge
    (a ray passing a table's edge took the far wall's depth; traced on a generated room,
    README "Known open defects"), so the surface may lie anywhere in its cell: within the
    robot's reach it blocks.  Made by hand on the wall map: the voxel at z = 1.7 is seen
    free with its neighbour at z = 1.75 a TSDF voxel of mean 0.02."""
    tsdf, _ = wall_map(2.0)
    mean, precision, state = tsdf._buffers()
    pred = MeasurementPredictor(tsdf, vx.RowSensor(10, 60.0), sigma0=1.0, bounds=BOUNDS)
    here = np.array([[0.0, 0.0, 1.5]])
    assert pred.known_free(here, 0.2)[0]  # the wall map as integrated
    free, _ = tsdf._flat_indices(np.array([[0, 0, 34]]))  # z = 1.70
    band, _ = tsdf._flat_indices(np.array([[0, 0, 35]]))  # z = 1.75
    assert state[free[0]] == vx.VoxelState.TSDF  # within the band of the wall at z = 2
    state[free] = vx.VoxelState.SEEN_FREE
    mean[band], state[band] = 0.02, vx.VoxelState.TSDF
    pred.refresh()
    assert not pred.known_free(here, 0.2)[0]  # e = 0.2: inside the ball
    assert pred.known_free(here, 0.1)[0]  # outside a smaller robot's reach (0.1 + 0.043)
    mean[band] = 0.08  # the neighbour more than a voxel from the surface: the seen free voxel passes
    pred.refresh()
    assert pred.known_free(here, 0.2)[0]


def test_against_ground_truth_the_strict_rule_admits_no_position_within_the_radius_of_a_furnished_room():
    """The collision rule against ground truth (``evaluation.check_collision_rule``): 50 000
    positions near the seen free space of a generated furnished room without a ceiling (floor,
    table and bench off the voxel-centre planes, a thin pole and shelf), mapped from 24 noisy
    views.  The strict rule (3D's) admits none within the robot's radius of the mesh; the plain
    rule admits some (the surface between voxel centres, voxels carved past an edge), so the
    check can see a violation."""
    from volexplore.evaluation import check_collision_rule
    from volexplore.mapping import scripted_views
    from volexplore.scene import furnished_room

    scene = vx.Scene.from_mesh(furnished_room(1), "furnished")
    cam = vx.PinholeCamera.from_fov(160, 120, 58.0, 45.0, min_range=0.5, max_range=4.5)
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3, trunc_neg=0.1)
    rng = np.random.default_rng(0)
    for T in scripted_views(scene, 24, seed=1):
        tsdf.integrate(scene.render_depth(cam, T, rng=rng), cam, T)
    strict = check_collision_rule(tsdf, scene, 0.2, num_positions=50_000)
    assert strict.num_admitted > 20_000 and strict.num_violations == 0 and strict.min_clearance >= 0.2
    plain = check_collision_rule(tsdf, scene, 0.2, strict=False, num_positions=50_000)
    assert plain.num_violations > 0 and plain.min_clearance < 0.2


def grazing_wall(views):
    """A wall (the plane x = -0.566 m, 1.6 cm in front of a voxel-centre plane) seen along
    its length from 0.57-0.67 m beside it (Kinect-like noise beyond the first view), as a
    corridor's wall is; returns the scene and exploration's map of it (eq. (7) as printed)."""
    from test_surfaces import plane_scene

    cam = vx.PinholeCamera.from_fov(160, 120, 58.0, 45.0, min_range=0.5, max_range=4.5)
    scene, _ = plane_scene((1.0, 0.0, 0.0), -0.566)
    rng = np.random.default_rng(0)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.25, normal_corrected=False)
    for k in range(views):
        T = np.eye(4)  # the camera looks along +z, the wall at incidence factors 0.13-0.55
        T[2, 3], T[0, 3] = -0.25 * k, 0.1 * math.sin(k)
        tsdf.integrate(scene.render_depth(cam, T, rng=rng if k else None), cam, T)
    return scene, tsdf


def test_against_ground_truth_the_strict_rule_keeps_the_radius_from_a_wall_seen_at_grazing_incidence():
    """A corridor's wall seen only along its length (16 noisy views, incidence factors
    0.13-0.55; exploration's map, eq. (7) as printed), 1.6 cm in front of a voxel-centre
    plane: the voxels there hold means of about 0.05 m (eq. (7)'s h overstates the distance
    across the wall by 1 / c).  The strict rule admits no position within the robot's radius
    of the wall (``surface_bound`` reads the crossing towards the voxels behind it); the plain
    rule, which reads the means alone, admits over a hundred, down to 0.18 m (as the strict
    rule did before the bound)."""
    from volexplore.evaluation import check_collision_rule

    scene, tsdf = grazing_wall(views=16)
    check = check_collision_rule(tsdf, scene, 0.2, num_positions=50_000)
    assert check.num_admitted > 1500 and check.num_violations == 0 and check.min_clearance >= 0.2
    plain = check_collision_rule(tsdf, scene, 0.2, strict=False, num_positions=50_000)
    assert plain.num_admitted > 1500 and plain.num_violations > 100 and plain.min_clearance < 0.19


def test_the_strict_rule_bounds_a_mean_by_the_crossing_towards_its_neighbour_eq7():
    """A wall at z = 2.02 m seen head-on, the means of the voxels in front of and behind it set
    by hand to three times their distances (0.21, 0.06, -0.09 m at z = 1.95, 2.0, 2.05 m), as
    eq. (7)'s projective h overstates them at an incidence factor of 1/3.  A position at
    z = 1.81 m (0.21 m from the wall, less than the strict rule's need of 0.219 m) passes on
    the means alone (0.06 + 0.19 m); the crossing towards the neighbour behind the wall,
    0.05 * 0.06 / 0.15 = 0.02 m from the voxel at z = 2.0 (``surface_bound``), fails it, and
    0.23 m from the wall (z = 1.79) it passes.  The band behind the wall unknown instead, the
    bound is 0: only the sign of the voxel at z = 2.0 is trusted, and z = 1.79 fails too."""
    from volexplore.kernels.queries import surface_bound

    tsdf, _ = wall_map(2.02)
    mean, _, state = tsdf._buffers()
    flat = {z: tsdf._flat_indices(np.array([[0, 0, k]]))[0][0] for z, k in ((1.95, 39), (2.0, 40), (2.05, 41))}
    assert all(state[i] == vx.VoxelState.TSDF for i in flat.values())
    for z, value in ((1.95, 0.21), (2.0, 0.06), (2.05, -0.09)):
        mean[flat[z]] = value
    pred = MeasurementPredictor(tsdf, vx.RowSensor(10, 60.0), sigma0=1.0, bounds=BOUNDS)
    near, far = np.array([[0.0, 0.0, 1.81]]), np.array([[0.0, 0.0, 1.79]])
    assert surface_bound(tsdf.view(), 0, 0, 40, np.float32(0.06), False) == pytest.approx(0.02, abs=1e-6)
    assert surface_bound(tsdf.view(), 0, 0, 39, np.float32(0.21), False) == pytest.approx(0.21, abs=1e-6)
    assert not pred.known_free(near, 0.2)[0]
    assert pred.known_free(far, 0.2)[0]
    state[flat[2.05]] = vx.VoxelState.UNKNOWN
    pred.refresh()
    assert surface_bound(tsdf.view(), 0, 0, 40, np.float32(0.06), False) == 0.0
    assert not pred.known_free(near, 0.2)[0] and not pred.known_free(far, 0.2)[0]


def test_the_collision_rule_passes_balls_in_all_free_blocks_as_its_voxel_loop_does():
    """``ball_known_free``'s fast path (every block within a voxel of the reach all seen free:
    pass) gives the answers of the voxel loop itself, which a table of no free block forces,
    for both rules, on a grid of positions through free space, the band and unseen space."""
    from volexplore.kernels.queries import ball_known_free

    tsdf, _ = wall_map(2.0)
    tsdf.mark_free(np.array([[0.0, 0.0, 0.9]]), 0.8)  # a large free region: blocks all seen free
    pred = MeasurementPredictor(tsdf, vx.RowSensor(10, 60.0), sigma0=1.0, bounds=BOUNDS)
    pred.refresh()
    v = tsdf.view()
    res, vs = v.block_resolution, v.voxel_size

    def in_free_blocks(p, r=6):  # the blocks within a voxel of the reach (0.2 m + half a diagonal) all free
        lo, hi = (np.round(p / vs).astype(int) - r) // res, (np.round(p / vs).astype(int) + r) // res
        blocks = np.stack(np.meshgrid(*(np.arange(a, b + 1) for a, b in zip(lo, hi)), indexing="ij"), -1).reshape(-1, 3)
        t = blocks - v.key_origin
        inside = np.all((t >= 0) & (t < v.table.shape), axis=1)
        return inside.all() and all(v.table[tuple(k)] >= 0 and v.block_free[v.table[tuple(k)]] for k in t)

    g = np.stack(np.meshgrid(np.arange(-0.8, 0.81, 0.07), np.arange(-0.6, 0.61, 0.09), np.arange(0.2, 2.3, 0.07),
                             indexing="ij"), -1).reshape(-1, 3)
    for strict in (False, True):
        answers = [ball_known_free(g, 0.2, v._replace(block_free=free), pred.region, np.full(3, np.inf), strict,
                                   np.zeros(len(v.state), dtype=np.uint8))
                   for free in (v.block_free, np.zeros_like(v.block_free))]
        assert np.array_equal(answers[0], answers[1]) and answers[0].any() and not answers[0].all()
    assert sum(in_free_blocks(p) for p in g) > 50  # the fast path is taken for these


def test_a_ball_that_overlaps_unknown_space_is_never_admissible():
    """Positions whose centre voxel is seen free but whose ball reaches outside the
    camera's frustum (unseen space): not admissible; the same distance from the wall well
    inside the frustum is."""
    tsdf, cam = wall_map(2.0)  # 64 x 48, 58 degrees: at z = 1 the frustum ends at x = 0.55
    pred = MeasurementPredictor(tsdf, cam, sigma0=1.0, bounds=BOUNDS)
    inside, edge = np.array([[0.1, 0.0, 1.0]]), np.array([[0.45, 0.0, 1.0]])
    assert pred.known_free(inside, 0.2)[0]
    assert tsdf.query(edge)[2][0] == vx.VoxelState.SEEN_FREE  # its own voxel is known free
    assert not pred.known_free(edge, 0.2)[0]  # but part of its ball was never seen
    assert pred.known_free(edge, 0.05)[0]  # a smaller robot fits


def test_no_admissible_position_near_a_thin_obstacle_in_unseen_space():
    """A known free corridor seen by one camera, a 3 cm pole standing just outside its
    field of view.  Every admissible position keeps the robot radius from every surface
    (ground truth, evaluation only), and there are admissible positions near the pole."""
    import open3d as o3d

    from volexplore.scene import _box_mesh

    parts = [_box_mesh((-3, -3, -1.05), (3, 3, -1.0)), _box_mesh((-3, -3, 4.0), (3, 3, 4.05)),  # floor, far wall
             _box_mesh((0.62, -0.015, 1.0), (0.65, 0.015, 1.03))]  # pole: a thin bar across the corridor's side
    parts[-1] = _box_mesh((0.62, -1.0, 1.0), (0.65, 1.0, 1.03))
    mesh = parts[0]
    for p in parts[1:]:
        mesh += p
    scene = vx.Scene.from_mesh(mesh, "pole")
    cam = vx.PinholeCamera.from_fov(64, 48, 58.0, min_range=0.3, max_range=6.0)
    tsdf = vx.GaussianTSDF(VOXEL, trunc_pos=0.3)
    for _ in range(3):
        tsdf.integrate(scene.render_depth(cam, np.eye(4)), cam, np.eye(4))
    pred = MeasurementPredictor(tsdf, cam, sigma0=1.0, bounds=BOUNDS)
    g = np.stack(np.meshgrid(np.arange(-0.6, 0.61, 0.03), [0.0], np.arange(0.6, 1.6, 0.03), indexing="ij"),
                 -1).reshape(-1, 3)
    ok = pred.known_free(g, 0.2)
    assert ok.sum() > 20
    assert scene.distance(g[ok]).min() >= 0.2 - 1e-6
    near = np.linalg.norm(g[ok] - [0.63, 0.0, 1.0], axis=1).min()
    assert near < 0.5


@pytest.mark.parametrize("scene_name", ["circles", "furnished"])
def test_planning_never_reads_the_ground_truth(scene_name, monkeypatch):
    """The planner, the predictor and the frontier code see only the map: with every
    ground-truth method of the scene made to raise, a planning step, a prediction and a
    frontier goal still work."""
    from volexplore.scene import Scene

    scene = vx.Scene.load(scene_name)
    cfg = Config()
    cfg.explore.max_steps = 2
    cfg.sensor.width, cfg.sensor.height = 80, 60
    ex = Explorer(World(scene, cfg.seed), cfg)
    ex.run()
    for name in ("render_depth", "render_depth_batch", "distance", "occupied", "sample_surface", "free_start"):
        def forbidden(*args, _name=name, **kwargs):
            raise AssertionError(f"Scene.{_name} called while planning")
        monkeypatch.setattr(Scene, name, forbidden)
    monkeypatch.setattr(scene, "raycasting_scene", None)
    plan = ex.agent.planner.plan(ex.T_world_body)
    assert plan.num_nodes > 1
    ex.agent.predictor.predict(plan.node_poses[1:3] @ T_BODY_CAMERA)
    ex.agent.global_goals.plan(ex.T_world_body)  # the global layer: clusters, viewpoints, a step
    assert len(ex.agent.global_goals.goal.frontiers) > 0
    assert ex.agent.predictor.known_free(ex.T_world_body[None, :3, 3], cfg.robot.radius, body=ex.T_world_body[:3, 3]).all()


def test_the_planner_is_chosen_by_its_kind():
    """``[planner] kind`` picks the planner from the registry; an unknown kind is a
    configuration error that names the known ones (from a file, a dict, or the registry)."""
    import dataclasses

    from volexplore.config import config_from_dict
    from volexplore.errors import ConfigError
    from volexplore.planners import PLANNERS, build_planner
    from volexplore.predictor import MeasurementPredictor
    from volexplore.robot import build_primitives

    cfg = config_from_dict({"planner": {"kind": "mi_tree"}})
    tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3)
    predictor = MeasurementPredictor(tsdf, vx.PinholeCamera.from_fov(32, 24, 58.0, 45.0), 1.0,
                                     (np.zeros(3), np.ones(3)))
    primitives = build_primitives(cfg.motion, planar=False)
    assert list(PLANNERS) == ["mi_tree", "mi_greedy", "frontier", "nbv"]
    planner = build_planner(cfg, predictor, primitives, planar=False)
    assert isinstance(planner, TreePlanner) and planner.primitives == primitives
    with pytest.raises(ConfigError, match="planner.kind must be one of mi_tree"):
        config_from_dict({"planner": {"kind": "rrt"}})
    bogus = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner))
    bogus.planner.kind = "rrt"  # past the config's own check
    with pytest.raises(ConfigError, match="planner.kind must be one of mi_tree"):
        build_planner(bogus, predictor, primitives, planar=False)


def test_a_bonus_chooses_the_node_of_the_best_information_plus_bonus():
    """``TreePlanner.plan(T, bonus=...)`` (the global layer's progress term,
    ``frontier.progress_weight``): the best node maximises its path information (eq. 22) plus
    its bonus over the exhaustive tree (branch-and-bound is off, its bound knows no bonus);
    ``best_value`` stays the chosen path's information.  A bonus of zero chooses as the plain
    plan does; one that dwarfs the information chooses the node it favours."""
    ex = explorer_after(1, 4)
    pose = ex.T_world_body
    planner = TreePlanner(PlannerConfig(), ex.agent.planner.primitives, ex.agent.predictor, T_BODY_CAMERA, 0.2,
                          planar=True)
    plain = planner.plan(pose)
    zero = planner.plan(pose, bonus=lambda poses: np.zeros(len(poses)))
    assert zero.first_step == plain.first_step and zero.best_value == plain.best_value
    assert not np.isnan(zero.values).any()  # every node evaluated
    away = pose[:3, 0]  # the body's heading: reward standing far behind it
    bonus = lambda poses: -1e9 * ((poses[:, :3, 3] - pose[:3, 3]) @ away)  # noqa: E731
    pushed = planner.plan(pose, bonus=bonus)
    total = pushed.values + bonus(pushed.node_poses)
    best = int(np.argmax(total[1:])) + 1
    assert np.allclose(pushed.best_path[-1], pushed.node_poses[best])
    assert pushed.best_value == pushed.values[best]
    assert (pushed.best_path[-1, :3, 3] - pose[:3, 3]) @ away < 0  # it backs away


def _plan_arrays(plan):
    return (plan.first_step, plan.best_value, plan.horizon, plan.num_measurements, plan.node_poses.tobytes(),
            plan.parent.tobytes(), plan.primitive.tobytes(), np.nan_to_num(plan.values, nan=-7.0).tobytes())


def explorer_in_a_room(sensing_steps):
    """A generated furnished room (3D, the library defaults) after a few steps of its start's
    look-around: a partial 3D map."""
    from volexplore.scene import furnished_room

    cfg = Config(seed=0)
    cfg.explore.max_steps = sensing_steps
    ex = Explorer(World(vx.Scene.from_mesh(furnished_room(1), "furnished"), cfg.seed), cfg)
    ex.run()
    return ex


@pytest.mark.parametrize("planar", [True, False])
def test_a_plan_from_the_last_plans_pose_and_map_values_its_views_without_predicting_them(planar):
    """The progress term's plan follows the tree's own from the same pose on the same map
    (``Agent._guided``): it reuses that plan's tree and views (``_GrownTree``), predicting
    only the levels the first plan did not grow, and it is the plan a fresh planner makes,
    bit for bit.  From another pose, on a new version of the map, or with another
    configuration (the path recursion), the tree grows afresh."""
    ex = explorer_after(1, 4) if planar else explorer_in_a_room(4)
    pose = ex.T_world_body
    prims, pred = ex.agent.planner.primitives, ex.agent.predictor
    bonus = lambda poses: 0.3 * poses[:, 0, 3]  # noqa: E731  (a reward for going east)
    # INFOMIN 0: the tree's own plan stops at horizon 1, the progress term's grows on where
    # its best node has no information; 1e12: both grow to the deepest horizon.
    for info_min in (0.0, 1e12):
        cfg = PlannerConfig(horizon=1, max_horizon=3, info_min=info_min)
        kept = TreePlanner(cfg, prims, pred, T_BODY_CAMERA, 0.2, planar=planar)
        first = kept.plan(pose)
        assert first.num_nodes > 1 and first.predicted == first.num_nodes - 1
        again = kept.plan(pose, bonus=bonus)
        fresh = TreePlanner(cfg, prims, pred, T_BODY_CAMERA, 0.2, planar=planar).plan(pose, bonus=bonus)
        assert _plan_arrays(again) == _plan_arrays(fresh)
        assert again.predicted == max(0, fresh.num_nodes - first.num_nodes)  # the levels the first lacked
        assert kept.plan(pose).predicted == 0  # and the tree's own plan again
        moved = pose.copy()
        moved[0, 3] += 0.01
        other = kept.plan(moved)
        assert other.predicted == other.num_nodes - 1  # another pose: grown afresh
        assert kept.plan(moved).predicted == 0
        pred.tsdf._version += 1  # a new version of the map: grown afresh
        try:
            assert _plan_arrays(kept.plan(moved)) == _plan_arrays(other)
            assert kept.plan(pose).predicted == first.num_nodes - 1
        finally:
            pred.tsdf._version -= 1
        kept.config = dataclasses.replace(cfg, path_recursion=True)
        assert kept.plan(pose).predicted == first.num_nodes - 1
