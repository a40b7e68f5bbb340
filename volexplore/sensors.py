"""Depth sensors: a pinhole depth camera and the paper's single-row sensor.

Both sensors follow the OpenCV camera frame (x right, y down, z forward) and
report *z-depth* (the distance along the optical axis, ``e3^T R^T (x - p)`` in
eq. 5), not the range along the ray.  Every ray is given in homogeneous
coordinates ``rho_j`` with ``e3^T rho_j = 1`` (Sec. II), so a ray cast with
that direction hits the surface at ``t = z-depth``.

Measurement noise follows eq. (5) with the Kinect model of eq. (23):
``lambda(r^2) = noise_coeff * r^2`` with ``noise_coeff = 1.425e-3`` [19].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

import numpy as np

from .config import KINECT_NOISE_COEFF, NOISE_MODELS, SensorConfig, mode_default
from .errors import InputError, check_number


def sensor_noise(depth: np.ndarray | float, noise_coeff: float = KINECT_NOISE_COEFF,
                 noise_model: str = "kinect") -> np.ndarray:
    """Standard deviation ``lambda(z^2)`` of a depth reading (eq. 5): ``noise_coeff * z^2``
    (eq. 23, ``"kinect"``) or ``noise_coeff`` (``"constant"``)."""
    depth = np.asarray(depth, dtype=np.float64)
    if noise_model == "constant":
        return np.full_like(depth, noise_coeff)
    return noise_coeff * depth * depth


def _check_ranges(min_range: float, max_range: float) -> None:
    if not (math.isfinite(min_range) and min_range >= 0.0):
        raise InputError(f"min_range must be finite and >= 0, got {min_range!r}")
    if not (math.isfinite(max_range) and max_range > min_range):
        raise InputError(f"max_range must be finite and > min_range ({min_range}), got {max_range!r}")


def _check_noise(owner: str, noise_coeff: float, noise_model: str) -> None:
    if not (math.isfinite(noise_coeff) and noise_coeff >= 0.0):
        raise InputError(f"{owner}.noise_coeff must be finite and >= 0, got {noise_coeff!r}")
    if noise_model not in NOISE_MODELS:
        raise InputError(f"{owner}.noise_model must be one of {', '.join(NOISE_MODELS)}, got {noise_model!r}")


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole depth camera.

    Pixel ``(v, u)`` (row, column) looks along ``((u - cx) / fx, (v - cy) / fy, 1)``:
    pixel centres sit at integer pixel coordinates, as in OpenCV.
    Readings with z-depth outside ``[min_range, max_range]`` are reported as NaN.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    min_range: float = 0.5
    max_range: float = 4.5
    noise_coeff: float = KINECT_NOISE_COEFF
    noise_model: str = "kinect"  #: see NOISE_MODELS

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 2:
                raise InputError(f"PinholeCamera.{name} must be an integer >= 2, got {value!r}")
        check_number("PinholeCamera.fx", self.fx)
        check_number("PinholeCamera.fy", self.fy)
        for name in ("cx", "cy"):
            if not math.isfinite(getattr(self, name)):
                raise InputError(f"PinholeCamera.{name} must be finite, got {getattr(self, name)!r}")
        _check_ranges(self.min_range, self.max_range)
        _check_noise("PinholeCamera", self.noise_coeff, self.noise_model)

    @classmethod
    def from_fov(
        cls,
        width: int,
        height: int,
        hfov_deg: float,
        vfov_deg: float | None = None,
        *,
        min_range: float = 0.5,
        max_range: float = 4.5,
        noise_coeff: float = KINECT_NOISE_COEFF,
        noise_model: str = "kinect",
    ) -> "PinholeCamera":
        """Camera with the principal point at the image centre and square pixels
        unless ``vfov_deg`` is given."""
        hfov = check_number("hfov_deg", hfov_deg)
        if hfov >= 180.0:
            raise InputError(f"hfov_deg must be < 180, got {hfov_deg!r}")
        fx = (width / 2.0) / math.tan(math.radians(hfov) / 2.0)
        if vfov_deg is None:
            fy = fx
        else:
            vfov = check_number("vfov_deg", vfov_deg)
            if vfov >= 180.0:
                raise InputError(f"vfov_deg must be < 180, got {vfov_deg!r}")
            fy = (height / 2.0) / math.tan(math.radians(vfov) / 2.0)
        return cls(int(width), int(height), fx, fy, (width - 1) / 2.0, (height - 1) / 2.0,
                   min_range, max_range, noise_coeff, noise_model)

    @property
    def shape(self) -> tuple[int, int]:
        """Depth image shape ``(height, width)``."""
        return (self.height, self.width)

    @property
    def vertical_slope(self) -> float:
        """tan of the vertical half field of view: a level sensor sees a point at height
        ``dz`` above it at horizontal distance ``h`` where ``|dz| <= vertical_slope * h``."""
        return (self.height / 2.0) / self.fy

    @property
    def horizontal_half_fov(self) -> float:
        """Radians: a level camera sees a point whose horizontal bearing from its optical axis
        is within this (as :attr:`vertical_slope`, from the image's half width)."""
        return math.atan((self.width / 2.0) / self.fx)

    @property
    def intrinsic_matrix(self) -> np.ndarray:
        """The 3x3 matrix K (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def ray_directions(self) -> np.ndarray:
        """Homogeneous ray directions ``rho_j`` (z = 1), float32, shape (H, W, 3)."""
        u = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        rays = np.empty((self.height, self.width, 3), dtype=np.float32)
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        return rays

    def scaled(self, factor: float) -> "PinholeCamera":
        """The same field of view at ``factor`` times the resolution (planning cameras)."""
        width = max(2, int(round(self.width * factor)))
        height = max(2, int(round(self.height * factor)))
        sx, sy = width / self.width, height / self.height
        return PinholeCamera(width, height, self.fx * sx, self.fy * sy,
                             (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5,
                             self.min_range, self.max_range, self.noise_coeff, self.noise_model)


@dataclass(frozen=True)
class RowSensor:
    """The paper's single row of depth pixels (Sec. VI), a planar fan of rays.

    Ray ``j`` lies in the camera's x-z plane at angle
    ``theta_j = -hfov/2 + j * hfov / (num_rays - 1)`` from the optical axis
    (positive towards +x), with homogeneous direction ``(tan theta_j, 0, 1)``.
    """

    num_rays: int
    hfov_deg: float
    min_range: float = 0.5
    max_range: float = 4.5
    noise_coeff: float = KINECT_NOISE_COEFF
    noise_model: str = "kinect"  #: see NOISE_MODELS

    def __post_init__(self) -> None:
        if isinstance(self.num_rays, bool) or not isinstance(self.num_rays, (int, np.integer)) or self.num_rays < 2:
            raise InputError(f"RowSensor.num_rays must be an integer >= 2, got {self.num_rays!r}")
        hfov = check_number("RowSensor.hfov_deg", self.hfov_deg)
        if hfov >= 180.0:
            raise InputError(f"RowSensor.hfov_deg must be < 180, got {self.hfov_deg!r}")
        _check_ranges(self.min_range, self.max_range)
        _check_noise("RowSensor", self.noise_coeff, self.noise_model)

    @property
    def shape(self) -> tuple[int]:
        """Depth reading shape ``(num_rays,)``."""
        return (self.num_rays,)

    @property
    def vertical_slope(self) -> float:
        """0: the row is level (:attr:`PinholeCamera.vertical_slope`)."""
        return 0.0

    @property
    def horizontal_half_fov(self) -> float:
        """Radians, half of ``hfov_deg`` (:attr:`PinholeCamera.horizontal_half_fov`)."""
        return math.radians(self.hfov_deg) / 2.0

    @property
    def angles(self) -> np.ndarray:
        """Ray angles ``theta_j`` in radians, increasing towards +x."""
        half = math.radians(self.hfov_deg) / 2.0
        return np.linspace(-half, half, self.num_rays)

    def ray_directions(self) -> np.ndarray:
        """Homogeneous ray directions ``rho_j = (tan theta_j, 0, 1)``, float32, shape (N, 3)."""
        rays = np.zeros((self.num_rays, 3), dtype=np.float32)
        rays[:, 0] = np.tan(self.angles)
        rays[:, 2] = 1.0
        return rays


Sensor = Union[PinholeCamera, RowSensor]


def check_depth(depth: np.ndarray, sensor: Sensor, name: str = "depth") -> np.ndarray:
    """Validate a depth reading for ``sensor``: float32 or float64 of ``sensor.shape``.

    Returns it as a C-contiguous float32 array.  NaN marks "no return"; ``+inf``
    and ``-inf`` follow ROS REP 117 ("nothing within max_range", "closer than
    min_range").  Negative depths are errors.
    """
    if not isinstance(depth, np.ndarray):
        raise InputError(f"{name} must be a numpy array, got {type(depth).__name__}")
    if depth.dtype not in (np.float32, np.float64):
        raise InputError(f"{name} must have dtype float32 or float64 (metres), got {depth.dtype}")
    if depth.shape != sensor.shape:
        raise InputError(f"{name} has shape {depth.shape}, but the sensor produces {sensor.shape}")
    # (depth < 0) is cheap and rarely true; only then tell -inf (allowed) from the rest.
    with np.errstate(invalid="ignore"):
        if np.less(depth, 0).any() and ((depth < 0) & (depth > -np.inf)).any():
            raise InputError(f"{name} contains negative depths")
    return np.ascontiguousarray(depth, dtype=np.float32)


def build_sensor(config: SensorConfig, planar: bool) -> PinholeCamera | RowSensor:
    """The mapping sensor that ``config`` describes (``kind = "auto"``: the row sensor for a
    planar run, the camera otherwise)."""
    row = config.kind == "row" or (config.kind == "auto" and planar)
    min_range = mode_default(config.min_range, "sensor.min_range", planar=row)
    if row:
        return RowSensor(config.num_rays, config.hfov_deg, min_range, config.max_range, config.noise_coeff,
                         config.noise_model)
    return PinholeCamera.from_fov(config.width, config.height, config.hfov_deg, config.vfov_deg,
                                  min_range=min_range, max_range=config.max_range,
                                  noise_coeff=config.noise_coeff, noise_model=config.noise_model)
