"""The azimuth-split AO bake (issue 8): split, merge, serialisation, and the cluster bake equal,
byte for byte, to the local mrtool.ao.bake_ao, also when a worker is killed mid-bake.

The merge logic is checked against a slow reference (tests/naive/farm.py: brute-force horizons,
per-azimuth fixed-point polygon sums) over arbitrary splits, then against mrtool.ao itself.
"""

import os
import random
import signal

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool import ao, synth
from mrtool.errors import UsageError
from mrtool.farm.ao import (
    add_partials,
    assign_horizons,
    bake_ao_split,
    bake_outputs_split,
    reduce_tree,
    split_azimuths,
)
from tests.farm_helpers import local_cluster, start_in_thread, worker_running
from tests.naive.farm import naive_finish, naive_partial

pytestmark = pytest.mark.timeout(240)


# --- splitting ---------------------------------------------------------------------------------


@given(st.integers(1, 400), st.integers(1, 500))
def test_split_covers_every_azimuth_once_in_balanced_contiguous_runs(directions, parts):
    chunks = split_azimuths(directions, parts)
    assert len(chunks) == min(parts, directions)
    assert [i for c in chunks for i in c] == list(range(directions))
    assert all(c and list(c) == list(range(c[0], c[-1] + 1)) for c in chunks)
    assert max(map(len, chunks)) - min(map(len, chunks)) <= 1


def test_split_by_hand():
    assert split_azimuths(50, 2) == [tuple(range(25)), tuple(range(25, 50))]
    assert split_azimuths(5, 3) == [(0,), (1, 2), (3, 4)]
    assert split_azimuths(3, 64) == [(0,), (1,), (2,)]


@pytest.mark.parametrize("directions, parts", [(0, 2), (50, 0), (50, -1), (50, 2.5), (True, 2),
                                               (50, None)])
def test_split_rejects_silly_counts(directions, parts):
    with pytest.raises(UsageError):
        split_azimuths(directions, parts)


# --- merging, against the slow reference -------------------------------------------------------


D_REF = 8
MAP_REF = synth.synth("pits", 12, radius=3)
SCALE_REF = 0.1
WHOLE_REF = naive_partial(MAP_REF, SCALE_REF, D_REF, range(D_REF))


def test_reference_by_hand_and_against_mrtool_ao():
    flat = naive_finish(naive_partial(np.zeros((5, 7)), 0.1, D_REF, range(D_REF)))
    assert flat.min() == flat.max() == 1.0                 # a flat map: AO exactly 1
    ref = naive_finish(WHOLE_REF)
    assert ref[0, 0] == 1.0                                # far from the pit: open sky
    # the pit's centre sees its rim, R = 3 to R + 1 texels away (1/12 tile each), at height 0.1
    # in every direction: AO = cos^2(horizon) between 1 / (1 + (0.1 / (3/12))^2) = 0.862 and
    # 1 / (1 + (0.1 / (4/12))^2) = 0.917
    assert 0.862 <= ref[6, 6] <= 0.917 and MAP_REF[6, 6] == 1.0
    fast = ao.bake_ao(MAP_REF, SCALE_REF, directions=D_REF, filtered=False)
    assert np.abs(ref - fast).max() < 0.01                 # the same quantity as the library


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 4), min_size=D_REF, max_size=D_REF), st.randoms())
def test_any_split_added_in_any_order_is_the_whole_exactly(groups, rnd):
    """Shares of arbitrary (even non-contiguous) azimuth sets, added in a random order."""
    shares = [naive_partial(MAP_REF, SCALE_REF, D_REF, [j for j in range(D_REF) if groups[j] == g])
              for g in sorted(set(groups))]
    rnd.shuffle(shares)
    total = shares[0]
    for s in shares[1:]:
        total = add_partials(total, s) if rnd.random() < 0.5 else add_partials(s, total)
    assert total.indices == tuple(range(D_REF))
    assert np.array_equal(total.sums, WHOLE_REF.sums)
    assert np.array_equal(naive_finish(total), naive_finish(WHOLE_REF))


