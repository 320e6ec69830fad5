"""Texture-space ambient occlusion (paper Section IV) and its depth rescaling (Eq. 6).

Public API::

    bake_ao(depth, depth_scale, *, directions=50, filtered=True) -> (H, W) float32 in [0, 1]
    rescale_ao(ao, k) -> (H, W) float32 in [0, 1]          # Eq. 6, k = new / old depth scale
    bake_ao_partial(depth, depth_scale, directions, azimuth_indices) -> AOPartial
    finish_ao(*partials, filtered=True) -> (H, W) float32 in [0, 1]

Conventions (docs/conventions.md): depth d in [0, 1], 0 = top; the surface is
z = depth_scale * (1 - d) in tile widths, the bilinear interpolation of z over
texel centres, repeated toroidally.  AO is visibility in [0, 1], 1 = open sky.

Method (docs/ao.md has the details and the measurements):

* D azimuths phi_j = 2 pi j / D, each rounded to the nearest direction that
  closes on the torus (k / W rows per column, or k / H columns per row).
* Along each direction the horizon of every texel is exact over the whole
  torus: a line sweep keeps the upper convex hull of the profile ahead
  (Dozier et al. 1981; Timonen and Westerholm 2010), warmed up over one full
  period of the closed line.  The texel's own line is read from the bilinear
  surface: within ``NEAR_STEPS`` steps exactly (every grid-line crossing, the
  slope at t -> 0+, and midpoints between crossings); beyond that from the
  parallel line of the family, at most half a texel away.
* The horizon points, projected to the texture plane, form a polygon with
  vertices r_j = cos(elevation_j) at angles phi_j.  AO is its area divided by
  the area of the polygon inscribed in the unit circle at the same angles, so
  a flat map gives exactly 1 (dividing by pi, as the paper does, gives
  D / (2 pi) sin(2 pi / D) = 0.9974 for D = 50).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mrtool.choices import AO_DIRECTIONS, MAX_AO_DIRECTIONS, MIN_AO_DIRECTIONS
from mrtool.choices import HORIZON_MODES as _HORIZON_MODES
from mrtool.errors import UsageError, check_number
from mrtool.maps import MAX_DEPTH_SCALE, check_depth_scale
from mrtool.progress import report

#: The paper's direction count and the range a bake accepts (mrtool.choices, where the command
#: line and recipes read them).
DEFAULT_DIRECTIONS, MIN_DIRECTIONS, MAX_DIRECTIONS = AO_DIRECTIONS, MIN_AO_DIRECTIONS, MAX_AO_DIRECTIONS
#: What a bake's progress reports are called (mrtool.progress): their pieces are sweeps, one per
#: azimuth computed (azimuth 0 twice on large maps, _order), plus the horizon map's own.
PROGRESS_LABEL = "AO sweeps"
#: The low-pass filter acts "only where there is occlusion" (the paper): at AO a < 1 it is blended
#: in by min(1, (1 - a) / FILTER_RAMP), full below 1 - FILTER_RAMP. A hard gate at 1 made the
#: result jump with the last bit of the estimate: a local maximum at 0.9999996 became its
#: neighbours' mean (0.556) where the same texel at 1.0, the map shifted by a row, stayed 1.
#: Looked at, a wide ramp (0.02) left the crests of a noise map unfiltered, bright specks on 6 % of
#: its texels; at 1e-3 it differs from the paper's gate on 0.4 % of them, invisibly, and the
#: shifted bakes differ by 0.12 instead of 0.44 (docs/ao.md, "The low-pass filter").
FILTER_RAMP = 1e-3
#: Steps (texels along the major axis) read exactly on the texel's own line
#: before the sweep's parallel line takes over; chosen by measurement (docs/ao.md).
NEAR_STEPS = 3
#: Sample the bilinear surface between grid-line crossings in the near field too
#: (the surface is quadratic along a line inside a cell; this catches most of
#: the interior maxima).
NEAR_MIDPOINTS = True
#: Points read inside each piece of the near field's line between two crossings (fractions of the
#: piece): the midpoint; on diagonal lines (|k| = W: through texel centres, every step a cell
#: corner to corner, where the bilinear surface is a parabola that can rise above both ends) the
#: quarter points as well, as the far field reads the same three points inside each concave cell
#: (mrtool/_native/ao.c, sweep_direct). Measured (docs/benchmarks.md, issue 17): the horizon map's
#: 45-degree azimuths were up to 2.7 degrees low against the marched reference with midpoints
#: only, 0.08 with these; the compass horizons of a square map are all on such lines or on rows.
INNER = (0.5,)
DIAGONAL_INNER = (0.25, 0.5, 0.75)
#: How the far field reads the surface: "bilinear" (the ground truth's surface) or "nearest"
#: (texel centres on digital lines; biased, kept for the measurement in docs/ao.md).
SAMPLINGS = ("bilinear", "nearest")


#: Maps smaller than this run the kernels on one thread: below it a parallel region's hand-off
#: costs more than it saves (measured in the benchmark's 64 x 64 rows).
PARALLEL_MIN_TEXELS = 256 * 256

#: Largest relief (depth scale x depth range, tile widths) accepted: that of a depth map in
#: [0, 1] at the largest depth scale (mrtool.maps.MAX_DEPTH_SCALE), so every depth scale the one
#: rule accepts bakes; far beyond any real texture, and it keeps float32 heights finite.
MAX_RELIEF = MAX_DEPTH_SCALE

#: First size of each thread's hull stack (entries); a line whose hull needs more
#: is redone with room for all its points (bit-identical, tested).
STACK_START = 1 << 14
#: Sweep in line order (``sweep_sheared`` in mrtool/_native/ao.c, docs/ao.md "Memory order");
#: False selects the direct sweep, which gives the same bytes (tested) and is what maps narrower
#: than the near field use.  The line order costs 4 bytes of scratch per texel per thread.
LINE_ORDER = True


def _native():
    from mrtool._native import ao as kernels

    return kernels


def _threads_for(texels):
    """Threads a kernel runs on: mrtool.threads' count, or 1 below PARALLEL_MIN_TEXELS."""
    from mrtool import threads

    return threads.current() if texels >= PARALLEL_MIN_TEXELS else 1


