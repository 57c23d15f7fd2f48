"""Time-optimal retiming of the tool path against the actuators' own limits (TOPP-RA).

The joint path rho(s) = IK(P(s)) is a toppra ``AbstractGeometricPath`` whose rho' and rho'' come
from the Jacobian (``Machine.joint_path``), not from a spline. Constraints per gridpoint:

- joint velocity |rho_i' sdot| <= v_i, and the programmed feed |P'| sdot <= F on feed moves (rapids
  run at the joint limits), both as bounds on x = sdot^2 (one custom toppra linear constraint);
- joint acceleration |rho_i' sddot + rho_i'' sdot^2| <= a_i, toppra's
  ``JointAccelerationConstraint`` in the Interpolation discretisation (enforced at both ends of
  every grid interval), plus the optional Cartesian acceleration per axis in the same form;
- a speed cap at arc joins that are tangent only within rs274's printed precision.

Every geometric join is a gridpoint (rho'' jumps there), and the acceleration constraint is built
one-sided: interval i is constrained at its start with the geometry right of gridpoint i and at its
end with the geometry left of gridpoint i+1, so no constraint is evaluated on the wrong side of a
join. Gridpoints: at most ``LINE_STEP_MM`` apart on lines and ``ARC_STEP_RAD`` on arcs (coarser on
arcs where no limit can bind), graded towards slow joins where the speed changes a lot (x = sdot^2
is linear between gridpoints and must follow the speed-up), with arc margins so the limits hold
between gridpoints too (checked by sampling the plan 50x denser than the grid).

The machine stops at the tool path's stops; a stop-free stretch longer than ``WINDOW_POINTS``
gridpoints is solved in overlapping windows: each to a stop at the end of an overlap longer than a
braking distance, only its head kept, the next starting at the kept end speed (feasible by
construction). Derivatives are computed per window, so time and memory grow linearly. toppra's
seidel LP can fail numerically on a feasible window: the window is then re-solved rescaled in the
path coordinate (``SOLVE_SCALES``), then in shorter windows, before the stretch is reported. Plans
run toppra's two passes compiled (``topp_kernel``: the same profile bit for bit; toppra itself,
the reference, is imported only to solve with it). Between
gridpoints the path acceleration is constant (toppra's ``ParametrizeConstAccel``), which
``ToppraPlan.state`` evaluates vectorised.
"""
from __future__ import annotations

import functools
import logging
import math
import multiprocessing as mp
import time as _time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..path import frames
from .. import kinematics as kin
from ..path import toolpath as tpmod
from ..errors import PlanningError, UnreachableError

logging.getLogger("toppra").setLevel(logging.ERROR)


@functools.lru_cache(maxsize=None)
def _toppra_algorithm():
    """toppra's algorithm module, imported when toppra itself solves (``solver="toppra"``, the
    reference): importing toppra imports matplotlib.pyplot and scipy.interpolate with it, 0.75-1.3
    s measured, most of a short job's start, and the compiled passes need none of it."""
    import toppra.algorithm
    import toppra.solverwrapper
    # toppra asks importlib which optional solvers are installed on every TOPPRA(...) (about 0.4
    # ms, more than solving a short stop-to-stop move); the answer cannot change while we run
    if not hasattr(toppra.solverwrapper.available_solvers, "cache_info"):
        toppra.solverwrapper.available_solvers = functools.lru_cache(maxsize=None)(
            toppra.solverwrapper.available_solvers)
    return toppra.algorithm

DEG = math.pi / 180.0
LINE_STEP_MM = 5.0        # gridpoint spacing on lines
JOINT_BOUND_LINE_STEP_MM = 1.0  # ... on lines where the joint velocity can bind (rapids, fast feeds)
ARC_STEP_RAD = 0.1        # gridpoint spacing on arcs and blends (see the arc margins in plan())
LINE_REFINE_PER_OCTAVE = 1.0  # extra gridpoints near a slow join per doubling of x the line allows
RELAXED_ARC_STEP_RAD = 0.3  # on arcs that cannot come near a limit (see _line_refinement)
REFINE_MAX_POINTS = 8     # at most this many refinement points per segment end
REFINE_MIN_MM = 1e-4      # no gridpoint intervals shorter than this from refinement
ARC_END_POINTS = 2        # extra gridpoints in the end intervals of curvature-limited arcs
ARC_ACCEL_MARGIN = 0.6    # acceleration limit at gridpoints on arcs: a / (1 + this delta^2) (measured overshoot without it: up to 0.5 delta^2)
WINDOW_POINTS = 2000      # gridpoints kept per window on long stop-free stretches
SOLVE_SCALES = (1.0, 10.0, 0.1, 100.0)  # path-coordinate scalings tried in turn (see _solve_range)
MIN_WINDOW_POINTS = 50    # shortest window tried when toppra fails numerically on a longer one
OVERLAP_FACTOR = 2.0      # overlap = this x a braking-distance bound
BATCH_POINTS = 1 << 14    # gridpoints of one-window stretches solved in one pass (0: window by window)


# ================================================================================ joint path
class JointPath:
    """rho(sigma) = IK(P(s_start + sigma)) on segments seg_lo..seg_hi of a tool path, for toppra
    (its ``AbstractGeometricPath`` interface: ``__call__``, ``dof``, ``path_interval``, which is
    all its algorithm reads; not its subclass, so that planning with the compiled passes never
    imports toppra).

    ``__call__`` gives the side that starts at a join (toppra's convention); ``sides`` gives both
    one-sided derivatives at the window's own gridpoints, precomputed once per program."""

    def __init__(self, toolpath, machine, s_start, s_end, seg_lo, seg_hi, grid=None, sides=None,
                 interval_end=None):
        self.toolpath, self.machine = toolpath, machine
        self.s_start, self.s_end = float(s_start), float(s_end)
        # toppra wants the last gridpoint to equal the interval's end exactly (rescaled grids)
        self._interval_end = self.s_end - self.s_start if interval_end is None else float(interval_end)
        self.seg_lo, self.seg_hi = int(seg_lo), int(seg_hi)
        self._grid, self._sides = grid, sides

    def _segments(self, s):
        return np.clip(self.toolpath.segment_at(s), self.seg_lo, self.seg_hi)

    def cartesian(self, ss):
        s = self.s_start + np.atleast_1d(np.asarray(ss, float))
        return self.toolpath.evaluate(s, self._segments(s))

    def _is_grid(self, ss):
        return self._grid is not None and len(ss) == len(self._grid) and np.array_equal(ss, self._grid)

    def __call__(self, path_positions, order: int = 0):
        scalar = np.ndim(path_positions) == 0
        ss = np.atleast_1d(np.asarray(path_positions, float))
        if self._is_grid(ss):
            out = self._sides["joint_right"][order]
        else:
            P, dP, ddP = self.cartesian(ss)
            out = self.machine.joint_path(P, dP, ddP)[order]
        return out[0] if scalar else out

    def sides(self, ss, which: str):
        """(left, right) one-sided (first, second) derivatives at the gridpoints:
        which = "joint" (rho) or "tip" (P)."""
        if not self._is_grid(np.asarray(ss, float)):
            raise ValueError("one-sided derivatives exist only at the path's own gridpoints")
        L, R = self._sides[which + "_left"], self._sides[which + "_right"]
        return (L[1], L[2]), (R[1], R[2])

    def tip(self, ss, order: int = 0):
        return self.cartesian(ss)[order]

    @property
    def dof(self) -> int:
        return self.machine.kinematics.n_joints

    @property
    def path_interval(self):
        return np.array([0.0, self._interval_end])

    @property
    def waypoints(self):
        return None


class _LinearConstraint:
    """toppra's ``LinearConstraint`` interface as its algorithm and seidel wrapper read it (the
    constraint type, ``identical``, no extra variables, ``compute_constraint_params``), without
    importing toppra: its enums are looked up when toppra itself asks (``solver="toppra"``)."""
    identical = False
    n_extra_vars = 0
    discretization = "Collocation"
    _format_string = ""

    @property
    def constraint_type(self):
        from toppra.constraint import ConstraintType
        return ConstraintType.CanonicalLinear

    @property
    def discretization_type(self):
        from toppra.constraint import DiscretizationType
        return DiscretizationType[self.discretization]

    def get_constraint_type(self):
        return self.constraint_type

    def get_discretization_type(self):
        return self.discretization_type

    def get_no_extra_vars(self):
        return self.n_extra_vars

    def get_dof(self):
        return self.dof

    def __repr__(self):
        return f"{type(self).__name__}(\n    {self.discretization} discretization\n{self._format_string})"


