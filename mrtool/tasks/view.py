"""``mrtool view`` and ``mrtool shader``: the paper's runtime as a self-contained WebGL2 page, and the
shader pair for engines (docs/runtime.md)."""

from __future__ import annotations

import os

from ..io import grouped_outputs
from .preview import TEAPOT_FILE, load_albedo, load_layer, load_mesh, mesh_warnings


def view(src, out, *, color=None, layers=(), mesh="plane", tile=1.0, eye=None, target=None, up=None,
         fov=None, light=None, depth_scale=None, ao=True, shadows=True, search="exact", steps=None,
         refine=None) -> dict:
    """Write ``out``: one HTML file viewing ``src`` (+ ``layers`` specs ``PATH[:wn=,wd=,tile=]``) on
    ``mesh``, working offline. Every layer is embedded whole (normal, depth, AO), so the page's
    weight sliders can bring back a layer given with wn or wd = 0; one with both 0 is not read.
    Returns the files written and read and the page's size in bytes."""
    from .. import io
    from .. import view as V
    from ..errors import UsageError
    from ..layers import parse_layer_spec

    fmt_ext = os.path.splitext(str(out))[1].lower()
    if fmt_ext not in (".html", ".htm"):
        raise UsageError(f"-o {out}: the page is HTML; give a .html file")
    specs_all = [parse_layer_spec(s) if isinstance(s, str) else s for s in layers]
    io.check_outputs({"-o": out}, {"RELIEF": src, "--color": color,
                                   **{f"--layer {i + 1}": s.path for i, s in enumerate(specs_all)}})
    if depth_scale is not None:
        from ..maps import check_depth_scale

        depth_scale = check_depth_scale(depth_scale, "--depth-scale")
    specs = [s for s in specs_all if not s.unused]
    if len(specs) + 1 > V.MAX_LAYERS:
        raise UsageError(f"{len(specs)} --layer options: the shader takes at most {V.MAX_LAYERS - 1} "
                         "besides the base")

    once = io.read_once()   # a layer that is the base (or another layer) again is read once

    def load(path, wn, wd, layer_tile):
        ly = load_layer(path, wn=1.0, wd=1.0, tile=layer_tile, use_ao=True, name=str(path),
                         depth_scale=depth_scale, read=once)
        ly.wn, ly.wd = wn, wd
        return ly

    stack = [load(src, 1.0, 1.0, 1.0)] + [load(s.path, s.wn, s.wd, s.tile) for s in specs]
    read = [str(src)] + [str(s.path) for s in specs]
    albedo, albedo_linear = load_albedo(color)
    if color is not None:
        read.append(str(color))
    m = load_mesh(mesh, {})
    if mesh == "teapot":
        read.append(TEAPOT_FILE)
    page = V.build_page(stack, m, color=albedo, color_linear=albedo_linear, tile=tile, eye=eye,
                        target=target, up=up, fov=fov, light=light, depth_scale=depth_scale, ao=ao,
                        shadows=shadows, search=search, steps=steps, refine=refine,
                        title=f"{os.path.basename(str(src))} on {os.path.basename(str(mesh))}")
    io.write_text(out, page)
    return {"written": [str(out)], "read": read, "bytes": len(page.encode("utf-8")),
            "layers": len(stack), "warnings": mesh_warnings([m])}


@grouped_outputs
def shader(outdir) -> dict:
    """Write the shader pair (``meta_relief.vert``, ``meta_relief.frag``) into ``outdir`` (created
    when missing, with its missing parents, as a batch's --out-dir is)."""
    from .. import io
    from .. import view as V
    from ..errors import OutputError

    outdir = os.fspath(outdir)
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        raise OutputError(f"-o {outdir}: exists and is not a folder")
    if not os.path.isdir(outdir):
        above = os.path.dirname(os.path.abspath(outdir))
        while not os.path.exists(above):
            above = os.path.dirname(above)
        if not os.path.isdir(above):
            raise OutputError(f"-o {outdir}: {above} is a file, not a folder")
        try:
            os.makedirs(outdir, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"-o {outdir}: cannot create the folder ({exc.strerror})") from None
    files = V.shader_files()
    for name in files:  # check every output before writing any
        io.check_writable(os.path.join(outdir, name))
    written = [str(io.write_text(os.path.join(outdir, name), text)) for name, text in files.items()]
    return {"written": written}
