"""Shared test helpers."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from bus.session import free_endpoint

CHROMIUM = "/usr/bin/chromium"
# Tests of the session's fleets (below) by fixture, and the xdist group each joins: under `--dist
# loadgroup` one worker runs a group, so each fleet runs once, not once per worker.
FLEETS = {"triangle_run": "triangle", "triangle_sweep": "triangle", "crossing": "crossing"}

# The suite's solvers run in the CasADi VM (tests/agents/test_codegen.py sets its own mode): a
# background compile per new problem shape would leave detached gcc processes, up to minutes of CPU
# each, behind the tests that started them. Inherited by every process a test starts.
os.environ.setdefault("DNMPC_CODEGEN", "off")


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by the marks added here
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test of the session's fleets joins their xdist group (each fleet runs once, on one worker)
    and is an integration test. Integration tests go first, then the long ones: the long runs start
    early and the short tests fill in behind them, rather than one long run ending the lane alone."""
    for item in items:
        for group in {FLEETS[f] for f in getattr(item, "fixturenames", ()) if f in FLEETS}:
            item.add_marker(pytest.mark.xdist_group(group))
            item.add_marker(pytest.mark.integration)
    items.sort(key=lambda item: (item.get_closest_marker("integration") is None,
                                 item.get_closest_marker("long") is None))


@pytest.fixture
def endpoint() -> str:
    """A loopback endpoint on a port the OS just handed out, so parallel tests never collide."""
    return free_endpoint()


@pytest.fixture(scope="session")
def browser():
    """Debian's chromium, headless, driven by playwright (which never downloads a browser of its own)."""
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} missing: `apt-get install chromium` (.ci/run does it)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])  # root in CI: no sandbox
        yield b
        b.close()


@pytest.fixture(scope="session")
def triangle_sweep(tmp_path_factory):
    """tests/helpers.py SWEEP through the Python API, both cells at once: each `dnmpc up` in its own
    process, without the figures no test reads (about 2 s of CPU a cell). Its directory and table."""
    import dnmpc
    from supervisor.experiments.sweep import parse_param
    from tests.helpers import SWEEP

    scenario, param, seeds, duration = SWEEP
    p = parse_param(param)
    out = tmp_path_factory.mktemp("sweep") / "sweep"
    return out, dnmpc.sweep(scenario, {p.key: p.values}, seeds=seeds, duration=duration, out=out, jobs=2,
                            figures=False)


@pytest.fixture(scope="session")
def triangle_run(tmp_path_factory):
    """The triangle's first 3 s (nnlm:8, seed 1) through the Python API: the supervisor and three agent
    processes. Its ``launch_s``: the wall seconds the call took, which bound its agents' ages."""
    import dnmpc

    out = tmp_path_factory.mktemp("api") / "triangle"
    start = time.monotonic()
    run = dnmpc.run(dnmpc.Scenario.load("scenarios/triangle.toml").with_(duration=3.0), seed=1, out=out,
                    progress=False)
    run.launch_s = time.monotonic() - start
    return run


@pytest.fixture(scope="session")
def crossing(tmp_path_factory):
    """The antipodal crossing, clean in process and attacked as `dnmpc up` (tests/crossing.py)."""
    from tests.crossing import run_crossing

    return run_crossing(tmp_path_factory.mktemp("crossing"))
