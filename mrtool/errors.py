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


class MrtoolWarning(UserWarning):
    """Something the user should hear of that does not stop the work (an input's EXIF orientation
    that mrtool does not apply, say). Issued with :func:`warnings.warn`; the CLI prints each one
    once as ``mrtool: warning: ...`` on stderr."""


def few(items, shown: int = 3) -> str:
    """A list of files (or names) for a one-line message: "a.png, b.png, c.png and 9 more"."""
    items = [str(x) for x in items]
    return ", ".join(items[:shown]) + (f" and {len(items) - shown} more" if len(items) > shown else "")


def check_number(value, name: str, *, low=None, low_open: bool = False, high=None, hint: str = "",
                 error=UsageError) -> float:
    """``value`` as a float when it is a finite number (not a bool) >= ``low`` (> ``low`` when
    ``low_open``) and <= ``high`` (each bound optional); otherwise raises ``error`` reading "NAME
    VALUE: must be a finite number >= LOW[ and <= HIGH][ (HINT)]". The one rule every numeric
    option and parameter is checked by: NaN and inf never pass, and the message names the option
    (``--radius``) or parameter ("depth scale") and the value given."""
    import math

    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    ok = not isinstance(value, bool) and math.isfinite(v)
    ok = ok and (low is None or (v > low if low_open else v >= low)) and (high is None or v <= high)
    if not ok:
        need = []
        if low is not None:
            need.append(f"{'>' if low_open else '>='} {low:g}")
        if high is not None:
            need.append(f"<= {high:g}")
        raise error(f"{name} {value!r}: must be a finite number{' ' if need else ''}{' and '.join(need)}"
                    + (f" ({hint})" if hint else ""))
    return v


#: The depth scale a command or recipe uses when none is given or recorded (tile widths; the
#: conventions' typical values are 0.02 to 0.2; the paper's reliefs are of this order).
DEFAULT_DEPTH_SCALE = 0.05
#: Largest depth scale accepted (tile widths): far beyond any relief (typical 0.02 to 0.2), and
#: small enough that slopes times resolution (up to 16384 texels) never overflow float32.
MAX_DEPTH_SCALE = 1e6


def check_depth_scale(value, name: str = "depth scale", *, error=UsageError) -> float:
    """The one depth-scale rule: a finite number with 0 < S <= ``MAX_DEPTH_SCALE``, in tile widths.

    Every command and library function that takes or records a depth scale applies it, and so does
    reading one from a file's metadata (mrtool.io): 0 would be a relief with no depth (its normals
    flat, its AO 1, nothing to rescale or render), so it is refused like a negative one. Returns
    the value as a float; otherwise raises ``error`` (a UsageError unless the value came from a
    file) saying "NAME VALUE: ...". Library functions name the value ("depth scale"); the task
    layer passes the option it came from ("--depth-scale"). Here, not in mrtool.maps, so that the
    recipe reader and the file reader, which import no numpy, apply the same rule.
    """
    return check_number(value, name, low=0.0, low_open=True, high=MAX_DEPTH_SCALE, error=error,
                        hint="the physical depth of d = 1 in tile widths, typically 0.02 to 0.2")


#: Largest side (pixels or texels) of the images synth and preview make and of a recipe's sizes.
#: A float32 RGBA map this size is 4 GiB; mrtool.io reads images up to this squared by default
#: (``DEFAULT_MAX_PIXELS``), so what they make another command can read (combine may make larger,
#: ``mrtool.combine.MAX_SIDE``, which reading back takes ``--max-pixels``).
MAX_IMAGE_SIDE = 16384


def parse_size(value, name: str = "--size", *, max_side: int = MAX_IMAGE_SIDE) -> tuple[int, int]:
    """(width, height) in pixels from "WxH", "N" (N x N, as a recipe's integer size), an int N or a
    (W, H) pair; each side a whole number from 1 to ``max_side``. UsageError naming ``name`` and
    the value otherwise. The one reading of a --size that the commands share."""
    import numbers

    if isinstance(value, bool):
        parts = None
    elif isinstance(value, numbers.Integral):
        parts = [value, value]
    elif isinstance(value, str):
        parts = value.strip().lower().split("x")
        parts = parts * 2 if len(parts) == 1 else parts
    else:
        try:
            parts = list(value)
        except TypeError:
            parts = None
    try:
        if parts is None or len(parts) != 2 or any(isinstance(p, (bool, float)) for p in parts):
            raise ValueError
        w, h = (int(p) for p in parts)
    except (TypeError, ValueError):
        raise UsageError(f"{name} {value!r}: expected WxH in pixels (for instance 512x512), or N for N x N") from None
    if not (1 <= w <= max_side and 1 <= h <= max_side):
        raise UsageError(f"{name} {value!r}: each side must be 1 to {max_side} pixels")
    return w, h
