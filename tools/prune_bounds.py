"""How many tree nodes could an admissible bound computed before prediction spare?
(Issue 12, "prune before predicting": the measurement that sizes it.)

The planner's branch-and-bound (eq. 22, :func:`volexplore.kernels.prediction.tree_values`)
skips a node's subtree when its path value plus, for each level below, the largest
standalone gain of that level cannot beat the best path found.  It needs every node's
gain, so every view is predicted first.  Here each scene is explored as in
``tools/bench_planning.py``; for the trees of the timed steps the script counts the nodes
below a skip, in the most favourable case (the final best path known before the search
starts), with two per-node bounds:

- **exact**: each view's standalone gain (the prediction itself, the bound used today);
- **exact, per subtree**: the largest sum of standalone gains along a path below the node
  (the tightest bound that standalone gains give: information is submodular along a path);
- **count cap**: the same cap for every view, the number of rays times the most band
  measurements per ray times the most information one measurement gives,
  1/2 log1p(sigma^2 p).  Both factors are the largest seen in the run (the average per ray
  of a view, the largest single measurement), so the cap is *smaller* than any count bound
  that holds before prediction: what it spares is an upper limit for such bounds.

    .venv/bin/python tools/prune_bounds.py [--warmup 20] [--steps 30]
"""

from __future__ import annotations

import argparse

import numpy as np

from volexplore.runner import explore_planned


def levels(parent: np.ndarray) -> np.ndarray:
    """Each node's depth in the tree (the root's 0); parents come before their children."""
    level = np.zeros(len(parent), dtype=np.int64)
    for k in range(1, len(parent)):
        level[k] = level[parent[k]] + 1
    return level


def spared(parent: np.ndarray, values: np.ndarray, bound: np.ndarray, best: float,
           per_subtree: bool = False) -> int:
    """Nodes below a node ``a`` with ``values[a] + sum over the levels below of the largest
    ``bound`` there < best`` (the skip rule of ``tree_values``, with the final ``best`` known
    and strict, so that the best path itself is never skipped; ties are not counted);
    ``per_subtree``: the largest sum of ``bound`` along a path below ``a`` instead."""
    level = levels(parent)
    if per_subtree:
        remaining = np.zeros(len(parent))
        for k in range(len(parent) - 1, 0, -1):  # children come after their parents
            remaining[parent[k]] = max(remaining[parent[k]], bound[k] + remaining[k])
        cut = values + remaining < best
    else:
        depth = int(level.max())
        level_best = np.zeros(depth + 2)
        np.maximum.at(level_best, level[1:], bound[1:])
        below_level = np.zeros(depth + 2)
        for lv in range(depth - 1, -1, -1):
            below_level[lv] = below_level[lv + 1] + level_best[lv + 1]
        cut = values + below_level[level] < best
    cut[0] = False  # the root's subtree is the whole tree
    below = np.zeros(len(parent), dtype=bool)
    for k in range(1, len(parent)):
        below[k] = below[parent[k]] or cut[parent[k]]
    return int(below.sum())


def measure(name: str, warmup: int, steps: int) -> dict:
    gains: list[np.ndarray] = []  # the standalone gains of the views predicted since the last plan
    largest = {"per_ray": 0.0, "one": 0.0}
    trees = []

    def keep_gains(explorer):
        predictor = explorer.agent.predictor
        predict = predictor.predict

        def predict_and_keep(poses, path=None, into=None):
            views = predict(poses, path, into)
            gains.append(views.gain)
            counts = np.diff(views.offsets)
            if len(counts):
                largest["per_ray"] = max(largest["per_ray"], float(counts.max()) / len(predictor.rays))
            if views.num_measurements:
                largest["one"] = max(largest["one"],
                                     float(np.max(0.5 * np.log1p(views.prior_var * views.meas_precision))))
            return views

        predictor.predict = predict_and_keep

    def on_plan(plan, counted):
        if counted:
            trees.append((plan.parent, plan.values, np.concatenate([[0.0]] + gains)))
        gains.clear()

    # Branch-and-bound off: every node's path value, the same plans (it is exact).
    explorer = explore_planned(name, warmup, steps, on_plan, {"planner": {"branch_and_bound": False}},
                               setup=keep_gains)
    rays = len(explorer.agent.predictor.rays)
    cap = rays * largest["per_ray"] * largest["one"]
    rows = []
    for parent, values, gain in trees:
        assert len(gain) == len(parent), "every node's view is predicted once per plan"
        best = float(np.max(values[1:]))
        rows.append((len(parent) - 1, spared(parent, values, gain, best),
                     spared(parent, values, np.full(len(parent), cap), best), float(gain[1:].max()),
                     spared(parent, values, gain, best, per_subtree=True)))
    r = np.array(rows, dtype=np.float64)
    return {"scene": name, "rays": rays, "per_ray": largest["per_ray"], "one": largest["one"], "cap": cap,
            "nodes": float(np.median(r[:, 0])), "exact": r[:, 1].sum() / r[:, 0].sum(),
            "capped": r[:, 2].sum() / r[:, 0].sum(), "best_gain": float(np.median(r[:, 3])),
            "subtree": r[:, 4].sum() / r[:, 0].sum()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warmup", type=int, default=20, help="planned steps before counting")
    parser.add_argument("--steps", type=int, default=30, help="planned steps whose trees are counted")
    args = parser.parse_args()
    print(f"{'scene':>8} {'rays':>5} {'meas/ray':>8} {'nats/meas':>9} {'cap nats':>9} {'best view':>9} "
          f"{'cap/best':>8} {'nodes':>6} {'spared exact':>12} {'per subtree':>11} {'spared cap':>10}")
    for name in ("intel", "office"):
        m = measure(name, args.warmup, args.steps)
        print(f"{m['scene']:>8} {m['rays']:5d} {m['per_ray']:8.1f} {m['one']:9.2f} {m['cap']:9.0f} "
              f"{m['best_gain']:9.0f} {m['cap'] / m['best_gain']:8.1f} {m['nodes']:6.0f} "
              f"{100 * m['exact']:11.1f}% {100 * m['subtree']:10.1f}% {100 * m['capped']:9.1f}%")


if __name__ == "__main__":
    main()
