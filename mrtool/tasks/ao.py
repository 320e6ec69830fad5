"""``mrtool bake-ao`` and ``mrtool rescale-ao``: file-level jobs around :mod:`mrtool.ao`."""

from __future__ import annotations

import os
import types

from ..ao import DEFAULT_DIRECTIONS
from ..errors import InputError, UsageError, check_number
from ..inspect import make_tileable_command, seam_warning
from ..io import grouped_outputs, horizon_files
from ..maps import KIND_BENT_NORMAL, KIND_CURVATURE, KIND_HORIZON


def source_params(src, channel=None, height=False, **params) -> dict:
    """A map's ``params`` metadata: ``params`` plus the depth file it was made from (its name, never
    its folder), and the channel and the height flag when they were given."""
    out = dict(params, source=os.path.basename(os.fspath(src)))
    if channel is not None:
        out["channel"] = channel
    if height:
        out["height"] = True
    return out


def extra_output_options(bent_normal=None, horizons=None, curvature=None) -> dict:
    """The extra outputs as :func:`mrtool.io.check_outputs` takes them, {option: path}: a PNG/TIFF
    horizon map as its two files, so that each is checked against the inputs and the others."""
    out = {"--bent-normal": bent_normal, "--curvature": curvature}
    paths = horizon_files(horizons) if horizons is not None else []
    for p in paths:
        out["--horizons" if len(paths) == 1 else f"--horizons ({os.path.basename(p)})"] = p
    return out


def horizon_channel(azimuth_deg):
    """EXR channel name of a horizon azimuth: ``az000``, ``az045``, ... (whole degrees)."""
    return f"az{round(azimuth_deg) % 360:03d}"


def seam_warnings(src, depth, image, *, height=False, channel=None) -> list[str]:
    """The warning of a bake from a depth map that clearly does not tile (mrtool.inspect.seam_warning),
    as a list: empty, or its one line. ``image`` (the file as read) says how make-tileable takes
    it: a channel of a 4-channel file (a packed relief) it refuses; a file that records no kind
    must be told what it holds."""
    if channel is not None or image.pixels.shape[2] == 4:
        remedy = "make the depth map it came from tile (`mrtool make-tileable`) and compute it again"
    else:
        told = None if image.metadata.get("kind") else ("height" if height else "depth")
        remedy = f"{make_tileable_command(src, told)} makes it tile"
    warning = seam_warning(src, depth, "the horizon search wraps around the borders (the paper's AO is "
                           "toroidal), so texels near them are shaded by the relief beyond the opposite border",
                           remedy)
    return [] if warning is None else [warning]


