"""The build engine (issue 7) with test-only steps: what is built, when, and what is reused.

The fakes (tests/pipeline_fakes.py) have the real steps' names, inputs and outputs and write small
JSON files that depend on everything they read, so these tests check the engine's decisions
exactly and in milliseconds. tests/test_pipeline_real.py runs the real steps end to end.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrtool.errors import InputError, UsageError
from mrtool.pipeline.cache import Cache
from mrtool.pipeline.depfile import depfile_text
from mrtool.pipeline.engine import BuildFailed
from mrtool.pipeline.recipe import RecipeError, parse_recipe
from mrtool.tasks.build import build
from tests import pipeline_fakes
from tests.conftest import default_sigint

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

SCENE = """
[sources.rock]
height = "tex/rock_h.png"
normal = "tex/rock_n.png"
green = "directx"
[sources.fabric]
color = "tex/fabric.png"
[sources.bumps]
synth = "pits"
size = 64
[sources.cob]
height = "tex/cob.png"
[sources.ghost]
height = "tex/does_not_exist.png"

[materials.stone]
layers = [ { source = "rock" }, { source = "fabric", wn = 0.3, wd = 0.3, tile = 4 } ]
[materials.wall]
layers = [ { source = "rock" }, { source = "bumps", wn = 0.5, wd = 0.5, tile = 2 },
           { source = "ghost", wn = 0, wd = 0 } ]
[materials.plain]
ao = "none"
layers = [ { source = "cob" } ]

