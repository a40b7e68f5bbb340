"""The redesign into world, agent and evaluation (issue 10) is a pure refactor: the same
seed and configuration give the same run, bit for bit.  The expected figures were
computed by the code before it (main at ce5df87, whose 2D slice keeps eq. 7 as printed;
the branch matched 484fcb5 the same way before merging it): a short 2D run of the
circles scene and a short 3D run of two generated rooms.  The 3D run's map statistics were
pinned again (its trajectory unchanged) when the incidence factors' kernel stopped depending
on the order in which numba compiled the kernels (``kernels.integration._incidence_row``):
before, they differed by up to 0.7 % between processes; and again (trajectory unchanged, 0.6 %
fewer TSDF cells) when the widened band of the normal-corrected map stopped at the end of the
surface it belongs to (``kernels.integration.foot_seen_free``).  The 3D run was pinned anew
when the start's look-around made its tilted turns about the world's vertical
(``robot.turn_about_vertical``): the same 32 look-around steps, another trajectory, coverage
87.6 % against 79.6 % after 40 steps."""

import hashlib

import numpy as np
import pytest
import open3d as o3d

import volexplore as vx
from volexplore.config import config_from_dict
from volexplore.runner import run_exploration


def _box(lo, hi):
    box = o3d.geometry.TriangleMesh.create_box(*(np.subtract(hi, lo)))
    box.translate(lo)
    return box


def two_rooms():
    """Two 3 x 4 m rooms joined by a 1 m door, 2 m walls, a crate (as in test_explore3d)."""
    parts = [_box((0, 0, -0.1), (6, 4, 0)), _box((0, -0.1, 0), (6, 0, 2)), _box((0, 4, 0), (6, 4.1, 2)),
             _box((-0.1, 0, 0), (0, 4, 2)), _box((6, 0, 0), (6.1, 4, 2)),
             _box((2.95, 0, 0), (3.05, 1.5, 2)), _box((2.95, 2.5, 0), (3.05, 4, 2)), _box((0.8, 2.6, 0), (1.4, 3.2, 0.8))]
    mesh = parts[0]
    for p in parts[1:]:
        mesh += p
    return mesh


def fingerprint(summary: dict) -> dict:
    """The run's trajectory (as a hash of its float64 bytes) and exact map statistics."""
    traj = np.array(summary["trajectory"], dtype=np.float64)
    return {"steps": summary["steps"], "look_around_steps": summary["look_around_steps"],
            "trajectory_sha256": hashlib.sha256(traj.tobytes()).hexdigest()[:16],
            "entropy": summary["entropy"][-1], "tsdf_cells": summary["tsdf_cells"],
            "seen_cells": summary["seen_cells"], "coverage": summary["coverage"],
            "path_length_m": summary["path_length_m"], "min_clearance_m": summary["min_clearance_m"]}


def test_a_short_2d_run_is_the_one_before_the_redesign():
    # The library defaults of then (the 2D defaults are the Intel map's settings now, and the
    # global layer replaced the frontier goals, which this run never used)
    config = config_from_dict({"seed": 3, "explore": {"max_steps": 30}, "sensor": {"min_range": 0.5},
                               "motion": {"speeds": [0.0, 0.5]}, "frontier": {"enabled": False},
                               "planner": {"info_min": 1.0, "strict_clearance": True}})
    out = run_exploration(vx.Scene.load("circles"), config, scene_label="circles", progress=False)
    assert fingerprint(out) == {
        "steps": 30, "look_around_steps": 7, "trajectory_sha256": "62f54559c7647c76",
        "entropy": -16729.423220098226, "tsdf_cells": 4795, "seen_cells": 27569, "coverage": 0.7428837156868271,
        "path_length_m": 9.0, "min_clearance_m": 0.42485934495925903}


def test_a_short_3d_run_is_the_one_before_the_redesign():
    config = config_from_dict({"seed": 1, "sensor": {"kind": "camera", "width": 160, "height": 120,
                                                     "planning_scale": 0.25},
                               "planner": {"horizon": 2, "max_horizon": 3}, "explore": {"max_steps": 40},
                               "map": {"normal_corrected": True}})  # as recorded (exploration's default is off now)
    out = run_exploration(vx.Scene.from_mesh(two_rooms(), "rooms"), config, scene_label="rooms", progress=False)
    assert fingerprint(out) == {
        "steps": 40, "look_around_steps": 32, "trajectory_sha256": "5ba102050c2f881e",
        "entropy": -640306.088964211, "tsdf_cells": 153970, "seen_cells": 1166039,
        "coverage": 0.8762067190114557, "path_length_m": 2.4, "min_clearance_m": 0.4566275477409363}
    assert out["bounds_from"] == "scene"
