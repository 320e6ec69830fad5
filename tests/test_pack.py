"""pack / unpack (tasks and the console script): round trips, conventions, metadata, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrtool import io, maps, synth
from mrtool.errors import InputError, UsageError
from mrtool.tasks import combine as task

from .conftest import FIXTURES, assert_clean_error

S = 0.05


@pytest.fixture
def maps_dir(tmp_path):
    """A 16-bit normal map (OpenGL and DirectX), depth, height and AO made from a known surface."""
    d = synth.synth("sine", 32, periods=2)
    n = maps.normals_from_depth(d, S)
    ao = (0.5 + 0.5 * (1 - d)).astype(np.float32)
    io.write_image(tmp_path / "n_gl.png", maps.encode_normal(n), bits="16")
    io.write_image(tmp_path / "n_dx.png", maps.encode_normal(maps.convert_convention(n, "opengl", "directx")), bits="16")
    io.write_image(tmp_path / "d.png", d, bits="16")
    io.write_image(tmp_path / "h.png", 1 - d, bits="16")
    io.write_image(tmp_path / "ao.png", ao, bits="16")
    io.write_image(tmp_path / "small.png", d[:16], bits="16")
    return tmp_path, d, n, ao


def test_pack_round_trip_through_unpack(maps_dir):
    p, d, n, ao = maps_dir
    r = task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "d.png", ao=p / "ao.png", depth_scale=S)
    assert r["warnings"] == [] and r["bits"] == "16" and r["ao"] == "file"
    img = io.read_image(p / "r.png")
    assert img.channels == ("R", "G", "B", "A")
    assert img.metadata["kind"] == "relief"
    assert img.metadata["depth_scale"] == pytest.approx(S)
    assert img.metadata["normal_convention"] == "opengl"
    assert img.metadata["params"]["normal"]["file"] == "n_gl.png"  # a name, never an absolute path
    q = 1 / 65535
    np.testing.assert_allclose(img.pixels[..., 3], d, atol=q)
    np.testing.assert_allclose(img.pixels[..., 2], ao, atol=q)
    np.testing.assert_allclose(img.pixels[..., :2], maps.encode_normal(n)[..., :2], atol=1.5 * q)
    task.unpack(p / "r.png", normal=p / "un.png", depth=p / "ud.png", ao=p / "ua.png")
    np.testing.assert_allclose(io.read_image(p / "ud.png").pixels[..., 0], d, atol=q)
    np.testing.assert_allclose(io.read_image(p / "ua.png").pixels[..., 0], ao, atol=q)
    un = io.read_image(p / "un.png")
    assert un.metadata["kind"] == "normal" and un.metadata["normal_convention"] == "opengl"
    np.testing.assert_allclose(maps.decode_normal(un.pixels), n, atol=1e-3)


def test_green_and_height_conventions(maps_dir):
    p, d, n, ao = maps_dir
    task.pack(p / "a.png", normal=p / "n_gl.png", depth=p / "d.png", depth_scale=S)
    task.pack(p / "b.png", normal=p / "n_dx.png", green="directx", depth=p / "h.png", height=True, depth_scale=S)
    np.testing.assert_allclose(io.read_image(p / "b.png").pixels, io.read_image(p / "a.png").pixels, atol=2 / 65535)
    # unpack for Unreal (DirectX, height): y flipped, white = high.
    task.unpack(p / "a.png", normal=p / "dx.png", depth=p / "hh.png", green="directx", height=True)
    dx = io.read_image(p / "dx.png")
    assert dx.metadata["normal_convention"] == "directx"
    np.testing.assert_allclose(maps.decode_normal(dx.pixels)[..., 1], -n[..., 1], atol=1e-3)
    hh = io.read_image(p / "hh.png")
    assert hh.metadata["kind"] == "height"
    np.testing.assert_allclose(hh.pixels[..., 0], 1 - d, atol=2 / 65535)


def test_a_recorded_green_convention_is_believed_and_a_contradiction_warned(maps_dir):
    # A normal map that says it is DirectX (derive --green directx writes one) packs to the same
    # relief as the OpenGL one without --green; with a --green against its record it warns.
    p, d, n, ao = maps_dir
    dx = maps.encode_normal(maps.convert_convention(n, "opengl", "directx"))
    io.write_image(p / "dx_rec.png", dx, bits="16", metadata={"kind": "normal", "normal_convention": "directx"})
    ref = task.pack(p / "ref.png", normal=p / "n_gl.png", depth=p / "d.png", ao=p / "ao.png", depth_scale=S)
    r = task.pack(p / "rec.png", normal=p / "dx_rec.png", depth=p / "d.png", ao=p / "ao.png", depth_scale=S)
    assert ref["warnings"] == [] and r["warnings"] == []
    np.testing.assert_array_equal(io.read_image(p / "rec.png").pixels, io.read_image(p / "ref.png").pixels)
    assert io.read_image(p / "rec.png").metadata["params"]["normal"]["green"] == "directx"
    r = task.pack(p / "bad.png", normal=p / "dx_rec.png", depth=p / "d.png", ao=p / "ao.png", depth_scale=S,
                  green="opengl")
    assert len(r["warnings"]) == 1
    assert "records mrtool:normal_convention directx but --green opengl was given" in r["warnings"][0]
    # the user's word is taken: y comes out flipped against the reference
    bad = io.read_image(p / "bad.png").pixels
    np.testing.assert_allclose(bad[..., 1], 1 - io.read_image(p / "ref.png").pixels[..., 1], atol=2 / 65535)
    # a file that records nothing is OpenGL, as before
    r = task.pack(p / "plain.png", normal=p / "n_dx.png", depth=p / "d.png", ao=p / "ao.png", depth_scale=S)
    assert r["warnings"] == [] and io.read_image(p / "plain.png").metadata["params"]["normal"]["green"] == "opengl"


def test_missing_ao_is_one_with_a_warning(maps_dir):
    p, d, n, ao = maps_dir
    r = task.pack(p / "r.exr", normal=p / "n_gl.png", depth=p / "d.png", depth_scale=S, bits="float")
    assert r["ao"] == "none" and "AO set to 1" in r["warnings"][0]
    assert np.all(io.read_image(p / "r.exr").pixels[..., 2] == 1.0)


def test_an_ao_map_baked_at_another_depth_scale_warns_or_is_rescaled_by_eq6(maps_dir):
    """pack warns of an AO map that records another depth scale; with ao_rescale it applies Eq. 6
    (K = packed / baked depth scale) and records that it did."""
    from mrtool import ao as ao_lib

    p, d, n, ao = maps_dir
    io.write_image(p / "ao10.png", ao, bits="16", metadata={"kind": "ao", "depth_scale": 0.1})
    r = task.pack(p / "as_is.png", normal=p / "n_gl.png", depth=p / "d.png", ao=p / "ao10.png", depth_scale=S)
    assert any("was baked at depth scale 0.1, packed at 0.05" in w and "--ao-rescale" in w for w in r["warnings"])
    assert np.abs(io.read_image(p / "as_is.png").pixels[..., 2] - ao).max() < 1e-4
    r = task.pack(p / "rescaled.png", normal=p / "n_gl.png", depth=p / "d.png", ao=p / "ao10.png", depth_scale=S,
                  ao_rescale=True)
    assert not any("baked at" in w for w in r["warnings"])
    out = io.read_image(p / "rescaled.png")
    expected = ao_lib.rescale_ao(io.read_image(p / "ao10.png").pixels[..., 0], S / 0.1)
    assert np.abs(out.pixels[..., 2] - expected).max() < 1e-4       # 16-bit rounding
    assert (out.pixels[..., 2] > ao - 1e-4).all() and (out.pixels[..., 2] > ao + 1e-3).any()  # shallower: more open
    assert out.metadata["params"]["ao"]["rescaled_from"] == 0.1
    # an AO map that records no depth scale gave no Eq. 6 and no word (the B channel as without it)
    io.write_image(p / "plain_ao.png", ao, bits="16")
    with pytest.raises(InputError, match=r"plain_ao.png: records no mrtool:depth_scale, so --ao-rescale"):
        task.pack(p / "x.png", normal=p / "n_gl.png", depth=p / "d.png", ao=p / "plain_ao.png", depth_scale=S,
                  ao_rescale=True)
    assert not (p / "x.png").exists()


def test_pack_bad_input(maps_dir):
    p, d, n, ao = maps_dir
    for s in (0, -0.1, float("nan"), "deep"):
        with pytest.raises(UsageError, match="--depth-scale"):
            task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "d.png", depth_scale=s)
    with pytest.raises(UsageError, match="not both"):
        task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "d.png", ao=p / "ao.png", bake_ao=True, depth_scale=S)
    with pytest.raises(InputError, match=r"small.png is 32x16 but .*n_gl.png is 32x32"):
        task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "small.png", depth_scale=S)
    with pytest.raises(InputError, match="a normal map needs at least R and G"):
        task.pack(p / "r.png", normal=p / "d.png", depth=p / "d.png", depth_scale=S)
    with pytest.raises(InputError, match="AO map must match"):
        task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "d.png", ao=p / "small.png", depth_scale=S)
    with pytest.raises(UsageError, match="also an input"):
        task.pack(p / "d.png", normal=p / "n_gl.png", depth=p / "d.png", depth_scale=S)
    assert not (p / "r.png").exists()


def test_unpack_bad_input(maps_dir):
    p, d, n, ao = maps_dir
    task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "d.png", depth_scale=S)
    with pytest.raises(UsageError, match="at least one of --normal, --depth, --ao"):
        task.unpack(p / "r.png")
    with pytest.raises(UsageError, match="two outputs"):
        task.unpack(p / "r.png", normal=p / "x.png", depth=p / "x.png")
    with pytest.raises(UsageError, match="also an input"):
        task.unpack(p / "r.png", depth=p / "r.png")
    with pytest.raises(InputError, match="needs a packed relief texture"):
        task.unpack(p / "d.png", depth=p / "x.png")


def test_cli_pack_unpack_from_real_fixture(mrtool, tmp_path):
    # The shipped DirectX normal map and white-high height map of a real asset.
    stone = FIXTURES / "redeclipse_wicked_wickedstone5"
    r = mrtool("pack", "--normal", stone / "wickedstone5n.jpg", "--green", "directx", "--depth",
               stone / "wickedstone5z.jpg", "--height", "--depth-scale", "0.04", "-o", tmp_path / "s.png")
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr and "AO set to 1" in r.stderr
    assert "wrote" in r.stderr and "relief, 256x256" in r.stderr
    h = io.read_image(stone / "wickedstone5z.jpg").pixels[..., 0]
    packed = io.read_image(tmp_path / "s.png")
    np.testing.assert_allclose(packed.pixels[..., 3], 1 - h, atol=0.5 / 255 + 1e-6)
    r = mrtool("unpack", tmp_path / "s.png", "--normal", tmp_path / "n.png", "--green", "directx")
    assert r.returncode == 0, r.stderr
    # Back in the file's own convention, the normal matches the shipped one (to 8-bit steps).
    orig = maps.decode_normal(io.read_image(stone / "wickedstone5n.jpg").pixels)
    back = maps.decode_normal(io.read_image(tmp_path / "n.png").pixels)
    assert np.percentile(np.degrees(np.arccos(np.clip(np.sum(orig * back, -1), -1, 1))), 99) < 2.0


def test_cli_pack_errors(mrtool, tmp_path):
    stone = FIXTURES / "redeclipse_wicked_wickedstone5"
    base = ["pack", "--normal", stone / "wickedstone5n.jpg", "--depth", stone / "wickedstone5z.jpg"]
    assert_clean_error(mrtool(*base, "--depth-scale", "-1", "-o", tmp_path / "x.png"), 2, "--depth-scale", "-1")
    assert_clean_error(mrtool(*base, "-o", tmp_path / "x.png"), 2, "--depth-scale")
    assert_clean_error(mrtool(*base, "--depth-scale", "0.05", "-o", tmp_path / "x.jpg"), 2, "x.jpg", "4 channels")
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.jpg").exists()
    assert_clean_error(mrtool("unpack", stone / "wickedstone5z.jpg", "--depth", tmp_path / "y.png"), 1,
                       "wickedstone5z.jpg", "packed relief")


def test_pack_without_a_normal_map_uses_the_depths_own_normals(maps_dir, mrtool):
    tmp, d, n, _ = maps_dir
    # library: the packed normal is normals_from_depth of the depth as read (here from a height map)
    r = task.pack(tmp / "own.png", normal=None, depth=tmp / "h.png", height=True, bake_ao=True, depth_scale=S)
    assert r["read"] == [str(tmp / "h.png")] and r["ao"] == "baked"
    img = io.read_image(tmp / "own.png")
    d_read = maps.depth_from_image(io.read_image(tmp / "h.png"), height=True)
    want = maps.encode_normal(maps.normals_from_depth(d_read, S))[..., :2]
    assert np.max(np.abs(img.pixels[..., :2] - want)) <= 0.5 / 65535 + 1e-7
    assert img.metadata["params"]["normal"] == {"from_depth": True}
    assert img.pixel_type == "uint16"   # the depth file's, as the normal map's would be
    # the command: the same bytes as writing the normals first and packing them
    assert mrtool("normals", tmp / "d.png", "-o", tmp / "dn.png", "--depth-scale", S).returncode == 0
    a = mrtool("pack", "--depth", tmp / "d.png", "--depth-scale", S, "--bake-ao", "-o", tmp / "a.png")
    b = mrtool("pack", "--depth", tmp / "d.png", "--normal", tmp / "dn.png", "--depth-scale", S, "--bake-ao",
               "-o", tmp / "b.png")
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    np.testing.assert_array_equal(io.read_image(tmp / "a.png").pixels, io.read_image(tmp / "b.png").pixels)
    # --green describes a --normal input; without one it is a usage error, not silently ignored
    assert_clean_error(mrtool("pack", "--depth", tmp / "d.png", "--depth-scale", S, "--green", "directx",
                              "-o", tmp / "g.png"), 2, "--green directx", "--normal")
    # several depths, no normals: each its own
    r = mrtool("pack", "--depth", tmp / "d.png", "--depth", tmp / "h.png", "--depth-scale", S, "-o",
               str(tmp / "{stem}_packed.png"))
    assert r.returncode == 0, r.stderr
    assert (tmp / "d_packed.png").exists() and (tmp / "h_packed.png").exists()
    # a count that matches neither
    assert_clean_error(mrtool("pack", "--depth", tmp / "d.png", "--depth", tmp / "h.png", "--normal", tmp / "n_gl.png",
                              "--depth-scale", S, "-o", str(tmp / "{stem}_x.png")), 2, "1 --normal, 2 --depth")
    assert not (tmp / "d_x.png").exists()


def test_info_reports_depth_quantisation(maps_dir, mrtool):
    from mrtool import inspect

    p, d, n, ao = maps_dir
    task.pack(p / "r8.png", normal=p / "n_gl.png", depth=p / "d.png", depth_scale=0.08, bits="8")
    task.pack(p / "rf.exr", normal=p / "n_gl.png", depth=p / "d.png", depth_scale=0.08, bits="float")
    dq = inspect.describe(io.read_image(p / "r8.png"))["depth_quantisation"]
    assert dq["step"] == pytest.approx(0.08 / 255)
    assert dq["step_texels"] == pytest.approx(0.08 * 32 / 255)
    assert dq["levels_used"] == len(np.unique(np.round(d * 255)))
    assert inspect.describe(io.read_image(p / "rf.exr"))["depth_quantisation"] is None
    r = mrtool("info", p / "r8.png")
    assert r.returncode == 0 and "depth quantisation:" in r.stdout and "tile widths" in r.stdout


def test_pack_depth_channel_option(maps_dir):
    p, d, n, ao = maps_dir
    rgb = np.stack([d, np.zeros_like(d), np.ones_like(d)], -1)
    io.write_image(p / "rgb.png", rgb, bits="16")
    with pytest.raises(InputError, match="--channel"):
        task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "rgb.png", depth_scale=S)
    task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "rgb.png", channel="R", depth_scale=S)
    np.testing.assert_allclose(io.read_image(p / "r.png").pixels[..., 3], d, atol=1 / 65535)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10**6), h=st.integers(1, 9), w=st.integers(1, 9), green=st.sampled_from(["opengl", "directx"]),
       height=st.booleans())
def test_pack_unpack_round_trip_property(tmp_path, seed, h, w, green, height):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(h, w, 3)).astype(np.float32)
    n[..., 2] = np.abs(n[..., 2]) + 0.3
    n = maps.normalize(n)
    d, a = rng.random((h, w)).astype(np.float32), rng.random((h, w)).astype(np.float32)
    io.write_image(tmp_path / "n.exr", maps.encode_normal(maps.convert_convention(n, "opengl", green)), bits="float")
    io.write_image(tmp_path / "d.exr", 1 - d if height else d, bits="float")
    io.write_image(tmp_path / "a.exr", a, bits="float")
    task.pack(tmp_path / "r.exr", normal=tmp_path / "n.exr", depth=tmp_path / "d.exr", ao=tmp_path / "a.exr",
              depth_scale=0.1, green=green, height=height)
    task.unpack(tmp_path / "r.exr", normal=tmp_path / "un.exr", depth=tmp_path / "ud.exr", ao=tmp_path / "ua.exr",
                green=green, height=height)
    back = maps.convert_convention(maps.decode_normal(io.read_image(tmp_path / "un.exr").pixels), green, "opengl")
    np.testing.assert_allclose(back, n, atol=2e-6)
    ud = io.read_image(tmp_path / "ud.exr").pixels[..., 0]
    np.testing.assert_allclose(1 - ud if height else ud, d, atol=1e-6)
    np.testing.assert_allclose(io.read_image(tmp_path / "ua.exr").pixels[..., 0], a, atol=0)


def test_a_normal_map_with_its_height_in_alpha_is_read_once(maps_dir, reads):
    """--normal and --depth naming one file (the README's rock_norm.png): it was read twice. A copy
    of it under the same name elsewhere is a second file: the same bytes come out."""
    import shutil

    p, d, n, _ = maps_dir
    rgba = np.dstack([maps.encode_normal(n), 1 - d]).astype(np.float32)
    io.write_image(p / "rock_norm.png", rgba, bits="16")
    (p / "copy").mkdir()
    shutil.copy(p / "rock_norm.png", p / "copy" / "rock_norm.png")
    task.pack(p / "once.png", normal=p / "rock_norm.png", depth=p / "rock_norm.png", channel="A", height=True,
              depth_scale=S, bake_ao=True)
    assert reads == [str(p / "rock_norm.png")]
    task.pack(p / "twice.png", normal=p / "rock_norm.png", depth=p / "copy" / "rock_norm.png", channel="A",
              height=True, depth_scale=S, bake_ao=True)
    assert (p / "once.png").read_bytes() == (p / "twice.png").read_bytes()
    assert np.abs(maps.depth_from_image(io.read_image(p / "once.png")) - d).max() < 1e-4


def test_unpack_of_a_relief_packed_without_ao_says_its_ao_is_1(maps_dir):
    p, d, n, ao = maps_dir
    task.pack(p / "noao.png", normal=p / "n_gl.png", depth=p / "d.png", depth_scale=S)
    r = task.unpack(p / "noao.png", ao=p / "a.png", depth=p / "dd.png")
    assert len(r["warnings"]) == 1 and "packed without AO (B is 1 everywhere)" in r["warnings"][0]
    assert io.read_image(p / "a.png").pixels.min() == 1.0
    # with AO: no word; depth alone decodes no normals and gives the same depth and AO
    task.pack(p / "r.png", normal=p / "n_gl.png", depth=p / "d.png", ao=p / "ao.png", depth_scale=S)
    assert task.unpack(p / "r.png", ao=p / "a2.png")["warnings"] == []
    img = io.read_image(p / "r.png")
    none, a1, d1 = maps.relief_from_image(img, normals=False)
    n2, a2, d2 = maps.relief_from_image(img)
    assert none is None and n2.shape == (32, 32, 3)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(d1, d2)
