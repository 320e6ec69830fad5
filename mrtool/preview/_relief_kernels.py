"""Numba kernels of the relief renderer: ray / depth-field intersection, filtered lookups, shading.

All @njit functions that the two entry kernels (:func:`intersect_kernel`, :func:`render_kernel`)
call live in this module, so numba's cache never keeps a stale callee. Python code calls them only
through :mod:`mrtool.preview.relief`.

The depth field
---------------
Each depth layer is the bilinear interpolation of its texel centres, repeated toroidally (the same
surface the AO ground truth uses, docs/conventions.md). In a layer's cell coordinates X = s W - 1/2,
Y = (1 - t) H - 1/2, texel (row, col) sits at (X, Y) = (col, row) and cell (r, c) spans
[c, c + 1] x [r, r + 1]. A ray is parametrised by its depth d (0 = the polygon, 1 = deepest):
X(d) = X0 + kx d, Y(d) = Y0 + ky d. Along a ray, inside one cell, the bilinear patch is a quadratic
in d, so the first crossing is solved exactly; a stack of layers (Eq. 2, weights summing to 1) is a
sum of quadratics between the cell boundaries of all layers.

Exact search (one depth layer): maximum-mipmap traversal (Tevs, Ihrke and Seidel 2008; here the
pyramid holds minimum *depth*, i.e. maximum height): level 0 holds each cell's shallowest corner
(a bilinear patch's extremes lie at its corners), each level above the minimum of 2x2 nodes. A node
whose shallowest point lies below the ray is skipped whole; at level 0 the quadratic is solved. It
never skips a crossing, however thin the feature.

Linear search (Policarpo, Oliveira and Comba 2005): `steps` equal depth steps from the polygon to
d = 1, then `refine` bisections between the last sample above and the first below the surface.
"""

import math

import numpy as np

from mrtool import jit as _jit
from mrtool.threads import import_numba

nb = import_numba()
_jit.watch()   # a compilation is announced on a terminal and timed apart (issue 13)

#: Direction bias (texel units) when locating the cell of a point on a cell boundary, so that the
#: cell the ray is entering is taken. Far below any texel, far above float64 rounding of X ~ 1e5.
_CELL_BIAS = 1e-7
#: Safety cap on traversal steps per ray (a grazing ray crosses at most a few thousand cells).
_MAX_ITER = 200000


@nb.njit(cache=True, nogil=True, inline="always")
def _wrap(a, n):
    if a >= 0 and a < n:
        return a
    r = a % n
    return r


@nb.njit(cache=True, nogil=True, inline="always")
def _corners(fx, fy, h, w):
    """Columns c0, c1 and rows r0, r1 (wrapped) of the bilinear cell whose lower corner is the
    texel (floor(x), floor(y)) = (fx, fy)."""
    c0 = _wrap(int(fx), w)
    r0 = _wrap(int(fy), h)
    c1 = c0 + 1
    if c1 == w:
        c1 = 0
    r1 = r0 + 1
    if r1 == h:
        r1 = 0
    return c0, c1, r0, r1


@nb.njit(cache=True, nogil=True)
def _cell_quadratic(dflat, off, h, w, X, Y, kx, ky, d):
    """Locate the cell of point (X, Y) (moving along (kx, ky)) and return the bilinear depth along
    the ray inside it as A0 + A1 tau + A2 tau^2 (tau = depth travelled from d), plus the depth at
    which the ray leaves the cell."""
    bx = _CELL_BIAS if kx > 0 else (-_CELL_BIAS if kx < 0 else 0.0)
    by = _CELL_BIAS if ky > 0 else (-_CELL_BIAS if ky < 0 else 0.0)
    fx = math.floor(X + bx)
    fy = math.floor(Y + by)
    u0 = X - fx
    v0 = Y - fy
    c0, c1, r0, r1 = _corners(fx, fy, h, w)
    d00 = dflat[off + r0 * w + c0]
    d10 = dflat[off + r0 * w + c1]
    d01 = dflat[off + r1 * w + c0]
    d11 = dflat[off + r1 * w + c1]
    a = d00
    b = d10 - d00
    c = d01 - d00
    e = d00 - d10 - d01 + d11
    A0 = a + b * u0 + c * v0 + e * u0 * v0
    A1 = b * kx + c * ky + e * (u0 * ky + v0 * kx)
    A2 = e * kx * ky
    tx = math.inf
    if kx > 0:
        tx = (1.0 - u0) / kx
    elif kx < 0:
        tx = -u0 / kx
    ty = math.inf
    if ky > 0:
        ty = (1.0 - v0) / ky
    elif ky < 0:
        ty = -v0 / ky
    return A0, A1, A2, d + min(tx, ty)


