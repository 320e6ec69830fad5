"""Issue 17's extra outputs (bent normal, horizon map, curvature) as a careless user gives them:
outputs that are inputs or each other (a PNG/TIFF horizon map is two files, NAME_0 and NAME_1),
formats that cannot hold them, silly values, options that do nothing. Each is one clear line with
the right exit code, before any work: nothing written, existing files intact."""

from __future__ import annotations

import numpy as np
import pytest

from mrtool import io
from tests.conftest import assert_clean_error, run_mrtool


@pytest.fixture
def files(tmp_path):
    from mrtool import ao, maps
    from mrtool.synth import synth

    d = synth("pits", 16)
    io.write_image(tmp_path / "depth.png", d, bits="16")
    io.write_image(tmp_path / "normal.png", maps.encode_normal(maps.normals_from_depth(d, 0.1)), bits="16")
    rgba = maps.pack_relief(maps.normals_from_depth(d, 0.1), ao.bake_ao(d, 0.1), d)
    io.write_image(tmp_path / "relief.png", rgba, bits="16", metadata={"kind": "relief", "depth_scale": 0.1})
    return tmp_path


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


BAKE = ["bake-ao", "{t}/depth.png", "-o", "{t}/ao.png", "--depth-scale", "0.1"]
PACK = ["pack", "--normal", "{t}/normal.png", "--depth", "{t}/depth.png", "--depth-scale", "0.1", "--bake-ao",
        "-o", "{t}/r.png"]
UNPACK = ["unpack", "{t}/relief.png"]

CASES = [
    # a horizon file of a PNG map is NAME_0 / NAME_1: each is checked against inputs and outputs
    ("horizons over the input", BAKE + ["--horizons", "{t}/depth.png"], None, 0),  # writes depth_0/1: fine
    ("horizons NAME_0 is the input", ["bake-ao", "{t}/h_0.png", "-o", "{t}/ao.png", "--depth-scale", "0.1",
                                      "--horizons", "{t}/h.png"], "is also an input", 2),
    ("horizons NAME_0 is -o", BAKE[:3] + ["{t}/h_0.png", "--depth-scale", "0.1", "--horizons", "{t}/h.png"],
     "same file", 2),
    ("unpack horizons over the relief", ["unpack", "{t}/relief_0.png", "--horizons", "{t}/relief.png"],
     "is also an input", 2),
    ("unpack horizons NAME_0 is --normal", UNPACK + ["--normal", "{t}/h_0.png", "--horizons", "{t}/h.png"],
     "same file", 2),
    ("pack horizons NAME_1 is --curvature", PACK + ["--horizons", "{t}/h.tif", "--curvature", "{t}/h_1.tif"],
     "same file", 2),
    ("pack bent normal over --normal", PACK + ["--bent-normal", "{t}/normal.png"], "is also an input", 2),
    ("bent normal and horizons one EXR", BAKE + ["--bent-normal", "{t}/x.exr", "--horizons", "{t}/x.exr"],
     "same file", 2),
    # formats
    ("horizons in JPEG", BAKE + ["--bent-normal", "{t}/b.png", "--horizons", "{t}/h.jpg"], "JPEG holds no alpha", 2),
    ("pack horizons in JPEG", PACK + ["--horizons", "{t}/h.JPEG"], "JPEG holds no alpha", 2),
    ("horizons without extension", BAKE + ["--horizons", "{t}/h"], "no extension", 2),
    ("EXR horizons at 8 bits", BAKE + ["--horizons", "{t}/h.exr", "--bits", "8"], "--bits 8", 2),
    ("TIFF horizons at half", BAKE + ["--horizons", "{t}/h.tif", "--bits", "half"], "--bits half", 2),
    ("pack curvature PNG at half", PACK[:-1] + ["{t}/r.exr", "--curvature", "{t}/c.png", "--bits", "half"],
     "--bits half", 2),
    # silly values and options that would do nothing
    ("--green without a bent normal", BAKE + ["--green", "directx"], "--bent-normal FILE", 2),
    ("--green sideways", BAKE + ["--bent-normal", "{t}/b.png", "--green", "sideways"], "--green", 2),
    ("pack --bent-normal-green alone", PACK + ["--bent-normal-green", "directx"], "--bent-normal FILE", 2),
    ("curvature radius nan", BAKE + ["--curvature", "{t}/c.png", "--curvature-radius", "nan"],
     "--curvature-radius nan", 2),
    ("curvature radius 0", ["curvature", "{t}/depth.png", "-o", "{t}/c.png", "--depth-scale", "0.1", "--radius", "0"],
     "--radius 0", 2),
    ("curvature radius inf", ["curvature", "{t}/depth.png", "-o", "{t}/c.png", "--depth-scale", "0.1", "--radius",
                              "inf"], "--radius inf", 2),
    ("radius without --curvature", BAKE + ["--curvature-radius", "2"], "--curvature FILE", 2),
    ("swept horizons with 6 directions", BAKE + ["--horizons", "{t}/h.exr", "--horizon-azimuths", "swept",
                                                 "--directions", "6"], "--horizon-azimuths", 2),
    ("depth scale nan", BAKE[:-1] + ["nan", "--bent-normal", "{t}/b.png"], "--depth-scale nan", 2),
    ("missing folder for NAME_0", BAKE + ["--horizons", "{t}/nofolder/h.png"], "nofolder", 1),
    ("a folder where NAME_0 goes", BAKE + ["--horizons", "{t}/dir.png"], "dir_0.png", 1),
    ("a normal map as DEPTH", ["bake-ao", "{t}/normal.png", "-o", "{t}/ao.png", "--depth-scale", "0.1",
                               "--bent-normal", "{t}/b.png"], "3 channels", 1),
    ("unpack extras of a grey map", ["unpack", "{t}/depth.png", "--bent-normal", "{t}/b.png"], "packed relief", 1),
]


