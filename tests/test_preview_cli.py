"""`mrtool preview` as a user runs it: outputs, AOVs, stats, and clear errors that lose nothing."""

from __future__ import annotations

import numpy as np
import pytest

from mrtool import io, maps, synth

from .conftest import FIXTURES, assert_clean_error


@pytest.fixture(scope="module")
def relief(tmp_path_factory):
    folder = tmp_path_factory.mktemp("preview")
    depth = synth.synth("bricks", 64)
    ds = 0.05
    packed = maps.pack_relief(maps.normals_from_depth(depth, ds), np.ones_like(depth), depth)
    path = folder / "bricks_relief.png"
    io.write_image(path, packed, bits="16", metadata={"kind": "relief", "depth_scale": ds})
    return path


def test_renders_png_and_aov(mrtool, relief, tmp_path):
    out, aov = tmp_path / "x.png", tmp_path / "x.exr"
    color = FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_cc.jpg"
    r = mrtool("preview", relief, "-o", out, "--size", "48x32", "--aov", aov, "--color", color,
               "--mesh", "cube", "--stats", "--layer", f"{relief}:wn=0.5,wd=0.5,tile=2.5",
               "--layer", f"{tmp_path / 'never-read.png'}:wn=0,wd=0")
    assert r.returncode == 0, r.stderr
    img = io.read_image(out)
    assert img.pixels.shape == (32, 48, 3) and img.metadata["kind"] == "color"
    a = io.read_image(aov)
    assert sorted(a.channels) == ["depth", "hit", "u", "v"]  # EXR stores channels sorted by name
    hit = a.channel("hit")
    assert set(np.unique(hit)) == {0.0, 1.0} and hit.mean() > 0.1
    assert np.all((a.channel("depth")[hit > 0] >= 0) & (a.channel("depth")[hit > 0] <= 1))
    for stage in ("read", "raster", "shade", "write", "total"):
        assert stage in r.stderr


def test_one_number_is_a_square_size(mrtool, relief, tmp_path):
    # as synth --size N and a recipe's integer sizes
    out = tmp_path / "sq.png"
    r = mrtool("preview", relief, "-o", out, "--size", "24")
    assert r.returncode == 0, r.stderr
    assert io.read_image(out).pixels.shape == (24, 24, 3)


def test_sweep_writes_one_grid(mrtool, relief, tmp_path):
    out = tmp_path / "sweep.png"
    r = mrtool("preview", relief, "-o", out, "--size", "32x32", "--sweep", "ao=on,off")
    assert r.returncode == 0, r.stderr
    assert io.read_image(out).pixels.shape[1] > 64


def test_the_light_turns_about_the_up_axis(relief, tmp_path):
    from mrtool.preview import camera, sweep
    from mrtool.tasks import preview as task

    def render(name, **kw):
        task.preview(relief, tmp_path / name, size=(48, 48), **kw)
        return io.read_image(tmp_path / name).pixels

    # turning (1, 0, 1) by 90 degrees counter-clockwise seen from above gives (0, 1, 1), by hand
    np.testing.assert_allclose(camera.turn_about_up((1.0, 0.0, 1.0), 90), (0.0, 1.0, 1.0), atol=1e-15)
    np.testing.assert_allclose(camera.turn_about_up((0.3, -0.2, 0.5), -30.0),
                               camera.turn_about_up(camera.turn_about_up((0.3, -0.2, 0.5), 15.0), -45.0), atol=1e-15)
    turned = render("turned.png", light=(1.0, 0.0, 1.0), light_azimuth=90.0)
    by_hand = render("by_hand.png", light=(0.0, 1.0, 1.0))
    assert np.max(np.abs(turned - by_hand)) <= 1 / 255 + 1e-6
    # the default light, turned all the way round, is the default light; half way, another picture
    plain = render("plain.png")
    assert np.max(np.abs(render("round.png", light_azimuth=360.0) - plain)) <= 1 / 255 + 1e-6
    assert np.mean(np.abs(render("half.png", light_azimuth=180.0) - plain)) > 0.01
    assert io.read_image(tmp_path / "half.png").metadata["params"]["light_azimuth"] == 180.0
    assert "light_azimuth" not in io.read_image(tmp_path / "plain.png").metadata["params"]
    # as a sweep: four renders, labelled; shadows sweep their three modes
    name, key, values = sweep.parse_sweep("light-azimuth=0,90,180,270")
    assert (name, key, values) == ("light-azimuth", "light_azimuth", [0.0, 90.0, 180.0, 270.0])
    assert sweep.parse_sweep("shadows=on,ray,horizon,off")[2] == ["ray", "ray", "horizon", False]
    assert [sweep.label_for("shadows", v) for v in ("ray", "horizon", False)] == \
        ["shadows=ray", "shadows=horizon", "shadows=off"]


