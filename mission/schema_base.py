"""The mission schema's shared base: strict models and vector aliases (mission/schema.py and
mission/schema_controller.py build on it)."""
from __future__ import annotations

from pydantic import BaseModel, BeforeValidator, ConfigDict

Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]


def _off_word(value):
    """YAML 1.1 reads an unquoted `off` as false: where a choice has the word 'off', False is it."""
    return "off" if value is False else value


OffWord = BeforeValidator(_off_word)       # Annotated[Literal["off", ...], OffWord]


class _Strict(BaseModel):
    """Unknown keys refused, every number finite."""
    model_config = ConfigDict(extra="forbid", frozen=False, allow_inf_nan=False)
