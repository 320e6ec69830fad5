"""Recipe schema and validation (issue 7).

A recipe is a TOML file that declares *sources* (colour photos, depth or height maps, normal maps,
AO maps, packed relief textures, synthetic maps), *materials* (meta-relief textures: a stack of
layers with weights and tile factors, the derive/bake parameters and the output file) and
*previews* (a material rendered on a mesh). ``docs/recipes.md`` documents every key with a complete
example; this module is the executable form of that page.

Validation happens once, here, before anything is hashed or computed. Every error names the
recipe file, the key (``materials.stone.layers[1].wd``) and what is allowed. Paths are relative to
the recipe's folder and are stored here as absolute, normalised paths.

Only plain Python here (no numpy): loading and validating a recipe is on the path of a no-op
rebuild, which must stay well under half a second.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

from mrtool.choices import (
    AO_DIRECTIONS,
    BUILTIN_MESHES,
    MAX_AO_DIRECTIONS,
    MIN_AO_DIRECTIONS,
    SEEDED_SYNTH_KINDS,
    SYNTH_KINDS,
)
from mrtool.combine import AO_MODES as COMBINE_AO_MODES
from mrtool.combine import NORMAL_MODES, is_whole, seams_explained
from mrtool.derive import BANDS as DETAIL_BANDS  # derive --detail
from mrtool.derive import PRESETS as DERIVE_PRESETS  # derive --preset
from mrtool.errors import DEFAULT_DEPTH_SCALE, MAX_DEPTH_SCALE, MAX_IMAGE_SIDE, InputError
from mrtool.io import (
    BITS,
    IMAGE_EXTENSIONS,
    NORMAL_CONVENTIONS,
    RELIEF_CHANNELS,
    channels_problem,
    horizon_files,
    horizon_problem,
    output_format,
)
from mrtool.layers import LayerSpec
from mrtool.preview import (
    CAMERA_FLAGS,
    SPP_VALUES,
    TILE_RANGE,
    camera_problem,
    render_memory_problem,
)

#: Recipe schema version this module reads (``[build] schema = 1``).
SCHEMA_VERSION = 1

#: Default cache folder, beside the recipe (issue 7: "a cache folder beside the recipe by default").
DEFAULT_CACHE = ".mrtool-cache"
#: Default output folder for materials and previews without an explicit ``out``.
DEFAULT_OUT = "out"
#: The paper's number of horizon directions (Section IV.A: 50 directions, 7.2 degrees apart), and
#: the range a bake accepts (mrtool.choices).
DEFAULT_AO_DIRECTIONS = AO_DIRECTIONS

# combine's modes (mrtool.combine): the paper's Section IV.A multiplies the layers' AO (used for its
# images) or takes the minimum; "rebake" bakes AO again on the combined depth; "none": no AO at all.
AO_MODES = COMBINE_AO_MODES + ("none",)
# Lists whose users import numpy, which a no-op build must not load (tests/test_pipeline_real.py):
# from where nothing is imported (mrtool.choices, mrtool.io).
GREEN = NORMAL_CONVENTIONS
MESH_NAMES = BUILTIN_MESHES
IMAGE_EXTS = IMAGE_EXTENSIONS
MESH_EXTS = (".obj",)


class RecipeError(InputError):
    """A recipe that cannot be read or does not follow the schema (exit 1, like any bad input)."""


@dataclass(frozen=True)
class Source:
    """One texture set. Exactly one of depth / relief / synth / (colour only) provides the relief."""

    name: str
    depth: str | None = None      # depth or height map (absolute path)
    height: bool = False          # the depth file is a height map (white = high)
    normal: str | None = None     # normal map; derived from depth when absent
    green: str | None = None      # the normal map's convention; None: the one it records, else opengl
    ao: str | None = None         # pre-baked AO map; baked from depth when absent and needed
    color: str | None = None      # colour (albedo) texture; the derive input when nothing else is given
    relief: str | None = None     # an already packed relief texture (RGBA = nx, ny, AO, depth)
    synth: str | None = None      # a synthetic depth map kind (mrtool.synth)
    synth_size: int = 256
    synth_seed: int = 0
    make_tileable: bool = False   # colour and depth/height pass through `mrtool make-tileable` first

    @property
    def provides(self) -> str:
        """Which input gives the relief: 'depth', 'relief', 'synth' or 'color' (derive)."""
        if self.depth:
            return "depth"
        if self.relief:
            return "relief"
        if self.synth:
            return "synth"
        return "color"


@dataclass(frozen=True)
class Material:
    name: str
    layers: tuple[LayerSpec, ...]   # path: the name of the layer's [sources] entry
    out: str
    bits: str
    depth_scale: float = DEFAULT_DEPTH_SCALE
    ao: str = "multiply"
    ao_rescale: bool = False          # Eq. 6 on each layer's AO before combining (combine --ao-rescale)
    normals: str = "weighted"
    size: int | None = None
    allow_seams: bool = False
    color: str | None = None          # source whose colour texture previews use
    directions: int = DEFAULT_AO_DIRECTIONS
    filtered: bool = True
    derive: dict = field(default_factory=dict)
    where: str = ""
    # issue 17: extra maps baked from the material's relief (its depth at its depth scale)
    bent_normal: str | None = None    # bent normal map (RGB)
    bent_normal_green: str = "opengl"
    horizons: str | None = None       # horizon map: one EXR, or NAME_0 / NAME_1 RGBA files
    curvature: str | None = None      # curvature mask (0.5 = flat)

    @property
    def extras(self) -> dict:
        """The issue-17 outputs this material asks for: {"bent_normal": path, ...}."""
        return {k: getattr(self, k) for k in ("bent_normal", "horizons", "curvature") if getattr(self, k)}

    @property
    def active_layers(self) -> tuple[LayerSpec, ...]:
        return tuple(layer for layer in self.layers if not layer.unused)


@dataclass(frozen=True)
class Preview:
    name: str
    material: str
    out: str
    mesh: str = "plane"               # "plane", "teapot" or an absolute path to a mesh file
    size: tuple[int, int] = (512, 512)
    eye: tuple[float, float, float] | None = None
    target: tuple[float, float, float] | None = None
    up: tuple[float, float, float] | None = None
    fov: float | None = None
    light: tuple[float, float, float] | None = None
    tile: float = 1.0
    depth_scale: float | None = None
    ao: bool = True
    shadows: bool | str = True        # true/"ray", false/"off", or "horizon" (issue 17)
    spp: int = 1
    color: str | None = None          # source name; default: the material's colour
    where: str = ""


@dataclass(frozen=True)
class Recipe:
    path: str                          # absolute path of the TOML file
    root: str                          # its folder; every relative path starts here
    cache: str                         # absolute cache folder
    out: str                           # absolute default output folder
    sources: dict[str, Source]
    materials: dict[str, Material]
    previews: dict[str, Preview]
    write_root: str = ""               # every output resolves inside it ("" with allow_outside)

    @property
    def targets(self) -> list[str]:
        return list(self.materials) + list(self.previews)

    @property
    def inputs(self) -> dict[str, str]:
        """Every file the sources name -> the recipe key that names it (`source_inputs`)."""
        return source_inputs(self.sources)

    def rel(self, path: str) -> str:
        """A path as the user wrote it: relative to the recipe's folder."""
        try:
            return os.path.relpath(path, self.root)
        except ValueError:   # another drive (Windows)
            return path


