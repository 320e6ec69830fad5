"""Normal map vs depth map agreement and green-convention detection (derive.compare_normal_depth)."""

import numpy as np
import pytest
from scipy import ndimage

from mrtool import derive as dv
from mrtool import maps


def smooth_depth(h, w, seed):
    rng = np.random.default_rng(seed)
    d = ndimage.gaussian_filter(rng.random((h, w)), 4.0, mode="grid-wrap")
    return ((d - d.min()) / np.ptp(d)).astype(np.float32)


def opengl_normals(depth, depth_scale):
    return maps.normals_from_slopes(*maps.depth_slopes(depth, depth_scale))


@pytest.mark.parametrize("shape", [(96, 96), (64, 80)])
def test_detects_opengl_and_directx_and_fits_the_scale(shape):
    d = smooth_depth(*shape, seed=1)
    n = opengl_normals(d, 0.07)
    r = dv.compare_normal_depth(n, d)
    assert r["green"] == "opengl" and not r["depth_inverted"]
    assert r["x_correlation"] > 0.999 and r["y_correlation"] > 0.999
    assert r["depth_scale"] == pytest.approx(0.07, rel=1e-3)
    assert r["mean_angle_deg"] < 0.01 and r["within_5deg"] == 1.0
    nd = n.copy()
    nd[..., 1] *= -1
    r = dv.compare_normal_depth(nd, d)
    assert r["green"] == "directx" and not r["depth_inverted"]
    assert r["y_correlation"] > 0.999 and r["mean_angle_deg"] < 0.01


@pytest.mark.parametrize("green", ["opengl", "directx"])
def test_a_height_map_given_as_depth_is_recognised(green):
    d = smooth_depth(64, 64, seed=2)
    n = opengl_normals(d, 0.1)
    if green == "directx":
        n[..., 1] *= -1
    r = dv.compare_normal_depth(n, 1.0 - d)  # white = high: a height map
    assert r["depth_inverted"] and r["green"] == green
    assert r["mean_angle_deg"] < 0.01


def test_unrelated_maps_agree_badly_and_claim_no_convention():
    d = smooth_depth(64, 64, seed=3)
    n = opengl_normals(smooth_depth(64, 64, seed=4), 0.1)
    r = dv.compare_normal_depth(n, d)
    assert r["x_correlation"] < 0.3
    assert r["mean_angle_deg"] > 0.5 * r["flat_mean_angle_deg"]


def test_orientation_is_claimed_only_when_the_x_slopes_correlate():
    s = (np.arange(48) + 0.5) / 48
    along_s = np.broadcast_to(0.5 + 0.5 * np.sin(2 * np.pi * s)[None, :], (48, 48)).astype(np.float32)
    along_t = np.ascontiguousarray(along_s.T)
    # normals that slope only along s, against a depth that changes only along t: no x slope in common
    r = dv.compare_normal_depth(opengl_normals(along_s, 0.1), along_t)
    assert r["x_correlation"] == 0.0 and not r["orientation_known"] and r["green"] == "unknown"
    r = dv.compare_normal_depth(opengl_normals(along_s, 0.1), 1.0 - along_s)
    assert r["orientation_known"] and r["depth_inverted"]


def test_noisy_normals_still_detected():
    d = smooth_depth(128, 128, seed=5)
    n = opengl_normals(d, 0.05).astype(np.float64)
    n[..., 1] *= -1
    n += np.random.default_rng(6).normal(0, 0.05, n.shape)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    r = dv.compare_normal_depth(n.astype(np.float32), d)
    assert r["green"] == "directx" and 0.5 < r["y_correlation"] < 1.0
    assert r["depth_scale"] == pytest.approx(0.05, rel=0.2)
