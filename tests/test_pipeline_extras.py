"""Recipes that name a material's bent normal, horizon map and curvature (issue 17): which bake makes
them, what a rebuild redoes, and the depfile. End to end through `mrtool build`."""

from __future__ import annotations

import os

import numpy as np

from mrtool import ao, curvature, io, maps
from mrtool.pipeline.graph import plan
from mrtool.pipeline.recipe import load_recipe
from tests.conftest import run_mrtool

ONE_LAYER = """
[build]
out = "out"
[sources.pits]
synth = "pits"
size = 40
[materials.m]
layers = [{ source = "pits" }]
out = "out/m.png"
depth_scale = 0.08
bent_normal = "out/m_bent.png"
bent_normal_green = "directx"
horizons = "out/m_hz.png"
curvature = "out/m_curv.exr"
[previews.look]
material = "m"
out = "out/look.png"
size = [32, 32]
"""


def _kinds(recipe_path):
    return sorted(p.kind for p in plan(load_recipe(str(recipe_path))).products)


def _built(stderr):
    return sorted(line.split()[1] for line in stderr.splitlines() if line.startswith("built "))


def test_a_one_layer_material_gets_its_extras_from_the_sweep_that_bakes_its_ao(tmp_path):
    (tmp_path / "r.toml").write_text(ONE_LAYER)
    # one AO bake for the relief, its extras and the preview; no second sweep of the relief
    assert _kinds(tmp_path / "r.toml") == ["bake_ao", "pack", "preview", "synth"]
    r = run_mrtool("build", "r.toml", "-v", "--depfile", "out/r.d", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert _built(r.stderr) == ["look", "m", "pits.ao", "pits.synth"]
    out = tmp_path / "out"
    relief = io.read_image(out / "m.png")
    # the float depth the sweep read: the synth intermediate (the relief's A is its 16-bit copy)
    [depth_exr] = [os.path.join(dp, f) for dp, _, fs in os.walk(tmp_path / ".mrtool-cache") for f in fs
                   if f == "depth.exr"]
    d = maps.depth_from_image(io.read_image(depth_exr))
    assert np.abs(maps.depth_from_image(relief) - d).max() <= 0.5 / 65535 + 1e-7
    want = ao.bake_ao_outputs(d, 0.08)
    assert np.abs(relief.pixels[:, :, 2] - want.ao).max() <= 0.5 / 65535 + 1e-7  # B: the same sweep's AO
    b = io.read_image(out / "m_bent.png")
    assert b.metadata["kind"] == "bent-normal" and b.metadata["normal_convention"] == "directx"
    assert b.metadata["depth_scale"] == 0.08 and b.bits == "16"  # the material's bits
    got = maps.convert_convention(maps.decode_normal(b.pixels), "directx", "opengl")
    assert np.abs(got - want.bent_normal).max() < 1e-4
    for i in (0, 1):
        h = io.read_image(out / f"m_hz_{i}.png")
        assert h.metadata["kind"] == "horizon" and h.metadata["params"]["part"] == i
        assert np.abs(h.pixels - want.horizons[:, :, 4 * i:4 * i + 4]).max() <= 0.5 / 65535 + 1e-7
    c = io.read_image(out / "m_curv.exr")
    assert c.metadata["kind"] == "curvature"
    assert np.abs(c.pixels[:, :, 0] - curvature.curvature(d, 0.08)).max() < 1e-3  # half float
    dep = (out / "r.d").read_text()
    rules = [line[:-len(": \\")] for line in dep.partition("\n\n")[0].splitlines() if line.endswith(": \\")]
    assert sorted(rules) == sorted(f"out/{n}" for n in ("m.png", "m_bent.png", "m_hz_0.png", "m_hz_1.png",
                                                         "m_curv.exr", "look.png"))   # a rule each

    # a second build does nothing; a deleted extra comes back from the cache without a bake
    again = run_mrtool("build", "r.toml", "-v", cwd=tmp_path)
    assert again.returncode == 0 and "nothing to do" in again.stderr, again.stderr
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.suffix != ".d"}
    os.unlink(out / "m_hz_1.png")
    again = run_mrtool("build", "r.toml", "-v", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert [ln for ln in again.stderr.splitlines() if ln.startswith(("built ", "wrote "))] == ["wrote out/m_hz_1.png"]
    assert (out / "m_hz_1.png").read_bytes() == before["m_hz_1.png"]

    # another green re-bakes the sweep (AO and extras together); the relief and preview keep their bytes
    (tmp_path / "r.toml").write_text(ONE_LAYER.replace('bent_normal_green = "directx"', 'bent_normal_green = "opengl"'))
    dry = run_mrtool("build", "r.toml", "--dry-run", cwd=tmp_path)
    assert "would build pits.ao (bake_ao)" in dry.stdout and "parameter green 'directx' -> 'opengl'" in dry.stdout, dry.stdout
    r = run_mrtool("build", "r.toml", "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "pits.ao" in _built(r.stderr)
    for name in ("m.png", "look.png", "m_hz_0.png", "m_hz_1.png", "m_curv.exr"):
        assert (out / name).read_bytes() == before[name], name
    flipped = maps.decode_normal(io.read_image(out / "m_bent.png").pixels)
    assert np.abs(flipped - want.bent_normal).max() < 1e-4

    # dropping every extra key gives the plain AO bake back: the very bytes of a recipe that never had them
    plain = ONE_LAYER.split('bent_normal = ')[0] + '[previews.look]\nmaterial = "m"\nout = "out/look.png"\n' \
        'size = [32, 32]\n'
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    (fresh / "r.toml").write_text(plain)
    assert run_mrtool("build", "r.toml", cwd=fresh).returncode == 0
    assert (fresh / "out/m.png").read_bytes() == before["m.png"]


def test_a_combined_material_gets_its_extras_from_the_combined_relief(tmp_path):
    recipe = ONE_LAYER.replace('layers = [{ source = "pits" }]',
                               'layers = [{ source = "pits" }, { source = "pits", wn = 0.5, wd = 0.5, tile = 2 }]')
    (tmp_path / "r.toml").write_text(recipe)
    kinds = _kinds(tmp_path / "r.toml")
    assert "bake_extras" in kinds and "combine" in kinds
    r = run_mrtool("build", "r.toml", "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "m.extras" in _built(r.stderr)
    relief = io.read_image(tmp_path / "out/m.png")
    s = relief.metadata["depth_scale"]  # the combined relief's own depth scale
    assert io.read_image(tmp_path / "out/m_bent.png").metadata["depth_scale"] == s
    want = ao.bake_ao_outputs(maps.depth_from_image(relief), s)
    got = maps.convert_convention(maps.decode_normal(io.read_image(tmp_path / "out/m_bent.png").pixels),
                                  "directx", "opengl")
    assert np.abs(got - want.bent_normal).max() < 1e-4
    assert np.abs(io.read_image(tmp_path / "out/m_hz_0.png").pixels - want.horizons[:, :, :4]).max() < 1e-4


def test_a_preview_can_shadow_with_the_horizon_map(tmp_path):
    look = '[previews.look]\nmaterial = "m"\nout = "out/look.png"\nsize = [32, 32]\n'
    recipe = ONE_LAYER.replace(look, look + 'light = [-0.8, 0.5, 0.34]\nshadows = "horizon"\n')
    assert 'shadows = "horizon"' in recipe
    (tmp_path / "r.toml").write_text(recipe)
    r = run_mrtool("build", "r.toml", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    got = io.read_image(tmp_path / "out/look.png")
    assert got.metadata["params"]["shadows"] == "horizon"
    cli = run_mrtool("preview", "out/m.png", "-o", "cli.png", "--size", "32x32", "--light", "-0.8,0.5,0.34",
                     "--shadows", "horizon", cwd=tmp_path)
    assert cli.returncode == 0, cli.stderr
    assert np.array_equal(got.pixels, io.read_image(tmp_path / "cli.png").pixels)
    # "ray" and "off" are the booleans' products (their cache stays); a wrong word is refused by key
    keys = {}
    for value in ("true", '"ray"', "false", '"off"'):
        (tmp_path / "k.toml").write_text(ONE_LAYER.replace(look, look + f"shadows = {value}\n"))
        keys[value] = plan(load_recipe(str(tmp_path / "k.toml"))).targets["look"].key
    assert keys["true"] == keys['"ray"'] != keys["false"] == keys['"off"']
    (tmp_path / "k.toml").write_text(ONE_LAYER.replace(look, look + 'shadows = "soft"\n'))
    bad = run_mrtool("build", "k.toml", cwd=tmp_path)
    assert bad.returncode == 1 and "previews.look.shadows" in bad.stderr and "'soft'" in bad.stderr


SHARED = ONE_LAYER.split("[previews.look]")[0] + """
[materials.plain]
layers = [{ source = "pits" }]
out = "out/plain.png"
depth_scale = 0.08
"""


def test_a_material_sharing_a_layer_with_extras_takes_its_ao_from_that_sweep(tmp_path):
    """Two materials of one layer at one depth scale, one with extra maps: the layer's AO was baked
    twice (once with the extras, once without). One sweep now gives both, whichever is planned
    first, and the plain material's bytes are those it has when built alone."""
    (tmp_path / "r.toml").write_text(SHARED)
    for order in (("m", "plain"), ("plain", "m")):
        bakes = [p for p in plan(load_recipe(str(tmp_path / "r.toml")), order).products if p.kind == "bake_ao"]
        assert len(bakes) == 1 and "bent_normal.png" in bakes[0].outputs, order
    r = run_mrtool("build", "r.toml", "plain", "m", "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert _built(r.stderr).count("pits.ao") == 1 and not any("ao@" in b for b in _built(r.stderr))
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "r.toml").write_text(SHARED)
    r = run_mrtool("build", "r.toml", "plain", cwd=alone)
    assert r.returncode == 0, r.stderr
    assert (alone / "out/plain.png").read_bytes() == (tmp_path / "out/plain.png").read_bytes()
    [bake] = [p for p in plan(load_recipe(str(alone / "r.toml")), ["plain"]).products if p.kind == "bake_ao"]
    assert bake.outputs == ("ao.exr",)   # built alone, it bakes no extras


def test_two_identical_materials_are_one_product_written_once_to_each_path(tmp_path):
    """They share one product, listed under both targets: each path was written (and reported)
    twice."""
    (tmp_path / "r.toml").write_text(SHARED.replace('bent_normal = "out/m_bent.png"\n', "")
                                     .replace('bent_normal_green = "directx"\n', "")
                                     .replace('horizons = "out/m_hz.png"\n', "")
                                     .replace('curvature = "out/m_curv.exr"\n', ""))
    r = run_mrtool("build", "r.toml", "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    wrote = [line.split()[1] for line in r.stderr.splitlines() if line.startswith("wrote ")]
    assert sorted(wrote) == ["out/m.png", "out/plain.png"], r.stderr
    assert "wrote 2 outputs" in r.stderr
    assert (tmp_path / "out/m.png").read_bytes() == (tmp_path / "out/plain.png").read_bytes()


def test_a_horizon_map_in_two_files_is_named_as_the_command_names_it(tmp_path):
    """One rule (mrtool.io.horizon_files) for `bake-ao --horizons` and a recipe: the build wrote
    `out/H_0.png` for `horizons = "out/H.PNG"` (its extension lowered), the command `H_0.PNG`."""
    (tmp_path / "r.toml").write_text(ONE_LAYER.replace('horizons = "out/m_hz.png"', 'horizons = "out/H.PNG"'))
    r = run_mrtool("build", "r.toml", "m", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    names = sorted(os.listdir(tmp_path / "out"))
    assert "H_0.PNG" in names and "H_1.PNG" in names, names
    (tmp_path / "cli").mkdir()
    assert run_mrtool("bake-ao", "out/m.png", "-o", "ao.png", "--depth-scale", "0.08", "--channel", "A",
                      "--horizons", "cli/H.PNG", cwd=tmp_path).returncode == 0
    assert sorted(os.listdir(tmp_path / "cli")) == ["H_0.PNG", "H_1.PNG"]


def test_building_one_material_then_all_rebuilds_nothing_it_made(tmp_path):
    """The plain material's AO comes from the extras sweep when both are built, from a plain bake
    when it is built alone: the same bytes, so the same product key. Otherwise `build plain` then
    `build` repacked and rewrote out/plain.png (a new mtime for make), and back and forth."""
    (tmp_path / "r.toml").write_text(SHARED)
    assert run_mrtool("build", "r.toml", "plain", cwd=tmp_path).returncode == 0
    stamp = os.stat(tmp_path / "out/plain.png").st_mtime_ns
    r = run_mrtool("build", "r.toml", "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "out/plain.png" not in [ln.split()[1] for ln in r.stderr.splitlines() if ln.startswith("wrote ")]
    assert os.stat(tmp_path / "out/plain.png").st_mtime_ns == stamp
    again = run_mrtool("build", "r.toml", "plain", "-v", cwd=tmp_path)
    assert again.returncode == 0 and "nothing to do" in again.stderr, again.stderr


def test_a_preview_alone_bakes_no_extra_maps_and_stays_built_when_the_material_comes(tmp_path):
    """`build look` (a preview of a material with extra maps) baked the material's sweep with its
    extras, which nothing it wrote needed. It bakes the plain AO now; its relief is the same product
    as the material's (keyed by the plain bake), so building the material afterwards bakes the
    extras and rebuilds nothing of the preview."""
    (tmp_path / "r.toml").write_text(ONE_LAYER)
    [bake] = [p for p in plan(load_recipe(str(tmp_path / "r.toml")), ["look"]).products if p.kind == "bake_ao"]
    assert bake.outputs == ("ao.exr",)
    r = run_mrtool("build", "r.toml", "look", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    stamp = os.stat(tmp_path / "out/look.png").st_mtime_ns
    r = run_mrtool("build", "r.toml", "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    built = _built(r.stderr)
    assert "pits.ao" in built and "look" not in built and "m" not in built, built
    assert os.stat(tmp_path / "out/look.png").st_mtime_ns == stamp
    assert (tmp_path / "out/m_bent.png").is_file()


def test_the_sweep_with_extras_writes_the_plain_bakes_ao_file_byte_for_byte(tmp_path):
    """What Product.same_as rests on: the AO file of a sweep that also makes extra maps is the
    plain bake's, metadata included (a product that reads it is keyed as if the plain bake made it)."""
    got = {}
    for target in ("m", "plain"):
        (tmp_path / target).mkdir()
        (tmp_path / target / "r.toml").write_text(SHARED)
        assert run_mrtool("build", "r.toml", target, cwd=tmp_path / target).returncode == 0
        [got[target]] = [os.path.join(dp, "ao.exr") for dp, _, fs in os.walk(tmp_path / target / ".mrtool-cache")
                         if "ao.exr" in fs]
    assert any(f.startswith("bent_normal") for f in os.listdir(os.path.dirname(got["m"])))
    assert open(got["m"], "rb").read() == open(got["plain"], "rb").read()
