"""Fast path for the lines CAM files are made of: G0/G1/G2/G3 with X Y Z I J K F S words, and
comments without effect. A line with an A, B or C word is not plain: the full interpreter takes
it (the rotary axes, their offsets and their feed rule are written once, there), and the records
of a run keep the angles the lines before it left.

A run of such lines is taken from the read-ahead block at once and read with numpy over the
block's bytes (no Python per line): spaces dropped and letters raised as LinuxCNC does, each
word's letter and number located and checked (digits, one point, a sign only in front), the
numbers converted in one call, and the words scattered into one row per line. The run is then
executed with numpy (modal motion, feed and spindle speed carried forward, incremental sums,
the offset transform, arc centres and LinuxCNC's radius check), giving the same records the full
interpreter gives; the rules of F and S (``convert.feed_mm_min``, ``convert.speed_event``) and of
arcs (``arc.radius_mismatch``) are the full interpreter's own functions, applied to columns. A line with anything else (messages, other words, a repeated word, a
malformed number) ends the run and goes to the full interpreter; a line of the run that would
be an error or is a rarity is replayed through the full interpreter, so messages and line
numbers are the same on both paths (tests compare the two paths on the whole corpus and on
random programs).
"""
from __future__ import annotations

import re

import numpy as np

from .. import canon
from .arc import radius_mismatch
from .convert import feed_mm_min as feed_rate_mm_min
from .convert import speed_event
from .output import Records
from .source import SourceFile
from .state import MAX_ABS_VALUE, Setup

_KIND = np.array([canon.RAPID, canon.FEED, canon.ARC, canon.ARC], dtype="i1")
# column of each word letter in a row; -1: not a fast-path word; N is read and ignored
_COLUMN = np.full(256, -1, dtype=np.int64)
for _i, _c in enumerate("GXYZIJKFS"):
    _COLUMN[ord(_c)] = _i
