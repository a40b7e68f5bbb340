"""Numba kernels of the planner's hot paths: measurement prediction from the map
(Sec. III-B, eq. 12-14, frontiers of Sec. V) and the path information of eq. (22)
over a tree with branch-and-bound.

The map is read through a :class:`~volexplore.kernels.voxels.MapView` (``view``: a dense
table from block coordinates to buffer slots, and the flat voxel buffers), where the planner
looks through a :class:`~volexplore.kernels.voxels.Region` (``region``: the bounds, the 2D
slice's layer, the box of blocks over the bounds), and the integration's measurement model
through a :class:`~volexplore.kernels.integration.BandModel` (``model``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .integration import (MEASURED, PINHOLE, associate, box_footprint, focal, foot_seen_free, incidence_at, project,
                          surface_normal, tapered)
from .voxels import SEEN_FREE, TSDF, UNKNOWN, block_shift, in_bounds, lookup, voxel_key

NO_RETURN = 0
SURFACE = 1
FRONTIER = 2


@njit(cache=True, error_model="numpy")
def _predict_ray(ox, oy, oz, dx, dy, dz, axz, ayz, azz, view, region, min_range, max_t, trunc_neg, path, v):
    """March one ray through the map (3D DDA).  Returns (depth, kind): the expected
    surface of eq. (12)-(13) (precision-weighted Laplace estimate over the run of
    TSDF voxels around the first zero crossing of the mean), a frontier (the first
    unseen voxel at or beyond the minimum range: a surface with mean 0, Sec. V), or no
    return.  The weights of eq. (13) are the map's precisions plus, after eq. (21), the
    predicted precisions of the earlier views of view ``v``'s path (``path``, see
    :func:`path_precision`; no earlier views: the map's alone)."""
    key_origin, table, block_free, mean, precision, state, res, vs = view
    lo, hi, layer_z = region.lo, region.hi, region.layer_z
    planar = layer_z == layer_z  # the 2D slice: rays stay in their layer
    ix = int(round(ox / vs))
    iy = int(round(oy / vs))
    iz = int(round(layer_z / vs)) if planar else int(round(oz / vs))
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    sz = 1 if dz > 0 else -1
    inf = np.inf
    tdx = vs / abs(dx) if dx != 0 else inf
    tdy = vs / abs(dy) if dy != 0 else inf
    tdz = vs / abs(dz) if dz != 0 and not planar else inf
    tmx = ((ix + 0.5 * sx) * vs - ox) / dx if dx != 0 else inf
    tmy = ((iy + 0.5 * sy) * vs - oy) / dy if dy != 0 else inf
    tmz = ((iz + 0.5 * sz) * vs - oz) / dz if dz != 0 and not planar else inf
    sh = block_shift(res)
    m = res - 1
    nx, ny, nz = table.shape
    sum_w = 0.0  # eq. (13) over the run of TSDF voxels around the crossing
    sum_wr = 0.0
    crossed = False
    z_cross = 0.0
    t = 0.0
    cur_bx = np.int64(-(1 << 40))  # the block of the previous step, and its slot
    cur_by = cur_bx
    cur_bz = cur_bx
    slot = np.int64(-1)
    while t <= max_t:
        bx = ix >> sh  # arithmetic shift: floor division by res
        by = iy >> sh
        bz = iz >> sh
        if bx != cur_bx or by != cur_by or bz != cur_bz:
            cur_bx, cur_by, cur_bz = bx, by, bz
            tx = bx - key_origin[0]
            ty = by - key_origin[1]
            tz = bz - key_origin[2]
            slot = -1
            if 0 <= tx < nx and 0 <= ty < ny and 0 <= tz < nz:
                slot = table[tx, ty, tz]
            if slot >= 0 and block_free[slot]:
                # A block seen free throughout: nothing along the ray can change inside it,
                # so jump to where the ray leaves the block.
                if crossed:
                    return sum_wr / sum_w, SURFACE
                sum_w = 0.0
                sum_wr = 0.0
                t_exit = np.inf
                if dx != 0:
                    t_exit = min(t_exit, (((ix & ~m) + (res if sx > 0 else 0) - 0.5) * vs - ox) / dx)
                if dy != 0:
                    t_exit = min(t_exit, (((iy & ~m) + (res if sy > 0 else 0) - 0.5) * vs - oy) / dy)
                if dz != 0 and not planar:
                    t_exit = min(t_exit, (((iz & ~m) + (res if sz > 0 else 0) - 0.5) * vs - oz) / dz)
                t_new = t_exit + 1e-7
                jx = int(round((ox + t_new * dx) / vs))
                jy = int(round((oy + t_new * dy) / vs))
                jz = iz if planar else int(round((oz + t_new * dz) / vs))
                if t_new > t and ((jx ^ ix) | (jy ^ iy) | (jz ^ iz)) & ~m != 0:  # left the block
                    t = t_new
                    ix, iy, iz = jx, jy, jz
                    tmx = ((ix + 0.5 * sx) * vs - ox) / dx if dx != 0 else inf
                    tmy = ((iy + 0.5 * sy) * vs - oy) / dy if dy != 0 else inf
                    if not planar:
                        tmz = ((iz + 0.5 * sz) * vs - oz) / dz if dz != 0 else inf
                    continue
                # (rounding kept the ray in the block: walk it voxel by voxel)
        st = UNKNOWN
        idx = 0
        if slot >= 0:
            idx = ((slot * res + (iz & m)) * res + (iy & m)) * res + (ix & m)
            st = state[idx]
        if st == SEEN_FREE:
            # The common case, free space: it ends a crossing's run and resets the sums.
            if crossed:
                return sum_wr / sum_w, SURFACE
            sum_w = 0.0
            sum_wr = 0.0
        else:
            px = ix * vs
            py = iy * vs
            pz = iz * vs
            zi = axz * (px - ox) + ayz * (py - oy) + azz * (pz - oz)  # e3^T R^T (x_i - p)
            if st == TSDF:
                if crossed and zi > z_cross + trunc_neg:
                    return sum_wr / sum_w, SURFACE
                w = np.float64(precision[idx])
                if path[3].shape[1]:  # sigma_{t-1}^-2: the path's earlier views add theirs (eq. 14)
                    w += path_precision(path, v, voxel_key(ix, iy, iz))
                mu = np.float64(mean[idx])
                sum_w += w
                sum_wr += w * (mu + zi)  # eq. (13)
                if mu <= 0.0 and not crossed:
                    crossed = True
                    z_cross = zi
            else:
                if crossed:
                    return sum_wr / sum_w, SURFACE
                sum_w = 0.0
                sum_wr = 0.0
                # Outside the exploration bounds the ray still sees mapped surfaces (a floor
                # at the lower bound has its band below it), but unseen space there is no
                # frontier and ends the ray.
                if not in_bounds(lo, hi, px, py, pz):
                    break
                if zi >= min_range:
                    return zi, FRONTIER
                # Unseen voxels closer than the minimum range cannot return anything (the
                # sensor's blind zone): the ray looks through them.
        # Step to the next voxel along the ray.
        if tmx <= tmy and tmx <= tmz:
            t = tmx
            tmx += tdx
            ix += sx
        elif tmy <= tmz:
            t = tmy
            tmy += tdy
            iy += sy
        else:
            t = tmz
            tmz += tdz
            iz += sz
    if crossed:
        return sum_wr / sum_w, SURFACE
    return np.nan, NO_RETURN


