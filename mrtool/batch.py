"""Several maps in one process: output patterns and the collision check (issue 14).

Every per-map command takes several inputs, like texconv and oiiotool: ``mrtool bake-ao *.png -o
'{stem}_ao.png' --depth-scale 0.05`` pays the start-up once for the whole folder. :func:`plan` turns
the inputs and the command's output options into one output path per input and option, and
refuses, before anything is read, a plan in which two outputs are the same file or an output is
an input of the batch, its own or another (it would be overwritten before it is read).

Placeholders in an output option, from each input's path:

* ``{stem}``: the file name without its extension (``maps/rock.png`` -> ``rock``);
* ``{name}``: the file name (``rock.png``);
* ``{dir}``: the folder as given (``maps``; ``.`` for a bare file name).

``out_dir``: relative outputs go into this folder; the command's main output defaults to
``{name}`` there. With one input an output without placeholders is a plain file name, as before.
"""

from __future__ import annotations

import os
import re

from mrtool.errors import UsageError

PLACEHOLDERS = ("stem", "name", "dir")
_FIELD = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")
#: A brace that starts a placeholder's name and is never closed ('{stem.png': no '}' before the
#: next '{' or the end): a typo, refused. 'x{draft-1}.png' is a name, and written as one.
_UNCLOSED = re.compile(r"\{[A-Za-z_][^{}]*(?:\{|$)")


def fields(path: str) -> dict:
    """The placeholder values of one input path."""
    name = os.path.basename(path)
    return {"stem": os.path.splitext(name)[0], "name": name, "dir": os.path.dirname(path) or "."}


def expand(pattern: str, path: str, option: str = "-o") -> str:
    """``pattern`` with the placeholders filled in from ``path``; UsageError for an unknown one."""
    values = fields(path)

    def sub(m):
        key = m.group(1)
        if key not in values:
            raise UsageError(f"{option} {pattern!r}: unknown placeholder {{{key}}} "
                             f"(use {', '.join('{' + k + '}' for k in PLACEHOLDERS)})")
        return values[key]

    return _FIELD.sub(sub, pattern)


def has_placeholder(pattern: str) -> bool:
    return any(m.group(1) in PLACEHOLDERS for m in _FIELD.finditer(pattern))


def _key(path: str) -> str:
    return os.path.normcase(os.path.realpath(os.path.abspath(path)))


def plan(inputs, outputs: dict, out_dir: str | None = None, *, main: str | None = None,
         example: str = "{stem}_out.png", also_read=(), files_of=None) -> list[tuple[str, dict]]:
    """[(input, {option: output path or None})] for each input, in order.

    ``outputs``: {option name as the user types it ("-o", "--depth"): its value, a file name or a
    pattern, or None}. ``main``: the option every input must get (``-o``); with ``out_dir`` and no
    value it defaults to ``{name}``. ``example``: a pattern for the error message. Raises
    UsageError (exit 2) naming the options and files when: no input; the main output is missing;
    several inputs share an output without a placeholder; two outputs are one file; an output is
    another input of the batch. ``files_of``: {option: function of its path giving the files it
    writes} for an option that writes several (a PNG horizon map: NAME_0, NAME_1), so that each
    of them is checked.
    """
    inputs = [str(p) for p in inputs]
    if not inputs:
        raise UsageError("no input files given")
    outputs = dict(outputs)
    if main is not None and not outputs.get(main):
        if out_dir is None:
            raise UsageError(f"give {main} FILE (or, for several inputs, a pattern such as {main} "
                             f"'{example}', or --out-dir DIR)")
        outputs[main] = "{name}"
    for option, value in outputs.items():
        for m in _FIELD.finditer(value or ""):
            if m.group(1) not in PLACEHOLDERS:
                expand(value, inputs[0], option)  # raises, naming the placeholder
        if value and _UNCLOSED.search(value):   # '{stem.png' wrote a file of that name
            raise UsageError(f"{option} {value!r}: a '{{' with no '}}' after it opens no placeholder: use "
                             f"{', '.join('{' + k + '}' for k in PLACEHOLDERS)}")
    many = len(inputs) > 1
    if many:
        for option, value in outputs.items():
            if value and not has_placeholder(value) and out_dir is None:
                raise UsageError(f"{len(inputs)} inputs would all write {option} {value}: use a pattern "
                                 f"such as '{example}' ({', '.join('{' + k + '}' for k in PLACEHOLDERS)}) "
                                 "or --out-dir DIR")
    result = []
    for src in inputs:
        outs = {}
        for option, value in outputs.items():
            if not value:
                outs[option] = None
                continue
            path = expand(value, src, option) if (many or has_placeholder(value) or "{" in value) else value
            if out_dir is not None and not os.path.isabs(path):
                path = os.path.join(out_dir, path)
            outs[option] = path
        result.append((src, outs))
    _check_collisions(result, also_read, files_of or {})
    return result


def _check_collisions(result, also_read=(), files_of=None) -> None:
    if len(result) == 1:
        return  # one input: each command's own checks (outputs distinct, inputs kept) apply as before
    inputs = {_key(src): src for src, _ in result}
    for extra in also_read:
        if extra:
            inputs.setdefault(_key(str(extra)), str(extra))
    seen: dict = {}
    for src, outs in result:
        for option, value in outs.items():
            if value is None:
                continue
            for path in (files_of or {}).get(option, lambda p: [p])(value):
                _check_one(seen, inputs, src, option, path)


def _check_one(seen, inputs, src, option, path) -> None:
    """One file of the batch: no other output writes it, and it is no input (its own or another)."""
    k = _key(path)
    if k in seen:
        other_src, other_option = seen[k]
        raise UsageError(f"{other_src} ({other_option}) and {src} ({option}) would both write {path}: "
                         "make the pattern tell them apart (e.g. add {dir} or {stem})")
    seen[k] = (src, option)
    if k in inputs:
        # its own input too: refused here, before any input's work, not when its turn comes
        which = "its own input" if inputs[k] == src else "another input of this run"
        raise UsageError(f"{option} for {src} would write {path}, which is {which}")
