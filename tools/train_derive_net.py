"""Train and score a small tiling U-Net that refines derive's height (issue 12). Dev-time only.

    pip install -e '.[train]'                                   # torch (CPU build), never a runtime need
    python tools/train_derive_net.py train --loss abs_r --threads 1 --minutes 55   # the committed checkpoint
    python tools/train_derive_net.py train --loss abs_r --resume tools/derive_net/checkpoint.pt --minutes 60
    python tools/train_derive_net.py score validate             # the checkpoint on a split, gain and its interval
    python tools/train_derive_net.py score test                 # report only: nothing is chosen on test

Needs the corpus (``python tools/corpus.py build``). The net sees, per 256 x 256 set, the photo's
sRGB R, G, B, its log luminance and mrtool's classical height (``mrtool.derive.derive_depth``, the
shipped default), each standardised over the image; it returns a height, and the loss is
1 - Pearson r with the artist's height (the corpus's metric, blind to scale and offset), or with
``--loss abs_r`` 1 - |r| (polarity-free, as the classical fit). Circular
padding in every convolution, 2 x 2 average pooling down and nearest-neighbour up, so a tile maps to
a tile (the output of a rolled photo is the rolled output). The last convolution starts at zero and
the classical height passes through a learnt gain, so training starts from the classical answer and
can only be chosen if it beats it. Augmentation: the 8 flips and rotations and random rolls.

Splits as tools/fit_derive.py: fit on train (nexuiz + ufoai), keep the checkpoint that scores best
on validate (redeclipse), report on test (cube2). docs/derive.md, "A learned model", has the result
and why it does not ship; tools/derive_net/MODEL_CARD.md the data and licences of the weights.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)

#: Channel widths of the encoder levels (256, 128, 64, 32, 16 texels at a 256 tile): about 0.5 M
#: weights, 2 MB in float32; the receptive field spans about 1/2 tile at the coarsest level.
WIDTHS = (16, 32, 48, 64, 96)
#: Input channels: sRGB R, G, B, log luminance, classical height.
IN_CHANNELS = 5
#: Sets are compared at this size (the corpus's 256 folder).
SIZE = 256
CHECKPOINT = os.path.join(HERE, "derive_net", "checkpoint.pt")

from fit_derive import MIN_GAIN  # noqa: E402  (after the path set-up above)


def features(photos, classical):
    """(N, 5, S, S) float32 net input from uint8 photos (N, S, S, 3) and classical heights (N, S, S)."""
    import numpy as np

    from mrtool import derive as dv

    p = photos.astype(np.float32) / 255.0
    y = dv.srgb_to_linear(p) @ np.array(dv.REC709_LUMA, np.float32)
    x = np.concatenate([p.transpose(0, 3, 1, 2), np.log(y + 1 / 256)[:, None], classical.astype(np.float32)[:, None]], 1)
    m = x.mean(axis=(2, 3), keepdims=True)
    s = x.std(axis=(2, 3), keepdims=True)
    return ((x - m) / np.maximum(s, 1e-4)).astype(np.float32)


def classical_fingerprint():
    """Hash of the classical default's output on a fixed random photo: changes whenever derive's
    default does (weights, bands, the plateau step)."""
    import numpy as np

    from mrtool import derive as dv

    photo = np.random.default_rng(12).random((64, 64, 3)).astype(np.float32)
    return hashlib.sha256(np.ascontiguousarray(dv.derive_depth(photo, levels=255)).tobytes()).hexdigest()[:12]


def split_data(root, split):
    """{P uint8 photos, H artist heights, C classical heights, r_classical, r_grey, names, groups} of a
    split, cached in ROOT/cache keyed by the manifest's hashes of the sets."""
    import corpus
    import numpy as np

    from mrtool import derive as dv
    from mrtool.bench.derive import pearson

    recs = [r for r in corpus.read_manifest()["sets"] if r["split"] == split]
    # the key covers the classical method too: a cache made under an older default would feed the
    # net (and score it against) heights that derive no longer gives
    key = hashlib.sha256(json.dumps([(r["name"], r["sha256_256"]) for r in recs]).encode()
                         + classical_fingerprint().encode()).hexdigest()[:12]
    path = os.path.join(root, "cache", f"net_{split}_{key}.npz")
    if os.path.exists(path):
        z = np.load(path)
        return {k: z[k] for k in z.files}
    P, H, C, rc, rg, names, groups = [], [], [], [], [], [], []
    for rec, photo, height in corpus.load_split(root, split, SIZE):
        p8 = np.round(photo * 255).astype(np.uint8)
        c = 1.0 - dv.derive_depth(p8.astype(np.float32) / 255, levels=255)
        grey = dv.colour_channels(p8.astype(np.float32) / 255, levels=255, channels=("grey",))[..., 0]
        P.append(p8)
        H.append(height.astype(np.float32))
        C.append(c.astype(np.float32))
        rc.append(pearson(c, height))
        rg.append(pearson(grey, height))
        names.append(rec["name"])
        groups.append(rec["group"])
    out = {"P": np.stack(P), "H": np.stack(H).astype(np.float16), "C": np.stack(C).astype(np.float16),
           "r_classical": np.array(rc), "r_grey": np.array(rg), "names": np.array(names), "groups": np.array(groups)}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez(path, **out)
    return out


