"""Item 9: click's own usage errors (missing argument, bad value, unknown option or command) are
the same single `mrtool: error: ...` line as mrtool's, exit 2, pointing to the command's --help."""

from __future__ import annotations

import pytest

CASES = [
    (["bake-ao"], "Missing argument 'DEPTH...'", "mrtool bake-ao --help"),
    (["bake-ao", "x.png", "-o", "y.png", "--depth-scale", "abc"],
     "Invalid value for '--depth-scale': 'abc' is not a valid float", "mrtool bake-ao --help"),
    (["nosuch"], "No such command 'nosuch'", "mrtool --help"),
    (["build", "-j", "0", "x.toml"], "Invalid value for '-j' / '--jobs'", "mrtool build --help"),
    (["--threads", "0", "info", "x"], "Invalid value for '--threads'", "mrtool --help"),
    (["synth", "wobble", "-o", "x.png"], "'wobble' is not one of", "mrtool synth --help"),
    (["preview", "r.png", "-o", "p.png", "--frobnicate"], "No such option '--frobnicate'",
     "mrtool preview --help"),
    (["pack", "--normal", "n.png", "-o", "r.png", "--depth-scale", "0.1"],
     "Missing option '--depth'", "mrtool pack --help"),
]


@pytest.mark.parametrize("args,says,helps", CASES)
def test_click_usage_errors_are_one_line(mrtool, tmp_path, args, says, helps):
    r = mrtool(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("mrtool: error: "), lines
    assert says in lines[0] and f"see '{helps}'" in lines[0], lines
    assert "Usage:" not in r.stderr and r.stdout == ""
