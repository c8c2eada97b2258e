"""The true plants (supervisor/runtime/plant.py): vehicles of one dynamics stepped together give
each vehicle's own step to the bit; separation, collisions and box violations as counted one by one."""

from pathlib import Path

import numpy as np

from supervisor.runtime.plant import Plants
from supervisor.scenario.files import load_fleet
from supervisor.scenario.fleet_config import supervisor_config


def plants_of(scenario: str, tmp_path: Path):
    cfg = supervisor_config(load_fleet(scenario), "memory", "plant", tmp_path, 1, 1.0)
    return cfg, Plants(cfg.plants, cfg.seed, cfg.r_min)


def test_grouped_steps_are_each_vehicles_own_to_the_bit(tmp_path):
    cfg, p = plants_of("scenarios/hetero.toml", tmp_path)  # two AUVs and a unicycle: two groups
    assert sorted(len(g.ids) for g in p._groups) == [1, 2]
    rng = np.random.default_rng(3)
    x = {s.id: np.asarray(s.x0, float) for s in cfg.plants}
    for _ in range(20):
        for s in cfg.plants:
            p.apply(s.id, rng.uniform(s.u_lower, s.u_upper))
        expected = {s.id: s.plant.step(x[s.id], p.u[s.id]) for s in cfg.plants}
        p.step()
        for s in cfg.plants:
            assert np.array_equal(p.x[s.id], expected[s.id])
        x = expected


def test_separation_collisions_and_violations_as_counted_pair_by_pair(tmp_path):
    cfg, p = plants_of("scenarios/v5.toml", tmp_path)
    rng = np.random.default_rng(5)
    sep, collisions, violations = np.inf, 0, 0
    for _ in range(30):
        for s in cfg.plants:
            p.x[s.id] = s.x_lower + (s.x_upper - s.x_lower) * rng.uniform(-0.05, 1.05, s.x0.size)
            p.x[s.id][:2] = rng.uniform(-8.0, 8.0, 2)  # close enough for collisions (R_min 5)
        pos = [s.plant.planar(p.x[s.id]) for s in cfg.plants]
        for a in range(len(pos)):
            for b in range(a + 1, len(pos)):
                d = float(np.linalg.norm(pos[a] - pos[b]))
                sep, collisions = min(sep, d), collisions + (d < cfg.r_min)
        for s in cfg.plants:
            rows = list(s.constrained)
            violations += bool(np.any(p.x[s.id][rows] < s.x_lower[rows] - 1e-6)
                               or np.any(p.x[s.id][rows] > s.x_upper[rows] + 1e-6))
        p.check()
    assert collisions > 0 and 0 < violations < 30 * len(cfg.plants)  # the draws exercise both counts
    assert p.collisions == collisions and p.violations == violations
    assert abs(p.min_sep - sep) <= 1e-12 * sep
