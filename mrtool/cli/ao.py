"""Ambient-occlusion commands: bake-ao (paper Section IV) and rescale-ao (Eq. 6)."""

from __future__ import annotations

import click

from .app import cli
from .options import (
    AO_DIRECTIONS,
    HORIZON_MODES,
    batch_output_options,
    batch_plan,
    bits_option,
    bits_word,
    depth_scale_option,
    extra_output_options,
    given,
    green_option,
    keep_going_option,
    say,
    scheduler_option,
    warn,
)


@cli.command("bake-ao")
@click.argument("depths", nargs=-1, required=True, metavar="DEPTH...")
@batch_output_options("{stem}_ao.png")
@depth_scale_option(required=True)
@click.option("--directions", type=int, default=AO_DIRECTIONS, show_default=True, metavar="N",
              help="Azimuths of the horizon polygon (the paper: 50, 7.2 degrees apart).")
@click.option("--no-filter", "no_filter", is_flag=True,
              help="Skip the low-pass filter (3x3 binomial, applied only where AO < 1).")
@click.option("--height", is_flag=True, help="DEPTH is a height map (white = high).")
@click.option("--channel", default=None, metavar="NAME", help="Read depth from this channel.")
@bits_option
@click.option("--side-by-side", "side_by_side", default=None, metavar="FILE",
              help="Also write an 8-bit picture of depth (black = top) | AO, for looking at (with the bent "
                   "normal and curvature asked for: those panels too).")
@scheduler_option
@extra_output_options("the depth", "from the same sweep as the AO")
@click.option("--horizon-azimuths", "horizon_azimuths", type=click.Choice(HORIZON_MODES), default="compass",
              show_default=True,
              help="compass: exactly 0, 45, ... 315 degrees, every texel within 0.5 degrees of the exact horizon "
                   "(at D = 50 six of them cost an extra sweep each); swept: the bake's own azimuths nearest to "
                   "them, copied from its sweep (no extra cost; up to half a direction step off, recorded in the "
                   "file; single texels several degrees off, docs/ao.md).")
@green_option
@click.option("--curvature-radius", "curvature_radius", type=float, default=None, metavar="TEXELS",
              help="Radius of curvature that saturates the mask to 0 or 1 (default 1 texel).")
@keep_going_option("depths")
def bake_ao(depths, output, out_dir, depth_scale, directions, no_filter, height, channel, bits, side_by_side,
            scheduler, bent_normal, horizons, horizon_azimuths, green, curvature, curvature_radius):
    """Bake texture-space ambient occlusion (paper Section IV) from a depth map.

    DEPTH is a grey depth map, a packed relief texture (its A channel) or, with --height, a height
    map. The output is a grey AO map (1 = open sky) recording the depth scale, the direction count
    and whether it was filtered. Horizons are exact over the whole tiling.

    Several DEPTH files are baked one after the other in this process: -o '{stem}_ao.png' or
    --out-dir DIR names each output (and --side-by-side, --bent-normal, --horizons, --curvature
    take patterns the same way).
    """
    import time

    from ..errors import UsageError
    from ..farm.scheduler import resolve
    from ..tasks import ao as task

    if bent_normal is None and given("green"):
        raise UsageError(f"--green {green} is the bent normal's convention: give --bent-normal FILE too")
    if horizons is None and given("horizon_azimuths"):
        raise UsageError(f"--horizon-azimuths {horizon_azimuths} chooses how the horizon map is made: give "
                         "--horizons FILE too")

    jobs = batch_plan(depths, {"-o": output, "--side-by-side": side_by_side, "--bent-normal": bent_normal,
                               "--horizons": horizons, "--curvature": curvature}, out_dir, main="-o",
                      example="{stem}_ao.png")
    spec = resolve(scheduler)
    bake = bake_outputs = None
    if spec is not None:
        from ..farm.ao import baker, outputs_baker

        bake, bake_outputs = baker(spec), outputs_baker(spec)
    for depth, outs in jobs:
        t0 = time.perf_counter()
        out, sbs, bent, hor, curv = (outs[k] for k in ("-o", "--side-by-side", "--bent-normal", "--horizons",
                                                       "--curvature"))
        r = task.bake_ao(depth, out, depth_scale=depth_scale, directions=directions,
                         filtered=not no_filter, height=height, channel=channel, bits=bits,
                         side_by_side=sbs, bake=bake, bent_normal=bent,
                         horizons=hor, green=green, curvature=curv, curvature_radius=curvature_radius,
                         horizon_azimuths=horizon_azimuths, bake_outputs=bake_outputs)
        warn(r["warnings"])
        w, h = r["size"]
        say(f"wrote {out} (AO {w}x{h}, depth scale {r['depth_scale']:g}, {r['directions']} directions, "
            f"{'filtered' if r['filtered'] else 'unfiltered'}, {bits_word(r['bits'])}; min {r['min']:.3f}, "
            f"mean {r['mean']:.3f}; {time.perf_counter() - t0:.2f} s)"
            + (f"; and {sbs} (side by side)" if sbs else ""))
        if bent:
            say(f"wrote {bent} (bent normal, {green}; mean tilt {r['bent_tilt_deg']:.2f} deg)")
        if hor:
            files = [p for p in r["written"] if p not in (out, bent, curv, sbs)]
            say(f"wrote {', '.join(files)} (horizons at 8 azimuths, sin(elevation); highest "
                f"{r['horizon_max_deg']:.1f} deg)")
        if curv:
            lo, hi = r["curvature_range"]
            say(f"wrote {curv} (curvature, 0.5 = flat; range {lo:.3f} to {hi:.3f})")


