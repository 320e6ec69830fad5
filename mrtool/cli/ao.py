"""Ambient-occlusion commands: bake-ao (paper Section IV) and rescale-ao (Eq. 6)."""

from __future__ import annotations

import click

from .app import cli
from .options import bits_option, bits_word, output_option, say, scheduler_option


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

    from ..farm.scheduler import resolve
    from ..tasks import ao as task

    t0 = time.perf_counter()
    r = task.bake_ao(depth, output, depth_scale=depth_scale, directions=directions,
                     filtered=not no_filter, height=height, channel=channel, bits=bits,
                     side_by_side=side_by_side, scheduler=resolve(scheduler))
    w, h = r["size"]
    say(f"wrote {output} (AO {w}x{h}, depth scale {r['depth_scale']:g}, {r['directions']} directions, "
         f"{'filtered' if r['filtered'] else 'unfiltered'}, {bits_word(r['bits'])}; min {r['min']:.3f}, "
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
    from ..tasks import ao as task

    r = task.rescale_ao(ao_map, output, scale=scale, depth_scale=depth_scale, bits=bits)
    new = f", depth scale now {r['depth_scale']:g}" if r["depth_scale"] is not None else ""
    say(f"wrote {output} (AO rescaled by K = {r['scale']:g}{new}; min {r['min']:.3f}, mean {r['mean']:.3f})")
