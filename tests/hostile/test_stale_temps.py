"""Item 11: a write killed with kill -9 leaves a hidden `.NAME.PID.XXXX.mrtool-tmp.EXT` beside its
output; the next successful write of that output removes it (its process is gone, or the pid now
belongs to a younger process), and leaves a live writer's file alone."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from tests.conftest import mrtool_executable

from .helpers import tiny_recipe


def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _plant(folder, stem, ext, pid=None, age_s=0.0):
    import secrets

    rand = secrets.token_hex(4)          # like mkstemp's 8 random characters
    middle = f"{pid}.{rand}" if pid is not None else rand
    path = folder / f".{stem}.{middle}.mrtool-tmp{ext}"
    path.write_bytes(b"half a file")
    t = time.time() - age_s
    os.utime(path, (t, t))
    return path


def test_a_later_write_removes_what_killed_writers_left(mrtool, tmp_path):
    dead = _plant(tmp_path, "x", ".png", pid=_dead_pid())
    reused = _plant(tmp_path, "x", ".png", pid=1, age_s=10 * 365 * 86400)   # older than pid 1
    live = _plant(tmp_path, "x", ".png", pid=os.getpid())                   # a writer running now
    old_style = _plant(tmp_path, "x", ".png", age_s=2 * 3600)               # no pid, two hours old
    fresh_old_style = _plant(tmp_path, "x", ".png", age_s=1)
    other = _plant(tmp_path, "y", ".png", pid=_dead_pid())                  # another output's
    r = mrtool("synth", "flat", "-o", tmp_path / "x.png", "--size", "8")
    assert r.returncode == 0, r.stderr
    left = {p.name for p in tmp_path.iterdir()}
    assert dead.name not in left
    assert reused.name not in left
    assert old_style.name not in left
    assert {live.name, fresh_old_style.name, other.name, "x.png"} <= left


def test_kill_9_mid_write_then_a_rerun_leaves_no_temp_file(tmp_path):
    """A real writer killed with SIGKILL while its temp file exists (it is stopped there with
    SIGSTOP first, so the kill lands mid-write every time)."""
    script = (
        "import sys, os, signal, numpy as np\n"
        "from mrtool import io\n"
        "with io.atomic_output(sys.argv[1]) as tmp:\n"
        "    open(tmp, 'wb').write(b'partial')\n"
        "    os.kill(os.getpid(), signal.SIGSTOP)\n"
    )
    out = tmp_path / "ao.png"
    p = subprocess.Popen([sys.executable, "-c", script, str(out)])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any(".mrtool-tmp" in n for n in os.listdir(tmp_path)):
        time.sleep(0.01)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    assert [n for n in os.listdir(tmp_path) if ".mrtool-tmp" in n]        # it did leave one
    assert not out.exists()
    r = subprocess.run(mrtool_executable() + ["synth", "pits", "-o", str(out), "--size", "8"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["ao.png"]


def test_build_outputs_too(mrtool, tmp_path):
    proj = tmp_path / "proj"
    recipe = tiny_recipe(proj)
    (proj / "out").mkdir()
    stale = _plant(proj / "out", "m", ".png", pid=_dead_pid())
    r = mrtool("build", recipe)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(proj / "out")) == ["m.png"], stale


def test_a_zombie_writer_counts_as_gone():
    """kill -9 of a build's process group leaves its workers as zombies until init reaps them: a
    rerun at once must still see their temp folders and files as stale."""
    from mrtool import io

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:       # exited, not yet reaped: a zombie
        with open(f"/proc/{p.pid}/stat") as f:
            if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                break
        time.sleep(0.01)
    try:
        assert not io.pid_alive(p.pid)
        assert io.pid_alive(os.getpid())
    finally:
        p.wait()
