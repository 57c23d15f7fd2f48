"""Octree workspace speed and convergence, prototype and paper designs.

    python bench/bench_workspace.py            # default resolution and one finer
    python bench/bench_workspace.py --mc 4000000

Prints per level: cell size, cells classified, inside/boundary counts and the volume bracket, then
the Monte-Carlo volume, and the time of compute(), largest_cube() and connectivity(). The machine
is shared, so compare times within one run (ratios), not across runs.
"""
import argparse
import time

from orthoglide_cam import Machine
from orthoglide_cam.checks import workspace as W


def best_of(fn, repeats):
    ts, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return min(ts), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mc", type=int, default=2_000_000, help="Monte-Carlo points")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    for m in (Machine.default(), Machine.paper()):
        print(f"\n== {m.name}")
        for res in (W.DEFAULT_RESOLUTION_MM, W.DEFAULT_RESOLUTION_MM / 2):
            t, ws = best_of(lambda: W.compute(m, resolution_mm=res), args.repeats)
            print(f"-- resolution {res:g} mm: depth {ws.depth}, cell {ws.cell_mm:.3f} mm, "
                  f"compute {t:.3f} s, {sum(lv.cells_classified for lv in ws.levels):,} cells classified "
                  f"({sum(lv.cells_classified for lv in ws.levels) / t:,.0f} cells/s)")
            for lv in ws.levels:
                print(f"   depth {lv.depth:2d}  cell {lv.cell_mm:8.3f} mm  classified {lv.cells_classified:9,d}  "
                      f"inside {lv.inside_cells:8,d}  boundary {lv.boundary_cells:8,d}  "
                      f"volume {lv.volume_mm3 / 1e6:8.3f} +- {lv.volume_error_mm3 / 1e6:7.3f} dm^3")
            tc, fit = best_of(lambda: W.largest_cube(ws, m), 1)
            tk, con = best_of(lambda: W.connectivity(ws), 1)
            print(f"   largest cube {fit.side_mm:.2f} mm (upper bound {fit.side_upper_mm:.2f}) in {tc:.2f} s; "
                  f"regions {con.regions}, t-connected {con.t_connected}, in {tk:.2f} s")
        t, (v, e) = best_of(lambda: W.monte_carlo_volume(m, args.mc, seed=0), 1)
        print(f"-- Monte Carlo {args.mc:,} points: {v / 1e6:.3f} +- {e / 1e6:.3f} dm^3 (1 sigma) in {t:.2f} s")
        t, c = best_of(lambda: W.contains_box(m, m.cube_min, m.cube_max), args.repeats)
        print(f"-- prescribed cube contained: {c.contained} (depth {c.depth}, {c.cells_classified} cells, {t * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
