"""Make the synthetic bricks relief texture `make demo-preview` renders beside the packed fixtures.

    python tools/preview_textures.py OUTDIR

Writes OUTDIR/bricks_relief.png: `mrtool.synth` bricks (exactly known geometry: the clearest check
that bricks stand out and mortar recedes), normals from the depth, AO baked by `mrtool.ao` (paper
Section IV), packed per CONVENTIONS.md, 16-bit, depth scale recorded. `mrtool pack` needs a normal
map file, which a synthetic depth map does not come with; this script is that one step.
"""

from __future__ import annotations

import os
import sys

from mrtool import ao, io, maps, synth

DEPTH_SCALE = 0.06


def main(outdir: str) -> None:
    os.makedirs(outdir, exist_ok=True)
    depth = synth.synth("bricks", 256)
    packed = maps.pack_relief(maps.normals_from_depth(depth, DEPTH_SCALE), ao.bake_ao(depth, DEPTH_SCALE), depth)
    io.write_image(os.path.join(outdir, "bricks_relief.png"), packed, bits="16",
                   metadata={"kind": "relief", "depth_scale": DEPTH_SCALE, "normal_convention": "opengl",
                             "params": {"source": "mrtool synth bricks 256", "ao": "mrtool.ao.bake_ao"}})


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
