"""Surface completeness and accuracy of the Gaussian TSDF against Open3D's native TSDF on
generated furnished rooms (floors and tables off the voxel-centre planes, thin objects,
grazing views) and the bundled office: the figures of the README's completeness table.

    .venv/bin/python tools/bench_surfaces.py [--seeds 0-4] [--views 24] [--width 640 --height 480]

Each run: 24 noisy Kinect views (eq. 23) from 1.0-1.3 m above the floor, pitch -0.3..0.2 rad
(`volexplore.mapping.scripted_views`), 5 cm voxels, trunc 0.3 / 0.1 m; Open3D's
`VoxelBlockGrid.integrate` on the same frames at weight thresholds 0.5 (observed at least
once, its best setting for completeness) and 1.0.  Prints a row per scene and seed and the
mean and spread over the furnished seeds.
"""

from __future__ import annotations

import argparse

import numpy as np

import volexplore as vx
from volexplore.mapping import map_views, scripted_views
from volexplore.sweep import parse_seeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=parse_seeds, default=parse_seeds("0-4"),
                        help="furnished-room layouts (and noise seeds)")
    parser.add_argument("--views", type=int, default=24)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--no-office", action="store_true", help="skip the bundled office")
    args = parser.parse_args()
    camera = vx.PinholeCamera.from_fov(args.width, args.height, 58.0, 45.0, min_range=0.5, max_range=4.5)
    runs = [("furnished", s) for s in args.seeds] + ([] if args.no_office else [("office", 0)])
    cols = ("1cm", "2.5cm", "5cm", "10cm")
    print(f"{'scene':<10} {'seed':>4}  {'map':<16} {'accuracy':>9}  " + "  ".join(f"{c:>6}" for c in cols))
    table: dict[str, list[list[float]]] = {}
    for name, seed in runs:
        scene = vx.Scene.load(name, seed=seed)
        poses = scripted_views(scene, args.views, seed=seed)
        tsdf = vx.GaussianTSDF(0.05, trunc_pos=0.3)
        result = map_views(scene, camera, poses, tsdf, np.random.default_rng(seed))
        rows = [("gaussian", result.quality)] + [(f"native w>={w:g}", q) for w, q in result.native_quality.items()]
        for label, q in rows:
            vals = [q.completeness_at[t] for t in sorted(q.completeness_at)]
            print(f"{name:<10} {seed:>4}  {label:<16} {q.accuracy_m * 1000:6.2f} mm  "
                  + "  ".join(f"{v * 100:6.2f}%" for v in vals), flush=True)
            if name == "furnished":
                table.setdefault(label, []).append([q.accuracy_m * 1000] + [v * 100 for v in vals])
    if table:
        print(f"\nfurnished rooms, seeds {args.seeds}: mean (min-max)")
        for label, rows in table.items():
            a = np.array(rows)
            cells = [f"{m:.2f} ({lo:.2f}-{hi:.2f})" if k == 0 else f"{m:.1f} ({lo:.1f}-{hi:.1f})"
                     for k, (m, lo, hi) in enumerate(zip(a.mean(0), a.min(0), a.max(0)))]
            print(f"  {label:<16} accuracy {cells[0]} mm; completeness % " + ", ".join(
                f"{c} {v}" for c, v in zip(cols, cells[1:])))


if __name__ == "__main__":
    main()
