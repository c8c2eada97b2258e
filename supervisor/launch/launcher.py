"""`dnmpc up`: the supervisor and one OS process per agent, compose-style.

Children are started with subprocess (never fork after Zenoh or torch load),
their output is prefixed line by line, a dead child stops the whole run, and
Ctrl-C stops everything cleanly: SIGINT first, SIGKILL after a grace period.
"""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from bus.session import free_endpoint
from supervisor.reports.event_table import write_event_table
from supervisor.reports.report import write_report

GRACE_S = 10.0
MEMORY_EVERY_S = 0.25  # wall seconds between samples of the processes' peak memory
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
    """A rich progress bar on a terminal; elsewhere (CI, pipes) the plain lines pass through; with
    ``log``, every line goes to that file instead and nothing is shown (the Python API's progress=False)."""

    def __init__(self, log: Path | None = None):
        self.progress = None
        self.out = sys.stderr if log is None else log.open("a", buffering=1)
        if log is None and sys.stderr.isatty():
            from rich.progress import BarColumn, Progress, TextColumn

            self.progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                     TextColumn("{task.fields[info]}"), transient=False)
            self.task = self.progress.add_task("simulated", total=1.0, info="starting")
            self.progress.start()

    def show(self, prefix: str, line: str) -> None:
        if self.progress is None:
            self.out.write(f"{prefix} {line}")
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
        if self.out is not sys.stderr:
            self.out.close()


_FAULT = re.compile(r"fault (kill|restart) agent (\d+) at t ([\d.]+) s")  # run.FAULT_FORMAT
_SUPERVISOR_KILLED = "fault: killing the supervisor"
_AGENT_SAFE_STOP = re.compile(r"agent (\d+): no measurement for .* safe stop")
_AT_T = re.compile(r"at t ([\d.]+) s")  # the simulated time of a supervisor's fault line


class _Fleet:
    """The run's processes: the current one per role and id, every one ever started, and what the
    fault schedule asked for (pumped from the supervisor's output, done by the main loop)."""

    def __init__(self, roles: dict[tuple[str, int], list[str]], bar: _Bar):
        self.roles, self.bar = roles, bar
        self.env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.current: dict[tuple[str, int], subprocess.Popen] = {}
        self.started: list[tuple[str, int, subprocess.Popen]] = []
        self.threads: list[threading.Thread] = []
        self.requests: queue.Queue = queue.Queue()
        self.killed: set[int] = set()  # pids killed by the schedule: not failures
        self.actions: list[dict] = []  # what the launcher did, with pids
        self.safe_stops: list[dict] = []  # agents that said the supervisor fell silent
        self.supervisor_killed = False
        self.last_t = 0.0  # the latest simulated time the supervisor reported
        self.peak_kb: dict[int, int] = {}  # pid -> peak resident memory seen (sample_memory)
        for key in roles:
            self.start(key)

    def start(self, key: tuple[str, int]) -> subprocess.Popen:
        role, i = key
        p = subprocess.Popen(self.roles[key], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             env=self.env)
        prefix = f"[agent {i}]" if role == "agent" else f"[{role}]"
        t = threading.Thread(target=self._pump, args=(p, prefix, role), daemon=True)
        t.start()
        self.current[key] = p
        self.started.append((role, i, p))
        self.threads.append(t)
        return p

    def _pump(self, proc: subprocess.Popen, prefix: str, role: str) -> None:
        for line in proc.stdout:
            self.bar.show(prefix, line)
            if role == "supervisor":
                progress = parse_progress(line)
                if progress is not None or (m := _AT_T.search(line)):
                    self.last_t = progress["t"] if progress is not None else float(m.group(1))
                if m := _FAULT.search(line):
                    self.requests.put((m.group(1), int(m.group(2)), float(m.group(3))))
                elif _SUPERVISOR_KILLED in line:
                    self.supervisor_killed = True
            elif m := _AGENT_SAFE_STOP.search(line):
                self.safe_stops.append({"t": self.last_t, "action": "agent_safe_stop", "id": int(m.group(1))})

    def act(self) -> None:
        """Carry out the supervisor's fault requests: SIGKILL an agent, or start it again."""
        while not self.requests.empty():
            what, i, t = self.requests.get()
            key = ("agent", i)
            if what == "kill":
                p = self.current[key]
                self.killed.add(p.pid)
                p.send_signal(signal.SIGKILL)
                p.wait()
                sys.stderr.write(f"dnmpc up: fault: killed agent {i} (pid {p.pid}) at t {t:.2f} s\n")
                self.actions.append({"action": "kill_agent", "id": i, "pid": p.pid})
            else:
                p = self.start(key)
                sys.stderr.write(f"dnmpc up: fault: restarted agent {i} (pid {p.pid}) at t {t:.2f} s\n")
                self.actions.append({"action": "restart_agent", "id": i, "pid": p.pid})

    def failed_agent(self) -> tuple[int, int] | None:
        for (role, i), p in self.current.items():
            if role == "agent" and p.poll() is not None and p.pid not in self.killed:
                return i, p.returncode
        return None

    def stop(self) -> None:
        procs = [p for p in self.current.values() if p.poll() is None]
        for p in procs:
            p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + GRACE_S
        for p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for t in self.threads:
            t.join(timeout=2)

    def sample_memory(self) -> None:
        """Each running process's peak resident memory so far (VmHWM; Linux /proc, else nothing)."""
        for p in self.current.values():
            try:
                status = Path(f"/proc/{p.pid}/status").read_text()
            except OSError:
                continue
            m = re.search(r"^VmHWM:\s+(\d+) kB", status, re.M)
            if m:
                self.peak_kb[p.pid] = max(self.peak_kb.get(p.pid, 0), int(m.group(1)))

    def processes(self) -> list[dict]:
        return [{"role": r, "id": i, "pid": p.pid, "exit_code": p.returncode,
                 "peak_rss_mb": self.peak_kb[p.pid] / 1024 if p.pid in self.peak_kb else None}
                for r, i, p in self.started]

    def merged_faults(self, faults: list[dict]) -> list[dict]:
        """The supervisor's fault records with the pids the launcher killed and started, and the
        agents' safe stops."""
        done = {k: [a for a in self.actions if a["action"] == k] for k in ("kill_agent", "restart_agent")}
        out = []
        for f in faults:
            f = dict(f)
            mine = done.get(f["action"])
            match = next((a for a in mine or [] if a["id"] == f.get("id")), None)
            if match is not None:
                mine.remove(match)
                f["pid"] = match["pid"]
            out.append(f)
        return sorted(out + self.safe_stops, key=lambda f: f["t"])


