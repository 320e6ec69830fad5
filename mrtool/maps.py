"""The conventions in code (see docs/conventions.md).

* Texture space: s to the right (columns), t upwards (rows decrease); texel (row, col) has its centre
  at s = (col + 0.5) / W, t = 1 - (row + 0.5) / H. Every map tiles (toroidal).
* Depth d in [0, 1]: 0 at the polygon's surface, 1 deepest. Height h = 1 - d. The surface is
  z(s, t) = depth_scale * (1 - d(s, t)) in texture units (one tile is one unit wide).
* Normals: unit (x, y, z), z > 0, x along +s, y along +t (OpenGL, "Y+"). DirectX ("Y-") flips y and is
  converted at the file boundary. Files store each component as (c + 1) / 2.
* Packed relief texture: R = encoded x, G = encoded y, B = AO, A = depth; z = sqrt(max(0, 1 - x^2 - y^2)).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import MAX_DEPTH_SCALE, InputError, UsageError, check_depth_scale, check_number  # noqa: F401 (the depth-scale rule, re-exported)

# the packed layout's channel names and words, and the conventions, live in mrtool.io (the recipe
# reader uses them without numpy); mrtool.maps.RELIEF_CHANNELS etc. are the same objects
from .io import NORMAL_CONVENTIONS, RELIEF_CHANNELS, RELIEF_WORDS

KIND_COLOR = "color"
KIND_DEPTH = "depth"
KIND_HEIGHT = "height"
KIND_NORMAL = "normal"
KIND_AO = "ao"
KIND_RELIEF = "relief"
KIND_META_RELIEF = "meta-relief"
KIND_BENT_NORMAL = "bent-normal"
KIND_HORIZON = "horizon"
KIND_CURVATURE = "curvature"
KIND_AOV = "aov"

#: What a file of each mrtool:kind holds, for the message that refuses one given in the wrong place.
KIND_WORDS = {
    KIND_COLOR: "a colour image", KIND_DEPTH: "a depth map", KIND_HEIGHT: "a height map",
    KIND_NORMAL: "a normal map", KIND_AO: "an AO map", KIND_RELIEF: "a packed relief texture",
    KIND_META_RELIEF: "a meta-relief texture", KIND_AOV: "a preview's AOV channels",
    KIND_BENT_NORMAL: "a bent normal map", KIND_HORIZON: "a horizon map", KIND_CURVATURE: "a curvature mask",
}
#: The kinds each input role takes. A packed relief texture holds a normal (RG), an AO (B) and a
#: depth (A), so it stands in for any of the three.
RELIEF_KINDS = (KIND_RELIEF, KIND_META_RELIEF)
DEPTH_KINDS = (KIND_DEPTH, KIND_HEIGHT) + RELIEF_KINDS
NORMAL_KINDS = (KIND_NORMAL,) + RELIEF_KINDS
AO_KINDS = (KIND_AO,) + RELIEF_KINDS
#: What a preview may show as its colour texture: a colour photo, or a grey mask shown as albedo
#: (an AO or curvature mask on the model is a look artists ask for). A packed relief, a normal
#: map or a horizon map holds vectors and angles, never a colour: given as one, it is a mistake.
ALBEDO_KINDS = (KIND_COLOR, KIND_DEPTH, KIND_HEIGHT, KIND_AO, KIND_CURVATURE)
ALBEDO_WORDS = "a colour texture (or a grey mask: depth, height, AO, curvature)"


def check_kind(image, accepted, role: str):
    """The mrtool:kind ``image`` records, or None when it records none.

    A recorded kind is what mrtool wrote, so it is believed: one outside ``accepted`` is an
    InputError naming the file, what it holds and ``role`` (what was expected, e.g. "a depth map").
    Files without mrtool metadata are taken at the caller's word (docs/conventions.md, Metadata).
    """
    kind = image.metadata.get("kind")
    if kind is None or kind in accepted:
        return kind
    holds = KIND_WORDS.get(kind, f"a {kind} file")
    raise InputError(f"{image.path}: records mrtool:kind = {kind} ({holds}), but {role} is expected here")


OPENGL = "opengl"
DIRECTX = "directx"
CONVENTIONS = NORMAL_CONVENTIONS   # (OPENGL, DIRECTX): the values mrtool:normal_convention may hold



#: A 3-channel image whose channels never differ by more than this is a grey map saved as RGB
#: (JPEG chroma noise stays within a few 8-bit steps).
GREY_AS_RGB_TOLERANCE = 8 / 255




def check_convention(name: str, option: str = "--green") -> str:
    if name not in CONVENTIONS:
        raise UsageError(f"{option} {name!r}: use 'opengl' (Y+: Blender, Godot, Unity) or 'directx' (Y-: Unreal)")
    return name


def encode_normal(n: np.ndarray) -> np.ndarray:
    """Components in [-1, 1] -> stored values in [0, 1]: (c + 1) / 2."""
    return ((np.asarray(n, dtype=np.float32) + 1.0) * 0.5).astype(np.float32)


def z_from_xy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The positive z of a unit normal from x and y: sqrt(max(0, 1 - x^2 - y^2))."""
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float32)
    return np.sqrt(np.maximum(0.0, 1.0 - x * x - y * y)).astype(np.float32)


