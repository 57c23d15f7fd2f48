"""LinuxCNC's ``rs274`` as a reference: run it, read its canonical output into our frame.

rs274 prints positions in *program* coordinates of the active units and announces the offsets
separately (SET_G5X_OFFSET, SET_G92_OFFSET, SET_XY_ROTATION, USE_TOOL_LENGTH_OFFSET); LinuxCNC's
canon layer then applies them (G92, rotation about Z, G5x, tool offset). This module applies them
the same way, so rs274's motions can be compared with ours, which are absolute and in mm.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field

import numpy as np

from .. import canon

INCH_MM = 25.4
_CALL = re.compile(r"^\s*(?:\d+\s+)?N\S*\s+([A-Z_0-9]+)\((.*)\)\s*$")


@dataclass
class ReferenceRun:
    """Motions rs274 produced, in our frame, and how it ended."""
    motions: np.ndarray                     # MOTION_DTYPE (kind, end, center, turns, feed...)
    unit_mm: np.ndarray                     # mm per printed unit, per motion (tolerances)
    ended: bool                             # PROGRAM_END seen
    messages: list[str] = field(default_factory=list)
    error: str | None = None
    # extra tolerance per motion, mm: the 4-decimal rounding of the offsets rs274 announced
    offset_slack_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))


def rs274_path() -> str | None:
    return shutil.which("rs274")


def run_rs274(program, *, tool_table=None, cwd=None, extra_args=(), timeout=60) -> ReferenceRun:
    """Run ``rs274 [-t TBL] -g PROGRAM`` and read its output."""
    exe = rs274_path()
    if exe is None:
        raise FileNotFoundError("rs274 is not installed")
    args = [exe]
    if tool_table:
        args += ["-t", os.fspath(tool_table)]
    args += list(extra_args) + ["-g", os.fspath(program)]
    p = subprocess.run(args, capture_output=True, text=True, timeout=timeout, cwd=cwd,
                       stdin=subprocess.DEVNULL, errors="replace")
    run = read_rs274(p.stdout)
    tail = [ln for ln in (p.stdout + "\n" + p.stderr).splitlines()
            if ln.strip() and not _CALL.match(ln) and ln.strip() != "executing"]
    if not run.ended:
        run.error = tail[0] if tail else "rs274 stopped"
    return run


def _nums(args: str) -> list[float]:
    return [float(x) for x in re.split(r"[,\s]+", args.strip()) if x]


def read_rs274(text: str) -> ReferenceRun:
    scale = 1.0
    g5x = [0.0, 0.0, 0.0]
    g92 = [0.0, 0.0, 0.0]
    rot = 0.0
    tlo = [0.0, 0.0, 0.0]
    feed = 0.0
    inverse = said_inverse = False
    slack = {"g5x": 0.0, "g92": 0.0, "tlo": 0.0}
    slacks = []
    rows = []
    units = []
    messages = []
    ended = False
    pos = [0.0, 0.0, 0.0]
    plane_now = [17]

    def to_abs(p):
        x, y, z = (p[0] + g92[0]) * scale, (p[1] + g92[1]) * scale, (p[2] + g92[2]) * scale
        c, s = math.cos(math.radians(rot)), math.sin(math.radians(rot))
        return [c * x - s * y + g5x[0] * scale + tlo[0] * scale,
                s * x + c * y + g5x[1] * scale + tlo[1] * scale,
                z + g5x[2] * scale + tlo[2] * scale]

    for ln in text.splitlines():
        m = _CALL.match(ln)
        if not m:
            continue
        name, args = m.group(1), m.group(2)
        if name == "USE_LENGTH_UNITS":
            new = INCH_MM if "INCHES" in args else 1.0
            # offsets are announced in the active units; keep them as lengths
            f = scale / new
            g5x = [v * f for v in g5x]
            g92 = [v * f for v in g92]
            tlo = [v * f for v in tlo]
            feed *= f
            scale = new
        elif name == "SET_G5X_OFFSET":
            v = _nums(args)
            g5x = v[1:4]
            slack["g5x"] = 5e-5 * scale if any(g5x) else 0.0
        elif name == "SET_G92_OFFSET":
            g92 = _nums(args)[:3]
            slack["g92"] = 5e-5 * scale if any(g92) else 0.0
        elif name == "SET_XY_ROTATION":
            rot = _nums(args)[0]
        elif name == "USE_TOOL_LENGTH_OFFSET":
            tlo = _nums(args)[:3]
            slack["tlo"] = 5e-5 * scale if any(tlo) else 0.0
        elif name == "SET_FEED_RATE":
            feed = _nums(args)[0]
        elif name == "SET_FEED_MODE":
            # rs274 prints mode 0 right after its own "inverse time" comment: trust the comment
            inverse = _nums(args)[1] == 1 or (inverse and said_inverse)
            said_inverse = False
        elif name == "COMMENT" and "interpreter: feed mode set to" in args:
            inverse = said_inverse = "inverse time" in args
        elif name in ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED"):
            v = _nums(args)
            end = to_abs(v[:3])
            r = canon.empty(1)[0]
            r["kind"] = canon.RAPID if name == "STRAIGHT_TRAVERSE" else canon.FEED
            r["start"], r["end"] = pos, end
            if name == "STRAIGHT_FEED":
                if inverse:
                    # rs274 turns inverse time into a rate for the move's length (units/min)
                    r["duration_s"] = _duration(r, feed, scale)
                else:
                    r["feed_mm_s"] = feed * scale / 60.0
            rows.append(r)
            units.append(scale)
            slacks.append(sum(slack.values()) + (1e-6 * float(np.max(np.abs(end))) if rot else 0))
            pos = end
        elif name == "ARC_FEED":
            v = _nums(args)
            e1, e2, c1, c2, rotation, en = v[:6]
            # the plane follows from which SELECT_PLANE was last seen
            a1, a2, an = canon.PLANE_AXES[plane_now[0]]
            prog_end = [0.0, 0.0, 0.0]
            prog_end[a1], prog_end[a2], prog_end[an] = e1, e2, en
            end = to_abs(prog_end)
            # the centre is in-plane; give it the start's normal coordinate
            start_prog = _from_abs(pos, scale, g5x, g92, rot, tlo)
            prog_c = list(start_prog)
            prog_c[a1], prog_c[a2] = c1, c2
            centre = to_abs(prog_c)
            r = canon.empty(1)[0]
            r["kind"] = canon.ARC
            r["start"], r["end"], r["center"] = pos, end, centre
            r["plane"] = plane_now[0]
            r["turns"] = int(rotation)
            if inverse:
                r["duration_s"] = _duration(r, feed, scale)
            else:
                r["feed_mm_s"] = feed * scale / 60.0
            rows.append(r)
            units.append(scale)
            slacks.append(sum(slack.values()) + (1e-6 * float(np.max(np.abs(end))) if rot else 0))
            pos = end
        elif name == "SELECT_PLANE":
            plane_now[0] = {"CANON_PLANE_XY": 17, "CANON_PLANE_XZ": 18,
                            "CANON_PLANE_YZ": 19}.get(args.strip(), 17)
        elif name == "MESSAGE":
            messages.append(args.strip().strip('"'))
        elif name in ("PROGRAM_END", "FINISH"):
            ended = True
    motions = np.array(rows, dtype=canon.MOTION_DTYPE) if rows else canon.empty(0)
    return ReferenceRun(motions=motions, unit_mm=np.array(units), ended=ended,
                        offset_slack_mm=np.array(slacks),
                        messages=messages)


def path_length_mm(m) -> float:
    """Length of a feed or arc record (helix: planar arc and axial travel combined)."""
    start, end = np.asarray(m["start"]), np.asarray(m["end"])
    if int(m["kind"]) != canon.ARC:
        return float(np.linalg.norm(end - start))
    a1, a2, an = canon.PLANE_AXES[int(m["plane"])]
    c = np.asarray(m["center"])
    u = np.array([start[a1] - c[a1], start[a2] - c[a2]])
    v = np.array([end[a1] - c[a1], end[a2] - c[a2]])
    radius = float(np.hypot(*u))
    turns = int(m["turns"])
    sweep = math.atan2(u[0] * v[1] - u[1] * v[0], u @ v)     # signed, -pi..pi
    if turns > 0:
        sweep = sweep if sweep > 1e-12 else sweep + 2 * math.pi
    else:
        sweep = -sweep if sweep < -1e-12 else 2 * math.pi - sweep
    sweep += 2 * math.pi * (abs(turns) - 1)
    return float(math.hypot(radius * sweep, end[an] - start[an]))


def _duration(r, rate_units_per_min, scale):
    length = path_length_mm(r) / scale
    if length < 1e-9 or not rate_units_per_min:
        return math.nan    # rs274 prints a placeholder rate for zero-length moves
    return 60.0 * length / rate_units_per_min


def _from_abs(a, scale, g5x, g92, rot, tlo):
    x = a[0] / scale - tlo[0] - g5x[0]
    y = a[1] / scale - tlo[1] - g5x[1]
    z = a[2] / scale - tlo[2] - g5x[2]
    c, s = math.cos(math.radians(rot)), math.sin(math.radians(rot))
    return [c * x + s * y - g92[0], -s * x + c * y - g92[1], z - g92[2]]


def compare_motions(ours: np.ndarray, ref: ReferenceRun, tol_units: float = 1e-4,
                    limit: int | None = None) -> list[str]:
    """Differences motion by motion (end points, arc centres, rotation, feed); [] when equal.

    ``ours`` may include events; only rapids, feeds and arcs are compared. Tolerances are
    ``tol_units`` in the units rs274 printed that motion in (plus its rounding of offsets).
    """
    mine = ours[np.isin(ours["kind"], canon.MOTION_KINDS)]
    theirs = ref.motions
    n = len(theirs) if limit is None else min(limit, len(theirs))
    problems = []
    if limit is None and len(mine) != len(theirs):
        problems.append(f"{len(mine)} motions, rs274 made {len(theirs)}")
    for i in range(min(n, len(mine))):
        a, b = mine[i], theirs[i]
        tol = tol_units * ref.unit_mm[i] * 1.5 + 1e-9
        if len(ref.offset_slack_mm) > i:
            tol += ref.offset_slack_mm[i]
        where = f"motion {i + 1} (our line {a['line']})"
        if a["kind"] != b["kind"]:
            problems.append(f"{where}: kind {canon.KIND_NAMES[int(a['kind'])]} vs rs274 "
                            f"{canon.KIND_NAMES[int(b['kind'])]}")
            break
        if np.max(np.abs(a["end"] - b["end"])) > tol:
            problems.append(f"{where}: end {np.round(a['end'], 5)} vs rs274 "
                            f"{np.round(b['end'], 5)}")
            break
        if a["kind"] == canon.ARC:
            a1, a2, _ = canon.PLANE_AXES[int(b["plane"])]
            if int(a["plane"]) != int(b["plane"]) or int(a["turns"]) != int(b["turns"]) or \
                    abs(a["center"][a1] - b["center"][a1]) > tol or \
                    abs(a["center"][a2] - b["center"][a2]) > tol:
                problems.append(f"{where}: arc centre {np.round(a['center'], 5)} turns "
                                f"{a['turns']} plane {a['plane']} vs rs274 "
                                f"{np.round(b['center'], 5)} turns {b['turns']} plane "
                                f"{b['plane']}")
                break
        if a["kind"] != canon.RAPID:
            fa, fb = a["feed_mm_s"], b["feed_mm_s"]
            if not (np.isnan(fa) and np.isnan(fb)) and not abs(fa - fb) <= 1e-4 * max(1, abs(fb)):
                problems.append(f"{where}: feed {fa:.5f} mm/s vs rs274 {fb:.5f}")
                break
            da, db = a["duration_s"], b["duration_s"]
            if np.isnan(db) and not np.isnan(da) and np.isnan(b["feed_mm_s"]):
                pass      # zero-length inverse-time move: rs274 gives no meaningful time
            elif not (np.isnan(da) and np.isnan(db)) and \
                    not abs(da - db) <= 1e-3 * max(1, abs(db)):
                problems.append(f"{where}: duration {da:.5f} s vs rs274 {db:.5f}")
                break
    return problems
