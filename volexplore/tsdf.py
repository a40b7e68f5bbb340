"""The sparse Gaussian truncated signed distance field (Sec. III).

Each voxel ``i`` holds a Gaussian belief ``m_i ~ N(mu_i, sigma_i^2)`` over its
signed distance (eq. 3, 8), stored as the mean and the precision
``1 / sigma_i^2`` (the Curless weight of eq. 11).  Voxels live in sparse blocks
of ``block_resolution^3`` voxels on an Open3D ``VoxelBlockGrid`` (a tensor hash
map from block coordinates to buffer slots); blocks are allocated only where a
depth image lands.  Open3D's attribute names ``tsdf`` (mean, metres) and
``weight`` (precision) let its marching cubes extract the zero crossing.

Every voxel is in one of three states:

* ``UNKNOWN``: never observed;
* ``SEEN_FREE``: observed in front of a surface, farther than ``trunc_pos`` from it
  (explored, but outside the truncation band: no SDF value is stored);
* ``TSDF``: observed within the truncation band of a surface (``h <= trunc_pos`` in
  front, ``trunc_neg`` behind it measured perpendicular to it): holds a mean (the
  normal-corrected signed distance) and a variance.

Voxel ``(i, j, k)`` has its centre at ``(i, j, k) * voxel_size`` (Open3D's convention).
"""

from __future__ import annotations

import inspect
import json
import math
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np
import open3d as o3d

from .kernels import integration as K
from .kernels import voxels
from .kernels.voxels import FACE_STEPS, MapView
from .kernels.queries import (exact_sum, exact_sum_scaled, frontier_keys, mesh_closure, scaled_to_float,
                              seen_and_precisions, select_voxels)
from .config import Config
from .errors import ConfigError, InputError, MapFileError, check_number
from .se3 import check_pose
from .sensors import KINECT_NOISE_COEFF, NOISE_MODELS, PinholeCamera, RowSensor, Sensor, check_depth

o3c = o3d.core
o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Warning)

_FORMAT = "volexplore-gaussian-tsdf"
_FORMAT_VERSION = 2
#: Versions that :meth:`GaussianTSDF.load` reads (1: before depth_min and noise_coeff were saved).
_READABLE_VERSIONS = (1, 2)


def map_file_path(path: str | Path) -> Path:
    """Where :meth:`GaussianTSDF.save` writes ``path``: ``.npz`` is added unless it is there."""
    path = Path(path)
    return path if path.suffix == ".npz" else path.with_name(path.name + ".npz")


class VoxelState(IntEnum):
    """What the map knows about a voxel."""

    UNKNOWN = int(voxels.UNKNOWN)
    SEEN_FREE = int(voxels.SEEN_FREE)
    TSDF = int(voxels.TSDF)


def sensor_params(sensor: Sensor) -> tuple[int, np.ndarray]:
    """The sensor model as the kernels take it: its kind and parameter vector (see
    :mod:`volexplore.kernels.integration`), the noise model's flag last."""
    quadratic = 1.0 if sensor.noise_model == "kinect" else 0.0
    if isinstance(sensor, PinholeCamera):
        return K.PINHOLE, np.array(
            [sensor.fx, sensor.fy, sensor.cx, sensor.cy, sensor.width, sensor.height, quadratic], dtype=np.float64
        )
    if isinstance(sensor, RowSensor):
        angles = sensor.angles
        return K.ROW, np.array([angles[0], angles[1] - angles[0], sensor.num_rays, quadratic], dtype=np.float64)
    raise InputError(f"sensor must be a PinholeCamera or RowSensor, got {type(sensor).__name__}")


@dataclass(frozen=True)
class MapStatistics:
    """The map statistics of the paper's Fig. 5."""

    tsdf_cells: int  #: voxels holding an SDF belief
    seen_cells: int  #: voxels observed at all (seen free or TSDF)
    entropy: float  #: sum over TSDF cells of 1/2 log(2 pi e sigma_i^2), nats (eq. 20)
    average_entropy: float  #: entropy per TSDF cell, NaN for an empty map


