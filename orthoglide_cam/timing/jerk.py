"""Joint jerk limits on the retimed stream: TOPP-RA's profile, then a moving average of the tool
position over a time T per stop-to-stop run (a finite-impulse-response filter in Cartesian space).

A box kernel of unit area averages the tool's velocity and acceleration, so the tool speed never
exceeds the programmed feed and the averaged acceleration never exceeds its peak; the third
derivative is (A(t) - A(t - T)) / T. Three choices make the stream near time-optimal (#25):

- **The window** of a run is the narrowest over which its joints' acceleration changes by at
  most j T (``_initial_widths``): A / j where the profile cruises between its ramps (the ramp of
  the optimal S-curve), up to 2 A / j where it flips from +A to -A at once.
- **Straight stretches** (one line, or collinear ones, stop to stop) are shaped for that window
  (``_straight_run_limits``): a speed cap, an acceleration share and gridpoints at the knees
  make TOPP-RA's profile a trapezoid whose cruise lasts its window; on a Cartesian machine a
  rest-to-rest move is then the closed-form S-curve (``s_curve_peaks``).
- **Blended stretches** run at the corner share fastest for them (``_corner_shares``): arcs
  and blends are pulled inward by about a_n T^2 / 24 and T grows with the acceleration, so each
  stretch with arcs or blends is planned at a few shares of the corner acceleration
  (``corner_acceleration_mm_s2``) and keeps the fastest whose stream holds. Corners sharper than
  ``STOP_ABOVE_RAD`` between moves long beside their blend stop instead of blending (their blend
  within the tolerance is too small to pass quickly under a jerk limit). The blends keep to
  ``STREAM_BLEND_SHARE`` of the tolerance (``toolpath.build(blend_share=)``): the window's pull
  adds to the blend's at every kink. Where that stream is slow, other routes (blends at the whole
  tolerance, the blended path, the filter as first shipped, stops at every corner turning by
  more than ``STOPS_ROUTE_RAD``) are planned and checked the same way and the fastest that holds
  ships (``plan``); a route is left once it cannot win (the stops route before it is planned,
  where an estimate from below of its time already takes as long).

Straight moves stay on their line (an average of collinear points); curved parts are pulled
inward, measured by FK against the programmed path. The stream is checked as a drive sees it
(``check_stream``: first, second and third differences at the servo rate, tool speed over F,
distance to the programmed path) and the plan redone until it holds: a joint limit passed by a
little (the Jacobian changing across a window) derates that limit for TOPP-RA or the jerk the
window is chosen for; the feed, the tolerance or a limit passed by more caps the raw speed over
the offending window's arc-length range; a run that still leaves the tolerance gets half the
acceleration share (T shrinks with A). Each run starts and ends at rest with zero acceleration
(the average of a position held still), so exact stops stay exact; no segment is shortened or
skipped; each run takes T longer than its TOPP-RA profile, and the stream holds each stop for at
least two samples at its exact point (``_holds``: under two periods).

Positions are exact integrals: the prefix integral of P(t) is summed over TOPP-RA's knot intervals
(constant path acceleration, one tool-path segment each), in closed form on lines (P is quadratic
in t there) and by 5-point Gauss-Legendre quadrature on arcs (accurate to ~1e-12 mm on their
short intervals), so the third differences of the stream are not quadrature noise.

Measured against the other routes tried (docs/retiming.md "Jerk limits"): a filter of the path
parameter s(t) (exact path by construction) must slow every G1-continuous blend so that the jump
of curvature at its ends stays under the limit (28 x TOPP-RA's time on the tight-blend path); a
cascade of two boxes over TOPP-RA's profile at a high share did not lower the jerk of bear.nc's
relief below one box's (the profile's own dips at the kinks, -A to +A, set it).
"""
from __future__ import annotations

import math
import time as _time
from itertools import chain
from dataclasses import dataclass, field, replace

import numpy as np

from ..processes import cores, forked_map, threaded_map
from ..compiled import use_compiled
from . import plan as planmod
from ..path import toolpath as tpmod

GL_X, GL_W = np.polynomial.legendre.leggauss(5)
GL2 = np.polynomial.legendre.leggauss(2)
CHUNK = 1 << 15
JERK_TARGET = 0.995        # aim the measured jerk this far under the limit (the printed stream's
                           # rounding adds its own third differences)
MAX_ROUNDS = 6
FEED_AT_F_ROUND = 3      # from this round on a feed passed is capped at F over the window's range
MAX_ATTEMPTS = 5
CORNER_FACTOR = 0.25
STREAM_BLEND_SHARE = 0.3   # the first route's blends keep to this share of the tolerance, the rest left to
                           # the filter's pull (bear.nc 239.5 -> 214.4 s at 1 kHz; 0.25: 215.4, 0.4: 224.5)
STOP_ABOVE_RAD = math.radians(60.0)   # corners turning by more stop in the jerk-limited stream: the blend
                          # within 0.01 mm of a 60 degree corner has R 0.065 mm, which a jerk-limited
                          # stream passes at about (j R^2)^(1/3) = 13 mm/s; stopping and starting
                          # again costs less than that slow pass (bench: arcs-3planes 1.13 -> 1.04 x
                          # TOPP-RA, 3dtest.ngc 1.20 -> 1.04 x, engrave.nc 1.26 -> 1.05 x)
STOPS_ROUTE_RAD = math.radians(5.0)   # the route that stops at every corner turning by more (``plan``): at
                          # high feeds a blended stretch's low corner share costs more than stopping
                          # (scorpion.nc at 10 x F, G64 P0.01, --machine cartesian: 25.14 -> 22.41 s;
                          # every route stopping there: 2 deg 22.22, 3 deg 22.19, 5 deg 22.28, 8 deg
                          # 22.71, 15 deg 23.47 s); at the programmed feeds it loses (bear.nc 290.8 s
                          # against 214.4 s; every route stopping there, bear.nc 240.2 s, flower_mold.nc
                          # 3014 s against 2905 s): planned only where the first route is slow, and
                          # left by its estimate on bear.nc
CORNER_CANDIDATES = (2.0, 4.0, 8.0)   # the shares a blended stretch may run at, x the corner share (or
                          # the corner share itself when neither holds)
CANDIDATE_ROUNDS = 2     # rounds each candidate gets before it is compared
CANDIDATE_DEVIATION = 1.5  # ... and how far past the tolerance it may be left by them
SECOND_ROUTE_ABOVE = 1.05  # the other routes are planned too where the first one's stream takes more
                          # than this x TOPP-RA's time (within it the first filter won by 0.06 % at most
                          # on the golden programs, and its route costs a third of the planning) ...
WHOLE_BLENDS_SAMPLES = 2e5  # ... and the one with whole blends where it is this many moving samples or
WHOLE_BLENDS_ABOVE = 1.02   # fewer and more than this x TOPP-RA's time (200 s at 1 kHz: seconds of
                          # planning; samples/engrave.nc 11.56 s at 0.3 of the blends, 11.47 s at the
                          # whole tolerance; within 1.02 x no sample gained)
CANDIDATE_MAX_SAMPLES = 4e6  # a stream of more moving samples, or a path of more segments, plans at
CANDIDATE_MAX_SEGMENTS = 100_000  # one candidate alone, by one route (the search's passes and the
                          # second route would multiply a long job's planning: 67 min of motion at
                          # 1 kHz; a 67k-motion relief) ...
LONG_STREAM_CANDIDATE = CORNER_CANDIDATES[1]  # ... this one, the search's most frequent choice on
                          # the first route (bear.nc: 275 of its 300 blended stretches). Unsearched, 1 kHz:
                          # bear.nc 266.6 s at x2, 214.8 at x4 (214.4 searched), 697.8 at x8; engrave.ngc
                          # 55.0 / 50.7 / 62.4; flower_mold.nc 3052 / 2968 / 2905; the 60k relief 1413.6 /
                          # 1393.2 / 1389.1 (x8 everywhere when searched)
DEVIATION_WATCH = 0.8     # windows past this share of the tolerance are reported (the candidate
                          # search reads them); one past the tolerance is capped to this share
DEVIATION_SLACK_MM = 1e-3  # the stream may pass the tolerance by 1 um (the issue's allowance): a blend
                          # the tool path already puts at the tolerance otherwise leaves no room
                          # for any pull, and the rounds only approach it from above
SMALL_EXCESS = 1.05      # a limit passed by less than this share is derated, not capped
CAP_MARGIN = 0.97       # a capped window aims this far under the limit it passed
MIN_CAP_MM_S = 0.1      # never cap a window's speed below this (a zero cap would stall)
ARC_SAG_MM = 1e-5        # the programmed path's chords stay this close to its arcs (1 % of the slack)
MAX_OVER_ROWS = 1 << 20  # limit passes one check keeps row by row (48 B each); more are merged (_compact_over)
SWING_STEP_PERIODS = 0.25  # the raw acceleration's samples per servo period, inverted (its swing)
SWING_STEPS_DOWN = 4      # widths tried down from 2 A / j, each the change across the one before
SWING_NARROWER = 1e-3     # ... while they narrow by more than this share
SWING_STEPS_UP = 3        # widths tried up from A / j, each the change across the one before
SWING_BLOCK = 1 << 16
STRAIGHT_SAMPLES = 33     # points along a straight stretch where its joint-space limits are taken
S_CURVE_CRUISE_MARGIN_S = 2.5e-4  # a straight stretch's cruise this much longer than A / j (s): the
                          # width A / j then holds as the swing's samples see it
S_CURVE_CRUISE_MARGIN = 0.003  # ... and this share of the window (the ramps' d2 rho / ds2, left out)
STRAIGHT_SHARES = 40      # acceleration shares tried per straight stretch (1/40 .. 1)
STRAIGHT_BISECTIONS = 30  # its cruise speed found to 1e-9 of the limit
PARTIAL_COMPILED_MIN = 50_000  # rows of a stream's integrals from which they run compiled (filter_kernels)
STRAIGHT_COMPILED_MIN = 500  # stretches from which their search runs compiled (filter_kernels)
PARALLEL_STRAIGHT_STRETCHES = 2000  # ... and in a block per thread on every core (the relief's 5,200: 0.4 s
#                             a search on one core)
SWING_FINE_PERIODS = 0.1  # a short run's acceleration sampled this finely (periods)
SWING_FINE_ROWS = 1 << 15  # ... when that takes at most this many samples
SWING_KEEP_ROWS = 1 << 22  # a run with more samples than this keeps 2 A / j (memory, time)
SWING_BATCH_ROWS = 1 << 19  # runs sampled and searched together, about this many samples at once
COMPILED_MIN_SAMPLES = 300_000  # the width search compiled from this many acceleration samples a
#   batch on (or once loaded): numba's start-up (0.3 s) against numpy's 1 us more per sample
CHECK_CHUNK = 1 << 17     # samples a stream check takes at once
PARALLEL_CHECK_CHUNKS = 4  # a stream of this many check chunks is checked on every core
PARALLEL_WIDTH_SAMPLES = 1 << 21  # ... and the widths searched on every core from this many samples
FOLLOW_REACH = 2         # the chords either side a followed sample's bound searches at each step
QUERY_WORKERS = -1       # the path-deviation check's KD-tree queries on every core (same answers)
LIMIT_NOISE = 1e-6      # a joint difference over its limit by less than this share is rounding (a
                        # profile at the limit exactly: positions are differences of prefix integrals)
FEED_NOISE = 1e-6       # tool speed over F by less than this share is rounding (a cruise at F
                        # exactly; the positions are differences of prefix integrals, ~1e-10 mm)


