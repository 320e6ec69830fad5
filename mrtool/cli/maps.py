"""Commands that read, make and convert single maps: info, synth, derive, normals, integrate, make-tileable."""

from __future__ import annotations

import json
import math

import click

from ..choices import SEEDED_SYNTH_KINDS
from ..derive import (  # mrtool.derive imports nothing heavy at module level
    DEFAULT_ALIASES,
    MIN_SLOPE_CORRELATION,
    PRESETS,
)
from ..errors import MAX_IMAGE_SIDE
from ..inspect import SEAM_WARNING_SCORE  # mrtool.inspect imports numpy only inside its functions
from ..tasks.derive import TILEABLE_KINDS  # the task module imports nothing heavy at module level
from .app import cli
from .options import (
    AO_DIRECTIONS,
    GREEN_CHOICES,
    SYNTH_KINDS,
    batch_output_options,
    batch_plan,
    bits_option,
    bits_word,
    depth_scale_option,
    given,
    green_option,
    keep_going_option,
    output_option,
    say,
    warn,
)


def _fmt(x: float) -> str:
    if isinstance(x, float) and (math.isnan(x) or math.isinf(x)):
        return str(x)
    return f"{x:.6g}"


def _print_info(d: dict) -> None:
    click.echo(f"{d['path']}: {d['width']}x{d['height']}, {len(d['channels'])} channel"
               f"{'s' if len(d['channels']) != 1 else ''} ({', '.join(d['channels'])}), {d['pixel_type']}"
               f", colour space {d['colorspace'] or '(none)'}")
    if d["orientation"] != 1:
        from ..io import ORIENTATIONS

        click.echo(f"  orientation: {d['orientation']} (viewers show it {ORIENTATIONS[d['orientation']]}; "
                   "mrtool uses the pixels as stored)")
    click.echo(f"  looks like: {d['kind']}")
    if d.get("note"):
        click.echo(f"  holds: {d['note']}")
    for s in d["stats"]:
        click.echo(f"  {s['channel']:>6}: min {_fmt(s['min'])}  max {_fmt(s['max'])}  mean {_fmt(s['mean'])}"
                   + (f"  NaN {s['nan']}" if s["nan"] else "") + (f"  Inf {s['inf']}" if s["inf"] else ""))
    click.echo(f"  NaN: {d['nan']}  Inf: {d['inf']}")
    seam = d["seam"]
    verdict = "yes" if seam["tiles"] else "no" if seam["clearly_not"] else "roughly"
    click.echo(f"  tiles: {verdict} (seam score {_fmt(seam['score'])}: "
               f"border jump / interior jump, s {_fmt(seam['horizontal'])}, t {_fmt(seam['vertical'])})")
    if d["nan"] or d["inf"]:   # counted as 0, they make jumps of their own: the verdict says little
        click.echo("    (NaN and Inf counted as 0 in the score: it says little about this file)")
    elif verdict == "roughly":
        click.echo(f"    (the border jumps more than the inside, but less than the {_fmt(SEAM_WARNING_SCORE)} at which "
                   "derive and bake-ao warn)")
    elif verdict == "no":
        click.echo("    (derive and bake-ao warn of it; mrtool make-tileable makes it tile)")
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
        if not a["orientation_known"]:
            click.echo(f"    the x slopes do not correlate either (under {MIN_SLOPE_CORRELATION:g}): these two maps do "
                       "not describe the same relief, so which way up the depth map is cannot be told")
        elif a["depth_inverted"]:
            click.echo("    the depth map rises where the normals say it falls: it is a height map (white = high)")
        click.echo(f"    best depth scale {_fmt(a['depth_scale'])}: mean angle {a['mean_angle_deg']:.2f} deg, "
                   f"median {a['median_angle_deg']:.2f}, within 5 deg {100 * a['within_5deg']:.1f}%, "
                   f"within 10 deg {100 * a['within_10deg']:.1f}% (a flat map: {a['flat_mean_angle_deg']:.2f} deg)")
    if d.get("metadata_problem"):
        click.echo(f"  mrtool metadata: damaged ({d['metadata_problem'].removeprefix(d['path'] + ': ')}); "
                   "the commands that compute refuse this file")
    elif d["metadata"]:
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
    from ..errors import InputError, MrtoolError, few
    from ..tasks import info as task

    # Each file described as it is read, a bad one named and passed over (like `file` or `oiiotool
    # --info`), and the run fails at the end if any did. --json prints one document all the same:
    # a bad file's entry is its path and error, so a script reads what could be described.
    results, failed, damaged, uncompared = [], [], [], []
    for path in files:
        try:
            d = task.info([path], as_json=as_json, against=against)[0]
        except MrtoolError as exc:
            if len(files) == 1 and not as_json:
                raise
            if not as_json:
                say(f"mrtool: error: {exc}")
            results.append({"path": str(path), "error": str(exc)})
            failed.append((path, exc))
            continue
        results.append(d)
        if not as_json:
            _print_info(d)
        if d.get("against_error"):
            if not as_json and len(files) > 1:   # one file: the error that ends the run says it (once)
                say(f"mrtool: error: {d['against_error']}")
            uncompared.append((path, d["against_error"]))
        if d.get("metadata_problem"):
            damaged.append(d)
    if as_json:
        click.echo(json.dumps(_json_safe(results), indent=2, sort_keys=True, allow_nan=False))
    problems = len(failed) + len(damaged) + len(uncompared)
    if problems == 1 and len(files) == 1:   # one file: its one problem, in its own words
        if failed:
            raise failed[0][1]
        raise InputError(uncompared[0][1] if uncompared else damaged[0]["metadata_problem"])
    parts = []
    if failed:
        parts.append(f"{len(failed)} of {len(files)} files could not be described: {few([p for p, _ in failed])}")
    if uncompared:
        parts.append(f"{len(uncompared)} of {len(files)} could not be compared with {against}: "
                     f"{few([p for p, _ in uncompared])}")
    if damaged:
        parts.append(_damaged_words([d["path"] for d in damaged], len(files)))
    if parts:
        raise InputError("; ".join(parts))


