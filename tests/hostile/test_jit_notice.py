"""Item 12: compiling numba kernels (the first run after an install) is said once, on a terminal,
and its time is reported apart from the compute time. A trivial kernel compiled here stands in for
mrtool's (a fresh compile of those takes 25-50 s)."""

from __future__ import annotations

import io as stdio

import pytest

from mrtool import jit


class _Terminal(stdio.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def fresh(monkeypatch):
    saved = dict(jit._state)
    yield
    jit._state.update({k: saved[k] for k in ("noticed", "seconds", "kernels", "depth")})


def _compile_two():
    import numba

    @numba.njit(cache=False)
    def inner(x):
        return x + 1.0

    @numba.njit(cache=False)
    def outer(x):
        return inner(x) * 2.0

    assert outer(1.0) == 4.0

    @numba.njit(cache=False)
    def other(x):
        return x - 1

    assert other(3) == 2


def test_the_notice_is_said_once_on_a_terminal_and_compile_time_counted(monkeypatch, fresh):
    term = _Terminal()
    monkeypatch.setattr(jit, "_stream", lambda: term)
    jit.watch()
    jit._state.update(noticed=False, seconds=0.0, kernels=0)
    _compile_two()
    assert term.getvalue() == jit.NOTICE + "\n"           # once, for two kernels and a callee
    assert jit.compiled_kernels() == 2                     # outer (with its callee) and other
    assert jit.compile_seconds() > 0.0
    assert "compiled 2 kernels in" in jit.summary()


def test_no_notice_when_stderr_is_not_a_terminal(monkeypatch, fresh):
    pipe = stdio.StringIO()
    monkeypatch.setattr(jit, "_stream", lambda: pipe)
    jit.watch()
    jit._state.update(noticed=False, seconds=0.0, kernels=0)
    _compile_two()
    assert pipe.getvalue() == ""
    assert jit.compiled_kernels() == 2                     # still counted: reported apart


def test_bake_ao_reports_compute_time_without_the_compilation(mrtool, tmp_path):
    """The summary line keeps compile time out of the bake time (here the kernels come from the
    cache, so there is nothing to report apart and no notice)."""
    from mrtool import io
    from mrtool.synth import synth

    io.write_image(tmp_path / "d.png", synth("pits", 16), bits="8")
    for _ in range(2):   # the first run may compile (a fresh clone); the second finds the cache
        r = mrtool("bake-ao", tmp_path / "d.png", "-o", tmp_path / "ao.png", "--depth-scale", "0.1")
        assert r.returncode == 0, r.stderr
    assert "compiling kernels" not in r.stderr
    assert jit.NOTICE not in r.stderr                     # not a terminal
    from mrtool.cli.ao import _timing

    assert _timing(30.0, 25.5) == "4.50 s, plus 25.5 s compiling kernels (once)"
    assert _timing(2.0, 0.0) == "2.00 s"
