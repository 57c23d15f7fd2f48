"""Where a part on the rotary table can be machined: the part-frame region whose tool points lie
in the workspace cube, at one table orientation or at every orientation of the axes' travel.

At fixed angles the table kinematics' tool point is affine in the part point, Q = M p + q (M a
rotation: ``kinematics/table.py``), so the part-frame image of the cube is the cube turned back,
and the largest axis-aligned box centred on program zero that maps inside it is a small linear
problem: each corner sign vector sigma of the box p0 + h sigma must satisfy
cube_min <= Q0 + h M sigma <= cube_max, so h <= (cube_max - Q0)_i / (M sigma)_i where that is
positive and h <= (cube_min - Q0)_i / (M sigma)_i where it is negative. Over an axis's travel the
orientations are sampled (``ANGLE_STEP_DEG``), so the region common to all of them is a sampled
bound (at most the true one's size, since more orientations can only shrink it).

The machine page reads ``orientation_rows`` and ``part_sections``; nothing here is a check of a
program (``reach.py`` checks programs).
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

ANGLE_STEP_DEG = 5.0          # orientation sampling over an axis's travel (region common to all)
SIGNS = np.array(list(product((-1.0, 1.0), repeat=3)))   # (8, 3) corner sign vectors


@dataclass(frozen=True)
class Orientation:
    label: str
    angles_deg: tuple[float, ...]


def named_orientations(kin) -> list[Orientation]:
    """Orientations a machinist asks about: all angles 0, each end of the tilt's travel, a
    quarter tilt each way when the travel allows it, and a quarter turn of C."""
    tilt = kin.axes[0]
    k = len(kin.axes)
    rest = (0.0,) * (k - 1)
    out = [Orientation("all angles 0", (0.0,) * k)]
    lo, hi = tilt.range_deg
    for v in sorted({lo, hi, -90.0, 90.0, 45.0, -45.0}):
        if lo <= v <= hi and v != 0.0:
            out.append(Orientation(f"{tilt.name.upper()} = {v:g}", (v, *rest)))
    if k == 2:
        c = kin.axes[1]
        if c.range_deg[0] <= 90.0 <= c.range_deg[1]:
            out.append(Orientation(f"{c.name.upper()} = 90", (0.0, 90.0)))
    return out


def affine_map(kin, angles_deg) -> tuple[np.ndarray, np.ndarray]:
    """(M, q) with tool point Q = M p + q at these angles (M (3, 3), q (3,)), from the kinematics'
    own ``tool_point`` at p = 0 and the unit vectors (exact: the map is affine at fixed angles)."""
    a = np.asarray(angles_deg, float)
    X = np.zeros((4, 3 + len(a)))
    X[1:, :3] = np.eye(3)
    X[:, 3:] = a
    Q = kin.tool_point(X)
    return (Q[1:] - Q[0]).T, Q[0]


def centred_cube_half_side(kin, angles_deg, cube_min, cube_max, centre=(0.0, 0.0, 0.0)) -> float:
    """Largest h such that the part-frame cube centre +- h (every corner, hence the whole convex
    box) has its tool points inside the workspace cube at these angles; < 0 when the centre itself
    is outside (then its distance outside, as a negative number)."""
    M, q = affine_map(kin, angles_deg)
    Q0 = M @ np.asarray(centre, float) + q
    if np.any(Q0 < cube_min) or np.any(Q0 > cube_max):
        return -float(np.max(np.maximum(cube_min - Q0, Q0 - cube_max)))
    d = SIGNS @ M.T                                   # (8, 3): M sigma per corner
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(d > 1e-15, (cube_max - Q0) / d, np.inf)
        dn = np.where(d < -1e-15, (cube_min - Q0) / d, np.inf)
    return float(min(up.min(), dn.min()))


def travel_samples(kin, step_deg: float = ANGLE_STEP_DEG) -> np.ndarray:
    """(n, k) orientations over the product of the axes' travels (a turning axis over at most one
    turn: its region repeats every 360 deg)."""
    grids = []
    for ax in kin.axes:
        lo, hi = ax.range_deg
        if ax.name == "c" and hi - lo >= 360.0:
            lo, hi = 0.0, 360.0
        n = max(2, int(np.ceil((hi - lo) / step_deg)) + 1)
        grids.append(np.linspace(lo, hi, n))
    return np.array(list(product(*grids)))


def orientation_rows(machine) -> list[tuple[str, str]]:
    """Machine-page rows: per named orientation, program zero in the machine frame and the largest
    part-frame cube about program zero that the machine can reach; then the same over every
    orientation of the travel (sampled)."""
    kin = machine.kinematics
    lo, hi = machine.cube_min, machine.cube_max
    rows = []
    for o in named_orientations(kin):
        M, q = affine_map(kin, o.angles_deg)
        h = centred_cube_half_side(kin, o.angles_deg, lo, hi)
        where = "(" + ", ".join(f"{v:.3f}" for v in q) + ")"
        rows.append((f"at {o.label}",
                     f"program zero at {where} mm in the machine frame; "
                     + (f"a part within +-{h:.2f} mm of program zero (every axis) is inside the cube"
                        if h >= 0 else f"program zero is {-h:.2f} mm outside the cube")))
    samples = travel_samples(kin)
    hs = np.array([centred_cube_half_side(kin, a, lo, hi) for a in samples])
    worst = samples[int(np.argmin(hs))]
    rows.append(("at every orientation of the travel",
                 (f"a part within +-{hs.min():.2f} mm of program zero stays inside the cube"
                  if hs.min() >= 0 else "program zero leaves the cube at some orientation")
                 + f" (worst at {', '.join(f'{ax.name.upper()} {v:g}' for ax, v in zip(kin.axes, worst))} deg;"
                 f" {len(samples)} orientations sampled every {ANGLE_STEP_DEG:g} deg)"))
    return rows


def part_sections(machine, plane: int, n: int = 161, step_deg: float = ANGLE_STEP_DEG):
    """Part-frame section through program zero normal to axis ``plane`` (0, 1, 2): the grid's two
    axes' coordinates (n,), a bool (n, n) per named orientation (inside the cube there), and the
    region common to every sampled orientation of the travel."""
    kin = machine.kinematics
    lo, hi = machine.cube_min, machine.cube_max
    span = float(np.max(hi - lo))
    u = np.linspace(-span, span, n)
    U, V = np.meshgrid(u, u, indexing="xy")
    axes = [i for i in range(3) if i != plane]
    P = np.zeros((U.size, 3))
    P[:, axes[0]] = U.ravel()
    P[:, axes[1]] = V.ravel()

    def inside(angles):
        M, q = affine_map(kin, angles)
        Q = P @ M.T + q
        return np.all((Q >= lo) & (Q <= hi), axis=1).reshape(U.shape)

    named = [(o.label, inside(o.angles_deg)) for o in named_orientations(kin)]
    common = np.ones(U.shape, bool)
    for a in travel_samples(kin, step_deg):
        common &= inside(a)
    return u, axes, named, common
