"""Hypothesis strategies for random G-code: valid programs (which rs274 accepts too) and
corrupted ones (valid programs with characters, words, bytes or lines damaged).

``valid_programs()`` tracks the position as it writes, so every arc it makes is geometrically
consistent (centre format within LinuxCNC's radius tolerance after rounding, radius format with
the chord shorter than the diameter) and every canned cycle has R above the bottom.
"""
from __future__ import annotations

import math

from hypothesis import strategies as st

PLANE_AXES = {17: ("X", "Y", "Z", "I", "J"), 18: ("Z", "X", "Y", "K", "I"),
              19: ("Y", "Z", "X", "J", "K")}


def _num(v: float) -> str:
    s = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


coord = st.integers(min_value=-400, max_value=400).map(lambda i: i / 8.0)   # exact in binary
small = st.integers(min_value=1, max_value=80).map(lambda i: i / 8.0)


angle = st.integers(min_value=-1440, max_value=1440).map(lambda i: i / 8.0)    # deg, exact


@st.composite
def valid_programs(draw, max_blocks: int = 25, rotary: str = "") -> str:
    """A program LinuxCNC runs: moves, arcs (3 planes, IJK/R, helix, turns), cycles, offsets,
    units, distance modes, expressions, parameters, probes and a small O-word loop. With
    ``rotary`` (the machine's rotary axes, e.g. "ac"), moves, arcs, probes, G28/G30 and the
    offsets take words of those axes too, and blocks of their own turn them alone (G0/G1 at a
    feed in degrees per minute, inverse time, G53), set their offsets (G10 L2/L20, G92, G52)
    and print their parameters."""
    def rot(k_max=None):
        """Words of a few of the rotary axes (none at times), e.g. " A12.5 C-90"."""
        if not rotary:
            return ""
        letters = draw(st.lists(st.sampled_from(rotary.upper()), max_size=len(rotary), unique=True))
        return "".join(f" {a}{_num(draw(angle))}" for a in letters)

    lines = []
    metric = draw(st.booleans())
    lines.append("G21" if metric else "G20")
    lines.append("G90 G17 G94 G80 G40 G49 G54")
    feed = draw(st.sampled_from([60, 120, 300, 1000]))
    lines.append(f"F{feed}")
    pos = {"X": 0.0, "Y": 0.0, "Z": 0.0}
    incremental = False
    plane = 17
    lines.append("G0 X0 Y0 Z0")
    label = 100
    n = draw(st.integers(min_value=1, max_value=max_blocks))
    for _ in range(n):
        kind = draw(st.sampled_from(["rapid", "feed", "feed", "arc_ijk", "arc_ijk", "arc_r",
                                     "helix", "plane", "distance", "cycle", "offset", "g92",
                                     "expr", "loop", "blend", "dwell", "g52", "g53", "home",
                                     "tlo", "inverse", "rotation", "units", "tool", "probe"]
                                    + (["turn", "turn", "turn_inverse", "turn_offsets",
                                        "turn_g53"] if rotary else [])))
        if kind in ("rapid", "feed"):
            axes = draw(st.lists(st.sampled_from("XYZ"), min_size=1, max_size=3, unique=True))
            words = []
            for a in axes:
                v = draw(coord)
                words.append(f"{a}{_num(v)}")
                pos[a] = pos[a] + v if incremental else v
            lines.append(("G0 " if kind == "rapid" else "G1 ") + " ".join(words) + rot())
        elif kind == "turn":
            # the rotary axes alone: F in degrees per minute
            words = rot() or f" {rotary[0].upper()}{_num(draw(angle))}"
            lines.append(draw(st.sampled_from(["G0", "G1", "G1"])) + words)
            lines.append("(DEBUG, at #5423 #5424 #5425 #<_a> #<_abs_c>)")
        elif kind == "turn_inverse":
            words = rot() or f" {rotary[-1].upper()}{_num(draw(angle))}"
            x = f" X{_num(draw(coord))}" if draw(st.booleans()) else ""
            lines.append(f"G93 G90 G1{x}{words} F{draw(st.sampled_from([0.5, 1, 2, 4]))}")
            lines.append(f"G94 F{feed}" + ("\nG91" if incremental else ""))
            if x:
                pos["X"] = float(x[2:])
        elif kind == "turn_g53":
            lines.append(f"G90 G53 G{draw(st.sampled_from([0, 1]))}" + (rot() or " " + rotary[0].upper() + "0"))
            lines.append("G91" if incremental else "G90")
        elif kind == "turn_offsets":
            # their offsets: G5x origins (L2, L20), G92 and its variants, G52, then their
            # parameters, G28/G30 with their stored angles
            a = rotary[0].upper()
            lines.append(f"G10 L2 P{draw(st.integers(1, 3))}{rot() or ' ' + a + '10'}")
            lines.append(f"G10 L20 P0{rot() or ' ' + a + '-5'}")
            lines.append(f"G0{rot() or ' ' + a + '1'}")
            lines.append(draw(st.sampled_from([f"G92{rot() or ' ' + a + '3'}",
                                               f"G52{rot() or ' ' + a + '7'}"])))
            lines.append(f"G1{rot() or ' ' + a + '2'}")
            if draw(st.booleans()):
                lines.append("G92.2")
                lines.append(f"G0{rot() or ' ' + a + '4'}")
                lines.append("G92.3")
            lines.append("(DEBUG, offsets #5224 #5226 #5244 #5214 #5216 #5164 #5186 #5423)")
            lines.append(draw(st.sampled_from(["G28.1", "G30.1"])))
            lines.append(f"G0{rot() or ' ' + a + '9'}")
            lines.append(draw(st.sampled_from(["G28", "G30", f"G28 {a}0", f"G30{rot() or ' X0'}"])))
            lines.append("G92.1")
            lines.append("G54")
            lines.append("G90 G0 X0 Y0 Z0" + ("\nG91" if incremental else ""))
            pos = {"X": 0.0, "Y": 0.0, "Z": 0.0}
        elif kind in ("arc_ijk", "arc_r", "helix"):
            a1, a2, an, i1, i2 = PLANE_AXES[plane]
            r = draw(small)
            phi0 = draw(st.integers(min_value=0, max_value=7)) * math.pi / 4
            dphi = draw(st.integers(min_value=1, max_value=7)) * math.pi / 4
            cw = draw(st.booleans())
            # centre so that the current point is at angle phi0 on the circle
            c1 = pos[a1] - r * math.cos(phi0)
            c2 = pos[a2] - r * math.sin(phi0)
            phi1 = phi0 - dphi if cw else phi0 + dphi
            e1 = round(c1 + r * math.cos(phi1), 4)
            e2 = round(c2 + r * math.sin(phi1), 4)
            code = "G2" if cw else "G3"
            words = []
            if incremental:
                words += [f"{a1}{_num(e1 - pos[a1])}", f"{a2}{_num(e2 - pos[a2])}"]
            else:
                words += [f"{a1}{_num(e1)}", f"{a2}{_num(e2)}"]
            if kind == "helix":
                dz = draw(small)
                words.append(f"{an}{_num(dz if incremental else pos[an] + dz)}")
                pos[an] += dz
                turns = draw(st.integers(min_value=1, max_value=3))
                if turns > 1:
                    words.append(f"P{turns}")
            if kind == "arc_r":
                chord = math.hypot(e1 - pos[a1], e2 - pos[a2])
                if chord < 1e-3:
                    continue
                rr = max(r, chord / 2 + 0.01)
                long_arc = dphi > math.pi
                words.append(f"R{_num(-rr if long_arc else rr)}")
            else:
                words += [f"{i1}{_num(round(c1 - pos[a1], 4))}",
                          f"{i2}{_num(round(c2 - pos[a2], 4))}"]
            pos[a1], pos[a2] = e1, e2
            lines.append(code + " " + " ".join(words) + rot())
        elif kind == "plane":
            plane = draw(st.sampled_from([17, 18, 19]))
            lines.append(f"G{plane}")
        elif kind == "distance":
            incremental = draw(st.booleans())
            lines.append("G91" if incremental else "G90")
        elif kind == "cycle":
            if plane != 17:
                lines.append("G17")
                plane = 17
            code = draw(st.sampled_from(["G81", "G82", "G83", "G73", "G85", "G89"]))
            retract = draw(st.sampled_from(["G98", "G99"]))
            x, y = draw(coord), draw(coord)
            depth = draw(small)
            rplane = draw(st.integers(min_value=0, max_value=16)) / 8.0
            if incremental:
                words = f"X{_num(x)} Y{_num(y)} R{_num(rplane)} Z{_num(-depth - rplane)}"
            else:
                words = f"X{_num(x)} Y{_num(y)} R{_num(pos['Z'] + rplane)} " \
                        f"Z{_num(pos['Z'] - depth)}"
            if code in ("G82", "G89"):
                words += " P0.5"
            if code in ("G83", "G73"):
                words += f" Q{_num(draw(small))}"
            repeats = draw(st.integers(min_value=1, max_value=3)) if incremental else 1
            if repeats > 1:
                words += f" L{repeats}"
            lines.append(f"{retract} {code} {words}")
            lines.append("G80")
            # where the cycle leaves the tool depends on the retract mode: resynchronise
            lines.append("G90 G0 X0 Y0 Z0" + ("\nG91" if incremental else ""))
            pos = {"X": 0.0, "Y": 0.0, "Z": 0.0}
        elif kind == "offset":
            p = draw(st.integers(min_value=1, max_value=6))
            ox, oy, oz = draw(coord), draw(coord), draw(coord)
            lines.append(f"G10 L2 P{p} X{_num(ox)} Y{_num(oy)} Z{_num(oz)}")
            lines.append(f"G{53 + p}" if p <= 6 else "G54")
            lines.append("G90 G0 X0 Y0 Z0" + ("\nG91" if incremental else ""))
            pos = {"X": 0.0, "Y": 0.0, "Z": 0.0}
        elif kind == "expr":
            a, b = draw(coord), draw(small)
            lines.append(f"#1 = [{_num(a)} + {_num(b)} * 2]")
            lines.append(f"#<depth> = [#1 / 2 - SQRT[{_num(b * b)}]]")
            lines.append("G1 X#1 Y[#<depth> + 1]" if not incremental else "G90 G1 X#1 Y[#<depth> + 1]\nG91")
            pos["X"] = a + b * 2
            pos["Y"] = (a + b * 2) / 2 - b + 1
        elif kind == "loop":
            count = draw(st.integers(min_value=1, max_value=3))
            step = draw(small)
            label += 1   # LinuxCNC wants each block label used once in a file
            lines.append("#2 = 0")
            lines.append(f"o{label} while [#2 LT {count}]")
            lines.append("  #2 = [#2 + 1]")
            lines.append(f"  G91 G1 X{_num(step)}")
            lines.append(f"o{label} endwhile")
            lines.append("G91" if incremental else "G90")
            pos["X"] += step * count
        elif kind == "blend":
            lines.append(draw(st.sampled_from(["G64 P0.01", "G64", "G61", "G64 P0.05 Q0.01"])))
        elif kind == "dwell":
            lines.append("G4 P0.25")
        elif kind in ("g92", "g52", "g53", "home", "tlo", "rotation"):
            # each of these leaves program coordinates changed: resynchronise afterwards
            if kind == "g92":
                lines.append(f"G90 G92 X{_num(draw(coord))} Y{_num(draw(coord))}")
                lines.append(f"G1 X{_num(draw(coord))} Y{_num(draw(coord))}")
                if draw(st.booleans()):
                    lines.append("G92.2")          # suspend, keep the stored values
                    lines.append(f"G1 X{_num(draw(coord))}")
                    lines.append("G92.3")          # restore them
                    lines.append(f"G1 Y{_num(draw(coord))}")
                lines.append("G92.1")
            elif kind == "g52":
                lines.append(f"G52 X{_num(draw(coord))} Y{_num(draw(coord))} Z{_num(draw(coord))}")
                lines.append(f"G1 X{_num(draw(coord))} Y{_num(draw(coord))}")
                lines.append("G52 X0 Y0 Z0")
            elif kind == "g53":
                lines.append(f"G90 G53 G0 X{_num(draw(coord))} Z{_num(draw(coord))}")
                lines.append(f"G53 G1 Y{_num(draw(coord))}")
            elif kind == "home":
                lines.append(f"G90 G0 X{_num(draw(coord))} Y{_num(draw(coord))}")
                lines.append(draw(st.sampled_from(["G28.1", "G30.1"])))
                lines.append(f"G0 X{_num(draw(coord))} Z{_num(draw(coord))}")
                lines.append(draw(st.sampled_from(["G28", "G30", "G28 Z0", "G30 X1"])))
            elif kind == "tlo":
                lines.append(f"G43.1 Z{_num(draw(coord))}")
                lines.append(f"G90 G1 X{_num(draw(coord))} Z{_num(draw(coord))}")
                lines.append("G49")
            else:
                lines.append(f"G10 L2 P0 R{draw(st.integers(min_value=-90, max_value=90))}")
                if plane != 17:
                    lines.append("G17")
                    plane = 17
                x, y = draw(coord), draw(coord)
                lines.append(f"G90 G1 X{_num(x)} Y{_num(y)}")
                lines.append(f"G3 X{_num(x + 2)} Y{_num(y)} I1 J0")
                lines.append("G10 L2 P0 R0")
            lines.append("G90 G0 X0 Y0 Z0" + ("\nG91" if incremental else ""))
            pos = {"X": 0.0, "Y": 0.0, "Z": 0.0}
        elif kind == "inverse":
            x, y = draw(coord), draw(coord)
            minutes = draw(st.sampled_from([0.5, 1, 2, 4]))
            lines.append(f"G93 G90 G1 X{_num(x)} Y{_num(y)} F{_num(1 / minutes)}")
            lines.append(f"G94 F{feed}" + ("\nG91" if incremental else ""))
            pos["X"], pos["Y"] = x, y
        elif kind == "units":
            metric = not metric
            lines.append("G21" if metric else "G20")
            f = 25.4 if metric else 1 / 25.4
            pos = {a: round(v * f, 4) for a, v in pos.items()}
            lines.append("G90 G0 " + " ".join(f"{a}{_num(v)}" for a, v in pos.items())
                         + ("\nG91" if incremental else ""))
        elif kind == "probe":
            # rs274's simulated probe: the result parameters and the rest point it continues from
            # (G38.3/G38.5: no error when the target is where the tool stands)
            code = draw(st.sampled_from(["G38.3", "G38.5"]))
            lines.append(f"G90 {code} X{_num(draw(coord))} Z{_num(draw(coord))}" + rot())
            lines.append("(DEBUG, probe #5061 #5062 #5063 #5070 at #5420 #5421 #5422)"
                         if not rotary else
                         "(DEBUG, probe #5061 #5063 #5064 #5066 #5070 at #5420 #5422 #5423 #5425)")
            lines.append("G1 Z[#5063 + 1]")
            lines.append("G90 G0 X0 Y0 Z0" + ("\nG91" if incremental else ""))
            pos = {"X": 0.0, "Y": 0.0, "Z": 0.0}
        elif kind == "tool":
            t = draw(st.integers(min_value=1, max_value=3))   # rs274's built-in table: 1-3
            lines.append(draw(st.sampled_from([f"T{t} M6", f"M61 Q{t}", f"M3 S{100 * t}", "M5",
                                               "M0", "M1", "M8", "M9"])))
    lines.append("M2")
    return "\n".join(lines) + "\n"