@nb.njit(cache=True, nogil=True)
def _first_root(F0, F1, F2, tau_max):
    """Smallest tau in [0, tau_max] with F0 + F1 tau + F2 tau^2 >= 0, or -1 if none."""
    if F0 >= 0.0:
        return 0.0
    lim = tau_max * (1.0 + 1e-12) + 1e-12
    best = -1.0
    if abs(F2) < 1e-14:
        if F1 > 0.0:
            t = -F0 / F1
            if t <= lim:
                best = t
    else:
        disc = F1 * F1 - 4.0 * F2 * F0
        if disc >= 0.0:
            sq = math.sqrt(disc)
            q = -0.5 * (F1 + (sq if F1 >= 0.0 else -sq))
            best = math.inf
            if q != 0.0:
                t1 = q / F2
                t2 = F0 / q
                if t1 >= 0.0 and t1 <= lim and t1 < best:
                    best = t1
                if t2 >= 0.0 and t2 <= lim and t2 < best:
                    best = t2
            if best == math.inf:
                best = -1.0
    if best > tau_max:
        best = tau_max
    return best


@nb.njit(cache=True, nogil=True)
def _trace_stack_range(dflat, doff, dh, dw, dwt, X0, Y0, kx, ky, nl, d_start, d_end):
    """Exact first crossing in [d_start, d_end) with the weighted sum of nl bilinear layers, walking
    every layer's cell boundaries; -1 if none (1.0 once the ray reaches the deepest depth)."""
    d = d_start
    for _ in range(_MAX_ITER):
        if d >= 1.0:
            return 1.0
        if d >= d_end:
            return -1.0
        F0 = d
        F1 = 1.0
        F2 = 0.0
        seg = d_end if d_end < 1.0 else 1.0
        for i in range(nl):
            A0, A1, A2, de = _cell_quadratic(dflat, doff[i], dh[i], dw[i], X0[i] + kx[i] * d,
                                             Y0[i] + ky[i] * d, kx[i], ky[i], d)
            wgt = dwt[i]
            F0 -= wgt * A0
            F1 -= wgt * A1
            F2 -= wgt * A2
            if de < seg:
                seg = de
        tau = _first_root(F0, F1, F2, seg - d)
        if tau >= 0.0:
            return d + tau
        d = seg
    return d


@nb.njit(cache=True, nogil=True, inline="always")
def _node_min(mflat, off, mw_, h, w, level, X, Y, kx, ky, d):
    """Shallowest depth of the level-`level` node of one layer holding point (X, Y), and the depth at
    which the ray leaves that node."""
    bx = _CELL_BIAS if kx > 0 else (-_CELL_BIAS if kx < 0 else 0.0)
    by = _CELL_BIAS if ky > 0 else (-_CELL_BIAS if ky < 0 else 0.0)
    fx = math.floor(X + bx)
    fy = math.floor(Y + by)
    cx = _wrap(int(fx), w)
    cy = _wrap(int(fy), h)
    nx = cx >> level
    ny = cy >> level
    size = 1 << level
    x_lo = fx - cx + nx * size
    x_hi = x_lo + size
    if x_hi > fx - cx + w:
        x_hi = fx - cx + w
    y_lo = fy - cy + ny * size
    y_hi = y_lo + size
    if y_hi > fy - cy + h:
        y_hi = fy - cy + h
    tx = math.inf
    if kx > 0:
        tx = (x_hi - X) / kx
    elif kx < 0:
        tx = (x_lo - X) / kx
    ty = math.inf
    if ky > 0:
        ty = (y_hi - Y) / ky
    elif ky < 0:
        ty = (y_lo - Y) / ky
    return mflat[off + ny * mw_ + nx], d + min(tx, ty)