def _damaged_words(paths: list, total: int) -> str:
    from ..errors import few

    return f"{len(paths)} of {total} hold damaged mrtool metadata: {few(paths)}"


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


@cli.command()
@click.argument("kind", type=click.Choice(SYNTH_KINDS))
@output_option
@click.option("--size", default="256", show_default=True, metavar="N",
              help=f"Width and height in texels, 1 to {MAX_IMAGE_SIDE} (the maps are square; NxN is taken too).")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Random seed, a whole number >= 0 (noise only).")
@bits_option
def synth(kind, output, size, seed, bits):
    """Write a tileable synthetic depth map with exactly known depth."""
    from ..errors import UsageError, parse_size
    from ..tasks import synth as task

    w, h = parse_size(size, "--size")
    if w != h:
        raise UsageError(f"--size {size}: synth makes square maps (its patterns tile the unit square); "
                         f"give one number, e.g. --size {max(w, h)}")
    size = w
    if given("seed") and kind not in SEEDED_SYNTH_KINDS:   # an option that means nothing is refused, not ignored
        raise UsageError(f"--seed: only noise is random; {kind} has no seed (drop --seed)")
    r = task.synth(kind, output, size=size, seed=seed, bits=bits)
    say(f"wrote {output} ({kind}, {size}x{size}, {bits_word(r['bits'])} depth)")


# derive, normals, integrate; `info --against` is wired into the info command above.



@cli.command()
@click.argument("colors", nargs=-1, required=True, metavar="COLOR...")
@click.option("--out-dir", "out_dir", default=None, metavar="DIR",
              help="Write the outputs into DIR (made if missing).")
@click.option("--depth", "depth_out", metavar="OUT", default=None, help="Write the depth map here (0 = top, 1 = deepest).")
@click.option("--normal", "normal_out", metavar="OUT", default=None, help="Write the normal map here.")
@click.option("--relief", "relief_out", metavar="OUT", default=None,
              help="Write a packed relief texture here (RG normal, B AO, A depth; AO baked from the derived depth, "
                   f"{AO_DIRECTIONS} directions).")
