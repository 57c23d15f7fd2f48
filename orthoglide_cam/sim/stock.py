"""Stock removal with manifold3d: tools as solids, the stock, the machined part and the crashes.

The part is the stock minus the swept volume of every motion. The sweep of a convex tool along a
straight segment is exactly the convex hull of the tool at its two end positions; arcs and helices
are split into chords whose sagitta stays under ``arc_tolerance_mm``. Tools are polyhedra that
circumscribe the real cutter (every face at or outside the true surface, the farthest vertex at most
``tool_tolerance_mm`` outside), so the simulated part is never thicker than the real one.

Scaling: consecutive segments on one vertical plane whose path is convex seen from below (a
valley, a plunge-across-retract slot) are one hull, because a tool whose cross-sections grow
upwards sweeps exactly the hull of its positions there (``_merge_runs`` says why). Motions that
touch no stock are culled; hulls are unioned in chronological chunks in worker processes, each
by a tree of small evaluated ``Manifold.batch_boolean`` batches, and the chunk unions are
subtracted from the stock in one batch. (Spatial tiles were measured and rejected: on a quarter
of bear.nc each tile's box-minus-sweeps cost 2.2 times the CPU per sweep of the chunks, sweeps
crossing tiles counted 1.7 times.) The default tool tolerance follows the program's mean cut
depth (``tool_tolerance_for``).

Checks that depend on the moment (a rapid into material, a cut with the spindle stopped, the
holder rubbing, a flat plunge) test the motion's sweep against the stock minus the cuts made
*before* it, only where its bounding box meets them: the latest cuts first, and a sweep is
cleared as soon as they leave no more than the contact threshold in it (``_Timeline``).

The fit check (STOCK_OUTSIDE_CUBE) needs no simulation; the workspace check (OUT_OF_WORKSPACE)
is ``reach.check``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..path import arcs
from .. import canon
from ..output.atomic import atomic_path
from ..errors import OrthoglideError
from ..checks.findings import ERROR, WARNING, Finding
from ..machine import Machine, Tool
from .material_top import MaterialTop
from ..processes import cleaning_up, peak_rss_mb
from .tooling import read_camotics_project

TOOL_TOLERANCE_MM = 0.05      # polygonal tools: farthest vertex outside the true surface (mm)
MIN_TOOL_TOLERANCE_MM = 0.005  # the automatic choice (tool_tolerance_for) goes no finer (cost ~ 1/tol)
MAX_TOOL_TOLERANCE_MM = 0.1    # and no coarser (a third of CAMotics's own 0.29 mm grid on bear.nc)
RELIEF_DEPTH_PER_TOLERANCE = 150.0   # automatic tolerance = mean cut depth / this (see below)
ARC_TOLERANCE_MM = 0.005      # arcs and helices: chord sagitta
FACE_NAMES = ("-X", "+X", "-Y", "+Y", "-Z", "+Z")
_MAX_FINDINGS_PER_CODE = 50   # beyond this, one summary finding says how many more
_UNION_FAN_IN = 4              # solids per batch in the union tree (bench: 3-4 best on bear.nc)

# -------------------------------------------------------------------------------- tool polyhedra
def _segments_for(radius_mm: float, tol_mm: float, span_rad: float) -> int:
    """Tangent-polygon segments over an arc so the vertices stand at most tol outside it; the
    bound is split between the meridian and the revolution (vertex radius R / (cos a cos b))."""
    if radius_mm <= 0:
        return 1
    c = 1.0 / math.sqrt(1.0 + tol_mm / radius_mm)   # cos a = cos b, product = R / (R + tol)
    half = math.acos(min(c, 1.0 - 1e-12))
    return max(1, math.ceil(span_rad / (2.0 * half)))


def _revolution_count(radius_mm: float, tol_mm: float) -> int:
    # multiple of 4: flats face +-x and +-y, so axis-aligned slots come out exactly tool wide
    n = _segments_for(radius_mm, tol_mm, 2 * math.pi)
    return max(8, 4 * math.ceil(n / 4))


def _circumscribed_arc(cr, ch, rho, phi0, phi1, m):
    """Tangent polyline outside a circular arc of the profile: centre (cr, ch), radius rho, angle
    from the tool axis downwards phi0..phi1 (points r = cr + rho sin phi, h = ch - rho cos phi)."""
    d = (phi1 - phi0) / m
    mids = phi0 + d * (np.arange(m) + 0.5)
    rr = cr + rho * np.sin(mids) / math.cos(d / 2)
    hh = ch - rho * np.cos(mids) / math.cos(d / 2)
    pts = [(cr + rho * math.sin(phi0), ch - rho * math.cos(phi0))]
    pts += list(zip(rr, hh))
    pts.append((cr + rho * math.sin(phi1), ch - rho * math.cos(phi1)))
    return pts


def _ball_division(radius_mm: float, tol_mm: float) -> tuple[int, int]:
    """(meridian segments over the quarter circle, sides of the equator ring) with the fewest
    vertices whose farthest vertex is within tol of the sphere: the bound is
    R / (cos(d/2) cos(pi/n)) <= R + tol, and an even split between the two (``_segments_for``)
    rounds badly once n is a multiple of 4 (R 1.5875, tol 0.05: 99 vertices instead of 117)."""
    limit = radius_mm / (radius_mm + tol_mm)
    best = None
    for m in range(1, 64):
        cm = math.cos(math.pi / (4 * m))
        if cm <= limit:
            continue
        n = max(8, 4 * math.ceil(math.pi / math.acos(limit / cm) / 4 - 1e-9))
        d = math.pi / 2 / m
        rings = [radius_mm * math.sin(d * (i + 0.5)) / math.cos(d / 2) for i in range(m)]
        count = 1 + sum(_ring_sides(r, n, radius_mm) for r in rings) + 2 * n
        if best is None or count < best[0]:
            best = (count, m, n)
        if n == 8:
            break
    return best[1], best[2]


def _ring_sides(r: float, n: int, sphere_radius_mm: float | None) -> int:
    """Sides of a ring of radius r: n, or on a sphere fewer where r tan(pi/k) <= R tan(pi/n)
    (the vertex is then no farther off the sphere than at the equator, see revolve_profile)."""
    if not sphere_radius_mm or r >= sphere_radius_mm:
        return n
    k_min = math.pi / math.atan(sphere_radius_mm / r * math.tan(math.pi / n))
    return min(n, max(4, math.ceil(k_min - 1e-9)))


def tool_profile(tool: Tool, tol_mm: float = TOOL_TOLERANCE_MM, top_mm: float | None = None):
    """Circumscribed (radius, height above tip) profile of the cutting part, bottom to top,
    radius non-decreasing; ``top_mm`` defaults to the flute length."""
    R = tool.diameter_mm / 2.0
    top = tool.flute_length_mm if top_mm is None else top_mm
    if tool.shape == "flat":
        prof = [(R, 0.0)]
    elif tool.shape == "ball":
        m, _ = _ball_division(R, tol_mm)
        prof = _circumscribed_arc(0.0, R, R, 0.0, math.pi / 2, m)
    elif tool.shape == "bull":
        rc = tool.corner_radius_mm
        m = _segments_for(rc, tol_mm, math.pi / 2)
        prof = _circumscribed_arc(R - rc, rc, rc, 0.0, math.pi / 2, m)
    elif tool.shape in ("vee", "drill"):
        # a drill is a cylinder with a conical point: the same profile, the cone shorter
        cone_h = R / math.tan(math.radians(tool.tip_angle_deg) / 2.0)
        prof = [(0.0, 0.0), (R, cone_h)]
    else:
        raise OrthoglideError(f"T{tool.number}: unknown shape {tool.shape!r}")
    h_end = prof[-1][1]                      # the profile reaches the full radius R here
    if top >= h_end - 1e-12:
        if top > h_end + 1e-12:
            prof.append((R, top))           # the cylinder above the curved part
        return prof
    # flutes shorter than the curved part: cut the (linear between vertices) profile at the top
    hs, rs = [h for _, h in prof], [r for r, _ in prof]
    return [(r, h) for r, h in prof if h < top - 1e-12] + [(float(np.interp(top, hs, rs)), top)]


def revolve_profile(profile, n: int, sphere_radius_mm: float | None = None) -> np.ndarray:
    """Vertices of regular polygons around a profile, each scaled by 1/cos(pi/k) so it
    circumscribes its circle; the hull of consecutive rings then holds the true frustum between
    them (a convex combination of two polygons holding two discs holds the interpolated disc).
    On a sphere (``sphere_radius_mm``) a ring of radius r needs only n r / R sides: its outward
    step there is mostly along the surface: a vertex at r / cos(pi/k) lies sqrt(rho^2 + r^2
    tan^2(pi/k)) from the centre, no more than at the equator when r tan(pi/k) <= R tan(pi/n)."""
    pts = []
    for r, h in profile:
        if r <= 1e-12:
            pts.append(np.array([[0.0, 0.0, h]]))
            continue
        # r tan(pi/k) <= R tan(pi/n): the vertex is no farther off the sphere than at the equator
        k = _ring_sides(r, n, sphere_radius_mm)
        theta = 2 * np.pi * (np.arange(k) + 0.5) / k
        ring = np.stack([np.cos(theta), np.sin(theta)], 1) / math.cos(math.pi / k)
        pts.append(np.column_stack([r * ring, np.full(k, h)]))
    return np.vstack(pts)


@dataclass(frozen=True)
class ToolSolid:
    """A tool as point sets whose hulls are the solids: cutter (tip at the origin), shank, holder."""
    tool: Tool
    cutter_points: np.ndarray
    shank_points: np.ndarray | None
    holder_points: np.ndarray | None
    radius_mm: float                 # of the cutter
    reach_mm: float                  # flute length (cutter top above the tip)
    top_mm: float                    # highest point of shank/holder above the tip
    max_radius_mm: float             # widest part (holder or shank)
    tolerance_mm: float
    top_radius_mm: float = 0.0       # of the topmost part (holder, else shank): what holds it is wider


VEE_RELATIVE_TOLERANCE = 0.003   # a cone is one ring: make it fine, engraving cuts are shallow


def tool_solid(tool: Tool, tol_mm: float = TOOL_TOLERANCE_MM) -> ToolSolid:
    R = tool.diameter_mm / 2.0
    n = _ball_division(R, tol_mm)[1] if tool.shape == "ball" else _revolution_count(R, tol_mm)
    if tool.shape == "vee":
        # the cut is as wide as the cone at the depth of cut: bound the error relative to it
        n = max(n, _revolution_count(1.0, VEE_RELATIVE_TOLERANCE))
    cutter = revolve_profile(tool_profile(tool, tol_mm), n, R if tool.shape == "ball" else None)
    Lf = tool.flute_length_mm
    stick = tool.stick_out_mm if tool.stick_out_mm is not None else Lf + 10.0
    rs = (tool.shank_diameter_mm or tool.diameter_mm) / 2.0
    shank = None
    if stick > Lf + 1e-9:
        shank = revolve_profile([(rs, Lf), (rs, stick)], _revolution_count(rs, tol_mm))
    holder, top, widest = None, max(stick, Lf), max(R, rs)
    if tool.holder_diameter_mm and tool.holder_length_mm > 0:
        rh = tool.holder_diameter_mm / 2.0
        holder = revolve_profile([(rh, stick), (rh, stick + tool.holder_length_mm)],
                                 _revolution_count(rh, tol_mm))
        top, widest = stick + tool.holder_length_mm, max(widest, rh)
    return ToolSolid(tool, cutter, shank, holder, R, Lf, top, widest / math.cos(math.pi / n), tol_mm,
                     top_radius_mm=rh if holder is not None else rs)


# ------------------------------------------------------------------------------------------ stock
@dataclass
class Stock:
    """The raw material in program coordinates: its box and its solid (a box or a mesh)."""
    box_mm: np.ndarray            # (6,) xmin, ymin, zmin, xmax, ymax, zmax
    solid: object = None          # manifold3d.Manifold
    source: str = "box"
    assumed: str = ""             # why it is a guess (then what rests on it is a warning), "" if stated

    @classmethod
    def from_box(cls, box, source: str = "box", assumed: str = "") -> "Stock":
        import manifold3d as mf
        b = np.asarray(box, float).reshape(6)
        if not np.all(np.isfinite(b)) or np.any(b[:3] >= b[3:]):
            raise OrthoglideError(f"stock box must be XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX with min < max, "
                                  f"got {b.tolist()}")
        solid = mf.Manifold.cube(tuple(b[3:] - b[:3])).translate(tuple(b[:3]))
        return cls(b, solid, source, assumed)

    @classmethod
    def from_cylinder(cls, axis: str, radius_mm: float, length_mm: float, base_mm=(0.0, 0.0, 0.0),
                      source: str = "cylinder", assumed: str = "",
                      tolerance_mm: float = ARC_TOLERANCE_MM) -> "Stock":
        """Round bar stock: a cylinder along the program's ``axis`` ("x", "y" or "z") from its end
        face centred at ``base_mm`` (program frame) to ``length_mm`` along +axis. The solid is the
        circumscribed regular polygon whose vertices stand at most ``tolerance_mm`` outside the
        circle (a multiple of 4 sides, at least 32), so the fit check's vertices hold the bar."""
        import manifold3d as mf
        ax = str(axis).strip().lower()
        if ax not in ("x", "y", "z"):
            raise OrthoglideError(f"cylinder stock axis must be x, y or z, got {axis!r}")
        for name, v in (("radius", radius_mm), ("length", length_mm)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise OrthoglideError(f"cylinder stock {name} must be a positive number of mm, got {v!r}")
        b = np.asarray(base_mm, float).reshape(3)
        if not np.all(np.isfinite(b)):
            raise OrthoglideError(f"cylinder stock end centre must be 3 finite numbers (mm), got {b.tolist()}")
        half = math.acos(radius_mm / (radius_mm + tolerance_mm))
        n = max(32, 4 * math.ceil(math.pi / half / 4))
        solid = mf.Manifold.cylinder(float(length_mm), radius_mm / math.cos(math.pi / n),
                                     radius_mm / math.cos(math.pi / n), n)
        solid = solid.rotate({"x": (0.0, 90.0, 0.0), "y": (-90.0, 0.0, 0.0), "z": (0.0, 0.0, 0.0)}[ax])
        solid = solid.translate(tuple(b))
        bb = np.asarray(solid.bounding_box(), float)
        return cls(bb, solid, source, assumed)

    @classmethod
    def from_mesh(cls, path) -> "Stock":
        path = Path(path)
        solid = read_solid(path, "stock mesh")
        lo, hi = solid.bounding_box()[:3], solid.bounding_box()[3:]
        return cls(np.array([*lo, *hi], float), solid, str(path))

    @property
    def volume_mm3(self) -> float:
        return float(self.solid.volume())


def read_solid(path: Path, what: str):
    """A mesh file (STL/OBJ/3MF/...) as a manifold solid; errors name the file and what it was for."""
    import trimesh
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as e:  # trimesh raises many types for unreadable files
        raise OrthoglideError(f"cannot read {what}: {e}", file=str(path)) from None
    solid = manifold_from_trimesh(mesh)
    if solid.is_empty() or solid.volume() <= 0:
        raise OrthoglideError(f"{what} is not a closed solid (not watertight)", file=str(path))
    return solid


def manifold_from_trimesh(mesh):
    import manifold3d as mf
    m = mf.Mesh64(vert_properties=np.array(mesh.vertices, dtype=np.float64, order="C"),
                  tri_verts=np.array(mesh.faces, dtype=np.uint64, order="C"))
    return mf.Manifold(m)


def manifold_to_trimesh(solid):
    import trimesh
    mesh = solid.to_mesh64()
    return trimesh.Trimesh(vertices=np.asarray(mesh.vert_properties)[:, :3],
                           faces=np.asarray(mesh.tri_verts, dtype=np.int64), process=False)


def stock_from_camotics(json_path, motions=None, tools=None) -> Stock:
    """The workpiece of a CAMotics project, read as CAMotics reads it
    (``src/camotics/project/Workpiece.cpp``): ``workpiece.bounds`` are millimetres whatever the
    project's ``units`` (that key only sets CAMotics' display), and an ``automatic`` workpiece
    (CAMotics' default when the key is absent) is not read from the file but recomputed from the
    program's cutting moves and the ``margin`` (percent), as CAMotics does each time it loads the
    program (``camotics_automatic_box``)."""
    data = read_camotics_project(json_path)
    wp = data.get("workpiece") if isinstance(data, dict) else None
    if not isinstance(wp, dict):
        raise OrthoglideError("no 'workpiece'", file=str(json_path))
    if wp.get("automatic", True):
        try:
            margin = float(wp.get("margin", 5.0))
        except (TypeError, ValueError):
            raise OrthoglideError("workpiece margin must be a number (percent)", file=str(json_path)) from None
        box = camotics_automatic_box(motions, tools or {}, margin) if motions is not None else None
        if box is None:
            raise OrthoglideError("automatic workpiece, but the program has no cutting moves to size it from",
                                  file=str(json_path))
        return Stock.from_box(box, source=f"{json_path} (automatic, margin {margin:g} %)",
                              assumed=f"CAMotics' automatic workpiece (the cutting moves' box plus a "
                                      f"{margin:g} % margin), not a stated stock")
    try:
        b = wp["bounds"]
        box = np.array([*b["min"], *b["max"]], float)
    except (KeyError, TypeError, ValueError):
        raise OrthoglideError("no workpiece bounds min/max", file=str(json_path)) from None
    return Stock.from_box(box, source=str(json_path))


def camotics_automatic_box(motions, tools: dict, margin_percent: float) -> np.ndarray | None:
    """CAMotics' automatic workpiece (``Workpiece::update``): the union of the bounding boxes of
    every non-rapid move's tool sweep (the segment widened by the tool radius in X and Y; for a
    ball nose, whose sphere CAMotics centres on the tip, also a radius below it), its top set to
    Z0, at least 2 mm thick, then widened by ``margin_percent`` of its size on every side but the
    top. Arcs are taken by their chords, as CAMotics cuts them. None without cutting moves."""
    seg = motion_segments(motions)
    cut = seg.kind != canon.RAPID
    if not np.any(cut):
        return None
    tool_of = {int(t): _tool_for(tools, t) if tools else None for t in np.unique(seg.tool[cut])}
    r = np.array([tool_of[int(t)].diameter_mm / 2 if tool_of[int(t)] else 0.0 for t in seg.tool[cut]])
    below = np.array([r_ if tool_of[int(t)] is not None and tool_of[int(t)].shape == "ball" else 0.0
                      for t, r_ in zip(seg.tool[cut], r)])
    s, e = seg.start[cut], seg.end[cut]
    lo = np.array([np.min(np.minimum(s[:, 0], e[:, 0]) - r), np.min(np.minimum(s[:, 1], e[:, 1]) - r),
                   np.min(np.minimum(s[:, 2], e[:, 2]) - below)])
    hi = np.array([np.max(np.maximum(s[:, 0], e[:, 0]) + r), np.max(np.maximum(s[:, 1], e[:, 1]) + r), 0.0])
    # cbang's Rectangle3D: add() takes the min and max with a point; the top is Z0 even when the
    # cuts lie above it, as in CAMotics
    b_lo, b_hi = lo.copy(), hi.copy()
    if b_hi[2] - b_lo[2] < 2.0:
        p = np.array([lo[0], lo[1], lo[2] - 2.0])
        b_lo, b_hi = np.minimum(b_lo, p), np.maximum(b_hi, p)
    m = (b_hi - b_lo) * float(margin_percent) / 100.0
    b_lo, b_hi = np.minimum(b_lo, b_lo - m), np.maximum(b_hi, b_hi + np.array([m[0], m[1], 0.0]))
    return np.concatenate([b_lo, b_hi])


def parse_stock_option(text, motions=None, tools=None, margin_mm: float = 5.0) -> Stock:
    """``--stock XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX`` | ``auto`` | a mesh (.stl/.obj/.3mf) | a
    ``.camotics.json`` | ``cylinder:AXIS:RADIUS:LENGTH[:X,Y,Z]`` (round bar along the program's
    x, y or z from its end face centred at X,Y,Z, default program zero). ``auto`` needs the
    motions and tools."""
    s = str(text).strip()
    if s.lower().startswith("cylinder:"):
        parts = s.split(":")
        form = "cylinder:AXIS:RADIUS:LENGTH[:X,Y,Z] (mm)"
        if len(parts) not in (4, 5):
            raise OrthoglideError(f"--stock {s}: expected {form}")
        vals = {}
        for name, v in (("radius", parts[2]), ("length", parts[3])):
            try:
                vals[name] = float(v)
            except ValueError:
                raise OrthoglideError(f"--stock {s}: the cylinder's {name} {v!r} is not a number; "
                                      f"expected {form}") from None
        base = (0.0, 0.0, 0.0)
        if len(parts) == 5:
            try:
                base = tuple(float(v) for v in parts[4].split(","))
            except ValueError:
                base = ()
            if len(base) != 3:
                raise OrthoglideError(f"--stock {s}: the end face centre {parts[4]!r} must be X,Y,Z; "
                                      f"expected {form}")
        try:
            return Stock.from_cylinder(parts[1], vals["radius"], vals["length"], base, source=f"--stock {s}")
        except OrthoglideError as e:
            raise OrthoglideError(f"--stock {s}: {e.message}") from None
    if s.lower() == "auto":
        if motions is None:
            raise OrthoglideError("--stock auto needs the program's motions")
        return Stock.from_box(auto_stock_box(motions, tools or {}, margin_mm), source="auto",
                              assumed=f"a guessed stock (--stock auto: the cutting moves' box plus a "
                                      f"{margin_mm:g} mm margin), not a stated one")
    low = s.lower()
    if low.endswith(".json"):
        return stock_from_camotics(s, motions, tools)
    if low.endswith((".stl", ".obj", ".3mf", ".off", ".ply")):
        return Stock.from_mesh(s)
    try:
        vals = [float(v) for v in s.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 6:
        raise OrthoglideError(f"--stock {s}: expected XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX (mm), 'auto' or a mesh file")
    return Stock.from_box(vals, source="--stock")


def auto_stock_box(motions, tools=None, margin_mm: float = 5.0) -> np.ndarray:
    """The box of the cutting moves (feeds and arcs; tool tip path widened by the cutter radius)
    with ``margin_mm`` sideways and below.

    Its top is program Z0 when the program cuts below Z0 and every rapid ends at or above it:
    CAM systems put program zero at the top of the stock by default, and feeds above it are then
    in the air (lead-ins, or the G1 repositioning moves some posts write instead of G0).
    Otherwise the top is the highest level at which the tool cuts laterally (a feed or arc with
    an XY component, at its higher end), not the highest point a feed reaches: a plunge
    ``G1 Z-1`` from Z5 starts in the air, and a stock up to Z5 would make every rapid down to
    the clearance plane a crash. A program that only drills (vertical feeds only) then gets its
    top at the highest start of its vertical feeds: the R plane of canned cycles, the highest
    level the program treats as clear of the work. Cutting moves wholly above the top (a
    lateral feed there cannot be, a retract can) do not widen the box."""
    seg = motion_segments(motions)
    cut = seg.kind != canon.RAPID
    if not np.any(cut):
        raise OrthoglideError("--stock auto: the program has no cutting moves")
    d = seg.end - seg.start
    lateral = cut & (np.hypot(d[:, 0], d[:, 1]) > 1e-6)
    # every rapid ends at or above Z0 (a retract from the cut depth starts below it)
    rapid = ~cut
    rapids_clear = not np.any(rapid) or float(seg.end[rapid, 2].min()) >= -1e-9
    cuts_below_zero = float(np.minimum(seg.start[cut, 2], seg.end[cut, 2]).min()) < -1e-9
    if cuts_below_zero and rapids_clear:
        top = 0.0
    elif np.any(lateral):
        top = float(np.maximum(seg.start[lateral, 2], seg.end[lateral, 2]).max())
    else:
        top = float(seg.start[cut, 2].max())       # drilling only: the R plane
    # the part of each cutting segment at or below the top (a plunge from above the R plane)
    cut &= np.minimum(seg.start[:, 2], seg.end[:, 2]) <= top + 1e-9
    s, e = seg.start[cut].copy(), seg.end[cut].copy()
    for p, q in ((s, e), (e, s)):
        # the same slack as the filter: then q is at or below top + 1e-9 < p, no 0 / 0
        above = p[:, 2] > top + 1e-9
        t = (p[above, 2] - top) / (p[above, 2] - q[above, 2])
        p[above] = p[above] + t[:, None] * (q[above] - p[above])
    pts = np.vstack([s, e])
    # widened by the radius of the tools described (a program without M6 runs with the only
    # one); a tool nobody described widens nothing: the guess stays no bigger than the path
    def radius(t):
        t = int(t)
        return _tool_for(tools, t).diameter_mm / 2 if tools and (t in tools or len(tools) == 1) else 0.0
    radii = np.array([radius(t) for t in seg.tool[cut]])
    r = np.concatenate([radii, radii])
    lo = np.array([np.min(pts[:, 0] - r), np.min(pts[:, 1] - r), pts[:, 2].min()])
    hi = np.array([np.max(pts[:, 0] + r), np.max(pts[:, 1] + r), top])
    if hi[2] - lo[2] < 1e-6:     # a single-level engraving still needs some thickness
        lo[2] -= max(margin_mm, 1.0)
    lo[:2] -= margin_mm
    hi[:2] += margin_mm
    lo[2] -= margin_mm
    return np.concatenate([lo, hi])


MIN_RELATIVE_TOOL_TOLERANCE = 0.0025   # of the cutter radius: finer, a ball needs > 800 vertices


def tool_tolerance_for(motions, stock_box, tools: dict | None = None,
                       arc_tolerance_mm: float = ARC_TOLERANCE_MM) -> float:
    """The tool tolerance (mm) the simulation uses by default: the mean cut depth / 150, between
    0.005 and 0.1 mm. Why: a circumscribed tool removes a skin of extra material over the cut
    surface whose mean thickness is a fixed share of the tolerance (about 0.25-0.3 of it for ball
    ends: bear.nc +0.11 % at 0.05 mm over 13.5 mm mean depth, wave.gcode +0.98 % over 1.25 mm),
    while the removed volume is the cut area times the mean depth: the relative excess is
    about 0.3 tol / depth. depth / 150 keeps it near 0.2 %, well inside the 0.5 % the height-map
    check allows, for shallow reliefs as for deep ones. The mean depth is that of the cutting
    path below the stock top, weighted by its XY length (a relief's mean height under the top).
    Deep cuts get a coarser tool and run faster: bear.nc (13.5 mm) at 0.09 mm is +0.22 % against
    the height map (+0.13 % at 0.05 mm) with 60 vertices per ball instead of 99, ~30 % less CPU.
    With ``tools``, never finer than 0.25 % of the largest cutter radius used below the top: a
    ball's vertex count grows as radius / tol (730 for wave's 6.25 mm ball at 0.0084 mm), so a
    big ball on a very shallow relief is simulated coarser than the 0.2 % aim rather than for
    minutes."""
    seg = motions if isinstance(motions, Segments) else motion_segments(motions, arc_tolerance_mm)
    top = float(np.asarray(stock_box, float).reshape(6)[5])
    d = seg.end - seg.start
    z_mid = 0.5 * (seg.start[:, 2] + seg.end[:, 2])
    w = np.hypot(d[:, 0], d[:, 1]) * ((seg.kind != canon.RAPID) & (z_mid < top))
    if w.sum() <= 0:
        return TOOL_TOLERANCE_MM
    depth = float(np.sum(w * (top - z_mid)) / w.sum())
    floor = MIN_TOOL_TOLERANCE_MM
    if tools:
        radius = max(_tool_for(tools, t).diameter_mm / 2 for t in np.unique(seg.tool[w > 0]))
        floor = max(floor, MIN_RELATIVE_TOOL_TOLERANCE * radius)
    return float(np.clip(depth / RELIEF_DEPTH_PER_TOLERANCE, floor, max(floor, MAX_TOOL_TOLERANCE_MM)))


# --------------------------------------------------------------------------- motions to segments
@dataclass
class Segments:
    """Motions cut into straight segments (arcs as chords), tool tip positions, program frame."""
    start: np.ndarray     # (K, 3)
    end: np.ndarray
    motion: np.ndarray    # (K,) index into the motions array
    kind: np.ndarray      # RAPID / FEED / ARC of the motion
    line: np.ndarray
    file: np.ndarray
    tool: np.ndarray
    spindle_rpm: np.ndarray

    def __len__(self):
        return len(self.motion)


def arc_chord_counts(geo: arcs.Arcs, sagitta_mm: float) -> np.ndarray:
    """Chords per arc so that each chord's sagitta stays within ``sagitta_mm``."""
    r = np.maximum(geo.r0, geo.r1)
    # chord angle with sagitta r (1 - cos(a/2)) <= tol
    c = np.clip(1.0 - sagitta_mm / np.maximum(r, 1e-12), -1.0, 1.0)
    step = np.maximum(2.0 * np.arccos(c), 1e-6)
    return np.maximum(1, np.ceil(geo.turn_angle / step)).astype(int)


def motion_segments(motions, arc_tolerance_mm: float = ARC_TOLERANCE_MM,
                    max_length_mm: float | None = None) -> Segments:
    """Rapids, feeds and arcs as straight segments of the tool tip (position - tool offset)."""
    mv_idx = np.flatnonzero(np.isin(motions["kind"], canon.MOTION_KINDS))
    mv = motions[mv_idx]
    arc = mv["kind"] == canon.ARC
    counts = np.ones(len(mv), dtype=np.int64)
    geo = None
    if np.any(arc):
        geo = arcs.geometry(mv[arc])
        counts[arc] = arc_chord_counts(geo, arc_tolerance_mm)
    if max_length_mm:
        # arcs: chord length ~ r * sweep / n (bounded above); lines: their length
        length = np.linalg.norm(mv["end"] - mv["start"], axis=1)
        if geo is not None:
            length[arc] = np.maximum(geo.r0, geo.r1) * geo.turn_angle + np.abs(geo.axial)
        counts = np.maximum(counts, np.ceil(length / max_length_mm).astype(np.int64))
    ends = np.cumsum(counts)
    total = int(ends[-1]) if len(ends) else 0
    arc_rank = np.cumsum(arc) - 1                # index of each arc motion within geo
    first_seg = ends - counts
    g = np.arange(total, dtype=np.int64)
    owner = np.searchsorted(ends, g, side="right")
    j = g - first_seg[owner]
    t0, t1 = j / counts[owner], (j + 1) / counts[owner]
    s = mv["start"][owner] + t0[:, None] * (mv["end"] - mv["start"])[owner]
    e = mv["start"][owner] + t1[:, None] * (mv["end"] - mv["start"])[owner]
    if geo is not None:
        sel = arc[owner]
        k = arc_rank[owner[sel]]
        s[sel] = geo.points(t0[sel], k)
        e[sel] = geo.points(t1[sel], k)
        # exact end points (no drift from the arc formula where rs274 rounded the radius)
        last = sel & (j == counts[owner] - 1)
        e[last] = mv["end"][owner[last]]
        firsts = sel & (j == 0)
        s[firsts] = mv["start"][owner[firsts]]
    off = mv["tool_offset"][owner]
    return Segments(start=s - off, end=e - off, motion=mv_idx[owner], kind=mv["kind"][owner],
                    line=mv["line"][owner], file=mv["file"][owner], tool=mv["tool"][owner],
                    spindle_rpm=mv["spindle_rpm"][owner])


def _with_a_tool(seg: Segments, tools: dict) -> Segments:
    """The segments made with a tool in the spindle. T0 is LinuxCNC's "no tool": the rapids of an
    empty spindle (a program's first moves, before its first tool change) carry nothing that can
    cut or crash, so they are left out unless T0 is described (``tooling.with_assumed_tools``
    gives T0 a tool when the program cuts with it, and a lone tool stands for every number). A
    feed with no tool stays, and needs its tool like any other."""
    if 0 in tools or len(tools) == 1 or not len(seg) or not np.any(seg.tool == 0):
        return seg
    keep = (seg.tool != 0) | (seg.kind != canon.RAPID)
    return Segments(**{f: getattr(seg, f)[keep] for f in Segments.__dataclass_fields__})


def _tool_for(tools: dict, number: int) -> Tool:
    t = tools.get(int(number))
    if t is None:
        if len(tools) == 1:                 # a program without M6 runs with the only tool
            return next(iter(tools.values()))
        raise OrthoglideError(f"tool T{int(number)} is not in the tool table "
                              f"(known: {', '.join(f'T{k}' for k in sorted(tools)) or 'none'}); "
                              f"give it with --tool {int(number)}:SHAPE:DIAMETER")
    return t


# ------------------------------------------------------------------------------------------- fit
def fit_points(stock) -> np.ndarray:
    """The stock's points the fit is judged on (program frame): a mesh's vertices, a box's corners."""
    box = stock.box_mm if isinstance(stock, Stock) else np.asarray(stock, float).reshape(6)
    if isinstance(stock, Stock) and stock.solid is not None and stock.source not in ("box", "auto", "--stock"):
        return np.asarray(manifold_to_trimesh(stock.solid).vertices, float)
    return np.array([[box[i], box[j], box[k]] for i in (0, 3) for j in (1, 4) for k in (2, 5)], float)


def check_fit(stock, machine: Machine, motions=None, files=None) -> list[Finding]:
    """STOCK_OUTSIDE_CUBE when the stock (or the machine file's fixture box), placed by the program
    origin, is not inside the cube; the overhang per face of the machine's cube, mm. On a table
    machine at every table orientation the program visits (``stock_table.check_fit``, which needs
    the ``motions``)."""
    from . import table as stock_table
    if machine.has_table:
        return stock_table.check_fit(stock, machine, motions, files)
    out = []
    objects = [("stock", stock)] if stock is not None else []
    if machine.fixture_box_mm is not None:
        objects.append(("fixture", np.asarray(machine.fixture_box_mm, float)))
    for what, obj in objects:
        P = machine.to_machine(fit_points(obj), 0.0)
        lo, hi = P.min(0), P.max(0)
        over = np.concatenate([np.maximum(machine.cube_min - lo, 0.0), np.maximum(hi - machine.cube_max, 0.0)])
        over = over[[0, 3, 1, 4, 2, 5]]         # -X, +X, -Y, +Y, -Z, +Z
        if np.all(over <= 1e-6):
            continue
        faces = ", ".join(f"{n} {v:.3f} mm" for n, v in zip(FACE_NAMES, over) if v > 1e-6)
        text = (f"the {what} does not fit in the workspace cube once placed at the program origin "
                f"{np.array2string(machine.program_origin, precision=3)} mm; overhang past the "
                f"cube's faces (machine frame): {faces}")
        if isinstance(obj, Stock) and obj.assumed:
            # the path itself is checked against the cube (OUT_OF_WORKSPACE); a guessed box around it
            # says nothing certain about the material
            out.append(Finding(WARNING, "STOCK_OUTSIDE_CUBE", None,
                               text + f"; a warning, not an error: it rests on {obj.assumed} (give the "
                                      f"real stock with --stock or PART.camotics.json)"))
        else:
            out.append(Finding(ERROR, "STOCK_OUTSIDE_CUBE", None, text))
    return out


def _file_name(files, index):
    if files and 0 <= int(index) < len(files):
        return files[int(index)]
    return None


# -------------------------------------------------------------------------------------- simulate
@dataclass
class SimResult:
    """The machined part and what the simulation found (program frame, mm)."""
    part: object                       # manifold3d.Manifold
    stock: Stock
    stock_volume_mm3: float
    part_volume_mm3: float
    removed_volume_mm3: float
    part_bbox_mm: np.ndarray           # (6,) or NaN if nothing is left
    findings: list = field(default_factory=list)
    segments: int = 0                  # straight segments after arcs were split
    cutting_segments: int = 0          # of them, those that touch the stock
    sweeps: int = 0                    # hulls after merging runs
    tool_tolerance_mm: float = TOOL_TOLERANCE_MM
    arc_tolerance_mm: float = ARC_TOLERANCE_MM
    elapsed_s: float = 0.0
    worker_peak_mb: float = 0.0        # largest resident set of a worker process (0: none ran)
    probes: list = field(default_factory=list)   # ProbeContact per probe move, in program order

    @property
    def watertight(self) -> bool:
        """manifold3d results are closed oriented 2-manifolds unless it reports an error."""
        return self.part.status().name == "NoError"

    def to_trimesh(self):
        return manifold_to_trimesh(self.part)

    def summary(self) -> dict:
        return {
            "stock_volume_mm3": self.stock_volume_mm3,
            "removed_volume_mm3": self.removed_volume_mm3,
            "part_volume_mm3": self.part_volume_mm3,
            "part_bbox_mm": [float(v) for v in self.part_bbox_mm],
            "stock_box_mm": [float(v) for v in self.stock.box_mm],
            "segments": self.segments,
            "cutting_segments": self.cutting_segments,
            "sweeps": self.sweeps,
            "part_triangles": int(self.part.num_tri()),
            "part_watertight": self.watertight,
            "tool_tolerance_mm": self.tool_tolerance_mm,
            "arc_tolerance_mm": self.arc_tolerance_mm,
            "elapsed_s": self.elapsed_s,
            "worker_peak_mb": self.worker_peak_mb,
            "probes": [p.to_dict() for p in self.probes],
        }


@dataclass
class ProbeContact:
    """Where the simulation ends one probe move (tool tip in the records' absolute frame, mm), and
    what LinuxCNC's motion controller would say of it (``problem``: its error text, "" if none)."""
    line: int
    file: int
    variant: int                       # G38.n's n
    tool: int
    target_mm: np.ndarray              # (3,) the programmed target
    end_mm: np.ndarray                 # (3,) where the simulation stops it
    tripped: bool                      # the probe met (G38.2/.3) or left (G38.4/.5) the stock
    problem: str = ""

    def to_dict(self) -> dict:
        return {"line": self.line, "code": f"G38.{self.variant}", "tripped": self.tripped,
                "target_mm": [float(v) for v in self.target_mm],
                "end_mm": [float(v) for v in self.end_mm], "problem": self.problem or None}


PROBE_CONTACT_STEP_MM = 1e-3      # the trip point is bisected to this along the probe move
PROBE_CONTACT_MM3 = 1e-9          # any overlap of the tool's solid with the material is contact


def probes_to_contact(motions: np.ndarray, solids: dict, stock: Stock):
    """The motions with every probe move ended where it trips, and the next move starting there
    (the machine stops at the trip, not at rs274's rest point): G38.2/G38.3 where the tool's
    solid first meets the material, G38.4/G38.5 where it first leaves it, the material being the
    stock minus what the moves before have swept (only those near the probe are subtracted). A
    probe that never trips runs to its target. Returns (motions, [ProbeContact]); a contact's
    ``problem`` is LinuxCNC's error for a G38.2/G38.4 that starts tripped or never trips."""
    import manifold3d as mf
    kind = motions["kind"]
    rows = np.flatnonzero(kind == canon.PROBE)
    if not len(rows):
        return motions, []
    out = motions.copy()
    moves = np.flatnonzero(np.isin(kind, canon.MOTION_KINDS))
    contacts = []
    sb = stock.box_mm
    before = []          # Segments of the moves made so far (final: earlier probes are settled)
    done = 0
    for i in rows.tolist():
        before.append(motion_segments(out[done:i]))
        done = i + 1
        n = int(out["turns"][i])
        away = n in canon.PROBE_AWAY
        a, b = out["start"][i].copy(), out["end"][i].copy()
        target = b.copy()
        tool = int(out["tool"][i])
        pts = solids[tool].cutter_points
        off = out["tool_offset"][i]
        tips = np.array([a, b]) - off
        lo, hi = tips.min(axis=0) + pts.min(axis=0), tips.max(axis=0) + pts.max(axis=0)
        material = None
        if not (np.any(hi < sb[:3]) or np.any(lo > sb[3:])):
            material = stock.solid
            cuts = []
            for sg in before:
                if not len(sg):
                    continue
                sel = ((sg.kind != canon.PROBE) & np.any(np.abs(sg.end - sg.start) > 1e-12, axis=1)
                       & np.isin(sg.tool, list(solids)))      # not the empty spindle's (T0)
                for k in np.flatnonzero(sel).tolist():
                    cp = solids[int(sg.tool[k])].cutter_points
                    path = np.array([sg.start[k], sg.end[k]])
                    if np.all(path.min(axis=0) + cp.min(axis=0) <= hi) and \
                            np.all(path.max(axis=0) + cp.max(axis=0) >= lo):
                        cuts.append(_hull_of(cp, path))
            if cuts:
                material = mf.Manifold.batch_boolean([material] + cuts, mf.OpType.Subtract)

        def overlaps(t0, t1):
            """The tool swept from a + t0 (b - a) to a + t1 (b - a) meets the material."""
            if material is None:
                return False
            path = np.array([a + t0 * (b - a), a + t1 * (b - a)]) - off
            return (_hull_of(pts, path) ^ material).volume() > PROBE_CONTACT_MM3

        length = float(np.linalg.norm(b - a))
        step = min(1.0, PROBE_CONTACT_STEP_MM / length) if length > 0 else 1.0

        def touching(t):
            """The tool at a + t (b - a) is within one bisection step of the material along the
            move (a probe that ended on a surface rests up to a step short of it)."""
            return overlaps(t - step, t + step)

        problem = ""
        if not away:
            if touching(0.0):
                tripped = True
                if n == 2:
                    problem = "Probe is already tripped when starting G38.2 or G38.3 move"
            elif length > 0 and overlaps(0.0, 1.0):
                tripped = True
                t_lo, t_hi = 0.0, 1.0          # clear at t_lo, meets by t_hi
                while (t_hi - t_lo) * length > PROBE_CONTACT_STEP_MM:
                    mid = 0.5 * (t_lo + t_hi)
                    t_lo, t_hi = (t_lo, mid) if overlaps(0.0, mid) else (mid, t_hi)
                b = a + t_lo * (b - a)
            else:
                tripped = False
                if n == 2:
                    problem = "G38.2 move finished without making contact"
        else:
            if not touching(0.0):
                tripped = True                 # already clear: it trips at once
                b = a.copy()
                if n == 4:
                    problem = "Probe is already clear when starting G38.4 or G38.5 move"
            elif touching(1.0):
                tripped = False
                if n == 4:
                    problem = "G38.4 move finished without breaking contact"
            else:
                tripped = True
                t_lo, t_hi = 0.0, 1.0          # in contact at t_lo, clear at t_hi
                while (t_hi - t_lo) * length > PROBE_CONTACT_STEP_MM:
                    mid = 0.5 * (t_lo + t_hi)
                    t_lo, t_hi = (mid, t_hi) if touching(mid) else (t_lo, mid)
                b = a + t_hi * (b - a)
        out["end"][i] = b
        contacts.append(ProbeContact(int(out["line"][i]), int(out["file"][i]), n, tool, target, b,
                                     bool(tripped), problem))
        later = moves[moves > i]
        if len(later):
            # the next move starts where the probe stopped; events between stay there too
            j = int(later[0])
            out["start"][j] = b
            out["start"][i + 1:j] = b
            out["end"][i + 1:j] = b
    return out, contacts


def probe_findings(contacts, stock: Stock, files=None, tool_sources=None) -> list[Finding]:
    """PROBE_NO_CONTACT where LinuxCNC's motion controller would stop the program at a probe
    (``ProbeContact.problem``), one finding per kind of problem (its first probe, and how many
    more): an error on the stated stock and tool, else a warning saying what it rests on."""
    out = []
    problems = {}
    for c in contacts:
        if c.problem:
            problems.setdefault(c.problem, []).append(c)
    for problem, cs in problems.items():
        c = cs[0]
        why = "; ".join(sorted({w for w in (_assumptions("PROBE_NO_CONTACT", x.tool, stock, tool_sources or {})
                                            for x in cs) if w}))
        more = sorted({x.line for x in cs[1:]})
        msg = (f"G38.{c.variant} towards X{c.target_mm[0]:.3f} Y{c.target_mm[1]:.3f} "
               f"Z{c.target_mm[2]:.3f}: LinuxCNC would stop the program here (\"{problem}\") on this "
               "stock" + (f"; so would {len(cs) - 1} more probe move(s) (line(s) "
                          f"{', '.join(map(str, more[:10]))}{' ...' if len(more) > 10 else ''})" if len(cs) > 1 else ""))
        sev = ERROR
        if why:
            sev, msg = WARNING, f"{msg}; a warning, not an error: it rests on {why}"
        out.append(Finding(sev, "PROBE_NO_CONTACT", c.line, msg, file=_file_name(files, c.file)))
    return out


def _merge_runs(seg: Segments, keep: np.ndarray, solids: dict, stock_top: float) -> np.ndarray:
    """Group ids for the kept segments. A run merges consecutive, continuous segments of one
    tool and one kind whose tip path lies on one vertical plane, heads one way along it and is
    convex seen from below (slope non-decreasing, a plunge first, a retract last). For a tool whose
    horizontal sections never shrink upwards, path (+) tool equals hull(path) (+) tool below the
    run's lowest tip + flute length: a point above the path within the tool's reach is inside the
    tool anyway. So the hull of the run is exact in the stock when the flutes reach its top."""
    idx = np.flatnonzero(keep)
    gid = np.full(len(seg), -1, dtype=np.int64)
    if not len(idx):
        return gid
    s, e = seg.start, seg.end
    d = e - s
    h = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(h > 1e-9, d[:, 2] / h, np.where(d[:, 2] < 0, -np.inf, np.inf))
    ux = np.where(h > 1e-9, d[:, 0] / np.where(h > 0, h, 1), 0.0)
    uy = np.where(h > 1e-9, d[:, 1] / np.where(h > 0, h, 1), 0.0)
    reach = {t: solids[t].reach_mm for t in solids}
    sl, uxl, uyl, hl = slope.tolist(), ux.tolist(), uy.tolist(), (h > 1e-9).tolist()
    kind, tool, rpm = seg.kind.tolist(), seg.tool.tolist(), (seg.spindle_rpm != 0).tolist()
    cont = np.zeros(len(seg), dtype=bool)
    cont[1:] = np.all(np.abs(s[1:] - e[:-1]) <= 1e-9, axis=1) & keep[1:] & keep[:-1]
    contl, zs, ze = cont.tolist(), s[:, 2].tolist(), e[:, 2].tolist()
    sx, sy = s[:, 0].tolist(), s[:, 1].tolist()
    g = -1
    run_dir = None
    run_slope = -math.inf
    run_zmin = math.inf
    run_origin = (0.0, 0.0)
    for i in idx.tolist():
        ok = contl[i] and kind[i] == kind[i - 1] and tool[i] == tool[i - 1] and rpm[i] == rpm[i - 1] \
            and kind[i] != canon.RAPID
        if ok and sl[i] < run_slope - 1e-9:
            ok = False
        if ok and hl[i]:
            if run_dir is None:
                run_dir = (uxl[i], uyl[i])
            else:
                # same direction and on the run's line (lateral offset of this start)
                dot = uxl[i] * run_dir[0] + uyl[i] * run_dir[1]
                lat = abs((sx[i] - run_origin[0]) * run_dir[1] - (sy[i] - run_origin[1]) * run_dir[0])
                ok = dot > 1 - 1e-12 and lat <= 1e-7
        zmin = min(run_zmin, zs[i], ze[i]) if ok else min(zs[i], ze[i])
        if ok and zmin + reach[tool[i]] < stock_top - 1e-9:
            ok = False
        if not ok:
            g += 1
            run_dir = (uxl[i], uyl[i]) if hl[i] else None
            run_origin = (sx[i], sy[i])
            zmin = min(zs[i], ze[i])
        run_slope = sl[i]
        run_zmin = zmin
        gid[i] = g
    return gid


def _within_top_section(points: np.ndarray) -> bool:
    """Every point of the polyhedron lies, seen from above, inside its top face (the highest
    points' polygon): then its horizontal sections never shrink upwards (the section at any
    height holds every lower one, by convexity), so the tool moved straight up from p sweeps,
    up to its top, nothing outside the tool at p."""
    z = points[:, 2]
    top = points[z >= z.max() - 1e-12, :2]
    if len(top) < 3:
        return False
    c = top.mean(axis=0)
    ring = top[np.argsort(np.arctan2(top[:, 1] - c[1], top[:, 0] - c[0]))]
    edge = np.roll(ring, -1, axis=0) - ring
    rel = points[:, None, :2] - ring[None, :, :]
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    return bool(np.all(cross >= -1e-12))


def _retracts_inside_previous(paths, offsets, group_tool, solids, stock_top: float) -> np.ndarray:
    """Per group: it is one straight move up from where the group before it ended, with the same
    tool, whose cutter's sections never shrink upwards (``_within_top_section``) and whose flutes
    reach the stock top from the start. In the stock, its cutter sweep is then inside the tool
    at that start, which the group before has already cut: it meets no material and removes none.
    (The material-top screen cannot see this: the retract's bottom is the cut's own.)"""
    G = len(offsets) - 1
    out = np.zeros(G, dtype=bool)
    if G < 2:
        return out
    grows = {t: _within_top_section(sol.cutter_points) for t, sol in solids.items()}
    n_pts = np.diff(offsets)
    a, b = paths[offsets[:-1]], paths[offsets[:-1] + 1]
    prev_end = paths[offsets[:-1] - 1]
    reach = np.array([solids[int(t)].reach_mm for t in group_tool])
    out[1:] = ((n_pts[1:] == 2) & (group_tool[1:] == group_tool[:-1])
               & np.all(np.abs(a[1:, :2] - b[1:, :2]) <= 1e-12, axis=1) & (b[1:, 2] > a[1:, 2])
               & np.all(np.abs(a[1:] - prev_end[1:]) <= 1e-9, axis=1)
               & (a[1:, 2] + reach[1:] >= stock_top)
               & np.array([grows[int(t)] for t in group_tool[1:]], dtype=bool))
    return out


CUTTER_CUT_STEP_MM = 0.05    # the heights the union's cutters are cut off at (fewer distinct solids)


def _cutters_below(solids, tools: np.ndarray, need_mm: np.ndarray):
    """The cutter of each sweep for the union, cut off by a horizontal plane at least ``need_mm``
    above its tip (rounded up to CUTTER_CUT_STEP_MM), when that is below its top. Exact for the
    part: every point of hull(tool + path) at a height z is t + c with c in the hull of the path
    (c_z >= its lowest tip), so where z is at most the material's highest under the sweep, t lies
    in the cut-off tool, and the cut-off hull is inside the full one. The rest of the sweep is in
    the air: fewer triangles (15 % on the generated relief) for the same part.
    Returns (point sets, index of each sweep's)."""
    import manifold3d as mf
    sets, index, variant = [], {}, np.zeros(len(tools), dtype=np.int64)
    steps = np.ceil(np.asarray(need_mm, float) / CUTTER_CUT_STEP_MM - 1e-9).astype(np.int64)
    for i, (t, k) in enumerate(zip(np.asarray(tools).tolist(), steps.tolist())):
        sol = solids[int(t)]
        height = k * CUTTER_CUT_STEP_MM
        key = (int(t), k) if 0 < height < sol.reach_mm else (int(t), None)
        if key not in index:
            pts = sol.cutter_points
            if key[1] is not None:
                cut = mf.Manifold.hull_points(pts).trim_by_plane((0.0, 0.0, -1.0), -height)
                pts = np.array(cut.to_mesh64().vert_properties, dtype=np.float64)[:, :3]
            index[key] = len(sets)
            sets.append(pts)
        variant[i] = index[key]
    return sets, variant


def _box_manifold(lo, hi):
    import manifold3d as mf
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return mf.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def _hull_of(points: np.ndarray, path: np.ndarray):
    import manifold3d as mf
    return mf.Manifold.hull_points((path[:, None, :] + points[None, :, :]).reshape(-1, 3))


def _union_tree(solids, fan_in: int = _UNION_FAN_IN):
    """Union of a chronological list of solids by a tree of small batches, each level evaluated
    before the next: neighbours in time are neighbours in space, so their overlaps vanish early
    and the higher levels handle smaller meshes (about 15 % less CPU on bear.nc than one
    ``batch_boolean`` over the chunk, whose size-ordered reduction pairs far-apart sweeps)."""
    import manifold3d as mf
    while len(solids) > 1:
        solids = [mf.Manifold.batch_boolean(solids[i:i + fan_in], mf.OpType.Add)
                  if len(solids) - i > 1 else solids[i] for i in range(0, len(solids), fan_in)]
        for s in solids:
            s.status()                  # evaluate now: a lazy tree would be flattened again
    return solids[0]


def _union_chunk(job):
    """Worker: union of the hulls of one chunk of sweeps, clipped to (a margin around) the stock.
    Returns float64 vertices and triangles so the exact result crosses the process boundary."""
    paths, offsets, tool_points, tool_of, clip_lo, clip_hi = job
    hulls = []
    for k in range(len(offsets) - 1):
        hulls.append(_hull_of(tool_points[tool_of[k]], paths[offsets[k]:offsets[k + 1]]))
    u = _union_tree(hulls)
    u = u ^ _box_manifold(clip_lo, clip_hi)
    m = u.to_mesh64()
    return np.array(m.vert_properties, dtype=np.float64), np.array(m.tri_verts, dtype=np.uint64)


def _union_hulls(job):
    """Worker: ``_union_chunk`` for hulls given as point sets (``points[offsets[k]:offsets[k+1]]``
    each: the part-frame sweep pieces of a table machine, ``stock_table``)."""
    points, offsets, clip_lo, clip_hi = job
    import manifold3d as mf
    u = _union_tree([mf.Manifold.hull_points(points[offsets[k]:offsets[k + 1]]) for k in range(len(offsets) - 1)])
    u = u ^ _box_manifold(clip_lo, clip_hi)
    m = u.to_mesh64()
    return np.array(m.vert_properties, dtype=np.float64), np.array(m.tri_verts, dtype=np.uint64)


class _WorkerPool:
    """Worker processes started as ``python -m orthoglide_cam.sim.stock --union-worker`` (not fork:
    manifold's thread pool does not survive a fork; not multiprocessing spawn: it re-runs the
    caller's main script). Jobs and results travel pickled over the pipes; one driver thread per
    worker keeps both busy while the main thread collects results in order. The workers are in a
    process group of their own (the terminal's Ctrl-C goes to the command, which stops them) and
    die with the process that started them (``processes.die_with_parent``)."""

    def __init__(self, n: int):
        import os
        import subprocess
        import sys
        self.peak_mb = 0.0
        self.procs = []
        try:
            for _ in range(n):
                self.procs.append(subprocess.Popen(
                    [sys.executable, "-m", "orthoglide_cam.sim.stock", "--union-worker", "--parent", str(os.getpid())],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, process_group=0))
        except BaseException:
            self._kill()
            raise

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:       # an error or an interrupt: no result is wanted any more
            self._kill()
            return False
        for p in self.procs:
            try:
                p.stdin.close()
            except OSError:
                pass
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except Exception:
                p.kill()
                p.wait()
        return False

    def _kill(self):
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()
            for f in (p.stdin, p.stdout):
                try:
                    f.close()
                except OSError:
                    pass

    def _call(self, proc, fn, job):
        import pickle
        data = pickle.dumps((fn.__name__, job), protocol=pickle.HIGHEST_PROTOCOL)
        proc.stdin.write(len(data).to_bytes(8, "little") + data)
        proc.stdin.flush()
        head = proc.stdout.read(8)
        if len(head) < 8:
            raise OrthoglideError("a stock simulation worker process died")
        ok, value, peak_mb = pickle.loads(proc.stdout.read(int.from_bytes(head, "little")))
        self.peak_mb = max(self.peak_mb, peak_mb)
        if not ok:
            raise OrthoglideError(f"stock simulation worker failed: {value}")
        return value

    def map(self, fn, jobs):
        import queue
        from concurrent.futures import ThreadPoolExecutor
        free = queue.Queue()
        for p in self.procs:
            free.put(p)

        def run(job):
            p = free.get()
            try:
                return self._call(p, fn, job)
            finally:
                free.put(p)
        with ThreadPoolExecutor(max_workers=len(self.procs)) as ex:
            try:
                yield from ex.map(run, jobs)
            except BaseException as e:
                # the driver threads wait on the workers' pipes: end the workers first, or
                # leaving this block would wait for the chunks they are computing
                cleaning_up(e)
                self._kill()
                raise


def _worker_main(parent_pid: int | None = None):
    import pickle
    import signal
    import sys
    from ..processes import die_with_parent
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # the parent decides; it kills us when needed
    fns = {"_union_chunk": _union_chunk, "_union_hulls": _union_hulls}
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    while True:
        head = inp.read(8)
        if len(head) < 8:
            return
        name, job = pickle.loads(inp.read(int.from_bytes(head, "little")))
        try:
            res = (True, fns[name](job), peak_rss_mb())
        except Exception as e:  # sent back to the parent, which raises it with context
            res = (False, f"{type(e).__name__}: {e}", peak_rss_mb())
        data = pickle.dumps(res, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            out.write(len(data).to_bytes(8, "little") + data)
            out.flush()
        except BrokenPipeError:          # the parent went away (Ctrl-C): nothing to report to
            return


def _from_arrays(verts, tris):
    import manifold3d as mf
    if len(tris) == 0:
        return mf.Manifold()
    return mf.Manifold(mf.Mesh64(vert_properties=np.array(verts[:, :3], dtype=np.float64, order="C"),
                                 tri_verts=np.array(tris, dtype=np.uint64, order="C")))


class _Timeline:
    """Cuts in program order, for 'is there material here at this moment' questions.

    ``exhaustive`` (tests only: the reference the early clearing is compared with) subtracts
    every overlapping earlier cut from every sweep before judging it."""

    exhaustive = False

    def __init__(self, stock: Stock, paths, offsets, group_tool, solids, lo, hi):
        self.stock, self.paths, self.offsets = stock, paths, offsets
        self.group_tool, self.solids, self.lo, self.hi = group_tool, solids, lo, hi
        self._hulls = {}
        self.top = MaterialTop(paths, offsets, [solids[int(t)].tool for t in group_tool], stock.box_mm)
        self.inside_previous = _retracts_inside_previous(paths, offsets, group_tool, solids, float(stock.box_mm[5]))

    def clear(self, lo, hi, before_group: int) -> bool:
        """The box [lo, hi] provably holds no material before group ``before_group``
        (``material_top``: no boolean needed); False in the exhaustive reference."""
        return not self.exhaustive and self.top.clear(lo, hi, before_group)

    def clear_many(self, lo, hi, before_group) -> np.ndarray:
        """``clear`` for boxes (Q, 3), each before its own group (Q,)."""
        if self.exhaustive:
            return np.zeros(len(lo), dtype=bool)
        return self.top.clear_many(np.asarray(lo, float), np.asarray(hi, float), np.asarray(before_group))

    def hull(self, g):
        h = self._hulls.get(g)
        if h is None:
            path = self.paths[self.offsets[g]:self.offsets[g + 1]]
            h = _hull_of(self.solids[self.group_tool[g]].cutter_points, path)
            self._hulls[g] = h
        return h

    def material_met(self, sweep, lo, hi, before_group: int, threshold_mm3: float = 0.0) -> float:
        """Volume (mm^3) of stock still there, before group ``before_group``, inside ``sweep``;
        0 when no more than ``threshold_mm3`` of it is left.

        The earlier cuts are subtracted one by one, the latest first, each only while its box still
        meets what is left, and the answer is 0 as soon as no more than the threshold is left: what
        is left only shrinks with each cut, so the sweep is cleared by the few cuts around it (a
        retract by the cut it leaves, a rapid over a machined area by the passes under it), not by
        every earlier cut whose box overlaps its own. (One batch subtraction of all of them first
        unions them: 2-8 times the CPU on tort.ngc's crashes, and quadratic in the program where
        the rapids cross machined areas.) Where material is met, every overlapping cut has been
        subtracted: the volume reported is the exact one."""
        sb = self.stock.box_mm
        if np.any(hi < sb[:3]) or np.any(lo > sb[3:]) or self.clear(lo, hi, before_group):
            return 0.0
        inter = sweep ^ self.stock.solid
        v = inter.volume()
        if v <= threshold_mm3:
            return 0.0
        n = before_group
        prior = np.flatnonzero(np.all(self.lo[:n] <= hi, axis=1) & np.all(self.hi[:n] >= lo, axis=1))
        left_lo, left_hi = np.asarray(lo, float), np.asarray(hi, float)
        for g in prior[::-1].tolist():
            if np.any(self.lo[g] > left_hi) or np.any(self.hi[g] < left_lo):
                continue
            inter = inter - self.hull(g)
            v = inter.volume()
            if v <= threshold_mm3 and not self.exhaustive:
                return 0.0
            box = inter.bounding_box()
            left_lo, left_hi = np.asarray(box[:3], float), np.asarray(box[3:], float)
        return float(v) if v > threshold_mm3 else 0.0


def simulate(motions, tools: dict, stock: Stock, machine: Machine | None = None, *, progress=None,
             workers: int = 2, tool_tolerance_mm: float | None = None,
             arc_tolerance_mm: float = ARC_TOLERANCE_MM, files=None,
             chunk_sweeps: int = 256, tool_sources: dict | None = None) -> SimResult:
    """Cut ``stock`` with every motion and check the moments that matter. ``tools`` maps tool
    number -> ``machine.Tool`` (a program without M6 uses the only tool given). ``progress`` is
    called as ``progress(done, total)`` while chunks finish. ``workers`` processes share the
    unions (1 = in this process). ``tool_tolerance_mm`` None: ``tool_tolerance_for`` the
    program (finer for shallow reliefs). ``tool_sources`` (``tooling.ToolSource`` per tool): what
    of each tool is assumed; a finding resting on an assumed tool or stock is a warning."""
    import manifold3d as mf
    from . import table as stock_table
    if not isinstance(stock, Stock):
        stock = Stock.from_box(stock)
    if machine is not None and machine.has_table:
        # the tool turns relative to the part: the removal and its checks in the part frame
        return stock_table.simulate(motions, tools, stock, machine, progress=progress, workers=workers,
                                    tool_tolerance_mm=tool_tolerance_mm, arc_tolerance_mm=arc_tolerance_mm,
                                    files=files, chunk_sweeps=chunk_sweeps, tool_sources=tool_sources)
    t_start = time.perf_counter()
    if isinstance(motions, canon.Program):
        files = files or motions.files
        motions = motions.motions
    max_ramp = machine.max_ramp_angle_deg if machine is not None else 5.0
    seg = _with_a_tool(motion_segments(motions, arc_tolerance_mm), tools)
    if tool_tolerance_mm is None:
        tool_tolerance_mm = tool_tolerance_for(seg, stock.box_mm, tools)
    used = sorted({int(t) for t in np.unique(seg.tool)}) if len(seg) else []
    solids = {t: tool_solid(_tool_for(tools, t), tool_tolerance_mm) for t in used}
    motions, probes = probes_to_contact(motions, solids, stock)
    if probes:
        seg = _with_a_tool(motion_segments(motions, arc_tolerance_mm), tools)
    sb = stock.box_mm
    stock_top = float(sb[5])
    # ---- cull: cutter sweep bounding box against the stock box
    K = len(seg)
    # per tool, then per segment (a Python loop over the segments costs seconds on 1M motions)
    numbers = np.array(used, dtype=np.int64)
    of_seg = np.searchsorted(numbers, seg.tool) if K else np.zeros(0, np.int64)
    R = np.array([solids[t].cutter_points[:, :2].max() for t in used])[of_seg] if K else np.zeros(0)
    reach = np.array([solids[t].reach_mm for t in used])[of_seg] if K else np.zeros(0)
    lo = np.minimum(seg.start, seg.end) - np.column_stack([R, R, np.zeros(K)])
    hi = np.maximum(seg.start, seg.end) + np.column_stack([R, R, reach])
    eps = 1e-9
    touch = np.all(lo < sb[3:] - eps, axis=1) & np.all(hi > sb[:3] + eps, axis=1)
    zero_len = np.all(np.abs(seg.end - seg.start) < 1e-12, axis=1)
    # a probe move ends at first contact (probes_to_contact): it removes nothing and is no cut
    keep = touch & ~zero_len & (seg.kind != canon.PROBE)
    gid = _merge_runs(seg, keep, solids, stock_top)
    kept = np.flatnonzero(keep)
    G = int(gid.max()) + 1 if len(kept) else 0
    # ---- per group: path points (first start, then every end), tool, bbox
    if G:
        kg = gid[kept]
        first_of = np.flatnonzero(np.r_[True, kg[1:] != kg[:-1]])
        counts = np.diff(np.r_[first_of, len(kept)])
        offsets = np.r_[0, np.cumsum(counts + 1)]
        paths = np.empty((offsets[-1], 3))
        starts_at = offsets[:-1]
        paths[starts_at] = seg.start[kept[first_of]]
        pos = np.arange(len(kept)) - first_of[np.repeat(np.arange(G), counts)]
        paths[starts_at[np.repeat(np.arange(G), counts)] + 1 + pos] = seg.end[kept]
        group_tool = seg.tool[kept[first_of]].astype(int)
        glo = np.minimum.reduceat(lo[kept], first_of, axis=0)
        ghi = np.maximum.reduceat(hi[kept], first_of, axis=0)
    else:
        offsets = np.zeros(1, dtype=int)
        paths = np.zeros((0, 3))
        group_tool = np.zeros(0, dtype=int)
        glo = ghi = np.zeros((0, 3))
    # ---- the cuts in program order, for the moment checks and the screen (material_top): a
    # sweep that provably meets no material removes nothing, and is left out of the union
    timeline = _Timeline(stock, paths, offsets, group_tool, solids, glo, ghi)
    highest = timeline.top.highest_before(glo, ghi, np.arange(G)) if G else np.zeros(0)
    cutting = np.flatnonzero(~((glo[:, 2] >= highest) | timeline.inside_previous)) if G else np.zeros(0, int)
    # ---- union chunks (chronological: neighbouring sweeps overlap, so unions stay small), each
    # sweep's cutter cut off above the highest the material can be under it (_cutters_below)
    cutters, variant = _cutters_below(solids, group_tool[cutting], highest[cutting] - glo[cutting, 2])
    clip_lo, clip_hi = sb[:3] - 0.5, sb[3:] + 0.5
    jobs = []
    for a in range(0, len(cutting), chunk_sweeps):
        groups = cutting[a:a + chunk_sweeps]
        n_pts = offsets[groups + 1] - offsets[groups]
        rows = np.repeat(offsets[groups] - np.r_[0, np.cumsum(n_pts)[:-1]], n_pts) + np.arange(n_pts.sum())
        used_here = variant[a:a + chunk_sweeps]
        jobs.append((paths[rows], np.r_[0, np.cumsum(n_pts)], {int(v): cutters[v] for v in np.unique(used_here)},
                     used_here, clip_lo, clip_hi))
    pieces = []
    worker_peak_mb = 0.0
    if jobs:
        if workers > 1 and len(jobs) > 1:
            with _WorkerPool(min(workers, len(jobs))) as pool:
                for i, r in enumerate(pool.map(_union_chunk, jobs)):
                    pieces.append(_from_arrays(*r))
                    if progress:
                        progress(i + 1, len(jobs) + 1)
                worker_peak_mb = pool.peak_mb
        else:
            for i, job in enumerate(jobs):
                pieces.append(_from_arrays(*_union_chunk(job)))
                if progress:
                    progress(i + 1, len(jobs) + 1)
    part = mf.Manifold.batch_boolean([stock.solid] + pieces, mf.OpType.Subtract) if pieces else stock.solid
    stock_volume = stock.volume_mm3
    part_volume = float(part.volume())
    if progress:
        progress(len(jobs) + 1, len(jobs) + 1)
    # ---- the moment checks
    findings = _moment_checks(seg, gid, keep, solids, timeline, stock, max_ramp, files, tool_sources or {})
    findings += probe_findings(probes, stock, files, tool_sources)
    bb = np.asarray(part.bounding_box(), float) if not part.is_empty() else np.full(6, np.nan)
    return SimResult(part=part, stock=stock, stock_volume_mm3=stock_volume, part_volume_mm3=part_volume,
                     removed_volume_mm3=stock_volume - part_volume, part_bbox_mm=bb, findings=findings,
                     segments=K, cutting_segments=int(keep.sum()), sweeps=G,
                     tool_tolerance_mm=tool_tolerance_mm, arc_tolerance_mm=arc_tolerance_mm,
                     elapsed_s=time.perf_counter() - t_start, worker_peak_mb=worker_peak_mb,
                     probes=probes)


def _contact_threshold_mm3(solid: ToolSolid) -> float:
    # material thinner on average than the tool tolerance over the tool's section is not contact
    return max(1e-4, solid.tolerance_mm * math.pi * solid.radius_mm ** 2)


def _assumptions(code: str, tool: int, stock: Stock, tool_sources: dict, part: str = "cutter") -> str:
    """What an error finding would rest on that nobody stated ("" when only facts): the stock, the
    tool's shape and size, and, where the shank or the holder met the material, its flute length
    (where the shank starts) and its holder."""
    why = [stock.assumed] if stock.assumed else []
    src = tool_sources.get(int(tool))
    if src is not None:
        rests = {"shape", "diameter"} | ({"flute length"} if part in ("shank", "holder") else set()) \
            | ({"holder"} if part == "holder" else set())
        parts = [a for a in src.assumed if a in rests]
        if src.source == "assumed":
            why.append(f"an assumed tool T{int(tool)} (nobody described it)")
        elif parts:
            why.append(f"T{int(tool)}'s assumed {' and '.join(parts)} (from {src.source})")
    return "; ".join(why)


def _moment_checks(seg, gid, keep, solids, timeline: _Timeline, stock: Stock, max_ramp_deg, files,
                   tool_sources=None):
    out = {"RAPID_INTO_STOCK": [], "SPINDLE_OFF_CUT": [], "HOLDER_COLLISION": [], "PLUNGE_FLAT": []}
    counts = {k: 0 for k in out}
    erred = {k: False for k in out}
    sb = stock.box_mm
    G = len(timeline.offsets) - 1
    tool_sources = tool_sources or {}

    def add(code, sev, s, msg, part="cutter"):
        if sev == ERROR:
            why = _assumptions(code, int(seg.tool[s]), stock, tool_sources, part)
            g0 = first_deep_assumed
            if g0 is not None and gid[s] > g0 and code != "HOLDER_COLLISION":
                # the material met may be what a cut deeper than an assumed flute length left
                t0 = int(seg.tool[group_starts[g0]])
                why = "; ".join(w for w in (why, f"the material left above T{t0}'s assumed flute length "
                                                 f"from line {int(seg.line[group_starts[g0]])}") if w)
            if why:
                sev, msg = WARNING, f"{msg}; a warning, not an error: it rests on {why}"
        erred[code] |= sev == ERROR
        counts[code] += 1
        if counts[code] <= _MAX_FINDINGS_PER_CODE:
            out[code].append(Finding(sev, code, int(seg.line[s]), msg, file=_file_name(files, seg.file[s])))

    # a kept segment is compared with the cuts of the sweeps strictly before its own
    group_starts = np.flatnonzero(keep)[np.r_[True, np.diff(gid[keep]) != 0]] if np.any(keep) else np.zeros(0, int)
    reported_motion = set()
    # sweeps deeper below the stock top than their flutes reach (the shank and holder check)
    deep = np.zeros(G, dtype=bool)
    if G:
        zmin = np.minimum.reduceat(timeline.paths[:, 2], timeline.offsets[:-1])
        reach = np.array([solids[int(t)].reach_mm for t in np.unique(timeline.group_tool)])
        deep = zmin + reach[np.searchsorted(np.unique(timeline.group_tool), timeline.group_tool)] < sb[5] - 1e-9
    first_deep_assumed = next((g for g in np.flatnonzero(deep).tolist()
                               if "flute length" in getattr(tool_sources.get(int(seg.tool[group_starts[g]])),
                                                            "assumed", ("flute length",))), None)

    def groups_before(s):
        return int(gid[s])

    # rapids: the whole tool (cutter, shank, holder) against material still there; first the
    # screen for all of them at once (the boxes of the sweeps, from the points they are hulls of)
    rapids = np.flatnonzero((seg.kind == canon.RAPID) & keep)
    r_lo = np.minimum(seg.start[rapids], seg.end[rapids])
    r_hi = np.maximum(seg.start[rapids], seg.end[rapids])
    screened = {}
    for part in ("cutter", "shank", "holder"):
        p_lo, p_hi = r_lo.copy(), r_hi.copy()
        for t, sol in solids.items():
            pts = getattr(sol, f"{part}_points")
            if pts is not None:
                on = seg.tool[rapids] == t
                p_lo[on] += pts.min(0)
                p_hi[on] += pts.max(0)
        screened[part] = timeline.clear_many(p_lo, p_hi, gid[rapids])
    if not timeline.exhaustive:
        screened["cutter"] |= timeline.inside_previous[gid[rapids]]
    for i, s in enumerate(rapids.tolist()):
        sol = solids[int(seg.tool[s])]
        path = np.array([seg.start[s], seg.end[s]])
        for part, pts in (("cutter", sol.cutter_points), ("shank", sol.shank_points),
                          ("holder", sol.holder_points)):
            if pts is None or screened[part][i]:
                continue
            sweep = _hull_of(pts, path)
            blo, bhi = np.asarray(sweep.bounding_box()[:3]), np.asarray(sweep.bounding_box()[3:])
            v = timeline.material_met(sweep, blo, bhi, groups_before(s), _contact_threshold_mm3(sol))
            if v > _contact_threshold_mm3(sol):
                if int(seg.motion[s]) not in reported_motion:
                    reported_motion.add(int(seg.motion[s]))
                    add("RAPID_INTO_STOCK", ERROR, s,
                        f"rapid from X{seg.start[s][0]:.3f} Y{seg.start[s][1]:.3f} Z{seg.start[s][2]:.3f} "
                        f"to X{seg.end[s][0]:.3f} Y{seg.end[s][1]:.3f} Z{seg.end[s][2]:.3f} meets "
                        f"{v:.3f} mm^3 of material still there (the {part} of T{sol.tool.number})",
                        part=part)
                break
    # feeds with the spindle stopped: while it stays stopped, report the first feed that meets
    # material (one finding per stretch keeps a program that never starts it cheap to check)
    stopped = seg.spindle_rpm == 0
    stretch = np.cumsum(np.r_[True, stopped[1:] != stopped[:-1]])
    done_stretch = set()
    for g in range(G):
        s = int(group_starts[g])
        if seg.kind[s] == canon.RAPID or not stopped[s] or int(stretch[s]) in done_stretch:
            continue
        thr = _contact_threshold_mm3(solids[int(seg.tool[s])])
        v = timeline.material_met(timeline.hull(g), timeline.lo[g], timeline.hi[g], g, thr)
        if v > thr:
            done_stretch.add(int(stretch[s]))
            last = int(seg.line[np.flatnonzero(stretch == stretch[s])[-1]])
            add("SPINDLE_OFF_CUT", ERROR, s, f"feed removes {v:.3f} mm^3 of material with the spindle "
                                             f"stopped (it stays stopped through line {last})")
    # shank and holder: only where the flutes do not reach above the material; one finding per
    # stretch of consecutive sweeps that go deeper than the flutes (``deep``, above)
    hit_stretch = False
    for g in range(G):
        if not deep[g]:
            hit_stretch = False
            continue
        if hit_stretch:
            continue
        s = int(group_starts[g])
        sol = solids[int(seg.tool[s])]
        path = timeline.paths[timeline.offsets[g]:timeline.offsets[g + 1]]
        zmin = path[:, 2].min()
        above = None      # the tool sinks whole below the stock top: what holds it goes in too
        if zmin + sol.top_mm < sb[5] - 1e-9:
            r = sol.top_radius_mm
            above = revolve_profile([(r, sol.top_mm), (r, sb[5] - zmin + 1.0)],
                                    _revolution_count(r, sol.tolerance_mm))
        for name, pts in (("shank", sol.shank_points), ("holder", sol.holder_points),
                          (f"spindle side (above the tool's modelled {sol.top_mm:g} mm)", above)):
            if pts is None:
                continue
            sweep = _hull_of(pts, path)
            blo, bhi = np.asarray(sweep.bounding_box()[:3]), np.asarray(sweep.bounding_box()[3:])
            v = timeline.material_met(sweep, blo, bhi, g, _contact_threshold_mm3(sol))
            if v > _contact_threshold_mm3(sol):
                g_end = g
                while g_end + 1 < G and deep[g_end + 1]:
                    g_end += 1
                last = int(seg.line[int(group_starts[g_end])])
                add("HOLDER_COLLISION", ERROR, s,
                    f"the {name} of T{sol.tool.number} meets {v:.3f} mm^3 of material: the cut at "
                    f"Z{path[:, 2].min():.3f} is deeper than the flute length {sol.reach_mm:.3f} mm "
                    f"below the stock top Z{sb[5]:.3f}" + (f" (and stays so through line {last})"
                                                          if last != int(seg.line[s]) else ""), part=name)
                hit_stretch = True
                break
    # flat end mills going down steeper than the machine allows, into material
    d = seg.end - seg.start
    horiz = np.hypot(d[:, 0], d[:, 1])
    angle = np.degrees(np.arctan2(-d[:, 2], horiz))
    flat_tool = np.isin(seg.tool, [t for t, sol in solids.items() if sol.tool.shape == "flat"])
    cand = np.flatnonzero(keep & flat_tool & (seg.kind != canon.RAPID) & (d[:, 2] < 0) & (angle > max_ramp_deg + 1e-9))
    seen = set()
    unchecked = 0
    for s in cand.tolist():
        if int(seg.motion[s]) in seen:
            continue
        if counts["PLUNGE_FLAT"] >= _MAX_FINDINGS_PER_CODE:
            unchecked += 1              # enough said; each check costs a local boolean
            continue
        sol = solids[int(seg.tool[s])]
        sweep = _hull_of(sol.cutter_points, np.array([seg.start[s], seg.end[s]]))
        blo, bhi = np.asarray(sweep.bounding_box()[:3]), np.asarray(sweep.bounding_box()[3:])
        v = timeline.material_met(sweep, blo, bhi, groups_before(s), _contact_threshold_mm3(sol))
        if v > _contact_threshold_mm3(sol):
            seen.add(int(seg.motion[s]))
            add("PLUNGE_FLAT", WARNING, s,
                f"flat end mill T{sol.tool.number} goes down at {angle[s]:.1f} deg into material "
                f"(machine allows {max_ramp_deg:g} deg ramps); ramp or helix in instead")
    findings = []
    for code, lst in out.items():
        findings += lst
        if counts[code] > _MAX_FINDINGS_PER_CODE:
            sev = ERROR if erred[code] else WARNING
            findings.append(Finding(sev, code, None, f"{counts[code] - _MAX_FINDINGS_PER_CODE} more like this"))
    if unchecked:
        findings.append(Finding(WARNING, "PLUNGE_FLAT", None,
                                f"{unchecked} more descents steeper than {max_ramp_deg:g} deg not checked "
                                f"after the first {_MAX_FINDINGS_PER_CODE} plunges"))
    return findings


def write_stl(result: SimResult, path, staged: bool = False) -> None:
    """The machined part as binary STL, written atomically (``staged``: ``path`` is already an
    ``OutputSet`` temporary file, see ``atomic.atomic_write``)."""
    mesh = result.to_trimesh()
    with atomic_path(path, staged) as tmp:
        mesh.export(str(tmp), file_type="stl")


# ------------------------------------------------------------------------------ design compare
def _closest_distance(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Exact distance from each point (P, 3) to the nearest of the triangles (T, 3, 3), in chunks
    (closest point on a triangle by its Voronoi regions, Ericson 5.1.5)."""
    best = np.full(len(points), np.inf)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac = b - a, c - a
    step = max(1, 2_000_000 // max(len(tri), 1))
    for i in range(0, len(points), step):
        p = points[i:i + step, None, :]
        ap = p - a
        d1, d2 = np.einsum("ptk,tk->pt", ap, ab), np.einsum("ptk,tk->pt", ap, ac)
        bp = p - b
        d3, d4 = np.einsum("ptk,tk->pt", bp, ab), np.einsum("ptk,tk->pt", bp, ac)
        cp = p - c
        d5, d6 = np.einsum("ptk,tk->pt", cp, ab), np.einsum("ptk,tk->pt", cp, ac)
        va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = va + vb + vc
            v = np.where(denom != 0, vb / denom, 0.0)
            w = np.where(denom != 0, vc / denom, 0.0)
            # edges and vertices
            t_ab = np.clip(np.where(d1 - d3 != 0, d1 / (d1 - d3), 0), 0, 1)
            t_ac = np.clip(np.where(d2 - d6 != 0, d2 / (d2 - d6), 0), 0, 1)
            t_bc = np.clip(np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0), 0, 1)
        inside = (va >= 0) & (vb >= 0) & (vc >= 0)
        q_in = a + v[..., None] * ab + w[..., None] * ac
        cands = [q_in, a + t_ab[..., None] * ab, a + t_ac[..., None] * ac,
                 b + t_bc[..., None] * (c - b)]
        dist = np.full(p.shape[:2], np.inf)
        dist = np.where(inside, np.linalg.norm(p - q_in, axis=-1), dist)
        for q in cands[1:]:
            dist = np.minimum(dist, np.linalg.norm(p - q, axis=-1))
        best[i:i + step] = dist.min(axis=1)
    return best


def _face_samples(V, T, count: int) -> np.ndarray:
    """About ``count`` points on the faces, by area, deterministic (barycentric grids)."""
    a, b, c = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if area.sum() <= 0:
        return np.zeros((0, 3))
    k = np.clip(np.ceil(np.sqrt(2 * count * area / area.sum())), 1, 40).astype(int)
    out = []
    for kk in np.unique(k):
        sel = k == kk
        i, j = np.meshgrid(np.arange(kk + 1), np.arange(kk + 1), indexing="ij")
        keep = (i + j) <= kk
        u, v = (i[keep] + 1 / 3) / (kk + 1), (j[keep] + 1 / 3) / (kk + 1)
        out.append((a[sel, None] + u[None, :, None] * (b - a)[sel, None] + v[None, :, None] * (c - a)[sel, None]).reshape(-1, 3))
    return np.vstack(out)


def _pieces_report(solid, design_tris, tol_mm: float, samples: int = 1500):
    """Components of a difference solid with their depth (the farthest vertex from the design
    surface), volume and where that vertex is."""
    pieces = []
    if solid.is_empty():
        return pieces
    for comp in solid.decompose():
        vol = float(comp.volume())
        if vol <= 0:
            continue
        # a sheet of mean thickness 2V/A far under the tolerance cannot reach it anywhere
        if 2.0 * vol / max(float(comp.surface_area()), 1e-300) * 4.0 < tol_mm:
            continue
        mesh = comp.to_mesh64()
        V = np.asarray(mesh.vert_properties)[:, :3]
        T = np.asarray(mesh.tri_verts).astype(np.int64)
        # the deepest point of a flat face is inside it, not at a vertex: also test points spread
        # over the faces (a triangular grid per face, finer on big faces)
        V = np.vstack([V, _face_samples(V, T, samples)])
        lo, hi = V.min(0), V.max(0)
        pad = np.linalg.norm(hi - lo) + tol_mm
        tmin, tmax = design_tris.min(axis=1), design_tris.max(axis=1)
        near = np.all(tmin <= hi + pad, axis=1) & np.all(tmax >= lo - pad, axis=1)
        d = _closest_distance(V, design_tris[near]) if np.any(near) else np.zeros(len(V))
        k = int(np.argmax(d))
        pieces.append({"depth_mm": float(d[k]), "volume_mm3": vol, "at_mm": V[k].tolist()})
    pieces.sort(key=lambda x: -x["depth_mm"])
    return pieces


@dataclass
class DesignComparison:
    """The part against a design model: volumes, counts, the largest gouge and excess (each a
    dict with depth_mm, volume_mm3, at_mm) and the findings. ``c["gouges"]`` works too."""
    design: str
    tolerance_mm: float
    design_volume_mm3: float
    gouge_volume_mm3: float
    excess_volume_mm3: float
    gouges: int
    excesses: int
    largest_gouge: dict | None
    largest_excess: dict | None
    findings: list

    def __getitem__(self, key):
        return getattr(self, key)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "findings"}
        d["findings"] = [f.to_dict() for f in self.findings]
        return d


def compare_design(result: SimResult, design_stl, tol_mm: float = 0.05) -> DesignComparison:
    """The machined part against a design model (program frame): gouges = design material cut
    away, excess = material left outside the design; pieces thinner than ``tol_mm`` are within
    tolerance. Returns figures, the largest of each (depth, volume, where) and findings."""
    path = Path(design_stl)
    design = read_solid(path, "design model")
    dm = design.to_mesh64()
    tris = np.asarray(dm.vert_properties)[:, :3][np.asarray(dm.tri_verts).astype(np.int64)]
    gouge = design - result.part
    excess = (result.part - design) ^ (result.stock.solid if result.stock.solid is not None else result.part)
    g_pieces = [p for p in _pieces_report(gouge, tris, tol_mm) if p["depth_mm"] > tol_mm]
    e_pieces = [p for p in _pieces_report(excess, tris, tol_mm) if p["depth_mm"] > tol_mm]
    findings = []

    def where(p):
        x, y, z = p["at_mm"]
        return f"X{x:.3f} Y{y:.3f} Z{z:.3f}"
    if g_pieces:
        g = g_pieces[0]
        findings.append(Finding(ERROR, "DESIGN_GOUGE", None,
                                f"{len(g_pieces)} gouge(s) into the design beyond {tol_mm:g} mm; deepest "
                                f"{g['depth_mm']:.3f} mm at {where(g)} ({g['volume_mm3']:.3f} mm^3)"))
    if e_pieces:
        e = e_pieces[0]
        findings.append(Finding(WARNING, "DESIGN_EXCESS", None,
                                f"{len(e_pieces)} region(s) of material left beyond {tol_mm:g} mm; thickest "
                                f"{e['depth_mm']:.3f} mm at {where(e)} ({e['volume_mm3']:.3f} mm^3)"))
    return DesignComparison(design=str(path), tolerance_mm=tol_mm,
                            design_volume_mm3=float(design.volume()),
                            gouge_volume_mm3=float(gouge.volume()),
                            excess_volume_mm3=float(excess.volume()),
                            gouges=len(g_pieces), excesses=len(e_pieces),
                            largest_gouge=g_pieces[0] if g_pieces else None,
                            largest_excess=e_pieces[0] if e_pieces else None, findings=findings)


if __name__ == "__main__":
    import sys as _sys
    if "--union-worker" in _sys.argv:
        _args = _sys.argv[1:]
        _worker_main(int(_args[_args.index("--parent") + 1]) if "--parent" in _args else None)
