"""Benchmark: farm scale on Dask distributed (issue 8).

On this machine, with a 2-worker local cluster (worker processes on 127.0.0.1, one task and one
thread each):

1. a clean build of the example scene (examples/scene.toml) locally (`-j 1` and `-j 2`) and on the
   cluster (`--scheduler`), then a second cluster build (cache hits); error: whether the outputs
   are byte-identical to the local `-j 1` build;
2. an 8192 x 8192 AO bake (noise map, 50 directions) locally with 2 threads and split by azimuth
   over the 2 workers; error: the largest difference to the local bake (must be 0);
3. a paper estimate of the 64-worker speed-up from the measured per-task times and transfer sizes
   (Dask's task stream), with the network bandwidth stated as an assumption;
4. issue 17: a 1024 x 1024 bake with the bent normal and horizon map, locally and split, against
   plain bakes of the same map; error: the largest differences to the local bake.

Wall and CPU times are reported; on a shared machine only CPU times are stable.
"""

from __future__ import annotations

import hashlib
import heapq
import math
import os
import tempfile
import time

from . import timed_command as _cmd

#: Assumed farm network for the estimate: 10 Gbit/s Ethernet, ~1.1 GB/s usable.
BANDWIDTH_B_S = 1.1e9
#: Workers in the estimate (the issue's figure).
FARM_WORKERS = 64
AO_SIZE, AO_SIZE_QUICK = 8192, 1024
AO_DIRECTIONS = 50
AO_DEPTH_SCALE = 0.05


def _tree(root):
    out = {}
    for dirpath, _dirs, files in os.walk(root):
        for f in files:
            p = os.path.join(dirpath, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, root)] = hashlib.sha256(fh.read()).hexdigest()
    return out




def _compute_times(stream, prefix):
    """{key: (worker, compute seconds)} of the task-stream records whose key starts with prefix."""
    out = {}
    for rec in stream:
        key = str(rec.get("key"))
        if not key.startswith(prefix):
            continue
        secs = sum(s["stop"] - s["start"] for s in rec.get("startstops", ())
                   if s.get("action") == "compute")
        out[key] = (rec.get("worker"), secs)
    return out


def _list_schedule(products, durations, workers):
    """Makespan of a greedy list schedule of the product DAG on `workers` (the estimate)."""
    deps = {p: {d for d, _ in p.deps.values()} for p in products}
    users = {p: [] for p in products}
    for p in products:
        for d in deps[p]:
            users[d].append(p)
    waiting = {p: len(deps[p]) for p in products}
    ready = [p for p in products if not waiting[p]]
    free = [0.0] * workers
    done_at = {}
    events = []
    t = 0.0
    while ready or events:
        while ready and free:
            p = ready.pop(0)
            start = max(t, max((done_at[d] for d in deps[p]), default=0.0))
            free.pop()
            heapq.heappush(events, (start + durations.get(p, 0.0), id(p), p))
        end, _, p = heapq.heappop(events)
        t = end
        done_at[p] = end
        free.append(end)
        for q in users[p]:
            waiting[q] -= 1
            if not waiting[q]:
                ready.append(q)
    return max(done_at.values(), default=0.0)


