"""bake-ao and rescale-ao as a user runs them: files, metadata, errors that lose nothing."""

from __future__ import annotations

import re
import shlex

import numpy as np
import pytest

from mrtool import ao, io, maps, synth

from .conftest import FIXTURES, assert_clean_error, run_mrtool


@pytest.fixture(scope="module")
def depth_png(tmp_path_factory):
    p = tmp_path_factory.mktemp("ao") / "depth.png"
    io.write_image(p, synth.synth("bricks", 48), bits="16", metadata={"kind": "depth"})
    return p


def test_bake_writes_ao_with_metadata(depth_png, tmp_path):
    out = tmp_path / "ao.png"
    r = run_mrtool("bake-ao", depth_png, "-o", out, "--depth-scale", "0.1", "--directions", "32")
    assert r.returncode == 0, r.stderr
    img = io.read_image(out)
    assert img.pixels.shape == (48, 48, 1) and img.pixel_type == "uint16"
    assert img.metadata["kind"] == "ao" and img.metadata["depth_scale"] == 0.1
    assert img.metadata["params"]["directions"] == 32 and img.metadata["params"]["filtered"] is True
    d = maps.depth_from_image(io.read_image(depth_png))
    expect = ao.bake_ao(d, 0.1, directions=32)
    assert np.max(np.abs(img.pixels[:, :, 0] - expect)) <= 0.5 / 65535 + 1e-7
    assert "wrote" in r.stderr and "32 directions" in r.stderr


def test_a_depth_map_that_does_not_tile_is_baked_with_a_warning(depth_png, tmp_path):
    from mrtool import inspect

    # a slope: its top and bottom rows do not meet, so the toroidal horizons see a cliff there
    ramp = np.repeat(np.linspace(0.0, 1.0, 40, dtype=np.float32)[:, None], 48, axis=1)
    io.write_image(tmp_path / "ramp.png", ramp, bits="16", metadata={"kind": "depth"})
    assert inspect.clear_seam(ramp) is not None and inspect.clear_seam(synth.synth("bricks", 48)) is None
    r = run_mrtool("bake-ao", tmp_path / "ramp.png", "-o", tmp_path / "ramp_ao.png", "--depth-scale", "0.1")
    assert r.returncode == 0, r.stderr
    assert f"mrtool: warning: {tmp_path / 'ramp.png'} does not tile (seam score" in r.stderr
    assert "horizon search wraps around the borders" in r.stderr and (tmp_path / "ramp_ao.png").exists()
    r = run_mrtool("bake-ao", depth_png, "-o", tmp_path / "ok.png", "--depth-scale", "0.1")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    # pack bakes the same way with --bake-ao, and warns the same; without a bake it has no reason to
    r = run_mrtool("pack", "--depth", tmp_path / "ramp.png", "--bake-ao", "--depth-scale", "0.1", "-o", tmp_path / "p.png")
    assert r.returncode == 0 and "ramp.png does not tile" in r.stderr, r.stderr
    r = run_mrtool("pack", "--depth", tmp_path / "ramp.png", "--depth-scale", "0.1", "-o", tmp_path / "q.png")
    assert r.returncode == 0 and "does not tile" not in r.stderr, r.stderr
    # the advice works as given: a map that records no kind must be told to make-tileable what it
    # holds (plain `mrtool make-tileable` refused it), and a packed relief is not made to tile itself
    io.write_image(tmp_path / "untagged.png", 1.0 - ramp, bits="16")
    r = run_mrtool("bake-ao", tmp_path / "untagged.png", "--height", "-o", tmp_path / "u_ao.png", "--depth-scale", "0.1")
    advice = (f"`mrtool make-tileable {tmp_path / 'untagged.png'} -o {tmp_path / 'untagged_tiled.png'} --kind height`"
              " makes it tile")
    assert advice in r.stderr, r.stderr
    for warned in (r.stderr, run_mrtool("bake-ao", tmp_path / "ramp.png", "-o", tmp_path / "r2.png",
                                        "--depth-scale", "0.1").stderr):
        # the command as the warning gives it, typed as it stands (it lacked -o: a usage error)
        command = shlex.split(re.search(r"`(mrtool make-tileable [^`]+)`", warned)[1])
        r = run_mrtool(*command[1:])
        assert r.returncode == 0, r.stderr
        out = command[command.index("-o") + 1]
        assert inspect.clear_seam(io.read_image(out).pixels) is None   # bake-ao would not warn again
    r = run_mrtool("bake-ao", tmp_path / "p.png", "-o", tmp_path / "p_ao.png", "--depth-scale", "0.1")
    assert "make the depth map it came from tile" in r.stderr, r.stderr


