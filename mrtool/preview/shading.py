"""Shading constants, colour encoding and AO rescaling for the preview renderer.

The shading model (per pixel, linear light): albedo * (AMBIENT * AO + DIFFUSE * max(0, n.l) * V)
+ SPECULAR * max(0, n.h)^SHININESS * V, with V the self-shadow visibility (0 or 1) and h the
Blinn-Phong half vector. The albedo is the colour texture decoded from sRGB, mip-mapped in linear
light; the output is encoded back to sRGB (IEC 61966-2-1).
"""

from __future__ import annotations

import numpy as np

#: Ambient term, scaled by AO: a sky light of 35 % keeps shadowed mortar readable but dark.
AMBIENT = 0.35
#: Diffuse (Lambert) weight of the directional light. A face turned fully to the light with a white
#: albedo clips (0.35 + 0.9 > 1), like an exposed studio render; typical faces (n.l of 0.4 to 0.7)
#: keep dark real albedos (linear 0.05 to 0.1) readable.
DIFFUSE = 0.90
#: Specular weight and Blinn-Phong exponent: a faint, broad highlight (stone, plaster), enough to
#: show the normal map's detail without turning the material into plastic.
SPECULAR = 0.12
SHININESS = 32.0
#: Linear background value (a dark neutral grey, so that both lit and shadowed relief read).
BACKGROUND = 0.02
#: Neutral grey albedo when no --color is given (sRGB 0.7, a mid-light grey).
NEUTRAL_SRGB = 0.7
#: Shadow bias, in units of the full relief depth: a light ray that first meets the relief this
#: much above the point is a shadow. The intersection is solved exactly, so the bias only has to
#: absorb float rounding and the linear search's step error.
SHADOW_BIAS = 2e-3
#: Grazing limit: a view ray meets the polygon at no less than this cosine (about 89 degrees); keeps
#: traversal finite where interpolated normals turn away from the eye near silhouettes.
MIN_COS = 0.02


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear light (IEC 61966-2-1)."""
    c = np.clip(np.asarray(c, np.float32), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear light to sRGB-encoded values in [0, 1] (clipped)."""
    c = np.asarray(np.clip(np.asarray(c, np.float32), 0.0, 1.0))   # a new array, worked on in place
    low = c <= 0.0031308
    linear_part = c[low] * np.float32(12.92)
    # 1.055 c^(1/2.4) - 0.055 in float32, without temporaries (a 512x512 render: 6 of 15 ms)
    np.power(c, np.float32(1 / 2.4), out=c)
    c *= np.float32(1.055)
    c -= np.float32(0.055)
    c[low] = linear_part
    return c


def rescale_ao(ao: np.ndarray, k: float) -> np.ndarray:
    """The paper's Eq. 6 for a depth rescaled by k: AO / (k^2 (1 - AO) + AO) (``mrtool.ao``)."""
    from mrtool.ao import rescale_ao as _rescale

    return np.asarray(_rescale(ao, k), np.float32)
