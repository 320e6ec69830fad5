"""``mrtool bake-ao`` and ``mrtool rescale-ao``: file-level jobs around :mod:`mrtool.ao`."""

from __future__ import annotations

import math
import os

from ..errors import InputError, UsageError


def _scale_option(value, option, what="depth scales are typically 0.02 to 0.2"):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{option} {value!r}: use a number") from None
    if not math.isfinite(v) or v < 0:
        raise UsageError(f"{option} {value}: use a finite value >= 0 ({what})")
    return v


def bake_ao(src, out, *, depth_scale, directions=50, filtered=True, height=False, channel=None,
            bits=None, side_by_side=None, bake=None) -> dict:
    """Bake the AO of the depth in ``src`` (grey depth, packed relief's A, or a height map with
    ``height``) at ``depth_scale`` and write a grey AO map to ``out`` that records depth_scale,
    the direction count and whether it was filtered. ``side_by_side``: also write an 8-bit PNG
    (or any format) showing depth (black = top) | AO, for looking at. ``bake``: the function
    that bakes, with ``mrtool.ao.bake_ao``'s signature (the default); the command line hands in
    ``mrtool.farm.ao.baker(scheduler)`` to split the bake by azimuth over a Dask cluster (issue 8;
    the file is byte-identical to a local bake). Tasks do not import mrtool.farm."""
    from .. import ao, io, maps

    depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    if isinstance(directions, bool) or not isinstance(directions, int) or not (
            ao.MIN_DIRECTIONS <= directions <= ao.MAX_DIRECTIONS):
        raise UsageError(f"--directions {directions}: use an integer from {ao.MIN_DIRECTIONS} to {ao.MAX_DIRECTIONS} "
                         f"(the paper uses {ao.DEFAULT_DIRECTIONS})")
    bits = io.resolve_bits(bits, None, out) if bits is not None else None  # refuse bad --bits before work
    if side_by_side is not None:
        io.output_format(side_by_side)
    io.check_outputs({"-o": out, "--side-by-side": side_by_side}, {"DEPTH": src})
    img = io.read_image(src)
    depth = maps.depth_from_image(img, channel=channel, height=height)
    bits = io.resolve_bits(bits, img, out)
    size = (img.width, img.height)
    del img  # a packed 4096 x 4096 source is 256 MiB of pixels the bake no longer needs
    bake = ao.bake_ao if bake is None else bake
    occlusion = bake(depth, depth_scale, directions=directions, filtered=filtered)
    params = {"directions": directions, "filtered": bool(filtered), "source": os.path.basename(os.fspath(src))}
    if channel is not None:
        params["channel"] = channel
    if height:
        params["height"] = True
    io.write_image(out, occlusion, bits=bits, metadata={
        "kind": "ao", "depth_scale": depth_scale, "params": params,
    })
    written = [os.fspath(out)]
    if side_by_side is not None:
        import numpy as np

        gap = np.full((depth.shape[0], max(2, depth.shape[1] // 64)), 0.5, np.float32)
        sheet = np.concatenate([depth, gap, occlusion], axis=1)
        io.write_image(side_by_side, sheet, bits="8", metadata={
            "kind": "color", "depth_scale": depth_scale,
            "params": dict(params, sheet="depth | ao")})
        written.append(os.fspath(side_by_side))
    return {"written": written, "bits": bits, "size": size,
            "depth_scale": depth_scale, "directions": directions, "filtered": bool(filtered),
            "min": float(occlusion.min()), "mean": float(occlusion.mean())}


def rescale_ao(src, out, *, scale=None, depth_scale=None, bits=None) -> dict:
    """Apply Eq. 6 to the AO map ``src``: by ``scale`` = K, or to the new ``depth_scale`` (the file
    must then record the depth scale it was baked at)."""
    from .. import ao, io, maps

    if (scale is None) == (depth_scale is None):
        raise UsageError("rescale-ao: give exactly one of --scale K or --depth-scale S_NEW")
    if scale is not None:
        scale = _scale_option(scale, "--scale", "K = new depth scale / baked depth scale")
    else:
        depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    if bits is not None:
        io.resolve_bits(bits, None, out)
    io.check_outputs({"-o": out}, {"AO": src})
    img = io.read_image(src)
    kind = img.metadata.get("kind")
    if kind is not None and kind != "ao":
        raise InputError(f"{img.path}: records mrtool:kind {kind}; rescale-ao takes an AO map")
    if img.pixels.shape[2] == 1:
        plane = img.pixels[:, :, 0]
    elif img.pixels.shape[2] == 2 and img.channels[1] == "A":
        plane = img.pixels[:, :, 0]
    else:
        raise InputError(f"{img.path}: {img.pixels.shape[2]} channels ({', '.join(img.channels)}); "
                         "an AO map is grey (one channel)")
    io.check_finite(plane, img.path)
    lo, hi = float(plane.min()), float(plane.max())
    if lo < 0 or hi > 1:
        raise InputError(f"{img.path}: AO values span [{lo:.4g}, {hi:.4g}]; AO is visibility in [0, 1]")
    old = img.metadata.get("depth_scale")
    if depth_scale is not None:
        if old is None:
            raise InputError(f"{img.path}: records no mrtool:depth_scale, so --depth-scale cannot tell the "
                             "factor; give --scale K (new depth scale / baked depth scale) instead")
        old = maps.check_depth_scale(old, f"{img.path}: records mrtool:depth_scale", error=InputError)
        scale = depth_scale / old
    new = old * scale if isinstance(old, (int, float)) else None
    bits = io.resolve_bits(bits, img, out)
    result = ao.rescale_ao(plane, scale)
    params = dict(img.metadata.get("params") or {})
    params["rescaled_by"] = scale
    meta = {"kind": "ao", "params": params}
    if new is not None:
        meta["depth_scale"] = new
    io.write_image(out, result, bits=bits, metadata=meta)
    return {"written": [os.fspath(out)], "bits": bits, "scale": scale, "depth_scale": new,
            "min": float(result.min()), "mean": float(result.mean())}