[previews.teapot]
material = "stone"
mesh = "teapot"
[previews.flat]
material = "wall"
ao = false
"""

OUTS = ["out/stone.png", "out/wall.png", "out/plain.png", "out/teapot.png", "out/flat.png"]


@pytest.fixture
def fakes():
    saved = pipeline_fakes.install()
    yield
    pipeline_fakes.restore(saved)


def make_scene(folder, text=SCENE):
    os.makedirs(folder / "tex", exist_ok=True)
    for i, name in enumerate(("rock_h", "rock_n", "fabric", "cob")):
        (folder / "tex" / f"{name}.png").write_bytes(bytes([i]) * 100 + name.encode())
    (folder / "scene.toml").write_text(text)
    return folder / "scene.toml"


@pytest.fixture
def scene(tmp_path, fakes, monkeypatch):
    log = tmp_path / "log.jsonl"
    monkeypatch.setenv("MRTOOL_FAKE_LOG", str(log))
    recipe = make_scene(tmp_path / "proj")

    class Scene:
        path = recipe
        root = tmp_path / "proj"

        def build(self, *targets, **kw):
            kw.setdefault("verbosity", 0)
            before = len(pipeline_fakes.read_log(log))
            result = build(str(recipe), targets, **kw)
            result["steps"] = pipeline_fakes.read_log(log)[before:]
            return result

        def outputs(self):
            return {o: (self.root / o).read_bytes() for o in OUTS if (self.root / o).exists()}

        def edit(self, old, new):
            text = recipe.read_text()
            assert old in text
            recipe.write_text(text.replace(old, new, 1))

    return Scene()


def signature(call):
    """What a step computed (not which process or how many threads)."""
    return json.dumps({k: call[k] for k in ("step", "outputs", "params", "inputs")},
                      sort_keys=True)


def steps(result):
    return sorted((s["step"], tuple(s["outputs"])) for s in result["steps"])


# --- incremental behaviour (issue 7, "Tests and benchmark") -----------------------------------


def test_second_build_does_nothing_and_says_so(scene):
    first = scene.build()
    assert sorted(first["written"]) == sorted(OUTS)
    assert first["steps"], "the first build must run steps"
    outs = scene.outputs()
    mtimes = {o: os.stat(scene.root / o).st_mtime_ns for o in OUTS}
    second = scene.build()
    assert second["steps"] == []
    assert second["nothing_to_do"]
    assert second["written"] == []
    assert "nothing to do" in second["summary"]
    assert scene.outputs() == outs
    assert {o: os.stat(scene.root / o).st_mtime_ns for o in OUTS} == mtimes


def test_changing_one_weight_rebuilds_only_what_depends_on_it(scene):
    scene.build()
    before = scene.outputs()
    scene.edit("wn = 0.3, wd = 0.3", "wn = 0.3, wd = 0.5")
    result = scene.build()
    # stone's combine and the preview of stone; its layers' normals/AO/pack are reused
    assert steps(result) == [("combine", ("relief",)), ("preview", ("image",))]
    assert sorted(result["written"]) == ["out/stone.png", "out/teapot.png"]
    after = scene.outputs()
    for o in ("out/wall.png", "out/plain.png", "out/flat.png"):
        assert after[o] == before[o]
    assert after["out/stone.png"] != before["out/stone.png"]


def test_derive_plateaus_in_a_layer_rederives_that_photo_only(scene):
    scene.build()
    scene.edit('{ source = "fabric", wn = 0.3', '{ source = "fabric", derive = { plateaus = false }, wn = 0.3')
    result = scene.build()
    derives = [s for s in result["steps"] if s["step"] == "derive"]
    assert len(derives) == 1 and derives[0]["params"]["plateaus"] is False
    # the photo's derive and what reads it; rock's layer and the other materials are reused
    assert [s for s, _ in steps(result)] == ["bake_ao", "combine", "derive", "pack", "preview"]
    assert sorted(result["written"]) == ["out/stone.png", "out/teapot.png"]


def test_deleting_one_output_rebuilds_only_that(scene):
    scene.build()
    before = scene.outputs()
    os.unlink(scene.root / "out/wall.png")
    result = scene.build()
    assert result["steps"] == []            # restored from the cache, nothing recomputed
    assert result["written"] == ["out/wall.png"]
    assert scene.outputs() == before


def test_modified_output_is_detected_and_restored(scene):
    scene.build()
    before = scene.outputs()
    (scene.root / "out/plain.png").write_bytes(b"edited by hand")
    result = scene.build()
    assert result["written"] == ["out/plain.png"]
    assert scene.outputs() == before


def test_zero_weight_layers_are_never_read(scene):
    # materials.wall has a layer on a missing file with wn = wd = 0: the build must not look at it
    result = scene.build("wall")
    assert "out/wall.png" in result["written"]
    read = {i for s in result["steps"] for i in s["inputs"]}
    assert read  # steps ran
    deps = (scene.root / "d.d")
    build(str(scene.path), ["wall"], depfile=str(deps), verbosity=0)
    assert "does_not_exist" not in deps.read_text()
    assert "cob.png" not in deps.read_text()


def test_ao_is_not_baked_when_nothing_reads_it(scene):
    plain = scene.build("plain")        # ao = "none"
    assert "bake_ao" not in {s["step"] for s in plain["steps"]}
    flat = scene.build("flat")          # a preview with ao = false of a material with AO
    assert "bake_ao" not in {s["step"] for s in flat["steps"]}
    wall = scene.build("wall")          # the material itself needs AO
    assert {s["step"] for s in wall["steps"]} >= {"bake_ao"}


def test_rebake_reads_no_layer_ao(scene):
    scene.edit('layers = [ { source = "rock" }, { source = "fabric"',
               'ao = "rebake"\nlayers = [ { source = "rock" }, { source = "fabric"')
    result = scene.build("stone")
    assert "bake_ao" not in {s["step"] for s in result["steps"]}
    assert [s["params"]["ao"] for s in result["steps"] if s["step"] == "combine"] == ["rebake"]


def test_shared_layer_is_computed_once(scene):
    result = scene.build("stone", "wall")
    # rock is in both materials: its normal map is given, its AO and its pack are shared
    rock_ao = [s for s in result["steps"] if s["step"] == "bake_ao"
               and s["params"]["height"] is True and "depth" in s["inputs"]]
    packs = [s for s in result["steps"] if s["step"] == "pack"]
    assert len(packs) == 3      # rock (shared), fabric, bumps
    assert len(rock_ao) == 1


def test_only_requested_targets_are_built(scene):
    result = scene.build("plain")
    assert result["written"] == ["out/plain.png"]
    assert steps(result) == [("pack", ("relief",))]   # the normals are the depth's own: the pack's
    assert not (scene.root / "out/stone.png").exists()


def test_unknown_target_is_a_usage_error(scene):
    with pytest.raises(UsageError, match="target 'stonee' is not declared.*stone, wall"):
        scene.build("stonee")


def test_truncated_cache_entry_is_rebuilt(scene):
    clean = scene.build()
    before = scene.outputs()
    cache = Cache(str(scene.root / ".mrtool-cache"))
    # truncate the cached relief of the fabric layer, then change stone's weights so that it is
    # needed again
    fabric_pack = [s for s in clean["steps"] if s["step"] == "pack"]
    assert fabric_pack
    entries = _entries(cache)
    victim = next(e for e in entries if _manifest(e)["name"] == "fabric.relief")
    f = os.path.join(victim, "relief.exr")
    size = os.path.getsize(f)
    with open(f, "r+b") as fh:
        fh.truncate(size // 2)
    scene.edit("wn = 0.3, wd = 0.3", "wn = 0.3, wd = 0.5")
    result = scene.build("stone")
    assert ("pack", ("relief",)) in steps(result)
    assert "fabric.relief" in result["built"]
    assert os.path.getsize(f) == size
    scene.edit("wn = 0.3, wd = 0.5", "wn = 0.3, wd = 0.3")
    scene.build()
    assert scene.outputs() == before


def test_corrupt_cache_entry_same_size_is_detected(scene):
    scene.build("plain")
    cache = Cache(str(scene.root / ".mrtool-cache"))
    victim = next(e for e in _entries(cache) if _manifest(e)["name"] == "plain")
    f = os.path.join(victim, "relief.png")
    data = bytearray(open(f, "rb").read())
    data[5] ^= 0xFF
    open(f, "wb").write(bytes(data))
    os.unlink(scene.root / "out/plain.png")
    result = scene.build("plain")
    assert [s["step"] for s in result["steps"]] == ["pack"]
    assert (scene.root / "out/plain.png").read_bytes() != bytes(data)


def _entries(cache):
    out = []
    for d in os.listdir(cache.objects):
        for k in os.listdir(os.path.join(cache.objects, d)):
            out.append(os.path.join(cache.objects, d, k))
    return out


def _manifest(entry):
    with open(os.path.join(entry, "manifest.json")) as f:
        return json.load(f)


def test_force_rebuilds_everything_needed(scene):
    scene.build("plain")
    result = scene.build("plain", force=True)
    assert steps(result) == [("pack", ("relief",))]


def test_outputs_do_not_depend_on_where_the_project_lives_or_on_jobs(scene, tmp_path):
    scene.build(jobs=1)
    other = make_scene(tmp_path / "elsewhere")
    build(str(other), jobs=2, verbosity=0)
    for o in OUTS:
        assert (scene.root / o).read_bytes() == (tmp_path / "elsewhere" / o).read_bytes()


# --- dry run --------------------------------------------------------------------------------


def test_dry_run_says_what_and_why_and_builds_nothing(scene):
    fresh = scene.build(dry_run=True)
    assert fresh["steps"] == []
    assert not (scene.root / "out").exists()
    assert not (scene.root / ".mrtool-cache").exists()
    assert all("new" in " ".join(i["why"]) for i in fresh["plan"] if i["action"] == "build")
    scene.build()
    scene.edit("wn = 0.3, wd = 0.3", "wn = 0.3, wd = 0.5")
    (scene.root / "tex/cob.png").write_bytes(b"changed")
    result = scene.build(dry_run=True)
    assert result["steps"] == []
    text = result["summary"]
    assert "would build stone (combine) [materials.stone]: parameter layers[1].wd 0.3 -> 0.5" \
        in text
    assert "input tex/cob.png changed" in text
    assert "would build teapot (preview) [previews.teapot]: stone changed" in text
    assert "wall" not in text.replace("would write", "")  # wall's cob layer has weight 0
    os.unlink(scene.root / "out/flat.png")
    assert "would write out/flat.png from the cache: out/flat.png is missing" in \
        scene.build(dry_run=True)["summary"]


# --- failures ------------------------------------------------------------------------------


def test_a_failing_step_names_product_and_key_and_keeps_finished_work(scene, monkeypatch):
    log = os.environ["MRTOOL_FAKE_LOG"]
    monkeypatch.setenv("MRTOOL_FAKE_FAIL", "fabric.png")
    with pytest.raises(BuildFailed, match=r"building fabric\.derive \(materials\.stone\.layers\[1\]\)"
                                          r" failed: .*fabric\.png: fake failure") as info:
        scene.build("stone", "plain")
    assert info.value.exit_code == 1
    assert not (scene.root / "out/stone.png").exists()
    finished = [signature(c) for c in pipeline_fakes.read_log(log)]
    assert finished, "the steps before the failure ran"
    monkeypatch.delenv("MRTOOL_FAKE_FAIL")
    again = scene.build("stone", "plain")
    # what finished before the failure is not computed again
    assert not {signature(c) for c in again["steps"]} & set(finished)
    assert sorted(again["written"]) == ["out/plain.png", "out/stone.png"]


@pytest.mark.parametrize("jobs", [1, 2])
def test_keep_going_builds_everything_that_does_not_need_the_failed_step(scene, monkeypatch, jobs):
    """make -k for recipes: fabric's photo fails; stone and its teapot need it, plain and wall and
    flat do not. Without the flag the build stops starting steps at the failure."""
    import io as _io

    monkeypatch.setenv("MRTOOL_FAKE_FAIL", "fabric.png")
    stream = _io.StringIO()
    with pytest.raises(BuildFailed) as info:
        build(str(scene.path), (), verbosity=0, keep_going=True, jobs=jobs, stream=stream)
    message = str(info.value)
    assert message.startswith("1 step failed (fabric.derive); not made: out/stone.png, out/teapot.png; "
                              "the rest is done (3 written, 0 up to date)"), message
    assert info.value.exit_code == 1
    # the failure was said when it happened, whatever the verbosity, with the photo as the recipe names it
    assert "mrtool: error: building fabric.derive (materials.stone.layers[1]) failed: tex/fabric.png: fake failure " \
           "(going on: --keep-going)" in stream.getvalue()
    assert sorted(p.name for p in (scene.root / "out").iterdir()) == ["flat.png", "plain.png", "wall.png"]
    # the rest is kept: a build after the photo is fixed makes only what was missing
    monkeypatch.delenv("MRTOOL_FAKE_FAIL")
    again = scene.build()
    assert sorted(again["written"]) == ["out/stone.png", "out/teapot.png"]
    assert not [s for s in again["steps"] if s["step"] == "synth"]


def test_missing_input_names_the_file_and_key(scene):
    os.unlink(scene.root / "tex/cob.png")
    # the recipe, the key that gives the file, the file, and what needs it
    with pytest.raises(InputError, match=r"^recipe scene\.toml: sources\.cob\.height .*cob\.png: no such file "
                                         r"\(needed by materials\.plain\.layers\[0\] depth\)$"):
        scene.build("plain")


# --- recipe validation ------------------------------------------------------------------------


BASE = {"sources": {"a": {"height": "a.png"}},
        "materials": {"m": {"layers": [{"source": "a"}]}}}


def _with(path, value):
    import copy

    data = copy.deepcopy(BASE)
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if k.isdigit() else node.setdefault(k, {})
    node[keys[-1]] = value
    return data


def test_an_output_folder_that_is_a_file_is_blamed_on_build_out(tmp_path):
    # it was found by the first material's output and named materials.m.out, without the recipe
    (tmp_path / "in.png").write_bytes(b"x")
    with pytest.raises(RecipeError, match=r"recipe scene\.toml: build\.out: 'in\.png' is a file, not a folder"):
        parse_recipe(_with("build.out", "in.png"), str(tmp_path / "scene.toml"))


@pytest.mark.parametrize("path,value,message", [
    ("materials.m.layers.0.wd", -1, r"materials\.m\.layers\[0\]\.wd: must be >= 0"),
    ("materials.m.layers.0.tile", 0, r"materials\.m\.layers\[0\]\.tile: must be >= 0\.0001"),
    ("materials.m.layers.0.tile", 1e9, r"materials\.m\.layers\[0\]\.tile: must be <= 10000"),
    ("materials.m.layers.0.tile", 2.5, r"materials\.m\.layers\[0\]\.tile: 2\.5 is not a whole number.*"
                                       r"allow_seams = true in \[materials\.m\]"),
    ("materials.m.layers.0.source", "b", r"unknown source 'b'; declared sources: a"),
    ("materials.m.layers.0.wieght", 1, r"materials\.m\.layers\[0\]: unknown key 'wieght'; "
                                       r"allowed here: derive, source, tile, wd, wn"),
    ("materials.m.bits", 32, r"materials\.m\.bits: 32 is not allowed; allowed: 8, 16"),
    ("materials.m.bits", "float", r"a \.png file cannot hold float pixels; allowed for "
                                  r"\.png: 8, 16"),
    # the writer's own table: a TIFF holds 8, 16 and float, not half (accepted here once, refused at the write)
    ("materials.m", {"layers": [{"source": "a"}], "out": "out/m.tif", "bits": "half"},
     r"a \.tif file cannot hold half pixels; allowed for \.tif: 8, 16, float"),
    ("materials.m.ao", "max", r"materials\.m\.ao: 'max' is not allowed; allowed: multiply, min, "
                              r"rebake, none"),
    ("materials.m.depth_scale", "big", r"materials\.m\.depth_scale: must be a number"),
    ("materials.m.out", "out/m.bmp", r"unsupported extension"),
    ("materials.m.layers", [], r"needs at least one layer"),
    ("sources.a.depth", "b.png", r"sources\.a: give either depth .* or height"),
    ("sources.a.green", "y-", r"sources\.a\.green: 'y-' is not allowed; allowed: opengl, directx"),
    ("sources.a.green", "directx", r"sources\.a\.green: green is the convention of the source's normal map, and "
                                   r"it gives none"),
    ("materials.m.layers.0.derive", {"preset": "stone"}, r"materials\.m\.layers\[0\]\.derive: source 'a' gives its "
                                                         r"relief \(depth\), so nothing is derived"),
    ("materials.m.bent_normal_green", "directx", r"materials\.m\.bent_normal_green: is the convention of the bent "
                                                 r"normal map, and the material writes none"),
    ("sources.a.synth", "bricks", r"sources\.a: gives its relief twice \(depth and synth\)"),
    ("sources.a.make_tileable", "yes", r"sources\.a\.make_tileable: must be true or false"),
    ("previews.p", {"material": "x"}, r"previews\.p\.material: unknown material 'x'"),
    ("previews.p", {"material": "m", "color": "a"}, r"previews\.p\.color: source 'a' gives no colour photo "
                                                    r"\(no color key\); sources with one: \(none\)"),
    ("materials.m.color", "a", r"materials\.m\.color: source 'a' gives no colour photo"),
    ("previews.p", {"material": "m", "mesh": "cone"}, r"previews\.p\.mesh: 'cone' is neither"),
    ("previews.p", {"material": "m", "size": [64]}, r"previews\.p\.size: must be a list of 2"),
    # sizes past what the commands make are refused when the recipe is read, not mid-build
    ("previews.p", {"material": "m", "size": [16385, 8]}, r"previews\.p\.size: must be <= 16384, got \[16385, 8\]"),
    ("previews.p", {"material": "m", "size": [8, 0]}, r"previews\.p\.size: must be >= 1"),
    # what the preview step would refuse after the material was built is refused when the recipe is read
    ("previews.p", {"material": "m", "tile": 1e-100}, r"previews\.p\.tile: must be >= 0\.0001"),
    ("previews.p", {"material": "m", "spp": 5}, r"previews\.p\.spp: 5 is not allowed; a square number of samples: 1, 4, 9"),
    ("previews.p", {"material": "m", "fov": 175}, r"previews\.p\.fov: fov 175: must be 0\.5 to 170 degrees"),
    # 17 G samples (about 640 GiB): more than any machine this runs on has
    ("previews.p", {"material": "m", "size": [16384, 16384], "spp": 64},
     r"previews\.p\.size: size 16384x16384 at spp 64 \(17\.2 G samples, about 640 GiB\): more than this "
     r"machine's \d+ GiB of memory; lower size or spp"),
    ("previews.p", {"material": "m", "light": [0, 0, 0]}, r"previews\.p\.light: light \(0, 0, 0\): must be a non-zero finite vector"),
    ("previews.p", {"material": "m", "eye": [1, 1, 1], "target": [1, 1, 1]},
     r"previews\.p\.target: eye and target are the same point \(1, 1, 1\); the camera needs a direction"),
    ("previews.p", {"material": "m", "eye": [0, 0, 3], "target": [0, 0, 0], "up": [0, 0, 2]},
     r"previews\.p\.up: up \(0, 0, 2\) is parallel to the view direction \(target - eye\); give another up"),
    ("materials.m.size", 20000, r"materials\.m\.size: must be <= 16384"),
    ("materials.m.bake", {"directions": 2}, r"materials\.m\.bake\.directions: must be >= 3"),
    ("materials.m.derive", {"preset": "nope"}, r"materials\.m\.derive\.preset: 'nope' is not allowed; allowed: "
                                               r"default, stone"),
    ("materials.m.derive", {"detail": {"tiny": 1}}, r"materials\.m\.derive\.detail: unknown key 'tiny'; allowed "
                                                    r"here: fine, huge, large, medium$"),
    ("materials.m.derive", {"detail": {"fine": 0, "medium": 0, "large": 0, "huge": 0}},
     r"materials\.m\.derive\.detail: all band weights are 0"),
    ("materials.m.bake", {"directions": 5000}, r"materials\.m\.bake\.directions: must be <= 4096"),
    ("sources.b", {"synth": "pits", "size": 100000}, r"sources\.b\.size: must be <= 16384"),
    ("sources.b", {"synth": "pits", "seed": 3}, r"sources\.b\.seed: only noise is random; synth 'pits' has no seed"),
    ("sources.b", {"synth": "noise", "seed": -1}, r"sources\.b\.seed: must be >= 0"),
    ("build.schema", 2, r"build\.schema: schema 2 is not supported"),
    # outputs in the cache folder (tagged for backup tools to skip, and clearable) were accepted
    ("build.cache", "out", r"build\.out: 'out' lies in the cache folder .*backup tools skip it"),
    ("materials.m.out", ".mrtool-cache/m.png", r"materials\.m\.out: '\.mrtool-cache/m\.png' lies in the cache"),
    ("colour", 1, r"unknown key 'colour'; allowed here: build, materials, previews, sources"),
])
def test_validation_errors_name_the_key_and_what_is_allowed(tmp_path, path, value, message):
    with pytest.raises(RecipeError, match=message):
        parse_recipe(_with(path, value), str(tmp_path / "scene.toml"))


@pytest.mark.parametrize("source,message", [
    ({"height": "a.png", "normal": "n.png"}, r"sources\.a\.make_tileable: make_tileable makes the colour and the "
                                             r"depth tile, not a normal map: drop normal \(the normals are then"),
    ({"height": "a.png", "ao": "ao.png"}, r"not a ao map: drop ao \(the AO is then computed"),
    ({"synth": "pits"}, r"sources\.a\.make_tileable: a synthetic map tiles already; drop make_tileable"),
    ({"relief": "r.png"}, r"a packed relief's normals cannot be made to tile .*mrtool make-tileable"),
])
def test_make_tileable_refuses_maps_it_cannot_make_tile(tmp_path, source, message):
    data = {"sources": {"a": {**source, "make_tileable": True}},
            "materials": {"m": {"layers": [{"source": "a"}]}}}
    with pytest.raises(RecipeError, match=message):
        parse_recipe(data, str(tmp_path / "scene.toml"))


@pytest.mark.parametrize("where", ["material", "layer"])
def test_make_tileable_with_derive_wrap_false_is_a_contradiction(tmp_path, where):
    layer = {"source": "a"}
    data = {"sources": {"a": {"color": "a.png", "make_tileable": True}}, "materials": {"m": {"layers": [layer]}}}
    if where == "material":
        data["materials"]["m"]["derive"] = {"wrap": False}
    else:
        layer["derive"] = {"wrap": False}
    with pytest.raises(RecipeError, match=r"materials\.m\.layers\[0\].*: sources\.a sets make_tileable, so its "
                                          r"photo tiles; derive\.wrap = false would mirror it"):
        parse_recipe(data, str(tmp_path / "scene.toml"))


def test_a_one_layer_material_with_a_size_is_resampled_to_it(scene):
    """`size` on a material of one layer tiled once was ignored (the layer was packed straight into
    the output at its own size): it now goes through combine, which resamples."""
    scene.edit('[materials.plain]\nao = "none"', '[materials.plain]\nao = "none"\nsize = 32')
    result = scene.build("plain")
    combine = [s for s in result["steps"] if s["step"] == "combine"]
    assert len(combine) == 1 and combine[0]["params"]["size"] == 32
    assert combine[0]["params"]["layers"] == [{"wn": 1.0, "wd": 1.0, "tile": 1.0}]
    scene.edit("size = 32\n", "")
    again = scene.build("plain")
    assert [s["step"] for s in again["steps"]] == ["pack"]   # no size: packed straight


def test_ao_rescale_reaches_the_pack_of_a_source_with_an_ao_file(scene):
    """An AO file may be baked at another depth scale than the material's: with ao_rescale the pack
    applies Eq. 6 (pack --ao-rescale); a baked AO is at the material's scale already."""
    (scene.root / "tex" / "rock_ao.png").write_bytes(b"ao")
    scene.edit('green = "directx"', 'green = "directx"\nao = "tex/rock_ao.png"')
    scene.edit("[materials.stone]", "[materials.stone]\nao_rescale = true")
    packs = {s["inputs"]["depth"].split("/")[-1]: s["params"] for s in scene.build("stone")["steps"]
             if s["step"] == "pack"}
    assert packs["rock_h.png"]["ao_rescale"] is True
    assert all("ao_rescale" not in p for name, p in packs.items() if name != "rock_h.png")


