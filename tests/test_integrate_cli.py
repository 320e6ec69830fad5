"""`mrtool integrate` through the installed console script: files in, files out."""

import numpy as np
import pytest

from mrtool import io, maps

from .conftest import FIXTURES, assert_clean_error


def smooth_depth(h, w, seed=0):
    from scipy import ndimage

    d = ndimage.gaussian_filter(np.random.default_rng(seed).random((h, w)), 3.0, mode="grid-wrap")
    return ((d - d.min()) / np.ptp(d)).astype(np.float32)


@pytest.mark.parametrize("green", ["opengl", "directx"])
def test_normals_integrate_normals_round_trip_through_files(mrtool, tmp_path, green):
    d = smooth_depth(72, 120)
    n = maps.normals_from_depth(d, 0.07)
    io.write_image(tmp_path / "n.exr", maps.encode_normal(maps.convert_convention(n, "opengl", green)), bits="float",
                   metadata={"kind": "normal", "normal_convention": green})
    r = mrtool("integrate", tmp_path / "n.exr", "-o", tmp_path / "d.exr", "--green", green)
    assert r.returncode == 0, r.stderr
    img = io.read_image(tmp_path / "d.exr")
    assert img.metadata["kind"] == "depth" and img.pixel_type == "float"
    ds = img.metadata["depth_scale"]
    assert ds == pytest.approx(0.07, rel=1e-4)
    depth = img.pixels[..., 0]
    assert depth.min() == 0.0 and depth.max() == 1.0
    back = maps.normals_from_depth(depth, ds)
    assert np.arccos(np.clip((back * n).sum(-1), -1, 1)).max() < 1e-3
    # A file that records the other convention gets a warning when read with the wrong --green.
    other = "opengl" if green == "directx" else "directx"
    r = mrtool("integrate", tmp_path / "n.exr", "-o", tmp_path / "wrong.exr", "--green", other)
    assert r.returncode == 0 and f"records mrtool:normal_convention {green}" in r.stderr
    # Without --green the recorded convention is believed: the same depth, no warning.
    r = mrtool("integrate", tmp_path / "n.exr", "-o", tmp_path / "rec.exr")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    np.testing.assert_array_equal(io.read_image(tmp_path / "rec.exr").pixels, img.pixels)
    # The recorded depth scale is what `mrtool normals` needs to give the normals back.
    r = mrtool("normals", tmp_path / "d.exr", "-o", tmp_path / "n2.exr", "--depth-scale", repr(ds), "--green", green)
    assert r.returncode == 0, r.stderr
    n2 = maps.decode_normal(io.read_image(tmp_path / "n2.exr").pixels)
    assert np.abs(n2 - maps.convert_convention(n, "opengl", green)).max() < 1e-3


def test_integrating_an_artists_normal_map_recovers_their_height(mrtool, tmp_path):
    # The wickedstone normal map is Y- (measured: `mrtool info ... --against`); its integral
    # should look like the artist's own height map.
    wicked = FIXTURES / "redeclipse_wicked_wickedstone5"
    r = mrtool("integrate", wicked / "wickedstone5n.jpg", "-o", tmp_path / "d.tif", "--green", "directx",
               "--bits", "16")
    assert r.returncode == 0, r.stderr
    d = io.read_image(tmp_path / "d.tif").pixels[..., 0]
    h = io.read_image(wicked / "wickedstone5z.jpg").pixels[..., 0]
    assert np.corrcoef(1 - d.ravel(), h.ravel())[0, 1] > 0.9
    # Read with the wrong green convention the surface is not integrable: much worse agreement.
    r = mrtool("integrate", wicked / "wickedstone5n.jpg", "-o", tmp_path / "w.tif", "--bits", "16")
    assert r.returncode == 0, r.stderr
    w = io.read_image(tmp_path / "w.tif").pixels[..., 0]
    assert np.corrcoef(1 - w.ravel(), h.ravel())[0, 1] < 0.8


def test_packed_relief_input_uses_rg_only(mrtool, tmp_path):
    d = smooth_depth(48, 48, seed=3)
    n = maps.normals_from_depth(d, 0.05)
    packed = maps.pack_relief(n, np.full_like(d, 0.3), d)  # B = AO, not normal z
    io.write_image(tmp_path / "r.tif", packed, bits="float", channels=maps.RELIEF_CHANNELS,
                   metadata={"kind": "relief", "depth_scale": 0.05})
    r = mrtool("integrate", tmp_path / "r.tif", "-o", tmp_path / "d.tif")
    assert r.returncode == 0, r.stderr
    img = io.read_image(tmp_path / "d.tif")
    assert np.abs(img.pixels[..., 0] - d).max() < 1e-3
    assert img.metadata["depth_scale"] == pytest.approx(0.05, rel=1e-3)


def test_integrate_bad_input(mrtool, tmp_path):
    io.write_image(tmp_path / "grey.png", smooth_depth(16, 16), bits="16")
    out = tmp_path / "d.png"
    assert_clean_error(mrtool("integrate", tmp_path / "grey.png", "-o", out), 1, "grey.png", "normal map")
    assert_clean_error(mrtool("integrate", tmp_path / "none.png", "-o", out), 1, "none.png")
    assert_clean_error(mrtool("integrate", FIXTURES / "nexuiz_terraintex_rock02b" / "rock02b_norm.png", "-o", out,
                              "--green", "up"), 2, "--green")
    assert_clean_error(mrtool("integrate", FIXTURES / "nexuiz_terraintex_rock02b" / "rock02b_norm.png", "-o",
                              tmp_path / "d.jpg", "--bits", "16"), 2, "--bits")
    assert not out.exists()
    # A colour photo is not refused (some normal maps are sloppy) but the user is told.
    r = mrtool("integrate", FIXTURES / "nexuiz_terraintex_rock02b" / "rock02b.png", "-o", out)
    assert r.returncode == 0 and "warning" in r.stderr and "does not look like a normal map" in r.stderr
    r = mrtool("integrate", FIXTURES / "nexuiz_terraintex_rock02b" / "rock02b_norm.png", "-o", out)
    assert r.returncode == 0 and "warning" not in r.stderr
