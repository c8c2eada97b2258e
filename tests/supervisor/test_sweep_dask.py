"""`dnmpc sweep --scheduler`: the cells as tasks of a real Dask cluster, a `dask scheduler` and a
`dask worker` process started here and stopped by their pids; the same table as the local sweep."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from supervisor.experiments.dask_cells import WORKER_FILE
from supervisor.experiments.sweep import parse_param, sweep
from tests.helpers import SWEEP

ROOT = Path(__file__).resolve().parents[2]
DASK = Path(sys.executable).with_name("dask")
READY_S = 60.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and a one-thread worker (no nanny: one OS process each; the test's one task needs no
    second worker); the scheduler's address and the set of worker addresses."""
    from distributed import Client

    address = f"tcp://127.0.0.1:{_free_port()}"
    logs = tmp_path / "dask-logs"
    logs.mkdir()
    commands = [[str(DASK), "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                 "--no-dashboard", "--no-show"]]
    commands.append([str(DASK), "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", "w0",
                     "--local-directory", str(tmp_path / "w0")])
    procs = []
    try:
        for k, cmd in enumerate(commands):
            with open(logs / f"{k}.log", "w") as log:
                procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path))
        with Client(address, timeout=READY_S) as client:
            client.wait_for_workers(1, timeout=READY_S)
            workers = set(client.scheduler_info()["workers"])
        yield address, workers
    finally:
        # one at a time, workers first: a worker told to stop while its scheduler closes hung in its
        # own close until the 10 s below ran out
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.mark.integration
def test_sweep_on_a_dask_cluster_gives_the_local_sweeps_table(tmp_path, monkeypatch, dask_cluster, triangle_sweep):
    monkeypatch.chdir(ROOT)
    address, workers = dask_cluster
    local, here = triangle_sweep  # the same grid, run here
    triangle, param, seeds, duration = SWEEP
    params = [parse_param(param)]
    out = tmp_path / "there"
    # cell 0 as the local sweep left it: the cluster runs cell 1 alone (its delays U(0.1, 4.0), not the
    # shipped scenario's: the parameter reached the worker) and resumes cell 0 (one fleet run fewer)
    shutil.copytree(local / "cell-0000", out / "cell-0000")
    there = sweep(triangle, params, seeds, out, jobs=1, duration=duration, scheduler=address, figures=False)
    assert [r["status"] for r in there] == ["ok", "ok"]
    # lockstep: the same seed gives the same run wherever it runs
    assert pd.DataFrame(there).drop(columns="wall_time_s").equals(here.drop(columns="wall_time_s"))
    lost = here["packets.lost_threshold"]
    assert here.loc[0, "packets.sent"] > 0 and lost[0] == 0 < lost[1]  # two runs the delays tell apart
    cell = out / "cell-0001"
    assert (cell / WORKER_FILE).read_text().strip() in workers  # it ran in a worker process
    summary = json.loads((cell / "run" / "summary.json").read_text())  # it landed as a local cell does
    assert summary["complete"] is True and (cell / "log.txt").stat().st_size > 0
    assert not (cell / "run" / "index.html").exists()  # --no-figures reached the worker's run too
    assert (cell / "exit_code").read_text().strip() == "0"
    assert (out / "table.csv").read_text().count("\n") == 3
    # resumed, nothing runs again: no task reaches the cluster
    stamps = {f: f.stat().st_mtime_ns for f in out.glob("cell-*/run/summary.json")}
    assert sweep(triangle, params, seeds, out, jobs=1, duration=duration, scheduler=address) == there
    assert stamps == {f: f.stat().st_mtime_ns for f in out.glob("cell-*/run/summary.json")}


def test_agents_and_the_cli_do_not_load_dask():
    """An agent's start stays fast: dask is imported by a sweep on a scheduler only."""
    code = ("import sys, agents.process, supervisor.cli, supervisor.experiments.sweep; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'dask', 'distributed', 'tornado'}))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