def test_normals_from_depth_over_a_given_normal_map_is_not_ignored_for_one_layer(scene):
    """rock gives an artist's normal map; `normals = "from-depth"` asks for the depth's own: the
    one-layer material used to be packed straight with the artist's map."""
    scene.edit("[previews.teapot]", '[materials.one]\nnormals = "from-depth"\nao = "none"\n'
                                    'layers = [ { source = "rock" } ]\n[previews.teapot]')
    result = scene.build("one")
    combine = [s for s in result["steps"] if s["step"] == "combine"]
    assert len(combine) == 1 and combine[0]["params"]["normals"] == "from-depth"
    # a source without a normal map gets the depth's normals either way: packed straight
    scene.edit('[materials.one]\nnormals = "from-depth"\nao = "none"\nlayers = [ { source = "rock" } ]',
               '[materials.one]\nnormals = "from-depth"\nao = "none"\nlayers = [ { source = "cob" } ]')
    assert "combine" not in [s["step"] for s in scene.build("one")["steps"]]


def test_make_tileable_feeds_derive_and_the_preview_colour_once(scene):
    scene.edit("[sources.fabric]\ncolor = \"tex/fabric.png\"",
               "[sources.fabric]\ncolor = \"tex/fabric.png\"\nmake_tileable = true")
    scene.edit("[sources.cob]\nheight = \"tex/cob.png\"",
               "[sources.cob]\nheight = \"tex/cob.png\"\nmake_tileable = true")
    scene.edit('[previews.flat]\nmaterial = "wall"', '[previews.flat]\nmaterial = "wall"\ncolor = "fabric"')
    result = scene.build()
    tiled = [s for s in result["steps"] if s["step"] == "make_tileable"]
    # one per file: fabric's photo (read by derive and by both previews' colour) and cob's height
    assert sorted(s["params"]["kind"] for s in tiled) == ["color", "height"]
    assert all(s["params"]["bits"] == "float" for s in tiled)
    photo = next(s for s in tiled if s["params"]["kind"] == "color")
    assert photo["inputs"] == {"image": str(scene.root / "tex" / "fabric.png")}
    made = {s["params"]["kind"]: s["outputs"] for s in tiled}
    assert made == {"color": ["image"], "height": ["image"]}
    derive = next(s for s in result["steps"] if s["step"] == "derive")
    assert derive["inputs"]["color"].endswith("image.exr") and ".mrtool-cache" in derive["inputs"]["color"]
    previews = [s for s in result["steps"] if s["step"] == "preview"]
    assert len(previews) == 2 and all(s["inputs"]["color"] == derive["inputs"]["color"] for s in previews)
    # cob's height is read from the tiled map by its pack, which makes its normals (plain has no AO)
    cob = [s for s in result["steps"] if s["step"] == "pack" and s["params"].get("height")
           and s["inputs"]["depth"].endswith("image.exr")]
    assert len(cob) == 1 and "normal" not in cob[0]["inputs"]
    # turning it off goes back to the file itself, and rebuilds only what read the tiled maps
    scene.edit("color = \"tex/fabric.png\"\nmake_tileable = true", "color = \"tex/fabric.png\"")
    why = scene.build(dry_run=True)["summary"]
    assert "would build fabric.derive (derive) [materials.stone.layers[1]]: new input tex/fabric.png; " \
           "no longer reads fabric.color.tileable" in why
    # the pack reads derive's depth and its normal: one product, named once
    assert "would build fabric.relief (pack) [materials.stone.layers[1]]: fabric.ao changed; fabric.derive " \
           "changed\n" in why
    again = scene.build()
    assert not [s for s in again["steps"] if s["step"] == "make_tileable"]
    derive = next(s for s in again["steps"] if s["step"] == "derive")
    assert derive["inputs"]["color"] == str(scene.root / "tex" / "fabric.png")
    assert not [s for s in again["steps"] if s["step"] == "pack" and s["params"].get("height")]  # cob: as it was


