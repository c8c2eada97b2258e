"""Test trajectories for the codec benchmark: AUV [5.94] plans under random smooth inputs.

Cruise speeds of 1-3 units/s, random heading, thrust trimmed for the speed
plus smooth (low-frequency sinusoidal) common and differential perturbations
so that the vehicles turn and accelerate as a planner would make them.
"""

from __future__ import annotations

import numpy as np

from agents.models import build_model

SOURCE = "auv-random-smooth-inputs"


def auv_plans(count: int, np_: int, seed: int = 0, T: float = 0.1,
              per_run: int = 20) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` (times, states) plans, states of shape (np_, 6).

    Plans come in runs of ``per_run`` consecutive windows of one rollout,
    shifted by one sample as a receding horizon shifts them, so a codec's warm
    start sees what it would see in a closed loop.
    """
    rng = np.random.default_rng(seed)
    model = build_model("auv", T)
    mu1 = model.params["mu1"]
    plans: list[tuple[np.ndarray, np.ndarray]] = []
    while len(plans) < count:
        speed = rng.uniform(1.0, 3.0)
        heading = rng.uniform(-np.pi, np.pi)
        x0 = np.array([*rng.uniform(-50, 50, 2), heading,
                       speed * np.cos(heading), speed * np.sin(heading), 0.0])
        t = np.arange(np_ + per_run) * T
        trim = mu1 * speed / 2.0
        common = sum(rng.normal(0, 0.3 * trim) * np.sin(2 * np.pi * rng.uniform(0.05, 0.5) * t
                                                          + rng.uniform(0, 2 * np.pi)) for _ in range(3))
        diff = sum(rng.normal(0, 2e-3) * np.sin(2 * np.pi * rng.uniform(0.05, 0.5) * t
                                                + rng.uniform(0, 2 * np.pi)) for _ in range(3))
        us = np.clip(np.column_stack([trim + common + diff, trim + common - diff]), 0.0, 6.0)
        xs = model.rollout(x0, us[:-1])
        t = t + rng.uniform(0, 100)
        plans.extend((t[k : k + np_], xs[k : k + np_]) for k in range(per_run))
    return plans[:count]
