"""Relief intersection and filtered lookups: the Python front of the relief kernels (C).

A *depth stack* is the list of depth layers the rays intersect (Eq. 2 at every sample: weights are
normalised to sum to 1, each layer has its own size and tile factor). A *shading stack* is the list
of normal + AO layers that shade the hit (Eq. 1 for normals; AO per layer rescaled by Eq. 6 and
multiplied, as the paper combines meta-relief AO maps). Both are flattened into contiguous arrays
for the kernels in ``mrtool/_native/relief.c`` (the extension ``mrtool._native.relief``, which
describes the traversal), which only this module calls: :func:`intersect` (rays against a depth
stack) and :class:`ReliefShader` (every pixel of a render). Both pass the thread count of
:mod:`mrtool.threads`; pixels and rays are independent, so the result does not depend on it.

Texture coordinates: s to the right, t upwards, texel (row, col) centred at ((col + 0.5) / W,
1 - (row + 0.5) / H), every map toroidal (docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mrtool import threads
from mrtool.errors import UsageError
from mrtool.preview import shading as S

SEARCH_MODES = ("exact", "linear")
#: Layer stacks: each layer's minimum-depth pyramid level with nodes of this many cells a side
#: bounds the combined depth (Eq. 2) from above; the ray skips a region whose bound it stays above.
#: 8 cells measured fastest on the demo stack (a tile 5.5 detail layer over a 256x256 base).
STACK_LEVEL_CELLS = 8
#: Defaults of the linear search (Policarpo, Oliveira and Comba 2005 used 10 linear and 5-6 binary
#: steps on a GPU; 16 + 6 missed thin walls on most pixels when we measured it). 32 + 6 is our
#: default for `--search linear`; `mrtool bench preview` reports the error against steps.
DEFAULT_STEPS = 32
DEFAULT_REFINE = 6


def max_mip(depth: np.ndarray) -> list[np.ndarray]:
    """Minimum-depth (maximum-height) pyramid of a bilinear depth field.

    Level 0 holds, for each cell between four texel centres (cell (r, c) has corners (r, c),
    (r, c+1), (r+1, c), (r+1, c+1), wrapped), the smallest corner depth: a bilinear patch's extremes
    lie at its corners, so no point of the cell is shallower. Each level above is the minimum of
    2 x 2 nodes (an odd last row or column is kept alone), up to a single node.
    """
    d = np.asarray(depth, np.float32)
    cell = np.minimum(np.minimum(d, np.roll(d, -1, 1)), np.minimum(np.roll(d, -1, 0), np.roll(d, (-1, -1), (0, 1))))
    levels = [cell]
    while levels[-1].shape != (1, 1):
        a = levels[-1]
        h, w = a.shape
        if h % 2:
            a = np.concatenate([a, a[-1:]], 0)
        if w % 2:
            a = np.concatenate([a, a[:, -1:]], 1)
        a = np.minimum(np.minimum(a[0::2, 0::2], a[1::2, 0::2]), np.minimum(a[0::2, 1::2], a[1::2, 1::2]))
        levels.append(a)
    return levels


def box_pyramid(img: np.ndarray) -> list[np.ndarray]:
    """Mip pyramid of an (H, W, C) map by 2 x 2 box averages (wrapped tiles; an odd last row or
    column is averaged with its own copy), down to 1 x 1."""
    levels = [np.asarray(img, np.float32)]
    while levels[-1].shape[:2] != (1, 1):
        a = levels[-1]
        h, w = a.shape[:2]
        if h % 2:
            a = np.concatenate([a, a[-1:]], 0)
        if w % 2:
            a = np.concatenate([a, a[:, -1:]], 1)
        a = 0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2])
        levels.append(a.astype(np.float32))
    return levels


@dataclass
class DepthStack:
    """Flattened depth layers for the intersection kernels."""

    dflat: np.ndarray
    doff: np.ndarray
    dh: np.ndarray
    dw: np.ndarray
    dwt: np.ndarray
    dtile: np.ndarray
    dlow: float
    mflat: np.ndarray
    moff: np.ndarray
    mh: np.ndarray
    mw: np.ndarray
    nlev: int

    def args(self, use_mip: bool = True):
        """The kernels' depth-stack arguments; ``use_mip=False`` hides the pyramid (nlev = 0)."""
        return (self.dflat, self.doff, self.dh, self.dw, self.dwt, self.dtile, self.dlow,
                self.mflat, self.moff, self.mh, self.mw, self.nlev if use_mip else 0)


