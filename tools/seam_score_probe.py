"""How well mrtool's seam score tells photos that tile from photos that do not, on the corpus.

    python tools/seam_score_probe.py [--root .corpus] [--k 1/512,1/128,1/64,1/32]

Reads the train and validation photos at 512 texels (tools/corpus.py; the test split is not
read). For each photo and for a crop of it (60 to 90 % of each side at a random place, seed 0: a
crop of a tiling texture does not tile), it prints the share flagged as "does not tile" (score
above mrtool.inspect.SEAM_WARNING_SCORE) and the share that "tiles" (below SEAM_TILES_BELOW), for
the shipped score and for a variant whose denominator is at least the k-th strongest interior line
jump (k a fraction of the lines), which was meant to spare tiling textures that put a hard edge at
their border. docs/derive.md ("Photos that do not tile") gives the numbers and why the variant is
not shipped. --list names the photos the shipped score flags, for looking at them tiled 2 x 2.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
from fractions import Fraction

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from mrtool import inspect, io  # noqa: E402


def line_jumps(p: np.ndarray, axis: int):
    """(border jump, jumps between interior neighbours in order) along one axis, all channels."""
    d = np.abs(np.diff(p, axis=axis)).mean(axis=(1 - axis, 2))
    border = np.abs(np.take(p, 0, axis) - np.take(p, -1, axis)).mean()
    return border, d


def score(p: np.ndarray, k: float | None = None) -> float:
    """The seam score as mrtool.inspect.seam_score computes it (k None), or the variant."""
    ratios = []
    for axis in (0, 1):
        border, d = line_jumps(p, axis)
        denom = max(0.5 * (d[0] + d[-1]), 0.5 * d.mean())
        if k is not None:
            kth = max(1, int(round(k * p.shape[axis])))
            denom = max(denom, np.sort(d)[::-1][kth - 1])
        ratios.append(border / max(denom, 1e-12))
    return max(ratios)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=".corpus")
    ap.add_argument("--k", default="1/512,1/128,1/64,1/32")
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args(argv)
    ks = [float(Fraction(x)) for x in a.k.split(",")]
    files = sorted(glob.glob(os.path.join(a.root, "sets", "512", "train", "*_photo.png")) +
                   glob.glob(os.path.join(a.root, "sets", "512", "validate", "*_photo.png")))
    if not files:
        print(f"no photos under {a.root}/sets/512: run tools/corpus.py first", file=sys.stderr)
        return 1
    rng = np.random.default_rng(0)
    rows, flagged = [], []
    for f in files:
        p = io.read_image(f).pixels[..., :3].astype(np.float64)
        h, w = p.shape[:2]
        ch, cw = int(h * rng.uniform(0.6, 0.9)), int(w * rng.uniform(0.6, 0.9))
        y, x = rng.integers(0, h - ch), rng.integers(0, w - cw)
        crop = p[y:y + ch, x:x + cw]
        rows.append([(score(p, k), score(crop, k)) for k in [None] + ks])
        if rows[-1][0][0] > inspect.SEAM_WARNING_SCORE:
            flagged.append((os.path.basename(f), rows[-1][0][0]))
    r = np.array(rows)   # (photos, variants, photo/crop)
    print(f"{len(files)} photos (train + validate, 512 texels)")
    print("| score | photos flagged | photos 'tiles' | crops flagged | crops 'tiles' |")
    print("| --- | --- | --- | --- | --- |")
    for j, name in enumerate(["shipped"] + [f"k = {x}" for x in a.k.split(",")]):
        full, crop = r[:, j, 0], r[:, j, 1]
        print(f"| {name} | {np.mean(full > inspect.SEAM_WARNING_SCORE):.1%} | "
              f"{np.mean(full < inspect.SEAM_TILES_BELOW):.1%} | {np.mean(crop > inspect.SEAM_WARNING_SCORE):.1%} | "
              f"{np.mean(crop < inspect.SEAM_TILES_BELOW):.1%} |")
    if a.list:
        for name, s in flagged:
            print(f"{s:7.1f}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
