"""Relief-texture commands: pack, combine (Eqs. 1 and 2) and unpack."""

from __future__ import annotations

import click

from ..combine import AO_MODES, NORMAL_MODES  # mrtool.combine imports nothing heavy at module level
from .app import cli
from .options import (
    AO_DIRECTIONS,
    GREEN_CHOICES,
    batch_output_options,
    batch_plan,
    bits_option,
    bits_word,
    depth_scale_option,
    extra_output_options,
    given,
    keep_going_option,
    output_option,
    say,
    warn,
)


@cli.command()
@click.option("--normal", "normals", multiple=True, metavar="FILE",
              help="Normal map (RGB, encoded (c + 1) / 2). Repeat with --depth to pack several textures. "
                   "Default: the depth's own normals at --depth-scale (as mrtool normals writes them).")
@click.option("--depth", "depths", required=True, multiple=True, metavar="FILE",
              help="Depth map (0 = top), or height with --height; the k-th goes with the k-th --normal.")
@click.option("--ao", "aos", multiple=True, metavar="FILE",
              help="AO map (visibility, 1 = open), one per --depth. Default: --bake-ao, else 1.")
@click.option("--bake-ao", is_flag=True, help=f"Bake the AO from the depth (paper Section IV, {AO_DIRECTIONS} directions).")
@click.option("--ao-rescale", "ao_rescale", is_flag=True,
              help="An --ao map baked at another depth scale (recorded in it) is brought to --depth-scale by "
                   "the paper's Eq. 6, as rescale-ao would.")
@depth_scale_option(required=True)
@batch_output_options("{stem}_relief.png")
@click.option("--height", is_flag=True, help="--depth is a height map (white = high).")
@click.option("--channel", default=None, metavar="NAME",
              help="Channel of --depth that holds the depth or height (default: its grey channel, or A).")
@click.option("--green", type=click.Choice(GREEN_CHOICES), default=None,
              help="Green convention of the --normal input: opengl = Y+, directx = Y- (Unreal, most game "
                   "assets). Default: the one the file records, else opengl. The packed texture is always "
                   "OpenGL.")
@click.option("--contact-sheet", "sheet", default=None, metavar="FILE",
              help="Also write a PNG of the channels: normal | AO | height | shaded.")
@bits_option
@extra_output_options("the depth", "with --bake-ao from the sweep that fills B")
@click.option("--bent-normal-green", "bent_normal_green", type=click.Choice(GREEN_CHOICES), default="opengl",
              show_default=True, help="Green convention of the written bent normal.")
@keep_going_option("depths", aligned=('normals', 'aos'))
def pack(normals, depths, aos, bake_ao, ao_rescale, depth_scale, output, out_dir, height, channel, green, sheet, bits,
         bent_normal, bent_normal_green, horizons, curvature):
    """Pack a normal, depth and AO map into one relief texture (RG normal XY, B AO, A depth).

    Without --normal the normals are the depth's own (central differences at --depth-scale).

    --bent-normal, --horizons and --curvature write those maps of the depth beside it (at
    --depth-scale; with --bake-ao out of the same sweep as the AO); the packed texture holds none
    of them.

    Several textures in one run: repeat --normal and --depth (and --ao) in matching order and name
    the outputs with a pattern of each depth file's {stem}, {name} or {dir} (-o '{stem}_relief.png')
    or --out-dir DIR.
    """
    from ..errors import UsageError
    from ..tasks import combine as task

    if bent_normal is None and given("bent_normal_green"):
        raise UsageError(f"--bent-normal-green {bent_normal_green} applies to the bent normal: give --bent-normal "
                         "FILE too (--green is the input normal map's convention)")
    if ao_rescale and not aos:
        raise UsageError("--ao-rescale applies Eq. 6 to an --ao map baked at another depth scale: give --ao FILE "
                         "(a --bake-ao is baked at --depth-scale already)")
    if not normals and given("green"):
        raise UsageError(f"--green {green} is the convention of the --normal input: give --normal FILE too "
                         "(without it the normals come from the depth, and the packed texture is always OpenGL)")
    if (normals and len(normals) != len(depths)) or (aos and len(aos) != len(depths)):
        raise UsageError(f"pack: {len(normals)} --normal, {len(depths)} --depth and {len(aos)} --ao files: "
                         "give one --normal (or none: the depth's own normals) and one --ao, if any, per --depth")
    jobs = batch_plan(depths, {"-o": output, "--contact-sheet": sheet, "--bent-normal": bent_normal,
                               "--horizons": horizons, "--curvature": curvature}, out_dir, main="-o",
                      example="{stem}_relief.png", also_read=(*normals, *aos))
    for k, (depth, outs) in enumerate(jobs):
        out = outs["-o"]
        r = task.pack(out, normal=normals[k] if normals else None, depth=depth, ao=aos[k] if aos else None, bake_ao=bake_ao,
                      depth_scale=depth_scale, height=height, green=green, bits=bits, sheet=outs["--contact-sheet"],
                      channel=channel, bent_normal=outs["--bent-normal"], horizons=outs["--horizons"],
                      curvature=outs["--curvature"], bent_normal_green=bent_normal_green, ao_rescale=ao_rescale)
        warn(r["warnings"])
        w, h = r["size"]
        say(f"wrote {out} (relief, {w}x{h}, depth scale {r['depth_scale']:g}, AO {r['ao']}, {bits_word(r['bits'])})"
            + (f" and {outs['--contact-sheet']}" if outs["--contact-sheet"] else ""))
        extra = [p for p in r["written"] if p not in (str(out), str(outs["--contact-sheet"]))]
        if extra:
            kinds = [w for w, p in (("bent normal (" + bent_normal_green + ")", outs["--bent-normal"]),
                                    ("horizons", outs["--horizons"]), ("curvature", outs["--curvature"])) if p]
            say(f"wrote {', '.join(extra)} ({', '.join(kinds)} of {depth})")


