"""mrtool.io: round trips, the alpha trap, metadata, odd inputs, determinism, atomic writes."""

from __future__ import annotations

import errno
import os
import re
import signal
import subprocess
import time
import warnings
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from mrtool import io, maps
from mrtool.errors import InputError, MrtoolWarning, OutputError, UsageError
from tests.conftest import FIXTURES

from .conftest import write_dds_rgba, write_palette_png

WRITABLE = [(".png", "8"), (".png", "16"), (".tif", "8"), (".tif", "16"), (".tif", "float"),
            (".exr", "half"), (".exr", "float")]


def _ramp(h=37, w=53, c=4, seed=1):
    rng = np.random.default_rng(seed)
    return rng.random((h, w, c)).astype(np.float32)


@pytest.mark.parametrize("ext,bits", WRITABLE)
@pytest.mark.parametrize("nch", [1, 2, 3, 4])
def test_round_trip_every_format_and_depth(tmp_path, ext, bits, nch):
    data = _ramp(c=nch)
    path = tmp_path / f"x{ext}"
    io.write_image(path, data, bits=bits)
    img = io.read_image(path)
    assert img.pixels.shape == data.shape
    assert img.pixels.dtype == np.float32
    assert img.pixel_type == {"8": "uint8", "16": "uint16", "half": "half", "float": "float"}[bits]
    if bits == "8":
        assert np.max(np.abs(img.pixels - data)) <= 0.5 / 255 + 1e-7
    elif bits == "16":
        # exact: what we read back is exactly the nearest 16-bit code of what we wrote
        expected = np.rint(data.astype(np.float64) * 65535)
        got = img.pixels.astype(np.float64) * 65535
        assert np.max(np.abs(got - expected)) < 0.01
    elif bits == "half":
        assert np.array_equal(img.pixels, data.astype(np.float16).astype(np.float32))
    else:
        assert np.array_equal(img.pixels, data)


def test_sixteen_bit_codes_are_exact(tmp_path):
    codes = np.arange(0, 65536, 7, dtype=np.float64)[:4096].reshape(64, 64)
    io.write_image(tmp_path / "c.png", (codes / 65535).astype(np.float32), bits="16")
    back = io.read_image(tmp_path / "c.png").pixels[:, :, 0].astype(np.float64) * 65535
    assert np.array_equal(np.rint(back), codes)
    assert np.max(np.abs(back - codes)) < 0.01


@pytest.mark.parametrize("ext", [".png", ".tif"])
def test_premultiplied_alpha_trap(tmp_path, ext):
    rgba = np.array([[[255, 128, 0, 128]]], dtype=np.float32) / 255
    path = tmp_path / f"a{ext}"
    io.write_image(path, rgba, bits="8")
    back = np.rint(io.read_image(path).pixels * 255)
    assert back.tolist() == [[[255, 128, 0, 128]]]


def test_alpha_unassociated_on_read_of_foreign_png(tmp_path):
    # A PNG written by another tool (plain OIIO without our settings still stores raw bytes for PNG).
    path = tmp_path / "foreign.png"
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(1, 1, 4, oiio.UINT8)
    spec.attribute("oiio:UnassociatedAlpha", 1)
    assert out.open(str(path), spec)
    assert out.write_image(np.array([[[200, 100, 50, 10]]], dtype=np.uint8))
    out.close()
    assert np.rint(io.read_image(path).pixels * 255).tolist() == [[[200, 100, 50, 10]]]


def test_2d_3d_and_pathlib(tmp_path):
    a = _ramp(c=1)[:, :, 0]
    io.write_image(tmp_path / "two.png", a, bits="16")
    io.write_image(str(tmp_path / "three.png"), a[:, :, None], bits="16")
    p2 = io.read_image(tmp_path / "two.png").pixels
    p3 = io.read_image(Path(tmp_path / "three.png")).pixels
    assert p2.shape == (37, 53, 1)
    assert np.array_equal(p2, p3)
    assert np.max(np.abs(p2[:, :, 0] - a)) <= 0.5 / 65535 + 1e-7
    # not transposed or scrambled: a row ramp stays a row ramp
    ramp = np.tile(np.linspace(0, 1, 53, dtype=np.float32), (37, 1))
    io.write_image(tmp_path / "ramp.tif", ramp, bits="float")
    assert np.array_equal(io.read_image(tmp_path / "ramp.tif").pixels[:, :, 0], ramp)


