"""The ``orthoglide-post`` command: wires the library together, holds no logic of its own."""
from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

import click

from .errors import OrthoglideError
from .machine import SERVO_RATE_RANGE_HZ, Machine

ASSUMPTION_NOTE = ("Joint velocity, acceleration and jerk defaults (1000 mm/s, 10000 mm/s^2, "
                   "5e5 mm/s^3 = 50 x the acceleration per second) are "
                   "ASSUMPTIONS: no published figure for the prototype's actuators was found. "
                   "Give your drives' limits in a machine file (--machine).")


class _MainGroup(click.Group):
    """``orthoglide-post PART...`` is the main form; ``orthoglide-post machine`` a subcommand.
    Anything that is not a subcommand name goes to the default command ``run``. A subcommand name
    is always the subcommand, even when a file of that name exists (``./machine`` or
    ``-- machine`` is the program): one reading of a command line, whatever the folder holds."""

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h", "--version"):
            args = ["run", *args]
        elif args and args[0] in self.commands and os.path.isfile(args[0]) \
                and (args[0] == "machine" or len(args) == 1):
            click.echo(f"note: '{args[0]}' is the subcommand; for the program of that name write "
                       f"./{args[0]}", err=True)
        return super().parse_args(ctx, args)


def load_machine(machine_opt: str | None, runs_programs: bool = True) -> Machine:
    """The machine of ``--machine``; ``runs_programs``: refused here unless the whole job can
    run on it (the machine page describes any machine; ``--canon`` only interprets)."""
    if machine_opt is None:
        return Machine.default()
    if machine_opt in Machine.PRESETS:
        return Machine.preset(machine_opt)
    m = Machine.from_toml(machine_opt)
    if runs_programs:
        m.check_runs_programs()
    return m


def _fail(e: OrthoglideError, debug: bool):
    if debug:
        raise e
    click.echo(str(e), err=True)
    sys.exit(2)


@click.group(cls=_MainGroup, context_settings={"help_option_names": ["-h", "--help"]},
             epilog="Main form: orthoglide-post [OPTIONS] PART... (see 'orthoglide-post run --help'). "
                    + ASSUMPTION_NOTE)
@click.version_option(package_name="orthoglide-post")
def main():
    """G-code post-processor and machining verifier for the Orthoglide PKM."""


@main.command("machine", epilog=ASSUMPTION_NOTE)
@click.option("--machine", "machine_opt", metavar="FILE.toml|prototype|paper|cartesian",
              help="Machine file or built-in preset (default: the prototype).")
@click.option("--design", "design_side", type=float, metavar="SIDE",
              help="Derive a new design for this cube side (mm) instead.")
@click.option("--psi", "psi", default="0.5,2", show_default=True, metavar="LO,HI",
              help="Velocity-factor bounds for --design.")
@click.option("--json", "json_out", is_flag=True, help="Print the figures as JSON.")
@click.option("--report", metavar="FILE.html",
              help="Write the machine page: workspace (octree), sections, psi/kappa maps, derived figures. "
                   "With --design, the new design beside --machine (or the prototype).")
@click.option("--resolution", type=float, default=4.0, show_default=True, metavar="MM",
              help="Octree cell size for --report.")
@click.option("--stock", "stock_box", metavar="X0,Y0,Z0,X1,Y1,Z1",
              help="A stock box (program frame, placed at the program origin): also compute the "
                   "workspace the body leaves free of it (and of the fixture and the table).")
@click.option("--fixture", "fixture_box", metavar="X0,Y0,Z0,X1,Y1,Z1",
              help="A fixture box (program frame; default: the machine file's), as --stock.")
@click.option("--origin", metavar="X,Y,Z", help="Program zero in the machine frame for --stock/--fixture "
              "(default: the machine file's, else the cube centre).")