def test_adding_refuses_overlapping_or_foreign_shares():
    a = naive_partial(MAP_REF, SCALE_REF, D_REF, [0, 1])
    with pytest.raises(UsageError, match=r"overlap in azimuths \[1\]"):
        add_partials(a, naive_partial(MAP_REF, SCALE_REF, D_REF, [1, 2]))
    with pytest.raises(UsageError, match="different bakes"):
        add_partials(a, naive_partial(MAP_REF, 0.2, D_REF, [2]))
    with pytest.raises(UsageError, match="different bakes"):
        add_partials(a, naive_partial(MAP_REF[:6], SCALE_REF, D_REF, [2]))


@pytest.mark.parametrize("parts", [1, 2, 3, 7, 50])
def test_mrtool_ao_shares_added_by_the_farm_give_the_local_bake(parts):
    d = synth.synth("noise", 40, seed=3)[:, :33]
    shares = [ao.bake_ao_partial(d, 0.08, 50, c) for c in split_azimuths(50, parts)]
    total = shares[0]
    for s in shares[1:]:
        total = add_partials(total, s)
    for filtered in (True, False):
        assert ao.finish_ao(total, filtered=filtered).tobytes() == \
            ao.bake_ao(d, 0.08, filtered=filtered).tobytes()


def test_shares_survive_dask_serialisation_exactly_and_without_bloat():
    from distributed.protocol import deserialize, serialize

    share = ao.bake_ao_partial(synth.synth("sine", 64, periods=2), 0.1, 50, range(10, 20))
    header, frames = serialize(share)
    back = deserialize(header, frames)
    assert back.indices == share.indices and back.directions == 50 and back.depth_scale == 0.1
    assert back.sums.dtype == share.sums.dtype and np.array_equal(back.sums, share.sums)
    assert sum(memoryview(f).nbytes for f in frames) < share.sums.nbytes + 4096


# --- issue 17's extra outputs from the same split -----------------------------------------------


def test_assign_horizons_by_hand():
    # D = 50: only 0 and 180 degrees are AO azimuths (0 and 25); the six others go to the lighter task
    chunks = split_azimuths(50, 2)
    assert assign_horizons(chunks, [0, None, None, None, 25, None, None, None]) == [[0, 1, 3, 6], [4, 2, 5, 7]]
    # 3 tasks of 16, 17, 17 azimuths (17, 18, 18 sweeps): the short one takes the first free horizon,
    # then ties go to the first task; every task ends at 20 sweeps
    assert assign_horizons(split_azimuths(50, 3), [0] + [None] * 7) == [[0, 1, 2, 5], [3, 6], [4, 7]]
    # D = 48: every horizon is an AO azimuth (6 m) and costs nothing where it is swept
    assert assign_horizons(split_azimuths(48, 4), [6 * m for m in range(8)]) == [[0, 1], [2, 3], [4, 5], [6, 7]]


@given(st.integers(8, 120), st.integers(1, 60), st.sampled_from(["compass", "swept"]))
@settings(max_examples=40, deadline=None)
def test_every_horizon_is_made_by_one_task_the_one_that_sweeps_its_azimuth(directions, parts, mode):
    chunks = split_azimuths(directions, parts)
    sources = ao.horizon_sources((37, 53), directions, mode)
    got = assign_horizons(chunks, sources)
    assert sorted(m for ms in got for m in ms) == list(range(8))
    for i, ms in enumerate(got):
        for m in ms:
            assert sources[m] is None or sources[m] in chunks[i]
    sweeps = [len(c) + 1 + sum(sources[m] is None for m in ms) for c, ms in zip(chunks, got, strict=True)]
    assert max(sweeps) - min(sweeps) <= 2


def _shares(d, scale, directions, parts, mode, bent=True):
    chunks = split_azimuths(directions, parts)
    owners = assign_horizons(chunks, ao.horizon_sources(d.shape, directions, mode))
    return [ao.bake_outputs_partial(d, scale, directions, c, bent_normal=bent, horizons=hz, horizon_azimuths=mode)
            for c, hz in zip(chunks, owners, strict=True)]


