"""Canonical motions: the one narrow seam between the G-code language and everything after it.

Like LinuxCNC's canonical machining calls (STRAIGHT_TRAVERSE, STRAIGHT_FEED, ARC_FEED), every
later stage (tool path, planning, stock removal, reports) reads only this: a numpy structured array
of motions and events, produced in chunks by the interpreter so long programs stream.

Positions are absolute, in mm, after every offset (G5x, G52/G92, XY rotation, tool length offset):
what LinuxCNC calls machine coordinates, and what the planner needs. rs274 prints program
coordinates instead and announces the offsets separately; ``work_offset`` and ``xy_rotation_deg``
(absolute = R(rot) p + work_offset + tool_offset) let ``canon_text`` print its frame.
``Machine.to_machine`` places the absolute positions on the machine.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# kind
RAPID = 0        # STRAIGHT_TRAVERSE
FEED = 1         # STRAIGHT_FEED
ARC = 2          # ARC_FEED (circle or helix)
DWELL = 3        # G4: duration_s
PAUSE = 4        # M0 / M1 / M60: the machine stops, program resumes
END = 5          # M2 / M30
TOOL_CHANGE = 6  # M6 / M61: tool
SPINDLE = 7      # spindle start/stop/speed change: spindle_rpm
PROBE = 8        # STRAIGHT_PROBE (G38.2-G38.5): a straight feed at feed_mm_s towards ``end``, the
#                  programmed target; ``turns`` holds G38.n's n (2, 3: until the probe meets the
#                  work; 4, 5: until it leaves it; 2, 4: an error on the machine if it never trips).
#                  The interpreter goes on from rs274's rest point (PROBE_REST_MM back from the
#                  target, towards the start as rs274 holds it): the next motion's ``start``.
KIND_NAMES = {RAPID: "rapid", FEED: "feed", ARC: "arc", DWELL: "dwell", PAUSE: "pause",
              END: "end", TOOL_CHANGE: "tool_change", SPINDLE: "spindle", PROBE: "probe"}
MOTION_KINDS = (RAPID, FEED, ARC, PROBE)
FED_KINDS = (FEED, ARC, PROBE)   # the motions made at a feed rate (or inverse time)
PROBE_AWAY = (4, 5)              # G38.4/G38.5 move until the probe leaves the work (2, 3: meets it)
PROBE_MUST_TRIP = (2, 4)         # G38.2/G38.4 are an error on the machine if the probe never trips
# rs274's model of a probe (saicanon): the tool comes to rest this far back from the target,
# towards the start (0.01 inch; 0.254 mm in mm programs too)
PROBE_REST_MM = 0.254

# path_mode (G61.1, G61, G64): the planner stops at corners under the first two
EXACT_STOP = 0   # G61.1
EXACT_PATH = 1   # G61
BLEND = 2        # G64

MOTION_DTYPE = np.dtype([
    ("kind", "i1"),
    ("file", "i2"),          # index into Program.files
    ("line", "i4"),          # 1-based source line in that file
    ("start", "f8", 3),      # mm, program frame
    ("end", "f8", 3),
    ("center", "f8", 3),     # arcs: centre, with the normal coordinate of ``start``
    ("plane", "i1"),         # 17, 18, 19 (arcs); normal is +z, +y, +x respectively
    ("turns", "i4"),         # arcs: > 0 counter-clockwise about the normal, |turns| = 1 + extra;
    #                          PROBE: G38.n's n (2..5; 0 when read from rs274's text, which
    #                          does not say: taken as towards the work, no error without a trip)
    ("feed_mm_s", "f8"),     # FEED/ARC/PROBE at a length rate: programmed feed, mm/s; else NaN
    ("duration_s", "f8"),    # inverse-time FEED/ARC: the move's duration; DWELL: seconds; else NaN
    ("path_mode", "i1"),     # EXACT_STOP, EXACT_PATH, BLEND
    ("blend_tol_mm", "f8"),  # G64 P; NaN = the machine file's default
    ("naive_tol_mm", "f8"),  # G64 Q, else P (as LinuxCNC); NaN = none
    ("spindle_rpm", "f8"),   # > 0 clockwise (M3), < 0 counter-clockwise (M4), 0 stopped
    ("tool", "i4"),          # tool in the spindle (0 = none)
    ("tool_offset", "f8", 3),  # active tool length offset (already included in the positions)
    # rs274's printed (program) frame, so the stream can be shown as LinuxCNC prints it:
    # absolute = R(xy_rotation_deg) @ program + work_offset + tool_offset
    ("work_offset", "f8", 3),  # program zero in the absolute frame: G5x origin + rotated G92/G52, mm
    ("xy_rotation_deg", "f8"),  # G10 L2 R rotation of the active coordinate system about z
    # G5 / G5.1 / G5.2-G5.3 curves become FEED chords (gcode.spline); rs274 prints each curve as
    # one NURBS_FEED(n, ...): on the curve's first chord n, the number of its control points;
    # -1 on the chords after it; 0 on every other record
    ("spline", "i2"),
    # Rotary axes (a table machine's A, B, C; 0 on a machine without them), degrees:
    ("start_abc", "f8", 3),  # deg, absolute (after the A/B/C offsets): the angles the axes turn to
    ("end_abc", "f8", 3),    # lines and arcs move them linearly with the XYZ motion
    ("abc_offset", "f8", 3),  # deg: the A/B/C of program zero (G5x + G92/G52): program = absolute -
    #                          abc_offset, what rs274 prints
])
# A move of the rotary axes alone takes its F in degrees per minute (LinuxCNC): its feed_mm_s then
# holds degrees per second of sqrt(dA^2 + dB^2 + dC^2). A move with any XYZ motion takes F along
# the XYZ path, the angles following in step.
# "Alone": no X, Y or Z moves by more than this (LinuxCNC's find_straight_length: 1e-7 program
# units; the interpreter scales it by the program's units, readers of records take it in mm).
ROTARY_ONLY_MM = 1e-7

PLANE_NORMAL = {17: np.array([0.0, 0.0, 1.0]), 18: np.array([0.0, 1.0, 0.0]),
                19: np.array([1.0, 0.0, 0.0])}
# (first, second, axis) coordinate indices of each plane, as ARC_FEED orders them
PLANE_AXES = {17: (0, 1, 2), 18: (2, 0, 1), 19: (1, 2, 0)}


def empty(n: int = 0) -> np.ndarray:
    """An array of n motions with neutral fields (NaN where a value does not apply; no offsets)."""
    a = np.zeros(n, dtype=MOTION_DTYPE)
    for f in ("feed_mm_s", "duration_s", "blend_tol_mm", "naive_tol_mm"):
        a[f] = np.nan
    a["plane"] = 17
    a["path_mode"] = BLEND
    return a


@dataclass
class Message:
    file: int
    line: int
    kind: str      # "MSG", "DEBUG", "PRINT", "COMMENT"
    text: str


@dataclass
class Warning_:
    file: int
    line: int
    text: str
    code: str = "GCODE_WARNING"     # the finding the job makes of it

@dataclass
class Program:
    """An interpreted program: the motions and what else the interpreter has to say."""
    motions: np.ndarray
    files: list[str] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)
    warnings: list[Warning_] = field(default_factory=list)
    lines_read: int = 0

    @property
    def moves(self) -> np.ndarray:
        """Only the motions (rapids, feeds, arcs, probes)."""
        return self.motions[np.isin(self.motions["kind"], MOTION_KINDS)]