def test_side_by_side_picture(depth_png, tmp_path):
    out, sheet = tmp_path / "ao.png", tmp_path / "sheet.png"
    r = run_mrtool("bake-ao", depth_png, "-o", out, "--depth-scale", "0.1", "--side-by-side", sheet)
    assert r.returncode == 0, r.stderr
    pic = io.read_image(sheet)
    assert pic.pixel_type == "uint8" and pic.pixels.shape[0] == 48 and pic.pixels.shape[1] > 96
    d = maps.depth_from_image(io.read_image(depth_png))
    a = io.read_image(out).pixels[:, :, 0]
    assert np.allclose(pic.pixels[:, :48, 0], d, atol=0.5 / 255 + 1e-6)  # depth on the left
    assert np.allclose(pic.pixels[:, -48:, 0], a, atol=0.5 / 255 + 1e-4)  # AO on the right


def test_bake_from_packed_relief_height_and_channel(tmp_path):
    d = synth.synth("pits", 32, radius=8)
    rgba = maps.pack_relief(maps.normals_from_depth(d, 0.1), np.ones_like(d), d)
    packed = tmp_path / "relief.png"
    io.write_image(packed, rgba, bits="16", metadata={"kind": "relief"})
    out = tmp_path / "a.exr"
    assert run_mrtool("bake-ao", packed, "-o", out, "--depth-scale", "0.1", "--no-filter").returncode == 0
    expect = ao.bake_ao(maps.depth_from_image(io.read_image(packed)), 0.1, filtered=False)
    got = io.read_image(out)
    assert got.pixel_type == "float" and got.metadata["params"]["filtered"] is False
    assert np.allclose(got.pixels[:, :, 0], expect, atol=1e-3)
    # the same depth, stored as a height map, read with --height; and via --channel
    h = tmp_path / "h.png"
    io.write_image(h, 1 - d, bits="16")
    out2 = tmp_path / "b.tif"
    assert run_mrtool("bake-ao", h, "-o", out2, "--depth-scale", "0.1", "--no-filter", "--height",
                      "--bits", "float").returncode == 0
    assert np.allclose(io.read_image(out2).pixels[:, :, 0], expect, atol=1e-4)
    out3 = tmp_path / "c.png"
    assert run_mrtool("bake-ao", packed, "-o", out3, "--depth-scale", "0.1", "--no-filter",
                      "--channel", "A").returncode == 0
    assert np.allclose(io.read_image(out3).pixels[:, :, 0], expect, atol=1e-4)


def test_bake_a_real_height_map(tmp_path):
    out = tmp_path / "w.png"
    src = FIXTURES / "redeclipse_wicked_wickedstone5" / "wickedstone5z.jpg"
    r = run_mrtool("bake-ao", src, "-o", out, "--height", "--depth-scale", "0.05")
    assert r.returncode == 0, r.stderr
    a = io.read_image(out)
    assert a.pixel_type == "uint8"  # the input's type
    v = a.pixels[:, :, 0]
    assert 0.5 < v.mean() < 1.0 and v.min() < v.max()


def test_rescale_by_factor_and_to_depth_scale(depth_png, tmp_path):
    base = tmp_path / "ao.exr"
    assert run_mrtool("bake-ao", depth_png, "-o", base, "--depth-scale", "0.05", "--bits", "float").returncode == 0
    a = io.read_image(base).pixels[:, :, 0]
    k2 = tmp_path / "k2.exr"
    r = run_mrtool("rescale-ao", base, "-o", k2, "--scale", "2")
    assert r.returncode == 0, r.stderr
    got = io.read_image(k2)
    assert np.allclose(got.pixels[:, :, 0], ao.rescale_ao(a, 2.0), atol=1e-6)
    assert got.metadata["depth_scale"] == pytest.approx(0.1)
    s2 = tmp_path / "s2.exr"
    assert run_mrtool("rescale-ao", base, "-o", s2, "--depth-scale", "0.1").returncode == 0
    assert np.array_equal(io.read_image(s2).pixels, got.pixels)
    # the recorded depth scale is the one asked for, not old x K in binary (0.7000000000000001)
    k7, back = tmp_path / "k7.exr", tmp_path / "back.exr"
    assert run_mrtool("rescale-ao", s2, "-o", k7, "--scale", "7").returncode == 0
    assert io.read_image(k7).metadata["depth_scale"] == 0.7
    assert run_mrtool("rescale-ao", k7, "-o", back, "--depth-scale", "0.05").returncode == 0
    assert io.read_image(back).metadata["depth_scale"] == 0.05
    # a factor whose depth scale no command would read back (over 1e6 tile widths) writes nothing
    big = tmp_path / "big.exr"
    assert_clean_error(run_mrtool("rescale-ao", base, "-o", big, "--scale", "1e8"), 2, "--scale 1e+08", "<= 1e+06")
    assert not big.exists()


