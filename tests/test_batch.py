"""Several inputs in one process (issue 14): mrtool.batch.plan and the per-map commands' batch mode."""

from __future__ import annotations

import os

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mrtool.batch import expand, fields, plan
from mrtool.errors import UsageError
from tests.conftest import FIXTURES, assert_clean_error


def test_fields_and_expand():
    assert fields("maps/rock.png") == {"stem": "rock", "name": "rock.png", "dir": "maps"}
    assert fields("rock.tar.png")["stem"] == "rock.tar"
    assert fields("rock.png")["dir"] == "."
    assert expand("{dir}/{stem}_ao.png", "maps/rock.png") == "maps/rock_ao.png"
    assert expand("out/{name}", "a/b.exr") == "out/b.exr"
    with pytest.raises(UsageError, match=r"unknown placeholder \{sterm\}"):
        expand("{sterm}.png", "a.png")


def test_plan_single_input_is_a_plain_file_name():
    assert plan(["a.png"], {"-o": "b.png", "--side-by-side": None}, main="-o") == [
        ("a.png", {"-o": "b.png", "--side-by-side": None})]


def test_plan_patterns_and_out_dir():
    jobs = plan(["x/a.png", "y/b.png"], {"-o": "{stem}_ao.png", "--sheet": "{dir}/{stem}_s.png"}, main="-o")
    assert jobs == [("x/a.png", {"-o": "a_ao.png", "--sheet": "x/a_s.png"}),
                    ("y/b.png", {"-o": "b_ao.png", "--sheet": "y/b_s.png"})]
    jobs = plan(["x/a.png", "y/b.png"], {"-o": None}, "out", main="-o")
    assert [o["-o"] for _, o in jobs] == [os.path.join("out", "a.png"), os.path.join("out", "b.png")]


@pytest.mark.parametrize("inputs, outputs, out_dir, needle", [
    (["a.png", "b.png"], {"-o": "same.png"}, None, "would all write -o same.png"),
    (["x/a.png", "y/a.png"], {"-o": "{stem}_ao.png"}, None, "would both write a_ao.png"),
    (["x/a.png", "y/a.png"], {"-o": None}, "out", "would both write"),
    (["a.jpg", "b.jpg"], {"-o": "{stem}_x.png", "--depth": "{stem}.png", "--normal": "{stem}.png"}, None,
     "would both write"),
    (["a.png", "a_ao.png"], {"-o": "{stem}_ao.png"}, None, "another input of this run"),
    # the second input's output is itself: refused before the first input is made
    (["x.png", "self/y.png"], {"-o": None}, "self", "-o for self/y.png would write self/y.png, which is its own input"),
    (["a.png", "b.png"], {"-o": "{sterm}.png"}, None, "unknown placeholder {sterm}"),
    (["a.png"], {"-o": "{stem.png"}, None, "a '{' with no '}' after it opens no placeholder"),
    (["a.png", "b.png"], {"-o": "x_{stem}_{dir.png"}, None, "a '{' with no '}' after it"),
    (["a.png"], {"-o": None}, None, "give -o FILE"),
    ([], {"-o": "x.png"}, None, "no input files"),
])
def test_plan_refuses(inputs, outputs, out_dir, needle):
    with pytest.raises(UsageError) as e:
        plan(inputs, outputs, out_dir, main="-o")
    assert needle in str(e.value)


def test_braces_that_close_are_names_not_typos():
    # 'x{draft-1}.png' is a file name (the unclosed-brace check refused it for a while)
    for name in ("x{draft-1}.png", "x{a b}.png", "{draft-1}/x.png"):
        assert plan(["a.png"], {"-o": name}, main="-o")[0][1]["-o"] == name


def test_plan_refuses_overwriting_other_inputs():
    with pytest.raises(UsageError, match="another input"):
        plan(["a.png", "b.png"], {"-o": "{stem}_r.png"}, main="-o", also_read=["b_r.png"])


@given(st.lists(st.from_regex(r"[a-z]{1,6}", fullmatch=True), min_size=1, max_size=8, unique=True),
       st.sampled_from(["{stem}_ao.png", "{dir}/{stem}_r.{name}", "o/{stem}.{stem}.exr"]))
def test_plan_distinct_stems_give_distinct_outputs(stems, pattern):
    inputs = [f"in/{s}.png" for s in stems]
    if len(inputs) > 1:   # a pattern that gives each input back is refused, whatever the inputs
        with pytest.raises(UsageError, match="which is its own input"):
            plan(inputs, {"-o": "{dir}/{name}"}, main="-o")
    jobs = plan(inputs, {"-o": pattern}, main="-o")
    outs = [o["-o"] for _, o in jobs]
    assert [src for src, _ in jobs] == inputs
    assert len(set(outs)) == len(outs) and all(s in o for s, o in zip(stems, outs, strict=True))


