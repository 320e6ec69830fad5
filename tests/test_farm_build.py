"""Recipe builds on a Dask cluster (issue 8): same bytes as a local build, cache hits, a worker
killed mid-build, a failing step reported like locally.

The steps are the pipeline's test-only fakes (tests/pipeline_fakes.py: same kind names, inputs and
outputs as the real steps, small JSON "images" that depend on every byte they read), installed in
this process for the local reference build and on every worker through a worker plugin, so these
tests check the executor and the engine on a real cluster of worker processes in seconds.
tests/test_farm_real.py runs real image steps.
"""

import os
import signal
import time

import pytest

from mrtool.errors import InputError
from mrtool.farm.executor import executor_for
from mrtool.pipeline.engine import BuildFailed
from mrtool.tasks.build import build
from tests import pipeline_fakes
from tests.farm_helpers import FakeSteps, local_cluster, start_in_thread, worker_running
from tests.test_pipeline import OUTS, make_scene

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2) as (cl, client):
        yield cl, client


@pytest.fixture
def fakes_everywhere(tmp_path, cluster, monkeypatch):
    """Fake steps here and on the workers; returns a function that (re)configures the workers."""
    _, client = cluster
    saved = pipeline_fakes.install()
    log = tmp_path / "log.jsonl"
    monkeypatch.setenv("MRTOOL_FAKE_LOG", str(log))

    def configure(**env):
        for k, v in env.items():
            monkeypatch.setenv(k, v)
        client.register_plugin(FakeSteps({"MRTOOL_FAKE_LOG": str(log), **env}),
                               name=FakeSteps.name)

    configure()
    yield configure, log
    client.unregister_worker_plugin(FakeSteps.name)
    pipeline_fakes.restore(saved)


def outputs(root):
    return {o: (root / o).read_bytes() for o in OUTS if (root / o).exists()}


def quiet_build(recipe, scheduler=None, **kw):
    """build() as the command line calls it: quiet, on the executor for ``scheduler`` (if any)."""
    kw.setdefault("verbosity", 0)
    if scheduler is not None:
        kw["executor"] = executor_for(scheduler)
    return build(str(recipe), **kw)


def test_cluster_build_gives_the_local_build_bytes_and_runs_each_step_once(tmp_path, cluster,
                                                                          fakes_everywhere):
    _, client = cluster
    _, log = fakes_everywhere
    local = make_scene(tmp_path / "local")
    farm = make_scene(tmp_path / "farm")
    quiet_build(local)
    n_local = len(pipeline_fakes.read_log(log))
    report = quiet_build(farm, scheduler=client)
    steps = pipeline_fakes.read_log(log)[n_local:]
    assert n_local > 5
    assert sorted(report["written"]) == sorted(OUTS)
    assert outputs(tmp_path / "farm") == outputs(tmp_path / "local")
    assert len(outputs(tmp_path / "farm")) == len(OUTS)
    # the cluster ran exactly the steps the local build ran (same products, nothing twice)
    strip = lambda rows: sorted((r["step"], tuple(r["outputs"]), str(r["params"])) for r in rows)  # noqa: E731
    assert strip(steps) == strip(pipeline_fakes.read_log(log)[:n_local])
    # ...and they ran in the worker processes, not here
    worker_pids = set(client.run(os.getpid).values())
    assert os.getpid() not in worker_pids and len(worker_pids) == 2


def test_second_cluster_build_hits_the_cache(tmp_path, cluster, fakes_everywhere):
    _, client = cluster
    _, log = fakes_everywhere
    recipe = make_scene(tmp_path / "proj")
    first = quiet_build(recipe, scheduler=client)
    assert first["built"]
    n = len(pipeline_fakes.read_log(log))
    second = quiet_build(recipe, scheduler=client)
    assert second["built"] == [] and second["written"] == [] and second["nothing_to_do"]
    assert len(pipeline_fakes.read_log(log)) == n
    # a deleted output comes back from the shared cache, computing nothing
    before = (tmp_path / "proj" / OUTS[0]).read_bytes()
    os.unlink(tmp_path / "proj" / OUTS[0])
    third = quiet_build(recipe, scheduler=client)
    assert third["built"] == [] and third["written"] == [OUTS[0]]
    assert (tmp_path / "proj" / OUTS[0]).read_bytes() == before
    # the cache the workers filled is the one a local build uses: nothing to do locally either
    assert quiet_build(recipe)["nothing_to_do"]
    assert len(pipeline_fakes.read_log(log)) == n


def test_an_edit_rebuilds_only_what_it_touches_on_the_cluster(tmp_path, cluster, fakes_everywhere):
    _, client = cluster
    _, log = fakes_everywhere
    recipe = make_scene(tmp_path / "proj")
    quiet_build(recipe, scheduler=client)
    n = len(pipeline_fakes.read_log(log))
    text = recipe.read_text()
    recipe.write_text(text.replace("wn = 0.3, wd = 0.3", "wn = 0.4, wd = 0.3", 1))
    report = quiet_build(recipe, scheduler=client)
    steps = pipeline_fakes.read_log(log)[n:]
    assert report["built"] and len(steps) == len(report["built"])
    assert {s["step"] for s in steps} <= {"combine", "preview"}
    # same bytes as a clean local build of the edited recipe
    ref = make_scene(tmp_path / "ref", recipe.read_text())
    quiet_build(ref)
    assert outputs(tmp_path / "proj") == outputs(tmp_path / "ref")