# --- the kernels (mrtool/_native/ao.c), one Python function each -------------------------------
# The callers below build every array with the dtype, shape and layout the kernel needs; these
# functions only make the small index arrays int32 and pass the thread count.


def _i32(a):
    return np.ascontiguousarray(a, dtype=np.int32)


def _sweep_batch(Ap, h, w, pad, ks, flips, fines, kfar, nearest, st_t, st_c, st_r, st_fx, st_fy, st_n, inv_lens,
                 cap0, line_order, Pzs, bufs, slots, out):
    """cos(horizon elevation) for the azimuths (ks, flips) of one frame into out[slots[b]] (any, h,
    w) float32: the far field swept over the whole torus, then the near field's stencils
    (docs/ao.md). Ap: the frame's heights padded toroidally by pad, (h + 2 pad, w + 2 pad) float32.
    fines: per azimuth, read what lies between the steps of its sloped lines (row crossings, cell
    pieces' peaks and quarter points; the horizon maps' sweeps, see ``_radii``).
    Each azimuth is computed whole by one thread: the bytes do not depend on the thread count."""
    _native().sweep_batch(Ap, h, w, pad, _i32(ks), _i32(flips), _i32(fines), kfar, bool(nearest), st_t, _i32(st_c), _i32(st_r),
                          st_fx, st_fy, _i32(st_n), inv_lens, cap0, bool(line_order), Pzs, bufs, _i32(slots), out,
                          _threads_for(h * w))


def _accumulate(acc, wt, ra, ta, rb, tb):
    """acc (h, w) int32 += round(wt * ra * rb * FIXED_SCALE), exactly; ra, rb float32 (h, w), or
    (w, h) read transposed when ta / tb."""
    _native().accumulate(acc, float(wt), ra, bool(ta), rb, bool(tb), _threads_for(acc.size))


def _finish(acc, norm, out):
    """out (h, w) float32 = clip(acc / norm, 0, 1)."""
    _native().finish(acc, float(norm), out, _threads_for(acc.size))


def _lowpass_occluded(a, out):
    """out = a + min(1, (1 - a) / FILTER_RAMP) (binomial(a) - a) where a < 1 (binomial: 3x3, wrapped),
    else exactly 1; float32 (h, w)."""
    _native().lowpass_occluded(a, out, FILTER_RAMP, _threads_for(a.size))


def _accumulate_bent(ax, ay, az, coef, src, slots):
    """ax, ay, az (h, w) float32 += the bent normal's terms of the radii src[slots[b]] with
    coefficients coef[b] (w cos phi, w sin phi, w); see _Extras."""
    _native().accumulate_bent(ax, ay, az, np.ascontiguousarray(coef, np.float64), src, _i32(slots),
                              _threads_for(ax.size))


def _finish_bent(acc, out, acct=None):
    """out (h, w, 3) float32 = unit vectors along the sums acc (3, h, w), plus acct (3, w, h) read
    transposed when given (the transposed frame's sums, added in float32); (0, 0, 1) where all are 0."""
    _native().finish_bent(acc, acc if acct is None else acct, acct is not None, out,
                          _threads_for(out.shape[0] * out.shape[1]))


def _horizon_sines(src, transposed, out):
    """out (h, w) float32 = sqrt(1 - r^2) of the radii src, (h, w) or (w, h) when transposed."""
    _native().horizon_sines(src, bool(transposed), out, _threads_for(out.size))


def check_depth(depth):
    """The depth map as an array, refused (UsageError) unless it is 2-D, real and finite (the
    NaN/Inf count and the first position named)."""
    d = np.asarray(depth)
    if d.ndim != 2 or d.shape[0] < 1 or d.shape[1] < 1:
        raise UsageError(f"depth must be a 2-D (H, W) array with H, W >= 1, got shape {d.shape}")
    if not np.issubdtype(d.dtype, np.number) or np.iscomplexobj(d):
        raise UsageError(f"depth must hold real numbers, got dtype {d.dtype}")
    finite = np.isfinite(d)
    if not finite.all():
        bad = np.argwhere(~finite)[0]
        raise UsageError(
            f"depth holds {int((~finite).sum())} NaN/Inf values, first at row {bad[0]}, col {bad[1]}"
        )
    return d


def check_directions(directions):
    """The direction count D as an int, refused (UsageError) unless a whole number from
    MIN_DIRECTIONS to MAX_DIRECTIONS (not a bool)."""
    if isinstance(directions, bool) or not isinstance(directions, (int, np.integer)):
        raise UsageError(f"directions must be an integer from {MIN_DIRECTIONS} to {MAX_DIRECTIONS}, got {directions!r}")
    n = int(directions)
    if not MIN_DIRECTIONS <= n <= MAX_DIRECTIONS:
        raise UsageError(f"directions must be from {MIN_DIRECTIONS} to {MAX_DIRECTIONS}, got {n}")
    return n


@dataclass(frozen=True)
class _Azimuth:
    frame: str  # "x": sweep along rows of the map; "y": along rows of its transpose
    k: int  # rows (of the swept array) moved per w steps; the line closes after w steps
    flip: bool  # view towards decreasing columns of the swept array
    inv_len: float  # 1 / texture-space length of one step
    phi: float  # the direction actually swept, radians in [0, 2 pi)


def _plan(h, w, directions):
    """The swept direction for each azimuth index (rounded so lines close)."""
    plan = []
    for j in range(directions):
        phi = 2.0 * math.pi * j / directions
        dc = w * math.cos(phi)  # texels along columns (s) per unit of texture space
        dr = -h * math.sin(phi)  # rows grow downwards, t upwards
        if abs(dc) >= abs(dr):
            k = int(math.floor(dr / abs(dc) * w + 0.5))
            k = max(-w, min(w, k))
            flip = dc < 0
            ds, dt = (-1.0 if flip else 1.0) / w, -(k / w) / h
            plan.append(_Azimuth("x", k, flip, 0.0, 0.0))
        else:
            k = int(math.floor(dc / abs(dr) * h + 0.5))
            k = max(-h, min(h, k))
            flip = dr < 0
            ds, dt = (k / h) / w, -(-1.0 if flip else 1.0) / h
            plan.append(_Azimuth("y", k, flip, 0.0, 0.0))
        a = plan[-1]
        plan[-1] = _Azimuth(a.frame, a.k, a.flip, 1.0 / math.hypot(ds, dt),
                            math.atan2(dt, ds) % (2.0 * math.pi))
    return plan