def build_net():
    import torch
    import torch.nn as nn
    import torch.nn.functional as F

    def conv(cin, cout):
        return nn.Conv2d(cin, cout, 3, padding=1, padding_mode="circular")

    class Block(nn.Module):
        def __init__(self, cin, cout):
            super().__init__()
            self.a = conv(cin, cout)
            self.b = conv(cout, cout)

        def forward(self, x):
            return F.relu(self.b(F.relu(self.a(x))))

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.enc = nn.ModuleList()
            cin = IN_CHANNELS
            for w in WIDTHS:
                self.enc.append(Block(cin, w))
                cin = w
            self.dec = nn.ModuleList(Block(w + ws, ws) for ws, w in zip(WIDTHS[-2::-1], WIDTHS[:0:-1], strict=True))
            self.out = nn.Conv2d(WIDTHS[0], 1, 1)
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)
            self.gain = nn.Parameter(torch.ones(1))

        def forward(self, x):
            skips, h = [], x
            for i, blk in enumerate(self.enc):
                h = blk(F.avg_pool2d(h, 2) if i else h)
                skips.append(h)
            for blk, s in zip(self.dec, skips[-2::-1], strict=True):
                h = blk(torch.cat([F.interpolate(h, scale_factor=2, mode="nearest"), s], 1))
            return self.out(h)[:, 0] + self.gain * x[:, 4]

    return Net()


def pearson_t(a, b):
    import torch

    a = a - a.mean(dim=(-2, -1), keepdim=True)
    b = b - b.mean(dim=(-2, -1), keepdim=True)
    return (a * b).sum(dim=(-2, -1)) / torch.sqrt((a * a).sum(dim=(-2, -1)) * (b * b).sum(dim=(-2, -1)) + 1e-12)


def dihedral_mean(net, x):
    """The net's output averaged over the 8 flips and rotations of its input, each turned back (the
    net is not exactly equivariant to them; test-time augmentation)."""
    import torch

    out = 0
    for k in range(4):
        for flip in (False, True):
            y = torch.rot90(x, k, (2, 3))
            y = y.flip(3) if flip else y
            y = net(y)
            y = y.flip(2) if flip else y
            out = out + torch.rot90(y, -k, (1, 2))
    return out / 8


def score_net(net, X, H, batch=16, tta=False):
    """Per-set Pearson r of the net's height on features X against heights H (tta: averaged over
    the 8 flips and rotations)."""
    import torch

    net.eval()
    rs = []
    with torch.no_grad():
        for i in range(0, len(X), batch):
            x = torch.from_numpy(X[i:i + batch])
            rs.append(pearson_t(dihedral_mean(net, x) if tta else net(x), torch.from_numpy(H[i:i + batch])))
    net.train()
    return torch.cat(rs).numpy()


#: Strength of the chroma augmentation (``--chroma-jitter``): the standardised R, G, B are turned
#: about their grey axis by a random angle (up to pi x this) and their colour part scaled by up to
#: 1 +- this. Luminance, log luminance and the classical height are left alone; the point is that
#: packages colour their materials differently (docs/derive.md), so colour must not be the cue.
CHROMA_JITTER = 0.5


