"""The command line's choice lists are their owners' lists.

Where the owner imports nothing heavy the CLI imports the list (mrtool.io.BITS, mrtool.combine's
modes, mrtool.derive.PRESETS); where it imports numpy (mrtool.synth, mrtool.maps) the CLI keeps a
copy, since ``mrtool --help`` must stay instant, and this test keeps the copy honest.
"""

from __future__ import annotations

import click

from mrtool import combine, derive, io, maps, synth
from mrtool.cli import app
from mrtool.cli import options as O


def _choices(command: str, param: str) -> tuple:
    cmd = app.cli.commands[command]
    (p,) = [p for p in cmd.params if p.name == param]
    assert isinstance(p.type, click.Choice)
    return tuple(p.type.choices)


def test_copies_match_their_owners():
    assert O.SYNTH_KINDS == synth.KINDS
    assert O.GREEN_CHOICES == maps.CONVENTIONS


def test_every_command_offers_the_owners_choices():
    import mrtool.cli  # noqa: F401  (attaches every command)

    assert _choices("synth", "kind") == synth.KINDS
    assert _choices("derive", "preset") == tuple(derive.PRESETS)
    assert _choices("combine", "ao") == combine.AO_MODES
    assert _choices("combine", "normals") == combine.NORMAL_MODES
    for command in ("pack", "unpack", "normals", "integrate", "derive"):
        assert _choices(command, "green") == maps.CONVENTIONS, command
    for command in ("synth", "bake-ao", "pack", "combine", "unpack", "derive", "normals", "integrate"):
        assert _choices(command, "bits") == io.BITS, command
