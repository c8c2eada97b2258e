"""Zenoh sessions from a small config: loopback by default, multicast scouting off.

Received samples go through bus/transport.py's Inbox: the Zenoh callback only
puts (key, bytes) on a queue, and the caller's worker takes them with a
timeout, so no heavy work runs inside a Zenoh callback and no wait can hang.
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass, field
from enum import StrEnum

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


class Mode(StrEnum):
    peer = "peer"
    client = "client"
    router = "router"


@dataclass(frozen=True)
class Tls:
    """Mutual TLS: this participant's certificate (its common name says who it is to a router's access
    control, deploy/zenoh/router-tls-acl.json5) and the CA that signed everyone's."""

    ca: str
    certificate: str
    private_key: str

    @classmethod
    def from_dir(cls, folder: str, name: str) -> Tls:
        """``folder``/ca.pem, ``folder``/<name>.pem and ``folder``/<name>-key.pem."""
        return cls(f"{folder}/ca.pem", f"{folder}/{name}.pem", f"{folder}/{name}-key.pem")


@dataclass(frozen=True)
class SessionConfig:
    mode: Mode = Mode.peer
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    tls: Tls | None = None
    extra: dict = field(default_factory=dict)

    def to_zenoh(self) -> zenoh.Config:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(str(self.mode)))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        # The default scouting delay adds 0.5 s to opening a session.
        conf.insert_json5("scouting/delay", "0")
        if self.tls is not None:
            side = "listen" if self.listen else "connect"
            conf.insert_json5("transport/link/tls", json.dumps({
                "root_ca_certificate": self.tls.ca, f"{side}_certificate": self.tls.certificate,
                f"{side}_private_key": self.tls.private_key, "enable_mtls": True}))
        for key, value in self.extra.items():
            conf.insert_json5(key, json.dumps(value))
        return conf


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port the OS just handed out (free at this instant)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


# The Zenoh lease: a session whose peer is silent this long is closed (its liveliness tokens go).
# Zenoh's default is 10 s; `dnmpc cluster up` shortens it so a cut link is noticed within about 1 s.
LEASE_KEY = "transport/link/tx/lease"


def _lease(lease_ms: int | None) -> dict:
    return {} if lease_ms is None else {LEASE_KEY: lease_ms}


def listener(endpoint: str = DEFAULT_ENDPOINT, tls: Tls | None = None, lease_ms: int | None = None) -> SessionConfig:
    """The session others connect to (the supervisor's, or a benchmark's server)."""
    return SessionConfig(mode=Mode.peer, listen=(endpoint,), tls=tls, extra=_lease(lease_ms))


# A client waits for its endpoint rather than failing: agents may start before
# the supervisor listens. open() blocks up to the timeout, retrying meanwhile.
CONNECT_TIMEOUT_MS = 30_000
CONNECT_RETRY = {"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 1.5}


def connector(endpoint: str = DEFAULT_ENDPOINT, tls: Tls | None = None, lease_ms: int | None = None) -> SessionConfig:
    """A session that connects to ``endpoint`` (an agent's), retrying until it listens, and again
    after its session is lost (the retry period caps the time to reconnect once the link is back)."""
    return SessionConfig(mode=Mode.client, connect=(endpoint,), tls=tls,
                         extra={"connect/exit_on_failure": False, "connect/timeout_ms": CONNECT_TIMEOUT_MS,
                                "connect/retry": CONNECT_RETRY, **_lease(lease_ms)})


def open_session(config: SessionConfig) -> zenoh.Session:
    """Open a session; use it as a context manager so it is closed."""
    return zenoh.open(config.to_zenoh())


def publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher that blocks rather than drops when the network is congested."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