# --- the commands --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    from tests.conftest import run_mrtool

    d = tmp_path_factory.mktemp("batch")
    for kind, sub in (("noise", "a"), ("bricks", "b"), ("weave", "c")):
        (d / sub).mkdir()
        r = run_mrtool("synth", kind, "-o", d / sub / "m.png", "--size", "32")
        assert r.returncode == 0, r.stderr
    return d


def _same_as_single(mrtool, tmp_path, batch_out, single_args):
    single = tmp_path / ("single" + batch_out.suffix)
    r = mrtool(*single_args, "-o", single)
    assert r.returncode == 0, r.stderr
    assert batch_out.read_bytes() == single.read_bytes()


def test_bake_ao_batch_matches_single_runs(mrtool, maps, tmp_path):
    srcs = [maps / s / "m.png" for s in "abc"]
    r = mrtool("bake-ao", *srcs, "-o", "{dir}/{stem}_ao.png", "--depth-scale", "0.1")
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("wrote ") == 3
    for src in srcs:
        _same_as_single(mrtool, tmp_path, src.parent / "m_ao.png", ["bake-ao", src, "--depth-scale", "0.1"])


def test_normals_integrate_rescale_batch_with_out_dir(mrtool, maps, tmp_path):
    srcs = [maps / s / "m.png" for s in "ab"]
    out = tmp_path / "n"
    r = mrtool("normals", *srcs, "-o", "{stem}_{name}", "--out-dir", out, "--depth-scale", "0.05")
    assert r.returncode == 2 and "would both write" in r.stderr and not out.exists()
    r = mrtool("normals", srcs[0], srcs[1], "-o", "{stem}.png", "--out-dir", tmp_path / "n0")
    assert r.returncode == 2  # --depth-scale missing: click's own usage error
    r = mrtool("normals", *srcs, "-o", "n_{stem}.png", "--out-dir", out, "--depth-scale", "0.05")
    assert r.returncode == 2  # both stems are "m"
    # an --out-dir that is a file, or lies under one: one line (before: "internal error: FileExistsError")
    for where in (srcs[0], srcs[0] / "sub"):
        r = mrtool("normals", srcs[0], "--out-dir", where, "--depth-scale", "0.05")
        assert_clean_error(r, 1, f"--out-dir {where}: ")
    (tmp_path / "x").mkdir()
    a, b = tmp_path / "x" / "a.png", tmp_path / "x" / "b.png"
    a.write_bytes(srcs[0].read_bytes())
    b.write_bytes(srcs[1].read_bytes())
    r = mrtool("normals", a, b, "--out-dir", out, "-o", "{stem}_n.png", "--depth-scale", "0.05")
    assert r.returncode == 0, r.stderr
    _same_as_single(mrtool, tmp_path, out / "b_n.png", ["normals", b, "--depth-scale", "0.05"])
    r = mrtool("integrate", out / "a_n.png", out / "b_n.png", "-o", "{dir}/{stem}_z.tif", "--bits", "float")
    assert r.returncode == 0, r.stderr
    _same_as_single(mrtool, tmp_path, out / "a_n_z.tif", ["integrate", out / "a_n.png", "--bits", "float"])
    # curvature took one DEPTH, and -o '{stem}_c.png' wrote a file of that very name
    r = mrtool("curvature", a, b, "-o", "{dir}/{stem}_c.png", "--depth-scale", "0.05")
    assert r.returncode == 0, r.stderr
    _same_as_single(mrtool, tmp_path, tmp_path / "x" / "b_c.png", ["curvature", b, "--depth-scale", "0.05"])
    assert not list(tmp_path.rglob("{stem}*"))


