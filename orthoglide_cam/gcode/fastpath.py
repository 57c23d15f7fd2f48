"""Fast path for the lines CAM files are made of: G0/G1/G2/G3 with X Y Z I J K F words.

Such a line is recognised by one compiled regular expression and queued; a run of queued lines is
then executed at once with numpy (modal motion and feed carried forward, incremental sums, the
offset transform, arc centres and LinuxCNC's radius check), producing the same records the full
interpreter would. Anything else, and any queued line that would be an error, goes through the
full interpreter, so error messages and line numbers are the same on both paths (tests compare
the two paths on the corpus).
"""
from __future__ import annotations

import math
import re

import numpy as np

from .. import canon

_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+))"
_SP = r"[ \t]*"
# fixed word order, as CAM post-processors write it; other orders take the full path
_FAST_LINE = re.compile(
    r"[ \t]*(?:[Nn]\d+(?:\.\d*)?[ \t]*)?(?:[Gg]0*([0-3])(?![\d.])" + _SP + ")?"
    + "".join(f"(?:[{c}{c.lower()}]{_SP}{_NUM}{_SP})?" for c in "XYZIJKF")
    + r"\Z")
_COLS = 8      # g, x, y, z, i, j, k, f
BATCH_LINES = 8192
INCH_MM = 25.4


