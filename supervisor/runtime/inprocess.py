"""The lockstep run without OS processes or Zenoh: the supervisor's own loop and every agent's own
process loop (agents/process.py) over one in-memory transport (bus/transport.py), the agents in threads.

Same scenario and seed, same plant trajectories as `dnmpc up --clock lockstep`
(tests/supervisor/test_inprocess.py checks it): in lockstep the agents'
answers depend only on what they are sent, never on timing, and every
random stream is per link or per agent. What it leaves out is what only
processes have: kills and restarts, wall-clock pacing. Used by `dnmpc bench
transitions` for its Monte Carlo and by the tests of the run loop.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from agents.agent import AgentConfig
from agents.process import _Process
from bus.transport import MemoryTransport
from supervisor.reports.summary import write_summary
from supervisor.reports.summary_schema import Summary
from supervisor.runtime.config import SupervisorConfig
from supervisor.runtime.loop import Supervisor
from supervisor.scenario.fleet_config import agent_config, supervisor_config
from supervisor.scenario.schema import FleetScenario

JOIN_S = 10.0  # an agent stops on the supervisor's stop message, at once


def configs(sc: FleetScenario, out: Path, duration: float | None) -> tuple[SupervisorConfig, list[AgentConfig]]:
    """The supervisor's and every agent's configuration of ``sc``'s lockstep run here, at its own seed,
    its event log in ``out`` (``duration`` None: the scenario's)."""
    return (supervisor_config(sc, "in-process", out.name, out, sc.seed, duration),
            [agent_config(sc, a.id, "in-process", out.name) for a in sc.agents])


def run_core(cfg: SupervisorConfig, agents: list[AgentConfig],
             adjust: Callable[[_Process], None] | None = None) -> dict:
    """One run in this process; the supervisor's counters (its event log in cfg.out).

    Lockstep reproduces `dnmpc up`; a wall-clock run here serves the tests of the loop's wall
    mode only (the agents share one interpreter). ``adjust(process)`` may alter an agent first."""
    return run_processes(cfg, agents, adjust)[0]


def run_processes(cfg: SupervisorConfig, agents: list[AgentConfig],
                  adjust: Callable[[_Process], None] | None = None) -> tuple[dict, list[_Process]]:
    """run_core's counters and the agents' process loops as they ended (their CPU by phase)."""
    if any(f.action in ("kill_agent", "kill_supervisor") for f in cfg.faults):
        raise ValueError("in-process runs have no processes to kill: use `dnmpc up`")
    cfg.out.mkdir(parents=True, exist_ok=True)
    hub = MemoryTransport()
    procs = [_Process(a, hub) for a in agents]
    for p in procs:
        if adjust is not None:
            adjust(p)
    threads = [threading.Thread(target=p.run, daemon=True, name=f"agent {a.id}")
               for p, a in zip(procs, agents, strict=True)]
    for t in threads:
        t.start()
    core = Supervisor(cfg, hub).run()
    for t in threads:
        t.join(timeout=JOIN_S)
        if t.is_alive():
            raise RuntimeError(f"in-process run: {t.name} did not stop on the stop message")
    return core, procs


def run(cfg: SupervisorConfig, agents: list[AgentConfig]) -> Summary:
    """One lockstep run in this process; its summary, written to cfg.out like `dnmpc up`'s."""
    if cfg.clock != "lockstep":
        raise ValueError("in-process runs are lockstep only")
    core = run_core(cfg, agents)
    return write_summary(cfg.out, cfg.scenario, cfg.seed, cfg.clock, core, [])
