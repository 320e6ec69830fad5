"""Start-up: what each command costs as a whole process on a tiny input (issue 14).

A Makefile pipeline runs one process per rule, so the fixed cost of a command (the interpreter,
imports, loading the compiled kernels) is paid per map. This benchmark runs every command on tiny
inputs in fresh processes and reports the median wall and CPU (user + sys, the steady figure on a
shared machine) of ``repeats`` runs, and what the command imported: the heavy modules and how many
numba kernels it loaded (none since issue 14's C kernels; a numba-era before checkout loads them from
numba's cache, warmed before the timed runs). The first run of each command, with an empty cache
folder, is reported too (what the first use after an install costs).

``MRTOOL_BENCH_BEFORE=DIR`` (a checkout of an earlier revision, e.g. made with ``git archive`` or
``git worktree add``) adds a before | after table measured in the same run, the two interleaved run
by run; the before checkout runs with ``PYTHONPATH=DIR`` and its own virtual environment's
interpreter when it has one (``DIR/.venv``, made with ``make -C DIR venv``: an earlier revision may
need packages this one dropped, numba before issue 14's C kernels), else this interpreter; through
its own ``mrtool._entry`` when it has one (as the console script does), else ``python -m mrtool.cli``.

Both checkouts get their bytecode compiled first (``python -m compileall``), as ``pip install``
does for an installed package: where ``PYTHONDONTWRITEBYTECODE`` is set (this machine sets it), an
editable checkout would otherwise compile every mrtool module in every process, 0.03-0.04 s of CPU
per command that no user pays.

``mrtool --help`` and ``mrtool --version`` must not import numpy, numba or OpenImageIO
(tests/test_startup.py uses :func:`heavy_modules_loaded`).
"""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile

from . import timed_command

HEAVY = ("numpy", "numba", "OpenImageIO", "scipy", "OpenEXR", "trimesh")
_PROBE = (
    "import sys, runpy; sys.argv = ['mrtool'] + sys.argv[1:]\n"
    "try:\n    runpy.run_module('mrtool.cli', run_name='__main__')\n"
    "except SystemExit:\n    pass\n"
    f"print('HEAVY=' + ','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    "n = 0\n"
    "nb = sys.modules.get('numba')\n"
    "if nb is not None:\n"
    "    from numba.core.registry import CPUDispatcher\n"
    "    for name, mod in list(sys.modules.items()):\n"
    "        if name.startswith('mrtool'):\n"
    "            for v in list(vars(mod).values()):\n"
    "                if isinstance(v, CPUDispatcher) and v.overloads:\n"
    "                    n += len(v.overloads)\n"
    "print(f'KERNELS={n}')\n"
)

#: The fixed costs a command cannot go below: (key, code, extra environment) run as ``python -c``.
FLOORS = (
    ("_bare", "pass", {}),
    ("_click", "import click", {}),
    ("_oiio_only", "import OpenImageIO", {}),
    ("_numpy", "import numpy", {}),
    ("_numpy1", "import numpy", {"OPENBLAS_NUM_THREADS": "1"}),
    ("_oiio", "import numpy, OpenImageIO", {}),
    ("_floor1", "import numpy, OpenImageIO, click", {"OPENBLAS_NUM_THREADS": "1"}),
)
_FLOOR_WORDS = {"_numpy1": "with OPENBLAS_NUM_THREADS=1 (what the CLI sets)",
                "_floor1": "with OPENBLAS_NUM_THREADS=1"}

#: The issue's targets (CPU seconds of the whole process, warm kernel cache).
TARGETS_CPU_S = {
    "bake-ao 64": 0.35,
    "preview 64x64 of 256": 0.45,
    "combine two 256": 0.3,
    "derive 512": 0.3,
    "info 64": 0.15,
    "preview 512 teapot": 0.5,
}
#: The issue's target for the first bake-ao after an install (empty kernel cache).
FIRST_BAKE_TARGET_S = 2.0


