"""What ``mrtool info`` reports about an image: statistics, the kind of map it looks like, a seam score.

All functions take arrays (and the :class:`mrtool.io.Image` record) and return plain values.
"""

from __future__ import annotations

import math

import numpy as np

#: A map tiles when the jump across its wrap-around border is no larger than this many times its
#: typical jump between neighbouring interior rows/columns. Real tileable photos measure 0.8-1.3;
#: a photo that does not tile typically 3 or more.
SEAM_TILES_BELOW = 1.5

#: A 3-channel map is a normal map when the median distance of its decoded vectors from unit length
#: is below this (8-bit JPEG normal maps here measure 0.02-0.04, colour photos 0.2 and more) ...
NORMAL_LENGTH_TOLERANCE = 0.08
#: ... and nearly all of them point out of the surface (z > 0).
NORMAL_UP_FRACTION = 0.98


def channel_stats(pixels: np.ndarray, channels) -> list[dict]:
    """Per channel: min, max, mean over finite values, and the NaN and Inf counts."""
    out = []
    for i, name in enumerate(channels):
        plane = pixels[:, :, i]
        finite = np.isfinite(plane)
        vals = plane[finite]
        out.append({
            "channel": name,
            "min": float(vals.min()) if vals.size else math.nan,
            "max": float(vals.max()) if vals.size else math.nan,
            "mean": float(vals.astype(np.float64).mean()) if vals.size else math.nan,
            "nan": int(np.isnan(plane).sum()),
            "inf": int(np.isinf(plane).sum()),
        })
    return out


def seam_score(pixels: np.ndarray) -> dict:
    """How well an image tiles: the mean absolute jump across the wrap-around border divided by the
    jump between the neighbouring interior rows (or columns) on either side of it.

    Comparing with the rows next to the border, rather than the image's average, keeps a smooth
    pattern whose border happens to fall on a steep part (a sine through zero) from looking seamed.
    The denominator is at least half the image's average interior jump, so a border through a flat
    band (mortar) does not divide by nearly nothing. Returns ``{"horizontal": r_s, "vertical": r_t,
    "score": max, "tiles": bool}``; ratios near 1 mean the border is no different from the inside.
    A constant image scores 1; non-finite values are ignored; an axis under 3 texels scores 1.
    """
    p = np.where(np.isfinite(pixels), pixels, 0.0).astype(np.float64)

    def ratio(axis: int) -> float:
        n = p.shape[axis]
        if n < 3:
            return 1.0

        def jump(i, j):
            return float(np.mean(np.abs(np.take(p, i, axis=axis) - np.take(p, j, axis=axis))))

        border = jump(0, n - 1)
        beside = 0.5 * (jump(0, 1) + jump(n - 2, n - 1))
        overall = float(np.mean(np.abs(np.diff(p, axis=axis))))
        denom = max(beside, 0.5 * overall)
        if denom <= 1e-12:
            return 1.0 if border <= 1e-12 else math.inf
        return border / denom

    horizontal = ratio(1)  # across the left/right border (columns wrap)
    vertical = ratio(0)  # across the top/bottom border (rows wrap)
    score = max(horizontal, vertical)
    return {"horizontal": horizontal, "vertical": vertical, "score": score, "tiles": score < SEAM_TILES_BELOW}


def guess_kind(image) -> str:
    """The kind of map an image looks like: the recorded ``mrtool:kind`` if any, else a guess.

    Guesses: 4 channels whose RG decode to |xy| <= 1 and whose A varies -> ``relief``; 3 channels that
    decode to unit vectors with z > 0 -> ``normal``; 1 channel -> ``grey`` (depth, height or AO: the
    pixels alone cannot tell); anything else -> ``color``.
    """
    if "kind" in image.metadata:
        return image.metadata["kind"]
    p = image.pixels
    nch = p.shape[2]
    finite = np.all(np.isfinite(p))
    if nch == 1 or (nch == 2 and image.channels[1] == "A"):
        return "grey"
    if not finite:
        return "color"
    if nch == 3 and float(np.ptp(p, axis=2).max()) <= 8 / 255:
        return "grey"
    if nch >= 3:
        x = p[..., 0] * 2 - 1
        y = p[..., 1] * 2 - 1
        if nch == 3:
            z = p[..., 2] * 2 - 1
            length = np.sqrt(x * x + y * y + z * z)
            if np.median(np.abs(length - 1)) < NORMAL_LENGTH_TOLERANCE and np.mean(z > 0) > NORMAL_UP_FRACTION:
                return "normal"
        if nch == 4:
            xy = x * x + y * y
            if np.mean(xy <= 1.0 + NORMAL_LENGTH_TOLERANCE) > NORMAL_UP_FRACTION and float(p[..., 3].std()) > 1e-3 \
                    and abs(float(np.median(x))) < 0.25 and abs(float(np.median(y))) < 0.25:
                return "relief"
    return "color"