@pytest.mark.parametrize("ext,bits", [(".png", "16"), (".tif", "16"), (".exr", "float"), (".jpg", "8")])
def test_metadata_round_trip(tmp_path, ext, bits):
    meta = {"kind": "relief", "depth_scale": 0.0731, "normal_convention": "directx",
            "params": {"directions": 50, "layers": [{"path": "a.png", "wn": 0.3}], "name": "ünï"}}
    path = tmp_path / f"m{ext}"
    io.write_image(path, _ramp(c=3 if ext == ".jpg" else 4), bits=bits, metadata=meta)
    got = io.read_image(path).metadata
    assert got["kind"] == "relief"
    assert got["depth_scale"] == pytest.approx(0.0731, abs=0, rel=1e-7)
    assert got["normal_convention"] == "directx"
    assert got["params"] == meta["params"]
    assert got["version"] == __import__("mrtool").__version__


def test_exr_named_channels(tmp_path):
    data = _ramp(c=4)
    io.write_image(tmp_path / "aov.exr", data, bits="float", channels=("u", "v", "depth", "hit"))
    img = io.read_image(tmp_path / "aov.exr")
    assert set(img.channels) == {"u", "v", "depth", "hit"}
    for i, name in enumerate(("u", "v", "depth", "hit")):
        assert np.array_equal(img.channel(name), data[:, :, i])
    with pytest.raises(InputError, match="no channel 'w'"):
        img.channel("w")


@pytest.mark.parametrize("ext,bits", WRITABLE)
def test_bytes_are_deterministic(tmp_path, ext, bits):
    data = _ramp(c=4)
    meta = {"kind": "relief", "depth_scale": 0.05, "params": {"b": 1, "a": 2}}
    io.write_image(tmp_path / f"a{ext}", data, bits=bits, metadata=meta)
    time.sleep(1.1)  # a timestamp would differ now
    io.write_image(tmp_path / f"b{ext}", data, bits=bits, metadata=dict(reversed(list(meta.items()))))
    assert (tmp_path / f"a{ext}").read_bytes() == (tmp_path / f"b{ext}").read_bytes()


def test_reads_foreign_formats(tmp_path):
    # smooth content, so JPEG's chroma subsampling and DCT stay within a few steps
    yy, xx = np.mgrid[0:8, 0:8]
    rgb = np.stack([xx * 30 + 10, yy * 30 + 10, np.full((8, 8), 128)], axis=-1).astype(np.float64)
    # JPEG, TGA, HDR, float TIFF and half EXR written by plain OpenImageIO
    for ext, fmt in ((".jpg", oiio.UINT8), (".tga", oiio.UINT8), (".hdr", oiio.FLOAT), (".tif", oiio.FLOAT), (".exr", oiio.HALF)):
        path = str(tmp_path / f"f{ext}")
        out = oiio.ImageOutput.create(path)
        spec = oiio.ImageSpec(8, 8, 3, fmt)
        assert out.open(path, spec)
        pix = rgb.astype(np.uint8) if fmt == oiio.UINT8 else (rgb / 255).astype(np.float16 if fmt == oiio.HALF else np.float32)
        assert out.write_image(pix)
        out.close()
        img = io.read_image(path)
        assert img.pixels.shape == (8, 8, 3)
        tol = 0.08 if ext == ".jpg" else (0.01 if ext == ".hdr" else 1e-3)
        assert np.max(np.abs(img.pixels - rgb / 255)) < tol, ext
    assert io.read_image(tmp_path / "f.exr").pixel_type == "half"
    assert io.read_image(tmp_path / "f.tif").pixel_type == "float"


def _write_oriented(path, pix, orientation):
    """An 8-bit file written by plain OpenImageIO with an EXIF/TIFF orientation tag (None: none)."""
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(pix.shape[1], pix.shape[0], pix.shape[2], oiio.UINT8)
    if orientation is not None:
        spec.attribute("Orientation", orientation)
    assert out.open(str(path), spec)
    assert out.write_image(pix)
    out.close()


