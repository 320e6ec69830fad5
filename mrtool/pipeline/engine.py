"""The build: decide what is out of date, explain why, run it, put outputs in place.

1. Plan the products the requested targets need (mrtool.pipeline.graph): every product gets its
   key from its inputs' contents, its parameters and the mrtool version.
2. Decide, top-down from the targets: an output whose recorded key matches and whose bytes are
   the ones the cache holds is up to date; otherwise the target's cache entry is needed; an entry
   that is missing or fails verification is rebuilt, and so on down to the sources. Nothing else is
   looked at: intermediates of an up-to-date target are not even verified.
3. Run the products to build through an `Executor`, submitting each once its dependencies are
   done; copy each finished target into place (atomic) at once, so an interrupted build keeps what
   it finished.
4. Record what was built (for the next dry run's explanations), write the depfile.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from dataclasses import dataclass, field

from mrtool import __version__
from mrtool.errors import MrtoolError, OutputError, UsageError, few
from mrtool.fsutil import atomic_copy
from mrtool.pipeline.cache import Cache
from mrtool.pipeline.executor import Executor, Job, make_executor
from mrtool.pipeline.graph import Plan, Product, plan
from mrtool.pipeline.hashing import FileHasher, sha256_file
from mrtool.pipeline.progress import Progress
from mrtool.pipeline.recipe import DEFAULT_CACHE, Recipe, load_recipe


class BuildFailed(MrtoolError):
    """A product's step failed; the message names the product and the recipe key."""


class BuildInterrupted(MrtoolError):
    """SIGINT or SIGTERM: finished products are kept; the next build finishes the job."""

    def __init__(self, signum: int, message: str = ""):
        super().__init__(message or f"build interrupted by {signal.Signals(signum).name}")
        self.signum = signum
        self.exit_code = 128 + signum


@dataclass
class BuildReport:
    recipe: str
    targets: list[str]
    built: list[str] = field(default_factory=list)          # product names computed
    reused: list[str] = field(default_factory=list)         # entries another build made meanwhile
    written: list[str] = field(default_factory=list)        # output paths written
    up_to_date: list[str] = field(default_factory=list)     # output paths left as they were
    plan: list[dict] = field(default_factory=list)          # dry run: what and why
    seconds: float = 0.0
    dry_run: bool = False
    depfile: str | None = None

    @property
    def nothing_to_do(self) -> bool:
        return not self.built and not self.written and not self.plan

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("recipe", "targets", "built", "reused", "written",
                                               "up_to_date", "plan", "seconds", "dry_run",
                                               "depfile")} | {"nothing_to_do": self.nothing_to_do}


# ---------------------------------------------------------------------------------------------


