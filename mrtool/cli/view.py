"""The runtime commands: `mrtool view` (a self-contained WebGL2 page) and `mrtool shader` (the
GLSL pair for engines), issue 16."""

from __future__ import annotations

import click

from .app import cli
from .options import parse_vec3, say, warn


@cli.command()
@click.argument("relief", metavar="RELIEF")
@click.option("-o", "--output", "output", required=True, metavar="PAGE.html", help="The HTML page to write.")
@click.option("--color", metavar="C", default=None, help="Albedo texture (sRGB), tiled like the base layer. Default: neutral grey.")
@click.option("--layer", "layers", multiple=True, metavar="PATH[:wn=..,wd=..,tile=..]",
              help="Add a relief layer, combined per sample (Eq. 1 and 2); up to 3, repeatable.")
@click.option("--mesh", default="plane", show_default=True, metavar="plane|cube|sphere|torus|teapot|FILE.obj",
              help="Mesh to view.")
@click.option("--tile", type=float, default=1.0, show_default=True, metavar="T", help="Texture repeats per unit of the mesh's texture coordinates.")
@click.option("--eye", default=None, metavar="X,Y,Z", help="Initial camera position (default: frames the mesh).")
@click.option("--target", default=None, metavar="X,Y,Z", help="Point looked at and orbited (default: the mesh's centre).")
@click.option("--up", default=None, metavar="X,Y,Z", help="Up vector (default +z; +y when looking along z).")
@click.option("--fov", type=float, default=None, metavar="DEG", help="Vertical field of view in degrees (default 40).")
@click.option("--light", default=None, metavar="X,Y,Z", help="Initial direction towards the light (default: upper left, as preview).")
@click.option("--depth-scale", type=float, default=None, metavar="S", help="Initial relief depth in tile widths (default: the texture's; AO follows by Eq. 6).")
@click.option("--no-ao", "no_ao", is_flag=True, help="Start with ambient occlusion off.")
@click.option("--no-shadows", "no_shadows", is_flag=True, help="Start with self-shadowing off.")
@click.option("--search", type=click.Choice(("exact", "linear")), default="exact", show_default=True,
              help="Initial search: exact (maximum-mipmap walk) or linear + binary (Policarpo 2005).")
@click.option("--steps", type=int, default=None, metavar="N", help="Linear search steps (default 32).")
@click.option("--refine", type=int, default=None, metavar="N", help="Binary refinement steps (default 6).")
def view(relief, output, color, layers, mesh, tile, eye, target, up, fov, light, depth_scale, no_ao,
         no_shadows, search, steps, refine):
    """Write one self-contained HTML page (offline, WebGL2) that shows the relief on a mesh: orbit
    with the mouse, sliders for depth scale, layer weights and tiles, light; the URL fragment fixes
    a view (docs/runtime.md)."""
    from ..tasks import view as task

    r = task.view(
        relief, output, color=color, layers=layers, mesh=mesh, tile=tile, eye=parse_vec3(eye, "--eye"),
        target=parse_vec3(target, "--target"), up=parse_vec3(up, "--up"), fov=fov,
        light=parse_vec3(light, "--light"), depth_scale=depth_scale, ao=not no_ao,
        shadows=not no_shadows, search=search, steps=steps, refine=refine,
    )
    say(f"wrote {output} ({r['bytes'] / 1e6:.1f} MB, {r['layers']} layer{'s' if r['layers'] != 1 else ''}; "
        "open it in a browser with WebGL2)")
    warn(r["warnings"])


@cli.command()
@click.option("-o", "--output", "outdir", required=True, metavar="DIR", help="Folder to write the shader files into (created if missing).")
def shader(outdir):
    """Write the meta-relief GLSL ES 3.00 shader pair (meta_relief.vert, meta_relief.frag) for an
    engine; their header says the texture layout, uniforms and conventions (docs/runtime.md)."""
    from ..tasks import view as task

    r = task.shader(outdir)
    say(f"wrote {', '.join(r['written'])}")
