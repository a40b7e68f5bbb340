"""Mapping along a scripted trajectory, and Open3D's native TSDF as a peer.

This is the pipeline without planning: sense, integrate, repeat.  The views of
:func:`scripted_views` are chosen from the scene's free space (a demo
trajectory, not a planner), then :func:`map_views` fuses noisy readings into a
:class:`~volexplore.tsdf.GaussianTSDF` and, for comparison, into Open3D's own
``VoxelBlockGrid.integrate`` (constant weights, symmetric truncation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from .evaluation import SurfaceQuality, observed_surface, surface_quality
from .robot import sensor_pose
from .scene import Scene
from .se3 import pose_from_xyz_yaw, so3_exp
from .sensors import PinholeCamera
from .tsdf import GaussianTSDF

o3c = o3d.core


def look_pose(x: float, y: float, z: float, yaw: float, pitch: float = 0.0) -> np.ndarray:
    """World-from-camera pose of a camera on a body at ``(x, y, z)`` with ``yaw``,
    tilted by ``pitch`` (radians, positive looks down)."""
    T_body = pose_from_xyz_yaw(x, y, z, yaw)
    T_body[:3, :3] = T_body[:3, :3] @ so3_exp([0.0, pitch, 0.0])
    return sensor_pose(T_body)


def scripted_views(scene: Scene, num_views: int = 24, *, clearance: float = 0.5, spacing: float = 1.0,
                   heights: tuple[float, float] = (1.0, 1.3), pitches: tuple[float, float] = (-0.3, 0.2),
                   seed: int = 0) -> np.ndarray:
    """Camera poses (num_views, 4, 4): panoramas at up to three free spots around the
    scene's start position, turning 360 degrees at each, at heights drawn from
    ``heights`` above the floor under the start and with pitches drawn from ``pitches``
    (radians, positive looks down), seeded.

    Uses ground truth (free space with ``clearance``, the floor's height by a ray cast
    straight down) to place the spots: this is a scripted trajectory for mapping demos,
    not exploration."""
    rng = np.random.default_rng(seed)
    start = scene.free_start(clearance)[:3, 3]
    down = o3d.core.Tensor(np.array([[*start, 0.0, 0.0, -1.0]], dtype=np.float32))
    t_floor = float(scene.raycasting_scene.cast_rays(down)["t_hit"].numpy()[0])
    floor = start[2] - t_floor if math.isfinite(t_floor) else float(scene.bounds[0][2])
    spots = [start]
    for dx, dy in ((spacing, 0.0), (-spacing, 0.0), (0.0, spacing), (0.0, -spacing)):
        p = start + np.array([dx, dy, 0.0])
        if len(spots) < 3 and scene.distance(p[None])[0] >= clearance:
            spots.append(p)
    per_spot = math.ceil(num_views / len(spots))
    poses = []
    for s, p in enumerate(spots):
        for k in range(per_spot):
            yaw = 2.0 * math.pi * k / per_spot + s * 0.3
            z = floor + rng.uniform(*heights)
            poses.append(look_pose(p[0], p[1], z, yaw, rng.uniform(*pitches)))
    return np.stack(poses[:num_views])


class Open3DNativeTSDF:
    """Open3D's ``VoxelBlockGrid.integrate``: the peer in benchmarks and accuracy checks.

    Its truncation is symmetric, ``trunc_voxel_multiplier * voxel_size`` on both sides."""

    def __init__(self, voxel_size: float, trunc: float, block_resolution: int = 8, block_count: int = 20_000):
        self.voxel_size = voxel_size
        self.trunc_multiplier = trunc / voxel_size
        self.grid = o3d.t.geometry.VoxelBlockGrid(
            ["tsdf", "weight"], [o3c.float32, o3c.float32], [1, 1], voxel_size, block_resolution,
            block_count, o3c.Device("CPU:0"))

    def integrate(self, depth: np.ndarray, camera: PinholeCamera, T_world_sensor: np.ndarray) -> None:
        # Open3D reads 0 as "no depth": NaN and REP 117's +-inf all become 0.
        depth_t = o3d.t.geometry.Image(o3c.Tensor.from_numpy(
            np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)))
        # Open3D shoots rays through pixel centres at (u + 0.5, v + 0.5): shift the principal point.
        K = camera.intrinsic_matrix.copy()
        K[0, 2] += 0.5
        K[1, 2] += 0.5
        intrinsic = o3c.Tensor(K, o3c.float64)
        extrinsic = o3c.Tensor(np.linalg.inv(T_world_sensor), o3c.float64)
        try:
            blocks = self.grid.compute_unique_block_coordinates(
                depth_t, intrinsic, extrinsic, 1.0, camera.max_range, self.trunc_multiplier)
        except RuntimeError as exc:
            if "No block is touched" in str(exc):
                return  # Open3D refuses a frame whose few returns touch no block
            raise
        self.grid.integrate(blocks, depth_t, intrinsic, extrinsic, 1.0, camera.max_range,
                            self.trunc_multiplier)

    def extract_mesh(self, weight_threshold: float = 0.5) -> o3d.geometry.TriangleMesh:
        """Marching cubes over voxels of at least ``weight_threshold`` observations (each
        observation adds 1: 0.5 = observed at least once, Open3D's examples use 1 to 3)."""
        return self.grid.extract_triangle_mesh(weight_threshold=weight_threshold).to_legacy()


#: Open3D native weight thresholds compared by :func:`map_views`: observed at least once, and twice.
NATIVE_WEIGHT_THRESHOLDS: tuple[float, ...] = (0.5, 1.0)


@dataclass
class MappingResult:
    tsdf: GaussianTSDF
    mesh: o3d.geometry.TriangleMesh
    quality: SurfaceQuality
    native_quality: dict[float, SurfaceQuality]  #: Open3D native, per weight threshold
    poses: np.ndarray

    def summary(self) -> dict:
        return {
            "views": int(len(self.poses)),
            "voxel_size_m": self.tsdf.voxel_size,
            "gaussian_tsdf": self.quality.as_dict(),
            "open3d_native": {f"weight_threshold_{w:g}": q.as_dict() for w, q in self.native_quality.items()},
            "tsdf_cells": self.tsdf.num_tsdf_cells,
            "seen_cells": self.tsdf.num_seen_cells,
            "entropy": self.tsdf.entropy(),
            "blocks": self.tsdf.num_blocks,
            "memory_bytes": self.tsdf.memory_bytes,
        }


def map_views(scene: Scene, camera: PinholeCamera, poses: np.ndarray, tsdf: GaussianTSDF,
              rng: np.random.Generator) -> MappingResult:
    """Fuse one noisy reading per pose into ``tsdf`` and into Open3D's native TSDF,
    then measure both reconstructions against the ground truth."""
    native = Open3DNativeTSDF(tsdf.voxel_size, tsdf.trunc_pos)
    for T in poses:
        depth = scene.render_depth(camera, T, rng=rng)
        tsdf.integrate(depth, camera, T)
        native.integrate(depth, camera, T)
    observed = observed_surface(scene, camera, poses, tol=tsdf.voxel_size)
    mesh = tsdf.extract_mesh()
    threshold = 2.0 * tsdf.voxel_size
    quality = surface_quality(mesh, scene, observed, threshold)
    native_quality = {w: surface_quality(native.extract_mesh(w), scene, observed, threshold)
                      for w in NATIVE_WEIGHT_THRESHOLDS}
    return MappingResult(tsdf, mesh, quality, native_quality, poses)
