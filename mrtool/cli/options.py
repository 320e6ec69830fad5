"""Options and output helpers shared by several command groups of ``mrtool.cli``."""

from __future__ import annotations

import contextlib
import math
import sys

import click

# The command modules' choice lists, from where nothing heavy is imported (mrtool.choices,
# mrtool.io): `mrtool --help` must not load numpy.
from ..choices import AO_DIRECTIONS, HORIZON_MODES, SYNTH_KINDS  # noqa: F401  (for the command modules)
from ..errors import DEFAULT_DEPTH_SCALE, UsageError, few
from ..io import BITS as BITS_CHOICES
from ..io import NORMAL_CONVENTIONS as GREEN_CHOICES


def bits_option(f):
    return click.option(
        "--bits", type=click.Choice(BITS_CHOICES), default=None,
        help="Pixel type of the output: 8 or 16 (PNG, TIFF), half (EXR), float (TIFF, EXR). "
             "Default: the input's, or the nearest the output format holds.",
    )(f)


def green_option(f):
    return click.option(
        "--green", type=click.Choice(GREEN_CHOICES), default="opengl", show_default=True,
        help="Normal map green channel: opengl = Y+ (Blender, Godot, Unity), directx = Y- (Unreal).",
    )(f)


#: What every -o says of formats (output_option, batch_output_options).
OUTPUT_HELP = "Output file; its extension chooses the format (.png .tif .exr; .jpg for 8-bit grey or RGB)."


def output_option(f):
    return click.option("-o", "--output", "output", required=True, metavar="FILE", help=OUTPUT_HELP)(f)


def extra_output_options(of: str, how: str):
    """--bent-normal FILE, --horizons FILE, --curvature FILE (issue 17): the maps of ``of`` (the
    relief they describe) a command also writes; ``how``: how the first two are baked."""
    def decorate(f):
        f = click.option("--curvature", default=None, metavar="FILE",
                         help=f"Also write the curvature mask of {of} (signed mean curvature, 0.5 = flat, "
                              "convex brighter).")(f)
        f = click.option("--horizons", default=None, metavar="FILE",
                         help=f"Also write the horizon map of {of}: sin(horizon elevation) at 8 azimuths (0, 45, "
                              "... 315 degrees from +s), as one EXR (channels named by azimuth in degrees: az000 ... az315) or two RGBA files "
                              f"FILE_0, FILE_1 (PNG, TIFF); {how}.")(f)
        f = click.option("--bent-normal", "bent_normal", default=None, metavar="FILE",
                         help=f"Also write the bent normal of {of} (mean unoccluded direction, cosine-weighted; "
                              f"RGB normal map); {how}.")(f)
        return f
    return decorate


def scheduler_option(f):
    """--scheduler ADDRESS (issue 8): run on a Dask cluster; MRTOOL_SCHEDULER is the default."""
    return click.option(
        "--scheduler", default=None, metavar="ADDRESS",
        help="Run on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT, HOST[:PORT] "
             "or a scheduler file; default: $MRTOOL_SCHEDULER; 'none': run here). Needs "
             "mrtool[farm]; see docs/farm.md.",
    )(f)


def given(name: str) -> bool:
    """Whether the running command's option ``name`` (its parameter name) was typed on the command
    line, not left at its default: an option that only makes sense beside another is refused alone."""
    return click.get_current_context().get_parameter_source(name) == click.core.ParameterSource.COMMANDLINE


def say(message: str) -> None:
    if _progress_lines:   # a message starts on a clean line; the progress line comes back at the next report
        _progress_lines[-1].close()
    click.echo(message, err=True)


#: The terminal progress lines now shown (progress_on_terminal), which say() wipes first.
_progress_lines: list = []


