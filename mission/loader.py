"""Load and validate a mission file; every problem becomes one `MissionError` line per field."""
from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ValidationError

from mission.schema import Mission


class MissionError(ValueError):
    """A mission file that cannot be flown. `str(err)` is the user-facing message."""


def _loc(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("lift", "goto", "hold", "lower", "release", "land", "motor_failure",
                      "link_loss", "perception_dropout", "join"):
            continue  # discriminator tags add nothing for the reader
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def format_validation_error(err: ValidationError) -> str:
    """One line per problem: `field.path: message, got <value>`."""
    lines = []
    for e in err.errors():
        msg = e["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if e["type"] == "extra_forbidden":
            lines.append(f"{_loc(e['loc'])}: unknown key")
            continue
        if e["type"] == "union_tag_invalid":
            tags = e.get("ctx", {}).get("expected_tags", "")
            lines.append(f"{_loc(e['loc'])}.type: unknown type {e.get('ctx', {}).get('tag')!r} (expected one of {tags})")
            continue
        if e["type"] == "union_tag_not_found":
            lines.append(f"{_loc(e['loc'])}.type: missing (every entry needs a type)")
            continue
        if e["type"] == "value_error" and not e["loc"] and ":" in msg.split("\n")[0]:
            lines.extend(msg.split("\n"))   # cross-section checks already name their fields
            continue
        if e["type"] == "value_error" and "\n" in msg:
            lines.extend(f"{_loc(e['loc'])}: {m}" for m in msg.split("\n"))
            continue
        msg = (msg.replace("Input should be greater than or equal to", "must be >=")
                  .replace("Input should be less than or equal to", "must be <=")
                  .replace("Input should be greater than", "must be >")
                  .replace("Input should be less than", "must be <")
                  .replace("Input should be", "must be"))
        got = e.get("input")
        if e["type"] not in ("missing", "model_type") and not isinstance(got, dict):
            msg += f", got {got!r}" if isinstance(got, str) else f", got {got}"
        lines.append(f"{_loc(e['loc'])}: {msg}")
    return "\n".join(lines)


def parse_mission(data: dict, source: str = "<mission>") -> Mission:
    if not isinstance(data, dict):
        raise MissionError(f"{source}: the mission must be a YAML mapping, got {type(data).__name__}")
    try:
        return Mission.model_validate(data)
    except ValidationError as err:
        raise MissionError(format_validation_error(err)) from None


def read_yaml(path: str | Path, error: type[Exception] = None, what: str = "mission"):
    """Read a YAML file; a missing file or bad YAML raises `error` (MissionError by default)
    with one line naming the file and, for bad YAML, the line and column."""
    error = error or MissionError
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: no such {what} file")
    try:
        return yaml.safe_load(p.read_text())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        raise error(f"{p}: not valid YAML{where}: {getattr(err, 'problem', err)}") from None


def load_mission(path: str | Path) -> Mission:
    """Read a YAML mission file. Raises MissionError with a clear message on any problem."""
    return parse_mission(read_yaml(path), str(path))
