"""An OcpProblem transcribed into one CasADi NLP by single shooting.

The decisions are u_0..u_{Nc-1} only; states are rolled out with the nominal
model, and u_l = sat(u_ref + K (z_l - g_l)) for l >= Nc [3.14]. The
multiplicative potential J (1 + Phi) [5.27] couples all stages, so the NLP is
dense anyway and single shooting keeps it smallest (m Nc variables) for the
dense SQP of agents/ocp/sqp.py.

Tightened state boxes [5.42] enter through the constraint bounds (lbg/ubg),
which change at every call, so the tightening radii change nothing that is
compiled. Inputs stay hard (decision bounds); the state boxes and the
terminal set are soft: one slack s >= 0 per constrained row and step relaxes
it, and the cost pays the exact L1 penalty mu sum(s) (docs/decisions.md
D29; a slack shared by the horizon let the plan spend a violation the
terminal law's tail forced anyway at every step, the first included).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from agents.ocp.collision_potential import separation_penalty, smooth_potential, speed_excess
from agents.ocp.problem import SPEED_WEIGHT, OcpProblem, PotentialMode


@dataclass(frozen=True)
class Nlp:
    w: ca.SX  # decisions: vec(U), then the slacks
    p: ca.SX  # parameters, in the order OcpSolver.pack writes them
    cost: ca.SX
    g: ca.SX  # softened rows: upper rows (boxes, terminal set), then lower rows (boxes)
    terminal_law: ca.Function  # (z, g, u_ref) -> u [3.14]
    trajectory: ca.Function  # (w, p) -> states, outputs, inputs, J, phi, cost, g, hard rows h
    rows: list[int]  # constrained state rows
    n_box: int
    n_terminal: int
    n_slack: int
    lbx: np.ndarray
    ubx: np.ndarray


@dataclass(frozen=True)
class _Symbols:
    U: ca.SX
    x0: ca.SX
    goal: ca.SX
    u_ref: ca.SX
    plans: list[ca.SX]
    active: ca.SX
    align: ca.SX
    rho: ca.SX  # rho_x,k + rho_w,k of [5.24]
    slack: ca.SX

    def parameters(self) -> ca.SX:
        return ca.vertcat(self.x0, ca.vec(self.goal), self.u_ref, *[ca.vec(z) for z in self.plans], self.active,
                          ca.vec(self.align), self.rho)


def transcribe(pb: OcpProblem) -> Nlp:
    mdl = pb.model
    Np, Nc = pb.Np, pb.Nc
    rows = list(pb.constrained_states)
    n_terminal = (Np + 1 - Nc) if pb.terminal_level is not None else 0
    n_box = Np * len(rows)
    nz, M = mdl.nz, pb.n_neighbours
    sym = _Symbols(U=ca.SX.sym("U", mdl.m, Nc), x0=ca.SX.sym("x0", mdl.n), goal=ca.SX.sym("goal", nz, Np + 1),
                   u_ref=ca.SX.sym("u_ref", mdl.m), plans=[ca.SX.sym(f"z{j}", nz, Np + 1) for j in range(M)],
                   active=ca.SX.sym("active", M), align=ca.SX.sym("align", nz, M), rho=ca.SX.sym("rho", Np + 1),
                   # one slack per hard row: the boxes step by step, then the terminal set
                   slack=ca.SX.sym("slack", n_box + n_terminal))
    law = terminal_law(pb)
    xs, zs, us, J = _rollout(pb, sym, law)
    phi, separation = _potential(pb, sym, zs)
    if pb.collision is None:
        cost = J
    elif pb.collision.mode is PotentialMode.multiplicative:
        cost = J * (1 + phi) + pb.potential_scale * phi  # [5.27] with the cost floor J0 (decisions D6)
    else:
        cost = J + pb.potential_scale * phi  # [5.95]
    if pb.collision is not None:  # the pairwise separation beside the potential (decisions D49)
        cost = cost + pb.collision.separation_weight * separation
    if pb.collision is not None and pb.collision.speed_limit is not None:  # (decisions D80)
        cost = cost + SPEED_WEIGHT * speed_excess(ca.horzcat(*zs).T[:, [3, 4]], pb.collision.speed_limit)
    cost = cost + pb.slack_penalty * ca.sum1(sym.slack)  # exact L1 penalty of the soft constraints
    h = _hard_rows(pb, xs, zs, sym.goal)
    # Each hard row softened by its slack: x - s <= hi and x + s >= lo for the boxes, e' Qf e - s <= a.
    g = ca.vertcat(h - sym.slack, h[:n_box] + sym.slack[:n_box])
    w, p = ca.vertcat(ca.vec(sym.U), sym.slack), sym.parameters()
    trajectory = ca.Function("trajectory", [w, p], [ca.horzcat(*xs).T, ca.horzcat(*zs).T, ca.horzcat(*us).T, J,
                                                    phi, cost, g, h])
    n_slack = n_box + n_terminal
    return Nlp(w=w, p=p, cost=cost, g=g, terminal_law=law, trajectory=trajectory, rows=rows, n_box=n_box,
               n_terminal=n_terminal, n_slack=n_slack,
               lbx=np.concatenate([np.tile(mdl.u_lower, Nc), np.zeros(n_slack)]),
               ubx=np.concatenate([np.tile(mdl.u_upper, Nc), np.full(n_slack, np.inf)]))


def terminal_law(pb: OcpProblem) -> ca.Function:
    """u = sat(u_ref + K (z - g)) [3.14], the thrust difference first limited to what keeps the turn
    rate in its box (the model's tail_limit, decisions D81); the controller's fallback uses it too."""
    mdl = pb.model
    z, g, u_ref = ca.SX.sym("z", mdl.nz), ca.SX.sym("g", mdl.nz), ca.SX.sym("u_ref", mdl.m)
    e = z - g
    if pb.heading_frame:  # fleet coordinates (x, y, theta, xdot, ydot, thetadot): rotate by -theta_g
        c, s = ca.cos(g[2]), ca.sin(g[2])
        e = ca.vertcat(c * e[0] + s * e[1], -s * e[0] + c * e[1], e[2],
                       c * e[3] + s * e[4], -s * e[3] + c * e[4], e[5:])
    u = u_ref + ca.DM(pb.K) @ e
    if mdl.tail_limit is not None:  # the constrained rows kept in their boxes by the tail (decisions D81)
        u = mdl.tail_limit(z, u)
    u = ca.fmin(ca.fmax(u, ca.DM(mdl.u_lower)), ca.DM(mdl.u_upper))
    return ca.Function("terminal_law", [z, g, u_ref], [u])


def _rollout(pb: OcpProblem, sym: _Symbols, law: ca.Function):
    """States, outputs and inputs of the nominal prediction, and J = |r|^2 with r the stacked
    weighted residuals of [5.95]."""
    mdl = pb.model
    LQ, LR, LQf = (ca.DM(_sqrtm(a)) for a in (pb.Q, pb.R, pb.Qf))
    LS = [ca.DM(_sqrtm(s)) for s in pb.S]
    x = sym.x0
    xs, zs, us, res = [x], [], [], []
    for k in range(pb.Np):
        if k < pb.Nc:
            u = sym.U[:, k]
        else:  # terminal law about the goal [3.14], saturated to U
            u = law(mdl.output(x, us[-1]), sym.goal[:, k], sym.u_ref)
        z = mdl.output(x, u)
        res += [LQ @ (z - sym.goal[:, k]), LR @ u]
        for j in range(pb.n_neighbours):
            res.append(ca.sqrt(sym.active[j]) * (LS[j] @ (z - sym.plans[j][:, k] + sym.align[:, j])))
        zs.append(z)
        us.append(u)
        x = mdl.f(x, u)
        xs.append(x)
    z_end = mdl.output(x, us[-1])
    zs.append(z_end)
    res.append(LQf @ (z_end - sym.goal[:, pb.Np]))
    return xs, zs, us, ca.sumsqr(ca.vertcat(*res))


def _potential(pb: OcpProblem, sym: _Symbols, zs: list) -> tuple[ca.SX, ca.SX]:
    """The smooth potential Phi [5.26] and the separation penalty (D49) over the active neighbours."""
    phi = separation = 0
    if pb.collision is not None and pb.n_neighbours:
        pos = list(pb.model.position)
        Z = ca.horzcat(*zs).T
        for j in range(pb.n_neighbours):
            mine, theirs = Z[:, pos], sym.plans[j].T[:, pos]
            phi += sym.active[j] * smooth_potential(mine, theirs, sym.rho, pb.collision)
            separation += sym.active[j] * separation_penalty(mine, theirs, sym.rho, pb.collision)
    return phi, separation


def _hard_rows(pb: OcpProblem, xs: list, zs: list, goal: ca.SX) -> ca.SX:
    """Hard rows h(U), kept for the residual of a plan: the tightened state boxes X~_l [5.42] step
    by step, then the terminal set x~_l in X_f, k = Nc..Np [5.16]."""
    rows = list(pb.constrained_states)
    hard = [xs[k][rows] for k in range(1, pb.Np + 1)] if rows else []
    if pb.terminal_level is not None:
        for k in range(pb.Nc, pb.Np + 1):
            e = zs[k] - goal[:, k]
            hard.append(e.T @ ca.DM(pb.Qf) @ e)
    return ca.vertcat(*hard) if hard else ca.SX(0, 1)


def _sqrtm(a: np.ndarray) -> np.ndarray:
    """Symmetric square root of a positive semidefinite matrix."""
    vals, vecs = np.linalg.eigh(a)
    return vecs @ np.diag(np.sqrt(np.maximum(vals, 0.0))) @ vecs.T
