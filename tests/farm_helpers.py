"""Shared pieces of the farm tests (issue 8): a loopback-only LocalCluster and worker plugins.

This module is imported by the Dask worker processes too (plugins and reference functions travel
by reference; spawned workers get the test process's sys.path), so it imports no pytest.

The cluster: worker *processes* (as on a farm: separate interpreters, spawned, not forked),
scheduler and workers bound to 127.0.0.1 only, HTTP endpoints on loopback ports the OS picks, bounded start-up. Never any other
address.
"""

from __future__ import annotations

import contextlib
import logging
import os

from distributed import WorkerPlugin

LOOPBACK = "127.0.0.1"
#: Seconds for the cluster to start and for clients to connect (two spawned workers start in
#: ~2-4 s here; the bound only turns a hang into a failure).
START_TIMEOUT_S = 60


@contextlib.contextmanager
def local_cluster(n_workers: int = 2, **kw):
    """A LocalCluster of `n_workers` single-threaded worker processes on loopback, and a Client."""
    from distributed import Client, LocalCluster

    env = {"MRTOOL_THREADS": "1", **kw.pop("env", {})}
    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                           host=LOOPBACK, protocol="tcp", scheduler_port=0,
                           dashboard_address=f"{LOOPBACK}:0", worker_dashboard_address=f"{LOOPBACK}:0",
                           silence_logs=logging.ERROR, death_timeout=START_TIMEOUT_S, env=env,
                           **kw)
    try:
        assert cluster.scheduler_address.startswith(f"tcp://{LOOPBACK}:"), cluster.scheduler_address
        client = Client(cluster, timeout=START_TIMEOUT_S, set_as_default=False)
        try:
            if n_workers:
                client.wait_for_workers(n_workers, timeout=START_TIMEOUT_S)
            for addr in client.nthreads():
                assert addr.startswith(f"tcp://{LOOPBACK}:"), addr
            yield cluster, client
        finally:
            client.close()
    finally:
        cluster.close(timeout=START_TIMEOUT_S)


def start_in_thread(fn):
    """Run fn() in a thread. Returns (thread, outcome): outcome gets "result", or "error" with
    whatever fn raised."""
    import threading

    outcome = {}

    def run():
        try:
            outcome["result"] = fn()
        except BaseException as exc:   # reported by the test
            outcome["error"] = exc

    t = threading.Thread(target=run)
    t.start()
    return t, outcome


def worker_running(client, matches, *, timeout=30.0, poll=0.02):
    """Address of a worker that is processing a task whose key (as text) ``matches``; None if none
    did within ``timeout`` seconds."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for addr, keys in client.processing().items():
            if any(matches(str(k)) for k in keys):
                return addr
        time.sleep(poll)
    return None


class FakeSteps(WorkerPlugin):
    """Worker plugin: the pipeline's test-only steps (tests/pipeline_fakes.py) on every worker,
    including workers restarted after a kill, with the test's environment (log file, delay)."""

    name = "mrtool-test-fake-steps"

    def __init__(self, env: dict):
        self.env = dict(env)

    def setup(self, worker):
        from tests import pipeline_fakes

        for key in ("MRTOOL_FAKE_FAIL", "MRTOOL_FAKE_SLEEP", "MRTOOL_FAKE_LOG"):
            os.environ.pop(key, None)
        os.environ.update(self.env)
        self._saved = pipeline_fakes.install()

    def teardown(self, worker):
        from tests import pipeline_fakes

        pipeline_fakes.restore(self._saved)