@njit(cache=True, inline="always", error_model="numpy")
def path_precision(path, v, key):
    """The precision that the earlier views of view ``v``'s path add to voxel ``key`` (eq. 14
    summed over them).  ``path = (keys, precision, offsets, earlier)``: node ``a``'s
    measurements, sorted by key, are ``keys/precision[offsets[a]:offsets[a + 1]]``;
    ``earlier[v]`` lists the nodes of view ``v``'s path before it (-1 pads)."""
    keys, prec, offsets, earlier = path
    total = 0.0
    for i in range(earlier.shape[1]):
        a = earlier[v, i]
        if a < 0:
            break
        s, e = offsets[a], offsets[a + 1]
        j = s + np.searchsorted(keys[s:e], key)
        if j < e and keys[j] == key:
            total += prec[j]
    return total


@njit(cache=True, parallel=True, error_model="numpy")
def sort_by_key(offsets, keys, meas):
    """Each segment ``[offsets[n], offsets[n + 1])`` of ``keys``/``meas`` sorted by key
    (the layout :func:`path_precision` searches)."""
    out_keys = np.empty_like(keys)
    out_meas = np.empty_like(meas)
    for n in prange(offsets.shape[0] - 1):
        s, e = offsets[n], offsets[n + 1]
        order = np.argsort(keys[s:e])
        for i in range(e - s):
            out_keys[s + i] = keys[s + order[i]]
            out_meas[s + i] = meas[s + order[i]]
    return out_keys, out_meas


