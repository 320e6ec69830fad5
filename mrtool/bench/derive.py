"""``mrtool bench derive``: photo -> depth and normals, against known truth and against artists.

(a) Synthetic truth: photographs rendered from known height fields (mrtool.synth) -- albedo
    noise times (sky light through a horizon-based ambient occlusion + a soft key light), sRGB
    encoded to 8 bits -- and derived back.
(b) Real sets (shared/data/textures, else the 256-texel fixtures): the derived height against
    the artist's height map (Pearson correlation) and the derived normals against the artist's
    normal map (mean angular error; its green convention measured, not assumed).
Both against the naive method: the photo's (encoded) luminance is the height, Sobel normals.

Normal-map strength is arbitrary in every method (the artists' maps have unknown depth scales),
so each method's normals are compared at the depth scale that suits it best (a 1-D search on
the mean angular error); the correlation of heights needs no scale.
(c) The corpus (tools/corpus.py, when built): about 1400 game materials in three fixed splits,
    the presets' weights fitted on train (tools/fit_derive.py), choices made on validate, test
    only reported; against the sRGB grey value and linear luminance, heights and normals.
"""

from __future__ import annotations

import math
import os
import time

#: Key light of the synthetic photographs: from the upper left (azimuth in the texture plane,
#: degrees from +s towards +t), 45 degrees up; wrapped ("soft") Lambert: (n.l + w) / (1 + w).
KEY_AZIMUTH_DEG = 135.0
KEY_ELEVATION_DEG = 45.0
KEY_WRAP = 0.3
#: Light mix: sky (times visibility) and key (times the soft Lambert term), linear light.
SKY, KEY = 0.7, 0.4
#: Depth scale the synthetic photographs are rendered at (tile widths; CONVENTIONS' typical range).
PHOTO_DEPTH_SCALE = 0.1
#: Horizon search of the synthetic sky light: azimuths and reach (fraction of the tile).
SKY_DIRECTIONS = 16
SKY_REACH_TILE = 1.0 / 8.0

SYNTH_KINDS = ("bricks", "pits", "grooves", "weave", "noise", "sine")

#: Key lights of the real photos, where there is one (azimuth, degrees, as ``derive --light``):
#: the rock's shadows fall downwards, it is lit from the top (judged by eye from the photo).
REAL_LIGHTS = {"rock02b": 90.0}

#: Real sets: name -> (folder, photo, height map [file, channel], normal map).
REAL_SETS = {
    "wickedstone5": ("redeclipse_wicked_wickedstone5", "wickedstone5.jpg", ("wickedstone5z.jpg", None), "wickedstone5n.jpg"),
    "castell_wall": ("cube2_castell_wall_gk_v03", "castell_wall_gk_v03_cc.jpg", ("castell_wall_gk_v03_hm.jpg", None),
                     "castell_wall_gk_v03_nm.jpg"),
    "rock02b": ("nexuiz_terraintex_rock02b", "rock02b.png", ("rock02b_norm.png", "A"), "rock02b_norm.png"),
}


def _repo_root():
    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def data_root():
    """shared/data/textures beside the repository (512 texels) if present, else fixtures/ (256)."""
    shared = os.path.join(os.path.dirname(_repo_root()), "shared", "data", "textures")
    if os.path.isdir(shared):
        return shared, "the shared texture set beside the repository (512x512)"
    return os.path.join(_repo_root(), "fixtures"), "fixtures/ (256x256 copies)"


# ------------------------------------------------------------------ synthetic photographs

def sky_visibility(depth, depth_scale, directions=SKY_DIRECTIONS, reach=SKY_REACH_TILE):
    """Rough sky visibility (H, W) in [0, 1]: mean over azimuths of cos^2 of the horizon elevation
    (CONVENTIONS' AO definition), horizons by nearest-texel marching on the torus. Good enough to
    light a test photograph; mrtool.ao is the accurate one."""
    import numpy as np

    h, w = depth.shape
    z = depth_scale * (1.0 - depth.astype(np.float64))
    steps = max(1, int(round(reach * max(h, w))))
    vis = np.zeros_like(z)
    for k in range(directions):
        a = 2 * math.pi * k / directions
        best = np.zeros_like(z)
        for r in range(1, steps + 1):
            dc, dr = round(r * math.cos(a)), -round(r * math.sin(a))
            if dc == 0 and dr == 0:
                continue
            dist = math.hypot(dc / w, dr / h)
            best = np.maximum(best, (np.roll(z, (-dr, -dc), (0, 1)) - z) / dist)
        vis += 1.0 / (1.0 + best * best)
    return (vis / directions).astype(np.float32)


