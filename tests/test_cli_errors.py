"""Bad input through the installed console script: clear one-line messages, right exit codes."""

from __future__ import annotations

import os

import numpy as np
import OpenEXR
import pytest

from mrtool import io

from .conftest import FIXTURES, assert_clean_error


def _exr_with_nan(path):
    plane = np.zeros((6, 7), np.float32)
    plane[1, 4] = np.nan
    plane[5, 0] = np.inf
    plane[5, 6] = -np.inf
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"Y": plane}) as f:
        f.write(str(path))


def test_missing_file(mrtool, tmp_path):
    assert_clean_error(mrtool("info", tmp_path / "nope.png"), 1, "nope.png", "no such file")


def test_directory(mrtool, tmp_path):
    assert_clean_error(mrtool("info", tmp_path), 1, str(tmp_path), "directory")


def test_zero_byte(mrtool, tmp_path):
    (tmp_path / "z.png").write_bytes(b"")
    assert_clean_error(mrtool("info", tmp_path / "z.png"), 1, "z.png", "empty")


def test_text_named_png(mrtool, tmp_path):
    (tmp_path / "t.png").write_text("not an image\n")
    assert_clean_error(mrtool("info", tmp_path / "t.png"), 1, "t.png", "not a readable image")


def test_truncated_png(mrtool, tmp_path):
    src = (FIXTURES / "skimage" / "brick.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(src[: len(src) // 3])
    r = mrtool("info", tmp_path / "cut.png")
    assert_clean_error(r, 1, "cut.png", "truncated")
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr  # libpng's own chatter is folded in


def test_nan_inf_exr_is_reported_by_info(mrtool, tmp_path):
    _exr_with_nan(tmp_path / "bad.exr")
    r = mrtool("info", tmp_path / "bad.exr")
    assert r.returncode == 0, r.stderr
    assert "NaN: 1  Inf: 2" in r.stdout
    r = mrtool("info", "--json", tmp_path / "bad.exr")
    import json

    d = json.loads(r.stdout)[0]
    assert (d["nan"], d["inf"]) == (1, 2)


def test_nan_inf_refused_by_computing_code(tmp_path):
    """A computing command refuses NaN/Inf with the count and first position (the shared check)."""
    from mrtool import maps
    from mrtool.errors import InputError

    _exr_with_nan(tmp_path / "bad.exr")
    img = io.read_image(tmp_path / "bad.exr")
    with pytest.raises(InputError, match=r"bad\.exr: holds 3 NaN/Inf values, first at row 1, column 4"):
        maps.depth_from_image(img)


def test_unwritable_output_folder(mrtool, tmp_path):
    r = mrtool("synth", "flat", "-o", tmp_path / "missing" / "x.png")
    assert_clean_error(r, 1, "missing", "does not exist")
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    r = mrtool("synth", "flat", "-o", blocker / "x.png")
    assert_clean_error(r, 1, "afile")


def test_usage_errors_exit_2(mrtool, tmp_path):
    assert_clean_error(mrtool("synth", "nosuch", "-o", tmp_path / "x.png"), 2, "nosuch")
    assert_clean_error(mrtool("synth", "flat", "-o", tmp_path / "x.png", "--bits", "half"), 2, "--bits half", "PNG")
    assert_clean_error(mrtool("synth", "flat", "-o", tmp_path / "x.bmp"), 2, ".bmp")
    # synth's maps are square: one number, or NxN; a non-square size says so
    assert_clean_error(mrtool("synth", "flat", "-o", tmp_path / "x.png", "--size", "64x32"), 2,
                       "--size 64x32", "square", "--size 64")
    assert_clean_error(mrtool("synth", "flat", "-o", tmp_path / "x.png", "--size", "0"), 2, "--size", "1 to 16384")
    # a negative seed was numpy's ValueError, "internal error", exit 1; a seed of a kind that has no
    # randomness was ignored without a word
    assert_clean_error(mrtool("synth", "noise", "-o", tmp_path / "x.png", "--seed", "-1"), 2, "--seed", "-1", ">=0")
    assert_clean_error(mrtool("synth", "sine", "-o", tmp_path / "x.png", "--seed", "3"), 2, "--seed", "sine has no seed")
    assert not (tmp_path / "x.png").exists()
    square = tmp_path.parent / f"{tmp_path.name}_sq.png"   # (the folder itself must stay empty)
    assert mrtool("synth", "flat", "-o", square, "--size", "8x8").returncode == 0
    assert io.read_image(square).pixels.shape[:2] == (8, 8)
    assert_clean_error(mrtool("--threads", "0", "info", "x"), 2, "--threads")
    assert_clean_error(mrtool("info", "x", env={"MRTOOL_THREADS": "many"}), 2, "MRTOOL_THREADS")
    assert_clean_error(mrtool("bench", "nosuch"), 2, "nosuch")
    # bench --write found out that it could not write its figures only after minutes of timing
    r = mrtool("bench", "startup", "--write", cwd=tmp_path)
    assert_clean_error(r, 1, "--doc docs/benchmarks.md: folder", "run from the project's folder")
    assert "mrtool bench startup ..." not in r.stderr   # refused before any benchmark ran
    assert_clean_error(mrtool("bench", "startup", "--doc", tmp_path / "b.md"), 2, "--doc", "--write")
    depth = FIXTURES / "redeclipse_wicked_wickedstone5" / "wickedstone5z.jpg"
    assert_clean_error(mrtool("normals", depth, "-o", tmp_path / "n.png"), 2, "Missing option '--depth-scale'")
    assert not list(tmp_path.iterdir())


def test_two_values_for_a_one_value_option_say_what_it_takes(mrtool, tmp_path):
    """`--size 512 512` (a habit from other tools): click's "unexpected extra argument" gets the
    option's one value named."""
    relief = tmp_path / "r.png"
    assert mrtool("synth", "pits", "--size", "16", "-o", relief).returncode == 0
    r = mrtool("preview", relief, "-o", tmp_path / "p.png", "--size", "64", "64")
    assert_clean_error(r, 2, "Got unexpected extra argument (64): --size takes one value, WxH;",
                       "see 'mrtool preview --help'")
    r = mrtool("preview", relief, "-o", tmp_path / "p.png", "--eye", "0", "0", "3")
    assert_clean_error(r, 2, "unexpected extra arguments (0 3): --eye takes one value, X,Y,Z;")
    # an extra argument that follows no option's value gets no such hint
    r = mrtool("synth", "pits", "bricks", "-o", tmp_path / "s.png")
    assert_clean_error(r, 2, "Got unexpected extra argument (bricks); see 'mrtool synth --help'")
    assert not (tmp_path / "p.png").exists()


@pytest.mark.parametrize("args,said", [
    (["derive", "{photo}", "--depth", "{out}", "--green", "directx"], "--green directx is the convention of the "
                                                                      "written normals: give --normal or --relief"),
    (["derive", "{photo}", "--depth", "{out}", "--light-weight", "0.5"], "--light-weight weighs the key-light "
                                                                         "relief: give --light DEG too"),
    (["unpack", "{relief}", "--depth", "{out}", "--green", "directx"], "give --normal or --bent-normal too"),
    (["unpack", "{relief}", "--normal", "{out}", "--height"], "--height writes the depth as a height map: give "
                                                              "--depth FILE too"),
    (["bake-ao", "{depth}", "-o", "{out}", "--depth-scale", "0.05", "--horizon-azimuths", "swept"],
     "--horizon-azimuths swept chooses how the horizon map is made: give --horizons FILE too"),
    (["pack", "--depth", "{depth}", "--depth-scale", "0.05", "-o", "{out}", "--bake-ao", "--ao-rescale"],
     "--ao-rescale applies Eq. 6 to an --ao map baked at another depth scale: give --ao FILE"),
    (["preview", "{relief}", "-o", "{out}", "--steps", "64"], "--steps sets the linear search; the exact search "
                                                             "(the default) has no steps: add --search linear"),
    (["preview", "{relief}", "-o", "{out}", "--no-shadows", "--shadows", "horizon"],
     "--no-shadows and --shadows horizon contradict each other"),
])
def test_an_option_that_means_nothing_without_another_is_refused_not_ignored(mrtool, tmp_path, args, said):
    relief, depth = tmp_path / "r.png", tmp_path / "d.png"
    assert mrtool("synth", "pits", "--size", "16", "-o", depth).returncode == 0
    assert mrtool("pack", "--depth", depth, "--depth-scale", "0.05", "-o", relief).returncode == 0
    out = tmp_path / "out.png"
    names = {"photo": FIXTURES / "skimage" / "gravel.png", "relief": relief, "depth": depth, "out": out}
    r = mrtool(*[a.format(**names) for a in args])
    assert_clean_error(r, 2, said)
    assert not out.exists()


def test_steps_are_taken_where_a_linear_search_uses_them(mrtool, tmp_path):
    relief, depth = tmp_path / "r.png", tmp_path / "d.png"
    assert mrtool("synth", "pits", "--size", "16", "-o", depth).returncode == 0
    assert mrtool("pack", "--depth", depth, "--depth-scale", "0.05", "-o", relief).returncode == 0
    for extra in (["--search", "linear"], ["--sweep", "search=exact,linear"]):
        r = mrtool("preview", relief, "-o", tmp_path / "p.png", "--size", "16x16", "--steps", "8", *extra)
        assert r.returncode == 0, r.stderr


def test_every_required_option_is_reported_missing():
    """click 8.3+ takes an explicit default=None for a given value and then never says a required
    option is missing (the command ran on with None): a required option must have no default."""
    import click

    from mrtool.cli import cli

    def commands(group, prefix=""):
        for name, cmd in group.commands.items():
            yield prefix + name, cmd
            if isinstance(cmd, click.Group):
                yield from commands(cmd, prefix + name + " ")

    silent = []
    for name, cmd in commands(cli):
        ctx = click.Context(cmd)
        for p in cmd.params:
            if p.required:
                value, _source = p.consume_value(ctx, {})  # what the command gets when the option is left out
                try:
                    p.process_value(ctx, value)
                    silent.append((name, p.name))
                except click.MissingParameter:
                    pass
    assert silent == []


def test_existing_output_left_intact_on_failure(mrtool, tmp_path):
    out = tmp_path / "keep.png"
    assert mrtool("synth", "bricks", "--size", "16", "-o", out).returncode == 0
    before = out.read_bytes()
    r = mrtool("synth", "bricks", "--size", "16", "-o", out, "--bits", "float")
    assert r.returncode == 2
    assert out.read_bytes() == before


def test_info_json_is_valid_for_an_all_nan_map(mrtool, tmp_path):
    import json

    plane = np.full((3, 3), np.nan, np.float32)
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"Y": plane}) as f:
        f.write(str(tmp_path / "nan.exr"))
    r = mrtool("info", "--json", tmp_path / "nan.exr")
    assert r.returncode == 0
    d = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"invalid JSON constant {c}"))[0]
    assert d["nan"] == 9 and d["stats"][0]["mean"] is None


