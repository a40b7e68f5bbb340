"""Slice a mesh scene into a ROS map_server map (``.pgm`` + ``.yaml``): a 2D test map the
robot has not been tuned on, e.g. the whole Willow Garage building at a given height.

    .venv/bin/python tools/make_ros_map.py office --height 1.0 --out /tmp/maps/willow_1m
    .venv/bin/python tools/make_ros_map.py office --height 0.5 --crop 30,0,50,20 --out /tmp/maps/se_wing

A cell is occupied where the mesh passes within half a cell diagonal of its centre at
``--height`` (Open3D's unsigned distance to the mesh); everything else in the mesh's
bounding box is free.  ``volexplore explore /tmp/maps/willow_1m.yaml`` explores it with the
library's 2D defaults.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from volexplore.scene import Scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="builtin 3D scene or mesh file")
    ap.add_argument("--height", type=float, default=1.0, help="slice height above the scene's floor, m")
    ap.add_argument("--resolution", type=float, default=0.05, help="cell size, m")
    ap.add_argument("--crop", default=None, help="XMIN,YMIN,XMAX,YMAX: a part of the scene, m (default: all)")
    ap.add_argument("--out", type=Path, required=True, help="output path without extension")
    args = ap.parse_args()
    scene = Scene.load(args.scene)
    if scene.is_2d:
        raise SystemExit(f"{args.scene} is a 2D scene already")
    lo, hi = (b.copy() for b in scene.bounds)
    if args.crop is not None:
        crop = [float(v) for v in args.crop.split(",")]
        if len(crop) != 4 or not (crop[0] < crop[2] and crop[1] < crop[3]):
            raise SystemExit(f"--crop must be XMIN,YMIN,XMAX,YMAX with XMIN < XMAX and YMIN < YMAX, got {args.crop!r}")
        lo[:2], hi[:2] = crop[:2], crop[2:]
    r = args.resolution
    nx, ny = int(math.ceil((hi[0] - lo[0]) / r)), int(math.ceil((hi[1] - lo[1]) / r))
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    pts = np.stack([lo[0] + (ix.ravel() + 0.5) * r, lo[1] + (iy.ravel() + 0.5) * r,
                    np.full(ix.size, lo[2] + args.height)], axis=1)
    occupied = (scene.distance(pts) < r / math.sqrt(2.0)).reshape(ny, nx)
    image = np.where(occupied, 0, 254).astype(np.uint8)[::-1]  # row 0 = largest y (map_server)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    pgm = args.out.with_suffix(".pgm")
    pgm.write_bytes(f"P5\n{nx} {ny}\n255\n".encode() + image.tobytes())
    args.out.with_suffix(".yaml").write_text(
        f"image: {pgm.name}\nresolution: {r}\norigin: [{lo[0]:.4f}, {lo[1]:.4f}, 0.0]\nnegate: 0\n"
        f"occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    print(f"{args.out.with_suffix('.yaml')}: {nx} x {ny} cells, {occupied.mean() * 100:.1f} % occupied")


if __name__ == "__main__":
    main()