@pytest.mark.parametrize("name, args, needle, code", CASES, ids=[c[0] for c in CASES])
def test_extra_outputs_refused_cleanly_before_any_work(files, name, args, needle, code):
    t = files
    if "relief_0" in " ".join(args):
        (t / "relief_0.png").write_bytes((t / "relief.png").read_bytes())
    if "h_0.png" in args[1]:
        (t / "h_0.png").write_bytes((t / "depth.png").read_bytes())
    (t / "dir_0.png").mkdir()
    (t / "ao.png").write_bytes(b"an older AO the failed run must keep")
    before = _snapshot(t)
    r = run_mrtool(*[a.format(t=t) for a in args])
    if code == 0:
        assert r.returncode == 0, r.stderr
        assert (t / "depth.png").read_bytes() == before["depth.png"]
        return
    assert_clean_error(r, code, needle)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert _snapshot(t) == before  # nothing written, nothing replaced
    assert sorted(p.name for p in t.iterdir()) == sorted([*before, "dir_0.png"])


def test_batch_horizon_files_may_not_be_another_input(files):
    t = files
    (t / "x.png").write_bytes((t / "depth.png").read_bytes())
    (t / "x_h_0.png").write_bytes((t / "depth.png").read_bytes())
    before = _snapshot(t)
    r = run_mrtool("bake-ao", t / "x.png", t / "x_h_0.png", "-o", str(t / "{stem}_ao.png"), "--horizons",
                   str(t / "{stem}_h.png"), "--depth-scale", "0.1")
    assert_clean_error(r, 2, "x_h_0.png", "another input")
    assert _snapshot(t) == before


def test_recipe_extras_that_collide_or_cannot_be_written_are_refused_before_building(tmp_path):
    base = ('[sources.pits]\nsynth = "pits"\nsize = 16\n[materials.m]\nlayers = [{ source = "pits" }]\n'
            'out = "out/m.png"\n')
    cases = [('horizons = "out/h.jpg"\n', "materials.m.horizons", "JPEG"),
             ('horizons = "out/m.png"\nbent_normal = "out/m_0.png"\n', "materials.m.horizons", "m_0.png"),
             ('horizons = "out/x.exr"\nbent_normal = "out/x.exr"\n', "materials.m.horizons", "also the output"),
             ('curvature = "out/m.png"\n', "materials.m.curvature", "also the output of materials.m"),
             ('bent_normal = "out/b.xyz"\n', "materials.m.bent_normal", "b.xyz")]
    for extra, where, needle in cases:
        (tmp_path / "r.toml").write_text(base + extra)
        r = run_mrtool("build", tmp_path / "r.toml")
        assert_clean_error(r, 1, where, needle)
        assert not (tmp_path / "out").exists() and not (tmp_path / ".mrtool-cache").exists(), extra


def test_flat_and_tiny_maps_give_exact_extras(tmp_path):
    # a 1x1 and a 2x3 map: no relief to see; the outputs are the flat values, nothing fails
    for shape in ((1, 1), (2, 3)):
        src = tmp_path / f"d{shape[0]}.png"
        io.write_image(src, np.full(shape, 0.3, np.float32), bits="16")
        r = run_mrtool("bake-ao", src, "-o", tmp_path / "a.exr", "--depth-scale", "0.1", "--bent-normal",
                       tmp_path / "b.exr", "--horizons", tmp_path / "h.exr", "--curvature", tmp_path / "c.exr")
        assert r.returncode == 0, r.stderr
        assert np.all(io.read_image(tmp_path / "b.exr").pixels == np.array([0.5, 0.5, 1.0], np.float32))
        assert np.all(io.read_image(tmp_path / "h.exr").pixels == 0)
        assert np.all(io.read_image(tmp_path / "c.exr").pixels == 0.5)