@nb.njit(cache=True, nogil=True)
def _trace_stack(dflat, doff, dh, dw, dwt, mflat, moff, mw, level, X0, Y0, kx, ky, nl, d_start):
    """Exact first crossing with a layer stack. With level >= 0, regions where the ray stays above
    sum_i w_i min_i (each layer's shallowest point in its level-`level` node: a lower bound of the
    Eq. 2 depth there) are stepped over whole; the rest is walked cell by cell."""
    if level < 0:
        return _trace_stack_range(dflat, doff, dh, dw, dwt, X0, Y0, kx, ky, nl, d_start, 2.0)
    d = d_start
    for _ in range(_MAX_ITER):
        if d >= 1.0:
            return 1.0
        bound = 0.0
        end = 2.0
        for i in range(nl):
            m, e = _node_min(mflat, moff[i], mw[i], dh[i], dw[i], level, X0[i] + kx[i] * d,
                             Y0[i] + ky[i] * d, kx[i], ky[i], d)
            bound += dwt[i] * m
            if e < end:
                end = e
        if d < bound:
            d = bound if bound < end else end
            continue
        r = _trace_stack_range(dflat, doff, dh, dw, dwt, X0, Y0, kx, ky, nl, d, end)
        if r >= 0.0:
            return r
        d = end
    return d


@nb.njit(cache=True, nogil=True)
def _trace_mip(dflat, doff, dh, dw, mflat, moff, mh, mw, nlev, X0, Y0, kx, ky, d_start):
    """Exact first crossing with one bilinear layer, by maximum-mipmap traversal."""
    h = dh
    w = dw
    d = d_start
    top = nlev - 1
    if mflat[moff[top]] > d:
        d = mflat[moff[top]]  # nothing anywhere is shallower than the global minimum
    level = top - 1 if top > 0 else 0
    for _ in range(_MAX_ITER):
        if d >= 1.0:
            return 1.0
        X = X0 + kx * d
        Y = Y0 + ky * d
        if level == 0:
            A0, A1, A2, de = _cell_quadratic(dflat, doff, h, w, X, Y, kx, ky, d)
            end = de if de < 1.0 else 1.0
            tau = _first_root(d - A0, 1.0 - A1, -A2, end - d)
            if tau >= 0.0:
                return d + tau
            d = de
            if top > 0:
                level = 1
            continue
        m, d_exit = _node_min(mflat, moff[level], mw[level], h, w, level, X, Y, kx, ky, d)
        if d < m:
            if m < d_exit:
                d = m
                level -= 1
            else:
                d = d_exit
                if level < top - 1:
                    level += 1
        else:
            level -= 1
    return d


@nb.njit(cache=True, nogil=True)
def _depth_at(dflat, doff, dh, dw, dwt, X0, Y0, kx, ky, nl, d):
    """Combined bilinear depth (Eq. 2) under the ray at depth parameter d."""
    tot = 0.0
    for i in range(nl):
        h = dh[i]
        w = dw[i]
        X = X0[i] + kx[i] * d
        Y = Y0[i] + ky[i] * d
        fx = math.floor(X)
        fy = math.floor(Y)
        u = X - fx
        v = Y - fy
        c0, c1, r0, r1 = _corners(fx, fy, h, w)
        o = doff[i]
        val = ((1 - u) * (1 - v) * dflat[o + r0 * w + c0] + u * (1 - v) * dflat[o + r0 * w + c1]
               + (1 - u) * v * dflat[o + r1 * w + c0] + u * v * dflat[o + r1 * w + c1])
        tot += dwt[i] * val
    return tot


