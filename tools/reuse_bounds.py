"""How much of a replan could reuse the previous plan's predictions? (Issue 12, section 1:
"where a replan can reuse the previous plan's predictions, the subtree under the executed
first step, reuse what is still exact": the measurement that sizes it.)

Each scene is explored as in ``tools/bench_planning.py``.  At every tree plan the script
finds the previous plan's node where the robot now stands (the executed first step; none
where the global layer drove the robot elsewhere) and counts the nodes of the new tree
that sit at a pose of that node's subtree: their views were predicted one step ago.  Such
a prediction is still exact only if nothing it read has changed since: the upper limit
counted here asks only that no block holding one of its measured voxels has changed (the
blocks its rays marched through before their returns also matter, so the true count is
lower still).

    .venv/bin/python tools/reuse_bounds.py [--warmup 20] [--steps 30]
"""

from __future__ import annotations

import argparse

import numpy as np

from volexplore.kernels.voxels import pack_voxel_keys, unpack_voxel_keys
from volexplore.runner import explore_planned


def snapshot(tsdf) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The map's blocks (packed coordinates, sorted) and a copy of their voxels."""
    v = tsdf.view()
    where = np.argwhere(v.table >= 0)
    slots = v.table[tuple(where.T)]
    keys = pack_voxel_keys(where + v.key_origin)  # block coordinates, packed as voxel keys are
    order = np.argsort(keys)
    r3 = v.block_resolution ** 3
    return keys[order], tuple(a.reshape(-1, r3)[slots[order]].copy() for a in (v.mean, v.precision, v.state))


def changed_blocks(before, after) -> np.ndarray:
    """Packed coordinates of the blocks that are new in ``after`` or whose voxels differ."""
    keys_b, data_b = before
    keys_a, data_a = after
    pos = np.searchsorted(keys_b, keys_a)
    pos = np.minimum(pos, len(keys_b) - 1) if len(keys_b) else pos
    known = (pos < len(keys_b)) & (keys_b[pos] == keys_a) if len(keys_b) else np.zeros(len(keys_a), bool)
    differ = ~known
    for b, a in zip(data_b, data_a):
        differ[known] |= np.any(b[pos[known]] != a[known], axis=1)
    return keys_a[differ]


def pose_key(T: np.ndarray) -> tuple:
    return tuple(np.round(np.asarray(T)[:3, :4].ravel(), 6))


def subtree(parent: np.ndarray, top: int) -> np.ndarray:
    """``top`` and its descendants (parents come before their children)."""
    inside = np.zeros(len(parent), dtype=bool)
    inside[top] = True
    for k in range(top + 1, len(parent)):
        inside[k] = inside[parent[k]]
    return np.flatnonzero(inside)


def measure(name: str, warmup: int, steps: int) -> dict:
    views: list = []  # the views predicted since the last plan, in node order
    state = {"previous": None, "snapshot": None}
    rows = []

    def hook(explorer):
        agent = explorer.agent
        res = agent.tsdf.block_resolution
        predict, plan = agent.predictor.predict, agent.planner.plan

        def predict_and_keep(poses, path=None, into=None):
            out = predict(poses, path, into)
            for v in range(len(out.offsets) - 1):
                voxels = unpack_voxel_keys(out.keys[out.offsets[v]:out.offsets[v + 1]])
                views.append(np.unique(pack_voxel_keys(np.floor_divide(voxels, res))))
            return out

        def plan_and_count(T_world_body):
            views.clear()
            now = snapshot(agent.tsdf)
            result = plan(T_world_body)
            node_blocks = [np.zeros(0, np.int64)] + list(views)
            assert len(node_blocks) == result.num_nodes, "every node's view is predicted once per plan"
            previous = state["previous"]
            matched = reusable = 0
            if previous is not None:
                old_plan, old_blocks = previous
                changed = changed_blocks(state["snapshot"], now)
                here = pose_key(T_world_body)
                tops = [k for k in np.flatnonzero(old_plan.parent == 0) if pose_key(old_plan.node_poses[k]) == here]
                if tops:  # the robot executed the old tree's first step to node tops[0]
                    old = {pose_key(old_plan.node_poses[k]): k for k in subtree(old_plan.parent, tops[0])}
                    for k in range(1, result.num_nodes):
                        j = old.get(pose_key(result.node_poses[k]))
                        if j is not None and j != tops[0]:
                            matched += 1
                            reusable += not np.isin(old_blocks[j], changed).any()
            rows.append((result.num_nodes - 1, matched, reusable))
            state["previous"], state["snapshot"] = (result, node_blocks), now
            return result

        agent.predictor.predict = predict_and_keep
        agent.planner.plan = plan_and_count

    counted = []  # one flag per plan, as rows has one row per plan
    explore_planned(name, warmup, steps, lambda plan, c: counted.append(c), setup=hook)
    assert len(counted) == len(rows), "one tree plan per planned step"
    r = np.array([row for row, c in zip(rows, counted) if c], dtype=np.float64)
    return {"scene": name, "plans": len(r), "nodes": float(np.median(r[:, 0])),
            "matched": r[:, 1].sum() / r[:, 0].sum(), "reusable": r[:, 2].sum() / r[:, 0].sum()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--warmup", type=int, default=20, help="planned steps before counting")
    parser.add_argument("--steps", type=int, default=30, help="tree plans counted")
    args = parser.parse_args()
    print("share of the new trees' nodes (summed over the plans) that sit at a pose of the executed subtree, "
          "and of those with no measured block changed since")
    print(f"{'scene':>8} {'plans':>5} {'nodes':>6} {'at a subtree pose':>18} {'and unchanged':>14}")
    for name in ("intel", "office"):
        m = measure(name, args.warmup, args.steps)
        print(f"{m['scene']:>8} {m['plans']:5d} {m['nodes']:6.0f} {100 * m['matched']:17.1f}% {100 * m['reusable']:13.1f}%")


if __name__ == "__main__":
    main()
