"""``mrtool derive``, ``mrtool normals``, ``mrtool integrate``, ``mrtool make-tileable``: file-level jobs
(issue 6).

Each reads with mrtool.io, calls one library function (mrtool.derive / mrtool.integrate /
mrtool.maps) and writes with mrtool.io. The pipeline calls the same functions.
"""

from __future__ import annotations

import os

from ..errors import DEFAULT_DEPTH_SCALE
from ..io import grouped_outputs


def _levels(image):
    return {"uint8": 255, "uint16": 65535}.get(image.pixel_type)


def _guess_kind(image):
    """inspect.guess_kind on at most ~256k texels (strided): it only needs statistics, and the
    full-size guess costs a second at 2048x2048."""
    import dataclasses
    import math

    from ..inspect import guess_kind

    step = max(1, math.ceil(math.sqrt(image.pixels.shape[0] * image.pixels.shape[1] / 262144)))
    return guess_kind(dataclasses.replace(image, pixels=image.pixels[::step, ::step]))


def contact_sheet(photo, depth, normal_enc, normals):
    """photo | depth | normal | shaded side by side (``mrtool.sheets``), (H, 4 W + 3 gaps, 3) in
    [0, 1], for looking at.

    photo: (H, W, C) stored values (shown as stored: sRGB stays sRGB); depth (H, W) shown as a
    height map reads, black = deep (1 - depth); normal_enc (H, W, 3) the normals as written (their
    green convention); normals (H, W, 3) the same, unit OpenGL, lit from the upper left for the
    shaded panel, where a relief that came out upside down (light mortar raised) shows at a glance.
    """
    from ..sheets import shaded, side_by_side

    return side_by_side([photo, 1.0 - depth, normal_enc, shaded(normals)])


