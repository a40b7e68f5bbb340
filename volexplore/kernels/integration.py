"""Numba kernels of the Gaussian TSDF's hot paths (projective association and the
Kalman update of Sec. III-A).  The Python side (:mod:`volexplore.tsdf`) owns the
Open3D voxel block grid; these kernels read and write its attribute buffers in
place through zero-copy numpy views.

Sensor models are passed as a small float64 parameter vector so that one kernel
serves both sensors:

* ``PINHOLE``: ``(fx, fy, cx, cy, width, height, quadratic)``; image coordinates are
  pixel coordinates ``(u, v)``.
* ``ROW``: ``(theta_0, dtheta, num_rays, quadratic)``; the image coordinate ``u`` is the
  fractional ray index ``(atan2(x, z) - theta_0) / dtheta`` and ``v = 0``.

``quadratic`` (the last entry) selects the depth noise model: 1 for eq. (23),
``lambda(z^2) = noise_coeff * z^2``; 0 for a constant ``lambda = noise_coeff``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from .voxels import SEEN_FREE, TSDF, UNKNOWN

# Sensor models (the parameter vectors above).
PINHOLE = 0
ROW = 1

#: Side of the square pixel tiles used to bound depth over a block's footprint.
TILE = 8

class BandModel(NamedTuple):
    """The measurement model of the integration (Sec. III-A and III-C), which the prediction
    repeats voxel for voxel: the truncation band, the variance taper, the sensor's depth noise
    and the association's rules (:class:`volexplore.tsdf.GaussianTSDF` documents each)."""

    trunc_pos: float  #: m in front of the surface
    trunc_neg: float  #: m behind it (perpendicular to it where ``corrected``)
    taper_eps: float  #: the taper's epsilon (Sec. III-C), m
    noise_coeff: float  #: the depth noise's coefficient (eq. 23, or the constant model's metres)
    depth_jump: float  #: m: interpolated rays that differ by more are an occlusion edge
    corrected: bool  #: the normal-corrected band (else eq. (7) as printed)
    incidence_floor: float  #: the least incidence factor of a corrected band


#: m: a voxel nearer than a block's nearest depth minus trunc_pos by this much is in front of
#: every surface around it by more than trunc_pos, whatever the rounding (see integrate_blocks).
CLEAR_MARGIN = 1e-6

#: The most tiles of a block octant's footprint for which the integration bounds the octant
#: by its own tiles (nearer the camera the blocks' own bounds serve).  The office's octants
#: span 18-110 tiles (10th-90th percentile); 400 took the blocks' kernel 13-24 % faster, 36
#: only 5 % (README, "Integration speed").
PART_TILES = 400

# Block modes of the integration (see candidate_blocks).
FULL = np.uint8(0)
ALL_FREE = np.uint8(1)
IN_FRONT = np.uint8(2)


@njit(cache=True, inline="always", error_model="numpy")
def project(kind, params, xc, yc, zc, half_voxel):
    """Image coordinates ``(u, v)`` of a camera-frame point, and whether it is in view."""
    if zc <= 0.0:
        return 0.0, 0.0, False
    if kind == PINHOLE:
        u = params[0] * xc / zc + params[2]
        v = params[1] * yc / zc + params[3]
        ok = u >= 0.0 and u <= params[4] - 1.0 and v >= 0.0 and v <= params[5] - 1.0
        return u, v, ok
    # Row sensor: the voxel must straddle the sensor plane y = 0 (its slab is one voxel thick).
    u = (math.atan2(xc, zc) - params[0]) / params[1]
    ok = abs(yc) <= half_voxel and u >= 0.0 and u <= params[2] - 1.0
    return u, 0.0, ok


# Outcomes of the projective association.
NO_MEASUREMENT = 0  # no usable ray around the voxel
FAR_ONLY = 1  # only rays that saw nothing within range (REP 117 +inf)
MEASURED = 2


@njit(cache=True, inline="always", error_model="numpy")
def associate(kind, params, img, u, v, xc, zc, noise_coeff, depth_jump):
    """Projective association of eq. (6)-(7) for a voxel at camera-frame ``(xc, ., zc)``
    projecting to image coordinates ``(u, v)`` of the depth image ``img`` (H, W).

    The measurement is interpolated from the nearest rays: bilinearly over four pixels
    for the camera, from the two rays around it (linearly in the homogeneous image
    plane, eq. 6) for the row sensor.  Returns ``(status, z_hat, zeta^2)`` with
    ``zeta^2 = sum_k alpha_k^2 lambda(z_k^2)^2`` (eq. 7), the weights renormalised over
    the rays that returned.  Where their depths differ by more than ``depth_jump`` the
    voxel sits at an occlusion edge and takes the nearest ray alone (interpolating
    across it would put a surface in mid-air)."""
    r0, c0, fu, fv = _interpolation(kind, params, img, u, v, xc, zc)
    # The neighbours, unrolled: (r0, c0), (r0, c0 + 1), then the row below (camera only).
    quadratic = quadratic_noise(kind, params)
    acc = (0.0, 0.0, 0.0, np.inf, -np.inf, -1.0, 0.0, False)
    acc = _neighbour(acc, img[r0, c0], (1.0 - fu) * (1.0 - fv), noise_coeff, quadratic)
    acc = _neighbour(acc, img[r0, c0 + 1], fu * (1.0 - fv), noise_coeff, quadratic)
    if kind == PINHOLE:
        acc = _neighbour(acc, img[r0 + 1, c0], (1.0 - fu) * fv, noise_coeff, quadratic)
        acc = _neighbour(acc, img[r0 + 1, c0 + 1], fu * fv, noise_coeff, quadratic)
    wsum, zsum, wl2, dmin, dmax, best_w, best_d, far = acc
    if wsum <= 0.0:
        return (FAR_ONLY if far else NO_MEASUREMENT), 0.0, 0.0
    if dmax - dmin > depth_jump:
        lam = noise_std(best_d, noise_coeff, quadratic)
        return MEASURED, best_d, lam * lam
    return MEASURED, zsum / wsum, wl2 / (wsum * wsum)