@pytest.mark.parametrize("ext", [".jpg", ".tif"])
def test_orientation_is_reported_and_never_applied(tmp_path, ext):
    # a 4 x 6 picture whose left half is light: rotating it would move the light half to the top
    pix = np.zeros((4, 6, 3), np.uint8)
    pix[:, :3] = 220
    pix[:, 3:] = 30
    _write_oriented(tmp_path / f"plain{ext}", pix, None)
    _write_oriented(tmp_path / f"turned{ext}", pix, 6)
    plain = io.read_image(tmp_path / f"plain{ext}")
    assert plain.orientation == 1
    with pytest.warns(MrtoolWarning) as caught:
        turned = io.read_image(tmp_path / f"turned{ext}")
    assert turned.orientation == 6
    message = str(caught[0].message)
    assert f"turned{ext}" in message and "orientation 6" in message and "rotated 90 degrees clockwise" in message
    # the pixels as stored, not rotated
    assert turned.pixels.shape == (4, 6, 3)
    np.testing.assert_array_equal(turned.pixels, plain.pixels)
    assert turned.pixels[0, 0, 0] > 0.5 > turned.pixels[0, 5, 0]
    # info's reader sees the tag too, and issues no warning (info shows it itself)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert io.read_image_stats(tmp_path / f"turned{ext}").orientation == 6
        assert io.read_image_stats(tmp_path / f"plain{ext}").orientation == 1


@pytest.mark.parametrize("value, expected", [(None, 1), (0, 1), (9, 1), (-3, 1), (3, 3), (8, 8)])
def test_orientation_out_of_range_counts_as_stored(value, expected):
    # libtiff and libjpeg drop a tag outside 1-8 when writing, so the header is made here
    spec = oiio.ImageSpec(2, 2, 3, oiio.UINT8)
    if value is not None:
        spec.attribute("Orientation", value)
    assert io._orientation(spec) == expected


def test_every_orientation_has_a_description():
    assert sorted(io.ORIENTATIONS) == list(range(1, 9))
    assert io.ORIENTATIONS[1] == "as stored"


def test_reads_palette_and_grey_png(tmp_path):
    palette = np.array([[0, 0, 0], [255, 0, 0], [0, 255, 0], [10, 20, 30]])
    idx = np.array([[0, 1], [2, 3]])
    write_palette_png(tmp_path / "pal.png", idx, palette)
    img = io.read_image(tmp_path / "pal.png")
    assert img.pixels.shape == (2, 2, 3)
    assert np.rint(img.pixels * 255).astype(int).tolist() == palette[idx].tolist()
    io.write_image(tmp_path / "grey.png", np.full((3, 4), 0.5, np.float32), bits="8")
    g = io.read_image(tmp_path / "grey.png")
    assert g.channels == ("Y",) and g.pixels.shape == (3, 4, 1)


def test_reads_dds(tmp_path):
    rgba = np.arange(4 * 4 * 4, dtype=np.uint8).reshape(4, 4, 4) * 3
    write_dds_rgba(tmp_path / "t.dds", rgba)
    img = io.read_image(tmp_path / "t.dds")
    assert img.pixels.shape == (4, 4, 4)
    assert np.rint(img.pixels * 255).astype(int).tolist() == rgba.astype(int).tolist()


@pytest.mark.parametrize("make,needle", [
    (lambda p: None, "no such file"),
    (lambda p: p.mkdir(), "is a directory"),
    (lambda p: p.write_bytes(b""), "empty file"),
    (lambda p: p.write_text("hello, I am not a PNG\n"), "not a readable image"),
    # a named pipe would block the read until someone writes to it: refused before opening
    (lambda p: os.mkfifo(p), "not a regular file"),
])
def test_bad_inputs_raise_input_error(tmp_path, make, needle):
    path = tmp_path / "bad.png"
    make(path)
    with pytest.raises(InputError, match=needle) as exc:
        io.read_image(path)
    assert str(path) in str(exc.value)


_TRI = "v -1 -1 0\nv 1 -1 0\nv 1 1 0\n"


