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


def run(name: str, quick: bool = False) -> str:
    module = importlib.import_module(f"{__name__}.{name}")
    return module.run(quick=quick).rstrip() + "\n"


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
