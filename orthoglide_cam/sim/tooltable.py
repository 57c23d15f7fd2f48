"""LinuxCNC tool tables (``.tbl``): ``T1 P1 D3.175 Z-12.5 ;comment`` one tool a line.

Only what motion and stock need is kept: diameter, length offset (Z) and the X offset for
completeness. Values are in the table's units; ``mm_per_unit`` converts (25.4 for an inch table).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import OrthoglideError

_WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")


@dataclass(frozen=True)
class TableTool:
    number: int
    pocket: int
    diameter_mm: float = 0.0
    z_offset_mm: float = 0.0
    x_offset_mm: float = 0.0
    comment: str = ""
    line: int | None = None      # in the table file


def parse_tbl(text: str, file: str = "<tool table>", mm_per_unit: float = 1.0) -> dict[int, TableTool]:
    tools: dict[int, TableTool] = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        body, _, comment = raw.partition(";")
        body = body.strip()
        if not body:
            continue
        words = {}
        pos = 0
        for m in _WORD.finditer(body):
            if body[pos:m.start()].strip():
                raise OrthoglideError(f"cannot read tool table entry {body!r}", file=file, line=lineno)
            words[m.group(1).upper()] = float(m.group(2))
            pos = m.end()
        if body[pos:].strip():
            raise OrthoglideError(f"cannot read tool table entry {body!r}", file=file, line=lineno)
        if "T" not in words:
            raise OrthoglideError("tool table entry without T word", file=file, line=lineno)
        t = _whole(words, "T", "tool number", file, lineno)
        if t in tools:      # LinuxCNC takes one of them: which tool is meant is not known
            raise OrthoglideError(f"tool T{t} is given twice (line {tools[t].line} and line {lineno}): "
                                  f"give each tool once", file=file, line=lineno)
        tools[t] = TableTool(number=t, pocket=_whole(words, "P", "pocket", file, lineno) if "P" in words else t,
                             diameter_mm=words.get("D", 0.0) * mm_per_unit,
                             z_offset_mm=words.get("Z", 0.0) * mm_per_unit,
                             x_offset_mm=words.get("X", 0.0) * mm_per_unit,
                             comment=comment.strip(), line=lineno)
    return tools


def _whole(words: dict, letter: str, what: str, file: str, lineno: int) -> int:
    """A T or P word: a whole number >= 0 (LinuxCNC reads T1.5 as T1: which tool is meant is not
    known)."""
    v = words[letter]
    if not (0 <= v < 1e15 and v == int(v)):
        raise OrthoglideError(f"{what} {letter}{v:g} must be a whole number >= 0", file=file, line=lineno)
    return int(v)


def read_tbl(path, mm_per_unit: float = 1.0) -> dict[int, TableTool]:
    from ..inputs import read_bytes
    path = Path(path)
    try:
        text = read_bytes(path, "tool table").decode("utf-8", errors="strict")    # a regular file, bounded
    except OSError as e:
        raise OrthoglideError(f"cannot read tool table: {e.strerror}", file=str(path)) from None
    except UnicodeDecodeError:
        raise OrthoglideError("tool table is not UTF-8 text", file=str(path)) from None
    return parse_tbl(text, str(path), mm_per_unit)
