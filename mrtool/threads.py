"""How many threads mrtool uses.

The rule (first that applies):

1. the global ``--threads N`` option;
2. the ``MRTOOL_THREADS`` environment variable;
3. 1 when running under ``make -j`` (``MAKEFLAGS`` carries ``-j`` or a jobserver): make already runs
   one process per core, more threads would only oversubscribe;
4. all cores this process may use.

The count reaches the native kernels as an argument: every kernel's Python front passes
:func:`current` (mrtool/_native, an OpenMP loop on that many threads), and OpenImageIO gets it too
(``mrtool.io`` sets its ``threads`` attribute). This module imports nothing heavy.
"""

from __future__ import annotations

import os
import re

_current: int | None = None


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
    """Apply the rule: remember the count, which the kernels' fronts pass on (:func:`current`;
    OpenImageIO reads it lazily)."""
    global _current
    n = resolve(requested)
    _current = n
    return n


def configure_shared(slots: int) -> int:
    """Apply the rule for one of ``slots`` tasks that run at once in this process and share its
    cores (a Dask worker runs its --nthreads tasks in a thread pool): MRTOOL_THREADS if set, else
    the cores this process may use divided by ``slots``. Call it in every such task (each gets the
    same count, so the tasks together use the process's cores once)."""
    if os.environ.get("MRTOOL_THREADS"):
        return configure(None)
    return configure(max(1, available_cores() // max(1, int(slots))))


def current() -> int:
    """The configured thread count (configuring by the rule on first use)."""
    if _current is None:
        return configure(None)
    return _current