def _probe(args: list[str], cwd: str | None = None, env: dict | None = None,
           python: str | None = None) -> tuple[list[str], int]:
    env = dict(env or {})
    if "MRTOOL_CACHE_DIR" in env:  # as timed_command does
        env.setdefault("NUMBA_CACHE_DIR", os.path.join(env["MRTOOL_CACHE_DIR"], "numba"))
    out = subprocess.run([python or sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, check=True,
                         cwd=cwd, env={**os.environ, **env}).stdout
    heavy = [ln for ln in out.splitlines() if ln.startswith("HEAVY=")][-1][len("HEAVY="):]
    kernels = int([ln for ln in out.splitlines() if ln.startswith("KERNELS=")][-1][len("KERNELS="):])
    return [m for m in heavy.split(",") if m], kernels


def heavy_modules_loaded(args: list[str]) -> list[str]:
    """Which heavy modules a fresh interpreter has imported after running ``mrtool ARGS``."""
    return _probe(args)[0]


def _compile_bytecode(checkout: str, python: str | None = None) -> None:
    """Compile ``checkout``'s mrtool package to ``__pycache__`` (what an install does)."""
    subprocess.run([python or sys.executable, "-m", "compileall", "-q", os.path.join(checkout, "mrtool")],
                   check=True, capture_output=True)


def before_python(before: str) -> str:
    """The interpreter for the before checkout: its own ``.venv``'s when it has one (its
    dependencies, which may differ from this one's), else this one."""
    own = os.path.join(before, ".venv", "bin", "python")
    return own if os.path.exists(own) else sys.executable


def _before_command(before: str) -> list[str]:
    """How to run the before checkout: through its console-script entry when it has one."""
    python = before_python(before)
    if os.path.exists(os.path.join(before, "mrtool", "_entry.py")):
        return [python, "-c", "import sys; sys.argv[0] = 'mrtool'; from mrtool._entry import main; main()"]
    return [python, "-m", "mrtool.cli"]


def _mrtool() -> list[str]:
    exe = os.path.join(os.path.dirname(sys.executable), "mrtool")
    return [exe] if os.path.exists(exe) else [sys.executable, "-m", "mrtool.cli"]


#: (label, arguments): every command on tiny inputs made by :func:`_inputs`. Labels name the issue's
#: rows where there is one.
COMMANDS = [
    ("--help", ["--help"]),
    ("info 64", ["info", "d64.png"]),
    ("synth 64", ["synth", "noise", "-o", "s64.png", "--size", "64"]),
    ("bake-ao 64", ["bake-ao", "d64.png", "-o", "ao64.png", "--depth-scale", "0.05"]),
    ("rescale-ao 64", ["rescale-ao", "ao64.png", "-o", "ao64r.png", "--scale", "2"]),
    ("normals 64", ["normals", "d64.png", "-o", "n64.png", "--depth-scale", "0.05"]),
    ("integrate 64", ["integrate", "n64.png", "-o", "i64.png"]),
    ("derive 512", ["derive", "photo512.png", "--depth", "dd512.png", "--normal", "dn512.png"]),
    ("pack 64 (--ao FILE)", ["pack", "--normal", "n64.png", "--depth", "d64.png", "--ao", "ao64.png",
                             "--depth-scale", "0.05", "-o", "p64.png"]),
    ("pack 64 --bake-ao", ["pack", "--normal", "n64.png", "--depth", "d64.png", "--bake-ao",
                           "--depth-scale", "0.05", "-o", "pb64.png"]),
    ("unpack 64", ["unpack", "p64.png", "--normal", "un64.png", "--depth", "ud64.png", "--ao", "ua64.png"]),
    ("combine two 256", ["combine", "r256a.png", "r256b.png:wn=0.5,wd=0.5,tile=2", "-o", "c256.png"]),
    ("preview 64x64 of 256", ["preview", "r256a.png", "-o", "pv.png", "--size", "64x64"]),
    ("preview 64x64 of 256, --no-ao --no-shadows", ["preview", "r256a.png", "-o", "pvn.png", "--size", "64x64",
                                                    "--no-ao", "--no-shadows"]),
    ("preview 512 teapot", ["preview", "r256a.png", "-o", "pvt.png", "--mesh", "teapot"]),
]


def _inputs(mr: list[str], folder: str, env: dict) -> None:
    """The tiny inputs, made with mrtool itself (the runs also fill the kernel cache)."""
    steps = [
        ["synth", "noise", "-o", "d64.png", "--size", "64"],
        ["synth", "bricks", "-o", "d256a.png", "--size", "256"],
        ["synth", "weave", "-o", "d256b.png", "--size", "256"],
        ["normals", "d256a.png", "-o", "n256a.png", "--depth-scale", "0.05"],
        ["normals", "d256b.png", "-o", "n256b.png", "--depth-scale", "0.05"],
        ["pack", "--normal", "n256a.png", "--depth", "d256a.png", "--depth-scale", "0.05", "-o", "r256a.png"],
        ["pack", "--normal", "n256b.png", "--depth", "d256b.png", "--depth-scale", "0.05", "-o", "r256b.png"],
    ]
    for args in steps:
        timed_command(mr + args, folder, env)
    _photo(os.path.join(folder, "photo512.png"))


def _photo(path: str) -> None:
    """A 512x512 8-bit colour photo stand-in (noise in each of R, G, B) that records no mrtool:kind:
    derive refuses a file that records another kind, as a synth map does."""
    import numpy as np

    from mrtool import io, synth

    rgb = np.stack([synth.synth("noise", 512, seed=seed) for seed in (0, 1, 2)], axis=-1)
    io.write_image(path, rgb, bits="8")


def _variant_setup(name, mr, tmp, extra_env):
    env = {"MRTOOL_CACHE_DIR": os.path.join(tmp, name, "cache"), **extra_env}
    work = os.path.join(tmp, name, "work")
    os.makedirs(work)
    # first runs: the commands that read only what synth makes, against an empty kernel cache
    timed_command(mr + ["synth", "noise", "-o", "d64.png", "--size", "64"], work, env)
    first = {}
    for label, args in COMMANDS:
        if label in ("bake-ao 64", "info 64", "--help"):
            first[label] = timed_command(mr + args, work, env)
    shutil.rmtree(env["MRTOOL_CACHE_DIR"], ignore_errors=True)
    _inputs(mr, work, env)
    return env, work, first


def measure(repeats: int = 10, before: str | None = None) -> dict:
    """{"after": results, "before": results or None}; results: {label: {"wall", "cpu" (medians),
    "first_wall", "first_cpu" (empty cache), "heavy", "kernels"}} plus {"_bare": (wall, cpu) of
    ``python -c pass`` and the other FLOORS: of importing those}.

    ``before``: a checkout of an earlier revision, measured in the same run (runs interleaved, so
    both see the same machine load) with ``PYTHONPATH=before`` and :func:`before_python`.
    """
    import mrtool

    _compile_bytecode(os.path.dirname(os.path.dirname(os.path.abspath(mrtool.__file__))))
    variants = {"after": (_mrtool(), {})}
    if before:
        _compile_bytecode(before, before_python(before))
        variants["before"] = (_before_command(before), {"PYTHONPATH": os.path.abspath(before)})
    out: dict = {name: {} for name in variants}
    with tempfile.TemporaryDirectory(prefix="mrtool-bench-startup-") as tmp:
        state = {name: _variant_setup(name, mr, tmp, extra) for name, (mr, extra) in variants.items()}
        for label, args in COMMANDS:
            runs = {name: [] for name in variants}
            for name, (mr, _extra) in variants.items():
                env, work, first = state[name]
                if label not in first:
                    first[label] = timed_command(mr + args, work, env)
            for _ in range(repeats):
                for name, (mr, _extra) in variants.items():
                    env, work, _first = state[name]
                    runs[name].append(timed_command(mr + args, work, env))
            for name in variants:
                env, work, first = state[name]
                heavy, kernels = _probe(args, cwd=work, env=env,
                                        python=before_python(before) if name == "before" else None)
                out[name][label] = {"wall": statistics.median(r[0] for r in runs[name]),
                                    "cpu": statistics.median(r[1] for r in runs[name]),
                                    "first_wall": first[label][0], "first_cpu": first[label][1],
                                    "heavy": heavy, "kernels": kernels}
        env, work, _first = state["after"]
        for key, code, extra in FLOORS:
            runs = [timed_command([sys.executable, "-c", code], work, {**env, **extra}) for _ in range(repeats)]
            out["after"][key] = (statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs))
    out.setdefault("before", None)
    return out


