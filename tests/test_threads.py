"""The thread rule and numba's cache folder."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from mrtool import threads


def test_rule(monkeypatch):
    monkeypatch.delenv("MRTOOL_THREADS", raising=False)
    monkeypatch.delenv("MAKEFLAGS", raising=False)
    assert threads.resolve(3) == 3
    assert threads.resolve(None) == threads.available_cores()
    monkeypatch.setenv("MAKEFLAGS", "s -j2 --jobserver-auth=3,4")
    assert threads.resolve(None) == 1
    assert threads.resolve(2) == 2  # --threads beats make
    monkeypatch.setenv("MRTOOL_THREADS", "5")
    assert threads.resolve(None) == 5
    monkeypatch.setenv("MRTOOL_THREADS", "zero")
    with pytest.raises(ValueError, match="MRTOOL_THREADS"):
        threads.resolve(None)


@pytest.mark.parametrize("flags,expected", [
    ("", False), ("s", False), ("-j", True), (" -j", True), ("s -j2 --jobserver-auth=3,4", True),
    ("ks --jobserver-auth=fifo:/tmp/GMfifo1", True), ("--no-print-directory", False), ("-k", False),
])
def test_make_detection(flags, expected):
    assert threads.under_make_jobs(flags) is expected


def test_make_j_gives_one_thread_end_to_end(tmp_path):
    code = "import mrtool.threads as t; print(t.configure(None))"
    mk = tmp_path / "Makefile"
    mk.write_text(f"all:\n\t@{sys.executable} -c '{code}'\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MRTOOL_THREADS", "MAKEFLAGS", "MAKELEVEL")}
    env["PYTHONPATH"] = os.path.dirname(os.path.dirname(threads.__file__))
    out = subprocess.run(["make", "-s", "-j2", "-C", str(tmp_path)], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == "1"


def test_numba_cache_with_read_only_package(tmp_path):
    """An installed, read-only mrtool still caches numba kernels (in the user's cache folder)."""
    pkg = tmp_path / "site" / "mrtool"
    import shutil

    shutil.copytree(os.path.dirname(threads.__file__), pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (pkg / "kern.py").write_text(textwrap.dedent("""
        import numba
        @numba.njit(cache=True)
        def twice(x):
            return 2 * x
    """))
    for root, dirs, files in os.walk(tmp_path / "site"):
        for name in dirs + files:
            os.chmod(os.path.join(root, name), 0o555 if name in dirs else 0o444)
    os.chmod(tmp_path / "site", 0o555)
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(MRTOOL_CACHE_DIR=str(cache), PYTHONPATH=str(tmp_path / "site"), PYTHONDONTWRITEBYTECODE="1")
    try:
        out = subprocess.run([sys.executable, "-c", "import mrtool.kern as k, os; print(k.twice(21), os.environ['NUMBA_CACHE_DIR'])"],
                             capture_output=True, text=True, env=env, cwd=tmp_path)
    finally:
        for root, _dirs, _files in os.walk(tmp_path / "site"):
            os.chmod(root, 0o755)
    assert out.returncode == 0, out.stderr
    value, folder = out.stdout.split()
    assert value == "42" and folder == str(cache / "numba")
    assert any(f.endswith(".nbi") for _, _, fs in os.walk(cache) for f in fs)
