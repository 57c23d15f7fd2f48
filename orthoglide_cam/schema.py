"""Machine-file keys declared once each: name, type, default, bound and doc (``Key``).

From the declarations come the reading (``read``: typed values with defaults filled in), the
validation (each key's bound), the unknown-section and unknown-key errors, and the documentation
(``markdown_table``, in docs/reference.md). ``machine.py`` declares the machine's own keys; a
kinematics module declares the keys only it reads (``Kinematics.keys``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import MachineFileError

MAX_MAGNITUDE = 1e12   # any number in a machine file (mm, mm/s, mm/s^2, Hz): beyond, a typing error

NUMBER, VECTOR, STRING, TABLES = "number", "vector", "string", "list of tables"

# a jerk key the machine file leaves out (joints.jerk_mm_s3, table.*_jerk_deg_s3): this many times
# its acceleration limit per second, an assumption inside LinuxCNC's guidance (10-100 x the
# acceleration per second); here, since machine.py and the kinematics both read it
ASSUMED_JERK_PER_S = 50.0


@dataclass(frozen=True)
class Key:
    name: str                             # "section.key"
    type: str                             # NUMBER, VECTOR (``size`` numbers), STRING, TABLES
    doc: str
    default: object = None                # the value when absent; None: not set
    default_text: str | None = None       # the docs' wording of a derived default
    size: int = 3                         # VECTOR length (3 also accepts one number for all)
    bound: Callable[[str, object], None] | None = None   # raises MachineFileError naming the key
    attr: str | None = None               # the Machine attribute the value sets, when it sets one

    @property
    def section(self) -> str:
        return self.name.split(".", 1)[0]

    def parse(self, v):
        """The typed value of a raw TOML value; MachineFileError naming the key."""
        key = self.name
        if self.type == NUMBER:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise MachineFileError(f"{key} must be a number, got {v!r}")
            v = float(v)
            if not abs(v) <= MAX_MAGNITUDE:
                raise MachineFileError(f"{key} must be finite and at most {MAX_MAGNITUDE:g} in size, got {v}")
            return v
        if self.type == VECTOR:
            n = self.size
            if isinstance(v, (int, float)) and not isinstance(v, bool) and n == 3:
                v = [v] * 3
            if (not isinstance(v, list) or len(v) != n or
                    any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
                raise MachineFileError(f"{key} must be a list of {n} numbers"
                                       f"{' (or one number)' if n == 3 else ''}, got {v!r}")
            arr = np.asarray(v, float)
            if not np.all(np.abs(arr) <= MAX_MAGNITUDE):
                raise MachineFileError(f"{key} must be finite and at most {MAX_MAGNITUDE:g} in size, got {v!r}")
            return arr
        typ = {STRING: str, TABLES: list}[self.type]
        if not isinstance(v, typ):
            raise MachineFileError(f"{key} must be a {typ.__name__}, got {v!r}")
        return v

    def check(self, value) -> None:
        if self.bound is not None and value is not None:
            self.bound(self.name, value)

    def default_value(self):
        d = self.default
        return np.asarray(d, float) if self.type == VECTOR and d is not None else d


# ------------------------------------------------------------------------------- bounds
def positive(name, v) -> None:
    v = np.atleast_1d(np.asarray(v, float))
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise MachineFileError(f"{name} must be > 0 and finite, got {v.tolist()}")


def nonzero_vector(name, v) -> None:
    n = np.linalg.norm(v)
    if not (np.isfinite(n) and n > 0):
        raise MachineFileError(f"{name} must be a non-zero vector")


def in_range(lo, hi, lo_open=True):
    """Bound: lo < v <= hi (or lo <= v <= hi)."""
    def bound(name, v):
        if not ((lo < v if lo_open else lo <= v) and v <= hi):
            raise MachineFileError(f"{name} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    return bound


def one_of(choices: Callable[[], tuple[str, ...]]):
    def bound(name, v):
        known = choices()
        if v not in known:
            raise MachineFileError(f"{name} must be one of {', '.join(known)}, got {v!r}")
    return bound


# ------------------------------------------------------------------------------ reading
def _lookup(data: dict, key: str):
    node = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None, False
        node = node[part]
    return node, True


def reject_unknown(data: dict, keys) -> None:
    sections: dict[str, set | None] = {}
    for k in keys:
        if k.type == TABLES and "." not in k.name:
            sections[k.name] = None                  # a list of tables, checked by its reader
        else:
            sections.setdefault(k.section, set()).add(k.name.split(".", 1)[1])
    for sec, val in data.items():
        if sec not in sections:
            raise MachineFileError(f"unknown section [{sec}] (known: {', '.join(sections)})")
        known = sections[sec]
        if known is None:
            continue
        if not isinstance(val, dict):
            raise MachineFileError(f"[{sec}] must be a table")
        for k in val:
            if k not in known:
                raise MachineFileError(f"unknown key {sec}.{k} (known: {', '.join(sorted(known))})")


def read(data: dict, keys) -> tuple[dict, set]:
    """(value per key name, defaults filled in; the names the file sets). Unknown sections and
    keys, wrong types and values past their bounds are MachineFileErrors naming the key."""
    reject_unknown(data, keys)
    values, given = {}, set()
    for k in keys:
        raw, found = _lookup(data, k.name)
        if found:
            values[k.name] = k.parse(raw)
            k.check(values[k.name])
            given.add(k.name)
        else:
            values[k.name] = k.default_value()
    return values, given


# ------------------------------------------------------------------------------- docs
def _default_text(k: Key) -> str:
    if k.default_text is not None:
        return k.default_text
    if k.default is None:
        return "not set"
    if isinstance(k.default, str):
        return f'"{k.default}"'
    if isinstance(k.default, (list, tuple, np.ndarray)):
        return "[" + ", ".join(f"{float(x):g}" for x in k.default) + "]"
    if k.type == TABLES:
        return "none"
    return f"{k.default:g}"


def markdown_table(keys) -> str:
    """Every key as a row of the docs/reference.md table: key, type, default, meaning."""
    rows = ["| key | type | default | meaning |", "|---|---|---|---|"]
    for k in keys:
        typ = f"{k.size} numbers" + (" (or one)" if k.size == 3 else "") if k.type == VECTOR else k.type
        rows.append(f"| `{k.name}` | {typ} | {_default_text(k)} | {k.doc} |")
    return "\n".join(rows)
