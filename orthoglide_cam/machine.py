"""The machine: its kinematics (the mechanism and its design), its drives' limits, and the job's
settings (program frame, planning, tools, stock), read from a machine file through the schema.

``Machine`` composes the three: ``kinematics`` (a ``kinematics.Kinematics``, chosen by the machine
file's ``[machine] kinematics``: the Orthoglide by default), ``drives`` (joint velocity, acceleration
and jerk limits) and ``settings`` (``JobSettings``). Every machine-file key is declared once
(``machine_keys``: name, type, default, bound, doc; kinematics-specific keys in their module) and
read, checked and documented from that declaration. ``Machine.ik`` and the other kinematics
methods delegate to ``machine.kinematics``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np
# scipy is imported where it is used: it costs ~0.5 s of every command's start-up

from .path import frames
from . import kinematics as kin
from . import schema
from .errors import MachineFileError
from .kinematics import Cartesian, Kinematics, Orthoglide
from .kinematics.orthoglide import Design, cube_joint_range, derive_design  # noqa: F401 (the API's)
from .schema import ASSUMED_JERK_PER_S, NUMBER, STRING, TABLES, VECTOR, Key

# Assumptions, not published figures: no source we could check gives the prototype's actuator
# speed and acceleration. Linear-motor PKM of this size commonly run 1 m/s and 1 g.
ASSUMED_JOINT_VELOCITY_MM_S = 1000.0
ASSUMED_JOINT_ACCELERATION_MM_S2 = 10000.0
DEFAULT_SERVO_RATE_HZ = 1000.0
SERVO_RATE_RANGE_HZ = (1.0, 1e6)   # machine file and --rate alike: beyond, no drive's servo loop


def _servo_rate_bound(name, v) -> None:
    lo, hi = SERVO_RATE_RANGE_HZ
    if not (lo <= v <= hi):   # also NaN
        raise MachineFileError(f"{name} must be in [{lo:g}, {hi:g}] Hz, got {v:g}")
DEFAULT_BLEND_TOLERANCE_MM = 0.01
DEFAULT_MAX_RAMP_ANGLE_DEG = 5.0

TOOL_SHAPES = ("flat", "ball", "bull", "vee", "drill")   # drill: cylinder with a conical point
DRILL_TIP_ANGLE_DEG = 118.0   # a twist drill's point, when a drill is given without its angle


# ------------------------------------------------------------------------------------------ tools
@dataclass(frozen=True)
class Tool:
    """A cutter as the stock simulation and the gauge-length frame need it (mm)."""
    number: int
    shape: str = "flat"                 # flat, ball, bull, vee
    diameter_mm: float = 6.0
    corner_radius_mm: float = 0.0       # bull nose only
    tip_angle_deg: float = 90.0         # vee and drill: included angle (a drill is usually 118)
    flute_length_mm: float = 20.0
    gauge_length_mm: float = 0.0        # controlled point P = tip + gauge along the tool axis
    shank_diameter_mm: float | None = None
    holder_diameter_mm: float | None = None
    holder_length_mm: float = 0.0
    stick_out_mm: float | None = None   # tip to holder face; default flute length + 10 mm

    def validate(self, where: str = "tool") -> "Tool":
        if self.shape not in TOOL_SHAPES:
            raise MachineFileError(f"{where}: shape must be one of {', '.join(TOOL_SHAPES)}, "
                                   f"got {self.shape!r}")
        for name in ("diameter_mm", "flute_length_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise MachineFileError(f"{where}: {name} must be > 0, got {v}")
        if self.shape == "bull" and not (0 < self.corner_radius_mm <= self.diameter_mm / 2):
            raise MachineFileError(f"{where}: corner_radius_mm must be in (0, diameter/2]")
        if self.shape in ("vee", "drill") and not (0 < self.tip_angle_deg < 180):
            raise MachineFileError(f"{where}: tip_angle_deg must be in (0, 180)")
        if not math.isfinite(self.gauge_length_mm) or self.gauge_length_mm < 0:
            raise MachineFileError(f"{where}: gauge_length_mm must be >= 0")
        for name in ("holder_length_mm", "stick_out_mm"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise MachineFileError(f"{where}: {name} must be >= 0, got {v}")
        for name in ("shank_diameter_mm", "holder_diameter_mm"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise MachineFileError(f"{where}: {name} must be > 0, got {v}")
        return self


# ---------------------------------------------------------------------------------- the parts
@dataclass(frozen=True)
class Drives:
    """What the actuators can do, per joint."""
    joint_velocity_mm_s: np.ndarray
    joint_acceleration_mm_s2: np.ndarray
    joint_jerk_mm_s3: np.ndarray | None = None    # None: ASSUMED_JERK_PER_S x the acceleration
    limits_assumed: bool = True                   # velocity/acceleration are our assumptions

    @classmethod
    def assumed(cls) -> "Drives":
        return cls(np.full(3, ASSUMED_JOINT_VELOCITY_MM_S), np.full(3, ASSUMED_JOINT_ACCELERATION_MM_S2))


@dataclass(frozen=True)
class JobSettings:
    """Where programs sit in the machine and how they are planned, tooled and stocked."""
    origin_mm: np.ndarray | None = None           # program origin in the machine frame
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    tool_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    servo_rate_hz: float = DEFAULT_SERVO_RATE_HZ
    blend_tolerance_mm: float = DEFAULT_BLEND_TOLERANCE_MM
    cartesian_acceleration_mm_s2: float | None = None
    max_ramp_angle_deg: float = DEFAULT_MAX_RAMP_ANGLE_DEG
    tools: dict = field(default_factory=dict)     # number -> Tool
    stock_box_mm: np.ndarray | None = None        # program frame, (6,)
    fixture_box_mm: np.ndarray | None = None      # program frame, (6,): what holds the part


# ------------------------------------------------------------------------------- the schema
def _stock_box(name, v) -> None:
    if np.any(v[:3] >= v[3:]):
        raise MachineFileError(f"{name} must be [xmin, ymin, zmin, xmax, ymax, zmax] with min < max")


MACHINE_KEYS = (
    Key("machine.name", STRING, "the machine's name in reports",
        default_text='"Orthoglide (machine file)" (the kinematics\' title)'),
    Key("machine.preset", STRING, 'start from a built-in machine: "prototype" ([0.5, 2]), "paper" '
        '([1/3, 3]) or "cartesian" (a PPP machine with the prototype\'s cube)'),
    Key("machine.kinematics", STRING, 'the mechanism: "orthoglide", "cartesian" (the serial PPP '
        'machine: joint i = tool coordinate i, its workspace the strokes\' box) or "orthoglide-table" '
        '(the Orthoglide with a rotary table on the base, [table]; programs run in 5 axes)',
        default_text="the preset's, else orthoglide", bound=schema.one_of(kin.names)),
    Key("design.cube_side_mm", NUMBER, "side of the prescribed workspace cube (cartesian: scales the "
        "preset's cube about machine zero)", default=200.0, default_text="200 (or the preset's)"),
    Key("joints.stroke_min_mm", VECTOR, "lowest joint coordinates (cartesian: with stroke_max_mm, "
        "the workspace box plus offset)", default_text="derived: what the cube needs"),
    Key("joints.stroke_max_mm", VECTOR, "highest joint coordinates", default_text="derived: what the cube needs"),
    Key("joints.velocity_mm_s", VECTOR, "joint velocity limits (ASSUMED defaults: put your drives' here)",
        default=(ASSUMED_JOINT_VELOCITY_MM_S,) * 3, bound=schema.positive, attr="joint_velocity_mm_s"),
    Key("joints.acceleration_mm_s2", VECTOR, "joint acceleration limits (ASSUMED defaults)",
        default=(ASSUMED_JOINT_ACCELERATION_MM_S2,) * 3, bound=schema.positive,
        attr="joint_acceleration_mm_s2"),
    Key("joints.jerk_mm_s3", VECTOR, "joint jerk limits the stream honours and is checked against "
        "(STREAM_WITHIN_LIMITS); the assumed default is said wherever it shows (--no-jerk-limit: none)",
        default_text=f"ASSUMED: {ASSUMED_JERK_PER_S:g} x `joints.acceleration_mm_s2` per second", bound=schema.positive, attr="joint_jerk_mm_s3"),
    Key("joints.offset_mm", VECTOR, "constant added to every joint coordinate (platform/encoder offsets)",
        default=(0.0, 0.0, 0.0)),
    Key("program.origin_mm", VECTOR, "program zero in the machine frame (stated: the workspace checks rest on it; "
        "not stated, a program that does not fit at the cube centre is placed where it fits, ORIGIN_ASSUMED)",
        default_text="the cube centre",
        attr="origin_mm"),
    Key("program.rotation_deg", VECTOR, "program frame rotation (x, y, z Euler angles, degrees)",
        default=(0.0, 0.0, 0.0)),
    Key("program.tool_axis", VECTOR, "controlled point P = tool tip + gauge length along this axis",
        default=(0.0, 0.0, 1.0), bound=schema.nonzero_vector, attr="tool_axis"),
    Key("planning.servo_rate_hz", NUMBER, "setpoint rate (--rate overrides it)",
        default=DEFAULT_SERVO_RATE_HZ, bound=_servo_rate_bound, attr="servo_rate_hz"),
    Key("planning.blend_tolerance_mm", NUMBER, "G64 without P: how far a corner blend may leave the corner",
        default=DEFAULT_BLEND_TOLERANCE_MM, bound=schema.positive, attr="blend_tolerance_mm"),
    Key("planning.cartesian_acceleration_mm_s2", NUMBER, "optional limit on the tool tip's "
        "acceleration per axis", bound=schema.positive, attr="cartesian_acceleration_mm_s2"),
    Key("planning.max_ramp_angle_deg", NUMBER, "steeper plunges of a flat end mill into material are warned",
        default=DEFAULT_MAX_RAMP_ANGLE_DEG, bound=schema.in_range(0, 90), attr="max_ramp_angle_deg"),
    Key("stock.box_mm", VECTOR, "stock box in the program frame: xmin, ymin, zmin, xmax, ymax, zmax",
        size=6, bound=_stock_box, attr="stock_box_mm"),
    Key("stock.fixture_box_mm", VECTOR, "the fixture holding the part (a box under it, say), in the "
        "program frame: xmin, ymin, zmin, xmax, ymax, zmax; it must stay inside the cube like the "
        "stock (on a table machine at every table orientation the program visits)",
        size=6, bound=_stock_box, attr="fixture_box_mm"),
    Key("tools", TABLES, "the tool table: [[tools]] tables with the keys of `Tool` (number, shape, "
        "diameter_mm, ...)", default_text="none"),
)


def machine_keys() -> tuple[tuple[Key, ...], dict[str, str]]:
    """Every machine-file key in file order (the machine's own, each registered kinematics' next
    to its section), and the kinematics owning each kinematics-specific key (comma-separated when
    several declare it, e.g. orthoglide-table reads the Orthoglide's own)."""
    keys, owner = list(MACHINE_KEYS), {}
    for name, kcls in kin.REGISTRY.items():
        for k in kcls.keys:
            if any(k.name == m.name for m in MACHINE_KEYS):
                continue
            if k.name in owner:
                owner[k.name] += f", {name}"
                continue
            owner[k.name] = name
            last = max((i for i, m in enumerate(keys) if m.section == k.section), default=len(keys) - 1)
            keys.insert(last + 1, k)
    return tuple(keys), owner


def keys_markdown() -> str:
    """The table of machine-file keys in docs/reference.md."""
    keys, owner = machine_keys()
    return schema.markdown_table(
        [replace(k, doc=f"{k.doc} ({owner[k.name]} only)") if k.name in owner else k for k in keys])


# ---------------------------------------------------------------------------------------- machine
def _part(part: str, name: str) -> property:
    return property(lambda self: getattr(getattr(self, part), name),
                    doc=f"``{part}.{name}``")


@dataclass(frozen=True, init=False)
class Machine:
    """A machine: its kinematics, its drives and the job settings.

    Frames: the machine frame is the kinematics' (the Orthoglide's origin is its isotropic point).
    A program point p maps to P = origin + R p (+ gauge length along the tool axis for the
    selected tool).

    The parts' values read under their long-standing names (``machine.tools``,
    ``machine.joint_velocity_mm_s``, ...), and the constructor, ``replace`` and
    ``dataclasses.replace`` take them by those names too (``machine.replace(servo_rate_hz=2000)``).
    """
    name: str
    kinematics: Kinematics
    drives: Drives
    settings: JobSettings
    source: str

    def __init__(self, name: str, kinematics: Kinematics, drives: Drives | None = None,
                 settings: JobSettings | None = None, source: str = "built-in", **values):
        parts = {"kinematics": kinematics, "drives": drives or Drives.assumed(),
                 "settings": settings or JobSettings()}
        changes = {p: {} for p in parts}
        for k, v in values.items():
            for p, obj in parts.items():
                if k in {f.name for f in fields(obj)}:
                    changes[p][k] = v
                    break
            else:
                raise TypeError(f"Machine has no value {k!r}")
        for p, ch in changes.items():
            object.__setattr__(self, p, replace(parts[p], **ch) if ch else parts[p])
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "source", source)

    def replace(self, **changes) -> "Machine":
        """A copy with values changed by name, whichever part holds them (e.g. ``tools``,
        ``servo_rate_hz``, ``joint_jerk_mm_s3``, ``joint_offset_mm``); not validated."""
        return replace(self, **changes)

    joint_velocity_mm_s = _part("drives", "joint_velocity_mm_s")
    joint_acceleration_mm_s2 = _part("drives", "joint_acceleration_mm_s2")
    joint_jerk_mm_s3 = _part("drives", "joint_jerk_mm_s3")
    limits_assumed = _part("drives", "limits_assumed")
    origin_mm = _part("settings", "origin_mm")
    rotation = _part("settings", "rotation")
    tool_axis = _part("settings", "tool_axis")
    servo_rate_hz = _part("settings", "servo_rate_hz")
    blend_tolerance_mm = _part("settings", "blend_tolerance_mm")
    cartesian_acceleration_mm_s2 = _part("settings", "cartesian_acceleration_mm_s2")
    max_ramp_angle_deg = _part("settings", "max_ramp_angle_deg")
    tools = _part("settings", "tools")
    stock_box_mm = _part("settings", "stock_box_mm")
    fixture_box_mm = _part("settings", "fixture_box_mm")
    joint_min_mm = _part("kinematics", "joint_min_mm")
    joint_max_mm = _part("kinematics", "joint_max_mm")
    joint_offset_mm = _part("kinematics", "joint_offset_mm")
    cube_min = _part("kinematics", "cube_min")
    cube_max = _part("kinematics", "cube_max")
    joint_min = joint_min_mm
    joint_max = joint_max_mm

    @property
    def jerk_limit_mm_s3(self) -> np.ndarray:
        """(3,) joint jerk limits the stream honours: the machine file's, else the assumption
        ASSUMED_JERK_PER_S x the acceleration limit."""
        if self.joint_jerk_mm_s3 is not None:
            return np.broadcast_to(np.asarray(self.joint_jerk_mm_s3, float), (3,)).copy()
        return ASSUMED_JERK_PER_S * np.asarray(self.joint_acceleration_mm_s2, float)

    @property
    def jerk_assumed(self) -> bool:
        return self.joint_jerk_mm_s3 is None

    # Every joint's limits, in its own units (``kinematics.joint_units``): the drives' three (mm)
    # and the kinematics' further joints (a rotary table's axes, deg): what the planner, the
    # stream checks and the stream headers use per joint.
    @property
    def joint_velocity_limits(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.joint_velocity_mm_s, float),
                               self.kinematics.extra_joint_limits["velocity"]])

    @property
    def joint_acceleration_limits(self) -> np.ndarray:
        return np.concatenate([np.asarray(self.joint_acceleration_mm_s2, float),
                               self.kinematics.extra_joint_limits["acceleration"]])

    @property
    def joint_jerk_limits(self) -> np.ndarray:
        return np.concatenate([self.jerk_limit_mm_s3, self.kinematics.extra_joint_limits["jerk"]])

    @property
    def joint_jerk_assumed(self) -> bool:
        """Whether any joint's jerk limit is an assumption."""
        return self.jerk_assumed or bool(self.kinematics.extra_joint_limits["jerk_assumed"])

    def with_limits_scaled(self, velocity: float, acceleration: float) -> "Machine":
        """Every joint's velocity and acceleration limits times these factors (the jerk stage
        derates the limits TOPP-RA plans with)."""
        m = self.replace(joint_velocity_mm_s=np.asarray(self.joint_velocity_mm_s, float) * velocity,
                         joint_acceleration_mm_s2=np.asarray(self.joint_acceleration_mm_s2, float) * acceleration)
        k = m.kinematics.with_extra_limits_scaled(velocity, acceleration)
        return m if k is m.kinematics else m.replace(kinematics=k)

    def for_tool_length(self, gauge_length_mm: float) -> "Machine":
        """The machine with its controlled point at the tool's gauge length along the tool axis
        from the tool point, where the kinematics takes the tool offset (a table machine); itself
        where the frame map carries the gauge length (``to_machine``)."""
        k = self.kinematics.with_tool_offset(float(gauge_length_mm) * np.asarray(self.tool_axis, float))
        return self if k is self.kinematics else self.replace(kinematics=k)

    # ----------------------------------------------------------------- constructors
    @classmethod
    def from_design(cls, cube_side_mm: float = 200.0, psi_range=(0.5, 2.0),
                    name: str | None = None, **overrides) -> "Machine":
        """An Orthoglide derived from a cube side and psi bounds, with the assumed drives."""
        k = Orthoglide.from_design(derive_design(cube_side_mm, psi_range))
        lo, hi = k.velocity_factor_range
        m = cls(name=name or f"Orthoglide {cube_side_mm:g} mm cube, psi in [{lo:.4g}, {hi:.4g}]",
                kinematics=k)
        m = m.replace(**overrides) if overrides else m
        return m.validated()

    @classmethod
    def default(cls) -> "Machine":
        """The built prototype: 200 mm cube, psi in [0.5, 2], L = 300 (sqrt 6 - sqrt 2)."""
        return cls.from_design(200.0, (0.5, 2.0), name="Orthoglide prototype (200 mm cube, psi [0.5, 2])")

    @classmethod
    def paper(cls) -> "Machine":
        """The paper's section 3.3 bounds, 1/3 <= psi <= 3, on the same 200 mm cube."""
        return cls.from_design(200.0, (1.0 / 3.0, 3.0), name="Orthoglide, paper 3.3 (200 mm cube, psi [1/3, 3])")

    @classmethod
    def cartesian(cls, like: "Machine | None" = None) -> "Machine":
        """The serial PPP machine with the cube, frame, drives and settings of ``like`` (default
        the prototype): the machine the paper compares the Orthoglide with."""
        name = ("Cartesian PPP (the prototype's 200 mm cube and joint limits)" if like is None
                else f"Cartesian PPP with the cube and joint limits of {like.name}")
        like = like or cls.default()
        return replace(like, name=name,
                       kinematics=Cartesian.same_cube_as(like.kinematics)).validated()

    PRESETS = ("prototype", "default", "paper", "cartesian")

    @classmethod
    def preset(cls, name: str) -> "Machine":
        presets = {"prototype": cls.default, "default": cls.default, "paper": cls.paper,
                   "cartesian": cls.cartesian}
        if name not in presets:
            raise MachineFileError(f"unknown machine preset {name!r} (known: {', '.join(presets)})")
        return presets[name]()

    @classmethod
    def from_toml(cls, path) -> "Machine":
        import tomllib   # here, not at the top: only machine files need it, and start-up counts
        from pathlib import Path
        from .inputs import read_bytes
        path = Path(path)
        try:
            raw = read_bytes(path, "machine file", error=MachineFileError)    # a regular file, bounded
        except OSError as e:
            raise MachineFileError(f"cannot read machine file: {e.strerror}", file=str(path)) from None
        try:
            # a UTF-8 byte order mark (Windows editors write one) is no TOML statement: skipped,
            # as in a program
            data = tomllib.loads(raw.decode("utf-8-sig"))
        except UnicodeDecodeError:
            raise MachineFileError("machine file is not UTF-8 text", file=str(path)) from None
        except RecursionError:       # tomllib recurses once per level of [ or {
            raise MachineFileError("not valid TOML: arrays or inline tables nested too deeply",
                                   file=str(path)) from None
        except tomllib.TOMLDecodeError as e:
            import re
            m = re.search(r"at line (\d+)", str(e))
            raise MachineFileError(f"not valid TOML: {e}", file=str(path),
                                   line=int(m.group(1)) if m else None) from None
        try:
            return cls.from_dict(data, source=str(path))
        except MachineFileError as e:
            e.file = e.file or str(path)
            raise

    @classmethod
    def from_dict(cls, data: dict, source: str = "dict") -> "Machine":
        keys, owner = machine_keys()
        v, given = schema.read(data, keys)
        base = cls.preset(v["machine.preset"]) if v["machine.preset"] is not None else cls.default()
        kcls = kin.get(v["machine.kinematics"] or base.kinematics.name)
        own = {k.name for k in kcls.keys}
        for k in keys:
            if k.name in given and k.name in owner and k.name not in own:
                raise MachineFileError(f"{k.name} applies to the {' and '.join(owner[k.name].split(', '))} kinematics, "
                                       f"not to {kcls.name}")
        kinematics = kcls.from_config(v, given, base.kinematics)
        drives = Drives(v["joints.velocity_mm_s"], v["joints.acceleration_mm_s2"], v["joints.jerk_mm_s3"],
                        limits_assumed=not ("joints.velocity_mm_s" in given and "joints.acceleration_mm_s2" in given))
        tools = {}
        for i, t in enumerate(v["tools"] or []):
            where = f"tools[{i}]"
            if not isinstance(t, dict):
                raise MachineFileError(f"{where} must be a table")
            tool = check_tool_size(tool_from_dict(t, where), kinematics.cube_max - kinematics.cube_min,
                                   f"{where} (T{t['number']})")
            if tool.number in tools:    # the later one would silently replace the first
                raise MachineFileError(f"{where}: tool number {tool.number} is given twice")
            tools[tool.number] = tool
        from scipy.spatial.transform import Rotation
        settings = JobSettings(
            rotation=Rotation.from_euler("xyz", v["program.rotation_deg"], degrees=True).as_matrix(),
            tools=tools, **{k.attr: v[k.name] for k in keys
                            if k.attr in {f.name for f in fields(JobSettings)}})
        name = v["machine.name"] or f"{kcls.name.capitalize()} (machine file)"
        return cls(name, kinematics, drives, settings, source).validated()

    def validated(self) -> "Machine":
        """Every key's bound on the values it sets, then the kinematics' own checks."""
        keys, _ = machine_keys()
        for k in keys:
            if k.attr is not None:
                k.check(getattr(self, k.attr))
        self.kinematics.validate()
        return self.replace(tool_axis=self.tool_axis / np.linalg.norm(self.tool_axis))

    def check_runs_programs(self) -> None:
        """MachineFileError when a stage cannot take this machine's controlled coordinates. The
        job runs tables of one or two axes (``kinematics.places_part``): the tool path, the retiming, the
        reach check and the streams take the angles; a kinematics controlling anything else is
        refused here, before any stage could misread its coordinates."""
        k = self.kinematics
        if k.n_coordinates != 3 and (tuple(k.coordinate_names[:3]) != ("x", "y", "z")
                                     or k.n_coordinates != k.n_joints):
            raise MachineFileError(
                f"the {k.name} kinematics controls {', '.join(k.coordinate_names)}: programs cannot "
                "run on it", file=self.source if self.source not in ("built-in", "dict") else None)

    # ----------------------------------------------------------------- geometry
    @property
    def cube_centre(self) -> np.ndarray:
        return 0.5 * (self.cube_min + self.cube_max)

    @property
    def program_origin(self) -> np.ndarray:
        """Program zero in the machine frame; the cube centre unless the file says otherwise."""
        return self.cube_centre if self.origin_mm is None else np.asarray(self.origin_mm, float)

    def with_origin(self, origin_mm) -> "Machine":
        return self.replace(origin_mm=np.asarray(origin_mm, float))

    def gauge_length(self, tool_number: int | None) -> float:
        t = self.tools.get(tool_number) if tool_number is not None else None
        return t.gauge_length_mm if t is not None else 0.0

    def to_machine(self, p_program, gauge_length_mm=0.0) -> np.ndarray:
        """Program-frame tool-tip points (N, 3) -> controlled point P in the machine frame.
        ``gauge_length_mm`` may be a scalar or (N,) per point. Where the kinematics places the part (``places_part``)
        the controlled x, y, z are the tool tip in the part frame itself: the kinematics places
        the part (``table.part_offset_mm``, the pivots) and the gauge length
        (``for_tool_length``), so the points come back unchanged."""
        if self.kinematics.places_part:
            return np.array(kin._points(p_program), float)
        return frames.tip_to_machine(kin._points(p_program), self.program_origin, self.rotation, gauge_length_mm, self.tool_axis)

    def to_program(self, P_machine, gauge_length_mm=0.0) -> np.ndarray:
        """Inverse of ``to_machine``."""
        if self.kinematics.places_part:
            return np.array(kin._points(P_machine), float)
        return frames.machine_to_tip(kin._points(P_machine), self.program_origin, self.rotation, gauge_length_mm, self.tool_axis)

    # ----------------------------------------------------------------- kinematics (delegates)
    def ik(self, P) -> np.ndarray:
        """Joint coordinates (N, n_joints) of machine-frame points; raises ``UnreachableError``
        naming the first points outside the IK domain instead of returning NaN."""
        return self.kinematics.ik(P)

    def fk(self, R) -> np.ndarray:
        """Machine-frame points (N, 3) from joint coordinates (the Orthoglide: working assembly mode)."""
        return self.kinematics.fk(R)

    def inverse_jacobian(self, P) -> np.ndarray:
        return self.kinematics.inverse_jacobian(P)

    def jacobian(self, P) -> np.ndarray:
        return self.kinematics.jacobian(P)

    def velocity_factors(self, P) -> np.ndarray:
        return self.kinematics.velocity_factors(P)

    def condition_number(self, P) -> np.ndarray:
        return self.kinematics.condition_number(P)

    def joint_path(self, P, dP, ddP, compiled: bool = False):
        """rho (with offsets), rho', rho'' along a machine-frame path (``Kinematics.joint_path``;
        ``compiled``: ``Kinematics.compiled_joint_path``, the same bits)."""
        if compiled:
            return self.kinematics.compiled_joint_path(P, dP, ddP)
        return self.kinematics.joint_path(P, dP, ddP)

    def reachability(self, P, cube_tolerance_mm: float = 1e-6, psi=None) -> np.ndarray:
        """Bit flags per machine-frame point (kinematics.OUTSIDE_*); 0 means fine. ``psi``: the
        velocity factors at the points inside the domain, when computed already."""
        return self.kinematics.reachability(P, cube_tolerance_mm, psi)

    def cube_margin(self, P) -> np.ndarray:
        """Signed distance (mm) from machine-frame points to the nearest cube face; < 0 outside."""
        return self.kinematics.cube_margin(P)

    def psi_range_over_cube(self, n: int = 41) -> tuple[float, float]:
        g = np.linspace(0.0, 1.0, n)
        X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
        P = self.cube_min + np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1) * (self.cube_max - self.cube_min)
        psi = self.kinematics.positioner.velocity_factors(P)     # machine-frame points
        return float(psi[:, 2].min()), float(psi[:, 0].max())

    def summary(self) -> dict:
        lo, hi = self.psi_range_over_cube()
        return {
            "name": self.name,
            "source": self.source,
            "kinematics": self.kinematics.name,
            **self.kinematics.describe(),
            "cube_min_mm": self.cube_min.tolist(),
            "cube_max_mm": self.cube_max.tolist(),
            "cube_centre_mm": self.cube_centre.tolist(),
            "joint_names": list(self.kinematics.joint_names),
            "joint_min_mm": self.joint_min_mm.tolist(),
            "joint_max_mm": self.joint_max_mm.tolist(),
            "joint_velocity_mm_s": self.joint_velocity_mm_s.tolist(),
            "joint_acceleration_mm_s2": self.joint_acceleration_mm_s2.tolist(),
            "joint_jerk_mm_s3": self.jerk_limit_mm_s3.tolist(),
            "jerk_limit_assumed": self.jerk_assumed,
            "limits_assumed": self.limits_assumed,
            "origin_mm": self.program_origin.tolist(),
            "psi_over_cube": [lo, hi],
            "servo_rate_hz": self.servo_rate_hz,
        }


