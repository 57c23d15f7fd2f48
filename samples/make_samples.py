"""Writes the sample programs in this folder (run from anywhere: python samples/make_samples.py).

Each program is in mm with its zero at the top centre of its block; the block and the tool are in
the ``NAME.camotics.json`` beside it (CAMotics' project format, which orthoglide-post reads), so
``orthoglide-post samples/NAME.nc`` runs each one as it was meant. Expected outcomes are in README.md.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

HERE = Path(__file__).resolve().parent
HEADER = "G21 G17 G90 G94 G40 G49 G80"


def project(name, tools, box_min, box_max):
    """A CAMotics-style sidecar: tools (number -> shape, diameter) and the stock box, metric."""
    data = {
        "units": "metric",
        "tools": {str(n): {"units": "metric", "shape": shape, "diameter": d, "length": length}
                  for n, (shape, d, length) in tools.items()},
        "workpiece": {"automatic": False, "margin": 0,
                      "bounds": {"min": list(box_min), "max": list(box_max)}},
        "files": [name],
    }
    (HERE / (Path(name).stem + ".camotics.json")).write_text(json.dumps(data, indent=2) + "\n")


def write(name, lines):
    (HERE / name).write_text("\n".join(lines) + "\n")


def f(v):
    return f"{v:.4f}".rstrip("0").rstrip(".") if v != 0 else "0"


def pocket_helical():
    L = ["%", "(pocket-helical.nc: 40 x 30 mm pocket, 6 mm deep, corner radius 5, 6 mm flat end mill)",
         "(helical entry at the centre, clearing loops, finishing contour with G2/G3 corners)",
         HEADER, "G64 P0.02", "T1 M6", "S12000 M3", "G0 Z10", "G0 X0 Y0", "G0 Z1", "F600",
         "G1 X2.5 Y0"]
    # helix: 2.5 mm radius, 1 mm per turn, from Z1 down to Z-6, then one flat turn
    z = 1.0
    while z > -6:
        z = max(z - 1.0, -6.0)
        L.append(f"G3 X2.5 Y0 I-2.5 J0 Z{f(z)}")
    L.append("G3 X2.5 Y0 I-2.5 J0")
    L.append("F900")
    for hx, hy in [(6, 4), (10, 7), (13.5, 10)]:
        L += [f"G1 X{f(hx)} Y{f(-hy)}", f"G1 X{f(hx)} Y{f(hy)}", f"G1 X{f(-hx)} Y{f(hy)}",
              f"G1 X{f(-hx)} Y{f(-hy)}", f"G1 X{f(hx)} Y{f(-hy)}"]
    # finishing: tool centre on a 34 x 24 rectangle with 2 mm corner radius (walls: 40 x 30, R5)
    a, b, r = 17.0, 12.0, 2.0
    L += ["F700", f"G1 X{f(a)} Y{f(-b + r)}", f"G1 X{f(a)} Y{f(b - r)}",
          f"G3 X{f(a - r)} Y{f(b)} I{f(-r)} J0", f"G1 X{f(-a + r)} Y{f(b)}",
          f"G3 X{f(-a)} Y{f(b - r)} I0 J{f(-r)}", f"G1 X{f(-a)} Y{f(-b + r)}",
          f"G3 X{f(-a + r)} Y{f(-b)} I{f(r)} J0", f"G1 X{f(a - r)} Y{f(-b)}",
          f"G3 X{f(a)} Y{f(-b + r)} I0 J{f(r)}",
          "G0 Z10", "M5", "G0 X0 Y0", "M30", "%"]
    write("pocket-helical.nc", L)
    project("pocket-helical.nc", {1: ("cylindrical", 6.0, 30.0)}, (-30, -25, -20), (30, 25, 0))


def surface_finish():
    """Ball-nose raster over z = 4 cos(r/6) exp(-r/30) - 5 (mm): thousands of 0.4 mm segments."""
    L = ["(surface-finish.nc: 3D finishing pass, 3 mm ball nose, raster 1 mm step-over)",
         "(the surface z = 4 cos[r / 6] exp[-r / 30] - 5 over a 50 x 50 mm square)",
         HEADER, "G64 P0.01 Q0.005", "T2 M6", "S18000 M3", "G0 Z10", "G0 X-25 Y-25", "F1500"]
    def zsurf(x, y):
        r = math.hypot(x, y)
        return 4.0 * math.cos(r / 6.0) * math.exp(-r / 30.0) - 5.0
    ball_r = 1.5
    n_x = 126          # 0.4 mm steps
    first = True
    for j in range(51):
        y = -25.0 + j
        xs = [-25.0 + 50.0 * i / (n_x - 1) for i in range(n_x)]
        if j % 2:
            xs = xs[::-1]
        for k, x in enumerate(xs):
            # tool tip at the surface (ball centre offset along z only: a fair 3-axis finish)
            zt = zsurf(x, y)
            if first:
                L.append("G0 Z1")
                L.append(f"G1 Z{f(zt)} F400")
                L.append("F1500")
                first = False
            else:
                L.append(f"G1 X{f(x)} Y{f(y)} Z{f(zt)}" if k == 0 else f"X{f(x)} Z{f(zt)}")
    L += ["G0 Z10", "M5", "M2"]
    write("surface-finish.nc", L)
    project("surface-finish.nc", {2: ("ballnose", 2 * ball_r, 20.0)}, (-26, -26, -12), (26, 26, 0))


def drill_canned():
    L = ["(drill-canned.nc: a 3 x 3 hole pattern with G81, G83 peck drilling and G82 dwell, 5 mm drill)",
         HEADER, "T3 M6", "S3000 M3", "G0 Z10", "G0 X-20 Y-20", "G98",
         "G81 X-20 Y-20 Z-8 R2 F200", "X0", "X20",
         "G99 G83 X-20 Y0 Z-15 R2 Q3 F150", "X0", "X20",
         "G98 G82 X-20 Y20 Z-5 R2 P0.5 F200", "X0", "X20", "G80",
         "G0 Z10", "M5", "M30"]
    write("drill-canned.nc", L)
    project("drill-canned.nc", {3: ("drill", 5.0, 30.0)}, (-30, -30, -20), (30, 30, 0))


def arcs_three_planes():
    L = ["(arcs-3planes.nc: half circles and a helix in G17, G18 and G19, 6 mm ball nose)",
         "(cuts a shallow saddle of grooves into the top of a 60 x 60 x 30 block)",
         HEADER, "T4 M6", "S10000 M3", "G0 Z10", "G0 X-20 Y-20", "G1 Z-1 F300",
         "G17 G2 X20 Y-20 I20 J0 F800", "G3 X-20 Y-20 R20",
         "G0 Z10", "G0 X-20 Y0", "G1 Z-1 F300",
         "G18 G2 X20 Z-1 I20 K37.5 F800", "G0 Z10",
         "G0 X0 Y-20", "G1 Z-1 F300",
         "G19 G3 Y20 Z-1 J20 K37.5 F800", "G0 Z10",
         "G0 X10 Y10", "G1 Z0 F300",
         "G17 G3 X10 Y10 I-5 J0 Z-3 P2 F600",
         "G0 Z10", "M5", "M2"]
    write("arcs-3planes.nc", L)
    project("arcs-3planes.nc", {4: ("ballnose", 6.0, 30.0)}, (-30, -30, -30), (30, 30, 0))


def engraving():
    """'OG' engraved 0.3 mm deep with a 60 degree vee bit: lines for the O's straights, arcs."""
    L = ["(engrave.nc: the letters O and G, 0.3 mm deep, 60 degree vee bit)",
         HEADER, "G64 P0.005", "T5 M6", "S20000 M3", "G0 Z5",
         # O: a stadium, 10 wide 16 high, centred at (-8, 0)
         "G0 X-13 Y-3", "G1 Z-0.3 F200", "F600", "G1 Y3", "G2 X-3 Y3 I5 J0", "G1 Y-3",
         "G2 X-13 Y-3 I-5 J0", "G0 Z2",
         # G: three quarter circle radius 7 at (9, 0), then the bar
         "G0 X14 Y5", "G1 Z-0.3 F200", "F600", "G3 X14 Y-5 I-5 J-5", "G1 Y0", "G1 X10", "G0 Z5",
         "M5", "M2"]
    write("engrave.nc", L)
    project("engrave.nc", {5: ("conical", 6.0, round(3.0 / math.tan(math.radians(30.0)), 4))}, (-20, -12, -5), (20, 12, 0))


