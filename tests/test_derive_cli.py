"""`mrtool derive` and `mrtool info --against` through the installed console script."""

import re
import shlex

import numpy as np
import pytest

from mrtool import derive as dv
from mrtool import io, maps

from .conftest import FIXTURES, assert_clean_error

WICKED = FIXTURES / "redeclipse_wicked_wickedstone5"
ROCK = FIXTURES / "nexuiz_terraintex_rock02b"


def test_derive_writes_consistent_maps(mrtool, tmp_path):
    photo = WICKED / "wickedstone5.jpg"
    r = mrtool("derive", photo, "--depth", tmp_path / "d.png", "--normal", tmp_path / "n.png",
               "--relief", tmp_path / "r.png", "--depth-scale", "0.08", "--bits", "16")
    assert r.returncode == 0, r.stderr
    d = io.read_image(tmp_path / "d.png")
    n = io.read_image(tmp_path / "n.png")
    rel = io.read_image(tmp_path / "r.png")
    assert d.metadata["kind"] == "depth" and d.metadata["depth_scale"] == pytest.approx(0.08)
    assert n.metadata["kind"] == "normal" and n.metadata["normal_convention"] == "opengl"
    assert rel.metadata["kind"] == "relief" and rel.channels == ("R", "G", "B", "A")
    assert d.metadata["params"]["derive"]["weights"] == dv.band_weights()
    depth = d.pixels[..., 0]
    assert depth.min() == 0.0 and depth.max() == 1.0
    # The stored normals are the normals of the stored depth (16-bit rounding apart) ...
    want = maps.normals_from_depth(depth, 0.08)
    got = maps.decode_normal(n.pixels)
    assert np.degrees(np.arccos(np.clip((want * got).sum(-1), -1, 1))).mean() < 0.05
    # ... and the same as the library's, which reads the photo through mrtool.io too.
    img = io.read_image(photo)
    d_lib, n_lib = dv.derive(img.pixels, depth_scale=0.08, levels=255)
    assert np.abs(depth - d_lib).max() <= 1 / 65535 + 1e-6
    d_only, no_normals = dv.derive(img.pixels, depth_scale=0.08, levels=255, with_normals=False)
    assert no_normals is None and np.array_equal(d_only, d_lib)
    # --depth alone (no normals computed) writes the same bytes as beside the other maps
    assert mrtool("derive", photo, "--depth", tmp_path / "d_only.png", "--depth-scale", "0.08", "--bits", "16").returncode == 0
    assert (tmp_path / "d_only.png").read_bytes() == (tmp_path / "d.png").read_bytes()
    # Packed: A = depth, RG = normal x, y, B = AO in [0, 1].
    assert np.abs(rel.pixels[..., 3] - depth).max() <= 1e-6
    assert np.abs(rel.pixels[..., :2] - n.pixels[..., :2]).max() <= 1e-6
    ao = rel.pixels[..., 2]
    assert 0.0 <= ao.min() and ao.max() <= 1.0
    try:
        import mrtool.ao  # noqa: F401  (issue 3; the relief bakes AO when it is there)

        has_ao = True
    except ImportError:
        has_ao = False
    if has_ao:
        assert "baked (50 directions" in r.stderr and ao.min() < 0.95 and ao.max() == 1.0
    else:
        assert "not baked" in r.stderr and np.all(ao == 1.0)
        assert "not baked" in rel.metadata["params"]["derive"]["ao"]


