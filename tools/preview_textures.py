"""Make the packed relief and meta-relief textures `make demo-preview` renders, from the fixtures.

    python tools/preview_textures.py OUTDIR

Writes OUTDIR/bricks_relief.png (`mrtool.synth` bricks: exactly known geometry, the clearest test of
"bricks stand out, mortar recedes"), OUTDIR/castell_relief.png (the castle wall: height -> depth, normals from the depth, AO),
OUTDIR/stone_relief.png (wickedstone, used as a fine detail layer) and OUTDIR/castell_meta.png (a
meta-relief: castle wall + stone at tile 2, Eq. 1 and 2 with weights 1 and 0.3, AO multiplied as in
the paper), all 16-bit RGBA packed per CONVENTIONS.md with their depth scale recorded.

AO comes from ``mrtool.tasks.ao.bake_ao`` (issue 3) when it is installed. Until then a coarse
stand-in is used: the CONVENTIONS.md ground-truth definition (mean over azimuth of cos^2 of the
horizon elevation) with 16 azimuths and nearest-texel horizons up to 24 texels, so the demo shows
AO at all. Once `mrtool pack` / `mrtool combine` (issue 4) are on main this script should give way
to them.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from mrtool import io, maps

FIX = os.path.join(os.path.dirname(__file__), "..", "fixtures")
BASE_SCALE = 0.06
DETAIL_SCALE = 0.02


def _standin_ao(depth: np.ndarray, depth_scale: float, directions: int = 16, reach: int = 24) -> np.ndarray:
    h, w = depth.shape
    z = depth_scale * (1.0 - depth.astype(np.float64))
    acc = np.zeros_like(z)
    for k in range(directions):
        a = 2 * np.pi * k / directions
        dx, dy = np.cos(a), np.sin(a)
        best = np.zeros_like(z)
        for r in range(1, reach + 1):
            ox, oy = int(round(dx * r)), int(round(dy * r))
            dist = np.hypot(ox / w, oy / h)
            if dist == 0:
                continue
            zz = np.roll(z, (oy, -ox), (0, 1))
            best = np.maximum(best, (zz - z) / dist)
        acc += 1.0 / (1.0 + best**2)  # cos^2(atan(slope))
    return (acc / directions).astype(np.float32)


def _ao(depth: np.ndarray, depth_scale: float) -> np.ndarray:
    try:
        from mrtool import ao as ao_module  # issue 3

        bake = getattr(ao_module, "bake_ao", None) or getattr(ao_module, "ao_map", None)
        if bake is not None:
            return np.asarray(bake(depth, depth_scale), np.float32)
    except ImportError:
        pass
    return _standin_ao(depth, depth_scale)


def _relief(height_file: str, depth_scale: float):
    img = io.read_image(height_file)
    depth = maps.depth_from_image(img, height=True)
    normal = maps.normals_from_depth(depth, depth_scale)
    return normal, _ao(depth, depth_scale), depth


def main(outdir: str) -> None:
    os.makedirs(outdir, exist_ok=True)
    from mrtool import synth

    db = synth.synth("bricks", 256)
    io.write_image(os.path.join(outdir, "bricks_relief.png"),
                   maps.pack_relief(maps.normals_from_depth(db, BASE_SCALE), _ao(db, BASE_SCALE), db), bits="16",
                   metadata={"kind": "relief", "depth_scale": BASE_SCALE, "normal_convention": "opengl",
                             "params": {"source": "mrtool synth bricks 256", "tool": "preview_textures"}})
    n1, a1, d1 = _relief(os.path.join(FIX, "cube2_castell_wall_gk_v03", "castell_wall_gk_v03_hm.jpg"), BASE_SCALE)
    io.write_image(os.path.join(outdir, "castell_relief.png"), maps.pack_relief(n1, a1, d1), bits="16",
                   metadata={"kind": "relief", "depth_scale": BASE_SCALE, "normal_convention": "opengl",
                             "params": {"source": "castell_wall_gk_v03_hm.jpg", "tool": "preview_textures"}})
    n2, a2, d2 = _relief(os.path.join(FIX, "redeclipse_wicked_wickedstone5", "wickedstone5z.jpg"), DETAIL_SCALE)
    io.write_image(os.path.join(outdir, "stone_relief.png"), maps.pack_relief(n2, a2, d2), bits="16",
                   metadata={"kind": "relief", "depth_scale": DETAIL_SCALE, "normal_convention": "opengl",
                             "params": {"source": "wickedstone5z.jpg", "tool": "preview_textures"}})
    # Meta-relief, detail at tile 2 (same resolution: 2x2 copies of the detail, box-downsampled).
    d2t = np.tile(d2, (2, 2)).reshape(d1.shape[0], 2, d1.shape[1], 2).mean(axis=(1, 3))
    w1, w2 = 1.0, 0.3
    depth = (w1 * d1 + w2 * d2t) / (w1 + w2)  # Eq. 2
    meta_scale = BASE_SCALE
    normal = maps.normals_from_depth(depth, meta_scale)
    ao = _ao(depth, meta_scale)
    io.write_image(os.path.join(outdir, "castell_meta.png"), maps.pack_relief(normal, ao, depth), bits="16",
                   metadata={"kind": "meta-relief", "depth_scale": meta_scale, "normal_convention": "opengl",
                             "params": {"layers": ["castell_wall_gk_v03_hm.jpg:wn=1,wd=1,tile=1",
                                                   "wickedstone5z.jpg:wn=0.3,wd=0.3,tile=2"],
                                        "tool": "preview_textures"}})


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