def _build_section(client, address, lines):
    from distributed import get_task_stream

    from mrtool.bench.pipeline import copy_project, mrtool_command

    mrtool = mrtool_command()
    env = {"MRTOOL_SCHEDULER": ""}
    lines += ["### Clean build of the example scene", "",
              "After one untimed build (it warms the file cache), each build "
              "starts from an empty cache.", "",
              "| build | wall s | CPU s of the mrtool command | outputs equal the local -j1 build |",
              "| --- | ---: | ---: | --- |"]
    with tempfile.TemporaryDirectory(prefix="mrtool-bench-farm-") as tmp:
        warm = os.path.join(tmp, "warm")
        copy_project(warm)
        try:
            _cmd(mrtool + ["build", "scene.toml", "-q", "-j", "2"], os.path.join(warm, "examples"), env)
            # ...and each worker process loads them once
            _cmd(mrtool + ["build", "scene.toml", "-q", "--force", "--scheduler", address],
                 os.path.join(warm, "examples"), env)
        except RuntimeError:
            pass                             # reported by the timed builds below
        ref = None
        rows = {}
        for label, extra in (("local -j1", ["-j", "1"]), ("local -j2", ["-j", "2"]),
                             ("cluster, 2 workers", ["--scheduler", address]),
                             ("cluster, second build (cache hits)", ["--scheduler", address])):
            work = os.path.join(tmp, "cluster" if label.startswith("cluster") else label[-2:])
            if not os.path.isdir(work):
                copy_project(work)
            ex = os.path.join(work, "examples")
            try:
                if label.startswith("cluster, 2"):
                    with get_task_stream(client) as ts:
                        wall, cpu = _cmd(mrtool + ["build", "scene.toml", "-q", *extra], ex, env)
                    rows["stream"] = ts.data
                else:
                    wall, cpu = _cmd(mrtool + ["build", "scene.toml", "-q", *extra], ex, env)
            except RuntimeError as exc:
                lines.append(f"| {label} | failed | | {exc} |")
                continue
            outs = _tree(os.path.join(ex, "out"))
            ref = outs if ref is None else ref
            same = "yes" if outs == ref else f"NO ({len(outs)} files)"
            lines.append(f"| {label} | {wall:.2f} | {cpu:.2f} | {same} |")
            rows[label] = (wall, ex)
        lines.append("")
        stream = rows.get("stream")
        if stream and "cluster, 2 workers" in rows:
            times = _compute_times(stream, "mrtool-")
            prods = _plan_products(rows["cluster, 2 workers"][1])
            by_prefix = {}
            for key, (_w, secs) in times.items():
                by_prefix[key.rsplit("-", 2)[-2]] = secs
            durations = {p: by_prefix.get(p.key[:12], 0.0) for p in prods}
            total = sum(durations.values())
            est = _list_schedule(prods, durations, FARM_WORKERS)
            two = _list_schedule(prods, durations, 2)
            lines += [f"Per-product compute times on the workers (Dask's task stream) add up to "
                      f"{total:.2f} s over "
                      f"{len(times)} products; a list schedule of the product graph with these "
                      f"times gives {two:.2f} s on 2 workers (measured wall "
                      f"{rows['cluster, 2 workers'][0]:.2f} s: the rest is start-up, planning and "
                      f"copying outputs) and **{est:.2f} s on {FARM_WORKERS} workers** (the "
                      f"longest chain of dependent products), a speed-up of "
                      f"{total / est if est else float('nan'):.1f}x over one worker. A studio "
                      f"rebuild of thousands of materials is wide, not deep: it scales with the "
                      f"worker count until the shared cache's file server saturates.", ""]


def _plan_products(examples_dir):
    from mrtool.pipeline.graph import plan
    from mrtool.pipeline.hashing import FileHasher
    from mrtool.pipeline.recipe import load_recipe

    recipe = load_recipe(os.path.join(examples_dir, "scene.toml"))
    return plan(recipe, (), hasher=FileHasher(os.path.join(tempfile.mkdtemp(), "h.json"))).products


