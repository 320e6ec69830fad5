"""combine and pack paths that use mrtool.ao (issue 3): rebake, Eq. 6 per layer, pack --bake-ao."""

from __future__ import annotations

import numpy as np

from mrtool import ao as ao_mod
from mrtool import io, maps, synth
from mrtool.combine import combine, eq6_factor
from mrtool.layers import Layer
from mrtool.tasks import combine as task


def _layer(kind, size, scale, **kw):
    d = synth.synth(kind, size)
    return Layer(normal=maps.normals_from_depth(d, scale), ao=ao_mod.bake_ao(d, scale), depth=d,
                 depth_scale=scale, **kw)


def test_rebake_is_bake_ao_of_the_combined_depth():
    a = _layer("bricks", 32, 0.05)
    b = _layer("pits", 16, 0.03, wn=0.3, wd=0.3, tile=2)
    out = combine([a, b], ao="rebake")
    np.testing.assert_array_equal(out.ao, ao_mod.bake_ao(out.depth, out.depth_scale))
    # The AO mode changes nothing else.
    for normals in ("weighted", "derivative"):
        re = combine([a, b], ao="rebake", normals=normals)
        mul = combine([a, b], ao="multiply", normals=normals)
        np.testing.assert_array_equal(re.normal, mul.normal)
        np.testing.assert_array_equal(re.depth, mul.depth)
    # One layer alone: rebaking gives back that layer's own AO.
    alone = combine([a], ao="rebake")
    np.testing.assert_array_equal(alone.ao, a.ao)


def test_eq6_rescale_brings_each_layer_to_its_share_and_tile():
    a = _layer("bricks", 32, 0.05)
    b = _layer("grooves", 32, 0.05, wn=0.5, wd=0.5)
    c = _layer("pits", 16, 0.05, wn=1.0, wd=1.0, tile=2)
    assert eq6_factor(0.5, 1) == 0.5 and eq6_factor(1.0, 2) == 2.0
    # Same grid, tile 1: exactly the product of Eq. 6 with k = weight share.
    got = combine([a, b], ao="multiply", ao_rescale=True).ao
    want = ao_mod.rescale_ao(a.ao, 1.0) * ao_mod.rescale_ao(b.ao, 0.5)
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert np.all(got >= combine([a, b], ao="multiply").ao - 1e-6)  # a shallower layer occludes less
    # Tiled twice: twice as steep, so darker than its AO as baked.
    got = combine([c], (32, 32), ao="min", ao_rescale=True).ao
    plain = combine([c], (32, 32), ao="min").ao
    assert np.all(got <= plain + 1e-6) and got.mean() < plain.mean() - 1e-3


def test_pack_bake_ao(tmp_path):
    d = synth.synth("pits", 32)
    io.write_image(tmp_path / "d.png", d, bits="16")
    io.write_image(tmp_path / "n.png", maps.encode_normal(maps.normals_from_depth(d, 0.05)), bits="16")
    r = task.pack(tmp_path / "r.exr", normal=tmp_path / "n.png", depth=tmp_path / "d.png", bake_ao=True,
                  depth_scale=0.05, bits="float")
    assert r["ao"] == "baked" and r["warnings"] == []
    img = io.read_image(tmp_path / "r.exr")
    np.testing.assert_allclose(img.pixels[..., 2], ao_mod.bake_ao(img.pixels[..., 3], 0.05), atol=1e-6)
    assert img.metadata["params"]["ao"]["baked"] is True
    assert img.pixels[..., 2].min() < 0.9  # the pits really occlude


def test_cli_rebake(mrtool, tmp_path):
    d = synth.synth("bricks", 32)
    io.write_image(tmp_path / "r.png", maps.pack_relief(maps.normals_from_depth(d, 0.05), np.ones_like(d), d),
                   bits="16", metadata={"kind": "relief", "depth_scale": 0.05, "normal_convention": "opengl"})
    r = mrtool("combine", tmp_path / "r.png", "--ao", "rebake", "-o", tmp_path / "o.png")
    assert r.returncode == 0, r.stderr
    out = io.read_image(tmp_path / "o.png")
    assert out.metadata["params"]["ao"] == "rebake"
    np.testing.assert_allclose(out.pixels[..., 2], ao_mod.bake_ao(out.pixels[..., 3], 0.05), atol=1.5 / 65535)
    r = mrtool("combine", tmp_path / "r.png", "--ao", "rebake", "--ao-rescale", "-o", tmp_path / "x.png")
    assert r.returncode == 2 and "--ao-rescale" in r.stderr
