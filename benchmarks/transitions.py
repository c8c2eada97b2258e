"""Labelled point-to-point transitions, the standard benchmark of multi-agent planners (Luis &
Schoellig's DMPC, MADER/RMADER swaps): N AUVs [5.94] each fly from a start to their own goal and hold,
alternately an antipodal swap on a circle (every path through the centre) and random start and goal
sets (spacing >= 2 R_min), complete communication graph, delays as in v5 (U(T, 6T)).

A trial succeeds when no pair is ever closer than R_min (true positions, every plant step), every
agent is within 1 m of its goal at the time limit, and every agent fell back in < 1 % of its solves.
Trials run in process (supervisor/runtime/inprocess.py: the supervisor's lockstep loop and the
agents' process loops over the in-memory transport), which tests/supervisor/test_inprocess.py checks
gives `dnmpc up --clock lockstep`'s plant trajectories; each trial in its own OS process, ``jobs``
at a time.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

R_MIN = 5.0
SPEED = 2.0
GOAL_TOLERANCE = 1.0  # supervisor/reports/manoeuvres.py GOAL_TOLERANCE
FALLBACK_LIMIT = 0.01
SLACK_S = 40.0  # time limit beyond the longest path at cruise speed: crossing, coasting to rest, homing
KINDS = ("antipodal", "random")
# v5's vehicles, weights, codec bound and network; the codec f16 (error ~4e-3 < xi_N) keeps trials cheap
DEFAULTS = {"model": "auv", "T": 0.1, "Np": 20, "Nc": 8, "Q": [0.1, 0.1, 1.0, 0.1, 0.1, 1.0], "R": [0.01, 0.01],
            "filter_constant": 0.95}
NETWORK = {"v_max": 3.0, "delay": {"dist": "uniform", "low": 0.1, "high": 0.6}}
UNCERTAINTY = {"xi_N": 0.05, "constraint_margin": 1e-4}


def _spaced(rng: np.random.Generator, n: int, radius: float, spacing: float) -> np.ndarray:
    """n points uniform in a disc, pairwise at least ``spacing`` apart (rejection sampling)."""
    pts: list[np.ndarray] = []
    while len(pts) < n:
        p = radius * math.sqrt(rng.uniform()) * np.array([math.cos(a := rng.uniform(0, 2 * math.pi)), math.sin(a)])
        if all(np.linalg.norm(p - q) >= spacing for q in pts):
            pts.append(p)
    return np.array(pts)


def starts_and_goals(kind: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    if kind == "antipodal":  # neighbours on the circle 2.5 R_min apart at least, a random rotation
        radius = max(20.0, 2.5 * R_MIN / (2 * math.sin(math.pi / n)))
        ang = rng.uniform(0, 2 * math.pi) + 2 * math.pi * np.arange(n) / n
        starts = radius * np.column_stack([np.cos(ang), np.sin(ang)])
        return starts, -starts
    if kind == "random":  # a disc that holds n points 2 R_min apart at a fifth of the packing density
        radius = 2 * R_MIN * math.sqrt(n / 0.2) / 2 + 10.0
        return _spaced(rng, n, radius, 2 * R_MIN), _spaced(rng, n, radius, 2 * R_MIN)
    raise ValueError(f"kind: {kind!r} (allowed: {', '.join(KINDS)})")


def scenario(kind: str, n: int, seed: int, keep_right: float = 1.0) -> dict:
    """The fleet scenario document of one trial (validated by supervisor/scenario/schema.py)."""
    rng = np.random.default_rng([seed, n, KINDS.index(kind)])
    starts, goals = starts_and_goals(kind, n, rng)
    longest = float(np.max(np.linalg.norm(goals - starts, axis=1)))
    agents = []
    for i, (s, g) in enumerate(zip(starts, goals, strict=True), start=1):
        heading = math.atan2(g[1] - s[1], g[0] - s[0])
        agents.append({"id": i, "x0": [float(s[0]), float(s[1]), heading, 0.0, 0.0, 0.0],
                       "goal": [float(g[0]), float(g[1])], "speed": SPEED})
    ids = [a["id"] for a in agents]
    return {"name": f"transition-{kind}-{n}", "seed": seed, "duration": round(longest / SPEED + SLACK_S, 1),
            "r_min": R_MIN, "codec": "f16", "defaults": {**DEFAULTS, "keep_right": keep_right}, "agents": agents,
            "graph": {"undirected": [[a, b] for a in ids for b in ids if a < b]},
            "network": NETWORK, "uncertainty": UNCERTAINTY}


def run_trial(doc: dict, out: Path):
    """One trial in this process; its summary."""
    from supervisor.runtime.inprocess import configs, run
    from supervisor.scenario.files import validate

    return run(*configs(validate(doc, doc["name"]), out, None))


def verdict(s: dict) -> dict:
    """A trial's outcome from its summary."""
    fb = s["fallbacks"]
    worst = max(v["fallbacks"] / max(v["solves"], 1) for v in fb.values())
    goals = s["goals"]
    ok = {"separation": s["min_separation"] >= s["r_min"], "goals": bool(goals["all_reached"]),
          "fallbacks": worst < FALLBACK_LIMIT}
    return {"success": all(ok.values()), "criteria": ok, "min_separation": s["min_separation"],
            "collisions": s["collisions"], "completion_time_s": goals["completion_time_s"],
            "goal_error_max": goals["final_max"], "fallback_fraction_max": worst,
            "fallbacks": sum(v["fallbacks"] for v in fb.values()), "solves": sum(v["solves"] for v in fb.values()),
            "longest_fallback_s": max(v["longest_streak_s"] for v in fb.values()),
            "safe_stop_s": max(v["safe_stop_s"] for v in fb.values()),
            "slack_max": s["slack"]["max"], "slack_steps": s["slack"]["steps_with_slack"],
            "codec_max_error": s["codec_guard"]["max_error_sent"], "sim_time_s": s["sim_time_s"],
            "wall_time_s": s["wall_time_s"]}