class ShadeStack(NamedTuple):
    """Flattened normal + AO layers (Eq. 1, Eq. 6) for the render kernel: every layer's box
    pyramid of (nx, ny, AO) texels in ``sflat``; ``soff``, ``sh``, ``sw`` (layers x levels) the
    offset and size of each level; ``snlev`` the levels per layer; ``stile`` each layer's tile
    factor, ``swn`` its Eq. 1 normal weight, ``sk`` its Eq. 6 depth factor, ``sao`` 1 where it
    carries AO."""

    sflat: np.ndarray
    soff: np.ndarray
    sh: np.ndarray
    sw: np.ndarray
    snlev: np.ndarray
    stile: np.ndarray
    swn: np.ndarray
    sk: np.ndarray
    sao: np.ndarray


class ColorPyramid(NamedTuple):
    """The albedo's box pyramid in linear light, flattened: ``cflat`` the texels, ``coff``,
    ``ch``, ``cw`` each level's offset and size, ``cnlev`` the level count."""

    cflat: np.ndarray
    coff: np.ndarray
    ch: np.ndarray
    cw: np.ndarray
    cnlev: int


def depth_stack(layers) -> DepthStack:
    """layers: iterable of (depth (H, W) in [0, 1], tile > 0, weight >= 0); weights normalised.

    Zero-weight layers are dropped. With a single layer, its maximum-mipmap pyramid is built for
    the exact search.
    """
    layers = [(np.asarray(d, np.float32), float(t), float(w)) for d, t, w in layers if float(w) > 0]
    if not layers:
        raise UsageError("the depth weights (wd) of all layers are 0: at least one must be > 0")
    for d, t, _w in layers:
        if d.ndim != 2 or d.size == 0:
            raise UsageError(f"a depth layer must be a non-empty (H, W) map, got shape {d.shape}")
        if not np.all(np.isfinite(d)):
            raise UsageError("a depth layer holds NaN or Inf values")
        if not (t > 0 and np.isfinite(t)):
            raise UsageError(f"tile {t}: expected a finite number > 0")
    tot = sum(w for _, _, w in layers)
    dflat = np.concatenate([np.clip(d, 0.0, 1.0).ravel() for d, _, _ in layers]).astype(np.float32)
    sizes = [d.size for d, _, _ in layers]
    doff = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    dh = np.array([d.shape[0] for d, _, _ in layers], np.int64)
    dw = np.array([d.shape[1] for d, _, _ in layers], np.int64)
    dwt = np.array([w / tot for _, _, w in layers], np.float64)
    dtile = np.array([t for _, t, _ in layers], np.float64)
    dlow = float(sum(wt * float(np.clip(d, 0, 1).min()) for wt, (d, _, _) in zip(dwt, layers, strict=True)))
    if len(layers) == 1:
        levels = max_mip(np.clip(layers[0][0], 0.0, 1.0))
        mflat = np.concatenate([lv.ravel() for lv in levels]).astype(np.float32)
        moff = np.concatenate([[0], np.cumsum([lv.size for lv in levels])[:-1]]).astype(np.int64)
        mh = np.array([lv.shape[0] for lv in levels], np.int64)
        mw = np.array([lv.shape[1] for lv in levels], np.int64)
        nlev = len(levels)
    else:
        # one pyramid level per layer (nodes of STACK_LEVEL_CELLS^2 cells) bounds the Eq. 2 sum
        level = int(np.log2(STACK_LEVEL_CELLS))
        coarse = []
        for d, _, _ in layers:
            lv = max_mip(np.clip(d, 0.0, 1.0))
            coarse.append(lv[min(level, len(lv) - 1)])
        mflat = np.concatenate([c.ravel() for c in coarse]).astype(np.float32)
        moff = np.concatenate([[0], np.cumsum([c.size for c in coarse])[:-1]]).astype(np.int64)
        mh = np.array([c.shape[0] for c in coarse], np.int64)
        mw = np.array([c.shape[1] for c in coarse], np.int64)
        nlev = level + 1
    return DepthStack(dflat, doff, dh, dw, dwt, dtile, dlow, mflat, moff, mh, mw, nlev)


def search_mode(search: str) -> int:
    """The kernels' code of a ``--search`` mode (an index into SEARCH_MODES); UsageError else."""
    if search not in SEARCH_MODES:
        raise UsageError(f"--search {search!r}: expected one of {', '.join(SEARCH_MODES)}")
    return SEARCH_MODES.index(search)


#: Most linear-search steps the CPU preview takes.
MAX_STEPS = 100000


def check_steps(steps, refine, *, max_steps=MAX_STEPS) -> tuple[int, int]:
    """(steps, refine) with their defaults; UsageError naming the range (``max_steps``: the
    caller's own bound, the WebGL shader's for ``view``)."""
    steps = DEFAULT_STEPS if steps is None else int(steps)
    refine = DEFAULT_REFINE if refine is None else int(refine)
    if not 1 <= steps <= max_steps:
        raise UsageError(f"--steps {steps}: expected an integer from 1 to {max_steps}")
    if not 0 <= refine <= 64:
        raise UsageError(f"--refine {refine}: expected an integer from 0 to 64")
    return steps, refine


