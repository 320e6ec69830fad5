"""Toroidal resampling of a tiled layer onto an output grid.

A layer of h x w texels, repeated ``tile`` times across the output, is sampled at the output's texel
centres: output texel (row, col) sits at s = (col + 0.5) / W, t = 1 - (row + 0.5) / H
(docs/conventions.md) and reads the layer at (tile * s, tile * t), wrapped. The wrap is anchored at
the texture-space origin (s, t) = (0, 0), the bottom-left corner, exactly as a shader sampling the
layer with ``tile * uv`` and a repeat wrap mode: with a fractional tile factor the output's bottom
row lines up with the layer's bottom row, not its top row.

Filtering is separable. Along an axis, one output step covers ``a = tile * n / N`` layer texels.

- Magnification (a <= 1): Keys' cubic convolution with a = -1/2 (Catmull-Rom; R. Keys, "Cubic
  convolution interpolation for digital image processing", IEEE TASSP 29(6), 1981). It interpolates
  (a sample on a texel centre returns that texel exactly), is C1 and reproduces quadratics, so a
  magnified layer is smooth, with no bilinear creases.
- Minification (a > 1): the Lanczos-3 windowed sinc stretched by ``a`` and renormalised: a prefilter
  whose support covers the output texel's footprint (the usual resize construction, as in
  ImageMagick's and Pillow's resize). Its response is 0.18 at 0.6 cycles per output texel and under
  0.01 from 0.75 up (Keys' would be 0.27 and 0.06), so a layer tiled 14.5 times into a 1024 output
  does not alias. At a = 1 both kernels are the identity on texel centres, so the switch is
  continuous where it matters most (same size, whole tile factors).

Both kernels have negative lobes: a sharp step overshoots by a few percent. Callers clip values
with a fixed range (depth, AO) after resampling.

The filter is applied as taps (per output line, the layer lines and their weights; columns, then
rows), one small matrix-vector product per output line, so the cost is O(taps * pixels) and whole
tile factors, fractional ones and different sizes are one code path.
"""

from __future__ import annotations

from mrtool.errors import UsageError

#: Keys' free parameter: -1/2 is the only value whose interpolant is third-order accurate (Keys 1981).
KEYS_A = -0.5
#: Keys' kernel support radius, in texels.
KEYS_RADIUS = 2.0
#: Lanczos lobes: 3 is the common choice for image reduction (sharp transition, small ringing).
LANCZOS_LOBES = 3


def keys_kernel(x):
    """Keys' cubic convolution kernel (a = -1/2) at offsets ``x`` in texels; 0 for |x| >= 2."""
    import numpy as np

    ax = np.abs(np.asarray(x, dtype=np.float64))
    a = KEYS_A
    inner = (a + 2.0) * ax**3 - (a + 3.0) * ax**2 + 1.0
    outer = a * ax**3 - 5.0 * a * ax**2 + 8.0 * a * ax - 4.0 * a
    return np.where(ax < 1.0, inner, np.where(ax < 2.0, outer, 0.0))


def lanczos_kernel(x, lobes: int = LANCZOS_LOBES):
    """Lanczos windowed sinc, sinc(x) sinc(x / lobes) for |x| < lobes, else 0."""
    import numpy as np

    x = np.asarray(x, dtype=np.float64)
    return np.where(np.abs(x) < lobes, np.sinc(x) * np.sinc(x / lobes), 0.0)


def axis_positions(n_out: int, n_in: int, tile: float, *, flip: bool):
    """Layer texel coordinates (texel centres at integers, not yet wrapped) read by each output texel.

    ``flip`` is True for rows: t grows upwards, so the wrap is anchored at the bottom row.
    """
    import numpy as np

    a = tile * n_in / n_out
    p = a * (np.arange(n_out, dtype=np.float64) + 0.5) - 0.5
    if flip:
        # Row r of the output is at t = 1 - (r + .5) / N; the layer row read at tile * t is
        # n - tile * n * t - 0.5 = p + n * (1 - tile). Reduce the offset mod n to keep numbers small.
        p = p + (n_in * (1.0 - tile)) % n_in
    return p


def axis_taps(n_out: int, n_in: int, tile: float, *, flip: bool):
    """One axis's filter as taps: ``(idx, w)``, (n_out, taps) layer indices (wrapped modulo
    ``n_in``: toroidal) and float32 weights whose rows sum to 1; None when every output texel is
    the layer's mean (below). A tap that wraps onto an index already used simply adds to it.
    """
    import numpy as np

    p = axis_positions(n_out, n_in, tile, flip=flip)
    a = tile * n_in / n_out
    if a >= n_in:
        # One output texel covers a whole layer period or more: the stretched kernel, summed over
        # the wrapped taps, is flat to within its response at >= 1 cycle per footprint (Lanczos-3:
        # 0.003), so every output texel is the layer's mean. This also bounds the taps (and memory)
        # for absurd tile factors.
        return None
    if a <= 1.0:
        scale, radius, kernel = 1.0, KEYS_RADIUS, keys_kernel
    else:
        scale, radius, kernel = a, LANCZOS_LOBES * a, lanczos_kernel
    taps = int(np.ceil(2.0 * radius)) + 1
    first = np.floor(p - radius).astype(np.int64) + 1
    idx = first[:, None] + np.arange(taps, dtype=np.int64)[None, :]
    w = kernel((idx - p[:, None]) / scale)
    w /= w.sum(axis=1, keepdims=True)
    return idx % n_in, w.astype(np.float32)


