"""Map queries: the collision check of robot positions (Sec. VI), the near-surface test
of the coverage, the frontier voxels (Sec. V), the unknown voxels a view would see (the
volumetric gain of the next-best-view baseline), the frontier voxels a viewpoint's
look-around sees (the global layer's viewpoints), and the voxel counts and the exact
entropy sum of the map's statistics (Fig. 5)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .integration import project
from .voxels import FACE_STEPS, SEEN_FREE, TSDF, UNKNOWN, block_shift, block_slot, in_bounds, lookup, voxel_key


@njit(cache=True, parallel=True, error_model="numpy")
def ball_known_free(points, radius, view, region, body, strict, beside):
    """Collision check of robot positions against the map (Sec. VI).

    A position ``p`` inside the bounds is admissible when every voxel of the robot's
    ball (centre within ``radius`` of ``p``) is known, and the map leaves the robot its
    radius.  An unknown voxel inside the ball, or one with no block, fails: unknown
    space is never admissible.  A voxel seen free (beyond ``trunc_pos`` = radius + safety
    margin in front of every surface seen through it) passes; with ``strict``, unless it lies
    beside the surface (:func:`beside_surface`: a face neighbour within a voxel of it), where
    only a ray that passed an edge can have carved it: then it fails within the reach.  A TSDF voxel ``v`` at
    distance ``e`` from ``p`` with mean ``mu_v``: in front of a surface (``mu_v > 0``) it
    says the surface is at least ``mu_v`` from it, so it passes if ``mu_v + e >= need``;
    behind one (``mu_v <= 0``) only its sign is trusted (a projective or widened negative
    band overstates how deep it is), so it passes if ``e >= need``: the voxel lies outside
    the ball.  Why ``mu_v + e``: if the nearest surface is ``D >= radius`` from ``p``, every
    voxel in front of it has ``mu_v >= D - e``, so all pass; if ``D < radius``, the voxels
    on the segment from ``p`` to the nearest surface point have ``mu_v + e <= D`` in front
    of it and ``e < D`` behind it, and fail.  For an exact signed distance the rule is the
    clearance test itself at any position, not only at voxel centres.  Voxels up to half
    a voxel diagonal ``s`` outside the ball (the reach, ``radius + s``) are tested the same
    way when they are known (a surface can lie between a voxel centre inside the ball and
    one outside it).  Voxels inside the robot's current ball (radius around ``body``) are
    exempt: it stands there.  (In an eq. (7) map, exploration's, a grazing ray's ``h``
    overstates the distance across the surface by ``1 / c``: see ``strict``.)

    ``need`` is the radius (plain rule); with ``strict`` (3D) a TSDF voxel in front of a
    surface passes only if ``b + e >= need`` too, with ``b`` the bound of
    :func:`surface_bound` on its distance from its face neighbours (at a wall seen at grazing
    incidence eq. (7)'s ``h`` overstates the distance across it by ``1 / c``: a voxel 1.6 cm
    from it held a mean of 0.1 m), seen-free voxels beside the
    surface block within the reach (above), and ``need`` adds the sampling margin
    ``2 s^2 / radius`` with ``s`` half a voxel diagonal, the second-order excess of
    ``mu_v + e`` over the true distance for a voxel centre up to ``s`` off the segment
    towards a point-like obstacle.

    Where every block within a voxel of the reach is all seen free (``block_free``), the
    position passes at once: each voxel of the ball and each of their face neighbours is seen
    free, which passes both rules, so the answer is the one the voxel loop would give.

    ``beside``: with ``strict``, a per-voxel memo of :func:`beside_surface` for this map
    view (uint8, as long as ``state``: 0 not yet asked, 1 no, 2 yes), zeroed by its owner
    whenever the map changes; the overlapping balls of one plan ask it of the same voxels
    many times.  Concurrent rows may write one entry at once, always with the same value."""
    n = points.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    lo, hi, layer_z = region.lo, region.hi, region.layer_z
    planar = layer_z == layer_z
    vs = view.voxel_size
    s = (0.5 * math.sqrt(2.0) if planar else 0.5 * math.sqrt(3.0)) * vs
    reach = radius + s
    need = radius + 2.0 * s * s / radius if strict else radius
    r = int(math.ceil(reach / vs))
    for q in prange(n):
        out[q] = _ball_free_one(q, points, radius, view, lo, hi, layer_z, r, reach, need, body, strict, beside)
    return out


@njit(cache=True, error_model="numpy")
def _ball_free_one(q, points, radius, view, lo, hi, layer_z, r, reach, need, body, strict, beside):
    vs, mean, state = view.voxel_size, view.mean, view.state
    px, py, pz = points[q, 0], points[q, 1], points[q, 2]
    planar = layer_z == layer_z
    if planar:
        pz = layer_z
    if not in_bounds(lo, hi, px, py, pz):
        return False
    cx = int(round(px / vs))
    cy = int(round(py / vs))
    cz = int(round(pz / vs))
    r2 = radius * radius
    # The voxel at the centre first: unknown there (most of a grid over unseen space), it fails
    # as the loop below would, without walking the ball's other voxels first.
    ex, ey, ez = cx * vs - px, cy * vs - py, cz * vs - pz
    bx, by, bz = cx * vs - body[0], cy * vs - body[1], 0.0 if planar else cz * vs - body[2]
    if ex * ex + ey * ey + ez * ez <= r2 and bx * bx + by * by + bz * bz > r2:
        idx = lookup(view, cx, cy, cz)
        if idx < 0 or state[idx] == UNKNOWN:
            return False
    if not planar and _free_blocks(view, cx - r - 1, cx + r + 1, cy - r - 1, cy + r + 1, cz - r - 1, cz + r + 1):
        return True  # the ball and the voxels beside it lie in blocks all seen free
    reach2 = reach * reach
    rz = 0 if planar else r
    for dz in range(-rz, rz + 1):
        for dy in range(-r, r + 1):
            for dx in range(-r, r + 1):
                ix, iy, iz = cx + dx, cy + dy, cz + dz
                ex = ix * vs - px
                ey = iy * vs - py
                ez = iz * vs - pz
                e2 = ex * ex + ey * ey + ez * ez
                if e2 > reach2:
                    continue
                bx = ix * vs - body[0]
                by = iy * vs - body[1]
                bz = 0.0 if planar else iz * vs - body[2]
                if bx * bx + by * by + bz * bz <= r2:
                    continue  # the robot is standing there
                idx = lookup(view, ix, iy, iz)
                st = UNKNOWN if idx < 0 else state[idx]
                if st == UNKNOWN:
                    if e2 <= r2:
                        return False  # unknown space inside the ball
                    continue
                if st == TSDF:
                    mu = mean[idx]
                    e = math.sqrt(e2)
                    # In front of a surface: it is at least mu away (mu + e >= need).  Behind one,
                    # only the sign is trusted: the voxel must lie outside the needed radius.
                    if (mu + e < need) if mu > 0.0 else (e < need):
                        return False
                    if strict and mu > 0.0 and e < need and surface_bound(view, ix, iy, iz, mu, planar) + e < need:
                        # In front of a surface, and nearer to it than its mean says: the crossing
                        # towards a face neighbour behind it, or unknown space beside it.
                        return False
                elif strict and _beside_memo(beside, idx, view, ix, iy, iz, planar):
                    # Seen free, yet beside a voxel within a voxel of the surface: carved at a
                    # silhouette edge (a ray passing the edge took the far depth), so the surface
                    # may lie anywhere in its cell.  Only outside the reach does it pass.
                    return False
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _free_blocks(view, x0, x1, y0, y1, z0, z1):
    """Whether every block holding a voxel of ``[x0, x1] x [y0, y1] x [z0, z1]`` exists and is
    all seen free."""
    sh = block_shift(view.block_resolution)
    for bx in range(x0 >> sh, (x1 >> sh) + 1):
        for by in range(y0 >> sh, (y1 >> sh) + 1):
            for bz in range(z0 >> sh, (z1 >> sh) + 1):
                slot = block_slot(view, bx << sh, by << sh, bz << sh)
                if slot < 0 or not view.block_free[slot]:
                    return False
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _beside_memo(beside, idx, view, ix, iy, iz, planar):
    """:func:`beside_surface` of voxel ``idx`` through the view's memo ``beside``."""
    known = beside[idx]
    if known == 0:
        known = 2 if beside_surface(view, ix, iy, iz, planar) else 1
        beside[idx] = known
    return known == 2


