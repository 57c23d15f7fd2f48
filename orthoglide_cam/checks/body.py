"""The machine's own body against the part: legs, carriages, platform and spindle housing along the
stream, against the stock, the fixture, the table and each other (BODY_COLLISION).

The kinematics gives the body's solids at a pose (``Kinematics.body_pose``: capsules for the bars,
boxes for the rest; None where it has no model). This module knows no mechanism: it samples the
path the stream follows, measures clearances exactly (signed distances of segments and boxes to boxes, of segments
to segments) and says what they rest on.

* **Samples.** The body's pose depends on where the platform is, not when, so the samples follow
  the planned tool path (``plan.toolpath``): on every segment at most ``MAX_STEP_MM / g`` apart,
  g the kinematics' ``body_motion_bound`` over the path's box (how far any body point moves per
  mm of P: the platform 1:1, a carriage by its joint's rate, a bar point between the two). So the
  body moves at most ``MAX_STEP_MM`` between two samples and comes at most half that closer than
  the nearer sample shows; the stream strays from the path by at most ``plan.max_path_deviation_mm``,
  which moves the body by at most g times that. The JSON states the sum (``between_samples_mm``).
* **A rotary table** turns the part under the body: the stock and the fixture stay in the part
  frame and the body is carried into it at every sample (``part_frame_distances``), the samples
  refined until no body point moves more than ``MAX_STEP_MM`` relative to the part
  (``table_samples``).
* **Exactness.** The signed distance of a point to a box is convex, so its minimum along a segment
  is found by golden-section search to 1e-9 of the segment's length; a box against a box by their
  edges (exact when they are apart); segments against segments in closed form. Bounding boxes
  prune the samples that cannot come close.
* **What a contact rests on.** An error needs the body's geometry in the machine file, a stated
  obstacle (the fixture box, the table, a stated stock), program zero stated and the tool's length
  stated (``gauge_length_mm``); anything assumed makes the contact a warning that names the
  assumption. The stock changes while it is cut: a contact with the stock's box is a contact
  only where the simulation shows material inside that part of the body at that moment (every
  cut begun by the end of the motion made: ``SimResult.material_after``), so a leg over a pocket
  cut earlier is clear; without a simulation the stock is not judged (NOT_SIMULATED says so).
"""
from __future__ import annotations

import functools

import math
from dataclasses import dataclass, field

import numpy as np

from ..machine import Tool
from .findings import ERROR, WARNING, Finding

MAX_STEP_MM = 2.0          # at most this body motion between two samples (clearance bound: half)
SAMPLE_CHUNK = 1 << 16     # path samples posed at once (bounded memory on any program)
CONFIRMED_SOLIDS = 20      # the deepest contacts with the stock's box looked up in the simulation
MATERIAL_MM3 = 0.01        # more material than this inside the body is a contact (the simulation's threshold)
GOLDEN_ITERATIONS = 48     # 0.618^48 = 1e-10 of a segment's length
CONTACT_MM = 0.0           # clearance at or below: the body meets the obstacle
_BIG_MM = 1e6              # the table as a box reaching this far below its top


# ------------------------------------------------------------------------------ primitives
def box_sdf(q, half) -> np.ndarray:
    """Signed distance of points q (..., 3), in a box's own frame, to the box [-half, half]:
    negative inside (minus the depth)."""
    d = np.abs(q) - half
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(d.max(axis=-1), 0.0)


def segment_box_distance(a, b, centre, axes, half, iterations: int = GOLDEN_ITERATIONS) -> np.ndarray:
    """Signed distance (N,) from segments a->b (N, 3) to boxes of centre (N, 3) or (3,), unit
    axes ``axes`` (3, 3) (rows: the box's axes in the same frame) and half sizes ``half`` (3,):
    the least signed distance of any point of the segment (negative: it passes that deep inside).
    The box's signed distance is convex along the segment, so golden-section search finds it."""
    qa = (np.asarray(a, float) - centre) @ axes.T
    d = (np.asarray(b, float) - centre) @ axes.T - qa
    lo, hi = np.zeros(len(qa)), np.ones(len(qa))
    r = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
    f1 = box_sdf(qa + x1[:, None] * d, half)
    f2 = box_sdf(qa + x2[:, None] * d, half)
    for _ in range(iterations):
        left = f1 < f2                     # the minimum lies in [lo, x2]: x1 becomes the new x2
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x1n = np.where(left, hi - r * (hi - lo), x2)
        x2n = np.where(left, x1, lo + r * (hi - lo))
        fp = box_sdf(qa + np.where(left, x1n, x2n)[:, None] * d, half)
        f1, f2 = np.where(left, fp, f2), np.where(left, f1, fp)
        x1, x2 = x1n, x2n
    best = np.minimum(f1, f2)
    return np.minimum(best, np.minimum(box_sdf(qa, half), box_sdf(qa + d, half)))


_CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8)
                   if np.sum(_CORNERS[a] != _CORNERS[b]) == 1])          # the 12 edges


def box_box_distance(centre, half, o_centre, o_axes, o_half) -> np.ndarray:
    """Signed distance (N,) between axis-aligned boxes (centre (N, 3), half (3,)) and one oriented
    box: the least over either box's 12 edges against the other. Exact when they are apart (the
    nearest points of two convex polytopes lie on an edge of one of them); negative when an edge
    of one passes inside the other, by how deep."""
    centre = np.asarray(centre, float)
    n = len(centre)
    if np.allclose(o_axes, np.eye(3), rtol=0.0, atol=1e-12):
        # both along the machine axes: the gap between them, or minus the least overlap
        sep = np.abs(centre - o_centre) - (half + o_half)
        return np.where(np.all(sep <= 0, axis=1), sep.max(axis=1), np.linalg.norm(np.maximum(sep, 0.0), axis=1))
    corners = centre[:, None, :] + _CORNERS * half                       # (N, 8, 3)
    best = np.full(n, np.inf)
    for a, b in _EDGES:
        best = np.minimum(best, segment_box_distance(corners[:, a], corners[:, b], o_centre, o_axes, o_half))
    o_corners = o_centre + (_CORNERS * o_half) @ o_axes                  # (8, 3)
    for a, b in _EDGES:
        best = np.minimum(best, segment_box_distance(np.broadcast_to(o_corners[a], (n, 3)),
                                                     np.broadcast_to(o_corners[b], (n, 3)), centre, np.eye(3), half))
    return best


def segment_segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Distance (N,) between segments p1->q1 and p2->q2 (N, 3) (Ericson, Real-Time Collision
    Detection 5.1.9), parallel segments included."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-12 * a * e, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        t = (b * s + f) / e
        t_c = np.clip(t, 0.0, 1.0)
        s = np.where(t < 0, np.clip(-c / a, 0.0, 1.0), np.where(t > 1, np.clip((b - c) / a, 0.0, 1.0), s))
    return np.linalg.norm(p1 + s[:, None] * d1 - (p2 + t_c[:, None] * d2), axis=1)


# ------------------------------------------------------------------------------ obstacles
@dataclass(frozen=True)
class Obstacle:
    """A box the body must keep clear of, machine frame: centre, unit axes (rows), half sizes."""
    name: str                       # "stock", "fixture", "table"
    centre: np.ndarray
    axes: np.ndarray
    half: np.ndarray
    assumed: str = ""               # why it is an assumption ("" stated)

    @property
    def world_half(self) -> np.ndarray:
        """Half sizes of its bounding box along the machine axes."""
        return np.abs(self.axes).T @ self.half

    def describe(self) -> str:
        f = lambda v: "(" + ", ".join(f"{x:.3f}" for x in v) + ")"  # noqa: E731
        if self.name == "table":
            text = f"table top at z {self.centre[2] + self.half[2]:.3f} mm"
        elif np.allclose(self.axes, np.eye(3)):
            text = f"{self.name} {f(self.centre - self.half)} .. {f(self.centre + self.half)} mm"
        else:
            text = f"{self.name} centre {f(self.centre)}, half sizes {f(self.half)} mm, turned"
        return text + (" (ASSUMED)" if self.assumed else "")


def program_box(machine, box, name: str, assumed: str = "") -> Obstacle:
    """A program-frame box [xmin, ymin, zmin, xmax, ymax, zmax] placed in the machine frame by
    program zero and the program frame's rotation."""
    box = np.asarray(box, float)
    R = np.asarray(machine.rotation, float)
    centre = machine.program_origin + R @ (0.5 * (box[:3] + box[3:]))
    return Obstacle(name, centre, R.T.copy(), 0.5 * (box[3:] - box[:3]), assumed)


def table(z_mm: float, assumed: str = "") -> Obstacle:
    """The table top at machine z = ``z_mm``: everything below it."""
    return Obstacle("table", np.array([0.0, 0.0, z_mm - _BIG_MM]), np.eye(3),
                    np.array([_BIG_MM, _BIG_MM, _BIG_MM]), assumed)


def obstacles_of(machine, stock=None, fixture_box=None) -> list[Obstacle]:
    """The stock (a ``Stock``: its box), the fixture box (default: the machine file's) and the
    table (``body.table_z_mm``, else ASSUMED under the fixture, else under the stock)."""
    out = []
    if stock is not None:
        out.append(program_box(machine, stock.box_mm, "stock", stock.assumed))
    fixture_box = machine.fixture_box_mm if fixture_box is None else fixture_box
    if fixture_box is not None:
        out.append(program_box(machine, fixture_box, "fixture"))
    geometry = machine.kinematics.body
    z = geometry.table_z_mm if geometry is not None else None
    if z is not None:
        out.append(table(z))
    elif out:
        under = out[-1]                                 # the fixture if there is one, else the stock
        z = float(under.centre[2] - under.world_half[2])
        out.append(table(z, f"the table ASSUMED under the {under.name} at machine z {z:.3f} mm "
                            "(state body.table_z_mm)"))
    return out