def leaves_workspace():
    L = ["(leaves-workspace.nc: a facing pass 230 mm long over a 100 mm block)",
         "(the cube is 200 mm: no placement of program zero keeps the pass inside it)",
         HEADER, "T1 M6", "S10000 M3", "G0 Z10", "G0 X-115 Y-20", "G1 Z-0.5 F400",
         "G1 X115 F1200", "G1 Y-10", "G1 X-115", "G0 Z10", "M5", "M2"]
    write("leaves-workspace.nc", L)
    project("leaves-workspace.nc", {1: ("cylindrical", 10.0, 30.0)}, (-50, -30, -20), (50, 30, 0))


def rapid_into_stock():
    L = ["(rapid-into-stock.nc: the second approach is a G0 straight down into the block)",
         HEADER, "T1 M6", "S10000 M3", "G0 Z10", "G0 X-10 Y0", "G1 Z-2 F300", "G1 X10 F800",
         "G0 Z10", "G0 X-10 Y10", "G0 Z-2", "G1 X10 F800", "G0 Z10", "M5", "M2"]
    write("rapid-into-stock.nc", L)
    project("rapid-into-stock.nc", {1: ("cylindrical", 6.0, 30.0)}, (-30, -30, -20), (30, 30, 0))


def stock_too_big():
    L = ["(stock-too-big.nc: a clean contour, but its 260 mm plate cannot fit the 200 mm cube)",
         HEADER, "T1 M6", "S10000 M3", "G0 Z10", "G0 X-40 Y-40", "G1 Z-1 F300", "F900",
         "G1 X40", "G1 Y40", "G1 X-40", "G1 Y-40", "G0 Z10", "M5", "M2"]
    write("stock-too-big.nc", L)
    project("stock-too-big.nc", {1: ("cylindrical", 6.0, 30.0)}, (-130, -60, -10), (130, 60, 0))


