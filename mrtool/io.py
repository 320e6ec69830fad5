"""File formats: the one module that reads and writes images (and, later, meshes and recipes).

Everything else in mrtool works on float32 numpy arrays. This module turns files into arrays and back,
following ``docs/conventions.md``:

* pixels come back as float32, shape (H, W, C); 8- and 16-bit files are scaled to [0, 1], float files
  are returned as stored (no colour conversion ever: data maps are linear data, colour maps keep their
  sRGB encoding and the ``colorspace`` says so);
* alpha is unassociated on read and write (OpenImageIO would otherwise premultiply and silently destroy
  the depth stored in a packed texture's alpha channel);
* mrtool's metadata (``mrtool:kind``, ``mrtool:depth_scale``, ...) travels as PNG text chunks, EXR header
  attributes, and, because TIFF has no free-form tags, as a JSON object in the TIFF ImageDescription;
* writes are atomic (temporary file in the same folder, then a rename), deterministic (no timestamps)
  and never leave a half-written file behind, also on SIGINT and SIGTERM (see ``mrtool.cli``).

OpenImageIO reports most failures through return values and ``geterror()``, not exceptions: every call
here is checked.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import json
import math
import os
import signal
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from . import __version__
from .errors import (
    MAX_IMAGE_SIDE,
    InputError,
    MrtoolError,
    MrtoolWarning,
    OutputError,
    UsageError,
    check_depth_scale,
)

if TYPE_CHECKING:  # numpy is imported where it is used: `mrtool build` with nothing to do needs none
    import numpy as np

# ----------------------------------------------------------------------------------------------
# Names

#: Prefix of every metadata key mrtool writes.
META_PREFIX = "mrtool:"
#: Keys understood in ``Image.metadata`` / ``write_image(metadata=...)`` (without the prefix).
META_KEYS = ("kind", "depth_scale", "normal_convention", "version", "params")
#: Values of ``mrtool:kind`` (docs/conventions.md, Metadata) plus ``height`` for height maps we wrote,
#: and the extra outputs of bake-ao and curvature (issue 17, docs/ao.md).
KINDS = ("color", "depth", "height", "normal", "ao", "relief", "meta-relief", "aov", "bent-normal", "horizon",
         "curvature")
#: Values of ``mrtool:normal_convention``: Y+ (OpenGL) and Y- (DirectX) green (docs/conventions.md;
#: mrtool.maps.CONVENTIONS is this tuple).
NORMAL_CONVENTIONS = ("opengl", "directx")
#: Channel names of a packed relief texture, in order (docs/conventions.md, Packed relief textures;
#: mrtool.maps.RELIEF_CHANNELS is this tuple), and how messages describe the layout.
RELIEF_CHANNELS = ("R", "G", "B", "A")
RELIEF_WORDS = "a packed relief texture (RG normal XY, B AO, A depth)"

#: ``--bits`` values and the pixel type each one means.
BITS = ("8", "16", "half", "float")
_BITS_TO_TYPE = {"8": "uint8", "16": "uint16", "half": "half", "float": "float"}
_TYPE_TO_BITS = {v: k for k, v in _BITS_TO_TYPE.items()}

#: What each writable format can hold, and the extensions that select it.
_WRITERS = {
    ".png": ("png", ("8", "16")),
    ".tif": ("tiff", ("8", "16", "float")),
    ".tiff": ("tiff", ("8", "16", "float")),
    ".exr": ("openexr", ("half", "float")),
    ".jpg": ("jpeg", ("8",)),
    ".jpeg": ("jpeg", ("8",)),
}
#: The extensions of the formats mrtool writes (what a recipe's image paths may end in).
IMAGE_EXTENSIONS = tuple(_WRITERS)
#: When the pixel type is only implied by the input (no ``--bits``) and the output format cannot
#: hold it, the closest type it can hold without losing precision the input had.
_IMPLIED_FALLBACK = {
    "png": {"half": "16", "float": "16"},
    "tiff": {"half": "float"},
    "openexr": {"8": "half", "16": "float"},
    "jpeg": {"16": "8", "half": "8", "float": "8"},
}

#: Default channel names by channel count for formats without named channels.
_DEFAULT_CHANNELS = {1: ("Y",), 2: ("Y", "A"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}

#: TIFF keeps mrtool's metadata as JSON in ImageDescription, prefixed by this marker.
_TIFF_MARKER = "mrtool-metadata:"

#: zlib level for PNG. Measured on a smooth 2048x2048 16-bit RGBA relief: level 6 (the default)
#: 3.8 s CPU and 21.1 MB, level 1 1.4 s and 22.0 MB. Baking tools write big files often: take speed.
PNG_COMPRESSION_LEVEL = 1
#: PNG row filter: "up" alone (libpng's PNG_FILTER_UP, 0x20) instead of libpng's default of trying
#: all five per row. Measured at level 1 on 4096 x 4096 maps: 16-bit depth 1.11 -> 0.61 s (19.5 ->
#: 16.5 MiB), 16-bit AO 1.04 -> 0.57 s (19.3 -> 17.1 MiB), 8-bit normals 1.24 -> 0.55 s (12.1 ->
#: 12.3 MiB), 16-bit RGBA relief 4.41 -> 2.80 s (59.3 -> 58.3 MiB), a 16-bit RGBA horizon map 5.66 ->
#: 3.29 s (75 -> 76 MiB): half the time, the size within a few per cent either way.
PNG_FILTER = 0x20

#: Largest image (width x height) a command reads by default: 16384 x 16384, the largest that
#: synth and preview make (``MAX_IMAGE_SIDE``). Held as float32 that is 1 GiB per channel (4 GiB for a packed RGBA relief), and
#: a bake keeps several such arrays. Checked from the header, before any pixel is decoded.
DEFAULT_MAX_PIXELS = MAX_IMAGE_SIDE * MAX_IMAGE_SIDE
#: Environment variable (and `mrtool --max-pixels`) overriding it.
ENV_MAX_PIXELS = "MRTOOL_MAX_PIXELS"

#: What a viewer does with a file of each EXIF/TIFF orientation (the "Orientation" tag, 1 to 8)
#: before showing it. mrtool never does it: maps line up with the pixels as stored, which is also
#: what engines and texture tools read (docs/conventions.md, Images).
ORIENTATIONS = {
    1: "as stored",
    2: "mirrored left to right",
    3: "rotated 180 degrees",
    4: "mirrored top to bottom",
    5: "mirrored across its main diagonal (transposed)",
    6: "rotated 90 degrees clockwise",
    7: "mirrored across its other diagonal",
    8: "rotated 90 degrees counter-clockwise",
}

#: OpenImageIO's names for the two colour spaces mrtool cares about.
SRGB = "srgb_rec709_scene"
LINEAR = "lin_rec709_scene"
#: What a data map (normal, depth, AO, relief, horizons, curvature) is written as: plain numbers.
#: OpenImageIO's PNG writer adds sRGB, gAMA and cHRM chunks for every other name, "none given"
#: included, and a colour-managed importer then decodes a flat normal's 0.5 to 0.214; under this
#: name it writes no colour chunk (OpenImageIO reads such a PNG back as srgb_rec709_scene, its
#: default for any untagged PNG, which is why `mrtool info` shows no colour space for data maps).
DATA_COLORSPACE = "Raw"
#: Colour-space names (OpenImageIO's, lower-cased substrings) that mean linear light.
LINEAR_HINTS = ("lin_", "linear", "acescg", "aces2065")


def is_srgb_encoded(image) -> bool:
    """Whether a colour image's values are sRGB codes rather than linear light: what the file
    claims (its colour space), else by pixel type. Files without a colour-space tag read as ""
    (OpenImageIO reports none for them): 8/16-bit ones are then taken as sRGB (what cameras and
    paint programs write), half/float ones as linear (what renderers write). One rule for every
    reader of colour: derive's photo, the preview's and the page's albedo."""
    cs = (image.colorspace or "").lower()
    if cs:
        return not any(h in cs for h in LINEAR_HINTS)
    return image.pixel_type in ("uint8", "uint16")


# ----------------------------------------------------------------------------------------------
# The image record


