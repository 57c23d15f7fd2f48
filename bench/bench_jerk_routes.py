"""Jerk-limited routes measured against each other (#14): TOPP-RA's profile filtered in Cartesian
space (``orthoglide_cam.timing.jerk``) against ruckig planning the arc length s(t) along the path, with
the discrete-time optimum where it is cheap.

    .venv/bin/pip install -e '.[bench]'          (ruckig, the free version: 1-DOF state-to-state)
    nice -n 10 .venv/bin/python bench/bench_jerk_routes.py [--more] [PATH ...]   (default: all paths;
                                          PATH: substrings of their names, e.g. zigzag "first 300")

Prototype machine, assumed limits (1000 mm/s, 10000 mm/s^2, jerk 5e5 mm/s^3, tolerance 0.01 mm),
servo rate 1 kHz. Columns, per path:

- ``TOPP-RA``: ``plan.plan`` (velocity and acceleration limits only; no jerk limit), cycle time s.
- ``filter``: ``jerk.plan(rate_hz=1000)``, the product's jerk-limited route, cycle time s.
- ``rk-run``: ruckig along s, one rest-to-rest profile of s(t) per stop-to-stop run with constant
  limits on s-dot, s-ddot, s-dddot over the whole run (the honest use of free ruckig: it plans
  state-to-state, it cannot follow a limit that varies along s). The limits come from bounds of
  the joint path over the run, per joint i (max over the run, sampled densely on each segment):
  velocity |rho'| V <= v; acceleration |rho'| A + |rho''| V^2 + |d rho'| V rate <= a; jerk
  |rho'| J + 3 |rho''| V A + |rho'''| V^3 + 0.75 |d rho''| V^2 rate + |d rho'| V rate^2 <= j;
  feed |P'| V <= F (the lowest feed of the run's feed segments). d rho', d rho'' are the jumps of
  rho', rho'' at the run's segment joins (a blend's ends, an arc kink): at the servo rate a jump
  of joint acceleration D shows as third differences up to 0.75 D rate (the quadratic B-spline's
  peak), a jump of joint velocity as second and third differences D rate, D rate^2. Of that
  feasible set the (V, A, J) with the shortest ruckig duration is taken (a grid, then a finer
  one around the best). The stream (P(s(t)), IK) is then sampled at 4 kHz and checked as four
  1 kHz streams (four phases of the servo clock, 3 held samples at either end) as
  tests/test_plan.py's ``check_stream`` does: first/second/third differences within 1.005 /
  1.01 / 1.01 of the limits, tool speed within 1.005 F; a run that fails gets its limits v, a, j
  all times k, k found by bisection (``k`` columns: the smallest k over the runs; 1 = the bounds
  held as derived). The whole stream is checked once more on the servo clock at the end
  (``!`` below).
- ``rk-split``: ruckig along s, state-to-state: each run cut at the local minima of TOPP-RA's
  path speed (plateaus at their middle); each piece gets its own constant limits (the same
  bounds over the piece alone); the speed at each cut is at most TOPP-RA's speed there (no
  profile within the acceleration limits is faster at that s) and at most both pieces' V, then
  lowered by a backward and a forward pass so every piece can change speed in its length at its
  limits (the S-curve from a = 0 to a = 0 over dv needs (v0 + v1) / 2 (dv / A + A / J), or
  (v0 + v1) sqrt(dv / J) when dv < A^2 / J); ruckig then plans each piece from (0, v0, 0) to
  (d, v1, 0) with min_velocity 0 (s never runs back). A cut on a segment join (TOPP-RA's minima
  often are) leaves the join's jumps of rho', rho'' out of both pieces' bounds: they cost only
  at the cut's own speed, which is capped so that 0.75 D2 v^2 rate + D1 v rate^2 stays within a
  budget (what the jump costs at the cut's speed cap, at most ``JUMP_BUDGET`` = 0.3 of j), and
  the two pieces either side plan with the rest of j. Checked and shrunk per run as above.
- ``rk-join``: as rk-split, also cut at every segment join whose jump of rho'' (or rho') would
  cost more than ``JOIN_SHARE`` of the jerk limit at TOPP-RA's speed there (a blend's ends, a
  corner between an arc and a line): a straight between two blends then runs at its own limits
  and slows only for the corners at its ends.
- ``LP``: ``discrete_time_optimum`` of tests/test_plan.py (fewest servo periods for a straight
  rapid within v, a, j on the sampled joints; an LP, scipy HiGHS): only for rapids short enough
  (``LP_MAX_MM``); the ``/LP`` columns divide each jerk-limited route's stream length
  ((samples - 1) / rate, the LP's measure) by it.
- ``CPU s``: process CPU time of each route's planning (TOPP-RA; the filter with its checks;
  ruckig with the bounds, the choice of limits, the 4-phase checks and the bisection; rk-split
  and rk-join include their own TOPP-RA run), so a shared machine's load does not count.
- ``!`` after a time: that route's final stream passes a limit (the filter: not ``ok``).

A second table gives each ruckig stream as tests/test_plan.py's ``check_stream`` judges it, with
its functions (``setpoints.finite_difference_ratios``, ``distance_to_programmed``): peak joint
velocity, acceleration and jerk / limit at 1 kHz, the FK distance to the programmed path over
the tolerance (the blends are the only deviation: ruckig follows the tool path exactly), tool
speed / F, and how many ruckig pieces the route planned.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from ruckig import InputParameter, Ruckig, RuckigError, Trajectory

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from orthoglide_cam import canon  # noqa: E402
from orthoglide_cam.timing import jerk, plan  # noqa: E402
from orthoglide_cam.output import setpoints  # noqa: E402
from orthoglide_cam.path import toolpath as tpmod  # noqa: E402
from orthoglide_cam.machine import Machine  # noqa: E402
from motions import moves  # noqa: E402
from test_plan import ADVERSARIAL, Q2, diagonal_rapid, discrete_time_optimum  # noqa: E402

RATE = 1000.0
OVERSAMPLE = 4              # four phases of the servo clock checked: 4 kHz sampled, 4 streams of 1 kHz
TOL = (1.005, 1.01, 1.01)   # first / second / third differences over v / a / j (tests/test_plan.py)
FEED_TOL = 1.005
JUMP_JERK = 0.75            # peak third difference of a joint acceleration step D: 0.75 D rate
BISECT_STEPS = 7
LP_MAX_MM = 20.0            # longer: the LP's linearisation from a straight start does not find the optimum
JOIN_SHARE = 0.05           # rk-join: joins whose jump would cost more of j than this at TOPP-RA's speed are cut
JUMP_BUDGET = 0.3           # ... and the jump may use this share of j at the cut
CORPUS = ROOT.parent / "shared" / "corpus" / "programs"
BEAR_MOTIONS = 300
MORE = {"bear.nc": [1500], "flower_mold.nc": [60, 300]}   # --more


# ================================================================================ paths
def paths(m, more=False):
    """name -> (motions, program, LP endpoints or None); ``more``: longer corpus subsets too."""
    out = {}
    for k, (a, b) in enumerate([([0.0, 0.0, 0.0], [6.0, 2.0, -3.0]), (Q2 + 2.0, Q2 + [14.0, 4.0, 6.0])]):
        name = "rapid 7 mm at the centre" if k == 0 else "rapid 15 mm near Q2"
        out[name] = (moves([a, b], kind=canon.RAPID, line_step=1), None, (np.asarray(a), np.asarray(b)))
    d = diagonal_rapid()
    out["rapid along the diagonal"] = (d, None, (d["start"][0], d["end"][0]))
    F = 3000.0 / 60.0
    out["feed 50 mm F3000 centre"] = (moves([[-25.0, 0, 0], [25.0, 0, 0]], feed=F, line_step=1), None, None)
    out["feed 50 mm F3000 near Q2"] = (moves([Q2 + 1.0, Q2 + [51.0, 1.0, 1.0]], feed=F, line_step=1), None, None)
    for name, f in ADVERSARIAL.items():
        out[name] = (f(), None, None)
    from canon_reader import read_canon     # (tests/: the reader of rs274's text is test code)
    for name, counts in [("bear.nc", [BEAR_MOTIONS] + MORE["bear.nc"] * more),
                         ("flower_mold.nc", MORE["flower_mold.nc"] * more)]:
        f = CORPUS / f"{name}.canon"
        if counts and f.exists():
            prog = read_canon(f)
            for n in counts:
                out[f"{name} first {n}"] = (prog.motions[:n], prog, None)
    return out


# ================================================================================ geometry bounds
def bounds(tp, m, s_lo, s_hi, step_mm=0.1, step_rad=0.01):
    """Per joint, over the path from s_lo to s_hi: max |rho'|, |rho''|, |rho'''| inside segments,
    the largest jumps of rho' and rho'' at joins, max |P'| and the lowest feed of feed segments."""
    k0, k1 = int(tp.segment_at(np.array([s_lo]))[0]), int(tp.segment_at(np.array([s_hi]))[0])
    if k1 > k0 and s_hi <= tp.s0[k1] + 1e-12:
        k1 -= 1
    segs = np.arange(k0, k1 + 1)
    a = np.maximum(tp.s0[segs], s_lo)
    b = np.minimum(tp.s0[segs + 1], s_hi)
    arc = tp.kind[segs] != tpmod.LINE
    ang = np.where(arc, tp.sweep[segs] * (b - a) / np.maximum(tp.length[segs], 1e-300), 0.0)
    n = np.clip(np.maximum(np.ceil((b - a) / step_mm), np.ceil(ang / step_rad)), 8, 4000).astype(int)
    seg = np.repeat(segs, n)
    start = np.repeat(np.cumsum(n) - n, n)
    frac = (np.arange(len(seg)) - start) / np.repeat(n - 1, n)
    s = np.repeat(a, n) + frac * np.repeat(b - a, n)
    P, dP, ddP = tp.evaluate(s, seg)
    _, r1, r2 = m.joint_path(P, dP, ddP)
    same = seg[1:] == seg[:-1]
    ds = np.diff(s)
    r3 = np.abs(np.diff(r2, axis=0))[same] / ds[same][:, None]
    join = np.flatnonzero(~same)            # last sample of a segment, then the first of the next
    out = dict(R1=np.abs(r1).max(0), R2=np.abs(r2).max(0), R3=r3.max(0) if len(r3) else np.zeros(3),
               D1=np.abs(r1[join + 1] - r1[join]).max(0) if len(join) else np.zeros(3),
               D2=np.abs(r2[join + 1] - r2[join]).max(0) if len(join) else np.zeros(3),
               Pmax=float(np.linalg.norm(dP, axis=1).max()))
    feed = tp.feed_mm_s[segs][~tp.rapid[segs]]
    out["F"] = float(feed.min()) if len(feed) else math.inf
    return out


def _over(num, den):
    return np.where(den > 1e-12, num / np.maximum(den, 1e-300), np.inf)


def limit_set(bd, lim, V, A):
    """J for each candidate (V, A) (arrays), from the joint bounds; <= 0 where infeasible."""
    v, a, j = lim
    V, A = V[:, None], A[:, None]
    acc_left = a - bd["R2"] * V * V - bd["D1"] * V * RATE - bd["R1"] * A
    jerk_left = (j - bd["R3"] * V ** 3 - JUMP_JERK * bd["D2"] * V * V * RATE - bd["D1"] * V * RATE ** 2
                 - 3.0 * bd["R2"] * V * A)
    J = _over(jerk_left, bd["R1"]).min(1)
    ok = (acc_left >= 0).all(1) & (bd["R1"] * V <= v).all(1) & (V[:, 0] * bd["Pmax"] <= bd["F"])
    return np.where(ok, J, -1.0)


def v_top(bd, lim):
    """The largest constant path speed the bounds allow (with some acceleration and jerk left)."""
    v, a, j = lim
    hi = min(float(_over(v, bd["R1"]).min()), bd["F"] / bd["Pmax"])
    V = np.geomspace(hi * 1e-6, hi, 400)
    J = limit_set(bd, lim, V, np.full(len(V), 1e-9))
    good = np.flatnonzero(J > 0)
    return float(V[good[-1]]) if len(good) else 0.0


def a_top(bd, lim, V):
    v, a, j = lim
    A1 = _over(a - bd["R2"] * V * V - bd["D1"] * V * RATE, bd["R1"]).min()
    A2 = _over(j - bd["R3"] * V ** 3 - JUMP_JERK * bd["D2"] * V * V * RATE - bd["D1"] * V * RATE ** 2,
               3.0 * bd["R2"] * V).min()
    return float(min(A1, A2))


class Profile1D:
    """ruckig's 1-DOF profile from (0, v0, 0) to (d, v1, 0): duration and the 7 phases."""
    _otg = Ruckig(1)
    _inp = InputParameter(1)
    _tr = Trajectory(1)

    @classmethod
    def duration(cls, d, v0, v1, V, A, J):
        inp = cls._inp
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [d], [v1], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V], [A], [J]
        inp.min_velocity = [0.0]
        try:
            cls._otg.calculate(inp, cls._tr)
        except RuckigError:
            return math.inf
        return cls._tr.duration

    @classmethod
    def phases(cls, d, v0, v1, V, A, J):
        T = cls.duration(d, v0, v1, V, A, J)
        if not math.isfinite(T):
            raise RuntimeError(f"ruckig: no profile for d={d} v0={v0} v1={v1} V={V} A={A} J={J}")
        pr = cls._tr.profiles[0][0]
        assert pr.brake.duration == 0.0
        return T, np.array(pr.t), np.array(pr.j), np.array(pr.a[:7]), np.array(pr.v[:7]), np.array(pr.p[:7])