@njit(cache=True, parallel=True, error_model="numpy")
def predict_depths(kind, params, rays, poses, view, region, min_range, max_range, model, max_blocks, path):
    """Predicted depth of every ray of every view (eq. 12-13, frontiers of Sec. V), its
    incidence factor on the predicted surface, and the blocks that each view's truncation
    bands reach (other than blocks seen free throughout, where nothing can be measured).

    ``rays`` (R, 3) are the planning sensor's homogeneous rays (z = 1), ``poses``
    (P, 4, 4) world-from-sensor.  A ray with a return at depth ``d`` and incidence
    factor ``c`` can update voxels whose z-depth lies in ``[d - trunc_pos, d + trunc_neg / c]``
    (the association band of eq. 7, its negative side measured perpendicular to the
    surface as the integration does); the blocks that this segment passes through,
    inside the exploration bounds (the region's box of blocks), are listed per view as
    linear indices into that box.

    Where the map is not ``model.corrected`` (eq. (7) as printed) every factor is 1.  ``path``:
    the earlier views of each view's path and their predicted measurements (see
    :func:`path_precision`), for the recursion after eq. (21); ``earlier`` of shape (P, 0):
    every view from the map alone.

    Returns ``depth (P, R)`` (NaN = no return), ``ret_kind (P, R)``, ``factors (P, R)``,
    ``normals (P, R, 3)`` (the surface's unit normals, zero where there are none, for the
    integration's foot check), ``blocks (P, max_blocks)`` and ``num_blocks (P,)``."""
    n_views = poses.shape[0]
    n_rays = rays.shape[0]
    depth = np.full((n_views, n_rays), np.nan)
    ret_kind = np.zeros((n_views, n_rays), dtype=np.uint8)
    factors = np.ones((n_views, n_rays), dtype=np.float32)
    normals = np.zeros((n_views, n_rays, 3), dtype=np.float32)
    blocks = np.empty((n_views, max_blocks), dtype=np.int64)
    num_blocks = np.zeros(n_views, dtype=np.int64)
    for v in prange(n_views):
        num_blocks[v] = _depths_one(v, kind, params, rays, poses, view, region, min_range, max_range, model, depth,
                                    ret_kind, factors, normals, blocks, path)
    return depth, ret_kind, factors, normals, blocks, num_blocks


