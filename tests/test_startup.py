"""`mrtool --help` and `--version` must stay instant: no numpy, numba or OpenImageIO imported."""

from __future__ import annotations

import pytest

from mrtool.bench.startup import heavy_modules_loaded


@pytest.mark.parametrize("args", [["--help"], ["--version"], ["info", "--help"], ["synth", "--help"], ["bench", "--help"]])
def test_no_heavy_imports(args):
    assert heavy_modules_loaded(args) == []


def test_version_prints(mrtool):
    import mrtool as pkg

    r = mrtool("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"mrtool {pkg.__version__}"