def table(results: dict, before: dict | None = None) -> list[str]:
    """Markdown rows; with ``before`` (an earlier :func:`measure`), before | after columns."""
    if before is None:
        lines = ["| command | wall s | CPU s | target CPU s | first run (empty cache) wall s | heavy imports | kernels loaded |",
                 "| --- | ---: | ---: | ---: | ---: | --- | ---: |"]
    else:
        lines = ["| command | before wall s | before CPU s | after wall s | after CPU s | target CPU s | heavy imports after | kernels before / after |",
                 "| --- | ---: | ---: | ---: | ---: | ---: | --- | ---: |"]
    for label, r in results.items():
        if label.startswith("_"):
            continue
        target = TARGETS_CPU_S.get(label)
        t = f"{target:.2f}" if target is not None else ""
        heavy = ", ".join(r["heavy"]) or "none"
        if before is None:
            lines.append(f"| `{label}` | {r['wall']:.3f} | {r['cpu']:.3f} | {t} | {r['first_wall']:.2f} | {heavy} | {r['kernels']} |")
        else:
            b = before.get(label)
            bw, bc, bk = (f"{b['wall']:.3f}", f"{b['cpu']:.3f}", b["kernels"]) if b else ("", "", "")
            lines.append(f"| `{label}` | {bw} | {bc} | {r['wall']:.3f} | {r['cpu']:.3f} | {t} | {heavy} | {bk} / {r['kernels']} |")
    return lines