def test_fractional_tiles_pass_with_allow_seams(tmp_path):
    data = _with("materials.m.layers.0.tile", 2.5)
    data["materials"]["m"]["allow_seams"] = True
    assert parse_recipe(data, str(tmp_path / "r.toml")).materials["m"].layers[0].tile == 2.5


def test_all_zero_weights_is_an_error(tmp_path):
    data = _with("materials.m.layers.0.wn", 0)
    with pytest.raises(RecipeError, match="wn of all layers are 0: Eq. 1"):
        parse_recipe(data, str(tmp_path / "r.toml"))


def test_paths_are_relative_to_the_recipe_folder(tmp_path):
    r = parse_recipe(BASE, str(tmp_path / "sub" / "r.toml"))
    assert r.sources["a"].depth == str(tmp_path / "sub" / "a.png")
    assert r.sources["a"].height is True
    assert r.materials["m"].out == str(tmp_path / "sub" / "out" / "m.png")
    assert r.cache == str(tmp_path / "sub" / ".mrtool-cache")


# --- depfile ------------------------------------------------------------------------------


def test_depfile_lists_recipe_and_every_input_with_phony_rules(scene, monkeypatch):
    monkeypatch.chdir(scene.root)
    scene.build("stone", depfile="stone.d")
    text = (scene.root / "stone.d").read_text()
    head, _, rest = text.partition("\n\n")
    assert head.startswith("out/stone.png:")
    for dep in ("scene.toml", "tex/rock_h.png", "tex/rock_n.png", "tex/fabric.png"):
        assert f"  {dep}" in head
        assert f"\n{dep}:" in "\n" + rest
    assert "cob" not in text


