"""What a file that is not a milling program is, so that its G-code error says so.

A 3D printer's G-code reads like a mill's (G0/G1, X Y Z F) until its extruder words (``E``) and
temperature codes (``M104``/``M109`` hot end, ``M140``/``M190`` bed) stop the interpreter; the
machinist then needs to hear that the file is a print job, not which word was wrong. Only the
head of the file is read, and only after the interpreter has refused it.
"""
from __future__ import annotations

import re
from pathlib import Path

from ..errors import GCodeError
from ..inputs import is_regular

HEAD_BYTES = 1 << 20
_COMMENT = re.compile(r"\([^()]*\)|;.*$")
_TEMPERATURE = re.compile(r"(?<![A-Z\d.])M\s*0*(104|109|140|190)(?![\d.])", re.I | re.A)
# an E right after a number (X1e300) or an expression is an exponent, not an extruder word
_EXTRUDE = re.compile(r"(?<![A-Z\d.])G\s*0*(0|1|92)(?![\d.]).*?(?<![A-Z\d.\]])E\s*[-+]?[\d.]", re.I | re.A)
# a word whose number is written with an exponent: LinuxCNC reads X1e300 as X1 and E300
_EXPONENT = re.compile(r"(?<![A-Z])([A-DF-Z])\s*([-+]?(?:\d+\.?\d*|\.\d+))\s*(E\s*[-+]?\d+)", re.I | re.A)
_WHAT = {"104": "hot-end temperature", "109": "hot-end temperature wait", "140": "bed temperature",
         "190": "bed temperature wait"}


def printer_signs(path) -> list[str]:
    """The first extruder move and the first temperature code of a 3D printer's G-code, with their
    lines ([] for anything else)."""
    if not is_regular(path):        # a pipe would block the open: the error stands as it is
        return []
    try:
        with open(path, "rb") as f:
            head = f.read(HEAD_BYTES).decode("utf-8", errors="replace")
    except OSError:
        return []
    extrude = temperature = None
    for lineno, raw in enumerate(head.splitlines(), 1):
        code = _COMMENT.sub(" ", raw)
        if extrude is None and _EXTRUDE.search(code):
            extrude = f"extruder E words from line {lineno}"
        if temperature is None and (m := _TEMPERATURE.search(code)):
            temperature = f"M{m.group(1)} {_WHAT[m.group(1)]} at line {lineno}"
        if extrude and temperature:
            break
    return [s for s in (extrude, temperature) if s]


def explain(err: GCodeError, path) -> GCodeError:
    """``err`` reworded when the file is a 3D printer's G-code, else ``err`` itself."""
    signs = printer_signs(path)
    if not signs:
        return _exponent_explained(err, path)
    what = GCodeError(f"{err.message}: {Path(path).name} is a 3D printer's G-code, not a milling program "
                      f"({', '.join(signs)}); it cannot run on the Orthoglide",
                      file=err.file, line=err.line, column=err.column)
    return what


def _exponent_explained(err: GCodeError, path) -> GCodeError:
    """An E word error on a line with a number written with an exponent (``X1e300``): say that
    RS274/NGC numbers have none (LinuxCNC reads it as X1 and an E word, and refuses the E word)."""
    if not (err.message.startswith("E word") and err.line):
        return err
    line = _line_of(err.file or path, err.line)
    m = _EXPONENT.search(_COMMENT.sub(" ", line or ""))
    if not m:
        return err
    word = re.sub(r"\s+", "", m.group(0))
    return GCodeError(f"{err.message}: {word} is {m.group(1).upper()}{m.group(2)} followed by an E word: "
                      f"G-code numbers have no exponent, write the number in full",
                      file=err.file, line=err.line, column=err.column)


def _line_of(path, lineno: int) -> str | None:
    """Line ``lineno`` (1-based) of the file, None if it cannot be read."""
    try:
        with open(path, "rb") as f:
            for n, raw in enumerate(f, 1):
                if n == lineno:
                    return raw[:1 << 16].decode("utf-8", errors="replace")
    except OSError:
        pass
    return None