def quantisation_step(pixel_type: str) -> float | None:
    """The storage step of an integer pixel type (1/255, 1/65535), or None for float types."""
    return {"uint8": 1 / 255, "uint16": 1 / 65535}.get(pixel_type)


def depth_quantisation(image, kind: str) -> dict | None:
    """How an integer depth channel bands the relief (issue 4), or None (float file, no depth).

    For depth, height, relief and meta-relief maps stored as 8 or 16 bits: ``levels_used`` (distinct
    depth values), and with a recorded ``depth_scale`` S, ``step`` = one level in tile widths
    (S / 255 or S / 65535) and ``step_texels`` = the same in texels of this map's width. Relief
    mapping and every normal or AO made from depth see each level as a step (docs/combine.md).
    """
    step = quantisation_step(image.pixel_type)
    if step is None or kind not in ("depth", "height", "relief", "meta-relief"):
        return None
    p = image.pixels
    plane = p[:, :, 3] if kind in ("relief", "meta-relief") and p.shape[2] == 4 else p[:, :, 0]
    # distinct levels by sorting (np.unique would import numpy.ma, 10 ms of `mrtool info`'s start-up);
    # integer files hold no NaN
    levels = np.sort(np.round(plane / step), axis=None)
    out = {"levels_used": int(levels.size and 1 + np.count_nonzero(levels[1:] != levels[:-1]))}
    scale = image.metadata.get("depth_scale")
    if isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0:
        out["step"] = float(scale) * step
        out["step_texels"] = float(scale) * step * p.shape[1]
    return out


def kind_note(image, kind: str) -> str | None:
    """What a bake-ao / curvature extra output holds (issue 17), from its recorded parameters, in
    one line; None for other kinds."""
    params = image.metadata.get("params") or {}
    if kind == "bent-normal":
        conv = image.metadata.get("normal_convention", "opengl")
        return (f"bent normal ({conv}): mean unoccluded direction, cosine-weighted, encoded (c + 1) / 2; "
                f"{params.get('directions', '?')} azimuths")
    if kind == "horizon":
        degs = params.get("channels_deg")
        if degs is None:
            degs = [round(a) % 360 for a in params.get("azimuths_deg", [45 * i for i in range(image.pixels.shape[2])])]
        which = ", ".join(f"{c} = {d} deg" for c, d in zip(image.channels, degs, strict=False))
        part = f" (part {params['part']} of 2)" if "part" in params else ""
        return f"horizon map{part}: sin(horizon elevation) at azimuths from +s, {which}"
    if kind == "curvature":
        return (f"curvature: 0.5 = flat, convex brighter; saturates at a radius of "
                f"{params.get('radius', '?')} texels")
    return None


def describe(image) -> dict:
    """Everything ``mrtool info`` prints, as a JSON-ready dict."""
    h, w, c = image.pixels.shape
    stats = channel_stats(image.pixels, image.channels)
    seam = seam_score(image.pixels)
    step = quantisation_step(image.pixel_type)
    kind = guess_kind(image)
    return {
        "path": image.path,
        "width": w,
        "height": h,
        "channels": list(image.channels),
        "pixel_type": image.pixel_type,
        "colorspace": image.colorspace,
        "kind": kind,
        "stats": stats,
        "nan": sum(s["nan"] for s in stats),
        "inf": sum(s["inf"] for s in stats),
        "seam": seam,
        # Storing a value rounds it by at most half a step (depth banding for 8-bit files).
        "quantisation_error": step / 2 if step else 0.0,
        "depth_quantisation": depth_quantisation(image, kind),
        "metadata": image.metadata,
        "note": kind_note(image, kind),
    }
