"""The import rules of docs/architecture.md, checked on the source: a module that imports across a
forbidden edge fails here. Imports are read with ``ast`` (function-level ones included), so the
check needs none of the heavy modules.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "mrtool"

#: Kernel modules and the one front allowed to import each.
KERNEL_FRONTS = {
    "mrtool._native.ao": "mrtool.ao",
    "mrtool._native.relief": "mrtool.preview.relief",
    "mrtool._native.raster": "mrtool.preview.raster",
}
#: Third-party modules and the only modules that may import them.
OWNED = {
    "click": ("mrtool.cli",),
    "OpenImageIO": ("mrtool.io",),
    "OpenEXR": ("mrtool.io",),
    "distributed": ("mrtool.farm", "mrtool.bench.farm"),
    "dask": ("mrtool.farm", "mrtool.bench.farm"),
}
#: The layers above the library: nothing below imports them.
UPPER = ("mrtool.cli", "mrtool.tasks", "mrtool.pipeline", "mrtool.farm", "mrtool.bench")


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, module: str | None = None):
    """(imported module, imported name or None) for every import statement in the file
    (``module``: its dotted name, by default from its place under mrtool/)."""
    mod = module or _module_name(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            for alias in node.names:
                yield target, alias.name
                if target.startswith("mrtool") and alias.name != "*":
                    yield f"{target}.{alias.name}", None   # `from mrtool import farm` imports mrtool.farm


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


EDGES = sorted({(_module_name(p), target, name) for p in PACKAGE.rglob("*.py") for target, name in _imports(p)},
               key=str)


def _violations(rule):
    return [(m, t, n) for m, t, n in EDGES if rule(m, t, n)]


def test_the_import_graph_was_read():
    mods = {m for m, _, _ in EDGES}
    assert {"mrtool.cli.app", "mrtool.io", "mrtool.tasks.ao", "mrtool.preview.relief"} <= mods
    assert ("mrtool.io", "OpenImageIO", None) in EDGES or any(t == "OpenImageIO" for m, t, _ in EDGES if m == "mrtool.io")


@pytest.mark.parametrize("third_party", sorted(OWNED))
def test_third_party_modules_are_imported_only_by_their_owners(third_party):
    owners = OWNED[third_party]
    assert _violations(lambda m, t, n: _under(t, third_party) and not any(_under(m, o) for o in owners)) == []


def test_tasks_and_pipeline_import_neither_farm_nor_cli():
    # the command line hands the Dask path in (a bake function, an executor)
    assert _violations(lambda m, t, n: (_under(m, "mrtool.tasks") or _under(m, "mrtool.pipeline"))
                       and (_under(t, "mrtool.farm") or _under(t, "mrtool.cli"))) == []


def test_the_library_imports_no_layer_above_it():
    library = lambda m: not any(_under(m, u) for u in UPPER) and m not in ("mrtool._entry", "mrtool.__main__")  # noqa: E731
    assert _violations(lambda m, t, n: library(m) and any(_under(t, u) for u in UPPER)) == []


def test_only_the_console_script_imports_the_cli():
    assert _violations(lambda m, t, n: _under(t, "mrtool.cli") and not _under(m, "mrtool.cli")
                       and m not in ("mrtool._entry",)) == []


def test_each_kernel_module_is_imported_by_its_front_only():
    assert _violations(lambda m, t, n: t in KERNEL_FRONTS and m != KERNEL_FRONTS[t]) == []


def test_no_module_imports_another_modules_private_name():
    # kernel modules are private modules their fronts import; a private *name* of another module
    # (farm/ao.py once took farm/executor.py's _configure_threads) is not shared API
    def private(m, t, n):
        if n is None or not n.startswith("_") or n.startswith("__") or not _under(t, "mrtool"):
            return False
        return f"{t}.{n}" not in KERNEL_FRONTS
    assert _violations(private) == []


def test_the_rules_catch_a_forbidden_edge(tmp_path):
    # the checker itself: a module that breaks each rule is found
    bad = tmp_path / "probe.py"
    bad.write_text("import click\nfrom mrtool.farm import ao\nfrom ..preview._relief_kernels import render_kernel\n"
                   "from .preview import _mesh\n")
    edges = set(_imports(bad, "mrtool.tasks.probe"))
    assert ("click", None) in edges and ("mrtool.farm", "ao") in edges and ("mrtool.farm.ao", None) in edges
    assert ("mrtool.preview._relief_kernels", "render_kernel") in edges
    assert ("mrtool.tasks.preview", "_mesh") in edges


def test_the_architecture_doc_lists_every_task_with_its_signature():
    import importlib
    import inspect
    import re

    doc = (PACKAGE.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    rows = dict(re.findall(r"^\| `tasks\.(\w+\.\w+)` \| `(\(.*\)) -> [^`]+` \|$", doc, re.M))
    assert len(rows) >= 14
    for dotted, documented in rows.items():
        module, name = dotted.split(".")
        sig = inspect.signature(getattr(importlib.import_module(f"mrtool.tasks.{module}"), name))
        sig = sig.replace(parameters=[p.replace(annotation=inspect.Parameter.empty) for p in sig.parameters.values()],
                          return_annotation=inspect.Signature.empty)
        assert str(sig).replace("'", '"') == documented, dotted