@cli.command("curvature")
@click.argument("depths", nargs=-1, required=True, metavar="DEPTH...")
@batch_output_options("{stem}_curvature.png")
@depth_scale_option(required=True)
@click.option("--radius", type=float, default=None, metavar="TEXELS",
              help="Radius of curvature that saturates the mask to 0 (concave) or 1 (convex); default 1 texel.")
@click.option("--height", is_flag=True, help="DEPTH is a height map (white = high).")
@click.option("--channel", default=None, metavar="NAME", help="Read depth from this channel.")
@bits_option
@keep_going_option("depths")
def curvature(depths, output, out_dir, depth_scale, radius, height, channel, bits):
    """Write the curvature mask of a depth map: signed mean curvature of the relief at its depth
    scale, 0.5 = flat, brighter where convex (edges, bumps), darker where concave (cavities).
    Several DEPTH files: -o PATTERN or --out-dir DIR."""
    from ..tasks import ao as task

    for depth, outs in batch_plan(depths, {"-o": output}, out_dir, main="-o", example="{stem}_curvature.png"):
        out = outs["-o"]
        r = task.curvature(depth, out, depth_scale=depth_scale, radius=radius, height=height, channel=channel,
                           bits=bits)
        w, h = r["size"]
        say(f"wrote {out} (curvature {w}x{h}, depth scale {r['depth_scale']:g}, radius {r['radius']:g} texels, "
            f"{bits_word(r['bits'])}; range {r['min']:.3f} to {r['max']:.3f})")




@cli.command("rescale-ao")
@click.argument("ao_maps", nargs=-1, required=True, metavar="AO...")
@batch_output_options("{stem}_rescaled.png")
@click.option("--scale", type=float, default=None, metavar="K",
              help="Depth scaled by K = new depth scale / baked depth scale.")
@click.option("--depth-scale", type=float, default=None, metavar="S_NEW",
              help="The new depth scale (the AO file must record the one it was baked at).")
@bits_option
@keep_going_option("ao_maps")
def rescale_ao(ao_maps, output, out_dir, scale, depth_scale, bits):
    """Update an AO map for a new relief depth with the paper's Eq. 6:
    AO' = AO / (K^2 (1 - AO) + AO). Several AO files: -o PATTERN or --out-dir DIR.

    A horizon map (bake-ao --horizons: the EXR, or each of NAME_0, NAME_1) is updated exactly:
    tan(elevation) -> K tan(elevation). A bent normal cannot be: re-bake it."""
    from ..tasks import ao as task

    # an output that cannot hold its input (an 8-channel horizon map as PNG) is a usage error: found
    # for every input before any is made
    for ao_map, outs in batch_plan(ao_maps, {"-o": output}, out_dir, main="-o", example="{stem}_rescaled.png",
                                   check=lambda src, outs: task.rescale_output_problem(src, outs["-o"])):
        out = outs["-o"]
        r = task.rescale_ao(ao_map, out, scale=scale, depth_scale=depth_scale, bits=bits)
        new = f", depth scale now {r['depth_scale']:g}" if r["depth_scale"] is not None else ""
        what = "horizon map, tan(elevation)" if r.get("kind") == "horizon" else "AO"
        say(f"wrote {out} ({what} rescaled by K = {r['scale']:g}{new}; min {r['min']:.3f}, mean {r['mean']:.3f})")
