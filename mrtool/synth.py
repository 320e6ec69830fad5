"""Deterministic, tileable synthetic depth maps with exactly known depth.

Each kind is a continuous periodic function d(s, t) (period 1 in s and t, values in [0, 1]); a map is
that function sampled at texel centres (docs/conventions.md). :func:`depth_function` returns the
function itself, so tests can compare a resampled, tiled or combined map with the truth at any point.

Kinds and their parameters (sizes in texels of the sampled map, so features scale with ``size``):

``flat``
    d = 0 everywhere.
``sine``
    d = 0.5 + 0.5 sin(2 pi k s) sin(2 pi k t), ``periods`` = k (default 2).
``bricks``
    running-bond bricks, 4 rows x 2 bricks per tile, mortar lines of depth 1 and half-width
    ``mortar`` (tile units, default 0.02), bevels falling linearly from the brick top (d = 0) to the
    mortar over ``bevel`` (default 0.03).
``pits``
    one flat-bottomed round pit per tile, depth 1, vertical wall at rim radius ``radius`` texels
    (default size / 4), centred on the centre of texel (size // 2, size // 2).
``grooves``
    one flat-bottomed groove along t per tile, depth 1, half-width ``half_width`` texels at the top
    (default size / 8), centred on texel column size // 2: texels nearer than half_width to the centre
    column are at the bottom, so the bilinear surface reaches the top exactly half_width away.
``weave``
    a plain-weave fabric: ``threads`` (default 8) warp and weft threads per tile, each a rounded
    profile that goes over and under its crossing threads.
``noise``
    1/f ("pink") noise: a random sum of integer-frequency waves with amplitude 1/|k| up to
    ``max_frequency`` (default size / 4, at most 32), normalised to [0, 1] on the sampled grid.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .choices import SYNTH_KINDS
from .errors import MAX_IMAGE_SIDE, UsageError

#: The kinds ``synth`` makes (mrtool.choices, where the command line and recipes read them).
KINDS = SYNTH_KINDS

#: Largest map ``synth`` makes (keeps a typo from eating all memory).
MAX_SIZE = MAX_IMAGE_SIDE

DepthFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _frac(x):
    return x - np.floor(x)


def _wrapped_delta(x, centre):
    """Signed shortest distance from ``centre`` to ``x`` on the unit circle."""
    return _frac(x - centre + 0.5) - 0.5


def _check(kind: str, size: int) -> None:
    if kind not in KINDS:
        raise UsageError(f"synth kind {kind!r}: use one of {', '.join(KINDS)}")
    if not isinstance(size, (int, np.integer)) or size < 1 or size > MAX_SIZE:
        raise UsageError(f"--size {size}: use a whole number of texels from 1 to {MAX_SIZE}")


def depth_function(kind: str, size: int = 256, *, seed: int = 0, **params) -> DepthFunction:
    """The continuous depth d(s, t) of a synthetic kind (see the module docstring).

    ``size`` matters for the kinds whose features are given in texels (pits, grooves, noise).
    The returned function takes float arrays s, t (any shape, any real values: it is periodic) and
    returns float64 depth of the same shape.
    """
    _check(kind, size)
    if kind == "flat":
        return lambda s, t: np.zeros(np.broadcast(s, t).shape)
    if kind == "sine":
        k = float(params.pop("periods", 2))
        _no_more(kind, params)
        return lambda s, t: 0.5 + 0.5 * np.sin(2 * np.pi * k * s) * np.sin(2 * np.pi * k * t)
    if kind == "bricks":
        mortar = float(params.pop("mortar", 0.02))
        bevel = float(params.pop("bevel", 0.03))
        rows = int(params.pop("rows", 4))
        cols = int(params.pop("cols", 2))
        _no_more(kind, params)

        def bricks(s, t):
            s = np.asarray(s, dtype=np.float64)
            t = np.asarray(t, dtype=np.float64)
            row = np.floor(_frac(t) * rows)
            u = _frac((s + 0.5 * (row % 2) / cols) * cols)  # running bond: odd rows shifted half a brick
            v = _frac(t * rows)
            edge = np.minimum(np.minimum(u, 1 - u) / cols, np.minimum(v, 1 - v) / rows)
            return np.clip(1.0 - (edge - mortar) / bevel, 0.0, 1.0) if bevel > 0 else (edge < mortar) * 1.0

        return bricks
    if kind == "pits":
        radius = float(params.pop("radius", size / 4)) / size
        _no_more(kind, params)
        c = (size // 2 + 0.5) / size
        cs, ct = c, 1.0 - c

        def pits(s, t):
            ds = _wrapped_delta(np.asarray(s, dtype=np.float64), cs)
            dt = _wrapped_delta(np.asarray(t, dtype=np.float64), ct)
            return (ds * ds + dt * dt < radius * radius - 1e-12) * 1.0

        return pits
    if kind == "grooves":
        half = float(params.pop("half_width", size / 8)) / size
        _no_more(kind, params)
        c = (size // 2 + 0.5) / size

        def grooves(s, t):
            ds = np.abs(_wrapped_delta(np.asarray(s, dtype=np.float64), c))
            return np.broadcast_to((ds < half - 1e-12) * 1.0, np.broadcast(s, t).shape).copy()

        return grooves
    if kind == "weave":
        n = int(params.pop("threads", 8))
        _no_more(kind, params)

        def weave(s, t):
            s = np.asarray(s, dtype=np.float64)
            t = np.asarray(t, dtype=np.float64)
            # Warp threads run along t (one per 1/n in s), weft threads along s. Each thread's cross
            # section is a half-ellipse; along its length it rises over every other crossing.
            us, ut = _frac(s * n) - 0.5, _frac(t * n) - 0.5
            ws, wt = np.floor(_frac(s) * n), np.floor(_frac(t) * n)
            warp_cross = np.sqrt(np.clip(1 - (us / 0.45) ** 2, 0, 1))
            weft_cross = np.sqrt(np.clip(1 - (ut / 0.45) ** 2, 0, 1))
            # Crossing (i, j) is centred at s = (i + 0.5)/n, t = (j + 0.5)/n; the warp thread i is on top
            # there when i + j is even, the weft thread j when it is odd.
            warp = warp_cross * (0.65 + 0.35 * np.cos(np.pi * (n * t - 0.5) + np.pi * ws))
            weft = weft_cross * (0.65 - 0.35 * np.cos(np.pi * (n * s - 0.5) + np.pi * wt))
            return 1.0 - np.maximum(warp, weft)

        return weave
    # noise
    kx, ky, amp, phase = _noise_modes(size, seed, params)
    _no_more(kind, params)

    def raw(s, t):
        s = np.asarray(s, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros(np.broadcast(s, t).shape)
        for a, fx, fy, p in zip(amp, kx, ky, phase, strict=False):
            out += a * np.cos(2 * np.pi * (fx * s + fy * t) + p)
        return out

    lo, hi = _noise_range(size, kx, ky, amp, phase)
    scale = 1.0 / (hi - lo) if hi > lo else 0.0
    return lambda s, t: (raw(s, t) - lo) * scale


def _noise_modes(size: int, seed: int, params: dict):
    """Integer wave vectors (one of each +-k pair) with 1/|k|^beta random amplitudes and phases."""
    beta = float(params.pop("beta", 1.0))
    kmax = int(params.pop("max_frequency", max(1, min(32, size // 4))))
    if kmax < 1:
        raise UsageError(f"synth noise: max_frequency={kmax} must be >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UsageError(f"synth noise: seed {seed!r} must be a whole number >= 0")
    rng = np.random.default_rng(seed)
    kx, ky = np.meshgrid(np.arange(-kmax, kmax + 1), np.arange(0, kmax + 1))
    keep = ((ky > 0) | (kx > 0)) & (kx * kx + ky * ky <= kmax * kmax)
    kx, ky = kx[keep], ky[keep]
    amp = (kx.astype(np.float64) ** 2 + ky.astype(np.float64) ** 2) ** (-beta / 2)
    amp = amp * rng.standard_normal(amp.shape)
    phase = rng.uniform(0, 2 * np.pi, amp.shape)
    return kx, ky, amp, phase


def _noise_raw_grid(size, kx, ky, amp, phase) -> np.ndarray:
    """The un-normalised wave sum at texel centres, by one inverse FFT.

    At s_c = (c + 0.5)/N, t_r = 1 - (r + 0.5)/N the wave cos(2 pi (fx s + fy t) + p) equals
    Re(A exp(2 pi i (fx c - fy r) / N)) with A = exp(i (p + pi (fx - fy) / N)) (fy integer).
    """
    n = size
    spec = np.zeros((n, n), dtype=np.complex128)
    coef = amp * np.exp(1j * (phase + np.pi * (kx - ky) / n))
    np.add.at(spec, ((-ky) % n, kx % n), coef)
    return np.real(np.fft.ifft2(spec)) * (n * n)


def _noise_range(size, kx, ky, amp, phase) -> tuple[float, float]:
    grid = _noise_raw_grid(size, kx, ky, amp, phase)
    return float(grid.min()), float(grid.max())


def _no_more(kind: str, params: dict) -> None:
    if params:
        raise UsageError(f"synth {kind}: unknown parameter(s) {', '.join(sorted(params))}")


def _sample(fn: DepthFunction, height: int, width: int) -> np.ndarray:
    s = (np.arange(width) + 0.5) / width
    t = 1.0 - (np.arange(height) + 0.5) / height
    return fn(s[None, :], t[:, None])


def synth(kind: str, size: int = 256, *, seed: int = 0, **params) -> np.ndarray:
    """A (size, size) float32 depth map in [0, 1] of the given kind, sampled at texel centres."""
    if kind == "noise":  # the same band-limited wave sum as depth_function("noise"), by FFT
        _check(kind, size)
        kx, ky, amp, phase = _noise_modes(size, seed, params)
        _no_more(kind, params)
        grid = _noise_raw_grid(size, kx, ky, amp, phase)
        lo, hi = float(grid.min()), float(grid.max())
        scale = 1.0 / (hi - lo) if hi > lo else 0.0
        return np.clip((grid - lo) * scale, 0.0, 1.0).astype(np.float32)
    fn = depth_function(kind, size, seed=seed, **params)
    return np.clip(_sample(fn, size, size), 0.0, 1.0).astype(np.float32)
