"""Colour photo -> depth and normal maps; normal map <-> depth map agreement.

The photo's luminance (linear light, Rec. 709 weights) is split into four frequency bands of
detail sizes, as CrazyBump and Knald expose them, weighted per band and summed; dark means deep
(``invert`` flips it); the sum is normalised robustly to a depth map in [0, 1]; the normal map
follows from the depth at the chosen depth scale. Why this works at all: under sky light a
cavity is darker the deeper it is relative to its surroundings (ambient occlusion), so
luminance is roughly a high-passed height, and weighting the coarser bands up undoes the
high-pass. Albedo variation and key-light shading are what it gets wrong (docs/derive.md); a
key light whose direction is known is integrated back (``shading_signal``, ``--light``).

Bands (``BANDS``) are differences of Gaussians. Their sizes are fractions of the tile, not
texels, so the same photo at 512 or 2048 texels gives the same relief. Filters run in the
frequency domain: the DFT on the torus (the texture tiles), or the DCT-II with ``wrap=False``,
which is filtering with the photo mirrored at its borders (half-sample symmetric extension).
"""

from __future__ import annotations

import math

from mrtool.errors import UsageError


def _workers():
    """FFT threads: mrtool's thread rule (--threads, MRTOOL_THREADS, 1 under make -j, else all
    cores). pocketfft splits work over independent lines, so results do not depend on it."""
    from mrtool import threads

    return threads.current()


#: Band names, finest first.
BANDS = ("fine", "medium", "large", "huge")

#: Gaussian standard deviation (tile widths) at each band's coarse edge: band i holds the
#: detail between G(sigma[i-1]) and G(sigma[i]) (sigma[-1] = 0: the photo itself). At 512
#: texels these are 2, 8, 32 and 128 texels. Four bands a factor 4 apart cover everything from
#: the texel to a quarter tile; below the last one (about one cycle per tile) is illumination
#: fall-off, which is discarded. Chosen by measurement on the real sets (docs/derive.md).
BAND_SIGMA_TILE = (1.0 / 256.0, 1.0 / 64.0, 1.0 / 16.0, 1.0 / 4.0)

#: Band weights per preset. "default", "stone" and "bricks" were fitted by least squares
#: (non-negative, scaled so the largest is 1, rounded) to the artists' height maps of the real
#: sets in shared/data: default on all three, stone on the two stone sets (wickedstone5,
#: rock02b), bricks on the castle wall. fabric and metal were fitted the same way to synthetic
#: photographs (mrtool.bench.derive.synth_photo) of mrtool.synth's weave (fabric) and of its
#: pits + noise (metal, for dented and hammered sheet): no real fabric or metal set with a
#: height map was available, so those two are the least trustworthy. docs/derive.md has the
#: numbers; ``mrtool.bench.derive.fit_band_weights`` reproduces them.
PRESETS = {
    "default": {"fine": 0.01, "medium": 0.15, "large": 0.52, "huge": 1.0},
    "stone": {"fine": 0.01, "medium": 0.04, "large": 0.21, "huge": 1.0},
    "bricks": {"fine": 0.0, "medium": 0.41, "large": 1.0, "huge": 0.0},
    "fabric": {"fine": 0.02, "medium": 0.09, "large": 1.0, "huge": 0.0},
    "metal": {"fine": 0.0, "medium": 0.22, "large": 0.37, "huge": 1.0},
}

#: Robust normalisation: these percentiles of the weighted band sum map to depth 1 and 0, the
#: tails are clipped, so a few specks of black or a specular glint do not flatten the rest.
DEPTH_PERCENTILES = (0.5, 99.5)

#: Rec. 709 / sRGB luminance weights of linear R, G, B (ITU-R BT.709-6, item 3.3).
REC709_LUMA = (0.2126, 0.7152, 0.0722)

#: sRGB decoding (IEC 61966-2-1): linear segment below the threshold, power 2.4 above.
SRGB_THRESHOLD = 0.04045
SRGB_LINEAR_SLOPE = 12.92
SRGB_OFFSET = 0.055
SRGB_GAMMA = 2.4


