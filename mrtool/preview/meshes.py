"""Meshes for the preview renderer: plane, cube, sphere, torus, the Utah teapot, arrays from OBJ files.

Every mesh is a :class:`Mesh` of plain numpy arrays, world space right-handed with z up:

- ``positions`` (V, 3) float64 world coordinates,
- ``uv`` (V, 2) float64 texture coordinates (s, t) before ``--tile`` is applied,
- ``tangents`` (V, 3) float64: dP/ds, world units per texture unit (not normalised: its length is
  the texture's scale on the surface, which sets the relief's physical depth),
- ``bitangents`` (V, 3) float64: dP/dt, likewise,
- ``normals`` (V, 3) float64 unit outward normals,
- ``triangles`` (F, 3) int32 vertex indices.

Texture coordinates follow the project's convention (s to the right, t upwards), and each mesh is
built so that its frame is right-handed seen from outside (dP/ds x dP/dt points along the outward
normal): a texture is never mirrored on the surface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mrtool.choices import BUILTIN_MESHES as _BUILTIN_MESHES
from mrtool.errors import InputError, UsageError

#: Built-in mesh names accepted by ``--mesh`` (anything else must be an ``.obj`` path; the list
#: is mrtool.choices', where the command line and recipes read it).
BUILTIN_MESHES = _BUILTIN_MESHES

#: Grid resolution of the analytic meshes (quads per side / around). The relief is traced per pixel,
#: so these only shape the silhouette; 96 segments keep the sphere's outline smooth at 1024 pixels.
SPHERE_SEGMENTS = 96
TORUS_SEGMENTS = (96, 48)
#: Teapot: quads per Bezier patch side (32 patches, 16x16 quads each: 16384 triangles).
TEAPOT_PATCH_STEPS = 16
#: Twice the texture-space area below which a triangle has no texture frame (its dP/ds, dP/dt would
#: divide by it): far below one texel of a 16384-texel map (3.7e-9), far above rounding.
UV_AREA_EPS = 1e-14
#: Torus radii (major, minor) so that the torus fits the unit cube like the other meshes.
TORUS_RADII = (0.35, 0.15)


@dataclass
class Mesh:
    positions: np.ndarray
    uv: np.ndarray
    tangents: np.ndarray
    bitangents: np.ndarray
    normals: np.ndarray
    triangles: np.ndarray
    name: str = ""
    #: Triangles whose texture coordinates cover no area (all three on one point or one line): they
    #: have no texture frame of their own (OBJ meshes only; see :func:`tangent_frames`).
    flat_uv_triangles: int = 0

    def bounds(self) -> tuple[np.ndarray, float]:
        """Centre and radius of a bounding sphere (centre of the bounding box)."""
        lo = self.positions.min(axis=0)
        hi = self.positions.max(axis=0)
        centre = 0.5 * (lo + hi)
        radius = float(np.sqrt(((self.positions - centre) ** 2).sum(axis=1).max()))
        return centre, max(radius, 1e-9)


def _normalise(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _grid_triangles(nu: int, nv: int, offset: int = 0) -> np.ndarray:
    """Two triangles per quad of an (nv+1) x (nu+1) vertex grid stored row-major (v major)."""
    i, j = np.meshgrid(np.arange(nv), np.arange(nu), indexing="ij")
    a = (i * (nu + 1) + j).ravel() + offset
    b = a + 1
    c = a + (nu + 1)
    d = c + 1
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.int32)


def plane() -> Mesh:
    """The unit square [-0.5, 0.5]^2 at z = 0 facing +z; (s, t) = (x + 0.5, y + 0.5)."""
    p = np.array([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [-0.5, 0.5, 0.0], [0.5, 0.5, 0.0]])
    uv = p[:, :2] + 0.5
    ones = np.ones((4, 1))
    return Mesh(
        positions=p,
        uv=uv,
        tangents=ones * [1.0, 0.0, 0.0],
        bitangents=ones * [0.0, 1.0, 0.0],
        normals=ones * [0.0, 0.0, 1.0],
        triangles=_grid_triangles(1, 1),
        name="plane",
    )


def cube() -> Mesh:
    """The cube [-0.5, 0.5]^3; every face carries the whole texture, upright seen from outside."""
    # (normal, tangent = dP/ds, bitangent = dP/dt) per face, chosen right-handed (T x B = N).
    faces = [
        ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
        ((0, 0, -1), (1, 0, 0), (0, -1, 0)),
        ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
        ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
        ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
        ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ]
    pos, uv, tan, bit, nor, tri = [], [], [], [], [], []
    for k, (n, t, b) in enumerate(faces):
        n, t, b = (np.array(x, float) for x in (n, t, b))
        for s, tt in ((0, 0), (1, 0), (0, 1), (1, 1)):
            pos.append(0.5 * n + (s - 0.5) * t + (tt - 0.5) * b)
            uv.append((s, tt))
            tan.append(t)
            bit.append(b)
            nor.append(n)
        tri.append(_grid_triangles(1, 1, offset=4 * k))
    return Mesh(
        np.array(pos), np.array(uv, float), np.array(tan), np.array(bit), np.array(nor),
        np.concatenate(tri), name="cube",
    )


def sphere(segments: int = SPHERE_SEGMENTS) -> Mesh:
    """Sphere of radius 0.5 at the origin. s = 2 * longitude / (2 pi) (two tiles around, so texels
    are square at the equator), t = latitude from the south pole (0) to the north pole (1)."""
    nu, nv = segments, segments // 2
    s = np.linspace(0.0, 2.0, nu + 1)
    t = np.linspace(0.0, 1.0, nv + 1)
    tt, ss = np.meshgrid(t, s, indexing="ij")
    phi = np.pi * ss  # longitude, 2 tiles = 2 pi
    theta = np.pi * (tt - 0.5)  # latitude
    r = 0.5
    cp, sp, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    p = np.stack([r * ct * cp, r * ct * sp, r * st], -1)
    dps = np.stack([-r * ct * sp, r * ct * cp, 0 * ct], -1) * np.pi
    dpt = np.stack([-r * st * cp, -r * st * sp, r * ct], -1) * np.pi
    n = np.stack([ct * cp, ct * sp, st], -1)
    return Mesh(
        p.reshape(-1, 3), np.stack([ss, tt], -1).reshape(-1, 2), dps.reshape(-1, 3),
        dpt.reshape(-1, 3), n.reshape(-1, 3), _grid_triangles(nu, nv), name="sphere",
    )


def torus(segments: tuple[int, int] = TORUS_SEGMENTS, radii: tuple[float, float] = TORUS_RADII) -> Mesh:
    """Torus around z. s runs around the major circle (3 tiles), t around the tube (1 tile), so the
    texture's aspect is close to square on the outer side."""
    (nu, nv), (big, small) = segments, radii
    s = np.linspace(0.0, 3.0, nu + 1)
    t = np.linspace(0.0, 1.0, nv + 1)
    tt, ss = np.meshgrid(t, s, indexing="ij")
    phi = 2 * np.pi * ss / 3.0
    psi = 2 * np.pi * tt
    cp, sp, cq, sq = np.cos(phi), np.sin(phi), np.cos(psi), np.sin(psi)
    ring = big + small * cq
    p = np.stack([ring * cp, ring * sp, small * sq], -1)
    dps = np.stack([-ring * sp, ring * cp, 0 * cp], -1) * (2 * np.pi / 3.0)
    dpt = np.stack([-small * sq * cp, -small * sq * sp, small * cq], -1) * (2 * np.pi)
    n = np.stack([cq * cp, cq * sp, sq], -1)
    return Mesh(
        p.reshape(-1, 3), np.stack([ss, tt], -1).reshape(-1, 2), dps.reshape(-1, 3),
        dpt.reshape(-1, 3), n.reshape(-1, 3), _grid_triangles(nu, nv), name="torus",
    )


