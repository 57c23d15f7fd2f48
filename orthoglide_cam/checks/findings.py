"""Findings: what the checks say about a program, each with a code, a severity and a line."""
from __future__ import annotations

from dataclasses import asdict, dataclass

ERROR = "error"
WARNING = "warning"
INFO = "info"
SEVERITIES = (ERROR, WARNING, INFO)


@dataclass(frozen=True)
class Finding:
    severity: str          # error, warning, info
    code: str              # e.g. OUT_OF_WORKSPACE, RAPID_INTO_STOCK
    line: int | None       # G-code line (1-based) or None for whole-program findings
    message: str
    file: str | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["file"] is None:
            del d["file"]
        return d

    def __str__(self) -> str:
        loc = ":".join(str(p) for p in (self.file, self.line) if p is not None)
        return f"{loc + ': ' if loc else ''}{self.severity}: {self.code}: {self.message}"


def has_errors(findings) -> bool:
    return any(f.severity == ERROR for f in findings)
