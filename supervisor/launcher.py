"""`dnmpc up`: the supervisor and one OS process per agent, compose-style.

Children are started with subprocess (never fork after Zenoh or torch load),
their output is prefixed line by line, a dead child stops the whole run, and
Ctrl-C stops everything cleanly: SIGINT first, SIGKILL after a grace period.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from bus.session import free_endpoint
from supervisor.report import write_report

GRACE_S = 10.0
_PROGRESS = re.compile(r"progress t ([\d.]+) / ([\d.]+) s  real-time factor ([\d.]+)  min separation ([\d.]+|inf)"
                       r"  packets lost (\d+) / (\d+)")


def parse_progress(line: str) -> dict | None:
    """The numbers of a supervisor progress line (run.PROGRESS_FORMAT), or None."""
    m = _PROGRESS.search(line)
    if m is None:
        return None
    t, total, rtf, sep, lost, sent = m.groups()
    return {"t": float(t), "total": float(total), "rtf": float(rtf), "min_separation": float(sep),
            "lost": int(lost), "packets": int(sent)}


class _Bar:
    """A rich progress bar on a terminal; elsewhere (CI, pipes) the plain lines pass through."""

    def __init__(self):
        self.progress = None
        if sys.stderr.isatty():
            from rich.progress import BarColumn, Progress, TextColumn

            self.progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                     TextColumn("{task.fields[info]}"), transient=False)
            self.task = self.progress.add_task("simulated", total=1.0, info="starting")
            self.progress.start()

    def show(self, prefix: str, line: str) -> None:
        if self.progress is None:
            sys.stderr.write(f"{prefix} {line}")
            return
        p = parse_progress(line)
        if p is None:  # logs print above the bar; "[agent 1]" is not rich markup
            self.progress.console.print(f"{prefix} {line.rstrip()}", markup=False, highlight=False)
            return
        self.progress.update(self.task, completed=p["t"], total=p["total"],
                             info=f"t {p['t']:.1f}/{p['total']:.0f} s  x{p['rtf']:.2f} real time  "
                                  f"min sep {p['min_separation']:.2f}  lost {p['lost']}/{p['packets']}")

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def _pump(proc: subprocess.Popen, prefix: str, bar: _Bar) -> None:
    for line in proc.stdout:
        bar.show(prefix, line)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + GRACE_S
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def up(scenario_path: str, agent_ids: list[int], name: str, seed: int, duration: float | None, out: Path,
       clock: str = "lockstep", rtf: float = 1.0) -> int:
    endpoint = free_endpoint()
    run = f"{name}-{seed}-{os.getpid()}"
    cli = [sys.executable, "-m", "supervisor.cli"]
    sup_cmd = [*cli, "supervisor", scenario_path, "--listen", endpoint, "--run", run, "--out", str(out),
               "--seed", str(seed), "--clock", clock, "--rtf", str(rtf)] + (
                   ["--duration", str(duration)] if duration is not None else [])
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    roles = [("supervisor", 0, sup_cmd)] + [
        ("agent", i, [*cli, "agent", scenario_path, "--id", str(i), "--connect", endpoint, "--run", run])
        for i in agent_ids]
    procs, threads = [], []
    bar = _Bar()
    for role, i, cmd in roles:
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        prefix = "[supervisor]" if role == "supervisor" else f"[agent {i}]"
        t = threading.Thread(target=_pump, args=(p, prefix, bar), daemon=True)
        t.start()
        procs.append(p)
        threads.append(t)
    sup = procs[0]
    code = 0
    try:
        while sup.poll() is None:
            dead = [(r, i, p.returncode) for (r, i, _), p in zip(roles[1:], procs[1:], strict=True)
                    if p.poll() is not None]
            if dead:
                r, i, rc = dead[0]
                sys.stderr.write(f"dnmpc up: {r} {i} exited with code {rc}; stopping the run\n")
                code = 1
                break
            time.sleep(0.1)
        if sup.returncode not in (None, 0):
            code = 1
        if code == 0:
            for p in procs[1:]:  # agents stop on the supervisor's stop message
                try:
                    p.wait(timeout=GRACE_S)
                except subprocess.TimeoutExpired:
                    pass
    except KeyboardInterrupt:
        sys.stderr.write("dnmpc up: interrupted, stopping every process\n")
        code = 130
    finally:
        _stop(procs)
        for t in threads:
            t.join(timeout=2)
        bar.stop()
    if code == 0 and any(p.returncode != 0 for p in procs):
        code = 1
    summary_path = out / "summary.json"
    if summary_path.exists():
        summary = json.loads(summary_path.read_text())
        summary["processes"] = [{"role": r, "id": i, "pid": p.pid, "exit_code": p.returncode}
                                for (r, i, _), p in zip(roles, procs, strict=True)]
        summary_path.write_text(json.dumps(summary, indent=1) + "\n")
    if (out / "events.jsonl").exists():  # figures even of a failed run: the log holds what happened
        try:
            write_report(out)
        except ValueError as exc:
            sys.stderr.write(f"dnmpc up: no report: {exc}\n")
    return code
