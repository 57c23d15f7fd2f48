"""One job: a program through every stage, as ``orthoglide-post PART`` runs it.

Library users call ``run_job(path, JobOptions(...))`` and get a ``JobResult`` with the program,
findings, plan, simulation, reports, outputs and per-stage timings; the CLI only turns options
into ``JobOptions`` and prints ``res.summary`` (or ``res.report``).

The stages, in order, each a function with typed inputs that adds its results and findings to the
``JobResult``: ``parse_program``, ``assume_tools``, ``place``, ``check_bounds``, ``choose_stock``,
``check_reach_and_fit``, ``retime``, ``simulate_removal``, ``export_setpoints``, ``write_reports``.
None of them asks which machine it runs on: what differs is a member of ``machine.kinematics``.
"""
from __future__ import annotations

import os
import stat
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .path import arcs, frames
from . import canon, gcode
from .gcode import filekind
from .output.atomic import OutputSet
from .errors import GCodeError, OrthoglideError, PlanningError, UnreachableError
from .checks.findings import ERROR, INFO, WARNING, Finding, has_errors
from .machine import ASSUMED_JERK_PER_S, Machine
from .processes import cleaning_up, forked_peak_mb, peak_rss_mb
from .sim.tooling import (interpreter_tool_table, known_tools, sidecar, undescribed_tools,
                          with_assumed_tools)

SETPOINT_SUFFIX = {"csv": ".setpoints.csv", "hal": ".setpoints.hal", "npz": ".setpoints.npz"}
MAX_STREAM_GB = 10.0    # default bound on a setpoint file (--max-stream-gb): 60 h at 1 kHz in CSV
MAX_ARC_TURNS = 1000    # default bound on the arcs' full turns beyond their first (--max-arc-turns)
MAX_FILTER_SAMPLES = 20_000_000   # default bound on the samples the jerk filter checks a round (--max-filter-samples)
PLAN_BYTES_PER_GRIDPOINT = 520   # measured: a 1000-turn helix, 62,887 gridpoints, 32.5 MB traced


@dataclass
class JobOptions:
    machine: Machine = field(default_factory=Machine.default)
    origin: str | tuple | None = None          # None: the machine file's (cube centre); "auto"; "best"; (x, y, z)
    stock: str | None = None                   # "auto", "X0,Y0,Z0,X1,Y1,Z1", a mesh file; None: sidecar/machine/auto
    tools: tuple[str, ...] = ()                # --tool N:SHAPE:DIAMETER[:CORNER]
    tool_table: str | None = None              # LinuxCNC .tbl
    rate_hz: float | None = None
    fmt: str = "csv"
    out_dir: str | None = None
    write_setpoints: bool = True               # False with --check
    force: bool = False                        # --force: setpoints also for a NOT OK verdict, flagged
    simulate: bool = True                      # False with --no-sim
    stl: str | None = None                     # the machined part, written by the simulation
    json_path: str | None = None               # the JSON report (the document is res.report in any case)
    html_path: str | None = None               # the HTML report
    design_stl: str | None = None
    warn_codes: tuple[str, ...] = ()
    search_path: tuple[str, ...] = ()
    max_loop_iterations: int = 1_000_000       # a loop jumping back more often is a runaway: error
    max_lines: int = 10_000_000                # more lines executed (loops counted) is an error
    tool_tolerance_mm: float | None = None     # simulated tools' polygon tolerance; None: from the cut depth
    max_stream_gb: float = MAX_STREAM_GB       # a longer setpoint stream is refused before it is written
    max_arc_turns: int = MAX_ARC_TURNS         # more extra turns in all (G2/G3 P) are refused before any work
    max_filter_samples: int = MAX_FILTER_SAMPLES   # a longer moving stream is not jerk-limited (refused when written)
    jerk_limit: bool = True                    # False with --no-jerk-limit: TOPP-RA's velocity and acceleration only
    corner_stops: bool = True                  # False with --no-corner-stops: no stop where the program blends a corner
    progress: object = None                    # callable(stage, done, total) or None


@dataclass
class JobResult:
    program_path: str
    machine: Machine
    program: canon.Program | None = None
    findings: list = field(default_factory=list)
    plan: object = None
    sim: object = None
    reach: object = None                       # reach.Reach: the workspace verdict and figures
    body: object = None                        # checks.body.BodyCheck: the machine's body along the stream
    stock: object = None                       # stock.Stock
    tools: dict = field(default_factory=dict)
    tool_sources: dict = field(default_factory=dict)   # number -> tooling.ToolSource
    outputs: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)
    peak_rss_mb: dict = field(default_factory=dict)   # stage -> this process's peak so far, MB
    origin_note: str = ""
    placement: dict | None = None              # --origin best: "centre", "auto", "best" -> their figures
    jerk_limit_requested: bool = True          # False with --no-jerk-limit
    table_not_plannable: bool = False          # TABLE_NOT_PLANNED: tools of different gauge lengths
    report: dict | None = None                 # the JSON document (report.job_report.build_json)
    summary: str = ""                          # the text the command prints

    @property
    def jerk_limited(self) -> bool:
        """Whether the stream is timed for the joint jerk limit too: the plan says so; before
        (or without) a plan, whether it was asked for."""
        return self.plan.jerk_limited if self.plan is not None else self.jerk_limit_requested

    @property
    def ok(self) -> bool:
        return not has_errors(self.findings)


def from_first_position(motions: np.ndarray) -> np.ndarray:
    """For the simulation: the first move starts at its own end point. Where the machine stands
    before the program runs is unknown (rs274 says 0, 0, 0, the program zero, which is usually on
    the stock's top face), so sweeping the tool from there would report crashes that are not."""
    kinds = np.flatnonzero(np.isin(motions["kind"], canon.MOTION_KINDS))
    if not len(kinds):
        return motions
    out = motions.copy()
    out["start"][kinds[0]] = out["end"][kinds[0]]
    out["start_abc"][kinds[0]] = out["end_abc"][kinds[0]]     # and the table at its first angles
    return out


