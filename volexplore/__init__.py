"""volexplore: information-theoretic active exploration in Gaussian truncated signed
distance fields, after Saulnier, Atanasov, Pappas and Kumar (ICRA 2020)."""

import os

# numba's and Open3D's OpenMP thread pools share two cores here; busy-waiting pools
# slow each other down (measured: integration 10.6 -> 9.0 ms per 640x480 frame).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .errors import ConfigError, InputError, MapFileError, SceneError, VolexploreError
from .scene import Scene
from .sensors import PinholeCamera, RowSensor, sensor_noise
from .tsdf import GaussianTSDF, VoxelState

__version__ = "0.1.0"

__all__ = [
    "ConfigError", "GaussianTSDF", "InputError", "MapFileError", "PinholeCamera", "RowSensor",
    "Scene", "SceneError", "VolexploreError", "VoxelState", "sensor_noise",
]
