"""Item 10: a cache whose subfolders (or files) were replaced by hand: what can be repaired is,
the build succeeds with the right output; what cannot (the cache folder itself is a file) fails
in one line naming that path."""

from __future__ import annotations

import shutil

import pytest

from tests.conftest import assert_clean_error

from .helpers import tiny_recipe


def _file_for_folder(path):
    shutil.rmtree(path)
    path.write_text("x")


def _folder_for_file(path):
    path.unlink()
    path.mkdir()
    (path / "junk").write_text("x")


DAMAGE = {
    "objects": lambda c: _file_for_folder(c / "objects"),
    "tmp": lambda c: _file_for_folder(c / "tmp"),
    "locks": lambda c: _file_for_folder(c / "locks"),
    "state": lambda c: _file_for_folder(c / "state"),
    "a shard of objects": lambda c: _file_for_folder(next((c / "objects").iterdir())),
    "an entry": lambda c: _file_for_folder(next(next((c / "objects").iterdir()).iterdir())),
    "a lock file": lambda c: _folder_for_file(next((c / "locks").iterdir())),
    "the state file": lambda c: _folder_for_file(next((c / "state").glob("*.json"))),
}


@pytest.mark.parametrize("what", list(DAMAGE))
def test_a_damaged_cache_is_repaired(mrtool, tmp_path, what):
    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj)
    assert mrtool("build", recipe, "-q").returncode == 0
    good = (proj / "out" / "m.png").read_bytes()
    DAMAGE[what](proj / ".mrtool-cache")
    (proj / "out" / "m.png").unlink()
    r = mrtool("build", recipe, "-q")
    assert r.returncode == 0, r.stderr
    assert (proj / "out" / "m.png").read_bytes() == good


def test_a_cache_folder_that_is_a_file_is_named(mrtool, tmp_path):
    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj)
    (proj / ".mrtool-cache").write_text("not a folder")
    r = mrtool("build", recipe)
    assert_clean_error(r, 1, f"cache folder {proj / '.mrtool-cache'}: it is a file, not a folder")
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_file_in_the_way_of_the_cache_names_that_file(mrtool, tmp_path):
    proj = tmp_path / "proj"
    (proj / "blocker").parent.mkdir(parents=True)
    (proj / "blocker").write_text("x")
    recipe = tiny_recipe(proj, build='cache = "blocker/cache"')
    r = mrtool("build", recipe)
    assert_clean_error(r, 1, str(proj / "blocker"))
    assert "(Not a directory)" in r.stderr or "(File exists)" in r.stderr


def _someones_folder(folder):
    """A folder that is not a cache, holding names the cache's layout uses: a file `state` and a
    `tmp` folder whose entry looks like a stale build's (name.<pid>.name, a pid long gone)."""
    (folder / "tmp" / "thesis.2.final").mkdir(parents=True)
    (folder / "tmp" / "thesis.2.final" / "chapter1.txt").write_text("years of work")
    (folder / "state").write_text("my notes")
    (folder / "photo.jpg").write_bytes(b"not ours")


def _tree(folder):
    return sorted((str(p.relative_to(folder)), p.read_bytes() if p.is_file() else None)
                  for p in folder.rglob("*"))


@pytest.mark.parametrize("how", ["recipe", "--cache", "--cache, dry run"])
def test_a_cache_that_is_someone_elses_folder_is_refused_and_left_alone(mrtool, tmp_path, how):
    """`[build] cache = "~"` in a recipe from elsewhere (or a mistyped --cache) once had the build
    delete a file named state and the stale-looking folders of tmp/ there: a folder that holds
    other things and no mrtool tag is refused before anything is written."""
    proj, theirs = tmp_path / "proj", tmp_path / "home"
    _someones_folder(theirs)
    before = _tree(theirs)
    if how == "recipe":
        recipe = tiny_recipe(proj, build=f'cache = "{theirs}"')
        r = mrtool("build", recipe)
        said = f"recipe scene.toml: build.cache: cache folder {theirs} holds other files and is not an mrtool cache"
    else:
        recipe = tiny_recipe(proj)
        r = mrtool("build", recipe, "--cache", theirs, *(["--dry-run"] if "dry" in how else []))
        said = f"--cache {theirs}: cache folder {theirs} holds other files and is not an mrtool cache"
    assert_clean_error(r, 1, said, "CACHEDIR.TAG", "--cache DIR or [build] cache")
    assert _tree(theirs) == before
    assert not (proj / "out").exists()


def test_a_new_or_empty_or_old_cache_folder_is_taken_and_tagged(mrtool, tmp_path):
    """A new folder, an empty one and a cache made before the tag (its layout only) are mrtool's:
    the build tags them (the Cache Directory Tagging Specification, so backup tools skip them)
    and a tagged cache is then repaired as before, whatever it holds."""
    from mrtool.pipeline.cache import TAG_NAME, TAG_SIGNATURE

    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj)
    cache = proj / ".mrtool-cache"
    assert mrtool("build", recipe, "-q").returncode == 0
    tag = cache / TAG_NAME
    assert tag.read_text().startswith(TAG_SIGNATURE + "\n")
    good = (proj / "out" / "m.png").read_bytes()
    # a cache of before the tag: the same layout without it
    tag.unlink()
    (proj / "out" / "m.png").unlink()
    assert mrtool("build", recipe, "-q").returncode == 0 and tag.is_file()
    assert (proj / "out" / "m.png").read_bytes() == good
    # an empty folder
    empty = tmp_path / "empty"
    empty.mkdir()
    assert mrtool("build", recipe, "-q", "--cache", empty, "--force").returncode == 0
    assert (empty / TAG_NAME).is_file() and (empty / "objects").is_dir()
    # tagged, then damaged and holding someone's file: still ours, repaired
    (cache / "notes.txt").write_text("x")
    _file_for_folder(cache / "locks")
    (proj / "out" / "m.png").unlink()
    r = mrtool("build", recipe, "-q")
    assert r.returncode == 0, r.stderr
    assert (proj / "out" / "m.png").read_bytes() == good and (cache / "locks").is_dir()
