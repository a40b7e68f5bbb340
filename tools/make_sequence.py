"""Write a small posed depth sequence, rendered from a generated room, in Open3D's
reconstruction-system layout or TUM RGB-D's (the one the tests write), for `volexplore map DIR`;
with --check, measure a mesh that the command wrote against the room instead.

    .venv/bin/python tools/make_sequence.py demo-seq [--layout open3d|tum] [--frames 8] [--size 160x120]
    .venv/bin/volexplore map demo-seq --intrinsic demo-seq/camera.json --save-mesh demo-seq.ply
    .venv/bin/python tools/make_sequence.py --check demo-seq.ply
"""

from __future__ import annotations

import argparse

import numpy as np
import open3d as o3d

from volexplore.demo_sequence import demo_room, write_demo_sequence
from volexplore.evaluation import mesh_samples
from volexplore.scene import Scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", help="folder to write the sequence to")
    parser.add_argument("--layout", choices=("open3d", "tum"), default="open3d")
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--size", default="160x120", help="WIDTHxHEIGHT (default 160x120)")
    parser.add_argument("--noise-free", action="store_true", help="no Kinect noise (eq. 23)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--check", default=None, help="a mesh (.ply) to measure against the room")
    args = parser.parse_args()
    if args.check:
        mesh = o3d.io.read_triangle_mesh(args.check)
        if len(mesh.triangles) == 0:
            raise SystemExit(f"{args.check}: no triangles")
        d = Scene.from_mesh(demo_room()).distance(mesh_samples(mesh, 20000))
        print(f"{args.check}: distance to the room's surface: mean {d.mean() * 1000:.2f} mm, "
              f"median {np.median(d) * 1000:.2f} mm, 95% {np.percentile(d, 95) * 1000:.2f} mm")
        return
    if not args.out:
        parser.error("give the output folder (or --check MESH)")
    w, h = (int(v) for v in args.size.lower().split("x"))
    info = write_demo_sequence(args.out, args.layout, num_frames=args.frames, width=w, height=h,
                               noise=not args.noise_free, seed=args.seed)
    print(f"wrote {args.frames} frames of {w}x{h} depth ({args.layout} layout) to {args.out}; "
          f"intrinsics in {info['intrinsic_path']}")


if __name__ == "__main__":
    main()
