"""The azimuth-split AO bake: one huge map, its directions spread over a Dask cluster.

The paper's AO (Section IV-A) is the area of a polygon whose vertices are the horizon radii r_j
along D azimuths; mrtool.ao writes that area as a sum of triangles w_j r_j r_{j+1}, each term
rounded to a fixed-point integer, so partial sums over any split of the azimuths add *exactly*
(`mrtool.ao.bake_ao_partial`, `finish_ao`). Here:

1. the depth map goes to the cluster once (`Client.scatter`; workers fetch it from each other);
2. each task sweeps one contiguous run of azimuths over the whole torus and returns its share of
   the polygon sums, an (H, W) integer array (`split_azimuths`: runs of equal length; a run also
   sweeps the direction after its last one, for its closing triangle, so fewer, longer runs
   waste less);
3. the shares are added pairwise on the workers (a tree: each worker sends at most one array per
   level), the low-pass filter runs on the worker holding the total, and only the float32 AO
   map comes back.

The result is bit-identical to `mrtool.ao.bake_ao` on the same inputs, for any split (tests).
Transfers: the depth map once per worker that needs it (4 bytes/texel as float32), one share per
addition (4 bytes/texel: mrtool.ao's int32 sums), 4 bytes/texel back.
"""

from __future__ import annotations

from concurrent.futures import CancelledError

import numpy as np

from mrtool.errors import MrtoolError, UsageError
from mrtool.maps import check_depth_scale

#: Bytes of worker memory per texel one share needs at its peak: peak RSS of bake_ao_partial
#: over 25 of 50 azimuths on a 1024^2 map, one thread, measured 26.3 above the process's base,
#: plus the 4-byte map the worker holds (heights and their transpose, sums and their transpose,
#: radii in flight). Used to say how much memory a killed worker lacked.
BYTES_PER_TEXEL_PER_TASK = 30
#: Whole-bake attempts when the worker holding the scattered depth map dies (Dask cannot
#: recompute scattered data; a task lost with its worker is rerun by Dask itself).
ATTEMPTS = 3


