"""The RS274/NGC interpreter: LinuxCNC's dialect, executed line by line into canonical motions.

State is kept in mm in the absolute frame (LinuxCNC's machine coordinates: program coordinates
plus G92/G52, rotated, plus G5x, plus tool length offset). Each line is executed in the order
LinuxCNC documents (comments, feed mode, F, S, T, M6, spindle, coolant, dwell, plane, units,
cutter compensation, tool length offset, coordinate system, path control, distance mode, retract
mode, G10/G28/G30/G92/G52, motion, stops).
"""
from __future__ import annotations

import math
import os
import re

import numpy as np

from .. import canon
from ..errors import GCodeError
from .lexer import Line, LineReader, MAX_PARAMETER
from .source import SourceFile

INCH_MM = 25.4
# LinuxCNC's G83/G73 retract clearance (G83_RAPID_DELTA): 0.010 inch, 0.254 mm
RAPID_DELTA_MM = 0.254
# absurd coordinates (1e300 ...) are refused rather than carried into the planner
MAX_ABS_VALUE = 1.0e9

# modal groups of G codes (code * 10)
G_GROUP = {}
for _g, _codes in {
    1: (0, 10, 20, 30, 330, 331, 382, 383, 384, 385, 700, 710, 720, 730, 760, 800, 810, 820,
        830, 840, 850, 860, 870, 880, 890),
    2: (170, 180, 190, 171, 181, 191),
    3: (900, 910),
    4: (901, 911),
    5: (930, 940, 950),
    6: (200, 210),
    7: (400, 410, 411, 420, 421),
    8: (430, 431, 432, 490),
    10: (980, 990),
    12: (540, 550, 560, 570, 580, 590, 591, 592, 593),
    13: (610, 611, 640),
    14: (960, 970),
    15: (70, 80),
    0: (40, 100, 280, 281, 300, 301, 520, 530, 920, 921, 922, 923),
}.items():
    for _c in _codes:
        G_GROUP[_c] = _g

M_GROUP = {0: 4, 1: 4, 2: 4, 30: 4, 60: 4, 98: 4, 99: 4, 6: 6, 61: 6, 3: 7, 4: 7, 5: 7, 19: 7,
           7: 8, 8: 8, 9: 8, 48: 9, 49: 9, 50: 9, 51: 9, 52: 9, 53: 9,
           70: 11, 71: 11, 72: 11, 73: 11}
# M70/M72 save and restore these (LinuxCNC's modal state)
MODAL_STATE = ("metric", "scale", "plane", "incremental", "arc_incremental", "feed_mode",
               "feed", "feed_mm_min", "cs", "path_mode", "blend_tol", "naive_tol",
               "retract_old_z", "spindle_dir", "speed")

CYCLES = (730, 810, 820, 830, 840, 850, 860, 870, 880, 890)
OUT_OF_SCOPE_MOTION = {
    330: "G33 spindle-synchronized motion (threading) is not supported",
    331: "G33.1 rigid tapping is not supported",
    700: "lathe cycle G70 is not supported",
    710: "lathe cycle G71 is not supported",
    720: "lathe cycle G72 is not supported",
    760: "lathe threading cycle G76 is not supported",
    382: "G38.2 probing is not supported (no probe on this machine)",
    383: "G38.3 probing is not supported (no probe on this machine)",
    384: "G38.4 probing is not supported (no probe on this machine)",
    385: "G38.5 probing is not supported (no probe on this machine)",
}

AXES = "xyz"
PLANE_AXES = canon.PLANE_AXES   # plane -> (first, second, normal) indices
COORD_NAMES = {0: "G54", 1: "G55", 2: "G56", 3: "G57", 4: "G58", 5: "G59", 6: "G59.1",
               7: "G59.2", 8: "G59.3"}

_OWORD_HEAD = re.compile(r"^/?(?:n[\d.]+)?o(<[^>]*>|\d+|\[)([a-z]*)")


def _fmt_g(code: int) -> str:
    return f"G{code // 10}" if code % 10 == 0 else f"G{code / 10:g}"


def _close_for_oword(text: str) -> str:
    """Cheap close of a line (comments, spaces, case) to recognise O-word headers."""
    if "(" in text:
        text = re.sub(r"\([^)]*\)", "", text)
    return text.split(";", 1)[0].replace(" ", "").replace("\t", "").lower()


class _Frame:
    """A subroutine activation: where to come back to and what it owns."""
    __slots__ = ("name", "source", "return_to", "saved_numbered", "locals", "blocks", "fanuc",
                 "repeats", "start", "iterations", "autorestore")

    def __init__(self, name, source, return_to, saved_numbered):
        self.fanuc = False
        self.autorestore = None
        self.name = name
        self.source = source
        self.return_to = return_to          # (source, (offset, lineno)) of the caller
        self.saved_numbered = saved_numbered
        self.locals: dict[str, float] = {}
        self.blocks: dict = {}             # label -> loop bookkeeping


class Params:
    """Numbered, named and predefined parameters, with LinuxCNC's read rules."""

    def __init__(self, interp):
        self.interp = interp
        self.numbered: dict[int, float] = {}
        self.globals: dict[str, float] = {}

    def get(self, key, reader: LineReader) -> float:
        interp = self.interp
        if isinstance(key, int):
            v = interp.predefined_number(key)
            if v is not None:
                return v
            return self.numbered.get(key, 0.0)
        if key.startswith("_"):
            if key in self.globals:
                return self.globals[key]
            v = interp.predefined_named(key)
            if v is not None:
                return v
            raise reader.error(f"Named parameter #<{key}> not defined")
        loc = interp.frames[-1].locals if interp.frames else interp.main_locals
        if key in loc:
            return loc[key]
        raise reader.error(f"Named parameter #<{key}> not defined")

    def exists(self, name: str) -> bool:
        interp = self.interp
        if name.startswith("_"):
            return name in self.globals or interp.predefined_named(name) is not None
        loc = interp.frames[-1].locals if interp.frames else interp.main_locals
        return name in loc