@dataclass
class Image:
    """An image read from a file.

    ``pixels``: float32 (H, W, C), C >= 1; 8/16-bit data scaled to [0, 1]; float data as stored.
    ``channels``: one name per channel (``Y``; ``R G B``; ``R G B A``; EXR names as stored).
    ``pixel_type``: the file's ``uint8`` | ``uint16`` | ``half`` | ``float``.
    ``colorspace``: OpenImageIO's colour-space name, or "" when the file carries none.
    ``metadata``: mrtool's keys without the prefix (only those present): ``kind`` (str),
    ``depth_scale`` (float), ``normal_convention`` (str), ``version`` (str), ``params`` (dict).
    ``orientation``: the file's EXIF/TIFF orientation, 1 to 8 (1: as stored; :data:`ORIENTATIONS`).
    It is never applied: ``pixels`` are as stored (docs/conventions.md, Images).
    """

    pixels: np.ndarray
    channels: tuple[str, ...]
    pixel_type: str
    colorspace: str
    metadata: dict = field(default_factory=dict)
    path: str = ""
    orientation: int = 1

    @property
    def height(self) -> int:
        return int(self.pixels.shape[0])

    @property
    def width(self) -> int:
        return int(self.pixels.shape[1])

    @property
    def bits(self) -> str:
        """The ``--bits`` value that reproduces this file's pixel type."""
        return _TYPE_TO_BITS[self.pixel_type]

    def channel(self, name: str) -> np.ndarray:
        """One channel as an (H, W) float32 array; InputError naming the file and what it has."""
        if name not in self.channels:
            raise InputError(
                f"{self.path}: no channel {name!r}; it has {', '.join(self.channels)}"
            )
        return self.pixels[:, :, self.channels.index(name)]


# ----------------------------------------------------------------------------------------------
# Reading


@contextlib.contextmanager
def _captured_stderr():
    """Collect what C libraries (libpng, libjpeg) print on file descriptor 2 during a call.

    Their warnings would otherwise reach the user's terminal beside our own one-line error; we fold
    them into the message instead. Yields a list that receives the captured text.
    """
    captured: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all: nothing to capture
        yield captured
        return
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            captured.append(sink.read().decode("utf-8", "replace").strip())


def _oiio():
    import OpenImageIO as oiio

    from . import threads

    oiio.attribute("threads", threads.current())
    return oiio


def release_codec_threads() -> None:
    """Stop the image libraries' worker threads in this process (OIIO's pool down to the calling
    thread, OpenEXR's pool off), where they were started; the next read or write starts them again.

    Call it before forking workers: a forked child inherits the pools' bookkeeping but not their
    threads, and its first ``threads`` setting then waits forever to join threads that do not exist
    in it (``mrtool build -j 2`` hung so, at 0 % CPU, once the parent had read an image)."""
    import sys

    if "OpenImageIO" in sys.modules:
        sys.modules["OpenImageIO"].attribute("threads", 1)
    if "OpenEXR" in sys.modules:
        sys.modules["OpenEXR"].set_global_thread_count(0)


def _openexr():
    """The OpenEXR binding (the EXR writer), compressing on the command's threads like OIIO: its
    pool is off by default (0); a 4096 x 4096 8-channel float horizon map took 8.0 s to write,
    5.1 s on 2 threads, the same bytes."""
    import OpenEXR

    from . import threads

    OpenEXR.set_global_thread_count(threads.current())
    return OpenEXR


def _pixel_type(fmt) -> str:
    name = str(fmt)
    if name == "uint8" or name == "int8":
        return "uint8"
    if name in ("uint16", "int16"):
        return "uint16"
    if name == "half":
        return "half"
    return "float"


def _parse_metadata(attribs: dict, path: str) -> dict:
    """mrtool's metadata from a file's attributes, typed; bad values are an InputError."""
    raw = {}
    desc = attribs.get("ImageDescription")
    if isinstance(desc, str) and desc.startswith(_TIFF_MARKER):
        try:
            raw.update(json.loads(desc[len(_TIFF_MARKER):]))
        except ValueError as exc:
            raise InputError(f"{path}: unreadable mrtool metadata in ImageDescription ({exc})") from None
    for key, value in attribs.items():
        if key.startswith(META_PREFIX):
            raw[key[len(META_PREFIX):]] = value
    meta: dict = {}
    for key, value in raw.items():
        if key not in META_KEYS:
            continue
        if key == "depth_scale":
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise InputError(f"{path}: mrtool:depth_scale is {value!r}, not a number") from None
            # the one rule, at the one place files are read: before, a recorded 0, -5 or nan went on
            # to each command, which blamed its own option for it (or took 0 for "none recorded")
            meta[key] = check_depth_scale(v, f"{path}: mrtool:depth_scale", error=InputError)
        elif key == "params":
            if isinstance(value, dict):
                meta[key] = value
            else:
                try:
                    meta[key] = json.loads(value)
                except (TypeError, ValueError):
                    raise InputError(f"{path}: mrtool:params is not JSON") from None
        elif key == "normal_convention" and str(value) not in NORMAL_CONVENTIONS:
            # refused when read, as a bad depth scale is: before, integrate took the green of
            # --green without a word and pack copied the bad value on
            raise InputError(f"{path}: mrtool:normal_convention is {str(value)!r}; it is one of "
                             f"{', '.join(NORMAL_CONVENTIONS)}")
        else:
            meta[key] = str(value)
    return meta


def max_pixels() -> int:
    """The pixel-count limit: ``$MRTOOL_MAX_PIXELS`` (set by ``mrtool --max-pixels``), else
    `DEFAULT_MAX_PIXELS`. UsageError naming the variable when it is not a whole number >= 1."""
    value = os.environ.get(ENV_MAX_PIXELS, "").strip()
    if not value:
        return DEFAULT_MAX_PIXELS
    try:
        limit = int(value)
    except ValueError:
        limit = 0
    if limit < 1:
        raise UsageError(f"{ENV_MAX_PIXELS}={value!r}: use a whole number of pixels >= 1 "
                         f"(default {DEFAULT_MAX_PIXELS} = 16384 x 16384)")
    return limit


def configure_max_pixels(limit: int | None) -> None:
    """`mrtool --max-pixels N`: the limit for this process and the worker processes it starts."""
    if limit is not None:
        os.environ[ENV_MAX_PIXELS] = str(int(limit))
    max_pixels()   # a bad environment value is refused at once, before any work


#: The largest image read so far in this process (path, width, height, channels): an
#: out-of-memory error names it (mrtool.cli's handler).
LARGEST_READ: dict = {}


def _gib(width: int, height: int, channels: int) -> str:
    """The size of an image held as float32, in words (for messages)."""
    n = width * height * channels * 4
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{max(n / 2**20, 0.1):.1f} MiB"


def _check_size(path: str, width: int, height: int, channels: int) -> None:
    limit = max_pixels()
    if width * height > limit:
        raise InputError(
            f"{path}: {width}x{height} pixels ({width * height / 1e6:.3g} Mpixels, "
            f"{_gib(width, height, channels)} as float) is above the limit of {limit} pixels; "
            f"raise it with `mrtool --max-pixels N COMMAND ...` (before the command) or ${ENV_MAX_PIXELS} "
            "if this machine has the memory")
    if width * height >= LARGEST_READ.get("pixels", 0):
        LARGEST_READ.update(path=path, width=width, height=height, channels=channels,
                            pixels=width * height)


#: The largest result a command was asked to make by an option (combine's or synth's --size):
#: when it is larger than any input, an out-of-memory error names the option, not an input.
LARGEST_MADE: dict = {}


def _channels_words(n: int) -> str:
    return f"{n} channel{'s' if n != 1 else ''}"


def check_readable_size(width: int, height: int, option: str) -> None:
    """UsageError when a ``width`` x ``height`` result is over the pixel limit (:func:`max_pixels`):
    no command, the one making it included, would read it back (``option``: what asked for it)."""
    limit = max_pixels()
    if width * height > limit:
        raise UsageError(f"{option} {width}x{height}: {width * height} pixels, more than the pixel limit ({limit}; "
                         f"mrtool --max-pixels N or ${ENV_MAX_PIXELS}) under which the result is read back; lower "
                         f"{option}, or raise the limit on a machine with the memory")


