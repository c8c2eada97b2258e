"""summary.json of a run (ARCHITECTURE.md), from the supervisor's counters and the event log."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bus.codecs import codec_from_spec
from supervisor.recorder import read_events

SETTLE_FRACTION = 0.3  # formation error "after settling": the last 70 % of the run


def formation_errors(events: list[dict], slots: dict[int, np.ndarray], leader: int) -> np.ndarray:
    """|p_i - (p_leader + slot_i)| per recorded state (rows) and follower (columns)."""
    rows = []
    for e in events:
        if e["ev"] != "state":
            continue
        x = {int(k): np.asarray(v) for k, v in e["x"].items()}
        rows.append([np.linalg.norm(x[i][:2] - (x[leader][:2] + s)) for i, s in slots.items() if i != leader])
    return np.array(rows)


def write_summary(out: Path, scenario, seed: int, clock: str, core: dict, processes: list[dict]) -> dict:
    events = read_events(out / "events.jsonl")
    slots = {a.id: np.asarray(a.slot, dtype=float) for a in scenario.agents}
    leader = next(a.id for a in scenario.agents if a.role == "leader")
    fe = formation_errors(events, slots, leader)
    after = fe[int(SETTLE_FRACTION * len(fe)):] if len(fe) else fe
    packets = [e for e in events if e["ev"] == "packet"]
    codec = codec_from_spec(scenario.codec)
    # [5.19] per packet against the raw float64 of every plan it carries (a relayed leader plan too)
    raw = sum(8 * e["n"] * e["np"] * e["plans"] for e in packets)
    ratio = 1.0 - sum(e["bytes"] for e in packets) / raw if packets else None
    summary = {
        "scenario": scenario.name, "seed": seed, "clock": clock, "n_agents": len(scenario.agents),
        **{k: core[k] for k in ("sim_time_s", "wall_time_s", "min_separation", "r_min", "collisions",
                                "constraint_violations", "packets", "delay_s", "solve_ms", "solver_failures")},
        "solves": core["solves"],
        "deadline_misses": 0,  # lockstep: simulated time waits for every solve
        "formation_error": {"final": float(fe[-1].max()) if len(fe) else None,
                            "rms_after_settle": float(np.sqrt(np.mean(after**2))) if len(after) else None},
        "compression": {"codec": codec.spec, "ratio": ratio, "max_error": core["codec_max_error"]},
        "small_gain": {"min_margin": None, "holds": None},  # needs the gains of every edge: not yet
        "processes": processes,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
