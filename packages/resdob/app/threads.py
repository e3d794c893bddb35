"""Keep numerical libraries to one thread: the training loop's matrices are tiny.

On a small machine, multi-threaded BLAS on 8×64 matrices costs far more in
thread hand-off (and spinning, when other processes share the cores) than it
saves; torch already gets ``torch.set_num_threads(1)``. numpy's bundled
OpenBLAS has no Python switch, so this calls its ``set_num_threads`` entry
point through ``ctypes`` on every OpenBLAS loaded in the process (Linux; a
no-op elsewhere). Setting ``OPENBLAS_NUM_THREADS=1`` before Python starts has
the same effect.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

_SYMBOLS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)


def limit_blas_threads(threads: int = 1) -> list[str]:
    """Set every loaded OpenBLAS to ``threads`` threads; returns the libraries changed."""
    maps = Path("/proc/self/maps")
    if not maps.exists():
        return []
    libs = sorted({line.split()[-1] for line in maps.read_text().splitlines() if "openblas" in line.lower()})
    changed = []
    for path in libs:
        if not path.endswith(".so") and ".so." not in path:
            continue
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SYMBOLS:
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(ctypes.c_int(threads))
                changed.append(path)
                break
    return changed
