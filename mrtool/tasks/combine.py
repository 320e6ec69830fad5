"""File-level jobs for ``mrtool pack``, ``mrtool combine`` and ``mrtool unpack`` (issue 4).

Each reads with ``mrtool.io``, calls one library function (``mrtool.combine`` / ``mrtool.maps``)
and writes with ``mrtool.io``; the CLI and the pipeline call these same functions, so a recipe
build and a hand-typed command give byte-identical files.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types

from mrtool.errors import InputError, UsageError
from mrtool.io import grouped_outputs

#: An 8-bit depth level taller than this many texels (S W / 255) draws a warning: the bench measures
#: 1.8 degrees mean error in normals made from such a depth at 0.145 texels (docs/combine.md).
BANDING_WARN_TEXELS = 0.1
#: Leading hex digits of a layer's SHA-256 kept in metadata: 64 bits, enough to tell files apart.
HASH_DIGITS = 16


def content_hash(image) -> str:
    """SHA-256 (first HASH_DIGITS hex digits) of the file an image was read from."""
    from mrtool import io

    return io.image_bytes_digest(image.path)[:HASH_DIGITS]


def _banding_warning(bits: str, depth_scale: float, width: int) -> list[str]:
    """A warning when an 8-bit depth channel would band the relief visibly."""
    step = depth_scale * width / 255
    if bits != "8" or step <= BANDING_WARN_TEXELS:
        return []
    return [f"8-bit depth: one level is {step:.2f} texels of relief (depth scale {depth_scale:g} x "
            f"{width} texels / 255), which bands; use --bits 16 (docs/combine.md)"]


def _ao_from_image(img):
    """AO (H, W) from a grey AO map, an RGB(A) one (R), or a packed relief (B)."""
    import numpy as np

    from mrtool import maps

    kind = maps.check_kind(img, maps.AO_KINDS, "an AO map (or a packed relief texture, whose B it reads)")
    px = img.pixels
    if kind in maps.RELIEF_KINDS and px.shape[2] >= 3:
        a = px[:, :, 2]
    else:
        a = px[:, :, 0]
    maps.check_unit_range(a, img.path, "AO", "AO (visibility)")
    return np.asarray(a, np.float32)


@grouped_outputs
def pack(out, *, normal, depth, ao=None, bake_ao=False, depth_scale, height=False,
         green=None, bits=None, sheet=None, channel=None, bent_normal=None, horizons=None,
         curvature=None, bent_normal_green="opengl", ao_rescale=False, warn_no_ao=True) -> dict:
    """Pack a normal map, a depth (or height) map and an AO map into one RGBA relief texture.

    ``ao_rescale``: an ``ao`` file that records another depth scale than ``depth_scale`` is brought to
    it by the paper's Eq. 6 (as ``mrtool rescale-ao`` would) instead of a warning. ``warn_no_ao``
    False: a relief without AO was asked for (a recipe's ``ao = "none"``), so it draws no warning.

    ``normal`` None: the depth's own normals (``mrtool.maps.normals_from_depth`` at ``depth_scale``,
    the same as ``mrtool normals`` writes). ``green`` is the input normal map's convention, None: the
    one it records, else OpenGL (:func:`mrtool.maps.input_convention`; the packed file is always
    OpenGL, recorded in its metadata). Without ``ao`` and ``bake_ao`` the AO is 1 everywhere and a warning says so.
    ``channel``: the channel of the depth file that holds depth (default: grey, or A of a 4-channel
    file). ``sheet``: also write a contact sheet PNG (normal | AO | height | shaded).

    Issue 17: ``bent_normal`` (in convention ``bent_normal_green``), ``horizons`` and ``curvature``
    are files to write beside the relief, baked from the depth at ``depth_scale`` (as bake-ao's
    options of those names; 50 directions); with ``bake_ao`` the AO in B comes out of the same sweep
    (the same bytes as without them). The packed RGBA holds none of them (docs/conventions.md).
    Returns {"out", "size", "depth_scale", "ao", "bits", "warnings", "read", "written"}.
    """
    from mrtool import io, maps

    from .ao import check_extra_outputs, extra_output_options

    s = maps.check_depth_scale(depth_scale, "--depth-scale")
    if green is not None:
        maps.check_convention(green)
    if ao is not None and bake_ao:
        raise UsageError("give either --ao FILE or --bake-ao, not both")
    sweep = bent_normal is not None or horizons is not None
    if sweep or curvature is not None:
        check_extra_outputs(bent_normal, horizons, curvature, None, maps.check_convention(bent_normal_green,
                                                                                        "--bent-normal-green"), bits)
    io.check_outputs({"-o": out, "--contact-sheet": sheet, **extra_output_options(bent_normal, horizons, curvature)},
                     {"--normal": normal, "--depth": depth, "--ao": ao})
    io.check_relief_output(out, "-o")
    read = io.read_once()   # --normal and --depth may be one file (the height in a normal map's alpha)
    nimg = read(normal) if normal is not None else None
    dimg = read(depth)
    if nimg is not None:
        io.check_finite(nimg.pixels, nimg.path)
    io.check_finite(dimg.pixels, dimg.path)
    d = maps.depth_from_image(dimg, channel=channel, height=height)
    warnings = []
    if nimg is not None:
        n, green, mismatch = maps.normals_from_image(nimg, green)
        warnings += [mismatch] if mismatch else []
    else:
        n = maps.normals_from_depth(d, s)
    if d.shape != n.shape[:2]:
        raise InputError(
            f"{depth} is {d.shape[1]}x{d.shape[0]} but {normal} is {n.shape[1]}x{n.shape[0]}: a relief "
            "texture packs maps of one size (resample one first, or use mrtool combine to mix sizes)"
        )
    maps.check_unit_range(d, depth, "depth", "depth (0 = top, 1 = deepest)")
    if bake_ao or sweep:   # the AO or the extras come from toroidal horizons of this depth
        from .ao import seam_warnings

        warnings += seam_warnings(depth, d, dimg, height=height, channel=channel)
    result = None
    params = {
        "normal": ({"file": os.path.basename(str(normal)), "hash": content_hash(nimg), "green": green}
                   if nimg is not None else {"from_depth": True}),
        "depth": {"file": os.path.basename(str(depth)), "hash": content_hash(dimg), "height": bool(height),
                  "channel": channel},
    }
    if ao is not None:
        aimg = read(ao)
        io.check_finite(aimg.pixels, aimg.path)
        a = _ao_from_image(aimg)
        if a.shape != d.shape:
            raise InputError(
                f"{ao} is {a.shape[1]}x{a.shape[0]} but {depth} is {d.shape[1]}x{d.shape[0]}: "
                "the AO map must match the depth map's size"
            )
        ao_src = "file"
        params["ao"] = {"file": os.path.basename(str(ao)), "hash": content_hash(aimg)}
        baked_at = aimg.metadata.get("depth_scale")
        if ao_rescale and baked_at is None:   # as rescale-ao refuses it: no scale to start Eq. 6 from
            raise InputError(f"{aimg.path}: records no mrtool:depth_scale, so --ao-rescale cannot tell the depth "
                             "scale it was baked at (Eq. 6 needs it); drop --ao-rescale if it was baked at "
                             f"{s:g}, or use --bake-ao")
        if baked_at is not None and not math.isclose(float(baked_at), s, rel_tol=1e-6):
            if ao_rescale:   # Eq. 6, K = new / baked depth scale
                from mrtool import ao as ao_lib

                a = ao_lib.rescale_ao(a, s / float(baked_at))
                params["ao"]["rescaled_from"] = float(baked_at)
            else:
                warnings.append(
                    f"{ao} was baked at depth scale {float(baked_at):g}, packed at {s:g}: rescale it "
                    f"first (mrtool rescale-ao --depth-scale {s:g}), pass --ao-rescale, or use --bake-ao"
                )
    elif bake_ao:
        import numpy as np

        from mrtool import ao as ao_lib

        if sweep:  # one sweep: the AO (same bytes as bake_ao) and the extras
            result = ao_lib.bake_ao_outputs(d, s, bent_normal=bent_normal is not None, horizons=horizons is not None)
            a = result.ao
        else:
            a = np.asarray(ao_lib.bake_ao(d, s), np.float32)
        ao_src = "baked"
        params["ao"] = {"baked": True, "directions": ao_lib.DEFAULT_DIRECTIONS, "filtered": True}
    else:
        import numpy as np

        a = np.ones(d.shape, np.float32)
        ao_src = "none"
        params["ao"] = None
        if warn_no_ao:
            warnings.append("no --ao and no --bake-ao: AO set to 1 (unoccluded) everywhere")
    if sweep and result is None:  # the AO came from a file (or is 1): the extras' own sweep
        from mrtool import ao as ao_lib

        if bent_normal is None:   # the horizon map alone: its 8 sweeps, the same bytes
            result = ao_lib.bake_horizons(d, s)
        else:
            result = ao_lib.bake_ao_outputs(d, s, horizons=horizons is not None)
    curv = radius = None
    if curvature is not None:
        from mrtool import curvature as curvature_mod

        radius = curvature_mod.DEFAULT_RADIUS
        curv = curvature_mod.curvature(d, s, radius=radius)
    rgba = maps.pack_relief(n, a, d)
    requested_bits = bits
    bits = io.resolve_bits(bits, nimg if nimg is not None else dimg, out)
    warnings += _banding_warning(bits, s, d.shape[1])
    meta = {"kind": "relief", "depth_scale": s, "normal_convention": "opengl",
            "params": {"command": "pack", **params}}
    io.write_image(out, rgba, bits=bits, channels=("R", "G", "B", "A"), metadata=meta)
    written = [str(out)]
    if sheet is not None:
        _write_sheet(sheet, n, a, d, meta)
        written.append(str(sheet))
    if result is not None or curv is not None:
        from .ao import DEFAULT_DIRECTIONS, source_params, write_extras

        xparams = source_params(depth, channel, height, directions=DEFAULT_DIRECTIONS)
        made, said = write_extras(result, curv, bent_normal=bent_normal, horizons=horizons, curvature=curvature,
                                  green=bent_normal_green, depth_scale=s, params=xparams, bits=requested_bits,
                                  like=types.SimpleNamespace(bits=bits), radius=radius)
        written += made
        warnings += said
    return {"out": str(out), "size": [d.shape[1], d.shape[0]], "depth_scale": s, "ao": ao_src,
            "bits": bits, "warnings": warnings,
            "read": [str(p) for p in (normal, depth, ao) if p is not None],
            "written": written}


def _write_sheet(path, normal, ao, depth, meta) -> None:
    """Contact sheet of a relief texture's channels, 8-bit (it is for looking at)."""
    from mrtool import io
    from mrtool.combine import contact_sheet

    params = {"sheet": "normal | AO | height | shaded", "of": meta["params"]}
    io.write_image(path, contact_sheet(normal, ao, depth), bits=io.resolve_bits(None, None, path, default="8"),
                   channels=("R", "G", "B"), metadata={"kind": "color", "params": params})


