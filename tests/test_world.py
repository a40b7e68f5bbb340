"""The world: the exploration bounds the runner gives the agent, and where they came from."""

import numpy as np
import pytest

import volexplore as vx
from volexplore.config import config_from_dict
from volexplore.errors import VolexploreError
from volexplore.world import World, exploration_bounds


def test_bounds_come_from_the_config_or_the_scene_and_say_which():
    world = World(vx.Scene.load("circles"), seed=0)
    scene_lo, scene_hi = world.bounds
    (lo, hi), source = exploration_bounds(config_from_dict({}), world)
    assert source == "scene" and np.array_equal(lo, scene_lo) and np.array_equal(hi, scene_hi)
    given = config_from_dict({"explore": {"bounds_min": [1.0, 1.0, 0.0], "bounds_max": [5.0, 5.0, 1.0]}})
    (lo, hi), source = exploration_bounds(given, world)
    assert source == "config" and lo.tolist() == [1.0, 1.0, 0.0] and hi.tolist() == [5.0, 5.0, 1.0]
    (lo, hi), source = exploration_bounds(config_from_dict({"explore": {"bounds_min": [1.0, 1.0, 0.0]}}), world)
    assert source == "config+scene" and lo.tolist() == [1.0, 1.0, 0.0] and np.array_equal(hi, scene_hi)
    with pytest.raises(VolexploreError, match="empty"):
        exploration_bounds(config_from_dict({"explore": {"bounds_min": [20.0, 0.0, 0.0]}}), world)


def test_the_start_is_placed_by_the_world_inside_the_bounds():
    world = World(vx.Scene.load("circles"), seed=0)
    config = config_from_dict({})
    bounds, _ = exploration_bounds(config, world)
    T = world.start_pose(config, bounds)
    assert np.all(T[:3, 3] >= bounds[0]) and np.all(T[:3, 3] <= bounds[1])
    assert T[2, 3] == world.slice_height and world.clearance(T[None, :3, 3]) >= config.robot.radius
