"""Candidate cues and pipeline variants for mrtool.derive, measured on the corpus (tools/corpus.py)
and not shipped.

    python tools/derive_probes.py [--root .corpus] [--out tools/derive_probes.json]

Each is measured as tools/fit_derive.py measures candidates: band weights fitted on the train
split (mean per-set Pearson r, closed form), scored on validation; the test split is not read.
docs/derive.md ("Also measured") gives the numbers and what they mean.

- **edges**: polarity-free channels (how much the photo changes around a texel: |grad log
  luminance|, |grad R, G, B|, |log luminance - its blur at 1 texel|), whose fitted bands say
  "grooves are where the photo has edges", whichever way the mortar is lit. Also: does the sign of
  the edge estimate's correlation with the log-luminance estimate tell which way up a set is?
- **normals**: do the artists' heights agree with their own normal maps? (the correlation of the
  normal map's x slope with the height's; negative: the height map is upside down against its
  normals). If the validation sets that the default gets upside down were labelled so, orienting
  each height by its normals would be a fix of the corpus, not of derive.
- **edge distance**: how far a texel is from the photo's strongest edges (the square root of the
  wrapped Euclidean distance to the texels whose |grad log luminance| is in the top 30 % or 15 %):
  stones, bricks and tiles are plateaus between grooves, and distance from an edge says so whichever
  way the mortar is lit. Fitted alone, next to log luminance, and as a polarity vote (flip the log
  estimate where it anti-correlates with the distance estimate).
- **ceiling**: how far any one set's best band weights (the per-set optimum of the same linear
  model, fitted on that set's own height: an oracle, not a method) would take the mean r, for log
  luminance's 8 bands and for all of derive's channels; against it, the one weight vector that
  ships. Says how much a photo-dependent choice of weights could gain at most; the same fitted on
  one half of each validation photo and scored on the other (so that the oracle cannot merely
  overfit a set); and one photo-dependent choice: the mean of the sign-aligned best weights of the
  K train sets nearest in band energies (log energy of every band of every channel, relative to
  the log channel's mean), blended with the shipped vector.
- **top light**: hand-made game textures often carry light from the top baked in; the regularised
  shape-from-shading of ``mrtool.derive.shading_signal`` at fixed azimuths (90 = from the top, 0,
  45, 135) as extra channels, signs and weights fitted on train.
- **pipeline**: the shipped pipeline (fitted default, guided filter, clip) with other clip
  percentiles, with a median filter before, after or instead of the guided filter, and with the
  guided filter's radius following the photo's feature scale (the power-weighted mean frequency of
  its log luminance, relative to the validation median).
- **key light sign**: does a key light baked into the photo tell which way up its relief is? The
  photo deconvolved as lit from above, once with dark = deep and once with dark = high; flip the
  estimate where the second has the sparser gradient by a margin fitted on train.
- **compressed slopes**: the normals of derive's depth with their slopes compressed (steep plateau
  edges less steep against the rest; scale-free: relative to the median slope), against the
  artists' normal maps at each method's best depth scale, as ``mrtool bench derive`` scores normals;
  and the same depth's slopes by Sobel (the naive method's operator) instead of central differences,
  and the normals of the height before the plateau step.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)

#: Blur (texels) under the |log luminance - blur| channel: the texel-scale detail.
DETAIL_SIGMA_TEXELS = 1.0
#: Shares of texels, strongest |grad log luminance| first, that count as edges for the distance channels.
EDGE_SHARES = (0.30, 0.15)
#: Blur (texels) of log luminance before its gradient for the edge-distance channels.
EDGE_SIGMA_TEXELS = 1.0
#: Neighbours and blends tried for the nearest-train-sets weights of the ceiling probe.
KNN_K = (10, 30, 100)
KNN_BLEND = (0.3, 0.6, 1.0)
#: Azimuths (degrees, counter-clockwise from +s) of the fixed-light shading channels.
LIGHT_AZIMUTHS = (90.0, 0.0, 45.0, 135.0)
#: Thresholds tried for "upside down when corr(log estimate, edge estimate) < threshold".
FLIP_THRESHOLDS = (-0.2, -0.1, 0.0, 0.1)
#: Low clip percentiles tried (the high one is 100 - low); mrtool.derive.DEPTH_PERCENTILES ships.
CLIP_LOWS = (0.0, 0.1, 0.5, 1.0, 2.0, 5.0)
#: Median filter sizes (texels) tried.
MEDIAN_SIZES = (3, 5, 7)
#: Slope compressions tried: g -> g / (1 + g / (k median g)) for these k, and g -> g (g / median)^-gamma.
COMPRESS_K = (1.0, 2.0, 4.0, 8.0)
COMPRESS_GAMMA = (0.3, 0.5)
#: Multiples of the shipped guided-filter radius at the median feature frequency.
RADIUS_SCALES = (0.5, 1.0, 2.0)
#: Key-light sign probe: light azimuths (degrees, the upper half: the prior says light comes from
#: above) and shading strengths (beta / alpha, texels) of the two deconvolutions compared.
SIGN_AZIMUTHS = (45.0, 90.0, 135.0)
SIGN_STRENGTHS = (0.25, 0.5, 1.0, 2.0, 4.0)
#: A set "has a key light" when its log luminance correlates with the artist's relief's shading
#: (its slopes along s and t, as one vector) by more than this.
LIT_CORRELATION = 0.2
#: Margins tried for "flip when the flipped deconvolution is sparser by more than this".
SIGN_MARGINS = (0.0, 0.001, 0.002, 0.005, 0.01, 0.02)


def _grad_sq(x):
    import numpy as np

    gx = (np.roll(x, -1, 1) - np.roll(x, 1, 1)) * 0.5
    gy = (np.roll(x, -1, 0) - np.roll(x, 1, 0)) * 0.5
    return gx * gx + gy * gy


def edge_channels(photo):
    """(H, W, 4): log luminance, |grad log luminance|, |grad RGB| (encoded values), |log luminance
    - its Gaussian blur at DETAIL_SIGMA_TEXELS| (all wrapped)."""
    import numpy as np

    from mrtool import derive as dv

    log = dv.colour_channels(photo, levels=255, channels=("log",))[..., 0].astype(np.float64)
    rgb = np.asarray(photo, np.float64)[..., :3]
    h, w = log.shape
    f2 = np.fft.fftfreq(h)[:, None] ** 2 + np.fft.fftfreq(w)[None, :] ** 2
    blur = np.real(np.fft.ifft2(np.fft.fft2(log) * np.exp(-2 * np.pi**2 * DETAIL_SIGMA_TEXELS**2 * f2)))
    return np.stack([log, np.sqrt(_grad_sq(log)), np.sqrt(sum(_grad_sq(rgb[..., c]) for c in range(3))),
                     np.abs(log - blur)], axis=-1)


def wrapped_distance(mask):
    """Euclidean distance (texels) of every texel to the nearest True texel of ``mask``, on the torus
    (the map tiled 3 x 3 and the centre kept: no distance on a 256 map exceeds a tile)."""
    import numpy as np
    from scipy import ndimage

    h, w = mask.shape
    return ndimage.distance_transform_edt(~np.tile(mask, (3, 3)))[h:2 * h, w:2 * w]


def distance_channels(photo):
    """(H, W, 1 + len(EDGE_SHARES)): log luminance and sqrt(distance to the edges) per share."""
    import numpy as np
    from scipy import ndimage

    from mrtool import derive as dv

    log = dv.colour_channels(photo, levels=255, channels=("log",))[..., 0].astype(np.float64)
    g = np.sqrt(_grad_sq(ndimage.gaussian_filter(log, EDGE_SIGMA_TEXELS, mode="wrap")))
    out = [log]
    for share in EDGE_SHARES:
        out.append(np.sqrt(wrapped_distance(g >= np.quantile(g, 1.0 - share))))
    return np.stack(out, axis=-1)


def light_channels(photo):
    """(H, W, 1 + len(LIGHT_AZIMUTHS)): log luminance and its shading integrated from each azimuth."""
    import numpy as np

    from mrtool import derive as dv

    log = dv.colour_channels(photo, levels=255, channels=("log",))[..., 0]
    return np.stack([log] + [dv.shading_signal(log, az) for az in LIGHT_AZIMUTHS], axis=-1)


def _stats(items, channels):
    import fit_derive as fd
    import numpy as np

    from mrtool import derive as dv

    gs, cs, base = [], [], []
    for _rec, photo, height in items:
        g, c = fd.channel_stats(channels(photo), height, dv.fundamental_period(photo))
        gs.append(g)
        cs.append(c)
        base.append(fd.baseline_rs(photo, height))
    return np.array(gs), np.array(cs), np.array(base)


def _fit_table(tr, va, names, combos, log):
    import fit_derive as fd

    rows, fits = {}, {}
    for combo in combos:
        w = fd.fit_mean_r(tr[0], tr[1], mask=fd.channel_mask(combo, names))
        st = fd.summary(fd.mean_r(w, tr[0], tr[1]), tr[2])
        sv = fd.summary(fd.mean_r(w, va[0], va[1]), va[2])
        key = "+".join(combo)
        rows[key] = {"train": st, "validate": sv}
        fits[key] = w
        log(f"  {key:28s} train mean {st['mean']:.3f}  validate mean {sv['mean']:.3f} median {sv['median']:.3f} "
            f"beats grey {sv['beats_grey']:.0%}")
    return rows, fits


def probe_edges(train, validate, log=print):

    names = ["log", "grad_log", "grad_rgb", "detail"]
    tr, va = _stats(train, edge_channels), _stats(validate, edge_channels)
    combos = [("log",), ("log", "grad_log"), ("log", "grad_rgb"), ("log", "detail"),
              ("log", "grad_log", "grad_rgb", "detail"), ("grad_log",), ("grad_rgb",), ("detail",)]
    rows, fits = _fit_table(tr, va, names, combos, log)
    out = {"fits": rows, "flip": {}}
    # Which way up: flip the log estimate where it anti-correlates with the edge estimate.
    for edge in ("grad_log", "detail"):
        for split, row in _flip_rows(fits["log"], fits[edge], {"train": tr, "validate": va}).items():
            out["flip"][f"{edge}/{split}"] = row
            log(f"  flip by {edge:8s} on {split:8s}: mean r {row['mean_r']:.3f} (oracle {row['oracle']:.3f}); "
                + ", ".join(f"below {th:g}: {row[f'flip_below_{th:g}']['mean_r']:.3f}" for th in FLIP_THRESHOLDS))
    return out


def _flip_rows(wl, we, split_stats):
    """Which way up by a second estimate: mean r of the log estimate ``wl`` with each set flipped
    where it anti-correlates (below each of FLIP_THRESHOLDS) with the estimate ``we``."""
    import fit_derive as fd
    import numpy as np

    out = {}
    for split, (G, c, _) in split_stats.items():
        r = fd.mean_r(wl, G, c)

        def q(a, b, G=G):
            return np.einsum("i,nij,j->n", a, G, b)

        he = q(wl, we) / np.sqrt(np.maximum(q(wl, wl) * q(we, we), 1e-300))
        row = {"mean_r": float(r.mean()), "oracle": float(np.abs(r).mean())}
        for th in FLIP_THRESHOLDS:
            flip = he < th
            row[f"flip_below_{th:g}"] = {"mean_r": float(np.where(flip, -r, r).mean()), "flipped": float(flip.mean())}
        out[split] = row
    return out


def probe_distance(train, validate, log=print):
    import fit_derive as fd

    names = ["log"] + [f"dist{share:g}" for share in EDGE_SHARES]
    tr, va = _stats(train, distance_channels), _stats(validate, distance_channels)
    combos = [("log",)] + [(n,) for n in names[1:]] + [("log", n) for n in names[1:]] + [tuple(names)]
    rows, fits = _fit_table(tr, va, names, combos, log)
    # the polarity-free fit (what derive ships) of log alone and next to the distances
    for combo in (("log",), tuple(names)):
        w = fd.fit_mean_r(tr[0], tr[1], mask=fd.channel_mask(combo, names), objective="abs_r")
        sv = fd.summary(fd.mean_r(w, va[0], va[1]), va[2])
        rows["+".join(combo) + " (abs_r)"] = {"train": fd.summary(fd.mean_r(w, tr[0], tr[1]), tr[2]), "validate": sv}
        log(f"  {'+'.join(combo) + ' (abs_r)':28s} validate mean {sv['mean']:.3f} median {sv['median']:.3f}")
    out = {"fits": rows, "flip": {}}
    for n in names[1:]:
        out["flip"][n] = _flip_rows(fits["log"], fits[n], {"train": tr, "validate": va})
        v = out["flip"][n]["validate"]
        log(f"  flip by {n}: validate mean r {v['mean_r']:.3f} (oracle {v['oracle']:.3f}); " + ", ".join(
            f"below {th:g}: {v[f'flip_below_{th:g}']['mean_r']:.3f}" for th in FLIP_THRESHOLDS))
    return out


def _best_weights(G, c):
    """Each set's best weights for its bands (G^+ c, unit length; zeros where a set has none)."""
    import numpy as np

    w = np.array([np.linalg.pinv(Gi, rcond=1e-10, hermitian=True) @ ci for Gi, ci in zip(G, c, strict=True)])
    n = np.linalg.norm(w, axis=1, keepdims=True)
    return np.where(n > 0, w / np.where(n > 0, n, 1.0), 0.0)