@pytest.mark.parametrize("text,needle", [
    ("", "empty file"),
    ("garbage\n", "holds no triangles"),
    (_TRI + "vt 0 0\nvt 1 0\nvt nan 1\nf 1/1 2/2 3/3\n", r"texture coordinates \('vt'\) hold NaN/Inf"),
    ("v nan 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n", "vertex positions hold NaN/Inf"),
    (_TRI + "vt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 9/3\n", "a face names a vertex the file does not have"),
    # a texture index out of range, and UVs on some faces only: not "no texture coordinates"
    (_TRI + "vt 0 0\nf 1/1 2/5 3/1\n", "'vt' texture coordinates do not cover its faces"),
    (_TRI + "v 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\nf 1 3 4\n", "do not cover its faces"),
    ("v 1e39 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 1 1\nf 1/1 2/2 3/3\n", "within 1e\\+15"),
    # view wrote a page that showed nothing, without a word
    ("v 0 0 0\nv 0 0 0\nv 0 0 0\nvt 0 0\nvt 1 0\nvt 1 1\nf 1/1 2/2 3/3\n", "no area.*nothing to draw"),
    ("v 0 0 0\nv 1 1 1\nv 2 2 2\nvt 0 0\nvt 1 0\nvt 1 1\nf 1/1 2/2 3/3\n", "one point or line"),
])
def test_bad_obj_meshes_raise_input_error(tmp_path, text, needle):
    # before: NaN texture coordinates reached the renderer, and the error named the output image
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(InputError, match=needle) as exc:
        io.read_obj_mesh(path)
    assert str(path) in str(exc.value)


def test_obj_meshes_that_are_not_utf8_or_not_files(tmp_path):
    # a Latin-1 comment: trimesh decodes it with charset-normalizer (once a missing module, named
    # as if the file were broken)
    path = tmp_path / "latin1.obj"
    path.write_bytes(b"v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\n# caf\xe9\nf 1/1 2/2 3/3\n")
    mesh = io.read_obj_mesh(path)
    assert mesh["triangles"].shape == (1, 3) and mesh["uv"].shape == (3, 2)
    (tmp_path / "dir.obj").mkdir()
    with pytest.raises(InputError, match="dir.obj: is a directory, not an OBJ mesh"):
        io.read_obj_mesh(tmp_path / "dir.obj")


@pytest.mark.parametrize("value, needle", [
    ("abc", "mrtool:depth_scale is 'abc', not a number"),
    ("nan", "mrtool:depth_scale nan: must be a finite number > 0"),
    ("0", "mrtool:depth_scale 0.0: must be a finite number > 0"),
    ("-5", "mrtool:depth_scale -5.0: must be"),
    ("1e300", "mrtool:depth_scale 1e+300: must be"),
])
def test_a_recorded_depth_scale_follows_the_one_rule_when_read(tmp_path, value, needle):
    # before: 0, -5 and nan were read as they stood, and each command blamed its own option for them
    # ("--scale 2 gives the new depth scale nan x K") or took 0 for "none recorded"
    import OpenImageIO as oiio

    path = str(tmp_path / "hand_edited.png")
    spec = oiio.ImageSpec(4, 4, 1, "uint8")
    spec.attribute("mrtool:kind", "depth")
    spec.attribute("mrtool:depth_scale", value)
    out = oiio.ImageOutput.create(path)
    out.open(path, spec)
    out.write_image(np.zeros((4, 4, 1), np.uint8))
    out.close()
    for read in (io.read_image, io.read_image_stats):
        with pytest.raises(InputError, match=re.escape(f"{path}: {needle}")):
            read(path)


def test_a_recorded_normal_convention_is_one_of_the_two(tmp_path):
    import OpenImageIO as oiio

    path = str(tmp_path / "n.png")
    spec = oiio.ImageSpec(4, 4, 3, "uint8")
    spec.attribute("mrtool:kind", "normal")
    spec.attribute("mrtool:normal_convention", "sideways")
    out = oiio.ImageOutput.create(path)
    out.open(path, spec)
    out.write_image(np.full((4, 4, 3), 128, np.uint8))
    out.close()
    with pytest.raises(InputError, match=re.escape(f"{path}: mrtool:normal_convention is 'sideways'; it is one "
                                                   "of opengl, directx")):
        io.read_image(path)
    assert io.NORMAL_CONVENTIONS == maps.CONVENTIONS == (maps.OPENGL, maps.DIRECTX)


