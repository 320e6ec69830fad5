"""mrtool's command line: the only module that imports click.

Each command parses its options, calls one task function (``mrtool.tasks``) and prints a short result.
Heavy modules (numpy, numba, OpenImageIO) are imported inside command bodies, so ``mrtool --help``
and ``mrtool --version`` stay instant (guarded by tests/test_startup.py).

Errors: library exceptions (``mrtool.errors``) become one line on stderr, ``mrtool: error: ...``, and
their exit code (2 for a bad option value, 1 for failed work); click's own usage errors exit 2. No
traceback unless ``--debug``. SIGTERM is turned into an orderly exit so that atomic writes clean up.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys

import click

from . import __version__
from .errors import MrtoolError, UsageError

_DEBUG = False

BITS_CHOICES = ("8", "16", "half", "float")


def bits_option(f):
    return click.option(
        "--bits", type=click.Choice(BITS_CHOICES), default=None,
        help="Pixel type of the output: 8 or 16 (PNG, TIFF), half (EXR), float (TIFF, EXR). "
             "Default: the input's, or the nearest the output format holds.",
    )(f)


def green_option(f):
    return click.option(
        "--green", type=click.Choice(("opengl", "directx")), default="opengl", show_default=True,
        help="Normal map green channel: opengl = Y+ (Blender, Godot, Unity), directx = Y- (Unreal).",
    )(f)


def output_option(f):
    return click.option("-o", "--output", "output", required=True, metavar="FILE",
                        help="Output file; its extension chooses the format (.png .tif .exr).")(f)


def scheduler_option(f):
    """--scheduler ADDRESS (issue 8): run on a Dask cluster; MRTOOL_SCHEDULER is the default."""
    return click.option(
        "--scheduler", default=None, metavar="ADDRESS",
        help="Run on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT, HOST[:PORT] "
             "or a scheduler file; default: $MRTOOL_SCHEDULER; 'none': run here). Needs "
             "mrtool[farm]; see docs/farm.md.",
    )(f)


def _say(message: str) -> None:
    click.echo(message, err=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, "--version", prog_name="mrtool", message="%(prog)s %(version)s")
@click.option("--threads", type=click.IntRange(min=1), default=None, metavar="N",
              help="Threads to use (default: $MRTOOL_THREADS, else 1 under make -j, else all cores).")
@click.option("--debug", is_flag=True, help="Show Python tracebacks on errors.")
def cli(threads, debug):
    """Bake relief and meta-relief textures (Limberger, Schetinger and Oliveira 2015).

    Maps follow docs/conventions.md: depth 0 = top, 1 = deepest; OpenGL (Y+) normals unless
    --green directx; packed textures hold RG = normal XY, B = AO, A = depth.
    """
    global _DEBUG
    _DEBUG = debug
    from . import threads as thread_rule

    try:
        thread_rule.configure(threads)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


# ----------------------------------------------------------------------------------------------
# info


def _fmt(x: float) -> str:
    if isinstance(x, float) and (math.isnan(x) or math.isinf(x)):
        return str(x)
    return f"{x:.6g}"


def _print_info(d: dict) -> None:
    click.echo(f"{d['path']}: {d['width']}x{d['height']}, {len(d['channels'])} channel"
               f"{'s' if len(d['channels']) != 1 else ''} ({', '.join(d['channels'])}), {d['pixel_type']}"
               f", colour space {d['colorspace'] or '(none)'}")
    click.echo(f"  looks like: {d['kind']}")
    for s in d["stats"]:
        click.echo(f"  {s['channel']:>6}: min {_fmt(s['min'])}  max {_fmt(s['max'])}  mean {_fmt(s['mean'])}"
                   + (f"  NaN {s['nan']}" if s["nan"] else "") + (f"  Inf {s['inf']}" if s["inf"] else ""))
    click.echo(f"  NaN: {d['nan']}  Inf: {d['inf']}")
    seam = d["seam"]
    click.echo(f"  tiles: {'yes' if seam['tiles'] else 'no'} (seam score {_fmt(seam['score'])}: "
               f"border jump / interior jump, s {_fmt(seam['horizontal'])}, t {_fmt(seam['vertical'])})")
    if d["quantisation_error"]:
        click.echo(f"  quantisation error: up to {_fmt(d['quantisation_error'])} per value ({d['pixel_type']})")
    dq = d.get("depth_quantisation")
    if dq:
        line = f"  depth quantisation: {dq['levels_used']} levels used"
        if "step" in dq:
            line += (f"; one level = {_fmt(dq['step'])} tile widths = {_fmt(dq['step_texels'])} texels"
                     + (" (bands: consider --bits 16, docs/combine.md)" if dq["step_texels"] > 0.1 else ""))
        click.echo(line)
    if "against" in d:
        a = d["against"]
        green = {"opengl": "opengl (Y+)", "directx": "directx (Y-)"}.get(a["green"], "unknown (slopes do not correlate)")
        click.echo(f"  against {a['depth']}: green {green}; slope correlation x {a['x_correlation']:.3f}, "
                   f"y {a['y_correlation']:.3f}")
        if a["depth_inverted"]:
            click.echo("    the depth map rises where the normals say it falls: it is a height map (white = high)")
        click.echo(f"    best depth scale {_fmt(a['depth_scale'])}: mean angle {a['mean_angle_deg']:.2f} deg, "
                   f"median {a['median_angle_deg']:.2f}, within 5 deg {100 * a['within_5deg']:.1f}%, "
                   f"within 10 deg {100 * a['within_10deg']:.1f}% (a flat map: {a['flat_mean_angle_deg']:.2f} deg)")
    if d["metadata"]:
        for key, value in d["metadata"].items():
            shown = json.dumps(value, sort_keys=True) if isinstance(value, dict) else value
            click.echo(f"  mrtool:{key} = {shown}")
    else:
        click.echo("  mrtool metadata: none")


@cli.command()
@click.argument("files", nargs=-1, required=True, metavar="FILE...")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON list instead of text.")
@click.option("--against", metavar="DEPTH", default=None,
              help="Compare each FILE (a normal map) with this depth or height map: green convention "
                   "(Y+ / Y-) and agreement.")
def info(files, as_json, against):
    """Describe image files: size, channels, pixel type, statistics, NaN/Inf, seams, metadata."""
    from .tasks import info as task

    results = task.info(files, as_json=as_json, against=against)
    if as_json:
        click.echo(json.dumps(_json_safe(results), indent=2, sort_keys=True, allow_nan=False))
    else:
        for d in results:
            _print_info(d)


def _json_safe(value):
    """NaN and infinities (an all-NaN channel's mean, an infinite seam score) become null: valid JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (str, int, bool)) or value is None:
        return value
    return str(value)


# ----------------------------------------------------------------------------------------------
# synth


@cli.command()
@click.argument("kind", type=click.Choice(("flat", "sine", "bricks", "pits", "grooves", "weave", "noise")))
@output_option
@click.option("--size", type=click.IntRange(1, 16384), default=256, show_default=True, help="Width and height in texels.")
@click.option("--seed", type=int, default=0, show_default=True, help="Random seed (noise).")
@bits_option
def synth(kind, output, size, seed, bits):
    """Write a tileable synthetic depth map with exactly known depth."""
    from .tasks import synth as task

    r = task.synth(kind, output, size=size, seed=seed, bits=bits)
    _say(f"wrote {output} ({kind}, {size}x{size}, {r['bits']}-bit depth)")


# ----------------------------------------------------------------------------------------------
# bench


def _bench_names():
    from . import bench

    return bench.names()


@cli.command()
@click.argument("names", nargs=-1, metavar="[NAME]...")
@click.option("--quick", is_flag=True, help="Smaller inputs and fewer repeats (a smoke test).")
@click.option("--write", is_flag=True, help="Also update the benchmark's section in the --doc file.")
@click.option("--doc", default="docs/benchmarks.md", show_default=True, help="Markdown file --write updates.")
def bench(names, quick, write, doc):
    """Benchmarks: time and error against a reference. NAME: one of the modules in mrtool/bench
    (default: all)."""
    from . import bench as benchmarks

    known = _bench_names()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UsageError(f"bench {', '.join(unknown)}: unknown; available: {', '.join(known)}")
    for name in names or known:
        _say(f"mrtool bench {name} ...")
        # figures go beside the doc only when its sections are written
        figures = os.path.join(os.path.dirname(os.path.abspath(doc)), "bench") if write else None
        section = benchmarks.run(name, quick=quick, figures=figures)
        click.echo(section)
        if write:
            benchmarks.write_section(doc, name, section)
            _say(f"updated {doc} ({name})")


# --- ao (issue 3) ---


@cli.command("bake-ao")
@click.argument("depth", metavar="DEPTH")
@output_option
@click.option("--depth-scale", type=float, required=True, metavar="S",
              help="Physical depth of d = 1 in tile widths (typically 0.02 to 0.2).")
@click.option("--directions", type=int, default=50, show_default=True, metavar="N",
              help="Azimuths of the horizon polygon (the paper: 50, 7.2 degrees apart).")
@click.option("--no-filter", "no_filter", is_flag=True,
              help="Skip the low-pass filter (3x3 binomial, applied only where AO < 1).")
@click.option("--height", is_flag=True, help="DEPTH is a height map (white = high).")
@click.option("--channel", default=None, metavar="NAME", help="Read depth from this channel.")
@bits_option
@click.option("--side-by-side", "side_by_side", default=None, metavar="FILE",
              help="Also write an 8-bit picture of depth (black = top) | AO, for looking at.")
@scheduler_option
def bake_ao(depth, output, depth_scale, directions, no_filter, height, channel, bits, side_by_side,
            scheduler):
    """Bake texture-space ambient occlusion (paper Section IV) from a depth map.

    DEPTH is a grey depth map, a packed relief texture (its A channel) or, with --height, a height
    map. The output is a grey AO map (1 = open sky) recording the depth scale, the direction count
    and whether it was filtered. Horizons are exact over the whole tiling.
    """
    import time

    from .farm.scheduler import resolve
    from .tasks import ao as task

    t0 = time.perf_counter()
    r = task.bake_ao(depth, output, depth_scale=depth_scale, directions=directions,
                     filtered=not no_filter, height=height, channel=channel, bits=bits,
                     side_by_side=side_by_side, scheduler=resolve(scheduler))
    w, h = r["size"]
    _say(f"wrote {output} (AO {w}x{h}, depth scale {r['depth_scale']:g}, {r['directions']} directions, "
         f"{'filtered' if r['filtered'] else 'unfiltered'}, {_bits_word(r['bits'])}; min {r['min']:.3f}, "
         f"mean {r['mean']:.3f}; {time.perf_counter() - t0:.2f} s)"
         + (f"; and {side_by_side} (depth | AO)" if side_by_side else ""))


@cli.command("rescale-ao")
@click.argument("ao_map", metavar="AO")
@output_option
@click.option("--scale", type=float, default=None, metavar="K",
              help="Depth scaled by K = new depth scale / baked depth scale.")
@click.option("--depth-scale", type=float, default=None, metavar="S_NEW",
              help="The new depth scale (the AO file must record the one it was baked at).")
@bits_option
def rescale_ao(ao_map, output, scale, depth_scale, bits):
    """Update an AO map for a new relief depth with the paper's Eq. 6:
    AO' = AO / (K^2 (1 - AO) + AO)."""
    from .tasks import ao as task

    r = task.rescale_ao(ao_map, output, scale=scale, depth_scale=depth_scale, bits=bits)
    new = f", depth scale now {r['depth_scale']:g}" if r["depth_scale"] is not None else ""
    _say(f"wrote {output} (AO rescaled by K = {r['scale']:g}{new}; min {r['min']:.3f}, mean {r['mean']:.3f})")


# --- derive (issue 6) ---
# derive, normals, integrate; `info --against` is wired into the info command above.

# The library's own preset table (mrtool.derive imports nothing heavy at module level).
from .derive import PRESETS as _DERIVE_PRESETS  # noqa: E402

_PRESET_NAMES = tuple(_DERIVE_PRESETS)


def _bits_word(bits: str) -> str:
    return f"{bits}-bit" if bits in ("8", "16") else bits


def _depth_scale_option(required):
    return click.option(
        "--depth-scale", "depth_scale", type=float, required=required, default=None if required else 0.05,
        show_default=not required, metavar="S",
        help="Physical depth of depth 1 in tile widths (typically 0.02 to 0.2).")


@cli.command()
@click.argument("color", metavar="COLOR")
@click.option("--depth", "depth_out", metavar="OUT", default=None, help="Write the depth map here (0 = top, 1 = deepest).")
@click.option("--normal", "normal_out", metavar="OUT", default=None, help="Write the normal map here.")
@click.option("--relief", "relief_out", metavar="OUT", default=None,
              help="Write a packed relief texture here (RG normal, B AO, A depth; AO baked when mrtool.ao exists).")
@_depth_scale_option(required=False)
@click.option("--detail", metavar="fine=W,medium=W,large=W,huge=W", default=None,
              help="Band gains (any subset, default 1): multiply the preset's fitted weights in each range. Bands: "
                   "fine ~1/256 tile, medium ~1/64, large ~1/16, huge ~1/4 (Gaussian sizes). A negative gain turns "
                   "that band over.")
@click.option("--preset", type=click.Choice(_PRESET_NAMES), default=None,
              help="Weights for a material (default: 'default'), fitted on about 1400 game textures' height maps: "
                   "see docs/derive.md.")
@click.option("--sheet", "sheet_out", metavar="OUT", default=None,
              help="Also write photo | depth (black = deep) | normal side by side here, to look at.")
@click.option("--light", type=float, default=None, metavar="AZ",
              help="The photo has a key light from azimuth AZ degrees (0 = from the right, 90 = from the top, "
                   "counter-clockwise): integrate its shading too. Look at where shadows fall.")
@click.option("--light-weight", "light_weight", type=float, default=1.0, show_default=True, metavar="W",
              help="Weight of the key-light relief against the band relief (with --light).")
@click.option("--invert", is_flag=True, help="Bright is deep (default: dark is deep).")
@green_option
@click.option("--no-wrap", "no_wrap", is_flag=True,
              help="The photo does not tile: filters mirror at the borders instead of wrapping.")
@bits_option
def derive(color, depth_out, normal_out, relief_out, depth_scale, detail, preset, sheet_out, light, light_weight, invert,
           green, no_wrap, bits):
    """Derive depth, normal and packed relief maps from a colour photo COLOR."""
    from .tasks import derive as task

    r = task.derive(color, depth=depth_out, normal=normal_out, relief=relief_out, depth_scale=depth_scale,
                    detail=detail, preset=preset, invert=invert, green=green, wrap=not no_wrap, bits=bits,
                    sheet=sheet_out, light=light, light_weight=light_weight)
    for warning in r["warnings"]:
        _say(f"mrtool: warning: {warning}")
    w = r["weights"]
    bands = ", ".join(f"{k} {v:g}" for k, v in w.items())
    extra = "" if r["light"] is None else f"; key light from {r['light']:g} deg"
    extra += "" if r["srgb_decoded"] else "; photo read as linear"
    _say(f"derived {r['size'][0]}x{r['size'][1]} from {color} ({bands}; depth scale {r['depth_scale']:g}{extra})")
    for path in r["written"]:
        _say(f"wrote {path}")
    if "ao" in r:
        _say(f"relief AO: {r['ao']}")


@cli.command()
@click.argument("depth", metavar="DEPTH")
@output_option
@_depth_scale_option(required=True)
@click.option("--height", is_flag=True, help="DEPTH is a height map (white = high).")
@green_option
@bits_option
def normals(depth, output, depth_scale, height, green, bits):
    """Normal map of a depth map (central differences, wrapped, scaled by the resolution)."""
    from .tasks import derive as task

    r = task.normals(depth, output, depth_scale=depth_scale, height=height, green=green, bits=bits)
    _say(f"wrote {output} (normals at depth scale {r['depth_scale']:g}, {r['green']}, {_bits_word(r['bits'])})")


@cli.command()
@click.argument("normal", metavar="NORMAL")
@output_option
@green_option
@bits_option
def integrate(normal, output, green, bits):
    """Depth map (in [0, 1], with the depth scale that reproduces the normals) of a normal map."""
    from .tasks import derive as task

    r = task.integrate(normal, output, green=green, bits=bits)
    for warning in r["warnings"]:
        _say(f"mrtool: warning: {warning}")
    _say(f"wrote {output} (depth scale {r['depth_scale']:.6g}, {_bits_word(r['bits'])})")


# ----------------------------------------------------------------------------------------------
# --- combine (issue 4) ---


def _warn(messages) -> None:
    for m in messages:
        _say(f"mrtool: warning: {m}")


@cli.command()
@click.option("--normal", required=True, metavar="FILE", help="Normal map (RGB, encoded (c + 1) / 2).")
@click.option("--depth", required=True, metavar="FILE", help="Depth map (0 = top), or height with --height.")
@click.option("--ao", default=None, metavar="FILE", help="AO map (visibility, 1 = open). Default: --bake-ao, else 1.")
@click.option("--bake-ao", is_flag=True, help="Bake the AO from the depth (paper Section IV, 50 directions).")
@click.option("--depth-scale", type=float, required=True, metavar="S",
              help="Physical depth of d = 1 in tile widths (typically 0.02 to 0.2).")
@output_option
@click.option("--height", is_flag=True, help="--depth is a height map (white = high).")
@click.option("--channel", default=None, metavar="NAME",
              help="Channel of --depth that holds the depth or height (default: its grey channel, or A).")
@click.option("--green", type=click.Choice(("opengl", "directx")), default="opengl", show_default=True,
              help="Green convention of the --normal input: opengl = Y+, directx = Y- (Unreal, most game "
                   "assets). The packed texture is always OpenGL.")
@click.option("--contact-sheet", "sheet", default=None, metavar="FILE",
              help="Also write a PNG of the channels: normal | AO | height | shaded.")
@bits_option
def pack(normal, depth, ao, bake_ao, depth_scale, output, height, channel, green, sheet, bits):
    """Pack a normal, depth and AO map into one relief texture (RG normal XY, B AO, A depth)."""
    from .tasks import combine as task

    r = task.pack(output, normal=normal, depth=depth, ao=ao, bake_ao=bake_ao, depth_scale=depth_scale,
                  height=height, green=green, bits=bits, sheet=sheet, channel=channel)
    _warn(r["warnings"])
    w, h = r["size"]
    _say(f"wrote {output} (relief, {w}x{h}, depth scale {r['depth_scale']:g}, AO {r['ao']}, {r['bits']}-bit)"
         + (f" and {sheet}" if sheet else ""))


@cli.command()
@click.argument("layers", nargs=-1, required=True, metavar="LAYER...")
@output_option
@click.option("--size", default=None, metavar="WxH", help="Output size. Default: the first layer's.")
@click.option("--ao", type=click.Choice(("multiply", "min", "rebake")), default="multiply", show_default=True,
              help="Merge the layers' AO by product or minimum, or bake it from the combined depth.")
@click.option("--ao-rescale", is_flag=True,
              help="Before multiply/min, bring each layer's AO to its depth in the result (Eq. 6, "
                   "k = weight share x tile factor).")
@click.option("--normals", type=click.Choice(("weighted", "derivative", "from-depth")), default="weighted",
              show_default=True,
              help="weighted: Eq. 1; derivative: slopes add (the exact normal of the combined surface); "
                   "from-depth: central differences of the combined depth.")
@click.option("--allow-seams", is_flag=True, help="Accept fractional tile factors (the result will not tile).")
@click.option("--contact-sheet", "sheet", default=None, metavar="FILE",
              help="Also write a PNG of the channels: normal | AO | height | shaded.")
@bits_option
def combine(layers, output, size, ao, ao_rescale, normals, allow_seams, sheet, bits):
    """Bake a meta-relief texture from relief textures (Eqs. 1 and 2).

    LAYER is PATH[:wn=W,wd=W,tile=T] (defaults 1, 1, 1): normal weight, depth weight, and how many
    times the layer repeats across the output. Weights are relative: a layer with wd=0.3 next to one
    with wd=1 adds 0.3 of its relief. A layer with wn=0 and wd=0 is not read.

    \b
    Example (the paper's Shaped Fabric: a base plus a fine fabric at weight 0.3):
      mrtool combine base.png fabric.png:wn=0.3,wd=0.3,tile=8 --bits 16 -o shaped.png
    """
    from .tasks import combine as task

    r = task.combine(list(layers), output, size=size, ao=ao, normals=normals, allow_seams=allow_seams,
                     bits=bits, ao_rescale=ao_rescale, sheet=sheet)
    _warn(r["warnings"])
    w, h = r["size"]
    extra = f", skipped {', '.join(r['skipped'])}" if r["skipped"] else ""
    _say(f"wrote {output} (meta-relief, {w}x{h}, {r['layers']} layer{'s' if r['layers'] != 1 else ''}{extra}, "
         f"depth scale {r['depth_scale']:g}, normals {normals}, AO {ao}{' + Eq. 6' if ao_rescale else ''}, "
         f"{r['bits']}-bit)" + (f" and {sheet}" if sheet else ""))
    if not r["seamless"]:
        _say("mrtool: warning: fractional tile factor: the result does not tile (--allow-seams)")


@cli.command()
@click.argument("relief", metavar="RELIEF")
@click.option("--normal", default=None, metavar="FILE", help="Write the normal map (RGB) here.")
@click.option("--depth", default=None, metavar="FILE", help="Write the depth map (or height, --height) here.")
@click.option("--ao", default=None, metavar="FILE", help="Write the AO map here.")
@click.option("--green", type=click.Choice(("opengl", "directx")), default="opengl", show_default=True,
              help="Green convention of the written normal map: opengl = Y+ (Blender, Unity, Godot), "
                   "directx = Y- (Unreal).")
@click.option("--height", is_flag=True, help="Write height (white = high) instead of depth.")
@bits_option
def unpack(relief, normal, depth, ao, green, height, bits):
    """Write a relief texture's normal, depth (or height) and AO as separate maps for engines."""
    from .tasks import combine as task

    r = task.unpack(relief, normal=normal, depth=depth, ao=ao, green=green, height=height, bits=bits)
    _say(f"wrote {', '.join(r['written'])}")


# ----------------------------------------------------------------------------------------------
# --- preview (issue 5) ---


def _parse_size(text):
    parts = str(text).lower().split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise UsageError(f"--size {text!r}: expected WxH in pixels, for instance 512x512") from None
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise UsageError(f"--size {text!r}: each side must be 1 to 16384 pixels")
    return w, h


def _parse_vec3(text, option):
    if text is None:
        return None
    try:
        v = tuple(float(p) for p in str(text).split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise UsageError(f"{option} {text!r}: expected three numbers X,Y,Z, for instance 0,-2,1.5")
    return v


@cli.command()
@click.argument("relief", metavar="RELIEF")
@output_option
@click.option("--color", metavar="C", default=None, help="Albedo texture (sRGB), tiled like the base layer. Default: neutral grey.")
@click.option("--layer", "layers", multiple=True, metavar="PATH[:wn=..,wd=..,tile=..]",
              help="Add a relief layer, combined per sample (Eq. 1 and 2); repeatable.")
@click.option("--mesh", default="plane", show_default=True, metavar="plane|cube|sphere|torus|teapot|FILE.obj",
              help="Mesh to render on.")
@click.option("--size", default="512x512", show_default=True, metavar="WxH", help="Image size in pixels.")
@click.option("--tile", type=float, default=1.0, show_default=True, metavar="T", help="Texture repeats per unit of the mesh's texture coordinates.")
@click.option("--eye", default=None, metavar="X,Y,Z", help="Camera position (default: frames the mesh).")
@click.option("--target", default=None, metavar="X,Y,Z", help="Point looked at (default: the mesh's centre).")
@click.option("--up", default=None, metavar="X,Y,Z", help="Up vector (default +z; +y when looking along z).")
@click.option("--fov", type=float, default=None, metavar="DEG", help="Vertical field of view in degrees (default 40).")
@click.option("--light", default=None, metavar="X,Y,Z", help="Direction towards the light (default: upper left).")
@click.option("--depth-scale", type=float, default=None, metavar="S", help="Relief depth in tile widths (default: the texture's; AO follows by Eq. 6).")
@click.option("--no-ao", "no_ao", is_flag=True, help="Ignore ambient occlusion.")
@click.option("--no-shadows", "no_shadows", is_flag=True, help="No self-shadowing.")
@click.option("--search", type=click.Choice(("exact", "linear")), default="exact", show_default=True,
              help="exact: maximum-mipmap traversal, misses nothing; linear: linear + binary search (Policarpo 2005).")
@click.option("--steps", type=int, default=None, metavar="N", help="Linear search steps (default 32).")
@click.option("--refine", type=int, default=None, metavar="N", help="Binary refinement steps after the linear search (default 6).")
@click.option("--spp", type=int, default=1, show_default=True, metavar="N", help="Samples per pixel: 1, 4, 9, 16, ...")
@click.option("--aov", default=None, metavar="FILE.exr", help="Also write float channels u, v, depth, hit.")
@click.option("--stats", is_flag=True, help="Print the time of each stage.")
@click.option("--sweep", default=None, metavar="NAME=V1,V2,...", help="Render a labelled grid over one parameter (depth-scale, ao, shadows, search, steps, refine, tile, fov, spp, mesh).")
def preview(relief, output, color, layers, mesh, size, tile, eye, target, up, fov, light, depth_scale,
            no_ao, no_shadows, search, steps, refine, spp, aov, stats, sweep):
    """Render a relief or meta-relief texture on a mesh (software renderer, no GPU)."""
    from .tasks import preview as task

    r = task.preview(
        relief, output, color=color, layers=layers, mesh=mesh, size=_parse_size(size), tile=tile,
        eye=_parse_vec3(eye, "--eye"), target=_parse_vec3(target, "--target"), up=_parse_vec3(up, "--up"),
        fov=fov, light=_parse_vec3(light, "--light"), depth_scale=depth_scale, ao=not no_ao,
        shadows=not no_shadows, search=search, steps=steps, refine=refine, spp=spp, aov=aov,
        stats=stats, sweep=sweep,
    )
    st = r["stats"]
    if "note" in st:
        _say(f"note: {st['note']}")
    _say(f"wrote {', '.join(r['written'])} ({r['size'][0]}x{r['size'][1]}, {st['pixels_covered']} pixels covered)")
    if stats:
        _say(f"  {'stage':>8}  {'wall ms':>8}  {'cpu ms':>8}")
        for key in ("import", "read", "mesh", "jit", "prepare", "raster", "shade", "resolve", "write", "render", "total"):
            if f"{key}_s" in st:
                _say(f"  {key:>8}  {st[key + '_s'] * 1000:8.1f}  {st.get(key + '_cpu_s', float('nan')) * 1000:8.1f}")
        _say(f"  jit = loading numba and the cached kernels; render = prepare + raster + shade + resolve; "
             f"total = the task after Python started; "
             f"{st['samples']} samples, {st['shadow_rays']} shadow rays")


# ----------------------------------------------------------------------------------------------
# --- pipeline (issue 7) ---


@cli.command(name="build")
@click.argument("recipe", metavar="RECIPE.toml")
@click.argument("targets", nargs=-1, metavar="[TARGET]...")
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=1, show_default=True, metavar="N",
              help="Build up to N independent products in parallel processes (threads per process: "
                   "the --threads total divided by N; 1 under make -j).")
@click.option("--dry-run", "-n", is_flag=True,
              help="Say what would be built and why (which input or parameter changed); build nothing.")
@click.option("--depfile", metavar="FILE",
              help="Write a make depfile: the outputs depend on the recipe and every input it read.")
@click.option("--force", is_flag=True, help="Rebuild everything the targets need, ignoring the cache.")
@click.option("--cache", "cache_dir", metavar="DIR",
              help="Cache folder (default: [build] cache in the recipe, else .mrtool-cache beside it).")
@click.option("-v", "--verbose", is_flag=True, help="One line per product built and output written.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
@scheduler_option
def build_cmd(recipe, targets, jobs, dry_run, depfile, force, cache_dir, verbose, quiet, scheduler):
    """Build the materials and previews of a recipe, recomputing only what changed.

    TARGETs name materials or previews of the recipe (default: all of them). Intermediates are
    cached by content; see docs/recipes.md for the recipe schema and Makefile use. With
    --scheduler, products run on a Dask cluster (the cache folder must be shared; -j is then the
    cluster's business), see docs/farm.md.
    """
    from .farm.scheduler import resolve
    from .tasks import build as task
    from .threads import current

    if verbose and quiet:
        raise UsageError("-v/--verbose and -q/--quiet contradict each other: give one")
    spec = resolve(scheduler)
    try:
        r = task.build(recipe, targets, jobs=jobs, dry_run=dry_run, depfile=depfile, force=force,
                       verbosity=0 if quiet else 2 if verbose else 1, cache=cache_dir,
                       threads=current(), stream=sys.stderr, scheduler=spec)
    except MrtoolError as exc:
        if _DEBUG and getattr(exc, "detail", ""):
            _say(exc.detail.rstrip())
        raise
    if dry_run:
        if not quiet:
            click.echo(r["summary"])
    elif not quiet:
        _say(r["summary"])


# ----------------------------------------------------------------------------------------------
# Entry point


def _on_sigterm(signum, frame):
    # Unwind like Ctrl-C so that atomic writes remove their temporary files.
    raise SystemExit(128 + signum)


def main(argv=None) -> None:
    """Console-script entry point: run the group and turn errors into one line and an exit code."""
    if threading_main():
        signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        cli.main(args=argv, prog_name="mrtool", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:  # usage errors (exit 2) and click's own failures
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        _say("mrtool: interrupted")
        sys.exit(130)
    except MrtoolError as exc:
        if _DEBUG:
            raise
        _say(f"mrtool: error: {exc}")
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        _say("mrtool: interrupted")
        sys.exit(130)
    except BrokenPipeError:
        # Output piped into `head` and closed: not an error worth a traceback.
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), sys.stdout.fileno())
        sys.exit(1)
    except MemoryError:
        _say("mrtool: error: out of memory (try a smaller --size or fewer threads)")
        sys.exit(1)
    except Exception as exc:  # a bug: still one line, with a way to see more
        if _DEBUG:
            raise
        _say(f"mrtool: internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)")
        sys.exit(1)
    sys.exit(0)


def threading_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    main()
