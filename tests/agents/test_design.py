"""Offline design (Alg. 2-6) against closed forms and residual oracles; small-gain and graph checks."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from agents.design.admissible_set import Polytope, vertex_systems
from agents.design.controllable_set import feasibility_lhs
from agents.design.small_gain import GainConstants, gain, has_spanning_tree, margins, strongly_connected
from agents.design.tightening import NeighbourBound, rho_multi, rho_single, tighten_box
from supervisor import cli
from supervisor.scenario.files import load_any, load_scenario
from supervisor.scenario.resolve import design_inputs
from supervisor.scenario.schema import ScenarioError
from tests.helpers import scenario_variant

OSCILLATOR = pytest.mark.xdist_group("oscillator")  # one worker computes oscillator_design once
# The tests that solve LMIs import agents.design.pipeline and terminal_lmi themselves: cvxpy costs
# 1.3 s of CPU, paid at every collection (three in `make test`) if imported here.

SCENARIO = "scenarios/oscillator.toml"
# IPOPT (Algorithm 5's inner solver) relaxes every bound by bound_relax_factor = 1e-8, relative.
IPOPT_BOUND_TOL = 1e-7


def closed_rho_x(k, L_fx, L_fw, L_gw, xi_x, xi_w, e_x, e_w):
    """[3.20] as printed (valid for L_fx != 1, L_gw != 1, L_fx != L_gw)."""
    q = (L_fx**k - L_gw**k) / (L_fx - L_gw)
    p = (L_fx**k - 1) / (L_fx - 1)
    return L_fx**k * xi_x + e_x * p + xi_w * L_fw * q + e_w * L_fw / (L_gw - 1) * (q - p)


def test_bounds_equal_closed_forms():
    args = dict(L_fx=1.3, L_fw=0.7, L_gw=0.4, xi_x=1e-2, xi_w=2e-2, e_x=3e-3, e_w=4e-3)
    rx, rw = rho_single(12, **args)
    for k in range(13):
        assert rx[k] == pytest.approx(closed_rho_x(k, **args), rel=1e-12)
        assert rw[k] == pytest.approx(args["L_gw"] ** k * 2e-2 + 4e-3 * (0.4**k - 1) / (0.4 - 1), rel=1e-12)


def test_bounds_at_unit_lipschitz_are_sums():
    """L_fx = L_gw = 1: every quotient of [3.20] is 0/0; the recursion gives the sums."""
    rx, rw = rho_single(6, L_fx=1.0, L_fw=0.5, L_gw=1.0, xi_x=0.1, xi_w=0.2, e_x=0.01, e_w=0.02)
    k = np.arange(7)
    np.testing.assert_allclose(rw, 0.2 + 0.02 * k)
    # rho_x,k = xi_x + k e_x + L_fw sum_{k<k} rho_w,k
    np.testing.assert_allclose(rx, 0.1 + 0.01 * k + 0.5 * np.array([np.sum(rw[:k]) for k in k]))


def test_multi_agent_bounds_and_delay_tail():
    """[5.30]-[5.33]: before Np - Delta the neighbour's error plus xi_N, after it the g~ tail."""
    Np, d = 10, 3
    rx, rw, per = rho_multi(Np, 1.1, 1e-3, 1e-4, [NeighbourBound(1.2, 2e-3, 2e-4, d)], L_gw=1.05, e_w=1e-3, xi_N=5e-3)
    own = lambda L, xi, e, k: L**k * xi + e * (L**k - 1) / (L - 1)  # noqa: E731
    for k in range(Np + 1):
        assert rx[k] == pytest.approx(own(1.1, 1e-3, 1e-4, k), rel=1e-12)
    rho_bar = own(1.2, 2e-3, 2e-4, Np - d) + 5e-3
    for k in range(Np + 1):
        if k < Np - d:
            expected = own(1.2, 2e-3, 2e-4, k) + 5e-3
        else:
            m = k - (Np - d)
            expected = 1.05**m * rho_bar + 1e-3 * (1.05**m - 1) / (1.05 - 1)
        assert per[0][k] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(rw, per[0])


def test_tightened_sets_shrink_monotonically():
    rx, _ = rho_single(12, 1.19, 1.0, 1e-3, 1e-5, 1e-5, 6e-4, 7e-8)
    lo, hi = tighten_box(np.array([-0.4, -0.49]), np.array([0.225, 0.175]), rx)
    assert np.all(np.diff(lo, axis=0) > 0) and np.all(np.diff(hi, axis=0) < 0)
    with pytest.raises(ValueError, match="X~_2 is empty in state 0"):
        tighten_box(np.array([-1.0]), np.array([1.0]), np.array([0.0, 0.5, 1.5]))


