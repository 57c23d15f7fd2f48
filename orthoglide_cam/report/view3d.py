"""The report's interactive part: where the seconds go per line and per cause, the 3D view of the
part, the stock, the workspace cube and the stream's path, and the program listing beside it.

The 3D view is three.js (r170, vendored unchanged in ``report/assets`` with its MIT licence): its
module and OrbitControls go into the page as ``data:`` URLs behind an import map, so the HTML file
stays one file that works offline and asks no server for anything. The scene's arrays travel as
base64 float32 / int32 in one JSON script element; ``assets/viewer.js`` draws them.

Everything here reads the plan through the ``timing.base.Plan`` protocol, so the accounting and
the view are the same for TOPP-RA's plan and the jerk-limited stream that ships.
"""
from __future__ import annotations

import base64
import dataclasses
import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np

ASSETS = Path(__file__).resolve().parent / "assets"
MAX_PATH_POINTS = 200_000     # stream samples drawn (every k-th servo sample), about 5 MB of the page
MAX_PART_TRIANGLES = 120_000  # the machined part simplified to at most this (its error stated)
ACCOUNT_SAMPLES = 400_000     # samples the time accounting takes over the cycle (at most 1 ms apart)
NEAR_LIMIT = 0.98             # a limit binds where it is used to at least this share
REST_MM_S = 1e-6              # slower than this the tool is at rest (a stop, a dwell, a hold)
FACES = ["-X", "-Y", "-Z", "+X", "+Y", "+Z"]


def causes(machine, jerk_limited: bool) -> list[str]:
    """The causes a sample's time is charged to, in a fixed order (their index is the binding code
    of the view's "binding limit" colouring): F, each joint's velocity, acceleration and (on a
    jerk-limited stream) jerk, then the transitions between them, then rest."""
    names = list(machine.kinematics.joint_names)
    return (["feed F"] + [f"{n} velocity" for n in names] + [f"{n} acceleration" for n in names]
            + ([f"{n} jerk" for n in names] if jerk_limited else [])
            + ["transitions (ramps, blends)" if jerk_limited else "between limits", "at rest"])


def binding(plan, t) -> tuple:
    """The plan's state at times t, and per sample the index of the cause that binds
    (``causes``), the programmed feed (NaN on rapids) and the tool speed's share of it. A limit
    binds where it is used to ``NEAR_LIMIT`` or more, the most used one if several; below all of
    them the time is the transitions' (ramps below a limit, blends), or rest where the tool
    stands. A joint's jerk is the change of its acceleration between the neighbouring samples
    (t sorted, about 1 ms apart in the accounting of a cycle up to 400 s: the S-curves' ramps
    last A / j, 20 ms at the assumed limit)."""
    m, tp = plan.machine, plan.toolpath
    t = np.asarray(t, float)
    if plan.jerk_limited and len(t) > 1:
        # one more sample on either side: the jerk from the neighbours' accelerations, no
        # evaluation of its own (the accounting runs on every job)
        T = plan.cycle_time_s
        ext = np.concatenate([[max(0.0, 2 * t[0] - t[1])], t, [min(T, 2 * t[-1] - t[-2])]])
        full = plan.state(ext)
        st = dataclasses.replace(full, **{f.name: getattr(full, f.name)[1:-1] for f in dataclasses.fields(full)})
        with np.errstate(divide="ignore", invalid="ignore"):
            jerk = (full.rho_ddot[2:] - full.rho_ddot[:-2]) / np.maximum(ext[2:] - ext[:-2], 1e-12)[:, None]
    else:
        st, jerk = plan.state(t), None
    seg = tp.segment_at(st.s)
    feed = np.where(tp.rapid[seg] | ~np.isfinite(tp.feed_mm_s[seg]), np.nan, tp.feed_mm_s[seg])
    with np.errstate(divide="ignore", invalid="ignore"):
        feed_ratio = np.where(np.isfinite(feed) & (feed > 0), st.speed_mm_s / feed, 0.0)
    use = [feed_ratio[:, None], np.abs(st.rho_dot) / m.joint_velocity_limits,
           np.abs(st.rho_ddot) / m.joint_acceleration_limits]
    if plan.jerk_limited:
        use.append(np.abs(jerk) / m.joint_jerk_limits if jerk is not None else np.zeros_like(st.rho_ddot))
    use = np.column_stack(use)
    k = np.argmax(use, axis=1)
    top = use[np.arange(len(k)), k]
    n_limits = use.shape[1]
    code = np.where(top >= NEAR_LIMIT, k, n_limits)
    code = np.where(st.speed_mm_s < REST_MM_S, n_limits + 1, code)
    return st, code.astype(np.int32), feed, feed_ratio


