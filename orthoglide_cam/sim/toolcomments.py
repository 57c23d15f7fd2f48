"""Tool descriptions that CAM posts write into a program's comments.

Read from the program text (no interpretation), in the program's units where the comment gives
none. Styles, as the posts write them:

- Fusion 360 / HSM: ``(T1 D=6. CR=0. - ZMIN=-3. - flat end mill)``, ``TAPER=45deg`` for chamfer
  and engraving tools (half angle);
- CamBam: ``( T0 : 3.175 )`` (diameter only);
- APT / CutViewer: ``(TOOL/MILL,1.5875,0,12.7,0.0)``: diameter, corner radius, flute length,
  taper half angle; applies to the tool selected next (or just before);
- Vectric: ``(T2 = End Mill {0.5 inches})``, ``(Tool: Ball Nose {3 mm})``,
  ``(Change to tool V-Bit {60 deg 1/2"})``;
- Estlcam: ``(End mill 3mm)`` under ``(Required tools:)``, ``T1 M06 (Change tool: End mill 3mm)``;
- FreeCAD: ``(TC: 3.175mm Endmill)`` before ``M6 T2``;
- SheetCam: ``(Operation: Pocket, T1: 6mm end mill, 3 mm Deep)``;
- pcb2gcode: ``(MSG, Change tool bit to mill diameter 0.20000in)``, ``... drill size 0.8mm``.

A description without a tool number belongs to the tool selected (``T``) since the last cutting
move if that one has none yet, else to the next tool selected; a program that never selects a
tool cuts with the one in the spindle (T0), which the only such description then describes.
"""
from __future__ import annotations

import bisect
import itertools
import re
from dataclasses import dataclass
from fractions import Fraction

from ..machine import DRILL_TIP_ANGLE_DEG


@dataclass(frozen=True)
class CommentTool:
    number: int
    shape: str                      # flat, ball, bull, vee, drill
    diameter_mm: float
    line: int                       # where the description is
    style: str                      # which post writes it that way
    shape_stated: bool = True       # False: the comment gives only a size (a flat end mill assumed)
    corner_radius_mm: float = 0.0
    tip_angle_deg: float | None = None
    flute_length_mm: float | None = None


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)"
_COMMENT = re.compile(r"\(([^()]*)\)|;(.*)$")
_T_WORD = re.compile(r"(?<![A-Z#<_])T\s*(\d+)", re.I)
_UNITS_WORD = re.compile(r"(?<![A-Z#<_.\d])G\s*0*(2[01])(?![\d.])", re.I)
_CUT_WORD = re.compile(r"(?<![A-Z#<_.\d])G\s*0*([123])(?![\d.])", re.I)
# a units word or something like one (looser than _UNITS_WORD, so never missing one), looked for
# over the whole text at once: per line, three searches took 0.6 s on a 180k-line raster
_MAY_BE_UNITS = re.compile(r"[gG]\s*0*2[01]")

_FUSION = re.compile(rf"^\s*T(\d+)\s+D=({_NUM})(?:\s+CR=({_NUM}))?(?:\s+TAPER=({_NUM})\s*deg)?"
                     rf"(?:.*-\s*([A-Za-z][A-Za-z ]*?))?\s*$", re.I)
_CAMBAM = re.compile(rf"^\s*T(\d+)\s*:\s*({_NUM})\s*$", re.I)
_APT = re.compile(rf"TOOL\s*/\s*MILL\s*,\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})(?:\s*,\s*({_NUM}))?", re.I)
_VECTRIC = re.compile(r"^\s*(?:T?(\d+)\s*=|Tool\s*:|Change to tool)\s*([A-Za-z][\w .-]*?)\s*\{([^}]*)\}", re.I)
_SHEETCAM = re.compile(r"^\s*Operation\s*:.*?,\s*T(\d+)\s*:\s*([^,]+)", re.I)
_FREECAD = re.compile(r"^\s*TC\s*:\s*(.+)$", re.I)
_ESTLCAM = re.compile(r"^\s*(?:Change tool\s*:\s*)?(.+)$", re.I)
_PCB2GCODE = re.compile(rf"^\s*MSG\s*,\s*Change tool bit to (mill|cutter|drill)\s+(?:diameter|size)\s+"
                        rf"({_NUM})\s*(mm|inch|in)\b", re.I)