# ----------------------------------------------------------------------------- colour

def srgb_to_linear(v):
    """sRGB-encoded values in [0, 1] -> linear light in [0, 1] (IEC 61966-2-1), float32."""
    import numpy as np

    v = np.clip(np.asarray(v, dtype=np.float32), 0.0, 1.0)
    lin = v / SRGB_LINEAR_SLOPE
    hi = ((v + SRGB_OFFSET) / (1.0 + SRGB_OFFSET)) ** SRGB_GAMMA
    return np.where(v <= SRGB_THRESHOLD, lin, hi).astype(np.float32)


def luminance(pixels, *, srgb=True, levels=None):
    """Linear-light luminance (H, W) float32 in [0, 1] of a photo.

    pixels: (H, W) or (H, W, C) values in [0, 1]; C = 1 or 2 (grey, grey + alpha) uses the grey
    channel, C >= 3 the first three as R, G, B (alpha ignored). srgb: the values are sRGB-encoded
    and are decoded first. levels: when the values are exactly k / levels (8-bit: 255, 16-bit:
    65535) the decoding goes through a table, which is exact and several times faster.
    """
    import numpy as np

    px = np.asarray(pixels, dtype=np.float32)
    if px.ndim == 2:
        px = px[..., None]
    if px.ndim != 3 or px.shape[2] < 1 or px.shape[0] < 1 or px.shape[1] < 1:
        raise UsageError(f"a photo must have shape (H, W) or (H, W, C), got {np.shape(pixels)}")
    rgb = px[..., :1] if px.shape[2] < 3 else px[..., :3]
    weights = (1.0,) if rgb.shape[2] == 1 else REC709_LUMA
    if srgb and levels:
        # One table per channel, weight folded in: three gathers and two adds per texel.
        table = srgb_to_linear(np.arange(levels + 1, dtype=np.float64) / levels)
        itype = np.uint8 if levels < 256 else (np.uint16 if levels < 65536 else np.uint32)
        out = np.zeros(rgb.shape[:2], dtype=np.float32)
        for c, wc in enumerate(weights):
            idx = np.clip(rgb[..., c], 0.0, 1.0)
            idx *= levels
            idx += 0.5
            out += (np.float32(wc) * table)[idx.astype(itype)]
        return out
    rgb = srgb_to_linear(rgb) if srgb else np.clip(rgb, 0.0, 1.0)
    if rgb.shape[2] == 1:
        return np.ascontiguousarray(rgb[..., 0], dtype=np.float32)
    r, g, b = REC709_LUMA
    return (r * rgb[..., 0] + g * rgb[..., 1] + b * rgb[..., 2]).astype(np.float32)


# ----------------------------------------------------------------------------- weights

def parse_detail(text):
    """``"fine=W,medium=W,large=W,huge=W"`` (any subset, any order) -> dict of floats.

    UsageError naming the bad item and what is accepted.
    """
    out = {}
    if text is None:
        return out
    for item in str(text).split(","):
        item = item.strip()
        if not item:
            continue
        name, sep, value = item.partition("=")
        name = name.strip().lower()
        if not sep or name not in BANDS:
            raise UsageError(
                f"--detail: bad item {item!r}; expected NAME=WEIGHT with NAME one of "
                f"{', '.join(BANDS)}, e.g. --detail fine=0.2,large=1"
            )
        try:
            w = float(value)
        except ValueError:
            w = math.nan
        if not math.isfinite(w):
            raise UsageError(f"--detail: weight of {name!r} must be a finite number, got {value.strip()!r}")
        if name in out:
            raise UsageError(f"--detail: band {name!r} given twice")
        out[name] = w
    return out