@njit(cache=True, inline="always", error_model="numpy")
def _interpolation(kind, params, img, u, v, xc, zc):
    """The rays that :func:`associate` interpolates: the top-left pixel ``(r0, c0)`` of the
    neighbours and the fractions ``(fu, fv)`` towards the next column and row (``fv = 0`` for
    the row sensor, whose fraction is linear in the homogeneous image plane, eq. 6)."""
    h_img, w_img = img.shape
    c0 = min(int(u), w_img - 2)
    r0 = 0
    fv = 0.0
    if kind == PINHOLE:
        r0 = min(int(v), h_img - 2)
        fu = u - c0
        fv = v - r0
    else:
        t0 = math.tan(params[0] + c0 * params[1])
        t1 = math.tan(params[0] + (c0 + 1) * params[1])
        fu = min(max((xc / zc - t0) / (t1 - t0), 0.0), 1.0)
    return r0, c0, fu, fv


@njit(cache=True, inline="always", error_model="numpy")
def association_status(kind, params, img, u, v, xc, zc):
    """The status alone of :func:`associate` (``MEASURED``, ``FAR_ONLY`` or
    ``NO_MEASUREMENT``), for a voxel known to lie in front of every surface around it, by
    more than the positive truncation: there it decides whether the voxel is seen free."""
    r0, c0, fu, fv = _interpolation(kind, params, img, u, v, xc, zc)
    far = False
    for k in range(4 if kind == PINHOLE else 2):
        wk = (fu if k & 1 else 1.0 - fu) * (fv if k & 2 else 1.0 - fv)
        if wk <= 0.0:
            continue
        d = img[r0 + (k >> 1), c0 + (k & 1)]
        if d == np.inf:
            far = True
        elif d == d and d != -np.inf:
            return MEASURED
    return FAR_ONLY if far else NO_MEASUREMENT


@njit(cache=True, error_model="numpy")
def focal(kind, params):
    """Pixels per unit of the image plane: ``fx`` of a camera, ``1 / dtheta`` of a row sensor."""
    return params[0] if kind == PINHOLE else 1.0 / params[1]


@njit(cache=True, inline="always", error_model="numpy")
def quadratic_noise(kind, params):
    """The last entry of ``params``: 1 for the depth noise of eq. (23), 0 for a constant one."""
    return params[6] if kind == PINHOLE else params[3]


@njit(cache=True, inline="always", error_model="numpy")
def noise_std(d, noise_coeff, quadratic):
    """lambda(z^2) of eq. (5): ``noise_coeff * z^2`` (eq. 23) or the constant ``noise_coeff``."""
    return noise_coeff * d * d if quadratic > 0.0 else noise_coeff


@njit(cache=True, error_model="numpy")
def _neighbour(acc, d, wk, noise_coeff, quadratic):
    """Fold one neighbouring ray (depth ``d``, interpolation weight ``wk``) into the
    accumulators ``(wsum, zsum, wl2, dmin, dmax, best_w, best_d, far)`` of :func:`associate`."""
    wsum, zsum, wl2, dmin, dmax, best_w, best_d, far = acc
    if wk <= 0.0:
        return acc
    if d == np.inf:
        return wsum, zsum, wl2, dmin, dmax, best_w, best_d, True
    if d != d or d == -np.inf:
        return acc
    lam = noise_std(d, noise_coeff, quadratic)
    if wk > best_w:
        best_w = wk
        best_d = d
    return wsum + wk, zsum + wk * d, wl2 + wk * wk * lam * lam, min(dmin, d), max(dmax, d), best_w, best_d, far


@njit(cache=True, inline="always", error_model="numpy")
def tapered(zeta2, hk, trunc_neg, taper_eps):
    """The weighted measurement variance ``w zeta^2`` of Sec. III-C: ``w = 1`` for
    ``h > -epsilon``, ``w = (delta - epsilon) / (h + delta)`` for ``-delta < h < -epsilon``
    (``delta`` = the negative truncation): the linear weight taper of [7]."""
    if hk < -taper_eps:
        return zeta2 * (trunc_neg - taper_eps) / (hk + trunc_neg)
    return zeta2


#: Widest stencil (pixels each side) of the incidence estimate.
INCIDENCE_STENCIL_MAX = 12

#: Voxels of depth beyond a foot (plus a pixel and the noise) that show it in free space.
FOOT_TOLERANCE = 2.0


