"""Model lookup by scenario name."""

from __future__ import annotations

from agents.models.auv import auv
from agents.models.base import VehicleModel
from agents.models.oscillator import oscillator
from agents.models.unicycle import unicycle

_BUILDERS = {"auv": auv, "unicycle": unicycle}


def model_names() -> list[str]:
    return [*_BUILDERS, "oscillator"]


def build_model(name: str, T: float, params: dict | None = None) -> VehicleModel:
    """Build a model by name; ``params`` override its defaults (plant mismatch included)."""
    params = dict(params or {})
    if name == "oscillator":
        return oscillator(params.pop("variant", "nominal"), T=T)
    if name not in _BUILDERS:
        raise ValueError(f"model: unknown {name!r} (allowed: {', '.join(model_names())})")
    return _BUILDERS[name](T=T, **params)