class TerminalProgress:
    """A ``mrtool.progress`` sink that keeps one line on a terminal: "AO sweeps 23/50 (46 %)",
    drawn over itself, and wiped when the command ends. Work that ends within ``DELAY_S`` shows
    nothing (most commands on small maps); the line is redrawn at most every ``EVERY_S``."""

    #: Seconds of work before the line first appears.
    DELAY_S = 0.5
    #: Shortest time between two redraws.
    EVERY_S = 0.1

    def __init__(self, stream, clock=None):
        import time

        self.stream = stream
        self.clock = clock or time.monotonic
        self.start = self.clock()
        self.drawn_at = None

    def __call__(self, label, done, total):
        now = self.clock()
        if now - self.start < self.DELAY_S:
            return
        if self.drawn_at is not None and now - self.drawn_at < self.EVERY_S and done < total:
            return
        self.drawn_at = now
        share = 100 * done // total if total else 100
        self.stream.write(f"\r{label} {done}/{total} ({share} %)\x1b[K")
        self.stream.flush()

    def close(self):
        if self.drawn_at is not None:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self.drawn_at = None


@contextlib.contextmanager
def progress_on_terminal(stream=None):
    """Inside the block, library progress reports show as one line on ``stream`` (stderr) when it
    is a terminal; otherwise (a pipe, a log file, a test) nothing is shown."""
    from .. import progress

    stream = stream or sys.stderr
    if not (hasattr(stream, "isatty") and stream.isatty()):
        yield
        return
    line = TerminalProgress(stream)
    _progress_lines.append(line)
    try:
        with progress.showing(line):
            yield
    finally:
        _progress_lines.remove(line)
        line.close()


def warn(messages) -> None:
    for m in messages:
        say(f"mrtool: warning: {m}")


def bits_word(bits: str) -> str:
    return f"{bits}-bit" if bits in ("8", "16") else bits


def depth_scale_option(required):
    # No default at all when required: click 8.3+ takes an explicit default=None for a value given,
    # and then never reports the option as missing (`normals` without it said "--depth-scale None").
    extra = {} if required else {"default": DEFAULT_DEPTH_SCALE, "show_default": True}
    return click.option(
        "--depth-scale", "depth_scale", type=float, required=required, metavar="S",
        help="Physical depth of depth 1 in tile widths (typically 0.02 to 0.2).", **extra)


def batch_output_options(example: str):
    """-o FILE|PATTERN and --out-dir DIR for a command that takes several inputs (mrtool.batch)."""

    def deco(f):
        f = click.option("--out-dir", "out_dir", default=None, metavar="DIR",
                         help="Write the outputs into DIR (made if missing); -o defaults to {name} there.")(f)
        return click.option(
            "-o", "--output", "output", default=None, metavar="FILE|PATTERN",
            help=f"{OUTPUT_HELP} For several inputs a pattern: {{stem}}, {{name}}, {{dir}} of each input "
                 f"(e.g. '{example}').")(f)

    return deco


def batch_plan(inputs, outputs: dict, out_dir, *, main=None, example="{stem}_out.png", also_read=(), check=None):
    """mrtool.batch.plan, and --out-dir made: [(input, {option: path})]. A PNG/TIFF --horizons map
    is checked as the two files it writes. ``check(input, outputs)``: a usage problem of one job
    that its input's header shows (a message, or None), asked of every job of a batch before the
    first is made."""
    import os

    from ..batch import plan

    files_of = {}
    if outputs.get("--horizons"):
        from ..io import horizon_files

        files_of["--horizons"] = horizon_files
    jobs = plan(inputs, outputs, out_dir, main=main, example=example, also_read=also_read, files_of=files_of)
    if check is not None and len(jobs) > 1:
        from ..errors import InputError, UsageError

        for src, outs in jobs:
            try:
                problem = check(src, outs)
            except InputError:   # an unreadable input fails in its turn (and -k goes past it)
                continue
            if problem:
                raise UsageError(problem)
    if out_dir is not None:
        from ..errors import OutputError

        if os.path.exists(out_dir) and not os.path.isdir(out_dir):
            raise OutputError(f"--out-dir {out_dir}: exists and is not a folder")
        try:
            os.makedirs(out_dir, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"--out-dir {out_dir}: cannot make the folder ({exc.strerror})") from None
    return _tracked(jobs)


