"""The command line's and the recipe reader's choice lists are their owners' lists.

Where the owner imports nothing heavy the CLI imports the list (mrtool.io.BITS, mrtool.combine's
modes, mrtool.derive.PRESETS); where the module that uses it imports numpy (mrtool.synth,
mrtool.ao, mrtool.preview.meshes), the list lives in mrtool.choices, which imports nothing, and
every user takes it from there (``mrtool --help`` and a no-op build load no numpy). This test keeps
each one list: the same object, not an equal copy.
"""

from __future__ import annotations

import click

from mrtool import ao, combine, derive, io, maps, synth
from mrtool.cli import app
from mrtool.cli import options as O
from mrtool.pipeline import recipe
from mrtool.preview import meshes
from mrtool.tasks import derive as derive_task


def _choices(command: str, param: str) -> tuple:
    cmd = app.cli.commands[command]
    (p,) = [p for p in cmd.params if p.name == param]
    assert isinstance(p.type, click.Choice)
    return tuple(p.type.choices)


def test_each_list_is_one_object_for_all_its_users():
    from mrtool import choices
    from mrtool.cli import preview as cli_preview
    from mrtool.preview import sweep

    assert O.SYNTH_KINDS is synth.KINDS is recipe.SYNTH_KINDS is choices.SYNTH_KINDS
    assert O.GREEN_CHOICES is maps.CONVENTIONS is recipe.GREEN is io.NORMAL_CONVENTIONS
    assert O.AO_DIRECTIONS == ao.DEFAULT_DIRECTIONS == recipe.DEFAULT_AO_DIRECTIONS == choices.AO_DIRECTIONS
    assert (recipe.MIN_AO_DIRECTIONS, recipe.MAX_AO_DIRECTIONS) == (ao.MIN_DIRECTIONS, ao.MAX_DIRECTIONS)
    assert O.HORIZON_MODES is ao.HORIZON_MODES is choices.HORIZON_MODES
    assert cli_preview.SWEEP_NAMES == tuple(sweep.SWEEPABLE) and sweep.SWEEPABLE is choices.SWEEPABLE
    assert recipe.MESH_NAMES is meshes.BUILTIN_MESHES is choices.BUILTIN_MESHES
    assert recipe.RELIEF_CHANNEL_COUNT == len(maps.RELIEF_CHANNELS)
    assert recipe.BITS is io.BITS and recipe.DETAIL_BANDS is derive.BANDS
    assert recipe.NORMAL_MODES is combine.NORMAL_MODES and recipe.AO_MODES == combine.AO_MODES + ("none",)


def test_choices_imports_nothing():
    import ast
    import inspect

    from mrtool import choices

    tree = ast.parse(inspect.getsource(choices))
    imports = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert [ast.unparse(n) for n in imports] == ["from __future__ import annotations"]


def test_every_command_offers_the_owners_choices():
    import mrtool.cli  # noqa: F401  (attaches every command)

    assert _choices("synth", "kind") == synth.KINDS
    assert _choices("derive", "preset") == tuple(derive.PRESETS)
    assert _choices("combine", "ao") == combine.AO_MODES
    assert _choices("combine", "normals") == combine.NORMAL_MODES
    assert _choices("bake-ao", "horizon_azimuths") == ao.HORIZON_MODES
    (directions,) = [p for p in app.cli.commands["bake-ao"].params if p.name == "directions"]
    assert directions.default == ao.DEFAULT_DIRECTIONS
    assert _choices("make-tileable", "kind") == derive_task.TILEABLE_KINDS
    for command in ("pack", "unpack", "normals", "integrate", "derive"):
        assert _choices(command, "green") == maps.CONVENTIONS, command
    for command in ("synth", "bake-ao", "pack", "combine", "unpack", "derive", "normals", "integrate",
                    "make-tileable"):
        assert _choices(command, "bits") == io.BITS, command
