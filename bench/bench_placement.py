"""``--origin best`` on the samples and corpus CAM programs: kappa max, psi and TOPP-RA's cycle
time at the cube centre, at ``--origin auto``'s placement and at the best one, and what the
search costs (the job's wall time with it and without).

    python bench/bench_placement.py [PROGRAM ...]

Figures: bench/README.md and docs/reference.md ("The best placement").
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from orthoglide_cam.job import JobOptions, run_job

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / ".." / "shared" / "corpus" / "programs"
DEFAULT = [ROOT / "samples" / n for n in ("pocket-helical.nc", "surface-finish.nc", "drill-canned.nc",
                                          "arcs-3planes.nc", "engrave.nc", "rapid-into-stock.nc")] + \
          [CORPUS / n for n in ("engrave.ngc", "3dtest.ngc", "bear.nc", "flower_mold.nc")]


def main(paths):
    print("| program | kappa max centre / auto / best | psi centre | psi best | cycle s centre / best | search s |")
    print("|---|---|---|---|---|---|")
    for p in paths:
        p = Path(p)
        if not p.exists():
            continue
        opts = dict(simulate=False, jerk_limit=False, write_setpoints=False)
        t0 = time.perf_counter()
        run_job(p, JobOptions(**opts))
        t1 = time.perf_counter()
        res = run_job(p, JobOptions(origin="best", **opts))
        t2 = time.perf_counter()
        pl = res.placement
        if pl is None or "best" not in pl:
            print(f"| {p.name} | no placement fits | | | | |")
            continue
        c, a, b = pl["centre"], pl["auto"], pl["best"]
        print(f"| {p.name} | {c['kappa_max']:.3f} / {a['kappa_max']:.3f} / {b['kappa_max']:.3f} | "
              f"[{c['psi_min']:.3f}, {c['psi_max']:.3f}] | [{b['psi_min']:.3f}, {b['psi_max']:.3f}] | "
              f"{c['cycle_time_s']:.2f} / {b['cycle_time_s']:.2f} | {(t2 - t1) - (t1 - t0):.1f} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or DEFAULT)
