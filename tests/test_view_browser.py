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
    fig["shot"] = shot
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


def test_a_mesh_with_collapsed_texture_coordinates_matches_the_preview(textures, tmp_path):
    """A quad of two triangles, the second with its three texture coordinates on one point (an OBJ's
    unmapped faces): both renderers draw it with the fallback frame (mrtool.preview.meshes), no
    holes and no NaN in the page."""
    p = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0], [-0.5, -0.5, 0], [0.5, 0.5, 0]], float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0.3, 0.3], [0.3, 0.3], [0.3, 0.3]], float)
    mesh = M.from_arrays(p, uv, [[0, 1, 2], [4, 5, 3]], name="half")
    assert mesh.flat_uv_triangles == 1
    eye = (0.2, -1.1, 1.0)
    fig = _check(tmp_path, "collapsed_uv", [textures["base"]], mesh, eye=eye, target=(0.0, 0.0, 0.0))
    _assert_match("collapsed_uv", fig)
    # the whole quad is drawn: the page covers what the same quad with ordinary coordinates covers
    # (before, the collapsed triangle was a hole in both renderers alike)
    whole = M.from_arrays(p[:4], [[0, 0], [1, 0], [1, 1], [0, 1]], [[0, 1, 2], [0, 2, 3]])
    ref = R.render([textures["base"]], whole, size=SIZE, aov=True, eye=eye, target=(0.0, 0.0, 0.0))
    agree = np.mean(B.coverage(fig["shot"]) == (ref.aov[..., 3] > 0.5))
    assert agree >= COVERAGE_MIN, f"the page covers {agree:.4%} of the whole quad's pixels"


def test_a_fragment_of_values_the_command_refuses_leaves_the_default_view(textures, tmp_path):
    """A hand-typed fragment with a zero up and light, an eye at the target, a field of view of 179
    degrees: each is passed over (before, the page drew NaN: nothing, or garbage), so the picture is
    the page's default view."""
    page = tmp_path / "p.html"
    page.write_text(view.build_page([textures["base"]], M.cube()), encoding="utf-8")
    plain, _ = B.screenshot(page, "ui=0&bg=1,0,1", SIZE)
    centre = M.cube().bounds()[0]
    bad, _ = B.screenshot(page, f"ui=0&bg=1,0,1&up=0,0,0&light=0,0,0&fov=179&eye={B.vec(centre)}", SIZE)
    assert np.any(B.coverage(plain))
    np.testing.assert_array_equal(bad, plain)
    # an up along the view is passed over too: the page falls back to its default up
    along, _ = B.screenshot(page, "ui=0&bg=1,0,1&eye=0,0,3&up=0,0,1", SIZE)
    default_up, _ = B.screenshot(page, "ui=0&bg=1,0,1&eye=0,0,3", SIZE)
    assert np.any(B.coverage(default_up))
    np.testing.assert_array_equal(along, default_up)


def test_linear_search_on_cube(textures, tmp_path):
    """The paper's linear + binary search, same steps. Shadows off: at 16 + 4 steps the shadow
    ray's error (about 1/256 of the depth) exceeds the shadow bias, so both renderers show shadow
    acne whose pattern flips on float32 versus float64 rounding (docs/runtime.md)."""
    fig = _check(tmp_path, "linear", [textures["base"]], M.cube(), search="linear", steps=16,
                 refine=4, shadows=False, fragment="search=linear&steps=16&refine=4&shadows=0")
    _assert_match("linear", fig)


def test_depth_scale_change_follows_eq6(textures, tmp_path):
    """Doubling the depth scale in the page (normal slopes by k and AO by Eq. 6, live) matches
    preview at --depth-scale 0.12; and it matches preview of the relief rebuilt at 0.12 by hand,
    normals from the depth at 0.12 and AO through mrtool.ao.rescale_ao (what `mrtool normals` and
    `mrtool rescale-ao` write), drawn at its own depth scale. The same page does NOT match the
    relief at its recorded depth scale (the check can fail)."""
    new = 2 * BASE_DS
    base = textures["base"]
    eye = (0.0, -0.9, 0.8)
    fig = _check(tmp_path, "depth-scale", [base], M.plane(), depth_scale=new, eye=eye, fragment=f"ds={new}")
    _assert_match("depth-scale", fig)
    rebuilt = R.Layer(normal=maps.normals_from_depth(base.depth, new), depth=base.depth,
                      ao=AO.rescale_ao(base.ao, new / BASE_DS), depth_scale=new, name="rebuilt")
    ref = R.render([rebuilt], M.plane(), size=SIZE, aov=True, eye=eye)
    again = B.compare(fig["shot"], B.coverage(fig["shot"]), ref.image, ref.aov[..., 3] > 0.5)
    print(f"depth-scale vs relief rebuilt at {new} (normals, rescale-ao): coverage {again['coverage']:.4%}, "
          f"within 8/255 {again['within']:.4%}")
    _assert_match("depth-scale (rebuilt)", again)
    old = _check(tmp_path, "depth-scale-vs-recorded", [base], M.plane(), eye=eye, fragment=f"ds={new}")
    assert old["within"] < WITHIN_MIN, "a doubled depth scale should not look like the recorded one"