class GaussianTSDF:
    """Sparse voxel Gaussian TSDF with projective Kalman updates (eq. 6-11).

    Args:
        voxel_size: edge of a voxel in metres.
        trunc_pos: positive truncation distance (Sec. VI: the robot radius plus a
            safety margin, so that the band doubles as a collision check).
        trunc_neg: negative truncation distance; default two voxels (Sec. VI).
        taper_eps: the ``epsilon`` of the variance multiplier (Sec. III-C): the
            measurement variance grows for ``h < -taper_eps``, up to infinity at
            ``h = -trunc_neg`` (the linear weight taper of Voxblox [7]); default
            one voxel.
        depth_jump: when the depths of the interpolated rays differ by more than
            this, the voxel is associated with the nearest ray only (interpolating
            across an occlusion edge would put a surface in mid-air); default two
            voxels.
        incidence_floor: the smallest incidence factor ``c`` of the normal-corrected
            distance ``c h`` (``c = |n . rho| / |n|`` for the ray ``rho`` and the normal
            ``n`` of the surface it hit, estimated from the depth image; 1 on a
            fronto-parallel surface): the map stores and truncates the distance
            perpendicular to the surface rather than the z-depth difference ``h`` of
            eq. (7), so that the negative band is ``trunc_neg`` thick at any incidence
            (:func:`volexplore.kernels.integration.integrate_blocks`).  Along a grazing ray the band
            reaches at most ``trunc_neg / incidence_floor``; default 0.25 (four times ``trunc_neg``).
        normal_corrected: whether the map stores the normal-corrected distance (above) or
            eq. (7)'s ``h`` as printed (incidence factor 1); default: corrected in 3D, as
            printed in the 2D slice mode (there the widened band cast negative shadows past
            door frames into free space, see the README).
        block_resolution: voxels per block edge.
        slice_height: if given, the map is the paper's 2D slice: only the voxel
            layer containing this height is updated.
        initial_blocks: initial block capacity (the grid grows as needed).
        depth_min: minimum range (metres) of :meth:`integrate` in Open3D's form: closer
            readings say nothing (REP 117 ``-inf``); default 0 (Open3D has none).
        noise_coeff, noise_model: the depth noise of :meth:`integrate` in Open3D's form:
            ``sigma(z) = noise_coeff * z^2`` (``"kinect"``, eq. 5, 23; default coefficient the
            Kinect's 1.425e-3) or ``sigma = noise_coeff`` metres (``"constant"``).
            (The sensor form takes all three from its sensor.)
    """

    def __init__(
        self,
        voxel_size: float,
        trunc_pos: float = 0.3,
        trunc_neg: float | None = None,
        taper_eps: float | None = None,
        depth_jump: float | None = None,
        incidence_floor: float = 0.25,
        normal_corrected: bool | None = None,
        block_resolution: int = 8,
        slice_height: float | None = None,
        initial_blocks: int = 4096,
        depth_min: float = 0.0,
        noise_coeff: float = KINECT_NOISE_COEFF,
        noise_model: str = "kinect",
    ) -> None:
        self.depth_min = check_number("depth_min", depth_min, strict=False)
        self.noise_coeff = check_number("noise_coeff", noise_coeff)
        if noise_model not in NOISE_MODELS:
            raise InputError(f"noise_model must be one of {', '.join(NOISE_MODELS)}, got {noise_model!r}")
        self.noise_model = noise_model
        self.voxel_size = check_number("voxel_size", voxel_size)
        self.trunc_pos = check_number("trunc_pos", trunc_pos)
        self.trunc_neg = check_number("trunc_neg", 2.0 * self.voxel_size if trunc_neg is None else trunc_neg)
        self.taper_eps = float(self.voxel_size if taper_eps is None else taper_eps)
        if not (math.isfinite(self.taper_eps) and 0.0 <= self.taper_eps < self.trunc_neg):
            raise InputError(
                f"taper_eps must satisfy 0 <= taper_eps < trunc_neg ({self.trunc_neg}), got {self.taper_eps!r}"
            )
        self.depth_jump = check_number("depth_jump", 2.0 * self.voxel_size if depth_jump is None else depth_jump)
        self.normal_corrected = (slice_height is None) if normal_corrected is None else bool(normal_corrected)
        self.incidence_floor = check_number("incidence_floor", incidence_floor)
        if self.incidence_floor > 1.0:
            raise InputError(f"incidence_floor must be in (0, 1], got {incidence_floor!r}")
        if isinstance(block_resolution, bool) or block_resolution not in (2, 4, 8, 16, 32):
            raise InputError(f"block_resolution must be a power of two in [2, 32], got {block_resolution!r}")
        self.block_resolution = int(block_resolution)
        if slice_height is not None and not math.isfinite(float(slice_height)):
            raise InputError(f"slice_height must be finite or None, got {slice_height!r}")
        self.slice_height = None if slice_height is None else float(slice_height)
        initial_blocks = int(initial_blocks)
        if initial_blocks < 1:
            raise InputError(f"initial_blocks must be >= 1, got {initial_blocks}")
        self._grid = o3d.t.geometry.VoxelBlockGrid(
            ["tsdf", "weight", "state"],
            [o3c.float32, o3c.float32, o3c.uint8],
            [1, 1, 1],
            self.voxel_size,
            self.block_resolution,
            initial_blocks,
            o3c.Device("CPU:0"),
        )
        self._views: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._capacity = -1
        # Built on demand and dropped by every change of the map (see _allocate): one step's
        # planner, frontiers and coverage share the view; its recording, quality and saved mesh the mesh.
        self._map_view: MapView | None = None
        self._mesh: o3d.geometry.TriangleMesh | None = None
        # The change log: the map's version (one per change) and, over the box of block keys
        # seen so far, the version at which each block last changed (see changed_blocks).
        self._version = 0
        self._stamps = np.zeros((0, 0, 0), dtype=np.int64)
        # frontiers' kept answer: (lo, hi, the version, each block's frontier voxel keys)
        self._frontiers: tuple | None = None
        self._stamp_origin = np.zeros(3, dtype=np.int64)
        # statistics' kept totals over the blocks as they were at version _stats_version: seen
        # cells, TSDF cells and the entropy's exact sum (exact_sum_scaled; None: not finite).
        # A block that changes after it is taken out (_allocate) and put back in (statistics).
        self._stats_version = 0
        self._stats_totals: tuple[int, int, int | None] = (0, 0, 0)

    # ------------------------------------------------------------------ storage
    @property
    def block_size(self) -> float:
        """Edge of a block in metres."""
        return self.voxel_size * self.block_resolution

    @property
    def layer_index(self) -> int | None:
        """The slice's voxel layer (2D): the z index nearest ``slice_height``; None in 3D."""
        return None if self.slice_height is None else int(round(self.slice_height / self.voxel_size))

    @property
    def layer_z(self) -> float:
        """Height of the slice layer's voxel centres (2D); NaN in 3D."""
        return math.nan if self.slice_height is None else self.layer_index * self.voxel_size

    @property
    def layer_bounds(self) -> tuple[float, float]:
        """z-range of the voxel centres that are updated (the slice layer in 2D)."""
        if self.slice_height is None:
            return (-math.inf, math.inf)
        centre = self.layer_z
        half = 0.25 * self.voxel_size
        return (centre - half, centre + half)

    def _buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flat zero-copy views (mean, precision, state) of the grid's buffers.

        The hash map reallocates its buffers when it grows, so the views are
        refreshed whenever the capacity has changed."""
        capacity = self._grid.hashmap().capacity()
        if self._views is None or capacity != self._capacity:
            self._views = (
                self._grid.attribute("tsdf").numpy().reshape(-1),
                self._grid.attribute("weight").numpy().reshape(-1),
                self._grid.attribute("state").numpy().reshape(-1),
            )
            self._capacity = capacity
        return self._views

    def _allocate(self, keys: np.ndarray) -> np.ndarray:
        """Buffer indices of the blocks ``keys`` (M, 3), allocating (and clearing) new ones.
        Every change of the map goes through here first."""
        self._map_view = None
        self._mesh = None
        keys = np.ascontiguousarray(keys, dtype=np.int32)
        hashmap = self._grid.hashmap()
        buf, found = hashmap.find(o3c.Tensor.from_numpy(keys))
        buf, found = buf.numpy().astype(np.int64), found.numpy().astype(bool)
        self._take_out_of_statistics(keys[found], buf[found])
        self._stamp(keys)
        if found.all():
            return buf  # the common case once a region is mapped: one hash lookup
        missing = o3c.Tensor.from_numpy(np.ascontiguousarray(keys[~found]))
        hashmap.activate(missing)
        # activate may have rehashed into new buffers: look every index up again (NOTES.md).
        buf, found_now = hashmap.find(o3c.Tensor.from_numpy(keys))
        buf = buf.numpy().astype(np.int64)
        assert bool(found_now.numpy().all())
        mean, precision, state = self._buffers()
        K.clear_blocks(buf[~found], self.block_resolution ** 3, mean, precision, state)
        return buf

    def block_keys(self, points: np.ndarray) -> np.ndarray:
        """Keys (N, 3) int64 of the blocks that hold the voxels of ``points`` (N, 3), world frame
        (the voxel of a point is the one whose centre is nearest)."""
        idx = np.round(np.asarray(points, dtype=np.float64).reshape(-1, 3) / self.voxel_size).astype(np.int64)
        return np.floor_divide(idx, self.block_resolution)

    def _take_out_of_statistics(self, keys: np.ndarray, buf: np.ndarray) -> None:
        """Before the blocks ``keys`` (in buffer ``buf``) change: the kept statistics lose what
        those of them that are in the totals hold (the others changed since, and wait)."""
        if self._stats_version == 0 or not len(keys):
            return
        k = keys.astype(np.int64) - self._stamp_origin
        kept = self._stamps[k[:, 0], k[:, 1], k[:, 2]] <= self._stats_version
        if kept.any():
            self._count_in_statistics(np.unique(buf[kept]), -1)

    def _count_in_statistics(self, buf: np.ndarray, sign: int) -> None:
        """Add (``sign`` 1) or take out (-1) the blocks in buffer ``buf`` to or from the kept
        totals: seen cells, TSDF cells and the exact sum of the TSDF cells' entropies (eq. 20)."""
        seen, terms = self._entropy_terms(buf)
        exact = exact_sum_scaled(terms)
        total_seen, total_tsdf, total_exact = self._stats_totals
        self._stats_totals = (total_seen + sign * seen, total_tsdf + sign * len(terms),
                              None if exact is None or total_exact is None else total_exact + sign * exact)

    def _entropy_terms(self, buf: np.ndarray) -> tuple[int, np.ndarray]:
        """Over the blocks in buffer ``buf``: the seen cells, and each TSDF cell's differential
        entropy 1/2 log(2 pi e sigma_i^2) (eq. 20) in buffer order."""
        _, prec_buf, state_buf = self._buffers()
        seen, prec = seen_and_precisions(np.ascontiguousarray(buf, dtype=np.int64), self.block_resolution ** 3,
                                         state_buf, prec_buf)
        return int(seen), 0.5 * np.log(2.0 * math.pi * math.e / prec.astype(np.float64))

    def _stamp(self, keys: np.ndarray) -> None:
        """A new version of the map, in which the blocks ``keys`` (M, 3) change."""
        self._version += 1
        if not len(keys):
            return
        lo, hi = keys.min(axis=0).astype(np.int64), keys.max(axis=0).astype(np.int64)
        old_lo, old_hi = self._stamp_origin, self._stamp_origin + np.array(self._stamps.shape) - 1
        if self._stamps.size == 0 or np.any(lo < old_lo) or np.any(hi > old_hi):  # grow the box
            new_lo = lo if self._stamps.size == 0 else np.minimum(lo, old_lo)
            new_hi = hi if self._stamps.size == 0 else np.maximum(hi, old_hi)
            grown = np.zeros(tuple(new_hi - new_lo + 1), dtype=np.int64)
            if self._stamps.size:
                o = old_lo - new_lo
                grown[o[0]:o[0] + self._stamps.shape[0], o[1]:o[1] + self._stamps.shape[1],
                      o[2]:o[2] + self._stamps.shape[2]] = self._stamps
            self._stamps, self._stamp_origin = grown, new_lo
        k = keys.astype(np.int64) - self._stamp_origin
        self._stamps[k[:, 0], k[:, 1], k[:, 2]] = self._version

    @property
    def version(self) -> int:
        """The map's version: it grows by one with every change (an integration, a marking
        of the robot's body as free, a load)."""
        return self._version

    def changed_blocks(self, since: int) -> np.ndarray:
        """Keys (M, 3) int64 of the blocks that changed after version ``since`` (all of them
        for ``since`` 0): what a cache of answers about the map, made at version ``since``,
        must look at again."""
        return np.argwhere(self._stamps > since) + self._stamp_origin

    def changed_between(self, lo: np.ndarray, hi: np.ndarray, since: int) -> bool:
        """Whether a block with key between ``lo`` and ``hi`` (3,, inclusive) changed after
        version ``since`` (:meth:`changed_blocks`, asked of a box of keys alone)."""
        a = np.maximum(np.asarray(lo, dtype=np.int64) - self._stamp_origin, 0)
        b = np.minimum(np.asarray(hi, dtype=np.int64) - self._stamp_origin + 1, self._stamps.shape)
        if self._stamps.size == 0 or np.any(b <= a):
            return False
        return bool(self._stamps[a[0]:b[0], a[1]:b[1], a[2]:b[2]].max() > since)

    def _active(self) -> tuple[np.ndarray, np.ndarray]:
        """(keys (M, 3) int32, buffer indices (M,)) of all allocated blocks."""
        hashmap = self._grid.hashmap()
        buf = hashmap.active_buf_indices().numpy().astype(np.int64)
        keys = hashmap.key_tensor().numpy()[buf]
        return keys, buf

    def view(self) -> MapView:
        """A :class:`MapView` of the current map (invalidated by the next integration)."""
        if self._map_view is None:
            self._map_view = self._build_view()
        return self._map_view

    def _build_view(self) -> MapView:
        keys, buf = self._active()
        mean, precision, state = self._buffers()
        if len(keys) == 0:
            table = np.full((1, 1, 1), -1, dtype=np.int64)
            origin = np.zeros(3, dtype=np.int64)
        else:
            origin = keys.min(axis=0).astype(np.int64)
            extent = keys.max(axis=0).astype(np.int64) - origin + 1
            table = np.full(tuple(extent), -1, dtype=np.int64)
            k = keys.astype(np.int64) - origin
            table[k[:, 0], k[:, 1], k[:, 2]] = buf
        # (a block's voxels are a multiple of eight: block_resolution is a power of two >= 2)
        block_free = voxels.blocks_seen_free(state.view(np.uint64), buf, self.block_resolution ** 3 // 8)
        return MapView(origin, table, block_free, mean, precision, state, int(self.block_resolution),
                       float(self.voxel_size))

    def mark_free(self, centres: np.ndarray, radius: float) -> None:
        """Mark every unknown voxel within ``radius`` of ``centres`` (N, 3) as seen free.

        The robot's own body occupies that space, so it is free (proprioception, not
        a measurement: no SDF value is stored).  In the 2D slice mode only the slice
        layer is marked."""
        centres = np.atleast_2d(np.asarray(centres, dtype=np.float64))
        r = int(math.ceil(radius / self.voxel_size))
        offsets = np.stack(np.meshgrid(*(np.arange(-r, r + 1),) * 3, indexing="ij"), -1).reshape(-1, 3)
        if self.slice_height is not None:
            offsets = offsets[offsets[:, 2] == 0]
            centres = centres.copy()
            centres[:, 2] = self.slice_height
        idx = (np.round(centres / self.voxel_size).astype(np.int64)[:, None, :] + offsets[None]).reshape(-1, 3)
        keep = np.linalg.norm(idx * self.voxel_size - np.repeat(centres, len(offsets), axis=0), axis=1) <= radius
        idx = voxels.unique_indices(idx[keep])
        keys = voxels.unique_indices(np.floor_divide(idx, self.block_resolution))
        self._allocate(keys)
        flat, _ = self._flat_indices(idx)
        state = self._buffers()[2]
        unknown = state[flat] == VoxelState.UNKNOWN
        state[flat[unknown]] = VoxelState.SEEN_FREE

    @property
    def num_blocks(self) -> int:
        """Number of allocated voxel blocks."""
        return int(self._grid.hashmap().size())

    @property
    def memory_bytes(self) -> int:
        """Bytes of voxel data held by the allocated blocks (mean, precision, state)."""
        return self.num_blocks * self.block_resolution ** 3 * (4 + 4 + 1)

    # -------------------------------------------------------------- integration
    def integrate(self, depth, sensor, T_world_sensor, depth_scale: float | None = None,
                  depth_max: float | None = None) -> None:
        """Fuse one depth image, in either of two forms told apart by the second argument:

        * ``integrate(depth, sensor, T_world_sensor)``: volexplore's own, a
          :class:`PinholeCamera` or :class:`RowSensor` and a world-from-sensor pose
          (see :meth:`_integrate_sensor`);
        * ``integrate(depth, intrinsic, extrinsic, depth_scale=1000.0, depth_max=3.0)``:
          Open3D's ``VoxelBlockGrid.integrate`` (see :meth:`integrate_open3d`).
        """
        if isinstance(sensor, (PinholeCamera, RowSensor)):
            if depth_scale is not None or depth_max is not None:
                raise InputError("depth_scale and depth_max belong to integrate(depth, intrinsic, extrinsic, ...); "
                                 "with a sensor, depth is in metres and the sensor has its range")
            return self._integrate_sensor(depth, sensor, T_world_sensor)
        return self.integrate_open3d(depth, sensor, T_world_sensor, 1000.0 if depth_scale is None else depth_scale,
                                     3.0 if depth_max is None else depth_max)

    def integrate_open3d(self, depth, intrinsic, extrinsic, depth_scale: float = 1000.0,
                         depth_max: float = 3.0) -> None:
        """Fuse one depth image given as to Open3D's ``VoxelBlockGrid.integrate``.

        ``depth``: an ``open3d.t.geometry.Image`` or numpy array ``(H, W)``, uint16 or float32,
        divided by ``depth_scale`` (float32 metres need ``depth_scale=1.0``, as in Open3D);
        zero means no return.  ``intrinsic``: 3x3 ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in
        Open3D's pixel convention (centres at ``u + 0.5``); ``extrinsic``: 4x4 camera from world;
        each an ``open3d.core.Tensor`` or numpy array.  Readings beyond ``depth_max`` clear the
        space in front of them up to ``depth_max``; the minimum range and the noise model are
        this map's ``depth_min``, ``noise_coeff`` and ``noise_model``.  The same frames through
        ``integrate(depth_m, camera, T_world_camera)`` give the same map
        (:mod:`volexplore.open3d_interface` has the conversion table)."""
        from .open3d_interface import camera_from_open3d, depth_to_metres, world_from_camera

        depth_max = check_number("depth_max", depth_max)
        if depth_max <= self.depth_min:
            raise InputError(f"depth_max ({depth_max}) must be > the map's depth_min ({self.depth_min})")
        metres = depth_to_metres(depth, depth_scale, self.depth_min, depth_max)
        camera = camera_from_open3d(intrinsic, metres.shape[1], metres.shape[0], depth_min=self.depth_min,
                                    depth_max=depth_max, noise_coeff=self.noise_coeff, noise_model=self.noise_model)
        T_world_camera = world_from_camera(extrinsic)  # Open3D's extrinsic is camera from world
        self._integrate_sensor(metres, camera, T_world_camera)

    def _integrate_sensor(self, depth: np.ndarray, sensor: Sensor, T_world_sensor: np.ndarray) -> None:
        """Fuse one depth reading taken from ``T_world_sensor`` (Sec. III-A).

        ``depth`` holds z-depths in metres of ``sensor.shape`` (NaN: no return).
        Out-of-range readings may follow ROS REP 117: ``+inf`` ("nothing within
        ``sensor.max_range``") marks the space in front of the ray, up to the
        maximum range, as seen free; ``-inf`` ("closer than the minimum range")
        and NaN say nothing.
        """
        kind, params = sensor_params(sensor)
        depth = check_depth(depth, sensor)
        pose = check_pose(T_world_sensor, "T_world_sensor")
        if sensor.noise_coeff <= 0.0:
            raise InputError("sensor.noise_coeff must be > 0: the Gaussian TSDF needs a noise model (eq. 5)")
        depth2d = depth.reshape(1, -1) if kind == K.ROW else depth
        # The incidence of every ray on its surface (the negative band is measured perpendicular
        # to it), then per-tile depth bounds (+inf rays count as returns at the maximum range).
        if self.normal_corrected:
            factors, normals = K.incidence_factors(kind, params, depth2d, self.voxel_size, self.incidence_floor,
                                                   float(sensor.noise_coeff))
        else:  # eq. (7) as printed: not read
            factors, normals = np.ones((1, 1), dtype=np.float32), np.zeros((1, 1, 3), dtype=np.float32)
        tiles = K.depth_tiles(depth2d, factors, self.normal_corrected, float(sensor.max_range))
        z_max = float(tiles[1].max())
        if z_max == -math.inf:
            return  # no usable ray
        rot = np.ascontiguousarray(pose[:3, :3].T)
        trans = -rot @ pose[:3, 3]
        keys, block_mode, block_depth = self._candidate_keys(kind, params, sensor, pose, rot, trans, depth2d,
                                                             tiles, z_max)
        if keys.shape[0] == 0:
            return
        # Allocate in spatial order (neighbouring blocks get neighbouring slots, which the
        # predictor's ray marching relies on for locality), then balance the two halves of
        # the parallel loop (static chunks): sort by mode and deal the expensive (FULL) and
        # cheap blocks alternately into the halves.
        buf = self._allocate(keys)
        order = np.argsort(block_mode, kind="stable")
        order = np.concatenate([order[0::2], order[1::2]])
        keys, block_mode, block_depth, buf = keys[order], block_mode[order], block_depth[order], buf[order]
        mean, precision, state = self._buffers()
        layer_lo, layer_hi = self.layer_bounds
        K.integrate_blocks(kind, params, rot, trans, depth2d, factors, normals, tiles,
                           (keys, block_mode, block_depth, buf * self.block_resolution ** 3),
                           (mean, precision, state, int(self.block_resolution), float(self.voxel_size)),
                           self.band_model(float(sensor.noise_coeff)), layer_lo, layer_hi, float(sensor.max_range))

    def band_model(self, noise_coeff: float) -> K.BandModel:
        """The map's measurement model for a sensor of depth noise ``noise_coeff`` (eq. 23),
        as the integration kernels and the prediction take it."""
        return K.BandModel(float(self.trunc_pos), float(self.trunc_neg), float(self.taper_eps), float(noise_coeff),
                           float(self.depth_jump), bool(self.normal_corrected), float(self.incidence_floor))

    def _candidate_keys(self, kind, params, sensor, pose, rot, trans, depth2d, tiles, z_max) -> np.ndarray:
        """Keys of the blocks that the reading can touch: the frustum's bounding box,
        culled block by block against the depth image."""
        z_far = z_max + self.trunc_neg / float(tiles[3].min()) + self.voxel_size
        if kind == K.PINHOLE:
            u = (np.array([0.0, sensor.width - 1.0]) - sensor.cx) / sensor.fx
            v = (np.array([0.0, sensor.height - 1.0]) - sensor.cy) / sensor.fy
            corner_rays = np.array([[u[i], v[j], 1.0] for i in (0, 1) for j in (0, 1)])
        else:
            half = math.tan(math.radians(sensor.hfov_deg) / 2.0)
            pad = self.voxel_size / z_far
            corner_rays = np.array([[sx * half, sy * pad, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
        corners = (corner_rays * z_far) @ pose[:3, :3].T + pose[:3, 3]
        corners = np.vstack([corners, pose[:3, 3]])
        lo = np.floor(np.floor(corners.min(axis=0) / self.voxel_size) / self.block_resolution).astype(np.int32)
        hi = np.floor(np.ceil(corners.max(axis=0) / self.voxel_size) / self.block_resolution).astype(np.int32)
        layer_lo, layer_hi = self.layer_bounds
        tmin, tmax, tall, tfactor = tiles
        return K.candidate_blocks(
            kind, params, rot, trans, depth2d, tmin, tmax, tall, tfactor, lo, hi, self.block_size,
            self.trunc_pos, self.trunc_neg, layer_lo, layer_hi, self.voxel_size,
        )

    # ------------------------------------------------------------------ queries
    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Belief at the voxels containing ``points`` (N, 3).

        Returns ``(mean, variance, state)``: float64 arrays that are NaN except at
        ``TSDF`` voxels, and the uint8 :class:`VoxelState` of each voxel.
        """
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(f"points must have shape (N, 3), got {points.shape}")
        if not np.isfinite(points).all():
            raise InputError("points contain NaN or infinite coordinates")
        flat, found = self._flat_indices(np.round(points / self.voxel_size).astype(np.int64))
        mean_buf, prec_buf, state_buf = self._buffers()
        state = np.zeros(len(points), dtype=np.uint8)
        state[found] = state_buf[flat[found]]
        is_tsdf = state == VoxelState.TSDF
        mean = np.full(len(points), np.nan)
        variance = np.full(len(points), np.nan)
        mean[is_tsdf] = mean_buf[flat[is_tsdf]]
        variance[is_tsdf] = 1.0 / prec_buf[flat[is_tsdf]].astype(np.float64)
        return mean, variance, state

    def _flat_indices(self, voxel_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat buffer indices of integer voxel indices (N, 3), and whether their block exists."""
        res = self.block_resolution
        keys = np.floor_divide(voxel_idx, res)
        local = voxel_idx - keys * res
        flat = np.zeros(len(voxel_idx), dtype=np.int64)
        if len(voxel_idx) == 0:
            return flat, np.zeros(0, dtype=bool)
        buf, found = self._grid.hashmap().find(o3c.Tensor.from_numpy(np.ascontiguousarray(keys, dtype=np.int32)))
        buf = buf.numpy().astype(np.int64)
        found = found.numpy().astype(bool)
        flat[:] = buf * res ** 3 + (local[:, 2] * res + local[:, 1]) * res + local[:, 0]
        return flat, found

    def voxels(self, state: VoxelState | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """All voxels the map knows (seen free or TSDF; optionally only those in ``state``):
        ``(centres (N, 3), mean (N,), variance (N,), state (N,))``; mean and
        variance are NaN outside ``TSDF`` voxels."""
        keys, buf = self._active()
        mean_buf, prec_buf, state_buf = self._buffers()
        idx, flat = select_voxels(keys.astype(np.int64), buf, self.block_resolution, state_buf,
                                  -1 if state is None else int(state))
        st = state_buf[flat]
        mean = np.where(st == VoxelState.TSDF, mean_buf[flat], np.nan)
        with np.errstate(divide="ignore"):
            variance = np.where(st == VoxelState.TSDF, 1.0 / prec_buf[flat].astype(np.float64), np.nan)
        return idx * self.voxel_size, mean, variance, st

    def slice_grid(self, lo: np.ndarray, hi: np.ndarray, z: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float, float]]:
        """Images of one voxel layer (the slice layer in 2D) over the xy box ``lo..hi``:
        ``(mean, variance, state, extent)``, row ``i`` at ``y = ymin + i * voxel``
        (so +y is the row index), ``extent = (xmin, xmax, ymin, ymax)`` of the cell edges."""
        z = self.slice_height if z is None else z
        if z is None:
            raise InputError("slice_grid needs z for a 3D map")
        vs = self.voxel_size
        ix = np.arange(int(np.ceil(lo[0] / vs)), int(np.floor(hi[0] / vs)) + 1)
        iy = np.arange(int(np.ceil(lo[1] / vs)), int(np.floor(hi[1] / vs)) + 1)
        gx, gy = np.meshgrid(ix * vs, iy * vs)
        pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, round(z / vs) * vs)], axis=1)
        mean, var, state = self.query(pts)
        shape = gx.shape
        extent = (ix[0] * vs - vs / 2, ix[-1] * vs + vs / 2, iy[0] * vs - vs / 2, iy[-1] * vs + vs / 2)
        return mean.reshape(shape), var.reshape(shape), state.reshape(shape), extent

    def frontiers(self, lo: np.ndarray, hi: np.ndarray, rescan: bool = False) -> np.ndarray:
        """Centres (N, 3) of frontier voxels inside ``lo..hi``: unseen voxels face-adjacent to
        seen-free ones (Sec. V), sorted by key.  In the 2D slice mode only in-layer neighbours
        count.

        Each block's frontier voxels are kept, for the last bounds asked, and only the blocks
        changed since (:meth:`changed_blocks`) and their face neighbours are scanned again
        (a block's frontier voxels depend on its voxels and those next to it only): the
        same voxels as scanning the whole map, for a cost that follows what changed.
        ``rescan``: scan every block (the kept voxels are replaced)."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        kept = self._frontiers
        if not rescan and kept is not None and np.array_equal(kept[0], lo) and np.array_equal(kept[1], hi):
            per_block = kept[3]
            changed = self.changed_blocks(kept[2])
            around = np.vstack([np.zeros((1, 3), dtype=np.int64), FACE_STEPS])  # a block and its face neighbours
            blocks = voxels.unique_indices((changed[:, None, :] + around[None]).reshape(-1, 3))
        else:
            per_block = {}
            blocks = self._active()[0].astype(np.int64)
        keys, counts = frontier_keys(self.view(), lo, hi, self.slice_height is not None, np.ascontiguousarray(blocks))
        end = 0
        for block, count in zip(map(tuple, blocks.tolist()), counts.tolist()):
            if count:
                per_block[block] = keys[end:end + count].copy()
            else:
                per_block.pop(block, None)
            end += count
        self._frontiers = (lo.copy(), hi.copy(), self._version, per_block)
        every = np.concatenate(list(per_block.values())) if per_block else np.zeros(0, dtype=np.int64)
        return voxels.unpack_voxel_keys(voxels.unique_keys(every)) * self.voxel_size

    # --------------------------------------------------------------- statistics
    def statistics(self) -> MapStatistics:
        """All of the map statistics of Fig. 5.  Kept between calls: only the blocks that
        changed since the last call are read again (the totals are exact integers, so the
        result is that of one pass over every allocated voxel, bit for bit)."""
        # The blocks changed since the last call go back into the totals (_allocate took them out).
        changed = self.changed_blocks(self._stats_version)
        if len(changed):
            buf, found = self._grid.hashmap().find(o3c.Tensor.from_numpy(np.ascontiguousarray(changed, np.int32)))
            self._count_in_statistics(buf.numpy().astype(np.int64)[found.numpy().astype(bool)], 1)
        self._stats_version = self._version
        seen, n_tsdf, exact = self._stats_totals
        # Differential entropy sum_i 1/2 log(2 pi e sigma_i^2) over the TSDF cells (eq. 20),
        # exactly rounded (math.fsum's, bit for bit), so the total does not depend on the order
        # of the blocks (Open3D's hash map hands them out in an order that may differ between runs).
        # (Where a term is not finite, fsum's answer from every allocated voxel.)
        entropy = scaled_to_float(exact) if exact is not None else exact_sum(self._entropy_terms(self._active()[1])[1])
        return MapStatistics(tsdf_cells=n_tsdf, seen_cells=seen,
                             entropy=entropy, average_entropy=entropy / n_tsdf if n_tsdf else math.nan)

    @property
    def num_tsdf_cells(self) -> int:
        """Voxels holding an SDF belief (|m_i| within the truncation band)."""
        return self.statistics().tsdf_cells

    @property
    def num_seen_cells(self) -> int:
        """Voxels observed at all (seen free or TSDF): the explored volume in cells (Fig. 5)."""
        return self.statistics().seen_cells

    def entropy(self) -> float:
        """Differential entropy ``sum_i 1/2 log(2 pi e sigma_i^2)`` over the TSDF cells (eq. 20, Fig. 5)."""
        return self.statistics().entropy

    def average_entropy(self) -> float:
        """Entropy per TSDF cell (Fig. 5, middle); NaN for an empty map."""
        return self.statistics().average_entropy

    # ------------------------------------------------------------------ outputs
    def extract_mesh(self) -> o3d.geometry.TriangleMesh:
        """Triangle mesh of the zero crossing of the mean: marching cubes over the TSDF
        voxels in 3D; in the 2D slice mode the slice's zero contour (marching squares)
        extruded to a wall one voxel high around the slice layer.  An empty mesh where the
        map has no surface.  A copy of the one extraction per state of the map."""
        if self._mesh is None:
            self._mesh = self._extract_slice_mesh() if self.slice_height is not None else self._extract_volume_mesh()
        return o3d.geometry.TriangleMesh(self._mesh)

    def _extract_volume_mesh(self) -> o3d.geometry.TriangleMesh:
        centres, mean, _, _ = self.voxels(VoxelState.TSDF)
        if not np.any(mean <= 0.0):
            return o3d.geometry.TriangleMesh()  # nothing behind a surface: no zero crossing anywhere
        # Marching cubes reads the mean where the weight (precision) is positive; the voxels
        # that take part beside the TSDF voxels get their value and a tiny weight for the
        # extraction (:meth:`_mesh_closure`).  The map keeps no value there: the buffers are
        # restored before returning.
        free, value, unseen, unseen_value = self._mesh_closure(np.round(centres / self.voxel_size).astype(np.int64),
                                                               mean)
        mean_buf, prec_buf, _ = self._buffers()
        mean_buf[free] = np.maximum(value, 0.1 * self.voxel_size)
        prec_buf[free] = np.finfo(np.float32).tiny
        mean_buf[unseen] = np.minimum(unseen_value, -0.1 * self.voxel_size)
        prec_buf[unseen] = np.finfo(np.float32).tiny
        try:
            return self._grid.extract_triangle_mesh(weight_threshold=np.finfo(np.float32).tiny / 2).to_legacy()
        except RuntimeError as exc:
            # Open3D fails on colouring an empty result when no cube holds a crossing.
            if "has shape {0}" in str(exc):
                return o3d.geometry.TriangleMesh()
            raise
        finally:
            mean_buf[free] = 0.0
            prec_buf[free] = 0.0
            mean_buf[unseen] = 0.0
            prec_buf[unseen] = 0.0

    def _mesh_closure(self, idx: np.ndarray, mean: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The voxels that mesh extraction lets take part beside the TSDF voxels ``idx``
        (N, 3 voxel indices, means ``mean``), and their values, each the mean of what the
        TSDF voxels next to it propose (:func:`volexplore.kernels.queries.mesh_closure`):
        ``(free, free_value, unseen, unseen_value)``, flat buffer indices and values.

        Free: a voxel seen free lies beyond the positive truncation of every surface seen
        through it; next to a voxel v less than a voxel behind a surface (mean mu_v) it takes
        part, so that the surface between the two is closed too (the face of a door jamb or
        of a thin pole, whose front voxels the rays past its edge saw free).  Its value puts
        the crossing |mu_v| from v: voxel - |mu_v|.  Only on the side the surface faces: the
        voxel opposite is deeper behind it (a smaller mean) or unseen.  Seen free on both
        sides, v is inside a thin object only if it is less than 0.75 voxel behind its
        surface; deeper, it is the shadow that the negative band casts behind a thin object
        into free space.

        Unseen: behind a voxel v within half a voxel of a surface, where the voxel behind v
        was never updated (a floor seen at grazing incidence: eq. (7)'s negative band,
        trunc_neg along the ray, is only c trunc_neg thick across the surface).  That unknown
        voxel takes the field extended linearly across v from the voxel f in front of v
        (mu_v minus the rise from v to f: 2 mu_v - mu_f where f is a TSDF voxel, exact for a
        plane), where that is negative.  v on either side of the crossing does it, so every
        cube around the crossing is complete.  A normal-corrected map's values are distances
        across the surface, so where f is seen free the rise is a voxel; eq. (7)'s run along
        the ray (1 / c times the distance), and where f is seen free the field rose past
        trunc_pos.  Measured in tools/bench_surfaces.py and on exploration maps (README,
        "Surfaces")."""
        front, front_value, behind, behind_value = mesh_closure(
            self.view(), np.ascontiguousarray(idx, dtype=np.int64), np.ascontiguousarray(mean, dtype=np.float32),
            float(self.trunc_pos), bool(self.normal_corrected))
        return (*_average_by_index(front, front_value), *_average_by_index(behind, behind_value))

    def _extract_slice_mesh(self) -> o3d.geometry.TriangleMesh:
        import contourpy

        centres, _, _, _ = self.voxels(VoxelState.TSDF)
        mesh = o3d.geometry.TriangleMesh()
        if len(centres) == 0:
            return mesh
        vs = self.voxel_size
        mean, _, state, extent = self.slice_grid(centres.min(axis=0) - vs, centres.max(axis=0) + vs)
        mean[state == VoxelState.SEEN_FREE] = self.trunc_pos  # beyond the positive truncation, as in 3D
        x = extent[0] + vs / 2 + vs * np.arange(mean.shape[1])
        y = extent[2] + vs / 2 + vs * np.arange(mean.shape[0])
        lines = contourpy.contour_generator(x, y, np.ma.masked_invalid(mean)).lines(0.0)
        segments = [np.stack([line[:-1], line[1:]], axis=1) for line in lines if len(line) > 1]
        if not segments:
            return mesh
        seg = np.concatenate(segments)  # (S, 2 ends, xy)
        z_lo, z_hi = self.layer_bounds[0] - 0.25 * vs, self.layer_bounds[1] + 0.25 * vs  # one voxel high
        corners = np.concatenate([np.c_[seg[:, 0], np.full(len(seg), z_lo)], np.c_[seg[:, 1], np.full(len(seg), z_lo)],
                                  np.c_[seg[:, 1], np.full(len(seg), z_hi)], np.c_[seg[:, 0], np.full(len(seg), z_hi)]])
        n = len(seg)
        quad = np.arange(n)[:, None] + n * np.arange(4)[None, :]
        triangles = np.concatenate([quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]])
        mesh.vertices = o3d.utility.Vector3dVector(corners)
        mesh.triangles = o3d.utility.Vector3iVector(triangles.astype(np.int32))
        return mesh

    def save(self, path: str | Path) -> Path:
        """Write the whole map (configuration and every allocated block) to one ``.npz`` file."""
        path = map_file_path(path)
        keys, buf = self._active()
        order = np.lexsort(keys.T[::-1])  # deterministic block order
        keys, buf = keys[order], buf[order]
        res = self.block_resolution
        mean_buf, prec_buf, state_buf = self._buffers()
        shape = (len(buf), res, res, res)
        flat = (buf[:, None] * res ** 3 + np.arange(res ** 3)[None, :]).reshape(-1)
        meta = {"format": _FORMAT, "version": _FORMAT_VERSION, **self.config()}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "wb") as f:
                np.savez_compressed(
                    f, meta=np.array(json.dumps(meta)), keys=keys.astype(np.int32),
                    mean=mean_buf[flat].reshape(shape), precision=prec_buf[flat].reshape(shape),
                    state=state_buf[flat].reshape(shape),
                )
        except OSError as exc:
            raise MapFileError(f"cannot write map file {path}: {exc.strerror or exc}") from exc
        return path

    def config(self) -> dict:
        """Constructor arguments that reproduce this map's configuration."""
        return {
            "voxel_size": self.voxel_size, "trunc_pos": self.trunc_pos, "trunc_neg": self.trunc_neg,
            "taper_eps": self.taper_eps, "depth_jump": self.depth_jump, "incidence_floor": self.incidence_floor,
            "normal_corrected": self.normal_corrected,
            "block_resolution": self.block_resolution, "slice_height": self.slice_height,
            "depth_min": self.depth_min, "noise_coeff": self.noise_coeff, "noise_model": self.noise_model,
        }

    @classmethod
    def load(cls, path: str | Path) -> "GaussianTSDF":
        """Read a map written by :meth:`save` (format versions 1 and 2).  A file of another
        format or version, or a damaged one, raises :class:`MapFileError` naming it."""
        path = Path(path)
        if not path.is_file():
            raise MapFileError(f"map file {path} does not exist")
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = {"meta", "keys", "mean", "precision", "state"} - set(data.files)
                if missing:
                    raise MapFileError(f"{path} is not a volexplore map file (no {', '.join(sorted(missing))} array)")
                meta = json.loads(str(data["meta"]))
                if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
                    got = meta.get("format") if isinstance(meta, dict) else None
                    raise MapFileError(f"{path} is not a volexplore map file (format {got!r})")
                if meta.get("version") not in _READABLE_VERSIONS:
                    raise MapFileError(f"{path} is a volexplore map of format version {meta.get('version')!r}; "
                                       f"this volexplore reads versions {', '.join(map(str, _READABLE_VERSIONS))}")
                arrays = {name: data[name] for name in ("keys", "mean", "precision", "state")}
        except MapFileError:
            raise
        except Exception as exc:  # zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError ...
            raise MapFileError(f"{path} is not a readable volexplore map file (damaged? {type(exc).__name__}: "
                               f"{exc})") from exc
        config = {k: v for k, v in meta.items() if k not in ("format", "version")}
        known = set(inspect.signature(cls.__init__).parameters) - {"self", "initial_blocks"}
        if set(config) - known:
            raise MapFileError(f"{path}: unknown map settings {sorted(set(config) - known)}")
        keys = arrays["keys"]
        try:
            tsdf = cls(**config, initial_blocks=max(1, 2 * len(keys)))
        except (InputError, TypeError) as exc:
            raise MapFileError(f"{path}: bad map settings: {exc}") from exc
        res = tsdf.block_resolution
        shape = (len(keys), res, res, res)
        if keys.ndim != 2 or keys.shape[1:] != (3,) or not np.issubdtype(keys.dtype, np.integer):
            raise MapFileError(f"{path}: block keys must be an (N, 3) integer array, got {keys.shape} {keys.dtype}")
        for name, dtype in (("mean", np.float32), ("precision", np.float32), ("state", np.uint8)):
            if arrays[name].shape != shape or arrays[name].dtype != dtype:
                raise MapFileError(f"{path}: {name} must be a {dtype.__name__} array of shape {shape} "
                                   f"(block resolution {res}), got {arrays[name].dtype} {arrays[name].shape}")
        if len(np.unique(keys, axis=0)) != len(keys):
            raise MapFileError(f"{path}: repeated block keys")
        if not np.isin(arrays["state"], (VoxelState.UNKNOWN, VoxelState.SEEN_FREE, VoxelState.TSDF)).all():
            raise MapFileError(f"{path}: voxel states must be 0, 1 or 2")
        tsdf_voxels = arrays["state"] == VoxelState.TSDF
        if not (np.isfinite(arrays["mean"][tsdf_voxels]).all() and (arrays["precision"][tsdf_voxels] > 0).all()
                and np.isfinite(arrays["precision"][tsdf_voxels]).all()):
            raise MapFileError(f"{path}: TSDF voxels must have a finite mean and a finite precision > 0")
        if len(keys):
            buf = tsdf._allocate(keys)
            mean_buf, prec_buf, state_buf = tsdf._buffers()
            flat = (buf[:, None] * res ** 3 + np.arange(res ** 3)[None, :]).reshape(-1)
            mean_buf[flat] = arrays["mean"].reshape(-1)
            prec_buf[flat] = arrays["precision"].reshape(-1)
            state_buf[flat] = arrays["state"].reshape(-1)
        return tsdf

    # ------------------------------------------------------------ uncertainty
    def _trilinear(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Trilinear interpolation weights over the 8 voxels around each point (N, 3):
        ``(weights (N, 8), mean (N, 8), variance (N, 8), is_tsdf (N, 8))``, mean and
        variance NaN at the corners that are not TSDF voxels."""
        g = points / self.voxel_size
        base = np.floor(g).astype(np.int64)
        frac = g - base
        corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.int64)
        idx = (base[:, None, :] + corners[None]).reshape(-1, 3)
        weights = np.prod(np.where(corners[None] == 1, frac[:, None, :], 1.0 - frac[:, None, :]), axis=2)
        flat, found = self._flat_indices(idx)
        mean_buf, prec_buf, state_buf = self._buffers()
        state = np.zeros(len(idx), dtype=np.uint8)
        state[found] = state_buf[flat[found]]
        is_tsdf = (state == VoxelState.TSDF).reshape(-1, 8)
        flat = flat.reshape(-1, 8)
        mean = np.where(is_tsdf, mean_buf[flat], np.nan)
        with np.errstate(divide="ignore"):
            variance = np.where(is_tsdf, 1.0 / prec_buf[flat].astype(np.float64), np.nan)
        return weights, mean, variance, is_tsdf

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance at ``points`` (N, 3) by trilinear interpolation of the voxel means.

        Returns ``(distance, variance, valid)``: ``distance = sum_k w_k mu_k`` over the 8
        voxels around the point (trilinear weights ``w_k``), its variance
        ``sum_k w_k^2 sigma_k^2`` (the voxels' beliefs are independent, eq. 3), and
        ``valid``, true where every voxel with ``w_k > 0`` is a TSDF voxel (the point is
        inside the truncation band); distance and variance are NaN elsewhere."""
        points = self._check_points(points)
        w, mean, var, is_tsdf = self._trilinear(points)
        valid = np.all(is_tsdf | (w <= 0.0), axis=1)
        distance = np.full(len(points), np.nan)
        variance = np.full(len(points), np.nan)
        wv = np.where(w > 0.0, w, 0.0)[valid]
        distance[valid] = np.sum(wv * np.nan_to_num(mean[valid]), axis=1)
        variance[valid] = np.sum(wv * wv * np.nan_to_num(var[valid]), axis=1)
        return distance, variance, valid

    @staticmethod
    def _check_points(points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InputError(f"points must have shape (N, 3), got {points.shape}")
        if not np.isfinite(points).all():
            raise InputError("points contain NaN or infinite coordinates")
        return points

    def interpolated_variance(self, points: np.ndarray) -> np.ndarray:
        """Variance at ``points`` (N, 3) interpolated trilinearly over the TSDF voxels around
        each point (the weights renormalised over them); NaN where none is a TSDF voxel.
        On a marching-cubes vertex, which lies on an edge between two TSDF voxels, this is
        the linear interpolation of their variances along the edge."""
        w, _, var, is_tsdf = self._trilinear(self._check_points(points))
        w = np.where(is_tsdf, w, 0.0)
        total = w.sum(axis=1)
        out = np.full(len(w), np.nan)
        ok = total > 0.0
        out[ok] = np.sum(w[ok] * np.nan_to_num(var[ok]), axis=1) / total[ok]
        return out

    def extract_variance_mesh(self, log_range: tuple[float, float] | None = None) -> o3d.t.geometry.TriangleMesh:
        """The mesh of :meth:`extract_mesh` with each vertex's interpolated variance
        (:meth:`interpolated_variance`, m^2) as the vertex attribute ``variance`` (float32,
        (N, 1)) and ``colors``: viridis over log10 variance (dark = certain), over
        ``log_range`` (default the vertices' 1st-99th percentile).  Write it with
        :func:`write_variance_ply` to keep the scalar."""
        from .recorder import VARIANCE_LUT

        legacy = self.extract_mesh()
        vertices = np.asarray(legacy.vertices)
        if len(vertices) == 0:  # from_legacy would leave out the (empty) positions and indices
            mesh = o3d.t.geometry.TriangleMesh(o3c.Tensor(np.zeros((0, 3), np.float32)),
                                               o3c.Tensor(np.zeros((0, 3), np.int32)))
        else:
            mesh = o3d.t.geometry.TriangleMesh.from_legacy(legacy)
        variance = self.interpolated_variance(vertices) if len(vertices) else np.zeros(0)
        logv = np.log10(variance) if len(variance) else variance
        if log_range is None:
            log_range = tuple(np.nanpercentile(logv, [1.0, 99.0])) if np.isfinite(logv).any() else (-6.0, -2.0)
        lo, hi = float(log_range[0]), float(log_range[1])
        t = np.clip((np.nan_to_num(logv, nan=hi) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
        colours = VARIANCE_LUT[np.round(t * (len(VARIANCE_LUT) - 1)).astype(np.intp)].astype(np.float32) / 255.0
        mesh.vertex["variance"] = o3c.Tensor(variance.astype(np.float32).reshape(-1, 1))
        mesh.vertex.colors = o3c.Tensor(colours.reshape(-1, 3))
        return mesh

    def point_cloud(self, which: str = "tsdf", lo: np.ndarray | None = None,
                    hi: np.ndarray | None = None) -> o3d.t.geometry.PointCloud:
        """The voxels the map holds as an ``open3d.t.geometry.PointCloud`` (positions: voxel
        centres, float32):

        * ``"tsdf"``: TSDF voxels, with attributes ``mean`` (m) and ``variance`` (m^2), (N, 1);
        * ``"free"``: seen-free voxels;
        * ``"frontier"``: frontier voxels (unseen, face-adjacent to seen-free ones) inside
          ``lo..hi`` (default: the allocated blocks' bounding box).

        Each also carries ``state`` (uint8 :class:`VoxelState`, (N, 1))."""
        if which == "frontier":
            if lo is None or hi is None:
                keys, _ = self._active()
                if len(keys) == 0:
                    lo, hi = np.zeros(3), np.zeros(3)
                else:
                    lo = keys.min(axis=0) * self.block_size - self.voxel_size
                    hi = (keys.max(axis=0) + 1) * self.block_size
            centres = self.frontiers(lo, hi)
            mean = variance = None
            state = np.full(len(centres), VoxelState.UNKNOWN, dtype=np.uint8)
        elif which in ("tsdf", "free"):
            centres, mean, variance, state = self.voxels(VoxelState.TSDF if which == "tsdf" else VoxelState.SEEN_FREE)
        else:
            raise InputError(f"which must be 'tsdf', 'free' or 'frontier', got {which!r}")
        pcd = o3d.t.geometry.PointCloud(o3c.Tensor(np.ascontiguousarray(centres, dtype=np.float32).reshape(-1, 3)))
        if which == "tsdf":
            pcd.point["mean"] = o3c.Tensor(mean.astype(np.float32).reshape(-1, 1))
            pcd.point["variance"] = o3c.Tensor(variance.astype(np.float32).reshape(-1, 1))
        pcd.point["state"] = o3c.Tensor(state.astype(np.uint8).reshape(-1, 1))
        return pcd


def write_variance_ply(path: str | Path, mesh: o3d.t.geometry.TriangleMesh) -> Path:
    """Write a mesh from :meth:`GaussianTSDF.extract_variance_mesh` as a binary PLY that keeps
    the per-vertex ``variance`` as a float property beside x, y, z and red, green, blue
    (Open3D's own PLY writer drops custom attributes; its readers, e.g.
    ``open3d.t.io.read_point_cloud``, read the property back)."""
    path = Path(path)
    v = mesh.vertex.positions.numpy().astype(np.float32)
    n = len(v)
    variance = mesh.vertex["variance"].numpy().reshape(-1).astype(np.float32) if "variance" in mesh.vertex \
        else np.full(n, np.nan, np.float32)
    colours = (np.clip(mesh.vertex.colors.numpy(), 0, 1) * 255).round().astype(np.uint8) if "colors" in mesh.vertex \
        else np.full((n, 3), 200, np.uint8)
    tri = mesh.triangle.indices.numpy().astype(np.int32) if "indices" in mesh.triangle else np.zeros((0, 3), np.int32)
    vert = np.empty(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
                              ("blue", "u1"), ("variance", "<f4")])
    vert["x"], vert["y"], vert["z"] = v[:, 0], v[:, 1], v[:, 2]
    vert["red"], vert["green"], vert["blue"] = colours[:, 0], colours[:, 1], colours[:, 2]
    vert["variance"] = variance
    faces = np.empty(len(tri), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = tri
    header = ("ply\nformat binary_little_endian 1.0\ncomment volexplore Gaussian TSDF: per-vertex variance (m^2)\n"
              f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty float variance\n"
              f"element face {len(tri)}\nproperty list uchar int vertex_indices\nend_header\n")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            f.write(header.encode("ascii"))
            f.write(vert.tobytes())
            f.write(faces.tobytes())
    except OSError as exc:
        raise InputError(f"cannot write mesh file {path}: {exc.strerror or exc}") from exc
    return path


def build_tsdf(config: Config, slice_height: float | None = None, *, exploring: bool = False) -> GaussianTSDF:
    """The map that ``config`` describes (``[map]``; ``trunc_pos`` defaults to the robot's
    radius plus its safety margin, Sec. VI); ``slice_height``: a planar map's voxel layer.
    ``map.normal_corrected`` unset: the map's own default for mapping, off for ``exploring``
    (an explorer's map keeps eq. 7 as printed: see the README's deviations)."""
    m, r = config.map, config.robot
    trunc_pos = r.radius + r.safety_margin if m.trunc_pos is None else m.trunc_pos
    normal_corrected = False if (m.normal_corrected is None and exploring) else m.normal_corrected
    try:
        return GaussianTSDF(m.voxel_size, trunc_pos=trunc_pos, trunc_neg=m.trunc_neg, taper_eps=m.taper_eps,
                            incidence_floor=m.incidence_floor, normal_corrected=normal_corrected,
                            block_resolution=m.block_resolution, slice_height=slice_height)
    except ValueError as exc:
        raise ConfigError(f"map: {exc}") from exc


def _average_by_index(index: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct entries of ``index`` and the mean of ``values`` over each."""
    unique, pair = np.unique(index, return_inverse=True)
    total = np.bincount(pair, weights=values, minlength=len(unique))
    return unique, total / np.maximum(np.bincount(pair, minlength=len(unique)), 1)
