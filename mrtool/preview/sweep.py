"""``--sweep NAME=V1,V2,...``: one labelled image with a render per value, like the paper's figures.

Parameters a sweep can vary, and how their values are read:

- ``depth-scale`` (numbers > 0), ``tile`` (> 0), ``fov`` (degrees), ``light-azimuth`` (degrees the
  light turns about the up axis: ``light-azimuth=0,90,180,270`` lights the relief from four sides),
  ``steps``, ``refine``, ``spp`` (integers), ``ao`` (on | off), ``shadows`` (ray | horizon | off, on
  = ray), ``search`` (exact | linear), ``mesh`` (a built-in name or an .obj path).
"""

from __future__ import annotations

import numpy as np

from mrtool.choices import SWEEPABLE as _SWEEPABLE
from mrtool.errors import UsageError

#: What --sweep can vary, and how each value is read (mrtool.choices.SWEEPABLE).
SWEEPABLE = _SWEEPABLE
_ON = ("on", "yes", "true", "1")
_OFF = ("off", "no", "false", "0")
#: Label strip: the text's line height and the padding around it, in pixels. The text is Pillow's
#: built-in font (Aileron, bundled with Pillow >= 10.1; no font file is read or fetched) at
#: LABEL_FONT_SIZE, light grey, antialiased.
LABEL_HEIGHT = 14
LABEL_FONT_SIZE = 12
LABEL_PAD = 4
LABEL_GREY = 0.92
#: Gap between cells and the grid's background (sRGB, encoded).
GAP = 4
GRID_BACKGROUND = 0.12
#: At most this many cells per row before the grid wraps.
MAX_COLUMNS = 4
#: Cells in one sweep image (each is a whole render).
MAX_VALUES = 64


def parse_sweep(text: str) -> tuple[str, str, list]:
    """``NAME=V1,V2,...`` -> (name, render keyword, typed values). UsageError naming the spec."""
    name, sep, rest = str(text).partition("=")
    name = name.strip()
    if not sep or not rest.strip():
        raise UsageError(f"--sweep {text!r}: expected NAME=V1,V2,... (for instance depth-scale=0.02,0.05,0.1)")
    if name not in SWEEPABLE:
        raise UsageError(f"--sweep {text!r}: cannot sweep {name!r}; sweepable: {', '.join(SWEEPABLE)}")
    key, kind = SWEEPABLE[name]
    raw = [v.strip() for v in rest.split(",")]
    if any(not v for v in raw):
        raise UsageError(f"--sweep {text!r}: empty value in the list")
    values = []
    for v in raw:
        if kind == "shadows":
            mode = {"on": "ray", "ray": "ray", "horizon": "horizon", "off": False}.get(v.lower())
            if mode is None:
                raise UsageError(f"--sweep {text!r}: shadows={v!r}: use ray, horizon or off (on = ray)")
            values.append(mode)
        elif kind is bool:
            if v.lower() in _ON:
                values.append(True)
            elif v.lower() in _OFF:
                values.append(False)
            else:
                raise UsageError(f"--sweep {text!r}: {name}={v!r}: use on or off")
        elif kind is float:
            try:
                values.append(float(v))
            except ValueError:
                raise UsageError(f"--sweep {text!r}: {name}={v!r} is not a number") from None
            if name == "tile":   # refused here, naming the sweep, not by the render as "--tile 0"
                from mrtool.preview import tile_problem

                if (problem := tile_problem(values[-1], name="tile")) is not None:
                    raise UsageError(f"--sweep {text!r}: {problem}")
        elif kind is int:
            try:
                values.append(int(v))
            except ValueError:
                raise UsageError(f"--sweep {text!r}: {name}={v!r} is not a whole number") from None
        else:
            values.append(v)
    if len(values) > MAX_VALUES:
        # the spec itself can be thousands of characters: name its start and the count
        raise UsageError(f"--sweep '{name}={','.join(raw[:3])},...': {len(values)} values; "
                         f"a sweep takes at most {MAX_VALUES}")
    return name, key, values


def label_for(name: str, value) -> str:
    if name == "shadows" and value is False:
        value = "off"
    elif isinstance(value, bool):
        value = "on" if value else "off"
    elif isinstance(value, float):
        value = f"{value:g}"
    return f"{name}={value}"


def text_alpha(text: str) -> np.ndarray:
    """(LABEL_HEIGHT, width) float32 coverage in [0, 1] of ``text`` in Pillow's built-in font."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default(size=LABEL_FONT_SIZE)
    _, descent = font.getmetrics()
    width = max(1, int(font.getlength(str(text))) + 1)
    img = Image.new("L", (width, LABEL_HEIGHT), 0)
    # baseline so that descenders end on the last row and ascenders stay inside the strip
    ImageDraw.Draw(img).text((0, LABEL_HEIGHT - descent), str(text), fill=255, font=font, anchor="ls")
    return np.asarray(img, np.float32) / 255.0


def grid(images: list[np.ndarray], labels: list[str]) -> np.ndarray:
    """Lay out equally sized (H, W, 3) sRGB images in rows with a text label above each."""
    h, w = images[0].shape[:2]
    n = len(images)
    cols = min(n, MAX_COLUMNS)
    rows = (n + cols - 1) // cols
    strip = LABEL_HEIGHT + 2 * LABEL_PAD
    cell_h = h + strip
    out = np.full((rows * cell_h + (rows + 1) * GAP, cols * w + (cols + 1) * GAP, 3), GRID_BACKGROUND,
                  np.float32)
    for k, (img, lab) in enumerate(zip(images, labels, strict=True)):
        r, c = divmod(k, cols)
        y0 = GAP + r * (cell_h + GAP)
        x0 = GAP + c * (w + GAP)
        alpha = text_alpha(lab)[:, : max(0, w - 2 * LABEL_PAD), None]
        ty, tx = y0 + LABEL_PAD, x0 + LABEL_PAD
        region = out[ty:ty + alpha.shape[0], tx:tx + alpha.shape[1]]
        region[...] = region * (1.0 - alpha) + LABEL_GREY * alpha
        out[y0 + strip:y0 + strip + h, x0:x0 + w] = img
    return out