def part_obstacles(machine, stock=None) -> list[Obstacle]:
    """On a rotary-table machine: the stock and the fixture in the part frame (the program's),
    where they stay while the table turns them. The rotary table's own plate is no half-space
    (tilted, it would fill half the machine) and has no dimensions in the machine file: give it as
    the fixture box (``body.table_z_mm`` is a fixed table's, the 3-axis machine's)."""
    out = []
    for name, box, assumed in (("stock", None if stock is None else stock.box_mm, getattr(stock, "assumed", "")),
                               ("fixture", machine.fixture_box_mm, "")):
        if box is not None:
            box = np.asarray(box, float)
            out.append(Obstacle(name, 0.5 * (box[:3] + box[3:]), np.eye(3), 0.5 * (box[3:] - box[:3]), assumed))
    return out


def _box_corners(pose) -> np.ndarray:
    """(N, K, 8, 3) the corners of every box of the body at every sample."""
    return pose.box_centre[:, :, None, :] + _CORNERS[None, None] * pose.box_half_mm[None, :, None, :]


def _key_points(pose) -> np.ndarray:
    """(N, K, 3) points whose motion bounds every body point's: the bars' ends and the boxes' corners."""
    corners = _box_corners(pose)
    return np.concatenate([pose.capsule_a, pose.capsule_b, corners.reshape(len(corners), -1, 3)], axis=1)


def table_samples(tp, kin, step_mm: float, rounds: int = 4, progress=None):
    """``path_samples`` on a rotary-table machine, refined until no point of the body moves more
    than ``MAX_STEP_MM`` relative to the part between two samples: the table's turns move the part
    under the body, which the path's own length does not measure. ``progress``: the path's
    samples (``path_samples``)."""
    for s, seg in path_samples(tp, step_mm, progress=progress):
        for _ in range(rounds):
            if len(s) < 2:
                break
            X = tp.position(s, seg)
            P = kin.tool_point(X)
            pts = _key_points(kin.body_pose(P, P))
            A = np.repeat(X[:, 3:], pts.shape[1], axis=0)
            part = kin.part_point(pts.reshape(-1, 3), A).reshape(pts.shape)
            moved = np.linalg.norm(np.diff(part, axis=0), axis=2).max(axis=1)
            over = np.flatnonzero(moved > MAX_STEP_MM)
            if not len(over):
                break
            k = np.minimum(np.ceil(moved[over] / MAX_STEP_MM), 64).astype(int)
            extra = np.concatenate([s[i] + (s[i + 1] - s[i]) * np.arange(1, n) / n for i, n in zip(over, k)])
            extra_seg = np.concatenate([np.full(n - 1, seg[i]) for i, n in zip(over, k)])
            order = np.argsort(np.concatenate([s, extra]), kind="stable")
            s, seg = np.concatenate([s, extra])[order], np.concatenate([seg, extra_seg])[order]
        yield s, seg


def part_frame_distances(pose, kin, angles, obstacles, prune: bool = True):
    """``part_distances`` where the obstacles are in the part frame a rotary table turns: the
    body's solids carried into it per sample (``kin.part_point`` at that sample's angles), the
    obstacles' edges into the machine frame against the body's boxes."""
    n = len(angles)

    def to_part(pts):                       # (N, K, 3) machine frame -> part frame, per sample
        k = pts.shape[1]
        return kin.part_point(pts.reshape(-1, 3), np.repeat(angles, k, axis=0)).reshape(pts.shape)

    a_p = to_part(pose.capsule_a)
    b_p = to_part(pose.capsule_b)
    corners = _box_corners(pose)
    c_p = to_part(corners.reshape(n, -1, 3)).reshape(corners.shape)
    eye = np.eye(3)
    for ob in obstacles:
        olo, ohi = ob.centre - ob.world_half, ob.centre + ob.world_half
        o_corners = ob.centre + (_CORNERS * ob.half) @ ob.axes                           # (8, 3) part frame
        o_m = kin.machine_point(np.tile(o_corners, (n, 1)), np.repeat(angles, 8, axis=0)).reshape(n, 8, 3)
        for c, name in enumerate(pose.capsule_names):
            a, b, r = a_p[:, c], b_p[:, c], pose.capsule_radius_mm[c]
            exact = lambda idx: segment_box_distance(a[idx], b[idx], ob.centre, ob.axes, ob.half) - r  # noqa: E731
            lb = _aabb_gap(np.minimum(a, b) - r, np.maximum(a, b) + r, olo, ohi) if prune else None
            yield name, ob.name, (_pruned(lb, exact) if prune else exact(slice(None)))
        for k, name in enumerate(pose.box_names):
            cp, cm, h = c_p[:, k], pose.box_centre[:, k], pose.box_half_mm[k]

            def exact(idx, cp=cp, cm=cm, h=h):
                best = np.full(len(cp[idx]), np.inf)
                for e0, e1 in _EDGES:               # the body box's edges in the part frame
                    best = np.minimum(best, segment_box_distance(cp[idx, e0], cp[idx, e1], ob.centre, ob.axes, ob.half))
                for e0, e1 in _EDGES:               # the obstacle's edges in the machine frame
                    best = np.minimum(best, segment_box_distance(o_m[idx, e0], o_m[idx, e1], cm[idx], eye, h))
                return best
            lb = _aabb_gap(cp.min(axis=1), cp.max(axis=1), olo, ohi) if prune else None
            yield name, ob.name, (_pruned(lb, exact) if prune else exact(slice(None)))