@pytest.mark.parametrize("directions, parts, mode", [(50, 1, "compass"), (50, 2, "compass"), (50, 7, "compass"),
                                                     (13, 13, "compass"), (48, 5, "compass"), (50, 3, "swept")])
def test_extra_shares_added_give_the_local_bake(directions, parts, mode):
    d = synth.synth("noise", 40, seed=3)[:, :33]
    want = ao.bake_ao_outputs(d, 0.08, directions=directions, horizon_azimuths=mode)
    got = ao.finish_outputs(*_shares(d, 0.08, directions, parts, mode))
    assert got.ao.tobytes() == want.ao.tobytes()
    assert got.horizons.tobytes() == want.horizons.tobytes() and got.horizon_azimuths == want.horizon_azimuths
    # float32 sums added in another order: equal to rounding, and the very bytes for one share
    err = np.abs(got.bent_normal - want.bent_normal).max()
    assert err <= 3e-7 and (parts > 1 or err == 0.0)


def test_extra_shares_refuse_what_does_not_add_up():
    d = synth.synth("pits", 16, radius=4)
    a, b = _shares(d, 0.1, 50, 2, "compass")
    with pytest.raises(UsageError, match="overlap"):
        ao.add_outputs(a, a)
    with pytest.raises(UsageError, match="horizon"):
        ao.finish_outputs(a)  # misses azimuths and four horizons: refused, never a half map
    with pytest.raises(UsageError, match="horizon indices"):
        ao.bake_outputs_partial(d, 0.1, 50, range(5), horizons=[8])
    with pytest.raises(UsageError, match="at least one AO azimuth"):
        ao.bake_outputs_partial(d, 0.1, 50, [], horizons=[1])
    (plain,) = _shares(d, 0.1, 50, 1, "compass", bent=False)
    with pytest.raises(UsageError, match="different bakes"):
        ao.add_outputs(plain, b)


# --- on a cluster -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2) as (cl, client):
        yield cl, client


def test_reference_shares_reduced_on_the_cluster_are_the_whole(cluster):
    _, client = cluster
    futs = [client.submit(naive_partial, MAP_REF, SCALE_REF, D_REF, c, pure=False)
            for c in split_azimuths(D_REF, 5)]
    total = reduce_tree(client, futs, add_partials).result()
    assert np.array_equal(total.sums, WHOLE_REF.sums)


@pytest.mark.parametrize("kind, size, scale, directions, parts, filtered", [
    ("sine", (48, 64), 0.1, 50, None, True),      # one task per worker thread
    ("pits", (32, 32), 0.2, 13, 7, False),        # odd counts
    ("noise", (40, 40), 0.05, 50, 50, True),      # one azimuth per task
    ("flat", (16, 24), 0.1, 50, 3, True),
])
def test_split_bake_on_the_cluster_is_the_local_bake_bytes(cluster, kind, size, scale, directions,
                                                           parts, filtered):
    _, client = cluster
    d = synth.synth(kind, max(size))[: size[0], : size[1]]
    stats = {}
    got = bake_ao_split(d, scale, directions=directions, filtered=filtered, client=client,
                        parts=parts, stats=stats)
    want = ao.bake_ao(d, scale, directions=directions, filtered=filtered)
    assert got.dtype == np.float32 and got.shape == d.shape
    assert got.tobytes() == want.tobytes()
    assert stats["parts"] == min(parts or 2, directions)
    itemsize = ao.bake_ao_partial(d, scale, directions, [0]).sums.itemsize
    assert stats["share_bytes"] == d.size * itemsize and stats["result_bytes"] == d.size * 4
    if kind == "flat":
        assert got.min() == 1.0


def test_split_bake_spreads_its_tasks_over_the_workers(cluster):
    """Not all on the worker that holds the map (they would run one after another there)."""
    from distributed import get_task_stream

    _, client = cluster
    d = synth.synth("noise", 96, seed=2)
    with get_task_stream(client) as ts:
        got = bake_ao_split(d, 0.1, client=client, parts=4)
    assert got.tobytes() == ao.bake_ao(d, 0.1).tobytes()
    where = {str(r["key"]): r["worker"] for r in ts.data if "-azimuths-" in str(r["key"])}
    assert len(where) == 4 and len(set(where.values())) == 2, where