def chroma_jitter(x, rng, strength):
    """x (N, 5, S, S) features with their R, G, B channels turned about the grey axis and their
    colour part scaled, one random draw per image."""
    import numpy as np
    import torch

    grey = np.ones(3) / np.sqrt(3.0)
    kx = np.array([[0, -grey[2], grey[1]], [grey[2], 0, -grey[0]], [-grey[1], grey[0], 0]])  # grey x .
    proj = np.outer(grey, grey)  # onto the grey axis
    out = x.clone()
    for i in range(x.shape[0]):
        a = rng.uniform(-np.pi, np.pi) * strength
        k = 1.0 + rng.uniform(-strength, strength)
        # Rodrigues' rotation about the grey axis, then scaling of what is off that axis
        rot = np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * kx @ kx
        m = proj + k * (rot @ (np.eye(3) - proj))
        out[i, :3] = torch.einsum("ij,jhw->ihw", torch.from_numpy(m.astype(np.float32)), x[i, :3])
    return out


def augment(x, h, rng, chroma=0.0):
    import torch

    if chroma:
        x = chroma_jitter(x, rng, chroma)
    k = int(rng.integers(4))
    x, h = torch.rot90(x, k, (2, 3)), torch.rot90(h, k, (1, 2))
    if rng.integers(2):
        x, h = x.flip(3), h.flip(2)
    dy, dx = (int(v) for v in rng.integers(SIZE, size=2))
    return torch.roll(x, (dy, dx), (2, 3)), torch.roll(h, (dy, dx), (1, 2))


#: Training losses: 1 - r (the corpus's metric), or 1 - |r| (the polarity-free loss: a set that is
#: upside down for the classical method counts by how well its shape fits, as in tools/fit_derive.py's
#: "abs_r" objective), |r| smoothed as sqrt(r^2 + ABS_SMOOTH^2).
LOSSES = ("r", "abs_r")
ABS_SMOOTH = 0.02


def set_loss(r, loss):
    import torch

    if loss == "r":
        return 1 - r
    if loss == "abs_r":
        return 1 - torch.sqrt(r * r + ABS_SMOOTH**2)
    raise ValueError(f"unknown loss {loss!r}: one of {', '.join(LOSSES)}")


def train(root, minutes, resume=None, lr=2e-3, batch=8, seed=0, checkpoint=CHECKPOINT, log=print, loss="r",
          threads=None, chroma=0.0):
    import numpy as np
    import torch

    if threads:
        torch.set_num_threads(threads)

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    tr, va = split_data(root, "train"), split_data(root, "validate")
    Xtr, Htr = features(tr["P"], tr["C"]), tr["H"].astype(np.float32)
    Xva, Hva = features(va["P"], va["C"]), va["H"].astype(np.float32)
    net = build_net()
    history = []
    if resume:
        state = torch.load(resume)
        net.load_state_dict(state["weights"])
        history = state.get("history", [])
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    rv = score_net(net, Xva, Hva)
    best = float(rv.mean())
    log(f"start: validate mean r {best:.4f} (classical {va['r_classical'].mean():.4f})")
    os.makedirs(os.path.dirname(os.path.abspath(checkpoint)), exist_ok=True)

    def save(path):
        torch.save({"weights": net.state_dict(), "widths": WIDTHS, "history": history}, path)

    if not os.path.exists(checkpoint):  # the starting state is the best so far
        save(checkpoint)
    t0, epoch = time.time(), len(history)
    while time.time() - t0 < minutes * 60:
        order = rng.permutation(len(Xtr))
        train_rs = []  # each batch's mean r (signed, whatever the loss)
        for i in range(0, len(order) - batch + 1, batch):
            idx = order[i:i + batch]
            x, h = augment(torch.from_numpy(Xtr[idx]), torch.from_numpy(Htr[idx]), rng, chroma)
            r = pearson_t(net(x), h)
            batch_loss = set_loss(r, loss).mean()
            opt.zero_grad()
            batch_loss.backward()
            opt.step()
            train_rs.append(float(r.detach().mean()))
            if time.time() - t0 > minutes * 60:
                break
        epoch += 1
        rv = score_net(net, Xva, Hva)
        rec = {"epoch": epoch, "minutes": round((time.time() - t0) / 60, 2), "loss": loss, "chroma_jitter": chroma, "seed": seed, "train_r": round(float(np.mean(train_rs)), 4),
               "validate_mean_r": round(float(rv.mean()), 4), "validate_median_r": round(float(np.median(rv)), 4),
               "validate_beats_classical": round(float((rv > va["r_classical"]).mean()), 4)}
        history.append(rec)
        log(json.dumps(rec))
        # the checkpoint is the best state on validation so far (where --resume goes on from);
        # the last epoch's state is kept beside it
        save(checkpoint.replace(".pt", "_last.pt"))
        if rv.mean() > best:
            best = float(rv.mean())
            save(checkpoint)
        for g in opt.param_groups:  # linear decay to a tenth over the run
            g["lr"] = lr * max(0.1, 1 - (time.time() - t0) / (minutes * 60))
    with open(os.path.join(os.path.dirname(os.path.abspath(checkpoint)), "training_log.json"), "w") as f:
        json.dump(history, f, indent=1)
    return best


