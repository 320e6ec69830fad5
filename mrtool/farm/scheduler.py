"""Where the Dask scheduler is: ``--scheduler ADDRESS`` and ``MRTOOL_SCHEDULER``.

Accepted forms (the first that applies):

- ``none`` (or an empty value): no cluster, build or bake locally. ``--scheduler none`` overrides a
  ``MRTOOL_SCHEDULER`` set in the environment.
- ``PROTOCOL://HOST[:PORT]`` with PROTOCOL one of `PROTOCOLS`: a scheduler address as Dask writes
  it (``tcp://head01:8786``, ``tls://10.0.0.5:8786``, ``tcp://[::1]:8786``).
- a path to a *scheduler file* (contains a ``/``, ends in ``.json``, or is an existing file): the
  JSON file ``dask scheduler --scheduler-file FILE`` writes, the usual rendezvous on Slurm/PBS
  farms. We wait up to the connect timeout for it to appear (a batch script may start the
  scheduler and mrtool together).
- ``HOST:PORT`` or ``HOST``: ``tcp://HOST:PORT``, port `DEFAULT_PORT` when omitted.

The option wins over the environment variable. Connecting is bounded: `CONNECT_TIMEOUT_S` to reach
the scheduler, then `WORKERS_TIMEOUT_S` for at least one worker to be there (``MRTOOL_SCHEDULER_TIMEOUT``
and ``MRTOOL_WORKERS_TIMEOUT`` override them, in seconds).

Before Dask's client is made, `probe` checks the address with a plain socket (issue 13): a refused
port fails at once; something that accepts but is not a Dask scheduler (an HTTP server, the
dashboard port, a silent service) fails within the connect timeout with one line saying it does
not speak the Dask protocol. Dask's own client, given such a peer, read an HTTP reply as a frame
length (an "out of memory" error after 21 s) or waited forever.
"""

from __future__ import annotations

import json
import os
import re
import socket
import struct
import time
from dataclasses import dataclass

from mrtool.errors import InputError, MrtoolError, UsageError

ENV = "MRTOOL_SCHEDULER"
ENV_CONNECT_TIMEOUT = "MRTOOL_SCHEDULER_TIMEOUT"
ENV_WORKERS_TIMEOUT = "MRTOOL_WORKERS_TIMEOUT"

#: ``dask scheduler``'s default port (distributed docs, "Command Line").
DEFAULT_PORT = 8786
#: Comm protocols distributed knows (distributed.comm registry; ucx needs its extra package).
PROTOCOLS = ("tcp", "tls", "ucx", "ws", "wss", "inproc")
#: Seconds to reach the scheduler. Dask retries a refused connection until its timeout, so a
#: mistyped port costs exactly this long; Dask's own default (30 s) felt broken at the prompt.
CONNECT_TIMEOUT_S = 10.0
#: Seconds to wait for the first worker once connected (batch-farm workers may still be queued;
#: later ones join the build as they arrive).
WORKERS_TIMEOUT_S = 60.0
#: Words meaning "no cluster": they override MRTOOL_SCHEDULER for one command.
LOCAL_WORDS = ("none",)

ACCEPTED = ("tcp://HOST:PORT (or tls://, ucx://, ws://, wss://), HOST[:PORT], a scheduler file "
            "written by `dask scheduler --scheduler-file FILE`, or none")

_URL = re.compile(r"^(?P<proto>[A-Za-z][A-Za-z0-9+.-]*)://(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+)"
                  r"(?::(?P<port>[^/]*))?/?$")
_HOSTPORT = re.compile(r"^(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(?::(?P<port>[^/]*))?$")


@dataclass(frozen=True)
class SchedulerSpec:
    """A parsed ``--scheduler`` value: exactly one of `address` and `scheduler_file` is set."""

    text: str                          # what the user wrote
    origin: str                        # "--scheduler" or "MRTOOL_SCHEDULER" (for messages)
    address: str | None = None         # e.g. "tcp://head01:8786"
    scheduler_file: str | None = None  # absolute path of a Dask scheduler file

    def describe(self) -> str:
        return self.address if self.address else f"the scheduler named in {self.scheduler_file}"


def _port(value: str | None, text: str, origin: str) -> int:
    if value is None or value == "":
        return DEFAULT_PORT
    if not value.isdigit() or not 1 <= int(value) <= 65535:
        raise UsageError(f"{origin} {text!r}: port {value!r} is not a number from 1 to 65535; "
                         f"accepted: {ACCEPTED}")
    return int(value)


