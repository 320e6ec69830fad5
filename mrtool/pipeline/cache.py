"""The content-addressed cache of built products.

Layout (under the cache folder, `.mrtool-cache/` beside the recipe by default)::

    objects/ab/<key>/<output files> + manifest.json   one entry per product key
    tmp/<key16>.<pid>.<random>/                        entries being built
    locks/<key>.lock                                   one builder per key at a time
    state/<recipe>-<hash>.json                         what the last build of a recipe made (dry-run)
    filehashes.json                                    stat cache of input hashes
    CACHEDIR.TAG                                       marks the folder as mrtool's cache

Whose folder it is: a build creates, repairs and clears things inside the cache folder (stale
temporary folders, a file where one of its subfolders belongs), so it works only in a folder that
is mrtool's: a new or empty one, one that holds mrtool's tag, or one that holds an objects folder and
nothing but the layout above (a cache made before the tag). Any other folder is refused before anything is
written: `[build] cache = "~"` in a recipe from elsewhere must not clear the user's ~/tmp. The tag
follows the Cache Directory Tagging Specification (https://bford.info/cachedir/), so backup tools
that honour it skip the cache.

Reliability rules (issue 7):
- An entry is built in its own temporary folder and committed by one `os.rename` of that folder:
  an entry is complete or absent. A build killed at any moment leaves at most a stale temporary
  folder, removed by a later build once its process is gone.
- The manifest records each file's size and SHA-256; an entry is verified before it is reused, so
  an entry truncated or damaged by hand is detected, removed and rebuilt.
- A per-key lock (flock) makes a second build that needs the same product wait for the first and
  then reuse its entry, instead of computing it twice; the state and stat-cache files are merged
  under a lock and replaced atomically.
- Readers hold the same lock shared (issue 13): a step reading a dependency's entry, and the copy
  of a target's entry to its output, run under `lock(key, shared=True)`. A builder holds it
  exclusively, so an entry is never removed or replaced while another build reads it. A forced
  rebuild builds beside the entry and swaps it in at the end (`commit`), so the good entry stays
  readable until then; identical bytes (the usual case: builds are deterministic) leave the entry
  untouched. Locks are taken in dependency order (own key, then the inputs' keys), so two builds
  cannot wait for each other.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile

from mrtool.errors import OutputError
from mrtool.fsutil import atomic_write_text, file_lock, file_mode
from mrtool.pipeline.hashing import sha256_file

MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1

#: The Cache Directory Tagging Specification's file and the signature its first line must hold.
TAG_NAME = "CACHEDIR.TAG"
TAG_SIGNATURE = "Signature: 8a477f597d28d172789f06886806bc55"
TAG_TEXT = (f"{TAG_SIGNATURE}\n# This file is a cache directory tag created by mrtool (mrtool build's cache).\n"
            "# For information about cache directory tags, see https://bford.info/cachedir/\n")
#: What a cache folder holds (the layout above): a folder holding nothing else is a cache made
#: before the tag, and gets the tag.
OWN_ENTRIES = frozenset({"objects", "tmp", "locks", "state", "filehashes.json", "filehashes.json.lock",
                         TAG_NAME})


def _make_dir(path: str) -> None:
    """`os.makedirs(path)`, first removing a file (or a dangling link) that sits where this folder
    of mrtool's own cache belongs: a cache damaged by hand is repaired, not refused (issue 13)."""
    if os.path.lexists(path) and not os.path.isdir(path):
        os.unlink(path)
    os.makedirs(path, exist_ok=True)


def _own_temp(name: str) -> bool:
    """A temporary file of `atomic_write_text` for one of the cache's own files."""
    return name.endswith(".tmp") and any(name.startswith(f".{own}.") for own in OWN_ENTRIES)


def _clear_folder_at(path: str) -> None:
    """A folder where one of the cache's own files belongs (a lock, a state file) goes away."""
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path)


def _pid_alive(pid: int) -> bool:
    from mrtool.io import pid_alive

    return pid_alive(pid)


