"""Planning and setpoint-export speed on the shared CAM programs (targets: >= 50,000 motions/s
planned, >= 5e6 setpoint samples/s written as CSV), plus the quality figures of the same runs;
the plan with toppra's own passes beside the compiled ones (``plan.plan(solver="toppra")``).

    python bench/bench_plan.py [--repeats 3] [--dense] [--jerk] [--out DIR] [PROGRAM ...] [relief:60000]

Reads rs274's canonical output beside the corpus programs (../shared/corpus/programs/*.canon);
``relief:N`` is bench_relief.py's generated relief of about N motions, interpreted here;
uses the G-code interpreter instead when it is importable and ``--gcode`` is given. Times are
the best of the repeats (the machine is shared: compare ratios within one run). ``--dense`` also
plans every program on a 4x denser grid and prints the cycle-time ratio (optimality check).
``--jerk`` also times the jerk-limited plan the command makes by default (``jerk.plan`` from the
TOPP-RA plan, one run) and the export of its stream in each format. ``--out`` is the folder the
streams are written in (default the system's temporary folder): a RAM disk (/dev/shm) measures
the export without the disk, whose flush (the writers fsync before the rename) bounds it
otherwise: 380 MB/s measured here with ``dd conv=fsync`` is 6.9 M samples/s of CSV (55 bytes
each) and 10.5 M of NPZ (36).
"""
import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


from orthoglide_cam.timing import jerk, plan
from orthoglide_cam.output import setpoints
from orthoglide_cam.path import toolpath
from orthoglide_cam.machine import Machine

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))      # the reader of rs274's text is test code
from canon_reader import read_canon  # noqa: E402
CORPUS = ROOT.parent / "shared" / "corpus" / "programs"
DEFAULT = ["bear.nc", "flower_mold.nc"]


def load(name, use_gcode):
    if name.startswith("relief:"):     # the generated relief of bench_relief.py, this many motions
        sys.path.insert(0, str(ROOT / "bench"))
        import relief_program
        from orthoglide_cam import gcode
        with tempfile.TemporaryDirectory() as d:
            nc = Path(d) / "relief.nc"
            nc.write_text(relief_program.program(relief_program.width_for(int(name.split(":")[1]))))
            return gcode.interpret(nc)
    if use_gcode:
        from orthoglide_cam import gcode
        return gcode.interpret(CORPUS / name)
    return read_canon(CORPUS / f"{name}.canon")


CPU = {}


def best_of(fn, repeats, key=None):
    """Best wall time of the repeats; the CPU time of that run goes to CPU[key] (on a loaded
    machine the CPU time is the fairer figure)."""
    out, best = None, (math.inf, math.inf)
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        run = (time.perf_counter() - t, time.process_time() - c)
        best = min(best, run)
    if key is not None:
        CPU[key] = best[1]
    return out, best[0]


def synthetic_raster(n, seed=0):
    """n short feed moves of a CAM-like raster (0.5-2 mm steps, small z waves, 0.2 mm step-over,
    a reversal every 100 moves) inside the prototype's cube."""
    from orthoglide_cam import canon
    rng = np.random.default_rng(seed)
    step = rng.uniform(0.5, 2.0, n)
    row = np.arange(n) // 100
    direction = np.where(row % 2 == 0, 1.0, -1.0)
    x = np.zeros(n + 1)
    for r in np.unique(row):          # each row runs from x = -40 out and back
        k = np.flatnonzero(row == r)
        x[k + 1] = -40 + np.cumsum(step[k]) if direction[k[0]] > 0 else 40 - np.cumsum(step[k])
    x = np.clip(x, -60, 60)
    y = -60 + 0.2 * np.concatenate([[0], row]) % 120
    z = 2.0 * np.sin(x / 7.0)
    pts = np.c_[x, y, z]
    a = canon.empty(n)
    a["kind"] = canon.FEED
    a["start"], a["end"] = pts[:-1], pts[1:]
    a["feed_mm_s"] = 100.0
    a["line"] = np.arange(1, n + 1)
    return a