def choose_limits(bd, lim, d, cap0=0.0, cap1=0.0):
    """(V, A, J) of the feasible set with the shortest ruckig profile over length d from speed
    min(cap0, V) to min(cap1, V); None if the bounds leave nothing."""
    Vt = v_top(bd, lim)
    if Vt <= 0:
        return None

    def best_of(Vs, fr):
        Vg, Fg = np.meshgrid(Vs, fr, indexing="ij")
        Vg = Vg.ravel()
        At = np.array([a_top(bd, lim, x) for x in Vs]).repeat(len(fr))
        Ag = Fg.ravel() * At
        Jg = limit_set(bd, lim, Vg, Ag)
        best = (math.inf, None)
        for V, A, J in zip(Vg, Ag, Jg):
            if J <= 0 or A <= 0:
                continue
            T = Profile1D.duration(d, min(cap0, V), min(cap1, V), V, A, J)
            if T < best[0]:
                best = (T, (float(V), float(A), float(J)))
        return best

    T, x = best_of(np.geomspace(Vt * 1e-3, Vt, 40), np.linspace(0.02, 0.995, 30))
    if x is None:
        return None
    V0 = x[0]
    A0f = x[1] / a_top(bd, lim, V0)
    T2, x2 = best_of(np.clip(np.geomspace(V0 / 1.2, V0 * 1.2, 15), 0, Vt),
                     np.clip(np.linspace(A0f - 0.05, A0f + 0.05, 15), 0.005, 0.999))
    return x2 if T2 < T else x


