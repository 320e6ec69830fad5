"""Items 2 and 8: every writing command refuses an output that is one of its inputs (the same
file by os.path.samefile: also through a symlink, `./` or `..`), and checks that every output can
be written before any work (a missing folder, a file where a folder should be)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from mrtool import io
from tests.conftest import assert_clean_error

from .helpers import tiny_recipe


@pytest.fixture
def maps(tmp_path):
    from mrtool import maps as m
    from mrtool.synth import synth

    d = synth("pits", 16)
    io.write_image(tmp_path / "depth.png", d, bits="16")
    n = m.encode_normal(m.normals_from_depth(d, 0.1))
    io.write_image(tmp_path / "normal.png", n, bits="8")
    rgba = m.pack_relief(m.normals_from_depth(d, 0.1), np.ones_like(d), d)
    io.write_image(tmp_path / "relief.png", rgba, bits="16", metadata={"kind": "relief",
                                                                        "depth_scale": 0.1})
    os.symlink(tmp_path / "depth.png", tmp_path / "link.png")
    return tmp_path


# (command, input file the output aliases) - every writing command of mrtool
COMMANDS = {
    "bake-ao": (["bake-ao", "{in}", "-o", "{out}", "--depth-scale", "0.1"], "depth.png"),
    "normals": (["normals", "{in}", "-o", "{out}", "--depth-scale", "0.1"], "depth.png"),
    "integrate": (["integrate", "{in}", "-o", "{out}"], "normal.png"),
    "make-tileable": (["make-tileable", "{in}", "-o", "{out}", "--kind", "depth"], "depth.png"),
    "rescale-ao": (["rescale-ao", "{in}", "-o", "{out}", "--scale", "2"], "depth.png"),
    "derive": (["derive", "{in}", "--depth", "{out}"], "depth.png"),
    "pack": (["pack", "--normal", "normal.png", "--depth", "{in}", "--depth-scale", "0.1",
              "-o", "{out}"], "depth.png"),
    "combine": (["combine", "{in}", "-o", "{out}"], "relief.png"),
    "unpack": (["unpack", "{in}", "--depth", "{out}"], "relief.png"),
    "preview": (["preview", "{in}", "-o", "{out}", "--size", "8x8"], "relief.png"),
}


def _aliases(folder, name):
    """Ways a careless user names the same file: as is, ./, a detour through .., a symlink."""
    out = [name, f"./{name}", f"../{folder.name}/{name}"]
    if name == "depth.png":
        out.append("link.png")
    return out


@pytest.mark.parametrize("cmd", list(COMMANDS))
def test_an_output_that_is_the_input_is_refused(mrtool, maps, cmd):
    args, src = COMMANDS[cmd]
    before = (maps / src).read_bytes()
    for alias in _aliases(maps, src):
        r = mrtool(*[a.format(**{"in": src, "out": alias}) for a in args], cwd=maps)
        assert_clean_error(r, 2, alias, "is also an input")
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert (maps / src).read_bytes() == before, (cmd, alias)   # the input is intact


@pytest.mark.parametrize("cmd", list(COMMANDS))
def test_an_output_folder_that_is_missing_is_refused_before_any_work(mrtool, maps, cmd):
    args, src = COMMANDS[cmd]
    r = mrtool(*[a.format(**{"in": src, "out": "nope/x.png"}) for a in args], cwd=maps)
    assert_clean_error(r, 1, "nope/x.png", "does not exist")
    r = mrtool(*[a.format(**{"in": src, "out": "depth.png/ao.png"}) for a in args], cwd=maps)
    assert_clean_error(r, 1, "depth.png/ao.png", "depth.png is a file, not a folder")


def test_bake_ao_checks_its_output_before_the_bake(monkeypatch, maps):
    """The issue's case: the bake ran for 8 s and then found no output folder."""
    from mrtool import ao
    from mrtool.errors import OutputError
    from mrtool.tasks.ao import bake_ao

    def no_bake(*a, **k):
        raise AssertionError("the bake started before the output was checked")

    monkeypatch.setattr(ao, "bake_ao", no_bake)
    with pytest.raises(OutputError, match="does not exist"):
        bake_ao(maps / "depth.png", maps / "missing" / "ao.png", depth_scale=0.1)
    with pytest.raises(OutputError, match="does not exist"):
        bake_ao(maps / "depth.png", maps / "ao.png", depth_scale=0.1,
                side_by_side=maps / "missing" / "sheet.png")


def test_build_checks_every_output_before_work(mrtool, tmp_path):
    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj, extra='out = "blocker/m.png"')
    (proj / "blocker").write_text("a file where a folder should be")
    r = mrtool("build", recipe)
    assert_clean_error(r, 1, "materials.m.out", "blocker is a file, not a folder")
    assert not (proj / ".mrtool-cache" / "objects").exists() or not any(
        (proj / ".mrtool-cache" / "objects").iterdir())


def test_build_refuses_an_output_that_is_an_input_through_a_symlink(mrtool, tmp_path):
    proj = tmp_path / "proj"
    (proj / "tex").mkdir(parents=True)
    from mrtool.synth import synth

    io.write_image(proj / "tex" / "d.png", synth("pits", 8), bits="8")
    os.symlink("tex", proj / "alias")
    before = (proj / "tex" / "d.png").read_bytes()
    (proj / "scene.toml").write_text('[sources.s]\ndepth = "tex/d.png"\n[materials.m]\n'
                                     'ao = "none"\nout = "alias/d.png"\nlayers = [ { source = "s" } ]\n')
    r = mrtool("build", proj / "scene.toml", "--force")
    assert_clean_error(r, 1, "materials.m.out", "sources.s.depth")
    assert (proj / "tex" / "d.png").read_bytes() == before