class PathSpeedConstraint(_LinearConstraint):
    """Bounds on x = sdot^2 given per gridpoint (joint velocity, feed and join caps combined)."""

    def __init__(self, x_upper: np.ndarray, dof: int = 3):
        self.x_upper = np.asarray(x_upper, float)
        self.dof = dof
        self._format_string = "    Path speed limit (joint velocity, feed, join caps)\n"

    def compute_constraint_params(self, path, gridpoints):
        if len(gridpoints) != len(self.x_upper):
            raise ValueError("PathSpeedConstraint: gridpoints do not match the precomputed bounds")
        xb = np.zeros((len(gridpoints), 2))
        xb[:, 1] = self.x_upper
        return None, None, None, None, None, None, xb


class OneSidedAccelerationConstraint(_LinearConstraint):
    """toppra's joint acceleration constraint (``JointAccelerationConstraint``) in the
    Interpolation scheme, but with interval i constrained by the geometry right of gridpoint i
    and left of gridpoint i+1 (see module doc). ``which="tip"`` constrains the tool's Cartesian
    acceleration per axis instead."""
    identical = True
    discretization = "Interpolation"

    def __init__(self, alim, which: str = "joint", margin=None):
        alim = np.array(alim, dtype=float)
        if np.isnan(alim).any():
            raise ValueError(f"bad acceleration limit: {alim}")
        self.alim = np.vstack((-alim, alim)).T if alim.ndim == 1 else alim     # (dof, 2), as toppra's
        self.dof = self.alim.shape[0]
        self._format_string = "".join(f"    J{i + 1}: {lim}\n" for i, lim in enumerate(self.alim))
        self.which = which
        self.margin = margin        # (N,) share of the limit allowed at the ends of each interval
        self.last = None            # (N+1,) bool: stretches' last gridpoints inside the grid, when
        #                             the gridpoints are several stretches' (``_solve_stretches``)

    def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
        (aL, bL), (aR, bR) = path.sides(gridpoints, self.which)
        d = self.dof
        N = len(gridpoints) - 1
        delta = np.diff(gridpoints)[:, None]
        a = np.empty((N + 1, 2 * d))
        b = np.empty((N + 1, 2 * d))
        a[:, :d], b[:, :d] = aR, bR
        a[:-1, d:] = aL[1:] + 2 * delta * bL[1:]
        b[:-1, d:] = bL[1:]
        last = -1 if self.last is None else self.last
        a[last, :d], b[last, :d] = aL[last], bL[last]   # a last point has no interval after it
        a[last, d:], b[last, d:] = aL[last], bL[last]
        if self.margin is not None:
            scale = np.concatenate([1.0 / np.asarray(self.margin, float), [1.0]])
            scale[last] = 1.0
            a *= scale[:, None]
            b *= scale[:, None]
        F1 = np.vstack([np.eye(d), -np.eye(d)])
        g1 = np.concatenate([self.alim[:, 1], -self.alim[:, 0]])
        F = np.zeros((4 * d, 2 * d))
        F[:2 * d, :d] = F1
        F[2 * d:, d:] = F1
        g = np.concatenate([g1, g1])
        return a, b, np.zeros_like(a), F, g, None, None


# ================================================================================ results
@dataclass
class WindowResult:
    index: int
    first_segment: int
    last_segment: int
    s_start_mm: float
    s_end_mm: float
    t_start_s: float
    t_end_s: float
    speed_start_mm_s: float     # path speed sdot at the window's start (0 after a stop)
    speed_end_mm_s: float
    gridpoints: int             # kept
    overlap_gridpoints: int     # solved beyond the kept end (0 if the window ends in a stop)
    ends_in_stop: bool
    solve_time_s: float


@dataclass
class JointState:
    t: np.ndarray
    s: np.ndarray
    rho: np.ndarray             # (N,3) mm
    rho_dot: np.ndarray         # (N,3) mm/s
    rho_ddot: np.ndarray        # (N,3) mm/s^2
    position: np.ndarray        # (N,3) controlled point, machine frame, mm
    speed_mm_s: np.ndarray      # (N,) tool speed |dP/dt|
    line: np.ndarray            # (N,) source line being executed


@dataclass
class ToppraPlan:
    """TOPP-RA's time-optimal profile for the joints' velocity and acceleration limits, piecewise
    constant path acceleration between knots (a ``timing.base.Plan``)."""
    jerk_limited: ClassVar[bool] = False   # TOPP-RA: velocity and acceleration only
    peak_joint_jerk_ratio: ClassVar[None] = None              # not jerk-limited
    cycle_time_s_without_jerk_limit: ClassVar[None] = None
    corner_stops: ClassVar[int] = 0        # it stops only where the programmed path does
    toolpath: tpmod.ToolPath
    machine: object
    knot_t: np.ndarray          # (I+1,) time at each knot
    knot_s: np.ndarray          # (I+1,) arc length at each knot
    knot_sd: np.ndarray         # (I+1,) path speed at each knot
    interval_sdd: np.ndarray    # (I,) constant path acceleration in each interval
    interval_segment: np.ndarray  # (I,) the segment each interval lies in
    interval_line: np.ndarray   # (I,) line owning a dwell interval, -1 = from the path
    windows: list
    peak_joint_velocity_ratio: float
    peak_joint_acceleration_ratio: float
    peak_feed_ratio: float
    peak_tip_acceleration_ratio: float | None
    # lines of the main file in order, and when each first starts (arrays: a dict of a million
    # lines would hold 250 MB of Python objects through the rest of the job)
    line_numbers: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    line_start_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    planning_time_s: float = 0.0
    gridpoints: int = 0

    @property
    def line_start_times_s(self) -> dict:
        """line -> first start time (s), main file."""
        return dict(zip(self.line_numbers.tolist(), self.line_start_s.tolist()))

    @property
    def cycle_time_s(self) -> float:
        return float(self.knot_t[-1])

    @property
    def path_length_mm(self) -> float:
        return self.toolpath.path_length_mm

    @property
    def motions_planned(self) -> int:
        return int(len(np.unique(self.toolpath.motion)))

    @property
    def max_path_deviation_mm(self) -> float:
        return 0.0                    # TOPP-RA times the tool path itself

    def _locate(self, t):
        t = np.asarray(t, float).ravel()
        i = np.clip(np.searchsorted(self.knot_t, t, side="right") - 1, 0, len(self.interval_sdd) - 1)
        tau = np.clip(t - self.knot_t[i], 0.0, self.knot_t[i + 1] - self.knot_t[i])
        v0, u = self.knot_sd[i], self.interval_sdd[i]
        s = np.clip(self.knot_s[i] + v0 * tau + 0.5 * u * tau * tau, self.knot_s[i], self.knot_s[i + 1])
        sd = np.maximum(v0 + u * tau, 0.0)
        return t, i, s, sd, u

    def path_state(self, t):
        """s, sdot, sddot at times t (vectorised)."""
        _, _, s, sd, u = self._locate(t)
        return s, sd, u

    def state(self, t) -> JointState:
        """Joint position/velocity/acceleration, tool position and speed at times t (vectorised)."""
        t, i, s, sd, u = self._locate(t)
        tp = self.toolpath
        seg = self.interval_segment[i]
        P, dP, ddP = tp.evaluate(s, seg)
        rho, r1, r2 = self.machine.joint_path(P, dP, ddP)
        line = tp.line_at(s)
        dl = self.interval_line[i]
        line = np.where(dl >= 0, dl, line)
        return JointState(t=t, s=s, rho=rho, rho_dot=r1 * sd[:, None],
                          rho_ddot=r2 * (sd * sd)[:, None] + r1 * u[:, None], position=P,
                          speed_mm_s=tp.feed_speed(dP, seg) * sd, line=line)

    def joint_acceleration(self, t) -> np.ndarray:
        """rho_ddot (N,3) at times t: ``state``'s, without what the jerk filter's width search
        does not read."""
        t, i, s, sd, u = self._locate(t)
        return self.machine.kinematics.joint_acceleration(*self.toolpath.evaluate(s, self.interval_segment[i]), sd, u)

    def joint_positions(self, t, compiled: bool = False):
        """rho (N, joints) and the source lines at times t: the setpoint writer's fast path.
        ``compiled``: on a 3-coordinate path by ``stream_kernels.raw_positions`` and the
        kinematics' ``compiled_ik`` (the same bits)."""
        tp = self.toolpath
        if compiled and tp.a0 is None:
            from . import stream_kernels    # numba loads on first use
            t = np.ascontiguousarray(np.asarray(t, float).ravel())
            P, line = np.empty((len(t), 3)), np.empty(len(t), np.int64)
            stream_kernels.raw_positions(t, self.knot_t, self.knot_s, self.knot_sd, self.interval_sdd,
                                         self.interval_segment, self.interval_line, tp.mark_s, tp.mark_line,
                                         tp.geometry, P, line)
            return self.machine.kinematics.compiled_ik(P), line
        t, i, s, sd, u = self._locate(t)
        seg = self.interval_segment[i]
        P = tp.position(s, seg)
        return self.machine.ik(P), np.where(self.interval_line[i] >= 0, self.interval_line[i], tp.line_at(s))

    def line_of(self, t, compiled: bool = False) -> np.ndarray:
        """Source line being executed at times t (the dwell's own line while it dwells);
        ``compiled``: by ``stream_kernels.raw_lines`` (the same lines)."""
        if compiled:
            from . import stream_kernels    # numba loads on first use
            t = np.ascontiguousarray(np.asarray(t, float).ravel())
            line = np.empty(len(t), np.int64)
            stream_kernels.raw_lines(t, self.knot_t, self.knot_s, self.knot_sd, self.interval_sdd,
                                     self.interval_line, self.toolpath.mark_s, self.toolpath.mark_line, line)
            return line
        t, i, s_, _, _ = self._locate(t)
        line = self.toolpath.line_at(s_)
        return np.where(self.interval_line[i] >= 0, self.interval_line[i], line)

    def tool_at(self, t) -> np.ndarray:
        """Tool number in the spindle at times t."""
        t, i, _, _, _ = self._locate(t)
        tp = self.toolpath
        return tp.motions["tool"][tp.motion[self.interval_segment[i]]]

    def tip_position(self, t) -> np.ndarray:
        """Tool tip in the program frame (mm) at times t: the canonical position minus the tool
        length offset (G43), as ``toolpath.build`` maps it."""
        t, i, s, _, _ = self._locate(t)
        tp = self.toolpath
        seg = self.interval_segment[i]
        gauge = frames.gauge_lengths(tp.motions["tool"][tp.motion[seg]], self.machine.gauge_length)
        return self.machine.to_program(tp.position(s, seg), gauge)

    def summary(self) -> dict:
        return {"cycle_time_s": self.cycle_time_s, "path_length_mm": self.path_length_mm,
                "peak_joint_velocity_ratio": self.peak_joint_velocity_ratio,
                "peak_joint_acceleration_ratio": self.peak_joint_acceleration_ratio,
                "peak_feed_ratio": self.peak_feed_ratio, "windows": len(self.windows),
                "gridpoints": self.gridpoints, "planning_time_s": self.planning_time_s}


