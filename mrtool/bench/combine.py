"""``mrtool bench combine``: normal and AO modes of combine against references, and combine's speed.

- Normals: for the fixture combinations, the angle between each mode's normals and the normals of
  the combined depth (central differences of D at the recorded depth scale, the ``from-depth``
  mode). The layers' normals are made from their own depth maps at their own depth scale (shipped
  normal maps are painted with an unknown depth scale, which would swamp what is measured here).
- AO: mean and largest |AO - rebake| for multiply, min and multiply after Eq. 6 (k = weight share x
  tile factor), rebake being ``mrtool.ao.bake_ao`` of the combined depth at its depth scale.
- 8 vs 16 bits: what storing the combined depth in 8 or 16 bits does to it and to normals made
  from it (docs/combine.md uses these numbers).
- Time: a 2048x2048 combine of three layers (256x256 fixtures tiled 1, 2 and 8), in process,
  without file I/O; wall and CPU time, best of 3.
"""

from __future__ import annotations

import time

#: Fixture depth maps (all white = high) and the depth scale each is given: the range of typical
#: relief depths in docs/conventions.md (0.02 to 0.2 tile widths).
FIXTURES = {
    "rock": ("fixtures/nexuiz_terraintex_rock02b/rock02b_norm.png", "A", 0.06),
    "wall": ("fixtures/cube2_castell_wall_gk_v03/castell_wall_gk_v03_hm.jpg", None, 0.04),
    "stone": ("fixtures/redeclipse_wicked_wickedstone5/wickedstone5z.jpg", None, 0.04),
}

#: (name, [(fixture, wn = wd, tile)], output sizes): base + detail like the paper's Shaped Fabric
#: (weights 1.0 and 0.3), and a three-scale stack like its Figure 13. The first size shows the
#: finest layer texel for texel; the second minifies it twice.
COMBOS = [
    ("rock + stone x4 @0.3", [("rock", 1.0, 1), ("stone", 0.3, 4)], (1024, 512)),
    ("wall + stone x3 @0.5", [("wall", 1.0, 1), ("stone", 0.5, 3)], (768, 384)),
    ("rock + wall x2 @0.5 + stone x4 @0.3", [("rock", 1.0, 1), ("wall", 0.5, 2), ("stone", 0.3, 4)], (1024, 512)),
]


def _root():
    import os

    return os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _depth(name):
    import os

    from mrtool import io, maps

    path, channel, scale = FIXTURES[name]
    img = io.read_image(os.path.join(_root(), path))
    return maps.depth_from_image(img, channel=channel, height=True), scale


def _ao_module():
    try:
        from mrtool import ao
    except ImportError:
        return None
    return ao if hasattr(ao, "bake_ao") else None


def _layers(spec, ao_mod):
    import numpy as np

    from mrtool import maps
    from mrtool.layers import Layer

    out = []
    for name, w, tile in spec:
        d, s = _depth(name)
        a = ao_mod.bake_ao(d, s) if ao_mod else np.ones_like(d)
        out.append(Layer(normal=maps.normals_from_depth(d, s), ao=a, depth=d, depth_scale=s,
                         wn=w, wd=w, tile=tile, name=name))
    return out


def _analytic_block():
    """Normal modes against the exact normal of an analytic two-layer surface (no reference error).

    Base: d = 0.5 + 0.3 sin(2 pi s) cos(2 pi t), 256x256, S = 0.05. Detail: d = 0.5 + 0.4 sin(2 pi (s + 2 t)),
    128x128, S = 0.05, tiled 3 times at weight 0.3. Layer normals are the exact normals sampled at
    their texel centres; the truth is the exact normal of Z = S (1 - d_base) + 0.3 S (1 - d_detail(3s, 3t)).
    """
    import numpy as np

    from mrtool import combine as lib
    from mrtool.layers import Layer
    from mrtool.maps import texel_centres

    tau, scale = 2 * np.pi, 0.05

    def base(s, t):
        return (0.5 + 0.3 * np.sin(tau * s) * np.cos(tau * t),
                0.3 * tau * np.cos(tau * s) * np.cos(tau * t), -0.3 * tau * np.sin(tau * s) * np.sin(tau * t))

    def detail(s, t):
        c = np.cos(tau * (s + 2 * t))
        return 0.5 + 0.4 * np.sin(tau * (s + 2 * t)), 0.4 * tau * c, 0.8 * tau * c

    def unit(gs, gt):
        n = np.stack([gs, gt, np.ones_like(gs)], -1)
        return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(np.float32)

    layers = []
    for fn, size, w, tile in ((base, 256, 1.0, 1), (detail, 128, 0.3, 3)):
        s, t = texel_centres(size, size)
        d, gs, gt = fn(s, t)
        layers.append(Layer(normal=unit(scale * gs, scale * gt), ao=np.ones((size, size), np.float32),
                                depth=d.astype(np.float32), depth_scale=scale, wn=w, wd=w, tile=tile))
    rows = []
    for size in (512, 192):
        s, t = texel_centres(size, size)
        _, bs, bt = base(s, t)
        _, ds, dt = detail(3 * s, 3 * t)
        truth = unit(scale * (bs + 0.3 * 3 * ds), scale * (bt + 0.3 * 3 * dt))
        row = [f"{size}"]
        for mode in ("weighted", "derivative", "from-depth"):
            ang = _angles(lib.combine(layers, (size, size), normals=mode).normal, truth)
            row += [_fmt(float(ang.mean()), 3), _fmt(float(ang.max()), 3)]
        rows.append("| " + " | ".join(row) + " |")
    return ["### Normal modes against the exact normal of an analytic surface (degrees)", "",
            "Base sine 256x256 + a sine 128x128 tiled 3 times at weight 0.3, S = 0.05; exact layer normals.", "",
            "| size | weighted mean | weighted max | derivative mean | derivative max | from-depth mean | from-depth max |",
            "| --- | --- | --- | --- | --- | --- | --- |"] + rows + [""]


