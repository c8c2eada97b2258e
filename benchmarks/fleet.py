"""`dnmpc bench fleet`: what a lockstep step costs as the fleet grows, against what it must cost.

For each N, one real `dnmpc up --clock lockstep` run of an echelon of N AUVs: the V's vehicles,
weights, reference, network and codec (scenarios/v5.toml; N = 5 is the V itself), the others on
its two wings 15 m apart, each wing a chain (agent k receives from k - 2) and each rank's pair
linked both ways, as in the V. From the run's summary and event log:

- the real-time factor of the loop (between the log's start and stop: the ready handshake left
  out) and of the whole run (`dnmpc up` from its start to its exit), and the wall time per
  sampling step (T = 0.1 s);
- CPU per agent-step by phase, as every process reports it (bus/phases.py): solve, encode,
  decode, agent (the rest of the agent's step: neighbours' plans resampled, goal, packet built)
  and messaging (the rest of the agent process: envelope, msgpack, Zenoh's threads); the
  supervisor's share of all the run's CPU;
- peak RSS per agent and its start-to-first-solve (from its OS process start);
- a lower bound on the wall time per step, in the same benchmark run: the isolated solve + encode
  CPU per agent-step x N / cores, isolated meaning measured in the in-process runner
  (supervisor/runtime/inprocess.py) on the same scenario, whose agents take turns on one core;
  the overhead is wall per step over it.

The slope is the least-squares line of the CPU per step of every process together against N: what
one more agent costs per step. Timings on a shared machine move with its load (recorded, as the
load average, before and after each run); the ratios (overhead, shares) much less.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from supervisor.scenario.files import read_document

V = "scenarios/v5.toml"
WING_SPACING = 15.0  # m between ranks along a wing, as in the V
WING_ANGLES = (math.radians(150.0), math.radians(210.0))  # port and starboard wings, from the heading
ISOLATED_S = 5.0  # simulated seconds of the in-process run that gives the isolated solve + encode
RUN_TIMEOUT_S = 3600


def echelon(n: int, codec: str | None = None) -> dict:
    """The scenario document of an echelon of n >= 3 AUVs: the V of scenarios/v5.toml for n = 5."""
    doc = read_document(V)
    if codec is not None:
        doc["codec"] = codec
    return doc if n == len(doc["agents"]) else wings(doc, n)


def wings(doc: dict, n: int) -> dict:
    """The V's document with n agents: its leader, the others on its two wings."""
    leader = doc["agents"][0]
    heading, rest = leader["x0"][2], leader["x0"][3:]
    agents = [leader]
    for k in range(2, n + 1):
        rank, angle = k // 2, heading + WING_ANGLES[k % 2]
        slot = [round(WING_SPACING * rank * math.cos(angle), 3), round(WING_SPACING * rank * math.sin(angle), 3)]
        agents.append({"id": k, "slot": slot, "x0": [*slot, heading, *rest]})
    pairs = [[k, k + 1] for k in range(2, n, 2)]  # each rank's port and starboard agents
    return {**doc, "name": f"echelon{n}", "agents": agents,
            "graph": {"undirected": [[1, 2], [1, 3], *pairs], "directed": [[k - 2, k] for k in range(4, n + 1)]}}


def isolated(scen: Path, out: Path) -> float:
    """Solve + encode CPU seconds per agent-step of the scenario in the in-process runner, in an OS
    process of its own (``python -m benchmarks.fleet``): the runner's events and the solvers' banners
    go to its stdout, not to ours."""
    subprocess.run([sys.executable, "-m", "benchmarks.fleet", str(scen), str(out)], check=True,
                   capture_output=True, timeout=RUN_TIMEOUT_S)
    return json.loads((out / "isolated.json").read_text())["solve_encode_s"]


def _isolated_main(scen: str, out: str) -> None:
    from supervisor.runtime.inprocess import configs, run_processes
    from supervisor.scenario.files import load_fleet

    sc, out = load_fleet(scen), Path(out)
    core, procs = run_processes(*configs(sc, out, min(ISOLATED_S, sc.duration)))
    spent = sum(p.cpu.spent["solve"] + p.cpu.spent["encode"] for p in procs) / core["solves"]
    (out / "isolated.json").write_text(json.dumps({"solve_encode_s": spent}))


def _loop_wall(out: Path) -> float:
    """Wall seconds between the event log's start and stop."""
    walls = {e["ev"]: e["wall"] for e in map(json.loads, (out / "events.jsonl").read_text().splitlines())
             if e["ev"] in ("start", "stop")}
    return walls["stop"] - walls["start"]


def _spread(v: list[float]) -> dict:
    return {"p50": float(np.median(v)), "max": float(max(v))}


