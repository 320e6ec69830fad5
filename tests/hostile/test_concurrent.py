"""Item 5: concurrent builds of one recipe (forced or not, -j or not) all succeed with correct
outputs: cache entries are published atomically and never removed while another build reads them.

The steps are the pipeline tests' fakes (tests/pipeline_fakes.py): milliseconds each, same graph.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from tests.test_pipeline import OUTS, ROOT, make_scene

DRIVER = textwrap.dedent("""
    import sys
    sys.path[:0] = [{root!r}]
    from tests import pipeline_fakes
    pipeline_fakes.install()
    from mrtool.errors import MrtoolError
    from mrtool.tasks.build import build
    try:
        r = build(sys.argv[1], jobs=int(sys.argv[2]), force=sys.argv[3] == "force", verbosity=0)
    except MrtoolError as exc:
        print("error:", exc)
        sys.exit(exc.exit_code)
""")


def _run_together(driver, recipe, n, jobs, force, env):
    procs = [subprocess.Popen([sys.executable, str(driver), str(recipe), str(jobs), force],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for _ in range(n)]
    return [(p.wait(timeout=60), p.stdout.read()) for p in procs]


@pytest.mark.parametrize("jobs,force", [(1, "force"), (2, "force"), (2, "noforce")])
def test_concurrent_builds_of_one_recipe_all_succeed(tmp_path, jobs, force):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER.format(root=str(ROOT)))
    env = {**os.environ, "MRTOOL_FAKE_SLEEP": "0.01"}
    recipe = make_scene(tmp_path / "proj")
    clean = make_scene(tmp_path / "clean")
    assert subprocess.run([sys.executable, str(driver), str(clean), "1", "noforce"], env=env,
                          capture_output=True, timeout=60).returncode == 0
    for _round in range(3):   # three rounds of three builds: the race showed within one or two
        results = _run_together(driver, recipe, 3, jobs, force, env)
        for rc, out in results:
            assert rc == 0, out
        for o in OUTS:
            assert (tmp_path / "proj" / o).read_bytes() == (tmp_path / "clean" / o).read_bytes()
    cache = tmp_path / "proj" / ".mrtool-cache"
    assert os.listdir(cache / "tmp") == []        # no half-published or trashed entry left


def test_forced_builds_at_once_through_the_console_script(tmp_path):
    """The issue's report, as typed: `mrtool build --force` of one recipe, three at once."""
    from tests.conftest import mrtool_executable

    from .helpers import TINY

    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "scene.toml").write_text(TINY.format(extra="") + '\n[materials.n]\nao = "none"\n'
                                     'layers = [ { source = "s", tile = 2 } ]\n')
    exe = mrtool_executable()
    assert subprocess.run(exe + ["build", "scene.toml"], cwd=proj).returncode == 0
    first = {n: (proj / "out" / n).read_bytes() for n in ("m.png", "n.png")}
    procs = [subprocess.Popen(exe + ["build", "scene.toml", "--force", "-q", "-j", str(j)],
                              cwd=proj, stderr=subprocess.PIPE, text=True) for j in (1, 2, 1)]
    for p in procs:
        err = p.communicate(timeout=60)[1]
        assert p.returncode == 0, err
        assert err == ""
    assert {n: (proj / "out" / n).read_bytes() for n in first} == first
