"""Reconstruction quality against the ground-truth scene.

Ground truth is used here for *evaluation only*; nothing in the mapping or
planning pipeline reads it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

from .kernels.queries import ball_known_free
from .kernels.voxels import Region
from .scene import Scene
from .sensors import PinholeCamera, RowSensor, Sensor
from .tsdf import VoxelState


#: Distances (m) at which completeness is reported besides the main threshold.
COMPLETENESS_THRESHOLDS: tuple[float, ...] = (0.01, 0.025, 0.05, 0.10)


@dataclass(frozen=True)
class SurfaceQuality:
    """Accuracy and completeness of a reconstructed surface."""

    accuracy_m: float  # mean distance from the reconstruction to the ground truth
    completeness: float  # fraction of the observed ground truth within `threshold_m`
    threshold_m: float
    num_observed: int  # ground-truth samples that the views saw
    #: completeness at each of :data:`COMPLETENESS_THRESHOLDS` (threshold in m -> fraction)
    completeness_at: dict[float, float] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"accuracy_m": self.accuracy_m, "completeness": self.completeness,
                "threshold_m": self.threshold_m, "num_observed": self.num_observed,
                "completeness_at": {f"{t:g}": c for t, c in self.completeness_at.items()}}


def mesh_samples(mesh: o3d.geometry.TriangleMesh, n: int, seed: int = 0) -> np.ndarray:
    """``n`` area-uniform samples on a triangle mesh (seeded)."""
    vertices = np.asarray(mesh.vertices)
    triangles = np.asarray(mesh.triangles)
    if len(triangles) == 0:
        return np.zeros((0, 3))
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    # The same samples whatever order the triangles come in (Open3D's parallel marching cubes
    # emits them in no fixed order): triangles sorted by centroid.
    centroid = np.round((a + b + c) / 3.0, 9)
    order = np.lexsort(centroid.T[::-1])
    a, b, c = a[order], b[order], c[order]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(triangles), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    return (1 - s)[:, None] * a[tri] + (s * (1 - r2))[:, None] * b[tri] + (s * r2)[:, None] * c[tri]


def distance_to_mesh(mesh: o3d.geometry.TriangleMesh, points: np.ndarray) -> np.ndarray:
    """Unsigned distance from ``points`` to ``mesh`` (inf for an empty mesh)."""
    if len(mesh.triangles) == 0:
        return np.full(len(points), np.inf)
    rc = o3d.t.geometry.RaycastingScene()
    rc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    query = o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32))
    return rc.compute_distance(query).numpy().astype(np.float64)


def visible_mask(points: np.ndarray, sensor: Sensor, T_world_sensor: np.ndarray,
                 true_depth: np.ndarray, tol: float) -> np.ndarray:
    """Which world ``points`` lie on the surface that a noise-free reading ``true_depth``
    from ``T_world_sensor`` saw (nearest ray, z-depth within ``tol``)."""
    R, t = T_world_sensor[:3, :3], T_world_sensor[:3, 3]
    pc = (points - t) @ R
    z = pc[:, 2]
    ok = z > 1e-6
    zs = np.where(ok, z, 1.0)
    if isinstance(sensor, PinholeCamera):
        u = np.rint(sensor.fx * pc[:, 0] / zs + sensor.cx).astype(np.int64)
        v = np.rint(sensor.fy * pc[:, 1] / zs + sensor.cy).astype(np.int64)
        ok &= (u >= 0) & (u < sensor.width) & (v >= 0) & (v < sensor.height)
        d = np.full(len(points), np.nan)
        d[ok] = true_depth[v[ok], u[ok]]
    elif isinstance(sensor, RowSensor):
        ang = sensor.angles
        j = np.rint((np.arctan2(pc[:, 0], zs) - ang[0]) / (ang[1] - ang[0])).astype(np.int64)
        ok &= (j >= 0) & (j < sensor.num_rays) & (np.abs(pc[:, 1]) <= tol)
        d = np.full(len(points), np.nan)
        d[ok] = true_depth[j[ok]]
    else:  # pragma: no cover - guarded by the sensor types
        raise TypeError(type(sensor))
    with np.errstate(invalid="ignore"):
        return ok & (np.abs(d - z) <= tol)


def observed_surface(scene: Scene, sensor: Sensor, poses: np.ndarray, *, num_samples: int = 1_000_000,
                     tol: float = 0.05, seed: int = 0) -> np.ndarray:
    """Ground-truth surface samples that at least one of the views at ``poses`` saw."""
    samples = scene.sample_surface(num_samples, seed=seed)
    seen = np.zeros(len(samples), dtype=bool)
    depths = scene.render_depth_batch(sensor, np.asarray(poses))
    for T, depth in zip(poses, depths):
        seen |= visible_mask(samples, sensor, T, depth, tol)
    return samples[seen]


def surface_quality(reconstruction: o3d.geometry.TriangleMesh, scene: Scene, observed: np.ndarray,
                    threshold: float, *, num_samples: int = 100_000, seed: int = 0) -> SurfaceQuality:
    """Accuracy (mean distance from the reconstruction to the ground truth) and completeness
    (fraction of the ``observed`` ground truth within ``threshold`` of the reconstruction,
    and within each of :data:`COMPLETENESS_THRESHOLDS`)."""
    recon = mesh_samples(reconstruction, num_samples, seed)
    accuracy = float(np.mean(scene.distance(recon))) if len(recon) else float("nan")
    if len(observed):
        gap = distance_to_mesh(reconstruction, observed)
        complete = float(np.mean(gap <= threshold))
        at = {t: float(np.mean(gap <= t)) for t in COMPLETENESS_THRESHOLDS}
    else:
        complete = float("nan")
        at = {t: float("nan") for t in COMPLETENESS_THRESHOLDS}
    return SurfaceQuality(accuracy, complete, threshold, int(len(observed)), at)


@dataclass(frozen=True)
class ReconstructionQuality:
    """Reconstruction quality of a 3D map against the observable ground truth, and the
    map's memory against the volume it has seen."""

    accuracy_m: float  #: mean distance from the extracted surface to the ground-truth mesh
    completeness: float  #: fraction of the observable ground-truth surface within ``threshold_m`` of it
    threshold_m: float  #: two voxels
    map_blocks: int  #: allocated voxel blocks
    map_bytes: int  #: bytes of the map's voxel buffers
    seen_volume_m3: float  #: volume of the voxels observed at all (seen free or TSDF)
    #: completeness at each of :data:`COMPLETENESS_THRESHOLDS` (threshold in m -> fraction)
    completeness_at: dict[float, float] = field(default_factory=dict)

    def metrics(self) -> dict[str, float]:
        """The quality as scalar metrics (for recordings and summaries); completeness within
        each threshold as ``completeness_10mm``, ``completeness_25mm``, ..."""
        return {"accuracy_m": self.accuracy_m, "completeness": self.completeness,
                **{f"completeness_{t * 1000:g}mm": c for t, c in self.completeness_at.items()},
                "map_blocks": float(self.map_blocks), "map_bytes": float(self.map_bytes),
                "seen_volume_m3": self.seen_volume_m3}