def synth_photo(depth, depth_scale=PHOTO_DEPTH_SCALE, seed=0):
    """An 8-bit sRGB photograph (H, W, 3) in [0, 1] of the height field ``depth``."""
    import numpy as np
    from scipy import ndimage

    from mrtool import maps

    h, w = depth.shape
    rng = np.random.default_rng(seed)
    fine = ndimage.gaussian_filter(rng.normal(size=(h, w)), 1.0, mode="grid-wrap")
    blot = ndimage.gaussian_filter(rng.normal(size=(h, w)), max(h, w) / 16, mode="grid-wrap")
    g = fine / fine.std() + 0.5 * blot / blot.std()
    tint = np.array([1.0, 0.85, 0.7])  # a warm stone colour
    albedo = 0.5 * np.exp(0.12 * g)[..., None] * tint
    n = maps.normals_from_depth(depth, depth_scale).astype(np.float64)
    az, el = math.radians(KEY_AZIMUTH_DEG), math.radians(KEY_ELEVATION_DEG)
    light = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    key = np.clip((n @ light + KEY_WRAP) / (1 + KEY_WRAP), 0, None)
    lin = albedo * (SKY * sky_visibility(depth, depth_scale) + KEY * key)[..., None]
    lin = np.clip(lin, 0, 1)
    enc = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    return (np.round(enc * 255) / 255).astype(np.float32)


# ------------------------------------------------------------------ methods and metrics

def naive(pixels):
    """The naive method: luminance of the encoded values is height (min-max), Sobel slopes."""
    import numpy as np

    px = pixels[..., :3] if pixels.shape[2] >= 3 else pixels[..., :1]
    y = px @ np.array([0.2126, 0.7152, 0.0722]) if px.shape[2] == 3 else px[..., 0]
    y = y.astype(np.float64)
    depth = (y.max() - y) / max(np.ptp(y), 1e-12)
    return depth, sobel_slopes(depth)


def sobel_slopes(depth):
    """(dz/ds, dz/dt) of z = 1 - depth at unit depth scale by wrapped Sobel filters (the naive
    method's operator; mrtool's own is central differences, docs/conventions.md)."""
    from scipy import ndimage

    h, w = depth.shape
    # Sobel / 8 is the derivative per texel; t grows towards row - 1.
    p = -ndimage.sobel(depth, axis=1, mode="wrap") / 8 * w
    q = ndimage.sobel(depth, axis=0, mode="wrap") / 8 * h
    return p, q


def mrtool_method(pixels, preset=None, detail=None, levels=255, light=None):
    from mrtool import derive as dv
    from mrtool import maps

    d, _ = dv.derive(pixels, levels=levels, preset=preset, detail=detail, depth_scale=1.0, light=light)
    return d, maps.depth_slopes(d, 1.0)


def pearson(a, b):
    import numpy as np

    a = np.asarray(a, np.float64).ravel()
    b = np.asarray(b, np.float64).ravel()
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / den if den > 0 else 0.0


def best_scale_error(slopes, ref):
    """(mean angular error in degrees, scale) of normals of ``scale * slopes`` against the unit
    normals ``ref``, at the best scale (golden-section search on log scale)."""
    import numpy as np

    from mrtool.derive import minimise_1d
    from mrtool.maps import normals_from_slopes

    p, q = slopes
    ref = np.asarray(ref, np.float64)

    def err(ls):
        s = math.exp(ls)
        n = normals_from_slopes(p * s, q * s).astype(np.float64)
        return float(np.degrees(np.arccos(np.clip((n * ref).sum(-1), -1, 1))).mean())

    best = minimise_1d(err, math.log(1e-4), math.log(10.0), grid_points=21, iterations=20)
    return err(best), math.exp(best)


# ------------------------------------------------------------------ the benchmark

