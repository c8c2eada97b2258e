"""An agent's boundary for delivered packets: plans of the wrong state dimension or from an agent that
is not its neighbour, or without a CRC where no tag covered them, are refused and counted by kind, and
change nothing it knows."""

from __future__ import annotations

import numpy as np

from agents.agent import Agent
from bus.codecs import codec_from_spec
from bus.packet import Packet, Plan, encode_packet
from supervisor.scenario.files import load_fleet
from supervisor.scenario.fleet_config import agent_config


def plan_packet(agent_id: int, n: int = 6, np_: int = 21, t0: float = 0.0, tagged: bool = False) -> bytes:
    times = t0 + 0.1 * np.arange(np_)
    codec = codec_from_spec("raw64")
    payload = codec.encode(times, np.ones((np_, n)))
    return encode_packet(Packet(agent_id=agent_id, seq=0, plan=Plan(
        stamp=t0, T=0.1, np=np_, n=n, codec_id=codec.codec_id, codec_param=codec.param, payload=payload)),
        tagged=tagged)


def test_bad_deliveries_are_refused_and_counted():
    sc = load_fleet("scenarios/v5.toml")
    cfg = agent_config(sc, 5, "tcp/127.0.0.1:1", "r")  # the V's tail: neighbours are a subset of the fleet
    agent = Agent(cfg)
    stranger = next(a.id for a in sc.agents if a.id not in cfg.neighbours and a.id != cfg.id)
    neighbour = cfg.neighbours[0]
    agent.receive(plan_packet(neighbour, n=3), now=0.0)  # the crash: a valid plan with n = 3
    agent.receive(plan_packet(stranger), now=0.0)
    agent.receive(b"\x00" * 40, now=0.0)
    assert agent.rejections.by_kind() == (("deliver", 3),)
    assert agent.plans == {} and agent.leader_plan is None
    agent.receive(plan_packet(neighbour), now=0.0)
    assert set(agent.plans) == {neighbour} and agent.rejections.total == 3


def test_a_packet_without_its_crc_needs_a_keyed_run():
    """A keyed run's agent sends its packets without a CRC (the tag covers them) and takes them so; an
    insecure run's agent, whose envelopes carry no verified tag, refuses them."""
    sc = load_fleet("scenarios/v5.toml")
    cfg = agent_config(sc, 5, "tcp/127.0.0.1:1", "r")
    neighbour = cfg.neighbours[0]
    insecure, keyed = Agent(cfg), Agent(cfg, tagged=True)
    insecure.receive(plan_packet(neighbour, tagged=True), now=0.0)
    assert insecure.rejections.by_kind() == (("deliver", 1),) and insecure.plans == {}
    keyed.receive(plan_packet(neighbour, tagged=True), now=0.0)
    keyed.receive(plan_packet(neighbour, t0=0.1), now=0.1)  # with a CRC: checked, taken
    assert keyed.rejections.total == 0 and set(keyed.plans) == {neighbour}
    assert keyed.plans[neighbour].stamp == 0.1


def test_the_leaders_packet_is_decoded_once_and_kept_as_its_plan():
    """Agent 2 hears the leader directly: its packet's plan is the neighbour's plan and the leader's plan
    both, one decoded trajectory; an older packet from it replaces neither."""
    sc = load_fleet("scenarios/v5.toml")
    cfg = agent_config(sc, 2, "tcp/127.0.0.1:1", "r")
    assert cfg.leader in cfg.neighbours
    agent = Agent(cfg)
    agent.receive(plan_packet(cfg.leader, t0=0.2), now=0.2)
    held = agent.plans[cfg.leader]
    assert agent.leader_plan is held and held.stamp == 0.2
    assert agent.leader_packet_plan[1] == 1  # heard directly: one hop
    np.testing.assert_array_equal(held.traj(0.2 + 0.1 * np.arange(21)), np.ones((21, 6)))
    agent.receive(plan_packet(cfg.leader, t0=0.1), now=0.2)
    assert agent.plans[cfg.leader] is held and agent.leader_plan is held