def test_derive_options_change_what_they_should(mrtool, tmp_path):
    photo = ROCK / "rock02b.png"
    base = ["derive", photo, "--bits", "16"]
    assert mrtool(*base, "--depth", tmp_path / "a.png").returncode == 0
    assert mrtool(*base, "--depth", tmp_path / "inv.png", "--invert").returncode == 0
    assert mrtool(*base, "--depth", tmp_path / "p.png", "--preset", "stone", "--detail", "huge=0.5").returncode == 0
    assert mrtool(*base, "--normal", tmp_path / "dx.png", "--green", "directx").returncode == 0
    assert mrtool(*base, "--normal", tmp_path / "gl.png").returncode == 0
    a = io.read_image(tmp_path / "a.png").pixels[..., 0]
    inv = io.read_image(tmp_path / "inv.png").pixels[..., 0]
    assert np.abs(inv - (1 - a)).max() <= 2 / 65535
    p = io.read_image(tmp_path / "p.png")
    assert p.metadata["params"]["derive"]["weights"]["huge"] == 0.5
    assert p.metadata["params"]["derive"]["weights"]["large"] == 1.0
    assert p.metadata["params"]["derive"]["preset"] == "stone"
    assert not np.array_equal(p.pixels, io.read_image(tmp_path / "a.png").pixels)
    dx = io.read_image(tmp_path / "dx.png")
    gl = io.read_image(tmp_path / "gl.png")
    assert dx.metadata["normal_convention"] == "directx"
    assert np.abs(dx.pixels[..., 1] - (1 - gl.pixels[..., 1])).max() <= 2 / 65535
    assert np.array_equal(dx.pixels[..., 0], gl.pixels[..., 0])
    # --no-plateaus: without the guided-filter step, recorded; the default applies it.
    assert mrtool(*base, "--depth", tmp_path / "np.png", "--no-plateaus").returncode == 0
    plain = io.read_image(tmp_path / "np.png")
    assert plain.metadata["params"]["derive"]["plateaus"] is False
    assert io.read_image(tmp_path / "a.png").metadata["params"]["derive"]["plateaus"] is True
    img = io.read_image(photo)
    want = dv.derive_depth(img.pixels, levels=255, plateau=False)
    assert np.abs(plain.pixels[..., 0] - want).max() <= 1 / 65535 + 1e-6
    assert np.abs(plain.pixels[..., 0] - a).max() > 0.01


def test_derive_says_what_it_did_in_the_words_of_its_options(mrtool, tmp_path):
    photo = WICKED / "wickedstone5.jpg"
    r = mrtool("derive", photo, "--depth", tmp_path / "a.png", "--preset", "stone")
    assert r.returncode == 0, r.stderr
    line = r.stderr.splitlines()[0]  # progress goes to stderr, as every command's
    assert "preset stone = the default's weights" in line and "detail" not in line and "inverted" not in line
    r = mrtool("derive", photo, "--depth", tmp_path / "b.png", "--preset", "metal", "--detail", "fine=2,huge=0",
               "--invert", "--no-plateaus", "--depth-scale", "0.08")
    assert r.returncode == 0, r.stderr
    line = r.stderr.splitlines()[0]
    assert "preset metal;" in line and "detail fine 2, huge 0" in line and "inverted: bright is deep" in line
    assert "no plateaus" in line and line.endswith("depth scale 0.08)")


def test_a_sideways_phone_photo_is_derived_as_stored_and_the_user_is_told(mrtool, tmp_path):
    import json

    import OpenImageIO as oiio

    # the fixture photo re-saved with the tag a phone writes for a portrait shot (orientation 6)
    pix = (io.read_image(WICKED / "wickedstone5.jpg").pixels[:64, :96] * 255 + 0.5).astype(np.uint8)
    for name, orientation in (("plain.jpg", None), ("phone.jpg", 6)):
        out = oiio.ImageOutput.create(str(tmp_path / name))
        spec = oiio.ImageSpec(96, 64, 3, oiio.UINT8)
        if orientation:
            spec.attribute("Orientation", orientation)
        assert out.open(str(tmp_path / name), spec) and out.write_image(pix)
        out.close()
    r = mrtool("derive", tmp_path / "phone.jpg", "--depth", tmp_path / "phone_d.png", "--normal",
               tmp_path / "phone_n.png", "--sheet", tmp_path / "phone_sheet.png")
    assert r.returncode == 0, r.stderr
    warned = [line for line in r.stderr.splitlines() if line.startswith("mrtool: warning:")]
    assert len(warned) == 1, r.stderr
    assert "phone.jpg: EXIF orientation 6 (viewers show it rotated 90 degrees clockwise) is not applied" in warned[0]
    assert mrtool("derive", tmp_path / "plain.jpg", "--depth", tmp_path / "plain_d.png").returncode == 0
    # the maps follow the stored pixels: the same as the untagged photo's, 96 wide, and untagged
    a, b = io.read_image(tmp_path / "phone_d.png"), io.read_image(tmp_path / "plain_d.png")
    assert a.pixels.shape[:2] == (64, 96) and a.orientation == 1
    np.testing.assert_array_equal(a.pixels, b.pixels)
    r = mrtool("info", tmp_path / "phone.jpg", tmp_path / "phone_d.png")
    assert r.returncode == 0 and "warning" not in r.stderr
    assert "  orientation: 6 (viewers show it rotated 90 degrees clockwise; mrtool uses the pixels as stored)" in r.stdout
    assert r.stdout.count("orientation:") == 1
    r = mrtool("info", "--json", tmp_path / "phone.jpg", tmp_path / "phone_d.png")
    assert [d["orientation"] for d in json.loads(r.stdout)] == [6, 1]