@pytest.fixture(scope="module")
def oscillator_design():
    from agents.design.pipeline import design

    inp = design_inputs(load_scenario(SCENARIO))
    return inp, design(inp)


@OSCILLATOR
def test_terminal_lmis_rechecked_and_k_stabilises_every_vertex(oscillator_design):
    from agents.design.terminal_lmi import LMI_TOL, accepted, terminal_lmi

    inp, d = oscillator_design
    t = d.terminal
    assert accepted(t.optimised) and t.optimised.min_lmi_eigenvalue >= -LMI_TOL
    for A, B in t.vertices:
        assert np.max(np.abs(np.linalg.eigvals(A + B @ t.optimised.K))) < 1.0
    # The thesis's M is infeasible with its exact vertex systems (METHOD.md 13): the design shrank it.
    full = terminal_lmi(vertex_systems(inp.model, Polytope(-inp.M_x_max, inp.M_x_max, -inp.M_u_max, inp.M_u_max)),
                        inp.Q - inp.S_tilde_factor * inp.S, inp.R,
                        Polytope(-inp.M_x_max, inp.M_x_max, -inp.M_u_max, inp.M_u_max))
    assert not accepted(full) and t.scale < 1.0
    # The optimised region is not smaller than what the warm start certifies alone.
    assert t.optimised.volume >= t.cold.volume
    # X_f lies inside M: every row c x + d K x <= 1 over the ellipsoid (support function).
    C, D = t.M.rows()
    W = np.linalg.inv(t.optimised.Qf) * t.optimised.a
    for c, dd in zip(C, D, strict=True):
        g = c + dd @ t.optimised.K
        assert np.sqrt(g @ W @ g) <= 1 + 1e-6


@OSCILLATOR
def test_dare_residuals_vanish(oscillator_design):
    inp, d = oscillator_design
    Qt = inp.Q - inp.S_tilde_factor * inp.S
    for (A, B), P in zip(d.terminal.vertices, d.terminal.warm.vertex_P, strict=True):
        res = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.solve(inp.R + B.T @ P @ B, B.T @ P @ A) + Qt
        assert np.max(np.abs(res)) <= 1e-9 * np.max(np.abs(P))


@OSCILLATOR
def test_controllable_points_map_onto_terminal_boundary(oscillator_design):
    inp, d = oscillator_design
    c1 = d.c1
    Qf, a = d.terminal.optimised.Qf, inp.terminal_level
    assert c1.missing == 0
    for xc, u, w, xf in zip(c1.preimages, c1.inputs, c1.disturbances, c1.targets, strict=True):
        assert xf @ Qf @ xf == pytest.approx(a, rel=1e-9)  # on the boundary of X_f
        np.testing.assert_allclose(inp.model.step(xc, u) + w, xf, atol=1e-8)  # one step onto it
        assert xc @ Qf @ xc >= a - 1e-9  # from outside X_f
        assert np.all(np.abs(u) <= inp.model.u_upper * (1 + IPOPT_BOUND_TOL))
    assert d.report["feasibility"]["holds"]
    assert c1.d_bar == pytest.approx(np.min(np.linalg.norm(c1.preimages - c1.targets, axis=1)))


def test_feasibility_lhs_has_no_division_by_zero():
    # L_fx = L_gw: the quotient of [3.36] becomes (Nc - 1) L^(Nc - 2).
    lhs = feasibility_lhs(5, 1.2, 0.5, 1.2, 1e-3, 2e-3, 3e-3, 4e-3)
    expected = 1.2**4 * (2.2e-3 + 0.5 * 2e-3 + 3e-3) + 0.5 * 4 * 1.2**3 * (2.2 * 2e-3 + 4e-3)
    assert lhs == pytest.approx(expected, rel=1e-12)


def test_small_gain_closed_form_and_margins():
    c = GainConstants(k=1.0, L_gw=1.0, L_qw=2.0, Np=5)
    # L_gw = 1: (L^(Np-1) - 1)/(L - 1) is Np - 1 = 4; gamma(s) = 1/2 * 4 * 2 * 1 * sqrt(s / 4)
    assert gain(c, 16.0, 4.0) == pytest.approx(0.5 * 4 * 2 * 2.0)
    V = np.array([[10.0, 1.0], [10.0, 100.0]])
    m = margins(V, {0: [1], 1: []}, {(0, 1): lambda s: np.sqrt(s)})
    np.testing.assert_allclose(m[:, 0], [9.0, 0.0])
    np.testing.assert_allclose(m[:, 1], V[:, 1])