@grouped_outputs
def bake_ao(src, out, *, depth_scale, directions=DEFAULT_DIRECTIONS, filtered=True, height=False, channel=None,
            bits=None, side_by_side=None, bake=None, bent_normal=None, horizons=None, green="opengl",
            curvature=None, curvature_radius=None, horizon_azimuths="compass", bake_outputs=None,
            extra_bits=None) -> dict:
    """Bake the AO of the depth in ``src`` (grey depth, packed relief's A, or a height map with
    ``height``) at ``depth_scale`` and write a grey AO map to ``out`` that records depth_scale,
    the direction count and whether it was filtered. ``side_by_side``: also write an 8-bit PNG
    (or any format) showing depth (black = top) | AO, for looking at. ``bake``: the function
    that bakes, with ``mrtool.ao.bake_ao``'s signature (the default); the command line hands in
    ``mrtool.farm.ao.baker(scheduler)`` to split the bake by azimuth over a Dask cluster (issue 8;
    the file is byte-identical to a local bake). Tasks do not import mrtool.farm.

    Issue 17, from the same sweep: ``bent_normal`` (a file: RGB normal map, convention ``green``),
    ``horizons`` (EXR with channels az000 ... az315, or two RGBA files NAME_0, NAME_1 holding
    sin(horizon elevation) at azimuths 0-135 and 180-315 degrees; ``horizon_azimuths`` "compass" or
    "swept", :func:`mrtool.ao.bake_ao_outputs`); ``curvature`` (a file: the grey curvature mask,
    ``curvature_radius`` texels saturating).  Each records its kind and parameters.  The bent normal
    and horizons are baked by ``bake_outputs``, a function with ``mrtool.ao.bake_ao_outputs``'s
    signature (the default; the command line hands in ``mrtool.farm.ao.outputs_baker(scheduler)``),
    never through ``bake``; the curvature (no sweep) here.  Their pixel types: ``bits`` as for
    ``out``, or with ``extra_bits`` (a recipe's material bits) that type where each format holds
    it, else the nearest that keeps it (as for an input of that type)."""
    from .. import ao, io, maps

    depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    extras = bent_normal is not None or horizons is not None
    if extra_bits is not None and extra_bits not in io.BITS:
        raise UsageError(f"extra_bits {extra_bits!r}: use one of {', '.join(io.BITS)}")
    check_extra_outputs(bent_normal, horizons, curvature, curvature_radius, green,
                        bits if extra_bits is None else None)
    if horizon_azimuths not in ao.HORIZON_MODES:
        raise UsageError(f"--horizon-azimuths {horizon_azimuths!r}: use one of {', '.join(ao.HORIZON_MODES)}")
    if horizons is not None and horizon_azimuths == "swept" and isinstance(directions, int) \
            and directions < ao.HORIZON_AZIMUTHS:
        raise UsageError(f"--horizon-azimuths swept needs --directions {ao.HORIZON_AZIMUTHS} or more")
    if isinstance(directions, bool) or not isinstance(directions, int) or not (
            ao.MIN_DIRECTIONS <= directions <= ao.MAX_DIRECTIONS):
        raise UsageError(f"--directions {directions}: use an integer from {ao.MIN_DIRECTIONS} to {ao.MAX_DIRECTIONS} "
                         f"(the paper uses {ao.DEFAULT_DIRECTIONS})")
    bits = io.resolve_bits(bits, None, out) if bits is not None else None  # refuse bad --bits before work
    if side_by_side is not None:
        io.output_format(side_by_side)
    io.check_outputs({"-o": out, "--side-by-side": side_by_side,
                      **extra_output_options(bent_normal, horizons, curvature)}, {"DEPTH": src})
    img = io.read_image(src)
    depth = maps.depth_from_image(img, channel=channel, height=height)
    warnings = seam_warnings(src, depth, img, height=height, channel=channel)
    requested_bits = bits if extra_bits is None else None
    like = types.SimpleNamespace(bits=img.bits if extra_bits is None else extra_bits)  # the extras follow it
    bits = io.resolve_bits(bits, img, out)
    size = (img.width, img.height)
    del img  # a packed 4096 x 4096 source is 256 MiB of pixels the bake no longer needs
    curv = None
    if curvature is not None:  # first: it refuses a bad radius before the sweep
        from .. import curvature as curvature_mod

        radius = curvature_mod.DEFAULT_RADIUS if curvature_radius is None else curvature_radius
        curv = curvature_mod.curvature(depth, depth_scale, radius=radius)
    result = None
    if extras:
        bake_outputs = ao.bake_ao_outputs if bake_outputs is None else bake_outputs
        result = bake_outputs(depth, depth_scale, directions=directions, filtered=filtered,
                              bent_normal=bent_normal is not None, horizons=horizons is not None,
                              horizon_azimuths=horizon_azimuths)
        occlusion = result.ao
    else:
        bake = ao.bake_ao if bake is None else bake
        occlusion = bake(depth, depth_scale, directions=directions, filtered=filtered)
    params = source_params(src, channel, height, directions=directions, filtered=bool(filtered))
    io.write_image(out, occlusion, bits=bits, metadata={
        "kind": "ao", "depth_scale": depth_scale, "params": params,
    })
    written = [os.fspath(out)]
    made, said = write_extras(result, curv, bent_normal=bent_normal, horizons=horizons, curvature=curvature,
                              green=green, depth_scale=depth_scale, params=params, bits=requested_bits, like=like,
                              radius=radius if curv is not None else None, horizon_mode=horizon_azimuths)
    written += made
    warnings += said
    if side_by_side is not None:
        from ..sheets import side_by_side as lay_out

        panels, names = [depth, occlusion], ["depth", "ao"]
        if result is not None and result.bent_normal is not None:
            panels.append(maps.encode_normal(result.bent_normal))
            names.append("bent normal (opengl)")
        if curv is not None:
            panels.append(curv)
            names.append("curvature")
        sheet = lay_out(panels)
        io.write_image(side_by_side, sheet, bits="8", metadata={
            "kind": "color", "depth_scale": depth_scale,
            "params": dict(params, sheet=" | ".join(names))})
        written.append(os.fspath(side_by_side))
    import numpy as np

    extra = {}
    if result is not None and result.bent_normal is not None:
        extra["bent_tilt_deg"] = float(np.degrees(np.arccos(np.clip(result.bent_normal[..., 2], -1, 1))).mean())
    if result is not None and result.horizons is not None:
        extra["horizon_max_deg"] = float(np.degrees(np.arcsin(result.horizons.max())))
    if curv is not None:
        extra["curvature_range"] = (float(curv.min()), float(curv.max()))
    return {**extra, "written": written, "bits": bits, "size": size,
            "depth_scale": depth_scale, "directions": directions, "filtered": bool(filtered),
            "min": float(occlusion.min()), "mean": float(occlusion.mean()), "warnings": warnings}


