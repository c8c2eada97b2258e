"""What the summary counts of the agents' answers: solve times, solver sources, codec and clock errors,
deadline misses."""

from __future__ import annotations

import numpy as np

from bus.messages import Control


def _pct(v: list[float], q: float) -> float | None:
    return float(np.percentile(v, q)) if len(v) else None


def spread(v: list[float]) -> dict:
    return {"p50": _pct(v, 50), "p95": _pct(v, 95), "max": max(v) if v else None}


class Counters:
    def __init__(self):
        self.solve_ms: list[float] = []
        self.codec_err: list[float] = []
        self.sources: list[str] = []
        self.offset_err: list[float] = []
        self.deadline_misses = 0  # wall clock: sampling instants whose previous measurement was unanswered

    def answer(self, c: Control, offset_error: float) -> None:
        self.solve_ms.append(c.solve_ms)
        self.codec_err.append(c.codec_error)
        self.sources.append(c.source)
        self.offset_err.append(offset_error)

    def core(self) -> dict:
        return {
            "solve_ms": spread(self.solve_ms),
            "solver_failures": int(sum(src != "optimal" for src in self.sources)), "solves": len(self.sources),
            "codec_max_error": max(self.codec_err) if self.codec_err else None,
            "clock_offset_error_max": float(np.max(np.abs(self.offset_err))) if self.offset_err else None,
            "deadline_misses": int(self.deadline_misses),
        }
