"""volexplore: information-theoretic active exploration in Gaussian truncated signed
distance fields, after Saulnier, Atanasov, Pappas and Kumar (ICRA 2020)."""

from .errors import ConfigError, InputError, MapFileError, SceneError, VolexploreError
try:  # written alongside; see volexplore/scene.py
    from .scene import Scene
except ModuleNotFoundError:  # pragma: no cover
    Scene = None
from .sensors import PinholeCamera, RowSensor, sensor_noise
from .tsdf import GaussianTSDF, VoxelState

__version__ = "0.1.0"

__all__ = [
    "ConfigError", "GaussianTSDF", "InputError", "MapFileError", "PinholeCamera", "RowSensor",
    "Scene", "SceneError", "VolexploreError", "VoxelState", "sensor_noise",
]
