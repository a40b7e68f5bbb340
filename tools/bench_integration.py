"""Integration speed: GaussianTSDF against Open3D's native VoxelBlockGrid.integrate.

The same recorded noisy frames of the bundled office (scripted views) are fused
into both maps at 5 cm voxels with the same truncation distance (Open3D's band
is symmetric, +-trunc_pos; the Gaussian TSDF's is (-trunc_neg, trunc_pos] and it
also marks the free space in front of the band as seen).  Prints the median
milliseconds per frame of each and the ratio.  With ``--stages``, also where the
Gaussian TSDF's time goes, median ms per frame over the frames with a return (the
checks of the inputs and the rest are what the stages leave of the whole).

    .venv/bin/python tools/bench_integration.py [--frames 20] [--repeats 3] [--eq7] [--stages]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import volexplore as vx
from volexplore.mapping import Open3DNativeTSDF, scripted_views


#: The stages of GaussianTSDF.integrate that --stages times: (label, owner, attribute).
STAGES = (("incidence", "K", "incidence_factors"), ("tiles", "K", "depth_tiles"),
          ("candidates", "GaussianTSDF", "_candidate_keys"), ("allocation", "GaussianTSDF", "_allocate"),
          ("blocks", "K", "integrate_blocks"))


def stage_ms(frames, poses, camera, eq7: bool, repeats: int) -> dict[str, float]:
    """Median ms per frame of each of :data:`STAGES` (and of the whole, and of what the
    stages leave of it) over the frames with a return, by wrapping each stage in a timer."""
    from volexplore.kernels import integration

    owners = {"K": integration, "GaussianTSDF": vx.GaussianTSDF}
    spent: dict[str, float] = {}

    def timed(label, fn):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            spent[label] = spent.get(label, 0.0) + (time.perf_counter() - t0) * 1000.0
            return out
        return wrapper

    originals = [(owners[o], a, getattr(owners[o], a)) for _, o, a in STAGES]
    per_stage: dict[str, list[float]] = {}
    try:
        for (label, _, _), (owner, attr, fn) in zip(STAGES, originals):
            setattr(owner, attr, timed(label, fn))
        for _ in range(repeats):
            target = vx.GaussianTSDF(0.05, trunc_pos=0.3, normal_corrected=not eq7)
            for depth, T in zip(frames, poses):
                if not np.isfinite(depth).any():
                    continue
                spent.clear()
                t0 = time.perf_counter()
                target.integrate(depth, camera, T)
                whole = (time.perf_counter() - t0) * 1000.0
                for label, *_ in STAGES:
                    per_stage.setdefault(label, []).append(spent.get(label, 0.0))
                per_stage.setdefault("checks and the rest", []).append(whole - sum(spent.values()))
                per_stage.setdefault("whole", []).append(whole)
    finally:
        for owner, attr, fn in originals:
            setattr(owner, attr, fn)
    return {label: statistics.median(v) for label, v in per_stage.items()}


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
    parser.add_argument("--stages", action="store_true", help="also time the integration's stages")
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
        if args.stages:
            stages = stage_ms(frames, poses, camera, args.eq7, args.repeats)
            print("           stages (ms per frame with a return): "
                  + ", ".join(f"{label} {ms:.2f}" for label, ms in stages.items()))


if __name__ == "__main__":
    main()
