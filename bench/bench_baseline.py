"""Baseline: the same programs planned the way a user of a Cartesian planner has to.

A Cartesian planner (LinuxCNC's trajectory planner and its kin) knows nothing of the joints, so a
user derates its Cartesian limits by the worst velocity factor over the cube:
v_cart = min_i v_i * psi_min, a_cart = min_i a_i * psi_min (psi_min = 0.5 for the prototype:
joint rates are up to 1/psi_min times the tool speed). The baseline then plans trapezoidal
profiles move by move with a junction-deviation corner speed (grbl/Marlin style, deviation =
the blend tolerance), arcs at most sqrt(a_cart r), stops at events and exact-stop modes. Its
stream is sampled at 1 kHz along the programmed path, and the joint velocity and acceleration
it would really command are measured by finite differences, like our own stream.

    python bench/bench_baseline.py [PROGRAM ...]

Prints per program: baseline cycle time, its peak joint ratios (> 1 = the drives are asked for
more than they can do), our cycle time and peak ratios, and the speed-up baseline / ours.
"""
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from orthoglide_cam import canon
from orthoglide_cam.timing import plan
from orthoglide_cam.output import setpoints
from orthoglide_cam.path import toolpath
from orthoglide_cam.errors import OrthoglideError
from orthoglide_cam.machine import Machine

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))      # the reader of rs274's text is test code
from canon_reader import read_canon  # noqa: E402
CORPUS = ROOT.parent / "shared" / "corpus" / "programs"
RATE = 1000.0


# ------------------------------------------------------------------ synthetic programs
def moves(points, kind, feed=np.nan):
    pts = np.asarray(points, float)
    a = canon.empty(len(pts) - 1)
    a["kind"] = kind
    a["start"], a["end"] = pts[:-1], pts[1:]
    a["feed_mm_s"] = feed
    a["line"] = np.arange(1, len(a) + 1)
    return a


def full_cube_rapids(m, n=60, seed=0):
    """Rapids between random points anywhere in the cube (positioning-heavy work)."""
    rng = np.random.default_rng(seed)
    lo, hi = m.to_program(m.cube_min)[0] + 2, m.to_program(m.cube_max)[0] - 2
    return moves(lo + rng.random((n + 1, 3)) * (hi - lo), canon.RAPID)


def drilling_grid(m):
    """A 6x6x3 grid of holes over the whole cube: rapid above each hole, feed 5 mm down, back up."""
    lo, hi = m.to_program(m.cube_min)[0] + 10, m.to_program(m.cube_max)[0] - 10
    parts, here = [], None
    for z in np.linspace(lo[2] + 10, hi[2], 3):
        for x in np.linspace(lo[0], hi[0], 6):
            for y in np.linspace(lo[1], hi[1], 6):
                top = np.array([x, y, z])
                if here is not None:
                    parts.append(moves([here, top], canon.RAPID))
                parts.append(moves([top, top - [0, 0, 5]], canon.FEED, 10.0))
                parts.append(moves([top - [0, 0, 5], top], canon.RAPID))
                here = top
    a = np.concatenate(parts)
    a["line"] = np.arange(1, len(a) + 1)
    return a


# ------------------------------------------------------------------ the Cartesian baseline
def forced_stop(tp):
    """Joins where any planner stops: events, G61/G61.1 (the path's corner stops are ours)."""
    K = tp.n_segments
    stop = np.zeros(K - 1, bool)
    ev = tp.event_stop[(tp.event_stop > 0) & (tp.event_stop < K)]
    stop[ev - 1] = True
    mode = tp.motions["path_mode"][tp.motion[:-1]]
    stop |= mode != canon.BLEND
    return stop