class JerkLimitedPlan:
    """A TOPP-RA plan (``raw``) with each stop-to-stop run filtered by a moving average of width
    ``T[r]`` s. A ``timing.base.Plan``, as TOPP-RA's is, for the writers and the report."""

    jerk_limited = True

    def __init__(self, raw: planmod.ToppraPlan, machine, T, rate_hz: float | None = None):
        self.raw, self.machine, self.toolpath = raw, machine, raw.toolpath
        self.windows, self.gridpoints = raw.windows, raw.gridpoints
        self.run_i0, self.run_i1 = _run_knots(raw)
        self.raw_t0 = raw.knot_t[self.run_i0]
        self.raw_t1 = raw.knot_t[self.run_i1]
        self.T = np.asarray(T, float).copy()
        if len(self.T) != len(self.run_i0):
            raise ValueError("one filter width per run")
        self.hold = _holds(self.raw_t0, self.raw_t1, self.T, rate_hz)
        cum, held = np.cumsum(self.T), np.cumsum(self.hold)
        self.shift_before = cum - self.T + held
        self.shift_after = cum + held
        self.out_t0 = self.raw_t0 + self.shift_before
        self.out_t1 = self.raw_t1 + self.shift_after
        # the integrals are taken about a reference point (rounding); a table machine's controlled
        # coordinates (part-frame x, y, z and the angles) about 0
        self.nc = machine.kinematics.n_coordinates
        self.ref = (np.zeros(self.nc) if machine.kinematics.places_part
                    else np.asarray(machine.cube_centre, float))
        self._prefix()
        self.P0 = self._raw_tip(self.raw_t0)[0]
        self.P1 = self._raw_tip(self.raw_t1)[0]
        self.C0 = self.Ck[self.run_i0]
        self.C1 = self.Ck[self.run_i1]
        self.peak_joint_velocity_ratio = self.peak_joint_acceleration_ratio = np.nan
        self.peak_joint_jerk_ratio = self.peak_feed_ratio = np.nan
        self.peak_tip_acceleration_ratio = raw.peak_tip_acceleration_ratio
        self._unlimited_cycle_time_s = raw.cycle_time_s
        self.rounds = 0
        self.corner_stops = 0    # corners stopped at where the programmed path blends (``plan``)
        self.planning_time_s = raw.planning_time_s
        self.line_numbers = raw.line_numbers
        self.line_start_s = self.out_time(raw.line_start_s)

    # ------------------------------------------------------------------ raw profile
    def _raw_tip(self, t):
        raw, tp = self.raw, self.toolpath
        _, i, s, sd, u = raw._locate(t)
        P, dP, ddP = tp.evaluate(s, raw.interval_segment[i])
        return P, dP * sd[:, None], ddP * (sd * sd)[:, None] + dP * u[:, None]

    def _raw_position(self, t):
        raw = self.raw
        _, i, s, _, _ = raw._locate(t)
        return self.toolpath.position(s, raw.interval_segment[i])

    def _partial(self, i, t_end, compiled="auto"):
        """Integral of P - ref over [knot_t[i], t_end] (inside interval i), (N,3): on a line of a
        3-coordinate path in closed form (P = p0 + e1 (s - s0), s quadratic in t: the integral of
        s is cubic; the stream's positions 1.3-1.4 x faster than with the 2-point rule it replaced,
        the same to their own rounding), else Gauss-Legendre, 2 points on lines (exact), 5 on
        arcs. Compiled
        (``filter_kernels.partial_integrals``) on a 3-coordinate path from ``PARTIAL_COMPILED_MIN``
        rows: the stream's evaluation (each sample integrates at t - T and t) and every plan's
        prefix; the numpy form (``_partial_numpy``) is the reference (the same bits, tested)."""
        i = np.asarray(i, np.intp)
        if self.nc == 3 and use_compiled(compiled, len(i), PARTIAL_COMPILED_MIN, f"{__package__}.filter_kernels"):
            from . import filter_kernels    # numba loads on first use
            raw, tp = self.raw, self.toolpath
            out = np.empty((len(i), 3))
            filter_kernels.partial_integrals(
                i, np.asarray(t_end, float) - raw.knot_t[i], raw.knot_s, raw.knot_sd, raw.interval_sdd,
                raw.interval_segment, tp.geometry, np.asarray(self.ref, float), GL_X, GL_W, out)
            return out
        return self._partial_numpy(i, t_end)

    def _partial_numpy(self, i, t_end):
        raw, tp = self.raw, self.toolpath
        out = np.empty((len(i), self.nc))
        arc = tp.kind[raw.interval_segment[i]] != tpmod.LINE
        lines = np.flatnonzero(~arc)
        if self.nc == 3:
            # filter_kernels.partial_row's closed form, in its operations; the 2-point rule below
            # takes a table machine's lines (their angles too)
            ii, k = i[lines], raw.interval_segment[i[lines]]
            h = t_end[lines] - raw.knot_t[ii]
            si = h * (raw.knot_s[ii] - tp.s0[k]) + h * h * (0.5 * raw.knot_sd[ii] + raw.interval_sdd[ii] * h / 6.0)
            out[lines] = h[:, None] * (tp.p0[k] - self.ref) + tp.e1[k] * si[:, None]
            lines = lines[:0]
        for rows, (x, w) in ((lines, GL2), (np.flatnonzero(arc), (GL_X, GL_W))):
            if not len(rows):
                continue
            ii = i[rows]
            h = t_end[rows] - raw.knot_t[ii]
            tau = 0.5 * h[:, None] * (x + 1.0)
            v0, u = raw.knot_sd[ii][:, None], raw.interval_sdd[ii][:, None]
            s = np.clip(raw.knot_s[ii][:, None] + v0 * tau + 0.5 * u * tau * tau,
                        raw.knot_s[ii][:, None], raw.knot_s[ii + 1][:, None])
            P = tp.position(s.ravel(), np.repeat(raw.interval_segment[ii], len(x)))
            P = P.reshape(len(ii), len(x), self.nc) - self.ref
            out[rows] = 0.5 * h[:, None] * np.einsum("g,ngk->nk", w, P)
        return out

    def _prefix(self):
        raw = self.raw
        n = len(raw.interval_sdd)
        parts = []
        for lo in range(0, n, CHUNK):
            i = np.arange(lo, min(n, lo + CHUNK))
            parts.append(self._partial(i, raw.knot_t[i + 1]))
        inc = np.concatenate(parts) if parts else np.zeros((0, self.nc))
        self.Ck = np.concatenate([np.zeros((1, self.nc)), np.cumsum(inc, axis=0)])

    def _C(self, t):
        raw = self.raw
        i = np.clip(np.searchsorted(raw.knot_t, t, side="right") - 1, 0, len(raw.interval_sdd) - 1)
        t = np.clip(t, raw.knot_t[i], raw.knot_t[i + 1])
        return self.Ck[i] + self._partial(i, t)

    def _C_ext(self, r, u):
        """Prefix integral of the run's position (held before and after the run) from its start."""
        D = self.raw_t1[r] - self.raw_t0[r]
        out = np.empty((len(r), self.nc))
        before, after = u <= 0, u >= D
        mid = ~(before | after)
        out[before] = u[before, None] * (self.P0[r[before]] - self.ref)
        ra = r[after]
        out[after] = (self.C1[ra] - self.C0[ra]) + (u[after] - D[after])[:, None] * (self.P1[ra] - self.ref)
        rm = r[mid]
        out[mid] = self._C(self.raw_t0[rm] + u[mid]) - self.C0[rm]
        return out

    def _raw_s(self, r, u):
        """Raw arc length at run-local time u (held outside the run)."""
        D = self.raw_t1[r] - self.raw_t0[r]
        return self.raw.path_state(self.raw_t0[r] + np.clip(u, 0.0, D))[0]

    # ------------------------------------------------------------------ time maps
    @property
    def cycle_time_s(self) -> float:
        return float(self.raw.cycle_time_s + self.T.sum() + self.hold.sum())

    @property
    def cycle_time_s_without_jerk_limit(self) -> float:
        """TOPP-RA's cycle time at the full limits (``plan``'s ``unlimited``; before it is set,
        that of the profile the filter starts from)."""
        return float(self._unlimited_cycle_time_s)

    @property
    def path_length_mm(self):
        return self.raw.path_length_mm

    @property
    def motions_planned(self):
        return self.raw.motions_planned

    @property
    def max_path_deviation_mm(self) -> float:
        """The stream is within its measured share of the tolerance (+ 1 um) of the programmed
        path, and the tool path within the tolerance of it: so within their sum of the tool path."""
        tp = self.toolpath
        tol = tp.blend_tolerance_mm[np.isfinite(tp.blend_tolerance_mm)] if tp.blend_tolerance_mm is not None else []
        tol_max = max(float(np.max(tol, initial=0.0)), float(self.machine.blend_tolerance_mm))
        ratio = max(float(getattr(self, "deviation_ratio", 1.0)), 0.0)   # set by the stream's check
        return (1.0 + ratio) * tol_max + 1e-3

    @property
    def line_start_times_s(self) -> dict:
        return dict(zip(self.line_numbers.tolist(), self.line_start_s.tolist()))

    def out_time(self, t_raw):
        """Filtered time of a raw time: inside a run, when the window's centre passes it; at a stop
        (or during a dwell), after the run's extra T."""
        t_raw = np.asarray(t_raw, float)
        if not len(self.T):
            return t_raw.copy()
        r = np.searchsorted(self.raw_t0, t_raw, side="right") - 1
        rc = np.clip(r, 0, len(self.T) - 1)
        inside = (r >= 0) & (t_raw > self.raw_t0[rc]) & (t_raw < self.raw_t1[rc])
        after = (r >= 0) & (t_raw >= self.raw_t1[rc])
        return np.where(inside, t_raw + self.shift_before[rc] + 0.5 * self.T[rc],
                        np.where(after, t_raw + self.shift_after[rc], t_raw + np.where(r >= 0, self.shift_before[rc], 0.0)))

    def _where(self, t):
        """Run index (-1 when at rest), local time in the run, and the raw time the window's
        centre (or the rest) corresponds to."""
        t = np.asarray(t, float).ravel()
        if not len(self.T):
            return np.full(len(t), -1), np.zeros(len(t)), t
        r = np.searchsorted(self.out_t0, t, side="right") - 1
        rc = np.clip(r, 0, len(self.T) - 1)
        moving = (r >= 0) & (t < self.out_t1[rc])
        tau = t - self.out_t0[rc]
        D = self.raw_t1[rc] - self.raw_t0[rc]
        # at rest: the raw time of the rest (a hold is longer than the raw rest it extends)
        rest_end = np.append(self.raw_t0, np.inf)[r + 1]
        centre = np.where(moving, self.raw_t0[rc] + np.clip(tau - 0.5 * self.T[rc], 0, D),
                          np.minimum(t - np.where(r >= 0, self.shift_after[rc], 0.0), rest_end))
        return np.where(moving, rc, -1), tau, centre

    def tip_state(self, t, derivatives=True, compiled: bool = False):
        """Tool position (machine frame), velocity and acceleration at times t; the run index and
        the raw time of the window's centre. ``compiled``: the positions alone (``derivatives``
        False) by ``stream_kernels.filtered_positions`` on a 3-coordinate path (the same bits)."""
        t = np.asarray(t, float).ravel()
        if compiled and not derivatives and self.nc == 3 and len(self.T):
            from . import stream_kernels    # numba loads on first use
            raw, n = self.raw, len(t)
            P, r, centre = np.empty((n, 3)), np.empty(n, np.intp), np.empty(n)
            stream_kernels.filtered_positions(
                np.ascontiguousarray(t), self.out_t0, self.out_t1, self.raw_t0, self.raw_t1, self.T,
                self.shift_after, self.P0, self.P1, self.C0, self.C1, self.Ck, np.asarray(self.ref, float),
                raw.knot_t, raw.knot_s, raw.knot_sd, raw.interval_sdd, raw.interval_segment,
                self.toolpath.geometry, (GL_X, GL_W), P, r, centre)
            return P, None, None, r, centre
        r, tau, centre = self._where(t)
        mv = np.flatnonzero(r >= 0)
        if derivatives:
            P = self._raw_tip(np.clip(centre, 0, self.raw.cycle_time_s))[0]
            V, A = np.zeros_like(P), np.zeros_like(P)
        else:
            # positions only (the export, the check): the raw tip is needed at rest alone, where
            # the stream holds it; a moving sample is the window's average
            P, V, A = np.empty((len(t), self.nc)), None, None
            rest = np.flatnonzero(r < 0)
            if len(rest):
                P[rest] = self._raw_position(np.clip(centre[rest], 0, self.raw.cycle_time_s))
        if len(mv):
            rr, tt = r[mv], tau[mv]
            T = self.T[rr]
            P[mv] = (self._C_ext(rr, tt) - self._C_ext(rr, tt - T)) / T[:, None] + self.ref
            if derivatives:
                D = self.raw_t1[rr] - self.raw_t0[rr]
                Pa, Va, _ = self._raw_tip(self.raw_t0[rr] + np.clip(tt, 0, D))
                Pb, Vb, _ = self._raw_tip(self.raw_t0[rr] + np.clip(tt - T, 0, D))
                Va[(tt <= 0) | (tt >= D)] = 0.0
                Vb[(tt - T <= 0) | (tt - T >= D)] = 0.0
                V[mv] = (Pa - Pb) / T[:, None]
                A[mv] = (Va - Vb) / T[:, None]
        return P, V, A, r, centre

    # ------------------------------------------------------------------ Plan interface
    def state(self, t) -> planmod.JointState:
        t = np.asarray(t, float).ravel()
        out = []
        for lo in range(0, max(len(t), 1), CHUNK):
            tt = t[lo:lo + CHUNK]
            P, V, A, r, centre = self.tip_state(tt)
            rho, rd, rdd = self.machine.joint_path(P, V, A)
            s, _, _ = self.raw.path_state(centre)
            out.append(planmod.JointState(t=tt, s=s, rho=rho, rho_dot=rd, rho_ddot=rdd, position=P,
                                          speed_mm_s=(np.linalg.norm(V, axis=1) if self.toolpath.a0 is None
                                                      else self.toolpath.feed_speed(V, self.segment_at(tt))),
                                          line=self.raw.line_of(centre)))
        if len(out) == 1:
            return out[0]
        return planmod.JointState(*(np.concatenate([getattr(o, f) for o in out])
                                    for f in ("t", "s", "rho", "rho_dot", "rho_ddot", "position",
                                              "speed_mm_s", "line")))

    def window_arc_lengths(self, t, run, centre):
        """The raw arc lengths at the windows' ends of samples at times t (their runs and
        centres as ``tip_state`` gives them) and the segment at each centre, compiled
        (``stream_kernels.window_arc_lengths``; ``_raw_s``, ``raw.path_state`` and
        ``segment_at`` the numpy forms): (s_lo, s_hi, segment)."""
        from . import stream_kernels    # numba loads on first use
        raw, n = self.raw, len(t)
        s_lo, s_hi, seg = np.empty(n), np.empty(n), np.empty(n, np.intp)
        stream_kernels.window_arc_lengths(np.ascontiguousarray(t, float), run, centre, self.out_t0, self.raw_t0,
                                          self.raw_t1, self.T, raw.knot_t, raw.knot_s, raw.knot_sd,
                                          raw.interval_sdd, raw.interval_segment, s_lo, s_hi, seg)
        return s_lo, s_hi, seg

    def joint_positions(self, t, compiled: bool = False):
        """rho (N, joints) and the source lines at times t; ``compiled``: through the kernels
        (``tip_state``'s, the kinematics' ``compiled_ik``, TOPP-RA's ``line_of``), the same bits."""
        t = np.asarray(t, float).ravel()
        rho = np.empty((len(t), self.machine.kinematics.n_joints))
        line = np.empty(len(t), np.int64)
        ik = self.machine.kinematics.compiled_ik if compiled else self.machine.ik
        for lo in range(0, len(t), CHUNK):
            P, _, _, _, centre = self.tip_state(t[lo:lo + CHUNK], derivatives=False, compiled=compiled)
            rho[lo:lo + CHUNK] = ik(P)
            line[lo:lo + CHUNK] = self.raw.line_of(centre, compiled=compiled)
        return rho, line

    def line_of(self, t):
        return self.raw.line_of(self._where(t)[2])

    def segment_at(self, t):
        """Tool-path segment at the window's centre (what the report and the feed check name)."""
        c = self._where(t)[2]
        i = np.clip(np.searchsorted(self.raw.knot_t, c, side="right") - 1, 0, len(self.raw.interval_segment) - 1)
        return self.raw.interval_segment[i]

    def tool_at(self, t):
        tp = self.toolpath
        return tp.motions["tool"][tp.motion[self.segment_at(t)]]

    def tip_position(self, t):
        t = np.asarray(t, float).ravel()
        P = self.tip_state(t, derivatives=False)[0]
        tools = self.tool_at(t)
        gauge = np.array([self.machine.gauge_length(int(k)) for k in tools]) if len(tools) else np.zeros(0)
        return self.machine.to_program(P, gauge)

    def summary(self) -> dict:
        d = self.raw.summary()
        d.update(cycle_time_s=self.cycle_time_s, cycle_time_without_jerk_limit_s=self.cycle_time_s_without_jerk_limit,
                 peak_joint_velocity_ratio=self.peak_joint_velocity_ratio,
                 peak_joint_acceleration_ratio=self.peak_joint_acceleration_ratio,
                 peak_joint_jerk_ratio=self.peak_joint_jerk_ratio, peak_feed_ratio=self.peak_feed_ratio,
                 planning_time_s=self.planning_time_s, jerk_rounds=self.rounds)
        return d


