"""Canned cycles (LinuxCNC's ``interp_cycles``): G73, G81-G86, G88, G89, with sticky R, Z, P, Q
words, L repeats, G98/G99 retract and incremental (and polar) steps between repeats.
"""
from __future__ import annotations

import math

from .. import canon
from .find import feed_fields

CYCLES = (730, 810, 820, 830, 840, 850, 860, 870, 880, 890)
# LinuxCNC's G83/G73 retract clearance (G83_RAPID_DELTA): 0.010 inch, 0.254 mm
RAPID_DELTA_MM = 0.254


def _fmt_g(code: int) -> str:
    return f"G{code // 10}" if code % 10 == 0 else f"G{code / 10:g}"


def convert_cycle(it, code: int, w: dict, polar_step=None) -> None:
    """One canned-cycle line; ``polar_step`` (mm, degrees): each repeat steps in radius and angle
    about the origin (G91 with @ ^ words, bolt circles)."""
    s = it.setup
    a1, a2, an = canon.PLANE_AXES[s.plane]
    L = "xyz"
    n_letter = L[an]
    if s.feed_mode == 930:
        raise it.error("Cannot use inverse time feed with canned cycles")
    if "r" in w:
        s.cycle_r = w["r"]
    if n_letter in w:
        s.cycle_z = w[n_letter]
    if "p" in w:
        if w["p"] < 0:
            raise it.error("Dwell time is negative")
        s.cycle_p = w["p"]
    if "q" in w:
        s.cycle_q = w["q"]
    if s.cycle_r is None:
        raise it.error("R clearance plane unspecified in canned cycle")
    if s.cycle_z is None:
        raise it.error(f"{n_letter.upper()} value unspecified in canned cycle")
    repeats = w.get("l", 1)
    if repeats != int(repeats) or repeats < 0:
        raise it.error("Cannot do negative repeats")
    repeats = int(repeats)
    if code in (730, 830):
        if s.cycle_q is None:
            raise it.error(f"Q word missing with {_fmt_g(code)}")
        if s.cycle_q <= 0:
            raise it.error("Q word is negative or zero in canned cycle")
    if code in (810, 820, 830, 840, 850, 860, 880, 890, 730):
        feed_fields(it, "g1")
    u = s.scale
    prog = s.to_prog(s.pos)
    # LinuxCNC measures "old Z" (G98 retract, incremental R) from where the series of
    # contiguous canned cycles began, not from where the last cycle left the tool
    if s.cycle_series_z is None:
        s.cycle_series_z = prog[an]
    old_cc = s.cycle_series_z
    if s.incremental:
        r = old_cc + (w["r"] * u if "r" in w else s.cycle_r * u)
        cc = r + s.cycle_z * u
        # the same in program units, for the peck arithmetic (see _cycle_body)
        r_u = old_cc / u + (w["r"] if "r" in w else s.cycle_r)
        cc_u = r_u + s.cycle_z
        inc1 = w.get(L[a1], 0.0) * u
        inc2 = w.get(L[a2], 0.0) * u
        aa, bb = prog[a1], prog[a2]
    else:
        r = s.cycle_r * u
        cc = s.cycle_z * u
        r_u, cc_u = s.cycle_r, s.cycle_z
        inc1 = inc2 = 0.0
        aa = w[L[a1]] * u if L[a1] in w else prog[a1]
        bb = w[L[a2]] * u if L[a2] in w else prog[a2]
    if r < cc:
        raise it.error(f"R value less than {n_letter.upper()} value in canned cycle")
    _count_repeats(it, code, repeats, r_u, cc_u)
    mode = s.path_mode
    s.path_mode = canon.EXACT_PATH
    try:
        if old_cc < r - 1e-9:
            p = s.to_prog(s.pos)
            p[an] = r
            it.out.motion(canon.RAPID, s.to_abs(p))
            old_cc = r
        clear_cc = old_cc if s.retract_old_z else r
        for _ in range(repeats):
            aa += inc1
            bb += inc2
            if polar_step is not None:
                rad = math.hypot(aa, bb) + polar_step[0]
                ang = math.atan2(bb, aa) + math.radians(polar_step[1])
                aa, bb = rad * math.cos(ang), rad * math.sin(ang)

            def at(c, aa=aa, bb=bb):
                p = [0.0, 0.0, 0.0]
                p[a1], p[a2], p[an] = aa, bb, c
                return s.to_abs(p)
            here = s.to_prog(s.pos)[an]
            it.out.motion(canon.RAPID, at(here))
            if abs(here - r) > 1e-9:     # (offsets make exact equality unreliable)
                it.out.motion(canon.RAPID, at(r))
            _cycle_body(it, code, at, r, cc, clear_cc, r_u, cc_u)
    finally:
        s.path_mode = mode


