"""``mrtool make-tileable``: the periodic component of the periodic-plus-smooth decomposition
(mrtool.maps.periodic_component) against a dense solve of its definition, cases worked out by hand,
invariants, and the command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mrtool import inspect, io, maps
from tests.conftest import FIXTURES, assert_clean_error
from tests.naive.tileable import periodic_reference, tileable_reference


@pytest.mark.parametrize("shape", [(5, 7), (4, 4), (1, 6), (6, 1), (3, 2), (1, 1)])
def test_periodic_component_solves_its_definition(shape):
    u = np.random.default_rng(sum(shape)).random(shape)
    np.testing.assert_allclose(maps.periodic_component(u), tileable_reference(u), atol=1e-5)


def test_moisans_component_of_a_ramp_is_a_sawtooth_and_ours_is_flat():
    # Worked out by hand: the free Laplacian of c -> c is +1 at the first column and -1 at the last;
    # Moisan's periodic p with that Laplacian rises by 1/W a texel and falls by 1 - 1/W across the
    # border: a seam as sharp, against its inside, as the ramp's (seam score W - 1). The plane
    # takes the whole ramp: flat, at the ramp's mean.
    w = 8
    u = np.tile(np.arange(w, dtype=np.float64), (5, 1))
    moisan = periodic_reference(u)
    np.testing.assert_allclose(np.diff(moisan, axis=1), 1 / w, atol=1e-9)
    p = maps.periodic_component(u)
    np.testing.assert_allclose(p, u.mean(), atol=1e-5)
    # a ramp plus detail: the detail is kept, the ramp goes, and the result tiles
    detail = np.random.default_rng(4).random((5, w)) * 0.1
    detail -= detail.mean()
    q = maps.periodic_component(u + detail)
    assert inspect.seam_score(q[:, :, None])["score"] < inspect.SEAM_TILES_BELOW
    assert inspect.seam_score((u + detail)[:, :, None])["score"] > inspect.SEAM_WARNING_SCORE


def test_a_flat_map_and_a_smooth_periodic_one_barely_change():
    np.testing.assert_array_equal(maps.periodic_component(np.full((6, 9), 0.25)), np.float32(0.25))
    # a smooth map that tiles jumps across its border by one ordinary step (0.029 here), so s is
    # about half a step (it is not zero: those jumps go too), against the map's range of 0.6
    y, x = np.mgrid[0:64, 0:64] / 64
    u = 0.5 + 0.3 * np.sin(2 * np.pi * x) * np.cos(4 * np.pi * y)
    step = np.abs(np.diff(u, axis=1)).max()
    assert np.abs(maps.periodic_component(u) - u).max() < 0.5 * step


def test_colour_channels_are_made_periodic_one_by_one():
    rng = np.random.default_rng(3)
    u = rng.random((9, 11, 3)).astype(np.float32)
    p = maps.periodic_component(u)
    assert p.shape == u.shape and p.dtype == np.float32
    for c in range(3):
        np.testing.assert_allclose(p[..., c], tileable_reference(u[..., c].astype(np.float64)), atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 12), st.integers(1, 12)),
              elements=st.floats(0, 1, width=32)), st.floats(-2, 2))
def test_invariants(u, offset):
    p = maps.periodic_component(u)
    assert np.all(np.isfinite(p))
    # the mean is kept, a constant offset passes straight through, and the definition does not
    # care which way the image is flipped or turned
    np.testing.assert_allclose(p.mean(dtype=np.float64), u.mean(dtype=np.float64), atol=1e-5)
    np.testing.assert_allclose(maps.periodic_component(u + np.float32(offset)), p + np.float32(offset), atol=1e-4)
    np.testing.assert_allclose(maps.periodic_component(u[::-1]), p[::-1], atol=1e-5)
    np.testing.assert_allclose(maps.periodic_component(u[:, ::-1]), p[:, ::-1], atol=1e-5)
    np.testing.assert_allclose(maps.periodic_component(u.T), p.T, atol=1e-5)
    # the result is no further from u than the border's largest jump (s is harmonic inside, so it
    # peaks on the border; 20 000 random 1x1 to 12x12 maps, binary ones among them, gave 0.70 of
    # the jump at most)
    jumps = max(np.abs(u[0] - u[-1]).max(), np.abs(u[:, 0] - u[:, -1]).max())
    assert np.abs(p - u).max() <= jumps + 1e-5


def test_shape_is_checked():
    from mrtool.errors import InputError

    with pytest.raises(InputError, match="shape"):
        maps.periodic_component(np.zeros(5))


def _wall(tmp_path, name="wall.png"):
    """A lit wall: dark on the left, light on the right, plus grain: its left and right borders do not meet."""
    rng = np.random.default_rng(4)
    ramp = np.linspace(0.2, 0.8, 96, dtype=np.float32)[None, :, None] + rng.normal(0, 0.03, (64, 96, 1))
    photo = np.clip(np.repeat(ramp, 3, axis=2) * [1.0, 0.9, 0.8], 0, 1).astype(np.float32)
    io.write_image(tmp_path / name, photo, bits="8")
    return tmp_path / name


def test_make_tileable_makes_a_lit_wall_tile(mrtool, tmp_path):
    wall = _wall(tmp_path)
    before = inspect.seam_score(io.read_image(wall).pixels)["score"]
    assert before > inspect.SEAM_WARNING_SCORE
    r = mrtool("make-tileable", wall, "-o", tmp_path / "tiled.png")
    assert r.returncode == 0, r.stderr
    assert f"wrote {tmp_path / 'tiled.png'} (color, seam score" in r.stderr and "8-bit" in r.stderr
    out = io.read_image(tmp_path / "tiled.png")
    assert out.pixel_type == "uint8" and out.pixels.shape == (64, 96, 3)
    assert out.metadata["kind"] == "color"
    assert out.metadata["params"]["make_tileable"] == {"method": "periodic-plus-smooth"}
    assert inspect.seam_score(out.pixels)["tiles"]
    # the lighting gradient went with the seam; the grain inside stayed
    src = io.read_image(wall).pixels
    assert abs(out.pixels[:, :10].mean() - out.pixels[:, -10:].mean()) < 0.1
    inside = np.diff(out.pixels[8:-8, 8:-8, 0], axis=1).std()
    assert 0.8 < inside / np.diff(src[8:-8, 8:-8, 0], axis=1).std() < 1.25
    # derive no longer warns, and its maps tile
    r = mrtool("derive", tmp_path / "tiled.png", "--depth", tmp_path / "d.png")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    r = mrtool("derive", wall, "--depth", tmp_path / "d0.png")
    assert "mrtool make-tileable" in r.stderr


def test_make_tileable_keeps_a_depth_maps_kind_and_depth_scale(mrtool, tmp_path):
    d = np.clip(np.linspace(0, 1, 48, dtype=np.float32)[None, :] + 0.02 * np.random.default_rng(1).random((32, 48)),
                0, 1).astype(np.float32)
    io.write_image(tmp_path / "d.png", d, bits="16", metadata={"kind": "depth", "depth_scale": 0.07,
                                                               "params": {"synth": {"kind": "ramp"}}})
    r = mrtool("make-tileable", tmp_path / "d.png", "-o", tmp_path / "t.exr")
    assert r.returncode == 0, r.stderr
    out = io.read_image(tmp_path / "t.exr")
    assert out.metadata["kind"] == "depth" and out.metadata["depth_scale"] == pytest.approx(0.07)
    assert out.metadata["params"]["synth"] == {"kind": "ramp"} and "make_tileable" in out.metadata["params"]
    assert out.pixels.min() >= 0 and out.pixels.max() <= 1     # clipped back into [0, 1]
    r = mrtool("bake-ao", tmp_path / "t.exr", "-o", tmp_path / "ao.png", "--depth-scale", "0.07")
    assert r.returncode == 0 and "does not tile" not in r.stderr, r.stderr
    r = mrtool("bake-ao", tmp_path / "d.png", "-o", tmp_path / "ao.png", "--depth-scale", "0.07")
    assert "does not tile" in r.stderr and "mrtool make-tileable" in r.stderr
    # written as data, with no colour chunk (tests/test_io.py), like every data map; a photo keeps its tag
    from tests.test_io import COLOUR_CHUNKS, _png_chunks
    r = mrtool("make-tileable", tmp_path / "d.png", "-o", tmp_path / "t.png")
    assert r.returncode == 0, r.stderr
    assert not COLOUR_CHUNKS & set(_png_chunks(tmp_path / "t.png"))
    wall = _wall(tmp_path)
    assert mrtool("make-tileable", wall, "-o", tmp_path / "w.png").returncode == 0
    assert "sRGB" in _png_chunks(tmp_path / "w.png")


def test_make_tileable_asks_what_a_grey_image_holds(mrtool, tmp_path):
    gravel = FIXTURES / "skimage" / "gravel.png"
    out = tmp_path / "g.png"
    r = mrtool("make-tileable", gravel, "-o", out)
    assert_clean_error(r, 2, "gravel.png", "--kind color")
    assert not out.exists()
    r = mrtool("make-tileable", gravel, "-o", out, "--kind", "height")
    assert r.returncode == 0, r.stderr
    t = io.read_image(out)
    assert t.metadata["kind"] == "height" and t.channels == ("Y",)
    r = mrtool("info", out, "--json")
    assert json.loads(r.stdout)[0]["seam"]["tiles"]
    # a colour photo given as a depth map: refused (it wrote an RGB "depth" map no command reads)
    brick = FIXTURES / "skimage" / "brick.png"
    wall = _wall(tmp_path)
    for kind in ("depth", "height"):
        assert_clean_error(mrtool("make-tileable", wall, "-o", tmp_path / "w.png", "--kind", kind), 2,
                           f"--kind {kind}", "3 channels (R, G, B) in colour", "--kind color")
        assert not (tmp_path / "w.png").exists()
    # a normal map keeping its height in alpha (a recipe's height source) is taken, as before
    rock = FIXTURES / "nexuiz_terraintex_rock02b" / "rock02b_norm.png"
    assert mrtool("make-tileable", rock, "-o", tmp_path / "h4.png", "--kind", "height").returncode == 0
    assert mrtool("bake-ao", tmp_path / "h4.png", "-o", tmp_path / "h4ao.png", "--depth-scale", "0.05").returncode == 0
    # grey saved as RGB is grey: taken, and its result is read as a depth map
    rgb = np.repeat(io.read_image(brick).pixels[..., :1], 3, axis=2)
    io.write_image(tmp_path / "grey_rgb.png", rgb, bits="8")
    assert mrtool("make-tileable", tmp_path / "grey_rgb.png", "-o", tmp_path / "d.png", "--kind", "depth").returncode == 0
    assert mrtool("bake-ao", tmp_path / "d.png", "-o", tmp_path / "ao.png", "--depth-scale", "0.05").returncode == 0


@pytest.mark.parametrize("kind,words", [("depth", "depth (0 = top, 1 = deepest) lies in [0, 1]"),
                                        ("height", "height (0 = lowest, 1 = highest) lies in [0, 1]")])
def test_make_tileable_refuses_a_depth_map_out_of_range(mrtool, tmp_path, kind, words):
    """A float depth spanning [-2, 3] was written as "depth, 1.4 % of values clipped" (clipped to its
    own range) into a file that every reader of depth maps then refused; an HDR photo may go past 1."""
    src, out = tmp_path / "wide.exr", tmp_path / "t.exr"
    wide = np.random.default_rng(4).random((16, 16), dtype=np.float32) * 5 - 2
    io.write_image(src, wide, bits="float")
    out.write_bytes(b"before")
    assert_clean_error(mrtool("make-tileable", src, "-o", out, "--kind", kind), 1, "wide.exr", words)
    assert out.read_bytes() == b"before"
    bright = np.repeat(wide[..., None], 3, axis=2) + 2.0   # an HDR photo: [0, 5]
    io.write_image(src, bright, bits="float")
    assert mrtool("make-tileable", src, "-o", out, "--kind", "color").returncode == 0


def test_make_tileable_refuses_what_is_computed_from_depth(mrtool, tmp_path):
    d = np.random.default_rng(2).random((16, 16)).astype(np.float32)
    n = maps.encode_normal(maps.normals_from_depth(d, 0.1))
    io.write_image(tmp_path / "n.png", n, bits="8")                    # records no kind: recognised
    io.write_image(tmp_path / "nk.png", n, bits="8", metadata={"kind": "normal"})
    io.write_image(tmp_path / "ao.png", d, bits="8", metadata={"kind": "ao", "depth_scale": 0.1})
    io.write_image(tmp_path / "d.png", d, bits="8", metadata={"kind": "depth"})
    out = tmp_path / "o.png"
    for args, code, needles in [
        (("n.png",), 1, ("n.png", "looks like a normal map", "mrtool integrate")),
        (("nk.png",), 1, ("nk.png", "mrtool:kind = normal", "make that depth map tile")),
        (("ao.png",), 1, ("ao.png", "mrtool:kind = ao")),
        (("d.png", "--kind", "color"), 2, ("--kind color", "records mrtool:kind = depth")),
        (("d.png", "--kind", "normal"), 2, ("--kind",)),
        (("missing.png",), 1, ("missing.png",)),
        (("d.png", "--bits", "half"), 2, ("--bits",)),
    ]:
        r = mrtool("make-tileable", *args, "-o", out, cwd=tmp_path)
        assert_clean_error(r, code, *needles)
        assert not out.exists(), args


def test_make_tileable_batch_is_the_single_runs(mrtool, tmp_path):
    a, b = _wall(tmp_path, "a.png"), _wall(tmp_path, "b.png")
    r = mrtool("make-tileable", a, b, "--out-dir", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert mrtool("make-tileable", a, "-o", tmp_path / "single.png").returncode == 0
    assert (tmp_path / "out" / "a.png").read_bytes() == (tmp_path / "single.png").read_bytes()
    assert (tmp_path / "out" / "b.png").exists()


def test_a_tiled_photo_stays_srgb_for_every_reader(tmp_path):
    """make-tileable's float EXR records the photo's sRGB colour space, and derive, the preview and
    the page read it by one rule (mrtool.io.is_srgb_encoded): the preview once took every float file
    for linear light and showed the tiled colour washed out."""
    from mrtool.tasks.derive import make_tileable
    from mrtool.tasks.preview import load_albedo

    make_tileable(FIXTURES / "skimage" / "brick.png", tmp_path / "t.exr", kind="color", bits="float")
    tiled = io.read_image(tmp_path / "t.exr")
    assert tiled.pixel_type == "float" and io.is_srgb_encoded(tiled)
    _, linear = load_albedo(tmp_path / "t.exr")
    assert linear is False
    _, linear = load_albedo(FIXTURES / "skimage" / "brick.png")
    assert linear is False
    io.write_image(tmp_path / "lin.exr", tiled.pixels, bits="half", colorspace=io.LINEAR)
    assert load_albedo(tmp_path / "lin.exr")[1] is True
