"""A step-by-step trace of one exploration run: what chose each step (the tree, the global
layer's turn in place or its drive, the start's look-around), the coverage it added, the
global layer's goal, the path and the wall time, written as a Parquet table (pyarrow) and
summed per window of steps on stdout.  Ground truth (coverage) is read for evaluation only, as
``volexplore explore`` does.

    PYTHONPATH=. python tools/trace_steps.py building --steps 1750 --out b.parquet \
        [--seed 0] [--config c.toml] [--save-map-at 1450,1750] [--window 100]

The table is rewritten every 50 steps, so an interrupted run keeps what it traced; maps are
saved as ``OUT.STEP.npz`` (``GaussianTSDF.load``)."""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from volexplore.config import config_from_dict
from volexplore.errors import VolexploreError
from volexplore.explorer import Explorer
from volexplore.runner import observable_set, scene_config
from volexplore.scene import Scene
from volexplore.world import World, exploration_bounds


def trace(scene_name: str, steps: int, seed: int, out: Path, config_path: Path | None, save_at: set[int]) -> list[dict]:
    config = config_from_dict({"seed": seed, "explore": {"max_steps": steps}}, base=scene_config(scene_name, config_path))
    scene = Scene.load(scene_name)
    world = World(scene, config.seed)
    explorer = Explorer(world, config, bounds=exploration_bounds(config, world)[0])
    explorer.coverage = observable_set(scene, explorer)  # evaluation only
    agent, layer = explorer.agent, explorer.agent.global_goals
    decided = {}
    next_motion = agent.next_motion

    def traced(T_world_body):  # the decision of each step, kept for its row
        decided["decision"] = next_motion(T_world_body)
        return decided["decision"]

    agent.next_motion = traced
    rows: list[dict] = []
    clock = [time.perf_counter()]

    def write() -> None:
        pq.write_table(pa.Table.from_pylist(rows), out)

    def on_step(rec, plan, depth) -> None:
        if rec.step == 0:
            return
        primitive = decided["decision"].primitive
        if plan is None:
            kind = "look-around"
        elif not rec.frontier_step:
            kind = "tree"
        else:
            kind = "global turn" if primitive.length == 0.0 else "global drive"
        goal = layer.goal.target if rec.frontier_step and layer is not None else None
        x, y, z = rec.T_world_body[:3, 3]  # world from body: the robot's position
        now = time.perf_counter()
        rows.append({"step": rec.step, "kind": kind, "coverage": rec.coverage, "seen_cells": rec.seen_cells,
                     "tsdf_cells": rec.tsdf_cells, "x": float(x), "y": float(y), "z": float(z),
                     "path_length_m": rec.path_length_m, "best_value": rec.best_value, "wall_s": now - clock[0],
                     "given_up": len(layer.given_up) if layer is not None else 0,
                     "goal_cells": 0 if goal is None else len(goal),
                     "goal_centre": None if goal is None or not len(goal) else goal.mean(axis=0).tolist()})
        clock[0] = now
        if rec.step in save_at:
            agent.tsdf.save(out.with_suffix(f".{rec.step}.npz"))
        if rec.step % 50 == 0:
            write()

    explorer.run(on_step)
    write()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True, help="the trace, a Parquet file")
    ap.add_argument("--config", type=Path, help="TOML over the scene's own configuration")
    ap.add_argument("--save-map-at", default="", help="steps at which to save the map, comma-separated")
    ap.add_argument("--window", type=int, default=100, help="steps per line of the summary")
    args = ap.parse_args()
    if args.steps < 1 or args.window < 1:
        ap.error(f"--steps and --window must be at least 1, got {args.steps} and {args.window}")
    try:
        save_at = {int(s) for s in args.save_map_at.split(",") if s}
    except ValueError:
        ap.error(f"--save-map-at must be comma-separated step numbers, got {args.save_map_at!r}")
    try:
        rows = trace(args.scene, args.steps, args.seed, args.out, args.config, save_at)
    except VolexploreError as error:  # bad input: one line naming it
        sys.exit(f"trace_steps.py: error: {error}")
    before = {"coverage": 0.0, "path_length_m": 0.0}
    for first in range(0, len(rows), args.window):
        part = rows[first:first + args.window]
        counts, gains, prev = Counter(), Counter(), before["coverage"]
        for r in part:
            counts[r["kind"]] += 1
            gains[r["kind"]] += r["coverage"] - prev
            prev = r["coverage"]
        last = part[-1]
        print(f"steps {part[0]['step']:5d}-{last['step']:5d}  coverage {last['coverage'] * 100:5.1f} %  "
              f"path {last['path_length_m'] - before['path_length_m']:5.1f} m  "
              f"wall {sum(r['wall_s'] for r in part):5.0f} s  "
              + "  ".join(f"{k} {counts[k]} (+{gains[k] * 100:.2f} pts)" for k in sorted(counts)))
        before = last


if __name__ == "__main__":
    main()