def _task_times(layers, spec, big):
    """Rows for the whole file job: read three 16-bit PNG reliefs, combine, write PNG 16 / EXR half."""
    import tempfile

    from mrtool import io, maps
    from mrtool.tasks import combine as task

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        specs = []
        for ly, (name, w, tile) in zip(layers, spec, strict=True):
            path = f"{tmp}/{name}.png"
            io.write_image(path, maps.pack_relief(ly.normal, ly.ao, ly.depth), bits="16",
                           metadata={"kind": "relief", "depth_scale": ly.depth_scale, "normal_convention": "opengl"})
            specs.append(f"{path}:wn={w},wd={w},tile={tile}")
        for ext, bits in ((".png", "16"), (".exr", "half")):
            t0, c0 = time.perf_counter(), time.process_time()
            task.combine(specs, f"{tmp}/out{ext}", size=f"{big}x{big}", bits=bits)
            rows.append(f"| weighted (task, to {ext[1:].upper()} {bits}) | multiply | "
                        f"{time.perf_counter() - t0:.3f} | {time.process_time() - c0:.3f} |")
    return rows


def _figure() -> str:
    """docs/bench/combine_modes.png: one fixture combination's normal and AO modes side by side."""

    import numpy as np

    from mrtool import combine as lib
    from mrtool import io

    title, spec, sizes = COMBOS[0]
    size = sizes[0]
    ao_mod = _ao_module()
    layers = _layers(spec, ao_mod)
    crop = slice(0, 256)
    from mrtool.sheets import shaded

    tiles = []
    for mode in ("weighted", "derivative", "from-depth"):
        n = lib.combine(layers, (size, size), normals=mode).normal[crop, crop]
        tiles.append(np.repeat(shaded(n)[:, :, None], 3, 2))
    ao_modes = [("multiply", False), ("multiply", True), ("rebake", False)] if ao_mod else [("multiply", False)]
    for mode, rescale in ao_modes:
        a = lib.combine(layers, (size, size), ao=mode, ao_rescale=rescale).ao[crop, crop]
        tiles.append(np.repeat(a[:, :, None], 3, 2))
    gap = np.full((256, 4, 3), 0.5, np.float32)
    sheet = np.concatenate([t for tile in tiles for t in (tile, gap)][:-1], axis=1)
    from . import figure_path

    out = figure_path("combine_modes.png")
    io.write_image(out, sheet, bits="8", metadata={"kind": "color", "params": {"bench": "combine", "combo": title}})
    return (f"![{title}, top-left 256x256 of {size}x{size}: shaded normals weighted | derivative | from-depth, "
            f"then AO multiply | multiply + Eq. 6 | rebake](bench/combine_modes.png)\n\n"
            f"*{title}, the top-left 256x256 texels of the {size}x{size} result. Left to right: normals "
            "(Lambert, light from the upper left) `weighted`, `derivative`, `from-depth`; AO `multiply`, "
            "`multiply` + Eq. 6, `rebake`.*")


