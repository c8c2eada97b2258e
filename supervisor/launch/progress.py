"""What `dnmpc up` shows: the children's prefixed logs and the supervisor's progress, as a rich
progress bar on a terminal, as plain lines elsewhere (CI, pipes)."""

from __future__ import annotations

import sys

from bus.events import Progress


def progress_line(p: Progress) -> str:
    sep = "-" if p.min_separation is None else f"{p.min_separation:.2f}"
    return (f"t {p.t:.1f}/{p.total:.0f} s  x{p.rtf:.2f} real time  min sep {sep}  "
            f"lost {p.lost}/{p.packets}")


class ProgressBar:
    def __init__(self):
        self.bar = None
        if sys.stderr.isatty():
            from rich.progress import BarColumn, Progress, TextColumn

            self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                TextColumn("{task.fields[info]}"), transient=False)
            self.task = self.bar.add_task("simulated", total=1.0, info="starting")
            self.bar.start()

    def log(self, prefix: str, line: str) -> None:
        if self.bar is None:
            sys.stderr.write(f"{prefix} {line}")
        else:  # logs print above the bar; "[agent 1]" is not rich markup
            self.bar.console.print(f"{prefix} {line.rstrip()}", markup=False, highlight=False)

    def progress(self, p: Progress) -> None:
        if self.bar is None:
            sys.stderr.write(f"[supervisor] progress {progress_line(p)}\n")
        else:
            self.bar.update(self.task, completed=p.t, total=p.total, info=progress_line(p))

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()
