"""tools/train_derive_net.py's ship rule: the paired bootstrap of a learned model's gain over the
classical default (numpy only; torch and the corpus are never needed by the tests)."""

import importlib.util
import os

import numpy as np

_TOOLS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tools")
_spec = importlib.util.spec_from_file_location("train_derive_net_tool", os.path.join(_TOOLS, "train_derive_net.py"))
tn = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tn)


def test_a_constant_gain_has_no_spread():
    rc = np.random.default_rng(1).uniform(-0.3, 0.9, 200)
    gain, lo, hi = tn.paired_gain(rc + 0.02, rc)
    assert np.isclose(gain, 0.02) and np.isclose(lo, 0.02) and np.isclose(hi, 0.02)


def test_the_interval_is_paired_and_covers_a_zero_mean_gain():
    rng = np.random.default_rng(2)
    rc = rng.uniform(-0.5, 0.9, 300)  # wide spread between sets: an unpaired test would drown in it
    noise = rng.normal(0, 0.01, 300)
    noise -= noise.mean()
    gain, lo, hi = tn.paired_gain(rc + noise, rc)
    assert abs(gain) < 1e-12 and lo < 0 < hi
    # the interval is that of the mean of the differences: about +-1.96 sd / sqrt(n)
    half = 1.96 * noise.std() / np.sqrt(len(noise))
    assert 0.8 * half < (hi - lo) / 2 < 1.2 * half


def test_a_small_gain_is_not_a_clear_margin():
    rng = np.random.default_rng(3)
    rc = rng.uniform(0, 0.8, 250)
    g = rng.normal(0.007, 0.03, 250)  # the size of the abs_r net's gain on validation
    gain, lo, hi = tn.paired_gain(rc + g, rc)
    assert lo > 0 and gain < tn.SHIP_MARGIN  # real, but under the margin the issue asks for
    gain, lo, _ = tn.paired_gain(rc + g + 0.01, rc)
    assert gain >= tn.SHIP_MARGIN and lo > 0
