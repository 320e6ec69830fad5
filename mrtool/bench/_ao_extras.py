"""Rows of ``mrtool bench ao`` for issue 17: bent normals, horizon maps and curvature.

Accuracy against the tests' brute-force references (tests/naive/ao.py: ``naive_bent_normal``,
``naive_horizon_elevations``, marching the bilinear surface), curvature against the closed form of
a sine surface (tests/naive/curvature.py), and the cost of the extra outputs over a plain bake in the same process (CPU and
wall seconds, interleaved, best of 3).
"""

from __future__ import annotations

import math
import time


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def _horizon_error_deg(naive, bake, d, scale):
    """|horizon elevation - the marched reference's| in degrees, per texel and azimuth, at the
    bake's own horizon azimuths (naive: the reference module, tests/naive/ao.py)."""
    import numpy as np

    ref = naive.naive_horizon_elevations(d, scale, [math.radians(a) for a in bake.horizon_azimuths])
    return np.degrees(np.abs(np.arcsin(bake.horizons.astype(np.float64)) - ref))


def run_rows(cases, quick=False) -> list[str]:
    """Markdown lines. cases: (name, group, depth, depth_scale) as in :func:`mrtool.bench.ao._maps`."""
    import numpy as np

    from .. import ao, curvature, synth
    from . import test_reference

    naive = test_reference("ao")
    sine_surface = test_reference("curvature").sine_surface
    ref_az = 64 if quick else 128
    smooth = [c for c in cases if c[1] == "smooth"]
    rough = [c for c in cases if c[1] == "edges" and c[3] == 0.1]
    pick = smooth[:2] + rough[:1] if quick else smooth + rough
    lines = ["### Bent normals, horizon maps, curvature (issue 17)", "",
             f"Bent normal against `naive_bent_normal` ({ref_az} azimuths, the normalised integral of the "
             "unoccluded cos-weighted directions, horizons marched on the bilinear surface); horizons against "
             "`naive_horizon_elevations` at the 8 swept azimuths. Same maps as above, depth scale 0.1, D = 50. "
             "Angles in degrees; targets: bent normal mean 1 (smooth) / 3 (rough), horizon 0.5.", "",
             "| map | bent: mean | p99 | max | horizon: mean | p99 | max |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    worst = {"smooth": 0.0, "edges": 0.0, "horizon": 0.0}
    t_ref = 0.0
    # non-square maps: their 45-degree azimuths are sloped lines, swept fine (docs/ao.md, Horizon maps)
    for fn, (hh, ww) in [("bricks", (32, 64)), ("noise", (96, 48))]:
        d = synth.depth_function(fn, 32, seed=5)(
            *np.meshgrid((np.arange(ww) + 0.5) / ww, 1 - (np.arange(hh) + 0.5) / hh)).astype(np.float32)
        pick = pick + [(f"{fn} {ww} x {hh}", "edges", d, 0.1)]
    for name, group, d, s in pick:
        t0 = time.perf_counter()
        ref = naive.naive_bent_normal(d, s, azimuths=ref_az)
        b = ao.bake_ao_outputs(d, s, filtered=False)
        eh = _horizon_error_deg(naive, b, d, s)
        t_ref += time.perf_counter() - t0
        e = np.degrees(np.arccos(np.clip((ref * b.bent_normal).sum(-1), -1, 1)))
        worst[group] = max(worst[group], float(e.mean()))
        worst["horizon"] = max(worst["horizon"], float(eh.mean()))
        label = name if " x " in name else (name.rsplit(' ', 1)[0] if group == 'edges' else name)
        lines.append(f"| {label} | {e.mean():.3f} | "
                     f"{np.percentile(e, 99):.3f} | {e.max():.3f} | {eh.mean():.3f} | {np.percentile(eh, 99):.3f} | "
                     f"{eh.max():.3f} |")
    ok = worst["smooth"] <= 1.0 and worst["edges"] <= 3.0 and worst["horizon"] <= 0.5
    lines += ["", f"Worst mean: bent normal {worst['smooth']:.3f} smooth, {worst['edges']:.3f} rough; horizon "
              f"{worst['horizon']:.3f}: targets {'met' if ok else 'NOT met'}. (References: {t_ref:.0f} s.) Horizon "
              "maxima are single texels; the 45-degree azimuths run on diagonal lines, where the sweep reads three "
              "points and the peak inside every concave cell (docs/ao.md, Sampling), and on the non-square maps "
              "(the last two rows) on sloped lines swept fine: every line offset through texel centres, the row "
              "crossings and the cell pieces' inner points (docs/ao.md, Horizon maps).", ""]

    # --horizon-azimuths swept: the AO's own lines, each texel on the nearest (cheap, not exact)
    swept = []
    for name, group, d, s in pick[:len(pick) - 2]:
        if group != "edges":
            continue
        b = ao.bake_ao_outputs(d, s, filtered=False, bent_normal=False, horizon_azimuths="swept")
        eh = _horizon_error_deg(naive, b, d, s)
        swept.append((name.rsplit(' ', 1)[0], float(eh.mean()), float(np.percentile(eh, 99)), float(eh.max())))
    lines += ["`--horizon-azimuths swept` (the AO's own azimuths nearest to the compass, copied from its sweep, "
              "where each texel takes the horizon of the line nearest it, up to half a row away) on the rough maps, "
              "mean / p99 / max degrees: " + "; ".join(f"{n} {m:.2f} / {p:.2f} / {x:.2f}" for n, m, p, x in swept)
              + ". Cheap, but not within the 0.5-degree target.", ""]

    flat = ao.bake_ao_outputs(np.zeros((64, 48), np.float32), 0.1)
    exact = (bool(np.all(flat.bent_normal == np.array([0, 0, 1], np.float32))) and bool(np.all(flat.horizons == 0))
             and bool(np.all(curvature.curvature(np.zeros((64, 48)), 0.1) == 0.5)))
    lines += [f"Flat 64 x 48 map: bent normal (0, 0, 1), horizons 0, curvature 0.5 exactly: {'yes' if exact else 'NO'}.",
              "", "| curvature: sine surface | texels per period (s, t) | max error / peak curvature |",
              "| --- | --- | --- |"]
    for n, fs, ft, s in ((128, 2, 3, 0.05), (96, 1, 1, 0.2), (200, 4, 2, 0.1), (64, 4, 4, 0.1)):
        d, kappa = sine_surface(n, 0.4, fs, ft, s)
        err = np.abs(curvature.mean_curvature(d, s) - kappa).max() / np.abs(kappa).max()
        lines.append(f"| {n}x{n}, depth scale {s} | {n / fs:.0f}, {n / ft:.0f} | {100 * err:.2f} % |")
    lines += ["", "Target 1 %; the error is the central differences' (k/W)^2/6, so 16 texels per period reach it.", ""]

    # cost ----------------------------------------------------------------------------------------
    n = 256 if quick else 1024
    dn = synth.synth("noise", n, seed=1)
    ao.bake_ao_outputs(synth.synth("noise", 64), 0.1)  # compiled kernels loaded
    runs = {
        "plain AO": lambda D: ao.bake_ao(dn, 0.1, directions=D),
        "+ bent normal": lambda D: ao.bake_ao_outputs(dn, 0.1, directions=D, horizons=False),
        "+ horizons": lambda D: ao.bake_ao_outputs(dn, 0.1, directions=D, bent_normal=False),
        "+ bent normal + horizons": lambda D: ao.bake_ao_outputs(dn, 0.1, directions=D),
        "+ bent normal + horizons (swept azimuths)": lambda D: ao.bake_ao_outputs(dn, 0.1, directions=D,
                                                                                horizon_azimuths="swept"),
        "curvature alone": lambda D: curvature.curvature(dn, 0.1),
    }
    lines += [f"Cost over a plain bake: {n}x{n} 1/f noise at 0.1, same process, runs interleaved, best of 5 "
              "(the machine is shared: single runs vary by 10-20 %).", "",
              "| D | output | wall s | CPU s | CPU over plain |", "| --- | --- | --- | --- | --- |"]
    for D in (50, 48):
        best = {k: (math.inf, math.inf) for k in runs}
        for _ in range(3 if quick else 5):
            for k, fn in runs.items():
                if D != 50 and (k == "curvature alone" or "swept" in k):
                    continue
                wall, cpu = _timed(lambda fn=fn, D=D: fn(D))
                best[k] = (min(best[k][0], wall), min(best[k][1], cpu))
        base = best["plain AO"][1]
        for k, (wall, cpu) in best.items():
            if math.isinf(wall):
                continue
            over = "" if k == "plain AO" else f"{100 * (cpu / base - 1):+.0f} %"
            if k == "curvature alone":
                over = f"{100 * cpu / base:.0f} % of it"
            lines.append(f"| {D} | {k} | {wall:.3f} | {cpu:.3f} | {over} |")
    lines += ["", "At D = 50 only azimuths 0 and 180 degrees of the horizon map are among the AO's; the other six "
              "are swept once more (6/50 of a bake). With D a multiple of 8 (48 here) every horizon azimuth is "
              "one of the AO's and horizons cost only their copy. `--horizon-azimuths swept` takes the AO's own "
              "azimuths nearest to the compass directions (at D = 50 up to 3.6 degrees off, recorded), so no "
              "horizon costs a sweep.", ""]
    lines += _shadow_rows(cases, quick)
    return lines


#: A low light (about 20 degrees of elevation) for the shadow comparison: at the preview's default
#: (higher) light the noise and real maps at depth scale 0.05 cast almost no shadow.
LIGHT = (-0.8, 0.5, 0.34)


def _shadow_rows(cases, quick):
    """preview --shadows horizon against the shadow rays of the same render."""
    import numpy as np

    from .. import ao, maps, synth
    from ..preview import meshes, render

    n, px = (64, 128) if quick else (128, 256)
    lines = [f"`preview --shadows horizon` against `--shadows ray` (exact shadow rays through the relief): "
             f"{n}x{n} maps at depth scale 0.05 on the plane, {px}x{px} pixels, light {LIGHT} (about 20 degrees "
             "above the plane, so that every map casts shadows); a pixel's shadow "
             "is read off the render (it differs from the unshadowed render exactly where the light is blocked). "
             "Agreement = share of covered pixels whose shadow agrees; precision = horizon-shadowed pixels that "
             "the rays shadow too; recall = ray-shadowed pixels the horizon map finds. Shading times: the "
             "kernel's stage, best of 3 (the horizon map's bake is in `prepare`, listed separately).", "",
             "| map | ray-shadowed | agreement | precision | recall | shade s: ray | horizon | off | horizon bake s |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    maps_ = [("bricks", synth.synth("bricks", n)), ("pits", synth.synth("pits", n)),
             ("1/f noise", synth.synth("noise", n, seed=1))]
    real = [c for c in cases if c[0].startswith("castell") and c[3] == 0.05]
    if real:
        maps_.append(("castell_wall_hm", real[0][2]))
    for name, d in maps_:
        s = 0.05
        ly = render.Layer(normal=maps.normals_from_depth(d, s), depth=d, ao=ao.bake_ao(d, s), depth_scale=s)
        img, shade, bake = {}, {}, 0.0
        for mode in ("off", "ray", "horizon"):
            best = None
            for _ in range(3):
                r = render.render([ly], meshes.plane(), size=(px, px), shadows=mode, light=LIGHT)
                best = r.stats["shade_s"] if best is None else min(best, r.stats["shade_s"])
                if mode == "horizon":
                    bake = r.stats.get("horizon_bake_s", 0.0)
            img[mode], shade[mode] = r.image, best
        cov = np.any(img["off"] != img["off"][0, 0], axis=2)
        ray = np.any(img["ray"] != img["off"], axis=2)
        hor = np.any(img["horizon"] != img["off"], axis=2)
        agree = ((ray == hor) & cov).sum() / max(1, cov.sum())
        prec = (ray & hor).sum() / max(1, hor.sum())
        rec = (ray & hor).sum() / max(1, ray.sum())
        lines.append(f"| {name} | {100 * ray.sum() / max(1, cov.sum()):.1f} % | {100 * agree:.1f} % | "
                     f"{100 * prec:.0f} % | {100 * rec:.0f} % | {shade['ray']:.3f} | {shade['horizon']:.3f} | "
                     f"{shade['off']:.3f} | {bake:.3f} |")
    lines += ["", "The horizon map misses thin slivers of shadow (8 azimuths interpolated linearly, the map read "
              "bilinearly at the hit) and costs one texture lookup per lit pixel instead of a ray march.", ""]
    return lines