def _filter_rows(x, n_out: int, tile: float, *, flip: bool):
    """``x`` (n, M) float32, each row a layer line, filtered onto ``n_out`` rows: per output row
    the weighted sum of its taps' rows (one small matrix-vector product each; numpy only, where
    scipy.sparse cost 0.18 s of every combine's start-up)."""
    import numpy as np

    taps = axis_taps(n_out, x.shape[0], tile, flip=flip)
    if taps is None:
        mean = x.mean(axis=0, dtype=np.float64).astype(np.float32)
        return np.ascontiguousarray(np.broadcast_to(mean, (n_out, x.shape[1])))
    idx, w = taps
    n, k = x.shape[0], idx.shape[1]
    out = np.empty((n_out, x.shape[1]), np.float32)
    for j in range(n_out):
        first = int(idx[j, 0])   # the taps are consecutive lines modulo n: a view unless they wrap
        lines = x[first:first + k] if first + k <= n else x[idx[j]]
        np.matmul(w[j], lines, out=out[j])
    return out


def _integer_shift(n_out: int, n_in: int, tile: float, *, flip: bool):
    """Index array when this axis is a pure gather (one layer texel per output texel), else None."""
    import numpy as np

    if tile * n_in != n_out:
        return None
    p = axis_positions(n_out, n_in, tile, flip=flip)
    r = np.rint(p)
    if np.max(np.abs(p - r)) > 1e-9:
        return None
    return r.astype(np.int64) % n_in


def _gather(a, idx, axis: int):
    """``np.take(a, idx, axis)`` for the index arrays of :func:`_integer_shift` (a few runs of
    consecutive indices: the layer repeated and shifted), each run copied as one slice. Measured on
    a 4096 x 4096 x 5 float32 stack at tile 1: 1.8-2.3 s of CPU for the fancy-indexed gathers of
    both axes, 0.16 s this way (same values; the copy is always a new array)."""
    import numpy as np

    breaks = np.flatnonzero(np.diff(idx) != 1) + 1
    starts = np.concatenate(([0], breaks))
    ends = np.concatenate((breaks, [len(idx)]))
    out = np.empty(a.shape[:axis] + (len(idx),) + a.shape[axis + 1:], a.dtype)
    lead = (slice(None),) * axis
    for s0, e0 in zip(starts.tolist(), ends.tolist(), strict=True):
        first = int(idx[s0])
        out[lead + (slice(s0, e0),)] = a[lead + (slice(first, first + e0 - s0),)]
    return out


def resample_tiled(img, out_shape: tuple[int, int], tile: float = 1.0):
    """Sample a toroidal layer, repeated ``tile`` times, at the texel centres of an output grid.

    img: (h, w) or (h, w, C) array, any real values (float32 result). out_shape: (H, W) > 0.
    tile: tile factor > 0, the same along both axes (fractional allowed; the result then does not
    tile by itself, which the caller decides about). Returns (H, W) or (H, W, C) float32.
    Linear in ``img``: constants stay constant, and a map of values in [lo, hi] stays in that range
    except for a few percent of overshoot next to sharp steps.
    """
    import numpy as np

    arr = np.asarray(img, dtype=np.float32)
    if arr.ndim not in (2, 3) or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise UsageError(f"resample: expected an (H, W) or (H, W, C) map, got shape {arr.shape}")
    try:
        big_h, big_w = (int(v) for v in out_shape)
    except (TypeError, ValueError):
        raise UsageError(f"resample: output size must be two integers, got {out_shape!r}") from None
    if big_h < 1 or big_w < 1:
        raise UsageError(f"resample: output size must be positive, got {big_w}x{big_h}")
    if not (np.isfinite(tile) and tile > 0):
        raise UsageError(f"resample: tile factor must be a finite number > 0, got {tile!r}")
    squeeze = arr.ndim == 2
    if squeeze:
        arr = arr[:, :, None]
    h, w, c = arr.shape

    # Columns first, on the layer's own rows: the only transposed array is (h, W, C), never the
    # (H, W, C) output, whose rows then come straight out of one filter pass (or a row gather).
    cols = _integer_shift(big_w, w, tile, flip=False)
    if cols is not None:
        tmp = _gather(arr, cols, 1)
    else:
        t2 = np.ascontiguousarray(arr.transpose(1, 0, 2)).reshape(w, h * c)
        tmp = np.ascontiguousarray(_filter_rows(t2, big_w, tile, flip=False).reshape(big_w, h, c).transpose(1, 0, 2))
    rows = _integer_shift(big_h, h, tile, flip=True)
    if rows is not None:
        out = _gather(tmp, rows, 0)
    else:
        out = _filter_rows(tmp.reshape(h, big_w * c), big_h, tile, flip=True).reshape(big_h, big_w, c)
    out = np.ascontiguousarray(out, dtype=np.float32)
    return out[:, :, 0] if squeeze else out