def program_extent(motions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the programmed path (program frame): lines' end points and arcs' true
    extent (only the axis extremes their sweep passes through)."""
    return arcs.motion_bounds(motions)


def place_program(m: Machine, origin, motions: np.ndarray) -> tuple[Machine, str]:
    """``m`` with program zero at ``origin`` (None: as it is; "auto": the path's box centred in
    the cube; (x, y, z) mm in the machine frame; "best": as it is until ``check_reach_and_fit``
    knows the stock), and the words that say where it went."""
    if origin is None:
        return m, ""
    if isinstance(origin, str) and origin == "best":
        return m, ""            # placed once the stock is known (check_reach_and_fit)
    if m.kinematics.places_part:
        raise OrthoglideError("--origin does not apply to a machine with a rotary table: its "
                              "table.part_offset_mm places program zero on the table (--origin best "
                              "searches that)", file=m.source if m.source not in ("built-in", "dict") else None)
    if isinstance(origin, str) and origin == "auto":
        lo, hi = program_extent(motions)
        centre = 0.5 * (lo + hi)
        origin = frames.origin_placing(centre, m.cube_centre, m.rotation)
        return m.with_origin(origin), (f"program zero placed at {frames.at_machine(origin)} "
                                       "so its path is centred in the cube")
    return m.with_origin(np.asarray(origin, float)), ""


@contextmanager
def _timed(res: JobResult, name: str):
    """A stage's wall time and this process's peak memory so far (``-v``), when it completes."""
    t0 = time.perf_counter()
    yield
    res.timings_s[name] = round(time.perf_counter() - t0, 4)
    res.peak_rss_mb[name] = round(peak_rss_mb(), 1)


def setpoint_path(path: Path, fmt: str = "csv", out_dir=None) -> Path:
    """Where the program's setpoint stream goes: ``PART.setpoints.<fmt>`` in ``out_dir`` (default
    beside the program)."""
    path = Path(path)
    return (Path(out_dir) if out_dir else path.parent) / (path.name + SETPOINT_SUFFIX[fmt])


def _stream_finding(plan, machine) -> Finding:
    """The exported stream checked against the machine's limits, as a drive sees it: first,
    second and third differences of the joint setpoints at the servo rate, the tool speed against
    F and the distance to the programmed path (``jerk.check_stream``). A timing that did not
    converge is an error for a stated jerk limit, a warning for the assumed one."""
    jerk = machine.jerk_limit_mm_s3
    source = (f"ASSUMED: {ASSUMED_JERK_PER_S:g} x the acceleration limit per second, "
              "joints.jerk_mm_s3 not in the machine file" if machine.jerk_assumed else "joints.jerk_mm_s3")
    source += machine.kinematics.joint_limit_note()
    text = (f"setpoints at {plan.rate_hz:g} Hz: peak joint velocity {100 * plan.peak_joint_velocity_ratio:.1f} %, "
            f"acceleration {100 * plan.peak_joint_acceleration_ratio:.1f} %, jerk "
            f"{100 * plan.peak_joint_jerk_ratio:.1f} % of the limits (jerk up to "
            f"{float(np.max(jerk)):.4g} mm/s^3, {source}); tool speed {100 * plan.peak_feed_ratio:.1f} % of F, path deviation "
            f"{100 * plan.deviation_ratio:.1f} % of the tolerance + 1 um; cycle time {plan.cycle_time_s:.2f} s, "
            f"{plan.cycle_time_s_without_jerk_limit:.2f} s without the jerk limit")
    stops = plan.corner_stops
    if stops:
        text += (f"; the stream stops at {stops} corner{'s' if stops > 1 else ''} the program blends "
                 "(the fastest route found under the jerk limit stops there)")
    if plan.ok:
        return Finding(INFO, "STREAM_WITHIN_LIMITS", None, text)
    rotary = machine.kinematics.n_coordinates > 3
    if machine.joint_jerk_assumed or rotary:
        # a limit we assumed is no ground for an error, and with rotary coordinates (the filter in
        # 5-D is new) a timing it could not bring within the limits is the tool's shortfall, not
        # the program's: the job writes TOPP-RA's stream (every stated velocity and acceleration,
        # the feed and the tolerance held), and the warning says why
        return Finding(WARNING, "JERK_LIMIT_NOT_MET", None, text + (": the timing for the assumed jerk "
                       "limit did not converge, so the stream is TOPP-RA's, for the joints' velocity and "
                       "acceleration only (state the drives' joints.jerk_mm_s3 in the machine file)"
                       if not rotary else ": the jerk-limited timing did not converge, so the "
                       "jerk limit was not applied: the stream is TOPP-RA's, for every joint's velocity and "
                       "acceleration only"))
    return Finding(ERROR, "STREAM_OVER_LIMITS", None, text + ": the jerk-limited timing did not "
                   "converge; no setpoints written")


def _jerk_limited(res: JobResult, stream: StreamRequest, max_line: int, progress=None):
    """The jerk-limited plan from TOPP-RA's (``res.plan``), or TOPP-RA's with JERK_LIMIT_NOT_APPLIED:
    an info when the checks so far judge the program NOT OK (no stream will be written, unless
    --force), a warning when the moving part of the stream is more than ``--max-stream-gb`` would
    hold (the filter and its check sample every moving sample; --check verifies such a program
    without them)."""
    from .timing import jerk
    from .output.setpoints import stream_size
    raw, machine, prog = res.plan, res.machine, res.program
    errors = sorted({f.code for f in res.findings if f.severity == ERROR})
    if errors and not stream.force:
        # the filter and its checked rounds cost about 13x TOPP-RA's time on the corpus (minutes on hours of
        # probing) for a stream that will not be written
        res.findings.append(Finding(INFO, "JERK_LIMIT_NOT_APPLIED", None,
                                    f"not jerk-limited: the verdict is already NOT OK ({', '.join(errors)}) and "
                                    "no stream is written; the cycle time is TOPP-RA's, for the joints' "
                                    "velocity and acceleration only"))
        return raw
    t0, t1 = jerk.run_times(raw)
    moving_s = float(np.sum(t1 - t0))
    # the filter widens each stop-to-stop run by its window (2 A / j), sampled too: a tiny jerk
    # limit (jerk_mm_s3 = 1e-9: 2e13 s a run) makes that, not the motion, the work
    widths_s = len(t0) * jerk.width_bound_s(machine)
    n, size = stream_size(stream.fmt, machine, machine.servo_rate_hz, moving_s + widths_s, max_line)
    over_gb = size > stream.max_stream_gb * 1e9
    if over_gb or n > stream.max_filter_samples:
        what = (f"the program moves for {moving_s:.4g} s and the jerk filter widens its {len(t0):,} "
                f"stop-to-stop runs by up to {widths_s:.4g} s (2 x the acceleration over the jerk limit each): "
                f"{n:.4g} samples at {machine.servo_rate_hz:g} Hz, "
                + (f"{size / 1e9:.4g} GB of setpoints, over the {stream.max_stream_gb:g} GB limit (--max-stream-gb)"
                   if over_gb else f"over the {stream.max_filter_samples:,} samples the filter checks each round "
                   "(--max-filter-samples)"))
        if stream.write:     # the stream written would be the jerk-limited one: refused, as a long one is
            raise OrthoglideError(f"{what}: raise the limit, lower --rate, state the drives' jerk limit "
                                  "(joints.jerk_mm_s3), or retime without it (--no-jerk-limit) or verify only "
                                  "(--check)", file=str(res.program_path))
        res.findings.append(Finding(WARNING, "JERK_LIMIT_NOT_APPLIED", None,
                                    f"{what}: retimed for the joints' velocity and acceleration only"))
        return raw
    return jerk.plan(prog.motions, machine, program=prog, reach=res.reach, toolpath=raw.toolpath,
                     unlimited=raw, progress=progress, corner_stops=stream.corner_stops)


def _earlier_file(p: Path) -> bool:
    """Whether ``p`` holds an earlier run's output: a regular file, or a link to one (a device,
    a FIFO or a dangling link holds nothing to be taken for this run's)."""
    try:
        return stat.S_ISREG(os.stat(p).st_mode)
    except (OSError, ValueError):
        return False