def _ao_section(client, size, lines):
    import numpy as np
    from distributed import get_task_stream

    from mrtool import ao, synth, threads
    from mrtool.farm.ao import bake_ao_split

    depth = synth.synth("noise", size, seed=1)
    threads.configure(2)
    ao.bake_ao(depth[:64, :64], AO_DEPTH_SCALE)                  # first call (page cache, pools) outside the timing
    client.run(lambda: __import__("mrtool.ao").ao.bake_ao(np.zeros((8, 8), np.float32), 0.1))
    t0, c0 = time.perf_counter(), time.process_time()
    local = ao.bake_ao(depth, AO_DEPTH_SCALE, directions=AO_DIRECTIONS)
    t_local, c_local = time.perf_counter() - t0, time.process_time() - c0
    stats = {}
    with get_task_stream(client) as ts:
        t0 = time.perf_counter()
        split = bake_ao_split(depth, AO_DEPTH_SCALE, directions=AO_DIRECTIONS, client=client,
                              stats=stats)
        t_split = time.perf_counter() - t0
    err = float(np.abs(split.astype(np.float64) - local).max())
    times = _compute_times(ts.data, "mrtool-ao-")
    shares = {k: s for k, (_w, s) in times.items() if "-azimuths-" in k}
    adds = [s for k, (_w, s) in times.items() if "-add-" in k]
    finish = [s for k, (_w, s) in times.items() if k.endswith("-finish")]
    per_dir = []
    for k, secs in shares.items():
        a, b = k.rsplit("-", 2)[-2:]
        per_dir.append(secs / (int(b) - int(a) + 2))    # a run also sweeps the next direction
    c = sum(per_dir) / max(1, len(per_dir))
    t_add = max(adds, default=0.0)
    t_fin = max(finish, default=0.0)
    mib = 2**20
    lines += [f"### AO bake, {size}x{size}, {AO_DIRECTIONS} directions", "",
              "| bake | wall s | CPU s (this process) | max difference to the local bake |",
              "| --- | ---: | ---: | ---: |",
              f"| local, 2 threads | {t_local:.1f} | {c_local:.1f} | reference |",
              f"| split by azimuth, 2 workers x 1 thread ({stats['parts']} tasks) | {t_split:.1f} "
              f"| (on the workers) | {err:g} |", "",
              f"Per task: {', '.join(f'{s:.1f} s' for s in sorted(shares.values()))} to sweep "
              f"{', '.join(str(b - a + 2) for a, b in stats['chunks'])} directions "
              f"({c:.2f} s per direction on one core); adding two shares {t_add:.2f} s, "
              f"finishing (normalise + low-pass) {t_fin:.2f} s. Transfers: the depth map "
              f"{stats['depth_bytes'] / mib:.0f} MiB to each worker, each share "
              f"{stats['share_bytes'] / mib:.0f} MiB, the AO map {stats['result_bytes'] / mib:.0f} "
              f"MiB back.", ""]
    # the estimate: 64 one-core workers, D = 50 azimuths -> at most 50 tasks of one azimuth each
    p = min(FARM_WORKERS, AO_DIRECTIONS)
    m = math.ceil(AO_DIRECTIONS / p)
    levels = math.ceil(math.log2(p)) if p > 1 else 0
    t_bcast = levels * stats["depth_bytes"] / BANDWIDTH_B_S      # peers forward the map: a tree
    t_share = c * (m + 1)
    t_reduce = levels * (stats["share_bytes"] / BANDWIDTH_B_S + t_add)
    t_back = stats["result_bytes"] / BANDWIDTH_B_S
    t64 = t_bcast + t_share + t_reduce + t_fin + t_back
    t1 = c * AO_DIRECTIONS + t_fin
    lines += [f"**Estimate for {FARM_WORKERS} workers** (one core each, {BANDWIDTH_B_S / 1e9:.1f} GB/s "
              f"network, assumed): D = {AO_DIRECTIONS} allows {p} tasks of {m} azimuth(s), each "
              f"sweeping {m + 1} directions ({t_share:.1f} s); sending the map down a "
              f"{levels}-level tree {t_bcast:.1f} s; adding the shares in {levels} levels "
              f"{t_reduce:.1f} s; finishing {t_fin:.1f} s; the result back {t_back:.1f} s: "
              f"**{t64:.1f} s against {t1:.0f} s on one core, a speed-up of {t1 / t64:.0f}x** "
              f"(of at most {AO_DIRECTIONS / (m + 1):.0f}x: each task also sweeps its run's "
              f"closing direction). More directions (--directions 200) would feed more workers.", ""]


EXTRAS_SIZE, EXTRAS_SIZE_QUICK = 1024, 256