def parse(text: str | None, origin: str = "--scheduler") -> SchedulerSpec | None:
    """The scheduler `text` names, or None for a local run. UsageError names `origin` and `text`."""
    if text is None:
        return None
    raw = text
    text = text.strip()
    if text == "" or text.lower() in LOCAL_WORDS:
        return None
    m = _URL.match(text)
    if m:
        proto = m["proto"].lower()
        if proto not in PROTOCOLS:
            raise UsageError(f"{origin} {raw!r}: unknown protocol {proto}://; accepted: {ACCEPTED}")
        if proto == "inproc":   # in-process comms (tests of Dask itself): keep it as written
            return SchedulerSpec(raw, origin, address=text)
        port = _port(m["port"], raw, origin)
        return SchedulerSpec(raw, origin, address=f"{proto}://{m['host']}:{port}")
    if "://" in text:
        raise UsageError(f"{origin} {raw!r}: not an address; accepted: {ACCEPTED}")
    if "/" in text or text.lower().endswith(".json") or os.path.isfile(text):
        return SchedulerSpec(raw, origin, scheduler_file=os.path.abspath(os.path.expanduser(text)))
    m = _HOSTPORT.match(text)
    if m:
        port = _port(m["port"], raw, origin)
        return SchedulerSpec(raw, origin, address=f"tcp://{m['host']}:{port}")
    raise UsageError(f"{origin} {raw!r}: not an address; accepted: {ACCEPTED}")


def worker_slots() -> int:
    """How many tasks the Dask worker running this code runs at once (its --nthreads); 1 outside
    a worker. For ``mrtool.threads.configure_shared``."""
    try:
        from distributed import get_worker

        return max(1, int(get_worker().state.nthreads))
    except Exception:   # not inside a worker (tests call the tasks directly)
        return 1


def resolve(option: str | None, environ=None) -> SchedulerSpec | None:
    """The scheduler to use: the option if given, else ``$MRTOOL_SCHEDULER``, else None (local)."""
    env = os.environ if environ is None else environ
    if option is not None:
        return parse(option, "--scheduler")
    return parse(env.get(ENV), ENV)


def _seconds(name: str, default: float, environ=None) -> float:
    env = os.environ if environ is None else environ
    value = env.get(name)
    if value in (None, ""):
        return default
    try:
        seconds = float(value)
    except ValueError:
        seconds = -1.0
    if not seconds > 0 or seconds != seconds or seconds == float("inf"):
        raise UsageError(f"{name}={value!r}: use a number of seconds > 0")
    return seconds


def timeouts(environ=None) -> tuple[float, float]:
    """(connect, workers) timeouts in seconds, from the environment or the defaults."""
    return (_seconds(ENV_CONNECT_TIMEOUT, CONNECT_TIMEOUT_S, environ),
            _seconds(ENV_WORKERS_TIMEOUT, WORKERS_TIMEOUT_S, environ))


def read_scheduler_file(spec: SchedulerSpec, wait_s: float) -> str:
    """The address in a Dask scheduler file, waiting up to `wait_s` for the file to appear."""
    path = spec.scheduler_file
    if not os.path.isdir(os.path.dirname(path)):   # no folder: the file cannot appear, say so now
        wait_s = 0.0
    deadline = time.monotonic() + wait_s
    delay = 0.05
    while not os.path.exists(path) and time.monotonic() < deadline:
        time.sleep(delay)
        delay = min(1.0, delay * 2)
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except FileNotFoundError:
        raise InputError(f"{spec.origin} {spec.text}: no scheduler file {path} (waited {wait_s:g} s); "
                         f"`dask scheduler --scheduler-file {path}` writes it") from None
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or "not JSON"
        raise InputError(f"{spec.origin} {spec.text}: cannot read the scheduler file {path} "
                         f"({reason})") from None
    address = data.get("address") if isinstance(data, dict) else None
    if not isinstance(address, str) or "://" not in address:
        raise InputError(f"{spec.origin} {spec.text}: {path} is not a Dask scheduler file "
                         f"(no \"address\" entry like \"tcp://HOST:PORT\")")
    return address


#: How long a Dask scheduler may take to send its handshake before we ask in HTTP whether a web
#: server listens there instead (a scheduler sends it within milliseconds of accepting; measured
#: 3 ms with distributed 2025 on this machine). A third of the connect timeout when that is less.
HANDSHAKE_WAIT_S = 2.0
#: Bounds of a Dask TCP handshake message (distributed.comm.tcp: an 8-byte total length, an 8-byte
#: frame count, the frames' lengths, then a small msgpack map; 58 bytes with distributed 2024-25).
_HANDSHAKE_BYTES = (16, 1 << 16)
_HANDSHAKE_FRAMES = (1, 64)
_NOT_DASK = ("does not speak the Dask protocol (is it the dashboard's port, or another service? a "
             "scheduler listens on port 8786 by default)")


def _host_port(address: str) -> tuple[str, int] | None:
    m = _URL.match(address)
    if not m or not m["port"] or not m["port"].isdigit():
        return None
    return m["host"].strip("[]"), int(m["port"])


