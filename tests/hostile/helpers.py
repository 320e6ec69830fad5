"""Small recipes and files for the hostile tests (fast: 8x8 synthetic sources, no AO bake)."""

from __future__ import annotations

from pathlib import Path

TINY = """
[sources.s]
synth = "flat"
size = 8

[materials.m]
ao = "none"
{extra}
layers = [ {{ source = "s" }} ]
"""


def tiny_recipe(folder: Path, extra: str = "", build: str = "", name: str = "scene.toml") -> Path:
    """A one-material recipe (8x8 flat synth, no AO) in `folder`; `extra` goes into the material,
    `build` into a [build] table."""
    folder.mkdir(parents=True, exist_ok=True)
    text = (f"[build]\n{build}\n" if build else "") + TINY.format(extra=extra)
    path = folder / name
    path.write_text(text)
    return path
