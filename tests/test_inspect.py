"""mrtool info: statistics, kind guesses and seam scores on images with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mrtool import inspect, io, maps, synth

from .conftest import FIXTURES, assert_clean_error


def test_stats_are_exact():
    px = np.array([[[0.0, 1.0], [0.5, np.nan]], [[1.0, np.inf], [0.25, 0.5]]], np.float32)
    stats = inspect.channel_stats(px, ("a", "b"))
    assert stats[0] == {"channel": "a", "min": 0.0, "max": 1.0, "mean": pytest.approx(0.4375), "nan": 0, "inf": 0}
    assert stats[1]["nan"] == 1 and stats[1]["inf"] == 1
    assert stats[1]["min"] == 0.5 and stats[1]["max"] == 1.0 and stats[1]["mean"] == 0.75


def test_seam_score_tileable_vs_not():
    tile = synth.synth("noise", 64)[:, :, None]
    assert inspect.seam_score(tile)["tiles"]
    # a ramp jumps by its whole range at the border: does not tile
    ramp = np.tile(np.linspace(0, 1, 64, dtype=np.float32), (64, 1))[:, :, None]
    s = inspect.seam_score(ramp)
    assert not s["tiles"] and s["horizontal"] == pytest.approx(63.0, rel=1e-5) and s["vertical"] == 1.0
    assert s["clearly_not"] and inspect.clear_seam(ramp) == pytest.approx(63.0, rel=1e-5)
    assert not inspect.seam_score(tile)["clearly_not"] and inspect.clear_seam(tile) is None
    assert inspect.seam_score(np.zeros((4, 4, 1)))["score"] == 1.0
    # half a tile shifted: a seam in the middle moves to the border
    cut = np.roll(synth.synth("bricks", 64, mortar=0.0, bevel=0.3), 7, axis=1)[:, :, None]
    assert inspect.seam_score(cut)["tiles"]


@pytest.mark.parametrize("block", [1, 7, 1 << 20])
def test_array_jumps_match_the_plain_formula_in_blocks_and_with_non_finite_values(monkeypatch, block):
    # ArrayStats sums the jumps a block of lines at a time; any block size gives the plain mean
    monkeypatch.setattr(inspect, "SEAM_BLOCK_VALUES", block)
    rng = np.random.default_rng(3)
    px = rng.random((9, 11, 2)).astype(np.float32)
    px[2, 3, 1], px[5, 0, 0], px[8, 10, 1] = np.nan, np.inf, -np.inf
    finite = np.where(np.isfinite(px), px, 0.0).astype(np.float64)
    st = inspect.ArrayStats(io.Image(px, ("a", "b"), "float", ""))
    for axis, a0, b0, count in ((0, 0, 8, 1), (0, 0, 1, 8), (1, 0, 10, 1), (1, 3, 4, 6), (1, 9, 10, 1)):
        a = np.take(finite, range(a0, a0 + count), axis=axis)
        b = np.take(finite, range(b0, b0 + count), axis=axis)
        assert st.mean_abs_diff(axis, a0, b0, count) == pytest.approx(np.mean(np.abs(a - b)), rel=1e-13)
    clean = inspect.ArrayStats(io.Image(finite.astype(np.float32), ("a", "b"), "float", ""))
    assert clean.mean_abs_diff(0, 0, 1, 8) == pytest.approx(np.mean(np.abs(finite[1:] - finite[:-1])), rel=1e-13)


def test_guess_kind():
    n = maps.normals_from_depth(synth.synth("bricks", 32), 0.1)
    normal = io.Image(maps.encode_normal(n), ("R", "G", "B"), "uint8", "")
    assert inspect.guess_kind(normal) == "normal"
    relief = io.Image(maps.pack_relief(n, np.ones((32, 32)), synth.synth("bricks", 32)), ("R", "G", "B", "A"), "uint8", "")
    assert inspect.guess_kind(relief) == "relief"
    grey = io.Image(np.zeros((2, 2, 1), np.float32), ("Y",), "uint8", "")
    assert inspect.guess_kind(grey) == "grey"
    colour = io.read_image(FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_cc.jpg")
    assert inspect.guess_kind(colour) == "color"
    nm = io.read_image(FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_nm.jpg")
    assert inspect.guess_kind(nm) == "normal"
    recorded = io.Image(np.zeros((2, 2, 1), np.float32), ("Y",), "uint8", "", metadata={"kind": "ao"})
    assert inspect.guess_kind(recorded) == "ao"
    # a two-channel normal map (BC5) saved as RGB, B at 0 or 1: mrtool reads it as a normal map (z
    # from x and y), and integrate warned that it "looks like color"
    for b in (0.0, 1.0):
        bc5 = maps.encode_normal(n)
        bc5[..., 2] = b
        assert inspect.guess_kind(io.Image(bc5, ("R", "G", "B"), "uint8", "")) == "normal"
    # a colour image with a constant blue but red and green far from a normal's is still colour
    flat_blue = colour.pixels.copy()
    flat_blue[..., 2] = 0.0
    assert inspect.guess_kind(io.Image(flat_blue, ("R", "G", "B"), "uint8", "")) == "color"


def test_info_on_every_fixture(mrtool):
    files = sorted(p for p in FIXTURES.rglob("*") if p.suffix in (".png", ".jpg"))
    assert len(files) >= 10
    r = mrtool("info", "--json", *files)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert len(out) == len(files)
    for d, f in zip(out, files, strict=False):
        img = io.read_image(f)
        assert (d["width"], d["height"]) == (img.width, img.height) == (256, 256)
        for s, i in zip(d["stats"], range(img.pixels.shape[2]), strict=False):
            assert s["min"] == pytest.approx(float(img.pixels[:, :, i].min()))
            assert s["mean"] == pytest.approx(float(img.pixels[:, :, i].mean()), rel=1e-6)
        assert d["nan"] == 0
    kinds = {f.name: d["kind"] for d, f in zip(out, files, strict=False)}
    assert kinds["rock02b_norm.png"] == "relief"
    assert kinds["wickedstone5n.jpg"] == "normal"
    assert kinds["wickedstone5z.jpg"] == "grey"
    assert kinds["wickedstone5.jpg"] == "color"
    # the three verdicts of the text: a tiling texture, a photo crop whose border is a little sharper
    # than its inside (2.2), and one that derive warns of (4.9)
    r = mrtool("info", FIXTURES / "redeclipse_wicked_wickedstone5" / "wickedstone5.jpg",
               FIXTURES / "skimage" / "gravel.png", FIXTURES / "skimage" / "brick.png")
    verdicts = [line.split()[1] for line in r.stdout.splitlines() if line.strip().startswith("tiles:")]
    assert verdicts == ["yes", "roughly", "no"], r.stdout
    assert "mrtool make-tileable makes it tile" in r.stdout


def test_info_on_several_files_passes_over_a_bad_one_and_fails_at_the_end(mrtool, tmp_path):
    """`mrtool info textures/*` with one damaged file describes the others (like `file`), names the
    bad one where it stands and exits 1 with a count; --json prints one document all the same, the
    bad file's entry its path and error (it printed nothing at all: a script lost the good files)."""
    good = [FIXTURES / "skimage" / "gravel.png", FIXTURES / "skimage" / "brick.png"]
    bad = tmp_path / "bad.png"
    bad.write_text("not a png")
    r = mrtool("info", good[0], bad, good[1])
    assert r.returncode == 1
    described = [line.split(":")[0] for line in r.stdout.splitlines() if not line.startswith(" ")]
    assert described == [str(good[0]), str(good[1])]
    errors = r.stderr.strip().splitlines()
    assert errors[0].startswith(f"mrtool: error: {bad}: not a readable image")
    assert errors[-1] == f"mrtool: error: 1 of 3 files could not be described: {bad}"
    r = mrtool("info", "--json", good[0], bad)
    assert r.returncode == 1
    first, second = json.loads(r.stdout)
    assert first["path"] == str(good[0]) and first["width"] == 256 and "error" not in first
    assert second["path"] == str(bad) and second["error"].startswith(f"{bad}: not a readable image")
    assert r.stderr.strip() == f"mrtool: error: 1 of 2 files could not be described: {bad}"
    r = mrtool("info", "--json", bad)   # one file: its own error, and its entry
    assert r.returncode == 1 and json.loads(r.stdout)[0]["path"] == str(bad)
    assert r.stderr.startswith(f"mrtool: error: {bad}: not a readable image")