@grouped_outputs
def derive(src, *, depth=None, normal=None, relief=None, depth_scale=DEFAULT_DEPTH_SCALE, detail=None, preset=None,
           invert=False, green="opengl", wrap=True, bits=None, sheet=None, light=None, light_weight=1.0,
           plateaus=None) -> dict:
    """Derive depth, normal and/or packed relief maps from the colour photo ``src``.

    At least one of depth, normal, relief, sheet (output paths) is required. The relief texture
    holds AO baked by ``mrtool.ao.bake_ao`` (``DEFAULT_DIRECTIONS``, filtered).
    sheet: a PNG/TIFF/JPEG showing photo | depth (as height: black = deep) | normal | shaded, to look at.
    plateaus: flatten the estimate's speckle into plateaus (``mrtool.derive.plateaus``; None: the
    default, ``mrtool.derive.DEFAULT_PLATEAUS``).
    """
    from .. import derive as dv
    from .. import io, maps
    from ..errors import UsageError

    if depth is None and normal is None and relief is None and sheet is None:
        raise UsageError("derive: nothing to write; give at least one of --depth, --normal, --relief")
    green = maps.check_convention(green)
    depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    weights = dv.band_weights(detail, preset)
    light, light_weight = dv.check_light(light, light_weight)
    plateaus = dv.DEFAULT_PLATEAUS if plateaus is None else bool(plateaus)
    outs = [p for p in (depth, normal, relief, sheet) if p is not None]
    io.check_outputs({"--depth": depth, "--normal": normal, "--relief": relief, "--sheet": sheet},
                     {"COLOR": src})
    if relief is not None:
        io.check_relief_output(relief, "--relief")
    # Resolve every output's pixel type before any work, so a bad --bits loses nothing.
    image = io.read_image(src)
    maps.check_kind(image, (maps.KIND_COLOR,), "a colour photo (a depth or height map's normals: mrtool normals)")
    io.check_finite(image.pixels, image.path)
    out_bits = {p: io.resolve_bits(bits, image, p) for p in outs}   # (check_outputs checked each is writable)

    srgb = io.is_srgb_encoded(image)
    warnings = []
    kind = _guess_kind(image)
    if kind in (maps.KIND_NORMAL, maps.KIND_RELIEF, maps.KIND_META_RELIEF, maps.KIND_DEPTH, maps.KIND_AO):
        warnings.append(f"{image.path} looks like a {kind} map, not a colour photo; deriving from it anyway")
    alpha = image.channel("A") if "A" in image.channels else None
    if alpha is not None and float(alpha.min()) < 1.0:
        warnings.append(f"{image.path}: its alpha channel is not used (derive reads the colour only): where "
                        "the photo is cut out, whatever colour lies under alpha 0 is derived as relief")
    if wrap:
        from ..inspect import make_tileable_command, seam_warning

        # a grey photo must be told to make-tileable (the pixels cannot tell it from a height map)
        tileable = make_tileable_command(image.path, None if kind == maps.KIND_COLOR else "color")
        not_tiling = seam_warning(
            image.path, image.pixels[..., :3],
            "derive wraps its filters around the borders, so its maps get a ridge or groove along them",
            f"{tileable} makes the photo tile first (use its result as the colour texture too), "
            "--no-wrap mirrors at the borders instead, for a photo not meant to tile")
        if not_tiling is not None:
            warnings.append(not_tiling)
    d, n = dv.derive(image.pixels, srgb=srgb, levels=_levels(image), depth_scale=depth_scale,
                     detail=weights, preset=preset, invert=invert, wrap=wrap, light=light, light_weight=light_weight,
                     plateau=plateaus, with_normals=normal is not None or relief is not None or sheet is not None)
    params = {
        "derive": {
            "weights": weights,
            "preset": preset or "default",
            "invert": bool(invert),
            "wrap": bool(wrap),
            "plateaus": plateaus,
            "srgb_decoded": srgb,
        }
    }
    if light is not None:
        params["derive"]["light"] = {"azimuth_deg": light, "weight": light_weight}
    n_out = None if n is None else maps.convert_convention(n, maps.OPENGL, green)
    enc = maps.encode_normal(n_out) if normal is not None or sheet is not None else None
    result = {"written": [], "depth_scale": depth_scale, "weights": weights, "srgb_decoded": srgb,
              "size": [image.width, image.height], "light": light, "warnings": warnings,
              "preset": dv.preset_name(preset), "invert": bool(invert), "plateaus": plateaus}
    if depth is not None:
        io.write_image(depth, d, bits=out_bits[depth],
                       metadata={"kind": maps.KIND_DEPTH, "depth_scale": depth_scale, "params": params})
        result["written"].append(os.fspath(depth))
    if normal is not None:
        io.write_image(normal, enc, bits=out_bits[normal],
                       metadata={"kind": maps.KIND_NORMAL, "depth_scale": depth_scale,
                                 "normal_convention": green, "params": params})
        result["written"].append(os.fspath(normal))
    if relief is not None:
        from ..ao import DEFAULT_DIRECTIONS, bake_ao

        ao = bake_ao(d, depth_scale, directions=DEFAULT_DIRECTIONS, filtered=True)
        result["ao"] = f"baked ({DEFAULT_DIRECTIONS} directions, filtered)"
        packed = maps.pack_relief(n_out, ao, d)
        rparams = {"derive": dict(params["derive"], ao=result["ao"])}
        io.write_image(relief, packed, bits=out_bits[relief], channels=maps.RELIEF_CHANNELS,
                       metadata={"kind": maps.KIND_RELIEF, "depth_scale": depth_scale,
                                 "normal_convention": green, "params": rparams})
        result["written"].append(os.fspath(relief))
    if sheet is not None:
        io.write_image(sheet, contact_sheet(image.pixels, d, enc, n), bits=out_bits[sheet],
                       metadata={"kind": maps.KIND_COLOR, "depth_scale": depth_scale,
                                 "normal_convention": green, "params": params})
        result["written"].append(os.fspath(sheet))
    return result


