"""Open3D's conventions for the Gaussian TSDF: intrinsics, extrinsics, depth images.

``VoxelBlockGrid.integrate(block_coords, depth, intrinsic, extrinsic, depth_scale, depth_max)``
takes a depth image (uint16 in units of ``1 / depth_scale`` metres, or float32), a 3x3
intrinsic matrix and a 4x4 *camera-from-world* extrinsic.  volexplore's own
:class:`~volexplore.sensors.PinholeCamera` takes world-from-sensor poses and puts
pixel centres at integer coordinates.  This module converts between the two exactly:

=========================  ================================  =====================================
quantity                   Open3D (``integrate(depth, K, E)``)  volexplore (``integrate(depth, cam, T)``)
=========================  ================================  =====================================
pose                       ``E``: camera from world            ``T = E^-1``: world from camera
camera frame               x right, y down, z forward          the same (OpenCV)
pixel ``(u, v)`` centre    ``(u + 0.5, v + 0.5)`` (voxels      ``(u, v)`` (bilinear at integers)
                           project to ``int(u), int(v)``)
principal point            ``cx, cy``                          ``cx - 0.5, cy - 0.5``
focal lengths              ``fx, fy``                          the same
depth                      uint16 / ``depth_scale``, float32   float32 metres, NaN = no return
                           / ``depth_scale``; 0 = no return
beyond ``depth_max``       ignored                             ``+inf`` (REP 117: nothing closer)
closer than ``depth_min``  (no minimum)                        ``-inf`` (REP 117: says nothing)
=========================  ================================  =====================================

The pixel convention was measured: a voxel projecting to ``u = 7.95`` reads pixel 7 in
``VoxelBlockGrid.integrate``, one at ``u = 8.005`` pixel 8 (``tests/test_open3d_interface.py``
checks it against Open3D itself).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import open3d as o3d

from .errors import InputError
from .se3 import check_pose
from .sensors import PinholeCamera

o3c = o3d.core

def as_numpy(value: Any, name: str) -> np.ndarray:
    """A numpy array from an ``open3d.core.Tensor``, an ``open3d.t.geometry.Image`` or array-like."""
    if isinstance(value, o3d.t.geometry.Image):
        value = value.as_tensor()
    if isinstance(value, o3c.Tensor):
        return value.cpu().numpy()
    if isinstance(value, o3d.geometry.Image):
        return np.asarray(value)
    try:
        return np.asarray(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an array or an Open3D tensor, got {type(value).__name__}") from None


def check_intrinsic(intrinsic: Any, name: str = "intrinsic") -> np.ndarray:
    """A 3x3 pinhole matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (float64), else an InputError."""
    K = as_numpy(intrinsic, name)
    if K.shape != (3, 3) or not np.issubdtype(K.dtype, np.number):
        raise InputError(f"{name} must be a numeric 3x3 matrix, got shape {K.shape}")
    K = K.astype(np.float64)
    if not np.isfinite(K).all():
        raise InputError(f"{name} contains NaN or infinite values")
    if K[0, 1] != 0.0 or K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
        raise InputError(f"{name} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {K.tolist()}")
    if not (K[0, 0] > 0.0 and K[1, 1] > 0.0):
        raise InputError(f"{name} focal lengths must be > 0, got fx={K[0, 0]}, fy={K[1, 1]}")
    return K


def camera_from_open3d(intrinsic: Any, width: int, height: int, *, depth_min: float, depth_max: float,
                       noise_coeff: float, noise_model: str = "kinect") -> PinholeCamera:
    """The :class:`PinholeCamera` that sees what Open3D's integration sees with ``intrinsic``:
    the principal point moves by half a pixel (Open3D's pixel centres are at ``u + 0.5``)."""
    K = check_intrinsic(intrinsic)
    if not (0.0 <= K[0, 2] <= width and 0.0 <= K[1, 2] <= height):
        raise InputError(f"the principal point ({K[0, 2]}, {K[1, 2]}) of the intrinsic lies outside the "
                         f"{width}x{height} depth image: intrinsic and image size do not match")
    return PinholeCamera(int(width), int(height), float(K[0, 0]), float(K[1, 1]),
                         float(K[0, 2]) - 0.5, float(K[1, 2]) - 0.5,
                         min_range=depth_min, max_range=depth_max, noise_coeff=noise_coeff,
                         noise_model=noise_model)


def open3d_intrinsic(camera: PinholeCamera) -> np.ndarray:
    """Open3D's 3x3 intrinsic for a :class:`PinholeCamera` (the inverse of :func:`camera_from_open3d`)."""
    K = camera.intrinsic_matrix
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    return K


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform, ``[R^T, -R^T t]``."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def world_from_camera(extrinsic: Any, name: str = "extrinsic") -> np.ndarray:
    """World-from-camera pose from Open3D's camera-from-world ``extrinsic`` (checked rigid)."""
    E = as_numpy(extrinsic, name)
    if not np.issubdtype(E.dtype, np.number):
        raise InputError(f"{name} must be a numeric 4x4 matrix, got dtype {E.dtype}")
    return rigid_inverse(check_pose(E, f"{name} (camera from world)"))


def depth_to_metres(depth: Any, depth_scale: float, depth_min: float, depth_max: float,
                    name: str = "depth") -> np.ndarray:
    """Open3D's depth image as volexplore's float32 metres: ``depth / depth_scale``; zero
    (and NaN) is no return (NaN), readings beyond ``depth_max`` are ``+inf`` and readings
    closer than ``depth_min`` are ``-inf`` (ROS REP 117)."""
    d = as_numpy(depth, name)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[:, :, 0]
    if d.ndim != 2:
        raise InputError(f"{name} must be a single-channel (H, W) image, got shape {d.shape}")
    if d.dtype not in (np.uint16, np.float32):
        raise InputError(f"{name} must be uint16 (units of 1/depth_scale m) or float32, got {d.dtype}")
    scale = float(depth_scale)
    if not (math.isfinite(scale) and scale > 0.0):
        raise InputError(f"depth_scale must be finite and > 0, got {depth_scale!r}")
    metres = (d.astype(np.float32) / np.float32(scale)).astype(np.float32)
    with np.errstate(invalid="ignore"):
        if d.dtype == np.float32 and (metres < 0).any():
            raise InputError(f"{name} contains negative depths")
        valid = metres > 0  # False for NaN and 0
        out = np.full(d.shape, np.nan, dtype=np.float32)
        out[valid] = metres[valid]
        out[valid & (metres > depth_max)] = np.inf
        out[valid & (metres < depth_min)] = -np.inf
    return out
