"""Pack, combine and unpack relief textures (the paper's Section III; issue 4).

Array API: every function takes and returns numpy arrays and plain values (file handling lives in
``mrtool.tasks.combine``). Conventions (docs/conventions.md): depth d in [0, 1] with 0 on top,
``depth_scale`` S the physical depth of d = 1 in tile widths, surface z = S (1 - d); normals are unit
OpenGL tangent-space vectors with z > 0; AO is visibility in [0, 1].

How layers combine (docs/combine.md explains the choices):

- Layer i is read at (tile_i * s, tile_i * t), wrapped (``mrtool.resample``). Tiling shrinks a layer
  horizontally and keeps its physical depth S_i, so its slopes grow tile_i times.
- Weights are relative: layer i contributes the fraction u_i = wd_i / max_j wd_j of its relief, so
  scaling all weights by a constant changes nothing, one layer alone is that layer, and the paper's
  Shaped Fabric weights (1.0, 0.3) give the base its full relief and the fabric 0.3 of its own.
- The combined surface is Z = sum_i u_i S_i (1 - d_i). Its depth scale is S = sum_i u_i S_i and its
  depth map D = sum_i u_i S_i d_i / S, so that Z = S (1 - D) exactly. D is the paper's Eq. 2 with
  weights wd_i S_i; when all layers share one depth scale (the usual case, and the paper's), the S_i
  cancel and D is Eq. 2 with the user's weights, bit for bit the weighted mean.
- Normals, ``weighted``: the paper's Eq. 1, the wn-weighted mean of the layers' unit normals,
  brought back to unit length. ``derivative``: slopes add, n = normalize(sum_i v_i tile_i p_i,
  sum_i v_i tile_i q_i, 1) with (p, q) = (x / z, y / z) of each layer's normal and
  v_i = wn_i / max_j wn_j: the exact normal of the surface sum_i v_i z_i, which is the recorded
  Eq. 2 surface whenever wn is proportional to wd (the default wn = wd). ``from-depth``: central
  differences of D at S (``mrtool.maps.normals_from_depth``).
- AO, ``multiply`` (the paper's choice for its figures) or ``min`` of the layers' AO, sampled like the
  rest; optionally (``ao_rescale``) each layer's AO is first brought by Eq. 6 to the depth it has in
  the result, k_i = u_i * tile_i times its baked depth (weight shrinks it, tiling steepens it).
  ``rebake`` bakes AO from D at S (``mrtool.ao.bake_ao``). Only layers with wd > 0 carry relief, so
  only they take part in the AO.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mrtool.errors import MAX_IMAGE_SIDE, InputError, UsageError, check_number
from mrtool.layers import Layer

AO_MODES = ("multiply", "min", "rebake")
NORMAL_MODES = ("weighted", "derivative", "from-depth")

#: Tolerance for calling a tile factor whole: tile factors come from text (``tile=3``), and a
#: float within 1e-9 of an integer repeats within far less than a texel on any texture size.
WHOLE_TILE_TOL = 1e-9


@dataclass
class Combined:
    """A meta-relief texture: normal (H, W, 3) unit, ao (H, W), depth (H, W), its depth scale."""

    normal: object
    ao: object
    depth: object
    depth_scale: float
    info: dict = field(default_factory=dict)


def is_whole(tile: float) -> bool:
    """True when a tile factor is a whole number >= 1 (the baked texture then tiles); 1e-9 is within
    the tolerance of 0, which repeats nothing (it passed, and gave a flat result)."""
    return round(tile) >= 1 and abs(tile - round(tile)) <= WHOLE_TILE_TOL


def validate_layer(layer: Layer) -> None:
    """Raise InputError / UsageError naming the layer when its arrays or numbers are unusable."""
    import numpy as np

    from mrtool.maps import check_depth_scale

    name = layer.name
    check_number(layer.wn, f"{name}: normal weight wn", low=0.0)
    check_number(layer.wd, f"{name}: depth weight wd", low=0.0)
    check_number(layer.tile, f"{name}: tile factor", low=0.0, low_open=True)
    check_depth_scale(layer.depth_scale, f"{name}: depth scale", error=InputError)
    d = np.asarray(layer.depth)
    if d.ndim != 2 or d.shape[0] < 1 or d.shape[1] < 1:
        raise InputError(f"{name}: depth must be an (H, W) map, got shape {d.shape}")
    n = np.asarray(layer.normal)
    if n.shape != d.shape + (3,):
        raise InputError(f"{name}: normal must have shape {d.shape + (3,)}, got {n.shape}")
    a = np.asarray(layer.ao)
    if a.shape != d.shape:
        raise InputError(f"{name}: AO must have shape {d.shape}, got {a.shape}")
    for what, arr in (("depth", d), ("AO", a), ("normal", n)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name}: {what} holds NaN or infinite values")
    # (mrtool.maps imports numpy: not at module level, the CLI imports this module)
    from mrtool.maps import check_unit_range

    check_unit_range(d, name, "depth", "depth (0 = top, 1 = deepest)")
    check_unit_range(a, name, "AO", "AO (visibility)")


def check_weights(specs, normals: str = "weighted") -> None:
    """Refuse weight sets that Eq. 1 / Eq. 2 cannot divide by. ``specs``: objects with wn, wd, path.

    All-zero depth weights are always an error (the depth is always made); all-zero normal weights
    only where the normals use them (``weighted``, ``derivative``).
    """
    specs = list(specs)
    if not specs:
        raise UsageError("combine needs at least one LAYER (PATH[:wn=W,wd=W,tile=T])")
    for sp in specs:
        name = getattr(sp, "path", getattr(sp, "name", "layer"))
        check_number(sp.wn, f"layer {name}: wn", low=0.0)
        check_number(sp.wd, f"layer {name}: wd", low=0.0)
        check_number(sp.tile, f"layer {name}: tile", low=0.0, low_open=True)
    if all(float(sp.wd) == 0 for sp in specs):
        raise UsageError(
            "every layer has depth weight wd=0: Eq. 2 divides by the sum of depth weights; "
            "give at least one layer wd > 0"
        )
    if normals in ("weighted", "derivative") and all(float(sp.wn) == 0 for sp in specs):
        raise UsageError(
            f"every layer has normal weight wn=0: --normals {normals} divides by the sum of normal "
            "weights; give at least one layer wn > 0, or use --normals from-depth"
        )


def seams_explained(consent: str) -> str:
    """Why a fractional tile factor is refused and what to do, ``consent`` naming how to accept it
    (``--allow-seams`` on the command line, ``allow_seams = true`` in a recipe)."""
    return ("A baked texture repeats only if every layer repeats a whole number of times across it; "
            "otherwise each repeat of the result shows a seam. Use whole tile factors, "
            f"{consent} to bake it anyway, or keep the layers separate and stack them at render time "
            "(mrtool preview --layer PATH:tile=T), as the paper does for its fractional factors.")


def check_seams(specs, allow_seams: bool) -> None:
    """Refuse fractional tile factors unless seams are allowed, explaining why."""
    if allow_seams:
        return
    bad = [sp for sp in specs if not is_whole(float(sp.tile))]
    if bad:
        names = ", ".join(f"{getattr(sp, 'path', getattr(sp, 'name', 'layer'))} (tile={sp.tile:g})" for sp in bad)
        raise UsageError(f"fractional tile factor: {names}. " + seams_explained("pass --allow-seams"))


def check_tiles(specs, shape) -> None:
    """Refuse a tile factor that repeats a layer more often than the result has texels (issue 13:
    `tile=1e9` on a 64x64 output): each repeat would be smaller than one texel, the layer only
    aliases into noise."""
    texels = min(int(shape[0]), int(shape[1]))
    for sp in specs:
        if float(sp.tile) > texels:
            name = getattr(sp, "path", getattr(sp, "name", "layer"))
            raise UsageError(
                f"layer {name}: tile={float(sp.tile):g} repeats it more often than the "
                f"{shape[1]}x{shape[0]} result has texels ({texels} across): each repeat would be "
                f"smaller than one texel; use a tile factor of at most {texels}, or a larger size")


#: Largest side combine makes: 4 x the largest image the other commands read by default
#: (``MAX_IMAGE_SIDE``), for a machine that can hold it; reading such a result back takes
#: ``--max-pixels``.
MAX_SIDE = 4 * MAX_IMAGE_SIDE


def check_size(size) -> tuple[int, int]:
    """(H, W) from (H, W); UsageError if not two positive integers."""
    try:
        h, w = (int(v) for v in size)
    except (TypeError, ValueError):
        raise UsageError(f"--size must be WxH with positive integers, got {size!r}") from None
    if h < 1 or w < 1 or h > MAX_SIDE or w > MAX_SIDE:
        raise UsageError(f"--size must be WxH with integers from 1 to {MAX_SIDE}, got {w}x{h}")
    return h, w


def _unit_planes(x, y, z):
    """Unit (H, W, 3) float32 vectors from three (H, W) planes; a vanishing vector becomes (0, 0, 1).

    Works plane by plane in float32 (a unit vector needs no more), which keeps a 2048x2048 combine
    well under a second.
    """
    import numpy as np

    x, y, z = (np.asarray(c, np.float32) for c in (x, y, z))
    n2 = x * x
    n2 += y * y
    n2 += z * z
    bad = n2 < np.float32(1e-24)
    inv = np.float32(1.0) / np.sqrt(np.where(bad, np.float32(1.0), n2))
    out = np.empty(x.shape + (3,), np.float32)
    np.multiply(x, inv, out=out[..., 0])
    np.multiply(y, inv, out=out[..., 1])
    np.multiply(z, inv, out=out[..., 2])
    if np.any(bad):
        out[bad] = (0.0, 0.0, 1.0)
    return out


def _unit(v):
    """Normalise (..., 3) vectors; a vanishing vector becomes (0, 0, 1)."""
    import numpy as np

    v = np.asarray(v, dtype=np.float32)
    return _unit_planes(v[..., 0], v[..., 1], v[..., 2])


def eq6_factor(layer_wd_rel: float, tile: float) -> float:
    """Depth rescale factor of a layer's AO inside a combination: weight share times tile factor.

    The layer's AO was baked for depth S_i over one of its own tiles. In the result it has depth
    u_i S_i over a tile 1 / tile_i as wide, i.e. u_i * tile_i times its baked depth-to-width ratio.
    """
    return float(layer_wd_rel) * float(tile)


def combine(
    layers,
    size=None,
    *,
    ao: str = "multiply",
    normals: str = "weighted",
    ao_rescale: bool = False,
    allow_seams: bool = False,
    ao_directions: int = 50,
    ao_filtered: bool = True,
) -> Combined:
    """Bake a meta-relief texture from relief layers (Eqs. 1 and 2; module docstring for details).

    layers: list of ``Layer``; those with wn = wd = 0 are ignored (the task never reads them).
    size: (H, W) of the result, default the first used layer's size.
    ao: "multiply" | "min" | "rebake"; normals: "weighted" | "derivative" | "from-depth".
    ao_rescale: apply Eq. 6 to each layer's AO before multiply/min.
    allow_seams: accept fractional tile factors (the result then does not tile).
    Returns ``Combined`` with depth in [0, 1], AO in [0, 1], unit normals with z > 0, and
    ``depth_scale`` = sum_i u_i S_i.
    """
    import numpy as np

    from mrtool.maps import slopes_from_normals
    from mrtool.resample import resample_tiled

    if ao not in AO_MODES:
        raise UsageError(f"--ao must be one of {', '.join(AO_MODES)}, got {ao!r}")
    if normals not in NORMAL_MODES:
        raise UsageError(f"--normals must be one of {', '.join(NORMAL_MODES)}, got {normals!r}")
    if ao_rescale and ao == "rebake":
        raise UsageError("--ao-rescale (Eq. 6) applies to --ao multiply or min, not to rebake")
    layers = list(layers)
    check_weights(layers, normals)
    used = [ly for ly in layers if float(ly.wn) > 0 or float(ly.wd) > 0]
    check_seams(used, allow_seams)
    for ly in used:
        validate_layer(ly)
    if size is None:
        size = np.asarray(used[0].depth).shape
    big_h, big_w = check_size(size)
    shape = (big_h, big_w)
    check_tiles(used, shape)

    wd_max = max(float(ly.wd) for ly in used)
    wn_max = max(float(ly.wn) for ly in used)
    need_normals = normals in ("weighted", "derivative")

    depth_num = np.zeros(shape, np.float64)
    s_ref, w_total = None, 0.0
    # Normal (Eq. 1) or slope sums, one float32 plane per component.
    nsum = [np.zeros(shape, np.float32) for _ in range(3 if normals == "weighted" else 2)]
    ao_acc = None
    layer_info = []
    for ly in used:
        u = float(ly.wd) / wd_max
        v = float(ly.wn) / wn_max if wn_max > 0 else 0.0
        tile = float(ly.tile)
        chans = []
        if u > 0:
            chans.append(np.asarray(ly.depth, np.float32))
            if ao != "rebake":  # rebake never reads the layers' AO
                chans.append(np.asarray(ly.ao, np.float32))
        if need_normals and v > 0:
            if normals == "weighted":
                n = np.asarray(ly.normal, np.float32)
                chans += [n[..., 0], n[..., 1], n[..., 2]]
            else:
                # Summed as (-p, -q) = (x / z, y / z), the first two components of (-p, -q, 1).
                p, q = slopes_from_normals(ly.normal)
                chans += [(-p).astype(np.float32), (-q).astype(np.float32)]
        stack = np.stack(chans, axis=-1)
        if not (tile == 1.0 and stack.shape[:2] == shape):   # (at the result's size, once: as it is)
            stack = resample_tiled(stack, shape, tile)
        k = 0
        if u > 0:
            d = np.clip(stack[..., 0], 0.0, 1.0)
            k = 1
            # Eq. 2 weight u_i S_i, written relative to the first depth layer's S so that equal
            # depth scales cancel exactly and D is bit for bit the paper's weighted mean.
            if s_ref is None:
                s_ref = float(ly.depth_scale)
            weight = u * (float(ly.depth_scale) / s_ref)
            depth_num += weight * d.astype(np.float64)
            w_total += weight
            if ao != "rebake":
                a = np.clip(stack[..., 1], 0.0, 1.0)
                k = 2
                if ao_rescale:
                    # mrtool.ao only here and for rebake: --ao multiply bakes nothing
                    from mrtool import ao as ao_lib

                    k6 = eq6_factor(u, tile)
                    a = np.clip(np.asarray(ao_lib.rescale_ao(a, k6), np.float32), 0, 1)
                if ao_acc is None:
                    ao_acc = a.astype(np.float32)
                elif ao == "multiply":
                    ao_acc = ao_acc * a
                else:
                    ao_acc = np.minimum(ao_acc, a)
        if need_normals and v > 0:
            if normals == "weighted":
                # Eq. 1 averages unit normals: a minified layer's mean normal is renormalised first.
                x, y, z = (np.ascontiguousarray(stack[..., k + j]) for j in range(3))
                del stack   # (the layer's resampled channels: C planes of the result's size)
                n2 = x * x + y * y + z * z
                scale = np.float32(v) / np.sqrt(np.maximum(n2, np.float32(1e-24)))
                del n2
                for acc, c in zip(nsum, (x, y, z), strict=True):
                    acc += np.multiply(c, scale, out=c)
            else:
                for j, acc in enumerate(nsum):
                    acc += np.float32(v * tile) * stack[..., k + j]
        layer_info.append(
            {"name": ly.name, "wn": float(ly.wn), "wd": float(ly.wd), "tile": tile,
             "depth_scale": float(ly.depth_scale), "size": [int(x) for x in np.shape(ly.depth)[::-1]],
             "depth_share": u, "normal_share": v}
        )

    depth = np.clip(depth_num / w_total, 0.0, 1.0).astype(np.float32)
    depth_scale = float(s_ref * w_total)
    if normals == "weighted":
        normal = _unit_planes(*nsum)
    elif normals == "derivative":
        normal = _unit_planes(nsum[0], nsum[1], np.ones(shape, np.float32))
    else:
        from mrtool.maps import normals_from_depth

        normal = np.asarray(normals_from_depth(depth, depth_scale), np.float32)
    if ao == "rebake":
        from mrtool import ao as ao_lib

        ao_map = np.asarray(
            ao_lib.bake_ao(depth, depth_scale, directions=ao_directions, filtered=ao_filtered),
            np.float32,
        )
    else:
        ao_map = ao_acc
    ao_map = np.clip(ao_map, 0.0, 1.0).astype(np.float32)
    info = {
        "size": [big_w, big_h],
        "depth_scale": depth_scale,
        "ao": ao,
        "ao_rescale": bool(ao_rescale),
        "normals": normals,
        "allow_seams": bool(allow_seams),
        "seamless": all(is_whole(float(ly.tile)) for ly in used),
        "layers": layer_info,
    }
    return Combined(normal=normal, ao=ao_map, depth=depth, depth_scale=depth_scale, info=info)


def contact_sheet(normal, ao, depth):
    """A (H, 4 W + 3 gaps, 3) RGB sheet in [0, 1] (``mrtool.sheets``): encoded normal | AO | height |
    shaded.

    Height is shown white = high (1 - depth), as artists read height maps. The shaded tile is
    Lambert lighting of the normals from ``sheets.SHEET_LIGHT`` times the AO, so an inverted relief
    or a flipped green channel is visible at a glance.
    """
    import numpy as np

    from mrtool.sheets import shaded, side_by_side

    n = np.asarray(normal, np.float32)
    return side_by_side([(n + 1) * 0.5, ao, 1.0 - np.asarray(depth, np.float32), shaded(n, ao)])
