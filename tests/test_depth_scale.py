"""The one depth-scale rule (maps.check_depth_scale): finite, > 0, <= MAX_DEPTH_SCALE, everywhere.

Library functions name the value ("depth scale 0.0: ..."); the commands name the option
("--depth-scale 1e+30: ...") and exit 2 without writing anything.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrtool import ao, combine, derive, io, layers, maps, synth
from mrtool.errors import InputError, UsageError

from .conftest import assert_clean_error

BAD = (0, 0.0, -1.0, math.nan, math.inf, -math.inf, 1e30, 2 * maps.MAX_DEPTH_SCALE, "x", None, True)


@pytest.mark.parametrize("good", [1e-9, 0.05, 1, maps.MAX_DEPTH_SCALE])
def test_the_rule_accepts_every_positive_finite_scale_up_to_the_maximum(good):
    assert maps.check_depth_scale(good) == float(good)


@pytest.mark.parametrize("bad", BAD, ids=repr)
def test_the_rule_refuses_the_rest_naming_the_value(bad):
    with pytest.raises(UsageError) as e:
        maps.check_depth_scale(bad)
    assert str(e.value).startswith(f"depth scale {bad!r}: must be a finite number > 0 and <= 1e+06")
    with pytest.raises(InputError, match=r"^a.png: depth scale"):
        maps.check_depth_scale(bad, "a.png: depth scale", error=InputError)


@pytest.mark.parametrize("bad", [0.0, -0.5, math.nan, 1e30])
def test_every_library_entry_applies_the_rule(bad):
    d = synth.synth("bricks", 16)
    n = maps.normals_from_depth(d, 0.1)
    calls = [
        lambda: maps.normals_from_depth(d, bad),
        lambda: derive.normals(d, bad),
        lambda: derive.derive(np.zeros((4, 4)), depth_scale=bad),
        lambda: ao.bake_ao(d, bad),
        lambda: ao.bake_ao_partial(d, bad, 8, range(4)),
    ]
    for call in calls:
        with pytest.raises(UsageError, match=r"^depth scale "):
            call()
    layer = layers.Layer(normal=n, ao=np.ones_like(d), depth=d, depth_scale=bad, name="l.png")
    with pytest.raises(InputError, match=r"^l.png: depth scale "):
        combine.combine([layer])


def test_commands_name_the_option_and_write_nothing(mrtool, tmp_path):
    d = synth.synth("bricks", 16)
    io.write_image(tmp_path / "d.png", d, bits="16")
    io.write_image(tmp_path / "n.png", maps.encode_normal(maps.normals_from_depth(d, 0.1)), bits="16")
    io.write_image(tmp_path / "r.png", maps.pack_relief(maps.normals_from_depth(d, 0.1), np.ones_like(d), d),
                   bits="16", metadata={"kind": "relief", "depth_scale": 0.1})
    io.write_image(tmp_path / "ao.png", np.full((16, 16), 0.5, np.float32), bits="16",
                   metadata={"kind": "ao", "depth_scale": 0.1})
    o = str(tmp_path / "o.png")
    commands = {
        "bake-ao": ["bake-ao", tmp_path / "d.png", "-o", o],
        "normals": ["normals", tmp_path / "d.png", "-o", o],
        "pack": ["pack", "--normal", tmp_path / "n.png", "--depth", tmp_path / "d.png", "-o", o],
        "rescale-ao": ["rescale-ao", tmp_path / "ao.png", "-o", o],
        "preview": ["preview", tmp_path / "r.png", "-o", o, "--size", "8x8"],
        "derive": ["derive", tmp_path / "n.png", "--depth", o],
    }
    for name, args in commands.items():
        for bad in ("0", "1e30"):
            r = mrtool(*args, "--depth-scale", bad)
            shown = repr(float(bad))
            assert_clean_error(r, 2, f"--depth-scale {shown}: must be a finite number > 0")
            assert not (tmp_path / "o.png").exists(), name
