"""The fork server (supervisor/launch/forkserver.py): agents forked from a pre-imported parent, each its
own OS process with its own pid, pipes and exit code."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys

import pytest

from supervisor.launch.forkserver import ForkServer
from supervisor.launch.launcher import ONE_THREAD

pytestmark = pytest.mark.integration


@pytest.fixture
def server():
    s = ForkServer({**os.environ, **ONE_THREAD, "PYTHONUNBUFFERED": "1"})
    yield s
    s.close()


def parent_of(pid: int) -> int:
    return int(next(line.split()[1] for line in open(f"/proc/{pid}/status") if line.startswith("PPid:")))


def test_each_child_has_its_own_pid_pipes_and_exit_code(server, endpoint):
    usage = server.spawn(["agent", "scenarios/triangle.toml"])  # no --id: a usage error, exit 2
    missing = server.spawn(["agent", "/no/such.toml", "--id", "1", "--insecure"])  # exit 1, said on stderr
    # Nobody listens at its endpoint: it waits there until killed.
    waiting = server.spawn(["agent", "scenarios/triangle.toml", "--id", "1", "--insecure", "--connect", endpoint])
    pids = {usage.pid, missing.pid, waiting.pid}
    assert len(pids) == 3 and server.proc.pid not in pids and os.getpid() not in pids
    assert usage.wait(timeout=30) == 2 and "Missing option '--id'" in usage.stderr.read()
    assert missing.wait(timeout=30) == 1
    assert missing.stderr.read().splitlines()[-1] == "dnmpc: error: /no/such.toml: no such scenario file"
    assert parent_of(waiting.pid) == server.proc.pid and waiting.poll() is None
    with pytest.raises(subprocess.TimeoutExpired):
        waiting.wait(timeout=0.2)
    waiting.send_signal(signal.SIGKILL)
    assert waiting.wait(timeout=30) == -signal.SIGKILL


def test_a_server_with_a_blas_thread_pool_refuses_to_fork():
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("OpenBLAS starts no pool on one core")
    with pytest.raises(RuntimeError, match="fork server: 2 threads after its imports"):
        ForkServer({**os.environ, "OPENBLAS_NUM_THREADS": "2"})


def import_cpu_s() -> float:
    """CPU seconds an exec'd agent spends on its imports alone, measured here."""
    code = ("import time; import supervisor.cli, agents.process, supervisor.scenario.fleet_config; "
            "print(time.process_time())")
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                env={**os.environ, **ONE_THREAD}).stdout)


def up_triangle(out, duration: float, **env: str) -> tuple[subprocess.CompletedProcess, dict, dict]:
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "up", "scenarios/triangle.toml", "--duration",
                        str(duration), "--out", str(out), "--no-figures"], capture_output=True, text=True,
                       timeout=300, env={**os.environ, **env})
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    return r, s, {p["id"]: p for p in s["processes"] if p["role"] == "agent"}


def test_dnmpc_up_forks_agents_that_skip_the_imports_and_are_listed(triangle_run, tmp_path):
    # the forked agents: the session's triangle run (tests/conftest.py), the launcher's as `dnmpc up`'s
    s = triangle_run.summary
    agents = {p["id"]: p for p in s["processes"] if p["role"] == "agent"}
    log = (triangle_run.dir / "log.txt").read_text()
    said = {int(i): int(p) for i, p in re.findall(r"\[agent (\d)\] agent \d ready \(pid (\d+)\)", log)}
    assert {i: p["pid"] for i, p in agents.items()} == said and len(set(said.values())) == 3
    assert all(p["exit_code"] == 0 for p in agents.values()) and s["complete"] is True
    assert all(0 < p["first_solve_s"] < triangle_run.launch_s for p in agents.values())
    # The same agents started by exec (a BLAS pool makes the server refuse, the launcher's fallback)
    # spend their imports before the first solve as well; forked ones do not. The solver's build and
    # first solve are the same in both, so the difference is the imports, of which half must show
    # (and would not, had the session's run started its agents by exec).
    r, _, execd = up_triangle(tmp_path / "exec", 0.2, OPENBLAS_NUM_THREADS="2")
    assert "agents start by exec" in r.stderr
    imports = import_cpu_s()
    forked_cpu = max(p["first_solve_cpu_s"] for p in agents.values())
    assert forked_cpu < min(p["first_solve_cpu_s"] for p in execd.values()) - 0.5 * imports, (imports, execd)


def test_spawns_in_a_row_each_get_their_own_child_even_when_it_exits_at_once(server):
    """A child's pid answer or exit may come before spawn() waits for it: none is lost."""
    children = [server.spawn(["agent", "scenarios/triangle.toml"]) for _ in range(20)]  # usage errors
    assert len({c.pid for c in children}) == 20
    assert [c.wait(timeout=60) for c in children] == [2] * 20
