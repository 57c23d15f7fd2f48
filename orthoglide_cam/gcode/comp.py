"""Cutter radius compensation (G40, G41, G42, G41.1, G42.1), as LinuxCNC's interpreter computes it.

The programmed contour is offset by the tool radius to the left (G41) or right (G42) of the
direction of travel, in the XY plane (G17) or the XZ plane (G18; LinuxCNC refuses G19). The
geometry is LinuxCNC's, step for step (``interp_convert.cc``: ``convert_straight_comp1`` /
``comp2``, ``convert_arc_comp1`` / ``comp2``; ``interp_queue.cc``): the entry move ends one radius
off the programmed end point, square to the move; at an outside corner an arc about the
programmed corner is added; at an inside corner the end of the move before is pulled back to
where the two offset paths meet. That needs a look-ahead of one move, which is LinuxCNC's queue:
the compensated move is held (``output.Records.hold``) until the next move tells where it ends
(``move_endpoint_and_flush``), then released. Events that come while a move is held (spindle,
dwell) stay after it, as LinuxCNC queues them.

What comes out is plain motion records: the rest of the pipeline never knows compensation was on.
Errors are LinuxCNC's, with its wording, at the line that causes them. Coordinates here are the
program frame in mm, as plane coordinates ``(first, second, normal)`` (``canon.PLANE_AXES``), the
frame LinuxCNC compensates in; offsets cannot change while compensation is on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..path import arcs
from .. import canon
from .arc import arc_data_ijk, arc_data_r
from .find import arc_length, find_turn

LEFT = 1
RIGHT = 2
# LinuxCNC's angle tolerance (radians) for telling inside, outside and straight-on corners apart
TOLERANCE_CONCAVE_CORNER = 0.05
TOLERANCE_EQUAL = 0.0001
HALF_PI = math.pi / 2


@dataclass
class Queued:
    """A held move (LinuxCNC's ``queued_canon``), in plane coordinates of the program frame."""
    row: int                 # index of its record among the held rows (``Records.held_from``)
    kind: int
    end: tuple               # (first, second)
    direction: tuple = (0.0, 0.0)   # lines: the programmed direction (gouge check)
    center: tuple = (0.0, 0.0)      # arcs
    turn: int = 0                   # arcs: LinuxCNC's turn (> 0 counter-clockwise)
    sweep: float = 0.0              # arcs: the sweep when queued (0: a corner arc)
    rate_mm_min: float = math.nan   # inverse time: LinuxCNC's feed rate for the move


def tool_inside_arc(side: int, turn: int) -> bool:
    return (side == LEFT and turn > 0) or (side == RIGHT and turn < 0)


class Compensation:
    """The look-ahead queue and the compensated moves of one run (``it.comp``)."""

    def __init__(self, it):
        self.it = it
        self.queue: list[Queued] = []
        # LinuxCNC reads the queue's front even when it has just been emptied (after M0, its
        # vector's first element is still in memory): the last front, kept for that
        self.stale_front: Queued | None = None
        self.endpoint = (0.0, 0.0)
        self.endpoint_valid = False

    # -- plane coordinates ------------------------------------------------------------------
    def _axes(self):
        return canon.PLANE_AXES[self.it.setup.plane]

    def current(self):
        """The compensated point (LinuxCNC's current_*), plane coordinates."""
        a1, a2, an = self._axes()
        p = self.it.setup.to_prog(self.it.setup.pos)
        return p[a1], p[a2], p[an]

    def programmed(self):
        a1, a2, an = self._axes()
        p = self.it.setup.comp_programmed
        return p[a1], p[a2], p[an]

    def _prog(self, x, y, z):
        a1, a2, an = self._axes()
        p = [0.0, 0.0, 0.0]
        p[a1], p[a2], p[an] = x, y, z
        return p

    def _abs(self, x, y, z):
        return self.it.setup.to_abs(self._prog(x, y, z))

    def set_current(self, x, y, z):
        self.it.setup.pos = self._abs(x, y, z)

    def set_programmed(self, x, y, z):
        self.it.setup.comp_programmed = self._prog(x, y, z)

    def front(self) -> Queued | None:
        return self.queue[0] if self.queue else self.stale_front

    # -- the queue (interp_queue.cc) --------------------------------------------------------
    def set_endpoint(self, x, y):
        self.endpoint = (x, y)
        self.endpoint_valid = True

    def _path_start(self):
        """Where the next record starts: the end of the last record, held or not."""
        s = self.it.setup
        return list(s.pos if s.path_pos is None else s.path_pos)

    def _enqueue(self, kind, end, *, center=None, turn=0, sweep=0.0, direction=(0.0, 0.0),
                 feed=math.nan, rate=math.nan):
        """Hold one compensated move to plane point ``end`` (first, second, normal)."""
        s = self.it.setup
        out = self.it.out
        pos = s.pos
        out.hold()
        row = len(out.rows) - out.held_from
        end_abs = self._abs(*end)
        if kind == canon.ARC:
            start_prog = s.to_prog(self._path_start())
            a1, a2, _ = self._axes()
            c = list(start_prog)
            c[a1], c[a2] = center
            out.motion(canon.ARC, end_abs, center=s.to_abs(c), turns=turn, feed=feed,
                       duration=math.nan if math.isnan(rate) else 0.0)
        else:
            out.motion(kind, end_abs, feed=feed,
                       duration=math.nan if math.isnan(rate) else 0.0)
        s.pos = pos                 # the caller sets the compensated point
        s.path_pos = list(end_abs)
        self.queue.append(Queued(row, kind, (end[0], end[1]), tuple(direction),
                                 tuple(center) if center is not None else (0.0, 0.0), turn,
                                 sweep, rate))

    def dequeue(self):
        """Release the held moves as they are (LinuxCNC's ``dequeue_canons``)."""
        self.endpoint_valid = False
        if not self.queue:
            return
        out = self.it.out
        for q in self.queue:
            if not math.isnan(q.rate_mm_min):
                # inverse time: LinuxCNC set a feed rate for the programmed length; each move
                # it made takes its own length at that rate
                rec = np.array([out.rows[out.held_from + q.row]], dtype=canon.MOTION_DTYPE)
                length = float(np.linalg.norm(rec["end"][0] - rec["start"][0])) \
                    if q.kind != canon.ARC else float(arcs.geometry(rec).rs274_length_mm[0])
                out.replace(out.held_from + q.row, duration_s=60.0 * length / q.rate_mm_min)
        self.stale_front = self.queue[0]
        self.queue = []
        out.release()

    def move_endpoint_and_flush(self, x, y):
        """Move the end of every held move to (x, y), check that none turned back (a gouge),
        release them; the next move starts there."""
        if not self.queue:
            return
        it = self.it
        out = it.out
        s = it.setup
        a1, a2, _ = self._axes()
        for i, q in enumerate(self.queue):
            if q.kind == canon.ARC:
                r1 = math.hypot(q.end[0] - q.center[0], q.end[1] - q.center[1])
                r2 = math.hypot(x - q.center[0], y - q.center[1])
                l2 = find_turn(self.endpoint[0], self.endpoint[1], q.center[0], q.center[1],
                               q.turn, x, y)
                if abs(r1 - r2) > 0.01 * s.scale:
                    raise it.error("BUG: cutter compensation has generated an invalid arc with "
                                   f"mismatched radii r1 {r1 / s.scale:f} r2 {r2 / s.scale:f}")
                # LinuxCNC 2.9's slack on the sweep (radians, though it depends on the units)
                slack = 0.0254 if s.metric else 0.001
                if q.sweep and self.endpoint_valid and abs(l2) > abs(q.sweep) + slack:
                    raise it.error("Arc move in concave corner cannot be reached by the tool "
                                   "without gouging")
            else:
                dot = q.direction[0] * (x - self.endpoint[0]) + \
                    q.direction[1] * (y - self.endpoint[1])
                if self.endpoint_valid and dot < 0:
                    what = "traverse" if q.kind == canon.RAPID else "feed"
                    raise it.error(f"Straight {what} in concave corner cannot be reached by the "
                                   "tool without gouging")
            q.end = (x, y)
            row = out.rows[out.held_from + q.row]
            end = s.to_prog(list(row[4]))
            end[a1], end[a2] = x, y
            fields = {"end": s.to_abs(end)}
            if i:       # it starts where the move before it now ends
                start = s.to_prog(list(row[3]))
                start[a1], start[a2] = x, y
                fields["start"] = s.to_abs(start)
            out.replace(out.held_from + q.row, **fields)
            s.path_pos = list(fields["end"])
        self.dequeue()
        self.set_endpoint(x, y)

    # -- G40 / G41 / G42 ----------------------------------------------------------------------
    def turn_on(self, code: int, w: dict) -> None:
        """G41 (410) / G42 (420) with the tool table's D, G41.1 / G42.1 with the diameter D."""
        it = self.it
        s = it.setup
        side = LEFT if code in (410, 411) else RIGHT
        g = code // 10
        if s.plane not in (17, 18):
            raise it.error("Cutter radius compensation allowed only in XY, XZ planes")
        if s.comp_side:
            raise it.error("Cannot turn cutter radius comp on when on")
        if code in (411, 421):
            if "d" not in w:
                raise it.error(f"G{g}.1 with no D word")
            radius = w["d"] * s.scale / 2.0
            if "l" in w:
                if s.plane != 18:
                    raise it.error(f"G{g}.1 with L word, but plane is not G18")
                if int(w["l"]) not in (0, 9):
                    # the lathe tool orientations move the controlled point off the tool's
                    # centre; this machine is a mill
                    raise it.error(f"G{g}.1 L{w['l']:g}: lathe tool orientations are not "
                                   "supported (mill tools only: L0 or L9)")
        else:
            if "d" in w:
                d = w["d"]
                tool = int(d + 0.5)
                if abs(tool - d) >= 0.0001:
                    raise it.error(f"G{g} requires D word to be a whole number")
                if tool < 0:
                    raise it.error("Negative d word tool radius index used")
            else:
                tool = s.tool
            if tool == 0:
                tool = s.tool
            named = f"G{g} D{w['d']:g}" if "d" in w else f"G{g}"
            if not tool:
                raise it.error(f"{named}: no tool in the spindle, so the tool diameter is "
                               "unknown")
            radius = s.tools[tool][1] / 2.0 if tool in s.tools else math.nan
            if math.isnan(radius):
                raise it.error(f"{named}: the diameter of tool {tool} is unknown (give it with "
                               "--tool-table, --tool or the machine file's tools)")
        if radius < 0.0:          # LinuxCNC: a negative radius swaps the side
            radius = -radius
            side = RIGHT if side == LEFT else LEFT
        s.comp_radius = radius
        s.comp_side = side

    def turn_off(self) -> None:
        """G40: the held move ends where it was computed; the next move must be straight and
        starts from the programmed point."""
        s = self.it.setup
        if s.comp_side and s.comp_radius > 0.0 and not s.comp_first_move:
            cx, cy, _ = self.current()
            self.move_endpoint_and_flush(cx, cy)
            self.dequeue()
            s.pos = s.to_abs(s.comp_programmed)
            s.arc_not_allowed = True
        s.comp_side = 0
        s.comp_first_move = True

    def program_end(self) -> None:
        """M2 / M30 (and the end of the file): the held moves go out as they are."""
        self.dequeue()
        self.it.setup.comp_side = 0
        self.it.setup.comp_first_move = True

    def active(self) -> bool:
        s = self.it.setup
        return bool(s.comp_side) and s.comp_radius > 0.0

    # -- inverse time ---------------------------------------------------------------------------
    def _rate(self, length_mm: float) -> float:
        """LinuxCNC's inverse-time feed rate for a move of the programmed length, mm/min."""
        s = self.it.setup
        if s.feed_mode != 930:
            return math.nan
        return max(0.1 * s.scale, length_mm * s.feed)

    # -- straight moves -------------------------------------------------------------------------
    def straight(self, kind: int, end_prog: list, feed: float) -> None:
        """G0 / G1 to the programmed point ``end_prog`` (program frame)."""
        it = self.it
        s = it.setup
        a1, a2, an = self._axes()
        px, py, pz = end_prog[a1], end_prog[a2], end_prog[an]
        cx, cy, cz = self.current()
        rate = math.nan
        if kind == canon.FEED:
            # LinuxCNC prices the programmed move (from the programmed point)
            start = s.comp_programmed if not s.comp_first_move else s.to_prog(s.pos)
            rate = self._rate(math.dist(start, end_prog))
        if s.comp_first_move:
            self._straight_entry(kind, px, py, pz, cx, cy, feed, rate)
        else:
            self._straight_next(kind, px, py, pz, cx, cy, cz, feed, rate)
        self.set_programmed(px, py, pz)

    def _straight_entry(self, kind, px, py, pz, cx, cy, feed, rate):
        """convert_straight_comp1: the entry move ends one radius square off its end point."""
        s = self.it.setup
        radius = s.comp_radius
        if math.hypot(px - cx, py - cy) <= radius:
            raise self.it.error("Length of cutter compensation entry move is not greater than "
                                "the tool radius")
        alpha = math.atan2(py - cy, px - cx) + (HALF_PI if s.comp_side == LEFT else -HALF_PI)
        ex, ey = px + radius * math.cos(alpha), py + radius * math.sin(alpha)
        self.set_endpoint(cx, cy)
        self._enqueue(kind, (ex, ey, pz), direction=(math.cos(alpha), math.sin(alpha)),
                      feed=feed, rate=rate)
        s.comp_first_move = False
        self.set_current(ex, ey, pz)

    def _straight_next(self, kind, px, py, pz, cx, cy, cz, feed, rate):
        """convert_straight_comp2: the corner with the move before, then the offset line."""
        it = self.it
        s = it.setup
        opx, opy, opz = self.programmed()
        if px == opx and py == opy:          # no motion in the plane
            self._enqueue(kind, (cx, cy, pz), direction=(0.0, 0.0), feed=feed, rate=rate)
            self.set_current(cx, cy, pz)
            return
        side = s.comp_side
        radius = s.comp_radius
        small = TOLERANCE_CONCAVE_CORNER
        theta = math.atan2(cy - opy, cx - opx)
        alpha = math.atan2(py - opy, px - opx)
        if side == LEFT:
            if theta < alpha:
                theta += 2 * math.pi
            beta = theta - alpha - HALF_PI
            gamma = HALF_PI
        else:
            if alpha < theta:
                alpha += 2 * math.pi
            beta = alpha - theta - HALF_PI
            gamma = -HALF_PI
        end_x = px + radius * math.cos(alpha + gamma)
        end_y = py + radius * math.sin(alpha + gamma)
        mid_x = opx + radius * math.cos(alpha + gamma)
        mid_y = opy + radius * math.sin(alpha + gamma)
        front = self.front()
        if beta < -small or beta > math.pi + small:
            concave = True
        elif beta > math.pi - small and self.queue and front.kind == canon.ARC and \
                ((side == RIGHT and front.turn > 0) or (side == LEFT and front.turn < 0)):
            # LinuxCNC's "h" shape: over the round part, then beside the straight one; it
            # stays on the outside rather than looping around
            concave = True
        else:
            concave = False
        if not concave and beta > small:        # outside corner: an arc about it
            self.move_endpoint_and_flush(cx, cy)
            if kind == canon.FEED:
                self._enqueue(canon.ARC, (mid_x, mid_y, cz), center=(opx, opy),
                              turn=-1 if side == LEFT else 1, feed=feed, rate=rate)
            else:
                # no arc for a rapid: a traverse to where the arc would end
                self._enqueue(canon.RAPID, (mid_x, mid_y, cz))
            self.dequeue()
            self.set_endpoint(mid_x, mid_y)
        elif concave:
            if front is None or front.kind != canon.ARC:      # line -> line
                halfcorner = (beta + math.pi) / 2.0
                if halfcorner == 0.0:
                    raise it.error("Zero degree inside corner is invalid for cutter "
                                   "compensation")
                retreat = radius / math.tan(halfcorner)
                self.move_endpoint_and_flush(cx + retreat * math.cos(theta + gamma),
                                             cy + retreat * math.sin(theta + gamma))
            else:                                            # arc -> line
                prev = front
                oldrad = math.hypot(prev.center[1] - prev.end[1], prev.center[0] - prev.end[0])
                base_dir = math.atan2(py - opy, px - opx)
                th = base_dir + HALF_PI if prev.turn > 0 else base_dir - HALF_PI
                phi = math.atan2(prev.center[1] - opy, prev.center[0] - opx)
                inside = tool_inside_arc(side, prev.turn)
                oldrad_uncomp = oldrad + radius if inside else oldrad - radius
                d = oldrad_uncomp * math.cos(th - phi)
                lim = ((d - radius) if inside else (d + radius)) / oldrad
                if lim > 1.0 or lim < -1.0:
                    raise it.error("Arc to straight motion makes a corner the compensated tool "
                                   "can't fit in without gouging")
                if inside:
                    ang = (-math.acos(lim) if prev.turn > 0 else math.acos(lim)) + th + math.pi
                else:
                    ang = (math.acos(lim) if prev.turn > 0 else -math.acos(lim)) + th + math.pi
                self.move_endpoint_and_flush(prev.center[0] + oldrad * math.cos(ang),
                                             prev.center[1] + oldrad * math.sin(ang))
        else:                   # straight on (or a tangent arc -> line)
            self.dequeue()
            self.set_endpoint(cx, cy)
        self._enqueue(kind, (end_x, end_y, pz), direction=(px - opx, py - opy),
                      feed=feed, rate=rate)
        self.set_current(end_x, end_y, pz)

    # -- arcs -------------------------------------------------------------------------------------
    def arc(self, code: int, w: dict, end_prog: list, turns_extra: int, feed: float) -> None:
        """G2 (20) / G3 (30) to the programmed point ``end_prog``."""
        it = self.it
        s = it.setup
        a1, a2, an = self._axes()
        ex, ey, ez = end_prog[a1], end_prog[a2], end_prog[an]
        offs = {17: ("i", "j"), 18: ("k", "i")}[s.plane]
        o1, o2 = w.get(offs[0], 0.0) * s.scale, w.get(offs[1], 0.0) * s.scale
        if s.comp_first_move:
            self._arc_entry(code, w, ex, ey, ez, o1, o2, turns_extra, feed)
        else:
            self._arc_next(code, w, ex, ey, ez, o1, o2, turns_extra, feed)

    def _centre(self, code, w, x1, y1, ex, ey, o1, o2):
        s = self.it.setup
        if "r" in w:
            return arc_data_r(self.it, code == 20, x1, y1, ex, ey, w["r"] * s.scale)
        return arc_data_ijk(self.it, s.plane, x1, y1, ex, ey, o1, o2)

    def _arc_entry(self, code, w, end_x, end_y, end_z, o1, o2, turns_extra, feed):
        """convert_arc_comp1: an arc through the programmed end, tangent to the tool."""
        it = self.it
        s = it.setup
        side = s.comp_side
        radius = s.comp_radius
        cx, cy, cz = self.current()
        if math.hypot(end_x - cx, end_y - cy) <= radius:
            raise it.error("Radius of cutter compensation entry arc is not greater than the "
                           "tool radius")
        inside_move = (side == LEFT and code == 30) or (side == RIGHT and code == 20)
        if "r" in w and abs(w["r"] * s.scale) <= radius and inside_move:
            raise it.error("Tool radius not less than arc radius with comp")
        center_x, center_y = self._centre(code, w, cx, cy, end_x, end_y, o1, o2)
        if "r" not in w and math.hypot(center_x - cx, center_y - cy) <= radius and inside_move:
            raise it.error("Tool radius not less than arc radius with comp")
        turn = -turns_extra if code == 20 else turns_extra
        rate = self._rate(arc_length(cx, cy, cz, center_x, center_y, turn, end_x, end_y, end_z))
        if tool_inside_arc(side, turn):
            gamma = math.atan2(center_y - end_y, center_x - end_x)
        else:
            gamma = math.atan2(end_y - center_y, end_x - center_x)
        s.comp_first_move = False
        self.set_programmed(end_x, end_y, end_z)
        end_x += radius * math.cos(gamma)
        end_y += radius * math.sin(gamma)
        # the compensated arc's centre: on the line from its end toward the programmed centre,
        # as far from the end as from the start
        b_len = math.hypot(cy - end_y, cx - end_x) / 2.0
        ab_ang = math.atan2(center_y - end_y, center_x - end_x)
        a_ang = math.atan2(cy - end_y, cx - end_x) - ab_ang
        if abs(math.cos(a_ang)) < TOLERANCE_EQUAL:
            raise it.error("Tool radius not less than arc radius with comp")
        c_len = b_len / math.cos(a_ang)
        center_x = end_x + c_len * math.cos(ab_ang)
        center_y = end_y + c_len * math.sin(ab_ang)
        self._enqueue(canon.ARC, (end_x, end_y, end_z), center=(center_x, center_y), turn=turn,
                      sweep=find_turn(cx, cy, center_x, center_y, turn, end_x, end_y),
                      feed=feed, rate=rate)
        self.set_current(end_x, end_y, end_z)

    def _arc_next(self, code, w, end_x, end_y, end_z, o1, o2, turns_extra, feed):
        """convert_arc_comp2: the corner with the move before, then the offset arc."""
        it = self.it
        s = it.setup
        opx, opy, opz = self.programmed()
        cx, cy, cz = self.current()
        centerx, centery = self._centre(code, w, opx, opy, end_x, end_y, o1, o2)
        turn = -turns_extra if code == 20 else turns_extra
        rate = self._rate(arc_length(opx, opy, opz, centerx, centery, turn, end_x, end_y, end_z))
        side = s.comp_side
        radius = s.comp_radius
        small = TOLERANCE_CONCAVE_CORNER
        arc_radius = math.hypot(centerx - end_x, centery - end_y)
        theta = math.atan2(cy - opy, cx - opx)
        theta = theta - HALF_PI if side == LEFT else theta + HALF_PI
        delta = math.atan2(centery - opy, centerx - opx)
        alpha = delta - HALF_PI if code == 30 else delta + HALF_PI
        beta = theta - alpha if side == LEFT else alpha - theta
        if beta > 1.5 * math.pi:
            beta -= 2 * math.pi
        elif beta < -HALF_PI:
            beta += 2 * math.pi
        if (side == LEFT and code == 30) or (side == RIGHT and code == 20):
            gamma = math.atan2(centery - end_y, centerx - end_x)     # cutting inside the arc
            if arc_radius <= radius:
                raise it.error("Tool radius not less than arc radius with comp")
        else:
            gamma = math.atan2(end_y - centery, end_x - centerx)
            delta += math.pi
        new_end_x = end_x + radius * math.cos(gamma)
        new_end_y = end_y + radius * math.sin(gamma)
        sweep = find_turn(opx, opy, centerx, centery, turn, end_x, end_y)
        front = self.front()
        if beta < -small or beta > math.pi + small or \
                (abs(beta - math.pi) < small and not tool_inside_arc(side, turn)):
            # inside corner (LinuxCNC also takes the tangent "m" and "h" shapes for one)
            inside = tool_inside_arc(side, turn)
            if front is None or front.kind != canon.ARC:       # line -> arc
                cyy = arc_radius * math.sin(beta - HALF_PI)
                if inside:
                    dist = arc_radius - radius
                    lim = (cyy + radius) / dist
                else:
                    dist = arc_radius + radius
                    lim = (cyy - radius) / dist
                if lim > 1.0 or lim < -1.0:
                    raise it.error("Arc move in concave corner cannot be reached by the tool "
                                   "without gouging")
                if inside:
                    ang = theta + math.asin(lim) if turn > 0 else theta - math.asin(lim)
                else:
                    ang = theta + math.pi - math.asin(lim) if turn > 0 else \
                        theta + math.pi + math.asin(lim)
                self.move_endpoint_and_flush(centerx + dist * math.cos(ang),
                                             centery + dist * math.sin(ang))
            else:                                             # arc -> arc
                prev = front
                oldrad = math.hypot(prev.center[1] - prev.end[1], prev.center[0] - prev.end[0])
                newrad = arc_radius - radius if inside else arc_radius + radius
                arc_cc = math.hypot(prev.center[1] - centery, prev.center[0] - centerx)
                if oldrad == 0 or arc_cc == 0:
                    raise it.error("Arc to arc motion is invalid because the arcs have the same "
                                   "center")
                a = (oldrad ** 2 + arc_cc ** 2 - newrad ** 2) / (2 * oldrad * arc_cc)
                if a > 1.0 or a < -1.0:
                    raise it.error("Arc to arc motion makes a corner the compensated tool can't "
                                   "fit in without gouging")
                pullback = math.acos(a)
                cc_dir = math.atan2(centery - prev.center[1], centerx - prev.center[0])
                if tool_inside_arc(side, prev.turn):
                    direction = cc_dir + pullback if turn > 0 else cc_dir - pullback
                else:
                    direction = cc_dir - pullback if turn > 0 else cc_dir + pullback
                self.move_endpoint_and_flush(prev.center[0] + oldrad * math.cos(direction),
                                             prev.center[1] + oldrad * math.sin(direction))
        elif beta > small:          # outside corner: an arc about it, then the arc
            midx = opx + radius * math.cos(delta)
            midy = opy + radius * math.sin(delta)
            self.dequeue()
            self._enqueue(canon.ARC, (midx, midy, cz), center=(opx, opy),
                          turn=-1 if side == LEFT else 1, feed=feed, rate=rate)
            self.dequeue()
            self.set_endpoint(midx, midy)
        else:                       # tangent
            self.dequeue()
            self.set_endpoint(cx, cy)
        self._enqueue(canon.ARC, (new_end_x, new_end_y, end_z), center=(centerx, centery),
                      turn=turn, sweep=sweep, feed=feed, rate=rate)
        self.set_programmed(end_x, end_y, end_z)
        self.set_current(new_end_x, new_end_y, end_z)
