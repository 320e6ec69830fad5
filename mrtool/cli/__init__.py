"""mrtool's command line: the only package that imports click.

One module per command group, as rasterio's ``rio/`` does: :mod:`.maps` (info, synth, derive, normals,
integrate), :mod:`.ao` (bake-ao, rescale-ao), :mod:`.combine` (pack, combine, unpack), :mod:`.preview`,
:mod:`.build` and :mod:`.bench`; :mod:`.options` holds the options and output helpers they share and
:mod:`.app` the group itself and the console-script entry point :func:`main`.

Each command parses its options, calls one task function (``mrtool.tasks``) and prints a short result.
Heavy modules (numpy, OpenImageIO, the native kernels) are imported inside command bodies, so ``mrtool --help``
and ``mrtool --version`` stay instant (guarded by tests/test_startup.py).

Errors: library exceptions (``mrtool.errors``) become one line on stderr, ``mrtool: error: ...``, and
their exit code (2 for a bad option value, 1 for failed work); click's own usage errors exit 2. No
traceback unless ``--debug``. SIGTERM is turned into an orderly exit so that atomic writes clean up.
"""

from __future__ import annotations

from . import ao, bench, build, combine, maps, preview, view  # noqa: F401  (each attaches its commands to cli)
from .app import cli, main

__all__ = ["cli", "main"]
