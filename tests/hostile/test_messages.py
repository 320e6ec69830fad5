"""The issue's Consistency items: one depth-scale rule for every command (one check, one message,
naming the option) and the messages a careless user met: "float" not "float-bit", no ": :" in
recipe errors, a file where a folder should be, a non-finite --eye, recipe keys (not flags) in
build -v warnings, and tile=1e9 on a 64x64 output."""

from __future__ import annotations

import pytest

from mrtool import io
from tests.conftest import assert_clean_error

from .helpers import tiny_recipe


@pytest.fixture
def depth(tmp_path):
    from mrtool.synth import synth

    io.write_image(tmp_path / "d.png", synth("pits", 16), bits="16")
    return tmp_path / "d.png"


COMMANDS = {
    "bake-ao": ["bake-ao", "{d}", "-o", "{t}/ao.png", "--depth-scale", "{s}"],
    "normals": ["normals", "{d}", "-o", "{t}/n.png", "--depth-scale", "{s}"],
    "pack": ["pack", "--normal", "{d}", "--depth", "{d}", "--depth-scale", "{s}", "-o", "{t}/r.png"],
    "derive": ["derive", "{d}", "--depth", "{t}/dd.png", "--depth-scale", "{s}"],
    "preview": ["preview", "{d}", "-o", "{t}/p.png", "--size", "8x8", "--depth-scale", "{s}"],
}


@pytest.mark.parametrize("cmd", list(COMMANDS))
@pytest.mark.parametrize("scale", ["0", "-1", "1e30", "nan", "inf"])
def test_one_depth_scale_rule_for_every_command(mrtool, depth, tmp_path, cmd, scale):
    r = mrtool(*[a.format(d=depth, t=tmp_path, s=scale) for a in COMMANDS[cmd]])
    assert_clean_error(r, 2, f"--depth-scale {float(scale)!r}: must be a finite number > 0 and "
                             f"<= 1e+06")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.png"]     # nothing written


def test_the_recipe_follows_the_same_rule(mrtool, tmp_path):
    from mrtool import maps
    from mrtool.pipeline import recipe

    assert recipe.MAX_DEPTH_SCALE == maps.MAX_DEPTH_SCALE
    r = mrtool("build", tiny_recipe(tmp_path, extra="depth_scale = 1e30"))
    assert_clean_error(r, 1, "materials.m.depth_scale: must be <= 1e+06, got 1e+30")
    r = mrtool("build", tiny_recipe(tmp_path, extra="depth_scale = 0"))
    assert_clean_error(r, 1, "materials.m.depth_scale: must be > 0, got 0")


def test_float_is_float_not_float_bit(mrtool, tmp_path):
    r = mrtool("build", tiny_recipe(tmp_path, extra='bits = "float"'))
    assert_clean_error(r, 1, "a .png file cannot hold float pixels")
    assert "float-bit" not in r.stderr
    r = mrtool("synth", "flat", "-o", tmp_path / "f.tif", "--bits", "float", "--size", "8")
    assert r.returncode == 0 and "float depth" in r.stderr and "float-bit" not in r.stderr


def test_no_empty_key_in_recipe_errors(mrtool, tmp_path):
    (tmp_path / "r.toml").write_text("[sources.s]\nsynth = \"flat\"\n")
    r = mrtool("build", tmp_path / "r.toml")
    assert_clean_error(r, 1, "recipe r.toml: declares no [materials.NAME]")
    assert ": :" not in r.stderr
    (tmp_path / "r.toml").write_text("bogus = 1\n[sources.s]\nsynth = \"flat\"\n[materials.m]\nlayers = [{source = \"s\"}]\n")
    r = mrtool("build", tmp_path / "r.toml")
    assert ": :" not in r.stderr and "unknown key 'bogus'" in r.stderr


def test_eye_nan_says_not_finite(mrtool, tmp_path, depth):
    r = mrtool("preview", depth, "-o", tmp_path / "p.png", "--eye", "nan,0,0")
    assert_clean_error(r, 2, "--eye 'nan,0,0': every value must be finite")


def test_build_verbose_warnings_name_recipe_keys(tmp_path):
    import io as stdio

    from mrtool.pipeline.engine import build, recipe_words

    assert recipe_words("no --ao and no --bake-ao: AO set to 1") == 'ao = "none": AO set to 1'
    assert recipe_words("bands; use --bits 16 (docs/combine.md)") == \
        "bands; use bits = 16 (docs/combine.md)"
    stream = stdio.StringIO()
    recipe = tiny_recipe(tmp_path, extra="bits = 8")
    build(str(recipe), verbosity=2, stream=stream)
    text = stream.getvalue()
    assert "--ao" not in text and "--bake-ao" not in text and "--bits" not in text, text


def test_a_tile_factor_beyond_the_texels_is_refused(mrtool, tmp_path, depth):
    from mrtool import maps
    from mrtool.synth import synth

    d = synth("pits", 64)
    rgba = maps.pack_relief(maps.normals_from_depth(d, 0.1), d * 0 + 1, d)
    io.write_image(tmp_path / "r.png", rgba, bits="16", metadata={"kind": "relief",
                                                                   "depth_scale": 0.1})
    r = mrtool("combine", tmp_path / "r.png", f"{tmp_path / 'r.png'}:tile=5000", "-o",
               tmp_path / "c.png")
    assert_clean_error(r, 2, "tile=5000 repeats it more often than the 64x64 result has texels")
    assert not (tmp_path / "c.png").exists()
    # past the renderers' range any command refuses a layer's tile as it reads the spec
    r = mrtool("combine", tmp_path / "r.png", f"{tmp_path / 'r.png'}:tile=1e9", "-o", tmp_path / "c.png")
    assert_clean_error(r, 2, "tile=1e9: the tile factor must be 0.0001 to 10000")
    assert not (tmp_path / "c.png").exists()