def reconstruction_quality(tsdf, scene: Scene, observable_surface: np.ndarray, *, num_samples: int = 100_000,
                           seed: int = 0) -> ReconstructionQuality:
    """Accuracy and completeness of ``tsdf``'s extracted surface (Open3D marching cubes at
    the zero crossing of the mean) against ``scene``: accuracy is the mean distance of
    ``num_samples`` area samples of the extracted surface to the ground-truth mesh;
    completeness the fraction of ``observable_surface`` (ground-truth surface points that
    the robot could observe at all, :class:`~volexplore.coverage.ObservableSet`) within
    two voxels of the extracted surface."""
    quality = surface_quality(tsdf.extract_mesh(), scene, observable_surface, 2.0 * tsdf.voxel_size,
                              num_samples=num_samples, seed=seed)
    return ReconstructionQuality(quality.accuracy_m, quality.completeness, quality.threshold_m, tsdf.num_blocks,
                                 tsdf.memory_bytes, tsdf.num_seen_cells * tsdf.voxel_size ** 3,
                                 quality.completeness_at)


@dataclass(frozen=True)
class CollisionRuleCheck:
    """The collision rule (Sec. VI, :func:`volexplore.kernels.queries.ball_known_free`)
    against ground truth: how many of the positions it admits lie within the robot's
    radius of the scene's surface."""

    radius: float  #: the robot's radius, m
    strict: bool  #: the strict rule (3D) or the plain one
    num_positions: int  #: positions tried
    num_admitted: int  #: positions the rule admits
    clearances: np.ndarray  #: ground-truth distance to the surface of each admitted position, m

    @property
    def num_violations(self) -> int:
        """Admitted positions nearer the surface than ``radius``."""
        return int(np.count_nonzero(self.clearances < self.radius))

    @property
    def min_clearance(self) -> float:
        return float(self.clearances.min()) if len(self.clearances) else float("nan")


def check_collision_rule(tsdf, scene: Scene, radius: float, *, strict: bool = True, num_positions: int = 200_000,
                         spread: float = 0.3, seed: int = 0) -> CollisionRuleCheck:
    """Try the collision rule on ``num_positions`` positions near the map's seen-free voxels
    (a seen-free voxel centre drawn at random, moved by up to ``spread`` on each axis: where
    admitted positions can lie) and measure each admitted one's distance to ``scene``'s
    surface.  The robot stands nowhere (no voxel is exempt); the bounds are the map's."""
    free = tsdf.voxels(VoxelState.SEEN_FREE)[0]
    if len(free) == 0:
        return CollisionRuleCheck(radius, strict, 0, 0, np.zeros(0))
    rng = np.random.default_rng(seed)
    pts = free[rng.integers(0, len(free), num_positions)] + rng.uniform(-spread, spread, (num_positions, 3))
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    if tsdf.slice_height is not None:
        pts[:, 2] = tsdf.layer_z
    lo, hi = pts.min(axis=0) - radius, pts.max(axis=0) + radius
    region = Region(lo, hi, float(tsdf.layer_z), np.zeros(3, np.int64), np.ones(3, np.int64))
    view = tsdf.view()
    beside = np.zeros(len(view.state) if strict else 0, dtype=np.uint8)
    ok = ball_known_free(pts, float(radius), view, region, np.full(3, np.inf), bool(strict), beside)
    return CollisionRuleCheck(float(radius), bool(strict), num_positions, int(ok.sum()), scene.distance(pts[ok]))
