"""What a job found, for people and for programs: the summary text, the JSON report, the HTML page.

The JSON keys are stable and documented in docs/reference.md; the HTML page is one self-contained file
with matplotlib figures embedded.
"""
from __future__ import annotations

import html
import json
import math

import numpy as np

from .. import canon
from . import htmlpage, view3d
from ..output.atomic import atomic_write
from ..checks.findings import ERROR, WARNING

MAX_PLOT_SAMPLES = 20000
PICTURE_TRIANGLES = 60000    # the machined part's picture drawn with at most this many triangles


# ------------------------------------------------------------------------------------ figures
def _finite(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def build_json(res, accounting: bool = True) -> dict:
    """The report as a JSON-ready dict (keys documented in docs/reference.md). The workspace figures are
    the job's reach check (``res.reach``), as the findings are. ``accounting`` False: no
    ``time_accounting`` (null), for a job that writes neither the JSON nor the HTML page, the
    only readers of it (the summary does not print it; 0.3-1.3 s of bear.nc's, the relief's and
    the million-line job's runs)."""
    from ..checks.reach import Reach
    m = res.machine
    motions = res.program.motions if res.program is not None else canon.empty(0)
    kind = motions["kind"]           # counted in place: a copy of the moves is 260 MB on 1M lines
    p = res.plan
    workspace = (res.reach if res.reach is not None else Reach()).to_json()
    stock = res.stock
    sim = res.sim
    fit_errors = [f for f in res.findings if f.code == "STOCK_OUTSIDE_CUBE"]
    return {
        "program": res.program_path,
        "ok": res.ok,
        "findings": [{"severity": f.severity, "code": f.code, "line": f.line, "message": f.message}
                     for f in res.findings],
        "machine": {
            "name": m.name,
            **m.kinematics.report_fields(jerk_limited=res.jerk_limited),
            "cube_min_mm": m.cube_min.tolist(), "cube_max_mm": m.cube_max.tolist(),
            "joint_min_mm": m.joint_min_mm.tolist(), "joint_max_mm": m.joint_max_mm.tolist(),
            "joint_velocity_mm_s": m.joint_velocity_mm_s.tolist(),
            "joint_acceleration_mm_s2": m.joint_acceleration_mm_s2.tolist(),
            "joint_jerk_mm_s3": m.jerk_limit_mm_s3.tolist() if res.jerk_limited else None,
            "jerk_limit_assumed": m.jerk_assumed,
            "limits_assumed": m.limits_assumed,
            "origin_mm": None if m.kinematics.places_part else m.program_origin.tolist(),
            "rate_hz": m.servo_rate_hz,
        },
        "motion": {
            "motions": int(np.isin(kind, canon.MOTION_KINDS).sum()),
            "rapids": int(np.sum(kind == canon.RAPID)),
            "feeds": int(np.sum(kind == canon.FEED)),
            "arcs": int(np.sum(kind == canon.ARC)),
            "probes": int(np.sum(kind == canon.PROBE)),
            "planned": p is not None,
            "cycle_time_s": _finite(p.cycle_time_s) if p is not None else None,
            "path_length_mm": _finite(p.path_length_mm) if p is not None else None,
            # a table machine: the angle length of its moves of the angles alone
            **({"rotary_only_deg": _finite(p.toolpath.rotary_only_deg) if p is not None else None}
               if res.machine.kinematics.n_coordinates > 3 else {}),
            "peak_joint_velocity_ratio": _finite(p.peak_joint_velocity_ratio) if p is not None else None,
            "peak_joint_acceleration_ratio": _finite(p.peak_joint_acceleration_ratio) if p is not None else None,
            "peak_feed_ratio": _finite(p.peak_feed_ratio) if p is not None else None,
            "peak_joint_jerk_ratio": _finite(p.peak_joint_jerk_ratio) if p is not None else None,
            "cycle_time_without_jerk_limit_s": _finite(p.cycle_time_s_without_jerk_limit) if p is not None else None,
            # the corners the stream stops at where the program blends them (STREAM_WITHIN_LIMITS)
            "corner_stops": int(p.corner_stops) if p is not None else None,
            "line_start_times_s": (dict(zip(map(str, p.line_numbers.tolist()),
                                            np.round(p.line_start_s, 6).tolist()))
                                   if p is not None else {}),
        },
        "workspace": workspace,
        # where the seconds go, per cause and per line (report/view3d.py; keys in docs/reference.md)
        "time_accounting": view3d.accounting_json(p) if accounting else None,
        "tools": {str(n): {"shape": t.shape, "diameter_mm": t.diameter_mm,
                           "flute_length_mm": t.flute_length_mm,
                           **(res.tool_sources[n].to_dict() if n in res.tool_sources else {"source": None})}
                  for n, t in sorted(res.tools.items())},
        "stock": {
            "box_mm": [float(v) for v in stock.box_mm] if stock is not None else None,
            "source": getattr(stock, "source", None),
            "assumed": getattr(stock, "assumed", "") or None,
            "inside_cube": not fit_errors if stock is not None else None,
            "removed_volume_mm3": _finite(sim.removed_volume_mm3) if sim is not None else None,
            "part_volume_mm3": _finite(sim.part_volume_mm3) if sim is not None else None,
            "part_bbox_mm": ([_finite(v) for v in sim.part_bbox_mm] if sim is not None else None),
            "simulated": sim is not None,
            # where the simulation ends each probe move (G38.x), [] without a simulation
            "probes": [p.to_dict() for p in sim.probes] if sim is not None else [],
        },
        "outputs": dict(res.outputs),
        "timings_s": dict(res.timings_s),
        # the process's peak resident memory at the end of each stage, MB, the simulation
        # workers' largest (they are separate processes) and the forked workers' (the planning's)
        # largest, the pages each shares with the process included
        "peak_rss_mb": {**res.peak_rss_mb,
                        **({"simulation_workers": round(sim.worker_peak_mb, 1)}
                           if sim is not None and sim.worker_peak_mb else {})},
        # the legs, carriages, platform and spindle housing along the stream (checks/body.py)
        "body": res.body.to_json() if res.body is not None else None,
        "origin_note": res.origin_note or None,
        # --origin best: the centre's, auto's and the chosen placement's figures (null otherwise)
        "placement": res.placement,
    }


def write_json(report: dict, path, staged: bool = False) -> None:
    """``staged``: ``path`` is already an ``OutputSet`` temporary file (``atomic.atomic_write``)."""
    with atomic_write(path, staged=staged) as f:
        json.dump(report, f, indent=2)
        f.write("\n")


def summary_text(res, report: dict) -> str:
    """The few lines a machinist reads after every run."""
    mo, ws, st = report["motion"], report["workspace"], report["stock"]
    n_err = sum(f.severity == ERROR for f in res.findings)
    n_warn = sum(f.severity == WARNING for f in res.findings)
    head = "OK" if res.ok else f"NOT OK ({n_err} error{'s' * (n_err != 1)})"
    out = [f"{res.program_path}: {head}"]
    out.append(f"  motions {mo['motions']} ({mo['rapids']} rapid, {mo['feeds']} feed, {mo['arcs']} arc"
               + (f", {mo['probes']} probe" if mo["probes"] else "") + ")"
               + (f", path {mo['path_length_mm']:.1f} mm" if mo["path_length_mm"] is not None else "")
               + (f" and {mo['rotary_only_deg']:.1f} deg of turns alone" if mo.get("rotary_only_deg") else ""))
    if mo["planned"]:
        out.append(f"  cycle time {_hms(mo['cycle_time_s'])}; peak use of the joint limits: velocity "
                   f"{100 * mo['peak_joint_velocity_ratio']:.1f} %, acceleration "
                   f"{100 * mo['peak_joint_acceleration_ratio']:.1f} %"
                   + (f", jerk {100 * mo['peak_joint_jerk_ratio']:.1f} %" if mo["peak_joint_jerk_ratio"] is not None else "")
                   + f"; feed {100 * mo['peak_feed_ratio']:.1f} % of F")
        if mo["cycle_time_without_jerk_limit_s"] is not None:
            jl = report["machine"]["joint_jerk_mm_s3"]
            out.append(f"  jerk limited to {max(jl):.4g} mm/s^3"
                       + (" (assumed)" if report["machine"]["jerk_limit_assumed"] else "")
                       + f"; {_hms(mo['cycle_time_without_jerk_limit_s'])} without the jerk limit")
    else:
        out.append("  not retimed (see findings)")
    if not ws["inside"]:
        first = ws["first_outside"]
        out.append(f"  OUTSIDE the workspace: {ws['motions_outside']} motion(s) leave the machine's reach, "
                   f"the first at line {first['line']}"
                   + (f"; {-ws['min_margin_mm']:.1f} mm beyond the cube's faces at most"
                      if ws["min_margin_mm"] is not None and ws["min_margin_mm"] < 0 else ""))
    if ws["psi_min"] is not None:
        out.append(f"  psi met [{ws['psi_min']:.3f}, {ws['psi_max']:.3f}], kappa max {ws['kappa_max']:.3f}, "
                   f"closest approach to the cube's faces {ws['min_margin_mm']:.1f} mm")
    if report["origin_note"]:
        out.append(f"  {report['origin_note']}")
    line = res.body.summary_line() if res.body is not None else None
    if line:
        out.append(f"  {line}")
    used = np.unique(res.program.motions["tool"]).tolist() if res.program is not None else []
    described = [f"T{n} {res.tools[n].diameter_mm:g} mm {res.tools[n].shape} ("
                 + (res.tool_sources[n].describe() if n in res.tool_sources else "?") + ")"
                 for n in used if n in res.tools]
    if described:
        out.append("  tools: " + "; ".join(described))
    if st["simulated"]:
        out.append(f"  removed {st['removed_volume_mm3']:.1f} mm^3, part {st['part_volume_mm3']:.1f} mm^3 "
                   f"(stock {st['source']})")
    elif _not_simulated(res):
        out.append("  NOT SIMULATED (--no-sim): collisions with the stock were not checked")
    forced = any(f.code == "SETPOINTS_FORCED" for f in res.findings)
    for k, v in report["outputs"].items():
        out.append(f"  {k}: {v}" + (" (the verdict is NOT OK: written with --force)" if k == "setpoints" and forced else ""))
    if res.findings:
        out.append(f"  findings: {n_err} error(s), {n_warn} warning(s)")
        shown = _grouped_findings(res.findings)
        for text in shown[:20]:
            out.append(f"    {text}")
        if len(shown) > 20:
            out.append(f"    ... {len(shown) - 20} more (see --json / --report)")
    else:
        out.append("  findings: none")
    return "\n".join(out)


def _not_simulated(res) -> bool:
    """--no-sim (the finding NOT_SIMULATED): every form of the report says so."""
    return any(f.code == "NOT_SIMULATED" for f in res.findings)


def _grouped_findings(findings) -> list[str]:
    """One row per (severity, code, message shape): repeated warnings name their lines once."""
    rows, index = [], {}
    for f in findings:
        key = (f.severity, f.code, f.message)
        if key in index:
            rows[index[key]][3].append(f.line)
        else:
            index[key] = len(rows)
            rows.append([f.severity, f.code, f.message, [f.line]])
    out = []
    for sev, code, msg, lines in rows:
        lines = [ln for ln in lines if ln is not None]
        where = ""
        if lines:
            uniq = sorted(set(lines))
            where = "line " + ", ".join(map(str, uniq[:8])) + (" ..." if len(uniq) > 8 else "") + ": "
        out.append(f"{sev}: {code}: {where}{msg}")
    return out


def _hms(t: float) -> str:
    if t < 60:
        return f"{t:.2f} s"
    h, rem = divmod(t, 3600)
    mnt, s = divmod(rem, 60)
    return (f"{int(h)} h " if h else "") + f"{int(mnt)} min {s:.1f} s ({t:.1f} s)"


# ---------------------------------------------------------------------------------- HTML page
def _plot_times(plan, n=MAX_PLOT_SAMPLES):
    T = plan.cycle_time_s
    return np.linspace(0.0, T, int(max(2, min(n, T * plan.machine.servo_rate_hz + 1))))


def fig_joints(plan):
    plt = _plt()
    m = plan.machine
    t = _plot_times(plan)
    st = plan.state(t)
    fig, ax = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    names = list(plan.machine.kinematics.joint_names)
    for j in range(3):
        ax[0].plot(t, st.rho[:, j], lw=0.8, label=names[j])
        ax[1].plot(t, st.rho_dot[:, j], lw=0.8)
        ax[2].plot(t, st.rho_ddot[:, j], lw=0.6)
    for y in (m.joint_min_mm[0], m.joint_max_mm[0]):
        ax[0].axhline(y, color="k", ls="--", lw=0.8)
    for sgn in (-1, 1):
        ax[1].axhline(sgn * m.joint_velocity_mm_s[0], color="r", ls="--", lw=0.8)
        ax[2].axhline(sgn * m.joint_acceleration_mm_s2[0], color="r", ls="--", lw=0.8)
    ax[0].set_ylabel("joint position (mm)")
    ax[1].set_ylabel("joint velocity (mm/s)")
    ax[2].set_ylabel("joint acceleration (mm/s²)")
    ax[2].set_xlabel("time (s)")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[0].set_title("Joint setpoints against their limits (dashed: stroke, velocity and acceleration limits)")
    fig.tight_layout()
    return fig


def fig_table_axes(plan):
    """A table machine's angle joints against their travel and limits (each in deg)."""
    plt = _plt()
    m = plan.machine
    t = _plot_times(plan)
    st = plan.state(t)
    names, nj = list(m.kinematics.joint_names), m.kinematics.n_joints
    v, a = m.joint_velocity_limits, m.joint_acceleration_limits
    fig, ax = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    for j in range(3, nj):
        line, = ax[0].plot(t, st.rho[:, j], lw=0.8, label=names[j].upper())
        for y in (m.joint_min_mm[j], m.joint_max_mm[j]):
            ax[0].axhline(y, color=line.get_color(), ls="--", lw=0.6)
        ax[1].plot(t, st.rho_dot[:, j], lw=0.8, color=line.get_color())
        ax[2].plot(t, st.rho_ddot[:, j], lw=0.6, color=line.get_color())
        for sgn in (-1, 1):
            ax[1].axhline(sgn * v[j], color=line.get_color(), ls="--", lw=0.6)
            ax[2].axhline(sgn * a[j], color=line.get_color(), ls="--", lw=0.6)
    ax[0].set_ylabel("angle (deg)")
    ax[1].set_ylabel("rate (deg/s)")
    ax[2].set_ylabel("acceleration (deg/s²)")
    ax[2].set_xlabel("time (s)")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[0].set_title("Table axes against their travel and limits (dashed)")
    fig.tight_layout()
    return fig


def fig_speed(plan):
    plt = _plt()
    t = _plot_times(plan)
    st = plan.state(t)
    tp = plan.toolpath
    seg = tp.segment_at(st.s)
    feed = np.where(tp.rapid[seg] | ~np.isfinite(tp.feed_mm_s[seg]), np.nan, tp.feed_mm_s[seg])
    fig, ax = plt.subplots(figsize=(11, 3.5))
    ax.plot(t, st.speed_mm_s * 60, lw=0.8, label="tool speed")
    ax.plot(t, feed * 60, lw=1.0, color="k", ls="--", label="programmed feed F")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mm/min")
    ax.set_title("Tool tip speed against the programmed feed (rapids: no F)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


def fig_psi(plan):
    plt = _plt()
    m = plan.machine
    t = _plot_times(plan, 5000)
    st = plan.state(t)
    psi = m.velocity_factors(st.position)
    fig, ax = plt.subplots(2, 1, figsize=(11, 5), sharex=True)
    for k, lab in enumerate(["psi1", "psi2", "psi3"]):
        ax[0].plot(st.s, psi[:, k], lw=0.8, label=lab)
    for y in (m.kinematics.velocity_factor_range or ()):
        ax[0].axhline(y, color="r", ls="--", lw=0.8)
    ax[0].set_ylabel("velocity factors psi")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(st.s, psi[:, 0] / psi[:, 2], lw=0.8, color="purple")
    ax[1].set_ylabel("condition number kappa")
    ax[1].set_xlabel("path length s (mm)")
    ax[0].set_title("Velocity factors and conditioning along the path (dashed: the machine's psi bounds)")
    fig.tight_layout()
    return fig


def _box_edges(lo, hi):
    c = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                   lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])
    e = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return c, e


