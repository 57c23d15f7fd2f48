"""The one error family the library raises for bad input.

Every user-facing error carries where it came from (file, line, column) so the CLI can print
``FILE:LINE: error: WHAT`` without a traceback.
"""
from __future__ import annotations


class OrthoglideError(Exception):
    """Base class: a problem with the user's input (program, machine file, option)."""

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 column: int | None = None):
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line
        self.column = column

    def where(self) -> str:
        parts = [p for p in (self.file, self.line) if p is not None]
        return ":".join(str(p) for p in parts)

    def __str__(self) -> str:
        loc = self.where()
        return f"{loc}: error: {self.message}" if loc else f"error: {self.message}"


class MachineFileError(OrthoglideError):
    """A machine file that cannot be used: wrong type, missing key, impossible geometry."""


class GCodeError(OrthoglideError):
    """A program that cannot be interpreted; worded like LinuxCNC's messages."""


class PlanningError(OrthoglideError):
    """A readable program the retiming cannot time (toppra finds no feasible speed profile):
    a finding about the program, not bad input."""


class UnreachableError(OrthoglideError):
    """Points the mechanism cannot reach (outside the IK domain)."""

    def __init__(self, message: str, indices=None, **kw):
        super().__init__(message, **kw)
        self.indices = indices
