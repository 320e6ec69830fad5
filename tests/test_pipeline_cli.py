"""`mrtool build` as a user types it: errors, options, dry runs and no-op rebuilds (issue 7)."""

import os
import shutil

import pytest

from mrtool.bench.startup import heavy_modules_loaded
from tests.conftest import FIXTURES, assert_clean_error

ROCK = FIXTURES / "nexuiz_terraintex_rock02b"

GOOD = """
[sources.rock]
height = "tex/rock02b_norm.png"
normal = "tex/rock02b_norm.png"
color = "tex/rock02b.png"

[materials.stone]
layers = [ { source = "rock" } ]

[previews.tile]
material = "stone"
size = [64, 64]
"""


@pytest.fixture
def project(tmp_path):
    (tmp_path / "tex").mkdir()
    for name in ("rock02b.png", "rock02b_norm.png"):
        shutil.copy(ROCK / name, tmp_path / "tex" / name)
    (tmp_path / "scene.toml").write_text(GOOD)
    return tmp_path


def test_build_help_imports_nothing_heavy():
    assert heavy_modules_loaded(["build", "--help"]) == []


def test_help_names_the_options(mrtool):
    r = mrtool("build", "--help")
    assert r.returncode == 0
    for flag in ("-j, --jobs", "--dry-run", "--depfile", "--force", "-v, --verbose", "-q, --quiet",
                 "--cache", "-k, --keep-going"):
        assert flag in r.stdout


def test_missing_recipe(mrtool, tmp_path):
    r = mrtool("build", tmp_path / "nope.toml")
    assert_clean_error(r, 1, "nope.toml: no such file")


def test_invalid_toml_names_the_line(mrtool, tmp_path):
    (tmp_path / "bad.toml").write_text("[materials.a]\nlayers = 3 4\n")
    r = mrtool("build", tmp_path / "bad.toml")
    assert_clean_error(r, 1, "bad.toml: not valid TOML", "line")


def test_a_recipe_that_is_a_device_a_pipe_or_huge_is_refused_before_reading(mrtool, tmp_path):
    """`mrtool build /dev/zero` read until the machine ran out of memory, and a named pipe blocked
    for ever: a recipe must be a regular file of sensible size."""
    import os

    from mrtool.io import MAX_RECIPE_BYTES

    r = mrtool("build", "/dev/zero", timeout=30)
    assert_clean_error(r, 1, "/dev/zero: not a regular file")
    os.mkfifo(tmp_path / "pipe.toml")
    assert_clean_error(mrtool("build", tmp_path / "pipe.toml", timeout=30), 1, "pipe.toml: not a regular file")
    with open(tmp_path / "huge.toml", "wb") as f:
        f.truncate(MAX_RECIPE_BYTES + 1)   # sparse: no disk space used
    assert_clean_error(mrtool("build", tmp_path / "huge.toml"), 1, "huge.toml: 64 MiB is too large for a recipe")


def test_keep_going_on_the_command_line(mrtool, project):
    """`build -k` with a damaged photo: the other material is written, exit 1 naming what is not."""
    (project / "tex" / "bad.png").write_text("damaged")
    (project / "scene.toml").write_text(GOOD + '[sources.bad]\ncolor = "tex/bad.png"\n'
                                               '[materials.broken]\nlayers = [ { source = "bad" } ]\n')
    r = mrtool("build", "scene.toml", "-k", "-q", cwd=project)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1] == (
        "mrtool: error: 1 step failed (bad.derive); not made: out/broken.png; the rest is done (2 written, "
        "0 up to date)")
    assert sorted(p.name for p in (project / "out").iterdir()) == ["stone.png", "tile.png"]
    r = mrtool("build", "scene.toml", cwd=project)
    assert_clean_error(r, 1, "building bad.derive (materials.broken.layers[0]) failed: tex/bad.png: not a readable "
                             "image")


def test_schema_error_names_the_key(mrtool, project):
    (project / "scene.toml").write_text(GOOD.replace('layers = [ { source = "rock" } ]',
                                                     'layers = [ { source = "rock", wd = -2 } ]'))
    r = mrtool("build", project / "scene.toml")
    assert_clean_error(r, 1, "materials.stone.layers[0].wd: must be >= 0, got -2")
    assert not (project / "out").exists() and not (project / ".mrtool-cache").exists()