def polylines(segments) -> np.ndarray:
    """Segments (N, 2, D) as one polyline (M, D): each segment's end, its start first where it
    does not begin at the previous one's end, and a NaN row before each such start (matplotlib
    lifts the pen there). One line of M points draws in a fraction of the time a collection of
    N segments takes (the 60k-motion relief's 75,000 pieces: the figure drawn and saved in 0.7 s
    where it took 2.9 s)."""
    seg = np.asarray(segments, float)
    if not len(seg):
        return np.zeros((0, seg.shape[-1] if seg.ndim == 3 else 3))
    n, d = len(seg), seg.shape[2]
    broken = np.ones(n, bool)
    broken[1:] = np.any(seg[1:, 0] != seg[:-1, 1], axis=1)
    rows = n + 2 * int(broken.sum())
    out = np.empty((rows, d))
    # row of each segment's end: its own, plus two (NaN, start) for every break up to and with it
    end_at = np.arange(n) + 2 * np.cumsum(broken)
    out[end_at] = seg[:, 1]
    b = np.flatnonzero(broken)
    out[end_at[b] - 1] = seg[b, 0]
    out[end_at[b] - 2] = np.nan
    return out[1:]


def fig_toolpath(res):
    """The tool path in the workspace cube (machine frame): three views and an isometric one."""
    plt = _plt()
    from ..checks.reach import Reach
    m = res.machine
    reach = res.reach if res.reach is not None else Reach()
    # the programmed path as the reach check saw it: its pieces, and the motions it found outside
    pieces, kind, outside = reach.pieces_mm, reach.piece_kind, reach.piece_outside
    rapid = (kind == canon.RAPID) & ~outside
    layers = [(polylines(pieces[~rapid & ~outside]), dict(color="tab:blue", lw=0.5)),
              (polylines(pieces[rapid]), dict(color="tab:red", lw=0.5, ls="--")),
              (polylines(pieces[outside]), dict(color="magenta", lw=1.5))]
    cube = _box_edges(m.cube_min, m.cube_max)
    stock = (None, None)     # no stock (a program without cutting moves): only the cube is drawn
    if res.stock is not None:
        b = np.asarray(res.stock.box_mm, float)
        corners = m.to_machine(np.array([[b[i], b[j], b[k]] for i in (0, 3) for j in (1, 4) for k in (2, 5)]), 0.0)
        stock = _box_edges(corners.min(0), corners.max(0))
    fig = plt.figure(figsize=(12, 11))
    views = [("top (X-Y)", 0, 1), ("front (X-Z)", 0, 2), ("side (Y-Z)", 1, 2)]
    for i, (title, a, b) in enumerate(views):
        ax = fig.add_subplot(2, 2, i + 1)
        for (c, e), col in ((cube, "k"), (stock, "tab:orange")):
            if c is None:
                continue
            for u, v in e:
                ax.plot(c[[u, v], a], c[[u, v], b], color=col, lw=1.0)
        for line, style in layers:
            if len(line):
                ax.plot(line[:, a], line[:, b], **style)
        if len(reach.outside_mm):
            ax.plot(reach.outside_mm[:, a], reach.outside_mm[:, b], "kx", ms=6)
        ax.autoscale_view()
        ax.set_aspect("equal")
        ax.set_title(title + " — cube black, stock orange, rapids red, out of reach magenta", fontsize=9)
        ax.set_xlabel("xyz"[a] + " (mm, machine frame)")
        ax.set_ylabel("xyz"[b] + " (mm)")
    ax = fig.add_subplot(2, 2, 4, projection="3d")
    for (c, e), col in ((cube, "k"), (stock, "tab:orange")):
        if c is None:
            continue
        for u, v in e:
            ax.plot(c[[u, v], 0], c[[u, v], 1], c[[u, v], 2], color=col, lw=1.0)
    for line, style in layers:
        if len(line):
            ax.plot(line[:, 0], line[:, 1], line[:, 2], **style)
    if len(reach.outside_mm):
        ax.plot(reach.outside_mm[:, 0], reach.outside_mm[:, 1], reach.outside_mm[:, 2], "kx", ms=6)
    ends = [m.cube_min[None], m.cube_max[None], pieces.reshape(-1, 3)]
    lo, hi = np.min(np.concatenate(ends), 0), np.max(np.concatenate(ends), 0)
    ax.set_xlim(lo[0], hi[0]); ax.set_ylim(lo[1], hi[1]); ax.set_zlim(lo[2], hi[2])  # noqa: E702
    ax.set_box_aspect(tuple(hi - lo))
    ax.view_init(elev=25, azim=-55)
    ax.set_title("isometric")
    fig.tight_layout()
    return fig