def test_split_bake_checks_its_inputs_before_sending_anything(cluster):
    _, client = cluster
    d = synth.synth("sine", 16)
    bad = d.copy()
    bad[3, 4] = np.nan
    with pytest.raises(UsageError, match="NaN"):
        bake_ao_split(bad, 0.1, client=client)
    with pytest.raises(UsageError, match="depth scale"):
        bake_ao_split(d, -1, client=client)
    with pytest.raises(UsageError, match="directions"):
        bake_ao_split(d, 0.1, directions=2, client=client)
    with pytest.raises(UsageError, match="AO tasks"):
        bake_ao_split(d, 0.1, client=client, parts=0)
    with pytest.raises(UsageError, match="2-D"):
        bake_ao_split(np.zeros((4, 4, 2)), 0.1, client=client)


def test_split_bake_survives_a_worker_killed_mid_bake(cluster):
    _, client = cluster
    d = synth.synth("noise", 384, seed=11)
    want = ao.bake_ao(d, 0.1, directions=50)
    pids = client.run(os.getpid)
    t, outcome = start_in_thread(lambda: bake_ao_split(d, 0.1, directions=50, client=client, parts=4))
    victim = worker_running(client, lambda key: "-azimuths-" in key)
    assert victim is not None, "no AO task started"
    os.kill(pids[victim], signal.SIGKILL)
    t.join(180)
    assert not t.is_alive() and "error" not in outcome, outcome.get("error")
    assert outcome["result"].tobytes() == want.tobytes()
    client.wait_for_workers(2, timeout=60)
    assert pids[victim] not in set(client.run(os.getpid).values())


@pytest.mark.parametrize("directions, parts, bent, horizons, mode", [
    (50, None, True, True, "compass"), (50, 7, True, False, "compass"), (48, 3, False, True, "compass"),
    (50, 2, True, True, "swept")])
def test_extras_on_the_cluster_are_the_local_bake(cluster, directions, parts, bent, horizons, mode):
    _, client = cluster
    d = synth.synth("bricks", 48)[:, :40]
    want = ao.bake_ao_outputs(d, 0.1, directions=directions, bent_normal=bent, horizons=horizons,
                              horizon_azimuths=mode)
    stats = {}
    got = bake_outputs_split(d, 0.1, directions=directions, bent_normal=bent, horizons=horizons,
                             horizon_azimuths=mode, client=client, parts=parts, stats=stats)
    assert got.ao.tobytes() == want.ao.tobytes()
    assert (got.bent_normal is None) == (not bent) and (got.horizons is None) == (not horizons)
    if bent:
        assert np.abs(got.bent_normal - want.bent_normal).max() <= 3e-7
    if horizons:
        assert got.horizons.tobytes() == want.horizons.tobytes() and got.horizon_azimuths == want.horizon_azimuths
        assert sorted(m for ms in stats["horizons_by_task"] for m in ms) == list(range(8))
    per_texel = 4 + 12 * bent + 4 * 8 * horizons  # AO sums, bent sums, horizon maps
    assert stats["share_bytes"] == d.size * per_texel and stats["parts"] == min(parts or 2, directions)


def test_random_splits_on_the_cluster(cluster):
    _, client = cluster
    rnd = random.Random(5)
    d = synth.synth("bricks", 32)
    want = ao.bake_ao(d, 0.1, directions=24).tobytes()
    for _ in range(2):
        parts = rnd.randint(1, 24)
        assert bake_ao_split(d, 0.1, directions=24, client=client, parts=parts).tobytes() == want


# --- the command line ---------------------------------------------------------------------------


def _mrtool(*args, env=None):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "mrtool", *args], capture_output=True, text=True,
                          timeout=120, env={**os.environ, **(env or {})})


