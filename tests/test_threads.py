"""The thread rule, from the environment to the native kernels' thread-count argument."""

from __future__ import annotations

import os
import subprocess
import sys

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


_PROBE = """
import numpy as np
import mrtool._native.relief as K
from mrtool.preview import relief as R
seen = []
real = K.intersect
K.intersect = lambda *a: (seen.append(a[-1]), real(*a))[1]
R.intersect(R.depth_stack([(np.zeros((4, 4), np.float32), 1.0, 1.0)]), 0.5, 0.5, 0.1, 0.0)
print(seen[-1])
"""


@pytest.mark.parametrize("env,expected", [({"MRTOOL_THREADS": "3"}, "3"), ({"MAKEFLAGS": "s -j2"}, "1"),
                                          ({"MAKEFLAGS": "s -j2", "MRTOOL_THREADS": "2"}, "2")])
def test_the_rule_reaches_the_native_kernels(env, expected):
    """A fresh process: the count the rule gives is what a kernel receives (the kernels' fronts pass
    mrtool.threads.current(); no other thread setting exists since the kernels are native)."""
    base = {k: v for k, v in os.environ.items() if k not in ("MRTOOL_THREADS", "MAKEFLAGS", "MAKELEVEL")}
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                         env={**base, **env}, check=True)
    assert out.stdout.strip() == expected