def fig_part(sim, max_triangles: int = PICTURE_TRIANGLES):
    plt = _plt()
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    if sim.part.is_empty():
        return None
    part, _ = view3d.simplified_part(sim, max_triangles)
    mesh = part.to_mesh()
    V = np.asarray(mesh.vert_properties)[:, :3]
    F = np.asarray(mesh.tri_verts)
    tri = V[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    light = np.array([0.4, -0.5, 0.77])
    shade = 0.35 + 0.65 * np.clip(n @ (light / np.linalg.norm(light)), 0, 1)
    colors = np.stack([shade * 0.75, shade * 0.8, shade * 0.9, np.ones_like(shade)], 1)
    fig = plt.figure(figsize=(10, 8))
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(tri, facecolors=colors, edgecolors="none"))
    lo, hi = V.min(0), V.max(0)
    ax.set_xlim(lo[0], hi[0]); ax.set_ylim(lo[1], hi[1]); ax.set_zlim(lo[2], hi[2])  # noqa: E702
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-3)))
    ax.view_init(elev=40, azim=-60)
    ax.set_title(f"Machined part (program frame, {part.num_tri()} triangles shown)")
    return fig


def time_per_line(plan):
    """Seconds spent on each source line (all its executions): the time accounting's
    (``view3d.accounting_of``, the same samples the JSON and the tables read)."""
    pl = view3d.accounting_of(plan)["per_line"]
    return dict(zip(pl["line"], pl["time_s"]))