def test_derive_warns_of_a_photo_that_does_not_tile_unless_told_no_wrap(mrtool, tmp_path):
    from mrtool import inspect
    from mrtool.inspect import SEAM_WARNING_SCORE

    # a lit wall: left dark, right light, plus grain: the left and right borders do not meet
    rng = np.random.default_rng(4)
    ramp = np.linspace(0.2, 0.8, 96, dtype=np.float32)[None, :, None] + rng.normal(0, 0.03, (64, 96, 1))
    photo = np.clip(np.repeat(ramp, 3, axis=2), 0, 1).astype(np.float32)
    io.write_image(tmp_path / "wall.png", photo, bits="8")
    score = inspect.seam_score(io.read_image(tmp_path / "wall.png").pixels)["score"]
    assert score > SEAM_WARNING_SCORE
    r = mrtool("derive", tmp_path / "wall.png", "--depth", tmp_path / "d.png")
    assert r.returncode == 0, r.stderr
    assert f"mrtool: warning: {tmp_path / 'wall.png'} does not tile (seam score {score:.1f}" in r.stderr
    assert "--no-wrap mirrors at the borders" in r.stderr
    r = mrtool("derive", tmp_path / "wall.png", "--depth", tmp_path / "d.png", "--no-wrap")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    # a photo that tiles: no word of it
    r = mrtool("derive", WICKED / "wickedstone5.jpg", "--depth", tmp_path / "w.png")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    # a grey photo: make-tileable must be told it is one, and the advice says so (it failed as given)
    io.write_image(tmp_path / "grey wall.png", photo[..., :1], bits="8")
    r = mrtool("derive", tmp_path / "grey wall.png", "--depth", tmp_path / "d.png")
    quoted = shlex.quote(str(tmp_path / "grey wall.png"))
    assert f"`mrtool make-tileable {quoted} -o " in r.stderr and "--kind color` makes the photo tile" in r.stderr
    # the command runs as given (shell-quoted: the name has a space), for the grey photo and a colour one
    colour = mrtool("derive", tmp_path / "wall.png", "--depth", tmp_path / "d.png").stderr
    for warned in (r.stderr, colour):
        command = shlex.split(re.search(r"`(mrtool make-tileable [^`]+)`", warned)[1])
        assert mrtool(*command[1:]).returncode == 0
        again = mrtool("derive", command[command.index("-o") + 1], "--depth", tmp_path / "d2.png")
        assert again.returncode == 0 and "does not tile" not in again.stderr, again.stderr


def test_derive_says_it_ignores_a_cut_out_photos_alpha_and_turns_a_light_azimuth_into_0_to_360(mrtool, tmp_path):
    rgba = np.random.default_rng(2).random((32, 32, 4)).astype(np.float32)
    rgba[..., 3] = 1.0
    io.write_image(tmp_path / "opaque.png", rgba, bits="8")
    r = mrtool("derive", tmp_path / "opaque.png", "--depth", tmp_path / "d.png", "--no-wrap")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    rgba[:8, :, 3] = 0.0
    io.write_image(tmp_path / "cut.png", rgba, bits="8")
    r = mrtool("derive", tmp_path / "cut.png", "--depth", tmp_path / "d.png", "--no-wrap", "--light", "400")
    assert r.returncode == 0, r.stderr
    assert f"mrtool: warning: {tmp_path / 'cut.png'}: its alpha channel is not used" in r.stderr
    assert "key light from 40 deg" in r.stderr
    assert io.read_image(tmp_path / "d.png").metadata["params"]["derive"]["light"]["azimuth_deg"] == 40.0


def test_no_wrap_keeps_a_non_tiling_photo_free_of_seam_artefacts(mrtool, tmp_path):
    # A photo that does not tile: a left-to-right brightness ramp with detail on it. Wrapped
    # filters see a cliff at the border and dig a trench along it; mirrored ones do not.
    rng = np.random.default_rng(0)
    h, w = 64, 96
    ramp = np.linspace(0.2, 0.8, w, dtype=np.float32)[None, :] + 0.05 * rng.random((h, w), dtype=np.float32)
    io.write_image(tmp_path / "ramp.tif", np.clip(ramp, 0, 1), bits="float")
    assert mrtool("derive", tmp_path / "ramp.tif", "--depth", tmp_path / "w.tif").returncode == 0
    assert mrtool("derive", tmp_path / "ramp.tif", "--depth", tmp_path / "m.tif", "--no-wrap").returncode == 0
    wrapped = io.read_image(tmp_path / "w.tif").pixels[..., 0]
    mirrored = io.read_image(tmp_path / "m.tif").pixels[..., 0]

    def border_bend(d):
        # Curvature of the column profile in the outermost columns (a trench or wall bends it).
        c = np.abs(np.diff(d.mean(axis=0), 2))
        return max(c[:4].max(), c[-4:].max())

    # Mirrored, the border bends about as much as the detail inside does (0.019 at most); the
    # wrapped filters' trench bends it several times more.
    assert border_bend(mirrored) < 0.03 and border_bend(wrapped) > 3 * border_bend(mirrored)
    # Away from the borders both see the same relief: dark (left) is deep.
    assert mirrored[:, :10].mean() > 0.8 and mirrored[:, -10:].mean() < 0.2


