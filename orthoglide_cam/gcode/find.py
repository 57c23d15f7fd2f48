"""Where a move goes and how fast (LinuxCNC's ``interp_find``): the end point of the axis words
on a line, and the feed of a feed move in the active feed mode.
"""
from __future__ import annotations

import math

from ..canon import ROTARY_ONLY_MM
from .state import ROTARY

AXES = "xyz"


def find_end(it, w: dict, machine: bool = False) -> list:
    """End point in the absolute frame for the axis words ``w`` (G90/G91; G53: machine
    coordinates, offsets do not apply)."""
    s = it.setup
    if machine:
        end = list(s.pos)
        for i, a in enumerate(AXES):
            if a in w:
                end[i] = w[a] * s.scale
        return end
    # under compensation, axes not named (and increments) are from the programmed point
    prog = list(s.comp_programmed) if s.comp_side and not s.comp_first_move \
        else s.to_prog(s.pos)
    for i, a in enumerate(AXES):
        if a in w:
            v = w[a] * s.scale
            prog[i] = prog[i] + v if s.incremental else v
    return s.to_abs(prog)


def find_end_abc(it, w: dict, machine: bool = False) -> list:
    """A, B, C at the end of the axis words ``w``, deg, absolute (LinuxCNC's find_ends for an
    unwrapped rotary axis): G90 the word, G91 the present angle plus the word, G53 the word
    without offsets; an axis not named keeps its angle. Angles never scale with G20."""
    s = it.setup
    end = list(s.abc)
    if not s.rotary:
        return end
    if machine:
        for i, a in enumerate(ROTARY):
            if a in w:
                end[i] = w[a]
        return end
    prog = s.abc_to_prog(end)
    for i, a in enumerate(ROTARY):
        if a in w:
            prog[i] = prog[i] + w[a] if s.incremental else w[a]
    return s.abc_to_abs(prog)


def rotary_only(start, end, start_abc, end_abc, scale) -> bool:
    """Whether a straight move turns rotary axes alone (LinuxCNC's find_straight_length: no X, Y
    or Z moves by more than ROTARY_ONLY_MM program units). Its F is then degrees per minute."""
    tiny = ROTARY_ONLY_MM * scale
    return (abs(end[0] - start[0]) <= tiny and abs(end[1] - start[1]) <= tiny
            and abs(end[2] - start[2]) <= tiny and tuple(start_abc) != tuple(end_abc))


def rotary_feed_deg_s(s) -> float:
    """The feed of a move of the rotary axes alone, deg/s: F in degrees per minute (per
    revolution under G95) as the F word gave it. LinuxCNC's canon layer takes the angular rate
    when F is set, so a later G20/G21 does not change it."""
    f = s.feed * s.speed if s.feed_mode == 950 else s.feed
    return f / 60.0


def feed_fields(it, name: str):
    """(feed_mm_s, duration_s) for a feed move; errors as LinuxCNC words them."""
    s = it.setup
    if s.feed_mode == 930:
        if s.feed <= 0:
            raise it.error(f"Zero F word in inverse time {name} move")
        return math.nan, 60.0 / s.feed
    if s.feed_mm_min <= 0:
        raise it.error(f"Cannot do {name} with zero feed rate" if name == "g1" else
                       "Cannot make arc with zero feed rate")
    if s.feed_mode == 950:
        if s.speed * abs(s.spindle_dir) <= 0:
            raise it.error("Cannot feed with zero spindle speed in feed per rev mode")
        return s.feed_mm_min * s.speed / 60.0, math.nan
    return s.feed_mm_min / 60.0, math.nan


def find_turn(x1, y1, cx, cy, turn, x2, y2) -> float:
    """LinuxCNC's sweep (radians, > 0 counter-clockwise) of the arc from (x1, y1) to (x2, y2)."""
    if turn == 0:
        return 0.0
    alpha = math.atan2(y1 - cy, x1 - cx)
    beta = math.atan2(y2 - cy, x2 - cx)
    if turn > 0:
        if beta <= alpha:
            beta += 2 * math.pi
        return beta - alpha + (turn - 1) * 2 * math.pi
    if alpha <= beta:
        alpha += 2 * math.pi
    return beta - alpha + (turn + 1) * 2 * math.pi


def arc_length(x1, y1, z1, cx, cy, turn, x2, y2, z2) -> float:
    """LinuxCNC's ``find_arc_length``: the helix over the start radius."""
    radius = math.hypot(cx - x1, cy - y1)
    theta = find_turn(x1, y1, cx, cy, turn, x2, y2)
    if z2 == z1:
        return abs(radius * theta)
    return math.hypot(radius * theta, z2 - z1)


def inverse_time_s(s, length: float, angular: bool = False) -> float:
    """A G93 move's duration, s (LinuxCNC's inverse_time_rate_straight / _arc): the rate is the
    move's length times F but at least 0.1 units (deg when the rotary axes move alone) per
    minute, so a move with length x F below that runs at the floor, in less than 1/F.
    ``length`` mm (deg when ``angular``); a zero-length move: 1/F."""
    floor = 0.1 if angular else 0.1 * s.scale
    if 0.0 < length and length * s.feed < floor:
        return 60.0 * length / floor
    return 60.0 / s.feed


def inverse_time_straight_s(s, end, end_abc=None) -> float:
    """``inverse_time_s`` of a straight move from the present point to ``end`` (and the angles
    to ``end_abc``): its X, Y, Z length, or its angles' when they move alone."""
    if end_abc is not None and rotary_only(s.pos, end, s.abc, end_abc, s.scale):
        return inverse_time_s(s, math.dist(s.abc, end_abc), angular=True)
    return inverse_time_s(s, math.dist(s.pos, end))
