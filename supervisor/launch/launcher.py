"""`dnmpc up`: the supervisor and one OS process per agent (and with ``view``, the live view), compose-style.

The supervisor (and router, view) are started with subprocess; agents are
forked from the fork server (supervisor/launch/forkserver.py), which has
imported their code but opened no Zenoh session and runs one thread; an
agent whose command has a prefix (a network namespace) is started with
subprocess too, as is every agent when the server cannot start. Each
child's stderr is its log, prefixed line by line and never parsed; its
stdout is its control channel, typed events (bus/events.py) that the
launcher acts on: progress, scheduled kills and restarts, safe stops, the
summary written. An agent's exit 0 (after the supervisor's stop message) is
normal; any other exit not asked by the schedule stops the run. Ctrl-C
stops everything: SIGINT first, SIGKILL after STOP_GRACE_S.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from bus import events
from bus.run_key import write_key_file
from bus.session import free_endpoint
from supervisor.launch.forkserver import ForkServer
from supervisor.launch.progress import ProgressBar
from supervisor.reports.event_table import fresh_event_table
from supervisor.reports.summary import finish_summary

STOP_GRACE_S = 2.0  # every process handles SIGINT within this
AGENTS_STOP_S = 10.0  # after the supervisor's stop message, for the agents to exit by themselves
# One BLAS thread per process unless the user says otherwise: a run has more processes than cores, and
# numpy's eigh of an agent's 36x36 Hessian cost 8 ms of CPU on 2 threads against 0.22 ms on one under
# load; the matrices are far too small for threads to pay (decisions D56).
ONE_THREAD = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
CLI = [sys.executable, "-m", "supervisor.cli"]


class _Fleet:
    """The run's processes: the current one per role and id, every one ever started, and the events
    of their control channels, pumped by one thread per stream, acted on by the main loop."""

    def __init__(self, roles: dict[tuple[str, int], list[str]], bar: ProgressBar):
        self.roles, self.bar = roles, bar
        self.env = {**ONE_THREAD, **os.environ, "PYTHONUNBUFFERED": "1"}
        self.current: dict[tuple[str, int], subprocess.Popen] = {}
        self.started: list[tuple[str, int, subprocess.Popen]] = []
        self.threads: list[threading.Thread] = []
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.killed: set[int] = set()  # pids killed by the schedule: not failures
        self.actions: list[dict] = []  # what the launcher did, with pids
        self.safe_stops: list[dict] = []  # agents that said the supervisor fell silent
        self.supervisor_killed = False  # scheduled: the supervisor said it kills itself
        self.measured: dict[int, dict] = {}  # pid -> an agent's first solve time and peak memory, as it said
        self.forks: ForkServer | None | bool = None  # started with the first agent; False: it could not
        for key in roles:
            self.start(key)

    def start(self, key: tuple[str, int]) -> subprocess.Popen:
        role, i = key
        cmd = self.roles[key]
        if role == "agent" and cmd[:len(CLI)] == CLI and self._fork_server():
            p = self.forks.spawn(cmd[len(CLI):])
        else:
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=self.env)
        prefix = f"[agent {i}]" if role == "agent" else f"[{role}]"
        for target in (self._pump_events, self._pump_log):
            t = threading.Thread(target=target, args=(p, prefix), daemon=True)
            t.start()
            self.threads.append(t)
        self.current[key] = p
        self.started.append((role, i, p))
        return p

    def _fork_server(self) -> bool:
        if self.forks is None:
            try:
                self.forks = ForkServer(self.env)
            except RuntimeError as exc:
                sys.stderr.write(f"dnmpc up: {exc}; agents start by exec\n")
                self.forks = False
        return bool(self.forks)

    def _pump_log(self, proc: subprocess.Popen, prefix: str) -> None:
        for line in proc.stderr:
            self.bar.log(prefix, line)

    def _pump_events(self, proc: subprocess.Popen, prefix: str) -> None:
        for line in proc.stdout:
            event = events.parse(line)
            if event is None:  # plain output: shown, never acted on
                self.bar.log(prefix, line)
            else:
                self.events.put((proc.pid, event))

    def handle(self) -> None:
        """The events that have arrived: progress shown, faults carried out, safe stops noted."""
        while True:
            try:
                pid, e = self.events.get_nowait()
            except queue.Empty:
                return
            if isinstance(e, events.Progress):
                self.bar.progress(e)
            elif isinstance(e, events.FaultRequest):
                self._fault(e)
            elif isinstance(e, events.SafeStop):
                self.safe_stops.append({"t": e.t, "action": "agent_safe_stop", "id": e.id})
            elif isinstance(e, events.SupervisorKill):
                self.supervisor_killed = True
            elif isinstance(e, events.FirstSolve):
                self.measured.setdefault(pid, {}).update(first_solve_s=e.age_s, first_solve_cpu_s=e.cpu_s)
            elif isinstance(e, events.Done):
                self.measured.setdefault(pid, {}).update(peak_rss_mb=e.rss_mb, cpu_s=e.cpu_s)

    def _fault(self, e: events.FaultRequest) -> None:
        """SIGKILL an agent, or start it again, as the supervisor's schedule asks."""
        key = ("agent", e.id)
        if e.action == "kill":
            p = self.current[key]
            self.killed.add(p.pid)
            p.send_signal(signal.SIGKILL)
            p.wait()
            sys.stderr.write(f"dnmpc up: fault: killed agent {e.id} (pid {p.pid}) at t {e.t:.2f} s\n")
            self.actions.append({"action": "kill_agent", "id": e.id, "pid": p.pid})
        else:
            p = self.start(key)
            sys.stderr.write(f"dnmpc up: fault: restarted agent {e.id} (pid {p.pid}) at t {e.t:.2f} s\n")
            self.actions.append({"action": "restart_agent", "id": e.id, "pid": p.pid})

    def agents(self) -> list[tuple[int, subprocess.Popen]]:
        return [(i, p) for (role, i), p in self.current.items() if role == "agent"]

    def failed(self) -> tuple[str, int, int] | None:
        """An agent (or the router) that exited non-zero without the schedule asking: role, id, exit code."""
        for (role, i), p in self.current.items():
            if role != "supervisor" and p.poll() not in (None, 0) and p.pid not in self.killed:
                return role, i, p.returncode
        return None

    def wait_agents(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for _, p in self.agents():
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                return

    def stop(self) -> None:
        """SIGINT to every process still running; SIGKILL, said, to one still there after STOP_GRACE_S."""
        procs = [(k, p) for k, p in self.current.items() if p.poll() is None]
        for _, p in procs:
            p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + STOP_GRACE_S
        for (role, i), p in procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                sys.stderr.write(f"dnmpc up: {role} {i} (pid {p.pid}) ignored SIGINT for {STOP_GRACE_S:.0f} s; "
                                 "killed\n")
                p.kill()
                p.wait()
        if self.forks:
            self.forks.close()
        for t in self.threads:
            t.join(timeout=2)
        self.handle()

    def processes(self) -> list[dict]:
        return [{"role": r, "id": i, "pid": p.pid, "exit_code": p.returncode, **self.measured.get(p.pid, {})}
                for r, i, p in self.started]


@dataclass(frozen=True)
class Placement:
    """Where the processes of a run are and how they reach one another: by default all on this
    host's loopback, the supervisor listening; `dnmpc cluster up` puts each in a network
    namespace of its own (a command prefix) and may add a router that everyone connects to."""

    endpoint: str  # where the supervisor (or the router) listens and the others connect
    router: bool = False  # a router process listens at ``endpoint``; the supervisor connects too
    prefix: dict[tuple[str, int], tuple[str, ...]] = field(default_factory=dict)  # per (role, id)
    options: tuple[str, ...] = ()  # options of every process
    supervisor_options: tuple[str, ...] = ()
    router_options: tuple[str, ...] = ()
    tls_dir: str = ""  # the supervisor and the agents connect with mutual TLS, their certificates here


def _commands(scenario_path: str, agent_ids: list[int], run: str, seed: int, duration: float | None, out: Path,
              clock: str, rtf: float, place: Placement, auth: list[str],
              view: int | None = None) -> dict[tuple[str, int], list[str]]:
    """The command line of every process, by (role, id); the router's first (it starts first). ``auth``:
    how the supervisor, the agents and the view get the run's key (never the key itself)."""
    sys.stderr.write(f"dnmpc up: run {run} on {place.endpoint}\n")  # what `dnmpc view --connect` needs
    sys.stderr.flush()
    roles = {("router", 0): [*CLI, "cluster", "router", "--listen", place.endpoint, *place.router_options]
             } if place.router else {}
    tls = ["--tls-dir", place.tls_dir] if place.tls_dir else []
    roles[("supervisor", 0)] = [
        *CLI, "supervisor", scenario_path, "--connect" if place.router else "--listen", place.endpoint, "--run", run,
        "--out", str(out), "--seed", str(seed), "--clock", clock, "--rtf", str(rtf),
        *(["--duration", str(duration)] if duration is not None else []), *place.supervisor_options, *tls, *auth]
    roles |= {("agent", i): [*CLI, "agent", scenario_path, "--id", str(i), "--connect", place.endpoint, "--run", run,
                             *tls, *auth] for i in agent_ids}
    cmds = {k: [*place.prefix.get(k, ()), *cmd, *place.options] for k, cmd in roles.items()}
    if view is not None:  # a client like any other; its fault requests sealed with the run's key
        cmds[("view", 0)] = [*place.prefix.get(("view", 0), ()), *CLI, "view", "--connect", place.endpoint,
                             "--run", run, "--port", str(view), "--scenario", scenario_path, *auth]
    return cmds


def _supervise(fleet: _Fleet, supervisor_timeout: float) -> int:
    """Until the supervisor exits: act on events, stop on a failed agent; then let the agents stop."""
    sup = fleet.current[("supervisor", 0)]
    while sup.poll() is None:
        fleet.handle()
        dead = fleet.failed()
        if dead:
            sys.stderr.write(f"dnmpc up: {dead[0]} {dead[1]} exited with code {dead[2]}; stopping the run\n")
            return 1
        time.sleep(0.02)
    fleet.handle()
    if sup.returncode == 0:  # the agents stop on its stop message
        fleet.wait_agents(AGENTS_STOP_S)
        return 0
    what = "killed by its fault schedule" if fleet.supervisor_killed else "died"
    sys.stderr.write(f"dnmpc up: supervisor (pid {sup.pid}) {what}, exit code {sup.returncode}; the agents "
                     f"fall back and exit within their timeout of {supervisor_timeout:.0f} s\n")
    fleet.wait_agents(supervisor_timeout + AGENTS_STOP_S)  # they exit by themselves; a loaded machine is slow
    fleet.handle()
    return 0 if fleet.supervisor_killed else 1


def up(scenario_path: str, agent_ids: list[int], name: str, seed: int, duration: float | None, out: Path,
       clock: str = "lockstep", rtf: float = 1.0, supervisor_timeout: float = 10.0, insecure: bool = False,
       placement: Placement | None = None, view: int | None = None, log: Path | None = None,
       figures: bool = True) -> int:
    """The run; its key is fresh, in a 0600 file of a private directory that lives as long as the run
    (restarted agents and the view read it too), named to the children by its path, never by its value.
    ``view``: also serve its live page on 127.0.0.1:view (a process of its own); ``log``: the
    processes' output goes to this file, not to stderr; ``figures``: draw the report at the end (else
    `dnmpc report` draws it later)."""
    args = (scenario_path, agent_ids, name, seed, duration, out, clock, rtf, supervisor_timeout,
            placement or Placement(free_endpoint()), view, log, figures)
    if insecure:
        sys.stderr.write("dnmpc up: --insecure: the messages of this run are not authenticated\n")
        return _up(*args, ["--insecure"])
    with tempfile.TemporaryDirectory(prefix="dnmpc-key-") as private:  # mode 0700
        return _up(*args, ["--key-file", str(write_key_file(Path(private) / "run.key"))])


def _up(scenario_path: str, agent_ids: list[int], name: str, seed: int, duration: float | None, out: Path,
        clock: str, rtf: float, supervisor_timeout: float, placement: Placement, view: int | None,
        log: Path | None, figures: bool, auth: list[str]) -> int:
    run = f"{name}-{seed}-{os.getpid()}"
    # Started as a background job, SIGINT comes ignored, and the children would inherit that and ignore
    # stop()'s SIGINT: a handler of our own is reset to the default in every child.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    bar = ProgressBar(log)
    fleet = _Fleet(_commands(scenario_path, agent_ids, run, seed, duration, out, clock, rtf, placement, auth, view),
                   bar)
    try:
        code = _supervise(fleet, supervisor_timeout)
    except KeyboardInterrupt:
        sys.stderr.write("dnmpc up: interrupted, stopping every process\n")
        code = 130
    finally:
        fleet.stop()
        bar.stop()
    if code == 0 and not fleet.supervisor_killed and fleet.failed() is not None:
        code = 1
    finish_summary(out, name, seed, clock, fleet.processes(), fleet.actions, fleet.safe_stops)
    if (out / "events.jsonl").exists():  # the table and figures even of a failed run: the log holds what happened
        fresh_event_table(out)
        if figures:
            from supervisor.reports.report import write_report  # matplotlib: 0.85 s of CPU, only when drawing

            try:
                write_report(out)
            except ValueError as exc:
                sys.stderr.write(f"dnmpc up: no report: {exc}\n")
    return code