def _angles(a, b):
    import numpy as np

    c = np.clip(np.sum(a.astype(np.float64) * b, axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(c))


def _fmt(x, digits=3):
    return f"{x:.{digits}f}"


def run(quick: bool = False) -> str:
    import numpy as np

    from mrtool import combine as lib
    from mrtool import maps

    ao_mod = _ao_module()
    lines = ["## combine", ""]
    lines.append(
        "Layers: fixture height maps (`rock`, `wall`, `stone`, 256x256) with depth scales "
        + ", ".join(f"{k} {v[2]:g}" for k, v in FIXTURES.items())
        + "; each layer's normals are made from its own depth. `wn = wd` for every layer."
    )
    lines.append("")

    # --- normal modes ----------------------------------------------------------------------
    lines += ["### Normal modes against the normals of the combined depth (degrees)", "",
              "| combination | size | weighted mean | weighted p95 | derivative mean | derivative p95 |",
              "| --- | --- | --- | --- | --- | --- |"]
    combos = COMBOS[:1] if quick else COMBOS
    ao_rows = []
    quant = []
    for title, spec, sizes in combos:
        layers = _layers(spec, ao_mod)
        for size in (sizes[1:] if quick else sizes):
            ref = lib.combine(layers, (size, size), normals="from-depth", ao="multiply")
            row = [title, f"{size}"]
            for mode in ("weighted", "derivative"):
                got = lib.combine(layers, (size, size), normals=mode)
                ang = _angles(got.normal, ref.normal)
                row += [_fmt(float(ang.mean()), 2), _fmt(float(np.percentile(ang, 95)), 2)]
            lines.append("| " + " | ".join(row) + " |")
            if ao_mod is not None:
                rebake = lib.combine(layers, (size, size), ao="rebake").ao
                errs = []
                for mode, rescale in (("multiply", False), ("min", False), ("multiply", True)):
                    a = lib.combine(layers, (size, size), ao=mode, ao_rescale=rescale).ao
                    e = a.astype(np.float64) - rebake
                    errs += [_fmt(float(np.abs(e).mean())), f"{float(e.mean()):+.3f}", _fmt(float(np.abs(e).max()))]
                ao_rows.append("| " + " | ".join([title, f"{size}"] + errs) + " |")
            if title == combos[0][0]:
                quant.append((size, ref))
    lines += ["", "`from-depth` is the reference itself (0). Central differences at the output "
              "resolution are themselves an approximation: where a layer is minified they "
              "flatten its slopes, while `derivative` filters the layers' exact slopes, so part of "
              "the `derivative` figure at the smaller size is the reference's own error "
              "(tests/test_combine.py checks `derivative` against analytic surfaces: < 0.05 degrees).",
              ""]

    lines += _analytic_block()

    # --- AO modes --------------------------------------------------------------------------
    lines += ["### AO modes against `rebake` (|AO - rebake|)", ""]
    if ao_mod is None:
        lines += ["Not measured: `mrtool.ao.bake_ao` (issue 3) is not in this build.", ""]
    else:
        lines += ["Per mode: mean |error|, mean signed error (bias; negative = darker than rebake), "
                  "largest |error|. The layers' AO is `bake_ao` of each layer at its own size and depth scale.", "",
                  "| combination | size | multiply | bias | max | min | bias | max | "
                  "multiply + Eq. 6 | bias | max |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"] + ao_rows + [""]

    # --- quantisation ----------------------------------------------------------------------
    lines += [f"### Storing the combined depth in 8 or 16 bits ({combos[0][0]})", "",
              "| size | bits | depth levels used | one level, in texels | RMS depth error (tile widths) "
              "| normals from depth: mean / p95 error (deg) |",
              "| --- | --- | --- | --- | --- | --- |"]
    for size, ref in quant:
        d, s = ref.depth.astype(np.float64), ref.depth_scale
        ref_n = maps.normals_from_depth(ref.depth, s)
        for bits, top in (("8", 255), ("16", 65535)):
            q = np.round(d * top) / top
            rms = float(np.sqrt(np.mean((q - d) ** 2))) * s
            ang = _angles(maps.normals_from_depth(q.astype(np.float32), s), ref_n)
            lines.append(f"| {size} | {bits} | {len(np.unique(q))} | {s * size / top:.3g} | {rms:.2e} | "
                         f"{_fmt(float(ang.mean()), 2)} / {_fmt(float(np.percentile(ang, 95)), 2)} |")
    lines.append("")

    # --- time ------------------------------------------------------------------------------
    big = 512 if quick else 2048
    spec = [("rock", 1.0, 1), ("wall", 0.5, 2), ("stone", 0.3, 8)]
    layers = _layers(spec, None)
    lines += [f"### Time: {big}x{big} combine of three layers (tile 1, 2, 8), best of 3", "",
              "| normals | AO | wall s | CPU s |", "| --- | --- | --- | --- |"]
    for mode in ("weighted", "derivative", "from-depth"):
        best = (float("inf"), float("inf"))
        for _ in range(1 if quick else 3):
            t0, c0 = time.perf_counter(), time.process_time()
            lib.combine(layers, (big, big), normals=mode, ao="multiply")
            best = min(best, (time.perf_counter() - t0, time.process_time() - c0))
        lines.append(f"| {mode} | multiply | {best[0]:.3f} | {best[1]:.3f} |")
    lines += _task_times(layers, spec, big)
    if ao_mod is not None:
        t0, c0 = time.perf_counter(), time.process_time()
        lib.combine(layers, (big, big), normals="weighted", ao="rebake")
        lines.append(f"| weighted | rebake (once) | {time.perf_counter() - t0:.3f} | {time.process_time() - c0:.3f} |")
    lines += ["", "Target: under 1 s without rebake. Measured in process (no start-up); the `task` rows "
              "add reading the three 16-bit PNG layers and writing the result; CPU time sums all threads."]
    if not quick:
        lines += ["", _figure()]
    return "\n".join(lines) + "\n"
