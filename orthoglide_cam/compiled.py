"""When a compiled (numba) kernel pays. numba starts in about 0.5 s and each kernel module loads
its cached machine code on first import, so a kernel runs compiled from a size of work on, or at
once when its module is loaded already (an earlier call paid). Not merely when numba is: a forked
worker that imports a kernel module its parent never loaded pays that load in every fork (the
1M-line job's plan took 58 s against 40 s so). Every kernel gives its numpy reference's results
bit for bit (tested), so the choice changes only the time. numba is imported by the kernel
modules alone; every plan loads it, for TOPP-RA's compiled passes (its start-up is less than
toppra's own import, which a plan no longer pays).

numba keys a kernel's cached machine code by its own file's time and size alone, and the kernels
inline helpers from other files (``timing/stream_kernels.py`` those of ``timing/filter_kernels.py``
and ``path/evaluate_kernel.py``): after a change to a helper's file alone (a ``git pull`` touches
only the files it changes) the cache would run the old helper. So the cache lives in a folder
named by a digest of every kernel module's source (``cache_dir``), set when this module is
imported: every kernel module imports it before its first ``njit``."""
from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

CACHE_PREFIX = "orthoglide-numba-"


def cache_dir(package: Path = Path(__file__).parent, base: str | None = None) -> Path:
    """The folder numba caches the kernels in: ``base`` (``NUMBA_CACHE_DIR`` as the user set
    it, else the package's ``__pycache__``) / ``CACHE_PREFIX`` + a digest of the package's kernel
    modules (``*kernel*.py``) and this file, their names and bytes."""
    h = hashlib.sha256()
    for f in sorted([*package.rglob("*kernel*.py"), package / "compiled.py"]):
        h.update(f.relative_to(package).as_posix().encode() + b"\0" + f.read_bytes())
    if not base:
        base = str(package / "__pycache__")
    elif Path(base).name.startswith(CACHE_PREFIX):     # set by this module in a parent process
        base = str(Path(base).parent)
    return Path(base) / (CACHE_PREFIX + h.hexdigest()[:16])


def _key_the_cache() -> None:
    # numba reads the variable when it is first imported; a numba imported already reads its config
    d = str(cache_dir(base=os.environ.get("NUMBA_CACHE_DIR")))
    os.environ["NUMBA_CACHE_DIR"] = d
    config = sys.modules.get("numba.core.config")
    if config is not None:
        config.CACHE_DIR = d


_key_the_cache()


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
