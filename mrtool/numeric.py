"""Transforms, running sums and percentiles on numpy alone: what derive and integrate used scipy for.

Importing ``scipy.fft`` costs 0.3-0.6 s of CPU on the 2-core machine, ``scipy.ndimage`` about as
much (scipy 1.17's array-API layer touches every lazy numpy submodule), more than the work of a
512x512 ``derive`` (docs/benchmarks.md "Start-up"). numpy's own FFT (pocketfft, the same library
scipy.fft wraps) is part of ``import numpy`` and transforms float32 in float32 since numpy 2.0, so:

* :func:`rfft2` / :func:`irfft2`: numpy.fft's, float32 in, complex64 / float32 out;
* :func:`dctn` / :func:`idctn`: the orthonormal DCT-II and its inverse (DCT-III) along every axis,
  by Makhoul's reordering into one real FFT of the same length (J. Makhoul, "A fast cosine
  transform in one and two dimensions", IEEE TASSP 28(1), 1980); scipy.fft's ``dctn(x, type=2,
  norm="ortho")`` and ``idctn`` to float32 rounding (tests/test_numeric.py);
* :func:`uniform_filter1d`: the box mean along one axis with wrapped or mirrored borders, from
  float64 running sums; scipy.ndimage's to float32 rounding;
* :func:`percentile`: np.percentile's default method bit for bit, without the numpy.ma import.

numpy.fft runs on one thread (scipy's took ``workers``), and these are slower than scipy's per
call (at 2048x2048 a DCT 3-5x, a box mean 2-4x); at 512x512 each takes a few milliseconds, far
less than the import they save.
"""

from __future__ import annotations


def rfft2(x):
    """2-D real FFT over the last two axes (float32 -> complex64)."""
    import numpy as np

    return np.fft.rfft2(x)


def irfft2(f, shape):
    """Inverse of :func:`rfft2` to real ``shape`` (complex64 -> float32)."""
    import numpy as np

    return np.fft.irfft2(f, s=shape)