# ------------------------------------------------------------------ 5-axis (samples/5axis/)
FIVE_AXIS = HERE / "5axis"
INDEXED_BLOCK = ((-20.0, -20.0, -30.0), (20.0, 20.0, 0.0))


def indexed_ac_moves():
    """samples/5axis/indexed-ac.nc as (kind, x, y, z, a, c, comment) moves, "G0"/"G1", in the part
    frame (tool centre point control on samples/machine-5axis.toml): a through slot 6 mm wide and
    2 mm deep across the top of the 40 x 40 x 30 mm block at A0 C0, then one along each side face,
    15 mm below the top, at A90 with C0 (+Y face), C90 (+X), C180 (-Y), C270 (-X). Each slot is
    entered from outside the block at its depth, the table indexes with the tool point held 15 mm
    clear of the faces, and every retract runs back along the tool axis. Removed: 5 slots x 40 x 6
    x 2 mm^3, less the 4 corners where two side slots cross (2 x 2 x 6 mm^3 each) = 2304 mm^3."""
    mv = []

    def go(kind, x, y, z, a, c, comment=""):
        mv.append((kind, x, y, z, a, c, comment))
    go("G0", -30, 0, 10, 0, 0, "top face: tool axis along the part's +Z")
    go("G1", -30, 0, -2, 0, 0, "down to depth beside the block")
    go("G1", 30, 0, -2, 0, 0, "through slot along X")
    go("G0", 30, 0, 10, 0, 0)
    go("G0", -30, 35, 10, 0, 0, "beyond the +Y face")
    go("G0", -30, 35, 10, 90, 0, "index A90: the tool axis turns to the part's +Y")
    go("G0", -30, 35, -15, 90, 0)
    go("G1", -30, 18, -15, 90, 0, "along the axis to 2 mm below the +Y face, beside the block")
    go("G1", 30, 18, -15, 90, 0, "through slot along X in the +Y face")
    go("G0", 30, 35, -15, 90, 0, "back out along the axis")
    go("G0", 30, 35, -15, 90, 90, "index C90: the tool axis turns to the part's +X")
    go("G0", 35, 30, -15, 90, 90)
    go("G1", 18, 30, -15, 90, 90)
    go("G1", 18, -30, -15, 90, 90, "through slot along Y in the +X face")
    go("G0", 35, -30, -15, 90, 90)
    go("G0", 35, -30, -15, 90, 180, "index C180: the part's -Y")
    go("G0", 30, -35, -15, 90, 180)
    go("G1", 30, -18, -15, 90, 180)
    go("G1", -30, -18, -15, 90, 180, "through slot along X in the -Y face")
    go("G0", -30, -35, -15, 90, 180)
    go("G0", -30, -35, -15, 90, 270, "index C270: the part's -X")
    go("G0", -35, -30, -15, 90, 270)
    go("G1", -18, -30, -15, 90, 270)
    go("G1", -18, 30, -15, 90, 270, "through slot along Y in the -X face")
    go("G0", -35, 30, -15, 90, 270)
    go("G0", -35, 30, -15, 0, 270, "A back to 0, the tool point held beside the block")
    go("G0", -35, 30, 10, 0, 270)
    go("G0", -35, 30, 10, 0, 0)
    return mv


