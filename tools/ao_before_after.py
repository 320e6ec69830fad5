"""AO bake time, before and after a change, measured in the same run (issue 14's before/after table).

    git archive COMMIT | tar -x -C /tmp/mrtool-before      # the earlier source tree
    python tools/ao_before_after.py /tmp/mrtool-before [--sizes 256 1024 4096] [--reps 3]

Both trees run from this interpreter (its virtual environment): the earlier one with PYTHONPATH
pointing at it, so its own ``mrtool`` package (and kernels: numba before issue 14) is the one
imported; where the earlier tree has its own ``.venv`` (``make -C TREE venv``: a numba-era tree
needs numba, which this environment no longer installs), with that environment's interpreter. Each measurement is a fresh process; the two trees alternate, so a change in the shared
machine's load falls on both. Per size: the bake of a 1/f noise map at D = 50 after the kernels
are loaded (a 16x16 and a 256x256 bake first, so that numba's cached parallel kernels are loaded
before the clock starts), best wall and best CPU of ``--reps`` runs, and the process's peak resident
set. Then the whole ``mrtool bake-ao`` command on a 64x64 map, median of 10 (CPU = user + sys of
the child). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_CHILD = r"""
import json, sys, time
import numpy as np
from mrtool import ao, synth

def hwm_mib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")

ao.bake_ao(synth.synth("noise", 16), 0.1)
ao.bake_ao(synth.synth("noise", 256), 0.1)
d = np.load(sys.argv[1])
t0, c0 = time.perf_counter(), time.process_time()
ao.bake_ao(d, 0.1)
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "peak_mib": hwm_mib()}))
"""


def _env(tree):
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT if tree is None else ""  # this tree by default, even where mrtool is installed elsewhere
    if tree is not None:
        env["PYTHONPATH"] = tree
    return env


def _bin(tree, name):
    """``name`` from the tree's own .venv when it has one, else from this interpreter's."""
    own = None if tree is None else os.path.join(tree, ".venv", "bin", name)
    return own if own and os.path.exists(own) else os.path.join(os.path.dirname(sys.executable), name)


def _bake(tree, path):
    # cwd: a folder without an mrtool package (python -c puts the cwd first on sys.path)
    python = _bin(tree, "python") if tree is not None else sys.executable
    out = subprocess.run([python, "-c", _CHILD, path], env=_env(tree), capture_output=True, text=True,
                         check=True, timeout=3600, cwd=os.path.dirname(path))
    return json.loads(out.stdout.strip().splitlines()[-1])


def _command(tree, src, dst):
    mrtool = _bin(tree, "mrtool")
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([mrtool, "bake-ao", src, "-o", dst, "--depth-scale", "0.1"], env=_env(tree), check=True,
                   capture_output=True, timeout=600, cwd=os.path.dirname(src))
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.perf_counter() - t0, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", help="source tree of the earlier version")
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 1024, 4096])
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args(argv)
    before = os.path.abspath(args.before)
    trees = {"before": before, "after": None}
    sys.path.insert(0, ROOT)
    import numpy as np

    from mrtool import io, synth, threads

    rows = []
    with tempfile.TemporaryDirectory(prefix="mrtool-ba-") as tmp:
        for n in args.sizes:
            path = os.path.join(tmp, f"noise{n}.npy")
            np.save(path, synth.synth("noise", n, seed=1))
            best = {k: {"wall": float("inf"), "cpu": float("inf"), "peak_mib": 0.0} for k in trees}
            for _ in range(args.reps):
                for k, tree in trees.items():
                    r = _bake(tree, path)
                    b = best[k]
                    b["wall"], b["cpu"] = min(b["wall"], r["wall"]), min(b["cpu"], r["cpu"])
                    b["peak_mib"] = max(b["peak_mib"], r["peak_mib"])
            rows.append((n, best))
            print(f"{n}: {json.dumps(best)}", file=sys.stderr, flush=True)
        src = os.path.join(tmp, "d64.png")
        io.write_image(src, synth.synth("noise", 64, seed=1), bits="16")
        cmd = {k: ([], []) for k in trees}
        for i in range(10):
            for k, tree in trees.items():
                w, c = _command(tree, src, os.path.join(tmp, f"a_{k}_{i}.png"))
                cmd[k][0].append(w)
                cmd[k][1].append(c)
    lines = [f"AO bake before/after, same run, alternating (tools/ao_before_after.py; {threads.current()} threads; "
             f"load average at the end {os.getloadavg()[0]:.1f}). D = 50, 1/f noise; best of {args.reps}; "
             "ns = CPU nanoseconds per texel per direction.", "",
             "| size | before: wall s | CPU s | ns | peak MiB | after: wall s | CPU s | ns | peak MiB | CPU after/before |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for n, best in rows:
        b, a = best["before"], best["after"]
        ns = lambda r, n=n: r["cpu"] / (n * n * 50) * 1e9  # noqa: E731
        lines.append(f"| {n} | {b['wall']:.3f} | {b['cpu']:.3f} | {ns(b):.1f} | {b['peak_mib']:.0f} | {a['wall']:.3f} | "
                     f"{a['cpu']:.3f} | {ns(a):.1f} | {a['peak_mib']:.0f} | {a['cpu'] / b['cpu']:.2f} |")
    med = {k: (statistics.median(v[0]), statistics.median(v[1])) for k, v in cmd.items()}
    lines += ["", "| whole `mrtool bake-ao` 64x64, median of 10 | wall s | CPU s (user + sys) |", "| --- | --- | --- |"]
    for k in trees:
        lines.append(f"| {k} | {med[k][0]:.3f} | {med[k][1]:.3f} |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
