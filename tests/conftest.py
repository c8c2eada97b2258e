"""Shared test helpers."""

from __future__ import annotations

import pytest

from bus.session import free_endpoint


@pytest.fixture
def endpoint() -> str:
    """A loopback endpoint on a port the OS just handed out, so parallel tests never collide."""
    return free_endpoint()
