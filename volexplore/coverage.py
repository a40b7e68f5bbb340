"""Coverage of what can be observed at all: a ground-truth yardstick for exploration runs.

Ground truth is used here for **evaluation only**; no planner or mapper may read it.

:meth:`ObservableSet.compute` answers, once per scene and robot, "what could a robot of
radius ``robot_radius`` with a sensor of range ``max_range`` observe, starting at
``start_xyz``, inside the exploration ``bounds``?", and :meth:`ObservableSet.coverage`
measures the fraction of that which a :class:`~volexplore.tsdf.GaussianTSDF` has observed:

1. **Reachable positions**: ground-truth free space with clearance ``>= robot_radius``,
   connected to the start.

   * 2D scenes: the TSDF's voxel centres ``(i, j) * voxel_size`` of the slice layer
     ``z = round(slice_height / voxel_size) * voxel_size`` inside the bounds (xy only).
     Clearance is the distance from the voxel centre to the nearest occupied cell of the
     occupancy map (outside the map counts as occupied): the nearest occupied cell is the
     one the exact Euclidean distance transform (``scipy.ndimage.distance_transform_edt``
     with ``return_indices``) assigns to the map cell containing the voxel centre, and
     the distance is measured to that cell's *square* (the extruded wall), so it is exact
     to within a fraction of a cell.  A voxel centre inside an occupied cell has
     clearance 0.  Reachable = the 4-connected component of clear voxels that contains
     the start's voxel.
   * 3D scenes: a grid of voxel centres at ``pose_spacing`` (rounded to a multiple of
     ``voxel_size``; default ``max(2 voxel_size, 0.1)``) inside the bounds; clear where
     :meth:`Scene.distance` (unsigned: the meshes are not watertight) is
     ``>= robot_radius``; reachable = the 6-connected component (``scipy.ndimage.label``)
     containing the start's grid cell.  If the grid would exceed ``max_grid_points``
     points, the spacing is widened (in voxel multiples) until it fits.

   The start itself must be clear (else :class:`VolexploreError`); its cell is the grid
   cell nearest to it, or, if that one is not clear, the nearest clear cell of its 3x3
   (3x3x3) neighbourhood.

2. **What a sensor sees from there**, approximated from a *subsample* of the reachable
   positions (to keep the cost at a few seconds): the reachable cells are binned into
   cubes (squares in 2D) of edge ``view_spacing`` (default 0.5 m) and one cell is drawn
   at random from each bin (``numpy.random.default_rng(seed)``); if more than
   ``max_views`` remain, ``max_views`` of them are drawn at random.  From each such
   view position ``num_directions`` rays are cast in all directions (2D: horizontal, at
   ``slice_height``, evenly spaced with a random rotation per view, default 360; 3D: a
   Fibonacci sphere, randomly rotated per view, default 512), Euclidean range
   ``max_range``.  A ray that hits a surface within range observes the free space along
   it up to the hit, and the surface point it hits; a ray without a hit within range
   observes the free space out to ``max_range`` (as the map clears the space in front
   of a ray that reads "nothing within range", ROS REP 117).

   * 2D: the observable set is the set of free voxels (slice layer, inside the bounds,
     not occupied in the ground-truth map at their centre) that some ray passes through:
     each ray's segment ``[0, t_hit)`` is sampled at half-voxel steps (vectorised numpy,
     chunked) and the samples' voxels are marked on a dense grid.
   * 3D: the observable set is the set of hit points inside the bounds, subsampled to
     one point per voxel: "the observable ground-truth surface samples inside the
     exploration bounds".

   Because of the subsampling this is a slight *under*-estimate of what is observable
   (cells visible only from a few places can be missed); coverage of a thorough run is
   therefore close to, but never above, 1.

3. :meth:`ObservableSet.coverage`: 2D, the fraction of observable free voxels whose state
   in the TSDF is not ``UNKNOWN``; 3D, the fraction of observable surface points within
   ``2 * voxel_size`` of the centre of a ``TSDF`` voxel.

Measured on the 2-core CPU build machine (``ObservableSet.compute`` with the defaults,
5 cm voxels, radius 0.2 m, range 4.5 m; 3 runs each): ``intel`` 1.2-1.6 s (1771 views,
184k observable voxels), ``hallway`` 0.2-0.3 s, ``circles`` 0.3-0.4 s, ``office`` inside
(10, 27, 0)..(22, 39, 2.5) at 0.1 m pose spacing 1.6-1.9 s (334k grid points, 0.4 s of
``compute_distance``; 3000 views, the ``max_views`` cap; 86k surface points).
:meth:`ObservableSet.coverage` takes about 10 ms (intel) and 0.5 s (office, 320k TSDF
cells).
"""