class Interpreter:
    """Runs one program; ``chunks()`` yields MOTION_DTYPE arrays as the program executes."""

    def __init__(self, source, *, tool_table=None, search_path=(), warn_codes=(),
                 max_loop_iterations=1_000_000, chunk_size=65536, fast_path=True,
                 fast_min_run=16):
        self.path = os.fspath(source)
        self.files: list[str] = []
        self.messages: list[canon.Message] = []
        self.warnings: list[canon.Warning_] = []
        self._zero_axes_warned: set[str] = set()   # A0, B0 ... accepted once with a warning
        self.lines_read = 0
        self.search_path = [os.fspath(p) for p in search_path]
        self.search_path.append(os.path.dirname(os.path.abspath(self.path)))
        self.warn_codes = {self._normalise_code(c) for c in warn_codes}
        self.max_loop_iterations = int(max_loop_iterations)
        self.chunk_size = max(1, int(chunk_size))
        self.fast_path = fast_path
        self.fast_min_run = fast_min_run     # shortest run of plain lines worth numpy
        self.tools: dict[int, list[float]] = {}
        for number, t in (tool_table or {}).items():
            # [z offset, diameter, x offset, y offset], mm
            self.tools[int(number)] = [float(getattr(t, "z_offset_mm", 0.0) or 0.0),
                                       float(getattr(t, "diameter_mm", 0.0) or 0.0),
                                       float(getattr(t, "x_offset_mm", 0.0) or 0.0),
                                       float(getattr(t, "y_offset_mm", 0.0) or 0.0)]
        self.params = Params(self)
        self.main_locals: dict[str, float] = {}
        self.frames: list[_Frame] = []
        self.subs: dict = {}               # name -> (path, (offset, lineno))
        self.main_blocks: dict = {}
        self._labels: dict = {}
        self.out: list[tuple] = []          # records from the full path, in order
        self.out_arrays: list[np.ndarray] = []   # finished arrays (fast path batches)
        self.out_pending = 0
        self._reset_state()

    @staticmethod
    def _normalise_code(code: str) -> str:
        c = str(code).strip().upper().replace(" ", "")
        if len(c) < 2 or c[0] not in "GM":
            raise ValueError(f"warn_codes entries look like 'G12' or 'M100', not {code!r}")
        v = float(c[1:])
        return f"{c[0]}{v:g}"

    # -- machine state ----------------------------------------------------------------------
    def _reset_state(self):
        self.pos = [0.0, 0.0, 0.0]           # absolute frame, mm
        self.scale = 1.0                     # mm per program unit (25.4 under G20)
        self.metric = True
        self.incremental = False
        self.arc_incremental = True          # G91.1 is LinuxCNC's default
        self.feed_mode = 940
        self.feed = 0.0                      # F in program units (per minute / inverse time)
        self.feed_mm_min = 0.0                # F as a length rate, mm/min
        self.speed = 0.0                     # S, rpm
        self.spindle_dir = 0                 # 1 = M3, -1 = M4, 0 = stopped
        self.tool = 0                        # in the spindle
        self.selected_tool = 0
        self.plane = 17
        self.motion = 0 * 0 + 800            # G80: no motion mode at start, like LinuxCNC
        self.path_mode = canon.BLEND
        self.blend_tol = math.nan
        self.naive_tol = math.nan
        self.retract_old_z = False           # G99 (R plane) is LinuxCNC's default
        self.cs = 0                          # G54
        self.origins = [[0.0, 0.0, 0.0, 0.0] for _ in range(9)]   # mm and rotation degrees
        self.g92 = [0.0, 0.0, 0.0]
        self.g92_stored = [0.0, 0.0, 0.0]
        self.g92_enabled = False
        self.tlo = [0.0, 0.0, 0.0]
        self.g28 = [0.0, 0.0, 0.0]
        self.g30 = [0.0, 0.0, 0.0]
        self.cycle_r = None                  # sticky canned-cycle words, program units
        self.cycle_z = None
        self.cycle_p = 0.0
        self.cycle_q = None
        self.cycle_series_z = None           # normal coordinate where the cycle series began
        self.value = 0.0
        self.value_returned = 0.0
        self.line_no = 0
        self.file_index = 0
        self.ended = False

    # -- frames: program <-> absolute ---------------------------------------------------------
    def _rot(self):
        r = self.origins[self.cs][3]
        if r == 0.0:
            return 1.0, 0.0
        a = math.radians(r)
        return math.cos(a), math.sin(a)

    def to_abs(self, p):
        c, s = self._rot()
        x = p[0] + self.g92[0]
        y = p[1] + self.g92[1]
        z = p[2] + self.g92[2]
        o = self.origins[self.cs]
        return [c * x - s * y + o[0] + self.tlo[0], s * x + c * y + o[1] + self.tlo[1],
                z + o[2] + self.tlo[2]]

    def work_offset(self):
        """Program zero in the absolute frame (G5x origin + rotated G92/G52), mm; tool excluded."""
        c, s = self._rot()
        o = self.origins[self.cs]
        g = self.g92
        return (c * g[0] - s * g[1] + o[0], s * g[0] + c * g[1] + o[1], g[2] + o[2])

    def to_prog(self, a):
        c, s = self._rot()
        o = self.origins[self.cs]
        x = a[0] - self.tlo[0] - o[0]
        y = a[1] - self.tlo[1] - o[1]
        z = a[2] - self.tlo[2] - o[2]
        return [c * x + s * y - self.g92[0], -s * x + c * y - self.g92[1], z - self.g92[2]]

    # -- predefined parameters ----------------------------------------------------------------
    def predefined_number(self, k: int):
        if 5420 <= k <= 5428:
            i = k - 5420
            return self.to_prog(self.pos)[i] / self.scale if i < 3 else 0.0
        if k == 5220:
            return float(self.cs + 1)
        if 5021 <= k <= 5029:
            return self.pos[k - 5021] / self.scale if k < 5024 else 0.0
        if 5221 <= k <= 5400 and (k - 5221) % 20 < 10:
            n, i = divmod(k - 5221, 20)
            if n < 9:
                return self.origins[n][3] if i == 9 else (self.origins[n][i] if i < 3 else 0.0)
        if 5161 <= k <= 5169:
            return self.g28[k - 5161] if k < 5164 else 0.0
        if 5181 <= k <= 5189:
            return self.g30[k - 5181] if k < 5184 else 0.0
        if k == 5210:
            return 1.0 if self.g92_enabled else 0.0
        if 5211 <= k <= 5219:
            return self.g92_stored[k - 5211] if k < 5214 else 0.0
        if k == 5400:
            return float(self.tool)
        if 5401 <= k <= 5409:
            # the tool in the spindle's table offsets (LinuxCNC: X and Z; others 0)
            entry = self.tools.get(self.tool)
            if not entry or k > 5403:
                return 0.0
            return entry[{5401: 2, 5402: 3, 5403: 0}[k]] / self.scale
        return None

    def predefined_named(self, name: str):
        p = None
        if name in ("_x", "_y", "_z"):
            p = self.to_prog(self.pos)["xyz".index(name[1])] / self.scale
        elif name in ("_abs_x", "_abs_y", "_abs_z"):
            p = self.pos["xyz".index(name[-1])] / self.scale
        elif name in ("_a", "_b", "_c", "_u", "_v", "_w", "_abs_a", "_abs_b", "_abs_c"):
            p = 0.0
        return p if p is not None else {
            "_line": float(self.line_no),
            "_metric": 1.0 if self.metric else 0.0,
            "_imperial": 0.0 if self.metric else 1.0,
            "_absolute": 0.0 if self.incremental else 1.0,
            "_incremental": 1.0 if self.incremental else 0.0,
            "_inverse_time": 1.0 if self.feed_mode == 930 else 0.0,
            "_units_per_minute": 1.0 if self.feed_mode == 940 else 0.0,
            "_units_per_rev": 1.0 if self.feed_mode == 950 else 0.0,
            "_coord_system": [540, 550, 560, 570, 580, 590, 591, 592, 593][self.cs],
            "_tool_offset": 1.0 if any(self.tlo) else 0.0,
            "_retract_r_plane": 0.0 if self.retract_old_z else 1.0,
            "_retract_old_z": 1.0 if self.retract_old_z else 0.0,
            "_spindle_on": 1.0 if self.spindle_dir else 0.0,
            "_spindle_cw": 1.0 if self.spindle_dir > 0 else 0.0,
            "_vmajor": 2.9, "_vminor": 0.0,   # the LinuxCNC version whose dialect this follows
            "_ccomp": 400.0, "_spindle_rpm_mode": 1.0, "_spindle_css_mode": 0.0,
            "_ijk_absolute_mode": 0.0 if self.arc_incremental else 1.0,
            "_lathe_diameter_mode": 0.0, "_lathe_radius_mode": 1.0, "_mist": 0.0,
            "_flood": 0.0, "_speed_override": 1.0, "_feed_override": 1.0,
            "_adaptive_feed": 0.0, "_feed_hold": 1.0,
            "_speed": self.speed, "_rpm": self.speed,
            "_feed": self.feed if self.feed_mode == 930 else self.feed_mm_min / self.scale,
            "_current_tool": float(self.tool), "_current_pocket": float(self.tool),
            "_selected_tool": float(self.selected_tool),
            "_selected_pocket": float(self.selected_tool),
            "_motion_mode": float(self.motion),
            "_plane": float(self.plane * 10),
            "_value": self.value, "_value_returned": self.value_returned,
            "_call_level": float(len(self.frames)),
            "_remap_level": 0.0,
            "_task": 0.0,
        }.get(name)

    # -- output ---------------------------------------------------------------------------------
    def _emit(self, kind, end, center=(math.nan, math.nan, math.nan), turns=0, feed=math.nan,
              duration=math.nan, path_mode=None, plane=None):
        start = self.pos
        for v in end:
            if not (-MAX_ABS_VALUE < v < MAX_ABS_VALUE):
                raise self.error("Coordinate out of range (more than 1e9 mm)")
        self.out.append((kind, self.file_index, self.line_no, (start[0], start[1], start[2]),
                         (end[0], end[1], end[2]), tuple(center),
                         self.plane if plane is None else plane, turns, feed, duration,
                         self.path_mode if path_mode is None else path_mode, self.blend_tol,
                         self.naive_tol, self.spindle_dir * self.speed, self.tool,
                         (self.tlo[0], self.tlo[1], self.tlo[2]), self.work_offset(),
                         self.origins[self.cs][3]))
        self.pos = list(end)

    def _event(self, kind, duration=math.nan):
        p = tuple(self.pos)
        self.out.append((kind, self.file_index, self.line_no, p, p,
                         (math.nan, math.nan, math.nan), self.plane, 0, math.nan, duration,
                         self.path_mode, self.blend_tol, self.naive_tol,
                         self.spindle_dir * self.speed, self.tool, tuple(self.tlo),
                         self.work_offset(), self.origins[self.cs][3]))

    def error(self, message, column=None):
        return GCodeError(message, file=self.files[self.file_index] if self.files else self.path,
                          line=self.line_no or None, column=column)

    def warn(self, text):
        self.warnings.append(canon.Warning_(self.file_index, self.line_no, text))

    # -- running ---------------------------------------------------------------------------------
    def chunks(self):
        """Execute the program, yielding motion arrays of at most ``chunk_size`` records. On a
        G-code error, the records before it are yielded, then the error is raised."""
        main = self._open(self.path)
        self.source = main
        self.reader = LineReader(self.params, main.path)
        fast = None
        if self.fast_path:
            from .fastpath import FastPath
            fast = FastPath(self, self.fast_min_run)
        percent_mode = False
        first_line = True
        any_line = False
        try:
            while not self.ended:
                if fast is not None and any_line and fast.bulk():
                    if len(self.out) + self.out_pending >= self.chunk_size:
                        yield from self._drain(final=False)
                    continue
                self._line_start = self.source.tell()
                text = self.source.readline()
                if text is None:
                    if self.frames:
                        raise self.error(f"File ended inside subroutine o<{self.frames[-1].name}>")
                    if self.source is not main:
                        raise self.error("File ended unexpectedly")
                    if not any_line:
                        self.line_no = 1
                        raise self.error("Empty program: the file holds no G-code")
                    if percent_mode:
                        self.warn("File ended with no closing percent sign (warning only)")
                    else:
                        self.warn("File ended with no percent sign or program end (M2/M30); "
                                  "LinuxCNC would refuse this program (warning only)")
                    self._end_program(emit=False)
                    break
                self.lines_read += 1
                self.line_no = self.source.lineno
                self.file_index = self.source.index
                stripped = text.strip()
                if first_line and self.source is main:
                    if not stripped:
                        continue
                    first_line = False
                    if stripped.startswith("%"):
                        percent_mode = True
                        self.warn("Program is delimited by '%' lines (accepted)")
                        continue
                elif stripped.startswith("%") and self.source is main and not self.frames:
                    if not percent_mode:
                        raise self.error("Percent sign '%' found in the middle of the program")
                    self._end_program(emit=False)
                    break
                any_line = any_line or bool(stripped)
                self.execute_text(text)
                if len(self.out) + self.out_pending >= self.chunk_size:
                    yield from self._drain(final=False)
        except GCodeError:
            # what ran before the error comes out first, as rs274 prints it, then the error
            yield from self._drain(final=True)
            raise
        finally:
            for f in self._open_files.values():
                f.close()
        yield from self._drain(final=True)

    def add_records(self, arr: np.ndarray) -> None:
        """Append finished records (fast path) after those already queued."""
        if self.out:
            self.out_arrays.append(np.array(self.out, dtype=canon.MOTION_DTYPE))
            self.out = []
        self.out_arrays.append(arr)
        self.out_pending += len(arr)

    def _drain(self, final: bool):
        """Yield queued records in chunks of at most chunk_size; keep a short tail unless final."""
        if self.out:
            self.out_arrays.append(np.array(self.out, dtype=canon.MOTION_DTYPE))
            self.out = []
        if not self.out_arrays:
            return
        allrec = self.out_arrays[0] if len(self.out_arrays) == 1 else \
            np.concatenate(self.out_arrays)
        self.out_arrays = []
        self.out_pending = 0
        n = self.chunk_size
        i = 0
        while len(allrec) - i >= n or (final and i < len(allrec)):
            yield allrec[i:i + n]
            i += n
        if i < len(allrec):
            self.out_arrays = [allrec[i:]]
            self.out_pending = len(allrec) - i

    def _open(self, path):
        path = os.fspath(path)
        if not hasattr(self, "_open_files"):
            self._open_files = {}
        key = os.path.abspath(path)
        if key in self._open_files:
            return self._open_files[key]
        src = SourceFile(path, len(self.files))
        self.files.append(path)
        self._open_files[key] = src
        return src

    def _end_program(self, emit=True):
        if emit:
            self._event(canon.END)
        self.ended = True

    # -- one line ----------------------------------------------------------------------------------
    def execute_text(self, text: str):
        line = self.reader.read(text, self.line_no)
        if line.block_delete:
            return
        self._apply_assignments_later = line.assignments
        if line.oword is not None:
            self._messages(line)
            self._assign(line)
            self._oword(line)
            return
        self._messages(line)
        self._assign(line)
        self.execute(line)

    def _assign(self, line: Line):
        for key, value in line.assignments:
            if isinstance(key, int):
                if 5161 <= key <= 5400 or 5420 <= key <= 5428 or key == 5400:
                    if self.predefined_number(key) is not None and not (5161 <= key <= 5390):
                        raise self.error(f"Cannot set read-only parameter #{key}")
                    self._set_offset_param(key, value)
                else:
                    self.params.numbered[key] = value
            else:
                if key.startswith("_"):
                    if self.predefined_named(key) is not None and key not in self.params.globals:
                        raise self.error(f"Cannot set read-only parameter #<{key}>")
                    self.params.globals[key] = value
                else:
                    loc = self.frames[-1].locals if self.frames else self.main_locals
                    loc[key] = value

    def _set_offset_param(self, key, value):
        """Writing #5161.. #5390 changes the stored position/offset it backs (mm)."""
        if 5161 <= key <= 5163:
            self.g28[key - 5161] = value
        elif 5181 <= key <= 5183:
            self.g30[key - 5181] = value
        elif 5211 <= key <= 5213:
            self.g92_stored[key - 5211] = value
        elif 5221 <= key <= 5400 and (key - 5221) % 20 < 10:
            n, i = divmod(key - 5221, 20)
            if n < 9 and (i < 3 or i == 9):
                self.origins[n][3 if i == 9 else i] = value
        else:
            self.params.numbered[key] = value

    def _messages(self, line: Line):
        for body in line.comments:
            low = body.lstrip().lower()
            if low.startswith("abort,"):
                raise self.error(self._substitute(body.lstrip()[6:]))
            for kind in ("msg", "debug", "print"):
                if low.startswith(kind + ","):
                    txt = body.lstrip()[len(kind) + 1:]
                    if kind != "msg":
                        txt = self._substitute(txt)
                    self.messages.append(canon.Message(self.file_index, self.line_no,
                                                       kind.upper(), txt))
                    break

    _PARAM_IN_TEXT = re.compile(r"%(?:d|l?f|\.(\d)l?f) ?|#(<[^>]+>|\d+)")

    def _substitute(self, txt):
        """Parameter values into a message, with LinuxCNC's %d, %f (4 decimals), %.Nf."""
        fmt = [".6f"]

        def repl(m):
            g = m.group(2)
            if g is None:   # a format for the parameters that follow
                spec = m.group(0).strip()
                fmt[0] = "d" if spec == "%d" else (f".{m.group(1)}f" if m.group(1) else ".4f")
                return ""
            key = g[1:-1].replace(" ", "").lower() if g.startswith("<") else int(g)
            try:
                if isinstance(key, int) and not 1 <= key <= MAX_PARAMETER:
                    return m.group(0)
                v = self.params.get(key, self.reader)
            except GCodeError:
                return "######"
            if abs(v) < 5e-7:
                v = 0.0        # no "-0.000000" from rounding noise
            return str(int(round(v))) if fmt[0] == "d" else format(v, fmt[0])
        return self._PARAM_IN_TEXT.sub(repl, txt)

    # -- codes on the line -------------------------------------------------------------------------
    def _check_codes(self, line: Line):
        groups = {}
        for g in line.gcodes:
            if g not in G_GROUP:
                name = _fmt_g(g)
                if g in (50, 51, 52, 53):
                    raise self.error(f"{name} splines (NURBS/cubic/quadratic) are not supported")
                if name in self.warn_codes:
                    self.warn(f"Unknown g code {name} ignored (downgraded by warn_codes)")
                    continue
                raise self.error(f"Unknown g code used: {name}")
            grp = G_GROUP[g]
            if grp in groups:
                # as LinuxCNC: G80 may share a line with one other code of its group (CAM
                # headers write "G0 G17 G40 G49 G80 G90"); the G80 is then ignored
                if g == 800:
                    continue
                if groups[grp] != 800 and not (grp == 0 and {groups[grp], g} <= {530, 40}):
                    raise self.error("Two G codes used from same modal group")
            groups[grp] = g
        g0 = [g for g in line.gcodes if G_GROUP.get(g) == 0]
        mgroups = {}
        ms = []
        for m in line.mcodes:
            if m not in M_GROUP:
                if f"M{m}" in self.warn_codes:
                    self.warn(f"Unknown m code M{m} ignored (downgraded by warn_codes)")
                    continue
                raise self.error(f"Unknown m code used: M{m}")
            grp = M_GROUP[m]
            if grp in mgroups and grp != 8:
                raise self.error("Two M codes used from same modal group")
            mgroups[grp] = m
            ms.append(m)
        return groups, g0, mgroups, ms

    def execute(self, line: Line):
        groups, g0, mgroups, ms = self._check_codes(line)
        w = line.words
        for letter, v in w.items():
            if not (-MAX_ABS_VALUE < v < MAX_ABS_VALUE):
                raise self.error(f"{letter.upper()} value {v:g} is out of range")
        motion_code = groups.get(1)
        axis_given = any(a in w for a in "xyz@^")
        g0_axis = [g for g in g0 if g in (100, 280, 300, 520, 920)]
        rotary = [a for a in "abcuvw" if a in w]
        if rotary:
            active = motion_code if motion_code is not None else self.motion
            if active in CYCLES:
                raise self.error(f"Cannot put an {rotary[0]} in canned cycle")
            moving = [a for a in rotary if w[a] != 0.0]
            if moving:
                raise self.error(f"{moving[0].upper()} axis word: this machine has only X, Y and Z "
                                 "axes")
            # posts for 4-axis mills write A0 in every header and G28 line: an axis that stays
            # at zero is no motion, so it is dropped (with a warning, once per letter)
            for a in rotary:
                del w[a]
                if a not in self._zero_axes_warned:
                    self._zero_axes_warned.add(a)
                    self.warn(f"{a.upper()}0 ignored: this machine has no {a.upper()} axis")
        if motion_code is not None and g0_axis and axis_given and motion_code != 800:
            raise self.error("Cannot use two G codes that both use axis values")
        if 40 in g0 and 530 in g0:
            raise self.error("G53 may only be used with G0 or G1")
        # which modal motion applies to axis words on this line
        if motion_code is None and axis_given and not g0_axis and groups.get(8) != 431:
            if self.motion == 800:
                raise self.error("Cannot use axis values without a g code that uses them")
            motion_code_eff = self.motion
        else:
            motion_code_eff = motion_code
        if motion_code == 800 and axis_given and not g0_axis:
            raise self.error("Cannot use axis values with G80")
        if motion_code in OUT_OF_SCOPE_MOTION:
            if 382 <= motion_code <= 385 and not axis_given:
                raise self.error("All axes missing with motion code")
            raise self.error(OUT_OF_SCOPE_MOTION[motion_code])
        if 15 in groups:
            raise self.error(f"{_fmt_g(groups[15])} lathe diameter/radius mode is not supported")
        self._check_unused(line, groups, g0, ms, motion_code_eff)
        if 19 in ms and 640 in line.gcodes and "r" in w:
            raise self.error("R word is ambiguous on a line with both G64 and M19 - use "
                             "separate lines")
        # 2. feed mode; 3. F; 4. S
        if 5 in groups:
            self.feed_mode = groups[5]
        if self.feed_mode == 930 and "f" not in w and motion_code_eff in (10, 20, 30) \
                and (axis_given or motion_code_eff in (20, 30)):
            raise self.error("F word missing with inverse time " +
                             ("g1 move" if motion_code_eff == 10 else "arc move"))
        if "f" in w:
            if w["f"] < 0:
                raise self.error("Negative F word used")
            self.feed = w["f"]
            # a rate is a length per minute: it keeps its size across G20/G21, as in LinuxCNC
            self.feed_mm_min = w["f"] * self.scale
        if "s" in w:
            if w["s"] < 0:
                raise self.error("Negative spindle speed used")
            if w["s"] != self.speed:
                self.speed = w["s"]
                if self.spindle_dir:
                    self._event(canon.SPINDLE)
        # 5. T select
        if "t" in w:
            t = w["t"]
            if t < 0 or t != int(t):
                raise self.error("Negative tool id used" if t < 0 else "Tool number not an integer")
            if self.tools and int(t) and int(t) not in self.tools:
                raise self.error(f"Requested tool {int(t)} not found in the tool table")
            self.selected_tool = int(t)
        # 6. tool change
        if mgroups.get(6) == 6:
            if self.spindle_dir:
                self.spindle_dir = 0
                self._event(canon.SPINDLE)
            self.tool = self.selected_tool
            self._event(canon.TOOL_CHANGE)
        elif mgroups.get(6) == 61:
            if "q" not in w:
                raise self.error("Need Q word to specify tool number with M61")
            q = w["q"]
            if q < 0 or q != int(q):
                raise self.error("Q word with M61 must be a tool number")
            self.tool = self.selected_tool = int(q)
            self._event(canon.TOOL_CHANGE)
        # 7. spindle
        sp = mgroups.get(7)
        if sp in (3, 4, 5, 19):
            new_dir = {3: 1, 4: -1, 5: 0, 19: 0}[sp]
            if new_dir != self.spindle_dir:
                self.spindle_dir = new_dir
                self._event(canon.SPINDLE)
        # 8. coolant, 9. overrides: no effect on the motion stream
        # 10. dwell
        if 40 in g0:
            if "p" not in w:
                raise self.error("Dwell time P word missing with G4")
            if w["p"] < 0:
                raise self.error("Dwell time is negative")
            self._event(canon.DWELL, duration=w["p"])
        # 11. plane, 12. units
        if 2 in groups:
            if groups[2] % 10:
                raise self.error("UVW planes (G17.1/G18.1/G19.1) are not supported")
            self.plane = groups[2] // 10
        if 6 in groups:
            self.metric = groups[6] == 210
            self.scale = 1.0 if self.metric else INCH_MM
        # 13. cutter radius compensation
        if 7 in groups:
            if groups[7] != 400:
                raise self.error(f"Cutter radius compensation ({_fmt_g(groups[7])}) is not "
                                 "supported: program the tool centre path (CAM 'computer' "
                                 "compensation) instead")
        # 14. tool length offset
        if 8 in groups:
            self._tool_length(groups[8], w)
        # 15. coordinate system
        if 12 in groups:
            self.cs = [540, 550, 560, 570, 580, 590, 591, 592, 593].index(groups[12])
        # 16. path control
        if 13 in groups:
            code = groups[13]
            if code == 611:
                self.path_mode = canon.EXACT_STOP
            elif code == 610:
                self.path_mode = canon.EXACT_PATH
            else:
                self.path_mode = canon.BLEND
                p = w.get("p")
                self.blend_tol = math.nan if p is None or p == 0 else p * self.scale
                q = w.get("q")
                self.naive_tol = math.nan if q is None else q * self.scale
        # 17. distance modes, 18. retract mode
        if 3 in groups:
            self.incremental = groups[3] == 910
        if 4 in groups:
            self.arc_incremental = groups[4] == 911
        if 10 in groups:
            self.retract_old_z = groups[10] == 980
        if 14 in groups:
            if groups[14] == 960:
                raise self.error("G96 constant surface speed is not supported")
        if 15 in groups:
            raise self.error(f"{_fmt_g(groups[15])} lathe diameter/radius mode is not supported")
        # 19. G10, G28, G30, G92, G52
        for g in g0:
            if g == 100:
                self._g10(w)
            elif g in (280, 300):
                self._home(g, w)
            elif g in (281, 301):
                (self.g28 if g == 281 else self.g30)[:] = list(self.pos)
            elif g == 920:
                self._g92(w)
            elif g == 921:
                self.g92 = [0.0, 0.0, 0.0]
                self.g92_stored = [0.0, 0.0, 0.0]
                self.g92_enabled = False
            elif g == 922:
                self.g92 = [0.0, 0.0, 0.0]
                self.g92_enabled = False
            elif g == 923:
                self.g92 = list(self.g92_stored)
                self.g92_enabled = True
            elif g == 520:
                for i, a in enumerate(AXES):
                    if a in w:
                        self.g92[i] = w[a] * self.scale
                self.g92_stored = list(self.g92)
                self.g92_enabled = any(self.g92)
        # 20. motion
        if motion_code is not None:
            if motion_code == 870:
                raise self.error("G87 back boring cycle is not supported")
            if motion_code in CYCLES and self.motion != motion_code:
                # a newly programmed cycle does not inherit the previous cycle's words
                self.cycle_q = None
                self.cycle_p = 0.0
            self.motion = motion_code
            if motion_code not in CYCLES:
                self.cycle_series_z = None
            if motion_code == 800:
                self.cycle_r = self.cycle_z = None
        polar = "@" in w or "^" in w
        self._polar_step = None
        if polar:
            if self.incremental and motion_code_eff in CYCLES:
                # each repeat steps in radius and angle about the origin (bolt circles)
                self._polar_step = (w.pop("@", 0.0) * self.scale, w.pop("^", 0.0))
            else:
                self._polar(w)
            axis_given = True
        if motion_code_eff is not None and motion_code_eff != 800 and (
                axis_given or (motion_code is not None and motion_code_eff in (0, 10, 20, 30))):
            if 530 in g0:
                if motion_code_eff not in (0, 10):
                    raise self.error("Must use G0 or G1 with G53")
                if self.incremental:
                    raise self.error("Cannot use G53 incremental")
            if not g0_axis or motion_code is not None:
                self._motion(motion_code_eff, w, 530 in g0)
        # 21. stops
        if 11 in mgroups:
            self._modal_state(mgroups[11])
        stop = mgroups.get(4)
        if stop == 98:
            self._m98(w)
        elif stop == 99:
            self._m99()
        elif stop in (0, 1, 60):
            self._event(canon.PAUSE)
        elif stop in (2, 30):
            self._end_of_program_reset()
            self._end_program()

    def _polar(self, w):
        """LinuxCNC's polar words: @ radius and ^ angle (degrees) in the XY plane."""
        if "x" in w or "y" in w:
            raise self.error("Cannot specify X or Y words with polar coordinates")
        if self.plane != 17:
            raise self.error("Polar coordinates (@ ^) are only available in the XY plane (G17)")
        cur = self.to_prog(self.pos)
        r0 = math.hypot(cur[0], cur[1]) / self.scale
        t0 = math.degrees(math.atan2(cur[1], cur[0]))
        if self.incremental:
            r = r0 + w.pop("@", 0.0)
            t = t0 + w.pop("^", 0.0)
            # expressed as absolute words, so undo the increment applied later
            w["x"] = r * math.cos(math.radians(t)) - cur[0] / self.scale
            w["y"] = r * math.sin(math.radians(t)) - cur[1] / self.scale
        else:
            r = w.pop("@", r0)
            t = w.pop("^", t0)
            w["x"] = r * math.cos(math.radians(t))
            w["y"] = r * math.sin(math.radians(t))

    def _end_of_program_reset(self):
        # LinuxCNC at M2/M30: G54, G17, G90, G94, M5, G64, feed 0, G80 (offsets kept)
        self.cs = 0
        self.plane = 17
        self.incremental = False
        self.feed_mode = 940
        self.spindle_dir = 0
        self.motion = 10
        self.cycle_series_z = None
        self.path_mode = canon.BLEND

    def _check_unused(self, line, groups, g0, ms, motion):
        w = line.words
        codes = set(line.gcodes)
        arc = motion in (20, 30)
        cycle = motion in CYCLES
        uses = {
            "i": arc or motion == 870, "j": arc or motion == 870, "k": arc or motion == 870,
            "r": arc or cycle or 100 in codes or 640 in codes or 19 in ms,
            "p": arc or 40 in codes or 100 in codes or 640 in codes or motion in (820, 860, 880,
                                                                                    890, 830, 730)
            or 19 in ms or 98 in ms,
            "q": 640 in codes or motion in (730, 830) or 61 in ms or 19 in ms,
            "l": 100 in codes or cycle or 98 in ms,
            "h": 430 in codes or 432 in codes or 100 in codes,
            "d": 410 in codes or 420 in codes or 411 in codes or 421 in codes,
            "e": False,
        }
        for letter in w:
            if letter in uses and not uses[letter]:
                raise self.error(f"{letter.upper()} word with no g code that uses it")

    # -- pieces of a line -------------------------------------------------------------------------
    def _tool_length(self, code, w):
        if code == 490:
            self.tlo = [0.0, 0.0, 0.0]
        elif code == 430:
            h = w.get("h", self.tool)
            if h != int(h) or h < 0:
                raise self.error("Negative H word used with G43" if h < 0 else
                                 "H word is not an integer")
            h = int(h)
            if h == 0:
                self.tlo = [0.0, 0.0, 0.0]
            elif h not in self.tools:
                raise self.error(f"Tool {h} not in the tool table (G43 H{h})")
            else:
                self.tlo = [self.tools[h][2], self.tools[h][3], self.tools[h][0]]
        elif code == 431:
            self.tlo = [w.get(a, 0.0) * self.scale for a in AXES]
        elif code == 432:
            h = int(w.get("h", 0))
            if h not in self.tools:
                raise self.error(f"Tool {h} not in the tool table (G43.2 H{h})")
            self.tlo[2] += self.tools[h][0]
            self.tlo[0] += self.tools[h][2]
            self.tlo[1] += self.tools[h][3]

    def _g10(self, w):
        if "l" not in w:
            raise self.error("Line with G10 does not have L1, L10, L11, L2 or L20")
        L = w["l"]
        if "p" not in w:
            raise self.error("P word missing with G10")
        p = w["p"]
        if p != int(p):
            raise self.error("P value not an integer with G10")
        p = int(p)
        if L in (2, 20):
            if not 0 <= p <= 9:
                raise self.error("P value out of range with G10 L2")
            n = self.cs if p == 0 else p - 1
            o = self.origins[n]
            if L == 2:
                for i, a in enumerate(AXES):
                    if a in w:
                        o[i] = w[a] * self.scale
                if "r" in w:
                    o[3] = w["r"]
            else:
                old_cs = self.cs
                self.cs = n
                prog = self.to_prog(self.pos)
                for i, a in enumerate(AXES):
                    if a in w:
                        prog[i] = w[a] * self.scale
                if "r" in w:
                    o[3] = w["r"]
                # origin so that the present point reads the given program coordinates
                c, s = self._rot()
                x, y, z = prog[0] + self.g92[0], prog[1] + self.g92[1], prog[2] + self.g92[2]
                rotated = (c * x - s * y, s * x + c * y, z)
                xy = "x" in w or "y" in w or "r" in w
                for i, a in enumerate(AXES):
                    if a in w or (i < 2 and xy):
                        o[i] = self.pos[i] - self.tlo[i] - rotated[i]
                self.cs = old_cs
        elif L in (1, 10, 11):
            if p < 1:
                raise self.error("P value out of range with G10 L1")
            entry = self.tools.setdefault(p, [0.0, 0.0, 0.0, 0.0])
            slot = {"x": 2, "y": 3, "z": 0}
            if L == 1:
                for a in AXES:
                    if a in w:
                        entry[slot[a]] = w[a] * self.scale
                if "r" in w:
                    entry[1] = 2 * w["r"] * self.scale
            elif L == 10:
                # offsets so that, applied, the present point reads the given program values;
                # offsets are machine-frame vectors, so a rotated system couples X and Y
                # (the other axes keep the values they read with this tool's present offsets)
                active = self.tlo
                self.tlo = [entry[2], entry[3], entry[0]]
                target = self.to_prog(self.pos)
                self.tlo = active
                for i, a in enumerate(AXES):
                    if a in w:
                        target[i] = w[a] * self.scale
                c, sn = self._rot()
                o = self.origins[self.cs]
                x, y = target[0] + self.g92[0], target[1] + self.g92[1]
                rotated = (c * x - sn * y, sn * x + c * y, target[2] + self.g92[2])
                xy = "x" in w or "y" in w
                for i, a in enumerate(AXES):
                    if a in w or (i < 2 and xy and sn != 0.0):
                        entry[slot[a]] = self.pos[i] - o[i] - rotated[i]
                if "r" in w:
                    entry[1] = 2 * w["r"] * self.scale
            else:
                # L11: as L10 but measured in the G59.3 system, ignoring the active one
                o = self.origins[8]
                for i, a in enumerate(AXES):
                    if a in w:
                        entry[slot[a]] = self.pos[i] - o[i] - w[a] * self.scale
                if "r" in w:
                    entry[1] = 2 * w["r"] * self.scale
        else:
            raise self.error("Line with G10 does not have L1, L10, L11, L2 or L20")

    def _g92(self, w):
        if not any(a in w for a in AXES):
            raise self.error("All axes missing with G92")
        cur = self.to_prog(self.pos)
        for i, a in enumerate(AXES):
            if a in w:
                self.g92[i] = cur[i] + self.g92[i] - w[a] * self.scale
        self.g92_stored = list(self.g92)
        self.g92_enabled = True

    def _target(self, w, machine=False):
        """End point in the absolute frame for the axis words on the line."""
        if machine:
            end = list(self.pos)
            for i, a in enumerate(AXES):
                if a in w:
                    end[i] = w[a] * self.scale   # machine coordinates: offsets do not apply
            return end
        prog = self.to_prog(self.pos)
        for i, a in enumerate(AXES):
            if a in w:
                v = w[a] * self.scale
                prog[i] = prog[i] + v if self.incremental else v
        return self.to_abs(prog)

    def _home(self, g, w):
        stored = self.g28 if g == 280 else self.g30
        if any(a in w for a in AXES):
            mid = self._target(w)
            self._emit(canon.RAPID, mid)
            # like LinuxCNC, per axis in the program frame: with an XY rotation the axes not
            # named keep their program coordinate, not their machine one
            end_prog = self.to_prog(self.pos)
            home_prog = self.to_prog(stored)
            for i, a in enumerate(AXES):
                if a in w:
                    end_prog[i] = home_prog[i]
            end = self.to_abs(end_prog)
        else:
            # LinuxCNC still makes the (zero-length) move to the intermediate point
            self._emit(canon.RAPID, list(self.pos))
            end = list(stored)
        self._emit(canon.RAPID, end)

    def _feed_fields(self, name):
        """(feed_mm_s, duration_s) for a feed move; errors as LinuxCNC words them."""
        if self.feed_mode == 930:
            if self.feed <= 0:
                raise self.error(f"Zero F word in inverse time {name} move")
            return math.nan, 60.0 / self.feed
        if self.feed_mm_min <= 0:
            raise self.error(f"Cannot do {name} with zero feed rate" if name == "g1" else
                             "Cannot make arc with zero feed rate")
        if self.feed_mode == 950:
            if self.speed * abs(self.spindle_dir) <= 0:
                raise self.error("Cannot feed with zero spindle speed in feed per rev mode")
            return self.feed_mm_min * self.speed / 60.0, math.nan
        return self.feed_mm_min / 60.0, math.nan

    def _motion(self, code, w, g53):
        if code == 0:
            self._emit(canon.RAPID, self._target(w, g53))
        elif code == 10:
            feed, dur = self._feed_fields("g1")
            self._emit(canon.FEED, self._target(w, g53), feed=feed, duration=dur)
        elif code in (20, 30):
            self._arc(code, w)
        elif code in CYCLES:
            self._cycle(code, w)

    # -- arcs -------------------------------------------------------------------------------------------
    def _arc(self, code, w):
        plane = self.plane
        a1, a2, an = PLANE_AXES[plane]
        L = "xyz"
        offs = {17: ("i", "j"), 18: ("k", "i"), 19: ("j", "k")}[plane]
        if self.origins[self.cs][3] != 0.0 and plane != 17:
            raise self.error("Arcs in G18/G19 are not supported in a rotated coordinate system")
        has_r = "r" in w
        if not has_r and offs[0] not in w and offs[1] not in w:
            if any(k in w for k in "ijk"):
                raise self.error({17: "I and J words missing for arc in XY plane",
                                  18: "I and K words missing for arc in XZ plane",
                                  19: "J and K words missing for arc in YZ plane"}[plane])
            raise self.error("R i j k words all missing for arc")
        if has_r and any(k in w for k in "ijk"):
            raise self.error("Mixed radius-ijk format for arc")
        if not (L[a1] in w or L[a2] in w):
            if has_r:
                raise self.error({17: "X and Y words missing for arc in XY plane",
                                  18: "X and Z words missing for arc in XZ plane",
                                  19: "Y and Z words missing for arc in YZ plane"}[plane])
        feed, dur = self._feed_fields("arc")
        turns_extra = 1
        if "p" in w:
            p = w["p"]
            if p != int(p) or p < 1:
                raise self.error("P word in arc must be a positive integer")
            turns_extra = int(p)
        start_prog = self.to_prog(self.pos)
        end_abs = self._target(w)
        end_prog = self.to_prog(end_abs)
        s1, s2 = start_prog[a1], start_prog[a2]
        e1, e2 = end_prog[a1], end_prog[a2]
        cw = code == 20
        tol_abs = (0.001 * INCH_MM if not self.metric else 0.01) * 2 * math.sqrt(2)
        if has_r:
            r = w["r"] * self.scale
            d = math.hypot(e1 - s1, e2 - s2)
            if d == 0.0:
                raise self.error("Current point same as end point of arc")
            if abs(r) < 1e-12:
                raise self.error("Zero-radius arc")
            half = d / 2.0
            rr = abs(r)
            if rr < half:
                if half - rr > tol_abs:
                    raise self.error("Arc radius too small to reach end point")
                rr = half
            h = math.sqrt(max(rr * rr - half * half, 0.0))
            # centre on the side giving the short arc for R > 0, the long one for R < 0
            mx, my = (s1 + e1) / 2.0, (s2 + e2) / 2.0
            ux, uy = (e1 - s1) / d, (e2 - s2) / d
            side = 1.0 if (cw == (r < 0)) else -1.0   # left of chord for CCW short arcs
            c1 = mx - side * h * uy
            c2 = my + side * h * ux
        else:
            i1 = w.get(offs[0], 0.0) * self.scale
            i2 = w.get(offs[1], 0.0) * self.scale
            if self.arc_incremental:
                c1, c2 = s1 + i1, s2 + i2
            else:
                c1, c2 = i1, i2
            r1 = math.hypot(s1 - c1, s2 - c2)
            r2 = math.hypot(e1 - c1, e2 - c2)
            if r1 < 1e-9 or r2 < 1e-9:
                raise self.error("Zero-radius arc")
            abs_err = abs(r1 - r2)
            rel_err = abs_err / max(r1, r2)
            if abs_err > 100 * tol_abs or (abs_err > tol_abs and rel_err > 0.001):
                u = self.scale
                n1, n2 = L[a1].upper(), L[a2].upper()
                raise self.error(
                    "Radius to end of arc differs from radius to start: "
                    f"start=({n1}{s1 / u:.4f},{n2}{s2 / u:.4f}) "
                    f"center=({n1}{c1 / u:.4f},{n2}{c2 / u:.4f}) "
                    f"end=({n1}{e1 / u:.4f},{n2}{e2 / u:.4f}) "
                    f"r1={r1 / u:.4f} r2={r2 / u:.4f} abs_err={abs_err / u:.4g} "
                    f"rel_err={rel_err * 100:.4f}%")
        centre_prog = list(start_prog)
        centre_prog[a1], centre_prog[a2] = c1, c2
        centre_abs = self.to_abs(centre_prog)
        turns = -turns_extra if cw else turns_extra
        self._emit(canon.ARC, end_abs, center=centre_abs, turns=turns, feed=feed, duration=dur,
                   plane=plane)

    # -- canned cycles ----------------------------------------------------------------------------
    def _cycle(self, code, w):
        plane = self.plane
        a1, a2, an = PLANE_AXES[plane]
        L = "xyz"
        n_letter = L[an]
        if self.feed_mode == 930:
            raise self.error("Cannot use inverse time feed with canned cycles")
        if "r" in w:
            self.cycle_r = w["r"]
        if n_letter in w:
            self.cycle_z = w[n_letter]
        if "p" in w:
            if w["p"] < 0:
                raise self.error("Dwell time is negative")
            self.cycle_p = w["p"]
        if "q" in w:
            self.cycle_q = w["q"]
        if self.cycle_r is None:
            raise self.error("R clearance plane unspecified in canned cycle")
        if self.cycle_z is None:
            raise self.error(f"{n_letter.upper()} value unspecified in canned cycle")
        repeats = w.get("l", 1)
        if repeats != int(repeats) or repeats < 0:
            raise self.error("Cannot do negative repeats")
        repeats = int(repeats)
        if code in (730, 830):
            if self.cycle_q is None:
                raise self.error(f"Q word missing with {_fmt_g(code)}")
            if self.cycle_q <= 0:
                raise self.error("Q word is negative or zero in canned cycle")
        if code in (810, 820, 830, 850, 860, 880, 890, 730):
            self._feed_fields("g1")
        if code == 840:
            self._feed_fields("g1")
        u = self.scale
        prog = self.to_prog(self.pos)
        # LinuxCNC measures "old Z" (G98 retract, incremental R) from where the series of
        # contiguous canned cycles began, not from where the last cycle left the tool
        if self.cycle_series_z is None:
            self.cycle_series_z = prog[an]
        old_cc = self.cycle_series_z
        if self.incremental:
            r = old_cc + (w["r"] * u if "r" in w else self.cycle_r * u)
            cc = r + self.cycle_z * u
            # the same in program units, for the peck arithmetic (see _cycle_body)
            r_u = old_cc / u + (w["r"] if "r" in w else self.cycle_r)
            cc_u = r_u + self.cycle_z
            inc1 = w.get(L[a1], 0.0) * u
            inc2 = w.get(L[a2], 0.0) * u
            aa, bb = prog[a1], prog[a2]
        else:
            r = self.cycle_r * u
            cc = self.cycle_z * u
            r_u, cc_u = self.cycle_r, self.cycle_z
            inc1 = inc2 = 0.0
            aa = w[L[a1]] * u if L[a1] in w else prog[a1]
            bb = w[L[a2]] * u if L[a2] in w else prog[a2]
        if r < cc:
            raise self.error(f"R value less than {n_letter.upper()} value in canned cycle")
        mode = self.path_mode
        self.path_mode = canon.EXACT_PATH
        try:
            if old_cc < r - 1e-9:
                p = self.to_prog(self.pos)
                p[an] = r
                self._emit(canon.RAPID, self.to_abs(p))
                old_cc = r
            clear_cc = old_cc if self.retract_old_z else r
            step = getattr(self, "_polar_step", None)
            for _ in range(repeats):
                aa += inc1
                bb += inc2
                if step is not None:
                    rad = math.hypot(aa, bb) + step[0]
                    ang = math.atan2(bb, aa) + math.radians(step[1])
                    aa, bb = rad * math.cos(ang), rad * math.sin(ang)

                def at(c, aa=aa, bb=bb):
                    p = [0.0, 0.0, 0.0]
                    p[a1], p[a2], p[an] = aa, bb, c
                    return self.to_abs(p)
                here = self.to_prog(self.pos)[an]
                self._emit(canon.RAPID, at(here))
                if abs(here - r) > 1e-9:     # (offsets make exact equality unreliable)
                    self._emit(canon.RAPID, at(r))
                self._cycle_body(code, at, r, cc, clear_cc, r_u, cc_u)
        finally:
            self.path_mode = mode

    def _cycle_body(self, code, at, r, cc, clear_cc, r_u, cc_u):
        feed, dur = self._feed_fields("g1") if code != 840 else self._feed_fields("g1")
        u = self.scale

        def feed_to(c):
            self._emit(canon.FEED, at(c), feed=feed, duration=dur)

        def rapid_to(c):
            self._emit(canon.RAPID, at(c))

        def spindle(direction):
            self.spindle_dir = direction
            self._event(canon.SPINDLE)

        if code == 810:
            feed_to(cc)
            rapid_to(clear_cc)
        elif code == 820:
            feed_to(cc)
            self._event(canon.DWELL, duration=self.cycle_p)
            rapid_to(clear_cc)
        elif code in (730, 830):
            rapid_delta = RAPID_DELTA_MM
            # pecks computed as LinuxCNC does, in program units by repeated subtraction, so
            # the number of pecks is the same even where the last one lands on the bottom
            delta_u = self.cycle_q
            depth_u = r_u - delta_u
            while depth_u > cc_u:
                feed_to(depth_u * u)
                if code == 830:
                    rapid_to(r)
                rapid_to(depth_u * u + rapid_delta)
                depth_u -= delta_u
            feed_to(cc)
            rapid_to(clear_cc)
        elif code == 840:
            if not self.spindle_dir:
                raise self.error("Spindle not turning in g84")
            direction = self.spindle_dir
            feed_to(cc)
            spindle(-direction)
            feed_to(clear_cc)
            spindle(direction)
        elif code == 850:
            feed_to(cc)
            feed_to(r)
            rapid_to(clear_cc)
        elif code == 860:
            if not self.spindle_dir:
                raise self.error("Spindle not turning in g86")
            direction = self.spindle_dir
            feed_to(cc)
            self._event(canon.DWELL, duration=self.cycle_p)
            spindle(0)
            rapid_to(clear_cc)
            spindle(direction)
        elif code == 880:
            if not self.spindle_dir:
                raise self.error("Spindle not turning in g88")
            direction = self.spindle_dir
            feed_to(cc)
            self._event(canon.DWELL, duration=self.cycle_p)
            spindle(0)
            # LinuxCNC stops the program here for the operator to retract by hand; the stream
            # shows that retract as a rapid to the clear plane so positions stay continuous
            self._event(canon.PAUSE)
            rapid_to(clear_cc)
            spindle(direction)
        elif code == 890:
            feed_to(cc)
            self._event(canon.DWELL, duration=self.cycle_p)
            feed_to(clear_cc)

    # -- O-words -------------------------------------------------------------------------------
    def _blocks(self):
        return self.frames[-1].blocks if self.frames else self.main_blocks

    def _oword(self, line: Line):
        label, kw, args = line.oword
        key = label
        if kw == "fanuc":
            # a bare O-number line: a program title in the flow, the start of a Fanuc-style
            # subroutine for M98 P<number>
            self.subs.setdefault(("fanuc", key), (self.source.path, self.source.tell()))
            return
        if kw == "sub":
            if self.frames:
                raise self.error("Nested subroutine definition")
            self.subs[key] = (self.source.path, self.source.tell())
            self._skip_to(key, ("endsub",), defining_sub=True)
            return
        if kw in ("endsub", "return") and self.frames and self.frames[-1].fanuc:
            raise self.error("Fanuc 'O....' subroutine definition must end with 'M99'")
        if kw == "return" and self.frames:
            # LinuxCNC accepts a return labelled like an enclosing block of the subroutine
            self._return(args)
            return
        if kw in ("endsub", "return"):
            if not self.frames or self.frames[-1].name != key:
                if not self.frames:
                    raise self.error(f"{kw} o<{key}> outside a subroutine"
                                     if kw == "return" else
                                     f"o<{key}> endsub without a matching sub")
                raise self.error(f"{kw} label o<{key}> does not match the running subroutine "
                                 f"o<{self.frames[-1].name}>")
            self._return(args)
            return
        if kw == "call":
            self._call(key, args)
            return
        blocks = self._blocks()
        if kw in ("if", "while", "do", "repeat"):
            self._check_label_unique(key, kw, line)
        if kw == "if":
            if args[0] != 0.0:
                blocks[("if", key)] = True          # a branch is being taken
            else:
                self._skip_if(key)
            return
        if kw in ("elseif", "else"):
            # reached after a taken branch: skip to endif
            self._skip_to(key, ("endif",))
            return
        if kw == "endif":
            return
        if kw == "do":
            blocks[("loop", key)] = ["do", self.source.tell(), self.line_no, 0]
            return
        if kw == "while":
            loop = blocks.get(("loop", key))
            if loop is not None and loop[0] == "do":
                if args[0] != 0.0:
                    self._loop_back(loop, key)
                else:
                    del blocks[("loop", key)]
                return
            if args[0] != 0.0:
                if loop is None or loop[0] != "while":
                    blocks[("loop", key)] = ["while", self._line_start, self.line_no, 0]
                return
            blocks.pop(("loop", key), None)
            self._skip_to(key, ("endwhile",))
            return
        if kw == "endwhile":
            loop = blocks.get(("loop", key))
            if loop is None or loop[0] != "while":
                raise self.error(f"endwhile o<{key}> without a matching while")
            self._loop_back(loop, key, to_start=True)
            return
        if kw == "repeat":
            n = int(round(args[0]))
            if n <= 0:
                self._skip_to(key, ("endrepeat",))
                return
            blocks[("loop", key)] = ["repeat", self.source.tell(), self.line_no, 0, n]
            return
        if kw == "endrepeat":
            loop = blocks.get(("loop", key))
            if loop is None or loop[0] != "repeat":
                raise self.error(f"endrepeat o<{key}> without a matching repeat")
            loop[4] -= 1
            if loop[4] > 0:
                self._loop_back(loop, key)
            else:
                del blocks[("loop", key)]
            return
        if kw == "break":
            loop = blocks.pop(("loop", key), None)
            if loop is None:
                raise self.error(f"break o<{key}> outside a loop with that label")
            end = {"while": ("endwhile",), "repeat": ("endrepeat",), "do": ("while",)}[loop[0]]
            self._skip_to(key, end)
            return
        if kw == "continue":
            loop = blocks.get(("loop", key))
            if loop is None:
                raise self.error(f"continue o<{key}> outside a loop with that label")
            if loop[0] == "repeat":
                loop[4] -= 1
                if loop[4] <= 0:
                    del blocks[("loop", key)]
                    self._skip_to(key, ("endrepeat",))
                    return
            self._loop_back(loop, key, to_start=(loop[0] == "while"))
            return
        raise self.error(f"Unknown o-word keyword {kw}")

    def _check_label_unique(self, key, kw, line):
        """LinuxCNC: a label opens one block only, within a file and subroutine."""
        scope = (self.source.path, self.frames[-1].name if self.frames else None, key)
        seen = self._labels.setdefault(scope, (self.line_no, kw))
        if seen[0] != self.line_no:
            loop = self._blocks().get(("loop", key))
            if kw == "while" and loop is not None and loop[0] == "do":
                return    # the closing while of a do loop
            raise self.error(f"duplicate O-word label: '{line.text.strip()}' - defined in "
                             f"line {seen[0]}")

    def _loop_back(self, loop, key, to_start=False):
        loop[3] += 1
        if loop[3] > self.max_loop_iterations:
            raise self.error(f"Loop o<{key}> ran more than {self.max_loop_iterations} times "
                             "(runaway loop? see max_loop_iterations)")
        self.source.seek(loop[1])

    def _skip_if(self, key):
        """Condition false: find the next elseif/else/endif with this label and act on it."""
        while True:
            kw, line = self._skip_to(key, ("elseif", "else", "endif"), want_line=True)
            if kw == "elseif":
                lab, _, args = line.oword
                if args[0] != 0.0:
                    return
                continue
            return

    def _skip_to(self, key, keywords, defining_sub=False, want_line=False):
        """Read lines without executing until an O-word with this label and keyword."""
        start_line = self.line_no
        while True:
            self._line_start = self.source.tell()
            text = self.source.readline()
            if text is None:
                self.line_no = start_line
                if defining_sub:
                    raise self.error(f"File ended inside the definition of o<{key}> sub")
                raise self.error(f"File ended while looking for o<{key}> "
                                 f"{'/'.join(keywords)}")
            self.lines_read += 1
            self.line_no = self.source.lineno
            closed = _close_for_oword(text)
            m = _OWORD_HEAD.match(closed)
            if not m:
                continue
            lab_txt, kw = m.group(1), m.group(2)
            if defining_sub and kw == "sub":
                raise self.error("Nested subroutine definition")
            if lab_txt == "[":
                continue
            lab = lab_txt[1:-1] if lab_txt.startswith("<") else int(lab_txt)
            if lab != key or kw not in keywords:
                continue
            if want_line:
                line = self.reader.read(text, self.line_no) if kw == "elseif" else None
                return kw, line
            return kw

    def _find_sub(self, key):
        if key in self.subs:
            return self.subs[key]
        # a sub defined further down the current file (LinuxCNC allows subs after main)
        here = self.source.tell()
        line_no = self.line_no
        found = None
        while True:
            text = self.source.readline()
            if text is None:
                break
            m = _OWORD_HEAD.match(_close_for_oword(text))
            if m and m.group(2) in ("sub", ""):
                lab_txt = m.group(1)
                lab = lab_txt[1:-1] if lab_txt.startswith("<") else (
                    int(lab_txt) if lab_txt.isdigit() else None)
                if lab == key:
                    found = (self.source.path, self.source.tell(), m.group(2))
                    break
        self.source.seek(here)
        self.line_no = line_no
        if found:
            if found[2] == "":
                raise self.error("Fanuc 'O....' subroutine must be called with 'M98'")
            return found[:2]
        # a file NAME.ngc on the search path holding the subroutine
        for d in self.search_path:
            p = os.path.join(d, f"{key}.ngc")
            if not os.path.isfile(p):
                continue
            src = self._open(p)
            src.seek((3 if src.offset == 3 or open(p, "rb").read(3) == b"\xef\xbb\xbf" else 0, 0))
            while True:
                text = src.readline()
                if text is None:
                    break
                m = _OWORD_HEAD.match(_close_for_oword(text))
                if m and m.group(2) == "sub":
                    lab_txt = m.group(1)
                    lab = lab_txt[1:-1] if lab_txt.startswith("<") else lab_txt
                    if str(lab) == str(key):
                        found = (src.path, src.tell())
                        break
            if found:
                self.subs[key] = found
                return found
            raise self.error(f"File {p} does not define o<{key}> sub")
        return None

    def _modal_state(self, m):
        if m == 70:
            self._saved_state = {k: getattr(self, k) for k in MODAL_STATE}
        elif m == 71:
            self._saved_state = None
        elif m == 73:
            if not self.frames:
                raise self.error("M73 may only be used inside a subroutine")
            self.frames[-1].autorestore = {k: getattr(self, k) for k in MODAL_STATE}
        elif m == 72:
            saved = getattr(self, "_saved_state", None)
            if saved is None:
                raise self.error("Cannot restore modal state: no state saved with M70")
            self._restore_state(saved)

    def _restore_state(self, saved):
        spindle = (self.spindle_dir, self.speed)
        for k, v in saved.items():
            setattr(self, k, v)
        if (self.spindle_dir, self.speed) != spindle:
            self._event(canon.SPINDLE)

    def _find_fanuc(self, key):
        """Location after the bare 'O<key>' line, searching forward in the current file."""
        if ("fanuc", key) in self.subs:
            return self.subs[("fanuc", key)]
        here, line_no = self.source.tell(), self.line_no
        found = kind = None
        while True:
            text = self.source.readline()
            if text is None:
                break
            m = _OWORD_HEAD.match(_close_for_oword(text))
            if m and m.group(1).isdigit() and int(m.group(1)) == key and \
                    m.group(2) in ("", "sub"):
                found, kind = (self.source.path, self.source.tell()), m.group(2)
                break
        self.source.seek(here)
        self.line_no = line_no
        if found is None:
            raise self.error(f"Failed to find sub 'O{key}' before EOF")
        if kind == "sub":
            raise self.error("'O.... sub' subroutine must be called with 'O.... call'")
        self.subs[("fanuc", key)] = found
        return found

    def _m98(self, w):
        if "p" not in w:
            raise self.error("Found 'm98' code with no P-word")
        p = w["p"]
        if p != int(p) or p < 0:
            raise self.error("M98 P-word must be a program number")
        repeats = w.get("l", 1)
        if repeats != int(repeats) or repeats < 0:
            raise self.error("M98 L-word must be a non-negative repeat count")
        if repeats == 0:
            return
        if len(self.frames) >= 64:
            raise self.error("Too many nested subroutine calls (more than 64)")
        path, pos = self._find_fanuc(int(p))
        # Fanuc-style: parameters are global, nothing saved or restored
        frame = _Frame(("fanuc", int(p)), None, (self.source, self.source.tell()), {})
        frame.fanuc = True
        frame.repeats = int(repeats)
        frame.start = pos
        frame.locals = self.frames[-1].locals if self.frames else self.main_locals
        self.frames.append(frame)
        src = self._open(path)
        frame.source = src
        self.source = src
        src.seek(pos)
        self.reader.filename = src.path

    def _m99(self):
        if not self.frames:
            # M99 ending the main program: LinuxCNC's standalone interpreter ends there
            self._end_of_program_reset()
            self._end_program()
            return
        frame = self.frames[-1]
        if not frame.fanuc:
            raise self.error("'O.... endsub' or 'O.... return' must follow 'O.... sub' "
                             "subroutine definition")
        frame.repeats -= 1
        if frame.repeats > 0:
            self._loop_guard(frame)
            frame.source.seek(frame.start)
            return
        self.frames.pop()
        src, pos = frame.return_to
        self.source = src
        src.seek(pos)
        self.reader.filename = src.path

    def _loop_guard(self, frame):
        frame.iterations = getattr(frame, "iterations", 0) + 1
        if frame.iterations > self.max_loop_iterations:
            raise self.error(f"M98 repeat ran more than {self.max_loop_iterations} times")

    def _call(self, key, args):
        if len(self.frames) >= 64:
            raise self.error("Too many nested subroutine calls (more than 64)")
        if isinstance(key, int) and ("fanuc", key) in self.subs and key not in self.subs:
            raise self.error("Fanuc 'O....' subroutine must be called with 'M98'")
        where = self._find_sub(key)
        if where is None:
            raise self.error(f"Unable to open file <{key}.ngc>: subroutine o<{key}> is not "
                             "defined and not found on the search path")
        path, pos = where
        saved = {k: self.params.numbered.pop(k) for k in list(self.params.numbered) if k <= 30}
        for i, v in enumerate(args[:30]):
            self.params.numbered[i + 1] = v
        frame = _Frame(key, None, (self.source, self.source.tell()), saved)
        self.frames.append(frame)
        self.value_returned = 0.0
        src = self._open(path)
        frame.source = src
        self.source = src
        src.seek(pos)
        self.reader.filename = src.path

    def _return(self, args):
        frame = self.frames.pop()
        if frame.autorestore is not None:
            self._restore_state(frame.autorestore)
        for k in [k for k in self.params.numbered if k <= 30]:
            del self.params.numbered[k]
        self.params.numbered.update(frame.saved_numbered)
        if args:
            self.value = args[0]
            self.value_returned = 1.0
            self.params.globals["_value"] = args[0]
            self.params.globals["_value_returned"] = 1.0
        else:
            self.value = 0.0
            self.value_returned = 0.0
            self.params.globals["_value"] = 0.0
            self.params.globals["_value_returned"] = 0.0
        src, pos = frame.return_to
        self.source = src
        src.seek(pos)
        self.reader.filename = src.path


def program_from_chunks(interp: Interpreter, chunks) -> canon.Program:
    arrays = list(chunks)
    motions = np.concatenate(arrays) if arrays else canon.empty(0)
    return canon.Program(motions=motions, files=list(interp.files), messages=interp.messages,
                         warnings=interp.warnings, lines_read=interp.lines_read)