#: Vectors per block of :func:`normalize` and :func:`normals_from_slopes`: their float64 scratch
#: stays within a few MiB. At 4096 x 4096 one pass held 0.8 GB (normalize) and 1.2 GB
#: (normals_from_slopes) of float64 temporaries; blocked, 1.7 -> 0.7 s and 2.9 -> 1.2 s of CPU.
VECTOR_BLOCK = 1 << 16


def normalize(n: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis; a zero vector becomes (0, 0, 1) (flat), never NaN.

    Each vector is divided by its length in float64 and rounded to float32, a block of
    VECTOR_BLOCK vectors at a time (the same values whatever the block)."""
    n = np.asarray(n, dtype=np.float32)
    out = np.empty(n.shape, np.float32)
    flat_n, flat_out = n.reshape(-1, n.shape[-1]), out.reshape(-1, n.shape[-1])
    for start in range(0, flat_n.shape[0], VECTOR_BLOCK):
        block = flat_n[start:start + VECTOR_BLOCK]
        length = np.sqrt(np.sum(block.astype(np.float64) ** 2, axis=-1, keepdims=True))
        flat_out[start:start + VECTOR_BLOCK] = np.where(length > 1e-12, block / np.maximum(length, 1e-12), 0.0)
        flat = length[..., 0] <= 1e-12
        if np.any(flat):
            flat_out[start:start + VECTOR_BLOCK][flat] = (0.0, 0.0, 1.0)
    return out


def decode_normal(enc: np.ndarray) -> np.ndarray:
    """Stored values ((..., 2|3|4), in [0, 1]) -> unit normals (..., 3), in the file's convention.

    With two channels (or a packed texture) z is recovered from x and y. With three, the stored z is
    used and the vector renormalised (8-bit storage is not exactly unit length); a stored z <= 0 (an
    invalid tangent-space normal) is replaced by the recovered one.
    """
    enc = np.asarray(enc, dtype=np.float32)
    if enc.ndim < 1 or enc.shape[-1] < 2:
        raise InputError(f"a normal map needs at least 2 channels, got shape {enc.shape}")
    x = enc[..., 0] * 2.0 - 1.0
    y = enc[..., 1] * 2.0 - 1.0
    if enc.shape[-1] == 3:
        z = enc[..., 2] * 2.0 - 1.0
        z = np.where(z > 0.0, z, z_from_xy(np.clip(x, -1, 1), np.clip(y, -1, 1)))
        return normalize(np.stack([x, y, z], axis=-1))
    z = z_from_xy(x, y)
    return normalize(np.stack([x, y, z], axis=-1))


def convert_convention(n: np.ndarray, src: str, dst: str) -> np.ndarray:
    """OpenGL <-> DirectX: the two differ only in the sign of y."""
    check_convention(src)
    check_convention(dst)
    n = np.array(n, dtype=np.float32, copy=True)
    if src != dst:
        n[..., 1] = -n[..., 1]
    return n


def input_convention(image, given: str | None = None, option: str = "--green") -> tuple[str, str | None]:
    """The green convention to read a normal map (or packed relief) ``image`` with, and a warning
    or None.

    ``given``: what the user said (``option``), None when nothing was. As a recorded kind is
    believed (conventions, Metadata), so is a recorded ``mrtool:normal_convention`` when nothing is
    given; a file that records none is OpenGL. A given convention that contradicts the record is
    used, with a warning that names both (the user may know better: a file edited elsewhere)."""
    recorded = image.metadata.get("normal_convention")
    recorded = recorded if recorded in CONVENTIONS else None
    if given is None:
        return recorded or OPENGL, None
    check_convention(given, option)
    if recorded is not None and recorded != given:
        return given, (f"{image.path} records mrtool:normal_convention {recorded} but {option} {given} was given; "
                       f"the relief may come out wrong (pass {option} {recorded}, or leave it out)")
    return given, None


def normal_pixels(image) -> np.ndarray:
    """(H, W, 3) unit normals, in the file's own convention, of a normal map file (RGB, or RGBA
    whose A is not normal data, or RG with z recovered) or a packed relief (RG; B is AO there).
    InputError for another recorded kind, fewer than 2 channels, or NaN/Inf."""
    from .io import check_finite

    check_kind(image, NORMAL_KINDS, "a normal map (or a packed relief texture, whose RG it reads)")
    px = image.pixels
    if px.shape[2] < 2:
        raise InputError(f"{image.path}: has {px.shape[2]} channel ({', '.join(image.channels)}); a normal map "
                         "needs at least R and G (encoded x and y)")
    if image.metadata.get("kind") in RELIEF_KINDS or px.shape[2] == 2:
        enc = px[..., :2]  # packed: B is AO, z is recovered from x and y
    else:
        enc = px[..., :3]  # RGB normal; a fourth channel (often height, as in nexuiz) is not normal data
    check_finite(enc, image.path)
    return decode_normal(enc)


def normals_from_image(image, given: str | None = None, option: str = "--green") -> tuple[np.ndarray, str, str | None]:
    """A normal map file read for computing: (unit OpenGL normals (H, W, 3) float32, the convention
    it was read in, a warning or None), by :func:`input_convention` and :func:`normal_pixels`."""
    convention, warning = input_convention(image, given, option)
    n = np.asarray(convert_convention(normal_pixels(image), convention, OPENGL), np.float32)
    return n, convention, warning


def height_to_depth(h: np.ndarray) -> np.ndarray:
    """Height (white = high) -> depth (0 = top): d = 1 - h."""
    return (1.0 - np.asarray(h, dtype=np.float32)).astype(np.float32)


def depth_to_height(d: np.ndarray) -> np.ndarray:
    """Depth -> height: h = 1 - d."""
    return (1.0 - np.asarray(d, dtype=np.float32)).astype(np.float32)


def pack_relief(normal: np.ndarray, ao: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(H, W, 3) unit OpenGL normals, (H, W) AO and (H, W) depth -> (H, W, 4) RGBA in [0, 1]."""
    normal = np.asarray(normal, dtype=np.float32)
    ao = np.asarray(ao, dtype=np.float32)
    depth = np.asarray(depth, dtype=np.float32)
    if normal.ndim != 3 or normal.shape[2] != 3:
        raise InputError(f"normals must be (H, W, 3), got {normal.shape}")
    hw = normal.shape[:2]
    for name, arr in (("AO", ao), ("depth", depth)):
        if arr.shape != hw:
            raise InputError(f"{name} map is {arr.shape[1]}x{arr.shape[0]} but the normal map is {hw[1]}x{hw[0]}")
    out = np.empty(hw + (4,), dtype=np.float32)
    out[..., 0:2] = encode_normal(normal[..., 0:2])
    out[..., 2] = np.clip(ao, 0.0, 1.0)
    out[..., 3] = np.clip(depth, 0.0, 1.0)
    return out


