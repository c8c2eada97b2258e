"""Scenario files: read (TOML, or JSON as a sweep writes them) and validated once at load; a bad
field is one line naming it."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from pydantic import ValidationError

from supervisor.scenario.design_schema import Scenario
from supervisor.scenario.schema import FleetScenario, ScenarioError


def read_document(path: str | Path) -> dict:
    """A scenario file's document, unvalidated: TOML, or the same structure as JSON (what
    `dnmpc sweep` writes for each grid cell)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    try:
        return json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'} ({exc})") from None


def load_any(path: str | Path) -> Scenario | FleetScenario:
    """Load a single-system or a fleet scenario (a fleet file has [[agents]])."""
    return validate(read_document(path), str(path))


def load_fleet(path: str | Path) -> FleetScenario:
    """A fleet scenario (see load_any for either kind)."""
    sc = load_any(path)
    if not isinstance(sc, FleetScenario):
        raise ScenarioError(f"{path}: a single-system scenario where a fleet one is needed (`dnmpc design` runs it)")
    return sc


def validate(data: dict, where: str) -> Scenario | FleetScenario:
    """A scenario document (a fleet one has [[agents]]) validated; the first fault is one line
    naming its field, prefixed by ``where``."""
    from supervisor.scenario.gate import GateError, check_fleet

    model = FleetScenario if "agents" in data else Scenario
    try:
        sc = model.model_validate(data)
    except ValidationError as exc:
        e = exc.errors()[0]
        field = ".".join(str(p) for p in e["loc"])
        if not field:  # a whole-scenario check (the fault schedule): its message names the field
            raise ScenarioError(f"{where}: {e['msg'].removeprefix('Value error, ')}") from None
        shown = repr(e.get("input"))
        value = f" (got {shown})" if "input" in e and not isinstance(e["input"], dict) and len(shown) <= 40 else ""
        raise ScenarioError(f"{where}: {field}: {e['msg']}{value}") from None
    if isinstance(sc, FleetScenario):
        try:
            check_fleet(sc)
        except GateError as exc:
            raise ScenarioError(f"{where}: {exc}") from None
    return sc


def load_scenario(path: str | Path) -> Scenario:
    """A single-system scenario (see load_any for either kind)."""
    sc = load_any(path)
    if not isinstance(sc, Scenario):
        raise ScenarioError(f"{path}: a fleet scenario where a single-system one is needed")
    return sc