@njit(cache=True, inline="always", error_model="numpy")
def surface_bound(view, ix, iy, iz, mu, planar):
    """An upper bound on how far TSDF voxel ``(ix, iy, iz)``, of mean ``mu > 0``, lies in front
    of the surface, from its face neighbours (in the 2D slice, the four of its layer): towards
    one behind the surface (a TSDF voxel of mean ``mu_w <= 0``) the field crosses zero
    ``vs mu / (mu - mu_w)`` from it (linear interpolation, as marching cubes reads the map;
    the ratio holds whatever the scale of the values, so eq. (7)'s projective ``h``, which
    overstates the distance by ``1 / c`` on both sides, gives the crossing where it is);
    beside an unknown voxel (or one with no block) the band behind it was never measured (a
    wall seen at grazing incidence, the space behind it unseen), and the bound is 0.  Else ``mu``."""
    vs, mean, state = view.voxel_size, view.mean, view.state
    bound = mu
    for k in range(4 if planar else 6):
        idx = lookup(view, ix + FACE_STEPS[k, 0], iy + FACE_STEPS[k, 1], iz + FACE_STEPS[k, 2])
        if idx < 0 or state[idx] == UNKNOWN:
            return 0.0
        if state[idx] == TSDF and mean[idx] <= 0.0:
            bound = min(bound, vs * mu / (mu - mean[idx]))
    return bound