# ================================================================================ the profiles
class SProfile:
    """s(t) as consecutive ruckig pieces (each from rest or a split speed, a = 0 at both ends)."""

    def __init__(self):
        self.t0, self.dur, self.s_lo = [], [], []
        self.t, self.j, self.a, self.v, self.p = [], [], [], [], []
        self.T = 0.0

    def add(self, s_lo, ph):
        T, t, j, a, v, p = ph
        self.t0.append(self.T)
        self.dur.append(T)
        self.s_lo.append(s_lo)
        for k, x in zip("tjavp", (t, j, a, v, p)):
            getattr(self, k).append(x)
        self.T += T

    def extend(self, other):
        for q in range(len(other.t0)):
            self.add(other.s_lo[q], (other.dur[q], other.t[q], other.j[q], other.a[q], other.v[q], other.p[q]))

    def s_at(self, t):
        t0 = np.asarray(self.t0)
        q = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, len(t0) - 1)
        tau = np.clip(t - t0[q], 0.0, np.asarray(self.dur)[q])
        ph_t = np.asarray(self.t)
        cum = np.concatenate([np.zeros((len(ph_t), 1)), np.cumsum(ph_t, axis=1)], axis=1)
        ph = np.clip((tau[:, None] >= cum[q, 1:7]).sum(1), 0, 6)
        dt = tau - cum[q, ph]
        j, a, v, p = (np.asarray(x)[q, ph] for x in (self.j, self.a, self.v, self.p))
        return np.asarray(self.s_lo)[q] + p + dt * (v + dt * (a / 2 + dt * j / 6))