# ================================================================================ path deviation
class ProgrammedPath:
    """Distance (mm) from machine-frame points to the programmed path with its corners sharp (no
    blends): the polyline through dense points of it, chords of at most 0.05 mm and, on arcs,
    within ``ARC_SAG_MM`` of the arc (a fixed angle step put 1.6 M points on a pcb outline's
    0.025 mm corner arcs), exact for lines.

    The nearest dense point bounds the distance from above; a chord that could be closer has its
    midpoint within that bound plus its half length, so a ball query over the midpoints finds
    every one, however often the program passes the same point (a nearest-neighbour search alone
    stopped at the copies of a clearance point every retract returns to, and measured blends
    there 0.015 mm off a path they lie on). The chords are grouped by length (factors of 4), each
    group queried with its own half length, so a line's 0.05 mm chords do not make the query
    sweep up every chord of a tiny arc nearby."""

    def __init__(self, motions, machine, program=None):
        from scipy.spatial import cKDTree
        tp0 = tpmod.build(motions, replace(machine, blend_tolerance_mm=1e-300), program=program)
        self.dense = tp0.sample_points(step_mm=0.05, arc_sag_mm=ARC_SAG_MM)
        # the x, y, z (on a table machine the part frame's): the filter pulls a path inward only
        # where it curves at fixed angles (blends) or along an arc, and keeps the angles linear
        # in step with s
        self.dense = np.ascontiguousarray(self.dense[:, :3])
        self.tree = cKDTree(self.dense)
        self.a = self.dense[:-1]
        self.ab = np.diff(self.dense, axis=0)
        self.ab_len2 = np.maximum((self.ab * self.ab).sum(1), 1e-300)
        half = 0.5 * np.sqrt(self.ab_len2)
        group = np.floor(np.log(np.maximum(half.max(initial=0.0), 1e-300) / np.maximum(half, 1e-300))
                         / np.log(4.0)).clip(0, 5).astype(int) if len(half) else np.zeros(0, int)
        mid = self.a + 0.5 * self.ab
        self.groups = []
        for g in np.unique(group):
            idx = np.flatnonzero(group == g)
            self.groups.append((idx, float(half[idx].max()), cKDTree(mid[idx])))

    def upper_bound(self, points, follows=None):
        """A bound from above of ``distance`` that needs no ball query: the distance to the
        nearest dense point and to the two chords through it (``distance`` takes the minimum over
        a superset of these, computed the same way, so it never exceeds this). ``follows`` (a
        mask): the points that are the stream's next sample after the one before them; those
        are bounded by a local search along the chords from where that one's ended
        (``filter_kernels.followed_chord_bound``, compiled: a nearest-point query of every
        sample was a third of the check), the others by the query."""
        points = np.asarray(points, float).reshape(-1, 3)
        if not len(points) or len(self.dense) < 2:
            return np.zeros(len(points))
        if follows is not None and use_compiled("auto", len(points), PARTIAL_COMPILED_MIN, f"{__package__}.filter_kernels"):
            from . import filter_kernels    # numba loads on first use
            follows = np.asarray(follows, bool).copy()
            follows[0] = False
            start = np.zeros(len(points), np.int64)
            start[~follows] = self.tree.query(points[~follows], workers=QUERY_WORKERS)[1]
            return filter_kernels.followed_chord_bound(np.ascontiguousarray(points), start, follows, self.a, self.ab,
                                                       self.ab_len2, FOLLOW_REACH, np.empty(len(points)))
        ub, k = self.tree.query(points, workers=QUERY_WORKERS)
        for c in (k - 1, k):                 # chord c joins dense points c and c + 1
            valid = (c >= 0) & (c < len(self.a))
            ub = np.where(valid, np.minimum(ub, self.chord_distances(points, np.clip(c, 0, len(self.a) - 1))), ub)
        return ub

    def chord_distances(self, points, chord):
        """|points - chord| (points (..., 3) against chord indices (...)): the one formula of
        every distance here (``filter_kernels._chord_distance`` its compiled twin), so a
        minimum taken over any set of chords is the same bits wherever it is taken."""
        a, ab = self.a[chord], self.ab[chord]
        t = np.clip(((points - a) * ab).sum(-1) / self.ab_len2[chord], 0.0, 1.0)
        return np.linalg.norm(points - (a + t[..., None] * ab), axis=-1)

    def deviation_ratios(self, points, allowed, watch, batch=1 << 12, follows=None):
        """distance / allowed, exact where it may pass ``watch`` and for the largest of all;
        elsewhere the upper bound (``follows``: ``upper_bound``'s), which passes neither (both
        come out as from ``distance`` everywhere: a stream's samples mostly lie far inside the
        tolerance, and the ball query of every one took 2/3 of a raster's check)."""
        ratio = self.upper_bound(points, follows) / allowed
        exact = ratio > watch
        if exact.any():
            ratio[exact] = self.distance(points[exact]) / allowed[exact]
        best = float(ratio[exact].max()) if exact.any() else -np.inf
        while True:           # the largest: the bounds above the largest exact ratio so far, in turn
            cand = np.flatnonzero(~exact & (ratio > best))
            if not len(cand):
                return ratio
            top = cand[np.argsort(-ratio[cand], kind="stable")[:batch]]
            ratio[top] = self.distance(points[top]) / allowed[top]
            exact[top] = True
            best = max(best, float(ratio[top].max()))

    def distance(self, points, chunk=1 << 14):
        points = np.asarray(points, float).reshape(-1, 3)
        if not len(points) or len(self.dense) < 2:
            return np.zeros(len(points))
        out = np.empty(len(points))
        for lo in range(0, len(points), chunk):
            P = points[lo:lo + chunk]
            best = self.tree.query(P, workers=QUERY_WORKERS)[0]
            for idx, half, tree in self.groups:
                near = tree.query_ball_point(P, best + half + 1e-12, workers=QUERY_WORKERS)
                counts = np.fromiter(map(len, near), np.int64, len(near))
                chord = idx[np.fromiter(chain.from_iterable(near), np.int64, int(counts.sum()))]
                row = np.repeat(np.arange(len(P)), counts)
                np.minimum.at(best, row, self.chord_distances(P[row], chord))
            out[lo:lo + chunk] = best
        return out