def test_a_link_to_nothing_says_so(tmp_path):
    (tmp_path / "a.png").symlink_to("b.png")
    (tmp_path / "b.png").symlink_to("a.png")
    (tmp_path / "d.png").symlink_to("gone.png")
    for name, target in (("a.png", "b.png"), ("d.png", "gone.png")):
        with pytest.raises(InputError, match=re.escape(f"{name}: a symbolic link to nothing (its target "
                                                       f"'{target}' is missing, or the links loop)")):
            io.read_image(tmp_path / name)


def test_truncated_png(tmp_path):
    io.write_image(tmp_path / "full.png", _ramp(64, 64, 3), bits="8")
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated or corrupt"):
        io.read_image(tmp_path / "cut.png")


def test_bits_rules(tmp_path):
    like8 = io.Image(np.zeros((1, 1, 1), np.float32), ("Y",), "uint8", "")
    likef = io.Image(np.zeros((1, 1, 1), np.float32), ("Y",), "float", "")
    assert io.resolve_bits(None, like8, "a.png") == "8"
    assert io.resolve_bits(None, likef, "a.png") == "16"
    assert io.resolve_bits(None, like8, "a.exr") == "half"
    assert io.resolve_bits(None, likef, "a.tif") == "float"
    assert io.resolve_bits("16", likef, "a.tif") == "16"
    with pytest.raises(UsageError, match="--bits float.*PNG"):
        io.resolve_bits("float", like8, "a.png")
    with pytest.raises(UsageError, match="cannot write '.bmp'"):
        io.resolve_bits(None, like8, "a.bmp")
    with pytest.raises(OutputError, match="cannot hold"):
        io.write_image(tmp_path / "x.exr", np.zeros((2, 2)), bits="8")


def test_half_overflow_and_nan_refused(tmp_path):
    with pytest.raises(OutputError, match="half"):
        io.write_image(tmp_path / "x.exr", np.full((2, 2), 1e6, np.float32), bits="half")
    with pytest.raises(OutputError, match="NaN"):
        io.write_image(tmp_path / "x.png", np.full((2, 2), np.nan, np.float32), bits="8")
    assert not list(tmp_path.iterdir())  # nothing written, no temporary left


def test_check_finite_names_count_and_position():
    a = np.zeros((4, 5), np.float32)
    a[2, 3] = np.nan
    a[3, 0] = np.inf
    with pytest.raises(InputError, match=r"f\.exr: holds 2 NaN/Inf values, first at row 2, column 3"):
        io.check_finite(a, "f.exr")
    io.check_finite(np.zeros((2, 2)), "ok")


def test_output_folder_errors(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        io.write_image(tmp_path / "nope" / "x.png", np.zeros((2, 2)), bits="8")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):  # running as root: permissions do not bind, use a file as folder
            blocker = tmp_path / "file"
            blocker.write_text("x")
            with pytest.raises(OutputError):
                io.write_image(blocker / "x.png", np.zeros((2, 2)), bits="8")
        else:
            with pytest.raises(OutputError, match="not writable"):
                io.write_image(ro / "x.png", np.zeros((2, 2)), bits="8")
    finally:
        ro.chmod(0o755)


_CUT_SHORT = """
import resource, signal, sys
import numpy as np
from mrtool import io
from mrtool.errors import OutputError
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # writes past the limit fail with EFBIG instead
resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, 60_000))
noise = np.random.default_rng(1).random((400, 400, 3)).astype(np.float32)
try:
    io.write_image(sys.argv[1], noise, bits="16" if sys.argv[1].endswith(".png") else "float")
except OutputError as exc:
    print(exc)
    sys.exit(1)
"""


