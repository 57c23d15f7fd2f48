"""Straight probing, G38.2-G38.5 (LinuxCNC's ``convert_probe`` and ``set_probe_data``).

The move is checked as ``convert_probe`` checks it (cutter compensation, zero feed rate, which
inverse time always is, feed per revolution, a G38.2/G38.4 that would not move), then recorded as
one ``canon.PROBE`` record to the programmed target (rs274's ``STRAIGHT_PROBE``).

What the program reads back is **rs274's simulated probe result**, as the standalone interpreter
(``rs274``, saicanon) gives it, so the moves computed from it are the ones LinuxCNC's own
interpreter computes: the probe "trips" at the target (#5061-#5063 = the target in program
coordinates and units, #5064-#5066 its A, B, C, #5067-#5069 = 0, #5070 = 0: saicanon reports no
trip), and the tool comes to rest 0.01 inch (0.254 mm) back from the target towards the start
(the rotary axes at their target), where the program goes on.
A real probe trips where the probe meets (G38.2/G38.3) or leaves (G38.4/G38.5) the work: the
values differ on the machine, which the job says in a ``PROBE_RESULT_ASSUMED`` warning.
"""
from __future__ import annotations

import math

from .. import canon
from ..path import frames
from .find import find_end, find_end_abc

PROBE_CODES = (382, 383, 384, 385)
PROBE_PARAMETERS = range(5061, 5071)     # #5061-#5066 XYZABC, #5067-#5069 UVW, #5070 tripped


def convert_probe(it, code: int, w: dict) -> None:
    s = it.setup
    if s.comp_side:                     # LinuxCNC checks this first (live rs274: before the feed)
        raise it.error("Cannot probe with cutter radius comp on")
    # LinuxCNC keeps no length rate in inverse time mode (F is a move's time there): zero
    if s.feed_mode == 930 or s.feed_mm_min <= 0:
        raise it.error("Cannot probe with zero feed rate")
    if s.feed_mode == 950:
        raise it.error("Cannot probe with feed per rev mode")
    end = find_end(it, w)
    n = code - 380                      # G38.n's n
    end_abc = find_end_abc(it, w)
    if n in canon.PROBE_MUST_TRIP and math.dist(s.pos, end) <= 1e-12 * max(1.0, max(map(abs, end))) \
            and end_abc == s.abc:
        raise it.error("Start point too close to probe point")
    start = canon_position(s)
    it.out.motion(canon.PROBE, end, turns=n, feed=s.feed_mm_min / 60.0,
                  abc=end_abc if s.rotary else None)
    # rs274's simulated result (see the module docstring), read from the next line on; the
    # rotary axes stop at their target (saicanon backs off X, Y, Z only)
    target = s.to_prog(end)
    target_abc = s.abc_to_prog(end_abc)
    values = {5061: target[0] / s.scale, 5062: target[1] / s.scale, 5063: target[2] / s.scale,
              5064: target_abc[0], 5065: target_abc[1], 5066: target_abc[2]}
    for k in PROBE_PARAMETERS:
        it.params.numbered[k] = values.get(k, 0.0)
    distance = math.dist(start, target)
    if distance > 0.0:
        back = canon.PROBE_REST_MM / distance
        s.pos = s.to_abs([e + back * (a - e) for a, e in zip(start, target)])


def canon_position(s) -> list:
    """Where rs274's canon layer (saicanon) has the tool, program frame, mm: the last motion's
    end as it was printed, moved by the G5x and G92 changes since (it follows no tool length
    offset or rotation change). The rest point is backed off towards it; it is the interpreter's
    own position unless those changed since the last motion."""
    f = s.motion_frame
    p = frames.to_program(s.pos[0], s.pos[1], s.pos[2], f[0:3], frames.xy_rotation(f[6]), f[3:6])
    o = s.origins[s.cs]
    return [p[i] + f[i] - o[i] - s.g92[i] for i in range(3)]