# ================================================================================ gridpoints
def _joint_derivatives(tp, machine, s, seg, chunk=1 << 16, compiled=False):
    """rho' and rho'' at s on the given segments, in chunks (bounded temporaries); ``compiled``:
    the path and the joints by their kernels (the same bits)."""
    nj = machine.kinematics.n_joints
    r1 = np.empty((len(s), nj))
    r2 = np.empty((len(s), nj))
    for lo in range(0, len(s), chunk):
        sl = slice(lo, lo + chunk)
        _, r1[sl], r2[sl] = machine.joint_path(*tp.evaluate(s[sl], seg[sl], compiled=compiled), compiled=compiled)
    if not (np.all(np.isfinite(r1)) and np.all(np.isfinite(r2))):
        # defensive: the reach check passed the programmed path, yet the tool path left the
        # domain (a blend or biarc beyond its corner); never hand NaN to the solver
        k = int(seg[np.flatnonzero(~np.all(np.isfinite(r1) & np.isfinite(r2), axis=1))[0]])
        raise UnreachableError("the tool path leaves the reachable domain where the programmed path "
                               "does not (a corner blend)", line=int(tp.line[k]))
    return r1, r2


def _line_refinement(tp, machine, arc_step_rad=ARC_STEP_RAD, compiled=False):
    """Where segments need gridpoints beyond the uniform ones. With x = sdot^2 linear between
    gridpoints, a coarse grid cannot follow a segment speeding up from (or slowing down to) a slow
    join: it cuts the corner of the x(s) profile. The slowest speed the join allows (static bound
    from joint velocity, feed and the neighbouring blend's curvature) against the top speed of the
    line gives how many extra points (J, 0 = none) go near that end, spaced quadratically over the
    distance the speed change takes (uniform steps in speed). Returns (J_start, J_end, ell_start,
    ell_end) per segment. ``compiled``: the joints' derivatives at the joins by the kernels."""
    K = tp.n_segments
    k = np.arange(K)
    L = tp.length
    sj = tp.s0
    r1l, r2l = _joint_derivatives(tp, machine, sj[1:], k, compiled=compiled)   # end of each segment (its own side)
    r1r, r2r = _joint_derivatives(tp, machine, sj[:-1], k, compiled=compiled)  # start of each segment
    acc = machine.joint_acceleration_limits
    v = machine.joint_velocity_limits

    def xstat(r1, r2, feed):
        with np.errstate(divide="ignore", over="ignore"):
            xv = np.min((v / np.maximum(np.abs(r1), 1e-300)) ** 2, axis=1)
            xa = np.min(acc / np.maximum(np.abs(r2), 1e-300), axis=1)
        return np.minimum(np.minimum(xv, xa), feed * feed)
    x_end = xstat(r1l, r2l, tp.feed_mm_s)
    x_start = xstat(r1r, r2r, tp.feed_mm_s)
    a_est = float(acc.min()) * machine.kinematics.speed_bound_factor
    # static bound at every join (both sides), 0 at stops; then what constant acceleration a_est
    # allows from there along the path, forwards and backwards (cumulative minima): a cheap,
    # conservative estimate of the speed profile at the joins
    xs = np.zeros(K + 1)
    xs[1:K] = np.where(tp.stop_after[:-1], 0.0, np.minimum(x_end[:-1], x_start[1:]))
    S = tp.s0
    fwd = 2 * a_est * S + np.minimum.accumulate(xs - 2 * a_est * S)
    R = S[-1] - S
    bwd = 2 * a_est * R + np.minimum.accumulate((xs - 2 * a_est * R)[::-1])[::-1]
    X = np.minimum(fwd, bwd)
    x_in, x_out = X[:-1], X[1:]
    x_top = np.maximum(x_start, x_end)
    out = []
    for xj in (x_in, x_out):
        x_peak = np.minimum(x_top, xj + a_est * L)      # what the line can reach from that end
        q = x_peak / np.maximum(xj, 1e-9 * np.maximum(x_peak, 1e-300))
        J = np.where(q < 1.1, 0, np.clip(np.ceil(LINE_REFINE_PER_OCTAVE * np.log2(np.maximum(q, 1.0))), 2, REFINE_MAX_POINTS)).astype(np.int64)
        ell = np.minimum(0.5 * L, (x_peak - xj) / (2 * a_est))
        # intervals much under a micrometre make toppra's LPs singular; a speed-up that short
        # gets one point a REFINE_MIN_MM out (it still ends the constant-acceleration interval)
        short = ell < REFINE_MIN_MM
        J = np.where(short & (J > 0), 1, J)
        ell = np.where(short, np.minimum(0.5 * L, REFINE_MIN_MM), ell)
        J = np.minimum(J, np.maximum(1, np.floor(np.sqrt(ell / REFINE_MIN_MM)))).astype(np.int64)
        out.append((J, ell))
    (J0, l0), (J1, l1) = out
    # arcs whose speed the curvature limits: x(s) bends sharply after the curvature jump at their
    # ends, so the first and last arc intervals get ARC_END_POINTS extra points each
    with np.errstate(divide="ignore", over="ignore"):
        xv = np.min((v / np.maximum(np.abs(r1r), 1e-300)) ** 2, axis=1)
    curv_limited = (tp.kind == tpmod.ARC) & (np.minimum(x_start, x_end) < 0.99 * np.minimum(xv, tp.feed_mm_s ** 2))
    n_arc = np.maximum(np.ceil(tp.sweep / arc_step_rad), 1)
    h = L / n_arc
    # arcs that cannot come near a limit: feed-bound below what any joint can be asked
    # (F / psi_min <= v), centripetal use of the acceleration under a quarter, no slow join:
    # their gridpoint spacing is relaxed (the margins still grow with the interval's angle)
    with np.errstate(divide="ignore", over="ignore"):
        xa_arc = np.minimum(np.min(acc / np.maximum(np.abs(r2r), 1e-300), axis=1),
                            np.min(acc / np.maximum(np.abs(r2l), 1e-300), axis=1))
    feed = tp.feed_mm_s
    relaxed = ((tp.kind == tpmod.ARC) & (feed <= float(v[:3].min()) * machine.kinematics.speed_bound_factor)
               & (xa_arc >= 4 * feed * feed) & (J0 == 0) & (J1 == 0))
    h_end = h * (ARC_END_POINTS / (ARC_END_POINTS + 1.0)) ** 2
    J0 = np.where(curv_limited, np.maximum(J0, ARC_END_POINTS), J0)
    J1 = np.where(curv_limited, np.maximum(J1, ARC_END_POINTS), J1)
    l0 = np.where(curv_limited, np.maximum(l0, h_end), l0)
    l1 = np.where(curv_limited, np.maximum(l1, h_end), l1)
    return J0, J1, l0, l1, relaxed


