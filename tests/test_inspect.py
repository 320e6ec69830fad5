"""mrtool info: statistics, kind guesses and seam scores on images with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mrtool import inspect, io, maps, synth

from .conftest import FIXTURES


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
    assert inspect.seam_score(np.zeros((4, 4, 1)))["score"] == 1.0
    # half a tile shifted: a seam in the middle moves to the border
    cut = np.roll(synth.synth("bricks", 64, mortar=0.0, bevel=0.3), 7, axis=1)[:, :, None]
    assert inspect.seam_score(cut)["tiles"]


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


def test_info_text_mentions_metadata(mrtool, tmp_path):
    assert mrtool("synth", "pits", "--size", "32", "-o", tmp_path / "p.tif").returncode == 0
    r = mrtool("info", tmp_path / "p.tif")
    assert r.returncode == 0
    assert "mrtool:kind = depth" in r.stdout and '"synth": "pits"' in r.stdout and "32x32" in r.stdout