def _per_set_r(W, G, c):
    """Pearson r of each set's estimate with its height when set n weighs its bands by W[n]
    (``fit_derive.mean_r`` is the same for one weight vector shared by all sets)."""
    import numpy as np

    return np.einsum("ni,ni->n", W, c) / np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", W, G, W), 1e-300))


def _held_out_halves(items, w_global):
    """Per set: (r on one half of the photo of the weights fitted on the other half, r there of
    ``w_global``), averaged over the two halves (top / bottom), log luminance's 8 bands."""
    import numpy as np

    from mrtool import derive as dv
    from mrtool.bench.derive import pearson

    out = []
    for _rec, photo, height in items:
        bands = dv.height_bands(dv.colour_channels(photo, levels=255, channels=("log",)),
                                period=dv.fundamental_period(photo)).astype(np.float64)
        y = height.astype(np.float64)
        half = bands.shape[0] // 2
        pair = []
        for fit, score in ((slice(0, half), slice(half, None)), (slice(half, None), slice(0, half))):
            X, t = bands[fit].reshape(-1, 8), y[fit].ravel()
            w = np.linalg.lstsq(X - X.mean(0), t - t.mean(), rcond=None)[0]
            Xs, ts = bands[score].reshape(-1, 8), y[score].ravel()
            pair.append((pearson(Xs @ w, ts), pearson(Xs @ w_global, ts)))
        out.append(np.mean(pair, axis=0))
    return np.array(out)