def normals(src, out, *, depth_scale, height=False, green="opengl", bits=None) -> dict:
    """Normal map of the depth map ``src`` (a height map with ``height``) at ``depth_scale``."""
    from .. import io, maps

    green = maps.check_convention(green)
    depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    io.check_outputs({"-o": out}, {"DEPTH": src})
    image = io.read_image(src)
    out_bits = io.resolve_bits(bits, image, out)
    d = maps.depth_from_image(image, height=height)
    n = maps.convert_convention(maps.normals_from_depth(d, depth_scale), maps.OPENGL, green)
    io.write_image(out, maps.encode_normal(n), bits=out_bits,
                   metadata={"kind": maps.KIND_NORMAL, "depth_scale": depth_scale, "normal_convention": green,
                             "params": {"normals": {"height": bool(height)}}})
    return {"written": [os.fspath(out)], "depth_scale": depth_scale, "green": green, "bits": out_bits}


def integrate(src, out, *, green=None, bits=None) -> dict:
    """Depth map in [0, 1] (and the depth scale recorded with it) whose normals are ``src``'s.
    ``green``: the file's convention; None: the one it records, else OpenGL
    (:func:`mrtool.maps.input_convention`)."""
    from .. import io, maps
    from ..integrate import integrate_normals

    if green is not None:
        maps.check_convention(green)
    io.check_outputs({"-o": out}, {"NORMAL": src})
    image = io.read_image(src)
    out_bits = io.resolve_bits(bits, image, out)
    n, green, mismatch = maps.normals_from_image(image, green)
    kind = _guess_kind(image)
    warnings = []
    if kind not in (maps.KIND_NORMAL, maps.KIND_RELIEF, maps.KIND_META_RELIEF):
        warnings.append(f"{image.path} does not look like a normal map (it looks like {kind}); integrating it anyway")
    if mismatch:
        warnings.append(mismatch)
    d, depth_scale = integrate_normals(n)
    io.write_image(out, d, bits=out_bits,
                   metadata={"kind": maps.KIND_DEPTH, "depth_scale": depth_scale,
                             "params": {"integrate": {"green": green}}})
    return {"written": [os.fspath(out)], "depth_scale": depth_scale, "bits": out_bits, "warnings": warnings}


#: The kinds whose channels ``make-tileable`` may change one by one: values that stand on their own
#: (a photo's colour, a depth or height). Normals, AO, bent normals, horizons and curvature are
#: computed from a depth map: made to tile channel by channel they would no longer be what that
#: depth gives (normals would not even stay unit vectors), so they are made again from a depth map
#: that was made to tile.
TILEABLE_KINDS = ("color", "depth", "height")


