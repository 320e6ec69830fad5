"""Benchmark: `mrtool build` on the example scene (issue 7).

Times (wall and CPU of the child processes) of a clean build with -j1 and -j2, of a no-op rebuild
(target: under 0.5 s) and of a rebuild after one layer weight changed. The "error against a
reference" of a build system is whether it builds the right bytes: every build's outputs are
compared with the -j1 clean build, and the recipe's castle_wall with the same material made by
hand with the individual commands (examples/Makefile, part 2).

Each run works in a fresh temporary copy of examples/ and fixtures/, so nothing in the
repository is touched and every clean build really starts from an empty cache.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import statistics
import sys
import tempfile

from . import timed_command as _timed

#: The issue's target for a no-op rebuild of the example scene.
NOOP_TARGET_S = 0.5


def _repo() -> str:
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if not os.path.isfile(os.path.join(root, "examples", "scene.toml")):
        raise RuntimeError(f"{root}: no examples/scene.toml (run the benchmark from a checkout)")
    return root


def copy_project(dest: str) -> str:
    root = _repo()
    shutil.copytree(os.path.join(root, "fixtures"), os.path.join(dest, "fixtures"))
    os.makedirs(os.path.join(dest, "examples"))
    for name in ("scene.toml", "Makefile"):
        shutil.copy(os.path.join(root, "examples", name), os.path.join(dest, "examples", name))
    return os.path.join(dest, "examples")


def mrtool_command() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "mrtool")
    return [exe] if os.path.exists(exe) else [sys.executable, "-m", "mrtool.cli"]




def _digests(folder: str) -> dict:
    out = {}
    for name in sorted(os.listdir(folder)):
        path = os.path.join(folder, name)
        if os.path.isfile(path) and not name.endswith(".d"):
            with open(path, "rb") as f:
                out[name] = hashlib.sha256(f.read()).hexdigest()
    return out


def run(quick: bool = False) -> str:
    targets = ["castle_wall", "castle_teapot"] if quick else []
    repeats = 3 if quick else 7
    mr = mrtool_command()
    rows = []
    checks = []
    with tempfile.TemporaryDirectory(prefix="mrtool-bench-pipeline-") as tmp:
        # one numba compile for everyone, so that clean builds time the work, not the compiler
        env = {"MRTOOL_CACHE_DIR": os.path.join(tmp, "user-cache")}
        warm = copy_project(os.path.join(tmp, "warm"))
        _timed(mr + ["build", "scene.toml", *targets, "-q"], warm, env)

        results = {}
        for jobs in (1, 2):
            proj = copy_project(os.path.join(tmp, f"j{jobs}"))
            wall, cpu = _timed(mr + ["build", "scene.toml", *targets, "-q", "-j", str(jobs)], proj,
                             env)
            rows.append((f"clean build, -j{jobs}", wall, cpu))
            results[jobs] = (proj, _digests(os.path.join(proj, "out")))
        proj, ref = results[1]
        checks.append(("-j2 clean build = -j1 clean build", results[2][1] == ref))

        noop = [_timed(mr + ["build", "scene.toml", *targets, "-q"], proj, env)
                for _ in range(repeats)]
        wall = statistics.median(w for w, _ in noop)
        cpu = statistics.median(c for _, c in noop)
        rows.append((f"no-op rebuild (median of {repeats})", wall, cpu))
        checks.append(("no-op rebuild leaves the outputs as they were",
                       _digests(os.path.join(proj, "out")) == ref))

        recipe = os.path.join(proj, "scene.toml")
        with open(recipe) as f:
            text = f.read()
        with open(recipe, "w") as f:
            f.write(text.replace('{ source = "gravel", wn = 0.3, wd = 0.3, tile = 4 },\n]',
                                 '{ source = "gravel", wn = 0.3, wd = 0.5, tile = 4 },\n]', 1))
        wall, cpu = _timed(mr + ["build", "scene.toml", *targets, "-q"], proj, env)
        rows.append(("rebuild after one layer weight changed", wall, cpu))
        with open(recipe, "w") as f:
            f.write(text)
        wall, cpu = _timed(mr + ["build", "scene.toml", *targets, "-q"], proj, env)
        rows.append(("...and changed back (all from the cache)", wall, cpu))
        checks.append(("changed back: outputs equal the clean build's",
                       _digests(os.path.join(proj, "out")) == ref))

        if shutil.which("make"):
            hand = results[2][0]
            _timed(["make", "hand", f"MRTOOL={' '.join(mr)}"], hand, env)
            same = _digests(os.path.join(hand, "hand")).get("castle_wall.png") == \
                ref.get("castle_wall.png")
            checks.append(("castle_wall.png made by hand (examples/Makefile) = recipe's", same))
        n_out = len(ref)

    noop_wall, noop_cpu = [(w, c) for label, w, c in rows if label.startswith("no-op")][0]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cores = os.cpu_count() or 1
    lines = [
        "## Pipeline: `mrtool build examples/scene.toml`",
        "",
        f"The example scene ({'castle_wall and its preview' if quick else 'every target'}: "
        f"{n_out} outputs, 256x256 fixtures) in a fresh copy; wall and CPU time of the `mrtool` "
        f"process (CPU summed over its workers); numba's kernels compiled beforehand. "
        f"Target for the no-op rebuild: under {NOOP_TARGET_S} s: "
        f"{'met' if noop_wall < NOOP_TARGET_S else 'NOT met'} in wall time ({noop_wall:.2f} s), "
        f"{'met' if noop_cpu < NOOP_TARGET_S else 'NOT met'} in CPU time ({noop_cpu:.2f} s); "
        f"load average {load:.1f} on {cores} cores when it finished (wall times on a busy "
        f"machine overstate the cost).",
        "",
        "| build | wall s | CPU s |",
        "| --- | ---: | ---: |",
    ]
    lines += [f"| {label} | {wall:.2f} | {cpu:.2f} |" for label, wall, cpu in rows]
    lines += ["", "| check (bytes of every output) | result |", "| --- | --- |"]
    lines += [f"| {label} | {'identical' if ok else 'DIFFERENT'} |" for label, ok in checks]
    return "\n".join(lines) + "\n"
