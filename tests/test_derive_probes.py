"""tools/derive_probes.py's helpers (the probes themselves need the corpus, which the tests never
read), and the bench's naive Sobel slopes."""

import importlib.util
import itertools
import math
import os

import numpy as np
import pytest

from mrtool.bench import derive as bd

_TOOLS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tools")
_spec = importlib.util.spec_from_file_location("derive_probes_tool", os.path.join(_TOOLS, "derive_probes.py"))
dp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(dp)


def _brute_wrapped_distance(mask):
    """Distance of every texel to the nearest True texel on the torus, by trying every pair."""
    h, w = mask.shape
    pts = np.argwhere(mask)
    out = np.empty((h, w))
    for i, j in itertools.product(range(h), range(w)):
        dy = np.abs(pts[:, 0] - i)
        dx = np.abs(pts[:, 1] - j)
        dy = np.minimum(dy, h - dy)
        dx = np.minimum(dx, w - dx)
        out[i, j] = np.sqrt(dy * dy + dx * dx).min()
    return out


@pytest.mark.parametrize("shape,seed", [((9, 13), 0), ((16, 16), 1), ((5, 31), 2)])
def test_wrapped_distance_matches_brute_force(shape, seed):
    rng = np.random.default_rng(seed)
    mask = rng.random(shape) < 0.08
    mask[0, 0] = True  # at least one edge texel
    np.testing.assert_allclose(dp.wrapped_distance(mask), _brute_wrapped_distance(mask), atol=1e-12)


def test_wrapped_distance_by_hand():
    # one edge texel on an 8 x 8 torus: the farthest texel is 4 rows and 4 columns away
    mask = np.zeros((8, 8), bool)
    mask[1, 6] = True
    d = dp.wrapped_distance(mask)
    assert d[1, 6] == 0.0
    assert d[5, 2] == pytest.approx(math.hypot(4, 4))
    assert d[1, 0] == pytest.approx(2.0)  # across the seam: columns 6 -> 7 -> 0


def test_distance_channels_shape_and_range():
    rng = np.random.default_rng(4)
    photo = rng.random((24, 40, 3)).astype(np.float32)
    ch = dp.distance_channels(photo)
    assert ch.shape == (24, 40, 1 + len(dp.EDGE_SHARES))
    assert np.isfinite(ch).all()
    assert (ch[..., 1:] >= 0).all()
    # a larger share of edge texels leaves every texel at most as far from an edge
    assert (ch[..., 1] <= ch[..., 2] + 1e-12).all()


def test_sobel_slopes_of_a_wrapped_sine():
    # z = 1 - depth with depth = (1 + sin(2 pi s)) / 2: dz/ds = -pi cos(2 pi s); Sobel's smoothing
    # across the slope leaves a function of s alone unchanged, its central difference gives
    # sin(2 pi / W) / (2 pi / W) of the exact slope
    h, w = 8, 32
    s = (np.arange(w) + 0.5) / w
    depth = np.broadcast_to((1 + np.sin(2 * np.pi * s)) / 2, (h, w)).astype(np.float64)
    p, q = bd.sobel_slopes(depth)
    k = 2 * np.pi / w
    np.testing.assert_allclose(p, np.broadcast_to(-np.pi * np.cos(2 * np.pi * s) * np.sin(k) / k, (h, w)),
                               atol=1e-12)
    np.testing.assert_allclose(q, 0.0, atol=1e-12)


@pytest.mark.parametrize("mortar,sign", [(+1.0, +1.0), (-1.0, -1.0)])
def test_key_light_margin_tells_the_mortars_polarity_on_a_clean_lit_wall(mortar, sign):
    """The key-light sign probe on the case it is built for: bricks lit from the top (40 degrees up)
    over an albedo whose mortar is dark (the photo the right way up for "dark is deep": keep, > 0)
    or light (upside down: flip, < 0). On the corpus it flips right and wrong sets alike
    (docs/derive.md); here the cue is clean."""
    from mrtool import synth
    from tests.test_derive import lit_photo

    height = 1.0 - synth.synth("bricks", 128)
    albedo = 0.5 + 0.3 * mortar * (height - 0.5)
    grey = np.clip(0.5 * lit_photo(height, 90.0, 40.0) + 0.5 * albedo, 0, 1)
    margin = dp.key_light_margin(np.repeat(grey[..., None], 3, axis=2).astype(np.float32))
    assert sign * margin > 0.002