@njit(cache=True, inline="always", error_model="numpy")
def beside_surface(view, ix, iy, iz, planar):
    """Whether a face neighbour of voxel ``(ix, iy, iz)`` is a TSDF voxel whose mean is
    within one voxel of the surface (``|mu| < vs``); in the 2D slice, the four neighbours of
    its layer.  A voxel seen free lies more than ``trunc_pos`` in front of every surface
    along the rays through it; next to such a neighbour it cannot, unless a ray passed an
    edge (projective association, eq. 6)."""
    vs, mean, state = view.voxel_size, view.mean, view.state
    for k in range(4 if planar else 6):
        idx = lookup(view, ix + FACE_STEPS[k, 0], iy + FACE_STEPS[k, 1], iz + FACE_STEPS[k, 2])
        if idx >= 0 and state[idx] == TSDF and abs(mean[idx]) < vs:
            return True
    return False


@njit(cache=True, parallel=True, error_model="numpy")
def near_tsdf(points, tolerance, view):
    """Whether a TSDF voxel centre lies within ``tolerance`` of each point (N, 3)
    (evaluation: the 3D coverage of :mod:`volexplore.coverage`).

    A point lies within half a voxel of its nearest voxel centre on each axis, so only the
    offsets ``o`` (in voxels) with ``|o| <= tolerance / voxel_size + sqrt(3) / 2`` can hold a
    centre within ``tolerance``; they are visited nearest first, so that a covered point
    stops after a few look-ups.  A point whose box of reach (``tolerance`` on each axis)
    meets no block of the map is not covered, found with a few block look-ups."""
    n = points.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    r = int(math.ceil(tolerance / view.voxel_size + 0.5))
    reach = tolerance / view.voxel_size + 0.5 * math.sqrt(3.0) + 1e-6
    side = 2 * r + 1
    offsets = np.empty((side ** 3, 3), dtype=np.int64)
    d2 = np.empty(side ** 3, dtype=np.int64)
    k = 0
    for dz in range(-r, r + 1):
        for dy in range(-r, r + 1):
            for dx in range(-r, r + 1):
                if dx * dx + dy * dy + dz * dz <= reach * reach:
                    offsets[k, 0], offsets[k, 1], offsets[k, 2] = dx, dy, dz
                    d2[k] = dx * dx + dy * dy + dz * dz
                    k += 1
    offsets = offsets[:k][np.argsort(d2[:k], kind="mergesort")]
    for q in prange(n):
        out[q] = _near_tsdf_one(q, points, tolerance, view, offsets)
    return out


