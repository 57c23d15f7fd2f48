"""orthoglide_cam: G-code post-processor and machining verifier for the Orthoglide PKM."""
from .errors import GCodeError, MachineFileError, OrthoglideError, UnreachableError
from .machine import Design, Machine, Tool, derive_design

__version__ = "0.1.0"
__all__ = ["Machine", "Design", "Tool", "derive_design", "OrthoglideError", "GCodeError",
           "MachineFileError", "UnreachableError", "__version__"]
