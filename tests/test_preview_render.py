"""The whole renderer (camera, rasteriser, tangent frames, relief, shading) against references."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool import maps, synth
from mrtool.errors import InputError, UsageError
from mrtool.layers import Layer
from mrtool.preview import camera as C
from mrtool.preview import meshes as M
from mrtool.preview import relief as R
from mrtool.preview import render as RR
from mrtool.preview import shading as S
from mrtool.preview import sweep as SW
from mrtool.tasks.preview import TEAPOT_FILE

from .naive.preview import bilinear_depth, brute_force_hit, ray_plane_uv

EYE = (0.15, -0.9, 0.8)
TARGET = (0.0, 0.0, 0.0)
UP = (0.0, 0.0, 1.0)
FOV = 55.0


def _layer(depth, ds=0.05, ao=None):
    return Layer(normal=maps.normals_from_depth(depth, ds), depth=depth,
                    ao=np.ones_like(depth) if ao is None else ao, depth_scale=ds)


def _rays(w, h):
    cam = C.Camera(np.array(EYE), np.array(TARGET), np.array(UP), FOV, w, h)
    return cam, cam.ray_directions()


def _render(layers, mesh=None, **kw):
    opts = dict(size=(64, 48), eye=EYE, target=TARGET, up=UP, fov=FOV, aov=True)
    opts.update(kw)
    return RR.render(layers, mesh or M.plane(), **opts)


@pytest.mark.parametrize("eye, target", [(EYE, TARGET), ((0.05, -0.42, 0.2), (0.0, -0.12, 0.0))])
def test_constant_depth_hits_the_sunken_plane_exactly(eye, target):
    # the second view is a close-up with two of the plane's corners behind the eye: near-plane clipping
    c, ds = 0.6, 0.08
    depth = np.full((16, 16), c, np.float32)
    r = _render([_layer(depth, ds)], depth_scale=ds, eye=eye, target=target)
    cam = C.Camera(np.array(eye), np.array(target), np.array(UP), FOV, 64, 48)
    dirs = cam.ray_directions()
    s_top, t_top, inside = ray_plane_uv(cam.eye, dirs, 0.0)
    s, t, _ = ray_plane_uv(cam.eye, dirs, -ds * c)
    hit = r.aov[..., 3] > 0
    # coverage is the polygon's; pixels whose centre ray is within 1e-6 of an edge may go either way
    edge = (np.abs(np.abs(s_top - 0.5) - 0.5) < 1e-3) | (np.abs(np.abs(t_top - 0.5) - 0.5) < 1e-3)
    assert np.array_equal(hit[~edge], inside[~edge])
    np.testing.assert_allclose(r.aov[..., 0][hit], s[hit], atol=1e-5)
    np.testing.assert_allclose(r.aov[..., 1][hit], t[hit], atol=1e-5)
    np.testing.assert_allclose(r.aov[..., 2][hit], c, atol=1e-6)


def test_rendered_hits_match_brute_force_rays():
    ds = 0.1
    depth = synth.synth("noise", 32, seed=4)
    r = _render([_layer(depth, ds)], depth_scale=ds, size=(80, 60))
    cam, dirs = _rays(80, 60)
    s0, t0, _ = ray_plane_uv(cam.eye, dirs, 0.0)
    hit = r.aov[..., 3] > 0
    d = dirs[hit]
    sd, td = -d[:, 0] * ds / d[:, 2], -d[:, 1] * ds / d[:, 2]
    ref = brute_force_hit([(depth, 1.0, 1.0)], s0[hit], t0[hit], sd, td)
    ref_s, ref_t = s0[hit] + sd * ref, t0[hit] + td * ref
    err = np.hypot(r.aov[..., 0][hit] - ref_s, r.aov[..., 1][hit] - ref_t) * 32
    assert hit.sum() > 1500
    assert np.mean(err <= 0.5) >= 0.995, np.sort(err)[-10:]
    # the hit lies on the relief: AOV depth is the depth map at AOV (u, v)
    np.testing.assert_allclose(r.aov[..., 2][hit], bilinear_depth(depth, r.aov[..., 0][hit], r.aov[..., 1][hit]), atol=1e-4)


def test_flat_map_renders_like_plain_texture_mapping():
    flat = np.zeros((8, 8), np.float32)
    rng = np.random.default_rng(1)
    color = rng.random((8, 8, 3)).astype(np.float32)  # 8 texels over ~50 pixels: magnified, mip level 0
    light = np.array([-0.4, -0.5, 0.75])
    a = _render([_layer(flat, 0.05)], color=color, light=light)
    b = _render([_layer(flat, 0.05)], color=color, light=light, depth_scale=0.2, shadows=False)
    np.testing.assert_array_equal(a.image, b.image)
    # reference: bilinear colour at the polygon's texture point, lit by the shading model, n = +z
    cam, dirs = _rays(64, 48)
    s, t, _ = ray_plane_uv(cam.eye, dirs, 0.0)
    hit = a.aov[..., 3] > 0
    lin = S.srgb_to_linear(color)
    alb = np.stack([bilinear_depth(lin[..., k], s, t) for k in range(3)], -1)
    ln = light / np.linalg.norm(light)
    hv = ln[None, None, :] - dirs
    hv /= np.linalg.norm(hv, axis=-1, keepdims=True)
    spec = S.SPECULAR * np.maximum(hv[..., 2], 0) ** S.SHININESS
    ref = S.linear_to_srgb(alb * (S.AMBIENT + S.DIFFUSE * ln[2]) + spec[..., None])
    np.testing.assert_allclose(a.image[hit], ref[hit], atol=2e-5)
    assert np.all(a.image[~hit] == a.image[0, 0])  # background


def test_shadows_fall_away_from_the_light():
    depth = np.zeros((32, 32), np.float32)
    depth[:, 12:20] = 1.0  # a groove along t, 8 texels wide
    ds = 0.06  # shadow length 0.06 / tan(30 deg) = 3.3 texels from the wall's foot
    light = np.array([-np.cos(np.radians(30)), 0.0, np.sin(np.radians(30))])  # from -x, 30 degrees up
    kw = dict(size=(96, 96), eye=(0.0, -0.05, 1.2), target=(0, 0, 0), up=(0, 1, 0), fov=40.0,
              depth_scale=ds, light=light)
    lit = _render([_layer(depth, ds)], **kw)
    dark = lit.image[..., 0]
    u = np.mod(lit.aov[..., 0], 1.0)
    floor = lit.aov[..., 2] > 0.999
    # texels 13..18 have flat normals; 13-14 lie in the shadow of the wall towards the light
    near_light_wall = floor & (u > 13.6 / 32) & (u < 14.4 / 32)
    far = floor & (u > 17.6 / 32) & (u < 18.4 / 32)
    assert near_light_wall.sum() > 20 and far.sum() > 5
    assert dark[near_light_wall].mean() < 0.8 * dark[far].mean()
    off = _render([_layer(depth, ds)], shadows=False, **kw)
    np.testing.assert_allclose(off.image[..., 0][near_light_wall].mean(), off.image[..., 0][far].mean(), rtol=0.02)


def test_ao_is_rescaled_by_eq6_and_skipped_when_off():
    ao = np.full((8, 8), 0.5, np.float32)
    assert S.rescale_ao(ao, 2.0)[0, 0] == pytest.approx(0.5 / (4 * 0.5 + 0.5))
    assert S.rescale_ao(ao, 1.0)[0, 0] == pytest.approx(0.5)
    assert S.rescale_ao(np.ones(3), 3.0).tolist() == [1.0, 1.0, 1.0]
    flat = np.zeros((8, 8), np.float32)
    light = np.array([0.0, 0.0, -1.0])  # the light is below: only the ambient term remains
    base = _render([_layer(flat, 0.05, ao=np.ones_like(flat))], light=light)
    half = _render([_layer(flat, 0.05, ao=ao)], light=light)
    deeper = _render([_layer(flat, 0.05, ao=ao)], light=light, depth_scale=0.1)
    off = _render([_layer(flat, 0.05, ao=ao)], light=light, ao=False)
    hit = base.aov[..., 3] > 0
    lin = lambda r: S.srgb_to_linear(r.image)[hit][:, 0]  # noqa: E731
    np.testing.assert_allclose(lin(half), 0.5 * lin(base), rtol=1e-3)
    np.testing.assert_allclose(lin(deeper), 0.2 * lin(base), rtol=1e-3)  # Eq. 6, k = 2
    np.testing.assert_allclose(lin(off), lin(base), rtol=1e-6)


@pytest.mark.parametrize("name", ["cube", "sphere", "torus", "teapot"])
def test_meshes_render_whole_and_finite(name):
    patches = np.array(json.load(open(TEAPOT_FILE))["patches"]) if name == "teapot" else None
    mesh = M.builtin(name, patches)
    depth = synth.synth("bricks", 32)
    r = RR.render([_layer(depth)], mesh, size=(64, 64), aov=True)
    hit = r.aov[..., 3] > 0
    assert np.all(np.isfinite(r.image)) and np.all(np.isfinite(r.aov))
    assert 0.1 < hit.mean() < 0.9  # framed: the mesh fills the view but not all of it
    assert not hit[0].any() and not hit[-1].any()  # margin at top and bottom
    u, v = r.aov[..., 0][hit], r.aov[..., 1][hit]
    if name == "cube":  # every face carries the whole texture once
        assert u.min() > -0.2 and u.max() < 1.2 and v.min() > -0.2 and v.max() < 1.2
    if name == "teapot":  # 4 tiles around the body, about 1.2 up it (M.teapot_uv_maps), plus parallax
        assert u.min() > -0.5 and u.max() < M.TEAPOT_TILES_AROUND + 0.5 and v.min() > -0.5 and v.max() < 3.0


def test_teapot_uvs_are_continuous_and_upright():
    """Where two patches meet (the same point on both), the texture is the same (s, t) modulo whole
    tiles; t grows upwards on the body; no patch carries its (u, v) literally any more."""
    patches = np.array(json.load(open(TEAPOT_FILE))["patches"])
    mesh = M.builtin("teapot", patches)
    steps = M.TEAPOT_PATCH_STEPS
    per = (steps + 1) ** 2
    patch_of = np.arange(len(mesh.positions)) // per
    key = np.round(mesh.positions, 9)
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    order = np.argsort(inverse, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(inverse[order])) + 1)
    off_axis = np.hypot(mesh.positions[:, 0], mesh.positions[:, 1]) > 1e-6
    # the pieces: body, lid, handle, spout (the handle and spout only touch the body)
    piece = np.zeros(32, int)
    for k, ids in enumerate(([*range(0, 12), 28, 29, 30, 31], range(20, 28), range(12, 16), range(16, 20))):
        piece[list(ids)] = k
    pairs = 0
    for g in groups:
        if len(g) < 2 or not off_axis[g[0]]:
            continue
        g = g[piece[patch_of[g]] == piece[patch_of[g[0]]]]
        if len(set(patch_of[g])) < 2:
            continue
        frac = mesh.uv[g] - mesh.uv[g[0]]
        dist = np.abs(frac - np.round(frac))  # same texel modulo whole tiles
        assert dist.max() < 1e-9, (patch_of[g].tolist(), mesh.uv[g].tolist())
        pairs += 1
    assert pairs > 32 * steps  # every patch border was checked (rings, tubes)
    body = np.isin(patch_of, range(4, 12))  # upper and lower body
    # upright: up the body t grows, and around it s runs counter-clockwise (seen from above)
    assert np.all(mesh.bitangents[body, 2] > 0)
    radial = mesh.positions[body] * [1, 1, 0]
    ccw = np.cross([0, 0, 1.0], radial)
    assert np.all(np.sum(mesh.tangents[body] * ccw, axis=1) > 0)


def test_mesh_frames_are_right_handed_outward():
    patches = np.array(json.load(open(TEAPOT_FILE))["patches"])
    for mesh in (M.plane(), M.cube(), M.sphere(16), M.torus((16, 8)), M.bezier_mesh(patches, 4)):
        cross = np.cross(mesh.tangents, mesh.bitangents)
        ok = np.linalg.norm(cross, axis=1) > 1e-9
        assert np.all(np.sum(cross[ok] * mesh.normals[ok], axis=1) > 0), mesh.name
        np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-9)


def test_obj_tangents_from_texture_coordinates_are_exact_on_a_plane():
    p = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [2, 1, 0]], float)
    uv = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float)
    mesh = M.from_arrays(p, uv, [[0, 1, 3], [0, 3, 2]])
    np.testing.assert_allclose(mesh.tangents, [[2, 0, 0]] * 4)
    np.testing.assert_allclose(mesh.bitangents, [[0, 1, 0]] * 4)
    np.testing.assert_allclose(mesh.normals, [[0, 0, 1]] * 4)
    with pytest.raises(InputError, match="texture coordinates"):
        M.from_arrays(p, None, [[0, 1, 3]])


def test_triangles_with_collapsed_uvs_are_drawn_not_holes():
    # A unit square at z = 0 split in two; the second triangle's texture coordinates all sit on one
    # point (as an OBJ's unmapped faces often do). It had no texture frame, and the renderer drew
    # the background there.
    p = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [-0.5, 0.5, 0], [0.5, 0.5, 0]], float)
    uv = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], float)
    good = M.from_arrays(p, uv, [[0, 1, 3], [0, 3, 2]])
    assert good.flat_uv_triangles == 0
    # vertex 2 is only in the second triangle; give it uv (0, 0) like vertex 0 and 3 -> collapsed
    p2 = np.vstack([p, p[[0, 3]]])
    uv2 = np.vstack([uv, [[0.3, 0.3], [0.3, 0.3]]])
    uv2[2] = [0.3, 0.3]
    mesh = M.from_arrays(p2, uv2, [[0, 1, 3], [4, 5, 2]])
    assert mesh.flat_uv_triangles == 1
    # the orphaned vertices get a right-handed frame in the surface at the other triangle's scale
    for v in (2, 4, 5):
        t, b, n = mesh.tangents[v], mesh.bitangents[v], mesh.normals[v]
        assert abs(t @ n) < 1e-12 and abs(b @ n) < 1e-12 and abs(t @ b) < 1e-12
        assert np.cross(t, b) @ n > 0
        np.testing.assert_allclose([np.linalg.norm(t), np.linalg.norm(b)], 1.0)
    depth = synth.synth("bricks", 32)
    eye, target = (0.0, -0.6, 1.4), (0.0, 0.0, 0.0)
    r = RR.render([_layer(depth)], mesh, size=(48, 48), eye=eye, target=target, aov=True)
    ref = RR.render([_layer(depth)], good, size=(48, 48), eye=eye, target=target, aov=True)
    covered = ref.aov[..., 3] > 0
    assert covered.mean() > 0.2
    np.testing.assert_array_equal(r.aov[..., 3] > 0, covered)  # no holes
    assert np.all(np.isfinite(r.image))
    # the collapsed triangle shows the texture at its one point, lit: not the background
    background = r.image[0, 0]
    upper_left = covered & (np.arange(48)[None, :] < 20) & (np.arange(48)[:, None] < 24)
    assert upper_left.sum() > 20
    assert np.all(np.abs(r.image[upper_left] - background).max(axis=-1) > 0.05)


def test_supersampling_averages_and_keeps_centre_aovs():
    depth = synth.synth("noise", 16, seed=1)
    one = _render([_layer(depth)], size=(32, 24))
    for spp in (4, 9):
        many = _render([_layer(depth)], size=(32, 24), spp=spp)
        np.testing.assert_array_equal(many.aov, one.aov)
        assert many.image.shape == one.image.shape
        assert np.abs(many.image - one.image).mean() < 0.05
    with pytest.raises(UsageError, match="--spp"):
        _render([_layer(depth)], spp=3)


def test_zero_weight_layer_changes_nothing_and_layers_combine():
    a = synth.synth("noise", 16, seed=1)
    b = synth.synth("bricks", 16)
    base = _render([_layer(a)])
    zero = _render([_layer(a), Layer(None, depth_scale=0.05, wn=0.0, wd=0.0, tile=1.7)])
    np.testing.assert_array_equal(base.image, zero.image)
    stack = _render([_layer(a), Layer(maps.normals_from_depth(b, 0.05), depth=b, depth_scale=0.05, wn=0.5, wd=0.5, tile=2.5)])
    hit = stack.aov[..., 3] > 0
    u, v = stack.aov[..., 0][hit], stack.aov[..., 1][hit]
    ref = (bilinear_depth(a, u, v) + 0.5 * bilinear_depth(b, 2.5 * u, 2.5 * v)) / 1.5
    np.testing.assert_allclose(stack.aov[..., 2][hit], ref, atol=1e-4)


def test_runtime_stack_renders_like_its_baked_combine():
    # a base and a detail layer at different depth scales and weights, previewed as a runtime stack,
    # against the same pair baked by `combine` (texel for texel: tile 1, same size, so combine's
    # resampling is exact) and previewed as one texture: same depth (AOV), same image
    from mrtool import ao as A
    from mrtool import combine as CB

    a, b = synth.synth("noise", 32, seed=2), synth.synth("bricks", 32)
    sa, sb = 0.06, 0.04
    la = Layer(maps.normals_from_depth(a, sa), A.bake_ao(a, sa), a, sa)
    lb = Layer(maps.normals_from_depth(b, sb), A.bake_ao(b, sb), b, sb, wn=0.3, wd=0.3)
    baked = CB.combine([la, lb])
    assert baked.depth_scale == pytest.approx(sa + 0.3 * sb)
    one = _render([Layer(baked.normal, baked.ao, baked.depth, baked.depth_scale)])
    stack = _render([la, lb])
    assert stack.stats["depth_scale"] == pytest.approx(baked.depth_scale)
    np.testing.assert_array_equal(stack.aov[..., 3], one.aov[..., 3])
    hit = one.aov[..., 3] > 0
    assert np.abs(stack.aov[..., 2] - one.aov[..., 2])[hit].max() < 2e-3
    assert np.abs(stack.image - one.image).mean() < 4e-3
    # the tolerance is tight enough to see a wrong depth scale: the base's alone (the rule preview
    # used before, 17 % shallower here) differs several times more
    old = _render([Layer(baked.normal, baked.ao, baked.depth, baked.depth_scale)], depth_scale=sa)
    assert np.abs(old.image - one.image).mean() > 4 * np.abs(stack.image - one.image).mean()


def test_bad_scene_values_are_usage_errors():
    a = np.zeros((4, 4), np.float32)
    for kw, needle in ((dict(size=(0, 10)), "--size"), (dict(tile=0.0), "--tile"),
                       (dict(depth_scale=-1.0), "^depth scale -1.0"), (dict(fov=0.0), "--fov"),
                       (dict(eye=(0, 0, 0), target=(0, 0, 0)), "--eye"), (dict(up=(0, 0, 0)), "--up"),
                       (dict(search="bogus"), "--search"), (dict(eye=(0, 0, 2), up=(0, 0, 1)), "--up")):
        with pytest.raises(UsageError, match=needle):
            opts = dict(size=(8, 8))
            opts.update(kw)
            RR.render([_layer(a)], M.plane(), **opts)


def test_a_bad_camera_is_refused_before_the_horizon_map_is_baked(monkeypatch):
    """The light was checked after the preview's preparation: `--shadows horizon --light 0,0,0`
    baked the horizon map first and was refused after it."""
    def never(*a, **k):
        raise AssertionError("the horizon map was baked before the camera was checked")

    monkeypatch.setattr(RR, "_horizon_map", never)
    a = synth.synth("bricks", 16)
    with pytest.raises(UsageError, match=r"^--light \(0, 0, 0\): must be a non-zero finite vector$"):
        RR.render([_layer(a)], M.plane(), size=(8, 8), shadows="horizon", light=(0.0, 0.0, 0.0))


_coord = st.floats(-4.0, 4.0, allow_nan=False).map(lambda x: round(x, 1))   # coarse: hits zeros and repeats
_vec = st.tuples(_coord, _coord, _coord)


@settings(max_examples=300, deadline=None)
@given(eye=_vec, target=_vec, up=_vec)
def test_the_camera_rules_are_one_statement_for_the_camera_and_the_recipe(eye, target, up):
    """A recipe is checked without numpy (mrtool.preview.camera_problem); the camera refuses
    exactly the settings that function names, with its message."""
    from mrtool.preview import camera_problem

    problem = camera_problem(eye=eye, target=target, up=up)
    try:
        cam = C.make_camera((0, 0, 0), 1.0, 8, 8, eye=eye, target=target, up=up)
    except UsageError as exc:
        assert problem is not None and str(exc) == problem[1]
    else:
        assert problem is None
        r, u, f = cam.basis()
        assert np.all(np.isfinite(r)) and abs(np.linalg.norm(r) - 1) < 1e-9


def test_directions_and_distances_of_any_finite_size_work_without_numpy_warnings():
    # a light 1e-300 long was "not a non-zero vector" (its norm underflowed), a camera 1e200 away
    # leaked numpy's overflow warning onto the terminal
    import warnings

    a = synth.synth("bricks", 16)
    base = RR.render([_layer(a)], M.plane(), size=(16, 16), light=(1.0, 0.0, 1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for scale in (1e-300, 1e300):
            r = RR.render([_layer(a)], M.plane(), size=(16, 16), light=(scale, 0.0, scale))
            np.testing.assert_array_equal(r.image, base.image)
        far = RR.render([_layer(a)], M.plane(), size=(16, 16), eye=(0.0, 0.0, 1e200), aov=True)
        assert not (far.aov[..., 3] > 0).any()  # too far to cover a pixel, and said so by the task
    assert C.length([3e300, 4e300, 0.0]) == pytest.approx(5e300)
    assert C.length([3e-300, 4e-300, 0.0]) == pytest.approx(5e-300)


def test_a_render_too_big_for_memory_is_refused_up_front_or_named_when_it_runs_out(monkeypatch):
    # before: --size 16384 --spp 16 ran out of memory and the message blamed the 256 x 256 relief
    # ("out of memory working on c.png ...; lower --max-pixels")
    from mrtool.errors import MrtoolError
    from mrtool.preview import raster

    a = synth.synth("bricks", 16)
    from mrtool import preview

    monkeypatch.setattr(preview, "physical_memory", lambda: 2**30)
    with pytest.raises(UsageError, match=r"^--size 8192x4096 at --spp 4 \(0\.134 G samples, about 5 GiB\): "
                                         r"more than this machine's 1 GiB of memory; lower --size or --spp$"):
        RR.render([_layer(a)], M.plane(), size=(8192, 4096), spp=4)
    RR.render([_layer(a)], M.plane(), size=(16, 16), spp=4)   # a small one is not refused

    def no_memory(*args):
        raise MemoryError
    monkeypatch.setattr(raster, "rasterise", no_memory)
    with pytest.raises(MrtoolError, match=r"^out of memory rendering --size 16x16 at --spp 4 .*lower --size or --spp$"):
        RR.render([_layer(a)], M.plane(), size=(16, 16), spp=4)


def test_a_sweep_of_too_many_values_names_its_start_not_every_value():
    spec = "tile=" + ",".join(str(k) for k in range(1, 501))
    with pytest.raises(UsageError, match=r"^--sweep 'tile=1,2,3,\.\.\.': 500 values; a sweep takes at most 64$"):
        SW.parse_sweep(spec)
    assert len(SW.parse_sweep("tile=" + ",".join(["1"] * SW.MAX_VALUES))[2]) == SW.MAX_VALUES


def test_sweep_grid_has_a_labelled_cell_per_value():
    a = synth.synth("bricks", 16)
    spec = SW.parse_sweep("depth-scale=0.02,0.05,0.1")
    r = RR.render_preview([_layer(a)], M.plane(), sweep=spec, size=(40, 30))
    strip = SW.LABEL_HEIGHT + 2 * SW.LABEL_PAD
    assert r.image.shape == (30 + strip + 2 * SW.GAP, 3 * 40 + 4 * SW.GAP, 3)
    for k in range(3):
        x0 = SW.GAP + k * (40 + SW.GAP)
        label = r.image[SW.GAP:SW.GAP + strip, x0:x0 + 40, 0]
        ink = (label - SW.GRID_BACKGROUND) / (SW.LABEL_GREY - SW.GRID_BACKGROUND)  # text coverage
        assert ink.min() > -1e-6 and ink.max() > 0.95 and ink.sum() > 30  # text was drawn
    cells = [r.image[SW.GAP + strip:SW.GAP + strip + 30, SW.GAP + k * 44:SW.GAP + k * 44 + 40] for k in range(3)]
    assert not np.array_equal(cells[0], cells[2])  # the parameter changed the render
    for bad in ("depth-scale", "colour=1,2", "ao=maybe", "steps=1.5", "depth-scale=0.1,,0.2"):
        with pytest.raises(UsageError, match="--sweep"):
            SW.parse_sweep(bad)




@settings(max_examples=15, deadline=None)
@given(az=st.floats(0, 2 * np.pi), el=st.floats(0.05, 1.5), dist=st.floats(0.8, 4.0),
       ds=st.floats(0.005, 0.3), search=st.sampled_from(["exact", "linear"]),
       mesh=st.sampled_from(["plane", "cube", "sphere"]))
def test_any_view_gives_finite_in_range_pixels(az, el, dist, ds, search, mesh):
    eye = (dist * np.cos(az) * np.cos(el), dist * np.sin(az) * np.cos(el), dist * np.sin(el))
    r = RR.render([_layer(synth.synth("bricks", 16))], M.builtin(mesh), size=(24, 24), eye=eye,
                  depth_scale=ds, search=search, aov=True)
    assert np.all(np.isfinite(r.image)) and r.image.min() >= 0.0 and r.image.max() <= 1.0
    hit = r.aov[..., 3] > 0
    assert np.all(np.isfinite(r.aov)) and np.all((r.aov[..., 2][hit] >= 0) & (r.aov[..., 2][hit] <= 1))


# ------------------------------------------------------------------ the raster kernel

def _raster_scene():
    """A tiny scene: the plane, two overlapping tilted triangles in front of it, one triangle
    crossing the near plane (a vertex behind the eye) and one wholly behind the eye."""
    rng = np.random.default_rng(11)
    plane = M.plane()
    pos = [plane.positions, rng.uniform(-0.4, 0.4, (6, 3)) + [0.0, 0.0, 0.3],
           np.array([[0.15, -0.95, 0.85], [0.3, 0.2, 0.1], [-0.2, 0.1, 0.2]]),  # first vertex behind the eye
           np.array([[0.2, -1.3, 1.0], [0.1, -1.2, 1.1], [0.15, -1.25, 1.2]])]
    tris = [plane.triangles]
    base = len(plane.positions)
    tris.append(np.array([[base, base + 1, base + 2], [base + 3, base + 4, base + 5]]))
    tris.append(np.array([[base + 6, base + 7, base + 8]]))
    tris.append(np.array([[base + 9, base + 10, base + 11]]))
    return np.concatenate(pos).astype(np.float64), np.concatenate(tris).astype(np.int32)


@pytest.mark.parametrize("size", [(24, 18), (17, 23)])
def test_raster_kernel_matches_a_per_pixel_per_triangle_reference(size):
    from mrtool.preview import raster

    from .naive.raster import raster_reference

    pos, tris = _raster_scene()
    cam = C.Camera(np.array(EYE), np.array(TARGET), np.array(UP), FOV, *size)
    near = raster.NEAR_FRACTION * float(np.linalg.norm(cam.target - cam.eye))
    got = raster.rasterise(pos, tris, cam)
    want, unsure = raster_reference(pos, tris, cam, near)
    assert got.shape == want.shape == (size[1], size[0])
    assert unsure.mean() < 0.1                      # the comparison covers most pixels
    assert len(set(want[~unsure].ravel()) - {-1}) >= 3   # and several triangles, and background
    assert (want[~unsure] == -1).any()
    np.testing.assert_array_equal(got[~unsure], want[~unsure])


def test_raster_reference_by_hand():
    from .naive.raster import raster_reference

    # one triangle facing the camera, covering the image's left half at view depth 2
    cam = C.Camera(np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), 90.0, 4, 4)
    pos = np.array([[-10.0, 2.0, -10.0], [0.0, 2.0, -10.0], [-10.0, 2.0, 10.0], [0.0, 2.0, 10.0]])
    tris = np.array([[0, 1, 3], [0, 3, 2]])
    tri_id, unsure = raster_reference(pos, tris, cam, 1e-3)
    # pixel columns 0 and 1 have centres at x = -0.75 and -0.25 (tan 45 = 1): rays at x * 2 < 0
    assert np.all(tri_id[:, :2] >= 0) and np.all(tri_id[:, 2:] == -1)
    assert not unsure[:, [0, 3]].any()


def test_render_is_the_same_on_any_thread_count_and_uses_the_rule(monkeypatch):
    """The kernels take mrtool.threads' count as an argument (rows and rays are independent, so the
    bytes do not depend on it): 1 and 3 threads give the same image, AOVs and counters."""
    from mrtool import threads
    from mrtool._native import raster as KR
    from mrtool._native import relief as K

    seen = []
    for mod, name in ((K, "render"), (K, "intersect"), (KR, "raster")):
        real = getattr(mod, name)
        monkeypatch.setattr(mod, name, lambda *a, _real=real, _name=name: (seen.append((_name, a[-1])), _real(*a))[1])
    monkeypatch.setattr(threads, "_current", threads._current)   # restored afterwards
    depth = synth.synth("bricks", 32)
    out = {}
    for n in (1, 3):
        threads.configure(n)
        seen.clear()
        out[n] = _render([_layer(depth, 0.08)], size=(40, 36), spp=4, shadows="ray")
        rays = R.intersect(R.depth_stack([(depth, 1.0, 1.0)]), np.linspace(0, 1, 50), 0.3, 0.7, -0.4)
        out[n].stats["rays"] = rays
        assert {name for name, _ in seen} == {"render", "intersect", "raster"}
        assert all(count == n for _, count in seen)
    np.testing.assert_array_equal(out[1].image, out[3].image)
    np.testing.assert_array_equal(out[1].aov, out[3].aov)
    np.testing.assert_array_equal(out[1].stats["rays"], out[3].stats["rays"])
    assert out[1].stats["shadow_rays"] == out[3].stats["shadow_rays"] > 0


def test_kernels_refuse_arrays_of_the_wrong_kind():
    """The C kernels check format, rank, writability and lengths (a wrong call raises, it never
    reads past an array)."""
    from mrtool._native import raster as KR
    from mrtool._native import relief as K

    st_ = R.depth_stack([(synth.synth("noise", 8), 1.0, 1.0)])
    ok = [np.zeros(4) for _ in range(4)]
    K.intersect(0, *st_.args(), *ok, 8, 2, np.empty(4), 1)     # the right call runs
    with pytest.raises(TypeError, match="s0"):
        K.intersect(0, *st_.args(), np.zeros(4, np.float32), *ok[1:], 8, 2, np.empty(4), 1)
    with pytest.raises(TypeError, match="out"):
        K.intersect(0, *st_.args(), *ok, 8, 2, np.empty(4)[::-1], 1)   # not contiguous
    with pytest.raises(ValueError, match="same length"):
        K.intersect(0, *st_.args(), *ok, 8, 2, np.empty(5), 1)
    args = list(st_.args())
    args[1] = np.array([60], np.int64)                       # doff: the layer past dflat's end
    with pytest.raises(ValueError, match="outside dflat"):
        K.intersect(0, *args, *ok, 8, 2, np.empty(4), 1)
    tri_id = np.full((2, 2), -1, np.int32)
    with pytest.raises(ValueError, match="vertex"):
        KR.raster(np.zeros(3), np.zeros(3), np.ones(3), np.array([[0, 1, 3]], np.int32), 1.0, 1.0,
                  0.1, 0.0, tri_id, np.zeros((2, 2)), 1)
    with pytest.raises(TypeError, match="tri_id"):
        KR.raster(np.zeros(3), np.zeros(3), np.ones(3), np.array([[0, 1, 2]], np.int32), 1.0, 1.0,
                  0.1, 0.0, tri_id.astype(np.int64), np.zeros((2, 2)), 1)
