"""tools/prune_bounds.py (issue 12): the count of nodes a bound would spare, against a hand
computation on a small tree."""

import runpy
from pathlib import Path

import numpy as np

TOOL = runpy.run_path(str(Path(__file__).resolve().parents[1] / "tools" / "prune_bounds.py"))


def test_the_spared_nodes_follow_the_skip_rule_by_hand():
    # root 0; 1 (gain 10) and 2 (gain 1) below it; 3 (gain 5) below 1, 4 (gain 2) below 2.
    # Path values (eq. 22, no shared voxels): 10, 1, 15, 3; the best path ends at 3 (15 nats).
    parent = np.array([-1, 0, 0, 1, 2])
    gain = np.array([0.0, 10.0, 1.0, 5.0, 2.0])
    values = np.array([0.0, 10.0, 1.0, 15.0, 3.0])
    spared = TOOL["spared"]
    assert list(TOOL["levels"](parent)) == [0, 1, 1, 2, 2]
    # Level-wise: the best gain of level 2 is 5.  Node 1: 10 + 5 is not below 15 (the best
    # path is never skipped); node 2: 1 + 5 < 15 spares node 4.
    assert spared(parent, values, gain, 15.0) == 1
    # Per subtree: node 2's own subtree bound is 2; 1 + 2 < 15 spares node 4 too.
    assert spared(parent, values, gain, 15.0, per_subtree=True) == 1
    # With a larger best, node 1's subtree goes as well (10 + 5 < 16).
    assert spared(parent, values, gain, 16.0) == 2
    # A cap of 100 per view spares nothing.
    assert spared(parent, values, np.full(5, 100.0), 15.0) == 0
