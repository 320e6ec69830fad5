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
        (tmp_path / "t.d").write_text(depfile_text(["tgt"], [str(tmp_path / n) for n in NAMES]))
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
        depfile_text(["out/x.png"], [name])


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