def unpack_relief(rgba: np.ndarray, *, normals: bool = True) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """(H, W, 4) packed texture -> (unit OpenGL normals (H, W, 3), AO (H, W), depth (H, W)).
    ``normals`` False: None for them, not decoded (38 % of ``unpack --depth``'s time at 4096)."""
    rgba = np.asarray(rgba, dtype=np.float32)
    if rgba.ndim != 3 or rgba.shape[2] != 4:
        raise InputError(f"a packed relief texture has 4 channels (RGBA), got shape {rgba.shape}")
    return decode_normal(rgba[..., 0:2]) if normals else None, rgba[..., 2].copy(), rgba[..., 3].copy()


def check_unit_range(values, where: str, what: str, meaning: str) -> None:
    """InputError unless every value lies in [0, 1], the range of every map mrtool reads but
    normals: "WHERE: WHAT values span [LO, HI]; MEANING lies in [0, 1]" (what is a depth map's,
    an AO map's, a horizon map's?). The one wording of the check the readers share."""
    lo, hi = float(np.min(values)), float(np.max(values))
    if lo < 0.0 or hi > 1.0:
        raise InputError(f"{where}: {what} values span [{lo:.4g}, {hi:.4g}]; {meaning} lies in [0, 1]")


def check_relief_image(image, needed_by: str, hint: str = "") -> None:
    """InputError unless ``image`` can be read as a packed relief texture: a relief kind (or none)
    and four channels. ``needed_by`` says who wants one ("a layer", "unpack")."""
    check_kind(image, RELIEF_KINDS, f"{RELIEF_WORDS} for {needed_by}")
    if image.pixels.shape[2] != len(RELIEF_CHANNELS):
        raise InputError(f"{image.path}: has channels {', '.join(image.channels)}; {needed_by} needs "
                         f"{RELIEF_WORDS}{hint}")