@njit(cache=True, error_model="numpy")
def _near_tsdf_one(q, points, tolerance, view, offsets):
    vs, state = view.voxel_size, view.state
    px, py, pz = points[q, 0], points[q, 1], points[q, 2]
    # Any block within reach?  The voxels whose centres lie within tolerance on each axis,
    # and one more each way against rounding.
    sh = block_shift(view.block_resolution)
    b0 = ((int(math.ceil((px - tolerance) / vs)) - 1) >> sh, (int(math.ceil((py - tolerance) / vs)) - 1) >> sh,
          (int(math.ceil((pz - tolerance) / vs)) - 1) >> sh)
    b1 = ((int(math.floor((px + tolerance) / vs)) + 1) >> sh, (int(math.floor((py + tolerance) / vs)) + 1) >> sh,
          (int(math.floor((pz + tolerance) / vs)) + 1) >> sh)
    res = view.block_resolution
    found = False
    for bx in range(b0[0], b1[0] + 1):
        for by in range(b0[1], b1[1] + 1):
            for bz in range(b0[2], b1[2] + 1):
                if not found and block_slot(view, bx * res, by * res, bz * res) >= 0:
                    found = True
    if not found:
        return False
    cx = int(round(px / vs))
    cy = int(round(py / vs))
    cz = int(round(pz / vs))
    t2 = tolerance * tolerance
    for k in range(offsets.shape[0]):
        ix, iy, iz = cx + offsets[k, 0], cy + offsets[k, 1], cz + offsets[k, 2]
        ex = ix * vs - px
        ey = iy * vs - py
        ez = iz * vs - pz
        if ex * ex + ey * ey + ez * ez > t2:
            continue
        idx = lookup(view, ix, iy, iz)
        if idx >= 0 and state[idx] == TSDF:
            return True
    return False


