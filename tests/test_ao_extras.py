"""Bent normals, horizon maps (mrtool.ao.bake_ao_outputs) and curvature (mrtool.curvature), issue 17.

References: tests/naive/ao.py marches the bilinear surface (every grid-line crossing, three points
inside each cell piece) in 128 azimuths for the bent normal, and at the swept horizon azimuths for
the horizon maps; the curvature is checked against the closed-form mean curvature of a sine surface.
Targets are the issue's (D = 50).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrtool import ao, curvature, synth
from mrtool.errors import UsageError

from .naive.ao import naive_bent_normal, naive_horizon_elevations
from .naive.curvature import sine_surface, stencil_curvature
from .test_ao import case

REF_AZIMUTHS = 128
SMOOTH = ["sine", "pits", "grooves"]
ROUGH = ["bricks-0.1", "noise-0.1", "real-0.05", "real-0.1", "nonsquare"]


@functools.cache
def baked(name, directions=50):
    d, s = case(name)
    return ao.bake_ao_outputs(d, s, directions=directions, filtered=False)


@functools.cache
def bent_truth(name):
    d, s = case(name)
    return naive_bent_normal(d, s, azimuths=REF_AZIMUTHS)


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def horizon_error_deg(bake, d, scale):
    """|horizon elevation - the marched reference's| in degrees, per texel and azimuth, at the
    bake's own horizon azimuths."""
    ref = naive_horizon_elevations(d, scale, [math.radians(a) for a in bake.horizon_azimuths])
    return np.degrees(np.abs(np.arcsin(bake.horizons.astype(np.float64)) - ref))


# ----------------------------------------------------------------------------------------------
# the reference's own derivation, by brute numerical integration


@pytest.mark.parametrize("elevation_deg", [0.0, 10.0, 37.0, 70.0, 89.0])
def test_reference_elevation_integrals_match_numerical_quadrature(elevation_deg):
    # in one azimuth: integral over e from e_h to pi/2 of omega cos(theta) cos(e) de, omega =
    # (cos e, 0, sin e); the reference uses cos^3(e_h) / 3 and (1 - sin^3(e_h)) / 3
    eh = math.radians(elevation_deg)
    e = np.linspace(eh, math.pi / 2, 200001)
    horiz = np.trapezoid(np.cos(e) * np.sin(e) * np.cos(e), e)
    up = np.trapezoid(np.sin(e) * np.sin(e) * np.cos(e), e)
    assert horiz == pytest.approx(math.cos(eh) ** 3 / 3, abs=1e-9)
    assert up == pytest.approx((1 - math.sin(eh) ** 3) / 3, abs=1e-9)


