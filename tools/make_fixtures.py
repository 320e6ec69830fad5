"""Regenerate fixtures/ from ../shared/data: 2x2 box-downscaled (512 -> 256) copies of the real samples.

Run from the project root: ``python tools/make_fixtures.py [SHARED_DATA]``. Colour photos and
normal maps are averaged in their stored encoding (what a texture tool's downscale does; normals are
renormalised by mrtool when decoded). Output bytes are deterministic. Not part of the package.
"""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mrtool import io  # noqa: E402

SETS = {
    "redeclipse_wicked_wickedstone5": ["wickedstone5.jpg", "wickedstone5n.jpg", "wickedstone5z.jpg"],
    "nexuiz_terraintex_rock02b": ["rock02b.png", "rock02b_norm.png"],
    "cube2_castell_wall_gk_v03": ["castell_wall_gk_v03_cc.jpg", "castell_wall_gk_v03_nm.jpg", "castell_wall_gk_v03_hm.jpg"],
    "skimage": ["brick.png", "gravel.png"],
}
MAX_SIZE = 256


def downscale(pixels: np.ndarray) -> np.ndarray:
    while pixels.shape[0] > MAX_SIZE or pixels.shape[1] > MAX_SIZE:
        h, w = pixels.shape[0] // 2 * 2, pixels.shape[1] // 2 * 2
        p = pixels[:h, :w].astype(np.float64)
        pixels = ((p[0::2, 0::2] + p[1::2, 0::2] + p[0::2, 1::2] + p[1::2, 1::2]) / 4).astype(np.float32)
    return pixels


def main() -> None:
    src_root = sys.argv[1] if len(sys.argv) > 1 else os.path.join("..", "shared", "data", "textures")
    for folder, files in SETS.items():
        os.makedirs(os.path.join("fixtures", folder), exist_ok=True)
        for name in files:
            img = io.read_image(os.path.join(src_root, folder, name))
            small = downscale(img.pixels)
            if small.shape[2] == 3 and np.ptp(small, axis=2).max() < 8 / 255:
                small = small.mean(axis=2, keepdims=True)  # a grey map stored as RGB (the JPEG height maps)
            out = os.path.join("fixtures", folder, name)
            io.write_image(out, small, bits="8", colorspace=None)
            print(f"{out}: {small.shape[1]}x{small.shape[0]}x{small.shape[2]}")


if __name__ == "__main__":
    main()