def probe(address: str, timeout: float, where: str, said: float | None = None) -> None:
    """Check that a Dask scheduler answers at `address` within `timeout` seconds, with a plain
    socket. MrtoolError (one line, exit 1) for a refused port (at once), no answer, or a peer that
    does not speak the Dask protocol. tls/ws/wss addresses are checked up to the TCP connection
    (their first words belong to the client); ucx/inproc are left to Dask. `said`: the timeout
    the messages name (the whole contact's; default `timeout`)."""
    proto = address.split("://", 1)[0].lower()
    hp = _host_port(address)
    if proto in ("ucx", "inproc") or hp is None:
        return
    deadline = time.monotonic() + timeout
    said = timeout if said is None else said
    try:
        sock = socket.create_connection(hp, timeout=timeout)
    except ConnectionRefusedError:
        raise MrtoolError(f"{where}: cannot reach a Dask scheduler at {address}: nothing listens "
                          f"there (connection refused); is `dask scheduler` running there, on "
                          f"that port?") from None
    except TimeoutError:
        raise MrtoolError(f"{where}: cannot reach a Dask scheduler at {address} within "
                          f"{said:g} s (no answer to the connection: a firewall, or a wrong "
                          f"host?)") from None
    except OSError as exc:
        raise MrtoolError(f"{where}: cannot reach a Dask scheduler at {address} "
                          f"({exc.strerror or exc})") from None
    with sock:
        if proto != "tcp":
            return
        data = b""
        asked_http = False
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise MrtoolError(f"{where}: {address} accepted the connection but sent no Dask "
                                  f"handshake within {said:g} s: it {_NOT_DASK}")
            wait = left if asked_http else min(left, HANDSHAKE_WAIT_S, timeout / 3)
            sock.settimeout(wait)
            try:
                chunk = sock.recv(4096)
            except TimeoutError:
                if not asked_http:      # silent so far: a web server waits for a request
                    asked_http = True
                    try:
                        sock.sendall(b"GET / HTTP/1.0\r\n\r\n")
                    except OSError:
                        pass
                continue
            except OSError as exc:
                raise MrtoolError(f"{where}: {address} dropped the connection "
                                  f"({exc.strerror or exc}): it {_NOT_DASK}") from None
            if not chunk:
                raise MrtoolError(f"{where}: {address} closed the connection without a Dask "
                                  f"handshake: it {_NOT_DASK}")
            data += chunk
            if data[:5] == b"HTTP/":
                raise MrtoolError(f"{where}: {address} answers in HTTP: it {_NOT_DASK}")
            if len(data) >= 16:
                total, frames = struct.unpack("<QQ", data[:16])
                if not (_HANDSHAKE_BYTES[0] <= total <= _HANDSHAKE_BYTES[1]
                        and _HANDSHAKE_FRAMES[0] <= frames <= _HANDSHAKE_FRAMES[1]):
                    raise MrtoolError(f"{where}: {address} sent something that is not a Dask "
                                      f"handshake: it {_NOT_DASK}")
                return


def require_distributed():
    """The `distributed` module, or an error that says how to install it."""
    try:
        import distributed
    except ImportError:
        raise MrtoolError("--scheduler / MRTOOL_SCHEDULER needs Dask distributed, which is not "
                          "installed: pip install 'mrtool[farm]' (or 'dask[distributed]')") from None
    return distributed


def connect(spec: SchedulerSpec, *, connect_timeout: float | None = None,
            workers_timeout: float | None = None):
    """A `distributed.Client` connected to `spec`'s scheduler with at least one worker.

    Raises MrtoolError (exit 1) naming the address when the scheduler cannot be reached within
    `connect_timeout` seconds or has no worker within `workers_timeout` seconds.
    """
    import asyncio

    distributed = require_distributed()
    env_connect, env_workers = timeouts()
    connect_timeout = env_connect if connect_timeout is None else connect_timeout
    workers_timeout = env_workers if workers_timeout is None else workers_timeout
    t0 = time.monotonic()
    address = spec.address or read_scheduler_file(spec, connect_timeout)
    where = f"{spec.origin} {spec.text}"
    # one budget for the whole contact: the scheduler file's wait, the probe and Dask's client
    probe(address, max(0.5, connect_timeout - (time.monotonic() - t0)), where, connect_timeout)
    left = max(0.5, connect_timeout - (time.monotonic() - t0))
    try:
        client = distributed.Client(address, timeout=left, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise MrtoolError(f"{where}: cannot reach a Dask scheduler at {address} within "
                          f"{connect_timeout:g} s ({exc}); is `dask scheduler` running there, and "
                          f"can this machine reach that port?") from None
    except (MemoryError, ValueError, TypeError, EOFError) as exc:   # a peer that passed the probe
        raise MrtoolError(f"{where}: {address} {_NOT_DASK} ({type(exc).__name__})") from None
    try:
        client.wait_for_workers(1, timeout=workers_timeout)
    except (TimeoutError, asyncio.TimeoutError, OSError):   # distinct classes before Python 3.11
        client.close()
        raise MrtoolError(f"{where}: the scheduler at {address} has no workers (waited "
                          f"{workers_timeout:g} s); start some with `dask worker {address}`") from None
    return client
