"""mrtool's exception hierarchy.

Library functions raise these; ``mrtool.cli`` turns them into one line on
stderr (``mrtool: error: ...``) and the exit code carried by the class.
Messages name the file, option or value and say what would be accepted.
"""


class MrtoolError(Exception):
    """Base class. Failed work: exit code 1."""

    exit_code = 1


class UsageError(MrtoolError):
    """A bad option or parameter value (negative depth scale, unknown mode...): exit 2."""

    exit_code = 2


class InputError(MrtoolError):
    """An input file is missing, unreadable, of the wrong kind, or holds bad values: exit 1."""


class OutputError(MrtoolError):
    """An output cannot be written (folder missing or read-only, format cannot hold the data): exit 1."""