def _removable(p: Path) -> bool:
    folder = p.parent
    try:
        return (not os.statvfs(folder).f_flag & os.ST_RDONLY) and os.access(folder, os.W_OK | os.X_OK)
    except OSError:
        return False


def withdraw_earlier_outputs(res: JobResult, path: Path, stream: StreamRequest, outs: OutputSet,
                             stl=None) -> None:
    """No file of a name this run would write may stay beside its verdict from an earlier run:
    the program's setpoint files of every format that this run does not write (``--check``, a
    verdict NOT OK, a program not retimed, another ``--format``) and the ``--stl`` file when
    nothing was simulated are removed with this run's commit (a machinist streams files by name,
    and no flag inside a file stops a ``halstreamer`` reading it); ``EARLIER_OUTPUT`` says which
    and why, a warning where the folder does not let them be removed."""
    written = res.outputs.get("setpoints")
    if not stream.write:
        why = "--check writes no setpoints"
    elif any(f.severity == ERROR for f in res.findings):
        why = "no setpoints for a verdict NOT OK"
    else:
        why = "this run writes no setpoints"
    found = []
    for fmt in SETPOINT_SUFFIX:
        sp = setpoint_path(path, fmt, stream.out_dir)
        if str(sp) != written and _earlier_file(sp) and not outs.is_input(sp):
            found.append((sp, f"this run writes {stream.fmt.upper()}" if written else why))
    if stl and "stl" not in res.outputs and _earlier_file(Path(stl)) and not outs.is_input(stl):
        found.append((Path(stl), "nothing was simulated"))
    removed = [(p, w) for p, w in found if _removable(p)]
    kept = [(p, w) for p, w in found if not _removable(p)]
    for p, _ in removed:
        outs.remove(p)
    named = lambda rows: ", ".join(f"{p} ({w})" for p, w in rows)  # noqa: E731
    if removed:
        res.findings.append(Finding(INFO, "EARLIER_OUTPUT", None,
                                    "removed with this run's outputs, so that none is taken for this run's: "
                                    "an earlier run's " + named(removed)))
    if kept:
        res.findings.append(Finding(WARNING, "EARLIER_OUTPUT", None,
                                    "an earlier run's " + named(kept) + " cannot be removed (its folder is "
                                    "read-only): it is not this run's output, do not use it"))


def cycle_time_lower_bound_s(motions: np.ndarray) -> float:
    """A time the program cannot beat, from the motions alone: its dwells, inverse-time moves, and
    feed moves at their programmed feed (never exceeded); rapids count as instantaneous."""
    kind = motions["kind"]
    dwell = motions["duration_s"][kind == canon.DWELL]
    cut = motions[np.isin(kind, canon.FED_KINDS)]
    chord = np.linalg.norm(cut["end"] - cut["start"], axis=1)
    # an arc's length is at least its chord and its extra full turns
    arc = cut["kind"] == canon.ARC
    radius = np.where(arc, np.linalg.norm(np.nan_to_num(cut["start"] - cut["center"]), axis=1), 0.0)
    extra_turns = np.where(arc, np.maximum(np.abs(cut["turns"]) - 1, 0), 0)
    length = np.maximum(chord, 2 * np.pi * radius * extra_turns)
    timed = np.where(np.isfinite(cut["duration_s"]), cut["duration_s"],
                     np.where(cut["feed_mm_s"] > 0, length / cut["feed_mm_s"], 0.0))
    return float(np.nansum(dwell) + np.nansum(timed))


def check_stream_size(path: Path, stream: StreamRequest, machine: Machine, cycle_time_s: float,
                      max_line: int, bound: str):
    """Refuse a setpoint stream larger than ``stream.max_stream_gb`` before writing any of it (a
    27,000-hour dwell would otherwise fill the disk). ``bound``: how the cycle time was found."""
    from .output.setpoints import stream_size
    n, size = stream_size(stream.fmt, machine, machine.servo_rate_hz, cycle_time_s, max_line)
    if size > stream.max_stream_gb * 1e9:
        raise OrthoglideError(
            f"the setpoint stream would be {size / 1e9:.4g} GB ({n:.4g} samples at "
            f"{machine.servo_rate_hz:g} Hz for a cycle time of {bound}{cycle_time_s:.4g} s = "
            f"{cycle_time_s / 3600:.4g} h, "
            f"{stream.fmt.upper()}), over the {stream.max_stream_gb:g} GB limit: raise it with "
            f"--max-stream-gb, lower --rate, or verify only with --check", file=str(path))


def check_arc_turns(path: Path, max_arc_turns: int, motions: np.ndarray, files=()):
    """Refuse, before any work, a program whose arcs make more than ``max_arc_turns`` full
    turns beyond their first (G2/G3 P): every later stage works per turn (planner gridpoints every
    0.1 rad, simulation sweeps every 0.005 mm of sagitta), while everything else in a program is
    bounded per line by the cube. The message gives the estimated work."""
    arc_rows = motions[motions["kind"] == canon.ARC]
    extra = np.maximum(np.abs(arc_rows["turns"].astype(np.int64)) - 1, 0)
    total = int(extra.sum())
    rotary = rotary_extra_turns(motions)
    if total + int(rotary.sum()) <= max_arc_turns:
        return
    if rotary.any():
        _refuse_rotary_turns(path, max_arc_turns, motions, rotary, total, files)
    from .timing import plan as planning
    from .sim.segments import ARC_TOLERANCE_MM
    big = int(np.argmax(extra))
    geo = arcs.geometry(arc_rows)
    gridpoints = float(np.sum(np.ceil(geo.turn_angle / planning.ARC_STEP_RAD)))
    sweeps = float(np.sum(arcs.arc_chord_counts(geo, ARC_TOLERANCE_MM)))
    f = int(arc_rows["file"][big])
    raise OrthoglideError(
        f"the arcs make {total:,} full turns beyond their first (this one {int(extra[big]):,}), over "
        f"the limit of {max_arc_turns:,} (--max-arc-turns): about {gridpoints:.3g} planner "
        f"gridpoints ({gridpoints * PLAN_BYTES_PER_GRIDPOINT / 1e9:.2g} GB) and {sweeps:.3g} "
        f"simulation sweeps; nothing was checked or planned",
        file=files[f] if 0 <= f < len(files) else str(path), line=int(arc_rows["line"][big]))


