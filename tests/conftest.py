"""Shared test helpers: free loopback ports, the interpreter for child processes."""

from __future__ import annotations

import socket

import pytest


@pytest.fixture
def endpoint() -> str:
    """A loopback TCP endpoint on a port the OS just handed out, so parallel tests never collide."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"tcp/127.0.0.1:{port}"
