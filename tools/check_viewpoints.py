"""The global layer's viewpoint test against real look-arounds (ground truth, evaluation only).

For the largest frontier clusters of a saved map of a builtin scene: the known-free cell of
each cluster's sight footprint from which the viewpoint test (a level turn's ray cast through
the map, :meth:`MeasurementPredictor.targets_in_sight`, FUEL's rule) sees most of it; then the
real look-around there (the scene rendered at the turn's headings and integrated into a fresh
copy of the map) and which of the cluster's voxels it revealed (no longer unseen).  Prints per
cluster and in all: voxels, in sight by the test, revealed, the test's precision (revealed of
those in sight) and recall (in sight of those revealed), and why voxels in sight stayed unseen
(by the rendered depth at the voxel's pixel: occluded by geometry the map had not seen, out of
the camera's range or view at every heading, or neither).

    .venv/bin/python tools/check_viewpoints.py SCENE MAP.npz [--clusters 40] [--seed 0]

``MAP.npz``: ``volexplore explore SCENE --save-map MAP.npz`` (the scene's own configuration).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from volexplore.explorer import Explorer
from volexplore.frontier import build_global_goals, cluster_frontiers
from volexplore.predictor import build_predictor
from volexplore.robot import T_BODY_CAMERA, full_turn
from volexplore.runner import scene_config
from volexplore.scene import Scene
from volexplore.se3 import pose_from_xyz_yaw
from volexplore.tsdf import GaussianTSDF, VoxelState
from volexplore.world import World


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scene", help="builtin scene the map was made in")
    parser.add_argument("map", help="saved map (.npz)")
    parser.add_argument("--clusters", type=int, default=40, help="the largest clusters to check")
    parser.add_argument("--seed", type=int, default=0, help="the rendered depth's noise")
    args = parser.parse_args()
    config = scene_config(args.scene, None)
    explorer = Explorer(World(Scene.load(args.scene), args.seed), config)
    config, sensor, bounds = explorer.config, explorer.agent.sensor, explorer.bounds
    headings = len(full_turn(explorer.agent.primitives))

    def fresh():
        tsdf = GaussianTSDF.load(args.map)
        return tsdf, build_predictor(config, tsdf, sensor, bounds)

    tsdf, predictor = fresh()  # the saved map: the clusters and each one's viewpoint
    layer = build_global_goals(config, predictor, explorer.agent.primitives, explorer.planar)
    grid = layer.grid
    sight = grid.sight(config.frontier_planner.reach, predictor.sensor)  # the clusters' sight footprints
    frontiers = tsdf.frontiers(predictor.lo, predictor.hi)
    labels = cluster_frontiers(frontiers, tsdf.voxel_size)
    cells = grid.cells(frontiers)
    free = grid.free_centres(pose_from_xyz_yaw(*(predictor.lo - 10.0), 0.0))  # nobody's own ball exempt
    sizes = np.bincount(labels) if len(labels) else np.zeros(0, dtype=np.int64)
    print(f"{len(frontiers)} frontier voxels in {len(sizes)} clusters, {np.sum(sizes >= layer.min_cluster)} of at "
          f"least {layer.min_cluster}")
    print(f"{'voxels':>7} {'in sight':>8} {'revealed':>8} {'precision':>9} {'recall':>6} | in sight, unseen: "
          f"{'occluded':>8} {'out of view':>11} {'other':>5} | viewpoint (m)")
    total = np.zeros(6, dtype=np.int64)
    for k in np.argsort(-sizes, kind="stable")[:args.clusters]:
        if sizes[k] < layer.min_cluster:
            break
        voxels, mine = frontiers[labels == k], cells[labels == k]
        mask = np.zeros(grid.shape, dtype=bool)
        mask[tuple(mine.T)] = True
        idx = np.argwhere(grid.within(mask, sight, mine) & free)
        if not len(idx):
            print(f"{len(voxels):7d}  no known-free cell in its footprint")
            continue
        # Stage: the footprint cell whose look-around the test says sees most of the cluster.
        origins = grid.centres(idx)
        best = origins[int(np.argmax(predictor.visible_targets(origins, voxels)))]
        look, look_predictor = fresh()  # a fresh copy for this cluster's look-around
        in_sight = look_predictor.targets_in_sight(best, voxels)
        # Stage: the real look-around there, into a fresh copy of the map, and where each
        # voxel in sight fell in the rendered images (0 never in view, 1 occluded, 2 seen).
        fate = np.zeros(len(voxels), dtype=np.int64)
        for j in range(headings):
            T = pose_from_xyz_yaw(*best, j * 2.0 * math.pi / headings) @ T_BODY_CAMERA  # world from camera
            depth = explorer.world.render(sensor, T)
            look.integrate(depth, sensor, T)
            T_inv = np.linalg.inv(T)  # camera from world
            p = voxels @ T_inv[:3, :3].T + T_inv[:3, 3]
            with np.errstate(divide="ignore", invalid="ignore"):
                u = sensor.fx * p[:, 0] / p[:, 2] + sensor.cx
                v = sensor.fy * p[:, 1] / p[:, 2] + sensor.cy
            ok = (p[:, 2] >= sensor.min_range) & (p[:, 2] <= sensor.max_range) & (u >= 0) & (u <= sensor.width - 1) \
                & (v >= 0) & (v <= sensor.height - 1)
            i = np.flatnonzero(ok)
            d = depth[np.round(v[i]).astype(np.int64), np.round(u[i]).astype(np.int64)]
            fate[i] = np.maximum(fate[i], np.where(d >= p[i, 2] - look.trunc_neg, 2, 1))  # NaN: occluded
        revealed = look.query(voxels)[2] != VoxelState.UNKNOWN
        missed = in_sight & ~revealed
        row = [len(voxels), in_sight.sum(), revealed.sum(), (in_sight & revealed).sum(),
               (missed & (fate == 1)).sum(), (missed & (fate == 0)).sum()]
        total += row
        print(f"{row[0]:7d} {row[1]:8d} {row[2]:8d} {row[3] / max(row[1], 1):9.3f} {row[3] / max(row[2], 1):6.3f} | "
              f"{' ' * 18}{row[4]:8d} {row[5]:11d} {missed.sum() - row[4] - row[5]:5d} | {np.round(best, 2)}")
    n, sight, rev, both, occluded, unviewed = total
    print(f"all: {n} voxels, {sight} in sight, {rev} revealed; precision {both / max(sight, 1):.3f}, recall "
          f"{both / max(rev, 1):.3f}; in sight but unseen {sight - both}: occluded {occluded}, out of view "
          f"{unviewed}, other {sight - both - occluded - unviewed}")


if __name__ == "__main__":
    main()
