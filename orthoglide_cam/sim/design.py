"""The machined part against a design model (``compare_design``): DESIGN_GOUGE where design
material was cut away, DESIGN_EXCESS where material is left outside the design, each piece of the
differences measured by its depth from the design surface (exact point-to-triangle distances at
its vertices and at points spread over its faces).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..checks.findings import ERROR, WARNING, Finding
from .removal import SimResult
from .stock import read_solid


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