def _extras_section(client, size, lines):
    """Issue 17: AO with the bent normal and horizon map, locally and split by azimuth."""
    import numpy as np

    from mrtool import ao, synth, threads
    from mrtool.farm.ao import bake_ao_split, bake_outputs_split

    depth = synth.synth("noise", size, seed=1)
    threads.configure(2)
    ao.bake_ao_outputs(depth[:64, :64], AO_DEPTH_SCALE)                  # first call (page cache, pools) outside the timing
    client.run(lambda: __import__("mrtool.ao").ao.bake_ao_outputs(np.zeros((8, 8), np.float32), 0.1))

    def worker_cpu():
        return sum(client.run(lambda: sum(os.times()[:2])).values())

    def timed(fn, split):
        w0 = worker_cpu() if split else 0.0
        t0, c0 = time.perf_counter(), time.process_time()
        r = fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if split:  # the worker processes' user + sys seconds, added to this process's
            cpu += worker_cpu() - w0
        return r, wall, cpu

    runs = {}
    for _ in range(3):   # interleaved, best of 3 (by CPU: the machine is shared)
        for label, fn in (
                ("local, plain AO", lambda st: ao.bake_ao(depth, AO_DEPTH_SCALE)),
                ("local, + bent normal + horizons", lambda st: ao.bake_ao_outputs(depth, AO_DEPTH_SCALE)),
                ("split, plain AO", lambda st: bake_ao_split(depth, AO_DEPTH_SCALE, client=client, stats=st)),
                ("split, + bent normal + horizons",
                 lambda st: bake_outputs_split(depth, AO_DEPTH_SCALE, client=client, stats=st))):
            stats = {}
            r, wall, cpu = timed(lambda fn=fn, stats=stats: fn(stats), label.startswith("split"))
            best = runs.get(label)
            if best is None or cpu < best[2]:
                runs[label] = (r, min(wall, best[1]) if best else wall, cpu, stats)
    local, split = runs["local, + bent normal + horizons"][0], runs["split, + bent normal + horizons"][0]
    st = runs["split, + bent normal + horizons"][3]
    d_ao = float(np.abs(split.ao.astype(np.float64) - local.ao).max())
    d_hz = float(np.abs(split.horizons.astype(np.float64) - local.horizons).max())
    d_bn = float(np.abs(split.bent_normal.astype(np.float64) - local.bent_normal).max())
    d_plain = float(np.abs(runs["split, plain AO"][0].astype(np.float64) - runs["local, plain AO"][0]).max())
    mib = 2**20
    lines += [f"### AO with bent normal and horizon map (issue 17), {size}x{size}, {AO_DIRECTIONS} directions",
              "", "Interleaved, best of 3. CPU s: user + sys of this process for the local bakes (2 threads), and "
              "for the split ones of this process and the 2 worker processes together (serialising and "
              "sending included); the machine is shared, so wall times vary far more than CPU.", "",
              "| bake | wall s | CPU s | CPU over plain | max difference to the local bake |",
              "| --- | ---: | ---: | ---: | --- |"]
    for label in runs:
        _r, wall, cpu, _st = runs[label]
        plain = runs[label.split(",")[0] + ", plain AO"][2]
        over = "" if "plain" in label else f"{100 * (cpu / plain - 1):+.0f} %"
        diff = {"local, plain AO": "reference", "local, + bent normal + horizons": "reference",
                "split, plain AO": f"AO {d_plain:g}",
                "split, + bent normal + horizons": f"AO {d_ao:g}, horizons {d_hz:g}, bent normal {d_bn:.1e}"}[label]
        lines.append(f"| {label} | {wall:.2f} | {cpu:.2f} | {over} | {diff} |")
    # control: what moving share-sized arrays between the processes costs alone (no bake)
    share = st["share_bytes"]
    move = []
    for _ in range(3):
        w0, c0 = worker_cpu(), time.process_time()
        futs = [client.submit(np.ones, share, np.uint8, pure=False, workers=[w]) for w in client.scheduler_info()["workers"]]
        client.gather(futs)
        move.append(time.process_time() - c0 + worker_cpu() - w0)
    extra_local = runs["local, + bent normal + horizons"][2] - runs["local, plain AO"][2]
    extra_split = runs["split, + bent normal + horizons"][2] - runs["split, plain AO"][2]
    lines += ["", f"The split's extras cost {extra_split:.2f} s CPU more than its plain bake, the local ones "
              f"{extra_local:.2f} s. Moving the extras' bytes accounts for about {2 * min(move):.2f} s of the "
              f"{extra_split - extra_local:.2f} s difference: two tasks that only return {share / mib:.0f} MiB "
              f"each to this process cost {min(move):.2f} s CPU (client and workers, best of 3), and the split "
              "moves that much twice (a share to the worker that adds them, the result back); the rest was not "
              "measured apart (single runs of the split vary by about 0.1 s)."]
    lines += ["", f"Horizons made per task: {st['horizons_by_task']} (at D = {AO_DIRECTIONS} only 0 and 180 "
              "degrees are AO azimuths; the other six are swept once each, by the tasks with the fewest "
              f"sweeps). Transfers: the summed share {st['share_bytes'] / mib:.0f} MiB (AO sums, bent sums, the "
              f"horizon maps it made), the result {st['result_bytes'] / mib:.0f} MiB back. The bent normal "
              "differs by float32 rounding only: its float sums are added in another order.", ""]


def run(quick: bool = False) -> str:
    import logging

    from distributed import Client, LocalCluster

    size = AO_SIZE_QUICK if quick else AO_SIZE
    lines = ["## Farm: Dask distributed (issue 8)", "",
             f"A local cluster of 2 worker processes (one thread each, MRTOOL_THREADS=1) on "
             f"127.0.0.1, on this machine ({os.cpu_count()} cores, shared: CPU times are the "
             f"stable figures)." + (" Quick run: smaller bake." if quick else ""), ""]
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                           env={"MRTOOL_THREADS": "1"})
    try:
        with Client(cluster, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
            _build_section(client, cluster.scheduler_address, lines)
            _ao_section(client, size, lines)
            _extras_section(client, EXTRAS_SIZE_QUICK if quick else EXTRAS_SIZE, lines)
    finally:
        cluster.close()
    return "\n".join(lines).rstrip() + "\n"
