"""Record an exploration run to a Rerun ``.rrd`` file (one file per run).

The file holds everything needed to replay the run in the Rerun viewer and to
draw the paper's figures offline (:mod:`volexplore.report`): the configuration,
the per-step metrics (Fig. 5), the robot and sensor poses, depth data, the map
(2D images like Figs. 3-4, or a 3D mesh and TSDF points) and the planner's tree.

Timelines: ``step`` (sequence, one per planning/sensing step) and ``sim_time``
(duration, simulated seconds).  Every ``log_*`` call is stamped with the time set
by the latest :meth:`Recorder.log_step` (step 0, 0 s before the first one), so
call ``log_step`` first and then the other ``log_*`` calls of that step.

Entity paths::

    world                    ViewCoordinates (right-handed, z up), static
    world/scene              ground-truth mesh (Mesh3D, grey), static
    world/robot              body pose (Transform3D); world/robot/body: a box, static
    world/trajectory/NNNN    path so far (LineStrips3D) in buckets of 100 poses
    world/sensor             sensor pose (Transform3D) + Pinhole (camera runs)
    world/sensor/depth       DepthImage (uint16 millimetres, meter=1000)
    world/returns            row-sensor returns in world coordinates (Points3D)
    world/map/mesh           map surface (Mesh3D)
    world/map/tsdf_points    TSDF voxel centres coloured by log10 variance (Points3D)
                             + their variances (AnyValues ``variance``)
    world/map/frontiers      frontier points coloured by cluster (Points3D; ``cluster`` AnyValues)
    world/goal/target        the global layer's target cluster, wavefront cell centres (Points3D)
    world/goal/viewpoints    its viewpoints: cells a look-around there sees it from (Points3D)
    world/goal/tour          the tour through the clusters (``frontier.order = "tour"``): the
                             robot, then one viewpoint per cluster (LineStrips3D); all three
                             empty on steps the tree chose
    world/plan/tree          planner tree edges (LineStrips3D, thin white)
    world/plan/path          chosen path (LineStrips3D, thick)
    map/mean, map/variance   2D map images (Image, RGB uint8, +y up)
    map/mean/robot, map/variance/robot   robot position on the images (Points2D)
    map/info                 extent and colour scales of the images (AnyValues)
    scene/occupancy          ground-truth occupancy image (Image), static
    sensor/ranges            ranges of a row sensor (BarChart)
    metrics/<name>           one Scalars series per metric
    log                      TextLog
    __properties/config      the run configuration as JSON (AnyValues ``json``)
    __properties/volexplore  format version and 2D/3D flag (AnyValues)

The trajectory and the returns live beside ``world/robot`` / ``world/sensor``,
not below them: a child entity is drawn in its parent's frame, and they are in
world coordinates.

Size: scalars, poses and the trajectory cost a few kB per step; images, depth,
meshes and point clouds cost 0.1-2 MB each, so the caller logs them every few
steps.  ``RERUN=off`` in the environment makes every call a no-op and writes no
file.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import uuid
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .errors import InputError, VolexploreError

__all__ = [
    "Recorder",
    "FORMAT_VERSION",
    "MEAN_LUT",
    "VARIANCE_LUT",
    "UNKNOWN_RGB",
    "FREE_VARIANCE_RGB",
    "colorize_mean",
    "colorize_log_variance",
]

FORMAT_VERSION = 1
APPLICATION_ID = "volexplore"

# Voxel states of the 2D map; the same numbers as volexplore.tsdf.VoxelState
# (kept here so that the recorder and the report do not import Open3D).
UNKNOWN, SEEN_FREE, TSDF = 0, 1, 2

MAX_POINTS = 50_000
MAX_TREE_SEGMENTS = 5_000
MAX_DEPTH_WIDTH = 320
TRAJECTORY_BUCKET = 100
KNOWN_METRICS = ("entropy", "average_entropy", "tsdf_cells", "seen_cells", "coverage",
                 "plan_time_s", "path_length_m", "accuracy_m", "completeness", "map_bytes", "map_blocks",
                 "seen_volume_m3", "tree_nodes", "nodes_expanded", "nodes_predicted", "nodes_pruned", "plan_expand_s",
                 "plan_depths_s", "plan_band_s",
                 "plan_values_s")

UNKNOWN_RGB = np.array([128, 128, 128], np.uint8)
FREE_VARIANCE_RGB = np.array([255, 255, 255], np.uint8)
SCENE_RGB = [170, 170, 170]
MAP_MESH_RGB = [120, 170, 230]
ROBOT_RGB = [40, 200, 60]


#: Colours of frontier clusters (cluster k gets colour k mod 8), orange first (the largest).
CLUSTER_COLORS = np.array([[255, 160, 0], [0, 150, 255], [230, 50, 200], [120, 200, 0], [255, 230, 0],
                           [0, 210, 190], [150, 90, 255], [200, 110, 60]], dtype=np.uint8)


def _lut(anchors: list[tuple[int, int, int]], n: int = 256) -> np.ndarray:
    a = np.asarray(anchors, np.float64)
    x = np.linspace(0.0, 1.0, len(a))
    t = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(t, x, a[:, c]) for c in range(3)], axis=1).round().astype(np.uint8)


# Diverging red (negative SDF: behind the surface) - white (0) - blue (positive: free side),
# ColorBrewer RdBu without its darkest ends.
MEAN_LUT = _lut([(178, 24, 43), (214, 96, 77), (244, 165, 130), (253, 219, 199), (247, 247, 247),
                 (209, 229, 240), (146, 197, 222), (67, 147, 195), (33, 102, 172)])
# Sequential, dark = small variance (viridis anchors), as in the paper's Figs. 3-4.
VARIANCE_LUT = _lut([(68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 144, 141),
                     (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37)])


def _apply_lut(lut: np.ndarray, t: np.ndarray) -> np.ndarray:
    idx = np.clip(np.nan_to_num(t, nan=0.0) * (len(lut) - 1), 0, len(lut) - 1).round().astype(np.intp)
    return lut[idx]


def colorize_mean(mean: np.ndarray, state: np.ndarray, limit: float) -> np.ndarray:
    """RGB image of a 2D SDF mean: ``MEAN_LUT`` over ``[-limit, limit]``; unknown grey,
    seen-free cells get the colour of ``+limit``."""
    t = (np.asarray(mean, np.float64) / limit + 1.0) / 2.0
    t = np.where(state == SEEN_FREE, 1.0, t)
    rgb = _apply_lut(MEAN_LUT, t)
    rgb[state == UNKNOWN] = UNKNOWN_RGB
    return rgb


def colorize_log_variance(log10_var: np.ndarray, state: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """RGB image of a 2D log10 variance: ``VARIANCE_LUT`` over ``[lo, hi]`` (dark = small);
    unknown grey, seen-free cells (no variance stored) white."""
    t = (np.asarray(log10_var, np.float64) - lo) / max(hi - lo, 1e-12)
    rgb = _apply_lut(VARIANCE_LUT, t)
    rgb[state == SEEN_FREE] = FREE_VARIANCE_RGB
    rgb[state == UNKNOWN] = UNKNOWN_RGB
    return rgb


# --------------------------------------------------------------------------- checks


def _array(value: Any, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
    """Check ``value`` against ``shape`` (``None`` = any length) and return it as ``dtype``."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a numeric array of shape {_fmt(shape)}, got {type(value).__name__}") from None
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        raise InputError(f"{name} must have shape {_fmt(shape)}, got {arr.shape}")
    return arr


