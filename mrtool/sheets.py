"""Contact sheets: maps side by side in one picture, for looking at (never read back as data).

Public API::

    shaded(normals, ao=None, light=SHEET_LIGHT) -> (H, W) float32 in [0, 1]
    side_by_side(panels) -> (H, W_total) or (H, W_total, 3) float32 in [0, 1]

Every command that writes a sheet (``derive --sheet``, ``bake-ao --side-by-side``, ``pack`` and
``combine --contact-sheet``) lays it out here, so the panels, gaps and light agree between them.
"""

from __future__ import annotations

import numpy as np

#: Light for the shaded panels: from the upper left and above, the direction artists expect relief
#: to be lit from (a bump then reads as raised, a pit as sunk, and a relief upside down shows at a
#: glance). Tangent space, OpenGL: x along +s (right), y along +t (up), z out of the surface.
SHEET_LIGHT = (-0.5, 0.5, 0.7071)
#: Grey of the gaps between panels (neither black nor white, so a panel's border stays visible).
GAP_GREY = 0.5
#: A gap is this fraction of the first panel's width, and at least MIN_GAP texels.
GAP_FRACTION = 1 / 64
MIN_GAP = 2


def shaded(normals, ao=None, light=SHEET_LIGHT):
    """Lambert shading of unit OpenGL normals (H, W, 3) from ``light`` (normalised here), times
    ``ao`` (H, W) in [0, 1] when given: (H, W) float32 in [0, 1], 0 where the light is behind."""
    n = np.asarray(normals, np.float32)
    ell = np.asarray(light, np.float32)
    ell = ell / np.linalg.norm(ell)
    out = np.clip(n @ ell, 0.0, 1.0)
    if ao is not None:
        out = out * np.asarray(ao, np.float32)
    return out.astype(np.float32)


def side_by_side(panels):
    """The panels (each (H, W_i) grey or (H, W_i, C) with C >= 3 RGB(A), values in [0, 1]; clipped; a
    panel of 1 or 2 channels shows its first as grey; alpha is not shown) left to right,
    separated by gaps of GAP_GREY. All grey: (H, total) float32; else every panel as RGB,
    (H, total, 3) float32."""
    panels = [np.asarray(p, np.float32) for p in panels]
    if not panels:
        raise ValueError("side_by_side: no panels")
    h = panels[0].shape[0]
    if any(p.shape[0] != h for p in panels):
        raise ValueError(f"side_by_side: panels of different heights {[p.shape[0] for p in panels]}")
    # a panel with fewer than 3 channels (grey, grey + alpha) shows its first
    panels = [p[..., 0] if p.ndim == 3 and p.shape[2] < 3 else p for p in panels]
    rgb = any(p.ndim == 3 for p in panels)
    if rgb:
        panels = [p[..., :3] if p.ndim == 3 else np.repeat(p[..., None], 3, axis=2) for p in panels]
    width = max(MIN_GAP, int(panels[0].shape[1] * GAP_FRACTION))
    gap = np.full((h, width, 3) if rgb else (h, width), GAP_GREY, np.float32)
    parts = []
    for i, p in enumerate(panels):
        if i:
            parts.append(gap)
        parts.append(np.clip(p, 0.0, 1.0))
    return np.concatenate(parts, axis=1).astype(np.float32)
