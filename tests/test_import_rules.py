"""The layers: protocol/ (shared contracts) at the bottom, mission/ above it, then sim/ and
flightstack/ side by side (neither imports the other: the flight stack flies on MAVLink and its
own sensors only, the simulator speaks only the shared contracts), swarmlift/ on top. Checked on
the AST of every file."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# package -> top-level project packages it must never import
FORBIDDEN = {
    "protocol": ("mission", "sim", "flightstack", "swarmlift"),
    "mission": ("sim", "flightstack", "swarmlift"),
    "sim": ("flightstack", "swarmlift"),
    "flightstack": ("sim", "swarmlift"),
}


def _imports(tree: ast.AST, module_parts: tuple[str, ...]):
    """Absolute module names imported by a file (relative imports resolved)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module_parts[: len(module_parts) - node.level]
                name = ".".join(base + ((node.module,) if node.module else ()))
            else:
                name = node.module or ""
            yield node.lineno, name
            for a in node.names:   # `from . import sim`-style
                yield node.lineno, f"{name}.{a.name}"
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant):
            yield node.lineno, str(node.args[0].value)


def violations(root: Path = ROOT, package: str = "flightstack") -> list[str]:
    out = []
    for path in sorted((root / package).rglob("*.py")):
        rel = path.relative_to(root)
        parts = rel.with_suffix("").parts
        tree = ast.parse(path.read_text(), filename=str(rel))
        for line, name in _imports(tree, parts if parts[-1] != "__init__" else parts[:-1] + ("x",)):
            top = name.split(".")[0]
            if top in FORBIDDEN[package]:
                out.append(f"{rel}:{line}: imports {name}")
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_layers_import_only_downwards(package):
    files = list((ROOT / package).rglob("*.py"))
    assert len(files) >= 3
    assert violations(ROOT, package) == []


def test_checker_catches_violations(tmp_path):
    pkg = tmp_path / "flightstack" / "sub"
    pkg.mkdir(parents=True)
    (tmp_path / "flightstack" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import numpy\nfrom sim.state import WorldState\n")
    (pkg / "b.py").write_text("def f():\n    import sim.world as w\n")
    (pkg / "c.py").write_text("from ... import sim\n")
    (pkg / "d.py").write_text("import importlib\nimportlib.import_module('sim.world')\n")
    (pkg / "e.py").write_text("from protocol.frames import enu_to_ned\nfrom . import a\n")
    found = violations(tmp_path)
    assert len(found) == 4, found
    assert not any("e.py" in v for v in found)


def test_checker_catches_sim_importing_flightstack(tmp_path):
    pkg = tmp_path / "sim" / "mavlink"
    pkg.mkdir(parents=True)
    (tmp_path / "sim" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from flightstack.link import wire\n")
    (pkg / "b.py").write_text("from protocol import wire\nimport mission.schema\n")
    found = violations(tmp_path, "sim")
    assert found and all(v.startswith("sim/mavlink/a.py:1: imports flightstack.link") for v in found), found
