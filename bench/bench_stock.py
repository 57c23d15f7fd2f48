"""Stock removal speed: bear.nc and flower_mold.nc with their CAMotics tools and stock, the cost
against the number of cutting motions (1k, 4k, 16k), and peak memory.

    /tmp/venv/bin/python bench/bench_stock.py [--workers 2] [--tolerance MM] [--skip-scaling] [--dexel]

Without --tolerance each program runs at its own default (stock.tool_tolerance_for: mean cut
depth / 150, 0.005..0.1 mm), as the CLI does.

Measured on the 2-core machine shared with other sessions (wall times move with their load; the
CPU seconds less so). bear.nc before (ce49f47, fixed 0.05 mm, one batch_boolean per chunk,
117-vertex ball): 20.2 s wall / 36.8 s CPU at load 1.5, 32.6 s wall under load. After: union tree
of evaluated batches of 4 and a 99-vertex ball for the same 0.05 mm bound, 28.1 s CPU (-25 %);
with its own tolerance (13.5 mm mean depth -> 0.09 mm, 60-vertex ball) 11.2 s wall / 19.8 s CPU,
+0.22 % against the 0.05 mm height map.
Full run at fa70df2 (load average 3.2 -> 4.3, --dexel): bear.nc 13.7 s (tol 0.0899, +0.224 %),
flower_mold.nc 16.4 s (0.0373, +0.062 %), wave.gcode 10.5 s (0.0084, +0.365 %); flower_mold
prefixes 1k / 4k / 16k cutting motions 2.1 / 3.7 / 14.4 s wall, 4.31 / 1.62 / 1.27 CPU ms per
cutting segment; peak memory 290 MB main, 196 MB per worker.
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from orthoglide_cam import canon  # noqa: E402
from orthoglide_cam.sim import segments, simulation, stock, tooling  # noqa: E402
from orthoglide_cam.machine import Machine  # noqa: E402

from canon_reader import read_canon  # noqa: E402  (test code: the reader of rs274's text)

CORPUS = ROOT / ".." / "shared" / "corpus" / "programs"


WORKER_PEAK_MB = [0.0]


def peak_mb():
    # RUSAGE_CHILDREN would count the forked copy of this process before exec: the workers
    # report their own peak instead (SimResult.worker_peak_mb)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, WORKER_PEAK_MB[0]


def load(name, base):
    prog = read_canon(CORPUS / f"{name}.canon")
    tools = tooling.tools_from_camotics(CORPUS / f"{base}.camotics.json")
    st = stock.stock_from_camotics(CORPUS / f"{base}.camotics.json")
    return prog.motions, tools, st


def cpu_s():
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)     # workers, once they have exited
    return me.ru_utime + me.ru_stime, kids.ru_utime + kids.ru_stime


def run(motions, tools, st, args):
    """(result, wall s, CPU s in this process, CPU s in the workers)."""
    c0 = cpu_s()
    t0 = time.perf_counter()
    r = simulation.simulate(motions, tools, st, Machine.default(), workers=args.workers,
                       tool_tolerance_mm=args.tolerance)
    dt = time.perf_counter() - t0
    c1 = cpu_s()
    WORKER_PEAK_MB[0] = max(WORKER_PEAK_MB[0], r.worker_peak_mb)
    return r, dt, c1[0] - c0[0], c1[1] - c0[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tolerance", type=float, default=None,
                    help="tool tolerance (mm); default: each program's own (tool_tolerance_for)")
    ap.add_argument("--skip-scaling", action="store_true")
    ap.add_argument("--dexel", action="store_true", help="also the independent height-map volume")
    args = ap.parse_args()
    if not CORPUS.exists():
        print("shared corpus not found; nothing to measure")
        return
    print(f"workers {args.workers}, tool tolerance {args.tolerance or 'per program'} mm, arc tolerance "
          f"{segments.ARC_TOLERANCE_MM} mm; load average {os.getloadavg()[0]:.1f}")
    print(f"{'program':<16}{'motions':>8}{'cut segs':>9}{'sweeps':>8}{'tol mm':>8}{'wall s':>8}{'cpu main':>9}"
          f"{'cpu wkrs':>9}{'ms/cut':>8}{'removed mm3':>13}{'part tris':>10}{'findings':>9}")
    for name, base in (("bear.nc", "bear"), ("flower_mold.nc", "flower_mold"), ("wave.gcode", "wave")):
        m, tools, st = load(name, base)
        r, dt, cm, cw = run(m, tools, st, args)
        print(f"{name:<16}{len(m):>8}{r.cutting_segments:>9}{r.sweeps:>8}{r.tool_tolerance_mm:>8.4f}{dt:>8.1f}"
              f"{cm:>9.1f}{cw:>9.1f}{1000 * dt / max(r.cutting_segments, 1):>8.2f}{r.removed_volume_mm3:>13.2f}"
              f"{r.part.num_tri():>10}{len(r.findings):>9}", flush=True)
        if args.dexel:
            import dexel
            t0 = time.perf_counter()
            dv = dexel.removed_volume(m, tools, st.box_mm, 0.05)
            print(f"  dexel (0.05 mm cells) {dv:.2f} mm3 in {time.perf_counter() - t0:.1f} s: relative "
                  f"difference {r.removed_volume_mm3 / dv - 1:+.4%}", flush=True)
    if not args.skip_scaling:
        print("\nscaling with the number of cutting motions (flower_mold.nc prefixes)")
        m, tools, st = load("flower_mold.nc", "flower_mold")
        cut_idx = [i for i, k in enumerate(m["kind"]) if k in (canon.FEED, canon.ARC)]
        base_ms = None
        for n in (1000, 4000, 16000):
            upto = cut_idx[min(n, len(cut_idx)) - 1] + 1
            r, dt, cm, cw = run(m[:upto], tools, st, args)
            cpu = cm + cw
            ms = 1000 * cpu / max(r.cutting_segments, 1)
            base_ms = base_ms or ms
            print(f"  {n:>6} cutting motions: wall {dt:7.1f} s, CPU {cpu:7.1f} s, {r.sweeps:6} sweeps, "
                  f"{ms:6.2f} CPU ms per cutting segment ({ms / base_ms:4.2f} x the 1k cost)", flush=True)
    own, kids = peak_mb()
    print(f"load average now {os.getloadavg()[0]:.1f}")
    print(f"\npeak resident memory: this process {own:.0f} MB, largest worker {kids:.0f} MB")


if __name__ == "__main__":
    main()
