"""When a compiled (numba) kernel pays. numba starts in about 0.5 s, so each kernel runs compiled
from a size of work on, or at once when numba is loaded already (another kernel paid its start).
Every kernel gives its numpy reference's results bit for bit (tested), so the choice changes
only the time. numba is imported by the kernel modules alone: a short program never loads it."""
from __future__ import annotations

import sys


def use_compiled(compiled, size: int, min_size: int) -> bool:
    """``compiled``: True, False, or "auto" (compiled from ``min_size`` on, or once numba is loaded)."""
    if compiled == "auto":
        return size >= min_size or "numba" in sys.modules
    if compiled not in (True, False):
        raise ValueError(f"compiled: True, False or 'auto', not {compiled!r}")
    return bool(compiled)