# ------------------------------------------------------------------------------ the check
@dataclass
class PartClearance:
    """The closest a part of the body comes to anything, over the whole stream."""
    part: str                  # "leg x", "leg y", "leg z", "platform", "spindle housing", "legs"
    clearance_mm: float        # at the samples; between them at most ``between_samples_mm`` less
    against: str               # "stock", "fixture", "table"; for "legs" the two legs
    line: int | None

    def to_json(self) -> dict:
        return {"part": self.part, "clearance_mm": round(self.clearance_mm, 4), "against": self.against,
                "line": self.line}


@dataclass
class BodyCheck:
    modelled: bool
    note: str = ""                                   # why not, when not modelled
    samples: int = 0
    max_step_mm: float = 0.0                         # the body moves at most this between samples
    between_samples_mm: float = 0.0                  # ... so comes at most this closer than they show
    parts: list = field(default_factory=list)        # PartClearance per part
    findings: list = field(default_factory=list)
    geometry_assumed: tuple = ()
    least_mm: dict = field(default_factory=dict)     # obstacle ("stock", "fixture", "table", "legs") -> least clearance

    @property
    def least_to_facts_mm(self) -> float | None:
        """The least clearance to what stays where it is (the fixture, the table, the other legs):
        the stock's box is no fact about the body, its material goes as it is cut."""
        vals = [v for k, v in self.least_mm.items() if k != "stock"]
        return min(vals) if vals else None

    def to_json(self) -> dict:
        if not self.modelled:
            return {"modelled": False, "note": self.note}
        return {"modelled": True, "samples": self.samples, "max_step_mm": round(self.max_step_mm, 4),
                "between_samples_mm": round(self.between_samples_mm, 4),
                "geometry_assumed": list(self.geometry_assumed),
                "closest": [p.to_json() for p in self.parts],
                "least_mm": {k: round(v, 4) for k, v in self.least_mm.items()},
                "collisions": sum(f.code == "BODY_COLLISION" for f in self.findings)}

    def summary_line(self) -> str | None:
        if not self.modelled or not self.parts:
            return None
        text = ", ".join(f"{p.part} {p.clearance_mm:.1f}" + ("" if p.against == "stock" else f" ({p.against})")
                         for p in self.parts if p.part != "legs")
        return (f"machine body's least clearance (mm) to the stock's box unless said: {text}"
                + ("; geometry ASSUMED" if self.geometry_assumed else ""))


def tool_length_mm(tool) -> float:
    """Tip to the spindle's gauge line from the tool's own solids: its stick-out and holder."""
    stick = tool.stick_out_mm if tool.stick_out_mm is not None else tool.flute_length_mm + 10.0
    return max(stick, tool.flute_length_mm) + (tool.holder_length_mm or 0.0)


def path_samples(tp, step_mm: float, chunk: int = SAMPLE_CHUNK, progress=None):
    """(s, segment) along the tool path, at most ``step_mm`` apart on every segment, its ends
    included, in pieces of at most ``chunk``: the body's pose depends on where the platform is,
    not when, so the samples follow the path (a dwell costs nothing, a rapid as much as its
    length). ``progress(done, total)`` once the caller is done with each piece."""
    L = tp.length
    n = np.maximum(1, np.ceil(L / step_mm)).astype(np.int64)
    first = np.cumsum(n) - n
    total = int(n.sum())
    for lo in range(0, total, chunk):
        idx = np.arange(lo, min(total, lo + chunk))
        seg = np.searchsorted(first, idx, side="right") - 1
        yield tp.s0[seg] + L[seg] * ((idx - first[seg]) / n[seg]), seg
        if progress:
            progress(lo + len(idx), total + 1)
    yield np.array([tp.s0[-1]]), np.array([tp.n_segments - 1])
    if progress:
        progress(total + 1, total + 1)


