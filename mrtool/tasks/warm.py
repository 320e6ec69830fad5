"""Compile mrtool's numba kernels into the user's kernel cache now: ``python -m mrtool.tasks.warm``.

Numba compiles a kernel the first time it runs and caches it (``$MRTOOL_CACHE_DIR/numba``, else
``~/.cache/mrtool/numba``, :mod:`mrtool.threads`), so the first ``bake-ao`` after an install spends
25 s or more compiling. ``make venv`` runs this once after installing (the "compile at install" of
issue 14), so later commands start warm; after a ``pip install`` run it by hand. It runs the real
AO bake on small maps in a scratch folder: one below and one above
:data:`mrtool.ao.PARALLEL_MIN_TEXELS` (the serial and the threaded kernels). The preview's kernels
are C, compiled by the package build (mrtool/_native/), and need no warming.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time


def warm(stream=sys.stderr) -> float:
    """Compile (or load) every kernel the commands use; returns the seconds it took."""
    from .. import ao, threads
    from . import ao as ao_task
    from . import synth

    threads.configure(None)
    t0 = time.perf_counter()
    big = max(64, int((ao.PARALLEL_MIN_TEXELS) ** 0.5))
    with tempfile.TemporaryDirectory(prefix="mrtool-warm-") as tmp:
        def p(name):
            return os.path.join(tmp, name)

        for size in (16, big):
            synth.synth("noise", p(f"d{size}.png"), size=size)
            ao_task.bake_ao(p(f"d{size}.png"), p(f"a{size}.png"), depth_scale=0.05)
            print(f"mrtool.tasks.warm: AO kernels for {size}x{size} ready ({time.perf_counter() - t0:.1f} s)", file=stream)
    return time.perf_counter() - t0


if __name__ == "__main__":
    warm()
