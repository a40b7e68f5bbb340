"""Predicting measurements from the map alone (Sec. III-B and the frontiers of Sec. V).

For a hypothetical sensor pose the predictor never looks at the ground-truth
scene: each ray's depth is the expected surface of the current map (eq. 12-13),
a frontier (the first unseen voxel next to seen space, a surface with the
pseudo-prior N(0, sigma_0^2)), or no return.  From the predicted depths it
derives, with the same association and truncation rules as the real
integration, the predicted measurement precision ``1 / zeta^2`` of every voxel
the view would touch (eq. 14).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .config import Config, SensorConfig, mode_default
from .errors import InputError
from .kernels import prediction as P
from .kernels.queries import ball_known_free, targets_in_sight, visible_targets, visible_unknown
from .kernels.voxels import MapView, Region
from .sensors import PinholeCamera, RowSensor, Sensor
from .tsdf import GaussianTSDF, sensor_params


@dataclass
class PredictedViews:
    """Predicted measurements of a batch of views, in compressed-row form.

    View ``v``'s measurements are ``keys/prior_var/meas_precision[offsets[v]:offsets[v+1]]``:
    a packed voxel index, the voxel's variance before the view (the map's, or the
    pseudo-prior for unseen voxels), and the precision ``1 / (w zeta^2)`` of its
    predicted measurement (eq. 14, with the taper of Sec. III-C)."""

    depth: np.ndarray  # (V, rays) predicted z-depth, NaN = no return
    kind: np.ndarray  # (V, rays) uint8: 0 no return, 1 surface, 2 frontier
    offsets: np.ndarray  # (V + 1,)
    keys: np.ndarray
    prior_var: np.ndarray
    meas_precision: np.ndarray
    gain: np.ndarray  # (V,) information of each view on its own (eq. 21, 22 with T = 1)
    depth_time_s: float = 0.0  #: the predicted depths' share of the call (eq. 12-13)
    band_time_s: float = 0.0  #: the band measurements' share (eq. 14), packing included

    @property
    def num_measurements(self) -> int:
        return int(self.offsets[-1])


class MeasurementBuffer:
    """Growable arrays into which predictions are packed one batch after another (a tree's
    levels), so that the tree's values read every measurement of a plan without copying
    them together; reused across plans (its pages are touched once)."""

    def __init__(self) -> None:
        self.keys = np.empty(0, dtype=np.int64)
        self.prior_var = np.empty(0, dtype=np.float64)
        self.meas_precision = np.empty(0, dtype=np.float64)
        self.size = 0  #: entries in use

    def clear(self) -> None:
        self.size = 0

    def reserve(self, extra: int) -> None:
        """Room for ``extra`` more entries (a larger copy of what is in use, if needed)."""
        need = self.size + int(extra)
        if need <= len(self.keys):
            return
        cap = max(need, 2 * len(self.keys))
        for name in ("keys", "prior_var", "meas_precision"):
            old = getattr(self, name)
            new = np.empty(cap, dtype=old.dtype)
            new[:self.size] = old[:self.size]
            setattr(self, name, new)


@dataclass
class PathPrecision:
    """What the earlier views of each view's path add to the map's precision, for the
    recursion after eq. (21): at step t of a path, eq. (13) weighs the voxels with
    sigma_{t-1}^-2, the map's precision plus the predicted ``1 / (w zeta^2)`` of steps 1 .. t-1
    (eq. 14; the means stay the map's, as the paper says).

    Node ``a``'s predicted measurements, sorted by key, are
    ``keys/precision[offsets[a]:offsets[a + 1]]``; ``earlier[v]`` lists the nodes before view
    ``v`` on its path (-1 pads)."""

    keys: np.ndarray  # int64
    precision: np.ndarray  # float64
    offsets: np.ndarray  # int64, (nodes + 1,)
    earlier: np.ndarray  # int64, (V, longest path before a view)

    @staticmethod
    def none(num_views: int) -> "PathPrecision":
        """Every view from the map alone (no earlier views)."""
        return PathPrecision(np.zeros(0, np.int64), np.zeros(0), np.zeros(1, np.int64),
                             np.full((num_views, 0), -1, np.int64))

    def as_tuple(self) -> tuple:
        return (self.keys, self.precision, self.offsets, self.earlier)


class MeasurementPredictor:
    """Predicts the measurements of hypothetical views from a :class:`GaussianTSDF`.

    Args:
        tsdf: the map (only read).
        sensor: the sensor used for prediction (often a reduced-resolution copy of
            the mapping sensor).
        sigma0: pseudo-prior standard deviation of unseen voxels (Sec. V), metres.
        bounds: exploration bounds ``(lo (3,), hi (3,))``: voxels outside are
            never frontiers and rays stop there.
        strict_clearance: the collision check keeps the radius between voxel centres too
            (see :func:`volexplore.kernels.queries.ball_known_free`).
    """

    def __init__(self, tsdf: GaussianTSDF, sensor: Sensor, sigma0: float,
                 bounds: tuple[np.ndarray, np.ndarray], chunk: int = 32, strict_clearance: bool = True) -> None:
        if not (math.isfinite(sigma0) and sigma0 > 0):
            raise InputError(f"sigma0 must be a finite number > 0, got {sigma0!r}")
        self.tsdf = tsdf
        self.sensor = sensor
        self.sigma0 = float(sigma0)
        self.lo = np.asarray(bounds[0], dtype=np.float64)
        self.hi = np.asarray(bounds[1], dtype=np.float64)
        self.chunk = chunk
        self.strict_clearance = bool(strict_clearance)
        self.kind, self.params = sensor_params(sensor)
        self.rays = np.ascontiguousarray(sensor.ray_directions().reshape(-1, 3), dtype=np.float64)
        # The box of blocks covering the bounds: the band measurements live there.
        res, vs = tsdf.block_resolution, tsdf.voxel_size
        self.block_lo = np.floor(np.floor(self.lo / vs) / res).astype(np.int64)
        self.block_n = np.floor(np.ceil(self.hi / vs) / res).astype(np.int64) - self.block_lo + 1
        # Blocks per view are bounded by the band samples (one per voxel along each ray).
        band = tsdf.trunc_pos + tsdf.trunc_neg / (tsdf.incidence_floor if tsdf.normal_corrected else 1.0)
        samples = int(math.ceil(band * np.linalg.norm(self.rays, axis=1).max() / vs)) + 2
        self.max_blocks = int(min(np.prod(self.block_n), len(self.rays) * samples))
        self.voxels_per_block = res ** 2 if tsdf.slice_height is not None else res ** 3
        # where the planner looks, as the kernels take it (the slice's layer: NaN in 3D)
        self.region = Region(self.lo, self.hi, float(tsdf.layer_z), self.block_lo, self.block_n)
        self.model = tsdf.band_model(float(sensor.noise_coeff))  # the integration's, repeated (eq. 14)
        self._view: MapView | None = None
        #: the map's version (:attr:`GaussianTSDF.version`) at the snapshot; None before the first
        self.map_version: int | None = None
        # the strict collision rule's memo of the voxels beside the surface, for the snapshot
        self._beside: np.ndarray | None = None
        self._work = (np.empty(0, np.int64), np.empty(0), np.empty(0))

    def refresh(self) -> None:
        """Take a new snapshot of the map (call after every integration)."""
        self._view = self.tsdf.view()
        self.map_version = self.tsdf.version
        self._beside = None

    def predict(self, poses: np.ndarray, path: PathPrecision | None = None,
                into: MeasurementBuffer | None = None) -> PredictedViews:
        """Predicted measurements of views from ``poses`` (V, 4, 4) world-from-sensor:
        the depths of every view (eq. 12-13), then the band measurements (eq. 14) chunk
        by chunk through a reused workspace, packed into the result as they come.

        ``path``: the earlier views of each view's path, whose predicted precisions the
        depths of eq. (13) weigh in (the recursion after eq. 21); None: the map's alone.
        ``into``: the buffer the measurements are appended to (the result's arrays are views
        of it, valid until the buffer is cleared); None: arrays of the result's own."""
        if self._view is None:
            self.refresh()
        poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        if path is None:
            path = PathPrecision.none(len(poses))
        elif path.earlier.shape[0] != len(poses):
            raise InputError(f"path: {path.earlier.shape[0]} rows of earlier views for {len(poses)} poses")
        t0 = time.perf_counter()
        depth, kind, factors, normals, blocks, num_blocks = P.predict_depths(
            self.kind, self.params, self.rays, poses, self._view, self.region, float(self.sensor.min_range),
            float(self.sensor.max_range), self.model, self.max_blocks, path.as_tuple())
        t1 = time.perf_counter()
        # Each view may write at most every voxel of its blocks: the result is allocated for
        # that bound (its pages are only touched where measurements land).
        bound = np.zeros(len(poses) + 1, dtype=np.int64)
        np.cumsum(num_blocks * self.voxels_per_block, out=bound[1:])
        into = MeasurementBuffer() if into is None else into
        into.reserve(int(bound[-1]))
        base = into.size
        offsets = np.zeros(len(poses) + 1, dtype=np.int64)
        gain = np.zeros(len(poses))
        for a in range(0, len(poses), self.chunk):
            b = min(a + self.chunk, len(poses))
            local = bound[a:b + 1] - bound[a]
            if len(self._work[0]) < local[-1]:  # a workspace reused across calls (no page faults)
                self._work = tuple(np.empty(int(local[-1] * 1.25), dtype=d) for d in (np.int64, np.float64, np.float64))
            counts, gain[a:b] = P.band_measurements(
                self.kind, self.params, poses[a:b], depth[a:b], factors[a:b], normals[a:b], blocks[a:b],
                num_blocks[a:b], local, self._view, self.region, self.model, self.sigma0 ** 2, self._work)
            np.cumsum(counts, out=offsets[a + 1:b + 1])
            offsets[a + 1:b + 1] += offsets[a]
            P.pack(local, counts, *self._work, offsets[a:b] + base, into.keys, into.prior_var, into.meas_precision)
        total = int(offsets[-1])
        into.size = base + total
        part = slice(base, base + total)
        return PredictedViews(depth, kind, offsets, into.keys[part], into.prior_var[part], into.meas_precision[part],
                              gain, t1 - t0, time.perf_counter() - t1)

    def visible_unknown(self, poses: np.ndarray, stride: int = 1) -> np.ndarray:
        """The number of unknown voxels each view from ``poses`` (V, 4, 4) world-from-sensor
        would see: the volumetric gain of next-best-view planning (see
        :func:`volexplore.kernels.queries.visible_unknown`; ``stride``: the lattice step)."""
        if self._view is None:
            self.refresh()
        poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        return visible_unknown(self.kind, self.params, poses, float(self.sensor.min_range),
                               float(self.sensor.max_range), self._view, self.region, int(stride))

    def visible_targets(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """How many of the voxels centred at ``targets`` (T, 3) a level turn in place at each
        of ``origins`` (V, 3), world frame, sees: within the sensor's range and vertical
        field of view, its line of sight through the map crossing no surface
        (:func:`volexplore.kernels.queries.visible_targets`)."""
        return visible_targets(np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 3),
                               *self._sight_rule(targets))

    def targets_in_sight(self, origin: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Which of the voxels centred at ``targets`` (T, 3) a level turn in place at ``origin``
        (3,), world frame, sees (the rule of :meth:`visible_targets`): a bool per target."""
        return targets_in_sight(np.ascontiguousarray(origin, dtype=np.float64).reshape(3), *self._sight_rule(targets))

    def _sight_rule(self, targets: np.ndarray) -> tuple:
        """The targets and the rule's arguments after the origins, as the sight kernels take them."""
        if self._view is None:
            self.refresh()
        s = self.sensor
        return (np.ascontiguousarray(targets, dtype=np.float64).reshape(-1, 3), float(s.min_range),
                float(s.max_range), float(s.vertical_slope), self._view, self.tsdf.slice_height is not None)

    def known_free(self, points: np.ndarray, radius: float, body: np.ndarray | None = None) -> np.ndarray:
        """Whether the robot (a ball of ``radius``) may stand at each point (N, 3); see
        :func:`volexplore.kernels.queries.ball_known_free` for the rule.

        ``body``: the robot's current position; its own ball counts as free (it stands
        there), so that a noisy reading inside the body cannot trap it."""
        if self._view is None:
            self.refresh()
        v = self._view
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        # C-contiguous, as every kernel's arguments: a column of a pose is a strided view, and
        # numba would compile (and cache) a second specialisation for it.
        body = np.full(3, np.inf) if body is None else np.ascontiguousarray(body, dtype=np.float64).reshape(3)
        size = len(v.state) if self.strict_clearance else 0  # 2D's plain rule asks nothing
        if self._beside is None or len(self._beside) != size:  # a new snapshot: nothing asked yet
            self._beside = np.zeros(size, dtype=np.uint8)
        return ball_known_free(pts, float(radius), v, self.region, body, self.strict_clearance, self._beside)


def planning_sensor(sensor: Sensor, scale: float) -> Sensor:
    """A reduced-resolution copy of ``sensor`` for prediction."""
    if isinstance(sensor, PinholeCamera):
        return sensor.scaled(scale)
    if isinstance(sensor, RowSensor):
        return RowSensor(max(2, int(round(sensor.num_rays * scale))), sensor.hfov_deg, sensor.min_range,
                         sensor.max_range, sensor.noise_coeff, sensor.noise_model)
    raise InputError(f"unknown sensor type {type(sensor).__name__}")


def planning_scale(config: SensorConfig, sensor: Sensor) -> float:
    """The resolution factor of the prediction sensor (``sensor.planning_scale``; default
    0.05 for the camera, 0.125 for the row sensor)."""
    if config.planning_scale is not None:
        return config.planning_scale
    return 0.05 if isinstance(sensor, PinholeCamera) else 0.125


def build_predictor(config: Config, tsdf: GaussianTSDF, sensor: Sensor,
                    bounds: tuple[np.ndarray, np.ndarray]) -> MeasurementPredictor:
    """The predictor that ``config`` describes, over ``tsdf``, for a reduced copy of the
    mapping ``sensor``, within the exploration ``bounds`` (lo (3,), hi (3,), world frame)."""
    return MeasurementPredictor(tsdf, planning_sensor(sensor, planning_scale(config.sensor, sensor)),
                                config.planner.sigma0, bounds,
                                strict_clearance=mode_default(config.planner.strict_clearance, "planner.strict_clearance",
                                                              planar=isinstance(sensor, RowSensor)))
