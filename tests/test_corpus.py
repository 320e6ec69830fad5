"""tools/corpus.py (the derive corpus): naming rules, duplicate keys, filters, on tiny synthetic
packages and .pk3 archives made here (the real corpus is never needed by the tests)."""

import importlib.util
import os
import zipfile

import numpy as np
import pytest
from scipy import ndimage

from mrtool import io, maps

_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tools", "corpus.py")
_spec = importlib.util.spec_from_file_location("corpus_tool", _PATH)
corpus = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(corpus)


def test_pairing_rules_per_package():
    cube = ["usr/share/games/cube2/packages/gk/a/wall_cc.jpg", "usr/share/games/cube2/packages/gk/a/wall_hm.jpg",
            "usr/share/games/cube2/packages/gk/a/wall_nm.png", "usr/share/games/cube2/packages/gk/a/lone_hm.png"]
    got = corpus.pair_sets("cube2-data", cube)
    assert got == [("cube2/gk/a/lone", None, (cube[3], None), None), ("cube2/gk/a/wall", cube[0], (cube[1], None), cube[2])]
    red = ["usr/share/games/redeclipse/data/w/stone5.jpg", "usr/share/games/redeclipse/data/w/stone5z.jpg",
           "usr/share/games/redeclipse/data/w/stone5n.jpg", "usr/share/games/redeclipse/data/t/tiles_c.png",
           "usr/share/games/redeclipse/data/t/tiles_z.png", "usr/share/games/redeclipse/data/t/tiles_n.png"]
    got = {g[0]: g for g in corpus.pair_sets("redeclipse-data", red)}
    assert got["redeclipse/w/stone5"] == ("redeclipse/w/stone5", red[0], (red[1], None), red[2])
    assert got["redeclipse/t/tiles"] == ("redeclipse/t/tiles", red[3], (red[4], None), red[5])
    nex = ["textures/rock.tga", "textures/rock_norm.tga", "textures/rock_gloss.tga"]
    assert corpus.pair_sets("nexuiz-textures", nex) == [("nexuiz/rock", nex[0], (nex[1], "A"), nex[1])]
    ufo = ["textures/tex_a/crate.png", "textures/tex_a/crate_nm.png", "textures/tex_a/crate.jpg"]
    assert corpus.pair_sets("ufoai-textures", ufo) == [("ufoai/tex_a/crate", ufo[0], (ufo[1], "A"), ufo[1])]
    assert corpus.is_fixture("cube2/gk/fantasy/castell_wall_gk_v03/castell_wall_gk_v03")
    assert corpus.is_fixture("nexuiz/terraintex/rock02b") and not corpus.is_fixture("ufoai/terraintex/rock02b")


def test_material_groups_from_names():
    assert corpus.material_group("cube2/gk/castell_wall_gk_v01") == "stone"
    assert corpus.material_group("redeclipse/wicked/wickedbrick02") == "brick"
    assert corpus.material_group("nexuiz/trak/metal_plate") == "metal"
    assert corpus.material_group("ufoai/tex_wood/oak_planks") == "wood"
    assert corpus.material_group("ufoai/tex_misc/xyz") == "other"
    # The folder decides when the file name says nothing.
    assert corpus.material_group("ufoai/tex_rock/a01") == "rock"


def _photo(seed, size=64):
    rng = np.random.default_rng(seed)
    return ndimage.gaussian_filter(rng.random((size, size, 3)), (3, 3, 0), mode="grid-wrap").astype(np.float32)


def test_duplicate_key_is_the_same_in_all_eight_orientations_and_differs_between_photos():
    p = _photo(1)
    key = corpus.thumb_key(p)
    for k in range(4):
        r = np.rot90(p, k)
        assert corpus.thumb_key(r) == key and corpus.thumb_key(r[:, ::-1]) == key
    # Re-encoding (8-bit rounding) and resizing keep it; another photo does not share it.
    assert corpus.thumb_key(np.round(p * 255) / 255) == key
    assert corpus.thumb_key(np.repeat(np.repeat(p, 2, 0), 2, 1)) == key
    assert corpus.thumb_key(_photo(2)) != key


def _write_pk3(path, members):
    """A .pk3 (zip) of PNGs written by mrtool.io: members {name: (pixels, bits)}."""
    tmp = os.path.join(os.path.dirname(path), "m.png")
    with zipfile.ZipFile(path, "w") as z:
        for name, (px, bits) in members.items():
            io.write_image(tmp, px, bits=bits)
            z.write(tmp, name)
    os.remove(tmp)