def _horizon_warnings(out, shape, inexact, need) -> list[str]:
    """The warning for a horizon map ``out`` of an (H, W) map whose compass diagonals ``inexact``
    could not be swept exactly (:func:`mrtool.ao.inexact_horizons`: ``need`` line offsets), or none."""
    if not inexact:
        return []
    h, w = shape
    return [f"{out}: the horizons at {', '.join(f'{a:g}' for a in inexact)} degrees of this {w} x {h} map are "
            f"each texel's nearest line's, not exact (those sloped lines pass through texel centres only every "
            f"{need} steps, and an exact sweep would take {need} sweeps each): single texels can be a few degrees "
            "off; map sides with a larger common divisor (square, 2:1, 4:3) are swept exactly"]


def write_horizons(out, hz, azimuths, *, depth_scale, params, bits=None, like=None, mode="compass"):
    """Write the (H, W, 8) horizon sines: EXR channels az000 ... az315, or RGBA NAME_0, NAME_1.
    ``mode``: the bake's horizon_azimuths; the azimuths it could not sweep exactly are recorded
    as ``params.nearest_line_deg`` and said in a warning. Returns
    (the paths written, the warnings)."""
    from .. import ao, io

    paths = io.horizon_files(out)
    params = {k: v for k, v in params.items() if k != "filtered"}  # the filter is the AO's only
    meta = {"encoding": "sin(elevation)", "azimuths_deg": [round(a, 6) for a in azimuths]}
    inexact, need = ao.inexact_horizons(hz.shape[:2], mode)
    if inexact:
        meta["nearest_line_deg"] = [round(a, 6) for a in inexact]
    warnings = _horizon_warnings(out, hz.shape[:2], inexact, need)
    written = []
    if len(paths) == 1:
        io.write_image(paths[0], hz, bits=io.resolve_bits(bits, like, paths[0]),
                       channels=[horizon_channel(a) for a in azimuths],
                       metadata={"kind": KIND_HORIZON, "depth_scale": depth_scale, "params": dict(params, **meta)})
        return paths, warnings
    for i, p in enumerate(paths):
        part = dict(params, **meta, part=i, channels_deg=[round(a) % 360 for a in azimuths[4 * i:4 * i + 4]])
        io.write_image(p, hz[:, :, 4 * i:4 * i + 4], bits=io.resolve_bits(bits, like, p),
                       metadata={"kind": KIND_HORIZON, "depth_scale": depth_scale, "params": part})
        written.append(p)
    return written, warnings