def fig_time(plan):
    plt = _plt()
    per_line = time_per_line(plan)
    top = sorted(per_line.items(), key=lambda kv: -kv[1])[:25]
    fig, ax = plt.subplots(1, 2, figsize=(12, 5))
    ax[0].barh([f"line {ln}" for ln, _ in top][::-1], [v for _, v in top][::-1], color="tab:green")
    ax[0].set_xlabel("time (s)")
    ax[0].set_title("Where the time goes: the 25 slowest G-code lines")
    # cumulative time along the program
    keys = np.array(sorted(per_line))
    ax[1].plot(keys, np.cumsum([per_line[k] for k in keys]), lw=1.0)
    ax[1].set_xlabel("G-code line")
    ax[1].set_ylabel("cumulative time (s)")
    ax[1].set_title(f"Cycle time {plan.cycle_time_s:.2f} s")
    fig.tight_layout()
    return fig


def _body_rows(b) -> list[tuple[str, str]]:
    """The JSON's ``body`` as summary rows: each part's least clearance, its line."""
    if b is None:
        return []
    if not b["modelled"]:
        return [("machine body", b["note"])]
    rows = [(f"clearance: {p['part']}", f"{p['clearance_mm']:.2f} mm to the {p['against']} (line {p['line']})"
             if p["part"] != "legs" else f"{p['clearance_mm']:.2f} mm ({p['against']}, line {p['line']})")
            for p in b["closest"]]
    rows.append(("machine body", f"{b['collisions']} collision finding(s); sampled every {b['max_step_mm']:.2f} mm "
                 f"of body motion (at most {b['between_samples_mm']:.2f} mm closer between samples); geometry "
                 + ("ASSUMED: " + ", ".join(b["geometry_assumed"]) if b["geometry_assumed"] else "from the machine file")))
    return rows