def stream_ratios(tp, m, prof, rate=RATE, phase=0.0):
    """The sampled stream of s(t) at ``rate`` (phase in periods), 3 held samples at either end:
    peak difference ratios per order and the tool speed over F on feed segments."""
    n = setpoints.sample_count(prof.T, rate)
    t = np.minimum((np.arange(n) + phase) / rate, prof.T)
    t = np.concatenate([np.zeros(3), t, np.full(3, prof.T)])
    s = prof.s_at(t)
    P = tp.position(s)
    rho = m.ik(P)
    lims = (m.joint_velocity_mm_s, m.joint_acceleration_mm_s2, m.jerk_limit_mm_s3)
    r = [float((np.abs(np.diff(rho, o, axis=0)) * rate ** o / np.asarray(lims[o - 1])).max()) for o in (1, 2, 3)]
    seg = tp.segment_at(s)
    feed = np.maximum(np.where(tp.rapid[seg[:-1]], np.inf, tp.feed_mm_s[seg[:-1]]),
                      np.where(tp.rapid[seg[1:]], np.inf, tp.feed_mm_s[seg[1:]]))
    speed = np.linalg.norm(np.diff(P, axis=0), axis=1) * rate
    fm = np.isfinite(feed)
    r.append(float((speed[fm] / feed[fm]).max()) if fm.any() else 0.0)
    if np.any(np.diff(s) < -1e-9):
        r.append(1e9)            # s ran back: not a path-following stream
    return r