def test_unknown_target_is_a_usage_error(mrtool, project):
    r = mrtool("build", project / "scene.toml", "stoen")
    assert_clean_error(r, 2, "target 'stoen' is not declared", "targets: stone, tile")


@pytest.mark.parametrize("args,needle", [
    (["-j", "0"], "Invalid value for '-j' / '--jobs'"),
    (["-v", "-q"], "-v/--verbose and -q/--quiet contradict"),
    (["--depfile", "tex"], "--depfile 'tex': give a file name"),
])
def test_bad_options_exit_2(mrtool, project, args, needle):
    r = mrtool("build", project / "scene.toml", *args, cwd=project)
    assert_clean_error(r, 2, needle)


def test_missing_input_file_names_file_and_key(mrtool, project):
    os.unlink(project / "tex" / "rock02b_norm.png")
    r = mrtool("build", project / "scene.toml", "--dry-run")
    assert_clean_error(r, 1, "recipe scene.toml: sources.", "rock02b_norm.png: no such file",
                       "(needed by materials.stone.layers[0] depth)")


def test_dry_run_lists_everything_on_a_fresh_project_and_writes_nothing(mrtool, project):
    r = mrtool("build", "scene.toml", "--dry-run", cwd=project)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "would build rock.ao (bake_ao) [materials.stone.layers[0]]: new: never built from this " \
           "recipe" in lines
    assert "would write out/stone.png after building: out/stone.png is missing" in lines
    assert "would write out/tile.png after building: out/tile.png is missing" in lines
    assert lines[-1].startswith("mrtool build --dry-run: 3 products to build, 2 outputs")
    assert sorted(os.listdir(project)) == ["scene.toml", "tex"]
    # an empty cache folder made for the build stays empty: the dry run's hashes in it left a
    # folder that every later build refused as "not an mrtool cache"
    (project / ".mrtool-cache").mkdir()
    assert mrtool("build", "scene.toml", "-n", cwd=project).returncode == 0
    assert os.listdir(project / ".mrtool-cache") == []
    r = mrtool("build", "scene.toml", "-q", cwd=project)
    assert r.returncode == 0, r.stderr


def test_a_source_that_is_a_folder_says_so(mrtool, tmp_path):
    (tmp_path / "photo.png").mkdir()
    (tmp_path / "scene.toml").write_text('[sources.s]\ncolor = "photo.png"\n[materials.m]\nlayers = [ { source = "s" } ]\n')
    assert_clean_error(mrtool("build", tmp_path / "scene.toml"), 1, "sources.s.color", "photo.png: is a folder, not a file")


def test_a_source_file_of_the_wrong_kind_is_refused_before_any_step_runs(mrtool, tmp_path):
    # before: the derive step failed on it, after every step before it had run (and written the cache)
    import numpy as np

    from mrtool import io, maps, synth

    d = synth.synth("pits", 32)
    io.write_image(tmp_path / "d.png", d, bits="8", metadata={"kind": "depth"})
    io.write_image(tmp_path / "n.png", maps.encode_normal(maps.normals_from_depth(d, 0.05)), bits="8",
                   metadata={"kind": "normal", "depth_scale": 0.05})
    io.write_image(tmp_path / "photo.png", np.repeat(d[..., None], 3, axis=2), bits="8")
    scene = tmp_path / "scene.toml"
    good = '[sources.ok]\ncolor = "photo.png"\n[materials.a]\nlayers = [ { source = "ok" } ]\n'
    for source, needle in (('color = "d.png"', "sources.bad.color: d.png: records mrtool:kind = depth (a depth map), "
                                               "but a colour photo is expected here"),
                           ('height = "n.png"', "sources.bad.height: n.png: records mrtool:kind = normal (a normal map), "
                                                "but a depth or height map (or a packed relief texture) is expected"),
                           # one file in two roles: each is checked (the second was found by the pack,
                           # after the AO had been baked)
                           ('depth = "d.png"\nnormal = "d.png"', "sources.bad.normal: d.png: records mrtool:kind = "
                                                                 "depth (a depth map), but a normal map")):
        scene.write_text(good + f"[sources.bad]\n{source}\n[materials.b]\nlayers = [ {{ source = \"bad\" }} ]\n")
        for extra in ([], ["-n"]):
            r = mrtool("build", scene, *extra)
            assert_clean_error(r, 1, f"recipe scene.toml: {needle}")
        assert not (tmp_path / ".mrtool-cache").exists() and not (tmp_path / "out").exists()
        # the other material alone builds; with -k the bad one's steps fail and the rest is made
        assert mrtool("build", scene, "a", "-q").returncode == 0
        r = mrtool("build", scene, "-k")
        assert r.returncode == 1 and "not made: out/b.png" in r.stderr, r.stderr
        for leftover in (tmp_path / ".mrtool-cache", tmp_path / "out"):
            shutil.rmtree(leftover)