def parse_size(size):
    """(H, W) from "WxH", "N", N, (W, H) or None (``mrtool.errors.parse_size``). UsageError otherwise."""
    from mrtool import io
    from mrtool.combine import MAX_SIDE
    from mrtool.errors import parse_size as parse

    if size is None:
        return None
    w, h = parse(size, "--size", max_side=MAX_SIDE)
    io.check_readable_size(w, h, "--size")   # a result that no command (this one included) would read back
    return h, w


def _read_layer(spec):
    """Read one packed relief layer (never called for a layer whose weights are both zero)."""
    from mrtool import io, maps
    from mrtool.layers import Layer

    img = io.read_image(spec.path)
    maps.check_relief_image(img, "a layer", ". Make one with mrtool pack")
    scale = img.metadata.get("depth_scale")
    if scale is None:
        raise InputError(
            f"{spec.path}: records no depth scale (mrtool:depth_scale), so its relief has no size; "
            "pack it with mrtool pack --depth-scale S"
        )
    io.check_finite(img.pixels, img.path)
    normal, ao, depth = maps.relief_from_image(img)
    layer = Layer(normal=normal, ao=ao, depth=depth, depth_scale=float(scale), wn=spec.wn,
                  wd=spec.wd, tile=spec.tile, name=spec.path)
    # what the result records of the file, without its pixels (the layer holds copies of them:
    # keeping the RGBA too cost 4 floats per texel per layer through the whole combination)
    return types.SimpleNamespace(path=img.path, bits=img.bits, size=[img.width, img.height]), layer