def curvature(src, out, *, depth_scale, radius=None, height=False, channel=None, bits=None) -> dict:
    """``mrtool curvature``: the curvature mask of the depth in ``src`` (0.5 = flat, convex
    brighter; :mod:`mrtool.curvature`), recording kind ``curvature``, the depth scale and radius."""
    from .. import curvature as curvature_mod
    from .. import io, maps

    depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    radius = curvature_mod.DEFAULT_RADIUS if radius is None else check_radius(radius, "--radius")
    bits = io.resolve_bits(bits, None, out) if bits is not None else None
    io.check_outputs({"-o": out}, {"DEPTH": src})
    img = io.read_image(src)
    depth = maps.depth_from_image(img, channel=channel, height=height)
    bits = io.resolve_bits(bits, img, out)
    result = curvature_mod.curvature(depth, depth_scale, radius=radius)
    params = source_params(src, channel, height, radius=float(radius))
    io.write_image(out, result, bits=bits, metadata={"kind": KIND_CURVATURE, "depth_scale": depth_scale,
                                                     "params": params})
    return {"written": [os.fspath(out)], "bits": bits, "size": (img.width, img.height), "depth_scale": depth_scale,
            "radius": float(radius), "min": float(result.min()), "max": float(result.max())}


def write_extras(result, curv, *, bent_normal, horizons, curvature, green, depth_scale, params, bits, like,
                 radius, horizon_mode="compass"):
    """Write the bent normal (from ``result``, a :class:`mrtool.ao.AOBake`, in convention
    ``green``), horizon map and curvature mask (``curv``, made at ``radius`` texels) that were
    asked for, each recording its kind, ``depth_scale`` and ``params``; pixel types: ``bits``
    (--bits) else ``like``'s where the format holds it.  Returns (the paths written, warnings: a
    horizon map whose diagonals could not be swept exactly says so)."""
    from .. import io, maps

    written, warnings = [], []
    if result is not None and bent_normal is not None:
        n = maps.convert_convention(result.bent_normal, "opengl", green)
        io.write_image(bent_normal, maps.encode_normal(n), bits=io.resolve_bits(bits, like, bent_normal),
                       metadata={"kind": KIND_BENT_NORMAL, "depth_scale": depth_scale, "normal_convention": green,
                                 "params": dict(params, filtered=False)})
        written.append(os.fspath(bent_normal))
    if result is not None and horizons is not None:
        paths, said = write_horizons(horizons, result.horizons, result.horizon_azimuths, depth_scale=depth_scale,
                                     params=params, bits=bits, like=like, mode=horizon_mode)
        written += paths
        warnings += said
    if curv is not None:
        cparams = {k: v for k, v in params.items() if k not in ("directions", "filtered")}
        io.write_image(curvature, curv, bits=io.resolve_bits(bits, like, curvature),
                       metadata={"kind": KIND_CURVATURE, "depth_scale": depth_scale,
                                 "params": dict(cparams, radius=float(radius))})
        written.append(os.fspath(curvature))
    return written, warnings


def check_extra_outputs(bent_normal, horizons, curvature, curvature_radius, green, bits,
                        radius_option="--curvature-radius"):
    """Refuse bad extra-output options before any work (usage errors, unwritable folders), so
    that no output is written when one of them would fail."""
    from .. import io, maps

    maps.check_convention(green)
    if curvature_radius is not None and curvature is None:
        raise UsageError(f"{radius_option} needs --curvature FILE")
    paths = [p for p in [bent_normal, curvature] if p is not None]
    if horizons is not None:
        problem = io.horizon_problem(horizons)
        if problem is not None:
            raise UsageError(f"--horizons {os.fspath(horizons)}: {problem}")
        paths += io.horizon_files(horizons)
    for p in paths:
        io.output_format(p)
        if bits is not None:
            io.resolve_bits(bits, None, p)
        io.check_writable(p)
    if curvature is not None and curvature_radius is not None:
        check_radius(curvature_radius, radius_option)
    return paths


def check_radius(radius, option="--radius"):
    """The curvature mask's saturating radius as a float, refused (UsageError naming ``option``)
    unless a finite number of texels > 0."""
    return check_number(radius, option, low=0.0, low_open=True, hint="texels; default 1")