_ALPHABET = list("GMXYZIJKFRPQLNO#[]()<>=+-*/.;%@^ \t0123456789") + ["\n", "sub", "while",
                                                                      "call", "endsub"]


@st.composite
def corrupted_programs(draw) -> bytes:
    """A valid program damaged in a few places (bytes: it may not even be text any more)."""
    text = draw(valid_programs(max_blocks=12))
    data = bytearray(text.encode())
    for _ in range(draw(st.integers(min_value=1, max_value=4))):
        op = draw(st.sampled_from(["delete", "insert", "replace", "bytes", "duplicate_line",
                                   "drop_line", "truncate", "swap"]))
        if not data:
            break
        i = draw(st.integers(min_value=0, max_value=len(data) - 1))
        if op == "delete":
            del data[i:i + draw(st.integers(min_value=1, max_value=4))]
        elif op == "insert":
            data[i:i] = draw(st.sampled_from(_ALPHABET)).encode()
        elif op == "replace":
            data[i:i + 1] = draw(st.sampled_from(_ALPHABET)).encode()
        elif op == "bytes":
            data[i:i] = draw(st.binary(min_size=1, max_size=3))
        elif op in ("duplicate_line", "drop_line"):
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(min_value=0, max_value=len(lines) - 1))
            if op == "duplicate_line":
                lines.insert(k, lines[k])
            else:
                del lines[k]
            data = bytearray(b"\n".join(lines))
        elif op == "truncate":
            del data[i:]
        elif op == "swap" and i + 1 < len(data):
            data[i], data[i + 1] = data[i + 1], data[i]
    return bytes(data)


