"""Probe moves (G38.n) in the simulation: each ended where it trips, the tool's solid meeting (or
leaving) the stock minus what the moves before have swept (``probes_to_contact``), and
PROBE_NO_CONTACT where LinuxCNC's motion controller would stop the program there
(``probe_findings``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import canon
from ..checks.findings import ERROR, WARNING, Finding
from .moments import assumptions
from .segments import file_name, motion_segments
from .solids import hull_of
from .stock import Stock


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
                        cuts.append(hull_of(cp, path))
            if cuts:
                material = mf.Manifold.batch_boolean([material] + cuts, mf.OpType.Subtract)

        def overlaps(t0, t1):
            """The tool swept from a + t0 (b - a) to a + t1 (b - a) meets the material."""
            if material is None:
                return False
            path = np.array([a + t0 * (b - a), a + t1 * (b - a)]) - off
            return (hull_of(pts, path) ^ material).volume() > PROBE_CONTACT_MM3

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
        why = "; ".join(sorted({w for w in (assumptions("PROBE_NO_CONTACT", x.tool, stock, tool_sources or {})
                                            for x in cs) if w}))
        more = sorted({x.line for x in cs[1:]})
        msg = (f"G38.{c.variant} towards X{c.target_mm[0]:.3f} Y{c.target_mm[1]:.3f} "
               f"Z{c.target_mm[2]:.3f}: LinuxCNC would stop the program here (\"{problem}\") on this "
               "stock" + (f"; so would {len(cs) - 1} more probe move(s) (line(s) "
                          f"{', '.join(map(str, more[:10]))}{' ...' if len(more) > 10 else ''})" if len(cs) > 1 else ""))
        sev = ERROR
        if why:
            sev, msg = WARNING, f"{msg}; a warning, not an error: it rests on {why}"
        out.append(Finding(sev, "PROBE_NO_CONTACT", c.line, msg, file=file_name(files, c.file)))
    return out
