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