def rotary_extra_turns(motions: np.ndarray) -> np.ndarray:
    """Per record, the full turns of the rotary axes beyond the first along a motion (the angle
    changes of A, B and C summed, over 360 deg, rounded up, less one; 0 off a motion): like an
    arc's P turns, what the cube does not bound, and what the reach check, the planner and the
    table simulation (a pose every ~0.6 deg) work per degree of."""
    move = np.isin(motions["kind"], canon.MOTION_KINDS)
    sweep = np.sum(np.abs(motions["end_abc"] - motions["start_abc"]), axis=1)
    turns = np.ceil(np.nan_to_num(sweep, posinf=1e18) / 360.0 - 1e-9) - 1
    return np.where(move, np.clip(turns, 0, 1e15), 0).astype(np.int64)


def _refuse_rotary_turns(path: Path, max_arc_turns: int, motions, rotary, arc_turns: int, files=()):
    big = int(np.argmax(rotary))
    d = np.abs(motions["end_abc"][big] - motions["start_abc"][big])
    axes = ", ".join(f"{n} {v:,.0f} deg" for n, v in zip("ABC", d) if v > 0)
    degrees = float(np.sum(np.abs(motions["end_abc"] - motions["start_abc"])[np.isin(motions["kind"], canon.MOTION_KINDS)]))
    f = int(motions["file"][big])
    raise OrthoglideError(
        f"the rotary axes make {int(rotary.sum()):,} full turns beyond their first (this move "
        f"{int(rotary[big]):,}: {axes})" + (f" and the arcs {arc_turns:,}" if arc_turns else "")
        + f", over the limit of {max_arc_turns:,} (--max-arc-turns): {degrees:.3g} deg turned in all, "
        f"which the reach check, the planner and the simulation (a pose every ~0.6 deg) work through "
        f"degree by degree; nothing was checked or planned",
        file=files[f] if 0 <= f < len(files) else str(path), line=int(motions["line"][big]))


def _interpreter_options(path, opts: JobOptions, tools=None) -> dict:
    """The job's tool table, search path and bounds, and the machine's rotary axes (the
    coordinates its kinematics controls after x, y, z), as the interpreter takes them."""
    if tools is None:
        tools = known_tools(opts.machine, Path(path), opts.tools, opts.tool_table, opts.max_lines)[0]
    return dict(tool_table=interpreter_tool_table(tools, opts.tool_table),
                controller_table=bool(opts.tool_table), search_path=opts.search_path,
                warn_codes=opts.warn_codes, max_loop_iterations=opts.max_loop_iterations,
                max_lines=opts.max_lines,
                rotary_axes="".join(opts.machine.kinematics.coordinate_names[3:]))


def interpret(path, opts: JobOptions, tools=None) -> canon.Program:
    """The program as canonical motions (all of them, in memory), as the job reads it."""
    return interpret_file(path, _interpreter_options(path, opts, tools), _bind(opts.progress, "parse"))


def interpret_file(path, interpreter_options: dict, progress=None) -> canon.Program:
    """``gcode.interpret`` with a G-code error explained by what the file is (``filekind``)."""
    try:
        return gcode.interpret(path, **interpreter_options, progress=progress)
    except GCodeError as e:
        raise filekind.explain(e, path) from None


def canon_text_blocks(path, opts: JobOptions):
    """What ``--canon`` prints, block by block as the interpreter streams, so memory does not grow
    with the program: the motions in rs274's shape and frame, then the interpreter's warnings as
    ``#`` lines. A G-code error is raised where the interpreter meets it (rs274 too prints the
    motions before the error)."""
    from .gcode.canon_text import format_canon_stream
    interp = gcode.Interpreter(path, **_interpreter_options(path, opts))
    try:
        yield from format_canon_stream(interp.chunks())
    except GCodeError as e:
        raise filekind.explain(e, path) from None
    for w in interp.warnings:
        name = interp.files[w.file] if w.file < len(interp.files) else str(path)
        yield f"# {name}:{w.line}: warning: {w.text}"


def run_job(program_path, opts: JobOptions, outputs: OutputSet | None = None) -> JobResult:
    """Parse, check, plan and simulate one program, then export its setpoints if its verdict is OK
    (or ``opts.force``), then its reports: ``res.report`` (the JSON document), ``res.summary``
    (the text the command prints) and the files ``opts.json_path`` / ``opts.html_path`` /
    ``opts.stl``. Raises ``errors.OrthoglideError`` only for input that cannot be read or an
    output that cannot be written (exit 2); everything about the program itself is a finding.

    The output files are written into ``outputs`` under temporary names; without ``outputs`` they
    are committed when the job has succeeded, else the caller commits them with its own or aborts."""
    own = outputs is None
    outs = OutputSet(program_path) if own else outputs
    try:
        res = _run_stages(program_path, opts, outs)
        if own:
            outs.commit()
        return res
    except BaseException as e:
        cleaning_up(e)
        if own:
            outs.abort()
        raise