@nb.njit(cache=True, nogil=True)
def _trace_linear(dflat, doff, dh, dw, dwt, X0, Y0, kx, ky, nl, d_start, steps, refine):
    """Linear search from d_start to 1 in `steps` steps, then `refine` bisections."""
    lo = d_start
    hi = 1.0
    span = 1.0 - d_start
    found = False
    for i in range(1, steps + 1):
        di = d_start + span * i / steps
        if di >= _depth_at(dflat, doff, dh, dw, dwt, X0, Y0, kx, ky, nl, di):
            hi = di
            found = True
            break
        lo = di
    if not found:
        hi = 1.0
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        if mid >= _depth_at(dflat, doff, dh, dw, dwt, X0, Y0, kx, ky, nl, mid):
            hi = mid
        else:
            lo = mid
    return hi


@nb.njit(cache=True, nogil=True)
def _trace(mode, dflat, doff, dh, dw, dwt, dlow, mflat, moff, mh, mw, nlev, X0, Y0, kx, ky, nl,
           d_start, steps, refine):
    if mode == 1:
        return _trace_linear(dflat, doff, dh, dw, dwt, X0, Y0, kx, ky, nl, d_start, steps, refine)
    if nl == 1 and nlev > 0:
        return _trace_mip(dflat, doff[0], dh[0], dw[0], mflat, moff, mh, mw, nlev, X0[0], Y0[0],
                          kx[0], ky[0], d_start)
    ds = d_start if d_start > dlow else dlow
    # a stack: nlev - 1 is the pyramid level stored per layer in mflat (nlev = 0: no pyramid)
    return _trace_stack(dflat, doff, dh, dw, dwt, mflat, moff, mw, nlev - 1, X0, Y0, kx, ky, nl, ds)


@nb.njit(cache=True, nogil=True)
def _ray_coeffs(s0, t0, sd, td, dtile, dh, dw, nl, X0, Y0, kx, ky):
    """Per-layer cell coordinates of the ray s(d) = s0 + sd d, t(d) = t0 + td d."""
    for i in range(nl):
        sc = dtile[i]
        X0[i] = s0 * sc * dw[i] - 0.5
        Y0[i] = (1.0 - t0 * sc) * dh[i] - 0.5
        kx[i] = sd * sc * dw[i]
        ky[i] = -td * sc * dh[i]


@nb.njit(cache=True, parallel=True)
def intersect_kernel(mode, dflat, doff, dh, dw, dwt, dtile, dlow, mflat, moff, mh, mw, nlev,
                     s0, t0, sd, td, steps, refine, out):
    """Hit depth of each ray (s0, t0, sd, td) against the depth stack (tests, benchmarks)."""
    nl = dh.shape[0]
    for k in nb.prange(s0.shape[0]):
        X0 = np.empty(nl)
        Y0 = np.empty(nl)
        kx = np.empty(nl)
        ky = np.empty(nl)
        _ray_coeffs(s0[k], t0[k], sd[k], td[k], dtile, dh, dw, nl, X0, Y0, kx, ky)
        out[k] = _trace(mode, dflat, doff, dh, dw, dwt, dlow, mflat, moff, mh, mw, nlev, X0, Y0,
                        kx, ky, nl, 0.0, steps, refine)


@nb.njit(cache=True, nogil=True)
def _bilerp3(flat, off, h, w, s, t, out, o3):
    """Bilinear, wrapped lookup of a 3-channel level at texture point (s, t); adds into out."""
    x = s * w - 0.5
    y = (1.0 - t) * h - 0.5
    fx = math.floor(x)
    fy = math.floor(y)
    u = x - fx
    v = y - fy
    c0, c1, r0, r1 = _corners(fx, fy, h, w)
    w00 = (1 - u) * (1 - v) * o3
    w10 = u * (1 - v) * o3
    w01 = (1 - u) * v * o3
    w11 = u * v * o3
    for ch in range(3):
        out[ch] += (w00 * flat[off + (r0 * w + c0) * 3 + ch] + w10 * flat[off + (r0 * w + c1) * 3 + ch]
                    + w01 * flat[off + (r1 * w + c0) * 3 + ch] + w11 * flat[off + (r1 * w + c1) * 3 + ch])


