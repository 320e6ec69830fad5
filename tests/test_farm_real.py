"""Real image steps on a Dask cluster (issue 8): the files are the local build's bytes.

The first test drives the real synth and bake_ao steps through the DaskExecutor and the inline
executor directly (each product's cache entry compared byte for byte). The second builds a small
real recipe (synth sources, normals, AO, pack, combine, issue 17's extra maps) on the cluster and locally; it needs the
derive and combine steps (issues 4 and 6), like tests/test_pipeline_real.py.
"""

import os

import pytest

from mrtool.farm.executor import DaskExecutor, executor_for
from mrtool.pipeline.cache import Cache
from mrtool.pipeline.executor import InlineExecutor, Job
from mrtool.tasks.build import build
from tests.farm_helpers import local_cluster

pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module")
def cluster():
    with local_cluster(2) as (cl, client):
        yield cl, client


def _chain(cache_root):
    """synth (pits) -> bake_ao, as the engine would submit them (keys are arbitrary here)."""
    synth = Job(key="5" * 64, name="pits.synth", kind="synth",
                params={"kind": "pits", "size": 48, "seed": 0, "bits": "float"}, inputs={},
                outputs=("depth.exr",), cache_root=cache_root)
    depth = os.path.join(Cache(cache_root).entry(synth.key), "depth.exr")
    bake = Job(key="a" * 64, name="pits.ao", kind="bake_ao",
               params={"depth_scale": 0.1, "directions": 50, "filtered": True, "height": False,
                       "bits": "float"},
               inputs={"depth": depth}, outputs=("ao.exr",), cache_root=cache_root)
    return [synth, bake]


def _run(executor, jobs):
    results = []
    with executor:
        for job in jobs:        # one at a time: the second reads the first's entry
            executor.submit(job)
            results += executor.wait()
    return results


def test_real_steps_on_the_cluster_write_the_inline_bytes(tmp_path, cluster):
    _, client = cluster
    caches = {}
    for name, make in (("inline", lambda: InlineExecutor(1)),
                       ("dask", lambda: DaskExecutor(client=client))):
        root = str(tmp_path / name)
        Cache(root).ensure()
        results = _run(make(), _chain(root))
        assert [r.ok for r in results] == [True, True], [r.error for r in results]
        caches[name] = Cache(root)
    for job in _chain("x"):
        for out in job.outputs:
            a = open(caches["inline"].file(job.key, out), "rb").read()
            b = open(caches["dask"].file(job.key, out), "rb").read()
            assert a == b and len(a) > 500, (job.name, out)   # a real EXR, not an empty file
    # and the dask run really ran elsewhere: its entries were committed by worker processes
    import json

    man = json.load(open(os.path.join(caches["dask"].entry("a" * 64), "manifest.json")))
    assert man["name"] == "pits.ao" and man["files"]["ao.exr"]["size"] > 500


RECIPE = """
[sources.pits]
synth = "pits"
size = 64
[sources.bumps]
synth = "noise"
size = 64

[materials.plain]
depth_scale = 0.1
layers = [ { source = "pits" } ]
bent_normal = "out/plain_bent.png"
horizons = "out/plain_hz.png"

[materials.dotted]
depth_scale = 0.1
layers = [ { source = "pits" }, { source = "bumps", wn = 0.3, wd = 0.3, tile = 2 } ]
horizons = "out/dotted_hz.exr"
curvature = "out/dotted_curv.png"
"""


def _outputs(folder):
    out = folder / "out"
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


def test_a_real_recipe_on_the_cluster_is_the_local_build_and_hits_its_cache(tmp_path, cluster):
    _, client = cluster
    for name in ("local", "farm"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "scene.toml").write_text(RECIPE)
    build(str(tmp_path / "local" / "scene.toml"), verbosity=0)
    first = build(str(tmp_path / "farm" / "scene.toml"), verbosity=0, executor=executor_for(client))
    # issue 17's extras too: plain's from its AO sweep (bake_ao), dotted's from its relief (bake_extras)
    assert first["built"] and sorted(first["written"]) == [
        "out/dotted.png", "out/dotted_curv.png", "out/dotted_hz.exr", "out/plain.png", "out/plain_bent.png",
        "out/plain_hz_0.png", "out/plain_hz_1.png"]
    assert _outputs(tmp_path / "farm") == _outputs(tmp_path / "local")
    second = build(str(tmp_path / "farm" / "scene.toml"), verbosity=0, executor=executor_for(client))
    assert second["nothing_to_do"] and second["built"] == []