def _fmt(shape: tuple) -> str:
    return "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"


def _finite(arr: np.ndarray, name: str) -> np.ndarray:
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or infinite values")
    return arr


def _pose(value: Any, name: str) -> np.ndarray:
    T = _finite(_array(value, name, (4, 4)), name)
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f"{name} must be a homogeneous transform with last row [0, 0, 0, 1], got {T[3].tolist()}")
    return T


def _points(value: Any, name: str) -> np.ndarray:
    if value is None:
        return np.zeros((0, 3), np.float32)
    arr = np.asarray(value)
    if arr.size == 0:
        return np.zeros((0, 3), np.float32)
    return _finite(_array(value, name, (None, 3)), name).astype(np.float32)


def _mesh(vertices: Any, triangles: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
    v = _finite(_array(vertices, f"{name} vertices", (None, 3)), f"{name} vertices").astype(np.float32)
    t = _array(triangles, f"{name} triangles", (None, 3), dtype=np.int64)
    if t.size and (t.min() < 0 or t.max() >= len(v)):
        raise InputError(f"{name} triangles index vertices outside [0, {len(v)})")
    return v, t.astype(np.uint32)


def _vertex_normals(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (for shading in the viewer)."""
    n = np.zeros_like(v, dtype=np.float64)
    if len(t):
        a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
        fn = np.cross(b - a, c - a)
        # Each vertex sums the face normals of its corners, corner 0 of every face first
        # (bincount adds in input order).
        corners, weights = t.T.reshape(-1), np.tile(fn, (3, 1))
        n = np.stack([np.bincount(corners, weights[:, d], minlength=len(v)) for d in range(3)], axis=1)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    n[norm[:, 0] == 0] = (0.0, 0.0, 1.0)
    return n.astype(np.float32)


def _subsample(n: int, k: int) -> np.ndarray:
    """Deterministic sorted subset of ``k`` of ``n`` indices."""
    return np.sort(np.random.default_rng(0).choice(n, size=k, replace=False))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


_METRIC_NAME = re.compile(r"^[A-Za-z0-9_]+$")


# --------------------------------------------------------------------------- recorder


class Recorder:
    """Writes one exploration run to ``path`` (an ``.rrd`` file).

    Args:
        path: output file; parent folders are created.  Checked to be writable here.
        config: the run configuration (JSON-serialisable); stored in the recording
            and hashed into a deterministic recording id.
        recording_name: name shown in the viewer.
        two_d: True for the paper's 2D runs (the blueprint then shows the 2D map views).

    Use as a context manager, or call :meth:`close` (idempotent): the file is
    complete (has its footer) only after that.
    """

    def __init__(self, path: str | Path, *, config: Mapping[str, Any], recording_name: str = "volexplore",
                 two_d: bool) -> None:
        self.path = Path(path)
        if not isinstance(config, Mapping):
            raise InputError(f"config must be a dict, got {type(config).__name__}")
        try:
            self.config_json = json.dumps(dict(config), sort_keys=True, default=_json_default)
        except (TypeError, ValueError) as exc:
            raise InputError(f"config is not JSON-serialisable: {exc}") from None
        self.two_d = bool(two_d)
        self.recording_id = str(uuid.UUID(hex=hashlib.sha256(self.config_json.encode()).hexdigest()[:32]))
        self._closed = False
        self._blueprint_sent = False
        self._metric_names: list[str] = []
        self._step = 0
        self._robot_xy: tuple[float, float] | None = None
        self._traj_len = 0
        self._pinhole: tuple | None = None
        self._scene_logged = False

        self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id)
        self.enabled = bool(self._rec.is_enabled())
        if not self.enabled:  # RERUN=off: log nothing, write nothing
            return
        self._check_writable()
        self._rec.save(self.path)
        self._rec.send_recording_name(str(recording_name))
        self._rec.send_property("config", rr.AnyValues(json=self.config_json))
        self._rec.send_property("volexplore", rr.AnyValues(format_version=FORMAT_VERSION, two_d=self.two_d))
        self._set_time(0, 0.0)
        self._rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._rec.log("world/robot/body", rr.Boxes3D(half_sizes=[[0.2, 0.15, 0.1]], colors=[ROBOT_RGB],
                                                     fill_mode="solid"), static=True)

    def _check_writable(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "wb"):
                pass
        except OSError as exc:
            raise VolexploreError(f"cannot write the recording to {str(self.path)!r}: {exc.strerror or exc}") from None

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def flush(self) -> None:
        """Write what was logged so far to the file (it stays readable, without footer,
        if the process dies before :meth:`close`)."""
        if self._active():
            self._rec.flush()

    def close(self) -> None:
        """Send the blueprint if not yet sent, flush and disconnect (writes the footer)."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        if not self._blueprint_sent:
            self._send_blueprint()
        self._rec.flush()
        self._rec.disconnect()

    def _active(self) -> bool:
        if self._closed:
            raise VolexploreError(f"the recorder for {str(self.path)!r} is closed")
        return self.enabled

    def _set_time(self, step: int, sim_time: float) -> None:
        self._rec.set_time("step", sequence=int(step))
        self._rec.set_time("sim_time", duration=float(sim_time))

    # ------------------------------------------------------------------ blueprint

    def _send_blueprint(self) -> None:
        self._blueprint_sent = True
        names = self._metric_names
        spatial: list[Any] = [rrb.Spatial3DView(origin="world", name="World")]
        if self.two_d:
            spatial.append(rrb.Horizontal(
                rrb.Spatial2DView(origin="map/mean", name="TSDF mean"),
                rrb.Spatial2DView(origin="map/variance", name="TSDF variance (dark = small)"),
            ))

        def ts(name: str, *metrics: str) -> rrb.TimeSeriesView:
            return rrb.TimeSeriesView(origin="metrics", contents=[f"metrics/{m}" for m in metrics], name=name)

        fig5 = [ts("Entropy sum over TSDF cells", "entropy"), ts("Average entropy per TSDF cell", "average_entropy"),
                ts("TSDF cells vs seen cells", "tsdf_cells", "seen_cells")]
        tabs = [ts("Coverage", "coverage"), ts("Plan time [s]", "plan_time_s"),
                ts("Plan stages [s]", "plan_expand_s", "plan_depths_s", "plan_band_s", "plan_values_s"),
                ts("Tree nodes: all, expanded, predicted, and those branch-and-bound skipped", "tree_nodes",
                   "nodes_expanded", "nodes_predicted", "nodes_pruned"),
                ts("Path length [m]", "path_length_m")]
        if not self.two_d:  # reconstruction quality and memory, logged at the map rate
            tabs += [ts("Accuracy [m]", "accuracy_m"), ts("Completeness", "completeness"),
                     ts("Map bytes", "map_bytes"), ts("Seen volume [m^3]", "seen_volume_m3")]
        tabs += [ts(m, m) for m in names if m not in KNOWN_METRICS]
        tabs.append(rrb.TextLogView(origin="log", name="Log"))
        blueprint = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Vertical(*spatial, row_shares=[3, 2][: len(spatial)]),
                rrb.Vertical(*fig5, rrb.Tabs(*tabs)),
                column_shares=[3, 2],
            ),
            rrb.TimePanel(timeline="sim_time"),
            collapse_panels=False,
        )
        self._rec.send_blueprint(blueprint)

    # ------------------------------------------------------------------ logging

    def log_scene(self, mesh_vertices: Any, mesh_triangles: Any, occupancy_image: Any = None) -> None:
        """Static ground-truth scene: ``world/scene`` (grey mesh) and, if given, the
        occupancy image ``(H, W)`` (truthy = occupied, row 0 = smallest y) at ``scene/occupancy``."""
        v, t = _mesh(mesh_vertices, mesh_triangles, "scene mesh")
        occ = None
        if occupancy_image is not None:
            occ = np.asarray(occupancy_image)
            if occ.ndim != 2 or occ.size == 0:
                raise InputError(f"occupancy_image must be a non-empty (H, W) array, got shape {occ.shape}")
        if not self._active():
            return
        if self._scene_logged:
            raise VolexploreError("log_scene was already called: the static scene is logged once")
        self._scene_logged = True
        self._rec.log("world/scene", rr.Mesh3D(vertex_positions=v, triangle_indices=t,
                                               vertex_normals=_vertex_normals(v, t), albedo_factor=SCENE_RGB),
                      static=True)
        if occ is not None:
            img = np.where(occ[::-1].astype(bool), 0, 255).astype(np.uint8)
            self._rec.log("scene/occupancy", rr.Image(img, color_model="L"), static=True)

    def log_step(self, step: int, sim_time: float, *, T_world_body: Any = None, T_world_sensor: Any = None,
                 trajectory: Any = None, metrics: Mapping[str, float] | None = None) -> None:
        """Start step ``step`` at ``sim_time`` seconds and log the poses, the path so far
        ``trajectory (N, 3)`` and the scalar ``metrics`` (``metrics/<name>``)."""
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
            raise InputError(f"step must be an integer >= 0, got {step!r}")
        try:
            sim_time = float(sim_time)
        except (TypeError, ValueError):
            raise InputError(f"sim_time must be a number of seconds, got {sim_time!r}") from None
        if not math.isfinite(sim_time) or sim_time < 0:
            raise InputError(f"sim_time must be finite and >= 0, got {sim_time!r}")
        Tb = None if T_world_body is None else _pose(T_world_body, "T_world_body")
        Ts = None if T_world_sensor is None else _pose(T_world_sensor, "T_world_sensor")
        traj = None if trajectory is None else _points(trajectory, "trajectory")
        values: dict[str, float] = {}
        for name, value in (metrics or {}).items():
            if not isinstance(name, str) or not _METRIC_NAME.match(name):
                raise InputError(f"metric name must match [A-Za-z0-9_]+, got {name!r}")
            try:
                values[name] = float(value)
            except (TypeError, ValueError):
                raise InputError(f"metric {name!r} must be a number, got {value!r}") from None
        if not self._active():
            return
        self._step = int(step)
        self._set_time(step, sim_time)
        for name in values:
            if name not in self._metric_names:
                self._metric_names.append(name)
        if not self._blueprint_sent:
            self._send_blueprint()
        if Tb is not None:
            self._rec.log("world/robot", rr.Transform3D(translation=Tb[:3, 3], mat3x3=Tb[:3, :3]))
            self._robot_xy = (float(Tb[0, 3]), float(Tb[1, 3]))
        if Ts is not None:
            self._rec.log("world/sensor", rr.Transform3D(translation=Ts[:3, 3], mat3x3=Ts[:3, :3]))
        if traj is not None:
            self._log_trajectory(traj)
        for name, value in values.items():
            self._rec.log(f"metrics/{name}", rr.Scalars(value))

    def log_metrics(self, step: int, sim_time: float, metrics: Mapping[str, float]) -> None:
        """Log scalar ``metrics`` (``metrics/<name>``) at ``step`` without the poses (e.g.
        an evaluation computed after the step's own entities)."""
        self.log_step(step, sim_time, metrics=metrics)

    def _log_trajectory(self, traj: np.ndarray) -> None:
        # Buckets of TRAJECTORY_BUCKET poses, each its own entity: finished buckets stay visible
        # (latest-at), only the current one is re-logged, so the file grows linearly.
        n = len(traj)
        if n < self._traj_len:  # the caller restarted the path
            self._rec.log("world/trajectory", rr.Clear(recursive=True))
        first = 0 if n < self._traj_len else max(0, (self._traj_len - 1) // TRAJECTORY_BUCKET)
        last = max(0, (n - 2) // TRAJECTORY_BUCKET)
        for b in range(first, last + 1):
            seg = traj[b * TRAJECTORY_BUCKET: min(n, (b + 1) * TRAJECTORY_BUCKET + 1)]
            if len(seg) >= 2:
                self._rec.log(f"world/trajectory/{b:04d}",
                              rr.LineStrips3D([seg], colors=[ROBOT_RGB], radii=rr.Radius.ui_points(2.0)))
        self._traj_len = n

    def log_depth(self, depth: Any, intrinsics: Any, max_range: float) -> None:
        """A camera depth image ``(H, W)`` [m] with its ``3x3`` intrinsics: ``world/sensor`` Pinhole
        and ``world/sensor/depth`` (halved while wider than 320 px; NaN/inf/<=0 -> 0 = no return).
        A row sensor's ranges ``(N,)`` go to ``sensor/ranges`` (BarChart); log its points with
        :meth:`log_returns`."""
        d = np.asarray(depth, dtype=np.float64)
        try:
            max_range = float(max_range)
        except (TypeError, ValueError):
            raise InputError(f"max_range must be a number, got {max_range!r}") from None
        if not math.isfinite(max_range) or max_range <= 0:
            raise InputError(f"max_range must be finite and > 0, got {max_range!r}")
        if d.ndim not in (1, 2) or d.size == 0:
            raise InputError(f"depth must be a non-empty (H, W) or (N,) array, got shape {d.shape}")
        d = np.where(np.isfinite(d) & (d > 0), d, 0.0)
        if d.ndim == 1:
            if not self._active():
                return
            self._rec.log("sensor/ranges", rr.BarChart(d.astype(np.float32)))
            return
        if intrinsics is None:
            raise InputError("intrinsics (3x3) are required for a depth image")
        K = _finite(_array(intrinsics, "intrinsics", (3, 3)), "intrinsics").copy()
        if not self._active():
            return
        while d.shape[1] > MAX_DEPTH_WIDTH:
            d = d[::2, ::2]
            # pixel i of the half image is pixel 2i of the full one (centres at i + 0.5)
            K[0, 0] /= 2.0
            K[1, 1] /= 2.0
            K[0, 2] = K[0, 2] / 2.0 + 0.25
            K[1, 2] = K[1, 2] / 2.0 + 0.25
            K[0, 1] /= 2.0
        h, w = d.shape
        key = (h, w, tuple(K.ravel().round(9)))
        if key != self._pinhole:
            self._pinhole = key
            self._rec.log("world/sensor", rr.Pinhole(image_from_camera=K, resolution=[w, h],
                                                     image_plane_distance=min(0.5, max_range)), static=True)
        mm = np.clip(np.round(d * 1000.0), 0, 65535).astype(np.uint16)
        self._rec.log("world/sensor/depth", rr.DepthImage(mm, meter=1000.0, depth_range=[0.0, max_range]))

    def log_returns(self, points_world: Any) -> None:
        """Row-sensor returns ``(N, 3)`` in world coordinates at ``world/returns``."""
        p = _points(points_world, "points_world")
        if not self._active():
            return
        self._rec.log("world/returns", rr.Points3D(p, colors=[[255, 80, 40]], radii=rr.Radius.ui_points(2.5)))

    def log_map_2d(self, mean: Any, variance: Any, state: Any, extent: tuple[float, float, float, float], *,
                   mean_limit: float | None = None,
                   log10_variance_range: tuple[float, float] | None = None) -> None:
        """2D map images ``map/mean`` and ``map/variance`` (Figs. 3-4).

        ``mean``, ``variance`` and ``state`` are ``(H, W)``; cell ``[i, j]`` is at
        ``x = xmin + (j + 0.5) * (xmax - xmin) / W``, ``y = ymin + (i + 0.5) * (ymax - ymin) / H``
        (row index grows with y); the images are flipped so that +y is up.  ``state`` uses
        :class:`volexplore.tsdf.VoxelState` numbers.  Colour scales: the mean over
        ``[-mean_limit, mean_limit]`` (default: largest |mean| of the TSDF cells), the log10
        variance over ``log10_variance_range`` (default: 1st-99th percentile of the TSDF
        cells); both are stored in ``map/info`` with the extent and the robot position.
        """
        st = np.asarray(state)
        if st.ndim != 2 or st.size == 0:
            raise InputError(f"state must be a non-empty (H, W) array, got shape {st.shape}")
        shape = st.shape
        mu = _array(mean, "mean", shape)
        var = _array(variance, "variance", shape)
        st = st.astype(np.int64)
        if not np.isin(st, (UNKNOWN, SEEN_FREE, TSDF)).all():
            raise InputError("state values must be 0 (unknown), 1 (seen free) or 2 (TSDF)")
        ext = _finite(_array(extent, "extent", (4,)), "extent")
        if not (ext[1] > ext[0] and ext[3] > ext[2]):
            raise InputError(f"extent must be (xmin, xmax, ymin, ymax) with xmin < xmax, ymin < ymax, got {ext.tolist()}")
        tsdf = st == TSDF
        if tsdf.any() and not (np.isfinite(mu[tsdf]).all() and (var[tsdf] > 0).all() and np.isfinite(var[tsdf]).all()):
            raise InputError("mean must be finite and variance finite and > 0 on the TSDF cells")
        if not self._active():
            return
        if mean_limit is None:
            mean_limit = float(np.abs(mu[tsdf]).max()) if tsdf.any() else 1.0
        mean_limit = float(mean_limit) if mean_limit and math.isfinite(mean_limit) and mean_limit > 0 else 1.0
        logv = np.log10(np.where(tsdf, var, 1.0))
        if log10_variance_range is None:
            if tsdf.any():
                lo, hi = (float(x) for x in np.percentile(logv[tsdf], [1.0, 99.0]))
            else:
                lo, hi = -4.0, 0.0
        else:
            lo, hi = (float(x) for x in log10_variance_range)
        if not hi > lo:
            lo, hi = lo - 0.5, lo + 0.5
        mean_rgb = colorize_mean(np.where(tsdf, mu, 0.0), st, mean_limit)[::-1]
        var_rgb = colorize_log_variance(logv, st, lo, hi)[::-1]
        self._rec.log("map/mean", rr.Image(np.ascontiguousarray(mean_rgb), color_model="RGB"))
        self._rec.log("map/variance", rr.Image(np.ascontiguousarray(var_rgb), color_model="RGB"))
        info: dict[str, Any] = dict(extent=ext.tolist(), mean_limit=mean_limit, log10_variance_range=[lo, hi])
        if self._robot_xy is not None:
            x, y = self._robot_xy
            h, w = shape
            u = (x - ext[0]) / (ext[1] - ext[0]) * w
            v = (ext[3] - y) / (ext[3] - ext[2]) * h
            dot = rr.Points2D([[u, v]], colors=[ROBOT_RGB], radii=rr.Radius.ui_points(5.0))
            self._rec.log("map/mean/robot", dot)
            self._rec.log("map/variance/robot", dot)
            info["robot_xy"] = [x, y]
        self._rec.log("map/info", rr.AnyValues(**info))

    def log_map_3d(self, mesh_vertices: Any, mesh_triangles: Any, points: Any, variances: Any) -> None:
        """3D map: ``world/map/mesh`` and ``world/map/tsdf_points`` (TSDF voxel centres coloured by
        log10 variance, at most 50k, with their variances as AnyValues ``variance``)."""
        v, t = _mesh(mesh_vertices, mesh_triangles, "map mesh")
        p = _points(points, "points")
        var = np.asarray(variances, dtype=np.float64).reshape(-1) if np.size(variances) else np.zeros(0)
        if len(var) != len(p):
            raise InputError(f"variances must have one value per point ({len(p)}), got {len(var)}")
        if not (np.isfinite(var).all() and (var > 0).all()):
            raise InputError("variances must be finite and > 0")
        if not self._active():
            return
        if len(t):
            self._rec.log("world/map/mesh", rr.Mesh3D(vertex_positions=v, triangle_indices=t,
                                                      vertex_normals=_vertex_normals(v, t),
                                                      albedo_factor=MAP_MESH_RGB))
        else:
            self._rec.log("world/map/mesh", rr.Clear(recursive=False))
        if len(p) > MAX_POINTS:
            keep = _subsample(len(p), MAX_POINTS)
            p, var = p[keep], var[keep]
        logv = np.log10(var)
        lo, hi = (float(x) for x in np.percentile(logv, [1.0, 99.0])) if len(p) else (0.0, 1.0)
        colors = _apply_lut(VARIANCE_LUT, (logv - lo) / max(hi - lo, 1e-12))
        self._rec.log("world/map/tsdf_points",
                      rr.Points3D(p, colors=colors, radii=rr.Radius.ui_points(2.0)),
                      rr.AnyValues(variance=var.astype(np.float32)))

    def log_frontiers(self, points: Any, clusters: Any = None) -> None:
        """Frontier points ``(N, 3)`` at ``world/map/frontiers``, coloured by their cluster
        ``(N,)`` (0 the largest; None: one colour)."""
        p = _points(points, "frontier points")
        labels = np.zeros(len(p), dtype=np.int64) if clusters is None else np.asarray(clusters, dtype=np.int64)
        if labels.shape != (len(p),):
            raise InputError(f"frontier clusters must have shape ({len(p)},), got {labels.shape}")
        if not self._active():
            return
        colors = CLUSTER_COLORS[labels % len(CLUSTER_COLORS)] if len(p) else np.zeros((0, 3), np.uint8)
        self._rec.log("world/map/frontiers", rr.Points3D(p, colors=colors, radii=rr.Radius.ui_points(3.0)),
                      rr.AnyValues(cluster=labels.astype(np.int32)))

    def log_goal(self, target: Any, viewpoints: Any, tour: Any) -> None:
        """The global layer's goal: its target cluster's cell centres ``(M, 3)`` at
        ``world/goal/target``, its viewpoints ``(K, 3)`` at ``world/goal/viewpoints`` and the
        tour's stops ``(T, 3)`` (the robot first) at ``world/goal/tour`` (empty arrays: the tree
        chose this step, or the goal is the nearest cluster)."""
        t = _points(target, "goal target")
        v = _points(viewpoints, "goal viewpoints")
        tour = _points(tour, "goal tour")
        if not self._active():
            return
        self._rec.log("world/goal/target", rr.Points3D(t, colors=[[255, 60, 60]], radii=rr.Radius.ui_points(5.0)))
        self._rec.log("world/goal/viewpoints", rr.Points3D(v, colors=[[40, 200, 60]], radii=rr.Radius.ui_points(4.0)))
        self._rec.log("world/goal/tour", rr.LineStrips3D([tour] if len(tour) >= 2 else [], colors=[[255, 200, 0]],
                                                         radii=rr.Radius.ui_points(1.5)))

    def log_plan(self, tree_segments: Any, chosen_path: Any) -> None:
        """Planner tree edges ``(S, 2, 3)`` (at most 5000 drawn) at ``world/plan/tree`` and the
        chosen path ``(K, 3)`` at ``world/plan/path``."""
        seg = np.asarray(tree_segments, dtype=np.float64) if np.size(tree_segments) else np.zeros((0, 2, 3))
        if seg.ndim != 3 or seg.shape[1:] != (2, 3):
            raise InputError(f"tree_segments must have shape (S, 2, 3), got {seg.shape}")
        _finite(seg, "tree_segments")
        path = _points(chosen_path, "chosen_path")
        if not self._active():
            return
        if len(seg) > MAX_TREE_SEGMENTS:
            seg = seg[_subsample(len(seg), MAX_TREE_SEGMENTS)]
        self._rec.log("world/plan/tree", rr.LineStrips3D(seg.astype(np.float32), colors=[[255, 255, 255]],
                                                         radii=rr.Radius.ui_points(0.5)))
        strips = [path] if len(path) >= 2 else []
        self._rec.log("world/plan/path", rr.LineStrips3D(strips, colors=[[255, 40, 200]],
                                                         radii=rr.Radius.ui_points(4.0)))

    def log_text(self, message: str, level: str = "INFO") -> None:
        """A line of text at ``log`` (levels: TRACE, DEBUG, INFO, WARN, ERROR, CRITICAL)."""
        if not self._active():
            return
        self._rec.log("log", rr.TextLog(str(message), level=str(level).upper()))
