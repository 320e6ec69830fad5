"""The preview renderer's library entry: :func:`render` (one image) and :func:`render_sweep` (a grid).

Inputs are numpy arrays (the task reads files with ``mrtool.io``): relief layers (normal, depth, AO,
the depth scale each was made at, weights wn / wd and a tile factor), an optional sRGB albedo, and a
:class:`~mrtool.preview.meshes.Mesh`.

Scene conventions (issue 5): world space right-handed, z up; relief below the polygon, the point of
depth d at z = -depth_scale * d in texture units (on the plane with tile 1, world units); pinhole
camera, vertical fov; directional light, ``light`` pointing towards it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mrtool.errors import DEFAULT_DEPTH_SCALE, MAX_IMAGE_SIDE, MrtoolError, UsageError
from mrtool.layers import Layer  # noqa: F401  (render([Layer, ...]): the one layer type, importable here)
from mrtool.maps import check_depth_scale
from mrtool.preview import SPP_VALUES, render_memory_problem, render_size_words
from mrtool.preview import camera as C
from mrtool.preview import meshes as M
from mrtool.preview import relief as R
from mrtool.preview import shading as S

#: Fallback depth scale when neither --depth-scale nor the texture gives one: the project's default.
FALLBACK_DEPTH_SCALE = DEFAULT_DEPTH_SCALE
#: Largest image side accepted (a 16k x 16k float buffer is already 3 GiB): the one limit of the
#: images mrtool makes (mrtool.errors.MAX_IMAGE_SIDE).
MAX_SIDE = MAX_IMAGE_SIDE


@dataclass
class Result:
    image: np.ndarray              # (H, W, 3) sRGB-encoded float32 in [0, 1]
    aov: np.ndarray | None         # (H, W, 4) float32 u, v, depth, hit (pixel centres) or None
    stats: dict = field(default_factory=dict)


def _vec3(v, what):
    if v is None:
        return None
    a = np.asarray(v, float).ravel()
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise UsageError(f"{what} {v!r}: expected three finite numbers X,Y,Z")
    return a


def _stack_depth(layers):
    """The stack's own depth scale and each depth layer's Eq. 2 weight, by combine's rule
    (docs/combine.md): layer i keeps u_i = wd_i / max wd of its relief S_i, so the stack's surface
    is Z = sum_i u_i S_i (1 - d_i), its depth scale S = sum_i u_i S_i and its depth
    D = sum_i (u_i S_i / S) d_i.  A layer that records no depth scale takes the base's.  Returns
    (S or None when the base records none, [(layer, u_i S_i)] for the layers with wd > 0)."""
    base_ds = layers[0].depth_scale
    deep = [ly for ly in layers if ly.depth is not None and ly.wd > 0]
    if not deep:
        return base_ds, []
    wd_max = max(ly.wd for ly in deep)
    own = [(ly, (ly.wd / wd_max) * (ly.depth_scale or base_ds or FALLBACK_DEPTH_SCALE)) for ly in deep]
    if not base_ds and not all(ly.depth_scale for ly in deep):
        return None, own
    return sum(w for _, w in own), own


def _shade_stack(layers, k, use_ao):
    """Flatten normal + AO mip pyramids of the layers that shade (wn > 0 or AO used).

    k: how much deeper than recorded the whole stack is drawn (--depth-scale over the stack's own
    depth scale): every layer's normal slopes and (Eq. 6) AO follow it.  Normals combine by Eq. 1
    and AO maps multiply as recorded, as `mrtool combine` bakes them by default, so a runtime stack
    looks like its baked texture.
    """
    wn_tot = sum(ly.wn for ly in layers if ly.normal is not None)
    flats, nlevs, tiles, wns, ks, aos = [], [], [], [], [], []
    maxlev = 1
    pyramids = []
    pos = 0
    for ly in layers:
        has_n = ly.normal is not None and ly.wn > 0
        # AO of a layer contributes only where its depth does (Eq. 6 with k = 0 gives AO = 1)
        has_ao = use_ao and ly.ao is not None and ly.depth is not None and ly.wd > 0
        if not (has_n or has_ao):
            continue
        ref = ly.normal if has_n else ly.ao
        h, w = ref.shape[:2]
        img = np.zeros((h, w, 3), np.float32)
        if has_n:
            img[..., 0] = ly.normal[..., 0]
            img[..., 1] = ly.normal[..., 1]
        if has_ao:
            a = ly.ao if ly.ao.shape[:2] == (h, w) else None
            if a is None:
                raise UsageError(f"{ly.name}: AO and normal maps differ in size")
            img[..., 2] = a if abs(k - 1.0) < 1e-12 else S.rescale_ao(a, k)
        else:
            img[..., 2] = 1.0
        pyr = R.box_pyramid(img)
        pyramids.append(pyr)
        maxlev = max(maxlev, len(pyr))
        tiles.append(ly.tile)
        wns.append(ly.wn / wn_tot if has_n and wn_tot > 0 else 0.0)
        ks.append(k)
        aos.append(1.0 if has_ao else 0.0)
    if not pyramids:  # nothing shades: a flat normal, no AO
        pyramids.append(R.box_pyramid(np.array([[[0.0, 0.0, 1.0]]], np.float32)))
        tiles.append(1.0)
        wns.append(1.0)
        ks.append(1.0)
        aos.append(0.0)
    n = len(pyramids)
    soff = np.zeros((n, maxlev), np.int64)
    sh = np.ones((n, maxlev), np.int64)
    sw = np.ones((n, maxlev), np.int64)
    for li, pyr in enumerate(pyramids):
        for k, lv in enumerate(pyr):
            soff[li, k] = pos
            sh[li, k], sw[li, k] = lv.shape[:2]
            flats.append(lv.ravel())
            pos += lv.size
        nlevs.append(len(pyr))
    return R.ShadeStack(np.concatenate(flats).astype(np.float32), soff, sh, sw, np.array(nlevs, np.int64),
                        np.array(tiles, float), np.array(wns, float), np.array(ks, float), np.array(aos, float))


def _color_pyramid(color, color_linear):
    if color is None:
        g = float(S.srgb_to_linear(np.float32(S.NEUTRAL_SRGB)))
        img = np.full((1, 1, 3), g, np.float32)
    else:
        c = np.asarray(color, np.float32)
        if c.ndim == 2:
            c = c[..., None]
        if c.shape[2] == 1 or c.shape[2] == 2:
            c = np.repeat(c[..., :1], 3, axis=2)
        c = c[..., :3]
        img = c if color_linear else S.srgb_to_linear(c)
    pyr = R.box_pyramid(img)
    off = np.concatenate([[0], np.cumsum([lv.size for lv in pyr])[:-1]]).astype(np.int64)
    return R.ColorPyramid(np.concatenate([lv.ravel() for lv in pyr]).astype(np.float32), off,
                          np.array([lv.shape[0] for lv in pyr], np.int64),
                          np.array([lv.shape[1] for lv in pyr], np.int64), len(pyr))


def _shadow_mode(shadows):
    """The kernel's code for ``shadows`` (:data:`mrtool.preview.relief.SHADOW_MODES`)."""
    return R.shadow_code(shadows)