def gridpoints(tp: tpmod.ToolPath, line_step_mm=LINE_STEP_MM, arc_step_rad=ARC_STEP_RAD, density=1,
               machine=None, extra_s=None, compiled=False):
    """Global gridpoints: s (G,), the segment left and right of each point, and the stretch ends.
    ``extra_s``: more points (mm along the path) inside segments, where a caller wants the
    profile's knees exact (x = sdot^2 is linear between gridpoints).

    Every segment start is a gridpoint (a join: left = the segment before, right = this one);
    after a stop the end of the stopping segment is repeated as the stretch's last point, so
    stretches never share a gridpoint. With ``machine``, segments get extra points near slow joins
    (``_line_refinement``; ``compiled``: its joint derivatives by the kernels, the same bits)."""
    K = tp.n_segments
    L = tp.length
    step = np.full(K, float(line_step_mm))
    if machine is not None:
        # where the joint velocity can bind (rapids, fast feeds) the speed limit varies along a
        # line with the kinematics: x = sdot^2 linear between gridpoints cuts it, so a finer grid
        joint_bound = tp.feed_mm_s > float(np.min(machine.joint_velocity_mm_s)) * machine.kinematics.speed_bound_factor
        step[joint_bound] = min(line_step_mm, JOINT_BOUND_LINE_STEP_MM)
    n = np.maximum(1, np.ceil(L / step)).astype(np.int64)
    arcs = tp.kind == tpmod.ARC
    n_arc = np.ceil(tp.sweep / arc_step_rad)
    if machine is not None:
        J0, J1, l0, l1, relaxed = _line_refinement(tp, machine, arc_step_rad, compiled)
        n_arc = np.where(relaxed, np.ceil(tp.sweep / RELAXED_ARC_STEP_RAD), n_arc)
    n[arcs] = np.maximum(n[arcs], n_arc[arcs]).astype(np.int64)
    if tp.n_angles:
        # a rotation sweeps the machine-frame tool point along an arc: as many gridpoints per
        # radian of it as an arc gets
        turn = np.linalg.norm(tp.da, axis=1) * L * DEG
        n = np.maximum(n, np.ceil(turn / arc_step_rad)).astype(np.int64)
    density = int(density)
    n = n * density
    seg = np.repeat(np.arange(K), n)
    j = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)
    sigma = L[seg] * (j / n[seg])
    parts_seg, parts_sig = [seg], [sigma]
    if machine is not None:
        for J, ell, from_end in ((J0 * density, l0, False), (J1 * density, l1, True)):
            rs = np.repeat(np.arange(K), J)
            jj = np.arange(len(rs)) - np.repeat(np.cumsum(J) - J, J) + 1
            d = ell[rs] * (jj / J[rs]) ** 2
            parts_seg.append(rs)
            parts_sig.append(L[rs] - d if from_end else d)
    if extra_s is not None and len(extra_s):
        es = np.asarray(extra_s, float)
        eseg = tp.segment_at(es)
        esig = es - tp.s0[eseg]
        inside = (esig > 0) & (esig < L[eseg])
        parts_seg.append(eseg[inside])
        parts_sig.append(esig[inside])
    stop = tp.stop_after.copy()
    stop[-1] = True
    ks = np.flatnonzero(stop)
    parts_seg.append(ks)
    parts_sig.append(L[ks])                           # the end of a stopping segment
    seg = np.concatenate(parts_seg)
    sigma = np.concatenate(parts_sig)
    o = np.lexsort((sigma, seg))
    seg, sigma = seg[o], sigma[o]
    keep = np.ones(len(seg), bool)
    keep[1:] = (seg[1:] != seg[:-1]) | (sigma[1:] - sigma[:-1] > 1e-9 * (1.0 + L[seg[1:]]))
    seg, sigma = seg[keep], sigma[keep]
    end_pt = sigma >= L[seg]
    s = tp.s0[seg] + sigma
    s[end_pt] = tp.s0[seg[end_pt] + 1]
    seg_right = seg.copy()
    seg_left = seg.copy()
    first_of_seg = np.ones(len(seg), bool)
    first_of_seg[1:] = seg[1:] != seg[:-1]
    join = first_of_seg & (seg > 0)
    join[join] = ~stop[seg[join] - 1]                 # after a stop a stretch starts: no left side
    seg_left[join] = seg[join] - 1
    return s, seg_left, seg_right, end_pt


def _x_upper(tp, machine, seg, dP, drho, compiled=False):
    """Upper bounds on sdot^2 at gridpoints: (joint velocity, feed). ``compiled``: on a
    3-coordinate path by ``topp_kernel.speed_bounds`` (the same bits)."""
    v = machine.joint_velocity_limits
    if compiled and tp.a0 is None:
        from . import topp_kernel      # numba loads on first use
        n = len(seg)
        xj, xf = np.empty(n), np.empty(n)
        topp_kernel.speed_bounds(np.ascontiguousarray(drho, dtype=float), np.ascontiguousarray(dP, dtype=float),
                                 np.asarray(v, float), np.ascontiguousarray(tp.feed_mm_s[seg], dtype=float), xj, xf)
        return xj, xf
    with np.errstate(divide="ignore", over="ignore"):
        xj = np.min((v / np.maximum(np.abs(drho), 1e-300)) ** 2, axis=1)
        feed = tp.feed_mm_s[seg]
        xf = (feed / tp.feed_speed(dP, seg)) ** 2
    return xj, xf


# ================================================================================ planning
def _solve(jp, grid_local, x_up, accel_constraints, sd_start, sd_end, margin=None, compiled=True):
    """accel_constraints: OneSidedAccelerationConstraint objects reused across windows (building
    one formats its limits into a string, which costs more than a short window's solve).
    ``compiled``: toppra's passes as ``topp_kernel`` compiles them (the same profile), else
    toppra's own ``TOPPRA`` (the reference)."""
    for c in accel_constraints:
        c.margin = margin
    cons = [PathSpeedConstraint(x_up, jp.dof), *accel_constraints]
    if compiled:
        from . import topp_kernel      # numba loads on first use: a short program never pays it
        grid = np.array(grid_local)
        rows = topp_kernel.stage_rows(cons, jp, grid)
        deltas = grid[1:] - grid[:-1]

        def path_speeds(sd0):
            return topp_kernel.solve(*rows, deltas, float(sd0), float(sd_end))[0]
    else:
        algo = _toppra_algorithm().TOPPRA(cons, jp, gridpoints=grid_local, parametrizer="ParametrizeConstAccel",
                                          solver_wrapper="seidel")

        def path_speeds(sd0):
            return algo.compute_parameterization(sd0, sd_end)[1]
    for attempt in range(4):
        sd = path_speeds(sd_start)
        if sd is not None and np.all(np.isfinite(sd)):
            return np.maximum(sd, 0.0)
        sd_start *= 0.999   # numerically just outside the controllable set: shave and retry
    return None


