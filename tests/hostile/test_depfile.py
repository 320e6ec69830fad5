"""Item 6: depfiles escape ':', '%', '#', '$', spaces and backslashes as GNU make reads them,
checked with the real `make`: it parses the depfile, finds the output up to date, reruns when any
input changes, and keeps going when an input is deleted (the -MP empty rules)."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from mrtool.pipeline.depfile import depfile_text
from tests.conftest import assert_clean_error

MAKE = shutil.which("make")
OLD, NEW = 1_000_000_000, 1_500_000_000   # mtimes: inputs older than the target, then newer

NAMES = ["a:b.png", "p%q.png", "h#i.png", "d$e.png", "s t.png", "b\\k.png", "e\\ f.png",
         "e\\#g.png", "c\\:d.png", "all: of %them #$ \\ here.png", "plain.png"]


def _make(folder):
    r = subprocess.run([MAKE, "-s"], cwd=folder, capture_output=True, text=True, timeout=30)
    return r.returncode, r.stdout, r.stderr


def test_make_reads_every_tricky_prerequisite(tmp_path):
    assert MAKE, "GNU make is needed (make test runs under it)"
    for name in NAMES:
        (tmp_path / name).write_bytes(b"x")
        os.utime(tmp_path / name, (OLD, OLD))
    (tmp_path / "tgt").write_bytes(b"t")
    os.utime(tmp_path / "tgt", (NEW, NEW))
    cwd = os.getcwd()
    os.chdir(tmp_path)   # depfiles are written relative to where make runs
    try:
        (tmp_path / "t.d").write_text(depfile_text([("tgt", [str(tmp_path / n) for n in NAMES])]))
    finally:
        os.chdir(cwd)
    (tmp_path / "Makefile").write_text("tgt: ; @echo REBUILD\ninclude t.d\n")
    assert _make(tmp_path) == (0, "", ""), (tmp_path / "t.d").read_text()
    for name in NAMES:
        os.utime(tmp_path / name, (NEW + 10, NEW + 10))       # this input changed
        rc, out, err = _make(tmp_path)
        assert (rc, out) == (0, "REBUILD\n"), (name, err)
        os.utime(tmp_path / name, (OLD, OLD))
        os.rename(tmp_path / name, tmp_path / "gone")          # this input deleted
        rc, out, err = _make(tmp_path)
        assert rc == 0 and "REBUILD" in out, (name, err)
        os.rename(tmp_path / "gone", tmp_path / name)


@pytest.mark.parametrize("name", ["new\nline.png", "tab\there.png", "ends\\"])
def test_a_name_make_cannot_hold_is_refused(name):
    from mrtool.errors import OutputError

    with pytest.raises(OutputError, match="make cannot name the file"):
        depfile_text([("out/x.png", [name])])


def test_build_depfile_with_special_names_through_the_console_script(mrtool, tmp_path):
    """mrtool build --depfile, then make, as in examples/Makefile: input and output names with
    every character make treats specially (the output name's escape is typed by hand here)."""
    import numpy as np

    from mrtool import io

    proj = tmp_path / "proj"
    (proj / "tex").mkdir(parents=True)
    depth = "tex/d:e p%t h#s $x.png"
    io.write_image(proj / depth, np.full((8, 8), 0.5, np.float32), bits="8")
    out = "out/o:u t#1$2%.png"
    (proj / "scene.toml").write_text(
        f'[sources.s]\ndepth = "{depth}"\n[materials.m]\nao = "none"\nout = "{out}"\n'
        'layers = [ { source = "s" } ]\n')
    r = mrtool("build", "scene.toml", "--depfile", "out/scene.d", cwd=proj)
    assert r.returncode == 0, r.stderr
    # make's rules, typed by hand: '%' is escaped among targets, left alone among prerequisites
    (proj / "Makefile").write_text("all: out/o\\:u\\ t\\#1$$2%.png\n"
                                   "out/o\\:u\\ t\\#1$$2\\%.png: ; @echo REBUILD\n"
                                   "include out/scene.d\n")
    assert _make(proj) == (0, "", ""), (proj / "out" / "scene.d").read_text()
    os.utime(proj / depth, None)
    later = os.stat(proj / out).st_mtime + 5
    os.utime(proj / depth, (later, later))
    rc, stdout, err = _make(proj)
    assert (rc, stdout) == (0, "REBUILD\n"), err
    os.rename(proj / depth, proj / "tex" / "gone.png")
    rc, stdout, err = _make(proj)
    assert rc == 0 and "REBUILD" in stdout, err


def test_build_refuses_an_unmakeable_name_before_any_work(mrtool, tmp_path):
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "scene.toml").write_text('[sources.s]\nsynth = "flat"\nsize = 8\n[materials.m]\n'
                                     'ao = "none"\nout = "out/a\\tb.png"\nlayers = [ { source = "s" } ]\n')
    r = mrtool("build", "scene.toml", "--depfile", "out/scene.d", cwd=proj)
    assert_clean_error(r, 1, "make cannot name the file")
    assert not (proj / "out").exists()