@click.option("--debug", is_flag=True, help="Show tracebacks.")
def machine_cmd(machine_opt, design_side, psi, json_out, report, resolution, stock_box, fixture_box, origin, debug):
    """Show the derived machine: L, the cube, joint ranges, limits and psi over the cube; with
    --stock or --fixture, the workspace the machine's body leaves free of them."""
    try:
        base = load_machine(machine_opt, runs_programs=False)
        if design_side is not None:
            try:
                lo, hi = (float(v) for v in psi.split(","))
            except ValueError:
                raise OrthoglideError(f"--psi must be LO,HI, got {psi!r}") from None
            m = Machine.from_design(design_side, (lo, hi))
        else:
            m = base
        obstacles = None
        if stock_box is not None or fixture_box is not None:
            m, obstacles = _machine_obstacles(m, stock_box, fixture_box, origin)
        elif origin is not None:
            raise OrthoglideError("--origin places --stock and --fixture: give one of them")
        if (report or obstacles is not None) and not (0.05 <= resolution <= 100):
            raise OrthoglideError(f"--resolution must be in [0.05, 100] mm, got {resolution}")
        if report:
            from .output.atomic import check_writable
            check_writable(report, "machine page")      # before the analysis, as the main form does
        ow = None
        if obstacles is not None:
            from .checks import body
            ow = body.obstacle_workspace(m, obstacles, resolution_mm=resolution)
        if report:
            from .report.machine_page import write_machine_report
            try:
                write_machine_report(m, report, compare_with=base if design_side is not None else None,
                                     resolution_mm=resolution, obstacles=obstacles, obstacle_workspace=ow)
            except OSError as e:     # a full disk, a folder that cannot hold it (/proc)
                raise OrthoglideError(f"cannot write machine page: {e.strerror or e}", file=report) from None
    except OrthoglideError as e:
        _fail(e, debug)
    s = m.summary()
    if ow is not None:
        s["obstacle_workspace"] = ow.to_json()
    if json_out:
        click.echo(json.dumps(s, indent=2))
        return
    f3 = lambda v: "[" + ", ".join(f"{x:.3f}" for x in v) + "]"  # noqa: E731
    click.echo(f"{s['name']}  ({s['source']})")
    click.echo(f"  kinematics          {s['kinematics']}")
    for label, text in m.kinematics.design_rows():
        click.echo(f"  {label:<19} {text}")
    click.echo(f"  cube side           {s['cube_side_mm']:.3f} mm")
    click.echo(f"  cube (machine frame) min {f3(s['cube_min_mm'])}  max {f3(s['cube_max_mm'])} mm")
    click.echo(f"  cube centre         {f3(s['cube_centre_mm'])} mm")
    n_rho = 3       # the positioning joints (mm); a table's angle joints follow, in degrees
    click.echo(f"  joint strokes       min {f3(s['joint_min_mm'][:n_rho])}  max {f3(s['joint_max_mm'][:n_rho])} mm")
    click.echo(f"  joint velocity      {f3(s['joint_velocity_mm_s'])} mm/s"
               + ("  (assumed)" if s["limits_assumed"] else ""))
    click.echo(f"  joint acceleration  {f3(s['joint_acceleration_mm_s2'])} mm/s^2"
               + ("  (assumed)" if s["limits_assumed"] else ""))
    click.echo(f"  joint jerk          {f3(s['joint_jerk_mm_s3'])} mm/s^3"
               + ("  (assumed)" if s["jerk_limit_assumed"] else ""))
    click.echo(f"  psi over the cube   [{s['psi_over_cube'][0]:.4f}, {s['psi_over_cube'][1]:.4f}]")
    if m.kinematics.places_part:       # program zero turns with the part
        zero = m.kinematics.tool_point([0.0] * m.kinematics.n_coordinates)[0]
        click.echo(f"  program zero        {f3(zero)} mm (machine frame, every table angle 0)")
    else:
        click.echo(f"  program origin      {f3(s['origin_mm'])} mm (machine frame)")
    if ow is not None:
        w = s["obstacle_workspace"]
        click.echo("  obstacles           " + "; ".join(o["text"] for o in w["obstacles"]) + " (machine frame)")
        click.echo(f"  workspace free of the obstacles  {w['volume_mm3'] / 1e6:.3f} +- "
                   f"{w['volume_error_mm3'] / 1e6:.3f} dm^3 (octree, {w['cell_mm']:.2f} mm cells; Monte Carlo "
                   f"{w['monte_carlo_mm3'] / 1e6:.3f} +- {w['monte_carlo_error_mm3'] / 1e6:.3f}); without them "
                   f"{w['free_volume_mm3'] / 1e6:.3f} +- {w['free_volume_error_mm3'] / 1e6:.3f} dm^3")
    if report:
        click.echo(f"  machine page        {report}")


