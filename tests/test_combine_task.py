"""combine as a file job (task and console script): metadata, sizes, skipped layers, errors."""

from __future__ import annotations

import numpy as np
import pytest

from mrtool import io, maps, synth
from mrtool.errors import InputError, UsageError
from mrtool.layers import Layer
from mrtool.tasks import combine as task

from .conftest import FIXTURES, assert_clean_error


def _relief(path, d, scale, ao=None, bits="16"):
    n = maps.normals_from_depth(d, scale)
    a = np.ones_like(d) if ao is None else ao
    io.write_image(path, maps.pack_relief(n, a, d), bits=bits,
                   metadata={"kind": "relief", "depth_scale": scale, "normal_convention": "opengl"})
    return path


@pytest.fixture
def layers(tmp_path):
    base = synth.synth("sine", 32, periods=1)
    fine = synth.synth("bricks", 16)
    ao_b = (0.7 + 0.3 * (1 - fine)).astype(np.float32)
    return (_relief(tmp_path / "base.png", base, 0.05),
            _relief(tmp_path / "fine.exr", fine, 0.05, ao=ao_b, bits="float"), tmp_path)


def test_task_matches_library_and_records_layers(layers):
    from mrtool import combine as lib

    base, fine, tmp = layers
    r = task.combine([str(base), f"{fine}:wn=0.3,wd=0.3,tile=2"], tmp / "out.exr", bits="float")
    assert r["size"] == [32, 32] and r["layers"] == 2 and r["seamless"] is True
    out = io.read_image(tmp / "out.exr")
    meta = out.metadata
    assert meta["kind"] == "meta-relief" and meta["normal_convention"] == "opengl"
    assert meta["depth_scale"] == pytest.approx(0.05 + 0.3 * 0.05)
    rec = meta["params"]["layers"]
    assert [x["file"] for x in rec] == ["base.png", "fine.exr"]
    assert [x["tile"] for x in rec] == [1.0, 2.0] and [x["wd"] for x in rec] == [1.0, 0.3]
    assert all(len(x["hash"]) == 16 for x in rec) and rec[0]["hash"] != rec[1]["hash"]
    assert meta["params"]["ao"] == "multiply" and meta["params"]["normals"] == "weighted"
    # The file holds exactly what the library computes from the decoded layers.
    imgs = [io.read_image(base), io.read_image(fine)]
    ls = []
    for img, (wn, tile) in zip(imgs, [(1.0, 1), (0.3, 2)], strict=True):
        n, a, d = maps.unpack_relief(img.pixels)
        ls.append(Layer(n, a, d, img.metadata["depth_scale"], wn=wn, wd=wn, tile=tile))
    want = lib.combine(ls)
    np.testing.assert_allclose(out.pixels, maps.pack_relief(want.normal, want.ao, want.depth), atol=1e-6)


def test_output_bytes_are_deterministic(layers):
    base, fine, tmp = layers
    for name in ("a.png", "b.png"):
        task.combine([str(base), f"{fine}:tile=2"], tmp / name)
    assert (tmp / "a.png").read_bytes() == (tmp / "b.png").read_bytes()


def test_size_option_and_skipped_layer(layers):
    base, fine, tmp = layers
    r = task.combine([f"{tmp}/missing.png:wn=0,wd=0", f"{fine}:tile=3", str(base)], tmp / "o.png", size="48x24")
    assert r["size"] == [48, 24] and r["skipped"] == ["missing.png"]
    assert r["read"] == [str(fine), str(base)] and r["written"] == [str(tmp / "o.png")]
    assert io.read_image(tmp / "o.png").pixels.shape == (24, 48, 4)
    assert task.combine([str(fine), str(base)], tmp / "p.png")["size"] == [16, 16]
    assert task.combine([str(fine), str(base)], tmp / "n.png", size="20")["size"] == [20, 20]  # N: N x N
    for bad in ("0x10", "ax3", "10x10x2", "4.5", "65537x8"):
        with pytest.raises(UsageError, match="--size"):
            task.combine([str(base)], tmp / "q.png", size=bad)


def test_layer_errors(layers):
    base, fine, tmp = layers
    io.write_image(tmp / "grey.png", np.zeros((8, 8), np.float32), bits="8")
    with pytest.raises(InputError, match="grey.png.*packed relief.*mrtool pack"):
        task.combine([str(base), str(tmp / "grey.png")], tmp / "o.png")
    # 4 channels but no recorded depth scale (a relief texture made elsewhere).
    rock = FIXTURES / "nexuiz_terraintex_rock02b" / "rock02b_norm.png"
    with pytest.raises(InputError, match="rock02b_norm.png.*no depth scale.*--depth-scale"):
        task.combine([str(rock)], tmp / "o.png")
    with pytest.raises(InputError, match="nope.png"):
        task.combine([str(base), str(tmp / "nope.png")], tmp / "o.png")
    with pytest.raises(UsageError, match="also an input"):
        task.combine([str(base)], base)
    assert not (tmp / "o.png").exists()


