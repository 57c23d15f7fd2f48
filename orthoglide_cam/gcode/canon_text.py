"""LinuxCNC's canonical text: print our motion stream in rs274's shape and frame.

Printing (``--canon``): one motion a line, ``STRAIGHT_TRAVERSE`` / ``STRAIGHT_FEED`` / ``ARC_FEED``
/ ``STRAIGHT_PROBE`` (between ``# TURN_PROBE_ON()`` and ``# TURN_PROBE_OFF()``) with rs274's
arguments, and a spline (G5, G5.1, G5.2-G5.3) as rs274's ``NURBS_FEED(n, ...)`` (n control
points) followed by the chords we follow it with as ``# STRAIGHT_FEED`` lines; all in **rs274's
frame**: the program coordinates before the work offset
(G5x, G92/G52, XY rotation) and the tool length offset, as ``rs274 -g`` prints them, but always in
mm with 6 decimals (the leading ``USE_LENGTH_UNITS(CANON_UNITS_MM)`` says so; an inch program's
numbers are its inch numbers times 25.4). Every other line starts with ``#``: the offsets in force
(``# SET_G5X_OFFSET`` carries the whole work offset, G5x origin plus the rotated G92/G52 offset),
feed rates (mm/min; an inverse-time move's rate for its length, as rs274 prints it), plane, path
mode, tool, spindle, dwell and stops. The text is made with numpy a chunk of motions at a time.

The reader of this text and of rs274's (``read_canon``) is test code: ``tests/canon_reader.py``.
"""
from __future__ import annotations

import numpy as np

from ..path import arcs, frames
from .. import canon

INVERSE_TIME_COMMENT = 'COMMENT("interpreter: feed mode set to inverse time")'
UNITS_PER_MINUTE_COMMENT = 'COMMENT("interpreter: feed mode set to units per minute")'

# -- printing -----------------------------------------------------------------------------------
# A whole chunk of lines is one "%" formatting call over a flat tuple: each line's template and
# as many of its (up to nine) values as the template takes, picked with a mask.
_ABC = "%.6f, %.6f, %.6f"     # A, B, C in degrees, program frame (0 on a machine without them)
_NV = 9
_T_RAPID, _T_FEED, _T_ARC, _T_DWELL, _T_PAUSE, _T_END, _T_TOOL = range(7)
_T_STOP, _T_CW, _T_CCW = 7, 8, 9
_T_RATE, _T_INVERSE, _T_PER_MINUTE = 10, 11, 12
_T_MODE = 13          # + path_mode (0, 1, 2)
_T_PLANE = 16         # + 0, 1, 2 for G17, G18, G19
_T_G5X, _T_ROT, _T_TLO = 19, 20, 21
_T_PROBE = 22
_T_NURBS, _T_CHORD = 23, 24
_TEMPLATES = np.array([
    f"STRAIGHT_TRAVERSE(%.6f, %.6f, %.6f, {_ABC})",
    f"STRAIGHT_FEED(%.6f, %.6f, %.6f, {_ABC})",
    f"ARC_FEED(%.6f, %.6f, %.6f, %.6f, %d, %.6f, {_ABC})",
    "# DWELL(%.4f)",
    "# PROGRAM_STOP()",
    "# PROGRAM_END()",
    "# CHANGE_TOOL(%d)",
    "# STOP_SPINDLE_TURNING(0)",
    "# SET_SPINDLE_SPEED(0, %.4f)\n# START_SPINDLE_CLOCKWISE(0)",
    "# SET_SPINDLE_SPEED(0, %.4f)\n# START_SPINDLE_COUNTERCLOCKWISE(0)",
    "# SET_FEED_RATE(%.6f)",
    f"# {INVERSE_TIME_COMMENT}",
    f"# {UNITS_PER_MINUTE_COMMENT}",
    "# SET_MOTION_CONTROL_MODE(CANON_EXACT_STOP, %.6f)\n# SET_NAIVECAM_TOLERANCE(%.6f)",
    "# SET_MOTION_CONTROL_MODE(CANON_EXACT_PATH, %.6f)\n# SET_NAIVECAM_TOLERANCE(%.6f)",
    "# SET_MOTION_CONTROL_MODE(CANON_CONTINUOUS, %.6f)\n# SET_NAIVECAM_TOLERANCE(%.6f)",
    "# SELECT_PLANE(CANON_PLANE_XY)",
    "# SELECT_PLANE(CANON_PLANE_XZ)",
    "# SELECT_PLANE(CANON_PLANE_YZ)",
    f"# SET_G5X_OFFSET(1, %.6f, %.6f, %.6f, {_ABC})",
    "# SET_XY_ROTATION(%.6f)",
    "# USE_TOOL_LENGTH_OFFSET(%.6f %.6f %.6f, 0.000000 0.000000 0.000000, "
    "0.000000 0.000000 0.000000)",
    f"# TURN_PROBE_ON()\nSTRAIGHT_PROBE(%.6f, %.6f, %.6f, {_ABC})\n# TURN_PROBE_OFF()",
    f"NURBS_FEED(%d, ...)\n# STRAIGHT_FEED(%.6f, %.6f, %.6f, {_ABC})",
    f"# STRAIGHT_FEED(%.6f, %.6f, %.6f, {_ABC})",
], dtype=object)
_NVALUES = np.array([t.count("%") for t in _TEMPLATES])
# the same for a chunk whose angles and their offsets are all 0 (every chunk of a 3-axis
# machine): the A, B, C columns as text, a third fewer numbers to format
_TEMPLATES_XYZ = np.array(["0.000000, 0.000000, 0.000000".join(t.rsplit(_ABC, 1))
                           for t in _TEMPLATES], dtype=object)
