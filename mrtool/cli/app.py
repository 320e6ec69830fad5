"""The ``mrtool`` command group, its global options and the console-script entry point.

The command modules of this package (maps, ao, combine, preview, build, bench) attach their commands
to :data:`cli`; ``mrtool/cli/__init__.py`` imports them all before :func:`main` runs.
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import warnings

import click

from .. import __version__
from ..errors import MrtoolError, MrtoolWarning, UsageError
from .options import batch_note, progress_on_terminal, say, warn

_DEBUG = False

#: OpenBLAS's thread count (read once, when numpy or scipy loads their OpenBLAS).
OPENBLAS_THREADS_ENV = "OPENBLAS_NUM_THREADS"


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, "--version", prog_name="mrtool", message="%(prog)s %(version)s")
@click.option("--threads", type=click.IntRange(min=1), default=None, metavar="N",
              help="Threads to use (default: $MRTOOL_THREADS, else 1 under make -j, else all cores).")
@click.option("--max-pixels", "max_pixels", type=click.IntRange(min=1), default=None, metavar="N",
              help="Refuse input images of more than N pixels, before reading them (default: "
                   "$MRTOOL_MAX_PIXELS, else 16384 x 16384 = 268435456).")
@click.option("--debug", is_flag=True, help="Show Python tracebacks on errors.")
def cli(threads, max_pixels, debug):
    """Bake relief and meta-relief textures (Limberger, Schetinger and Oliveira 2015).

    Maps follow docs/conventions.md: depth 0 = top, 1 = deepest; OpenGL (Y+) normals unless
    --green directx; packed textures hold RG = normal XY, B = AO, A = depth.
    """
    global _DEBUG
    _DEBUG = debug
    # Before numpy loads: OpenBLAS starts one spinning thread per core at load time, 0.06 s of CPU
    # in every command that imports numpy (docs/architecture.md "Start-up"); mrtool's own work
    # does no BLAS-sized products, so one thread is enough. A value the user set is kept.
    os.environ.setdefault(OPENBLAS_THREADS_ENV, "1")
    from .. import threads as thread_rule

    try:
        thread_rule.configure(threads)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if max_pixels is not None:   # (io is light to import: numpy and OIIO load where used)
        from .. import io

        io.configure_max_pixels(max_pixels)


def _on_sigterm(signum, frame):
    # Unwind like Ctrl-C so that atomic writes remove their temporary files.
    raise SystemExit(128 + signum)


#: errno values of "the disk is full" and "over quota".
_DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)

#: The texts of the mrtool warnings this process has printed (each is printed once).
_WARNED: set[str] = set()


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """warnings.showwarning for the CLI: mrtool's own warnings as one line each, the same one once
    (a file read twice warns once); any other through Python's usual format."""
    if issubclass(category, MrtoolWarning):
        text = str(message)
        if text not in _WARNED:
            _WARNED.add(text)
            warn([text])
        return
    (file or sys.stderr).write(warnings.formatwarning(message, category, filename, lineno, line))


def main(argv=None) -> None:
    """Console-script entry point: run the group and turn errors into one line and an exit code."""
    if threading_main():
        signal.signal(signal.SIGTERM, _on_sigterm)
    warnings.showwarning = _show_warning
    warnings.simplefilter("always", MrtoolWarning)   # _show_warning dedupes by text, whatever the caller
    try:
        with progress_on_terminal():   # long bakes show how far they are, on a terminal only
            cli.main(args=argv, prog_name="mrtool", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.exceptions.NoArgsIsHelpError as exc:   # bare `mrtool`: the help as help, not one line
        click.echo(exc.format_message(), err=True)
        sys.exit(exc.exit_code)
    except click.ClickException as exc:  # usage errors (exit 2) and click's own failures
        say(f"mrtool: error: {_click_message(exc, sys.argv[1:] if argv is None else argv)}")
        sys.exit(exc.exit_code)
    except click.exceptions.Abort:
        say(f"mrtool: interrupted{batch_note()}")
        sys.exit(130)
    except MrtoolError as exc:
        if _DEBUG:   # the traceback, and the exit code a script sees without --debug (2 stays 2)
            import traceback

            traceback.print_exc()
        say(f"mrtool: error: {exc}{batch_note()}")
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        say(f"mrtool: interrupted{batch_note()}")
        sys.exit(130)
    except BrokenPipeError:
        # Output piped into `head` and closed: not an error worth a traceback.
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), sys.stdout.fileno())
        sys.exit(1)
    except MemoryError:
        from .. import io  # names the largest input read, not an option the command lacks

        say(f"mrtool: error: {io.memory_hint()}")
        sys.exit(1)
    except Exception as exc:  # a bug: still one line, with a way to see more
        if _DEBUG:
            raise
        if isinstance(exc, OSError) and exc.errno in _DISK_FULL_ERRNOS:
            # a full disk or quota where no writer turned it into mrtool's own error: not a bug
            where = f"{exc.filename}: " if exc.filename else ""
            say(f"mrtool: error: {where}{exc.strerror} (the disk is full or over quota){batch_note()}")
            sys.exit(1)
        say(f"mrtool: internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)")
        sys.exit(1)
    sys.exit(0)


