"""A user's own posed depth sequence: reading the common layouts, and ``volexplore map DIR``.

Two layouts are read (the folder's contents tell them apart):

* **Open3D's reconstruction system**: ``DIR/depth/*.png`` (16-bit, millimetres by default)
  and one ``DIR/*.log`` trajectory of world-from-camera 4x4 matrices (a line
  ``id id frame`` then four rows per pose); frame ``i`` in sorted file-name order takes
  pose ``i``.
* **TUM RGB-D**: ``DIR/depth.txt`` (``timestamp depth/FILE.png`` per line) or
  ``DIR/associations.txt`` (``timestamp rgb/FILE timestamp depth/FILE``), and
  ``DIR/groundtruth.txt`` (``timestamp tx ty tz qx qy qz qw``, world from camera); depth
  factor 5000 per metre; each frame takes the ground-truth pose nearest in time (within
  :data:`TUM_MAX_DT` seconds, else it is skipped and counted).

Every problem with a sequence is an :class:`~volexplore.errors.InputError` of one line that
names the file.  The pixel and pose conventions are Open3D's
(:mod:`volexplore.open3d_interface`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d

from .errors import InputError
from .open3d_interface import check_intrinsic, rigid_inverse
from .se3 import check_pose

o3c = o3d.core

#: Largest time difference (s) between a TUM depth frame and its ground-truth pose
#: (the ``max_difference`` of TUM's ``associate.py``).
TUM_MAX_DT = 0.02
#: Depth units per metre of the layouts.
DEPTH_SCALE = {"open3d": 1000.0, "tum": 5000.0}


@dataclass
class Frame:
    path: Path
    T_world_camera: np.ndarray  # 4x4 world from camera (OpenCV camera frame)
    timestamp: float | None = None


@dataclass
class Sequence:
    root: Path
    layout: str  # "open3d" or "tum"
    frames: list[Frame]
    notes: list[str] = field(default_factory=list)  # things the reader did that the user should know

    @property
    def depth_scale(self) -> float:
        return DEPTH_SCALE[self.layout]


# --------------------------------------------------------------------------- reading


def _rel(path: Path, root: Path) -> str:
    try:
        return str(path.relative_to(root.parent))
    except ValueError:
        return str(path)


def _data_lines(path: Path) -> list[tuple[int, list[str]]]:
    """``(line number, fields)`` of the non-empty lines of a text file that are not ``#`` comments."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    rows = [(n, line.split()) for n, line in enumerate(text.splitlines(), 1)]
    return [(n, fields) for n, fields in rows if fields and not fields[0].startswith("#")]


