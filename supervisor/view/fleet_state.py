"""What the live view shows, assembled from the samples any client of a run can subscribe to.

Positions and headings come from the measurements (the plant's state as the
agents are told it), status from the controls (source, solve time, codec
error). A link's delay is seen by matching each delivery with the plan it
carries (the same message on ``deliver/<j>`` as on ``plan/<i>``, each in an
envelope of its own: the sender's, the supervisor's): the view
dates both by the latest measurement instant it has seen, so a delay is
exact to within one gap between sampling instants of the fleet (the
supervisor releases deliveries between them). A plan not delivered to a
receiver within ``horizon`` seconds of simulated time counts as lost on that
link (the emulator's threshold Delta_bar, when the scenario is known).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

from bus.keys import RunKeys
from bus.messages import MessageError, decode_control, decode_measurement

TRAIL = 300  # positions kept per vehicle
RTF_WINDOW_S = 2.0  # wall seconds over which the real-time factor is measured


@dataclass(frozen=True)
class ViewConfig:
    run: str
    r_min: float | None = None
    horizon: float = 2.0  # s of simulated time after which an undelivered plan counts as lost
    edges: tuple[tuple[int, int], ...] = ()  # (from, to); learnt from deliveries when empty

    @classmethod
    def of(cls, run: str, scenario=None) -> ViewConfig:
        """The view of ``run``; a FleetScenario, when known, gives R_min, the graph and Delta_bar [5.23]."""
        if scenario is None:
            return cls(run)
        edges = tuple((src, dst) for dst, srcs in sorted(scenario.receives_from().items()) for src in srcs)
        return cls(run, r_min=scenario.r_min, horizon=scenario.delta_bar, edges=edges)


class FleetState:
    """Thread-safe: the Zenoh worker feeds it, the web server reads snapshots."""

    def __init__(self, cfg: ViewConfig):
        self.cfg, self.keys = cfg, RunKeys(cfg.run)
        self.lock = threading.Lock()
        self.t = 0.0
        self.agents: dict[int, dict] = {}
        self.edges: dict[tuple[int, int], dict] = {e: self._edge() for e in cfg.edges}
        self.in_flight: dict[bytes, tuple[int, float, set[int]]] = {}  # plan -> sender, t sent, receivers due
        self.clock: deque[tuple[float, float]] = deque()  # (wall, t) samples for the real-time factor
        self.min_separation = math.inf
        self.samples = 0

    @staticmethod
    def _edge() -> dict:
        return {"delay": None, "delivered": 0, "lost": 0, "last_lost_t": None}

    def feed(self, key: str, data: bytes, wall: float) -> None:
        """One message of the run (out of its envelope); malformed ones are counted and dropped."""
        handle = {"measure": self._measure, "control": self._control, "plan": self._plan,
                  "deliver": self._deliver}.get(key[len(self.keys.prefix) + 1:].split("/", 1)[0])
        try:
            if handle is None:
                raise ValueError(f"key {key!r}: not a key the view reads")
            i = self.keys.parse_id(key)
            with self.lock:
                self.samples += 1
                handle(i, data, wall)
        except (MessageError, ValueError):
            self.malformed()

    def malformed(self) -> None:
        """One sample that does not open or decode: counted and dropped."""
        with self.lock:
            self.agents.setdefault(-1, {"malformed": 0})["malformed"] += 1

    def _measure(self, i: int, data: bytes, wall: float) -> None:
        m = decode_measurement(data)
        a = self.agents.setdefault(i, {"trail": deque(maxlen=TRAIL), "source": None, "solve_ms": None,
                                       "codec_error": None})
        a.update(x=m.x[0], y=m.x[1], theta=m.x[2], t=m.t_ref)
        a["trail"].append((round(m.x[0], 3), round(m.x[1], 3)))
        if m.t_ref > self.t:
            self.t = m.t_ref
            self.clock.append((wall, m.t_ref))
            while self.clock and wall - self.clock[0][0] > RTF_WINDOW_S:
                self.clock.popleft()
            self._expire()
        pos = [(b["x"], b["y"]) for k, b in self.agents.items() if k >= 0 and "x" in b]
        for k, p in enumerate(pos):
            for q in pos[k + 1:]:
                self.min_separation = min(self.min_separation, math.dist(p, q))

    def _control(self, i: int, data: bytes, wall: float) -> None:
        c = decode_control(data)
        a = self.agents.setdefault(i, {"trail": deque(maxlen=TRAIL)})
        a.update(source=c.source, solve_ms=c.solve_ms, codec_error=c.codec_error)

    def _plan(self, i: int, data: bytes, wall: float) -> None:
        due = {dst for (src, dst) in self.edges if src == i}
        self.in_flight[data] = (i, self.t, due)

    def _deliver(self, j: int, data: bytes, wall: float) -> None:
        sent = self.in_flight.get(data)
        if sent is None:  # sent before the view attached
            return
        src, t_sent, due = sent
        e = self.edges.setdefault((src, j), self._edge())
        e["delay"] = self.t - t_sent
        e["delivered"] += 1
        due.discard(j)

    def _expire(self) -> None:
        for data, (src, t_sent, due) in list(self.in_flight.items()):
            if self.t - t_sent > self.cfg.horizon:
                for j in due:
                    e = self.edges[(src, j)]
                    e["lost"] += 1
                    e["last_lost_t"] = t_sent
                del self.in_flight[data]

    def snapshot(self) -> dict:
        """The page's update: plain JSON."""
        with self.lock:
            (w0, t0), (w1, t1) = (self.clock[0], self.clock[-1]) if self.clock else ((0.0, 0.0), (0.0, 0.0))
            agents = {str(i): {k: (list(v) if k == "trail" else v) for k, v in a.items()}
                      for i, a in sorted(self.agents.items()) if i >= 0 and "x" in a}
            return {"t": self.t, "rtf": (t1 - t0) / (w1 - w0) if w1 > w0 else None, "r_min": self.cfg.r_min,
                    "horizon": self.cfg.horizon, "agents": agents,
                    "min_separation": None if math.isinf(self.min_separation) else self.min_separation,
                    "malformed": self.agents.get(-1, {}).get("malformed", 0),
                    "edges": [{"from": a, "to": b, **e} for (a, b), e in sorted(self.edges.items())]}