# a size with its unit: 3mm, 3.175 mm, 0.25in, 0.25 inch(es), 1/4", 0.25"
_SIZE = re.compile(r"(\d+\s*/\s*\d+|\d+\.?\d*|\.\d+)\s*(mm|inch(?:es)?|in\b|\"|'')", re.I)
_ANGLE = re.compile(rf"({_NUM})\s*(?:deg(?:ree)?s?\b|°)", re.I)


def _shape_of_name(name: str) -> tuple[str | None, float | None]:
    """Shape (and included angle) a tool name states, or None."""
    n = name.lower()
    ang = _ANGLE.search(n)
    angle = float(ang.group(1)) if ang else None
    if "ball" in n:
        return "ball", None
    if "drill" in n:
        return "drill", angle or DRILL_TIP_ANGLE_DEG
    if re.search(r"v-?\s?bit|v-?carve|vee|engrav|chamfer|cone|conical", n) or angle:
        return ("vee", angle) if angle else ("flat", None)   # no angle: the flat that contains it
    if re.search(r"end\s*-?\s*mill|endmill|flat|slot|router|mill|cutter|square", n):
        return "flat", None
    return None, None


def _size_mm(text: str) -> float | None:
    m = _SIZE.search(text)
    if not m:
        return None
    value = float(Fraction(m.group(1).replace(" ", ""))) if "/" in m.group(1) else float(m.group(1))
    return value * (1.0 if m.group(2).lower() == "mm" else 25.4)


def _named_tool(name: str, number: int | None, line: int, style: str) -> dict | None:
    """A tool named with a shape word and a size with its unit (Estlcam, FreeCAD, SheetCam)."""
    shape, angle = _shape_of_name(name)
    d = _size_mm(name)
    if shape is None or not d:
        return None
    return dict(number=number, shape=shape, diameter_mm=d, line=line, style=style, tip_angle_deg=angle)


def _fusion(m, line, k):
    d, cr = float(m.group(2)) * k, float(m.group(3) or 0) * k
    taper = float(m.group(4)) if m.group(4) else None
    kind = (m.group(5) or "").lower()
    if "drill" in kind:
        shape, angle = "drill", (180.0 - 2 * taper if taper and taper < 90 else DRILL_TIP_ANGLE_DEG)
    elif "ball" in kind or (cr > 0 and abs(cr - d / 2) < 1e-9):
        shape, angle = "ball", None
    elif cr > 0:
        shape, angle = "bull", None
    elif taper and 0 < taper < 90:
        shape, angle = "vee", 2 * taper          # Fusion's taper is the half angle
    else:
        shape, angle = "flat", None
    return dict(number=int(m.group(1)), shape=shape, diameter_mm=d, corner_radius_mm=cr if shape == "bull" else 0.0,
                tip_angle_deg=angle, line=line, style="Fusion 360 / HSM")


def _apt(m, line, k):
    d, r, length = float(m.group(1)) * k, float(m.group(2)) * k, float(m.group(3)) * k
    taper = float(m.group(4)) if m.group(4) else 0.0
    if r > 0 and abs(r - d / 2) < 1e-6:
        shape, angle = "ball", None
    elif r > 0:
        shape, angle = "bull", None
    elif 0 < taper < 90:
        shape, angle = "vee", 2 * taper
    else:
        shape, angle = "flat", None
    return dict(number=None, shape=shape, diameter_mm=d, corner_radius_mm=r if shape == "bull" else 0.0,
                tip_angle_deg=angle, flute_length_mm=length if length > 0 else None, line=line,
                style="APT TOOL/MILL")


def _describe(text: str, line: int, k: float, after_required_tools: bool, same_line_t: int | None):
    """The tool a comment describes (a dict, number None when the comment gives none), or None.
    ``k``: mm per program unit, for styles that write sizes in the program's units."""
    if m := _FUSION.match(text):
        return _fusion(m, line, k)
    if m := _CAMBAM.match(text):
        return dict(number=int(m.group(1)), shape="flat", diameter_mm=float(m.group(2)) * k, line=line,
                    style="CamBam", shape_stated=False)
    if m := _APT.search(text):
        return _apt(m, line, k)
    if m := _PCB2GCODE.match(text):
        unit = 1.0 if m.group(3).lower() == "mm" else 25.4
        return dict(number=None, shape="drill" if m.group(1).lower() == "drill" else "flat",
                    diameter_mm=float(m.group(2)) * unit, tip_angle_deg=DRILL_TIP_ANGLE_DEG
                    if m.group(1).lower() == "drill" else None, line=line, style="pcb2gcode",
                    shape_stated=m.group(1).lower() == "drill")
    if m := _VECTRIC.match(text):
        shape, angle = _shape_of_name(m.group(2) + " " + m.group(3))
        d = _size_mm(_ANGLE.sub("", m.group(3)))
        if shape and d:
            return dict(number=int(m.group(1)) if m.group(1) else None, shape=shape, diameter_mm=d,
                        tip_angle_deg=angle, line=line, style="Vectric")
        return None
    if m := _SHEETCAM.match(text):
        return _named_tool(m.group(2), int(m.group(1)), line, "SheetCam")
    if m := _FREECAD.match(text):
        return _named_tool(m.group(1), None, line, "FreeCAD")
    if after_required_tools or same_line_t is not None:
        if m := _ESTLCAM.match(text):
            return _named_tool(m.group(1), same_line_t, line, "Estlcam")
    return None