def note_result_size(width: int, height: int, channels: int, option: str) -> None:
    """Record that ``option`` asks for a ``width`` x ``height`` result (for :func:`memory_hint`)."""
    if width * height >= LARGEST_MADE.get("pixels", 0):
        LARGEST_MADE.update(option=option, width=width, height=height, channels=channels,
                            pixels=width * height)


def memory_hint() -> str:
    """What an out-of-memory error should say: the largest input and its size, when known, or the
    option that asked for a result larger than every input."""
    made = LARGEST_MADE
    if made and made["pixels"] > LARGEST_READ.get("pixels", 0):
        return (f"out of memory making the {made['width']}x{made['height']} result that {made['option']} asks "
                f"for ({_channels_words(made['channels'])}, {_gib(made['width'], made['height'], made['channels'])} "
                f"as float, and the work needs several such arrays); lower {made['option']}")
    if not LARGEST_READ:
        return "out of memory"
    d = LARGEST_READ
    return (f"out of memory working on {d['path']} ({d['width']}x{d['height']}, "
            f"{_channels_words(d['channels'])}, {_gib(d['width'], d['height'], d['channels'])} as float); "
            f"lower --max-pixels / {ENV_MAX_PIXELS} to refuse such inputs up front")


def _refuse_special(path: str, expected: str) -> None:
    """InputError for a path that exists and is neither a folder nor a regular file: a device, a pipe
    or a socket, whose read may never end (/dev/zero until memory runs out, a pipe for ever)."""
    if os.path.exists(path) and not os.path.isdir(path) and not os.path.isfile(path):
        raise InputError(f"{path}: not a regular file (a device, pipe or socket), {expected}")


#: Values per block when ImageStats sums line jumps (three float32 copies of a block: 12 MiB).
STATS_BLOCK_VALUES = 1 << 20


def _check_readable(path: str, what: str = "an image file") -> None:
    if not os.path.exists(path):
        if os.path.islink(path):   # exists() follows the link: say which kind of missing
            raise InputError(f"{path}: a symbolic link to nothing (its target {os.readlink(path)!r} is missing, "
                             "or the links loop)")
        raise InputError(f"{path}: no such file")
    if os.path.isdir(path):
        raise InputError(f"{path}: is a directory, not {what}")
    _refuse_special(path, f"not {what}")
    if not os.access(path, os.R_OK):
        raise InputError(f"{path}: permission denied")
    if os.path.getsize(path) == 0:
        raise InputError(f"{path}: empty file (0 bytes)")


def read_image(path) -> Image:
    """Read any image OpenImageIO reads (PNG, JPEG, TIFF, EXR, TGA, DDS, HDR, ...).

    Returns an :class:`Image` with float32 (H, W, C) pixels, unassociated alpha. Raises InputError
    naming the file for anything wrong: missing, a directory, empty, not an image, truncated.
    """
    import numpy as np
    path = os.fspath(path)
    _check_readable(path)
    oiio = _oiio()
    config = _read_config(oiio)
    with _captured_stderr() as noise:
        inp = oiio.ImageInput.open(path, config)
        if inp is None:
            err = oiio.geterror()
            pixels = spec = None
        else:
            spec = inp.spec()
            try:
                _check_size(path, spec.width, spec.height, spec.nchannels)   # before any pixel
                pixels = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
            except MemoryError:
                inp.close()
                raise _out_of_memory(path, spec) from None
            except BaseException:
                inp.close()
                raise
            err = inp.geterror() if pixels is None or inp.has_error else ""
            inp.close()
    if inp is None or pixels is None or err:
        _read_failure(path, inp is not None, err, noise)
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    channels, pixel_type, colorspace, metadata = _header_fields(spec, path)
    orientation = _orientation(spec)
    if orientation != 1:
        _warn_orientation(path, orientation)
    return Image(pixels=pixels, channels=channels, pixel_type=pixel_type, colorspace=colorspace,
                 metadata=metadata, path=path, orientation=orientation)


def read_once():
    """A :func:`read_image` for one task that reads each file once: a file named twice (pack's
    --normal and --depth of a normal map with its height in alpha, a preview's layer that is its
    base at another tile factor) is decoded and held once. The caller must not change an Image's
    pixels in place: both names get the same one."""
    seen: dict[str, Image] = {}

    def read(path) -> Image:
        key = os.path.realpath(os.fspath(path))
        if key not in seen:
            seen[key] = read_image(path)
        return seen[key]

    return read


def _orientation(spec) -> int:
    """The header's EXIF/TIFF orientation, 1 to 8; 1 when absent or out of range."""
    value = spec.get_int_attribute("Orientation", 1)
    return value if value in ORIENTATIONS else 1


def _warn_orientation(path, orientation: int) -> None:
    import warnings

    warnings.warn(MrtoolWarning(
        f"{path}: EXIF orientation {orientation} (viewers show it {ORIENTATIONS[orientation]}) is not applied: "
        "mrtool's maps follow the pixels as stored, as engines read them; save the photo upright first "
        "if they should match what a viewer shows"), stacklevel=3)


def _read_config(oiio):
    """The ImageSpec every read passes to OpenImageIO: alpha stays unassociated (as stored)."""
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    return config


def _out_of_memory(path, spec) -> MrtoolError:
    return MrtoolError(f"{path}: out of memory reading its {spec.width}x{spec.height} pixels "
                       f"({_channels_words(spec.nchannels)}, {_gib(spec.width, spec.height, spec.nchannels)} as float)")


def _read_failure(path, opened: bool, err: str, noise) -> None:
    """Raise the one-line InputError of a file that would not open (``opened`` False) or whose
    pixels would not read; the detail is OpenImageIO's first line of ``err``, else of what it printed."""
    detail = _first_line(err) or _first_line(noise[0] if noise else "")
    if opened:
        raise InputError(f"{path}: truncated or corrupt image data ({detail or 'read failed'})")
    raise InputError(f"{path}: not a readable image ({detail or 'unknown format'})")


def read_header(path) -> dict:
    """What a file's header says, without decoding a pixel: ``{"width", "height", "channels",
    "metadata"}`` (channels and metadata as :class:`Image` gives them). For checks a batch makes of
    every input before it writes anything. InputError as :func:`read_image` for a missing, empty or
    unreadable file, or damaged metadata."""
    path = os.fspath(path)
    _check_readable(path)
    oiio = _oiio()
    with _captured_stderr() as noise:
        inp = oiio.ImageInput.open(path, _read_config(oiio))
        if inp is None:
            _read_failure(path, False, oiio.geterror(), noise)
        spec = inp.spec()
        inp.close()
    channels, _pixel_type_, _colorspace, metadata = _header_fields(spec, path)
    return {"width": spec.width, "height": spec.height, "channels": channels, "metadata": metadata}


def _header_fields(spec, path, problems=None):
    """(channels, pixel_type, colorspace, metadata) of an image's spec: its channel names (the
    usual ones for 1-4 unnamed channels, C0, C1, ... when they do not match the count), its stored
    pixel type, OpenImageIO's colour space and mrtool's metadata. Damaged metadata is an InputError,
    or, given a ``problems`` list, noted there and read as none."""
    attribs = {a.name: a.value for a in spec.extra_attribs}
    nch = spec.nchannels
    channels = tuple(spec.channelnames) or _DEFAULT_CHANNELS.get(nch, ())
    if len(channels) != nch:
        channels = tuple(f"C{i}" for i in range(nch))
    try:
        metadata = _parse_metadata(attribs, path)
    except InputError as exc:
        if problems is None:
            raise
        problems.append(str(exc))
        metadata = {}
    return channels, _pixel_type(spec.format), str(attribs.get("oiio:ColorSpace", "") or ""), metadata


def _reserve(nbytes: int) -> None:
    """MemoryError now, unless ``nbytes`` more can be allocated: OpenImageIO's ImageBuf crashes the
    process when an allocation fails (tests/hostile/test_limits.py) where Python would raise.
    ``bytes(n)`` is calloc'ed, so the probe touches no pages and costs nothing measurable."""
    probe = bytes(nbytes)
    del probe


