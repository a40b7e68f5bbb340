"""Numba kernels of the planner's hot paths: measurement prediction from the map
(Sec. III-B, eq. 12-14, frontiers of Sec. V), the path information of eq. (22)
over a tree with branch-and-bound, and collision checks.

The map is read through a :class:`~volexplore.tsdf.MapView`: a dense table from
block coordinates to buffer slots, and the flat voxel buffers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._kernels import MEASURED, PINHOLE, SEEN_FREE, TSDF, UNKNOWN, _project, associate, tapered

NO_RETURN = 0
SURFACE = 1
FRONTIER = 2

_OFFSET = 1 << 20  # voxel indices are packed into one int64 key, 21 bits per axis


@njit(cache=True, inline="always", error_model="numpy")
def voxel_key(ix, iy, iz):
    return ((ix + _OFFSET) << 42) | ((iy + _OFFSET) << 21) | (iz + _OFFSET)


@njit(cache=True, inline="always", error_model="numpy")
def _shift(res):
    """log2 of the (power-of-two) block resolution."""
    k = 0
    while (1 << k) < res:
        k += 1
    return k


@njit(cache=True, inline="always", error_model="numpy")
def block_slot(key_origin, table, res, ix, iy, iz):
    """Buffer slot of the block holding voxel (ix, iy, iz), or -1 where it does not exist."""
    sh = _shift(res)
    tx = (ix >> sh) - key_origin[0]  # arithmetic shift: floor division by res
    ty = (iy >> sh) - key_origin[1]
    tz = (iz >> sh) - key_origin[2]
    if tx < 0 or ty < 0 or tz < 0 or tx >= table.shape[0] or ty >= table.shape[1] or tz >= table.shape[2]:
        return -1
    return table[tx, ty, tz]


@njit(cache=True, inline="always", error_model="numpy")
def lookup(key_origin, table, res, ix, iy, iz):
    """Flat buffer index of voxel (ix, iy, iz), or -1 where its block does not exist."""
    buf = block_slot(key_origin, table, res, ix, iy, iz)
    if buf < 0:
        return -1
    m = res - 1
    return ((buf * res + (iz & m)) * res + (iy & m)) * res + (ix & m)


@njit(cache=True, inline="always", error_model="numpy")
def _in_bounds(lo, hi, x, y, z):
    return lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]


@njit(cache=True, error_model="numpy")
def _predict_ray(ox, oy, oz, dx, dy, dz, axz, ayz, azz, key_origin, table, block_free, res, vs, mean,
                 precision, state, lo, hi, min_range, max_t, trunc_neg, layer_z):
    """March one ray through the map (3D DDA).  Returns (depth, kind): the expected
    surface of eq. (12)-(13) (precision-weighted Laplace estimate over the run of
    TSDF voxels around the first zero crossing of the mean), a frontier (the first
    unseen voxel at or beyond the minimum range: a surface with mean 0, Sec. V),
    or no return."""
    ix = int(round(ox / vs))
    iy = int(round(oy / vs))
    iz = int(round(oz / vs)) if layer_z != layer_z else int(round(layer_z / vs))
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    sz = 1 if dz > 0 else -1
    inf = np.inf
    tdx = vs / abs(dx) if dx != 0 else inf
    tdy = vs / abs(dy) if dy != 0 else inf
    tdz = vs / abs(dz) if dz != 0 else inf
    tmx = ((ix + 0.5 * sx) * vs - ox) / dx if dx != 0 else inf
    tmy = ((iy + 0.5 * sy) * vs - oy) / dy if dy != 0 else inf
    tmz = ((iz + 0.5 * sz) * vs - oz) / dz if dz != 0 else inf
    if layer_z == layer_z:
        tmz = inf  # the 2D slice: rays stay in their layer
    sum_w = 0.0
    sum_wr = 0.0
    crossed = False
    z_cross = 0.0
    t = 0.0
    while t <= max_t:
        px = ix * vs
        py = iy * vs
        pz = iz * vs
        # Outside the exploration bounds the ray still sees mapped surfaces (a floor at
        # the lower bound has its band below it), but unseen space there is no frontier.
        inside = _in_bounds(lo, hi, px, py, pz)
        slot = block_slot(key_origin, table, res, ix, iy, iz)
        if slot >= 0 and block_free[slot]:
            # A block seen free throughout: nothing along the ray can change inside it,
            # so jump to where the ray leaves the block.
            if crossed:
                return sum_wr / sum_w, SURFACE
            sum_w = 0.0
            sum_wr = 0.0
            m = res - 1
            t_exit = np.inf
            if dx != 0:
                edge = ((ix & ~m) + (res if sx > 0 else 0) - 0.5) * vs
                t_exit = min(t_exit, (edge - ox) / dx)
            if dy != 0:
                edge = ((iy & ~m) + (res if sy > 0 else 0) - 0.5) * vs
                t_exit = min(t_exit, (edge - oy) / dy)
            if dz != 0 and layer_z != layer_z:
                edge = ((iz & ~m) + (res if sz > 0 else 0) - 0.5) * vs
                t_exit = min(t_exit, (edge - oz) / dz)
            t_new = t_exit + 1e-7
            jx = int(round((ox + t_new * dx) / vs))
            jy = int(round((oy + t_new * dy) / vs))
            jz = int(round((oz + t_new * dz) / vs)) if layer_z != layer_z else iz
            if t_new > t and ((jx ^ ix) | (jy ^ iy) | (jz ^ iz)) & ~m != 0:  # left the block
                t = t_new
                ix, iy, iz = jx, jy, jz
                tmx = ((ix + 0.5 * sx) * vs - ox) / dx if dx != 0 else inf
                tmy = ((iy + 0.5 * sy) * vs - oy) / dy if dy != 0 else inf
                if layer_z != layer_z:
                    tmz = ((iz + 0.5 * sz) * vs - oz) / dz if dz != 0 else inf
                continue
            # (rounding kept the ray in the block: take an ordinary voxel step)
        zi = axz * (px - ox) + ayz * (py - oy) + azz * (pz - oz)  # e3^T R^T (x_i - p)
        m = res - 1
        idx = -1 if slot < 0 else ((slot * res + (iz & m)) * res + (iy & m)) * res + (ix & m)
        st = UNKNOWN if idx < 0 else state[idx]
        if st == TSDF:
            if crossed and zi > z_cross + trunc_neg:
                return sum_wr / sum_w, SURFACE
            w = np.float64(precision[idx])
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
            if st == UNKNOWN and not inside:
                break
            if st == UNKNOWN and zi >= min_range:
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
def _hash_insert(keys, stamps, stamp, key):
    """Insert ``key`` into a per-view open-addressing set; False if already present."""
    mask = keys.shape[0] - 1
    h = (key * 0x9E3779B97F4A7C15) >> 17
    slot = h & mask
    while True:
        if stamps[slot] != stamp:
            stamps[slot] = stamp
            keys[slot] = key
            return True
        if keys[slot] == key:
            return False
        slot = (slot + 1) & mask


@njit(cache=True, parallel=True, error_model="numpy")
def predict_views(kind, params, rays, poses, key_origin, table, block_free, res, vs, mean, precision, state,
                  lo, hi, min_range, max_range, trunc_pos, trunc_neg, taper_eps, noise_coeff,
                  depth_jump, prior_var_unknown, layer_z, max_meas):
    """Predicted measurements of every view (Sec. III-B).

    ``rays`` (R, 3) are the planning sensor's homogeneous rays, ``poses`` (P, 4, 4)
    world-from-sensor.  For each view: the predicted depth of each ray (eq. 12-13),
    then, for every voxel within the truncation band of a predicted return, the
    projective association with the predicted depths (eq. 6-7) and its predicted
    measurement precision ``1 / (w zeta^2)`` (eq. 14, taper of Sec. III-C).  Voxels
    seen free carry no SDF value and gain nothing; unseen voxels get the
    pseudo-prior variance ``prior_var_unknown`` (Sec. V).

    Returns ``depth (P, R)``, ``ret_kind (P, R)``, and per view ``count`` entries of
    ``keys (P, max_meas)``, ``prior (P, max_meas)`` (variance), ``meas (P, max_meas)``
    (precision), and ``gain (P,)``: the view's information on its own (eq. 21).
    """
    n_views = poses.shape[0]
    n_rays = rays.shape[0]
    depth = np.full((n_views, n_rays), np.nan)
    ret_kind = np.zeros((n_views, n_rays), dtype=np.uint8)
    keys_out = np.empty((n_views, max_meas), dtype=np.int64)  # filled up to count[v]
    prior_out = np.empty((n_views, max_meas), dtype=np.float64)
    meas_out = np.empty((n_views, max_meas), dtype=np.float64)
    count = np.zeros(n_views, dtype=np.int64)
    gain = np.zeros(n_views, dtype=np.float64)
    cap = 1
    while cap < 2 * max_meas:  # at most max_meas distinct keys: the table stays at most half full
        cap *= 2
    half_voxel = 0.5 * vs
    if kind == PINHOLE:
        img_w = int(params[4])
        img_h = int(params[5])
    else:
        img_w = n_rays
        img_h = 1
    for v in prange(n_views):
        count[v], gain[v] = _predict_one(
            v, kind, params, rays, poses, key_origin, table, block_free, res, vs, mean, precision, state, lo, hi,
            min_range, max_range, trunc_pos, trunc_neg, taper_eps, noise_coeff, depth_jump,
            prior_var_unknown, layer_z, max_meas, cap, img_w, img_h, depth, ret_kind, keys_out, prior_out,
            meas_out)
    return depth, ret_kind, keys_out, prior_out, meas_out, count, gain


@njit(cache=True, error_model="numpy")
def _predict_one(v, kind, params, rays, poses, key_origin, table, block_free, res, vs, mean, precision, state, lo, hi,
                 min_range, max_range, trunc_pos, trunc_neg, taper_eps, noise_coeff, depth_jump,
                 prior_var_unknown, layer_z, max_meas, cap, img_w, img_h, depth, ret_kind, keys_out,
                 prior_out, meas_out):
    """View ``v`` of :func:`predict_views`; returns its measurement count and gain."""
    n_rays = rays.shape[0]
    half_voxel = 0.5 * vs
    R = poses[v, :3, :3]
    ox, oy, oz = poses[v, 0, 3], poses[v, 1, 3], poses[v, 2, 3]
    axz, ayz, azz = R[0, 2], R[1, 2], R[2, 2]
    for j in range(n_rays):
        dx = R[0, 0] * rays[j, 0] + R[0, 1] * rays[j, 1] + R[0, 2] * rays[j, 2]
        dy = R[1, 0] * rays[j, 0] + R[1, 1] * rays[j, 1] + R[1, 2] * rays[j, 2]
        dz = R[2, 0] * rays[j, 0] + R[2, 1] * rays[j, 1] + R[2, 2] * rays[j, 2]
        d, k = _predict_ray(ox, oy, oz, dx, dy, dz, axz, ayz, azz, key_origin, table, block_free, res, vs,
                            mean, precision, state, lo, hi, min_range, max_range, trunc_neg, layer_z)
        if k != NO_RETURN and min_range <= d <= max_range:
            depth[v, j] = d
            ret_kind[v, j] = k
    img = depth[v].reshape(img_h, img_w)
    set_keys = np.empty(cap, dtype=np.int64)
    set_stamps = np.zeros(cap, dtype=np.int32)
    n = 0
    g = 0.0
    # World-to-sensor transform of this view.
    for j in range(n_rays):
        d = depth[v, j]
        if d != d:
            continue
        # Walk the band (d - trunc_pos, d + trunc_neg] along ray j.
        dx = R[0, 0] * rays[j, 0] + R[0, 1] * rays[j, 1] + R[0, 2] * rays[j, 2]
        dy = R[1, 0] * rays[j, 0] + R[1, 1] * rays[j, 1] + R[1, 2] * rays[j, 2]
        dz = R[2, 0] * rays[j, 0] + R[2, 1] * rays[j, 1] + R[2, 2] * rays[j, 2]
        t0 = max(d - trunc_pos, 0.0)
        t1 = d + trunc_neg
        step = 0.5 * vs / math.sqrt(dx * dx + dy * dy + dz * dz)
        t = t0
        last_key = np.int64(-1)
        while t <= t1:
            px = ox + t * dx
            py = oy + t * dy
            pz = oz + t * dz
            t += step
            ix = int(round(px / vs))
            iy = int(round(py / vs))
            iz = int(round(pz / vs)) if layer_z != layer_z else int(round(layer_z / vs))
            if n >= max_meas:
                break
            key = voxel_key(ix, iy, iz)
            if key == last_key:
                continue  # the previous sample's voxel
            last_key = key
            if not _hash_insert(set_keys, set_stamps, 1, key):
                continue
            cx = ix * vs
            cy = iy * vs
            cz = iz * vs
            if not _in_bounds(lo, hi, cx, cy, cz):
                continue
            idx = lookup(key_origin, table, res, ix, iy, iz)
            st = UNKNOWN if idx < 0 else state[idx]
            if st == SEEN_FREE:
                continue
            # Projective association with the predicted depths (eq. 6-7).
            qx = cx - ox
            qy = cy - oy
            qz = cz - oz
            xc = R[0, 0] * qx + R[1, 0] * qy + R[2, 0] * qz
            yc = R[0, 1] * qx + R[1, 1] * qy + R[2, 1] * qz
            zc = R[0, 2] * qx + R[1, 2] * qy + R[2, 2] * qz
            u, vv, ok = _project(kind, params, xc, yc, zc, half_voxel if layer_z != layer_z else np.inf)
            if not ok:
                continue
            status, zhat, zeta2 = associate(kind, params, img, u, vv, xc, zc, noise_coeff, depth_jump)
            if status != MEASURED:
                continue
            hk = zhat - zc
            if hk > trunc_pos or hk <= -trunc_neg:
                continue
            zeta2 = tapered(zeta2, hk, trunc_neg, taper_eps)
            prior = prior_var_unknown if st == UNKNOWN else 1.0 / np.float64(precision[idx])
            p = 1.0 / zeta2
            keys_out[v, n] = key
            prior_out[v, n] = prior
            meas_out[v, n] = p
            g += 0.5 * math.log1p(prior * p)  # eq. (21) for one step
            n += 1
    return n, g


@njit(cache=True, error_model="numpy")
def tree_values(parent, first_child, next_sibling, level, offsets, keys, prior, meas, gain,
                max_level, branch_and_bound):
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
    cap = 1
    while cap < 2 * total + 2:
        cap *= 2
    hkeys = np.empty(cap, dtype=np.int64)
    hused = np.zeros(cap, dtype=np.bool_)
    hval = np.zeros(cap, dtype=np.float64)
    undo_slot = np.empty(total + 1, dtype=np.int64)
    undo_val = np.empty(total + 1, dtype=np.float64)
    undo_top = 0
    mask = cap - 1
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
            key = keys[e]
            slot = ((key * 0x9E3779B97F4A7C15) >> 17) & mask
            while hused[slot] and hkeys[slot] != key:
                slot = (slot + 1) & mask
            if not hused[slot]:
                hused[slot] = True
                hkeys[slot] = key
                hval[slot] = 0.0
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


@njit(cache=True, parallel=True, error_model="numpy")
def ball_known_free(points, radius, key_origin, table, res, vs, mean, state, lo, hi, layer_z, body):
    """Collision check of robot positions against the map (Sec. VI).

    A position is admissible when (1) its own voxel is known free with clearance:
    seen free (farther than ``trunc_pos`` = radius + safety margin from every surface
    seen through it) or a TSDF voxel with mean >= ``radius``, and (2) no voxel within
    ``radius`` is known to be behind a surface (TSDF mean <= 0).  Unknown space is
    not free: a position in an unseen voxel is never admissible.  Voxels inside the
    robot's own body (the ball of ``radius`` around ``body``) are skipped in (2):
    the robot stands there, and so is (1) for positions inside the body.  Positions
    outside the bounds are not admissible."""
    n = points.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    r = int(math.ceil(radius / vs))
    r2 = radius * radius
    for q in prange(n):
        out[q] = _ball_free_one(q, points, radius, key_origin, table, res, vs, mean, state, lo, hi, layer_z, r, r2,
                                body)
    return out


@njit(cache=True, error_model="numpy")
def _ball_free_one(q, points, radius, key_origin, table, res, vs, mean, state, lo, hi, layer_z, r, r2, body):
    px, py, pz = points[q, 0], points[q, 1], points[q, 2]
    if layer_z == layer_z:
        pz = layer_z
    if not _in_bounds(lo, hi, px, py, pz):
        return False
    cx = int(round(px / vs))
    cy = int(round(py / vs))
    cz = int(round(pz / vs))
    ebx = px - body[0]
    eby = py - body[1]
    ebz = 0.0 if layer_z == layer_z else pz - body[2]
    in_body = ebx * ebx + eby * eby + ebz * ebz <= r2
    centre = lookup(key_origin, table, res, cx, cy, cz)
    if not in_body:
        if centre < 0:
            return False
        if not (state[centre] == SEEN_FREE or (state[centre] == TSDF and mean[centre] >= radius)):
            return False
    ok = True
    rz = 0 if layer_z == layer_z else r
    for dz in range(-rz, rz + 1):
        if not ok:
            break
        for dy in range(-r, r + 1):
            if not ok:
                break
            for dx in range(-r, r + 1):
                ix, iy, iz = cx + dx, cy + dy, cz + dz
                ex = ix * vs - px
                ey = iy * vs - py
                ez = iz * vs - pz
                if ex * ex + ey * ey + ez * ez > r2:
                    continue
                bx = ix * vs - body[0]
                by = iy * vs - body[1]
                bz = 0.0 if layer_z == layer_z else iz * vs - body[2]
                if bx * bx + by * by + bz * bz <= r2:
                    continue  # the robot is standing there
                idx = lookup(key_origin, table, res, ix, iy, iz)
                if idx >= 0 and state[idx] == TSDF and mean[idx] <= 0.0:
                    ok = False
                    break
    return ok
