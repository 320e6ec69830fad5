"""What ``mrtool info`` reports about an image: statistics, the kind of map it looks like, a seam score.

All functions take arrays (and the :class:`mrtool.io.Image` record) and return plain values.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

# numpy is imported inside the functions that need it: `mrtool info` describes a file from
# OpenImageIO's statistics (mrtool.io.ImageStats) and imports numpy only to guess the kind of a
# 3- or 4-channel file that records none (docs/architecture.md "Start-up").

#: A map tiles when the jump across its wrap-around border is no larger than this many times its
#: typical jump between neighbouring interior rows/columns. Real tileable photos measure 0.8-1.3;
#: a photo that does not tile typically 3 or more.
SEAM_TILES_BELOW = 1.5
#: A map clearly does not tile when its seam score is above this (:func:`clear_seam`): derive and
#: bake-ao warn then, as their filters and horizon searches wrap around the borders. 4.3 % of the
#: corpus's 1274 train and validation game photos score above it and 5.6 % of their height maps
#: (512 texels), nearly all unique textures that are not meant to tile (doors, containers, flags,
#: pipes; docs/derive.md); a phone photo of a wall scores 10 or more. Between SEAM_TILES_BELOW and
#: this lie many tiling textures whose borders are merely a little sharper than their inside.
SEAM_WARNING_SCORE = 4.0
#: Values per block when the seam score's mean jumps are summed (float64 scratch of 8 MiB at most).
SEAM_BLOCK_VALUES = 1 << 20

#: A 3-channel map is a normal map when the median distance of its decoded vectors from unit length
#: is below this (8-bit JPEG normal maps here measure 0.02-0.04, colour photos 0.2 and more) ...
NORMAL_LENGTH_TOLERANCE = 0.08
#: ... and nearly all of them point out of the surface (z > 0).
NORMAL_UP_FRACTION = 0.98


def channel_stats(pixels: np.ndarray, channels) -> list[dict]:
    """Per channel: min, max, mean over finite values, and the NaN and Inf counts.

    The array form; ``mrtool info`` gets the same figures from OpenImageIO without numpy
    (:meth:`mrtool.io.ImageStats.channel_stats`, checked against this in tests/test_inspect.py)."""
    import numpy as np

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


class ArrayStats:
    """The statistics :func:`describe` needs, computed with numpy from an :class:`mrtool.io.Image`
    (or any object with ``pixels``, ``channels``, ``pixel_type``, ``colorspace``, ``metadata``,
    ``path``). :class:`mrtool.io.ImageStats` offers the same methods from OpenImageIO for ``mrtool
    info``; this is the reference the tests hold it to."""

    def __init__(self, image):
        import numpy as np

        self.image = image
        self.pixels_array = np.asarray(image.pixels)
        self.height, self.width, self.nchannels = self.pixels_array.shape
        for key in ("channels", "pixel_type", "colorspace", "metadata", "path"):
            setattr(self, key, getattr(image, key, "" if key != "metadata" else {}))
        self._finite = None

    def channel_stats(self) -> list[dict]:
        return channel_stats(self.pixels_array, self.channels)

    def mean_abs_diff(self, axis: int, a0: int, b0: int, count: int = 1) -> float:
        """Mean over ``count`` lines (rows for axis 0, columns for axis 1) and all channels of
        |line a0 + k - line b0 + k|, non-finite values as 0, in float64."""
        import numpy as np

        if self._finite is None:
            p = self.pixels_array
            # the pixels themselves when all are finite (no float64 copy of the image), else a copy
            # with the non-finite values as 0
            self._finite = p if np.isfinite(p).all() else np.where(np.isfinite(p), p, 0.0).astype(np.float64)
        p = self._finite
        per_line = p.size // p.shape[axis]
        if count < 1 or per_line == 0:
            return float("nan")   # the mean of nothing, as numpy's
        # differences in float64 (the float32 values are exact there), a block of lines at a time
        lines = max(1, SEAM_BLOCK_VALUES // per_line)
        ia, ib = [slice(None)] * p.ndim, [slice(None)] * p.ndim
        total = 0.0
        for k in range(0, count, lines):
            n = min(lines, count - k)
            ia[axis], ib[axis] = slice(a0 + k, a0 + k + n), slice(b0 + k, b0 + k + n)
            d = np.subtract(p[tuple(ia)], p[tuple(ib)], dtype=np.float64)
            total += float(np.abs(d, out=d).sum())
        return total / (count * per_line)

    def levels_used(self, channel: int, levels: int) -> int:
        """Distinct values of round(v * levels) in one channel (integer files hold no NaN)."""
        # by sorting (np.unique would import numpy.ma, 10 ms of start-up)
        import numpy as np

        plane = self.pixels_array[:, :, channel]
        v = np.sort(np.round(plane * np.float64(levels)), axis=None)
        return int(v.size and 1 + np.count_nonzero(v[1:] != v[:-1]))

    def read_pixels(self) -> np.ndarray:
        return self.pixels_array


def seam_score(pixels: np.ndarray) -> dict:
    """How well an image tiles: the mean absolute jump across the wrap-around border divided by the
    jump between the neighbouring interior rows (or columns) on either side of it.

    Comparing with the rows next to the border, rather than the image's average, keeps a smooth
    pattern whose border happens to fall on a steep part (a sine through zero) from looking seamed.
    The denominator is at least half the image's average interior jump, so a border through a flat
    band (mortar) does not divide by nearly nothing. Returns ``{"horizontal": r_s, "vertical": r_t,
    "score": max, "tiles": bool (score < SEAM_TILES_BELOW), "clearly_not": bool (score >
    SEAM_WARNING_SCORE)}``; ratios near 1 mean the border is no different from the inside; info
    says "yes", "roughly" (neither) or "no".
    A constant image scores 1; non-finite values are ignored; an axis under 3 texels scores 1.
    """
    import numpy as np

    return seam_score_of(ArrayStats(_Pixels(np.asarray(pixels))))


def clear_seam(pixels) -> float | None:
    """The seam score of ``pixels`` ((H, W) or (H, W, C)) when the map clearly does not tile (above
    SEAM_WARNING_SCORE), else None."""
    import numpy as np

    p = np.asarray(pixels)
    seam = seam_score(p[:, :, None] if p.ndim == 2 else p)
    return seam["score"] if seam["clearly_not"] else None


def make_tileable_command(path, kind=None) -> str:
    """The make-tileable command a seam warning advises, whole, so that it runs as written: the
    file, an output beside it (``NAME_tiled`` with the file's extension; PNG for a JPEG, which
    would be compressed again, or for a format mrtool does not write, EXR for .hdr) and ``--kind``
    where make-tileable must be told what the file holds (a grey file that records no kind).
    Paths are quoted for a POSIX shell where they need it."""
    import shlex

    from .errors import UsageError
    from .io import output_format

    path = os.fspath(path)
    stem, ext = os.path.splitext(path)
    try:   # a format mrtool reads but does not write (.tga, .hdr, .webp): PNG, or EXR for HDR
        writable = bool(output_format("x" + ext)) and ext.lower() not in (".jpg", ".jpeg")
    except UsageError:
        writable = False
    out = f"{stem}_tiled{ext if writable else ('.exr' if ext.lower() == '.hdr' else '.png')}"

    def word(p):   # a name that starts with '-' would be read as an option
        return shlex.quote(p if not p.startswith("-") else os.path.join(".", p))

    kind_arg = "" if kind is None else f" --kind {kind}"
    return f"`mrtool make-tileable {word(path)} -o {word(out)}{kind_arg}`"


def seam_warning(what: str, pixels, consequence: str, remedy: str = "`mrtool make-tileable` makes it tile"):
    """The one wording of "this map does not tile" (derive of a photo, bake-ao and pack of a depth):
    None when :func:`clear_seam` finds no clear seam, else "WHAT does not tile (seam score S, ...):
    CONSEQUENCE; REMEDY"."""
    seam = clear_seam(pixels)
    if seam is None:
        return None
    return f"{what} does not tile (seam score {seam:.1f}, as `mrtool info` measures it): {consequence}; {remedy}"


