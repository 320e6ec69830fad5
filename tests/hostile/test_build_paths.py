"""Item 1: `mrtool build` writes only inside the recipe's folder (or its [build] root), and never
replaces a file mrtool did not make without --force."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrtool.pipeline.engine import build
from mrtool.pipeline.recipe import RecipeError, parse_recipe
from tests.conftest import assert_clean_error

from .helpers import tiny_recipe


def _victim(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("the user's own file\n")
    return path


@pytest.mark.parametrize("out", ["../elsewhere/victim.png", "ABS", "~/victim.png",
                                 "sub/../../elsewhere/victim.png"])
def test_an_output_outside_the_project_is_refused_before_any_work(mrtool, tmp_path, out):
    victim = _victim(tmp_path / "elsewhere" / "victim.png")
    if out == "ABS":
        out = str(victim)
    recipe = tiny_recipe(tmp_path / "proj", extra=f'out = "{out}"')
    r = mrtool("build", recipe, env={"HOME": str(tmp_path / "elsewhere")})  # never the real home
    assert_clean_error(r, 1, "materials.m.out", out)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert victim.read_text() == "the user's own file\n"
    assert not (tmp_path / "proj" / ".mrtool-cache").exists()   # refused before any work


def test_build_out_climbing_out_is_refused_naming_the_key(mrtool, tmp_path):
    recipe = tiny_recipe(tmp_path / "a" / "b" / "proj", build='out = "../../.."')
    r = mrtool("build", recipe)
    assert_clean_error(r, 1, "build.out", "'../../..'", "outside")
    assert not list(tmp_path.glob("*.png"))


def test_a_symlinked_folder_pointing_outside_is_refused(mrtool, tmp_path):
    (tmp_path / "elsewhere").mkdir()
    proj = tmp_path / "proj"
    proj.mkdir()
    os.symlink(tmp_path / "elsewhere", proj / "out")
    r = mrtool("build", tiny_recipe(proj))   # default out/m.png: out is the symlink
    assert_clean_error(r, 1, "materials.m.out", str(tmp_path / "elsewhere" / "m.png"))
    assert not list((tmp_path / "elsewhere").iterdir())


def test_build_root_and_allow_outside_opt_in(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)   # the user works in the folder that holds both
    shared = tmp_path / "elsewhere"
    shared.mkdir()
    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj, extra='out = "../elsewhere/m.png"')
    with pytest.raises(RecipeError, match="outside"):
        build(str(recipe), verbosity=0)
    build(str(recipe), verbosity=0, **{"allow_outside": True})
    assert (shared / "m.png").is_file()
    recipe = tiny_recipe(proj, extra='out = "../elsewhere/m2.png"', build='root = ".."')
    build(str(recipe), verbosity=0)
    assert (shared / "m2.png").is_file()
    # the root itself is confining: above it is still refused
    recipe = tiny_recipe(proj, extra='out = "../../m3.png"', build='root = ".."')
    with pytest.raises(RecipeError, match=r"materials\.m\.out: '\.\./\.\./m3\.png'"):
        build(str(recipe), verbosity=0)
    with pytest.raises(RecipeError, match=r"build\.root: 'nope'"):
        build(str(tiny_recipe(proj, build='root = "nope"')), verbosity=0)


@pytest.mark.parametrize("root", ["/", "~", "..", "../elsewhere"])
def test_a_recipe_cannot_widen_its_fence_past_the_folder_it_is_run_from(mrtool, tmp_path, root):
    """`root = "/"` in a recipe from elsewhere lifted the fence: the build then replaced mrtool-made
    files anywhere (another project's textures). A root outside the recipe's folder must lie inside
    the folder mrtool runs from."""
    other = tmp_path / "home" / "other_project" / "out"
    other.mkdir(parents=True)
    (tmp_path / "home" / "elsewhere").mkdir()
    proj = tmp_path / "home" / "downloads"
    victim = other / "stone.png"
    assert mrtool("synth", "bricks", "-o", victim, "--size", "8").returncode == 0   # mrtool-made
    before = victim.read_bytes()
    recipe = tiny_recipe(proj, extra=f'out = "{other / "stone.png"}"', build=f'root = "{root}"')
    r = mrtool("build", recipe, cwd=proj, env={"HOME": str(tmp_path / "home")})
    assert_clean_error(r, 1, "build.root", f"'{root}'", "outside the folder mrtool runs from", "--allow-outside")
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert victim.read_bytes() == before
    assert not (proj / ".mrtool-cache").exists()   # refused before any work
    # run from a folder that holds the root, the user has chosen it: the fence moves (and still confines)
    r = mrtool("build", recipe, cwd=tmp_path / "home", env={"HOME": str(tmp_path / "home")})
    if root in ("~", ".."):
        assert r.returncode == 0, r.stderr
        assert victim.read_bytes() != before
    else:   # "/" is above the folder it runs from; "../elsewhere" does not hold the output
        assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
        assert victim.read_bytes() == before


def test_a_root_inside_the_recipes_folder_needs_no_permission(tmp_path, monkeypatch):
    proj = tmp_path / "a" / "proj"
    (proj / "textures").mkdir(parents=True)
    (tmp_path / "b").mkdir()
    monkeypatch.chdir(tmp_path / "b")   # holds neither the root nor the recipe: no matter, the root narrows
    recipe = tiny_recipe(proj, extra='out = "textures/m.png"', build='root = "textures"\nout = "textures"')
    build(str(recipe), verbosity=0)
    assert (proj / "textures" / "m.png").is_file()


def test_allow_outside_through_the_console_script(mrtool, tmp_path):
    victim = _victim(tmp_path / "elsewhere" / "m.png")
    recipe = tiny_recipe(tmp_path / "proj", extra='out = "../elsewhere/m.png"')
    assert mrtool("build", recipe).returncode == 1
    r = mrtool("build", recipe, "--allow-outside")            # outside allowed, but not a user's file
    assert_clean_error(r, 1, "did not make")
    r = mrtool("build", recipe, "--allow-outside", "--force")
    assert r.returncode == 0, r.stderr
    assert victim.read_bytes().startswith(b"\x89PNG")


def test_a_file_mrtool_did_not_make_is_not_overwritten_without_force(mrtool, tmp_path):
    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj)
    mine = _victim(proj / "out" / "m.png")
    r = mrtool("build", recipe)
    # named as the recipe names it: its key and its path relative to the recipe's folder
    assert_clean_error(r, 1, f"recipe {recipe.name}: materials.m.out: out/m.png exists", "did not make", "--force")
    assert mine.read_text() == "the user's own file\n"
    r = mrtool("build", recipe, "--force")
    assert r.returncode == 0, r.stderr
    assert mine.read_bytes().startswith(b"\x89PNG")


def test_a_file_mrtool_made_is_rebuilt_even_without_the_cache(mrtool, tmp_path):
    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj)
    assert mrtool("build", recipe).returncode == 0
    import shutil

    shutil.rmtree(proj / ".mrtool-cache")          # its records are gone; its metadata is not
    tiny_recipe(proj, extra="size = 16")           # the output is out of date now
    r = mrtool("build", recipe)
    assert r.returncode == 0, r.stderr


# --- property: any output string a recipe can hold resolves inside the project or is refused ---

PARTS = st.sampled_from(["..", ".", "a", "b", "~", "~user", "link", "", " ", "c d", "$x", "%",
                         ":", "#", "\\", "..."])


@st.composite
def out_strings(draw):
    parts = draw(st.lists(PARTS, min_size=0, max_size=6))
    lead = draw(st.sampled_from(["", "/", "//", "./", "~/"]))
    return lead + "/".join(parts) + draw(st.sampled_from([".png", "/x.png", ".exr"]))


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    base = tmp_path_factory.mktemp("prop")
    (base / "outside").mkdir()
    proj = base / "proj"
    (proj / "a").mkdir(parents=True)
    os.symlink(base / "outside", proj / "link")        # a folder inside that leads outside
    os.symlink(base / "outside", proj / "a" / "link")
    return proj


def _data(out=None, build_out=None):
    mat = {"ao": "none", "layers": [{"source": "s"}]}
    if out is not None:
        mat["out"] = out
    data = {"sources": {"s": {"synth": "flat", "size": 8}}, "materials": {"m": mat}}
    if build_out is not None:
        data["build"] = {"out": build_out}
    return data


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(out=out_strings(), where=st.sampled_from(["material", "build"]))
def test_any_output_resolves_inside_the_project_or_is_refused(project, out, where):
    root = os.path.realpath(project)
    data = _data(out=out) if where == "material" else _data(build_out=out.rsplit(".", 1)[0])
    try:
        recipe = parse_recipe(data, str(project / "scene.toml"))
    except RecipeError as exc:
        assert ("materials.m.out" in str(exc)) or ("build.out" in str(exc)), str(exc)
        return
    target = recipe.materials["m"].out
    # what the OS would open: every folder on the way resolved, including the symlinks
    folder = os.path.realpath(os.path.dirname(target))
    assert os.path.commonpath([folder, root]) == root, (out, target, folder)
    assert os.path.basename(target) not in ("", ".", "..")