@nb.njit(cache=True, nogil=True)
def _trilerp3(flat, offs, hs, ws, nlev, s, t, lod, out):
    """Trilinear (mip-mapped) lookup: out = 3 channels at (s, t) for level-of-detail lod."""
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    if not (lod > 0.0):
        _bilerp3(flat, offs[0], hs[0], ws[0], s, t, out, 1.0)
        return
    if lod >= nlev - 1:
        k = nlev - 1
        _bilerp3(flat, offs[k], hs[k], ws[k], s, t, out, 1.0)
        return
    k = int(lod)
    f = lod - k
    _bilerp3(flat, offs[k], hs[k], ws[k], s, t, out, 1.0 - f)
    _bilerp3(flat, offs[k + 1], hs[k + 1], ws[k + 1], s, t, out, f)


@nb.njit(cache=True, nogil=True)
def _solve3(T, B, N, v, out):
    """out = (a, b, c) with a T + b B + c N = v (Cramer's rule); returns False if singular."""
    det = (T[0] * (B[1] * N[2] - B[2] * N[1]) - B[0] * (T[1] * N[2] - T[2] * N[1])
           + N[0] * (T[1] * B[2] - T[2] * B[1]))
    if abs(det) < 1e-300:
        return False
    inv = 1.0 / det
    out[0] = (v[0] * (B[1] * N[2] - B[2] * N[1]) - B[0] * (v[1] * N[2] - v[2] * N[1])
              + N[0] * (v[1] * B[2] - v[2] * B[1])) * inv
    out[1] = (T[0] * (v[1] * N[2] - v[2] * N[1]) - v[0] * (T[1] * N[2] - T[2] * N[1])
              + N[0] * (T[1] * v[2] - T[2] * v[1])) * inv
    out[2] = (T[0] * (B[1] * v[2] - B[2] * v[1]) - B[0] * (T[1] * v[2] - T[2] * v[1])
              + v[0] * (T[1] * B[2] - T[2] * B[1])) * inv
    return True


@nb.njit(cache=True, nogil=True)
def _bary(pos, a, b, c, o, dx, dy, dz, out):
    """Barycentrics of where the ray o + l (dx, dy, dz) meets the plane of triangle (a, b, c)
    (Moller-Trumbore; extrapolated outside the triangle). False if the ray is parallel to it."""
    e1x = pos[b, 0] - pos[a, 0]
    e1y = pos[b, 1] - pos[a, 1]
    e1z = pos[b, 2] - pos[a, 2]
    e2x = pos[c, 0] - pos[a, 0]
    e2y = pos[c, 1] - pos[a, 1]
    e2z = pos[c, 2] - pos[a, 2]
    qx = dy * e2z - dz * e2y
    qy = dz * e2x - dx * e2z
    qz = dx * e2y - dy * e2x
    det = e1x * qx + e1y * qy + e1z * qz
    if det == 0.0 or not math.isfinite(det):
        return False
    inv = 1.0 / det
    tx = o[0] - pos[a, 0]
    ty = o[1] - pos[a, 1]
    tz = o[2] - pos[a, 2]
    u = (tx * qx + ty * qy + tz * qz) * inv
    rx = ty * e1z - tz * e1y
    ry = tz * e1x - tx * e1z
    rz = tx * e1y - ty * e1x
    v = (dx * rx + dy * ry + dz * rz) * inv
    out[0] = 1.0 - u - v
    out[1] = u
    out[2] = v
    return True


@nb.njit(cache=True, nogil=True)
def _horizon_at(hz, s, t, az):
    """sin(horizon elevation) at texture point (s, t) (bilinear, wrapped) and azimuth az in units
    of 45 degrees, [0, 8) (linear between the two nearest of the map's 8 azimuths); hz (H, W, 8)
    from :func:`mrtool.ao.bake_ao_outputs`."""
    h, w = hz.shape[0], hz.shape[1]
    m0 = int(math.floor(az))
    fa = az - m0
    m0 = m0 % 8
    m1 = (m0 + 1) % 8
    x = s * w - 0.5
    y = (1.0 - t) * h - 0.5
    fx = math.floor(x)
    fy = math.floor(y)
    u = x - fx
    v = y - fy
    c0, c1, r0, r1 = _corners(fx, fy, h, w)
    out = 0.0
    for m, wm in ((m0, 1.0 - fa), (m1, fa)):
        out += wm * ((1 - u) * (1 - v) * hz[r0, c0, m] + u * (1 - v) * hz[r0, c1, m]
                     + (1 - u) * v * hz[r1, c0, m] + u * v * hz[r1, c1, m])
    return out