def _spread(v: list[float]) -> dict | None:
    v = [x for x in v if x is not None]
    if not v:
        return None
    return {"min": float(min(v)), "p50": float(np.median(v)), "max": float(max(v))}


def aggregate(n: int, trials: list[dict]) -> dict:
    from supervisor.experiments.sweep_figures import wilson  # the sweeps' 95 % interval

    k = sum(t["success"] for t in trials)
    lo, hi = wilson(k, len(trials))
    return {"agents": n, "trials": len(trials), "successes": k, "success_rate": k / len(trials) if trials else None,
            "wilson95": [lo, hi],
            "by_kind": {kind: {"trials": sum(t["kind"] == kind for t in trials),
                               "successes": sum(t["success"] for t in trials if t["kind"] == kind)} for kind in KINDS},
            "collisions": int(sum(t["collisions"] for t in trials)),
            "min_separation": _spread([t["min_separation"] for t in trials]),
            "completion_time_s": _spread([t["completion_time_s"] for t in trials]),
            "fallback_fraction": _spread([t["fallback_fraction_max"] for t in trials]),
            "fallbacks": int(sum(t["fallbacks"] for t in trials)), "solves": int(sum(t["solves"] for t in trials)),
            "longest_fallback_s": max((t["longest_fallback_s"] for t in trials), default=None),
            "slack_max": max((t["slack_max"] for t in trials), default=None),
            "slack_steps": int(sum(t["slack_steps"] for t in trials)),
            "codec_max_error": max((t["codec_max_error"] or 0.0 for t in trials), default=None),
            "runs": trials}