def probe_ceiling(root, validate, log=print):
    import fit_derive as fd
    import numpy as np

    from mrtool import derive as dv

    names = list(dv.HEIGHT_CHANNELS)
    stats = {split: fd.split_stats(root, split) for split in ("train", "validate")}
    out = {}
    for split, st in stats.items():
        for combo in (("log",), tuple(names)):
            m = fd.channel_mask(combo, names)
            G, c = st["G"][:, m][:, :, m], st["c"][:, m]
            # the best r of a linear combination of the bands: sqrt(c' G^+ c) (G^+ the pseudo-inverse:
            # bands that a small photo leaves empty make G singular)
            best = _per_set_r(_best_weights(G, c), G, c)
            key = f"{split}/{'+'.join(combo)}"
            out[key] = {"mean": float(best.mean()), "median": float(np.median(best))}
            log(f"  {key:28s} per-set best weights: mean r {best.mean():.3f}, median {np.median(best):.3f}")
    m = fd.channel_mask(("log",), names)
    tr, va = stats["train"], stats["validate"]
    w_global = fd.fit_mean_r(tr["G"], tr["c"], mask=m, objective="abs_r")[m]
    halves = _held_out_halves(validate, w_global)
    out["validate/log held-out halves"] = {"own_half_weights": float(halves[:, 0].mean()),
                                           "shipped_vector": float(halves[:, 1].mean()),
                                           "shipped_vector_sign_oracle": float(np.abs(halves[:, 1]).mean())}
    log(f"  validate/log, weights fitted on the other half of the photo: mean r {halves[:, 0].mean():.3f} "
        f"(the shipped vector {halves[:, 1].mean():.3f}, with each set's sign right {np.abs(halves[:, 1]).mean():.3f})")
    # nearest train sets in band energies: their best weights, signs aligned with the shipped vector
    Gt, ct, Gv, cv = tr["G"][:, m][:, :, m], tr["c"][:, m], va["G"][:, m][:, :, m], va["c"][:, m]
    wt = _best_weights(Gt, ct)
    wt *= np.where(wt @ w_global < 0, -1.0, 1.0)[:, None]

    def energies(G):
        e = np.log(np.maximum(np.einsum("nii->ni", G), 1e-12))
        log_at = names.index("log") * 8
        return e - e[:, log_at:log_at + 8].mean(1, keepdims=True)

    ft, fv = energies(tr["G"]), energies(va["G"])
    mu, sd = ft.mean(0), ft.std(0) + 1e-9
    ft, fv = (ft - mu) / sd, (fv - mu) / sd
    order = np.argsort(((fv[:, None, :] - ft[None, :, :]) ** 2).sum(-1), axis=1)

    knn = {"shipped": float(fd.mean_r(w_global, Gv, cv).mean())}
    for k in KNN_K:
        wk = wt[order[:, :k]].mean(1)
        wk /= np.maximum(np.linalg.norm(wk, axis=1, keepdims=True), 1e-300)
        for blend in KNN_BLEND:
            r = _per_set_r((1 - blend) * w_global[None, :] + blend * wk, Gv, cv)
            knn[f"k{k}_blend{blend:g}"] = float(r.mean())
    out["validate/log nearest train sets"] = knn
    log("  validate/log, weights of the nearest train sets (mean r): " + ", ".join(f"{k} {v:.4f}" for k, v in knn.items()))
    return out