def test_wrong_kind_inputs_are_refused(mrtool, tmp_path):
    """A file mrtool wrote says what it holds (mrtool:kind); given where another kind belongs (an AO
    map as depth, a horizon map's RGBA as a relief texture...), it is refused with exit 1, naming
    the file and its kind, and nothing is written. A channel named with --channel is read anyway."""
    photo = FIXTURES / "redeclipse_wicked_wickedstone5" / "wickedstone5.jpg"
    d, n, ao, bn, hz, cv = (tmp_path / f for f in ("d.png", "n.png", "ao.png", "bn.png", "hz.png", "cv.png"))
    r = mrtool("derive", photo, "--depth", d, "--normal", n)
    assert r.returncode == 0, r.stderr
    r = mrtool("bake-ao", d, "-o", ao, "--depth-scale", "0.05", "--bent-normal", bn, "--horizons", hz,
               "--curvature", cv)
    assert r.returncode == 0, r.stderr
    h0 = tmp_path / "hz_0.png"
    relief = tmp_path / "relief.png"
    assert mrtool("pack", "--normal", n, "--depth", d, "--ao", ao, "--depth-scale", "0.05", "-o", relief).returncode == 0
    out = tmp_path / "out.png"
    cases = [
        (("bake-ao", ao, "-o", out, "--depth-scale", "0.05"), ao, "kind = ao"),
        (("bake-ao", h0, "-o", out, "--depth-scale", "0.05"), h0, "kind = horizon"),
        (("curvature", cv, "-o", out, "--depth-scale", "0.05"), cv, "kind = curvature"),
        (("normals", ao, "-o", out, "--depth-scale", "0.05"), ao, "an AO map"),
        (("derive", d, "--depth", out), d, "kind = depth"),
        (("pack", "--normal", bn, "--depth", d, "--depth-scale", "0.05", "-o", out), bn, "a bent normal map"),
        (("pack", "--normal", n, "--depth", d, "--ao", cv, "--depth-scale", "0.05", "-o", out), cv, "curvature"),
        (("pack", "--normal", n, "--depth", ao, "--depth-scale", "0.05", "-o", out), ao, "a depth map"),
        (("preview", h0, "-o", out, "--size", "16x16"), h0, "a horizon map"),
        (("preview", ao, "-o", out, "--size", "16x16"), ao, "a packed relief texture or a grey depth map"),
        (("unpack", h0, "--depth", out), h0, "kind = horizon"),
        (("integrate", bn, "-o", out), bn, "a normal map"),
        (("combine", relief, h0, "-o", out), h0, "a layer"),
        (("rescale-ao", cv, "-o", out, "--scale", "2"), cv, "an AO map"),
    ]
    for args, culprit, needle in cases:
        assert_clean_error(mrtool(*args), 1, str(culprit), needle)
        assert not out.exists(), args
    # a channel the user names is read whatever the file records
    r = mrtool("bake-ao", h0, "--channel", "A", "-o", out, "--depth-scale", "0.05")
    assert r.returncode == 0 and out.exists(), r.stderr


