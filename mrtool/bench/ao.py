"""bake-ao: accuracy against the brute-force ground truth, time against error, scaling, Eq. 6, and a
ray-traced alternative (Embree via ``embreex``).

The ground truth is ``tests/naive/ao.py`` (the conventions' definition by brute force), loaded from
the source tree. Times are wall and CPU (``time.process_time``) seconds of the bake alone (the
native kernels, mrtool/_native/ao.c, loaded); peak memory is the bake process's maximum resident set (``ru_maxrss``) with the
interpreter, numpy and the compiled kernels already loaded shown separately.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PLOT = "ao_time_error.png"  # under docs/bench/ when the section is written (bench.figure_path)


def _naive():
    from . import test_reference

    return test_reference("ao")


def _downscale(a, n):
    import numpy as np

    s = a.shape[0] // n
    a = a[: s * n, : s * n]
    return a.reshape(n, s, n, s).mean(axis=(1, 3)).astype(np.float32)


def _maps(n):
    """(name, group, depth, depth_scale) for the accuracy table: smooth, then edgy / noisy."""
    from .. import io, maps, synth

    out = [
        ("sine", "smooth", synth.synth("sine", n), 0.1),
        ("pits R=n/4", "smooth", synth.synth("pits", n), 0.1),
        ("grooves b=n/8", "smooth", synth.synth("grooves", n), 0.1),
    ]
    for s in (0.05, 0.1):
        out.append((f"bricks {s}", "edges", synth.synth("bricks", n), s))
        out.append((f"1/f noise {s}", "edges", synth.synth("noise", n, seed=1), s))
    fixtures = ROOT / "fixtures"
    for label, rel in (("wickedstone5z", "redeclipse_wicked_wickedstone5/wickedstone5z.jpg"),
                       ("castell_wall_hm", "cube2_castell_wall_gk_v03/castell_wall_gk_v03_hm.jpg"),
                       ("rock02b (A)", "nexuiz_terraintex_rock02b/rock02b_norm.png")):
        path = fixtures / rel
        if not path.exists():
            continue
        img = io.read_image(path)
        d = maps.depth_from_image(img, channel="A" if "A" in img.channels else None, height=True)
        d = _downscale(d, n)
        for s in (0.05, 0.1):
            out.append((f"{label} {s}", "edges", d, s))
    return out


def _errors(a, ref):
    import numpy as np

    e = np.abs(a.astype(np.float64) - ref)
    return float(e.mean()), float(np.percentile(e, 99)), float(e.max())


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


_CHILD = r"""
import json, resource, sys, time
import numpy as np
from mrtool import ao, synth

def hwm_kib():
    # this process's own peak resident set: VmHWM is reset by exec, while ru_maxrss keeps the
    # parent's peak from before the fork (Linux), which here is the larger of the two
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

path, D = sys.argv[1], int(sys.argv[2])
ao.bake_ao(synth.synth("noise", 16), 0.1, directions=D)  # load the native kernels
d = np.load(path)  # made by the parent: synth's own temporaries would hide the bake's peak
base = hwm_kib()
t0, c0 = time.perf_counter(), time.process_time()
a = ao.bake_ao(d, 0.1, directions=D)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
peak = hwm_kib()
print(json.dumps({"wall": wall, "cpu": cpu, "base_mib": base / 1024, "peak_mib": peak / 1024,
                  "threads": __import__("mrtool.threads").threads.current()}))