def baseline_profile(tp, v_cart, a_cart, junction_dev_mm):
    """Per segment of the unblended tool path: trapezoid entry/exit speeds, forward/backward."""
    K = tp.n_segments
    L = tp.length
    vmax = np.minimum(tp.feed_mm_s, v_cart)
    arcs = tp.kind == toolpath.ARC
    vmax[arcs] = np.minimum(vmax[arcs], np.sqrt(a_cart * np.maximum(tp.r0[arcs], 1e-12)))
    # corner speed from the junction deviation (turning angle phi between exit/entry tangents)
    k = np.arange(K - 1)
    t_out = tp.evaluate(tp.s0[1:-1], k)[1]
    t_in = tp.evaluate(tp.s0[1:-1], k + 1)[1]
    c = np.clip((t_out * t_in).sum(1), -1, 1)
    phi = np.arccos(c)
    ch = np.cos(0.5 * phi)
    with np.errstate(divide="ignore", invalid="ignore"):
        vj = np.sqrt(a_cart * junction_dev_mm * ch / np.maximum(1 - ch, 1e-300))
    vj = np.where(phi < 1e-9, np.inf, vj)
    vj = np.where(forced_stop(tp) | (phi > math.radians(179.0)) | (junction_dev_mm <= 0), 0.0, vj)
    vj = np.minimum(vj, np.minimum(vmax[:-1], vmax[1:]))
    v = np.concatenate([[0.0], vj, [0.0]])      # speed at each join
    for i in range(K):                          # forward: reachable from the previous join
        v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2 * a_cart * L[i]))
    for i in range(K - 1, -1, -1):              # backward: able to stop in time
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * a_cart * L[i]))
    v0, v1 = v[:-1], v[1:]
    # trapezoid per segment: peak speed limited by vmax and by the length
    vp = np.minimum(vmax, np.sqrt(0.5 * (v0 ** 2 + v1 ** 2) + a_cart * L))
    t_acc = (vp - v0) / a_cart
    t_dec = (vp - v1) / a_cart
    d_acc = (vp ** 2 - v0 ** 2) / (2 * a_cart)
    d_dec = (vp ** 2 - v1 ** 2) / (2 * a_cart)
    t_cru = np.maximum(L - d_acc - d_dec, 0) / np.where(vp > 0, vp, 1)
    return v0, v1, vp, t_acc, t_cru, t_dec, d_acc


def baseline_samples(tp, prof, a_cart, dwell_s):
    v0, v1, vp, t_acc, t_cru, t_dec, d_acc = prof
    T = t_acc + t_cru + t_dec
    t0 = np.concatenate([[0.0], np.cumsum(T)])
    total = t0[-1] + dwell_s
    n = int(math.ceil(t0[-1] * RATE)) + 1
    t = np.arange(n) / RATE
    k = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, tp.n_segments - 1)
    tau = np.clip(t - t0[k], 0, T[k])
    s_acc = v0[k] * np.minimum(tau, t_acc[k]) + 0.5 * a_cart * np.minimum(tau, t_acc[k]) ** 2
    tc = np.clip(tau - t_acc[k], 0, t_cru[k])
    td = np.clip(tau - t_acc[k] - t_cru[k], 0, t_dec[k])
    s_loc = s_acc + vp[k] * tc + vp[k] * td - 0.5 * a_cart * td ** 2
    s = tp.s0[k] + np.minimum(s_loc, tp.length[k])
    return total, tp.evaluate(s, k)[0]


