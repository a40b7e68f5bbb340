"""Mutual information (Sec. IV, eq. 15-22) against brute-force recursions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from volexplore.kernels import prediction as P
from volexplore.kernels.voxels import voxel_key
from volexplore.information import (gaussian_entropy, path_information, posterior_variance,
                                    step_information)


def recursive_path_information(prior_var, zeta2s):
    """Eq. (21) summed over t, with sigma_t^2 from eq. (14) at every step."""
    total, var = 0.0, prior_var
    for z2 in zeta2s:
        total += 0.5 * np.log((var + z2) / z2)
        var = 1.0 / (1.0 / var + 1.0 / z2)
    return total


@given(st.floats(1e-8, 10.0), st.lists(st.floats(1e-8, 1.0), min_size=1, max_size=8))
@settings(max_examples=200, deadline=None)
def test_closed_form_equals_recursion(prior_var, zeta2s):
    assert path_information(prior_var, zeta2s) == pytest.approx(recursive_path_information(prior_var, zeta2s),
                                                                rel=1e-9, abs=1e-12)


def test_information_is_entropy_difference():
    """Eq. (19)-(21): I = H(prior) - H(posterior)."""
    prior, z2 = 0.3, 0.02
    post = posterior_variance(prior, z2)
    assert step_information(prior, z2) == pytest.approx(gaussian_entropy(prior) - gaussian_entropy(post))


def random_tree(rng, n_nodes, branching=3):
    parent = [-1]
    level = [0]
    for n in range(1, n_nodes):
        p = int(rng.integers(0, max(1, n // branching + 1)))
        parent.append(p)
        level.append(level[p] + 1)
    return np.array(parent), np.array(level)


def brute_force_values(parent, level, meas_sets, prior_of):
    """V of every node: eq. (22) over the path from the root, by explicit recursion per voxel."""
    values = np.zeros(len(parent))
    for n in range(1, len(parent)):
        path = []
        m = n
        while m > 0:
            path.append(m)
            m = parent[m]
        per_voxel = {}
        for node in reversed(path):
            for key, p in meas_sets[node]:
                per_voxel.setdefault(key, []).append(1.0 / p)
        values[n] = sum(recursive_path_information(prior_of[k], z2s) for k, z2s in per_voxel.items())
    return values


def tree_arrays(parent):
    n = len(parent)
    first_child = np.full(n, -1, dtype=np.int64)
    next_sibling = np.full(n, -1, dtype=np.int64)
    for node in range(n - 1, 0, -1):
        next_sibling[node] = first_child[parent[node]]
        first_child[parent[node]] = node
    return first_child, next_sibling


@pytest.mark.parametrize("seed", range(12))
def test_tree_values_match_brute_force_and_bnb_finds_the_same_best(seed):
    rng = np.random.default_rng(seed)
    parent, level = random_tree(rng, int(rng.integers(5, 60)))
    n_voxels = 40
    prior_of = rng.uniform(1e-4, 1.0, n_voxels)
    meas_sets = [[]]
    for _ in range(1, len(parent)):
        keys = rng.choice(n_voxels, size=int(rng.integers(0, 12)), replace=False)
        meas_sets.append([(int(k), float(rng.uniform(1.0, 1e4))) for k in keys])
    offsets = np.zeros(len(parent) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(m) for m in meas_sets])
    keys = np.array([k for m in meas_sets for k, _ in m], dtype=np.int64)
    meas = np.array([p for m in meas_sets for _, p in m], dtype=np.float64)
    prior = prior_of[keys] if len(keys) else np.zeros(0)
    gain = np.array([sum(0.5 * np.log1p(prior_of[k] * p) for k, p in m) for m in meas_sets])
    first_child, next_sibling = tree_arrays(parent)
    expected = brute_force_values(parent, level, meas_sets, prior_of)
    values, best, visited = P.tree_values(parent, first_child, next_sibling, level, offsets, keys, prior,
                                          meas, gain, int(level.max()), False, 8)
    assert visited == len(parent) - 1
    np.testing.assert_allclose(values, expected, rtol=1e-9, atol=1e-12)
    values_bb, best_bb, visited_bb = P.tree_values(parent, first_child, next_sibling, level, offsets, keys,
                                                   prior, meas, gain, int(level.max()), True, 8)
    assert best_bb == best
    assert values_bb[best_bb] == values[best]
    assert visited_bb <= visited


def test_accumulator_cells_are_one_per_voxel_across_many_blocks():
    """tree_values indexes its accumulators by _accumulator_cells: equal keys must share a
    cell and different keys never may, also when the block hash has to grow."""
    rng = np.random.default_rng(5)
    vox = rng.integers(-400, 400, size=(20000, 3))
    vox = np.concatenate([vox, vox[rng.integers(0, len(vox), 5000)]])  # repeats
    keys = np.array([voxel_key(*v) for v in vox], dtype=np.int64)
    cell = P._accumulator_cells(keys, 8)
    _, key_id = np.unique(keys, return_inverse=True)
    _, cell_id = np.unique(cell, return_inverse=True)
    assert len(np.unique(keys)) == len(np.unique(cell))
    pairs = np.unique(np.stack([key_id.ravel(), cell_id.ravel()], 1), axis=0)
    assert len(pairs) == len(np.unique(keys))  # a bijection between keys and cells
    blocks = len(np.unique(np.floor_divide(vox, 8), axis=0))
    assert blocks > 600 and cell.max() < blocks * 8 ** 3


@pytest.mark.parametrize("spread", [3, 40, 400])
def test_accumulator_cells_number_the_blocks_as_they_first_appear(spread):
    """A block's id is its rank among the blocks in order of first appearance, and a voxel's
    cell that id times 512 plus its offset in the block (x fastest): measurements come view
    by view and block by block, here in runs of one block, blocks repeating from view to view
    and many sharing their z and y, whose low bits alone a poor hash would look at."""
    rng = np.random.default_rng(spread)
    block = rng.integers(-spread, spread, size=(400, 3))
    block[:200, 1:] = block[0, 1:]  # 200 blocks in one x row
    runs = [np.repeat(block[rng.integers(0, len(block))][None], rng.integers(1, 30), axis=0) * 8
            + rng.integers(0, 8, size=(1, 3)) for _ in range(3000)]
    vox = np.concatenate(runs)
    keys = np.array([voxel_key(*v) for v in vox], dtype=np.int64)
    blocks = np.floor_divide(vox, 8)
    _, first, inverse = np.unique(blocks, axis=0, return_index=True, return_inverse=True)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    local = vox - blocks * 8
    expected = rank[inverse.ravel()] * 512 + (local[:, 2] * 8 + local[:, 1]) * 8 + local[:, 0]
    np.testing.assert_array_equal(P._accumulator_cells(keys, 8), expected)