def _pictures(res) -> list:
    """The page's sections after its tables, each drawn by a function of the report:
    (title, draw(report) -> HTML). The first and the last take the simplified part."""
    out = [("The part and the path in 3D, and the program", lambda report: view3d.section_html(res, report)),
           ("Tool path in the workspace cube", lambda report: _img(fig_toolpath(res), "tool path"))]
    plan = res.plan
    if plan is not None:
        out.append(("Joint position, velocity and acceleration", lambda report: _img(fig_joints(plan), "joints")))
        if plan.machine.kinematics.n_joints > 3:
            out.append(("Table axes: angle, rate and acceleration",
                        lambda report: _img(fig_table_axes(plan), "table axes")))
        out.append(("Tool speed and programmed feed", lambda report: _img(fig_speed(plan), "speed")))
        out.append(("Velocity factors and condition number along the path",
                    lambda report: _img(fig_psi(plan), "psi")))
        out.append(("Where the time goes", lambda report: view3d.cause_table(view3d.accounting_of(plan))
                    + _img(fig_time(plan), "time per line")))
    if res.sim is not None:
        def part_section(report):
            f = fig_part(res.sim)
            return _img(f, "part") if f is not None else "<p>Nothing left of the stock.</p>"
        out.append(("The machined part", part_section))
    return out