# ================================================================================ the check
def check_stream(p: JerkLimitedPlan, rate_hz: float, programmed: ProgrammedPath | None = None,
                 chunk=CHECK_CHUNK, progress=None, workers=None) -> dict:
    """The stream as a drive sees it, sampled at ``rate_hz``: per joint the peak first, second and
    third differences over the machine's limits, the tool speed over the programmed feed of the
    segment at the window's centre, and (with ``programmed``) the distance to the programmed path
    over the tolerance where the window averages more than one straight segment (elsewhere it
    averages collinear points and stays on the line). ``over`` lists where a limit is passed: the
    raw arc-length range the window averaged, the raw path speed there, the ratio, which limit
    (1 velocity, 2 acceleration, 3 jerk, 4 feed, 5 path deviation) and, for the feed, F (mm/s).
    ``progress(done, total)``: after each chunk of samples. ``workers``: processes the chunks are
    checked in (forked; default: one per core from ``PARALLEL_CHECK_CHUNKS`` chunks on, else
    here), the results the same as here: they are merged in the stream's order."""
    m = p.machine
    lims = [m.joint_velocity_limits, m.joint_acceleration_limits, m.joint_jerk_limits]
    n = int(np.ceil(p.cycle_time_s * rate_hz - 1e-9)) + 1
    tp = p.toolpath
    tol = np.where(np.isfinite(tp.blend_tolerance_mm) & (tp.blend_tolerance_mm > 0),
                   tp.blend_tolerance_mm, m.blend_tolerance_mm).astype(float)
    lo_m, cum = moving_ranges(p, rate_hz, n)
    n_moving = int(cum[-1]) if len(cum) else 0
    # a position is a difference of prefix integrals over T: its rounding grows with the
    # integrals (the cycle time), ~1e-9 mm after 760 s, and shows in a slow feed's speed
    pos_noise = 8.0 * np.finfo(float).eps * float(np.abs(p.Ck).max(initial=0.0)) / max(float(p.T.min(initial=1.0)), 1e-9)
    speed_noise = 2.0 * pos_noise * rate_hz
    n_chunks = -(-n_moving // chunk)
    # the samples through the stream's kernels (the same bits), loaded before any fork
    compiled = use_compiled("auto", n_moving, PARTIAL_COMPILED_MIN, f"{__package__}.stream_kernels")
    if compiled:
        _load_check_kernels(p)
    ctx = dict(p=p, rate_hz=rate_hz, programmed=programmed, lims=lims, tol=tol, lo_m=lo_m, cum=cum,
               n_moving=n_moving, chunk=chunk, speed_noise=speed_noise, compiled=compiled)
    peak = np.zeros((3, m.kinematics.n_joints))
    over = []
    feed_ratio = dev_ratio = 0.0
    if workers is None:
        workers = _pool_size(n_chunks >= PARALLEL_CHECK_CHUNKS)
    chunks = range(0, n_moving, chunk)
    for i, (c_peak, c_over, c_feed, c_dev) in enumerate(_ordered_map(_check_chunk, ctx, chunks, workers)):
        if progress is not None:
            progress(i, n_chunks)
        peak = np.maximum(peak, c_peak)
        over.extend(c_over)
        feed_ratio, dev_ratio = max(feed_ratio, c_feed), max(dev_ratio, c_dev)
        if sum(map(len, over)) > MAX_OVER_ROWS:
            over = [_compact_over(np.concatenate(over))]
    if progress is not None:
        progress(n_chunks, n_chunks)
    return dict(velocity=peak[0], acceleration=peak[1], jerk=peak[2], feed_ratio=feed_ratio,
                deviation_ratio=dev_ratio, over=np.concatenate(over) if over else np.zeros((0, 6)))


def _load_check_kernels(p: JerkLimitedPlan) -> None:
    """``_check_chunk``'s kernels called once on one sample: their machine code loaded here, not
    in every forked worker of every round."""
    from . import stream_kernels
    t = np.zeros(1)
    P, _, _, r, centre = p.tip_state(t, derivatives=False, compiled=True)
    rho = p.machine.kinematics.compiled_ik(P)
    if len(p.T):
        p.window_arc_lengths(t, r, centre)
    stream_kernels.difference_ratios(np.vstack([rho, rho]), np.arange(2), 1, 1.0, np.ones(rho.shape[1]), 0,
                                     np.zeros(rho.shape[1]), np.empty(1))


def _check_chunk(ctx, c0):
    """``check_stream`` on the moving samples c0 .. c0 + chunk - 1 (and the three before, which
    its differences need): (peak ratios (3, joints), limit passes, feed ratio, deviation ratio)."""
    p, rate_hz, programmed, lims, tol = ctx["p"], ctx["rate_hz"], ctx["programmed"], ctx["lims"], ctx["tol"]
    lo_m, cum, n_moving, chunk = ctx["lo_m"], ctx["cum"], ctx["n_moving"], ctx["chunk"]
    speed_noise = ctx["speed_noise"]
    m, tp, R = p.machine, p.toolpath, len(p.T)
    peak = np.zeros((3, m.kinematics.n_joints))
    over = []
    feed_ratio = dev_ratio = 0.0
    k = _moving_slice(lo_m, cum, max(0, c0 - 3), min(n_moving, c0 + chunk))
    t = np.minimum(k / rate_hz, p.cycle_time_s)
    P, _, _, r, centre = p.tip_state(t, derivatives=False, compiled=ctx["compiled"])
    rho = m.kinematics.compiled_ik(P) if ctx["compiled"] else m.ik(P)
    rc = np.maximum(r, 0)
    seg = None
    if R and ctx["compiled"]:
        s_lo, s_hi, seg = p.window_arc_lengths(t, r, centre)
    elif R:
        tau = t - p.out_t0[rc]
        s_hi = np.where(r >= 0, p._raw_s(rc, tau), 0.0)
        s_lo = np.where(r >= 0, p._raw_s(rc, tau - p.T[rc]), 0.0)
        c_s = p.raw.path_state(np.clip(centre, 0, p.raw.cycle_time_s))[0]
        s_hi, s_lo = np.where(r >= 0, s_hi, c_s), np.where(r >= 0, s_lo, c_s)
    else:
        s_lo = s_hi = p.raw.path_state(np.clip(centre, 0, p.raw.cycle_time_s))[0]
    def spd(i):
        """The raw path speed a window at rows i averaged (its centre and both ends): only where
        a limit is passed (the rows ``over`` lists), a small share of the samples."""
        c, T = centre[i], (p.T[rc[i]] if R else 0.0)
        return np.maximum.reduce([p.raw.path_state(np.clip(c + o * 0.5 * T, 0, p.raw.cycle_time_s))[1]
                                  for o in (-1.0, 0.0, 1.0)])
    skip = c0 - max(0, c0 - 3)           # rows already seen in the previous chunk
    for order in (1, 2, 3):
        if len(rho) <= order:
            continue
        share = JERK_TARGET if order == 3 else 1.0
        first = max(0, skip - order)
        if ctx["compiled"]:
            from . import stream_kernels
            worst = np.empty(len(rho) - order - first)
            stream_kernels.difference_ratios(rho, k, order, rate_hz ** order, np.asarray(lims[order - 1], float),
                                             first, peak[order - 1], worst)
        else:
            d = np.abs(np.diff(rho, order, axis=0)) * rate_hz ** order / lims[order - 1]
            d[k[order:] - k[:-order] != order] = 0.0        # across a rest left out: no difference
            d = d[first:]
            peak[order - 1] = np.maximum(peak[order - 1], d.max(axis=0))
            worst = d.max(axis=1)
        end = np.arange(order, len(rho))[first:]
        bad = np.flatnonzero(worst > share * (1.0 + LIMIT_NOISE))
        if len(bad):
            e = end[bad]
            over.append(np.column_stack([s_lo[e - order], s_hi[e], np.maximum(spd(e), spd(e - order)),
                                         worst[bad] / share, np.full(len(bad), order),
                                         np.full(len(bad), np.nan)]))
    if seg is None:
        seg = p.segment_at(t)
    feed = tp.feed_mm_s[seg]
    speed = (np.linalg.norm(np.diff(P, axis=0), axis=1) if tp.a0 is None
             else tp.feed_speed(np.diff(P, axis=0), seg[1:])) * rate_hz
    f = np.minimum(feed[1:], feed[:-1])
    fm = np.isfinite(f) & ~tp.rapid[seg[1:]] & ~tp.rapid[seg[:-1]] & (np.diff(k) == 1)
    fm[:max(0, skip - 1)] = False
    if fm.any():
        ratio = np.where(fm, speed / np.where(fm, f, 1.0), 0.0)
        feed_ratio = max(feed_ratio, float(ratio.max()))
        bad = np.flatnonzero(fm & (speed > f * (1.0 + FEED_NOISE) + speed_noise))
        if len(bad):
            over.append(np.column_stack([s_lo[bad], s_hi[bad + 1], np.maximum(spd(bad), spd(bad + 1)),
                                         ratio[bad], np.full(len(bad), 4), f[bad]]))
    if programmed is not None and R:
        a_seg, b_seg = tp.segment_at(s_lo), tp.segment_at(s_hi)
        b_seg = np.where((b_seg > a_seg) & (s_hi <= tp.s0[b_seg] + 1e-12), b_seg - 1, b_seg)
        curved = (r >= 0) & ((a_seg != b_seg) | (tp.kind[a_seg] != tpmod.LINE))
        curved[:skip] = False
        ci = np.flatnonzero(curved)
        if len(ci):
            allowed = np.minimum(tol[a_seg[ci]], tol[b_seg[ci]]) + DEVIATION_SLACK_MM
            ratio = programmed.deviation_ratios(P[ci, :3], allowed, DEVIATION_WATCH,
                                                follows=np.r_[False, (np.diff(ci) == 1) & (np.diff(k[ci]) == 1)])
            dev_ratio = max(dev_ratio, float(ratio.max()))
            bad = ratio > DEVIATION_WATCH
            if bad.any():
                b = ci[bad]
                over.append(np.column_stack([s_lo[b], s_hi[b], spd(b), ratio[bad], np.full(len(b), 5),
                                             np.full(len(b), np.nan)]))
    return peak, over, feed_ratio, dev_ratio


def _compact_over(o: np.ndarray) -> np.ndarray:
    """``check_stream``'s limit passes, more than ``MAX_OVER_ROWS`` of them, merged per limit into
    ``MAX_OVER_ROWS // 8`` rows of neighbours in the stream (the widest range, the highest speed and
    ratio, the lowest F of each): at a servo rate too high for the jerk check every sample passes,
    and one row each (48 bytes) grew to gigabytes. The caps the rounds derive stay over the same
    ranges; the verdict is the check's, never these rows'."""
    out = []
    for kind in np.unique(o[:, 4]):
        rows = o[o[:, 4] == kind]
        at = np.linspace(0, len(rows), min(len(rows), MAX_OVER_ROWS // 8) + 1).astype(np.int64)[:-1]
        f = rows[:, 5]
        out.append(np.column_stack([np.minimum.reduceat(rows[:, 0], at), np.maximum.reduceat(rows[:, 1], at),
                                    np.maximum.reduceat(rows[:, 2], at), np.maximum.reduceat(rows[:, 3], at),
                                    np.full(len(at), kind), np.fmin.reduceat(f, at)]))
    return np.concatenate(out)


def moving_samples(p: JerkLimitedPlan, rate_hz: float, n: int) -> np.ndarray:
    """Sample indices of the stream where it moves: each run's and three samples either side
    (what its first to third differences see). Between runs the stream holds still (a stop,
    a dwell), so a 10,000-hour dwell costs nothing to check."""
    lo_m, cum = moving_ranges(p, rate_hz, n)
    return _moving_slice(lo_m, cum, 0, int(cum[-1]) if len(cum) else 0)


def moving_ranges(p: JerkLimitedPlan, rate_hz: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``moving_samples`` as ranges: their first sample indices and the cumulative count of
    samples at each one's end (``_moving_slice`` takes any stretch of them), so that checking a
    stream never holds an array of all its samples (8 bytes each: 1.4 GB at the stream bound)."""
    if not len(p.T):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    lo = np.maximum(np.floor(p.out_t0 * rate_hz).astype(np.int64) - 3, 0)
    hi = np.minimum(np.ceil(p.out_t1 * rate_hz).astype(np.int64) + 3, n - 1)
    # inclusive index ranges: adjacent ones merge too (end + 1 as the exclusive end)
    lo_m, end_m, _ = _merge_ranges(lo, hi + 1, np.zeros(len(lo)))
    lo_m = np.asarray(lo_m).astype(np.int64)
    return lo_m, np.cumsum(np.asarray(end_m).astype(np.int64) - lo_m)


def _moving_slice(lo_m: np.ndarray, cum: np.ndarray, a: int, b: int) -> np.ndarray:
    """Moving samples a .. b - 1 (in order) of the ranges ``moving_ranges`` gives."""
    i = np.arange(a, b, dtype=np.int64)
    r = np.searchsorted(cum, i, side="right")
    return lo_m[r] + i - np.r_[0, cum][r]


def width_bound_s(machine) -> float:
    """An upper bound of the filter's width T of a run (s): 2 A / j (``_initial_widths``) at
    TOPP-RA's peak joint acceleration A, at most the limit (5 % allowed for TOPP-RA's own
    overshoot), widened by every round that may widen it (``_rounds``). The filter adds that much
    to each stop-to-stop run: with a tiny jerk limit, not the motion, it is the stream."""
    a = np.asarray(machine.joint_acceleration_limits, float)
    j = np.asarray(machine.joint_jerk_limits, float)
    return float(np.max(2.0 * 1.05 * a / j)) / JERK_TARGET * (SMALL_EXCESS * 1.002) ** MAX_ROUNDS


def _initial_widths(raw, machine, rate_hz, runs, swing=True, jerk_scale=1.0, compiled="auto", workers=None):
    """T per run: the narrowest window over which TOPP-RA's joint acceleration in the run changes
    by at most j T (the filtered jerk is (a(t) - a(t - T)) / T), between A / j and 2 A / j at the
    run's peak joint acceleration A. A run whose acceleration swings from +A to -A at once (a
    short move, a reversal at a corner) needs 2 A / j; one that cruises between speeding up and
    slowing down needs only A / j, the jerk-limited optimum's own ramp (a long rapid then takes
    D / V + V / A + A / j, the closed-form S-curve). ``swing=False``: 2 A / j always (the filter
    as first shipped, kept for the bench). ``jerk_scale``: the jerk limits derated by the rounds.

    The acceleration is sampled from the run's start to its end, taken from inside it (at its
    end time itself the profile is already in the next run: a turning move's start at its table
    axis' limit widened the fixed-angle run before it 16-fold), held at zero outside; the runs
    a batch at a time, every width search vectorised over them. A run of more samples than
    ``SWING_KEEP_ROWS`` keeps 2 A / j (a negligible share of it). ``compiled``: True, the width search's
    inner loop compiled (``filter_kernels``); False, in numpy (the reference; the same widths);
    "auto", compiled on ``COMPILED_MIN_SAMPLES`` or more (or once loaded). ``workers``: processes
    the batches of runs are searched in (forked; default one per core from
    ``PARALLEL_WIDTH_SAMPLES`` samples on), the widths the same as here."""
    j = np.asarray(machine.joint_jerk_limits, float) * jerk_scale
    t0_all, t1_all = (np.asarray(x, float) for x in runs)
    R, nj = len(t0_all), len(j)
    out = np.zeros(R)
    if not R:
        return out
    dur = t1_all - t0_all
    step_all = np.maximum(SWING_FINE_PERIODS, np.minimum(SWING_STEP_PERIODS, dur * rate_hz / SWING_FINE_ROWS)) / rate_hz
    # np.arange(start, stop, step)'s count and points exactly (start + i x (start + step - start))
    count_all = np.maximum(0, np.ceil((t1_all + step_all - t0_all) / step_all)).astype(np.int64)
    ctx = dict(raw=raw, j=j, t0=t0_all, delta=(t0_all + step_all) - t0_all, end=np.nextafter(t1_all, -np.inf),
               step=step_all, count=count_all, swing=swing, compiled=compiled)
    if workers is None:
        workers = _pool_size(int(count_all.sum()) >= PARALLEL_WIDTH_SAMPLES)
    if workers > 1 and use_compiled(compiled, int(count_all.sum()), COMPILED_MIN_SAMPLES, f"{__package__}.filter_kernels"):
        # the kernels loaded here, not once in every forked worker (numba's load, each round)
        _raw_joint_acceleration(raw, t0_all[:1], True)
    # long runs: their peak a block at a time, the width 2 A / j
    long_runs = np.flatnonzero(count_all > SWING_KEEP_ROWS).tolist()
    blocks = [(r, lo, min(SWING_BLOCK, int(count_all[r]) - lo)) for r in long_runs
              for lo in range(0, int(count_all[r]), SWING_BLOCK)]
    peaks = {r: np.zeros(nj) for r in long_runs}
    for (r, _, _), block_peak in zip(blocks, _ordered_map(_block_peak, ctx, blocks, workers)):
        peaks[r] = np.maximum(peaks[r], block_peak)
    for r in long_runs:
        out[r] = float(np.max(2.0 * peaks[r])) / JERK_TARGET + 1e-9
    short = np.flatnonzero((count_all <= SWING_KEEP_ROWS) & (count_all > 0))
    # batches of runs of at most SWING_BATCH_ROWS samples (a run alone may be more)
    csum = np.cumsum(count_all[short])
    batch = (csum - count_all[short]) // SWING_BATCH_ROWS
    groups = [short[batch == b] for b in np.unique(batch).tolist()]
    for r_idx, widths in zip(groups, _ordered_map(_batch_widths, ctx, groups, workers)):
        out[r_idx] = widths
    return out


def _run_accelerations(ctx, r_idx, counts):
    """Joint acceleration over j at the samples of runs r_idx, concatenated (chunked)."""
    raw, j = ctx["raw"], ctx["j"]
    total = int(np.sum(counts))
    a = np.empty((total, len(j)))
    compiled = use_compiled(ctx["compiled"], total, COMPILED_MIN_SAMPLES, f"{__package__}.filter_kernels")
    first = np.cumsum(counts) - counts
    if compiled and raw.toolpath.a0 is None:
        # the samples' times made a block at a time (filter_kernels.run_sample_times)
        from . import filter_kernels    # numba loads on first use
        t0, delta, end = (np.ascontiguousarray(ctx[k][r_idx], dtype=float) for k in ("t0", "delta", "end"))
        for lo in range(0, total, SWING_BLOCK):
            t = filter_kernels.run_sample_times(t0, delta, end, first, lo, np.empty(min(SWING_BLOCK, total - lo)))
            a[lo:lo + len(t)] = _raw_joint_acceleration(raw, t, True) / j
        return a
    rr = np.repeat(r_idx, counts)
    k = np.arange(len(rr)) - np.repeat(first, counts)
    t = np.minimum(ctx["t0"][rr] + k * ctx["delta"][rr], ctx["end"][rr])
    for lo in range(0, len(t), SWING_BLOCK):
        a[lo:lo + SWING_BLOCK] = _raw_joint_acceleration(raw, t[lo:lo + SWING_BLOCK], compiled) / j
    return a


def _raw_joint_acceleration(raw, t, compiled: bool):
    """TOPP-RA's joint acceleration at times t (``raw.joint_acceleration``): with ``compiled``,
    on a 3-coordinate path, its path state from ``filter_kernels.path_state`` and the tool
    path's and the kinematics' compiled evaluations (the same bits)."""
    tp = raw.toolpath
    if not compiled or tp.a0 is not None:
        return raw.joint_acceleration(t)
    from . import filter_kernels    # numba loads on first use
    t = np.ascontiguousarray(np.asarray(t, float).ravel())
    n = len(t)
    s, seg, sd, u = np.empty(n), np.empty(n, np.int64), np.empty(n), np.empty(n)
    filter_kernels.path_state(t, raw.knot_t, raw.knot_s, raw.knot_sd, raw.interval_sdd, raw.interval_segment,
                              s, seg, sd, u)
    return raw.machine.kinematics.joint_acceleration(*tp.evaluate(s, seg, compiled=True), sd, u, compiled=True)


def _block_peak(ctx, block):
    """Peak |joint acceleration| / j per joint over samples lo .. lo + n - 1 of run r."""
    r, lo, n = block
    t = np.minimum(ctx["t0"][r] + np.arange(lo, lo + n) * ctx["delta"][r], ctx["end"][r])
    compiled = use_compiled(ctx["compiled"], n, COMPILED_MIN_SAMPLES, f"{__package__}.filter_kernels")
    return np.abs(_raw_joint_acceleration(ctx["raw"], t, compiled) / ctx["j"]).max(axis=0)


def _batch_widths(ctx, r_idx):
    """``_initial_widths`` of the runs r_idx (a batch)."""
    nj = len(ctx["j"])
    compiled = ctx["compiled"]
    n_r = ctx["count"][r_idx]
    step = ctx["step"][r_idx]
    a = _run_accelerations(ctx, r_idx, n_r)
    first = np.cumsum(n_r) - n_r
    peak = np.maximum.reduceat(np.abs(a), first, axis=0)               # (B, nj)
    T0 = np.max(2.0 * peak, axis=1) / JERK_TARGET + 1e-9
    if not ctx["swing"]:
        return T0
    # each run's samples between zeros as wide as its widest window: [0]*m, a, [0]*m
    m_max = np.ceil(T0 / step).astype(np.int64) + 1
    seg = n_r + 2 * m_max
    base = np.cumsum(seg) - seg
    ext = np.zeros((int(seg.sum()), nj))
    # the positions a window may end at: the run's samples and the zeros after them
    n_pos = n_r + m_max
    use_kernel = use_compiled(compiled, int(n_pos.sum()), COMPILED_MIN_SAMPLES, f"{__package__}.filter_kernels")
    if use_kernel:
        from . import filter_kernels    # numba loads on first use
        filter_kernels.place_runs(a, first, n_r, base + m_max, ext)
    else:
        rr = np.repeat(np.arange(len(r_idx)), n_r)
        k = np.arange(len(rr)) - np.repeat(first, n_r)
        ext[base[rr] + m_max[rr] + k] = a
        pr = np.repeat(np.arange(len(r_idx)), n_pos)
        pk = np.arange(len(pr)) - np.repeat(np.cumsum(n_pos) - n_pos, n_pos)
        pos = base[pr] + m_max[pr] + pk

    def change(T, sel):
        """Largest change (over j) of the acceleration across T in the runs sel (a mask):
        m - 1 and m samples bracket it; 0 for the others."""
        m = np.minimum(np.ceil(T / step).astype(np.int64) + 1, m_max)
        if use_kernel:
            from . import filter_kernels    # numba loads on first use
            w = filter_kernels.acceleration_change(ext, base + m_max, n_pos, m, sel, np.zeros(len(r_idx)))
        else:
            w = _acceleration_change(ext, pos, pr, m, sel)
        return w / JERK_TARGET

    # the narrow windows first, up from A / j: the change across a window inside a cruise
    # is A and a little more where the joints accelerate while the tool cruises (a line's
    # joint path curves); past the cruise it jumps to 2 A, so the widths that hold are two
    # ranges, and a bisection over both would miss the first
    T = 0.5 * T0
    found = np.zeros(len(r_idx), bool)
    going = np.ones(len(r_idx), bool)
    for _ in range(SWING_STEPS_UP):
        w = change(T, going)
        ok = going & (w <= T * (1.0 + 1e-12))
        found |= ok
        going &= ~ok
        T = np.where(going, np.minimum(w * (1.0 + 1e-6), T0), T)
        going &= T < T0
        if not going.any():
            break
    # the others down from 2 A / j: T <- the change across T, as long as it holds and
    # narrows (the change grows with T, so each step holds if the one before did)
    best = np.where(found, T, T0)
    T = np.where(found, T, T0)
    todo = ~found
    for _ in range(SWING_STEPS_DOWN):
        if not todo.any():
            break
        w = change(T, todo)
        holds = todo & (w <= T * (1.0 + 1e-12))
        best = np.where(holds, T, best)
        nxt = w * (1.0 + 1e-9)
        todo = holds & (nxt < T * (1.0 - SWING_NARROWER))
        T = np.where(todo, nxt, T)
    return best


_IN_WORKER = False      # set in a forked worker: the cores are its pool's, it starts no pool of its own


def _one_query_thread():
    """A forked worker's KD-tree queries in one thread, and its checks and width searches here:
    the cores are the pool's (and a pool's worker may start no processes)."""
    global QUERY_WORKERS, _IN_WORKER
    QUERY_WORKERS = 1
    _IN_WORKER = True


def _pool_size(divides: bool) -> int:
    """Processes for work that divides: one per core, or 1 here (``divides`` False, or in a
    worker already)."""
    return cores() if divides and not _IN_WORKER else 1


def _ordered_map(fn, ctx, items, workers, here_first=False):
    return forked_map(fn, ctx, items, workers, initializer=_one_query_thread, here_first=here_first)


def _batch(fn, ctx, items, divides, progress, stage, first_here=False):
    """fn(ctx, item) for the items, in order: here, each with its own bars (``ctx["progress"]``
    set to ``progress``), or, where the work ``divides``, in forked workers on every core with
    one bar ``stage`` for the batch (0 .. len(items)). ``first_here``: the first item planned
    here while the forked workers plan the others (the cores have three items for two)."""
    items = list(items)
    workers = _pool_size(divides and len(items) > 1)
    ctx["progress"] = progress if workers == 1 else None
    bar = progress if workers > 1 and progress is not None else (lambda *_: None)
    bar(stage, 0, len(items))
    results = _ordered_map(fn, ctx, items, workers, here_first=first_here and len(items) >= 3)
    for k, result in enumerate(results):
        bar(stage, k + 1, len(items))
        yield result


def _acceleration_change(ext, pos, pr, m, sel):
    """``filter_kernels.acceleration_change`` in numpy (the reference): ``pos`` the positions of
    every run (``pr`` their runs), m the samples across the window per run."""
    at = sel[pr]
    p_, r_ = pos[at], pr[at]
    w = np.zeros(len(sel))
    if not len(p_):
        return w
    starts = np.flatnonzero(np.r_[True, r_[1:] != r_[:-1]])
    for back in (m - 1, m):
        d = np.abs(ext[p_] - ext[p_ - back[r_]]).max(axis=1)
        w[r_[starts]] = np.maximum(w[r_[starts]], np.maximum.reduceat(d, starts))
    return w


def s_curve_peaks(D, V, A, J):
    """Peak speeds and accelerations (arrays) of the time-optimal rest-to-rest moves over D (mm,
    > 0) at speed limits V (> 0) and acceleration and jerk limits A, J (the 7-phase S-curve,
    closed form): at both, the cruise lasts at least A / j; at A alone (too short to reach V)
    the speed peaks where v^2 / A + v A / J = D; at neither (jerk alone, 4 phases of tau)
    D = 2 J tau^3."""
    D, V = np.broadcast_arrays(np.asarray(D, float), np.asarray(V, float))
    A = np.minimum(A, np.sqrt(V * J))
    vp, ap = V.copy(), A.copy()
    short = D < V * (V / A + A / J)
    vp_a = 0.5 * A * (np.sqrt((A / J) ** 2 + 4.0 * D / A) - A / J)
    tau = np.cbrt(0.5 * D / J)
    jerk_only = short & (vp_a < A * A / J)
    vp[short] = vp_a[short]
    vp[jerk_only] = J * tau[jerk_only] ** 2
    ap[jerk_only] = J * tau[jerk_only]
    return vp, ap


def _stretches(tp):
    """First and last segment of each stop-to-stop stretch of the tool path."""
    stop = tp.stop_after.copy()
    stop[-1] = True
    last = np.flatnonzero(stop)
    return np.concatenate([[0], last[:-1] + 1]), last


def _straight_run_limits(tp, machine, jerk_scale=1.0, compiled="auto"):
    """Speed caps, acceleration shares (two (s_lo, s_hi, value) lists) and gridpoints that shape
    TOPP-RA's profile of each straight stop-to-stop stretch (one line, or collinear ones; no
    angles) into the one a box of width T turns into a time-optimal jerk-limited move: a
    trapezoid whose cruise lasts at least the window T its joints' acceleration swing needs
    (from a joint's peak to its value on the cruise, where a line's joint path curves), so that
    T is about A' / j instead of the 2 A / j a triangle needs. Per stretch the share k of the
    acceleration and the cruise speed v are chosen for the shortest time: for each k on a grid,
    v bisected to the fastest cruise that still lasts T, the ramps integrated along the line at
    its own limit k A(s) (A(s) the joints' over |d rho / ds| there; exact on a Cartesian
    machine, where this is the closed-form S-curve). Gridpoints go where the ramps reach v (x =
    sdot^2 is linear between gridpoints: a knee inside an interval would smear it over the
    interval and shorten the cruise). What the model leaves out (d2 rho / ds2 on the ramps) is
    left to the stream's check."""
    z = np.zeros(0)
    none = ([z, z, z], [z, z, z], z)
    if tp.a0 is not None or not tp.n_segments:
        return none
    first, last = _stretches(tp)
    # the feed of each stretch: its segments' lowest
    feed = np.minimum.reduceat(np.asarray(tp.feed_mm_s, float), first)
    arcs = np.concatenate([[0], np.cumsum((tp.kind != tpmod.LINE) | tp.blend)])
    ok = arcs[last + 1] == arcs[first]
    # collinear: every segment's direction the first one's
    same = np.ones(tp.n_segments, bool)
    same[1:] = np.abs(tp.e1[1:] - tp.e1[:-1]).max(axis=1) <= 1e-9
    bends = np.concatenate([[0], np.cumsum(~same)])
    ok &= bends[last + 1] - bends[first + 1] == 0
    s_lo, s_hi = tp.s0[first], tp.s0[last + 1]
    ok &= s_hi > s_lo
    first, last, s_lo, s_hi, feed = first[ok], last[ok], s_lo[ok], s_hi[ok], feed[ok]
    R = len(first)
    if not R:
        return none
    D = s_hi - s_lo
    d = tp.e1[first]
    vj = np.asarray(machine.joint_velocity_limits, float)
    aj = np.asarray(machine.joint_acceleration_limits, float)
    jj = np.asarray(machine.joint_jerk_limits, float) * jerk_scale
    n = STRAIGHT_SAMPLES
    u = np.linspace(0.0, 1.0, n)
    P = tp.p0[first][:, None, :] + (u[None, :] * D[:, None])[:, :, None] * d[:, None, :]
    dirs = np.repeat(d, n, axis=0)
    _, r1, r2 = machine.joint_path(P.reshape(-1, 3), dirs, np.zeros_like(dirs))
    nj = len(vj)
    g = np.maximum(np.abs(r1).reshape(R, n, nj), 1e-12)
    g2 = np.abs(r2).reshape(R, n, nj)                                  # (R, n, nj)
    V = np.minimum((vj / g).min(axis=2).min(axis=1), feed)            # (R,)
    A_s = (aj / g).min(axis=2)                                         # (R, n) the line's, share 1

    # the share on a coarse grid, then on a fine one about the best
    coarse = np.broadcast_to(np.linspace(1.0 / STRAIGHT_SHARES, 1.0, STRAIGHT_SHARES), (R, STRAIGHT_SHARES))
    _, total, _, _ = _straight_search(D, A_s, V, g2, aj, jj, coarse, compiled)
    k0 = coarse[np.arange(R), np.argmin(total, axis=1)]
    ks = np.clip(k0[:, None] + np.linspace(-1.0, 1.0, STRAIGHT_SHARES)[None, :] / STRAIGHT_SHARES, 1e-3, 1.0)
    lo, total, s1, s2 = _straight_search(D, A_s, V, g2, aj, jj, ks, compiled)
    best = np.argmin(total, axis=1)
    r = np.arange(R)
    v, k, s1, s2 = lo[r, best], ks[r, best], s1[r, best], s2[r, best]
    use = np.isfinite(total[r, best])
    capped = use & (v < V * (1.0 - 1e-6))     # at V: TOPP-RA's own limit along the line, not its least
    shared = use & (k < 1.0)
    knees = np.concatenate([(s_lo + s1)[use], (s_lo + s2)[use]])
    return ([s_lo[capped], s_hi[capped], v[capped]], [s_lo[shared], s_hi[shared], k[shared]],
            np.sort(knees[np.isfinite(knees)]))