@pytest.mark.parametrize("ext", ["png", "tif", "exr"])
def test_a_write_cut_short_fails_and_keeps_the_old_file(tmp_path, ext):
    # A real short write, without root: a file-size limit (RLIMIT_FSIZE) under the 960 kB image.
    # OpenImageIO's PNG writer said nothing and left a truncated PNG, which replaced the old file
    # (found on a full tmpfs: `bake-ao ... -o full/ao.png` printed "wrote", exit 0).
    import subprocess
    import sys

    out = tmp_path / f"o.{ext}"
    out.write_bytes(b"the old output")
    r = subprocess.run([sys.executable, "-c", _CUT_SHORT, str(out)], capture_output=True, text=True)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert str(out) in r.stdout and "Traceback" not in r.stderr
    assert out.read_bytes() == b"the old output"
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]   # no temporary file left


def test_a_full_disk_is_named_as_such(tmp_path, monkeypatch):
    monkeypatch.setattr(io, "_free_bytes", lambda folder: 1000)
    # a JPEG is refused before libjpeg could end the process on its failed write
    with pytest.raises(OutputError, match=r"o\.jpg: the disk that holds .* is full \(0\.0 MiB free"):
        io.write_image(tmp_path / "o.jpg", np.zeros((8, 8)), bits="8")
    # a writer's failure on a nearly full disk is worded as a full disk, whatever the writer said
    monkeypatch.setattr(io, "_write_oiio", lambda tmp, *a: open(tmp, "wb").write(b"\x89PNG half"))
    with pytest.raises(OutputError, match=r"o\.png: the disk that holds .* is full"):
        io.write_image(tmp_path / "o.png", np.zeros((8, 8)), bits="8")
    def no_space(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr("builtins.open", no_space)
    with pytest.raises(OutputError, match=r"p\.html: the disk that holds .* is full"):
        io.write_text(tmp_path / "p.html", "<p>")
    monkeypatch.undo()
    assert sorted(os.listdir(tmp_path)) == []


def _writer_failing_on(target):
    """io's image writer, failing as on a full disk for the file ``target`` only."""
    real = io._write_oiio

    def write(tmp, path, *rest):
        if path == str(target):
            raise OutputError(f"{path}: write failed (no space left)")
        real(tmp, path, *rest)
    return write


def test_an_output_group_replaces_all_its_files_or_none(tmp_path, monkeypatch):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    a.write_bytes(b"old a")
    b.write_bytes(b"old b")
    with io.output_group():
        io.write_image(a, np.zeros((4, 4)), bits="8")
        assert a.read_bytes() == b"old a"        # written, not yet in place
        io.write_image(b, np.ones((4, 4)), bits="8")
    assert io.read_image(a).pixels.max() == 0 and io.read_image(b).pixels.min() == 1
    a.write_bytes(b"old a")
    b.write_bytes(b"old b")
    monkeypatch.setattr(io, "_write_oiio", _writer_failing_on(b))
    with pytest.raises(OutputError, match="b.png: write failed"), io.output_group():
        io.write_image(a, np.zeros((4, 4)), bits="8")
        io.write_image(b, np.ones((4, 4)), bits="8")
    assert a.read_bytes() == b"old a" and b.read_bytes() == b"old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png"]   # no temporary file left


def test_a_rename_that_fails_undoes_the_groups_other_renames(tmp_path, monkeypatch):
    # an output that cannot be replaced (another user's file in a sticky folder, chattr +i): before,
    # an internal error (PermissionError) after the earlier outputs of the group had replaced theirs
    a, b, c = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "c.png"
    a.write_bytes(b"old a")
    b.write_bytes(b"old b")
    os.utime(a, (946684800, 946684800))   # an old output: its link's mtime is old too, its ctime is not
    real = os.replace

    def replace(src, dst):
        if str(dst) == str(b) and ".mrtool-tmp" in str(src):
            raise PermissionError(errno.EPERM, "Operation not permitted")
        real(src, dst)
    monkeypatch.setattr(io.os, "replace", replace)
    with pytest.raises(OutputError, match=r"b.png: cannot replace it \(Operation not permitted\)"), io.output_group():
        io.write_image(a, np.zeros((4, 4)), bits="8")
        io.write_image(c, np.zeros((4, 4)), bits="8")   # new: removed again
        io.write_image(b, np.ones((4, 4)), bits="8")
    assert a.read_bytes() == b"old a" and b.read_bytes() == b"old b" and a.stat().st_mtime == 946684800
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png"]   # no temporary file or link left
    # alone (no group) the same failure is a clean OutputError too
    with pytest.raises(OutputError, match="b.png: cannot replace it"):
        io.write_image(b, np.ones((4, 4)), bits="8")
    assert b.read_bytes() == b"old b" and sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png"]