@njit(cache=True, error_model="numpy")
def _depths_one(v, kind, params, rays, poses, view, region, min_range, max_range, model, depth, ret_kind, factors,
                normals, blocks, path):
    """View ``v`` of :func:`predict_depths`; returns its number of blocks."""
    key_origin, table, block_free, res, vs = view.key_origin, view.table, view.block_free, view.block_resolution, \
        view.voxel_size
    layer_z, block_lo, block_n = region.layer_z, region.block_lo, region.block_n
    trunc_pos, trunc_neg = model.trunc_pos, model.trunc_neg
    n_rays = rays.shape[0]
    R = poses[v, :3, :3]
    ox, oy, oz = poses[v, 0, 3], poses[v, 1, 3], poses[v, 2, 3]
    axz, ayz, azz = R[0, 2], R[1, 2], R[2, 2]
    sh = block_shift(res)
    stamp = np.zeros(block_n[0] * block_n[1] * block_n[2], dtype=np.bool_)
    nx, ny, nz = table.shape
    n_blocks = 0
    layer_iz = 0 if layer_z != layer_z else int(round(layer_z / vs))
    for j in range(n_rays):
        dx = R[0, 0] * rays[j, 0] + R[0, 1] * rays[j, 1] + R[0, 2] * rays[j, 2]
        dy = R[1, 0] * rays[j, 0] + R[1, 1] * rays[j, 1] + R[1, 2] * rays[j, 2]
        dz = R[2, 0] * rays[j, 0] + R[2, 1] * rays[j, 1] + R[2, 2] * rays[j, 2]
        d, k = _predict_ray(ox, oy, oz, dx, dy, dz, axz, ayz, azz, view, region, min_range, max_range, trunc_neg,
                            path, v)
        if k == NO_RETURN or not min_range <= d <= max_range:
            continue
        depth[v, j] = d
        ret_kind[v, j] = k
    # The incidence of each ray on the predicted surface, as the integration estimates it.
    img_h, img_w = (int(params[5]), int(params[4])) if kind == PINHOLE else (1, n_rays)
    img = depth[v].reshape(img_h, img_w)
    for j in range(n_rays):
        if model.corrected:  # else the map keeps eq. (7) as printed (factor 1)
            factors[v, j], normals[v, j, 0], normals[v, j, 1], normals[v, j, 2] = surface_normal(
                kind, params, img, j // img_w, j % img_w, focal(kind, params), vs,
                model.incidence_floor, 0.0)  # noise-free
    for j in range(n_rays):
        d = depth[v, j]
        if d != d:
            continue
        dx = R[0, 0] * rays[j, 0] + R[0, 1] * rays[j, 1] + R[0, 2] * rays[j, 2]
        dy = R[1, 0] * rays[j, 0] + R[1, 1] * rays[j, 1] + R[1, 2] * rays[j, 2]
        dz = R[2, 0] * rays[j, 0] + R[2, 1] * rays[j, 1] + R[2, 2] * rays[j, 2]
        # The blocks of the band segment, sampled a voxel apart.
        t0 = max(d - trunc_pos, 0.0)
        t1 = d + trunc_neg / factors[v, j]
        step = vs / math.sqrt(dx * dx + dy * dy + dz * dz)
        n_samples = int(math.ceil((t1 - t0) / step)) + 1
        for s in range(n_samples):
            t = min(t0 + s * step, t1)
            bx = (int(round((ox + t * dx) / vs)) >> sh) - block_lo[0]
            by = (int(round((oy + t * dy) / vs)) >> sh) - block_lo[1]
            iz = int(round((oz + t * dz) / vs)) if layer_z != layer_z else layer_iz
            bz = (iz >> sh) - block_lo[2]
            if bx < 0 or by < 0 or bz < 0 or bx >= block_n[0] or by >= block_n[1] or bz >= block_n[2]:
                continue
            b = (bx * block_n[1] + by) * block_n[2] + bz
            if not stamp[b]:
                stamp[b] = True
                tx = bx + block_lo[0] - key_origin[0]
                ty = by + block_lo[1] - key_origin[1]
                tz = bz + block_lo[2] - key_origin[2]
                if 0 <= tx < nx and 0 <= ty < ny and 0 <= tz < nz and table[tx, ty, tz] >= 0 \
                        and block_free[table[tx, ty, tz]]:
                    continue  # seen free throughout: nothing to measure there
                blocks[v, n_blocks] = b
                n_blocks += 1
    return n_blocks


@njit(cache=True, parallel=True, error_model="numpy")
def band_measurements(kind, params, poses, depth, factors, normals, blocks, num_blocks, out_offsets, view, region,
                      model, prior_var_unknown, out):
    """The predicted measurements of every view (eq. 14): each voxel of the view's
    blocks is associated with the predicted depth image exactly as the real
    integration associates it with a measured one (eq. 6-7, truncation band, taper of
    Sec. III-C).  Voxels seen free carry no SDF value and gain nothing; unseen voxels
    get the pseudo-prior variance ``prior_var_unknown`` (Sec. V).

    View ``v`` writes from ``out_offsets[v]`` into ``out = (keys, prior, meas)``: the packed
    voxel index (:func:`voxel_key`), the variance before the view and the measurement's
    precision ``1 / (w zeta^2)``.  Returns per view the count written and the view's
    information on its own (eq. 21)."""
    n_views = poses.shape[0]
    count = np.zeros(n_views, dtype=np.int64)
    gain = np.zeros(n_views, dtype=np.float64)
    for v in prange(n_views):
        count[v], gain[v] = _band_one(v, kind, params, poses, depth, factors, normals, blocks, num_blocks, out_offsets,
                                      view, region, model, prior_var_unknown, out)
    return count, gain


