"""The paper's runtime on a GPU: the meta-relief shader pair and the self-contained ``mrtool view`` page.

The shaders (``mrtool/shaders/meta_relief.vert`` and ``.frag``, WebGL2 / GLSL ES 3.00) implement the
same contract as ``mrtool preview`` (``mrtool/preview/relief.py``, kernels in ``mrtool/_native/relief.c``): tangent frame, camera,
intersection (exact maximum-mipmap walk or linear + binary search), Eq. 1 normals, Eq. 2 depth by
combine's weights, AO with Eq. 6 for the current depth scale, self-shadows, Lambert + Blinn-Phong.
docs/runtime.md describes the inputs.

:func:`build_page` returns one HTML file that works offline: the shaders, the page script
(``mrtool/shaders/view.js``), the mesh and the textures embedded at full precision (8-bit data as
uint8, 16-bit data as uint16, anything else as float32, little-endian, base64), decoded in the page
into float32 textures: 16-bit depth never goes through an 8-bit image decode.
"""

from __future__ import annotations

import base64
import json
import os
from importlib import resources

import numpy as np

from mrtool.errors import UsageError
from mrtool.preview import FOV_RANGE

#: Most layers the shader takes (the number of sampler pairs it declares).
MAX_LAYERS = 4
#: Shader files `mrtool shader` writes.
SHADER_FILES = ("meta_relief.vert", "meta_relief.frag")
#: Largest texture side the page accepts: its atlases are 1.5 x 2 times a layer's size, and
#: WebGL2 guarantees 2048 texels only (desktop GPUs take 16384; SwiftShader 8192).
#: Most linear-search steps the WebGL shader's loop takes (its cap, meta_relief.frag).
SHADER_MAX_STEPS = 4096
MAX_TEXTURE_SIDE = 4096


def shader_source(name: str) -> str:
    """Text of a packaged shader or page file (``mrtool/shaders/NAME``)."""
    return resources.files("mrtool").joinpath("shaders", name).read_text(encoding="utf-8")


def shader_files() -> dict[str, str]:
    """{file name: text} of the shader pair as `mrtool shader` writes it: each file's own header
    comment says the texture layout, the uniforms and the conventions (docs/runtime.md)."""
    from mrtool import __version__

    out = {}
    for name in SHADER_FILES:
        src = shader_source(name)
        first, _, rest = src.partition("\n")
        note = (f"// Written by mrtool {__version__} (`mrtool shader`). The page script that feeds it, "
                "with the atlas builder, is `mrtool view`'s output.\n")
        out[name] = f"{first}\n{note}{rest}"
    return out


def _blob(a: np.ndarray, *, unit: bool) -> dict:
    """Encode an array losslessly and small: values in [0, 1] that are exact multiples of 1/255 or
    1/65535 (what 8- and 16-bit files hold) as uint8 / uint16 with a scale, the rest as float32."""
    a = np.ascontiguousarray(a)
    if unit and a.size and np.all(np.isfinite(a)):
        f = a.astype(np.float64)
        for dtype, scale in ((np.uint8, 255), (np.uint16, 65535)):
            q = np.rint(f * scale)
            if q.min() >= 0 and q.max() <= scale and np.all(np.abs(q / scale - f) <= 2e-7):
                b = q.astype("u1" if dtype is np.uint8 else "<u2")
                return {"dtype": "u1" if dtype is np.uint8 else "u2", "scale": scale,
                        "b64": base64.b64encode(b.tobytes()).decode("ascii")}
    if a.dtype.kind in "ui":
        return {"dtype": "u4", "b64": base64.b64encode(a.astype("<u4").tobytes()).decode("ascii")}
    return {"dtype": "f4", "b64": base64.b64encode(a.astype("<f4").tobytes()).decode("ascii")}