@grouped_outputs
def bake_extras(src, *, depth_scale=None, bent_normal=None, horizons=None, curvature=None, green="opengl",
                directions=DEFAULT_DIRECTIONS, curvature_radius=None, height=False, channel=None, bits=None,
                image=None) -> dict:
    """The bent normal, horizon map and/or curvature of the depth in ``src`` (a grey depth map, or
    a packed relief's A channel), without writing the AO: for ``unpack`` and recipes.  depth_scale
    defaults to the one ``src`` records (required otherwise).  ``image``: ``src`` already read
    (unpack's), so that it is not read twice."""
    from .. import ao, io, maps

    if bent_normal is None and horizons is None and curvature is None:
        raise UsageError("nothing to write: give --bent-normal, --horizons or --curvature")
    if depth_scale is not None:
        depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    check_extra_outputs(bent_normal, horizons, curvature, curvature_radius, green, bits)
    io.check_outputs(extra_output_options(bent_normal, horizons, curvature), {"RELIEF": src})
    img = io.read_image(src) if image is None else image
    if depth_scale is None:
        recorded = img.metadata.get("depth_scale")
        if recorded is None:
            raise InputError(f"{img.path}: records no mrtool:depth_scale; give --depth-scale")
        depth_scale = maps.check_depth_scale(recorded, f"{img.path}: mrtool:depth_scale", error=InputError)
    depth = maps.depth_from_image(img, channel=channel, height=height)
    like = types.SimpleNamespace(bits=img.bits)
    del img
    result = None
    if bent_normal is not None:
        result = ao.bake_ao_outputs(depth, depth_scale, directions=directions, horizons=horizons is not None)
    elif horizons is not None:   # no AO is written: the horizon map's 8 sweeps alone, the same bytes
        result = ao.bake_horizons(depth, depth_scale)
    curv, radius = None, None
    if curvature is not None:
        from .. import curvature as curvature_mod

        radius = curvature_mod.DEFAULT_RADIUS if curvature_radius is None else curvature_radius
        curv = curvature_mod.curvature(depth, depth_scale, radius=radius)
    params = source_params(src, channel, height, directions=directions)
    written, warnings = write_extras(result, curv, bent_normal=bent_normal, horizons=horizons, curvature=curvature,
                                     green=green, depth_scale=depth_scale, params=params, bits=bits, like=like,
                                     radius=radius)
    return {"written": written, "read": [os.fspath(src)], "depth_scale": depth_scale, "warnings": warnings}


def _rescale_factor(img, scale, depth_scale):
    """rescale-ao's factor K and the depth scale the result records: K as given, or the new
    ``depth_scale`` over the one ``img`` records (an InputError naming the file when it records
    none); the new depth scale is None when the file records none."""
    from .. import maps

    old = img.metadata.get("depth_scale")
    if depth_scale is not None:
        if old is None:
            raise InputError(f"{img.path}: records no mrtool:depth_scale, so --depth-scale cannot tell the "
                             "factor; give --scale K (new depth scale / baked depth scale) instead")
        old = maps.check_depth_scale(old, f"{img.path}: records mrtool:depth_scale", error=InputError)
        scale = depth_scale / old
        return scale, float(depth_scale)   # recorded as asked (old x (new / old) drifts: 0.0999...)
    if not isinstance(old, (int, float)):
        return scale, None
    new = float(f"{old * scale:.15g}")   # 0.1 x 7 is 0.7000000000000001 in binary; 15 digits say 0.7
    maps.check_depth_scale(new, f"--scale {scale:g} gives the new depth scale {old:g} x K =")
    return scale, new


def _rescaled_metadata(img, kind, scale, new_depth_scale) -> dict:
    """mrtool metadata of a rescaled map: ``img``'s parameters plus ``rescaled_by``, and the new
    depth scale when known."""
    meta = {"kind": kind, "params": {**(img.metadata.get("params") or {}), "rescaled_by": scale}}
    if new_depth_scale is not None:
        meta["depth_scale"] = new_depth_scale
    return meta


def rescale_output_problem(src, out, metadata=None, nchannels=None) -> str | None:
    """Why ``out`` cannot hold ``src`` rescaled (a usage error's message), or None: an 8-channel
    horizon map needs an EXR, a horizon map's alpha rules out JPEG. From the header alone when the
    file is not given read (``metadata``, ``nchannels``), so that a batch refuses before it writes."""
    from .. import io

    if metadata is None:
        header = io.read_header(src)
        metadata, nchannels = header["metadata"], len(header["channels"])
    if metadata.get("kind") != KIND_HORIZON:
        return None
    fmt, _ = io.output_format(out)
    if nchannels > 4 and fmt != "openexr":
        return (f"-o {os.fspath(out)}: {os.fspath(src)} holds {nchannels} horizon channels; write an .exr "
                "(PNG and TIFF hold 4: bake-ao --horizons NAME.png writes two files)")
    if fmt == "jpeg":
        return f"-o {os.fspath(out)}: JPEG holds no alpha channel; write .png, .tif or .exr"
    return None


