"""`mrtool view` and `mrtool shader` without a browser: what the page embeds (full precision, offline),
the shader files, and the commands' errors. tests/test_view_browser.py renders the pages."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool import ao, io, maps, synth, view
from tests.conftest import assert_clean_error


def _page_scene(html: str) -> dict:
    m = re.search(r'<script id="mr-data" type="application/json">(.*?)</script>', html, re.S)
    assert m, "no embedded scene"
    assert "<" not in m.group(1)   # the data's "<" are JSON escapes: nothing in it can end the script
    return json.loads(m.group(1))


def _decode(blob) -> np.ndarray:
    raw = base64.b64decode(blob["b64"])
    a = np.frombuffer(raw, {"u1": "u1", "u2": "<u2", "u4": "<u4", "f4": "<f4"}[blob["dtype"]])
    return a / blob["scale"] if "scale" in blob else a


@pytest.fixture(scope="module")
def relief16(tmp_path_factory):
    folder = tmp_path_factory.mktemp("view")
    depth = synth.synth("bricks", 32)
    packed = maps.pack_relief(maps.normals_from_depth(depth, 0.05), ao.bake_ao(depth, 0.05), depth)
    path = folder / "bricks.png"
    io.write_image(path, packed, bits="16", metadata={"kind": "relief", "depth_scale": 0.05})
    return path


def test_page_embeds_16_bit_data_exactly_and_works_offline(mrtool, relief16, tmp_path):
    out = tmp_path / "page.html"
    r = mrtool("view", relief16, "-o", out, "--mesh", "cube", "--layer", f"{relief16}:wn=0.3,wd=0.3,tile=2.5",
               "--depth-scale", "0.08", "--search", "linear", "--steps", "12")
    assert r.returncode == 0, r.stderr
    html = out.read_text(encoding="utf-8")
    # offline: no network address anywhere (no CDN, no server)
    assert not re.search(r"(src|href)\s*=\s*[\"']?(https?:)?//", html)
    assert "http://" not in html and "https://" not in html
    scene = _page_scene(html)
    stored = io.read_image(relief16).pixels  # the 16-bit file as read
    # the layer is the base again: its pixels travel once, the second layer names the first
    assert scene["layers"][1]["pixels"] is None and scene["layers"][1]["pixels_of"] == 0
    for ly in scene["layers"]:
        pixels = scene["layers"][ly.get("pixels_of", 0)]["pixels"] if ly["pixels"] is None else ly["pixels"]
        assert pixels["dtype"] == "u2"  # 16-bit data travels as 16-bit integers
        got = _decode(pixels).reshape(32, 32, 4)
        np.testing.assert_array_equal(np.rint(got * 65535), np.rint(stored * 65535))
    assert [ly["tile"] for ly in scene["layers"]] == [1.0, 2.5]
    assert [ly["wn"] for ly in scene["layers"]] == [1.0, 0.3]
    assert scene["initial"] == {"ds": 0.08} and scene["search"] == "linear" and scene["steps"] == 12
    assert len(_decode(scene["mesh"]["triangles"])) == 36  # the cube: 12 triangles
    # the page carries the packaged shaders verbatim
    for name in ("meta_relief.vert", "meta_relief.frag", "view.js"):
        assert view.shader_source(name).strip() in html


def test_a_file_name_is_shown_as_text_and_fills_no_placeholder(mrtool, relief16, tmp_path):
    """A relief named '__DATA__<img src=x onerror=alert(1)>.png': the title was filled in first,
    then the scene replaced the placeholder inside it, and the name's markup went into the page raw.
    The name is escaped text now, each placeholder filled once, and the page holds one scene."""
    name = '__DATA__<img src=x onerror=alert(1)>"__VERT__.png'
    hostile = tmp_path / name
    hostile.write_bytes(relief16.read_bytes())
    out = tmp_path / "page.html"
    r = mrtool("view", hostile, "-o", out, "--mesh", "plane")
    assert r.returncode == 0, r.stderr
    page = out.read_text(encoding="utf-8")
    assert "<img" not in page and "onerror=alert(1)&gt;" in page
    assert page.count('<script id="mr-data"') == 1 and page.count("void main") == 2   # one of each shader
    scene = _page_scene(page)
    assert scene["layers"][0]["name"] == name and "__DATA__&lt;img" in page


@settings(max_examples=40, deadline=None)
@given(bits=st.sampled_from([8, 16]), data=st.lists(st.integers(0, 65535), min_size=1, max_size=50))
def test_blobs_keep_every_stored_value(bits, data):
    scale = 255 if bits == 8 else 65535
    a = (np.array(data) % (scale + 1)).astype(np.float32) / scale
    blob = view._blob(a, unit=True)
    assert blob["dtype"] == ("u1" if bits == 8 else "u2") or (bits == 16 and blob["dtype"] == "u1")
    np.testing.assert_array_equal(np.rint(_decode(blob) * scale), np.rint(a.astype(np.float64) * scale))


def test_float_values_travel_as_float32():
    a = np.array([0.1234567, 0.5, 1.0 / 3.0], np.float32)
    blob = view._blob(a, unit=True)
    assert blob["dtype"] == "f4"
    np.testing.assert_array_equal(_decode(blob), a)


def test_shader_command_writes_the_pair_with_headers(mrtool, tmp_path):
    out = tmp_path / "glsl"
    r = mrtool("shader", "-o", out)
    assert r.returncode == 0, r.stderr
    for name in ("meta_relief.vert", "meta_relief.frag"):
        text = (out / name).read_text(encoding="utf-8")
        assert text.startswith("#version 300 es\n")  # GLSL needs #version on the first line
        assert "mrtool shader" in text.splitlines()[1]
    frag = (out / "meta_relief.frag").read_text(encoding="utf-8")
    for needle in ("uDepth0", "uShade0", "uColor", "uDepthScale", "Eq. 6", "sRGB OFF", "RGBA32F", "R32F"):
        assert needle in frag, needle


def test_errors_are_clean(mrtool, relief16, tmp_path):
    assert_clean_error(mrtool("view", relief16, "-o", tmp_path / "x.png"), 2, ".html")
    four = [a for _ in range(4) for a in ("--layer", str(relief16))]
    assert_clean_error(mrtool("view", relief16, "-o", tmp_path / "x.html", *four), 2, "at most 3")
    assert_clean_error(mrtool("view", tmp_path / "missing.png", "-o", tmp_path / "x.html"), 1, "missing.png")
    # one stated range, the shader's (it said 1 to 100000 for 0, then refused 100000)
    for steps in ("0", "100000"):
        assert_clean_error(mrtool("view", relief16, "-o", tmp_path / "x.html", "--search", "linear", "--steps", steps),
                           2, f"--steps {steps}: expected an integer from 1 to 4096")
    assert_clean_error(mrtool("view", relief16, "-o", tmp_path / "x.html", "--depth-scale", "-1"), 2,
                       "--depth-scale")
    assert_clean_error(mrtool("view", relief16, "-o", tmp_path / "nodir" / "x.html"), 1, "nodir")
    # the camera follows preview's rules, in its words (before: its own copy; an up along the view
    # was taken and could not be drawn, an eye at the origin was refused as "all 0")
    for args, needle in ((["--eye", "0,0,2", "--target", "0,0,0", "--up", "0,0,1"], "is parallel to the view"),
                         (["--eye", "1,1,1", "--target", "1,1,1"], "--eye and --target are the same point"),
                         (["--light", "0,0,0"], "--light (0, 0, 0): must be a non-zero finite vector"),
                         (["--fov", "175"], "--fov 175: must be 0.5 to 170 degrees")):
        assert_clean_error(mrtool("view", relief16, "-o", tmp_path / "x.html", *args), 2, needle)
    assert not list(tmp_path.glob("*.html"))  # nothing half-written
    r = mrtool("view", relief16, "-o", tmp_path / "origin.html", "--eye", "0,0,0", "--target", "0,0,-1")
    assert r.returncode == 0, r.stderr
    (tmp_path / "file").write_text("x")
    assert_clean_error(mrtool("shader", "-o", tmp_path / "file"), 1, "not a folder")
    assert_clean_error(mrtool("shader", "-o", tmp_path / "file" / "x"), 1, "file is a file, not a folder")
    # missing parents are made, as --out-dir makes them (the help said "created if missing")
    r = mrtool("shader", "-o", tmp_path / "a" / "b" / "c")
    assert r.returncode == 0 and (tmp_path / "a" / "b" / "c" / "meta_relief.frag").exists(), r.stderr


def test_a_missing_browser_fails_the_browser_tests_not_skips(monkeypatch):
    from tests import browser as B

    monkeypatch.setattr(B.shutil, "which", lambda name: None)
    with pytest.raises(pytest.fail.Exception, match="apt-get install chromium"):
        B.browser()


def test_a_texture_too_large_for_the_page_is_refused_with_a_size_that_fits():
    from mrtool import view
    from mrtool.errors import UsageError
    from mrtool.layers import Layer

    side = view.MAX_TEXTURE_SIDE
    assert view._fitting_size(side, 10) == (side, 10)
    assert view._fitting_size(side + 64, side // 2) == ((side + 64) // 2, side // 4)
    assert view._fitting_size(4 * side + 1, 3) == ((4 * side + 1) // 4, 1)   # halved twice: 8192, 4096
    wide = Layer(normal=None, ao=None, depth=np.zeros((6, side + 2), np.float32), depth_scale=0.05, wn=1.0,
                 wd=1.0, tile=1.0, name="dir/wide.png")
    with pytest.raises(UsageError) as err:
        view._layer_data(wide, 0)
    assert f"{side + 2}x6 is larger than the page takes" in str(err.value)
    assert f"mrtool combine wide.png -o smaller.png --size {(side + 2) // 2}x3" in str(err.value)
    with pytest.raises(UsageError, match=r"--color: .* save it smaller first \(halved until it fits"):
        view._color_data(np.zeros((2, side + 1, 3), np.float32), False)
