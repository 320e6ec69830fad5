"""The preview command: render a relief texture on a mesh."""

from __future__ import annotations

import click

from ..choices import SWEEPABLE
from ..errors import parse_size
from .app import cli
from .options import given, output_option, parse_vec3, say, warn

#: What --sweep can vary (mrtool.choices: mrtool.preview.sweep loads numpy, which --help must not).
SWEEP_NAMES = tuple(SWEEPABLE)

@cli.command()
@click.argument("relief", metavar="RELIEF")
@output_option
@click.option("--color", metavar="C", default=None, help="Albedo texture (sRGB), tiled like the base layer. Default: neutral grey.")
@click.option("--layer", "layers", multiple=True, metavar="PATH[:wn=..,wd=..,tile=..]",
              help="Add a relief layer, combined per sample (Eq. 1 and 2); repeatable.")
@click.option("--mesh", default="plane", show_default=True, metavar="plane|cube|sphere|torus|teapot|FILE.obj",
              help="Mesh to render on.")
@click.option("--size", default="512x512", show_default=True, metavar="WxH", help="Image size in pixels (N for N x N).")
@click.option("--tile", type=float, default=1.0, show_default=True, metavar="T", help="Texture repeats per unit of the mesh's texture coordinates.")
@click.option("--eye", default=None, metavar="X,Y,Z", help="Camera position (default: frames the mesh).")
@click.option("--target", default=None, metavar="X,Y,Z", help="Point looked at (default: the mesh's centre).")
@click.option("--up", default=None, metavar="X,Y,Z", help="Up vector (default +z; +y when looking along z).")
@click.option("--fov", type=float, default=None, metavar="DEG", help="Vertical field of view in degrees (default 40).")
@click.option("--light", default=None, metavar="X,Y,Z", help="Direction towards the light (default: upper left).")
@click.option("--light-azimuth", "light_azimuth", type=float, default=0.0, metavar="DEG",
              help="Turn the light (--light, or the default) about the up axis by DEG degrees, counter-clockwise "
                   "seen from above; --sweep light-azimuth=0,90,180,270 lights the relief from four sides.")
@click.option("--depth-scale", type=float, default=None, metavar="S", help="Relief depth in tile widths (default: the texture's; AO follows by Eq. 6).")
@click.option("--no-ao", "no_ao", is_flag=True, help="Ignore ambient occlusion.")
@click.option("--no-shadows", "no_shadows", is_flag=True, help="No self-shadowing (same as --shadows off).")
@click.option("--shadows", "shadows", type=click.Choice(("ray", "horizon", "off")), default="ray", show_default=True,
              help="Self-shadowing: ray = a shadow ray through the relief; horizon = the 8-azimuth horizon map "
                   "(baked from the depth, Sloan and Cohen 2000; one relief layer); off.")
@click.option("--search", type=click.Choice(("exact", "linear")), default="exact", show_default=True,
              help="exact: maximum-mipmap traversal, misses nothing; linear: linear + binary search (Policarpo 2005).")
@click.option("--steps", type=int, default=None, metavar="N", help="Linear search steps (default 32).")
@click.option("--refine", type=int, default=None, metavar="N", help="Binary refinement steps after the linear search (default 6).")
@click.option("--spp", type=int, default=1, show_default=True, metavar="N", help="Samples per pixel: 1, 4, 9, 16, ...")
@click.option("--aov", default=None, metavar="FILE.exr", help="Also write float channels u, v, depth, hit.")
@click.option("--stats", is_flag=True, help="Print the time of each stage.")
@click.option("--sweep", default=None, metavar="NAME=V1,V2,...", help=f"Render a labelled grid over one parameter ({', '.join(SWEEP_NAMES)}).")
def preview(relief, output, color, layers, mesh, size, tile, eye, target, up, fov, light, depth_scale,
            no_ao, no_shadows, shadows, search, steps, refine, spp, aov, stats, sweep, light_azimuth):
    """Render a relief or meta-relief texture on a mesh (software renderer, no GPU)."""
    from ..errors import UsageError
    from ..tasks import preview as task

    # the exact search walks the maximum mipmap: no steps to set (unless a sweep tries the linear one)
    linear_somewhere = search == "linear" or (sweep or "").replace(" ", "").startswith("search=")
    for name in ("steps", "refine"):
        if given(name) and not linear_somewhere:
            raise UsageError(f"--{name} sets the linear search; the {search} search (the default) has no steps: "
                             "add --search linear, or drop it")
    if no_shadows and given("shadows") and shadows != "off":
        raise UsageError(f"--no-shadows and --shadows {shadows} contradict each other: give one")
    r = task.preview(
        relief, output, color=color, layers=layers, mesh=mesh, size=parse_size(size, "--size"), tile=tile,
        eye=parse_vec3(eye, "--eye"), target=parse_vec3(target, "--target"), up=parse_vec3(up, "--up"),
        fov=fov, light=parse_vec3(light, "--light"), depth_scale=depth_scale, ao=not no_ao,
        shadows="off" if no_shadows else shadows, search=search, steps=steps, refine=refine, spp=spp, aov=aov,
        stats=stats, sweep=sweep, light_azimuth=light_azimuth,
    )
    st = r["stats"]
    if "note" in st:
        say(f"note: {st['note']}")
    say(f"wrote {', '.join(r['written'])} ({r['size'][0]}x{r['size'][1]}, {st['pixels_covered']} pixels covered)")
    warn(r["warnings"])
    if stats:
        say(f"  {'stage':>8}  {'wall ms':>8}  {'cpu ms':>8}")
        for key in ("import", "read", "mesh", "prepare", "raster", "shade", "resolve", "write", "render", "total"):
            if f"{key}_s" in st:
                say(f"  {key:>8}  {st[key + '_s'] * 1000:8.1f}  {st.get(key + '_cpu_s', float('nan')) * 1000:8.1f}")
        say(f"  render = prepare + raster + shade + resolve; "
             f"total = the task after Python started; "
             f"{st['samples']} samples, {st['shadow_rays']} shadow rays")
