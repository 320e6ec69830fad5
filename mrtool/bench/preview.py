"""Preview renderer: intersection error against a brute-force reference for both search modes, and
render / whole-command times of the issue's target scene (512x512 teapot, exact, shadows, AO).

Error: the view rays of a 256x256 render of the plane (default camera), moved into tangent space,
intersected with the same bilinear depth field by tiny steps (4000 per unit depth, then 40
bisections: ``brute_force_hit`` of tests/naive/preview.py, the tests' own reference). A hit counts as right when it lies within half a texel of the reference's. Times are
medians over repeats, wall clock and process CPU time (the CPU time is less sensitive to other jobs
on a shared machine).
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from . import test_reference

REPEATS = 5
LINEAR_STEPS = (8, 16, 32, 64, 128, 256)


def _plane_rays(size, depth_scale):
    from mrtool.preview import camera as C
    from mrtool.preview import meshes as M

    mesh = M.plane()
    centre, radius = mesh.bounds()
    cam = C.make_camera(centre, radius, size, size, plane=True)
    dirs = cam.ray_directions().reshape(-1, 3)
    lam = -cam.eye[2] / dirs[:, 2]
    p = cam.eye + lam[:, None] * dirs
    inside = (lam > 0) & (np.abs(p[:, 0]) <= 0.5) & (np.abs(p[:, 1]) <= 0.5)
    d = dirs[inside]
    return p[inside, 0] + 0.5, p[inside, 1] + 0.5, -d[:, 0] * depth_scale / d[:, 2], -d[:, 1] * depth_scale / d[:, 2]


def _walls(size):
    d = np.ones((size, size), np.float32)
    d[:, ::16] = 0.0
    d[::16, :] = 0.0
    return d


def _timed(fn, repeats):
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu), out


def _accuracy(quick):
    from mrtool import synth
    from mrtool.preview import relief as R

    size = 128 if quick else 256
    ds = 0.08
    s0, t0, sd, td = _plane_rays(size, ds)
    brute_force_hit = test_reference("preview").brute_force_hit
    rows = []
    maps = {"bricks": synth.synth("bricks", 256), "noise": synth.synth("noise", 256, seed=1),
            "one-texel walls": _walls(256)}
    curves = {}
    for name, depth in maps.items():
        ref = brute_force_hit([(depth, 1.0, 1.0)], s0, t0, sd, td)
        stack = R.depth_stack([(depth, 1.0, 1.0)])
        modes = [("exact", None)] + [("linear", n) for n in (LINEAR_STEPS[:3] if quick else LINEAR_STEPS)]
        R.intersect(stack, s0[:8], t0[:8], sd[:8], td[:8])  # load the kernel outside the timing
        for mode, n in modes:
            wall, cpu, got = _timed(lambda m=mode, k=n, st_=stack: R.intersect(st_, s0, t0, sd, td, search=m, steps=k),
                                    2 if quick else REPEATS)
            err = np.hypot(sd * (got - ref), td * (got - ref)) * depth.shape[0]
            ok = float(np.mean(err <= 0.5)) * 100
            rows.append((name, mode if n is None else f"linear {n}+6", ok, float(np.mean(err)), float(np.max(err)),
                         wall * 1000, cpu * 1000))
            curves.setdefault(name, []).append((mode if n is None else n, wall * 1000, 100 - ok))
    return size, len(s0), rows, curves


def _render_times(quick):
    from mrtool import io, maps
    from mrtool.layers import Layer
    from mrtool.preview import meshes as M
    from mrtool.preview import render as RR
    from mrtool.synth import synth
    from mrtool.tasks.preview import TEAPOT_FILE

    depth = synth("bricks", 256)
    layer = Layer(normal=maps.normals_from_depth(depth, 0.06), depth=depth, ao=np.ones_like(depth), depth_scale=0.06)
    mesh = M.bezier_mesh(io.read_bezier_patches(TEAPOT_FILE))
    RR.render([layer], mesh, size=(64, 64))  # warm
    runs = []
    for _ in range(2 if quick else REPEATS):
        runs.append(RR.render([layer], mesh, size=(512, 512)).stats)
    keys = ("prepare", "raster", "shade", "resolve", "render")
    med = {k: (statistics.median(r[f"{k}_s"] for r in runs), statistics.median(r[f"{k}_cpu_s"] for r in runs))
           for k in keys}
    return med, runs[-1]


def _command_times(quick):
    from mrtool import io, maps, synth

    with tempfile.TemporaryDirectory() as tmp:
        depth = synth.synth("bricks", 256)
        src = os.path.join(tmp, "bricks.png")
        io.write_image(src, maps.pack_relief(maps.normals_from_depth(depth, 0.06), np.ones_like(depth), depth),
                       bits="16", metadata={"kind": "relief", "depth_scale": 0.06})
        exe = os.path.join(os.path.dirname(sys.executable), "mrtool")
        cmd = [exe] if os.path.exists(exe) else [sys.executable, "-m", "mrtool"]
        cmd += ["preview", src, "-o", os.path.join(tmp, "t.png"), "--mesh", "teapot", "--stats"]
        subprocess.run(cmd, capture_output=True, check=True)  # warm the file cache
        walls, cpus, imports = [], [], []
        for _ in range(2 if quick else REPEATS):
            t = time.perf_counter()
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            r = subprocess.run(cmd, capture_output=True, text=True, check=True)
            walls.append(time.perf_counter() - t)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            for line in r.stderr.splitlines():
                parts = line.split()
                if len(parts) == 3 and parts[0] == "import":
                    imports.append(float(parts[2]) / 1000)
        return (statistics.median(walls), statistics.median(cpus),
                statistics.median(imports) if imports else float("nan"))


def _plot(curves):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    from . import figure_path

    path = figure_path("preview_time_error.png")
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    for name, pts in curves.items():
        lin = [(t, e) for m, t, e in pts if m != "exact"]
        ex = [(t, e) for m, t, e in pts if m == "exact"]
        line, = ax.plot([p[0] for p in lin], [max(p[1], 1e-3) for p in lin], "o-", label=f"{name}: linear + 6")
        ax.plot([p[0] for p in ex], [max(p[1], 1e-3) for p in ex], "*", ms=14, color=line.get_color(),
                label=f"{name}: exact")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("intersection time (ms, all rays, 2 threads)")
    ax.set_ylabel("% of rays off by more than half a texel")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def run(quick: bool = False) -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    size, nrays, rows, curves = _accuracy(quick)
    med, last = _render_times(quick)
    cmd_wall, cmd_cpu, cmd_import = _command_times(quick)
    plot = _plot(curves)
    lines = [
        "## Preview (software relief renderer)",
        "",
        f"Intersection against a brute-force reference (4000 steps per unit depth + 40 bisections) on the "
        f"{nrays} covered pixel rays of a {size}x{size} plane render, depth scale 0.08, 256x256 maps. "
        "`ok` = share of rays within half a texel of the reference; errors in texels; times for all rays "
        "(median wall / CPU ms).",
        "",
        "| map | search | ok % | mean err | max err | wall ms | cpu ms |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, mode, ok, mean, mx, wall, cpu in rows:
        lines.append(f"| {name} | {mode} | {ok:.2f} | {mean:.4f} | {mx:.2f} | {wall:.1f} | {cpu:.1f} |")
    lines += [
        "",
        "Target scene: 512x512 teapot, bricks relief, exact search, shadows and AO, 1 sample per pixel, in "
        "process (median wall / CPU ms; the issue's limit is 300 ms of rendering):",
        "",
        "| stage | wall ms | cpu ms |",
        "| --- | ---: | ---: |",
    ]
    for k, (w, c) in med.items():
        lines.append(f"| {k} | {w * 1000:.1f} | {c * 1000:.1f} |")
    lines += [
        "",
        f"Covered pixels {last['pixels_covered']}, shadow rays {last['shadow_rays']}.",
        f"Whole command (`mrtool preview RELIEF -o x.png --mesh teapot`, a fresh process, files cached): "
        f"median {cmd_wall:.2f} s wall, {cmd_cpu:.2f} s CPU (user + system, all threads), of which "
        f"{cmd_import:.2f} s CPU is the task's imports (the `import` stage of --stats; issue 14's limit "
        "is 0.5 s CPU for the whole command).",
    ]
    if plot:
        lines += ["", f"![time against error](bench/{os.path.basename(plot)})"]
    lines += ["", f"Run with quick={quick}, {os.cpu_count()} cores visible, load average {load:.1f} at the start "
              "(wall times above the CPU times mean other jobs shared the cores)."]
    return "\n".join(lines)