@njit(cache=True, error_model="numpy")
def _band_one(v, kind, params, poses, depth, factors, normals, blocks, num_blocks, out_offsets, view, region, model,
              prior_var_unknown, out):
    """View ``v`` of :func:`band_measurements`."""
    key_origin, table, res, vs = view.key_origin, view.table, view.block_resolution, view.voxel_size
    lo, hi, layer_z, block_lo, block_n = region
    img_h, img_w = (int(params[5]), int(params[4])) if kind == PINHOLE else (1, depth.shape[1])
    R = poses[v, :3, :3]
    ox, oy, oz = poses[v, 0, 3], poses[v, 1, 3], poses[v, 2, 3]
    rot = np.ascontiguousarray(R.T)  # world to sensor: rot @ x + trans
    trans = np.empty(3)
    for i in range(3):
        trans[i] = -(rot[i, 0] * ox + rot[i, 1] * oy + rot[i, 2] * oz)
    img = depth[v].reshape(img_h, img_w)
    factor_img = factors[v].reshape(img_h, img_w)
    normal_img = normals[v].reshape(img_h, img_w, 3)
    half_voxel = 0.5 * vs if layer_z != layer_z else np.inf  # the slice's voxels are in the row's plane
    frame = (R, ox, oy, oz, rot, trans, img, factor_img, normal_img, half_voxel)  # the view, for _band_block
    n = out_offsets[v]
    for bi in range(num_blocks[v]):
        b = blocks[v, bi]
        bz = b % block_n[2] + block_lo[2]
        by = (b // block_n[2]) % block_n[1] + block_lo[1]
        bx = b // (block_n[1] * block_n[2]) + block_lo[0]
        tx = bx - key_origin[0]
        ty = by - key_origin[1]
        tz = bz - key_origin[2]
        slot = -1
        if 0 <= tx < table.shape[0] and 0 <= ty < table.shape[1] and 0 <= tz < table.shape[2]:
            slot = table[tx, ty, tz]
        # The block's voxels inside the bounds, per axis.
        x_first, x_last = _axis_range(bx, res, vs, lo[0], hi[0])
        y_first, y_last = _axis_range(by, res, vs, lo[1], hi[1])
        z_first, z_last = _axis_range(bz, res, vs, lo[2], hi[2])
        if layer_z == layer_z:  # the 2D slice: the block's voxels of the map's one layer
            lz = int(round(layer_z / vs)) - bz * res
            z_first, z_last = max(z_first, lz), min(z_last, lz + 1)
        n = _band_block(kind, params, frame, bx, by, bz, slot, (x_first, x_last, y_first, y_last, z_first, z_last),
                        view, model, prior_var_unknown, out, n)
    # The view's own information, eq. (21) for one step, summed over its measurements.
    _, prior_out, meas_out = out
    g = 0.0
    for e in range(out_offsets[v], n):
        g += 0.5 * math.log1p(prior_out[e] * meas_out[e])
    return n - out_offsets[v], g


@njit(cache=True, parallel=True, error_model="numpy")
def pack(starts, counts, keys, prior, meas, dest, out_keys, out_prior, out_meas):
    """Copy each view's ``counts[v]`` entries from ``starts[v]`` of the workspace to ``dest[v]`` of the output."""
    for v in prange(counts.shape[0]):
        s = starts[v]
        o = dest[v]
        out_keys[o:o + counts[v]] = keys[s:s + counts[v]]
        out_prior[o:o + counts[v]] = prior[s:s + counts[v]]
        out_meas[o:o + counts[v]] = meas[s:s + counts[v]]


@njit(cache=True, error_model="numpy")
def _band_block(kind, params, frame, bx, by, bz, slot, box, view, model, prior_var_unknown, out, n):
    """The voxels ``box = (x0, x1, y0, y1, z0, z1)`` (local indices, ``[x0, x1) x [y0, y1) x
    [z0, z1)``) of block ``(bx, by, bz)`` at buffer ``slot`` of :func:`_band_one`, the view
    ``frame = (R, ox, oy, oz, rot, trans, img, factor_img, normal_img, half_voxel)``; writes
    from ``n`` and returns the new end.  The depth bounds over the block's image footprint
    decide most voxels from their z-depth alone."""
    R, ox, oy, oz, rot, trans, img, factor_img, normal_img, half_voxel = frame
    x0, x1, y0, y1, z0, z1 = box
    precision, state, res, vs = view.precision, view.state, view.block_resolution, view.voxel_size
    trunc_pos, trunc_neg, taper_eps, noise_coeff, depth_jump = (model.trunc_pos, model.trunc_neg, model.taper_eps,
                                                                 model.noise_coeff, model.depth_jump)
    keys_out, prior_out, meas_out = out
    if x0 >= x1 or y0 >= y1 or z0 >= z1:
        return n
    dmin, dmax, cmin = _footprint_depths(kind, params, rot, trans, img, factor_img, bx * res + x0, by * res + y0,
                                         bz * res + z0, x1 - x0, y1 - y0, z1 - z0, vs)
    if dmax == -np.inf:
        return n  # no ray around the block returned
    near_limit = max(dmin - trunc_pos, 1e-9)
    far_limit = dmax + trunc_neg / cmin
    step_z = R[0, 2] * vs  # a voxel's z-depth grows by this along the x axis
    for lz in range(z0, z1):
        iz = bz * res + lz
        cz = iz * vs
        for ly in range(y0, y1):
            iy = by * res + ly
            cy = iy * vs
            # z-depth is linear along the row: only voxels with near_limit <= z < far_limit
            # can be in the band of a ray of the footprint (a voxel of slack each side).
            z_row = R[0, 2] * (bx * res * vs - ox) + R[1, 2] * (cy - oy) + R[2, 2] * (cz - oz)
            l0, l1 = x0, x1
            if step_z > 0.0:
                l0 = max(l0, int(math.floor((near_limit - z_row) / step_z)))
                l1 = min(l1, int(math.ceil((far_limit - z_row) / step_z)) + 1)
            elif step_z < 0.0:
                l0 = max(l0, int(math.floor((far_limit - z_row) / step_z)))
                l1 = min(l1, int(math.ceil((near_limit - z_row) / step_z)) + 1)
            for lx in range(l0, l1):
                ix = bx * res + lx
                idx = -1 if slot < 0 else ((slot * res + lz) * res + ly) * res + lx
                st = UNKNOWN if idx < 0 else state[idx]
                if st == SEEN_FREE:
                    continue
                qx = ix * vs - ox
                qy = cy - oy
                qz = cz - oz
                zc = R[0, 2] * qx + R[1, 2] * qy + R[2, 2] * qz
                if zc < near_limit or zc >= far_limit:
                    continue
                xc = R[0, 0] * qx + R[1, 0] * qy + R[2, 0] * qz
                yc = R[0, 1] * qx + R[1, 1] * qy + R[2, 1] * qz
                u, vv, ok = project(kind, params, xc, yc, zc, half_voxel)
                if not ok:
                    continue
                status, zhat, zeta2 = associate(kind, params, img, u, vv, xc, zc, noise_coeff, depth_jump)
                if status != MEASURED:
                    continue
                hk = zhat - zc
                ck = incidence_at(kind, factor_img, u, vv)
                dk = hk * ck  # the integration's rules
                if hk > trunc_pos or dk <= -trunc_neg:
                    continue
                if hk <= -trunc_neg and foot_seen_free(kind, params, img, normal_img, u, vv, xc, yc, zc, dk, ck, vs,
                                                       noise_coeff):
                    continue
                keys_out[n] = voxel_key(ix, iy, iz)
                prior_out[n] = prior_var_unknown if st == UNKNOWN else 1.0 / np.float64(precision[idx])
                meas_out[n] = 1.0 / tapered(zeta2, dk, trunc_neg, taper_eps)
                n += 1
    return n


@njit(cache=True, error_model="numpy")
def _axis_range(b, res, vs, lo, hi):
    """The local indices ``[first, last)`` of block coordinate ``b``'s voxels whose
    centres lie in ``[lo, hi]`` along one axis."""
    first = res
    last = 0
    for l in range(res):
        c = (b * res + l) * vs
        if lo <= c <= hi:
            first = min(first, l)
            last = l + 1
    return first, max(first, last)


@njit(cache=True, error_model="numpy")
def _footprint_depths(kind, params, rot, trans, img, factor_img, ix0, iy0, iz0, nx, ny, nz, vs):
    """Nearest and farthest valid depth of ``img`` over the image footprint of the box
    of voxels ``[ix0, ix0 + nx) x [iy0, iy0 + ny) x [iz0, iz0 + nz)`` (padded by half a
    voxel), for a view with world-to-sensor ``rot``/``trans``, and the smallest incidence
    factor (``factor_img``) there; ``(inf, -inf, 1)`` when no ray around it returned.  Every pixel that the association of one of its voxels can
    weigh lies in the footprint."""
    h, w = img.shape
    c0, c1, r0, r1 = box_footprint(kind, params, rot, trans, (ix0 - 0.5) * vs, (iy0 - 0.5) * vs, (iz0 - 0.5) * vs,
                                   nx * vs, ny * vs, nz * vs, w, h)[:4]
    dmin = np.inf
    dmax = -np.inf
    cmin = 1.0
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            d = img[r, c]
            if d == d:
                dmin = min(dmin, d)
                dmax = max(dmax, d)
                cmin = min(cmin, np.float64(factor_img[r, c]))
    return dmin, dmax, cmin


@njit(cache=True, error_model="numpy")
def tree_values(parent, first_child, next_sibling, level, offsets, keys, prior, meas, gain,
                max_level, branch_and_bound, res):
    """Path information V of eq. (22) for every node of a tree of views, by depth-first
    search with the variance recursion along each path.

    Node 0 is the root (the current pose, no view).  Node ``n``'s predicted
    measurements are ``keys/prior/meas[offsets[n]:offsets[n+1]]``.  For a voxel
    with prior variance ``s`` and accumulated predicted precision ``P`` along the
    path so far, a new measurement of precision ``p`` adds
    ``1/2 log((sigma^2 + zeta^2) / zeta^2) = 1/2 log1p(s p / (1 + s P))`` (eq. 21,
    with sigma^2 = s / (1 + s P) from eq. 14).

    With ``branch_and_bound``, a subtree is skipped when even the sum of the best
    standalone gains of the levels below cannot beat the best value found so far
    (an admissible bound: information is submodular along a path).

    Returns (values (N,) with NaN for unvisited nodes, best node, visited count).
    """
    n_nodes = parent.shape[0]
    values = np.full(n_nodes, np.nan)
    # Best standalone gain per level, summed over the levels below each level.
    level_best = np.zeros(max_level + 2)
    for n in range(1, n_nodes):
        if gain[n] > level_best[level[n]]:
            level_best[level[n]] = gain[n]
    remaining = np.zeros(max_level + 2)
    for l in range(max_level - 1, -1, -1):
        remaining[l] = remaining[l + 1] + level_best[l + 1]
    total = offsets[n_nodes]
    cell = _accumulator_cells(keys[:total], res)
    hval = np.zeros(cell.max() + 1 if total else 1, dtype=np.float64)  # predicted precision so far
    undo_slot = np.empty(total + 1, dtype=np.int64)
    undo_val = np.empty(total + 1, dtype=np.float64)
    undo_top = 0
    best = -np.inf
    best_node = -1
    visited = 0
    values[0] = 0.0
    # Iterative DFS: stack of (node, phase); phase 0 = enter, 1 = exit.
    stack_node = np.empty(2 * n_nodes + 2, dtype=np.int64)
    stack_phase = np.empty(2 * n_nodes + 2, dtype=np.int64)
    undo_mark = np.zeros(n_nodes, dtype=np.int64)
    sp = _push_children(0, first_child, next_sibling, stack_node, stack_phase, 0)
    while sp > 0:
        sp -= 1
        n = stack_node[sp]
        if stack_phase[sp] == 1:
            # Exit: restore the accumulators exactly.
            while undo_top > undo_mark[n]:
                undo_top -= 1
                hval[undo_slot[undo_top]] = undo_val[undo_top]
            continue
        visited += 1
        undo_mark[n] = undo_top
        v = values[parent[n]]
        for e in range(offsets[n], offsets[n + 1]):
            slot = cell[e]
            acc = hval[slot]
            s = prior[e]
            v += 0.5 * math.log1p(s * meas[e] / (1.0 + s * acc))
            undo_slot[undo_top] = slot
            undo_val[undo_top] = acc
            undo_top += 1
            hval[slot] = acc + meas[e]
        values[n] = v
        if v > best:
            best = v
            best_node = n
        stack_node[sp] = n
        stack_phase[sp] = 1
        sp += 1
        if branch_and_bound and v + remaining[level[n]] <= best:
            continue  # no descendant can beat the best path found so far
        sp = _push_children(n, first_child, next_sibling, stack_node, stack_phase, sp)
    return values, best_node, visited


@njit(cache=True, inline="always", error_model="numpy")
def _block_of(key, sh):
    """The block part of a packed voxel key (its voxel index shifted right by ``sh``)."""
    m21 = (1 << 21) - 1
    return ((((key >> 42) & m21) >> sh) << 42) | ((((key >> 21) & m21) >> sh) << 21) | ((key & m21) >> sh)


@njit(cache=True, error_model="numpy")
def _accumulator_cells(keys, res):
    """A dense accumulator index for every measurement's voxel key: blocks get
    consecutive ids as they first appear (one small open-addressing hash over blocks;
    measurements come block by block, so the last block is usually the one), and a
    voxel's cell is ``block id * res^3 + its offset in the block``.

    The hash is sized once, from the number of block changes along the keys (at most
    that many distinct blocks, at most half full), so no array is reassigned inside the
    loop (a hash grown in the loop made the same look-ups 14 times slower: numba's
    reference counting of the reassigned arrays, presumably), and the slot is the top bits
    of the key times 2^64 / phi (Fibonacci hashing: the bottom bits of the product see
    only the low bits of the key, its z and part of its y)."""
    sh = block_shift(res)
    m = res - 1
    n = keys.shape[0]
    changes = 0
    last_block = np.int64(-1)
    for e in range(n):
        block = _block_of(keys[e], sh)
        if block != last_block:
            changes += 1
            last_block = block
    bits = 4
    while (1 << bits) < 2 * changes:
        bits += 1
    bkeys = np.empty(1 << bits, dtype=np.int64)
    bids = np.full(1 << bits, -1, dtype=np.int64)
    mask = (1 << bits) - 1
    drop = np.uint64(64 - bits)
    cell = np.empty(n, dtype=np.int64)
    n_ids = 0
    last_block = np.int64(-1)
    last_id = 0
    m21 = (1 << 21) - 1
    for e in range(n):
        k = keys[e]
        block = _block_of(k, sh)
        if block != last_block:
            slot = np.int64((np.uint64(block) * np.uint64(0x9E3779B97F4A7C15)) >> drop)
            while bids[slot] >= 0 and bkeys[slot] != block:
                slot = (slot + 1) & mask
            if bids[slot] < 0:
                bkeys[slot] = block
                bids[slot] = n_ids
                n_ids += 1
            last_block = block
            last_id = bids[slot]
        ux = (k >> 42) & m21
        uy = (k >> 21) & m21
        uz = k & m21
        cell[e] = (last_id << (3 * sh)) | (((uz & m) * res + (uy & m)) * res + (ux & m))
    return cell


@njit(cache=True, inline="always", error_model="numpy")
def _push_children(node, first_child, next_sibling, stack_node, stack_phase, sp):
    """Push ``node``'s children (to be entered) so that they pop in creation order."""
    count = 0
    c = first_child[node]
    while c >= 0:
        count += 1
        c = next_sibling[c]
    k = sp + count - 1
    c = first_child[node]
    while c >= 0:
        stack_node[k] = c
        stack_phase[k] = 0
        k -= 1
        c = next_sibling[c]
    return sp + count