def test_depfile_of_a_material_with_extra_maps_lists_the_recipe(scene, monkeypatch):
    """The recipe is the first prerequisite whatever the material writes: reading the extras'
    paths once replaced the recipe's own path (the depfile then named out/c.png, the state file
    was named after it, and make never reran a rule on a recipe edit)."""
    monkeypatch.chdir(scene.root)
    scene.edit('[materials.plain]\nao = "none"', '[materials.plain]\nao = "none"\ncurvature = "out/c.png"')
    from mrtool.pipeline.recipe import load_recipe

    assert load_recipe(str(scene.path)).path == str(scene.path)
    scene.build("plain", depfile="plain.d")
    head = (scene.root / "plain.d").read_text().partition("\n\n")[0]
    # one rule per output (make reruns only what an input feeds), the recipe first in each
    assert head.splitlines()[:2] == ["out/c.png: \\", "  scene.toml \\"]
    assert "out/plain.png: \\" in head.splitlines()
    assert [os.path.basename(f).split("-")[0] for f in os.listdir(scene.root / ".mrtool-cache" / "state")
            if f.endswith(".json")] == ["scene"]


def test_depfile_escapes_for_make_and_is_relative_to_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path / "..")
    here = tmp_path.name
    text = depfile_text([(str(tmp_path / "o" / "a b.png"),
                          [str(tmp_path / "c$d.png"), str(tmp_path.parent.parent / "e#f.png")])])
    assert text.splitlines()[0] == f"{here}/o/a\\ b.png: \\"
    assert f"  {here}/c$$d.png" in text and "  ../e\\#f.png" in text