def test_without_hard_links_a_failed_group_names_what_it_could_not_put_back(tmp_path, monkeypatch):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    a.write_bytes(b"old a")
    b.write_bytes(b"old b")
    real = os.replace

    def replace(src, dst):
        if str(dst) == str(b) and ".mrtool-tmp" in str(src):
            raise PermissionError(errno.EPERM, "Operation not permitted")
        real(src, dst)

    def no_link(*_a, **_k):
        raise OSError(errno.EPERM, "Operation not permitted")
    monkeypatch.setattr(io.os, "replace", replace)
    monkeypatch.setattr(io.os, "link", no_link)
    with pytest.raises(OutputError, match=r"b.png: cannot replace it .*; .*a.png had been replaced already and "
                                          r"could not be put back"), io.output_group():
        io.write_image(a, np.zeros((4, 4)), bits="8")
        io.write_image(b, np.ones((4, 4)), bits="8")
    assert b.read_bytes() == b"old b" and sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png"]


def test_another_writers_link_to_an_old_output_is_not_taken_for_stale(tmp_path):
    # a live process's output group holds a hard link to the old output (its mtime is the old
    # file's): a concurrent write of the same output must not remove it as left over by a kill
    out = tmp_path / "o.png"
    out.write_bytes(b"old")
    os.utime(out, (946684800, 946684800))
    live = os.getppid()   # alive, and started long after the old file's mtime: by mtime the link looks stale
    prefix, _suffix = io.temp_prefix(out)
    keep = tmp_path / f"{prefix.replace(str(os.getpid()), str(live))}abcd1234{io.KEEP_MARK}.png"
    os.link(out, keep)
    assert io.remove_stale_temps(out) == [] and keep.exists()
    # once its writer is gone it is cleared like any temporary file
    gone = tmp_path / f"{prefix.replace(str(os.getpid()), '999999999')}abcd1234{io.KEEP_MARK}.png"
    os.link(out, gone)
    assert io.remove_stale_temps(out) == [gone.name] and not gone.exists() and out.read_bytes() == b"old"


def test_a_command_that_fails_on_its_last_output_leaves_the_earlier_ones_as_they_were(tmp_path, monkeypatch):
    # derive --depth d.png --normal n.png whose normal map cannot be written: before, d.png was the
    # new depth beside the old normal map
    from mrtool.tasks import derive as task

    d, n = tmp_path / "d.png", tmp_path / "n.png"
    d.write_bytes(b"old depth")
    n.write_bytes(b"old normal")
    monkeypatch.setattr(io, "_write_oiio", _writer_failing_on(n))
    with pytest.raises(OutputError, match="n.png"):
        task.derive(FIXTURES / "skimage" / "gravel.png", depth=d, normal=n)
    assert d.read_bytes() == b"old depth" and n.read_bytes() == b"old normal"
    monkeypatch.undo()
    task.derive(FIXTURES / "skimage" / "gravel.png", depth=d, normal=n)
    assert io.read_image(d).metadata["kind"] == "depth" and io.read_image(n).metadata["kind"] == "normal"


def _png_chunks(path) -> list[str]:
    """The chunk types of a PNG file, in order, read from its bytes (no image library)."""
    b = Path(path).read_bytes()
    assert b[:8] == b"\x89PNG\r\n\x1a\n"
    out, i = [], 8
    while i < len(b):
        n = int.from_bytes(b[i:i + 4], "big")
        out.append(b[i + 4:i + 8].decode("ascii"))
        i += 12 + n
    return out


COLOUR_CHUNKS = {"sRGB", "gAMA", "cHRM", "iCCP"}


