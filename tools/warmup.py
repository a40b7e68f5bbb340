"""Compile volexplore's numba kernels once, into their on-disk cache
(``volexplore/**/__pycache__``), so that the first command does not pay for it.

numba compiles in one thread, and the kernels are about a minute of compilation on a 2-core
host.  Two processes compile at once, each a half of the kernels, through the same objects
a run uses (so the cached signatures are the run's): the map's (integration, and the
collision, frontier and gain queries) and the planner's (depth prediction, band
measurements, path values), each in 2D (the Intel scene's settings) and 3D (the office's).
``tools/setup.sh`` runs it after installing; run it again after changing a kernel.

    .venv/bin/python tools/warmup.py
"""

from __future__ import annotations

import copy
import dataclasses
import subprocess
import sys
import time

import numpy as np

HALVES = ("map", "planner")


def agents():
    """A 2D and a 3D explorer on the builtin Intel and office scenes, not yet run."""
    import volexplore as vx
    from volexplore.explorer import Explorer
    from volexplore.runner import scene_config
    from volexplore.world import World
    for name in ("intel", "office"):
        config = scene_config(name, None)
        yield Explorer(World(vx.Scene.load(name), config.seed), config)


def compile_half(half: str) -> None:
    """Call the kernels of one half (see :data:`HALVES`) through a run's own objects."""
    from volexplore.frontier import cluster_frontiers, mark_boxes, stamp, wavefront
    from volexplore.kernels.queries import near_tsdf
    from volexplore.tsdf import VoxelState, build_tsdf
    explorers = list(agents())
    for explorer in explorers:
        agent, T = explorer.agent, explorer.T_world_body
        agent.start(T)
        agent.predictor.refresh()
        if half == "map":
            # Integration (eq. 6-11), the collision rule, the frontiers, the next-best-view gain,
            # the wavefront of the global layer.
            depth, _ = explorer.sense()
            if not explorer.planar:  # a mapping run's map corrects the band for incidence
                build_tsdf(explorer.config).integrate(depth, agent.sensor, explorer.T_world_sensor)
            agent.predictor.refresh()
            agent.predictor.known_free(T[:3, 3][None], agent.config.robot.radius, body=T[:3, 3])
            agent.tsdf.frontiers(agent.predictor.lo, agent.predictor.hi)
            agent.tsdf.voxels(VoxelState.TSDF)  # the map's voxels (mesh extraction, the recording)
            if not explorer.planar:
                agent.tsdf.extract_mesh()  # its closure beside the TSDF voxels
            agent.predictor.visible_unknown((T @ agent.T_body_sensor)[None])
            agent.predictor.visible_targets(T[:3, 3][None], T[:3, 3][None] + 1.0)  # the global layer's viewpoints
            agent.predictor.targets_in_sight(T[:3, 3].copy(), T[:3, 3][None] + 1.0)  # ... and after a look-around
            wavefront(np.ones((2, 2, 1), dtype=bool), np.eye(2, dtype=bool)[:, :, None])
            corner = np.zeros((1, 3), dtype=np.int64)
            mark_boxes(np.zeros((2, 2, 1), dtype=bool), corner, corner)  # the global layer's cells to ask again
            stamp(np.zeros((2, 2, 1), dtype=bool), corner, corner)  # its clusters' sight footprints
            cluster_frontiers(np.zeros((2, 3)), 0.05)  # its clusters
            if not explorer.planar:  # the 3D evaluation's surface look-up
                near_tsdf(np.zeros((1, 3)), 0.1, agent.tsdf.view())
        else:
            # Depth prediction and band measurements (eq. 12-14).
            agent.predictor.predict((T @ agent.T_body_sensor)[None])
    if half == "planner":
        # A plan: the path values of eq. (22) (by now the map half has cached the
        # collision rule, which the plan loads).
        for explorer in explorers:
            explorer.agent.planner.plan(explorer.T_world_body)
            # ... and with the path recursion after eq. (21) (planner.path_recursion)
            twin = copy.copy(explorer.agent.planner)
            twin.config = dataclasses.replace(twin.config, path_recursion=True)
            twin.plan(explorer.T_world_body)


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] == "--half" and sys.argv[2] in HALVES:
        compile_half(sys.argv[2])
        return
    if len(sys.argv) > 1:
        sys.exit(f"usage: {sys.argv[0]}  (compiles every kernel; --half {'|'.join(HALVES)} is internal)")
    print("warmup: compiling the numba kernels into their cache, two halves at once "
          "(about a minute on 2 cores; once per install or kernel change)", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, __file__, "--half", half]) for half in HALVES]
    codes = [p.wait() for p in procs]
    if any(codes):
        sys.exit(f"warmup: compiling failed (exit codes {codes})")
    print(f"warmup: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