def test_mouse_orbit_turns_the_cube_about_its_up_vector(textures, tmp_path):
    """A drag (through the page's mouse code, #drag=DX,DY) turns the eye by -DX/100 radians about
    +z and raises it by DY/100 radians; the light stays where the first view put it. The result
    must match preview from the eye turned the same way."""
    cube = M.cube()
    first = R.render([textures["base"]], cube, size=SIZE)
    eye0, light0 = np.array(first.stats["eye"]), np.array(first.stats["light"])
    dx, dy = 80.0, -30.0
    a = -dx * 0.01
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    v = rot @ eye0  # the cube's centre (the target) is the origin
    el = np.arcsin(v[2] / np.linalg.norm(v)) + dy * 0.01
    hz = v * [1, 1, 0] / np.linalg.norm(v[:2])
    eye = np.linalg.norm(v) * (hz * np.cos(el) + np.array([0, 0, 1.0]) * np.sin(el))
    fig = _check(tmp_path, "orbit", [textures["base"]], cube, explicit_camera=False,
                 fragment=f"drag={dx:g},{dy:g}", eye=tuple(eye), light=tuple(light0))
    _assert_match("orbit", fig)


def _fetches(shot):
    covered = shot[..., 2] == 0  # the cost output has B = 0; the magenta background B = 255
    return (shot[..., 0].astype(int) + 256 * shot[..., 1].astype(int))[covered]


def test_texel_fetches_per_fragment_hand_worked(tmp_path):
    """#cost=1 outputs each fragment's texel fetch count. A flat 128 x 128 relief (every ray hits
    the polygon at once; the minimum-depth pyramid has 8 levels) on the plane, grey albedo (a 1 x 1
    colour: one bilinear, 4 fetches), shading trilinear (8) where the footprint exceeds a texel,
    else bilinear (4):
    exact: the global minimum (1) + one node per level from 6 down to 1 (6) + the cell (4) = 11;
    linear, 32 steps + 6 bisections: the first step (4) + 6 x 4 = 28; the hit lies 1/2048 below the
    polygon, under the shadow bias, so no shadow ray."""
    flat = np.zeros((128, 128), np.float32)
    layer = R.Layer(normal=maps.normals_from_depth(flat, BASE_DS), depth=flat, ao=np.ones_like(flat),
                    depth_scale=BASE_DS, name="flat")
    page = tmp_path / "flat.html"
    page.write_text(view.build_page([layer], M.plane()), encoding="utf-8")
    for search, trace in (("exact", 11), ("linear", 28)):
        shot, _ = B.screenshot(page, f"ui=0&bg=1,0,1&cost=1&search={search}", SIZE)
        n = _fetches(shot)
        assert n.size > 0.4 * SIZE[0] * SIZE[1]
        assert set(np.unique(n).tolist()) <= {trace + 4 + 4, trace + 8 + 4}, (search, np.unique(n))


def test_commands_end_to_end(mrtool, tmp_path):
    """`mrtool view` (initial camera and light from its options, a --layer from a file, a 16-bit
    relief recorded in DirectX convention) against `mrtool preview` of the same files and options."""
    from PIL import Image

    base = _layer("bricks", 64, BASE_DS)
    packed = maps.pack_relief(base.normal * [1, -1, 1], base.ao, base.depth)  # stored Y-
    io.write_image(tmp_path / "base.png", packed, bits="16",
                   metadata={"kind": "relief", "depth_scale": BASE_DS, "normal_convention": "directx"})
    det = _layer("weave", 32, DETAIL_DS)
    io.write_image(tmp_path / "detail.png", maps.pack_relief(det.normal, det.ao, det.depth), bits="16",
                   metadata={"kind": "relief", "depth_scale": DETAIL_DS})
    opts = ["--mesh", "sphere", "--layer", f"{tmp_path / 'detail.png'}:wn=0.5,wd=0.4,tile=3",
            "--eye", "0.4,-1.5,0.9", "--light", "-1,-0.5,1.2", "--depth-scale", "0.05"]
    r = mrtool("view", tmp_path / "base.png", "-o", tmp_path / "page.html", *opts)
    assert r.returncode == 0, r.stderr
    r = mrtool("preview", tmp_path / "base.png", "-o", tmp_path / "ref.png", "--size", "256x256",
               "--aov", tmp_path / "ref.exr", *opts)
    assert r.returncode == 0, r.stderr
    shot, _ = B.screenshot(tmp_path / "page.html", "ui=0&bg=1,0,1", SIZE)
    ref = np.asarray(Image.open(tmp_path / "ref.png").convert("RGB")) / 255.0
    hit = io.read_image(tmp_path / "ref.exr")
    hit = hit.pixels[..., list(hit.channels).index("hit")] > 0.5
    fig = B.compare(shot, B.coverage(shot), ref, hit)
    print(f"\ncommands (sphere, stack, DirectX file): coverage {fig['coverage']:.4%}, within 8/255 "
          f"{fig['within']:.4%} of {fig['covered']} px")
    _assert_match("commands", fig)


def test_a_layer_that_is_its_base_again_travels_once_and_draws_the_same(textures, teapot, tmp_path):
    """The base and itself at tile 2.5 as detail: the page holds its pixels once (the second layer
    names the first) and draws the stack as the preview does."""
    import dataclasses

    again = dataclasses.replace(textures["base"], wn=0.3, wd=0.3, tile=2.5)
    one = view.build_page([textures["base"]], teapot)
    two = view.build_page([textures["base"], again], teapot)
    assert len(two) < len(one) + 2000 and '"pixels_of"' in two
    fig = _check(tmp_path, "self_stack", [textures["base"], again], teapot)
    _assert_match("self_stack", fig)