def holds(ratios):
    return all(x <= tol for x, tol in zip(ratios, TOL + (FEED_TOL,))) and len(ratios) == 4


def run_holds(tp, m, prof):
    return all(holds(stream_ratios(tp, m, prof, phase=q / OVERSAMPLE)) for q in range(OVERSAMPLE))


def runs_of(tp):
    stop = tp.stop_after.copy()
    stop[-1] = True
    last = np.flatnonzero(stop)
    first = np.concatenate([[0], last[:-1] + 1])
    return tp.s0[first], tp.s0[last + 1]


def plan_run_const(tp, m, lim, s_lo, s_hi):
    bd = bounds(tp, m, s_lo, s_hi)
    x = choose_limits(bd, lim, s_hi - s_lo)
    if x is None:
        return None
    prof = SProfile()
    prof.add(s_lo, Profile1D.phases(s_hi - s_lo, 0.0, 0.0, *x))
    return prof


def _dmin(v0, v1, A, J):
    dv = abs(v1 - v0)
    T = dv / A + A / J if dv >= A * A / J else 2.0 * math.sqrt(dv / J)
    return 0.5 * (v0 + v1) * T


def _max_speed_for(v_other, d, A, J, cap):
    """Largest v <= cap with an S-curve between v and v_other (v above it) fitting in d."""
    if _dmin(cap, v_other, A, J) <= d:
        return cap
    lo, hi = v_other, cap
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _dmin(mid, v_other, A, J) <= d else (lo, mid)
    return lo


def split_points(raw, s_lo, s_hi):
    """Arc lengths of the local minima of TOPP-RA's path speed strictly inside (s_lo, s_hi)."""
    inside = np.flatnonzero((raw.knot_s > s_lo + 1e-9) & (raw.knot_s < s_hi - 1e-9))
    if len(inside) < 3:
        return np.zeros(0), np.zeros(0)
    s, v = raw.knot_s[inside], raw.knot_sd[inside]
    # plateaus (equal speed within 1e-9 relative) count once, at their middle
    new = np.concatenate([[True], np.abs(np.diff(v)) > 1e-9 * np.maximum(v[1:], 1e-9)])
    gv = v[new]
    first = np.flatnonzero(new)
    last = np.concatenate([first[1:], [len(v)]]) - 1
    k = np.arange(1, len(gv) - 1)
    mins = k[(gv[k] < gv[k - 1]) & (gv[k] < gv[k + 1])]
    mid = (first[mins] + last[mins]) // 2
    return s[mid], v[mid]


