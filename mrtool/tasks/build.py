"""Task: build a recipe (mrtool build). Issue 7; the work is done by mrtool.pipeline."""

from __future__ import annotations


def build(recipe, targets=(), *, jobs=1, dry_run=False, depfile=None, force=False,
          verbosity=1, cache=None, threads=None, stream=None, executor=None,
          allow_outside=False, keep_going=False) -> dict:
    """Build `targets` (material or preview names; all when empty) of the recipe file `recipe`.

    jobs: independent products run in that many processes (threads per process: the thread rule's
    total divided by jobs, one under `make -jN`). dry_run: decide and explain, build nothing.
    depfile: write a make depfile (outputs: recipe and every input). force: rebuild everything the
    targets need. verbosity: 0 quiet, 1 normal (live progress on a terminal), 2 one line per
    product. cache: cache folder (default: [build] cache of the recipe, `.mrtool-cache` beside it).
    stream: where progress goes (stderr). executor: a `mrtool.pipeline.executor.Executor` to run
    the products on (default: in this process, or `jobs` processes); the command line hands in
    `mrtool.farm.executor.executor_for(scheduler)` to run them on a Dask cluster (issue 8). Tasks
    do not import mrtool.farm; the environment (MRTOOL_SCHEDULER) is the command line's business.
    allow_outside: outputs may resolve outside the recipe's folder (or its [build] root); off by
    default (docs/recipes.md). keep_going: on a step's failure, build everything that does not
    need it (make -k), then fail naming the outputs not made.

    Returns the build report as a dict, with `summary`: the line (or dry-run listing) to print.
    """
    from mrtool.pipeline.engine import build as run_build
    from mrtool.pipeline.progress import summary

    report = run_build(recipe, targets, jobs=jobs, dry_run=dry_run, depfile=depfile, force=force,
                       verbosity=verbosity, cache=cache, threads=threads, stream=stream,
                       executor=executor, allow_outside=allow_outside, keep_going=keep_going)
    out = report.as_dict()
    out["summary"] = summary(report)
    return out
