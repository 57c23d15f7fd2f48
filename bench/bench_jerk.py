"""The jerk-limited planner side by side with TOPP-RA and the filter as first shipped.

    python bench/bench_jerk.py [PROGRAM ...]      (default: rest-to-rest moves, the adversarial
                                                  paths of tests/test_plan.py, the samples, and
                                                  engrave.ngc and bear.nc of the corpus)
    python bench/bench_jerk.py --corpus [FOLDER ...]   (default folder: programs)

Columns, in one run on one machine: TOPP-RA's cycle time (velocity and acceleration only, the
lower bound no jerk-limited stream reaches), the filter as first shipped (``jerk.plan(...,
shaped=False)``: one window 2 A / j per run, every blended stretch at the lowest corner share),
the planner shipped now (``jerk.plan``), the ratios of both to TOPP-RA, the ratio of the new one
to the jerk-limited optimum where it is computable (a rest-to-rest straight move: the
closed-form S-curve on the Cartesian machine, the discrete-time LP of tests/test_plan.py on the
Orthoglide; the stream counted in samples), and each one's planning time (TOPP-RA's one solve;
the jerk planners' whole stage, their own TOPP-RA solves included).

``--corpus`` runs each G-code program of ../shared/corpus/FOLDER as the command's default run
does (``run_job`` with --check --no-sim: program zero placed where the program fits, the jerk
limit at the assumed 5e5 mm/s^3), then plans the job's own tool path with the old filter.

Prototype machine, assumed limits (1000 mm/s, 10000 mm/s^2, 5e5 mm/s^3, 0.01 mm, 1 kHz).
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
sys.path.insert(0, str(ROOT / "tests"))      # the reader of rs274's text and the optima are test code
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


def rest_to_rest():
    """(label, machine, motions, optimum s) of straight rest-to-rest moves."""
    from test_jerk_planner import line_limits, s_curve_time
    from test_plan import Q2, discrete_time_optimum
    C = Machine.cartesian()
    M = Machine.default()
    d = np.array([1.0, 0.3, -0.2]) / np.linalg.norm([1.0, 0.3, -0.2])
    out = []
    for L, a, u in ((7.0, [-3.5, 0, 0], d), (15.0, [-7.5, 0, 0], d),
                    (165.5, [-60, -40, -30], np.array([120.0, 90, 70]) / np.linalg.norm([120.0, 90, 70]))):
        a = np.asarray(a, float)
        out.append((f"cartesian rapid {L:g} mm", C, rapids([a, a + L * u]), s_curve_time(L, *line_limits(C, u))))
    for a, b in (([0.0, 0.0, 0.0], [6.0, 2.0, -3.0]), (Q2 + 2.0, Q2 + [14.0, 4.0, 6.0])):
        label = "orthoglide rapid 7 mm, centre" if not np.any(a) else "orthoglide rapid 12.8 mm, Q2"
        out.append((label, M, rapids([a, b]), discrete_time_optimum(a, b, M, RATE)))
    return out


def adversarial():
    import test_plan as tp_
    return [("tight blends near Q2", tp_.q2_tight_blends()), ("zigzag, 0.1 mm steps", tp_.zigzag()),
            ("zigzag of 0.01 mm moves near Q1", tp_.micro_zigzag())]


def row(label, m, prog, mot, optimum=None):
    t0 = time.perf_counter()
    raw = plan.plan(mot, m, program=prog)
    t1 = time.perf_counter()
    old = jerk.plan(mot, m, program=prog, rate_hz=RATE, unlimited=raw, shaped=False)
    t2 = time.perf_counter()
    new = jerk.plan(mot, m, program=prog, rate_hz=RATE, unlimited=raw)
    t3 = time.perf_counter()
    opt = ""
    if optimum is not None:
        from orthoglide_cam.output import setpoints
        opt = f"{(setpoints.sample_count(new.cycle_time_s, RATE) - 1) / RATE / optimum:7.3f}"
    n = int(np.sum(np.isin(mot["kind"], canon.MOTION_KINDS)))
    flags = "" if (old.ok and new.ok) else "  NOT OK"
    print(f"{label:34s} {n:7d} {raw.cycle_time_s:9.3f} {old.cycle_time_s:9.3f} {new.cycle_time_s:9.3f} "
          f"{old.cycle_time_s / raw.cycle_time_s:6.3f} {new.cycle_time_s / raw.cycle_time_s:6.3f} {opt:>7s} "
          f"{t1 - t0:7.2f} {t2 - t1:7.2f} {t3 - t2:7.2f}{flags}", flush=True)
    return raw.cycle_time_s, old.cycle_time_s, new.cycle_time_s, t1 - t0, t2 - t1, t3 - t2


HEADER = (f"{'path':34s} {'motions':>7s} {'TOPP-RA':>9s} {'old s':>9s} {'new s':>9s} {'old/TR':>6s} "
          f"{'new/TR':>6s} {'new/opt':>7s} {'plan TR':>7s} {'plan old':>7s} {'plan new':>7s}")


def main(names):
    m = Machine.default()
    print(HEADER)
    if not names:
        for label, mach, mot, opt in rest_to_rest():
            row(label, mach, None, mot, opt)
        for label, mot in adversarial():
            row(label, m, None, mot)
        names = DEFAULT
    for name in names:
        try:
            prog, mot = load(name, m)
            row(name, m, prog, mot)
        except (OrthoglideError, OSError) as e:
            print(f"{name:34s} skipped: {e}")


def corpus(folders):
    from orthoglide_cam.job import JobOptions, run_job
    from orthoglide_cam.cli import GCODE_SUFFIXES
    print(f"{'program':44s} {'motions':>8s} {'TOPP-RA':>9s} {'old s':>9s} {'new s':>9s} {'old/TR':>6s} "
          f"{'new/TR':>6s} {'plan TR':>7s} {'plan old':>8s} {'plan new':>8s}")
    tot = np.zeros(6)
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
            t0 = time.perf_counter()
            old = jerk.plan(p.toolpath.motions, p.machine, program=res.program, toolpath=p.toolpath,
                            rate_hz=p.rate_hz, shaped=False)
            t_old = time.perf_counter() - t0
            tot += [topp, old.cycle_time_s, p.cycle_time_s, p.raw.planning_time_s, t_old, res.timings_s["plan"]]
            ratios.append((old.cycle_time_s / topp, p.cycle_time_s / topp))
            print(f"{folder + '/' + path.name:44s} {n:8d} {topp:9.2f} {old.cycle_time_s:9.2f} {p.cycle_time_s:9.2f} "
                  f"{ratios[-1][0]:6.2f} {ratios[-1][1]:6.2f} {p.raw.planning_time_s:7.2f} {t_old:8.2f} "
                  f"{res.timings_s['plan']:8.2f}{'' if (p.ok and old.ok) else '  NOT OK'}", flush=True)
    if ratios:
        r = np.array(ratios)
        print(f"{len(r)} programs: cycle time TOPP-RA {tot[0]:.1f} s, old filter {tot[1]:.1f} s "
              f"({tot[1] / tot[0]:.3f} x), new {tot[2]:.1f} s ({tot[2] / tot[0]:.3f} x); per program median "
              f"{np.median(r[:, 0]):.2f} -> {np.median(r[:, 1]):.2f} x, max {r[:, 0].max():.2f} -> {r[:, 1].max():.2f} x; "
              f"planning (one TOPP-RA solve / old / new stage) {tot[3]:.1f} / {tot[4]:.1f} / {tot[5]:.1f} s")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--corpus"]:
        corpus(sys.argv[2:])
    else:
        main(sys.argv[1:])