@dataclass
class _Contacts:
    """What is kept of one part group meeting one obstacle (or another leg): the first line, the
    deepest sample, the lines, and the deepest solid per (line, part) for the stock's confirmation."""
    first_line: int
    worst_mm: float = math.inf
    worst_part: str = ""
    lines: set = field(default_factory=set)
    unstated_tools: set = field(default_factory=set)
    solids: dict = field(default_factory=dict)       # (line, part) -> (depth, points (program frame), motion)

    def add(self, d, lines, part, pose, idx, unstated, motion, to_program):
        j = int(np.argmin(d))
        if d[j] < self.worst_mm:
            self.worst_mm, self.worst_part = float(d[j]), part
        self.lines.update(np.unique(lines).tolist())
        self.unstated_tools.update(unstated)
        for ln in np.unique(lines):
            sel = np.flatnonzero(lines == ln)
            k = sel[np.argmin(d[sel])]
            key = (int(ln), part)
            if key not in self.solids or d[k] < self.solids[key][0]:
                j = int(idx[k])
                self.solids[key] = (float(d[k]), to_program(_solid_points(pose, part, j), j), int(motion[k]))
        if len(self.solids) > 4 * CONFIRMED_SOLIDS:
            keep = sorted(self.solids.items(), key=lambda kv: kv[1][0])[:CONFIRMED_SOLIDS]
            self.solids = dict(keep)


def check(plan, machine, stock=None, tools=None, sim=None, origin_assumed: bool = False, progress=None) -> BodyCheck:
    """The body along ``plan``'s stream against the stock, the fixture, the table and itself: the
    path it follows (``plan.toolpath``) and how far it may stray from it. ``progress(done,
    total)``: the path's samples checked so far."""
    return check_path(plan.toolpath, float(plan.max_path_deviation_mm), machine, stock, tools, sim, origin_assumed,
                      progress)


def check_path(tp, deviation_mm: float, machine, stock=None, tools=None, sim=None,
               origin_assumed: bool = False, progress=None) -> BodyCheck:
    """``check`` on a tool path (``path.toolpath.ToolPath``) a stream follows within
    ``deviation_mm``: what needs no timing (the placement search's, before it plans)."""
    kin = machine.kinematics
    on_table = kin.places_part          # the part turns under the body: judged in the part frame
    if kin.body is None:
        return BodyCheck(False, f"the {kin.name} kinematics has no model of its body")
    axis = np.asarray(machine.tool_axis, float)
    axis = axis / np.linalg.norm(axis)
    if not np.allclose(axis, [0.0, 0.0, 1.0]):
        return BodyCheck(False, "not modelled: the body is drawn with the spindle along machine +z "
                                f"and program.tool_axis is {axis.round(4).tolist()}")
    geometry, tools = kin.body, tools or {}
    # how far a body point moves per mm of the controlled point, over the cube (a planned path
    # is inside it; the stream strays from the path by at most its deviation, which moves the
    # body by g times that)
    deviation = float(deviation_mm)
    g = float(kin.body_motion_bound((kin.cube_min - 1.0 - deviation)[None], (kin.cube_max + 1.0 + deviation)[None])[0])
    if not math.isfinite(g):
        return BodyCheck(False, "not modelled: the body cannot be bounded over the cube (a leg leaves its reach)")
    step = MAX_STEP_MM / g
    obstacles = part_obstacles(machine, stock) if on_table else obstacles_of(machine, stock)
    # per tool: its gauge length, and its length from tip to gauge line (the gauge length when
    # stated, else its own solids', else a default tool's: both assumptions the finding names)
    numbers = np.unique(tp.motions["tool"][tp.motion]).astype(np.int64)
    gauge_of = np.array([machine.gauge_length(int(k)) for k in numbers])
    length_of = np.array([g_ if g_ > 0 else tool_length_mm(tools.get(int(k)) or Tool(int(k)))
                          for k, g_ in zip(numbers, gauge_of)])
    best: dict = {}                 # (group, against) -> (clearance, line)
    contacts: dict = {}             # (group, against) -> _Contacts
    n = 0
    R = np.asarray(machine.rotation, float)
    for s, seg in (table_samples(tp, kin, step, progress=progress) if on_table
                   else path_samples(tp, step, progress=progress)):
        X = tp.position(s, seg)
        P = kin.tool_point(X) if on_table else X       # the Orthoglide's controlled point
        angles = X[:, 3:]
        if on_table:
            def to_program(pts, j, angles=angles):
                return kin.part_point(pts, np.broadcast_to(angles[j], (len(pts), angles.shape[1])))
        else:
            def to_program(pts, j):
                return (pts - machine.program_origin) @ R
        motion = tp.motion[seg]
        tool_no = tp.motions["tool"][motion]
        lines = tp.line[seg]
        which = np.searchsorted(numbers, tool_no)
        gauge = gauge_of[which]
        nose = P + (length_of[which] - gauge)[:, None] * axis      # tip = P - gauge; nose = tip + length
        pose = kin.body_pose(P, nose)
        groups = [_group(name) for name in pose.parts]

        def offer(group, against, d, part):
            i = int(np.argmin(d))
            key = (group, against)
            if key not in best or d[i] < best[key][0]:
                best[key] = (float(d[i]), int(lines[i]))
            hit = np.flatnonzero(d <= CONTACT_MM)
            if len(hit):
                c = contacts.setdefault(key, _Contacts(int(lines[hit[0]])))
                c.add(d[hit], lines[hit], part, pose, hit, set(tool_no[hit][gauge[hit] <= 0].tolist()), motion[hit],
                      to_program)

        for part, against, d in (part_frame_distances(pose, kin, angles, obstacles) if on_table
                                 else part_distances(pose, obstacles)):
            offer(groups[pose.parts.index(part)], against, d, part)
        nc = len(pose.capsule_names)
        for c1 in range(nc):            # the legs' bars against each other's
            for c2 in range(c1 + 1, nc):
                if pose.capsule_leg[c1] == pose.capsule_leg[c2]:
                    continue
                d = (segment_segment_distance(pose.capsule_a[:, c1], pose.capsule_b[:, c1],
                                              pose.capsule_a[:, c2], pose.capsule_b[:, c2])
                     - pose.capsule_radius_mm[c1] - pose.capsule_radius_mm[c2])
                offer(groups[c1], groups[c2], d, f"{pose.capsule_names[c1]} and {pose.capsule_names[c2]}")
        n += len(s)
    parts = []
    for group in dict.fromkeys(_group(p) for p in pose.parts):
        cands = [(v[0], against, v[1]) for (g_, against), v in best.items() if g_ == group and not against.startswith("leg")]
        if cands:
            d, against, line = min(cands)
            parts.append(PartClearance(group, d, against, line))
    apart = [(v[0], f"{g_} and {against}", v[1]) for (g_, against), v in best.items() if against.startswith("leg")]
    if apart:
        d, pair, line = min(apart)
        parts.append(PartClearance("legs", d, pair, line))
    least: dict = {}
    for (_, against), v in best.items():
        k = "legs" if against.startswith("leg") else against
        least[k] = min(least.get(k, math.inf), v[0])
    res = BodyCheck(True, samples=n, max_step_mm=g * step, between_samples_mm=g * (step / 2 + deviation),
                    parts=parts, geometry_assumed=geometry.assumed, least_mm=least)
    obstacle_of = {ob.name: ob for ob in obstacles}
    for (group, against), c in contacts.items():
        f = _finding(against, c, obstacle_of.get(against), geometry, origin_assumed, sim)
        if f is not None:
            res.findings.append(f)
    return res


