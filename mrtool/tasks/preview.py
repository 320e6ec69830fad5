"""``mrtool preview``: render a relief or meta-relief texture (and runtime layer stacks) on a mesh."""

from __future__ import annotations

import os
import time

from ..io import grouped_outputs

#: The teapot's Bezier patches, shipped in the package (see mrtool/data/LICENSES.md).
TEAPOT_FILE = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data", "teapot_bezier.json")


def load_layer(path, *, wn, wd, tile, use_ao, name, depth_scale=None, read=None):
    """Read one packed relief texture (or a grey depth map) into a render Layer.

    Only what the render needs is kept: no normal when wn = 0, no depth when wd = 0, no AO when
    AO is off. ``read``: the task's :func:`mrtool.io.read_once` (default: read the file).
    """
    from .. import io, maps
    from ..errors import InputError
    from ..layers import Layer

    img = (read or io.read_image)(path)
    io.check_finite(img.pixels, path)
    ds = img.metadata.get("depth_scale")
    maps.check_kind(img, maps.DEPTH_KINDS, "a packed relief texture or a grey depth map")
    nch = img.pixels.shape[2]
    if nch == 4:
        normal, ao, depth = maps.relief_from_image(img)
    elif nch in (1, 2, 3):
        # a grey map is depth (0 = top) unless its metadata says height (docs/conventions.md)
        depth = maps.depth_from_image(img)
        ds = ds or depth_scale
        if not ds:
            raise InputError(f"{path}: a grey depth map without mrtool:depth_scale; give --depth-scale, "
                             "or pack it into a relief texture (mrtool pack)")
        normal = maps.normals_from_depth(depth, ds) if wn > 0 else None
        ao = None
    else:
        raise InputError(f"{path}: {nch} channels ({', '.join(img.channels)}); expected {maps.RELIEF_WORDS} "
                         "or a grey depth map")
    if depth is not None:
        maps.check_unit_range(depth, path, "depth", "depth (0 = top, 1 = deepest)")
    return Layer(
        normal=normal if wn > 0 else None,
        depth=depth if wd > 0 else None,
        ao=ao if (use_ao and wd > 0) else None,
        depth_scale=ds, wn=wn, wd=wd, tile=tile, name=name,
    )


def load_albedo(color):
    """The colour texture at path ``color`` (None: none): (pixels, linear) where linear says the
    file holds linear light rather than sRGB codes (``mrtool.io.is_srgb_encoded``: its colour space,
    else half/float pixels)."""
    if color is None:
        return None, False
    from .. import io, maps

    cimg = io.read_image(color)
    maps.check_kind(cimg, maps.ALBEDO_KINDS, f"{maps.ALBEDO_WORDS} for --color")
    io.check_finite(cimg.pixels, color)
    return cimg.pixels, not io.is_srgb_encoded(cimg)


def load_mesh(name, cache):
    from .. import io
    from ..errors import UsageError
    from ..preview import meshes

    if name in cache:
        return cache[name]
    if name in meshes.BUILTIN_MESHES:
        patches = io.read_bezier_patches(TEAPOT_FILE) if name == "teapot" else None
        m = meshes.builtin(name, patches)
    elif str(name).lower().endswith(".obj"):
        d = io.read_obj_mesh(name)
        m = meshes.from_arrays(d["positions"], d["uv"], d["triangles"], d["normals"], name=str(name))
    else:
        raise UsageError(f"--mesh {name!r}: expected one of {', '.join(meshes.BUILTIN_MESHES)} or a FILE.obj")
    cache[name] = m
    return m


def mesh_warnings(meshes) -> list[str]:
    """A warning for each mesh with triangles that have no texture frame (mrtool.preview.meshes:
    their texture coordinates cover no area, so the texture is smeared across them)."""
    out = []
    for m in meshes:
        k = m.flat_uv_triangles
        if k:
            out.append(f"{m.name}: {k} of {len(m.triangles)} triangle{'s' if len(m.triangles) != 1 else ''} "
                       f"{'have' if k != 1 else 'has'} texture coordinates that cover no area (all three "
                       "corners on one point or line): the texture is smeared across "
                       f"{'them' if k != 1 else 'it'} (the few texels at that point, stretched along the view); give "
                       "the mesh a UV unwrap there")
    return out


def _shadows_param(shadows):
    """How the metadata records ``shadows``: True / False as before, "horizon" by name."""
    if shadows in ("ray", "off"):
        return shadows == "ray"
    return shadows if shadows == "horizon" else bool(shadows)


