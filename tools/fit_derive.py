"""Fit mrtool.derive's height estimate (``HEIGHT_PRESETS``) on the corpus (tools/corpus.py).

    python tools/fit_derive.py [--root .corpus]      # fit, then print the presets and the tables

The height estimate is linear in the bands of the photo's channels (``mrtool.derive.height_bands``)
after each band is scaled to unit standard deviation on the photo itself. Pearson r of a set is
invariant to affine maps of the prediction, so per set only the band covariance G (F x F) and the
bands' covariance with the standardised artist height c (F) matter:

    r_s(w) = w . c_s / sqrt(w' G_s w)

The weights maximise the mean r over the train sets, or the mean |r| (``OBJECTIVES``: the
polarity-free fit, which lets a set that is upside down for every weight vector -- light mortar
that is low -- count by how well its shape fits instead of pulling the weights towards whatever
makes it least wrong), with L-BFGS on that closed form, a small ridge term towards zero, starting
from a pooled least-squares fit. Methods and hyper-parameters are chosen on the validation split;
the test split is only scored. Per-material presets are the same
fit on the train sets of a group, pulled towards the default weights (``GROUP_PULL``).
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

#: Bumped when set_stats changes (v2: sizes are fractions of each photo's fundamental period), so
#: a stale cache is not reused.
CACHE_VERSION = "v2"
#: Ridge term of the mean-r objective (relative to the mean diagonal of the standardised G: 1).
RIDGE = 1e-3
#: Pull of a group's weights towards the default's (ridge centred on the default weights).
GROUP_PULL = 0.05
#: Fewest train sets a group needs for a preset of its own.
MIN_GROUP_SETS = 20
#: What the fit maximises over the train sets, simplest first (chosen on validation like the
#: channels): "r" the mean Pearson r; "abs_r" the mean |r|, sign then fixed so that the train mean r
#: is positive (dark is deep).
OBJECTIVES = ("r", "abs_r")
#: |r| is smoothed to sqrt(r^2 + ABS_SMOOTH^2) for the gradient (exact |r| with a derivative-free
#: search gave the same validation figures to 1e-4).
ABS_SMOOTH = 0.02


def set_stats(photo, height, channels, wrap=True):
    """(G, c) of one set: the covariance of its bands (``mrtool.derive.height_bands`` of each of
    ``channels``) and their covariance with the standardised height, computed from the spectra (Parseval: cov(band_i, band_j) is the
    sum over frequencies of the channels' cross-spectrum times the two transfer functions), which
    is the same as ``mrtool.derive.height_bands`` followed by a covariance, but without inverse
    transforms. wrap only (the corpus's textures tile)."""
    from mrtool import derive as dv

    if not wrap:
        raise ValueError("set_stats: wrap only")
    chans = dv.colour_channels(photo, levels=255, channels=channels)
    # as derive_depth: sizes are fractions of the repeat
    return channel_stats(chans, height, dv.fundamental_period(photo))


def channel_stats(chans, height, period=None):
    """(G, c) of any (H, W, C) stack of channel images (as ``set_stats``; tools/derive_probes.py
    feeds it channels that mrtool.derive does not have). period: the tile in texels (None: the
    whole image)."""
    import numpy as np
    import scipy.fft as sfft

    from mrtool import derive as dv

    chans = np.asarray(chans, dtype=np.float64)
    h, w = chans.shape[:2]
    n = h * w
    ts = np.stack([t.astype(np.float64) for t in dv._height_transfers((h, w), True, period)], axis=-1).reshape(-1, 8)
    mult = np.full(w // 2 + 1, 2.0)
    mult[0] = 1.0
    if w % 2 == 0:
        mult[-1] = 1.0
    mult = np.broadcast_to(mult[None, :], (h, w // 2 + 1)).ravel()
    specs = [sfft.rfft2(chans[..., c]).ravel() for c in range(chans.shape[2])]
    y = height.astype(np.float64)
    y = (y - y.mean()) / max(y.std(), 1e-12)
    ys = sfft.rfft2(y).ravel()
    nb = 8
    f = chans.shape[2] * nb
    G = np.zeros((f, f))
    c = np.zeros(f)
    for i, si in enumerate(specs):
        c[i * nb:(i + 1) * nb] = ts.T @ (mult * (si * ys.conj()).real) / n**2
        for j in range(i, len(specs)):
            p = mult * (si * specs[j].conj()).real / n**2
            block = ts.T @ (p[:, None] * ts)
            G[i * nb:(i + 1) * nb, j * nb:(j + 1) * nb] = block
            G[j * nb:(j + 1) * nb, i * nb:(i + 1) * nb] = block.T
    return G, c


def baseline_rs(photo, height):
    """(r of the sRGB grey value, r of linear luminance) with the artist height."""
    from mrtool import derive as dv
    from mrtool.bench.derive import pearson

    grey = dv.colour_channels(photo, channels=("grey",))[..., 0]
    lin = dv.luminance(photo, levels=255)
    return pearson(grey, height), pearson(lin, height)


def split_stats(root, split, cache=True):
    """Stats of every set of a split, all ``HEIGHT_CHANNELS`` (cached in ROOT/cache, keyed by the
    manifest's hash of the set's pixels)."""
    import hashlib

    import corpus
    import numpy as np

    from mrtool import derive as dv

    recs = [r for r in corpus.read_manifest()["sets"] if r["split"] == split]
    key = hashlib.sha256(json.dumps([(r["name"], r["sha256_256"]) for r in recs]).encode()).hexdigest()[:12]
    path = os.path.join(root, "cache", f"{split}_{'-'.join(dv.HEIGHT_CHANNELS)}_{CACHE_VERSION}_{key}.npz")
    if cache and os.path.exists(path):
        z = np.load(path)
        out = {k: z[k] for k in z.files}
        out["recs"] = recs
        return out
    gs, cs, base = [], [], []
    for _rec, photo, height in corpus.load_split(root, split, 256):
        g, c = set_stats(photo, height, dv.HEIGHT_CHANNELS)
        gs.append(g)
        cs.append(c)
        base.append(baseline_rs(photo, height))
    out = {"G": np.array(gs), "c": np.array(cs), "base": np.array(base)}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez(path, **out)
    out["recs"] = recs
    return out


def mean_r(w, G, c):
    import numpy as np

    num = c @ w
    den = np.sqrt(np.maximum(np.einsum("i,nij,j->n", w, G, w), 1e-18))
    return num / den


def fit_mean_r(G, c, *, ridge=RIDGE, centre=None, init=None, mask=None, objective="r"):
    """Weights maximising mean_s r_s(w) - ridge |w - centre|^2 (w scaled to |w| = 1 first); with
    objective="abs_r" mean_s |r_s(w)| instead (smoothed, ``ABS_SMOOTH``), started from the mean-r
    fit and signed so that the mean r is positive."""
    import numpy as np
    from scipy.optimize import minimize

    if objective not in OBJECTIVES:
        raise ValueError(f"fit_mean_r: objective {objective!r} is not one of {OBJECTIVES}")
    if objective == "abs_r" and init is None:
        init = fit_mean_r(G, c, ridge=ridge, centre=centre, mask=mask)
    f = G.shape[1]
    mask = np.ones(f, bool) if mask is None else np.asarray(mask, bool)
    Gm, cm = G[:, mask][:, :, mask], c[:, mask]
    centre_m = np.zeros(mask.sum()) if centre is None else np.asarray(centre)[mask]
    if init is None:
        w0 = np.linalg.solve(Gm.mean(0) + 1e-3 * np.eye(mask.sum()), cm.mean(0))
    else:
        w0 = np.asarray(init)[mask]
    w0 = w0 / np.linalg.norm(w0)

    def obj(w):
        num = cm @ w
        q = np.maximum(np.einsum("i,nij,j->n", w, Gm, w), 1e-18)
        den = np.sqrt(q)
        r = num / den
        # d r / d w = c / den - num * (G w) / den^3
        gw = np.einsum("nij,j->ni", Gm, w)
        dr = cm / den[:, None] - (num / den**3)[:, None] * gw
        if objective == "abs_r":
            a = np.sqrt(r**2 + ABS_SMOOTH**2)
            r, dr = a, (r / a)[:, None] * dr
        nw = np.linalg.norm(w)
        pen = ridge * ((w / nw - centre_m) ** 2).sum()
        # gradient of the penalty through the normalisation
        u = w / nw
        dpen_du = 2 * ridge * (u - centre_m)
        dpen = (dpen_du - u * (u @ dpen_du)) / nw
        return -(r.mean() - pen), -(dr.mean(0) - dpen)

    res = minimize(obj, w0, jac=True, method="L-BFGS-B", options={"maxiter": 500})
    w = np.zeros(f)
    w[mask] = res.x / np.linalg.norm(res.x)
    if objective == "abs_r" and mean_r(w, G, c).mean() < 0:
        w = -w
    return w


def summary(r, base):
    """dict: mean, median, share beating the grey value, share beating linear luminance."""
    import numpy as np

    return {"n": int(len(r)), "mean": float(np.mean(r)), "median": float(np.median(r)),
            "beats_grey": float(np.mean(r > base[:, 0])), "beats_luminance": float(np.mean(r > base[:, 1]))}


#: A channel subset or objective must beat a simpler one (earlier in its table) by at least this
#: much mean r on validation to be chosen over it; the edge-preserving step must beat none by this
#: much in the mean or the median r (it is there for the plateaus of the typical set, which the
#: median shows).
MIN_GAIN = 0.005
#: Channel subsets tried, simplest first (chosen on validation).
CHANNEL_CANDIDATES = {
    "grey": ("grey",),
    "log": ("log",),
    "lum": ("lum",),
    "log+grey": ("log", "grey"),
    "log+sat": ("log", "sat"),
    "log+colour": ("log", "sat", "rg", "yb"),
    "all": None,
}
#: Edge-preserving step candidates (radius in tile widths, eps relative to the variance); (0, 0) = off.
PLATEAU_CANDIDATES = ((0.0, 0.0), (1 / 128, 0.2), (1 / 128, 1.0), (1 / 64, 0.2), (1 / 64, 1.0), (1 / 32, 1.0),
                      (1 / 64, 4.0))
#: Presets tried: name -> material group of the train sets it is fitted on ("default": all). The
#: four older names (``KEPT_NAMES``) always ship (with the default's weights where their group
#: cannot do better); a new name ships only with weights of its own that beat the default on its
#: group's validation sets.
PRESET_GROUPS = {"default": None, "stone": "stone", "bricks": "brick", "fabric": "fabric", "metal": "metal",
                 "rock": "rock", "wood": "wood", "tile": "tile", "ground": "ground", "concrete": "concrete"}
KEPT_NAMES = ("default", "stone", "bricks", "fabric", "metal")


def channel_mask(chans, names=None):
    """Which of the 8 bands of each channel in ``names`` (default mrtool.derive.HEIGHT_CHANNELS) a
    fit may weigh: those of ``chans`` (None: all), flattened channel-major like the stats."""
    import numpy as np

    from mrtool import derive as dv

    names = list(names or dv.HEIGHT_CHANNELS)
    m = np.zeros((len(names), 8), bool)
    for c in chans or names:
        m[names.index(c)] = True
    return m.ravel()


def rounded(w):
    """Weights scaled so that the largest magnitude is 1, rounded to 3 decimals, as (C, 8) lists."""
    import numpy as np

    from mrtool import derive as dv

    w = np.asarray(w, float)
    w = w / np.abs(w).max()
    return np.round(w, 3).reshape(len(dv.HEIGHT_CHANNELS), 8)


def shipped_r(photo, height, weights, plateau):
    """Pearson r of the height the runtime computes (height_signal, plateaus, normalize_depth)."""
    from mrtool import derive as dv
    from mrtool.bench.derive import pearson

    chans = dv.colour_channels(photo, levels=255)
    period = dv.fundamental_period(photo)
    sig = dv.height_signal(chans, weights, period=period)
    sig = dv.plateaus(sig, radius_tile=plateau[0], eps=plateau[1], period=period)
    return pearson(1.0 - dv.normalize_depth(sig, period=period), height)


def fit(root, log=print):
    """Everything the presets are made from; returns the dict written to tools/derive_fit.json."""
    import corpus
    import numpy as np

    tr = split_stats(root, "train")
    va = split_stats(root, "validate")
    out = {"train_sets": len(tr["recs"]), "validate_sets": len(va["recs"]), "plateau": {}}
    log(f"train {len(tr['recs'])} sets, validate {len(va['recs'])}")
    fits = {}
    out["objectives"] = {}
    for objective in OBJECTIVES:
        out["objectives"][objective] = {}
        for name, chans in CHANNEL_CANDIDATES.items():
            m = channel_mask(chans)
            w = fit_mean_r(tr["G"], tr["c"], mask=m, objective=objective)
            sv = summary(mean_r(w, va["G"], va["c"]), va["base"])
            st = summary(mean_r(w, tr["G"], tr["c"]), tr["base"])
            out["objectives"][objective][name] = {"train": st, "validate": sv}
            log(f"  objective {objective:5s} channels {name:10s} train mean {st['mean']:.3f}  validate mean "
                f"{sv['mean']:.3f} median {sv['median']:.3f} beats grey {sv['beats_grey']:.0%}")
            fits[objective, name] = (w, sv["mean"])
    # An objective, then a channel subset, is chosen over a simpler one only if it gains MIN_GAIN.
    best_by_objective = {o: max(v[1] for k, v in fits.items() if k[0] == o) for o in OBJECTIVES}
    objective = OBJECTIVES[0]
    for o in OBJECTIVES[1:]:
        if best_by_objective[o] >= best_by_objective[objective] + MIN_GAIN:
            objective = o
    top = best_by_objective[objective]
    # the simplest within MIN_GAIN
    best = next(k[1] for k, v in fits.items() if k[0] == objective and v[1] >= top - MIN_GAIN)
    best_w = fits[objective, best][0]
    out["chosen_objective"] = objective
    out["chosen_channels"] = best
    default = rounded(best_w)
    items = corpus.load_split(root, "validate", 256)
    for rad, eps in PLATEAU_CANDIDATES:
        rs = np.array([shipped_r(photo, h, default, (rad, eps)) for _, photo, h in items])
        sv = summary(rs, va["base"])
        out["plateau"][f"{rad:g},{eps:g}"] = sv
        log(f"  plateau radius {rad:.4f} eps {eps:g}: validate mean {sv['mean']:.3f} median {sv['median']:.3f} "
            f"beats grey {sv['beats_grey']:.0%}")
    steps = {k: out["plateau"][f"{k[0]:g},{k[1]:g}"] for k in PLATEAU_CANDIDATES}
    off = steps[PLATEAU_CANDIDATES[0]]
    # The step's parameters (derive's PLATEAU_*): the best candidate that is not off; derive
    # applies it by default if it gains MIN_GAIN over none in the mean or the median r.
    best_step = max((k for k in PLATEAU_CANDIDATES if k[0] > 0), key=lambda k: steps[k]["mean"])
    gain = max(steps[best_step]["mean"] - off["mean"], steps[best_step]["median"] - off["median"])
    out["plateau_step"] = list(best_step)
    out["plateau_default"] = bool(gain >= MIN_GAIN)
    presets = {"default": default.tolist()}
    groups_tr = np.array([r["group"] for r in tr["recs"]])
    groups_va = np.array([r["group"] for r in va["recs"]])
    out["groups"] = {}
    m = channel_mask(CHANNEL_CANDIDATES[best])
    centre = best_w / np.linalg.norm(best_w)
    for pname, group in PRESET_GROUPS.items():
        if group is None:
            continue
        sel = groups_tr == group
        vsel = groups_va == group
        row = {"group": group, "train_sets": int(sel.sum()), "validate_sets": int(vsel.sum())}
        if sel.sum() < MIN_GROUP_SETS:
            # Too few sets for weights of its own: the preset is the default (said so in the docs).
            w = best_w
            row["fitted"] = False
        else:
            w = fit_mean_r(tr["G"][sel], tr["c"][sel], mask=m, centre=centre, ridge=GROUP_PULL, init=best_w,
                           objective=objective)
            row["fitted"] = True
        candidate = rounded(w)
        if vsel.any():
            rp = mean_r(candidate.ravel(), va["G"][vsel], va["c"][vsel])
            rd = mean_r(default.ravel(), va["G"][vsel], va["c"][vsel])
            row["validate_preset"] = summary(rp, va["base"][vsel])
            row["validate_default"] = summary(rd, va["base"][vsel])
        # A group's own weights ship only if they beat the default on the group's validation sets.
        row["shipped_own_weights"] = bool(row["fitted"] and vsel.any()
                                          and row["validate_preset"]["mean"] > row["validate_default"]["mean"])
        if row["shipped_own_weights"] or pname in KEPT_NAMES:
            presets[pname] = (candidate if row["shipped_own_weights"] else default).tolist()
        out["groups"][pname] = row
        log(f"  preset {pname:9s} ({group}: {row['train_sets']} train sets{'' if row['fitted'] else ', too few'})"
            + (f" validate on {row['validate_sets']}: fitted {row['validate_preset']['mean']:.3f} vs default "
               f"{row['validate_default']['mean']:.3f}" if vsel.any() else "")
            + (" -> own weights" if row["shipped_own_weights"] else " -> the default's weights"))
    out["presets"] = presets
    return out


def presets_literal(out):
    """``FITTED_LOG_WEIGHTS`` and ``DEFAULT_ALIASES`` as Python source for mrtool/derive.py.

    The shipped table holds log luminance rows only; a fit that weighs another channel stops here
    (mrtool.derive's table would have to grow a row per channel first).
    """
    from mrtool import derive as dv

    log = dv.HEIGHT_CHANNELS.index("log")
    default = out["presets"]["default"]
    rows, aliases = {}, []
    for name, w in out["presets"].items():
        if any(v != 0 for i, r in enumerate(w) if i != log for v in r):
            raise SystemExit(f"preset {name}: weighs a channel other than log luminance; "
                             "widen mrtool.derive's preset table first")
        if name != "default" and w == default:
            aliases.append(name)
        else:
            rows[name] = w[log]
    lines = ["FITTED_LOG_WEIGHTS = {"]
    for name, r in rows.items():
        note = "all train sets" if name == "default" else f"{out['groups'].get(name, {}).get('group', name)} train sets"
        lines.append(f"    {name!r}: ({', '.join(f'{v:g}' for v in r)}),  # {note}")
    lines.append("}")
    lines.append(f"DEFAULT_ALIASES = {tuple(aliases)!r}")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description="Fit mrtool.derive's presets on the corpus (tools/corpus.py first).")
    ap.add_argument("--root", default=os.path.join(REPO, ".corpus"))
    ap.add_argument("--out", default=os.path.join(HERE, "derive_fit.json"))
    a = ap.parse_args(argv)
    from mrtool import derive as dv

    out = fit(a.root)
    with open(a.out, "w", encoding="utf-8") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print(f"wrote {a.out}")
    print("FITTED_LOG_WEIGHTS and DEFAULT_ALIASES (paste into mrtool/derive.py):")
    print(presets_literal(out))
    shipped = {k: [list(r) for r in v["weights"]] for k, v in dv.PRESETS.items()}
    same = all(shipped.get(k) == v for k, v in out["presets"].items())
    same = same and out["plateau_default"] == dv.DEFAULT_PLATEAUS
    same = same and out["plateau_step"] == [dv.PLATEAU_RADIUS_TILE, dv.PLATEAU_EPS]
    print("mrtool.derive ships exactly these numbers" if same else "mrtool.derive's numbers DIFFER from this fit")


if __name__ == "__main__":
    main()
