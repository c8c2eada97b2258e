"""Every Zenoh key expression of a run, built here and nowhere else.

    dnmpc/<run>/plan/<i>        raw packets published by agent i
    dnmpc/<run>/deliver/<j>     packets the supervisor delivers to agent j
    dnmpc/<run>/measure/<i>     measurements of agent i's state
    dnmpc/<run>/control/<i>     controls agent i sends to the plant
    dnmpc/<run>/clock           reference-clock beacons
    dnmpc/<run>/request/fault   live fault requests to the supervisor (the view's buttons)
    dnmpc/<run>/alive/<role>/<i>  liveliness tokens (role: agent | supervisor)
"""

from __future__ import annotations

import re

ROOT = "dnmpc"
_RUN = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
ROLES = ("agent", "supervisor", "bench")
_KINDS = ("plan", "deliver", "measure", "control", *(f"alive/{r}" for r in ROLES))


class RunKeys:
    """Key expressions of one run; ``run`` is a plain name (letters, digits, ``_.-``)."""

    def __init__(self, run: str):
        if not _RUN.match(run):
            raise ValueError(f"run: {run!r} must be 1-64 characters of letters, digits, '_', '.', '-'")
        self.run = run
        self.prefix = f"{ROOT}/{run}"

    @staticmethod
    def _id(i: int) -> int:
        if not isinstance(i, int) or isinstance(i, bool) or i < 0:
            raise ValueError(f"agent id: expected a non-negative integer, got {i!r}")
        return i

    def plan(self, i: int) -> str:
        return f"{self.prefix}/plan/{self._id(i)}"

    def plans(self) -> str:
        return f"{self.prefix}/plan/*"

    def deliver(self, j: int) -> str:
        return f"{self.prefix}/deliver/{self._id(j)}"

    def measure(self, i: int) -> str:
        return f"{self.prefix}/measure/{self._id(i)}"

    def measures(self) -> str:
        return f"{self.prefix}/measure/*"

    def deliveries(self) -> str:
        return f"{self.prefix}/deliver/*"

    def fault_requests(self) -> str:
        return f"{self.prefix}/request/fault"

    def control(self, i: int) -> str:
        return f"{self.prefix}/control/{self._id(i)}"

    def controls(self) -> str:
        return f"{self.prefix}/control/*"

    def clock(self) -> str:
        return f"{self.prefix}/clock"

    def alive(self, role: str, i: int = 0) -> str:
        if role not in ROLES:
            raise ValueError(f"role: {role!r} not in {ROLES}")
        return f"{self.prefix}/alive/{role}/{self._id(i)}"

    def alive_all(self) -> str:
        return f"{self.prefix}/alive/**"

    def classify(self, key: str) -> tuple[str, int | None]:
        """What a key of this run is, and whose: ("plan", 3), ("alive/agent", 2), ("clock", None)."""
        if not key.startswith(self.prefix + "/"):
            raise ValueError(f"key {key!r} is not of run {self.run!r}")
        parts = key[len(self.prefix) + 1:].split("/")
        if parts == ["clock"]:
            return "clock", None
        kind = "/".join(parts[:-1])
        if kind not in _KINDS or not parts[-1].isdigit():
            raise ValueError(f"key {key!r} is not a key of this run's layout")
        return kind, int(parts[-1])

    def parse_id(self, key: str) -> int:
        """The trailing agent id of a key of this run (``.../plan/3`` -> 3)."""
        if not key.startswith(self.prefix + "/"):
            raise ValueError(f"key {key!r} is not of run {self.run!r}")
        tail = key.rsplit("/", 1)[-1]
        if not tail.isdigit():
            raise ValueError(f"key {key!r} does not end in an agent id")
        return int(tail)
