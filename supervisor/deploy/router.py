"""The zenohd router's configuration for a scenario's fleet: mutual TLS and access control, deny by
default (decisions D3, D38)."""

from __future__ import annotations

import json

from supervisor.deploy.commands import PORT
from supervisor.scenario.schema import FleetScenario

CERTS_DIR = "/etc/zenoh/certs"
VIEW = "view"  # the live view's certificate's common name
ACL_HEADER = """// zenohd with mutual TLS and access control: every participant presents a certificate whose
// common name says who it is (supervisor, agent-<id>, view), signed by ca.pem; mount them at {certs}.
// Agent i may publish only its own plan/i, control/i and liveliness token, and read only its own
// measure/i, deliver/i, the clock and the supervisor's token; only the supervisor publishes
// measurements, deliveries and beacons. The live view reads the run (measurements, controls, plans,
// deliveries) and publishes only its fault requests (request/fault), which only the supervisor reads.
// Publishers are told of the subscriptions they serve (a client sends only to subscribers it knows
// of). Nobody else may do anything. Key expressions: bus/keys.py.
"""


def _rule(rule_id: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict:
    return {"id": rule_id, "messages": messages, "flows": [flow], "permission": "allow",
            "key_exprs": [f"dnmpc/*/{k}" for k in key_exprs]}


def _policy(subject: str, rules: list[dict]) -> tuple[dict, dict]:
    """The subject of the certificate named ``subject`` and its policy of ``rules``."""
    return ({"id": subject, "cert_common_names": [subject]},
            {"id": subject, "rules": [r["id"] for r in rules], "subjects": [subject]})


def _supervisor() -> list[dict]:
    sub, put, token = ["declare_subscriber"], ["put"], ["liveliness_token"]
    from_agents = ["plan/*", "control/*", "alive/**"]
    return [_rule("supervisor-subscribes", [*sub, "declare_liveliness_subscriber", "liveliness_query"],
                  "ingress", from_agents),
            _rule("supervisor-receives", put + token, "egress", from_agents),
            _rule("supervisor-awaits-requests", sub, "ingress", ["request/fault"]),  # the view's
            _rule("supervisor-hears-requests", put, "egress", ["request/fault"]),
            _rule("supervisor-publishes", put + token, "ingress",
                  ["measure/*", "deliver/*", "clock", "alive/supervisor/*"]),
            # a client's publisher sends only to subscribers it has been told of (write-side filtering)
            _rule("supervisor-learns", sub, "egress", ["measure/*", "deliver/*", "clock"])]


def _agent(i: int) -> list[dict]:
    sub, put, token = ["declare_subscriber"], ["put"], ["liveliness_token"]
    return [_rule(f"agent-{i}-subscribes", sub, "ingress", [f"measure/{i}", f"deliver/{i}", "clock"]),
            _rule(f"agent-{i}-receives", put, "egress", [f"measure/{i}", f"deliver/{i}", "clock"]),
            _rule(f"agent-{i}-publishes", put, "ingress", [f"plan/{i}", f"control/{i}"]),
            _rule(f"agent-{i}-learns", sub, "egress", ["plan/*", "control/*"]),  # the supervisor's, the view's
            _rule(f"agent-{i}-alive", token, "ingress", [f"alive/agent/{i}"]),
            # it tells a supervisor gone from one silent by its token (agents/process.py)
            _rule(f"agent-{i}-watches", ["declare_liveliness_subscriber", "liveliness_query"], "ingress",
                  ["alive/supervisor/*"]),
            _rule(f"agent-{i}-sees", token, "egress", ["alive/supervisor/*"])]


def _view() -> list[dict]:
    """The live view (supervisor/view/): it watches what the page draws and asks for faults."""
    watched = ["measure/*", "control/*", "plan/*", "deliver/*"]
    return [_rule("view-subscribes", ["declare_subscriber"], "ingress", watched),
            _rule("view-receives", ["put"], "egress", watched),
            _rule("view-requests", ["put"], "ingress", ["request/fault"]),
            _rule("view-learns", ["declare_subscriber"], "egress", ["request/fault"])]  # the supervisor's


def router_config(sc: FleetScenario, certs: str = CERTS_DIR, listen: str = f"tls/0.0.0.0:{PORT}") -> dict:
    """zenohd's configuration for the scenario's fleet: TLS with client certificates, deny by default."""
    rules, subjects, policies = [], [], []
    for name, mine in [("supervisor", _supervisor()), *((f"agent-{a.id}", _agent(a.id)) for a in sc.agents),
                       (VIEW, _view())]:
        subject, policy = _policy(name, mine)
        rules += mine
        subjects.append(subject)
        policies.append(policy)
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "delay": 0},
        "transport": {"link": {"tls": {"root_ca_certificate": f"{certs}/ca.pem",
                                       "listen_certificate": f"{certs}/router.pem",
                                       "listen_private_key": f"{certs}/router-key.pem", "enable_mtls": True}}},
        "access_control": {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
                           "policies": policies},
    }


def router_file(sc: FleetScenario) -> str:
    return ACL_HEADER.format(certs=CERTS_DIR) + json.dumps(router_config(sc), indent=1) + "\n"
