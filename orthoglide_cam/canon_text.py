"""LinuxCNC's canonical text: print our motion stream in rs274's shape, and read rs274's output.

Printing (``--canon``): one motion a line, mm, 6 decimals, the frame rs274 uses; state changes the
planner needs (feed, plane, path mode, tool, spindle, dwell, stops) as ``#`` lines.

Reading: ``rs274 -g`` output (``../shared/corpus/**/*.canon``, ``expected``) into a ``canon.Program``
in mm, so later stages can be fed and checked from LinuxCNC's own interpretation of a program.
rs274 prints no source line numbers; ``line`` is the output line instead.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from . import canon
from .errors import OrthoglideError

_CALL = re.compile(r"^\s*(?:\d+\s+)?(?:N\S*\s+)?([A-Z_]+)\((.*)\)\s*$")
_PLANES = {"CANON_PLANE_XY": 17, "CANON_PLANE_XZ": 18, "CANON_PLANE_YZ": 19}
_MODES = {"CANON_EXACT_STOP": canon.EXACT_STOP, "CANON_EXACT_PATH": canon.EXACT_PATH,
          "CANON_CONTINUOUS": canon.BLEND}


def _f(v: float) -> str:
    return f"{v:.6f}"


def format_canon(program: canon.Program):
    """Yield the stream as text lines (no newlines), motions in rs274's canonical shape."""
    yield "USE_LENGTH_UNITS(CANON_UNITS_MM)"
    feed = plane = mode = None
    feed_inverse = False
    for m in program.motions:
        k = int(m["kind"])
        if k in canon.MOTION_KINDS and k != canon.RAPID:
            inverse = bool(np.isfinite(m["duration_s"]))
            if inverse != feed_inverse:
                feed_inverse, feed = inverse, None
                yield f"SET_FEED_MODE(0, {int(inverse)})"
            value = 60.0 / m["duration_s"] if inverse else m["feed_mm_s"] * 60.0   # per minute
            if value != feed:
                feed = value
                yield f"SET_FEED_RATE({_f(feed)})"
        if k in canon.MOTION_KINDS:
            pm = (int(m["path_mode"]), float(m["blend_tol_mm"]), float(m["naive_tol_mm"]))
            if pm != mode and not (mode is not None and all(
                    a == b or (np.isnan(a) and np.isnan(b)) for a, b in zip(pm, mode))):
                mode = pm
                name = {v: n for n, v in _MODES.items()}[pm[0]]
                tol = 0.0 if np.isnan(pm[1]) else pm[1]
                yield f"# SET_MOTION_CONTROL_MODE({name}, {_f(tol)})"
                yield f"# SET_NAIVECAM_TOLERANCE({_f(0.0 if np.isnan(pm[2]) else pm[2])})"
        x, y, z = m["end"]
        if k == canon.RAPID:
            yield f"STRAIGHT_TRAVERSE({_f(x)}, {_f(y)}, {_f(z)}, 0.0000, 0.0000, 0.0000)"
        elif k == canon.FEED:
            yield f"STRAIGHT_FEED({_f(x)}, {_f(y)}, {_f(z)}, 0.0000, 0.0000, 0.0000)"
        elif k == canon.ARC:
            p = int(m["plane"])
            if p != plane:
                plane = p
                yield "SELECT_PLANE(" + {17: "CANON_PLANE_XY", 18: "CANON_PLANE_XZ", 19: "CANON_PLANE_YZ"}[p] + ")"
            a, b, n = canon.PLANE_AXES[p]
            e, c = m["end"], m["center"]
            yield (f"ARC_FEED({_f(e[a])}, {_f(e[b])}, {_f(c[a])}, {_f(c[b])}, {int(m['turns'])}, "
                   f"{_f(e[n])}, 0.0000, 0.0000, 0.0000)")
        elif k == canon.DWELL:
            yield f"DWELL({m['duration_s']:.4f})"
        elif k == canon.PAUSE:
            yield "PROGRAM_STOP()"
        elif k == canon.END:
            yield "PROGRAM_END()"
        elif k == canon.TOOL_CHANGE:
            yield f"CHANGE_TOOL({int(m['tool'])})"
        elif k == canon.SPINDLE:
            rpm = float(m["spindle_rpm"])
            yield ("STOP_SPINDLE_TURNING(0)" if rpm == 0 else
                   f"# SPINDLE({'CLOCKWISE' if rpm > 0 else 'COUNTERCLOCKWISE'}, {abs(rpm):.4f})")


def _numbers(args: str) -> list[float]:
    return [float(v) for v in args.replace(",", " ").split()]


