"""The supervisor's view of which agents are up, against strangers' liveliness tokens (real sessions)."""

from __future__ import annotations

import logging
import time

from bus.keys import RunKeys
from bus.rejections import Rejections
from bus.session import connector, listener, open_session
from bus.transport import ZenohTransport
from supervisor.runtime.liveliness import Liveliness
from tests.helpers import until

SETTLE_S = 0.5  # token declarations reach the subscriber asynchronously: time for a change that must not come
ARRIVE_S = 10.0  # a change that must come arrives within this


def test_strangers_tokens_neither_add_agents_nor_fake_a_death(endpoint):
    keys = RunKeys("live")
    refused = Rejections(logging.getLogger("test"), "supervisor")
    with open_session(listener(endpoint)) as sup, open_session(connector(endpoint)) as agent, \
            open_session(connector(endpoint)) as stranger:
        live = Liveliness(ZenohTransport(sup), keys, {1, 2}, refused)
        mine = agent.liveliness().declare_token(keys.alive("agent", 2))
        bad = [stranger.liveliness().declare_token(f"{keys.prefix}/alive/agent/{i}") for i in ("x", "9")]
        impostor = stranger.liveliness().declare_token(keys.alive("agent", 2))
        until(lambda: live.watch() == {2} and refused.total == 2, ARRIVE_S, "agent 2 up, two strangers refused")
        impostor.undeclare()  # agent 2's own token is still there: no death
        time.sleep(SETTLE_S)
        assert live.watch() == {2}
        mine.undeclare()
        until(lambda: live.watch() == set(), ARRIVE_S, "agent 2's end")
        assert dict(refused.by) == {("alive", "x"): 1, ("alive", "9"): 1}
        for t in bad:
            t.undeclare()