@grouped_outputs
def combine(layers, out, *, size=None, ao="multiply", normals="weighted", allow_seams=False,
            bits=None, ao_rescale=False, sheet=None) -> dict:
    """Bake a meta-relief texture from LAYER specs ``PATH[:wn=W,wd=W,tile=T]`` (Eqs. 1 and 2).

    size: "WxH" or (W, H); default the first layer's (the first one read: a layer whose weights
    are both zero is never read). ao: multiply | min | rebake; normals: weighted | derivative |
    from-depth; ao_rescale: Eq. 6 on each layer's AO first. Everything is validated before any
    file is read. Returns {"out", "size", "depth_scale", "layers", "ao", "normals", "seamless",
    "bits", "warnings", "read" (the layer files read), "written"}.
    """
    from mrtool import combine as lib
    from mrtool import io, maps
    from mrtool.layers import parse_layer_spec

    specs = [parse_layer_spec(text) for text in layers]
    if ao not in lib.AO_MODES:
        raise UsageError(f"--ao must be one of {', '.join(lib.AO_MODES)}, got {ao!r}")
    if normals not in lib.NORMAL_MODES:
        raise UsageError(f"--normals must be one of {', '.join(lib.NORMAL_MODES)}, got {normals!r}")
    shape = parse_size(size)   # (H, W) or None
    if shape is not None:
        io.note_result_size(shape[1], shape[0], len(maps.RELIEF_CHANNELS), "--size")
    lib.check_weights(specs, normals)
    used = [sp for sp in specs if sp.wn > 0 or sp.wd > 0]
    lib.check_seams(used, allow_seams)
    io.check_outputs({"-o": out, "--contact-sheet": sheet},
                     {f"LAYER {i + 1}": sp.path for i, sp in enumerate(used)})
    io.check_relief_output(out, "-o")
    read, by_path = [], {}
    for sp in used:   # a file used as several layers (at other tile factors) is read once
        key = os.path.realpath(sp.path)   # as io.read_once: ./r.png and r.png are one file
        if key not in by_path:
            by_path[key] = _read_layer(sp)
        info, ly = by_path[key]
        read.append((info, dataclasses.replace(ly, wn=sp.wn, wd=sp.wd, tile=sp.tile)))
    result = lib.combine([ly for _, ly in read], shape, ao=ao, normals=normals,
                         ao_rescale=ao_rescale, allow_seams=allow_seams)
    rgba = maps.pack_relief(result.normal, result.ao, result.depth)
    layer_meta = [
        {"file": os.path.basename(sp.path), "hash": content_hash(img), "wn": sp.wn, "wd": sp.wd,
         "tile": sp.tile, "depth_scale": ly.depth_scale, "size": img.size}
        for sp, (img, ly) in zip(used, read, strict=True)
    ]
    skipped = [os.path.basename(sp.path) for sp in specs if not (sp.wn > 0 or sp.wd > 0)]
    params = {"command": "combine", "layers": layer_meta, "skipped": skipped, "ao": ao,
              "ao_rescale": bool(ao_rescale), "normals": normals, "size": result.info["size"],
              "allow_seams": bool(allow_seams), "seamless": result.info["seamless"],
              "depth_scale": result.depth_scale}
    meta = {"kind": "meta-relief", "depth_scale": result.depth_scale, "normal_convention": "opengl",
            "params": params}
    bits = io.resolve_bits(bits, read[0][0], out)
    warnings = _banding_warning(bits, result.depth_scale, result.info["size"][0])
    io.write_image(out, rgba, bits=bits, channels=("R", "G", "B", "A"), metadata=meta)
    if sheet is not None:
        _write_sheet(sheet, result.normal, result.ao, result.depth, meta)
    return {"out": str(out), "size": result.info["size"], "depth_scale": result.depth_scale,
            "layers": len(used), "skipped": skipped, "ao": ao, "ao_rescale": bool(ao_rescale),
            "normals": normals, "seamless": result.info["seamless"], "bits": bits, "warnings": warnings,
            "read": [sp.path for sp in used], "written": [str(out)] + ([str(sheet)] if sheet else [])}


