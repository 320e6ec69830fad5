"""Numba's kernel compilation, made visible (issue 13).

The first run after an install or upgrade compiles mrtool's kernels (numba, `cache=True`): measured
25 s for the AO kernels on a quiet machine and 53 s on this shared one, against 0.1 s for the bake
itself on a small map. That time used to be reported as bake time. Every kernel module calls
`watch()` right after importing numba: a listener on numba's "numba:compile" event (fired only for
a real compilation, never for a kernel loaded from the on-disk cache) then

- says once, on a terminal (stderr is a tty), that kernels are being compiled, and
- adds up the seconds spent compiling (`compile_seconds()`), so that commands report their compute
  time without it and `mrtool.cli` can say how long the compilation took.

This module does not import numba itself: `mrtool --help` stays instant.
"""

from __future__ import annotations

import sys
import time

#: The line said once when the first kernel starts compiling.
NOTICE = ("mrtool: compiling kernels (once after an install or upgrade; they are cached for later "
          "runs) ...")

_state = {"installed": False, "noticed": False, "depth": 0, "t0": 0.0, "seconds": 0.0,
          "kernels": 0}


def compile_seconds() -> float:
    """Seconds this process has spent compiling kernels so far (0.0 when all came from cache)."""
    return _state["seconds"]


def compiled_kernels() -> int:
    """How many kernels (top-level compilations) this process compiled."""
    return _state["kernels"]


def _stream():
    return sys.stderr


def _on_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def watch(stream=None) -> None:
    """Listen to numba's compile events (idempotent). `stream`: where the notice goes (default:
    sys.stderr at the time of the event); it is written only when that stream is a terminal."""
    if _state["installed"]:
        return
    from numba.core import event

    class _Listener(event.Listener):
        def on_start(self, ev):
            if _state["depth"] == 0:
                _state["t0"] = time.perf_counter()
                out = stream if stream is not None else _stream()
                if not _state["noticed"] and _on_terminal(out):
                    _state["noticed"] = True
                    print(NOTICE, file=out, flush=True)
            _state["depth"] += 1

        def on_end(self, ev):
            _state["depth"] -= 1
            if _state["depth"] == 0:   # callees compile inside their caller: count the outer one
                _state["seconds"] += time.perf_counter() - _state["t0"]
                _state["kernels"] += 1

    event.register("numba:compile", _Listener())
    _state["installed"] = True


def summary() -> str:
    """The closing line after a command that compiled kernels: how many, how long."""
    n, s = _state["kernels"], _state["seconds"]
    return f"mrtool: compiled {n} kernel{'s' if n != 1 else ''} in {s:.1f} s (cached from now on)"