def read_canon(source, name: str | None = None) -> canon.Program:
    """Parse rs274 canonical output (a path or the text itself) into a Program in mm."""
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source
                                    and Path(source).exists()):
        name = name or str(source)
        text = Path(source).read_text(encoding="utf-8", errors="replace")
    else:
        text = str(source)
        name = name or "<canon>"
    rows = []
    unit = 1.0
    plane = 17
    feed = np.nan        # units/min as printed
    feed_mode = 0        # 0 units/min, 1 inverse time, 2 units/rev
    mode, ptol, qtol = canon.BLEND, np.nan, np.nan
    rpm_set, rpm = 0.0, 0.0
    tool = 0
    tlo = np.zeros(3)
    pos = np.zeros(3)
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.lstrip("# ").rstrip()
        mt = _CALL.match(line)
        if not mt:
            continue
        call, args = mt.group(1), mt.group(2)
        if call == "USE_LENGTH_UNITS":
            unit = 25.4 if "INCH" in args else (10.0 if "CM" in args else 1.0)
            continue
        if call == "SELECT_PLANE":
            plane = _PLANES.get(args.strip(), 17)
            continue
        if call == "SET_FEED_RATE":
            feed = _numbers(args)[0]
            continue
        if call == "SET_FEED_MODE":
            nums = _numbers(args)
            feed_mode = int(nums[-1])
            continue
        if call == "SET_MOTION_CONTROL_MODE":
            parts = [p.strip() for p in args.split(",")]
            mode = _MODES.get(parts[0], canon.BLEND)
            ptol = float(parts[1]) * unit if len(parts) > 1 and mode == canon.BLEND else np.nan
            if ptol == 0:
                ptol = np.nan
            continue
        if call == "SET_NAIVECAM_TOLERANCE":
            q = _numbers(args)[0] * unit
            qtol = q if q > 0 else np.nan
            continue
        if call == "SET_SPINDLE_SPEED":
            rpm_set = _numbers(args)[-1]
            if rpm != 0:
                rpm = np.copysign(rpm_set, rpm)
            continue
        if call in ("START_SPINDLE_CLOCKWISE", "START_SPINDLE_COUNTERCLOCKWISE", "STOP_SPINDLE_TURNING"):
            rpm = 0.0 if call.startswith("STOP") else (rpm_set if "COUNTER" not in call else -rpm_set)
            rows.append(_event(canon.SPINDLE, lineno, pos, rpm=rpm, tool=tool))
            continue
        if call == "CHANGE_TOOL":
            nums = _numbers(args)
            if nums:
                tool = int(nums[0])
            rows.append(_event(canon.TOOL_CHANGE, lineno, pos, rpm=rpm, tool=tool))
            continue
        if call == "USE_TOOL_LENGTH_OFFSET":
            nums = _numbers(args)
            tlo = np.array(nums[:3]) * unit if len(nums) >= 3 else np.zeros(3)
            continue
        if call == "DWELL":
            rows.append(_event(canon.DWELL, lineno, pos, duration=_numbers(args)[0], rpm=rpm, tool=tool))
            continue
        if call in ("PROGRAM_STOP", "OPTIONAL_PROGRAM_STOP", "PALLET_SHUTTLE"):
            rows.append(_event(canon.PAUSE, lineno, pos, rpm=rpm, tool=tool))
            continue
        if call == "PROGRAM_END":
            rows.append(_event(canon.END, lineno, pos, rpm=rpm, tool=tool))
            continue
        if call not in ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED", "ARC_FEED", "STRAIGHT_PROBE"):
            continue
        nums = _numbers(args)
        r = canon.empty(1)[0]
        r["line"], r["start"] = lineno, pos
        r["path_mode"], r["blend_tol_mm"], r["naive_tol_mm"] = mode, ptol, qtol
        r["spindle_rpm"], r["tool"], r["tool_offset"] = rpm, tool, tlo
        if call == "ARC_FEED":
            a, b, n = canon.PLANE_AXES[plane]
            end = pos.copy()
            end[a], end[b], end[n] = nums[0] * unit, nums[1] * unit, nums[5] * unit
            c = pos.copy()
            c[a], c[b] = nums[2] * unit, nums[3] * unit
            r["kind"], r["end"], r["center"], r["plane"], r["turns"] = canon.ARC, end, c, plane, int(nums[4])
        else:
            end = np.array(nums[:3]) * unit
            r["kind"], r["end"] = (canon.RAPID if call == "STRAIGHT_TRAVERSE" else canon.FEED), end
        if r["kind"] != canon.RAPID:
            if feed_mode == 1:
                r["duration_s"] = 60.0 / feed if feed > 0 else np.nan
            elif feed_mode == 2:
                r["feed_mm_s"] = feed * unit * abs(rpm) / 60.0
            else:
                r["feed_mm_s"] = feed * unit / 60.0
        rows.append(r)
        pos = end
    motions = np.array(rows, dtype=canon.MOTION_DTYPE) if rows else canon.empty(0)
    if not len(motions) and not text.strip():
        raise OrthoglideError("empty canonical output", file=name)
    return canon.Program(motions=motions, files=[name], lines_read=len(text.splitlines()))


def _event(kind, lineno, pos, duration=np.nan, rpm=0.0, tool=0):
    r = canon.empty(1)[0]
    r["kind"], r["line"], r["start"], r["end"] = kind, lineno, pos, pos
    r["duration_s"], r["spindle_rpm"], r["tool"] = duration, rpm, tool
    return r