def part_distances(pose, obstacles, prune: bool = True):
    """(part, obstacle name, signed clearance (N,)) for every solid of the body against every
    obstacle. ``prune``: exact only where it can matter (the least, and every contact), elsewhere a
    lower bound (``_pruned``); else exact everywhere."""
    for ob in obstacles:
        olo, ohi = ob.centre - ob.world_half, ob.centre + ob.world_half
        for c, name in enumerate(pose.capsule_names):
            a, b, r = pose.capsule_a[:, c], pose.capsule_b[:, c], pose.capsule_radius_mm[c]
            exact = lambda idx: segment_box_distance(a[idx], b[idx], ob.centre, ob.axes, ob.half) - r  # noqa: E731
            lb = _aabb_gap(np.minimum(a, b) - r, np.maximum(a, b) + r, olo, ohi) if prune else None
            yield name, ob.name, (_pruned(lb, exact) if prune else exact(slice(None)))
        for k, name in enumerate(pose.box_names):
            c_, h = pose.box_centre[:, k], pose.box_half_mm[k]
            exact = lambda idx: box_box_distance(c_[idx], h, ob.centre, ob.axes, ob.half)  # noqa: E731
            lb = _aabb_gap(c_ - h, c_ + h, olo, ohi) if prune else None
            yield name, ob.name, (_pruned(lb, exact) if prune else exact(slice(None)))


def clearance(kinematics, P, obstacles, nose=None) -> np.ndarray:
    """The body's least signed clearance to the obstacles (N,), mm, with the controlled point at
    P (N, 3) and the spindle's gauge line at ``nose`` (default: P itself); +inf without obstacles."""
    P = np.atleast_2d(np.asarray(P, float))
    pose = kinematics.body_pose(P, P if nose is None else nose)
    out = np.full(len(P), np.inf)
    for _, _, d in part_distances(pose, obstacles, prune=False):
        out = np.minimum(out, d)
    return out


def _group(part: str) -> str:
    """The part of the body a solid belongs to in the report: its leg, or itself."""
    for ax in "xyz":
        if part in (f"leg {ax} bar 1", f"leg {ax} bar 2", f"carriage {ax}"):
            return f"leg {ax}"
    return part


