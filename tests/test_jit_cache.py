"""protocol.jit_cache.refresh_if_stale: a cached numba kernel that compiles in a helper from
another module must pick up an edit of that helper (numba checks only the kernel's own file)."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

from protocol.jit_cache import refresh_if_stale

ROOT = Path(__file__).resolve().parent.parent


def _write_pkg(tmp: Path, guard: bool, helper_value: int) -> None:
    pkg = tmp / "jitpkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "helper.py").write_text(textwrap.dedent(f"""
        from numba import njit

        @njit(cache=True)
        def value():
            return {helper_value}
        """))
    main = pkg / "main.py"
    if not main.exists():
        head = ("from protocol.jit_cache import refresh_if_stale\nfrom jitpkg import helper\n"
                "refresh_if_stale(__file__, helper.__file__)\n") if guard else "from jitpkg import helper\n"
        main.write_text(head + textwrap.dedent("""
            from numba import njit

            @njit(cache=True)
            def kernel():
                return helper.value() * 10
            """))


def _run(tmp: Path) -> int:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp), str(ROOT)]))
    out = subprocess.run([sys.executable, "-c", "from jitpkg.main import kernel; print(kernel())"],
                         env=env, capture_output=True, text=True, timeout=120, check=True)
    return int(out.stdout.split()[-1])


def _edit_and_rerun(tmp: Path, guard: bool) -> tuple[int, int]:
    _write_pkg(tmp, guard, 1)
    first = _run(tmp)                          # compiles kernel() and writes its cache
    _write_pkg(tmp, guard, 2)                  # then the helper is edited
    return first, _run(tmp)


def test_without_the_guard_numba_runs_the_stale_helper(tmp_path):
    assert _edit_and_rerun(tmp_path, guard=False) == (10, 10)     # the hazard the guard exists for


def test_guard_recompiles_after_a_helper_edit(tmp_path):
    assert _edit_and_rerun(tmp_path, guard=True) == (10, 20)


def test_refresh_drops_the_index_only_when_a_helper_changed(tmp_path):
    mod, helper = tmp_path / "mod.py", tmp_path / "helper.py"
    mod.write_text("x = 1\n")
    helper.write_text("y = 2\n")
    cache = tmp_path / "__pycache__"
    assert not refresh_if_stale(str(mod), str(helper))                 # first sight: nothing to drop
    (cache / "mod.f-3.py311.nbi").write_bytes(b"index")
    (cache / "mod_other.f-3.py311.nbi").write_bytes(b"index")         # another module's cache
    assert not refresh_if_stale(str(mod), str(helper))                 # helper unchanged: kept
    assert (cache / "mod.f-3.py311.nbi").exists()
    helper.write_text("y = 3\n")
    assert refresh_if_stale(str(mod), str(helper))
    assert not (cache / "mod.f-3.py311.nbi").exists() and (cache / "mod_other.f-3.py311.nbi").exists()
    assert mod.read_text() == "x = 1\n"
    assert not refresh_if_stale(str(mod), str(tmp_path / "missing.py"))   # OSError: left alone
