"""maps: depth -> slopes -> normals and back, against analytic surfaces; the `mrtool normals` command."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool import derive as dv
from mrtool import io, maps
from mrtool.integrate import integrate_normals

from .conftest import assert_clean_error

#: Issue 6's accuracy target for normals of sinusoids at 256x256 (mean angular error, degrees).
MAX_MEAN_ERROR_DEG = 0.25


def angle_deg(a, b):
    # atan2(|a x b|, a . b): accurate for tiny angles, where arccos of a float32 dot is not.
    a = a.astype(np.float64)
    b = b.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1)))


def analytic_sine(h, w, a, b, depth_scale):
    """d = 0.5 + 0.5 sin(2 pi a s) sin(2 pi b t) at texel centres, and its exact unit normals."""
    s, t = maps.texel_centres(h, w)
    d = 0.5 + 0.5 * np.sin(2 * np.pi * a * s) * np.sin(2 * np.pi * b * t)
    # z = depth_scale (1 - d)
    dz_ds = -depth_scale * 0.5 * 2 * np.pi * a * np.cos(2 * np.pi * a * s) * np.sin(2 * np.pi * b * t)
    dz_dt = -depth_scale * 0.5 * 2 * np.pi * b * np.sin(2 * np.pi * a * s) * np.cos(2 * np.pi * b * t)
    n = np.stack([-dz_ds, -dz_dt, np.ones_like(d)], -1)
    return d.astype(np.float32), n / np.linalg.norm(n, axis=-1, keepdims=True)


@pytest.mark.parametrize("periods", [(1, 1), (2, 3), (4, 4), (8, 8), (3, 8)])
@pytest.mark.parametrize("depth_scale", [0.02, 0.05, 0.2, 1.0])
def test_sinusoids_at_256(periods, depth_scale):
    d, exact = analytic_sine(256, 256, *periods, depth_scale)
    err = angle_deg(maps.normals_from_depth(d, depth_scale), exact)
    assert err.mean() <= MAX_MEAN_ERROR_DEG


@pytest.mark.parametrize("shape", [(64, 64), (128, 384), (512, 96), (40, 1000)])
def test_sinusoids_any_resolution_non_square(shape):
    # The error depends on texels per period (central differences: relative slope error about
    # w^2 / 6, w = 2 pi / texels per period), not on the resolution: 32 texels per period here.
    h, w = shape
    d, exact = analytic_sine(h, w, w // 32, h // 32 or 1, 0.1)
    err = angle_deg(maps.normals_from_depth(d, 0.1), exact)
    assert err.mean() <= MAX_MEAN_ERROR_DEG


def test_exact_on_linear_ramps_and_scaled_by_resolution():
    h, w = 24, 40
    s, t = maps.texel_centres(h, w)
    d = (0.1 + 0.5 * s + 0.3 * t).astype(np.float32)
    n = maps.normals_from_depth(d, 0.2)
    # z = 0.2 (1 - d): dz/ds = -0.1, dz/dt = -0.06 -> n ~ (0.1, 0.06, 1). Wrapping breaks the ramp
    # only at the first and last column / row.
    want = np.array([0.1, 0.06, 1.0]) / np.linalg.norm([0.1, 0.06, 1.0])
    assert angle_deg(n[1:-1, 1:-1], want).max() < 1e-4


def test_agrees_with_derive_and_integrate_inverts_it():
    rng = np.random.default_rng(1)
    for shape in [(256, 256), (96, 160), (31, 7)]:
        d = rng.random(shape, dtype=np.float32)
        n = maps.normals_from_depth(d, 0.05)
        assert angle_deg(n, dv.normals(d, 0.05)).max() < 1e-4
        assert angle_deg(n, maps.normals_from_slopes(*maps.depth_slopes(d, 0.05))).max() < 1e-4
        depth, ds = integrate_normals(n)
        back = maps.normals_from_depth(depth, ds)
        assert np.radians(angle_deg(n, back)).max() <= 1e-3


def test_sinusoid_round_trip_through_integrate_at_256_and_non_square():
    for h, w in [(256, 256), (128, 320)]:
        d, _ = analytic_sine(h, w, 4, 2, 0.1)
        n = maps.normals_from_depth(d, 0.1)
        depth, ds = integrate_normals(n)
        assert ds == pytest.approx(0.1 * float(np.ptp(d)), rel=1e-4)  # sampled sines miss 0 and 1
        assert np.radians(angle_deg(n, maps.normals_from_depth(depth, ds))).max() <= 1e-3


@pytest.mark.parametrize("depth_scale", [1e-9, 1e-3, 1e3, maps.MAX_DEPTH_SCALE])
def test_tiny_and_huge_depth_scales_stay_unit_and_finite(depth_scale):
    d = np.random.default_rng(2).random((33, 20), dtype=np.float32)
    d[5:9, 5:9] = 0.5  # a flat patch stays flat at any scale
    import warnings

    with warnings.catch_warnings(), np.errstate(over="raise", invalid="raise", divide="raise"):
        warnings.simplefilter("error")
        n = maps.normals_from_depth(d, depth_scale)
    assert np.all(np.isfinite(n)) and np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    assert np.all(n[..., 2] >= 0) and np.allclose(n[6:8, 6:8], [0.0, 0.0, 1.0])


# ------------------------------------------------------------------ normals -> slopes (the one clamp)

def analytic_surface(h, w):
    """z = 0.03 sin(2 pi 3 s) cos(2 pi 2 t) + 0.4 s - 0.2 t at texel centres: its exact slopes
    (p, q) = (dz/ds, dz/dt) and unit normals normalize(-p, -q, 1), all float64."""
    s, t = maps.texel_centres(h, w)
    p = 0.03 * 2 * np.pi * 3 * np.cos(2 * np.pi * 3 * s) * np.cos(2 * np.pi * 2 * t) + 0.4
    q = -0.03 * 2 * np.pi * 2 * np.sin(2 * np.pi * 3 * s) * np.sin(2 * np.pi * 2 * t) - 0.2
    n = np.stack([-p, -q, np.ones_like(p)], -1)
    return p, q, n / np.linalg.norm(n, axis=-1, keepdims=True)


def test_slopes_of_analytic_normals_are_the_analytic_slopes():
    p, q, n = analytic_surface(40, 56)
    gp, gq = maps.slopes_from_normals(n)
    np.testing.assert_allclose(gp, p, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(gq, q, rtol=1e-12, atol=1e-12)
    # and back: the normals of those slopes are the analytic normals (float32 output)
    assert angle_deg(maps.normals_from_slopes(gp, gq), n).max() < 1e-4
    # length does not matter: the slopes of 3 n are the slopes of n
    gp3, gq3 = maps.slopes_from_normals(3.0 * n)
    np.testing.assert_allclose(gp3, p, rtol=1e-12, atol=1e-12)


def test_depth_slopes_of_a_sampled_surface_match_its_analytic_slopes():
    # a smooth tiling sine: central differences are second-order accurate (relative error about
    # (2 pi k / N)^2 / 6 for k periods over N texels: 3 periods over 256 -> 0.09%).
    h, w = 256, 256
    s, t = maps.texel_centres(h, w)
    d = 0.5 + 0.5 * np.sin(2 * np.pi * 3 * s) * np.sin(2 * np.pi * 2 * t)
    p = -0.1 * 0.5 * 2 * np.pi * 3 * np.cos(2 * np.pi * 3 * s) * np.sin(2 * np.pi * 2 * t)
    q = -0.1 * 0.5 * 2 * np.pi * 2 * np.sin(2 * np.pi * 3 * s) * np.cos(2 * np.pi * 2 * t)
    for wrap in (True, False):
        gp, gq = maps.depth_slopes(d, 0.1, wrap=wrap)
        rel = (2 * np.pi * 3 / w) ** 2 / 6
        inner = (slice(1, -1), slice(1, -1))  # wrap=False: one-sided (first-order) at the border
        assert np.abs(gp - p)[inner].max() <= 1.01 * rel * np.abs(p).max()
        assert np.abs(gq - q)[inner].max() <= 1.01 * rel * np.abs(p).max()


@pytest.mark.parametrize("angle", [89.0, 89.5, 90.0, 95.0, 180.0])
def test_normals_beyond_the_clamp_give_the_clamp_slope_along_their_azimuth(angle):
    limit = math.tan(math.radians(maps.MAX_SLOPE_ANGLE_DEG))
    for azimuth in (0.0, 30.0, 135.0, 250.0):
        a, e = math.radians(azimuth), math.radians(angle)
        n = np.array([[[math.sin(e) * math.cos(a), math.sin(e) * math.sin(a), math.cos(e)]]])
        if angle == 180.0:
            n = np.array([[[1e-9 * math.cos(a), 1e-9 * math.sin(a), -1.0]]])  # upside down, tilted a hair
        p, q = maps.slopes_from_normals(n)
        assert math.hypot(p[0, 0], q[0, 0]) == pytest.approx(limit, rel=1e-9)
        # the slope points down the normal's tilt: (p, q) = -tan * (cos a, sin a)
        assert math.atan2(-q[0, 0], -p[0, 0]) == pytest.approx(math.atan2(math.sin(a), math.cos(a)), abs=1e-9)


def test_zero_normal_reads_flat_and_bad_normals_are_refused():
    p, q = maps.slopes_from_normals(np.zeros((2, 3, 3)))
    assert np.all(p == 0) and np.all(q == 0)
    from mrtool.errors import InputError, UsageError

    with pytest.raises(UsageError, match="shape"):
        maps.slopes_from_normals(np.zeros((2, 3)))
    bad = np.zeros((2, 2, 3))
    bad[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        maps.slopes_from_normals(bad)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 88.9), st.floats(-180.0, 180.0))
def test_slopes_and_normals_invert_each_other_within_the_clamp(angle, azimuth):
    a, e = math.radians(azimuth), math.radians(angle)
    n = np.array([[[math.sin(e) * math.cos(a), math.sin(e) * math.sin(a), math.cos(e)]]])
    p, q = maps.slopes_from_normals(n)
    assert math.hypot(p[0, 0], q[0, 0]) == pytest.approx(math.tan(e), rel=1e-9, abs=1e-12)
    assert angle_deg(maps.normals_from_slopes(p, q), n).max() < 2e-3  # float32 output


# ------------------------------------------------------------------ the command

def test_normals_command_writes_normals_and_metadata(mrtool, tmp_path):
    d, _ = analytic_sine(64, 96, 2, 1, 0.1)
    io.write_image(tmp_path / "d.tif", d, bits="float", metadata={"kind": "depth"})
    r = mrtool("normals", tmp_path / "d.tif", "-o", tmp_path / "n.tif", "--depth-scale", "0.1", "--bits", "float")
    assert r.returncode == 0, r.stderr
    img = io.read_image(tmp_path / "n.tif")
    assert img.metadata["kind"] == "normal" and img.metadata["depth_scale"] == pytest.approx(0.1)
    assert img.metadata["normal_convention"] == "opengl"
    n = maps.decode_normal(img.pixels)
    assert angle_deg(n, maps.normals_from_depth(d, 0.1)).max() < 1e-3
    # --green directx flips y; --height reads white = high (the relief turns over: x and y flip).
    r = mrtool("normals", tmp_path / "d.tif", "-o", tmp_path / "nd.tif", "--depth-scale", "0.1", "--green", "directx",
               "--bits", "float")
    assert r.returncode == 0, r.stderr
    nd = maps.decode_normal(io.read_image(tmp_path / "nd.tif").pixels)
    assert np.allclose(nd[..., 1], -n[..., 1], atol=1e-5) and np.allclose(nd[..., 0], n[..., 0], atol=1e-5)
    # a file that records it is depth is refused --height (it was turned over without a word); the
    # same pixels with no recorded kind are taken as a height map
    r = mrtool("normals", tmp_path / "d.tif", "-o", tmp_path / "nh.tif", "--depth-scale", "0.1", "--height",
               "--bits", "float")
    assert_clean_error(r, 2, "d.tif: records mrtool:kind = depth", "given as a height map")
    assert not (tmp_path / "nh.tif").exists()
    io.write_image(tmp_path / "h.tif", d, bits="float")
    r = mrtool("normals", tmp_path / "h.tif", "-o", tmp_path / "nh.tif", "--depth-scale", "0.1", "--height",
               "--bits", "float")
    assert r.returncode == 0, r.stderr
    nh = maps.decode_normal(io.read_image(tmp_path / "nh.tif").pixels)
    assert np.allclose(nh[..., :2], -n[..., :2], atol=1e-5)


def test_normals_command_bad_input(mrtool, tmp_path):
    d, _ = analytic_sine(16, 16, 1, 1, 0.1)
    io.write_image(tmp_path / "d.png", d, bits="16")
    assert_clean_error(mrtool("normals", tmp_path / "d.png", "-o", tmp_path / "n.png"), 2, "--depth-scale")
    for bad in ("0", "-1", "nan", "inf"):
        assert_clean_error(mrtool("normals", tmp_path / "d.png", "-o", tmp_path / "n.png", "--depth-scale", bad),
                           2, "--depth-scale")
    assert_clean_error(mrtool("normals", tmp_path / "d.png", "-o", tmp_path / "n.png", "--depth-scale", "0.1",
                              "--bits", "float"), 2, "--bits")
    assert_clean_error(mrtool("normals", tmp_path / "missing.png", "-o", tmp_path / "n.png", "--depth-scale", "0.1"),
                       1, "missing.png")
    assert not (tmp_path / "n.png").exists()
