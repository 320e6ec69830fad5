"""`mrtool build` end to end with the real steps (derive, normals, bake-ao, pack, combine, preview).

The engine's decisions are tested in milliseconds by tests/test_pipeline.py with stand-in steps;
these tests check that the real commands fit the graph, that the example scene and its Makefile
work (make -j2, depfiles), that a build killed by SIGTERM and run again gives the bytes of a clean
build, and that a cache entry truncated by hand is rebuilt.
"""

import json
import os
import shutil
import signal
import subprocess
import time

import pytest

from tests.conftest import FIXTURES, ROOT, mrtool_executable, run_mrtool

SMALL = """
[sources.castle]
height = "tex/castell_wall_gk_v03_hm.jpg"
normal = "tex/castell_wall_gk_v03_nm.jpg"
green  = "directx"
color  = "tex/castell_wall_gk_v03_cc.jpg"
[sources.pits]
synth = "pits"
size = 64

[materials.wall]
depth_scale = 0.05
layers = [ { source = "castle" }, { source = "pits", wn = 0.3, wd = 0.3, tile = 4 } ]
[materials.plain]
ao = "none"
layers = [ { source = "castle" } ]

[previews.look]
material = "wall"
size = [48, 48]
"""
SMALL_OUTS = ["out/wall.png", "out/plain.png", "out/look.png"]


def small_project(folder):
    (folder / "tex").mkdir(parents=True)
    for name in ("castell_wall_gk_v03_hm.jpg", "castell_wall_gk_v03_nm.jpg",
                 "castell_wall_gk_v03_cc.jpg"):
        shutil.copy(FIXTURES / "cube2_castell_wall_gk_v03" / name, folder / "tex" / name)
    (folder / "scene.toml").write_text(SMALL)
    return folder


@pytest.fixture(scope="module")
def clean_small(tmp_path_factory):
    """A clean build of the small scene: the reference bytes."""
    folder = small_project(tmp_path_factory.mktemp("clean"))
    r = run_mrtool("build", "scene.toml", cwd=folder)
    assert r.returncode == 0, r.stderr
    return folder


def test_real_build_writes_what_the_recipe_declares(clean_small):
    from mrtool import io

    wall = io.read_image(clean_small / "out/wall.png")
    assert wall.metadata["kind"] == "meta-relief"
    assert wall.pixels.shape == (256, 256, 4) and wall.pixel_type == "uint16"
    plain = io.read_image(clean_small / "out/plain.png")
    assert plain.metadata["kind"] == "relief"
    assert float(plain.pixels[..., 2].min()) == 1.0          # ao = "none": B = 1, nothing baked
    assert float(wall.pixels[..., 2].min()) < 0.9            # multiplied layer AO darkens grooves
    look = io.read_image(clean_small / "out/look.png")
    assert look.pixels.shape[:2] == (48, 48)


def test_second_real_build_is_a_noop(clean_small):
    r = run_mrtool("build", "scene.toml", cwd=clean_small)
    assert r.returncode == 0 and "nothing to do, 3 outputs up to date" in r.stderr


def test_noop_build_imports_no_heavy_module(clean_small):
    # a Makefile calls `mrtool build` on every make: with nothing to do it must stay light
    from mrtool.bench.startup import heavy_modules_loaded

    assert heavy_modules_loaded(["build", str(clean_small / "scene.toml"), "-q"]) == []


def test_a_parallel_build_finishes_with_the_clean_bytes(tmp_path, clean_small):
    """`build -j 2` hung at 0 % CPU whenever the parent had read an image before forking its
    workers (the castle's maps are read while planning): a forked worker's first OIIO thread
    setting waited to join pool threads that only the parent had. Each run hung; now it finishes."""
    folder = small_project(tmp_path / "parallel")
    r = run_mrtool("build", "scene.toml", "-j", "2", "-q", cwd=folder, timeout=120)
    assert r.returncode == 0, r.stderr
    for name in ("wall.png", "plain.png", "look.png"):
        assert (folder / "out" / name).read_bytes() == (clean_small / "out" / name).read_bytes(), name


