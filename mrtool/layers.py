"""Layers of a meta-relief texture (Eqs. 1 and 2): the one home of the concept.

``LayerSpec`` names a layer and how it enters the combination (``PATH[:wn=W,wd=W,tile=T]`` on the
command line, a ``layers`` entry in a recipe); ``Layer`` is a layer read into arrays, what
``mrtool.combine`` bakes and ``mrtool.preview.render`` renders.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

from .errors import UsageError
from .preview import TILE_RANGE  # constants only: mrtool.preview imports nothing heavy

_KEYS = ("wn", "wd", "tile")


@dataclass(frozen=True)
class LayerSpec:
    """One layer: ``wn`` weights its normal (Eq. 1), ``wd`` its depth (Eq. 2), both >= 0;
    ``tile`` > 0 is how many times it repeats across the output (fractional allowed).

    ``path``: the layer's file (commands), or in a recipe the name of its ``[sources]`` entry.
    Recipes add ``derive`` (per-layer derive overrides) and ``where`` (the recipe key, for messages).
    """

    path: str
    wn: float = 1.0
    wd: float = 1.0
    tile: float = 1.0
    derive: dict = field(default_factory=dict, compare=False)
    where: str = field(default="", compare=False)

    @property
    def unused(self) -> bool:
        """True when both weights are zero: such a layer is never read."""
        return self.wn == 0.0 and self.wd == 0.0

    def __str__(self) -> str:
        return f"{self.path}:wn={self.wn:g},wd={self.wd:g},tile={self.tile:g}"


@dataclass
class Layer:
    """One relief layer read into arrays, and how it enters the combination (Eqs. 1 and 2).

    normal: (h, w, 3) unit OpenGL normals; ao: (h, w) visibility in [0, 1]; depth: (h, w) in
    [0, 1] (0 = top); depth_scale: > 0, in tile widths, the scale the maps were made at; wn, wd:
    weights >= 0; tile: > 0, repeats across the result (relative to the base layer when rendering,
    may be fractional); name: for messages only. ``mrtool.combine`` needs every map of a layer it
    uses; the renderer accepts None for maps it does not need (no AO, a weight of 0) and for an
    unknown depth scale (the base layer's is used).
    """

    normal: object
    ao: object = None
    depth: object = None
    depth_scale: float | None = None
    wn: float = 1.0
    wd: float = 1.0
    tile: float = 1.0
    name: str = "layer"


def parse_layer_spec(text: str) -> LayerSpec:
    """``PATH[:wn=W,wd=W,tile=T]`` -> LayerSpec. UsageError naming the spec and what is allowed.

    The options are taken after the last ':' only when it is followed by ``key=value`` pairs, so paths
    containing ':' (Windows drives, odd names) still work.
    """
    text = str(text)
    path, opts = text, ""
    head, sep, tail = text.rpartition(":")
    if sep and tail and all("=" in part for part in tail.split(",")):
        path, opts = head, tail
    if not path:
        raise UsageError(f"layer {text!r}: no file path; expected PATH[:wn=W,wd=W,tile=T]")
    values = {"wn": 1.0, "wd": 1.0, "tile": 1.0}
    seen = set()
    for part in filter(None, opts.split(",")):
        key, _, raw = part.partition("=")
        key = key.strip()
        if key not in _KEYS:
            raise UsageError(f"layer {text!r}: unknown key {key!r}; use wn=, wd= and tile=")
        if key in seen:
            raise UsageError(f"layer {text!r}: {key} given twice")
        seen.add(key)
        try:
            value = float(raw)
        except ValueError:
            raise UsageError(f"layer {text!r}: {key}={raw!r} is not a number") from None
        if not math.isfinite(value):
            raise UsageError(f"layer {text!r}: {key}={raw} must be finite")
        if key in ("wn", "wd") and value < 0:
            raise UsageError(f"layer {text!r}: {key}={raw}: weights must be >= 0")
        if key == "tile" and not TILE_RANGE[0] <= value <= TILE_RANGE[1]:
            # as preview's --tile, and for the same reason (the renderers' float32 coordinates)
            raise UsageError(f"layer {text!r}: tile={raw}: the tile factor must be {TILE_RANGE[0]:g} to "
                             f"{TILE_RANGE[1]:g}")
        values[key] = value
    return LayerSpec(path=os.fspath(path), **values)
