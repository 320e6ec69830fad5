"""Pinhole camera and default framing for the preview renderer.

World space is right-handed with z up. The camera sits at ``eye`` looking at ``target``; ``fov`` is
the vertical field of view in degrees. Pixel (i, j) (row i from the top, column j from the left) of a
W x H image is the ray through its centre, (j + 0.5, i + 0.5) in pixel units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mrtool.errors import UsageError
from mrtool.preview import PARALLEL_SINE, camera_problem

#: Default vertical field of view, degrees: a normal lens (about 50 mm on full frame).
DEFAULT_FOV = 40.0
#: Default viewing direction (from target towards eye) for solid meshes: front, slightly left, above.
DEFAULT_VIEW_DIR = (-0.45, -1.0, 0.7)
#: For the plane (a flat square facing +z) the default looks down at about 50 degrees from the
#: surface, steep enough to fill the frame and oblique enough to show parallax and silhouettes.
DEFAULT_PLANE_VIEW_DIR = (0.0, -0.85, 1.0)
#: Bounding-sphere margin: the mesh fills this fraction of the smaller image side.
FRAME_FILL = 0.92
#: Default light: (camera right, horizontal direction towards the viewer, world up) weights. From the
#: upper left and in front, so every face the default camera sees is lit (the cube's three faces
#: get n.l between 0.4 and 0.7) and shadows fall away from the light, to the lower right.
DEFAULT_LIGHT_CAMERA = (-1.0, 1.5, 1.3)
#: The plane is flat: its default camera frames its square, not its bounding sphere, this much
#: closer, so it fills the view.
PLANE_DIST_FACTOR = 0.74
#: A view closer than this to +-z (cosine) uses +y as the default up vector (the issue's rule).
UP_PARALLEL_COS = 0.999


def length(v) -> float:
    """|v|, without overflow or underflow for any finite vector: divided by its largest component
    first (the plain norm of a vector 1e-300 or 1e300 long underflows to 0 or overflows to inf,
    with numpy's warning)."""
    v = np.asarray(v, float)
    big = float(np.abs(v).max()) if v.size else 0.0
    return big * float(np.linalg.norm(v / big)) if big > 0.0 else 0.0


def unit(v, what: str) -> np.ndarray:
    """``v`` normalised (``--light``, ``--up``, a view direction); UsageError naming ``what`` when
    it is zero or not finite. Any finite non-zero vector has a direction (:func:`length`)."""
    v = np.asarray(v, float)
    if not np.all(np.isfinite(v)) or not np.any(v):
        raise UsageError(f"{what} ({', '.join(f'{x:g}' for x in v.tolist())}): must be a non-zero finite vector")
    return v / length(v)


@dataclass
class Camera:
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float
    width: int
    height: int

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(right, up, forward) unit vectors."""
        f = unit(self.target - self.eye, "--target minus --eye")
        r = np.cross(f, unit(self.up, "--up"))
        if np.linalg.norm(r) < PARALLEL_SINE:   # make_camera refuses this: a Camera made by hand
            raise UsageError(camera_problem(eye=self.eye, target=self.target, up=self.up)[1])
        r = r / np.linalg.norm(r)
        u = np.cross(r, f)
        return r, u, f

    def tan_half(self) -> tuple[float, float]:
        """tan(fov/2) vertically and horizontally (square pixels)."""
        ty = float(np.tan(np.radians(self.fov) / 2.0))
        return ty * self.width / self.height, ty

    def ray_directions(self, rows=None, cols=None) -> np.ndarray:
        """Unit world directions of the rays through pixel centres, (H, W, 3) (or given rows/cols)."""
        r, u, f = self.basis()
        tx, ty = self.tan_half()
        j = np.arange(self.width) + 0.5 if cols is None else np.asarray(cols, float) + 0.5
        i = np.arange(self.height) + 0.5 if rows is None else np.asarray(rows, float) + 0.5
        x = (2.0 * j / self.width - 1.0) * tx
        y = (1.0 - 2.0 * i / self.height) * ty
        if rows is None and cols is None:
            y, x = np.meshgrid(y, x, indexing="ij")
        d = f + x[..., None] * r + y[..., None] * u
        return d / np.linalg.norm(d, axis=-1, keepdims=True)


def default_up(eye, target) -> np.ndarray:
    f = unit(np.asarray(target, float) - np.asarray(eye, float), "--target minus --eye")
    return np.array([0.0, 1.0, 0.0]) if abs(f[2]) > UP_PARALLEL_COS else np.array([0.0, 0.0, 1.0])


def make_camera(mesh_centre, mesh_radius, width, height, *, eye=None, target=None, up=None,
                fov=None, plane=False) -> Camera:
    """A camera framing a bounding sphere, with any of eye / target / up / fov overridden."""
    fov = DEFAULT_FOV if fov is None else float(fov)
    refuse(fov=fov)   # before the default eye, which divides by sin(fov / 2)
    target = np.asarray(mesh_centre, float) if target is None else np.asarray(target, float)
    if eye is None:
        view = unit(DEFAULT_PLANE_VIEW_DIR if plane else DEFAULT_VIEW_DIR, "view direction")
        half = np.radians(fov) / 2.0
        # the bounding sphere must fit the narrower of the two half-angles
        half_min = min(half, np.arctan(np.tan(half) * width / height))
        dist = mesh_radius / np.sin(half_min) / FRAME_FILL
        if plane:
            dist *= PLANE_DIST_FACTOR
        eye = target + dist * view
    eye = np.asarray(eye, float)
    refuse(eye=eye, target=target, up=up)   # a zero up, an eye at the target, an up along the view
    up = default_up(eye, target) if up is None else unit(up, "--up")
    return Camera(eye, target, up, fov, int(width), int(height))


def refuse(**settings) -> None:
    """UsageError, in the command line's words, for a camera setting the renderer cannot use
    (mrtool.preview.camera_problem: the rules, also the recipe's)."""
    problem = camera_problem(**settings)
    if problem is not None:
        raise UsageError(problem[1])


def turn_about_up(v, degrees) -> np.ndarray:
    """``v`` turned about the world's up axis (+z) by ``degrees``, counter-clockwise seen from above."""
    a = np.radians(float(degrees))
    c, s = np.cos(a), np.sin(a)
    x, y, z = (float(t) for t in v)
    return np.array([c * x - s * y, s * x + c * y, z])


def default_light(cam: Camera) -> np.ndarray:
    """World direction towards the default light: upper left of the view, a little behind the viewer."""
    r, u, f = cam.basis()
    lx, lb, lz = DEFAULT_LIGHT_CAMERA
    z = np.array([0.0, 0.0, 1.0])
    fh = f - (f @ z) * z
    if np.linalg.norm(fh) < 1e-6:  # looking straight down or up: use the camera's own up instead
        fh = -u if f[2] < 0 else u
    fh = fh / np.linalg.norm(fh)
    rh = np.cross(fh, z)
    v = lx * rh - lb * fh + lz * z
    return v / np.linalg.norm(v)
