"""Shared test helpers: run the installed console script, build odd files by hand."""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "fixtures"


def mrtool_executable() -> list[str]:
    """The installed console script (as users run it); falls back to ``python -m mrtool.cli``."""
    exe = Path(sys.executable).with_name("mrtool")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("mrtool")
    return [found] if found else [sys.executable, "-m", "mrtool.cli"]


def default_sigint() -> None:
    """preexec_fn for a child that a test sends SIGINT: a shell that runs the suite in the background
    (``cmd &``) sets SIGINT to "ignore", which children inherit and Python then respects, so the
    signal would never reach the tool; restore the default first."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_mrtool(*args, cwd=None, env=None, timeout=300) -> subprocess.CompletedProcess:
    full_env = dict(os.environ)
    if env:
        full_env.update(env)
    return subprocess.run(mrtool_executable() + [str(a) for a in args], capture_output=True, text=True,
                          cwd=cwd, env=full_env, timeout=timeout)


@pytest.fixture
def mrtool():
    return run_mrtool


def assert_clean_error(result: subprocess.CompletedProcess, code: int, *needles: str) -> None:
    """One-line ``mrtool: error:`` message (no traceback) naming what it should, and the exit code."""
    assert result.returncode == code, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    text = result.stderr
    for needle in needles:
        assert needle in text, (needle, text)


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def write_palette_png(path: Path, indices: np.ndarray, palette: np.ndarray) -> None:
    """An 8-bit palette PNG (colour type 3), written by hand: OpenImageIO cannot write one."""
    h, w = indices.shape
    raw = b"".join(b"\x00" + bytes(indices[r].astype(np.uint8)) for r in range(h))
    data = (b"\x89PNG\r\n\x1a\n"
            + png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
            + png_chunk(b"PLTE", bytes(palette.astype(np.uint8).reshape(-1)))
            + png_chunk(b"IDAT", zlib.compress(raw))
            + png_chunk(b"IEND", b""))
    path.write_bytes(data)


def write_dds_rgba(path: Path, rgba: np.ndarray) -> None:
    """An uncompressed 32-bit RGBA DDS (DDS_HEADER with a DDPF_RGB | DDPF_ALPHAPIXELS pixel format)."""
    h, w, _ = rgba.shape
    flags = 0x1 | 0x2 | 0x4 | 0x1000 | 0x8  # CAPS | HEIGHT | WIDTH | PIXELFORMAT | PITCH
    pf = struct.pack("<II4sIIIII", 32, 0x41, b"\0\0\0\0", 32, 0x000000FF, 0x0000FF00, 0x00FF0000, 0xFF000000)
    header = struct.pack("<IIIIIII", 124, flags, h, w, w * 4, 0, 0) + b"\0" * 44 + pf + struct.pack("<IIIII", 0x1000, 0, 0, 0, 0)
    path.write_bytes(b"DDS " + header + rgba.astype(np.uint8).tobytes())


@pytest.fixture
def reads(monkeypatch):
    """The paths ``mrtool.io.read_image`` is called with from now on, in order (a test of what a
    task reads, and how often)."""
    from mrtool import io

    seen = []
    read = io.read_image
    monkeypatch.setattr(io, "read_image", lambda path, *a, **k: seen.append(str(path)) or read(path, *a, **k))
    return seen