class ImageStats:
    """An image file read for statistics only (``mrtool info``): OpenImageIO's ImageBufAlgo computes
    them, so numpy is never imported unless :meth:`read_pixels` is called (a 64x64 ``info`` then costs
    about half the CPU; docs/architecture.md "Start-up").

    The header fields are those of :class:`Image` (``channels``, ``pixel_type``, ``colorspace``,
    ``metadata``, ``path``, ``orientation``) plus ``width`` and ``height``. Pixels are held as float32, the values
    :func:`read_image` returns; the sums below are accumulated in float64 by OpenImageIO.
    Make one with :func:`read_image_stats`.
    """

    def __init__(self, buf, channels, pixel_type, colorspace, metadata, path, orientation=1):
        self._buf = buf
        self._finite_buf = None
        self.channels = channels
        self.pixel_type = pixel_type
        self.colorspace = colorspace
        self.metadata = metadata
        self.path = path
        self.metadata_problem: str | None = None
        self.orientation = orientation
        spec = buf.spec()
        self.width, self.height, self.nchannels = spec.width, spec.height, spec.nchannels
        self._origin = (spec.x, spec.y)
        self._stats = None

    def _pixel_stats(self):
        if self._stats is None:
            oiio = _oiio()
            self._stats = oiio.ImageBufAlgo.computePixelStats(self._buf)
        return self._stats

    def channel_stats(self) -> list[dict]:
        """Per channel: ``min``, ``max`` and ``mean`` of the finite values (NaN when there are none),
        ``nan`` and ``inf`` counts; as :func:`mrtool.inspect.channel_stats` computes them from arrays.
        min and max are exact; the mean is OpenImageIO's float64 sum over the finite count."""
        st = self._pixel_stats()
        out = []
        for i, name in enumerate(self.channels):
            n = int(st.finitecount[i])
            out.append({
                "channel": name,
                "min": float(st.min[i]) if n else math.nan,
                "max": float(st.max[i]) if n else math.nan,
                "mean": float(st.sum[i]) / n if n else math.nan,
                "nan": int(st.nancount[i]),
                "inf": int(st.infcount[i]),
            })
        return out

    def _finite(self):
        """The pixels with NaN and Inf replaced by 0 (the buffer itself when all are finite)."""
        if self._finite_buf is None:
            st = self._pixel_stats()
            if sum(st.nancount) + sum(st.infcount):
                oiio = _oiio()
                _reserve(4 * self.width * self.height * self.nchannels)
                self._finite_buf = oiio.ImageBufAlgo.fixNonFinite(self._buf, mode=oiio.NONFINITE_BLACK)
            else:
                self._finite_buf = self._buf
        return self._finite_buf

    def _lines(self, axis: int, first: int, stop: int):
        """Rows (axis 0) or columns (axis 1) [first, stop) as a buffer whose origin is (0, 0)."""
        oiio = _oiio()
        w, h = self.width, self.height
        x0, y0 = self._origin   # the data window's corner (an EXR's may be anywhere)
        roi = oiio.ROI(x0, x0 + w, y0 + first, y0 + stop, 0, 1, 0, self.nchannels) if axis == 0 else \
            oiio.ROI(x0 + first, x0 + stop, y0, y0 + h, 0, 1, 0, self.nchannels)
        return oiio.ImageBufAlgo.cut(self._finite(), roi)

    def mean_abs_diff(self, axis: int, a0: int, b0: int, count: int = 1) -> float:
        """Mean over ``count`` lines and all channels of |line a0 + k - line b0 + k| (rows for axis 0,
        columns for axis 1), NaN and Inf counted as 0."""
        oiio = _oiio()
        iba = oiio.ImageBufAlgo
        line = self.width if axis == 0 else self.height
        # a block of lines at a time: two cuts of the whole image and their difference were three
        # float copies of it (an 8192 x 8192 RGBA relief's info peaked at 4.1 GB)
        lines = max(1, STATS_BLOCK_VALUES // max(1, line * self.nchannels))
        total, finite = 0.0, 0
        for k in range(0, count, lines):
            n = min(lines, count - k)
            _reserve(3 * 4 * n * line * self.nchannels)   # two cuts and their difference
            diff = iba.absdiff(self._lines(axis, a0 + k, a0 + k + n), self._lines(axis, b0 + k, b0 + k + n))
            st = iba.computePixelStats(diff)
            total += sum(st.sum)
            finite += sum(st.finitecount)
        return total / max(1, finite)

    def levels_used(self, channel: int, levels: int) -> int:
        """How many distinct values of ``round(v * levels)`` channel ``channel`` holds, for an
        integer file (``levels`` = 255 or 65535): one histogram bin per storage level, so exact."""
        oiio = _oiio()
        half = 0.5 / levels
        counts = oiio.ImageBufAlgo.histogram(self._buf, channel, levels + 1, -half, 1.0 + half)
        return len(counts) - counts.count(0)

    def read_pixels(self):
        """float32 (H, W, C) numpy array of the pixels, as :func:`read_image` returns (imports numpy)."""
        import numpy as np

        oiio = _oiio()
        px = np.ascontiguousarray(self._buf.get_pixels(oiio.FLOAT), dtype=np.float32)
        return px.reshape(self.height, self.width, self.nchannels)


def read_image_stats(path, *, damaged_metadata_ok: bool = False) -> ImageStats:
    """Read an image for :class:`ImageStats` (``mrtool info``) without numpy; the same checks and
    one-line InputErrors as :func:`read_image` (missing, directory, empty, not an image, too big,
    truncated). ``damaged_metadata_ok``: mrtool metadata that cannot be read (hand-edited, say)
    leaves ``metadata`` empty and says why in ``metadata_problem``, so the pixels can still be
    described; otherwise it is an InputError, as for every command that computes."""
    path = os.fspath(path)
    _check_readable(path)
    oiio = _oiio()
    config = _read_config(oiio)
    with _captured_stderr() as noise:
        buf = oiio.ImageBuf(path, 0, 0, config)
        spec = buf.spec()
        header_err = buf.geterror() if buf.has_error else ""
        err = ""
        if not header_err:
            _check_size(path, spec.width, spec.height, spec.nchannels)   # before any pixel
            try:
                _reserve(4 * spec.width * spec.height * spec.nchannels)
                ok = buf.read(0, 0, True, oiio.FLOAT)
            except MemoryError:
                raise _out_of_memory(path, spec) from None
            if not ok or buf.has_error:
                err = buf.geterror() or "read failed"
        native = buf.nativespec()
        if header_err or err:
            while buf.has_error:   # OpenImageIO prints errors left unread when the buffer goes
                buf.geterror()
            del buf
    if header_err or err:
        _read_failure(path, not header_err, header_err or err, noise)
    problems: list[str] | None = [] if damaged_metadata_ok else None
    stats = ImageStats(buf, *_header_fields(native, path, problems), path, _orientation(native))
    stats.metadata_problem = problems[0] if problems else None
    return stats


def header_metadata(path) -> dict | None:
    """mrtool's metadata of the image at ``path`` from its header only, never the pixels (a few
    milliseconds): None when it is not a readable image (a command reading it says why);
    InputError when the metadata is damaged, as :func:`read_image` would raise."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        return None
    oiio = _oiio()
    with _captured_stderr():
        inp = oiio.ImageInput.open(path)
        if inp is None:
            oiio.geterror()
            return None
        attribs = {a.name: a.value for a in inp.spec().extra_attribs}
        inp.close()
    return _parse_metadata(attribs, path)


def made_by_mrtool(path) -> bool:
    """True when ``path`` is an image whose header carries mrtool's metadata (``mrtool:version``,
    written into every file mrtool makes). Reads the header only, never the pixels; False for
    anything that is not a readable image."""
    try:
        meta = header_metadata(path)
    except InputError:
        return False
    return meta is not None and "version" in meta


def _first_line(text: str) -> str:
    for line in (text or "").splitlines():
        line = line.strip()
        if line:
            return line
    return ""


# ----------------------------------------------------------------------------------------------
# Writing


def output_format(path) -> tuple[str, tuple[str, ...]]:
    """(format name, the --bits values it can hold) for an output path; UsageError if unknown."""
    ext = Path(os.fspath(path)).suffix.lower()
    if ext not in _WRITERS:
        allowed = ", ".join(sorted(set(_WRITERS)))
        if not ext and (os.fspath(path).endswith(os.sep) or os.path.isdir(path)):
            raise UsageError(f"{os.fspath(path)}: is a folder; an output is a file whose extension chooses its "
                             f"format ({allowed}; a batch's folder is --out-dir)")
        raise UsageError(f"{os.fspath(path)}: cannot write '{ext or '(no extension)'}' files; use {allowed}")
    return _WRITERS[ext]


def channels_problem(path, nch: int) -> str | None:
    """Why the output ``path``'s format cannot hold ``nch`` channels (what to use instead), or None.
    The one rule: `write_image` applies it, and commands apply it before any work."""
    fmt, _ = output_format(path)
    if fmt != "openexr" and nch > 4:
        return f"{fmt.upper()} holds at most 4 channels, not {nch}; use .exr"
    if fmt == "jpeg" and nch not in (1, 3):
        return f"JPEG holds 1 or 3 channels, not {nch}; use .png, .tif or .exr"
    return None


def check_relief_output(path, option: str) -> None:
    """Before any work: UsageError naming ``option`` when ``path``'s format cannot hold a packed
    relief texture's four channels (a JPEG)."""
    problem = channels_problem(path, len(RELIEF_CHANNELS))
    if problem is not None:
        raise UsageError(f"{option} {os.fspath(path)}: {RELIEF_WORDS} has {len(RELIEF_CHANNELS)} channels; {problem}")


