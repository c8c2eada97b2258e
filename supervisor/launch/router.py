"""A Zenoh session in router mode, the cluster's stand-in for zenohd (`dnmpc cluster up --router`).

The supervisor and the agents connect to it as clients, as they do to zenohd in the
router deploy (deploy/docker-compose.router.yml); with a configuration file it is
zenohd's of that deploy (mutual TLS and access control, deploy.router.router_config).
It runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
from pathlib import Path

import zenoh

from bus.session import Mode, SessionConfig

log = logging.getLogger("dnmpc.router")


def main(listen: str, extra: dict | None = None, config: Path | None = None) -> int:
    """Listen on ``listen``; ``config``: a zenohd configuration (JSON5) to start from, ``extra`` on top."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if config is None:
        conf = SessionConfig(mode=Mode.router, listen=(listen,), extra=extra or {}).to_zenoh()
    else:
        conf = zenoh.Config.from_json5(config.read_text())
        for key, value in {"listen/endpoints": [listen], **(extra or {})}.items():
            conf.insert_json5(key, json.dumps(value))
    with zenoh.open(conf):
        log.info("router listening on %s", listen)
        stop.wait()
    return 0