def probe_normals(root, log=print):
    import corpus
    import numpy as np

    from mrtool.bench.derive import pearson

    out = {}
    for split in ("train", "validate"):
        n_sets = disagree = 0
        names = []
        for rec, _photo, height, normal in corpus.load_split(root, split, 256, with_normals=True):
            if normal is None:
                continue
            n_sets += 1
            p = -normal[..., 0] / np.maximum(normal[..., 2], 0.05)
            dh = (np.roll(height, -1, 1) - np.roll(height, 1, 1)) * 0.5
            if pearson(p, dh) < 0:
                disagree += 1
                names.append(rec["name"])
        out[split] = {"sets_with_normals": n_sets, "height_against_normals": disagree, "names": names}
        log(f"  {split}: {disagree} of {n_sets} heights disagree with their own normal maps: {', '.join(names[:8])}")
    return out


def probe_light(train, validate, log=print):
    names = ["log"] + [f"light{az:g}" for az in LIGHT_AZIMUTHS]
    tr, va = _stats(train, light_channels), _stats(validate, light_channels)
    combos = [("log",), ("log", "light90"), ("log", "light0"), ("log", "light90", "light0"), tuple(names), ("light90",)]
    rows, _ = _fit_table(tr, va, names, combos, log)
    return {"fits": rows}


