"""`dnmpc bench cluster`: the triangle in the cluster against `dnmpc up` (needs root).

Three things, each from real runs of the CLI: (1) the same scenario and seed
in lockstep over loopback and over the cluster's namespaces give the same
summary (lockstep is reproducible from the seed, so the transport must not
matter); (2) start-up: wall seconds from the command to the supervisor's
"agents ready", the two launchers interleaved so shared load falls on both
alike, and what the cluster itself adds: making and removing its namespaces;
(3) a 2 s cut of agent 3's link: the summary's network_real.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from supervisor.launch.netns import Cluster

SCENARIO = "scenarios/triangle.toml"
SEED = 1
DURATION_S = 20.0
STARTS = 3  # start-ups timed per launcher
CUT = ("[uncertainty]", "[[network.links]]\nagent = 3\ncut = [[10.0, 12.0]]\n\n[uncertainty]")
COMPARED = ("collisions", "min_separation", "constraint_violations", "packets", "solver_failures")


def _run(cmd: list[str], out: Path, stop_when_ready: bool = False) -> tuple[float, dict | None]:
    """Seconds to "agents ready" and the run's summary (None when stopped once ready)."""
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "supervisor.cli", *cmd, "--seed", str(SEED), "--out", str(out)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ready, tail = None, []
    for line in p.stderr:
        tail = [*tail[-4:], line.rstrip()]
        if ready is None and "agents ready" in line:
            ready = time.perf_counter() - t0
            if stop_when_ready:
                p.send_signal(signal.SIGINT)  # Ctrl-C: both launchers stop every process
    if p.wait() != 0 and not stop_when_ready:
        raise RuntimeError(f"bench cluster: {' '.join(cmd)} failed with code {p.returncode}: {' | '.join(tail)}")
    if ready is None:
        raise RuntimeError(f"bench cluster: {' '.join(cmd)} never got its agents ready")
    return ready, None if stop_when_ready else json.loads((out / "summary.json").read_text())


def netns_setup_s() -> float:
    """Wall seconds to make the triangle's cluster (hub, supervisor, three agents) and remove it."""
    t0 = time.perf_counter()
    with Cluster() as net:
        for label in ("supervisor", "agent-1", "agent-2", "agent-3"):
            net.add(label)
    return time.perf_counter() - t0


def run() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        up = ["up", SCENARIO, "--duration", str(DURATION_S)]
        _, loop_s = _run(up, tmp / "up")
        _, cluster_s = _run(["cluster", *up], tmp / "cluster")
        starts = {"up": [], "cluster": []}
        for k in range(STARTS):
            starts["up"].append(_run(up, tmp / f"s-up-{k}", stop_when_ready=True)[0])
            starts["cluster"].append(_run(["cluster", *up], tmp / f"s-cl-{k}", stop_when_ready=True)[0])
        cut_path = tmp / "cut.toml"
        text = Path(SCENARIO).read_text()
        if CUT[0] not in text:
            raise RuntimeError(f"bench cluster: {SCENARIO} has no {CUT[0]!r} to put the cut before")
        cut_path.write_text(text.replace(CUT[0], CUT[1]))
        _, cut_s = _run(["cluster", "up", str(cut_path), "--duration", str(DURATION_S)], tmp / "cut")
    same = {k: loop_s[k] == cluster_s[k] for k in COMPARED}
    rms = (loop_s["formation_error"]["rms_after_settle"], cluster_s["formation_error"]["rms_after_settle"])
    return {
        "scenario": SCENARIO, "seed": SEED, "duration_s": DURATION_S, "clock": "lockstep",
        "same_fields": same, "formation_rms_after_settle": {"up": rms[0], "cluster": rms[1]},
        "formation_rms_difference": abs(rms[0] - rms[1]),
        "start_s": {k: sorted(v) for k, v in starts.items()},
        "start_overhead_s_median": sorted(starts["cluster"])[STARTS // 2] - sorted(starts["up"])[STARTS // 2],
        "netns_setup_and_removal_s": sorted(netns_setup_s() for _ in range(STARTS))[STARTS // 2],
        "cut": {k: cut_s[k] for k in ("collisions", "min_separation")} | {"network_real": cut_s["network_real"]},
        "note": "timings under shared load (2 cores, other jobs running); the launchers interleaved",
    }


def describe(r: dict) -> str:
    cut = r["cut"]["network_real"]["cuts"][0]
    return (f"same summary fields: {r['same_fields']}, formation RMS {r['formation_rms_after_settle']}\n"
            f"start to agents ready (s): {r['start_s']}, cluster overhead {r['start_overhead_s_median']:.2f} s "
            f"(namespaces made and removed in {r['netns_setup_and_removal_s']:.2f} s)\n"
            f"cut of agent 3 for 2 s: lost {cut['detect_wall_s']:.2f} s after, back {cut['rejoin_wall_s']:.2f} s "
            f"after the link, collisions {r['cut']['collisions']}")