@st.composite
def compensated_contours(draw) -> str:
    """A closed contour cut with cutter radius compensation, as LinuxCNC runs it (or rejects it:
    a random star polygon may have inside corners the tool cannot reach).

    A star-shaped polygon about the origin (3 to 7 vertices, in the XY or the XZ plane), some of
    its edges arcs (R or centre format, bulging either way), a random tool radius (G41.1/G42.1 D,
    either side), an entry move from well outside to the first vertex, once around and along
    the first edge again, a Z move on the way, then G40 and an exit move. Vertices are multiples
    of 1/8 so that the printed program is exact."""
    plane = draw(st.sampled_from([17, 17, 18]))
    a1, a2, an, o1, o2 = PLANE_AXES[plane]
    n = draw(st.integers(min_value=3, max_value=7))
    angles = sorted(draw(st.lists(st.integers(min_value=0, max_value=359), min_size=n, max_size=n,
                                  unique=True)))
    radii = draw(st.lists(st.integers(min_value=80, max_value=320), min_size=n, max_size=n))
    pts = [(round(r / 8 * math.cos(math.radians(a)) * 8) / 8,
            round(r / 8 * math.sin(math.radians(a)) * 8) / 8) for a, r in zip(angles, radii)]
    if draw(st.booleans()):
        pts = pts[::-1]                     # clockwise as well as counter-clockwise
    if len(set(pts)) < len(pts):
        pts = list(dict.fromkeys(pts))
    tool_d = draw(st.integers(min_value=1, max_value=48)) / 8
    side = draw(st.sampled_from(["G41.1", "G42.1"]))
    lines = ["G21 G90 G94 G40 G49 G54", f"G{plane}", "F300"]
    first = pts[0]
    far = (first[0] * 2.5 + 5, first[1] * 2.5 + 5)
    lines.append(f"G0 {a1}{_num(far[0])} {a2}{_num(far[1])} {an}1")
    lines.append(f"{side} D{_num(tool_d)}")
    lines.append(f"G1 {a1}{_num(first[0])} {a2}{_num(first[1])}")
    lines.append(f"G1 {an}0")
    path = pts[1:] + [pts[0], pts[1 % len(pts)]]
    prev = first
    for p in path:
        chord = math.dist(prev, p)
        kind = draw(st.sampled_from(["line", "line", "arc"]))
        if kind == "arc" and chord > 0:
            g = draw(st.sampled_from(["G2", "G3"]))
            k = draw(st.integers(min_value=9, max_value=40)) / 16       # R = k * chord
            r = max(k, 0.5625) * chord
            if draw(st.booleans()):
                lines.append(f"{g} {a1}{_num(p[0])} {a2}{_num(p[1])} R{_num(round(r * 1e4) / 1e4)}")
            else:
                half = chord / 2
                h = math.sqrt(max(r * r - half * half, 0.0))
                ux, uy = (p[0] - prev[0]) / chord, (p[1] - prev[1]) / chord
                sgn = -1.0 if g == "G2" else 1.0      # centre left of the chord for G3 short arcs
                cx = (prev[0] + p[0]) / 2 - sgn * h * uy
                cy = (prev[1] + p[1]) / 2 + sgn * h * ux
                lines.append(f"{g} {a1}{_num(p[0])} {a2}{_num(p[1])} "
                             f"{o1}{_num(cx - prev[0])} {o2}{_num(cy - prev[1])}")
        else:
            lines.append(f"G1 {a1}{_num(p[0])} {a2}{_num(p[1])}")
        prev = p
    lines.append(f"G1 {an}1")
    lines.append("G40")
    lines.append(f"G1 {a1}{_num(far[0])} {a2}{_num(far[1])}")
    lines.append("M2")
    return "\n".join(lines) + "\n"