def read_tool_comments(text) -> dict[int, CommentTool]:
    """Tool number -> the first description of it in the program's comments. ``text``: the
    program's text, or its blocks in order, each ending at a line end (``inputs.text_blocks``:
    a program is never held whole)."""
    found: list[dict] = []
    first_units = None
    units = None
    selected = None            # tool selected since the last cutting move, not yet described
    described = set()
    pending: list[dict] = []   # descriptions waiting for the next T word
    any_t = False
    after_required = False
    for lineno, raw, units_lines in _numbered_lines([text] if isinstance(text, str) else text):
        if selected is None and not after_required and lineno not in units_lines and not (
                "(" in raw or ";" in raw or "t" in raw or "T" in raw):
            continue        # no comment, T word or units word: nothing below would change
        has_comment = "(" in raw or ";" in raw
        code = _COMMENT.sub(" ", raw) if has_comment else raw
        u = _UNITS_WORD.search(code)
        if u:
            units = 25.4 if u.group(1) == "20" else 1.0
            first_units = first_units or units
        t_words = [int(x) for x in _T_WORD.findall(code)]
        same_line_t = t_words[-1] if t_words else None
        if same_line_t is not None:
            any_t = True
            selected = same_line_t if same_line_t not in described else None
            while pending:
                d = pending.pop()
                d["number"] = same_line_t
                found.append(d)
                described.add(same_line_t)
                selected = None
        if has_comment:
            for m in _COMMENT.finditer(raw):
                body = m.group(1) if m.group(1) is not None else m.group(2)
                if re.match(r"\s*Required tools\s*:", body, re.I):
                    after_required = True
                    continue
                d = _describe(body, lineno, units or 0.0, after_required, same_line_t)
                if d is None:
                    continue
                d["_k_known"] = units is not None
                if units is None:
                    d["_raw"] = raw       # read again once the units are known
                if d["number"] is None:
                    if selected is not None:
                        d["number"] = selected
                        described.add(selected)
                        selected = None
                    else:
                        pending.append(d)
                        continue
                described.add(d["number"])
                found.append(d)
        elif after_required and code.strip():
            after_required = False
        if _CUT_WORD.search(code):
            selected = None
    if pending and not any_t and len(pending) == 1:
        pending[0]["number"] = 0          # never a T word: the tool in the spindle
        found.append(pending[0])
    k0 = first_units or 1.0
    out: dict[int, CommentTool] = {}
    for d in found:
        raw = d.pop("_raw", None)
        if not d.pop("_k_known"):
            d = _describe_again(d, raw, k0)
            if d is None:
                continue
        if d["diameter_mm"] <= 0 or d["number"] in out:
            continue
        out[d["number"]] = CommentTool(**{k: v for k, v in d.items() if v is not None})
    return out


def _numbered_lines(blocks):
    """(line number, line, the numbers of the block's lines that may hold a units word) for
    each line of the blocks."""
    base = 0
    for text in blocks:
        lines = text.splitlines()
        units_lines = set()
        if _MAY_BE_UNITS.search(text):
            starts = list(itertools.accumulate(map(len, text.splitlines(True))))
            units_lines = {base + bisect.bisect_right(starts, m.start()) + 1
                           for m in _MAY_BE_UNITS.finditer(text)}
        for lineno, raw in enumerate(lines, base + 1):
            yield lineno, raw, units_lines
        base += len(lines)


def _describe_again(d: dict, raw: str, k: float) -> dict | None:
    """A description read before the program said its units (on the line ``raw``), read again
    in its first units."""
    for m in _COMMENT.finditer(raw):
        body = m.group(1) if m.group(1) is not None else m.group(2)
        again = _describe(body, d["line"], k, True, d["number"])
        if again is not None:
            again["number"] = d["number"]
            return again
    return None