def _click_message(exc: click.ClickException, argv=()) -> str:
    """click's usage error as mrtool's one line (issue 13): its message, then where help is.

    click would print four lines (`Usage: ...`, `Try ... for help.`, a blank, `Error: ...`)."""
    message = " ".join(exc.format_message().split()).rstrip(".")   # one line, whatever click wrapped
    ctx = getattr(exc, "ctx", None)
    if isinstance(exc, click.UsageError):
        path = ctx.command_path if ctx is not None else "mrtool"
        # an option that lacks its value fails while the group still parses (click's context is the
        # group's then): the help to see is the command's, the first command name on the line
        # (click gives some of those errors no context at all: then the group is mrtool's own)
        commands = getattr(ctx.command, "commands", None) if ctx is not None else cli.commands
        if commands and (ctx is None or ctx.parent is None):
            path = _help_path(exc, list(argv), commands, path)
        return f"{message}{_one_value_hint(message, ctx, list(argv))}{_dash_file_hint(exc, list(argv))}; " \
               f"see '{path} --help'"
    return message


def _help_path(exc, argv: list, commands, path: str) -> str:
    """The command whose help the error points at: the command named on the line when the option
    at fault comes after it, else mrtool's own (a global option, even misspelled: --thread)."""
    at = next((i for i, a in enumerate(argv) if a in commands), None)
    if at is None:
        return path
    param = getattr(exc, "param", None)
    option = getattr(exc, "option_name", None) or (param.opts[0] if getattr(param, "opts", None) else None)
    if option:
        where = next((i for i, a in enumerate(argv) if a == option or a.startswith(option + "=")
                      or (not option.startswith("--") and a.startswith(option))), None)
        if where is not None and where < at:
            return path
    return f"{path} {argv[at]}"


def _dash_file_hint(exc, argv: list) -> str:
    """For "No such option '-r'" where the word was a file named -rel.png: how to name such a
    file (./-rel.png, or after --); else ""."""
    import os

    name = getattr(exc, "option_name", None)
    if not isinstance(exc, click.NoSuchOption) or not name:
        return ""
    for word in argv:
        if word.startswith(name) and os.path.exists(word):
            return f" ({word} is a file: name it ./{word}, or put -- before the files)"
    return ""


def _one_value_hint(message: str, ctx, argv: list) -> str:
    """For "Got unexpected extra argument (512)" after `--size 512 512`: the option before it takes
    one value, and which (": --size takes one value, WxH"); else ""."""
    import re

    m = re.match(r"Got unexpected extra arguments? \((.*)\)$", message)
    if m is None or ctx is None or not m.group(1).split():
        return ""
    extra = m.group(1).split()[0]
    for i in range(2, len(argv)):
        if argv[i] != extra:
            continue
        for param in ctx.command.params:
            if (isinstance(param, click.Option) and argv[i - 2] in param.opts and not param.is_flag
                    and param.nargs == 1):
                what = f", {param.metavar}" if param.metavar else ""
                return f": {argv[i - 2]} takes one value{what}"
    return ""


def threading_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()