def test_derive_bad_input_is_a_clean_error_and_writes_nothing(mrtool, tmp_path):
    photo = WICKED / "wickedstone5.jpg"
    out = tmp_path / "d.png"
    cases = [
        ((), 2, "at least one of --depth"),
        (("--depth", out, "--preset", "granite"), 2, "granite"),
        (("--depth", out, "--detail", "tiny=2"), 2, "--detail"),
        (("--depth", out, "--detail", "fine=abc"), 2, "--detail"),
        (("--depth", out, "--detail", "fine=0,medium=0,large=0,huge=0"), 2, "all band weights are zero"),
        (("--depth", out, "--depth-scale", "0"), 2, "--depth-scale"),
        (("--depth", out, "--depth-scale", "-0.1"), 2, "--depth-scale"),
        (("--depth", out, "--normal", out), 2, "different files"),
        (("--depth", out, "--bits", "float"), 2, "--bits"),
        (("--depth", out, "--normal", tmp_path / "no" / "such" / "n.png"), 1, "no"),
    ]
    for args, code, needle in cases:
        assert_clean_error(mrtool("derive", photo, *args), code, needle)
        assert not out.exists(), args
    assert_clean_error(mrtool("derive", tmp_path / "missing.jpg", "--depth", out), 1, "missing.jpg")
    r = mrtool("derive", WICKED / "wickedstone5n.jpg", "--depth", tmp_path / "fromnormal.png")
    assert r.returncode == 0 and "looks like a normal map, not a colour photo" in r.stderr
    assert "warning" not in mrtool("derive", photo, "--depth", tmp_path / "ok.png").stderr
    (tmp_path / "junk.png").write_text("not an image")
    assert_clean_error(mrtool("derive", tmp_path / "junk.png", "--depth", out), 1, "junk.png")
    assert not out.exists()


def test_info_against_reports_green_and_agreement(mrtool):
    r = mrtool("info", WICKED / "wickedstone5n.jpg", "--against", WICKED / "wickedstone5z.jpg")
    assert r.returncode == 0, r.stderr
    assert "green directx (Y-)" in r.stdout and "height map" in r.stdout
    r = mrtool("info", ROCK / "rock02b_norm.png", "--against", ROCK / "rock02b_norm.png", "--json")
    assert r.returncode == 0, r.stderr
    import json

    a = json.loads(r.stdout)[0]["against"]
    assert a["green"] == "opengl" and a["depth_inverted"] and a["x_correlation"] > 0.8
    assert a["mean_angle_deg"] < 0.5 * a["flat_mean_angle_deg"]
    assert_clean_error(mrtool("info", ROCK / "rock02b_norm.png", "--against", WICKED / "wickedstone5.jpg"), 1,
                       "wickedstone5.jpg")
    # one file: its error once (it was printed, then raised again)
    r = mrtool("info", ROCK / "rock02b_norm.png", "--against", ROCK / "missing.png")
    assert r.returncode == 1 and r.stderr.count("missing.png: no such file") == 1, r.stderr


def test_info_against_unrelated_maps_claims_no_orientation(mrtool, tmp_path):
    from mrtool import io, maps

    s = (np.arange(32) + 0.5) / 32
    along_s = np.broadcast_to(0.5 + 0.5 * np.sin(2 * np.pi * s)[None, :], (32, 32)).astype(np.float32)
    io.write_image(tmp_path / "n.png", maps.encode_normal(maps.normals_from_slopes(*maps.depth_slopes(along_s, 0.1))),
                   bits="16")
    io.write_image(tmp_path / "d.png", np.ascontiguousarray(along_s.T), bits="16")
    r = mrtool("info", tmp_path / "n.png", "--against", tmp_path / "d.png")
    assert r.returncode == 0, r.stderr
    assert "cannot be told" in r.stdout and "height map" not in r.stdout
