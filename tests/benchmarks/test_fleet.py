"""The fleets of `dnmpc bench fleet` (benchmarks/fleet.py): the V continued along its wings."""

import numpy as np

from benchmarks.fleet import V, echelon, slope, wings
from supervisor.scenario.files import read_document, validate


def edges(doc: dict) -> set[tuple[int, int]]:
    g = doc["graph"]
    return {(a, b) for a, b in g["undirected"]} | {(b, a) for a, b in g["undirected"]} | \
        {(a, b) for a, b in g.get("directed", [])}


def test_five_on_the_wings_are_the_v():
    v = read_document(V)
    w = wings(v, 5)
    for a, b in zip(v["agents"], w["agents"], strict=True):
        assert np.allclose(a["x0"], b["x0"], atol=1e-3) and np.allclose(a["slot"], b["slot"], atol=1e-3)
    assert edges(w) == edges(v)


def test_an_echelon_is_a_valid_fleet_whose_ranks_keep_the_vs_spacing():
    doc = echelon(50, "cheb:8")
    sc = validate(doc, "echelon50")
    assert len(sc.agents) == 50 and doc["codec"] == "cheb:8"
    slots = np.array([a["slot"] for a in doc["agents"]])
    gaps = np.linalg.norm(slots[:, None] - slots[None], axis=2)[np.triu_indices(50, 1)]
    assert gaps.min() >= 15.0 - 1e-2  # three R_min between any two slots, as in the V
    assert all((k - 2, k) in edges(doc) for k in range(4, 51))  # every wing a chain from the leader's pair


def test_slope_of_a_line_is_its_own():
    rows = [{"agents": n, "ms": 2.0 + 3.5 * n} for n in (3, 5, 10, 20)]
    s = slope(rows, "ms")
    assert abs(s["per_agent_ms"] - 3.5) < 1e-9 and abs(s["intercept_ms"] - 2.0) < 1e-9
    assert s["max_relative_residual"] < 1e-9