class _Pixels:
    def __init__(self, pixels):
        self.pixels = pixels
        self.channels = tuple(f"C{i}" for i in range(pixels.shape[2]))


def seam_score_of(stats) -> dict:
    """:func:`seam_score` from an :class:`ArrayStats` or :class:`mrtool.io.ImageStats`."""

    def ratio(axis: int) -> float:
        n = stats.height if axis == 0 else stats.width
        if n < 3:
            return 1.0
        border = stats.mean_abs_diff(axis, 0, n - 1)
        beside = 0.5 * (stats.mean_abs_diff(axis, 0, 1) + stats.mean_abs_diff(axis, n - 2, n - 1))
        overall = stats.mean_abs_diff(axis, 0, 1, n - 1)
        denom = max(beside, 0.5 * overall)
        if denom <= 1e-12:
            return 1.0 if border <= 1e-12 else math.inf
        return border / denom

    horizontal = ratio(1)  # across the left/right border (columns wrap)
    vertical = ratio(0)  # across the top/bottom border (rows wrap)
    score = max(horizontal, vertical)
    return {"horizontal": horizontal, "vertical": vertical, "score": score, "tiles": score < SEAM_TILES_BELOW,
            "clearly_not": score > SEAM_WARNING_SCORE}


def kind_without_pixels(metadata: dict, channels) -> str | None:
    """What :func:`guess_kind` answers without looking at pixels: the recorded ``mrtool:kind``, or
    ``grey`` for one channel (or grey + alpha); None when the pixels must decide."""
    if "kind" in metadata:
        return metadata["kind"]
    if len(channels) == 1 or (len(channels) == 2 and channels[1] == "A"):
        return "grey"
    return None