def _weights(plan):
    """Twice the area of each polygon triangle per unit radius: sin(phi_{j+1} - phi_j)."""
    n = len(plan)
    out = []
    for j in range(n):
        dphi = (plan[(j + 1) % n].phi - plan[j].phi) % (2.0 * math.pi)
        out.append(math.sin(dphi) if dphi < math.pi else 0.0)
    return out


def _stencil(k, w, h, near, inner=INNER):
    """Exact bilinear sample points on the texel's own line within ``near`` steps.

    Returns (t, col0, row0, fx, fy): step distance, the cell's corner offset
    (steps along, signed rows across) and the bilinear fractions.  Points: every
    column crossing, every row crossing, and the midpoints between consecutive
    crossings after the first (inside the first cell the slope from the texel
    is linear in t, so its ends suffice; the t -> 0+ end is done in the kernel),
    or the points at the fractions ``inner`` of each such piece.
    """
    sgn = (k > 0) - (k < 0)
    ak = abs(k)
    pts = {}  # t -> (c0, fx, r0, fy)
    for m in range(1, near + 1):
        r0, rem = divmod(k * m, w)
        pts[float(m)] = (m, 0.0, r0, rem / w)
    if ak:
        n = 1
        while n * w <= near * ak:
            c0, rem = divmod(n * w, ak)
            t = n * w / ak
            if t not in pts:
                r0 = n * sgn if sgn > 0 else -n
                pts[t] = (c0, rem / ak, r0, 0.0)
            n += 1
    ts = sorted(pts)
    if NEAR_MIDPOINTS:
        for a, b in zip(ts[:-1], ts[1:], strict=True):
            for f in inner:
                t = a + f * (b - a)
                x = t
                y = t * k / w
                c0 = math.floor(x)
                r0 = math.floor(y)
                pts[t] = (c0, x - c0, r0, y - r0)
    ts = sorted(pts)
    arr_t = np.array(ts, np.float64)
    arr_c = np.array([pts[t][0] for t in ts], np.int64)
    arr_fx = np.array([pts[t][1] for t in ts], np.float64)
    arr_r = np.array([pts[t][2] for t in ts], np.int64)
    arr_fy = np.array([pts[t][3] for t in ts], np.float64)
    return arr_t, arr_c, arr_r, arr_fx, arr_fy


def _nthreads():
    from mrtool import threads

    return max(1, threads.current())


def _batch_size(h, w):
    nthreads = _nthreads()
    # several azimuths per thread even out the threads' work (their costs differ by up to 25 %);
    # each slab is h * w float32, and the batch stays within 128 MiB (2 slabs at 4096), but
    # never below one azimuth per thread: at 8192 the cap alone left one core idle
    cap = (128 << 20) // max(1, 4 * h * w)
    return max(nthreads, min(4 * nthreads, cap))


#: A fine sweep (the horizon maps' sloped lines) runs every line offset through texel centres, w /
#: gcd(k, w) of them (2 on a 2:1 map, 3 on 3:2, 4 on 4:1), each a whole sweep: up to this many, or
#: more while offsets x texels stays within FINE_MAX_TEXEL_SWEEPS (a thin strip, 64 x 2, needs 32 of
#: 128 texels). Beyond both (16:9 at 1920 x 1080 would need 16), one family, each texel on the
#: nearest line (docs/ao.md, Horizon maps).
FINE_MAX_FAMILIES = 8
FINE_MAX_TEXEL_SWEEPS = 8 << 20


def _fine_families(k, w, h):
    """Line offsets a fine sweep of k rows per w steps runs on an (h, w) frame (1: one family)."""
    if k == 0 or abs(k) == w:
        return 1
    q = w // math.gcd(k, w)
    return q if q <= FINE_MAX_FAMILIES or q * h * w <= FINE_MAX_TEXEL_SWEEPS else 1