@depth_scale_option(required=False)
@click.option("--detail", metavar="fine=W,medium=W,large=W,huge=W", default=None,
              help="Band gains (any subset, default 1): multiply the preset's fitted weights in each range. Bands: "
                   "fine ~1/256 tile, medium ~1/64, large ~1/16, huge ~1/4 (Gaussian sizes). A negative gain turns "
                   "that band over.")
@click.option("--preset", type=click.Choice(tuple(PRESETS)), default=None,
              help="Weights for a material (default: 'default'), fitted on about 1300 game textures' height maps: "
                   "see docs/derive.md.")
@click.option("--sheet", "sheet_out", metavar="OUT", default=None,
              help="Also write photo | depth (black = deep) | normal | shaded (lit from the upper left) side by "
                   "side here, to look at: a relief that came out upside down shows in the shaded panel.")
@click.option("--light", type=float, default=None, metavar="AZ",
              help="The photo has a key light from azimuth AZ degrees (0 = from the right, 90 = from the top, "
                   "counter-clockwise): integrate its shading too. Look at where shadows fall.")
@click.option("--light-weight", "light_weight", type=float, default=1.0, show_default=True, metavar="W",
              help="Weight of the key-light relief against the band relief (with --light).")
@click.option("--invert", is_flag=True, help="Bright is deep (default: dark is deep).")
@click.option("--plateaus/--no-plateaus", default=None,
              help="Flatten the photo's speckle into plateaus with clean steps (a guided filter: flat-topped "
                   "stones and tiles). On by default; --no-plateaus keeps every speckle of the photo.")
@green_option
@click.option("--no-wrap", "no_wrap", is_flag=True,
              help="The photo does not tile: filters mirror at the borders instead of wrapping.")
@bits_option
@keep_going_option("colors")
def derive(colors, out_dir, depth_out, normal_out, relief_out, depth_scale, detail, preset, sheet_out, light,
           light_weight, invert, plateaus, green, no_wrap, bits):
    """Derive depth, normal and packed relief maps from a colour photo COLOR.

    Several COLOR files: give the outputs as patterns ({stem}, {name}, {dir} of each photo, e.g.
    --depth '{stem}_depth.png'), relative to --out-dir DIR if given.
    """
    from ..errors import UsageError
    from ..tasks import derive as task

    # options that describe an output or another option, given without it, are refused, not ignored
    if given("green") and not (normal_out or relief_out):
        raise UsageError(f"--green {green} is the convention of the written normals: give --normal or --relief too")
    if given("light_weight") and light is None:
        raise UsageError("--light-weight weighs the key-light relief: give --light DEG too")
    jobs = batch_plan(colors, {"--depth": depth_out, "--normal": normal_out, "--relief": relief_out,
                               "--sheet": sheet_out}, out_dir, example="{stem}_depth.png")
    for color, outs in jobs:
        _derive_one(task, color, outs, depth_scale=depth_scale, detail=detail, preset=preset, invert=invert,
                    green=green, no_wrap=no_wrap, bits=bits, light=light, light_weight=light_weight,
                    plateaus=plateaus)


def _derive_summary(r) -> str:
    """What derive did, in the words of its options: the preset (and when it is the default's
    weights under another name), band gains other than 1, --invert, --no-plateaus, the key light."""
    name = r["preset"]
    parts = [f"preset {name}" + (f" = the default's weights, too few {name} sets to fit its own"
                                 if name in DEFAULT_ALIASES else "")]
    gains = [f"{k} {v:g}" for k, v in r["weights"].items() if v != 1]
    if gains:
        parts.append("detail " + ", ".join(gains))
    if r["invert"]:
        parts.append("inverted: bright is deep")
    if not r["plateaus"]:
        parts.append("no plateaus")
    if r["light"] is not None:
        parts.append(f"key light from {r['light']:g} deg")
    if not r["srgb_decoded"]:
        parts.append("photo read as linear")
    parts.append(f"depth scale {r['depth_scale']:g}")
    return "; ".join(parts)


