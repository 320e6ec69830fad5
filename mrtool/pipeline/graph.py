"""The product graph: from a validated recipe and the requested targets to keyed products.

Only what the requested targets need is planned: a zero-weight layer is dropped before its files
are looked at (never read, never hashed), and AO is only baked for a layer when something
downstream reads it (a material whose `ao` is not "none", or a preview that shows AO).

For one layer of a material (source S, the material's depth scale):

    S.depth  ──────────────┬─> normals  (unless S.normal)  ─┐
    S.synth ─> synth ──────┤                                 ├─> pack ─> relief
    S.color ─> derive ─────┴─> bake_ao  (only if AO needed; ─┘
                                         unless S.ao)
    S.relief: already a packed relief

With `make_tileable`, S.depth and S.color first go through make_tileable (a float EXR each), and
whatever read the file reads that (previews' colour too).

A material with one layer tiled once is that layer packed straight into the output format; with
several layers (or a tile factor) the layer reliefs go through combine (Eqs. 1-2). A preview renders
its material's relief (built without AO when the preview does not show AO).

Identical products are planned once: two materials sharing a layer share its normals, AO and pack
products (dedup by key), so a shared layer is computed once per build and cached once.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

from mrtool import __version__
from mrtool.errors import InputError, UsageError
from mrtool.pipeline import kinds
from mrtool.pipeline.hashing import FileHasher, key_of
from mrtool.pipeline.recipe import Material, Preview, Recipe, Source, source_inputs

EXR = kinds.INTERMEDIATE_EXT
FLOAT = kinds.INTERMEDIATE_BITS


@dataclass(eq=False)
class Product:
    name: str                                  # stable, human: "rock.normals", "stone"
    kind: str
    params: dict
    files: dict[str, str]                      # role -> absolute input file path
    deps: dict[str, tuple[Product, str]]       # role -> (product, its output name)
    outputs: tuple[str, ...]                   # output file names inside the cache entry
    where: str = ""                            # recipe key it comes from (messages)
    target: list[tuple[str, str]] = field(default_factory=list)  # (output name, final path)
    key: str = ""
    file_hashes: dict[str, str] = field(default_factory=dict)
    # role -> the input file's stat signature when it was hashed: the step checks the file still
    # holds that content before it reads it and after (mrtool.pipeline.hashing.unchanged)
    file_stats: dict[str, list] = field(default_factory=dict)
    # output name -> the key of the product whose output of that name has the same bytes (an AO
    # sweep that also makes extra maps: its ao.exr is the plain bake's). A product that reads the
    # output is keyed by that key, so its key does not depend on which of the two made the file.
    same_as: dict[str, str] = field(default_factory=dict)

    def __hash__(self):
        return id(self)

    def describe(self) -> str:
        return f"{self.name} ({self.kind})"


@dataclass
class Plan:
    recipe: Recipe
    products: list[Product]                    # topological order: deps first
    targets: dict[str, Product]                # requested target name -> product
    files: list[str]                           # every input file the targets depend on

    def target_outputs(self) -> list[tuple[Product, str, str]]:
        """Each (product, its output, target path) once, in target order. Two identical materials
        are one product written to two paths, listed under both targets: iterating `targets`
        would write (and check) each of its paths twice."""
        return [(p, out, path) for p in dict.fromkeys(self.targets.values()) for out, path in p.target]

    def files_of(self, product: Product) -> list[str]:
        """The input files `product` is made from, its dependencies' included (first seen first)."""
        seen: dict[str, None] = {}
        done: set[int] = set()
        stack = [product]
        while stack:
            p = stack.pop()
            if id(p) in done:
                continue
            done.add(id(p))
            for path in p.files.values():
                seen.setdefault(path, None)
            stack.extend(dep for dep, _ in reversed(list(p.deps.values())))
        return list(seen)

    def dependents(self) -> dict[Product, list[Product]]:
        out: dict[Product, list[Product]] = {p: [] for p in self.products}
        for p in self.products:
            for dep, _ in p.deps.values():
                out[dep].append(p)
        return out