#: The "clear margin" a learned model must beat the classical default by on validation to ship
#: (issue 12): a mean gain in r of at least twice the MIN_GAIN that any classical step must gain to
#: be chosen (tools/fit_derive.py), with a 95 % paired bootstrap interval that excludes 0.
SHIP_MARGIN = 2 * MIN_GAIN
BOOTSTRAP_DRAWS = 10000


def paired_gain(r_net, r_classical, draws=BOOTSTRAP_DRAWS, seed=0):
    """Mean of r_net - r_classical over the sets and its 95 % interval, resampling the sets (paired:
    each draw takes both methods' r of the same sets)."""
    import numpy as np

    g = np.asarray(r_net, float) - np.asarray(r_classical, float)
    idx = np.random.default_rng(seed).integers(len(g), size=(draws, len(g)))
    lo, hi = np.percentile(g[idx].mean(axis=1), [2.5, 97.5])
    return float(g.mean()), float(lo), float(hi)


def score(root, split, checkpoint=CHECKPOINT, tta=False):
    """Table row of the checkpoint on a split: mean / median r, the share beating grey and classical,
    the paired gain over classical with its bootstrap interval, and (on validation, where the choice
    is made) whether that gain is the clear margin a learned model needs to ship."""
    import numpy as np
    import torch

    d = split_data(root, split)
    net = build_net()
    net.load_state_dict(torch.load(checkpoint)["weights"])
    r = score_net(net, features(d["P"], d["C"]), d["H"].astype(np.float32), tta=tta)
    gain, lo, hi = paired_gain(r, d["r_classical"])
    out = {"split": split, "tta": tta, "sets": len(r), "net_mean": float(r.mean()), "net_median": float(np.median(r)),
           "classical_mean": float(d["r_classical"].mean()), "classical_median": float(np.median(d["r_classical"])),
           "net_beats_grey": float((r > d["r_grey"]).mean()), "classical_beats_grey": float((d["r_classical"] > d["r_grey"]).mean()),
           "net_beats_classical": float((r > d["r_classical"]).mean()),
           "gain_over_classical": gain, "gain_95": [lo, hi],
           "sets_gaining_over_0.05": int((r - d["r_classical"] > 0.05).sum()),
           "sets_losing_over_0.05": int((d["r_classical"] - r > 0.05).sum())}
    if split == "validate":
        out["clear_margin"] = bool(gain >= SHIP_MARGIN and lo > 0)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", default=os.path.join(REPO, ".corpus"))
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--minutes", type=float, default=70)
    t.add_argument("--resume")
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--checkpoint", default=CHECKPOINT, help="where the best state goes (NAME_last.pt: the last)")
    t.add_argument("--loss", choices=LOSSES, default="r")
    t.add_argument("--threads", type=int, help="torch's CPU threads (default: torch's own choice)")
    t.add_argument("--seed", type=int, default=0, help="seed of the weights' start, the batches and the augmentation")
    t.add_argument("--chroma-jitter", type=float, default=0.0, metavar="K",
                   help=f"turn and scale the photo's colour about its grey axis (0: off; {CHROMA_JITTER} is a good start)")
    s = sub.add_parser("score")
    s.add_argument("split", choices=("train", "validate", "test"))
    s.add_argument("--checkpoint", default=CHECKPOINT)
    s.add_argument("--tta", action="store_true", help="average the net over the 8 flips and rotations")
    a = ap.parse_args(argv)
    if a.cmd == "train":
        train(a.root, a.minutes, a.resume, a.lr, seed=a.seed, checkpoint=a.checkpoint, loss=a.loss, threads=a.threads,
              chroma=a.chroma_jitter)
    else:
        print(json.dumps(score(a.root, a.split, a.checkpoint, a.tta), indent=1))


if __name__ == "__main__":
    main()
