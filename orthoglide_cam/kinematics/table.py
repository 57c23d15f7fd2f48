"""The 5-axis Orthoglide of the paper's section 4 (figure 5): the Orthoglide positions the tool
(translations only) while a tilting rotary table on the base orients the part.

Layouts and formulas follow LinuxCNC's table rotary/tilting kinematics exactly:
``src/emc/kinematics/trtfuncs.c`` (``xyzac_inverse`` / ``xyzac_forward`` for "AC", the
``xyzbc_*`` functions for "BC"; ``xyzac-trt-kins.c`` and ``xyzbc-trt-kins.c`` are the modules
that call them) and ``docs/src/motion/5-axis-kinematics.adoc`` ("Transformations for a xyzac-trt
machine with rotary axis offsets"). LinuxCNC's tool-offset (``dt``, which it adds to z-offset) has the role of
``tool_offset_mm`` here: the Orthoglide's controlled point is the tool point plus it (the job
sets the tool's gauge length along the tool axis; 0 in the machine file).

* "AC": A tilts the table about the machine X axis, C turns the part about the table's normal
  (machine Z at A = 0), as ``xyzac-trt-kins``.
* "BC": B tilts about Y, then C, as ``xyzbc-trt-kins``.
* "A": a single tilting axis about X (a 4-axis machine): the AC formulas with C = 0.

Controlled coordinates (tool centre point control, LinuxCNC's "world" coordinates): the tool
point x, y, z in the part frame (mm, relative to program zero), then the table angles in degrees.
Joints: the Orthoglide's rho1..rho3 (mm) of the machine-frame tool point, then the table angles
(deg). Pivot parameters, mm in the machine frame with every table angle at 0 (LinuxCNC's names):

* ``x-rot-point``, ``y-rot-point``, ``z-rot-point`` (r): the rotation point. The C axis is the
  vertical line through (x-rot-point, y-rot-point); the part offset is counted from r.
* ``y-offset`` (AC, A), ``x-offset`` (BC), ``z-offset`` (d): where the tilting axis passes,
  relative to r: the A axis is the line through r + (0, y-offset, z-offset) along X, the B axis
  the line through r + (x-offset, 0, z-offset) along Y (the doc's D_y, D_x, D_z: the tilting and
  turning axes need not intersect).

With w = r + part_offset + p the part point in LinuxCNC's world frame, ``xyzac_inverse`` written
as matrices is

    Q = r + d + R_t(theta_t) (R_c(theta_c) (w - r) - d)

with R_c the right-handed rotation about +Z by C and R_t about +X by A (AC) or +Y by B (BC);
``xyzbc_inverse`` is the same expression with d = (x-offset, 0, z-offset) (its dpx, dpz are
d - R_b d). Q is the machine-frame tool point the Orthoglide must reach; the forward map is
w = r + R_c^T (R_t^T (Q - r - d) + d). Rotation direction: LinuxCNC's default (its
``conventional-directions`` pin false): a positive angle turns the table, and the part, right-
handed about the + machine axis, e.g. C = +90 deg carries a part point on +X to +Y in the machine
frame. LinuxCNC notes that this is the opposite of the conventional direction of a rotary axis
(where a positive angle turns the tool right-handed about the part, i.e. the table left-handed).

J^-1 = d joints / d controlled (N, 3 + k, 3 + k), by the chain rule. With u = R_c (w - r),
theta in radians (the degree columns carry pi/180) and e_t, e_z the axes' unit vectors:

    dQ/dp       = R_t R_c                      (rotation: |dQ| = |dp| at fixed angles)
    dQ/dtheta_t = e_t x R_t (u - d) = e_t x (Q - r - d)
    dQ/dtheta_c = R_t (e_z x u)

then rho = IK_orthoglide(Q) gives d rho / d(p, theta) = J_o^-1(Q) [dQ/dp | dQ/dtheta], J_o^-1
the Orthoglide's own analytic J^-1, and the angle joints are the angle coordinates (identity).
Along a path (p, theta)(s), differentiating Q twice (R' = theta' e x R):

    u'  = R_c p' + theta_c' e_z x u
    u'' = R_c p'' + theta_c' e_z x (R_c p') + theta_c'' e_z x u + theta_c' e_z x u'
    Q'  = R_t u' + theta_t' e_t x R_t (u - d)
    Q'' = R_t u'' + theta_t' e_t x (R_t u') + theta_t'' e_t x R_t (u - d) + theta_t' e_t x Q'

and the Orthoglide's ``joint_path(Q, Q', Q'')`` gives rho, rho', rho''.

Identity mode (``table.mode = "identity"``; LinuxCNC switchkins' kinstype 0, selected by M429 in
its demos, or trivkins): what most 4-axis CAM posts write. Program x, y, z are the tool point in
the machine frame relative to program zero at every angle 0, and the angles only turn the table
under the tool. The tool point is the TCP map at every angle 0,

    Q = r + d + R_t(0) (R_c(0) (w - r) - d) = r + part_offset + p     (whatever the angles)

so dQ/dp = I, dQ/dtheta = 0, J^-1 = [J_o^-1(Q), 0; 0, I], Q' = p', Q'' = p'' along a path, and
the FK is p = Q - r - part_offset. A rotation does not move the tool point (``sweep_radius_mm``
0). The table still turns the part: ``machine_point`` / ``part_point`` are the table's geometry
in both modes, and the part-frame tool point is ``part_point(tool_point(X), angles)``
(``tool_point_in_part``): a spiral when the angles turn while x, y, z move.

The stages past the kinematics take these coordinates through the interface (docs/machine.md "5-axis
planning"): the tool path carries the angles, the planner and the streams run in n_joints
dimensions with each axis' limits (``extra_joint_limits``), the reach check samples the arc a
rotation sweeps (``sweep_radius_mm``), and the job gives the tool's gauge length as the tool
offset (``with_tool_offset``). ``velocity_factors``, ``speed_bound_factor`` and
``workspace_cells`` are the Orthoglide's at the machine-frame tool point: true of the
translational part, and a tool speed bound only for moves at fixed table angles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import MachineFileError
from ..schema import ASSUMED_JERK_PER_S, NUMBER, STRING, VECTOR, Key, positive
from .base import Kinematics, points
from .orthoglide import KEYS as ORTHOGLIDE_KEYS
from .orthoglide import Orthoglide

LAYOUTS = {"AC": ("a", "c"), "BC": ("b", "c"), "A": ("a",)}
AXIS_OF = {"a": 0, "b": 1, "c": 2}          # the machine axis each rotary turns about (at 0)
# The offsets each layout's LinuxCNC module reads (trtfuncs.c: xyzac uses y- and z-offset,
# xyzbc x- and z-offset); any other is refused, having no effect.
OFFSETS_OF = {"AC": ("y", "z"), "BC": ("x", "z"), "A": ("y", "z")}
DEG = math.pi / 180.0


def _range_bound(name, v) -> None:
    if not v[0] < v[1]:
        raise MachineFileError(f"{name} must be [lowest, highest] with lowest < highest, got {v.tolist()}")


MODES = ("tcp", "identity")


def _mode_bound(name, v) -> None:
    if v not in MODES:
        raise MachineFileError(f"{name} must be one of {', '.join(MODES)} (LinuxCNC switchkins: M428 / "
                               f"kinstype 1 = tcp, M429 / kinstype 0 = identity), got {v!r}")


def _layout_bound(name, v) -> None:
    if v not in LAYOUTS:
        raise MachineFileError(f"{name} must be one of {', '.join(LAYOUTS)}, got {v!r}")


def _axis_keys(ax: str) -> tuple[Key, ...]:
    A = ax.upper()
    return (
        Key(f"table.{ax}_range_deg", VECTOR, f"{A} axis travel [lowest, highest] (deg)", size=2,
            bound=_range_bound, default_text=f"required when the layout has {A}"),
        Key(f"table.{ax}_velocity_deg_s", NUMBER, f"{A} axis velocity limit (deg/s)", bound=positive,
            default_text=f"required when the layout has {A}"),
        Key(f"table.{ax}_acceleration_deg_s2", NUMBER, f"{A} axis acceleration limit (deg/s^2)",
            bound=positive, default_text=f"required when the layout has {A}"),
        Key(f"table.{ax}_jerk_deg_s3", NUMBER, f"{A} axis jerk limit (deg/s^3)", bound=positive,
            default_text=f"ASSUMED: {ASSUMED_JERK_PER_S:g} x `table.{ax}_acceleration_deg_s2` per second"),
    )


TABLE_KEYS = (
    Key("table.layout", STRING, 'the rotary table on the base: "AC" (A tilts about X, then C about '
        'the table normal: LinuxCNC xyzac-trt), "BC" (B about Y, then C: xyzbc-trt) or "A" (one '
        'tilting axis: 4 axes)', bound=_layout_bound, default_text="required"),
    Key("table.mode", STRING, 'how programs address the table: "tcp" (tool centre point control: '
        'x, y, z the tool point in the part frame; LinuxCNC xyzac-trt, switchkins kinstype 1, M428) '
        'or "identity" (x, y, z the tool point in the machine frame from program zero at every angle '
        '0, the angles only turn the table: trivkins, switchkins kinstype 0, M429; what most 4-axis '
        'CAM posts write)', bound=_mode_bound, default="tcp"),
    *_axis_keys("a"), *_axis_keys("b"), *_axis_keys("c"),
    Key("table.x_rot_point_mm", NUMBER, "LinuxCNC x-rot-point: the rotation point r in the machine "
        "frame at all angles 0 (mm); the C axis passes through (x, y)", default_text="required"),
    Key("table.y_rot_point_mm", NUMBER, "LinuxCNC y-rot-point (mm)", default_text="required"),
    Key("table.z_rot_point_mm", NUMBER, "LinuxCNC z-rot-point (mm)", default_text="required"),
    Key("table.x_offset_mm", NUMBER, "LinuxCNC x-offset (BC only): the B axis passes through r + "
        "(x_offset, 0, z_offset)", default=0.0),
    Key("table.y_offset_mm", NUMBER, "LinuxCNC y-offset (AC, A): the A axis passes through r + "
        "(0, y_offset, z_offset)", default=0.0),
    Key("table.z_offset_mm", NUMBER, "LinuxCNC z-offset: the tilting axis's height above r",
        default=0.0),
    Key("table.part_offset_mm", VECTOR, "program zero on the table: its place relative to the "
        "rotation point r with all angles 0 (mm)", default=(0.0, 0.0, 0.0)),
)


@dataclass(frozen=True)
class RotaryAxis:
    """One table axis: its travel and its drive's limits (deg, s)."""
    name: str                         # "a", "b" or "c"
    range_deg: tuple[float, float]
    velocity_deg_s: float
    acceleration_deg_s2: float
    jerk_deg_s3: float | None = None  # None: ASSUMED_JERK_PER_S x the acceleration

    @property
    def jerk_limit_deg_s3(self) -> float:
        return (self.jerk_deg_s3 if self.jerk_deg_s3 is not None
                else ASSUMED_JERK_PER_S * self.acceleration_deg_s2)

    @property
    def jerk_assumed(self) -> bool:
        return self.jerk_deg_s3 is None


