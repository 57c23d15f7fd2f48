"""The interface every kinematics implements, and the reach flags all of them share.

A kinematics maps the controlled point P (machine frame, mm, (N, 3) arrays) to joint coordinates
and back, and answers what the planner, the checks and the reports ask of the mechanism: the joint
path and its first two derivatives along a tool path, J^-1, the velocity factors, where a point
is reachable and why not, and a few sound per-cell bounds for the workspace octree. Like a Klipper
kinematics module, it is chosen by name in the machine file; no other stage knows its formulas.

Subclasses are frozen dataclasses holding the mechanism's design (strokes, offsets, the prescribed
workspace box, geometry) and implement the methods marked "to implement". The number of joints is
``len(joint_names)``, not fixed at 3.

Controlled coordinates: by default the three of P (``coordinate_names`` x, y, z, mm). A kinematics
with more (a rotary table's angles: ``table.py``) declares them in ``coordinate_names`` /
``coordinate_units``; its methods then take (N, n_coordinates) arrays wherever the 3-D ones take
P, and ``tool_point`` gives the machine-frame point the tool must reach (what the cube test
applies to; P itself for the 3-D kinematics).
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np

from ..errors import UnreachableError

# Reasons a point can fail, as bit flags so one array says everything about every point.
OK = 0
OUTSIDE_IK_DOMAIN = 1   # the inverse kinematics has no solution there (e.g. a leg cannot reach)
OUTSIDE_STROKE = 2      # a joint coordinate leaves [stroke_min, stroke_max]
OUTSIDE_CUBE = 4        # the point leaves the prescribed workspace cube
PSI_OUT_OF_BOUNDS = 8   # a velocity factor leaves the machine's psi bounds

REASON_TEXT = {
    OUTSIDE_IK_DOMAIN: "outside the reachable domain (a leg cannot reach)",
    OUTSIDE_STROKE: "a joint leaves its stroke",
    OUTSIDE_CUBE: "outside the workspace cube",
    PSI_OUT_OF_BOUNDS: "velocity factor outside its bounds",
}


def points(P, n: int = 3) -> np.ndarray:
    """(N, n) float array from one point or many (n = 3: points; more: controlled coordinates)."""
    P = np.asarray(P, dtype=float)
    if P.ndim == 1:
        P = P[None, :]
    if P.shape[-1] != n:
        raise ValueError(f"expected points of shape (N, {n}), got {P.shape}")
    return P


class Kinematics:
    """One mechanism. Instance attributes every subclass provides (mm, machine frame):
    ``joint_min_mm``, ``joint_max_mm``, ``joint_offset_mm`` (n_joints,) and the prescribed
    workspace box ``cube_min``, ``cube_max`` (3,)."""

    name: ClassVar[str] = ""                        # the registry name (machine file's `kinematics`)
    joint_names: ClassVar[tuple[str, ...]] = ()
    joint_units: ClassVar[tuple[str, ...]] = ()
    coordinate_names: ClassVar[tuple[str, ...]] = ("x", "y", "z")   # what a program controls
    coordinate_units: ClassVar[tuple[str, ...]] = ("mm", "mm", "mm")
    keys: ClassVar[tuple] = ()                      # machine-file keys only this kinematics reads
    # The program's coordinates are the part frame this kinematics places (a rotary table under
    # the part): program zero, the program frame and --origin do not apply, the kinematics'
    # own geometry puts the part on the machine.
    places_part: ClassVar[bool] = False
    # Where the kinematics places the part is an assumption (no placement in the machine file):
    # an error resting on it is a warning.
    part_offset_assumed: ClassVar[bool] = False
    # The kinematics takes the tool's gauge length as its own tool offset (``with_tool_offset``,
    # one per program), instead of the job's frame map.
    takes_tool_offset: ClassVar[bool] = False
    # How findings name the frame of a program's x, y, z when the kinematics places the part.
    program_frame_text: ClassVar[str] = ""

    # ------------------------------------------------------------------ to implement
    @classmethod
    def from_config(cls, values: dict, given: set, preset: "Kinematics | None") -> "Kinematics":
        """Build from the machine file's values (``config.read``: every key, defaults filled in;
        ``given``: the keys the file sets), starting from a preset's kinematics when the file
        names one. Raises MachineFileError."""
        raise NotImplementedError

    def in_domain(self, P) -> np.ndarray:
        """(N,) bool: where the inverse kinematics has a solution."""
        raise NotImplementedError

    def joints_of(self, P) -> np.ndarray:
        """Joint coordinates (N, n_joints), offsets included, of points inside the domain."""
        raise NotImplementedError

    def assembles(self, R) -> np.ndarray:
        """(N,) bool: where joint coordinates (offsets included) give a point."""
        raise NotImplementedError

    def points_of(self, R) -> np.ndarray:
        """Machine-frame points (N, 3) of joint coordinates that assemble."""
        raise NotImplementedError

    def inverse_jacobian(self, P) -> np.ndarray:
        """J^-1 (N, n_joints, n_coordinates): joint rates = J^-1 @ tool velocity."""
        raise NotImplementedError

    def joint_path(self, P, dP, ddP):
        """rho (offsets included), rho' and rho'' (N, n_joints) along a path given P(s), P'(s),
        P''(s) (N, n_coordinates): rho' = J^-1 P', rho'' = J^-1 P'' + (d J^-1 / ds) P'."""
        raise NotImplementedError

    def compiled_joint_path(self, P, dP, ddP):
        """``joint_path`` by a compiled kernel where the machine has one (the same bits: TOPP-RA's
        windows read every gridpoint's); ``joint_path`` itself by default."""
        return self.joint_path(P, dP, ddP)

    def joint_acceleration(self, P, dP, ddP, sd, sdd, compiled: bool = False) -> np.ndarray:
        """Joint acceleration rho'' sdot^2 + rho' sddot (N, n_joints) of a path moving at sdot
        ``sd`` and sddot ``sdd`` (N,) through P(s), P'(s), P''(s) (``joint_path``'s). A machine
        with a compiled form uses it when ``compiled`` (the same bits: the jerk filter's width
        search reads millions of these a plan)."""
        _, r1, r2 = self.joint_path(P, dP, ddP)
        return r2 * (sd * sd)[:, None] + r1 * sdd[:, None]

    def velocity_factors(self, P) -> np.ndarray:
        """psi_1 >= psi_2 >= psi_3 (N, 3): the singular values of J (tool speed per joint speed)."""
        raise NotImplementedError

    @property
    def speed_bound_factor(self) -> float:
        """A tool speed of this factor times a joint speed limit v keeps every joint within v
        everywhere the machine may go (|rho_i'| <= |J^-1 P'| <= |P'| / psi_min): the planner's
        conservative tool speed and acceleration bound from the joint limits."""
        raise NotImplementedError

    @property
    def velocity_factor_range(self) -> tuple[float, float] | None:
        """Bounds the velocity factors must keep inside the workspace (None: none)."""
        return None

    def extra_flags(self, P, psi=None) -> np.ndarray:
        """Further reach flags (int8, (N,)) for points inside the domain, e.g. PSI_OUT_OF_BOUNDS;
        ``psi``: their ``velocity_factors`` when the caller has them."""
        return np.zeros(len(P), dtype=np.int8)

    def joint_range(self, box_min, box_max) -> tuple[np.ndarray, np.ndarray]:
        """Exact lowest and highest joint coordinates (offsets included) over an axis-aligned box;
        MachineFileError when part of the box is out of reach."""
        raise NotImplementedError

    # The moving body's dimensions (``kinematics.body.BodyGeometry``), None where the kinematics
    # has no model of its body (the body check and the obstacle workspace then say so).
    body = None

    def body_pose(self, P, nose):
        """The moving body's solids (``kinematics.body.BodyPose``) at machine-frame controlled
        points P (N, 3) with the spindle's gauge line at ``nose`` (N, 3); None when the kinematics
        has no model of its body (the body check then says so)."""
        return None

    def body_motion_bound(self, box_min, box_max) -> np.ndarray:
        """The most any point of the body moves per mm the controlled point moves, over each box
        (N,) (the obstacle workspace's cell bound); only where ``body_pose`` is not None."""
        raise NotImplementedError(f"the {self.name} kinematics has no model of its body")

    def workspace_cells(self, psi: bool = True):
        """Sound per-cell bounds for the workspace octree (``workspace.py``): an object with
        ``classify_boxes(lo, hi)`` (INSIDE / OUTSIDE / BOUNDARY per box from bounds over the whole
        box), ``reachable(P)`` (the pointwise test), ``root_box()`` (a cube holding every reachable
        point), ``relaxed(stroke_mm, psi_relative)`` and ``psi_bounded``."""
        raise NotImplementedError(f"the {self.name} kinematics has no workspace bounds")

    def describe(self) -> dict:
        """Figures of the design for summaries (JSON-ready, mm)."""
        return {}

    def report_fields(self, jerk_limited: bool = True) -> dict:
        """The design figures a job's JSON report carries in its ``machine`` section (JSON-ready;
        documented in docs/reference.md). ``jerk_limited``: whether the stream honours the jerk
        limits (a limit the stream does not honour is reported as None)."""
        return {}

    def design_rows(self) -> list[tuple[str, str]]:
        """(label, text) rows of the design that the machine command, the job report and the
        machine page show, in that order, after the kinematics' name."""
        return []

    def program_zero_text(self, program_origin_mm) -> str | None:
        """Where program zero is, as a setpoint header says it when the kinematics places the
        part (None: the job's program zero in the machine frame, ``program_origin_mm``)."""
        return None

    def joint_limit_note(self) -> str:
        """Words on the joints' limits beyond the drives' three, for the stream finding
        ("; table axes A 1e+04 deg/s^3 ..."); empty when there are none."""
        return ""

    def with_tool_offset(self, offset_mm) -> "Kinematics":
        """The mechanism with its controlled point at ``offset_mm`` (3,) from the tool point,
        when the kinematics takes the tool's gauge length itself (a table machine, as LinuxCNC's
        tool offset); itself when the job's frame map carries the gauge length instead."""
        return self

    def validate(self) -> None:
        """Raise MachineFileError for a design that cannot work."""

    @property
    def extra_joint_limits(self) -> dict:
        """Limits of the joints beyond the drives' three (a rotary table's axes, in their own
        units): ``velocity``, ``acceleration``, ``jerk`` (n_joints - 3,) and ``jerk_assumed``."""
        z = np.zeros(0)
        return {"velocity": z, "acceleration": z, "jerk": z, "jerk_assumed": False}

    def with_extra_limits_scaled(self, velocity: float, acceleration: float) -> "Kinematics":
        """The same mechanism with the further joints' velocity and acceleration limits times
        these factors (the jerk stage's derating; itself when there are none)."""
        return self

    def sweep_radius_mm(self, X) -> np.ndarray:
        """(N,) a bound on the tool point's distance from every rotary axis at controlled
        coordinates X: a rotation by theta rad moves the tool point at most this x theta in the
        machine frame, along an arc of at most this radius (0: no rotary coordinates)."""
        return np.zeros(len(self.coordinates(X)))

    # ------------------------------------------------------------------ provided
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_coordinates(self) -> int:
        return len(self.coordinate_names)

    def coordinates(self, X) -> np.ndarray:
        """(N, n_coordinates) float array of controlled coordinates from one or many."""
        return points(X, self.n_coordinates)

    @property
    def positioner(self) -> "Kinematics":
        """The mechanism that places the tool point in the machine frame, as a 3-D kinematics:
        itself here; a rotary table's kinematics returns the machine under its table. What is
        about the tool point's workspace alone (octree, psi maps, the cube's joint range) asks it."""
        return self

    def tool_point(self, X) -> np.ndarray:
        """Machine-frame points (N, 3) the tool must reach for controlled coordinates X: X itself
        when the controlled coordinates are P."""
        return points(X)

    def ik(self, P) -> np.ndarray:
        """Joint coordinates (N, n_joints); raises ``UnreachableError`` naming the first points
        outside the domain instead of returning NaN."""
        P = self.coordinates(P)
        ok = self.in_domain(P)
        if not np.all(ok):
            bad = np.flatnonzero(~ok)
            raise UnreachableError(
                f"{len(bad)} point(s) outside the reachable domain, first at "
                f"{np.array2string(P[bad[0]], precision=3)} mm (index {bad[0]})", indices=bad)
        return self.joints_of(P)

    def compiled_ik(self, P) -> np.ndarray:
        """``ik`` by a compiled kernel where the machine has one (the same bits: the setpoint
        writers take millions of these); ``ik`` itself by default."""
        return self.ik(P)

    def fk(self, R) -> np.ndarray:
        """Controlled coordinates (N, n_coordinates; machine-frame points for the 3-D kinematics)
        from joint coordinates; raises ``UnreachableError``."""
        R = np.atleast_2d(np.asarray(R, float))
        ok = self.assembles(R)
        if not np.all(ok):
            bad = np.flatnonzero(~ok)
            raise UnreachableError(f"{len(bad)} joint position(s) do not assemble, first "
                                   f"{np.array2string(R[bad[0]], precision=3)}", indices=bad)
        return self.points_of(R)

    def jacobian(self, P) -> np.ndarray:
        """J = (J^-1)^-1 (N, n, n): tool velocity = J @ joint rates (square kinematics)."""
        return np.linalg.inv(self.inverse_jacobian(P))

    def condition_number(self, P) -> np.ndarray:
        """kappa = sigma_max / sigma_min of J (the same for J^-1), (N,)."""
        psi = self.velocity_factors(P)
        return psi[:, 0] / psi[:, 2]

    def joint_rate_amplification(self, P, direction) -> np.ndarray:
        """|J^-1 u| for a unit direction u (3,) or (N, 3): joint speed per unit tool speed."""
        P = self.coordinates(P)
        u = np.broadcast_to(np.asarray(direction, dtype=float), P.shape)
        u = u / np.linalg.norm(u, axis=1, keepdims=True)
        return np.linalg.norm(np.einsum("nij,nj->ni", self.inverse_jacobian(P), u), axis=1)

    def reachability(self, P, cube_tolerance_mm: float = 1e-6, psi=None) -> np.ndarray:
        """Bit flags per machine-frame point (OUTSIDE_*, PSI_OUT_OF_BOUNDS); 0 means fine. With
        more controlled coordinates than P, the cube test applies to ``tool_point``. ``psi``: the
        ``velocity_factors`` of the points inside the domain (``in_domain``), when the caller
        computed them already (the reach check reports them too)."""
        P = self.coordinates(P)
        flags = np.zeros(len(P), dtype=np.int8)
        dom = self.in_domain(P)
        flags[~dom] |= OUTSIDE_IK_DOMAIN
        T = self.tool_point(P)
        outside_cube = np.any((T < self.cube_min - cube_tolerance_mm) |
                              (T > self.cube_max + cube_tolerance_mm), axis=1)
        flags[outside_cube] |= OUTSIDE_CUBE
        if np.any(dom):
            Pd = P[dom]
            rho = self.joints_of(Pd)
            stroke = np.any((rho < self.joint_min_mm - cube_tolerance_mm) |
                            (rho > self.joint_max_mm + cube_tolerance_mm), axis=1)
            sub = self.extra_flags(Pd, psi)
            sub[stroke] |= OUTSIDE_STROKE
            flags[dom] |= sub
        return flags

    def cube_margin(self, P) -> np.ndarray:
        """Signed distance (mm) from the tool point to the nearest cube face; < 0 outside."""
        T = self.tool_point(P)
        return np.min(np.minimum(T - self.cube_min, self.cube_max - T), axis=1)