class FastPath:
    def __init__(self, interp):
        self.interp = interp
        self.rows: list[tuple] = []
        self.lines: list[int] = []
        self.texts: list[str] = []
        self.motion = None   # motion mode as the queued lines leave it (0..3)
        self.source = None

    # -- queueing -----------------------------------------------------------------------
    def eligible(self) -> bool:
        it = self.interp
        return (it.plane == 17 and it.feed_mode == 940 and it.arc_incremental
                and it.motion in (0, 10, 20, 30, 800))

    def try_line(self, text: str) -> bool:
        m = _FAST_LINE.match(text)
        it = self.interp
        if m is None:
            self.flush()
            return False
        if not self.rows:
            if not self.eligible():
                return False
            self.motion = it.motion // 10 if it.motion != 800 else None
            self.source = it.source
        g = m.group(1)
        axes = m.group(2) or m.group(3) or m.group(4)
        centre = m.group(5) or m.group(6) or m.group(7)
        motion = int(g) if g is not None else self.motion
        if axes is None and centre is None and g is None and m.group(8) is None:
            # an empty or N-only line: nothing happens
            self.rows.append(("-1", "nan", "nan", "nan", "nan", "nan", "nan", "nan"))
            self.lines.append(it.line_no)
            self.texts.append(text)
            return True
        if motion is None or (centre is not None and (motion < 2 or axes is None)) or \
                (motion >= 2 and (centre is None or m.group(7) is not None)) or \
                (axes is None and g is None and centre is not None):
            # not a plain move (error or rarity): the full interpreter decides
            self.flush()
            return False
        self.motion = motion
        self.rows.append(m.groups("nan") if g is not None else ("-1",) + m.groups("nan")[1:])
        self.lines.append(it.line_no)
        self.texts.append(text)
        if len(self.rows) >= BATCH_LINES:
            self.flush()
        return True

    # -- executing a batch -------------------------------------------------------------------
    def flush(self) -> None:
        if not self.rows:
            return
        rows, lines, texts = self.rows, self.lines, self.texts
        self.rows, self.lines, self.texts = [], [], []
        it = self.interp
        saved_line = it.line_no
        start = 0
        n = len(rows)
        data = np.array(rows, dtype=float)
        while start < n:
            bad = self._run(data[start:], lines[start:])
            if bad is None:
                break
            # replay the offending line through the full interpreter: it raises or handles it
            it.line_no = lines[start + bad]
            it.execute_text(texts[start + bad])
            start += bad + 1
        it.line_no = saved_line

    def _run(self, data: np.ndarray, lines: list[int]):
        """Execute rows; returns the index of the first row needing the full path, or None."""
        it = self.interp
        n = len(data)
        g = data[:, 0]
        scale = it.scale
        m0 = it.motion // 10 if it.motion != 800 else -1
        idx = np.where(g >= 0, np.arange(n), -1)
        np.maximum.accumulate(idx, out=idx)
        motion = np.where(idx >= 0, g[np.maximum(idx, 0)], m0)
        fcol = data[:, 7]
        fidx = np.where(~np.isnan(fcol), np.arange(n), -1)
        np.maximum.accumulate(fidx, out=fidx)
        feed_raw = np.where(fidx >= 0, fcol[np.maximum(fidx, 0)], it.feed)
        feed_mm_min = np.where(fidx >= 0, fcol[np.maximum(fidx, 0)] * scale, it.feed_mm_min)
        xyz = data[:, 1:4] * scale
        has_axis = ~np.all(np.isnan(xyz), axis=1)
        moves = has_axis | (g >= 0)
        # rows the vectorised path cannot take
        problems = np.zeros(n, dtype=bool)
        problems |= moves & (motion < 0)
        problems |= moves & (motion >= 1) & ~(feed_mm_min > 0)
        problems |= (np.abs(np.nan_to_num(data[:, 1:8])) >= 1e9).any(axis=1)
        problems |= (np.nan_to_num(fcol) < 0)
        p0 = it.to_prog(it.pos)
        if it.incremental:
            prog = np.cumsum(np.nan_to_num(xyz), axis=0) + p0
        else:
            prog = np.empty_like(xyz)
            for a in range(3):
                col = xyz[:, a]
                k = np.where(~np.isnan(col), np.arange(n), -1)
                np.maximum.accumulate(k, out=k)
                prog[:, a] = np.where(k >= 0, col[np.maximum(k, 0)], p0[a])
        prev = np.vstack([np.asarray(p0)[None, :], prog[:-1]])
        arcs = moves & (motion >= 2)
        centre = prev[:, :2] + np.nan_to_num(data[:, 4:6]) * scale
        if arcs.any():
            r1 = np.hypot(prev[:, 0] - centre[:, 0], prev[:, 1] - centre[:, 1])
            r2 = np.hypot(prog[:, 0] - centre[:, 0], prog[:, 1] - centre[:, 1])
            tol_abs = (0.01 if it.metric else 0.001 * INCH_MM) * 2 * math.sqrt(2)
            err = np.abs(r1 - r2)
            with np.errstate(invalid="ignore", divide="ignore"):
                rel = err / np.maximum(r1, r2)
            bad_arc = (r1 < 1e-9) | (r2 < 1e-9) | (err > 100 * tol_abs) | \
                ((err > tol_abs) & (rel > 0.001))
            problems |= arcs & bad_arc
        first_bad = None
        if problems.any():
            first_bad = int(np.argmax(problems))
            n = first_bad
            if n == 0:
                return 0
            data, g, motion, feed_raw, feed_mm_min = (data[:n], g[:n], motion[:n],
                                                      feed_raw[:n], feed_mm_min[:n])
            prog, prev, moves, arcs, centre = prog[:n], prev[:n], moves[:n], arcs[:n], centre[:n]
        sel = np.flatnonzero(moves)
        k = len(sel)
        if k:
            out = np.empty(k, dtype=canon.MOTION_DTYPE)
            end_abs = self._to_abs(prog[sel])
            start_abs = np.vstack([np.asarray(it.pos)[None, :], end_abs[:-1]])
            mk = motion[sel].astype(np.int64)
            out["kind"] = np.array([canon.RAPID, canon.FEED, canon.ARC, canon.ARC],
                                   dtype="i1")[mk]
            out["file"] = it.file_index
            out["line"] = np.asarray(lines[:n], dtype=np.int32)[sel]
            out["start"] = start_abs
            out["end"] = end_abs
            c = np.full((k, 3), np.nan)
            is_arc = arcs[sel]
            if is_arc.any():
                cp = prev[sel][is_arc].copy()
                cp[:, :2] = centre[sel][is_arc]
                c[is_arc] = self._to_abs(cp)
            out["center"] = c
            out["plane"] = 17
            out["turns"] = np.where(mk == 2, -1, np.where(mk == 3, 1, 0))
            out["feed_mm_s"] = np.where(mk >= 1, feed_mm_min[sel] / 60.0, np.nan)
            out["duration_s"] = np.nan
            out["path_mode"] = it.path_mode
            out["blend_tol_mm"] = it.blend_tol
            out["naive_tol_mm"] = it.naive_tol
            out["spindle_rpm"] = it.spindle_dir * it.speed
            out["tool"] = it.tool
            out["tool_offset"] = it.tlo
            it.add_records(out)
            it.pos = [float(v) for v in end_abs[-1]]
        # modal state as the last executed row leaves it
        last = n - 1
        if motion[last] >= 0:
            it.motion = int(motion[last]) * 10
        it.feed = float(feed_raw[last])
        it.feed_mm_min = float(feed_mm_min[last])
        it.lines_read += 0
        return first_bad

    def _to_abs(self, p: np.ndarray) -> np.ndarray:
        it = self.interp
        c, s = it._rot()
        o = it.origins[it.cs]
        x = p[:, 0] + it.g92[0]
        y = p[:, 1] + it.g92[1]
        out = np.empty_like(p)
        out[:, 0] = c * x - s * y + o[0] + it.tlo[0]
        out[:, 1] = s * x + c * y + o[1] + it.tlo[1]
        out[:, 2] = p[:, 2] + it.g92[2] + o[2] + it.tlo[2]
        return out
