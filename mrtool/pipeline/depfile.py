"""Make depfiles (gcc style) so a Makefile can include what a build read.

    out/stone.png out/teapot.png: scene.toml textures/rock_h.png textures/rock_n.png
    scene.toml:
    textures/rock_h.png:
    ...

The empty rules for each prerequisite keep make going when an input is deleted or renamed (the
next build then reports the missing file itself), exactly like `gcc -MP`. Paths are written
relative to the current folder (where make runs);
spaces, '#' and '$' are escaped for make.
"""

from __future__ import annotations

import os

from mrtool.errors import OutputError


def make_escape(path: str) -> str:
    return path.replace("\\", "/").replace("$", "$$").replace("#", "\\#").replace(" ", "\\ ")


def _rel(path: str) -> str:
    try:
        return os.path.relpath(path)
    except ValueError:   # another drive (Windows)
        return path


def depfile_text(targets, deps) -> str:
    targets = [make_escape(_rel(t)) for t in dict.fromkeys(targets)]
    deps = [make_escape(_rel(d)) for d in dict.fromkeys(deps)]
    lines = [" ".join(targets) + ":" + "".join(f" \\\n  {d}" for d in deps), ""]
    lines += [f"{d}:" for d in deps]
    return "\n".join(lines) + "\n"


def write_depfile(path: str, targets, deps) -> None:
    from mrtool.fsutil import atomic_write_text

    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)   # like the outputs' folders (out/NAME.d beside them)
        atomic_write_text(path, depfile_text(targets, deps))
    except OSError as exc:
        raise OutputError(f"--depfile {path}: cannot write it ({exc.strerror})") from None