def inexact_horizons(shape, horizon_azimuths="compass") -> tuple[tuple[float, ...], int]:
    """The compass horizon azimuths (degrees, as swept) of an (H, W) map that come out inexact,
    and how many line offsets an exact sweep of them would need (0 when none): sloped lines (a
    non-square map's 45-degree azimuths) over both FINE_MAX_FAMILIES and FINE_MAX_TEXEL_SWEEPS,
    where each texel takes the horizon of the nearest line, as the AO's sweeps do (docs/ao.md,
    Horizon maps; 255 x 257 needs 255). "swept" horizons are never exact, as their mode says:
    ((), 0)."""
    h, w = shape
    if horizon_azimuths == "swept" or min(h, w) < 2:
        return (), 0
    out, need = [], 0
    for a in _plan(h, w, HORIZON_AZIMUTHS):
        fh, fw = (h, w) if a.frame == "x" else (w, h)
        if a.k != 0 and abs(a.k) != fw and _fine_families(a.k, fw, fh) == 1:
            out.append(math.degrees(a.phi))
            need = max(need, fw // math.gcd(a.k, fw))
    return tuple(out), need


def _radii(frames, scratch, items, near, nearest, pool, fine=False):
    """cos(horizon elevation) for the azimuths ``items`` [(_Azimuth, slot)] of one frame, written
    into pool[slot] ((h, w) in that frame).  fine: sloped lines also read what lies between their
    steps, as diagonal lines always do (row crossings, and the peak and quarter points of every
    cell piece where the surface is concave along the line), and the near field the quarter
    points of its pieces: the horizon maps' own sweeps (issue 17's 0.5 degrees on non-square maps,
    whose compass diagonals are such lines); the AO's sweeps stay as they are."""
    A, Ap, pad = frames[items[0][0].frame]
    h, w = A.shape
    sts = [_stencil(a.k, w, h, near, DIAGONAL_INNER if abs(a.k) == w or (fine and a.k != 0) else INNER)
           for a, _ in items]
    nmax = max(1, max(len(s[0]) for s in sts))
    nb = len(items)
    st_t = np.ones((nb, nmax), np.float64)
    st_c = np.zeros((nb, nmax), np.int64)
    st_r = np.zeros((nb, nmax), np.int64)
    st_fx = np.zeros((nb, nmax), np.float64)
    st_fy = np.zeros((nb, nmax), np.float64)
    st_n = np.zeros(nb, np.int64)
    for b, s in enumerate(sts):
        n = len(s[0])
        st_n[b] = n
        st_t[b, :n], st_c[b, :n], st_r[b, :n], st_fx[b, :n], st_fy[b, :n] = s
    ks = np.array([a.k for a, _ in items], np.int64)
    flips = np.array([a.flip for a, _ in items], np.bool_)
    inv = np.array([a.inv_len for a, _ in items], np.float64)
    slots = np.array([slot for _, slot in items], np.int64)
    Pzs, bufs = scratch[items[0][0].frame]
    fines = np.array([_fine_families(a.k, w, h) if fine else 0 for a, _ in items], np.int64)
    _sweep_batch(Ap, h, w, pad, ks, flips, fines, near, nearest, st_t, st_c, st_r, st_fx, st_fy, st_n, inv, STACK_START,
                 LINE_ORDER, Pzs, bufs, slots, pool)


@dataclass(frozen=True)
class AOPartial:
    """Polygon sums of one subset of azimuths, to be added by :func:`finish_ao`.

    ``sums`` is (H, W) int32: sum over j in ``indices`` of
    round(2**28 * sin(phi_{j+1} - phi_j) * r_j * r_{j+1}), r = cos(horizon
    elevation).  Integer sums add exactly, so any split of the azimuths gives
    bit-identical results.  Picklable, for farming azimuths out.
    """

    sums: np.ndarray
    directions: int
    indices: tuple
    depth_scale: float


def bake_ao_partial(depth, depth_scale, directions, azimuth_indices, *, near_steps=None, sampling="bilinear",
                    _extras=None):
    """Partial polygon sums over the azimuths ``azimuth_indices`` (each in [0, directions)).

    depth: (H, W) depth in [0, 1] (any finite values are accepted; only
    differences matter).  depth_scale >= 0 in tile widths.  The sum over a
    partition of range(directions), through :func:`finish_ao`, is
    bit-identical to :func:`bake_ao`.  near_steps and sampling are the
    quality knobs measured in docs/ao.md (defaults: the measured best).  ``_extras``: an
    :class:`_Extras` that also collects bent-normal sums and horizon maps from the same sweep
    (:func:`bake_ao_outputs`); None (every plain bake) runs exactly the plain path.
    """
    d = check_depth(depth)
    s = check_depth_scale(depth_scale)
    n = check_directions(directions)
    try:
        idx = sorted({int(i) for i in azimuth_indices})
    except (TypeError, ValueError):
        raise UsageError(f"azimuth indices must be integers in [0, {n}), got {azimuth_indices!r}") from None
    if any(i < 0 or i >= n for i in idx):
        raise UsageError(f"azimuth indices must be in [0, {n}), got {idx}")
    if sampling not in SAMPLINGS:
        raise UsageError(f"sampling {sampling!r}: use one of {', '.join(SAMPLINGS)}")
    nearest = sampling == "nearest"
    near = NEAR_STEPS if near_steps is None else int(near_steps)
    if near < 1:
        raise UsageError(f"near_steps must be >= 1, got {near_steps!r}")
    h, w = d.shape
    sums = np.zeros((h, w), np.int32)
    if not idx:
        return AOPartial(sums, n, (), s)
    plan = _plan(h, w, n)
    wts = _weights(plan)
    # float32 heights (only differences matter; float32 halves the memory)
    dmax = float(d.max())
    zrange = s * (dmax - float(d.min()))
    if not zrange <= MAX_RELIEF:
        raise UsageError(f"depth scale {s:g} x depth range {dmax - float(d.min()):g} is {zrange:.3g} tile widths "
                         f"of relief; at most {MAX_RELIEF:g}")
    # heights from the top (0) down: the top plateaus, where every horizon is 0 and AO exactly 1, are
    # exact zeros (as heights above the deepest point, 1e6 at depth scale 1e6, their rounding read
    # as horizons: AO 0.58 on a plateau with one pit)
    z = np.subtract(np.float32(d.min()), d, dtype=np.float32)
    z *= np.float32(s)
    pad = near + 2  # the stencil reaches near + 1 cells along and across
    # the sweeps read the padded copies' interiors: one copy per frame
    zp = np.pad(z, pad, mode="wrap")
    del z
    frames = {"x": (zp[pad:pad + h, pad:pad + w], zp, pad)}
    if any(a.frame == "y" for a in plan) or (_extras is not None and _extras.needs_y()):
        ztp = np.ascontiguousarray(zp.T)
        frames["y"] = (ztp[pad:pad + w, pad:pad + h], ztp, pad)
    sel = set(idx)
    seq = _order(n, sel, h * w)
    bsize = _batch_size(h, w)
    # which computation (position in seq) of each endpoint every triangle pairs: the first of
    # each, except that the polygon closes on the last computation of azimuth 0
    first, last = {}, {}
    for i, j in enumerate(seq):
        first.setdefault(j, i)
        last[j] = i
    tri = {}  # triangle a = (a, a + 1): (position of r_a, position of r_{a+1})
    for a in sel:
        b = (a + 1) % n
        tri[a] = (first[a], last[b] if b == 0 else first[b])
    uses = {}  # position -> triangles that read it
    for a, (pa, pb) in tri.items():
        uses.setdefault(pa, set()).add(a)
        uses.setdefault(pb, set()).add(a)
    # radii live in a pool of slabs: a batch writes into free slots, and a slot is freed when
    # every triangle reading it has been added; at most two are carried between batches (the
    # last of the previous batch, and r_0 when it is held), so the pool never grows
    pool = np.empty((bsize + 2, h * w), np.float32)
    free = list(range(bsize + 2))
    slot_of = {}  # position -> slot

    def radius(pos):
        # the radii of the computation at pos in its own frame, and whether that is transposed
        slab = pool[slot_of[pos]]
        return (slab.reshape(h, w), False) if plan[seq[pos]].frame == "x" else (slab.reshape(w, h), True)

    # line-order scratch, one set per worker, shared by both frames (same texel count)
    nworkers = min(_nthreads(), bsize) if LINE_ORDER else 0
    Pzs = np.empty((nworkers, h, w), np.float32)
    strip = _native().UNSHEAR_STRIP
    scratch = {"x": (Pzs, np.empty((nworkers, h, strip), np.float32)),
               "y": (Pzs.reshape(nworkers, w, h), np.empty((nworkers, w, strip), np.float32))}
    done = set()
    # progress: the sweeps of this bake, the extra horizon sweeps included
    total = len(seq) + (_extras.pending(sel) if _extras is not None else 0)
    report(PROGRESS_LABEL, 0, total)
    pos = 0
    while pos < len(seq):
        frame = plan[seq[pos]].frame
        batch = [pos]
        pos += 1
        while pos < len(seq) and len(batch) < bsize and plan[seq[pos]].frame == frame:
            batch.append(pos)
            pos += 1
        for p in batch:
            slot_of[p] = free.pop()
        fh, fw = (h, w) if frame == "x" else (w, h)
        _radii(frames, scratch, [(plan[seq[p]], slot_of[p]) for p in batch], near, nearest,
               pool.reshape(len(pool), fh, fw))
        if _extras is not None:
            _extras.take([p for p in batch if first[seq[p]] == p and seq[p] in sel], seq, plan,
                         pool.reshape(len(pool), fh, fw), slot_of, frame == "y")
        done.update(batch)
        for a, (pa, pb) in tri.items():
            if pa in done and pb in done and (pa in batch or pb in batch):
                _accumulate(sums, wts[a], *radius(pa), *radius(pb))
        for p in list(slot_of):
            if all(tri[a][0] in done and tri[a][1] in done for a in uses.get(p, ())):
                free.append(slot_of.pop(p))
        report(PROGRESS_LABEL, len(done), total)
    if _extras is not None:
        _extras.rest(frames, scratch, near, nearest, pool,
                     lambda k: report(PROGRESS_LABEL, len(seq) + k, total))
    return AOPartial(sums, n, tuple(idx), s)


#: Maps from this size (texels) recompute azimuth 0 at the end to close the polygon, instead of
#: holding its radii over the whole bake: one more azimuth (2 % of the time at D = 50) for one
#: slab less (64 MiB at 4096 x 4096), which keeps 4096 within 1 GiB.
RECOMPUTE_MIN_TEXELS = 4096 * 4096 // 2


def _order(n, sel, texels):
    """The azimuth indices to compute, in order: every endpoint of the triangles (j, j + 1) for j
    in sel, ascending, except for azimuth 0 when it closes the polygon (j = n - 1 in sel): then
    it comes last when nothing else needs it, and is computed twice (first and last) on maps of
    RECOMPUTE_MIN_TEXELS or more, so that its radii are never held over the whole bake."""
    needed = sorted(sel | {(i + 1) % n for i in sel})
    if (n - 1) in sel and len(needed) > 2:
        if 0 not in sel:
            return needed[1:] + [0]
        if texels >= RECOMPUTE_MIN_TEXELS:
            return needed + [0]
    return needed


def _norm(h, w, directions):
    wts = _weights(_plan(h, w, directions))
    scale = _native().FIXED_SCALE
    return float(sum(int(wt * 1.0 * 1.0 * scale + 0.5) for wt in wts))


def finish_ao(*partials, filtered=True):
    """AO from partial sums that together cover every azimuth exactly once.

    Returns (H, W) float32 visibility in [0, 1]; flat regions give exactly 1.
    ``filtered`` applies the low-pass filter (3x3 binomial, wrapped) at
    texels with some occlusion only, so unoccluded texels stay exactly 1.
    """
    if not partials:
        raise UsageError("finish_ao needs at least one AOPartial")
    for p in partials:
        if not isinstance(p, AOPartial):
            raise UsageError(f"finish_ao takes AOPartial values from bake_ao_partial, got {type(p).__name__}")
    p0 = partials[0]
    n = p0.directions
    seen = []
    for p in partials:
        if p.directions != n or p.sums.shape != p0.sums.shape or p.depth_scale != p0.depth_scale:
            raise UsageError(
                "partials disagree: all must come from the same map, depth scale and direction count "
                f"(got directions {n} and {p.directions}, shapes {p0.sums.shape} and {p.sums.shape}, "
                f"depth scales {p0.depth_scale} and {p.depth_scale})"
            )
        seen.extend(p.indices)
    if sorted(seen) != list(range(n)):
        missing = sorted(set(range(n)) - set(seen))
        dup = sorted({i for i in seen if seen.count(i) > 1})
        raise UsageError(
            f"partials must cover azimuths 0..{n - 1} exactly once (missing {missing[:10]}, repeated {dup[:10]})"
        )
    total = p0.sums.copy()
    for p in partials[1:]:
        total += p.sums
    h, w = total.shape
    ao = np.empty((h, w), np.float32)
    _finish(total, _norm(h, w, n), ao)
    if filtered:
        out = np.empty_like(ao)
        _lowpass_occluded(ao, out)
        ao = out
    return ao


def bake_ao(depth, depth_scale, *, directions=DEFAULT_DIRECTIONS, filtered=True, near_steps=None,
            sampling="bilinear"):
    """Ambient occlusion of a toroidal depth map (paper Section IV).

    depth: (H, W) depth in [0, 1], 0 = top (any finite values work: only
    differences matter).  depth_scale: physical depth of d = 1 in tile widths
    (>= 0).  directions: azimuth count D (paper: 50).  filtered: the paper's
    low-pass filter at occluded texels only.  Returns (H, W) float32
    visibility in [0, 1]; a flat map (or depth_scale 0) gives exactly 1.
    Output is byte-identical for any thread count.
    """
    n = check_directions(directions)
    part = bake_ao_partial(depth, depth_scale, n, range(n), near_steps=near_steps, sampling=sampling)
    return finish_ao(part, filtered=filtered)


def _unit_values(x, holds, values):
    """x as float64, refused unless finite and in [0, 1] (the AO and horizon encodings); holds /
    values name it in the two messages ("AO holds NaN/Inf values", "AO values must be in ...")."""
    a = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise UsageError(f"{holds} NaN/Inf values")
    if a.size and (a.min() < 0.0 or a.max() > 1.0):
        raise UsageError(f"{values} must be in [0, 1], got [{a.min():.6g}, {a.max():.6g}]")
    return a


def rescale_ao(ao, k):
    """Update AO baked at one depth scale for depth scaled by ``k`` (paper Eq. 6).

    AO' = AO / (k^2 (1 - AO) + AO), from r^2 = AO (Eq. 4) and R'^2 = (k H)^2 + r^2
    with H^2 = 1 - r^2 (Eq. 5).  ao: array of visibility in [0, 1]; k =
    new_depth_scale / old_depth_scale >= 0.  AO = 1 stays 1; k = 0 gives 1
    everywhere (no relief).  Returns float32 of ao's shape, in [0, 1].
    """
    kk = check_number(k, "scale", low=0.0)
    src = np.asarray(ao)
    flat = src.reshape(-1)
    out = np.empty(flat.shape, np.float32)
    # in float64, a block at a time: six whole-map float64 temporaries made an 8192 x 8192 map's
    # rescale peak at 2.6 GB
    for i in range(0, flat.size, RESCALE_BLOCK):
        a = _unit_values(flat[i:i + RESCALE_BLOCK], "AO holds", "AO values")
        den = kk * kk * (1.0 - a) + a
        with np.errstate(invalid="ignore", divide="ignore"):
            block = np.where(den > 0.0, a / np.where(den > 0.0, den, 1.0), 1.0)
        out[i:i + RESCALE_BLOCK] = np.clip(block, 0.0, 1.0)
    return out.reshape(src.shape)


#: Values per block of :func:`rescale_ao` (a few float64 temporaries of 8 MiB each).
RESCALE_BLOCK = 1 << 20


# --- bent normals and horizon maps from the same sweep (issue 17) -------------------------------

#: Horizon-map azimuths: 8, 45 degrees apart counter-clockwise from +s, as in Sloan and Cohen's
#: horizon maps (2000); packed as two RGBA textures (azimuths 0-3, 4-7), or one EXR.
HORIZON_AZIMUTHS = 8
#: Where the horizon map's azimuths come from: "compass" or "swept" (mrtool.choices.HORIZON_MODES).
HORIZON_MODES = _HORIZON_MODES


@dataclass(frozen=True)
class AOBake:
    """Everything one sweep gives (:func:`bake_ao_outputs`).

    ao: (H, W) float32 visibility in [0, 1], the same bytes as :func:`bake_ao`.
    bent_normal: (H, W, 3) float32 unit vectors, tangent space, OpenGL convention (x along +s,
    y along +t, z > 0 up), or None: the normalised integral of the unoccluded directions weighted
    by cos(theta) (docs/ao.md); exactly (0, 0, 1) where nothing is occluded.
    horizons: (H, W, 8) float32 sin(horizon elevation) in [0, 1] (elevations below 0 count as 0)
    at ``horizon_azimuths``, or None.  horizon_azimuths: the directions actually swept, degrees
    counter-clockwise from +s: 45 m, each rounded to a line that closes on the torus (at most
    1/(2 W) radian off), or with ``horizon_azimuths="swept"`` the AO's own azimuths nearest to them.
    """

    ao: np.ndarray
    bent_normal: np.ndarray | None
    horizons: np.ndarray | None
    horizon_azimuths: tuple


def _bent_coefficients(plan):
    """(D, 3): w_j cos phi_j, w_j sin phi_j, w_j with w_j the trapezoid weight of azimuth j (half
    the angle to each neighbour, on the rounded angles); the w_j sum to 2 pi."""
    n = len(plan)
    out = np.empty((n, 3), np.float64)
    for j in range(n):
        before = (plan[j].phi - plan[j - 1].phi) % (2.0 * math.pi)
        after = (plan[(j + 1) % n].phi - plan[j].phi) % (2.0 * math.pi)
        wt = 0.5 * (before + after)
        out[j] = (wt * math.cos(plan[j].phi), wt * math.sin(plan[j].phi), wt)
    return out




class _Extras:
    """Collects bent-normal sums and horizon maps while :func:`bake_ao_partial` sweeps.

    The bent normal reads each azimuth's radii once (:func:`_accumulate_bent`, one call per
    batch).  A horizon azimuth that the AO plan already sweeps (same line family) is
    copied from it; the others are swept once more at the end, through the same kernels.
    """

    def __init__(self, h, w, directions, bent, horizons, horizon_mode="compass", only=None):
        self.h, self.w = h, w
        plan = _plan(h, w, directions)
        self.coef = _bent_coefficients(plan)
        self.bent = bent
        self.acc = {}  # frame -> (3, h, w) float32 sums in that frame (transposed for "y")
        if not horizons:
            self.hplan = []
        elif horizon_mode == "swept":
            self.hplan = [plan[int(math.floor(m * directions / HORIZON_AZIMUTHS + 0.5)) % directions]
                          for m in range(HORIZON_AZIMUTHS)]
        else:
            self.hplan = _plan(h, w, HORIZON_AZIMUTHS)
        # the horizon indices this sweep makes (``only``: a farm share makes some of them)
        self.want = set(range(len(self.hplan))) if only is None else {int(m) for m in only} & set(range(len(self.hplan)))
        self.hz = {m: np.zeros((h, w), np.float32) for m in sorted(self.want)}
        key = {}
        for j, a in enumerate(plan):
            key.setdefault((a.frame, a.k, a.flip), j)
        # horizon m -> the AO azimuth with the same lines (None: swept at the end). Rows, columns and
        # diagonals read the same points in the AO's sweep as in a fine one; other sloped lines (the
        # compass diagonals of a non-square map) are swept fine of their own (see _radii), except
        # with "swept" azimuths, whose point is to cost nothing (docs/ao.md, Horizon maps)
        def coarse_is_fine(a):
            width = w if a.frame == "x" else h
            return horizon_mode == "swept" or a.k == 0 or abs(a.k) == width or min(h, w) < 2

        self.source = [key.get((a.frame, a.k, a.flip)) if coarse_is_fine(a) else None for a in self.hplan]
        self.have = set()

    def needs_y(self):
        return any(a.frame == "y" for a in self.hplan)

    def take(self, positions, seq, plan, pool, slot_of, transposed):
        """After a batch: add its azimuths (positions, each azimuth's first computation) to the
        bent sums; copy the horizons it swept."""
        if not positions:
            return
        if self.bent:
            coef = np.ascontiguousarray(self.coef[[seq[p] for p in positions]])
            slots = np.array([slot_of[p] for p in positions], np.int64)
            acc = self.acc.get(transposed)
            if acc is None:
                acc = self.acc[transposed] = np.zeros((3,) + pool.shape[1:], np.float32)
            _accumulate_bent(acc[0], acc[1], acc[2], coef, pool, slots)
        for m, j in enumerate(self.source):
            if j is None or m in self.have or m not in self.want:
                continue
            for p in positions:
                if seq[p] == j:
                    _horizon_sines(pool[slot_of[p]], transposed, self.hz[m])
                    self.have.add(m)
                    break

    def pending(self, sel):
        """How many horizon azimuths :meth:`rest` will sweep when the AO sweeps the azimuths
        ``sel`` (those :meth:`take` cannot copy)."""
        return sum(1 for m in self.want if self.source[m] is None or self.source[m] not in sel)

    def rest(self, frames, scratch, near, nearest, pool, progress=None):
        """Sweep the horizon azimuths no AO azimuth shared (the pool is free again by now);
        ``progress(k)`` after each batch, k = how many of them are done."""
        h, w = self.h, self.w
        swept = 0
        for frame in ("x", "y"):
            todo = [m for m, a in enumerate(self.hplan) if a.frame == frame and m not in self.have and m in self.want]
            # diagonal lines first: worker t sweeps items t, t + n, ... of a batch, so this deals the
            # dear diagonals (about 2.3 ordinary sweeps each: their cells' points) out evenly
            todo.sort(key=lambda m: abs(self.hplan[m].k) != (w if frame == "x" else h))
            fh, fw = (h, w) if frame == "x" else (w, h)
            view = pool.reshape(len(pool), fh, fw)
            for i in range(0, len(todo), len(pool)):
                chunk = todo[i:i + len(pool)]
                _radii(frames, scratch, [(self.hplan[m], s) for s, m in enumerate(chunk)], near, nearest, view,
                       fine=True)
                for s, m in enumerate(chunk):
                    _horizon_sines(view[s], frame == "y", self.hz[m])
                    self.have.add(m)
                swept += len(chunk)
                if progress is not None:
                    progress(swept)

    def _frame_sums(self):
        """The bent normal's sums of the map's own frame, (3, h, w) (zeros when none was swept
        there), and of the transposed frame, (3, w, h) or None."""
        acc = self.acc.get(False)
        if acc is None:
            acc = np.zeros((3, self.h, self.w), np.float32)
        return acc, self.acc.get(True)

    def bent_sums(self):
        """(3, h, w) float32: the bent normal's sums over the azimuths swept (both frames)."""
        acc, acct = self._frame_sums()
        if acct is not None:
            acc = acc + acct.transpose(0, 2, 1)
        return np.ascontiguousarray(acc)

    def bent_normal(self):
        # the two frames' sums are added inside the kernel (tiled), not through a transposed copy
        out = np.empty((self.h, self.w, 3), np.float32)
        acc, acct = self._frame_sums()
        _finish_bent(acc, out, acct)
        return out


def bake_ao_outputs(depth, depth_scale, *, directions=DEFAULT_DIRECTIONS, filtered=True, bent_normal=True,
                    horizons=True, horizon_azimuths="compass", near_steps=None) -> AOBake:
    """AO plus, from the same sweep, the bent normal and/or the 8-azimuth horizon map.

    Arguments as :func:`bake_ao` (the AO is the same bytes).  bent_normal, horizons: which extra
    outputs to make (the other field of the result is None).  The bent normal is not filtered.
    Costs (docs/ao.md): the bent normal one pass over each batch's radii; horizons a copy of the
    azimuths the AO already sweeps (0 and 180 degrees at D = 50, all 8 when 8 divides D) and one
    sweep for each of the others.  horizon_azimuths="swept" takes the AO's own azimuths nearest to
    45 m degrees instead (no extra sweep; needs D >= 8; the angles are in the result).
    """
    n = check_directions(directions)
    if horizon_azimuths not in HORIZON_MODES:
        raise UsageError(f"horizon azimuths {horizon_azimuths!r}: use one of {', '.join(HORIZON_MODES)}")
    if horizons and horizon_azimuths == "swept" and n < HORIZON_AZIMUTHS:
        raise UsageError(f"horizon azimuths 'swept' need at least {HORIZON_AZIMUTHS} directions, got {n}")
    d = check_depth(depth)
    h, w = d.shape
    ex = _Extras(h, w, n, bool(bent_normal), bool(horizons), horizon_azimuths)
    part = bake_ao_partial(d, depth_scale, n, range(n), near_steps=near_steps, _extras=ex)
    occlusion = finish_ao(part, filtered=filtered)
    bent = ex.bent_normal() if bent_normal else None
    hz = np.stack([ex.hz[m] for m in range(len(ex.hplan))], axis=-1) if horizons else None
    az = tuple(math.degrees(a.phi) for a in ex.hplan)
    return AOBake(occlusion, bent, hz, az)


def bake_horizons(depth, depth_scale) -> AOBake:
    """The compass horizon map alone (``horizons`` and ``horizon_azimuths`` of the result; its ``ao``
    is a D = 8 bake's, not the paper's). At D = 8 every compass azimuth is one of the AO's own
    sweeps, so these 8 sweeps give the bytes that :func:`bake_ao_outputs` gives at any D (D + 6
    sweeps at D = 50: tests/test_ao_extras.py) for a sixth of the cost."""
    return bake_ao_outputs(depth, depth_scale, directions=HORIZON_AZIMUTHS, bent_normal=False, horizons=True)


# --- the same outputs from a share of the azimuths (the farm, mrtool.farm.ao) ------------------


@dataclass(frozen=True)
class OutputsPartial:
    """What :func:`bake_outputs_partial` sweeps for a share of the azimuths; picklable.

    ao: the share's :class:`AOPartial`.  bent: (3, H, W) float32 sums of the bent normal's
    quadrature terms over the share's azimuths (tangent space, unnormalised), or None.
    horizons: {m: (H, W) float32 sin(horizon elevation)} for the horizon indices m this share
    made (each horizon is one azimuth's, so it is made by exactly one share).
    horizon_azimuths: the 8 horizon directions, degrees (as :class:`AOBake`).
    """

    ao: AOPartial
    bent: np.ndarray | None
    horizons: dict
    horizon_azimuths: tuple


def horizon_sources(shape, directions=DEFAULT_DIRECTIONS, horizon_azimuths="compass"):
    """For each of the 8 horizon azimuths of a (H, W) map: the AO azimuth index whose sweep it is
    copied from, or None when it is swept on its own (compass directions the AO does not
    sweep).  A share that sweeps that AO azimuth makes the horizon for nothing."""
    h, w = shape
    n = check_directions(directions)
    if horizon_azimuths not in HORIZON_MODES:
        raise UsageError(f"horizon azimuths {horizon_azimuths!r}: use one of {', '.join(HORIZON_MODES)}")
    if horizon_azimuths == "swept" and n < HORIZON_AZIMUTHS:
        raise UsageError(f"horizon azimuths 'swept' need at least {HORIZON_AZIMUTHS} directions, got {n}")
    return list(_Extras(h, w, n, False, True, horizon_azimuths, only=()).source)


def bake_outputs_partial(depth, depth_scale, directions, azimuth_indices, *, bent_normal=True, horizons=(),
                         horizon_azimuths="compass", near_steps=None) -> OutputsPartial:
    """:func:`bake_ao_partial` plus the bent normal's sums over the same azimuths and the horizon
    maps ``horizons`` (indices 0-7; each copied from the share's own sweep when its azimuth is
    among the share's, see :func:`horizon_sources`, else swept once more).  azimuth_indices must
    not be empty.  Shares over a partition of range(directions), with every horizon made once,
    give :func:`bake_ao_outputs`'s result through :func:`finish_outputs`: the AO and horizons the
    same bytes, the bent normal to float32 rounding of the sums' order."""
    n = check_directions(directions)
    horizon_sources((1, 1), n, horizon_azimuths)  # refuses a bad mode before work
    d = check_depth(depth)
    try:
        want = sorted({int(m) for m in horizons})
    except (TypeError, ValueError):
        raise UsageError(f"horizon indices must be integers 0 to {HORIZON_AZIMUTHS - 1}, got {horizons!r}") from None
    if any(m < 0 or m >= HORIZON_AZIMUTHS for m in want):
        raise UsageError(f"horizon indices must be 0 to {HORIZON_AZIMUTHS - 1}, got {want}")
    if not list(azimuth_indices):
        raise UsageError("a share of the outputs needs at least one AO azimuth")
    h, w = d.shape
    ex = _Extras(h, w, n, bool(bent_normal), bool(want), horizon_azimuths, only=want)
    part = bake_ao_partial(d, depth_scale, n, azimuth_indices, near_steps=near_steps, _extras=ex)
    plan_az = _Extras(h, w, n, False, True, horizon_azimuths, only=()).hplan
    return OutputsPartial(part, ex.bent_sums() if bent_normal else None, dict(ex.hz),
                          tuple(math.degrees(a.phi) for a in plan_az))


def add_outputs(a, b) -> OutputsPartial:
    """Two shares of disjoint azimuths and horizons as one (the AO's integer sums exactly, the bent
    sums in float32)."""
    if a.horizon_azimuths != b.horizon_azimuths or (a.bent is None) != (b.bent is None):
        raise UsageError("shares of different bakes cannot be added (horizon azimuths or bent normal differ)")
    if a.ao.sums.shape != b.ao.sums.shape or a.ao.directions != b.ao.directions \
            or a.ao.depth_scale != b.ao.depth_scale:
        raise UsageError("shares of different bakes cannot be added")
    if set(a.ao.indices) & set(b.ao.indices):
        raise UsageError(f"shares overlap in azimuths {sorted(set(a.ao.indices) & set(b.ao.indices))[:10]}")
    if set(a.horizons) & set(b.horizons):
        raise UsageError(f"shares both made horizons {sorted(set(a.horizons) & set(b.horizons))}")
    part = AOPartial(a.ao.sums + b.ao.sums, a.ao.directions, tuple(sorted(a.ao.indices + b.ao.indices)),
                     a.ao.depth_scale)
    bent = None if a.bent is None else a.bent + b.bent
    return OutputsPartial(part, bent, {**a.horizons, **b.horizons}, a.horizon_azimuths)


def finish_outputs(*partials, filtered=True) -> AOBake:
    """:class:`AOBake` from shares that together cover every azimuth once (and each horizon they
    hold once): AO as :func:`finish_ao`, the bent normal normalised, the horizons stacked (None
    when no share holds any)."""
    if not partials:
        raise UsageError("finish_outputs needs at least one OutputsPartial")
    total = partials[0]
    for p in partials[1:]:
        total = add_outputs(total, p)
    if total.horizons and sorted(total.horizons) != list(range(HORIZON_AZIMUTHS)):
        raise UsageError(f"shares hold horizons {sorted(total.horizons)}, not all {HORIZON_AZIMUTHS}")
    occlusion = finish_ao(total.ao, filtered=filtered)
    bent = None
    if total.bent is not None:
        h, w = total.bent.shape[1:]
        bent = np.empty((h, w, 3), np.float32)
        _finish_bent(np.ascontiguousarray(total.bent, np.float32), bent)
    hz = None
    if total.horizons:
        hz = np.stack([total.horizons[m] for m in range(HORIZON_AZIMUTHS)], axis=-1)
    return AOBake(occlusion, bent, hz, total.horizon_azimuths if hz is not None else ())


def rescale_horizons(sines, k):
    """A horizon map for depth scaled by ``k`` (exact, unlike Eq. 6 for AO).

    Scaling heights by k scales the slope to every point by k and keeps the steepest one, so the
    horizon's tangent goes from tan(e) to k tan(e): sin(e') = k s / sqrt(1 - s^2 + k^2 s^2) with
    s = sin(e).  sines: array of sin(horizon elevation) in [0, 1] (the horizon map's encoding);
    k >= 0.  0 stays 0 (an open horizon), 1 stays 1 for k > 0; k = 0 gives 0.  Returns float32
    of the input's shape.
    """
    kk = check_number(k, "scale", low=0.0)
    s = _unit_values(sines, "horizon sines hold", "horizon sines")
    den = np.sqrt(np.maximum(1.0 - s * s + kk * kk * s * s, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(den > 0.0, kk * s / np.where(den > 0.0, den, 1.0), 0.0)
    return np.clip(out, 0.0, 1.0).astype(np.float32)
