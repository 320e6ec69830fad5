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


#: Materials in the Makefile-against-build comparison (issue 14); --quick uses fewer.
MANY_MATERIALS = 200
MANY_SIZE = 64
_MANY_KINDS = ("noise", "bricks", "weave", "pits")


def _many_scene(folder: str, n: int, mr: list[str]) -> None:
    """``n`` materials, each one 64x64 synthetic map: a recipe, and a Makefile with one rule per
    map (synth, normals, bake-ao, pack: the steps a build runs for such a material)."""
    os.makedirs(folder, exist_ok=True)
    recipe = ["[build]", 'out = "out"', ""]
    rules = [f"MRTOOL := {' '.join(mr)}", "S := 0.05", "",
             "all: " + " ".join(f"m/r{i}.png" for i in range(n)), "", "m:", "\tmkdir -p m", ""]
    for i in range(n):
        kind = _MANY_KINDS[i % len(_MANY_KINDS)]
        recipe += [f"[sources.s{i}]", f'synth = "{kind}"', f"size = {MANY_SIZE}", f"seed = {i}", "",
                   f"[materials.m{i}]", "depth_scale = 0.05", f'layers = [ {{ source = "s{i}" }} ]', ""]
        rules += [
            f"m/d{i}.png: | m", f"\t$(MRTOOL) synth {kind} --seed {i} --size {MANY_SIZE} -o $@",
            f"m/n{i}.png: m/d{i}.png", "\t$(MRTOOL) normals $< -o $@ --depth-scale $(S)",
            f"m/a{i}.png: m/d{i}.png", "\t$(MRTOOL) bake-ao $< -o $@ --depth-scale $(S)",
            f"m/r{i}.png: m/n{i}.png m/d{i}.png m/a{i}.png",
            f"\t$(MRTOOL) pack --normal m/n{i}.png --depth m/d{i}.png --ao m/a{i}.png --depth-scale $(S) -o $@",
            "",
        ]
    with open(os.path.join(folder, "scene.toml"), "w") as f:
        f.write("\n".join(recipe))
    with open(os.path.join(folder, "Makefile"), "w") as f:
        f.write("\n".join(rules) + "\n")


def _rule_startup(folder: str, env: dict, mr: list[str]) -> dict:
    """CPU of each kind of rule on its real (64x64) input and of the same command on a 1x1 map (its
    start-up: the same imports and kernels, next to no work), median of 3: {rule: (map, 1x1)}."""
    tiny = os.path.join(folder, "tiny")
    os.makedirs(tiny, exist_ok=True)
    _timed(mr + ["synth", "noise", "--size", "1", "-o", "t_d.png"], tiny, env)
    _timed(mr + ["normals", "t_d.png", "-o", "t_n.png", "--depth-scale", "0.05"], tiny, env)
    _timed(mr + ["bake-ao", "t_d.png", "-o", "t_a.png", "--depth-scale", "0.05"], tiny, env)
    out = {}
    for rule, real, small in (
        ("synth", ["synth", "noise", "--size", str(MANY_SIZE), "-o", "x_d.png"],
         ["synth", "noise", "--size", "1", "-o", "x1_d.png"]),
        ("normals", ["normals", "../m/d0.png", "-o", "x_n.png", "--depth-scale", "0.05"],
         ["normals", "t_d.png", "-o", "x1_n.png", "--depth-scale", "0.05"]),
        ("bake-ao", ["bake-ao", "../m/d0.png", "-o", "x_a.png", "--depth-scale", "0.05"],
         ["bake-ao", "t_d.png", "-o", "x1_a.png", "--depth-scale", "0.05"]),
        ("pack", ["pack", "--normal", "../m/n0.png", "--depth", "../m/d0.png", "--ao", "../m/a0.png",
                  "--depth-scale", "0.05", "-o", "x_r.png"],
         ["pack", "--normal", "t_n.png", "--depth", "t_d.png", "--ao", "t_a.png", "--depth-scale", "0.05",
          "-o", "x1_r.png"]),
    ):
        out[rule] = (statistics.median(_timed(mr + real, tiny, env)[1] for _ in range(3)),
                     statistics.median(_timed(mr + small, tiny, env)[1] for _ in range(3)))
    return out