def test_graph_checks_on_the_thesis_graphs():
    tri = np.ones((3, 3)) - np.eye(3)
    assert strongly_connected(tri) and has_spanning_tree(tri, 0)
    # Example 5.6.2 (0-based): 0, 1, 2 fully connected; 1 -> 3 and 2 -> 4 one-way; 3 <-> 4.
    v5 = np.zeros((5, 5))
    v5[:3, :3] = tri
    v5[3, 1] = v5[4, 2] = v5[3, 4] = v5[4, 3] = 1  # row i receives from column j
    assert has_spanning_tree(v5, 0) and not strongly_connected(v5)
    assert not has_spanning_tree(v5, 3)  # 3 reaches only 4


def design_json(capsys, *args: str) -> dict:
    """`dnmpc design ... --json` in this process (the CLI's own entry point): its one JSON object
    (a fleet design solves no QP: nothing but the JSON reaches stdout)."""
    code = cli.main(["design", *args, "--json"])
    r = capsys.readouterr()
    assert code == 0, r.err
    return json.loads(r.out)  # the whole stdout is one JSON document


@pytest.mark.long
def test_design_cli_json(tmp_path):
    # its own process: what C++ code (IPOPT, CasADi plugins) writes to file descriptor 1 must not reach stdout either
    r = subprocess.run([sys.executable, "-m", "supervisor.cli", "design", SCENARIO, "--json", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("lipschitz", "bounds", "rho_x", "rho_w", "tightened", "warm_start", "terminal", "controllable",
                "feasibility", "x_mpc", "timings_s", "online"):
        assert key in out
    assert out["feasibility"]["holds"] is True
    assert out["online"]["steps"] == 1000 and out["online"]["violations"] == 0
    # recursive feasibility [3.36] holds in this design: the soft constraints never needed their slack
    assert out["online"]["slack_max"] == 0.0 and out["online"]["slack_steps"] == 0
    assert out["online"]["in_terminal_set_at_end"]
    assert len(out["rho_x"]) == 13 and out["x_mpc"]["n_sets"] == 6
    assert all((tmp_path / name).stat().st_size > 1000
               for name in ("tightening.png", "terminal_set.png", "x_mpc.png", "online.png"))


def test_bad_scenario_field_is_one_line(tmp_path, capsys):
    bad = scenario_variant(tmp_path, SCENARIO, "Nc = 5", "Nc = 50", "bad.toml")
    with pytest.raises(ScenarioError, match=r"agent\.Nc: Value error, must not exceed Np = 12"):
        load_scenario(bad)
    code = cli.main(["design", str(bad), "--json"])
    r = capsys.readouterr()
    assert code == 1 and r.out == ""
    assert [ln for ln in r.err.splitlines() if ln.startswith("dnmpc:")] == [
        f"dnmpc: error: {bad}: agent.Nc: Value error, must not exceed Np = 12 (got 50)"]


@pytest.mark.parametrize("scenario,strong", [("scenarios/triangle.toml", True), ("scenarios/v5.toml", False)])
def test_fleet_design_carries_compression_and_delay(scenario, strong, tmp_path, capsys):
    out = design_json(capsys, scenario, "--out", str(tmp_path))
    sc = load_any(scenario)
    assert out["graph"]["spanning_tree_from_leader"] is True
    assert out["graph"]["strongly_connected"] is strong
    assert out["delta_bar_s"] == pytest.approx(sc.r_min / sc.network.v_max)  # [5.23]
    Np, T, xi_N = sc.defaults.Np, sc.defaults.T, sc.uncertainty.xi_N
    delta = int(np.ceil(out["delta_bar_s"] / T - 1e-9))
    for agent in out["agents"]:
        L_gw = agent["lipschitz"]["L_gw"]
        assert L_gw == pytest.approx((T + np.sqrt(T**2 + 4)) / 2)  # |[[1, T], [0, 1]]|_2
        assert agent["delay"]["tail_from_step"] == Np - delta
        for r in agent["rho_w_per_neighbour"].values():  # no own error here: xi_N, then the g~ tail
            expected = [xi_N if k < Np - delta else L_gw ** (k - (Np - delta)) * xi_N for k in range(Np + 1)]
            np.testing.assert_allclose(r, expected, rtol=1e-12)
        assert len(agent["neighbours"]) == 2
    assert (tmp_path / "fleet_tightening.png").stat().st_size > 1000