def start_html(res) -> None:
    """What the HTML page can start before the stages after the simulation end: the part's
    simplifications for the 3D view and the picture, in a worker process."""
    if res.sim is not None:
        view3d.simplify_ahead(res.sim, min(view3d.MAX_PART_TRIANGLES, PICTURE_TRIANGLES))


def html_steps(res) -> int:
    """How many times ``render_html`` reports progress: the tables, then each picture."""
    return len(_pictures(res)) + 1


def render_html(res, report: dict, progress=None) -> str:
    """The HTML page of the report; ``progress(done, html_steps(res))`` after its tables and
    after each picture (the 3D view and each figure take up to seconds on a long program)."""
    pictures = _pictures(res)
    bar = progress or (lambda done, total: None)
    total = len(pictures) + 1
    sections = []
    mo, ws, st = report["motion"], report["workspace"], report["stock"]
    m = res.machine
    k = m.kinematics
    rows = [("program", res.program_path), ("verdict", "OK" if res.ok else "NOT OK"),
            ("motions", mo["motions"]),
            ("cycle time", _hms(mo["cycle_time_s"]) if mo["cycle_time_s"] is not None else "not planned"),
            ("path length", (f"{mo['path_length_mm']:.1f} mm" if mo["path_length_mm"] is not None else "-")
             + (f" and {mo['rotary_only_deg']:.1f} deg of turns alone" if mo.get("rotary_only_deg") else "")),
            ("peak joint velocity / limit", _pct(mo["peak_joint_velocity_ratio"])),
            ("peak joint acceleration / limit", _pct(mo["peak_joint_acceleration_ratio"])),
            ("peak tool speed / F", _pct(mo["peak_feed_ratio"])),
            ("workspace", _workspace_verdict(ws)),
            ("psi met", f"[{ws['psi_min']:.3f}, {ws['psi_max']:.3f}] (lines {_line(ws, 'psi_min')}, "
                        f"{_line(ws, 'psi_max')})" if ws["psi_min"] is not None else "-"),
            ("kappa max", f"{ws['kappa_max']:.3f} (line {_line(ws, 'kappa_max')})"
                          if ws["kappa_max"] is not None else "-"),
            ("closest approach to the cube faces", f"{ws['min_margin_mm']:.2f} mm (line {_line(ws, 'min_margin_mm')})"
                                                   if ws["min_margin_mm"] is not None else "-"),
            *_body_rows(report["body"]),
            ("stock", f"{st['box_mm']} ({st['source']})"),
            ("removed volume", f"{st['removed_volume_mm3']:.1f} mm³" if st["removed_volume_mm3"] is not None else "-"),
            ("part volume", f"{st['part_volume_mm3']:.1f} mm³" if st["part_volume_mm3"] is not None else "-"),
            *([("simulation", "NOT SIMULATED (--no-sim): collisions with the stock were not checked")]
              if _not_simulated(res) else []),
            ("machine", f"{report['machine']['name']}; "
                        + f"limits {'ASSUMED' if report['machine']['limits_assumed'] else 'from the machine file'}"
                        + (f"; jerk limit {'ASSUMED' if report['machine']['jerk_limit_assumed'] else 'from the machine file'}"
                           if report['machine']['joint_jerk_mm_s3'] is not None else "; not jerk-limited (--no-jerk-limit)")),
            *k.design_rows(),
            ("program zero", k.program_zero_text(m.program_origin)
             + (" (ASSUMED)" if k.part_offset_assumed else "")) if k.places_part else
            ("program origin (machine frame)", ", ".join(f"{v:.3f}" for v in report["machine"]["origin_mm"]) + " mm")]
    sections.append(("Summary", htmlpage.table(rows)))
    frows = [(f.severity, f.code, f.line if f.line is not None else "", f.message) for f in res.findings]
    sections.append(("Findings", htmlpage.table(frows, ["severity", "code", "line", "message"])
                     if frows else "<p class='ok'>No findings.</p>"))
    bar(1, total)
    # the 3D view and the part's picture, which take the simplified part, drawn last (its
    # simplifications may still be running in a worker: ``start_html``); the page in its order
    part_first_last = [0, len(pictures) - 1] if res.sim is not None else [0]
    order = [i for i in range(len(pictures)) if i not in part_first_last] + part_first_last
    drawn = {}
    for n, i in enumerate(order):
        drawn[i] = pictures[i][1](report)
        bar(n + 2, total)
    sections += [(pictures[i][0], drawn[i]) for i in range(len(pictures))]
    peaks = report["peak_rss_mb"]
    tim = htmlpage.table([(k, f"{v:.3f} s", f"{peaks[k]:.0f} MB" if k in peaks else "")
                          for k, v in report["timings_s"].items()]
                         + ([("simulation workers", "", f"{peaks['simulation_workers']:.0f} MB")]
                            if "simulation_workers" in peaks else [])
                         + ([("forked workers (shared pages included)", "", f"{peaks['forked_workers']:.0f} MB")]
                            if "forked_workers" in peaks else []),
                         ["stage", "time", "peak memory so far"])
    sections.append(("Timings and memory", tim))
    return htmlpage.page(f"orthoglide-post: {html.escape(res.program_path)}", sections, view3d.VIEW_STYLE)


def _workspace_verdict(ws) -> str:
    if ws["inside"]:
        return "inside: the cube, every joint's stroke and the psi bounds"
    return (f"OUTSIDE: {ws['motions_outside']} motion(s) leave the machine's reach, the first at line "
            f"{ws['first_outside']['line']}")


def _line(ws, figure):
    w = ws["where"].get(figure)
    return w["line"] if w else "-"


def write_html(res, report: dict, path, staged: bool = False, progress=None) -> None:
    text = render_html(res, report, progress)
    with atomic_write(path, staged=staged) as f:
        f.write(text)


def _plt():
    """pyplot on the file-only Agg backend: reports are written on machines with no display."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _img(fig, alt):
    return htmlpage.img_tag(htmlpage.figure_png(fig, dpi=90), alt)


def _pct(v):
    return f"{100 * v:.2f} %" if v is not None else "-"
