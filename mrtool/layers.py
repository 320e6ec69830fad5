"""Layer specifications ``PATH[:wn=W,wd=W,tile=T]`` for combine and preview (Eq. 1 and 2)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from .errors import UsageError

_KEYS = ("wn", "wd", "tile")


@dataclass(frozen=True)
class LayerSpec:
    """One layer: ``wn`` weights its normal (Eq. 1), ``wd`` its depth (Eq. 2), both >= 0;
    ``tile`` > 0 is how many times it repeats across the output (fractional allowed)."""

    path: str
    wn: float = 1.0
    wd: float = 1.0
    tile: float = 1.0

    @property
    def unused(self) -> bool:
        """True when both weights are zero: such a layer is never read."""
        return self.wn == 0.0 and self.wd == 0.0

    def __str__(self) -> str:
        return f"{self.path}:wn={self.wn:g},wd={self.wd:g},tile={self.tile:g}"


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
        if key == "tile" and value <= 0:
            raise UsageError(f"layer {text!r}: tile={raw}: the tile factor must be > 0")
        values[key] = value
    return LayerSpec(path=os.fspath(path), **values)
