"""mrtool.combine (array API): Eqs. 1 and 2, AO merging, weights, tiling, depth scale, errors."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool import maps
from mrtool.combine import combine, is_whole
from mrtool.errors import InputError, UsageError
from mrtool.layers import Layer

TAU = 2 * np.pi


def grid(h, w, tile=1.0):
    """(s, t) at texel centres of an h x w map, times the tile factor (conventions)."""
    s = (np.arange(w) + 0.5) / w
    t = 1 - (np.arange(h) + 0.5) / h
    ss, tt = np.meshgrid(s, t)
    return tile * ss, tile * tt


# Two analytic, tileable depth maps and their exact gradients (dd/ds, dd/dt).
def d_a(s, t):
    return 0.5 + 0.3 * np.sin(TAU * s) * np.cos(TAU * t)


def g_a(s, t):
    return 0.3 * TAU * np.cos(TAU * s) * np.cos(TAU * t), -0.3 * TAU * np.sin(TAU * s) * np.sin(TAU * t)


def d_b(s, t):
    return 0.5 + 0.4 * np.sin(TAU * (s + 2 * t))


def g_b(s, t):
    c = np.cos(TAU * (s + 2 * t))
    return 0.4 * TAU * c, 0.8 * TAU * c


def surface_normal(ds, dt, scale):
    """Normal of z = scale (1 - d): normalize(-dz/ds, -dz/dt, 1) = normalize(scale dd/ds, scale dd/dt, 1)."""
    n = np.stack([scale * ds, scale * dt, np.ones_like(ds)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def analytic_layer(d, g, h, w, scale, ao=None, **kw):
    s, t = grid(h, w)
    depth = d(s, t).astype(np.float32)
    normal = surface_normal(*g(s, t), scale).astype(np.float32)
    if ao is None:
        ao = (0.6 + 0.4 * np.cos(TAU * s) ** 2).astype(np.float32)
    return Layer(normal=normal, ao=ao, depth=depth, depth_scale=scale, **kw)


def angle_deg(a, b):
    c = np.clip(np.sum(a * b, axis=-1), -1, 1)
    return np.degrees(np.arccos(c))


def random_layer(h, w, seed, **kw):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(h, w, 3)).astype(np.float32)
    n[..., 2] = np.abs(n[..., 2]) + 0.5
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return Layer(normal=n, ao=rng.random((h, w)).astype(np.float32),
                 depth=rng.random((h, w)).astype(np.float32), depth_scale=kw.pop("depth_scale", 0.05), **kw)


def test_eq1_eq2_against_continuous_functions_at_tiled_coordinates():
    # Base 64x64 once; detail 48x32 (non-square, other size) three times; output 80x96 (non-square).
    S = 0.05
    base = analytic_layer(d_a, g_a, 64, 64, S, wn=1.0, wd=1.0, tile=1)
    fine = analytic_layer(d_b, g_b, 48, 32, S, wn=0.3, wd=0.6, tile=3)
    out = combine([base, fine], (80, 96))
    s, t = grid(80, 96)
    # Eq. 2 with equal depth scales: the plain wd-weighted mean of the depths at (s, t), (3s, 3t).
    want_d = (1.0 * d_a(s, t) + 0.6 * d_b(3 * s, 3 * t)) / 1.6
    assert np.max(np.abs(out.depth - want_d)) < 2e-3
    # Eq. 1: the wn-weighted mean of the layers' own unit normals, back to unit length.
    n1 = surface_normal(*g_a(s, t), S)
    n2 = surface_normal(*g_b(3 * s, 3 * t), S)  # the layer's normal, read at the tiled point
    want_n = 1.0 * n1 + 0.3 * n2
    want_n /= np.linalg.norm(want_n, axis=-1, keepdims=True)
    assert np.max(angle_deg(out.normal, want_n)) < 0.1
    np.testing.assert_allclose(np.linalg.norm(out.normal, axis=-1), 1, atol=1e-5)


def test_derivative_normals_are_the_normals_of_the_combined_surface():
    S1, S2 = 0.05, 0.08
    base = analytic_layer(d_a, g_a, 64, 64, S1, wn=1.0, wd=1.0)
    fine = analytic_layer(d_b, g_b, 40, 40, S2, wn=0.3, wd=0.3, tile=2)
    out = combine([base, fine], (64, 64), normals="derivative")
    s, t = grid(64, 64)
    # The recorded surface: Z = S (1 - D) must be the base's full relief plus 0.3 of the detail's.
    z = S1 * (1 - d_a(s, t)) + 0.3 * S2 * (1 - d_b(2 * s, 2 * t))
    assert out.depth_scale == pytest.approx(S1 + 0.3 * S2)
    assert np.max(np.abs(out.depth_scale * (1 - out.depth) - z)) < 1e-4
    # Its exact normal: -dZ/ds = S1 dd_a/ds + 0.3 S2 * 2 * dd_b/du (tiling steepens the slope).
    ga, gb = g_a(s, t), g_b(2 * s, 2 * t)
    dzs = S1 * ga[0] + 0.3 * S2 * 2 * gb[0]
    dzt = S1 * ga[1] + 0.3 * S2 * 2 * gb[1]
    want = np.stack([dzs, dzt, np.ones_like(dzs)], -1)
    want /= np.linalg.norm(want, axis=-1, keepdims=True)
    assert np.max(angle_deg(out.normal, want)) < 0.05
    # Eq. 1 does not model the surface: here it is off by far more.
    eq1 = combine([base, fine], (64, 64), normals="weighted")
    assert np.max(angle_deg(eq1.normal, want)) > 1.0


def test_derivative_on_same_grid_is_exact_slope_sum():
    a = random_layer(8, 8, 1, wn=1.0, wd=1.0)
    b = random_layer(8, 8, 2, wn=0.5, wd=0.5)
    out = combine([a, b], normals="derivative")
    (pa, qa), (pb, qb) = maps.slopes_from_normals(a.normal), maps.slopes_from_normals(b.normal)
    np.testing.assert_allclose(out.normal, maps.normals_from_slopes(pa + 0.5 * pb, qa + 0.5 * qb), atol=1e-6)


def test_ao_multiply_and_min_are_exact():
    a = random_layer(9, 7, 3)
    b = random_layer(9, 7, 4, wn=0.2, wd=0.7)
    np.testing.assert_array_equal(combine([a, b], ao="multiply").ao, a.ao * b.ao)
    np.testing.assert_array_equal(combine([a, b], ao="min").ao, np.minimum(a.ao, b.ao))
    # A layer without depth (wd = 0) has no relief, so it occludes nothing.
    c = random_layer(9, 7, 5, wn=1.0, wd=0.0)
    np.testing.assert_array_equal(combine([a, b, c], ao="multiply").ao, a.ao * b.ao)


@pytest.mark.parametrize("w", [1.0, 0.3, 7.0])
def test_one_layer_alone_returns_that_layer(w):
    a = random_layer(12, 10, 6, wn=w, wd=w, depth_scale=0.07)
    out = combine([a])
    np.testing.assert_array_equal(out.depth, a.depth)
    np.testing.assert_array_equal(out.ao, a.ao)
    np.testing.assert_allclose(out.normal, a.normal, atol=1e-6)
    assert out.depth_scale == pytest.approx(0.07)
    d = combine([a], normals="derivative")
    np.testing.assert_allclose(d.normal, a.normal, atol=1e-5)


@pytest.mark.parametrize("normals", ["weighted", "derivative"])
def test_scaling_all_weights_changes_nothing(normals):
    def layers(c):
        return [random_layer(16, 16, 7, wn=1.0 * c, wd=1.0 * c),
                random_layer(8, 12, 8, wn=0.3 * c, wd=0.5 * c, tile=2)]

    ref = combine(layers(1.0), normals=normals)
    for c in (0.1, 4.0):
        got = combine(layers(c), normals=normals)
        np.testing.assert_allclose(got.depth, ref.depth, atol=1e-6)
        np.testing.assert_allclose(got.normal, ref.normal, atol=1e-6)
        np.testing.assert_allclose(got.ao, ref.ao, atol=1e-6)
        assert got.depth_scale == pytest.approx(ref.depth_scale)


def test_depth_scales_fold_into_eq2():
    # Layers with different depth scales: Z = sum_i u_i S_i (1 - d_i) exactly, u_i = wd_i / max wd.
    a = random_layer(6, 6, 9, wd=2.0, depth_scale=0.04)
    b = random_layer(6, 6, 10, wd=1.0, depth_scale=0.1)
    out = combine([a, b])
    z = 1.0 * 0.04 * (1 - a.depth) + 0.5 * 0.1 * (1 - b.depth)
    assert out.depth_scale == pytest.approx(0.04 + 0.05)
    np.testing.assert_allclose(out.depth_scale * (1 - out.depth), z, atol=1e-7)


def test_output_size_defaults_to_first_used_layer():
    a = random_layer(6, 10, 11)
    b = random_layer(4, 4, 12, tile=2)
    assert combine([a, b]).depth.shape == (6, 10)
    assert combine([b, a]).depth.shape == (4, 4)
    skipped = Layer(normal=None, ao=None, depth=None, depth_scale=None, wn=0, wd=0, name="never read")
    assert combine([skipped, b, a]).depth.shape == (4, 4)


def test_fractional_tile_refused_unless_seams_allowed():
    a = random_layer(8, 8, 13)
    b = random_layer(8, 8, 14, tile=2.5, name="fine.png")
    with pytest.raises(UsageError) as e:
        combine([a, b])
    msg = str(e.value)
    assert "fine.png" in msg and "2.5" in msg and "--allow-seams" in msg and "preview --layer" in msg
    out = combine([a, b], allow_seams=True)
    assert out.info["seamless"] is False
    assert is_whole(3.0) and not is_whole(14.5)
    # within the tolerance of 0 is not whole: 1e-9 repeats nothing (it passed, and baked a flat relief)
    assert is_whole(1.0) and not is_whole(1e-9) and not is_whole(0.0) and not is_whole(-2.0)


def test_bad_weights_and_tiles():
    a = random_layer(4, 4, 15)
    for kw, pat in [({"wn": -1}, "wn"), ({"wd": -0.5}, "wd"), ({"tile": 0}, "tile"),
                    ({"tile": -2}, "tile"), ({"wd": float("nan")}, "wd")]:
        with pytest.raises(UsageError, match=pat):
            combine([a, random_layer(4, 4, 16, **kw)])
    with pytest.raises(UsageError, match="wd=0"):
        combine([random_layer(4, 4, 17, wd=0), random_layer(4, 4, 18, wd=0)])
    with pytest.raises(UsageError, match="wn=0.*from-depth"):
        combine([random_layer(4, 4, 19, wn=0)])
    with pytest.raises(UsageError, match="--ao"):
        combine([a], ao="average")
    with pytest.raises(UsageError, match="--normals"):
        combine([a], normals="rnm")
    with pytest.raises(UsageError, match="--size"):
        combine([a], (0, 4))


def test_bad_layer_arrays_name_the_layer():
    good = random_layer(4, 4, 20)
    bad = random_layer(4, 4, 21, name="cracked.png")
    bad.depth = bad.depth * 3
    with pytest.raises(InputError, match=r"cracked.png: depth values span \[.*\]; depth \(0 = top, 1 = deepest\) lies in \[0, 1\]"):
        combine([good, bad])
    bad = random_layer(4, 4, 22, name="odd.exr")
    bad.ao = np.zeros((4, 5), np.float32)
    with pytest.raises(InputError, match="odd.exr: AO must have shape"):
        combine([good, bad])
    bad = random_layer(4, 4, 23, name="nan.exr")
    bad.normal[1, 1, 0] = np.nan
    with pytest.raises(InputError, match="nan.exr: normal holds NaN"):
        combine([good, bad])
    bad = random_layer(4, 4, 24, name="flat.png", depth_scale=0.0)
    with pytest.raises(InputError, match="flat.png: depth scale"):
        combine([good, bad])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), k=st.integers(-7, 7), tile=st.sampled_from([1, 2, 3]),
       wd=st.floats(0.05, 3), wn=st.floats(0.05, 3), offset=st.floats(-0.2, 0.2),
       normals=st.sampled_from(["weighted", "derivative"]), ao=st.sampled_from(["multiply", "min"]))
def test_invariants(seed, k, tile, wd, wn, offset, normals, ao):
    n = 12
    a = random_layer(n, n, seed)
    b = random_layer(n, n, seed + 1, wn=wn, wd=wd, tile=tile)
    out = combine([a, b], normals=normals, ao=ao)
    for arr in (out.depth, out.ao, out.normal):
        assert np.all(np.isfinite(arr))
    assert out.depth.min() >= 0 and out.depth.max() <= 1
    assert out.ao.min() >= 0 and out.ao.max() <= 1
    assert np.all(out.normal[..., 2] > 0)
    np.testing.assert_allclose(np.linalg.norm(out.normal, axis=-1), 1, atol=1e-5)
    # Shift in, shift out: the output shifted by k texels reads layer a at k and b at tile * k.
    a2 = Layer(normal=np.roll(a.normal, k, axis=1), ao=np.roll(a.ao, k, axis=1), depth=np.roll(a.depth, k, axis=1), depth_scale=a.depth_scale)
    kb = tile * k
    b2 = Layer(np.roll(b.normal, kb, axis=1), np.roll(b.ao, kb, axis=1), np.roll(b.depth, kb, axis=1),
               b.depth_scale, wn=wn, wd=wd, tile=tile)
    shifted = combine([a2, b2], normals=normals, ao=ao)
    np.testing.assert_allclose(shifted.depth, np.roll(out.depth, k, axis=1), atol=1e-5)
    np.testing.assert_allclose(shifted.normal, np.roll(out.normal, k, axis=1), atol=1e-4)
    np.testing.assert_allclose(shifted.ao, np.roll(out.ao, k, axis=1), atol=1e-5)
    # A constant depth offset in one layer moves D by a constant and leaves normals and AO alone.
    lo = np.clip(b.depth, 0.3, 0.7)  # room for the offset and resampling overshoot
    b3 = Layer(b.normal, b.ao, lo, b.depth_scale, wn=wn, wd=wd, tile=tile)
    b4 = Layer(b.normal, b.ao, lo + np.float32(offset), b.depth_scale, wn=wn, wd=wd, tile=tile)
    o3, o4 = combine([a, b3], normals=normals, ao=ao), combine([a, b4], normals=normals, ao=ao)
    shift = o4.depth - o3.depth
    np.testing.assert_allclose(shift, shift.mean(), atol=1e-5)
    np.testing.assert_array_equal(o4.normal, o3.normal)
    np.testing.assert_array_equal(o4.ao, o3.ao)