def _window_data(ctx, lo, hi):
    """Everything toppra needs on gridpoints lo..hi, computed per window (memory stays bounded by
    the window, not the program): both one-sided derivatives of the tool and joint paths, the
    bound on x = sdot^2 and the arc margins.

    Between gridpoints on an arc the joint rates turn with the tangent: the joint limits are
    enforced at the gridpoints with the margin the interval's turning angle needs (measured
    overshoot of the acceleration up to ~0.5 delta^2, of |rho'| 1/cos(delta/2)), so they hold
    between gridpoints too; the feed is not derated."""
    tp, machine = ctx["tp"], ctx["machine"]
    sl = slice(lo, hi + 1)
    s, seg_l, seg_r = ctx["s"][sl], ctx["seg_l"][sl], ctx["seg_r"][sl]
    # with the compiled passes the path and joints are evaluated compiled too (the same bits)
    compiled = ctx.get("solver", "compiled") == "compiled"
    PR = tp.evaluate(s, seg_r, compiled=compiled)
    JR = machine.joint_path(*PR, compiled=compiled)
    two = np.flatnonzero(seg_l != seg_r)
    if len(two):
        PL = tuple(a.copy() for a in PR)
        JL = tuple(a.copy() for a in JR)
        pl = tp.evaluate(s[two], seg_l[two], compiled=compiled)
        jl = machine.joint_path(*pl, compiled=compiled)
        for full, part in zip(PL + JL, pl + jl):
            full[two] = part
    else:
        PL, JL = PR, JR
    xj_r, xf_r = _x_upper(tp, machine, seg_r, PR[1], JR[1], compiled)
    xj_l, xf_l = _x_upper(tp, machine, seg_l, PL[1], JL[1], compiled)
    x_joint, x_feed = np.minimum(xj_r, xj_l), np.minimum(xf_r, xf_l)
    iseg = seg_r[:-1]
    delta = np.where(tp.kind[iseg] == tpmod.ARC, tp.sweep[iseg] * np.diff(s)
                     / np.maximum(tp.length[iseg], 1e-300), 0.0)
    if tp.n_angles:       # the machine-frame tool point turns with the table too
        delta = delta + np.linalg.norm(tp.da[iseg], axis=1) * DEG * np.diff(s)
    acc_margin = 1.0 / (1.0 + ARC_ACCEL_MARGIN * delta * delta)
    vel_margin = np.cos(0.5 * np.minimum(delta, 1.0)) ** 2
    x_joint[:-1] *= vel_margin
    x_joint[1:] *= vel_margin
    x_up = np.minimum(x_joint, x_feed)
    if ctx.get("acc_share") is not None:          # a share of the acceleration asked for by jerk.py
        acc_margin = acc_margin * ctx["acc_share"][lo:hi]
    if ctx.get("x_cap") is not None:              # caps asked for by a later stage (jerk.py)
        x_up = np.minimum(x_up, ctx["x_cap"][sl])
    c0, c1 = np.searchsorted(ctx["cap_at"], [lo, hi + 1])
    if c1 > c0:                                   # speed caps at kinked joins
        at = ctx["cap_at"][c0:c1] - lo
        x_up[at] = np.minimum(x_up[at], ctx["cap_x"][c0:c1])
    return dict(s=s, seg_l=seg_l, seg_r=seg_r, PL=PL, PR=PR, JL=JL, JR=JR, x_up=x_up,
                acc_margin=acc_margin)


def _solve_range(ctx, lo, hi, sd_start, scale=1.0, d=None):
    """toppra on gridpoints lo..hi (inclusive), ending at rest; sd (hi-lo+1,) or None. ``d``:
    their ``_window_data``, when computed already.

    ``scale`` != 1 solves the same problem in the path coordinate sigma / scale (derivatives times
    scale and scale^2, x = sdot^2 divided by scale^2): toppra's seidel LP has absolute tolerances,
    and a rescaled instance is the fallback when it fails numerically on a feasible one."""
    if d is None:
        d = _window_data(ctx, lo, hi)
    s, tp = d["s"], ctx["tp"]
    base = s[0]
    grid_local = s - base
    grid_local[0] = 0.0
    k = float(scale)
    sides = _constraint_sides(tp, d)
    if k != 1.0:
        sides = {name: (side[0], side[1] * k, side[2] * (k * k)) for name, side in sides.items()}
        grid_local = grid_local / k
    jp = JointPath(tp, ctx["machine"], base, s[-1], d["seg_r"][0], d["seg_l"][-1],
                   grid=grid_local, sides=sides, interval_end=grid_local[-1])
    sd = _solve(jp, grid_local, d["x_up"] / (k * k), _accel_constraints(ctx), sd_start / k, 0.0,
                d["acc_margin"], compiled=ctx.get("solver", "compiled") == "compiled")
    return None if sd is None else sd * k


def _constraint_sides(tp, d):
    """Both one-sided derivatives of the joint and tool paths at a window's gridpoints (``d``:
    ``_window_data``), as the acceleration constraints read them: the Cartesian limit applies
    to x, y, z (part frame on a table machine)."""
    def xyz(side):
        return side if tp.n_angles == 0 else tuple(a[:, :3] for a in side)
    return {"joint_left": d["JL"], "joint_right": d["JR"], "tip_left": xyz(d["PL"]), "tip_right": xyz(d["PR"])}


def _accel_constraints(ctx):
    """The plan's acceleration constraint objects (joints, and the Cartesian limit if set),
    made once and reused by every window (building one formats its limits into a string, which
    costs more than a short window's solve)."""
    if "accel_constraints" not in ctx:
        cons = [OneSidedAccelerationConstraint(ctx["acc"], "joint")]
        if ctx["tip_acc"] is not None:
            cons.append(OneSidedAccelerationConstraint(np.full(3, ctx["tip_acc"]), "tip"))
        ctx["accel_constraints"] = cons
    return ctx["accel_constraints"]


def _solve_range_robust(ctx, lo, hi, sd_start, with_data=False):
    """_solve_range, retried on rescaled instances when toppra fails numerically (the window's
    data computed once); ``with_data``: (sd, the data)."""
    d = _window_data(ctx, lo, hi)
    sd = None
    for scale in SOLVE_SCALES:
        sd = _solve_range(ctx, lo, hi, sd_start, scale, d)
        if sd is not None:
            break
    return (sd, d) if with_data else sd


def _infeasible(ctx, i):
    return PlanningError("no feasible timing found for this stretch (toppra failed); the path may "
                           "pass too close to a singularity", **ctx["where"](int(ctx["seg_r"][i])))


def _solve_sequential(ctx, starts, ends, window_points, overlap_points, progress, G, fold=None):
    """Windows chained along each stretch: window k+1 starts at the speed window k kept. Runs of
    consecutive stretches of one window each go to ``_solve_stretches`` together (a relief's
    thousands of short stop-to-stop stretches cost Python per window, not in the solve).
    ``fold``: a ``_PeakFold`` of sd_all, the windows' peak ratios folded into it."""
    sd_all = np.zeros(G) if fold is None else fold.sd_all
    windows_raw = []   # (i0, i1_kept, overlap, solve_time, stop)
    done = 0
    one_window = (ends - starts <= window_points) & (ends > starts)
    batching = BATCH_POINTS > 0 and ctx.get("solver") == "compiled"
    k, K = 0, len(starts)
    while k < K:
        if not (batching and one_window[k]):
            done = _solve_stretch(ctx, starts[k], ends[k], window_points, overlap_points, sd_all,
                                  windows_raw, done, progress, G, fold)
            k += 1
            continue
        j, n = k, 0
        while j < K and one_window[j] and (j == k or n + ends[j] - starts[j] + 1 <= BATCH_POINTS):
            n += ends[j] - starts[j] + 1
            j += 1
        t0 = _time.perf_counter()
        sd, ok, d = _solve_stretches(ctx, starts[k:j], ends[k:j])
        dt = (_time.perf_counter() - t0) / n
        lo = starts[k]
        for m in range(k, j):
            a, b = starts[m], ends[m]
            if ok[m - k]:
                sd_all[a:b + 1] = sd[a - lo:b + 1 - lo]
                windows_raw.append((a, b, 0, dt * (b + 1 - a), True))
                done += b + 1 - a
            else:         # the robust way, window by window (rescaled, then shorter windows)
                done = _solve_stretch(ctx, a, b, window_points, overlap_points, sd_all, windows_raw,
                                      done, None, G)
            if progress:
                progress(done, G)
        if fold is not None:
            # the batch's gridpoints at once, from the batch's data (a stretch solved again the
            # robust way included: the same data), each stretch's ends at rest
            hi = ends[j - 1]
            sd_b = sd_all[lo:hi + 1].copy()
            sd_b[starts[k:j] - lo] = 0.0
            sd_b[ends[k:j] - lo] = 0.0
            _peaks_of(ctx, d, sd_b, ctx["stop_pt"][lo:hi], fold.out)
        k = j
    return sd_all, windows_raw