def test_a_failing_step_reports_product_input_and_message_like_a_local_build(tmp_path, cluster,
                                                                           fakes_everywhere):
    _, client = cluster
    configure, _ = fakes_everywhere
    configure(MRTOOL_FAKE_FAIL="rock_h.png")
    local = make_scene(tmp_path / "local")
    with pytest.raises(BuildFailed) as here:
        quiet_build(local, targets=["stone"])
    farm = make_scene(tmp_path / "farm")
    with pytest.raises(BuildFailed) as there:
        quiet_build(farm, targets=["stone"], scheduler=client)
    msg = str(there.value)
    assert str(here.value).replace(str(tmp_path / "local"), "X") == msg.replace(str(tmp_path / "farm"), "X")
    # the product, the recipe key it comes from, the input file, the step's message
    # (as the recipe names it: inside the recipe's folder, relative to it)
    assert msg == "building rock.ao (materials.stone.layers[0]) failed: tex/rock_h.png: fake failure"
    assert there.value.exit_code == InputError.exit_code == here.value.exit_code
    assert not (tmp_path / "farm" / "out" / "stone.png").exists()


def test_a_worker_killed_mid_build_is_retried_and_the_output_is_right(tmp_path, cluster,
                                                                     fakes_everywhere):
    _, client = cluster
    configure, log = fakes_everywhere
    ref = make_scene(tmp_path / "ref")
    quiet_build(ref, targets=["stone"])
    configure(MRTOOL_FAKE_SLEEP="1.5")
    recipe = make_scene(tmp_path / "farm")
    pids_before = client.run(os.getpid)
    t, outcome = start_in_thread(lambda: quiet_build(recipe, targets=["stone"], scheduler=client))
    # wait until a worker is running a product, then SIGKILL that worker process
    victim = worker_running(client, lambda key: key.startswith("mrtool-"), poll=0.05)
    assert victim is not None, "no product started on the cluster"
    time.sleep(0.5)   # well inside the 1.5 s step
    os.kill(pids_before[victim], signal.SIGKILL)
    t.join(120)
    assert not t.is_alive()
    assert "error" not in outcome, outcome.get("error")
    assert outputs(tmp_path / "farm")["out/stone.png"] == outputs(tmp_path / "ref")["out/stone.png"]
    # the killed process is gone and the nanny replaced it: the cluster has two workers again
    client.wait_for_workers(2, timeout=60)
    assert pids_before[victim] not in set(client.run(os.getpid).values())
    with pytest.raises(ProcessLookupError):
        os.kill(pids_before[victim], 0)


def test_the_build_command_runs_on_the_cluster_and_closes_its_connection(tmp_path, cluster,
                                                                        fakes_everywhere,
                                                                        monkeypatch, capsys):
    from mrtool.cli import main

    cl, client = cluster
    _, log = fakes_everywhere
    recipe = make_scene(tmp_path / "proj")
    ref = make_scene(tmp_path / "ref")
    quiet_build(ref)
    n = len(pipeline_fakes.read_log(log))
    clients_before = len(client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.clients)))
    monkeypatch.setenv("MRTOOL_SCHEDULER", cl.scheduler_address)
    with pytest.raises(SystemExit) as e:
        main(["build", str(recipe), "-q"])
    assert e.value.code == 0, capsys.readouterr().err
    assert outputs(tmp_path / "proj") == outputs(tmp_path / "ref")
    assert len(pipeline_fakes.read_log(log)) == 2 * n        # the same steps, run on the workers
    # the command's own client is gone again (the cluster keeps running)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        now = len(client.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.clients)))
        if now == clients_before:
            break
        time.sleep(0.1)
    assert now == clients_before


def test_no_op_rebuilds_and_dry_runs_never_contact_the_scheduler(tmp_path, cluster,
                                                                 fakes_everywhere):
    _, client = cluster
    recipe = make_scene(tmp_path / "proj")
    quiet_build(recipe, scheduler=client)
    import socket

    with socket.socket() as s:          # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        dead = f"127.0.0.1:{s.getsockname()[1]}"
    t0 = time.monotonic()
    assert quiet_build(recipe, scheduler=dead)["nothing_to_do"]
    (tmp_path / "proj" / "tex" / "cob.png").write_bytes(b"changed")
    plan = quiet_build(recipe, scheduler=dead, dry_run=True)["plan"]
    assert plan and all(step["product"] for step in plan)
    assert time.monotonic() - t0 < 5      # a connection attempt would take the 10 s timeout


def test_a_cluster_that_loses_all_its_workers_fails_the_build_in_bounded_time(tmp_path):
    from mrtool.farm.executor import DaskExecutor
    from tests.test_farm import _job

    with local_cluster(0) as (_cl, client):
        ex = DaskExecutor(client=client, no_workers_grace_s=0.5)
        ex.submit(_job(tmp_path))
        t0 = time.monotonic()
        [res] = ex.wait()
        assert time.monotonic() - t0 < 20
        assert not res.ok and res.name == "rock.ao"
        assert res.error == "the Dask cluster has had no workers for 0.5 s"
        ex.close()