@pytest.mark.parametrize("depfile,said", [
    ("scene.toml", "that is the recipe scene.toml"),
    ("photo.png", "that is the input sources.p.color"),
    ("out/m.png", "that is the output out/m.png of m"),
    ("out/other.png", "that is the output materials.other.out"),   # declared, not built this time
    ("Makefile", "exists and is not a make depfile; refusing to overwrite it"),
])
def test_a_depfile_never_replaces_the_recipe_an_input_an_output_or_a_file_of_yours(mrtool, tmp_path, depfile,
                                                                                    said):
    """`--depfile scene.toml` once replaced the recipe (and `--depfile photo.png` the photo) with
    the depfile: refused before any work, everything left as it was."""
    from tests.conftest import FIXTURES

    proj = tmp_path / "proj"
    (proj / "out").mkdir(parents=True)
    shutil.copy(FIXTURES / "skimage" / "gravel.png", proj / "photo.png")
    (proj / "scene.toml").write_text('[sources.p]\ncolor = "photo.png"\n[materials.m]\nao = "none"\n'
                                     'layers = [ { source = "p" } ]\n[materials.other]\nao = "none"\n'
                                     'layers = [ { source = "p" } ]\n')
    (proj / "Makefile").write_text("all:\n\techo hi\n")
    (proj / "out" / "other.png").write_bytes((proj / "photo.png").read_bytes())
    before = {p: p.read_bytes() for p in proj.rglob("*") if p.is_file()}
    r = mrtool("build", "scene.toml", "m", "--depfile", depfile, cwd=proj)
    assert_clean_error(r, 2, f"--depfile {depfile}: {said}")
    assert {p: p.read_bytes() for p in proj.rglob("*") if p.is_file()} == before
    assert not (proj / ".mrtool-cache" / "objects").exists() or not any((proj / ".mrtool-cache" / "objects").iterdir())


def test_a_depfile_replaces_its_own_last_version_and_an_empty_file(mrtool, tmp_path):
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "scene.toml").write_text('[sources.s]\nsynth = "flat"\nsize = 8\n[materials.m]\n'
                                     'ao = "none"\nlayers = [ { source = "s" } ]\n')
    (proj / "m.d").write_text("")
    for _ in range(2):
        r = mrtool("build", "scene.toml", "--depfile", "m.d", "-q", cwd=proj)
        assert r.returncode == 0, r.stderr
    assert (proj / "m.d").read_text().startswith("out/m.png: \\\n  scene.toml\n")
    # and --force replaces a file that is not a depfile, as it does an output mrtool did not make
    (proj / "notes.txt").write_text("mine\n\tindented\n")
    assert mrtool("build", "scene.toml", "--depfile", "notes.txt", "--force", "-q", cwd=proj).returncode == 0
    assert (proj / "notes.txt").read_text().startswith("out/m.png:")


def test_every_depfile_mrtool_writes_is_recognised_as_one():
    """The next build must be able to replace it, whatever names it holds (the tricky ones
    above), and a Makefile or a binary file must not pass."""
    from mrtool.pipeline.depfile import looks_like_depfile

    assert looks_like_depfile(depfile_text([(t, NAMES) for t in ("out/a b.png", "out/c.png")]))
    assert looks_like_depfile(depfile_text([("o.png", ["scene.toml"])]))
    assert not looks_like_depfile("all: x\n\techo hi\n")
    assert not looks_like_depfile("CFLAGS = -O2\nall: x\n")
    assert not looks_like_depfile("\x89PNG\r\n")
    # a Makefile of bare rules has the shape of a depfile's empty rules: it was replaced without --force
    assert not looks_like_depfile("all:\n")
    assert not looks_like_depfile("all:\nclean:\n")
