"""mrtool.sheets: the contact sheets' layout and shading, and the commands that write sheets."""

import numpy as np
import pytest

from mrtool import io, maps, sheets
from mrtool.tasks.derive import contact_sheet as derive_sheet

from .conftest import run_mrtool


def test_shading_by_hand():
    light = np.asarray(sheets.SHEET_LIGHT) / np.linalg.norm(sheets.SHEET_LIGHT)
    flat = np.broadcast_to(np.array([0, 0, 1], np.float32), (2, 3, 3))
    assert np.allclose(sheets.shaded(flat), light[2])  # a flat map: the light's z
    towards = np.broadcast_to(light.astype(np.float32), (1, 1, 3))
    assert np.allclose(sheets.shaded(towards), 1.0)
    assert np.allclose(sheets.shaded(-towards), 0.0)  # facing away: 0, never negative
    ao = np.full((2, 3), 0.25, np.float32)
    assert np.allclose(sheets.shaded(flat, ao), 0.25 * light[2])


def test_a_slope_facing_the_upper_left_is_lit_brighter():
    # height rising to the right: its normals lean to -s, towards the light from the upper left
    s = (np.arange(32) + 0.5) / 32
    depth = np.broadcast_to(1.0 - 0.5 * (1 + np.sin(2 * np.pi * s))[None, :], (8, 32)).astype(np.float32)
    lit = sheets.shaded(maps.normals_from_depth(depth, 0.05))
    rising = np.cos(2 * np.pi * s) > 0.5
    falling = np.cos(2 * np.pi * s) < -0.5
    assert lit[:, rising].min() > sheets.shaded(np.array([[[0, 0, 1.0]]]))[0, 0] > lit[:, falling].max()


def test_side_by_side_layout():
    a = np.zeros((4, 64), np.float32)
    b = np.ones((4, 10), np.float32) * 2.0  # clipped to 1
    grey = sheets.side_by_side([a, b])
    gap = max(sheets.MIN_GAP, int(64 * sheets.GAP_FRACTION))
    assert grey.shape == (4, 64 + gap + 10) and grey.dtype == np.float32
    assert np.all(grey[:, 64:64 + gap] == sheets.GAP_GREY) and np.all(grey[:, -10:] == 1.0)
    rgb = sheets.side_by_side([a, np.full((4, 5, 4), 0.3, np.float32), np.full((4, 6, 1), 0.7, np.float32)])
    assert rgb.shape == (4, 64 + 5 + 6 + 2 * gap, 3)  # alpha dropped, one channel shown as grey
    assert np.allclose(rgb[:, -6:], 0.7) and np.allclose(rgb[:, 64 + gap:64 + gap + 5], 0.3)
    with pytest.raises(ValueError, match="heights"):
        sheets.side_by_side([a, np.zeros((5, 3))])


def test_derive_sheet_shades_the_opengl_normals_whatever_the_written_convention():
    rng = np.random.default_rng(2)
    photo = rng.random((16, 16, 3)).astype(np.float32)
    depth = rng.random((16, 16)).astype(np.float32)
    n = maps.normals_from_depth(depth, 0.1)
    gl = derive_sheet(photo, depth, maps.encode_normal(n), n)
    dx = derive_sheet(photo, depth, maps.encode_normal(maps.convert_convention(n, "opengl", "directx")), n)
    gap = max(sheets.MIN_GAP, int(16 * sheets.GAP_FRACTION))
    assert gl.shape == (16, 4 * 16 + 3 * gap, 3)
    shade = slice(3 * (16 + gap), None)
    assert np.array_equal(gl[:, shade], dx[:, shade])  # the shaded panel: OpenGL normals both times
    assert np.allclose(gl[:, shade, 0], sheets.shaded(n))
    assert not np.array_equal(gl, dx)  # the normal panel shows what was written


def test_derive_sheet_file(tmp_path):
    from .conftest import FIXTURES

    photo = FIXTURES / "skimage" / "brick.png"
    r = run_mrtool("derive", photo, "--sheet", tmp_path / "s.png")
    assert r.returncode == 0, r.stderr
    w = io.read_image(photo).width
    pic = io.read_image(tmp_path / "s.png")
    gap = max(sheets.MIN_GAP, int(w * sheets.GAP_FRACTION))
    assert pic.pixels.shape[1] == 4 * w + 3 * gap and pic.pixels.shape[2] == 3
