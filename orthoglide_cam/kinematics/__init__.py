"""Kinematics as plug-ins, chosen by name (the machine file's ``[machine] kinematics``).

Every kinematics implements ``base.Kinematics``; ``Machine`` holds one and every stage reaches the
mechanism through it. A new kinematics is one new module (a ``Kinematics`` subclass, plus the
machine-file keys only it reads) and one entry in ``REGISTRY`` (or ``register`` at run time).
"""
from __future__ import annotations

from .base import (OK, OUTSIDE_CUBE, OUTSIDE_IK_DOMAIN, OUTSIDE_STROKE, PSI_OUT_OF_BOUNDS,
                   REASON_TEXT, Kinematics, points)
from .cartesian import Cartesian
from .orthoglide import Orthoglide
from .table import OrthoglideTable

_points = points

REGISTRY: dict[str, type[Kinematics]] = {
    "orthoglide": Orthoglide,
    "cartesian": Cartesian,
    "orthoglide-table": OrthoglideTable,
}


def register(cls: type[Kinematics], name: str | None = None) -> type[Kinematics]:
    """Add a kinematics under ``name`` (default ``cls.name``); usable as a class decorator."""
    REGISTRY[name or cls.name] = cls
    return cls


def get(name: str) -> type[Kinematics]:
    if name not in REGISTRY:
        from ..errors import MachineFileError
        raise MachineFileError(f"unknown kinematics {name!r} (known: {', '.join(REGISTRY)})")
    return REGISTRY[name]


def names() -> tuple[str, ...]:
    return tuple(REGISTRY)


__all__ = ["OK", "OUTSIDE_CUBE", "OUTSIDE_IK_DOMAIN", "OUTSIDE_STROKE", "PSI_OUT_OF_BOUNDS",
           "REASON_TEXT", "Kinematics", "Orthoglide", "Cartesian", "OrthoglideTable", "REGISTRY", "register", "get",
           "names", "points"]
