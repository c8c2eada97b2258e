"""The base of every scenario section: strict, frozen, finite."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    # Finite numbers everywhere: an inf or NaN in a scenario is a typo, never a setting.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