_NVALUES_XYZ = np.array([t.count("%") for t in _TEMPLATES_XYZ])
# the line types before a motion, in the order they are printed (sub-key of the motion's index)
_ORDER_G5X, _ORDER_ROT, _ORDER_TLO, _ORDER_FEED_MODE, _ORDER_PLANE, _ORDER_MODE, _ORDER_RATE, \
    _ORDER_SELF = range(8)
_AXES = np.zeros((20, 3), dtype=np.int64)
for _p, _ax in canon.PLANE_AXES.items():
    _AXES[_p] = _ax


def path_length_mm(motions: np.ndarray) -> np.ndarray:
    """(N,) length of each motion, mm, as rs274 prices inverse-time moves (arcs and helices along
    the curve with the interpreter's start radius, ``arcs.Arcs.rs274_length_mm``; events 0). A
    straight move of the rotary axes alone has the length of its angles instead, deg
    (LinuxCNC's find_straight_length: sqrt(dA^2 + dB^2 + dC^2))."""
    d = motions["end"] - motions["start"]
    length = np.linalg.norm(d, axis=1)
    rotary = (np.abs(d) <= canon.ROTARY_ONLY_MM).all(axis=1) & (motions["kind"] != canon.ARC)
    if rotary.any():
        turn = np.linalg.norm(motions["end_abc"][rotary] - motions["start_abc"][rotary], axis=1)
        length[rotary] = np.where(turn > 0, turn, length[rotary])
    arc = np.flatnonzero(motions["kind"] == canon.ARC)
    if len(arc):
        length[arc] = arcs.geometry(motions[arc]).rs274_length_mm
    length[~np.isin(motions["kind"], canon.MOTION_KINDS)] = 0.0
    return length


def _changed(values: np.ndarray, previous) -> np.ndarray:
    """(N,) True where a row differs from the row before (NaN equal to NaN); ``previous`` is the
    value before the first row (None: always changed)."""
    v = values.reshape(len(values), -1)
    if previous is None:
        before = np.full((1, v.shape[1]), np.inf)
        first_new = True
    else:
        before = np.asarray(previous, dtype=float).reshape(1, -1)
        first_new = False
    prev = np.vstack([before, v[:-1]]) if len(v) else before[:0]
    same = (v == prev) | (np.isnan(v) & np.isnan(prev))
    out = ~same.all(axis=1)
    if first_new and len(out):
        out[0] = True
    return out


class _PrintState:
    """What the lines printed so far have set (carried from chunk to chunk)."""

    def __init__(self):
        self.offsets = np.zeros(10)     # work offset, abc offset, rotation, tool offset
        self.inverse = False
        self.rate = None
        self.mode = None
        self.plane = None