def test_the_workers_of_a_build_killed_with_kill_9_go_with_it(tmp_path):
    """kill -9 of `build -j 2` alone (the OOM killer, `kill -9 PID`) left both workers running,
    reparented to init, then waiting on their pipe for good (minutes later, one holding a lock)."""
    folder = small_project(tmp_path / "orphans")
    proc = subprocess.Popen(mrtool_executable() + ["build", "scene.toml", "-j", "2", "-q"], cwd=folder,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def children():
        try:
            with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
                return [int(x) for x in f.read().split()]
        except OSError:
            return []

    def alive(pid):
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
        except OSError:
            return False

    deadline = time.time() + 60
    workers = []
    while time.time() < deadline and proc.poll() is None and len(workers) < 2:
        workers = children()
        time.sleep(0.01)
    assert len(workers) == 2, "the build ended before its workers could be seen"
    proc.kill()
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(alive(w) for w in workers):
        time.sleep(0.05)
    left = [w for w in workers if alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left


def test_sigterm_then_rerun_gives_the_clean_bytes(tmp_path, clean_small):
    folder = small_project(tmp_path / "killed")
    proc = subprocess.Popen(mrtool_executable() + ["build", "scene.toml", "-j", "2"], cwd=folder,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    objects = folder / ".mrtool-cache" / "objects"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if objects.exists() and sum(len(os.listdir(objects / d)) for d in os.listdir(objects)) >= 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _out, err = proc.communicate(timeout=120)
    assert "Traceback" not in err
    if proc.returncode != 0:       # (it may have finished just before the signal)
        assert proc.returncode == 128 + signal.SIGTERM, err
        assert "interrupted by SIGTERM" in err
    r = run_mrtool("build", "scene.toml", cwd=folder)
    assert r.returncode == 0, r.stderr
    for o in SMALL_OUTS:
        assert (folder / o).read_bytes() == (clean_small / o).read_bytes(), o
    assert [n for n in os.listdir(folder / "out") if n.startswith(".")] == []


def test_truncated_real_cache_entry_is_rebuilt(tmp_path, clean_small):
    folder = tmp_path / "p"
    shutil.copytree(clean_small, folder)
    objects = folder / ".mrtool-cache" / "objects"
    # truncate every cached layer relief and the material's own entry, so that all are needed
    victims = sorted(objects.glob("*/*/relief.exr")) + [
        e / "relief.png" for e in objects.glob("*/*")
        if json.loads((e / "manifest.json").read_text())["name"] == "wall"]
    assert len(victims) == 3
    for f in victims:
        data = f.read_bytes()
        f.write_bytes(data[: len(data) // 3])
    os.unlink(folder / "out/wall.png")
    r = run_mrtool("build", "scene.toml", "wall", "-v", cwd=folder)
    assert r.returncode == 0, r.stderr
    assert "built castle.relief" in r.stderr and "built wall" in r.stderr
    assert (folder / "out/wall.png").read_bytes() == (clean_small / "out/wall.png").read_bytes()


@pytest.mark.slow
def test_example_makefile_with_make_j2(tmp_path):
    """examples/Makefile: make -j2 builds the scene twice over (recipe and hand rules) correctly."""
    if shutil.which("make") is None:
        pytest.fail("GNU make is needed for the Makefile integration test")
    shutil.copytree(ROOT / "fixtures", tmp_path / "fixtures")
    ex = tmp_path / "examples"
    ex.mkdir()
    for name in ("scene.toml", "Makefile"):
        shutil.copy(ROOT / "examples" / name, ex / name)
    mr = " ".join(mrtool_executable())
    r = subprocess.run(["make", "-j2", f"MRTOOL={mr}"], cwd=ex, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "byte-identical" in r.stdout
    outs = ["castle_wall.png", "mossy_rock.png", "stone_floor.png", "brick_flat.tif",
            "castle_teapot.png", "floor_plane.png"]
    for name in outs:
        assert (ex / "out" / name).stat().st_size > 0
        assert (ex / "out" / f"{os.path.splitext(name)[0]}.d").exists()
    # make's view is consistent: nothing to do now
    again = subprocess.run(["make", "-j2", "recipe", f"MRTOOL={mr}"], cwd=ex,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "build" not in again.stdout, again.stdout
    # an input touched (same bytes): make asks mrtool again, mrtool recomputes nothing, and make
    # is quiet afterwards (mrtool refreshed the outputs' modification times)
    gravel = tmp_path / "fixtures" / "skimage" / "gravel.png"
    os.utime(gravel)
    before = {n: (ex / "out" / n).read_bytes() for n in outs}
    entries = sorted((ex / ".mrtool-cache" / "objects").glob("*/*"))
    touched = subprocess.run(["make", "recipe", f"MRTOOL={mr}"], cwd=ex, capture_output=True,
                             text=True, timeout=300)
    assert touched.returncode == 0, touched.stderr
    assert "build scene.toml castle_wall" in touched.stdout          # the depfile listed gravel
    assert "build scene.toml stone_floor" not in touched.stdout      # stone_floor does not read it
    assert sorted((ex / ".mrtool-cache" / "objects").glob("*/*")) == entries
    assert {n: (ex / "out" / n).read_bytes() for n in outs} == before
    quiet = subprocess.run(["make", "recipe", f"MRTOOL={mr}"], cwd=ex, capture_output=True,
                           text=True, timeout=300)
    assert "build" not in quiet.stdout, quiet.stdout


def test_real_weight_change_rebuilds_only_the_combine_and_its_preview(tmp_path, clean_small):
    folder = tmp_path / "p"
    shutil.copytree(clean_small, folder)
    recipe = folder / "scene.toml"
    recipe.write_text(SMALL.replace("wn = 0.3, wd = 0.3, tile = 4", "wn = 0.3, wd = 0.6, tile = 4"))
    dry = run_mrtool("build", "scene.toml", "--dry-run", cwd=folder)
    assert "would build wall (combine) [materials.wall]: parameter layers[1].wd 0.3 -> 0.6" \
        in dry.stdout
    r = run_mrtool("build", "scene.toml", "-v", cwd=folder)
    assert r.returncode == 0, r.stderr
    built = sorted(line.split()[1] for line in r.stderr.splitlines() if line.startswith("built "))
    assert built == ["look", "wall"]
    assert (folder / "out/plain.png").read_bytes() == (clean_small / "out/plain.png").read_bytes()
    assert (folder / "out/wall.png").read_bytes() != (clean_small / "out/wall.png").read_bytes()
    # deleting one output rebuilds only that: copied back from the cache, nothing recomputed
    os.unlink(folder / "out/plain.png")
    again = run_mrtool("build", "scene.toml", "-v", cwd=folder)
    assert [ln for ln in again.stderr.splitlines() if ln.startswith(("built ", "wrote "))] == \
        ["wrote out/plain.png"]


TILEABLE = """
[sources.brick]
color = "brick.png"
make_tileable = true
[sources.raw]
color = "brick.png"

[materials.wall]
layers = [ { source = "brick" } ]
[materials.wall_raw]
ao = "none"
layers = [ { source = "raw" } ]
"""


def test_make_tileable_in_a_recipe_gives_the_commands_bytes(tmp_path):
    """`make_tileable = true` is `mrtool make-tileable` before derive: the material's file is the
    one the commands give by hand, and only the photo left as it is gets the seam warning."""
    shutil.copy(FIXTURES / "skimage" / "brick.png", tmp_path / "brick.png")
    (tmp_path / "scene.toml").write_text(TILEABLE)
    r = run_mrtool("build", "scene.toml", "-v", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    warned = [ln.strip() for ln in r.stderr.splitlines() if "does not tile" in ln]
    # the photo as the recipe names it (relative to its folder), not its absolute path
    assert len(warned) == 1 and warned[0].startswith("raw.derive: warning: brick.png does not tile"), r.stderr
    assert "`make_tileable = true` on the source makes the photo tile first" in warned[0]
    assert "derive.wrap = false mirrors" in warned[0] and "mrtool make-tileable" not in warned[0]
    hand = tmp_path / "hand"
    hand.mkdir()
    # the cache's file names, since every mrtool file records the names of the files it read
    for args in (("make-tileable", tmp_path / "brick.png", "--kind", "color", "-o", "image.exr", "--bits", "float"),
                 ("derive", "image.exr", "--depth", "depth.exr", "--bits", "float"),
                 ("bake-ao", "depth.exr", "-o", "ao.exr", "--depth-scale", "0.05", "--bits", "float"),
                 ("pack", "--depth", "depth.exr", "--ao", "ao.exr", "--depth-scale", "0.05",
                  "-o", "wall.png", "--bits", "16")):
        step = run_mrtool(*args, cwd=hand)
        assert step.returncode == 0, (args, step.stderr)
    assert (hand / "wall.png").read_bytes() == (tmp_path / "out" / "wall.png").read_bytes()
    from mrtool import io
    from mrtool.inspect import seam_score

    # the tiled photo's depth tiles; the raw photo's keeps the seam the warning spoke of
    tiled = seam_score(io.read_image(tmp_path / "out" / "wall.png").pixels[..., 3:])["score"]
    raw = seam_score(io.read_image(tmp_path / "out" / "wall_raw.png").pixels[..., 3:])["score"]
    assert tiled < 1.5 < raw


def test_a_material_size_resamples_a_single_layer(tmp_path):
    from mrtool import io

    (tmp_path / "scene.toml").write_text('[sources.s]\nsynth = "bricks"\nsize = 64\n'
                                         '[materials.m]\nsize = 32\nlayers = [ { source = "s" } ]\n')
    r = run_mrtool("build", "scene.toml", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = io.read_image(tmp_path / "out" / "m.png")
    assert out.pixels.shape == (32, 32, 4) and out.metadata["kind"] == "meta-relief"


def test_a_steps_warnings_are_shown_without_v_and_a_chosen_no_ao_is_not_one(tmp_path):
    """A warning is news at the default verbosity (one line, naming the step), not only with -v;
    -q hides it. ao = "none" is the recipe's own choice: pack's "AO set to 1" is not said."""
    shutil.copy(FIXTURES / "skimage" / "brick.png", tmp_path / "brick.png")
    (tmp_path / "scene.toml").write_text('[sources.raw]\ncolor = "brick.png"\n[materials.m]\nao = "none"\n'
                                         'layers = [ { source = "raw" } ]\n')
    r = run_mrtool("build", "scene.toml", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[0].startswith("mrtool: warning: raw.derive: brick.png does not tile"), r.stderr
    assert len(lines) == 2 and lines[1].startswith("mrtool build: built")
    assert "AO set to 1" not in r.stderr
    (tmp_path / "out" / "m.png").unlink()
    shutil.rmtree(tmp_path / ".mrtool-cache")
    assert run_mrtool("build", "scene.toml", "-q", cwd=tmp_path).stderr == ""
    assert "AO set to 1" not in run_mrtool("build", "scene.toml", "-v", "--force", cwd=tmp_path).stderr
