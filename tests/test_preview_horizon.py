"""preview --shadows horizon (issue 17): self-shadowing from the 8-azimuth horizon map, against the
exact shadow rays of the same render (share of covered pixels whose shadow agrees)."""

from __future__ import annotations

import numpy as np
import pytest

from mrtool import ao, io, maps, synth
from mrtool.errors import UsageError
from mrtool.preview import meshes, render

from .conftest import assert_clean_error, run_mrtool


def layer(d, s=0.05):
    return render.Layer(normal=maps.normals_from_depth(d, s), depth=d, ao=ao.bake_ao(d, s), depth_scale=s)


def shadow_masks(d, s=0.05, **kw):
    mesh = meshes.plane()
    out = {}
    for mode in ("off", "ray", "horizon"):
        out[mode] = render.render([layer(d, s)], mesh, size=(96, 96), shadows=mode, **kw).image
    covered = np.any(out["off"] != out["off"][0, 0], axis=2)
    ray = np.any(out["ray"] != out["off"], axis=2)
    hor = np.any(out["horizon"] != out["off"], axis=2)
    return covered, ray, hor


@pytest.mark.parametrize("kind", ["bricks", "pits"])
def test_horizon_shadows_agree_with_shadow_rays(kind):
    covered, ray, hor = shadow_masks(synth.synth(kind, 64))
    assert ray.sum() > 0.01 * covered.sum()  # the light casts shadows here at all
    agree = ((ray == hor) & covered).sum() / covered.sum()
    assert agree >= 0.95, agree
    # the horizon map's shadows are real shadows (precision), and it finds at least half of the
    # rays' (it misses narrow slivers: 8 azimuths interpolated, the map read bilinearly; 0.74 of
    # them at 128 texels and 256 pixels, measured in bench ao)
    assert (ray & hor).sum() >= 0.85 * hor.sum()
    assert (ray & hor).sum() >= 0.5 * ray.sum()


def test_flat_relief_has_no_horizon_shadows():
    covered, ray, hor = shadow_masks(np.full((32, 32), 0.5, np.float32))
    assert covered.sum() > 0 and not ray.any() and not hor.any()


def _mesh():
    return meshes.plane()


def test_horizon_shadows_need_one_layer_and_a_known_mode():
    d = synth.synth("bricks", 32)
    two = [layer(d), render.Layer(normal=None, depth=d, depth_scale=0.05, tile=2.0)]
    with pytest.raises(UsageError, match="one relief layer"):
        render.render(two, _mesh(), size=(16, 16), shadows="horizon")
    with pytest.raises(UsageError, match="--shadows"):
        render.render([layer(d)], _mesh(), size=(16, 16), shadows="soft")


def test_cli_shadows_option(tmp_path):
    d = synth.synth("bricks", 48)
    rgba = maps.pack_relief(maps.normals_from_depth(d, 0.05), ao.bake_ao(d, 0.05), d)
    relief = tmp_path / "r.png"
    io.write_image(relief, rgba, bits="16", metadata={"kind": "relief", "depth_scale": 0.05})
    out = tmp_path / "p.png"
    r = run_mrtool("preview", relief, "-o", out, "--shadows", "horizon", "--size", "64x64")
    assert r.returncode == 0, r.stderr
    assert io.read_image(out).metadata["params"]["shadows"] == "horizon"
    bad = run_mrtool("preview", relief, "-o", tmp_path / "q.png", "--shadows", "soft")
    assert_clean_error(bad, 2, "--shadows")


@pytest.mark.parametrize("kind,shape", [("noise", (64, 64)), ("bricks", (48, 48)), ("pits", (40, 56)),
                                        ("flat", (16, 16))])
def test_the_previews_eight_sweeps_give_a_full_bakes_horizon_map(kind, shape):
    """The preview bakes its horizon map at D = 8 (every compass azimuth one of the AO's sweeps)
    instead of D = 50 plus six extra sweeps: the same bytes, on square and non-square maps."""
    d = synth.synth(kind, max(shape))[: shape[0], : shape[1]].copy()
    full = ao.bake_ao_outputs(d, 0.08, bent_normal=False).horizons
    stats = {}
    got = render._horizon_map([(layer(d, 0.08), 0.08)], 1.0, stats)
    assert np.array_equal(got, full) and "horizon_bake_s" in stats
