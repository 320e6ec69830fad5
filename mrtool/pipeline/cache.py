"""The content-addressed cache of built products.

Layout (under the cache folder, `.mrtool-cache/` beside the recipe by default)::

    objects/ab/<key>/<output files> + manifest.json   one entry per product key
    tmp/<key16>.<pid>.<random>/                        entries being built
    locks/<key>.lock                                   one builder per key at a time
    state/<recipe>-<hash>.json                         what the last build of a recipe made (dry-run)
    filehashes.json                                    stat cache of input hashes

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
from mrtool.pipeline.hashing import sha256_file

MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1


def atomic_write_text(path: str, text: str) -> None:
    """Write a small text file by temp + rename in its folder (0644 under the usual umask)."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, _file_mode())   # mkstemp makes 0600 files, kept after the rename
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_copy(src: str, dst: str) -> None:
    """Copy `src` to `dst` by temp + rename beside `dst`: `dst` is the old file or the new one."""
    folder = os.path.dirname(os.path.abspath(dst))
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(dst)}.", suffix=".mrtool-tmp",
                                   dir=folder)
    except OSError as exc:
        raise OutputError(f"output {dst}: cannot write in {folder} ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as out, open(src, "rb") as inp:
            shutil.copyfileobj(inp, out, 1 << 20)
        os.chmod(tmp, _file_mode())
        os.replace(tmp, dst)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise OutputError(f"output {dst}: cannot write it ({exc.strerror})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def file_lock(path: str, shared: bool = False):
    """An advisory lock (flock) held for the `with` block; released if we die. Exclusive, or
    `shared` (any number of shared holders, no exclusive one)."""
    try:
        import fcntl
    except ImportError:   # pragma: no cover - not Unix: atomic renames still keep entries whole
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)       # closing releases the lock


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Cache:
    def __init__(self, root: str):
        self.root = os.path.abspath(root)
        self.objects = os.path.join(self.root, "objects")
        self.tmp = os.path.join(self.root, "tmp")
        self.locks = os.path.join(self.root, "locks")
        self.state_dir = os.path.join(self.root, "state")

    def ensure(self) -> None:
        try:
            for d in (self.objects, self.tmp, self.locks, self.state_dir):
                os.makedirs(d, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cache folder {self.root}: cannot create it ({exc.strerror}); "
                              f"choose another with --cache DIR or [build] cache") from None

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
        os.makedirs(self.tmp, exist_ok=True)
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
            os.chmod(os.path.join(tmpdir, name), _file_mode())
        os.chmod(tmpdir, 0o777 & ~_umask())
        dest = self.entry(key)
        os.makedirs(os.path.dirname(dest), exist_ok=True)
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
        os.makedirs(self.locks, exist_ok=True)
        with file_lock(os.path.join(self.locks, f"{key}.lock"), shared=shared):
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
        os.makedirs(self.state_dir, exist_ok=True)
        with file_lock(path + ".lock"):
            state = self.load_state(recipe_path)
            state["products"].update(products)
            state["outputs"].update(outputs)
            state["format"] = 1
            atomic_write_text(path, json.dumps(state, sort_keys=True, indent=1))


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask
