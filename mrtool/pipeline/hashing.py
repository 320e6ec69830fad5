"""Content hashing: files (with a stat cache) and product keys.

A product's key is the SHA-256 of a canonical JSON document holding its kind (and the kind's
version), its parameters, the content hashes of the files it reads, the keys of the products it
reads and the mrtool version (issue 7: "each keyed by a hash of its inputs' contents, its parameters
and the mrtool version"). Keys are computed before anything is built, so a dry run can say what
would be built and why.

Hashing a 512x512 PNG costs about a millisecond, but a scene has many; the stat cache keeps a
no-op rebuild cheap: a file whose (size, mtime_ns, inode) has not changed since it was hashed is
not read again. A file modified within `RACY_NS` of being hashed could change again within the
file system's timestamp granularity without changing its stat, so such hashes are not trusted
(the "racy git" problem); they are simply recomputed next time.
"""

from __future__ import annotations

import hashlib
import json
import os
import time

from mrtool.errors import InputError

#: Read size for hashing.
CHUNK = 1 << 20
#: A hash is trusted from the stat cache only if the file was older than this when hashed.
RACY_NS = 2_000_000_000


def file_signature(st: os.stat_result) -> list:
    """What the stat cache compares: size, modification time, inode and change time. The change time
    cannot be set by hand: a same-size rewrite whose modification time was put back is still seen."""
    return [st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns]


def unchanged(path: str, signature, digest: str) -> bool:
    """Whether `path` still holds the content `digest` (its hash when `signature` was taken): the
    same signature, or else (a file system whose attributes lag, a touch) the same content."""
    try:
        if signature is not None and file_signature(os.stat(path)) == list(signature):
            return True
        return sha256_file(path) == digest
    except OSError:
        return False


def sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            block = f.read(CHUNK)
            if not block:
                break
            h.update(block)
    return h.hexdigest()


def canonical_json(value) -> str:
    """Deterministic JSON (sorted keys, no spaces); floats keep Python's shortest repr."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


def key_of(document: dict) -> str:
    return hashlib.sha256(canonical_json(document).encode()).hexdigest()


class FileHasher:
    """SHA-256 of files, memoised by stat in a JSON file (`store`, optional)."""

    def __init__(self, store: str | None = None):
        self.store = store
        self.entries: dict[str, list] = {}
        self.signatures: dict[str, list] = {}   # path -> the signature its last hash() was taken at
        self.dirty = False
        self.read_count = 0          # files actually read (tests and bench look at this)
        if store and os.path.exists(store):
            try:
                with open(store, encoding="utf-8") as f:
                    data = json.load(f)
                if isinstance(data, dict) and data.get("format") == 1:
                    self.entries = data.get("files", {})
            except (OSError, ValueError):
                self.entries = {}     # a damaged stat cache only costs rehashing

    def hash(self, path: str, *, what: str = "input") -> str:
        """Content hash of `path`; InputError naming the file if it cannot be read."""
        try:
            st = os.stat(path)
        except FileNotFoundError:
            raise InputError(f"{what} {path}: no such file") from None
        except OSError as exc:
            raise InputError(f"{what} {path}: cannot read it ({exc.strerror})") from None
        if os.path.isdir(path):
            raise InputError(f"{what} {path}: is a folder, not a file")
        if not os.path.isfile(path):
            raise InputError(f"{what} {path}: not a regular file (a device, pipe or socket)")
        sig = file_signature(st)
        self.signatures[path] = sig
        cached = self.entries.get(path)
        if cached and cached[:-1] == sig:   # (an entry of an older layout, without ctime, misses once)
            return cached[-1]
        try:
            digest = sha256_file(path)
        except OSError as exc:
            raise InputError(f"{what} {path}: cannot read it ({exc.strerror})") from None
        self.read_count += 1
        if time.time_ns() - st.st_mtime_ns > RACY_NS:
            self.entries[path] = sig + [digest]
            self.dirty = True
        elif path in self.entries:
            del self.entries[path]
            self.dirty = True
        return digest

    def remember(self, path: str, digest: str) -> None:
        """Record a hash we know (a file we just wrote); subject to the same racy rule."""
        try:
            st = os.stat(path)
        except OSError:
            return
        if time.time_ns() - st.st_mtime_ns > RACY_NS:
            self.entries[path] = file_signature(st) + [digest]
            self.dirty = True

    def save(self) -> None:
        """Merge with what another build may have saved meanwhile, then replace atomically."""
        if not self.store or not self.dirty:
            return
        from mrtool.fsutil import atomic_write_text, file_lock

        os.makedirs(os.path.dirname(self.store), exist_ok=True)
        with file_lock(self.store + ".lock"):
            merged = {}
            try:
                with open(self.store, encoding="utf-8") as f:
                    data = json.load(f)
                if isinstance(data, dict) and data.get("format") == 1:
                    merged = data.get("files", {})
            except (OSError, ValueError):
                merged = {}
            merged.update(self.entries)
            # forget files that no longer exist, so the store does not grow forever
            merged = {p: e for p, e in merged.items() if os.path.exists(p)}
            atomic_write_text(self.store, json.dumps({"format": 1, "files": merged},
                                                     sort_keys=True))
        self.dirty = False
