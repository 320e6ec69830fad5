"""Numba kernels behind :mod:`mrtool.ao` (never the API: call ``mrtool.ao``).

All kernels and their ``@njit`` callees live here, in one module, so that the
numba cache is invalidated together (numba's on-disk cache of a function does
not notice a change in a callee that lives in another module).

Frame used by the sweep kernel ("oriented frame"): a 2-D array ``A`` (h, w)
of surface heights; the view direction moves one column per step (towards
increasing columns, or decreasing ones when ``flip`` is set) and ``k / w``
rows per step, ``|k| <= w``.  After ``w`` steps the line has moved exactly
``k`` rows, so it closes on the torus.  The map's rows stay rows; for
y-major azimuths the caller passes the transposed map.
"""

import types

import numpy as np

from mrtool.threads import import_numba

import_numba()
from numba import njit, prange  # noqa: E402  (numba readied by import_numba first)

from mrtool import jit as _jit  # noqa: E402

_jit.watch()   # a compilation is announced on a terminal and timed apart (issue 13)

# Fixed-point scale for the polygon sums: every term w_j r_j r_{j+1} (<= 1) is
# rounded to a multiple of 2**-28 and summed in int32.  Integer addition is
# associative, so partial sums over any split of the azimuths add up to
# exactly the local bake, whatever the thread count.  The weights sin(dphi)
# sum to at most 2 pi, so a texel's sum stays below 2 pi 2**28 + D / 2 < 2**31
# for any D <= 4096; each term is off by at most 2**-29 (1.9e-9), far below
# float32's step near 1 (6e-8) times the weights' sum.  int32 halves the memory.
FIXED_SCALE = float(2**28)

# Every kernel compiles with error_model="numpy": numba's default checks each division (and
# modulo) for a zero divisor and raises, and that branch kept loops from vectorising (the near
# field's last loop, a division and a square root per texel, took 3.8 ns per texel instead of
# 0.5).  No divisor here can be zero (steps >= 1, 1 + tan^2 >= 1, sizes >= 1, norm > 0), and
# the results are the same bytes.


@njit(cache=True, error_model="numpy")
def _gcd(a, b):
    a = abs(a)
    b = abs(b)
    while b:
        a, b = b, a % b
    return a


@njit(cache=True, error_model="numpy", inline="always")
def _u(i):
    """An index known to be >= 0, as unsigned: numba then skips its
    negative-index wraparound test (which sat on the hull's critical path)."""
    return np.uintp(i)


@njit(cache=True, error_model="numpy", inline="always")
def _better(sx, sz, n, P, z0):
    """Slope from the observer (P, z0) to hull point n-1 beats that to point n."""
    a = _u(n - 1)
    b = _u(n)
    return (sz[a] - z0) * (sx[b] - P) > (sz[b] - z0) * (sx[a] - P)


@njit(cache=True, error_model="numpy", inline="always")
def _push(sx, sz, top, q, z):
    """Push the point (q, z) onto the upper convex hull sx, sz [0..top] of the points ahead
    (Andrew's chain, right to left: first drop the top while it lies on or below q -> next).
    Returns the new top, or -1 when the stack is full (the caller redoes the azimuth with a
    larger one)."""
    while top >= 1:
        t0 = _u(top)
        t1 = _u(top - 1)
        if (sz[t0] - z) * (sx[t1] - q) <= (sz[t1] - z) * (sx[t0] - q):
            top -= 1
        else:
            break
    top += 1
    if top == sx.shape[0]:
        return -1
    sx[_u(top)] = q
    sz[_u(top)] = z
    return top


@njit(cache=True, error_model="numpy")
def _line_tables(h, w, k, nearest):
    """Per-step tables of the line family y = r + c k / w: (flm, fr, rnm), each (w,).

    flm[c] = floor(c k / w) wrapped to [0, h) and fr[c] its fraction (the two rows the line
    crosses at step c, and the bilinear weight between them); rnm[c] = the nearest row offset,
    wrapped: the texel (r + rnm[c], c) observes on the line of row r.  nearest: read texel
    centres on digital lines instead (a measurement knob, docs/ao.md).
    """
    flm = np.empty(w, np.int64)
    fr = np.empty(w, np.float64)
    rnm = np.empty(w, np.int64)
    for c in range(w):
        q = (c * k) // w
        flm[c] = q % h
        fr[c] = (c * k - q * w) / w
        rnm[c] = ((2 * c * k + w) // (2 * w)) % h
        if nearest:
            flm[c] = rnm[c]
            fr[c] = 0.0
    return flm, fr, rnm


@njit(cache=True, error_model="numpy", inline="always")
def _line_height(A, h, row0, f, cc):
    """Bilinear height between rows row0 and row0 + 1 (wrapped) of column cc, rounded to float32
    (every sweep stores line heights as float32: the line-order scratch is half the size, and
    all sweeps give the same bytes)."""
    row1 = row0 + 1
    if row1 == h:
        row1 = 0
    return np.float32((1.0 - f) * A[_u(row0), _u(cc)] + f * A[_u(row1), _u(cc)])


@njit(cache=True, error_model="numpy")
def _sweep_direct(A, k, flip, kfar, nearest, sx, sz, far):
    """Far-field horizon slope of every texel for one azimuth, reading the map directly.

    A: (h, w) heights (texture units), float32.  k: rows moved per w steps.
    flip: view towards decreasing columns.  kfar: the far field is the upper
    hull of the ideal line from ``kfar`` steps ahead on (nearer than that,
    :func:`_near` reads the texel's own line exactly).  sx, sz: hull stack
    storage.  far: (h, w) float32, receives max (z - z0) / steps over the far
    field.  Returns False (and must be called again with a larger stack) when
    the hull outgrew sx, sz.

    Each closed line (cycle of C steps) is swept once, backwards, starting at
    its highest point M with the hull holding M alone.  That is exact over
    the whole torus: from an observer lower than M, any point beyond the
    first M ahead is no higher and farther, so it cannot set the horizon;
    from an observer as high as M every far slope is <= 0, and elevations
    below 0 count as 0.  No integer division or modulo in the loops: positions
    step back as (line row, column) pairs.

    This is the plain form of :func:`_sweep_sheared` (same points, same order, same
    arithmetic, same bytes: tested); it is used where the map is too narrow for the line-order
    form (w <= kfar) and as its check.
    """
    h, w = A.shape
    g = _gcd(k, h) if k != 0 else h
    nlines = h // g
    C = nlines * w  # the line closes after C steps
    kmod = k % h  # rows gained per line (w steps), wrapped
    flm, fr, rnm = _line_tables(h, w, k, nearest)
    for c0 in range(g):
        # 1. the highest point of this closed line (the first one met)
        qr = c0
        zbest = -np.inf
        M = 0
        pos = 0
        for _m in range(nlines):
            for qc in range(w):
                row0 = qr + flm[qc]
                if row0 >= h:
                    row0 -= h
                z = _line_height(A, h, row0, fr[qc], w - 1 - qc if flip else qc)
                if z > zbest:
                    zbest = z
                    M = pos
                pos += 1
            qr += kmod
            if qr >= h:
                qr -= h
        # 2. sweep back one period from M: push q, then observe P = q - kfar
        q = M
        qm = M // w
        qc = M - qm * w
        qr = (c0 + qm * kmod) % h
        P0 = (M - kfar) % C
        pm = P0 // w
        pc = P0 - pm * w
        pr = (c0 + pm * kmod) % h
        top = -1
        for _ in range(C):
            row0 = qr + flm[qc]
            if row0 >= h:
                row0 -= h
            z = np.float64(_line_height(A, h, row0, fr[qc], w - 1 - qc if flip else qc))
            top = _push(sx, sz, top, q, z)
            if top < 0:
                return False
            # the texel that observes at P = q - kfar (column pc, line row pr)
            j = pr + rnm[pc]
            if j >= h:
                j -= h
            ci = w - 1 - pc if flip else pc
            far[_u(j), _u(ci)] = _tangent(sx, sz, top, q - kfar, np.float64(A[_u(j), _u(ci)]))
            # step both positions one back along the line
            q -= 1
            qc -= 1
            if qc < 0:
                qc = w - 1
                qr -= kmod
                if qr < 0:
                    qr += h
            pc -= 1
            if pc < 0:
                pc = w - 1
                pr -= kmod
                if pr < 0:
                    pr += h
    return True


#: Columns per strip in :func:`_shear` (float32: 1 KiB of each row per strip).  Measured at 4096:
#: 16 columns (one cache line) left the reads latency-bound, 10 ns per texel; 256 keeps a few
#: rows' worth of lines in flight and the window of rows read still fits the L2 cache.
SHEAR_STRIP = 256
#: Columns per strip in :func:`_unshear` (its buffer is h x UNSHEAR_STRIP float32 per thread).
UNSHEAR_STRIP = 64


@njit(cache=True, error_model="numpy")
def _shear(A, h, w, flip, flm, fr, rnm, Pz, Z0):
    """Line order: Pz[r, cc] = height (float32) of the ideal line of row r at the step c whose
    column is cc (cc = c, or w - 1 - c when flipped); Z0[r, cc] = height of the texel that
    observes there.

    Read along a steep line, every step is another row of A: one cache line per texel, each
    line of A fetched again by up to 16 lines swept far apart in time.  Built here in strips
    of columns over all rows, the reads of A slide down a window of rows that stays in cache;
    the sweep then reads whole rows of Pz and Z0.  Keeping the map's columns (cc) makes the
    way back a rotation of each column (:func:`_unshear`), which can be done in place.
    """
    for s0 in range(0, w, SHEAR_STRIP):
        s1 = min(s0 + SHEAR_STRIP, w)
        for r in range(h):
            pr = Pz[_u(r)]
            zr = Z0[_u(r)]
            for c in range(s0, s1):
                row0 = r + flm[c]
                if row0 >= h:
                    row0 -= h
                cc = w - 1 - c if flip else c
                pr[_u(cc)] = _line_height(A, h, row0, fr[c], cc)
                j = r + rnm[c]
                if j >= h:
                    j -= h
                zr[_u(cc)] = A[_u(j), _u(cc)]


@njit(cache=True, error_model="numpy")
def _unshear(F, h, w, flip, rnm, buf):
    """In place, from line order back to the texels: column cc moves down by rnm[c] rows
    (the texel (r + rnm[c], cc) observes on the line of row r), a strip of columns at a time
    through ``buf`` (h, UNSHEAR_STRIP)."""
    rot = np.empty(w, np.int64)
    for c in range(w):
        rot[w - 1 - c if flip else c] = rnm[c]
    for s0 in range(0, w, UNSHEAR_STRIP):
        n = min(UNSHEAR_STRIP, w - s0)
        for r in range(h):
            fr_ = F[_u(r)]
            br = buf[_u(r)]
            for i in range(n):
                br[i] = fr_[s0 + i]
        for j in range(h):
            fo = F[_u(j)]
            for i in range(n):
                r = j - rot[s0 + i]
                if r < 0:
                    r += h
                fo[s0 + i] = buf[_u(r), i]


@njit(cache=True, error_model="numpy")
def _sweep_sheared(A, k, flip, kfar, nearest, sx, sz, far, Pz, buf):
    """:func:`_sweep_direct` through line-order buffers: same points, same order, same
    arithmetic, same bytes (tested).

    The lines' heights (Pz, scratch) and their observers' heights (in ``far`` itself) are first
    laid out in line order (:func:`_shear`: row r = the line through row r at step 0); the hull
    loop then reads whole rows and writes each result over the observer height it has just
    used, and :func:`_unshear` rotates the columns of ``far`` back to the texels in place
    (``buf``: its strip buffer).  Needs w > kfar (the pushed point is at most one line ahead of
    the observer).
    """
    h, w = A.shape
    g = _gcd(k, h) if k != 0 else h
    nlines = h // g
    C = nlines * w
    kmod = k % h
    flm, fr, rnm = _line_tables(h, w, k, nearest)
    _shear(A, h, w, flip, flm, fr, rnm, Pz, far)
    # column of step c: cb + cd * c
    cb = w - 1 if flip else 0
    cd = -1 if flip else 1
    for c0 in range(g):
        # 1. the highest point of this closed line (the first one met, as in _sweep_direct)
        r = c0
        zbest = -np.inf
        M = 0
        for m in range(nlines):
            zl = Pz[_u(r)]
            for c in range(w):
                z = zl[_u(cb + cd * c)]
                if z > zbest:
                    zbest = z
                    M = m * w + c
            r += kmod
            if r >= h:
                r -= h
        # 2. observers P from M - kfar down, one period; before observing P push P + kfar
        P0 = (M - kfar) % C
        m1 = P0 // w
        c1 = P0 - m1 * w
        r1 = (c0 + m1 * kmod) % h
        rn1 = r1 + kmod
        if rn1 >= h:
            rn1 -= h
        znxt = Pz[_u(rn1)]
        top = -1
        P = M - kfar  # unrolled x of the observer (pushes are at P + kfar)
        r = r1
        for visit in range(nlines + 1):
            if visit == 0:
                chi = c1
                clo = 0
            elif visit == nlines:
                chi = w - 1
                clo = c1 + 1
            else:
                chi = w - 1
                clo = 0
            zcur = Pz[_u(r)]
            fcur = far[_u(r)]  # observer heights in, results out
            for c in range(chi, clo - 1, -1):
                cp = c + kfar
                z = np.float64(zcur[_u(cb + cd * cp)] if cp < w else znxt[_u(cb + cd * (cp - w))])
                q = P + kfar
                top = _push(sx, sz, top, q, z)
                if top < 0:
                    return False
                i = _u(cb + cd * c)
                fcur[i] = _tangent(sx, sz, top, P, np.float64(fcur[i]))
                P -= 1
            znxt = zcur
            r -= kmod
            if r < 0:
                r += h
    _unshear(far, h, w, flip, rnm, buf)
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _tangent(sx, sz, top, P, z0):
    """Largest slope from the observer (P, z0) to the hull sx, sz [0..top] (all ahead of P).

    Slopes along the hull are unimodal, so the answer is the first hull point n (from the top,
    the nearest) that beats n - 1.  On 1/f noise at 1024 it is the top, or 1, 2, 3 below it, for
    18, 45, 27 and 10 % of the texels, and deeper for under 1 %: the first three tests are made
    without branching on them (their outcomes are as good as random, and mispredicted branches
    were most of the sweep's cost), then deeper answers are found by galloping and bisecting.
    """
    n = top
    if n >= 3:
        c1 = _better(sx, sz, n, P, z0)
        c2 = _better(sx, sz, n - 1, P, z0) & c1
        c3 = _better(sx, sz, n - 2, P, z0) & c2
        if not c3:
            n -= np.int64(c1) + np.int64(c2)
            return (sz[_u(n)] - z0) / (sx[_u(n)] - P)
        n -= 3
    if n >= 1 and _better(sx, sz, n, P, z0):
        hi = n
        step = 1
        lo = n - 1
        while lo >= 1 and _better(sx, sz, lo, P, z0):
            hi = lo
            step *= 2
            lo = hi - step
        if lo < 0:
            lo = 0
        a = lo
        b = hi - 1
        while a < b:
            mid = (a + b + 1) // 2
            if _better(sx, sz, mid, P, z0):
                b = mid - 1
            else:
                a = mid
        n = a
    return (sz[_u(n)] - z0) / (sx[_u(n)] - P)


#: Texels per chunk of a row in :func:`_near`: 9 stencil rows of 512 float32 stay in L1.
NEAR_CHUNK = 512


@njit(cache=True, error_model="numpy")
def _near(Ap, pad, flip, k, st_t, st_c, st_r, st_fx, st_fy, inv_len, far, out):
    """Near field, combined with the far field; writes r = cos(elevation).

    Ap: heights padded toroidally by ``pad`` on every side, texel (y, x) at
    Ap[y + pad, x + pad].  The texel's own line, within the near field, is
    read exactly from the bilinear surface: the slope at t -> 0+ inside its
    own cell (there the slope from the texel is linear in t, so the cell's
    two ends bound it), then every stencil point (st_t: distance in steps,
    st_c >= 0 / st_r signed: the cell corner's offset in steps along / rows
    across, st_fx, st_fy: bilinear fractions).  far: (h, w) far slopes from
    the sweep; out may be the same array.  Inner loops run along
    rows over contiguous memory (SIMD).
    """
    h, w = far.shape
    ns = st_t.shape[0]
    dx = -1 if flip else 1
    sgn = 1 if k > 0 else (-1 if k < 0 else 0)
    sig = np.float32(abs(k) / w)
    best = np.empty(NEAR_CHUNK, np.float32)
    # slices so that every inner-loop index is a plain range variable (no negative-index
    # wraparound checks: the loops vectorise); a row is done in chunks, so that the stencil's
    # rows stay in L1 over its points
    for y in range(h):
        for x0 in range(0, w, NEAR_CHUNK):
            n = min(NEAR_CHUNK, w - x0)
            p0 = pad + x0
            z0 = Ap[y + pad, p0:p0 + n]
            zx = Ap[y + pad, p0 + dx:p0 + dx + n]
            zy = Ap[y + pad + sgn, p0:p0 + n]
            fy0 = far[y, x0:x0 + n]
            for x in range(n):
                s0 = (zx[x] - z0[x]) + sig * (zy[x] - z0[x])
                best[x] = max(s0, fy0[x])
            for s in range(ns):
                ca = p0 + dx * st_c[s]
                cb = ca + dx
                r = y + pad + st_r[s]
                a0 = Ap[r, ca:ca + n]
                a1 = Ap[r, cb:cb + n]
                b0 = Ap[r + 1, ca:ca + n]
                b1 = Ap[r + 1, cb:cb + n]
                fx = st_fx[s]
                fy = st_fy[s]
                it = np.float32(1.0 / st_t[s])
                w00 = np.float32((1.0 - fx) * (1.0 - fy))
                w01 = np.float32(fx * (1.0 - fy))
                w10 = np.float32((1.0 - fx) * fy)
                w11 = np.float32(fx * fy)
                # a point on a grid line has two taps of weight 0; leaving them out gives the same
                # sum (heights are >= 0, so the dropped terms are +0.0)
                if fx == 0.0:
                    for x in range(n):
                        zs = w00 * a0[x] + w10 * b0[x]
                        best[x] = max(best[x], (zs - z0[x]) * it)
                elif fy == 0.0:
                    for x in range(n):
                        zs = w00 * a0[x] + w01 * a1[x]
                        best[x] = max(best[x], (zs - z0[x]) * it)
                else:
                    for x in range(n):
                        zs = w00 * a0[x] + w01 * a1[x] + w10 * b0[x] + w11 * b1[x]
                        best[x] = max(best[x], (zs - z0[x]) * it)
            # b <= 0 (open sky) gives tn = 0 and exactly 1; branch-free, so the loop vectorises
            oy = out[y, x0:x0 + n]
            for x in range(n):
                tn = max(best[x], np.float32(0.0)) * inv_len
                oy[x] = 1.0 / np.sqrt(1.0 + tn * tn)


@njit(cache=True, error_model="numpy", parallel=True)
def sweep_batch(A, Ap, pad, ks, flips, kfar, nearest, st_t, st_c, st_r, st_fx, st_fy, st_n, inv_lens, cap0,
                line_order, Pzs, bufs, slots, out):
    """cos(horizon elevation) for several azimuths of one frame, in parallel.

    Each azimuth b is computed entirely by one thread into its own slab out[slots[b]] of
    ``out`` (any, h, w), so the result does not depend on the thread count.
    Stencils are padded rows of the st_* arrays; st_n gives their lengths.
    cap0: the hull stack's first size (it is regrown when a line needs more).  line_order: use
    :func:`_sweep_sheared` where the map is wide enough (same result, faster from 512 up); it
    needs one set of scratch per worker: Pzs (nt, h, w) and bufs (nt, h, UNSHEAR_STRIP),
    float32, allocated by the caller (numpy asks for huge pages; page faults and TLB misses on
    this scratch cost more than the sweep at 4096) and reused over batches; nt = Pzs.shape[0]
    workers run.  nearest: read the far field from texel centres on digital lines instead of
    the bilinear surface (a measurement knob, see docs/ao.md).
    """
    nb = ks.shape[0]
    nt = max(1, min(Pzs.shape[0], nb))
    # worker t takes azimuths t, t + nt, ... (their costs differ little)
    for t in prange(nt):
        for b in range(t, nb, nt):
            _one_azimuth(A, Ap, pad, ks, flips, kfar, nearest, st_t, st_c, st_r, st_fx, st_fy, st_n, inv_lens,
                         cap0, line_order, Pzs, bufs, t, b, out[slots[b]])


@njit(cache=True, error_model="numpy")
def _one_azimuth(A, Ap, pad, ks, flips, kfar, nearest, st_t, st_c, st_r, st_fx, st_fy, st_n, inv_lens, cap0,
                 line_order, Pzs, bufs, t, b, out):
    """Azimuth b of a :func:`sweep_batch`, on worker t (its scratch Pzs[t], bufs[t]), into out (h, w)."""
    h, w = A.shape
    ns = st_n[b]
    cap = cap0
    while True:
        sx = np.empty(cap, np.int64)
        sz = np.empty(cap, np.float64)
        if line_order and w > kfar:
            ok = _sweep_sheared(A, ks[b], flips[b], kfar, nearest, sx, sz, out, Pzs[t], bufs[t])
        else:
            ok = _sweep_direct(A, ks[b], flips[b], kfar, nearest, sx, sz, out)
        if ok:
            break
        # the hull outgrew the stack (rare: long concave profiles); redo
        # this azimuth with room for every point of the longest line
        cap = h * w + kfar + 2
    _near(Ap, pad, flips[b], ks[b], st_t[b, :ns], st_c[b, :ns], st_r[b, :ns],
          st_fx[b, :ns], st_fy[b, :ns], inv_lens[b], out, out)


#: Tile edge of :func:`accumulate` (two float32 tiles of 16 KiB stay in L1).
ACC_TILE = 64


@njit(cache=True, error_model="numpy", inline="always")
def _tile(src, t, y0, x0, ny, nx, buf):
    """buf[:ny, :nx] = the tile at (y0, x0) of src seen as (h, w): src itself, or the transpose of
    the (w, h) array src when t (read along its rows, written down the tile's columns)."""
    if t:
        for i in range(nx):
            s = src[x0 + i, y0:y0 + ny]
            for j in range(ny):
                buf[j, i] = s[j]
    else:
        for j in range(ny):
            s = src[y0 + j, x0:x0 + nx]
            b = buf[j]
            for i in range(nx):
                b[i] = s[i]


@njit(cache=True, error_model="numpy", parallel=True)
def accumulate(acc, wt, ra, ta, rb, tb):
    """acc += round(wt * ra * rb * 2**28), texel by texel (int32, exact).  acc is (h, w); ra is
    (h, w), or (w, h) and read transposed when ta (an azimuth swept in the transposed frame);
    likewise rb, tb.  Done in tiles, so transposed reads cost little more than straight ones."""
    h, w = acc.shape
    nty = (h + ACC_TILE - 1) // ACC_TILE
    for ty in prange(nty):
        y0 = ty * ACC_TILE
        ny = min(ACC_TILE, h - y0)
        ba = np.empty((ACC_TILE, ACC_TILE), np.float32)
        bb = np.empty((ACC_TILE, ACC_TILE), np.float32)
        for x0 in range(0, w, ACC_TILE):
            nx = min(ACC_TILE, w - x0)
            _tile(ra, ta, y0, x0, ny, nx, ba)
            _tile(rb, tb, y0, x0, ny, nx, bb)
            for j in range(ny):
                ay = acc[y0 + j, x0:x0 + nx]
                pa = ba[j]
                pb = bb[j]
                for i in range(nx):
                    ay[i] += np.int32(wt * np.float64(pa[i]) * np.float64(pb[i]) * FIXED_SCALE + 0.5)


@njit(cache=True, error_model="numpy", parallel=True)
def finish(acc, norm, out):
    """out = acc / norm as float32 in [0, 1]."""
    h, w = acc.shape
    for y in prange(h):
        for x in range(w):
            v = acc[y, x] / norm
            if v > 1.0:
                v = 1.0
            elif v < 0.0:
                v = 0.0
            out[y, x] = v


@njit(cache=True, error_model="numpy", parallel=True)
def lowpass_occluded(ao, out):
    """3x3 binomial ([1 2 1] x [1 2 1] / 16), wrapped, only where ao < 1."""
    h, w = ao.shape
    for y in prange(h):
        ym = y - 1 if y > 0 else h - 1
        yp = y + 1 if y < h - 1 else 0
        for x in range(w):
            v = ao[y, x]
            if v >= 1.0:
                out[y, x] = 1.0
                continue
            xm = x - 1 if x > 0 else w - 1
            xp = x + 1 if x < w - 1 else 0
            s = (4.0 * v
                 + 2.0 * (np.float64(ao[ym, x]) + ao[yp, x] + ao[y, xm] + ao[y, xp])
                 + np.float64(ao[ym, xm]) + ao[ym, xp] + ao[yp, xm] + ao[yp, xp])
            out[y, x] = s / 16.0


# Serial twins of the parallel kernels, for small maps: a parallel region costs a thread
# hand-off per call (and waits for a time slice when the machine is busy), which dominated
# bakes below ~256 x 256 (50 azimuths = 150 regions). prange runs as range here.
#
# Each twin is compiled from a renamed copy of the Python function: numba's on-disk cache is
# keyed by the function's qualified name and line, not by its compile options, so a twin made
# from the same function object shared the parallel kernel's cache entry. Whichever compiled
# first won, and a serial kernel could be loaded for every later large bake (seen: 2048x2048
# took 8.8 s on one core instead of 4 s on two, depending on the cache's history).
def _renamed(dispatcher, suffix):
    f = dispatcher.py_func
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + suffix, f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + suffix
    g.__doc__ = f.__doc__
    return g


sweep_batch_serial = njit(cache=True, error_model="numpy")(_renamed(sweep_batch, "_serial"))
accumulate_serial = njit(cache=True, error_model="numpy")(_renamed(accumulate, "_serial"))


# Bent normals (issue 17): an extra pass over each batch's radii, only when a bent normal is asked
# for (plain bakes never call it, so their bytes and time are unchanged).

@njit(cache=True, error_model="numpy", inline="always")
def _bent_terms(pb, X, Y, Z, n, cx, cy, cz):
    """X, Y, Z [:n] += the bent normal's terms of the radii pb [:n] (see accumulate_bent)."""
    for i in range(n):
        r = pb[i]
        c3 = r * r * r - np.float32(1.0)
        s2 = max(np.float32(0.0), np.float32(1.0) - r * r)
        X[i] += cx * c3
        Y[i] += cy * c3
        Z[i] += cz * (np.float32(1.0) - s2 * np.sqrt(s2))


@njit(cache=True, error_model="numpy", parallel=True)
def accumulate_bent(ax, ay, az, coef, src, slots):
    """ax, ay, az (h, w) float32 += the bent normal's quadrature terms of the azimuths b of a batch.

    Per azimuth b (radii r = cos(horizon elevation) in src[slots[b]], (h, w) in the same frame as
    the sums: an azimuth swept in the transposed frame goes into sums of the transposed shape,
    added at the end) and coefficients coef[b] = (w_b cos phi_b, w_b sin phi_b, w_b):
    ax += w_b cos phi_b (r^3 - 1), ay += w_b sin phi_b (r^3 - 1), az += w_b (1 - (1 - r^2)^(3/2)).
    (r^3 - 1 rather than r^3: the unoccluded part integrates to 0 exactly, so open sky adds
    exactly 0 whatever the rounded azimuths' spread; docs/ao.md.)  Each texel's terms are added
    in the same order (batches in turn, a batch's azimuths in order) whatever the thread count,
    so the float32 sums are the same bytes.  Every azimuth of the batch is added to a row before
    the next row, so the sums are read and written once per batch (measured: 2x faster than
    64 x 64 tiles read transposed)."""
    h, w = ax.shape
    nb = slots.shape[0]
    for y in prange(h):
        X = ax[y]
        Y = ay[y]
        Z = az[y]
        for b in range(nb):
            _bent_terms(src[slots[b], y], X, Y, Z, w, np.float32(coef[b, 0]), np.float32(coef[b, 1]),
                        np.float32(coef[b, 2]))


@njit(cache=True, error_model="numpy", parallel=True)
def finish_bent(acc, out):
    """out (h, w, 3) float32 = the unit vector along acc (3, h, w) (the sums of accumulate_bent);
    z >= 0 by construction; a texel whose sums are all 0 (every horizon at the zenith) gets
    (0, 0, 1)."""
    h, w = acc.shape[1], acc.shape[2]
    for y in prange(h):
        for x in range(w):
            bx = np.float64(acc[0, y, x])
            by = np.float64(acc[1, y, x])
            bz = max(np.float64(acc[2, y, x]), 0.0)
            n = np.sqrt(bx * bx + by * by + bz * bz)
            if n > 0.0:
                out[y, x, 0] = bx / n
                out[y, x, 1] = by / n
                out[y, x, 2] = bz / n
            else:
                out[y, x, 0] = 0.0
                out[y, x, 1] = 0.0
                out[y, x, 2] = 1.0


@njit(cache=True, error_model="numpy", parallel=True)
def horizon_sines(src, t, out):
    """out (h, w) float32 = sin(elevation) = sqrt(1 - r^2) (in float64) from the radii r =
    cos(elevation) in src, (h, w), or (w, h) read transposed when t (in tiles)."""
    h, w = out.shape
    if not t:
        for y in prange(h):
            o = out[y]
            p = src[y]
            for x in range(w):
                r = np.float64(p[x])
                o[x] = np.sqrt(max(0.0, 1.0 - r * r))
        return
    nty = (h + ACC_TILE - 1) // ACC_TILE
    for ty in prange(nty):
        y0 = ty * ACC_TILE
        ny = min(ACC_TILE, h - y0)
        buf = np.empty((ACC_TILE, ACC_TILE), np.float32)
        for x0 in range(0, w, ACC_TILE):
            nx = min(ACC_TILE, w - x0)
            _tile(src, t, y0, x0, ny, nx, buf)
            for j in range(ny):
                o = out[y0 + j, x0:x0 + nx]
                pb = buf[j]
                for i in range(nx):
                    r = np.float64(pb[i])
                    o[i] = np.sqrt(max(0.0, 1.0 - r * r))


accumulate_bent_serial = njit(cache=True, error_model="numpy")(_renamed(accumulate_bent, "_serial"))
