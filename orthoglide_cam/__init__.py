"""orthoglide_cam: G-code post-processor and machining verifier for the Orthoglide PKM."""
from .errors import GCodeError, MachineFileError, OrthoglideError, UnreachableError

__version__ = "0.1.0"
__all__ = ["Machine", "Design", "Tool", "derive_design", "OrthoglideError", "GCodeError",
           "MachineFileError", "UnreachableError", "__version__"]

# the machine model is imported on first use, so `import orthoglide_cam.<module>` (the command's
# start-up, the interpreter alone) does not pay for it
_LAZY = {"Machine": "machine", "Design": "machine", "Tool": "machine", "derive_design": "machine"}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