def _machine_obstacles(m, stock_box, fixture_box, origin):
    """The machine placed at --origin and its obstacles for ``machine --stock/--fixture``."""
    import numpy as np
    from .checks import body
    from .sim.stock import Stock
    if m.kinematics.places_part:
        raise OrthoglideError("on a rotary-table machine the stock and the fixture turn with the table: "
                              "no one workspace with obstacles (the body check along a program judges them)")
    if m.kinematics.body is None:
        raise OrthoglideError(f"the {m.kinematics.name} kinematics has no model of its body: "
                              "no workspace with obstacles")
    if origin is not None:
        o = _parse_origin(origin)
        if not isinstance(o, tuple):
            raise OrthoglideError(f"--origin must be X,Y,Z here, got {origin!r}")
        m = m.with_origin(o)
    boxes = {}
    for name, text in (("--stock", stock_box), ("--fixture", fixture_box)):
        if text is None:
            continue
        try:
            v = np.array([float(x) for x in text.split(",")])
        except ValueError:
            v = np.zeros(0)
        if v.shape != (6,) or not np.all(np.isfinite(v)) or np.any(v[:3] >= v[3:]):
            raise OrthoglideError(f"{name} must be X0,Y0,Z0,X1,Y1,Z1 with X0 < X1, Y0 < Y1, Z0 < Z1, got {text!r}")
        boxes[name] = v
    stock = Stock.from_box(boxes["--stock"], source="--stock") if "--stock" in boxes else None
    return m, body.obstacles_of(m, stock, boxes.get("--fixture"))


# ----------------------------------------------------------------------------------- main form
def _parse_origin(text):
    if text is None or text in ("auto", "best"):
        return text
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(abs(v) < 1e6 for v in vals):
        raise OrthoglideError(f"--origin must be X,Y,Z (mm, machine frame), 'auto' or 'best', got {text!r}")
    return vals


# a value of --json with one of these suffixes is a program that followed a bare --json
GCODE_SUFFIXES = (".nc", ".ngc", ".gcode", ".gc", ".g", ".tap", ".cnc", ".iso", ".mpf", ".eia")


def _check_range(option: str, value, lo: float, hi: float, unit: str):
    """Our own range check: click's FloatRange lets NaN through (and --rate 1e-20 overflowed)."""
    if value is not None and not (lo <= value <= hi):     # also NaN
        raise OrthoglideError(f"{option} must be in [{lo:g}, {hi:g}] {unit}, got {value:g}")


def _per_program(template: str | None, part: str, several: bool) -> str | None:
    """--json/--report/--stl FILE; with several programs FILE must hold {name} (the program's name)."""
    if template is None:
        return None
    if "{name}" in template:
        return template.replace("{name}", Path(part).name)
    if several:
        raise OrthoglideError(f"with several programs, put {{name}} in the output file name "
                              f"(e.g. '{{name}}.json'), got {template!r}")
    return template