def test_a_relief_to_jpeg_is_refused_before_any_work(mrtool, tmp_path):
    # JPEG holds no alpha: pack baked its AO (5 s at 2048) and combine read every layer before the
    # write failed, exit 1; a recipe failed mid-build naming a file in its cache
    from mrtool import synth

    depth = tmp_path / "d.png"
    io.write_image(depth, synth.synth("pits", 32), bits="16")
    runs = {
        "pack": ["pack", "--depth", depth, "--bake-ao", "--depth-scale", "0.05", "-o", tmp_path / "r.jpg"],
        "derive": ["derive", FIXTURES / "skimage" / "gravel.png", "--relief", tmp_path / "r.jpg"],
    }
    for args in runs.values():
        r = mrtool(*args)
        assert_clean_error(r, 2, "r.jpg: a packed relief texture (RG normal XY, B AO, A depth) has 4 channels; "
                                 "JPEG holds 1 or 3 channels, not 4; use .png, .tif or .exr")
    assert mrtool(*runs["pack"][:-1], tmp_path / "r.png").returncode == 0
    assert_clean_error(mrtool("combine", tmp_path / "r.png", "-o", tmp_path / "m.jpeg"), 2, "-o", "m.jpeg", "4 channels")
    assert sorted(os.listdir(tmp_path)) == ["d.png", "r.png"]
    (tmp_path / "s.toml").write_text('[sources.p]\nsynth = "pits"\nsize = 16\n'
                                     '[materials.m]\nout = "m.jpg"\nlayers = [ { source = "p" } ]\n')
    r = mrtool("build", tmp_path / "s.toml")
    assert_clean_error(r, 1, "recipe", "materials.m.out: m.jpg: a material is a packed RGBA relief texture; JPEG holds")
    assert ".mrtool-cache" not in r.stderr and not (tmp_path / ".mrtool-cache").exists()


