"""The suite's one attacked run (tests/conftest.py `crossing`): benchmarks.transitions' antipodal crossing
of four AUVs, seed 3, 8 s (the agents' conflict, keep right, begins at about 6.5 s), run twice: clean in
this process (supervisor/runtime/inprocess.py, as `dnmpc bench transitions` runs its trials), and as a real
`dnmpc up` (OS processes on loopback Zenoh) while tests/attacker.py forges, replays and floods on its
endpoint. test_inprocess.py asks that the two fly alike, test_outside_attacker.py that nothing sent was
applied: a run the attack had changed could not match the clean one, so one real run serves both."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

from benchmarks.transitions import run_trial, scenario

ATTACKER = Path(__file__).parent / "attacker.py"
RUN_TIMEOUT_S = 300
# 8 s: into the crossing; also, the attacker connects only once the launcher names its endpoint, and a
# 3 s run on a loaded machine once ended before it had sent anything.
DURATION_S = 8.0


@dataclass(frozen=True)
class Crossing:
    clean: Path  # the in-process run's folder
    attacked: Path  # the real run's folder
    output: str  # the launcher's stderr
    exit_code: int  # the launcher's
    attacker_exit_code: int
    attacker_stderr: str
    report: dict  # the attacker's last line: what it overheard and sent


def run_crossing(tmp: Path) -> Crossing:
    doc = {**scenario("antipodal", 4, seed=3), "duration": DURATION_S}
    path = tmp / "antipodal4.json"
    path.write_text(json.dumps(doc))
    clean = tmp / "clean"
    clean.mkdir()
    run_trial(doc, clean)
    attacked = tmp / "attacked"
    run = subprocess.Popen([sys.executable, "-m", "supervisor.cli", "up", str(path), "--out", str(attacked),
                            "--no-figures"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    endpoint = None
    for line in run.stderr:  # the launcher names its endpoint first
        lines.append(line)
        if m := re.search(r"dnmpc up: run \S+ on (\S+)", line):
            endpoint = m.group(1)
            break
    assert endpoint, "".join(lines)
    pump = threading.Thread(target=lambda: lines.extend(run.stderr), daemon=True)
    pump.start()
    attacker = subprocess.Popen([sys.executable, str(ATTACKER), endpoint], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        code = run.wait(timeout=RUN_TIMEOUT_S)
        attacker.terminate()  # the run is over: rather than the attacker's own 3 s of silence
        report, err = attacker.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        for p in (run, attacker):
            if p.poll() is None:
                p.kill()
    run.stdout.read()
    pump.join(timeout=10)
    last = report.strip().splitlines()[-1:] or ["{}"]
    return Crossing(clean, attacked, "".join(lines), code, attacker.returncode, err, json.loads(last[0]))
