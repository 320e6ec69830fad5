"""mrtool.synth: deterministic, tileable, exactly the documented functions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrtool import inspect, maps, synth
from mrtool.errors import UsageError


@pytest.mark.parametrize("kind", synth.KINDS)
def test_kinds_are_in_range_deterministic_and_tile(kind):
    a = synth.synth(kind, 64)
    assert a.shape == (64, 64) and a.dtype == np.float32
    assert np.all((a >= 0) & (a <= 1)) and np.all(np.isfinite(a))
    assert np.array_equal(a, synth.synth(kind, 64))
    assert inspect.seam_score(a[:, :, None])["tiles"]


@pytest.mark.parametrize("kind", synth.KINDS)
def test_function_matches_grid_and_is_periodic(kind):
    f = synth.depth_function(kind, 32)
    s, t = maps.texel_centres(32, 32)
    assert np.allclose(np.clip(f(s, t), 0, 1), synth.synth(kind, 32), atol=1e-6)
    rng = np.random.default_rng(0)
    ps, pt = rng.random(200), rng.random(200)
    assert np.allclose(f(ps + 1, pt - 2), f(ps, pt), atol=1e-9)


def test_pit_and_groove_geometry():
    n = 40
    pit = synth.synth("pits", n, radius=10)
    c = n // 2
    assert pit[c, c] == 1 and pit[c, c + 9] == 1 and pit[c, c + 10] == 0
    groove = synth.synth("grooves", n, half_width=5)
    assert groove[:, c - 4: c + 5].min() == 1 and groove[:, c + 5].max() == 0 and groove[:, c - 5].max() == 0
    assert np.all(groove == groove[0])  # runs along t: every row identical


def test_sine_values():
    d = synth.synth("sine", 8, periods=1)
    s, t = maps.texel_centres(8, 8)
    assert np.allclose(d, 0.5 + 0.5 * np.sin(2 * np.pi * s) * np.sin(2 * np.pi * t), atol=1e-7)


def test_noise_seed_changes_it():
    assert not np.array_equal(synth.synth("noise", 32, seed=1), synth.synth("noise", 32, seed=2))


def test_bad_arguments():
    with pytest.raises(UsageError, match="use one of"):
        synth.synth("marble", 8)
    with pytest.raises(UsageError, match="--size"):
        synth.synth("flat", 0)
    with pytest.raises(UsageError, match="unknown parameter"):
        synth.synth("sine", 8, wobble=2)


@settings(max_examples=20, deadline=None)
@given(st.sampled_from(synth.KINDS), st.integers(1, 24))
def test_any_size_is_finite_and_in_range(kind, size):
    a = synth.synth(kind, size)
    assert a.shape == (size, size)
    assert np.all(np.isfinite(a)) and a.min() >= 0 and a.max() <= 1
