"""Benchmarks: one module per benchmark, ``run(quick=False) -> str`` returning a Markdown section.

``mrtool bench NAME`` prints it; ``--write`` replaces ``<!-- bench:NAME -->...<!-- /bench:NAME -->``
in docs/benchmarks.md (added at the end when missing). Discovery reads file names only, so listing
benchmarks imports nothing heavy.
"""

from __future__ import annotations

import importlib
import os
import re


def names() -> list[str]:
    here = os.path.dirname(__file__)
    return sorted(f[:-3] for f in os.listdir(here) if f.endswith(".py") and not f.startswith("_"))


#: Where figures go while a benchmark runs: the folder its section's links point into when the
#: section is being written (--write), else None (a scratch folder).
_figures: str | None = None


def figure_path(filename: str) -> str:
    """Where a benchmark saves a figure its section links to as ``bench/<filename>``.

    docs/bench/ (beside the --doc file) when the section is being written; otherwise a scratch
    folder, so that a look at the numbers, or a --quick smoke run, leaves the figures that the
    written sections show as they were.
    """
    import tempfile

    folder = _figures or os.path.join(tempfile.gettempdir(), "mrtool-bench-figures")
    os.makedirs(folder, exist_ok=True)
    return os.path.join(folder, filename)


def run(name: str, quick: bool = False, figures: str | None = None) -> str:
    """Run benchmark ``name``; ``figures``: the folder for its figures (None: a scratch folder)."""
    global _figures
    module = importlib.import_module(f"{__name__}.{name}")
    _figures = figures
    try:
        return module.run(quick=quick).rstrip() + "\n"
    finally:
        _figures = None


def test_reference(name: str):
    """The tests' slow, obviously right reference ``tests.naive.<name>``: benchmarks that report an
    error (ao, preview) measure against the same references the tests check with.

    Those live in the source checkout, not in the installed package: the benchmarks that need one
    run from a checkout (``make bench``, or ``mrtool bench`` with the checkout importable or
    mrtool installed from it in editable mode); from a wheel they stop with a clear error, and the
    others (startup, combine, derive, pipeline, farm) run anywhere.
    """
    import sys

    from ..errors import MrtoolError

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if os.path.isfile(os.path.join(root, "tests", "naive", "__init__.py")) and root not in sys.path:
        sys.path.append(root)
    try:
        return importlib.import_module(f"tests.naive.{name}")
    except ImportError:
        raise MrtoolError(f"this benchmark measures its error against the tests' reference "
                          f"tests/naive/{name}.py, which only a source checkout of mrtool has: run it "
                          f"from a checkout (make bench)") from None


def timed_command(args, cwd, env=None) -> tuple[float, float]:
    """(wall s, CPU s of the child and its children) of one command; raises RuntimeError with its
    output if it fails. ``env`` adds to the current environment."""
    import resource
    import subprocess
    import time

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(args, cwd=cwd, capture_output=True, text=True,
                       env={**os.environ, **(env or {})})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed ({r.returncode}):\n{r.stdout}{r.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def write_section(doc_path: str, name: str, section: str) -> None:
    """Replace (or append) benchmark ``name``'s section in the Markdown file ``doc_path``."""
    from ..io import atomic_output

    begin, end = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    block = f"{begin}\n{section.rstrip()}\n{end}"
    text = ""
    if os.path.exists(doc_path):
        with open(doc_path, encoding="utf-8") as f:
            text = f.read()
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if pattern.search(text):
        text = pattern.sub(lambda _m: block, text)
    else:
        text = text.rstrip() + ("\n\n" if text else "") + block + "\n"
    with atomic_output(doc_path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
