"""Executors: where product jobs run.

The scheduler (mrtool.pipeline.engine) only ever submits a job whose dependencies are done and
waits for results; an `Executor` decides where and how jobs run. Two live here:

- `InlineExecutor`: one job at a time in this process (`-j 1`).
- `ProcessExecutor`: a pool of worker processes (`-j N`), each with its share of the threads.

A cluster executor (Dask, a later issue) implements the same three methods; `run_job` is a plain
function of a picklable `Job` that needs only the cache folder to be shared, so it can run
anywhere. Each job commits its own cache entry (atomic folder rename), so the main process never
copies product data around.
"""

from __future__ import annotations

import abc
import os
import shutil
import signal
import time
import traceback
from collections import deque
from dataclasses import dataclass, field

from mrtool.errors import MrtoolError


@dataclass(frozen=True)
class Job:
    key: str
    name: str
    kind: str
    params: dict
    inputs: dict            # role -> absolute path of an input file (a source or a dep's output)
    outputs: tuple          # output names, written into the entry
    cache_root: str
    force: bool = False     # rebuild even if another build committed the key meanwhile
    # role -> [source file, its stat signature, its content hash] as the build was keyed on: the
    # step checks them before and after it runs, so a file changed meanwhile never lands in the
    # cache under the old content's key
    sources: dict = field(default_factory=dict)


@dataclass
class JobResult:
    key: str
    name: str
    ok: bool
    info: dict = field(default_factory=dict)
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    reused: bool = False     # another build committed the entry while we waited for its lock
    error: str = ""
    exit_code: int = 1
    detail: str = ""         # traceback of an unexpected error (shown with --debug)


def _check_sources(job: Job) -> None:
    """InputError unless every source file of the job still holds the content it was keyed on."""
    from mrtool.errors import InputError
    from mrtool.pipeline.hashing import unchanged

    for path, signature, digest in job.sources.values():
        if not unchanged(path, signature, digest):
            raise InputError(f"{path}: changed while the build was reading it (after the build hashed it); "
                             "nothing of it was kept: run the build again")


def run_job(job: Job) -> JobResult:
    """Build one product into its cache entry. Never raises for a failing task: the result says."""
    from mrtool.pipeline import kinds
    from mrtool.pipeline.cache import Cache

    t0, c0 = time.perf_counter(), time.process_time()
    cache = Cache(job.cache_root)
    tmp = None
    try:
        # own key exclusively (one builder; no reader inside the entry while it may change), then
        # the inputs' entries shared (no build replaces them while this step reads them)
        deps = [k for k in map(cache.key_of_file, job.inputs.values()) if k and k != job.key]
        with cache.lock(job.key), cache.reading(deps):
            whole = cache.exists(job.key) and cache.verify(job.key, job.outputs)[0]
            if whole and not job.force:
                return JobResult(job.key, job.name, True, reused=True,
                                 seconds=time.perf_counter() - t0)
            if not whole:
                cache.remove(job.key)    # damaged: nobody can use it (a good one stays, see commit)
            tmp = cache.new_temp(job.key)
            outs = {name.rsplit(".", 1)[0]: os.path.join(tmp, name) for name in job.outputs}
            _check_sources(job)
            info = kinds.get(job.kind).run(dict(job.inputs), outs, dict(job.params)) or {}
            _check_sources(job)   # read as it was keyed: else its result would pass for the old content's
            cache.commit(job.key, tmp, job.outputs, extra={"name": job.name, "kind": job.kind})
            tmp = None
        return JobResult(job.key, job.name, True, info=_plain(info),
                         seconds=time.perf_counter() - t0, cpu_seconds=time.process_time() - c0)
    except MrtoolError as exc:
        return JobResult(job.key, job.name, False, error=str(exc), exit_code=exc.exit_code,
                         seconds=time.perf_counter() - t0)
    except Exception as exc:  # a bug in a step: report it, the build stops cleanly
        return JobResult(job.key, job.name, False, error=f"{type(exc).__name__}: {exc}",
                         detail=traceback.format_exc(), seconds=time.perf_counter() - t0)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _plain(info):
    """Task results travel between processes and into JSON: keep plain values only."""
    if isinstance(info, dict):
        return {str(k): _plain(v) for k, v in info.items()}
    if isinstance(info, (list, tuple)):
        return [_plain(v) for v in info]
    if isinstance(info, (str, int, float, bool)) or info is None:
        return info
    try:
        return float(info)
    except (TypeError, ValueError):
        return str(info)