def time_accounting(plan, max_samples: int = ACCOUNT_SAMPLES) -> dict:
    """Where the cycle's seconds go: per cause and per source line, from samples dt apart (the
    midpoints of n equal steps: dt about 1 ms, longer on a cycle of more than ``max_samples`` ms,
    at most ``max_samples`` samples), each charged to
    the cause that binds there (``binding``). The seconds per cause sum to the cycle time. A
    line's time lost against F is what it takes beyond its feed moves at F (rapids have none).
    Keys: docs/reference.md."""
    T = float(plan.cycle_time_s)
    names = causes(plan.machine, plan.jerk_limited)
    if not (T > 0):
        return {"resolution_s": None, "causes": names, "by_cause_s": {c: 0.0 for c in names}, "near_face": {},
                "per_line": {"line": [], "time_s": [], "lost_vs_feed_s": [], "cause": []},
                "_cells": np.zeros((0, len(names)))}
    n = int(min(max_samples, max(2, math.ceil(T * 1000.0))))
    dt = T / n
    code, line, lost, face = [], [], [], []
    m = plan.machine
    for lo in range(0, n, 1 << 16):
        t = (np.arange(lo, min(n, lo + (1 << 16))) + 0.5) * dt
        st, c, feed, ratio = binding(plan, t)
        if not m.kinematics.places_part:
            P = st.position[:, :3]
            dist = np.column_stack([P - m.cube_min, m.cube_max - P])
            f = np.argmin(dist, axis=1)
            # near: in the outer quarter of the cube's half side from that face
            near_face = dist[np.arange(len(f)), f] < 0.125 * float(np.min(m.cube_max - m.cube_min))
            face.append(np.where(near_face, f, 6))
        code.append(c)
        line.append(np.asarray(st.line, np.int64))
        lost.append(np.where(np.isfinite(feed), dt * np.clip(1.0 - ratio, 0.0, None), 0.0))
    code, line, lost = np.concatenate(code), np.concatenate(line), np.concatenate(lost)
    per_cause = np.bincount(code, minlength=len(names)) * dt
    near = {}
    if face:
        # the cube face a cause's samples are nearest, where one holds most of its time
        f = np.concatenate(face)
        cells = np.zeros((len(names), 7))
        np.add.at(cells, (code, f), dt)
        for j in np.flatnonzero(per_cause > 0):
            if cells[j, :6].max() >= 0.5 * per_cause[j]:
                near[names[j]] = FACES[int(np.argmax(cells[j, :6]))]
    lines, inv = np.unique(line, return_inverse=True)
    cell = np.zeros((len(lines), len(names)))
    np.add.at(cell, (inv, code), dt)
    return {"resolution_s": dt, "causes": names,
            "by_cause_s": {c: float(v) for c, v in zip(names, per_cause)},
            "near_face": near,      # cause -> the cube face (machine frame) within 1/8 of the side of which it takes most of its time
            # per source line, as columns (a 1M-line program has a million of them)
            "per_line": {"line": lines.tolist(), "time_s": cell.sum(axis=1).tolist(),
                         "lost_vs_feed_s": np.bincount(inv, weights=lost, minlength=len(lines)).tolist(),
                         "cause": np.argmax(cell, axis=1).tolist()},
            "_cells": cell}


def accounting_of(plan) -> dict:
    """``time_accounting`` of ``plan``, computed once (the JSON, the HTML's tables, the view and
    the CSV read the same figures)."""
    acc = getattr(plan, "_time_accounting", None)
    if acc is None:
        acc = time_accounting(plan)
        plan._time_accounting = acc
    return acc


def accounting_json(plan) -> dict | None:
    """The accounting as the JSON has it (without the per-line seconds of every cause)."""
    if plan is None:
        return None
    return {k: v for k, v in accounting_of(plan).items() if k != "_cells"}


def accounting_csv(acc: dict) -> str:
    """The per-line accounting as CSV for a spreadsheet: line, seconds, lost against F, the
    cause that takes most of its time, then the seconds per cause."""
    names, pl, cell = acc["causes"], acc["per_line"], acc["_cells"]
    out = ["line,time_s,lost_vs_feed_s,main_cause," + ",".join(f'"{c} (s)"' for c in names)]
    for i, ln in enumerate(pl["line"]):
        out.append(f"{ln},{pl['time_s'][i]:.6g},{pl['lost_vs_feed_s'][i]:.6g},\"{names[pl['cause'][i]]}\","
                   + ",".join(f"{v:.6g}" if v else "0" for v in cell[i]))
    return "\n".join(out) + "\n"