def test_a_light_sweep_from_the_command_line(mrtool, relief, tmp_path):
    r = mrtool("preview", relief, "-o", tmp_path / "four.png", "--size", "32", "--sweep", "light-azimuth=0,90,180,270")
    assert r.returncode == 0, r.stderr
    assert io.read_image(tmp_path / "four.png").pixels.shape[1] > 4 * 32
    assert_clean_error(mrtool("preview", relief, "-o", tmp_path / "x.png", "--light-azimuth", "inf"), 2,
                       "--light-azimuth")
    assert_clean_error(mrtool("preview", relief, "-o", tmp_path / "x.png", "--sweep", "shadows=maybe"), 2,
                       "ray, horizon or off")
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("args, code, needle", [
    (["--size", "12x"], 2, "--size"),
    (["--size", "0"], 2, "--size"),
    (["--mesh", "dodecahedron"], 2, "--mesh"),
    (["--spp", "3"], 2, "--spp"),
    (["--eye", "1,2"], 2, "--eye"),
    (["--aov", "a.png"], 2, "--aov"),
    (["--sweep", "colour=1,2"], 2, "--sweep"),
    (["--layer", "x.png:weight=2"], 2, "weight"),
    (["--depth-scale", "-0.1"], 2, "--depth-scale"),
    # 1e-100 underflowed float32 to 0 and was refused only as NaN in the output file
    (["--tile", "1e-100"], 2, "--tile 1e-100: must be 0.0001 to 10000 repeats"),
    (["--tile", "1e5"], 2, "--tile 100000: must be"),
    (["--sweep", "tile=0,1"], 2, "--sweep 'tile=0,1': tile 0: must be 0.0001 to 10000"),   # was "--tile 0"
    (["--mesh", "missing.obj"], 1, "missing.obj"),
    (["--color", "nope.jpg"], 1, "nope.jpg"),
])
def test_bad_values_are_clean_errors(mrtool, relief, tmp_path, args, code, needle):
    out = tmp_path / "bad.png"
    r = mrtool("preview", relief, "-o", out, "--size", "16x16", *[str(a) for a in args], cwd=tmp_path)
    assert_clean_error(r, code, needle)
    assert not out.exists()


def test_wrong_inputs_are_clean_errors(mrtool, tmp_path):
    colour = FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_cc.jpg"
    r = mrtool("preview", tmp_path / "none.png", "-o", tmp_path / "o.png")
    assert_clean_error(r, 1, "none.png")
    r = mrtool("preview", colour, "-o", tmp_path / "o.png")  # an RGB photo is not a relief texture
    assert_clean_error(r, 1, str(colour.name))
    r = mrtool("preview", colour, "-o", tmp_path / "no" / "dir" / "o.png")
    assert r.returncode != 0 and "Traceback" not in r.stderr