def test_bake_ao_scheduler_writes_the_local_files_bytes(cluster, tmp_path):
    cl, _ = cluster
    src = tmp_path / "d.png"
    r = _mrtool("synth", "bricks", "-o", str(src), "--size", "96")
    assert r.returncode == 0, r.stderr
    r = _mrtool("bake-ao", str(src), "-o", str(tmp_path / "local.png"), "--depth-scale", "0.1",
                env={"MRTOOL_SCHEDULER": ""})
    assert r.returncode == 0, r.stderr
    r = _mrtool("bake-ao", str(src), "-o", str(tmp_path / "farm.png"), "--depth-scale", "0.1",
                "--scheduler", cl.scheduler_address)
    assert r.returncode == 0, r.stderr
    r2 = _mrtool("bake-ao", str(src), "-o", str(tmp_path / "env.png"), "--depth-scale", "0.1",
                 env={"MRTOOL_SCHEDULER": cl.scheduler_address})
    assert r2.returncode == 0, r2.stderr
    local = (tmp_path / "local.png").read_bytes()
    assert (tmp_path / "farm.png").read_bytes() == local == (tmp_path / "env.png").read_bytes()


def test_bake_ao_scheduler_writes_the_extra_outputs_as_a_local_bake(cluster, tmp_path):
    from mrtool import io, maps

    cl, _ = cluster
    src = tmp_path / "d.png"
    assert _mrtool("synth", "pits", "-o", str(src), "--size", "64").returncode == 0
    files = {}
    for where, extra in (("local", {"MRTOOL_SCHEDULER": ""}), ("farm", {"MRTOOL_SCHEDULER": cl.scheduler_address})):
        out = {k: tmp_path / f"{where}_{k}" for k in ("ao.png", "bn.png", "hz.exr", "hz.png", "cv.png")}
        r = _mrtool("bake-ao", str(src), "-o", str(out["ao.png"]), "--depth-scale", "0.1", "--bent-normal",
                    str(out["bn.png"]), "--horizons", str(out["hz.exr"]), "--curvature", str(out["cv.png"]), env=extra)
        assert r.returncode == 0, r.stderr
        r = _mrtool("bake-ao", str(src), "-o", str(tmp_path / f"{where}_2.exr"), "--depth-scale", "0.1",
                    "--horizons", str(out["hz.png"]), env=extra)
        assert r.returncode == 0, r.stderr
        files[where] = out
    for k in ("ao.png", "hz.exr", "cv.png"):
        assert files["farm"][k].read_bytes() == files["local"][k].read_bytes(), k
    for i in (0, 1):
        assert (tmp_path / f"farm_hz.png_{i}.png").exists() is False  # NAME_0: the extension is kept
        assert (tmp_path / f"farm_hz_{i}.png").read_bytes() == (tmp_path / f"local_hz_{i}.png").read_bytes()
    a, b = (io.read_image(files[w]["bn.png"]) for w in ("local", "farm"))
    assert a.metadata == b.metadata
    # 16-bit bent normals: the float32 sums' order can move a value across a rounding boundary
    assert np.abs(a.pixels - b.pixels).max() <= 1.5 / 65535
    assert np.abs(maps.decode_normal(a.pixels) - maps.decode_normal(b.pixels)).max() < 1e-4


def test_bad_scheduler_values_are_one_line_errors(tmp_path):
    src = tmp_path / "d.png"
    assert _mrtool("synth", "sine", "-o", str(src), "--size", "16").returncode == 0
    r = _mrtool("bake-ao", str(src), "-o", str(tmp_path / "a.png"), "--depth-scale", "0.1",
                "--scheduler", "http://head01:8786")
    assert r.returncode == 2 and r.stderr.startswith("mrtool: error: --scheduler 'http://head01:8786'")
    assert "Traceback" not in r.stderr and not (tmp_path / "a.png").exists()
    r = _mrtool("build", str(tmp_path / "no.toml"), env={"MRTOOL_SCHEDULER": "tcp://x:port"})
    assert r.returncode == 2 and "MRTOOL_SCHEDULER 'tcp://x:port'" in r.stderr
    r = _mrtool("bake-ao", str(src), "-o", str(tmp_path / "b.png"), "--depth-scale", "0.1",
                "--scheduler", "127.0.0.1:1", env={"MRTOOL_SCHEDULER_TIMEOUT": "1"})
    assert r.returncode == 1 and "cannot reach a Dask scheduler at tcp://127.0.0.1:1" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "b.png").exists()
