"""Summary fields of hard manoeuvres, from the event log: how far each agent is from its own goal,
its fallbacks (count, longest streak, time in safe stop), the soft constraints' slacks and the codec
guard's escalations."""

from __future__ import annotations

from collections import Counter

import numpy as np

# An agent has reached its goal within this distance (m), and completed when it stays there.
GOAL_TOLERANCE = 1.0
# A slack below this is the QP's rounding of an inactive one (2e-16 seen), not an exceeded bound.
SLACK_ZERO = 1e-9


def _states(events: list[dict]) -> list[tuple[float, dict[int, np.ndarray]]]:
    return [(e["t"], {int(k): np.asarray(v) for k, v in e["x"].items()}) for e in events if e["ev"] == "state"]


def goals(events: list[dict], scenario) -> dict | None:
    """Distance to the last way-point of every agent with its own goal: final (max over agents), and
    the completion time, from which every such agent stays within GOAL_TOLERANCE (None: never)."""
    ends = {a.id: np.asarray(a.own_path[-1], dtype=float) for a in scenario.agents if a.own_path is not None}
    states = _states(events)
    if not ends or not states:
        return None
    err = np.array([[np.linalg.norm(x[i][:2] - g) for i, g in ends.items()] for _, x in states])
    inside = np.all(err <= GOAL_TOLERANCE, axis=1)
    outside = np.flatnonzero(~inside)
    k = 0 if not len(outside) else outside[-1] + 1
    return {"final": {str(i): float(e) for i, e in zip(ends, err[-1], strict=True)},
            "final_max": float(err[-1].max()), "tolerance": GOAL_TOLERANCE,
            "completion_time_s": float(states[k][0]) if k < len(states) else None,
            "all_reached": bool(inside[-1])}


def fallbacks(events: list[dict], scenario) -> dict:
    """Per agent: solves, fallbacks (any source but the optimum), the longest run of consecutive
    fallbacks in seconds, and the time spent in safe stop."""
    T = {a.id: a.T or scenario.defaults.T for a in scenario.agents}
    out = {}
    for a in scenario.agents:
        sources = [e["source"] for e in events if e["ev"] == "control" and e["id"] == a.id]
        longest = run = 0
        for s in sources:
            run = run + 1 if s != "optimal" else 0
            longest = max(longest, run)
        out[str(a.id)] = {"solves": len(sources), "fallbacks": sum(s != "optimal" for s in sources),
                          "longest_streak_s": longest * T[a.id],
                          "safe_stop_s": sum(s == "safe_stop" for s in sources) * T[a.id]}
    return out


def slacks(events: list[dict]) -> dict:
    """The soft state constraints: the largest slack of any plan followed, and how many steps needed one."""
    s = [e.get("slack", 0.0) for e in events if e["ev"] == "control"]
    return {"max": float(max(s, default=0.0)), "steps_with_slack": int(sum(v > SLACK_ZERO for v in s))}


def codec_guard(events: list[dict], scenario) -> dict:
    """Packets sent with each codec (escalations of the error guard among them) and the largest error sent."""
    sent = Counter(e.get("codec", "") for e in events if e["ev"] == "control" and e.get("codec"))
    errors = [e["codec_error"] for e in events if e["ev"] == "control" and "codec_error" in e]
    return {"xi_N": scenario.uncertainty.xi_N, "packets_by_codec": dict(sent),
            "max_error_sent": float(max(errors)) if errors else None}