def _gradient_sparsity(h):
    """Mean over root-mean-square of |grad h| (wrapped forward differences): lower is sparser."""
    import numpy as np

    g = np.hypot(np.roll(h, -1, 1) - h, np.roll(h, -1, 0) - h)
    return float(g.mean() / max(float(np.sqrt((g * g).mean())), 1e-30))


def key_light_margin(photo):
    """How much sparser (gradient L1/L2) the photo's relief comes out when it is read as lit from
    above with dark = deep than with dark = high: min over SIGN_AZIMUTHS and SIGN_STRENGTHS of the
    second deconvolution minus the first; negative says "upside down".

    Model: log luminance L = alpha h - beta dh/dl (AO-like darkening plus the key light's shading,
    l the light's direction), so H = K L / (s - i rho k.l) with K the shipped band weights, s = +1
    or -1 and rho = beta / |alpha|. Linear second-order statistics cannot tell s (the photo's
    power spectrum is the same for both, and an even and an odd filter of one photo are exactly
    uncorrelated, which is why the fixed key lights as extra channels added nothing); a sparse
    gradient (plateaus with clean steps) is the higher-order prior that might.
    """
    import math

    import numpy as np

    from mrtool import derive as dv

    chans = dv.colour_channels(photo, levels=255, channels=("log",))
    sig = dv.height_signal(chans, np.asarray(dv.FITTED_LOG_WEIGHTS["default"])[None, :]).astype(np.float64)
    spec = np.fft.fft2(sig - sig.mean())
    ky = np.fft.fftfreq(sig.shape[0])[:, None]
    kx = np.fft.fftfreq(sig.shape[1])[None, :]
    best = {1: math.inf, -1: math.inf}
    for az in SIGN_AZIMUTHS:
        a = math.radians(az)
        kl = 2.0 * np.pi * (kx * math.cos(a) - ky * math.sin(a))  # t grows towards row 0
        for s in best:
            for rho in SIGN_STRENGTHS:
                best[s] = min(best[s], _gradient_sparsity(np.real(np.fft.ifft2(spec / (s - 1j * rho * kl)))))
    return best[-1] - best[1]


