"""The mission schema's shared base: strict models and vector aliases (mission/schema.py and
mission/schema_controller.py build on it)."""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict

Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]


class _Strict(BaseModel):
    """Unknown keys refused, every number finite."""
    model_config = ConfigDict(extra="forbid", frozen=False, allow_inf_nan=False)