# --- properties ---------------------------------------------------------------------------


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(w=st.lists(st.floats(0.05, 4.0, allow_nan=False), min_size=2, max_size=2),
       tile=st.sampled_from([1, 2, 2.5]))
def test_rebuild_is_a_noop_and_int_or_float_spelling_does_not_matter(tmp_path, fakes, w, tile):
    folder = tmp_path / f"p{abs(hash((tuple(w), tile)))}"
    text = SCENE.replace("wn = 0.3, wd = 0.3, tile = 4", f"wn = {w[0]}, wd = {w[1]}, tile = {tile}")
    if not float(tile).is_integer():  # a fractional tile factor needs the material's consent
        text = text.replace("[materials.stone]\n", "[materials.stone]\nallow_seams = true\n")
    recipe = make_scene(folder, text)
    first = build(str(recipe), ["stone"], verbosity=0)
    assert first["written"] == ["out/stone.png"]
    assert build(str(recipe), ["stone"], verbosity=0)["nothing_to_do"]
    if float(tile).is_integer():   # tile = 2 and tile = 2.0 are the same product
        recipe.write_text(text.replace(f"tile = {tile}", f"tile = {float(tile)}"))
        assert build(str(recipe), ["stone"], verbosity=0)["nothing_to_do"]


# --- interruption and concurrency (real processes) ----------------------------------------

DRIVER = textwrap.dedent("""
    import sys
    sys.path[:0] = [{root!r}]
    from tests import pipeline_fakes
    pipeline_fakes.install()
    from mrtool.errors import MrtoolError
    from mrtool.tasks.build import build
    try:
        r = build(sys.argv[1], jobs=int(sys.argv[2]), verbosity=0)
    except MrtoolError as exc:
        print("error:", exc)
        sys.exit(exc.exit_code)
    print(r["summary"])
""")


def _driver(tmp_path):
    path = tmp_path / "driver.py"
    path.write_text(DRIVER.format(root=ROOT, tests=HERE))
    return path


