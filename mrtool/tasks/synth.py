"""``mrtool synth``: write a synthetic tileable depth map."""

from __future__ import annotations


def synth(kind: str, out, *, size: int = 256, seed: int = 0, bits: str | None = None) -> dict:
    """Write the synthetic depth map ``kind`` (see :mod:`mrtool.synth`) of ``size`` texels to ``out``."""
    from .. import io
    from .. import synth as synthesis

    bits = io.resolve_bits(bits, None, out, default="16")
    io.check_outputs({"-o": out})
    io.check_readable_size(size, size, "--size")   # as combine: nothing no command reads back
    io.note_result_size(size, size, 1, "--size")
    depth = synthesis.synth(kind, size, seed=seed)
    io.write_image(out, depth, bits=bits, metadata={
        "kind": "depth",
        "params": {"synth": kind, "size": size, "seed": seed},
    })
    return {"written": [str(out)], "kind": kind, "size": size, "bits": bits}