def cause_summary(acc: dict) -> list[tuple[str, float, float]]:
    """(cause, seconds, share of the cycle) for the causes that take time, largest first."""
    total = sum(acc["by_cause_s"].values())
    rows = [(c, s, s / total if total > 0 else 0.0) for c, s in acc["by_cause_s"].items() if s > 0]
    return sorted(rows, key=lambda r: -r[1])


# ------------------------------------------------------------------------------- the scene
def _b64(a, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def _box_corners(lo, hi):
    return [[float(lo[0]), float(lo[1]), float(lo[2])], [float(hi[0]), float(hi[1]), float(hi[2])]]


def stream_samples(plan, max_points: int = MAX_PATH_POINTS) -> np.ndarray:
    """The times of the stream's samples the view draws: every k-th servo sample (k the least that
    keeps them within ``max_points``) and the last one, so each drawn point is a setpoint the
    drives get."""
    from ..output import setpoints
    rate = float(plan.machine.servo_rate_hz)
    n = setpoints.sample_count(plan.cycle_time_s, rate)
    k = max(1, math.ceil(n / max_points))
    idx = np.arange(0, n, k)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx / rate, k


def simplify_ahead(sim, max_triangles: int) -> None:
    """Start the part's simplifications down to ``max_triangles`` in a worker process
    (``sim.workers.Simplifying``), for ``simplified_part`` to take when the report needs them."""
    from ..sim.workers import Simplifying
    if "_simplified" not in sim.__dict__ and not sim.part.is_empty() and sim.part.num_tri() > max_triangles:
        sim._simplifying = Simplifying(sim.part, max_triangles)


def simplify_peak_mb(sim) -> float:
    """The peak resident set (MB) of the worker that simplified the part (``simplify_ahead``),
    once its steps were taken; 0 when none ran."""
    return float(getattr(sim, "_simplify_peak_mb", 0.0)) if sim is not None else 0.0


def simplified_part(sim, max_triangles: int):
    """The machined part with at most ``max_triangles`` (manifold3d's ``simplify``, tolerances
    0.01, 0.02, 0.04 ... mm each applied to the step before, so the view's mesh and the report's
    picture share the work: ``sim.workers.simplify_chain``, started ahead in a worker by
    ``simplify_ahead``), and the bound on how far it moved from the simulated part (mm: the sum
    of the steps; 0 when it was small enough)."""
    from ..sim.workers import from_arrays, mesh_arrays, simplify_chain
    chain = sim.__dict__.get("_simplified")
    if chain is None:
        ahead = sim.__dict__.pop("_simplifying", None)
        chain = sim._simplified = [(0.0, sim.part)] + (ahead.steps() if ahead is not None else [])
        if ahead is not None:
            sim._simplify_peak_mb = ahead.peak_mb
    for err, solid in chain:
        if solid.num_tri() <= max_triangles:
            return solid, err
    if len(chain) == 1:
        chain[0] = (0.0, from_arrays(*mesh_arrays(sim.part)))    # as a worker receives it
    simplify_chain(chain, max_triangles)
    return chain[-1][1], chain[-1][0]


def part_mesh(sim, max_triangles: int = MAX_PART_TRIANGLES):
    """The machined part's vertices and triangles (program frame), at most ``max_triangles``
    (``simplified_part``), and the bound on its simplification (mm)."""
    if sim.part.is_empty():
        return None, None, 0.0
    part, err = simplified_part(sim, max_triangles)
    mesh = part.to_mesh()
    return np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts), err