def _describe(checkout: str) -> str:
    try:
        rev = subprocess.run(["git", "-C", checkout, "log", "-1", "--format=%h %s"], capture_output=True,
                             text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return f"the checkout {checkout}"
    return f"`{rev}`"


def run(quick: bool = False) -> str:
    repeats = 3 if quick else 10
    before = os.environ.get("MRTOOL_BENCH_BEFORE") or None
    both = measure(repeats, before)
    res = both["after"]
    fixed = ", ".join(f"`python -c '{code}'`{' ' + _FLOOR_WORDS[key] if key in _FLOOR_WORDS else ''} "
                      f"{res[key][0]:.3f} s wall / {res[key][1]:.3f} s CPU" for key, code, _extra in FLOORS)
    first = res["bake-ao 64"]["first_wall"]
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    lines = [
        "## Start-up",
        "",
        f"Every command as a whole process on a tiny input (64x64 maps, a 512x512 photo, 256x256 relief "
        f"textures): median of {repeats} runs, wall and CPU (user + sys of the process and its children; "
        "the figure to compare on a shared machine). The kernels are C extensions compiled at install "
        "(mrtool/_native/), so there is no kernel cache to warm: `first run` is the command's first run "
        "with an empty mrtool cache folder (bake-ao and info run first of all, so their figure is a first "
        f"use after an install). `heavy imports`: which of {', '.join(HEAVY)} the command imported; "
        "`kernels loaded`: numba compiled functions it loaded from numba's cache or compiled (only a "
        f"numba-era before checkout has any). For scale: {fixed}. Load average when it finished: "
        f"{load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f} (1, 5, 15 min) on {os.cpu_count() or 1} cores.",
        "",
        *table(res),
        "",
    ]
    if both["before"]:
        b = both["before"]
        lines += [
            f"Before and after, in the same run (runs interleaved): before = {_describe(before)}.",
            "",
            *table(res, b),
            "",
            f"First `bake-ao` after an install (empty kernel cache): before {b['bake-ao 64']['first_wall']:.2f} s "
            f"wall, {b['bake-ao 64']['first_cpu']:.2f} s CPU; after {first:.2f} s wall, "
            f"{res['bake-ao 64']['first_cpu']:.2f} s CPU.",
            "",
        ]
    lines += [
        f"First `bake-ao` after an install: {first:.2f} s wall, {res['bake-ao 64']['first_cpu']:.2f} s CPU "
        f"(target {FIRST_BAKE_TARGET_S:g} s or compile at install; the C kernels compile at install).",
    ]
    return "\n".join(lines) + "\n"