def _rotate(k: int, c, s, x):
    """Right-handed rotation about machine axis k by the angle of cosine c and sine s (N,), of
    vectors x (N, 3) or of matrix columns x (N, 3, m)."""
    if x.ndim == 3:
        c, s = c[:, None], s[:, None]
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    if k == 0:
        return np.stack([x0, c * x1 - s * x2, s * x1 + c * x2], axis=1)
    if k == 1:
        return np.stack([c * x0 + s * x2, x1, -s * x0 + c * x2], axis=1)
    return np.stack([c * x0 - s * x1, s * x0 + c * x1, x2], axis=1)


def _cross(k: int, x):
    """e_k x x for vectors x (N, 3)."""
    z = np.zeros_like(x[:, 0])
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    return np.stack([[z, -x2, x1], [x2, z, -x0], [-x1, x0, z]][k], axis=1)


@dataclass(frozen=True)
class OrthoglideTable(Kinematics):
    """The Orthoglide (composed, its formulas its own) and a rotary table of one or two axes on
    the base. Controlled coordinates (x, y, z, angles...); joints (rho1..3, angles...)."""
    orthoglide: Orthoglide
    layout: str
    axes: tuple[RotaryAxis, ...]
    rot_point_mm: np.ndarray            # r: x-, y-, z-rot-point
    offset_mm: np.ndarray               # d: (x-offset, y-offset, z-offset), zero where unused
    part_offset_mm: np.ndarray          # program zero relative to r at all angles 0
    part_offset_assumed: bool = False   # the file did not place the part
    mode: str = "tcp"                   # "tcp" or "identity" (module docstring)
    # the Orthoglide's controlled point relative to the tool point, machine frame (mm): the
    # tool's gauge length along the tool axis (LinuxCNC's tool-offset, which it adds to
    # z-offset); set per program by the job (``with_tool_offset``), 0 in the machine file
    tool_offset_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    name: ClassVar[str] = "orthoglide-table"
    places_part: ClassVar[bool] = True
    takes_tool_offset: ClassVar[bool] = True
    keys: ClassVar[tuple] = ORTHOGLIDE_KEYS + TABLE_KEYS

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, values: dict, given: set, preset=None) -> "OrthoglideTable":
        base = preset.orthoglide if isinstance(preset, OrthoglideTable) else preset
        orthoglide = Orthoglide.from_config(values, given, base)
        layout = values["table.layout"]
        if layout is None:
            raise MachineFileError(f"table.layout is required by the {cls.name} kinematics "
                                   f"({', '.join(LAYOUTS)})")
        axes = []
        for ax in "abc":
            names = [k.name for k in _axis_keys(ax)]
            if ax not in LAYOUTS[layout]:
                extra = [n for n in names if n in given]
                if extra:
                    raise MachineFileError(f"{extra[0]} does not apply to table.layout {layout!r} "
                                           f"(no {ax.upper()} axis)")
                continue
            for n in names[:3]:
                if n not in given:
                    raise MachineFileError(f"{n} is required for table.layout {layout!r}")
            rng, vel, acc, jerk = (values[n] for n in names)
            axes.append(RotaryAxis(ax, (float(rng[0]), float(rng[1])), vel, acc, jerk))
        for q in "xyz":
            n = f"table.{q}_rot_point_mm"
            if n not in given:
                raise MachineFileError(f"{n} is required by the {cls.name} kinematics (where the "
                                       f"table turns; LinuxCNC {q}-rot-point)")
            n = f"table.{q}_offset_mm"
            if n in given and q not in OFFSETS_OF[layout]:
                raise MachineFileError(f"{n} does not apply to table.layout {layout!r} (LinuxCNC's "
                                       f"module reads {' and '.join(o + '-offset' for o in OFFSETS_OF[layout])})")
        r = np.array([values[f"table.{q}_rot_point_mm"] for q in "xyz"], float)
        d = np.array([values[f"table.{q}_offset_mm"] for q in "xyz"], float)
        return cls(orthoglide, layout, tuple(axes), r, d, np.asarray(values["table.part_offset_mm"], float),
                   part_offset_assumed="table.part_offset_mm" not in given, mode=values["table.mode"])

    def validate(self) -> None:
        self.orthoglide.validate()
        _mode_bound("table.mode", self.mode)
        if self.layout not in LAYOUTS or tuple(a.name for a in self.axes) != LAYOUTS[self.layout]:
            raise MachineFileError(f"table.layout {self.layout!r} needs axes {LAYOUTS.get(self.layout)}, "
                                   f"got {[a.name for a in self.axes]}")
        for a in self.axes:
            _range_bound(f"table.{a.name}_range_deg", np.asarray(a.range_deg, float))
            for what in ("velocity_deg_s", "acceleration_deg_s2", "jerk_limit_deg_s3"):
                positive(f"table.{a.name}_{what.replace('_limit', '')}", getattr(a, what))

    # ------------------------------------------------------------------ names and limits
    @property
    def angle_names(self) -> tuple[str, ...]:
        return LAYOUTS[self.layout]

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return ("x", "y", "z") + self.angle_names

    @property
    def coordinate_units(self) -> tuple[str, ...]:
        return ("mm",) * 3 + ("deg",) * len(self.axes)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return Orthoglide.joint_names + self.angle_names

    @property
    def joint_units(self) -> tuple[str, ...]:
        return Orthoglide.joint_units + ("deg",) * len(self.axes)

    # The interface's names say mm; the angle entries are in degrees (joint_units).
    @property
    def joint_min_mm(self) -> np.ndarray:
        return np.concatenate([self.orthoglide.joint_min_mm, [a.range_deg[0] for a in self.axes]])

    @property
    def joint_max_mm(self) -> np.ndarray:
        return np.concatenate([self.orthoglide.joint_max_mm, [a.range_deg[1] for a in self.axes]])

    @property
    def joint_offset_mm(self) -> np.ndarray:
        return np.concatenate([self.orthoglide.joint_offset_mm, np.zeros(len(self.axes))])

    @property
    def cube_min(self) -> np.ndarray:
        return self.orthoglide.cube_min

    @property
    def cube_max(self) -> np.ndarray:
        return self.orthoglide.cube_max

    @property
    def velocity_factor_range(self):
        return self.orthoglide.velocity_factor_range

    def report_fields(self, jerk_limited: bool = True) -> dict:
        """The Orthoglide's, and the table: where program zero sits on it and each axis' limits (deg)."""
        return {**self.orthoglide.report_fields(jerk_limited), "table": {
            "layout": self.layout, "part_offset_mm": np.asarray(self.part_offset_mm, float).tolist(),
            "part_offset_assumed": bool(self.part_offset_assumed),
            "axes": {a.name: {"range_deg": list(a.range_deg), "velocity_deg_s": a.velocity_deg_s,
                              "acceleration_deg_s2": a.acceleration_deg_s2,
                              "jerk_deg_s3": a.jerk_limit_deg_s3 if jerk_limited else None,
                              "jerk_assumed": a.jerk_assumed} for a in self.axes}}}

    def design_rows(self) -> list[tuple[str, str]]:
        mode = ("identity: x, y, z in the machine frame, the angles only turn the part (LinuxCNC M429, "
                "trivkins)" if self.mode == "identity" else
                "tcp: x, y, z in the part frame (LinuxCNC M428, xyzac-trt / xyzbc-trt)")
        return self.orthoglide.design_rows() + [("table mode", mode)] + [
            (f"table {a.name.upper()} axis", f"{a.range_deg[0]:g} .. {a.range_deg[1]:g} deg, {a.velocity_deg_s:g} "
             f"deg/s, {a.acceleration_deg_s2:g} deg/s^2, jerk {a.jerk_limit_deg_s3:.4g} deg/s^3"
             + ("  (assumed)" if a.jerk_assumed else "")) for a in self.axes]

    @property
    def program_frame_text(self) -> str:
        return " (machine frame, from program zero)" if self.mode == "identity" else " (part frame)"

    def program_zero_text(self, program_origin_mm) -> str:
        return ("on the table, " + ", ".join(f"{v:.3f}" for v in self.part_offset_mm)
                + " mm from its rotation point at every angle 0 (table.part_offset_mm)")

    def joint_limit_note(self) -> str:
        return "; table axes " + ", ".join(
            f"{a.name.upper()} {a.jerk_limit_deg_s3:g} deg/s^3" + (" ASSUMED" if a.jerk_assumed else "")
            for a in self.axes)

    @property
    def speed_bound_factor(self) -> float:
        """The Orthoglide's: sound for moves at fixed table angles (|Q'| = |p'| then) only."""
        return self.orthoglide.speed_bound_factor

    @property
    def positioner(self) -> Orthoglide:
        return self.orthoglide

    def describe(self) -> dict:
        return {**self.orthoglide.describe(), "table_layout": self.layout,
                "table_axes": {a.name: {"range_deg": list(a.range_deg), "velocity_deg_s": a.velocity_deg_s,
                                        "acceleration_deg_s2": a.acceleration_deg_s2,
                                        "jerk_deg_s3": a.jerk_limit_deg_s3, "jerk_assumed": a.jerk_assumed}
                               for a in self.axes},
                "table_rot_point_mm": self.rot_point_mm.tolist(), "table_offset_mm": self.offset_mm.tolist(),
                "table_part_offset_mm": self.part_offset_mm.tolist(),
                "table_part_offset_assumed": self.part_offset_assumed, "table_mode": self.mode}

    def with_tool_offset(self, offset_mm) -> "OrthoglideTable":
        """The same machine with the Orthoglide's controlled point at ``offset_mm`` (3,) from the
        tool point (a tool's gauge length along the tool axis)."""
        from dataclasses import replace
        return replace(self, tool_offset_mm=np.asarray(offset_mm, float).reshape(3))

    @property
    def extra_joint_limits(self) -> dict:
        """The table axes' velocity, acceleration and jerk limits (deg/s, deg/s^2, deg/s^3)."""
        return {"velocity": np.array([a.velocity_deg_s for a in self.axes], float),
                "acceleration": np.array([a.acceleration_deg_s2 for a in self.axes], float),
                "jerk": np.array([a.jerk_limit_deg_s3 for a in self.axes], float),
                "jerk_assumed": any(a.jerk_assumed for a in self.axes)}

    def with_extra_limits_scaled(self, velocity: float, acceleration: float) -> "OrthoglideTable":
        from dataclasses import replace
        return replace(self, axes=tuple(replace(a, velocity_deg_s=a.velocity_deg_s * velocity,
                                                acceleration_deg_s2=a.acceleration_deg_s2 * acceleration)
                                        for a in self.axes))

    # ------------------------------------------------------------------ the body: the Orthoglide's
    @property
    def body(self):
        return self.orthoglide.body

    def body_pose(self, P, nose):
        """The Orthoglide's body at its controlled points P (machine frame): the table turns the
        part under it, which the body check handles (``checks.body``, part frame per sample)."""
        return self.orthoglide.body_pose(P, nose)

    def body_motion_bound(self, box_min, box_max) -> np.ndarray:
        return self.orthoglide.body_motion_bound(box_min, box_max)

    def sweep_radius_mm(self, X) -> np.ndarray:
        """(N,) a bound on the tool point's distance from every table axis: |w - r| + |d| (the C
        axis passes through r, the tilting axis through r + d), the radius of the machine-frame
        arc a rotation sweeps; 0 in identity mode, where a rotation does not move the tool point."""
        X = self.coordinates(X)
        if self.mode == "identity":
            return np.zeros(len(X))
        return np.linalg.norm(X[:, :3] + self.part_offset_mm, axis=1) + float(np.linalg.norm(self.offset_mm))

    # ------------------------------------------------------------------ the table's geometry
    @property
    def _tilt(self) -> int:
        return AXIS_OF[self.axes[0].name]

    @property
    def _turns(self) -> bool:
        return len(self.axes) == 2

    def _angles_rad(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(tilt, turn) angles in radians, (N,) each; the turn is 0 without a C axis."""
        t = X[:, 3] * DEG
        c = X[:, 4] * DEG if self._turns else np.zeros(len(X))
        return t, c

    def _split(self, X):
        """u = R_c (w - r), v = u - d and R_t v, with the tilt's and turn's cosines and sines."""
        t, c = self._angles_rad(X)
        ct, st, cc, sc = np.cos(t), np.sin(t), np.cos(c), np.sin(c)
        u = _rotate(2, cc, sc, X[:, :3] + self.part_offset_mm)
        Tv = _rotate(self._tilt, ct, st, u - self.offset_mm)
        return u, Tv, (ct, st, cc, sc)

    def tool_point(self, X) -> np.ndarray:
        """Machine-frame tool points Q (N, 3) of controlled coordinates X (N, 3 + k): what the
        Orthoglide must reach, and what the cube test applies to."""
        X = self.coordinates(X)
        if self.mode == "identity":
            return self._q0_identity + X[:, :3]
        _, Tv, _ = self._split(X)
        return self._q0 + Tv

    def machine_point(self, W, angles_deg) -> np.ndarray:
        """Where part-frame points W (N, 3) are in the machine frame at table angles (N, k) deg:
        the table's geometry (the TCP map), in both modes; ``part_point`` is its inverse."""
        W = points(W)
        A = np.atleast_2d(np.asarray(angles_deg, float))
        _, Tv, _ = self._split(np.concatenate([W, np.broadcast_to(A, (len(W), A.shape[1]))], axis=1))
        return self._q0 + Tv

    def tool_point_in_part(self, X) -> np.ndarray:
        """The tool point in the part frame (N, 3) at controlled coordinates X: x, y, z themselves
        under TCP, ``part_point(tool_point(X), angles)`` in identity mode."""
        X = self.coordinates(X)
        if self.mode == "tcp":
            return X[:, :3]
        return self.part_point(self.tool_point(X), X[:, 3:])

    @property
    def _q0_identity(self) -> np.ndarray:
        """Q = this + p in identity mode: r + part_offset, plus the tool offset."""
        return self.rot_point_mm + self.part_offset_mm + self.tool_offset_mm

    @property
    def _q0(self) -> np.ndarray:
        """Q = this + R_t (u - d): r + d, plus the tool offset."""
        return self.rot_point_mm + self.offset_mm + self.tool_offset_mm

    def part_point(self, Q, angles_deg) -> np.ndarray:
        """The inverse: part-frame points (N, 3) of machine-frame tool points Q (N, 3) at table
        angles (N, k) deg: w = r + R_c^T (R_t^T (Q - r - d) + d)."""
        Q = points(Q)
        A = np.atleast_2d(np.asarray(angles_deg, float))
        t = A[:, 0] * DEG
        c = A[:, 1] * DEG if self._turns else np.zeros(len(A))
        v = _rotate(self._tilt, np.cos(t), -np.sin(t), Q - self._q0)
        return _rotate(2, np.cos(c), -np.sin(c), v + self.offset_mm) - self.part_offset_mm

    def part_rotation(self, angles_deg) -> np.ndarray:
        """M (N, 3, 3) at table angles (N, k) deg: a machine-frame vector v is the part-frame
        vector M v, M = (R_t R_c)^T. M e_z is the tool axis in the part frame."""
        A = np.atleast_2d(np.asarray(angles_deg, float))
        n = len(A)
        t = A[:, 0] * DEG
        c = A[:, 1] * DEG if self._turns else np.zeros(n)
        eye = np.ascontiguousarray(np.broadcast_to(np.eye(3), (n, 3, 3)))
        return _rotate(2, np.cos(c), -np.sin(c), _rotate(self._tilt, np.cos(t), -np.sin(t), eye))

    @property
    def tilt_centre_mm(self) -> np.ndarray:
        """r + d, plus the tool offset: the machine-frame tool point is Q = this + R_t (u - d)."""
        return self._q0

    # ------------------------------------------------------------------ the interface
    def in_domain(self, X) -> np.ndarray:
        return self.orthoglide.in_domain(self.tool_point(X))

    def joints_of(self, X) -> np.ndarray:
        X = self.coordinates(X)
        return np.concatenate([self.orthoglide.joints_of(self.tool_point(X)), X[:, 3:]], axis=1)

    def ik(self, X) -> np.ndarray:
        """``Kinematics.ik`` with the tool point computed once, as ``Orthoglide.ik``: the joints
        are NaN exactly outside the domain, and only then does the interface's check run."""
        R = self.joints_of(X)
        if np.isnan(R).any():
            return super().ik(X)
        return R

    def assembles(self, R) -> np.ndarray:
        R = points(R, self.n_joints)
        return self.orthoglide.assembles(R[:, :3]) & np.all(np.isfinite(R[:, 3:]), axis=1)

    def points_of(self, R) -> np.ndarray:
        """Controlled coordinates (N, 3 + k) of joint coordinates (FK)."""
        R = points(R, self.n_joints)
        Q = self.orthoglide.points_of(R[:, :3])
        p = Q - self._q0_identity if self.mode == "identity" else self.part_point(Q, R[:, 3:])
        return np.concatenate([p, R[:, 3:]], axis=1)

    def inverse_jacobian(self, X) -> np.ndarray:
        """d joints / d controlled (N, 3 + k, 3 + k); the angle columns per degree."""
        X = self.coordinates(X)
        n, k = len(X), len(self.axes)
        if self.mode == "identity":             # J^-1 = [J_o^-1(Q), 0; 0, I]
            Jinv = np.zeros((n, 3 + k, 3 + k))
            Jinv[:, :3, :3] = self.orthoglide.inverse_jacobian(self.tool_point(X))
            idx = np.arange(3, 3 + k)
            Jinv[:, idx, idx] = 1.0
            return Jinv
        u, Tv, (ct, st, cc, sc) = self._split(X)
        Q = self._q0 + Tv
        dQ = np.empty((n, 3, 3 + k))
        eye = np.broadcast_to(np.eye(3), (n, 3, 3))
        dQ[:, :, :3] = _rotate(self._tilt, ct, st, _rotate(2, cc, sc, eye))       # R_t R_c
        dQ[:, :, 3] = _cross(self._tilt, Tv) * DEG                                # e_t x R_t (u - d)
        if self._turns:
            dQ[:, :, 4] = _rotate(self._tilt, ct, st, _cross(2, u)) * DEG          # R_t (e_z x u)
        Jinv = np.zeros((n, 3 + k, 3 + k))
        Jinv[:, :3, :] = self.orthoglide.inverse_jacobian(Q) @ dQ
        idx = np.arange(3, 3 + k)
        Jinv[:, idx, idx] = 1.0
        return Jinv

    def joint_path(self, X, dX, ddX):
        """Joints (offsets included), their first and second derivatives (N, 3 + k) along a path
        X(s), X'(s), X''(s) of controlled coordinates (the module docstring's Q', Q'')."""
        X, dX, ddX = self.coordinates(X), self.coordinates(dX), self.coordinates(ddX)
        if self.mode == "identity":             # Q' = p', Q'' = p''; the angles their own
            rho, d1, d2 = self.orthoglide.joint_path(self.tool_point(X), dX[:, :3], ddX[:, :3])
            return (np.concatenate([rho, X[:, 3:]], axis=1), np.concatenate([d1, dX[:, 3:]], axis=1),
                    np.concatenate([d2, ddX[:, 3:]], axis=1))
        u, Tv, (ct, st, cc, sc) = self._split(X)
        dt, ddt = dX[:, 3:4] * DEG, ddX[:, 3:4] * DEG
        if self._turns:
            dc, ddc = dX[:, 4:5] * DEG, ddX[:, 4:5] * DEG
        else:
            dc = ddc = np.zeros((len(X), 1))
        k = self._tilt
        Rc_dp = _rotate(2, cc, sc, dX[:, :3])
        du = Rc_dp + dc * _cross(2, u)
        ddu = (_rotate(2, cc, sc, ddX[:, :3]) + dc * _cross(2, Rc_dp) + ddc * _cross(2, u)
               + dc * _cross(2, du))
        Rt_du = _rotate(k, ct, st, du)
        dQ = Rt_du + dt * _cross(k, Tv)
        ddQ = _rotate(k, ct, st, ddu) + dt * _cross(k, Rt_du) + ddt * _cross(k, Tv) + dt * _cross(k, dQ)
        Q = self._q0 + Tv
        rho, d1, d2 = self.orthoglide.joint_path(Q, dQ, ddQ)
        return (np.concatenate([rho, X[:, 3:]], axis=1), np.concatenate([d1, dX[:, 3:]], axis=1),
                np.concatenate([d2, ddX[:, 3:]], axis=1))

    def velocity_factors(self, X) -> np.ndarray:
        """The Orthoglide's psi at the tool point (its translational part's factors)."""
        return self.orthoglide.velocity_factors(self.tool_point(X))

    def extra_flags(self, X, psi=None) -> np.ndarray:
        return self.orthoglide.extra_flags(self.tool_point(X), psi)

    def joint_range(self, box_min, box_max) -> tuple[np.ndarray, np.ndarray]:
        """Over a box of machine-frame tool points (3,): the Orthoglide's exact range, and each
        table axis over its travel (the box does not fix the angles)."""
        lo, hi = self.orthoglide.joint_range(box_min, box_max)
        return (np.concatenate([lo, [a.range_deg[0] for a in self.axes]]),
                np.concatenate([hi, [a.range_deg[1] for a in self.axes]]))

    def workspace_cells(self, psi: bool = True):
        """The tool point's workspace in the machine frame: the Orthoglide's (no angle enters)."""
        return self.orthoglide.workspace_cells(psi)
