"""The derive corpus: colour + artist height (+ normal) sets from four Debian game-data packages.

    python tools/corpus.py [--root .corpus] [--jobs 2] [--packages cube2-data,...]

(``make corpus`` runs it.) Steps, each skipped when its output is already there:

1. ``apt-get download`` the packages into ROOT/debs (about 1.8 GB) and note each one's version,
   SHA-256 and licence (the ``License:`` lines of its debian/copyright).
2. ``dpkg-deb -x`` each into ROOT/x/PACKAGE; nexuiz's and ufoai's textures sit in .pk3 files
   (zip archives), read member by member.
3. Pair colour, height and normal files by each package's naming rules (``PAIRING``), read them with
   mrtool.io, resample each to 256x256 and 512x512 (mrtool.resample, toroidal Lanczos), and drop
   what is not a usable set: no colour, a flat height, a height that is just the colour's grey value
   (|r| > ``MAX_LUMA_R``), a duplicate of a set already kept (any of the 8 flips and rotations of a
   16x16 thumbnail of the photo, ``thumb_key``), and the fixtures' sets.
4. Write ROOT/sets/SIZE/SPLIT/NAME_{photo,height,normal}.png (photo and normal as stored, 8 bits;
   height 16 bits, white = high) and tools/corpus_manifest.json: packages, every kept set (split,
   material group, source members, sizes, the green convention of its normal map as measured by
   ``mrtool.derive.compare_normal_depth``, SHA-256 of the written pixels) and every skipped one
   with its reason. Only the manifest is committed; ROOT is git-ignored.

Splits (fixed): train = nexuiz + ufoai, validate = redeclipse, test = cube2. Duplicates are kept in
the first split of the order test, validate, train, so that no test photo is also trained on.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import subprocess
import sys
import tempfile
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

#: Package -> split. Order matters: duplicates are kept in the first package that has them.
PACKAGES = {
    "cube2-data": "test",
    "redeclipse-data": "validate",
    "nexuiz-textures": "train",
    "ufoai-textures": "train",
}
#: Short set-name prefix per package.
SHORT = {"cube2-data": "cube2", "redeclipse-data": "redeclipse", "nexuiz-textures": "nexuiz", "ufoai-textures": "ufoai"}

#: The fixtures' sets (fixtures/): left out of every split, and their duplicates with them.
FIXTURE_SETS = ("cube2/castell_wall_gk_v03", "nexuiz/rock02b", "redeclipse/wickedstone5")


def is_fixture(name: str) -> bool:
    """Whether a set name (PACKAGE/.../BASENAME) is one of ``FIXTURE_SETS`` (package + basename)."""
    return f"{name.split('/', 1)[0]}/{name.rsplit('/', 1)[-1]}" in FIXTURE_SETS

#: Sizes written (texels, square).
SIZES = (256, 512)
#: A height whose standard deviation (of values in [0, 1]) is below this is flat: no relief.
MIN_HEIGHT_STD = 2.0 / 255.0
#: A height this correlated with the photo's grey value (either sign) is the grey value, not an
#: artist's height (458 nexuiz sets are).
MAX_LUMA_R = 0.98
#: Smallest source texture accepted (texels along the shorter side).
MIN_SOURCE_SIZE = 64
#: Thumbnail side for duplicate detection.
THUMB = 16

IMAGE_EXT = (".png", ".jpg", ".jpeg", ".tga")

#: Material groups from set names: first matching group wins (whole-word-ish substrings).
GROUPS = (
    ("brick", ("brick",)),
    ("tile", ("tile", "mosaic", "parquet")),
    ("wood", ("wood", "plank", "bark", "crate", "log", "board", "timber", "roof")),
    ("metal", ("metal", "iron", "steel", "rust", "panel", "plate", "grate", "pipe", "tech", "chrome", "alu", "copper",
               "diamond", "vent", "hull")),
    ("rock", ("rock", "cliff", "cave", "boulder", "lava")),
    ("stone", ("stone", "cobble", "marble", "granite", "slab", "castell", "pillar", "column")),
    ("ground", ("ground", "dirt", "sand", "grass", "mud", "gravel", "moss", "soil", "terrain", "asphalt", "path",
                "road", "snow", "ice", "floor")),
    ("fabric", ("fabric", "cloth", "carpet", "canvas", "rug", "leather", "cushion", "curtain", "fiber")),
    ("concrete", ("concrete", "plaster", "cement", "wall")),
)


def material_group(name: str) -> str:
    """Material group of a set from its name (``GROUPS``), else "other"."""
    low = name.lower().rsplit("/", 1)[-1]
    full = name.lower()
    for group, words in GROUPS:
        if any(w in low for w in words):
            return group
    for group, words in GROUPS:  # the folder name, when the file name says nothing
        if any(w in full for w in words):
            return group
    return "other"


# ------------------------------------------------------------------ sources

class Source:
    """A package's files: a directory tree, plus the members of its .pk3 archives."""

    def __init__(self, root):
        self.root = root
        self.files = {}  # relative key -> (archive path or None, member or file path)
        for dirpath, _, names in os.walk(root):
            for n in names:
                p = os.path.join(dirpath, n)
                if n.lower().endswith(".pk3"):
                    with zipfile.ZipFile(p) as z:
                        for m in z.namelist():
                            if not m.endswith("/"):
                                self.files[m] = (p, m)
                else:
                    self.files[os.path.relpath(p, root)] = (None, p)

    def read(self, key, tmpdir):
        """mrtool.io.Image of one file (archive members go through a temporary file)."""
        from mrtool import io

        arc, member = self.files[key]
        if arc is None:
            return io.read_image(member)
        with zipfile.ZipFile(arc) as z:
            data = z.read(member)
        path = os.path.join(tmpdir, "m" + os.path.splitext(member)[1].lower())
        with open(path, "wb") as f:
            f.write(data)
        return io.read_image(path)


