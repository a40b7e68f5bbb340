"""Simulated ground-truth environments: meshes, ROS occupancy maps and depth rendering.

A :class:`Scene` is the *true* environment the robot explores (the unknown map
``m`` of Sec. II).  It renders the depth readings of eq. (4)-(5) by ray casting
(Open3D ``RaycastingScene``, Embree on the CPU) and answers ground-truth queries
(distance to the surface, occupancy, surface samples) that are meant **only for
evaluation**: a planner or mapper must never call them, it only sees depth
readings.

Scenes come from

* triangle meshes (``.ply``, ``.obj``, ``.stl``, ``.off``, ``.glb``, ``.gltf``):
  full 3D scenes, e.g. the builtin ``office`` (Willow Garage floor);
* 2D occupancy maps in the ROS ``map_server`` format (a YAML file plus a PGM/PNG
  image), extruded into walls of ``wall_height``; the 2D robot of Sec. VI senses
  in the horizontal plane ``z = slice_height``.  The builtin ``intel`` map and the
  two generated environments of Sec. VI, ``circles`` and ``hallway``, are 2D.

Conventions: world frame in metres, z up.  Sensor frames follow
:mod:`volexplore.sensors` (OpenCV: x right, y down, z forward; readings are
z-depth).  An :class:`OccupancyMap` is stored bottom row first, so that
``occupied[iy, ix]`` is the cell whose centre is
``(origin_x + (ix + 0.5) res, origin_y + (iy + 0.5) res)``; the ROS image, whose
row 0 is the *top* of the map, is flipped on loading.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import numpy as np
import open3d as o3d
from scipy import ndimage

from .errors import InputError, SceneError, check_number
from .se3 import check_pose, check_pose_batch
from .sensors import Sensor, sensor_noise

__all__ = [
    "SCENES_DIR",
    "BUILTIN_SCENES",
    "MESH_EXTENSIONS",
    "DEFAULT_WALL_HEIGHT",
    "DEFAULT_SLICE_HEIGHT",
    "OccupancyMap",
    "Scene",
    "parse_map_yaml",
    "load_ros_map",
    "load_mesh",
    "extrude_occupancy",
    "random_circles_map",
    "hallway_map",
    "furnished_room",
]

#: Folder holding the builtin scene data (``/work/main/scenes`` next to the package).
SCENES_DIR: Path = Path(__file__).resolve().parent.parent / "scenes"
#: Names accepted by :meth:`Scene.load` besides file paths.
BUILTIN_SCENES: tuple[str, ...] = ("intel", "office", "building", "circles", "hallway", "furnished")
#: Mesh file extensions read with ``open3d.io.read_triangle_mesh``.
MESH_EXTENSIONS: tuple[str, ...] = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")
#: ROS map metadata extensions.
MAP_EXTENSIONS: tuple[str, ...] = (".yaml", ".yml")
#: Height of the walls extruded from a 2D occupancy map (m).
DEFAULT_WALL_HEIGHT = 1.0
#: Height of the 2D robot's sensor plane (m): half the default wall height.
DEFAULT_SLICE_HEIGHT = 0.5
#: Resolution of the generated 2D environments (m per cell).
GENERATED_RESOLUTION = 0.05

_BUILTIN_FILES = {
    "intel": Path("intel") / "intel.yaml",
    "office": Path("office") / "willowgarage.ply",
    "building": Path("office") / "willowgarage.ply",  # the whole building; its own explore.toml
}

PathLike = Union[str, Path]


# --------------------------------------------------------------------------- small helpers


def _as_points(points: np.ndarray, name: str, dims: tuple[int, ...]) -> np.ndarray:
    """Validate an ``(N, d)`` array of finite coordinates with ``d`` in ``dims``; float64 copy."""
    try:
        arr = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array of shape (N, {dims[0]})") from exc
    if arr.ndim != 2 or arr.shape[1] not in dims:
        want = " or ".join(f"(N, {d})" for d in dims)
        raise InputError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite (contains NaN or inf)")
    return arr


def _check_seed(seed: int, name: str = "seed") -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"{name} must be a non-negative integer, got {seed!r}")
    return int(seed)


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximal runs of True along axis 1 of a 2D bool array.

    Returns ``(line, start, stop)``: run ``k`` covers ``mask[line[k], start[k]:stop[k]]``.
    """
    padded = np.zeros((mask.shape[0], mask.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    step = np.diff(padded, axis=1)
    line, start = np.nonzero(step == 1)  # row-major order: starts and stops pair up
    _, stop = np.nonzero(step == -1)
    return line, start, stop


def _quads_to_triangles(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split quads ``(Q, 4, 3)`` (corners counter-clockwise seen from the normal side)
    into vertices ``(4Q, 3)`` and triangles ``(2Q, 3)``."""
    q = corners.shape[0]
    base = 4 * np.arange(q, dtype=np.int64)[:, None]
    tris = np.concatenate([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])], axis=1)
    return corners.reshape(-1, 3), tris.reshape(-1, 3)


def _vertical_quads(fixed: np.ndarray, lo: np.ndarray, hi: np.ndarray, axis: int,
                    height: float, normal_sign: int) -> np.ndarray:
    """Vertical wall quads ``(Q, 4, 3)`` on the planes ``coord[axis] = fixed``.

    Each spans ``lo..hi`` along the other horizontal axis and ``0..height`` in z;
    the corner order makes the normal point along ``normal_sign * e_axis``.
    """
    q = fixed.shape[0]
    other = 1 - axis
    corners = np.empty((q, 4, 3), dtype=np.float64)
    corners[:, :, axis] = fixed[:, None]
    # Counter-clockwise seen from +e_axis for axis 0 is (lo,0),(hi,0),(hi,H),(lo,H);
    # for axis 1 the other axis (x) runs the opposite way.
    a, b = (lo, hi) if (normal_sign > 0) == (axis == 0) else (hi, lo)
    corners[:, 0, other], corners[:, 1, other] = a, b
    corners[:, 2, other], corners[:, 3, other] = b, a
    corners[:, :2, 2] = 0.0
    corners[:, 2:, 2] = height
    return corners


def _horizontal_quads(x0: np.ndarray, x1: np.ndarray, y0: np.ndarray, y1: np.ndarray,
                      z: float, normal_sign: int) -> np.ndarray:
    """Horizontal rectangles ``(Q, 4, 3)`` at height ``z``, normal ``normal_sign * e_z``."""
    corners = np.empty((x0.shape[0], 4, 3), dtype=np.float64)
    xs = (x0, x1, x1, x0) if normal_sign > 0 else (x0, x0, x1, x1)
    ys = (y0, y0, y1, y1) if normal_sign > 0 else (y0, y1, y1, y0)
    for k in range(4):
        corners[:, k, 0], corners[:, k, 1] = xs[k], ys[k]
    corners[:, :, 2] = z
    return corners


# --------------------------------------------------------------------------- minimal YAML


_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_INT_RE = re.compile(r"[-+]?\d+\Z")
_FLOAT_RE = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\Z")
_SPECIAL_FLOATS = {".inf": math.inf, "+.inf": math.inf, "-.inf": -math.inf, ".nan": math.nan}
_UNSUPPORTED_STARTS = ("{", "|", ">", "&", "*", "!", "%", "@", "`", "-")

YamlScalar = Union[int, float, bool, str, None]
YamlValue = Union[YamlScalar, list]


def _strip_comment(line: str) -> str:
    """Drop a ``#`` comment (at line start or after whitespace, outside quotes)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1] in " \t"):
            return line[:i]
    return line


def _parse_scalar(text: str, where: str) -> YamlScalar:
    """One YAML scalar: number, bool, null, quoted or plain string."""
    text = text.strip()
    if not text:
        raise SceneError(f"{where}: empty value")
    if text[0] in "'\"":
        if len(text) < 2 or text[-1] != text[0] or text[0] in text[1:-1]:
            raise SceneError(f"{where}: badly quoted string {text!r}")
        return text[1:-1]
    if text.startswith(_UNSUPPORTED_STARTS) and not _FLOAT_RE.match(text) \
            and text.lower() not in _SPECIAL_FLOATS:
        raise SceneError(f"{where}: unsupported YAML syntax {text!r} (only flat 'key: value' lines)")
    if _INT_RE.match(text):
        return int(text)
    if _FLOAT_RE.match(text):
        return float(text)
    if text.lower() in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text.lower()]
    if text in ("true", "True", "TRUE"):
        return True
    if text in ("false", "False", "FALSE"):
        return False
    if text in ("null", "Null", "NULL", "~"):
        return None
    if any(ch in text for ch in "[]{},"):
        raise SceneError(f"{where}: unsupported YAML syntax {text!r}")
    return text


def parse_map_yaml(text: str, source: str = "<yaml>") -> dict[str, YamlValue]:
    """Parse the flat YAML subset of ROS ``map_server`` metadata files.

    Supported: ``key: value`` lines, ``#`` comments, blank lines, a leading ``---``,
    scalars (int, float, ``true``/``false``, quoted or plain strings) and flat
    ``[a, b, c]`` lists of scalars.  Anything else (indentation/nesting, block
    lists, multi-line values, duplicate keys) raises :class:`SceneError` naming
    ``source`` and the line.  No YAML library is needed.
    """
    result: dict[str, YamlValue] = {}
    seen_content = False
    for number, raw in enumerate(text.splitlines(), start=1):
        where = f"{source} line {number}"
        line = _strip_comment(raw).rstrip()
        if not line.strip():
            continue
        if line.strip() == "---" and not seen_content:
            seen_content = True
            continue
        seen_content = True
        if line[0] in " \t":
            raise SceneError(f"{where}: YAML not parseable: indented/nested content is not supported")
        key, sep, value = line.partition(":")
        key = key.strip()
        if not sep or not _KEY_RE.match(key):
            raise SceneError(f"{where}: YAML not parseable: expected 'key: value', got {raw.strip()!r}")
        if value and value[0] not in " \t":
            raise SceneError(f"{where}: YAML not parseable: expected a space after ':' in {raw.strip()!r}")
        value = value.strip()
        if not value:
            raise SceneError(f"{where}: YAML not parseable: key {key!r} has no value "
                             "(nested mappings are not supported)")
        if key in result:
            raise SceneError(f"{where}: YAML not parseable: duplicate key {key!r}")
        if value.startswith("["):
            if not value.endswith("]") or value.count("[") != 1 or value.count("]") != 1:
                raise SceneError(f"{where}: YAML not parseable: bad or nested list {value!r}")
            inner = value[1:-1].strip()
            result[key] = [] if not inner else [_parse_scalar(v, where) for v in inner.split(",")]
        else:
            result[key] = _parse_scalar(value, where)
    return result


# --------------------------------------------------------------------------- occupancy maps


@dataclass(eq=False)
class OccupancyMap:
    """A 2D occupancy grid (ROS ``map_server`` conventions, yaw 0 only).

    Attributes:
        occupied: bool ``(rows, cols)``; ``occupied[iy, ix]`` is the cell with centre
            ``(origin[0] + (ix + 0.5) * resolution, origin[1] + (iy + 0.5) * resolution)``,
            so row 0 is the *bottom* of the map (the ROS image is flipped).
        resolution: cell size (m).
        origin: ``(x, y, yaw)`` pose of the lower-left corner of cell ``[0, 0]``.
        unknown: bool ``(rows, cols)``, the cells that were *unknown* in the source
            (already merged into ``occupied`` or not, as the loader was told); all
            False for generated maps.
    """

    occupied: np.ndarray
    resolution: float
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    unknown: Optional[np.ndarray] = field(default=None)

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied)
        if occ.dtype != np.bool_ or occ.ndim != 2 or occ.size == 0:
            raise InputError(f"OccupancyMap.occupied must be a non-empty 2D bool array, "
                             f"got dtype {occ.dtype}, shape {occ.shape}")
        self.occupied = np.ascontiguousarray(occ)
        self.resolution = check_number("OccupancyMap.resolution", self.resolution)
        origin = tuple(float(v) for v in self.origin)
        if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
            raise InputError(f"OccupancyMap.origin must be 3 finite numbers (x, y, yaw), got {self.origin!r}")
        if origin[2] != 0.0:
            raise SceneError(f"OccupancyMap.origin yaw {origin[2]!r} is not supported (only yaw 0)")
        self.origin = origin
        if self.unknown is None:
            self.unknown = np.zeros_like(self.occupied)
        else:
            unk = np.asarray(self.unknown)
            if unk.dtype != np.bool_ or unk.shape != occ.shape:
                raise InputError(f"OccupancyMap.unknown must be a bool array of shape {occ.shape}")
            self.unknown = np.ascontiguousarray(unk)

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape ``(rows, cols)``."""
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def free(self) -> np.ndarray:
        """bool ``(rows, cols)``: the cells that are not occupied."""
        return ~self.occupied

    @property
    def extent(self) -> tuple[np.ndarray, np.ndarray]:
        """``(min_xy, max_xy)`` corners of the mapped area (m)."""
        lo = np.array(self.origin[:2])
        return lo, lo + self.resolution * np.array(self.shape[::-1], dtype=np.float64)

    def world_to_cell(self, points_xy: np.ndarray) -> np.ndarray:
        """Cell indices ``(N, 2)`` int64 as ``(iy, ix)`` (row, column) of world points.

        ``points_xy`` is ``(N, 2)`` or ``(N, 3)`` (z ignored).  Indices may lie outside
        the grid; see :meth:`contains`.
        """
        pts = _as_points(points_xy, "points_xy", (2, 3))[:, :2]
        ij = np.floor((pts - np.array(self.origin[:2])) / self.resolution)
        return ij[:, ::-1].astype(np.int64)

    def contains(self, cells: np.ndarray) -> np.ndarray:
        """bool ``(N,)``: which ``(iy, ix)`` cell indices lie inside the grid."""
        rows, cols = self.shape
        return (cells[:, 0] >= 0) & (cells[:, 0] < rows) & (cells[:, 1] >= 0) & (cells[:, 1] < cols)

    def cell_centers(self) -> np.ndarray:
        """World ``(x, y)`` of every cell centre, float64 ``(rows, cols, 2)``."""
        rows, cols = self.shape
        xs = self.origin[0] + (np.arange(cols) + 0.5) * self.resolution
        ys = self.origin[1] + (np.arange(rows) + 0.5) * self.resolution
        out = np.empty((rows, cols, 2))
        out[..., 0] = xs[None, :]
        out[..., 1] = ys[:, None]
        return out

    def is_occupied(self, points_xy: np.ndarray) -> np.ndarray:
        """bool ``(N,)``: occupancy at world points; points outside the map count as occupied."""
        cells = self.world_to_cell(points_xy)
        inside = self.contains(cells)
        out = np.ones(cells.shape[0], dtype=bool)
        out[inside] = self.occupied[cells[inside, 0], cells[inside, 1]]
        return out


_REQUIRED_MAP_FIELDS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_MAP_MODES = ("trinary", "scale", "raw")


def _is_number(value: YamlValue) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_map_fields(meta: dict[str, YamlValue], path: Path) -> None:
    """Validate ROS map metadata fields; :class:`SceneError` naming file and field."""
    for key in _REQUIRED_MAP_FIELDS:
        if key not in meta:
            hint = " (ROS map_server requires it; use 0 for black = occupied)" if key == "negate" else ""
            raise SceneError(f"{path}: missing required field '{key}'{hint}")
    if not isinstance(meta["image"], str) or not meta["image"]:
        raise SceneError(f"{path}: field 'image' must be a file name, got {meta['image']!r}")
    res = meta["resolution"]
    if not _is_number(res) or not math.isfinite(res) or res <= 0:
        raise SceneError(f"{path}: field 'resolution' must be a positive number, got {res!r}")
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) != 3 or not all(
            _is_number(v) and math.isfinite(v) for v in origin):
        raise SceneError(f"{path}: field 'origin' must be a list of 3 finite numbers [x, y, yaw], got {origin!r}")
    if origin[2] != 0:
        raise SceneError(f"{path}: field 'origin' has yaw {origin[2]!r}: a rotated map is not supported (yaw must be 0)")
    if meta["negate"] not in (0, 1) or not isinstance(meta["negate"], (int, bool)):
        raise SceneError(f"{path}: field 'negate' must be 0 or 1, got {meta['negate']!r}")
    for key in ("occupied_thresh", "free_thresh"):
        v = meta[key]
        if not _is_number(v) or not (0.0 <= v <= 1.0):
            raise SceneError(f"{path}: field '{key}' must be a number in [0, 1], got {v!r}")
    if meta["free_thresh"] >= meta["occupied_thresh"]:
        raise SceneError(f"{path}: field 'free_thresh' ({meta['free_thresh']}) must be smaller than "
                         f"'occupied_thresh' ({meta['occupied_thresh']})")
    mode = meta.get("mode", "trinary")
    if mode not in _MAP_MODES:
        raise SceneError(f"{path}: field 'mode' must be one of {', '.join(_MAP_MODES)}, got {mode!r}")


def _read_map_image(image_path: Path, yaml_path: Path) -> tuple[np.ndarray, Optional[np.ndarray]]:
    """Grey level ``(rows, cols)`` float64 (mean of the colour channels, ROS rule)
    and alpha (uint8, or None), image row 0 = top of the map."""
    from PIL import Image, UnidentifiedImageError

    if not image_path.is_file():
        raise SceneError(f"{yaml_path}: field 'image': image file {image_path} does not exist")
    try:
        with Image.open(image_path) as img:
            img.load()
            if img.mode == "P":
                img = img.convert("RGBA")
            elif img.mode not in ("L", "LA", "RGB", "RGBA"):
                img = img.convert("L")
            arr = np.asarray(img)
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise SceneError(f"{yaml_path}: field 'image': cannot read image {image_path} "
                         f"(corrupt or unsupported format): {exc}") from exc
    if arr.ndim == 2:
        return arr.astype(np.float64), None
    colour = arr[..., :3] if arr.shape[-1] >= 3 else arr[..., :1]
    alpha = arr[..., -1] if arr.shape[-1] in (2, 4) else None
    return colour.astype(np.float64).mean(axis=-1), alpha


def _classify_pixels(grey: np.ndarray, alpha: Optional[np.ndarray], negate: bool,
                     occupied_thresh: float, free_thresh: float, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """``(occupied, unknown)`` masks from grey levels by the ROS ``map_server`` rules.

    trinary: ``p = (255 - v) / 255`` (``v / 255`` if negate); occupied if
    ``p > occupied_thresh``, free if ``p < free_thresh``, else unknown (alpha ignored).
    scale: as trinary, but the in-between pixels get ROS's cost ``99 (p - free) /
    (occ - free)`` and count as occupied when it is >= 50; fully transparent pixels
    (alpha 0) in between are unknown.
    raw: the (negated) grey level is the ROS value itself: ``p = v / 100`` for
    ``v <= 100`` is thresholded as in trinary, ``v > 100`` (e.g. 255 = -1) is unknown.
    """
    value = 255.0 - grey if negate else grey
    if mode == "raw":
        p = value / 100.0
        occupied = (value <= 100) & (p > occupied_thresh)
        free = (value <= 100) & (p < free_thresh)
        return occupied, ~(occupied | free)
    p = (255.0 - value) / 255.0
    occupied = p > occupied_thresh
    free = p < free_thresh
    between = ~(occupied | free)
    if mode == "scale":
        transparent = (alpha == 0) if alpha is not None else np.zeros_like(between)
        cost = 99.0 * (p - free_thresh) / (occupied_thresh - free_thresh)
        occupied = occupied | (between & ~transparent & (cost >= 50.0))
        free = free | (between & ~transparent & (cost < 50.0))
        between = ~(occupied | free)
    return occupied, between


def load_ros_map(yaml_path: PathLike, unknown_is_occupied: bool = True) -> OccupancyMap:
    """Load a ROS ``map_server`` map (YAML metadata + PGM/PNG image).

    Required YAML fields: ``image`` (relative to the YAML's folder, or absolute),
    ``resolution``, ``origin: [x, y, yaw]`` (yaw must be 0), ``negate``,
    ``occupied_thresh``, ``free_thresh``; optional ``mode`` (``trinary`` default,
    ``scale``, ``raw``).  Pixels are classified by :func:`_classify_pixels`
    (colour images: the mean of the colour channels; note ROS1 also averages
    alpha in trinary mode, which is not replicated).  Image row 0 is the top of
    the map (largest y); ``origin`` is the pose of the lower-left pixel's corner.
    Unknown pixels count as occupied unless ``unknown_is_occupied`` is False.

    Raises :class:`SceneError` naming the file and the field for every problem.
    """
    path = Path(yaml_path)
    if not path.is_file():
        raise SceneError(f"map file {path} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: cannot read map YAML: {exc}") from exc
    meta = parse_map_yaml(text, str(path))
    _check_map_fields(meta, path)
    image_path = Path(str(meta["image"]))
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    grey, alpha = _read_map_image(image_path, path)
    occupied, unknown = _classify_pixels(
        grey, alpha, bool(meta["negate"]), float(meta["occupied_thresh"]),
        float(meta["free_thresh"]), str(meta.get("mode", "trinary")))
    occupied, unknown = np.flipud(occupied), np.flipud(unknown)  # row 0 = bottom
    if unknown_is_occupied:
        occupied = occupied | unknown
    origin = meta["origin"]
    return OccupancyMap(np.ascontiguousarray(occupied), float(meta["resolution"]),
                        (float(origin[0]), float(origin[1]), 0.0), np.ascontiguousarray(unknown))


def extrude_occupancy(occ_map: OccupancyMap, wall_height: float = DEFAULT_WALL_HEIGHT) -> o3d.geometry.TriangleMesh:
    """Extrude the occupied cells into walls ``0 <= z <= wall_height``.

    Only the faces between an occupied and a free cell are emitted (space outside
    the map counts as occupied, so free cells on the map border get a wall there),
    plus the top (z = ``wall_height``) and bottom (z = 0) faces of the occupied
    cells.  Coplanar neighbouring faces are merged into runs along rows/columns
    (fully vectorised) to keep big maps small.  Normals point from the occupied
    into the free side.  The floor is not part of the mesh.
    """
    height = check_number("wall_height", wall_height)
    res = occ_map.resolution
    ox, oy = occ_map.origin[0], occ_map.origin[1]
    solid = np.pad(occ_map.occupied, 1, constant_values=True)  # padded index = real index + 1
    quads = []
    # Faces on the planes x = ox + j * res between padded columns j and j + 1.
    for sign, mask in ((+1, solid[:, :-1] & ~solid[:, 1:]), (-1, ~solid[:, :-1] & solid[:, 1:])):
        j, r0, r1 = _runs(mask.T)
        quads.append(_vertical_quads(ox + j * res, oy + (r0 - 1) * res, oy + (r1 - 1) * res,
                                     0, height, sign))
    # Faces on the planes y = oy + r * res between padded rows r and r + 1.
    for sign, mask in ((+1, solid[:-1, :] & ~solid[1:, :]), (-1, ~solid[:-1, :] & solid[1:, :])):
        r, c0, c1 = _runs(mask)
        quads.append(_vertical_quads(oy + r * res, ox + (c0 - 1) * res, ox + (c1 - 1) * res,
                                     1, height, sign))
    iy, c0, c1 = _runs(occ_map.occupied)
    x0, x1, y0, y1 = ox + c0 * res, ox + c1 * res, oy + iy * res, oy + (iy + 1) * res
    quads.append(_horizontal_quads(x0, x1, y0, y1, height, +1))
    quads.append(_horizontal_quads(x0, x1, y0, y1, 0.0, -1))
    vertices, triangles = _quads_to_triangles(np.concatenate(quads, axis=0))
    mesh = o3d.geometry.TriangleMesh()
    mesh.vertices = o3d.utility.Vector3dVector(vertices)
    mesh.triangles = o3d.utility.Vector3iVector(triangles.astype(np.int32))
    return mesh


# --------------------------------------------------------------------------- generated maps


def _grid_cells(size_x: float, size_y: float, resolution: float) -> tuple[int, int]:
    """Number of cells ``(rows, cols)`` covering ``size_x x size_y`` metres."""
    cols, rows = int(round(size_x / resolution)), int(round(size_y / resolution))
    if cols < 4 or rows < 4:
        raise InputError(f"map of {size_x} x {size_y} m at resolution {resolution} m has too few cells")
    return rows, cols


def _place_circles(rng: np.random.Generator, num_circles: int, size: float, wall: float,
                   radius_range: tuple[float, float], clearance: float, wall_clearance: float,
                   start_clearance: float, batch: int = 256, max_empty_batches: int = 20,
                   max_restarts: int = 50) -> Optional[np.ndarray]:
    """Random sequential placement of circles ``(n, 3)`` = (cx, cy, r), or None.

    Each step draws a batch of candidate (radius, centre) pairs and keeps the
    first one that respects every clearance; after ``max_empty_batches`` batches
    without a valid candidate the layout is jammed and placement restarts.
    """
    centre = np.array([size / 2.0, size / 2.0])
    for _ in range(max_restarts):
        circles = np.empty((0, 3))
        empty = 0
        while circles.shape[0] < num_circles and empty < max_empty_batches:
            r = rng.uniform(radius_range[0], radius_range[1], size=batch)
            margin = wall + wall_clearance + r
            span = size - 2.0 * margin
            c = margin[:, None] + rng.random((batch, 2)) * np.maximum(span, 0.0)[:, None]
            ok = (span > 0) & (np.linalg.norm(c - centre, axis=1) >= r + start_clearance)
            gaps = np.linalg.norm(c[:, None, :] - circles[None, :, :2], axis=2) - circles[None, :, 2] - r[:, None]
            ok &= np.all(gaps >= clearance, axis=1)
            if not np.any(ok):
                empty += 1
                continue
            k = int(np.argmax(ok))
            circles = np.vstack([circles, [c[k, 0], c[k, 1], r[k]]])
        if circles.shape[0] == num_circles:
            return circles
    return None


def random_circles_map(size: float = 10.0, num_circles: int = 12,
                       radius_range: tuple[float, float] = (0.3, 0.8), seed: int = 0,
                       resolution: float = GENERATED_RESOLUTION, clearance: float = 1.2,
                       wall_clearance: float = 0.6, start_clearance: float = 0.6) -> OccupancyMap:
    """Sec. VI's first environment: a square room with random circular obstacles.

    The room is ``size x size`` m with a border wall two cells thick.  Circles
    (radius uniform in ``radius_range``) are placed at random with
    ``np.random.default_rng(seed)``, rejecting any whose gap to another circle is
    below ``clearance`` (1.2 m: a 0.3 m robot passes between any two with margin),
    whose gap to the inner wall face is below ``wall_clearance`` (0.6 m = the
    robot's diameter; 1.2 m there too makes 12 circles jam for many seeds), or
    that come within ``start_clearance`` of the room centre (a free start pose).
    Raises :class:`InputError` if ``num_circles`` circles do not fit.
    """
    size = check_number("size", size)
    resolution = check_number("resolution", resolution)
    seed = _check_seed(seed)
    clearance = check_number("clearance", clearance, strict=False)
    wall_clearance = check_number("wall_clearance", wall_clearance, strict=False)
    start_clearance = check_number("start_clearance", start_clearance, strict=False)
    if isinstance(num_circles, bool) or not isinstance(num_circles, (int, np.integer)) or num_circles < 0:
        raise InputError(f"num_circles must be a non-negative integer, got {num_circles!r}")
    if len(radius_range) != 2:
        raise InputError(f"radius_range must be (min, max), got {radius_range!r}")
    r_min, r_max = (check_number("radius_range", v) for v in radius_range)
    if r_min > r_max:
        raise InputError(f"radius_range must be (min, max) with min <= max, got {radius_range!r}")
    rows, cols = _grid_cells(size, size, resolution)
    circles = _place_circles(np.random.default_rng(seed), int(num_circles), size, 2 * resolution,
                             (r_min, r_max), clearance, wall_clearance, start_clearance)
    if circles is None:
        raise InputError(f"could not place {num_circles} circles of radius {radius_range} with "
                         f"clearance {clearance} m in a {size} m room; use fewer or smaller circles")
    xy = OccupancyMap(np.zeros((rows, cols), dtype=bool), resolution).cell_centers().reshape(-1, 1, 2)
    inside = np.any(np.sum((xy - circles[None, :, :2]) ** 2, axis=2) <= circles[None, :, 2] ** 2, axis=1)
    occupied = inside.reshape(rows, cols)
    occupied[:2, :] = occupied[-2:, :] = True
    occupied[:, :2] = occupied[:, -2:] = True
    return OccupancyMap(occupied, resolution)


#: Hallway layout (Sec. VI, second environment), metres, as (x0, x1, y0, y1) free boxes.
HALLWAY_SIZE = (14.0, 10.0)
_HALLWAY_CORRIDORS = (
    (0.6, 13.4, 0.6, 2.0),    # bottom corridor
    (0.6, 13.4, 8.0, 9.4),    # top corridor
    (0.6, 2.0, 0.6, 9.4),     # left corridor
    (12.0, 13.4, 0.6, 9.4),   # right corridor
    (0.6, 13.4, 4.3, 5.7),    # middle corridor: splits the ring into a bottom and a top loop
)


def hallway_map(seed: int = 0, resolution: float = GENERATED_RESOLUTION) -> OccupancyMap:
    """Sec. VI's second environment: narrow hallways (1.4 m) with a few dead ends.

    A 14 m x 10 m solid block with a corridor ring around the outside, a middle
    corridor that splits it into a bottom and a top loop, and four dead-end
    branches (up from the bottom corridor, down from the top corridor, right from
    the left corridor, and a short hallway left from the right corridor).  The
    seed shifts the dead ends by up to 0.5 m; walls between corridors stay solid
    (at least 0.45 m thick).
    """
    seed = _check_seed(seed)
    resolution = check_number("resolution", resolution)
    rows, cols = _grid_cells(*HALLWAY_SIZE, resolution)
    s = np.random.default_rng(seed).uniform(-0.5, 0.5, size=4)
    dead_ends = (
        (3.8 + s[0], 5.2 + s[0], 2.0, 3.5),      # up from the bottom corridor
        (8.8 + s[1], 10.2 + s[1], 6.5, 8.0),     # down from the top corridor
        (2.0, 3.8 + s[2], 6.15, 7.55),           # right from the left corridor
        (9.0 + s[3], 12.0, 2.45, 3.85),          # left from the right corridor
    )
    occupied = np.ones((rows, cols), dtype=bool)
    for x0, x1, y0, y1 in _HALLWAY_CORRIDORS + dead_ends:
        ix0, ix1 = int(round(x0 / resolution)), int(round(x1 / resolution))
        iy0, iy1 = int(round(y0 / resolution)), int(round(y1 / resolution))
        occupied[iy0:iy1, ix0:ix1] = False
    return OccupancyMap(occupied, resolution)


# --------------------------------------------------------------------------- meshes


def _box_mesh(lo, hi) -> o3d.geometry.TriangleMesh:
    """The closed axis-aligned box ``lo..hi`` as a triangle mesh."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    box = o3d.geometry.TriangleMesh.create_box(*(hi - lo))
    box.translate(lo)
    return box


def furnished_room(seed: int = 0, *, floor_z: float | None = None, ceiling: bool = False) -> o3d.geometry.TriangleMesh:
    """A generated furnished 3D room whose horizontal surfaces lie off the voxel-centre
    planes (for testing the map on geometry it was not tuned on).

    Two rooms of 7 x 5 m in all, 2.4 m walls, split by a partition with a narrow door
    (0.7 m); a table (top 0.03 m thick at ``floor_z + 0.545``: 0.735 m for the default
    floor), a bench, a thin pole (3 cm) and a thin wall shelf (2 cm board), placed by
    ``seed``.  The floor's top is at ``floor_z`` (default 0.19 m for seed 0, else drawn
    from 0.06-0.44 m); no ceiling unless ``ceiling``."""
    seed = _check_seed(seed)
    rng = np.random.default_rng(seed)
    if floor_z is None:
        floor_z = 0.19 if seed == 0 else round(float(rng.uniform(0.06, 0.44)), 3)
    z0 = float(floor_z)
    if not math.isfinite(z0):
        raise InputError(f"floor_z must be finite, got {floor_z!r}")
    top = z0 + 2.4
    door_y = float(rng.uniform(1.0, 3.3))
    tx, ty = float(rng.uniform(1.0, 2.2)), float(rng.uniform(0.8, 3.2))
    bx = float(rng.uniform(4.6, 5.8))
    pole = (float(rng.uniform(1.0, 3.2)), float(rng.uniform(0.6, 1.0)))
    parts = [
        _box_mesh((0, 0, z0 - 0.1), (7, 5, z0)),  # floor
        _box_mesh((0, -0.1, z0), (7, 0, top)), _box_mesh((0, 5, z0), (7, 5.1, top)),  # long walls
        _box_mesh((-0.1, 0, z0), (0, 5, top)), _box_mesh((7, 0, z0), (7.1, 5, top)),  # end walls
        _box_mesh((3.95, 0, z0), (4.05, door_y, top)),  # partition, with a 0.7 m door
        _box_mesh((3.95, door_y + 0.7, z0), (4.05, 5, top)),
        _box_mesh((tx, ty, z0 + 0.515), (tx + 1.4, ty + 0.8, z0 + 0.545)),  # table top
        _box_mesh((bx, 0.3, z0), (bx + 0.9, 0.7, z0 + 0.43)),  # bench
        _box_mesh((pole[0], pole[1], z0), (pole[0] + 0.03, pole[1] + 0.03, z0 + 1.8)),  # thin pole
        _box_mesh((5.0, 4.75, z0 + 1.085), (6.5, 5.0, z0 + 1.105)),  # thin shelf on the wall
    ]
    for lx in (tx + 0.05, tx + 1.3):  # table legs
        for ly in (ty + 0.05, ty + 0.7):
            parts.append(_box_mesh((lx, ly, z0), (lx + 0.05, ly + 0.05, z0 + 0.515)))
    if ceiling:
        parts.append(_box_mesh((0, 0, top), (7, 5, top + 0.1)))
    mesh = parts[0]
    for part in parts[1:]:
        mesh += part
    return mesh


def _validate_mesh(mesh: o3d.geometry.TriangleMesh, label: str) -> None:
    """Non-empty, finite vertices, at least one triangle, indices in range."""
    if not isinstance(mesh, o3d.geometry.TriangleMesh):
        raise SceneError(f"{label}: expected an open3d.geometry.TriangleMesh, got {type(mesh).__name__}")
    verts = np.asarray(mesh.vertices)
    tris = np.asarray(mesh.triangles)
    if verts.shape[0] == 0:
        raise SceneError(f"{label}: mesh is empty (no vertices; the file may be corrupt or unreadable)")
    if tris.shape[0] == 0:
        raise SceneError(f"{label}: mesh has no triangles ({verts.shape[0]} vertices)")
    if not np.all(np.isfinite(verts)):
        raise SceneError(f"{label}: mesh has NaN or infinite vertex coordinates")
    if tris.min() < 0 or tris.max() >= verts.shape[0]:
        raise SceneError(f"{label}: mesh has triangle indices outside 0..{verts.shape[0] - 1}")


def load_mesh(path: PathLike) -> o3d.geometry.TriangleMesh:
    """Read a triangle mesh (``.ply``, ``.obj``, ``.stl``, ``.off``, ``.glb``, ``.gltf``).

    Open3D usually only prints a warning for a corrupt file and returns an empty
    mesh; this raises :class:`SceneError` (naming the path) for a missing file, an
    unknown extension, an unreadable/empty mesh, no triangles or NaN/inf vertices.
    """
    path = Path(path)
    if not path.exists():
        raise SceneError(f"mesh file {path} does not exist")
    if not path.is_file():
        raise SceneError(f"mesh path {path} is not a file")
    if path.suffix.lower() not in MESH_EXTENSIONS:
        raise SceneError(f"mesh file {path}: unknown extension {path.suffix!r} "
                         f"(supported: {', '.join(MESH_EXTENSIONS)})")
    try:
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            mesh = o3d.io.read_triangle_mesh(str(path), enable_post_processing=False, print_progress=False)
    except (RuntimeError, ValueError, OSError) as exc:
        raise SceneError(f"mesh file {path}: cannot be read (corrupt?): {exc}") from exc
    _validate_mesh(mesh, f"mesh file {path}")
    return mesh


# --------------------------------------------------------------------------- the scene


class Scene:
    """The true environment: a triangle mesh with a ray caster (and, for 2D scenes,
    the occupancy map it was extruded from).

    Build with :meth:`load`, :meth:`from_mesh` or :meth:`from_occupancy`.

    Attributes:
        mesh: legacy ``open3d.geometry.TriangleMesh`` (world frame, metres, z up).
        raycasting_scene: ``open3d.t.geometry.RaycastingScene`` holding the mesh.
        bounds: ``(min_xyz, max_xyz)`` float64 ``(3,)`` arrays: the mesh's axis-aligned
            box (2D scenes: the mapped area, ``0 <= z <= wall_height``).
        name: a label (builtin name or file stem).
        occupancy: the :class:`OccupancyMap` of a 2D scene, else None.
        slice_height: height of the 2D robot's sensor plane (m), None for 3D scenes.
        wall_height: height of the extruded walls (m), None for 3D scenes.

    The ground-truth queries (:meth:`distance`, :meth:`occupied`,
    :meth:`sample_surface`) are for evaluation only: planners and mappers must
    only use :meth:`render_depth`.
    """

    def __init__(self, mesh: o3d.geometry.TriangleMesh, name: str, *,
                 occupancy: Optional[OccupancyMap] = None,
                 slice_height: Optional[float] = None,
                 wall_height: Optional[float] = None) -> None:
        _validate_mesh(mesh, f"scene {name!r}")
        self.mesh = mesh
        self.name = str(name)
        self.occupancy = occupancy
        self.slice_height = slice_height
        self.wall_height = wall_height
        verts = np.asarray(mesh.vertices)
        if occupancy is not None:
            lo_xy, hi_xy = occupancy.extent
            self.bounds = (np.array([lo_xy[0], lo_xy[1], 0.0]),
                           np.array([hi_xy[0], hi_xy[1], float(wall_height)]))
        else:
            self.bounds = (verts.min(axis=0).astype(np.float64), verts.max(axis=0).astype(np.float64))
        self.raycasting_scene = o3d.t.geometry.RaycastingScene()
        self.raycasting_scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(verts, dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(np.asarray(mesh.triangles), dtype=np.uint32)))

    def __repr__(self) -> str:
        kind = "2D" if self.is_2d else "3D"
        return (f"Scene({self.name!r}, {kind}, {len(self.mesh.triangles)} triangles, "
                f"bounds={self.bounds[0].round(2).tolist()}..{self.bounds[1].round(2).tolist()})")

    # ----------------------------------------------------------------- construction

    @classmethod
    def from_mesh(cls, mesh: o3d.geometry.TriangleMesh, name: str = "mesh") -> "Scene":
        """A 3D scene from a legacy Open3D triangle mesh (validated, not copied)."""
        return cls(mesh, name)

    @classmethod
    def from_occupancy(cls, occ_map: OccupancyMap, name: str = "map",
                       wall_height: float = DEFAULT_WALL_HEIGHT,
                       slice_height: Optional[float] = None) -> "Scene":
        """A 2D scene: ``occ_map`` extruded to ``wall_height`` (:func:`extrude_occupancy`).

        ``slice_height`` (default ``wall_height / 2``, i.e. 0.5 m) must lie strictly
        between 0 and ``wall_height``.
        """
        if not isinstance(occ_map, OccupancyMap):
            raise SceneError(f"scene {name!r}: expected an OccupancyMap, got {type(occ_map).__name__}")
        wall_height = check_number("wall_height", wall_height)
        slice_height = wall_height / 2.0 if slice_height is None else check_number("slice_height", slice_height)
        if slice_height >= wall_height:
            raise InputError(f"slice_height ({slice_height}) must be below wall_height ({wall_height})")
        if not np.any(occ_map.free):
            raise SceneError(f"scene {name!r}: the occupancy map has no free cells")
        mesh = extrude_occupancy(occ_map, wall_height)
        return cls(mesh, name, occupancy=occ_map, slice_height=slice_height, wall_height=wall_height)

    @classmethod
    def load(cls, source: PathLike, *, seed: int = 0, wall_height: float = DEFAULT_WALL_HEIGHT,
             slice_height: Optional[float] = None, unknown_is_occupied: bool = True) -> "Scene":
        """Load a builtin scene (:data:`BUILTIN_SCENES`), a mesh file or a ROS map ``.yaml``.

        ``seed`` selects the generated ``circles``/``hallway`` layout; ``wall_height``,
        ``slice_height`` and ``unknown_is_occupied`` apply to 2D maps.
        """
        if isinstance(source, str) and source in BUILTIN_SCENES:
            return cls._load_builtin(source, seed=seed, wall_height=wall_height,
                                     slice_height=slice_height, unknown_is_occupied=unknown_is_occupied)
        path = Path(source)
        suffix = path.suffix.lower()
        if suffix not in MESH_EXTENSIONS + MAP_EXTENSIONS:
            if path.exists():
                raise SceneError(f"scene file {path}: unknown extension {path.suffix!r} (supported: "
                                 f"{', '.join(MESH_EXTENSIONS + MAP_EXTENSIONS)})")
            if not suffix and len(path.parts) == 1:
                raise SceneError(f"unknown scene {str(source)!r}: not a file and not a builtin scene "
                                 f"(builtin scenes: {', '.join(BUILTIN_SCENES)})")
            raise SceneError(f"scene file {path} does not exist")
        if not path.exists():
            raise SceneError(f"scene file {path} does not exist")
        if suffix in MAP_EXTENSIONS:
            occ = load_ros_map(path, unknown_is_occupied=unknown_is_occupied)
            return cls.from_occupancy(occ, path.stem, wall_height, slice_height)
        return cls.from_mesh(load_mesh(path), path.stem)

    @classmethod
    def _load_builtin(cls, name: str, *, seed: int, wall_height: float,
                      slice_height: Optional[float], unknown_is_occupied: bool) -> "Scene":
        if name == "circles":
            return cls.from_occupancy(random_circles_map(seed=seed), name, wall_height, slice_height)
        if name == "hallway":
            return cls.from_occupancy(hallway_map(seed=seed), name, wall_height, slice_height)
        if name == "furnished":
            return cls.from_mesh(furnished_room(seed=seed), name)
        path = SCENES_DIR / _BUILTIN_FILES[name]
        if not path.is_file():
            raise SceneError(f"builtin scene {name!r}: data file {path} is missing")
        if path.suffix in MAP_EXTENSIONS:
            occ = load_ros_map(path, unknown_is_occupied=unknown_is_occupied)
            return cls.from_occupancy(occ, name, wall_height, slice_height)
        return cls.from_mesh(load_mesh(path), name)

    @property
    def is_2d(self) -> bool:
        """True for scenes extruded from an occupancy map (the 2D robot of Sec. VI)."""
        return self.occupancy is not None

    # ----------------------------------------------------------------- sensing

    def render_depth_batch(self, sensor: Sensor, poses: np.ndarray,
                           rng: Optional[np.random.Generator] = None, *, rep117: bool = False) -> np.ndarray:
        """Depth readings ``(P, *sensor.shape)`` float32 from ``P`` world-from-sensor poses.

        Ray ``j`` of pose ``T = [[R, p], [0, 1]]`` starts at ``p`` with direction
        ``R rho_j`` (``e3^T rho_j = 1``), so the hit parameter is the z-depth
        ``e3^T R^T (x_j - p)`` of eq. (5).  All rays go to one ``cast_rays`` call.
        NaN marks a miss or a true z-depth outside ``[min_range, max_range]``.  With
        a numpy ``Generator`` ``rng``, valid readings get Gaussian noise of standard
        deviation ``sensor_noise(z)`` (eq. 4-5, 23), clipped at 0; ``rng=None`` is
        noise-free.  The range limits apply to the true (noise-free) depth.

        With ``rep117=True`` out-of-range readings follow ROS REP 117 instead of
        NaN: ``+inf`` where nothing lies within ``max_range`` (a miss, or a hit
        beyond it) and ``-inf`` where the surface is closer than ``min_range``.
        A map can then clear the free space along ``+inf`` rays.
        """
        T = check_pose_batch(poses, "poses")
        if T.ndim != 3:
            raise InputError(f"poses must have shape (P, 4, 4), got {T.shape}")
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise InputError(f"rng must be a numpy.random.Generator or None, got {type(rng).__name__}")
        shape = tuple(sensor.shape)
        dirs = sensor.ray_directions().reshape(-1, 3).astype(np.float64)
        n_pose, n_ray = T.shape[0], dirs.shape[0]
        if n_pose == 0:
            return np.empty((0, *shape), dtype=np.float32)
        rays = np.empty((n_pose, n_ray, 6), dtype=np.float32)
        rays[..., :3] = T[:, None, :3, 3]
        rays[..., 3:] = dirs[None] @ np.swapaxes(T[:, :3, :3], 1, 2)  # R rho_j for every pose
        hits = self.raycasting_scene.cast_rays(o3d.core.Tensor.from_numpy(rays.reshape(-1, 6)))
        depth = hits["t_hit"].numpy().astype(np.float32, copy=True)
        valid = np.isfinite(depth) & (depth >= sensor.min_range) & (depth <= sensor.max_range)
        if rep117:
            too_close = depth < sensor.min_range
            depth[~valid] = np.inf
            depth[too_close] = -np.inf
        else:
            depth[~valid] = np.nan
        if rng is not None:
            z = depth[valid].astype(np.float64)
            noisy = z + rng.normal(0.0, 1.0, size=z.shape) * sensor_noise(z, sensor.noise_coeff, sensor.noise_model)
            depth[valid] = np.maximum(noisy, 0.0)
        return depth.reshape(n_pose, *shape)

    def render_depth(self, sensor: Sensor, T_world_sensor: np.ndarray,
                     rng: Optional[np.random.Generator] = None, *, rep117: bool = False) -> np.ndarray:
        """Depth reading of ``sensor.shape`` (float32 z-depth, NaN = no return) from one
        world-from-sensor pose; see :meth:`render_depth_batch` (also for ``rep117``)."""
        T = check_pose(T_world_sensor, "T_world_sensor")
        return self.render_depth_batch(sensor, T[None], rng, rep117=rep117)[0]

    # ----------------------------------------------------------------- ground truth (evaluation only)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Unsigned distance ``(N,)`` float64 from world points ``(N, 3)`` to the surface.

        Ground truth for evaluation only.
        """
        pts = _as_points(points, "points", (3,))
        if pts.shape[0] == 0:
            return np.empty(0)
        query = o3d.core.Tensor(pts.astype(np.float32))
        return self.raycasting_scene.compute_distance(query).numpy().astype(np.float64)

    def occupied(self, points: np.ndarray, tol: float = 0.05) -> np.ndarray:
        """bool ``(N,)`` ground-truth occupancy (evaluation only).

        2D scenes: the occupancy-map lookup of the points' ``(x, y)`` (``(N, 2)`` or
        ``(N, 3)``, z ignored; outside the map counts as occupied; ``tol`` unused).
        3D scenes: the meshes are not watertight, so "occupied" means within ``tol``
        metres of the surface (unsigned distance).
        """
        if self.occupancy is not None:
            return self.occupancy.is_occupied(_as_points(points, "points", (2, 3)))
        tol = check_number("tol", tol, strict=False)
        return self.distance(points) <= tol

    def sample_surface(self, n: int, seed: int = 0) -> np.ndarray:
        """``(n, 3)`` float64 points uniformly distributed over the surface area
        (barycentric sampling with ``np.random.default_rng(seed)``).  Evaluation only.

        For 2D scenes only the walls' vertical faces are sampled and the points are
        put at ``z = slice_height``: uniform samples of the 2D wall boundary.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise InputError(f"n must be a non-negative integer, got {n!r}")
        seed = _check_seed(seed)
        verts = np.asarray(self.mesh.vertices)
        tri = verts[np.asarray(self.mesh.triangles)]  # (T, 3, 3)
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(cross, axis=1)
        if self.is_2d:
            area = np.where(np.abs(cross[:, 2]) <= 1e-9 * 2.0 * area, area, 0.0)  # vertical faces
        if area.sum() <= 0:
            raise SceneError(f"scene {self.name!r}: the surface has zero area")
        rng = np.random.default_rng(seed)
        idx = rng.choice(area.shape[0], size=int(n), p=area / area.sum())
        r1, r2 = rng.random(int(n)), rng.random(int(n))
        s = np.sqrt(r1)
        w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
        pts = np.einsum("nk,nkd->nd", w, tri[idx])
        if self.is_2d:
            pts[:, 2] = self.slice_height
        return pts

    def free_start(self, clearance: float, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """A free start pose (world-from-body 4x4, body x forward, z up, yaw 0).

        The position has at least ``clearance`` metres to the surface and lies
        near the centre of the largest connected region with that clearance (inside
        ``bounds`` (lo, hi) when given):
        the grid point of that region closest to its centroid.  2D scenes use the
        occupancy map (exact distance transform, conservative by half a cell
        diagonal) and put the pose at ``z = slice_height``.  3D scenes search a
        horizontal grid at ``z = min z + 1 m`` (mid-height if the scene is lower
        than 2 m) for points with unsigned distance >= ``clearance`` that are
        enclosed (8 horizontal rays all hit within 20 m).  Raises
        :class:`SceneError` if there is no such pose.
        """
        clearance = check_number("clearance", clearance, strict=False)
        if self.occupancy is not None:
            ok, xy = self._clear_cells_2d(clearance)
            z = float(self.slice_height)
        else:
            ok, xy, z = self._clear_cells_3d(clearance, bounds=bounds)
        if bounds is not None:
            lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
            ok &= np.all((xy >= lo[:2]) & (xy <= hi[:2]), axis=-1)
        labels, count = ndimage.label(ok)
        if count == 0:
            raise SceneError(f"scene {self.name!r}: no free pose with clearance {clearance} m")
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        cells = np.argwhere(labels == int(np.argmax(sizes)))
        best = cells[np.argmin(np.sum((cells - cells.mean(axis=0)) ** 2, axis=1))]
        T = np.eye(4)
        T[:2, 3] = xy[best[0], best[1]]
        T[2, 3] = z
        return T

    def _clear_cells_2d(self, clearance: float) -> tuple[np.ndarray, np.ndarray]:
        """Cells whose centre is at least ``clearance`` from every occupied cell
        (and the outside of the map), and the cell centres."""
        occ = self.occupancy
        free = np.pad(occ.free, 1, constant_values=False)
        dist = ndimage.distance_transform_edt(free)[1:-1, 1:-1] * occ.resolution
        ok = occ.free & (dist - occ.resolution / math.sqrt(2.0) >= clearance)
        return ok, occ.cell_centers()

    def _clear_cells_3d(self, clearance: float, max_points: int = 200_000, num_dirs: int = 8,
                        enclosure_range: float = 20.0, bounds=None) -> tuple[np.ndarray, np.ndarray, float]:
        """Grid points at a fixed height that are clear and enclosed, with their xy."""
        lo, hi = self.bounds if bounds is None else (np.asarray(b, dtype=np.float64) for b in bounds)
        z = lo[2] + 1.0 if hi[2] - lo[2] >= 2.0 else 0.5 * (lo[2] + hi[2])
        area = max((hi[0] - lo[0]) * (hi[1] - lo[1]), 1e-6)
        step = max(0.1, math.sqrt(area / max_points))
        xs = np.arange(lo[0] + step / 2, hi[0], step)
        ys = np.arange(lo[1] + step / 2, hi[1], step)
        if xs.size == 0 or ys.size == 0:
            raise SceneError(f"scene {self.name!r}: bounding box too small to search for a start pose")
        xy = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1)  # (ny, nx, 2)
        pts = np.concatenate([xy.reshape(-1, 2), np.full((xy.shape[0] * xy.shape[1], 1), z)], axis=1)
        ok = self.distance(pts) >= clearance
        cand = pts[ok]
        angles = np.arange(num_dirs) * (2.0 * math.pi / num_dirs)
        dirs = np.stack([np.cos(angles), np.sin(angles), np.zeros(num_dirs)], axis=1)
        rays = np.empty((cand.shape[0], num_dirs, 6), dtype=np.float32)
        rays[..., :3] = cand[:, None, :]
        rays[..., 3:] = dirs[None]
        if cand.shape[0]:
            t = self.raycasting_scene.cast_rays(o3d.core.Tensor.from_numpy(rays.reshape(-1, 6)))["t_hit"]
            enclosed = np.all(t.numpy().reshape(-1, num_dirs) <= enclosure_range, axis=1)
            ok[np.flatnonzero(ok)[~enclosed]] = False
        return ok.reshape(xy.shape[:2]), xy, float(z)