def test_bent_normal_at_the_centre_of_a_round_pit_points_straight_up():
    # a radially symmetric pit centred on a texel: every azimuth sees the same horizon from the
    # centre, so the horizontal parts cancel (in the reference exactly, by its 4-fold symmetric
    # azimuths; in mrtool's 50 rounded ones to within their asymmetry)
    n = 33
    y, x = np.mgrid[0:n, 0:n] - n // 2
    d = np.clip(1.0 - np.hypot(x, y) / 9.0, 0.0, 1.0).astype(np.float32)
    ref = naive_bent_normal(d, 0.1, azimuths=64)[n // 2, n // 2]
    got = ao.bake_ao_outputs(d, 0.1).bent_normal[n // 2, n // 2]
    assert math.hypot(ref[0], ref[1]) < 1e-9
    assert math.hypot(got[0], got[1]) < 0.01
    # off centre (half-way to the rim, towards +s), it leans back towards the centre (-s)
    ref_off = naive_bent_normal(d, 0.1, azimuths=64)[n // 2, n // 2 + 4]
    got_off = ao.bake_ao_outputs(d, 0.1).bent_normal[n // 2, n // 2 + 4]
    assert ref_off[0] < -0.02 and got_off[0] < -0.02
    assert abs(got_off[1]) < 0.01
    assert angle_deg(got_off.astype(np.float64), ref_off) < 0.5


# ----------------------------------------------------------------------------------------------
# accuracy against the brute-force reference


@pytest.mark.parametrize("name", SMOOTH)
def test_bent_normals_on_smooth_maps_within_one_degree(name):
    e = angle_deg(baked(name).bent_normal.astype(np.float64), bent_truth(name))
    assert e.mean() <= 1.0, (name, e.mean())


@pytest.mark.parametrize("name", ROUGH)
def test_bent_normals_on_rough_maps_within_three_degrees(name):
    e = angle_deg(baked(name).bent_normal.astype(np.float64), bent_truth(name))
    assert e.mean() <= 3.0, (name, e.mean())


@pytest.mark.parametrize("name", SMOOTH + ROUGH)
def test_horizons_match_the_marched_horizon_at_the_swept_azimuths(name):
    d, s = case(name)
    b = baked(name)
    e = horizon_error_deg(b, d, s)
    # every texel within 0.5 degrees (issue 17): the 45-degree azimuths of a square map run on
    # diagonal lines, where the sweep reads the cells' inner points as the reference does; on a
    # non-square map they are sloped lines, swept fine (every offset through texel centres, row
    # crossings and cell pieces' inner points)
    assert e.max() <= 0.5, (name, e.max(), np.unravel_index(np.argmax(e), e.shape))


def _stretched(name, h, w):
    return synth.depth_function(name, 32, seed=5)(
        *np.meshgrid((np.arange(w) + 0.5) / w, 1 - (np.arange(h) + 0.5) / h)).astype(np.float32)


@pytest.mark.parametrize("shape", [(32, 64), (64, 32), (24, 96), (30, 45)])
def test_horizons_of_non_square_maps_are_their_own_lines(shape):
    # bricks: sharp mortar walls. Before the fine sweeps, a texel half a row beside its line took
    # that line's horizon: up to 17 degrees off on a 64 x 32 map (2:1: two line offsets; 4:1 and
    # 3:2 need 4 and 3)
    d = _stretched("bricks", *shape)
    b = ao.bake_ao_outputs(d, 0.1, filtered=False, bent_normal=False)
    e = horizon_error_deg(b, d, 0.1)
    assert e.max() <= 0.5, (shape, e.max())


def test_horizons_at_the_foot_of_a_wall_on_a_non_square_map_match_the_hand_worked_angle():
    # hand case: a 2:1 map (16 rows, 32 columns), a wall at columns 20-23 (depth 0) on low ground
    # (depth 1). From a ground texel n columns left of the wall the highest point towards +s is the
    # wall's near top edge (the ramp before it rises linearly, the top behind it is farther):
    # tan(e) = S / (n / 32) at 0 degrees, S / (sqrt(2) n / 32) at 45 degrees (the line runs one
    # tile width in s per tile height in t, so it meets the wall sqrt(2) times farther), and
    # nothing along the wall (90 degrees)
    h, w, scale = 16, 32, 0.05
    d = np.ones((h, w), np.float32)
    d[:, 20:24] = 0.0
    b = ao.bake_ao_outputs(d, scale, filtered=False, bent_normal=False)
    assert b.horizon_azimuths[:3] == pytest.approx((0.0, 45.0, 90.0), abs=1e-9)
    for c in range(8, 20):
        n = 20 - c
        for m, run in ((0, n / w), (1, math.sqrt(2.0) * n / w)):
            x = scale / run
            assert np.allclose(b.horizons[:, c, m], x / math.sqrt(1 + x * x), atol=2e-6), (c, m)
        assert np.all(b.horizons[:, c, 2] == 0.0)


def test_horizons_of_maps_with_many_line_offsets(monkeypatch):
    # 27 x 20: a 45-degree line needs 27 offsets through texel centres, more than FINE_MAX_FAMILIES,
    # but the map is small (27 x 540 texel sweeps), so all run and every texel is exact; over the
    # budget, one family, each texel on the nearest line (as the AO), held to mean 0.5 and p99 2
    d = _stretched("noise", 20, 27)

    def errors():
        return horizon_error_deg(ao.bake_ao_outputs(d, 0.1, filtered=False, bent_normal=False), d, 0.1)

    assert ao._fine_families(-20, 27, 20) == 27
    assert errors().max() <= 0.5
    monkeypatch.setattr(ao, "FINE_MAX_TEXEL_SWEEPS", 0)
    assert ao._fine_families(-20, 27, 20) == 1
    e = errors()
    assert e.mean() <= 0.5 and np.percentile(e, 99) <= 2.0, (e.mean(), np.percentile(e, 99))
    assert e.max() > 0.5  # the fallback is what the budget trades away


def test_horizon_azimuths_are_the_eight_compass_directions():
    for shape in [(32, 32), (24, 40), (40, 24)]:
        d = synth.synth("noise", 64, seed=2)[: shape[0], : shape[1]]
        b = ao.bake_ao_outputs(d, 0.1)
        assert len(b.horizon_azimuths) == ao.HORIZON_AZIMUTHS == b.horizons.shape[2]
        for m, a in enumerate(b.horizon_azimuths):
            off = (a - 45.0 * m + 180.0) % 360.0 - 180.0
            assert abs(off) <= math.degrees(0.5 / min(shape)) + 1e-9, (shape, m, a)


def test_bent_normal_is_more_tilted_where_ao_is_lower_on_a_wall():
    # hand case: a single step (half the map high, half low): texels at the foot of the step look
    # away from it; their bent normal's x points away from the wall
    n = 32
    d = np.zeros((n, n), np.float32)
    d[:, n // 2:] = 1.0  # the right half is deep
    b = ao.bake_ao_outputs(d, 0.05, filtered=False)
    foot = b.bent_normal[:, n // 2]  # first deep column: the high wall is at -s
    assert np.all(foot[:, 0] > 0.05)  # leans towards +s, away from the wall
    top = b.bent_normal[:, 0]  # top plateau: sees the deep side's open sky only
    assert np.all(top == np.array([0.0, 0.0, 1.0], np.float32))  # the highest texels: open sky


# ----------------------------------------------------------------------------------------------
# exact cases and invariants


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (5, 1), (16, 16), (12, 30)])
@pytest.mark.parametrize("scale", [0.01, 0.2])
def test_flat_gives_up_zero_and_half_exactly(shape, scale):
    d = np.full(shape, 0.3, np.float32)
    b = ao.bake_ao_outputs(d, scale)
    assert np.all(b.ao == 1.0)
    assert np.all(b.bent_normal == np.array([0.0, 0.0, 1.0], np.float32))
    assert np.all(b.horizons == 0.0)
    assert np.all(curvature.curvature(d, scale) == 0.5)
    assert np.all(curvature.mean_curvature(d, scale) == 0.0)


@pytest.mark.parametrize("name", ["bricks-0.1", "nonsquare", "sine"])
def test_ao_is_byte_identical_to_a_plain_bake(name):
    d, s = case(name)
    for filtered in (True, False):
        assert ao.bake_ao_outputs(d, s, filtered=filtered).ao.tobytes() == ao.bake_ao(d, s, filtered=filtered).tobytes()
    only = ao.bake_ao_outputs(d, s, bent_normal=False, horizons=True)
    assert only.bent_normal is None and only.horizons is not None
    assert ao.bake_ao_outputs(d, s, bent_normal=True, horizons=False).horizons is None


def test_shared_and_extra_horizon_sweeps_give_the_same_bytes():
    # at D = 48 every horizon azimuth is one of the AO's (copied); at D = 50 six are swept extra;
    # the same line families give the same bytes either way
    d, s = case("noise-0.1")
    a = ao.bake_ao_outputs(d, s, directions=48).horizons
    b = ao.bake_ao_outputs(d, s, directions=50).horizons
    c = ao.bake_ao_outputs(d, s, directions=7).horizons
    assert a.tobytes() == b.tobytes() == c.tobytes()


@pytest.mark.parametrize("name", SMOOTH + ROUGH)
def test_the_horizon_map_alone_is_eight_sweeps_and_a_full_bakes_bytes(name):
    """bake_horizons (the preview's, and unpack's and a recipe's when no bent normal is wanted)
    bakes at D = 8: the same horizons and azimuths as a D = 50 bake."""
    d, s = case(name)
    full = ao.bake_ao_outputs(d, s, bent_normal=False)
    alone = ao.bake_horizons(d, s)
    assert alone.horizons.tobytes() == full.horizons.tobytes()
    assert alone.horizon_azimuths == full.horizon_azimuths and alone.bent_normal is None


def test_thread_count_and_sweep_kind_do_not_change_a_byte(monkeypatch):
    from mrtool import threads

    d = synth.synth("weave", 64)
    serial = ao.bake_ao_outputs(d, 0.1)
    monkeypatch.setattr(ao, "PARALLEL_MIN_TEXELS", 1)
    old = threads.current()
    try:
        threads.configure(1)
        one = ao.bake_ao_outputs(d, 0.1)
        threads.configure(3)
        two = ao.bake_ao_outputs(d, 0.1)
    finally:
        threads.configure(old)
    monkeypatch.setattr(ao, "LINE_ORDER", False)
    direct = ao.bake_ao_outputs(d, 0.1)
    for r in (one, two, direct):
        assert r.bent_normal.tobytes() == serial.bent_normal.tobytes()
        assert r.horizons.tobytes() == serial.horizons.tobytes()


def test_recomputed_azimuth_zero_is_counted_once(monkeypatch):
    d = synth.synth("bricks", 40)
    ref = ao.bake_ao_outputs(d, 0.1, directions=12)
    monkeypatch.setattr(ao, "RECOMPUTE_MIN_TEXELS", 1)
    again = ao.bake_ao_outputs(d, 0.1, directions=12)
    assert again.bent_normal.tobytes() == ref.bent_normal.tobytes()


def test_rolling_commutes_and_mirroring_mirrors_the_bent_normal():
    # not bit for bit: the sweep's line family is anchored to column 0, so a shifted map's texels
    # sit on other lines (half a texel at most, as in the AO's own test)
    d = synth.synth("noise", 48, seed=4)
    b = ao.bake_ao_outputs(d, 0.1)
    r = ao.bake_ao_outputs(np.roll(d, (5, -11), axis=(0, 1)), 0.1)
    rolled = np.roll(b.bent_normal, (5, -11), axis=(0, 1)).astype(np.float64)
    assert angle_deg(rolled, r.bent_normal.astype(np.float64)).mean() < 0.3
    hz = np.degrees(np.abs(np.arcsin(np.roll(b.horizons, (5, -11), axis=(0, 1))) - np.arcsin(r.horizons)))
    assert hz.mean() < 0.5
    m = ao.bake_ao_outputs(np.ascontiguousarray(d[:, ::-1]), 0.1).bent_normal[:, ::-1]
    flipped = b.bent_normal * np.array([-1.0, 1.0, 1.0], np.float32)
    assert angle_deg(m.astype(np.float64), flipped.astype(np.float64)).mean() < 0.5


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 10_000), st.floats(0.001, 0.5), st.integers(1, 24), st.integers(1, 24), st.integers(3, 40))
def test_outputs_are_in_range(seed, scale, h, w, n):
    d = np.random.default_rng(seed).random((h, w), dtype=np.float32)
    b = ao.bake_ao_outputs(d, scale, directions=n)
    assert np.all(np.isfinite(b.bent_normal)) and np.all(b.bent_normal[..., 2] >= 0.0)
    assert np.allclose(np.linalg.norm(b.bent_normal, axis=-1), 1.0, atol=1e-5)
    assert np.all((b.horizons >= 0.0) & (b.horizons <= 1.0))
    # the horizon sines are the sweep's own: AO's integrand is below the clear sky where they rise
    c = curvature.curvature(d, scale)
    assert np.all((c >= 0.0) & (c <= 1.0))


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 999), st.floats(-0.5, 0.5))
def test_constant_depth_offset_changes_no_extra_output(seed, offset):
    # the sweeps see heights relative to the map's top, and curvature second differences: adding a
    # constant to the depth leaves all of them as they were, up to float32 rounding of the sum
    d = synth.synth("noise", 24, seed=seed)
    a = ao.bake_ao_outputs(d, 0.1)
    b = ao.bake_ao_outputs(d + np.float32(offset), 0.1)
    assert np.abs(a.bent_normal - b.bent_normal).max() < 1e-5
    # a horizon a hair above flat can move by float32 rounding of the sum: 0.0014 degrees at worst
    # in the examples seen (sine 2.4e-5 at elevation 0.14 degrees), far under the 0.5-degree target
    elev = np.degrees(np.arcsin(a.horizons.astype(np.float64)) - np.arcsin(b.horizons.astype(np.float64)))
    assert np.abs(elev).max() < 0.01
    c = curvature.curvature(d, 0.1) - curvature.curvature(d + np.float32(offset), 0.1)
    assert np.abs(c).max() < 1e-6