def _count_repeats(it, code: int, repeats: int, r_u: float, cc_u: float) -> None:
    """Each repeat of a cycle line (L), and each peck of a G73/G83 (the depth over Q), counts as a
    line run against ``--max-lines``, checked before any is made: one line of L1000000 or of a
    tiny Q made millions of moves (3.7 GB of records) that the lines bound never saw."""
    pecks = 0
    if code in (730, 830):
        pecks = max(0, math.ceil(min((r_u - cc_u) / it.setup.cycle_q, 1e18)) - 1)
    count = repeats * (1 + pecks)
    if it.lines_read + count - 1 > it.max_lines:
        what = f"L{repeats} repeats" + (f" of {pecks + 1:,} pecks each (Q{it.setup.cycle_q:g})" if pecks else "")
        raise it.error(f"Canned cycle {_fmt_g(code)} with {what} would run {count:,} holes and pecks, past the "
                       f"{it.max_lines:,} lines the program may run (each repeat and peck counts as a line; "
                       "see --max-lines)")
    if count > 1:
        it.count_lines(count - 1)


def _cycle_body(it, code, at, r, cc, clear_cc, r_u, cc_u):
    """One repeat of the cycle at the hole ``at`` (normal coordinate -> absolute point)."""
    s = it.setup
    out = it.out
    feed, dur = feed_fields(it, "g1")
    u = s.scale

    def feed_to(c):
        out.motion(canon.FEED, at(c), feed=feed, duration=dur)

    def rapid_to(c):
        out.motion(canon.RAPID, at(c))

    def spindle(direction):
        s.spindle_dir = direction
        out.event(canon.SPINDLE)

    if code == 810:
        feed_to(cc)
        rapid_to(clear_cc)
    elif code == 820:
        feed_to(cc)
        out.event(canon.DWELL, duration=s.cycle_p)
        rapid_to(clear_cc)
    elif code in (730, 830):
        # pecks computed as LinuxCNC does, in program units by repeated subtraction, so
        # the number of pecks is the same even where the last one lands on the bottom
        delta_u = s.cycle_q
        depth_u = r_u - delta_u
        while depth_u > cc_u:
            feed_to(depth_u * u)
            if code == 830:
                rapid_to(r)
            rapid_to(depth_u * u + RAPID_DELTA_MM)
            depth_u -= delta_u
        feed_to(cc)
        rapid_to(clear_cc)
    elif code == 840:
        if not s.spindle_dir:
            raise it.error("Spindle not turning in g84")
        direction = s.spindle_dir
        feed_to(cc)
        spindle(-direction)
        feed_to(clear_cc)
        spindle(direction)
    elif code == 850:
        feed_to(cc)
        feed_to(r)
        rapid_to(clear_cc)
    elif code == 860:
        if not s.spindle_dir:
            raise it.error("Spindle not turning in g86")
        direction = s.spindle_dir
        feed_to(cc)
        out.event(canon.DWELL, duration=s.cycle_p)
        spindle(0)
        rapid_to(clear_cc)
        spindle(direction)
    elif code == 880:
        if not s.spindle_dir:
            raise it.error("Spindle not turning in g88")
        direction = s.spindle_dir
        feed_to(cc)
        out.event(canon.DWELL, duration=s.cycle_p)
        spindle(0)
        # LinuxCNC stops the program here for the operator to retract by hand; the stream
        # shows that retract as a rapid to the clear plane so positions stay continuous
        out.event(canon.PAUSE)
        rapid_to(clear_cc)
        spindle(direction)
    elif code == 890:
        feed_to(cc)
        out.event(canon.DWELL, duration=s.cycle_p)
        feed_to(clear_cc)
