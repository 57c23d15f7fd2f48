"""The ``Plan`` protocol: what a timed program offers the stages after the planner (the stream
check, the setpoint writers, the JSON, HTML and summary), whichever planner made it.

Two planners give it: TOPP-RA's time-optimal profile for the joints' velocity and acceleration
(``timing.plan.ToppraPlan``) and the jerk-limited stream built on it (``timing.jerk.JerkLimitedPlan``).
A stage reads a plan only through these members, so a new planner is one class that has them."""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Plan(Protocol):
    jerk_limited: bool                      # the stream honours the joints' jerk limits too
    toolpath: object                        # path.toolpath.ToolPath the plan times
    machine: object                         # machine.Machine it was planned for
    windows: list                           # TOPP-RA's planning windows (timing.plan.WindowResult)
    gridpoints: int                         # TOPP-RA gridpoints solved
    planning_time_s: float
    line_numbers: np.ndarray                # (L,) main-file lines in order of first execution
    line_start_s: np.ndarray                # (L,) when each first starts (s)
    peak_joint_velocity_ratio: float        # highest joint velocity / its limit, over the plan
    peak_joint_acceleration_ratio: float
    peak_feed_ratio: float                  # highest tool speed / programmed F
    peak_tip_acceleration_ratio: float | None
    # None where the plan is not jerk-limited:
    peak_joint_jerk_ratio: float | None     # highest joint jerk / its limit, on the stream
    cycle_time_s_without_jerk_limit: float | None   # TOPP-RA's cycle time at the full limits
    corner_stops: int                       # corners the stream stops at where the program blends them

    @property
    def cycle_time_s(self) -> float: ...

    @property
    def path_length_mm(self) -> float: ...

    @property
    def motions_planned(self) -> int: ...

    @property
    def max_path_deviation_mm(self) -> float:
        """How far the stream may stray from ``toolpath`` (mm): the body check's bound."""

    @property
    def line_start_times_s(self) -> dict: ...

    def state(self, t):
        """Joint position, velocity, acceleration, the controlled point and tool speed at times t."""

    def joint_positions(self, t):
        """(joint coordinates (N, n_joints), source line (N,)) at times t: the writers' fast path."""

    def line_of(self, t) -> np.ndarray:
        """Source line executed at times t."""

    def tool_at(self, t) -> np.ndarray:
        """Tool number in the spindle at times t."""

    def tip_position(self, t) -> np.ndarray:
        """Tool tip in the program frame (mm) at times t."""

    def summary(self) -> dict:
        """Figures for ``--debug`` and benchmarks."""
