"""The registry of product kinds: what each step of a build does.

A kind turns input files into output files by calling **one** task function of `mrtool.tasks`,
the same one the matching command calls, so a recipe build and a hand-typed command give
byte-identical files. The engine knows nothing about images: it hands a kind's `run` the paths of
its inputs (role -> path), the paths its outputs must be written to (name -> path, inside a
temporary cache folder) and its parameters (plain JSON values), and gets back the task's small
result dict.

`version` is part of every product key: bump it when a kind's wrapper changes what it writes, so
old cache entries are not reused. Tests register their own kinds (or replace these) through
`register`; a process-pool executor forks after registration, so workers see them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from mrtool.errors import DEFAULT_DEPTH_SCALE

#: Intermediates are float EXR: no quantisation between steps, whatever the sources' bit depth.
INTERMEDIATE_BITS = "float"
INTERMEDIATE_EXT = ".exr"


@dataclass(frozen=True)
class Kind:
    name: str
    run: Callable[[dict, dict, dict], dict]
    version: str = "1"


_REGISTRY: dict[str, Kind] = {}


def register(name: str, run, *, version: str = "1", replace: bool = False) -> Kind:
    if name in _REGISTRY and not replace:
        raise ValueError(f"product kind {name!r} is already registered")
    kind = Kind(name, run, version)
    _REGISTRY[name] = kind
    return kind


def get(name: str) -> Kind:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"no product kind {name!r}; registered: {', '.join(sorted(_REGISTRY))}")\
            from None


def registered() -> dict[str, Kind]:
    return dict(_REGISTRY)


# ---------------------------------------------------------------------------------------------
# the built-in kinds: one task call each (signatures: docs/architecture.md)


def _synth(inputs, outputs, p):
    from mrtool.tasks.synth import synth

    return synth(p["kind"], outputs["depth"], size=p["size"], seed=p["seed"], bits=p["bits"])


def _bake_ao(inputs, outputs, p):
    """The AO of a depth map; with the outputs bent_normal / horizons(_0, _1) / curvature (a
    single-layer material's extra maps, issue 17) those too, from the same sweep."""
    from mrtool.tasks.ao import bake_ao

    extras = {}
    if len(outputs) > 1:
        extras = dict(bent_normal=outputs.get("bent_normal"), horizons=_horizons_path(outputs),
                      curvature=outputs.get("curvature"), green=p["green"], extra_bits=p["extra_bits"])
    return bake_ao(inputs["depth"], outputs["ao"], depth_scale=p["depth_scale"],
                   directions=p["directions"], filtered=p["filtered"], height=p["height"],
                   bits=p["bits"], **extras)


def _horizons_path(outputs):
    """The horizon map's path as the tasks take it: the EXR, or the root of NAME_0 / NAME_1."""
    import os

    horizons = outputs.get("horizons")
    if horizons is None and "horizons_0" in outputs:  # two RGBA files: name them by their root
        root, ext = os.path.splitext(outputs["horizons_0"])
        horizons = root[: -len("_0")] + ext
    return horizons


def _derive(inputs, outputs, p):
    from mrtool.tasks.derive import derive

    kw = {k: p[k] for k in ("preset", "detail", "invert", "wrap", "plateaus") if k in p}
    # without a normal output the depth scale changes nothing derive writes but the depth's
    # recorded one: the default (the pack and the AO bake are given the material's)
    return derive(inputs["color"], depth=outputs["depth"], normal=outputs.get("normal"),
                  depth_scale=p.get("depth_scale", DEFAULT_DEPTH_SCALE), bits=p["bits"], **kw)


def _make_tileable(inputs, outputs, p):
    from mrtool.tasks.derive import make_tileable

    return make_tileable(inputs["image"], outputs["image"], kind=p["kind"], bits=p["bits"])


def _pack(inputs, outputs, p):
    from mrtool.tasks.combine import pack

    # a pack without AO is always asked for in a recipe (ao = "none", or a preview without AO): no news
    return pack(outputs["relief"], normal=inputs.get("normal"), depth=inputs["depth"],
                ao=inputs.get("ao"), depth_scale=p["depth_scale"], height=p["height"],
                green=p["green"], bits=p["bits"], ao_rescale=p.get("ao_rescale", False), warn_no_ao=False)


def layer_specs(inputs: dict, p: dict) -> list[str]:
    """combine's `PATH:wn=W,wd=W,tile=T` strings, in layer order (mrtool.layers)."""
    return [f"{inputs[f'layer{i}']}:wn={lay['wn']!r},wd={lay['wd']!r},tile={lay['tile']!r}"
            for i, lay in enumerate(p["layers"])]


def _combine(inputs, outputs, p):
    from mrtool.tasks.combine import combine

    size = None if p["size"] is None else (p["size"], p["size"])
    return combine(layer_specs(inputs, p), outputs["relief"], size=size, ao=p["ao"],
                   normals=p["normals"], allow_seams=p["allow_seams"], bits=p["bits"],
                   ao_rescale=p["ao_rescale"])


def _bake_extras(inputs, outputs, p):
    """Issue 17: bent normal / horizon map / curvature of a material's relief (its depth channel at
    the depth scale it records)."""
    from mrtool.tasks.ao import bake_extras

    return bake_extras(inputs["relief"], bent_normal=outputs.get("bent_normal"), horizons=_horizons_path(outputs),
                       curvature=outputs.get("curvature"), green=p["green"], directions=p["directions"])


PREVIEW_KEYS = ("size", "tile", "eye", "target", "up", "fov", "light", "depth_scale", "ao",
                "shadows", "spp")


def _preview(inputs, outputs, p):
    from mrtool.tasks.preview import preview

    kw = {k: (tuple(p[k]) if isinstance(p[k], list) else p[k])
          for k in PREVIEW_KEYS if p.get(k) is not None}
    return preview(inputs["relief"], outputs["image"], color=inputs.get("color"),
                   mesh=inputs.get("mesh", p["mesh"]), **kw)


def _builtin():
    register("synth", _synth)
    # 2 (bake_ao, bake_extras, combine's rebake, preview's horizon shadows): the AO's filter is
    # blended in near 1 and the sweep measures heights from the top (docs/ao.md): a cached bake of
    # version 1 is another AO, and a recipe build gave other bytes than the same commands by hand.
    register("bake_ao", _bake_ao, version="2")
    # 2: the default weights were refitted polarity-free and the plateau step's eps changed
    # (docs/derive.md): a cached derive of version 1 is another relief.
    register("derive", _derive, version="2")
    register("pack", _pack)
    register("combine", _combine, version="2")
    register("preview", _preview, version="2")
    register("bake_extras", _bake_extras, version="2")
    # 2: the borders' mean jump is taken away by a plane, not left as Moisan's sawtooth (docs/derive.md)
    register("make_tileable", _make_tileable, version="2")


_builtin()
