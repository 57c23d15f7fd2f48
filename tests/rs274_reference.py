"""LinuxCNC's ``rs274`` as a reference: run it, compare its motions with ours.

rs274 prints positions in *program* coordinates of the active units and announces the offsets
separately (SET_G5X_OFFSET, SET_G92_OFFSET, SET_XY_ROTATION, USE_TOOL_LENGTH_OFFSET);
``canon_reader.read_canon_run`` (the project's one reader of rs274 output) applies them the way
LinuxCNC's canon layer does, so rs274's motions can be compared with ours (absolute, mm).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field

import numpy as np

from orthoglide_cam import canon

from canon_reader import read_canon_run
from conftest import one_at_a_time

# rs274's 4 decimals on an angle and on its G5x and G92 offsets, deg
ABC_TOL_DEG = 2.5e-4
_CALL = re.compile(r"^\s*(?:\d+\s+)?N\S*\s+([A-Z_0-9]+)\((.*)\)\s*$")


@dataclass
class ReferenceRun:
    """Motions rs274 produced, in our frame, and how it ended."""
    motions: np.ndarray                     # MOTION_DTYPE (kind, end, center, turns, feed...)
    unit_mm: np.ndarray                     # mm per printed unit, per motion (tolerances)
    ended: bool                             # PROGRAM_END seen
    messages: list[str] = field(default_factory=list)
    error: str | None = None
    error_source: str | None = None         # the source line rs274 printed after its error
    # extra tolerance per motion, mm: the 4-decimal rounding of the offsets rs274 announced
    offset_slack_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    text: str = ""                          # what rs274 printed (run_rs274)
    # each NURBS_FEED(n, ...) rs274 printed: (how many other motions came before it, n); its
    # curve is not printed, so ``motions`` holds none of it
    splines: list[tuple[int, int]] = field(default_factory=list)


def rs274_path() -> str | None:
    return shutil.which("rs274")


def run_locked(args, **kwargs) -> subprocess.CompletedProcess:
    """``subprocess.run(args, **kwargs)`` of an rs274, one at a time on this machine: rs274s
    running at once share state (its tool table is in shared memory) and, two at a time under
    ``pytest -n``, one now and then prints nothing at all."""
    with one_at_a_time("rs274"):
        return subprocess.run(args, **kwargs)


def run_rs274(program, *, tool_table=None, cwd=None, extra_args=(), timeout=60) -> ReferenceRun:
    """Run ``rs274 [-t TBL] -g PROGRAM`` and read its output."""
    exe = rs274_path()
    if exe is None:
        raise FileNotFoundError("rs274 is not installed")
    args = [exe]
    if tool_table:
        args += ["-t", os.fspath(tool_table)]
    args += list(extra_args) + ["-g", os.fspath(program)]
    for _ in range(2):
        p = run_locked(args, capture_output=True, text=True, timeout=timeout, cwd=cwd,
                       stdin=subprocess.DEVNULL, errors="replace")
        # rs274 prints its set-up calls before reading any line; nothing at all on either
        # stream is a failed start (seen on the loaded shared machine), run once more
        if p.stdout.strip() or p.stderr.strip():
            break
    run = read_rs274(p.stdout)
    run.text = p.stdout
    tail = [ln for ln in (p.stdout + "\n" + p.stderr).splitlines()
            if ln.strip() and not _CALL.match(ln) and ln.strip() != "executing"]
    if not run.ended:
        run.error = tail[0] if tail else "rs274 stopped"
        run.error_source = tail[1] if len(tail) > 1 else None
    return run


def read_rs274(text: str) -> ReferenceRun:
    """rs274's output in our frame, through the project's one reader (``canon_reader``)."""
    run = read_canon_run(text, "<rs274>")
    m = run.program.motions
    # the chords our own text prints after NURBS_FEED are left out, as rs274 prints none
    moves = np.isin(m["kind"], canon.MOTION_KINDS) & (m["spline"] == 0)
    before = np.r_[0, np.cumsum(moves)]
    return ReferenceRun(motions=m[moves], unit_mm=run.unit_mm[moves], ended=run.ended,
                        messages=[msg.text for msg in run.program.messages],
                        offset_slack_mm=run.offset_slack_mm[moves],
                        splines=[(int(before[row]), n) for row, n in run.splines])


def spline_blocks(motions: np.ndarray) -> list[tuple[int, int]]:
    """Our splines as rs274 prints them: (how many other motions came before each, its number of
    control points), from the ``spline`` marks of the chords."""
    moves = motions[np.isin(motions["kind"], canon.MOTION_KINDS)]
    others_before = np.cumsum(np.r_[0, moves["spline"][:-1] == 0])
    first = np.flatnonzero(moves["spline"] > 0)
    return [(int(others_before[i]), int(moves["spline"][i])) for i in first]


def compare_motions(ours: np.ndarray, ref: ReferenceRun, tol_units: float = 1e-4,
                    limit: int | None = None) -> list[str]:
    """Differences motion by motion (end points, A/B/C angles, arc centres, rotation, feed); []
    when equal.

    ``ours`` may include events; only rapids, feeds and arcs are compared. Tolerances are
    ``tol_units`` in the units rs274 printed that motion in (plus its rounding of offsets). A
    spline is one ``NURBS_FEED(n, ...)`` to rs274, which prints no geometry: ours must come at the
    same place with the same n, and its chords are not compared (``tests/test_gcode.py -k spline``
    checks the curve).
    """
    mine = ours[np.isin(ours["kind"], canon.MOTION_KINDS)]
    problems = []
    ours_splines = spline_blocks(mine)
    if ours_splines or ref.splines:
        n_cmp = len(ref.splines) if limit is None else \
            sum(1 for at, _ in ref.splines if at < limit)
        for k, (a, b) in enumerate(zip(ours_splines[:n_cmp], ref.splines[:n_cmp])):
            if a != b:
                problems.append(f"spline {k + 1}: {a[1]} control points after {a[0]} other "
                                f"motions vs rs274 NURBS_FEED({b[1]}, ...) after {b[0]}")
                break
        if limit is None and len(ours_splines) != len(ref.splines):
            problems.append(f"{len(ours_splines)} splines, rs274 made {len(ref.splines)}")
        mine = mine[mine["spline"] == 0]
    theirs = ref.motions
    n = len(theirs) if limit is None else min(limit, len(theirs))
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
        # A, B, C: rs274 prints 4 decimals of the angle and of each offset of it
        if np.max(np.abs(a["end_abc"] - b["end_abc"])) > ABC_TOL_DEG:
            problems.append(f"{where}: A, B, C {np.round(a['end_abc'], 5)} vs rs274 "
                            f"{np.round(b['end_abc'], 5)}")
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
