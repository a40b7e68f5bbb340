"""The host's yardstick: fixed workloads that use none of volexplore's own kernels, timed on
this machine, so that a timing from one host can be set beside another's.

Hosts of the same 2-core class differ by 2-3x in speed; the README states its absolute timings
beside the yardstick of the host that measured them.  Prints one line per workload (median
milliseconds of ``--repeats`` runs) and one line to paste:

- ``cast``: one 640 x 480 depth image of the bundled office mesh, noise-free (``Scene.render_depth``:
  Open3D's ``RaycastingScene.cast_rays`` and the z-depth; the simulator's per-step work);
- ``o3d_tsdf``: Open3D's native ``VoxelBlockGrid.integrate`` of one 640 x 480 frame into one map
  (8 views of the office in turn, 5 cm voxels; the integration benchmark's peer);
- ``numpy_sort``: ``np.sort`` of 2 million float64 (one core, memory-bound);
- ``python``: a plain Python loop of one million additions (the interpreter).

    .venv/bin/python tools/yardstick.py [--repeats 15]
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time

import numpy as np

import volexplore as vx
from volexplore.mapping import Open3DNativeTSDF, scripted_views


def median_ms(work, repeats: int) -> float:
    """Median wall milliseconds of ``repeats`` calls of ``work()`` after one call not timed."""
    work()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        work()
        times.append((time.perf_counter() - t0) * 1000.0)
    return statistics.median(times)


def python_loop() -> int:
    total = 0
    for i in range(1_000_000):
        total += i
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be at least 1, got {args.repeats}")
    scene = vx.Scene.load("office")
    camera = vx.PinholeCamera.from_fov(640, 480, 58.0, 45.0)
    poses = scripted_views(scene, 8)
    frames = [scene.render_depth(camera, T, rng=np.random.default_rng(0)) for T in poses]
    views = itertools.count()  # the views in turn

    def cast() -> None:
        scene.render_depth(camera, poses[next(views) % len(poses)])

    native = Open3DNativeTSDF(0.05, 0.3)

    def o3d_tsdf() -> None:
        k = next(views) % len(poses)
        native.integrate(frames[k], camera, poses[k])

    values = np.random.default_rng(0).random(2_000_000)
    figures = {"cast": median_ms(cast, args.repeats), "o3d_tsdf": median_ms(o3d_tsdf, args.repeats),
               "numpy_sort": median_ms(lambda: np.sort(values), args.repeats),
               "python": median_ms(python_loop, args.repeats)}
    for name, ms in figures.items():
        print(f"{name:>10}  {ms:8.2f} ms")
    print("yardstick: " + ", ".join(f"{name} {ms:.1f} ms" for name, ms in figures.items()))


if __name__ == "__main__":
    main()
