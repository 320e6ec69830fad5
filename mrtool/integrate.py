"""Normal map -> depth map: Frankot-Chellappa integration on the torus.

A tangent-space normal n = (x, y, z) (OpenGL / Y+, conventions) is the normal of the surface
z(s, t) = depth_scale * (1 - d(s, t)) exactly when its slopes are

    p = dz/ds = -x / z,        q = dz/dt = -y / z          (texture-space units).

``mrtool.maps.normals_from_depth`` measures those slopes with wrapped central differences on the
texel grid (W texels per unit along s, H along t, t growing upwards, i.e. towards row - 1):

    p[r, c] = W/2 (z[r, c+1] - z[r, c-1]),     q[r, c] = H/2 (z[r-1, c] - z[r+1, c]).

On the torus both are convolutions, diagonal in the 2-D DFT (frequencies wx = 2 pi kx / W,
wy = 2 pi ky / H, in radians per texel):

    P = Dx Z,  Dx = i W sin(wx);        Q = Dy Z,  Dy = -i H sin(wy).

Frankot and Chellappa (IEEE PAMI 10(4), 1988) project a gradient field onto the integrable ones
by least squares in the Fourier domain; with the operator's *own* response (sin w, not the
continuous i w) instead of the textbook one the projection is exact for this derivative:

    Z = (conj(Dx) P + conj(Dy) Q) / (|Dx|^2 + |Dy|^2).

Consequences, each checked by the tests:
- normals -> integrate -> normals_from_depth reproduces any normal map that central differences
  of some depth map produced (to float rounding), at any resolution, square or not;
- for a normal field that no surface has (hand-painted maps, a curl part), Z minimises
  sum |D z - g|^2 over all tiling surfaces: the least-squares surface;
- what central differences cannot see is not invented: the mean depth, a constant tilt (it does
  not tile) and the Nyquist checkerboards (sin w = 0) are set to zero.
"""

from __future__ import annotations

from mrtool.errors import DEFAULT_DEPTH_SCALE, UsageError

#: The depth scale recorded for a flat result (every depth scale reproduces flat normals): the
#: project's default.
FLAT_DEPTH_SCALE = DEFAULT_DEPTH_SCALE


def derivative_response(height, width):
    """The DFT responses (Dx, Dy) of ``normals_from_depth``'s wrapped central differences.

    Shapes (1, width // 2 + 1) and (height, 1), for ``numpy.fft.rfft2`` layout. Dx multiplies the
    spectrum of z to give that of dz/ds, Dy that of dz/dt (t upwards = towards row - 1).
    """
    import numpy as np

    wx = 2.0 * np.pi * np.fft.rfftfreq(width)[None, :]
    wy = 2.0 * np.pi * np.fft.fftfreq(height)[:, None]
    dx = 1j * width * np.sin(wx)
    dy = -1j * height * np.sin(wy)
    return dx, dy


def integrate_slopes(p, q):
    """Least-squares tiling surface z (H, W) float64, mean 0, whose central-difference slopes
    best match p = dz/ds and q = dz/dt (texture-space units; see the module docstring)."""
    import numpy as np

    from mrtool import numeric  # numpy's FFT: scipy.fft's import cost 0.3-0.6 s of CPU

    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.shape != q.shape or p.ndim != 2:
        raise UsageError(f"slopes must be two (H, W) arrays of one shape, got {p.shape} and {q.shape}")
    h, w = p.shape
    dx, dy = derivative_response(h, w)
    fp = numeric.rfft2(p)
    fq = numeric.rfft2(q)
    den = (dx * dx.conj()).real + (dy * dy.conj()).real
    num = dx.conj() * fp + dy.conj() * fq
    # Frequencies central differences cannot see (DC and Nyquist) get zero: den is exactly 0
    # there (sin(0) = sin(pi) = 0 up to rounding, so compare with a relative tolerance).
    visible = den > 1e-9 * max(w, h) ** 2
    fz = np.where(visible, num / np.where(visible, den, 1.0), 0.0)
    return numeric.irfft2(fz, (h, w))


def integrate_normals(normal):
    """Depth map and depth scale whose normals (``maps.normals_from_depth``) are ``normal``.

    normal: (H, W, 3) OpenGL unit normals (z > 0), any H, W >= 1.
    Returns (depth, depth_scale): depth (H, W) float32 in [0, 1], 0 at the highest point and 1
    at the deepest, and depth_scale > 0, the physical depth of d = 1 in tile widths, so that
    z = depth_scale * (1 - depth) is the least-squares surface. A flat result (all slopes zero
    or a pure constant tilt) gives depth 0 everywhere and ``FLAT_DEPTH_SCALE``.
    """
    import numpy as np

    from mrtool.maps import slopes_from_normals

    p, q = slopes_from_normals(normal)
    z = integrate_slopes(p, q)
    lo, hi = float(z.min()), float(z.max())
    span = hi - lo
    # Relative to the slopes' own size: below this, z is rounding noise of a flat field.
    typical = max(float(np.abs(p).max()), float(np.abs(q).max()), 1.0)
    if not span > 1e-12 * typical:
        return np.zeros(z.shape, dtype=np.float32), FLAT_DEPTH_SCALE
    depth = np.clip((hi - z) / span, 0.0, 1.0).astype(np.float32)
    return depth, span