def _run_stages(program_path, opts: JobOptions, outs: OutputSet) -> JobResult:
    """The stages in order; each adds its results and findings to ``res``."""
    opts.machine.check_runs_programs()
    path = Path(program_path)
    res = JobResult(program_path=str(path), machine=opts.machine, jerk_limit_requested=opts.jerk_limit)
    forked_peak_mb(reset=True)
    stream = StreamRequest(fmt=opts.fmt, out_dir=opts.out_dir, write=opts.write_setpoints, force=opts.force,
                           max_stream_gb=opts.max_stream_gb, max_filter_samples=opts.max_filter_samples,
                           corner_stops=opts.corner_stops)
    for p, role, why in input_files(path, opts):      # no output may overwrite an input
        outs.protect(p, role, why)
    with _timed(res, "parse"):
        tools, sources = known_tools(opts.machine, path, opts.tools, opts.tool_table, opts.max_lines)
        facts = parse_program(res, path, _interpreter_options(path, opts, tools), _bind(opts.progress, "parse"))
    for f in res.program.files[1:]:
        outs.protect(f, "the subroutine file")
    assumed_tools = assume_tools(res, tools, sources, undescribed_tools(opts.tool_table))
    place(res, opts.origin, opts.rate_hz, facts)
    check_bounds(res, path, facts, stream, opts.max_arc_turns)
    with _timed(res, "checks"):
        choose_stock(res, path, opts.stock, facts)
        check_reach_and_fit(res, opts.origin, opts.progress)
    retime(res, path, facts, stream, opts.jerk_limit, outs, opts.progress)
    if opts.simulate:
        simulate_removal(res, facts, assumed_tools, outs, tool_tolerance_mm=opts.tool_tolerance_mm,
                         design_stl=opts.design_stl, stl=opts.stl, progress=opts.progress)
        if opts.html_path:
            from .report import job_report
            job_report.start_html(res)      # beside the body check and the export
    else:
        res.findings.append(NOT_SIMULATED)
    check_body(res, opts.progress)
    export_setpoints(res, path, stream, outs, opts.progress)
    if forked_peak_mb():
        # the planning's (and the export's) forked workers: the largest one's peak, the pages it
        # shares with this process included
        res.peak_rss_mb["forked_workers"] = round(forked_peak_mb(), 1)
    withdraw_earlier_outputs(res, path, stream, outs, opts.stl)
    res.findings.sort(key=lambda f: ({ERROR: 0, WARNING: 1, INFO: 2}[f.severity],
                                     f.line if f.line is not None else -1))
    write_reports(res, outs, json_path=opts.json_path, html_path=opts.html_path, progress=opts.progress)
    return res


NOT_SIMULATED = Finding(INFO, "NOT_SIMULATED", None,
                        "not simulated (--no-sim): collisions with the stock were not checked (rapids into it, "
                        "shank and holder, cuts with the spindle stopped, plunges, probe contacts, the machine's "
                        "body against it); the "
                        "workspace, stroke, psi and stock-fit checks ran")


def input_files(path, opts: JobOptions) -> list[tuple[str, str, str]]:
    """The files a job on ``path`` reads, known before it runs, as (path, role, why): the program,
    the machine file, the tool table, a stock or design file, and the CAMotics project beside the
    program (also when it does not exist yet: the program's next run would read an output written
    there as its tools and stock). The subroutine files it calls are known once it is parsed."""
    from .output.atomic import INPUT
    path = Path(path)
    out = [(str(path), "the program", INPUT)]
    src = opts.machine.source
    if src and os.path.isfile(src):
        out.append((src, "the --machine file", INPUT))
    for given, role in ((opts.tool_table, "the --tool-table file"), (opts.stock, "the --stock file"),
                        (opts.design_stl, "the --design model")):
        if given and os.path.exists(given):
            out.append((str(given), role, INPUT))
    side = path.with_name(path.stem + ".camotics.json")
    out.append((str(side), "the program's CAMotics project", INPUT) if os.path.exists(side) else
               (str(side), f"where {path.name}'s CAMotics project goes",
                f"which every run of {path.name} would read as its tools and stock"))
    return out


# ------------------------------------------------------------------------------------- stages
@dataclass(frozen=True)
class StreamRequest:
    """The setpoint stream asked for: its format and folder, whether to write it at all
    (``--check`` does not), whether to write it for a NOT OK verdict (``--force``), and the
    largest file allowed (GB)."""
    fmt: str = "csv"
    out_dir: str | None = None
    write: bool = True
    force: bool = False
    max_stream_gb: float = MAX_STREAM_GB
    max_filter_samples: int = MAX_FILTER_SAMPLES
    corner_stops: bool = True      # False with --no-corner-stops: the jerk-limited stream adds no stop at a corner


@dataclass(frozen=True)
class MotionFacts:
    """What the stages ask of the motions as a whole (masks, not filtered copies: the records
    are 185 B each, a million of them 185 MB)."""
    is_move: np.ndarray          # (N,) bool: a motion record (not a dwell or an event)
    cutting: np.ndarray          # (N,) bool: a feed move or an arc
    moving: bool                 # some motion has non-zero length (or turns the table)
    max_line: int                # the highest source line (sizes the stream's line column)

    @classmethod
    def of(cls, motions: np.ndarray) -> "MotionFacts":
        kind = motions["kind"]
        is_move = np.isin(kind, canon.MOTION_KINDS)
        moving = bool(np.any(((np.linalg.norm(motions["end"] - motions["start"], axis=1) > 1e-9)
                              | (np.linalg.norm(motions["end_abc"] - motions["start_abc"], axis=1) > 1e-9)
                              | (kind == canon.ARC)) & is_move))
        return cls(is_move, np.isin(kind, (canon.FEED, canon.ARC)), moving,
                   int(motions["line"].max()) if len(motions) else 0)


def parse_program(res: JobResult, path: Path, interpreter_options: dict, progress=None) -> "MotionFacts":
    """The program as canonical motions (``res.program``), the interpreter's warnings, what a
    probing program rests on, and NO_MOTION for a program that does not move. Returns the
    motions' ``MotionFacts``, which the later stages take."""
    prog = interpret_file(path, interpreter_options, progress)
    res.program = prog
    for w in prog.warnings:
        res.findings.append(Finding(WARNING, w.code, w.line, w.text, _file(prog, w.file)))
    _check_rotary_axes(prog.motions, res.machine, prog)
    res.findings += _probe_findings(prog)
    facts = MotionFacts.of(prog.motions)
    if not facts.moving:
        res.findings.append(Finding(WARNING, "NO_MOTION", None, "the program makes no motion of non-zero length"))
    return facts


def assume_tools(res: JobResult, tools: dict, sources: dict, undescribed: dict) -> list:
    """The tools every cutting move needs, described or assumed (``res.tools``, ``res.tool_sources``),
    before anything (stock, simulation) is sized by them. Returns the TOOL_ASSUMED findings, said
    where the simulation rests on them (the summary and the JSON name every tool's source in any
    case)."""
    assumed: list = []
    res.tools = with_assumed_tools(tools, res.program.motions, assumed, sources, undescribed)
    res.tool_sources = sources
    return assumed


def place(res: JobResult, origin, rate_hz: float | None, facts: MotionFacts) -> None:
    """The machine for this program (``res.machine``): program zero where it was asked for,
    the tools' gauge length where the kinematics takes it, the servo rate."""
    machine, note = place_program(res.machine, origin, res.program.motions)
    if machine.kinematics.takes_tool_offset:
        machine = _tool_length_for_program(res, machine, res.program.motions, facts.is_move)
    if rate_hz is not None:
        machine = replace(machine, servo_rate_hz=float(rate_hz)).validated()
    res.machine, res.origin_note = machine, note