def topp_speed_at(raw, s):
    """TOPP-RA's path speed at arc lengths s (sdot^2 is linear in s between its knots)."""
    return np.sqrt(np.maximum(np.interp(s, raw.knot_s, raw.knot_sd ** 2), 0.0))


def join_jumps(tp, m, k):
    """|jump| of rho' and rho'' (per joint) at the joins s0[k] (between segments k-1 and k)."""
    s = tp.s0[k]
    _, a1, a2 = m.joint_path(*tp.evaluate(s, k - 1))
    _, b1, b2 = m.joint_path(*tp.evaluate(s, k))
    return np.abs(b1 - a1), np.abs(b2 - a2)


def _jump_speed(D1, D2, budget):
    """Largest speed at which the jumps D1, D2 (per joint) cost at most ``budget`` (per joint) of
    third differences: 0.75 D2 v^2 rate + D1 v rate^2 <= budget."""
    c2, c1 = JUMP_JERK * D2 * RATE, D1 * RATE ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(c2 > 0, (-c1 + np.sqrt(c1 * c1 + 4 * c2 * budget)) / (2 * c2),
                     np.where(c1 > 0, budget / c1, np.inf))
    return v.min(axis=-1)


def plan_run_split(tp, m, lim, s_lo, s_hi, raw, joins=False):
    """State-to-state pieces: cut at TOPP-RA's speed minima; with ``joins`` also at the joins
    where rho'' or rho' jumps by more than would cost JOIN_SHARE of the jerk limit at TOPP-RA's
    speed there. A jump at a cut (TOPP-RA's minima often fall on joins too) is in neither piece's
    bounds: it costs at the cut's own speed, which is capped so its third differences stay
    within a budget (what they cost at the cut's speed cap, at most JUMP_BUDGET of j), and the
    pieces either side keep the rest of j for their own jerk."""
    v, a, j = lim
    cuts, v_cut = split_points(raw, s_lo, s_hi)
    inner = np.flatnonzero((tp.s0 > s_lo + 1e-9) & (tp.s0 < s_hi - 1e-9))
    if joins and len(inner):
        D1, D2 = join_jumps(tp, m, inner)
        vj = topp_speed_at(raw, tp.s0[inner])[:, None]
        cost = (JUMP_JERK * D2 * vj * vj * RATE + D1 * vj * RATE ** 2) / j
        big = (cost > JOIN_SHARE).any(1)
        cuts = np.concatenate([cuts, tp.s0[inner[big]]])
        v_cut = np.concatenate([v_cut, vj[big, 0]])
    o = np.argsort(cuts)
    cuts, v_cut = cuts[o], v_cut[o]
    if len(cuts):                 # cuts closer than 1e-6 mm are one (the lower speed)
        group = np.cumsum(np.concatenate([[True], np.diff(cuts) > 1e-6])) - 1
        low = np.full(group[-1] + 1, np.inf)
        np.minimum.at(low, group, v_cut)
        first = np.flatnonzero(np.concatenate([[True], np.diff(group) > 0]))
        cuts, v_cut = cuts[first], low
    # cuts on a join: the jump's budget and the speed cap it sets
    budget = np.zeros(len(cuts))
    if len(cuts) and len(inner):
        i = np.clip(np.searchsorted(tp.s0[inner], cuts), 0, len(inner) - 1)
        near = np.abs(tp.s0[inner][i] - cuts) <= 1e-9
        if near.any():
            D1, D2 = join_jumps(tp, m, inner[i[near]])
            vc = v_cut[near][:, None]
            need = ((JUMP_JERK * D2 * vc * vc * RATE + D1 * vc * RATE ** 2) / j).max(1) * 1.01
            b = np.minimum(need, JUMP_BUDGET)
            v_cut[near] = np.minimum(v_cut[near], _jump_speed(D1, D2, b[:, None] * j))
            cuts[near] = tp.s0[inner][i[near]]
            budget[near] = b
    edges = np.concatenate([[s_lo], cuts, [s_hi]])
    caps = np.concatenate([[0.0], v_cut, [0.0]])
    share = np.concatenate([[0.0], budget, [0.0]])
    pieces = []
    for q in range(len(edges) - 1):
        bd = bounds(tp, m, edges[q], edges[q + 1])
        lim_q = (v, a, j * (1 - max(share[q], share[q + 1])))
        x = choose_limits(bd, lim_q, edges[q + 1] - edges[q], caps[q], caps[q + 1])
        if x is None:
            return None
        pieces.append(x)
    V = np.array([p[0] for p in pieces])
    vb = caps.copy()
    vb[1:-1] = np.minimum(vb[1:-1], np.minimum(V[:-1], V[1:]))
    d = np.diff(edges)
    for q in range(len(pieces) - 1, -1, -1):          # backward: each piece can brake in its length
        _, A, J = pieces[q]
        if vb[q] > vb[q + 1]:
            vb[q] = _max_speed_for(vb[q + 1], d[q], A, J, vb[q])
    for q in range(len(pieces)):                      # forward: each piece can speed up in its length
        _, A, J = pieces[q]
        if vb[q + 1] > vb[q]:
            vb[q + 1] = _max_speed_for(vb[q], d[q], A, J, vb[q + 1])
    prof = SProfile()
    for q, (Vq, A, J) in enumerate(pieces):
        v0, v1 = vb[q] * (1 - 1e-12), vb[q + 1] * (1 - 1e-12)
        prof.add(edges[q], Profile1D.phases(d[q], v0, v1, Vq, A, J))
    return prof