def guess_kind(image) -> str:
    """The kind of map an image looks like: the recorded ``mrtool:kind`` if any, else a guess.

    Guesses: 4 channels whose RG decode to |xy| <= 1 and whose A varies -> ``relief``; 3 channels that
    decode to unit vectors with z > 0, or whose RG do and whose B is 0 or 1 throughout (a two-channel
    normal map saved as RGB) -> ``normal``; 1 channel -> ``grey`` (depth, height or AO: the
    pixels alone cannot tell); anything else -> ``color``.
    """
    known = kind_without_pixels(image.metadata, image.channels)
    if known is not None:
        return known
    import numpy as np

    from .numeric import median  # np.median would import numpy.ma (0.03 s)

    p = image.pixels
    nch = p.shape[2]
    finite = np.all(np.isfinite(p))
    if not finite:
        return "color"
    if nch == 3 and float(np.ptp(p, axis=2).max()) <= 8 / 255:
        return "grey"
    if nch >= 3:
        x = p[..., 0] * 2 - 1
        y = p[..., 1] * 2 - 1
        # x and y of a tangent-space normal: inside the unit disk, centred on 0 (the surface is mostly flat)
        xy_like = (np.mean(x * x + y * y <= 1.0 + NORMAL_LENGTH_TOLERANCE) > NORMAL_UP_FRACTION
                   and abs(float(median(x))) < 0.25 and abs(float(median(y))) < 0.25)
        if nch == 3:
            z = p[..., 2] * 2 - 1
            length = np.sqrt(x * x + y * y + z * z)
            if median(np.abs(length - 1)) < NORMAL_LENGTH_TOLERANCE and np.mean(z > 0) > NORMAL_UP_FRACTION:
                return "normal"
            # a two-channel normal map (BC5 / ATI2 exported as RGB) with B left at 0 or 1: mrtool reads
            # it as one, recovering z from x and y (mrtool.maps.decode_normal), so say it is one
            b = p[..., 2]
            if xy_like and float(b.std()) < 1e-3 and min(abs(float(b.mean())), abs(float(b.mean()) - 1)) < 1e-3:
                return "normal"
        if nch == 4:
            if xy_like and float(p[..., 3].std()) > 1e-3:
                return "relief"
    return "color"


def quantisation_step(pixel_type: str) -> float | None:
    """The storage step of an integer pixel type (1/255, 1/65535), or None for float types."""
    return {"uint8": 1 / 255, "uint16": 1 / 65535}.get(pixel_type)


