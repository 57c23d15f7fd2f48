"""Which tools a job knows, from every place a machinist may have described them: the machine
file, ``--tool``, a CAMotics project beside the program, a LinuxCNC ``.tbl`` and the tool
descriptions CAM posts write into the program's comments; and where each came from.

Kept apart from ``job`` so that ``--canon`` (which needs the tool table for G43 and M6, but not the
planner or the simulation) starts quickly.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import canon
from ..errors import OrthoglideError
from ..inputs import read_bytes
from ..checks.findings import WARNING, Finding
from ..machine import (DRILL_TIP_ANGLE_DEG, TOOL_LENGTH_CUBES, TOOL_SHAPES, Tool, check_tool_diameter,
                       check_tool_size)
from .tooltable import TableTool, read_tbl

_SHAPE_ALIASES = {"flat": "flat", "cylindrical": "flat", "endmill": "flat", "end": "flat",
                  "ball": "ball", "ballnose": "ball", "bull": "bull", "bullnose": "bull",
                  "vee": "vee", "v": "vee", "conical": "vee", "engrave": "vee",
                  "drill": "drill", "twist": "drill"}


def parse_tool_option(text: str, cube_span_mm=None) -> Tool:
    """``--tool N:SHAPE:DIAMETER[:CORNER]`` (mm). CORNER is the corner radius of a bull nose or the
    included tip angle (degrees) of a vee bit or a drill (``N:drill:DIAMETER[:ANGLE]``, 118 deg
    when not given). With ``cube_span_mm`` (the machine's workspace box), a diameter the machine
    cannot hold is refused (``machine.check_tool_size``)."""
    parts = [p.strip() for p in str(text).split(":")]
    where = f"--tool {text}"
    if len(parts) not in (3, 4):
        raise OrthoglideError(f"{where}: expected N:SHAPE:DIAMETER[:CORNER], e.g. 1:flat:6 or 2:bull:6:1")
    try:
        number = int(parts[0])
        diameter = float(parts[2])
        extra = float(parts[3]) if len(parts) == 4 else None
    except ValueError:
        raise OrthoglideError(f"{where}: tool number must be an integer and sizes numbers (mm)") from None
    shape = _SHAPE_ALIASES.get(parts[1].lower())
    if shape is None:
        raise OrthoglideError(f"{where}: shape must be one of {', '.join(TOOL_SHAPES)}")
    if number < 0:
        raise OrthoglideError(f"{where}: tool number must be >= 0")
    kw = {}
    if extra is not None:
        if shape == "bull":
            kw["corner_radius_mm"] = extra
        elif shape in ("vee", "drill"):
            kw["tip_angle_deg"] = extra
        else:
            raise OrthoglideError(f"{where}: a fourth field is only for bull (corner radius), vee or "
                                  f"drill (tip angle)")
    elif shape == "drill":
        kw["tip_angle_deg"] = DRILL_TIP_ANGLE_DEG
    elif shape == "bull":
        raise OrthoglideError(f"{where}: a bull nose needs its corner radius: N:bull:DIAMETER:CORNER")
    flute = max(4.0 * diameter, 20.0)
    try:
        if cube_span_mm is not None and math.isfinite(diameter) and diameter > 0:
            check_tool_diameter(diameter, cube_span_mm, where)
        return Tool(number=number, shape=shape, diameter_mm=diameter, flute_length_mm=flute,
                    **kw).validate(where)
    except OrthoglideError as e:
        raise OrthoglideError(str(e.message)) from None


def read_camotics_project(path) -> dict:
    """A CAMotics project (``.camotics.json``) as a dict; errors name the file and line."""
    path = Path(path)
    try:
        # from bytes, json finds UTF-8, UTF-16 or UTF-32 (RFC 8259 allows all three; Windows
        # editors save UTF-16)
        data = json.loads(read_bytes(path, "CAMotics project"), object_pairs_hook=_unique_keys)
    except OSError as e:
        raise OrthoglideError(f"cannot read: {e.strerror}", file=str(path)) from None
    except json.JSONDecodeError as e:
        raise OrthoglideError(f"not valid JSON: {e.msg}", file=str(path), line=e.lineno) from None
    except _DuplicateKey as e:
        raise OrthoglideError(f"key {e.args[0]!r} is given twice in one object (JSON keeps the last "
                              f"silently; say it once)", file=str(path)) from None
    except RecursionError:       # json recurses once per level of [ or {
        raise OrthoglideError("not valid JSON: arrays or objects nested too deeply", file=str(path)) from None
    except UnicodeDecodeError as e:
        raise OrthoglideError(f"not UTF-8, UTF-16 or UTF-32 text ({e.reason} at byte {e.start})",
                              file=str(path)) from None
    if not isinstance(data, dict):
        raise OrthoglideError(f"a CAMotics project must be a JSON object {{...}}, got {type(data).__name__}",
                              file=str(path))
    return data


class _DuplicateKey(Exception):
    pass


def _unique_keys(pairs) -> dict:
    """A JSON object whose keys are all different (a tool given twice under one key must not be
    resolved silently by taking the last)."""
    out = dict(pairs)
    if len(out) != len(pairs):
        seen = set()
        raise _DuplicateKey(next(k for k, _ in pairs if k in seen or seen.add(k)))
    return out


def camotics_mm_per_unit(units, where) -> float:
    if units in (None, "metric", "mm"):
        return 1.0
    if units in ("imperial", "inch", "in"):
        return 25.4
    raise OrthoglideError(f"{where}: units must be 'metric' or 'imperial', got {units!r}")


def tools_from_camotics(json_path) -> dict[int, Tool]:
    """Tools of a CAMotics project (``cylindrical``, ``ballnose``, ``snubnose``, ``conical``; and
    ``drill`` with an optional ``angle`` in degrees, default 118, which CAMotics itself lacks).

    CAMotics ``length`` is the cutting length; a conical tool is a cone of that height whose base
    is the diameter. A snubnose (truncated cone) has no shape of its own here: it becomes the flat
    end mill of its full diameter, the smallest of our shapes that contains it, so the simulation
    errs on removing more, never less."""
    data = read_camotics_project(json_path)
    raw = data.get("tools")
    if not isinstance(raw, dict) or not raw:
        raise OrthoglideError("no 'tools' table", file=str(json_path))
    tools, keys = {}, {}
    for key, t in raw.items():
        try:
            tools[_camotics_tool_number(key, keys)] = _camotics_tool(key, t, data)
        except OrthoglideError as e:      # named once, as the project's
            raise OrthoglideError(e.message, file=str(json_path), line=e.line) from None
    return tools


def _camotics_tool_number(key, keys: dict) -> int:
    """A tool key: digits only (``int`` would read " 1", "1_0" or "+1"), each number once ("1"
    and "01" are both T1)."""
    if not (isinstance(key, str) and key.isascii() and key.isdigit()):
        raise OrthoglideError(f"tool {key!r}: a tool's key is its number (digits), e.g. \"1\"")
    number = int(key)
    if number in keys:
        raise OrthoglideError(f"tool {key!r} is tool {number} again (also given as {keys[number]!r}): "
                              f"give each tool once")
    keys[number] = key
    return number


def _camotics_tool(key, t, data) -> Tool:
    where = f"tool {key}"
    number = int(key)
    try:
        k = camotics_mm_per_unit(t.get("units", data.get("units")), where)
        shape = str(t["shape"]).lower()
        diameter = float(t["diameter"]) * k
        length = float(t["length"]) * k
    except (KeyError, ValueError, TypeError, AttributeError):
        raise OrthoglideError(f"{where}: needs shape, diameter and length") from None
    if shape == "cylindrical":
        tool = Tool(number, "flat", diameter, flute_length_mm=length)
    elif shape == "ballnose":
        tool = Tool(number, "ball", diameter, flute_length_mm=max(length, diameter / 2))
    elif shape == "snubnose":
        tool = Tool(number, "flat", diameter, flute_length_mm=length)
    elif shape == "conical":
        # included angle of the cone that reaches the full diameter at the cutting length
        angle = 2.0 * math.degrees(math.atan2(diameter / 2.0, length))
        tool = Tool(number, "vee", diameter, tip_angle_deg=angle, flute_length_mm=length)
    elif shape == "drill":
        # not a CAMotics shape (CAMotics has none for drills): our sidecar extension,
        # optional "angle" = included point angle in degrees
        try:
            angle = float(t.get("angle", DRILL_TIP_ANGLE_DEG))
        except (TypeError, ValueError):
            raise OrthoglideError(f"{where}: drill angle must be a number (degrees)") from None
        tool = Tool(number, "drill", diameter, tip_angle_deg=angle, flute_length_mm=length)
    else:
        raise OrthoglideError(f"{where}: unknown CAMotics shape {shape!r} (cylindrical, ballnose, "
                              f"snubnose, conical, or our drill)")
    return tool.validate(where)


def tools_from_tbl(path, mm_per_unit: float = 1.0, shape: str = "flat") -> dict[int, Tool]:
    """LinuxCNC ``.tbl`` tools; a table gives only diameters, so every tool is a ``shape`` cutter;
    the Z offset becomes the gauge length."""
    out = {}
    for n, t in read_tbl(path, mm_per_unit).items():
        if t.diameter_mm <= 0:
            continue
        try:
            out[n] = Tool(n, shape, t.diameter_mm, flute_length_mm=max(4 * t.diameter_mm, 20.0),
                          gauge_length_mm=abs(t.z_offset_mm)).validate(f"T{n}")
        except OrthoglideError as e:      # named once, as the table's
            raise OrthoglideError(e.message, file=str(path), line=t.line) from None
    return out



def _sized(tool, span, where: str, file, line=None):
    """``machine.check_tool_size`` of a tool (or of a diameter alone) read from ``file``, its error
    naming that file (and line)."""
    try:
        if isinstance(tool, Tool):
            return check_tool_size(tool, span, where)
        return check_tool_diameter(tool, span, where)
    except OrthoglideError as e:
        raise OrthoglideError(e.message, file=str(file), line=line) from None


def sidecar(path: Path) -> Path | None:
    """``PART.camotics.json`` beside a program: the tools and stock its author used."""
    p = path.with_name(path.stem + ".camotics.json")
    return p if p.exists() else None


@dataclass(frozen=True)
class ToolSource:
    """Where a tool's description came from, and what of it nobody stated (simulated from our
    defaults: findings that rest on those are warnings, never errors)."""
    source: str                        # "--tool", "machine file", a file, "program comment", "assumed"
    line: int | None = None            # the comment's line, for a description in the program
    style: str | None = None           # the post whose comment style it is
    assumed: tuple[str, ...] = ()      # "shape", "diameter", "flute length", "holder"

    def to_dict(self) -> dict:
        return {"source": self.source, "line": self.line, "style": self.style, "assumed": list(self.assumed)}

    def describe(self) -> str:
        if self.source == "assumed":
            return "assumed: nobody described it"
        where = self.source + (f" line {self.line}" if self.line else "") + (f" ({self.style})" if self.style else "")
        return where + (f"; assumed: {', '.join(self.assumed)}" if self.assumed else "")


def _machine_file_assumed(machine) -> dict[int, tuple[str, ...]]:
    """Per tool of the machine file, the keys it leaves to our defaults (read from the file: the
    Machine keeps only the values)."""
    src = Path(str(getattr(machine, "source", "")))
    if src.suffix.lower() != ".toml" or not src.is_file():
        return {}
    import tomllib
    try:
        raw = tomllib.loads(read_bytes(src, "machine file").decode("utf-8-sig")).get("tools", [])
    except (OSError, ValueError, RecursionError, OrthoglideError):
        return {}
    out = {}
    for t in raw if isinstance(raw, list) else []:
        if isinstance(t, dict) and isinstance(t.get("number"), int):
            missing = [name for key, name in (("shape", "shape"), ("diameter_mm", "diameter"),
                                              ("flute_length_mm", "flute length")) if key not in t]
            if not (t.get("holder_diameter_mm") and t.get("holder_length_mm")):
                missing.append("holder")
            out[t["number"]] = tuple(missing)
    return out


def program_text(path: Path, max_lines: int | None = None):
    """The program's text in blocks (``inputs.text_blocks``: never whole in memory), its first
    ``max_lines`` lines (no later line can run within ``--max-lines``); nothing when it is not a
    regular file or cannot be read: the interpreter says why."""
    from ..gcode.source import MAX_LINE_BYTES
    from ..inputs import text_blocks
    return text_blocks(path, max_lines, MAX_LINE_BYTES)


def known_tools(machine, path: Path, tool_specs=(), tool_table=None,
                max_lines: int | None = None) -> tuple[dict[int, Tool], dict[int, ToolSource]]:
    """Every tool described somewhere, and where. Precedence: ``--tool`` (``tool_specs``) over the
    machine file, the CAMotics project beside the program and the ``.tbl`` (``tool_table``, for
    tools not known yet), over the tool descriptions in the program's own comments
    (``toolcomments``, in its first ``max_lines`` lines)."""
    from .toolcomments import read_tool_comments
    path = Path(path)
    span = machine.cube_max - machine.cube_min      # a tool's sizes are bounded by the machine's
    tools: dict[int, Tool] = {}
    sources: dict[int, ToolSource] = {}
    for n, c in read_tool_comments(program_text(path, max_lines)).items():
        kw = {}
        if c.shape in ("vee", "drill"):
            kw["tip_angle_deg"] = c.tip_angle_deg or DRILL_TIP_ANGLE_DEG
        if c.shape == "bull":
            kw["corner_radius_mm"] = c.corner_radius_mm
        flute = c.flute_length_mm or max(4.0 * c.diameter_mm, 20.0)
        try:
            check_tool_diameter(c.diameter_mm, span)
            tools[n] = Tool(n, c.shape, c.diameter_mm, flute_length_mm=flute, **kw).validate()
        except OrthoglideError:
            continue        # a comment we misread must not stop the check: the tool stays undescribed
        sources[n] = ToolSource("program comment", c.line, c.style,
                                (() if c.shape_stated else ("shape",))
                                + (() if c.flute_length_mm else ("flute length",)) + ("holder",))
    in_file = _machine_file_assumed(machine)
    for n, t in machine.tools.items():
        tools[n] = t
        sources[n] = ToolSource("machine file", assumed=in_file.get(n, ()))
    side = sidecar(path)
    if side is not None:
        for n, t in tools_from_camotics(side).items():
            tools[n] = _sized(t, span, f"tool {n}", side)
            sources[n] = ToolSource(str(side), assumed=("holder",))
    if tool_table:
        for n, row in read_tbl(tool_table).items():      # a diameter out of range, said as such
            if row.diameter_mm > 0:
                _sized(row.diameter_mm, span, f"T{n}", tool_table, getattr(row, "line", None))
            # a length offset (G43) longer than the tools the machine holds is a typing or unit
            # error: Z1e300 swallowed every move and the program was judged OK at 0 % of F
            most = TOOL_LENGTH_CUBES * float(np.max(span))
            if not abs(row.z_offset_mm) <= most:
                raise OrthoglideError(f"T{n}: length offset Z {row.z_offset_mm:g} mm is outside "
                                      f"[{-most:g}, {most:g}] mm ({TOOL_LENGTH_CUBES:g} x the machine's "
                                      f"{float(np.max(span)):g} mm cube side)", file=str(tool_table),
                                      line=getattr(row, "line", None))
        for n, t in tools_from_tbl(tool_table).items():
            if n not in tools or sources[n].source == "program comment":
                tools[n] = t
                sources[n] = ToolSource(str(tool_table), assumed=("shape", "flute length", "holder"))
    for spec in tool_specs:
        t = parse_tool_option(spec, span)
        tools[t.number] = t
        sources[t.number] = ToolSource("--tool", assumed=("flute length", "holder"))
    return tools, sources


ASSUMED_TOOL = dict(shape="flat", diameter_mm=6.0)


def with_assumed_tools(tools: dict[int, Tool], motions: np.ndarray, findings: list,
                       sources: dict[int, ToolSource] | None = None,
                       undescribed: dict[int, str] | None = None) -> dict[int, Tool]:
    """Tools the program cuts with but nobody described: simulate a 6 mm flat end mill, and say so
    (a verifier that refuses to run without a tool table helps no one at the machine). A program
    that never selects a tool (T0, "no tool" in LinuxCNC) cuts with whatever is in the spindle:
    the only tool described, silently, else the assumed one. A program that selects another number
    than the only tool known, or changes to T0 itself (``T0 M6``, ``M61 Q0``: an empty spindle in
    LinuxCNC), runs with it too, with the warning, and what rests on it is a warning (its shape
    and diameter are assumed: they are another tool's). ``sources`` gains an entry for each;
    ``undescribed``: why a tool number has no description (e.g. a .tbl row with diameter 0)."""
    undescribed = undescribed or {}
    # a probe move is simulated with the tool in the spindle too (it ends where that tool meets
    # the stock)
    cutting = np.isin(motions["kind"], canon.FED_KINDS)
    used = sorted(int(t) for t in np.unique(motions["tool"][cutting]))
    missing = [t for t in used if t not in tools]
    out = dict(tools)
    # the program's own change to T0 (the first), else None: T0 then is no tool, not an unknown one
    to_t0 = np.flatnonzero((motions["kind"] == canon.TOOL_CHANGE) & (motions["tool"] == 0))
    t0_line = int(motions["line"][to_t0[0]]) if len(to_t0) else None
    t0_text = "the program changes to T0 here (no tool in LinuxCNC: an empty spindle) and cuts with it"
    if missing and len(tools) == 1 and used == missing and len(used) == 1:
        # one tool given, one used: the simulation takes the only tool
        (only_n, only), = tools.items()
        out[missing[0]] = only
        silent = used == [0] and t0_line is None
        if sources is not None:
            base = sources.get(only_n, ToolSource("assumed"))
            sources[missing[0]] = ToolSource(base.source, base.line, base.style,
                                             base.assumed + (() if silent else tuple(
                                                 a for a in ("shape", "diameter") if a not in base.assumed))
                                             + (f"that T{missing[0]} is T{only_n}",))
        if not silent:
            what = t0_text if used == [0] else f"no description of tool T{used[0]}{undescribed.get(used[0], '')}"
            findings.append(Finding(WARNING, "TOOL_ASSUMED", t0_line if used == [0] else None,
                                    f"{what}: simulated as the only tool known, T{only.number} ({only.shape} "
                                    f"{only.diameter_mm:g} mm); what rests on it is a warning, not an error"))
        return out
    for t in missing:
        out[t] = Tool(number=t, **ASSUMED_TOOL)
        if sources is not None:
            sources[t] = ToolSource("assumed", assumed=("shape", "diameter", "flute length", "holder"))
        what = ((t0_text if t0_line is not None else "the program never selects a tool (T0)") if t == 0
                else f"no description of tool T{t}{undescribed.get(t, '')}")
        findings.append(Finding(WARNING, "TOOL_ASSUMED", t0_line if t == 0 else None,
                                f"{what}: simulated as a {ASSUMED_TOOL['diameter_mm']:g} mm flat end mill; "
                                f"what rests on it is a warning, not an error (give it with --tool "
                                f"{t}:SHAPE:DIAMETER, a machine file, PART.camotics.json or a tool comment)"))
    return out


def undescribed_tools(tool_table) -> dict[int, str]:
    """Tool numbers the .tbl (``tool_table``) lists without a cutter (diameter 0), and why, for
    TOOL_ASSUMED."""
    if not tool_table:
        return {}
    return {n: f" (its diameter in {tool_table} is {t.diameter_mm:g})"
            for n, t in read_tbl(tool_table).items() if t.diameter_mm <= 0}


def interpreter_tool_table(tools: dict[int, Tool], tool_table=None) -> dict:
    """What M6/G43 need: every known tool, with the .tbl's length offsets where given.

    Only a ``.tbl`` is the controller's tool table, whose missing tools LinuxCNC refuses
    (``controller_table`` for the interpreter); the other descriptions (machine file, CAMotics
    project, comments) say what the tools are, not which the machine holds. Without a ``.tbl``
    the interpreter selects any tool and takes every length offset as 0 mm, saying so
    (TOOL_OFFSET_ASSUMED), even for a tool number computed at run time (``M61 Q#<n>``), so that
    a program is not refused for a table nobody gave."""
    table = {n: TableTool(number=n, pocket=n, diameter_mm=t.diameter_mm) for n, t in tools.items()}
    if tool_table:
        table.update(read_tbl(tool_table))
    return table
