"""The interpreter's machine state, in one place (LinuxCNC's ``setup`` struct).

Every module of the interpreter (and the fast path) reads and writes the running program's state
through one :class:`Setup`: positions and offsets in mm in the absolute frame (LinuxCNC's machine
coordinates: program coordinates plus G92/G52, rotated, plus G5x, plus tool length offset), the
modal codes, the sticky canned-cycle words and the tool table. The frame maps between program
and absolute coordinates live here too, so that every consumer applies the same ones.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import canon
from ..path import frames

INCH_MM = 25.4
# absurd coordinates (1e300 ...) are refused rather than carried into the planner
MAX_ABS_VALUE = 1.0e9
COORD_CODES = (540, 550, 560, 570, 580, 590, 591, 592, 593)     # G54 .. G59.3, times 10
# M70/M72 save and restore these (LinuxCNC's modal state)
MODAL_STATE = ("metric", "scale", "plane", "incremental", "arc_incremental", "feed_mode",
               "feed", "feed_mm_min", "cs", "path_mode", "blend_tol", "naive_tol",
               "retract_old_z", "spindle_dir", "speed")


def _xyz():
    return [0.0, 0.0, 0.0]


ROTARY = "abc"          # the rotary axis letters, in the order of the records' ``*_abc`` fields


@dataclass(slots=True, eq=False)
class Setup:
    """What the program has set so far; mm, absolute frame, unless a field says otherwise."""
    pos: list = field(default_factory=_xyz)          # the tool's controlled point
    # the rotary axes the machine has (letters of ROTARY, e.g. "ac"); their words are axis
    # words like X, Y, Z; every A/B/C value below stays 0 for a letter the machine lacks
    rotary: str = ""
    abc: list = field(default_factory=_xyz)          # A, B, C, deg, absolute (after offsets)
    scale: float = 1.0                  # mm per program unit (25.4 under G20)
    metric: bool = True
    incremental: bool = False           # G91
    arc_incremental: bool = True        # G91.1 is LinuxCNC's default
    feed_mode: int = 940                # G93 / G94 / G95, times 10
    feed: float = 0.0                   # F in program units (per minute / inverse time)
    feed_mm_min: float = 0.0            # F as a length rate, mm/min
    speed: float = 0.0                  # S, rpm
    spindle_dir: int = 0                # 1 = M3, -1 = M4, 0 = stopped
    tool: int = 0                       # in the spindle
    selected_tool: int = 0
    plane: int = 17
    motion: int = 800                   # G80: no motion mode at start, like LinuxCNC
    path_mode: int = canon.BLEND
    blend_tol: float = math.nan         # G64 P, mm
    naive_tol: float = math.nan         # G64 Q, else P (LinuxCNC's naive-CAM tolerance), mm
    retract_old_z: bool = False         # G99 (R plane) is LinuxCNC's default
    cs: int = 0                         # coordinate system index: 0 = G54 .. 8 = G59.3
    origins: list = field(default_factory=lambda: [[0.0, 0.0, 0.0, 0.0] for _ in range(9)])
    g92: list = field(default_factory=_xyz)          # G92/G52 offset in effect
    g92_stored: list = field(default_factory=_xyz)   # #5211-#5213
    g92_enabled: bool = False
    tlo: list = field(default_factory=_xyz)          # tool length offset (X, Y, Z)
    g28: list = field(default_factory=_xyz)
    g30: list = field(default_factory=_xyz)
    # the A, B, C (deg) of the same: G5x origins, G92/G52 offset and its stored copy, G28/G30
    origins_abc: list = field(default_factory=lambda: [[0.0, 0.0, 0.0] for _ in range(9)])
    g92_abc: list = field(default_factory=_xyz)
    g92_abc_stored: list = field(default_factory=_xyz)
    g28_abc: list = field(default_factory=_xyz)
    g30_abc: list = field(default_factory=_xyz)
    cycle_r: float | None = None        # sticky canned-cycle words, program units
    cycle_z: float | None = None
    cycle_p: float = 0.0
    cycle_q: float | None = None
    cycle_series_z: float | None = None  # normal coordinate where the cycle series began
    value: float = 0.0                  # what the last subroutine returned (#<_value>)
    value_returned: float = 0.0
    line_no: int = 0                    # line being executed, in file ``file_index``
    file_index: int = 0
    ended: bool = False
    # tool number -> [z offset, diameter, x offset, y offset], mm
    tools: dict = field(default_factory=dict)
    m70_saved: dict | None = None       # modal state saved by M70
    # cutter radius compensation (G40/G41/G42, ``comp``): LinuxCNC's cutter_comp_* fields
    comp_side: int = 0                  # 0 = off (G40), comp.LEFT (G41), comp.RIGHT (G42)
    comp_radius: float = 0.0            # mm, >= 0 (a negative D swaps the side)
    comp_first_move: bool = True        # the next move is the entry move
    comp_programmed: list = field(default_factory=_xyz)   # programmed point, program frame, mm
    arc_not_allowed: bool = False       # the move after G40 must be straight
    # where the records' path really ends when it differs from ``pos`` (under compensation
    # ``pos`` is the compensated point LinuxCNC computes from; a later corner can still move
    # the queued move's end): the next record starts there; None = at ``pos``
    path_pos: list | None = None
    # the frame of the last motion (G5x origin xyz, tool offset xyz, XY rotation): rs274's canon
    # layer keeps its position as that motion printed it, moved only by later G5x/G92 changes,
    # and a probe starts from there (gcode.probe)
    motion_frame: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    # -- frames: program <-> absolute ---------------------------------------------------------
    def rotation(self):
        """(cos, sin) of the active coordinate system's XY rotation."""
        return frames.xy_rotation(self.origins[self.cs][3])

    def to_abs(self, p):
        return list(frames.to_absolute(p[0], p[1], p[2], self.origins[self.cs], self.rotation(), self.tlo, self.g92))

    def to_abs_rows(self, p: np.ndarray) -> np.ndarray:
        """``to_abs`` of every row of an (n, 3) array (the fast path's runs)."""
        return np.column_stack(frames.to_absolute(p[:, 0], p[:, 1], p[:, 2], self.origins[self.cs], self.rotation(), self.tlo, self.g92))

    def to_prog(self, a):
        return list(frames.to_program(a[0], a[1], a[2], self.origins[self.cs], self.rotation(), self.tlo, self.g92))

    def frame(self) -> tuple:
        """(G5x origin xyz, tool offset xyz, XY rotation) in force: ``motion_frame``'s shape."""
        o, t = self.origins[self.cs], self.tlo
        return (o[0], o[1], o[2], t[0], t[1], t[2], o[3])

    def abc_offset(self) -> tuple:
        """The A, B, C of program zero (G5x origin + G92/G52), deg: program = absolute - this
        (LinuxCNC applies no rotation and, for an unwrapped axis, no tool offset to them)."""
        o, g = self.origins_abc[self.cs], self.g92_abc
        return (o[0] + g[0], o[1] + g[1], o[2] + g[2])

    def abc_to_prog(self, a) -> list:
        off = self.abc_offset()
        return [a[0] - off[0], a[1] - off[1], a[2] - off[2]]

    def abc_to_abs(self, p) -> list:
        off = self.abc_offset()
        return [p[0] + off[0], p[1] + off[1], p[2] + off[2]]

    def work_offset(self):
        """Program zero in the absolute frame (G5x origin + rotated G92/G52), mm; tool excluded."""
        return frames.work_offset(self.origins[self.cs], self.rotation(), self.g92)

    # -- modal state ----------------------------------------------------------------------------
    def save_modal(self) -> dict:
        return {k: getattr(self, k) for k in MODAL_STATE}

    def restore_modal(self, saved: dict) -> bool:
        """Restore M70/M73-saved state; True when the spindle changed (an event is due)."""
        spindle = (self.spindle_dir, self.speed)
        for k, v in saved.items():
            setattr(self, k, v)
        return (self.spindle_dir, self.speed) != spindle

    def end_of_program_reset(self) -> None:
        # LinuxCNC at M2/M30: G54, G17, G90, G94, M5, G64, feed 0, G80 (offsets kept)
        self.cs = 0
        self.plane = 17
        self.incremental = False
        self.feed_mode = 940
        self.spindle_dir = 0
        self.motion = 10
        self.cycle_series_z = None
        self.path_mode = canon.BLEND