class _Planner:
    def __init__(self, recipe: Recipe, hasher: FileHasher, targets: set[str]):
        self.recipe = recipe
        self.hasher = hasher
        self.by_key: dict[str, Product] = {}
        self.names: set[str] = set()
        self.order: list[Product] = []
        self.files: dict[str, None] = {}
        self.extras_of: dict[str, tuple[Product, list]] = {}   # material -> its AO+extras bake
        # a plain AO bake's key -> the first sweep with extra maps that gives that AO: a material whose
        # layer needs only the AO takes it from a sweep that another material's extra maps need,
        # instead of baking it twice (`plan` plans those first); keyed by the plain bake either way
        # (Product.same_as), so building one material alone or with the other changes no key
        self.ao_sweeps: dict[str, Product] = {}
        self.targets = targets   # the material targets: only theirs make extra maps
        # input file -> the recipe key that names it ("sources.rock.height"), for error messages
        self.declared: dict[str, str] = source_inputs(recipe.sources, written=True)

    # -- products ------------------------------------------------------------------------------

    def _hash(self, path, role, where):
        """The input's content hash; when it cannot be read, an InputError that names the recipe,
        the key that gives the file and what needs it ("recipe scene.toml: sources.rock.height
        /x/rock.png: no such file (needed by materials.m.layers[0] depth)")."""
        need = f"{where} {role}".strip()
        key = self.declared.get(path)
        name = os.path.basename(self.recipe.path)
        try:
            return self.hasher.hash(path, what=f"recipe {name}: {key or need}")
        except InputError as exc:
            if not key:
                raise
            raise InputError(f"{exc} (needed by {need})") from None

    def product(self, name, kind, params, *, files=None, deps=None, outputs, where="",
                alt=None, same_as=None) -> Product:
        files = files or {}
        deps = deps or {}
        key, file_hashes = self._key(kind, params, files, deps, outputs, where)
        if key in self.by_key:
            return self.by_key[key]
        if name in self.names and alt:
            name = alt
        base, n = name, 2
        while name in self.names:
            name = f"{base}~{n}"
            n += 1
        self.names.add(name)
        p = Product(name=name, kind=kind, params=params, files=dict(files), deps=dict(deps),
                    outputs=tuple(outputs), where=where, key=key, file_hashes=file_hashes,
                    file_stats={role: self.hasher.signatures.get(path) for role, path in files.items()},
                    same_as=dict(same_as or {}))
        self.by_key[key] = p
        self.order.append(p)
        return p

    def _key(self, kind, params, files, deps, outputs, where) -> tuple[str, dict]:
        """(the product's key, its input files' hashes): what the product is made from and how."""
        file_hashes = {}
        for role, path in files.items():
            file_hashes[role] = self._hash(path, role, where)
            self.files.setdefault(path, None)
        k = kinds.get(kind)
        doc = {
            "mrtool": __version__,
            "kind": kind,
            "kind_version": k.version,
            "params": params,
            # the file's name as well as its content: the tasks record input file names (never
            # folders) in the outputs' metadata; folders stay out so a moved project keeps its cache
            "files": {r: [os.path.basename(files[r]), file_hashes[r]] for r in sorted(files)},
            "deps": {r: [d.same_as.get(out, d.key), out] for r, (d, out) in sorted(deps.items())},
            "outputs": list(outputs),
        }
        return key_of(doc), file_hashes

    # -- a source's inputs ---------------------------------------------------------------------

    def source_file(self, src: Source, role: str):
        """A source's colour photo ("color") or depth/height map ("depth") as a ref: the file
        itself, or with `make_tileable` the product that makes it tile (mrtool make-tileable; one
        per file, shared by every material that reads it)."""
        path = getattr(src, role)
        if not src.make_tileable:
            return ("file", path)
        kind = "color" if role == "color" else ("height" if src.height else "depth")
        key = "height" if kind == "height" else role
        p = self.product(f"{src.name}.{key}.tileable", "make_tileable", {"kind": kind, "bits": FLOAT},
                         files={"image": path}, outputs=("image" + EXR,), where=f"sources.{src.name}.{key}")
        return ("dep", (p, "image" + EXR))

    # -- a layer's relief ---------------------------------------------------------------------

    def depth_and_normal(self, src: Source, mat: Material, layer_derive: dict, where: str):
        """-> (depth ref, normal ref, height flag). A ref is ("file", path) or ("dep", (p, out));
        the normal ref is None where the normals are the depth's own: the pack computes them (as
        `mrtool pack` without --normal), which costs less than writing and reading them as a file."""
        if src.provides == "depth":
            depth = self.source_file(src, "depth")
            height = src.height
        elif src.provides == "synth":
            p = self.product(f"{src.name}.synth", "synth",
                             {"kind": src.synth, "size": src.synth_size, "seed": src.synth_seed,
                              "bits": FLOAT},
                             outputs=("depth" + EXR,), where=f"sources.{src.name}")
            depth = ("dep", (p, "depth" + EXR))
            height = False
        else:  # colour photo: derive its depth (mrtool derive)
            how = {**mat.derive, **layer_derive}
            params, outputs = {"bits": FLOAT, **how}, ("depth" + EXR,)
            if how.get("wrap", True) is False:
                # one-sided differences at the borders: derive's own normals, at this depth scale
                params["depth_scale"] = mat.depth_scale
                outputs += ("normal" + EXR,)
            # else the normals are the depth's own, which the pack computes; the depth does not
            # depend on the depth scale, so materials at other depth scales share the derive
            files, deps = _split({"color": self.source_file(src, "color")})
            p = self.product(f"{src.name}.derive", "derive", params, files=files, deps=deps,
                             outputs=outputs, where=where, alt=f"{src.name}.derive@{mat.name}")
            normal = ("dep", (p, "normal" + EXR)) if "normal" + EXR in outputs else None
            return ("dep", (p, "depth" + EXR)), normal, False
        return depth, (("file", src.normal) if src.normal else None), height

    def layer_relief(self, mat: Material, layer, need_ao: bool, *, final_out: str | None,
                     bits: str, final_name: str = "", extras: bool = False):
        """The packed relief of one layer: ("file", path) for packed sources, else a product.
        ``extras``: the layer is the whole material, whose bent normal / horizons / curvature come
        out of the sweep that bakes this layer's AO (`extra_outputs`)."""
        src = self.recipe.sources[layer.path]
        if src.provides == "relief":
            return ("file", src.relief)
        depth, normal, height = self.depth_and_normal(src, mat, layer.derive, layer.where)
        refs = {"depth": depth} if normal is None else {"depth": depth, "normal": normal}
        if need_ao:
            if src.ao:
                refs["ao"] = ("file", src.ao)
            else:
                files, deps = _split({"depth": depth})
                params = {"depth_scale": mat.depth_scale, "directions": mat.directions,
                          "filtered": mat.filtered, "height": height, "bits": FLOAT}
                outputs, pairs = ("ao" + EXR,), []
                plain = self._key("bake_ao", params, files, deps, outputs, layer.where)[0]
                if extras and mat.extras:  # one sweep: the AO and the material's extra maps
                    names, pairs = extra_outputs(mat)
                    outputs += tuple(names)
                    params = {**params, "green": mat.bent_normal_green, "extra_bits": mat.bits}
                if pairs:
                    p = self.product(f"{src.name}.ao", "bake_ao", params,
                                     files=files, deps=deps, outputs=outputs,
                                     where=layer.where, alt=f"{src.name}.ao@{mat.name}",
                                     same_as={"ao" + EXR: plain})
                    self.ao_sweeps.setdefault(plain, p)
                    self.extras_of[mat.name] = (p, pairs)
                elif plain in self.ao_sweeps:   # another material's sweep bakes this AO already
                    p = self.ao_sweeps[plain]
                else:
                    p = self.product(f"{src.name}.ao", "bake_ao", params, files=files, deps=deps,
                                     outputs=outputs, where=layer.where, alt=f"{src.name}.ao@{mat.name}")
                refs["ao"] = ("dep", (p, "ao" + EXR))
        files, deps = _split(refs)
        ext = os.path.splitext(final_out)[1].lower() if final_out else EXR
        name = final_name if final_out else f"{src.name}.relief" + ("" if need_ao else "[no-ao]")
        params = {"depth_scale": mat.depth_scale, "height": height,
                  "green": src.green if src.normal else "opengl", "bits": bits}
        if mat.ao_rescale and "ao" in refs and refs["ao"][0] == "file":
            params["ao_rescale"] = True   # an AO file baked at another depth scale: Eq. 6 in the pack
        p = self.product(name, "pack", params,
                         files=files, deps=deps, outputs=("relief" + ext,), where=layer.where,
                         alt=f"{name}@{mat.name}")
        return ("dep", (p, "relief" + ext))

    def material(self, mat: Material, *, need_ao: bool, variant: str = "", extras: bool = True) -> Product:
        """The material's relief. ``extras``: its one layer's AO sweep also makes the material's
        extra maps (when it is a target; a preview needs only the relief, which is the same product
        either way: Product.same_as)."""
        active = mat.active_layers
        need_ao = need_ao and mat.ao != "none"
        ext = os.path.splitext(mat.out)[1].lower()
        single = len(active) == 1 and active[0].tile == 1.0 and not self.needs_combine(mat, active[0])
        # "rebake" bakes AO on the combined depth: the layers' own AO is then never read
        layer_ao = need_ao and (single or mat.ao != "rebake")
        if single:
            ref = self.layer_relief(mat, active[0], layer_ao, final_out=mat.out, bits=mat.bits,
                                    final_name=mat.name + variant, extras=extras)
            if ref[0] == "dep":
                return ref[1][0]
            # a packed relief used as it is still goes through combine, which writes the
            # material's format, bit depth and metadata
        refs = {}
        layers = []
        for i, layer in enumerate(active):
            refs[f"layer{i}"] = self.layer_relief(mat, layer, layer_ao, final_out=None, bits=FLOAT)
            layers.append({"wn": layer.wn, "wd": layer.wd, "tile": layer.tile})
        files, deps = _split(refs)
        return self.product(
            mat.name + variant, "combine",
            {"layers": layers, "size": mat.size, "ao": mat.ao if need_ao else "multiply",
             "ao_rescale": mat.ao_rescale and layer_ao, "normals": mat.normals,
             "allow_seams": mat.allow_seams, "bits": mat.bits},
            files=files, deps=deps, outputs=("relief" + ext,), where=mat.where)

    def needs_combine(self, mat: Material, layer) -> bool:
        """Whether a material of one layer tiled once still needs combine for what it asks, rather
        than its layer packed straight into the output: a `size` (combine resamples; the source's
        own size is not known before it is read) or normals "from-depth" over a given normal map.
        Elsewhere the two ways give the same relief, and packing is the cheaper."""
        src = self.recipe.sources[layer.path]
        return mat.size is not None or (mat.normals == "from-depth" and src.normal is not None)

    def extras(self, mat: Material, relief: Product) -> tuple[Product, list[tuple[str, str]]]:
        """Issue 17: the bent normal, horizon map and curvature of a material. Returns the product
        and its (output, target path) pairs: the sweep that baked the relief's AO when that was
        the material's one layer at its depth scale (`layer_relief`), else one bake of the
        material's relief (its depth at the depth scale it records: a combined material's
        extras describe the combined surface)."""
        if mat.name in self.extras_of:
            return self.extras_of[mat.name]
        outputs, pairs = extra_outputs(mat)
        p = self.product(mat.name + ".extras", "bake_extras",
                         {"directions": mat.directions, "green": mat.bent_normal_green},
                         deps={"relief": (relief, relief.outputs[0])}, outputs=tuple(outputs), where=mat.where)
        return p, pairs

    def preview(self, prev: Preview) -> Product:
        mat = self.recipe.materials[prev.material]
        mp = self.material(mat, need_ao=prev.ao, variant="" if prev.ao else "[no-ao]",
                           extras=prev.material in self.targets)
        mout = mp.outputs[0]
        refs = {"relief": ("dep", (mp, mout))}
        color = prev.color or mat.color
        if color is None:
            for layer in mat.active_layers:
                if self.recipe.sources[layer.path].color:
                    color = layer.path
                    break
        if color is not None and self.recipe.sources[color].color:
            refs["color"] = self.source_file(self.recipe.sources[color], "color")
        files, deps = _split(refs)
        params = {k: getattr(prev, k) for k in kinds.PREVIEW_KEYS}
        params = {k: (list(v) if isinstance(v, tuple) else v) for k, v in params.items()}
        if os.path.isabs(prev.mesh):
            files["mesh"] = prev.mesh
            params["mesh"] = None
        else:
            params["mesh"] = prev.mesh
        ext = os.path.splitext(prev.out)[1].lower()
        return self.product(prev.name, "preview", params, files=files,
                            deps=deps, outputs=("image" + ext,),
                            where=prev.where)