@pytest.mark.parametrize("bits", ["8", "16"])
def test_data_maps_carry_no_colour_chunk_and_colour_images_do(tmp_path, bits):
    # A colour-managed importer decodes a PNG tagged sRGB to linear: a flat normal's 0.5 becomes
    # 0.214. OpenImageIO tags every PNG so unless told otherwise; data maps must not be.
    io.write_image(tmp_path / "d.png", np.full((4, 4), 0.5), bits=bits, metadata={"kind": "depth"})
    io.write_image(tmp_path / "n.png", np.full((4, 4, 3), 0.5), bits=bits)   # no kind: data
    io.write_image(tmp_path / "s.png", np.full((4, 4, 3), 0.5), bits=bits, metadata={"kind": "color"})
    io.write_image(tmp_path / "l.png", np.full((4, 4, 3), 0.5), bits=bits, colorspace=io.LINEAR)
    assert not COLOUR_CHUNKS & set(_png_chunks(tmp_path / "d.png"))
    assert not COLOUR_CHUNKS & set(_png_chunks(tmp_path / "n.png"))
    assert "sRGB" in _png_chunks(tmp_path / "s.png")
    assert "sRGB" not in _png_chunks(tmp_path / "l.png")
    # the values are untouched, and info shows no colour space for the data map
    assert io.read_image(tmp_path / "d.png").pixels[0, 0, 0] == pytest.approx(0.5, abs=1 / 255)
    from mrtool import inspect
    assert inspect.shown_colorspace(io.read_image(tmp_path / "d.png")) == ""


def test_written_file_has_normal_permissions(tmp_path):
    io.write_image(tmp_path / "p.png", np.zeros((2, 2)), bits="8")
    mode = (tmp_path / "p.png").stat().st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_interrupted_write_keeps_previous_output(tmp_path, sig):
    """Kill `mrtool synth` while it writes a large file: the old output survives byte for byte, and
    on SIGTERM / SIGINT (which mrtool handles) the temporary file is gone too.

    The child is frozen with SIGSTOP the moment its temporary file appears, so the signal provably
    lands mid-write even on a loaded machine (if the write won the race, the attempt is repeated).
    """
    from .conftest import default_sigint, mrtool_executable

    target = tmp_path / "out.tif"
    io.write_image(target, np.full((8, 8), 0.25, np.float32), bits="float")
    before = target.read_bytes()
    for _attempt in range(5):
        proc = subprocess.Popen(mrtool_executable() + ["synth", "noise", "--size", "4096", "--bits", "float", "-o", str(target)],
                                stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None and not _temps(tmp_path):
            time.sleep(0.002)
        proc.send_signal(signal.SIGSTOP)
        if _temps(tmp_path) and target.read_bytes() == before:
            break
        proc.kill()  # the write finished before we could freeze it: try again
        proc.wait(timeout=60)
        for stale in _temps(tmp_path):  # SIGKILL leaves its temporary file (nothing can remove it)
            stale.unlink()
        io.write_image(target, np.full((8, 8), 0.25, np.float32), bits="float")
    else:
        pytest.fail("could not catch the child mid-write in 5 attempts")
    proc.send_signal(sig)
    proc.send_signal(signal.SIGCONT)
    proc.wait(timeout=60)
    assert proc.returncode != 0
    assert target.read_bytes() == before
    if sig != signal.SIGKILL:
        assert not _temps(tmp_path)
        assert "Traceback" not in proc.stderr.read()


def _temps(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if "mrtool-tmp" in p.name]


@pytest.mark.parametrize("block", [1, 5, 1 << 18])
def test_quantising_in_blocks_gives_the_codes_of_the_formula(monkeypatch, block):
    monkeypatch.setattr(io, "QUANTISE_BLOCK", block)
    rng = np.random.default_rng(8)
    a = (rng.random((6, 7, 3)) * 1.4 - 0.2).astype(np.float32)   # some below 0 and above 1: clipped
    a[0, 0] = (0.5 / 255, 1.5 / 255, 0.5 / 65535)               # halves: round half to even
    for bits, top, dtype in (("8", 255.0, np.uint8), ("16", 65535.0, np.uint16)):
        want = np.rint(np.clip(a.astype(np.float64), 0.0, 1.0) * top).astype(dtype)
        got = io._quantise(a, bits, "x.png")
        assert got.dtype == dtype and got.shape == a.shape
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(io._quantise(a[:, ::-1], bits, "x.png"), want[:, ::-1])   # any strides