def check_bounds(res: JobResult, path: Path, facts: MotionFacts, stream: StreamRequest, max_arc_turns: int) -> None:
    """Refuse, before any work, a program whose arcs or setpoint stream would be unbounded work."""
    motions = res.program.motions
    check_arc_turns(path, max_arc_turns, motions, res.program.files)
    if stream.write and facts.moving:     # the stream is at least this long
        check_stream_size(path, stream, res.machine, cycle_time_lower_bound_s(motions), facts.max_line, "at least ")


def choose_stock(res: JobResult, path: Path, stock_option: str | None, facts: MotionFacts) -> None:
    """The stock (``res.stock``): the option, the CAMotics project beside the program, the
    machine file's, or one inferred from the cutting moves."""
    from .sim import stock as stocksim
    motions, tools, sources, machine = res.program.motions, res.tools, res.tool_sources, res.machine
    side = sidecar(path)
    described = {n: t for n, t in tools.items() if sources.get(n) is None or sources[n].source != "assumed"}
    if stock_option is not None:
        auto = str(stock_option).strip().lower() == "auto"
        stock_obj = stocksim.parse_stock_option(stock_option, motions, described if auto else tools)
    elif side is not None:
        stock_obj = stocksim.stock_from_camotics(side, motions, tools)
    elif machine.stock_box_mm is not None:
        stock_obj = stocksim.Stock.from_box(machine.stock_box_mm, source="machine file")
    elif facts.cutting.any():
        stock_obj = stocksim.parse_stock_option("auto", motions, described)
    else:
        stock_obj = None
        res.findings.append(Finding(INFO, "NO_STOCK", None,
                                    "no cutting moves to infer a stock from: nothing to simulate"))
    res.stock = stock_obj


def _place_best(res: JobResult):
    """``--origin best``: program zero at ``checks.placement.best_placement``'s winner (on a
    rotary-table machine the part's place on the table, ``best_part_offset``), the figures of
    the placements compared in ``res.placement``; returns the reach check there, or the one as
    given where nothing fits (which then stays, and the usual advice follows)."""
    from .checks import placement, reach
    motions, files, machine = res.program.motions, res.program.files, res.machine
    first = reach.check(motions, machine, files=files)
    if machine.kinematics.places_part:
        trials = placement.best_part_offset(motions, first, machine, res.stock, program=res.program, files=files)
        none_fits = ("no place of the part on the table keeps the path in reach, the stock in the cube at "
                     "every orientation and the machine's body clear; the machine file's "
                     "table.part_offset_mm stays")
    else:
        auto = machine.with_origin(place_program(machine, "auto", motions)[0].program_origin)
        trials = placement.best_placement(motions, first, machine, res.stock, auto, program=res.program,
                                          files=files, tools=res.tools)
        none_fits = ("no placement of program zero keeps the path in reach, the stock and the fixture in "
                     "the cube and the machine's body clear of them; program zero stays at the cube centre")
    if not trials or "best" not in trials:
        res.findings.append(Finding(INFO, "PLACEMENT_ADVICE", None, "--origin best: " + none_fits))
        return first
    res.machine = trials["best"].machine
    res.placement = {n: t.to_json() for n, t in trials.items()}
    res.origin_note = placement.describe(trials)
    return trials["best"].reach


def check_reach_and_fit(res: JobResult, origin=None, progress=None) -> None:
    """The workspace, stroke and psi check of the path (``res.reach``) and the stock's and
    fixture's fit in the cube; where they fail at a program zero nobody stated, the placement
    where the program fits (ORIGIN_ASSUMED), else advice on where it would. ``origin`` "best":
    program zero where the path is best conditioned (``checks.placement``). ``progress``: the
    reach check's bar ("checks": 3 s on a million lines)."""
    from .checks import reach
    from .sim import simulation
    motions, files, machine, stock_obj = res.program.motions, res.program.files, res.machine, res.stock
    checked = None
    if origin == "best":
        # the reach check where program zero went (on a table machine: the part on the table)
        checked = _place_best(res)
        machine = res.machine
    # the stock and the machine file's fixture in the cube (where the kinematics places the part,
    # at every orientation the motions visit)
    fit = simulation.check_fit(stock_obj, machine, motions, files)
    res.reach = checked if checked is not None else reach.check(motions, machine, files=files,
                                                                progress=_bind(progress, "checks"))
    if machine.kinematics.places_part:
        # no placement search: the kinematics places the part (its fit, its own rule on an
        # assumed part offset)
        res.findings += fit + _on_part_offset(res.reach.findings, machine)
        return
    if not (fit or not res.reach.inside):
        return
    # does the program fit elsewhere? re-fixture, or re-program
    auto = machine.with_origin(place_program(machine, "auto", motions)[0].program_origin)
    placed = reach.find_placement(motions, res.reach, machine, stock_obj, auto, files=files)
    if placed.machine is None and stock_obj is not None and stock_obj.assumed:
        # a guessed stock's overhang is only a warning: it must not keep the path from a
        # placement where the path fits
        placed = reach.find_placement(motions, res.reach, machine, None, auto, files=files)
    at_centre = fit + res.reach.findings
    if placed.machine is not None and machine.origin_mm is None and has_errors(at_centre):
        # nobody stated program zero (no --origin, no program.origin_mm): the cube centre
        # was only our default, and an error there would rest on it; the program goes where
        # it fits, and the warning says so
        res.findings.append(_origin_assumed(at_centre, placed, stock_obj))
        res.machine, res.reach = placed.machine, placed.reach
        if stock_obj is not None and not placed.with_stock:
            # placed for the path alone: the guessed stock's overhang there (a warning)
            res.findings += simulation.check_fit(stock_obj, res.machine)
        res.origin_note = (f"program zero placed at {frames.at_machine(res.machine.program_origin)}, "
                           "where the program fits (ORIGIN_ASSUMED)")
    else:
        res.findings += at_centre
        res.findings.append(reach.advise_placement(placed))


