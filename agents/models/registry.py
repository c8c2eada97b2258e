"""Model lookup by scenario name."""

from __future__ import annotations

import numpy as np

from agents.models.auv import auv
from agents.models.base import VehicleModel
from agents.models.oscillator import oscillator
from agents.models.unicycle import unicycle

_BUILDERS = {"auv": auv, "unicycle": unicycle}


def model_names() -> list[str]:
    return [*_BUILDERS, "oscillator"]


def cruise_input(model: VehicleModel, speed: float) -> np.ndarray:
    """The trim input that holds ``speed`` straight ahead: the terminal law's u_ref (decisions D11)."""
    if model.name == "auv":  # drag mu1 v balanced by the two thrusters
        u = np.full(2, model.params["mu1"] * speed / 2)
    elif model.name == "unicycle":
        u = np.array([speed, 0.0])
    else:
        u = np.zeros(model.m)
    return np.clip(u, model.u_lower, model.u_upper)


def build_model(name: str, T: float, params: dict | None = None) -> VehicleModel:
    """Build a model by name; ``params`` override its defaults (plant mismatch included)."""
    params = dict(params or {})
    if name == "oscillator":
        return oscillator(params.pop("variant", "nominal"), T=T)
    if name not in _BUILDERS:
        raise ValueError(f"model: unknown {name!r} (allowed: {', '.join(model_names())})")
    return _BUILDERS[name](T=T, **params)
