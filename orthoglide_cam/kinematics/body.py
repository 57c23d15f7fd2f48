"""The Orthoglide's moving body as solids: its legs' bars, carriages, platform and spindle housing.

The kinematics reduces each leg to one segment of length L from the controlled point P to the
carriage point B_i = rho_i e_i. The real leg is a parallelogram: two bars of diameter ``bar_diameter``
``bar_spacing`` apart, from the platform's joint to the carriage's. Because the platform only
translates, the real leg is the kinematic one moved by a constant: it starts at the platform's face
centre C + (a/2) e_i (C the platform centre, a the platform's side) and runs along the kinematic leg
vector B_i - P; the bars lie at +-spacing/2 along the leg's fixed spacing axis u_i (the axis of the
parallelogram's end joints, which the parallelogram keeps fixed: that is what keeps the platform from
turning). The carriage is a box centred on the carriage's joint. The platform centre C is
``spindle_length`` above the spindle's gauge line along the tool axis, and the spindle housing is a
cylinder of ``spindle_diameter`` from the gauge line up to C (drawn as the square prism round it).

Every part is a capsule (segment + radius: the bars) or a box of fixed orientation (the platform
translates, the carriages slide), so a pose is a few arrays. Defaults are the prototype's
proportions as far as published figures go (L = 310.6 mm, 200 mm cube): none of them is a published
dimension, so every default is ASSUMED and a body collision resting on one is a warning.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MachineFileError
from ..schema import NUMBER, STRING, VECTOR, Key, positive

AXES = "xyz"


def _spacing_axes(name, v) -> None:
    if (len(v) != 3 or any(c not in AXES for c in v) or len(set(v)) != 3
            or any(v[i] == AXES[i] for i in range(3))):
        raise MachineFileError(f"{name} must name, for legs x, y and z in turn, the axis each leg's bars "
                               f"are spaced along: three different letters of xyz, none its own leg's "
                               f"(\"yzx\" or \"zxy\"), got {v!r}")


GEOMETRY_KEYS = (
    Key("body.bar_diameter_mm", NUMBER, "diameter of each parallelogram bar (ASSUMED default)",
        default=16.0, bound=positive),
    Key("body.bar_spacing_mm", NUMBER, "distance between the axes of a leg's two bars (ASSUMED default)",
        default=60.0, bound=positive),
    Key("body.bar_spacing_axes", STRING, "for legs x, y, z in turn, the machine axis its two bars are "
        "spaced along (the axis of the parallelogram's end joints; ASSUMED default)", default="yzx",
        bound=_spacing_axes),
    Key("body.platform_size_mm", NUMBER, "side of the platform, a cube whose face centres carry the legs "
        "(ASSUMED default)", default=80.0, bound=positive),
    Key("body.spindle_diameter_mm", NUMBER, "diameter of the spindle housing (ASSUMED default)",
        default=70.0, bound=positive),
    Key("body.spindle_length_mm", NUMBER, "from the spindle's gauge line (where tool lengths are measured "
        "from) up the tool axis to the platform centre (ASSUMED default)", default=120.0, bound=positive),
    Key("body.carriage_size_mm", VECTOR, "each carriage's box: along its rail, along its bars' spacing, "
        "across both (ASSUMED default)", default=(120.0, 100.0, 50.0), bound=positive),
)
TABLE_KEY = Key("body.table_z_mm", NUMBER, "machine-frame z of the table top the fixture and stock stand on; "
                "no part of the machine may go below it", default_text="ASSUMED: under the fixture, else the stock")
KEYS = GEOMETRY_KEYS + (TABLE_KEY,)


@dataclass(frozen=True)
class BodyGeometry:
    """The solids of the moving body (mm), and which dimensions are assumed (not in the machine file)."""
    bar_diameter_mm: float = 16.0
    bar_spacing_mm: float = 60.0
    bar_spacing_axes: str = "yzx"
    platform_size_mm: float = 80.0
    spindle_diameter_mm: float = 70.0
    spindle_length_mm: float = 120.0
    carriage_size_mm: tuple = (120.0, 100.0, 50.0)
    table_z_mm: float | None = None
    assumed: tuple = tuple(k.name for k in GEOMETRY_KEYS)   # geometry keys the file does not set

    @classmethod
    def from_config(cls, values: dict, given: set) -> "BodyGeometry":
        return cls(values["body.bar_diameter_mm"], values["body.bar_spacing_mm"], values["body.bar_spacing_axes"],
                   values["body.platform_size_mm"], values["body.spindle_diameter_mm"],
                   values["body.spindle_length_mm"], tuple(np.asarray(values["body.carriage_size_mm"], float)),
                   values.get("body.table_z_mm"), tuple(k.name for k in GEOMETRY_KEYS if k.name not in given))

    def spacing_axis(self, leg: int) -> np.ndarray:
        return np.eye(3)[AXES.index(self.bar_spacing_axes[leg])]


@dataclass(frozen=True)
class BodyPose:
    """The moving body at N poses, machine frame (mm). Capsules: segment a->b and radius (the bars);
    boxes: centre and half sizes along the machine axes (orientation never changes: the platform
    translates, the carriages slide). ``capsule_leg`` is the leg a bar belongs to (0, 1, 2)."""
    capsule_a: np.ndarray        # (N, C, 3)
    capsule_b: np.ndarray        # (N, C, 3)
    capsule_radius_mm: np.ndarray  # (C,)
    capsule_names: tuple
    capsule_leg: np.ndarray      # (C,)
    box_centre: np.ndarray       # (N, K, 3)
    box_half_mm: np.ndarray      # (K, 3)
    box_names: tuple

    @property
    def parts(self) -> tuple:
        return self.capsule_names + self.box_names


def pose(geometry: BodyGeometry, P, nose, legs) -> BodyPose:
    """The body where the controlled point is P (N, 3), the spindle's gauge line at ``nose`` (N, 3)
    and the kinematic leg vectors B_i - P are ``legs`` (N, 3, 3), with the tool axis along +z
    (the machine frame's, which is where the spindle's housing and platform are drawn)."""
    P, nose, legs = np.asarray(P, float), np.asarray(nose, float), np.asarray(legs, float)
    g = geometry
    n = len(P)
    up = np.array([0.0, 0.0, 1.0])
    C = nose + g.spindle_length_mm * up
    half_a = g.platform_size_mm / 2.0
    ca, cb, names, leg_of = [], [], [], []
    box_c, box_h, box_names = [], [], []
    for i, ax in enumerate(AXES):
        e = np.eye(3)[i]
        u = g.spacing_axis(i)
        joint = C + half_a * e                        # platform end of the leg's centre line
        for k, sgn in enumerate((-1.0, 1.0)):
            a = joint + sgn * 0.5 * g.bar_spacing_mm * u
            ca.append(a)
            cb.append(a + legs[:, i])
            names.append(f"leg {ax} bar {k + 1}")
            leg_of.append(i)
        w = np.cross(e, u)
        half = 0.5 * np.abs(g.carriage_size_mm[0] * e + g.carriage_size_mm[1] * u + g.carriage_size_mm[2] * w)
        box_c.append(joint + legs[:, i])
        box_h.append(half)
        box_names.append(f"carriage {ax}")
    box_c.append(C)
    box_h.append(np.full(3, half_a))
    box_names.append("platform")
    r = g.spindle_diameter_mm / 2.0
    box_c.append(nose + 0.5 * g.spindle_length_mm * up)
    box_h.append(np.array([r, r, 0.5 * g.spindle_length_mm]))
    box_names.append("spindle housing")
    return BodyPose(np.stack(ca, axis=1).reshape(n, -1, 3), np.stack(cb, axis=1).reshape(n, -1, 3),
                    np.full(len(names), g.bar_diameter_mm / 2.0), tuple(names), np.array(leg_of),
                    np.stack(box_c, axis=1).reshape(n, -1, 3), np.array(box_h), tuple(box_names))