def plan_ruckig(tp, m, planner, **kw):
    """Every run planned with the limits times k, k bisected down per run until its stream holds
    at four phases of the servo clock. Returns the whole profile and the smallest k used."""
    lim0 = [np.asarray(x, float) for x in (m.joint_velocity_mm_s, m.joint_acceleration_mm_s2, m.jerk_limit_mm_s3)]
    whole, k_min = SProfile(), 1.0
    for s_lo, s_hi in zip(*runs_of(tp)):
        def attempt(k):
            prof = planner(tp, m, [x * k for x in lim0], s_lo, s_hi, **kw)
            return prof if prof is not None and run_holds(tp, m, prof) else None
        prof = attempt(1.0)
        if prof is None:
            lo, hi = 0.5, 1.0
            while (good := attempt(lo)) is None:
                lo, hi = lo / 2, lo
                if lo < 1e-3:
                    raise RuntimeError(f"run {s_lo:.3f}-{s_hi:.3f} mm: no k found")
            for _ in range(BISECT_STEPS):
                mid = 0.5 * (lo + hi)
                p = attempt(mid)
                lo, hi, good = (mid, hi, p) if p is not None else (lo, mid, good)
            prof, k = good, lo
            k_min = min(k_min, k)
        whole.extend(prof)
    return whole, k_min


# ================================================================================ the bench
ROUTES = (("rk-run", plan_run_const, {}),
          ("rk-split", plan_run_split, {}),
          ("rk-join", plan_run_split, dict(joins=True)))


def cpu(f, *a, **kw):
    t0 = time.process_time()
    out = f(*a, **kw)
    return out, time.process_time() - t0


def stream_time(T):
    return (setpoints.sample_count(T, RATE) - 1) / RATE