def make_tileable(src, out, *, kind=None, bits=None) -> dict:
    """``mrtool make-tileable``: the periodic component of ``src`` (mrtool.maps.periodic_component),
    clipped to [0, 1] (a colour photo to its own range where that is wider: an HDR photo; a depth or
    height map outside [0, 1] is refused, InputError, as its readers refuse it).

    ``kind``: what the file holds ("color", "depth" or "height") where it records no mrtool:kind; a
    colour photo is recognised, a grey image must be told. Returns the seam scores before and after
    (mrtool.inspect.seam_score) and the share of values clipped."""
    import numpy as np

    from .. import io, maps
    from ..errors import InputError, UsageError
    from ..inspect import seam_score

    if kind is not None and kind not in TILEABLE_KINDS:
        raise UsageError(f"--kind {kind!r}: use one of {', '.join(TILEABLE_KINDS)}")
    io.check_outputs({"-o": out}, {"IMAGE": src})
    image = io.read_image(src)
    recorded = maps.check_kind(image, TILEABLE_KINDS, "a colour photo, a depth or a height map (a map computed "
                               "from depth: make that depth map tile, mrtool make-tileable DEPTH, and compute it "
                               "again from it)")
    if recorded is not None and kind is not None and kind != recorded:
        raise UsageError(f"--kind {kind}: {image.path} records mrtool:kind = {recorded}")
    io.check_finite(image.pixels, image.path)
    out_bits = io.resolve_bits(bits, image, out)
    kind = recorded or kind
    if kind is None:
        guess = _guess_kind(image)
        if guess in (maps.KIND_NORMAL, maps.KIND_RELIEF, maps.KIND_META_RELIEF):
            raise InputError(
                f"{image.path}: looks like {maps.KIND_WORDS[guess]}, whose channels cannot be made to tile one by "
                "one (normals would no longer be unit vectors): integrate it (mrtool integrate), make that depth "
                "tile and take its normals (mrtool normals); --kind color if it is a photo after all")
        if guess != maps.KIND_COLOR:
            raise UsageError(f"{image.path}: a grey image that records no mrtool:kind: say what it holds with "
                             "--kind color (a photo), depth or height")
        kind = maps.KIND_COLOR
    pixels = image.pixels
    if kind in (maps.KIND_DEPTH, maps.KIND_HEIGHT) and maps.depth_layout(image) is None:
        # the file written would record a depth map that no command reads as one
        raise UsageError(f"--kind {kind}: {image.path} has {pixels.shape[2]} channels ({', '.join(image.channels)}) "
                         f"in colour; a {kind} map is grey (one channel, grey saved as RGB, or the A of four "
                         "channels): is it a photo (--kind color)?")
    if kind in (maps.KIND_DEPTH, maps.KIND_HEIGHT):   # as every reader of a depth map refuses it (an HDR
        # photo may go past 1; a depth map may not, or the file written would be one no command reads)
        maps.check_unit_range(pixels, image.path, kind, "depth (0 = top, 1 = deepest)" if kind == maps.KIND_DEPTH
                              else "height (0 = lowest, 1 = highest)")
    before = seam_score(pixels)["score"]
    tiled = maps.periodic_component(pixels)
    lo, hi = min(0.0, float(pixels.min())), max(1.0, float(pixels.max()))
    outside = (tiled < lo) | (tiled > hi)
    clipped = float(outside.mean())
    np.clip(tiled, lo, hi, out=tiled)
    after = seam_score(tiled)["score"]
    recorded_params = image.metadata.get("params")
    params = dict(recorded_params) if isinstance(recorded_params, dict) else {}
    params["make_tileable"] = {"method": "periodic-plus-smooth"}
    metadata = {"kind": kind, "params": params}
    for key in ("depth_scale", "normal_convention"):
        if key in image.metadata:
            metadata[key] = image.metadata[key]
    # a photo keeps its colour space; a depth or height map is data, written untagged (io.write_image)
    io.write_image(out, tiled, bits=out_bits, channels=image.channels, metadata=metadata,
                   colorspace=(image.colorspace or None) if kind == maps.KIND_COLOR else None)
    return {"written": [os.fspath(out)], "kind": kind, "seam_before": before, "seam_after": after,
            "clipped": clipped, "bits": out_bits}


def against(normal_path, depth_path) -> dict:
    """``mrtool info NORMAL --against DEPTH``: green convention and agreement (derive.compare_normal_depth)."""
    from .. import io, maps
    from ..derive import compare_normal_depth
    from ..errors import InputError

    nimg = io.read_image(normal_path)
    dimg = io.read_image(depth_path)
    n = maps.normal_pixels(nimg)
    d = maps.depth_from_image(dimg)
    if d.shape != n.shape[:2]:
        raise InputError(
            f"{depth_path} is {d.shape[1]}x{d.shape[0]} but {normal_path} is {n.shape[1]}x{n.shape[0]}; "
            f"--against needs maps of the same size"
        )
    r = compare_normal_depth(n, d)
    r["depth"] = os.fspath(depth_path)
    return r