def test_cli_combine(mrtool, layers):
    base, fine, tmp = layers
    r = mrtool("combine", base, f"{fine}:wn=0.5,wd=0.5,tile=2", "--normals", "derivative", "--ao", "min",
               "-o", tmp / "m.png", "--contact-sheet", tmp / "sheet.png")
    assert r.returncode == 0, r.stderr
    assert "meta-relief, 32x32, 2 layers" in r.stderr and "normals derivative" in r.stderr
    assert io.read_image(tmp / "sheet.png").pixels.shape[1] > 4 * 32
    assert_clean_error(mrtool("combine", base, f"{fine}:tile=2.5", "-o", tmp / "x.png"), 2,
                       "tile=2.5", "--allow-seams", "mrtool preview --layer")
    assert not (tmp / "x.png").exists()
    r = mrtool("combine", base, f"{fine}:tile=2.5", "--allow-seams", "-o", tmp / "x.png")
    assert r.returncode == 0 and "does not tile" in r.stderr
    assert_clean_error(mrtool("combine", f"{base}:wn=-1", "-o", tmp / "x.png"), 2, "wn=-1", ">= 0")
    assert_clean_error(mrtool("combine", f"{base}:tile=0", "-o", tmp / "y.png"), 2, "tile=0")
    assert_clean_error(mrtool("combine", f"{base}:wd=0", "-o", tmp / "y.png"), 2, "wd=0")
    assert_clean_error(mrtool("combine", f"{base}:w=1", "-o", tmp / "y.png"), 2, "unknown key")
    assert_clean_error(mrtool("combine", base, "--ao", "mean", "-o", tmp / "y.png"), 2, "--ao")
    assert not (tmp / "y.png").exists()


@pytest.mark.parametrize("normals", ["weighted", "derivative"])
def test_one_layer_file_comes_back_unchanged(layers, normals):
    base, fine, tmp = layers
    task.combine([f"{base}:wn=0.4,wd=0.4"], tmp / "same.png", normals=normals)
    a, b = io.read_image(base), io.read_image(tmp / "same.png")
    assert b.pixel_type == a.pixel_type == "uint16"
    # Same texels to the file's quantisation (one 16-bit step at most, from renormalising normals).
    np.testing.assert_allclose(b.pixels, a.pixels, atol=1.01 / 65535)
    np.testing.assert_array_equal(b.pixels[..., 2:], a.pixels[..., 2:])
    assert b.metadata["depth_scale"] == pytest.approx(a.metadata["depth_scale"])


def test_eight_bit_output_warns_about_banding(layers):
    base, fine, tmp = layers
    # 32 texels at S = 0.05: one 8-bit level is 0.006 texels, no warning; at 4096 texels, 0.8.
    assert task.combine([str(base)], tmp / "a.png", bits="8")["warnings"] == []
    r = task.combine([str(base)], tmp / "b.png", bits="8", size="4096x16")
    assert "bands" in r["warnings"][0] and "--bits 16" in r["warnings"][0]
    assert task.combine([str(base)], tmp / "c.png", bits="16", size="4096x16")["warnings"] == []


def test_directx_layer_and_meta_relief_as_a_layer(layers):
    base, fine, tmp = layers
    img = io.read_image(base)
    n, a, d = maps.unpack_relief(img.pixels)
    io.write_image(tmp / "dx.png", maps.pack_relief(maps.convert_convention(n, "opengl", "directx"), a, d),
                   bits="16", metadata={"kind": "relief", "depth_scale": 0.05, "normal_convention": "directx"})
    task.combine([str(base)], tmp / "gl_out.exr", bits="float")
    task.combine([str(tmp / "dx.png")], tmp / "dx_out.exr", bits="float")
    np.testing.assert_allclose(io.read_image(tmp / "dx_out.exr").pixels, io.read_image(tmp / "gl_out.exr").pixels,
                               atol=1e-6)
    # A meta-relief texture is itself a layer (the paper maps finer layers onto coarser ones recursively).
    task.combine([str(base), f"{fine}:wd=0.5,wn=0.5,tile=2"], tmp / "meta.png")
    r = task.combine([str(tmp / "meta.png"), f"{fine}:wd=0.2,wn=0.2,tile=4"], tmp / "meta2.png")
    assert r["depth_scale"] == pytest.approx((0.05 + 0.5 * 0.05) + 0.2 * 0.05)


@pytest.mark.parametrize("ao", ["multiply", "min"])
def test_a_file_used_as_two_layers_is_read_once_with_the_same_bytes(layers, reads, ao):
    """The base and its own detail at another tile factor: the file was read (and held) twice.
    A copy of it under the same name elsewhere is read as a second file: the same bytes come out."""
    import shutil

    base, _, tmp = layers
    (tmp / "copy").mkdir()
    shutil.copy(base, tmp / "copy" / base.name)
    task.combine([str(base), f"{base}:wn=0.3,wd=0.3,tile=2"], str(tmp / "once.png"), ao=ao, ao_rescale=True)
    assert reads == [str(base)]
    task.combine([str(base), f"{tmp / 'copy' / base.name}:wn=0.3,wd=0.3,tile=2"], str(tmp / "twice.png"), ao=ao,
                 ao_rescale=True)
    assert (tmp / "once.png").read_bytes() == (tmp / "twice.png").read_bytes()


def test_unpack_reads_its_relief_once_also_for_the_extra_maps(layers, reads):
    base, _, tmp = layers
    task.unpack(str(base), depth=str(tmp / "d.png"), horizons=str(tmp / "h.exr"), bent_normal=str(tmp / "b.png"))
    assert reads == [str(base)]
    assert (tmp / "h.exr").is_file() and (tmp / "b.png").is_file()
