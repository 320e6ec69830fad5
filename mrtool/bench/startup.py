"""Start-up time: ``mrtool --help`` and ``mrtool --version`` must not import numpy, numba or OpenImageIO."""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

HEAVY = ("numpy", "numba", "OpenImageIO", "scipy", "OpenEXR")
_PROBE = (
    "import sys, runpy; sys.argv = ['mrtool'] + sys.argv[1:]\n"
    "try:\n    runpy.run_module('mrtool.cli', run_name='__main__')\n"
    "except SystemExit:\n    pass\n"
    f"print('HEAVY=' + ','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
)


def heavy_modules_loaded(args: list[str]) -> list[str]:
    """Which heavy modules a fresh interpreter has imported after running ``mrtool ARGS``."""
    out = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, check=True).stdout
    line = [ln for ln in out.splitlines() if ln.startswith("HEAVY=")][-1]
    return [m for m in line[len("HEAVY="):].split(",") if m]


def run(quick: bool = False) -> str:
    repeats = 3 if quick else 10
    rows = []
    for args in (["--help"], ["--version"], ["info", "--help"]):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "mrtool.cli", *args], capture_output=True, check=True)
            times.append(time.perf_counter() - t0)
        rows.append((" ".join(args), statistics.median(times), min(times), ", ".join(heavy_modules_loaded(args)) or "none"))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    bare = time.perf_counter() - t0
    lines = [
        "## Start-up",
        "",
        f"Wall time of `mrtool ARGS` in a fresh interpreter (median of {repeats}; a bare `python -c pass` "
        f"takes {bare * 1000:.0f} ms here), and which heavy modules it imported.",
        "",
        "| command | median ms | best ms | heavy imports |",
        "| --- | ---: | ---: | --- |",
    ]
    lines += [f"| `mrtool {a}` | {m * 1000:.0f} | {b * 1000:.0f} | {h} |" for a, m, b, h in rows]
    return "\n".join(lines) + "\n"
