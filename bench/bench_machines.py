"""The Orthoglide against the Cartesian (serial PPP) machine at equal joint limits: the paper's
argument, measured.

Both machines have the prototype's cube, frame and program origin, and the same per-joint velocity
and acceleration limits (1000 mm/s, 10000 mm/s^2); the Cartesian's joint i is tool coordinate i
(J = I, psi = 1), the Orthoglide's velocity factors range over [0.5, 2] in the cube (tool speed per
joint speed: 2 towards Q1 = +x+y+z, 0.5 towards Q2). Every program goes through the same pipeline
(``run_job``: interpretation, reach checks, TOPP-RA retiming on the machine's joint path), with
``--check --no-sim`` (no setpoints, no simulation), and so do two synthetic positioning programs.

    python bench/bench_machines.py                 # the samples, the corpus programs, synthetic
    python bench/bench_machines.py --folder samples

Prints one row per program planned on both machines (cycle times, Cartesian / Orthoglide), the
programs either machine refuses and why, and a summary per folder for docs/machine.md.
"""
import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from orthoglide_cam import canon
from orthoglide_cam.timing import plan
from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT.parent / "shared" / "corpus"
SUFFIXES = (".nc", ".ngc", ".gcode")


def folders():
    out = {"samples": ROOT / "samples"}
    for name in ("programs", "programs-more"):
        if (CORPUS / name).is_dir():
            out[name] = CORPUS / name
    return out


def run(path, machine):
    """(cycle time s or None, why not planned)."""
    try:
        res = run_job(path, JobOptions(machine=machine, write_setpoints=False, simulate=False))
    except OrthoglideError as e:
        return None, f"input error: {str(e).splitlines()[0][-80:]}"
    if res.plan is None:
        codes = sorted({f.code for f in res.findings if f.severity == "error"}) or ["no motion"]
        return None, ", ".join(codes)
    return res.plan.cycle_time_s, ""


def synthetic(m_o, m_c):
    """Positioning programs spread over the whole cube, where the velocity factors differ most."""
    sys.path.insert(0, str(Path(__file__).parent))
    from bench_baseline import drilling_grid, full_cube_rapids
    rows = []
    for name, mot in (("full-cube rapids (synthetic)", full_cube_rapids(m_o)),
                      ("drilling grid over the cube (synthetic)", drilling_grid(m_o))):
        t_o = plan.plan(mot, m_o).cycle_time_s
        t_c = plan.plan(mot, m_c).cycle_time_s
        rows.append(("synthetic", name, int(np.isin(mot["kind"], canon.MOTION_KINDS).sum()), t_o, t_c))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--folder", action="append", help="samples, programs, programs-more (default all)")
    args = ap.parse_args(argv)
    m_o = Machine.default()
    m_c = Machine.cartesian(m_o)
    assert np.array_equal(m_o.joint_velocity_mm_s, m_c.joint_velocity_mm_s)
    assert np.array_equal(m_o.joint_acceleration_mm_s2, m_c.joint_acceleration_mm_s2)
    assert np.array_equal(m_o.cube_min, m_c.cube_min) and np.array_equal(m_o.cube_max, m_c.cube_max)
    print(f"Orthoglide: {m_o.name}\nCartesian:  {m_c.name}\n"
          f"joint limits {m_o.joint_velocity_mm_s[0]:g} mm/s, {m_o.joint_acceleration_mm_s2[0]:g} mm/s^2 on both\n")
    t0 = time.perf_counter()
    rows, refused = synthetic(m_o, m_c), []
    for fname, folder in folders().items():
        if args.folder and fname not in args.folder:
            continue
        for p in sorted(x for x in folder.iterdir() if x.suffix in SUFFIXES):
            t_o, why_o = run(p, m_o)
            t_c, why_c = run(p, m_c)
            if t_o is not None and t_c is not None and t_o > 0:
                rows.append((fname, p.name, None, t_o, t_c))
            else:
                refused.append((fname, p.name, why_o or "planned", why_c or "planned"))
            print(f"  {fname}/{p.name}: orthoglide {t_o if t_o is None else round(t_o, 3)} "
                  f"{why_o}; cartesian {t_c if t_c is None else round(t_c, 3)} {why_c}", flush=True)
    print(f"\n{len(rows)} programs planned on both, {len(refused)} not, in {time.perf_counter() - t0:.0f} s\n")
    print("| folder | program | Orthoglide cycle s | Cartesian cycle s | Cartesian / Orthoglide |")
    print("|---|---|---|---|---|")
    for fname, name, _, t_o, t_c in sorted(rows, key=lambda r: -r[4] / r[3]):
        print(f"| {fname} | {name} | {t_o:.3f} | {t_c:.3f} | {t_c / t_o:.4f} |")
    print("\nnot planned on one or both (orthoglide; cartesian):")
    for fname, name, a, b in refused:
        print(f"  {fname}/{name}: {a}; {b}")
    print("\n| programs | planned on both | total Orthoglide s | total Cartesian s | Cartesian / Orthoglide: "
          "total, median, range per program | Orthoglide faster / equal (0.1 %) / slower |")
    print("|---|---|---|---|---|---|")
    groups = {}
    for r in rows:
        groups.setdefault(r[0], []).append(r)
    for fname, rs in groups.items():
        ratios = [t_c / t_o for *_, t_o, t_c in rs]
        to, tc = sum(r[3] for r in rs), sum(r[4] for r in rs)
        faster = sum(q > 1.001 for q in ratios)
        equal = sum(abs(q - 1) <= 0.001 for q in ratios)
        label = ", ".join(r[1] for r in rs) if fname == "synthetic" else fname
        print(f"| {label} | {len(rs)} | {to:.2f} | {tc:.2f} | {tc / to:.3f}, {statistics.median(ratios):.3f}, "
              f"{min(ratios):.3f}-{max(ratios):.3f} | {faster} / {equal} / {len(rs) - faster - equal} |")
    return rows, refused


if __name__ == "__main__":
    main()
