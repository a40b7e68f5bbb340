"""Numba kernels: voxel states, keys and look-ups (:mod:`.voxels`), map queries
(:mod:`.queries`), integration (:mod:`.integration`) and prediction (:mod:`.prediction`).

Every kernel reads the map through a :class:`~volexplore.kernels.voxels.MapView`
(a dense table from block coordinates to buffer slots, and the flat voxel buffers).
"""

from numba import config

# TBB on this platform is too old for numba; prefer OpenMP, fall back to numba's own pool.
config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

#: The kernels a run calls from Python (the others are compiled into these), as
#: ``module:function``; ``tools/warmup.py`` compiles them into numba's on-disk cache.
TOP_LEVEL = ("volexplore.kernels.integration:incidence_factors", "volexplore.kernels.integration:depth_tiles",
             "volexplore.kernels.integration:candidate_blocks", "volexplore.kernels.integration:integrate_blocks",
             "volexplore.kernels.queries:ball_known_free", "volexplore.kernels.queries:frontier_keys",
             "volexplore.kernels.queries:visible_unknown", "volexplore.kernels.queries:visible_targets",
             "volexplore.kernels.queries:near_tsdf",
             "volexplore.kernels.queries:seen_and_precisions", "volexplore.kernels.queries:exact_sum_bins",
             "volexplore.kernels.queries:select_voxels", "volexplore.kernels.queries:mesh_closure",
             "volexplore.kernels.prediction:predict_depths", "volexplore.kernels.prediction:band_measurements",
             "volexplore.kernels.prediction:pack", "volexplore.kernels.prediction:sort_by_key",
             "volexplore.kernels.prediction:tree_values", "volexplore.frontier:wavefront",
             "volexplore.frontier:mark_boxes", "volexplore.frontier:stamp",
             "volexplore.frontier:connected_voxels")


def uncached_kernels() -> list[str]:
    """The :data:`TOP_LEVEL` kernels with nothing in numba's on-disk cache for their
    current source (the first call compiles them).  Reads numba's cache index; where that
    cannot be read, the kernel counts as cached (the notice it feeds is advisory)."""
    import importlib

    missing = []
    for name in TOP_LEVEL:
        module, attr = name.split(":")
        kernel = getattr(importlib.import_module(module), attr)
        try:
            cached = bool(kernel._cache._cache_file._load_index())  # numba's own staleness check
        except Exception:  # another numba layout: say nothing
            cached = True
        if not cached:
            missing.append(name)
    return missing
