"""`dnmpc view`: the live page of a run, served on 127.0.0.1 (starlette on uvicorn).

A Zenoh client like any other: it subscribes to the run's measurements,
controls, plans and deliveries and opens their envelopes without the key (a
monitor may read, decisions D3; a worker thread feeds them to a FleetState;
the Zenoh callbacks only queue), and pushes a snapshot to every open page
over a websocket UPDATE_HZ times a second. The page's fault buttons POST to
/fault, which publishes a FaultRequest on the run's request key, sealed
under the run's key: the supervisor carries it out through its fault
machinery, as it would a scheduled fault, and records it in summary.faults.
Without the key (and not told the run is --insecure) the view only watches:
the page shows no fault buttons and /fault refuses.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import threading
import time
from dataclasses import dataclass

import uvicorn
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from bus.envelope import EnvelopeError, Opener, Sealer
from bus.keys import RunKeys
from bus.messages import REQUEST_ACTIONS, FaultRequest, MessageError, decode_fault_request, encode_fault_request
from bus.session import Tls, connector, open_session
from bus.transport import Inbox, ZenohTransport
from supervisor.view.fleet_state import FleetState, ViewConfig
from supervisor.view.page import PAGE

log = logging.getLogger("dnmpc.view")

UPDATE_HZ = 10.0  # snapshots per second to each page (the issue asks at least 5)
DEFAULT_STALL_S = 2.0  # wall seconds of a requested supervisor stall
DEFAULT_CUT_S = 2.0  # simulated seconds of a requested link cut or partition


@dataclass(frozen=True)
class ServerConfig:
    view: ViewConfig
    endpoint: str
    port: int
    host: str = "127.0.0.1"
    key: bytes | None = None  # the run's: fault requests are sealed under it
    insecure: bool = False  # the run is --insecure: fault requests go unsealed
    tls: Tls | None = None  # through a router: the certificate named "view" (its ACL rules, deploy/router.py)

    @property
    def faults(self) -> bool:
        """Whether the page may request faults: the supervisor refuses what is not sealed by the run key."""
        return self.key is not None or self.insecure


FAULTS_OFF = "fault requests disabled: the view has no run key (dnmpc view --key-file PATH)"


def app(state: FleetState, send_request) -> Starlette:
    """The page, its websocket and the fault endpoint; ``send_request(FaultRequest)`` publishes, None:
    the view only watches (no key), and the page says so."""
    seq = itertools.count(1)
    faults = {"faults": send_request is not None, "faults_off": None if send_request else FAULTS_OFF}

    async def page(_: Request) -> HTMLResponse:
        return HTMLResponse(PAGE)

    async def updates(ws: WebSocket) -> None:
        await ws.accept()
        try:
            while True:
                await ws.send_json({**state.snapshot(), **faults})
                await asyncio.sleep(1.0 / UPDATE_HZ)
        except (WebSocketDisconnect, RuntimeError):  # the page went away
            return

    async def fault(request: Request) -> JSONResponse:
        if send_request is None:
            return JSONResponse({"ok": False, "error": FAULTS_OFF}, status_code=403)
        try:
            body = await request.json()
            action = body["action"]
            default = DEFAULT_STALL_S if action == "stall_supervisor" else DEFAULT_CUT_S
            r = FaultRequest(seq=next(seq), action=action, id=int(body.get("id", -1)), to=int(body.get("to", -1)),
                             seconds=float(body.get("seconds", default)))
            decode_fault_request(encode_fault_request(r))  # the supervisor's own check, before sending
        except (ValueError, KeyError, TypeError, MessageError) as exc:
            return JSONResponse({"ok": False, "error": f"fault request: {exc} (actions {REQUEST_ACTIONS})"},
                                status_code=400)
        send_request(r)
        return JSONResponse({"ok": True, "request": r.__dict__})

    return Starlette(routes=[Route("/", page), WebSocketRoute("/ws", updates), Route("/fault", fault,
                                                                                     methods=["POST"])])


def _pump(inbox: Inbox, state: FleetState, stop: threading.Event) -> None:
    opener = Opener(None)  # reads tagged and untagged frames; cannot check tags (decisions D3)
    while not stop.is_set():
        item = inbox.get(timeout=0.2)
        if item is None:
            continue
        key, data = item
        try:
            message = opener.open(key, data)
        except EnvelopeError:
            state.malformed()
            continue
        state.feed(key, message, time.monotonic())


def main(cfg: ServerConfig) -> int:
    """Serve the view until interrupted; the exit code."""
    keys = RunKeys(cfg.view.run)
    state = FleetState(cfg.view)
    stop = threading.Event()
    with open_session(connector(cfg.endpoint, cfg.tls)) as session:
        transport = ZenohTransport(session)
        inbox = Inbox(transport, keys.measures(), keys.controls(), keys.plans(), keys.deliveries())
        requests, sealer, where = transport.publisher(keys.fault_requests()), Sealer(cfg.key), keys.fault_requests()
        send = (lambda r: requests.put(sealer.seal(where, encode_fault_request(r)))) if cfg.faults else None
        worker = threading.Thread(target=_pump, args=(inbox, state, stop), daemon=True)
        worker.start()
        log.info("view of run %s on http://%s:%d/%s", cfg.view.run, cfg.host, cfg.port,
                 "" if cfg.faults else f" ({FAULTS_OFF})")
        try:
            uvicorn.run(app(state, send), host=cfg.host, port=cfg.port, log_level="warning")
        finally:
            stop.set()
            worker.join(timeout=2)
            inbox.close()
    return 0
