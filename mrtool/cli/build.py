"""The build command: make the products of a recipe (mrtool.pipeline)."""

from __future__ import annotations

import sys

import click

from ..errors import MrtoolError, UsageError
from . import app
from .app import cli
from .options import say, scheduler_option


@cli.command(name="build")
@click.argument("recipe", metavar="RECIPE.toml")
@click.argument("targets", nargs=-1, metavar="[TARGET]...")
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=1, show_default=True, metavar="N",
              help="Build up to N independent products in parallel processes (threads per process: "
                   "the --threads total divided by N; 1 under make -j).")
@click.option("--dry-run", "-n", is_flag=True,
              help="Say what would be built and why (which input or parameter changed); build nothing.")
@click.option("--depfile", metavar="FILE",
              help="Write a make depfile: the outputs depend on the recipe and every input it read.")
@click.option("--force", is_flag=True,
              help="Rebuild everything the targets need, ignoring the cache; also replace an "
                   "existing output file that mrtool did not make.")
@click.option("--allow-outside", "allow_outside", is_flag=True,
              help="Let outputs resolve outside the recipe's folder (or its [build] root), and a "
                   "[build] root lie outside the folder mrtool runs from; off by default, see "
                   "docs/recipes.md.")
@click.option("--cache", "cache_dir", metavar="DIR",
              help="Cache folder (default: [build] cache in the recipe, else .mrtool-cache beside it).")
@click.option("-k", "--keep-going", "keep_going", is_flag=True,
              help="When a step fails, build everything that does not need it (as make -k), then fail "
                   "naming the outputs not made.")
@click.option("-v", "--verbose", is_flag=True, help="One line per product built and output written.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
@scheduler_option
def build_cmd(recipe, targets, jobs, dry_run, depfile, force, allow_outside, cache_dir, keep_going, verbose,
              quiet, scheduler):
    """Build the materials and previews of a recipe, recomputing only what changed.

    TARGETs name materials or previews of the recipe (default: all of them). Intermediates are
    cached by content; see docs/recipes.md for the recipe schema and Makefile use. With
    --scheduler, products run on a Dask cluster (the cache folder must be shared; -j is then the
    cluster's business), see docs/farm.md.
    """
    from ..farm.scheduler import resolve
    from ..tasks import build as task
    from ..threads import current

    if verbose and quiet:
        raise UsageError("-v/--verbose and -q/--quiet contradict each other: give one")
    spec = resolve(scheduler)
    executor = None
    if spec is not None:
        from ..farm.executor import executor_for

        executor = executor_for(spec)
    from .. import progress

    try:
        # the build draws its own status line, and its steps run on several threads: no bake's line
        with progress.showing(None):
            r = task.build(recipe, targets, jobs=jobs, dry_run=dry_run, depfile=depfile, force=force,
                           verbosity=0 if quiet else 2 if verbose else 1, cache=cache_dir,
                           threads=current(), stream=sys.stderr, executor=executor,
                           allow_outside=allow_outside, keep_going=keep_going)
    except MrtoolError as exc:
        if app._DEBUG and getattr(exc, "detail", ""):
            say(exc.detail.rstrip())
        raise
    if dry_run:
        if not quiet:
            click.echo(r["summary"])
    elif not quiet:
        say(r["summary"])