def relief_from_image(image, *, normals: bool = True) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """A packed relief texture read from a file -> (unit OpenGL normals, AO, depth).

    The normals are brought from the convention the file records (``mrtool:normal_convention``,
    OpenGL when absent) to OpenGL, the one every computation uses. InputError for an unknown one.
    ``normals`` False: None for them, not decoded (:func:`unpack_relief`).
    """
    conv = image.metadata.get("normal_convention", OPENGL)
    if conv not in CONVENTIONS:
        raise InputError(f"{image.path}: unknown normal convention {conv!r} in its metadata")
    normal, ao, depth = unpack_relief(image.pixels, normals=normals)
    return (convert_convention(normal, conv, OPENGL) if normals else None), ao, depth


def texel_centres(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(s, t) of every texel centre, each (H, W) float64: s = (col + 0.5) / W, t = 1 - (row + 0.5) / H."""
    s = (np.arange(width, dtype=np.float64) + 0.5) / width
    t = 1.0 - (np.arange(height, dtype=np.float64) + 0.5) / height
    return np.broadcast_to(s[None, :], (height, width)), np.broadcast_to(t[:, None], (height, width))


# ----------------------------------------------------------------------------- slopes and normals
# One home for depth -> slopes -> normals and back. The surface is z(s, t) = depth_scale * (1 - d);
# its slopes are p = dz/ds, q = dz/dt (texture-space units: tile widths per tile width) and its
# unit OpenGL normal is normalize(-p, -q, 1); conversely p = -x / z, q = -y / z.

#: The one clamp of ``slopes_from_normals``: a normal tilted further than this from the texture
#: plane's normal (degrees) gives the slope of this angle, tan(89 deg) = 57.3. At z -> 0 the slope
#: is unbounded; a 16-bit normal map resolves about 89.5 degrees and an 8-bit one about 83 before
#: it reaches x = 1 (90 degrees), so nothing a file can hold is lost below the clamp.
MAX_SLOPE_ANGLE_DEG = 89.0


def depth_slopes(depth: np.ndarray, depth_scale: float, *, wrap: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Slopes (p, q) = (dz/ds, dz/dt) of z = depth_scale * (1 - d), each (H, W) float64.

    Central differences: one texel is 1/W along s and 1/H along t; t grows upwards, i.e. towards
    row - 1. wrap=True wraps around the tile (the derivative ``mrtool.integrate`` inverts);
    wrap=False uses one-sided differences at the borders, for photos that do not tile. Central
    differences are exact on linear ramps and beat Sobel/Scharr on smooth maps (docs/derive.md).
    """
    d = np.asarray(depth, dtype=np.float64)
    h, w = d.shape
    if wrap:
        dd_ds = (np.roll(d, -1, axis=1) - np.roll(d, 1, axis=1)) * (w / 2.0)
        dd_dt = (np.roll(d, 1, axis=0) - np.roll(d, -1, axis=0)) * (h / 2.0)
        return -depth_scale * dd_ds, -depth_scale * dd_dt
    z = depth_scale * (1.0 - d)
    p = np.gradient(z, axis=1) * w if w > 1 else np.zeros_like(z)
    q = -np.gradient(z, axis=0) * h if h > 1 else np.zeros_like(z)
    return p, q


def normals_from_slopes(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Unit OpenGL normals (..., 3) float32 of slopes p = dz/ds, q = dz/dt: normalize(-p, -q, 1).

    Stable for any finite slope (huge slopes give horizontal normals, never NaN).
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.shape != q.shape:
        p, q = np.broadcast_arrays(p, q)
    out = np.empty(p.shape + (3,), np.float32)
    flat_p, flat_q, flat_out = p.reshape(-1), q.reshape(-1), out.reshape(-1, 3)
    # in blocks of VECTOR_BLOCK texels (its comment: the float64 scratch stays small); every
    # texel's arithmetic is the same
    for start in range(0, flat_p.shape[0], VECTOR_BLOCK):
        bp, bq = flat_p[start:start + VECTOR_BLOCK], flat_q[start:start + VECTOR_BLOCK]
        # Divide by the largest component first so that huge slopes cannot overflow the square.
        m = np.maximum(np.maximum(np.abs(bp), np.abs(bq)), 1.0)
        n = np.stack([-bp / m, -bq / m, 1.0 / m], axis=-1)
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        flat_out[start:start + VECTOR_BLOCK] = n
    return out


def slopes_from_normals(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slopes (p, q) = (dz/ds, dz/dt) = (-x / z, -y / z) of the surface whose normals are ``normal``.

    normal: (H, W, 3) OpenGL tangent-space normals, not necessarily unit length. A normal steeper
    than ``MAX_SLOPE_ANGLE_DEG`` (z <= 0 included) gives that angle's slope along its own azimuth;
    a zero normal (0, 0, 0) reads as flat. Returns two (H, W) float64 arrays. The inverse of
    ``normals_from_slopes`` for normals within the clamp.
    """
    n = np.asarray(normal, dtype=np.float64)
    if n.ndim != 3 or n.shape[2] != 3:
        raise UsageError(f"normals must have shape (H, W, 3), got {n.shape}")
    if not np.all(np.isfinite(n)):
        raise InputError("the normal map holds NaN or infinite values")
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    # Clamp the elevation: z >= horiz * cot(max angle); a zero normal (0, 0, 0) reads as flat.
    zmin = np.hypot(x, y) / math.tan(math.radians(MAX_SLOPE_ANGLE_DEG))
    z = np.maximum(z, zmin)
    z = np.where(z > 0.0, z, 1.0)
    return -x / z, -y / z


def normals_from_depth(depth: np.ndarray, depth_scale: float, *, wrap: bool = True) -> np.ndarray:
    """Unit OpenGL normals (H, W, 3) float32 of the depth surface: normalize(-dz/ds, -dz/dt, 1),
    the slopes of ``depth_slopes`` (wrapped unless wrap=False)."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise InputError(f"a depth map is (H, W), got shape {depth.shape}")
    depth_scale = check_depth_scale(depth_scale)
    return normals_from_slopes(*depth_slopes(depth, depth_scale, wrap=wrap))


def depth_layout(image) -> str | None:
    """Where a depth (or height) map file keeps its depth without --channel: "grey" (one channel),
    "alpha" (A of four channels, or of a packed relief), "grey+alpha" (the grey of two), "grey as RGB"
    (three equal channels, as JPEG height maps are saved), or None (colour: no depth to read)."""
    px = image.pixels
    n = px.shape[2]
    if n == 1:
        return "grey"
    if n == 4 or image.metadata.get("kind") in (KIND_RELIEF, KIND_META_RELIEF):
        return "alpha"
    if n == 2 and image.channels[1] == "A":
        return "grey+alpha"
    if n == 3 and float(np.ptp(px, axis=2).max()) <= GREY_AS_RGB_TOLERANCE:
        return "grey as RGB"
    return None


def depth_from_image(image, *, channel: str | None = None, height: bool = False) -> np.ndarray:
    """The (H, W) float32 depth in [0, 1] an image holds.

    A grey map gives its one channel; a packed relief texture (4 channels) its A channel; ``channel``
    names another. ``height=True``, or metadata kind ``height``, converts h -> 1 - h (``height=True``
    on a file that records a depth kind is a UsageError: it would turn the relief over). Values are
    checked for NaN/Inf and for the [0, 1] range float files may violate; without ``channel``, a
    file that records another kind (an AO map, a horizon map...) is refused (``check_kind``).
    """
    from .io import check_finite

    if channel is None:  # a channel named by the user is read whatever the file holds
        check_kind(image, DEPTH_KINDS, "a depth map (grey, or the A of a packed relief texture; "
                                       "--channel reads any channel where a command has it)")
        recorded = image.metadata.get("kind")
        if height and recorded in (KIND_DEPTH, KIND_RELIEF, KIND_META_RELIEF):   # it was turned over silently
            raise UsageError(f"{image.path}: records mrtool:kind = {recorded} ({KIND_WORDS[recorded]}, white = "
                             "deep), but it was given as a height map (white = high: --height, or a recipe's "
                             "height key); give it as a depth map")
    layout = None if channel is not None else depth_layout(image)
    if channel is not None:
        plane = image.channel(channel)
    elif layout == "grey":
        plane = image.pixels[:, :, 0]
    elif layout == "alpha":
        plane = image.channel("A") if "A" in image.channels else image.pixels[:, :, -1]
    elif layout == "grey+alpha":
        plane = image.pixels[:, :, 0]
        if float(image.pixels[:, :, 1].min()) < 1.0:   # a cut-out mask: say that it goes unused
            import warnings

            from .errors import MrtoolWarning

            warnings.warn(MrtoolWarning(
                f"{image.path}: its alpha channel is not used (the depth is its grey channel): where it is "
                "cut out, whatever grey lies under alpha 0 is read as depth"), stacklevel=2)
    elif layout == "grey as RGB":
        plane = image.pixels.mean(axis=2)  # a grey map saved as RGB (common for JPEG height maps)
    else:
        raise InputError(
            f"{image.path}: {image.pixels.shape[2]} channels ({', '.join(image.channels)}); a depth map is grey "
            f"or a packed relief texture (depth in A); pick one with --channel"
        )
    check_finite(plane, image.path)
    check_unit_range(plane, image.path, "depth", "depth (0 = top, 1 = deepest)")
    plane = np.ascontiguousarray(plane, dtype=np.float32)
    if height or image.metadata.get("kind") == KIND_HEIGHT:
        plane = height_to_depth(plane)
    return plane


def periodic_component(image: np.ndarray) -> np.ndarray:
    """What ``mrtool make-tileable`` writes: the periodic part p of the periodic-plus-smooth
    decomposition u = p + s of an image that does not tile (L. Moisan, "Periodic plus smooth
    image decomposition", J. Math. Imaging Vis. 39(2), 2011), with the borders' mean jumps taken
    away by a plane.

    ``image``: (H, W) or (H, W, C) float, any range; every channel is treated alike. Moisan's p is
    the one image whose wrapped (periodic) discrete Laplacian equals the *free* Laplacian of u, the
    one that uses only the neighbours inside the image, and whose mean is u's: s = u - p is smooth
    (harmonic inside the image) and largest at the borders, which is where it takes the jump away.
    But the part of the jump that is the same all along a border (a lighting gradient, a slope)
    it only spreads: a ramp of slope g comes out a sawtooth of slope g / N that still jumps by
    (1 - 1/N) of the old jump at the border (N texels along it), and its seam score stays what it
    was (a pure ramp's stays N - 1). So here s takes that mean part away as a plane instead, the
    ramp across the map that jumps by the mean of the border's jump (harmonic too): a ramp comes
    out flat, and the rest of the jump is spread as in Moisan's. Equivalently p = P(u) - P(R) +
    mean(R), with P Moisan's periodic component and R that plane (tests/naive/tileable.py). A map
    that already tiles changes near its borders too (their ordinary jump is taken away as well), so
    use it only on maps that do not tile.

    Solved exactly in the Fourier domain: s's transform is that of the border image v (the jump
    across each border, on both sides of it) over the periodic Laplacian's eigenvalues
    2 cos(2 pi q / H) + 2 cos(2 pi r / W) - 4, with s's mean 0 and without the frequencies along
    each border's mean (row q = 0, column r = 0 of the spectrum: the plane's part). v lives on the
    four border lines only, so its transform is two outer products of 1-D transforms, and one
    inverse 2-D transform per channel is the whole cost (2.5 s CPU for a 4096 x 4096 RGB photo).
    Returns float32 of ``image``'s shape; its values may leave u's range by up to the border's jump
    (the caller decides whether to clip).
    """
    u = np.asarray(image)
    if u.ndim not in (2, 3) or u.shape[0] < 1 or u.shape[1] < 1:
        raise InputError(f"an image is (H, W) or (H, W, C), got shape {u.shape}")
    planes = u[:, :, None] if u.ndim == 2 else u
    h, w = planes.shape[:2]
    q = np.arange(h, dtype=np.float64)[:, None]
    r = np.arange(w // 2 + 1, dtype=np.float64)[None, :]
    eigen = 2.0 * np.cos(2.0 * np.pi * q / h) + 2.0 * np.cos(2.0 * np.pi * r / w) - 4.0
    eigen[0, 0] = 1.0  # the mean: s has none (set to 0 below), so p keeps u's
    # v = a(col) on row 0 and -a on row H-1 (a = the jump down across the top/bottom border), plus
    # b(row) on column 0 and -b on column W-1: its transform is A(r) (1 - e^(2 pi i q / H)) +
    # B(q) (1 - e^(2 pi i r / W)), A and B the 1-D transforms of a and b. Column r = 0 of it is
    # A(0)'s alone (the top/bottom jump's mean), row q = 0 B(0)'s: the plane takes those.
    row_factor = (1.0 - np.exp(2j * np.pi * q / h))
    col_factor = (1.0 - np.exp(2j * np.pi * r / w))
    # the plane, centred (mean 0): rises by 1 from the first row to the last, and column likewise
    down = (np.arange(h, dtype=np.float64) - (h - 1) / 2.0) / max(h - 1, 1)
    across = (np.arange(w, dtype=np.float64) - (w - 1) / 2.0) / max(w - 1, 1)
    out = np.empty(planes.shape, dtype=np.float32)
    for c in range(planes.shape[2]):  # one channel at a time: float64 scratch of a plane, not of all
        x = planes[:, :, c]
        jump_t = x[-1, :].astype(np.float64) - x[0, :]
        jump_s = x[:, -1].astype(np.float64) - x[:, 0]
        spectrum = np.fft.rfft(jump_t)[None, :] * row_factor + np.fft.fft(jump_s)[:, None] * col_factor
        spectrum /= eigen
        spectrum[:, 0] = 0.0
        spectrum[0, :] = 0.0
        smooth = np.fft.irfft2(spectrum, s=(h, w))
        smooth += jump_t.mean() * down[:, None]
        smooth += jump_s.mean() * across[None, :]
        out[:, :, c] = x - smooth
    return out[:, :, 0] if u.ndim == 2 else out
