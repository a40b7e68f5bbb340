"""Integration speed: GaussianTSDF against Open3D's native VoxelBlockGrid.integrate.

The same recorded noisy frames of the bundled office (scripted views) are fused
into both maps at 5 cm voxels with the same truncation distance (Open3D's band
is symmetric, +-trunc_pos; the Gaussian TSDF's is (-trunc_neg, trunc_pos] and it
also marks the free space in front of the band as seen).  Prints the median
milliseconds per frame of each and the ratio.

    .venv/bin/python tools/bench_integration.py [--frames 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import volexplore as vx
from volexplore.mapping import Open3DNativeTSDF, scripted_views


def pass_ms(target, frames, poses, camera) -> list[float]:
    """Milliseconds per frame of one pass of all frames into a new map."""
    per_frame = []
    for depth, T in zip(frames, poses):
        t0 = time.perf_counter()
        target.integrate(depth, camera, T)
        per_frame.append((time.perf_counter() - t0) * 1000.0)
    return per_frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--eq7", action="store_true",
                        help="the map as exploration builds it: eq. (7) as printed, no normal-corrected distance")
    args = parser.parse_args()
    scene = vx.Scene.load("office")
    voxel, trunc_pos = 0.05, 0.3
    poses = scripted_views(scene, args.frames)
    print(f"{args.frames} frames of the office, {voxel * 100:.0f} cm voxels, trunc {trunc_pos} m, "
          f"median of {args.repeats} alternating passes each")
    print(f"{'resolution':>10}  {'GaussianTSDF ms':>15}  {'Open3D native ms':>16}  {'ratio':>6}")
    for width, height in ((640, 480), (320, 240)):
        camera = vx.PinholeCamera.from_fov(width, height, 58.0, 45.0)
        rng = np.random.default_rng(0)
        frames = [scene.render_depth(camera, T, rng=rng) for T in poses]
        # Warm up the JIT-compiled kernels outside the timing.
        vx.GaussianTSDF(voxel, trunc_pos=trunc_pos, normal_corrected=not args.eq7).integrate(frames[0], camera, poses[0])
        # Passes alternate between the two, so that both see the same machine load.
        ours, native = [], []
        for _ in range(args.repeats):
            ours += pass_ms(vx.GaussianTSDF(voxel, trunc_pos=trunc_pos, normal_corrected=not args.eq7), frames, poses,
                            camera)
            native += pass_ms(Open3DNativeTSDF(voxel, trunc_pos), frames, poses, camera)
        ours, native = statistics.median(ours), statistics.median(native)
        print(f"{width}x{height:<6}  {ours:15.2f}  {native:16.2f}  {ours / native:6.2f}")


if __name__ == "__main__":
    main()
