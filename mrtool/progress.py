"""How far a long computation has gone, for a person at a terminal.

Library loops call :func:`report` between pieces of work (``mrtool.ao``: after each batch of
azimuths). Nothing happens unless a front end has installed a sink with :func:`showing`: the CLI
shows one line on a terminal (``mrtool.cli.options.TerminalProgress``); tests collect the calls.
Reports come from the thread that runs the loop; ``mrtool build`` runs steps on several threads
and draws its own status line, so it installs no sink. Imports nothing.
"""

from __future__ import annotations

import contextlib

_sink = None


def report(label: str, done: int, total: int) -> None:
    """``done`` of ``total`` pieces of the work called ``label`` are finished (0 <= done <= total)."""
    if _sink is not None:
        _sink(label, done, total)


@contextlib.contextmanager
def showing(sink):
    """Send every :func:`report` inside the block to ``sink(label, done, total)`` (None: to nothing)."""
    global _sink
    previous, _sink = _sink, sink
    try:
        yield
    finally:
        _sink = previous
