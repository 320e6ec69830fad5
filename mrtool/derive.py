"""Colour photo -> depth and normal maps; normal map <-> depth map agreement.

The height estimate: image channels of the photo (``colour_channels``; the shipped presets use
the log of linear luminance) are split into eight frequency bands (differences of Gaussians a
factor 2 apart, ``HEIGHT_SIGMA_TILE``), weighted per band with weights fitted on about 1000 game
materials' height maps (``PRESETS``; tools/fit_derive.py on the corpus of tools/corpus.py) and
summed; a guided filter of the sum by itself turns speckle into plateaus (``plateaus``,
``--no-plateaus`` leaves it out); dark means deep (``invert`` flips it); the result is
normalised robustly to a depth map in [0, 1]; the normal map follows from the depth at the
chosen depth scale. Why this works at all: under sky light a cavity is darker the deeper it is
relative to its surroundings (ambient occlusion), so luminance is roughly a high-passed height,
and weighting the coarser bands up undoes the high-pass. Albedo variation and key-light shading
are what it gets wrong (docs/derive.md); a key light whose direction is known is integrated back
(``shading_signal``, ``--light``).

Band sizes are fractions of the tile, not texels, so the same photo at 512 or 2048 texels gives
the same relief; the tile is the photo's fundamental period (``fundamental_period``: the whole
photo, unless it repeats exactly), so a photo tiled 2 x 2 gives exactly the relief of one tile,
tiled 2 x 2. Filters run in the frequency domain: the DFT on the torus (the texture tiles),
or the DCT-II with ``wrap=False``, which is filtering with the photo mirrored at its borders
(half-sample symmetric extension). The four ``BANDS`` (``decompose``, ``--detail``) are pairs of
the eight.
"""

from __future__ import annotations

import math

from mrtool.errors import DEFAULT_DEPTH_SCALE, UsageError, check_number

#: Band names, finest first.
BANDS = ("fine", "medium", "large", "huge")

#: Gaussian standard deviation (tile widths) at each band's coarse edge: band i holds the
#: detail between G(sigma[i-1]) and G(sigma[i]) (sigma[-1] = 0: the photo itself). At 512
#: texels these are 2, 8, 32 and 128 texels. Four bands a factor 4 apart cover everything from
#: the texel to a quarter tile; below the last one (about one cycle per tile) is illumination
#: fall-off, which is discarded. Chosen by measurement on the real sets (docs/derive.md).
BAND_SIGMA_TILE = (1.0 / 256.0, 1.0 / 64.0, 1.0 / 16.0, 1.0 / 4.0)

#: The four ``--detail`` ranges as pairs of the eight height bands (``HEIGHT_SIGMA_TILE``): fine =
#: bands 0-1 (up to sigma 1/256 tile), medium = 2-3 (to 1/64), large = 4-5 (to 1/16), huge = 6-7
#: (to 1/4): the same edges as ``BAND_SIGMA_TILE``. ``--detail`` multiplies a range's fitted weights.
DETAIL_BANDS = {"fine": (0, 1), "medium": (2, 3), "large": (4, 5), "huge": (6, 7)}

#: Image channels whose bands the height estimate weights (``colour_channels``): grey = the sRGB
#: grey value (Rec. 709 weights on the encoded values, what an image editor's greyscale gives),
#: log = log of linear luminance, lum = linear luminance (``luminance``), sat = max - min of the
#: encoded R, G, B, rg = R - G, yb = (R + G) / 2 - B (encoded; opponent colour axes).
HEIGHT_CHANNELS = ("grey", "log", "lum", "sat", "rg", "yb")

#: The fitted rows of log luminance (finest band first). Every other channel weighs 0 in every
#: preset: the colour channels fitted train better and validation worse (docs/derive.md).
FITTED_LOG_WEIGHTS = {
    "default": (-0.02, 0.403, 0.326, 0.653, 0.565, 0.795, 0.539, 1),  # all train sets
    "metal": (-0.064, 0.424, 0.373, 0.641, 0.512, 0.693, 0.484, 1),  # metal train sets
    "wood": (-0.116, 0.288, 0.269, 0.665, 0.704, 1, 0.246, 0.239),  # wood train sets
    "ground": (-0.02, 0.43, 0.392, 0.709, 0.589, 0.694, 0.423, 1),  # ground train sets
}

#: Older preset names whose groups have too few train sets to fit (under 20): the default's row.
DEFAULT_ALIASES = ("stone", "bricks", "fabric")


