"""Voxel states, packed voxel keys and map look-ups: the one place the map's layout
is spelled out, used by the map (:mod:`volexplore.tsdf`), the prediction and the map
queries (collision, frontiers, the coverage's near-surface test).

Layout (Open3D's voxel block grid): a block of ``res^3`` voxels per buffer slot; the flat
index of voxel ``(x, y, z)`` in its block is ``slot * res^3 + z * res^2 + y * res + x``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

# Voxel states (GaussianTSDF's VoxelState): never observed, seen free (beyond trunc_pos in
# front of every surface seen through it), holding a TSDF estimate (eq. 6-11).
UNKNOWN = np.uint8(0)
SEEN_FREE = np.uint8(1)
TSDF = np.uint8(2)

KEY_OFFSET = 1 << 20  # voxel indices are packed into one int64 key, 21 bits per axis


@njit(cache=True, inline="always", error_model="numpy")
def voxel_key(ix, iy, iz):
    return ((ix + KEY_OFFSET) << 42) | ((iy + KEY_OFFSET) << 21) | (iz + KEY_OFFSET)


def pack_voxel_keys(indices: np.ndarray) -> np.ndarray:
    """The packed keys (N,) int64 of voxel (or block) indices (N, 3): :func:`voxel_key` for arrays."""
    c = np.asarray(indices, dtype=np.int64) + KEY_OFFSET
    return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]


def unpack_voxel_keys(keys: np.ndarray) -> np.ndarray:
    """The voxel indices (N, 3) int64 of packed keys (:func:`voxel_key`)."""
    keys = np.asarray(keys, dtype=np.int64)
    mask = (1 << 21) - 1
    return np.stack([(keys >> 42) & mask, (keys >> 21) & mask, keys & mask], axis=1) - KEY_OFFSET


#: The six face neighbours of a voxel (or a block, or a wavefront cell), in index steps.
FACE_STEPS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64)


def unique_keys(keys: np.ndarray) -> np.ndarray:
    """The distinct values of a 1-D int64 array of packed keys, sorted: ``np.unique``'s
    answer by a sort (numpy 2.4's ``np.unique`` hashes plain integer arrays, 1.2 s against
    0.02 s for 700 000 keys on this class of host)."""
    keys = np.sort(np.asarray(keys, dtype=np.int64))
    return keys[np.concatenate(([True], keys[1:] != keys[:-1]))] if len(keys) else keys


def unique_indices(indices: np.ndarray) -> np.ndarray:
    """The distinct rows of voxel (or block) indices (N, 3), sorted by x, then y, then z:
    ``np.unique(indices, axis=0)``'s answer through the packed keys (:func:`unique_keys`)."""
    return unpack_voxel_keys(unique_keys(pack_voxel_keys(indices)))


@njit(cache=True, inline="always", error_model="numpy")
def block_shift(res):
    """log2 of the (power-of-two) block resolution."""
    k = 0
    while (1 << k) < res:
        k += 1
    return k


class MapView(NamedTuple):
    """A read-only snapshot of the map, as every kernel reads it: a dense table from block
    coordinates to buffer slots over the allocated blocks' bounding box, and the flat voxel
    buffers (the layout above).  Kernels take it whole (``view``) and unpack what they use."""

    key_origin: np.ndarray  #: (3,) int64: block coordinates of ``table[0, 0, 0]``
    table: np.ndarray  #: (nx, ny, nz) int64: buffer slot, or -1 where no block exists
    block_free: np.ndarray  #: (capacity,) bool: every voxel of the slot's block is seen free
    mean: np.ndarray  #: (capacity * res^3,) float32: the SDF means mu (eq. 10)
    precision: np.ndarray  #: (capacity * res^3,) float32: the precisions 1 / sigma^2 (eq. 11)
    state: np.ndarray  #: (capacity * res^3,) uint8: UNKNOWN, SEEN_FREE or TSDF
    block_resolution: int  #: voxels per block edge (a power of two)
    voxel_size: float  #: m


class Region(NamedTuple):
    """Where the planner looks (world frame): the exploration bounds, the 2D slice's layer
    height (NaN in 3D), and the box of blocks that covers the bounds (block coordinates
    ``block_lo + [0, block_n)``)."""

    lo: np.ndarray  #: (3,) float64, m
    hi: np.ndarray  #: (3,) float64, m
    layer_z: float  #: the slice's voxel layer, m; NaN: 3D
    block_lo: np.ndarray  #: (3,) int64
    block_n: np.ndarray  #: (3,) int64


@njit(cache=True, inline="always", error_model="numpy")
def block_slot(view, ix, iy, iz):
    """Buffer slot of the block holding voxel (ix, iy, iz) of ``view``, or -1 where it does not exist."""
    table, key_origin = view.table, view.key_origin
    sh = block_shift(view.block_resolution)
    tx = (ix >> sh) - key_origin[0]  # arithmetic shift: floor division by res
    ty = (iy >> sh) - key_origin[1]
    tz = (iz >> sh) - key_origin[2]
    if tx < 0 or ty < 0 or tz < 0 or tx >= table.shape[0] or ty >= table.shape[1] or tz >= table.shape[2]:
        return -1
    return table[tx, ty, tz]


@njit(cache=True, inline="always", error_model="numpy")
def lookup(view, ix, iy, iz):
    """Flat buffer index of voxel (ix, iy, iz) of ``view``, or -1 where its block does not exist."""
    buf = block_slot(view, ix, iy, iz)
    if buf < 0:
        return -1
    res = view.block_resolution
    m = res - 1
    return ((buf * res + (iz & m)) * res + (iy & m)) * res + (ix & m)


@njit(cache=True, inline="always", error_model="numpy")
def in_bounds(lo, hi, x, y, z):
    return lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]


#: eight seen-free voxel states read as one 64-bit word
_EIGHT_SEEN_FREE = np.uint64(int(SEEN_FREE) * 0x0101010101010101)


@njit(cache=True, error_model="numpy")
def blocks_seen_free(words, buf, block_words):
    """Whether every voxel of each block is seen free (the depth prediction skips such
    blocks, :class:`MapView`'s ``block_free``): ``words`` the voxel states in buffer order
    read eight at a time (uint64; ``block_words`` a block), ``buf`` (M,) the blocks'
    buffer indices; one bool per buffer slot, False where no block is.  A block's scan
    stops at its first word with a voxel that is not seen free."""
    out = np.zeros(words.shape[0] // block_words, dtype=np.bool_)
    for i in range(buf.shape[0]):
        b = buf[i]
        free = True
        for w in range(b * block_words, (b + 1) * block_words):
            if words[w] != _EIGHT_SEEN_FREE:
                free = False
                break
        out[b] = free
    return out