def probe_key_light_sign(train, validate, log=print):
    import math

    import numpy as np

    from mrtool import derive as dv
    from mrtool.bench.derive import pearson

    def lit(photo, height):
        """(along s, along t): the photo's log luminance against the shading of the artist's relief
        under a light from +s and from +t (minus its central-difference slopes): > 0, lit from there."""
        log_l = dv.colour_channels(photo, levels=255, channels=("log",))[..., 0]
        h = np.asarray(height, np.float64)
        return (pearson(log_l, -(np.roll(h, -1, 1) - np.roll(h, 1, 1))),
                pearson(log_l, -(np.roll(h, 1, 0) - np.roll(h, -1, 0))))

    def rows(items):
        return np.array([(pearson(1.0 - dv.derive_depth(photo, levels=255), height), key_light_margin(photo),
                          *lit(photo, height)) for _rec, photo, height in items])

    tr, va = rows(train), rows(validate)
    upside_down = va[va[:, 0] < 0]
    strong = np.hypot(upside_down[:, 2], upside_down[:, 3]) > LIT_CORRELATION

    def flipped_mean(r, margin):
        return float(np.where(r[:, 1] < -margin, -r[:, 0], r[:, 0]).mean())

    # "never flip" (an infinite margin) is a candidate too: the fit may say the cue does not pay
    fitted = max((*SIGN_MARGINS, math.inf), key=lambda m: flipped_mean(tr, m))
    out = {"train_mean_r": float(tr[:, 0].mean()), "validate_mean_r": float(va[:, 0].mean()),
           "fitted_margin": None if math.isinf(fitted) else fitted, "margins": {}}
    for m in SIGN_MARGINS:
        flip = va[:, 1] < -m
        out["margins"][f"{m:g}"] = {"train": flipped_mean(tr, m), "validate": flipped_mean(va, m),
                                    "validate_flips": int(flip.sum()),
                                    "validate_right_flips": int((flip & (va[:, 0] < 0)).sum())}
    out["validate_corr_margin_r"] = float(np.corrcoef(va[:, 1], va[:, 0])[0, 1])
    out["validate_upside_down"] = int(len(upside_down))
    out["validate_upside_down_lit"] = int(strong.sum())
    out["validate_upside_down_lit_from_above"] = int((strong & (upside_down[:, 3] > 0)).sum())
    log(f"  validation sets upside down: {len(upside_down)}; with a key light (|corr| > {LIT_CORRELATION:g}): "
        f"{int(strong.sum())}, {out['validate_upside_down_lit_from_above']} of them lit from above")
    log(f"  margin fitted on train: {'never flip' if math.isinf(fitted) else f'{fitted:g}'}; validate mean r {flipped_mean(va, fitted):.4f} "
        f"against {va[:, 0].mean():.4f}")
    for m, row in out["margins"].items():
        log(f"  margin {m}: train {row['train']:.4f}, validate {row['validate']:.4f} "
            f"({row['validate_flips']} flips, {row['validate_right_flips']} of them upside-down sets)")
    return out