def _load_real(root):
    import numpy as np

    from mrtool import derive as dv
    from mrtool import io, maps

    sets = {}
    for name, (folder, photo, (hfile, hch), nfile) in REAL_SETS.items():
        base = os.path.join(root, folder)
        if not os.path.isdir(base):
            continue
        img = io.read_image(os.path.join(base, photo))
        himg = io.read_image(os.path.join(base, hfile))
        height = himg.channel(hch) if hch else himg.pixels[..., :3].mean(axis=2)
        nimg = io.read_image(os.path.join(base, nfile))
        n = maps.decode_normal(nimg.pixels[..., :3])
        agree = dv.compare_normal_depth(n, 1.0 - height)  # measure the green convention
        n = maps.convert_convention(n, agree["green"] if agree["green"] != "unknown" else "opengl", "opengl")
        sets[name] = {"pixels": img.pixels, "height": height.astype(np.float32), "normal": n, "green": agree["green"],
                      "lum": dv.luminance(img.pixels, levels=255)}
    return sets


def _score(method_out, truth_depth, ref_normals):
    d, slopes = method_out
    corr = pearson(d, truth_depth)
    err, scale = best_scale_error(slopes, ref_normals)
    return corr, err


def _timing(pixels, quick):
    """Seconds (wall, process) of the library derive at 2048x2048 (the photo tiled), and of the
    whole command (read, derive, write depth and normal 16-bit TIFFs) on that file."""
    import tempfile

    import numpy as np

    from mrtool import derive as dv
    from mrtool import io
    from mrtool.tasks import derive as task

    reps = 4 if pixels.shape[0] < 2048 else 1
    big = np.tile(pixels, (reps, reps, 1))[:2048, :2048] if not quick else pixels
    dv.derive(big[:64, :64], levels=255)  # warm the imports
    best_w = best_p = math.inf
    for _ in range(1 if quick else 3):
        t0, c0 = time.perf_counter(), time.process_time()
        dv.derive(big, levels=255, depth_scale=0.05)
        best_w = min(best_w, time.perf_counter() - t0)
        best_p = min(best_p, time.process_time() - c0)
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "photo.png")
        io.write_image(src, big, bits="8")
        t0, c0 = time.perf_counter(), time.process_time()
        task.derive(src, depth=os.path.join(tmp, "d.tif"), normal=os.path.join(tmp, "n.tif"), bits="16")
        cw, cp = time.perf_counter() - t0, time.process_time() - c0
    return big.shape[:2], (best_w, best_p), (cw, cp)


