"""What the path recursion after eq. (21) changes (issue 12, section 3): each scene is
explored with its default settings, and at every counted planning step the tree is
planned twice from the same map and pose, with ``planner.path_recursion`` off (every
view's depths from the map alone) and on (a view's depths of eq. (13) weigh the voxels
with the precisions its path's earlier views predict, eq. 14).  It prints how often the
two choose the same first primitive, how far apart their best values are, and the median
plan times, paired (the same trees, the order of the two alternated).

    .venv/bin/python tools/path_recursion.py [--warmup 20] [--steps 20] [--scenes intel,office,furnished]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import statistics

from volexplore.runner import explore_planned


def compare(name: str, warmup: int, steps: int) -> dict:
    rows = []
    planners = {}

    def twins(explorer):
        planners["explorer"] = explorer
        for recursion in (False, True):
            twin = copy.copy(explorer.agent.planner)
            twin.config = dataclasses.replace(twin.config, path_recursion=recursion)
            planners[recursion] = twin

    def on_plan(plan, counted):
        if not counted:
            return
        pose = planners["explorer"].T_world_body
        order = (False, True) if len(rows) % 2 == 0 else (True, False)
        plans = {recursion: planners[recursion].plan(pose) for recursion in order}
        off, on = plans[False], plans[True]
        rows.append({"same_first": off.first_step == on.first_step, "off_ms": 1000 * off.plan_time_s,
                     "on_ms": 1000 * on.plan_time_s, "nodes": off.num_nodes,
                     "value_change": abs(on.best_value - off.best_value) / max(off.best_value, 1e-12)})

    explore_planned(name, warmup, steps, on_plan, setup=twins)
    return {"scene": name, "steps": len(rows), "same_first": sum(r["same_first"] for r in rows) / len(rows),
            "value_change": statistics.median(r["value_change"] for r in rows),
            "max_value_change": max(r["value_change"] for r in rows),
            "nodes": statistics.median(r["nodes"] for r in rows),
            "off_ms": statistics.median(r["off_ms"] for r in rows),
            "on_ms": statistics.median(r["on_ms"] for r in rows)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warmup", type=int, default=20, help="planned steps before counting")
    parser.add_argument("--steps", type=int, default=20, help="planned steps compared")
    parser.add_argument("--scenes", default="intel,office,furnished", help="builtin scenes, comma-separated")
    args = parser.parse_args()
    print(f"{'scene':>10} {'steps':>5} {'tree nodes':>10} {'same first step':>15} {'best value change':>17} "
          f"{'largest':>8} {'plan ms, off':>12} {'plan ms, on':>11} {'on / off':>8}")
    for name in args.scenes.split(","):
        r = compare(name, args.warmup, args.steps)
        print(f"{r['scene']:>10} {r['steps']:5d} {r['nodes']:10.0f} {100 * r['same_first']:14.1f}% "
              f"{100 * r['value_change']:16.3f}% {100 * r['max_value_change']:7.2f}% {r['off_ms']:12.1f} "
              f"{r['on_ms']:11.1f} {r['on_ms'] / r['off_ms']:8.2f}")


if __name__ == "__main__":
    main()