def run(agents=(4, 8, 16), trials: int = 20, jobs: int = 1, keep_right: float = 1.0, seed0: int = 1,
        progress=None) -> dict:
    """Every (N, trial): each in its own OS process (``python -m benchmarks.transitions``), ``jobs`` at once."""
    with tempfile.TemporaryDirectory(prefix="dnmpc-transitions-") as tmp:
        todo = [(n, k) for n in agents for k in range(trials)]
        running: list[tuple[int, int, str, Path, subprocess.Popen]] = []
        done: dict[int, list[dict]] = {n: [] for n in agents}
        while todo or running:
            while todo and len(running) < jobs:
                n, k = todo.pop(0)
                kind = KINDS[k % len(KINDS)]
                out = Path(tmp) / f"n{n}-k{k}"
                out.mkdir()
                doc = scenario(kind, n, seed0 + k, keep_right)
                (out / "scenario.json").write_text(json.dumps(doc))
                proc = subprocess.Popen([sys.executable, "-m", "benchmarks.transitions", str(out)],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                running.append((n, k, kind, out, proc))
            n, k, kind, out, proc = running.pop(0)
            if proc.wait() != 0 or not (out / "summary.json").exists():
                raise RuntimeError(f"transitions: trial N={n} #{k} ({kind}) failed (exit {proc.returncode})")
            record = {"kind": kind, "seed": seed0 + k, **verdict(json.loads((out / "summary.json").read_text()))}
            done[n].append(record)
            if progress is not None:
                progress(n, k, record)
    return {"benchmark": "transitions", "r_min": R_MIN, "speed": SPEED, "goal_tolerance_m": GOAL_TOLERANCE,
            "fallback_limit": FALLBACK_LIMIT, "keep_right": keep_right, "codec": "f16",
            "per_n": [aggregate(n, done[n]) for n in agents]}


SCATTER_RADIUS = 30.0


def scattered(seed: int, source: str = "scenarios/v5.toml") -> dict:
    """v5 with every follower starting at a random point within SCATTER_RADIUS of its slot (all
    starts 2 R_min apart, heading and speed of the cruise), so followers cross to their slots."""
    from supervisor.scenario.files import read_document

    doc = read_document(source)
    rng = np.random.default_rng([seed, 30])
    taken = [np.asarray(a["x0"][:2]) for a in doc["agents"] if a.get("role") == "leader"]
    agents = []
    for a in doc["agents"]:
        if a.get("role") == "leader":
            agents.append(a)
            continue
        while True:
            r, ang = SCATTER_RADIUS * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
            p = np.asarray(a["slot"]) + r * np.array([math.cos(ang), math.sin(ang)])
            if all(np.linalg.norm(p - q) >= 2 * R_MIN for q in taken):
                break
        taken.append(p)
        agents.append({**a, "x0": [float(p[0]), float(p[1]), *a["x0"][2:]]})
    return {**doc, "name": f"{doc['name']}-scattered", "seed": seed, "agents": agents}


def run_scattered(trials: int, seed0: int = 1) -> dict:
    """Formation RMS after settling of v5 from scattered starts, one in-process run per seed."""
    runs = []
    with tempfile.TemporaryDirectory(prefix="dnmpc-scattered-") as tmp:
        for k in range(trials):
            out = Path(tmp) / f"k{k}"
            out.mkdir()
            (out / "scenario.json").write_text(json.dumps(scattered(seed0 + k)))
            subprocess.run([sys.executable, "-m", "benchmarks.transitions", str(out)], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            s = json.loads((out / "summary.json").read_text())
            fb = s["fallbacks"]
            runs.append({"seed": seed0 + k, "rms_after_settle": s["formation_error"]["rms_after_settle"],
                         "final": s["formation_error"]["final"], "min_separation": s["min_separation"],
                         "collisions": s["collisions"], "fallbacks": sum(v["fallbacks"] for v in fb.values()),
                         "solves": sum(v["solves"] for v in fb.values()), "slack_max": s["slack"]["max"],
                         "codec_max_error": s["codec_guard"]["max_error_sent"],
                         "codec_packets": s["codec_guard"]["packets_by_codec"]})
    return {"scenario": "v5, followers within 30 m of their slots", "trials": trials,
            "rms_after_settle": _spread([r["rms_after_settle"] for r in runs]),
            "collisions": int(sum(r["collisions"] for r in runs)), "runs": runs}


def table(result: dict) -> str:
    lines = []
    for r in result["per_n"]:
        lo, hi = r["wilson95"]
        ct = r["completion_time_s"]
        lines.append(f"N={r['agents']:>2}: success {r['successes']}/{r['trials']} ({100 * r['success_rate']:.0f} %, "
                     f"95 % CI {100 * lo:.0f}-{100 * hi:.0f} %), collisions {r['collisions']}, min separation "
                     f"{r['min_separation']['min']:.2f}, completion p50 {ct['p50'] if ct else float('nan'):.1f} s, "
                     f"fallbacks {r['fallbacks']}/{r['solves']}, slack max {r['slack_max']:.3g}")
    return "\n".join(lines)


if __name__ == "__main__":  # one trial: python -m benchmarks.transitions <dir with scenario.json>
    import logging

    logging.basicConfig(level=logging.WARNING, format="%(name)s %(levelname)s %(message)s")
    folder = Path(sys.argv[1])
    run_trial(json.loads((folder / "scenario.json").read_text()), folder)