def test_a_preview_step_shows_its_warnings_in_recipe_words(mrtool, tmp_path):
    # an OBJ with an unmapped triangle, and a camera too far to see anything: both said by the build
    (tmp_path / "half.obj").write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\n"
                                       "vt 0.5 0.5\nf 1/1 2/2 3/3\nf 1/4 3/4 4/4\n")
    (tmp_path / "scene.toml").write_text(
        '[sources.pits]\nsynth = "pits"\nsize = 32\n[materials.m]\nlayers = [ { source = "pits" } ]\n'
        '[previews.p]\nmaterial = "m"\nmesh = "half.obj"\nsize = [32, 32]\n'
        '[previews.far]\nmaterial = "m"\neye = [0, 0, 1e200]\nsize = [16, 16]\n')
    r = mrtool("build", tmp_path / "scene.toml")
    assert r.returncode == 0, r.stderr
    assert "mrtool: warning: p: half.obj: 1 of 2 triangles has texture coordinates that cover no area" in r.stderr
    assert ("mrtool: warning: far: the picture shows nothing of the mesh (no pixel covered): the camera looks "
            "away from it or is too far from it (eye, target)") in r.stderr, r.stderr


def test_a_derived_photo_that_does_not_tile_is_reported_in_recipe_words(mrtool, tmp_path):
    import numpy as np

    from mrtool import io

    rng = np.random.default_rng(4)
    ramp = np.linspace(0.2, 0.8, 48, dtype=np.float32)[None, :, None] + rng.normal(0, 0.03, (32, 48, 1))
    io.write_image(tmp_path / "wall.png", np.clip(np.repeat(ramp, 3, axis=2), 0, 1).astype(np.float32), bits="8")
    recipe = '[sources.wall]\ncolor = "wall.png"\n\n[materials.w]\nlayers = [ { source = "wall" } ]\n'
    (tmp_path / "scene.toml").write_text(recipe)
    r = mrtool("build", tmp_path / "scene.toml", "-v")
    assert r.returncode == 0, r.stderr
    text = r.stdout + r.stderr
    assert "does not tile" in text and "derive.wrap = false mirrors at the borders" in text, text
    assert "--no-wrap" not in text
    (tmp_path / "scene.toml").write_text(recipe + "derive = { wrap = false }\n")
    r = mrtool("build", tmp_path / "scene.toml", "-v")
    text = r.stdout + r.stderr
    assert r.returncode == 0 and "derive wraps its filters" not in text, text
    # the derived depth does not tile either, and the AO's horizons wrap: that step says so, naming
    # the product it read rather than a file in the cache
    assert "wall.ao: warning: wall.derive (depth.exr) does not tile" in text and ".mrtool-cache" not in text, text


def test_a_value_the_recipe_gave_that_a_step_refuses_fails_the_build_with_exit_1_in_recipe_words(mrtool, tmp_path):
    """A preview camera whose eye is the mesh's default target, or a tile factor beyond the
    result's texels, can only be refused by the step (the defaults and sizes come from the mesh and
    the maps): that was exit 2, reserved for the build's own options, with the flags' names."""
    base = '[sources.pits]\nsynth = "pits"\nsize = 16\n'
    for body, said in (
            ('[materials.m]\nlayers = [ { source = "pits" } ]\n[previews.p]\nmaterial = "m"\nsize = [16, 16]\n'
             'eye = [0, 0, 0]\n', "building p (previews.p) failed: eye and target are the same point (0, 0, 0)"),
            ('[materials.m]\nlayers = [ { source = "pits", tile = 5000 } ]\n',
             "building m (materials.m) failed: layer pits.relief (relief.exr): tile=5000 repeats it more often")):
        (tmp_path / "scene.toml").write_text(base + body)
        r = mrtool("build", tmp_path / "scene.toml", "-q")
        assert_clean_error(r, 1, said)
        assert "--eye" not in r.stderr and "--target" not in r.stderr
