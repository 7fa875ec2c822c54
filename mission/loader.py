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
                      "link_loss", "link_degrade", "perception_dropout", "join"):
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
            last = e["loc"][-1] if e["loc"] else ""
            if isinstance(last, str) and last.isascii() and last.isidentifier():
                lines.append(f"{_loc(e['loc'])}: unknown key")
            else:                          # '', 'a b', 3: named by the mapping that holds it
                lines.append(f"{_loc(e['loc'][:-1])}: unknown key {str(last)[:40]!r}")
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


# Limits on every YAML file the project reads (missions, campaign grids, airframes): far above
# any real file, low enough that a hostile one is refused before it costs memory or time.
MAX_FILE_BYTES = 1 << 20            # 1 MiB
MAX_DEPTH = 32                      # nested lists / mappings
MAX_ALIASES = 64                    # YAML *alias references in one file
MAX_EXPANDED_NODES = 200_000        # nodes after alias expansion ("billion laughs")
MAX_SCALAR_CHARS = 4096             # one scalar (names, URLs, numbers)
MAX_INT_DIGITS = 30                 # an integer literal


class _LimitError(Exception):
    def __init__(self, text: str, mark):
        super().__init__(text)
        self.text, self.mark = text, mark


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys, non-finite floats and over-long integers."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    raise _LimitError("mapping keys must be plain scalars", key_node.start_mark)
                key = key_node.value
                if key in seen:
                    raise _LimitError(f"duplicate key {key!r} (first at line {seen[key].line + 1})",
                                      key_node.start_mark)
                seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node):
        digits = sum(c.isdigit() for c in str(node.value))
        if digits > MAX_INT_DIGITS:
            raise _LimitError(f"an integer of {digits} digits (at most {MAX_INT_DIGITS})", node.start_mark)
        return super().construct_yaml_int(node)

    def construct_yaml_float(self, node):
        value = super().construct_yaml_float(node)
        if value != value or value in (float("inf"), float("-inf")):
            raise _LimitError(f"{node.value!r}: every number must be finite", node.start_mark)
        return value


_StrictLoader.add_constructor("tag:yaml.org,2002:int", _StrictLoader.construct_yaml_int)
_StrictLoader.add_constructor("tag:yaml.org,2002:float", _StrictLoader.construct_yaml_float)
_StrictLoader.add_constructor("tag:yaml.org,2002:map", _StrictLoader.construct_yaml_map)


def _check_events(text: str) -> None:
    """Walk the YAML event stream (no recursion, nothing built) against the limits."""
    depth = aliases = 0
    for ev in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(ev, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            depth += 1
            if depth > MAX_DEPTH:
                raise _LimitError(f"nested deeper than {MAX_DEPTH} levels", ev.start_mark)
        elif isinstance(ev, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            depth -= 1
        elif isinstance(ev, yaml.AliasEvent):
            aliases += 1
            if aliases > MAX_ALIASES:
                raise _LimitError(f"more than {MAX_ALIASES} aliases", ev.start_mark)
        elif isinstance(ev, yaml.ScalarEvent) and len(ev.value) > MAX_SCALAR_CHARS:
            raise _LimitError(f"a value of {len(ev.value)} characters (at most {MAX_SCALAR_CHARS})", ev.start_mark)


def _expanded_nodes(node, memo: dict) -> int:
    """Node count with every alias expanded (memoised on node identity: no expansion happens)."""
    key = id(node)
    if key not in memo:
        memo[key] = 1      # a node that contains itself counts once (refused below by pydantic)
        if isinstance(node, yaml.SequenceNode):
            memo[key] = 1 + sum(_expanded_nodes(c, memo) for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            memo[key] = 1 + sum(_expanded_nodes(k, memo) + _expanded_nodes(v, memo) for k, v in node.value)
    return memo[key]


def _where(mark) -> str:
    return f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""


def decode_text(raw: bytes, source: str, error: type[Exception] = None) -> str:
    """UTF-8 text of a file (a UTF-8 byte-order mark is allowed), or `error` naming the first bad byte."""
    error = error or MissionError
    if len(raw) > MAX_FILE_BYTES:
        raise error(f"{source}: {len(raw)} bytes, larger than the {MAX_FILE_BYTES} bytes a file may have")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = raw[:err.start].count(b"\n") + 1
        raise error(f"{source}: not UTF-8 text (byte 0x{raw[err.start]:02x} at offset {err.start}, "
                    f"line {line})") from None
    if "\x00" in text:
        raise error(f"{source}: not a text file (NUL character at offset {text.index(chr(0))})")
    return text


def parse_yaml(text: str, source: str, error: type[Exception] = None):
    """YAML text -> plain data under the limits above; any problem raises `error` with one line
    naming the source and, where known, the line and column."""
    error = error or MissionError
    try:
        _check_events(text)
        loader = _StrictLoader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            if _expanded_nodes(node, {}) > MAX_EXPANDED_NODES:
                raise _LimitError(f"more than {MAX_EXPANDED_NODES} values once aliases are expanded", node.start_mark)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except _LimitError as err:
        raise error(f"{source}: refused{_where(err.mark)}: {err.text}") from None
    except yaml.reader.ReaderError as err:          # a control character: one line, not PyYAML's two
        ch = err.character if isinstance(err.character, int) else ord(err.character)
        line = text[:err.position].count("\n") + 1
        raise error(f"{source}: not valid YAML (line {line}): control character U+{ch:04X} is not allowed") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise error(f"{source}: not valid YAML{_where(mark)}: {problem}") from None
    except RecursionError:     # the event pre-check bounds depth; this is a last guard
        raise error(f"{source}: refused: nested too deeply") from None


def read_yaml(path: str | Path, error: type[Exception] = None, what: str = "mission"):
    """Read a YAML file through the one loading path (size, encoding, depth, alias, duplicate-key
    and finiteness checks); any problem raises `error` (MissionError by default) in one line."""
    error = error or MissionError
    p = Path(path)
    if not p.is_file():
        raise error(f"{p}: no such {what} file")
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise error(f"{p}: {size} bytes, larger than the {MAX_FILE_BYTES} bytes a {what} file may have")
        raw = p.read_bytes()
    except OSError as err:
        raise error(f"{p}: cannot read ({err.strerror or err})") from None
    return parse_yaml(decode_text(raw, str(p), error), str(p), error)


def load_mission(path: str | Path) -> Mission:
    """Read a YAML mission file. Raises MissionError with a clear message on any problem."""
    return parse_mission(read_yaml(path), str(path))