def retime(res: JobResult, path: Path, facts: MotionFacts, stream: StreamRequest, jerk_limit: bool,
           outs: OutputSet, progress=None) -> None:
    """TOPP-RA through the kinematics, then (``jerk_limit``) the jerk-limited stream checked
    against every limit (``res.plan``, a ``timing.base.Plan``); NOT_PLANNED when the path leaves
    the machine's reach, NOT_RETIMED when it cannot be timed."""
    from .timing import plan as planning
    machine, prog = res.machine, res.program
    if not res.reach.inside:
        res.findings.append(Finding(INFO, "NOT_PLANNED", None,
                                    "not retimed and no setpoints written: the path leaves the machine's reach"))
        return
    if not facts.moving or res.table_not_plannable:
        return
    topp_ra = None
    with _timed(res, "plan"):
        try:
            res.plan = topp_ra = planning.plan(prog.motions, machine, program=prog, reach=res.reach,
                                               progress=_bind(progress, "plan"))
            # TOPP-RA's cycle time bounds the jerk-limited one from below: a stream too large is
            # refused before the filter samples it
            if stream.write and jerk_limit:
                check_stream_size(path, stream, machine, res.plan.cycle_time_s, facts.max_line, "at least the retimed ")
            if jerk_limit:
                res.plan = _jerk_limited(res, stream, facts.max_line, progress)
        except (PlanningError, UnreachableError) as e:
            # the program is readable but cannot be timed: a finding (exit 1), not bad input
            res.findings.append(Finding(ERROR, "NOT_RETIMED", e.line, e.message + "; no setpoints written",
                                        e.file))
    if stream.write and res.plan is not None:
        check_stream_size(path, stream, machine, res.plan.cycle_time_s, facts.max_line, "")
    if res.plan is not None and res.plan.jerk_limited:
        res.findings.append(_stream_finding(res.plan, machine))
        if res.findings[-1].code == "JERK_LIMIT_NOT_MET":
            res.plan = topp_ra


def simulate_removal(res: JobResult, facts: MotionFacts, assumed_tools: list, outs: OutputSet, *,
                     tool_tolerance_mm: float | None = None, design_stl=None, stl=None, progress=None) -> None:
    """The stock removal with exact booleans (``res.sim``) and its findings (crashes, holder,
    spindle, plunges), the comparison with a design model, the machined part as STL. Skipped
    with ``--no-sim`` (the caller does not call it) or without stock or motion."""
    from .sim import design, removal, simulation
    if res.stock is None or not facts.is_move.any():
        return
    motions, prog = res.program.motions, res.program
    with _timed(res, "simulate"):
        res.findings += assumed_tools
        res.sim = simulation.simulate(from_first_position(motions), res.tools, res.stock, res.machine,
                                      files=prog.files, tool_tolerance_mm=tool_tolerance_mm,
                                      tool_sources=res.tool_sources, progress=_bind(progress, "simulate"))
        res.findings += res.sim.findings
        if design_stl:
            res.findings += _on_assumptions(design.compare_design(res.sim, design_stl).findings,
                                            res.stock, res.tool_sources, motions)
        if stl:
            with outs.writing(stl, "STL") as tmp:
                removal.write_stl(res.sim, tmp, staged=True)
            res.outputs["stl"] = str(stl)


def check_body(res: JobResult, progress=None) -> None:
    """The machine's legs, carriages, platform and spindle housing along the stream against the
    stock, the fixture, the table and each other (``res.body``, BODY_COLLISION findings), with a
    bar "body" (``progress``)."""
    from .checks import body
    if res.plan is None:
        return
    with _timed(res, "body"):
        res.body = body.check(res.plan, res.machine, res.stock, res.tools, res.sim,
                              origin_assumed=any(f.code == "ORIGIN_ASSUMED" for f in res.findings),
                              progress=_bind(progress, "body"))
        res.findings += res.body.findings


def export_setpoints(res: JobResult, path: Path, stream: StreamRequest, outs: OutputSet, progress=None) -> None:
    """Every check and the simulation have spoken: only now is the stream exported, and only
    for a program judged OK unless the user forces it (then the file says so)."""
    from .output import setpoints
    if not (stream.write and res.plan is not None):
        return
    sp = setpoint_path(path, stream.fmt, stream.out_dir)
    error_codes = sorted({f.code for f in res.findings if f.severity == ERROR})
    if error_codes and not stream.force:
        res.findings.append(Finding(INFO, "SETPOINTS_WITHHELD", None,
                                    "no setpoints written: the verdict is NOT OK ("
                                    + ", ".join(error_codes) + "); --force writes them anyway"))
        return
    with _timed(res, "export"):
        with outs.writing(sp, "setpoints") as tmp:
            setpoints.write(res.plan, tmp, fmt=stream.fmt, rate_hz=res.machine.servo_rate_hz,
                            program_name=path.name, progress=_bind(progress, "export"),
                            error_codes=error_codes, staged=True,
                            origin_assumed=any(f.code == "ORIGIN_ASSUMED" for f in res.findings),
                            simulated=not any(f.code == "NOT_SIMULATED" for f in res.findings))
        res.outputs["setpoints"] = str(sp)
    if error_codes:
        res.findings.append(Finding(WARNING, "SETPOINTS_FORCED", None,
                                    "setpoints written with --force although the verdict is NOT OK ("
                                    + ", ".join(error_codes) + "); the file's header says so"))


def write_reports(res: JobResult, outs: OutputSet, *, json_path=None, html_path=None, progress=None) -> None:
    """The one verdict in every form: the JSON document (``res.report``), the summary the command
    prints (``res.summary``), and the JSON and HTML files when asked for. A stage "report" (its
    bar, over the HTML page's sections; its time and peak memory in the JSON and the summary,
    which are made after the page, whose own table of timings ends before it)."""
    from .report import job_report as rep, view3d
    for key, out in (("report", html_path), ("json", json_path)):
        if out:
            res.outputs[key] = str(out)
    t0 = time.perf_counter()
    bar = _bind(progress, "report") or (lambda done, total: None)
    steps = 1 + (rep.html_steps(res) if html_path else 0)      # the JSON document, then the page's
    bar(0, steps)
    res.report = rep.build_json(res, accounting=bool(json_path or html_path))
    bar(1, steps)
    if html_path:
        with outs.writing(html_path, "HTML report") as tmp:
            rep.write_html(res, res.report, tmp, staged=True, progress=lambda done, _: bar(1 + done, steps))
    res.timings_s["report"] = res.report["timings_s"]["report"] = round(time.perf_counter() - t0, 4)
    res.peak_rss_mb["report"] = res.report["peak_rss_mb"]["report"] = round(peak_rss_mb(), 1)
    worker_mb = view3d.simplify_peak_mb(res.sim)
    if worker_mb:       # the part's simplifications for the page, in a worker (``start_html``)
        res.peak_rss_mb["report_worker"] = res.report["peak_rss_mb"]["report_worker"] = round(worker_mb, 1)
    if json_path:
        with outs.writing(json_path, "JSON report") as tmp:
            rep.write_json(res.report, tmp, staged=True)
    res.summary = rep.summary_text(res, res.report)


