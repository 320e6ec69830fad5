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

Issue 17's extra outputs come out of the same split (`bake_outputs_split`): a share also carries
the bent normal's quadrature sums over its azimuths (3 float32 per texel; float sums, so the bent
normal agrees with the local bake to float32 rounding, not bit for bit) and the horizon maps it
makes (each horizon is one azimuth's sweep: made by exactly one task, bit-identical). Curvature
needs no sweep (a 3x3 stencil of the depth); the command computes it where it runs.
"""

from __future__ import annotations

from concurrent.futures import CancelledError

import numpy as np

from mrtool.ao import DEFAULT_DIRECTIONS
from mrtool.errors import MrtoolError, UsageError
from mrtool.maps import check_depth_scale

#: Bytes of worker memory per texel one share needs at its peak: peak RSS of bake_ao_partial
#: over 25 of 50 azimuths on a 1024^2 map, one thread, measured 26.3 above the process's base,
#: plus the 4-byte map the worker holds (heights and their transpose, sums and their transpose,
#: radii in flight). Used to say how much memory a killed worker lacked.
BYTES_PER_TEXEL_PER_TASK = 30
#: The same for a task that also makes the bent normal's sums and horizon maps
#: (`bake_outputs_split`): bake_outputs_partial over 25 of 50 azimuths with the bent normal and
#: 4 of the 8 horizons, 1024^2, one thread, on the native sweep (mrtool/_native/ao.c), measured
#: 55 above the process's base, plus the map. (The plain share measured 14 in the same run: the
#: figure above predates the native sweep and is an upper bound.)
BYTES_PER_TEXEL_EXTRAS = 59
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


def _outputs_partial(depth, depth_scale, directions, indices, near_steps, bent_normal, horizons, horizon_azimuths):
    from mrtool import ao, threads
    from mrtool.farm.scheduler import worker_slots

    threads.configure_shared(worker_slots())
    return ao.bake_outputs_partial(depth, depth_scale, directions, indices, bent_normal=bent_normal,
                                   horizons=horizons, horizon_azimuths=horizon_azimuths, near_steps=near_steps)


def _add_outputs(a, b):
    from mrtool import ao

    return ao.add_outputs(a, b)


def _finish_outputs(total, filtered):
    from mrtool import ao

    return ao.finish_outputs(total, filtered=filtered)


def assign_horizons(chunks, sources) -> list[list[int]]:
    """Which share makes each of the 8 horizon maps: the share that sweeps its source azimuth
    (``sources``: :func:`mrtool.ao.horizon_sources`; free there), and those swept on their own
    dealt out one at a time to the share with the fewest sweeps so far (a share of m azimuths
    sweeps m + 1). Returns, per chunk, the horizon indices it makes."""
    out = [[] for _ in chunks]
    load = [len(c) + 1 for c in chunks]
    for m, j in enumerate(sources):
        if j is not None:
            out[next(i for i, c in enumerate(chunks) if j in c)].append(m)
    for m, j in enumerate(sources):
        if j is None:
            i = min(range(len(chunks)), key=lambda i: (load[i], i))
            out[i].append(m)
            load[i] += 1
    return out


def _check(depth, depth_scale, directions):
    """The local bake's own checks (``mrtool.ao``), made before anything is sent to the cluster."""
    from mrtool import ao

    d = ao.check_depth(depth)
    check_depth_scale(depth_scale)
    ao.check_directions(directions)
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
    if hasattr(share, "sums"):
        return int(share.sums.nbytes)
    return int(share.ao.sums.nbytes + (0 if share.bent is None else share.bent.nbytes)
               + sum(h.nbytes for h in share.horizons.values()))


def _bake_once(client, d, depth_scale, directions, chunks, near_steps, filtered, extras=None):
    """One try of the split bake. ``extras``: None (plain AO), or (bent_normal, horizons per
    chunk, horizon_azimuths) to make :class:`mrtool.ao.OutputsPartial` shares instead."""
    tag = f"mrtool-ao-{_nonce()}"
    [dref] = client.scatter([d], hash=False)
    # Deal the tasks out over the workers: left to itself, the scheduler puts every task on the
    # worker holding the map (moving it looks dearer than the default 0.5 s guess of a task's
    # duration, so work stealing never kicks in) and the tasks run one after another there.
    # allow_other_workers: a task still runs elsewhere if its worker is busy or dies.
    workers = sorted(client.nthreads())

    def task(i, chunk):  # the function and arguments of share i
        if extras is None:
            return _partial, dref, depth_scale, directions, chunk, near_steps
        bent, hz, mode = extras
        return _outputs_partial, dref, depth_scale, directions, chunk, near_steps, bent, hz[i], mode

    futures = [client.submit(*task(i, chunk), pure=False, key=f"{tag}-azimuths-{chunk[0]}-{chunk[-1]}",
                             workers=[workers[i % len(workers)]] if workers else None,
                             allow_other_workers=True)
               for i, chunk in enumerate(chunks)]
    add, finish = (add_partials, _finish) if extras is None else (_add_outputs, _finish_outputs)
    total = reduce_tree(client, futures, add, label=tag)
    result = client.submit(finish, total, filtered, pure=False, key=f"{tag}-finish")
    try:
        share_bytes = client.submit(_nbytes, total, pure=False, key=f"{tag}-nbytes").result()
        return result.result(), share_bytes
    finally:
        for f in (dref, *futures, total, result):   # free the shares on the workers now
            f.release()


def bake_ao_split(depth, depth_scale, *, directions=DEFAULT_DIRECTIONS, filtered=True, client, parts=None,
                  near_steps=None, stats=None) -> np.ndarray:
    """`mrtool.ao.bake_ao` with its azimuths spread over the Dask cluster of `client`.

    depth: (H, W) depth in [0, 1] (0 = top); depth_scale >= 0 in tile widths; directions: D
    (paper: 50); filtered: the paper's low-pass filter at occluded texels. parts: number of tasks
    (default: the cluster's worker threads, at most D). Returns (H, W) float32 visibility in
    [0, 1], bit-identical to the local bake. `stats`, a dict if given, receives the split and the
    bytes moved (for the benchmark).
    """
    d = _check(depth, depth_scale, directions)
    return _split_bake(client, d, depth_scale, directions, filtered, parts, near_steps, stats, None)


def bake_outputs_split(depth, depth_scale, *, directions=DEFAULT_DIRECTIONS, filtered=True, bent_normal=True, horizons=True,
                       horizon_azimuths="compass", client, parts=None, near_steps=None, stats=None):
    """`mrtool.ao.bake_ao_outputs` (AO, bent normal, 8-azimuth horizon map) with its azimuths
    spread over the Dask cluster of `client`, as `bake_ao_split`.

    Each task sweeps a run of azimuths and returns its share of the AO sums, of the bent normal's
    sums (3 float32 per texel) and the horizon maps whose azimuth it sweeps anyway (one float32
    per texel each); the compass horizons no AO azimuth shares (six at D = 50) are dealt out to
    the tasks with the fewest sweeps (`assign_horizons`). Returns a `mrtool.ao.AOBake`: the AO and
    the horizons bit-identical to the local bake, the bent normal within float32 rounding of the
    sums' order (at most 3e-7 per component, tested).
    """
    from mrtool import ao

    d = _check(depth, depth_scale, directions)
    sources = ao.horizon_sources(d.shape, int(directions), horizon_azimuths) if horizons else []
    if not bent_normal and not horizons:
        return ao.AOBake(bake_ao_split(d, depth_scale, directions=directions, filtered=filtered, client=client,
                                       parts=parts, near_steps=near_steps, stats=stats), None, None, ())
    return _split_bake(client, d, depth_scale, directions, filtered, parts, near_steps, stats,
                       (bool(bent_normal), sources, horizon_azimuths))


def _split_bake(client, d, depth_scale, directions, filtered, parts, near_steps, stats, extras):
    if parts is None:
        parts = max(1, sum(client.nthreads().values()))
    chunks = split_azimuths(int(directions), parts)
    if extras is not None:
        bent, sources, mode = extras
        extras = (bent, assign_horizons(chunks, sources), mode)
    for attempt in range(1, ATTEMPTS + 1):
        try:
            result, share_bytes = _bake_once(client, d, float(depth_scale), int(directions), chunks, near_steps,
                                             bool(filtered), extras)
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
                need = d.size * (BYTES_PER_TEXEL_PER_TASK if extras is None else BYTES_PER_TEXEL_EXTRAS) / 2**30
                raise MrtoolError(f"the Dask workers baking AO died repeatedly (out of memory? one "
                                  f"task on a {d.shape[1]}x{d.shape[0]} map needs about "
                                  f"{need:.1f} GiB per worker thread): {exc}") from None
            raise
    if stats is not None:
        arrays = [result] if extras is None else [a for a in (result.ao, result.bent_normal, result.horizons)
                                                  if a is not None]
        stats.update(attempts=attempt, parts=len(chunks), chunks=[(c[0], c[-1]) for c in chunks],
                     depth_bytes=int(d.nbytes), share_bytes=share_bytes,
                     result_bytes=int(sum(a.nbytes for a in arrays)))
        if extras is not None:
            stats["horizons_by_task"] = extras[1]
    return result


def baker(scheduler):
    """A function with ``mrtool.ao.bake_ao``'s signature that bakes on the cluster ``scheduler``
    names (see ``bake_ao_on``): what the command line hands to ``mrtool.tasks.ao.bake_ao``."""
    def bake(depth, depth_scale, *, directions=50, filtered=True):
        return bake_ao_on(scheduler, depth, depth_scale, directions=directions, filtered=filtered)

    return bake


def outputs_baker(scheduler):
    """A function with ``mrtool.ao.bake_ao_outputs``'s signature that bakes on the cluster
    ``scheduler`` names (``bake_outputs_split``): what the command line hands to
    ``mrtool.tasks.ao.bake_ao`` as ``bake_outputs``."""
    def bake(depth, depth_scale, *, directions=50, filtered=True, bent_normal=True, horizons=True,
             horizon_azimuths="compass", near_steps=None):
        from mrtool.farm.scheduler import SchedulerSpec, connect, parse

        spec = parse(scheduler) if isinstance(scheduler, str) else scheduler
        kw = dict(directions=directions, filtered=filtered, bent_normal=bent_normal, horizons=horizons,
                  horizon_azimuths=horizon_azimuths, near_steps=near_steps)
        if spec is None:
            from mrtool import ao

            return ao.bake_ao_outputs(depth, depth_scale, **kw)
        if not isinstance(spec, SchedulerSpec):
            return bake_outputs_split(depth, depth_scale, client=spec, **kw)
        _check(depth, depth_scale, directions)      # refuse bad input before connecting
        client = connect(spec)
        try:
            return bake_outputs_split(depth, depth_scale, client=client, **kw)
        finally:
            client.close()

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
