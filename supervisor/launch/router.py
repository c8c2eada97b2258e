"""A Zenoh session in router mode, the cluster's stand-in for zenohd (`dnmpc cluster up --router`).

The supervisor and the agents connect to it as clients, as they do to zenohd in the
router deploy (deploy/docker-compose.router.yml); it runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import logging
import signal
import threading

from bus.session import Mode, SessionConfig, open_session

log = logging.getLogger("dnmpc.router")


def main(listen: str, extra: dict | None = None) -> int:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with open_session(SessionConfig(mode=Mode.router, listen=(listen,), extra=extra or {})):
        log.info("router listening on %s", listen)
        stop.wait()
    return 0
