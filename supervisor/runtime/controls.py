"""The agents' controls as they arrive: checked, applied to the plants (zero-order hold), and what the
summary counts of them: solve times, solver sources, codec and clock errors, deadline misses."""

from __future__ import annotations

import math

import numpy as np

from bus.envelope import Refusal
from bus.messages import SUPERVISOR_LOST, MessageError, decode_control
from supervisor.runtime.boundary import Boundary
from supervisor.runtime.config import SupervisorConfig
from supervisor.runtime.faults import Faults
from supervisor.runtime.plant import Plants
from supervisor.runtime.recorder import Recorder


def spread(v: list[float]) -> dict:
    pct = lambda q: float(np.percentile(v, q)) if len(v) else None  # noqa: E731
    return {"p50": pct(50), "p95": pct(95), "max": max(v) if v else None}


class Controls:
    def __init__(self, cfg: SupervisorConfig, plants: Plants, faults: Faults, rec: Recorder, boundary: Boundary):
        self.cfg, self.plants, self.faults, self.rec, self.boundary = cfg, plants, faults, rec, boundary
        self.spec = {p.id: p for p in cfg.plants}
        self.solve_ms: list[float] = []
        self.codec_err: list[float] = []
        self.sources: list[str] = []
        self.offset_err: list[float] = []
        self.rejected = 0
        self.awaiting: dict[int, int] = {}  # wall: agent -> step of its measurement not yet answered
        self.deadline_misses = 0  # wall: sampling instants whose previous measurement was unanswered

    def asked(self, due: list[int], n: int) -> None:
        """Wall clock: measurements out at step n; an instant whose predecessor is still unanswered is
        a miss, so a stall counts every instant it spans (decisions D22)."""
        self.deadline_misses += sum(i in self.awaiting for i in due)
        self.awaiting.update({i: n for i in due})

    def handle(self, sender: int, data: bytes, t: float, n: int) -> str:
        """One control at fine step n: "control" (an answer), "unasked" (a safe stop on our silence),
        "late" (from an agent taken down); an authentic control whose content is refused is counted and
        dropped but is still "control", its agent's answer (it will not send another)."""
        try:
            c = decode_control(data, nu=len(self.spec[sender].u_lower))
        except MessageError as exc:
            self.rejected += 1
            self.boundary.rejections.add("control", sender, Refusal.invalid, exc)
            return "control"
        self.boundary.agent_rejections[sender] = dict(c.rejected)
        if sender in self.faults.down:  # the last word of a killed process: its vehicle stays without thrust
            return "late"
        self.plants.apply(sender, c.u)
        if c.source == SUPERVISOR_LOST:  # unasked: the agent's safe stop on our silence; not an answer
            self.rec.event("control", t=t, id=sender, u=list(c.u), source=c.source, solve_ms=0.0, cost=None,
                           late=False)
            return "unasked"
        self.faults.answered(sender, t)
        if self.awaiting.get(sender) == c.step:
            del self.awaiting[sender]
        ps, h = self.spec[sender], self.cfg.h
        late = (n - c.step) * h > ps.T + 1e-9  # past the agent's next sampling instant
        self.solve_ms.append(c.solve_ms)
        self.codec_err.append(c.codec_error)
        self.sources.append(c.source)
        self.offset_err.append(c.offset_estimate - (ps.clock.at(c.step * h) - c.step * h))
        self.rec.event("control", t=t, id=sender, u=list(c.u), source=c.source, solve_ms=c.solve_ms,
                       cost=None if math.isnan(c.cost) else c.cost, late=bool(late), slack=c.slack,
                       codec=c.codec, codec_error=c.codec_error)
        return "control"

    def core(self) -> dict:
        return {
            "solve_ms": spread(self.solve_ms),
            "solver_failures": int(sum(src != "optimal" for src in self.sources)), "solves": len(self.sources),
            "codec_max_error": max(self.codec_err) if self.codec_err else None,
            "clock_offset_error_max": float(np.max(np.abs(self.offset_err))) if self.offset_err else None,
            "deadline_misses": int(self.deadline_misses),
        }