class Cache:
    def __init__(self, root: str):
        self.root = os.path.abspath(root)
        self.objects = os.path.join(self.root, "objects")
        self.tmp = os.path.join(self.root, "tmp")
        self.locks = os.path.join(self.root, "locks")
        self.state_dir = os.path.join(self.root, "state")

    def is_own(self) -> bool:
        """Whether the cache folder is mrtool's to work in (module docstring): absent, empty,
        tagged by mrtool, or holding only a cache's own entries (a cache made before the tag)."""
        if not os.path.lexists(self.root):
            return True
        if not os.path.isdir(self.root):
            return False
        tag = os.path.join(self.root, TAG_NAME)
        if os.path.isfile(tag):   # a regular file only: a pipe named so would block the read
            try:
                with open(tag, encoding="utf-8", errors="replace") as f:
                    head = f.read(4096)
                if head.startswith(TAG_SIGNATURE) and "mrtool" in head:
                    return True
            except OSError:
                pass
        try:
            names = os.listdir(self.root)
        except OSError:
            return False
        if not names:
            return True
        # a cache made before the tag: its objects folder, nothing but its own entries (folders
        # where the layout has folders), and the temporary files of our own atomic writes
        # (".filehashes.json.x1y2.tmp"), which a concurrent first build may hold for a moment
        folders = ("objects", "tmp", "locks", "state")
        return (os.path.isdir(self.objects)
                and all(n in OWN_ENTRIES or _own_temp(n) for n in names)
                and all(os.path.isdir(os.path.join(self.root, n)) for n in names if n in folders))

    def check_own(self) -> None:
        """OutputError unless the folder is mrtool's (`is_own`); the message says why it matters."""
        if os.path.lexists(self.root) and not os.path.isdir(self.root):
            raise OutputError(f"cache folder {self.root}: it is a file, not a folder; move it away, "
                              f"or choose another cache with --cache DIR or [build] cache")
        if not self.is_own():
            raise OutputError(f"cache folder {self.root} holds other files and is not an mrtool cache (no {TAG_NAME} "
                              f"from mrtool): a build removes stale and damaged things in its cache folder, so it uses "
                              f"only a new or empty folder, or one of its own; choose another with --cache DIR or "
                              f"[build] cache")

    def ensure(self) -> None:
        """Create the cache's folders, repairing what can be repaired (a file where one of its
        subfolders belongs is removed), in a folder that is mrtool's only (`check_own`; the tag is
        written on first use). The error names the path that is in the way."""
        self.check_own()
        for d in (self.root, self.objects, self.tmp, self.locks, self.state_dir):
            try:
                _make_dir(d)
            except OSError as exc:
                bad = exc.filename or d
                raise OutputError(f"cache folder {self.root}: cannot create {bad} "
                                  f"({exc.strerror}); choose another cache with --cache DIR or "
                                  f"[build] cache") from None
        tag = os.path.join(self.root, TAG_NAME)
        if not os.path.isfile(tag):
            try:
                _clear_folder_at(tag)
                atomic_write_text(tag, TAG_TEXT)
            except OSError as exc:
                raise OutputError(f"cache folder {self.root}: cannot write {tag} ({exc.strerror})") from None

    # -- entries -------------------------------------------------------------------------------

    def entry(self, key: str) -> str:
        return os.path.join(self.objects, key[:2], key)

    def file(self, key: str, name: str) -> str:
        return os.path.join(self.entry(key), name)

    def manifest(self, key: str) -> dict | None:
        try:
            with open(os.path.join(self.entry(key), MANIFEST), encoding="utf-8") as f:
                data = json.load(f)
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("key") != key or not isinstance(
                data.get("files"), dict):
            return None
        return data

    def exists(self, key: str) -> bool:
        return os.path.isdir(self.entry(key))

    def verify(self, key: str, names=None) -> tuple[bool, str]:
        """(True, "") if the entry is whole; else (False, why). Checks sizes, then SHA-256."""
        if not self.exists(key):
            return False, "not in the cache"
        man = self.manifest(key)
        if man is None:
            return False, "cache entry has no valid manifest"
        files = man["files"]
        for name in names or ():
            if name not in files:
                return False, f"cache entry lacks {name}"
        for name, rec in files.items():
            path = self.file(key, name)
            try:
                size = os.path.getsize(path)
            except OSError:
                return False, f"cache entry lacks {name}"
            if size != rec.get("size"):
                return False, f"cache entry {name} is {size} bytes, expected {rec.get('size')}"
        for name, rec in files.items():
            if sha256_file(self.file(key, name)) != rec.get("sha256"):
                return False, f"cache entry {name} does not match its recorded hash"
        return True, ""

    def file_hash(self, key: str, name: str) -> str | None:
        man = self.manifest(key)
        if man is None or name not in man["files"]:
            return None
        return man["files"][name].get("sha256")

    def new_temp(self, key: str) -> str:
        _make_dir(self.tmp)
        return tempfile.mkdtemp(prefix=f"{key[:16]}.{os.getpid()}.", dir=self.tmp)

    def commit(self, key: str, tmpdir: str, names, extra: dict | None = None) -> dict:
        """Hash the outputs in `tmpdir`, write the manifest, rename the folder into place."""
        files = {}
        for name in names:
            path = os.path.join(tmpdir, name)
            if not os.path.isfile(path):
                raise OutputError(f"product step did not write its output {name}")
            files[name] = {"size": os.path.getsize(path), "sha256": sha256_file(path)}
        man = {"format": MANIFEST_FORMAT, "key": key, "files": files, **(extra or {})}
        with open(os.path.join(tmpdir, MANIFEST), "w", encoding="utf-8") as f:
            json.dump(man, f, sort_keys=True, indent=1)
        for name in os.listdir(tmpdir):
            os.chmod(os.path.join(tmpdir, name), file_mode())
        os.chmod(tmpdir, 0o777 & ~_umask())
        dest = self.entry(key)
        _make_dir(os.path.dirname(dest))
        if os.path.lexists(dest) and not os.path.isdir(dest):
            os.unlink(dest)             # a file where the entry belongs: damage, not an entry
        try:
            os.rename(tmpdir, dest)     # the commit point
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
            old = self.manifest(key)
            if old is not None and old.get("files") == files:
                # the entry holds these very bytes (a forced rebuild, or another build first)
                shutil.rmtree(tmpdir, ignore_errors=True)
                return old
            # a forced rebuild made other bytes: swap the entries. The caller holds the key's
            # lock exclusively, so no reader is inside the entry; the old one goes to the trash.
            trash = tempfile.mkdtemp(prefix=f"trash-{key[:16]}.{os.getpid()}.", dir=self.tmp)
            os.rename(dest, os.path.join(trash, "entry"))
            os.rename(tmpdir, dest)
            shutil.rmtree(trash, ignore_errors=True)
        return man

    def remove(self, key: str) -> None:
        """Take a (corrupt) entry away atomically, then delete it."""
        dest = self.entry(key)
        if not os.path.exists(dest):
            return
        trash = tempfile.mkdtemp(prefix=f"trash-{key[:16]}.{os.getpid()}.", dir=self.tmp)
        os.rename(dest, os.path.join(trash, "entry"))
        shutil.rmtree(trash, ignore_errors=True)

    @contextlib.contextmanager
    def lock(self, key: str, shared: bool = False):
        """The key's lock: exclusive for its builder, `shared` for its readers."""
        _make_dir(self.locks)
        path = os.path.join(self.locks, f"{key}.lock")
        _clear_folder_at(path)
        with file_lock(path, shared=shared):
            yield

    @contextlib.contextmanager
    def reading(self, keys):
        """Hold the shared locks of the entries `keys` (sorted: a fixed order) for the block."""
        with contextlib.ExitStack() as stack:
            for key in sorted(set(keys)):
                stack.enter_context(self.lock(key, shared=True))
            yield

    def key_of_file(self, path: str) -> str | None:
        """The entry key when `path` is a file inside an entry of this cache, else None."""
        rel = os.path.relpath(os.path.abspath(path), self.objects)
        parts = rel.split(os.sep)
        if len(parts) == 3 and parts[0] != ".." and parts[1].startswith(parts[0]):
            return parts[1]
        return None

    def clean_stale(self) -> int:
        """Remove temporary folders left by builds that were killed (their process is gone).

        Names are `<key16>.<pid>.<random>` (entries being built) or `trash-<key16>.<pid>.<random>`;
        a folder of a live process (another build running now) is left alone.
        """
        removed = 0
        try:
            names = os.listdir(self.tmp)
        except OSError:
            return 0
        for name in names:
            parts = name.removeprefix("trash-").split(".")
            if len(parts) < 3 or not parts[1].isdigit():
                continue
            pid = int(parts[1])
            if pid == os.getpid() or _pid_alive(pid):
                continue
            shutil.rmtree(os.path.join(self.tmp, name), ignore_errors=True)
            removed += 1
        return removed

    # -- per-recipe state (what the last build made; used to explain a dry run) ----------------

    def state_path(self, recipe_path: str) -> str:
        import hashlib

        # the recipe's path as seen from the cache: a project copied or moved together with its
        # cache (the default, beside the recipe) keeps its state
        where = os.path.relpath(os.path.abspath(recipe_path), self.root)
        tag = hashlib.sha256(where.encode()).hexdigest()[:12]
        stem = os.path.splitext(os.path.basename(recipe_path))[0]
        return os.path.join(self.state_dir, f"{stem}-{tag}.json")

    def load_state(self, recipe_path: str) -> dict:
        try:
            with open(self.state_path(recipe_path), encoding="utf-8") as f:
                data = json.load(f)
        except (OSError, ValueError):
            return {"products": {}, "outputs": {}}
        if not isinstance(data, dict):
            return {"products": {}, "outputs": {}}
        data.setdefault("products", {})
        data.setdefault("outputs", {})
        return data

    def save_state(self, recipe_path: str, products: dict, outputs: dict) -> None:
        """Merge this build's records into the state file under a lock (concurrent builds)."""
        path = self.state_path(recipe_path)
        _make_dir(self.state_dir)
        _clear_folder_at(path + ".lock")
        with file_lock(path + ".lock"):
            _clear_folder_at(path)
            state = self.load_state(recipe_path)
            state["products"].update(products)
            state["outputs"].update(outputs)
            state["format"] = 1
            atomic_write_text(path, json.dumps(state, sort_keys=True, indent=1))


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask
