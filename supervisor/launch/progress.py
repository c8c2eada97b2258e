"""What `dnmpc up` shows: the children's prefixed logs and the supervisor's progress, as a rich
progress bar on a terminal, as plain lines elsewhere (CI, pipes), or only into a log file (the Python
API's progress=False)."""

from __future__ import annotations

import sys
from pathlib import Path

from bus.events import Progress


def terminal_bar(title: str, total: float, columns, **fields):
    """A started rich progress bar and its task on a terminal; None elsewhere (CI, pipes), where the
    caller prints lines. ``columns(rich.progress)``: the columns after the bar (rich loads only here)."""
    if not sys.stderr.isatty():
        return None
    import rich.progress as rp

    bar = rp.Progress(rp.TextColumn(f"[bold]{title}"), rp.BarColumn(), *columns(rp), transient=False)
    task = bar.add_task(title, total=total, **fields)
    bar.start()
    return bar, task


def progress_line(p: Progress) -> str:
    sep = "-" if p.min_separation is None else f"{p.min_separation:.2f}"
    return (f"t {p.t:.1f}/{p.total:g} s  x{p.rtf:.2f} real time  min sep {sep}  "
            f"lost {p.lost}/{p.packets}")


class ProgressBar:
    """``log``: every line goes to that file instead, and nothing is shown."""

    def __init__(self, log: Path | None = None):
        self.out = sys.stderr if log is None else log.open("a", buffering=1)
        made = None if log else terminal_bar("simulated", 1.0, lambda rp: [rp.TextColumn("{task.fields[info]}")],
                                             info="starting")
        self.bar, self.task = made or (None, None)

    def log(self, prefix: str, line: str) -> None:
        if self.bar is None:
            self.out.write(f"{prefix} {line}")
        else:  # logs print above the bar; "[agent 1]" is not rich markup
            self.bar.console.print(f"{prefix} {line.rstrip()}", markup=False, highlight=False)

    def progress(self, p: Progress) -> None:
        if self.bar is None:
            self.out.write(f"[supervisor] progress {progress_line(p)}\n")
        else:
            self.bar.update(self.task, completed=p.t, total=p.total, info=progress_line(p))

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()
        if self.out is not sys.stderr:
            self.out.close()