def tool_from_dict(t: dict, where: str = "tool") -> Tool:
    known = {f for f in Tool.__dataclass_fields__}
    unknown = set(t) - known
    if unknown:
        raise MachineFileError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    if "number" not in t:
        raise MachineFileError(f"{where}: missing key 'number'")
    kw = {}
    for k, v in t.items():
        if k == "number":
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise MachineFileError(f"{where}.number must be a non-negative integer, got {v!r}")
        elif k == "shape":
            if not isinstance(v, str):
                raise MachineFileError(f"{where}.shape must be a string, got {v!r}")
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise MachineFileError(f"{where}.{k} must be a number, got {v!r}")
            v = float(v)
        kw[k] = v
    if kw.get("shape") == "drill":
        kw.setdefault("tip_angle_deg", DRILL_TIP_ANGLE_DEG)
    return Tool(**kw).validate(f"{where} (T{kw['number']})")


MIN_TOOL_DIAMETER_MM = 0.01     # the finest micro end mills are 0.01-0.05 mm
TOOL_LENGTH_CUBES = 2.0         # a tool's lengths: at most this many times the cube's side


def check_tool_size(tool: Tool, cube_span_mm, where: str = "tool", lengths: bool = True) -> Tool:
    """A tool sized for the machine (``cube_span_mm``: its workspace box's sides): the cutter's
    diameter in [MIN_TOOL_DIAMETER_MM, the cube's side] and, with ``lengths`` (where they were
    given, not derived from the diameter), its flutes, stick-out and holder in [MIN_TOOL_DIAMETER_MM,
    TOOL_LENGTH_CUBES x the side], its shank and holder no wider than that. Beyond, the figure is
    a typing or unit error, not a cutter this machine can hold: a 1e7 mm end mill, a 1e8 mm flute
    length or a 1e-300 mm diameter were simulated (removing nothing) and judged OK."""
    side = check_tool_diameter(tool.diameter_mm, cube_span_mm, where)
    if not lengths:
        return tool
    most = TOOL_LENGTH_CUBES * side
    for name in ("flute_length_mm", "stick_out_mm", "holder_length_mm", "shank_diameter_mm", "holder_diameter_mm"):
        v = getattr(tool, name)
        low = 0.0 if name in ("stick_out_mm", "holder_length_mm") else MIN_TOOL_DIAMETER_MM
        if v is not None and not (low <= v <= most):
            raise MachineFileError(f"{where}: {name} {v:g} mm is outside [{low:g}, {most:g}] mm "
                                   f"({TOOL_LENGTH_CUBES:g} x the machine's {side:g} mm cube side)")
    return tool


def check_tool_diameter(diameter_mm: float, cube_span_mm, where: str = "tool") -> float:
    """``check_tool_size`` of the cutter's diameter alone; returns the cube's side (mm)."""
    side = float(np.max(cube_span_mm))
    if not (MIN_TOOL_DIAMETER_MM <= diameter_mm <= side):
        raise MachineFileError(f"{where}: diameter {diameter_mm:g} mm is outside [{MIN_TOOL_DIAMETER_MM:g}, "
                               f"{side:g}] mm (at most the machine's cube side)")
    return side
