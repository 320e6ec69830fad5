"""The ``mrtool`` console script: run the command line, then leave without tearing Python down.

An interpreter that has loaded numpy and OpenImageIO spends about 0.05 s of CPU at exit freeing
them (one that had loaded numba, before the kernels were native, 0.2-0.3 s): a good part of a small
command's whole cost (docs/benchmarks.md, "Start-up"). Every command has finished
its work by the time :func:`mrtool.cli.main` returns: outputs are written and renamed into place
(``mrtool.io`` writes atomically), worker pools and Dask clients are closed by the code that opened
them. So after ``main`` this flushes stdout and
stderr and ends the process with ``os._exit``, skipping the teardown. In-process callers (tests,
threads) call :func:`mrtool.cli.main`, which exits normally.
"""

from __future__ import annotations

import os
import sys


def _exit_code(code) -> int:
    """What Python would exit with for ``SystemExit(code)`` (printing a message code to stderr)."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    try:
        print(code, file=sys.stderr)
    except Exception:
        pass
    return 1


def main() -> None:
    from .cli import main as cli_main

    try:
        cli_main()
        code = 0
    except SystemExit as exc:
        code = _exit_code(exc.code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except BrokenPipeError:  # output piped into `head` and closed
            code = code or 1
        except (OSError, ValueError):
            pass
    os._exit(code)
