"""tools/fit_derive.py (derive's fit on the corpus): the closed-form per-set r and the two
objectives, on small synthetic sets (the real corpus is never needed by the tests)."""

import importlib.util
import os

import numpy as np
import pytest

from mrtool import derive as dv
from mrtool.bench.derive import pearson

_TOOLS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tools")
_spec = importlib.util.spec_from_file_location("fit_derive_tool", os.path.join(_TOOLS, "fit_derive.py"))
fd = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fd)


def _synthetic_stats(n=40, f=8, seed=3):
    """(G, c) of n sets whose bands have covariance G_s and whose height's covariance with them is
    c_s = G_s v_s, with v_s around one shared direction and each set's best |r| = sqrt(0.5)."""
    rng = np.random.default_rng(seed)
    shared = rng.normal(size=f)
    gs, cs = [], []
    for _ in range(n):
        a = rng.normal(size=(f, f))
        g = a @ a.T / f + 0.1 * np.eye(f)
        v = shared + 0.7 * rng.normal(size=f)
        c = g @ v
        c *= np.sqrt(0.5 / (c @ np.linalg.solve(g, c)))
        gs.append(g)
        cs.append(c)
    return np.array(gs), np.array(cs)


def test_closed_form_r_is_the_pearson_r_of_the_weighted_bands():
    rng = np.random.default_rng(5)
    photo = rng.random((32, 48, 3)).astype(np.float32)
    height = rng.random((32, 48)).astype(np.float32) + dv.luminance(photo)
    G, c = fd.set_stats(photo, height, dv.HEIGHT_CHANNELS)
    chans = dv.colour_channels(photo, levels=255)
    for _ in range(3):
        w = rng.normal(size=(len(dv.HEIGHT_CHANNELS), 8))
        direct = pearson(dv.height_signal(chans, w), height)
        assert abs(fd.mean_r(w.ravel(), G[None], c[None])[0] - direct) < 1e-4


def test_polarity_free_objective_ignores_which_way_up_each_set_is():
    G, c = _synthetic_stats()
    flips = np.where(np.arange(len(c)) % 4 == 0, -1.0, 1.0)  # a quarter of the sets upside down
    w_abs = fd.fit_mean_r(G, c, objective="abs_r")
    w_abs_flipped = fd.fit_mean_r(G, c * flips[:, None], objective="abs_r")
    # The same weights whichever way up each set's height is (signed so the mean r is positive).
    assert np.abs(w_abs - w_abs_flipped).max() < 1e-3
    assert fd.mean_r(w_abs, G, c).mean() > 0
    # The mean-r fit is pulled towards making the upside-down sets less wrong: other weights, and
    # a lower mean |r| than the polarity-free fit reaches.
    w_r = fd.fit_mean_r(G, c * flips[:, None])
    assert np.abs(w_r - w_abs_flipped).max() > 0.02
    assert np.abs(fd.mean_r(w_abs_flipped, G, c)).mean() > np.abs(fd.mean_r(w_r, G, c)).mean() + 1e-3
    # With every set the right way up, both objectives agree closely.
    assert np.abs(fd.fit_mean_r(G, c) - w_abs).max() < 0.05


def test_unknown_objective_is_refused():
    G, c = _synthetic_stats(n=4)
    with pytest.raises(ValueError, match="median"):
        fd.fit_mean_r(G, c, objective="median")