def _stem_index(keys):
    """lower-case path without extension -> key (png before tga before jpg when several)."""
    rank = {".png": 0, ".tga": 1, ".jpg": 2, ".jpeg": 2}
    out = {}
    for k in keys:
        stem, ext = os.path.splitext(k)
        ext = ext.lower()
        if ext not in rank:
            continue
        s = stem.lower()
        if s not in out or rank[ext] < rank[os.path.splitext(out[s])[1].lower()]:
            out[s] = k
    return out


def pair_sets(package, keys):
    """[(set name, colour key or None, (height key, channel or None), normal key or None)].

    cube2: NAME_cc colour, NAME_hm height, NAME_nm normal. redeclipse: NAME (or NAME_c, NAMEd,
    NAME_d) colour, NAMEz / NAME_z height, NAMEn / NAME_n normal. nexuiz: NAME colour, height in
    the alpha of NAME_norm (its RGB the normal). ufoai: NAME colour, height in the alpha of NAME_nm.
    """
    idx = _stem_index(keys)
    out = []

    def name_of(stem):
        s = re.sub(r"^(usr/share/games/[^/]+/)?(packages/|data/|textures/)", "", stem)
        s = re.sub(r"^usr/share/games/[^/]+/(base/)?", "", s)
        return SHORT[package] + "/" + s

    for stem in sorted(idx):
        if package == "cube2-data" and stem.endswith("_hm"):
            base = stem[:-3]
            out.append((name_of(base), idx.get(base + "_cc"), (idx[stem], None), idx.get(base + "_nm")))
        elif package == "redeclipse-data" and (stem.endswith("_z") or stem.endswith("z")):
            base = stem[:-2] if stem.endswith("_z") else stem[:-1]
            sep = "_" if stem.endswith("_z") else ""
            colour = next((idx[c] for c in (base, base + "_c", base + "d", base + "_d") if c in idx), None)
            out.append((name_of(base), colour, (idx[stem], None), idx.get(base + sep + "n")))
        elif package == "nexuiz-textures" and stem.endswith("_norm"):
            base = stem[:-5]
            out.append((name_of(base), idx.get(base), (idx[stem], "A"), idx[stem]))
        elif package == "ufoai-textures" and stem.endswith("_nm"):
            base = stem[:-3]
            out.append((name_of(base), idx.get(base), (idx[stem], "A"), idx[stem]))
    return out


# ------------------------------------------------------------------ per-set work

def grey_value(px):
    """sRGB grey value (Rec. 709 weights on the stored values) of (H, W, C) pixels, (H, W)."""
    import numpy as np

    if px.shape[2] >= 3:
        return px[..., :3] @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    return px[..., 0]


