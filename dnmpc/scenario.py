"""dnmpc.Scenario: a fleet scenario file, loaded and validated, changed by dotted keys."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from supervisor.experiments.sweep import set_field
from supervisor.scenario.files import read_document, validate
from supervisor.scenario.schema import FleetScenario, ScenarioError


@dataclass(frozen=True)
class Scenario:
    """A validated fleet scenario: ``document`` as read (or changed), ``spec`` its validated model."""

    document: dict
    spec: FleetScenario
    source: str  # where it came from, for error messages

    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        doc = read_document(path)
        spec = validate(doc, str(path))
        if not isinstance(spec, FleetScenario):
            raise ScenarioError(f"{path}: a single-system scenario where a fleet one is needed")
        return cls(doc, spec, str(path))

    def with_(self, **changes) -> Scenario:
        """A copy with dotted keys set, as `dnmpc sweep --param` takes them
        (``{"network.delay.high": 2.0, "agents.1.Np": 30}``), validated again."""
        doc = self.document
        for key, value in changes.items():
            doc = set_field(doc, key, value)
        where = f"{self.source} with {changes}"
        spec = validate(doc, where)
        return Scenario(doc, spec, where)

    @property
    def name(self) -> str:
        return self.spec.name

    def write(self, path: Path) -> Path:
        """The document as a JSON scenario file (what the processes load)."""
        path.write_text(json.dumps(self.document, indent=1) + "\n")
        return path