def _bernstein(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Bernstein basis and its derivative at x, shapes (len(x), 4)."""
    x = np.asarray(x, float)[:, None]
    y = 1.0 - x
    b = np.concatenate([y**3, 3 * x * y**2, 3 * x**2 * y, x**3], 1)
    db = np.concatenate([-3 * y**2, 3 * y**2 - 6 * x * y, 6 * x * y - 3 * x**2, 3 * x**2], 1)
    return b, db


#: The Utah teapot's patches in the order of mrtool/data/teapot_bezier.json (Newell's order), as
#: surfaces of revolution about z: each ring of 4 patches has u running around the axis and v along
#: the profile; a chain lists its rings from where t = 0 starts, with the patch side (v = 0 or 1)
#: each ring starts from. Body: bottom (from its centre), lower body, upper body, rim (from the
#: outside over the lip). Lid: from its edge up to the knob's tip.
TEAPOT_CHAINS = (
    (((28, 29, 30, 31), 0), ((8, 9, 10, 11), 1), ((4, 5, 6, 7), 1), ((0, 1, 2, 3), 1)),
    (((24, 25, 26, 27), 1), ((20, 21, 22, 23), 1)),
)
#: Tubes (not about z): handle (upper, then lower part) and spout (body end, then tip), each part
#: two patches mirrored across y = 0, one param around the tube, the other along it.
TEAPOT_TUBES = (((12, 13), (14, 15)), ((16, 17), (18, 19)))
#: Texture tiles around the teapot's body (one per quarter turn: patch borders fall on whole tiles,
#: so the periodic texture meets itself without a seam) and around a tube.
TEAPOT_TILES_AROUND = 4
TUBE_TILES_AROUND = 1


def _bezier_eval(cp, u, v):
    """Points, dP/du and dP/dv of one patch (4, 4, 3) at parameter arrays u, v (same shape)."""
    bu, dbu = _bernstein(np.ravel(u))
    bv, dbv = _bernstein(np.ravel(v))
    p = np.einsum("ni,nj,ijk->nk", bv, bu, cp)
    du = np.einsum("ni,nj,ijk->nk", bv, dbu, cp)
    dv = np.einsum("ni,nj,ijk->nk", dbv, bu, cp)
    return p, du, dv


def _curve_length(cp, along_u: bool, at: float = 0.5, n: int = 129) -> float:
    """Length of the iso-curve of a patch along u (v = at) or along v (u = at)."""
    x = np.linspace(0.0, 1.0, n)
    y = np.full(n, at)
    p = _bezier_eval(cp, x, y)[0] if along_u else _bezier_eval(cp, y, x)[0]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def teapot_uv_maps(patches: np.ndarray) -> np.ndarray:
    """Per patch, the affine map (s, t) = A @ (u, v, 1), shape (P, 2, 3): continuous, upright texture
    coordinates across the Utah teapot's patches (docs/preview.md).

    Body and lid: s runs counter-clockwise around z, TEAPOT_TILES_AROUND tiles a turn; t runs up the
    profile (from the bottom's centre to the rim, from the lid's edge to the knob), in units of the
    widest ring's quarter turn, so texels are square where the body is widest. Handle and spout:
    s around the tube (TUBE_TILES_AROUND tiles), t along it in units of the tube's girth. Within a
    patch (s, t) is affine in (u, v), so the exact patch derivatives give the exact tangent frame.
    """
    cp = np.asarray(patches, float).reshape(-1, 4, 4, 3)
    maps = np.zeros((cp.shape[0], 2, 3))
    done = np.zeros(cp.shape[0], bool)
    quarter = TEAPOT_TILES_AROUND / 4.0
    for chain in TEAPOT_CHAINS:
        widest = max(float(np.hypot(cp[i][..., 0], cp[i][..., 1]).max()) for ring, _ in chain for i in ring)
        unit = 0.5 * np.pi * widest  # a quarter turn of the widest ring
        t0 = 0.0
        for ring, start in chain:
            span = max(_curve_length(cp[i], along_u=False) for i in ring) / unit
            for i in ring:
                # azimuths of the u = 0 and u = 1 edges (at v = 1/2: never on the axis)
                pts = _bezier_eval(cp[i], np.array([0.0, 1.0]), np.array([0.5, 0.5]))[0]
                a0, a1 = np.arctan2(pts[:, 1], pts[:, 0])
                turn = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi  # +-pi/2: the patch's quarter
                lo = min(a0, a0 + turn) % (2 * np.pi)
                k = round(lo / (0.5 * np.pi)) % 4
                if turn > 0:  # u runs counter-clockwise
                    s_row = (quarter, quarter * k)
                else:
                    s_row = (-quarter, quarter * (k + 1))
                t_row = (span, t0) if start == 0 else (-span, t0 + span)
                maps[i] = [[s_row[0], 0.0, s_row[1]], [0.0, t_row[0], t_row[1]]]
                done[i] = True
            t0 += span
    for tube in TEAPOT_TUBES:
        ids = [i for part in tube for i in part]
        centroid = cp[ids].reshape(-1, 3).mean(0)
        # which param runs around: the one whose both edges lie on the mirror plane y = 0
        first = cp[tube[0][0]]
        around_u = float(np.abs(first[:, [0, 3], 1]).max()) < 1e-6
        girth = sum(_curve_length(cp[i], along_u=around_u) for i in tube[0])
        t0, prev_far = 0.0, None
        for part in tube:
            length = _curve_length(cp[part[0]], along_u=not around_u) / girth
            far = {}
            for i in part:
                c = cp[i]
                # the two ends along the tube: the boundary rows (or columns) of control points
                ends = [c[0], c[3]] if around_u else [c[:, 0], c[:, 3]]
                y_neg = float(c[..., 1].mean()) < 0
                if prev_far is None:  # the tube starts at its end nearer the body's axis
                    first_end = int(np.argmin([np.hypot(q[:, 0], q[:, 1]).mean() for q in ends]))
                else:  # where the same side's previous patch ended (a shared boundary)
                    first_end = int(np.argmin([np.abs(q - prev_far[y_neg]).max() for q in ends]))
                far[y_neg] = ends[1 - first_end]
                along = (length, t0) if first_end == 0 else (-length, t0 + length)
                seams = [c[:, 0], c[:, 3]] if around_u else [c[0], c[3]]
                outer = int(np.argmax([np.linalg.norm(q - centroid, axis=1).mean() for q in seams]))
                # around the tube: outer seam -> y < 0 side -> inner seam -> y > 0 side -> outer
                half = 0.5 * TUBE_TILES_AROUND
                base = 0.0 if y_neg else half
                from_outer = (outer == 0) == y_neg
                rnd = (half, base) if from_outer else (-half, base + half)
                if around_u:
                    maps[i] = [[rnd[0], 0.0, rnd[1]], [0.0, along[0], along[1]]]
                else:
                    maps[i] = [[0.0, rnd[0], rnd[1]], [along[0], 0.0, along[1]]]
                done[i] = True
            t0 += length
            prev_far = far
        # handedness: the frame must point out of the tube (away from its centre curve)
        i = tube[0][0]
        p, du, dv = _bezier_eval(cp[i], np.array([0.5]), np.array([0.5]))
        jac = maps[i][:, :2]
        tb = np.linalg.solve(jac.T, np.stack([du[0], dv[0]]))  # rows dP/ds, dP/dt
        curve = _bezier_eval(cp[i], *((np.linspace(0, 1, 9), np.full(9, 0.5)) if around_u
                                      else (np.full(9, 0.5), np.linspace(0, 1, 9))))[0]
        other = cp[tube[0][1]]
        curve2 = _bezier_eval(other, *((np.linspace(0, 1, 9), np.full(9, 0.5)) if around_u
                                       else (np.full(9, 0.5), np.linspace(0, 1, 9))))[0]
        centre = np.concatenate([curve, curve2]).mean(0)
        if np.dot(np.cross(tb[0], tb[1]), p[0] - centre) < 0:
            total = t0
            for j in ids:  # t -> total - t along the whole tube
                maps[j][1] = [-maps[j][1][0], -maps[j][1][1], total - maps[j][1][2]]
    if not done.all():
        raise InputError(f"teapot patches {np.flatnonzero(~done).tolist()} have no texture mapping")
    return maps


def bezier_mesh(patches: np.ndarray, steps: int = TEAPOT_PATCH_STEPS, name: str = "teapot",
                uv_maps: np.ndarray | None = None) -> Mesh:
    """Tessellate bicubic Bezier patches, shape (P, 16, 3) (4x4 control points, row-major).

    u follows the control rows' columns (index j), v the rows (index i). ``uv_maps`` (P, 2, 3) maps
    each patch's (u, v, 1) to its texture coordinates (s, t) (:func:`teapot_uv_maps` for the Utah
    teapot); without it each patch carries the whole texture, (s, t) = (u, v), with s = 1 - u on a
    patch whose frame points inwards (seen from the model's centre). The tangent frame is exact:
    (dP/ds, dP/dt) = (dP/du, dP/dv) J^-1 with J = d(s, t)/d(u, v), and the normal is turned to
    dP/ds x dP/dt's side, so the frame is right-handed seen from outside.
    """
    patches = np.asarray(patches, float)
    if patches.ndim != 3 or patches.shape[1:] != (16, 3):
        raise InputError(f"Bezier patches must be (P, 16, 3), got shape {patches.shape}")
    cp = patches.reshape(-1, 4, 4, 3)
    npatch = cp.shape[0]
    x = np.linspace(0.0, 1.0, steps + 1)
    b, db = _bernstein(x)
    centre = 0.5 * (patches.reshape(-1, 3).min(0) + patches.reshape(-1, 3).max(0))
    vv, uu = np.meshgrid(x, x, indexing="ij")
    # P(v, u) = sum_ij B_i(v) B_j(u) c[i, j], all patches at once: (P, steps+1, steps+1, 3)
    p = np.einsum("ai,bj,pijk->pabk", b, b, cp, optimize=True)
    du = np.einsum("ai,bj,pijk->pabk", b, db, cp, optimize=True)
    dv = np.einsum("ai,bj,pijk->pabk", db, b, cp, optimize=True)
    n = np.cross(du, dv)
    ln = np.linalg.norm(n, axis=-1)
    # Degenerate points (the lid's knob and the bottom collapse a patch edge): take the normal a
    # hair inside the patch, where the derivatives are regular.
    bad = ln < 1e-9 * max(1.0, float(np.abs(cp).max()))
    if bad.any():
        eps = 1e-4
        bb, dbb = _bernstein(np.clip(x, eps, 1 - eps))
        du2 = np.einsum("ai,bj,pijk->pabk", bb, dbb, cp, optimize=True)
        dv2 = np.einsum("ai,bj,pijk->pabk", dbb, bb, cp, optimize=True)
        n = np.where(bad[..., None], np.cross(du2, dv2), n)
    n = _normalise(n)
    if uv_maps is None:
        s = np.broadcast_to(uu, p.shape[:3]).copy()
        # A patch whose frame points inwards (seen from the model's centre) gets s = 1 - u: dP/ds =
        # -dP/du turns the frame outwards without mirroring the texture.
        inward = np.sum(n * (p - centre), axis=(1, 2, 3)) < 0.0
        s[inward] = 1.0 - s[inward]
        du[inward] = -du[inward]
        n[inward] = -n[inward]
        t = np.broadcast_to(vv, p.shape[:3])
        dps, dpt = du, dv
    else:
        A = np.asarray(uv_maps, float)
        if A.shape != (npatch, 2, 3):
            raise InputError(f"uv_maps must be ({npatch}, 2, 3), got shape {A.shape}")
        s = A[:, 0, 0, None, None] * uu + A[:, 0, 1, None, None] * vv + A[:, 0, 2, None, None]
        t = A[:, 1, 0, None, None] * uu + A[:, 1, 1, None, None] * vv + A[:, 1, 2, None, None]
        inv = np.linalg.inv(A[:, :, :2])  # d(u, v)/d(s, t)
        # dP/ds = dP/du du/ds + dP/dv dv/ds
        dps = du * inv[:, 0, 0, None, None, None] + dv * inv[:, 1, 0, None, None, None]
        dpt = du * inv[:, 0, 1, None, None, None] + dv * inv[:, 1, 1, None, None, None]
        side = np.sign(np.sum(np.cross(dps, dpt) * n, axis=(1, 2, 3)))
        n = n * np.where(side < 0, -1.0, 1.0)[:, None, None, None]
    nv = (steps + 1) ** 2
    tri = np.concatenate([_grid_triangles(steps, steps, offset=k * nv) for k in range(npatch)])
    return Mesh(
        p.reshape(-1, 3), np.stack([s, t], -1).reshape(-1, 2), dps.reshape(-1, 3), dpt.reshape(-1, 3),
        n.reshape(-1, 3), tri, name=name,
    )


def tangent_frames(positions: np.ndarray, uv: np.ndarray, triangles: np.ndarray,
                   normals: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-vertex dP/ds, dP/dt and unit normals from texture coordinates (for OBJ meshes).

    Each triangle's exact dP/ds, dP/dt (solving its edge equations) is averaged over the triangles
    sharing a vertex, weighted by their area; triangles with degenerate texture coordinates add
    nothing. Without ``normals``, area-weighted face normals are used.

    A vertex that only such triangles share has no frame from its texture coordinates; it gets
    one perpendicular to its normal, right-handed, at the mesh's median texture scale (world
    units per texture unit over the triangles that have one; the bounding radius when none has).
    Without it the renderer cannot map a view ray into the texture and draws the background
    there: holes in the model where an OBJ has collapsed texture coordinates.
    """
    p = np.asarray(positions, float)
    uv = np.asarray(uv, float)
    f = np.asarray(triangles, np.int64)
    e1 = p[f[:, 1]] - p[f[:, 0]]
    e2 = p[f[:, 2]] - p[f[:, 0]]
    d1, d2, det = _uv_edges(uv, f)
    ok = np.abs(det) > UV_AREA_EPS
    r = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    t_face = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r
    b_face = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r
    fn = np.cross(e1, e2)
    area = np.linalg.norm(fn, axis=1)
    w = (area * ok)[:, None]
    v = len(p)
    tan = np.zeros((v, 3))
    bit = np.zeros((v, 3))
    wsum = np.zeros((v, 1))
    nacc = np.zeros((v, 3))
    for k in range(3):
        np.add.at(tan, f[:, k], t_face * w)
        np.add.at(bit, f[:, k], b_face * w)
        np.add.at(wsum, f[:, k], w)
        np.add.at(nacc, f[:, k], fn)
    orphan = wsum[:, 0] == 0
    wsum = np.where(wsum > 0, wsum, 1.0)
    tan /= wsum
    bit /= wsum
    nor = _normalise(nacc) if normals is None else _normalise(np.asarray(normals, float))
    if orphan.any():
        tan[orphan], bit[orphan] = _fallback_frames(nor[orphan], _texture_scale(p, t_face, b_face, ok))
    return tan, bit, nor


def _texture_scale(p: np.ndarray, t_face: np.ndarray, b_face: np.ndarray, ok: np.ndarray) -> float:
    """World units per texture unit: the median over the triangles with a texture frame of the
    square root of the area that one texture unit covers there (|dP/ds x dP/dt|)."""
    area = np.linalg.norm(np.cross(t_face[ok], b_face[ok]), axis=1)
    area = area[np.isfinite(area) & (area > 0)]
    if len(area):
        return float(np.sqrt(np.median(area)))
    return max(float(np.linalg.norm(p - p.mean(axis=0), axis=1).max()), 1e-9) if len(p) else 1.0


def _fallback_frames(normals: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """dP/ds, dP/dt perpendicular to unit ``normals``, right-handed (T x B along N), length ``scale``."""
    n = _normalise(normals)
    # the world axis least aligned with the normal gives a well-conditioned perpendicular
    axis = np.eye(3)[np.argmin(np.abs(n), axis=1)]
    t = _normalise(np.cross(axis, n))
    b = np.cross(n, t)
    zero = np.linalg.norm(n, axis=1) == 0  # no normal either: any frame will do
    t[zero], b[zero] = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]
    return t * scale, b * scale


def from_arrays(positions, uv, triangles, normals=None, name: str = "obj") -> Mesh:
    """A mesh from OBJ-like arrays; tangents from the texture coordinates."""
    positions = np.asarray(positions, float)
    triangles = np.asarray(triangles, np.int32)
    if uv is None or len(uv) != len(positions):
        raise InputError(f"{name}: the mesh has no texture coordinates (an OBJ needs 'vt' entries)")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0:
        raise InputError(f"{name}: the mesh has no triangles")
    tan, bit, nor = tangent_frames(positions, uv, triangles, normals)
    return Mesh(positions, np.asarray(uv, float), tan, bit, nor, triangles, name=name,
                flat_uv_triangles=int((~uv_area_ok(uv, triangles)).sum()))


def uv_area_ok(uv: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Per triangle: do its texture coordinates span an area (a texture frame exists)?"""
    return np.abs(_uv_edges(np.asarray(uv, float), np.asarray(triangles, np.int64))[2]) > UV_AREA_EPS


def _uv_edges(uv: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each triangle's two texture-space edges from its first corner, and their cross product."""
    d1 = uv[f[:, 1]] - uv[f[:, 0]]
    d2 = uv[f[:, 2]] - uv[f[:, 0]]
    return d1, d2, d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]


def builtin(name: str, teapot_patches: np.ndarray | None = None) -> Mesh:
    """A built-in mesh by name (``teapot`` needs its Bezier patches, read by ``mrtool.io``)."""
    if name == "plane":
        return plane()
    if name == "cube":
        return cube()
    if name == "sphere":
        return sphere()
    if name == "torus":
        return torus()
    if name == "teapot":
        if teapot_patches is None:
            raise UsageError("the teapot mesh needs its Bezier patches")
        return bezier_mesh(teapot_patches, uv_maps=teapot_uv_maps(teapot_patches))
    raise UsageError(f"--mesh {name!r}: expected one of {', '.join(BUILTIN_MESHES)} or a FILE.obj")
