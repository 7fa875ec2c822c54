"""The airframe catalogue: the names a mission's `robots.*.airframe` may use.

An airframe NAME is the file urdf/NAME.yaml (its numbers; read by `sim.airframe.load_airframe`)
with urdf/NAME.urdf beside it (its body). mission/ only lists names here (it never imports the
simulator), so every command that reads a mission refuses an unknown airframe at load time.
"""
from __future__ import annotations

import re
from pathlib import Path

AIRFRAME_DIR = Path(__file__).resolve().parent.parent / "urdf"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")


def airframe_names(directory: Path | None = None) -> list[str]:
    """Sorted names with both NAME.yaml and NAME.urdf in the catalogue directory."""
    d = AIRFRAME_DIR if directory is None else Path(directory)
    return sorted(p.stem for p in d.glob("*.yaml") if _NAME.match(p.stem) and p.with_suffix(".urdf").is_file())


def airframe_problem(name: str, known: list[str]) -> str | None:
    """Why `name` is not a usable airframe (None when it is one of `known`)."""
    if not _NAME.match(name):
        return f"must be a plain name (letters, digits, '_', '-'), got {name!r}"
    if name not in known:
        return f"no airframe named {name!r} (have {known}; an airframe is urdf/<name>.yaml + .urdf)"
    return None
