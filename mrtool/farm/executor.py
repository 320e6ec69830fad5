"""`DaskExecutor`: the pipeline's product graph on a Dask distributed cluster.

The build engine (mrtool.pipeline.engine) submits each product once its dependencies are built;
here every product becomes one Dask task running `mrtool.pipeline.executor.run_job` on a worker.
A job carries only paths and parameters: the worker reads its inputs from, and commits its cache
entry into, the shared cache folder (atomic folder rename, per-key lock), and the engine on the
submitting machine copies finished targets into place exactly as in a local build. Nothing but
small job descriptions and result dicts crosses the network.

What the engine relies on, and how it holds on a cluster:

- Same bytes as a local build: the worker runs the same kind functions on the same files.
- A worker killed mid-task: Dask's scheduler notices the lost worker and runs the task elsewhere
  (up to ``distributed.scheduler.allowed-failures`` times, then `KilledWorker`). The dead
  process's cache lock is released by the kernel and its temporary folder is removed by a later
  build; the entry is committed once, by whichever run finishes.
- A task that raises: `run_job` turns it into a failed `JobResult` (product, input file and
  message, as locally); problems only a cluster has (a worker without mrtool, another mrtool
  version, a cache folder or input it cannot see, no workers left) become failed results too,
  each naming the product and what to fix.

Nothing here imports Dask at module level: connecting happens on the first `submit`, so a no-op
rebuild or a dry run with ``--scheduler`` never touches the network.
"""

from __future__ import annotations

import asyncio
import os
import re
import socket
import time
import uuid

from mrtool import __version__
from mrtool.pipeline.cache import MANIFEST
from mrtool.pipeline.executor import Executor, Job, JobResult, run_job

#: In-flight products: the engine submits every ready product and Dask's scheduler queues and
#: places them (work stealing included); no cap of ours second-guesses it.
UNLIMITED_SLOTS = 1 << 20
#: Seconds between checks, while waiting for results, that the cluster still has workers.
POLL_S = 2.0
#: Seconds a build waits without any worker before it fails the products in flight.
NO_WORKERS_GRACE_S = 120.0
#: Seconds to wait for a committed entry to become visible on this machine (NFS caches directory
#: lookups for a few seconds, acdirmax = 60 s at worst); longer means the folder is not shared.
VISIBILITY_TIMEOUT_S = 60.0


def _host() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except Exception:   # not inside a worker (tests call this directly)
        return socket.gethostname()


def run_on_worker(job: Job, version: str) -> JobResult:
    """The Dask task of one product: check what a cluster can get wrong, then `run_job`."""
    import mrtool

    where = _host()
    if mrtool.__version__ != version:
        return JobResult(job.key, job.name, False,
                         error=f"worker {where} runs mrtool {mrtool.__version__} but this build "
                               f"needs {version}: install the same mrtool on every worker")
    if not os.path.isdir(os.path.join(job.cache_root, "objects")):
        return JobResult(job.key, job.name, False,
                         error=f"worker {where} does not see the cache folder {job.cache_root}: "
                               f"mount the shared cache at the same path on every machine "
                               f"(docs/farm.md)")
    for role, path in sorted(job.inputs.items()):
        if not os.path.exists(path):
            return JobResult(job.key, job.name, False,
                             error=f"worker {where} does not see input {path} ({role}): put the "
                                   f"recipe's files on a folder every machine mounts at the same "
                                   f"path (docs/farm.md)")
    from mrtool import threads
    from mrtool.farm.scheduler import worker_slots

    threads.configure_shared(worker_slots())
    return run_job(job)


_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def task_key(job: Job) -> str:
    """A readable, unique Dask key (the dashboard shows it): product name, key prefix, nonce."""
    return f"mrtool-{_UNSAFE.sub('_', job.name)[:60]}-{job.key[:12]}-{uuid.uuid4().hex[:8]}"