def thumb_key(photo):
    """Duplicate key of a photo: the smallest of the 8 flips/rotations of its 16x16 grey thumbnail,
    thresholded at its median, as a hex string (robust to re-compression and resizing)."""
    import numpy as np

    from mrtool.resample import resample_tiled

    g = resample_tiled(grey_value(photo), (THUMB, THUMB))
    bits = g > np.median(g)
    keys = []
    for k in range(4):
        r = np.rot90(bits, k)
        for b in (r, r[:, ::-1]):
            keys.append(np.packbits(b.ravel()).tobytes().hex())
    return min(keys)


def _pearson(a, b):
    import numpy as np

    a = a.astype(np.float64).ravel() - a.mean()
    b = b.astype(np.float64).ravel() - b.mean()
    den = float(np.sqrt((a @ a) * (b @ b)))
    return float(a @ b) / den if den > 0 else 0.0


def _square(arr, size):
    import numpy as np

    from mrtool.resample import resample_tiled

    return np.clip(resample_tiled(arr, (size, size)), 0.0, 1.0).astype(np.float32)


def process_set(package, src, name, colour, height, normal, tmpdir):
    """Read and check one candidate set. Returns (record, arrays) or (skip record, None)."""
    import numpy as np

    from mrtool import derive as dv
    from mrtool import maps

    rec = {"name": name, "package": package}
    if colour is None:
        return dict(rec, reason="no colour file"), None
    hkey, hch = height
    try:
        cimg = src.read(colour, tmpdir)
        himg = src.read(hkey, tmpdir)
        nimg = src.read(normal, tmpdir) if normal else None
    except Exception as exc:  # noqa: BLE001 -- a broken file in a package is a skip reason
        return dict(rec, reason=f"unreadable: {exc}"), None
    ch, cw = cimg.pixels.shape[:2]
    hh, hw = himg.pixels.shape[:2]
    if min(ch, cw, hh, hw) < MIN_SOURCE_SIZE:
        return dict(rec, reason=f"too small ({cw}x{ch}, height {hw}x{hh})"), None
    if abs(ch / cw - hh / hw) > 1e-6:
        return dict(rec, reason=f"colour {cw}x{ch} and height {hw}x{hh} differ in aspect"), None
    if hch:
        if himg.pixels.shape[2] < 4:
            return dict(rec, reason="height channel A missing"), None
        hpx = himg.pixels[..., 3]
    else:
        hpx = himg.pixels[..., :3].mean(axis=2) if himg.pixels.shape[2] >= 3 else himg.pixels[..., 0]
    photo = cimg.pixels[..., :3] if cimg.pixels.shape[2] >= 3 else np.repeat(cimg.pixels[..., :1], 3, axis=2)
    if float(hpx.std()) < MIN_HEIGHT_STD:
        return dict(rec, reason=f"flat height (std {hpx.std():.4f})"), None
    small_h = _square(hpx, SIZES[0])
    small_p = _square(photo, SIZES[0])
    r_grey = _pearson(small_h, grey_value(small_p))
    if abs(r_grey) > MAX_LUMA_R:
        return dict(rec, reason=f"height is the grey value (r {r_grey:.3f})"), None
    arrays = {}
    for size in SIZES:
        arrays[size] = {"photo": _square(photo, size), "height": _square(hpx, size)}
        if nimg is not None:
            arrays[size]["normal"] = _square(nimg.pixels[..., :3], size)
    green = None
    if nimg is not None:
        n = maps.decode_normal(arrays[SIZES[0]]["normal"])
        agree = dv.compare_normal_depth(n, 1.0 - arrays[SIZES[0]]["height"])
        green = agree["green"]
        if agree["depth_inverted"]:  # the normal map says the height is upside down: say so, keep it
            rec["normal_disagrees"] = True
    rec.update(
        split=PACKAGES[package],
        group=material_group(name),
        colour=colour,
        height=hkey + (f":{hch}" if hch else ""),
        normal=normal,
        source_size=[cw, ch],
        green=green,
        grey_r=round(r_grey, 4),
        key=thumb_key(small_p),
    )
    return rec, arrays


# ------------------------------------------------------------------ packages