INDEXED_PREAMBLE = ["(indexed-ac.nc: 3+2 indexed slotting on the 5-axis Orthoglide, samples/machine-5axis.toml)",
                    "(five 6 x 2 mm through slots: the top face at A0 C0, the four side faces at A90, C0/90/180/270)",
                    "(x, y, z are the tool point in the part frame: tool centre point control, LinuxCNC xyzac-trt)",
                    HEADER, "T1 M6", "S10000 M3", "F600"]
INDEXED_FEED_MM_S = 10.0


def indexed_ac_lines():
    """The program's lines, and the 1-based line of each move of ``indexed_ac_moves``."""
    L, at = list(INDEXED_PREAMBLE), []
    for kind, x, y, z, a, c, comment in indexed_ac_moves():
        L.append(f"{kind} X{f(x)} Y{f(y)} Z{f(z)} A{f(a)} C{f(c)}" + (f" ({comment})" if comment else ""))
        at.append(len(L))
    L += ["M5", "M30"]
    return L, at


def indexed_ac():
    FIVE_AXIS.mkdir(exist_ok=True)
    (FIVE_AXIS / "indexed-ac.nc").write_text("\n".join(indexed_ac_lines()[0]) + "\n")
    data = {"units": "metric",
            "tools": {"1": {"units": "metric", "shape": "cylindrical", "diameter": 6.0, "length": 20.0}},
            "workpiece": {"automatic": False, "margin": 0,
                          "bounds": {"min": list(INDEXED_BLOCK[0]), "max": list(INDEXED_BLOCK[1])}},
            "files": ["indexed-ac.nc"]}
    (FIVE_AXIS / "indexed-ac.camotics.json").write_text(json.dumps(data, indent=2) + "\n")


if __name__ == "__main__":
    for fn in (pocket_helical, surface_finish, drill_canned, arcs_three_planes, engraving,
               leaves_workspace, rapid_into_stock, stock_too_big, indexed_ac):
        fn()