class _Progress:
    """A progress bar per stage on a terminal; nothing when output is not a terminal or -q."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.bar = None
        self.stage = None
        self.done = 0

    def __call__(self, stage, done, total):
        if not self.enabled or not total:
            return
        if stage != self.stage:
            self.close()
            self.stage, self.done = stage, 0
            self.bar = click.progressbar(length=int(total), label=f"{stage:9s}", file=sys.stderr)
            self.bar.__enter__()
        self.bar.update(int(done) - self.done)
        self.done = int(done)

    def close(self):
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None


def _run_one(part, kw, show_progress, commit: bool = True):
    """One program: (exit code, text, report, staged outputs); text is None when it was printed
    already (``--canon`` of one program streams). Its output files are committed together once
    every stage has succeeded, and none of them if one fails or the run is interrupted. With
    ``commit`` False (a batch's worker) they stay staged and go back with the result (else None):
    the command commits them, so it knows exactly what was written when it is interrupted."""
    from .output.atomic import OutputSet
    from .job import JobOptions, run_job
    progress = _Progress(show_progress)
    outs = OutputSet(part)
    try:
        several = kw["several"]
        json_path = _per_program(kw["json_file"], part, several)
        report_path = _per_program(kw["report"], part, several)
        opts = JobOptions(**kw["job"], stl=_per_program(kw["stl"], part, several), json_path=json_path,
                          html_path=report_path, progress=progress)
        if kw["canon"]:
            from .job import canon_text_blocks
            blocks = canon_text_blocks(part, opts)
            if several:    # printed in program order once all are done
                return 0, "\n".join(blocks), None, None
            for block in blocks:      # streamed: memory does not grow with the program
                click.echo(block)
            return 0, None, None, None
        res = run_job(part, opts, outputs=outs)
        progress.close()
        if not commit:
            return (0 if res.ok else 1), res.summary, res.report, outs
        outs.commit()
        return (0 if res.ok else 1), res.summary, res.report, None
    except OrthoglideError as e:
        progress.close()
        outs.abort()
        if not e.file:
            e.file = part
        return 2, str(e) + _traceback(kw), None, None
    except Exception as e:     # a defect of ours: one line (the traceback with --debug), exit 2
        progress.close()
        outs.abort()
        # unless a signal came meanwhile: Ctrl-C inside an extension module's import surfaces as
        # that import's ImportError ("initialization failed"), and the run was interrupted, not broken
        from .processes import raise_if_interrupted
        raise_if_interrupted()
        return 2, f"{part}: error: internal error: {type(e).__name__}: {e}" + _traceback(kw, True), None, None
    except BaseException as e:      # Ctrl-C, SIGTERM: nothing of this run is left
        from .processes import cleaning_up
        cleaning_up(e)
        progress.close()
        outs.abort()
        raise


def _traceback(kw, hint=False) -> str:
    if kw["debug"]:
        import traceback
        return "\n" + traceback.format_exc()
    return " (--debug shows the traceback)" if hint else ""


def _run_in_pool(part, kw):
    from .processes import job_running
    with job_running():
        return _run_one(part, kw, False, commit=False)


def _commit_result(result, kw):
    """A batch program's result with its staged outputs committed (by the command: it then
    knows what was written), or its write error."""
    code, text, rep, outs = result
    if outs is None:
        return result
    try:
        outs.commit()
    except OrthoglideError as e:
        outs.abort()
        return 2, str(e) + _traceback(kw), None, None
    except BaseException:
        outs.abort()
        raise
    return code, text, rep, None


def _output_folders(parts, kw) -> set[str]:
    """The folders a batch's temporary files go to (beside each output, and the temporary folder
    for outputs into devices and FIFOs)."""
    import tempfile
    from .job import setpoint_path
    folders = {tempfile.gettempdir()}
    for part in parts:
        outs = [setpoint_path(Path(part), kw["job"]["fmt"], kw["job"]["out_dir"])]
        outs += [_per_program(kw[key], part, kw["several"]) for key in ("json_file", "report", "stl")]
        folders |= {os.path.dirname(os.path.realpath(o)) for o in outs if o}
    return folders


def _planned_outputs(parts, kw, check: bool) -> None:
    """Before any work: every output file of every program can be written (else the error that
    the last stage would meet), none is an input of the run (a program, the machine file, the
    tool table, a stock or design file, a CAMotics project beside a program; symlinks followed),
    and no two outputs are one file."""
    from .output.atomic import check_writable, overwrite_error
    from .job import JobOptions, input_files, setpoint_path
    shared = JobOptions(**kw["job"])
    inputs: dict[str, tuple[str, str, str]] = {}
    for part in parts:
        for p, role, why in input_files(part, shared):
            inputs.setdefault(os.path.realpath(p), (role, p, why))
    taken: dict[str, tuple[str, str]] = {}
    for part in parts:
        files = [] if check else [(setpoint_path(Path(part), kw["job"]["fmt"], kw["job"]["out_dir"]), "setpoints")]
        for key, what in (("json_file", "JSON report"), ("report", "HTML report"), ("stl", "STL")):
            out = _per_program(kw[key], part, kw["several"])
            if out:
                files.append((Path(out), what))
        for out, what in files:
            check_writable(out, what)
            real = os.path.realpath(out)
            if real in inputs:
                raise overwrite_error(out, what, *inputs[real])
            if real in taken:
                other = taken[real][0]
                if other == part and taken[real][1] != what:
                    raise OrthoglideError(f"cannot write {what}: it is also its {taken[real][1]}: two outputs "
                                          "cannot be one file", file=str(out))
                raise OrthoglideError(
                    f"its {what} {out} would also be the {taken[real][1]} of {other}: "
                    + ("the program is given twice" if os.path.realpath(other) == os.path.realpath(part)
                       else "two programs of the same name in one batch: run them separately or rename "
                            "one"), file=part)
            taken[real] = (part, what)


@main.command("run", epilog=ASSUMPTION_NOTE + " Exit codes: 0 nothing of severity error was found, "
              "1 the program is unsafe or does not fit, 2 the input cannot be read.")
@click.argument("parts", nargs=-1, metavar="PART...")
@click.option("--machine", "machine_opt", metavar="FILE.toml|prototype|paper|cartesian",
              help="Machine file or built-in preset (default: the prototype).")
@click.option("--origin", metavar="X,Y,Z|auto|best",
              help="Program zero in the machine frame (mm); 'auto' centres the tool path in the cube; "
                   "'best' puts it where the path, the stock and the machine's body fit with the least "
                   "kappa max (the machine best conditioned; on a rotary-table machine: the part's "
                   "place on the table). Default: the machine file's, or the cube centre.")
@click.option("--stock", metavar="X0,Y0,Z0,X1,Y1,Z1|auto|FILE|cylinder:AXIS:R:L[:X,Y,Z]",
              help="Stock box in program coordinates (mm), 'auto', an STL/OBJ/3MF/.camotics.json, or "
                   "round bar along x, y or z (radius, length, end face centre; default program zero). "
                   "Default: PART.camotics.json beside the program, the machine file's, or auto.")
@click.option("--tool", "tools", multiple=True, metavar="N:SHAPE:DIAMETER[:CORNER]",
              help="A tool (mm): SHAPE flat, ball, bull or vee. Repeatable; overrides other tables.")
@click.option("--tool-table", metavar="FILE.tbl", help="LinuxCNC tool table (lengths for G43, diameters).")
@click.option("--rate", type=float, metavar="HZ",
              help="Servo rate of the setpoints, 1..1e6 Hz (default: machine file, 1000).")
@click.option("--format", "fmt", type=click.Choice(["csv", "hal", "npz"]), default="csv", show_default=True,
              help="Setpoint format: CSV (t,rho1,rho2,rho3,line), halstreamer text, or numpy NPZ.")
@click.option("-o", "--out", "out_dir", metavar="DIR", help="Folder for the setpoints (default: beside the program).")
@click.option("--json", "json_file", is_flag=False, flag_value="-", default=None, metavar="[FILE]",
              help="Write the JSON report to FILE; '--json' alone prints it on stdout instead of the summary "
                   "(a FILE ending in a G-code suffix such as .nc is taken as a program).")
@click.option("--report", metavar="FILE.html", help="Write the HTML report (figures embedded).")
@click.option("--stl", metavar="FILE.stl", help="Write the machined part as STL.")
@click.option("--design", "design_stl", metavar="FILE.stl", help="Compare the machined part with a design model.")
@click.option("--tool-tolerance", type=float, metavar="MM",
              help="How far the simulated (polygonal, enclosing) tools may exceed the real ones. "
                   "0.001..1 mm. Default: mean cut depth / 150, within 0.005..0.1 mm.")
@click.option("--max-stream-gb", type=float, default=10.0, show_default=True, metavar="GB",
              help="Refuse, before any work, a setpoint file larger than this (estimated from the "
                   "program's dwells and feeds, then from the retimed cycle time).")
@click.option("--max-arc-turns", type=click.IntRange(0, 10**9), default=1000, show_default=True, metavar="N",
              help="Refuse, before any work, a program whose arcs make more full turns than this beyond "
                   "their first (G2/G3 P), the rotary axes' turns counted too: the work grows with the turns.")
@click.option("--max-filter-samples", type=click.IntRange(1, 10**15), default=20_000_000, show_default=True,
              metavar="N", help="Refuse (with --check: retime without the jerk limit, and say so) a program whose "
                                "moving stream is more samples than this: the jerk limit's filter checks every one "
                                "of them each round.")
@click.option("--check", is_flag=True, help="Verify only: write no setpoints.")
@click.option("--no-jerk-limit", is_flag=True,
              help="Retime for joint velocity and acceleration only (TOPP-RA), without the joint jerk limit.")
@click.option("--no-corner-stops", is_flag=True,
              help="Let the jerk-limited stream stop at no corner the program blends (G64); by default it "
                   "stops where that is faster (sharp corners between long moves; at high feeds every corner).")
@click.option("--force", is_flag=True,
              help="Write the setpoints even when the verdict is NOT OK (the file's header names the errors).")
@click.option("--no-sim", is_flag=True, help="Skip the stock-removal simulation (fit and workspace checks still run).")
@click.option("--canon", is_flag=True, help="Print the canonical motion stream (LinuxCNC's shape) and stop.")
@click.option("--warn-code", "warn_codes", multiple=True, metavar="CODE",
              help="Accept this unknown code (e.g. M100) with a warning instead of an error. Repeatable.")
@click.option("--search-path", "search_path", multiple=True, metavar="DIR",
              help="Folder searched for subroutine files (o<name> call). Repeatable.")
@click.option("--max-loop-iterations", type=click.IntRange(1, 10**9), default=1_000_000, show_default=True,
              help="An O-word loop jumping back more often than this is a runaway: an error.")
@click.option("--max-lines", type=click.IntRange(1, 10**12), default=10_000_000, show_default=True,
              help="A program executing more lines than this (loops and calls counted each time) is refused.")
@click.option("-q", "--quiet", is_flag=True, help="Print only errors; no progress bars.")
@click.option("-v", "--verbose", is_flag=True, help="Also print per-stage timings and peak memory.")
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
def run_cmd(parts, machine_opt, origin, stock, tools, tool_table, rate, fmt, out_dir, json_file,
            report, stl, design_stl, tool_tolerance, max_stream_gb, max_arc_turns, max_filter_samples, check,
            no_jerk_limit, no_corner_stops, force, no_sim,
            canon, warn_codes, search_path, max_loop_iterations, max_lines, quiet, verbose, debug):
    """Check, retime and export PART (G-code): orthoglide-post part.nc"""
    # '--json part.nc' would read the program as the file name: take it back as a program.
    if json_file not in (None, "-") and json_file.lower().endswith(GCODE_SUFFIXES):
        parts, json_file = (json_file, *parts), "-"
    try:
        if not parts:
            raise click.UsageError("Missing argument 'PART...'.")
        _check_range("--rate", rate, *SERVO_RATE_RANGE_HZ, "Hz")
        _check_range("--tool-tolerance", tool_tolerance, 0.001, 1.0, "mm")
        _check_range("--max-stream-gb", max_stream_gb, 1e-6, 1e6, "GB")
        if no_sim and (stl or design_stl):
            raise OrthoglideError(f"{'--stl' if stl else '--design'} needs the simulation: "
                                  f"it cannot be combined with --no-sim")
        ignored = [name for name, given in (("--json", json_file), ("--report", report), ("--stl", stl),
                                            ("--design", design_stl), ("-o", out_dir), ("--force", force))
                   if given]
        if canon and ignored:       # an output asked for and silently not written would mislead
            raise OrthoglideError(f"--canon prints the motion stream and stops: it cannot be combined "
                                  f"with {' or '.join(ignored)} (nothing else is written)")
        for c in warn_codes:
            if not re.fullmatch(r"[GgMm]\d+(\.\d+)?", c):
                raise OrthoglideError(f"--warn-code takes a G or M code such as M100 or G12, got {c!r}")
        machine = load_machine(machine_opt, runs_programs=not canon)
        job = dict(machine=machine, origin=_parse_origin(origin), stock=stock, tools=tuple(tools),
                   tool_table=tool_table, rate_hz=rate, fmt=fmt, out_dir=out_dir,
                   write_setpoints=not check, force=force, simulate=not no_sim, design_stl=design_stl,
                   warn_codes=tuple(warn_codes), search_path=tuple(search_path),
                   max_loop_iterations=max_loop_iterations, max_lines=max_lines,
                   tool_tolerance_mm=tool_tolerance, max_stream_gb=max_stream_gb,
                   max_arc_turns=max_arc_turns, max_filter_samples=max_filter_samples,
                   jerk_limit=not no_jerk_limit, corner_stops=not no_corner_stops)
        for p in parts:
            if not os.path.exists(p):
                raise OrthoglideError("Unable to open file: No such file or directory", file=p)
        kw = dict(job=job, several=len(parts) > 1, json_file=None if json_file == "-" else json_file,
                  report=report, stl=stl, canon=canon, debug=debug)
        if not canon:
            _planned_outputs(parts, kw, check)
    except OrthoglideError as e:
        _fail(e, debug)
    stdout_json = json_file == "-"
    show_progress = (not quiet and len(parts) == 1 and sys.stderr.isatty())
    from .processes import note_programs
    note_programs(parts)
    printing = dict(stdout_json=stdout_json, quiet=quiet, verbose=verbose, single=len(parts) == 1)
    if len(parts) == 1:
        results = [_run_one(parts[0], kw, show_progress)]
    else:
        results = _run_batch(parts, kw, printing)
    _print_results(list(zip(results, parts)), **printing)
    sys.exit(max(r[0] for r in results))


def _print_results(done, *, stdout_json: bool, quiet: bool, verbose: bool, single: bool) -> None:
    """Each program's verdict (its summary, or the JSON on stdout) and each failed one's error."""
    reports = []
    for (code, text, rep, _), part in done:
        if code == 2:
            click.echo(text, err=True)
            continue
        if stdout_json and rep is not None:
            reports.append(rep)
        elif text is not None and (not quiet or code != 0):
            click.echo(text)
            if verbose and rep is not None:
                click.echo("  timings: " + ", ".join(f"{k} {v:.3f} s" for k, v in rep["timings_s"].items()))
                click.echo("  peak memory: " + ", ".join(f"{k.replace('_', ' ')} {v:.0f} MB"
                                                         for k, v in rep["peak_rss_mb"].items()))
    if stdout_json:
        click.echo(json.dumps(reports[0] if single and reports else reports, indent=2))


def _run_batch(parts, kw, printing):
    """Several programs on worker processes that die with the command. Each program's outputs
    are committed by the command as soon as its result comes back. An interrupt stops the
    workers (each removes its temporary files; those of results not yet committed are removed
    here), then prints the verdict of every program whose outputs were committed, before the
    command says what was written (``processes.interrupt_message``) and ends."""
    # Imported here: about 15 ms of start-up that one program never needs.
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool
    from .output.atomic import clear_stale
    from .processes import Interrupted, cleaning_up, pool_worker_init, stop_children
    pool = ProcessPoolExecutor(max_workers=min(len(parts), os.cpu_count() or 2),
                               initializer=pool_worker_init, initargs=(os.getpid(),))
    results: dict[int, tuple] = {}

    def stop():
        stop_children(multiprocessing.active_children())
        pool.shutdown(wait=False, cancel_futures=True)
        for folder in _output_folders(parts, kw):     # the dead workers' staged files
            clear_stale(folder, again=True)
    try:
        futures = {pool.submit(_run_in_pool, p, kw): i for i, p in enumerate(parts)}
        todo = set(futures)
        while todo:
            done, todo = wait(todo, return_when=FIRST_COMPLETED)
            for f in sorted(done, key=futures.get):
                results[futures[f]] = _commit_result(f.result(), kw)
    except Interrupted as e:
        cleaning_up(e)
        stop()
        _print_results([(results[i], parts[i]) for i in sorted(results)], **{**printing, "single": False})
        raise
    except BrokenProcessPool:     # a worker killed from outside (out of memory, kill -9)
        stop()
        for i, part in enumerate(parts):
            results.setdefault(i, (2, f"{part}: error: a worker process died (killed from outside, or out "
                                      "of memory): nothing written for it", None, None))
    else:
        pool.shutdown()
    return [results[i] for i in range(len(parts))]
