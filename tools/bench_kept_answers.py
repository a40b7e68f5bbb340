"""The answers about the whole map that a run keeps between its steps, against asking the
whole map: the global layer's collision rule at every cell of the wavefront grid
(`WavefrontGrid.free_centres`) and its frontier voxels (`GaussianTSDF.frontiers`), the map
statistics of Fig. 5 (`GaussianTSDF.statistics`, eq. 20) and the coverage
(`ObservableSet.observed_mask`), on a map that a run saved, after a few more views.

    .venv/bin/python tools/bench_kept_answers.py MAP.npz SUMMARY.json [--scene building]

``MAP.npz`` and ``SUMMARY.json`` come from `volexplore explore SCENE --save-map MAP.npz
--summary SUMMARY.json` (its bounds and trajectory).  Prints the whole-map times, then,
after integrating the run's last 1, 5 and 25 poses again (noisy 640 x 480 views), the kept
answers' times and whether they equal the whole map's.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

import numpy as np

import volexplore as vx
from volexplore.coverage import ObservableSet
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
    start = sensors[0] @ np.linalg.inv(T_BODY_CAMERA)  # world from body, the run's first pose
    observable = ObservableSet.compute(scene, start_xyz=start[:3, 3], robot_radius=0.2, max_range=4.5,
                                       voxel_size=tsdf.voxel_size, bounds=(lo, hi), seed=0)
    whole = _timed(lambda: grid.free_centres(body), lambda: tsdf.frontiers(lo, hi), tsdf.statistics,
                   lambda: observable.observed_mask(tsdf))
    print(f"{args.map}: {tsdf.num_blocks} blocks, grid {'x'.join(map(str, grid.shape))}, "
          f"{observable.num_observable} observable surface points; whole map: collision grid {whole[0]:.0f} ms, "
          f"frontiers {whole[1]:.0f} ms, statistics {whole[2]:.0f} ms, coverage {whole[3]:.0f} ms")
    rng = np.random.default_rng(0)
    for k in (1, 5, 25):
        version = predictor.map_version
        for T in sensors[-k:]:
            tsdf.integrate(scene.render_depth(camera, T, rng=rng), camera, T)
        predictor.refresh()
        answers = {}
        kept = _timed(lambda: answers.setdefault("grid", grid.free_centres(body)),
                      lambda: answers.setdefault("frontiers", tsdf.frontiers(lo, hi)),
                      lambda: answers.setdefault("statistics", tsdf.statistics()),
                      lambda: answers.setdefault("coverage", observable.observed_mask(tsdf)))
        # the whole map's answers: a new grid, a rescan, and copies that keep nothing yet
        same = (np.array_equal(answers["grid"], WavefrontGrid(predictor, 0.2, 0.2, planar=False).free_centres(body)),
                np.array_equal(answers["frontiers"], tsdf.frontiers(lo, hi, rescan=True)),
                answers["statistics"] == _copy(tsdf, GaussianTSDF).statistics(),
                np.array_equal(answers["coverage"], _copy(observable, ObservableSet).observed_mask(tsdf)))
        print(f"  after {k} more views ({len(tsdf.changed_blocks(version))} blocks changed): kept grid {kept[0]:.0f} ms, "
              f"frontiers {kept[1]:.0f} ms, statistics {kept[2]:.0f} ms, coverage {kept[3]:.0f} ms; "
              f"the same as the whole map's: {', '.join(map(str, same))}")


def _timed(*calls) -> list[float]:
    """Milliseconds each call took."""
    out = []
    for call in calls:
        t0 = time.perf_counter()
        call()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def _copy(thing, cls):
    """``thing`` (a map or an observable set) written and read again: a copy that keeps no answer."""
    with tempfile.TemporaryDirectory() as tmp:
        return cls.load(thing.save(f"{tmp}/copy.npz"))

if __name__ == "__main__":
    main()
