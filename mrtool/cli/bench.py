"""The bench command: benchmarks of mrtool.bench (time and error against a reference)."""

from __future__ import annotations

import os

import click

from ..errors import UsageError
from .app import cli
from .options import given, say


def _bench_names():
    from .. import bench

    return bench.names()


@cli.command()
@click.argument("names", nargs=-1, metavar="[NAME]...")
@click.option("--quick", is_flag=True, help="Smaller inputs and fewer repeats (a smoke test).")
@click.option("--write", is_flag=True, help="Also update the benchmark's section in the --doc file.")
@click.option("--doc", default="docs/benchmarks.md", show_default=True, metavar="FILE.md",
              help="Markdown file --write updates.")
def bench(names, quick, write, doc):
    """Benchmarks: time and error against a reference. NAME: one of the modules in mrtool/bench
    (default: all)."""
    from .. import bench as benchmarks
    from .. import progress

    known = _bench_names()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UsageError(f"bench {', '.join(unknown)}: unknown; available: {', '.join(known)}")
    if given("doc") and not write:
        raise UsageError("--doc names the file that --write updates; add --write, or drop --doc")
    if write:  # a benchmark can take minutes: find out now that its figures cannot be written
        from .. import io
        from ..errors import OutputError

        try:
            io.check_outputs({"--doc": doc})
        except OutputError as exc:
            hint = "" if given("doc") else (" (the default --doc is relative to the current folder: run "
                                            "from the project's folder, or give --doc)")
            raise OutputError(f"--doc {exc}{hint}") from None
    for name in names or known:
        say(f"mrtool bench {name} ...")
        # figures go beside the doc only when its sections are written
        figures = os.path.join(os.path.dirname(os.path.abspath(doc)), "bench") if write else None
        with progress.showing(None):   # hundreds of timed bakes: no line for each
            section = benchmarks.run(name, quick=quick, figures=figures)
        click.echo(section)
        if write:
            benchmarks.write_section(doc, name, section)
            say(f"updated {doc} ({name})")
