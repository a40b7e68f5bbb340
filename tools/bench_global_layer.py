"""The global layer's kept answers against asking the whole map: the collision rule at every
cell of the wavefront grid (`WavefrontGrid.free_centres`) and the frontier voxels
(`GaussianTSDF.frontiers`), on a map that a run saved, after a few more views.

    .venv/bin/python tools/bench_global_layer.py MAP.npz SUMMARY.json [--scene building]

``MAP.npz`` and ``SUMMARY.json`` come from `volexplore explore SCENE --save-map MAP.npz
--summary SUMMARY.json` (its bounds and trajectory).  Prints the whole-map times, then, after
integrating the run's last 1, 5 and 25 poses again (noisy 640 x 480 views), the kept answers'
times and whether they equal the whole map's.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import volexplore as vx
from volexplore.frontier import WavefrontGrid
from volexplore.predictor import MeasurementPredictor
from volexplore.robot import T_BODY_CAMERA
from volexplore.tsdf import GaussianTSDF


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("map")
    parser.add_argument("summary")
    parser.add_argument("--scene", default="building", help="the scene the run explored (renders the views)")
    args = parser.parse_args()
    tsdf, scene = GaussianTSDF.load(args.map), vx.Scene.load(args.scene)
    summary = json.loads(open(args.summary).read())
    lo, hi = (np.array(b, dtype=np.float64) for b in summary["bounds"])
    planning = vx.PinholeCamera.from_fov(32, 24, 58.0, 45.0, min_range=0.5, max_range=4.5)
    camera = vx.PinholeCamera.from_fov(640, 480, 58.0, 45.0, min_range=0.5, max_range=4.5)
    predictor = MeasurementPredictor(tsdf, planning, sigma0=1.0, bounds=(lo, hi), strict_clearance=True)
    sensors = [np.array(t, dtype=np.float64).reshape(4, 4) for t in summary["trajectory"]]  # world from sensor
    body = sensors[-1] @ np.linalg.inv(T_BODY_CAMERA)  # world from body
    grid = WavefrontGrid(predictor, 0.2, 0.2, planar=False)
    predictor.refresh()
    t0 = time.perf_counter()
    grid.free_centres(body)
    t1 = time.perf_counter()
    tsdf.frontiers(lo, hi)
    t2 = time.perf_counter()
    print(f"{args.map}: {tsdf.num_blocks} blocks, grid {'x'.join(map(str, grid.shape))}; whole map: collision grid "
          f"{(t1 - t0) * 1e3:.0f} ms, frontiers {(t2 - t1) * 1e3:.0f} ms")
    rng = np.random.default_rng(0)
    for k in (1, 5, 25):
        version = predictor.map_version
        for T in sensors[-k:]:
            tsdf.integrate(scene.render_depth(camera, T, rng=rng), camera, T)
        predictor.refresh()
        t0 = time.perf_counter()
        kept = grid.free_centres(body)
        t1 = time.perf_counter()
        kept_frontiers = tsdf.frontiers(lo, hi)
        t2 = time.perf_counter()
        same = (np.array_equal(kept, WavefrontGrid(predictor, 0.2, 0.2, planar=False).free_centres(body)),
                np.array_equal(kept_frontiers, tsdf.frontiers(lo, hi, rescan=True)))
        print(f"  after {k} more views ({len(tsdf.changed_blocks(version))} blocks changed): kept grid "
              f"{(t1 - t0) * 1e3:.0f} ms, kept frontiers {(t2 - t1) * 1e3:.0f} ms; the same as the whole map's: "
              f"{same[0]} and {same[1]}")


if __name__ == "__main__":
    main()
