"""The collision rule (Sec. VI) against ground truth on a saved map: how many of the
positions it admits lie within the robot's radius of the scene's surface.

    .venv/bin/python tools/check_collision_rule.py SCENE MAP.npz [--radius 0.2] [--positions 200000]
                                                   [--seeds 0-2] [--plain]

``SCENE`` is what the map was made in (a builtin name, a mesh file or a ROS map), ``MAP.npz``
a map that `volexplore explore ... --save-map` wrote.  The positions are drawn near the
map's seen-free voxels (`volexplore.evaluation.check_collision_rule`); prints, per seed, the
admitted positions, those nearer the surface than the radius, and the least clearance.
"""

from __future__ import annotations

import argparse

import numpy as np

from volexplore.evaluation import check_collision_rule
from volexplore.scene import Scene
from volexplore.tsdf import GaussianTSDF
from volexplore.sweep import parse_seeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scene")
    parser.add_argument("map")
    parser.add_argument("--radius", type=float, default=0.2, help="the robot's radius, m (the library default)")
    parser.add_argument("--positions", type=int, default=200_000, help="positions per seed")
    parser.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-2"))
    parser.add_argument("--plain", action="store_true", help="the plain rule (2D's) instead of the strict one")
    args = parser.parse_args()
    tsdf, scene = GaussianTSDF.load(args.map), Scene.load(args.scene)
    rule = "plain" if args.plain else "strict"
    print(f"{args.scene}, {args.map}: the {rule} rule, radius {args.radius} m, {args.positions} positions per seed")
    worst = []
    for seed in args.seeds:
        c = check_collision_rule(tsdf, scene, args.radius, strict=not args.plain, num_positions=args.positions,
                                 seed=seed)
        worst.append(c.min_clearance)
        print(f"  seed {seed}: {c.num_admitted} admitted, {c.num_violations} within {args.radius} m of the surface "
              f"({100.0 * c.num_violations / max(c.num_admitted, 1):.3f} %), least clearance {c.min_clearance:.4f} m")
    print(f"  least clearance over the seeds: {np.nanmin(worst):.4f} m")


if __name__ == "__main__":
    main()
