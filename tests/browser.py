"""Headless Chromium for the `mrtool view` tests: screenshot a page with a view fixed by its URL
fragment, and compare a screenshot with a `mrtool preview` rendering of the same scene.

Debian's ``chromium`` package with software GL (SwiftShader through ANGLE) is all it needs; `make
test` fails (it does not skip) when it is missing, and ``.ci/run`` installs it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

#: Browsers tried, in order (Debian names it chromium; other distributions chromium-browser).
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
#: Flags known to give a WebGL2 context without a GPU or a display, and nothing else running.
FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run", "--hide-scrollbars", "--force-device-scale-factor=1")
#: Virtual time the page gets before the screenshot (it draws once, synchronously, at load).
VIRTUAL_TIME_MS = 3000
#: The coverage-mask background the tests ask the page for: pure magenta, which the shading of a
#: grey or natural albedo never produces (specular light is added to all three channels alike).
MASK_BG = (255, 0, 255)


def browser() -> str:
    for name in BROWSERS:
        found = shutil.which(name)
        if found:
            return found
    pytest.fail("no headless browser found: `make test` needs Debian's chromium package "
                "(apt-get install chromium; .ci/run installs it)")


def screenshot(page: Path, fragment: str, size=(256, 256), timeout=180) -> tuple[np.ndarray, float]:
    """(H, W, 3) uint8 screenshot of ``page`` opened at ``#fragment``, and the wall seconds it took."""
    from PIL import Image

    w, h = size
    with tempfile.TemporaryDirectory() as tmp:
        shot = os.path.join(tmp, "shot.png")
        cmd = [browser(), *FLAGS, f"--user-data-dir={tmp}/profile", f"--window-size={w},{h}",
               f"--virtual-time-budget={VIRTUAL_TIME_MS}", f"--screenshot={shot}",
               f"{Path(page).resolve().as_uri()}#{fragment}"]
        t = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        took = time.perf_counter() - t
        assert r.returncode == 0 and os.path.exists(shot), f"chromium failed ({r.returncode}): {r.stderr[-2000:]}"
        img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[:2] == (h, w), f"screenshot is {img.shape[1]}x{img.shape[0]}, asked for {w}x{h}"
    return img, took


def page_title(page: Path, fragment: str, timeout=180) -> str:
    """The page's document title after it ran (``mrtool view: ready`` or ``... error``) and its error text."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [browser(), *FLAGS, f"--user-data-dir={tmp}/profile", "--window-size=64,64",
               f"--virtual-time-budget={VIRTUAL_TIME_MS}", "--dump-dom",
               f"{Path(page).resolve().as_uri()}#{fragment}"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return r.stdout


def vec(v) -> str:
    return ",".join(f"{float(x):.9g}" for x in v)


def compare(shot: np.ndarray, shot_hit: np.ndarray, ref_srgb: np.ndarray, ref_hit: np.ndarray,
            tol: int = 8) -> dict:
    """Coverage agreement (share of all pixels whose covered / background state agrees) and the
    share of pixels covered in both whose every channel is within ``tol`` / 255, plus the mean and
    99th percentile of the largest channel difference there."""
    ref = np.clip(np.rint(np.asarray(ref_srgb, np.float64) * 255.0), 0, 255).astype(int)
    a = np.asarray(shot, int)
    both = shot_hit & ref_hit
    diff = np.abs(a - ref).max(axis=-1)[both]
    return {
        "coverage": float((shot_hit == ref_hit).mean()),
        "within": float((diff <= tol).mean()) if diff.size else 0.0,
        "mean_diff": float(diff.mean()) if diff.size else 0.0,
        "p99_diff": float(np.percentile(diff, 99)) if diff.size else 0.0,
        "covered": int(both.sum()),
    }


def coverage(mask_shot: np.ndarray) -> np.ndarray:
    """Covered pixels of a screenshot taken with the magenta background (``bg=1,0,1``)."""
    return np.any(np.asarray(mask_shot, int) != np.array(MASK_BG), axis=-1)
