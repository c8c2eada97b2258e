"""The shipped router configuration, run: a router-mode Zenoh session with its mutual TLS and access
control, and real client sessions holding certificates of the fleet's participants (made by
deploy/make-certs.sh). Agent i publishes only its own plan/i and control/i; the live view reads the run
and publishes only its fault requests, which only the supervisor reads; nobody else does anything."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from bus.session import Tls, connector, free_endpoint, open_session
from bus.transport import Inbox, ZenohTransport
from supervisor.deploy.router import router_config
from supervisor.scenario.files import load_fleet

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
SETTLE_S = 1.0  # subscriptions and ACL decisions propagate through the router asynchronously
RUN = "dnmpc/acl"


def test_router_lets_each_participant_publish_only_its_own_keys(tmp_path):
    sc = load_fleet("scenarios/triangle.toml")
    # the shipped script makes them; "outsider" is signed by the same CA but no participant of the fleet
    subprocess.run([str(DEPLOY / "make-certs.sh"), str(tmp_path), "router", "supervisor", "agent-1", "agent-2",
                    "agent-3", "view", "outsider"], check=True, capture_output=True, timeout=60)
    endpoint = free_endpoint().replace("tcp/127.0.0.1", "tls/localhost")
    conf = zenoh.Config.from_json5(json.dumps(router_config(sc, certs=str(tmp_path), listen=endpoint)))
    assert json.loads(conf.get_json("access_control"))["default_permission"] == "deny"

    def client(name):
        return open_session(connector(endpoint, Tls.from_dir(str(tmp_path), name)))

    with zenoh.open(conf), client("supervisor") as sup, client("agent-1") as a1, client("agent-2") as a2, \
            client("agent-3") as a3, client("view") as view, client("outsider") as outsider:
        at_supervisor = Inbox(ZenohTransport(sup), f"{RUN}/plan/*", f"{RUN}/control/*", f"{RUN}/request/fault")
        at_view = Inbox(ZenohTransport(view), f"{RUN}/measure/*", f"{RUN}/control/*", f"{RUN}/plan/*",
                        f"{RUN}/deliver/*")
        spy_requests = Inbox(ZenohTransport(a1), f"{RUN}/request/fault")
        own_3 = Inbox(ZenohTransport(a3), f"{RUN}/measure/3", f"{RUN}/deliver/3", f"{RUN}/clock")
        spy_3 = Inbox(ZenohTransport(a3), f"{RUN}/plan/1", f"{RUN}/control/2", f"{RUN}/deliver/1", f"{RUN}/plan/*")
        supervisor_seen = []  # agent 3 tells a supervisor gone from a silent one by its liveliness token
        watch = ZenohTransport(a3).watch_alive(f"{RUN}/alive/supervisor/0", lambda _, up: supervisor_seen.append(up))
        time.sleep(SETTLE_S)
        token = ZenohTransport(sup).token(f"{RUN}/alive/supervisor/0")
        for key in ["plan/1", "control/1", "measure/3", "deliver/3", "plan/2", "control/2"]:
            a2.put(f"{RUN}/{key}", b"agent 2")
        for key in ["plan/1", "control/1", "measure/3", "request/fault"]:
            outsider.put(f"{RUN}/{key}", b"outsider")
        a2.put(f"{RUN}/request/fault", b"agent 2")
        for key in ["request/fault", "plan/1", "control/1", "measure/3", "deliver/3", "clock"]:
            view.put(f"{RUN}/{key}", b"view")
        a1.put(f"{RUN}/plan/1", b"agent 1")
        sup.put(f"{RUN}/measure/3", b"supervisor")
        sup.put(f"{RUN}/deliver/1", b"supervisor")
        time.sleep(SETTLE_S)
        got = sorted(at_supervisor.drain())
        assert got == [(f"{RUN}/control/2", b"agent 2"), (f"{RUN}/plan/1", b"agent 1"), (f"{RUN}/plan/2", b"agent 2"),
                       (f"{RUN}/request/fault", b"view")]
        # the view reads the run (its own puts reach its own subscriptions inside its session, not the router)
        seen = sorted(m for m in at_view.drain() if m[1] != b"view")
        assert seen == [(f"{RUN}/control/2", b"agent 2"), (f"{RUN}/deliver/1", b"supervisor"),
                        (f"{RUN}/measure/3", b"supervisor"), (f"{RUN}/plan/1", b"agent 1"),
                        (f"{RUN}/plan/2", b"agent 2")]
        assert spy_requests.drain() == []
        # agent 3 reads its own measurement (not the view's), and neither raw plans, controls nor agent 1's deliveries
        assert own_3.drain() == [(f"{RUN}/measure/3", b"supervisor")]
        assert spy_3.drain() == []
        token.undeclare()
        time.sleep(SETTLE_S)
        assert supervisor_seen == [True, False]
        watch.undeclare()