def test_check(tp, m, prof, motions):
    """The stream as tests/test_plan.py's ``check_stream`` judges it, with its own functions: the
    finite-difference ratios of the 1 kHz joint stream, FK distance to the programmed (unblended)
    path over the tolerance, tool speed from FK positions over F."""
    from test_plan import distance_to_programmed
    n = setpoints.sample_count(prof.T, RATE)
    s = prof.s_at(np.minimum(np.arange(n) / RATE, prof.T))
    rho = m.ik(tp.position(s))
    r = setpoints.finite_difference_ratios(rho, RATE, m)
    P = m.fk(rho)
    tol = np.nanmax(np.where(np.isfinite(motions["blend_tol_mm"]), motions["blend_tol_mm"], m.blend_tolerance_mm))
    dev = float(distance_to_programmed(P, motions, m).max())
    return r, dev / tol


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("paths", nargs="*", help="names (substrings) of the paths to run; default all")
    ap.add_argument("--no-lp", action="store_true", help="skip the discrete-time optimum")
    ap.add_argument("--more", action="store_true", help="also bear.nc's first 1500 motions and flower_mold.nc's "
                    "first 60 and 300 (a few minutes)")
    args = ap.parse_args(argv)
    m = Machine.default()
    allp = paths(m, args.more)
    names = [n for n in allp if not args.paths or any(a in n for a in args.paths)]
    rk = [r[0] for r in ROUTES]
    print(f"{'path':26s} {'TOPP-RA':>8s} {'filter':>8s} " + " ".join(f"{n:>9s} {'k':>5s}" for n in rk)
          + f" {'LP':>7s} " + " ".join(f"{n[:6] + '/LP':>9s}" for n in ["filter"] + rk)
          + " | CPU s: TOPP filter " + " ".join(rk), flush=True)
    checks = []
    for name in names:
        mot, prog, lp = allp[name]
        tp = tpmod.build(mot, m, program=prog)
        dwell = float(tp.event_duration_s.sum())
        raw, c_raw = cpu(plan.plan, mot, m, program=prog)
        fil, c_fil = cpu(jerk.plan, mot, m, program=prog, rate_hz=RATE)
        res = []
        for label, planner, kw in ROUTES:
            def route():
                if planner is plan_run_split:        # its TOPP-RA run counts in its planning time
                    kw2 = dict(kw, raw=plan.plan(mot, m, program=prog, toolpath=tp))
                else:
                    kw2 = kw
                return plan_ruckig(tp, m, planner, **kw2)
            (prof, k), c = cpu(route)
            fd, dev = test_check(tp, m, prof, mot)
            peaks = stream_ratios(tp, m, prof)
            ok = holds(peaks) and dev <= 1.0
            res.append((prof.T + dwell, k, c, ok))
            checks.append((name, label, fd, dev, peaks[3], len(prof.t0)))
        ref = None
        if lp is not None and not args.no_lp and np.linalg.norm(lp[1] - lp[0]) <= LP_MAX_MM:
            ref = discrete_time_optimum(lp[0], lp[1], m, RATE)
        T_all = [fil.cycle_time_s] + [r[0] for r in res]
        lp_cols = (f"{ref:7.4f} " + " ".join(f"{stream_time(T) / ref:9.3f}" for T in T_all)) if ref else \
            f"{'-':>7s} " + " ".join(f"{'-':>9s}" for _ in T_all)
        print(f"{name:26s} {raw.cycle_time_s:8.4f} {fil.cycle_time_s:8.4f}{'' if fil.ok else '!'}"
              + "".join(f" {T:9.4f}{'' if ok else '!'} {k:5.3f}" for T, k, c, ok in res)
              + f" {lp_cols} | {c_raw:.2f} {c_fil:.2f} " + " ".join(f"{r[2]:.2f}" for r in res), flush=True)
    print("\nruckig streams as tests/test_plan.py checks them (1 kHz, finite differences / limit, FK "
          "distance to the programmed path / tolerance, tool speed / F; '!' above: a limit passed):")
    print(f"{'path':26s} {'route':9s} {'pieces':>6s} {'v':>6s} {'a':>6s} {'j':>6s} {'dev':>6s} {'F':>6s}")
    for name, label, fd, dev, fr, npieces in checks:
        print(f"{name:26s} {label:9s} {npieces:6d} {fd['peak_joint_velocity_ratio']:6.3f} "
              f"{fd['peak_joint_acceleration_ratio']:6.3f} {fd['peak_joint_jerk_ratio']:6.3f} {dev:6.3f} {fr:6.3f}")


if __name__ == "__main__":
    main()