def intersect(stack: DepthStack, s0, t0, sd, td, *, search: str = "exact", steps=None,
              refine=None, use_mip: bool = True) -> np.ndarray:
    """Depth d of the first hit of rays s(d) = s0 + sd d, t(d) = t0 + td d with the depth stack.

    Rays start on the polygon (d = 0) at texture point (s0, t0) and move (sd, td) texture units
    per unit of depth. Returns d in [0, 1] per ray (float64). ``use_mip=False`` forces the
    pyramid-free exact traversal (for tests of both paths; with a stack, the plain cell walk).
    """
    from mrtool._native import relief as K

    mode = search_mode(search)
    steps, refine = check_steps(steps, refine)
    # contiguous float64 rays of one shape (the kernel checks format and contiguity, not values)
    s0, t0, sd, td = (np.ascontiguousarray(np.broadcast_to(np.asarray(x, np.float64), np.shape(s0)).ravel())
                      for x in (s0, t0, sd, td))
    out = np.empty(s0.shape[0], np.float64)
    K.intersect(mode, *stack.args(use_mip), s0, t0, sd, td, steps, refine, out, threads.current())
    return out


#: ``shadows`` values of the renderer and the kernel's codes for them: no self-shadowing, a
#: shadow ray through the relief, the horizon map (issue 17; True / False mean ray / off).
SHADOW_MODES = {"off": 0, "ray": 1, "horizon": 2}


def shadow_code(shadows) -> int:
    """0, 1 or 2 for ``shadows`` (True, False, a name of SHADOW_MODES or a code); UsageError else."""
    if shadows is True or shadows is False:
        return int(shadows)
    if isinstance(shadows, int) and shadows in SHADOW_MODES.values():
        return shadows
    if shadows in SHADOW_MODES:
        return SHADOW_MODES[shadows]
    raise UsageError(f"--shadows {shadows!r}: use one of {', '.join(SHADOW_MODES)}")


class ReliefShader:
    """The one front of the render kernel: it packs the scene (mesh, camera, light), the relief
    (depth stack, shading stack, colour pyramid, search and depth scale) and the shading constants
    once; :meth:`shade` then shades every pixel of a triangle-index image.

    mesh: a :class:`mrtool.preview.meshes.Mesh` of contiguous float64 arrays (int32 triangles);
    cam: the :class:`mrtool.preview.camera.Camera` the triangle indices were rasterised with (a
    camera with the same eye, basis and aspect serves for another resolution); light: unit
    direction towards the light; stack: :func:`depth_stack`; shade: :class:`ShadeStack`; color:
    :class:`ColorPyramid`; depth_scale > 0; tile: texture repeats per unit of the mesh's
    coordinates; horizons: the (H, W, 8) horizon map (sin of elevation, :func:`mrtool.ao.bake_ao_outputs`)
    that ``shadows="horizon"`` reads, or None.
    """

    def __init__(self, mesh, cam, light, stack: DepthStack, shade: ShadeStack, color: ColorPyramid,
                 *, depth_scale: float, tile: float = 1.0, search: str = "exact", steps=None,
                 refine=None, horizons=None):
        from mrtool._native import relief as K

        self._kernel = K.render
        steps, refine = check_steps(steps, refine)
        r, u, f = cam.basis()
        tx, ty = cam.tan_half()
        self._scene = (mesh.positions, cam.eye, mesh.triangles, mesh.uv, mesh.tangents,
                       mesh.bitangents, mesh.normals, r, u, f, tx, ty, np.asarray(light, float))
        self._relief = (search_mode(search), *stack.args(), *shade, *color, depth_scale,
                        float(tile), steps, refine)
        self._constants = (S.AMBIENT, S.DIFFUSE, S.SPECULAR, S.SHININESS, S.SHADOW_BIAS, S.MIN_COS,
                           S.BACKGROUND)
        self._hmap = (np.zeros((1, 1, 8), np.float32) if horizons is None
                      else np.ascontiguousarray(horizons, np.float32))
        self._has_horizons = horizons is not None

    def shade(self, tri_id, rgb, aov, counters, *, shadows=True, ao: bool = True) -> None:
        """Shade the pixels of ``tri_id`` ((H, W) int32, -1 = background) into ``rgb`` ((H, W, 3)
        float32, linear light) and ``aov`` ((H, W, 4) float32: u, v, depth, hit); ``counters``
        ((H, 2) int64) receives per row the shadow rays traced (or horizon lookups) and the pixels
        shaded. ``shadows``: see :func:`shadow_code`; "horizon" needs the shader's horizon map."""
        code = shadow_code(shadows)
        if code == 2 and not self._has_horizons:
            raise UsageError("shadows from the horizon map need ReliefShader(..., horizons=...)")
        self._kernel(tri_id, *self._scene, *self._relief, code, int(bool(ao)), *self._constants,
                     rgb, aov, counters, self._hmap, threads.current())