def test_info_against_describes_a_file_it_cannot_compare(mrtool, tmp_path):
    """`info d.png n.png --against h.png` where d.png is no normal map printed nothing for d.png and
    said it "could not be described"; it is described, and the comparison's own error is named."""
    depth = tmp_path / "d.png"
    assert mrtool("synth", "pits", "--size", "32", "-o", depth).returncode == 0
    normal = tmp_path / "n.png"
    assert mrtool("normals", depth, "-o", normal, "--depth-scale", "0.05").returncode == 0
    r = mrtool("info", depth, normal, "--against", depth)
    assert r.returncode == 1
    assert f"{depth}: 32x32" in r.stdout and "against" in r.stdout   # both described, n.png compared
    errors = r.stderr.strip().splitlines()
    assert len(errors) == 2 and str(depth) in errors[0]
    assert errors[-1] == f"mrtool: error: 1 of 2 could not be compared with {depth}: {depth}"
    r = mrtool("info", "--json", depth, "--against", depth)
    (d,) = json.loads(r.stdout)
    assert r.returncode == 1 and d["width"] == 32 and d["against_error"] and "against" not in d
    assert r.stderr.strip() == f"mrtool: error: {d['against_error']}"


def test_info_text_mentions_metadata(mrtool, tmp_path):
    assert mrtool("synth", "pits", "--size", "32", "-o", tmp_path / "p.tif").returncode == 0
    r = mrtool("info", tmp_path / "p.tif")
    assert r.returncode == 0
    assert "mrtool:kind = depth" in r.stdout and '"synth": "pits"' in r.stdout and "32x32" in r.stdout


