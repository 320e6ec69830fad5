"""How many threads mrtool uses, and where numba keeps its compiled-kernel cache.

The rule (first that applies):

1. the global ``--threads N`` option;
2. the ``MRTOOL_THREADS`` environment variable;
3. 1 when running under ``make -j`` (``MAKEFLAGS`` carries ``-j`` or a jobserver): make already runs
   one process per core, more threads would only oversubscribe;
4. all cores this process may use.

The count is applied to numba (``NUMBA_NUM_THREADS`` before numba is imported, ``set_num_threads``
after) and to OpenImageIO (``mrtool.io`` sets its ``threads`` attribute).

Numba's cache: numba writes compiled kernels beside the package unless told otherwise, and raises at
import time when that folder is read-only (an installed package). :func:`prepare_numba_cache`, called
from ``mrtool/__init__.py``, points ``NUMBA_CACHE_DIR`` at a writable user folder before numba is
imported. This module imports nothing heavy.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile

_current: int | None = None


def cache_root() -> str:
    """mrtool's user cache folder: ``$MRTOOL_CACHE_DIR``, else ``$XDG_CACHE_HOME/mrtool``, else ``~/.cache/mrtool``."""
    explicit = os.environ.get("MRTOOL_CACHE_DIR")
    if explicit:
        return explicit
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "mrtool")


def prepare_numba_cache() -> None:
    """Set ``NUMBA_CACHE_DIR`` to a writable folder unless the user chose one (before numba loads)."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    for folder in (os.path.join(cache_root(), "numba"),
                   os.path.join(tempfile.gettempdir(), f"mrtool-numba-{os.getuid() if hasattr(os, 'getuid') else 'user'}")):
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK):
            os.environ["NUMBA_CACHE_DIR"] = folder
            return


def import_numba():
    """Import numba and ready its compiler; every kernel module imports numba through this.

    Numba's first compile (or first load of a cached kernel) loads its typing and lowering
    registries, and one of them (``numba.np.arraymath``) probes for BLAS by importing
    ``scipy.linalg.cython_blas``. With scipy 1.17 that import pulls in scipy.linalg and
    scipy._lib's array-API layer, which touches every lazy numpy submodule (numpy.f2py,
    numpy.random, ...): 0.1-0.3 s of CPU, more wall time, in every process that runs a kernel.
    mrtool's kernels use no BLAS (no np.dot, np.linalg or @: tests/test_startup.py checks
    the kernel sources), so when scipy is not imported yet it is hidden while numba loads its
    registries; numba then records that it has no BLAS. A process that has imported scipy
    already (derive before an AO bake) loads numba as usual. docs/architecture.md, "Start-up".
    """
    global _numba_ready
    if _numba_ready:
        return sys.modules["numba"]
    prepare_numba_cache()
    hide = "scipy" not in sys.modules
    if hide:
        sys.modules["scipy"] = None  # `import scipy...` raises ImportError while this stands
    try:
        import numba
        from numba.core.registry import cpu_target

        cpu_target.typing_context.refresh()
        cpu_target.target_context.refresh()
    finally:
        if hide and "scipy" in sys.modules and sys.modules["scipy"] is None:
            del sys.modules["scipy"]
    _numba_ready = True
    return numba


_numba_ready = False


def available_cores() -> int:
    """Cores this process may run on (affinity-aware)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


_MAKE_JOBS = re.compile(r"^-j\d*$|^--jobserver-(?:auth|fds)=")


def under_make_jobs(makeflags: str | None = None) -> bool:
    """True when a parent ``make`` runs jobs in parallel (``-jN`` or a jobserver in MAKEFLAGS)."""
    flags = os.environ.get("MAKEFLAGS", "") if makeflags is None else makeflags
    if not flags:
        return False
    # GNU make writes e.g. "s -j2 --jobserver-auth=fifo:/tmp/x" (single-letter flags first, no dash).
    return any(_MAKE_JOBS.match(token) for token in flags.split())


def resolve(requested: int | None = None) -> int:
    """The thread count the rule above gives. Raises ValueError for a bad MRTOOL_THREADS."""
    if requested is not None:
        return max(1, int(requested))
    env = os.environ.get("MRTOOL_THREADS")
    if env not in (None, ""):
        try:
            value = int(env)
        except ValueError:
            raise ValueError(f"MRTOOL_THREADS={env!r}: use a whole number of threads (1 or more)") from None
        if value < 1:
            raise ValueError(f"MRTOOL_THREADS={env!r}: use a whole number of threads (1 or more)")
        return value
    if under_make_jobs():
        return 1
    return available_cores()


def configure(requested: int | None = None) -> int:
    """Apply the rule: remember the count and hand it to numba (and, lazily, OpenImageIO)."""
    global _current
    n = resolve(requested)
    _current = n
    if "numba" in sys.modules:
        import numba

        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    else:
        os.environ["NUMBA_NUM_THREADS"] = str(n)
    return n


def configure_shared(slots: int) -> int:
    """Apply the rule for one of ``slots`` tasks that run at once in this process and share its
    cores (a Dask worker runs its --nthreads tasks in a thread pool): MRTOOL_THREADS if set, else
    the cores this process may use divided by ``slots``. Call it in every such task: numba's thread
    count is per calling thread."""
    if os.environ.get("MRTOOL_THREADS"):
        return configure(None)
    return configure(max(1, available_cores() // max(1, int(slots))))


def current() -> int:
    """The configured thread count (configuring by the rule on first use)."""
    if _current is None:
        return configure(None)
    return _current