# ----------------------------------------------------------------------------------------------
# curvature


@pytest.mark.parametrize("n, fs, ft, scale", [(128, 2, 3, 0.05), (96, 1, 1, 0.2), (200, 4, 2, 0.1)])
def test_curvature_of_a_sine_surface_within_one_percent(n, fs, ft, scale):
    d, kappa = sine_surface(n, 0.4, fs, ft, scale)
    k = curvature.mean_curvature(d, scale)
    peak = np.abs(kappa).max()
    assert np.abs(k - kappa).max() <= 0.01 * peak
    big = np.abs(kappa) >= 0.1 * peak
    assert np.all(np.abs(k[big] - kappa[big]) <= 0.01 * np.abs(kappa[big]) + 0.001 * peak)
    # and the mask is the documented map of it, in float32
    radius = 0.5 / peak * n  # texels: the peak maps to 0.75 / 0.25
    m = curvature.curvature(d, scale, radius=radius)
    assert np.abs((m - 0.5) * 2 / (radius / n) - kappa).max() <= 0.01 * peak


@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (7, 1), (2, 3), (15, 16), (16, 15), (33, 40), (70, 5)])
def test_blocked_curvature_is_the_whole_array_stencil_to_the_byte(shape):
    # mrtool.curvature works in blocks of BLOCK_ROWS rows on a wrap-padded copy; blocks that end
    # mid-map, maps shorter than a block and the wrapped border rows and columns must all give
    # exactly the plain np.roll stencil
    d = np.random.default_rng(sum(shape)).random(shape)
    for scale in (0.02, 0.3):
        assert curvature.mean_curvature(d, scale).tobytes() == stencil_curvature(d, scale).tobytes()


