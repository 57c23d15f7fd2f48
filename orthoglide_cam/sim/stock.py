"""The stock: the raw material in program coordinates, its box and its solid, from a box, a round
bar, a mesh file or a CAMotics project (``parse_stock_option``, ``stock_from_camotics``), or
guessed from the cutting moves (``auto_stock_box``); mesh files as manifold solids
(``read_solid``); and the tool tolerance the simulation takes by default for the program's cut
depth below the stock top (``tool_tolerance_for``).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import canon
from ..errors import OrthoglideError
from ..inputs import check_file
from .segments import ARC_TOLERANCE_MM, Segments, motion_segments, tool_for
from .solids import TOOL_TOLERANCE_MM
from .tooling import read_camotics_project

MIN_TOOL_TOLERANCE_MM = 0.005  # the automatic choice (tool_tolerance_for) goes no finer (cost ~ 1/tol)
MAX_TOOL_TOLERANCE_MM = 0.1    # and no coarser (a third of CAMotics's own 0.29 mm grid on bear.nc)
RELIEF_DEPTH_PER_TOLERANCE = 150.0   # automatic tolerance = mean cut depth / this (see below)
# any coordinate of a stock or a mesh (mm, program frame): beyond, no work of this machine but a
# typing error (--stock=-1e300,... made a box the exact booleans refuse: an internal error)
MAX_STOCK_COORDINATE_MM = 1e6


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
        if np.any(np.abs(b) > MAX_STOCK_COORDINATE_MM):
            raise OrthoglideError(f"stock box coordinates must be within +-{MAX_STOCK_COORDINATE_MM:g} mm, "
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
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= MAX_STOCK_COORDINATE_MM):
                raise OrthoglideError(f"cylinder stock {name} must be a positive number of mm, at most "
                                      f"{MAX_STOCK_COORDINATE_MM:g}, got {v!r}")
        b = np.asarray(base_mm, float).reshape(3)
        if not np.all(np.abs(b) <= MAX_STOCK_COORDINATE_MM):      # also NaN
            raise OrthoglideError(f"cylinder stock end centre must be 3 finite numbers within "
                                  f"+-{MAX_STOCK_COORDINATE_MM:g} mm, got {b.tolist()}")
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
    fail = lambda why: OrthoglideError(f"cannot read {what}: {why}", file=str(path))  # noqa: E731
    try:
        check_file(path, what, "mesh")      # a regular file (a pipe would block), bounded
    except OSError as e:
        raise fail(e.strerror) from None
    if Path(path).suffix.lower() == ".stl" and (why := _not_stl(path)):
        raise fail(why)
    try:
        # unprocessed: trimesh's processing drops the triangles with a NaN vertex silently
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except ImportError:     # a format (or an STL text encoding) trimesh reads with an optional module
        raise fail(f"not a mesh file that can be read here ({Path(path).suffix or 'no suffix'})") from None
    except Exception as e:  # trimesh raises many types for unreadable files
        raise fail(e) from None
    vertices = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), float)
    if not len(getattr(mesh, "faces", ())):
        raise fail("it holds no triangles")
    if not np.all(np.isfinite(vertices)):
        raise fail("it has vertices that are not finite numbers (NaN or infinite)")
    if np.any(np.abs(vertices) > MAX_STOCK_COORDINATE_MM):
        raise fail(f"its vertices must be within +-{MAX_STOCK_COORDINATE_MM:g} mm, got "
                   f"{float(np.abs(vertices).max()):g}")
    try:
        solid = manifold_from_trimesh(mesh.process())    # shared vertices merged
    except Exception as e:      # manifold3d refuses open or non-manifold meshes (ManifoldError)
        raise OrthoglideError(f"{what} is not a closed solid ({str(e).lower() or type(e).__name__}: an "
                              f"edge without its second triangle, or with more than two)",
                              file=str(path)) from None
    if solid.is_empty() or solid.volume() <= 0:
        raise OrthoglideError(f"{what} is not a closed solid (not watertight)", file=str(path))
    return solid


def _not_stl(path) -> str | None:
    """Why the file is neither a binary STL (an 80-byte header, a triangle count, 50 bytes a
    triangle) nor ASCII STL text; None if it may be one (trimesh tells the rest)."""
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            head = f.read(84)
            if len(head) == 84 and 84 + 50 * int.from_bytes(head[80:], "little") == size:
                return None             # binary
            f.seek(0)
            text = f.read(1 << 16)
    except OSError as e:
        return e.strerror
    try:
        text.decode("utf-8")
    except UnicodeDecodeError as e:
        if e.start < len(text) - 3:     # not a character cut at the end of the block
            return (f"neither a binary STL (84 + 50 bytes a triangle: {size} bytes do not fit its "
                    f"count) nor ASCII STL text (byte 0x{text[e.start]:02x} at {e.start})")
    return None


def manifold_from_trimesh(mesh):
    """A trimesh mesh as a manifold3d solid (float64 vertices, exact)."""
    import manifold3d as mf
    m = mf.Mesh64(vert_properties=np.array(mesh.vertices, dtype=np.float64, order="C"),
                  tri_verts=np.array(mesh.faces, dtype=np.uint64, order="C"))
    return mf.Manifold(m)


def manifold_to_trimesh(solid):
    """A manifold3d solid as a trimesh mesh (for export and vertices)."""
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
        lo, hi = (np.array(b[k], float) for k in ("min", "max"))
    except (KeyError, TypeError, ValueError):
        raise OrthoglideError("no workpiece bounds min/max", file=str(json_path)) from None
    if lo.shape != (3,) or hi.shape != (3,):     # 2 + 4 numbers would pass as 6
        raise OrthoglideError(f"workpiece bounds min and max must be 3 numbers each (x, y, z; mm), got "
                              f"min {b['min']!r}, max {b['max']!r}", file=str(json_path))
    try:
        return Stock.from_box(np.concatenate([lo, hi]), source=str(json_path))
    except OrthoglideError as e:
        raise OrthoglideError(f"workpiece bounds: {e.message}", file=str(json_path)) from None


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
    tool_of = {int(t): tool_for(tools, t) if tools else None for t in np.unique(seg.tool[cut])}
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
        return tool_for(tools, t).diameter_mm / 2 if tools and (t in tools or len(tools) == 1) else 0.0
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
        radius = max(tool_for(tools, t).diameter_mm / 2 for t in np.unique(seg.tool[w > 0]))
        floor = max(floor, MIN_RELATIVE_TOOL_TOLERANCE * radius)
    return float(np.clip(depth / RELIEF_DEPTH_PER_TOLERANCE, floor, max(floor, MAX_TOOL_TOLERANCE_MM)))
