"""volexplore: information-theoretic active exploration in Gaussian truncated signed
distance fields, after Saulnier, Atanasov, Pappas and Kumar (ICRA 2020).

The public names are loaded on first use, so that importing one module of the agent
(``volexplore.planner``, say) does not import the world (``volexplore.scene``).
"""

import importlib
import os

# numba's and Open3D's OpenMP thread pools share two cores here; busy-waiting pools
# slow each other down (measured: integration 10.6 -> 9.0 ms per 640x480 frame).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .errors import ConfigError, InputError, MapFileError, SceneError, VolexploreError

__version__ = "0.1.0"

#: public name -> the module that defines it
_LAZY = {"Scene": "scene", "PinholeCamera": "sensors", "RowSensor": "sensors", "sensor_noise": "sensors",
         "GaussianTSDF": "tsdf", "VoxelState": "tsdf"}

__all__ = [
    "ConfigError", "GaussianTSDF", "InputError", "MapFileError", "PinholeCamera", "RowSensor",
    "Scene", "SceneError", "VolexploreError", "VoxelState", "sensor_noise",
]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
