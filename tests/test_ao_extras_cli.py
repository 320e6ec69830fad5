"""bake-ao --bent-normal / --horizons / --curvature and mrtool curvature as a user runs them (issue 17)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mrtool import ao, curvature, io, maps, synth

from .conftest import assert_clean_error, run_mrtool


@pytest.fixture(scope="module")
def depth_png(tmp_path_factory):
    p = tmp_path_factory.mktemp("extras") / "depth.png"
    io.write_image(p, synth.synth("bricks", 40), bits="16", metadata={"kind": "depth"})
    return p


@pytest.fixture(scope="module")
def expected(depth_png):
    d = maps.depth_from_image(io.read_image(depth_png))
    return d, ao.bake_ao_outputs(d, 0.1)


def test_one_bake_writes_every_output_with_its_kind(depth_png, expected, tmp_path):
    d, want = expected
    out, bn, hz, cv = tmp_path / "ao.png", tmp_path / "bn.png", tmp_path / "hz.png", tmp_path / "cv.png"
    r = run_mrtool("bake-ao", depth_png, "-o", out, "--depth-scale", "0.1", "--bent-normal", bn,
                   "--horizons", hz, "--curvature", cv)
    assert r.returncode == 0, r.stderr
    a = io.read_image(out)
    assert np.max(np.abs(a.pixels[:, :, 0] - want.ao)) <= 0.5 / 65535 + 1e-7  # the AO is unchanged
    b = io.read_image(bn)
    assert b.metadata["kind"] == "bent-normal" and b.metadata["normal_convention"] == "opengl"
    assert b.metadata["depth_scale"] == 0.1 and b.metadata["params"]["directions"] == 50
    got = maps.decode_normal(b.pixels)
    assert np.degrees(np.arccos(np.clip((got * want.bent_normal).sum(-1), -1, 1))).max() < 0.1
    assert not (tmp_path / "hz.png").exists()
    for i in (0, 1):
        h = io.read_image(tmp_path / f"hz_{i}.png")
        assert h.metadata["kind"] == "horizon" and h.channels == ("R", "G", "B", "A")
        assert h.metadata["params"]["channels_deg"] == [45 * m for m in range(4 * i, 4 * i + 4)]
        assert h.metadata["params"]["encoding"] == "sin(elevation)"
        assert np.max(np.abs(h.pixels - want.horizons[:, :, 4 * i:4 * i + 4])) <= 0.5 / 65535 + 1e-7
    c = io.read_image(cv)
    assert c.metadata["kind"] == "curvature" and c.metadata["params"]["radius"] == curvature.DEFAULT_RADIUS
    assert np.max(np.abs(c.pixels[:, :, 0] - curvature.curvature(d, 0.1))) <= 0.5 / 65535 + 1e-7
    for f in (bn, tmp_path / "hz_0.png", cv):
        assert str(f) in r.stderr


def test_directx_bent_normal_and_exr_horizons(depth_png, expected, tmp_path):
    _, want = expected
    bn, hz = tmp_path / "bn.tif", tmp_path / "hz.exr"
    r = run_mrtool("bake-ao", depth_png, "-o", tmp_path / "ao.exr", "--depth-scale", "0.1", "--bent-normal", bn,
                   "--green", "directx", "--horizons", hz)
    assert r.returncode == 0, r.stderr
    b = io.read_image(bn)
    assert b.metadata["normal_convention"] == "directx"
    n = maps.decode_normal(b.pixels)
    assert np.allclose(n[..., 1], -want.bent_normal[..., 1], atol=1e-4)
    h = io.read_image(hz)
    assert h.channels == tuple(f"az{45 * m:03d}" for m in range(8))
    assert h.metadata["params"]["azimuths_deg"] == [45.0 * m for m in range(8)]
    assert np.allclose(h.pixels, want.horizons, atol=1e-6)


def test_curvature_command_and_info(depth_png, tmp_path):
    out = tmp_path / "c.exr"
    r = run_mrtool("curvature", depth_png, "-o", out, "--depth-scale", "0.1", "--radius", "2")
    assert r.returncode == 0, r.stderr
    d = maps.depth_from_image(io.read_image(depth_png))
    got = io.read_image(out)
    assert np.allclose(got.pixels[:, :, 0], curvature.curvature(d, 0.1, radius=2.0), atol=1e-6)
    assert got.metadata["kind"] == "curvature" and got.metadata["params"]["radius"] == 2.0
    info = run_mrtool("info", "--json", out)
    assert info.returncode == 0, info.stderr
    desc = json.loads(info.stdout)[0]
    assert desc["kind"] == "curvature" and "0.5 = flat" in desc["note"]
    text = run_mrtool("info", out).stdout
    assert "holds: curvature" in text


def test_flat_map_outputs_exactly(tmp_path):
    flat = tmp_path / "flat.png"
    io.write_image(flat, np.full((16, 24), 0.25, np.float32), bits="16")
    r = run_mrtool("bake-ao", flat, "-o", tmp_path / "a.exr", "--depth-scale", "0.1", "--bent-normal",
                   tmp_path / "b.exr", "--horizons", tmp_path / "h.exr", "--curvature", tmp_path / "c.exr")
    assert r.returncode == 0, r.stderr
    b = io.read_image(tmp_path / "b.exr").pixels
    assert np.all(b == np.array([0.5, 0.5, 1.0], np.float32))  # (0, 0, 1) encoded
    assert np.all(io.read_image(tmp_path / "h.exr").pixels == 0.0)
    assert np.all(io.read_image(tmp_path / "c.exr").pixels == 0.5)


def test_rescale_ao_refuses_a_bent_normal_and_says_why(depth_png, tmp_path):
    bn = tmp_path / "bn.png"
    assert run_mrtool("bake-ao", depth_png, "-o", tmp_path / "ao.png", "--depth-scale", "0.1",
                      "--bent-normal", bn).returncode == 0
    r = run_mrtool("rescale-ao", bn, "-o", tmp_path / "x.png", "--scale", "2")
    assert_clean_error(r, 1, str(bn), "bent normal", "re-bake")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("args, code, needles", [
    (["--bent-normal", "{t}/b.xyz"], 2, ["b.xyz"]),
    (["--horizons", "{t}/nofolder/h.png"], 1, ["nofolder"]),
    (["--green", "sideways", "--bent-normal", "{t}/b.png"], 2, ["--green"]),
    (["--curvature", "{t}/c.png", "--curvature-radius", "0"], 2, ["radius"]),
    (["--curvature-radius", "2"], 2, ["--curvature"]),
    (["--bent-normal", "{t}/b.jpg", "--bits", "16"], 2, ["--bits"]),
])
def test_bad_extra_options_are_clean_errors_and_write_nothing(depth_png, tmp_path, args, code, needles):
    out = tmp_path / "ao.png"
    r = run_mrtool("bake-ao", depth_png, "-o", out, "--depth-scale", "0.1", *[a.format(t=tmp_path) for a in args])
    assert_clean_error(r, code, *needles)
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []


def _relief(tmp_path, d, s=0.08):
    rgba = maps.pack_relief(maps.normals_from_depth(d, s), ao.bake_ao(d, s), d)
    p = tmp_path / "relief.png"
    io.write_image(p, rgba, bits="16", metadata={"kind": "relief", "depth_scale": s})
    return p


def test_unpack_bakes_the_extras_from_the_packed_depth(tmp_path):
    relief = _relief(tmp_path, synth.synth("pits", 32, radius=8))
    d = maps.depth_from_image(io.read_image(relief))
    r = run_mrtool("unpack", relief, "--normal", tmp_path / "n.png", "--bent-normal", tmp_path / "b.exr",
                   "--horizons", tmp_path / "h.exr", "--curvature", tmp_path / "c.exr")
    assert r.returncode == 0, r.stderr
    want = ao.bake_ao_outputs(d, 0.08)
    b = io.read_image(tmp_path / "b.exr")
    assert b.metadata["kind"] == "bent-normal" and b.metadata["depth_scale"] == 0.08
    assert np.allclose(maps.decode_normal(b.pixels), want.bent_normal, atol=1e-3)
    assert np.allclose(io.read_image(tmp_path / "h.exr").pixels, want.horizons, atol=1e-3)
    assert np.allclose(io.read_image(tmp_path / "c.exr").pixels[:, :, 0], curvature.curvature(d, 0.08), atol=1e-3)
    # a relief that records no depth scale cannot say how deep its relief is: refused, nothing written
    bare = tmp_path / "bare.png"
    io.write_image(bare, io.read_image(relief).pixels, bits="16")
    r = run_mrtool("unpack", bare, "--normal", tmp_path / "n2.png", "--bent-normal", tmp_path / "b2.png")
    assert_clean_error(r, 1, "depth_scale")
    assert not (tmp_path / "n2.png").exists() and not (tmp_path / "b2.png").exists()


def test_recipe_material_names_the_extras(tmp_path):
    (tmp_path / "r.toml").write_text(
        '[build]\nout = "out"\n[sources.pits]\nsynth = "pits"\nsize = 32\n'
        '[materials.m]\nlayers = [{ source = "pits" }]\nout = "out/m.png"\ndepth_scale = 0.08\n'
        'bent_normal = "out/m_bent.png"\nbent_normal_green = "directx"\nhorizons = "out/m_hz.png"\n'
        'curvature = "out/m_curv.exr"\n')
    r = run_mrtool("build", tmp_path / "r.toml")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    relief = io.read_image(out / "m.png")
    d = maps.depth_from_image(relief)
    want = ao.bake_ao_outputs(d, relief.metadata["depth_scale"])
    b = io.read_image(out / "m_bent.png")
    assert b.metadata["kind"] == "bent-normal" and b.metadata["normal_convention"] == "directx"
    got = maps.convert_convention(maps.decode_normal(b.pixels), "directx", "opengl")
    assert np.allclose(got, want.bent_normal, atol=2e-3)
    for i in (0, 1):
        h = io.read_image(out / f"m_hz_{i}.png")
        assert np.allclose(h.pixels, want.horizons[:, :, 4 * i:4 * i + 4], atol=1e-4)
    assert io.read_image(out / "m_curv.exr").metadata["kind"] == "curvature"
    again = run_mrtool("build", tmp_path / "r.toml")
    assert again.returncode == 0 and "nothing to do" in again.stderr, again.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('[sources.pits]\nsynth = "pits"\n[materials.m]\nlayers = [{ source = "pits" }]\n'
                   'bent_normal = "b.xyz"\n')
    assert_clean_error(run_mrtool("build", bad), 1, "materials.m.bent_normal")


def test_swept_horizon_azimuths_name_their_channels_by_angle(depth_png, tmp_path):
    hz = tmp_path / "h.exr"
    r = run_mrtool("bake-ao", depth_png, "-o", tmp_path / "a.exr", "--depth-scale", "0.1", "--horizons", hz,
                   "--horizon-azimuths", "swept")
    assert r.returncode == 0, r.stderr
    h = io.read_image(hz)
    d = maps.depth_from_image(io.read_image(depth_png))
    want = ao.bake_ao_outputs(d, 0.1, bent_normal=False, horizon_azimuths="swept")
    assert h.channels == tuple(f"az{round(a) % 360:03d}" for a in want.horizon_azimuths)
    assert h.channels[1] in ("az043", "az044") and h.channels[2] in ("az093", "az094")
    assert np.allclose(h.pixels, want.horizons, atol=1e-6)
    assert h.metadata["params"]["azimuths_deg"] == [round(a, 6) for a in want.horizon_azimuths]
    bad = run_mrtool("bake-ao", depth_png, "-o", tmp_path / "b.exr", "--depth-scale", "0.1", "--horizons",
                     tmp_path / "h2.exr", "--horizon-azimuths", "swept", "--directions", "6")
    assert_clean_error(bad, 2, "--horizon-azimuths")
    assert not (tmp_path / "b.exr").exists()


@pytest.fixture(scope="module")
def normal_png(depth_png):
    p = depth_png.parent / "normal.png"
    d = maps.depth_from_image(io.read_image(depth_png))
    io.write_image(p, maps.encode_normal(maps.normals_from_depth(d, 0.1)), bits="16", metadata={"kind": "normal"})
    return p


def test_pack_bakes_the_extras_in_the_sweep_that_fills_b(depth_png, normal_png, expected, tmp_path):
    d, want = expected
    plain, out = tmp_path / "plain.png", tmp_path / "r.png"
    base = ["pack", "--normal", normal_png, "--depth", depth_png, "--depth-scale", "0.1", "--bake-ao"]
    assert run_mrtool(*base, "-o", plain).returncode == 0
    r = run_mrtool(*base, "-o", out, "--bent-normal", tmp_path / "bn.png", "--bent-normal-green", "directx",
                   "--horizons", tmp_path / "hz.exr", "--curvature", tmp_path / "cv.png")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == plain.read_bytes()  # the packed RGBA contract is untouched: same bytes
    relief = io.read_image(out)
    assert np.abs(relief.pixels[:, :, 2] - want.ao).max() <= 0.5 / 65535 + 1e-7
    b = io.read_image(tmp_path / "bn.png")
    assert b.metadata["kind"] == "bent-normal" and b.metadata["normal_convention"] == "directx"
    assert b.metadata["params"]["source"] == "depth.png" and b.bits == relief.bits
    got = maps.convert_convention(maps.decode_normal(b.pixels), "directx", "opengl")
    assert np.abs(got - want.bent_normal).max() < 1e-4
    h = io.read_image(tmp_path / "hz.exr")
    assert h.channels == tuple(f"az{45 * m:03d}" for m in range(8)) and np.allclose(h.pixels, want.horizons, atol=1e-6)
    c = io.read_image(tmp_path / "cv.png")
    assert c.metadata["kind"] == "curvature"
    assert np.abs(c.pixels[:, :, 0] - curvature.curvature(d, 0.1)).max() <= 0.5 / 65535 + 1e-7
    assert "bent normal (directx), horizons, curvature" in r.stderr


def test_pack_with_an_ao_file_still_bakes_the_extras_and_keeps_the_file_in_b(depth_png, normal_png, expected,
                                                                             tmp_path):
    d, want = expected
    aofile = tmp_path / "ao.png"
    io.write_image(aofile, np.full(d.shape, 0.75, np.float32), bits="16", metadata={"kind": "ao", "depth_scale": 0.1})
    r = run_mrtool("pack", "--normal", normal_png, "--depth", depth_png, "--depth-scale", "0.1", "--ao", aofile,
                   "-o", tmp_path / "r.png", "--bent-normal", tmp_path / "bn.exr", "--horizons", tmp_path / "hz.tif")
    assert r.returncode == 0, r.stderr
    assert np.all(np.abs(io.read_image(tmp_path / "r.png").pixels[:, :, 2] - 0.75) < 1e-4)
    assert np.allclose(maps.decode_normal(io.read_image(tmp_path / "bn.exr").pixels), want.bent_normal, atol=1e-6)
    for i in (0, 1):
        assert np.allclose(io.read_image(tmp_path / f"hz_{i}.tif").pixels, want.horizons[:, :, 4 * i:4 * i + 4],
                           atol=1e-4)


def test_pack_names_its_extras_by_pattern_for_several_textures(depth_png, normal_png, tmp_path):
    r = run_mrtool("pack", "--normal", normal_png, "--depth", depth_png, "--normal", normal_png, "--depth",
                   depth_png.parent / "depth.png", "--depth-scale", "0.1", "-o", tmp_path / "{stem}_r.png",
                   "--curvature", tmp_path / "{stem}_cv.png")
    # the same depth twice names the same outputs twice: refused before any work
    assert_clean_error(r, 2, "{stem}")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    other = tmp_path / "other.png"
    other.write_bytes(depth_png.read_bytes())
    r = run_mrtool("pack", "--normal", normal_png, "--depth", depth_png, "--normal", normal_png, "--depth", other,
                   "--depth-scale", "0.1", "-o", tmp_path / "{stem}_r.png", "--curvature", tmp_path / "{stem}_cv.png")
    assert r.returncode == 0, r.stderr
    assert {p.name for p in tmp_path.iterdir()} == {"other.png", "depth_r.png", "depth_cv.png", "other_r.png",
                                                    "other_cv.png"}
    assert (tmp_path / "depth_cv.png").read_bytes() != b""


def test_rescale_horizons_by_hand():
    # sin(e) = 0.6: tan(e) = 0.75; deepened twice: tan 1.5, sin = 1.5 / sqrt(3.25)
    got = ao.rescale_horizons(np.array([0.0, 0.6, 1.0]), 2.0)
    assert got[0] == 0.0 and got[2] == 1.0 and abs(got[1] - 1.5 / np.sqrt(3.25)) < 1e-7
    assert np.all(ao.rescale_horizons(np.array([0.0, 0.6, 1.0]), 0.0) == 0.0)
    assert np.allclose(ao.rescale_horizons(np.linspace(0, 1, 11), 1.0), np.linspace(0, 1, 11), atol=1e-7)
    with pytest.raises(Exception, match=r"\[0, 1\]"):
        ao.rescale_horizons(np.array([1.5]), 2.0)


def test_rescale_ao_updates_a_horizon_map_exactly_as_a_rebake(depth_png, tmp_path):
    for ext in (".exr", ".tif"):
        hz, deep = tmp_path / f"h{ext}", tmp_path / f"deep{ext}"
        for s, path in ((0.05, hz), (0.1, deep)):
            r = run_mrtool("bake-ao", depth_png, "-o", tmp_path / f"a{s}{ext}", "--depth-scale", str(s), "--horizons",
                           path, "--bits", "float")
            assert r.returncode == 0, r.stderr
        files = [(hz, deep)] if ext == ".exr" else [(tmp_path / f"h_{i}.tif", tmp_path / f"deep_{i}.tif")
                                                     for i in (0, 1)]
        for src, want in files:
            out = tmp_path / f"r_{src.name}"
            r = run_mrtool("rescale-ao", src, "-o", out, "--depth-scale", "0.1")
            assert r.returncode == 0, r.stderr
            assert "horizon map" in r.stderr
            got, ref = io.read_image(out), io.read_image(want)
            assert got.channels == ref.channels and got.metadata["kind"] == "horizon"
            assert got.metadata["depth_scale"] == 0.1 and got.metadata["params"]["rescaled_by"] == 2.0
            # the steepest point stays the steepest: the re-bake's horizons, to float rounding
            assert np.abs(got.pixels - ref.pixels).max() < 1e-5
    r = run_mrtool("rescale-ao", tmp_path / "h.exr", "-o", tmp_path / "x.png", "--scale", "2")
    assert_clean_error(r, 2, "8 horizon channels", ".exr")
    assert not (tmp_path / "x.png").exists()


def test_inexact_horizon_azimuths_are_the_sloped_lines_over_the_fine_budget():
    for shape in [(256, 256), (128, 256), (256, 128), (768, 1024), (20, 27), (64, 2), (1, 50)]:
        assert ao.inexact_horizons(shape) == ((), 0), shape
    az, need = ao.inexact_horizons((1080, 1920))
    assert [round(a) for a in az] == [45, 135, 225, 315] and need == 16
    assert ao.inexact_horizons((1080, 1920), "swept") == ((), 0)   # never exact, and its mode says so


def test_a_map_whose_diagonals_cannot_be_swept_exactly_says_so(tmp_path):
    # 255 x 257: the 45-degree lines pass through texel centres only every 257 steps; an exact sweep
    # would take 257 sweeps per azimuth, so each texel takes the nearest line's horizon (docs/ao.md)
    rng = np.random.default_rng(3)
    from scipy import ndimage
    d = ndimage.gaussian_filter(rng.random((257, 255)), 4.0, mode="grid-wrap")
    io.write_image(tmp_path / "odd.exr", ((d - d.min()) / np.ptp(d)).astype(np.float32), bits="float")
    r = run_mrtool("bake-ao", tmp_path / "odd.exr", "-o", tmp_path / "ao.exr", "--depth-scale", "0.1",
                   "--horizons", tmp_path / "h.exr")
    assert r.returncode == 0, r.stderr
    assert "h.exr: the horizons at 45, 135, 225, 315 degrees of this 255 x 257 map" in r.stderr
    assert "not exact" in r.stderr
    assert io.read_image(tmp_path / "h.exr").metadata["params"]["nearest_line_deg"] == [45.0, 135.0, 225.0, 315.0]
    r = run_mrtool("pack", "--depth", tmp_path / "odd.exr", "--depth-scale", "0.1", "--bake-ao", "-o",
                   tmp_path / "r.png", "--horizons", tmp_path / "hp.png")
    assert r.returncode == 0 and "hp.png: the horizons at 45" in r.stderr, r.stderr
    r = run_mrtool("unpack", tmp_path / "r.png", "--horizons", tmp_path / "hu.exr")
    assert r.returncode == 0 and "hu.exr: the horizons at 45" in r.stderr, r.stderr
    # a 2:1 map is swept exactly: no warning, no key
    sq = ndimage.gaussian_filter(rng.random((128, 128)), 4.0, mode="grid-wrap")
    io.write_image(tmp_path / "wide.exr", np.tile((sq - sq.min()) / np.ptp(sq), (1, 2)).astype(np.float32), bits="float")
    r = run_mrtool("bake-ao", tmp_path / "wide.exr", "-o", tmp_path / "aw.exr", "--depth-scale", "0.1",
                   "--horizons", tmp_path / "hw.exr")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    assert "nearest_line_deg" not in io.read_image(tmp_path / "hw.exr").metadata["params"]