_N = 9
_COLUMN[ord("N")] = _N
_DELETE = b" \t\r"
MIN_RUN = 16
_PLAIN_BYTES = b"GXYZIJKFSNgxyzijkfsn0123456789.+- \t\r\n"
_PLAIN_UPPER = b"GXYZIJKFSN0123456789.+-\n"          # what is left of them in the upper-cased block
_IS_PLAIN = np.zeros(256, dtype=bool)
_IS_PLAIN[np.frombuffer(_PLAIN_UPPER, dtype=np.uint8)] = True
_THREE_NEWLINES = np.frombuffer(b"\n\n\n", dtype=np.uint8)
_TO_SPACE = bytes.maketrans(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ\n", b" " * 27)
# Comments without effect, which CAM posts put on motion lines: "(...)" closed on its line, not
# nested, ASCII, not a message (MSG, DEBUG, PRINT, ABORT), and ";" to the end of the line,
# whichever opens first. Any other comment leaves a byte no plain line has, so the line goes to
# the full interpreter, which executes it or raises LinuxCNC's error.
_COMMENT = re.compile(rb"(?i)\((?!\s*(?:abort|msg|debug|print))[\x01-\x09\x0b-\x27\x2a-\x7f]*\)"
                      rb"|;[\x01-\x09\x0b-\x7f]*")


# a carriage return with more of the line after it (CR-only line ends): the full path's error
_INNER_CR = re.compile(rb"\r[ \t]*[^\s]")


def _without_comments(data: bytes) -> bytes:
    return _COMMENT.sub(b"", data) if b"(" in data or b";" in data else data


def is_plain(raw: bytes) -> bool:
    """A line the fast path can read: only plain bytes once its plain comments are gone."""
    return not _without_comments(raw).translate(None, _PLAIN_BYTES)


def read_plain_lines(raws: list[bytes]):
    """(n, rows): the leading run of plain lines in ``raws`` and their words, one row each
    (columns G X Y Z I J K F S, NaN where absent)."""
    joined = b"".join(raws)
    block = _without_comments(joined).translate(None, _DELETE).upper()
    if not block:
        return 0, None
    # Whole-block passes are what this costs (each a fresh array the size of the file), so there
    # are few: bytes no plain line has are looked for by ``translate``, and only the letters,
    # newlines, signs and points are located; every rule is checked on those positions.
    arr = np.frombuffer(block, dtype=np.uint8)
    n_lines = len(raws)
    nl_at = np.flatnonzero(arr == 10)

    def line_of(pos):
        return np.searchsorted(nl_at, pos)

    bad = []
    if b"\r" in joined and (cr := _INNER_CR.search(joined)):
        bad.append(np.array([joined.count(b"\n", 0, cr.start())]))
    if block.translate(None, _PLAIN_UPPER):
        bad.append(line_of(np.flatnonzero(~_IS_PLAIN[arr])))
    # other bytes from "A" up are letters (or not plain: their lines are bad already)
    letters_at = np.flatnonzero(arr >= 65)
    column = _COLUMN[arr[letters_at]]
    letter_line = line_of(letters_at)
    bad.append(letter_line[column < 0])
    # a line's first character is a letter (or it is empty): no number without its word
    starts = np.concatenate(([0], nl_at + 1))
    first = arr[starts[starts < len(arr)]]
    bad.append(np.flatnonzero((first < 65) & (first != 10)))
    if len(letters_at):
        before = lambda at: arr[np.maximum(at - 1, 0)]               # noqa: E731
        # a sign only right after the letter
        sign_at = np.flatnonzero((arr == 43) | (arr == 45))
        bad.append(line_of(sign_at[(before(sign_at) < 65) | (sign_at == 0)]))
        # at most one point in a word
        dot_at = np.flatnonzero(arr == 46)
        word_of_dot = np.searchsorted(letters_at, dot_at) - 1
        bad.append(line_of(dot_at[1:][word_of_dot[1:] == word_of_dot[:-1]]))
        # at least one digit: with the two rules above, a word without one is its letter
        # followed by nothing, a sign, a point, or a sign and a point
        padded = np.concatenate((arr, _THREE_NEWLINES))
        c1, c2, c3 = (padded[letters_at + k] for k in (1, 2, 3))
        ends = lambda c: (c >= 65) | (c == 10)                       # noqa: E731
        sign_or_dot = lambda c: (c == 43) | (c == 45) | (c == 46)    # noqa: E731
        no_digit = ends(c1) | (sign_or_dot(c1) & ends(c2)) | \
            ((c1 != 46) & sign_or_dot(c1) & (c2 == 46) & ends(c3))
        bad.append(letter_line[no_digit])
        # one word of a letter per line
        key = letter_line * 16 + np.where(column >= 0, column, 15)
        bad.append(np.flatnonzero(np.bincount(key) > 1) // 16)
        # N only first on its line, and its number unsigned
        n_at = letters_at[column == _N]
        after_n = padded[n_at + 1]
        bad.append(line_of(n_at[((n_at > 0) & (before(n_at) != 10)) | (after_n == 43) | (after_n == 45)]))
    bad = np.concatenate(bad)
    n = min(int(bad.min()), n_lines) if len(bad) else n_lines
    if n == 0:
        return 0, None
    # the numbers of the run's words, converted at once
    cut = int(nl_at[n - 1]) + 1 if n < n_lines else len(block)
    numbers = block[:cut].translate(_TO_SPACE).split()
    k = int(np.searchsorted(letters_at, cut))
    if len(numbers) != k:      # pragma: no cover - the checks above make them agree
        return 0, None
    values = np.array(numbers, dtype=float)
    rows = np.full((n, _N), np.nan)
    col = column[:k]
    keep = col < _N
    rows[letter_line[:k][keep], col[keep]] = values[keep]
    # a G word must be G0..G3 for the run
    g = rows[:, 0]
    bad_g = ~np.isnan(g) & ~np.isin(g, (0.0, 1.0, 2.0, 3.0))
    if bad_g.any():
        n = int(np.argmax(bad_g))
        rows = rows[:n]
    return n, rows


class FastPath:
    """Takes runs of plain lines at the read position: reads and writes the interpreter's
    :class:`~.state.Setup`, appends to its :class:`~.output.Records`, and hands each line it does
    not take to ``execute_line`` (the full interpreter's, with ``setup.line_no`` set)."""

    def __init__(self, setup: Setup, records: Records, execute_line, min_run: int = MIN_RUN):
        self.setup = setup
        self.records = records
        self.execute_line = execute_line
        self.window = 64
        self.min_run = max(1, int(min_run))

    def eligible(self) -> bool:
        s = self.setup
        return (s.plane == 17 and s.feed_mode == 940 and s.arc_incremental
                and s.motion in (0, 10, 20, 30, 800)
                # compensation's moves and the move after G40 take the full path
                and not s.comp_side and s.path_pos is None and not s.arc_not_allowed)

    def bulk(self, src: SourceFile, limit: int) -> int:
        """Execute the run of plain lines (at most ``limit``) at the read position of ``src``;
        returns how many lines were taken (0: none, the full interpreter takes the next line)."""
        raw = src.next_raw()
        left = raw.translate(None, _PLAIN_BYTES) if raw is not None else b""
        if left and ((b"(" not in left and b";" not in left) or not is_plain(raw)):
            return 0        # the next line is not plain (in a loop body: every line, every pass)
        if limit < self.min_run or not self.eligible():
            return 0
        # numpy pays off on runs of plain lines; a short run goes through the full path (and
        # this check is all a line of another kind costs here)
        head = src.raw_block(self.min_run)
        if len(head) < self.min_run or not all(map(is_plain, head)):
            return 0
        # a window that grows while runs go on, so a program alternating plain and other
        # lines does not re-read the whole read-ahead block for every line
        window = src.raw_block(min(self.window, limit))
        n, data = read_plain_lines(window)
        self.window = min(self.window * 4, 1 << 20) if n == len(window) else 64
        if n == 0:
            return 0
        raws = window[:n]
        first_line = src.lineno + 1
        src.advance(n)
        s = self.setup
        start = 0
        while start < n:
            bad = self._run(data[start:], first_line + start)
            if bad is None:
                break
            # the full interpreter takes this line: it raises or executes it
            s.line_no = first_line + start + bad
            self.execute_line(raws[start + bad].decode("ascii").rstrip("\r\n"))
            start += bad + 1
        s.line_no = first_line + n - 1
        return n

    def _run(self, data: np.ndarray, first_line: int):
        """Execute rows; returns the index of the first row needing the full path, or None."""
        s = self.setup
        n = len(data)
        rows = np.arange(n)
        g = data[:, 0]
        has_g = ~np.isnan(g)
        scale = s.scale
        m0 = s.motion // 10 if s.motion != 800 else -1
        idx = np.where(has_g, rows, -1)
        np.maximum.accumulate(idx, out=idx)
        motion = np.where(idx >= 0, g[np.maximum(idx, 0)], m0)
        fcol = data[:, 7]
        fidx = np.where(~np.isnan(fcol), rows, -1)
        np.maximum.accumulate(fidx, out=fidx)
        f_last = fcol[np.maximum(fidx, 0)]
        feed_raw = np.where(fidx >= 0, f_last, s.feed)
        feed_mm_min = np.where(fidx >= 0, feed_rate_mm_min(f_last, scale), s.feed_mm_min)
        scol = data[:, 8]
        has_s = ~np.isnan(scol)
        sidx = np.where(has_s, rows, -1)
        np.maximum.accumulate(sidx, out=sidx)
        speed = np.where(sidx >= 0, scol[np.maximum(sidx, 0)], s.speed)
        speed_before = np.concatenate(([s.speed], speed[:-1]))
        events = has_s & speed_event(speed_before, scol, s.spindle_dir)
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
        problems |= (np.abs(np.nan_to_num(data[:, 1:9])) >= MAX_ABS_VALUE).any(axis=1)
        problems |= (np.nan_to_num(fcol) < 0) | (np.nan_to_num(scol) < 0)
        p0 = s.to_prog(s.pos)
        if s.incremental:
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
            # the full path's rule (arc.arc_data_ijk): refused arcs go to it for the error
            r1 = np.hypot(prev[:, 0] - centre[:, 0], prev[:, 1] - centre[:, 1])
            r2 = np.hypot(prog[:, 0] - centre[:, 0], prog[:, 1] - centre[:, 1])
            problems |= arcs & radius_mismatch(r1, r2, s.metric)[0]
        first_bad = None
        if problems.any():
            first_bad = int(np.argmax(problems))
            if first_bad == 0:
                return 0
            n = first_bad
            motion, feed_raw, feed_mm_min = motion[:n], feed_raw[:n], feed_mm_min[:n]
            speed, events = speed[:n], events[:n]
            prog, prev, moves, arcs, centre = prog[:n], prev[:n], moves[:n], arcs[:n], centre[:n]
        sel = np.flatnonzero(moves)
        ev = np.flatnonzero(events)
        k, e = len(sel), len(ev)
        if k + e:
            out = np.empty(k + e, dtype=canon.MOTION_DTYPE)
            if e:
                # a line's spindle record comes before its move (S is executed before the
                # motion): records are placed by row, the field values scattered to them
                per_row = moves.astype(np.int64) + events
                first = np.cumsum(per_row) - per_row
                at_move, at_event = first[sel] + events[sel], first[ev]
                rec_row = np.repeat(np.flatnonzero(per_row), per_row[per_row > 0])
            else:
                at_move, rec_row = slice(None), sel
            if k:
                end_abs = s.to_abs_rows(prog[sel])
                start_abs = np.empty_like(end_abs)
                start_abs[0] = s.pos
                start_abs[1:] = end_abs[:-1]
                mk = motion[sel].astype(np.int64)
                c = np.full((k, 3), np.nan)
                is_arc = arcs[sel]
                if is_arc.any():
                    cp = prev[sel][is_arc].copy()
                    cp[:, :2] = centre[sel][is_arc]
                    c[is_arc] = s.to_abs_rows(cp)
                out["kind"][at_move] = _KIND[mk]
                out["start"][at_move] = start_abs
                out["end"][at_move] = end_abs
                out["center"][at_move] = c
                out["turns"][at_move] = np.where(mk == 2, -1, np.where(mk == 3, 1, 0))
                out["feed_mm_s"][at_move] = np.where(mk >= 1, feed_mm_min[sel] / 60.0, np.nan)
            if e:
                # at the point the moves before it reached
                at = np.array(s.pos, dtype=float)[None, :].repeat(e, axis=0)
                last_move = (np.cumsum(moves) - 1 - moves)[ev]
                moved = last_move >= 0
                if k and moved.any():
                    at[moved] = end_abs[last_move[moved]]
                out["kind"][at_event] = canon.SPINDLE
                out["start"][at_event] = at
                out["end"][at_event] = at
                out["center"][at_event] = np.nan
                out["turns"][at_event] = 0
                out["feed_mm_s"][at_event] = np.nan
            out["file"] = s.file_index
            out["line"] = first_line + rec_row
            out["plane"] = 17
            out["duration_s"] = np.nan
            out["spline"] = 0
            # the fast path takes no A/B/C words (their lines are not plain): the rotary axes
            # stay where the full interpreter left them
            out["start_abc"] = s.abc
            out["end_abc"] = s.abc
            out["abc_offset"] = s.abc_offset()
            out["path_mode"] = s.path_mode
            out["blend_tol_mm"] = s.blend_tol
            out["naive_tol_mm"] = s.naive_tol
            out["spindle_rpm"] = s.spindle_dir * speed[rec_row]
            out["tool"] = s.tool
            out["tool_offset"] = s.tlo
            out["work_offset"] = s.work_offset()
            out["xy_rotation_deg"] = s.origins[s.cs][3]
            self.records.add(out)
            if k:
                s.pos = [float(v) for v in end_abs[-1]]
                s.motion_frame = s.frame()
        # modal state as the last executed row leaves it
        last = n - 1
        if motion[last] >= 0:
            s.motion = int(motion[last]) * 10
        s.feed = float(feed_raw[last])
        s.feed_mm_min = float(feed_mm_min[last])
        s.speed = float(speed[last])
        return first_bad