class DaskExecutor(Executor):
    """Runs the engine's jobs as Dask tasks on the cluster `client` (or `spec`) points to.

    Give `client` (a `distributed.Client`; it stays open after the build) or `spec` (a
    `mrtool.farm.scheduler.SchedulerSpec`; connected on the first submit and closed by `close`).
    """

    def __init__(self, client=None, *, spec=None, slots: int | None = None,
                 no_workers_grace_s: float = NO_WORKERS_GRACE_S,
                 visibility_timeout_s: float = VISIBILITY_TIMEOUT_S):
        if (client is None) == (spec is None):
            raise ValueError("DaskExecutor needs exactly one of client and spec")
        self.client = client
        self.spec = spec
        self.own_client = client is None
        self.slots = slots or UNLIMITED_SLOTS
        self.no_workers_grace_s = no_workers_grace_s
        self.visibility_timeout_s = visibility_timeout_s
        self.futures: dict = {}          # Future -> Job
        self.tasks: dict[str, str] = {}  # product name -> Dask key (tests, progress)

    def _client(self):
        if self.client is None:
            from mrtool.farm.scheduler import connect

            self.client = connect(self.spec)
        return self.client

    def submit(self, job: Job) -> None:
        client = self._client()
        key = task_key(job)
        fut = client.submit(run_on_worker, job, __version__, key=key, pure=False)
        self.futures[fut] = job
        self.tasks[job.name] = key

    def wait(self) -> list[JobResult]:
        if not self.futures:
            return []
        from distributed import wait as dask_wait

        alone_since = None
        while True:
            try:
                with self.client.as_current():   # distributed.wait uses the "current" client
                    done, _ = dask_wait(list(self.futures), timeout=POLL_S,
                                        return_when="FIRST_COMPLETED")
            except (TimeoutError, asyncio.TimeoutError):   # distinct classes before Python 3.11
                done = ()
            if done:
                break
            # nothing finished: a cluster whose workers all went away would leave us waiting forever
            if self._worker_count() > 0:
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since > self.no_workers_grace_s:
                return self._fail_all(f"the Dask cluster has had no workers for "
                                      f"{self.no_workers_grace_s:g} s")
        return [self._result(fut, self.futures.pop(fut)) for fut in done]

    def _worker_count(self) -> int:
        try:
            return len(self.client.nthreads())
        except Exception:   # scheduler unreachable: the futures will say so
            return 1

    def _fail_all(self, why: str) -> list[JobResult]:
        out = [JobResult(job.key, job.name, False, error=why) for job in self.futures.values()]
        self.client.cancel(list(self.futures), force=True)
        self.futures.clear()
        return out

    def _result(self, fut, job: Job) -> JobResult:
        from distributed import KilledWorker

        try:
            res = fut.result()
        except KilledWorker as exc:
            return JobResult(job.key, job.name, False,
                             error=f"the Dask workers running it died repeatedly (killed, or out "
                                   f"of memory?): {exc}")
        except Exception as exc:   # unpickling on the worker, a lost scheduler, cancellation
            name = type(exc).__name__
            return JobResult(job.key, job.name, False,
                             error=f"on the Dask cluster: {name}: {exc}".rstrip(": "))
        if not isinstance(res, JobResult):
            return JobResult(job.key, job.name, False,
                             error=f"the Dask task returned {type(res).__name__}, not a JobResult")
        if res.ok:
            problem = self._visible(job)
            if problem:
                return JobResult(job.key, job.name, False, error=problem)
        return res

    def _visible(self, job: Job) -> str:
        """'' once this machine sees the committed entry, else why not (after a bounded wait)."""
        entry = os.path.join(job.cache_root, "objects", job.key[:2], job.key)
        deadline = time.monotonic() + self.visibility_timeout_s
        delay = 0.01
        while not os.path.isfile(os.path.join(entry, MANIFEST)):
            if time.monotonic() > deadline:
                return (f"a worker built it, but its cache entry {entry} is not visible here after "
                        f"{self.visibility_timeout_s:g} s: is {job.cache_root} one folder shared by "
                        f"every machine (docs/farm.md)?")
            time.sleep(delay)
            delay = min(1.0, delay * 2)
        return ""

    def close(self, cancel: bool = False) -> None:
        if self.client is not None:
            if cancel and self.futures:
                try:
                    self.client.cancel(list(self.futures), force=True)
                except Exception:
                    pass
            if self.own_client:
                try:
                    self.client.close()
                except Exception:
                    pass
                self.client = None
        self.futures.clear()


def executor_for(scheduler) -> DaskExecutor | None:
    """The executor for a task's `scheduler` argument: an address string, a `SchedulerSpec`, or
    a `distributed.Client`; None for a local run ("none", an empty string)."""
    from mrtool.farm.scheduler import SchedulerSpec, parse

    if isinstance(scheduler, str):
        scheduler = parse(scheduler)
    if scheduler is None:
        return None
    if isinstance(scheduler, SchedulerSpec):
        return DaskExecutor(spec=scheduler)
    if hasattr(scheduler, "submit") and hasattr(scheduler, "nthreads"):
        return DaskExecutor(client=scheduler)
    raise TypeError(f"scheduler must be an address, a SchedulerSpec or a distributed.Client, "
                    f"got {type(scheduler).__name__}")