class Executor(abc.ABC):
    """Runs jobs whose dependencies are done. `slots` jobs may be in flight at once."""

    slots: int = 1

    @abc.abstractmethod
    def submit(self, job: Job) -> None:
        """Start `job` (its inputs exist). Must not block for long."""

    @abc.abstractmethod
    def wait(self) -> list[JobResult]:
        """Block until at least one submitted job has finished; return every finished one."""

    @abc.abstractmethod
    def close(self, cancel: bool = False) -> None:
        """Release workers. `cancel`: stop running jobs now (interrupted build)."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(cancel=exc_type is not None)


class InlineExecutor(Executor):
    """Runs each job in this process when `wait` is called: simple, and no start-up cost."""

    def __init__(self, threads: int | None = None):
        self.slots = 1
        self.queue: deque[Job] = deque()
        self.threads = threads
        self._configured = False

    def submit(self, job: Job) -> None:
        self.queue.append(job)

    def wait(self) -> list[JobResult]:
        if not self.queue:
            return []
        if not self._configured:
            _configure_threads(self.threads)
            self._configured = True
        return [run_job(self.queue.popleft())]

    def close(self, cancel: bool = False) -> None:
        self.queue.clear()


def _configure_threads(threads: int | None) -> None:
    try:
        from mrtool import threads as thread_rule
    except ImportError:   # pragma: no cover - before the foundation
        return
    thread_rule.configure(threads)


#: prctl(2) option: the signal the kernel sends this process when its parent dies (Linux).
PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    """A worker whose build was killed (kill -9, the OOM killer) goes with it: before, both workers
    of a `build -j 2` ran on, reparented to init, and then waited on their pipe for good (found
    alive after minutes, one holding a cache lock). Linux's parent-death signal; elsewhere nothing."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):   # not Linux: the pool's own pipe ends the idle ones
        return
    if os.getppid() != parent:   # died before the signal was armed
        os._exit(1)


def _worker_init(threads: int | None, parent: int | None = None) -> None:
    # Ctrl-C reaches the whole process group: the parent decides (it cancels the build and
    # terminates us); SIGTERM keeps its default (die at once: entries are committed atomically).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if parent is not None:
        _die_with_parent(parent)
    _configure_threads(threads)


class ProcessExecutor(Executor):
    """A pool of `jobs` worker processes, each running one job at a time with `threads` threads."""

    def __init__(self, jobs: int, threads: int | None = None):
        import concurrent.futures as cf
        import multiprocessing as mp

        self.slots = jobs
        # fork: workers start in milliseconds and see kinds registered at run time (tests). The
        # parent runs no native kernel (no OpenMP threads); the image libraries' threads it may have
        # started reading maps while planning are stopped before the first submit forks the workers.
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        self._cf = cf
        self.pool = cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx,
                                           initializer=_worker_init, initargs=(threads, os.getpid()))
        self.futures: dict = {}
        self._forked = False

    def submit(self, job: Job) -> None:
        if not self._forked:   # the first submit forks every worker: no image-library threads then
            from mrtool import io

            io.release_codec_threads()
            self._forked = True
        fut = self.pool.submit(run_job, job)
        self.futures[fut] = job

    def wait(self) -> list[JobResult]:
        if not self.futures:
            return []
        done, _ = self._cf.wait(list(self.futures), return_when=self._cf.FIRST_COMPLETED)
        results = []
        for fut in done:
            job = self.futures.pop(fut)
            try:
                results.append(fut.result())
            except Exception as exc:   # a worker died (killed, out of memory)
                results.append(JobResult(job.key, job.name, False,
                                         error=f"worker process failed ({type(exc).__name__}: "
                                               f"{exc})"))
        return results

    def close(self, cancel: bool = False) -> None:
        if cancel:
            for fut in self.futures:
                fut.cancel()
            terminate = getattr(self.pool, "terminate_workers", None)   # Python 3.14+
            if terminate is not None:
                terminate()
            else:
                for proc in list(getattr(self.pool, "_processes", {}).values()):
                    proc.terminate()
        self.pool.shutdown(wait=True, cancel_futures=cancel)
        self.futures.clear()


def make_executor(jobs: int, threads: int | None) -> Executor:
    """`-j 1`: in this process; more: a process pool."""
    return InlineExecutor(threads) if jobs <= 1 else ProcessExecutor(jobs, threads)