def read_log(path: Path) -> list[np.ndarray]:
    """World-from-camera poses of an Open3D / Redwood ``.log`` trajectory, checked rigid."""
    lines = _data_lines(path)
    if len(lines) % 5:
        raise InputError(f"{path}: {len(lines)} non-empty lines, not a multiple of 5 (a 'id id frame' line "
                         "and four matrix rows per pose)")
    poses = []
    for p in range(len(lines) // 5):
        line = lines[5 * p][0]  # the pose's 'id id frame' line
        rows = lines[5 * p + 1: 5 * p + 5]
        try:
            M = np.array([[float(x) for x in row] for _, row in rows])
        except ValueError:
            raise InputError(f"{path} line {line}: pose {p} has a non-numeric entry") from None
        if M.shape != (4, 4):
            raise InputError(f"{path} line {line}: pose {p} is not four rows of four numbers")
        try:
            poses.append(check_pose(M, f"pose {p}"))
        except InputError as exc:
            raise InputError(f"{path} line {line}: {exc}") from None
    return poses


def read_tum_list(path: Path) -> list[tuple[float, str]]:
    """``(timestamp, depth file)`` of a TUM ``depth.txt`` or ``associations.txt``."""
    out = []
    for n, fields in _data_lines(path):
        if len(fields) == 2:
            pair = fields
        elif len(fields) == 4:
            depth = [i for i in (1, 3) if "depth" in Path(fields[i]).parts[0]]
            if len(depth) != 1:
                raise InputError(f"{path} line {n}: cannot tell which file is the depth image (one of the paths "
                                 "must start with depth/)")
            pair = fields[depth[0] - 1: depth[0] + 1]
        else:
            raise InputError(f"{path} line {n}: expected 'timestamp file' or 'timestamp rgb timestamp depth', "
                             f"got {len(fields)} fields")
        try:
            t = float(pair[0])
        except ValueError:
            raise InputError(f"{path} line {n}: bad timestamp {pair[0]!r}") from None
        if not math.isfinite(t):
            raise InputError(f"{path} line {n}: non-finite timestamp {pair[0]!r}")
        out.append((t, pair[1]))
    return out


def read_tum_groundtruth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(timestamps (N,), world-from-camera poses (N, 4, 4))`` of a TUM ``groundtruth.txt``."""
    from scipy.spatial.transform import Rotation

    stamps, poses = [], []
    for n, fields in _data_lines(path):
        try:
            vals = np.array([float(x) for x in fields])
        except ValueError:
            raise InputError(f"{path} line {n}: non-numeric field") from None
        if len(vals) != 8:
            raise InputError(f"{path} line {n}: expected 'timestamp tx ty tz qx qy qz qw', got {len(vals)} fields")
        if not np.isfinite(vals).all():
            raise InputError(f"{path} line {n}: non-finite pose")
        q = vals[4:]
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-3:
            raise InputError(f"{path} line {n}: the rotation is not a unit quaternion (norm {norm:.6g}): "
                             "not a rigid pose")
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
        T[:3, 3] = vals[1:4]
        stamps.append(vals[0])
        poses.append(T)
    if not stamps:
        raise InputError(f"{path}: no poses")
    return np.array(stamps), np.array(poses)


def read_sequence(root: str | Path) -> Sequence:
    """The frames of the sequence in ``root`` (see the module docstring for the layouts)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: not a folder")
    tum_list = next((root / n for n in ("associations.txt", "depth.txt") if (root / n).is_file()), None)
    if tum_list is not None:
        return _read_tum(root, tum_list)
    return _read_open3d(root)


def _read_open3d(root: Path) -> Sequence:
    depth_dir = root / "depth"
    pngs = sorted(depth_dir.glob("*.png")) if depth_dir.is_dir() else []
    if not pngs:
        raise InputError(f"{root}: no sequence found: neither depth/*.png with a .log trajectory (Open3D) "
                         "nor depth.txt / associations.txt with groundtruth.txt (TUM RGB-D)")
    logs = sorted(root.glob("*.log"))
    if not logs:
        raise InputError(f"{root}: depth/*.png but no .log trajectory in the folder")
    if len(logs) > 1:
        raise InputError(f"{root}: several .log trajectories ({', '.join(p.name for p in logs)}); keep one")
    poses = read_log(logs[0])
    if len(poses) < len(pngs):
        raise InputError(f"{logs[0]}: {len(poses)} poses for {len(pngs)} depth frames in {depth_dir}")
    notes = []
    if len(poses) > len(pngs):
        notes.append(f"{logs[0].name} has {len(poses)} poses for {len(pngs)} frames: the last "
                     f"{len(poses) - len(pngs)} are unused")
    return Sequence(root, "open3d", [Frame(p, T) for p, T in zip(pngs, poses)], notes)


def _read_tum(root: Path, list_path: Path) -> Sequence:
    gt_path = root / "groundtruth.txt"
    if not gt_path.is_file():
        raise InputError(f"{root}: {list_path.name} but no groundtruth.txt")
    entries = read_tum_list(list_path)
    if not entries:
        raise InputError(f"{list_path}: no depth frames")
    stamps, poses = read_tum_groundtruth(gt_path)
    order = np.argsort(stamps, kind="stable")
    stamps, poses = stamps[order], poses[order]
    frames, skipped = [], 0
    for t, name in entries:
        i = int(np.searchsorted(stamps, t))
        cand = [j for j in (i - 1, i) if 0 <= j < len(stamps)]
        j = min(cand, key=lambda j: abs(stamps[j] - t))
        if abs(stamps[j] - t) > TUM_MAX_DT:
            skipped += 1
            continue
        frames.append(Frame(root / name, poses[j], t))
    if not frames:
        raise InputError(f"{gt_path}: no pose within {TUM_MAX_DT} s of any frame of {list_path.name}")
    notes = [f"{skipped} frames of {list_path.name} have no ground-truth pose within {TUM_MAX_DT} s: skipped"] \
        if skipped else []
    return Sequence(root, "tum", frames, notes)


def read_depth_png(path: Path) -> np.ndarray:
    """A 16-bit single-channel depth PNG as an (H, W) uint16 array."""
    if not path.is_file():
        raise InputError(f"{path}: depth frame missing")
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        image = o3d.t.io.read_image(str(path))
    if image.is_empty():
        raise InputError(f"{path}: not a readable image")
    a = image.as_tensor().numpy()
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != 2 or a.dtype != np.uint16:
        channels = 1 if a.ndim == 2 else a.shape[2]
        raise InputError(f"{path}: depth images must be 16-bit single-channel, got {a.dtype} with {channels} "
                         "channels")
    return a


def read_intrinsic(path: Path) -> tuple[np.ndarray, int, int]:
    """``(K, width, height)`` of Open3D's ``PinholeCameraIntrinsic`` JSON."""
    if not Path(path).is_file():
        raise InputError(f"{path}: intrinsic file missing")
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        intr = o3d.io.read_pinhole_camera_intrinsic(str(path))
    if intr.width <= 0 or intr.height <= 0:
        raise InputError(f"{path}: not an Open3D PinholeCameraIntrinsic JSON file (width, height, intrinsic_matrix)")
    try:
        K = check_intrinsic(np.asarray(intr.intrinsic_matrix), "intrinsic_matrix")
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    return K, int(intr.width), int(intr.height)


# --------------------------------------------------------------------------- the command


def _check_frame(path: Path, depth: np.ndarray, size: tuple[int, int] | None, K: np.ndarray, source: str) -> None:
    h, w = depth.shape
    if size is not None and (w, h) != size:
        raise InputError(f"{path}: {w}x{h} depth image, but {source} are for {size[0]}x{size[1]}")
    if not (0.0 <= K[0, 2] <= w and 0.0 <= K[1, 2] <= h):
        raise InputError(f"{path}: {w}x{h} depth image, but the principal point ({K[0, 2]}, {K[1, 2]}) of "
                         f"{source} lies outside it: wrong intrinsics for these images")


def map_sequence(root: Path, *, K: np.ndarray, size: tuple[int, int] | None, intrinsic_source: str,
                 tsdf, depth_scale: float | None, depth_max: float, every: int = 1, recorder=None,
                 progress: bool = True, mesh_every: int | None = None) -> dict:
    """Fuse every ``every``-th frame of the sequence in ``root`` into ``tsdf`` through its
    Open3D-form :meth:`~volexplore.tsdf.GaussianTSDF.integrate`; returns a summary dict."""
    from tqdm import tqdm

    seq = read_sequence(root)
    scale = seq.depth_scale if depth_scale is None else depth_scale
    frames = seq.frames[::every]
    mesh_every = mesh_every or max(1, round(len(frames) / 4))  # the mesh is logged 4 times (0.1-2 MB each)
    t0 = time.perf_counter()
    integrate_s = 0.0
    positions = []
    for n, frame in enumerate(tqdm(frames, desc="fusing", unit="frame", disable=not progress, leave=False)):
        depth = read_depth_png(frame.path)
        _check_frame(frame.path, depth, size, K, intrinsic_source)
        if size is None:  # intrinsics without an image size: every frame has the first one's
            size = (depth.shape[1], depth.shape[0])
            intrinsic_source = f"{intrinsic_source} and the first frame {_rel(frame.path, root)}"
        t = time.perf_counter()
        # integrate() in Open3D's form takes the camera-from-world extrinsic.
        tsdf.integrate(depth, K, rigid_inverse(frame.T_world_camera), scale, depth_max)
        integrate_s += time.perf_counter() - t
        positions.append(frame.T_world_camera[:3, 3])
        if recorder is not None:
            _record_frame(recorder, seq, frames, n, frame, depth, scale, K, depth_max, np.array(positions),
                          tsdf, final=(n + 1) % mesh_every == 0 or n + 1 == len(frames))
    wall = time.perf_counter() - t0
    mesh = tsdf.extract_variance_mesh()
    variance = mesh.vertex["variance"].numpy().reshape(-1) if len(mesh.vertex.positions) else np.zeros(0)
    std_mm = np.sqrt(variance[np.isfinite(variance)]) * 1000.0
    stats = tsdf.statistics()
    return {
        "sequence": str(root), "layout": seq.layout, "frames": len(seq.frames), "fused": len(frames),
        "every": every, "notes": seq.notes, "intrinsic": K.tolist(), "intrinsic_source": intrinsic_source,
        "depth_scale": scale, "depth_min_m": tsdf.depth_min, "depth_max_m": depth_max,
        "voxel_size_m": tsdf.voxel_size, "trunc_pos_m": tsdf.trunc_pos, "trunc_neg_m": tsdf.trunc_neg,
        "noise_coeff": tsdf.noise_coeff, "noise_model": tsdf.noise_model, "tsdf_cells": stats.tsdf_cells, "seen_cells": stats.seen_cells,
        "entropy": stats.entropy, "blocks": tsdf.num_blocks, "memory_bytes": tsdf.memory_bytes,
        "mesh_vertices": int(len(mesh.vertex.positions)), "mesh_triangles": int(len(mesh.triangle.indices))
        if "indices" in mesh.triangle else 0,
        "vertex_std_mm_percentiles_5_50_95": [float(x) for x in np.percentile(std_mm, [5, 50, 95])]
        if len(std_mm) else [],
        "wall_time_s": wall, "integrate_ms_per_frame": 1000.0 * integrate_s / max(1, len(frames)),
        "_mesh": mesh,
    }


def _record_frame(recorder, seq, frames, n, frame, depth, scale, K, depth_max, positions, tsdf, final) -> None:
    """One fused frame in the recording: the pose, the depth image and, every few frames, the mesh."""
    from .tsdf import VoxelState

    t0 = frames[0].timestamp
    sim_time = (frame.timestamp - t0) if frame.timestamp is not None and t0 is not None else n / 30.0
    recorder.log_step(n, max(0.0, sim_time), T_world_sensor=frame.T_world_camera, trajectory=positions)
    recorder.log_depth(depth.astype(np.float32) / np.float32(scale), K, depth_max)  # K: Open3D's = Rerun's pixels
    if final:
        mesh = tsdf.extract_mesh()
        centres, _, variance, _ = tsdf.voxels(VoxelState.TSDF)
        recorder.log_map_3d(np.asarray(mesh.vertices), np.asarray(mesh.triangles), centres, variance)
