"""Numba kernels: voxel states, keys and look-ups (:mod:`.voxels`), map queries
(:mod:`.queries`), integration (:mod:`.integration`) and prediction (:mod:`.prediction`).

Every kernel reads the map through the arrays of a :class:`~volexplore.tsdf.MapView`
(a dense table from block coordinates to buffer slots, and the flat voxel buffers).
"""

from numba import config

# TBB on this platform is too old for numba; prefer OpenMP, fall back to numba's own pool.
config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
