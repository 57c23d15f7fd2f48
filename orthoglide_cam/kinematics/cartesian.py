"""The serial PPP machine: joint i moves the tool along machine axis i (rho = P + offset).

The machine the Orthoglide paper compares with: J = I, every velocity factor is 1, the IK domain is
all of space and the workspace is the box of the strokes. Built with the same cube as an
Orthoglide (``same_cube_as``, the ``cartesian`` preset) it shares that machine's frame and program
origin, so a program runs at the same machine coordinates on both.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import MachineFileError
from .base import Kinematics, points

OUTSIDE_CELL, BOUNDARY_CELL, INSIDE_CELL = 0, 1, 2     # workspace.OUTSIDE / BOUNDARY / INSIDE


@dataclass(frozen=True)
class CartesianCells:
    """The workspace octree's bounds for a box-shaped workspace: exact per cell."""
    box_min_mm: np.ndarray
    box_max_mm: np.ndarray
    psi_bounded: bool = True              # psi is 1 everywhere: within any bounds

    def relaxed(self, stroke_mm: float, psi_relative: float) -> "CartesianCells":
        return CartesianCells(self.box_min_mm - stroke_mm, self.box_max_mm + stroke_mm, self.psi_bounded)

    def root_box(self) -> tuple[np.ndarray, float]:
        side = float(np.max(self.box_max_mm - self.box_min_mm))
        return self.box_min_mm - 1e-9 * side, side * (1 + 2e-9)

    def classify_boxes(self, box_min, box_max) -> np.ndarray:
        lo, hi = np.atleast_2d(np.asarray(box_min, float)), np.atleast_2d(np.asarray(box_max, float))
        inside = np.all((lo >= self.box_min_mm) & (hi <= self.box_max_mm), axis=1)
        outside = np.any((hi < self.box_min_mm) | (lo > self.box_max_mm), axis=1)
        status = np.full(len(lo), BOUNDARY_CELL, dtype=np.int8)
        status[inside] = INSIDE_CELL
        status[outside] = OUTSIDE_CELL
        return status

    def reachable(self, P) -> np.ndarray:
        P = points(P)
        return np.all((P >= self.box_min_mm) & (P <= self.box_max_mm), axis=1)


@dataclass(frozen=True)
class Cartesian(Kinematics):
    """Three orthogonal serial prismatic joints; the workspace is the strokes' box (minus offset)."""
    joint_min_mm: np.ndarray
    joint_max_mm: np.ndarray
    joint_offset_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))

    name: ClassVar[str] = "cartesian"
    joint_names: ClassVar[tuple[str, ...]] = ("x", "y", "z")
    joint_units: ClassVar[tuple[str, ...]] = ("mm", "mm", "mm")

    @classmethod
    def with_cube(cls, cube_min, cube_max) -> "Cartesian":
        """Strokes equal to the cube (joint zero at machine zero)."""
        return cls(np.asarray(cube_min, float).copy(), np.asarray(cube_max, float).copy())

    @classmethod
    def same_cube_as(cls, other: Kinematics) -> "Cartesian":
        return cls.with_cube(other.cube_min, other.cube_max)

    @classmethod
    def from_config(cls, values: dict, given: set, preset=None) -> "Cartesian":
        """The preset's cube (the prototype's by default), scaled about machine zero to
        ``design.cube_side_mm`` when given; ``joints.stroke_*_mm`` set the box directly."""
        lo, hi = np.asarray(preset.cube_min, float), np.asarray(preset.cube_max, float)
        if "design.cube_side_mm" in given:
            scale = values["design.cube_side_mm"] / float(np.max(hi - lo))
            lo, hi = lo * scale, hi * scale
        offset = values["joints.offset_mm"]
        jmin = values["joints.stroke_min_mm"] if "joints.stroke_min_mm" in given else lo + offset
        jmax = values["joints.stroke_max_mm"] if "joints.stroke_max_mm" in given else hi + offset
        return cls(np.asarray(jmin, float), np.asarray(jmax, float), offset)

    def validate(self) -> None:
        if np.any(self.joint_min_mm >= self.joint_max_mm):
            raise MachineFileError("joint strokes must satisfy stroke_min_mm < stroke_max_mm, got "
                                   f"{self.joint_min_mm.tolist()} .. {self.joint_max_mm.tolist()}")

    @property
    def cube_min(self) -> np.ndarray:
        return self.joint_min_mm - self.joint_offset_mm

    @property
    def cube_max(self) -> np.ndarray:
        return self.joint_max_mm - self.joint_offset_mm

    @property
    def speed_bound_factor(self) -> float:
        return 1.0                      # |rho_i'| = |P'_i| <= |P'|

    def describe(self) -> dict:
        return {"cube_side_mm": float(np.max(self.cube_max - self.cube_min))}

    def in_domain(self, P) -> np.ndarray:
        return np.ones(len(points(P)), dtype=bool)

    def joints_of(self, P) -> np.ndarray:
        return points(P) + self.joint_offset_mm

    def assembles(self, R) -> np.ndarray:
        return np.all(np.isfinite(points(R)), axis=1)

    def points_of(self, R) -> np.ndarray:
        return points(R) - self.joint_offset_mm

    def inverse_jacobian(self, P) -> np.ndarray:
        return np.broadcast_to(np.eye(3), (len(points(P)), 3, 3)).copy()

    def joint_path(self, P, dP, ddP):
        return points(P) + self.joint_offset_mm, points(dP).copy(), points(ddP).copy()

    def velocity_factors(self, P) -> np.ndarray:
        return np.ones((len(points(P)), 3))

    def joint_range(self, box_min, box_max) -> tuple[np.ndarray, np.ndarray]:
        return (np.asarray(box_min, float) + self.joint_offset_mm,
                np.asarray(box_max, float) + self.joint_offset_mm)

    def workspace_cells(self, psi: bool = True) -> CartesianCells:
        return CartesianCells(self.cube_min.astype(float), self.cube_max.astype(float), psi)
