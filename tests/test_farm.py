"""Farm pieces that need no running cluster (issue 8): what --scheduler / MRTOOL_SCHEDULER accept,
bounded connection failures, the worker-side checks, and that a local build never imports Dask."""

import json
import os
import socket
import subprocess
import sys
import time

import pytest

from mrtool.errors import InputError, MrtoolError, UsageError
from mrtool.farm import scheduler as sch
from mrtool.farm.executor import DaskExecutor, executor_for, run_on_worker, task_key
from mrtool.pipeline.executor import Job

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

pytestmark = pytest.mark.timeout(120)


# --- addresses ---------------------------------------------------------------------------------


@pytest.mark.parametrize("text, address", [
    ("tcp://head01:8786", "tcp://head01:8786"),
    ("tcp://10.0.0.5:9000", "tcp://10.0.0.5:9000"),
    ("TLS://head01:8786", "tls://head01:8786"),
    ("tcp://head01", "tcp://head01:8786"),
    ("tcp://[::1]:8786", "tcp://[::1]:8786"),
    ("head01:9000", "tcp://head01:9000"),
    ("head01", "tcp://head01:8786"),
    ("127.0.0.1:8786", "tcp://127.0.0.1:8786"),
    ("  tcp://head01:8786/ ", "tcp://head01:8786"),
])
def test_addresses_dask_writes_and_short_forms(text, address):
    spec = sch.parse(text)
    assert spec.address == address and spec.scheduler_file is None and spec.text == text


@pytest.mark.parametrize("text", [None, "", "   ", "none", "NONE"])
def test_none_and_empty_mean_local(text):
    assert sch.parse(text) is None


@pytest.mark.parametrize("text", ["/shared/dask/scheduler.json", "scheduler.json", "./sched",
                                  "~/sched.json"])
def test_paths_are_scheduler_files(text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = sch.parse(text)
    assert spec.address is None
    assert spec.scheduler_file == os.path.abspath(os.path.expanduser(text))


def test_an_existing_file_without_slash_or_json_is_a_scheduler_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "head01").write_text("{}")
    assert sch.parse("head01").scheduler_file == str(tmp_path / "head01")


@pytest.mark.parametrize("text, says", [
    ("http://head01:8786", "unknown protocol http://"),
    ("tcp://head01:port", "port 'port' is not a number"),
    ("tcp://head01:0", "port '0' is not a number from 1 to 65535"),
    ("head01:70000", "port '70000'"),
    ("tcp://", "not an address"),
    ("head 01", "not an address"),
])
def test_bad_addresses_are_usage_errors_naming_the_option_and_the_forms(text, says):
    with pytest.raises(UsageError) as e:
        sch.parse(text)
    msg = str(e.value)
    assert msg.startswith(f"--scheduler {text!r}: ") and says in msg
    assert "tcp://HOST:PORT" in msg and "scheduler file" in msg


def test_the_option_wins_over_the_environment_and_errors_name_their_origin():
    env = {sch.ENV: "tcp://farm:8786"}
    assert sch.resolve(None, env).address == "tcp://farm:8786"
    assert sch.resolve(None, env).origin == "MRTOOL_SCHEDULER"
    assert sch.resolve("head02:1234", env).address == "tcp://head02:1234"
    assert sch.resolve("none", env) is None
    assert sch.resolve(None, {}) is None
    with pytest.raises(UsageError, match=r"^MRTOOL_SCHEDULER 'ftp://x': unknown protocol"):
        sch.resolve(None, {sch.ENV: "ftp://x"})


def test_timeouts_from_the_environment():
    assert sch.timeouts({}) == (sch.CONNECT_TIMEOUT_S, sch.WORKERS_TIMEOUT_S)
    assert sch.timeouts({sch.ENV_CONNECT_TIMEOUT: "2.5", sch.ENV_WORKERS_TIMEOUT: "600"}) == (2.5, 600)
    for bad in ("0", "-1", "soon", "nan", "inf"):
        with pytest.raises(UsageError, match=f"MRTOOL_SCHEDULER_TIMEOUT={bad!r}: use a number"):
            sch.timeouts({sch.ENV_CONNECT_TIMEOUT: bad})


# --- scheduler files ---------------------------------------------------------------------------


def test_scheduler_file_gives_its_address(tmp_path):
    f = tmp_path / "scheduler.json"
    f.write_text(json.dumps({"type": "Scheduler", "address": "tcp://10.1.2.3:8786", "workers": {}}))
    assert sch.read_scheduler_file(sch.parse(str(f)), 0.1) == "tcp://10.1.2.3:8786"


def test_scheduler_file_in_a_missing_folder_fails_at_once(tmp_path):
    spec = sch.parse(str(tmp_path / "no" / "scheduler.json"))
    t0 = time.monotonic()
    with pytest.raises(InputError, match="no scheduler file"):
        sch.read_scheduler_file(spec, 30)
    assert time.monotonic() - t0 < 2


def test_scheduler_file_written_late_is_waited_for(tmp_path):
    import threading

    f = tmp_path / "scheduler.json"

    def later():
        time.sleep(0.3)
        f.write_text(json.dumps({"address": "tcp://late:8786"}))

    t = threading.Thread(target=later)
    t.start()
    try:
        assert sch.read_scheduler_file(sch.parse(str(f)), 10) == "tcp://late:8786"
    finally:
        t.join()