@grouped_outputs
def preview(src, out, *, color=None, layers=(), mesh="plane", size=(512, 512), tile=1.0, eye=None,
            target=None, up=None, fov=None, light=None, depth_scale=None, ao=True, shadows=True,
            search="exact", steps=None, refine=None, spp=1, aov=None, stats=False, sweep=None,
            light_azimuth=0.0) -> dict:
    """Render ``src`` (packed relief or meta-relief texture) on ``mesh`` to the image ``out``.

    ``layers``: extra layer specs ``PATH[:wn=W,wd=W,tile=T]`` combined per sample (Eq. 1 and 2);
    ``src`` is the base layer (wn = wd = 1, tile 1). ``aov``: an .exr path for the u, v, depth, hit
    channels. ``light_azimuth``: degrees the light turns about the up axis (``mrtool.preview.render.render``).
    ``sweep``: ``NAME=V1,V2,...`` renders a labelled grid instead. Returns the files
    written and read (for incremental builds), the image size and the stage times (seconds).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    from .. import io, maps
    from ..errors import UsageError
    from ..layers import parse_layer_spec
    from ..preview import render as R
    from ..preview import shading
    from ..preview.sweep import parse_sweep

    times = {"import_s": time.perf_counter() - t0, "import_cpu_s": time.process_time() - c0}
    # Fail on bad output paths and option values before any work.
    fmt, _ = io.output_format(out)
    if depth_scale is not None:
        depth_scale = maps.check_depth_scale(depth_scale, "--depth-scale")
    if aov is not None:
        afmt, _ = io.output_format(aov)
        if afmt != "openexr":
            raise UsageError(f"--aov {aov}: AOVs are float channels; give an .exr file")
    sweep_spec = parse_sweep(sweep) if sweep else None
    if sweep_spec and aov:
        raise UsageError("--aov and --sweep cannot be combined: a sweep image has no single set of AOVs")
    specs = [parse_layer_spec(s) if isinstance(s, str) else s for s in layers]
    mesh_file = mesh if isinstance(mesh, str) and mesh.lower().endswith(".obj") else None
    io.check_outputs({"-o": out, "--aov": aov},
                     {"RELIEF": src, "--color": color, "--mesh": mesh_file,
                      **{f"--layer {i + 1}": sp.path for i, sp in enumerate(specs)}})
    sweep_ao = sweep_spec is not None and sweep_spec[1] == "ao" and any(sweep_spec[2])

    t, c = time.perf_counter(), time.process_time()
    once = io.read_once()   # a layer that is the base (or another layer) again is read once
    base = load_layer(src, wn=1.0, wd=1.0, tile=1.0, use_ao=ao or sweep_ao, name=str(src),
                       depth_scale=depth_scale, read=once)
    stack = [base]
    read = [str(src)]
    for spec in specs:
        if spec.unused:
            continue  # zero weights: never read
        read.append(str(spec.path))
        stack.append(load_layer(spec.path, wn=spec.wn, wd=spec.wd, tile=spec.tile,
                                 use_ao=ao or sweep_ao, name=spec.path, depth_scale=depth_scale, read=once))
    albedo, albedo_linear = load_albedo(color)
    if color is not None:
        read.append(str(color))
    times["read_s"] = time.perf_counter() - t
    times["read_cpu_s"] = time.process_time() - c

    t, c = time.perf_counter(), time.process_time()
    cache: dict = {}
    m = load_mesh(mesh, cache)
    if sweep_spec and sweep_spec[1] == "mesh":
        for v in sweep_spec[2]:
            load_mesh(v, cache)
    read += [TEAPOT_FILE if n == "teapot" else str(n) for n in cache if n == "teapot" or str(n).lower().endswith(".obj")]
    times["mesh_s"] = time.perf_counter() - t
    times["mesh_cpu_s"] = time.process_time() - c

    result = R.render_preview(
        stack, m, sweep=sweep_spec, meshes=cache, color=albedo, color_linear=albedo_linear,
        size=size, tile=tile, eye=eye, target=target, up=up, fov=fov, light=light,
        depth_scale=depth_scale, ao=ao, shadows=shadows, search=search, steps=steps,
        refine=refine, spp=spp, aov=aov is not None, light_azimuth=light_azimuth,
    )

    t, c = time.perf_counter(), time.process_time()
    params = {
        # basenames only: output bytes must not depend on where the inputs live (docs/conventions.md)
        "relief": os.path.basename(str(src)),
        "layers": [f"{os.path.basename(s.path)}:wn={s.wn:g},wd={s.wd:g},tile={s.tile:g}" for s in specs],
        "mesh": os.path.basename(str(mesh)),
        "size": list(size), "tile": tile, "depth_scale": result.stats.get("depth_scale"),
        "ao": bool(ao), "shadows": _shadows_param(shadows), "search": search, "steps": steps, "refine": refine,
        "spp": spp, "sweep": sweep,
    }
    if light_azimuth:
        params["light_azimuth"] = light_azimuth
    if fmt == "openexr":
        io.write_image(out, shading.srgb_to_linear(result.image), bits="half",
                       metadata={"kind": "color", "params": params}, colorspace=io.LINEAR)
        bits = "half"
    else:
        bits = "8" if fmt in ("png", "jpeg") else "16"
        io.write_image(out, result.image, bits=bits, metadata={"kind": "color", "params": params},
                       colorspace=io.SRGB)
    written = [str(out)]
    if aov is not None:
        io.write_image(aov, result.aov, bits="float", channels=("u", "v", "depth", "hit"),
                       metadata={"kind": "aov", "params": params})
        written.append(str(aov))
    times["write_s"] = time.perf_counter() - t
    times["write_cpu_s"] = time.process_time() - c
    st = dict(result.stats)
    st.update(times)
    st["total_s"] = time.perf_counter() - t0
    st["total_cpu_s"] = time.process_time() - c0
    warnings = mesh_warnings(cache.values())
    if st["pixels_covered"] == 0:
        warnings.append("the picture shows nothing of the mesh (no pixel covered): the camera looks away "
                        "from it or is too far from it (--eye, --target), or its triangles have no area")
    return {"written": written, "read": read, "size": [int(result.image.shape[1]), int(result.image.shape[0])],
            "bits": bits, "stats": st, "warnings": warnings}