def _solve_stretch(ctx, a, b, window_points, overlap_points, sd_all, windows_raw, done, progress, G, fold=None):
    """One stretch a..b (gridpoints) from rest to rest, window after window, into ``sd_all`` and
    ``windows_raw``, each window's peak ratios into ``fold`` (``_PeakFold``); returns the
    gridpoints done."""
    i0, sd0 = a, 0.0
    wp = window_points
    while True:
        i1 = i0 + wp
        e = b if i1 >= b else int(min(b, max(i1 + 2, overlap_points(i1, +1))))
        if wp == window_points and e - i1 > wp and e < b:
            # an overlap longer than the window (a rapid's braking distance over dense
            # gridpoints): keep as much as it overlaps, so each kept gridpoint is solved at most
            # about twice, not up to 6 times
            i1 = i0 + (e - i1)
            e = b if i1 >= b else int(min(b, max(i1 + 2, overlap_points(i1, +1))))
        final = e >= b
        t0 = _time.perf_counter()
        sd, d = _solve_range_robust(ctx, i0, e, sd0, with_data=True)
        if sd is None:
            # toppra's LP can fail numerically on a long, feasible window (its controllable
            # sets accumulate rounding): retry the same start with shorter windows before
            # calling the stretch infeasible
            if wp > MIN_WINDOW_POINTS:
                wp = max(MIN_WINDOW_POINTS, wp // 4)
                continue
            raise _infeasible(ctx, i0)
        wp = window_points
        dt = _time.perf_counter() - t0
        if final:
            sd_all[i0:b + 1] = sd
            if fold is not None:
                fold.placed(d, i0, b, i0, i0 == a, True)
            windows_raw.append((i0, b, 0, dt, True))
            done += b + 1 - i0
            if progress:
                progress(done, G)
            return done
        keep = i1 - i0
        sd_all[i0:i1 + 1] = sd[:keep + 1]
        if fold is not None:
            fold.placed(d, i0, i1, i0, i0 == a, False)
        windows_raw.append((i0, i1, e - i1, dt, False))
        done += keep
        if progress:
            progress(done, G)
        i0, sd0 = i1, float(sd[keep])


class _StretchSides:
    """The one-sided derivatives of several stretches' gridpoints, for the constraints' rows."""

    def __init__(self, sides, dof):
        self._sides, self.dof = sides, dof

    def sides(self, ss, which: str):
        L, R = self._sides[which + "_left"], self._sides[which + "_right"]
        return (L[1], L[2]), (R[1], R[2])


def _solve_stretches(ctx, firsts, lasts):
    """Consecutive stretches firsts[k]..lasts[k] (gridpoints, each one window) from rest to rest,
    compiled, in one pass: the rows ``_solve_range`` builds window by window, built once for all
    of them (the same arithmetic per gridpoint: the same profile to the bit, tested), and one
    ``topp_kernel.solve`` per stretch. Returns (sd over firsts[0]..lasts[-1], ok per stretch: a
    stretch that failed is solved again the robust way, and their ``_window_data``)."""
    from . import topp_kernel
    lo, hi = int(firsts[0]), int(lasts[-1])
    d = _window_data(ctx, lo, hi)
    tp = ctx["tp"]
    first, final = np.asarray(firsts) - lo, np.asarray(lasts) - lo
    s = d["s"]
    grid = s - np.repeat(s[first], final - first + 1)   # each stretch's own path coordinate, 0 at its start
    last = np.zeros(len(s), bool)
    last[final] = True
    path = _StretchSides(_constraint_sides(tp, d), ctx["machine"].kinematics.n_joints)
    cons = _accel_constraints(ctx)
    for c in cons:
        c.margin, c.last = d["acc_margin"], last
    try:
        rows = topp_kernel.stage_rows([PathSpeedConstraint(d["x_up"], path.dof), *cons], path, grid)
    finally:
        for c in cons:
            c.last = None
    sd, ok = topp_kernel.solve_stretches(*rows, grid[1:] - grid[:-1], first, final)
    return sd, ok, d


_CTX = None


def _worker(task):
    lo, hi = task
    t0 = _time.perf_counter()
    sd = _solve_range_robust(_CTX, lo, hi, 0.0)
    return sd, _time.perf_counter() - t0


def _solve_parallel(ctx, starts, ends, window_points, overlap_points, workers, progress, G):
    """Windows solved independently on ``workers`` forked processes: each from rest a braking
    distance before its kept part to rest a braking distance after it, so the kept parts are the
    one-solve profile; neighbours are stitched at the lower of their two boundary speeds (and the
    caller checks the limits after stitching, falling back to the sequential solve)."""
    global _CTX
    tasks, keeps = [], []
    for a, b in zip(starts, ends):
        cuts = list(range(a, b, window_points)) + [b]
        for j in range(len(cuts) - 1):
            c0, c1 = cuts[j], cuts[j + 1]
            lo = a if c0 == a else max(a, overlap_points(c0, -1))
            hi = b if c1 == b else min(b, max(c1 + 2, overlap_points(c1, +1)))
            tasks.append((lo, hi))
            keeps.append((c0, c1, c0 == a, c1 == b))
    sd_all = np.zeros(G)
    windows_raw = []
    _CTX = ctx
    done = 0
    try:
        with mp.get_context("fork").Pool(workers) as pool:
            for (lo, hi), (c0, c1, first, last), (sd, dt) in zip(tasks, keeps,
                                                                 pool.imap(_worker, tasks, chunksize=1)):
                if sd is None:
                    raise _infeasible(ctx, lo)
                part = sd[c0 - lo:c1 - lo + 1]
                if not first:
                    part = part.copy()
                    part[0] = min(part[0], sd_all[c0])
                sd_all[c0:c1 + 1] = part
                windows_raw.append((c0, c1, (hi - c1) + (c0 - lo), dt, last))
                done += c1 - c0 + (1 if last else 0)
                if progress:
                    progress(min(done, G), G)
    finally:
        _CTX = None
    return sd_all, windows_raw


def _no_peaks(ctx) -> dict:
    return {"velocity": 0.0, "acceleration": 0.0, "acceleration_enforced": 0.0, "feed": 0.0,
            "tip": None if ctx["tip_acc"] is None else 0.0}


def _peaks_of(ctx, d, sd, at_stop, out):
    """Fold into ``out`` the peak ratios at the gridpoints ``d`` (``_window_data``) covers, sd
    their final speeds and ``at_stop`` whether each interval is a stop: joint velocity (both
    sides), joint acceleration at both ends of every interval (as enforced, and against the
    enforced margins), tool speed / F on feed moves, Cartesian acceleration / limit. Each
    gridpoint's and interval's ratio alone: any cover of the grid gives the same peaks."""
    tp, machine = ctx["tp"], ctx["machine"]
    acc, tip_acc = ctx["acc"], ctx["tip_acc"]
    vj = machine.joint_velocity_limits
    x = sd * sd
    ds = np.diff(d["s"])
    u = np.where(at_stop | (ds <= 0), 0.0, (x[1:] - x[:-1]) / np.where(ds > 0, 2 * ds, 1.0))
    JL, JR, PL, PR = d["JL"], d["JR"], d["PL"], d["PR"]
    out["velocity"] = max(out["velocity"], float(np.max(np.abs(JR[1]) * sd[:, None] / vj)),
                          float(np.max(np.abs(JL[1]) * sd[:, None] / vj)))
    if len(u):
        a0 = np.max(np.abs(JR[2][:-1] * x[:-1, None] + JR[1][:-1] * u[:, None]) / acc, axis=1)
        a1 = np.max(np.abs(JL[2][1:] * x[1:, None] + JL[1][1:] * u[:, None]) / acc, axis=1)
        a = np.maximum(a0, a1)
        out["acceleration"] = max(out["acceleration"], float(a.max()))
        out["acceleration_enforced"] = max(out["acceleration_enforced"], float((a / d["acc_margin"]).max()))
        if tip_acc is not None:
            ta = np.maximum(np.abs(PR[2][:-1, :3] * x[:-1, None] + PR[1][:-1, :3] * u[:, None]),
                            np.abs(PL[2][1:, :3] * x[1:, None] + PL[1][1:, :3] * u[:, None]))
            out["tip"] = max(out["tip"], float(np.max(ta) / tip_acc))
    seg = d["seg_r"]
    feed = tp.feed_mm_s[seg]
    fm = np.isfinite(feed) & ~tp.rapid[seg]
    if np.any(fm):
        out["feed"] = max(out["feed"], float(np.max(tp.feed_speed(PR[1][fm], seg[fm]) * sd[fm] / feed[fm])))
    return out


def _peaks(ctx, sd_all, chunk=1 << 16):
    """The plan's peak ratios (``_peaks_of``), the path evaluated again chunk by chunk: where the
    windows' own data was not kept (``_PeakFold``), as after the parallel solve."""
    G = len(sd_all)
    out = _no_peaks(ctx)
    for lo in range(0, max(G - 1, 1), chunk):
        hi = min(G - 1, lo + chunk)
        _peaks_of(ctx, _window_data(ctx, lo, hi), sd_all[lo:hi + 1], ctx["stop_pt"][lo:hi], out)
    return out


def _data_slice(d, a, b):
    """``_window_data`` d restricted to its gridpoints a..b (relative)."""
    g = slice(a, b + 1)
    return dict(s=d["s"][g], seg_r=d["seg_r"][g], PL=tuple(x[g] for x in d["PL"]), PR=tuple(x[g] for x in d["PR"]),
                JL=tuple(x[g] for x in d["JL"]), JR=tuple(x[g] for x in d["JR"]), acc_margin=d["acc_margin"][a:b])


class _PeakFold:
    """The peak ratios folded in from each solved window's own data (``_peaks_of``), so the path
    is not evaluated a second time for them (a fifth of the relief's plan): a window's kept
    gridpoints once their speeds are final, that is once the next window of its stretch, which
    starts at its last gridpoint, is placed; a stretch's first and last speed as ``plan`` sets
    them (0). The stop intervals between stretches are at rest at both ends: 0 in every ratio."""

    def __init__(self, ctx, sd_all):
        self.ctx, self.sd_all, self.out = ctx, sd_all, _no_peaks(ctx)
        self.pending = None

    def placed(self, d, i0, i1, lo, first, last):
        """Window gridpoints i0..i1 placed in sd_all, their data ``d`` from gridpoint ``lo`` on;
        ``first`` / ``last``: i0 / i1 is its stretch's end."""
        self.flush()
        self.pending = (_data_slice(d, i0 - lo, i1 - lo), i0, i1, first, last)
        if last:
            self.flush()

    def flush(self):
        if self.pending is None:
            return
        d, i0, i1, first, last = self.pending
        self.pending = None
        sd = self.sd_all[i0:i1 + 1].copy()
        if first:
            sd[0] = 0.0
        if last:
            sd[-1] = 0.0
        _peaks_of(self.ctx, d, sd, self.ctx["stop_pt"][i0:i1], self.out)


def path_reach(motions, machine, program=None):
    """The reach check (``checks.reach.check``) of motions on machine, which ``plan`` needs when
    its caller has none."""
    from ..checks.reach import check
    return check(motions, machine, files=list(getattr(program, "files", []) or []))


def plan(motions, machine, *, progress=None, program=None, toolpath=None, reach=None,
         line_step_mm=LINE_STEP_MM, arc_step_rad=ARC_STEP_RAD, density=1,
         window_points=WINDOW_POINTS, workers=None, speed_caps=None, acceleration_shares=None,
         extra_gridpoints=None, solver="auto", peaks: bool = True) -> ToppraPlan:
    """Plan a canonical motion stream on ``machine``: the time-optimal timing under joint velocity
    and acceleration limits, programmed feeds and the Cartesian acceleration limit if given.
    ``density`` multiplies the gridpoints (the optimality check); ``window_points`` is the
    kept length of a window on long stop-free stretches (as long as its overlap where that is
    longer); ``workers`` > 1 solves windows on that many forked processes (same result; worth it
    only on idle cores), 1 (default) chains them in this process. ``speed_caps`` = (s_lo, s_hi, v): arrays of arc-length ranges (mm) and path
    speeds (mm/s) not to exceed there (each range's ends become gridpoints and the gridpoints
    from one to the other are capped, so x = sdot^2, linear between gridpoints, stays under the
    cap across the whole range and only there);
    ``acceleration_shares`` = (s_lo, s_hi, share): the joint and Cartesian acceleration limits
    times share on the grid intervals starting in each range; ``extra_gridpoints``: arc lengths
    (mm) to add to the grid (``gridpoints``' ``extra_s``). ``solver``: "compiled" (toppra's
    passes compiled, ``topp_kernel``), "toppra" (toppra itself, the reference; the same profile)
    or "auto", compiled: numba's start-up (0.3-0.5 s) is less than toppra's own import (0.75-1.3 s:
    matplotlib.pyplot and scipy.interpolate come with it), and its passes are 4-5 x faster.
    ``reach`` is the job's ``reach.Reach`` of these motions on this machine. ``peaks`` False:
    the peak ratios at the gridpoints are left NaN unless a Cartesian acceleration limit is set
    (the jerk planner's rounds read their streams' own, and TOPP-RA's cost a fifth of a plan)."""
    t_begin = _time.perf_counter()
    tp = toolpath if toolpath is not None else tpmod.build(motions, machine, program=program)
    files = list(getattr(program, "files", []) or [])

    def where(k):
        f = int(tp.file[k])
        return dict(file=files[f] if f < len(files) else None, line=int(tp.line[k]))

    # the kinematics are evaluated only inside their domain: the job's reach check says where the
    # path is (run here for callers that did not run it); no sampling of its own
    if reach is None:
        reach = path_reach(motions, machine, program)
    bad = reach.first_with(kin.OUTSIDE_IK_DOMAIN)
    if bad is not None:
        raise UnreachableError(
            f"the tool path leaves the reachable domain at {np.array2string(np.array(bad.machine_mm, float), precision=3)} "
            "mm (machine frame)", file=bad.file, line=bad.line)
    if speed_caps is not None and len(speed_caps[0]):
        # a cap's range ends are gridpoints (capping the gridpoints that bracket a range capped a
        # line of one grid interval whole: wave.gcode's feed joins, 13 % of its time), and so are
        # points half the range's length outside it, where the profile rises again between caps
        lo, hi = np.asarray(speed_caps[0], float), np.asarray(speed_caps[1], float)
        d = 0.5 * (hi - lo)
        ends = np.concatenate([lo, hi, lo - d, hi + d])
        extra_gridpoints = np.concatenate([np.zeros(0) if extra_gridpoints is None else
                                           np.asarray(extra_gridpoints, float), ends[np.isfinite(ends)]])
    solver = _solver(solver)
    s, seg_l, seg_r, stop_pt = gridpoints(tp, line_step_mm, arc_step_rad, density, machine,
                                          extra_s=extra_gridpoints, compiled=solver == "compiled")
    G = len(s)
    acc = machine.joint_acceleration_limits
    tip_acc = machine.cartesian_acceleration_mm_s2
    amin = float(acc.min())
    a_brake = 0.25 * amin * machine.kinematics.speed_bound_factor   # a conservative tip deceleration bound
    # join gridpoints with a kink cap (the s0 index of each capped join -> its gridpoint)
    capped = np.flatnonzero(np.isfinite(tp.cap_after_mm_s[:-1]))
    cap_at = np.searchsorted(seg_r, capped + 1, side="left")
    cap_x = tp.cap_after_mm_s[capped] ** 2
    ends = np.flatnonzero(stop_pt)
    starts = np.concatenate([[0], ends[:-1] + 1])
    ctx = dict(tp=tp, machine=machine, s=s, seg_l=seg_l, seg_r=seg_r, stop_pt=stop_pt, acc=acc,
               tip_acc=tip_acc, cap_at=cap_at, cap_x=cap_x, where=where,
               x_cap=_gridpoint_caps(s, speed_caps), acc_share=_gridpoint_shares(s, acceleration_shares),
               solver=solver)

    def overlap_points(i, toward):
        """Gridpoints beyond i (toward +1/-1) covering a braking distance from the local top speed."""
        lo, hi = (i, min(G - 1, i + window_points)) if toward > 0 else (max(0, i - window_points), i)
        vmax = math.sqrt(float(np.max(_window_data(ctx, lo, hi)["x_up"])))
        ov = max(4 * line_step_mm, OVERLAP_FACTOR * vmax * vmax / (2 * a_brake))
        if toward > 0:
            return int(np.searchsorted(s, s[i] + ov))
        return int(np.searchsorted(s, s[i] - ov, side="right")) - 1

    if workers is None:
        workers = 1        # measured: no gain on the shared 2-core machine (see bench_plan)
    sd_all = windows_raw = None
    if workers > 1 and "fork" in mp.get_all_start_methods():
        sd_all, windows_raw = _solve_parallel(ctx, starts, ends, window_points, overlap_points,
                                              workers, progress, G)
        if sd_all is not None:
            pk = _peaks(ctx, sd_all)
            if pk["velocity"] > 1 + 1e-6 or pk["acceleration_enforced"] > 1 + 1e-6:
                sd_all = None          # a stitch did not hold: do it the exact sequential way
    fold = None
    if sd_all is None:
        want_peaks = peaks or tip_acc is not None
        fold = _PeakFold(ctx, np.zeros(G)) if want_peaks else None
        sd_all, windows_raw = _solve_sequential(ctx, starts, ends, window_points, overlap_points,
                                                progress, G, fold)
    sd_all[starts] = 0.0
    sd_all[ends] = 0.0

    # ---- knots: stretches joined at stops by (possibly zero-length) dwell intervals
    x = sd_all * sd_all
    ds = np.diff(s)
    at_stop = stop_pt[:-1]               # interval from a stretch end to the next start: the stop
    with np.errstate(divide="ignore", invalid="ignore"):
        dt_int = 2 * ds / (sd_all[:-1] + sd_all[1:])
        u_int = np.where(at_stop, 0.0, (x[1:] - x[:-1]) / (2 * ds))
    dwell_at = np.zeros(tp.n_segments + 1)
    np.add.at(dwell_at, tp.event_stop, tp.event_duration_s)
    stop_s0_index = seg_r[:-1][at_stop] + 1      # s0 index of each inner stop
    dwell_line = np.full(tp.n_segments + 1, -1, np.int64)
    has_dur = tp.event_duration_s > 0
    dwell_line[tp.event_stop[has_dur]] = tp.motions["line"][tp.event_motion[has_dur]]
    dt_int[at_stop] = dwell_at[stop_s0_index]
    if not np.all(np.isfinite(dt_int)):
        bad = int(seg_r[np.flatnonzero(~np.isfinite(dt_int))[0]])
        raise PlanningError("the timing stalls (zero speed inside a stretch)", **where(bad))
    interval_line = np.full(G - 1, -1, np.int64)
    interval_line[at_stop] = dwell_line[stop_s0_index]
    iseg = seg_r[:-1].copy()                     # an interval lies inside the segment right of its start
    knot_s, knot_sd = s, sd_all
    t_start, t_end = dwell_at[0], dwell_at[-1]
    if t_start > 0:
        knot_s = np.concatenate([[s[0]], knot_s]); knot_sd = np.concatenate([[0.0], knot_sd])
        dt_int = np.concatenate([[t_start], dt_int]); u_int = np.concatenate([[0.0], u_int])
        iseg = np.concatenate([[seg_r[0]], iseg])
        interval_line = np.concatenate([[dwell_line[0]], interval_line])
    if t_end > 0:
        knot_s = np.concatenate([knot_s, [s[-1]]]); knot_sd = np.concatenate([knot_sd, [0.0]])
        dt_int = np.concatenate([dt_int, [t_end]]); u_int = np.concatenate([u_int, [0.0]])
        iseg = np.concatenate([iseg, [seg_l[-1]]])
        interval_line = np.concatenate([interval_line, [dwell_line[-1]]])
    knot_t = np.concatenate([[0.0], np.cumsum(dt_int)])
    t_of_grid = knot_t[1:1 + G] if t_start > 0 else knot_t[:G]
    arrival = np.zeros(tp.n_segments + 1)
    arrival[seg_l[ends] + 1] = t_of_grid[ends]

    if fold is not None:
        fold.flush()
        pk = fold.out
    elif peaks or tip_acc is not None:
        pk = _peaks(ctx, sd_all)      # the parallel solve's windows kept no data
    else:
        pk = {"velocity": np.nan, "acceleration": np.nan, "feed": np.nan, "tip": None}

    windows = []
    for wi, (i0, i1, ov, dt, stop) in enumerate(windows_raw):
        windows.append(WindowResult(index=wi, first_segment=int(seg_r[i0]), last_segment=int(seg_l[i1]),
                                    s_start_mm=float(s[i0]), s_end_mm=float(s[i1]),
                                    t_start_s=float(t_of_grid[i0]), t_end_s=float(t_of_grid[i1]),
                                    speed_start_mm_s=float(sd_all[i0]), speed_end_mm_s=float(sd_all[i1]),
                                    gridpoints=int(i1 - i0 + 1), overlap_gridpoints=int(ov),
                                    ends_in_stop=bool(stop), solve_time_s=dt))

    p = ToppraPlan(toolpath=tp, machine=machine, knot_t=knot_t, knot_s=knot_s, knot_sd=knot_sd,
             interval_sdd=u_int, interval_segment=iseg,
             interval_line=interval_line, windows=windows,
             peak_joint_velocity_ratio=pk["velocity"], peak_joint_acceleration_ratio=pk["acceleration"],
             peak_feed_ratio=pk["feed"], peak_tip_acceleration_ratio=pk["tip"], gridpoints=G)
    _line_times(p, arrival)
    p.planning_time_s = _time.perf_counter() - t_begin
    return p


def _solver(solver):
    """"compiled" or "toppra" (see ``plan``'s ``solver``)."""
    if solver == "auto":
        return "compiled"
    if solver not in ("compiled", "toppra"):
        raise ValueError(f"solver: 'auto', 'compiled' or 'toppra', not {solver!r}")
    return solver


def _gridpoint_caps(s, speed_caps):
    """(G,) bound on x = sdot^2 per gridpoint from (s_lo, s_hi, v) ranges, or None."""
    if speed_caps is None or len(speed_caps[0]) == 0:
        return None
    s_lo, s_hi, v = (np.asarray(a, float) for a in speed_caps)
    i0 = np.clip(np.searchsorted(s, s_lo, side="right") - 1, 0, len(s) - 1)
    i1 = np.clip(np.searchsorted(s, s_hi, side="left"), 0, len(s) - 1)
    x = np.full(len(s), np.inf)
    for a, b, vk in zip(i0.tolist(), i1.tolist(), v.tolist()):   # one range per flagged window
        x[a:b + 1] = np.minimum(x[a:b + 1], vk * vk)
    return x


def _gridpoint_shares(s, shares):
    """(G,) share of the acceleration limits per grid interval start from (s_lo, s_hi, share)."""
    if shares is None or len(shares[0]) == 0:
        return None
    out = np.ones(len(s))
    for a, b, k in zip(*(np.asarray(x, float).tolist() for x in shares)):
        i0, i1 = np.searchsorted(s, [a, b], side="left")
        out[i0:i1 + 1] = np.minimum(out[i0:i1 + 1], k)
    return out


def time_at_s(p: ToppraPlan, s_query) -> np.ndarray:
    """Time the path passes arc length s (after any dwell at a stop there)."""
    s_query = np.asarray(s_query, float)
    i = np.clip(np.searchsorted(p.knot_s, s_query, side="right") - 1, 0, len(p.interval_sdd) - 1)
    d = np.clip(s_query - p.knot_s[i], 0.0, None)
    v0, u = p.knot_sd[i], p.interval_sdd[i]
    denom = v0 + np.sqrt(np.maximum(v0 * v0 + 2 * u * d, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(denom > 0, 2 * d / denom, 0.0)
    return p.knot_t[i] + np.minimum(tau, p.knot_t[i + 1] - p.knot_t[i])


def _line_times(p: ToppraPlan, arrival: np.ndarray):
    """First start time of every source line: moves where their first segment starts, events at
    the arrival at their stop plus the dwells before them there. Minimum per (file, line) by a
    sort, not a Python loop over a million marks."""
    tp = p.toolpath
    files = [tp.mark_file.astype(np.int64)]
    lines = [tp.mark_line.astype(np.int64)]
    times = [time_at_s(p, tp.mark_s)]
    if len(tp.event_stop):
        order = np.lexsort((tp.event_motion, tp.event_stop))
        ev_t = np.zeros(len(order))
        prev_stop, acc = -1, 0.0
        for k in order:
            if tp.event_stop[k] != prev_stop:
                prev_stop, acc = tp.event_stop[k], 0.0
            ev_t[k] = arrival[tp.event_stop[k]] + acc
            acc += tp.event_duration_s[k]
        files.append(tp.motions["file"][tp.event_motion].astype(np.int64))
        lines.append(tp.motions["line"][tp.event_motion].astype(np.int64))
        times.append(ev_t)
    f, ln, t = np.concatenate(files), np.concatenate(lines), np.concatenate(times)
    o = np.lexsort((t, ln, f))
    f, ln, t = f[o], ln[o], t[o]
    first = np.ones(len(f), bool)
    first[1:] = (f[1:] != f[:-1]) | (ln[1:] != ln[:-1])
    f, ln, t = f[first], ln[first], t[first]
    main = f == 0
    p.line_numbers, p.line_start_s = ln[main], t[main]