def _odd_files(folder):
    """Files that exercise every statistics path: 8/16-bit, half/float, 1-4 channels, NaN and Inf,
    flat bands (zero jumps), non-square, 2 texels wide, a data window away from the origin."""
    rng = np.random.default_rng(3)
    io.write_image(folder / "d16.png", synth.synth("noise", 48), bits="16", metadata={"kind": "depth", "depth_scale": 0.1})
    io.write_image(folder / "y8.png", rng.random((20, 33), np.float32), bits="8")
    n = maps.normals_from_depth(synth.synth("bricks", 40), 0.1)
    io.write_image(folder / "relief.png", maps.pack_relief(n, np.ones((40, 40)), synth.synth("bricks", 40)), bits="16",
                   metadata={"kind": "relief", "depth_scale": 0.05})
    io.write_image(folder / "n8.png", maps.encode_normal(n), bits="8")
    io.write_image(folder / "ya.png", rng.random((9, 2, 2), np.float32), bits="16")
    bad = rng.standard_normal((17, 13, 3)).astype(np.float32) * 100
    bad[3, 4, 0], bad[5, 0, 2], bad[16, 12, 1], bad[0, 0, 0] = np.nan, np.inf, -np.inf, np.nan
    io.write_image(folder / "bad.exr", bad, bits="float")
    io.write_image(folder / "h.exr", rng.random((8, 8, 4), np.float32), bits="half")
    io.write_image(folder / "f.tif", rng.random((11, 7), np.float32) - 0.5, bits="float")
    # an EXR whose data window does not start at (0, 0)
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(7, 9, 2, oiio.FLOAT)
    spec.x, spec.y = 5, -3
    out = oiio.ImageOutput.create(str(folder / "offset.exr"))
    assert out.open(str(folder / "offset.exr"), spec) and out.write_image(rng.random((9, 7, 2), np.float32))
    out.close()
    return sorted(folder.iterdir())


def test_openimageio_statistics_match_numpy(tmp_path):
    """`mrtool info` reads files as io.ImageStats (OpenImageIO's ImageBufAlgo, no numpy): the same
    description as the numpy reference (inspect.ArrayStats) of the same file. Counts, min, max,
    levels and the guessed kind exactly; means to float64 rounding; seam jumps to float32 rounding
    (OpenImageIO subtracts in float32, numpy in float64)."""
    files = _odd_files(tmp_path) + sorted(p for p in FIXTURES.rglob("*") if p.suffix in (".png", ".jpg"))
    for f in files:
        fast = inspect.describe(io.read_image_stats(f))
        ref = inspect.describe(io.read_image(f))
        seam_f, seam_r = fast.pop("seam"), ref.pop("seam")
        stats_f, stats_r = fast.pop("stats"), ref.pop("stats")
        assert fast == ref, f.name
        assert seam_f["tiles"] == seam_r["tiles"], f.name
        for key in ("horizontal", "vertical", "score"):
            assert seam_f[key] == pytest.approx(seam_r[key], rel=1e-6, abs=1e-12), (f.name, key)
        for a, b in zip(stats_f, stats_r, strict=True):
            mean_a, mean_b = a.pop("mean"), b.pop("mean")
            assert a == pytest.approx(b, nan_ok=True), f.name
            assert mean_a == pytest.approx(mean_b, rel=1e-12, nan_ok=True), f.name


