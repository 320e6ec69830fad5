"""Make depfiles (gcc style) so a Makefile can include what a build read.

    out/stone.png out/teapot.png: scene.toml textures/rock_h.png textures/rock_n.png
    scene.toml:
    textures/rock_h.png:
    ...

The empty rules for each prerequisite keep make going when an input is deleted or renamed (the
next build then reports the missing file itself), exactly like `gcc -MP`. Paths are written
relative to the current folder (where make runs), escaped as GNU make reads them (checked with
GNU make 4.3, tests/hostile/test_depfile.py): a space, '#' and ':' get a backslash, '$' is
doubled, '%' gets a backslash in a rule's targets (there it would make a pattern rule) and stays
as it is among prerequisites, and backslashes right before an escaped character are doubled. A
name make cannot hold at all (a newline, a tab, a trailing backslash) is refused.
"""

from __future__ import annotations

import os

from mrtool.errors import OutputError, UsageError


def make_escape(path: str, target: bool = False) -> str:
    """`path` as GNU make reads it in a rule: among the targets (`target`) or the prerequisites."""
    if os.sep == "\\":   # Windows: make wants forward slashes
        path = path.replace("\\", "/")
    if any(c in path for c in "\n\r\t\0") or path.endswith("\\"):
        raise OutputError(f"depfile: make cannot name the file {path!r} (a newline, tab or trailing "
                          f"backslash in its name); rename it or build without --depfile")
    special = " #:%" if target else " #:"
    out = []
    backslashes = 0
    for ch in path:
        if ch == "\\":
            backslashes += 1
            continue
        if ch in special:
            out.append("\\" * (2 * backslashes + 1) + ch)
        else:
            out.append("\\" * backslashes + ("$$" if ch == "$" else ch))
        backslashes = 0
    return "".join(out)


def _rel(path: str) -> str:
    try:
        return os.path.relpath(path)
    except ValueError:   # another drive (Windows)
        return path


def depfile_text(rules) -> str:
    """The depfile of ``rules``, [(target, its deps)]: one rule each, so that make reruns only the
    outputs an input feeds; then an empty rule for every dep (``gcc -MP``)."""
    lines, every = [], {}
    for target, deps in rules:
        deps = list(dict.fromkeys(_rel(d) for d in deps))
        every.update(dict.fromkeys(deps))
        lines.append(make_escape(_rel(target), target=True) + ":"
                     + "".join(f" \\\n  {make_escape(d)}" for d in deps))
    lines.append("")
    lines += [f"{make_escape(d, target=True)}:" for d in every]   # each one a target here
    return "\n".join(lines) + "\n"


def write_depfile(path: str, rules) -> None:
    from mrtool.fsutil import atomic_write_text

    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)   # like the outputs' folders (out/NAME.d beside them)
        atomic_write_text(path, depfile_text(rules))
    except OSError as exc:
        raise OutputError(f"--depfile {path}: cannot write it ({exc.strerror})") from None


def looks_like_depfile(text: str) -> bool:
    """Whether `text` has the shape `depfile_text` writes (a rule's first line, indented
    prerequisites, empty rules): a file that does may be replaced by the next one."""
    if not text.strip():   # an empty file (touched by a Makefile before the first build)
        return True
    lines = text.split("\n")
    # its first rule always has prerequisites (the recipe at least), on the lines after it: a
    # Makefile's bare "all:" has the shape of the empty rules below and is not one
    if not lines[0].endswith(": \\") or lines[0].startswith(("\t", " ")) or len(lines) < 2 \
            or not lines[1].startswith("  "):
        return False
    return all(not ln or ln.startswith("  ") or ln.endswith(":") or ln.endswith(": \\") for ln in lines)


def check_depfile(path: str, *, protected: dict, force: bool = False) -> None:
    """Before any work: UsageError (the option's value) unless `path` may be written as the depfile. `protected`:
    {path: what it is ("the recipe", "the input sources.rock.height", "the output materials.m.out")};
    an existing file that is not a depfile is replaced only with `force`."""
    from mrtool.io import same_file

    for other, what in protected.items():
        if same_file(path, other):
            raise UsageError(f"--depfile {path}: that is {what}, which the depfile would overwrite; give the "
                              f"depfile its own name (e.g. out/scene.d)")
    if force or not os.path.isfile(path):
        return
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 20)
        ours = looks_like_depfile(head.decode("utf-8"))
    except (OSError, UnicodeDecodeError):
        ours = False
    if not ours:
        raise UsageError(f"--depfile {path}: exists and is not a make depfile; refusing to overwrite it (give "
                          f"the depfile its own name, e.g. out/scene.d, or pass --force to replace it)")