@pytest.mark.parametrize("content, says", [
    (None, "no scheduler file"),
    ("not json", "cannot read the scheduler file"),
    ('{"workers": {}}', "is not a Dask scheduler file"),
    ('["tcp://x:1"]', "is not a Dask scheduler file"),
])
def test_bad_scheduler_files_are_input_errors_naming_the_file(tmp_path, content, says):
    f = tmp_path / "scheduler.json"
    if content is not None:
        f.write_text(content)
    t0 = time.monotonic()
    with pytest.raises(InputError) as e:
        sch.read_scheduler_file(sch.parse(str(f)), 0.2)
    assert time.monotonic() - t0 < 5
    assert str(f) in str(e.value) and says in str(e.value)


# --- connecting: bounded, clear ----------------------------------------------------------------


def _free_loopback_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_fails_in_bounded_time_naming_the_address():
    port = _free_loopback_port()
    spec = sch.parse(f"127.0.0.1:{port}")
    t0 = time.monotonic()
    with pytest.raises(MrtoolError) as e:
        sch.connect(spec, connect_timeout=1.0, workers_timeout=1.0)
    assert time.monotonic() - t0 < 15
    msg = str(e.value)
    assert e.value.exit_code == 1 and not isinstance(e.value, UsageError)
    # a refused port fails at once (issue 13), saying so
    assert f"cannot reach a Dask scheduler at tcp://127.0.0.1:{port}: nothing listens there" in msg
    assert msg.startswith(f"--scheduler 127.0.0.1:{port}: ")


def test_a_scheduler_without_workers_fails_in_bounded_time():
    from tests.farm_helpers import local_cluster

    with local_cluster(0) as (cluster, _client):
        spec = sch.parse(cluster.scheduler_address)
        t0 = time.monotonic()
        with pytest.raises(MrtoolError, match="has no workers .waited 1 s.; start some with "
                                              "`dask worker tcp://127.0.0.1:"):
            sch.connect(spec, connect_timeout=5, workers_timeout=1)
        assert time.monotonic() - t0 < 15


def test_without_dask_the_message_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)   # import distributed -> ImportError
    with pytest.raises(MrtoolError, match=r"pip install 'mrtool\[farm\]'"):
        sch.require_distributed()


# --- the worker-side checks (run here, in-process: they are plain functions) -------------------


def _job(tmp_path, **kw):
    cache = tmp_path / "cache"
    (cache / "objects").mkdir(parents=True, exist_ok=True)
    src = tmp_path / "src.png"
    src.write_bytes(b"x")
    base = dict(key="ab" * 32, name="rock.ao", kind="bake_ao", params={},
                inputs={"depth": str(src)}, outputs=("ao.exr",), cache_root=str(cache))
    base.update(kw)
    return Job(**base)


def test_a_worker_with_another_mrtool_version_refuses(tmp_path):
    res = run_on_worker(_job(tmp_path), "0.0.0-other")
    assert not res.ok and res.name == "rock.ao"
    assert "runs mrtool" in res.error and "needs 0.0.0-other" in res.error
    assert "install the same mrtool on every worker" in res.error


def test_a_worker_that_does_not_see_the_cache_or_an_input_says_so(tmp_path):
    import mrtool

    res = run_on_worker(_job(tmp_path, cache_root=str(tmp_path / "not-mounted")), mrtool.__version__)
    assert not res.ok and f"does not see the cache folder {tmp_path / 'not-mounted'}" in res.error
    assert not (tmp_path / "not-mounted").exists(), "must not create a private cache on the worker"
    missing = str(tmp_path / "elsewhere" / "rock.png")
    res = run_on_worker(_job(tmp_path, inputs={"depth": missing}), mrtool.__version__)
    assert not res.ok and f"does not see input {missing} (depth)" in res.error


def test_an_entry_this_machine_cannot_see_fails_after_a_bounded_wait(tmp_path):
    ex = DaskExecutor(spec=sch.parse("tcp://nowhere:1"), visibility_timeout_s=0.2)
    t0 = time.monotonic()
    problem = ex._visible(_job(tmp_path))
    assert time.monotonic() - t0 < 5
    assert "is not visible here after 0.2 s" in problem and "shared by every machine" in problem
    ex.close()


def test_task_keys_are_readable_and_unique(tmp_path):
    job = _job(tmp_path, name="stone wall/ao")
    a, b = task_key(job), task_key(job)
    assert a != b and a.startswith("mrtool-stone_wall_ao-abababababab-")


def test_executor_for_accepts_addresses_specs_and_none():
    assert executor_for("none") is None and executor_for("") is None
    ex = executor_for("head01:9000")
    assert ex.spec.address == "tcp://head01:9000" and ex.client is None   # connects lazily
    with pytest.raises(TypeError):
        executor_for(42)


# --- the local path stays Dask-free -----------------------------------------------------------


def test_a_local_build_never_imports_dask(tmp_path):
    code = f"""
import sys
sys.path.insert(0, {ROOT!r})
from tests import pipeline_fakes
from tests.test_pipeline import make_scene
import pathlib
pipeline_fakes.install()
from mrtool.tasks.build import build
r = build(str(make_scene(pathlib.Path({str(tmp_path)!r}))), verbosity=0, jobs=2)
assert r["written"], r
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("dask", "distributed"))
assert not bad, bad
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "MRTOOL_SCHEDULER": ""})
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