def extra_outputs(mat: Material) -> tuple[list[str], list[tuple[str, str]]]:
    """The cache output names of a material's extra maps and their (output, target path) pairs:
    a horizon map in PNG/TIFF is two files NAME_0, NAME_1 (mrtool.io.horizon_files), in the cache
    horizons_0, horizons_1."""
    from mrtool.io import horizon_files

    outputs, pairs = [], []
    for key, path in mat.extras.items():
        ext = os.path.splitext(path)[1].lower()
        many = horizon_files(key + ext) if key == "horizons" else [key + ext]
        outputs += many
        pairs += zip(many, horizon_files(path) if key == "horizons" else [path], strict=True)
    return outputs, pairs


def _split(refs: dict):
    files = {r: v for r, (t, v) in refs.items() if t == "file"}
    deps = {r: v for r, (t, v) in refs.items() if t == "dep"}
    return files, deps


def plan(recipe: Recipe, targets=(), *, hasher: FileHasher | None = None) -> Plan:
    """Plan the products the requested targets (material or preview names; all if empty) need."""
    names = list(targets) or recipe.targets
    for t in names:
        if t not in recipe.materials and t not in recipe.previews:
            raise UsageError(f"target {t!r} is not declared in {recipe.rel(recipe.path)}; "
                             f"targets: {', '.join(recipe.targets)}")
    planner = _Planner(recipe, hasher or FileHasher(), {t for t in names if t in recipe.materials})
    # the sweeps that make extra maps first, so that a material sharing such a layer's AO, planned
    # before it or after, reuses the sweep (its own key is the same either way: Product.same_as)
    for t in dict.fromkeys(names):
        if t in recipe.materials and recipe.materials[t].extras:
            planner.material(recipe.materials[t], need_ao=True)
    chosen: dict[str, Product] = {}
    for t in dict.fromkeys(names):
        if t in recipe.materials:
            mat = recipe.materials[t]
            p = planner.material(mat, need_ao=True)
            _set_target(p, mat.out, t)
            if mat.extras:
                ex, pairs = planner.extras(mat, p)
                for out, path in pairs:
                    if (out, path) not in ex.target:
                        ex.target.append((out, path))
                chosen[f"{t}.extras"] = ex
        else:
            prev = recipe.previews[t]
            p = planner.preview(prev)
            _set_target(p, prev.out, t)
        chosen[t] = p
    return Plan(recipe=recipe, products=planner.order, targets=chosen,
                files=list(planner.files))


def _set_target(p: Product, out: str, name: str) -> None:
    # two identical materials are one product written to two paths
    if (p.outputs[0], out) not in p.target:
        p.target.append((p.outputs[0], out))