def _dct2_axis(x, axis: int):
    """Orthonormal DCT-II of ``x`` along ``axis``."""
    import numpy as np

    x = np.moveaxis(x, axis, -1)
    n = x.shape[-1]
    real = np.float32 if x.dtype == np.float32 else np.float64
    # v = x[0], x[2], x[4], ..., then the odd samples backwards: with z[k] = exp(-i pi k / 2n) V[k]
    # (V = DFT of v), the unnormalised DCT is Y[k] = 2 Re z[k] and Y[n - k] = -2 Im z[k] (Makhoul).
    v = np.concatenate([x[..., ::2], x[..., 1::2][..., ::-1]], axis=-1)
    spec = np.fft.rfft(v, axis=-1)
    k = np.arange(spec.shape[-1])
    z = spec * np.exp(-0.5j * np.pi * k / n).astype(spec.dtype)
    y = np.empty(x.shape, real)
    y[..., : n // 2 + 1] = z.real
    m = (n - 1) // 2
    if m:
        y[..., n // 2 + 1:] = -z.imag[..., m:0:-1]
    scale = np.full(n, np.sqrt(2.0 / n))   # 2 x the orthonormal factors sqrt(1 / 4n), sqrt(1 / 2n)
    scale[0] = np.sqrt(1.0 / n)
    y *= scale.astype(real)
    return np.moveaxis(y, -1, axis)


def _idct2_axis(y, axis: int):
    """Inverse of :func:`_dct2_axis` (the orthonormal DCT-III) along ``axis``."""
    import numpy as np

    y = np.moveaxis(y, axis, -1)
    n = y.shape[-1]
    real = np.float32 if y.dtype == np.float32 else np.float64
    cplx = np.complex64 if real is np.float32 else np.complex128
    scale = np.full(n, np.sqrt(n / 2.0))
    scale[0] = np.sqrt(float(n))
    half = y * scale.astype(real)   # Y[k] / 2, Y the unnormalised coefficients
    # V[k] = (Y[k] - i Y[n - k]) / 2 * exp(i pi k / 2n) for k <= n / 2 (Y[n] = 0); v = inverse DFT
    h = n // 2 + 1
    rev = np.zeros(half.shape[:-1] + (h,), real)
    rev[..., 1:] = half[..., : n - h: -1]   # Y[n - k] / 2 for k = 1 .. h - 1
    k = np.arange(h)
    spec = (half[..., :h] - 1j * rev).astype(cplx) * np.exp(0.5j * np.pi * k / n).astype(cplx)
    v = np.fft.irfft(spec, n=n, axis=-1).astype(real, copy=False)
    x = np.empty_like(v)
    first = (n + 1) // 2
    x[..., ::2] = v[..., :first]
    x[..., 1::2] = v[..., first:][..., ::-1]
    return np.moveaxis(x, -1, axis)


def dctn(x):
    """Orthonormal 2-D DCT-II over the last two axes (scipy.fft.dctn(x, type=2, norm="ortho"))."""
    import numpy as np

    x = np.asarray(x)
    return _dct2_axis(_dct2_axis(x, -1), -2)


def idctn(y):
    """Inverse of :func:`dctn` (scipy.fft.idctn(y, type=2, norm="ortho"))."""
    import numpy as np

    y = np.asarray(y)
    return _idct2_axis(_idct2_axis(y, -2), -1)


def uniform_filter1d(x, size: int, axis: int, *, wrap: bool):
    """Mean over ``size`` (odd, >= 1) consecutive samples centred on each along ``axis``: wrapped
    (``wrap``, scipy.ndimage's mode "grid-wrap") or mirrored about the border sample edges (mode
    "reflect": d c b a | a b c d). Running sums in float64; the result has ``x``'s float dtype."""
    import numpy as np

    x = np.asarray(x)
    r = size // 2
    n = x.shape[axis]
    if r <= n:   # the window reaches past one border by at most the whole axis: three pieces
        def part(start, stop, step=1):
            sl = [slice(None)] * x.ndim
            sl[axis] = slice(start, stop, step)
            return x[tuple(sl)]

        if wrap:
            pieces = [part(n - r, n), x, part(0, r)]
        else:   # d c b a | a b c d | d c b a
            left = part(r - 1, None, -1) if r else part(0, 0)
            right = part(n - 1, n - r - 1 if r < n else None, -1)
            pieces = [left, x, right]
        padded = np.concatenate(pieces, axis=axis, dtype=np.float64)
    else:
        pad = [(0, 0)] * x.ndim
        pad[axis] = (r, r)
        padded = np.pad(x, pad, mode="wrap" if wrap else "symmetric").astype(np.float64)
    # c[i] = sum of the first i padded samples (c[0] = 0); the window sum at j is c[j + size] - c[j]
    shape = list(padded.shape)
    shape[axis] += 1
    c = np.empty(shape, np.float64)
    first, rest = [slice(None)] * x.ndim, [slice(None)] * x.ndim
    first[axis], rest[axis] = slice(0, 1), slice(1, None)
    c[tuple(first)] = 0.0
    if axis == 0:
        # Along the first axis one vector add per line is 5x faster than np.cumsum (same sums,
        # same order, so the same bits).
        for i in range(padded.shape[0]):
            np.add(c[i], padded[i], out=c[i + 1])
    else:
        np.cumsum(padded, axis=axis, out=c[tuple(rest)])
    hi, lo = [slice(None)] * x.ndim, [slice(None)] * x.ndim
    hi[axis], lo[axis] = slice(size, size + n), slice(0, n)
    out = np.subtract(c[tuple(hi)], c[tuple(lo)])
    out *= 1.0 / size
    return out.astype(x.dtype if x.dtype.kind == "f" else np.float64, copy=False)


def percentile(x, q):
    """``np.percentile(x, q)`` (its default "linear" method) of finite values, by np.partition.

    np.percentile reaches np.unique, which imports numpy.ma: 0.03 s of a small command's start-up.
    q: percentages in [0, 100], a number or a sequence; returns float64 of the same shape."""
    import numpy as np

    a = np.asarray(x).ravel()
    qs = np.asarray(q, dtype=np.float64) / 100.0
    if a.size == 0:
        raise ValueError("percentile of an empty array")
    virtual = qs * (a.size - 1)
    below = np.floor(virtual).astype(np.intp)
    above = np.minimum(below + 1, a.size - 1)
    part = np.partition(a, sorted({int(i) for i in (*below.ravel(), *above.ravel())}))
    lo, hi = part[below], part[above]
    t = virtual - below
    # numpy's _lerp: from the nearer end, so t = 0 and t = 1 give the samples exactly
    diff = np.subtract(hi, lo)
    out = np.add(lo, diff * t)
    return np.where(t >= 0.5, np.subtract(hi, diff * (1 - t)), out)


def median(x):
    """``np.median(x)`` of finite values, bit for bit, by np.partition (np.median's NaN check
    imports numpy.ma: 0.03 s)."""
    import numpy as np

    a = np.asarray(x).ravel()
    if a.size == 0:
        raise ValueError("median of an empty array")
    lo, hi = (a.size - 1) // 2, a.size // 2
    part = np.partition(a, sorted({lo, hi}))
    return np.mean(part[lo:hi + 1])
