"""Progress reports of long bakes (mrtool.progress) and the CLI's one terminal line."""

from __future__ import annotations

import io as stdio
import os
import pty
import select
import subprocess

import numpy as np
import pytest

from mrtool import ao, progress, synth
from mrtool.cli import options

from .conftest import mrtool_executable


def test_report_goes_nowhere_without_a_sink_and_showing_nests():
    progress.report("x", 1, 2)   # no sink: nothing happens, nothing fails
    outer, inner = [], []
    with progress.showing(lambda *a: outer.append(a)):
        progress.report("a", 0, 1)
        with progress.showing(lambda *a: inner.append(a)):
            progress.report("b", 1, 1)
        with pytest.raises(RuntimeError), progress.showing(None):
            progress.report("c", 0, 1)
            raise RuntimeError
        progress.report("d", 1, 1)
    progress.report("e", 1, 1)
    assert outer == [("a", 0, 1), ("d", 1, 1)] and inner == [("b", 1, 1)]


def _collect(fn):
    calls = []
    with progress.showing(lambda *a: calls.append(a)):
        out = fn()
    return out, calls


def _assert_counts(calls, total):
    assert calls and all(label == ao.PROGRESS_LABEL and t == total for label, _, t in calls)
    done = [d for _, d, _ in calls]
    assert done[0] == 0 and done[-1] == total and done == sorted(done)


def test_a_bake_reports_each_sweep_and_ends_at_its_total():
    d = synth.synth("noise", 48)
    plain, calls = _collect(lambda: ao.bake_ao(d, 0.1, directions=12))
    _assert_counts(calls, 12)
    np.testing.assert_array_equal(plain, ao.bake_ao(d, 0.1, directions=12))   # the same bytes, reported or not
    # with horizons: 12 azimuths sweep 0, 90, 180 and 270 degrees; 45, 135, 225 and 315 are swept once more
    both, calls = _collect(lambda: ao.bake_ao_outputs(d, 0.1, directions=12))
    _assert_counts(calls, 16)
    np.testing.assert_array_equal(both.ao, plain)
    # a share of the azimuths (the farm): its own sweeps and the horizons it makes
    _, calls = _collect(lambda: ao.bake_outputs_partial(d, 0.1, 12, [0, 1, 2], horizons=(0, 1)))
    _assert_counts(calls, 4 + 1)   # azimuths 0-3 (3's radii close triangle 2), horizon 1 (45 degrees)


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_the_terminal_line_waits_redraws_sparingly_and_wipes_itself():
    out, clock = stdio.StringIO(), _Clock()
    line = options.TerminalProgress(out, clock)
    line("AO sweeps", 1, 10)
    clock.t = options.TerminalProgress.DELAY_S / 2
    line("AO sweeps", 2, 10)
    assert out.getvalue() == ""   # short work shows nothing
    clock.t = options.TerminalProgress.DELAY_S
    line("AO sweeps", 3, 10)
    assert out.getvalue() == "\rAO sweeps 3/10 (30 %)\x1b[K"
    clock.t += options.TerminalProgress.EVERY_S / 2
    line("AO sweeps", 4, 10)   # too soon after the last redraw
    line("AO sweeps", 10, 10)  # but the end always shows
    assert out.getvalue().endswith("\rAO sweeps 10/10 (100 %)\x1b[K") and "4/10" not in out.getvalue()
    line.close()
    assert out.getvalue().endswith("\r\x1b[K")
    size = len(out.getvalue())
    line.close()   # nothing drawn since: nothing to wipe
    assert len(out.getvalue()) == size


def test_progress_shows_only_on_a_terminal():
    class Tty(stdio.StringIO):
        def isatty(self):
            return True

    for stream, shown in ((stdio.StringIO(), False), (Tty(), True)):
        with options.progress_on_terminal(stream):
            assert (progress._sink is not None) == shown
        assert progress._sink is None


def _run_on_a_terminal(args, timeout=120):
    """Run mrtool with stderr on a pseudo-terminal; (exit code, what the terminal got)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(mrtool_executable() + [str(a) for a in args], stdout=subprocess.DEVNULL,
                            stderr=slave, stdin=subprocess.DEVNULL)
    os.close(slave)
    got = b""
    while True:
        ready, _, _ = select.select([master], [], [], timeout)
        if not ready:
            proc.kill()
            raise AssertionError(f"no output for {timeout} s: {got!r}")
        try:
            chunk = os.read(master, 4096)
        except OSError:   # the child closed its end
            break
        if not chunk:
            break
        got += chunk
    os.close(master)
    return proc.wait(timeout=timeout), got.decode()


def test_a_long_bake_shows_its_line_on_a_terminal_and_never_in_a_pipe(mrtool, tmp_path):
    from mrtool import io

    io.write_image(tmp_path / "d.png", synth.synth("noise", 1024), bits="16")
    args = ["bake-ao", tmp_path / "d.png", "-o", tmp_path / "ao.png", "--depth-scale", "0.05"]
    code, text = _run_on_a_terminal(["--threads", "1", *args])
    assert code == 0, text
    assert f"{ao.PROGRESS_LABEL} 50/50 (100 %)" in text
    # the line is wiped before the summary, which starts on a clean line
    assert "\r\x1b[Kwrote " in text and "%)\x1b[Kwrote" not in text
    r = mrtool(*args)
    assert r.returncode == 0 and "\r" not in r.stderr and ao.PROGRESS_LABEL not in r.stderr, r.stderr
