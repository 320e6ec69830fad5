"""The benchmark runner: figures land beside the doc only when its sections are written."""

from __future__ import annotations

import os
import sys
import types

from mrtool import bench


def _fake(monkeypatch):
    mod = types.ModuleType("mrtool.bench.fakefig")
    mod.run = lambda quick=False: bench.figure_path("fig.png")
    monkeypatch.setitem(sys.modules, "mrtool.bench.fakefig", mod)


def test_figures_go_to_the_docs_folder_only_when_written(monkeypatch, tmp_path):
    _fake(monkeypatch)
    written = bench.run("fakefig", figures=str(tmp_path / "bench")).strip()
    assert written == str(tmp_path / "bench" / "fig.png")
    scratch = bench.run("fakefig", quick=True).strip()
    docs = os.path.join(os.path.dirname(os.path.dirname(bench.__file__)), "..", "docs")
    assert not os.path.abspath(scratch).startswith(os.path.abspath(docs))
    assert os.path.isdir(os.path.dirname(scratch))