def test_bare_mrtool_shows_its_help_and_debug_keeps_the_exit_code(mrtool, tmp_path):
    """Bare `mrtool` printed its whole help as one 1,500-character error line; `--debug` turned a
    usage error's exit 2 into 1 (the error escaped with its traceback)."""
    r = mrtool()
    assert r.returncode == 2 and r.stderr.startswith("Usage: mrtool [OPTIONS] COMMAND")
    assert len(r.stderr.splitlines()) > 10 and "mrtool: error" not in r.stderr
    depth = tmp_path / "d.png"
    assert mrtool("synth", "pits", "--size", "16", "-o", depth).returncode == 0
    plain = mrtool("pack", "--depth", depth, "--depth-scale", "0", "-o", tmp_path / "x.png")
    debug = mrtool("--debug", "pack", "--depth", depth, "--depth-scale", "0", "-o", tmp_path / "x.png")
    assert plain.returncode == debug.returncode == 2
    assert "Traceback" in debug.stderr and debug.stderr.strip().splitlines()[-1] == plain.stderr.strip()


def test_an_option_without_its_value_points_at_its_commands_help(mrtool, tmp_path):
    # click reports it with no context, and the pointer said 'mrtool --help', where the option is not
    for args, where in [(("bake-ao", "d.png", "-o", "x.png", "--depth-scale"), "mrtool bake-ao --help"),
                        (("bench", "--doc"), "mrtool bench --help"),
                        (("--max-pixels", "5", "preview", "r.png", "--size"), "mrtool preview --help"),
                        (("--threads",), "mrtool --help")]:
        assert_clean_error(mrtool(*args, cwd=tmp_path), 2, "requires an argument", f"see '{where}'")
    # a global option at fault, even misspelled, before the command: mrtool's help, where it is
    for args, needle in [(("--thread", "2", "info", "x.png"), "No such option '--thread'"),
                         (("--threads", "0", "info", "x.png"), "Invalid value for '--threads'")]:
        assert_clean_error(mrtool(*args, cwd=tmp_path), 2, needle, "see 'mrtool --help'")
    assert_clean_error(mrtool("bake-ao", "--bogus", cwd=tmp_path), 2, "see 'mrtool bake-ao --help'")


def test_a_file_whose_name_starts_with_a_dash_gets_told_how_to_name_it(mrtool, tmp_path):
    assert mrtool("synth", "pits", "--size", "8", "-o", tmp_path / "-rel.png").returncode == 0
    r = mrtool("info", "-rel.png", cwd=tmp_path)
    assert_clean_error(r, 2, "No such option '-r' (-rel.png is a file: name it ./-rel.png, or put -- before the files)")
    assert mrtool("info", "--", "-rel.png", cwd=tmp_path).returncode == 0
    assert "is a file" not in mrtool("info", "-zzz", cwd=tmp_path).stderr