def _log_only(row):
    """A preset's (len(HEIGHT_CHANNELS), 8) weights: ``row`` for log luminance, 0 elsewhere."""
    return {"weights": tuple(tuple(row) if ch == "log" else (0,) * len(row) for ch in HEIGHT_CHANNELS)}


#: Presets: weights of the height estimate, one row of 8 band weights (finest first) per
#: ``HEIGHT_CHANNELS`` entry (grey, log, lum, sat, rg, yb). Fitted by tools/fit_derive.py on the
#: train split of the corpus (tools/corpus.py; nexuiz + ufoai), maximising the mean Pearson r with
#: the artists' heights: "default" on all train sets, each material preset on the train sets of
#: its group (from the set names), pulled towards the default; groups with too few sets keep the
#: default's weights. The channels and the edge-preserving step were chosen on the validation
#: split (redeclipse); the test split (cube2) is only reported (docs/derive.md).
PRESETS = {
    "default": _log_only(FITTED_LOG_WEIGHTS["default"]),
    **{name: _log_only(FITTED_LOG_WEIGHTS["default"]) for name in DEFAULT_ALIASES},
    **{name: _log_only(row) for name, row in FITTED_LOG_WEIGHTS.items() if name != "default"},
}


def preset_name(preset) -> str:
    """The preset's key in ``PRESETS`` ("default" for None); an unknown name is a UsageError."""
    name = "default" if preset is None else str(preset).strip().lower()
    if name not in PRESETS:
        raise UsageError(f"--preset: unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    return name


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


def _photo_rgb(pixels):
    """A photo's grey channel (H, W, 1) or its R, G, B (H, W, 3) as float32: (H, W) or (H, W, C)
    values, C = 1 or 2 uses the grey channel, C >= 3 the first three (alpha ignored); any other
    shape is a UsageError."""
    import numpy as np

    px = np.asarray(pixels, dtype=np.float32)
    if px.ndim == 2:
        px = px[..., None]
    if px.ndim != 3 or px.shape[2] < 1 or px.shape[0] < 1 or px.shape[1] < 1:
        raise UsageError(f"a photo must have shape (H, W) or (H, W, C), got {np.shape(pixels)}")
    return px[..., :1] if px.shape[2] < 3 else px[..., :3]

def luminance(pixels, *, srgb=True, levels=None):
    """Linear-light luminance (H, W) float32 in [0, 1] of a photo.

    pixels: (H, W) or (H, W, C) values in [0, 1]; C = 1 or 2 (grey, grey + alpha) uses the grey
    channel, C >= 3 the first three as R, G, B (alpha ignored). srgb: the values are sRGB-encoded
    and are decoded first. levels: when the values are exactly k / levels (8-bit: 255, 16-bit:
    65535) the decoding goes through a table, which is exact and several times faster.
    """
    import numpy as np

    rgb = _photo_rgb(pixels)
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
    """The four band gains (``DETAIL_BANDS``): 1 each, then ``detail``'s; the preset is checked.

    detail: dict {band: gain} (or the ``--detail`` string). Gains are any finite numbers (a
    negative gain turns that range's relief over); not all may be zero. Returns a dict in
    ``BANDS`` order.
    """
    preset_name(preset)  # checks the name
    weights = dict.fromkeys(BANDS, 1.0)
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

#: Two texels count as equal in ``fundamental_period`` when they differ by at most this (values
#: in [0, 1]): decoded 8- or 16-bit copies are exactly equal, float rounding is far below it, and
#: a repeat that was re-encoded lossily (JPEG) is not a repeat.
PERIOD_TOLERANCE = 1e-6


def _prime_factors(n):
    out, q = [], 2
    while q * q <= n:
        while n % q == 0:
            out.append(q)
            n //= q
        q += 1
    return out + ([n] if n > 1 else [])


def fundamental_period(x, *, tolerance=PERIOD_TOLERANCE):
    """(py, px): the smallest periods, in texels, with which the (H, W[, C]) image x repeats
    exactly on the torus; (H, W) for an image that does not repeat (every photo that is not a
    tiling of a smaller one).

    This is derive's *tile*: every size in tile widths (bands, plateau radius) is a fraction of the
    fundamental period and the depth is normalised over one period, so a photo tiled n x m
    gives exactly the relief of one tile, tiled n x m, while the same photo at another resolution
    still gives the same relief (both tested). The periods of x that divide H form the multiples
    of the fundamental one, so dividing H by each prime factor while x still repeats finds it.
    """
    import numpy as np

    x = np.asarray(x, dtype=np.float32)
    out = []
    for axis in (0, 1):
        n = x.shape[axis]
        p = n
        for q in dict.fromkeys(_prime_factors(n)):
            while p % q == 0:
                c = p // q
                a = np.moveaxis(x, axis, 0)
                # cheap rejection on a few lines first, then every texel
                if (np.abs(a[c:c + 1] - a[:1]).max() > tolerance
                        or np.abs(a[c:] - a[:n - c]).max() > tolerance):
                    break
                p = c
        out.append(p)
    return tuple(out)


def _frequency_sq(shape, wrap, period=None):
    """Squared frequency (cycles per tile) on the transform's grid, float32 (plenty for a transfer
    function): the rfft grid of the torus with ``wrap``, else the DCT-II's (k / 2). period: the
    tile in texels, (py, px) (``fundamental_period``; None: the whole image)."""
    import numpy as np

    h, w = shape
    if wrap:
        py, px = (h, w) if period is None else period
        fy = np.fft.fftfreq(h)[:, None] * py
        fx = np.fft.rfftfreq(w)[None, :] * px
    else:
        fy = (np.arange(h) / 2.0)[:, None]
        fx = (np.arange(w) / 2.0)[None, :]
    return (fx * fx + fy * fy).astype(np.float32)


def _gaussians(shape, wrap):
    """Transfer functions of the band-edge Gaussians on the grid of the transform used.

    Frequencies are in cycles per tile (texture space is one unit per tile along s and t, so a
    non-square texture gets a Gaussian that is round in texture space). The DFT (wrap) has
    integer frequencies k; the DCT-II (mirror) has k / 2.
    """
    import numpy as np

    f2 = _frequency_sq(shape, wrap)
    return [np.exp(np.float32(-2.0 * np.pi**2 * s * s) * f2) for s in BAND_SIGMA_TILE]


def _forward(x, wrap):
    from mrtool import numeric  # numpy's FFT: scipy.fft's import cost more than a 512x512 derive

    if wrap:
        return numeric.rfft2(x)
    return numeric.dctn(x)


def _inverse(f, shape, wrap):
    from mrtool import numeric

    if wrap:
        return numeric.irfft2(f, shape)
    return numeric.idctn(f)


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


# ----------------------------------------------------------------------------- height estimate

#: Bands of the height estimate (``height_bands``): eight differences of Gaussians a factor 2
#: apart, band i between G(sigma[i-1]) and G(sigma[i]) (sigma[-1] = 0: the image itself), sigma
#: in tile widths: 1/512 to 1/4 tile, 0.5 to 64 texels at 256, 1 to 128 at 512. What is coarser
#: than the last one (about one cycle per tile) is illumination fall-off and is dropped. Sizes
#: follow the tile (``fundamental_period``), not the texel, so the same photo at 512 or 2048
#: texels gives the same relief, and a photo tiled 2 x 2 the tiled relief.
#: (Sizes that follow the photo's own feature scale instead -- 1 / the median frequency of its
#: power spectrum -- were measured too: 0.463 against 0.471 mean r on validation; docs/derive.md.)
HEIGHT_SIGMA_TILE = tuple(2.0**k / 512.0 for k in range(8))


#: Offset inside the log of ``colour_channels``' log channel (linear luminance units): keeps
#: black finite and the noise of near-black texels from dominating (about 8-bit sRGB value 13).
LOG_EPSILON = 1.0 / 256.0


def srgb_encode(v):
    """Linear light in [0, 1] -> sRGB-encoded values in [0, 1] (IEC 61966-2-1), float32."""
    import numpy as np

    v = np.clip(np.asarray(v, dtype=np.float32), 0.0, 1.0)
    lo = v * SRGB_LINEAR_SLOPE
    hi = (1.0 + SRGB_OFFSET) * v ** (1.0 / SRGB_GAMMA) - SRGB_OFFSET
    return np.where(v <= SRGB_THRESHOLD / SRGB_LINEAR_SLOPE, lo, hi).astype(np.float32)


def colour_channels(pixels, *, srgb=True, levels=None, channels=HEIGHT_CHANNELS):
    """The photo's ``HEIGHT_CHANNELS`` (H, W, len(channels)) float32.

    pixels as ``luminance``; srgb=False (linear values) encodes them to sRGB first, so the grey
    value and the colour axes mean the same for any input. Grey photos have zero colour channels.
    """
    import numpy as np

    rgb = _photo_rgb(pixels)
    rgb = np.clip(rgb, 0.0, 1.0) if srgb else srgb_encode(rgb)
    if rgb.shape[2] == 1:
        rgb = np.repeat(rgb, 3, axis=2)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    out = []
    for name in channels:
        if name == "grey":
            w0, w1, w2 = REC709_LUMA
            out.append(w0 * r + w1 * g + w2 * b)
        elif name in ("log", "lum"):
            lin = luminance(rgb, srgb=True, levels=levels if srgb else None)
            out.append(np.log(lin + np.float32(LOG_EPSILON)) if name == "log" else lin)
        elif name == "sat":
            out.append(rgb.max(axis=2) - rgb.min(axis=2))
        elif name == "rg":
            out.append(r - g)
        elif name == "yb":
            out.append(0.5 * (r + g) - b)
        else:
            raise UsageError(f"unknown height channel {name!r}; known: {', '.join(HEIGHT_CHANNELS)}")
    return np.stack(out, axis=-1).astype(np.float32)


def _height_transfers(shape, wrap, period=None):
    """Transfer functions of the ``HEIGHT_SIGMA_TILE`` bands on the transform's grid (frequencies
    in cycles per tile, as ``_gaussians``; period as ``_frequency_sq``): list of 8 arrays, finest
    first."""
    import numpy as np

    f2 = _frequency_sq(shape, wrap, period)
    prev = np.float32(1.0)
    out = []
    for s in HEIGHT_SIGMA_TILE:
        g = np.exp(np.float32(-2.0 * np.pi**2 * s * s) * f2)
        out.append(prev - g)
        prev = g
    return out


def height_bands(chans, *, wrap=True, period=None):
    """The eight bands of each channel: (H, W, C * 8) float32, channel-major (channel c's band b
    at c * 8 + b). chans: (H, W, C) from ``colour_channels``; period: the tile in texels
    (``fundamental_period``; None: the whole image)."""
    import numpy as np

    chans = np.asarray(chans, dtype=np.float32)
    shape = chans.shape[:2]
    ts = _height_transfers(shape, wrap, period if wrap else None)
    out = []
    for c in range(chans.shape[2]):
        spec = _forward(chans[..., c], wrap)
        out += [_inverse(spec * t, shape, wrap) for t in ts]
    return np.stack(out, axis=-1).astype(np.float32)


#: Largest |weight| of the height estimate that is used as given; outside it (a ``--detail`` gain
#: of 1e20 or 1e-300) the weights are scaled to a largest |weight| of 1 first, so that the float32
#: filters neither overflow nor vanish. The depth is normalised, so the scale changes nothing else;
#: inside the range the weights are used as they are (the same bytes as ever).
WEIGHT_SCALE_SAFE = (1e-3, 1e3)


def height_signal(chans, weights, *, wrap=True, period=None):
    """The linear height estimate (H, W) float32, high = high: the sum over channels c and bands b
    of weights[c, b] * band_cb (``height_bands``), i.e. one linear filter per channel.

    chans: (H, W, C) (``colour_channels``); weights: (C, 8) array-like. One forward transform per
    channel with a non-zero weight and one inverse: the bands are linear, so their weighted
    transfer functions are summed first. period: the tile in texels (``fundamental_period``; None:
    the whole image; only with ``wrap``).
    """
    import numpy as np

    chans = np.asarray(chans, dtype=np.float32)
    wts = np.asarray(weights, dtype=np.float64)
    shape = chans.shape[:2]
    if wts.shape != (chans.shape[2], len(HEIGHT_SIGMA_TILE)):
        raise UsageError(f"height weights must be ({chans.shape[2]}, {len(HEIGHT_SIGMA_TILE)}), got {wts.shape}")
    top = float(np.abs(wts).max()) if wts.size else 0.0
    if top > 0.0 and not WEIGHT_SCALE_SAFE[0] <= top <= WEIGHT_SCALE_SAFE[1]:
        wts = wts / top   # a common factor only scales the estimate; in float32 1e20 would overflow
    ts = _height_transfers(shape, wrap, period if wrap else None)
    total = None
    for c in range(chans.shape[2]):
        if not np.any(wts[c]):
            continue
        transfer = np.zeros(ts[0].shape, np.float32)
        for b, t in enumerate(ts):
            if wts[c, b] != 0.0:
                transfer += np.float32(wts[c, b]) * t
        term = _forward(chans[..., c], wrap) * transfer
        total = term if total is None else total + term
    if total is None:
        return np.zeros(shape, np.float32)
    return np.asarray(_inverse(total, shape, wrap), dtype=np.float32)


#: Tikhonov term of the key-light integration, relative to |k|: detail running across the light
#: (k perpendicular to it) shows no shading and would otherwise divide by ~0. Measured on the
#: synthetic photographs of the benchmark (0.02 to 0.2 all work; 0.2 was best).
LIGHT_REGULARISATION = 0.2


def shading_signal(lum, azimuth_deg, *, wrap=True, period=None):
    """Height (H, W) float32, zero mean, whose slope away from a key light is the photo's shading.

    Under a directional light, a wall facing the light is bright: luminance ~ -dh/dl (l the
    light's direction in the texture plane). This inverts that in the frequency domain,
    H = i (k.l) L / ((k.l)^2 + (eps |k|)^2) (a regularised linear shape-from-shading, Pentland
    1990, "Linear shape from shading", IJCV 4), band-limited to the four bands' range.
    azimuth_deg: where the light comes from, counter-clockwise from +s: 0 = from the right,
    90 = from the top (+t), 135 = upper left. wrap=False mirrors the photo (2x2 symmetric
    extension) first; the mirrored copies are lit from the mirrored side, which disturbs a
    border strip, so prefer tiling photos for this. period: the tile in texels
    (``fundamental_period``; None: the whole image; only with ``wrap``).
    """
    import numpy as np

    from mrtool import numeric

    lum = np.asarray(lum, dtype=np.float32)
    h, w = lum.shape
    x = lum if wrap else np.block([[lum, lum[:, ::-1]], [lum[::-1, :], lum[::-1, ::-1]]])
    hh, ww = x.shape
    # Frequencies in cycles per tile (the tile is the original h x w, even when mirrored).
    py, px = (h, w) if period is None or not wrap else period
    ky = np.fft.fftfreq(hh)[:, None] * py
    kx = np.fft.rfftfreq(ww)[None, :] * px
    a = math.radians(float(azimuth_deg))
    # t grows towards row 0, so the t-frequency of a row frequency ky is -ky.
    kl = 2.0 * np.pi * (kx * math.cos(a) - ky * math.sin(a))
    f2 = kx * kx + ky * ky
    k2 = (2.0 * np.pi) ** 2 * f2
    band = np.exp(-2.0 * np.pi**2 * BAND_SIGMA_TILE[0] ** 2 * f2) * (
        1.0 - np.exp(-2.0 * np.pi**2 * BAND_SIGMA_TILE[-1] ** 2 * f2))
    den = kl * kl + LIGHT_REGULARISATION**2 * k2
    g = np.where(den > 0, 1j * kl * band / np.where(den > 0, den, 1.0), 0.0)
    out = numeric.irfft2(numeric.rfft2(x) * g.astype(np.complex64), x.shape)
    return np.ascontiguousarray(out[:h, :w], dtype=np.float32)


def normalize_depth(signal, *, invert=False, percentiles=DEPTH_PERCENTILES, period=None):
    """Height-like signal -> depth (H, W) float32 in [0, 1]: the high percentile maps to 0 (top),
    the low one to 1 (deepest), the tails are clipped; ``invert`` swaps them.

    When the percentiles coincide (a constant image with a few odd texels) the extremes are used
    instead; a constant signal gives depth 0 everywhere (a flat map). period: (py, px), the
    percentiles are taken over the first py x px texels (one tile of a repeating signal: the same
    values, so a tiled signal normalises exactly like one tile); None: all of them.
    """
    import numpy as np

    x = np.asarray(signal, dtype=np.float32)
    from mrtool import numeric  # np.percentile would import numpy.ma (0.03 s)

    ref = x if period is None else x[:period[0], :period[1]]
    lo, hi = (float(v) for v in numeric.percentile(ref, percentiles))
    scale = max(abs(lo), abs(hi), 1e-30)
    if not hi - lo > 1e-6 * scale:
        lo, hi = float(ref.min()), float(ref.max())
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
        light = check_number(light, "--light", hint="an azimuth in degrees: 0 = from the right, 90 = from the top")
        light = light % 360.0   # 400 is 40 (said and recorded so); the shading is periodic anyway
    return light, check_number(light_weight, "--light-weight", low=0.0)


def box_mean(x, radius, *, wrap=True):
    """Mean of x over the (2 ry + 1) x (2 rx + 1) box around each texel (H, W) float32: wrapped on
    the torus, or mirrored at the borders (half-sample symmetric) with ``wrap=False``. Running
    sums (mrtool.numeric.uniform_filter1d), so the cost does not depend on the radius. radius:
    texels >= 0, one int or (ry, rx)."""
    import numpy as np

    from mrtool import numeric

    radii = (radius, radius) if np.ndim(radius) == 0 else tuple(radius)
    out = np.asarray(x, dtype=np.float32)
    for axis in (0, 1):
        r = int(radii[axis])
        if r > 0:
            out = numeric.uniform_filter1d(out, 2 * r + 1, axis, wrap=wrap)
    return np.asarray(out, dtype=np.float32)


def guided_filter(p, guide, radius, eps, *, wrap=True):
    """He, Sun and Tang's guided filter (ECCV 2010, "Guided image filtering", Eq. 7-8): the
    edge-preserving smoothing of p (H, W) that is locally an affine map of ``guide`` (H, W):
    a = cov(guide, p) / (var(guide) + eps), b = mean(p) - a mean(guide), both box-averaged.
    Where the guide varies much more than sqrt(eps) (edges) p keeps its steps; where less
    (speckle) it becomes the local mean: plateaus. radius in texels (int or (ry, rx)); eps in
    guide units squared."""
    import numpy as np

    p = np.asarray(p, dtype=np.float32)
    g = np.asarray(guide, dtype=np.float32)
    same = g is p   # the guide is the signal itself (plateaus): two of the six box means repeat
    mg = box_mean(g, radius, wrap=wrap)
    mp = mg if same else box_mean(p, radius, wrap=wrap)
    mgg = box_mean(g * g, radius, wrap=wrap)
    cov = (mgg if same else box_mean(g * p, radius, wrap=wrap)) - mg * mp
    var = mgg - mg * mg
    a = cov / (np.maximum(var, 0.0) + np.float32(eps))
    b = mp - a * mg
    return (box_mean(a, radius, wrap=wrap) * g + box_mean(b, radius, wrap=wrap)).astype(np.float32)


#: The edge-preserving step (``plateaus``; ``derive --no-plateaus`` leaves it out): a guided
#: filter of the height estimate by itself, box radius in tile widths (4 texels at 256) and eps
#: relative to the estimate's variance: the best of the candidates on the validation split
#: (tools/fit_derive.py; docs/derive.md has the table).
PLATEAU_RADIUS_TILE = 1.0 / 64.0
PLATEAU_EPS = 0.2
#: Whether derive applies it unless told (``--no-plateaus``): yes, chosen on validation (+0.004 mean
#: and +0.015 median r over none; docs/derive.md).
DEFAULT_PLATEAUS = True


def plateaus(signal, *, radius_tile=PLATEAU_RADIUS_TILE, eps=PLATEAU_EPS, wrap=True, period=None):
    """The height estimate with its speckle flattened and its steps kept: ``guided_filter`` of the
    signal by itself, box radius round(radius_tile x tile) texels along each axis (the tile: the
    whole image, or ``period`` (py, px) with ``wrap``), eps = ``eps`` times the signal's variance
    (so the result does not depend on its scale). A radius that rounds to 0 texels on both axes
    returns the signal unchanged."""
    import numpy as np

    x = np.asarray(signal, dtype=np.float32)
    h, w = x.shape if period is None or not wrap else period
    radius = (int(round(radius_tile * h)), int(round(radius_tile * w)))
    var = float(x.var())
    if max(radius) <= 0 or not var > 0:
        return x
    return guided_filter(x, x, radius, eps * var, wrap=wrap)


def height_weights(preset=None, gains=None):
    """The (len(HEIGHT_CHANNELS), 8) weights of the height estimate: the preset's fitted weights
    (``"default"`` when None) with each ``DETAIL_BANDS`` range multiplied by its gain.

    gains: dict {band: gain} as ``band_weights`` returns (None: all 1).
    """
    import numpy as np

    name = preset_name(preset)
    w = np.array(PRESETS[name]["weights"], dtype=np.float64)
    for band, g in (gains or {}).items():
        lo, hi = DETAIL_BANDS[band]
        w[:, lo:hi + 1] *= float(g)
    return w


def derive_depth(photo, *, weights=None, preset=None, invert=False, wrap=True, light=None, light_weight=1.0,
                 srgb=True, levels=None, plateau=DEFAULT_PLATEAUS):
    """Depth map (H, W) float32 in [0, 1] of a photo: the height estimate, normalised.

    photo: (H, W) or (H, W, C) values in [0, 1] (``colour_channels``; srgb and levels as
    ``luminance``). preset: whose fitted weights (``PRESETS``); weights: the four band gains
    (``band_weights``; None: all 1). Dark is deep unless ``invert``. wrap: filters wrap around (a
    tiling photo; sizes are fractions of its ``fundamental_period``, so deriving a photo tiled
    n x m gives the derived tile, tiled n x m); False mirrors at the borders (sizes are fractions of
    the whole photo). light: azimuth (degrees) of the photo's key light,
    if known: its shading is integrated (``shading_signal``) and added, at ``light_weight`` times
    the estimate's spread (both are scaled to unit standard deviation first). plateau: flatten the
    estimate's speckle into plateaus with clean steps (``plateaus``) before the light is added.
    """
    import numpy as np

    light, light_weight = check_light(light, light_weight)
    w = height_weights(preset, weights)
    used = [c for c, row in zip(HEIGHT_CHANNELS, w, strict=True) if np.any(row)] or ["grey"]
    chans = colour_channels(photo, srgb=srgb, levels=levels, channels=used)
    period = fundamental_period(photo) if wrap else None
    signal = height_signal(chans, w[[HEIGHT_CHANNELS.index(c) for c in used]], wrap=wrap, period=period)
    if plateau:
        signal = plateaus(signal, wrap=wrap, period=period)
    if light is not None and light_weight > 0:
        shade = shading_signal(luminance(photo, srgb=srgb, levels=levels), light, wrap=wrap, period=period)
        s0, s1 = float(signal.std()), float(shade.std())
        if s1 > 0:
            # both scaled to unit spread, then weighted; past a weight of 1 the estimate's share
            # shrinks instead of the shading's growing (the same ratio; no float32 overflow)
            if s0 > 0:
                signal = signal / s0 if light_weight <= 1.0 else signal * np.float32(1.0 / (s0 * light_weight))
            signal = signal + np.float32(min(light_weight, 1.0) / s1) * shade
    return normalize_depth(signal, invert=invert, period=period)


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


def derive(pixels, *, srgb=True, levels=None, depth_scale=DEFAULT_DEPTH_SCALE, detail=None, preset=None,
           invert=False, wrap=True, light=None, light_weight=1.0, plateau=DEFAULT_PLATEAUS, with_normals=True):
    """Photo -> (depth (H, W) float32 in [0, 1], normals (H, W, 3) float32 unit OpenGL).

    pixels: (H, W) or (H, W, C) in [0, 1] (see ``luminance`` for srgb and levels). depth_scale:
    physical depth of d = 1 in tile widths, > 0. detail / preset: see ``band_weights``.
    light, light_weight, plateau: see ``derive_depth``. with_normals=False: normals are None (a
    caller that writes only the depth does not pay for them).
    """
    from mrtool.maps import check_depth_scale

    depth_scale = check_depth_scale(depth_scale)
    weights = band_weights(detail, preset)
    check_light(light, light_weight)
    depth = derive_depth(pixels, weights=weights, preset=preset, invert=invert, wrap=wrap, light=light,
                         light_weight=light_weight, srgb=srgb, levels=levels, plateau=plateau)
    return depth, (normals(depth, depth_scale, wrap=wrap) if with_normals else None)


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
    maps that agree), depth_inverted (bool: the x correlation is negative), orientation_known
    (bool: |x correlation| >= MIN_SLOPE_CORRELATION, else the maps are unrelated and
    depth_inverted says nothing), depth_scale (best fit, tile widths),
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
        "orientation_known": abs(cx) >= MIN_SLOPE_CORRELATION,
        "depth_scale": best,
        "mean_angle_deg": float(ang.mean()),
        "median_angle_deg": float(np.median(ang)),
        "within_5deg": float((ang <= 5.0).mean()),
        "within_10deg": float((ang <= 10.0).mean()),
        "flat_mean_angle_deg": float(flat.mean()),
    }