@njit(cache=True, parallel=True, error_model="numpy")
def incidence_factors(kind, params, depth2d, voxel_size, floor, noise_coeff):
    """Per pixel of a (H, W) depth image (the row sensor's is (1, N)), the incidence
    factor ``c = |n . rho| / |n|`` of its ray ``rho`` (homogeneous, ``e3^T rho = 1``) on the
    normal ``n`` of the surface it hit, estimated from the depth image alone; at least
    ``floor``.

    ``c`` is the distance perpendicular to the surface per metre of the z-depth
    difference ``h`` of eq. (7): ``c h`` is the normal-corrected signed distance that
    :func:`integrate_blocks` truncates and stores.  ``c = 1`` on a fronto-parallel surface
    (there ``h`` is the perpendicular distance), ``c = |rho| cos(theta)`` in general,
    small at grazing incidence.  The surface's tangents are finite differences of the
    back-projected points over a stencil of about four voxels at the pixel's depth (at
    least one pixel, at most :data:`INCIDENCE_STENCIL_MAX`), central where the two sides
    agree and one-sided at a crease (the more oblique side); a side across a depth jump (more than the steepest surface ``floor`` allows,
    plus the noise of ``noise_coeff``, eq. 23) is shortened or left out.  Pixels without a
    valid return, or without a neighbour on the same surface on either side, get 1 (eq. 7
    unchanged).

    Returns ``(factors (H, W), normals (H, W, 3))``: the unit normals, sensor frame, facing
    the sensor (zero where there is none), for the foot check of :func:`integrate_blocks`."""
    h, w = depth2d.shape
    out = np.ones((h, w), dtype=np.float32)
    normals = np.zeros((h, w, 3), dtype=np.float32)
    f = focal(kind, params)
    for r in prange(h):
        _incidence_row(kind, params, depth2d, r, f, voxel_size, floor, noise_coeff, out, normals)
    return out, normals


@njit(cache=True, error_model="numpy")
def _incidence_row(kind, params, depth2d, r, f, voxel_size, floor, noise_coeff, out, normals):
    """Row ``r`` of :func:`incidence_factors` (a plain function, as :func:`_integrate_block`:
    inlined into the ``prange`` loop, numba's parfor transformation compiled the stencil
    differently depending on which kernels had been compiled before, and the factors, hence
    the maps, differed between processes)."""
    for c in range(depth2d.shape[1]):
        out[r, c], normals[r, c, 0], normals[r, c, 1], normals[r, c, 2] = surface_normal(
            kind, params, depth2d, r, c, f, voxel_size, floor, noise_coeff)


@njit(cache=True, error_model="numpy")
def _back_project(kind, params, depth2d, r, c):
    """The sensor-frame point of pixel (r, c) and whether its depth is a valid return."""
    d = depth2d[r, c]
    if not (d > 0.0 and d < np.inf):  # NaN, +-inf and 0 are not returns
        return 0.0, 0.0, 0.0, False
    if kind == PINHOLE:
        return d * (c - params[2]) / params[0], d * (r - params[3]) / params[1], d, True
    return d * math.tan(params[0] + c * params[1]), 0.0, d, True