def test_color_takes_a_colour_or_a_grey_mask_never_packed_vectors(mrtool, relief, tmp_path):
    # before: the relief itself, or a normal map, given as --color was shown as the albedo, silently
    depth = synth.synth("bricks", 64)
    io.write_image(tmp_path / "n.png", maps.normals_from_depth(depth, 0.05) * 0.5 + 0.5, bits="8",
                   metadata={"kind": "normal", "depth_scale": 0.05})
    io.write_image(tmp_path / "ao.png", np.full((64, 64), 0.7, np.float32), bits="8", metadata={"kind": "ao"})
    for cmd, out in (("preview", "o.png"), ("view", "o.html")):
        for bad, kind in ((relief, "relief"), (tmp_path / "n.png", "normal")):
            r = mrtool(cmd, relief, "-o", tmp_path / out, "--color", bad)
            assert_clean_error(r, 1, f"{bad}: records mrtool:kind = {kind}", "--color")
            assert not (tmp_path / out).exists()
        # a grey mask (AO, curvature) as albedo is a look artists ask for, and a foreign file is
        # taken at its word
        colour = FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_cc.jpg"
        for good in (tmp_path / "ao.png", colour):
            r = mrtool(cmd, relief, "-o", tmp_path / out, "--color", good, *(["--size", "16"] if cmd == "preview" else []))
            assert r.returncode == 0, r.stderr


def test_obj_mesh(mrtool, relief, tmp_path):
    obj = tmp_path / "quad.obj"
    obj.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                   "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    r = mrtool("preview", relief, "-o", tmp_path / "q.png", "--mesh", obj, "--size", "32x32",
               "--aov", tmp_path / "q.exr")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    a = io.read_image(tmp_path / "q.exr")
    hit = a.channel("hit") > 0
    assert hit.mean() > 0.2
    # the whole texture once on the quad (the ray may run a little past the edge under the polygon)
    assert a.channel("u")[hit].min() >= -0.1 and a.channel("u")[hit].max() <= 1.1
    assert a.channel("u")[hit].max() - a.channel("u")[hit].min() > 0.8
    # one triangle unmapped (its three corners share one texture coordinate): drawn, and said
    half = tmp_path / "half.obj"
    half.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0.5 0.5\n"
                    "f 1/1 2/2 3/3\nf 1/4 3/4 4/4\n")
    for cmd, out in (("preview", "h.png"), ("view", "h.html")):
        r = mrtool(cmd, relief, "-o", tmp_path / out, "--mesh", half, *(("--size", "32x32") if cmd == "preview" else ()))
        assert r.returncode == 0, r.stderr
        assert (f"mrtool: warning: {half}: 1 of 2 triangles has texture coordinates that cover no area"
                in r.stderr), r.stderr
    bad = tmp_path / "novt.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    r = mrtool("preview", relief, "-o", tmp_path / "n.png", "--mesh", bad)
    assert_clean_error(r, 1, "texture coordinates")


def test_a_picture_of_nothing_says_so(mrtool, relief, tmp_path):
    r = mrtool("preview", relief, "-o", tmp_path / "ok.png", "--size", "32")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    # the camera looks away from the plane
    r = mrtool("preview", relief, "-o", tmp_path / "away.png", "--size", "32", "--eye", "0,0,-5", "--target", "0,0,-10")
    assert r.returncode == 0, r.stderr
    assert "0 pixels covered" in r.stderr and "mrtool: warning: the picture shows nothing of the mesh" in r.stderr
    # a mesh whose one triangle has no area (three points on a line)
    flat = tmp_path / "line.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nvt 0 0\nvt 1 0\nvt 1 1\nf 1/1 2/2 3/3\n")
    r = mrtool("preview", relief, "-o", tmp_path / "line.png", "--size", "32", "--mesh", flat)
    # refused as it is read (it drew an empty picture with a warning, and view an empty page)
    assert_clean_error(r, 1, "line.obj: every triangle of the OBJ has its corners on one point or line")
    assert not (tmp_path / "line.png").exists()


def test_bezier_reader_errors(tmp_path):
    from mrtool.errors import InputError

    p = tmp_path / "p.json"
    p.write_text('{"patches": [[[0, 0, 0]]]}')
    with pytest.raises(InputError, match="16"):
        io.read_bezier_patches(p)
    p.write_text("not json")
    with pytest.raises(InputError, match="JSON"):
        io.read_bezier_patches(p)


def test_help_imports_nothing_heavy():
    from mrtool.bench.startup import heavy_modules_loaded

    assert heavy_modules_loaded(["preview", "--help"]) == []