def many_materials(n: int, env: dict, tmp: str) -> tuple[list, dict]:
    """[(label, wall, cpu)] of ``make -j2`` (one process per map) and ``mrtool build -j2`` on ``n``
    materials, and each rule's CPU on its map and on a 1x1 map (its start-up)."""
    mr = mrtool_command()
    rows = []
    for label, args, name in (("make -j2, one rule per map", ["make", "-s", "-j2"], "make"),
                              ("mrtool build -j2", mr + ["build", "scene.toml", "-q", "-j", "2"], "build")):
        folder = os.path.join(tmp, f"many-{name}")
        _many_scene(folder, n, mr)
        wall, cpu = _timed(args, folder, env)
        rows.append((label, wall, cpu))
        if name == "make":
            rules = _rule_startup(folder, env, mr)
            # the same normals, bake-ao and pack steps as three batch commands (mrtool.batch)
            os.makedirs(os.path.join(folder, "b"))
            depths = [f"m/d{i}.png" for i in range(n)]
            pack = mr + ["pack", "--depth-scale", "0.05", "-o", "b/{stem}_r.png"]
            for i in range(n):
                pack += ["--normal", f"b/d{i}_n.png", "--depth", f"m/d{i}.png", "--ao", f"b/d{i}_a.png"]
            wall = cpu = 0.0
            for args in (mr + ["normals", *depths, "-o", "b/{stem}_n.png", "--depth-scale", "0.05"],
                         mr + ["bake-ao", *depths, "-o", "b/{stem}_a.png", "--depth-scale", "0.05"], pack):
                w, c = _timed(args, folder, env)
                wall, cpu = wall + w, cpu + c
            rows.append(("normals, bake-ao, pack as 3 batch commands (synth outputs from the make run)",
                         wall, cpu))
    return rows, rules


def _many_section(n: int, rows: list, rules: dict) -> list[str]:
    lines = [
        "",
        f"### {n} materials: a Makefile with one rule per map against `mrtool build`",
        "",
        f"{n} materials, each one {MANY_SIZE}x{MANY_SIZE} synthetic map (noise, bricks, weave, pits by turns, "
        "seed = its number) made into a relief texture: a Makefile with one rule per map (synth, normals, "
        f"bake-ao, pack: {4 * n} processes) run with `make -j2`, and a recipe of the same materials built with "
        "`mrtool build -j2` (its own worker processes; the outputs differ in their metadata, not their "
        "work). Wall and CPU of the whole run, kernels compiled beforehand. The batch row runs three of the "
        "four steps (not synth) as one command each over all maps (`-o '{stem}_ao.png'` and the like).",
        "",
        "| run | wall s | CPU s | CPU s per material |",
        "| --- | ---: | ---: | ---: |",
    ]
    lines += [f"| {label} | {wall:.1f} | {cpu:.1f} | {cpu / n:.3f} |" for label, wall, cpu in rows]
    lines += ["", "Each rule's CPU on its 64x64 map and on a 1x1 map (the same process with next to no work: "
              "its start-up), median of 3:", "",
              "| rule | CPU s on 64x64 | CPU s on 1x1 (start-up) | start-up share |",
              "| --- | ---: | ---: | ---: |"]
    total = sum(r[0] for r in rules.values())
    fixed = sum(r[1] for r in rules.values())
    for rule, (real, small) in rules.items():
        lines.append(f"| {rule} | {real:.3f} | {small:.3f} | {100 * min(1.0, small / real):.0f} % |")
    lines.append(f"| all four | {total:.3f} | {fixed:.3f} | {100 * min(1.0, fixed / total):.0f} % |")
    return lines



def run(quick: bool = False) -> str:
    targets = ["castle_wall", "castle_teapot"] if quick else []
    repeats = 3 if quick else 7
    mr = mrtool_command()
    rows = []
    checks = []
    with tempfile.TemporaryDirectory(prefix="mrtool-bench-pipeline-") as tmp:
        # one untimed build first (file cache warm), so that clean builds time the work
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
        n_many = 12 if quick else MANY_MATERIALS
        many_rows, rules = many_materials(n_many, env, tmp)

    noop_wall, noop_cpu = [(w, c) for label, w, c in rows if label.startswith("no-op")][0]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cores = os.cpu_count() or 1
    lines = [
        "## Pipeline: `mrtool build examples/scene.toml`",
        "",
        f"The example scene ({'castle_wall and its preview' if quick else 'every target'}: "
        f"{n_out} outputs, 256x256 fixtures) in a fresh copy; wall and CPU time of the `mrtool` "
        f"process (CPU summed over its workers), after one untimed build. "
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
    lines += _many_section(n_many, many_rows, rules)
    return "\n".join(lines) + "\n"