def test_sets_from_an_archive_are_filtered_and_written(tmp_path):
    colour = _photo(3, 128)
    rng = np.random.default_rng(4)
    height = ndimage.gaussian_filter(rng.random((128, 128)), 4, mode="grid-wrap")
    height = ((height - height.min()) / np.ptp(height)).astype(np.float32)
    normal = maps.encode_normal(maps.normals_from_depth(1.0 - height, 0.1))
    grey = corpus.grey_value(colour)
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    _write_pk3(str(pkg / "textures.pk3"), {
        "textures/good.png": (colour, "8"),
        "textures/good_norm.png": (np.concatenate([normal, height[..., None]], -1), "8"),
        "textures/copy.png": (colour, "8"),
        "textures/copy_norm.png": (np.concatenate([normal, height[..., None]], -1), "8"),
        "textures/flat.png": (_photo(5, 128), "8"),
        "textures/flat_norm.png": (np.concatenate([normal, np.full((128, 128, 1), 0.5)], -1), "8"),
        "textures/luma.png": (_photo(6, 128), "8"),
        "textures/luma_norm.png": (np.concatenate([normal, corpus.grey_value(_photo(6, 128))[..., None]], -1), "8"),
        "textures/nocolour_norm.png": (np.concatenate([normal, height[..., None]], -1), "8"),
    })
    src = corpus.Source(str(pkg))
    cands = corpus.pair_sets("nexuiz-textures", list(src.files))
    assert [c[0] for c in cands] == ["nexuiz/copy", "nexuiz/flat", "nexuiz/good", "nexuiz/luma", "nexuiz/nocolour"]
    out = {}
    for cand in cands:
        out[cand[0]] = corpus.process_set("nexuiz-textures", src, *cand, str(tmp_path))
    assert out["nexuiz/flat"][1] is None and "flat height" in out["nexuiz/flat"][0]["reason"]
    assert out["nexuiz/luma"][1] is None and "grey value" in out["nexuiz/luma"][0]["reason"]
    assert out["nexuiz/nocolour"][1] is None and out["nexuiz/nocolour"][0]["reason"] == "no colour file"
    rec, arrays = out["nexuiz/good"]
    assert arrays is not None and rec["split"] == "train" and rec["height"].endswith(":A")
    assert rec["green"] == "opengl" and abs(rec["grey_r"] - corpus._pearson(corpus._square(height, 256),
                                                                             corpus._square(grey, 256))) < 1e-3
    assert set(arrays) == set(corpus.SIZES) and arrays[256]["photo"].shape == (256, 256, 3)
    assert np.corrcoef(arrays[256]["height"].ravel(), corpus._square(height, 256).ravel())[0, 1] > 0.99
    # The copy has the same duplicate key (build keeps only the first).
    assert out["nexuiz/copy"][0]["key"] == rec["key"]
    corpus._write_set(str(tmp_path / "root"), rec, arrays)
    back = io.read_image(tmp_path / "root" / "sets" / "256" / "train" / "nexuiz__good_height.png")
    assert back.pixel_type == "uint16" and np.abs(back.pixels[..., 0] - arrays[256]["height"]).max() <= 1 / 65535
    assert len(rec["sha256_256"]["height"]) == 16


def test_unknown_package_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        corpus.main(["--packages", "quake-data"])
    assert e.value.code == 2 and "unknown package" in capsys.readouterr().err


def test_licences_from_both_copyright_formats(tmp_path):
    dep5 = tmp_path / "a"
    dep5.write_text("Files: *\nCopyright: x\nLicense: CC-BY-3.0\n\nFiles: b/*\nLicense: GPL-2+\n License text\n"
                    "Files: c/*\nLicense: CC-BY-3.0\n")
    assert corpus.licences_of(str(dep5)) == ["CC-BY-3.0", "GPL-2+"]
    old = tmp_path / "b"
    old.write_text("This program is free software; you can redistribute it under the terms of the GNU General\n"
                   "Public License as published by the Free Software Foundation; either version 2\n"
                   "of the License, or (at your option) any later version.\n")
    assert corpus.licences_of(str(old)) == ["GPL-2+"]
    assert corpus.licences_of(str(tmp_path / "missing")) == []