def _run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def licences_of(copyright_path):
    """Licence names of a debian/copyright file: its ``License:`` lines (machine-readable format),
    else "GPL-N" / "GPL-N+" read from the GNU GPL notice of an older free-form file."""
    licences = []
    if not os.path.exists(copyright_path):
        return licences
    with open(copyright_path, encoding="utf-8", errors="replace") as f:
        text = f.read()
    for line in text.splitlines():
        if line.startswith("License:"):
            lic = line.split(":", 1)[1].strip()
            if lic and lic not in licences:
                licences.append(lic)
    if not licences:
        flat = " ".join(text.split())
        m = re.search(r"GNU General Public License.{0,200}?version (\d)", flat)
        if m:
            later = "any later version" in flat[m.start():m.start() + 400]
            licences.append(f"GPL-{m.group(1)}" + ("+" if later else ""))
    return licences


def fetch(root, package):
    """Download (if needed) and extract one package; returns its manifest entry and directory."""
    debs = os.path.join(root, "debs")
    os.makedirs(debs, exist_ok=True)
    have = [f for f in os.listdir(debs) if f.startswith(package + "_") and f.endswith(".deb")]
    if not have:
        _run(["apt-get", "download", package], cwd=debs)
        have = [f for f in os.listdir(debs) if f.startswith(package + "_") and f.endswith(".deb")]
    deb = os.path.join(debs, sorted(have)[-1])
    version = _run(["dpkg-deb", "-f", deb, "Version"]).stdout.strip()
    h = hashlib.sha256()
    with open(deb, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    dest = os.path.join(root, "x", SHORT[package])
    if not os.path.isdir(os.path.join(dest, "usr")):
        os.makedirs(dest, exist_ok=True)
        _run(["dpkg-deb", "-x", deb, dest])
    licences = licences_of(os.path.join(dest, "usr", "share", "doc", package, "copyright"))
    return {"package": package, "version": version, "deb": os.path.basename(deb), "sha256": h.hexdigest(),
            "split": PACKAGES[package], "licences": licences,
            "copyright": f"/usr/share/doc/{package}/copyright"}, dest


def _write_set(root, rec, arrays):
    import numpy as np

    from mrtool import io

    digests = {}
    safe = rec["name"].replace("/", "__")
    for size, maps_ in arrays.items():
        folder = os.path.join(root, "sets", str(size), rec["split"])
        os.makedirs(folder, exist_ok=True)
        for kind, arr in maps_.items():
            bits = "16" if kind == "height" else "8"
            io.write_image(os.path.join(folder, f"{safe}_{kind}.png"), arr, bits=bits)
            if size == SIZES[0]:
                q = np.round(arr * (65535 if bits == "16" else 255)).astype(np.uint16)
                digests[kind] = hashlib.sha256(q.tobytes()).hexdigest()[:16]
    rec["sha256_256"] = digests
    rec["file"] = safe


def _work(args):
    package, root_dir, cand = args
    src = _SOURCES[package]
    with tempfile.TemporaryDirectory() as tmp:
        return process_set(package, src, *cand, tmp)


_SOURCES = {}


def build(root, packages, jobs=2, manifest_path=None, fixtures_dir=None):
    """Fetch, extract, pair, filter and write the corpus; write and return the manifest."""
    import multiprocessing as mp

    from mrtool import io

    manifest = {"about": "mrtool derive corpus (tools/corpus.py); splits: train = nexuiz + ufoai, "
                         "validate = redeclipse, test = cube2", "sizes": list(SIZES),
                "filters": {"min_height_std": MIN_HEIGHT_STD, "max_grey_r": MAX_LUMA_R,
                            "min_source_size": MIN_SOURCE_SIZE, "thumb": THUMB},
                "packages": [], "sets": [], "skipped": []}
    seen = {}
    # Seed the duplicate check with the fixtures' photos: their copies elsewhere are left out too.
    fixtures_dir = fixtures_dir or os.path.join(REPO, "fixtures")
    stems = {fx.rsplit("/", 1)[-1] + ("_cc" if fx.startswith("cube2/") else ""): fx for fx in FIXTURE_SETS}
    if os.path.isdir(fixtures_dir):
        for folder in sorted(os.listdir(fixtures_dir)):
            path = os.path.join(fixtures_dir, folder)
            for f in sorted(os.listdir(path)) if os.path.isdir(path) else ():
                stem = os.path.splitext(f)[0]
                if stem in stems:
                    px = io.read_image(os.path.join(path, f)).pixels[..., :3]
                    seen[thumb_key(_square(px, SIZES[0]))] = "fixture " + stems[stem]
    for package in packages:
        entry, dest = fetch(root, package)
        manifest["packages"].append(entry)
        src = Source(dest)
        _SOURCES[package] = src
        cands = pair_sets(package, list(src.files))
        todo = []
        for cand in cands:
            if is_fixture(cand[0]):
                manifest["skipped"].append({"name": cand[0], "package": package, "reason": "fixture set"})
            else:
                todo.append((package, dest, cand))
        print(f"{package} {entry['version']}: {len(cands)} candidate sets", flush=True)
        ctx = mp.get_context("fork")
        with ctx.Pool(jobs) as pool:
            for i, (rec, arrays) in enumerate(pool.imap(_work, todo, chunksize=4)):
                if arrays is None:
                    manifest["skipped"].append(rec)
                    continue
                if rec["key"] in seen:
                    manifest["skipped"].append({"name": rec["name"], "package": package,
                                                "reason": f"duplicate of {seen[rec['key']]}"})
                    continue
                seen[rec["key"]] = rec["name"]
                _write_set(root, rec, arrays)
                manifest["sets"].append(rec)
                if (i + 1) % 100 == 0:
                    print(f"  {i + 1}/{len(todo)}", flush=True)
    greens = {}
    for rec in manifest["sets"]:
        if rec.get("green") in ("opengl", "directx"):
            greens.setdefault(rec["package"], {}).setdefault(rec["green"], 0)
            greens[rec["package"]][rec["green"]] += 1
    for entry in manifest["packages"]:
        counts = greens.get(entry["package"], {})
        entry["green"] = max(counts, key=counts.get) if counts else "unknown"
        entry["green_counts"] = counts
        entry["kept"] = sum(1 for r in manifest["sets"] if r["package"] == entry["package"])
    manifest_path = manifest_path or os.path.join(HERE, "corpus_manifest.json")
    with open(manifest_path, "w", encoding="utf-8") as f:
        json.dump(manifest, f, indent=1, sort_keys=False)
        f.write("\n")
    return manifest


MANIFEST = os.path.join(HERE, "corpus_manifest.json")


def read_manifest(path=None):
    """The committed manifest (tools/corpus_manifest.json) as a dict."""
    with open(path or MANIFEST, encoding="utf-8") as f:
        return json.load(f)


def load_split(root, split, size=256, manifest_path=None, with_normals=False):
    """[(manifest record, photo (S, S, 3), height (S, S) white = high[, normal (S, S, 3) decoded,
    OpenGL])] of one split, read from ROOT/sets (run ``build`` first)."""
    from mrtool import io, maps

    manifest = read_manifest(manifest_path)
    out = []
    folder = os.path.join(root, "sets", str(size), split)
    for rec in manifest["sets"]:
        if rec["split"] != split:
            continue
        base = os.path.join(folder, rec["file"])
        photo = io.read_image(base + "_photo.png").pixels[..., :3]
        height = io.read_image(base + "_height.png").pixels[..., 0]
        item = [rec, photo, height]
        if with_normals:
            n = None
            if rec.get("normal") and rec.get("green") in ("opengl", "directx") and os.path.exists(base + "_normal.png"):
                n = maps.decode_normal(io.read_image(base + "_normal.png").pixels[..., :3])
                n = maps.convert_convention(n, rec["green"], "opengl")
            item.append(n)
        out.append(tuple(item))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=os.path.join(REPO, ".corpus"), help="git-ignored folder for the bulk data")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--packages", default=",".join(PACKAGES))
    ap.add_argument("--manifest", default=None)
    a = ap.parse_args(argv)
    pk = [p.strip() for p in a.packages.split(",") if p.strip()]
    bad = [p for p in pk if p not in PACKAGES]
    if bad:
        ap.error(f"unknown package(s) {', '.join(bad)}; known: {', '.join(PACKAGES)}")
    m = build(a.root, pk, jobs=a.jobs, manifest_path=a.manifest)
    by = {}
    for r in m["sets"]:
        by[r["split"]] = by.get(r["split"], 0) + 1
    print(f"kept {len(m['sets'])} sets ({by}), skipped {len(m['skipped'])}")


if __name__ == "__main__":
    main()
