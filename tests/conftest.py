"""Shared test helpers."""

from __future__ import annotations

import pytest

from bus.session import free_endpoint


@pytest.fixture
def endpoint() -> str:
    """A loopback endpoint on a port the OS just handed out, so parallel tests never collide."""
    return free_endpoint()


@pytest.fixture(scope="session")
def triangle_run(tmp_path_factory):
    """The triangle's first 3 s (seed 1) through the Python API: the supervisor and three agent processes."""
    import dnmpc

    out = tmp_path_factory.mktemp("api") / "triangle"
    return dnmpc.run(dnmpc.Scenario.load("scenarios/triangle.toml").with_(duration=3.0), seed=1, out=out)