def depth_quantisation(image, kind: str, stats=None) -> dict | None:
    """How an integer depth channel bands the relief (issue 4), or None (float file, no depth).

    For depth, height, relief and meta-relief maps stored as 8 or 16 bits: ``levels_used`` (distinct
    depth values), and with a recorded ``depth_scale`` S, ``step`` = one level in tile widths
    (S / 255 or S / 65535) and ``step_texels`` = the same in texels of this map's width. Relief
    mapping and every normal or AO made from depth see each level as a step (docs/combine.md).
    ``stats``: the image's :class:`ArrayStats` or :class:`mrtool.io.ImageStats` (default: an
    ArrayStats of ``image``).
    """
    step = quantisation_step(image.pixel_type)
    if step is None or kind not in ("depth", "height", "relief", "meta-relief"):
        return None
    if stats is None:
        stats = ArrayStats(image)
    channel = 3 if kind in ("relief", "meta-relief") and stats.nchannels == 4 else 0
    out = {"levels_used": stats.levels_used(channel, round(1 / step))}
    scale = image.metadata.get("depth_scale")
    if isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0:
        out["step"] = float(scale) * step
        out["step_texels"] = float(scale) * step * stats.width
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
            degs = [round(a) % 360 for a in params.get("azimuths_deg", [45 * i for i in range(len(image.channels))])]
        which = ", ".join(f"{c} = {d} deg" for c, d in zip(image.channels, degs, strict=False))
        part = f" (part {params['part']} of 2)" if "part" in params else ""
        return f"horizon map{part}: sin(horizon elevation) at azimuths from +s, {which}"
    if kind == "curvature":
        return (f"curvature: 0.5 = flat, convex brighter; saturates at a radius of "
                f"{params.get('radius', '?')} texels")
    return None


def shown_colorspace(image) -> str:
    """The colour space ``mrtool info`` reports: OpenImageIO's name, except for a data map mrtool
    wrote (its ``mrtool:kind`` is not ``color``), which holds plain numbers: "" then. OpenImageIO
    reads every PNG without a colour chunk as ``srgb_rec709_scene``, and mrtool writes data maps
    without one (docs/conventions.md), so that name would be a default, not a tag."""
    kind = image.metadata.get("kind")
    if "version" in image.metadata and kind is not None and kind != "color":
        return ""
    return image.colorspace


def describe(image) -> dict:
    """Everything ``mrtool info`` prints, as a JSON-ready dict.

    ``image``: an :class:`mrtool.io.ImageStats` (what ``mrtool info`` reads: no numpy unless the kind
    must be guessed from the pixels) or an :class:`mrtool.io.Image` (numpy, :class:`ArrayStats`)."""
    stats = image if hasattr(image, "mean_abs_diff") else ArrayStats(image)
    channel = stats.channel_stats()
    seam = seam_score_of(stats)
    step = quantisation_step(image.pixel_type)
    kind = kind_without_pixels(image.metadata, image.channels)
    if kind is None:
        kind = guess_kind(_Guess(stats))
    return {
        "path": image.path,
        "width": stats.width,
        "height": stats.height,
        "channels": list(image.channels),
        "pixel_type": image.pixel_type,
        "colorspace": shown_colorspace(image),
        # EXIF/TIFF orientation (1-8, mrtool.io.ORIENTATIONS), never applied: 1 = as stored
        "orientation": getattr(image, "orientation", 1),
        "kind": kind,
        "stats": channel,
        "nan": sum(s["nan"] for s in channel),
        "inf": sum(s["inf"] for s in channel),
        "seam": seam,
        # Storing a value rounds it by at most half a step (depth banding for 8-bit files).
        "quantisation_error": step / 2 if step else 0.0,
        "depth_quantisation": depth_quantisation(image, kind, stats),
        "metadata": image.metadata,
        # why the file's mrtool metadata could not be read (mrtool.io.read_image_stats), or None
        "metadata_problem": getattr(image, "metadata_problem", None),
        "note": kind_note(image, kind),
    }


class _Guess:
    """What guess_kind reads, from either statistics source (the pixels read on demand)."""

    def __init__(self, stats):
        self.pixels = stats.read_pixels()
        self.channels = stats.channels
        self.metadata = stats.metadata
