"""The frame maps, written once: rs274's program frame <-> the absolute frame of the canonical
records <-> the machine frame, and the gauge length each motion's tool adds along the tool axis.

- **program -> absolute** (LinuxCNC's canon layer): ``absolute = R(rot) (p + g92) + g5x + tlo``,
  R the G10 L2 R rotation about z, g92 the G92/G52 offset, g5x the G5x origin, tlo the tool length
  offset. The records keep the G5x origin and the rotated G92/G52 offset together as
  ``work_offset`` (``work_offset``), so from them the map is ``R p + work_offset + tlo``.
- **tool tip -> machine** (the machine file's ``[program]``): a tool tip point p (absolute minus
  the tool length offset) is the controlled point ``P = origin + R p + gauge * tool_axis``.

Points are given as columns (x, y, z: floats or equal-length arrays) so the interpreters' per-line
code and the vectorised stages call the same arithmetic.
"""
from __future__ import annotations

import math

import numpy as np

_ZERO = (0.0, 0.0, 0.0)


def at_machine(p) -> str:
    """A machine-frame point as the findings, the summary and the stream headers name it:
    ``machine (x, y, z) mm``, to the micrometre."""
    return "machine (" + ", ".join(f"{v:.3f}" for v in p) + ") mm"


def xy_rotation(deg):
    """(cos, sin) of a rotation about z in degrees; exactly (1, 0) when there is none (no
    rounding of unrotated coordinate systems). ``deg`` a float or an array."""
    if deg.__class__ is float:      # the interpreter's case, four times a line: no np.ndim
        if deg == 0.0:
            return 1.0, 0.0
        a = math.radians(deg)
        return math.cos(a), math.sin(a)
    if np.ndim(deg):
        a = np.radians(deg)
        return np.cos(a), np.sin(a)
    if deg == 0.0:
        return 1.0, 0.0
    a = math.radians(deg)
    return math.cos(a), math.sin(a)


def work_offset(g5x, rot, g92=_ZERO):
    """Program zero in the absolute frame: the G5x origin plus the rotated G92/G52 offset, mm
    (``rot`` is ``xy_rotation``'s (cos, sin))."""
    c, s = rot
    return (c * g92[0] - s * g92[1] + g5x[0], s * g92[0] + c * g92[1] + g5x[1], g92[2] + g5x[2])


def to_absolute(x, y, z, g5x, rot, tlo, g92=_ZERO):
    """rs274 program coordinates -> absolute (canonical) coordinates, mm; with ``g92`` zero,
    ``g5x`` may be a record's whole ``work_offset``."""
    c, s = rot
    x, y, z = x + g92[0], y + g92[1], z + g92[2]
    return (c * x - s * y + g5x[0] + tlo[0], s * x + c * y + g5x[1] + tlo[1], z + g5x[2] + tlo[2])


def to_program(x, y, z, g5x, rot, tlo, g92=_ZERO):
    """Absolute (canonical) coordinates -> rs274 program coordinates, mm (``to_absolute``'s inverse)."""
    c, s = rot
    x, y, z = x - tlo[0] - g5x[0], y - tlo[1] - g5x[1], z - tlo[2] - g5x[2]
    return (c * x + s * y - g92[0], -s * x + c * y - g92[1], z - g92[2])


def records_to_program(points_mm: np.ndarray, motions: np.ndarray) -> np.ndarray:
    """(N,3) absolute points of ``motions`` (one record each) in rs274's program frame, mm."""
    d = np.asarray(points_mm, dtype=float) - motions["work_offset"] - motions["tool_offset"]
    deg = motions["xy_rotation_deg"]
    if not deg.any():        # unrotated: the offsets only (a rotation by 0 would turn -0.0 into 0.0)
        return d
    x, y, z = to_program(d[:, 0], d[:, 1], d[:, 2], _ZERO, xy_rotation(deg), _ZERO)
    return np.column_stack([x, y, z])


def tip_to_machine(p_tip, origin, rotation, gauge_mm, tool_axis) -> np.ndarray:
    """Tool tip points (N,3) (absolute minus the tool length offset) -> controlled points in the
    machine frame: origin + R p + gauge along the tool axis (``gauge_mm`` scalar or (N,))."""
    g = np.asarray(gauge_mm, float)
    P = origin + p_tip @ rotation.T
    return P + (g[..., None] if g.ndim else g) * tool_axis


def machine_to_tip(P, origin, rotation, gauge_mm, tool_axis) -> np.ndarray:
    """``tip_to_machine``'s inverse."""
    g = np.asarray(gauge_mm, float)
    P = P - (g[..., None] if g.ndim else g) * tool_axis
    return (P - origin) @ rotation


def origin_placing(p_tip, P_machine, rotation) -> np.ndarray:
    """The program origin that puts tool tip point ``p_tip`` at machine point ``P_machine``."""
    return np.asarray(P_machine, float) - rotation @ np.asarray(p_tip, float)


def gauge_lengths(tools, gauge_of) -> np.ndarray:
    """Per element of ``tools`` (tool numbers, one per motion or segment) its gauge length, mm:
    ``gauge_of(number)`` once per distinct tool (a machine's ``gauge_length`` or a table)."""
    tools = np.asarray(tools)
    g = np.zeros(len(tools))
    for t in np.unique(tools):
        g[tools == t] = gauge_of(int(t))
    return g
