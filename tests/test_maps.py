"""mrtool.maps: the conventions in code, checked by hand-worked cases."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mrtool import io, maps
from mrtool.errors import InputError, UsageError


def test_encode_decode_round_trip():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(20, 30, 3))
    v[..., 2] = np.abs(v[..., 2]) + 0.1
    n = maps.normalize(v)
    assert np.allclose(maps.decode_normal(maps.encode_normal(n)), n, atol=1e-6)
    # two channels: z recovered
    assert np.allclose(maps.decode_normal(maps.encode_normal(n[..., :2])), n, atol=1e-5)


def test_flat_normal_encodes_to_half_half_one():
    flat = np.array([[[0.0, 0.0, 1.0]]])
    assert maps.encode_normal(flat).tolist() == [[[0.5, 0.5, 1.0]]]


def test_convention_flip():
    n = np.array([[[0.1, 0.2, 0.97]]], np.float32)
    d = maps.convert_convention(n, "opengl", "directx")
    assert d[0, 0, 1] == pytest.approx(-0.2)
    assert np.array_equal(maps.convert_convention(d, "directx", "opengl"), n)
    assert np.array_equal(maps.convert_convention(n, "opengl", "opengl"), n)
    with pytest.raises(UsageError, match="opengl"):
        maps.convert_convention(n, "opengl", "dx")


def test_pack_unpack():
    rng = np.random.default_rng(4)
    n = maps.normals_from_depth(rng.random((16, 12)).astype(np.float32), 0.05)
    ao = rng.random((16, 12)).astype(np.float32)
    d = rng.random((16, 12)).astype(np.float32)
    packed = maps.pack_relief(n, ao, d)
    assert packed.shape == (16, 12, 4)
    n2, ao2, d2 = maps.unpack_relief(packed)
    assert np.allclose(n2, n, atol=1e-5)
    assert np.array_equal(ao2, ao) and np.array_equal(d2, d)
    with pytest.raises(InputError, match="AO map is"):
        maps.pack_relief(n, ao[:3], d)


def test_texel_centres():
    s, t = maps.texel_centres(2, 4)
    assert s[0].tolist() == [0.125, 0.375, 0.625, 0.875]
    assert t[:, 0].tolist() == [0.75, 0.25]  # row 0 is the top: t is high there


def test_normals_of_a_ramp_along_s():
    # depth increasing to the right: the surface goes down to the right, the normal leans to +x
    w, h, scale = 32, 8, 0.1
    s, _ = maps.texel_centres(h, w)
    # a periodic triangle wave is linear away from its two kinks
    d = 1 - np.abs(2 * s - 1)
    n = maps.normals_from_depth(d.astype(np.float32), scale)
    slope = scale * 2  # dz/ds = -scale * dd/ds = -scale * 2 on the rising half of d
    expected = np.array([slope, 0, 1]) / np.sqrt(1 + slope**2)
    assert np.allclose(n[:, 2:w // 2 - 1], expected, atol=1e-6)
    assert np.allclose(n[:, w // 2 + 2: -2, 0], -expected[0], atol=1e-6)


def test_normals_of_a_ramp_along_t():
    # depth increasing towards the top rows (higher t): normal leans to +y
    h, w, scale = 32, 4, 0.05
    _, t = maps.texel_centres(h, w)
    d = 1 - np.abs(2 * t - 1)
    n = maps.normals_from_depth(d.astype(np.float32), scale)
    # rows with t < 0.5 (bottom half, large row index) have d = 2t rising with t: +y
    bottom = n[h // 2 + 2: -2]
    assert np.all(bottom[..., 1] > 0) and np.allclose(bottom[..., 1], 0.1 / np.sqrt(1.01), atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(arrays(np.float32, st.tuples(st.integers(1, 9), st.integers(1, 9)), elements=st.floats(0, 1, width=32)),
       st.floats(0, 10, exclude_min=True), st.floats(-0.5, 0.5))
def test_normals_finite_unit_and_offset_invariant(d, scale, offset):
    n = maps.normals_from_depth(d, scale)
    assert np.all(np.isfinite(n))
    assert np.allclose(np.linalg.norm(n, axis=-1), 1, atol=1e-5)
    assert np.all(n[..., 2] > 0)
    assert np.allclose(maps.normals_from_depth(d + np.float32(offset), scale), n, atol=1e-4)


def test_depth_from_image_picks_the_right_channel():
    grey = io.Image(np.full((2, 2, 1), 0.25, np.float32), ("Y",), "uint8", "")
    assert np.all(maps.depth_from_image(grey) == 0.25)
    assert np.all(maps.depth_from_image(grey, height=True) == 0.75)
    rgba = np.zeros((2, 2, 4), np.float32)
    rgba[..., 3] = 0.6
    relief = io.Image(rgba, ("R", "G", "B", "A"), "uint8", "")
    assert np.allclose(maps.depth_from_image(relief), 0.6)
    assert np.allclose(maps.depth_from_image(relief, channel="R"), 0.0)
    rgb = io.Image(np.random.default_rng(0).random((2, 2, 3)).astype(np.float32), ("R", "G", "B"), "uint8", "", path="c.png")
    with pytest.raises(InputError, match="c.png: 3 channels"):
        maps.depth_from_image(rgb)
    grey_rgb = io.Image(np.full((2, 2, 3), 0.5, np.float32), ("R", "G", "B"), "uint8", "")
    assert np.allclose(maps.depth_from_image(grey_rgb), 0.5)
    out_of_range = io.Image(np.full((2, 2, 1), 2.0, np.float32), ("Y",), "float", "", path="f.exr")
    with pytest.raises(InputError, match=r"f.exr: depth values span"):
        maps.depth_from_image(out_of_range)
    marked = io.Image(np.full((2, 2, 1), 0.2, np.float32), ("Y",), "uint8", "", metadata={"kind": "height"})
    assert np.allclose(maps.depth_from_image(marked), 0.8)


def test_check_kind_believes_a_recorded_kind():
    plain = io.Image(np.full((2, 2, 1), 0.5, np.float32), ("Y",), "uint8", "", path="p.png")
    assert maps.check_kind(plain, maps.DEPTH_KINDS, "a depth map") is None  # no metadata: taken at its word
    for kind in maps.DEPTH_KINDS:
        img = io.Image(plain.pixels, ("Y",), "uint8", "", metadata={"kind": kind}, path="k.png")
        assert maps.check_kind(img, maps.DEPTH_KINDS, "a depth map") == kind
    ao = io.Image(plain.pixels, ("Y",), "uint8", "", metadata={"kind": "ao"}, path="ao.png")
    with pytest.raises(InputError, match=r"ao.png: records mrtool:kind = ao \(an AO map\), but a depth map"):
        maps.check_kind(ao, maps.DEPTH_KINDS, "a depth map")
    with pytest.raises(InputError, match="ao.png"):
        maps.depth_from_image(ao)
    assert np.allclose(maps.depth_from_image(ao, channel="Y"), 0.5)  # a named channel is read anyway
    # every kind mrtool writes has words for the message
    assert set(maps.KIND_WORDS) == set(io.KINDS)


def test_relief_from_image_follows_the_recorded_convention():
    n = maps.normals_from_depth(np.random.default_rng(5).random((6, 7)).astype(np.float32), 0.1)
    dx = maps.convert_convention(n, "opengl", "directx")
    packed = maps.pack_relief(dx, np.ones((6, 7)), np.zeros((6, 7)))
    img = io.Image(packed, ("R", "G", "B", "A"), "float", "", metadata={"normal_convention": "directx"}, path="r.exr")
    got, _, _ = maps.relief_from_image(img)
    assert np.allclose(got, n, atol=1e-5)
    img.metadata["normal_convention"] = "sideways"
    with pytest.raises(InputError, match="r.exr: unknown normal convention 'sideways'"):
        maps.relief_from_image(img)


@pytest.mark.parametrize("block", [1, 5, 1 << 16])
def test_normalize_is_the_same_in_any_block_size(monkeypatch, block):
    monkeypatch.setattr(maps, "VECTOR_BLOCK", block)
    rng = np.random.default_rng(11)
    n = rng.normal(size=(13, 7, 3)).astype(np.float32)
    n[2, 3] = 0.0   # a zero vector: flat
    n[4, 4] = (1e-30, 0.0, 0.0)   # too short to have a direction: flat
    length = np.linalg.norm(n.astype(np.float64), axis=-1, keepdims=True)
    want = n.astype(np.float64) / np.maximum(length, 1e-12)
    want[2, 3] = want[4, 4] = (0.0, 0.0, 1.0)
    got = maps.normalize(n)
    assert got.dtype == np.float32 and got.shape == n.shape
    np.testing.assert_array_equal(got, want.astype(np.float32))
    assert maps.normalize(np.zeros((0, 3), np.float32)).shape == (0, 3)


@pytest.mark.parametrize("block", [1, 7, 1 << 16])
def test_normals_from_slopes_is_the_same_in_any_block_size(monkeypatch, block):
    monkeypatch.setattr(maps, "VECTOR_BLOCK", block)
    rng = np.random.default_rng(12)
    p = rng.normal(size=(9, 11)) * np.array([1e-3, 1.0, 1e3, 1e150])[rng.integers(0, 4, size=(9, 11))]
    q = rng.normal(size=(9, 11))
    got = maps.normals_from_slopes(p, q)
    # the plain formula, in float64, on well-scaled slopes; huge ones lie along their own slope
    n = np.stack([-p, -q, np.ones_like(p)], axis=-1)
    small = np.abs(p) < 1e100
    want = n[small] / np.linalg.norm(n[small], axis=-1, keepdims=True)
    np.testing.assert_allclose(got[small], want, rtol=0, atol=2e-7)
    np.testing.assert_allclose(got[~small], np.stack([-np.sign(p[~small]), np.zeros((~small).sum()),
                                                      np.zeros((~small).sum())], axis=-1), atol=1e-7)
    assert got.dtype == np.float32 and np.isfinite(got).all()
    assert maps.normals_from_slopes(np.zeros((0, 4)), np.zeros((0, 4))).shape == (0, 4, 3)


def test_the_unit_range_check_has_one_wording():
    maps.check_unit_range(np.array([0.0, 0.5, 1.0]), "a.png", "AO", "AO (visibility)")   # the ends pass
    for bad, span in ((np.array([-0.25, 0.5]), "[-0.25, 0.5]"), (np.array([0.0, 1.5]), "[0, 1.5]")):
        with pytest.raises(InputError, match=re.escape(f"a.png: AO values span {span}; AO (visibility) lies in [0, 1]")):
            maps.check_unit_range(bad, "a.png", "AO", "AO (visibility)")