@njit(cache=True, error_model="numpy")
def _side(kind, params, depth2d, r, c, dr, dc, k, z0, slope, noise):
    """The point ``j`` pixels from (r, c) along (dr, dc), for the largest ``j`` of
    ``k, k // 4, 1`` whose depth is a return on the same surface: its z-depth differs from
    ``z0`` by at most ``j * slope`` (the steepest surface the floor allows) plus the noise.
    Returns ``(x, y, z, j)``, ``j = 0`` when even the next pixel is across a jump."""
    h, w = depth2d.shape
    j = k
    while True:
        rr, cc = r + j * dr, c + j * dc
        if 0 <= rr < h and 0 <= cc < w:
            x, y, z, ok = _back_project(kind, params, depth2d, rr, cc)
            if ok and abs(z - z0) <= j * slope + noise:
                return x, y, z, j
        if j == 1:
            return 0.0, 0.0, 0.0, 0
        j = max(1, j // 4)


@njit(cache=True, error_model="numpy")
def _tangent(kind, params, depth2d, r, c, dr, dc, k, x0, y0, z0, slope, noise):
    """The surface tangent at pixel (r, c) along the image step (dr, dc), per pixel:
    central difference where both sides agree, else (a crease: a wall meeting the floor)
    the side that moves most, the more oblique surface, whose band must be the wider; a
    side across a depth jump (an occlusion edge) is shortened or left out (:func:`_side`)."""
    xa, ya, za, ja = _side(kind, params, depth2d, r, c, -dr, -dc, k, z0, slope, noise)
    xb, yb, zb, jb = _side(kind, params, depth2d, r, c, dr, dc, k, z0, slope, noise)
    if ja > 0:
        mx, my, mz = (x0 - xa) / ja, (y0 - ya) / ja, (z0 - za) / ja  # backward
    if jb > 0:
        px, py, pz = (xb - x0) / jb, (yb - y0) / jb, (zb - z0) / jb  # forward
    if ja > 0 and jb > 0:
        nm = math.sqrt(mx * mx + my * my + mz * mz)
        npl = math.sqrt(px * px + py * py + pz * pz)
        ex, ey, ez = px - mx, py - my, pz - mz
        if math.sqrt(ex * ex + ey * ey + ez * ez) <= 0.5 * max(nm, npl):
            return mx + px, my + py, mz + pz, True
        if nm >= npl:
            return mx, my, mz, True
        return px, py, pz, True
    if ja > 0:
        return mx, my, mz, True
    if jb > 0:
        return px, py, pz, True
    return 0.0, 0.0, 0.0, False


@njit(cache=True, error_model="numpy")
def surface_normal(kind, params, depth2d, r, c, f, voxel_size, floor, noise_coeff):
    """``(c, nx, ny, nz)`` of pixel (r, c): its incidence factor (:func:`incidence_factors`)
    and the unit normal of the surface it hit, sensor frame, facing the sensor; ``(1, 0, 0, 0)``
    where the depth image gives no estimate."""
    x0, y0, z0, ok = _back_project(kind, params, depth2d, r, c)
    if not ok:
        return 1.0, 0.0, 0.0, 0.0
    k = int(4.0 * voxel_size * f / z0 + 0.5)
    k = min(max(k, 1), INCIDENCE_STENCIL_MAX)
    # A surface with incidence factor c changes z-depth by at most z / (c f) per pixel;
    # more than that (at the floor, plus three noise deviations of a difference) is a jump.
    slope = z0 / (max(floor, 0.05) * f)
    noise = 4.25 * noise_std(z0, noise_coeff, quadratic_noise(kind, params))
    ux, uy, uz, ok_u = _tangent(kind, params, depth2d, r, c, 0, 1, k, x0, y0, z0, slope, noise)
    if not ok_u:
        return 1.0, 0.0, 0.0, 0.0
    if kind == PINHOLE:
        vx, vy, vz, ok_v = _tangent(kind, params, depth2d, r, c, 1, 0, k, x0, y0, z0, slope, noise)
        if not ok_v:
            return 1.0, 0.0, 0.0, 0.0
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
    else:  # the row's plane: the normal is the tangent turned by 90 degrees about y
        nx, ny, nz = -uz, 0.0, ux
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn <= 0.0:
        return 1.0, 0.0, 0.0, 0.0
    dot = nx * x0 + ny * y0 + nz * z0
    s = -1.0 / nn if dot > 0.0 else 1.0 / nn  # unit, facing the sensor (n . P < 0)
    return max(floor, abs(dot) / (nn * z0)), nx * s, ny * s, nz * s  # c = |n . rho| / |n|, rho = P / z


@njit(cache=True, error_model="numpy")
def foot_seen_free(kind, params, depth2d, normals, u, v, xc, yc, zc, dk, c, voxel_size, noise_coeff):
    """Whether the depth image shows the foot of a voxel on its surface in free space.

    The voxel at camera-frame ``(xc, yc, zc)`` lies ``dk`` (normal-corrected) behind the surface
    that the ray through image coordinates ``(u, v)`` hit; its foot on that surface's plane is
    ``P - dk n`` (``n`` the pixel's unit normal, facing the sensor).  Past the end of an
    obliquely seen face (a table's edge) the foot hangs in the air beyond it, and the ray
    through the foot returns from farther away: more than two voxels (:data:`FOOT_TOLERANCE`) plus one pixel's depth change
    at incidence ``c`` and three noise deviations, or nothing within range.  A foot outside the
    image, occluded or without a return cannot be checked and is not reported free."""
    r = int(v + 0.5) if kind == PINHOLE else 0
    col = int(u + 0.5)
    nx, ny, nz = normals[r, col, 0], normals[r, col, 1], normals[r, col, 2]
    fx, fy, fz = xc - dk * nx, yc - dk * ny, zc - dk * nz
    uf, vf, ok = project(kind, params, fx, fy, fz, 0.5 * voxel_size)
    if not ok:
        return False
    d = depth2d[int(vf + 0.5) if kind == PINHOLE else 0, int(uf + 0.5)]
    f = focal(kind, params)
    quadratic = quadratic_noise(kind, params)
    return d - fz > FOOT_TOLERANCE * voxel_size + fz / (c * f) + 3.0 * noise_std(fz, noise_coeff, quadratic)  # NaN: False


@njit(cache=True, inline="always", error_model="numpy")
def incidence_at(kind, factors, u, v):
    """The incidence factor (:func:`incidence_factors`) of the pixel nearest to image
    coordinates ``(u, v)``."""
    if kind == PINHOLE:
        return np.float64(factors[int(v + 0.5), int(u + 0.5)])
    return np.float64(factors[0, int(u + 0.5)])


@njit(cache=True, error_model="numpy")
def clear_blocks(slots, r3, mean, precision, state):
    """Reset the voxels of newly allocated block slots (Open3D leaves them uninitialised)."""
    for s in slots:
        base = s * r3
        mean[base:base + r3] = 0.0
        precision[base:base + r3] = 0.0
        state[base:base + r3] = UNKNOWN


@njit(cache=True, error_model="numpy")
def depth_tiles(depth2d, factors, corrected, free_range):
    """Per-tile min and max of the valid depths of a (H, W) image, whether every
    pixel of the tile is valid, and the smallest incidence factor (``factors``, see
    :func:`incidence_factors`; 1 where the map is not ``corrected``) of the tile.  Tiles without a valid pixel get min=inf,
    max=-inf.  ``+inf`` pixels (REP 117: nothing within range) count as returns at
    ``free_range``."""
    h, w = depth2d.shape
    th = (h + TILE - 1) // TILE
    tw = (w + TILE - 1) // TILE
    tmin = np.full((th, tw), np.inf, dtype=np.float32)
    tmax = np.full((th, tw), -np.inf, dtype=np.float32)
    tall = np.ones((th, tw), dtype=np.bool_)
    tfactor = np.ones((th, tw), dtype=np.float32)
    for ti in range(th):
        _tile_row(depth2d, factors, corrected, free_range, ti, tmin, tmax, tall, tfactor)
    return tmin, tmax, tall, tfactor


@njit(cache=True, error_model="numpy")
def _tile_row(depth2d, factors, corrected, free_range, ti, tmin, tmax, tall, tfactor):
    h, w = depth2d.shape
    r0, r1 = ti * TILE, min(h, (ti + 1) * TILE)
    for tj in range(tmin.shape[1]):
        lo = np.float32(np.inf)
        hi = np.float32(-np.inf)
        every = True
        cmin = np.float32(1.0)
        for r in range(r0, r1):
            for c in range(tj * TILE, min(w, (tj + 1) * TILE)):
                if corrected:
                    cmin = min(cmin, factors[r, c])
                d = depth2d[r, c]
                if d == np.inf:
                    d = free_range
                if d == d and d != -np.inf:
                    lo = min(lo, d)
                    hi = max(hi, d)
                else:
                    every = False
        tmin[ti, tj] = lo
        tmax[ti, tj] = hi
        tall[ti, tj] = every
        tfactor[ti, tj] = cmin


@njit(cache=True, inline="always", error_model="numpy")
def tile_bounds(tmin, tmax, tall, tfactor, c0, c1, r0, r1):
    """Over the tiles (:func:`depth_tiles`) that cover the pixels ``[c0, c1] x [r0, r1]``: the
    nearest and farthest depth, the smallest incidence factor and whether every pixel is valid."""
    dmax = -np.inf
    dmin = np.inf
    cmin = 1.0
    valid = True
    for ti in range(r0 // TILE, r1 // TILE + 1):
        for tj in range(c0 // TILE, c1 // TILE + 1):
            dmax = max(dmax, tmax[ti, tj])
            dmin = min(dmin, tmin[ti, tj])
            cmin = min(cmin, tfactor[ti, tj])
            valid = valid and tall[ti, tj]
    return dmin, dmax, cmin, valid


@njit(cache=True, error_model="numpy")
def box_footprint(kind, params, rot, trans, x0, y0, z0, sx, sy, sz, w, h):
    """The image footprint of the axis-aligned box ``[x0, x0 + sx] x [y0, y0 + sy] x
    [z0, z0 + sz]`` (world frame; ``rot``/``trans`` map world points into the sensor
    frame) in a ``w x h`` image: the pixel rectangle ``[c0, c1] x [r0, r1]`` spanned by
    its corners (clipped; the whole image when the box straddles the image plane),
    whether it lies wholly inside the image, whether it straddles the image plane, and
    the box's ranges of sensor-frame z and y."""
    umin = np.inf
    umax = -np.inf
    vmin = np.inf
    vmax = -np.inf
    zmin = np.inf
    zmax = -np.inf
    ymin = np.inf
    ymax = -np.inf
    behind = False
    for corner in range(8):
        px = x0 + (sx if corner & 1 else 0.0)
        py = y0 + (sy if corner & 2 else 0.0)
        pz = z0 + (sz if corner & 4 else 0.0)
        xc = rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz + trans[0]
        yc = rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz + trans[1]
        zc = rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz + trans[2]
        zmin = min(zmin, zc)
        zmax = max(zmax, zc)
        ymin = min(ymin, yc)
        ymax = max(ymax, yc)
        if zc <= 1e-6:
            behind = True
            continue
        if kind == PINHOLE:
            u = params[0] * xc / zc + params[2]
            v = params[1] * yc / zc + params[3]
        else:
            u = (math.atan2(xc, zc) - params[0]) / params[1]
            v = 0.0
        umin = min(umin, u)
        umax = max(umax, u)
        vmin = min(vmin, v)
        vmax = max(vmax, v)
    if behind:
        return 0, w - 1, 0, h - 1, False, True, zmin, zmax, ymin, ymax
    inside = umin >= 0.0 and umax <= w - 1.0 and vmin >= 0.0 and vmax <= h - 1.0
    return (max(0, int(math.floor(umin))), min(w - 1, int(math.ceil(umax))), max(0, int(math.floor(vmin))),
            min(h - 1, int(math.ceil(vmax))), inside, False, zmin, zmax, ymin, ymax)


@njit(cache=True, error_model="numpy")
def candidate_blocks(kind, params, rot, trans, depth2d, tmin, tmax, tall, tfactor, key_lo, key_hi,
                     block_size, trunc_pos, trunc_neg, layer_lo, layer_hi, voxel_size):
    """Block keys (M, 3) inside ``[key_lo, key_hi]`` that the depth image can touch:
    some voxel of the block projects into the image in front of, or within the
    negative truncation behind, a measured surface (along the ray the negative band
    reaches ``trunc_neg / c`` at incidence factor ``c``, see :func:`integrate_blocks`).
    ``rot``/``trans`` map world points into the sensor frame.  Conservative: it never
    misses a block.

    Also returns a mode per block: ``ALL_FREE`` when *every* voxel of it is seen free
    (the block projects wholly inside the image onto valid pixels, all farther than
    its far side plus ``trunc_pos``), ``IN_FRONT`` when it lies in front of every
    surface over its footprint (its voxels can only be marked seen free), else ``FULL``."""
    h, w = depth2d.shape
    nx = key_hi[0] - key_lo[0] + 1
    ny = key_hi[1] - key_lo[1] + 1
    nz = key_hi[2] - key_lo[2] + 1
    out = np.empty((nx * ny * nz, 3), dtype=np.int32)
    block_mode = np.zeros(nx * ny * nz, dtype=np.uint8)  # block mode: FULL, ALL_FREE or IN_FRONT
    # Nearest and farthest depth over the footprint, and the reach of the negative band along its rays.
    block_depth = np.zeros((nx * ny * nz, 3), dtype=np.float64)
    count = 0
    half_voxel = 0.5 * voxel_size
    # A cheap first test on each block's bounding sphere: behind the sensor, beyond the
    # farthest depth, or (camera) wholly outside one side plane of the view frustum.
    radius = 0.5 * math.sqrt(3.0) * block_size
    z_far = tmax.max() + trunc_neg / tfactor.min()
    planes = np.zeros((4, 3))  # unit normals (x, y, z) of the side planes, pointing inwards
    if kind == PINHOLE:
        planes[0, 0], planes[0, 2] = params[0], params[2]  # u >= 0
        planes[1, 0], planes[1, 2] = -params[0], w - 1.0 - params[2]  # u <= w - 1
        planes[2, 1], planes[2, 2] = params[1], params[3]  # v >= 0
        planes[3, 1], planes[3, 2] = -params[1], h - 1.0 - params[3]  # v <= h - 1
        for k in range(4):
            planes[k] /= math.sqrt(planes[k, 0] ** 2 + planes[k, 1] ** 2 + planes[k, 2] ** 2)
    for bx in range(key_lo[0], key_hi[0] + 1):
        for by in range(key_lo[1], key_hi[1] + 1):
            for bz in range(key_lo[2], key_hi[2] + 1):
                # Voxel centres of block b span [b*B, b*B + B - voxel]; pad by half a voxel.
                lo_z_world = bz * block_size - half_voxel
                hi_z_world = bz * block_size + block_size - half_voxel
                if hi_z_world < layer_lo or lo_z_world > layer_hi:
                    continue
                px = (bx + 0.5) * block_size - half_voxel
                py = (by + 0.5) * block_size - half_voxel
                pz = (bz + 0.5) * block_size - half_voxel
                sx = rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz + trans[0]
                sy = rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz + trans[1]
                sz = rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz + trans[2]
                if sz + radius <= 0.0 or sz - radius > z_far:
                    continue
                if kind == PINHOLE and (
                        planes[0, 0] * sx + planes[0, 2] * sz < -radius
                        or planes[1, 0] * sx + planes[1, 2] * sz < -radius
                        or planes[2, 1] * sy + planes[2, 2] * sz < -radius
                        or planes[3, 1] * sy + planes[3, 2] * sz < -radius):
                    continue  # no voxel of it projects into the image
                (c0, c1, r0, r1, inside, behind, zmin, zmax, ymin, ymax) = box_footprint(
                    kind, params, rot, trans, bx * block_size - half_voxel, by * block_size - half_voxel,
                    bz * block_size - half_voxel, block_size, block_size, block_size, w, h)
                if kind == ROW and (ymin > half_voxel or ymax < -half_voxel):
                    continue
                if zmax <= 0.0:
                    continue  # entirely behind the sensor
                if c0 > c1 or r0 > r1:
                    continue
                # Nearest and farthest surface over the footprint (tiles are conservative).
                dmin, dmax, cmin, valid = tile_bounds(tmin, tmax, tall, tfactor, c0, c1, r0, r1)
                if dmax == -np.inf:
                    continue
                neg_reach = trunc_neg / cmin
                if zmin > dmax + neg_reach:
                    continue
                if zmax + trunc_pos < dmin:
                    # In front of every surface over its footprint: only seen-free marking.
                    wholly = (kind == PINHOLE and inside and valid and layer_lo == -np.inf
                              and layer_hi == np.inf)
                    block_mode[count] = ALL_FREE if wholly else IN_FRONT
                block_depth[count, 0] = dmin
                block_depth[count, 1] = dmax
                block_depth[count, 2] = neg_reach
                out[count, 0] = bx
                out[count, 1] = by
                out[count, 2] = bz
                count += 1
    return out[:count], block_mode[:count], block_depth[:count]


@njit(cache=True, parallel=True, error_model="numpy")
def integrate_blocks(kind, params, rot, trans, depth2d, factors, normals, tiles, blocks, buffers, model, layer_lo,
                     layer_hi, free_range):
    """Projective association (eq. 6-7) and the Kalman update (eq. 10-11) of every
    voxel of the given ``blocks = (keys, block_mode, block_depth, flat_base)``
    (:func:`candidate_blocks`; ``flat_base[b]`` is ``buf_index * block_res^3``), in place in
    ``buffers = (mean, precision, state, block_res, voxel_size)``, by the ``model``; ``tiles``
    are the depth image's (:func:`depth_tiles`).

    Per voxel, with ``h`` the interpolated depth minus the voxel's z-depth (eq. 7) and
    ``c`` the incidence factor of its nearest pixel (``factors``, :func:`incidence_factors`;
    ``c = 1``, eq. (7) as printed, where the map is not ``corrected``: ``factors`` is then
    not read), the normal-corrected distance ``d = c h`` (perpendicular to the surface):
    ``h > trunc_pos``: seen free, no SDF value; ``d > -trunc_neg`` and ``h <= trunc_pos``:
    TSDF update with the measurement ``d``, its variance ``w * zeta^2`` (eq. 7; the taper
    ``w`` of Sec. III-C taken at ``d``); ``d <= -trunc_neg``: occluded, untouched.  The
    projective ``h`` of an oblique ray overstates the distance to the surface by ``1 / c``;
    truncating ``h`` itself made the negative band only ``c trunc_neg`` thick, which left
    floors seen at grazing angles without an updated voxel below their zero crossing.
    ``zeta^2`` is kept unscaled (the variance of ``h``, at least that of ``d``).  The part of
    the band beyond ``trunc_neg`` along the ray (``h <= -trunc_neg < d``) does not take voxels
    that a ray has already passed (seen free), nor voxels whose foot on the surface lies
    where the depth image sees free space (:func:`foot_seen_free`, ``normals``
    from :func:`incidence_factors`): behind the end of an obliquely seen face (a door frame,
    a table's edge) the widened band would reach into free space and close a false lid.
    """
    for b in prange(blocks[0].shape[0]):
        _integrate_block(b, kind, params, rot, trans, depth2d, factors, normals, tiles, blocks, buffers, model,
                         layer_lo, layer_hi, free_range)


@njit(cache=True, error_model="numpy")
def _integrate_block(b, kind, params, rot, trans, depth2d, factors, normals, tiles, blocks, buffers, model, layer_lo,
                     layer_hi, free_range):
    """One block of :func:`integrate_blocks` (a plain function: numba's parfor
    transformation mis-handles this loop body when inlined into ``prange``).

    A camera's block is taken as its eight octants, each bounded by the tiles of its own
    footprint where that is small (:data:`PART_TILES`): an octant with no return around, or
    wholly behind the band, is skipped, and one in front of every surface around it is
    marked seen free without projecting its voxels (wholly inside the image over valid
    pixels) or takes only the association's status.  The octants' bounds are tighter than
    the block's and conservative by :data:`CLEAR_MARGIN`: the map is the one the voxels give
    one by one."""
    keys, block_mode, block_depth, flat_base = blocks
    mean, precision, state, block_res, voxel_size = buffers
    trunc_pos, trunc_neg = model[0], model[1]
    base = flat_base[b]
    mode = block_mode[b]
    if mode == ALL_FREE:
        _mark_seen_free(state, base, base + block_res * block_res * block_res)
        return
    far_limit = block_depth[b, 1] + block_depth[b, 2]
    near_limit = block_depth[b, 0] - trunc_pos
    block_bounds = (mode, far_limit, near_limit, near_limit - CLEAR_MARGIN)
    if kind != PINHOLE or block_res % 2 == 1:
        _integrate_part(b, 0, 0, 0, block_res, block_bounds, kind, params, rot, trans, depth2d, factors, normals,
                        blocks, buffers, model, layer_lo, layer_hi, free_range)
        return
    h, w = depth2d.shape
    half = block_res // 2
    side = half * voxel_size
    unbounded = layer_lo == -np.inf and layer_hi == np.inf
    for octant in range(8):
        lx0, ly0, lz0 = (octant & 1) * half, ((octant >> 1) & 1) * half, (octant >> 2) * half
        # The octant's box: its voxel centres padded by half a voxel.
        (c0, c1, r0, r1, inside, behind, zmin, zmax, _, _) = box_footprint(
            kind, params, rot, trans, (keys[b, 0] * block_res + lx0 - 0.5) * voxel_size,
            (keys[b, 1] * block_res + ly0 - 0.5) * voxel_size, (keys[b, 2] * block_res + lz0 - 0.5) * voxel_size,
            side, side, side, w, h)
        bounds = block_bounds
        if not behind:
            if zmax <= 0.0 or c0 > c1 or r0 > r1:
                continue  # no voxel of it projects into the image
            if (r1 // TILE - r0 // TILE + 1) * (c1 // TILE - c0 // TILE + 1) <= PART_TILES:
                dmin, dmax, cmin, valid = tile_bounds(tiles[0], tiles[1], tiles[2], tiles[3], c0, c1, r0, r1)
                if dmax == -np.inf:
                    continue  # no return around it
                part_far = dmax + trunc_neg / cmin + CLEAR_MARGIN
                if zmin > part_far:
                    continue  # behind the band over its whole footprint: occluded
                clear = max(near_limit, dmin - trunc_pos) - CLEAR_MARGIN
                if zmax < clear:
                    if inside and valid and unbounded:  # every voxel of it is seen free
                        for lz in range(lz0, lz0 + half):
                            for ly in range(ly0, ly0 + half):
                                row = base + (lz * block_res + ly) * block_res + lx0
                                _mark_seen_free(state, row, row + half)
                        continue
                    bounds = (IN_FRONT, min(far_limit, part_far), clear, clear)
                else:
                    bounds = (mode, min(far_limit, part_far), clear, clear)
        _integrate_part(b, lx0, ly0, lz0, half, bounds, kind, params, rot, trans, depth2d, factors, normals, blocks,
                        buffers, model, layer_lo, layer_hi, free_range)


@njit(cache=True, inline="always", error_model="numpy")
def _mark_seen_free(state, start, stop):
    """Mark the unknown voxels of flat range ``[start, stop)`` seen free."""
    for i in range(start, stop):
        if state[i] == UNKNOWN:
            state[i] = SEEN_FREE


@njit(cache=True, error_model="numpy")
def _integrate_part(b, lx0, ly0, lz0, n, bounds, kind, params, rot, trans, depth2d, factors, normals, blocks, buffers,
                    model, layer_lo, layer_hi, free_range):
    """The voxels ``[lx0, lx0 + n) x [ly0, ly0 + n) x [lz0, lz0 + n)`` of block ``b``, one by one,
    within ``bounds = (mode, far_limit, near_limit, clear_limit)``: beyond ``far_limit`` a voxel
    is behind every surface around (untouched), nearer than ``near_limit`` in front of all of
    them (untouched once seen), nearer than ``clear_limit`` in front by more than
    ``trunc_pos`` wherever a ray returned (seen free where some ray around it returned)."""
    keys, block_mode, block_depth, flat_base = blocks
    mean, precision, state, block_res, voxel_size = buffers
    trunc_pos, trunc_neg, taper_eps, noise_coeff, depth_jump, corrected, _ = model
    mode, far_limit, near_limit, clear_limit = bounds
    half_voxel = 0.5 * voxel_size
    base = flat_base[b]
    ox = keys[b, 0] * block_res
    oy = keys[b, 1] * block_res
    oz = keys[b, 2] * block_res
    for lz in range(lz0, lz0 + n):
        pz = (oz + lz) * voxel_size
        if pz < layer_lo or pz > layer_hi:
            continue
        for ly in range(ly0, ly0 + n):
            py = (oy + ly) * voxel_size
            for lx in range(lx0, lx0 + n):
                idx = base + (lz * block_res + ly) * block_res + lx
                if mode == IN_FRONT and state[idx] != UNKNOWN:
                    continue  # already seen, in front of every surface: skip before transforming
                px = (ox + lx) * voxel_size
                xc = rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz + trans[0]
                yc = rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz + trans[1]
                zc = rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz + trans[2]
                # Depth bounds over the footprint decide many voxels without projecting:
                # behind every surface (untouched), or in front of all of them and already seen.
                if zc > far_limit or (zc < near_limit and state[idx] != UNKNOWN):
                    continue
                u, v, ok = project(kind, params, xc, yc, zc, half_voxel)
                if not ok:
                    continue
                if mode == IN_FRONT or zc < clear_limit:
                    # In front of every surface around by more than trunc_pos (h > trunc_pos
                    # wherever a ray returned): only whether some ray around it returned matters.
                    status = association_status(kind, params, depth2d, u, v, xc, zc)
                    if (status == MEASURED or (status == FAR_ONLY and zc <= free_range)) and state[idx] == UNKNOWN:
                        state[idx] = SEEN_FREE
                    continue
                status, zhat, zeta2 = associate(kind, params, depth2d, u, v, xc, zc, noise_coeff, depth_jump)
                if status == NO_MEASUREMENT:
                    continue
                if status == FAR_ONLY:
                    # In front of a ray that saw nothing within range: seen free.
                    if zc <= free_range and state[idx] == UNKNOWN:
                        state[idx] = SEEN_FREE
                    continue
                hk = zhat - zc
                if hk > trunc_pos:
                    if state[idx] == UNKNOWN:
                        state[idx] = SEEN_FREE
                    continue
                # normal-corrected: perpendicular to the surface
                ck = incidence_at(kind, factors, u, v) if corrected else 1.0
                dk = hk * ck
                if dk <= -trunc_neg:
                    continue  # behind the band: occluded
                if hk <= -trunc_neg and (state[idx] == SEEN_FREE or foot_seen_free(
                        kind, params, depth2d, normals, u, v, xc, yc, zc, dk, ck, voxel_size, noise_coeff)):
                    continue  # the band's widened part: not where a ray passed, nor past the surface's end
                meas_prec = 1.0 / tapered(zeta2, dk, trunc_neg, taper_eps)
                if state[idx] != TSDF:
                    # First observation initialises the voxel with the measurement.
                    mean[idx] = dk
                    precision[idx] = meas_prec
                    state[idx] = TSDF
                else:
                    # Kalman update (eq. 10), in the information form of eq. (11).
                    old_prec = np.float64(precision[idx])
                    new_prec = old_prec + meas_prec
                    mean[idx] = mean[idx] + (dk - mean[idx]) * (meas_prec / new_prec)
                    precision[idx] = new_prec
