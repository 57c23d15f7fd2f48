"""When a compiled (numba) kernel pays. numba starts in about 0.5 s and each kernel module loads
its cached machine code on first import, so a kernel runs compiled from a size of work on, or at
once when its module is loaded already (an earlier call paid). Not merely when numba is: a forked
worker that imports a kernel module its parent never loaded pays that load in every fork (the
1M-line job's plan took 58 s against 40 s so). Every kernel gives its numpy reference's results
bit for bit (tested), so the choice changes only the time. numba is imported by the kernel
modules alone: a short program never loads it."""
from __future__ import annotations

import sys


def use_compiled(compiled, size: int, min_size: int, module: str) -> bool:
    """``compiled``: True, False, or "auto" (compiled from ``min_size`` on, or once ``module``,
    the kernel's, is loaded)."""
    if compiled == "auto":
        return size >= min_size or module in sys.modules
    if compiled not in (True, False):
        raise ValueError(f"compiled: True, False or 'auto', not {compiled!r}")
    return bool(compiled)


def loop_kernel(fn):
    """``numba.njit(cache=True)`` with the runtime's reference counts off (``_nrt=False``), for a
    kernel whose loop hands arrays to inlined helpers: numba otherwise counts a reference up and
    down, atomically, per array per call (numba issue #2345; measured: the filter's integrals
    with the shared ``evaluate_kernel.point``, 225 against 72 ns a row). Such a kernel allocates
    no array. It releases the GIL (``nogil``): the setpoint export runs its kernels on every core
    in threads. Plain ``njit`` on a numba that has no such option."""
    from numba import njit
    try:
        from numba.core.cpu import CPUTargetOptions
        options = {"_nrt": False} if hasattr(CPUTargetOptions, "_nrt") else {}
    except ImportError:
        options = {}
    return njit(cache=True, nogil=True, **options)(fn)