def test_rescale_unpack_pack_derive_batch(mrtool, maps, tmp_path):
    srcs = [maps / s / "m.png" for s in "ab"]
    for i, src in enumerate(srcs):
        r = mrtool("bake-ao", src, "-o", tmp_path / f"ao{i}.png", "--depth-scale", "0.1")
        assert r.returncode == 0, r.stderr
        r = mrtool("normals", src, "-o", tmp_path / f"n{i}.png", "--depth-scale", "0.1")
        assert r.returncode == 0, r.stderr
    aos = [tmp_path / "ao0.png", tmp_path / "ao1.png"]
    r = mrtool("rescale-ao", *aos, "-o", "{dir}/{stem}_x2.png", "--scale", "2")
    assert r.returncode == 0, r.stderr
    _same_as_single(mrtool, tmp_path, tmp_path / "ao1_x2.png", ["rescale-ao", aos[1], "--scale", "2"])
    # an 8-channel horizon map cannot go to PNG: refused with the plan, before ao0 is rescaled (it
    # was written first, then the batch stopped with exit 2); a missing input still fails in its
    # turn, so that -k goes past it
    r = mrtool("bake-ao", srcs[0], "-o", tmp_path / "ao_h.png", "--depth-scale", "0.1", "--horizons", tmp_path / "h.exr")
    assert r.returncode == 0, r.stderr
    r = mrtool("rescale-ao", aos[0], tmp_path / "h.exr", "--scale", "2", "--out-dir", tmp_path / "ex", "-o", "{stem}.png")
    assert_clean_error(r, 2, "h.exr holds 8 horizon channels")
    assert not (tmp_path / "ex").exists()
    r = mrtool("rescale-ao", tmp_path / "gone.png", aos[0], "--scale", "2", "-o", "{dir}/{stem}_k.png", "-k")
    assert r.returncode == 1 and (tmp_path / "ao0_k.png").exists(), r.stderr

    # pack: the k-th --normal and --ao go with the k-th --depth; outputs named after the depth file
    d0, d1 = tmp_path / "d0.png", tmp_path / "d1.png"
    d0.write_bytes(srcs[0].read_bytes())
    d1.write_bytes(srcs[1].read_bytes())
    r = mrtool("pack", "--normal", tmp_path / "n0.png", "--depth", d0, "--ao", aos[0],
               "--normal", tmp_path / "n1.png", "--depth", d1, "--ao", aos[1],
               "--depth-scale", "0.1", "-o", "{dir}/{stem}_relief.png")
    assert r.returncode == 0, r.stderr
    _same_as_single(mrtool, tmp_path, tmp_path / "d1_relief.png",
                    ["pack", "--normal", tmp_path / "n1.png", "--depth", d1, "--ao", aos[1], "--depth-scale", "0.1"])
    r = mrtool("pack", "--normal", tmp_path / "n0.png", "--depth", d0, "--depth", d1,
               "--depth-scale", "0.1", "-o", "{stem}_r.png")
    assert_clean_error(r, 2, "--normal", "--depth")

    reliefs = [tmp_path / "d0_relief.png", tmp_path / "d1_relief.png"]
    r = mrtool("unpack", *reliefs, "--out-dir", tmp_path / "u", "--ao", "{stem}_ao.png", "--normal", "{stem}_n.png")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path / "u")) == ["d0_relief_ao.png", "d0_relief_n.png", "d1_relief_ao.png",
                                                  "d1_relief_n.png"]
    single = tmp_path / "single_ao.png"
    assert mrtool("unpack", reliefs[1], "--ao", single).returncode == 0
    assert (tmp_path / "u" / "d1_relief_ao.png").read_bytes() == single.read_bytes()

    # derive takes photos (a depth map mrtool wrote is refused as one: it records its kind)
    c0, c1 = tmp_path / "c0.png", tmp_path / "c1.png"
    c0.write_bytes((FIXTURES / "skimage" / "gravel.png").read_bytes())
    c1.write_bytes((FIXTURES / "skimage" / "brick.png").read_bytes())
    r = mrtool("derive", c0, c1, "--depth", "{dir}/{stem}_depth.png", "--normal", "{stem}_normal.png",
               "--out-dir", tmp_path / "dv")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "dv" / "c1_normal.png").exists()
    assert (tmp_path / "c1_depth.png").exists()  # {dir} of an absolute input is absolute: not under --out-dir
    assert mrtool("derive", c1, "--normal", tmp_path / "single_normal.png").returncode == 0
    assert (tmp_path / "dv" / "c1_normal.png").read_bytes() == (tmp_path / "single_normal.png").read_bytes()


def test_batch_refusal_writes_nothing(mrtool, maps, tmp_path):
    srcs = [maps / s / "m.png" for s in "ab"]
    r = mrtool("bake-ao", *srcs, "-o", tmp_path / "{stem}.png", "--depth-scale", "0.1")
    assert_clean_error(r, 2, "would both write")
    assert os.listdir(tmp_path) == []