#: A horizon map's eight azimuths (docs/ao.md, Horizon maps): one EXR with a channel each, or two
#: RGBA files of four, NAME_0 and NAME_1 beside the name given.
HORIZON_FILES_WORDS = "a horizon map is an .exr (8 channels) or two RGBA files NAME_0, NAME_1"


def horizon_problem(path) -> str | None:
    """Why ``path``'s format cannot hold a horizon map (a JPEG has no alpha), or None."""
    fmt, _ = output_format(path)
    if fmt == "jpeg":
        return f"{HORIZON_FILES_WORDS}; JPEG holds no alpha channel: use .exr, .png or .tif"
    return None


def horizon_files(path) -> list[str]:
    """The files a horizon map named ``path`` is written to: ``path`` itself for EXR, else
    ``NAME_0.ext`` and ``NAME_1.ext``. The one statement of the rule (the commands, recipes, the
    build's cache names)."""
    fmt, _ = output_format(path)
    if fmt == "openexr":
        return [os.fspath(path)]
    root, ext = os.path.splitext(os.fspath(path))
    return [f"{root}_{i}{ext}" for i in (0, 1)]


def resolve_bits(requested: str | None, like: Image | None, path, default: str = "16") -> str:
    """The pixel type to write ``path`` with.

    ``requested`` (the command's ``--bits``) wins and must be one the format holds (else UsageError).
    Otherwise the input's type (``like``) when the format holds it, else the nearest type the format
    holds without losing what the input had (an 8-bit PNG input written to EXR becomes half, a float
    EXR written to PNG becomes 16-bit); with no input, ``default`` likewise.
    """
    fmt, holds = output_format(path)
    if requested is not None:
        requested = str(requested)
        if requested not in BITS:
            raise UsageError(f"--bits {requested}: use one of {', '.join(BITS)}")
        if requested not in holds:
            raise UsageError(
                f"--bits {requested}: {os.fspath(path)} is {fmt.upper()}, which holds {' or '.join(holds)}; "
                f"choose one of those or another file extension"
            )
        return requested
    implied = like.bits if like is not None else default
    if implied in holds:
        return implied
    return _IMPLIED_FALLBACK[fmt].get(implied, holds[-1])


def check_finite(pixels: np.ndarray, what: str) -> None:
    """Refuse NaN and Inf: InputError with the count and the first position (row, column)."""
    import numpy as np
    bad = ~np.isfinite(pixels)
    count = int(bad.sum())
    if count:
        first = np.argwhere(bad)[0]
        where = f"row {first[0]}, column {first[1]}" if len(first) >= 2 else f"index {first[0]}"
        if len(first) >= 3:
            where += f", channel {first[2]}"
        raise InputError(f"{what}: holds {count} NaN/Inf value{'s' if count > 1 else ''}, first at {where}")


def _as_hwc(pixels) -> np.ndarray:
    import numpy as np
    arr = np.asarray(pixels)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[0] < 1 or arr.shape[1] < 1 or arr.shape[2] < 1:
        raise OutputError(f"cannot write an array of shape {np.asarray(pixels).shape}; expected (H, W) or (H, W, C)")
    return arr


#: Values per block when floats are rounded to 8/16-bit codes (_quantise): 2 MiB of float64.
QUANTISE_BLOCK = 1 << 18


def _quantise(arr: np.ndarray, bits: str, path: str) -> np.ndarray:
    """float -> the stored type. Integer types round to nearest after clipping to [0, 1]."""
    import numpy as np
    if bits in ("8", "16"):
        if not np.all(np.isfinite(arr)):
            raise OutputError(f"{path}: refusing to write NaN/Inf into a {bits}-bit file")
        top = 255.0 if bits == "8" else 65535.0
        dtype = np.uint8 if bits == "8" else np.uint16
        # round(clip(v, 0, 1) * top) in float64, QUANTISE_BLOCK values at a time: the same codes as
        # one pass, without a float64 copy of the image (at 4096 x 4096 RGB: 0.4 GB, 1.2 -> 0.2 s CPU)
        src = np.ascontiguousarray(arr).reshape(-1)
        out = np.empty(src.shape, dtype)
        for start in range(0, src.shape[0], QUANTISE_BLOCK):
            block = np.clip(src[start:start + QUANTISE_BLOCK].astype(np.float64), 0.0, 1.0)
            block *= top
            out[start:start + QUANTISE_BLOCK] = np.rint(block, out=block)
        return out.reshape(arr.shape)
    if bits == "half":
        big = np.abs(arr[np.isfinite(arr)]) > 65504.0
        if big.any():
            raise OutputError(f"{path}: {int(big.sum())} values exceed half float's range (65504); use --bits float")
        return np.ascontiguousarray(arr.astype(np.float16))
    return np.ascontiguousarray(arr.astype(np.float32))


def _metadata_strings(metadata: dict | None) -> dict[str, str]:
    """Typed metadata -> the string attributes stored in files (version always added)."""
    meta = dict(metadata or {})
    unknown = set(meta) - set(META_KEYS)
    if unknown:
        raise ValueError(f"unknown metadata keys {sorted(unknown)}")
    meta.setdefault("version", __version__)
    out = {}
    for key in META_KEYS:
        if key not in meta or meta[key] is None:
            continue
        value = meta[key]
        if key == "params":
            value = json.dumps(value, sort_keys=True, separators=(",", ":"))
        elif key == "depth_scale":
            value = repr(float(value))
        out[key] = str(value)
    return out


def check_writable(path) -> None:
    """OutputError now, naming the file, if ``path`` cannot be written: its folder is missing or
    read-only, or the path is a folder. Commands call it for every output before any work."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        up = folder
        while up and not os.path.lexists(up) and os.path.dirname(up) != up:
            up = os.path.dirname(up)
        if os.path.lexists(up) and not os.path.isdir(up):   # -o depth.png/ao.png, depth.png a file
            raise OutputError(f"{path}: {up} is a file, not a folder")
        raise OutputError(f"{path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise OutputError(f"{path}: folder {folder} is not writable")
    if os.path.isdir(path):
        raise OutputError(f"{path}: is a directory")


#: The temporary file of an output being written: ``.{stem}.{pid}.{random}.mrtool-tmp{ext}``
#: beside it (hidden, same folder so that the rename is atomic). The pid lets a later write of the
#: same output remove what a killed writer left (`remove_stale_temps`).
TEMP_MARK = ".mrtool-tmp"
#: The mark of an output group's hard link to an output it is replacing (_keep_old), kept to put it
#: back if a later rename fails; cleared like a temporary file when its process is gone.
KEEP_MARK = ".mrtool-old"
#: A temporary file from before temp names carried a pid is stale when older than this (a temp
#: file only lives during one file write, seconds even for the largest outputs).
UNTAGGED_TEMP_AGE_S = 3600.0


def temp_prefix(path) -> tuple[str, str]:
    """(prefix, suffix) for `tempfile.mkstemp` of an output's temporary file in its folder."""
    stem, ext = os.path.splitext(os.path.basename(os.fspath(path)))
    return f".{stem}.{os.getpid()}.", f"{TEMP_MARK}{ext}"