@njit(cache=True, error_model="numpy")
def frontier_keys(view, lo, hi, planar, blocks):
    """Packed keys (:func:`voxel_key`, with repeats) of the unseen voxels inside the
    bounds that are face-adjacent to a seen-free voxel of the blocks ``blocks`` (M, 3 block
    keys): the frontiers of Sec. V that these blocks' free voxels border, and the count of
    them each block gives (M,), in the order of ``blocks``.  With ``planar`` (the 2D slice)
    only in-layer neighbours count.  A block that does not exist, or whose voxels and face
    neighbours all lie outside the bounds, gives none; in a block all seen free
    (``block_free``) only the voxels on its faces can have an unseen neighbour, and a
    neighbour inside the same block is read without a look-up.  A block's keys depend on its
    own voxels and those of its six face-neighbour blocks only."""
    state, res, vs = view.state, view.block_resolution, view.voxel_size
    out = np.empty(1024, dtype=np.int64)
    counts = np.zeros(blocks.shape[0], dtype=np.int64)
    n = 0
    m = res - 1
    r2 = res * res
    steps = FACE_STEPS
    n_steps = 4 if planar else 6  # x and y first: the slice's in-layer neighbours
    for q in range(blocks.shape[0]):
        bx, by, bz = blocks[q, 0] * res, blocks[q, 1] * res, blocks[q, 2] * res
        slot = block_slot(view, bx, by, bz)
        if slot < 0:
            continue
        # The block and its face neighbours (one voxel around it) against the bounds.
        if not ((bx - 1) * vs <= hi[0] and (bx + res) * vs >= lo[0] and (by - 1) * vs <= hi[1]
                and (by + res) * vs >= lo[1] and (bz - 1) * vs <= hi[2] and (bz + res) * vs >= lo[2]):
            continue
        first = n
        base = slot * res * r2
        free = view.block_free[slot]
        # Every face neighbour of the block's voxels inside the bounds (the one-voxel shell
        # around it is): no voxel of it needs the test (a voxel's centre, index times vs, is
        # monotone in the index).
        inside = (lo[0] <= (bx - 1) * vs and (bx + res) * vs <= hi[0] and lo[1] <= (by - 1) * vs
                  and (by + res) * vs <= hi[1] and lo[2] <= (bz - 1) * vs and (bz + res) * vs <= hi[2])
        for l in range(res * r2):
            if state[base + l] != SEEN_FREE:
                continue
            lx, ly, lz = l & m, (l // res) & m, l // r2
            if free and 0 < lx < m and 0 < ly < m and 0 < lz < m:
                continue  # every face neighbour is in this block, and seen free
            ix, iy, iz = bx + lx, by + ly, bz + lz
            for s in range(n_steps):
                jx, jy, jz = ix + steps[s, 0], iy + steps[s, 1], iz + steps[s, 2]
                if not inside and not in_bounds(lo, hi, jx * vs, jy * vs, jz * vs):
                    continue
                kx, ky, kz = lx + steps[s, 0], ly + steps[s, 1], lz + steps[s, 2]
                if 0 <= kx < res and 0 <= ky < res and 0 <= kz < res:
                    idx = base + (kz * res + ky) * res + kx  # in the same block
                else:
                    idx = lookup(view, jx, jy, jz)
                if idx >= 0 and state[idx] != UNKNOWN:
                    continue
                if n == out.shape[0]:
                    grown = np.empty(2 * n, dtype=np.int64)
                    grown[:n] = out
                    out = grown
                out[n] = voxel_key(jx, jy, jz)
                n += 1
        counts[q] = n - first
    return out[:n], counts


@njit(cache=True, parallel=True, error_model="numpy")
def visible_unknown(kind, params, poses, min_range, max_range, view, region, stride):
    """The volumetric gain of next-best-view planning (Bircher et al. 2016): for each view
    (world from sensor, (V, 4, 4)), the number of unknown voxels inside the bounds whose
    centre lies in the sensor's field of view (:func:`project`) at a z-depth in
    ``[min_range, max_range]`` and whose line of sight from the sensor origin crosses no
    occupied voxel (a TSDF voxel with mean <= 0, behind a surface).  Unknown voxels do not
    block the line of sight (NBVP's optimistic rule).  Only voxels whose indices are
    multiples of ``stride`` are tested, each standing for ``stride^dim`` voxels.  In the
    planar mode (the region's ``layer_z`` a number) the voxels of the slice are tested as if at the
    sensor's height."""
    n = poses.shape[0]
    out = np.zeros(n)
    lo, hi, layer_z = region.lo, region.hi, region.layer_z
    for v in prange(n):
        out[v] = _visible_unknown_one(v, kind, params, poses, min_range, max_range, view, lo, hi, layer_z, stride)
    return out


@njit(cache=True, error_model="numpy")
def _visible_unknown_one(v, kind, params, poses, min_range, max_range, view, lo, hi, layer_z, stride):
    vs, state = view.voxel_size, view.state
    planar = layer_z == layer_z
    R = poses[v, :3, :3]
    ox, oy, oz = poses[v, 0, 3], poses[v, 1, 3], poses[v, 2, 3]
    # The lattice box around the origin within range and bounds.
    i_lo = np.empty(3, dtype=np.int64)
    i_hi = np.empty(3, dtype=np.int64)
    origin = (ox, oy, oz)
    for a in range(3):
        first = max(origin[a] - max_range, lo[a])
        last = min(origin[a] + max_range, hi[a])
        i_lo[a] = int(math.ceil(first / vs / stride)) * stride
        i_hi[a] = int(math.floor(last / vs / stride)) * stride
    if planar:
        i_lo[2] = i_hi[2] = int(round(layer_z / vs))
    count = 0
    for iz in range(i_lo[2], i_hi[2] + 1, stride):
        for iy in range(i_lo[1], i_hi[1] + 1, stride):
            for ix in range(i_lo[0], i_hi[0] + 1, stride):
                # In view: project the centre into the sensor frame.
                px, py = ix * vs, iy * vs
                pz = oz if planar else iz * vs
                dx, dy, dz = px - ox, py - oy, pz - oz
                xc = R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz
                yc = R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz
                zc = R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz
                if zc < min_range or zc > max_range:
                    continue
                _, _, ok = project(kind, params, xc, yc, zc, 0.5 * vs)
                if not ok:
                    continue
                # Unknown: no block, or never observed.
                idx = lookup(view, ix, iy, iz)
                if idx >= 0 and state[idx] != UNKNOWN:
                    continue
                if not _hidden(ox, oy, oz, dx, dy, dz, ix, iy, iz, planar, view):
                    count += 1
    return count * float(stride) ** (2 if planar else 3)


@njit(cache=True, inline="always", error_model="numpy")
def _hidden(ox, oy, oz, dx, dy, dz, ix, iy, iz, planar, view):
    """Whether an occupied voxel (a TSDF voxel with mean <= 0, behind a surface) lies on the
    line of sight from ``(ox, oy, oz)`` to the voxel ``(ix, iy, iz)`` at offset ``(dx, dy,
    dz)``: samples every half voxel, the voxel itself left out (planar: in its layer)."""
    vs, mean, state = view.voxel_size, view.mean, view.state
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    steps = int(math.ceil(dist / (0.5 * vs)))
    for k in range(1, steps):
        t = k / steps
        jx = int(round((ox + t * dx) / vs))
        jy = int(round((oy + t * dy) / vs))
        jz = iz if planar else int(round((oz + t * dz) / vs))
        if jx == ix and jy == iy and jz == iz:
            continue
        j = lookup(view, jx, jy, jz)
        if j >= 0 and state[j] == TSDF and mean[j] <= 0.0:
            return True
    return False


@njit(cache=True, inline="always", error_model="numpy")
def _in_sight(ox, oy, oz, target, min_range, max_range, slope, view, planar):
    """Whether a level turn in place at ``(ox, oy, oz)`` sees the voxel centred at ``target``
    (3,): at a horizontal distance in ``[min_range, max_range]``, inside the vertical half
    field of view (``|dz| <= slope * distance``; planar: the slice, no elevation) and with a
    line of sight that crosses no occupied voxel (:func:`_hidden`; unknown voxels do not
    block it, the optimistic rule of NBVP and FUEL)."""
    vs = view.voxel_size
    ix = int(round(target[0] / vs))
    iy = int(round(target[1] / vs))
    iz = int(round(target[2] / vs))
    dx, dy = ix * vs - ox, iy * vs - oy
    dz = 0.0 if planar else iz * vs - oz
    h = math.sqrt(dx * dx + dy * dy)
    if h < min_range or h > max_range or abs(dz) > slope * h:
        return False
    return not _hidden(ox, oy, oz, dx, dy, dz, ix, iy, iz, planar, view)


@njit(cache=True, parallel=True, error_model="numpy")
def visible_targets(origins, targets, min_range, max_range, slope, view, planar):
    """For each origin (V, 3), how many of the voxels whose centres are ``targets`` (T, 3) a
    level turn in place there sees (:func:`_in_sight`)."""
    n = origins.shape[0]
    out = np.zeros(n, dtype=np.int64)
    for v in prange(n):
        count = 0
        for k in range(targets.shape[0]):
            if _in_sight(origins[v, 0], origins[v, 1], origins[v, 2], targets[k], min_range, max_range, slope, view,
                         planar):
                count += 1
        out[v] = count
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def targets_in_sight(origin, targets, min_range, max_range, slope, view, planar):
    """Which of the voxels whose centres are ``targets`` (T, 3) a level turn in place at
    ``origin`` (3,) sees (:func:`_in_sight`): a bool per target."""
    out = np.zeros(targets.shape[0], dtype=np.bool_)
    for k in prange(targets.shape[0]):
        out[k] = _in_sight(origin[0], origin[1], origin[2], targets[k], min_range, max_range, slope, view, planar)
    return out


@njit(cache=True, error_model="numpy")
def seen_and_precisions(slots, r3, state, precision):
    """Over the blocks in buffer ``slots`` (``r3`` voxels each): the number of voxels seen at
    all (seen free or TSDF), and the precisions of the TSDF voxels, block by block in slot
    order and voxel by voxel in buffer order (the map's statistics, eq. 20 and Fig. 5)."""
    seen = 0
    n_tsdf = 0
    for b in range(slots.shape[0]):
        base = slots[b] * r3
        for k in range(r3):
            st = state[base + k]
            if st != UNKNOWN:
                seen += 1
                if st == TSDF:
                    n_tsdf += 1
    out = np.empty(n_tsdf, dtype=precision.dtype)
    n = 0
    for b in range(slots.shape[0]):
        base = slots[b] * r3
        for k in range(r3):
            if state[base + k] == TSDF:
                out[n] = precision[base + k]
                n += 1
    return seen, out


@njit(cache=True, inline="always", error_model="numpy")
def _wanted(st, which):
    return (st != UNKNOWN) if which < 0 else (st == which)


@njit(cache=True, error_model="numpy")
def select_voxels(keys, slots, res, state, which):
    """The voxels of the blocks ``keys`` (M, 3) at buffer ``slots`` (M,) whose state is
    ``which`` (-1: any but unknown): their voxel indices (N, 3) and flat buffer indices (N,),
    block by block in the given order and voxel by voxel in buffer order."""
    r3 = res * res * res
    m = res - 1
    count = 0  # first the number selected, then the selection
    for b in range(slots.shape[0]):
        block = state[slots[b] * r3:(slots[b] + 1) * r3]
        count += np.count_nonzero(block != UNKNOWN) if which < 0 else np.count_nonzero(block == which)
    idx = np.empty((count, 3), dtype=np.int64)
    flat = np.empty(count, dtype=np.int64)
    n = 0
    for b in range(slots.shape[0]):
        base = slots[b] * r3
        for k in range(r3):
            if _wanted(state[base + k], which):
                idx[n, 0] = keys[b, 0] * res + (k & m)
                idx[n, 1] = keys[b, 1] * res + ((k // res) & m)
                idx[n, 2] = keys[b, 2] * res + k // (res * res)
                flat[n] = base + k
                n += 1
    return idx, flat


@njit(cache=True, error_model="numpy")
def mesh_closure(view, idx, mean, trunc_pos, normal_corrected):
    """The voxels that mesh extraction lets take part beside the TSDF voxels ``idx`` (N, 3
    voxel indices, means ``mean`` (N,) float32), and the value each proposes
    (:meth:`GaussianTSDF._extract_volume_mesh` says why): ``(front, front_value, behind,
    behind_value)``, flat buffer indices and float32 values, one entry per voxel and face step
    (:data:`FACE_STEPS`) that proposes, voxel by voxel in the given order and step by step.

    ``front``: the seen-free face neighbour ``f = v + s`` of a voxel ``v`` less than a voxel
    behind its surface (``-vs < mu_v <= 0``), where the voxel ``b = v - s`` opposite is
    unknown, deeper (a smaller mean) or seen free with ``mu_v > -0.75 vs``; it proposes
    ``vs + mu_v``.  ``behind``: the unknown neighbour ``u = v - s`` of a voxel ``v`` with
    ``|mu_v| < trunc_pos / 2`` whose opposite ``o = v + s`` is known, where the field extended
    linearly across ``v`` is negative there (``mu_v - rise``, the rise ``mu_o - mu_v`` to a TSDF
    ``o``; to a seen-free ``o`` a voxel (normal-corrected) or ``max(vs, trunc_pos - mu_v)``
    (eq. (7)'s values along the ray)) and the crossing lies within half the rise of ``v``
    (half a voxel, normal-corrected).  Arithmetic in float32, as the map stores it."""
    vs = view.voxel_size
    state, mean_buf = view.state, view.mean
    f_vs, f_near, f_free_min = np.float32(vs), np.float32(0.5 * trunc_pos), np.float32(-0.75 * vs)
    f_half_vs, f_trunc, half = np.float32(0.5 * vs), np.float32(trunc_pos), np.float32(0.5)
    steps = FACE_STEPS
    n, k = idx.shape[0], steps.shape[0]
    front = np.empty(n * k, dtype=np.int64)
    front_value = np.empty(n * k, dtype=np.float32)
    behind = np.empty(n * k, dtype=np.int64)
    behind_value = np.empty(n * k, dtype=np.float32)
    nf = 0
    nb = 0
    for i in range(n):
        mu = mean[i]
        x, y, z = idx[i, 0], idx[i, 1], idx[i, 2]
        near = mu <= 0.0 and mu > -f_vs
        ahead = abs(mu) < f_near
        if not (near or ahead):
            continue
        for j in range(k):
            sx, sy, sz = steps[j, 0], steps[j, 1], steps[j, 2]
            ahead_flat = lookup(view, x + sx, y + sy, z + sz)
            back_flat = lookup(view, x - sx, y - sy, z - sz)
            ahead_state = state[ahead_flat] if ahead_flat >= 0 else UNKNOWN
            back_state = state[back_flat] if back_flat >= 0 else UNKNOWN
            if near and ahead_state == SEEN_FREE:
                if (back_state == UNKNOWN or (back_state == TSDF and mean_buf[back_flat] < mu)
                        or (back_state == SEEN_FREE and mu > f_free_min)):
                    front[nf] = ahead_flat
                    front_value[nf] = f_vs + mu
                    nf += 1
            if ahead and back_state == UNKNOWN and back_flat >= 0 and (ahead_state == TSDF or ahead_state == SEEN_FREE):
                if normal_corrected:
                    rise = mean_buf[ahead_flat] - mu if ahead_state == TSDF else f_vs
                    near_crossing = abs(mu) < f_half_vs
                else:
                    rise = mean_buf[ahead_flat] - mu if ahead_state == TSDF else max(f_vs, f_trunc - mu)
                    near_crossing = abs(mu) < half * rise
                extended = mu - rise
                if extended < 0.0 and near_crossing:
                    behind[nb] = back_flat
                    behind_value[nb] = extended
                    nb += 1
    return front[:nf], front_value[:nf], behind[:nb], behind_value[:nb]


#: The exact sum's bins (:func:`exact_sum`): a float64 is ``m * 2^(k + _SUM_EXP_LO)`` with an
#: integer ``|m| < 2^53`` and ``k`` in ``[0, 2098)`` (subnormals included), plus room for carries.
_SUM_EXP_LO = -1126
_SUM_BINS = 2098 + 64
_SUM_ADDS = 1000  # additions of |m| < 2^53 a bin takes before its carry (int64 holds 2^63)


@njit(cache=True, error_model="numpy")
def exact_sum_bins(x):
    """The finite float64 values ``x`` summed without rounding, as integer bins: the sum is
    ``sum_k bins[k] * 2^(k + _SUM_EXP_LO)``.  Each value's integer mantissa goes to the bin of
    its exponent; a bin that has taken ``_SUM_ADDS`` of them carries its bits above 2^32
    into the bin 32 above (one addition there)."""
    bins = np.zeros(_SUM_BINS, dtype=np.int64)
    adds = np.zeros(_SUM_BINS, dtype=np.int64)
    for v in x:
        if v == 0.0:
            continue
        m, e = math.frexp(v)  # v = m 2^e, 0.5 <= |m| < 1
        k = e - 53 - _SUM_EXP_LO
        bins[k] += np.int64(m * 9007199254740992.0)  # m 2^53, exact
        adds[k] += 1
        while adds[k] >= _SUM_ADDS:
            hi = bins[k] >> 32
            bins[k] -= hi << 32
            adds[k] = 0
            k += 32
            bins[k] += hi
            adds[k] += 1
    return bins


def exact_sum_scaled(x: np.ndarray) -> int | None:
    """The exact sum of the float64 values ``x`` times ``2^-_SUM_EXP_LO``, an integer (sums of
    these are exact too: the map keeps its entropy's total block by block this way); None
    where a value is not finite."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    if not np.isfinite(x).all():
        return None
    bins = exact_sum_bins(x)
    total = 0
    for k in np.flatnonzero(bins):
        total += int(bins[k]) << int(k)
    return total


def scaled_to_float(total: int) -> float:
    """The float64 nearest ``total * 2^_SUM_EXP_LO`` (correctly rounded: Python's integer true
    division), for a total of :func:`exact_sum_scaled`."""
    return total / (1 << -_SUM_EXP_LO)


def exact_sum(x: np.ndarray) -> float:
    """``math.fsum(x)``, the correctly rounded sum of float64 values, from
    :func:`exact_sum_bins` (15x faster on the office map's 0.7 million terms, README
    "Planning speed"): the bins' integer total divided by a power of two is correctly
    rounded too, so the result is fsum's, bit for bit.  Non-finite values go to fsum itself."""
    total = exact_sum_scaled(x)
    return math.fsum(np.asarray(x, dtype=np.float64)) if total is None else scaled_to_float(total)
