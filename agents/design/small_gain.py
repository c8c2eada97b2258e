"""Small-gain certificates of the team (Section 10) and graph checks (Section 11).

Lyapunov gain from neighbour j to agent i, quadratic cost, no collision
avoidance [5.91]:

    gamma_ij(s) = 1/(k_i + 1) * (L_gw^(Np-1) - 1)/(L_gw - 1) * L_qw L_gw * (s / lambda_min(Q^j))^(1/2)

(the gain with collision avoidance [5.93] needs bounds of the potential that
no run knows; the margins are judged with [5.91], decisions D16). The team
is ISpS when V^i_t > max_j gamma_ij(V^j_t) for every agent [5.62],
[5.80] and the graph has a spanning tree (Theorem 5.5.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.design.tightening import geometric


@dataclass(frozen=True)
class GainConstants:
    """Constants of agent i for the gains; ``L_qw`` from [5.90]: lambda_max(S) L_fw^2 |w|max."""

    k: float
    L_gw: float
    L_qw: float
    Np: int


def gain(c: GainConstants, s, lambda_min_Qj: float) -> np.ndarray:
    """gamma_ij(s) [5.91]; the quotient is the geometric sum, finite at L_gw = 1."""
    s = np.asarray(s, dtype=float)
    return 1.0 / (c.k + 1) * geometric(c.L_gw, c.Np - 1) * c.L_qw * c.L_gw * np.sqrt(s / lambda_min_Qj)


def margins(V: np.ndarray, neighbours: dict[int, list[int]], gains: dict[tuple[int, int], callable]) -> np.ndarray:
    """V^i_t - max_j gamma_ij(V^j_t) for each agent i (rows: time, columns: agents) [5.62].

    ``V``: optimal costs, shape (T, N). ``gains[(i, j)]``: s -> gamma_ij(s).
    An agent without neighbours has margin V^i (nothing to dominate).
    """
    V = np.asarray(V, dtype=float)
    out = V.copy()
    for i, js in neighbours.items():
        if js:
            out[:, i] = V[:, i] - np.max([gains[(i, j)](V[:, j]) for j in js], axis=0)
    return out


def reachable(adjacency: np.ndarray, root: int) -> np.ndarray:
    """Agents reachable from ``root`` along information flow (gamma_ij > 0: i receives from j)."""
    A = np.asarray(adjacency) > 0
    seen = np.zeros(len(A), dtype=bool)
    stack = [root]
    seen[root] = True
    while stack:
        j = stack.pop()
        for i in np.nonzero(A[:, j])[0]:  # i receives from j
            if not seen[i]:
                seen[i] = True
                stack.append(i)
    return seen


def has_spanning_tree(adjacency: np.ndarray, root: int | None = None) -> bool:
    """A directed spanning tree exists (rooted at ``root``, or at any agent)."""
    roots = range(len(adjacency)) if root is None else [root]
    return any(reachable(adjacency, r).all() for r in roots)


def strongly_connected(adjacency: np.ndarray) -> bool:
    A = np.asarray(adjacency)
    return bool(reachable(A, 0).all() and reachable(A.T, 0).all())