def measure(n: int, doc: dict, duration: float, cores: int, tmp: Path) -> dict:
    """One N: the fleet run and, in the same benchmark run, its isolated lower bound."""
    doc = {**doc, "duration": duration}
    scen, out = tmp / f"fleet{n}.json", tmp / f"run{n}"
    scen.write_text(json.dumps(doc))
    load0, t0 = os.getloadavg()[0], time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "up", str(scen), "--clock", "lockstep",
                        "--duration", str(duration), "--out", str(out)], capture_output=True, text=True,
                       timeout=RUN_TIMEOUT_S)
    whole = time.perf_counter() - t0
    row = {"agents": n, "scenario": doc["name"], "exit_code": r.returncode, "load_avg": [load0, os.getloadavg()[0]]}
    if not (out / "summary.json").exists():
        return {**row, "complete": False, "error": r.stderr[-400:]}
    s = json.loads((out / "summary.json").read_text())
    agents = [p for p in s["processes"] if p["role"] == "agent" and p.get("cpu_s")]
    sup = next(p for p in s["processes"] if p["role"] == "supervisor")
    steps, agent_steps, loop = duration / doc["defaults"]["T"], s["solves"], _loop_wall(out)
    per = lambda sec: 1e3 * sec / agent_steps  # noqa: E731  ms per agent-step
    phase = {k: per(sum(p["cpu_s"].get(k, 0.0) for p in agents)) for k in ("solve", "encode", "decode", "agent")}
    phase["messaging"] = per(sum(p["cpu_s"]["total"] for p in agents)) - sum(phase.values())
    cpu_all = sum(p["cpu_s"]["total"] for p in agents) + sup["cpu_s"]["total"]
    bound = 1e3 * isolated(scen, tmp / f"alone{n}") * n / cores
    wall_step = 1e3 * loop / steps
    return {**row, "complete": s.get("complete", False), "collisions": s["collisions"],
            "rtf_loop": duration / loop, "rtf_whole": duration / whole, "wall_per_step_ms": wall_step,
            "cpu_per_agent_step_ms": phase, "supervisor_per_agent_step_ms": per(sup["cpu_s"]["total"]),
            "supervisor_share": sup["cpu_s"]["total"] / cpu_all, "cpu_per_step_ms": 1e3 * cpu_all / steps,
            "peak_rss_mb": _spread([p["peak_rss_mb"] for p in agents]),
            "first_solve_s": _spread([p["first_solve_s"] for p in agents]),
            "lower_bound_ms": bound, "overhead": wall_step / bound}


def slope(rows: list[dict], key: str) -> dict:
    """The least-squares line of ``key`` against N, and its worst relative residual."""
    rows = [r for r in rows if key in r]
    if len(rows) < 2:
        return {}
    n, y = np.array([r["agents"] for r in rows], float), np.array([r[key] for r in rows])
    b, a = np.polyfit(n, y, 1)
    return {"per_agent_ms": float(b), "intercept_ms": float(a),
            "max_relative_residual": float(np.max(np.abs(y - (a + b * n)) / y))}


def run(sizes: tuple[int, ...], duration: float, codec: str | None = None) -> dict:
    cores = len(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory(prefix="dnmpc-fleet-") as tmp:
        rows = [measure(n, echelon(n, codec), duration, cores, Path(tmp)) for n in sizes]
    return {"duration_s": duration, "codec": codec or read_document(V)["codec"], "cores": cores, "runs": rows,
            "slope_cpu_per_step": slope(rows, "cpu_per_step_ms"),
            "slope_wall_per_step": slope(rows, "wall_per_step_ms")}


def table(result: dict) -> str:
    head = (f"lockstep echelons, {result['duration_s']:g} s, codec {result['codec']}, {result['cores']} cores\n"
            "| N | exit | RTF loop | RTF whole | wall/step ms "
            "| CPU/agent-step ms solve / encode / decode / agent / messaging "
            "| supervisor share | lower bound ms | overhead | RSS MB (max) | first solve s (max) | load |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in result["runs"]:
        if "rtf_loop" not in r:
            lines.append(f"| {r['agents']} | {r['exit_code']} | no summary | | | | | | | | | |")
            continue
        c = r["cpu_per_agent_step_ms"]
        lines.append(f"| {r['agents']} | {r['exit_code']} | {r['rtf_loop']:.2f} | {r['rtf_whole']:.2f} | "
                     f"{r['wall_per_step_ms']:.1f} | {c['solve']:.2f} / {c['encode']:.2f} / {c['decode']:.2f} / "
                     f"{c['agent']:.2f} / {c['messaging']:.2f} | {r['supervisor_share']:.2f} | "
                     f"{r['lower_bound_ms']:.1f} | "
                     f"{r['overhead']:.2f} | {r['peak_rss_mb']['max']:.0f} | {r['first_solve_s']['max']:.1f} | "
                     f"{r['load_avg'][0]:.1f}-{r['load_avg'][1]:.1f} |")
    s = result["slope_cpu_per_step"]
    if s:
        lines.append(f"CPU per step = {s['intercept_ms']:.1f} ms + {s['per_agent_ms']:.2f} ms x N "
                     f"(worst relative residual {s['max_relative_residual']:.2f})")
    return "\n".join(lines)


if __name__ == "__main__":
    _isolated_main(*sys.argv[1:])