def probe_pipeline(validate, log=print):
    import numpy as np
    import scipy.ndimage as ndi

    from mrtool import derive as dv
    from mrtool.bench.derive import pearson

    weights = np.asarray(dv.PRESETS["default"]["weights"])
    sigs, freqs = [], []
    for _rec, photo, height in validate:
        period = dv.fundamental_period(photo)
        chans = dv.colour_channels(photo, levels=255)
        sigs.append((dv.height_signal(chans, weights, period=period), height, period))
        log_l = chans[..., dv.HEIGHT_CHANNELS.index("log")].astype(np.float64)
        power = np.abs(np.fft.fft2(log_l - log_l.mean())) ** 2
        fy, fx = np.meshgrid(np.fft.fftfreq(log_l.shape[0]) * log_l.shape[0],
                             np.fft.fftfreq(log_l.shape[1]) * log_l.shape[1], indexing="ij")
        freqs.append(float((power * np.hypot(fy, fx)).sum() / max(power.sum(), 1e-30)))

    def score(step, percentiles=dv.DEPTH_PERCENTILES):
        return float(np.mean([pearson(1.0 - dv.normalize_depth(step(s, p), percentiles=percentiles, period=p), h)
                              for s, h, p in sigs]))

    def guided(s, p):
        return dv.plateaus(s, period=p)

    out = {"clip": {}, "median": {}, "feature_radius": {"median_frequency": float(np.median(freqs))}}
    fmed = float(np.median(freqs))
    for c in RADIUS_SCALES:
        rs = [pearson(1.0 - dv.normalize_depth(dv.plateaus(s, radius_tile=c * dv.PLATEAU_RADIUS_TILE * fmed / f,
                                                             period=p), period=p), h)
              for (s, h, p), f in zip(sigs, freqs, strict=True)]
        out["feature_radius"][f"{c:g}"] = float(np.mean(rs))
    log(f"  guided radius x median / feature frequency (median {fmed:.1f} cycles per tile): "
        + ", ".join(f"x{c:g} {out['feature_radius'][f'{c:g}']:.4f}" for c in RADIUS_SCALES))
    for lo in CLIP_LOWS:
        out["clip"][f"{lo:g}"] = score(guided, (lo, 100.0 - lo))
    log("  clip percentiles, validate mean r: " + ", ".join(f"{k}: {v:.4f}" for k, v in out["clip"].items()))
    for size in MEDIAN_SIZES:
        def med(x, size=size):
            return ndi.median_filter(x, size=size, mode="wrap")

        row = {"before_guided": score(lambda s, p, m=med: guided(m(s), p)),
               "after_guided": score(lambda s, p, m=med: m(guided(s, p))),
               "instead": score(lambda s, p, m=med: m(s))}
        out["median"][str(size)] = row
        log(f"  median {size}: " + ", ".join(f"{k} {v:.4f}" for k, v in row.items()))
    return out


