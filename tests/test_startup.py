"""`mrtool --help` and `--version` must stay instant: no numpy, numba or OpenImageIO imported."""

from __future__ import annotations

import pytest

from mrtool.bench.startup import heavy_modules_loaded

from .conftest import FIXTURES


@pytest.mark.parametrize("args", [["--help"], ["--version"], ["info", "--help"], ["synth", "--help"], ["bench", "--help"]])
def test_no_heavy_imports(args):
    assert heavy_modules_loaded(args) == []


def test_version_prints(mrtool):
    import mrtool as pkg

    r = mrtool("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"mrtool {pkg.__version__}"


def _small_inputs(mrtool, folder):
    assert mrtool("synth", "noise", "-o", folder / "d.png", "--size", "32").returncode == 0


def test_info_and_numpy_commands_load_no_kernels(mrtool, tmp_path, monkeypatch):
    """`info` imports no numpy for a map that records its kind (OpenImageIO computes the statistics,
    mrtool.io.ImageStats), and numpy only to guess the kind of an untagged colour file; the other
    numpy-only commands import neither numba nor scipy (issue 14)."""
    _small_inputs(mrtool, tmp_path)
    monkeypatch.chdir(tmp_path)
    assert heavy_modules_loaded(["info", "d.png"]) == ["OpenImageIO"]
    assert heavy_modules_loaded(["info", "--json", "d.png"]) == ["OpenImageIO"]
    photo = FIXTURES / "skimage" / "brick.png"   # one grey channel, no metadata: still no pixels to guess from
    assert heavy_modules_loaded(["info", str(photo)]) == ["OpenImageIO"]
    colour = FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_cc.jpg"
    assert heavy_modules_loaded(["info", str(colour)]) == ["numpy", "OpenImageIO"]
    assert heavy_modules_loaded(["normals", "d.png", "-o", "n.png", "--depth-scale", "0.05"]) == ["numpy", "OpenImageIO"]


def test_bake_imports_neither_numba_nor_scipy(mrtool, tmp_path, monkeypatch):
    """The AO kernels are native (mrtool/_native/ao.c, issue 14): a bake imports neither numba nor
    scipy, and its map is the same bytes as one baked in a process that imported scipy first."""
    _small_inputs(mrtool, tmp_path)
    monkeypatch.chdir(tmp_path)
    loaded = heavy_modules_loaded(["bake-ao", "d.png", "-o", "a.png", "--depth-scale", "0.1"])
    assert "numba" not in loaded and "scipy" not in loaded
    import subprocess
    import sys

    code = ("import scipy.linalg, sys; from mrtool.cli import main; "
            "main(['bake-ao', 'd.png', '-o', 'b.png', '--depth-scale', '0.1'])")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


def test_console_script_exit_codes_and_output(mrtool, tmp_path):
    """The console script leaves with os._exit (mrtool._entry): output still complete, codes kept."""
    _small_inputs(mrtool, tmp_path)
    ok = mrtool("info", tmp_path / "d.png", "--json")
    assert ok.returncode == 0
    import json

    assert json.loads(ok.stdout)[0]["width"] == 32
    bad = mrtool("info", tmp_path / "missing.png")
    assert bad.returncode == 1 and bad.stderr.startswith("mrtool: error:")
    usage = mrtool("bake-ao", "--no-such-option")
    assert usage.returncode == 2


def test_openblas_one_thread_unless_set(mrtool, tmp_path):
    """The CLI starts OpenBLAS with one thread (its spinning pool costs 0.06 s of CPU per command),
    before numpy loads, and keeps a count the user set."""
    import os
    import subprocess
    import sys

    _small_inputs(mrtool, tmp_path)
    code = ("import os, sys; from mrtool.cli import main\n"
            "try:\n    main(['info', 'd.png'])\nexcept SystemExit:\n    pass\n"
            "print(os.environ.get('OPENBLAS_NUM_THREADS'))\n")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    got = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    assert got.stdout.strip().splitlines()[-1] == "1"
    env["OPENBLAS_NUM_THREADS"] = "3"
    got = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    assert got.stdout.strip().splitlines()[-1] == "3"


def _modules_after(args, cwd) -> set[str]:
    """Every module a fresh interpreter holds after running ``mrtool ARGS`` in ``cwd``."""
    import subprocess
    import sys

    code = ("import sys; from mrtool.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
            "print(' '.join(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True, check=True).stdout
    return set(out.split("\n")[-2].split())


def test_combine_multiply_bakes_and_imports_nothing_it_does_not_need(mrtool, tmp_path):
    """`combine --ao multiply` (the default) of a tiled layer imports neither scipy (the resampler is
    numpy: scipy.sparse cost 0.18 s) nor the AO module, nor numba (issue 14)."""
    for name in ("a", "b"):
        assert mrtool("synth", "bricks", "--size", "32", "-o", tmp_path / f"d{name}.png").returncode == 0
        assert mrtool("normals", tmp_path / f"d{name}.png", "-o", tmp_path / f"n{name}.png",
                      "--depth-scale", "0.05").returncode == 0
        assert mrtool("pack", "--normal", tmp_path / f"n{name}.png", "--depth", tmp_path / f"d{name}.png",
                      "--depth-scale", "0.05", "-o", tmp_path / f"r{name}.png").returncode == 0
    mods = _modules_after(["combine", "ra.png", "rb.png:wn=0.5,wd=0.5,tile=2", "-o", "c.png"], tmp_path)
    assert "mrtool.resample" in mods and "numpy" in mods   # it did resample
    assert not {"scipy", "numba", "mrtool.ao", "mrtool._ao_kernels"} & mods
    mods = _modules_after(["combine", "ra.png", "rb.png:tile=3", "--ao", "min", "-o", "c.png"], tmp_path)
    assert not {"scipy", "numba", "mrtool.ao"} & mods


def test_derive_imports_no_scipy(tmp_path):
    """`derive` transforms with numpy's FFT (mrtool.numeric): scipy.fft and scipy.ndimage cost
    0.5 s of CPU to import, more than a 512x512 derive; np.percentile's numpy.ma is avoided too."""
    photo = FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_cc.jpg"
    for extra in ([], ["--no-wrap"]):
        mods = _modules_after(["derive", str(photo), "--depth", "d.png", "--normal", "n.png", *extra], tmp_path)
        assert "mrtool.numeric" in mods and (tmp_path / "d.png").exists()
        assert not {"scipy", "numba", "numpy.ma"} & mods


def test_integrate_imports_no_scipy(mrtool, tmp_path):
    """`integrate` solves with numpy's FFT (float64, the same pocketfft as scipy.fft's)."""
    _small_inputs(mrtool, tmp_path)
    assert mrtool("normals", tmp_path / "d.png", "-o", tmp_path / "n.png", "--depth-scale", "0.05").returncode == 0
    mods = _modules_after(["integrate", "n.png", "-o", "i.png"], tmp_path)
    assert "mrtool.integrate" in mods and (tmp_path / "i.png").exists()
    assert not {"scipy", "numba", "numpy.ma"} & mods
