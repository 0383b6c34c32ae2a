"""Keep numba's on-disk kernel cache honest across modules.

numba (cache=True) checks a cached kernel against its own source file only (its modification time and
size), not the files of the kernels it calls. Several kernels call kernels of other modules (the fused
step kernels of zuav.runtime.stack_kernels call a dozen; the dynamics call the terrain's), so after an edit
of, say, the controller, a cached caller would go on running the old controller: silently wrong results
in a development checkout. Here, on import, the kernel modules' stamps (modification time and size) are
compared with the ones recorded when the cache was last checked; when any changed, every kernel's cache
index in the package is removed, and numba compiles them again on their first call (once, ~70 s on two
cores). An installed package whose files do not change never gets here twice; where the folders are not
writable nothing is done (numba then caches elsewhere, keyed the same way).
"""

from __future__ import annotations

import os
from pathlib import Path

_ROOT = Path(__file__).resolve().parent
# the folders with kernel modules (numba caches them beside the sources): every module of the first two,
# and of zuav.runtime the ones with kernels (tests/test_fast_paths.py keeps this list complete)
_KERNEL_DIRS = (_ROOT / "models", _ROOT / "models" / "sensors", _ROOT / "runtime")
RUNTIME_KERNEL_MODULES = ("metrics.py", "stack_kernels.py")
_STAMP = _ROOT / "models" / "__pycache__" / "zuav-kernels.stamp"


def _stamp() -> str:
    rows = []
    for d in _KERNEL_DIRS:
        try:
            entries = sorted(os.scandir(d), key=lambda e: e.name)
        except OSError:
            continue
        for e in entries:
            if e.name.endswith(".py") and (d.name != "runtime" or e.name in RUNTIME_KERNEL_MODULES):
                st = e.stat()
                rows.append(f"{d.name}/{e.name} {st.st_mtime_ns} {st.st_size}")
    return "\n".join(rows)


def check() -> None:
    """Drop every cached kernel index when a kernel module changed since the last check."""
    now = _stamp()
    try:
        if _STAMP.read_text() == now:
            return
    except OSError:
        pass
    try:
        for d in _KERNEL_DIRS:
            for index in (d / "__pycache__").glob("*.nbi"):
                index.unlink(missing_ok=True)
        _STAMP.parent.mkdir(exist_ok=True)
        tmp = _STAMP.with_suffix(f".{os.getpid()}")
        tmp.write_text(now)
        os.replace(tmp, _STAMP)
    except OSError:  # a read-only install: nothing changes there
        pass