@cli.command()
@click.argument("layers", nargs=-1, required=True, metavar="LAYER...")
@output_option
@click.option("--size", default=None, metavar="WxH", help="Output size (N for N x N). Default: the first layer's.")
@click.option("--ao", type=click.Choice(AO_MODES), default="multiply", show_default=True,
              help="Merge the layers' AO by product or minimum, or bake it from the combined depth.")
@click.option("--ao-rescale", is_flag=True,
              help="Before multiply/min, bring each layer's AO to its depth in the result (Eq. 6, "
                   "k = weight share x tile factor).")
@click.option("--normals", type=click.Choice(NORMAL_MODES), default="weighted",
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
    from ..tasks import combine as task

    r = task.combine(list(layers), output, size=size, ao=ao, normals=normals, allow_seams=allow_seams,
                     bits=bits, ao_rescale=ao_rescale, sheet=sheet)
    warn(r["warnings"] + ([] if r["seamless"] else ["fractional tile factor: the result does not tile (--allow-seams)"]))
    w, h = r["size"]
    extra = f", skipped {', '.join(r['skipped'])}" if r["skipped"] else ""
    say(f"wrote {output} (meta-relief, {w}x{h}, {r['layers']} layer{'s' if r['layers'] != 1 else ''}{extra}, "
         f"depth scale {r['depth_scale']:g}, normals {normals}, AO {ao}{' + Eq. 6' if ao_rescale else ''}, "
         f"{bits_word(r['bits'])})" + (f" and {sheet}" if sheet else ""))


@cli.command()
@click.argument("reliefs", nargs=-1, required=True, metavar="RELIEF...")
@click.option("--out-dir", "out_dir", default=None, metavar="DIR",
              help="Write the outputs into DIR (made if missing).")
@click.option("--normal", default=None, metavar="FILE", help="Write the normal map (RGB) here.")
@click.option("--depth", default=None, metavar="FILE", help="Write the depth map (or height, --height) here.")
@click.option("--ao", default=None, metavar="FILE", help="Write the AO map here.")
@click.option("--green", type=click.Choice(GREEN_CHOICES), default="opengl", show_default=True,
              help="Green convention of the written normal map: opengl = Y+ (Blender, Unity, Godot), "
                   "directx = Y- (Unreal).")
@click.option("--height", is_flag=True, help="Write height (white = high) instead of depth.")
@extra_output_options("the texture's depth", "baked at its recorded depth scale")
@bits_option
@keep_going_option("reliefs")
def unpack(reliefs, out_dir, normal, depth, ao, green, height, bent_normal, horizons, curvature, bits):
    """Write a relief texture's normal, depth (or height) and AO as separate maps for engines.

    Several RELIEF files: give the outputs as patterns ({stem}, {name}, {dir} of each texture,
    e.g. --normal '{stem}_n.png'), relative to --out-dir DIR if given.
    """
    from ..errors import UsageError
    from ..tasks import combine as task

    if given("green") and normal is None and bent_normal is None:
        raise UsageError(f"--green {green} is the convention of the written normals: give --normal or --bent-normal too")
    if height and depth is None:
        raise UsageError("--height writes the depth as a height map: give --depth FILE too")
    jobs = batch_plan(reliefs, {"--normal": normal, "--depth": depth, "--ao": ao, "--bent-normal": bent_normal,
                                "--horizons": horizons, "--curvature": curvature}, out_dir,
                      example="{stem}_normal.png")
    for relief, outs in jobs:
        r = task.unpack(relief, normal=outs["--normal"], depth=outs["--depth"], ao=outs["--ao"], green=green,
                        height=height, bits=bits, bent_normal=outs["--bent-normal"], horizons=outs["--horizons"],
                        curvature=outs["--curvature"])
        warn(r["warnings"])
        say(f"wrote {', '.join(r['written'])}")