def probe_slopes(root, log=print):
    import numpy as np

    from mrtool import derive as dv
    from mrtool import maps
    from mrtool.bench import derive as bd

    os.environ["MRTOOL_CORPUS"] = root
    sub = (slice(None, None, bd.NORMAL_STRIDE),) * 2
    errs = {}
    for _rec, photo, _height, n in bd.corpus_sets("validate"):
        if n is None:
            continue
        grey = dv.colour_channels(photo, levels=255)[..., 0]
        errs.setdefault("naive", []).append(bd._normal_error(grey, n))
        d = dv.derive(photo, levels=255, with_normals=False)[0]
        p, q = maps.depth_slopes(d, 1.0)
        g = np.hypot(p, q)
        gm = max(float(np.median(g)), 1e-9)
        gains = {"mrtool": 1.0}
        gains.update({f"k{k:g}": 1.0 / (1.0 + g / (k * gm)) for k in COMPRESS_K})
        gains.update({f"gamma{y:g}": (np.maximum(g, 1e-6 * gm) / gm) ** -y for y in COMPRESS_GAMMA})
        for name, f in gains.items():
            errs.setdefault(name, []).append(bd.best_scale_error(((p * f)[sub], (q * f)[sub]), n[sub])[0])
        ps, qs = bd.sobel_slopes(d)
        errs.setdefault("sobel", []).append(bd.best_scale_error((ps[sub], qs[sub]), n[sub])[0])
        # the height before the plateau step (which flattens speckle the artists' normals may keep)
        pr, qr = maps.depth_slopes(dv.derive(photo, levels=255, plateau=False, with_normals=False)[0], 1.0)
        errs.setdefault("no_plateau", []).append(bd.best_scale_error((pr[sub], qr[sub]), n[sub])[0])
    naive = np.array(errs["naive"])
    out = {name: {"mean_error_deg": float(np.mean(v)), "beats_naive": float(np.mean(np.array(v) < naive))}
           for name, v in errs.items() if name != "naive"}
    out["naive"] = {"mean_error_deg": float(naive.mean()), "sets": len(naive)}
    log("  validate normals (mean error, beats naive): " + ", ".join(
        f"{k} {v['mean_error_deg']:.2f} {v.get('beats_naive', 0):.1%}" for k, v in out.items()))
    return out


#: The probes, in the order they run: name -> (what the log calls it, what it reads).
PROBES = {
    "edges": "edges (polarity-free channels)",
    "distance": "distance from the photo's edges",
    "ceiling": "per-set best weights (an oracle)",
    "normals": "artists' heights against their own normal maps",
    "top_light": "fixed key lights",
    "pipeline": "pipeline variants",
    "slopes": "compressed slopes (and Sobel) for the normals",
    "key_light_sign": "polarity from a key light (the sparser of two deconvolutions)",
}


def main(argv=None):
    ap = argparse.ArgumentParser(description="Measure derive cues and variants on the corpus (tools/corpus.py first).")
    ap.add_argument("--root", default=os.path.join(REPO, ".corpus"))
    ap.add_argument("--out", default=os.path.join(HERE, "derive_probes.json"))
    ap.add_argument("--only", default=None, metavar="NAME[,NAME...]",
                    help=f"run only these probes ({', '.join(PROBES)}) and update their entries in --out")
    a = ap.parse_args(argv)
    names = list(PROBES) if a.only is None else [n.strip() for n in a.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in PROBES]
    if unknown or not names:
        ap.error(f"--only: unknown probe(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(PROBES)}")
    import corpus

    out = {}
    if a.only is not None and os.path.exists(a.out):
        with open(a.out, encoding="utf-8") as f:
            out = json.load(f)
    splits = {}

    def split(name):
        if name not in splits:
            splits[name] = corpus.load_split(a.root, name, 256)
        return splits[name]

    runs = {
        "edges": lambda: probe_edges(split("train"), split("validate")),
        "distance": lambda: probe_distance(split("train"), split("validate")),
        "ceiling": lambda: probe_ceiling(a.root, split("validate")),
        "normals": lambda: probe_normals(a.root),
        "top_light": lambda: probe_light(split("train"), split("validate")),
        "pipeline": lambda: probe_pipeline(split("validate")),
        "slopes": lambda: probe_slopes(a.root),
        "key_light_sign": lambda: probe_key_light_sign(split("train"), split("validate")),
    }
    for name in names:
        print(PROBES[name] + ":")
        out[name] = runs[name]()
    for name, items in splits.items():  # the splits a probe read (the normals probes read their own)
        out[f"{name}_sets"] = len(items)
    with open(a.out, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
