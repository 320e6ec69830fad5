"""The GPU runtime checked in a real browser: `mrtool view` pages rendered by headless Chromium
(WebGL2 on SwiftShader) against `mrtool preview` of the same scene, camera, light and settings.

Criteria (issue 16): coverage masks agree on >= 99.5 % of the pixels, and >= 98 % of the pixels
covered in both are within 8/255 on every channel. Figures are printed (pytest -s) and quoted in
docs/runtime.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from mrtool import ao as AO
from mrtool import io, maps, synth, view
from mrtool.preview import meshes as M
from mrtool.preview import render as R
from mrtool.tasks.preview import TEAPOT_FILE
from tests import browser as B
from tests.conftest import FIXTURES

SIZE = (256, 256)
COVERAGE_MIN = 0.995
WITHIN_MIN = 0.98
BASE_DS = 0.06
DETAIL_DS = 0.04


def _layer(kind, size, ds, **kw):
    depth = synth.synth(kind, size)
    return R.Layer(normal=maps.normals_from_depth(depth, ds), depth=depth, ao=AO.bake_ao(depth, ds),
                   depth_scale=ds, name=f"{kind}{size}", **kw)


@pytest.fixture(scope="module")
def textures():
    base = _layer("bricks", 128, BASE_DS)
    detail = _layer("noise", 64, DETAIL_DS, wn=0.3, wd=0.3, tile=2.5)
    color = io.read_image(FIXTURES / "cube2_castell_wall_gk_v03" / "castell_wall_gk_v03_cc.jpg").pixels
    return {"base": base, "detail": detail, "color": color}


@pytest.fixture(scope="module")
def teapot():
    return M.builtin("teapot", io.read_bezier_patches(TEAPOT_FILE))


def _check(tmp_path, name, layers, mesh, *, color=None, fragment="", page_opts=None,
           explicit_camera=True, **render_opts):
    """Render both, compare, print the figures; returns them."""
    ref = R.render(layers, mesh, color=color, size=SIZE, aov=True, **render_opts)
    page = tmp_path / f"{name}.html"
    page.write_text(view.build_page(layers, mesh, color=color, **(page_opts or {})), encoding="utf-8")
    frag = "ui=0&bg=1,0,1"
    if explicit_camera:
        frag += f"&eye={B.vec(ref.stats['eye'])}&light={B.vec(ref.stats['light'])}"
    if fragment:
        frag += "&" + fragment
    shot, took = B.screenshot(page, frag, SIZE)
    if not np.any(B.coverage(shot)):
        pytest.fail(f"{name}: the page drew nothing; its DOM: {B.page_title(page, frag)[-2000:]}")
    fig = B.compare(shot, B.coverage(shot), ref.image, ref.aov[..., 3] > 0.5)
    fig["browser_s"] = took
    # page | preview | 4 x difference, to look at (tmp_path)
    r8 = np.clip(np.rint(ref.image * 255.0), 0, 255).astype(np.uint8)
    diff = np.clip(4 * np.abs(shot.astype(int) - r8), 0, 255).astype(np.uint8)
    io.write_image(tmp_path / f"{name}_page_preview_diff.png",
                   np.concatenate([shot, r8, diff], axis=1) / 255.0, bits="8")
    print(f"\n{name}: coverage {fig['coverage']:.4%}, within 8/255 {fig['within']:.4%} of "
          f"{fig['covered']} px (mean diff {fig['mean_diff']:.2f}, p99 {fig['p99_diff']:.0f}), "
          f"chromium {took:.1f} s")
    return fig


def _assert_match(name, fig):
    assert fig["coverage"] >= COVERAGE_MIN, f"{name}: coverage masks agree on {fig['coverage']:.4%} only"
    assert fig["within"] >= WITHIN_MIN, f"{name}: only {fig['within']:.4%} of covered pixels within 8/255"


def test_plane_default_view(textures, tmp_path):
    """The page's own default camera and light (no fragment) frame the plane like preview's."""
    fig = _check(tmp_path, "plane", [textures["base"]], M.plane(), explicit_camera=False)
    _assert_match("plane", fig)


def test_cube(textures, tmp_path):
    fig = _check(tmp_path, "cube", [textures["base"]], M.cube(), eye=(1.2, -1.6, 1.3))
    _assert_match("cube", fig)


def test_teapot_with_color(textures, teapot, tmp_path):
    fig = _check(tmp_path, "teapot", [textures["base"]], teapot, color=textures["color"])
    _assert_match("teapot", fig)


def test_two_layer_stack_on_teapot(textures, teapot, tmp_path):
    """Base + a detail layer at a fractional tile factor, combined per sample (Eq. 1 and 2)."""
    fig = _check(tmp_path, "stack", [textures["base"], textures["detail"]], teapot)
    _assert_match("stack", fig)


def test_linear_search_on_cube(textures, tmp_path):
    """The paper's linear + binary search, same steps. Shadows off: at 16 + 4 steps the shadow
    ray's error (about 1/256 of the depth) exceeds the shadow bias, so both renderers show shadow
    acne whose pattern flips on float32 versus float64 rounding (docs/runtime.md)."""
    fig = _check(tmp_path, "linear", [textures["base"]], M.cube(), search="linear", steps=16,
                 refine=4, shadows=False, fragment="search=linear&steps=16&refine=4&shadows=0")
    _assert_match("linear", fig)


def test_depth_scale_change_follows_eq6(textures, tmp_path):
    """Doubling the depth scale in the page (normal slopes and AO by Eq. 6, live) matches preview
    at --depth-scale 0.12, whose AO goes through mrtool.ao.rescale_ao (`mrtool rescale-ao`); and
    the same page does NOT match the relief at its recorded depth scale (the check can fail)."""
    new = 2 * BASE_DS
    fig = _check(tmp_path, "depth-scale", [textures["base"]], M.plane(), depth_scale=new,
                 eye=(0.0, -0.9, 0.8), fragment=f"ds={new}")
    _assert_match("depth-scale", fig)
    old = _check(tmp_path, "depth-scale-vs-recorded", [textures["base"]], M.plane(),
                 eye=(0.0, -0.9, 0.8), fragment=f"ds={new}")
    assert old["within"] < WITHIN_MIN, "a doubled depth scale should not look like the recorded one"
