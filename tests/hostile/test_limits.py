"""Item 7: every command checks an image's decoded size against a limit before reading its pixels
(--max-pixels / MRTOOL_MAX_PIXELS, default 16384 x 16384); an out-of-memory error names the file
and its size, not an option the command does not have."""

from __future__ import annotations

import resource
import struct
import subprocess
import zlib

import pytest

from tests.conftest import FIXTURES, assert_clean_error, mrtool_executable, png_chunk

from .helpers import tiny_recipe

BRICK = FIXTURES / "skimage" / "brick.png"     # 256 x 256 grey


def big_png(path, w=20000, h=20000):
    """A valid 1-bit grey PNG of w x h pixels, all black: some 50 KB on disk (the issue's was 389 KB
    and made `mrtool info` take 11 GB)."""
    raw = bytes((1 + (w + 7) // 8) * h)      # filter byte 0 + zero bits, every row
    path.write_bytes(b"\x89PNG\r\n\x1a\n"
                     + png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 1, 0, 0, 0, 0))
                     + png_chunk(b"IDAT", zlib.compress(raw, 1)) + png_chunk(b"IEND", b""))
    return path


@pytest.fixture(scope="module")
def big(tmp_path_factory):
    return big_png(tmp_path_factory.mktemp("big") / "big.png")


def test_a_huge_image_is_refused_from_its_header(mrtool, big):
    r = mrtool("info", big)
    assert_clean_error(r, 1, str(big), "20000x20000 pixels", "above the limit of 268435456",
                       "`mrtool --max-pixels N COMMAND ...` (before the command)", "MRTOOL_MAX_PIXELS")
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.parametrize("args", [
    ["bake-ao", "{big}", "-o", "{tmp}/ao.png", "--depth-scale", "0.1"],
    ["normals", "{big}", "-o", "{tmp}/n.png", "--depth-scale", "0.1"],
    ["pack", "--normal", "{big}", "--depth", "{big}", "--depth-scale", "0.1", "-o", "{tmp}/r.png"],
    ["preview", "{big}", "-o", "{tmp}/p.png", "--size", "8x8"],
])
def test_every_reading_command_refuses_it(mrtool, big, tmp_path, args):
    r = mrtool(*[a.format(big=big, tmp=tmp_path) for a in args])
    assert_clean_error(r, 1, "20000x20000 pixels", "above the limit")
    assert list(tmp_path.iterdir()) == []


def test_build_refuses_a_huge_source_naming_it(mrtool, big, tmp_path):
    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj)
    recipe.write_text(f'[sources.s]\ndepth = "{big}"\n[materials.m]\nao = "none"\n'
                      'layers = [ { source = "s" } ]\n')
    r = mrtool("build", recipe, "--allow-outside")
    assert_clean_error(r, 1, "materials.m", str(big), "20000x20000 pixels")


def test_the_limit_is_configurable_both_ways(mrtool):
    r = mrtool("info", BRICK, env={"MRTOOL_MAX_PIXELS": "1000"})
    assert_clean_error(r, 1, "256x256 pixels", "above the limit of 1000 pixels")
    assert mrtool("--max-pixels", "65536", "info", BRICK).returncode == 0    # exactly 256 x 256
    r = mrtool("--max-pixels", "65535", "info", BRICK)
    assert_clean_error(r, 1, "above the limit of 65535 pixels")
    assert_clean_error(mrtool("info", BRICK, env={"MRTOOL_MAX_PIXELS": "lots"}), 2,
                       "MRTOOL_MAX_PIXELS='lots'")
    assert mrtool("--max-pixels", "0", "info", BRICK).returncode == 2


def test_combine_makes_nothing_the_limit_would_not_read_back(mrtool, tmp_path):
    """combine --size 16385 wrote a file that info, preview and bake-ao then refused (the default
    limit is 16384 x 16384); the --size is held to the limit that reading it back takes."""
    relief, out = tmp_path / "r.png", tmp_path / "big.png"
    assert mrtool("pack", "--depth", BRICK, "--depth-scale", "0.05", "-o", relief).returncode == 0
    assert_clean_error(mrtool("combine", relief, "-o", out, "--size", "16385"), 2, "--size 16385x16385",
                       "pixel limit (268435456", "--max-pixels")
    assert_clean_error(mrtool("--max-pixels", "5000", "combine", relief, "-o", out, "--size", "128"), 2,
                       "--size 128x128: 16384 pixels", "pixel limit (5000")
    assert not out.exists()
    assert mrtool("--max-pixels", "65536", "combine", relief, "-o", out, "--size", "256").returncode == 0
    assert mrtool("--max-pixels", "65536", "info", out).returncode == 0
    # synth likewise (it wrote a 64 x 64 map under a limit of 10 pixels, which its reader then refused)
    assert_clean_error(mrtool("--max-pixels", "10", "synth", "flat", "--size", "64", "-o", tmp_path / "s.png"), 2,
                       "--size 64x64: 4096 pixels", "pixel limit (10")
    assert not (tmp_path / "s.png").exists()


def test_out_of_memory_names_the_file_and_its_size(big):
    """A limit raised past what the machine holds: the error says which file and how big."""
    def small_address_space():
        resource.setrlimit(resource.RLIMIT_AS, (1_500_000_000, 1_500_000_000))

    r = subprocess.run(mrtool_executable() + ["--max-pixels", "500000000", "info", str(big)],
                       capture_output=True, text=True, timeout=120, preexec_fn=small_address_space)
    assert_clean_error(r, 1, str(big), "out of memory", "20000x20000")
    assert "--size" not in r.stderr


def test_an_out_of_memory_in_the_work_names_the_largest_input(monkeypatch, capsys):
    from mrtool import io
    from mrtool.cli import main
    from mrtool.tasks import info as task

    def info(files, **kw):
        io.read_image(BRICK)
        raise MemoryError

    monkeypatch.setattr(task, "info", info)
    monkeypatch.setattr(io, "LARGEST_READ", {})
    with pytest.raises(SystemExit) as e:
        main(["info", str(BRICK)])
    assert e.value.code == 1
    err = capsys.readouterr().err
    assert f"out of memory working on {BRICK} (256x256, 1 channel, " in err
    assert "--size" not in err


@pytest.mark.parametrize("args", [["synth", "noise", "--size", "16384"], ["combine", "{relief}", "{relief}:tile=2", "--size", "16384"]])
def test_an_out_of_memory_making_a_large_result_names_the_option_that_asked_for_it(tmp_path, args):
    # before: combine --size 16384 of two 64 x 64 layers said "out of memory working on layer.png
    # (64x64 ...); lower --max-pixels", and synth said only "out of memory"
    from mrtool import io, maps, synth

    relief = tmp_path / "r.png"
    d = synth.synth("bricks", 64)
    io.write_image(relief, maps.pack_relief(maps.normals_from_depth(d, 0.05), d * 0 + 1, d), bits="8",
                   metadata={"kind": "relief", "depth_scale": 0.05})

    def small_address_space():
        resource.setrlimit(resource.RLIMIT_AS, (1_500_000_000, 1_500_000_000))

    r = subprocess.run(mrtool_executable() + [a.format(relief=relief) for a in args] + ["-o", str(tmp_path / "o.png")],
                       capture_output=True, text=True, timeout=120, preexec_fn=small_address_space)
    assert_clean_error(r, 1, "out of memory making the 16384x16384 result that --size asks for", "lower --size")
    assert "--max-pixels" not in r.stderr and not (tmp_path / "o.png").exists()
