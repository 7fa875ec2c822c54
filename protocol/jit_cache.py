"""numba's on-disk cache (`@njit(cache=True)`) is keyed on the source of the cached function's own
file only (numba 0.68: a hash of that file): a kernel module that compiles in helpers from another
module keeps loading the old machine code after those helpers are edited. `refresh_if_stale`
closes that gap; both sim/ and flightstack/ use it (it lives in the bottom layer both import)."""
from __future__ import annotations

import hashlib
from pathlib import Path


def refresh_if_stale(module_file: str, *helper_files: str) -> bool:
    """Drop module_file's numba cache index when the helpers' sources differ from those it was
    last loaded with (a SHA-256 kept beside the cache in __pycache__/), so its kernels recompile.
    Call at import, before any kernel of the module runs. True when an index was dropped. Caches
    moved elsewhere (NUMBA_CACHE_DIR) are not seen; a read-only install is left alone."""
    module = Path(module_file)
    cache_dir = module.parent / "__pycache__"
    stamp = cache_dir / f"{module.stem}.helpers.sha256"
    try:
        digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in helper_files)).hexdigest()
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        dropped = 0
        for index in cache_dir.glob(f"{module.stem}.*.nbi"):
            index.unlink(missing_ok=True)
            dropped += 1
        cache_dir.mkdir(exist_ok=True)
        stamp.write_text(digest)
        return dropped > 0
    except OSError:
        return False
