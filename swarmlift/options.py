"""Checks of command-line values shared by the subcommands: each refusal is one `OptionError`
line naming the option and the value (the command prints it and exits 2)."""
from __future__ import annotations

import ipaddress
import math
from pathlib import Path
from typing import Optional

MAX_SEED = 2**63 - 1


class OptionError(ValueError):
    """A command-line value that cannot be used; `str(err)` names the option."""


def number(value: Optional[float], flag: str, *, gt: float | None = None, ge: float | None = None,
           le: float | None = None) -> Optional[float]:
    """A finite number within the bounds (None passes through: the option was not given)."""
    if value is None:
        return None
    ok = math.isfinite(value) and (gt is None or value > gt) and (ge is None or value >= ge) and \
        (le is None or value <= le)
    if not ok:
        rule = " and ".join(r for r in (f"> {gt:g}" if gt is not None else "", f">= {ge:g}" if ge is not None else "",
                                        f"<= {le:g}" if le is not None else "") if r) or "a finite number"
        raise OptionError(f"{flag}: must be {rule}, got {value}")
    return value


def seed(value: Optional[int], flag: str = "--seed") -> Optional[int]:
    if value is not None and not 0 <= value <= MAX_SEED:
        raise OptionError(f"{flag}: must be a whole number 0..2^63-1, got {value}")
    return value


def port(value: Optional[int], flag: str, *, span: int = 0) -> Optional[int]:
    """A UDP port such that value + span still fits (a port plan uses a range above its base)."""
    if value is not None and not 1 <= value <= 65535 - span:
        raise OptionError(f"{flag}: must be 1..{65535 - span}{f' (its ports reach +{span})' if span else ''}, got {value}")
    return value


def bind_address(value: str, flag: str = "--bind") -> str:
    """An IPv4 address to bind ("" and 0.0.0.0: every interface)."""
    if value == "":
        return value
    try:
        ipaddress.IPv4Address(value)
    except ValueError:
        raise OptionError(f"{flag}: must be an IPv4 address such as 127.0.0.1 or 0.0.0.0, got {value!r}") from None
    return value


def out_dir(value: str | Path, flag: str = "--out") -> Path:
    """A directory to create (or an empty one to fill): no NUL, not a file, parent not a file."""
    text = str(value)
    if not text or "\x00" in text:
        raise OptionError(f"{flag}: must be a directory path, got {text!r}")
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise OptionError(f"{flag} {p}: exists and is not a directory")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OptionError(f"{flag} {p}: {parent} is a file, not a directory")
            break
    return p


def out_file(value: Optional[str], flag: str) -> Optional[Path]:
    """A file to write later: its folder must exist now (so a long run does not fail at the end)."""
    if value is None:
        return None
    if not value or "\x00" in value:
        raise OptionError(f"{flag}: must be a file path, got {value!r}")
    p = Path(value)
    if p.is_dir():
        raise OptionError(f"{flag} {p}: is a directory")
    if not p.parent.is_dir():
        raise OptionError(f"{flag} {p}: folder {p.parent} does not exist")
    return p


def mission_refusal(command: str, path, err: Exception) -> str:
    """The one format every command prints for a mission it refuses (validate's is its own
    summary line): `swarmlift CMD: PATH: invalid mission` and one indented line per problem."""
    return "\n".join([f"swarmlift {command}: {path}: invalid mission"] + [f"  {x}" for x in str(err).splitlines()])