@pytest.mark.parametrize("jobs,sig", [(1, signal.SIGTERM), (2, signal.SIGTERM), (2, signal.SIGINT)])
def test_sigterm_mid_build_then_rerun_gives_a_clean_build(tmp_path, jobs, sig):
    driver = _driver(tmp_path)
    env = {**os.environ, "MRTOOL_FAKE_SLEEP": "0.3", "MRTOOL_FAKE_LOG": str(tmp_path / "log")}
    killed = make_scene(tmp_path / "killed")
    proc = subprocess.Popen([sys.executable, str(driver), str(killed), str(jobs)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    objects = tmp_path / "killed" / ".mrtool-cache" / "objects"
    deadline = time.time() + 20
    while time.time() < deadline:   # wait until some products are committed, then kill
        if objects.exists() and sum(len(os.listdir(objects / d)) for d in os.listdir(objects)) >= 3:
            break
        time.sleep(0.02)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + sig, (out, err)
    assert f"interrupted by {signal.Signals(sig).name}" in out
    assert "Traceback" not in err
    # nothing half-written: each output present is complete, no temp files beside them
    out_dir = tmp_path / "killed" / "out"
    leftovers = [n for n in os.listdir(out_dir) if n.startswith(".")] if out_dir.exists() else []
    assert leftovers == []
    env.pop("MRTOOL_FAKE_SLEEP")
    rerun = subprocess.run([sys.executable, str(driver), str(killed), str(jobs)], env=env,
                           capture_output=True, text=True, timeout=60)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    clean = make_scene(tmp_path / "clean")
    subprocess.run([sys.executable, str(driver), str(clean), "1"], env=env, check=True,
                   capture_output=True, timeout=60)
    for o in OUTS:
        assert (tmp_path / "killed" / o).read_bytes() == (tmp_path / "clean" / o).read_bytes()
    assert os.listdir(tmp_path / "killed" / ".mrtool-cache" / "tmp") == []


def test_two_builds_of_one_recipe_at_once(tmp_path):
    driver = _driver(tmp_path)
    log = tmp_path / "log"
    env = {**os.environ, "MRTOOL_FAKE_SLEEP": "0.05", "MRTOOL_FAKE_LOG": str(log)}
    recipe = make_scene(tmp_path / "proj")
    procs = [subprocess.Popen([sys.executable, str(driver), str(recipe), "2"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    for p in procs:
        out, err = p.communicate(timeout=60)
        assert p.returncode == 0, out + err
    # the per-key lock: every product computed once in all, the other build reused it
    calls = pipeline_fakes.read_log(log)
    keys = [signature(c) for c in calls]
    assert len(keys) == len(set(keys))
    clean = make_scene(tmp_path / "clean")
    subprocess.run([sys.executable, str(driver), str(clean), "1"], env=env, check=True,
                   capture_output=True, timeout=60)
    for o in OUTS:
        assert (tmp_path / "proj" / o).read_bytes() == (tmp_path / "clean" / o).read_bytes()
    again = subprocess.run([sys.executable, str(driver), str(recipe), "1"], env=env,
                           capture_output=True, text=True, timeout=60)
    assert "nothing to do" in again.stdout


# --- what the user sees -------------------------------------------------------------------


class _Tty:
    def __init__(self):
        self.text = ""

    def isatty(self):
        return True

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_on_a_terminal_is_one_redrawn_line_then_cleared(scene):
    tty = _Tty()
    result = build(str(scene.path), ["stone"], stream=tty, verbosity=1)
    assert "mrtool build: [" in tty.text and "building " in tty.text
    assert "\n" not in tty.text                 # redrawn in place, never scrolled
    assert tty.text.endswith("\r\033[K")        # and cleared before the summary line
    assert result["summary"].startswith("mrtool build: built ")


def test_quiet_prints_nothing_and_verbose_one_line_per_product(scene):
    tty = _Tty()
    build(str(scene.path), ["plain"], stream=tty, verbosity=0)
    assert tty.text == ""
    log = _Tty()
    log.isatty = lambda: False
    result = build(str(scene.path), ["stone"], stream=log, verbosity=2)
    lines = log.text.splitlines()
    assert len([x for x in lines if x.startswith("built ")]) == len(result["built"])
    assert "wrote out/stone.png" in lines


def test_an_output_may_not_overwrite_an_input(tmp_path):
    data = _with("materials.m.out", "a.png")
    with pytest.raises(RecipeError, match=r"materials\.m\.out: .*a\.png is the input "
                                          r"sources\.a\.depth"):
        parse_recipe(data, str(tmp_path / "r.toml"))


@pytest.mark.parametrize("threads,jobs,makeflags,per_process", [
    (4, 2, "", 2),       # the --threads total shared out
    (2, 3, "", 1),       # never below one
    (None, 2, "-j2", 1),  # under make -j: one thread per process (the foundation's rule)
])
def test_threads_per_process_keep_the_total_within_the_rule(scene, monkeypatch, threads, jobs,
                                                             makeflags, per_process):
    from mrtool import threads as rule

    monkeypatch.setenv("MAKEFLAGS", makeflags)
    monkeypatch.delenv("MRTOOL_THREADS", raising=False)
    monkeypatch.setattr(rule, "_current", None)
    result = scene.build("stone", "wall", jobs=jobs, threads=threads)
    assert {s["threads"] for s in result["steps"]} == {per_process}
    # they ran in worker processes (how the pool spreads them over its workers is its business)
    assert os.getpid() not in {s["pid"] for s in result["steps"]}


@settings(max_examples=8, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.permutations(["stone", "wall", "plain", "teapot", "flat"]),
       first=st.integers(1, 4))
def test_building_targets_in_any_order_gives_the_same_bytes(tmp_path_factory, fakes, order, first):
    ref_dir = tmp_path_factory.mktemp("ref")
    build(str(make_scene(ref_dir)), verbosity=0)
    folder = tmp_path_factory.mktemp("parts")
    recipe = make_scene(folder)
    build(str(recipe), order[:first], verbosity=0)
    rest = build(str(recipe), order[first:], verbosity=0)
    assert sorted(rest["written"]) == sorted(OUTS[i] for i in range(5)
                                             if OUTS[i].split("/")[1][:-4] in order[first:])
    assert build(str(recipe), verbosity=0)["nothing_to_do"]
    for o in OUTS:
        assert (folder / o).read_bytes() == (ref_dir / o).read_bytes()


SHARED_SWEEP = SCENE + """
[materials.cobx]
bent_normal = "out/cobx_bent.png"
layers = [ { source = "cob" } ]
[materials.cobp]
layers = [ { source = "cob" } ]
[previews.cobview]
material = "cobx"
"""
SHARED_OUTS = {"stone": ["out/stone.png"], "wall": ["out/wall.png"], "plain": ["out/plain.png"],
               "teapot": ["out/teapot.png"], "flat": ["out/flat.png"],
               "cobx": ["out/cobx.png", "out/cobx_bent.png"], "cobp": ["out/cobp.png"],
               "cobview": ["out/cobview.png"]}


@settings(max_examples=10, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.permutations(sorted(SHARED_OUTS)), first=st.integers(1, 7))
def test_a_products_key_does_not_depend_on_what_else_is_built(tmp_path_factory, fakes, order, first):
    """Products shared between targets (one AO sweep for cobp and cobx's extra maps; the preview's
    relief, made with or without the extras) are the same products whichever targets a build
    names: building some, then the rest, then all, writes each output once and rebuilds nothing."""
    ref_dir = tmp_path_factory.mktemp("ref")
    build(str(make_scene(ref_dir, SHARED_SWEEP)), verbosity=0)
    folder = tmp_path_factory.mktemp("parts")
    recipe = make_scene(folder, SHARED_SWEEP)
    build(str(recipe), order[:first], verbosity=0)
    rest = build(str(recipe), order[first:], verbosity=0)
    assert sorted(rest["written"]) == sorted(o for t in order[first:] for o in SHARED_OUTS[t]
                                             if o not in {o2 for t2 in order[:first] for o2 in SHARED_OUTS[t2]})
    assert build(str(recipe), verbosity=0)["nothing_to_do"]
    for outs in SHARED_OUTS.values():
        for o in outs:
            assert (folder / o).read_bytes() == (ref_dir / o).read_bytes(), o


def test_temporary_folders_of_dead_builds_are_removed_live_ones_kept(tmp_path):
    cache = Cache(str(tmp_path / "c"))
    cache.ensure()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        for name in (f"abcd.{dead}.x1", f"trash-abcd.{dead}.x2", f"abcd.{live.pid}.x3",
                     f"abcd.{os.getpid()}.x4", "unrelated"):
            os.makedirs(os.path.join(cache.tmp, name))
        assert cache.clean_stale() == 2
        assert sorted(os.listdir(cache.tmp)) == sorted([f"abcd.{live.pid}.x3",
                                                        f"abcd.{os.getpid()}.x4", "unrelated"])
    finally:
        live.kill()
        live.wait()


def test_any_executor_can_run_the_graph(scene):
    """The executor is a swappable piece: a toy one that runs the newest job first, 3 at a time."""
    from mrtool.pipeline.engine import build as engine_build
    from mrtool.pipeline.executor import Executor, run_job

    class NewestFirst(Executor):
        slots = 3

        def __init__(self):
            self.queue, self.submitted, self.closed = [], [], False

        def submit(self, job):
            # the contract: every input of a submitted job exists already
            assert all(os.path.exists(p) for p in job.inputs.values()), job.name
            self.queue.append(job)
            self.submitted.append(job.name)

        def wait(self):
            return [run_job(self.queue.pop())]

        def close(self, cancel=False):
            self.closed = True

    ex = NewestFirst()
    report = engine_build(str(scene.path), executor=ex, verbosity=0)
    assert ex.closed and sorted(ex.submitted) == sorted(report.built)
    reference = scene.outputs()
    scene.build(force=True)
    assert scene.outputs() == reference


def test_cache_option_is_relative_to_the_current_folder(scene, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scene.build("plain", cache="shared-cache")
    assert (tmp_path / "shared-cache" / "objects").is_dir()
    assert not (scene.root / ".mrtool-cache").exists()
    assert scene.build("plain", cache=str(tmp_path / "shared-cache"))["nothing_to_do"]


def test_materials_at_other_depth_scales_share_a_photos_derive(scene):
    """The derived depth does not depend on the depth scale (the normals, which do, are the pack's):
    two materials of one photo at 0.05 and 0.08 derive it once. With derive.wrap = false the
    normals are derive's own (one-sided at the borders), made at the material's depth scale."""
    scene.edit("[materials.plain]", '[materials.deep]\ndepth_scale = 0.08\nlayers = [ { source = "fabric" } ]\n'
               "[materials.plain]")
    result = scene.build("stone", "deep")
    derives = [s for s in result["steps"] if s["step"] == "derive"]
    assert len(derives) == 1 and "depth_scale" not in derives[0]["params"], derives
    assert derives[0]["outputs"] == ["depth"]
    [deep] = [s for s in result["steps"] if s["step"] == "pack" and s["params"]["depth_scale"] == 0.08]
    assert "normal" not in deep["inputs"]   # the pack makes the normals at its own depth scale
    scene.edit('layers = [ { source = "fabric" } ]\n[materials.plain]',
               'layers = [ { source = "fabric", derive = { wrap = false } } ]\n[materials.plain]')
    unwrapped = [s for s in scene.build("deep")["steps"] if s["step"] == "derive"]
    assert len(unwrapped) == 1 and unwrapped[0]["params"]["depth_scale"] == 0.08
    assert sorted(unwrapped[0]["outputs"]) == ["depth", "normal"]


def test_a_source_rewritten_while_a_step_reads_it_never_enters_the_cache_under_its_old_key(scene, tmp_path):
    """A source was hashed when the build was planned and read later by its step, unchecked: a file
    rewritten in between was baked into the entry of the old content's key, and once the file was
    put back, `build` said "nothing to do" with the other content's bytes (found by swapping a
    photo mid-build). The step now checks its sources before and after it runs."""
    from mrtool.pipeline import kinds

    rock = scene.root / "tex" / "rock_h.png"
    original = rock.read_bytes()
    edited = original + b" edited"
    real = kinds.registered()["bake_ao"]
    calls = []

    def rewrite_midway(inputs, outputs, params):
        if not calls and str(rock) in inputs.values():
            calls.append(1)
            rock.write_bytes(edited)   # the user saves the photo while it is being baked
        return real.run(inputs, outputs, params)

    kinds.register("bake_ao", rewrite_midway, replace=True)
    with pytest.raises(BuildFailed, match=r"rock_h\.png: changed while the build was reading it"):
        scene.build()
    kinds.register("bake_ao", real.run, replace=True)
    rock.write_bytes(original)          # put back: the build must make the original's bytes
    scene.build()
    got = scene.outputs()
    clean = make_scene(tmp_path / "clean")
    build(str(clean), (), verbosity=0)
    assert got == {o: (tmp_path / "clean" / o).read_bytes() for o in OUTS if (tmp_path / "clean" / o).exists()}


def test_a_same_size_rewrite_with_its_old_modification_time_is_hashed_again(tmp_path):
    """The stat cache compared size, modification time and inode: a file rewritten in place with
    other pixels of the same size, its modification time put back (`touch -d`), kept its old hash
    and `build -n` said "nothing to do". The change time, which no one can set, is compared too."""
    from mrtool.pipeline.hashing import FileHasher, unchanged

    f = tmp_path / "photo.png"
    f.write_bytes(b"A" * 64)
    old = os.stat(f)
    past = old.st_mtime_ns - 10 * 10**9   # old enough for the stat cache to keep it (not racy)
    os.utime(f, ns=(past, past))
    hasher = FileHasher(str(tmp_path / "hashes.json"))
    first = hasher.hash(str(f))
    signature = hasher.signatures[str(f)]
    time.sleep(0.01)
    with open(f, "r+b") as fh:
        fh.write(b"B" * 64)
    os.utime(f, ns=(past, past))
    assert os.stat(f).st_size == old.st_size and os.stat(f).st_mtime_ns == past
    second = hasher.hash(str(f))
    assert second != first and hasher.read_count == 2
    assert not unchanged(str(f), signature, first) and unchanged(str(f), None, second)


def test_a_touched_texture_moves_only_the_outputs_made_from_it(scene, monkeypatch):
    """Every output's modification time was bumped when any texture was touched (one rule listed
    every input for every output), so make reran every rule that depended on any of them. Each
    output has its own depfile rule now, and only those that read the texture are touched."""
    monkeypatch.chdir(scene.root)
    scene.build(depfile="scene.d")
    rules = {line[:-3]: [] for line in (scene.root / "scene.d").read_text().splitlines() if line.endswith(": \\")}
    assert set(rules) == set(OUTS)
    text = (scene.root / "scene.d").read_text()
    assert "tex/cob.png" in text.split("out/plain.png: \\", 1)[1].split(":", 1)[0]
    assert "tex/cob.png" not in text.split("out/stone.png: \\", 1)[1].split(":", 1)[0]
    before = {o: os.stat(scene.root / o).st_mtime_ns for o in OUTS}
    cob = scene.root / "tex" / "cob.png"
    later = max(before.values()) + 1000   # newer than every output, and not in the future
    time.sleep(0.01)
    os.utime(cob, ns=(later, later))
    scene.build(depfile="scene.d")
    after = {o: os.stat(scene.root / o).st_mtime_ns for o in OUTS}
    assert after["out/plain.png"] >= later
    assert {o: t for o, t in after.items() if o != "out/plain.png"} == \
        {o: t for o, t in before.items() if o != "out/plain.png"}