def compare(name, motions, m, program=None):
    psi_min = m.psi_range_over_cube()[0]
    v_cart = float(np.min(m.joint_velocity_mm_s)) * psi_min
    a_cart = float(np.min(m.joint_acceleration_mm_s2)) * psi_min
    sharp = toolpath.build(motions, replace(m, blend_tolerance_mm=1e-300), program=program)
    dwell = float(sharp.event_duration_s.sum())
    base = {}
    for variant, dev in (("stop", 0.0), ("jd", m.blend_tolerance_mm)):
        prof = baseline_profile(sharp, v_cart, a_cart, dev)
        t_b, P = baseline_samples(sharp, prof, a_cart, dwell)
        base[variant] = (t_b, setpoints.finite_difference_ratios(m.ik(P), RATE, m))
    ours = plan.plan(motions, m, program=program)
    n = setpoints.sample_count(ours.cycle_time_s, RATE)
    ro = {"peak_joint_velocity_ratio": 0.0, "peak_joint_acceleration_ratio": 0.0}
    for k0 in range(0, n, 1 << 18):   # chunked, with one sample of overlap for the differences
        t = np.arange(max(0, k0 - 2), min(n, k0 + (1 << 18))) / RATE
        r = setpoints.finite_difference_ratios(ours.joint_positions(t)[0], RATE, m)
        for key in ro:
            ro[key] = max(ro[key], r[key])
    row = {"program": name, "motions": int(np.isin(motions["kind"], canon.MOTION_KINDS).sum()),
           "ours_s": ours.cycle_time_s, "ours_v_ratio": ro["peak_joint_velocity_ratio"],
           "ours_a_ratio": ro["peak_joint_acceleration_ratio"], "v_cart": v_cart, "a_cart": a_cart}
    for variant, (t_b, rb) in base.items():
        row[f"{variant}_s"] = t_b
        row[f"{variant}_v_ratio"] = rb["peak_joint_velocity_ratio"]
        row[f"{variant}_a_ratio"] = rb["peak_joint_acceleration_ratio"]
        row[f"{variant}_speedup"] = t_b / ours.cycle_time_s
    return row


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    m = Machine.default()
    jobs = [("full-cube rapids (synthetic)", full_cube_rapids(m), None),
            ("drilling grid over the cube (synthetic)", drilling_grid(m), None)]
    names = argv or ["bear.nc", "flower_mold.nc", "3dtest.ngc", "cds.ngc", "engrave.ngc"]
    for nm in names:
        f = CORPUS / f"{nm}.canon"
        if f.exists():
            prog = read_canon(f)
            jobs.append((nm, prog.motions, prog))
    rows = []
    for name, mot, prog in jobs:
        try:
            rows.append(compare(name, mot, m, prog))
        except OrthoglideError as e:
            print(f"{name}: skipped ({e})")
            continue
        r = rows[-1]
        print(f"{name}: ours {r['ours_s']:.2f} s (joint v x{r['ours_v_ratio']:.3f}, a x{r['ours_a_ratio']:.3f}); "
              f"baseline with stops {r['stop_s']:.2f} s (v x{r['stop_v_ratio']:.3f}, a x{r['stop_a_ratio']:.3f}); "
              f"with junction deviation {r['jd_s']:.2f} s (v x{r['jd_v_ratio']:.3f}, a x{r['jd_a_ratio']:.3f})")
    if rows:
        r0 = rows[0]
        print(f"\nCartesian limits of the baseline: v = {r0['v_cart']:.0f} mm/s, a = {r0['a_cart']:.0f} mm/s^2 "
              "(joint limits x psi_min over the cube); junction deviation = the blend tolerance")
    print("\n| program | motions | ours: cycle s | ours: peak joint v, a / limit | baseline, exact stops: cycle s "
          "| its peak joint v, a / limit | baseline, junction deviation: cycle s | its peak joint v, a / limit "
          "| gain (stops) | gain (junction dev.) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['program']} | {r['motions']} | {r['ours_s']:.2f} | {r['ours_v_ratio']:.3f}, {r['ours_a_ratio']:.3f} | "
              f"{r['stop_s']:.2f} | {r['stop_v_ratio']:.3f}, {r['stop_a_ratio']:.3f} | {r['jd_s']:.2f} | "
              f"{r['jd_v_ratio']:.3f}, {r['jd_a_ratio']:.3f} | {r['stop_speedup']:.2f}x | {r['jd_speedup']:.2f}x |")
    return rows


if __name__ == "__main__":
    main()