@nb.njit(cache=True, parallel=True)
def render_kernel(tri_id, pos, eye, tris, uv, tan, bit, nor,
                  cam_r, cam_u, cam_f, tanx, tany, light,
                  mode, dflat, doff, dh, dw, dwt, dtile, dlow, mflat, moff, mh, mw, nlev,
                  sflat, soff, sh, sw, snlev, stile, swn, sk, sao,
                  cflat, coff, ch, cw, cnlev,
                  depth_scale, tile, steps, refine, use_shadows, use_ao,
                  ambient, diffuse, specular, shininess, shadow_bias, min_cos, background,
                  rgb, aov, counters, hmap):
    """Shade every pixel: relief intersection, self-shadow ray, normal (Eq. 1), AO (Eq. 6), colour.

    use_shadows: 0 none, 1 a shadow ray through the relief, 2 the horizon map hmap (H, W, 8)
    (issue 17: the light is blocked where its elevation is below the horizon interpolated at its
    azimuth; hmap is ignored otherwise).

    rgb: (H, W, 3) linear output; aov: (H, W, 4) u, v, depth, hit; counters: (H, 2) per row,
    [shadow rays traced, pixels shaded].
    """
    h, w = tri_id.shape
    nl = dh.shape[0]
    ns = sh.shape[0]
    for i in nb.prange(h):
        X0 = np.empty(nl)
        Y0 = np.empty(nl)
        kx = np.empty(nl)
        ky = np.empty(nl)
        bc = np.empty(3)
        bc1 = np.empty(3)
        T = np.empty(3)
        B = np.empty(3)
        N = np.empty(3)
        D = np.empty(3)
        sol = np.empty(3)
        lsol = np.empty(3)
        smp = np.empty(3)
        nts = np.empty(3)
        n_shadow = 0
        n_shaded = 0
        for j in range(w):
            f = tri_id[i, j]
            if f < 0:
                for q in range(3):
                    rgb[i, j, q] = background
                for q in range(4):
                    aov[i, j, q] = 0.0
                continue
            n_shaded += 1
            a = tris[f, 0]
            b = tris[f, 1]
            c = tris[f, 2]
            px = j + 0.5
            py = i + 0.5
            # the view ray through the pixel centre, and its neighbours' for texture derivatives
            xx = (2.0 * px / w - 1.0) * tanx
            yy = (1.0 - 2.0 * py / h) * tany
            for q in range(3):
                D[q] = cam_f[q] + xx * cam_r[q] + yy * cam_u[q]
            if not _bary(pos, a, b, c, eye, D[0], D[1], D[2], bc):
                for q in range(3):
                    rgb[i, j, q] = background
                for q in range(4):
                    aov[i, j, q] = 0.0
                continue
            s0 = (bc[0] * uv[a, 0] + bc[1] * uv[b, 0] + bc[2] * uv[c, 0]) * tile
            t0 = (bc[0] * uv[a, 1] + bc[1] * uv[b, 1] + bc[2] * uv[c, 1]) * tile
            dsx = 0.0
            dtx = 0.0
            dsy = 0.0
            dty = 0.0
            ex = 2.0 * tanx / w
            if _bary(pos, a, b, c, eye, D[0] + ex * cam_r[0], D[1] + ex * cam_r[1], D[2] + ex * cam_r[2], bc1):
                dsx = (bc1[0] * uv[a, 0] + bc1[1] * uv[b, 0] + bc1[2] * uv[c, 0]) * tile - s0
                dtx = (bc1[0] * uv[a, 1] + bc1[1] * uv[b, 1] + bc1[2] * uv[c, 1]) * tile - t0
            ey = -2.0 * tany / h
            if _bary(pos, a, b, c, eye, D[0] + ey * cam_u[0], D[1] + ey * cam_u[1], D[2] + ey * cam_u[2], bc1):
                dsy = (bc1[0] * uv[a, 0] + bc1[1] * uv[b, 0] + bc1[2] * uv[c, 0]) * tile - s0
                dty = (bc1[0] * uv[a, 1] + bc1[1] * uv[b, 1] + bc1[2] * uv[c, 1]) * tile - t0
            rho = math.sqrt(max(dsx * dsx + dtx * dtx, dsy * dsy + dty * dty))
            for q in range(3):
                T[q] = (bc[0] * tan[a, q] + bc[1] * tan[b, q] + bc[2] * tan[c, q]) / tile
                B[q] = (bc[0] * bit[a, q] + bc[1] * bit[b, q] + bc[2] * bit[c, q]) / tile
                N[q] = bc[0] * nor[a, q] + bc[1] * nor[b, q] + bc[2] * nor[c, q]
            nn = math.sqrt(N[0] * N[0] + N[1] * N[1] + N[2] * N[2])
            dn = math.sqrt(D[0] * D[0] + D[1] * D[1] + D[2] * D[2])
            for q in range(3):
                D[q] /= dn
                N[q] /= nn
            if D[0] * N[0] + D[1] * N[1] + D[2] * N[2] > 0.0:
                for q in range(3):  # a back face: the relief lies behind it, seen from this side
                    N[q] = -N[q]
            # texture scale along the normal: the relief's unit of depth is one texture unit
            cx_ = T[1] * B[2] - T[2] * B[1]
            cy_ = T[2] * B[0] - T[0] * B[2]
            cz_ = T[0] * B[1] - T[1] * B[0]
            L = math.sqrt(math.sqrt(cx_ * cx_ + cy_ * cy_ + cz_ * cz_))
            for q in range(3):
                N[q] *= L
            if not _solve3(T, B, N, D, sol):
                for q in range(3):
                    rgb[i, j, q] = background
                for q in range(4):
                    aov[i, j, q] = 0.0
                continue
            # sol = (ds, dt, dn) per unit ray length in texture units; dn < 0 goes into the relief.
            dnrm = sol[2]
            lim = -min_cos * math.sqrt(sol[0] * sol[0] + sol[1] * sol[1] + dnrm * dnrm)
            if dnrm > lim:
                dnrm = lim  # grazing (or interpolated-normal back-facing) ray: clamp its slope
            sd = -sol[0] * depth_scale / dnrm
            td = -sol[1] * depth_scale / dnrm
            _ray_coeffs(s0, t0, sd, td, dtile, dh, dw, nl, X0, Y0, kx, ky)
            dhit = _trace(mode, dflat, doff, dh, dw, dwt, dlow, mflat, moff, mh, mw, nlev, X0, Y0,
                          kx, ky, nl, 0.0, steps, refine)
            sh_ = s0 + sd * dhit
            th_ = t0 + td * dhit
            aov[i, j, 0] = sh_
            aov[i, j, 1] = th_
            aov[i, j, 2] = dhit
            aov[i, j, 3] = 1.0
            # normal (Eq. 1) and AO (Eq. 6 per layer, multiplied) at the hit
            nts[0] = 0.0
            nts[1] = 0.0
            nts[2] = 0.0
            ao = 1.0
            for li in range(ns):
                sc = stile[li]
                lod = math.log2(max(rho * sc * max(sh[li, 0], sw[li, 0]), 1e-12))
                _trilerp3(sflat, soff[li], sh[li], sw[li], snlev[li], sh_ * sc, th_ * sc, lod, smp)
                nx = smp[0]
                ny = smp[1]
                nz = math.sqrt(max(0.0, 1.0 - nx * nx - ny * ny))
                k = sk[li]
                nx *= k
                ny *= k
                ln = math.sqrt(nx * nx + ny * ny + nz * nz)
                if ln > 0.0:
                    wn = swn[li] / ln
                    nts[0] += wn * nx
                    nts[1] += wn * ny
                    nts[2] += wn * nz
                if use_ao and sao[li] > 0.0:
                    ao *= smp[2]  # AO maps arrive rescaled (Eq. 6); meta-relief AO multiplies
            # tangent frame, orthonormalised (Gram-Schmidt), for the shading normal
            nn = math.sqrt(N[0] * N[0] + N[1] * N[1] + N[2] * N[2])
            n0 = N[0] / nn
            n1 = N[1] / nn
            n2 = N[2] / nn
            td_ = T[0] * n0 + T[1] * n1 + T[2] * n2
            t0_ = T[0] - td_ * n0
            t1_ = T[1] - td_ * n1
            t2_ = T[2] - td_ * n2
            tl = math.sqrt(t0_ * t0_ + t1_ * t1_ + t2_ * t2_)
            if tl > 0.0:
                t0_ /= tl
                t1_ /= tl
                t2_ /= tl
            b0 = n1 * t2_ - n2 * t1_
            b1 = n2 * t0_ - n0 * t2_
            b2 = n0 * t1_ - n1 * t0_
            if b0 * B[0] + b1 * B[1] + b2 * B[2] < 0.0:
                b0 = -b0
                b1 = -b1
                b2 = -b2
            wx = nts[0] * t0_ + nts[1] * b0 + nts[2] * n0
            wy = nts[0] * t1_ + nts[1] * b1 + nts[2] * n1
            wz = nts[0] * t2_ + nts[1] * b2 + nts[2] * n2
            wl = math.sqrt(wx * wx + wy * wy + wz * wz)
            if wl > 0.0:
                wx /= wl
                wy /= wl
                wz /= wl
            else:
                wx = n0
                wy = n1
                wz = n2
            ndl = wx * light[0] + wy * light[1] + wz * light[2]
            vis = 0.0
            if ndl > 0.0:
                vis = 1.0
                if use_shadows == 2 and _solve3(T, B, N, light, lsol):
                    if lsol[2] <= 0.0:
                        vis = 0.0
                    elif dhit > shadow_bias:  # as for rays: nothing is above the top
                        # the light in texture units (s, t, and depth in texture units): the
                        # horizon map's frame
                        ll = math.sqrt(lsol[0] * lsol[0] + lsol[1] * lsol[1] + lsol[2] * lsol[2])
                        az = math.atan2(lsol[1], lsol[0]) / (0.25 * math.pi)
                        if az < 0.0:
                            az += 8.0
                        n_shadow += 1
                        if lsol[2] / ll < _horizon_at(hmap, sh_, th_, az):
                            vis = 0.0
                elif use_shadows == 1 and _solve3(T, B, N, light, lsol):
                    if lsol[2] <= 0.0:
                        vis = 0.0  # the light is below the polygon: the relief cannot see it
                    elif dhit > shadow_bias:
                        # from where the light ray enters the relief (d = 0) back to the hit
                        sl = -lsol[0] * depth_scale / lsol[2]
                        tl2 = -lsol[1] * depth_scale / lsol[2]
                        se = sh_ - sl * dhit
                        te = th_ - tl2 * dhit
                        _ray_coeffs(se, te, sl, tl2, dtile, dh, dw, nl, X0, Y0, kx, ky)
                        dl = _trace(mode, dflat, doff, dh, dw, dwt, dlow, mflat, moff, mh, mw,
                                    nlev, X0, Y0, kx, ky, nl, 0.0, steps, refine)
                        n_shadow += 1
                        if dl < dhit - shadow_bias:
                            vis = 0.0
            spec = 0.0
            if vis > 0.0:
                hx = light[0] - D[0]
                hy = light[1] - D[1]
                hz = light[2] - D[2]
                hl = math.sqrt(hx * hx + hy * hy + hz * hz)
                if hl > 0.0:
                    ndh = (wx * hx + wy * hy + wz * hz) / hl
                    if ndh > 0.0:
                        spec = specular * ndh ** shininess
            lodc = math.log2(max(rho * max(ch[0], cw[0]), 1e-12))
            _trilerp3(cflat, coff, ch, cw, cnlev, sh_, th_, lodc, smp)
            lit = ambient * ao + diffuse * ndl * vis
            for q in range(3):
                rgb[i, j, q] = smp[q] * lit + spec
        counters[i, 0] = n_shadow
        counters[i, 1] = n_shaded
