"""The cost of the joint jerk limit: cycle time with and without it, and planning time.

    python bench/bench_jerk.py [PROGRAM ...]      (default: the samples and some corpus programs)
    python bench/bench_jerk.py --corpus [FOLDER ...]   (default folder: programs)

``--corpus`` runs each G-code program of ../shared/corpus/FOLDER as the command's default run
does (``run_job`` with --check --no-sim: program zero placed where the program fits when it does
not at the cube centre, the jerk limit at the assumed 5e5 mm/s^3) and prints the same columns from
the job's plan (TOPP-RA at the full limits against the jerk-limited stream; "plan s" is one
TOPP-RA solve, "jerk plan s" the job's whole planning stage), then the totals.

Per program (prototype machine, assumed limits: 1000 mm/s, 10000 mm/s^2, jerk 50 x a per second
= 5e5 mm/s^3, blend tolerance 0.01 mm, 1 kHz): TOPP-RA's cycle time (velocity and acceleration
only), the jerk-limited one, their ratio, the stream's peak joint jerk / limit, the rounds and
planning time of each. Synthetic rapids first (straight runs: the filter costs T = 2 A / j per
stop-to-stop run and nothing else).
"""
import sys
import time
from pathlib import Path

import numpy as np

from orthoglide_cam import canon, gcode
from orthoglide_cam.timing import jerk, plan
from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.machine import Machine

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))      # the reader of rs274's text is test code
from canon_reader import read_canon  # noqa: E402
CORPUS = ROOT.parent / "shared" / "corpus" / "programs"
RATE = 1000.0
DEFAULT = ["samples/" + p.name for p in sorted((ROOT / "samples").glob("*.nc"))] + [
    "engrave.ngc", "3dtest.ngc", "bear.nc"]


def rapids(points):
    pts = np.asarray(points, float)
    a = canon.empty(len(pts) - 1)
    a["kind"] = canon.RAPID
    a["start"], a["end"] = pts[:-1], pts[1:]
    a["feed_mm_s"] = np.nan
    a["line"] = np.arange(1, len(a) + 1)
    return a


def load(name, m):
    if name == "rapids across the cube":
        lo, hi = m.to_program(np.array([m.cube_min + 1.0, m.cube_max - 1.0]))
        return None, rapids([lo, hi, [lo[0], hi[1], lo[2]], [hi[0], lo[1], hi[2]]])
    path = ROOT / name if (ROOT / name).exists() else CORPUS / name
    canon_file = path.with_name(path.name + ".canon")
    prog = read_canon(canon_file) if canon_file.exists() else gcode.interpret(path)
    return prog, prog.motions


def main(names):
    m = Machine.default()
    print(f"{'program':32s} {'motions':>8s} {'TOPP-RA s':>10s} {'jerk-lim. s':>11s} {'ratio':>6s} "
          f"{'jerk/lim':>8s} {'rounds':>6s} {'plan s':>7s} {'jerk plan s':>11s}")
    for name in ["rapids across the cube"] + names:
        try:
            prog, mot = load(name, m)
            t0 = time.perf_counter()
            raw = plan.plan(mot, m, program=prog)
            t1 = time.perf_counter()
            p = jerk.plan(mot, m, program=prog, rate_hz=RATE)
            t2 = time.perf_counter()
        except (OrthoglideError, OSError) as e:
            print(f"{name:32s} skipped: {e}")
            continue
        n = int(np.sum(np.isin(mot["kind"], canon.MOTION_KINDS)))
        print(f"{name:32s} {n:8d} {raw.cycle_time_s:10.2f} {p.cycle_time_s:11.2f} "
              f"{p.cycle_time_s / raw.cycle_time_s:6.2f} {p.peak_joint_jerk_ratio:8.3f} "
              f"{p.rounds * p.attempts:6d} {t1 - t0:7.2f} {t2 - t1:11.2f}{'' if p.ok else '  NOT OK'}",
              flush=True)


def corpus(folders):
    from orthoglide_cam.job import JobOptions, run_job
    from orthoglide_cam.cli import GCODE_SUFFIXES
    print(f"{'program':44s} {'motions':>8s} {'TOPP-RA s':>10s} {'jerk-lim. s':>11s} {'ratio':>6s} "
          f"{'jerk/lim':>8s} {'rounds':>6s} {'plan s':>7s} {'jerk plan s':>11s}")
    tot = np.zeros(4)
    ratios = []
    for folder in folders or ["programs"]:
        for path in sorted((ROOT.parent / "shared" / "corpus" / folder).iterdir()):
            if not path.name.lower().endswith(GCODE_SUFFIXES):
                continue
            try:
                res = run_job(path, JobOptions(write_setpoints=False, simulate=False))
            except OrthoglideError as e:
                print(f"{folder + '/' + path.name:44s} skipped: {str(e).splitlines()[0][:60]}")
                continue
            p = res.plan
            if not isinstance(p, jerk.JerkLimitedPlan):
                why = [f.code for f in res.findings if f.code in ("NOT_PLANNED", "NOT_RETIMED", "JERK_LIMIT_NOT_MET",
                                                                  "JERK_LIMIT_NOT_APPLIED")]
                print(f"{folder + '/' + path.name:44s} not jerk-limited: {', '.join(why) or 'no motion'}")
                continue
            topp = p.cycle_time_s_without_jerk_limit       # TOPP-RA at the full limits
            n = int(np.sum(np.isin(res.program.motions["kind"], canon.MOTION_KINDS)))
            tot += [topp, p.cycle_time_s, p.raw.planning_time_s, res.timings_s["plan"]]
            ratios.append(p.cycle_time_s / topp)
            print(f"{folder + '/' + path.name:44s} {n:8d} {topp:10.2f} {p.cycle_time_s:11.2f} "
                  f"{ratios[-1]:6.2f} {p.peak_joint_jerk_ratio:8.3f} {p.rounds * p.attempts:6d} "
                  f"{p.raw.planning_time_s:7.2f} {res.timings_s['plan']:11.2f}{'' if p.ok else '  NOT OK'}",
                  flush=True)
    if ratios:
        r = np.array(ratios)
        print(f"{len(r)} programs: cycle time {tot[0]:.1f} s -> {tot[1]:.1f} s ({tot[1] / tot[0]:.2f} x in all); "
              f"per program median {np.median(r):.2f} x, max {r.max():.2f} x; planning {tot[2]:.1f} s -> {tot[3]:.1f} s")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--corpus"]:
        corpus(sys.argv[2:])
    else:
        main(sys.argv[1:] or DEFAULT)