def _horizon_map(own, k, stats):
    """The (H, W, 8) horizon map (sin of elevation) of a one-layer stack's depth at its rendered
    depth scale (k times its own), from :func:`mrtool.ao.bake_ao_outputs`."""
    from mrtool import ao as ao_mod

    if len(own) != 1 or own[0][0].tile != 1.0:
        raise UsageError("--shadows horizon needs one relief layer at tile factor 1 (a horizon map "
                         "belongs to one depth map); bake the stack with mrtool combine first")
    layer, scale = own[0]
    t = time.perf_counter()
    hz = ao_mod.bake_horizons(layer.depth, scale * k).horizons   # 8 sweeps, a D = 50 bake's bytes
    stats["horizon_bake_s"] = time.perf_counter() - t
    return np.ascontiguousarray(hz, np.float32)


def render(layers, mesh, *, color=None, color_linear=False, size=(512, 512), tile=1.0, eye=None,
           target=None, up=None, fov=None, light=None, depth_scale=None, ao=True, shadows=True,
           search="exact", steps=None, refine=None, spp=1, aov=False, light_azimuth=0.0) -> Result:
    """Render the relief layer stack on a mesh. Returns sRGB pixels, optional AOVs and stage times.

    ``layers[0]`` is the base layer (the colour texture is tiled like it). The layers combine as
    `mrtool combine` bakes them: depth by combine's weights and depth scales (:func:`_stack_depth`),
    normals by Eq. 1, AO maps multiplied. ``depth_scale`` defaults to the stack's own (the base's
    recorded one for a single layer); another value scales the whole stack's relief, its normal
    slopes and (Eq. 6) its AO. ``tile`` multiplies every layer's texture coordinates.
    ``shadows``: True or "ray" (a shadow ray through the relief), "horizon" (issue 17: the 8-azimuth
    horizon map of the depth at the rendered depth scale, baked here; one relief layer), or False.
    ``light_azimuth``: degrees to turn the light (``light``, or the default from the upper left)
    about the world's up axis, counter-clockwise seen from above; its elevation stays. A sweep of
    it shows the relief lit from every side, where a relief that is upside down gives itself away.
    """
    stats: dict = {}
    t_all, c_all = time.perf_counter(), time.process_time()
    width, height = (int(x) for x in size)
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise UsageError(f"--size {width}x{height}: each side must be 1 to {MAX_SIDE} pixels")
    from mrtool.preview import tile_problem

    if (problem := tile_problem(tile)) is not None:
        raise UsageError(problem)
    if not np.isfinite(light_azimuth):
        raise UsageError(f"--light-azimuth {light_azimuth}: expected a finite number of degrees")
    if spp not in SPP_VALUES:
        raise UsageError(f"--spp {spp}: expected a square number of samples, one of "
                         f"{', '.join(map(str, SPP_VALUES))}")
    problem = render_memory_problem(width, height, spp)
    if problem is not None:
        raise UsageError(problem)
    if not layers:
        raise UsageError("no relief layer to render")
    eye, target, up, light = (_vec3(v, n) for v, n in
                              ((eye, "--eye"), (target, "--target"), (up, "--up"), (light, "--light")))
    C.refuse(eye=eye, target=target, up=up, fov=fov, light=light)   # before the work, not after it
    own_scale, own = _stack_depth(layers)
    if depth_scale is None:
        depth_scale = own_scale if own_scale else FALLBACK_DEPTH_SCALE
        if not own_scale:
            stats["note"] = (f"the relief records no depth scale; rendering with "
                             f"{FALLBACK_DEPTH_SCALE} (give --depth-scale)")
    depth_scale = check_depth_scale(depth_scale)
    steps, refine = R.check_steps(steps, refine)
    R.search_mode(search)  # refuse a bad --search before any work
    shadow_mode = _shadow_mode(shadows)

    t, c = time.perf_counter(), time.process_time()
    stack = R.depth_stack([(ly.depth, ly.tile, w) for ly, w in own])
    # a relief that records no depth scale has normals and AO of unknown depth: used as they are
    shade = _shade_stack(layers, depth_scale / own_scale if own_scale else 1.0, ao)
    cpyr = _color_pyramid(color, color_linear)
    hz = None
    if shadow_mode == 2:
        hz = _horizon_map(own, depth_scale / own_scale if own_scale else 1.0, stats)
    stats["prepare_s"] = time.perf_counter() - t
    stats["prepare_cpu_s"] = time.process_time() - c

    k = int(round(np.sqrt(spp)))
    # the kernels' argument types: contiguous float64 arrays, int32 triangles
    mesh = M.Mesh(*(np.array(a, np.float64, order="C") for a in
                    (mesh.positions, mesh.uv, mesh.tangents, mesh.bitangents, mesh.normals)),
                  triangles=np.array(mesh.triangles, np.int32, order="C"), name=mesh.name)
    centre, radius = mesh.bounds()
    cam = C.make_camera(centre, radius, width * k, height * k, eye=eye, target=target, up=up,
                        fov=fov, plane=(mesh.name == "plane"))
    ldir = C.default_light(cam) if light is None else C.unit(light, "--light")
    if light_azimuth:
        ldir = C.turn_about_up(ldir, light_azimuth)

    from mrtool.preview import raster

    t, c = time.perf_counter(), time.process_time()
    try:
        tri_id = raster.rasterise(mesh.positions, mesh.triangles, cam)
        stats["raster_s"] = time.perf_counter() - t
        stats["raster_cpu_s"] = time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        rgb = np.empty((cam.height, cam.width, 3), np.float32)
        aovb = np.empty((cam.height, cam.width, 4), np.float32)
    except MemoryError:   # the input is not to blame (the CLI's generic message would name it)
        raise MrtoolError(f"out of memory rendering {render_size_words(width, height, spp)}; "
                          "lower --size or --spp") from None
    counters = np.zeros((cam.height, 2), np.int64)
    shader = R.ReliefShader(mesh, cam, ldir, stack, shade, cpyr, depth_scale=depth_scale, tile=tile,
                            search=search, steps=steps, refine=refine, horizons=hz)
    shader.shade(tri_id, rgb, aovb, counters, shadows=shadow_mode, ao=ao)
    stats["shade_s"] = time.perf_counter() - t
    stats["shade_cpu_s"] = time.process_time() - c

    t, c = time.perf_counter(), time.process_time()
    if k > 1:
        rgb = rgb.reshape(height, k, width, k, 3).mean(axis=(1, 3))
        # AOVs belong to the ray through each pixel's centre (the pixel rule): for odd k
        # that is the middle sample; for even k the four middle samples straddle it, so trace the
        # centre rays once more, at 1 sample per pixel.
        if aov and k % 2 == 1:
            aovb = aovb[k // 2::k, k // 2::k]
        elif aov:
            cam1 = C.Camera(cam.eye, cam.target, cam.up, cam.fov, width, height)
            tri1 = raster.rasterise(mesh.positions, mesh.triangles, cam1)
            rgb1 = np.empty((height, width, 3), np.float32)
            aovb = np.empty((height, width, 4), np.float32)
            cnt1 = np.zeros((height, 2), np.int64)
            # the same shader: cam1 has cam's eye, basis and aspect
            shader.shade(tri1, rgb1, aovb, cnt1, shadows=False, ao=False)
    image = S.linear_to_srgb(rgb)
    stats["resolve_s"] = time.perf_counter() - t
    stats["resolve_cpu_s"] = time.process_time() - c
    stats["render_s"] = time.perf_counter() - t_all
    stats["render_cpu_s"] = time.process_time() - c_all
    stats["samples_covered"] = int(counters[:, 1].sum())
    # pixels, not samples: a pixel counts when one of its k x k samples lies on the mesh (with --spp
    # the count was of samples, and a 32 x 32 picture "covered" 36688 pixels)
    covered = tri_id >= 0
    if k > 1:
        covered = covered.reshape(height, k, width, k).any(axis=(1, 3))
    stats["pixels_covered"] = int(np.count_nonzero(covered))
    stats["shadow_rays"] = int(counters[:, 0].sum())
    stats["samples"] = int(cam.width * cam.height)
    stats["depth_scale"] = depth_scale
    stats["eye"] = tuple(float(x) for x in cam.eye)
    stats["light"] = tuple(float(x) for x in ldir)
    return Result(image=image, aov=aovb if aov else None, stats=stats)


def render_preview(layers, mesh, *, sweep=None, meshes=None, **options) -> Result:
    """One render, or with ``sweep`` = (name, keyword, values) from
    :func:`mrtool.preview.sweep.parse_sweep` a labelled grid of renders, one per value.

    ``meshes`` maps each swept mesh value to its :class:`Mesh` (for ``mesh=...`` sweeps).
    Stage times of a sweep are summed over its renders.
    """
    if sweep is None:
        return render(layers, mesh, **options)
    from mrtool.preview import sweep as SW

    name, key, values = sweep
    if options.get("aov"):
        raise UsageError("--aov and --sweep cannot be combined: a sweep image has no single set of AOVs")
    images, labels, stats = [], [], {}
    for v in values:
        opts = dict(options)
        m = mesh
        if key == "mesh":
            m = (meshes or {}).get(v)
            if m is None:
                raise UsageError(f"--sweep mesh={v}: mesh not loaded")
        else:
            opts[key] = v
        r = render(layers, m, **opts)
        images.append(r.image)
        labels.append(SW.label_for(name, v))
        for k2, val in r.stats.items():
            if k2.endswith("_s") or k2 in ("pixels_covered", "samples_covered", "shadow_rays", "samples"):
                stats[k2] = stats.get(k2, 0) + val
            else:
                stats.setdefault(k2, val)
    stats["sweep"] = f"{name}: {len(values)} renders"
    return Result(image=SW.grid(images, labels), aov=None, stats=stats)
