"""The interpreter's output: canonical motion and event records (LinuxCNC's canon calls), queued
in program order and handed out as MOTION_DTYPE arrays of at most ``chunk_size`` records.

Every record carries the state it was made in (feed, path mode, spindle, tool, offsets), read from
the one :class:`~.state.Setup`; the full interpreter appends records one at a time, the fast path
whole arrays.
"""
from __future__ import annotations

import math

import numpy as np

from .. import canon
from .find import rotary_feed_deg_s, rotary_only
from .state import MAX_ABS_VALUE, Setup

_NO_CENTRE = (math.nan, math.nan, math.nan)
_FIELD = {name: i for i, name in enumerate(canon.MOTION_DTYPE.names)}


class Records:
    def __init__(self, setup: Setup, chunk_size: int, error):
        self.setup = setup
        self.chunk_size = max(1, int(chunk_size))
        self.error = error                  # message -> GCodeError at the line being executed
        self.rows: list[tuple] = []         # records from the full path, in order
        self.arrays: list[np.ndarray] = []  # finished arrays (fast path batches)
        self.pending = 0                    # records in ``arrays``
        # rows from this index on are held back: the compensation's look-ahead (``comp``) may
        # still move their end points; None = nothing held
        self.held_from: int | None = None

    def __len__(self) -> int:
        return len(self.rows) + self.pending

    def motion(self, kind, end, center=_NO_CENTRE, turns=0, feed=math.nan, duration=math.nan,
               path_mode=None, plane=None, spline=0, abc=None):
        """A move from the present position (``path_pos`` if set) to ``end`` (and the rotary
        axes from their angles to ``abc``, absolute deg; None: they stay); the position becomes
        ``end``. A straight feed of the rotary axes alone takes its F in degrees per minute."""
        s = self.setup
        start = s.pos if s.path_pos is None else s.path_pos
        for v in end:
            if not (-MAX_ABS_VALUE < v < MAX_ABS_VALUE):
                raise self.error("Coordinate out of range (more than 1e9 mm)")
        start_abc = (s.abc[0], s.abc[1], s.abc[2])
        if abc is None:
            end_abc = start_abc
        else:
            end_abc = (abc[0], abc[1], abc[2])
            for v in end_abc:
                if not (-MAX_ABS_VALUE < v < MAX_ABS_VALUE):
                    raise self.error("Angle out of range (more than 1e9 deg)")
            if kind != canon.ARC and feed == feed and rotary_only(start, end, start_abc,
                                                                  end_abc, s.scale):
                feed = rotary_feed_deg_s(s)
            s.abc = list(end_abc)
        tlo = s.tlo
        self.rows.append((kind, s.file_index, s.line_no, (start[0], start[1], start[2]),
                          (end[0], end[1], end[2]), tuple(center),
                          s.plane if plane is None else plane, turns, feed, duration,
                          s.path_mode if path_mode is None else path_mode, s.blend_tol,
                          s.naive_tol, s.spindle_dir * s.speed, s.tool,
                          (tlo[0], tlo[1], tlo[2]), s.work_offset(), s.origins[s.cs][3], spline,
                          start_abc, end_abc, s.abc_offset()))
        s.pos = list(end)
        s.path_pos = None
        s.motion_frame = s.frame()

    def event(self, kind, duration=math.nan):
        """A record that does not move (spindle, tool change, dwell, pause, end)."""
        s = self.setup
        p = tuple(s.pos)
        a = tuple(s.abc)
        self.rows.append((kind, s.file_index, s.line_no, p, p, _NO_CENTRE, s.plane, 0, math.nan,
                          duration, s.path_mode, s.blend_tol, s.naive_tol,
                          s.spindle_dir * s.speed, s.tool, tuple(s.tlo), s.work_offset(),
                          s.origins[s.cs][3], 0, a, a, s.abc_offset()))

    # -- the compensation's look-ahead ------------------------------------------------------------
    def hold(self) -> None:
        """Hold back the rows appended from now on (until ``release``)."""
        if self.held_from is None:
            self.held_from = len(self.rows)

    def release(self) -> None:
        self.held_from = None

    def discard_held(self) -> None:
        """Drop the held rows (an error: LinuxCNC never issues its queued moves)."""
        if self.held_from is not None:
            del self.rows[self.held_from:]
            self.held_from = None

    def replace(self, index: int, **fields) -> None:
        """Change fields (``start``, ``end``, ``duration_s``) of a held row."""
        row = list(self.rows[index])
        for name, value in fields.items():
            row[_FIELD[name]] = tuple(value) if name in ("start", "end") else value
        self.rows[index] = tuple(row)

    def add(self, arr: np.ndarray) -> None:
        """Append finished records (fast path) after those already queued."""
        assert self.held_from is None, "the fast path never runs under compensation"
        if self.rows:
            self.arrays.append(np.array(self.rows, dtype=canon.MOTION_DTYPE))
            self.rows = []
        self.arrays.append(arr)
        self.pending += len(arr)

    def drain(self, final: bool):
        """Yield queued records in chunks of at most chunk_size; keep a short tail unless final."""
        held = []
        if self.held_from is not None:
            held = self.rows[self.held_from:]
            self.rows = self.rows[:self.held_from]
            self.held_from = 0
        if self.rows:
            self.arrays.append(np.array(self.rows, dtype=canon.MOTION_DTYPE))
        self.rows = held
        if not self.arrays:
            return
        allrec = self.arrays[0] if len(self.arrays) == 1 else np.concatenate(self.arrays)
        self.arrays = []
        self.pending = 0
        n = self.chunk_size
        i = 0
        while len(allrec) - i >= n or (final and i < len(allrec)):
            yield allrec[i:i + n]
            i += n
        if i < len(allrec):
            self.arrays = [allrec[i:]]
            self.pending = len(allrec) - i
