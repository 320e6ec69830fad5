"""Items 3 and 4: a --scheduler address where something that is not Dask answers, or that accepts
and never answers, or refuses, fails with one line, exit 1, within the connect timeout
(MRTOOL_SCHEDULER_TIMEOUT; small here). Every server binds 127.0.0.1 only and stops at the end."""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import pytest

from tests.conftest import assert_clean_error

from .helpers import tiny_recipe


@contextlib.contextmanager
def server(kind: str):
    """A TCP server on 127.0.0.1: 'http' answers requests like a web server (the dashboard),
    'silent' accepts and never says a word, 'close' accepts and hangs up, 'garbage' sends bytes
    that are no Dask handshake. Yields its port."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(16)
    sock.settimeout(0.05)
    stop = threading.Event()
    conns = []

    def loop():
        deadline = time.monotonic() + 60          # bounded, whatever happens to the test
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                conn, _ = sock.accept()
            except OSError:
                continue
            conns.append(conn)
            if kind == "close":
                conn.close()
            elif kind == "garbage":
                conn.sendall(b"\xff" * 64)
            elif kind == "http":
                conn.settimeout(5)
                try:
                    if conn.recv(4096):
                        conn.sendall(b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\n\r\n")
                except OSError:
                    pass

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield sock.getsockname()[1]
    finally:
        stop.set()
        thread.join(5)
        for c in conns:
            c.close()
        sock.close()


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


TIMEOUT = 1.5   # the connect timeout the tests run with (the default is 10 s)


@pytest.mark.parametrize("kind,says", [
    ("http", "answers in HTTP: it does not speak the Dask protocol"),
    ("silent", "sent no Dask handshake within 1.5 s: it does not speak the Dask protocol"),
    ("close", "closed the connection without a Dask handshake: it does not speak the Dask"),
    ("garbage", "not a Dask handshake: it does not speak the Dask protocol"),
])
def test_a_peer_that_is_not_dask_fails_in_one_line_within_the_timeout(mrtool, tmp_path, kind,
                                                                      says):
    recipe = tiny_recipe(tmp_path / "proj")
    with server(kind) as port:
        t0 = time.monotonic()
        r = mrtool("build", recipe, "--scheduler", f"127.0.0.1:{port}",
                   env={"MRTOOL_SCHEDULER_TIMEOUT": str(TIMEOUT)}, timeout=60)
        took = time.monotonic() - t0
    assert_clean_error(r, 1, f"--scheduler 127.0.0.1:{port}: tcp://127.0.0.1:{port}", says)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "out of memory" not in r.stderr
    # bounded: the connect timeout plus the start-up of Python and Dask (generous: shared machine)
    assert took < TIMEOUT + 20, took


def test_bake_ao_against_the_dashboard_port_by_mistake(mrtool, tmp_path):
    from mrtool import io
    from mrtool.synth import synth

    io.write_image(tmp_path / "d.png", synth("pits", 16), bits="8")
    with server("http") as port:
        r = mrtool("bake-ao", tmp_path / "d.png", "-o", tmp_path / "ao.png", "--depth-scale", "0.1",
                   "--scheduler", f"tcp://127.0.0.1:{port}",
                   env={"MRTOOL_SCHEDULER_TIMEOUT": str(TIMEOUT)}, timeout=60)
    assert_clean_error(r, 1, "does not speak the Dask protocol")
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "ao.png").exists()


def test_a_refused_port_fails_at_once_not_after_the_timeout():
    from mrtool.errors import MrtoolError
    from mrtool.farm import scheduler as sch

    port = _free_port()
    t0 = time.monotonic()
    with pytest.raises(MrtoolError, match="nothing listens there .connection refused."):
        sch.connect(sch.parse(f"127.0.0.1:{port}"), connect_timeout=30, workers_timeout=1)
    assert time.monotonic() - t0 < 10    # far below the 30 s timeout (Dask retried until it)


def test_the_connect_timeout_bounds_a_silent_peer_in_the_library_too():
    from mrtool.errors import MrtoolError
    from mrtool.farm import scheduler as sch

    with server("silent") as port:
        t0 = time.monotonic()
        with pytest.raises(MrtoolError, match="within 0.5 s"):
            sch.probe(f"tcp://127.0.0.1:{port}", 0.5, "--scheduler x")
        assert time.monotonic() - t0 < 5


def test_a_real_scheduler_passes_the_probe():
    from mrtool.farm import scheduler as sch
    from tests.farm_helpers import local_cluster

    with local_cluster(0) as (cluster, _client):
        sch.probe(cluster.scheduler_address, 5, "--scheduler x")   # no error