def _chunk_text(m: np.ndarray, st: _PrintState) -> str:
    n = len(m)
    kind = m["kind"].astype(np.int64)
    index = np.arange(n)
    keys, tids, vals = [], [], []

    def add(where, order, tid, values=None):
        if not len(where):
            return
        keys.append(where * 8 + order)
        tids.append(np.broadcast_to(np.asarray(tid), where.shape))
        v = np.zeros((len(where), _NV))
        if values is not None:
            values = np.asarray(values, dtype=float).reshape(len(where), -1)
            v[:, :values.shape[1]] = values
        vals.append(v)

    # offsets in force (printed before the first motion they apply to)
    off = np.column_stack([m["work_offset"], m["abc_offset"], m["xy_rotation_deg"],
                           m["tool_offset"]])
    for cols, order, tid in ((slice(0, 6), _ORDER_G5X, _T_G5X), (slice(6, 7), _ORDER_ROT, _T_ROT),
                             (slice(7, 10), _ORDER_TLO, _T_TLO)):
        w = np.flatnonzero(_changed(off[:, cols], st.offsets[cols]))
        add(w, order, tid, off[w, cols])
    st.offsets = off[-1].copy()

    moves = np.isin(kind, canon.MOTION_KINDS)
    fed = np.flatnonzero(moves & (kind != canon.RAPID))
    if len(fed):
        # fields, then rows: indexing the whole records first would copy every field
        inverse = np.isfinite(m["duration_s"][fed])
        rate = 60.0 * m["feed_mm_s"][fed]
        if inverse.any():      # G93: the rate rs274 prints is the length over the duration
            inv = m[fed[inverse]]
            with np.errstate(invalid="ignore", divide="ignore"):
                rate[inverse] = 60.0 * path_length_mm(inv) / inv["duration_s"]
        flip = _changed(inverse.astype(float), float(st.inverse))
        w = fed[flip]
        add(w, _ORDER_FEED_MODE, np.where(inverse[flip], _T_INVERSE, _T_PER_MINUTE))
        # rs274 prints the rate again after a feed mode change
        new_rate = _changed(rate, st.rate) | flip
        add(fed[new_rate], _ORDER_RATE, _T_RATE, rate[new_rate])
        st.inverse, st.rate = bool(inverse[-1]), float(rate[-1])
    mv = np.flatnonzero(moves)
    if len(mv):
        mode = np.column_stack([m["path_mode"][mv].astype(float), m["blend_tol_mm"][mv],
                                m["naive_tol_mm"][mv]])
        ch = _changed(mode, st.mode)
        w = mv[ch]
        add(w, _ORDER_MODE, _T_MODE + mode[ch, 0].astype(np.int64),
            np.nan_to_num(mode[ch, 1:], nan=0.0))
        st.mode = mode[-1].copy()
    arc_rows = np.flatnonzero(kind == canon.ARC)
    if len(arc_rows):
        plane = m["plane"][arc_rows].astype(float)
        ch = _changed(plane, st.plane)
        add(arc_rows[ch], _ORDER_PLANE, _T_PLANE + (plane[ch].astype(np.int64) - 17))
        st.plane = float(plane[-1])

    # the motions themselves, in rs274's frame
    values = np.zeros((n, _NV))
    values[:, :3] = frames.records_to_program(m["end"], m)
    values[:, 3:6] = m["end_abc"] - m["abc_offset"]
    if len(arc_rows):
        a = m[arc_rows]
        ax = _AXES[a["plane"].astype(np.int64)]
        rows = np.arange(len(a))
        e = values[arc_rows, :3]
        c = frames.records_to_program(a["center"], a)
        values[arc_rows] = np.column_stack([e[rows, ax[:, 0]], e[rows, ax[:, 1]], c[rows, ax[:, 0]],
                                            c[rows, ax[:, 1]], a["turns"], e[rows, ax[:, 2]],
                                            values[arc_rows, 3:6]])
    tid = np.full(n, -1, dtype=np.int64)
    tid[kind == canon.RAPID] = _T_RAPID
    tid[kind == canon.FEED] = _T_FEED
    tid[kind == canon.ARC] = _T_ARC
    tid[kind == canon.PROBE] = _T_PROBE
    first_chord = m["spline"] > 0
    if first_chord.any():       # NURBS_FEED(n, ...), then the chord's end
        values[first_chord, 1:7] = values[first_chord, 0:6]
        values[first_chord, 0] = m["spline"][first_chord]
        tid[first_chord] = _T_NURBS
    tid[m["spline"] < 0] = _T_CHORD
    ev = {canon.DWELL: (_T_DWELL, "duration_s"), canon.PAUSE: (_T_PAUSE, None),
          canon.END: (_T_END, None), canon.TOOL_CHANGE: (_T_TOOL, "tool")}
    for k, (t, fname) in ev.items():
        w = kind == k
        tid[w] = t
        if fname is not None:
            values[w, 0] = m[fname][w]
    sp = kind == canon.SPINDLE
    rpm = m["spindle_rpm"]
    tid[sp] = np.where(rpm[sp] > 0, _T_CW, np.where(rpm[sp] < 0, _T_CCW, _T_STOP))
    values[sp, 0] = np.abs(rpm[sp])
    known = tid >= 0
    add(index[known], _ORDER_SELF, tid[known], values[known])

    key = np.concatenate(keys)
    order = np.argsort(key, kind="stable")
    t = np.concatenate(tids)[order]
    v = np.concatenate(vals)[order]
    # (the A, B, C values come after the others of every line, so without them each line's
    # first values are the same)
    zero_abc = not (m["end_abc"].any() or m["abc_offset"].any())
    templates, nvalues = (_TEMPLATES_XYZ, _NVALUES_XYZ) if zero_abc else (_TEMPLATES, _NVALUES)
    fmt = "\n".join(templates[t].tolist())
    used = np.arange(_NV) < nvalues[t][:, None]
    return fmt % tuple(v[used].tolist())


def format_canon_stream(chunks):
    """Yield the text of a stream of motion arrays (``gcode.Interpreter.chunks()``) as blocks of
    lines (``"\\n"``-joined, no final newline), motions in rs274's canonical shape and frame, mm.
    What a block prints depends on the blocks before it (feed rate, modes, offsets in force)."""
    yield "USE_LENGTH_UNITS(CANON_UNITS_MM)"
    st = _PrintState()
    for motions in chunks:
        text = _chunk_text(motions, st) if len(motions) else ""
        if text:
            yield text


def format_canon(program: canon.Program, chunk_size: int = 65536):
    """``format_canon_stream`` of a whole program: ``"\\n".join(format_canon(p))`` is its text."""
    m = program.motions
    step = max(1, int(chunk_size))
    return format_canon_stream(m[i:i + step] for i in range(0, len(m), step))