def up(scenario_path: str, agent_ids: list[int], name: str, seed: int, duration: float | None, out: Path,
       clock: str = "lockstep", rtf: float = 1.0, supervisor_timeout: float = 10.0, view: int | None = None,
       log: Path | None = None) -> int:
    """The run; ``view``: also serve its live page on 127.0.0.1:view (a process of its own); ``log``: the
    processes' output goes to this file, not to stderr."""
    endpoint = free_endpoint()
    run = f"{name}-{seed}-{os.getpid()}"
    cli = [sys.executable, "-m", "supervisor.cli"]
    sup_cmd = [*cli, "supervisor", scenario_path, "--listen", endpoint, "--run", run, "--out", str(out),
               "--seed", str(seed), "--clock", clock, "--rtf", str(rtf)] + (
                   ["--duration", str(duration)] if duration is not None else [])
    roles = {("supervisor", 0): sup_cmd} | {
        ("agent", i): [*cli, "agent", scenario_path, "--id", str(i), "--connect", endpoint, "--run", run]
        for i in agent_ids}
    if view is not None:
        roles[("view", 0)] = [*cli, "view", "--connect", endpoint, "--run", run, "--port", str(view),
                              "--scenario", scenario_path]
    sys.stderr.write(f"dnmpc up: run {run} on {endpoint}\n")  # what `dnmpc view --connect` needs
    bar = _Bar(log)
    fleet = _Fleet(roles, bar)
    sup = fleet.current[("supervisor", 0)]
    code = 0
    try:
        next_sample = 0.0
        while sup.poll() is None:
            fleet.act()
            dead = fleet.failed_agent()
            if dead:
                i, rc = dead
                sys.stderr.write(f"dnmpc up: agent {i} exited with code {rc}; stopping the run\n")
                code = 1
                break
            if time.monotonic() >= next_sample:
                fleet.sample_memory()
                next_sample = time.monotonic() + MEMORY_EVERY_S
            time.sleep(0.02)
        if fleet.supervisor_killed:  # scheduled: give the agents their timeout to fall back and say so
            sup.wait()
            sys.stderr.write(f"dnmpc up: fault: supervisor killed (pid {sup.pid}); the agents time out in "
                             f"{supervisor_timeout:.0f} s\n")
            time.sleep(supervisor_timeout + 2.0)
        elif sup.returncode not in (None, 0):
            code = 1
        if code == 0 and not fleet.supervisor_killed:
            for (role, _), p in fleet.current.items():  # agents stop on the supervisor's stop message
                if role == "agent":
                    try:
                        p.wait(timeout=GRACE_S)
                    except subprocess.TimeoutExpired:
                        pass
    except KeyboardInterrupt:
        sys.stderr.write("dnmpc up: interrupted, stopping every process\n")
        code = 130
    finally:
        fleet.stop()
        bar.stop()
    if code == 0 and not fleet.supervisor_killed and any(
            p.returncode != 0 and p.pid not in fleet.killed for p in fleet.current.values()):
        code = 1
    _finish_summary(out, fleet, name, seed, clock)
    if (out / "events.jsonl").exists():  # the table and figures even of a failed run: the log holds what happened
        write_event_table(out)
        try:
            write_report(out)
        except ValueError as exc:
            sys.stderr.write(f"dnmpc up: no report: {exc}\n")
    return code


def _finish_summary(out: Path, fleet: _Fleet, name: str, seed: int, clock: str) -> None:
    """Add every process (restarted ones too) and the launcher's side of the faults to summary.json;
    without one (the supervisor was killed), write what is known, marked incomplete."""
    path = out / "summary.json"
    if path.exists():
        summary = json.loads(path.read_text())
    else:
        if not (out / "events.jsonl").exists():
            return
        from supervisor.runtime.recorder import read_events

        events = read_events(out / "events.jsonl")
        summary = {"scenario": name, "seed": seed, "clock": clock, "complete": False,
                   "sim_time_s": max((e["t"] for e in events if "t" in e), default=0.0),
                   "faults": [{k: v for k, v in e.items() if k != "ev"} for e in events if e["ev"] == "fault"]}
    summary["faults"] = fleet.merged_faults(summary.get("faults", []))
    summary["processes"] = fleet.processes()
    path.write_text(json.dumps(summary, indent=1) + "\n")