def keep_going_option(inputs: str, aligned=()):
    """-k/--keep-going for a batch command (like make -k): an input that fails is named, the others
    are made, and the command exits 1 at the end with the failed ones. ``inputs``: the parameter
    holding the command's inputs; ``aligned``: parameters given once per input (pack's --normal and
    --ao), cut in step. Put it right above the function (under the click options).

    Without the flag the command runs as it always did. With it, the command runs on all inputs;
    when one fails (the batch's index says which), the error is printed and the command runs again
    on the inputs after it: every step before the loop (options, the batch plan) is checked again
    on fewer inputs, so a failure there, which no input causes, still ends the run at once."""
    import functools

    def deco(f):
        @functools.wraps(f)
        def run(*args, keep_going=False, **kw):
            if not keep_going:
                return f(*args, **kw)
            from ..errors import InputError, MrtoolError

            every = list(kw[inputs])
            failed, start = [], 0
            while start < len(every):
                sub = dict(kw, **{inputs: tuple(every[start:])})
                for name in aligned:
                    if kw.get(name):
                        sub[name] = tuple(kw[name][start:])
                try:
                    f(*args, **sub)
                    break
                except MrtoolError as exc:
                    i = _BATCH["index"]
                    _batch_over()
                    if i < 0:   # not an input's failure
                        raise
                    say(f"mrtool: error: {exc}")
                    failed.append(every[start + i])
                    start += i + 1
            if failed:
                raise InputError(f"{len(failed)} of {len(every)} inputs failed (--keep-going made the others): "
                                 f"{few(failed)}")

        return click.option("-k", "--keep-going", "keep_going", is_flag=True,
                            help="With several inputs: go on past one that fails, and exit 1 at the end naming "
                                 "the failed ones.")(run)

    return deco


#: The batch this process is working through: its inputs and the index of the one being made
#: (`batch_note` tells the user, when one fails or the run is interrupted, what was done and what
#: was not started).
_BATCH = {"inputs": [], "index": -1}


def _batch_over() -> None:
    _BATCH.update(inputs=[], index=-1)


def _tracked(jobs):
    _BATCH.update(inputs=[job[0] for job in jobs], index=-1)
    for i, job in enumerate(jobs):
        _BATCH["index"] = i
        yield job
    # every input done: what fails after the loop is not part of the batch. (Not in a `finally`:
    # a failure unwinding the loop closes this generator before the error is reported.)
    _batch_over()


def batch_note() -> str:
    """For an error or interruption in the middle of a batch of several inputs: which were done and
    which not started ("; batch of 3: done a.png; stopped at b.png; not started c.jpg"); else ""."""
    inputs, i = _BATCH["inputs"], _BATCH["index"]
    if len(inputs) < 2 or not 0 <= i < len(inputs):
        return ""

    parts = [f"done {few(inputs[:i])}"] if i else []
    parts.append(f"stopped at {inputs[i]}")
    if inputs[i + 1:]:
        parts.append(f"not started {few(inputs[i + 1:])}")
    return f"; batch of {len(inputs)}: " + "; ".join(parts)


def parse_vec3(text, option):
    if text is None:
        return None
    try:
        v = tuple(float(p) for p in str(text).split(","))
    except ValueError:
        v = ()
    if len(v) != 3:
        raise UsageError(f"{option} {text!r}: expected three numbers X,Y,Z, for instance 0,-2,1.5")
    if not all(math.isfinite(x) for x in v):
        raise UsageError(f"{option} {text!r}: every value must be finite (no nan or inf); expected "
                         f"three numbers X,Y,Z, for instance 0,-2,1.5")
    return v