def _aabb_gap(lo, hi, olo, ohi) -> np.ndarray:
    """Distance between axis-aligned boxes (N, 3) and one: a lower bound on their solids' distance."""
    gap = np.maximum(np.maximum(olo - hi, lo - ohi), 0.0)
    return np.linalg.norm(gap, axis=1)


def _pruned(lb, exact) -> np.ndarray:
    """Exact distances where they can matter, the lower bound elsewhere: every sample whose bound
    is at or below the least exact distance found (or the contact threshold), in rising order."""
    out = lb.astype(float).copy()
    order = np.argsort(lb, kind="stable")
    best = np.inf
    lo, batch = 0, 64
    while lo < len(order):
        if lb[order[lo]] > max(best, CONTACT_MM):
            break
        idx = order[lo:lo + batch]
        idx = idx[lb[idx] <= max(best, CONTACT_MM)] if np.isfinite(best) else idx
        d = exact(idx)
        out[idx] = d
        best = min(best, float(d.min()))
        lo += batch
        batch = min(2 * batch, 1 << 16)
    return out


def _solid_points(pose, part: str, j: int) -> np.ndarray:
    """Points whose hull lies inside the part's solid at sample j (machine frame): a bar's two end
    spheres (inscribed polyhedra), a box's corners."""
    if part in pose.capsule_names:
        c = pose.capsule_names.index(part)
        u = _sphere() * pose.capsule_radius_mm[c]
        return np.concatenate([pose.capsule_a[j, c] + u, pose.capsule_b[j, c] + u])
    if part in pose.box_names:
        k = pose.box_names.index(part)
        return pose.box_centre[j, k] + _CORNERS * pose.box_half_mm[k]
    return np.zeros((0, 3))            # two legs' bars: no solid to confirm


@functools.lru_cache(maxsize=None)
def _sphere() -> np.ndarray:
    """The unit icosphere's vertices (162) a capsule's hull is made of; trimesh's, imported only
    when a part is confirmed against the material (its import took 0.5-1 s of every short job)."""
    import trimesh
    return np.asarray(trimesh.creation.icosphere(subdivisions=2).vertices)


def _material_inside(sim, points, motion: int) -> float:
    """Volume (mm^3) of stock inside the hull of ``points`` (program frame, the simulation's) that
    is certainly there while ``motion`` runs: every cut begun by its end already made
    (``SimResult.material_after``)."""
    from manifold3d import Manifold
    return sim.material_after(Manifold.hull_points(points), points.min(axis=0), points.max(axis=0), motion,
                              MATERIAL_MM3)


def _finding(against, c: _Contacts, ob, geometry, origin_assumed, sim) -> Finding | None:
    """BODY_COLLISION for one part and one obstacle, or None: a contact with the stock's box
    only where the simulation shows material there at that moment (without a simulation the
    stock is not judged: NOT_SIMULATED says so)."""
    hit_lines = sorted(c.lines)
    rests_on = []
    if geometry.assumed:
        rests_on.append("the body's geometry (" + ", ".join(k.split(".", 1)[1] for k in geometry.assumed)
                        + " ASSUMED: state them under [body])")
    confirmed = ""
    if ob is not None:
        if ob.name == "stock":
            if sim is None:
                return None
            deepest = sorted(c.solids.items(), key=lambda kv: kv[1][0])[:CONFIRMED_SOLIDS]
            met = [(ln, p, v) for (ln, p), (_, pts, mo) in deepest
                   if (v := _material_inside(sim, pts, mo)) > 0]
            if not met:
                return None
            ln, p, v = met[0]
            confirmed = f"; {v:.2f} mm^3 of material still there inside {p} at line {ln}"
            hit_lines = sorted({m[0] for m in met})
        if ob.assumed:
            rests_on.append(ob.assumed)
        if origin_assumed:
            rests_on.append("program zero (ORIGIN_ASSUMED)")
        if c.unstated_tools:
            rests_on.append("the length of tool " + ", ".join(f"T{k}" for k in sorted(c.unstated_tools))
                            + " taken from its solids (state gauge_length_mm)")
    where = ("" if len(hit_lines) == 1 else
             f"; {len(hit_lines)} lines in all: " + ", ".join(map(str, hit_lines[:8]))
             + (", ..." if len(hit_lines) > 8 else ""))
    depth = f"{-c.worst_mm:.2f} mm deep" if c.worst_mm < 0 else "touching"
    if ob is None:          # two legs
        msg = f"{c.worst_part} meet ({depth}){where}"
    elif ob.name == "stock":
        msg = f"{c.worst_part} meets the stock ({depth} in its box){confirmed}{where}"
    else:
        msg = f"{c.worst_part} meets the {against} ({depth}){where}"
    if rests_on:
        msg += "; this rests on " + "; ".join(rests_on)
    return Finding(WARNING if rests_on else ERROR, "BODY_COLLISION", hit_lines[0] if ob is not None and
                   ob.name == "stock" else c.first_line, msg)