# ---------------------------------------------------------------------------------------------
# validation helpers


class _Table:
    """Reads keys from one TOML table, checking types; `done()` rejects keys nobody asked for."""

    def __init__(self, recipe_name: str, where: str, data, allowed_hint: str = ""):
        self.name = recipe_name
        self.where = where
        if not isinstance(data, dict):
            raise self.error(f"must be a table, got {_typename(data)}", key=None)
        self.data = data
        self.seen: set[str] = set()

    def error(self, message: str, key: str | None) -> RecipeError:
        where = self.where if key is None else (f"{self.where}.{key}" if self.where else key)
        # the document's own top level has no key: no empty "recipe x: : ..." field
        return RecipeError(f"recipe {self.name}: {where}: {message}" if where
                           else f"recipe {self.name}: {message}")

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, kind: str, default=None, *, choices=None, minimum=None,
            above=None, maximum=None, required=False):
        self.seen.add(key)
        if key not in self.data:
            if required:
                raise self.error("is required", key)
            return default
        value = self.data[key]
        if kind == "str":
            if not isinstance(value, str) or not value:
                raise self.error(f"must be a non-empty string, got {value!r}", key)
            if choices and value not in choices:
                raise self.error(f"{value!r} is not allowed; allowed: {', '.join(choices)}", key)
        elif kind == "bits":
            # bits = 8 and bits = "8" both mean 8-bit
            shown = value
            if isinstance(value, int) and not isinstance(value, bool):
                value = str(value)
            if value not in BITS:
                raise self.error(f"{shown!r} is not allowed; allowed: 8, 16, \"half\", \"float\"",
                                 key)
        elif kind == "bool":
            if not isinstance(value, bool):
                raise self.error(f"must be true or false, got {value!r}", key)
        elif kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.error(f"must be an integer, got {value!r}", key)
        elif kind == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self.error(f"must be a number, got {value!r}", key)
            value = float(value)   # 1 and 1.0 must give the same product key
            if not math.isfinite(value):
                raise self.error(f"must be a finite number, got {value!r}", key)
        elif kind in ("vec3", "size"):
            n = 3 if kind == "vec3" else 2
            if (not isinstance(value, list) or len(value) != n
                    or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
                raise self.error(f"must be a list of {n} numbers, got {value!r}", key)
            if kind == "size":
                if any(not isinstance(v, int) for v in value):
                    raise self.error(f"must be two integers [width, height], got {value!r}", key)
                value = tuple(int(v) for v in value)
            else:
                value = tuple(float(v) for v in value)
                if not all(math.isfinite(v) for v in value):
                    raise self.error(f"must hold finite numbers, got {value!r}", key)
        elif kind == "table":
            if not isinstance(value, dict):
                raise self.error(f"must be a table, got {_typename(value)}", key)
        elif kind == "list":
            if not isinstance(value, list):
                raise self.error(f"must be a list, got {_typename(value)}", key)
        else:  # pragma: no cover - programming error
            raise AssertionError(kind)
        raw = self.data[key]
        if minimum is not None and _num(value) is not None and _num(value) < minimum:
            raise self.error(f"must be >= {minimum:g}, got {raw!r}", key)
        if above is not None and _num(value) is not None and _num(value) <= above:
            raise self.error(f"must be > {above:g}, got {raw!r}", key)
        if maximum is not None and _num(value, max) is not None and _num(value, max) > maximum:
            raise self.error(f"must be <= {maximum:g}, got {raw!r}", key)
        return value

    def done(self) -> None:
        extra = sorted(set(self.data) - self.seen)
        if extra:
            allowed = ", ".join(sorted(self.seen))
            raise self.error(f"unknown key {extra[0]!r}; allowed here: {allowed}", key=None)


def _num(value, pick=min):
    """The number a bound is checked against: the value, or for a tuple its smallest (``pick``:
    its largest, for an upper bound); None for anything else."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value
    if isinstance(value, tuple) and value and all(isinstance(v, (int, float)) for v in value):
        return pick(value)
    return None


def _typename(value) -> str:
    return {dict: "a table", list: "a list", str: "a string", bool: "a boolean",
            int: "an integer", float: "a number"}.get(type(value), type(value).__name__)


def _path(table: _Table, root: str, key: str, exts=IMAGE_EXTS, required=False,
          expand=True) -> str | None:
    value = table.get(key, "str", required=required)
    if value is None:
        return None
    if "\0" in value:
        raise table.error(f"{value!r} holds a NUL character, which no file name can", key)
    if exts and os.path.splitext(value)[1].lower() not in exts:
        raise table.error(f"{value!r} has an unsupported extension; allowed: {', '.join(exts)}", key)
    if not expand and value.startswith("~"):
        raise table.error(f"{value!r}: an output path is relative to the recipe's folder and "
                          f"'~' is not expanded in it; write the path out (and see [build] root)",
                          key)
    return os.path.normpath(os.path.join(root, os.path.expanduser(value) if expand else value))


def resolved(path: str) -> str:
    """`path` with `..` and every symlinked folder resolved, the last component kept as written.

    The last component is not followed: writing an output replaces a symlink there by a file
    (atomic rename), it never writes through it.
    """
    folder, base = os.path.split(os.path.abspath(path))
    return os.path.join(os.path.realpath(folder), base) if base else os.path.realpath(folder)


def inside(path: str, root: str) -> bool:
    """True when the resolved `path` is `root` or lies below it (`root` already resolved)."""
    try:
        return os.path.commonpath([resolved(path), root]) == root
    except ValueError:   # another drive (Windows), or relative vs absolute
        return False


def confine(path: str, root: str, *, recipe: str, key: str, written: str) -> None:
    """RecipeError unless the output `path` resolves inside `root` (issue 13: a recipe writes only
    inside its project). `written`: the value as the recipe holds it, for the message."""
    if not inside(path, root):
        raise RecipeError(
            f"recipe {recipe}: {key}: {written!r} resolves to {resolved(path)}, outside "
            f"{root}; a build writes only inside the recipe's folder (set [build] root to a folder "
            f"above it, or pass --allow-outside, to write elsewhere)")


def _check_root_moved_by_the_user(build: _Table, written: str, write_root: str, recipe_dir: str) -> None:
    """A recipe cannot widen its own fence: `[build] root` outside the recipe's folder (above it or
    beside it) must lie inside the folder mrtool runs from, where the user chose to work. Without
    this, a recipe from elsewhere could set `root = "/"` and replace mrtool-made files anywhere
    (another project's textures: docs/recipes.md, Where a build may write)."""
    if inside(write_root, recipe_dir):
        return   # the fence narrowed or unchanged
    try:
        cwd = os.path.realpath(os.getcwd())
    except OSError:   # the working directory was removed: no folder the user chose
        cwd = None
    if cwd is not None and inside(write_root, cwd):
        return
    raise build.error(
        f"{written!r} ({write_root}) lies outside the recipe's folder ({recipe_dir}) and outside the "
        f"folder mrtool runs from ({cwd or 'a folder that no longer exists'}); a recipe may move its fence only within the folder the "
        f"build runs from: run it from {write_root}, or pass --allow-outside",
        "root")


def _name_ok(table: _Table, name: str) -> None:
    # names become product names, cache labels and make targets: keep them simple
    if not name or not all(c.isalnum() or c in "-_" for c in name):
        raise table.error(f"name {name!r} may only hold letters, digits, '-' and '_'", key=None)


# ---------------------------------------------------------------------------------------------
# the schema


def parse_recipe(data: dict, path: str, *, cache: str | None = None,
                 allow_outside: bool = False) -> Recipe:
    """Validate a parsed TOML document. `path` is the recipe file; `cache` overrides [build] cache.

    Every output (materials' and previews' `out`, and `[build] out`) must resolve inside the write
    root: `[build] root` when the recipe sets it (relative to the recipe's folder), else the
    recipe's folder, after resolving `..` and symlinked folders. `allow_outside` lifts the rule
    (`mrtool build --allow-outside`). The cache folder is mrtool's own and may be anywhere (a
    shared farm cache, docs/farm.md).
    """
    path = os.path.abspath(path)
    root = os.path.dirname(path)
    name = os.path.basename(path)
    top = _Table(name, "", data)

    build = _Table(name, "build", top.get("build", "table", {}))
    schema = build.get("schema", "int", SCHEMA_VERSION)
    if schema != SCHEMA_VERSION:
        raise build.error(f"schema {schema} is not supported; this mrtool reads schema "
                          f"{SCHEMA_VERSION}", "schema")
    cache_dir = build.get("cache", "str", DEFAULT_CACHE)
    out_raw = build.get("out", "str", DEFAULT_OUT)
    root_raw = build.get("root", "str", None)
    build.done()
    cache_dir = os.path.normpath(os.path.join(root, os.path.expanduser(cache or cache_dir)))
    # `~` is expanded in [build] root only: that key exists to be set on purpose; in an output
    # path it is an ordinary folder name (a recipe from elsewhere must not reach the home folder)
    if out_raw.startswith("~"):
        raise build.error(f"{out_raw!r}: an output folder is relative to the recipe's folder and "
                          f"'~' is not expanded in it; write the path out (and see [build] root)",
                          "out")
    out_dir = os.path.normpath(os.path.join(root, out_raw))
    if os.path.isfile(out_dir):   # found by the first material's output, and blamed on its out key
        raise build.error(f"{out_raw!r} is a file, not a folder; give the folder the outputs go to", "out")
    write_root = os.path.realpath(os.path.join(root, os.path.expanduser(root_raw or ".")))
    if root_raw is not None and not os.path.isdir(write_root):
        raise build.error(f"{root_raw!r} ({write_root}) is not an existing folder", "root")
    if root_raw is not None and not allow_outside:
        _check_root_moved_by_the_user(build, root_raw, write_root, os.path.realpath(root))

    def check_out(out: str, key: str, written: str) -> None:
        if not allow_outside:
            confine(out, write_root, recipe=name, key=key, written=written)
        if inside(out, os.path.realpath(cache_dir)):   # the cache is tagged for backup tools to skip, and may be cleared
            raise RecipeError(
                f"recipe {name}: {key}: {written!r} lies in the cache folder {resolved(cache_dir)} ([build] cache "
                f"or --cache): the cache is mrtool's own, tagged so that backup tools skip it, and removing it "
                f"must lose nothing; write outputs elsewhere (or move the cache)")

    check_out(out_dir, "build.out", out_raw)

    sources = {}
    for sname, sdata in top.get("sources", "table", {}).items():
        t = _Table(name, f"sources.{sname}", sdata)
        _name_ok(t, sname)
        depth = _path(t, root, "depth")
        height = _path(t, root, "height")
        if depth and height:
            raise t.error("give either depth (white = deep) or height (white = high), not both", None)
        synth = t.get("synth", "str", choices=SYNTH_KINDS)
        size = t.get("size", "int", 256, minimum=4, maximum=MAX_IMAGE_SIDE)
        seed = t.get("seed", "int", 0, minimum=0)
        src = Source(
            name=sname,
            depth=depth or height,
            height=height is not None,
            normal=_path(t, root, "normal"),
            green=t.get("green", "str", None, choices=GREEN),
            ao=_path(t, root, "ao"),
            color=_path(t, root, "color"),
            relief=_path(t, root, "relief"),
            synth=synth,
            synth_size=size,
            synth_seed=seed,
            make_tileable=t.get("make_tileable", "bool", False),
        )
        t.done()
        givers = [k for k in ("depth", "relief", "synth") if getattr(src, k)]
        if len(givers) > 1:
            raise t.error(f"gives its relief twice ({' and '.join(givers)}); keep one", None)
        if not givers and not src.color:
            raise t.error("needs one of depth, height, relief, synth or color (a photo to derive "
                          "depth and normals from)", None)
        if src.relief and (src.normal or src.ao):
            raise t.error("a packed relief already holds normal and AO; drop normal/ao", None)
        if (src.synth is None) and (t.has("size") or t.has("seed")):
            raise t.error("size and seed only apply to synth sources", None)
        if src.synth is not None and src.synth not in SEEDED_SYNTH_KINDS and t.has("seed"):   # as synth --seed
            raise t.error(f"only noise is random; synth {src.synth!r} has no seed (drop seed)", "seed")
        if t.has("green") and not src.normal:   # as pack refuses --green without --normal
            raise t.error("green is the convention of the source's normal map, and it gives none (its normals "
                          "come from the depth); drop green or give normal", "green")
        if src.make_tileable:
            _check_tileable(t, src)
        sources[sname] = src

    materials = {}
    for mname, mdata in top.get("materials", "table", {}).items():
        where = f"materials.{mname}"
        t = _Table(name, where, mdata)
        _name_ok(t, mname)
        out = _path(t, root, "out", expand=False) or os.path.join(out_dir, f"{mname}.png")
        check_out(out, f"{where}.out", t.data.get("out", os.path.relpath(out, root)))
        ext = os.path.splitext(out)[1].lower()
        problem = channels_problem(out, RELIEF_CHANNEL_COUNT)
        if problem is not None:   # found now, not by the step's write at the end of a bake
            raise t.error(f"{t.data.get('out')}: a material is a packed RGBA relief texture; {problem}", "out")
        bits = t.get("bits", "bits", _default_bits(ext))
        bake = _Table(name, f"{where}.bake", t.get("bake", "table", {}))
        directions = bake.get("directions", "int", DEFAULT_AO_DIRECTIONS, minimum=MIN_AO_DIRECTIONS,
                              maximum=MAX_AO_DIRECTIONS)
        filtered = bake.get("filtered", "bool", True)
        bake.done()
        derive = _derive_table(name, f"{where}.derive", t.get("derive", "table", {}))
        raw_layers = t.get("layers", "list", required=True)
        if not raw_layers:
            raise t.error("needs at least one layer", "layers")
        layers = []
        for i, ldata in enumerate(raw_layers):
            lw = f"{where}.layers[{i}]"
            lt = _Table(name, lw, ldata)
            src = lt.get("source", "str", required=True)
            if src not in sources:
                raise lt.error(f"unknown source {src!r}; declared sources: "
                               f"{', '.join(sources) or '(none)'}", "source")
            layers.append(LayerSpec(
                path=src,
                wn=lt.get("wn", "float", 1.0, minimum=0.0),
                wd=lt.get("wd", "float", 1.0, minimum=0.0),
                tile=lt.get("tile", "float", 1.0, minimum=TILE_RANGE[0], maximum=TILE_RANGE[1]),
                derive=_derive_table(name, f"{lw}.derive", lt.get("derive", "table", {})),
                where=lw,
            ))
            lt.done()
            if layers[-1].derive and sources[src].provides != "color":
                raise lt.error(f"source {src!r} gives its relief ({sources[src].provides}), so nothing is derived "
                               "from a photo for this layer; drop derive here", "derive")
            wrap = {**derive, **layers[-1].derive}.get("wrap", True)
            if sources[src].make_tileable and sources[src].provides == "color" and not wrap:
                raise lt.error(f"sources.{src} sets make_tileable, so its photo tiles; derive.wrap = false "
                               "would mirror it at the borders, and the maps would not tile: drop one of the two",
                               "derive" if "wrap" in layers[-1].derive else None)
        extra_out = {}
        for key in ("bent_normal", "horizons", "curvature"):
            extra = _path(t, root, key, expand=False)
            if extra is not None:
                problem = horizon_problem(extra) if key == "horizons" else None
                if problem is not None:
                    raise t.error(problem, key)
                check_out(extra, f"{where}.{key}", t.data.get(key))
                extra_out[key] = extra
        bent_green = t.get("bent_normal_green", "str", "opengl", choices=GREEN)
        if t.has("bent_normal_green") and "bent_normal" not in extra_out:
            raise t.error("is the convention of the bent normal map, and the material writes none: give "
                          "bent_normal too, or drop it", "bent_normal_green")
        color = _color_source(t, sources)
        mat = Material(
            name=mname, layers=tuple(layers), out=out, bits=bits,
            depth_scale=t.get("depth_scale", "float", DEFAULT_DEPTH_SCALE, above=0.0,
                              maximum=MAX_DEPTH_SCALE),
            ao=t.get("ao", "str", "multiply", choices=AO_MODES),
            ao_rescale=t.get("ao_rescale", "bool", False),
            normals=t.get("normals", "str", "weighted", choices=NORMAL_MODES),
            size=t.get("size", "int", None, minimum=1, maximum=MAX_IMAGE_SIDE),
            allow_seams=t.get("allow_seams", "bool", False),
            color=color, directions=directions, filtered=filtered, derive=derive, where=where,
            bent_normal_green=bent_green, **extra_out,
        )
        t.done()
        if not mat.allow_seams:  # found here, before any step runs, and named by its key
            for i, layer in enumerate(layers):
                if not is_whole(layer.tile):
                    raise t.error(f"{layer.tile:g} is not a whole number. "
                                  + seams_explained(f"set allow_seams = true in [{where}]"), f"layers[{i}].tile")
        if sum(layer.wn for layer in layers) == 0.0:
            raise t.error("the normal weights wn of all layers are 0: Eq. 1 divides by their sum",
                          "layers")
        if sum(layer.wd for layer in layers) == 0.0:
            raise t.error("the depth weights wd of all layers are 0: Eq. 2 divides by their sum",
                          "layers")
        _check_bits(t, ext, bits)
        materials[mname] = mat

    previews = {}
    for pname, pdata in top.get("previews", "table", {}).items():
        where = f"previews.{pname}"
        t = _Table(name, where, pdata)
        _name_ok(t, pname)
        if pname in materials:
            raise t.error(f"{pname!r} names a material too; target names must be unique", None)
        mat = t.get("material", "str", required=True)
        if mat not in materials:
            raise t.error(f"unknown material {mat!r}; declared materials: "
                          f"{', '.join(materials) or '(none)'}", "material")
        mesh = t.get("mesh", "str", "plane")
        if mesh not in MESH_NAMES:
            if os.path.splitext(mesh)[1].lower() not in MESH_EXTS:
                raise t.error(f"{mesh!r} is neither a built-in mesh ({', '.join(MESH_NAMES)}) "
                              f"nor a mesh file ({', '.join(MESH_EXTS)})", "mesh")
            mesh = os.path.normpath(os.path.join(root, os.path.expanduser(mesh)))
        out = _path(t, root, "out", expand=False) or os.path.join(out_dir, f"{pname}.png")
        check_out(out, f"{where}.out", t.data.get("out", os.path.relpath(out, root)))
        color = _color_source(t, sources)
        prev = Preview(
            name=pname, material=mat, out=out, mesh=mesh,
            size=t.get("size", "size", (512, 512), minimum=1, maximum=MAX_IMAGE_SIDE),
            eye=t.get("eye", "vec3"), target=t.get("target", "vec3"), up=t.get("up", "vec3"),
            fov=t.get("fov", "float", None, above=0.0),
            light=t.get("light", "vec3"),
            tile=t.get("tile", "float", 1.0, minimum=TILE_RANGE[0], maximum=TILE_RANGE[1]),
            depth_scale=t.get("depth_scale", "float", None, above=0.0,
                              maximum=MAX_DEPTH_SCALE),
            ao=t.get("ao", "bool", True),
            shadows=_shadows(t),
            spp=t.get("spp", "int", 1, minimum=1),   # one of SPP_VALUES: checked below
            color=color, where=where,
        )
        t.done()
        if prev.spp not in SPP_VALUES:   # refused now, not by the preview step mid-build
            raise t.error(f"{prev.spp} is not allowed; a square number of samples: "
                          f"{', '.join(map(str, SPP_VALUES))}", "spp")
        problem = render_memory_problem(*prev.size, prev.spp, size="size", spp_name="spp")
        if problem is not None:
            raise t.error(problem, "size")
        _check_camera(t, prev)
        previews[pname] = prev

    top.done()
    if not materials and not previews:
        raise top.error("declares no [materials.NAME] or [previews.NAME]: nothing to build", None)
    inputs = source_inputs(sources)
    outs: dict[str, str] = {}
    for target in list(materials.values()) + list(previews.values()):
        files = [("out", target.out)]
        # (not `path`: that is the recipe's own, which the Recipe below records)
        for key, extra in (target.extras.items() if isinstance(target, Material) else ()):
            files += [(key, f) for f in (horizon_files(extra) if key == "horizons" else [extra])]
        for key, out in files:
            if out in inputs:
                raise RecipeError(f"recipe {name}: {target.where}.{key}: {out} is the input "
                                  f"{inputs[out]}; an output must not overwrite an input")
            if out in outs:
                raise RecipeError(f"recipe {name}: {target.where}.{key}: {out} is also the output "
                                  f"of {outs[out]}")
            outs[out] = f"{target.where}.{key}" if key != "out" else target.where
    return Recipe(path=path, root=root, cache=cache_dir, out=out_dir, sources=sources,
                  materials=materials, previews=previews,
                  write_root="" if allow_outside else write_root)


#: The keys of a source that name files, in the order messages list them.
SOURCE_FILE_ROLES = ("depth", "normal", "ao", "color", "relief")


def source_inputs(sources: dict, *, written: bool = False) -> dict[str, str]:
    """Every file the sources name -> where ("sources.rock.depth"), for messages and for the checks
    that no output is an input; a file named twice (a normal map with the height in its alpha) by
    its first role. ``written``: a height map by the key the recipe gives it ("sources.rock.height")
    rather than by its role."""
    inputs: dict[str, str] = {}
    for src in sources.values():
        for role in SOURCE_FILE_ROLES:
            path = getattr(src, role)
            if path:
                key = "height" if written and role == "depth" and src.height else role
                inputs.setdefault(path, f"sources.{src.name}.{key}")
    return inputs


def _check_tileable(t: _Table, src: Source) -> None:
    """`make_tileable = true` makes a colour photo and a depth or height map tile (mrtool
    make-tileable works channel by channel); maps that cannot be made to tile that way are refused
    with what to do instead."""
    if src.synth:
        raise t.error("a synthetic map tiles already; drop make_tileable", "make_tileable")
    if src.relief:
        raise t.error("a packed relief's normals cannot be made to tile channel by channel: make the depth it "
                      "was packed from tile (mrtool make-tileable) and give that as depth", "make_tileable")
    for key in ("normal", "ao"):
        if getattr(src, key):
            made = "normals are" if key == "normal" else "AO is"
            raise t.error(f"make_tileable makes the colour and the depth tile, not a {key} map: drop {key} "
                          f"(the {made} then computed from the tiled depth), or make the maps tile by hand",
                          "make_tileable")


def _color_source(t: _Table, sources: dict) -> str | None:
    """A material's or preview's `color`: a declared source that gives a colour photo (one that
    gives none would leave the preview grey without a word)."""
    color = t.get("color", "str")
    if color is None:
        return None
    if color not in sources:
        raise t.error(f"unknown source {color!r}; declared sources: {', '.join(sources)}", "color")
    if not sources[color].color:
        with_photo = [n for n, src in sources.items() if src.color]
        raise t.error(f"source {color!r} gives no colour photo (no color key); sources with one: "
                      f"{', '.join(with_photo) or '(none)'}", "color")
    return color


def _check_camera(t: _Table, prev: Preview) -> None:
    """What the preview's camera would refuse mid-build, refused when the recipe is read, by the
    camera's own rules (mrtool.preview.camera_problem; only what the recipe gives is checked: the
    defaults depend on the mesh)."""
    problem = camera_problem(eye=prev.eye, target=prev.target, up=prev.up, fov=prev.fov, light=prev.light,
                             names={key: key for key in CAMERA_FLAGS})
    if problem is not None:
        raise t.error(problem[1], problem[0])


def _shadows(t: _Table):
    """A preview's ``shadows``: true or "ray" (shadow rays), false or "off", "horizon" (the
    8-azimuth horizon map, as ``preview --shadows horizon``). The booleans' product keys stay."""
    t.seen.add("shadows")
    value = t.data.get("shadows", True)
    if isinstance(value, bool):
        return value
    if value in ("ray", "off"):
        return value == "ray"
    if value == "horizon":
        return value
    raise t.error(f"must be true, false, \"ray\", \"horizon\" or \"off\", got {value!r}", "shadows")


def _derive_table(name: str, where: str, data: dict) -> dict:
    """The derive parameters (mrtool derive): preset, detail weights, invert, wrap, plateaus."""
    t = _Table(name, where, data)
    out = {}
    for key, kind in (("preset", "str"), ("invert", "bool"), ("wrap", "bool"), ("plateaus", "bool")):
        value = t.get(key, kind, choices=tuple(DERIVE_PRESETS) if key == "preset" else None)
        if value is not None:
            out[key] = value
    detail = t.get("detail", "table")
    if detail is not None:
        dt = _Table(name, f"{where}.detail", detail)
        # every band asked for, so that an unknown key's message lists them all
        weights = {k: dt.get(k, "float", minimum=0.0) for k in DETAIL_BANDS}
        dt.done()
        out["detail"] = {k: v for k, v in weights.items() if v is not None}
        if len(out["detail"]) == len(DETAIL_BANDS) and not any(out["detail"].values()):
            # a band left out keeps weight 1 (mrtool derive --detail)
            raise dt.error("all band weights are 0; at least one must be above 0", None)
    t.done()
    return out


def _default_bits(ext: str) -> str:
    # Materials always get explicit bits: intermediates are float EXR, and "the first input's
    # pixel type" would otherwise ask a PNG to hold floats.
    return {".exr": "half", ".jpg": "8", ".jpeg": "8"}.get(ext, "16")


#: A material's output holds R, G, B, A (mrtool.io.RELIEF_CHANNELS).
RELIEF_CHANNEL_COUNT = len(RELIEF_CHANNELS)


def _check_bits(t: _Table, ext: str, bits: str) -> None:
    """The writer's own table (mrtool.io.output_format): a TIFF holds no half floats."""
    _, ok = output_format("out" + ext)
    if bits not in ok:
        shown = f"{bits}-bit" if bits in ("8", "16") else bits   # "float", never "float-bit"
        raise t.error(f"a {ext} file cannot hold {shown} pixels; allowed for {ext}: "
                      f"{', '.join(ok)}", "bits")


def load_recipe(path: str, *, cache: str | None = None, allow_outside: bool = False) -> Recipe:
    """Read and validate a recipe file (TOML through mrtool.io.read_toml)."""
    from mrtool.io import read_toml

    return parse_recipe(read_toml(path), path, cache=cache, allow_outside=allow_outside)