def _straight_search_numpy(D, A_s, V, g2, aj, jj, ks):
    """Per straight stretch r (length D[r], its line's acceleration A_s[r] at share 1 and
    |d2 rho / ds2| g2[r] at ``STRAIGHT_SAMPLES`` points, speed limit V[r]) and share ks[r, c]:
    the fastest cruise that lasts its window, and the time, s1, s2 of that profile
    (``_straight_run_limits``; ``filter_kernels.straight_search`` compiled, the same bits)."""
    R, n = A_s.shape
    K = ks.shape[1]
    ds = (D / (n - 1))[:, None, None]
    A = ks[:, :, None] * A_s[:, None, :]                               # (R, K, n)
    step = 2.0 * 0.5 * (A[..., 1:] + A[..., :-1]) * ds
    zero = np.zeros((R, K, 1))
    xf = np.concatenate([zero, np.cumsum(step, axis=2)], axis=2)
    xb = np.concatenate([np.cumsum(step[..., ::-1], axis=2)[..., ::-1], zero], axis=2)
    vf, vb = np.sqrt(xf), np.sqrt(xb)
    with np.errstate(divide="ignore", invalid="ignore"):
        dtf = np.where(vf[..., 1:] + vf[..., :-1] > 0, 2.0 * ds / (vf[..., 1:] + vf[..., :-1]), 0.0)
        dtb = np.where(vb[..., 1:] + vb[..., :-1] > 0, 2.0 * ds / (vb[..., 1:] + vb[..., :-1]), 0.0)
    tf = np.concatenate([zero, np.cumsum(dtf, axis=2)], axis=2)
    tb = np.concatenate([np.cumsum(dtb[..., ::-1], axis=2)[..., ::-1], zero], axis=2)
    rows, cols, h = np.arange(R)[:, None], np.arange(K)[None, :], ds[..., 0]

    def profile(v):
        x = v * v
        i = np.clip((xf < x[..., None]).sum(axis=2) - 1, 0, n - 2)       # xf[i] < x <= xf[i + 1]
        f0, f1 = xf[rows, cols, i], xf[rows, cols, i + 1]
        s1 = (i + np.clip((x - f0) / np.maximum(f1 - f0, 1e-300), 0, 1)) * h
        t_up = tf[rows, cols, i] + 2.0 * (s1 - i * h) / np.maximum(vf[rows, cols, i] + v, 1e-300)
        k = np.clip(n - 1 - (xb[..., ::-1] < x[..., None]).sum(axis=2) + 1, 1, n - 1)  # xb[k] < x <= xb[k-1]
        b0, b1 = xb[rows, cols, k], xb[rows, cols, k - 1]
        s2 = (k - np.clip((x - b0) / np.maximum(b1 - b0, 1e-300), 0, 1)) * h
        t_dn = tb[rows, cols, k] + 2.0 * (k * h - s2) / np.maximum(vb[rows, cols, k] + v, 1e-300)
        cruise = (s2 - s1) / np.maximum(v, 1e-300)
        # the joints' acceleration on the cruise, next to the knees (d2 rho / ds2 v^2 there)
        rr = np.broadcast_to(rows, i.shape)
        c = np.maximum.reduce([g2[rr, i], g2[rr, i + 1], g2[rr, k], g2[rr, k - 1]]) * x[..., None]
        window = ((ks[:, :, None] * aj + c) / jj).max(axis=2) / JERK_TARGET
        return t_up + cruise + t_dn + window, cruise, window, s1, s2

    lo = np.zeros((R, K))
    hi = np.broadcast_to(V[:, None], (R, K)).copy()
    for _ in range(STRAIGHT_BISECTIONS):
        mid = 0.5 * (lo + hi)
        _, cruise, window, s1, s2 = profile(mid)
        good = (s2 >= s1) & (cruise >= window * (1.0 + S_CURVE_CRUISE_MARGIN) + S_CURVE_CRUISE_MARGIN_S)
        lo, hi = np.where(good, mid, lo), np.where(good, hi, mid)
    total, _, _, s1, s2 = profile(lo)
    return lo, np.where(lo > 0, total, np.inf), s1, s2