def _process_start(pid: int) -> float | None:
    """When process `pid` started (seconds since the epoch), from /proc; None if unknown."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        with open("/proc/stat", encoding="ascii") as f:
            btime = next(int(line.split()[1]) for line in f if line.startswith("btime "))
        return btime + int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def pid_alive(pid: int) -> bool:
    """True while process `pid` runs. A zombie (killed, its parent not yet reaped by init: kill -9
    of a build's process group leaves its workers so for a moment) counts as gone."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True                      # alive, another user's
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _temp_is_stale(pid: int | None, mtime: float) -> bool:
    import time

    if pid is None:
        return time.time() - mtime > UNTAGGED_TEMP_AGE_S
    if pid == os.getpid():
        return False
    if not pid_alive(pid):
        return True                      # its writer is gone
    start = _process_start(pid)
    return start is not None and mtime < start - 1.0   # the pid was reused since


def remove_stale_temps(path) -> list[str]:
    """Remove the temporary files an earlier, killed write of the output `path` left beside it:
    those whose writing process is gone, or that are older than the process now holding that pid.
    A live writer's file is left alone. Returns the names removed."""
    import re

    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    stem, ext = os.path.splitext(os.path.basename(path))
    pattern = re.compile(r"^\." + re.escape(stem) + r"\.(?:(\d+)\.)?[A-Za-z0-9_]{6,}("
                         + re.escape(TEMP_MARK) + "|" + re.escape(KEEP_MARK) + ")" + re.escape(ext) + "$")
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        m = pattern.match(name)
        if not m:
            continue
        full = os.path.join(folder, name)
        try:
            pid = int(m[1]) if m[1] else None
            if m[2] == KEEP_MARK:
                # a link to an old output has that file's mtime, which says nothing of its writer:
                # stale only when the writer is gone
                stale = pid is not None and pid != os.getpid() and not pid_alive(pid)
            else:
                stale = _temp_is_stale(pid, os.lstat(full).st_mtime)
            if stale:
                os.unlink(full)
                removed.append(name)
        except OSError:
            continue
    return removed


def check_creatable(path) -> None:
    """Like `check_writable` for an output whose missing folders will be made (``mrtool build``):
    OutputError naming the path in the way when the nearest existing folder above is a file or
    not writable, or the output itself is a folder."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise OutputError(f"{path}: is a directory")
    up = os.path.dirname(os.path.abspath(path))
    while not os.path.lexists(up) and os.path.dirname(up) != up:
        up = os.path.dirname(up)
    if not os.path.isdir(up):
        raise OutputError(f"{path}: {up} is a file, not a folder")
    if not os.access(up, os.W_OK):
        raise OutputError(f"{path}: folder {up} is not writable")


def same_file(a, b) -> bool:
    """True when paths `a` and `b` name one file: `os.path.samefile` when both exist (hard links,
    symlinks, ``./``), else the same path once `..` and symlinks are resolved."""
    a, b = os.fspath(a), os.fspath(b)
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def check_outputs(outputs: dict, inputs: dict | None = None) -> None:
    """Before any work: every output can be written (`check_writable`), none is one of the
    inputs, and no two outputs are the same file.

    ``outputs`` / ``inputs``: {what the user typed it as (option or argument name): path or None}.
    UsageError naming both for an output that is an input (it would be overwritten by its own
    result) or two outputs that collide; OutputError for an output that cannot be written.
    """
    outs = [(k, os.fspath(v)) for k, v in outputs.items() if v is not None]
    ins = [(k, os.fspath(v)) for k, v in (inputs or {}).items() if v is not None]
    for i, (opt, out) in enumerate(outs):
        for label, inp in ins:
            if same_file(out, inp):
                raise UsageError(f"{opt} {out}: is also an input ({label} {inp}); refusing to "
                                 f"overwrite an input with its own result: write to another file")
        for opt2, out2 in outs[:i]:
            if same_file(out, out2):
                raise UsageError(f"{opt} {out} and {opt2} {out2} are the same file, given for "
                                 f"two outputs; outputs must be different files")
    for _opt, out in outs:
        check_writable(out)


#: The writes of the running output_group (per thread and task: a context variable), or None.
_GROUP: contextvars.ContextVar = contextvars.ContextVar("mrtool_output_group", default=None)


def _replace(tmp: str, path: str) -> None:
    try:
        os.replace(tmp, path)
    except OSError as exc:   # an existing output another user owns in a sticky folder, an immutable file
        raise OutputError(f"{path}: cannot replace it ({exc.strerror})") from None


def _publish(tmp: str, path: str) -> None:
    _replace(tmp, path)
    remove_stale_temps(path)   # what a killed earlier write of this output left (issue 13)


def _keep_old(path: str) -> str | None:
    """A hard link to what is at ``path`` now, beside it, for putting it back; None when there is
    nothing there or the link cannot be made (a file system without hard links). Named like a
    temporary file but with :data:`KEEP_MARK`, so that :func:`remove_stale_temps` clears it once
    this process is gone."""
    import secrets

    if not os.path.lexists(path):
        return None
    prefix, _suffix = temp_prefix(path)
    ext = os.path.splitext(path)[1]
    keep = os.path.join(os.path.dirname(os.path.abspath(path)), f"{prefix}{secrets.token_hex(4)}{KEEP_MARK}{ext}")
    try:
        os.link(path, keep, follow_symlinks=False)
    except OSError:
        return None
    return keep


@contextlib.contextmanager
def output_group():
    """All the files written inside (by :func:`atomic_output`, so by every writer here) replace
    their paths together at the end, or none does: a command with several outputs that fails on
    its last one (a full disk) leaves every earlier output as it was, not a new depth map beside
    the old normal map. Each file is complete in its temporary file before any is renamed; the
    renames are all that remain. Nested groups join the outer one."""
    if _GROUP.get() is not None:
        yield
        return
    pending: list = []
    token = _GROUP.set(pending)
    try:
        yield
    except BaseException:
        _GROUP.reset(token)
        for tmp, _path in pending:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise
    _GROUP.reset(token)
    # A rename can still fail (an output another user owns in a sticky folder): then the ones made
    # are undone from hard links to the old files, and new files that had none are removed. Ctrl-C
    # and SIGTERM wait for the renames (a moment), so that none lands between a rename and its
    # record and leaves a group half old, half new.
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    done = []   # (path, its old file's link or None, whether it existed)
    try:
        try:
            for tmp, path in pending:
                existed = os.path.lexists(path)
                keep = _keep_old(path) if existed and len(pending) > 1 else None
                try:
                    _replace(tmp, path)
                except BaseException:
                    if keep is not None:
                        with contextlib.suppress(OSError):
                            os.unlink(keep)
                    raise
                done.append((path, keep, existed))
        except BaseException as exc:   # the rename that failed and those not reached: no temporary file left
            for tmp, _path in pending[len(done):]:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
            lost = []
            for path, keep, existed in reversed(done):
                try:
                    if keep is not None:
                        os.replace(keep, path)
                    elif not existed:
                        os.unlink(path)
                    else:
                        lost.append(path)   # no link to put back (a file system without hard links)
                except OSError:
                    lost.append(path)
            if lost and isinstance(exc, OutputError):
                from .errors import few

                raise OutputError(f"{exc}; {few(sorted(lost))} had been replaced already and could not be put "
                                  "back") from None
            raise
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
    for path, keep, _existed in done:
        if keep is not None:
            with contextlib.suppress(OSError):
                os.unlink(keep)
        remove_stale_temps(path)   # what a killed earlier write of this output left (issue 13)


def grouped_outputs(task):
    """Decorator: ``task`` writes its outputs as one :func:`output_group`."""
    import functools

    @functools.wraps(task)
    def run(*args, **kwargs):
        with output_group():
            return task(*args, **kwargs)
    return run


@contextlib.contextmanager
def atomic_output(path):
    """Yield a temporary path beside ``path`` (same extension); rename it over ``path`` on success.

    The temporary file is removed on any error or interruption, so ``path`` is either its old content
    or the complete new one. Permissions follow the umask (mkstemp's 0600 is widened first).
    """
    path = os.fspath(path)
    check_writable(path)
    folder = os.path.dirname(os.path.abspath(path))
    prefix, suffix = temp_prefix(path)
    # Ctrl-C or SIGTERM between creating the temporary file and entering the clean-up block would
    # leave it behind: hold both signals back until the block is in force (they arrive right after).
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    tmp = None
    try:
        try:
            fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=folder)
        except OSError as exc:
            raise OutputError(f"{path}: cannot create a file in {folder} ({exc.strerror})") from None
        os.close(fd)
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        group = _GROUP.get()
        if group is not None:   # output_group: renamed with the others when all are written
            group.append((tmp, path))
        else:
            _publish(tmp, path)
        tmp = None
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def write_text(path, text: str) -> Path:
    """Write a text file (UTF-8, ``\n`` line ends) atomically: the old file or the whole new one."""
    path = os.fspath(path)
    try:
        with atomic_output(path) as tmp:
            with open(tmp, "w", encoding="utf-8", newline="\n") as f:
                f.write(text)
    except OSError as exc:
        if exc.errno == errno.ENOSPC:
            raise _disk_full_error(path, _free_bytes(path)) from None
        raise OutputError(f"{path}: cannot write it ({exc.strerror})") from None
    return Path(path)


def write_image(path, pixels, *, bits: str, channels=None, metadata: dict | None = None,
                colorspace: str | None = None) -> Path:
    """Write ``pixels`` ((H, W) or (H, W, C) float, [0, 1] for 8/16 bits) atomically to ``path``.

    ``bits``: "8" | "16" | "half" | "float" (see :func:`resolve_bits`). ``channels``: names (EXR keeps
    them; PNG/TIFF/JPEG store 1-4 channels as Y, YA, RGB, RGBA). ``metadata``: mrtool's keys without
    prefix (``kind``, ``depth_scale``, ``normal_convention``, ``params``; ``version`` is added).
    ``colorspace``: OpenImageIO's name to record; default: sRGB for a PNG, TIFF or JPEG whose
    ``kind`` is ``color`` (contact sheets), else none for data (8/16-bit data are stored as plain
    numbers, with no colour chunk: :data:`DATA_COLORSPACE`), linear for EXR.
    Raises OutputError when the format cannot hold ``bits`` or the file cannot be written.
    """
    path = os.fspath(path)
    fmt, holds = output_format(path)
    bits = str(bits)
    if bits not in holds:
        shown = f"{bits}-bit" if bits in ("8", "16") else bits   # "float", never "float-bit"
        raise OutputError(f"{path}: {fmt.upper()} cannot hold {shown} pixels; it holds {' or '.join(holds)}")
    arr = _as_hwc(pixels)
    nch = arr.shape[2]
    if channels is None:
        channels = _DEFAULT_CHANNELS.get(nch) or tuple(f"C{i}" for i in range(nch))
    channels = tuple(str(c) for c in channels)
    if len(channels) != nch:
        raise OutputError(f"{path}: {nch} channels but {len(channels)} channel names")
    if len(set(channels)) != nch:
        raise OutputError(f"{path}: duplicate channel names {channels}")
    problem = channels_problem(path, nch)
    if problem is not None:
        raise OutputError(f"{path}: {problem}")
    data = _quantise(arr, bits, path)
    if colorspace is None and fmt != "openexr":
        colorspace = SRGB if (metadata or {}).get("kind") == "color" else DATA_COLORSPACE
    meta = _metadata_strings(metadata)
    if fmt == "jpeg":
        _check_room(path, data.nbytes)
    try:
        with atomic_output(path) as tmp:
            if fmt == "openexr":
                _write_exr(tmp, path, data, channels, meta, colorspace)
            else:
                _write_oiio(tmp, path, fmt, data, meta, colorspace)
                _check_complete(tmp, path, fmt)
    except OutputError:
        # the writers word a full disk each their own way (libtiff: "Write error at scanline 160")
        free = _free_bytes(path)
        if free is not None and free < _FULL_BELOW:
            raise _disk_full_error(path, free) from None
        raise
    return Path(path)


#: The last bytes of every complete file of these formats: PNG's IEND chunk (length 0, type, CRC)
#: and JPEG's end-of-image marker. OpenImageIO's PNG writer reports no error when the disk fills
#: up: the file just ends early, and without this check it would replace the old output.
_TRAILERS = {"png": b"\x00\x00\x00\x00IEND\xaeB`\x82", "jpeg": b"\xff\xd9"}
#: A failed write with less than this free on its device is called a full disk.
_FULL_BELOW = 1 << 20
#: Room kept free beyond the raw pixel bytes before a JPEG write (headers, metadata, entropy
#: coding's worst case on noise).
_JPEG_ROOM_MARGIN = 1 << 20


def _free_bytes(path: str) -> int | None:
    """Bytes free for a new file at ``path`` on its device, or None when the system cannot tell."""
    try:
        st = os.statvfs(os.path.dirname(os.path.abspath(path)))
    except OSError:
        return None
    if st.f_blocks == 0:   # a file system that reports no sizes (some FUSE mounts): unknown, not full
        return None
    # root may write into the blocks reserved for it; others only into the available ones
    blocks = st.f_bfree if os.geteuid() == 0 else st.f_bavail
    return blocks * st.f_frsize


def _disk_full_error(path: str, free: int | None) -> OutputError:
    folder = os.path.dirname(os.path.abspath(path))
    room = "" if free is None else f" ({free / 2**20:.1f} MiB free, too little for this file)"
    return OutputError(f"{path}: the disk that holds {folder} is full{room}; nothing was written "
                       "(an existing file is as it was)")


def _check_room(path: str, raw_bytes: int) -> None:
    """Before a JPEG write: refuse when the disk cannot hold even the raw pixels. libjpeg ends the
    whole process when a write fails (OpenImageIO leaves its error handler in place), which would
    leave the temporary file behind and say nothing mrtool could word."""
    free = _free_bytes(path)
    if free is not None and free < raw_bytes + _JPEG_ROOM_MARGIN:
        raise _disk_full_error(path, free)


def _check_complete(tmp: str, path: str, fmt: str) -> None:
    """OutputError when the file a writer left at ``tmp`` does not end as its format must (a write
    cut short by a full disk or quota), before it replaces ``path``."""
    trailer = _TRAILERS.get(fmt)
    if trailer is None:
        return  # TIFF: libtiff reports failed writes itself
    with open(tmp, "rb") as f:
        f.seek(0, os.SEEK_END)
        size = f.tell()
        f.seek(max(0, size - len(trailer)))
        if f.read() != trailer:
            raise OutputError(f"{path}: the write was cut short (the file ends early: a full disk, a quota "
                              "or a file-size limit); nothing was written (an existing file is as it was)")


def _write_oiio(tmp: str, path: str, fmt: str, data: np.ndarray, meta: dict, colorspace) -> None:
    import numpy as np
    oiio = _oiio()
    h, w, nch = data.shape
    typedesc = {np.dtype(np.uint8): oiio.UINT8, np.dtype(np.uint16): oiio.UINT16,
                np.dtype(np.float32): oiio.FLOAT}[data.dtype]
    spec = oiio.ImageSpec(w, h, nch, typedesc)
    spec.channelnames = _DEFAULT_CHANNELS[nch]
    if nch in (2, 4):
        spec.alpha_channel = nch - 1
    spec.attribute("oiio:UnassociatedAlpha", 1)
    spec.attribute("DateTime", "")  # OIIO would stamp the current time: bytes must be deterministic
    if colorspace:
        spec.attribute("oiio:ColorSpace", colorspace)
    if fmt == "png":  # text chunks
        spec.attribute("png:compressionLevel", PNG_COMPRESSION_LEVEL)
        spec.attribute("png:filter", PNG_FILTER)
        for key, value in meta.items():
            spec.attribute(META_PREFIX + key, value)
    else:  # TIFF and JPEG (EXIF) have no free-form tags: one JSON object in ImageDescription
        spec.attribute("ImageDescription", _TIFF_MARKER + json.dumps(meta, sort_keys=True))
        if fmt == "tiff":
            spec.attribute("compression", "zip")
        else:
            spec.attribute("Compression", "jpeg:95")
    out = oiio.ImageOutput.create(tmp)
    if out is None:
        raise OutputError(f"{path}: no writer ({_first_line(oiio.geterror())})")
    try:
        if not out.open(tmp, spec):
            raise OutputError(f"{path}: cannot open for writing ({_first_line(out.geterror())})")
        # Always (H, W, C): OpenImageIO's write_image silently scrambles a 2-D array.
        if not out.write_image(data):
            raise OutputError(f"{path}: write failed ({_first_line(out.geterror())})")
    finally:
        if not out.close():
            raise OutputError(f"{path}: write failed on close ({_first_line(out.geterror())})")


def _write_exr(tmp: str, path: str, data: np.ndarray, channels, meta: dict, colorspace) -> None:
    import numpy as np

    OpenEXR = _openexr()
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
    }
    for key, value in meta.items():
        header[META_PREFIX + key] = value
    if colorspace:
        header["oiio:ColorSpace"] = colorspace
    # Contiguous 2-D planes: the OpenEXR binding writes non-contiguous arrays wrongly.
    planes = {name: np.ascontiguousarray(data[:, :, i]) for i, name in enumerate(channels)}
    try:
        with OpenEXR.File(header, planes) as exr:
            exr.write(tmp)
    except Exception as exc:  # OpenEXR raises plain RuntimeError/TypeError
        raise OutputError(f"{path}: EXR write failed ({str(exc).replace(tmp, os.path.basename(path))})") from None


def image_bytes_digest(path) -> str:
    """SHA-256 of a file's bytes (used for layer hashes and caches)."""
    import hashlib

    h = hashlib.sha256()
    with open(os.fspath(path), "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ----------------------------------------------------------------------------------------------
# Meshes (preview, issue 5)


def read_bezier_patches(path) -> np.ndarray:
    """Bicubic Bezier patches from JSON ``{"patches": [[[x, y, z] * 16], ...]}`` (4x4 control
    points per patch, row-major), as a float64 (P, 16, 3) array. InputError naming the file."""
    import numpy as np
    path = os.fspath(path)
    _check_readable(path, "a JSON file of Bezier patches")
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a JSON patch file ({exc})") from None
    patches = doc.get("patches") if isinstance(doc, dict) else None
    try:
        arr = np.asarray(patches, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.ndim != 3 or arr.shape[1:] != (16, 3) or arr.shape[0] == 0 or not np.all(np.isfinite(arr)):
        raise InputError(f"{path}: expected \"patches\": a list of 16 [x, y, z] control points each")
    return arr


def read_obj_mesh(path) -> dict:
    """A triangle mesh with texture coordinates from an OBJ file (through trimesh).

    Returns ``{"positions": (V, 3), "uv": (V, 2) or None, "triangles": (F, 3), "normals": (V, 3) or
    None}`` (float64 / int32). Vertices are not merged, so texture seams stay split. InputError
    naming the file when it is missing, unreadable or holds no triangles.
    """
    import numpy as np
    path = os.fspath(path)
    _check_readable(path, "an OBJ mesh")
    if Path(path).suffix.lower() != ".obj":
        raise InputError(f"{path}: not an .obj file (meshes are read from Wavefront OBJ)")
    try:
        import trimesh
    except ImportError:  # pragma: no cover - trimesh is a runtime dependency
        raise InputError(f"{path}: reading OBJ files needs the trimesh package") from None
    try:
        with _captured_stderr():
            loaded = trimesh.load(path, process=False)
    except IndexError:  # trimesh indexes its arrays with the faces' numbers as they stand
        raise InputError(f"{path}: not a readable OBJ mesh (a face names a vertex the file does not have)") from None
    except Exception as exc:  # trimesh raises many kinds on bad files
        raise InputError(f"{path}: not a readable OBJ mesh ({type(exc).__name__}: {exc})") from None
    # An OBJ with groups / materials loads as a Scene: join its parts ourselves (trimesh's own
    # concatenation renumbered faces wrongly for assimp's spider.obj), keeping each part's UVs.
    parts = list(loaded.geometry.values()) if hasattr(loaded, "geometry") else [loaded]
    pos, uvs, tri, nor = [], [], [], []
    offset = 0
    has_uv = True
    for part in parts:
        f = np.asarray(getattr(part, "faces", np.zeros((0, 3))), dtype=np.int64)
        v = np.asarray(getattr(part, "vertices", np.zeros((0, 3))), dtype=np.float64)
        if f.ndim != 2 or f.shape[0] == 0 or v.shape[0] == 0:
            continue
        uv = getattr(getattr(part, "visual", None), "uv", None)
        if uv is None or len(uv) != len(v):
            has_uv = False
        else:
            uvs.append(np.asarray(uv, dtype=np.float64))
        try:
            nor.append(np.asarray(part.vertex_normals, dtype=np.float64))
        except Exception:
            nor.append(np.zeros_like(v))
        pos.append(v)
        tri.append(f + offset)
        offset += len(v)
    if not pos:
        raise InputError(f"{path}: the OBJ holds no triangles")
    verts = np.concatenate(pos)
    faces = np.concatenate(tri)
    uv = np.concatenate(uvs) if has_uv and uvs else None
    normals = np.concatenate(nor)
    if not np.all(np.isfinite(normals)) or np.any(np.linalg.norm(normals, axis=1) == 0):
        normals = None
    if not np.all(np.isfinite(verts)):
        raise InputError(f"{path}: vertex positions hold NaN/Inf")
    # the renderers (preview's rasteriser, view's vertex buffer) hold positions in float32
    big = float(np.abs(verts).max())
    if big > MAX_MESH_COORDINATE:
        raise InputError(f"{path}: a vertex position is {big:.3g} from the origin; mrtool takes meshes within "
                         f"{MAX_MESH_COORDINATE:g} (they are drawn in float32): scale the mesh down")
    if uv is not None and not np.all(np.isfinite(uv)):
        raise InputError(f"{path}: texture coordinates ('vt') hold NaN/Inf")
    tri = verts[faces]
    if not np.any(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).any(axis=1)):
        raise InputError(f"{path}: every triangle of the OBJ has its corners on one point or line (no area): "
                         "there is nothing to draw")
    if uv is None and _has_vt_lines(path):
        raise InputError(f"{path}: its 'vt' texture coordinates do not cover its faces (a face names a 'vt' the "
                         "file does not have, or some faces give none): every face needs its f v/vt indices")
    return {"positions": verts, "uv": uv, "triangles": faces.astype(np.int32), "normals": normals}


#: Largest |coordinate| of an OBJ mesh's vertices. The renderers hold positions in float32, whose
#: squared lengths (the camera's distances, triangle areas) overflow above about 1.8e19; 1e15 leaves
#: room for the camera's distance of a few mesh sizes. (A vertex at 1e39 used to become Inf in
#: view's page, with exit 0.)
MAX_MESH_COORDINATE = 1e15


def _has_vt_lines(path: str) -> bool:
    """Whether the OBJ file gives texture coordinates at all (a line starting 'vt ')."""
    with open(path, "rb") as f:
        return any(line.lstrip().startswith((b"vt ", b"vt\t")) for line in f)


# ----------------------------------------------------------------------------------------------
# Recipes (issue 7)


#: A recipe larger than this is not a recipe (the example scene is 2 kB; ten thousand materials
#: fit in a few MB): refused before reading it into memory.
MAX_RECIPE_BYTES = 64 * 2**20


def read_toml(path) -> dict:
    """Parse a TOML file (a build recipe). InputError naming the file, and the line, if it is bad.

    ``tomllib`` on Python 3.11+, the ``tomli`` backport before (same API).
    """
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib

    path = os.fspath(path)
    _refuse_special(path, "expected a TOML recipe file")
    if os.path.isfile(path) and os.path.getsize(path) > MAX_RECIPE_BYTES:
        raise InputError(f"{path}: {os.path.getsize(path) / 2**20:.0f} MiB is too large for a recipe "
                         f"(at most {MAX_RECIPE_BYTES // 2**20} MiB); is it a TOML recipe file?")
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, expected a TOML recipe file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file (expected a TOML recipe)") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