def scene(res, report: dict) -> dict:
    """The view's data: the path as the stream's samples (program frame: the tool tip the part
    is cut by), per sample its line, tool speed, share of F, binding cause and kappa; the part,
    the stock, the workspace cube (not on a table machine, whose part frame turns), the findings
    at the tool's place when their line starts, the program's text and its per-line times."""
    m, plan = res.machine, res.plan
    k = m.kinematics
    out = {"causes": (report.get("time_accounting") or {}).get("causes", []), "findings": [], "path": None,
           "part": None, "stock": None, "fixture": None, "cube": None, "lines": [], "line_time": None}
    if not k.places_part:
        t0 = m.to_machine(np.zeros((1, 3)), 0.0)[0]
        out["cube"] = _box_corners(m.cube_min - t0, m.cube_max - t0)
    if res.stock is not None:
        b = np.asarray(res.stock.box_mm, float)
        out["stock"] = _box_corners(b[:3], b[3:])
    if m.fixture_box_mm is not None:          # the machine file's fixture (program frame)
        b = np.asarray(m.fixture_box_mm, float)
        out["fixture"] = _box_corners(b[:3], b[3:])
    start_of = {}
    if plan is not None and plan.cycle_time_s > 0:
        t, stride = stream_samples(plan)
        P = np.empty((len(t), 3))
        line = np.empty(len(t), np.int64)
        speed = np.empty(len(t))
        ratio = np.empty(len(t))
        code = np.empty(len(t), np.int32)
        kappa = np.empty(len(t))
        psi_min = np.empty(len(t))
        rapid = np.empty(len(t), bool)
        for lo in range(0, len(t), 1 << 16):
            sl = slice(lo, lo + (1 << 16))
            st, c, feed, r = binding(plan, t[sl])
            P[sl] = st.position[:, :3] if k.places_part else plan.tip_position(t[sl])[:, :3]
            line[sl], speed[sl], ratio[sl], code[sl] = st.line, st.speed_mm_s, r, c
            rapid[sl] = ~np.isfinite(feed) & (st.speed_mm_s >= REST_MM_S)
            if k.n_coordinates == 3:
                psi = m.velocity_factors(st.position)
                kappa[sl], psi_min[sl] = psi[:, 0] / psi[:, 2], psi[:, 2]
            else:
                kappa[sl], psi_min[sl] = 1.0, 1.0
        out["path"] = {"n": int(len(t)), "stride": int(stride), "rate_hz": float(m.servo_rate_hz),
                       "t_last": float(t[-1]),     # sample i at i * stride / rate_hz, the last at t_last
                       "xyz": _b64(P, np.float32), "line": _b64(line, np.int32),
                       "speed": _b64(speed, np.float32), "feed_ratio": _b64(ratio, np.float32),
                       "binding": _b64(code, np.uint8), "kappa": _b64(np.nan_to_num(kappa, nan=1.0), np.float32),
                       "psi_min": _b64(np.nan_to_num(psi_min, nan=1.0), np.float32),
                       "rapid": _b64(rapid, np.uint8)}
        ln, ls = np.asarray(plan.line_numbers), np.asarray(plan.line_start_s)
        if len(ln):
            at = np.clip(ls, 0.0, plan.cycle_time_s)
            # on a table machine the controlled x, y, z are the tool tip in the part frame already
            tips = plan.state(at).position[:, :3] if k.places_part else plan.tip_position(at)[:, :3]
            start_of = {int(a): tips[i].tolist() for i, a in enumerate(ln.tolist())}
    for f in res.findings:
        out["findings"].append({"severity": f.severity, "code": f.code, "line": f.line, "message": f.message,
                                "at": start_of.get(f.line) if f.line is not None else None})
    if res.sim is not None:
        V, F, tol = part_mesh(res.sim)
        if V is not None:
            out["part"] = {"xyz": _b64(V, np.float32), "tri": _b64(F, np.uint32), "n_tri": int(len(F)),
                           "simplified_mm": tol}
    pl = (report.get("time_accounting") or {}).get("per_line")
    if pl:
        out["line_time"] = {"line": _b64(pl["line"], np.int32), "time_s": _b64(pl["time_s"], np.float32),
                            "lost_vs_feed_s": _b64(pl["lost_vs_feed_s"], np.float32),
                            "cause": _b64(pl["cause"], np.int32), "n": len(pl["line"])}
    try:
        out["lines"] = Path(res.program_path).read_text(errors="replace").splitlines()
    except OSError:
        out["lines"] = []
    return out


@lru_cache(maxsize=None)
def _asset(name: str) -> str:
    return (ASSETS / name).read_text()


def _data_url(name: str) -> str:
    return "data:text/javascript;base64," + base64.b64encode((ASSETS / name).read_bytes()).decode("ascii")


def section_html(res, report: dict) -> str:
    """The 3D view, its controls, the findings and the listing: one HTML fragment with the
    import map, the scene's data and the viewer's module inline."""
    data = json.dumps(scene(res, report), separators=(",", ":")).replace("</", "<\\/")
    imports = {"imports": {"three": _data_url("three.module.min.js"),
                           "three/addons/controls/OrbitControls.js": _data_url("OrbitControls.js")}}
    part = "" if res.sim is None else " the machined part (grey),"
    return f"""
<p>Drag to turn, right-drag to pan, wheel to zoom. The path is the stream's setpoints (tool tip,
program frame),{part} the stock orange, the fixture brown, the workspace cube black, rapids dashed red; findings are
marked where their line starts. Click a finding or a line of the program to find it.</p>
<div id="viewer-wrap">
 <div id="viewer-left">
  <div id="toolbar">
   <label>colour by <select id="colour-by">
    <option value="feed_ratio">tool speed / programmed F</option>
    <option value="speed">tool speed</option>
    <option value="binding">the limit that binds</option>
    <option value="kappa">kappa (conditioning)</option>
    <option value="psi_min">psi, the smallest velocity factor</option>
   </select></label>
   <button id="reset-view" type="button">reset view</button>
  </div>
  <div id="view3d"></div>
  <div id="legend"></div>
  <div id="view-note"></div>
  <div id="time-row"><input id="time-slider" type="range" min="0" max="0" value="0" step="1">
   <span id="time-label"></span></div>
  <div id="line-info"></div>
 </div>
 <div id="viewer-right">
  <div id="findings-list"></div>
  <div id="listing"><div id="listing-spacer"></div></div>
 </div>
</div>
<script type="application/json" id="scene-data">{data}</script>
<script type="importmap">{json.dumps(imports)}</script>
<script type="module">
{_asset("viewer.js")}
</script>"""


