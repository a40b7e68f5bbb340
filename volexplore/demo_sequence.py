"""A small posed depth sequence rendered from a generated room, written in the layouts that
:mod:`volexplore.sequence` reads (for the tests, ``tools/make_sequence.py`` and the README).

The room: 4 x 3 m, 2.4 m walls, a floor, a box and a sphere.  The camera turns on a circle
around the room's centre; depth is the Kinect model of eq. (23) (or noise-free), quantised
to the layout's depth units and written as 16-bit PNGs.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import open3d as o3d

from .errors import InputError
from .mapping import look_pose
from .open3d_interface import open3d_intrinsic
from .scene import Scene
from .sensors import PinholeCamera
from .sequence import DEPTH_SCALE

o3c = o3d.core


def demo_room() -> o3d.geometry.TriangleMesh:
    """The room's mesh (floor top at z = 0, no ceiling)."""
    def box(lo, hi):
        b = o3d.geometry.TriangleMesh.create_box(*(np.subtract(hi, lo)))
        return b.translate(lo)

    parts = [box((0, 0, -0.1), (4, 3, 0)), box((0, -0.1, 0), (4, 0, 2.4)), box((0, 3, 0), (4, 3.1, 2.4)),
             box((-0.1, 0, 0), (0, 3, 2.4)), box((4, 0, 0), (4.1, 3, 2.4)), box((0.5, 0.4, 0), (1.3, 1.0, 0.7))]
    sphere = o3d.geometry.TriangleMesh.create_sphere(0.35, resolution=30).translate((3.0, 2.0, 0.35))
    mesh = parts[0]
    for p in parts[1:] + [sphere]:
        mesh += p
    return mesh


def demo_camera(width: int = 160, height: int = 120) -> PinholeCamera:
    """A 160 x 120 camera with a 63-degree horizontal field of view (volexplore's pixel convention)."""
    return PinholeCamera.from_fov(width, height, 63.0, min_range=0.2, max_range=6.0)


def demo_poses(num_frames: int) -> np.ndarray:
    """World-from-camera poses: half a turn on a 0.6 m circle about the room's centre, 1.3 m up,
    looking outwards and 30 degrees down."""
    poses = []
    for i in range(num_frames):
        a = -0.3 + math.pi * 1.6 * i / max(1, num_frames - 1)
        poses.append(look_pose(2.0 + 0.6 * math.cos(a), 1.5 + 0.6 * math.sin(a), 1.3, a, math.radians(30.0)))
    return np.stack(poses)


def write_demo_sequence(root: str | Path, layout: str = "open3d", *, num_frames: int = 12, width: int = 160,
                        height: int = 120, noise: bool = True, seed: int = 0) -> dict:
    """Render ``num_frames`` depth frames of :func:`demo_room` and write them to ``root`` in
    ``layout`` ("open3d": depth/NNNNNN.png, trajectory.log, camera.json; "tum": depth/T.png,
    depth.txt, groundtruth.txt, camera.json).  Returns ``{"scene", "camera", "poses",
    "intrinsic", "intrinsic_path", "depth"}`` (``depth``: the float32 metres rendered)."""
    if layout not in DEPTH_SCALE:
        raise InputError(f"layout must be 'open3d' or 'tum', got {layout!r}")
    root = Path(root)
    (root / "depth").mkdir(parents=True, exist_ok=True)
    scene = Scene.from_mesh(demo_room(), "demo-room")
    camera = demo_camera(width, height)
    poses = demo_poses(num_frames)
    depth = scene.render_depth_batch(camera, poses, np.random.default_rng(seed) if noise else None)
    scale = DEPTH_SCALE[layout]
    units = np.round(np.nan_to_num(depth, nan=0.0) * scale)
    if units.max() > 65535:
        raise InputError("the depth does not fit 16 bits at this depth scale")
    K = open3d_intrinsic(camera)  # Open3D's convention: pixel centres at u + 0.5
    intrinsic_path = root / "camera.json"
    o3d.io.write_pinhole_camera_intrinsic(
        str(intrinsic_path), o3d.camera.PinholeCameraIntrinsic(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    stamps = 1000.0 + np.arange(num_frames) / 30.0
    names = [f"depth/{i:06d}.png" if layout == "open3d" else f"depth/{t:.6f}.png" for i, t in enumerate(stamps)]
    for name, image in zip(names, units.astype(np.uint16)):
        if not o3d.t.io.write_image(str(root / name), o3d.t.geometry.Image(o3c.Tensor(image))):
            raise InputError(f"cannot write {root / name}")
    if layout == "open3d":
        write_log(root / "trajectory.log", poses)
    else:
        write_tum(root, stamps, names, poses)
    return {"scene": scene, "camera": camera, "poses": poses, "intrinsic": K, "intrinsic_path": intrinsic_path,
            "depth": depth}


def write_log(path: Path, poses: np.ndarray) -> None:
    """An Open3D / Redwood ``.log`` trajectory of world-from-camera poses."""
    lines = []
    for i, T in enumerate(poses):
        lines.append(f"{i} {i} {i + 1}")
        lines += [" ".join(f"{x:.17g}" for x in row) for row in T]
    Path(path).write_text("\n".join(lines) + "\n")


def write_tum(root: Path, stamps: np.ndarray, names: list[str], poses: np.ndarray) -> None:
    """TUM RGB-D ``depth.txt`` and ``groundtruth.txt`` (poses stamped 4 ms after their frames,
    and a stray pose between each pair, as a motion-capture system at another rate would give)."""
    from scipy.spatial.transform import Rotation

    (root / "depth.txt").write_text("# depth maps\n# timestamp filename\n"
                                    + "".join(f"{t:.6f} {n}\n" for t, n in zip(stamps, names)))
    rows = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    for t, T in zip(stamps, poses):
        q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x, y, z, w: TUM's order
        rows.append(" ".join(f"{x:.15f}" for x in (t + 0.004, *T[:3, 3], *q)))
        rows.append(" ".join(f"{x:.9f}" for x in (t + 0.017, 99.0, 99.0, 99.0, 0.0, 0.0, 0.0, 1.0)))
    (root / "groundtruth.txt").write_text("\n".join(rows) + "\n")
