"""mrtool.errors.check_number: the one rule for numeric options and parameters."""

from __future__ import annotations

import math

import pytest

from mrtool.errors import InputError, UsageError, check_number, parse_size


@pytest.mark.parametrize("value, kw, want", [
    (0.0, {"low": 0.0}, 0.0),
    ("2.5", {"low": 0.0, "high": 2.5}, 2.5),
    (-7, {}, -7.0),
    (1e-300, {"low": 0.0, "low_open": True}, 1e-300),
])
def test_accepted_values_come_back_as_floats(value, kw, want):
    got = check_number(value, "--x", **kw)
    assert isinstance(got, float) and got == want


@pytest.mark.parametrize("value, kw, need", [
    (math.nan, {}, "must be a finite number"),
    (math.inf, {"low": 0.0}, "must be a finite number >= 0"),
    ("abc", {}, "must be a finite number"),
    (None, {}, "must be a finite number"),
    (True, {}, "must be a finite number"),
    (0.0, {"low": 0.0, "low_open": True}, "must be a finite number > 0"),
    (-1e-9, {"low": 0.0}, "must be a finite number >= 0"),
    (3.0, {"low": 0.0, "high": 2.0}, "must be a finite number >= 0 and <= 2"),
])
def test_refused_values_name_the_option_and_the_value(value, kw, need):
    with pytest.raises(UsageError) as e:
        check_number(value, "--x", **kw)
    assert str(e.value).startswith(f"--x {value!r}: {need}")


def test_the_hint_and_the_error_class_are_the_callers():
    with pytest.raises(InputError, match=r"^depth scale -1: must be a finite number > 0 \(tile widths\)$"):
        check_number(-1, "depth scale", low=0.0, low_open=True, hint="tile widths", error=InputError)


@pytest.mark.parametrize("value,want", [
    ("512x256", (512, 256)), ("64", (64, 64)), (" 32X16 ", (32, 16)), (48, (48, 48)), ((7, 9), (7, 9)),
    ([1, 16384], (1, 16384)),
])
def test_sizes_read_as_width_and_height(value, want):
    assert parse_size(value) == want


@pytest.mark.parametrize("value,need", [
    ("0x10", "1 to 16384"), ("16385", "1 to 16384"), ("-3", "1 to 16384"), ("x", "WxH"), ("64x", "WxH"),
    ("1.5", "WxH"), ("2x3x4", "WxH"), (True, "WxH"), ((2.0, 3), "WxH"), (None, "WxH"), ("", "WxH"),
])
def test_bad_sizes_name_the_option_and_the_value(value, need):
    with pytest.raises(UsageError) as e:
        parse_size(value, "--size")
    assert "--size" in str(e.value) and repr(value) in str(e.value) and need in str(e.value)


def test_a_size_limit_is_the_callers():
    assert parse_size("20000x8", max_side=20000) == (20000, 8)
    with pytest.raises(UsageError, match="1 to 100 pixels"):
        parse_size("101", "size", max_side=100)


def test_the_cli_prints_each_mrtool_warning_once_and_others_as_python_does(capsys):
    from mrtool.cli import app
    from mrtool.errors import MrtoolWarning

    text = "photo.jpg: a warning only this test gives"
    for _ in range(3):
        app._show_warning(MrtoolWarning(text), MrtoolWarning, __file__, 1)
    app._show_warning(MrtoolWarning(text + ", another"), MrtoolWarning, __file__, 1)
    app._show_warning(DeprecationWarning("old"), DeprecationWarning, __file__, 7)
    err = capsys.readouterr().err
    assert err.count(f"mrtool: warning: {text}\n") == 1
    assert f"mrtool: warning: {text}, another\n" in err
    assert "DeprecationWarning: old" in err and "mrtool: warning: old" not in err
    assert issubclass(MrtoolWarning, UserWarning)


@pytest.mark.parametrize("err, expected", [
    (OSError(28, "No space left on device", "out/depfile.d"),
     "mrtool: error: out/depfile.d: No space left on device (the disk is full or over quota)\n"),
    (OSError(13, "Permission denied", "x"), "mrtool: internal error: PermissionError"),
])
def test_a_full_disk_that_no_writer_worded_is_an_error_not_a_bug(monkeypatch, capsys, err, expected):
    from mrtool.cli import app

    def fail(*a, **k):
        raise err

    monkeypatch.setattr(app.cli, "main", fail)
    with pytest.raises(SystemExit) as exc:
        app.main(["info", "x.png"])
    assert exc.value.code == 1
    assert expected in capsys.readouterr().err