def test_curvature_sign_bumps_bright_pits_dark():
    d = synth.synth("pits", 64, radius=12)  # pits are deep (d = 1) in a flat top
    c = curvature.curvature(d, 0.1)
    cy, cx = np.unravel_index(np.argmax(d), d.shape)
    assert c[cy, cx] < 0.5  # bottom of a pit: concave
    bump = 1.0 - d  # the same shape turned inside out: domes
    assert curvature.curvature(bump, 0.1)[cy, cx] > 0.5


def test_curvature_of_a_sphere_cap_is_one_over_its_radius():
    # a dome z = sqrt(R^2 - r^2) near its apex (texels within R / 4 of it)
    n, R = 256, 0.3
    s = (np.arange(n) + 0.5) / n - 0.5
    S, T = np.meshgrid(s, -s)
    z = np.sqrt(np.maximum(R * R - S * S - T * T, 0.0))
    d = 1.0 - z / R  # depth scale R
    k = curvature.mean_curvature(d, R)
    near = S * S + T * T < (R / 4) ** 2
    assert np.abs(k[near] - 1.0 / R).max() <= 0.01 / R


@pytest.mark.parametrize("radius", [0, -1, float("nan"), "x"])
def test_curvature_refuses_bad_radius(radius):
    with pytest.raises(UsageError, match="radius"):
        curvature.curvature(np.zeros((4, 4)), 0.1, radius=radius)


def test_swept_horizon_azimuths_reuse_the_aos_own_sweeps():
    d, s = case("noise-0.1")
    compass = ao.bake_ao_outputs(d, s, bent_normal=False)
    swept = ao.bake_ao_outputs(d, s, bent_normal=False, horizon_azimuths="swept")
    step = 360.0 / 50
    for m, a in enumerate(swept.horizon_azimuths):
        assert abs((a - 45.0 * m + 180.0) % 360.0 - 180.0) <= step / 2 + 0.1, (m, a)
        assert any(abs(a - p) < 1e-9 for p in (math.degrees(x.phi) for x in ao._plan(*d.shape, 50)))
    # 0 and 180 degrees are the same lines either way: the same bytes
    for m in (0, 4):
        assert swept.horizons[..., m].tobytes() == compass.horizons[..., m].tobytes()
    e = horizon_error_deg(swept, d, s)
    assert e.mean() <= 0.5
    with pytest.raises(UsageError, match="at least 8"):
        ao.bake_ao_outputs(d, s, directions=7, horizon_azimuths="swept")
    with pytest.raises(UsageError, match="horizon azimuths"):
        ao.bake_ao_outputs(d, s, horizon_azimuths="north")