def test_rescale_refuses_without_recorded_depth_scale(tmp_path):
    plain = tmp_path / "plain.png"
    io.write_image(plain, np.full((8, 8), 0.5, np.float32), bits="8")
    out = tmp_path / "o.png"
    r = run_mrtool("rescale-ao", plain, "-o", out, "--depth-scale", "0.2")
    assert_clean_error(r, 1, "plain.png", "depth_scale", "--scale")
    assert not out.exists()
    assert run_mrtool("rescale-ao", plain, "-o", out, "--scale", "2").returncode == 0


@pytest.mark.parametrize("args, code, needles", [
    (["--depth-scale", "-1"], 2, ["--depth-scale"]),
    (["--depth-scale", "nan"], 2, ["--depth-scale"]),
    (["--depth-scale", "0.1", "--directions", "2"], 2, ["--directions", "3"]),
    (["--depth-scale", "0.1", "--channel", "Q"], 1, ["no channel 'Q'"]),
    (["--depth-scale", "0.1", "--bits", "half"], 2, ["--bits half", "PNG"]),
])
def test_bake_errors_are_clean_and_write_nothing(depth_png, tmp_path, args, code, needles):
    out = tmp_path / "out.png"
    r = run_mrtool("bake-ao", depth_png, "-o", out, *args)
    assert_clean_error(r, code, *needles)
    assert not out.exists()


def test_bake_error_keeps_old_output(tmp_path):
    out = tmp_path / "out.png"
    out.write_bytes(b"old")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    r = run_mrtool("bake-ao", bad, "-o", out, "--depth-scale", "0.1")
    assert_clean_error(r, 1, "bad.png")
    assert out.read_bytes() == b"old"


@pytest.mark.parametrize("args, code, needles", [
    ([], 2, ["exactly one"]),
    (["--scale", "2", "--depth-scale", "0.1"], 2, ["exactly one"]),
    (["--scale", "-2"], 2, ["--scale"]),
    (["--scale", "0"], 2, ["--scale 0", "> 0"]),  # would record a depth scale of 0
])
def test_rescale_errors(depth_png, tmp_path, args, code, needles):
    out = tmp_path / "out.png"
    r = run_mrtool("rescale-ao", depth_png, "-o", out, *args)
    assert_clean_error(r, code, *needles)
    assert not out.exists()


def test_rescale_refuses_a_depth_map(depth_png, tmp_path):
    r = run_mrtool("rescale-ao", depth_png, "-o", tmp_path / "o.png", "--scale", "2")
    assert_clean_error(r, 1, "depth.png", "AO map")


def test_output_is_deterministic(depth_png, tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for p in (a, b):
        assert run_mrtool("bake-ao", depth_png, "-o", p, "--depth-scale", "0.1").returncode == 0
    assert a.read_bytes() == b.read_bytes()


def test_a_depth_maps_alpha_that_cuts_it_out_is_said_to_go_unused(depth_png, tmp_path):
    d = maps.depth_from_image(io.read_image(depth_png))
    alpha = np.ones_like(d)
    alpha[:5] = 0.0
    io.write_image(tmp_path / "ya.png", np.stack([d, alpha], -1), bits="16")
    io.write_image(tmp_path / "opaque.png", np.stack([d, np.ones_like(d)], -1), bits="16")
    r = run_mrtool("bake-ao", tmp_path / "ya.png", "-o", tmp_path / "a.png", "--depth-scale", "0.1")
    assert r.returncode == 0 and "ya.png: its alpha channel is not used" in r.stderr, r.stderr
    assert r.stderr.count("alpha channel is not used") == 1
    r = run_mrtool("bake-ao", tmp_path / "opaque.png", "-o", tmp_path / "b.png", "--depth-scale", "0.1")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
