"""Planned trajectories for the codec benchmark: what agents really broadcast.

The plans come from the NMPC closed loop of the solver benchmark (three AUVs
[5.94] on crossing courses with the collision potential active), one plan per
agent and step, in fleet coordinates (n = 6), each a receding-horizon shift
of the previous, so a codec's warm start sees what it would see in a run.
"""

from __future__ import annotations

import numpy as np

from agents.simulate import simulate
from benchmarks.solver import NC, crossing_fleet

SOURCE = "nmpc-closed-loop-auv-crossing"


def auv_plans(count: int, np_: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` (times, states) plans with np_ samples (prediction horizon np_ - 1)."""
    fleet, _ = crossing_fleet(np_ - 1, min(NC, np_ - 1))
    agents = [a for a, _ in fleet]
    steps = -(-count // len(agents))
    res = simulate(agents, steps)
    T = res.T
    plans = [(k * T + T * np.arange(np_), res.plans[i][k]) for i in range(len(agents)) for k in range(steps)]
    return plans[:count]