VIEW_STYLE = """
#viewer-wrap { display: flex; gap: 12px; align-items: flex-start; }
#viewer-left { flex: 0 0 760px; } #viewer-right { flex: 1 1 auto; min-width: 380px; }
#view3d { width: 760px; height: 560px; border: 1px solid #ccc; }
#toolbar, #time-row { margin: 4px 0; } #time-slider { width: 560px; vertical-align: middle; }
#legend { font-size: 12px; margin: 4px 0; } #legend span { display: inline-block; margin-right: 10px; }
#legend i { display: inline-block; width: 12px; height: 12px; margin-right: 3px; vertical-align: middle; }
#line-info { font-size: 13px; min-height: 1.4em; } #view-note { font-size: 12px; color: #555; }
#findings-list { max-height: 160px; overflow-y: auto; font-size: 12px; border: 1px solid #ccc; margin-bottom: 6px; }
.finding { padding: 2px 4px; cursor: pointer; border-bottom: 1px solid #eee; }
.finding:hover { background: #eef; }
#listing { position: relative; height: 560px; overflow-y: auto; font: 12px monospace; border: 1px solid #ccc; }
#listing-spacer { position: relative; }
.gline { position: absolute; left: 0; right: 0; height: 16px; line-height: 16px; white-space: pre;
         cursor: pointer; overflow: hidden; }
.gline:hover { background: #f4f4ff; } .gline.sel { background: #ffe680; }
.gline .n { display: inline-block; width: 6em; color: #888; text-align: right; margin-right: 1em; }
.gline .t { display: inline-block; width: 6em; color: #26a; text-align: right; margin-right: 1em; }
"""


CSV_MAX_LINES = 100_000       # a longer program's per-line CSV is not embedded (the JSON has it)


def cause_table(acc: dict) -> str:
    """The per-cause totals and the slowest lines with their causes, as HTML tables, and the
    per-line CSV as a download."""
    from . import htmlpage
    pl = acc.get("per_line") or {}
    if not pl.get("line"):
        return "<p>Not planned.</p>"
    names = acc["causes"]
    near = acc.get("near_face", {})
    summary = cause_summary(acc)
    rows = [(c, f"{s:.2f} s", f"{100 * sh:.1f} %", f"near the {near[c]} face" if c in near else "")
            for c, s, sh in summary]
    head = summary[0]
    lead = (f"<p><b>{100 * head[2]:.0f} % of the cycle is {head[0]}"
            + (f" near the cube's {near[head[0]]} face" if head[0] in near else "") + ".</b></p>")
    order = np.argsort(-np.asarray(pl["time_s"]), kind="stable")[:25]
    lrows = [(pl["line"][i], f"{pl['time_s'][i]:.3f} s", f"{pl['lost_vs_feed_s'][i]:.3f} s", names[pl["cause"][i]])
             for i in order.tolist()]
    if len(pl["line"]) <= CSV_MAX_LINES:
        csv = base64.b64encode(accounting_csv(acc).encode()).decode("ascii")
        link = (f"<p><a id='time-csv' download='time-per-line.csv' href='data:text/csv;base64,{csv}'>"
                "per-line time and causes (CSV)</a></p>")
    else:
        link = f"<p>{len(pl['line'])} lines: the per-line figures are in the JSON (time_accounting.per_line).</p>"
    return (f"<p>Each sample of the cycle (every {1000 * acc['resolution_s']:.3g} ms) is charged to the limit "
            f"that binds there (used to {100 * NEAR_LIMIT:.0f} % or more; the most used if several).</p>"
            + lead + htmlpage.table(rows, ["cause", "time", "share of the cycle", "where, mostly"])
            + htmlpage.table(lrows, ["line", "time", "lost against F", "binds most"]) + link)