def _fitting_size(w: int, h: int) -> tuple[int, int]:
    """``w`` x ``h`` halved until both sides fit MAX_TEXTURE_SIDE (what an error suggests)."""
    while max(w, h) > MAX_TEXTURE_SIDE:
        w, h = max(1, w // 2), max(1, h // 2)
    return w, h


def _layer_data(layer, index: int) -> dict:
    ref = next(x for x in (layer.normal, layer.depth, layer.ao) if x is not None)
    h, w = ref.shape[:2]
    if max(h, w) > MAX_TEXTURE_SIDE:
        sw, sh = _fitting_size(w, h)
        raise UsageError(f"{layer.name}: {w}x{h} is larger than the page takes ({MAX_TEXTURE_SIDE} a side); "
                         f"resample it first, e.g. mrtool combine {os.path.basename(str(layer.name))} -o smaller.png "
                         f"--size {sw}x{sh}")
    for what, a in (("normal", layer.normal), ("depth", layer.depth), ("AO", layer.ao)):
        if a is not None and a.shape[:2] != (h, w):
            raise UsageError(f"{layer.name}: its {what} map is {a.shape[1]}x{a.shape[0]}, the layer {w}x{h}")
    px = np.zeros((h, w, 4), np.float32)
    if layer.normal is not None:
        # back to the stored encoding (c + 1) / 2, so 8- and 16-bit files travel as their integers
        px[..., 0] = (np.asarray(layer.normal[..., 0], np.float32) + 1.0) * 0.5
        px[..., 1] = (np.asarray(layer.normal[..., 1], np.float32) + 1.0) * 0.5
    else:
        px[..., 0:2] = 0.5
    px[..., 2] = 1.0 if layer.ao is None else layer.ao
    px[..., 3] = 0.0 if layer.depth is None else np.clip(layer.depth, 0.0, 1.0)
    return {
        "width": int(w), "height": int(h), "name": os.path.basename(str(layer.name)) or f"layer {index}",
        "wn": float(layer.wn), "wd": float(layer.wd), "tile": float(layer.tile),
        "depth_scale": float(layer.depth_scale) if layer.depth_scale else None,
        "has_normal": layer.normal is not None, "has_depth": layer.depth is not None,
        "has_ao": layer.ao is not None, "pixels": _blob(px, unit=True),
    }


def _once(layers: list[dict]) -> list[dict]:
    """Each layer's pixels in the page once: a layer whose pixels are an earlier one's (its base
    again at another tile factor) names that layer instead (``pixels_of``), which halves such a page."""
    first: dict[tuple, int] = {}
    for i, ly in enumerate(layers):
        px = ly["pixels"]
        j = first.setdefault((ly["width"], ly["height"], px["dtype"], px.get("scale"), px["b64"]), i)
        if j != i:
            ly["pixels"] = None
            ly["pixels_of"] = j
    return layers


def _color_data(color, color_linear) -> dict:
    from mrtool.preview import shading as S

    if color is None:
        return {"width": 1, "height": 1, "channels": 1, "linear": False,
                "pixels": _blob(np.array([S.NEUTRAL_SRGB], np.float32), unit=False)}
    c = np.asarray(color, np.float32)
    if c.ndim == 2:
        c = c[..., None]
    if c.shape[2] in (1, 2):
        c = c[..., :1]
    else:
        c = c[..., :3]
    h, w, nc = c.shape
    if max(h, w) > MAX_TEXTURE_SIDE:
        sw, sh = _fitting_size(w, h)
        raise UsageError(f"--color: {w}x{h} is larger than the page takes ({MAX_TEXTURE_SIDE} a side); "
                         f"save it smaller first (halved until it fits: {sw}x{sh})")
    return {"width": int(w), "height": int(h), "channels": int(nc), "linear": bool(color_linear),
            "pixels": _blob(c, unit=not color_linear)}


def _mesh_data(mesh) -> dict:
    return {
        "position": _blob(np.asarray(mesh.positions, np.float32), unit=False),
        "uv": _blob(np.asarray(mesh.uv, np.float32), unit=False),
        "tangent": _blob(np.asarray(mesh.tangents, np.float32), unit=False),
        "bitangent": _blob(np.asarray(mesh.bitangents, np.float32), unit=False),
        "normal": _blob(np.asarray(mesh.normals, np.float32), unit=False),
        "triangles": _blob(np.asarray(mesh.triangles, np.uint32).ravel(), unit=False),
    }


def build_page(layers, mesh, *, color=None, color_linear=False, tile=1.0, eye=None, target=None,
               up=None, fov=None, light=None, depth_scale=None, ao=True, shadows=True,
               search="exact", steps=None, refine=None, title="mrtool view") -> str:
    """The HTML text of a self-contained viewer of the layer stack on ``mesh``.

    ``layers``: :class:`mrtool.layers.Layer` list, base first (up to 4); ``color``: an sRGB
    albedo array (``color_linear`` when it holds linear values). The other options are the page's
    initial settings (``eye``, ``target``, ``up``, ``light``: 3-vectors; ``depth_scale``: the
    stack's own by default); the camera, light and settings also come from the URL fragment
    (docs/runtime.md). The defaults frame the mesh and light it as ``mrtool preview`` does.
    """
    import html
    import re

    from mrtool.preview import camera as C
    from mrtool.preview import relief as R
    from mrtool.preview import render as PR
    from mrtool.preview import shading as S

    if not layers:
        raise UsageError("no relief layer to view")
    if len(layers) > MAX_LAYERS:
        raise UsageError(f"{len(layers)} layers: the shader takes at most {MAX_LAYERS} (base + 3 --layer)")
    from mrtool.preview import tile_problem

    if (problem := tile_problem(tile)) is not None:
        raise UsageError(problem)
    fov = C.DEFAULT_FOV if fov is None else float(fov)
    steps, refine = R.check_steps(steps, refine, max_steps=SHADER_MAX_STEPS)   # one stated range
    R.search_mode(search)
    initial = {}
    for key, v in (("eye", eye), ("target", target), ("up", up), ("light", light)):
        if v is not None:
            a = np.asarray(v, float).ravel()
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise UsageError(f"--{key} {v!r}: expected three finite numbers X,Y,Z")
            initial[key] = [float(x) for x in a]
    # the preview's camera, for its refusals in its words: the field of view's range, an eye at the
    # target, an up along the view, a zero up or light (before, the page had its own copy of the
    # range, refused an eye at the origin and took an up along the view, which it cannot draw)
    centre, radius = mesh.bounds()
    plane = mesh.name == "plane"
    C.make_camera(centre, radius, 1, 1, eye=initial.get("eye"), target=initial.get("target"),
                  up=initial.get("up"), fov=fov, plane=plane)
    C.refuse(light=initial.get("light"))
    if depth_scale is not None:
        from mrtool.maps import check_depth_scale

        initial["ds"] = check_depth_scale(depth_scale, "--depth-scale")
    scene = {
        "layers": _once([_layer_data(ly, i) for i, ly in enumerate(layers)]),
        "color": _color_data(color, color_linear),
        "mesh": _mesh_data(mesh),
        "initial": initial, "tile": float(tile), "ao": bool(ao), "shadows": bool(shadows), "search": search,
        "steps": int(steps), "refine": int(refine),
        "fallback_depth_scale": PR.FALLBACK_DEPTH_SCALE,
        "background_srgb": float(S.linear_to_srgb(np.float32(S.BACKGROUND))),
        "shading": {"ambient": S.AMBIENT, "diffuse": S.DIFFUSE, "specular": S.SPECULAR,
                    "shininess": S.SHININESS, "shadow_bias": S.SHADOW_BIAS, "min_cos": S.MIN_COS},
        "camera": {
            "centre": [float(x) for x in centre], "radius": float(radius), "fov": fov, "plane": plane,
            "fov_range": list(FOV_RANGE),
            "view_dir": list(C.DEFAULT_PLANE_VIEW_DIR if plane else C.DEFAULT_VIEW_DIR),
            "frame_fill": C.FRAME_FILL, "plane_dist_factor": C.PLANE_DIST_FACTOR,
            "light_camera": list(C.DEFAULT_LIGHT_CAMERA), "up_parallel_cos": C.UP_PARALLEL_COS,
        },
    }
    # "<" as its JSON escape: no "</script>" or "<!--" can end or bend the script the data sits in
    data = json.dumps(scene, separators=(",", ":")).replace("<", "\\u003c")
    # one pass over the template: a file name that reads "__DATA__<img ...>" was filled into the
    # title and then had the scene (and so its own raw markup) put in its place
    fills = {"__TITLE__": html.escape(title, quote=True), "__VERT__": shader_source("meta_relief.vert"),
             "__FRAG__": shader_source("meta_relief.frag"), "__JS__": shader_source("view.js"), "__DATA__": data}
    return re.sub("|".join(fills), lambda m: fills[m.group(0)], shader_source("view.html"))