def split_azimuths(directions: int, parts: int) -> list[tuple[int, ...]]:
    """`parts` contiguous runs of azimuth indices covering range(directions) exactly once.

    Runs differ in length by at most one; `parts` is capped at `directions`.
    """
    if isinstance(directions, bool) or not isinstance(directions, (int, np.integer)) or directions < 1:
        raise UsageError(f"directions must be a whole number >= 1, got {directions!r}")
    if isinstance(parts, bool) or not isinstance(parts, (int, np.integer)) or parts < 1:
        raise UsageError(f"the number of AO tasks must be a whole number >= 1, got {parts!r}")
    n, p = int(directions), min(int(parts), int(directions))
    bounds = [n * i // p for i in range(p + 1)]
    return [tuple(range(bounds[i], bounds[i + 1])) for i in range(p)]


def add_partials(a, b):
    """The share of the azimuths of `a` and of `b` together (exact integer sums)."""
    from mrtool.ao import AOPartial

    if a.sums.shape != b.sums.shape or a.directions != b.directions or a.depth_scale != b.depth_scale:
        raise UsageError("AO shares of different bakes cannot be added")
    overlap = set(a.indices) & set(b.indices)
    if overlap:
        raise UsageError(f"AO shares overlap in azimuths {sorted(overlap)[:10]}")
    return AOPartial(a.sums + b.sums, a.directions, tuple(sorted(a.indices + b.indices)),
                     a.depth_scale)


def _partial(depth, depth_scale, directions, indices, near_steps):
    from mrtool import ao, threads
    from mrtool.farm.scheduler import worker_slots

    threads.configure_shared(worker_slots())
    return ao.bake_ao_partial(depth, depth_scale, directions, indices, near_steps=near_steps)


def _finish(total, filtered):
    from mrtool import ao

    return ao.finish_ao(total, filtered=filtered)


def _check(depth, depth_scale, directions):
    from mrtool import ao

    d = np.asarray(depth)
    if d.ndim != 2 or d.shape[0] < 1 or d.shape[1] < 1:
        raise UsageError(f"depth must be a 2-D (H, W) array with H, W >= 1, got shape {d.shape}")
    if not np.issubdtype(d.dtype, np.number) or np.iscomplexobj(d):
        raise UsageError(f"depth must hold real numbers, got dtype {d.dtype}")
    if not np.all(np.isfinite(d)):
        raise UsageError(f"depth holds {int((~np.isfinite(d)).sum())} NaN/Inf values")
    check_depth_scale(depth_scale)
    if (isinstance(directions, bool) or not isinstance(directions, (int, np.integer))
            or not ao.MIN_DIRECTIONS <= directions <= ao.MAX_DIRECTIONS):
        raise UsageError(f"directions must be an integer from {ao.MIN_DIRECTIONS} to "
                         f"{ao.MAX_DIRECTIONS}, got {directions!r}")
    return np.ascontiguousarray(d)


def reduce_tree(client, futures, add, *, label="mrtool-ao"):
    """Add `futures` pairwise on the cluster until one is left (the order of additions does not
    matter: integer sums). Returns that future."""
    level = 0
    while len(futures) > 1:
        nxt = []
        for i in range(0, len(futures) - 1, 2):
            nxt.append(client.submit(add, futures[i], futures[i + 1], pure=False,
                                     key=f"{label}-add-{level}-{i // 2}-{_nonce()}"))
        if len(futures) % 2:
            nxt.append(futures[-1])
        futures = nxt
        level += 1
    return futures[0]


def _nonce() -> str:
    import uuid

    return uuid.uuid4().hex[:8]


def _nbytes(share):
    return int(share.sums.nbytes)


def _bake_once(client, d, depth_scale, directions, chunks, near_steps, filtered):
    tag = f"mrtool-ao-{_nonce()}"
    [dref] = client.scatter([d], hash=False)
    # Deal the tasks out over the workers: left to itself, the scheduler puts every task on the
    # worker holding the map (moving it looks dearer than the default 0.5 s guess of a task's
    # duration, so work stealing never kicks in) and the tasks run one after another there.
    # allow_other_workers: a task still runs elsewhere if its worker is busy or dies.
    workers = sorted(client.nthreads())
    futures = [client.submit(_partial, dref, depth_scale, directions, chunk, near_steps,
                             pure=False, key=f"{tag}-azimuths-{chunk[0]}-{chunk[-1]}",
                             workers=[workers[i % len(workers)]] if workers else None,
                             allow_other_workers=True)
               for i, chunk in enumerate(chunks)]
    total = reduce_tree(client, futures, add_partials, label=tag)
    result = client.submit(_finish, total, filtered, pure=False, key=f"{tag}-finish")
    try:
        share_bytes = client.submit(_nbytes, total, pure=False, key=f"{tag}-nbytes").result()
        return result.result(), share_bytes
    finally:
        for f in (dref, *futures, total, result):   # free the shares on the workers now
            f.release()


def bake_ao_split(depth, depth_scale, *, directions=50, filtered=True, client, parts=None,
                  near_steps=None, stats=None) -> np.ndarray:
    """`mrtool.ao.bake_ao` with its azimuths spread over the Dask cluster of `client`.

    depth: (H, W) depth in [0, 1] (0 = top); depth_scale >= 0 in tile widths; directions: D
    (paper: 50); filtered: the paper's low-pass filter at occluded texels. parts: number of tasks
    (default: the cluster's worker threads, at most D). Returns (H, W) float32 visibility in
    [0, 1], bit-identical to the local bake. `stats`, a dict if given, receives the split and the
    bytes moved (for the benchmark).
    """
    d = _check(depth, depth_scale, directions)
    if parts is None:
        parts = max(1, sum(client.nthreads().values()))
    chunks = split_azimuths(int(directions), parts)
    for attempt in range(1, ATTEMPTS + 1):
        try:
            ao, share_bytes = _bake_once(client, d, float(depth_scale), int(directions), chunks, near_steps,
                            bool(filtered))
            break
        except CancelledError:
            # The worker holding the scattered map died: Dask cannot recompute data it was given,
            # so everything that needed it is cancelled. Send the map again and redo the bake.
            if attempt == ATTEMPTS:
                raise MrtoolError(f"AO bake on the cluster: lost the depth map with a dead worker "
                                  f"{ATTEMPTS} times; giving up") from None
        except Exception as exc:
            from distributed import KilledWorker

            if isinstance(exc, KilledWorker):
                need = d.size * BYTES_PER_TEXEL_PER_TASK / 2**30
                raise MrtoolError(f"the Dask workers baking AO died repeatedly (out of memory? one "
                                  f"task on a {d.shape[1]}x{d.shape[0]} map needs about "
                                  f"{need:.1f} GiB per worker thread): {exc}") from None
            raise
    if stats is not None:
        stats.update(attempts=attempt, parts=len(chunks), chunks=[(c[0], c[-1]) for c in chunks],
                     depth_bytes=int(d.nbytes), share_bytes=share_bytes,
                     result_bytes=int(ao.nbytes))
    return ao


def baker(scheduler):
    """A function with ``mrtool.ao.bake_ao``'s signature that bakes on the cluster ``scheduler``
    names (see ``bake_ao_on``): what the command line hands to ``mrtool.tasks.ao.bake_ao``."""
    def bake(depth, depth_scale, *, directions=50, filtered=True):
        return bake_ao_on(scheduler, depth, depth_scale, directions=directions, filtered=filtered)

    return bake


def bake_ao_on(scheduler, depth, depth_scale, *, directions=50, filtered=True, parts=None):
    """`bake_ao_split` on the cluster `scheduler` names (an address string, a SchedulerSpec, or
    a connected distributed.Client, left open); "none" bakes locally with mrtool.ao.bake_ao."""
    from mrtool.farm.scheduler import SchedulerSpec, connect, parse

    if isinstance(scheduler, str):
        scheduler = parse(scheduler)
    if scheduler is None:
        from mrtool import ao

        return ao.bake_ao(depth, depth_scale, directions=directions, filtered=filtered)
    if not isinstance(scheduler, SchedulerSpec):
        return bake_ao_split(depth, depth_scale, directions=directions, filtered=filtered,
                             client=scheduler, parts=parts)
    _check(depth, depth_scale, directions)      # refuse bad input before connecting
    client = connect(scheduler)
    try:
        return bake_ao_split(depth, depth_scale, directions=directions, filtered=filtered,
                             client=client, parts=parts)
    finally:
        client.close()
