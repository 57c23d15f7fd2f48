"""Motions to segments: the program's rapids, feeds and arcs as straight segments of the tool tip
(program frame), arcs and helices as chords whose sagitta stays under ``ARC_TOLERANCE_MM``
(``path.arcs``), with what each segment's tool and record are (``tool_for``, ``file_name``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..path import arcs
from .. import canon
from ..errors import OrthoglideError
from ..machine import Tool

ARC_TOLERANCE_MM = 0.005      # arcs and helices: chord sagitta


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
        counts[arc] = arcs.arc_chord_counts(geo, arc_tolerance_mm)
    if max_length_mm:
        # arcs: chord length ~ r * sweep / n (bounded above); lines: their length
        length = np.linalg.norm(mv["end"] - mv["start"], axis=1)
        if geo is not None:
            length[arc] = np.maximum(geo.r0, geo.r1) * geo.turn_angle + np.abs(geo.axial)
        counts = np.maximum(counts, np.ceil(length / max_length_mm).astype(np.int64))
    owner, _, _, _, s, e = arcs.split_motions(mv, counts, geo)
    off = mv["tool_offset"][owner]
    return Segments(start=s - off, end=e - off, motion=mv_idx[owner], kind=mv["kind"][owner],
                    line=mv["line"][owner], file=mv["file"][owner], tool=mv["tool"][owner],
                    spindle_rpm=mv["spindle_rpm"][owner])


def with_a_tool(seg: Segments, tools: dict) -> Segments:
    """The segments made with a tool in the spindle. T0 is LinuxCNC's "no tool": the rapids of an
    empty spindle (a program's first moves, before its first tool change) carry nothing that can
    cut or crash, so they are left out unless T0 is described (``tooling.with_assumed_tools``
    gives T0 a tool when the program cuts with it, and a lone tool stands for every number). A
    feed with no tool stays, and needs its tool like any other."""
    if 0 in tools or len(tools) == 1 or not len(seg) or not np.any(seg.tool == 0):
        return seg
    keep = (seg.tool != 0) | (seg.kind != canon.RAPID)
    return Segments(**{f: getattr(seg, f)[keep] for f in Segments.__dataclass_fields__})


def tool_for(tools: dict, number: int) -> Tool:
    """Tool ``number`` of ``tools`` (the only one when only one is given); an error naming the
    known ones when it is not there."""
    t = tools.get(int(number))
    if t is None:
        if len(tools) == 1:                 # a program without M6 runs with the only tool
            return next(iter(tools.values()))
        raise OrthoglideError(f"tool T{int(number)} is not in the tool table "
                              f"(known: {', '.join(f'T{k}' for k in sorted(tools)) or 'none'}); "
                              f"give it with --tool {int(number)}:SHAPE:DIAMETER")
    return t


def file_name(files, index):
    """The name of a record's file (its ``file`` index into the program's ``files``), None when
    the program names none."""
    if files and 0 <= int(index) < len(files):
        return files[int(index)]
    return None