def test_bake_ao_batch_extra_outputs_take_patterns(mrtool, maps, tmp_path):
    srcs = [maps / s / "m.png" for s in "ab"]
    r = mrtool("bake-ao", *srcs, "--out-dir", tmp_path, "-o", "{stem}_{dir}.png", "--depth-scale", "0.1",
               "--curvature", "c_{stem}.png")
    assert_clean_error(r, 2, "would both write")  # {dir} is the whole folder path: c_m.png twice
    r = mrtool("bake-ao", srcs[0], srcs[1], "-o", str(tmp_path / "{stem}_ao.png"), "--depth-scale", "0.1")
    assert_clean_error(r, 2, "would both write")
    (tmp_path / "x").mkdir()
    b = tmp_path / "x" / "b.png"
    b.write_bytes(srcs[1].read_bytes())
    r = mrtool("bake-ao", srcs[0], b, "--out-dir", tmp_path / "o", "--depth-scale", "0.1",
               "--curvature", "{stem}_curv.png")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path / "o")) == ["b.png", "b_curv.png", "m.png", "m_curv.png"]
    single = tmp_path / "single_curv.png"
    assert mrtool("bake-ao", b, "-o", tmp_path / "s.png", "--depth-scale", "0.1", "--curvature", single).returncode == 0
    assert (tmp_path / "o" / "b_curv.png").read_bytes() == single.read_bytes()


def test_a_failure_mid_batch_says_what_was_done_and_what_was_not_started(mrtool, maps, tmp_path):
    """A damaged file among many stops the batch (exit 1): the one line also says which inputs
    were done and which were never started, so the user reruns only those."""
    good = []
    for s in "abc":
        good.append(tmp_path / f"{s}.png")
        good[-1].write_bytes((maps / s / "m.png").read_bytes())
    bad = tmp_path / "bad.png"
    bad.write_text("not a png")
    out = tmp_path / "out"
    r = mrtool("normals", good[0], bad, good[1], good[2], "--out-dir", out, "--depth-scale", "0.1")
    assert_clean_error(r, 1, f"{bad}: not a readable image",
                       f"; batch of 4: done {good[0]}; stopped at {bad}; not started {good[1]}, {good[2]}")
    # the first input's output was written before the failure, nothing after it
    assert len(list(out.rglob("*.png"))) == 1
    # one input: no batch note; a failure at the first of two: nothing done
    r = mrtool("normals", bad, "-o", tmp_path / "x.png", "--depth-scale", "0.1")
    assert_clean_error(r, 1, f"{bad}: not a readable image")
    assert "; batch of" not in r.stderr
    r = mrtool("normals", bad, good[0], "--out-dir", out, "--depth-scale", "0.1")
    assert_clean_error(r, 1, f"; batch of 2: stopped at {bad}; not started {good[0]}")


def test_keep_going_makes_every_good_input_and_fails_at_the_end(mrtool, maps, tmp_path):
    """-k/--keep-going (like make -k): the bad inputs are named where they fail, every other one is
    made, with the same bytes as alone, and the run exits 1 naming the failed ones."""
    good = []
    for s in "abc":
        good.append(tmp_path / f"{s}.png")
        good[-1].write_bytes((maps / s / "m.png").read_bytes())
    bad1, bad2 = tmp_path / "bad1.png", tmp_path / "bad2.png"
    bad1.write_text("not a png")
    bad2.write_bytes(b"")
    out = tmp_path / "out"
    r = mrtool("normals", bad1, good[0], bad2, good[1], good[2], "--out-dir", out, "--depth-scale", "0.1", "-k")
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert lines[0].startswith(f"mrtool: error: {bad1}: not a readable image")
    assert any(line.startswith(f"mrtool: error: {bad2}: empty file") for line in lines)
    assert lines[-1] == f"mrtool: error: 2 of 5 inputs failed (--keep-going made the others): {bad1}, {bad2}"
    assert "; batch of" not in r.stderr   # the run went on: no "not started"
    assert sorted(p.name for p in out.iterdir()) == ["a.png", "b.png", "c.png"]
    for g in good:
        _same_as_single(mrtool, tmp_path, out / g.name, ["normals", g, "--depth-scale", "0.1"])
    # pack's --normal and --ao are given per --depth: they are cut in step with it
    pk = tmp_path / "pk"
    r = mrtool("pack", "--depth", good[0], "--normal", out / "a.png", "--depth", bad1, "--normal", out / "b.png",
               "--depth", good[2], "--normal", out / "c.png", "--depth-scale", "0.1", "--out-dir", pk, "--keep-going")
    assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].endswith(f"inputs failed (--keep-going made "
                                                                            f"the others): {bad1}")
    single = tmp_path / "single_c.png"
    assert mrtool("pack", "--depth", good[2], "--normal", out / "c.png", "--depth-scale", "0.1",
                  "-o", single).returncode == 0
    assert (pk / "c.png").read_bytes() == single.read_bytes()
    # a failure that no input causes ends the run at once, as without the flag
    r = mrtool("normals", good[0], good[1], "-o", tmp_path / "same.png", "--depth-scale", "0.1", "-k")
    assert_clean_error(r, 2, "2 inputs would all write -o")
    assert not (tmp_path / "same.png").exists()