"""


def _bake_in_child(n, directions):
    import tempfile

    import numpy as np

    from .. import synth

    with tempfile.TemporaryDirectory(prefix="mrtool-bench-") as tmp:
        path = os.path.join(tmp, "noise.npy")
        np.save(path, synth.synth("noise", n, seed=1))
        out = subprocess.run([sys.executable, "-c", _CHILD, path, str(directions)], capture_output=True,
                             text=True, check=True, timeout=3600)
    return json.loads(out.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------------------------
# the ray-traced alternative


def _embree_ao(depth, depth_scale, rays, *, subdivide=4, seed=0):
    """AO by cosine-weighted rays against the triangulated bilinear surface, tiled 3 x 3 (Embree).

    The surface is the bilinear interpolation of z over texel centres, sampled ``subdivide`` times
    per texel and split into two triangles per sub-cell; the map is repeated 3 x 3 so rays from the
    centre tile see one tile of neighbours in every direction. Geometry in texel units.
    """
    import numpy as np
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    h, w = depth.shape
    z = depth_scale * (1.0 - depth.astype(np.float64)) * w  # texel units (square texels)
    sub = subdivide
    xs = np.arange(-w * sub, 2 * w * sub + 1) / sub  # texel-centre coordinates, -w .. 2w
    ys = np.arange(-h * sub, 2 * h * sub + 1) / sub
    X, Y = np.meshgrid(xs, ys)
    c0 = np.floor(X).astype(np.int64)
    r0 = np.floor(Y).astype(np.int64)
    fx, fy = X - c0, Y - r0
    c0m, r0m = c0 % w, r0 % h
    c1m, r1m = (c0 + 1) % w, (r0 + 1) % h
    Z = ((1 - fy) * ((1 - fx) * z[r0m, c0m] + fx * z[r0m, c1m]) + fy * ((1 - fx) * z[r1m, c0m] + fx * z[r1m, c1m]))
    verts = np.stack([X, Y, Z], axis=-1).reshape(-1, 3).astype(np.float32)
    ny, nx = X.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    tris = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    scene = rtcs.EmbreeScene()
    TriangleMesh(scene, verts, tris.astype(np.int32))
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:h, 0:w]
    orig = np.stack([cols.ravel(), rows.ravel(), z.ravel() + 1e-4], -1).astype(np.float32)
    hits = np.zeros(h * w)
    chunk = max(1, (1 << 20) // (h * w))
    for start in range(0, rays, chunk):
        m = min(chunk, rays - start)
        u1, u2 = rng.random((2, m, h * w))
        phi = 2 * np.pi * u1
        sin_t = np.sqrt(u2)
        dirs = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), np.sqrt(1 - u2)], -1).reshape(-1, 3)
        o = np.broadcast_to(orig, (m, h * w, 3)).reshape(-1, 3)
        occ = scene.run(np.ascontiguousarray(o, np.float32), np.ascontiguousarray(dirs, np.float32), query="OCCLUDED")
        hits += (np.asarray(occ).reshape(m, h * w) >= 0).sum(axis=0)
    return (1.0 - hits / rays).reshape(h, w)


def _embree_available():
    try:
        import embreex  # noqa: F401
        from embreex import rtcore_scene  # noqa: F401
    except Exception as exc:  # not installed, or no wheel for this platform
        return f"{type(exc).__name__}: {exc}"
    return None


# ----------------------------------------------------------------------------------------------


def run(quick: bool = False) -> str:
    import numpy as np

    from .. import ao

    naive = _naive()
    n_acc = 32 if quick else 64
    ref_az = 128 if quick else 256
    lines = ["## bake-ao", ""]
    lines.append(f"Ground truth: tests/naive/ao.py, {ref_az} azimuths, bilinear surface, every grid-line crossing "
                 f"plus 3 points per cell piece, marched until nothing farther can rise above the horizon. "
                 f"Maps {n_acc}x{n_acc} (fixtures block-averaged down to that size). D = 50, unfiltered.")
    lines.append("")

    # 1. accuracy -------------------------------------------------------------------------------
    cases = _maps(n_acc)
    refs = []
    t_ref = 0.0
    for _name, _g, d, s in cases:
        r, wall, _ = _timed(lambda d=d, s=s: naive.naive_ao(d, s, azimuths=ref_az))
        refs.append(r)
        t_ref += wall
    lines += ["| map | depth scale | mean abs error | 99th pct | max | target (mean / p99) |",
              "| --- | --- | --- | --- | --- | --- |"]
    worst = {"smooth": [0, 0], "edges": [0, 0]}
    for (name, group, d, s), ref in zip(cases, refs, strict=True):
        mean, p99, mx = _errors(ao.bake_ao(d, s, filtered=False), ref)
        worst[group] = [max(worst[group][0], mean), max(worst[group][1], p99)]
        target = "0.004 / 0.025" if group == "smooth" else "0.01 / 0.05"
        lines.append(f"| {name.rsplit(' ', 1)[0] if group == 'edges' else name} | {s} | {mean:.4f} | {p99:.4f} | "
                     f"{mx:.4f} | {target} |")
    ok = (worst["smooth"][0] <= 0.004 and worst["smooth"][1] <= 0.025 and worst["edges"][0] <= 0.01
          and worst["edges"][1] <= 0.05)
    lines += ["", f"Worst smooth: mean {worst['smooth'][0]:.4f}, p99 {worst['smooth'][1]:.4f}; worst edges/noise: "
              f"mean {worst['edges'][0]:.4f}, p99 {worst['edges'][1]:.4f}: targets "
              f"{'met' if ok else 'NOT met'}. (The reference took {t_ref:.0f} s for these maps.)", ""]

    # analytic values
    lines += ["| closed form | mrtool | exact | error |", "| --- | --- | --- | --- |"]
    for nn, rad, s in ((64, 20, 0.1), (128, 32, 0.1)):
        from .. import synth

        a = ao.bake_ao(synth.synth("pits", nn, radius=rad), s, filtered=False)[nn // 2, nn // 2]
        ex = 1 / (1 + (s / (rad / nn)) ** 2)
        lines.append(f"| pit centre, R = {rad} texels of {nn}, H = {s} | {a:.4f} | {ex:.4f} | {a - ex:+.4f} |")
    for nn, b, s in ((64, 20, 0.1), (128, 32, 0.2)):
        from .. import synth

        a = ao.bake_ao(synth.synth("grooves", nn, half_width=b), s, filtered=False)[:, nn // 2].mean()
        ex = 1 / math.sqrt(1 + (s / (b / nn)) ** 2)
        lines.append(f"| groove centre line, b = {b} texels of {nn}, H = {s} | {a:.4f} | {ex:.4f} | {a - ex:+.4f} |")
    flat = ao.bake_ao(np.zeros((64, 64), np.float32), 0.1)
    lines += [f"| flat | {float(flat.min()):.7f} | 1 | {float(flat.min()) - 1:+.1e} |", ""]

    # 2. time against error -----------------------------------------------------------------------
    n_time = 256 if quick else 1024
    from .. import synth

    dtime = synth.synth("noise", n_time, seed=1)
    ao.bake_ao(synth.synth("noise", 16), 0.1, directions=8)  # native kernels loaded
    knobs = [(D, 3, "bilinear") for D in (8, 16, 32, 50, 100)]
    knobs += [(50, 1, "bilinear"), (50, 2, "bilinear"), (50, 4, "bilinear"), (50, 1, "nearest"), (50, 3, "nearest")]
    lines += [f"Time against error: error over the maps above (mean of the per-map mean errors, worst p99); "
              f"time for one {n_time}x{n_time} 1/f noise map (best of 3), {_threads()} threads. `near` = steps read exactly on "
              f"the texel's own line (default 3); `sampling` = how the sweep's far field reads the surface.", "",
              "| D | near | sampling | mean error | worst p99 | wall s | CPU s |", "| --- | --- | --- | --- | --- | --- | --- |"]
    ours = []
    for D, near, samp in knobs:
        errs = [_errors(ao.bake_ao(d, s, directions=D, filtered=False, near_steps=near, sampling=samp), ref)
                for (_n, _g, d, s), ref in zip(cases, refs, strict=True)]
        mean = float(np.mean([e[0] for e in errs]))
        p99 = float(max(e[1] for e in errs))
        # best of 3: single runs on a shared machine differ by 10-20 %
        _, wall, cpu = min((_timed(lambda D=D, near=near, samp=samp: ao.bake_ao(dtime, 0.1, directions=D,
                                                                                near_steps=near, sampling=samp))
                            for _ in range(3)), key=lambda r: r[1])
        if near == 3 and samp == "bilinear":
            ours.append((D, mean, wall))
        lines.append(f"| {D} | {near} | {samp} | {mean:.4f} | {p99:.4f} | {wall:.3f} | {cpu:.3f} |")
    lines.append("")

    # 3. scaling with N ---------------------------------------------------------------------------
    sizes = (256, 512) if quick else (256, 512, 1024, 2048, 4096)
    lines += ["Scaling (D = 50, 1/f noise, fresh process per size; peak = the process's maximum resident set, "
              "base = the same before the bake: interpreter, numpy, the kernels and the input map, read from a file):", "",
              "| size | wall s | CPU s | ns per texel per direction (CPU) | peak MiB | base MiB |",
              "| --- | --- | --- | --- | --- | --- |"]
    scaled = {}
    for nn in sizes:
        r = _bake_in_child(nn, 50)
        scaled[nn] = r
        lines.append(f"| {nn} | {r['wall']:.2f} | {r['cpu']:.2f} | {r['cpu'] / (nn * nn * 50) * 1e9:.1f} | "
                     f"{r['peak_mib']:.0f} | {r['base_mib']:.0f} |")
    lines.append("")
    verdicts = []
    for nn, limit in ((1024, 1.0), (4096, 20.0)):
        if nn in scaled:
            ok = scaled[nn]["wall"] <= limit
            verdicts.append(f"{nn}: {scaled[nn]['wall']:.2f} s wall (target {limit:g} s: {'met' if ok else 'NOT met'})")
    if 4096 in scaled:
        ok = scaled[4096]["peak_mib"] <= 1024
        verdicts.append(f"peak at 4096: {scaled[4096]['peak_mib']:.0f} MiB (target 1 GiB: {'met' if ok else 'NOT met'})")
    if verdicts:
        lines += ["Targets (issue 3): " + "; ".join(verdicts) + ". Wall times on this shared machine vary by 10-20 % "
                  "between runs.", ""]
    # issue 14's stricter targets (native kernels): 1024 within 0.3 s wall and 12 ns per texel per
    # direction of CPU on 2 threads; 4096 within 6 s and 1 GiB
    v14 = []
    if 1024 in scaled:
        r = scaled[1024]
        ns = r["cpu"] / (1024 * 1024 * 50) * 1e9
        v14.append(f"1024: {r['wall']:.2f} s wall (target 0.3 s: {'met' if r['wall'] <= 0.3 else 'NOT met'}), "
                   f"{ns:.1f} ns per texel per direction (target 12: {'met' if ns <= 12 else 'NOT met'})")
    if 4096 in scaled:
        r = scaled[4096]
        v14.append(f"4096: {r['wall']:.2f} s wall (target 6 s: {'met' if r['wall'] <= 6 else 'NOT met'}), "
                   f"{r['peak_mib']:.0f} MiB peak (target 1 GiB: {'met' if r['peak_mib'] <= 1024 else 'NOT met'})")
    if v14:
        lines += [f"Targets (issue 14), {scaled[sizes[0]]['threads']} threads: " + "; ".join(v14) + ".", ""]

    # 4. Eq. 6 against re-baking ------------------------------------------------------------------
    lines += ["Eq. 6 (rescale-ao) against re-baking at the new depth scale (the paper's approximation "
              "psa = pi r^2), unfiltered, from depth scale 0.05:", "",
              "| map | K | mean abs error | 99th pct |", "| --- | --- | --- | --- |"]
    for name, _g, d, s in cases:
        if s != 0.05:
            continue
        base = ao.bake_ao(d, 0.05, filtered=False)
        for k in (0.5, 2.0, 4.0):
            e = np.abs(ao.rescale_ao(base, k) - ao.bake_ao(d, 0.05 * k, filtered=False))
            lines.append(f"| {name.rsplit(' ', 1)[0]} | {k:g} | {e.mean():.4f} | {np.percentile(e, 99):.4f} |")
    lines.append("")

    # 5. ray tracing ------------------------------------------------------------------------------
    missing = _embree_available()
    rays_rows = []
    same_map = []  # mrtool on the ray tracer's map: (D, error, seconds)
    if missing:
        lines += [f"Ray-traced reference: not run, embreex is not importable here ({missing}). "
                  "Install the bench extra (`pip install -e .[bench]`).", ""]
    else:
        d, s = synth.synth("noise", n_acc, seed=1), 0.1
        ref = refs[[c[0] for c in cases].index("1/f noise 0.1")]
        lines += [f"Ray-traced alternative: Embree (embreex) occlusion rays, cosine-weighted about +z, against the "
                  f"bilinear surface triangulated 4 x 4 per texel and tiled 3 x 3; {n_acc}x{n_acc} 1/f noise at 0.1 "
                  f"(time includes building the scene):", "",
                  "| tool | setting | mean abs error | 99th pct | wall s |", "| --- | --- | --- | --- | --- |"]
        for rays in ((16, 64, 256) if quick else (16, 64, 256, 1024, 4096)):
            a, wall, _ = _timed(lambda rays=rays: _embree_ao(d, s, rays))
            mean, p99, _ = _errors(a, ref)
            rays_rows.append((rays, mean, wall))
            lines.append(f"| Embree | {rays} rays | {mean:.4f} | {p99:.4f} | {wall:.2f} |")
        for D in (8, 16, 32, 50, 100):
            a, wall, _ = _timed(lambda D=D: ao.bake_ao(d, s, directions=D, filtered=False))
            mean, p99, _ = _errors(a, ref)
            same_map.append((D, mean, wall))
            lines.append(f"| mrtool | D = {D} | {mean:.4f} | {p99:.4f} | {wall:.3f} |")
        # equal error: Monte-Carlo error falls as 1 / sqrt(rays); time = scene build + cost per ray
        (r0, _e0, t0), (r1, e1, t1) = rays_rows[0], rays_rows[-1]
        per_ray = max(t1 - t0, 1e-9) / (r1 - r0)
        build = max(t0 - per_ray * r0, 0.0)
        _, t50, _ = _timed(lambda: ao.bake_ao(d, s, filtered=False))
        e50 = _errors(ao.bake_ao(d, s, filtered=False), ref)[0]
        rays_needed = r1 * (e1 / e50) ** 2
        t_needed = build + per_ray * rays_needed
        lines += ["", f"At equal error (mrtool D = 50: mean {e50:.4f}): Embree would need about {rays_needed:,.0f} rays "
                  f"per texel (its {r1}-ray error scaled by 1/sqrt(rays)), about {t_needed:,.0f} s for this "
                  f"{n_acc}x{n_acc} map ({build:.2f} s scene build + {per_ray * 1e3:.2f} ms per ray per map), against "
                  f"{t50:.3f} s for mrtool. Rays at mrtool's D = 8 error ({_errors(ao.bake_ao(d, s, directions=8, filtered=False), ref)[0]:.4f}) would still "
                  f"need about {r1 * (e1 / max(_errors(ao.bake_ao(d, s, directions=8, filtered=False), ref)[0], 1e-9)) ** 2:,.0f}.", ""]

    # 6. bent normals, horizon maps, curvature (issue 17) -------------------------------------------
    from ._ao_extras import run_rows

    extra_lines = run_rows(cases, quick=quick)

    # plot ------------------------------------------------------------------------------------------
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from . import figure_path

        plot = Path(figure_path(PLOT))
        fig, ax = plt.subplots(figsize=(6, 4))
        if same_map:
            ax.loglog([o[2] for o in same_map], [o[1] for o in same_map], "o-", label="mrtool, D = 8..100")
            for D, e, t in same_map:
                ax.annotate(str(D), (t, e), textcoords="offset points", xytext=(4, 4), fontsize=8)
            ax.loglog([r[2] for r in rays_rows], [r[1] for r in rays_rows], "s--", label="Embree, 16..4096 rays")
            for r, e, t in rays_rows:
                ax.annotate(str(r), (t, e), textcoords="offset points", xytext=(4, 4), fontsize=8)
            ax.set_title(f"{n_acc}x{n_acc} 1/f noise, depth scale 0.1", fontsize=9)
        else:
            ax.loglog([o[2] for o in ours], [o[1] for o in ours], "o-", label=f"mrtool, D = 8..100 ({n_time}$^2$)")
            for D, e, t in ours:
                ax.annotate(str(D), (t, e), textcoords="offset points", xytext=(4, 4), fontsize=8)
        ax.set_xlabel("wall seconds")
        ax.set_ylabel("mean abs error vs ground truth")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        tmp = plot.with_suffix(".tmp.png")
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, plot)
        plt.close(fig)
        lines += [f"![time against error](bench/{PLOT})", ""]
    except ImportError:
        lines += ["(matplotlib not installed: no plot)", ""]
    # the extras' rows keep their own markers inside this section (docs/benchmarks.md links them)
    return "\n".join(lines + ["<!-- bench:ao-extras -->"] + extra_lines + ["<!-- /bench:ao-extras -->"])


def _threads():
    from .. import threads

    return threads.current()