def test_task_is_deterministic_and_records_no_folders(relief, tmp_path):
    from mrtool.tasks.preview import preview

    a, b = tmp_path / "a.png", tmp_path / "b.png"
    ra = preview(relief, a, size=(40, 30), mesh="teapot", layers=[f"{relief}:wn=0.5,wd=0.5,tile=1.5"])
    preview(relief, b, size=(40, 30), mesh="teapot", layers=[f"{relief}:wn=0.5,wd=0.5,tile=1.5"])
    assert a.read_bytes() == b.read_bytes()
    assert ra["written"] == [str(a)] and str(relief) in ra["read"] and any(p.endswith("teapot_bezier.json") for p in ra["read"])
    params = io.read_image(a).metadata["params"]
    assert str(tmp_path) not in str(params) and str(relief.parent) not in str(params)
    assert params["layers"] == [f"{relief.name}:wn=0.5,wd=0.5,tile=1.5"]


def _modules_after(args, cwd) -> set[str]:
    """The modules a fresh interpreter has imported after running ``mrtool ARGS`` (in ``cwd``)."""
    import subprocess
    import sys

    code = ("import sys\nfrom mrtool.cli import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit as e:\n"
            "    assert not e.code, e.code\nprint(' '.join(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                         cwd=cwd, check=True).stdout
    return set(out.split("\n")[-2].split())


@pytest.mark.parametrize("mesh", ["plane", "teapot"])
def test_a_preview_imports_only_what_it_needs(relief, tmp_path, mesh):
    """Issue 14: the kernels are C (no numba, nothing compiled); the built-in meshes need no trimesh
    (only reading an OBJ does) and no scipy; without AO and shadows nothing of mrtool.ao loads,
    while a horizon-shadowed preview does need it (it bakes the horizon map)."""
    plain = _modules_after(["preview", relief, "-o", "a.png", "--size", "16x16", "--mesh", mesh,
                            "--no-ao", "--no-shadows"], tmp_path)
    assert {"mrtool._native.relief", "mrtool._native.raster"} <= plain
    assert not {"numba", "scipy", "trimesh", "mrtool.ao"} & plain
    default = _modules_after(["preview", relief, "-o", "b.png", "--size", "16x16", "--mesh", mesh], tmp_path)
    assert not {"numba", "scipy", "trimesh"} & default
    horizon = _modules_after(["preview", relief, "-o", "c.png", "--size", "16x16", "--mesh", mesh,
                              "--shadows", "horizon"], tmp_path)
    assert "mrtool.ao" in horizon and "trimesh" not in horizon


def test_a_layer_that_is_its_base_again_is_read_once_with_the_same_image(relief, tmp_path, reads):
    import shutil

    from mrtool.tasks import preview as task

    (tmp_path / "copy").mkdir()
    shutil.copy(relief, tmp_path / "copy" / relief.name)
    task.preview(str(relief), str(tmp_path / "once.png"), size=(32, 32),
                 layers=[f"{relief}:wn=0.5,wd=0.5,tile=2"])
    assert reads == [str(relief)]
    task.preview(str(relief), str(tmp_path / "twice.png"), size=(32, 32),
                 layers=[f"{tmp_path / 'copy' / relief.name}:wn=0.5,wd=0.5,tile=2"])
    assert (tmp_path / "once.png").read_bytes() == (tmp_path / "twice.png").read_bytes()


def test_pixels_covered_counts_pixels_whatever_the_supersampling(mrtool, relief, tmp_path):
    # with --spp 64 a 32 x 32 picture said "36688 pixels covered": samples, not pixels
    import re

    counts = []
    for spp in ("1", "64"):
        r = mrtool("preview", relief, "-o", tmp_path / f"p{spp}.png", "--size", "32x32", "--spp", spp)
        assert r.returncode == 0, r.stderr
        counts.append(int(re.search(r"(\d+) pixels covered", r.stderr)[1]))
    assert 0 < counts[0] <= counts[1] <= 32 * 32
    assert counts[1] - counts[0] <= 4 * 32   # only edge pixels, partly covered, can differ
