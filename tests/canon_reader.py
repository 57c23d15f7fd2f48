"""Reading LinuxCNC's canonical text, for the tests (and benchmarks): ``rs274 -g`` output
(``../shared/corpus/**/*.canon``, ``expected``) or our own ``--canon`` text into a
``canon.Program`` in absolute mm. The offsets rs274 announces are applied the way LinuxCNC's
canon layer applies them (G92, rotation about z, G5x, tool offset), so later stages can be fed
and checked from LinuxCNC's own interpretation of a program. This is the one reader of rs274
output (``rs274_reference`` uses it too); the package only prints the text
(``orthoglide_cam.gcode.canon_text``). rs274 prints no source line numbers; ``line`` is the
output line instead.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orthoglide_cam import canon
from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.gcode.canon_text import path_length_mm
from orthoglide_cam.path import frames

_CALL = re.compile(r"^\s*(?:\d+\s+)?(?:N\S*\s+)?([A-Z_0-9]+)\((.*)\)\s*$")
_PLANES = {"CANON_PLANE_XY": 17, "CANON_PLANE_XZ": 18, "CANON_PLANE_YZ": 19}
_MODES = {"CANON_EXACT_STOP": canon.EXACT_STOP, "CANON_EXACT_PATH": canon.EXACT_PATH,
          "CANON_CONTINUOUS": canon.BLEND}
_UNITS_MM = {"CANON_UNITS_INCHES": 25.4, "CANON_UNITS_CM": 10.0, "CANON_UNITS_MM": 1.0}


def _numbers(args: str) -> list[float]:
    return [float(v) for v in re.split(r"[,\s]+", args.strip()) if v]


@dataclass
class CanonRun:
    """What an rs274 run printed: the program (absolute mm) and, per record, what comparisons
    need to know about how it was printed."""
    program: canon.Program
    unit_mm: np.ndarray            # (N,) mm per printed unit when the record was printed
    offset_slack_mm: np.ndarray    # (N,) rounding of the offsets rs274 printed with 4 decimals
    ended: bool                    # PROGRAM_END (or FINISH) seen
    comments: list[str] = field(default_factory=list)
    # each NURBS_FEED(n, ...): (index of the record it came before, n); rs274 prints no geometry
    splines: list[tuple[int, int]] = field(default_factory=list)


def read_canon_run(text: str, name: str = "<canon>") -> CanonRun:
    """Parse rs274 canonical output (or ours) into absolute mm; see the module docstring."""
    rows, units, slacks, comments = [], [], [], []
    messages: list[canon.Message] = []
    unit = 1.0
    g5x = np.zeros(3)
    g92 = np.zeros(3)
    rot_deg, rot = 0.0, (1.0, 0.0)
    tlo = (0.0, 0.0, 0.0)
    work = (0.0, 0.0, 0.0)
    slack = {"g5x": 0.0, "g92": 0.0, "tlo": 0.0}
    plane = 17
    feed_mm_min = math.nan
    feed_raw = math.nan      # the rate as printed: degrees per minute for the rotary axes alone
    per_rev = False          # SET_FEED_MODE(0, 1): units per revolution
    inverse = False          # rs274 says so in a comment and prints a rate for the move's length
    mode, ptol, qtol = canon.BLEND, math.nan, math.nan
    rpm_set = rpm = 0.0
    tool = 0
    pos = (0.0, 0.0, 0.0)
    # A, B, C: the G5x and G92 offsets' and the position's (absolute), deg; never scaled by units
    g5x_abc = g92_abc = abc_off = (0.0, 0.0, 0.0)
    pos_abc = (0.0, 0.0, 0.0)
    pos_unit = 1.0           # mm per unit of the text that printed ``pos``
    ended = False
    splines: list[tuple[int, int]] = []
    nurbs_points = 0       # after NURBS_FEED(n, ...): n, then -1 for the chords that follow

    def to_abs(p):    # p in mm, program frame
        return frames.to_absolute(p[0], p[1], p[2], g5x, rot, tlo, g92)

    def to_prog(a):
        return list(frames.to_program(a[0], a[1], a[2], g5x, rot, tlo, g92))

    def offsets_changed():
        nonlocal work
        work = frames.work_offset(g5x, rot, g92)

    nan3 = (math.nan, math.nan, math.nan)

    def event(kind, lineno, duration=math.nan):
        rows.append((kind, 0, lineno, pos, pos, nan3, plane, 0, math.nan, duration, mode, ptol,
                     qtol, rpm, tool, tlo, work, rot_deg, 0, pos_abc, pos_abc, abc_off))
        units.append(unit)
        slacks.append(0.0)

    lines = text.splitlines()
    for lineno, raw in enumerate(lines, 1):
        mt = _CALL.match(raw.lstrip("# "))
        if not mt:
            continue
        call, args = mt.group(1), mt.group(2)
        if call in ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED", "ARC_FEED", "STRAIGHT_PROBE"):
            nums = _numbers(args)
            centre = nan3
            turns = 0
            if call == "ARC_FEED":
                a1, a2, an = canon.PLANE_AXES[plane]
                e1, e2, c1, c2, rotation, en = nums[:6]
                prog_end = [0.0, 0.0, 0.0]
                prog_end[a1], prog_end[a2], prog_end[an] = e1 * unit, e2 * unit, en * unit
                end = to_abs(prog_end)
                # the centre is in-plane; it gets the start's normal coordinate
                prog_c = to_prog(pos)
                prog_c[a1], prog_c[a2] = c1 * unit, c2 * unit
                centre = to_abs(prog_c)
                kind, turns = canon.ARC, int(rotation)
                prog_abc = nums[6:9]
            else:
                end = to_abs((nums[0] * unit, nums[1] * unit, nums[2] * unit))
                prog_abc = nums[3:6]
                kind = {"STRAIGHT_TRAVERSE": canon.RAPID, "STRAIGHT_FEED": canon.FEED,
                        "STRAIGHT_PROBE": canon.PROBE}[call]
            end_abc = tuple(prog_abc[i] + abc_off[i] if i < len(prog_abc) else pos_abc[i]
                            for i in range(3))
            # the rotary axes alone: the rate printed is degrees per minute, not scaled by units
            # (no X, Y, Z move the text can show: rs274 prints 4 decimals, in inches or mm)
            rotary_only = kind != canon.ARC and end_abc != pos_abc and \
                max(abs(e - p) for e, p in zip(end, pos)) <= \
                max(canon.ROTARY_ONLY_MM, 1.5e-4 * max(unit, pos_unit))
            rate = feed_raw if rotary_only else feed_mm_min
            feed_mm_s = duration = math.nan
            if kind != canon.RAPID:
                if inverse:
                    rec = canon.empty(1)
                    rec["kind"], rec["start"], rec["end"] = kind, pos, end
                    rec["center"], rec["plane"], rec["turns"] = centre, plane, turns
                    rec["start_abc"], rec["end_abc"] = pos_abc, end_abc
                    length = float(path_length_mm(rec)[0])
                    if length > 1e-9 and rate > 0:
                        duration = 60.0 * length / rate
                    # else: rs274 prints a placeholder rate for zero-length moves
                elif per_rev:
                    feed_mm_s = rate * abs(rpm) / 60.0
                else:
                    feed_mm_s = rate / 60.0
            # a chord of ours after NURBS_FEED (rs274 prints none: the curve is in ``splines``)
            chord = 0
            if nurbs_points and kind == canon.FEED and raw.lstrip().startswith("#"):
                chord, nurbs_points = nurbs_points, -1
            elif kind != canon.FEED or not raw.lstrip().startswith("#"):
                nurbs_points = 0
            rows.append((kind, 0, lineno, pos, end, centre, plane, turns, feed_mm_s, duration,
                         mode, ptol, qtol, rpm, tool, tlo, work, rot_deg, chord, pos_abc,
                         end_abc, abc_off))
            units.append(unit)
            slacks.append(sum(slack.values()) + (1e-6 * max(map(abs, end)) if rot_deg else 0.0))
            if kind == canon.PROBE:
                # rs274 prints no position after a probe: its model leaves the tool 0.01 inch
                # (0.254 mm) back from the target towards the start (gcode.probe)
                dist = math.dist(pos, end)
                back = canon.PROBE_REST_MM / dist if dist > 0 else 0.0
                pos = tuple(e + back * (a - e) for a, e in zip(pos, end))
            else:
                pos = end
            pos_abc = end_abc      # (a probe too: saicanon backs off X, Y, Z only)
            pos_unit = unit
        elif call == "NURBS_FEED":
            nurbs_points = int(_numbers(args.split(",")[0])[0])
            splines.append((len(rows), nurbs_points))
        elif call == "SET_FEED_RATE":
            feed_raw = _numbers(args)[0]
            feed_mm_min = feed_raw * unit
        elif call == "USE_LENGTH_UNITS":
            unit = _UNITS_MM.get(args.strip(), 1.0)
        elif call == "SELECT_PLANE":
            plane = _PLANES.get(args.strip(), 17)
        elif call == "SET_G5X_OFFSET":
            nums = _numbers(args)
            g5x = np.array(nums[1:4]) * unit
            g5x_abc = tuple(nums[4:7]) if len(nums) >= 7 else (0.0, 0.0, 0.0)
            abc_off = tuple(a + b for a, b in zip(g5x_abc, g92_abc))
            slack["g5x"] = 5e-5 * unit if g5x.any() else 0.0
            offsets_changed()
        elif call == "SET_G92_OFFSET":
            nums = _numbers(args)
            g92 = np.array(nums[:3]) * unit
            g92_abc = tuple(nums[3:6]) if len(nums) >= 6 else (0.0, 0.0, 0.0)
            abc_off = tuple(a + b for a, b in zip(g5x_abc, g92_abc))
            slack["g92"] = 5e-5 * unit if g92.any() else 0.0
            offsets_changed()
        elif call == "SET_XY_ROTATION":
            rot_deg = _numbers(args)[0]
            rot = frames.xy_rotation(rot_deg)
            offsets_changed()
        elif call == "USE_TOOL_LENGTH_OFFSET":
            nums = _numbers(args)
            tlo = tuple(v * unit for v in nums[:3]) if len(nums) >= 3 else (0.0, 0.0, 0.0)
            slack["tlo"] = 5e-5 * unit if any(tlo) else 0.0
        elif call == "SET_FEED_MODE":
            per_rev = int(_numbers(args)[-1]) == 1
        elif call == "COMMENT":
            comments.append(args.strip().strip('"'))
            if "interpreter: feed mode set to" in args:
                inverse = "inverse time" in args
        elif call == "SET_MOTION_CONTROL_MODE":
            parts = [p.strip() for p in args.split(",")]
            mode = _MODES.get(parts[0], canon.BLEND)
            ptol = float(parts[1]) * unit if len(parts) > 1 and mode == canon.BLEND else math.nan
            if ptol == 0:
                ptol = math.nan
        elif call == "SET_NAIVECAM_TOLERANCE":
            q = _numbers(args)[0] * unit
            qtol = q if q > 0 else math.nan
        elif call == "SET_SPINDLE_SPEED":
            rpm_set = _numbers(args)[-1]
            if rpm != 0:
                rpm = math.copysign(rpm_set, rpm)
        elif call in ("START_SPINDLE_CLOCKWISE", "START_SPINDLE_COUNTERCLOCKWISE",
                      "STOP_SPINDLE_TURNING"):
            rpm = 0.0 if call.startswith("STOP") else (-rpm_set if "COUNTER" in call else rpm_set)
            event(canon.SPINDLE, lineno)
        elif call == "CHANGE_TOOL":
            nums = _numbers(args)
            if nums:
                tool = int(nums[0])
            event(canon.TOOL_CHANGE, lineno)
        elif call == "DWELL":
            event(canon.DWELL, lineno, duration=_numbers(args)[0])
        elif call in ("PROGRAM_STOP", "OPTIONAL_PROGRAM_STOP", "PALLET_SHUTTLE"):
            event(canon.PAUSE, lineno)
        elif call == "PROGRAM_END":
            event(canon.END, lineno)
            ended = True
        elif call == "FINISH":
            ended = True
        elif call == "MESSAGE":
            messages.append(canon.Message(0, lineno, "MSG", args.strip().strip('"')))
    motions = np.array(rows, dtype=canon.MOTION_DTYPE) if rows else canon.empty(0)
    program = canon.Program(motions=motions, files=[name], messages=messages,
                            lines_read=len(lines))
    return CanonRun(program=program, unit_mm=np.array(units, dtype=float),
                    offset_slack_mm=np.array(slacks, dtype=float), ended=ended, comments=comments,
                    splines=splines)


def read_canon(source, name: str | None = None) -> canon.Program:
    """Parse rs274 canonical output (a path or the text itself) into a Program in absolute mm.
    rs274's ``NURBS_FEED(n, ...)`` has no geometry: such a curve is not in the Program
    (``read_canon_run(...).splines`` says where it was); our own text's chords are."""
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source
                                    and Path(source).exists()):
        name = name or str(source)
        text = Path(source).read_text(encoding="utf-8", errors="replace")
    else:
        text = str(source)
        name = name or "<canon>"
    run = read_canon_run(text, name)
    if not len(run.program.motions) and not text.strip():
        raise OrthoglideError("empty canonical output", file=name)
    return run.program
