"""Fast path for the lines CAM files are made of: G0/G1/G2/G3 with X Y Z I J K F words.

A run of such lines is taken from the read-ahead block at once: one compiled regular expression
recognises each line (``map`` over the block, no Python per line beyond that), the captured words
become one numpy array, and the run is executed with numpy (modal motion and feed carried
forward, incremental sums, the offset transform, arc centres and LinuxCNC's radius check),
giving the same records the full interpreter gives. Any line of the run that is not a plain move,
or that would be an error, is replayed through the full interpreter, so error messages and line
numbers are the same on both paths (tests compare the two paths on the whole corpus).
"""
from __future__ import annotations

import math
import re

import numpy as np

from .. import canon

_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+))"
_SP = r"[ \t]*"
# fixed word order, as CAM post-processors write it; other orders take the full path
FAST_LINE = re.compile(
    r"[ \t]*(?:[Nn]\d+(?:\.\d*)?[ \t]*)?(?:[Gg]0*([0-3])(?![\d.])" + _SP + ")?"
    + "".join(f"(?:[{c}{c.lower()}]{_SP}{_NUM}{_SP})?" for c in "XYZIJKF")
    + r"\Z")
INCH_MM = 25.4
_KIND = np.array([canon.RAPID, canon.FEED, canon.ARC, canon.ARC], dtype="i1")


class FastPath:
    def __init__(self, interp):
        self.interp = interp

    def eligible(self) -> bool:
        it = self.interp
        return (it.plane == 17 and it.feed_mode == 940 and it.arc_incremental
                and it.motion in (0, 10, 20, 30, 800))

    def bulk(self) -> int:
        """Execute the run of plain lines at the read position; returns how many were taken."""
        if not self.eligible():
            return 0
        it = self.interp
        src = it.source
        texts = src.block()
        if not texts:
            return 0
        matches = list(map(FAST_LINE.match, texts))
        try:
            n = matches.index(None)
        except ValueError:
            n = len(matches)
        if n == 0:
            return 0
        first_line = src.lineno + 1
        src.advance(n)
        it.lines_read += n
        data = np.array([m.groups("nan") for m in matches[:n]], dtype=float)
        if data.ndim != 2:
            data = data.reshape(n, 8)
        # g "nan" means no G word on the line
        saved = it.line_no
        start = 0
        while start < n:
            bad = self._run(data[start:], first_line + start)
            if bad is None:
                break
            # the full interpreter takes this line: it raises or executes it
            it.line_no = first_line + start + bad
            it.execute_text(texts[start + bad])
            start += bad + 1
        it.line_no = first_line + n - 1 if n else saved
        return n

    def _run(self, data: np.ndarray, first_line: int):
        """Execute rows; returns the index of the first row needing the full path, or None."""
        it = self.interp
        n = len(data)
        rows = np.arange(n)
        g = data[:, 0]
        has_g = ~np.isnan(g)
        scale = it.scale
        m0 = it.motion // 10 if it.motion != 800 else -1
        idx = np.where(has_g, rows, -1)
        np.maximum.accumulate(idx, out=idx)
        motion = np.where(idx >= 0, g[np.maximum(idx, 0)], m0)
        fcol = data[:, 7]
        fidx = np.where(~np.isnan(fcol), rows, -1)
        np.maximum.accumulate(fidx, out=fidx)
        f_last = fcol[np.maximum(fidx, 0)]
        feed_raw = np.where(fidx >= 0, f_last, it.feed)
        feed_mm_min = np.where(fidx >= 0, f_last * scale, it.feed_mm_min)
        xyz = data[:, 1:4] * scale
        has_axis = ~np.all(np.isnan(xyz), axis=1)
        ijk = data[:, 4:7]
        has_centre = ~np.all(np.isnan(ijk), axis=1)
        moves = has_axis | has_g
        arcs = moves & (motion >= 2)
        # rows the vectorised path does not take: errors and rarities, for the full path
        problems = moves & (motion < 0)
        problems |= has_centre & ~arcs
        problems |= arcs & (~has_centre | ~has_axis | ~np.isnan(ijk[:, 2]))
        problems |= moves & (motion >= 1) & ~(feed_mm_min > 0)
        problems |= (np.abs(np.nan_to_num(data[:, 1:8])) >= 1e9).any(axis=1)
        problems |= np.nan_to_num(fcol) < 0
        p0 = it.to_prog(it.pos)
        if it.incremental:
            prog = np.cumsum(np.nan_to_num(xyz), axis=0) + p0
        else:
            prog = np.empty_like(xyz)
            for a in range(3):
                col = xyz[:, a]
                k = np.where(~np.isnan(col), rows, -1)
                np.maximum.accumulate(k, out=k)
                prog[:, a] = np.where(k >= 0, col[np.maximum(k, 0)], p0[a])
        prev = np.vstack([np.asarray(p0)[None, :], prog[:-1]])
        centre = prev[:, :2] + np.nan_to_num(ijk[:, :2]) * scale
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
            if first_bad == 0:
                return 0
            n = first_bad
            motion, feed_raw, feed_mm_min = motion[:n], feed_raw[:n], feed_mm_min[:n]
            prog, prev, moves, arcs, centre = prog[:n], prev[:n], moves[:n], arcs[:n], centre[:n]
        sel = np.flatnonzero(moves)
        k = len(sel)
        if k:
            out = np.empty(k, dtype=canon.MOTION_DTYPE)
            end_abs = self._to_abs(prog[sel])
            start_abs = np.empty_like(end_abs)
            start_abs[0] = it.pos
            start_abs[1:] = end_abs[:-1]
            mk = motion[sel].astype(np.int64)
            out["kind"] = _KIND[mk]
            out["file"] = it.file_index
            out["line"] = first_line + sel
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
