"""Progress display and the build's summary text.

On a terminal (stderr is a TTY) one status line is redrawn in place: done/total, what is running,
elapsed time. Otherwise (make, CI logs) nothing is printed while building but the steps' warnings,
and the command prints one summary line at the end; `-q` prints nothing; `-v` prints one line per
product and output, each product's warnings under it.
"""

from __future__ import annotations

import time


class Progress:
    def __init__(self, stream, *, verbosity: int = 1, live: bool | None = None):
        self.stream = stream
        self.verbosity = verbosity
        isatty = getattr(stream, "isatty", lambda: False)
        self.live = (verbosity >= 1 and bool(isatty())) if live is None else live
        self.total = 0
        self.count = 0
        self.running: list[str] = []
        self.t0 = time.perf_counter()
        self.drawn = False

    def _line(self, text: str) -> None:
        if self.drawn:
            self.stream.write("\r\033[K")
            self.drawn = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def _draw(self) -> None:
        if not self.live:
            return
        run = ", ".join(self.running[:3]) + (" ..." if len(self.running) > 3 else "")
        text = (f"mrtool build: [{self.count}/{self.total}] {time.perf_counter() - self.t0:5.1f} s"
                + (f"  building {run}" if run else ""))
        self.stream.write("\r\033[K" + text[:150])
        self.stream.flush()
        self.drawn = True

    def start(self, products: int, outputs: int) -> None:
        self.total = products
        self._draw()

    def started(self, name: str) -> None:
        self.running.append(name)
        self._draw()

    def finished(self, name: str, seconds: float, warnings=(), why=()) -> None:
        self.count += 1
        if name in self.running:
            self.running.remove(name)
        if self.verbosity >= 2:
            self._line(f"built {name} ({seconds:.2f} s)" + (": " + "; ".join(why) if why else ""))
            for w in warnings:   # the step's own warnings (e.g. bake-ao: "does not tile")
                self._line(f"  {name}: warning: {w}")
        elif self.verbosity == 1:   # a warning is news at every verbosity but -q
            for w in warnings:
                self._line(f"mrtool: warning: {name}: {w}")
        self._draw()

    def failed(self, name: str) -> None:
        if name in self.running:
            self.running.remove(name)
        self._draw()

    def error(self, text: str) -> None:
        """A failed step's message while the build goes on (--keep-going): shown at every verbosity."""
        self._line(f"mrtool: error: {text}")
        self._draw()

    def wrote(self, path: str) -> None:
        if self.verbosity >= 2:
            self._line(f"wrote {path}")
            self._draw()

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self.drawn = False


def summary(report) -> str:
    """One line for the end of a build (or the dry run's listing, several lines)."""
    if report.dry_run:
        return dry_run_text(report)
    n_out = len(report.written)
    if report.nothing_to_do:
        return (f"mrtool build: nothing to do, {len(report.up_to_date)} output"
                f"{'' if len(report.up_to_date) == 1 else 's'} up to date ({report.seconds:.2f} s)")
    parts = [f"built {len(report.built)} product{'' if len(report.built) == 1 else 's'}"]
    if report.reused:
        parts.append(f"{len(report.reused)} built by another run")
    parts.append(f"wrote {n_out} output{'' if n_out == 1 else 's'}")
    if report.up_to_date:
        parts.append(f"{len(report.up_to_date)} up to date")
    line = "mrtool build: " + ", ".join(parts) + f" in {report.seconds:.2f} s"
    if report.written:
        shown = ", ".join(report.written[:4]) + (" ..." if n_out > 4 else "")
        line += f": {shown}"
    return line


def dry_run_text(report) -> str:
    if not report.plan:
        return (f"mrtool build --dry-run: nothing to do, {len(report.up_to_date)} output"
                f"{'' if len(report.up_to_date) == 1 else 's'} up to date")
    lines = []
    for item in report.plan:
        where = f" [{item['where']}]" if item.get("where") else ""
        if item["action"] == "build":
            lines.append(f"would build {item['product']} ({item['step']}){where}: "
                         + "; ".join(item["why"]))
        else:
            why, how = item["why"]
            lines.append(f"would write {item['output']} {how}: {why}")
    n_build = sum(1 for i in report.plan if i["action"] == "build")
    n_write = len(report.plan) - n_build
    lines.append(f"mrtool build --dry-run: {n_build} product{'' if n_build == 1 else 's'} to "
                 f"build, {n_write} output{'' if n_write == 1 else 's'} to write, "
                 f"{len(report.up_to_date)} up to date")
    return "\n".join(lines)