@st.composite
def spline_programs(draw) -> str:
    """Runs of G5 / G5.1 / G5.2-G5.3 blocks between straight moves, in the XY plane, as LinuxCNC
    accepts them (both I and J, both P and Q, positive weights, enough NURBS control points),
    sometimes with one of LinuxCNC's spline errors (a missing word, too few NURBS points)."""
    lines = [draw(st.sampled_from(["G21", "G20"])), "G90 G17 G94 G40", "F300", "G0 X0 Y0 Z0"]
    for _ in range(draw(st.integers(min_value=1, max_value=6))):
        kind = draw(st.sampled_from(["G1", "G5", "G5", "G5.1", "G5.2"]))
        x, y = draw(coord), draw(coord)
        if kind == "G1":
            lines.append(f"G1 X{_num(x)} Y{_num(y)}")
        elif kind == "G5":
            words = f"P{_num(draw(coord))} Q{_num(draw(coord))}"
            if draw(st.booleans()):
                words = f"I{_num(draw(coord))} J{_num(draw(coord))} " + words
            lines.append(f"G5 {words} X{_num(x)} Y{_num(y)}")
        elif kind == "G5.1":
            lines.append(f"G5.1 I{_num(draw(coord))} J{_num(draw(coord))} X{_num(x)} Y{_num(y)}")
        else:
            order = draw(st.sampled_from([3, 3, 4, 5]))
            n = draw(st.integers(min_value=max(2, order - 1), max_value=6))
            weight = st.integers(min_value=1, max_value=40).map(lambda i: i / 8)
            first = f"G5.2 X{_num(x)} Y{_num(y)} P{_num(draw(weight))}"
            lines.append(first + (f" L{order}" if order > 3 else ""))
            for _ in range(n - 1):
                lines.append(f"X{_num(draw(coord))} Y{_num(draw(coord))} P{_num(draw(weight))}")
            lines.append("G5.3")
    if draw(st.integers(min_value=0, max_value=5)) == 0:     # now and then one of its errors
        i = draw(st.integers(min_value=4, max_value=len(lines) - 1))
        lines[i] = draw(st.sampled_from(["G5 X1 Y1 I1 J1", "G5.1 X1 Y1 I1", "G5.3",
                                         "G5.2 X1 Y1 P1\nG5.3", "G5 X1 Y1 I1 P1 Q1"]))
    lines.append("G1 X0 Y0")
    lines.append("M2")
    return "\n".join(lines) + "\n"