def _check_rotary_axes(motions, machine: Machine, prog):
    """Input error (exit 2) for records that turn a rotary axis the machine does not have (the
    interpreter refuses A/B/C words a machine lacks; records from elsewhere are checked here, so
    no stage silently drops an angle)."""
    from .path.toolpath import angle_columns
    other = [i for i in range(3) if i not in angle_columns(machine)]
    if not other or not len(motions):
        return
    bad = np.any(motions["start_abc"][:, other] != 0, axis=1) | np.any(motions["end_abc"][:, other] != 0, axis=1)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        axes = [("ABC"[i]) for i in other if motions["start_abc"][k, i] != 0 or motions["end_abc"][k, i] != 0]
        raise OrthoglideError(f"the program moves the {'/'.join(axes)} axis, which {machine.name} does not have",
                              file=_file(prog, int(motions["file"][k])), line=int(motions["line"][k]))


def _tool_length_for_program(res: JobResult, machine: Machine, motions, is_move) -> Machine:
    """A machine whose kinematics takes the tool offset (a table machine), for this program: its
    controlled point at the tools' gauge length along the tool axis from the tool point
    (``Machine.for_tool_length``). The kinematics takes one tool offset per program; tools of
    different gauge lengths get TABLE_NOT_PLANNED (``res.table_not_plannable``)."""
    tools = sorted({int(t) for t in motions["tool"][is_move]})
    gauges = sorted({machine.gauge_length(t) for t in tools}) or [0.0]
    if len(gauges) > 1:
        res.findings.append(Finding(WARNING, "TABLE_NOT_PLANNED", None,
                                    f"not retimed and no setpoints written: the tools "
                                    f"{', '.join(f'T{t}' for t in tools)} have different gauge lengths "
                                    f"({', '.join(f'{g:g}' for g in gauges)} mm), and on a machine with a "
                                    "rotary table the retiming takes one per program so far"))
        res.table_not_plannable = True
    return machine.for_tool_length(gauges[0])


def _on_part_offset(findings, machine: Machine) -> list:
    """Reach findings where the kinematics places the part: an error rests on where the part
    sits (on the table), so with ``table.part_offset_mm`` not in the machine file (assumed 0, 0, 0)
    it is a warning that says so."""
    if not machine.kinematics.part_offset_assumed:
        return findings
    return [replace(f, severity=WARNING, message=f"{f.message}; a warning, not an error: it rests on "
                    "program zero at the table's rotation point (table.part_offset_mm not in the machine "
                    "file, ASSUMED 0, 0, 0)") if f.severity == ERROR else f for f in findings]


def _probe_findings(prog) -> list:
    """A program that probes: what its later moves rest on (a warning: rs274's simulated probe
    result), and why its setpoint stream is not safe to run (an error: a fact of the program and
    of a position stream, which has no probe input; docs/retiming.md "Probing")."""
    m = prog.motions
    rows = np.flatnonzero(m["kind"] == canon.PROBE)
    if not len(rows):
        return []
    lines = sorted({int(v) for v in m["line"][rows]})
    codes = sorted({f"G38.{int(v)}" for v in m["turns"][rows]})
    shown = ", ".join(map(str, lines[:10])) + (f" and {len(lines) - 10} more" if len(lines) > 10 else "")
    first = int(rows[0])
    line, file = int(m["line"][first]), _file(prog, int(m["file"][first]))
    travel = float(np.linalg.norm(m["end"][first] - m["start"][first]))
    return [Finding(WARNING, "PROBE_RESULT_ASSUMED", line,
                    f"the program probes {len(rows)} time(s) ({'/'.join(codes)}, line(s) {shown}): "
                    "what it reads back (#5061-#5070) is rs274's simulated result, the probe tripping at "
                    "its target and the tool resting 0.254 mm back, not a measurement, so every move "
                    "computed from it is checked as LinuxCNC's interpreter computes it without a probe, "
                    "and the simulation ends each probe move where the tool meets the stock", file),
            Finding(ERROR, "PROBE_NOT_STREAMABLE", line,
                    "a setpoint stream has no probe input, so it cannot stop a probe move at the contact: "
                    f"streamed, the probe move here would drive the tool the whole {travel:.3f} mm to its "
                    "programmed target, and the moves after it would follow the simulated probe result "
                    "instead of the measured one; run the program on a controller with the probe (the "
                    "other findings of this check still hold for it), or write the stream anyway with --force", file)]


def _origin_assumed(at_centre: list, placed, stock_obj) -> Finding:
    """``ORIGIN_ASSUMED``: the program did not fit with program zero at the cube centre, which
    nobody stated, and was placed where it fits."""
    what = "the path and the stock fit" if placed.with_stock else \
        "the path fits" + (" (the guessed stock does not)" if stock_obj is not None else "")
    first = next((f for f in at_centre if f.severity == ERROR), at_centre[0])
    o = placed.machine.program_origin
    how = "centred in the cube (as --origin auto)" if placed.how == "auto" else \
        "in the middle of the placements that fit"
    return Finding(WARNING, "ORIGIN_ASSUMED", first.line,
                   "program zero is not stated (no --origin, no program.origin_mm in the machine file); at "
                   "the cube centre, the default, " + first.code + ": " + first.message + "; the program is "
                   f"placed with program zero at {frames.at_machine(o)} instead, "
                   + how + ", where " + what + ": fixture the part there, or state program zero",
                   first.file)


def _on_assumptions(findings, stock_obj, sources, motions) -> list:
    """A gouge found on a guessed stock or with a tool of assumed shape or size is a warning that
    says what it rests on (the simulated part is only as right as those)."""
    cutting = np.isin(motions["kind"], (canon.FEED, canon.ARC))
    why = [stock_obj.assumed] if stock_obj.assumed else []
    for t in sorted({int(t) for t in motions["tool"][cutting]}):
        src = sources.get(t)
        if src is not None and (src.source == "assumed" or {"shape", "diameter"} & set(src.assumed)):
            why.append(f"T{t}'s assumed " + ("description" if src.source == "assumed" else
                                             " and ".join(a for a in src.assumed if a in ("shape", "diameter"))))
    if not why:
        return findings
    return [replace(f, severity=WARNING, message=f"{f.message}; a warning, not an error: it rests on "
                                                  + "; ".join(why)) if f.severity == ERROR else f
            for f in findings]


def _file(prog, idx):
    try:
        return prog.files[idx]
    except (IndexError, TypeError):
        return None


def _bind(progress, stage):
    if progress is None:
        return None
    return lambda done, total: progress(stage, done, total)


__all__ = ["JobOptions", "JobResult", "StreamRequest", "MotionFacts", "interpret", "run_job", "place_program",
           "program_extent", "parse_program", "assume_tools", "place", "check_bounds", "choose_stock",
           "check_reach_and_fit", "retime", "simulate_removal", "export_setpoints", "write_reports"]
