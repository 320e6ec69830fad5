#: Supersampling factors accepted by preview --spp and a recipe's spp (a k x k grid of samples per
#: pixel, box filtered). Here, not in render, so that a recipe is validated without numpy.
SPP_VALUES = (1, 4, 9, 16, 25, 36, 49, 64)
#: The vertical fields of view the camera accepts, in degrees (narrower is a telescope, wider
#: than 170 distorts beyond use and 180 is no perspective at all).
FOV_RANGE = (0.5, 170.0)
#: Texture repeats per unit of a mesh's texture coordinates that ``--tile`` takes (preview, view,
#: a recipe's preview). Below 1e-4 the mesh shows less than a texel of a 16384 texture, and at
#: 1e-100 the factor underflowed float32 to 0 and the picture came out NaN; above 1e4, float32
#: coordinates (24-bit mantissa) resolve one repeat into fewer than about 1000 positions.
TILE_RANGE = (1e-4, 1e4)


def tile_problem(tile, name: str = "--tile"):
    """The message refusing a global tile factor outside ``TILE_RANGE`` (or not a finite number),
    or None."""
    import math

    try:
        t = float(tile)
    except (TypeError, ValueError):
        return f"{name} {tile!r}: expected a number"
    if not (math.isfinite(t) and TILE_RANGE[0] <= t <= TILE_RANGE[1]):
        return (f"{name} {t:g}: must be {TILE_RANGE[0]:g} to {TILE_RANGE[1]:g} repeats per unit of the mesh's "
                "texture coordinates")
    return None
#: Memory one sample holds while it is rendered (--size x --spp samples): the triangle index
#: (int32) and the rasteriser's depth (float64), linear RGB (3 float32) and the AOVs (4 float32).
BYTES_PER_SAMPLE = 4 + 8 + 12 + 16


def physical_memory() -> int | None:
    """This machine's memory in bytes, or None where the system does not say."""
    import os

    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def render_size_words(width: int, height: int, spp: int, size: str = "--size", spp_name: str = "--spp") -> str:
    samples = width * height * spp
    return (f"{size} {width}x{height} at {spp_name} {spp} ({samples / 1e9:.3g} G samples, about "
            f"{samples * BYTES_PER_SAMPLE / 2**30:.0f} GiB)")


def render_memory_problem(width: int, height: int, spp: int, size: str = "--size", spp_name: str = "--spp"):
    """Why a render of ``width`` x ``height`` pixels at ``spp`` samples each cannot fit in this
    machine's memory (its sample buffers alone exceed it), or None. Found before any work: later it
    could only fail with an out-of-memory error that names no option, or be killed."""
    have = physical_memory()
    if have is not None and width * height * spp * BYTES_PER_SAMPLE > have:
        return (f"{render_size_words(width, height, spp, size, spp_name)}: more than this machine's "
                f"{have / 2**30:.0f} GiB of memory; lower {size} or {spp_name}")
    return None


#: An up vector is "along the view" when |view x up| is under this share of |view| |up|: the camera
#: then has no right-hand direction (Camera.basis).
PARALLEL_SINE = 1e-9
#: How each camera setting is named: the command line's flags (a recipe passes its keys).
CAMERA_FLAGS = {key: f"--{key}" for key in ("eye", "target", "up", "fov", "light")}


def _direction(v):
    """``v`` (three floats) scaled to length 1, or None when it is zero or not finite; without
    overflow or underflow for any finite vector (divided by its largest component first)."""
    import math

    v = [float(x) for x in v]
    if not all(math.isfinite(x) for x in v):
        return None
    big = max(abs(x) for x in v)
    if big == 0.0:
        return None
    v = [x / big for x in v]
    n = math.hypot(*v)
    return [x / n for x in v]


def camera_problem(*, eye=None, target=None, up=None, fov=None, light=None, names=CAMERA_FLAGS):
    """The first camera setting the renderer refuses, as (setting, message), else None; for the
    settings given (None: not given, the default applies). The one statement of the camera's
    rules: a field of view in FOV_RANGE, a non-zero finite light and up, an eye that is not the
    target, an up not along the view. ``names`` words the settings in the message (the command
    line's ``--up``; a recipe's ``up``, whose key the recipe puts in front). Pure Python: a recipe
    is checked without numpy."""
    import math

    if fov is not None and not FOV_RANGE[0] <= fov <= FOV_RANGE[1]:
        return "fov", f"{names['fov']} {fov:g}: must be {FOV_RANGE[0]:g} to {FOV_RANGE[1]:g} degrees"
    for key, v in (("light", light), ("up", up)):
        if v is not None and _direction(v) is None:
            return key, f"{names[key]} {_vector(v)}: must be a non-zero finite vector"
    if eye is not None and target is not None:
        if max(abs(float(a) - float(b)) for a, b in zip(eye, target, strict=True)) < 1e-12:
            return "target", (f"{names['eye']} and {names['target']} are the same point {_vector(eye)}; "
                              "the camera needs a direction")
        view = _direction([float(b) - float(a) for a, b in zip(eye, target, strict=True)])
        u = _direction(up) if up is not None else None
        if view is not None and u is not None:
            cross = (view[1] * u[2] - view[2] * u[1], view[2] * u[0] - view[0] * u[2],
                     view[0] * u[1] - view[1] * u[0])
            if math.hypot(*cross) < PARALLEL_SINE:
                return "up", (f"{names['up']} {_vector(up)} is parallel to the view direction "
                              f"({names['target']} - {names['eye']}); give another {names['up']}")
    return None


def _vector(v) -> str:
    return "(" + ", ".join(f"{float(x):g}" for x in v) + ")"