def _rescale_horizon_file(img, out, *, scale, depth_scale, bits) -> dict:
    """rescale-ao's horizon-map case: every channel through mrtool.ao.rescale_horizons."""
    from .. import ao, io, maps

    encoding = (img.metadata.get("params") or {}).get("encoding")
    if encoding != "sin(elevation)":
        raise InputError(f"{img.path}: a horizon map recording encoding {encoding!r}; rescale-ao knows "
                         "'sin(elevation)' only")
    px = img.pixels
    io.check_finite(px, img.path)
    maps.check_unit_range(px, img.path, "horizon", "sin(elevation)")
    problem = rescale_output_problem(img.path, out, img.metadata, px.shape[2])
    if problem:
        raise UsageError(problem)
    scale, new = _rescale_factor(img, scale, depth_scale)
    bits = io.resolve_bits(bits, img, out)
    result = ao.rescale_horizons(px, scale)
    meta = _rescaled_metadata(img, KIND_HORIZON, scale, new)
    io.write_image(out, result, bits=bits, channels=img.channels, metadata=meta)
    return {"written": [os.fspath(out)], "bits": bits, "scale": scale, "depth_scale": new, "kind": KIND_HORIZON,
            "min": float(result.min()), "mean": float(result.mean())}


@grouped_outputs
def rescale_ao(src, out, *, scale=None, depth_scale=None, bits=None) -> dict:
    """Apply Eq. 6 to the AO map ``src``: by ``scale`` = K, or to the new ``depth_scale`` (the file
    must then record the depth scale it was baked at).  A horizon map (kind ``horizon``: the EXR,
    or one of the files NAME_0, NAME_1) is rescaled exactly instead, tan(e) -> K tan(e)
    (:func:`mrtool.ao.rescale_horizons`), every channel, into a file of the same layout."""
    from .. import ao, io, maps

    if (scale is None) == (depth_scale is None):
        raise UsageError("rescale-ao: give exactly one of --scale K or --depth-scale S_NEW")
    if scale is not None:
        # K = 0 would record a depth scale of 0, which no command reads back (a flat relief has no AO to
        # rescale: bake it flat)
        scale = check_number(scale, "--scale", low=0.0, low_open=True, hint="K = new depth scale / baked depth scale")
    else:
        depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    if bits is not None:
        io.resolve_bits(bits, None, out)
    io.check_outputs({"-o": out}, {"AO": src})
    img = io.read_image(src)
    kind = img.metadata.get("kind")
    if kind == KIND_BENT_NORMAL:
        raise InputError(f"{img.path}: is a bent normal map; Eq. 6 has no counterpart for bent normals "
                         "(their direction depends on which horizons rise, docs/ao.md): re-bake it with "
                         "bake-ao --bent-normal at the new depth scale")
    if kind == KIND_HORIZON:
        return _rescale_horizon_file(img, out, scale=scale, depth_scale=depth_scale, bits=bits)
    maps.check_kind(img, (maps.KIND_AO,), "an AO map (or a horizon map)")
    if img.pixels.shape[2] == 1:
        plane = img.pixels[:, :, 0]
    elif img.pixels.shape[2] == 2 and img.channels[1] == "A":
        plane = img.pixels[:, :, 0]
    else:
        raise InputError(f"{img.path}: {img.pixels.shape[2]} channels ({', '.join(img.channels)}); "
                         "an AO map is grey (one channel)")
    io.check_finite(plane, img.path)
    maps.check_unit_range(plane, img.path, "AO", "AO (visibility)")
    scale, new = _rescale_factor(img, scale, depth_scale)
    bits = io.resolve_bits(bits, img, out)
    result = ao.rescale_ao(plane, scale)
    meta = _rescaled_metadata(img, "ao", scale, new)
    io.write_image(out, result, bits=bits, metadata=meta)
    return {"written": [os.fspath(out)], "bits": bits, "scale": scale, "depth_scale": new,
            "min": float(result.min()), "mean": float(result.mean())}