@pytest.mark.parametrize("block", [1, 7, 1 << 20])
def test_openimageio_jumps_in_blocks_equal_the_whole(tmp_path, monkeypatch, block):
    # the jumps are summed a block of lines at a time (an 8192 relief's info held three float
    # copies of it); any block size gives the mean of the whole
    rng = np.random.default_rng(5)
    px = rng.random((23, 17, 3)).astype(np.float32)
    io.write_image(tmp_path / "r.exr", px, bits="float")
    monkeypatch.setattr(io, "STATS_BLOCK_VALUES", block)
    st = io.read_image_stats(tmp_path / "r.exr")
    for axis, n in ((0, 23), (1, 17)):
        want = np.abs(np.diff(px.astype(np.float64), axis=axis)).mean()
        assert st.mean_abs_diff(axis, 0, 1, n - 1) == pytest.approx(want, rel=1e-6)


def test_openimageio_jumps_and_levels_hand_worked(tmp_path):
    """Jumps and levels on a 3x4 16-bit map worked by hand."""
    levels = np.array([[0, 10, 20, 30], [5, 10, 65535, 30], [0, 0, 0, 1]], np.float64)
    io.write_image(tmp_path / "h.png", (levels / 65535).astype(np.float32), bits="16")
    st = io.read_image_stats(tmp_path / "h.png")
    # rows 0 and 2: |0-0| + |10-0| + |20-0| + |30-1| = 59 levels over 4 texels
    assert st.mean_abs_diff(0, 0, 2) == pytest.approx(59 / 4 / 65535, rel=1e-6)
    # columns 0 and 1, all rows: |0-10| + |5-10| + |0-0| = 15 over 3
    assert st.mean_abs_diff(1, 0, 1) == pytest.approx(15 / 3 / 65535, rel=1e-6)
    assert st.levels_used(0, 65535) == len(np.unique(levels))
    s = st.channel_stats()[0]
    assert (s["min"], s["max"], s["nan"], s["inf"]) == (0.0, 1.0, 0, 0)
    assert s["mean"] == pytest.approx(levels.mean() / 65535, rel=1e-7)


def test_info_colour_space_of_data_maps(mrtool, tmp_path):
    """A 16-bit data map mrtool wrote has no colour space (OpenImageIO reads any untagged PNG as
    sRGB); a colour image keeps the name OpenImageIO reports."""
    assert mrtool("synth", "noise", "--size", "16", "-o", tmp_path / "d.png").returncode == 0
    r = mrtool("info", tmp_path / "d.png")
    assert r.returncode == 0 and "colour space (none)" in r.stdout and "srgb" not in r.stdout
    assert json.loads(mrtool("info", "--json", tmp_path / "d.png").stdout)[0]["colorspace"] == ""
    io.write_image(tmp_path / "c.png", np.zeros((4, 4, 3), np.float32), bits="8", metadata={"kind": "color"},
                   colorspace=io.SRGB)
    assert json.loads(mrtool("info", "--json", tmp_path / "c.png").stdout)[0]["colorspace"] == io.SRGB
    photo = FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_cc.jpg"
    assert json.loads(mrtool("info", "--json", photo).stdout)[0]["colorspace"] == io.read_image(photo).colorspace != ""