def band_weights(detail=None, preset=None):
    """The four band weights: the preset's (``"default"`` when None), then ``detail``'s.

    detail: dict {band: weight} (or the ``--detail`` string). Weights are any finite numbers (a
    negative weight turns that band's relief over); not all may be zero. Returns a dict in
    ``BANDS`` order.
    """
    name = "default" if preset is None else str(preset).strip().lower()
    if name not in PRESETS:
        raise UsageError(f"--preset: unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    weights = dict(PRESETS[name])
    if isinstance(detail, str):
        detail = parse_detail(detail)
    for key, value in (detail or {}).items():
        if key not in BANDS:
            raise UsageError(f"--detail: unknown band {key!r}; bands are {', '.join(BANDS)}")
        value = float(value)
        if not math.isfinite(value):
            raise UsageError(f"--detail: weight of {key!r} must be a finite number, got {value}")
        weights[key] = value
    if all(weights[b] == 0.0 for b in BANDS):
        raise UsageError("--detail: all band weights are zero; at least one must be non-zero")
    return {b: weights[b] for b in BANDS}


# ----------------------------------------------------------------------------- bands

def _gaussians(shape, wrap):
    """Transfer functions of the band-edge Gaussians on the grid of the transform used.

    Frequencies are in cycles per tile (texture space is one unit per tile along s and t, so a
    non-square texture gets a Gaussian that is round in texture space). The DFT (wrap) has
    integer frequencies k; the DCT-II (mirror) has k / 2.
    """
    import numpy as np

    h, w = shape
    if wrap:
        fy = np.fft.fftfreq(h, 1.0 / h)[:, None]
        fx = np.fft.rfftfreq(w, 1.0 / w)[None, :]
    else:
        fy = (np.arange(h) / 2.0)[:, None]
        fx = (np.arange(w) / 2.0)[None, :]
    f2 = (fx * fx + fy * fy).astype(np.float32)  # float32 is plenty for a transfer function
    return [np.exp(np.float32(-2.0 * np.pi**2 * s * s) * f2) for s in BAND_SIGMA_TILE]


def _forward(x, wrap):
    import scipy.fft as sfft

    if wrap:
        return sfft.rfft2(x, workers=_workers())
    return sfft.dctn(x, type=2, norm="ortho", workers=_workers())


def _inverse(f, shape, wrap):
    import scipy.fft as sfft

    if wrap:
        return sfft.irfft2(f, s=shape, workers=_workers())
    return sfft.idctn(f, type=2, norm="ortho", workers=_workers())


def decompose(lum, *, wrap=True):
    """The four detail bands of an (H, W) image: (H, W, 4) float32, ``BANDS`` order.

    Band i = G(sigma[i-1]) * lum - G(sigma[i]) * lum (G(0) * lum = lum). Their sum is lum minus
    its coarsest blur (the discarded illumination fall-off, mean included).
    """
    import numpy as np

    lum = np.asarray(lum, dtype=np.float32)
    spec = _forward(lum, wrap)
    prev = 1.0
    out = []
    for g in _gaussians(lum.shape, wrap):
        out.append(_inverse(spec * (prev - g), lum.shape, wrap))
        prev = g
    return np.stack(out, axis=-1).astype(np.float32)


def relief_signal(lum, weights, *, wrap=True):
    """Sum over bands of weight * band (H, W) float32: high means high (bright is high).

    One forward and one inverse transform whatever the weights: the weighted sum of the bands'
    transfer functions is applied at once (the bands are linear).
    """
    import numpy as np

    lum = np.asarray(lum, dtype=np.float32)
    gs = _gaussians(lum.shape, wrap)
    transfer = np.zeros_like(gs[0])
    prev = 1.0
    for name, g in zip(BANDS, gs, strict=True):
        transfer += weights[name] * (prev - g)
        prev = g
    return _inverse(_forward(lum, wrap) * transfer.astype(np.float32), lum.shape, wrap).astype(np.float32)


#: Tikhonov term of the key-light integration, relative to |k|: detail running across the light
#: (k perpendicular to it) shows no shading and would otherwise divide by ~0. Measured on the
#: synthetic photographs of the benchmark (0.02 to 0.2 all work; 0.2 was best).
LIGHT_REGULARISATION = 0.2


def shading_signal(lum, azimuth_deg, *, wrap=True):
    """Height (H, W) float32, zero mean, whose slope away from a key light is the photo's shading.

    Under a directional light, a wall facing the light is bright: luminance ~ -dh/dl (l the
    light's direction in the texture plane). This inverts that in the frequency domain,
    H = i (k.l) L / ((k.l)^2 + (eps |k|)^2) (a regularised linear shape-from-shading, Pentland
    1990, "Linear shape from shading", IJCV 4), band-limited to the four bands' range.
    azimuth_deg: where the light comes from, counter-clockwise from +s: 0 = from the right,
    90 = from the top (+t), 135 = upper left. wrap=False mirrors the photo (2x2 symmetric
    extension) first; the mirrored copies are lit from the mirrored side, which disturbs a
    border strip, so prefer tiling photos for this.
    """
    import numpy as np
    import scipy.fft as sfft

    lum = np.asarray(lum, dtype=np.float32)
    h, w = lum.shape
    x = lum if wrap else np.block([[lum, lum[:, ::-1]], [lum[::-1, :], lum[::-1, ::-1]]])
    hh, ww = x.shape
    # Frequencies in cycles per tile (the tile is the original h x w, even when mirrored).
    ky = np.fft.fftfreq(hh, 1.0 / hh)[:, None] * (h / hh)
    kx = np.fft.rfftfreq(ww, 1.0 / ww)[None, :] * (w / ww)
    a = math.radians(float(azimuth_deg))
    # t grows towards row 0, so the t-frequency of a row frequency ky is -ky.
    kl = 2.0 * np.pi * (kx * math.cos(a) - ky * math.sin(a))
    f2 = kx * kx + ky * ky
    k2 = (2.0 * np.pi) ** 2 * f2
    band = np.exp(-2.0 * np.pi**2 * BAND_SIGMA_TILE[0] ** 2 * f2) * (
        1.0 - np.exp(-2.0 * np.pi**2 * BAND_SIGMA_TILE[-1] ** 2 * f2))
    den = kl * kl + LIGHT_REGULARISATION**2 * k2
    g = np.where(den > 0, 1j * kl * band / np.where(den > 0, den, 1.0), 0.0)
    out = sfft.irfft2(sfft.rfft2(x, workers=_workers()) * g.astype(np.complex64), s=x.shape, workers=_workers())
    return np.ascontiguousarray(out[:h, :w], dtype=np.float32)


def normalize_depth(signal, *, invert=False, percentiles=DEPTH_PERCENTILES):
    """Height-like signal -> depth (H, W) float32 in [0, 1]: the high percentile maps to 0 (top),
    the low one to 1 (deepest), the tails are clipped; ``invert`` swaps them.

    When the percentiles coincide (a constant image with a few odd texels) the extremes are used
    instead; a constant signal gives depth 0 everywhere (a flat map).
    """
    import numpy as np

    x = np.asarray(signal, dtype=np.float32)
    lo, hi = (float(v) for v in np.percentile(x, percentiles))
    scale = max(abs(lo), abs(hi), 1e-30)
    if not hi - lo > 1e-6 * scale:
        lo, hi = float(x.min()), float(x.max())
        if not hi - lo > 1e-6 * scale:
            return np.zeros(x.shape, dtype=np.float32)
    if invert:
        d = (x - lo) / (hi - lo)
    else:
        d = (hi - x) / (hi - lo)
    return np.clip(d, 0.0, 1.0).astype(np.float32)


def check_light(light, light_weight):
    """(azimuth degrees or None, weight): UsageError unless finite (weight >= 0)."""
    if light is not None:
        try:
            light = float(light)
        except (TypeError, ValueError):
            light = math.nan
        if not math.isfinite(light):
            raise UsageError(f"--light must be an azimuth in degrees (0 = from the right, 90 = from the top), got {light!r}")
    try:
        lw = float(light_weight)
    except (TypeError, ValueError):
        lw = math.nan
    if not (math.isfinite(lw) and lw >= 0):
        raise UsageError(f"--light-weight must be a finite number >= 0, got {light_weight!r}")
    return light, lw


def derive_depth(lum, *, weights=None, invert=False, wrap=True, light=None, light_weight=1.0):
    """Depth map (H, W) float32 in [0, 1] from a linear luminance image (H, W) in [0, 1].

    weights: dict of the four band weights (``band_weights``); None is the default preset.
    Dark is deep unless ``invert``. wrap: filters wrap around (a tiling photo); False mirrors at
    the borders. light: azimuth (degrees) of the photo's key light, if known: its shading is
    integrated (``shading_signal``) and added, at ``light_weight`` times the band relief's
    spread (both are scaled to unit standard deviation first).
    """
    import numpy as np

    if weights is None:
        weights = band_weights()
    light, light_weight = check_light(light, light_weight)
    signal = relief_signal(lum, weights, wrap=wrap)
    if light is not None and light_weight > 0:
        shade = shading_signal(lum, light, wrap=wrap)
        s0, s1 = float(signal.std()), float(shade.std())
        if s1 > 0:
            signal = (signal / s0 if s0 > 0 else signal) + np.float32(light_weight / s1) * shade
    return normalize_depth(signal, invert=invert)


# ----------------------------------------------------------------------------- normals

def minimise_1d(err, lo: float, hi: float, *, grid_points: int, iterations: int) -> float:
    """Minimiser of a one-dimensional error on [lo, hi]: a coarse grid picks the bracket around
    the best grid point (the error can have several dips), then golden-section search narrows it.
    Returns the bracket's midpoint. Used to fit depth scales on a log axis."""
    import numpy as np

    grid = np.linspace(lo, hi, grid_points)
    vals = [err(g) for g in grid]
    i = int(np.argmin(vals))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    invphi = (math.sqrt(5.0) - 1.0) / 2.0
    c, e = b - invphi * (b - a), a + invphi * (b - a)
    fc, fe = err(c), err(e)
    for _ in range(iterations):
        if fc < fe:
            b, e, fe = e, c, fc
            c = b - invphi * (b - a)
            fc = err(c)
        else:
            a, c, fc = c, e, fe
            e = a + invphi * (b - a)
            fe = err(e)
    return (a + b) / 2.0


def normals(depth, depth_scale, *, wrap=True):
    """Unit OpenGL normals (H, W, 3) float32 of a depth map (H, W) in [0, 1] at ``depth_scale``.

    The one depth -> normals of ``mrtool.maps`` (``normals_from_depth``, which checks the depth
    scale): wrap=True is the derivative ``integrate`` inverts; wrap=False differs only in the
    border texels (one-sided differences instead of wrapping).
    """
    from mrtool.maps import normals_from_depth

    return normals_from_depth(depth, depth_scale, wrap=wrap)


def derive(pixels, *, srgb=True, levels=None, depth_scale=0.05, detail=None, preset=None,
           invert=False, wrap=True, light=None, light_weight=1.0):
    """Photo -> (depth (H, W) float32 in [0, 1], normals (H, W, 3) float32 unit OpenGL).

    pixels: (H, W) or (H, W, C) in [0, 1] (see ``luminance`` for srgb and levels). depth_scale:
    physical depth of d = 1 in tile widths, > 0. detail / preset: see ``band_weights``.
    light, light_weight: see ``derive_depth``.
    """
    from mrtool.maps import check_depth_scale

    depth_scale = check_depth_scale(depth_scale)
    weights = band_weights(detail, preset)
    check_light(light, light_weight)
    lum = luminance(pixels, srgb=srgb, levels=levels)
    depth = derive_depth(lum, weights=weights, invert=invert, wrap=wrap, light=light, light_weight=light_weight)
    return depth, normals(depth, depth_scale, wrap=wrap)


# ----------------------------------------------------------------------------- agreement

#: Below this |Pearson correlation| of slopes a normal map and a depth map are called unrelated
#: and no green convention is claimed.
MIN_SLOPE_CORRELATION = 0.1


def _pearson(a, b):
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(float((a * a).sum()) * float((b * b).sum()))
    return float((a * b).sum()) / den if den > 0 else 0.0


def _angles_deg(a, b):
    import numpy as np

    cos = np.clip((a.astype(np.float64) * b).sum(axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def compare_normal_depth(normal, depth):
    """How well a normal map agrees with a depth map, and which green convention it uses.

    normal: (H, W, 3) unit normals as stored in the file (green convention unknown).
    depth: (H, W) depth in [0, 1] (0 = top), same shape.
    The slopes of the normal map (read as Y+) are correlated with central-difference slopes of
    the depth: x tells whether the depth is the right way up (a negative correlation means the
    "depth" map is a height map, white = high), y relative to x tells Y+ (OpenGL) from Y-
    (DirectX). Then the depth scale that best reproduces the normals is fitted (mean angular
    error, golden-section search on log scale) and the agreement at that scale reported.

    Returns a dict: green ("opengl" | "directx" | "unknown"), x_correlation, y_correlation
    (Pearson, slopes, with the detected convention and orientation applied: both near 1 for
    maps that agree), depth_inverted (bool), depth_scale (best fit, tile widths),
    mean_angle_deg, median_angle_deg, within_5deg and within_10deg (fractions of texels), and
    flat_mean_angle_deg (the error of a flat map, for scale).
    """
    import numpy as np

    from mrtool.maps import depth_slopes, normals_from_slopes, slopes_from_normals

    n = np.asarray(normal, dtype=np.float32)
    d = np.asarray(depth, dtype=np.float32)
    if n.ndim != 3 or n.shape[2] != 3 or d.shape != n.shape[:2]:
        raise UsageError(f"normal map {n.shape[:2]} and depth map {d.shape} must have the same size")
    pn, qn = slopes_from_normals(n)
    pd, qd = depth_slopes(d, 1.0)
    cx = _pearson(pn, pd)
    cy = _pearson(qn, qd)
    inverted = cx < 0
    inv_flip = -1.0 if inverted else 1.0
    if abs(cy) < MIN_SLOPE_CORRELATION:
        green = "unknown"
    else:
        # With the depth the right way up, Y+ normals give a positive y correlation.
        green = "opengl" if cy * inv_flip > 0 else "directx"
    green_flip = -1.0 if green == "directx" else 1.0
    # Reference normals in OpenGL, as a depth map of the right orientation would give them.
    ref = n.copy()
    if green == "directx":
        ref[..., 1] = -ref[..., 1]
    dd = 1.0 - d if inverted else d

    # Fit the depth scale on at most ~65k texels (strided), then measure on all of them.
    step = max(1, int(math.ceil(math.sqrt(d.size / 65536.0))))
    pd1, qd1 = depth_slopes(dd, 1.0)
    sub = (slice(None, None, step), slice(None, None, step))

    def err(log_s):
        s = math.exp(log_s)
        return float(_angles_deg(normals_from_slopes(pd1[sub] * s, qd1[sub] * s), ref[sub]).mean())

    best = math.exp(minimise_1d(err, math.log(1e-4), math.log(1e2), grid_points=19, iterations=24))
    ang = _angles_deg(normals_from_slopes(pd1 * best, qd1 * best), ref)
    flat = _angles_deg(np.broadcast_to(np.array([0.0, 0.0, 1.0], np.float32), ref.shape), ref)
    return {
        "green": green,
        "x_correlation": abs(cx),
        "y_correlation": cy * inv_flip * green_flip,
        "depth_inverted": bool(inverted),
        "depth_scale": best,
        "mean_angle_deg": float(ang.mean()),
        "median_angle_deg": float(np.median(ang)),
        "within_5deg": float((ang <= 5.0).mean()),
        "within_10deg": float((ang <= 10.0).mean()),
        "flat_mean_angle_deg": float(flat.mean()),
    }
