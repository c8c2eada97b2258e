"""summary.json as types (ARCHITECTURE.md's contract): validated where it is written and read, so a
field is never missing or misspelt by one of its writers."""

from __future__ import annotations

import json
import os
from pathlib import Path

from pydantic import BaseModel, ConfigDict, field_serializer


class _Part(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Spread(_Part):
    p50: float | None
    p95: float | None
    max: float | None


class Packets(_Part):
    sent: int
    delivered: int
    lost_threshold: int
    lost_random: int
    lost_link: int
    rejected: int
    lost_down: int  # due while the receiving agent was down


class ClockSync(_Part):
    offset_error_max: float | None


class FormationError(_Part):
    final: float | None
    rms_after_settle: float | None


class Compression(_Part):
    codec: str
    ratio: float | None
    max_error: float | None


class Goals(_Part):
    """Agents with goals of their own: distance to the last way-point (supervisor/reports/manoeuvres.py)."""
    final: dict[str, float]
    final_max: float
    tolerance: float
    completion_time_s: float | None  # from then on every such agent stays within tolerance; None: never
    all_reached: bool


class Fallbacks(_Part):
    solves: int
    fallbacks: int  # solves whose control was not the optimum
    longest_streak_s: float
    safe_stop_s: float


class Slack(_Part):
    max: float  # the largest slack of the soft state constraints in any plan followed
    steps_with_slack: int


class CodecGuard(_Part):
    xi_N: float  # the compression error the tightening assumes [5.20]
    packets_by_codec: dict[str, int]  # escalated packets among them
    max_error_sent: float | None


class Process(_Part):
    role: str
    id: int
    pid: int
    exit_code: int | None = None  # None: still running when the summary was written
    first_solve_s: float | None = None  # an agent's, from its OS start, as it reported it
    first_solve_cpu_s: float | None = None  # the CPU seconds it spent from its OS start to its first solve
    peak_rss_mb: float | None = None
    cpu_s: dict[str, float] | None = None  # CPU seconds of its run by phase, as it reported (bus/phases.py)


class RealCut(_Part):
    """One cut of an agent's real link (decisions D26): simulated times, and wall seconds where said."""
    id: int
    start: float
    end: float
    lost_t: float | None  # when the supervisor lost the agent; None: the cut was too short for the lease
    detect_wall_s: float | None  # wall seconds from the cut to that
    lost_in_cut: int  # measurements and deliveries published to it meanwhile, unawares
    back_t: float | None  # when its session was back
    rejoin_wall_s: float | None  # wall seconds from the link's return to that
    rejoin_s: float | None  # simulated seconds from then to its first control
    lost_down: int  # deliveries due to it while it was down


class NetworkReal(_Part):
    """What the real network of a cluster run did."""
    cuts: list[RealCut]
    n_cuts: int
    reconnections: int
    lost_in_cut: int
    bandwidth_kbit: dict[str, float]  # agent id -> its tbf cap


class ClusterMember(_Part):
    netns: str
    address: str


class TbfCounts(_Part):
    bytes: int
    packets: int
    drops: int
    overlimits: int  # packets that waited for tokens


class Cap(_Part):
    """An agent's link under tbf, and what tbf did on it over the run."""
    kbit: float
    egress: TbfCounts  # from the agent
    ingress: TbfCounts  # to the agent


class ClusterInfo(_Part):
    """`dnmpc cluster up`: each process's network namespace and address on the bridge."""
    router: bool
    endpoint: str = ""  # where everyone connected: tls/<router address>:<port> with the router
    lease_ms: int
    members: dict[str, ClusterMember]
    caps: dict[str, Cap] = {}  # member label -> its bandwidth_kbit cap and counts


CLUSTER_ONLY = ("network_real", "cluster")


class _Written(_Part):
    @field_serializer("processes", check_fields=False)
    def _processes(self, processes: list[Process]) -> list[dict]:
        return [p.model_dump(exclude_none=True) for p in processes]

    def write(self, path: Path) -> None:
        """Whole or not at all (a temp file renamed): a reader or a kill never sees half a summary."""
        tmp = path.with_name(path.name + ".tmp")
        data = self.model_dump()
        for key in CLUSTER_ONLY:  # absent, not null, outside a cluster run
            if data.get(key, 0) is None:
                del data[key]
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        os.replace(tmp, path)


class Summary(_Written):
    """A finished run's, written by the supervisor (complete: true)."""
    scenario: str
    seed: int
    clock: str
    n_agents: int
    sim_time_s: float
    wall_time_s: float
    min_separation: float
    r_min: float
    collisions: int  # samples of any pair below r_min
    constraint_violations: int
    packets: Packets
    delay_s: Spread
    solve_ms: Spread
    solver_failures: int
    solves: int
    clock_sync: ClockSync
    deadline_misses: int  # 0 in lockstep: simulated time waits for every solve
    authenticated: bool  # every message under the run's key (False: an --insecure run)
    rejected: dict  # messages refused: the supervisor's by reason and by kind and sender, each agent's by kind
    formation_error: FormationError
    compression: Compression
    small_gain: dict
    faults: list[dict]
    goals: Goals | None  # None: no agent has a goal of its own
    fallbacks: dict[str, Fallbacks]  # by agent id
    slack: Slack
    codec_guard: CodecGuard
    processes: list[Process]
    network_real: NetworkReal | None = None  # a cluster run's
    cluster: ClusterInfo | None = None  # a cluster run's
    complete: bool = True


class PartialSummary(_Written):
    """What the event log knows of a run whose supervisor died (complete: false)."""
    scenario: str
    seed: int
    clock: str
    sim_time_s: float
    faults: list[dict]
    processes: list[Process]
    cluster: ClusterInfo | None = None  # a cluster run's
    complete: bool = False


def read_summary(path: Path) -> Summary | PartialSummary:
    data = json.loads(path.read_text())
    return (Summary if data.get("complete") else PartialSummary).model_validate(data)