def _derive_one(task, color, outs, *, depth_scale, detail, preset, invert, green, no_wrap, bits, light,
                light_weight, plateaus):
    r = task.derive(color, depth=outs["--depth"], normal=outs["--normal"], relief=outs["--relief"],
                    depth_scale=depth_scale, detail=detail, preset=preset, invert=invert, green=green,
                    wrap=not no_wrap, bits=bits, sheet=outs["--sheet"], light=light, light_weight=light_weight,
                    plateaus=plateaus)
    warn(r["warnings"])
    say(f"derived {r['size'][0]}x{r['size'][1]} from {color} ({_derive_summary(r)})")
    for path in r["written"]:
        say(f"wrote {path}")
    if "ao" in r:
        say(f"relief AO: {r['ao']}")


@cli.command()
@click.argument("depths", nargs=-1, required=True, metavar="DEPTH...")
@batch_output_options("{stem}_normal.png")
@depth_scale_option(required=True)
@click.option("--height", is_flag=True, help="DEPTH is a height map (white = high).")
@green_option
@bits_option
@keep_going_option("depths")
def normals(depths, output, out_dir, depth_scale, height, green, bits):
    """Normal map of a depth map (central differences, wrapped, scaled by the resolution).
    Several DEPTH files: -o PATTERN or --out-dir DIR."""
    from ..tasks import derive as task

    for depth, outs in batch_plan(depths, {"-o": output}, out_dir, main="-o", example="{stem}_normal.png"):
        out = outs["-o"]
        r = task.normals(depth, out, depth_scale=depth_scale, height=height, green=green, bits=bits)
        say(f"wrote {out} (normals at depth scale {r['depth_scale']:g}, {r['green']}, {bits_word(r['bits'])})")


@cli.command()
@click.argument("normal_maps", nargs=-1, required=True, metavar="NORMAL...")
@batch_output_options("{stem}_depth.png")
@click.option("--green", type=click.Choice(GREEN_CHOICES), default=None,
              help="Green convention of NORMAL: opengl = Y+ (Blender, Godot, Unity), directx = Y- (Unreal). "
                   "Default: the one the file records, else opengl.")
@bits_option
@keep_going_option("normal_maps")
def integrate(normal_maps, output, out_dir, green, bits):
    """Depth map (in [0, 1], with the depth scale that reproduces the normals) of a normal map.
    Several NORMAL files: -o PATTERN or --out-dir DIR."""
    from ..tasks import derive as task

    for normal, outs in batch_plan(normal_maps, {"-o": output}, out_dir, main="-o", example="{stem}_depth.png"):
        out = outs["-o"]
        r = task.integrate(normal, out, green=green, bits=bits)
        warn(r["warnings"])
        say(f"wrote {out} (depth scale {r['depth_scale']:.6g}, {bits_word(r['bits'])})")


@cli.command("make-tileable")
@click.argument("images", nargs=-1, required=True, metavar="IMAGE...")
@batch_output_options("{stem}_tiled.png")
@click.option("--kind", type=click.Choice(TILEABLE_KINDS), default=None,
              help="What a grey IMAGE that records no mrtool:kind holds (a photo, a depth or a height map); "
                   "colour photos and mrtool's own maps are recognised.")
@bits_option
@keep_going_option("images")
def make_tileable(images, output, out_dir, kind, bits):
    """A photo, depth or height map that does not tile, made to tile: the jump across its
    wrap-around borders (and any lighting gradient across it) is taken away by a smooth correction,
    and every difference between neighbouring texels inside is kept (Moisan's periodic-plus-smooth
    decomposition). Derive or bake from the result, and use it as the colour texture too.
    Several IMAGE files: -o PATTERN or --out-dir DIR."""
    from ..tasks import derive as task

    for image, outs in batch_plan(images, {"-o": output}, out_dir, main="-o", example="{stem}_tiled.png"):
        out = outs["-o"]
        r = task.make_tileable(image, out, kind=kind, bits=bits)
        clipped = f", {r['clipped']:.2%} of values clipped" if r["clipped"] else ""
        say(f"wrote {out} ({r['kind']}, seam score {_fmt(r['seam_before'])} -> {_fmt(r['seam_after'])}{clipped}, "
            f"{bits_word(r['bits'])})")
