"""A generated 3D relief job like the CAM height-map finishing passes that made the moment checks
quadratic (issue 15): a 3.175 mm ball nose roughs a relief in zigzag rows, leaving 0.5 mm, then
finishes it band by band (10 mm wide along X), each band in one-way rows with minimum retracts:
at each row's end a rapid up to 1 mm above the roughed surface around the row (below the stock
top), a rapid back over the machined area to the next row's start, a rapid down to 0.5 mm above
the roughed material there and a plunge. One motion in twelve is a rapid inside the stock box
over material already cut, each asking "is there material here now?".

    python bench/relief_program.py OUT.nc [--motions 60000]

Prints the options to run it with (stock box and tool). The motion count grows with the relief's
width (rows), the row length and spacing fixed, so 15k / 30k / 60k motions are one, two and four
times the same kind of work.
"""
from __future__ import annotations

import argparse

import numpy as np

LENGTH_MM = 80.0          # along X, each row
ROUGH_STEP_MM, ROUGH_DX_MM, ALLOWANCE_MM = 1.0, 0.5, 0.5
FINISH_STEP_MM, FINISH_DX_MM, BAND_MM = 0.32, 0.4, 10.0
RADIUS_MM = 3.175 / 2
TOOL = "1:ball:3.175"


def surface(x, y):
    """The relief (mm below the stock top at Z0): a wavy bowl between about -7.5 and -1.5."""
    return (-4.5 + 1.8 * np.sin(x / 7.0) * np.cos(y / 9.0) + 1.2 * np.cos((x + 2 * y) / 13.0)
            - 1.0 * np.exp(-((x - 40.0) ** 2 + (y - 20.0) ** 2) / 150.0))


def width_for(motions: int) -> float:
    rough = (LENGTH_MM / ROUGH_DX_MM + 1) / ROUGH_STEP_MM
    finish = (LENGTH_MM / BAND_MM) * (BAND_MM / FINISH_DX_MM + 4) / FINISH_STEP_MM
    return motions / (rough + finish)


def program(width_mm: float) -> str:
    out = ["%", "(generated relief: bench/relief_program.py)", "G21 G90 G17", "T1 M6", "S12000 M3",
           "G0 Z10.000"]
    xs_r = np.linspace(0.0, LENGTH_MM, int(round(LENGTH_MM / ROUGH_DX_MM)) + 1)
    ys_r = np.arange(0.0, width_mm + 1e-9, ROUGH_STEP_MM)
    out += ["G0 X0.000 Y0.000", "G0 Z1.000", f"G1 Z{surface(0.0, 0.0) + ALLOWANCE_MM:.3f} F1500"]
    for i, y in enumerate(ys_r):
        xs = xs_r if i % 2 == 0 else xs_r[::-1]
        zs = surface(xs, y) + ALLOWANCE_MM
        out += [f"X{x:.3f} Y{y:.3f} Z{z:.3f}" for x, z in zip(xs, zs)]
    out.append("G0 Z10.000")
    ys_f = np.arange(0.0, width_mm + 1e-9, FINISH_STEP_MM)
    disc = np.linspace(-RADIUS_MM, RADIUS_MM, 9)
    for x0 in np.arange(0.0, LENGTH_MM - 1e-9, BAND_MM):
        xs_f = np.linspace(x0, x0 + BAND_MM, int(round(BAND_MM / FINISH_DX_MM)) + 1)
        # the roughed surface's highest point within the tool's reach of this row and the next
        grid_x = np.linspace(x0 - RADIUS_MM, x0 + BAND_MM + RADIUS_MM, 60)
        for j, y in enumerate(ys_f):
            near = np.linspace(y - RADIUS_MM, (ys_f[j + 1] if j + 1 < len(ys_f) else y) + RADIUS_MM, 12)
            clear = float(np.max(surface(grid_x[:, None], near[None, :]))) + ALLOWANCE_MM + 1.0
            zs = surface(xs_f, y)
            out.append(f"G0 X{x0:.3f} Y{y:.3f}")
            # down to 0.5 mm above the roughed material within the tool's reach of the row's start
            above = float(np.max(surface(x0 + disc[:, None], y + disc[None, :]))) + ALLOWANCE_MM + 0.5
            out += [f"G0 Z{max(above, zs[0] + 1.0):.3f}", f"G1 Z{zs[0]:.3f} F600", "F2000"]
            out += [f"G1 X{x:.3f} Z{z:.3f}" for x, z in zip(xs_f[1:], zs[1:])]
            out.append(f"G0 Z{clear:.3f}")
        out.append("G0 Z10.000")      # to the next band above the stock
    out += ["G0 Z10.000", "M5", "M30", "%"]
    return "\n".join(out) + "\n"


def stock_option(width_mm: float) -> str:
    return f"0,0,-12,{LENGTH_MM:g},{width_mm:.3f},0"


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--motions", type=int, default=60000)
    a = ap.parse_args()
    w = width_for(a.motions)
    text = program(w)
    with open(a.out, "w") as f:
        f.write(text)
    print(f"--stock {stock_option(w)} --tool {TOOL}")
