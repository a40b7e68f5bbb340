"""Planning speed: median planning step time, tree size, the nodes expanded and those whose
views were predicted, the nodes whose path values branch-and-bound skipped, and predicted
voxel measurements per second, for the 2D Intel
map and for 3D on the office; then where a step's time goes (the share of each stage:
the tree's expansion with the collision rule, depth prediction, band measurements, path
values).

Each scene is first explored for a number of steps (so that the map is a real,
partial one), then the planner's own timings are collected over the next steps.

    .venv/bin/python tools/bench_planning.py [--warmup 40] [--steps 20]

For scale: FPGA accelerators of fast occupancy mutual information reach about
2.6e7 cell evaluations per second.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from volexplore.runner import explore_planned


def bench(name: str, warmup: int, steps: int, overrides: dict | None = None) -> dict:
    plans = []
    explorer = explore_planned(name, warmup, steps, lambda plan, counted: counted and plans.append(plan), overrides)
    return {
        "scene": name,
        "mode": "2D" if explorer.planar else "3D",
        "steps": len(plans),
        "median_plan_ms": 1000 * statistics.median(p.plan_time_s for p in plans),
        "median_nodes": statistics.median(p.num_nodes for p in plans),
        "median_expanded": statistics.median(p.expanded for p in plans),
        "median_predicted": statistics.median(p.predicted for p in plans),
        # every node's view is predicted; branch-and-bound skips only the values of some
        "median_pruned": statistics.median(p.num_pruned for p in plans),
        "median_horizon": statistics.median(p.horizon for p in plans),
        "meas_per_s": sum(p.num_measurements for p in plans) / sum(p.predict_time_s for p in plans),
        "sensor": f"{explorer.agent.predictor.rays.shape[0]} rays",
        # where a planning step's time goes: each stage's share of the summed plan times
        "shares": {stage: sum(p.stage_times_s[stage] for p in plans) / sum(p.plan_time_s for p in plans)
                   for stage in plans[0].stage_times_s},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warmup", type=int, default=40, help="exploration steps before timing")
    parser.add_argument("--steps", type=int, default=20, help="planning steps timed")
    args = parser.parse_args()
    print(f"{'scene':>8} {'mode':>4} {'steps':>5} {'median plan ms':>14} {'tree nodes':>10} {'expanded':>8} "
          f"{'predicted':>9} {'pruned':>6} "
          f"{'horizon':>7} {'predicted voxel meas/s':>22} {'planning sensor':>16}")
    results = [bench(name, args.warmup, args.steps) for name in ("intel", "office")]
    for r in results:
        print(f"{r['scene']:>8} {r['mode']:>4} {r['steps']:>5} {r['median_plan_ms']:14.1f} {r['median_nodes']:10.0f} "
              f"{r['median_expanded']:8.0f} {r['median_predicted']:9.0f} {r['median_pruned']:6.1f} {r['median_horizon']:7.0f} {r['meas_per_s']:22.3g} {r['sensor']:>16}")
    print("\nwhere a planning step's time goes (share of the summed plan times):")
    stages = list(results[0]["shares"])
    print(f"{'scene':>8} " + " ".join(f"{s:>8}" for s in stages + ["other"]))
    for r in results:
        shares = [r["shares"][s] for s in stages]
        print(f"{r['scene']:>8} " + " ".join(f"{100 * x:7.1f}%" for x in shares + [1.0 - sum(shares)]))
    print("targets (issue 12): 2D (Intel) <= 5 ms; 3D (office, 32 x 24 rays, the same or a larger tree) <= 100 ms; "
          ">= 2.5e7 predicted voxel meas/s in 3D")


if __name__ == "__main__":
    main()
