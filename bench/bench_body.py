"""The machine's body along the stream (checks/body.py): per program the samples, the check's
cost and each part's least clearance; then the workspace with obstacles against Monte Carlo.

    python bench/bench_body.py [PROGRAM ...]

Figures: bench/README.md and docs/machine.md ("The machine's body").
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from orthoglide_cam.checks import body
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / ".." / "shared" / "corpus" / "programs"
DEFAULT = [ROOT / "samples" / n for n in ("pocket-helical.nc", "surface-finish.nc", "drill-canned.nc",
                                          "arcs-3planes.nc", "engrave.nc", "rapid-into-stock.nc")] + \
          [CORPUS / n for n in ("engrave.ngc", "3dtest.ngc", "bear.nc")]


def programs(paths):
    print("| program | path mm | samples | check s | leg x | leg y | leg z | platform | spindle housing | legs apart |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for p in paths:
        p = Path(p)
        if not p.exists():
            continue
        res = run_job(p, JobOptions(write_setpoints=False))
        b = res.report["body"]
        if b is None or not b["modelled"]:
            print(f"| {p.name} | not checked: {b and b['note']} |")
            continue
        closest = {c["part"]: c for c in b["closest"]}
        cells = [f"{closest[k]['clearance_mm']:.1f} ({closest[k]['against']})" if k in closest else "-"
                 for k in ("leg x", "leg y", "leg z", "platform", "spindle housing")]
        legs = f"{closest['legs']['clearance_mm']:.1f}" if "legs" in closest else "-"
        print(f"| {p.name} | {res.plan.path_length_mm:.0f} | {b['samples']} | {res.timings_s.get('body', 0):.2f} | "
              + " | ".join(cells) + f" | {legs} |", flush=True)


def obstacle_workspace():
    m = Machine.preset("prototype")
    obstacles = [body.program_box(m, [-30, 66, -99, 30, 96, 80], "fixture"), body.table(-126.795)]
    print("\n| cell mm | with obstacles dm^3 | Monte Carlo (400k) dm^3 | free dm^3 | s |")
    print("|---|---|---|---|---|")
    for res in (8.0, 4.0, 2.0):
        t = time.perf_counter()
        ow = body.obstacle_workspace(m, obstacles, resolution_mm=res)
        w, f = ow.workspace, ow.free
        v, s = ow.monte_carlo_mm3
        print(f"| {w.cell_mm:.2f} | {w.volume_mm3 / 1e6:.3f} +- {w.volume_error_mm3 / 1e6:.3f} | "
              f"{v / 1e6:.3f} +- {s / 1e6:.3f} | {f.volume_mm3 / 1e6:.3f} +- {f.volume_error_mm3 / 1e6:.3f} | "
              f"{time.perf_counter() - t:.1f} |", flush=True)


if __name__ == "__main__":
    programs(sys.argv[1:] or DEFAULT)
    if len(sys.argv) == 1:
        obstacle_workspace()
