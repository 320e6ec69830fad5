"""Layer specs PATH[:wn=W,wd=W,tile=T]."""

from __future__ import annotations

import pytest

from mrtool.errors import UsageError
from mrtool.layers import LayerSpec, parse_layer_spec


def test_defaults_and_values():
    assert parse_layer_spec("a.png") == LayerSpec("a.png", 1.0, 1.0, 1.0)
    assert parse_layer_spec("dir/b.png:wn=0.3,wd=0.5,tile=14.5") == LayerSpec("dir/b.png", 0.3, 0.5, 14.5)
    assert parse_layer_spec("C:/x.png:tile=2") == LayerSpec("C:/x.png", 1.0, 1.0, 2.0)
    assert parse_layer_spec("odd:name.png") == LayerSpec("odd:name.png")
    assert parse_layer_spec("z.png:wn=0,wd=0").unused


@pytest.mark.parametrize("spec,needle", [
    ("a.png:wn=-1", "weights must be >= 0"), ("a.png:tile=0", "tile factor must be 0.0001 to 10000"),
    ("a.png:tile=1e9", "tile factor must be 0.0001 to 10000"), ("a.png:tile=1e-9", "must be 0.0001 to 10000"),
    ("a.png:tile=x", "not a number"), ("a.png:size=2", "unknown key"), ("a.png:wn=1,wn=2", "given twice"),
    (":wn=1", "no file path"), ("a.png:wd=nan", "finite"),
])
def test_bad_specs(spec, needle):
    with pytest.raises(UsageError, match=needle):
        parse_layer_spec(spec)