# ------------------------------------------------------------------- the obstacle workspace
@dataclass(frozen=True)
class ObstacleCells:
    """The workspace octree's cell bounds (``Kinematics.workspace_cells``) with obstacles: a point
    is reachable when the kinematics reaches it and the body, with the spindle's gauge line there,
    keeps clear of every obstacle (the paper's octree "with obstacles to take into account").

    Sound per cell: the body's clearance is a signed distance, so it changes at most as fast as
    the body's points move, and no body point moves more than g |dP| with g the kinematics'
    ``body_motion_bound`` over the cell. A cell whose centre clears by more than g times its half
    diagonal is clear throughout; one whose centre is deeper than that is blocked throughout;
    the rest stay undecided (boundary) and are split."""
    base: object                  # the kinematics' own cells
    kinematics: object
    obstacles: tuple

    @property
    def psi_bounded(self) -> bool:
        return self.base.psi_bounded

    def root_box(self):
        return self.base.root_box()

    def relaxed(self, stroke_mm: float, psi_relative: float) -> "ObstacleCells":
        return ObstacleCells(self.base.relaxed(stroke_mm, psi_relative), self.kinematics, self.obstacles)

    def reachable(self, P) -> np.ndarray:
        P = np.atleast_2d(np.asarray(P, float))
        ok = self.base.reachable(P)
        if ok.any():
            ok[ok] = clearance(self.kinematics, P[ok], self.obstacles) > CONTACT_MM
        return ok

    def classify_boxes(self, box_min, box_max) -> np.ndarray:
        from .workspace import BOUNDARY, INSIDE, OUTSIDE
        lo, hi = np.atleast_2d(np.asarray(box_min, float)), np.atleast_2d(np.asarray(box_max, float))
        status = self.base.classify_boxes(lo, hi)
        todo = np.flatnonzero(status != OUTSIDE)
        if not len(todo):
            return status
        centre = 0.5 * (lo[todo] + hi[todo])
        reach = 0.5 * np.linalg.norm(hi[todo] - lo[todo], axis=1) * self.kinematics.body_motion_bound(lo[todo], hi[todo])
        inside = self.kinematics.in_domain(centre)
        c = np.full(len(todo), np.nan)
        if inside.any():
            c[inside] = clearance(self.kinematics, centre[inside], self.obstacles)
        clear = inside & (c > reach + CONTACT_MM)
        blocked = inside & (c < -reach)
        st = status[todo]
        st = np.where(blocked, OUTSIDE, np.where(clear, st, np.where(st == INSIDE, BOUNDARY, st)))
        status[todo] = st
        return status


def obstacle_cells(machine, obstacles, psi: bool = True) -> ObstacleCells:
    """``ObstacleCells`` for ``workspace.compute(..., limits=)`` and ``monte_carlo_volume``."""
    from .workspace import limits_of
    return ObstacleCells(limits_of(machine, psi), machine.kinematics, tuple(obstacles))


@dataclass(frozen=True)
class ObstacleWorkspace:
    """Where the spindle's gauge line can go without the body meeting the obstacles, beside the
    free workspace (both octrees, mm^3) and a Monte Carlo estimate of the former."""
    obstacles: tuple
    workspace: object               # workspace.Workspace with the obstacles
    free: object                    # workspace.Workspace without them
    monte_carlo_mm3: tuple          # (volume, one standard error)

    @property
    def agrees(self) -> bool:
        """The Monte Carlo estimate lies within the octree's bracket, widened by 4 standard errors."""
        v, s = self.monte_carlo_mm3
        return abs(v - self.workspace.volume_mm3) <= self.workspace.volume_error_mm3 + 4 * s

    def to_json(self) -> dict:
        w, f = self.workspace, self.free
        return {"obstacles": [{"name": o.name, "text": o.describe(), "assumed": o.assumed or None}
                              for o in self.obstacles],
                "volume_mm3": w.volume_mm3, "volume_error_mm3": w.volume_error_mm3,
                "free_volume_mm3": f.volume_mm3, "free_volume_error_mm3": f.volume_error_mm3,
                "monte_carlo_mm3": self.monte_carlo_mm3[0], "monte_carlo_error_mm3": self.monte_carlo_mm3[1],
                "cell_mm": w.cell_mm, "agrees": self.agrees}


def obstacle_workspace(machine, obstacles, *, resolution_mm: float = 4.0, monte_carlo_points: int = 400_000,
                       seed: int = 0) -> ObstacleWorkspace:
    from . import workspace as W
    cells = obstacle_cells(machine, obstacles)
    ws = W.compute(machine, resolution_mm=resolution_mm, limits=cells)
    free = W.compute(machine, resolution_mm=resolution_mm)
    mc = W.monte_carlo_volume(machine, monte_carlo_points, seed=seed, limits=cells)
    return ObstacleWorkspace(tuple(obstacles), ws, free, mc)