def _straight_search(D, A_s, V, g2, aj, jj, ks, compiled="auto"):
    """``_straight_search_numpy``, compiled (``filter_kernels.straight_search``) when
    ``compiled`` (``compiled.use_compiled``) from ``STRAIGHT_COMPILED_MIN`` stretches: the
    relief's 5,000 straight stretches took 7 s a round in numpy."""
    R = len(D)
    if use_compiled(compiled, R, STRAIGHT_COMPILED_MIN, f"{__package__}.filter_kernels"):
        from . import filter_kernels    # numba loads on first use
        K = ks.shape[1]
        out = [np.empty((R, K)) for _ in range(4)]
        rows = [np.ascontiguousarray(x, float) for x in (D, A_s, V, g2, ks)]
        aj, jj = np.ascontiguousarray(aj, float), np.ascontiguousarray(jj, float)

        def block(_, r):
            # the stretches are independent: a block of them per thread (the kernel releases the GIL)
            D_, A_, V_, g2_, ks_ = (x[r[0]:r[1]] for x in rows)
            filter_kernels.straight_search(D_, A_, V_, g2_, aj, jj, ks_, STRAIGHT_BISECTIONS, JERK_TARGET,
                                           S_CURVE_CRUISE_MARGIN, S_CURVE_CRUISE_MARGIN_S,
                                           *(o[r[0]:r[1]] for o in out))
        workers = _pool_size(R >= PARALLEL_STRAIGHT_STRETCHES)
        step = -(-R // workers)
        for _ in threaded_map(block, None, [(a, min(R, a + step)) for a in range(0, R, step)], workers):
            pass
        return tuple(out)
    return _straight_search_numpy(D, A_s, V, g2, aj, jj, ks)


def _holds(raw_t0, raw_t1, T, rate_hz):
    """Extra rest (s) before each run, so that the stream at ``rate_hz`` holds every stop for at
    least two samples (zero first and second differences there, and the stop's exact point in
    the file) and each run starts on a sample: less than two periods per stop. None: no holds."""
    R = len(T)
    hold = np.zeros(R)
    if rate_hz is None or not R:
        return hold
    eps = 1e-9
    shift = 0.0                        # T and holds so far
    arrive = None                      # the previous run's end, held timeline
    for r in range(R):
        start = raw_t0[r] + shift      # the run's start without a hold of its own
        k = np.ceil(start * rate_hz - eps)
        if arrive is not None:
            k = max(k, np.ceil(arrive * rate_hz - eps) + 1.0)
        hold[r] = max(0.0, k / rate_hz - start)
        shift += hold[r] + T[r]
        arrive = raw_t1[r] + shift
    return hold


def _run_knots(raw):
    """First and one-past-last knot of each run: moving intervals between two rests (a stop, a
    dwell, or a sharp corner the profile passes at zero speed, which the filter must not round)."""
    moving = np.diff(raw.knot_s) > 0
    n = len(moving)
    rest = raw.knot_sd <= 0
    i = np.arange(n)
    first = moving & ((i == 0) | ~np.concatenate([[False], moving[:-1]]) | rest[:-1])
    last = moving & ((i == n - 1) | ~np.concatenate([moving[1:], [False]]) | rest[1:])
    return np.flatnonzero(first), np.flatnonzero(last) + 1


def run_times(raw):
    """Start and end times (s) of each stop-to-stop run of a TOPP-RA plan."""
    i0, i1 = _run_knots(raw)
    return raw.knot_t[i0], raw.knot_t[i1]


def _merge_ranges(lo, hi, v):
    """Overlapping (lo, hi) ranges merged, each keeping the lowest v of its parts."""
    o = np.argsort(lo)
    lo, hi, v = lo[o], hi[o], v[o]
    start = np.ones(len(lo), bool)
    start[1:] = lo[1:] > np.maximum.accumulate(hi)[:-1]
    g = np.cumsum(start) - 1
    n = int(g[-1]) + 1 if len(g) else 0
    out_hi = np.full(n, -np.inf)
    np.maximum.at(out_hi, g, hi)
    out_v = np.full(n, np.inf)
    np.minimum.at(out_v, g, v)
    return lo[start], out_hi, out_v


def _feed_join_caps(tp, machine):
    """Speed caps (s_lo, s_hi, v) at every join between two feeds (a rapid into a cut, a plunge
    into a faster cut) the path passes without stopping: the raw speed within F T of the join, on
    either side, at the lower F. A window of width T centred on the slower move then averages
    no faster sample, so the filtered tool keeps to its F there; without them the rounds chased
    excesses of a few tenths of a percent from join to join as the samples' phase moved."""
    feed = np.asarray(tp.feed_mm_s, float)
    k = np.flatnonzero(~tp.stop_after[:-1] & (feed[:-1] != feed[1:]))
    if not len(k):
        return [np.zeros(0), np.zeros(0), np.zeros(0)]
    low = np.minimum(feed[k], feed[k + 1])
    keep = np.isfinite(low)
    k, low = k[keep], low[keep]
    ex = machine.kinematics.extra_joint_limits      # a table's axes, in their own units
    t_max = 2.0 * max(float(np.max(machine.joint_acceleration_mm_s2)) / float(np.min(machine.jerk_limit_mm_s3)),
                      float(np.max(ex["acceleration"] / ex["jerk"], initial=0.0))) / JERK_TARGET
    join = tp.s0[k + 1]
    return [join - low * t_max, join + low * t_max, low.copy()]


def corner_acceleration_mm_s2(machine) -> float:
    """The joint acceleration that makes blended corners fastest under the filter: a corner's
    pull a_n T^2 / 24 with T = 2 A / j stays within the tolerance for a_n <= 6 tol j^2 / A^2, which
    is A itself at A = (6 tol j^2)^(1/3)."""
    j = float(np.min(machine.jerk_limit_mm_s3))
    return CORNER_FACTOR * (6.0 * machine.blend_tolerance_mm * j * j) ** (1.0 / 3.0)


def _round_progress(progress, label):
    """One bar per round for ``progress(stage, done, total)``: its TOPP-RA solve fills the first
    half, the stream check the second (about their shares of a round's time on bear.nc)."""
    if progress is None:
        return None, None
    def part(lo):
        return lambda done, total: progress(label, lo + (50 * done) // max(total, 1), 100)
    return part(0), part(50)


def _left(check_bar):
    """A round left before its check: its bar finished all the same."""
    if check_bar is not None:
        check_bar(1, 1)
    return None


@dataclass
class Learned:
    """What a route's rounds learned, carried into its next rounds so that they start where
    those left off: the speed caps (s_lo, s_hi, v arrays) they put on the raw speed (the feed
    joins' own caps left out) and the derates of TOPP-RA's velocity, acceleration and the jerk
    the window is chosen for."""
    caps: list = field(default_factory=lambda: [np.zeros(0), np.zeros(0), np.zeros(0)])
    v_scale: float = 1.0
    a_scale: float = 1.0
    t_scale: float = 1.0

    def outside(self, lo, hi) -> "Learned":
        """The caps whose range's centre is outside every range (lo, hi): those runs' shares
        change, and what was learned at the old ones would slow them for nothing."""
        keep = _range_of(0.5 * (self.caps[0] + self.caps[1]), lo, hi) < 0
        return Learned([c[keep] for c in self.caps], self.v_scale, self.a_scale, self.t_scale)


def _range_of(x, lo, hi, closed=True):
    """Which of the sorted, disjoint ranges [lo, hi] (``closed``, else [lo, hi)) each x lies in;
    -1 for none."""
    x, lo, hi = np.asarray(x, float), np.asarray(lo, float), np.asarray(hi, float)
    if not len(lo):
        return np.full(len(x), -1)
    k = np.searchsorted(lo, x, side="right") - 1
    end = hi[np.maximum(k, 0)]
    return np.where((k >= 0) & ((x <= end) if closed else (x < end)), k, -1)


def _rounds(motions, machine, program, tp, programmed, rate_hz, shares, progress, max_rounds, plan_kw,
            attempt=1, shaped=True, learned: Learned | None = None, beat=None, straight: dict | None = None):
    """TOPP-RA with the given acceleration shares, filtered and checked, redone until the stream
    holds (True) or the rounds run out (False). A joint limit passed by a little (the Jacobian
    changing across a window) derates that limit for TOPP-RA, or widens the window for jerk; a
    limit passed by more, the feed or the tolerance caps the raw speed over the window's range at
    the speed that would have met it (velocity, feed and a window spanning a sharp corner scale
    with the speed, acceleration and jerk about with its square). ``learned``: earlier rounds'
    caps and derates to start from. Returns the plan, whether it holds, the arc-length ranges of
    the runs still outside the tolerance and what these rounds learned (``Learned``, the caps
    the last check asked for included); None as soon as a round's stream takes ``beat`` (s) or
    longer: the rounds after it only slow it down. ``straight``: the straight stretches' shapes
    already found on ``tp``, by the limits' scales (a route's rounds and candidates mostly plan
    at the same ones)."""
    learned = Learned() if learned is None else learned
    straight = {} if straight is None else straight
    v_scale, a_scale, t_scale = learned.v_scale, learned.a_scale, learned.t_scale
    feed_caps = _feed_join_caps(tp, machine)
    n_feed = len(feed_caps[0])
    caps = [np.concatenate([f, c]) for f, c in zip(feed_caps, learned.caps)]

    def learnt():
        return Learned([c[n_feed:] for c in caps], v_scale, a_scale, t_scale)

    for rnd in range(1, max_rounds + 1):
        m_plan = machine.with_limits_scaled(v_scale, a_scale)
        solve_bar, check_bar = _round_progress(
            progress, f"jerk {rnd}" if attempt == 1 else f"jerk {attempt}.{rnd}")
        run_caps, run_shares, kw = caps, shares, plan_kw
        if shaped:
            # the straight stretches shaped for the limits TOPP-RA plans with this round
            key = (v_scale, a_scale, t_scale)
            if key not in straight:
                straight[key] = _straight_run_limits(tp, m_plan, 1.0 / t_scale)
            s_caps, s_shares, knees = straight[key]
            run_caps = [np.concatenate([c, x]) for c, x in zip(caps, s_caps)]
            run_shares = [np.concatenate([c, x]) for c, x in zip(shares, s_shares)]
            kw = dict(plan_kw, extra_gridpoints=knees)
        raw = planmod.plan(motions, m_plan, program=program, toolpath=tp, progress=solve_bar,
                           speed_caps=run_caps, acceleration_shares=run_shares, peaks=False, **kw)
        # the filter adds its window to every run
        if beat is not None and raw.cycle_time_s >= beat:
            return _left(check_bar)
        T = _initial_widths(raw, machine, rate_hz, run_times(raw), swing=shaped, jerk_scale=1.0 / t_scale)
        p = JerkLimitedPlan(raw, machine, T, rate_hz)
        if beat is not None and p.cycle_time_s >= beat:
            return _left(check_bar)
        chk = check_stream(p, rate_hz, programmed, progress=check_bar)
        p.check, p.rounds = chk, rnd
        o = chk["over"]
        if not len(o) or (chk["deviation_ratio"] <= 1.0 and not np.any(o[:, 4] < 5)):
            return p, True, None, learnt()
        kind, ratio = o[:, 4], o[:, 3]
        small = (ratio < SMALL_EXCESS) & (kind <= 3)
        for k in (1, 2, 3):
            sel = small & (kind == k)
            if sel.any():
                f = float(ratio[sel].max())
                if k == 1:
                    v_scale *= 0.999 / f
                elif k == 2:
                    a_scale *= 0.998 / f
                else:
                    t_scale *= f * 1.002
        # a window inside the tolerance keeps its speed: capping every watched one whenever some
        # other limit was passed slowed blended paths round by round, where the blend itself, not
        # the pull, puts the stream near the tolerance (bear.nc 251.6 -> 239.4 s at 1 kHz)
        ob = o[~small & ~((kind == 5) & (ratio <= 1.0))]
        if len(ob):
            power = np.where(ob[:, 4] == 2, 2.0, np.where(ob[:, 4] == 3, 2.0, 1.0))
            margin = np.where(ob[:, 4] == 5, 0.95 * DEVIATION_WATCH, CAP_MARGIN)
            v_cap = ob[:, 2] * np.minimum(1.0, margin / ob[:, 3]) ** (1.0 / power)
            if rnd >= FEED_AT_F_ROUND:
                # a feed still passed: the raw speed over the window's range at F itself, so its
                # average keeps to F (scaling the raw speed converges slowly where a window
                # reaches into a faster move: a plunge into a cut, a rapid into a feed)
                v_cap = np.where(ob[:, 4] == 4, np.minimum(v_cap, CAP_MARGIN * ob[:, 5]), v_cap)
            lo, hi, vc = _merge_ranges(ob[:, 0], ob[:, 1], np.maximum(v_cap, MIN_CAP_MM_S))
            caps = [np.concatenate([caps[0], lo]), np.concatenate([caps[1], hi]), np.concatenate([caps[2], vc])]
    # the runs still outside the tolerance
    o = p.check["over"]
    dev = o[(o[:, 4] == 5) & (o[:, 3] > 1.0)]
    i0, i1 = _run_knots(p.raw)
    r_lo, r_hi = p.raw.knot_s[i0], p.raw.knot_s[i1]
    bad = np.zeros(len(i0), bool)
    if len(dev):
        r = np.clip(np.searchsorted(r_lo, 0.5 * (dev[:, 0] + dev[:, 1]), side="right") - 1, 0, len(i0) - 1)
        bad[r] = True
    return p, False, (r_lo[bad], r_hi[bad]), learnt()


def _candidate_rounds(ctx, n):
    """Candidate ``n``'s rounds (``_corner_shares``): its shares, its plan, whether that holds, what
    its rounds learned and the straight stretches' shapes as they found them."""
    lo, hi, base = ctx["shares"]
    cand = np.minimum(1.0, base * CORNER_CANDIDATES[n])
    label, straight = ctx["label"], ctx["straight"]
    p, ok, _, lrn = _rounds(*ctx["args"], [lo, hi, cand], ctx["progress"], CANDIDATE_ROUNDS, ctx["plan_kw"],
                            attempt=f"share {n + 1}" if label is None else f"{label} share {n + 1}",
                            straight=straight)
    return cand, p, ok, lrn, straight


def _corner_shares(motions, machine, program, tp, programmed, rate_hz, shares, progress, plan_kw, label=None,
                   straight=None, divides=False):
    """Per stop-to-stop stretch with arcs or blends, the acceleration share (of those
    ``CORNER_CANDIDATES`` times the corner share) whose stream is fastest there and holds every
    limit after ``CANDIDATE_ROUNDS`` rounds: a higher share speeds up the tangential motion and
    widens the window, which pulls blends further in, and which one wins depends on the
    stretch (long cuts at a steady feed, or tiny blended letters). Stretches are independent:
    each starts and ends at rest. A stretch no candidate holds keeps the corner share itself
    (the final rounds then plan it as the filter first shipped did). Returns the shares, the
    plan to ship when every stretch chose the same candidate and its plan held, and otherwise
    the fastest candidate plan that held as a whole (shipped if the final rounds come out
    slower), what the chosen candidates' rounds learned in their stretches (``Learned``: the
    final rounds start from it) and a lower bound of the cycle time the final rounds can reach
    (each stretch's time at its chosen candidate, or at the fastest where none held: the final
    rounds only add caps, and a lower share is slower). ``divides``: the candidates are planned on
    every core (a stream whose rounds run in one process), the same plans as one after another."""
    lo, hi, base = (np.asarray(x, float) for x in shares)
    straight = {} if straight is None else straight
    best_t = np.full(len(lo), np.inf)
    fastest_t = np.full(len(lo), np.inf)
    rest_t = np.inf
    best = base.copy()
    chose = np.full(len(lo), -1)
    held_plans, learned = {}, []
    ctx = dict(args=(motions, machine, program, tp, programmed, rate_hz), shares=(lo, hi, base), plan_kw=plan_kw,
               label=label, straight=straight)
    stage = "jerk shares" if label is None else f"jerk {label} shares"
    for n, (cand, p, ok, lrn, found) in enumerate(_batch(_candidate_rounds, ctx, range(len(CORNER_CANDIDATES)),
                                                         divides, progress, stage, first_here=True)):
        # a forked worker found its straight shapes in its own copy: the later rounds need not again
        straight.update(found)
        learned.append(lrn)
        if ok:
            held_plans[n] = (cand, p)
        # each stretch's time (its runs, windows included) and whether a limit is passed in it
        k = _range_of(p.raw.knot_s[p.run_i0], lo, hi, closed=False)
        inside = k >= 0
        t = np.zeros(len(lo))
        np.add.at(t, k[inside], (p.out_t1 - p.out_t0)[inside])
        fastest_t = np.minimum(fastest_t, t)
        rest_t = min(rest_t, p.cycle_time_s - float(t.sum()))
        o = p.check["over"]
        # deviations under the tolerance are only watched, a little over it the final rounds'
        # speed caps mend; a joint limit or the feed passed rules the candidate out
        o = o[(o[:, 4] < 5) | (o[:, 3] > CANDIDATE_DEVIATION)]
        held = np.ones(len(lo), bool)
        if len(o):
            ko = _range_of(0.5 * (o[:, 0] + o[:, 1]), lo, hi)
            held[ko[ko >= 0]] = False
        better = held & (t < best_t)
        best_t[better], best[better], chose[better] = t[better], cand[better], n
    bound = rest_t + float(np.where(np.isfinite(best_t), best_t, fastest_t).sum())
    # each chosen candidate's caps in the stretches that chose it; the first candidate's outside
    # every blended stretch (the straight ones are planned alike at each); the stretches none held
    # start afresh at their lower share
    parts = []
    for n, lrn in enumerate(learned):
        k = _range_of(0.5 * (lrn.caps[0] + lrn.caps[1]), lo, hi)
        keep = (k < 0) if n == 0 else np.zeros(len(k), bool)
        keep[k >= 0] = chose[k[k >= 0]] == n
        parts.append([c[keep] for c in lrn.caps])
    used = [learned[n] for n in np.unique(chose[chose >= 0]).tolist()] or [Learned()]
    carried = Learned([np.concatenate([q[i] for q in parts]) for i in range(3)],
                      min(q.v_scale for q in used), min(q.a_scale for q in used), max(q.t_scale for q in used))
    # every stretch chose one candidate whose plan held as a whole: that plan is the one; else
    # the fastest that held is kept against the final rounds (their speed caps may cost more
    # than a stretch's faster candidate won)
    for cand, p in held_plans.values():
        if np.array_equal(cand, best):
            return best, p, None, carried, bound
    fallback = min((p for _, p in held_plans.values()), key=lambda q: q.cycle_time_s, default=None)
    return best, None, fallback, carried, bound


def s_curve_times(D, V, A, J):
    """Durations (s) of the time-optimal rest-to-rest moves over D (mm, array) at speed limits V
    (array) and acceleration and jerk limits A, J: ``s_curve_peaks``' profiles; no move, no time."""
    D, V = np.asarray(D, float), np.asarray(V, float)
    moves = (D > 0) & (V > 0)
    D, V = np.where(moves, D, 1.0), np.where(moves, V, 1.0)   # (and no 0 / 0)
    vp, ap = s_curve_peaks(D, V, A, J)
    ramp = vp / ap + ap / J
    return np.where(moves, 2.0 * ramp + np.maximum(D - vp * ramp, 0.0) / vp, 0.0)


def _estimate_from_below(motions, machine, program, tp, plan_kw) -> float:
    """A quick estimate from below (s) of a jerk-limited stream's cycle time on tool path tp, so
    that a route which cannot win is not planned: per stop-to-stop run the longer of TOPP-RA's
    time (tp planned at the full limits) and the rest-to-rest S-curve over its length at
    TOPP-RA's peak speed in it (no profile is faster anywhere) and the loosest tool acceleration
    and jerk the joint limits give on the path (psi_1 sqrt(joints) times them; the Jacobian's own
    change left out, so an estimate, not a bound), plus TOPP-RA's time at rest. Against the
    routes' planned times (--machine cartesian, every F x 10): scorpion.nc 18.49 / 22.41 s,
    samples/pocket-helical.nc 4.49 / 5.22 s, samples/engrave.nc 1.54 / 1.67 s; bear.nc
    (Orthoglide) 224.6 / 290.8 s, where the stream to beat takes 214.4 s."""
    raw = planmod.plan(motions, machine, program=program, toolpath=tp, **plan_kw)
    i0, i1 = _run_knots(raw)
    t0, t1 = raw.knot_t[i0], raw.knot_t[i1]
    length = raw.knot_s[i1] - raw.knot_s[i0]
    peak = np.maximum.reduceat(raw.knot_sd, i0) if len(i0) else np.zeros(0)
    psi = float(np.max(machine.kinematics.velocity_factors(tp.sample_points(step_mm=1.0))[:, 0]))
    loosest = psi * math.sqrt(machine.kinematics.n_joints)
    moving = np.maximum(t1 - t0, s_curve_times(length, peak, loosest * float(np.max(machine.joint_acceleration_mm_s2)),
                                               loosest * float(np.max(machine.jerk_limit_mm_s3))))
    return float(np.sum(moving) + raw.cycle_time_s - np.sum(t1 - t0))


def _route(motions, machine, program, tp, programmed, rate_hz, progress, max_rounds, plan_kw, *,
           shaped, searched=True, label=None, beat=None, divides=False, estimated=False):
    """One route of ``plan`` on tool path ``tp``: the corner shares (searched per stretch when
    ``shaped`` and ``searched``), then rounds and attempts until the stream holds, each
    starting from what the ones before learned. Returns the plan, whether it holds, and the
    attempts taken; None as soon as it cannot come in under ``beat`` (s, the cycle time of a
    stream that already holds): the search's bound, or a round's stream, takes as long, or
    (``estimated``) before anything is planned, ``_estimate_from_below``.
    ``label``: its progress stages' prefix. ``divides``: its candidates on every core."""
    if estimated and beat is not None and _estimate_from_below(motions, machine, program, tp, plan_kw) >= beat:
        return None
    a_min = float(np.min(machine.joint_acceleration_mm_s2))
    corner_share = min(1.0, corner_acceleration_mm_s2(machine) / a_min)
    # stop-to-stop stretches of the tool path with an arc or a blend in them
    first, last = _stretches(tp)
    arcs = np.concatenate([[0], np.cumsum(tp.kind != tpmod.LINE)])
    curvy = arcs[last + 1] > arcs[first]
    shares = [tp.s0[first][curvy], tp.s0[last + 1][curvy], np.full(int(curvy.sum()), corner_share)]
    chosen = fallback = learned = None
    straight = {}       # the straight stretches' shapes on tp, by the limits' scales
    if shaped and curvy.any():
        if searched:
            shares[2], chosen, fallback, learned, bound = _corner_shares(
                motions, machine, program, tp, programmed, rate_hz, shares, progress, plan_kw, label, straight,
                divides)
            if beat is not None and bound >= beat:
                # its rounds would only add caps to the candidates' times (bear.nc's routes with
                # whole blends: about 242 s at best against the first route's 214.4 s)
                return None
        else:
            # a long stream: the candidate the search chooses most often, without its passes
            shares[2] = np.minimum(1.0, shares[2] * LONG_STREAM_CANDIDATE)
    attempts = 0
    while True:
        attempts += 1
        if chosen is not None:
            p, ok, bad, chosen = chosen, True, None, None
        else:
            res = _rounds(motions, machine, program, tp, programmed, rate_hz, shares, progress, max_rounds,
                          plan_kw, attempts if label is None else f"{label} {attempts}", shaped, learned, beat,
                          straight)
            if res is None:
                # slower than the stream to beat, and only slower to come
                if fallback is not None and fallback.cycle_time_s < beat:
                    return fallback, True, attempts
                return None
            p, ok, bad, learned = res
        lo, hi = (None, None) if ok else bad
        # another attempt lowers the shares of the runs outside the tolerance: none, none left
        if ok or attempts >= MAX_ATTEMPTS or not len(lo):
            break
        # and keeps what was learned elsewhere (bear.nc's second attempt re-learned the first's
        # caps in five rounds)
        learned = learned.outside(lo, hi)
        cur = np.ones(len(lo))
        for k, (a, b) in enumerate(zip(lo, hi)):
            hit = (shares[0] <= b) & (shares[1] >= a)
            cur[k] = float(np.min(shares[2][hit])) if hit.any() else 1.0
        shares = [np.concatenate([shares[0], lo]), np.concatenate([shares[1], hi]),
                  np.concatenate([shares[2], 0.5 * cur])]
    if fallback is not None and (not ok or fallback.cycle_time_s < p.cycle_time_s):
        p, ok = fallback, True
    return p, ok, attempts


def _route_task(ctx, k):
    """Route ``k`` of ``plan``'s other routes (``_route``)."""
    path, kw = ctx["routes"][k]
    return _route(*ctx["args"], path, ctx["programmed"], ctx["rate_hz"], ctx["progress"], ctx["max_rounds"],
                  ctx["plan_kw"], beat=ctx["beat"], **kw)


def _same_path(a, b) -> bool:
    """Whether two tool paths of one program are the same segments (their routes, the same plan)."""
    return (a.n_segments == b.n_segments and np.array_equal(a.s0, b.s0) and np.array_equal(a.kind, b.kind)
            and np.array_equal(a.stop_after, b.stop_after))


def plan(motions, machine, *, program=None, progress=None, toolpath=None, rate_hz=None,
         max_rounds=MAX_ROUNDS, unlimited: planmod.ToppraPlan | None = None, shaped=True,
         corner_stops=True, **plan_kw) -> JerkLimitedPlan:
    """TOPP-RA, then the jerk-limiting filter, checked on the stream at ``rate_hz`` (the machine's
    servo rate by default) and redone until the stream is within every limit (``ok``). Routes,
    each checked the same way, the fastest stream that holds shipped:

    - the planner of #25: sharp corners stopped, blends within ``STREAM_BLEND_SHARE`` of the
      tolerance, straight stretches shaped, each blended stretch at its fastest candidate
      corner share;
    - where that stream takes more than ``SECOND_ROUTE_ABOVE`` x TOPP-RA's time (or does not
      hold): the same planner with blends at the whole tolerance, then on the blended tool path
      (sharp corners blended), the filter as first shipped (``shaped=False`` plans that one
      alone: every run with arcs or blends at ``corner_acceleration_mm_s2``, 2 A / j per run),
      and stopped at every corner turning by more than ``STOPS_ROUTE_RAD`` (at high feeds the
      straight moves then run as S-curves at the whole acceleration, where a blended stretch
      runs at its corner share), unless ``_estimate_from_below`` says it cannot win;
    - where it takes more than ``WHOLE_BLENDS_ABOVE`` x and is at most ``WHOLE_BLENDS_SAMPLES``
      long: the route with whole blends alone;
    - none of those where the stream or the path is longer than ``CANDIDATE_MAX_SAMPLES`` /
      ``CANDIDATE_MAX_SEGMENTS``.

    ``corner_stops`` False (``--no-corner-stops``): no route stops at a corner the programmed path
    blends (neither the sharp corners nor the stops route); the stream stops where the program,
    a reversal or a blend too small for the tolerance does.

    A route is left as soon as it cannot beat the stream in hand. A run the rounds cannot bring
    inside the tolerance gets half its share again (the pull of a window across a sharp corner
    the profile slows for grows with A T^2 ~ A^3). ``unlimited``: TOPP-RA's plan of the same
    path at the full limits (planned here when not given), whose cycle time is the one "without
    the jerk limit". ``progress(stage, done, total)``: a bar per round, its stage "jerk 1",
    "jerk 2", ... ("jerk 2.1" in a second attempt, "jerk share 1.1" for a candidate share,
    "jerk whole blends 1.1", "jerk blended 1.1", "jerk first filter 1.1" and "jerk stops 1.1"
    for the other routes), since how many rounds a path needs is known only when its stream holds. A stream
    whose rounds run in one process (under ``PARALLEL_CHECK_CHUNKS`` check chunks: its check and
    width search do not divide) plans its candidate shares, and then its other routes, in forked
    processes on every core, each against the first route's stream: one bar for each batch
    ("jerk shares", "jerk routes"), and the same plans as one after another."""
    t_begin = _time.perf_counter()
    rate_hz = float(machine.servo_rate_hz if rate_hz is None else rate_hz)
    tp = toolpath if toolpath is not None else tpmod.build(motions, machine, program=program)
    if plan_kw.get("reach") is None:
        # every round's TOPP-RA plan reads where the path is: checked once (the job passes its own)
        plan_kw = dict(plan_kw, reach=planmod.path_reach(motions, machine, program))
    if unlimited is None:
        unlimited = planmod.plan(motions, machine, program=program, toolpath=tp, **plan_kw)
    programmed = ProgrammedPath(motions, machine, program)
    t0, t1 = run_times(unlimited)
    moving = float(np.sum(t1 - t0)) * rate_hz
    # the rounds, candidates and routes filter and check the stream again and again: their width
    # searches, integrals and checks take their kernels ("auto" picks a loaded module's) even where
    # each call alone is below the size that pays, numba being started by TOPP-RA's compiled
    # passes (samples/rapid-into-stock.nc's 6,200 samples 0.79-1.1 -> 0.36-0.52 s, the samples'
    # 2.2-4.0 -> 0.9-1.8 s; the same streams)
    from . import filter_kernels, stream_kernels  # noqa: F401
    searched = (moving <= CANDIDATE_MAX_SAMPLES
                and tp.n_segments <= CANDIDATE_MAX_SEGMENTS)
    # a stream whose rounds run in one process (its check and width search too short to divide):
    # its candidate shares and its other routes are planned on every core instead
    divides = moving < PARALLEL_CHECK_CHUNKS * CHECK_CHUNK
    if not shaped:
        p, ok, attempts = _route(motions, machine, program, tp, programmed, rate_hz, progress, max_rounds,
                                 plan_kw, shaped=False)
    else:
        # the stream stops at sharp corners (TOPP-RA's ``unlimited`` plan blends them), and its
        # blends keep to STREAM_BLEND_SHARE of the tolerance: the window's pull adds to theirs
        sharp_rad = STOP_ABOVE_RAD if corner_stops else tpmod.REVERSAL_RAD
        tp_tight = tpmod.build(motions, machine, program=program, stop_above_rad=sharp_rad,
                               blend_share=STREAM_BLEND_SHARE)
        p, ok, attempts = _route(motions, machine, program, tp_tight, programmed, rate_hz, progress,
                                 max_rounds, plan_kw, shaped=True, searched=searched, divides=divides)
        slow = not ok or p.cycle_time_s > SECOND_ROUTE_ABOVE * unlimited.cycle_time_s
        short = moving <= WHOLE_BLENDS_SAMPLES and p.cycle_time_s > WHOLE_BLENDS_ABOVE * unlimited.cycle_time_s
        if searched and (slow or short):
            # and with blends at the whole tolerance, stopped at sharp corners and not, and the
            # filter as first shipped, checked the same way: the fastest stream that holds
            # (pcb2gcode's multivibrator front: 53.6 s at whole blends, 57.6 s at 0.3 of them;
            # bear.nc's raster ran faster blended at its corners, 254.2 s against 268.2 s; a
            # path whose feed changes at every join ran slower shaped: wave.gcode 1.50 x
            # TOPP-RA against 1.46 x)
            # (a path the same as one planned already plans the same: no corner blended, or
            # none sharp enough to stop)
            tp_stops = tpmod.build(motions, machine, program=program, stop_above_rad=sharp_rad)
            routes = [] if _same_path(tp_stops, tp_tight) else [(tp_stops, dict(shaped=True, label="whole blends"))]
            if slow:
                routes += (([] if _same_path(tp, tp_stops) else [(tp, dict(shaped=True, label="blended"))])
                           + [(tp, dict(shaped=False, label="first filter"))])
            if slow and corner_stops:
                # its blends within the first route's share: more corners are long beside them, and
                # its estimate then tells where it cannot win (bear.nc 224.6 s against 214.4 s; at
                # the whole tolerance 160.2 s, and 3.7 s of planning to find out)
                tp_halts = tpmod.build(motions, machine, program=program, stop_above_rad=STOPS_ROUTE_RAD,
                                       blend_share=STREAM_BLEND_SHARE)
                if not _same_path(tp_halts, tp_tight):
                    routes.append((tp_halts, dict(shaped=True, label="stops", estimated=True)))
            # each route against the first one's stream, so that they divide: a route left early
            # could only have come out slower than it
            ctx = dict(args=(motions, machine, program), programmed=programmed, rate_hz=rate_hz,
                       max_rounds=max_rounds, plan_kw=plan_kw, routes=routes, beat=p.cycle_time_s if ok else None)
            for routed in _batch(_route_task, ctx, range(len(routes)), divides, progress, "jerk routes"):
                if routed is None:
                    continue
                q, q_ok, q_att = routed
                if (q_ok, -q.cycle_time_s) > (ok, -p.cycle_time_s):
                    p, ok, attempts = q, q_ok, q_att
    p.ok, p.rate_hz, p.attempts = ok, rate_hz, attempts
    # the corners the shipped route stops at where the programmed path blends (a machinist sees
    # the stops: the report says how many)
    p.corner_stops = max(0, int(np.sum(p.toolpath.stop_after[:-1])) - int(np.sum(tp.stop_after[:-1])))
    p._unlimited_cycle_time_s = unlimited.cycle_time_s
    chk = p.check
    p.peak_joint_velocity_ratio = float(chk["velocity"].max())
    p.peak_joint_acceleration_ratio = float(chk["acceleration"].max())
    p.peak_joint_jerk_ratio = float(chk["jerk"].max())
    p.peak_feed_ratio = chk["feed_ratio"]
    p.deviation_ratio = chk["deviation_ratio"]
    p.planning_time_s = _time.perf_counter() - t_begin
    return p
