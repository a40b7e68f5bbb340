"""tools/reuse_bounds.py (issue 12): which blocks changed between two snapshots of the
map, and the subtree under a node, against hand computations."""

import runpy
from pathlib import Path

import numpy as np

TOOL = runpy.run_path(str(Path(__file__).resolve().parents[1] / "tools" / "reuse_bounds.py"))


def test_changed_blocks_are_the_new_ones_and_those_whose_voxels_differ():
    r3 = 4
    before_keys = np.array([1, 5, 9], dtype=np.int64)
    mean = np.zeros((3, r3), np.float32)
    prec = np.ones((3, r3), np.float32)
    state = np.zeros((3, r3), np.uint8)
    before = (before_keys, (mean, prec, state))
    # After: block 5's state changed in one voxel, block 7 is new, blocks 1 and 9 the same.
    after_keys = np.array([1, 5, 7, 9], dtype=np.int64)
    mean_a = np.zeros((4, r3), np.float32)
    prec_a = np.ones((4, r3), np.float32)
    state_a = np.zeros((4, r3), np.uint8)
    state_a[1, 2] = 1
    after = (after_keys, (mean_a, prec_a, state_a))
    assert list(TOOL["changed_blocks"](before, after)) == [5, 7]
    # A precision change alone counts too; nothing changed: none.
    prec_b = prec_a.copy()
    prec_b[3, 0] = 2.0
    assert list(TOOL["changed_blocks"](after, (after_keys, (mean_a, prec_b, state_a)))) == [9]
    assert len(TOOL["changed_blocks"](after, after)) == 0


def test_the_subtree_under_a_node():
    # root 0; 1 and 2 below it; 3 and 4 below 1; 5 below 3; 6 below 2.
    parent = np.array([-1, 0, 0, 1, 1, 3, 2])
    assert list(TOOL["subtree"](parent, 1)) == [1, 3, 4, 5]
    assert list(TOOL["subtree"](parent, 2)) == [2, 6]
    assert list(TOOL["subtree"](parent, 5)) == [5]


def test_packed_keys_are_the_kernels_and_unpack_back():
    """``pack_voxel_keys`` (the tool's block keys) is the kernels' ``voxel_key`` for arrays,
    negative indices included, and ``unpack_voxel_keys`` inverts it."""
    from volexplore.kernels.voxels import pack_voxel_keys, unpack_voxel_keys, voxel_key

    idx = np.array([[0, 0, 0], [-3, 7, 12], [1000, -1000, 5], [-(1 << 19), 1 << 19, -1]], dtype=np.int64)
    keys = pack_voxel_keys(idx)
    assert list(keys) == [voxel_key(*map(int, row)) for row in idx]
    np.testing.assert_array_equal(unpack_voxel_keys(keys), idx)
