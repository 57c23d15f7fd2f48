"""Executing one line (LinuxCNC's ``interp_convert`` and ``interp_check``): the codes are checked
against their modal groups and the words against the codes that use them, then the line is
executed in the order LinuxCNC documents, one named step each: feed mode, F, S, T, M6, spindle,
(coolant and overrides: no effect on motion), then the G codes (``convert_g``: dwell, plane,
units, cutter compensation, tool length offset, coordinate system, path control, distance and
retract modes, G10/G28/G30/G92/G52, motion), then M70-M73 and the stops.
"""
from __future__ import annotations

import math

from .. import canon
from .arc import convert_arc
from .cycles import CYCLES, convert_cycle
from .find import AXES, feed_fields, find_end, find_end_abc, inverse_time_straight_s
from .probe import PROBE_CODES, convert_probe
from .read import Line
from .state import COORD_CODES, INCH_MM, MAX_ABS_VALUE, ROTARY

# modal groups of G codes (code * 10)
G_GROUP = {}
for _g, _codes in {
    1: (0, 10, 20, 30, 50, 51, 52, 53, 330, 331, 382, 383, 384, 385, 700, 710, 720, 730, 760,
        800, 810, 820, 830, 840, 850, 860, 870, 880, 890),
    2: (170, 180, 190, 171, 181, 191),
    3: (900, 910),
    4: (901, 911),
    5: (930, 940, 950),
    6: (200, 210),
    7: (400, 410, 411, 420, 421),
    8: (430, 431, 432, 490),
    10: (980, 990),
    12: COORD_CODES,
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

OUT_OF_SCOPE_MOTION = {
    330: "G33 spindle-synchronized motion (threading) is not supported",
    331: "G33.1 rigid tapping is not supported",
    700: "lathe cycle G70 is not supported",
    710: "lathe cycle G71 is not supported",
    720: "lathe cycle G72 is not supported",
    760: "lathe threading cycle G76 is not supported",
}
# group-0 codes that take axis words themselves
G0_AXIS_CODES = (100, 280, 300, 520, 920)


def fmt_g(code: int) -> str:
    return f"G{code // 10}" if code % 10 == 0 else f"G{code / 10:g}"


class Block:
    """A line's codes sorted into their modal groups (LinuxCNC's ``block``), checked."""
    __slots__ = ("words", "gcodes", "groups", "g0", "mgroups", "ms", "motion", "motion_eff",
                 "axis_given", "g0_axis", "polar_step")

    def __init__(self, line: Line):
        self.words = line.words
        self.gcodes = line.gcodes
        self.polar_step = None


def execute_block(it, line: Line) -> None:
    """Execute one line of G and M codes and words (no O-word)."""
    if not (line.words or line.gcodes or line.mcodes):
        return      # assignments or comments only: every step would find nothing to do
    block = check_block(it, line)
    for step in STEPS:
        step(it, block)


# -- checks ------------------------------------------------------------------------------------
def check_codes(it, line: Line, block: Block) -> None:
    groups = {}
    for g in line.gcodes:
        if g not in G_GROUP:
            name = fmt_g(g)
            if name in it.warn_codes:
                it.warn(f"Unknown g code {name} ignored (downgraded by warn_codes)")
                continue
            raise it.error(f"Unknown g code used: {name}")
        grp = G_GROUP[g]
        if grp in groups:
            # as LinuxCNC: G80 may share a line with one other code of its group (CAM
            # headers write "G0 G17 G40 G49 G80 G90"); the G80 is then ignored
            if g == 800:
                continue
            if groups[grp] != 800 and not (grp == 0 and {groups[grp], g} <= {530, 40}):
                raise it.error("Two G codes used from same modal group")
        groups[grp] = g
    mgroups = {}
    ms = []
    for m in line.mcodes:
        if m not in M_GROUP:
            if f"M{m}" in it.warn_codes:
                it.warn(f"Unknown m code M{m} ignored (downgraded by warn_codes)")
                continue
            raise it.error(f"Unknown m code used: M{m}")
        grp = M_GROUP[m]
        if grp in mgroups and grp != 8:
            raise it.error("Two M codes used from same modal group")
        mgroups[grp] = m
        ms.append(m)
    block.groups = groups
    block.g0 = [g for g in line.gcodes if G_GROUP.get(g) == 0]
    block.mgroups = mgroups
    block.ms = ms


def check_block(it, line: Line) -> Block:
    """The line's codes and words checked as LinuxCNC checks them before executing anything."""
    s = it.setup
    block = Block(line)
    check_codes(it, line, block)
    groups, g0, ms = block.groups, block.g0, block.ms
    w = line.words
    for letter, v in w.items():
        if not (-MAX_ABS_VALUE < v < MAX_ABS_VALUE):
            raise it.error(f"{letter.upper()} value {v:g} is out of range")
    motion_code = groups.get(1)
    g0_axis = [g for g in g0 if g in G0_AXIS_CODES] if g0 else []
    if not _ROTARY_WORDS.isdisjoint(w):
        check_rotary_words(it, w, motion_code, groups, g0)
    axis_given = not _AXIS_WORDS.isdisjoint(w) or (bool(s.rotary) and
                                                   not _ROTARY_WORDS.isdisjoint(w))
    if motion_code is not None and g0_axis and axis_given and motion_code != 800:
        raise it.error("Cannot use two G codes that both use axis values")
    if 40 in g0 and 530 in g0:
        raise it.error("G53 may only be used with G0 or G1")
    # which modal motion applies to axis words on this line
    if motion_code is None and axis_given and not g0_axis and groups.get(8) != 431:
        if s.motion == 800:
            raise it.error("Cannot use axis values without a g code that uses them")
        motion_code_eff = s.motion
    else:
        motion_code_eff = motion_code
    if motion_code == 800 and axis_given and not g0_axis:
        raise it.error("Cannot use axis values with G80")
    if motion_code in PROBE_CODES and not axis_given:
        raise it.error("All axes missing with motion code")
    if motion_code in OUT_OF_SCOPE_MOTION:
        raise it.error(OUT_OF_SCOPE_MOTION[motion_code])
    if 15 in groups:
        raise it.error(f"{fmt_g(groups[15])} lathe diameter/radius mode is not supported")
    check_unused_words(it, line, ms, motion_code_eff)
    if 19 in ms and 640 in line.gcodes and "r" in w:
        raise it.error("R word is ambiguous on a line with both G64 and M19 - use "
                       "separate lines")
    block.motion = motion_code
    block.motion_eff = motion_code_eff
    block.axis_given = axis_given
    block.g0_axis = g0_axis
    return block


_AXIS_WORDS = frozenset("xyz@^")
_ROTARY_WORDS = frozenset("abcuvw")


def check_rotary_words(it, w: dict, motion_code, groups: dict, g0: list) -> None:
    """A, B, C (and U, V, W) words. Those of the machine's rotary axes stay: axis words like
    X, Y, Z. Any other moving one is refused with the axis named; a zero one of an axis the
    machine lacks is dropped with a warning (posts for 4-axis mills write A0 in every header
    and G28 line: an axis that stays at zero is no motion)."""
    s = it.setup
    rotary = [a for a in "abcuvw" if a in w]
    active = motion_code if motion_code is not None else s.motion
    if active in CYCLES:
        raise it.error(f"Cannot put an {rotary[0]} in canned cycle")
    foreign = [a for a in rotary if a not in s.rotary]
    moving = [a for a in foreign if w[a] != 0.0]
    if moving:
        m = moving[0].upper()
        raise it.error(f"{m} axis word: this machine has only X, Y and Z axes" if not s.rotary
                       else f"{m} axis word: this machine has no {m} axis (its axes: X, Y, Z, "
                       f"{', '.join(s.rotary.upper())})")
    for a in foreign:
        del w[a]
        it.warn_once(a, f"{a.upper()}0 ignored: this machine has no {a.upper()} axis")
    own = [a for a in rotary if a in s.rotary]
    if not own:
        return
    # what LinuxCNC does with these needs fields the records do not have: refused, not guessed
    name = ("an " if own[0] == "a" else "a ") + own[0].upper()
    if groups.get(8) == 431:
        raise it.error(f"G43.1 with {name} word: a tool length offset on a rotary axis is not "
                       "supported")
    if 100 in g0 and w.get("l") in (1, 10, 11):
        raise it.error(f"G10 L{w['l']:g} with {name} word: a tool offset on a rotary axis is not "
                       "supported")
    if active in (50, 51, 52, 53) and not (g0 and motion_code is None):
        raise it.error("Splines may not have motion in Z, A, B, or C")     # LinuxCNC's words
    if s.comp_side or groups.get(7, 400) != 400:
        raise it.error(f"{own[0].upper()} word with cutter radius compensation (G41/G42): not "
                       "supported")
# the words that only some codes use (the axes, F, S, T and the rest are always accepted)
_USED_BY_CODES = frozenset("ijkrpqlhde")


def check_unused_words(it, line: Line, ms, motion) -> None:
    w = line.words
    if _USED_BY_CODES.isdisjoint(w):
        return
    codes = set(line.gcodes)
    arc = motion in (20, 30)
    cycle = motion in CYCLES
    spline = motion in (50, 51)
    uses = {
        "i": arc or spline or motion == 870, "j": arc or spline or motion == 870,
        "k": arc or motion == 870,
        "r": arc or cycle or 100 in codes or 640 in codes or 19 in ms,
        "p": arc or 40 in codes or 100 in codes or 640 in codes or motion in (820, 860, 880,
                                                                                890, 830, 730,
                                                                                50, 52)
        or 19 in ms or 98 in ms,
        "q": 640 in codes or motion in (730, 830, 50) or 61 in ms or 19 in ms,
        "l": 100 in codes or cycle or 98 in ms or 411 in codes or 421 in codes or motion == 52,
        "h": 430 in codes or 432 in codes or 100 in codes,
        "d": 410 in codes or 420 in codes or 411 in codes or 421 in codes,
        "e": False,
    }
    for letter in w:
        if letter in uses and not uses[letter]:
            raise it.error(f"{letter.upper()} word with no g code that uses it")


# -- the steps, in LinuxCNC's order ------------------------------------------------------------
def convert_feed_mode(it, b: Block) -> None:
    s = it.setup
    if 5 in b.groups:
        s.feed_mode = b.groups[5]
    if s.feed_mode == 930 and "f" not in b.words and b.motion_eff in (10, 20, 30) \
            and (b.axis_given or b.motion_eff in (20, 30)):
        raise it.error("F word missing with inverse time " +
                       ("g1 move" if b.motion_eff == 10 else "arc move"))


def convert_feed_rate(it, b: Block) -> None:
    if "f" in b.words:
        s = it.setup
        f = b.words["f"]
        if f < 0:
            raise it.error("Negative F word used")
        s.feed = f
        s.feed_mm_min = feed_mm_min(f, s.scale)


def convert_speed(it, b: Block) -> None:
    if "s" in b.words:
        s = it.setup
        v = b.words["s"]
        if v < 0:
            raise it.error("Negative spindle speed used")
        event = speed_event(s.speed, v, s.spindle_dir)
        s.speed = v
        if event:
            it.out.event(canon.SPINDLE)


# The rules of F and S, written once: on a line's numbers here, on a run's columns in the fast
# path (``fastpath``), so both paths compute them with the same code.
def feed_mm_min(f, scale):
    """F as a length rate: a rate is a length per minute, it keeps its size across G20/G21 (as
    in LinuxCNC)."""
    return f * scale


def speed_event(speed_before, s_word, spindle_dir):
    """Whether an S word gives a spindle record: LinuxCNC issues SET_SPINDLE_SPEED only for a
    new speed, and the records show it only while the spindle turns."""
    return (s_word != speed_before) & (spindle_dir != 0)


def convert_tool_select(it, b: Block) -> None:
    if "t" in b.words:
        s = it.setup
        t = b.words["t"]
        if t < 0 or t != int(t):
            raise it.error("Negative tool id used" if t < 0 else "Tool number not an integer")
        if it.controller_table and int(t) and int(t) not in s.tools:
            raise it.error(f"Requested tool {int(t)} not found in the tool table")
        s.selected_tool = int(t)


def convert_tool_change(it, b: Block) -> None:
    s = it.setup
    m = b.mgroups.get(6)
    if m == 6:
        if s.comp_side:
            raise it.error("Cannot change tools with cutter radius compensation on")
        if s.spindle_dir:
            s.spindle_dir = 0
            it.out.event(canon.SPINDLE)
        s.tool = s.selected_tool
        it.out.event(canon.TOOL_CHANGE)
    elif m == 61:
        w = b.words
        if "q" not in w:
            raise it.error("Need Q word to specify tool number with M61")
        q = w["q"]
        if q < 0 or q != int(q):
            raise it.error("Q word with M61 must be a tool number")
        s.tool = s.selected_tool = int(q)
        it.out.event(canon.TOOL_CHANGE)


def convert_spindle(it, b: Block) -> None:
    # (coolant and overrides come next in LinuxCNC's order: no effect on the motion stream)
    sp = b.mgroups.get(7)
    if sp in (3, 4, 5, 19):
        s = it.setup
        new_dir = {3: 1, 4: -1, 5: 0, 19: 0}[sp]
        if new_dir != s.spindle_dir:
            s.spindle_dir = new_dir
            it.out.event(canon.SPINDLE)


def convert_dwell(it, b: Block) -> None:
    if 40 in b.g0:
        w = b.words
        if "p" not in w:
            raise it.error("Dwell time P word missing with G4")
        if w["p"] < 0:
            raise it.error("Dwell time is negative")
        it.out.event(canon.DWELL, duration=w["p"])


def convert_set_plane(it, b: Block) -> None:
    if 2 in b.groups:
        if b.groups[2] % 10:
            raise it.error("UVW planes (G17.1/G18.1/G19.1) are not supported")
        plane = b.groups[2] // 10
        if it.setup.comp_side and plane != it.setup.plane:
            raise it.error("Cannot change planes with cutter radius compensation on")
        it.setup.plane = plane


def convert_length_units(it, b: Block) -> None:
    if 6 in b.groups:
        s = it.setup
        s.metric = b.groups[6] == 210
        s.scale = 1.0 if s.metric else INCH_MM


def convert_cutter_compensation(it, b: Block) -> None:
    """G40 / G41 / G42 / G41.1 / G42.1 (the offset path itself: ``comp``)."""
    if 7 in b.groups:
        if b.groups[7] == 400:
            it.comp.turn_off()
        else:
            it.comp.turn_on(b.groups[7], b.words)


def convert_tool_length_offset(it, b: Block) -> None:
    if 8 not in b.groups:
        return
    s = it.setup
    code, w = b.groups[8], b.words
    if s.comp_side:
        raise it.error("Cannot change tool offset with cutter radius compensation on")
    if code == 490:
        s.tlo = [0.0, 0.0, 0.0]
    elif code == 430:
        h = w.get("h", s.tool)
        if h != int(h) or h < 0:
            raise it.error("Negative H word used with G43" if h < 0 else
                           "H word is not an integer")
        h = int(h)
        if h == 0:
            s.tlo = [0.0, 0.0, 0.0]
        elif h not in s.tools and it.controller_table:
            raise it.error(f"Tool {h} not in the tool table (G43 H{h})")
        else:
            e = s.tools.get(h, (0.0, 0.0, 0.0, 0.0))
            s.tlo = [e[2], e[3], e[0]]
            offset_assumed(it, "G43", h)
    elif code == 431:
        s.tlo = [w.get(a, 0.0) * s.scale for a in AXES]
    elif code == 432:
        h = int(w.get("h", 0))
        if h not in s.tools and it.controller_table:
            raise it.error(f"Tool {h} not in the tool table (G43.2 H{h})")
        e = s.tools.get(h, (0.0, 0.0, 0.0, 0.0))
        s.tlo[2] += e[0]
        s.tlo[0] += e[2]
        s.tlo[1] += e[3]
        if h:
            offset_assumed(it, "G43.2", h)


def offset_assumed(it, code: str, h: int) -> None:
    """Without the controller's tool table nobody stated a length offset: it is taken as 0 mm
    (LinuxCNC would read its table; a program is not refused for a table nobody gave)."""
    if not it.controller_table:
        it.warn_once("tool length offset",
                     f"{code} applies tool {h}'s length offset from the tool table, but no table gives "
                     "it (--tool-table FILE.tbl): taken as 0 mm, so the controlled point and the "
                     "workspace check rest on that assumption", code="TOOL_OFFSET_ASSUMED")


def convert_coordinate_system(it, b: Block) -> None:
    if 12 in b.groups:
        if it.setup.comp_side:
            raise it.error("Cannot change coordinate systems with cutter radius compensation "
                           "on")
        it.setup.cs = COORD_CODES.index(b.groups[12])


def convert_control_mode(it, b: Block) -> None:
    if 13 not in b.groups:
        return
    s = it.setup
    code = b.groups[13]
    if s.comp_side:
        raise it.error("Cannot change control mode with cutter radius compensation on")
    if code == 611:
        s.path_mode = canon.EXACT_STOP
    elif code == 610:
        s.path_mode = canon.EXACT_PATH
    else:
        s.path_mode = canon.BLEND
        # as LinuxCNC's convert_control_mode: a P or Q not given or negative is none; the naive-CAM
        # tolerance is Q, else P (G64 P0.01 merges collinear runs within 0.01), else 0 (none)
        p = b.words.get("p")
        p = None if p is None or p < 0 else p
        s.blend_tol = math.nan if p is None or p == 0 else p * s.scale
        q = b.words.get("q")
        q = p if q is None or q < 0 else q
        s.naive_tol = math.nan if q is None else q * s.scale


def convert_distance_mode(it, b: Block) -> None:
    s = it.setup
    if 3 in b.groups:
        s.incremental = b.groups[3] == 910
    if 4 in b.groups:
        s.arc_incremental = b.groups[4] == 911


def convert_retract_mode(it, b: Block) -> None:
    if 10 in b.groups:
        if it.setup.comp_side:
            raise it.error("Cannot change retract mode with cutter radius compensation on")
        it.setup.retract_old_z = b.groups[10] == 980
    if b.groups.get(14) == 960:
        raise it.error("G96 constant surface speed is not supported")


def convert_modal_0(it, b: Block) -> None:
    """G10, G28/G28.1, G30/G30.1, G92 family, G52 (in the order written)."""
    s = it.setup
    w = b.words
    for g in b.g0:
        if s.comp_side:
            if g in (280, 300):
                raise it.error("Cannot use g28 or g30 with cutter radius comp")
            if g in (281, 301):
                raise it.error("Cannot set reference point with cutter compensation in effect")
            if g in (520, 920, 921, 922, 923):
                raise it.error("Cannot change axis offsets with cutter radius comp")
        if g == 100:
            convert_setup(it, w)
        elif g in (280, 300):
            convert_home(it, g, w)
        elif g in (281, 301):
            (s.g28 if g == 281 else s.g30)[:] = list(s.pos)
            (s.g28_abc if g == 281 else s.g30_abc)[:] = list(s.abc)
        elif g == 920:
            convert_axis_offsets(it, w)
        elif g == 921:
            s.g92 = [0.0, 0.0, 0.0]
            s.g92_stored = [0.0, 0.0, 0.0]
            s.g92_abc = [0.0, 0.0, 0.0]
            s.g92_abc_stored = [0.0, 0.0, 0.0]
            s.g92_enabled = False
        elif g == 922:
            s.g92 = [0.0, 0.0, 0.0]
            s.g92_abc = [0.0, 0.0, 0.0]
            s.g92_enabled = False
        elif g == 923:
            s.g92 = list(s.g92_stored)
            s.g92_abc = list(s.g92_abc_stored)
            s.g92_enabled = True
        elif g == 520:
            for i, a in enumerate(AXES):
                if a in w:
                    s.g92[i] = w[a] * s.scale
            for i, a in enumerate(ROTARY):
                if a in w:
                    s.g92_abc[i] = w[a]          # degrees: G20 does not scale angles
            s.g92_stored = list(s.g92)
            s.g92_abc_stored = list(s.g92_abc)
            s.g92_enabled = any(s.g92) or any(s.g92_abc)


def convert_motion(it, b: Block) -> None:
    s = it.setup
    w = b.words
    motion_code, motion_eff = b.motion, b.motion_eff
    previous_motion = s.motion
    if motion_code is not None:
        if motion_code == 870:
            raise it.error("G87 back boring cycle is not supported")
        if motion_code in CYCLES and s.motion != motion_code:
            # a newly programmed cycle does not inherit the previous cycle's words
            s.cycle_q = None
            s.cycle_p = 0.0
        s.motion = motion_code
        if motion_code not in CYCLES:
            s.cycle_series_z = None
        if motion_code == 800:
            s.cycle_r = s.cycle_z = None
    axis_given = b.axis_given
    if "@" in w or "^" in w:
        if s.incremental and motion_eff in CYCLES:
            # each repeat steps in radius and angle about the origin (bolt circles)
            b.polar_step = (w.pop("@", 0.0) * s.scale, w.pop("^", 0.0))
        else:
            polar_words(it, w)
        axis_given = True
    if motion_eff in (50, 51, 52, 53) and (axis_given or motion_code is not None):
        it.splines.convert(motion_eff, w, previous_motion)
        return
    if motion_eff is None or motion_eff == 800 or not (
            axis_given or (motion_code is not None and motion_eff in (0, 10, 20, 30))):
        return
    g53 = 530 in b.g0
    if g53:
        if motion_eff not in (0, 10):
            raise it.error("Must use G0 or G1 with G53")
        if s.incremental:
            raise it.error("Cannot use G53 incremental")
    if b.g0_axis and motion_code is None:
        return      # the axis words belong to the G10/G28/G30/G92/G52 on the line
    if motion_eff in (0, 10):
        s.arc_not_allowed = False
        kind = canon.RAPID if motion_eff == 0 else canon.FEED
        feed, dur = feed_fields(it, "g1") if kind == canon.FEED else (math.nan, math.nan)
        end = find_end(it, w, g53)
        if it.comp.active():
            if g53:
                raise it.error("Cannot use g53 with cutter radius comp")
            it.comp.straight(kind, s.to_prog(end), feed)
        else:
            end_abc = find_end_abc(it, w, g53) if s.rotary else None
            if dur == dur:
                dur = inverse_time_straight_s(s, end, end_abc)
            it.out.motion(kind, end, feed=feed, duration=dur, abc=end_abc)
    elif motion_eff in (20, 30):
        convert_arc(it, motion_eff, w)
    elif motion_eff in CYCLES:
        if s.comp_side:
            raise it.error("Cannot use canned cycles with cutter compensation on")
        convert_cycle(it, motion_eff, w, b.polar_step)
    elif motion_eff in PROBE_CODES:
        convert_probe(it, motion_eff, w)


def convert_g(it, b: Block) -> None:
    if b.groups.keys() <= {1}:
        # no G code, or a motion code only: the other steps act on their groups alone
        convert_motion(it, b)
        return
    for step in G_STEPS:
        step(it, b)


def convert_modal_state(it, b: Block) -> None:
    """M70 save, M71 forget, M72 restore, M73 restore when the subroutine returns."""
    m = b.mgroups.get(11)
    if m is None:
        return
    s = it.setup
    if m == 70:
        s.m70_saved = s.save_modal()
    elif m == 71:
        s.m70_saved = None
    elif m == 73:
        it.owords.autorestore_here()
    elif m == 72:
        if s.m70_saved is None:
            raise it.error("Cannot restore modal state: no state saved with M70")
        it.restore_modal(s.m70_saved)


def convert_stop(it, b: Block) -> None:
    stop = b.mgroups.get(4)
    if stop == 98:
        it.owords.m98(b.words)
    elif stop == 99:
        if not it.owords.m99():
            # M99 ending the main program: LinuxCNC's standalone interpreter ends there
            it.end_program()
    elif stop in (0, 1, 60):
        it.comp.dequeue()        # LinuxCNC issues the held move before it stops
        it.out.event(canon.PAUSE)
    elif stop in (2, 30):
        it.end_program()


G_STEPS = (convert_dwell, convert_set_plane, convert_length_units, convert_cutter_compensation,
           convert_tool_length_offset, convert_coordinate_system, convert_control_mode,
           convert_distance_mode, convert_retract_mode, convert_modal_0, convert_motion)
STEPS = (convert_feed_mode, convert_feed_rate, convert_speed, convert_tool_select,
         convert_tool_change, convert_spindle, convert_g, convert_modal_state, convert_stop)


# -- pieces of the steps -----------------------------------------------------------------------
def polar_words(it, w) -> None:
    """LinuxCNC's polar words: @ radius and ^ angle (degrees) in the XY plane, turned into X Y."""
    s = it.setup
    if "x" in w or "y" in w:
        raise it.error("Cannot specify X or Y words with polar coordinates")
    if s.plane != 17:
        raise it.error("Polar coordinates (@ ^) are only available in the XY plane (G17)")
    cur = s.to_prog(s.pos)
    r0 = math.hypot(cur[0], cur[1]) / s.scale
    t0 = math.degrees(math.atan2(cur[1], cur[0]))
    if s.incremental:
        r = r0 + w.pop("@", 0.0)
        t = t0 + w.pop("^", 0.0)
        # expressed as absolute words, so undo the increment applied later
        w["x"] = r * math.cos(math.radians(t)) - cur[0] / s.scale
        w["y"] = r * math.sin(math.radians(t)) - cur[1] / s.scale
    else:
        r = w.pop("@", r0)
        t = w.pop("^", t0)
        w["x"] = r * math.cos(math.radians(t))
        w["y"] = r * math.sin(math.radians(t))


def convert_setup(it, w) -> None:
    """G10 L1/L10/L11 (tool table) and L2/L20 (coordinate system origins)."""
    s = it.setup
    if "l" not in w:
        raise it.error("Line with G10 does not have L1, L10, L11, L2 or L20")
    L = w["l"]
    if "p" not in w:
        raise it.error("P word missing with G10")
    p = w["p"]
    if p != int(p):
        raise it.error("P value not an integer with G10")
    p = int(p)
    if L in (2, 20):
        if not 0 <= p <= 9:
            raise it.error("P value out of range with G10 L2")
        n = s.cs if p == 0 else p - 1
        if s.comp_side and n == s.cs:
            raise it.error("Cannot change the active coordinate system with cutter radius "
                           "compensation on")
        o = s.origins[n]
        o_abc = s.origins_abc[n]
        if L == 2:
            for i, a in enumerate(AXES):
                if a in w:
                    o[i] = w[a] * s.scale
            if "r" in w:
                o[3] = w["r"]
            for i, a in enumerate(ROTARY):
                if a in w:
                    o_abc[i] = w[a]
        else:
            # the angles read the given values: origin = absolute - G92/G52 - value
            for i, a in enumerate(ROTARY):
                if a in w:
                    o_abc[i] = s.abc[i] - s.g92_abc[i] - w[a]
            old_cs = s.cs
            s.cs = n
            prog = s.to_prog(s.pos)
            for i, a in enumerate(AXES):
                if a in w:
                    prog[i] = w[a] * s.scale
            if "r" in w:
                o[3] = w["r"]
            # origin so that the present point reads the given program coordinates
            c, sn = s.rotation()
            x, y, z = prog[0] + s.g92[0], prog[1] + s.g92[1], prog[2] + s.g92[2]
            rotated = (c * x - sn * y, sn * x + c * y, z)
            xy = "x" in w or "y" in w or "r" in w
            for i, a in enumerate(AXES):
                if a in w or (i < 2 and xy):
                    o[i] = s.pos[i] - s.tlo[i] - rotated[i]
            s.cs = old_cs
    elif L in (1, 10, 11):
        if p < 1:
            raise it.error("P value out of range with G10 L1")
        entry = s.tools.setdefault(p, [0.0, 0.0, 0.0, 0.0])
        slot = {"x": 2, "y": 3, "z": 0}
        if L == 1:
            for a in AXES:
                if a in w:
                    entry[slot[a]] = w[a] * s.scale
            if "r" in w:
                entry[1] = 2 * w["r"] * s.scale
        elif L == 10:
            # offsets so that, applied, the present point reads the given program values;
            # offsets are machine-frame vectors, so a rotated system couples X and Y
            # (the other axes keep the values they read with this tool's present offsets)
            active = s.tlo
            s.tlo = [entry[2], entry[3], entry[0]]
            target = s.to_prog(s.pos)
            s.tlo = active
            for i, a in enumerate(AXES):
                if a in w:
                    target[i] = w[a] * s.scale
            c, sn = s.rotation()
            o = s.origins[s.cs]
            x, y = target[0] + s.g92[0], target[1] + s.g92[1]
            rotated = (c * x - sn * y, sn * x + c * y, target[2] + s.g92[2])
            xy = "x" in w or "y" in w
            for i, a in enumerate(AXES):
                if a in w or (i < 2 and xy and sn != 0.0):
                    entry[slot[a]] = s.pos[i] - o[i] - rotated[i]
            if "r" in w:
                entry[1] = 2 * w["r"] * s.scale
        else:
            # L11: as L10 but measured in the G59.3 system, ignoring the active one
            o = s.origins[8]
            for i, a in enumerate(AXES):
                if a in w:
                    entry[slot[a]] = s.pos[i] - o[i] - w[a] * s.scale
            if "r" in w:
                entry[1] = 2 * w["r"] * s.scale
    else:
        raise it.error("Line with G10 does not have L1, L10, L11, L2 or L20")


def convert_axis_offsets(it, w) -> None:
    """G92: the present point reads the given program coordinates."""
    s = it.setup
    if not any(a in w for a in AXES + ROTARY):
        raise it.error("All axes missing with G92")
    cur = s.to_prog(s.pos)
    cur_abc = s.abc_to_prog(s.abc)
    for i, a in enumerate(AXES):
        if a in w:
            s.g92[i] = cur[i] + s.g92[i] - w[a] * s.scale
    for i, a in enumerate(ROTARY):
        if a in w:
            s.g92_abc[i] = cur_abc[i] + s.g92_abc[i] - w[a]
    s.g92_stored = list(s.g92)
    s.g92_abc_stored = list(s.g92_abc)
    s.g92_enabled = True


def convert_home(it, g, w) -> None:
    """G28 / G30: through the point of the axis words (if any) to the stored position."""
    s = it.setup
    stored = s.g28 if g == 280 else s.g30
    stored_abc = s.g28_abc if g == 280 else s.g30_abc
    rotary = s.rotary
    if any(a in w for a in AXES + rotary):
        mid = find_end(it, w)
        it.out.motion(canon.RAPID, mid, abc=find_end_abc(it, w) if rotary else None)
        # like LinuxCNC, per axis in the program frame: with an XY rotation the axes not
        # named keep their program coordinate, not their machine one
        end_prog = s.to_prog(s.pos)
        home_prog = s.to_prog(stored)
        for i, a in enumerate(AXES):
            if a in w:
                end_prog[i] = home_prog[i]
        end = s.to_abs(end_prog)
        end_abc = [stored_abc[i] if a in w else s.abc[i] for i, a in enumerate(ROTARY)]
    else:
        # LinuxCNC still makes the (zero-length) move to the intermediate point
        it.out.motion(canon.RAPID, list(s.pos), abc=None)
        end = list(stored)
        end_abc = list(stored_abc)
    it.out.motion(canon.RAPID, end, abc=end_abc if rotary else None)
