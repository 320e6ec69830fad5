"""``mrtool info``: describe image files."""

from __future__ import annotations


def info(paths, *, as_json: bool = False, against=None) -> list[dict]:
    """Read each file and describe it (:func:`mrtool.inspect.describe`). Stops at the first bad file
    (the command describes several files one call each, passing over bad ones). With ``against``, a
    file that cannot be compared with that depth map is described, with ``against_error`` (the
    error's message) in place of ``against``.

    The files are read as :class:`mrtool.io.ImageStats`: OpenImageIO computes the statistics, and
    numpy is imported only to guess the kind of a 3- or 4-channel file that records none."""
    from .. import inspect, io
    from ..errors import MrtoolError

    results = [inspect.describe(io.read_image_stats(p, damaged_metadata_ok=True)) for p in paths]
    if against is not None:
        from .derive import against as compare  # issue 6

        for p, d in zip(paths, results, strict=True):
            try:
                d["against"] = compare(p, against)
            except MrtoolError as exc:   # the file is described all the same; the comparison's error
                d["against_error"] = str(exc)
    return results