def _plot(real, results, path):
    """One row per real set: photo | artist height | naive height | mrtool height | artist normal |
    mrtool normal, written with mrtool.io as a JPEG (no plotting library needed)."""
    import numpy as np

    from mrtool import derive as dv
    from mrtool import io

    rows = []
    for name, s in real.items():
        best = results[name]["best_preset"]
        d, _ = dv.derive(s["pixels"], levels=255, preset=best, light=results[name].get("light"))
        n = dv.normals(d, results[name]["best_scale"])
        nd, _ = naive(s["pixels"])
        px = s["pixels"][..., :3] if s["pixels"].shape[2] >= 3 else np.repeat(s["pixels"][..., :1], 3, 2)
        grey = lambda a: np.repeat(np.clip(a, 0, 1)[..., None], 3, axis=2)  # noqa: E731
        tiles = [px, grey(s["height"]), grey(1 - nd), grey(1 - d), (s["normal"] + 1) / 2, (n + 1) / 2]
        gap = np.ones((px.shape[0], 4, 3), np.float32)
        row = []
        for t in tiles:
            row += [t.astype(np.float32), gap]
        rows.append(np.concatenate(row[:-1], axis=1))
        rows.append(np.ones((4, rows[-1].shape[1], 3), np.float32))
    sheet = np.concatenate(rows[:-1], axis=0)
    if sheet.shape[0] > 1024:  # keep docs/ small: 2x2 box downsampling
        h2, w2 = sheet.shape[0] // 2 * 2, sheet.shape[1] // 2 * 2
        sheet = sheet[:h2, :w2].reshape(h2 // 2, 2, w2 // 2, 2, 3).mean(axis=(1, 3))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    io.write_image(path, np.clip(sheet, 0, 1), bits="8")
    return path


def run(quick: bool = False) -> str:
    import numpy as np

    from mrtool import derive as dv
    from mrtool import synth

    lines = ["## derive: photo -> depth and normals", ""]
    # (a) synthetic truth
    size = 128 if quick else 256
    kinds = SYNTH_KINDS[:2] if quick else SYNTH_KINDS
    lines += [f"### (a) synthetic photographs ({size}x{size}, 8-bit sRGB, rendered at depth scale {PHOTO_DEPTH_SCALE})",
              "",
              "Albedo noise x (sky light x horizon visibility + soft key light from the upper left). Depth: Pearson "
              "correlation of the derived depth with the true depth (1 is perfect). Normals: mean angular error "
              "(degrees) against the true normals, each method at its best-fitting depth scale; 'flat' is the "
              "error of a flat map.", "",
              "'light' is the default with `--light 135` (the key light's known azimuth).", "",
              "| height field | naive corr | default corr | best preset | best corr | light corr | flat err | naive err | "
              "default err | best err | light err |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    presets = list(dv.PRESETS)
    for kind in kinds:
        truth = synth.synth(kind, size, seed=1)
        photo = synth_photo(truth, seed=2)
        from mrtool import maps

        ref = maps.normals_from_depth(truth, PHOTO_DEPTH_SCALE)
        flat = float(np.degrees(np.arccos(np.clip(ref[..., 2], -1, 1))).mean())
        nc, ne = _score(naive(photo), truth, ref)
        scores = {p: _score(mrtool_method(photo, p), truth, ref) for p in presets}
        best = max(presets, key=lambda p: scores[p][0])
        lc, le = _score(mrtool_method(photo, light=KEY_AZIMUTH_DEG), truth, ref)
        lines.append(f"| {kind} | {nc:.3f} | {scores['default'][0]:.3f} | {best} | {scores[best][0]:.3f} | {lc:.3f} | "
                     f"{flat:.2f} | {ne:.2f} | {scores['default'][1]:.2f} | {scores[best][1]:.2f} | {le:.2f} |")

    # (b) real sets
    root, label = data_root()
    real = _load_real(root)
    lines += ["", f"### (b) real sets ({label})", "",
              "Height: Pearson correlation of the derived height with the artist's height map. Normals: mean angular "
              "error (degrees) against the artist's normal map, green convention measured with `info --against`, each "
              "method at its best depth scale. These three sets are the fixtures, left out of the corpus's "
              "splits: the presets never saw them. Rows with `--light` use the photo's key "
              "light (judged by eye); their numbers sit in the default's columns.", "",
              "| set | green | naive corr | default corr | best preset | best corr | flat err | naive err | "
              "default err | best err |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    results = {}
    beaten = []
    for name, s in real.items():
        truth = 1.0 - s["height"]
        ref = s["normal"]
        flat = float(np.degrees(np.arccos(np.clip(ref[..., 2], -1, 1))).mean())
        nc, ne = _score(naive(s["pixels"]), truth, ref)
        scores = {p: _score(mrtool_method(s["pixels"], p), truth, ref) for p in presets}
        best = max(presets, key=lambda p: scores[p][0])
        d_best, slopes_best = mrtool_method(s["pixels"], best)
        _, best_scale = best_scale_error(slopes_best, ref)
        results[name] = {"best_preset": best, "best_scale": best_scale}
        dc, de = scores["default"]
        bc, be = scores[best]
        beaten.append((name, dc > nc and de < ne and bc > nc and be < ne))
        lines.append(f"| {name} | {s['green']} | {nc:.3f} | {dc:.3f} | {best} | {bc:.3f} | {flat:.2f} | "
                     f"{ne:.2f} | {de:.2f} | {be:.2f} |")
        if name in REAL_LIGHTS:
            az = REAL_LIGHTS[name]
            for p in ("default", best):
                c, e = _score(mrtool_method(s["pixels"], p, light=az), truth, ref)
                lines.append(f"| {name}, {p} `--light {az:g}` | | | {c:.3f} | | | | | {e:.2f} | |")
                if p == best:
                    results[name]["light"] = az
    lines += ["", "Beats the naive method (default and best preset, height and normals): "
              + ", ".join(f"{n} {'yes' if ok else '**no**'}" for n, ok in beaten) + "."]

    # (c) the corpus, when it has been built (tools/corpus.py)
    if corpus_manifest() and os.path.isdir(os.path.join(corpus_root(), "sets")):
        corpus_res = corpus_results(splits=("validate", "test") if quick else SPLITS, limit=8 if quick else None)
        sheet = None
        if not quick:
            from . import figure_path

            sheet = figure_path("derive_corpus.jpg")
            labels = corpus_sheet(sheet)
        lines += corpus_section(corpus_res, sheet)
        if sheet:
            lines += ["", "Rows: " + "; ".join(labels) + "."]
        first = corpus_sets("test")[0][1]
        cw, cc = timing_1024(first)
        lines += ["", f"`derive.derive` at 1024x1024 (the default, best of 3): {cw:.3f} s wall, {cc:.3f} s CPU "
                  "(user + sys, all threads)."]
    else:
        lines += ["", "### (c) the corpus", "", "Not built here: run `make corpus` (tools/corpus.py) for the tables "
                  "of docs/derive.md."]

    # timing
    if real:
        first = next(iter(real.values()))["pixels"]
        shape, (lw, lp), (cw, cp) = _timing(first, quick)
        lines += ["", f"### time ({shape[1]}x{shape[0]})", "",
                  "| what | wall s | process s |", "| --- | --- | --- |",
                  f"| `derive.derive` (luminance, bands, normalisation, normals; best of 3) | {lw:.3f} | {lp:.3f} |",
                  f"| whole task: read 8-bit PNG, derive, write 16-bit depth + normal TIFF | {cw:.3f} | {cp:.3f} |",
                  "", "Process time counts all threads (the FFTs use every core)."]
        if not quick:
            from . import figure_path

            plot = _plot(real, results, figure_path("derive.jpg"))
            if plot:
                labels = []
                for k in real:
                    light = results[k].get("light")
                    labels.append(f"{k} ({results[k]['best_preset']}" + ("" if light is None else f", --light {light:g}") + ")")
                lines += ["", "Rows: " + ", ".join(labels) + ". Columns: photo | artist height | naive height | "
                          "mrtool height | artist normal | mrtool normal (OpenGL, at its best depth scale).", "",
                          "![photo, artist height, naive height, mrtool height, artist normal, mrtool normal]"
                          "(bench/derive.jpg)"]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ the corpus (issue 12)

#: mrtool's default before the corpus (issue 6): four bands of linear luminance, weights fitted on
#: the three fixture sets; in the eight-band notation (``HEIGHT_SIGMA_TILE``) each weight covers
#: two bands. Kept here only to measure it.
ISSUE6_DEFAULT = ((0,) * 8, (0,) * 8, (0.01, 0.01, 0.15, 0.15, 0.52, 0.52, 1, 1), (0,) * 8, (0,) * 8, (0,) * 8)
#: Test sets shown on the contact sheet (fixed, picked to cover the material groups).
SHEET_SETS = 8
#: Texels skipped in the normal comparison (every 2nd row and column: 16k of 65k at 256).
NORMAL_STRIDE = 2
SPLITS = ("train", "validate", "test")


def corpus_root():
    """The corpus folder (tools/corpus.py's ROOT): $MRTOOL_CORPUS, else .corpus/ in the repository."""
    return os.environ.get("MRTOOL_CORPUS") or os.path.join(_repo_root(), ".corpus")


def corpus_manifest():
    """tools/corpus_manifest.json as a dict, or None."""
    import json

    path = os.path.join(_repo_root(), "tools", "corpus_manifest.json")
    if not os.path.exists(path):
        return None
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def corpus_sets(split, size=256):
    """[(manifest record, photo, height white = high, normal OpenGL or None)] of a split."""
    from mrtool import io, maps

    m = corpus_manifest()
    folder = os.path.join(corpus_root(), "sets", str(size), split)
    out = []
    for rec in m["sets"] if m else ():
        if rec["split"] != split:
            continue
        base = os.path.join(folder, rec["file"])
        if not os.path.exists(base + "_height.png"):
            continue
        photo = io.read_image(base + "_photo.png").pixels[..., :3]
        height = io.read_image(base + "_height.png").pixels[..., 0]
        n = None
        if rec.get("green") in ("opengl", "directx") and os.path.exists(base + "_normal.png"):
            n = maps.convert_convention(maps.decode_normal(io.read_image(base + "_normal.png").pixels[..., :3]),
                                        rec["green"], "opengl")
        out.append((rec, photo, height, n))
    return out


def preset_for_group(group):
    """The preset fitted on a material group, else "default"."""
    from mrtool import derive as dv

    names = {"brick": "bricks"}
    name = names.get(group, group)
    return name if name in dv.PRESETS and name != "default" else "default"


def _corpus_methods(photo):
    """{method: height (white = high)} of one photo: the naive baselines and mrtool's."""
    from mrtool import derive as dv

    chans = dv.colour_channels(photo, levels=255)
    return {
        "grey": chans[..., 0],
        "luminance": dv.luminance(photo, levels=255),
        "issue6": dv.height_signal(chans, ISSUE6_DEFAULT),
        "mrtool": 1.0 - dv.derive(photo, levels=255)[0],
    }


def _normal_error(height, ref):
    """Mean angular error (degrees) of the normals of a height (white = high) against ``ref`` at
    the best depth scale, on every NORMAL_STRIDE-th texel."""
    from mrtool import maps

    p, q = maps.depth_slopes(1.0 - height, 1.0)
    sub = (slice(None, None, NORMAL_STRIDE), slice(None, None, NORMAL_STRIDE))
    return best_scale_error((p[sub], q[sub]), ref[sub])[0]


def corpus_results(splits=SPLITS, normals_for=("validate", "test"), limit=None):
    """Per split: list of per-set dicts (name, group, r of each method, preset r, normal errors)."""
    import numpy as np

    from mrtool import derive as dv

    out = {}
    for split in splits:
        rows = []
        sets = corpus_sets(split)
        if limit:
            sets = sets[:: max(1, len(sets) // limit)][:limit]
        for rec, photo, height, n in sets:
            hs = _corpus_methods(photo)
            row = {"name": rec["name"], "group": rec["group"], "r": {k: pearson(v, height) for k, v in hs.items()}}
            preset = preset_for_group(rec["group"])
            row["preset"] = preset
            row["r"]["preset"] = row["r"]["mrtool"] if preset == "default" else pearson(
                1.0 - dv.derive(photo, levels=255, preset=preset)[0], height)
            if split in normals_for and n is not None:
                row["normal_naive"] = _normal_error(hs["grey"], n)
                row["normal_mrtool"] = _normal_error(hs["mrtool"], n)
                row["normal_flat"] = float(np.degrees(np.arccos(np.clip(n[..., 2], -1, 1))).mean())
            rows.append(row)
        out[split] = rows
    return out


def _summary(rows, key):
    import numpy as np

    r = np.array([x["r"][key] for x in rows])
    g = np.array([x["r"]["grey"] for x in rows])
    lum = np.array([x["r"]["luminance"] for x in rows])
    return (f"{r.mean():.3f} | {np.median(r):.3f} | " + ("–" if key == "grey" else f"{(r > g).mean():.0%}") + " | "
            + ("–" if key == "luminance" else f"{(r > lum).mean():.0%}"))


def corpus_section(results, sheet_path=None):
    """Markdown tables of ``corpus_results``."""
    import numpy as np

    m = corpus_manifest()
    lines = ["", f"### (c) the corpus: {len(m['sets'])} game materials with the artists' heights (tools/corpus.py)", "",
             "Pearson r of each method's height with the artist's height map, per set at 256x256; mean, median "
             "and the share of sets where the method beats the sRGB grey value and linear luminance. Splits: "
             "**train** = nexuiz + ufoai (weights fitted here), **validate** = redeclipse (channels and the "
             "edge-preserving step chosen here), **test** = cube2 (only reported). Packages: "
             + ", ".join(f"{p['package']} {p['version']}" for p in m["packages"]) + ".", "",
             "| split | sets | method | mean r | median r | beats grey | beats luminance |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    labels = {"grey": "sRGB grey value (naive)", "luminance": "linear luminance (naive)",
              "issue6": "mrtool before (issue 6 default)", "mrtool": "**mrtool default**",
              "preset": "mrtool, preset of the set's group"}
    for split, rows in results.items():
        if not rows:
            continue
        for key, label in labels.items():
            lines.append(f"| {split} | {len(rows)} | {label} | {_summary(rows, key)} |")
    lines += ["", "Per material group (validate + test; groups from the set names, presets fitted on the "
              "group's train sets):", "",
              "| group | sets | grey mean r | mrtool default | its preset | preset |", "| --- | --- | --- | --- | --- | --- |"]
    rows = [x for s in ("validate", "test") for x in results.get(s, [])]
    for group in sorted({x["group"] for x in rows}):
        g = [x for x in rows if x["group"] == group]
        lines.append(f"| {group} | {len(g)} | {np.mean([x['r']['grey'] for x in g]):.3f} | "
                     f"{np.mean([x['r']['mrtool'] for x in g]):.3f} | {np.mean([x['r']['preset'] for x in g]):.3f} | "
                     f"{g[0]['preset']} |")
    lines += ["", "Normals: mean angular error (degrees) against the artist's normal map (green convention per "
              "set measured as `info --against` does), each method at its best depth scale; naive = the grey "
              "value as height with Sobel normals.", "",
              "| split | sets | flat | naive | mrtool | mrtool beats naive |", "| --- | --- | --- | --- | --- | --- |"]
    for split, rows in results.items():
        rs = [x for x in rows if "normal_mrtool" in x]
        if rs:
            nv = np.array([x["normal_naive"] for x in rs])
            mt = np.array([x["normal_mrtool"] for x in rs])
            fl = np.array([x["normal_flat"] for x in rs])
            lines.append(f"| {split} | {len(rs)} | {fl.mean():.2f} | {nv.mean():.2f} | {mt.mean():.2f} | "
                         f"{(mt < nv).mean():.0%} |")
    if sheet_path:
        lines += ["", f"Contact sheet, {SHEET_SETS} test sets (cube2, never fitted on): photo | artist height | "
                  "naive (grey value) | mrtool default. Per-set r in the row labels below.", "",
                  "![photo, artist height, naive, mrtool for 8 test sets](bench/derive_corpus.jpg)"]
    return lines


def corpus_sheet(path):
    """photo | artist | naive | mrtool for SHEET_SETS test sets spread over the split; returns the
    row labels (name, naive r, mrtool r)."""
    import numpy as np

    from mrtool import derive as dv
    from mrtool import io

    sets = corpus_sets("test")
    pick = sets[:: max(1, len(sets) // SHEET_SETS)][:SHEET_SETS]
    rows, labels = [], []

    def grey(a):
        a = (a - a.min()) / max(float(np.ptp(a)), 1e-12)
        return np.repeat(a[..., None], 3, axis=2).astype(np.float32)

    for rec, photo, height, _ in pick:
        naive_h = dv.colour_channels(photo, channels=("grey",))[..., 0]
        ours = 1.0 - dv.derive(photo, levels=255)[0]
        gap = np.ones((photo.shape[0], 4, 3), np.float32)
        rows.append(np.concatenate([photo, gap, grey(height), gap, grey(naive_h), gap, grey(ours)], axis=1))
        rows.append(np.ones((4, rows[-1].shape[1], 3), np.float32))
        labels.append(f"{rec['name'].rsplit('/', 1)[-1]} (naive {pearson(naive_h, height):.2f}, "
                      f"mrtool {pearson(ours, height):.2f})")
    sheet = np.concatenate(rows[:-1], axis=0)
    h2, w2 = sheet.shape[0] // 2 * 2, sheet.shape[1] // 2 * 2
    sheet = sheet[:h2, :w2].reshape(h2 // 2, 2, w2 // 2, 2, 3).mean(axis=(1, 3))
    io.write_image(path, np.clip(sheet, 0, 1), bits="8")
    return labels


def timing_1024(photo):
    """(wall s, CPU s = user + sys of this process) of ``derive.derive`` on a 1024x1024 photo,
    best of 3."""
    import numpy as np

    from mrtool import derive as dv

    big = np.tile(photo, (1024 // photo.shape[0] + 1, 1024 // photo.shape[1] + 1, 1))[:1024, :1024]
    dv.derive(big[:64, :64], levels=255)
    best_w = best_c = math.inf
    for _ in range(3):
        t0, c0 = time.perf_counter(), os.times()
        dv.derive(big, levels=255)
        c1 = os.times()
        best_w = min(best_w, time.perf_counter() - t0)
        best_c = min(best_c, (c1.user - c0.user) + (c1.system - c0.system))
    return best_w, best_c