def scaling(m, sizes=(10_000, 40_000, 160_000)):
    """Planning time and peak memory against program length (should both be linear)."""
    import resource
    print("\nscaling on a synthetic raster (time per motion should stay flat):")
    for n in sizes:
        mot = synthetic_raster(n)
        t = time.perf_counter()
        p = plan.plan(mot, m)
        dt = time.perf_counter() - t
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"  {n:>8,} motions: {dt:7.2f} s, {1e6 * dt / n:6.1f} us/motion, {p.gridpoints:,} gridpoints, "
              f"{len(p.windows)} windows, peak RSS so far {rss:.0f} MB")


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("programs", nargs="*", default=DEFAULT)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dense", action="store_true")
    ap.add_argument("--gcode", action="store_true")
    ap.add_argument("--jerk", action="store_true", help="also the jerk-limited plan and its export")
    ap.add_argument("--scaling", action="store_true", help="also plan 10k/40k/160k synthetic motions")
    ap.add_argument("--workers", type=int, default=1, help="forked planning workers (default 1)")
    ap.add_argument("--out", default=None, help="folder the streams are written in (default: the temporary folder)")
    a = ap.parse_args(argv)
    m = Machine.default()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; best of {a.repeats}; "
          f"streams written in {a.out or tempfile.gettempdir()}")
    rows = []
    for name in a.programs:
        prog = load(name, a.gcode)
        n_moves = len(prog.moves)
        tp, t_tp = best_of(lambda: toolpath.build(prog.motions, m, program=prog), a.repeats)
        p, t_plan = best_of(lambda: plan.plan(prog.motions, m, program=prog, workers=a.workers),
                            a.repeats, key="plan")
        # toppra itself (the reference the compiled passes reproduce), in the same run
        p_ref, t_ref = best_of(lambda: plan.plan(prog.motions, m, program=prog, workers=a.workers,
                                                 solver="toppra"), a.repeats, key="plan_toppra")
        same = bool(np.array_equal(p_ref.knot_sd, p.knot_sd))
        row = {"program": name, "motions": n_moves, "segments": tp.n_segments,
               "gridpoints": p.gridpoints, "windows": len(p.windows),
               "toolpath_s": t_tp, "plan_s": t_plan, "motions_per_s": n_moves / t_plan,
               "plan_cpu_s": CPU["plan"], "motions_per_cpu_s": n_moves / CPU["plan"],
               "cycle_time_s": p.cycle_time_s, "path_length_mm": p.path_length_mm,
               "toppra_plan_s": t_ref, "toppra_motions_per_s": n_moves / t_ref}
        with tempfile.TemporaryDirectory(dir=a.out) as d:
            for fmt in setpoints.FORMATS:
                out = Path(d) / f"sp.{fmt}"
                meta, t_w = best_of(lambda: setpoints.write(p, out, fmt=fmt, rate_hz=1000), a.repeats,
                                    key=fmt)
                row[f"{fmt}_samples_per_s"] = meta["samples"] / t_w
                row[f"{fmt}_samples_per_cpu_s"] = meta["samples"] / CPU[fmt]
                row["samples"] = meta["samples"]
                row[f"{fmt}_MB"] = out.stat().st_size / 1e6
            _, rho, _ = setpoints.read(Path(d) / "sp.npz")
            r = setpoints.finite_difference_ratios(rho, 1000.0, m)
        row["fd_velocity_ratio"] = r["peak_joint_velocity_ratio"]
        row["fd_acceleration_ratio"] = r["peak_joint_acceleration_ratio"]
        row["feed_ratio"] = p.peak_feed_ratio
        if a.dense:
            p4 = plan.plan(prog.motions, m, program=prog, density=4)
            row["cycle_vs_4x_denser"] = p.cycle_time_s / p4.cycle_time_s
        rows.append(row)
        print(f"\n{name}: {n_moves} motions, {tp.n_segments} segments, {p.gridpoints} gridpoints, "
              f"{len(p.windows)} windows")
        print(f"  tool path {t_tp:.3f} s; planning (incl. tool path) {t_plan:.3f} s = "
              f"{row['motions_per_s']:,.0f} motions/s (CPU {row['plan_cpu_s']:.3f} s = "
              f"{row['motions_per_cpu_s']:,.0f} motions per CPU second)")
        print(f"  with toppra's own passes {t_ref:.3f} s = {row['toppra_motions_per_s']:,.0f} motions/s "
              f"({t_ref / t_plan:.2f} x the compiled passes' time; profiles identical: {same})")
        print(f"  cycle time {p.cycle_time_s:.3f} s over {p.path_length_mm:.1f} mm; "
              f"{row['samples']:,} samples at 1 kHz")
        for fmt in setpoints.FORMATS:
            print(f"  write {fmt:4s} {row[f'{fmt}_samples_per_s']:>12,.0f} samples/s, "
                  f"{row[f'{fmt}_samples_per_cpu_s']:>12,.0f} per CPU second  ({row[f'{fmt}_MB']:.1f} MB)")
        print(f"  from the exported positions: peak |rho'|/v = {row['fd_velocity_ratio']:.4f}, "
              f"|rho''|/a = {row['fd_acceleration_ratio']:.4f}; peak speed/F = {p.peak_feed_ratio:.6f}")
        if a.dense:
            print(f"  cycle time / 4x denser grid = {row['cycle_vs_4x_denser']:.5f}")
        if a.jerk:
            pj, t_j = best_of(lambda: jerk.plan(prog.motions, m, program=prog, toolpath=p.toolpath,
                                                unlimited=p), 1, key="jerk")
            print(f"  jerk-limited: {t_j:.2f} s wall ({CPU['jerk']:.2f} s CPU) in {pj.rounds} round(s), "
                  f"cycle time {pj.cycle_time_s:.3f} s, ok {pj.ok}")
            with tempfile.TemporaryDirectory(dir=a.out) as d:
                for fmt in setpoints.FORMATS:
                    out = Path(d) / f"sp.{fmt}"
                    meta, t_w = best_of(lambda: setpoints.write(pj, out, fmt=fmt, rate_hz=1000),
                                        a.repeats, key=fmt)
                    row[f"jerk_{fmt}_samples_per_s"] = meta["samples"] / t_w
                    print(f"  jerk-limited write {fmt:4s} {meta['samples'] / t_w:>12,.0f} samples/s, "
                          f"{meta['samples'] / CPU[fmt]:>12,.0f} per CPU second")
    print("\n| program | motions | gridpoints | planning s (CPU s) | motions/s (per CPU s) | cycle s | "
          "CSV samples/s | HAL samples/s | NPZ samples/s | FD v ratio | FD a ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['program']} | {r['motions']} | {r['gridpoints']} | {r['plan_s']:.2f} ({r['plan_cpu_s']:.2f}) | "
              f"{r['motions_per_s']:,.0f} ({r['motions_per_cpu_s']:,.0f}) | {r['cycle_time_s']:.2f} | "
              f"{r['csv_samples_per_s']:,.0f} | "
              f"{r['hal_samples_per_s']:,.0f} | {r['npz_samples_per_s']:,.0f} | "
              f"{r['fd_velocity_ratio']:.4f} | {r['fd_acceleration_ratio']:.4f} |")
    if a.scaling:
        scaling(m)
    return rows


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
