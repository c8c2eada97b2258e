"""Link fate models against closed forms: thresholds, random and burst loss, down intervals, partitions."""

from __future__ import annotations

import numpy as np
import pytest

from supervisor.runtime.network.link_model import Burst, Fate, LinkModel
from supervisor.scenario.files import load_any
from supervisor.scenario.fleet_config import supervisor_config
from supervisor.scenario.schema import ScenarioError
from tests.helpers import scenario_variant

N = 200_000  # packets per statistic: the binomial standard error of a rate near 0.2 is 1e-3


def fates(link: LinkModel, n: int = N, t: float = 0.0, seed: int = 0) -> list[Fate]:
    rng = np.random.default_rng(seed)
    state: dict = {}
    return [link.sample(rng, t, state)[0] for _ in range(n)]


def test_uniform_delays_beyond_threshold_are_lost_in_proportion():
    link = LinkModel("uniform", 0.0, 1.0, threshold=0.25)
    f = fates(link)
    assert f.count(Fate.lost_threshold) / N == pytest.approx(0.75, abs=5e-3)


def test_gilbert_elliott_stationary_loss_and_burst_length():
    """Stationary P(bad) = p_gb / (p_gb + p_bg); bursts last 1 / p_bg packets on average."""
    b = Burst(p_gb=0.05, p_bg=0.2, loss_good=0.0, loss_bad=1.0)
    f = fates(LinkModel("constant", 0.1, 0.1, threshold=1.0, burst=b))
    lost = np.array([x is Fate.lost_random for x in f])
    assert lost.mean() == pytest.approx(0.05 / 0.25, abs=5e-3)
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]]))))[::2]
    assert runs.mean() == pytest.approx(1 / 0.2, rel=0.05)


def test_down_intervals_lose_everything_inside_only():
    link = LinkModel("constant", 0.1, 0.1, threshold=1.0, down=((2.0, 3.0),))
    rng = np.random.default_rng(0)
    assert link.sample(rng, 2.5)[0] is Fate.lost_link
    assert link.sample(rng, 3.0)[0] is Fate.delivered and link.sample(rng, 1.99)[0] is Fate.delivered


def test_partitions_take_down_links_between_groups(tmp_path):
    f = scenario_variant(tmp_path, "scenarios/v5.toml", "[uncertainty]", """[[network.partitions]]
start = 10.0
end = 20.0
groups = [[1, 2, 3], [4, 5]]

[uncertainty]""")
    cfg = supervisor_config(load_any(f), "tcp/127.0.0.1:1", "r", tmp_path, 0, None)
    assert cfg.links[(2, 4)].down == ((10.0, 20.0),)  # crosses the partition
    assert cfg.links[(4, 5)].down == () and cfg.links[(1, 2)].down == ()  # within a group


def test_link_override_must_be_an_edge(tmp_path):
    f = scenario_variant(tmp_path, "scenarios/v5.toml", "[uncertainty]", """[[network.links]]
from = 4
to = 2
loss = 0.5

[uncertainty]""")
    with pytest.raises(ScenarioError, match="network.links: 4 -> 2 is not an edge of the graph"):
        supervisor_config(load_any(f), "tcp/127.0.0.1:1", "r", tmp_path, 0, None)


def test_plant_mismatch_and_noise_reach_the_plant(tmp_path):
    f = scenario_variant(tmp_path, "scenarios/triangle.toml", "S_factor = 0.25",
                         'S_factor = 0.25\nplant = { m = 0.8 }\nmeasurement_noise = [0.1, 0.1, 0.01, 0.0, 0.0, 0.0]')
    cfg = supervisor_config(load_any(f), "tcp/127.0.0.1:1", "r", tmp_path, 0, None)
    p = cfg.plants[0]
    assert p.plant.params["m"] == 0.8 and p.plant.T == 0.01
    np.testing.assert_allclose(p.noise, [0.1, 0.1, 0.01, 0, 0, 0])