from __future__ import annotations

import json
import math
import time
import weakref
from pathlib import Path
from typing import Optional, Union

import numpy as np
import open3d as o3d
from scipy import ndimage

from .errors import InputError, MapFileError, VolexploreError, check_number
from .scene import Scene
from .kernels.queries import near_tsdf
from .tsdf import GaussianTSDF, VoxelState

__all__ = ["ObservableSet", "fibonacci_sphere"]

_FORMAT = "volexplore-observable-set"
_FORMAT_VERSION = 1
#: Nudge for floor() of coordinates that lie exactly on a cell boundary (in cells):
#: voxel centres ``i * voxel_size`` often coincide with map cell edges.
_EPS_CELLS = 1e-6
#: Clearances are compared as ``clearance >= robot_radius - _CLEAR_TOL`` so that float noise
#: (Open3D distances are float32) does not break ties at exactly the radius.
_CLEAR_TOL = 1e-6

PathLike = Union[str, Path]


# --------------------------------------------------------------------------- helpers


def _count(value, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _vec3(value, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be 3 numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be 3 finite numbers (x, y, z), got {value!r}")
    return arr


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors ``(n, 3)`` float64 (golden-angle spiral)."""
    n = _count(n, "n")
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` uniformly random rotation matrices ``(n, 3, 3)`` (from unit quaternions)."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], axis=1)


def _cast(scene: Scene, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Hit distances ``(N,)`` (float64, inf on a miss) of rays with unit ``dirs``."""
    rays = np.empty((origins.shape[0], 6), dtype=np.float32)
    rays[:, :3] = origins
    rays[:, 3:] = dirs
    if rays.shape[0] == 0:
        return np.empty(0)
    hits = scene.raycasting_scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
    return hits["t_hit"].numpy().astype(np.float64)


def _subsample_views(cells: np.ndarray, block: int, max_views: int,
                     rng: np.random.Generator) -> np.ndarray:
    """Indices into ``cells`` (M, d) int: one random cell per ``block``-cube, at most ``max_views``."""
    if cells.shape[0] == 0:
        return np.empty(0, dtype=np.int64)
    perm = rng.permutation(cells.shape[0])
    bins = np.floor_divide(cells[perm], block)
    _, first = np.unique(bins, axis=0, return_index=True)
    chosen = perm[first]
    if chosen.shape[0] > max_views:
        chosen = rng.choice(chosen, size=max_views, replace=False)
    return np.sort(chosen)


def _nearest_clear(clear: np.ndarray, frac_idx: np.ndarray) -> Optional[tuple]:
    """The clear grid cell nearest to a fractional grid position, among the cell that
    contains its nearest grid point and that cell's neighbours; None if none is clear."""
    base = np.rint(frac_idx).astype(np.int64)
    best, best_d = None, math.inf
    for off in np.ndindex(*(3,) * clear.ndim):
        c = base + np.array(off) - 1
        if np.any(c < 0) or np.any(c >= np.array(clear.shape)) or not clear[tuple(c)]:
            continue
        d = float(np.sum((c - frac_idx) ** 2))
        if d < best_d:
            best, best_d = tuple(int(v) for v in c), d
    return best


# --------------------------------------------------------------------------- 2D ground truth


class _Map2D:
    """Occupancy-map lookups at arbitrary points: occupancy and clearance (distance to the
    square of the nearest occupied cell; outside the map is occupied)."""

    def __init__(self, scene: Scene) -> None:
        occ = scene.occupancy
        self.res = occ.resolution
        self.origin = np.array(occ.origin[:2])
        self.shape = occ.shape
        padded_free = np.pad(occ.free, 1, constant_values=False)  # outside = occupied
        _, inds = ndimage.distance_transform_edt(padded_free, return_indices=True)
        self.near_iy = inds[0]  # padded indices of the nearest occupied cell
        self.near_ix = inds[1]
        self.padded_free = padded_free

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Padded cell indices ``(iy, ix)`` containing ``xy`` (clipped into the padding)."""
        f = (xy - self.origin) / self.res + _EPS_CELLS
        ix = np.clip(np.floor(f[:, 0]).astype(np.int64) + 1, 0, self.shape[1] + 1)
        iy = np.clip(np.floor(f[:, 1]).astype(np.int64) + 1, 0, self.shape[0] + 1)
        return iy, ix

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        iy, ix = self.cells(xy)
        return self.padded_free[iy, ix]

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        iy, ix = self.cells(xy)
        qy, qx = self.near_iy[iy, ix], self.near_ix[iy, ix]
        # Centre of padded cell (qy, qx) = origin + (q - 1 + 0.5) * res.
        cx = self.origin[0] + (qx - 0.5) * self.res
        cy = self.origin[1] + (qy - 0.5) * self.res
        dx = np.maximum(np.abs(xy[:, 0] - cx) - 0.5 * self.res, 0.0)
        dy = np.maximum(np.abs(xy[:, 1] - cy) - 0.5 * self.res, 0.0)
        return np.where(self.padded_free[iy, ix], np.hypot(dx, dy), 0.0)


def _voxel_range(lo: float, hi: float, step: float) -> tuple[int, int]:
    """Integer ``k`` range ``[k0, k1]`` with ``lo <= k * step <= hi`` (tolerant)."""
    k0 = int(math.ceil(lo / step - 1e-9))
    k1 = int(math.floor(hi / step + 1e-9))
    return k0, k1


# --------------------------------------------------------------------------- the set


class ObservableSet:
    """What a robot could observe in a scene, and the coverage of a map against it.

    Build with :meth:`compute` (or :meth:`load`).  See the module docstring for the
    definitions and the subsampling.

    Attributes:
        is_2d: True for occupancy-map scenes (the observable set is free voxels).
        voxel_size: the voxel edge the set was computed for (m).
        robot_radius, max_range: the robot and sensor it was computed for (m).
        bounds: ``(lo, hi)`` float64 ``(3,)`` exploration bounds.
        layer: 2D only, the integer voxel z index of the slice layer (else None).
        voxels: 2D: ``(N, 3)`` int64 voxel indices of the observable free voxels
            (centres at ``voxels * voxel_size``); 3D: empty ``(0, 3)``.
        surface_points: 3D: ``(N, 3)`` float64 observable surface points (one per
            voxel); 2D: empty ``(0, 3)``.
        view_positions: ``(V, 3)`` the reachable positions the rays were cast from.
        params: the arguments of :meth:`compute` (JSON-able).
        timings: seconds spent per stage of :meth:`compute` (``reachable_s``,
            ``rays_s``, ``total_s``); empty after :meth:`load`.
    """

    def __init__(self, *, is_2d: bool, voxel_size: float, robot_radius: float, max_range: float,
                 bounds: tuple[np.ndarray, np.ndarray], layer: Optional[int],
                 voxels: np.ndarray, surface_points: np.ndarray, reachable_positions: np.ndarray,
                 view_positions: np.ndarray, params: Optional[dict] = None,
                 timings: Optional[dict] = None, scene_name: str = "") -> None:
        self.is_2d = bool(is_2d)
        self.voxel_size = float(voxel_size)
        self.robot_radius = float(robot_radius)
        self.max_range = float(max_range)
        self.bounds = (np.asarray(bounds[0], dtype=np.float64).copy(),
                       np.asarray(bounds[1], dtype=np.float64).copy())
        self.layer = None if layer is None else int(layer)
        self.voxels = np.asarray(voxels, dtype=np.int64).reshape(-1, 3)
        self.surface_points = np.asarray(surface_points, dtype=np.float64).reshape(-1, 3)
        self._reachable = np.asarray(reachable_positions, dtype=np.float64).reshape(-1, 3)
        self.view_positions = np.asarray(view_positions, dtype=np.float64).reshape(-1, 3)
        self.params = dict(params or {})
        self.timings = dict(timings or {})
        self.scene_name = str(scene_name)
        # observed_mask's kept answer: (the map, its version, the tolerance, the mask); the
        # elements grouped by the map block they lie in, for the blocks' size (_by_block)
        self._kept: tuple | None = None
        self._blocks: tuple | None = None

    def __repr__(self) -> str:
        kind = "2D free voxels" if self.is_2d else "3D surface points"
        return (f"ObservableSet({self.scene_name!r}, {self.num_observable} {kind}, "
                f"{self._reachable.shape[0]} reachable positions, {self.view_positions.shape[0]} views, "
                f"voxel_size={self.voxel_size})")

    # ----------------------------------------------------------------- accessors

    @property
    def num_observable(self) -> int:
        """Number of observable elements (2D: free voxels; 3D: surface points)."""
        return int(self.voxels.shape[0] if self.is_2d else self.surface_points.shape[0])

    @property
    def reachable_positions(self) -> np.ndarray:
        """``(M, 3)`` float64 reachable positions (2D: voxel centres of the slice layer;
        3D: the pose grid's cell centres)."""
        return self._reachable

    @property
    def points(self) -> np.ndarray:
        """``(N, 3)`` metric points of the observable set (2D: voxel centres)."""
        if self.is_2d:
            return self.voxels * self.voxel_size
        return self.surface_points

    # ----------------------------------------------------------------- construction

    @classmethod
    def compute(cls, scene: Scene, *, start_xyz, robot_radius: float, max_range: float,
                voxel_size: float, bounds=None, num_directions: Optional[int] = None,
                pose_spacing: Optional[float] = None, view_spacing: float = 0.5,
                max_views: int = 3000, max_grid_points: int = 2_000_000,
                seed: int = 0, chunk_elements: int = 4_000_000) -> "ObservableSet":
        """Compute the observable set of ``scene`` (see the module docstring).

        Args:
            scene: the ground-truth :class:`Scene`.
            start_xyz: ``(3,)`` start position (2D: z is ignored).
            robot_radius: required clearance of reachable positions (m, >= 0).
            max_range: Euclidean sensor range (m).
            voxel_size: the TSDF's voxel edge (m).
            bounds: ``(lo (3,), hi (3,))`` exploration bounds, default ``scene.bounds``
                (2D: only x and y are used).
            num_directions: rays per view (default 360 in 2D, 512 in 3D).
            pose_spacing: 3D pose grid spacing (default ``max(2 voxel_size, 0.1)``);
                unused in 2D (the grid is the voxel grid).
            view_spacing: bin edge for subsampling the view positions (m).
            max_views: at most this many view positions.
            max_grid_points: 3D pose grid size cap (the spacing is widened to fit).
            seed: seeds the view subsampling and the ray rotations.
            chunk_elements: 2D ray samples per vectorised chunk (memory bound).

        Raises:
            VolexploreError (:class:`InputError`) for bad arguments, or if the start is
            not clear, with its clearance in the message.
        """
        if not isinstance(scene, Scene):
            raise InputError(f"scene must be a volexplore Scene, got {type(scene).__name__}")
        t0 = time.perf_counter()
        start = _vec3(start_xyz, "start_xyz")
        robot_radius = check_number("robot_radius", robot_radius, strict=False)
        max_range = check_number("max_range", max_range)
        voxel_size = check_number("voxel_size", voxel_size)
        view_spacing = check_number("view_spacing", view_spacing)
        max_views = _count(max_views, "max_views")
        max_grid_points = _count(max_grid_points, "max_grid_points")
        chunk_elements = _count(chunk_elements, "chunk_elements", 1000)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        if bounds is None:
            lo, hi = (np.asarray(b, dtype=np.float64).copy() for b in scene.bounds)
        else:
            try:
                lo, hi = bounds
            except (TypeError, ValueError):
                raise InputError(f"bounds must be (lo (3,), hi (3,)) or None, got {bounds!r}") from None
            lo, hi = _vec3(lo, "bounds lo"), _vec3(hi, "bounds hi")
        dims = slice(0, 2) if scene.is_2d else slice(0, 3)
        if np.any(hi[dims] <= lo[dims]):
            raise InputError(f"bounds must satisfy lo < hi, got lo={lo.tolist()}, hi={hi.tolist()}")
        if num_directions is None:
            num_directions = 360 if scene.is_2d else 512
        num_directions = _count(num_directions, "num_directions")
        if pose_spacing is None:
            pose_spacing = max(2.0 * voxel_size, 0.1)
        pose_spacing = check_number("pose_spacing", pose_spacing)
        params = {"start_xyz": start.tolist(), "num_directions": num_directions,
                  "pose_spacing": None if scene.is_2d else pose_spacing, "view_spacing": view_spacing,
                  "max_views": max_views, "seed": int(seed)}
        rng = np.random.default_rng(int(seed))
        common = dict(voxel_size=voxel_size, robot_radius=robot_radius, max_range=max_range,
                      bounds=(lo, hi), scene_name=scene.name)
        if scene.is_2d:
            out = cls._compute_2d(scene, start, lo, hi, robot_radius, max_range, voxel_size,
                                  num_directions, view_spacing, max_views, rng, chunk_elements)
        else:
            out = cls._compute_3d(scene, start, lo, hi, robot_radius, max_range, voxel_size,
                                  num_directions, pose_spacing, view_spacing, max_views,
                                  max_grid_points, rng)
        fields, timings = out
        if not scene.is_2d:
            params["pose_spacing"] = fields.pop("pose_spacing")
        timings["total_s"] = time.perf_counter() - t0
        return cls(**common, **fields, params=params, timings=timings)

    @staticmethod
    def _compute_2d(scene, start, lo, hi, robot_radius, max_range, v, num_directions,
                    view_spacing, max_views, rng, chunk_elements):
        t0 = time.perf_counter()
        gt = _Map2D(scene)
        layer = int(round(scene.slice_height / v))
        ix0, ix1 = _voxel_range(lo[0], hi[0], v)
        iy0, iy1 = _voxel_range(lo[1], hi[1], v)
        nx, ny = ix1 - ix0 + 1, iy1 - iy0 + 1
        if nx < 1 or ny < 1:
            raise InputError(f"bounds {lo[:2].tolist()}..{hi[:2].tolist()} contain no voxel centre "
                             f"at voxel_size {v}")
        xs = (np.arange(ix0, ix1 + 1) * v)
        ys = (np.arange(iy0, iy1 + 1) * v)
        grid_xy = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)  # (nx*ny, 2)
        clear = (gt.clearance(grid_xy) >= robot_radius - _CLEAR_TOL).reshape(nx, ny)
        start_clear = float(gt.clearance(start[None, :2])[0])
        inside = np.all(start[:2] >= lo[:2]) and np.all(start[:2] <= hi[:2])
        if start_clear < robot_radius - _CLEAR_TOL or not inside:
            where = "outside the bounds" if not inside else (
                f"in collision: its clearance to the nearest occupied map cell is {start_clear:.3f} m "
                f"< robot_radius {robot_radius} m")
            raise VolexploreError(f"scene {scene.name!r}: start {start[:2].round(3).tolist()} is {where}")
        cell = _nearest_clear(clear, np.array([start[0] / v - ix0, start[1] / v - iy0]))
        if cell is None:
            raise VolexploreError(f"scene {scene.name!r}: start {start[:2].round(3).tolist()} is clear but "
                                  f"no voxel centre next to it has clearance >= {robot_radius} m")
        labels, _ = ndimage.label(clear)  # 4-connected
        reach = labels == labels[cell]
        rcells = np.argwhere(reach)  # (M, 2) grid indices
        z = layer * v
        reachable = np.column_stack([(rcells + [ix0, iy0]) * v, np.full(rcells.shape[0], z)])
        t1 = time.perf_counter()

        # Views and rays.
        block = max(1, int(round(view_spacing / v)))
        vidx = _subsample_views(rcells, block, max_views, rng)
        views = reachable[vidx]
        nv = views.shape[0]
        offsets = rng.random(nv) * (2.0 * math.pi / num_directions)
        ang = offsets[:, None] + np.arange(num_directions)[None, :] * (2.0 * math.pi / num_directions)
        dirs = np.zeros((nv * num_directions, 3))
        dirs[:, 0] = np.cos(ang).reshape(-1)
        dirs[:, 1] = np.sin(ang).reshape(-1)
        origins = np.repeat(np.column_stack([views[:, :2], np.full(nv, scene.slice_height)]),
                            num_directions, axis=0)
        t_hit = np.minimum(_cast(scene, origins, dirs), max_range)
        org, dr, th = origins[:, :2], dirs[:, :2], t_hit

        # Dense mark grid over the bounds' voxels plus a one-voxel ring that catches
        # (and discards) samples outside the bounds.
        marks = np.zeros((nx + 2, ny + 2), dtype=bool)
        step = 0.5  # in voxels
        o_v = (org / v - np.array([ix0 - 1, iy0 - 1])).astype(np.float32)  # grid units
        t_v = (th / v).astype(np.float32)
        nsteps = np.ceil(t_v / step).astype(np.int64)  # samples k * step < t_v, k = 0..n-1
        order = np.argsort(nsteps, kind="stable")
        o_v, d_v, t_v, nsteps = o_v[order], dr[order].astype(np.float32), t_v[order], nsteps[order]
        i = 0
        nrays = nsteps.shape[0]
        while i < nrays:
            # Grow the chunk while (rays x longest ray) fits in chunk_elements.
            j = min(nrays, i + max(1, chunk_elements // max(1, int(nsteps[min(nrays - 1, i)]))))
            while j > i + 1 and (j - i) * int(nsteps[j - 1]) > chunk_elements:
                j = i + max(1, (j - i) // 2)
            m = int(nsteps[j - 1])
            if m == 0:
                i = j
                continue
            t = np.arange(m, dtype=np.float32) * np.float32(step)
            valid = t[None, :] < t_v[i:j, None]
            gx = np.rint(o_v[i:j, 0:1] + t[None, :] * d_v[i:j, 0:1])
            gy = np.rint(o_v[i:j, 1:2] + t[None, :] * d_v[i:j, 1:2])
            np.clip(gx, 0, nx + 1, out=gx)
            np.clip(gy, 0, ny + 1, out=gy)
            lin = gx.astype(np.int64) * (ny + 2) + gy.astype(np.int64)
            marks.reshape(-1)[lin[valid]] = True
            i = j
        marks = marks[1:-1, 1:-1]
        cand = np.argwhere(marks)
        cxy = (cand + [ix0, iy0]) * v
        free = gt.is_free(cxy.astype(np.float64))
        cand = cand[free]
        voxels = np.column_stack([cand + [ix0, iy0], np.full(cand.shape[0], layer)]).astype(np.int64)
        t2 = time.perf_counter()
        fields = dict(is_2d=True, layer=layer, voxels=voxels, surface_points=np.empty((0, 3)),
                      reachable_positions=reachable, view_positions=views)
        return fields, {"reachable_s": t1 - t0, "rays_s": t2 - t1}

    @staticmethod
    def _compute_3d(scene, start, lo, hi, robot_radius, max_range, v, num_directions,
                    pose_spacing, view_spacing, max_views, max_grid_points, rng):
        t0 = time.perf_counter()
        mult = max(1, int(round(pose_spacing / v)))
        while True:
            s = mult * v
            ranges = [_voxel_range(lo[a], hi[a], s) for a in range(3)]
            shape = tuple(k1 - k0 + 1 for k0, k1 in ranges)
            if min(shape) < 1:
                raise InputError(f"bounds {lo.tolist()}..{hi.tolist()} contain no pose grid point "
                                 f"at spacing {s} m")
            if math.prod(shape) <= max_grid_points:
                break
            mult += 1
        k0 = np.array([r[0] for r in ranges])
        axes = [np.arange(r[0], r[1] + 1) * s for r in ranges]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        clear = (scene.distance(pts) >= robot_radius - _CLEAR_TOL).reshape(shape)
        inside = bool(np.all(start >= lo) and np.all(start <= hi))
        start_clear = float(scene.distance(start[None])[0])
        if start_clear < robot_radius - _CLEAR_TOL or not inside:
            where = "outside the bounds" if not inside else (
                f"in collision: its distance to the surface is {start_clear:.3f} m "
                f"< robot_radius {robot_radius} m")
            raise VolexploreError(f"scene {scene.name!r}: start {start.round(3).tolist()} is {where}")
        cell = _nearest_clear(clear, start / s - k0)
        if cell is None:
            raise VolexploreError(f"scene {scene.name!r}: start {start.round(3).tolist()} is clear but no "
                                  f"pose grid point next to it (spacing {s} m) has clearance >= {robot_radius} m")
        labels, _ = ndimage.label(clear)  # 6-connected
        reach = labels == labels[cell]
        rcells = np.argwhere(reach)
        reachable = (rcells + k0) * s
        t1 = time.perf_counter()

        block = max(1, int(round(view_spacing / s)))
        vidx = _subsample_views(rcells, block, max_views, rng)
        views = reachable[vidx]
        nv = views.shape[0]
        base = fibonacci_sphere(num_directions)
        rot = _random_rotations(nv, rng)
        dirs = np.einsum("vij,dj->vdi", rot, base).reshape(-1, 3)
        origins = np.repeat(views, num_directions, axis=0)
        t_hit = _cast(scene, origins, dirs)
        ok = t_hit <= max_range
        hits = origins[ok] + t_hit[ok, None] * dirs[ok]
        tol = 1e-4
        hits = hits[np.all(hits >= lo - tol, axis=1) & np.all(hits <= hi + tol, axis=1)]
        if hits.shape[0]:
            keys = np.rint(hits / v).astype(np.int64)
            kmin = keys.min(axis=0)
            ext = keys.max(axis=0) - kmin + 1
            lin = np.ravel_multi_index((keys - kmin).T, tuple(int(e) for e in ext))
            _, first = np.unique(lin, return_index=True)
            hits = hits[np.sort(first)]
        t2 = time.perf_counter()
        fields = dict(is_2d=False, layer=None, voxels=np.empty((0, 3), dtype=np.int64),
                      surface_points=hits, reachable_positions=reachable, view_positions=views,
                      pose_spacing=s)
        return fields, {"reachable_s": t1 - t0, "rays_s": t2 - t1}

    # ----------------------------------------------------------------- coverage

    def _check_tsdf(self, tsdf: GaussianTSDF) -> None:
        if not isinstance(tsdf, GaussianTSDF):
            raise InputError(f"tsdf must be a GaussianTSDF, got {type(tsdf).__name__}")
        if self.is_2d:
            if not math.isclose(tsdf.voxel_size, self.voxel_size, rel_tol=1e-9):
                raise InputError(f"the TSDF's voxel_size {tsdf.voxel_size} differs from the observable "
                                 f"set's {self.voxel_size}: recompute the observable set")
            if tsdf.layer_index != self.layer:
                raise InputError(f"the TSDF's slice layer (slice_height={tsdf.slice_height}) is not the "
                                 f"observable set's voxel layer {self.layer}")

    def observed_mask(self, tsdf: GaussianTSDF, tolerance: Optional[float] = None) -> np.ndarray:
        """bool ``(N,)``: which elements of the observable set ``tsdf`` has observed.

        2D: the voxel's state is not ``UNKNOWN``.  3D: a ``TSDF`` voxel centre lies
        within ``tolerance`` (default ``2 * tsdf.voxel_size``) of the surface point;
        found by looking up the candidate voxels around each point in the map's block
        table (:func:`volexplore.kernels.queries.near_tsdf`), which is equivalent to a
        ``cKDTree`` query of ``tsdf.voxels(VoxelState.TSDF)`` with ``distance_upper_bound``
        but does not extract every voxel of the map.

        The answer is kept for the next call with the same map: a voxel's state only ever
        goes from unknown to seen free to TSDF, so an observed element stays observed, and
        only the others near the blocks changed since (``tsdf.changed_blocks``) are asked again.
        """
        self._check_tsdf(tsdf)
        if self.is_2d:
            points, tol = self.voxels * self.voxel_size, 0.0
        else:
            points = self.surface_points
            tol = 2.0 * tsdf.voxel_size if tolerance is None else check_number("tolerance", tolerance, strict=False)
        kept = self._kept
        if kept is not None and kept[0]() is tsdf and kept[2] == tol and kept[1] <= tsdf.version:
            mask = kept[3].copy()
            ask = self._near_blocks(tsdf.changed_blocks(kept[1]), tsdf, tol)
            ask = ask[~mask[ask]]
        else:
            mask = np.zeros(points.shape[0], dtype=bool)
            ask = np.arange(points.shape[0])
        if len(ask) and tsdf.num_blocks:
            mask[ask] = self._observed(tsdf, points[ask], tol)
        self._kept = (weakref.ref(tsdf), tsdf.version, tol, mask)
        return mask.copy()

    def _observed(self, tsdf: GaussianTSDF, points: np.ndarray, tol: float) -> np.ndarray:
        """observed_mask's test of ``points``, asked of the whole map."""
        if self.is_2d:
            _, _, state = tsdf.query(points)
            return state != VoxelState.UNKNOWN
        return near_tsdf(np.ascontiguousarray(points, dtype=np.float64), float(tol), tsdf.view())

    def _near_blocks(self, changed: np.ndarray, tsdf: GaussianTSDF, tol: float) -> np.ndarray:
        """Indices of the elements whose answer a change of the blocks ``changed`` (M, 3) can
        alter: those in a block within reach (the voxels within ``tol`` of an element lie in
        its own block or the next ``reach`` ones along each axis)."""
        res, vs = tsdf.block_resolution, tsdf.voxel_size
        if self._blocks is None or self._blocks[0] != (vs, res):
            points = self.voxels * vs if self.is_2d else self.surface_points
            home = tsdf.block_keys(points)
            lo = home.min(axis=0) if len(home) else np.zeros(3, dtype=np.int64)
            span = (home.max(axis=0) - lo + 1) if len(home) else np.ones(3, dtype=np.int64)
            code = np.ravel_multi_index((home - lo).T, span)
            order = np.argsort(code, kind="stable")
            self._blocks = ((vs, res), lo, span, code[order], order)
        _, lo, span, codes, order = self._blocks
        if not len(changed) or not len(codes):
            return np.zeros(0, dtype=np.int64)
        reach = int(math.ceil((tol / vs + 1.0) / res))
        steps = np.arange(-reach, reach + 1)
        offsets = np.stack(np.meshgrid(steps, steps, steps, indexing="ij"), -1).reshape(-1, 3)
        near = (changed[:, None, :] + offsets[None]).reshape(-1, 3) - lo
        near = near[((near >= 0) & (near < span)).all(axis=1)]
        near = np.unique(np.ravel_multi_index(near.T, span))
        first, last = np.searchsorted(codes, near, "left"), np.searchsorted(codes, near, "right")
        counts = last - first
        runs = np.repeat(first - (np.cumsum(counts) - counts), counts)  # each run's start, less its offset
        return order[np.arange(int(counts.sum())) + runs]

    def coverage(self, tsdf: GaussianTSDF) -> float:
        """Fraction in ``[0, 1]`` of the observable set that ``tsdf`` has observed
        (see :meth:`observed_mask`); NaN if nothing is observable."""
        if self.num_observable == 0:
            self._check_tsdf(tsdf)
            return math.nan
        return float(np.mean(self.observed_mask(tsdf)))

    # ----------------------------------------------------------------- files

    def save(self, path: PathLike) -> Path:
        """Write the set to one ``.npz`` file (the suffix is added if missing)."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        meta = {"format": _FORMAT, "version": _FORMAT_VERSION, "is_2d": self.is_2d,
                "voxel_size": self.voxel_size, "robot_radius": self.robot_radius,
                "max_range": self.max_range, "layer": self.layer, "params": self.params,
                "scene_name": self.scene_name}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "wb") as f:
                np.savez_compressed(f, meta=np.array(json.dumps(meta)), bounds_lo=self.bounds[0],
                                    bounds_hi=self.bounds[1], voxels=self.voxels,
                                    surface_points=self.surface_points,
                                    reachable_positions=self._reachable, view_positions=self.view_positions)
        except OSError as exc:
            raise MapFileError(f"cannot write observable set file {path}: {exc.strerror or exc}") from exc
        return path

    @classmethod
    def load(cls, path: PathLike) -> "ObservableSet":
        """Read a set written by :meth:`save`; :class:`MapFileError` if it is not one."""
        path = Path(path)
        if not path.is_file():
            raise MapFileError(f"observable set file {path} does not exist")
        names = ("bounds_lo", "bounds_hi", "voxels", "surface_points", "reachable_positions", "view_positions")
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {name: data[name] for name in names}
        except (OSError, ValueError, KeyError, EOFError) as exc:
            raise MapFileError(f"{path} is not a readable observable set file: {exc}") from exc
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT or meta.get("version") != _FORMAT_VERSION:
            raise MapFileError(f"{path} is not a volexplore observable set file")
        try:
            return cls(is_2d=meta["is_2d"], voxel_size=meta["voxel_size"], robot_radius=meta["robot_radius"],
                       max_range=meta["max_range"], bounds=(arrays["bounds_lo"], arrays["bounds_hi"]),
                       layer=meta["layer"], voxels=arrays["voxels"], surface_points=arrays["surface_points"],
                       reachable_positions=arrays["reachable_positions"],
                       view_positions=arrays["view_positions"], params=meta.get("params"),
                       scene_name=meta.get("scene_name", ""))
        except (KeyError, TypeError, ValueError) as exc:
            raise MapFileError(f"{path}: malformed observable set file: {exc}") from exc