def test_info_describes_a_file_whose_mrtool_metadata_is_damaged_and_says_so(mrtool, tmp_path):
    # A hand-edited file (depth_scale -5, params that are not JSON): every computing command refuses
    # it, naming the key; info, the tool for looking at it, used to refuse it too and show nothing.
    import OpenImageIO as oiio

    files = {}
    for name, key, value in (("neg.png", "mrtool:depth_scale", "-5"), ("params.png", "mrtool:params", "{not")):
        path = str(tmp_path / name)
        spec = oiio.ImageSpec(8, 8, 1, "uint8")
        spec.attribute("mrtool:kind", "depth")
        spec.attribute(key, value)
        out = oiio.ImageOutput.create(path)
        out.open(path, spec)
        out.write_image(np.full((8, 8, 1), 100, np.uint8))
        out.close()
        files[name] = path
    r = mrtool("info", files["params.png"])
    assert r.returncode == 1
    assert r.stdout.startswith(f"{files['params.png']}: 8x8, 1 channel (Y), uint8")
    assert ("  mrtool metadata: damaged (mrtool:params is not JSON); the commands that compute refuse "
            "this file") in r.stdout
    assert r.stderr.strip() == f"mrtool: error: {files['params.png']}: mrtool:params is not JSON"
    good = FIXTURES / "skimage" / "gravel.png"
    r = mrtool("info", files["neg.png"], good)
    assert r.returncode == 1 and f"{good}: " in r.stdout
    assert "mrtool metadata: damaged (mrtool:depth_scale -5.0: must be a finite number > 0" in r.stdout
    assert r.stderr.strip().endswith(f"1 of 2 hold damaged mrtool metadata: {files['neg.png']}")
    r = mrtool("info", "--json", files["neg.png"])
    assert r.returncode == 1
    (d,) = json.loads(r.stdout)
    assert d["metadata"] == {} and "mrtool:depth_scale -5.0" in d["metadata_problem"]
    r = mrtool("bake-ao", files["neg.png"], "-o", tmp_path / "ao.png", "--depth-scale", "0.05")
    assert_clean_error(r, 1, "neg.png: mrtool:depth_scale -5.0: must be")


def test_info_says_its_seam_verdict_says_little_of_a_file_with_nan(mrtool, tmp_path):
    # a flat map with NaN: the NaN texels, read as 0, made it "roughly" tile, as if a fact
    px = np.full((16, 16), 0.5, np.float32)
    px[3, 0] = px[9, 15] = np.nan
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(oiio.ImageSpec(16, 16, 1, oiio.FLOAT))
    buf.set_pixels(oiio.ROI(), px[:, :, None])
    buf.write(str(tmp_path / "nan.exr"))
    r = mrtool("info", tmp_path / "nan.exr")
    assert r.returncode == 0 and "NaN: 2" in r.stdout
    assert "NaN and Inf counted as 0 in the score: it says little about this file" in r.stdout
    assert "border jumps more than the inside" not in r.stdout


def test_the_make_tileable_advice_names_an_output_mrtool_can_write_and_a_file_a_shell_takes(mrtool, tmp_path):
    m = inspect.make_tileable_command
    assert m("d.exr") == "`mrtool make-tileable d.exr -o d_tiled.exr`"
    assert m("wall.jpg", "color") == "`mrtool make-tileable wall.jpg -o wall_tiled.png --kind color`"
    assert m("a.hdr") == "`mrtool make-tileable a.hdr -o a_tiled.exr`"   # read, not written: EXR
    assert m("-crop.png") == "`mrtool make-tileable ./-crop.png -o ./-crop_tiled.png`"
    # a TGA (read, not written) that does not tile: derive's advice runs as given
    import re
    import shlex

    import OpenImageIO as oiio
    ramp = np.repeat(np.linspace(0.1, 0.9, 48, dtype=np.float32)[None, :, None], 32, 0)
    photo = np.clip(np.repeat(ramp, 3, axis=2) + np.random.default_rng(1).normal(0, 0.03, (32, 48, 3)), 0, 1)
    buf = oiio.ImageBuf(oiio.ImageSpec(48, 32, 3, oiio.UINT8))
    buf.set_pixels(oiio.ROI(), (photo * 255 + 0.5).astype(np.uint8))
    assert buf.write(str(tmp_path / "-crop.tga"))
    r = mrtool("derive", "--depth", "d.png", "--", "-crop.tga", cwd=tmp_path)
    command = shlex.split(re.search(r"`(mrtool make-tileable [^`]+)`", r.stderr)[1])
    assert command[-2:] == ["-o", "./-crop_tiled.png"]
    assert mrtool(*command[1:], cwd=tmp_path).returncode == 0
