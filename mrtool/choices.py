"""The values commands and recipes accept, in a module that imports nothing.

`mrtool --help` and a no-op `mrtool build` load no numpy (docs/architecture.md, Start-up), so the
command line and the recipe reader cannot import these lists from the modules that use them
(mrtool.synth, mrtool.ao, mrtool.preview.meshes all import numpy). Those modules import them from
here instead: each list is written once. (mrtool.io.NORMAL_CONVENTIONS and mrtool.io.BITS, and
mrtool.preview's SPP_VALUES and FOV_RANGE, live in their owners, which import nothing heavy.)
"""

from __future__ import annotations

#: ``mrtool synth`` kinds, a recipe source's ``synth`` (mrtool.synth.KINDS).
SYNTH_KINDS = ("flat", "sine", "bricks", "pits", "grooves", "weave", "noise")
#: The synth kinds that take a seed (the random ones): `mrtool synth --seed`, a recipe's `seed`.
SEEDED_SYNTH_KINDS = ("noise",)

#: The paper's direction count (Section IV-A: "50 directions ... 7.2 degrees"): bake-ao's
#: --directions and a recipe's bake.directions (mrtool.ao.DEFAULT_DIRECTIONS).
AO_DIRECTIONS = 50
#: Fewest azimuths that still enclose a polygon.
MIN_AO_DIRECTIONS = 3
#: More directions than this buys nothing measurable (docs/ao.md) and costs linearly.
MAX_AO_DIRECTIONS = 4096

#: Where the horizon map's azimuths come from: "compass" = exactly 0, 45, ... 315 degrees (those
#: the AO does not sweep are swept once more); "swept" = the AO's own azimuths nearest to them (no
#: extra sweep; at D = 50 up to 3.6 degrees off, the angles recorded).  docs/ao.md, Cost.
HORIZON_MODES = ("compass", "swept")

#: Built-in mesh names accepted by ``--mesh`` and a preview's ``mesh`` (anything else must be an
#: ``.obj`` path; mrtool.preview.meshes.BUILTIN_MESHES).
BUILTIN_MESHES = ("plane", "cube", "sphere", "torus", "teapot")

#: What ``preview --sweep NAME=V1,V2,...`` can vary: the name on the command line -> (the render
#: keyword, how a value is read: a number type, bool = on | off, "shadows" = ray | horizon | off;
#: mrtool.preview.sweep.SWEEPABLE).
SWEEPABLE = {
    "depth-scale": ("depth_scale", float),
    "tile": ("tile", float),
    "fov": ("fov", float),
    "light-azimuth": ("light_azimuth", float),
    "steps": ("steps", int),
    "refine": ("refine", int),
    "spp": ("spp", int),
    "ao": ("ao", bool),
    "shadows": ("shadows", "shadows"),
    "search": ("search", str),
    "mesh": ("mesh", str),
}