def thread_budget(threads: int | None, jobs: int) -> int:
    """Threads for each of `jobs` processes so that the total stays within the thread rule.

    The total is `threads` (the global --threads) or the rule's count (mrtool.threads: MRTOOL_THREADS,
    1 under make -j, else all cores); each process gets total // jobs, at least 1.
    """
    from mrtool import threads as rule

    total = threads if threads is not None else rule.current()
    return max(1, total // max(1, jobs))


class _Builder:
    def __init__(self, recipe: Recipe, targets, *, cache: Cache, force: bool,
                 progress: Progress):
        self.recipe = recipe
        self.cache = cache
        self.force = force
        self.progress = progress
        self.hasher = FileHasher(os.path.join(cache.root, "filehashes.json"))
        self.plan: Plan = plan(recipe, targets, hasher=self.hasher)
        self.state = cache.load_state(recipe.path)
        self.verified: dict[str, tuple[bool, str]] = {}
        self.to_build: dict[Product, list[str]] = {}     # product -> reasons
        self.restore: dict[Product, list[tuple[str, str, str]]] = {}   # (out, path, reason)
        self.up_to_date: list[str] = []
        self.out_records: dict[str, dict] = {}
        self.done: set[Product] = set()

    # -- deciding ------------------------------------------------------------------------------

    def entry_ok(self, p: Product) -> tuple[bool, str]:
        if p.key not in self.verified:
            self.verified[p.key] = self.cache.verify(p.key, p.outputs)
        return self.verified[p.key]

    def require(self, p: Product, why: str) -> None:
        """Make sure p's entry will exist: reuse a verified one or plan to build it."""
        if p in self.to_build or p in self.done:
            return
        ok, problem = (False, "--force") if self.force else self.entry_ok(p)
        if ok:
            self.done.add(p)
            return
        reasons = self.explain(p, problem)
        self.to_build[p] = reasons
        for dep, _ in p.deps.values():
            self.require(dep, f"needed by {p.name}")

    def explain(self, p: Product, problem: str) -> list[str]:
        """Why p must be built: what changed since the last build of this recipe made it."""
        if problem == "--force":
            return ["--force"]
        rec = self.state["products"].get(p.name)
        if rec is None:
            return ["new: never built from this recipe"]
        if rec.get("key") == p.key:
            if problem == "not in the cache":
                return ["its cache entry was removed"]
            return [f"{problem}: rebuilding it"]
        reasons = []
        if rec.get("version") != __version__:
            reasons.append(f"mrtool version {rec.get('version')} -> {__version__}")
        if rec.get("kind") != p.kind:
            reasons.append(f"step {rec.get('kind')} -> {p.kind}")
        old = _flatten(rec.get("params", {}))
        new = _flatten(p.params)
        for k in sorted(set(old) | set(new)):
            if old.get(k, "unset") != new.get(k, "unset"):
                reasons.append(f"parameter {k} {_show(old.get(k, 'unset'))} -> "
                               f"{_show(new.get(k, 'unset'))}")
        old_files = rec.get("files", {})
        for role, path in sorted(p.files.items()):
            rel = self.recipe.rel(path)
            was = old_files.get(role)
            if was is None:
                reasons.append(f"new input {rel}")
            elif was[0] != rel:
                reasons.append(f"input {role}: {was[0]} -> {rel}")
            elif was[1] != p.file_hashes[role]:
                reasons.append(f"input {rel} changed")
        for role in sorted(set(old_files) - set(p.files)):
            reasons.append(f"no longer reads {old_files[role][0]}")
        old_deps = rec.get("deps", {})
        for role, (dep, _) in sorted(p.deps.items()):
            was = old_deps.get(role)
            if was is None or was[0] != dep.name:
                reasons.append(f"now reads {dep.name}")
            elif was[1] != dep.key:
                reasons.append(f"{dep.name} changed")
        for role in sorted(set(old_deps) - set(p.deps)):
            reasons.append(f"no longer reads {old_deps[role][0]}")
        # a product read twice (derive's depth and normal) is named once
        return list(dict.fromkeys(reasons)) or ["its key changed"]

    def output_status(self, p: Product, out: str, path: str) -> str | None:
        """None if the output file is up to date, else why not."""
        rel = self.recipe.rel(path)
        rec = self.state["outputs"].get(rel)
        try:
            st = os.stat(path)
        except OSError:
            return f"{rel} is missing"
        if rec is not None and rec.get("key") == p.key:
            if [st.st_size, st.st_mtime_ns] == [rec.get("size"), rec.get("mtime_ns")]:
                self.out_records[rel] = rec
                return None
            digest = sha256_file(path)
            if digest == rec.get("sha256"):
                self.out_records[rel] = {**rec, "size": st.st_size, "mtime_ns": st.st_mtime_ns}
                return None
            return f"{rel} was modified after mrtool wrote it"
        # no record of this key (first build with this cache, or inputs changed)
        expected = self.cache.file_hash(p.key, out) if self.cache.exists(p.key) else None
        if expected is not None and not self.force and sha256_file(path) == expected:
            self.out_records[rel] = {"key": p.key, "sha256": expected, "size": st.st_size,
                                     "mtime_ns": st.st_mtime_ns}
            return None
        return f"{rel} is out of date"

    def check_source_kinds(self) -> None:
        """Before any step runs: each source file that a product to build reads records, in its
        header, a kind its role in the recipe takes (a depth map given as a source's colour, a
        normal map as its height), or records none. Before, such a file failed its step after the
        others had run for as long as they took. Headers only (milliseconds), and only for what is
        to be built: a build with nothing to do reads none."""
        files = {path for p in self.to_build for path in p.files.values()}
        if not files:
            return
        from types import SimpleNamespace

        from mrtool import io, maps
        from mrtool.errors import InputError
        from mrtool.pipeline.recipe import SOURCE_FILE_ROLES

        accepted = {"color": ((maps.KIND_COLOR,), "a colour photo"),
                    "depth": (maps.DEPTH_KINDS, "a depth or height map (or a packed relief texture)"),
                    "height": (maps.DEPTH_KINDS, "a depth or height map (or a packed relief texture)"),
                    "normal": (maps.NORMAL_KINDS, "a normal map (or a packed relief texture)"),
                    "ao": (maps.AO_KINDS, "an AO map (or a packed relief texture)"),
                    "relief": (maps.RELIEF_KINDS, "a packed relief texture")}
        headers: dict[str, dict | None] = {}
        # every role of every file: one file may be named twice (depth and normal), and each role
        # must take what it records (a depth map given as a source's normal map too was found only
        # by the pack, after the AO had been baked)
        for src in self.recipe.sources.values():
            for role in SOURCE_FILE_ROLES:
                path = getattr(src, role)
                if not path or path not in files:
                    continue
                key = "height" if role == "depth" and src.height else role
                kinds, words = accepted[key]
                if role == "color" and src.provides != "color":   # only ever an albedo
                    kinds, words = maps.ALBEDO_KINDS, maps.ALBEDO_WORDS
                try:
                    if path not in headers:
                        headers[path] = io.header_metadata(path)
                    if headers[path] is not None:
                        maps.check_kind(SimpleNamespace(metadata=headers[path], path=self.recipe.rel(path)),
                                        kinds, words)
                except InputError as exc:
                    raise InputError(f"{self.recipe_label}: sources.{src.name}.{key}: {exc}") from None

    @property
    def recipe_label(self) -> str:
        """How messages name the recipe: "recipe scene.toml"."""
        return f"recipe {os.path.basename(self.recipe.path)}"

    def check_foreign(self) -> None:
        """Refuse, before any work, to replace a file mrtool did not make (issue 13).

        An output path that exists is mrtool's when this recipe's state records it, when its bytes
        are the cache's (output_status found it up to date), or when its header carries mrtool's
        metadata. Anything else (a user's file, a symlink) is only replaced with --force.
        """
        if self.force:
            return
        keys = {t.out: f"{t.where}.out" for t in (*self.recipe.materials.values(),
                                                   *self.recipe.previews.values())}
        for p, outs in self.restore.items():
            for _out, path, _why in outs:
                rel = self.recipe.rel(path)
                if not os.path.lexists(path) or rel in self.state["outputs"]:
                    continue
                from mrtool.io import made_by_mrtool

                if os.path.islink(path) or not made_by_mrtool(path):
                    what = "a symlink" if os.path.islink(path) else "a file mrtool did not make"
                    raise OutputError(
                        f"{self.recipe_label}: {keys.get(path, p.name)}: {rel} exists "
                        f"and is {what}; refusing to overwrite it (move it away, or pass --force to replace it)")

    def check_outputs(self) -> None:
        """Before any work: every output of the requested targets can be written (its missing
        folders can be made) and none is an input of the recipe, also through a symlink."""
        from mrtool.io import check_creatable, same_file

        keys = {t.out: f"{t.where}.out" for t in (*self.recipe.materials.values(),
                                                   *self.recipe.previews.values())}
        inputs = self.recipe.inputs
        for p, _out, path in self.plan.target_outputs():
            key = keys.get(path, p.name)
            for inp, where in inputs.items():
                if same_file(path, inp):
                    raise OutputError(f"{self.recipe_label}: {key}: "
                                      f"{path} is the input {where}; an output must not "
                                      f"overwrite an input")
            try:
                check_creatable(path)
            except OutputError as exc:
                raise OutputError(f"{self.recipe_label}: {key}: {exc}") from None

    def protected_files(self) -> dict:
        """Every file the depfile must not be ({path: what it is, for the message}): the recipe,
        the files its sources and previews read, and every output it declares."""
        files = {self.recipe.path: f"the {self.recipe_label}"}
        for path, key in self.recipe.inputs.items():
            files.setdefault(path, f"the input {key}")
        for path in self.plan.files:
            files.setdefault(path, f"the input {self.recipe.rel(path)}")
        for p in self.plan.products:
            for _out, path in p.target:
                files.setdefault(path, f"the output {self.recipe.rel(path)} of {p.name}")
        for t in (*self.recipe.materials.values(), *self.recipe.previews.values()):
            files.setdefault(t.out, f"the output {t.where}.out")
        return files

    def decide(self) -> None:
        for p, out, path in self.plan.target_outputs():
            why = None if self.force else self.output_status(p, out, path)
            if self.force:
                why = f"{self.recipe.rel(path)}: --force"
            if why is None:
                self.up_to_date.append(path)
                continue
            self.restore.setdefault(p, []).append((out, path, why))
            self.require(p, why)

    # -- running -------------------------------------------------------------------------------

    def job(self, p: Product) -> Job:
        inputs = dict(p.files)
        for role, (dep, out) in p.deps.items():
            inputs[role] = self.cache.file(dep.key, out)
        sources = {role: [path, p.file_stats.get(role), p.file_hashes[role]] for role, path in p.files.items()}
        return Job(key=p.key, name=p.name, kind=p.kind, params=p.params, inputs=inputs,
                   outputs=p.outputs, cache_root=self.cache.root, force=self.force, sources=sources)

    def named_inputs(self, p: Product, text: str) -> str:
        """A step's message with the cache files it read named by the products that made them
        ("wall.derive (depth.exr)") and its source files inside the recipe's folder by their paths
        relative to it (others stay absolute): a recipe user never sees the cache's paths."""
        for dep, out in p.deps.values():
            text = text.replace(os.fspath(self.cache.file(dep.key, out)), f"{dep.name} ({out})")
        for path in p.files.values():   # a source file in the recipe's folder: relative to it
            rel = self.recipe.rel(path)
            if not rel.startswith(".."):
                text = text.replace(os.fspath(path), rel)
        return text

    def failure(self, p: Product, res) -> str:
        """"building NAME (recipe key) failed: the step's message", its files named as in warnings."""
        where = f" ({p.where})" if p.where else ""
        return f"building {p.name}{where} failed: {recipe_words(self.named_inputs(p, str(res.error)))}"

    def materialise(self, p: Product, report: BuildReport) -> None:
        for out, path, _why in self.restore.pop(p, []):
            src = self.cache.file(p.key, out)
            with self.cache.lock(p.key, shared=True):   # no build replaces the entry meanwhile
                atomic_copy(src, path)
            st = os.stat(path)
            digest = self.cache.file_hash(p.key, out)
            self.out_records[self.recipe.rel(path)] = {
                "key": p.key, "sha256": digest, "size": st.st_size, "mtime_ns": st.st_mtime_ns}
            report.written.append(path)
            self.progress.wrote(self.recipe.rel(path))

    def run(self, executor_factory, report: BuildReport, keep_going: bool = False) -> None:
        """Build what is out of date. On a step's failure nothing more is started (what runs
        finishes); with ``keep_going`` (make -k) every product that does not need the failed one is
        built and written, each failure is said as it happens, and the error at the end names the
        outputs that could not be made."""
        todo = [p for p in self.plan.products if p in self.to_build]
        self.progress.start(len(todo), sum(len(v) for v in self.restore.values()))
        for p in list(self.restore):
            if p not in self.to_build:
                self.materialise(p, report)
        if not todo:
            return
        waiting = {p: {d for d, _ in p.deps.values() if d in self.to_build} for p in todo}
        users: dict[Product, list[Product]] = {p: [] for p in todo}
        for p in todo:
            for d in waiting[p]:
                users[d].append(p)
        ready = [p for p in todo if not waiting[p]]
        running: dict[str, Product] = {}
        failures = []
        executor: Executor = executor_factory(len(todo))
        cancel = True
        try:
            while ready or running:
                while ready and len(running) < executor.slots and (keep_going or not failures):
                    p = ready.pop(0)
                    executor.submit(self.job(p))
                    running[p.key] = p
                    self.progress.started(p.name)
                if not running:
                    break
                for res in executor.wait():
                    p = running.pop(res.key)
                    if not res.ok:
                        failures.append((p, res))
                        self.progress.failed(p.name)
                        if keep_going:
                            self.progress.error(f"{self.failure(p, res)} (going on: --keep-going)")
                        continue
                    self.done.add(p)
                    (report.reused if res.reused else report.built).append(p.name)
                    self.progress.finished(p.name, res.seconds,
                                           warnings=[recipe_words(self.named_inputs(p, w)) for w in
                                                     (res.info or {}).get("warnings") or ()],
                                           why=self.to_build.get(p, ()))
                    if p in self.restore:
                        self.materialise(p, report)
                    for q in users[p]:
                        waiting[q].discard(p)
                        if not waiting[q]:
                            ready.append(q)
            cancel = False
        finally:
            executor.close(cancel=cancel)
        if failures:
            p, res = failures[0]
            if keep_going:
                made = set(report.written) | set(self.up_to_date)
                missing = [self.recipe.rel(path) for _p, _o, path in self.plan.target_outputs()
                           if path not in made]
                err = BuildFailed(f"{len(failures)} step{'s' if len(failures) > 1 else ''} failed "
                                  f"({few([f.name for f, _ in failures], 4)}); not made: {few(missing, 4) or 'none'}; "
                                  f"the rest is done ({len(report.written)} written, {len(self.up_to_date)} "
                                  f"up to date)")
            else:
                more = f"; {len(failures) - 1} more failed" if len(failures) > 1 else ""
                err = BuildFailed(f"{self.failure(p, res)}{more}")
            # a step's usage error is a value the recipe gave (its camera, a tile factor): bad input
            # to the build, exit 1 like a recipe error; exit 2 stays for the build's own options
            err.exit_code = 1 if res.exit_code == 2 else res.exit_code
            err.detail = res.detail
            raise err

    # -- recording -----------------------------------------------------------------------------

    def record(self, products) -> dict:
        recs = {}
        for p in products:
            recs[p.name] = {
                "key": p.key, "kind": p.kind, "version": __version__, "params": p.params,
                "files": {r: [self.recipe.rel(f), p.file_hashes[r]] for r, f in p.files.items()},
                "deps": {r: [d.name, d.key] for r, (d, _) in p.deps.items()},
            }
        return recs

    def depfile_rules(self) -> list[tuple[str, list[str]]]:
        """(output, the recipe and the input files it is made from), one per target output: make
        then reruns only the outputs an edited input feeds."""
        return [(path, [self.recipe.path] + self.plan.files_of(p)) for p, _out, path in self.plan.target_outputs()]

    def touch_for_make(self) -> None:
        """An up-to-date output older than one of its own inputs (its depfile rule's) would make
        `make` rerun us every time; one older than inputs it does not read is left alone (every
        output was touched when any texture was, and make reran what depended on them)."""
        mtimes: dict[str, int] = {}

        def mtime(f):
            if f not in mtimes:
                try:
                    mtimes[f] = os.stat(f).st_mtime_ns
                except OSError:
                    mtimes[f] = 0
            return mtimes[f]

        for path, inputs in self.depfile_rules():
            newest = max(mtime(f) for f in inputs)
            rel = self.recipe.rel(path)
            try:
                st = os.stat(path)
            except OSError:
                continue
            if st.st_mtime_ns < newest:
                os.utime(path)
                st = os.stat(path)
                if rel in self.out_records:
                    self.out_records[rel] = {**self.out_records[rel],
                                             "mtime_ns": st.st_mtime_ns}


#: The steps are the commands' tasks, whose warnings name command-line flags; a recipe user never
#: typed those, so `build -v` says the recipe key instead (issue 13).
_FLAG_TO_KEY = (
    ("no --ao and no --bake-ao", 'ao = "none"'),
    ("--bits ", "bits = "),
    ("--allow-seams", "allow_seams = true"),
    ("--ao-rescale", "ao_rescale = true"),
    ("--depth-scale", "depth_scale"),
    ("--green", "green"),
    ("--no-wrap", "derive.wrap = false"),
    ("(--eye, --target)", "(eye, target)"),
    # the camera's rules as the preview step words them (mrtool.preview.camera_problem's flags)
    ("--eye", "eye"), ("--target", "target"), ("--up ", "up "), ("--fov", "fov"),
    ("--light-weight", "light_weight"), ("--light", "light"),
    ("`mrtool make-tileable` makes the photo tile first (use its result as the colour texture too)",
     "`make_tileable = true` on the source makes the photo tile first (previews then use the tiled colour too)"),
    ("`mrtool make-tileable` makes it tile", "`make_tileable = true` on the source makes it tile"),
)


def recipe_words(warning: str) -> str:
    """A step's warning with the flags it names turned into the recipe keys that set them."""
    import re

    # derive and bake-ao give the whole make-tileable command (the file, an output, what it holds);
    # the recipe's make_tileable needs none of it
    warning = re.sub(r"`mrtool make-tileable [^`]+` makes", "`mrtool make-tileable` makes", warning)
    for flag, key in _FLAG_TO_KEY:
        warning = warning.replace(flag, key)
    return warning


def _flatten(value, prefix="") -> dict:
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        out = {}
        for i, v in enumerate(value):
            out.update(_flatten(v, f"{prefix}[{i}]"))
        if not out:
            out[prefix] = value
        return out
    return {prefix: value}


def _show(v) -> str:
    return "unset" if v == "unset" else repr(v)


# ---------------------------------------------------------------------------------------------


def build(recipe_path: str, targets=(), *, jobs: int = 1, dry_run: bool = False,
          depfile: str | None = None, force: bool = False, verbosity: int = 1,
          cache: str | None = None, threads: int | None = None,
          executor: Executor | None = None, stream=None,
          allow_outside: bool = False, keep_going: bool = False) -> BuildReport:
    """Build `targets` of a recipe (all when empty). See mrtool.tasks.build for the options."""
    t0 = time.perf_counter()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise UsageError(f"-j/--jobs must be a whole number >= 1, got {jobs!r}")
    if verbosity not in (0, 1, 2):
        raise UsageError(f"verbosity must be 0 (-q), 1 or 2 (-v), got {verbosity!r}")
    if depfile is not None and (os.path.isdir(depfile) or not depfile.strip()):
        raise UsageError(f"--depfile {depfile!r}: give a file name (e.g. out/scene.d), not a folder")
    # --cache is a command-line path: relative to the current folder, not to the recipe
    recipe = load_recipe(recipe_path, cache=os.path.abspath(cache) if cache else None,
                         allow_outside=allow_outside)
    store = Cache(recipe.cache)
    stream = stream if stream is not None else sys.stderr
    progress = Progress(stream, verbosity=verbosity)

    def cache_error(exc):   # which setting chose that folder
        if cache:
            return OutputError(f"--cache {cache}: {exc}")
        if recipe.cache != os.path.join(os.path.dirname(recipe.path), DEFAULT_CACHE):
            return OutputError(f"recipe {os.path.basename(recipe.path)}: build.cache: {exc}")
        return exc

    try:   # every check before anything is written, the cache folder included
        store.check_own()
    except OutputError as exc:
        raise cache_error(exc) from None
    b = _Builder(recipe, targets, cache=store, force=force, progress=progress)
    report = BuildReport(recipe=recipe_path,
                         targets=list(b.plan.targets), dry_run=dry_run)
    b.check_outputs()
    b.decide()
    b.check_foreign()   # at once: decide() has just seen which outputs exist
    if not keep_going:   # with -k the steps those files feed fail, and the rest is built
        b.check_source_kinds()
    if depfile:   # a name make cannot hold, or a file the depfile must not replace, is refused now
        from mrtool.pipeline.depfile import check_depfile, depfile_text

        depfile_text(b.depfile_rules())
        check_depfile(depfile, protected=b.protected_files(), force=force)
    if not dry_run:
        try:
            store.ensure()
        except OutputError as exc:
            raise cache_error(exc) from None
        store.clean_stale()
    if dry_run:
        for p in b.plan.products:
            if p in b.to_build:
                report.plan.append({"product": p.name, "step": p.kind, "where": p.where,
                                    "action": "build", "why": b.to_build[p]})
        for p, outs in b.restore.items():
            for _out, path, why in outs:
                how = "after building" if p in b.to_build else "from the cache"
                report.plan.append({"product": p.name, "step": p.kind, "where": p.where,
                                    "action": "write", "output": recipe.rel(path),
                                    "why": [why, how]})
        report.up_to_date = [recipe.rel(x) for x in b.up_to_date]
        report.seconds = time.perf_counter() - t0
        # a dry run creates nothing, but may refresh the hashes of a cache that is one already: in
        # an empty folder (made by the user for it) they left a cache without its objects and tag,
        # which every later build then refused as "not an mrtool cache"
        if os.path.isdir(store.objects):
            b.hasher.save()
        return report

    def factory(n_products: int) -> Executor:
        if executor is not None:
            return executor
        # no more processes than products to build; a lone product gets every thread
        n = max(1, min(jobs, n_products))
        return make_executor(n, thread_budget(threads, n))

    interrupted = {}

    def on_signal(signum, frame):
        if "signum" in interrupted:   # a second signal while we clean up: finish cleaning up
            return
        interrupted["signum"] = signum
        raise BuildInterrupted(signum)

    old = {}
    if _main_thread():
        old[signal.SIGTERM] = signal.signal(signal.SIGTERM, on_signal)
    try:
        b.run(factory, report, keep_going=keep_going)
        b.touch_for_make()
    except BaseException as exc:
        progress.close()
        _save(b, store, recipe, ok_only=True)
        # a step may have turned the signal's exception into its own error: the flag decides
        signum = interrupted.get("signum") or (
            signal.SIGINT if isinstance(exc, KeyboardInterrupt) else None)
        if signum:
            raise BuildInterrupted(signum, f"build interrupted by {signal.Signals(signum).name}: "
                                   f"{len(report.built)} product{'' if len(report.built) == 1 else 's'} finished and kept; run the "
                                   f"same command again to finish") from None
        raise
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    _save(b, store, recipe, ok_only=False)
    if depfile:
        from mrtool.pipeline.depfile import write_depfile

        write_depfile(depfile, b.depfile_rules())
        report.depfile = depfile
    report.up_to_date = [recipe.rel(x) for x in b.up_to_date]
    report.written = [recipe.rel(x) for x in report.written]
    report.seconds = time.perf_counter() - t0
    progress.close()
    return report


def _save(b: _Builder, store: Cache, recipe: Recipe, *, ok_only: bool) -> None:
    products = [p for p in b.plan.products if p in b.done] if ok_only else b.plan.products
    recs = b.record(products)
    old_p, old_o = b.state["products"], b.state["outputs"]
    changed = (any(old_p.get(k) != v for k, v in recs.items())
               or any(old_o.get(k) != v for k, v in b.out_records.items()))
    if changed:   # a no-op build rewrites nothing
        store.save_state(recipe.path, recs, b.out_records)
    b.hasher.save()


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
