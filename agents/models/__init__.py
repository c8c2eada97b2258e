"""Vehicle models as CasADi functions; true and nominal variants share code."""

from agents.models.base import VehicleModel, discretise_rk4, linear_model
from agents.models.registry import build_model, model_names

__all__ = ["VehicleModel", "build_model", "discretise_rk4", "linear_model", "model_names"]