@grouped_outputs
def unpack(src, *, normal=None, depth=None, ao=None, green="opengl", height=False, bits=None,
           bent_normal=None, horizons=None, curvature=None) -> dict:
    """Write a relief texture's maps as separate files for engines.

    normal: encoded RGB normal map in the ``green`` convention (directx for Unreal, opengl for
    Blender, Unity, Godot); depth: grey depth map, or height (white = high) with ``height``;
    ao: grey AO map. bent_normal, horizons, curvature (issue 17): baked from the texture's depth at
    the depth scale it records (:func:`mrtool.tasks.ao.bake_extras`; a packed texture holds no
    bent normal). At least one output is needed. Returns {"src", "read", "written", "bits", "warnings"}.
    """
    import numpy as np

    from mrtool import io, maps

    maps.check_convention(green)
    outs = [p for p in (normal, depth, ao) if p is not None]
    extras = [p for p in (bent_normal, horizons, curvature) if p is not None]
    if not outs and not extras:
        raise UsageError("unpack writes nothing: give at least one of --normal, --depth, --ao, --bent-normal, "
                         "--horizons, --curvature")
    from .ao import extra_output_options

    io.check_outputs({"--normal": normal, "--depth": depth, "--ao": ao,
                      **extra_output_options(bent_normal, horizons, curvature)}, {"RELIEF": src})
    if extras:
        from .ao import check_extra_outputs

        check_extra_outputs(bent_normal, horizons, curvature, None, green, bits)
    img = io.read_image(src)
    maps.check_relief_image(img, "unpack")
    io.check_finite(img.pixels, img.path)
    if extras and not img.metadata.get("depth_scale"):
        raise InputError(f"{img.path}: records no mrtool:depth_scale, which --bent-normal, --horizons and "
                         "--curvature need; use bake-ao on its depth with --depth-scale S instead")
    n, a, d = maps.relief_from_image(img, normals=normal is not None)
    bits_for = {p: io.resolve_bits(bits, img, p) for p in outs}
    warnings = []
    recorded = img.metadata.get("params") or {}
    if ao is not None and isinstance(recorded, dict) and "ao" in recorded and recorded["ao"] is None \
            and float(a.min()) == 1.0:   # pack without --ao or --bake-ao: its B is 1, not an AO
        warnings.append(f"{img.path} was packed without AO (B is 1 everywhere): {ao} is 1 everywhere; bake one "
                        "with bake-ao on its depth (or unpack --depth and bake that)")
    base = {"depth_scale": img.metadata.get("depth_scale")} if img.metadata.get("depth_scale") else {}
    params = {"command": "unpack", "src": os.path.basename(str(src)), "hash": content_hash(img)}
    written = []
    if normal is not None:
        enc = maps.encode_normal(maps.convert_convention(n, "opengl", green))
        io.write_image(normal, np.asarray(enc, np.float32), bits=bits_for[normal], channels=("R", "G", "B"),
                       metadata={"kind": "normal", "normal_convention": green, **base,
                                 "params": {**params, "green": green}})
        written.append(str(normal))
    if depth is not None:
        plane = maps.depth_to_height(d) if height else d
        io.write_image(depth, np.asarray(plane, np.float32)[:, :, None], bits=bits_for[depth], channels=("Y",),
                       metadata={"kind": "height" if height else "depth", **base,
                                 "params": {**params, "height": bool(height)}})
        written.append(str(depth))
    if ao is not None:
        io.write_image(ao, np.asarray(a, np.float32)[:, :, None], bits=bits_for[ao], channels=("Y",),
                       metadata={"kind": "ao", **base, "params": params})
        written.append(str(ao))
    if extras:
        from .ao import bake_extras

        made = bake_extras(src, bent_normal=bent_normal, horizons=horizons, curvature=curvature, green=green,
                           bits=bits, image=img)
        written += made["written"]
    return {"src": str(src), "read": [str(src)], "written": written, "bits": sorted(set(bits_for.values())),
            "warnings": warnings + (made["warnings"] if extras else [])}
