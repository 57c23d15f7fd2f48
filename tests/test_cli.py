"""The command a machinist runs: outputs, exit codes, errors without tracebacks."""
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orthoglide_cam.cli import main
from conftest import wait_until

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "samples"

SMALL = """G21 G90 G17 M3 S10000
G0 Z5
G0 X-10 Y-10
G1 Z-1 F300
G1 X10 F1200
G2 X10 Y10 I0 J10
G1 X-10
G0 Z5
M2
"""


def run(*args, cwd=None):
    r = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return r.exit_code, r.output


@pytest.fixture
def small(tmp_path):
    p = tmp_path / "small.nc"
    p.write_text(SMALL)
    return p


def test_machine_command_prints_the_derived_design():
    code, out = run("machine")
    assert code == 0 and "310.583" in out and "383.788" in out and "assumed" in out
    code, out = run("machine", "--machine", "paper", "--json")
    d = json.loads(out)
    assert abs(d["leg_length_mm"] - 254.264) < 1e-3 and abs(d["psi_over_cube"][1] - 3.0) < 1e-9
    code, out = run("machine", "--design", "150", "--psi", "0.5,2")
    assert code == 0 and f"{150 / 200 * 310.583:.3f}"[:6] in out
    code, out = run("machine", "--design", "150", "--psi", "2,0.5")
    assert code == 2 and "psi bounds" in out


def test_help_states_the_assumed_limits():
    code, out = run("run", "--help")
    assert code == 0 and "ASSUMPTIONS" in out and "--no-sim" in out


def test_main_form_writes_setpoints_and_summary(small, tmp_path):
    code, out = run(small, "--no-sim", "-o", tmp_path / "out", "--json", tmp_path / "r.json")
    assert code == 0, out
    assert "cycle time" in out and "findings: 0 error(s), 0 warning(s)" in out
    assert "info: STREAM_WITHIN_LIMITS" in out and "jerk limited to 5e+05 mm/s^3 (assumed)" in out
    csv = tmp_path / "out" / "small.nc.setpoints.csv"
    lines = csv.read_text().splitlines()
    # --no-sim: the header says the stock was not simulated (NOT_SIMULATED)
    assert lines[0] == "# NOT SIMULATED (--no-sim, NOT_SIMULATED): collisions with the stock were not checked"
    assert lines[1] == "t,rho1,rho2,rho3,line"
    data = np.loadtxt(csv, delimiter=",", skiprows=2)
    assert np.allclose(np.diff(data[:, 0]), 1e-3)
    rep = json.loads((tmp_path / "r.json").read_text())
    for key in ("program", "ok", "findings", "machine", "motion", "workspace", "stock", "outputs", "timings_s"):
        assert key in rep
    for key in ("leg_length_mm", "cube_min_mm", "cube_max_mm", "joint_min_mm", "joint_max_mm",
                "joint_velocity_mm_s", "joint_acceleration_mm_s2", "origin_mm", "rate_hz"):
        assert key in rep["machine"]
    for key in ("motions", "cycle_time_s", "path_length_mm", "peak_joint_velocity_ratio",
                "peak_joint_acceleration_ratio", "peak_feed_ratio", "line_start_times_s"):
        assert key in rep["motion"]
    for key in ("inside", "min_margin_mm", "psi_min", "psi_max", "kappa_max"):
        assert key in rep["workspace"]
    for key in ("box_mm", "inside_cube", "removed_volume_mm3", "part_volume_mm3"):
        assert key in rep["stock"]
    assert rep["motion"]["cycle_time_s"] == pytest.approx(len(lines) - 2, abs=1.5) or \
        rep["motion"]["cycle_time_s"] == pytest.approx((len(lines) - 2) / 1000, abs=2e-3)
    assert rep["outputs"]["setpoints"].endswith("small.nc.setpoints.csv")


@pytest.mark.parametrize("fmt", ["hal", "npz"])
def test_formats(small, tmp_path, fmt):
    code, out = run(small, "--no-sim", "--format", fmt, "-o", tmp_path, "--rate", "500")
    assert code == 0, out
    f = tmp_path / f"small.nc.setpoints.{fmt}"
    if fmt == "hal":
        text = f.read_text().splitlines()
        assert text[0].startswith("#") and any("500" in ln for ln in text if ln.startswith("#"))
        body = [ln for ln in text if not ln.startswith("#")]
        assert len(body[0].split()) == 3
    else:
        z = np.load(f)
        assert z["rho"].shape[1] == 3 and np.allclose(np.diff(z["t"]), 1 / 500)


def test_check_writes_nothing(small, tmp_path):
    code, out = run(small, "--check", "--no-sim", "-o", tmp_path / "o")
    assert code == 0 and not (tmp_path / "o").exists()


def test_canon_prints_linuxcnc_shape(small):
    code, out = run(small, "--canon")
    assert code == 0
    motion_lines = [ln for ln in out.splitlines() if ln.split("(")[0] in
                    ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED", "ARC_FEED")]
    assert len(motion_lines) == 7
    assert motion_lines[-2].startswith("STRAIGHT_FEED(-10.000000, 10.000000, -1.000000")
    assert any(ln.startswith("ARC_FEED(10.000000, 10.000000, 10.000000, 0.000000, -1,") for ln in motion_lines)


def test_origin_auto_says_where(tmp_path):
    from orthoglide_cam.machine import Machine
    p = tmp_path / "off.nc"
    p.write_text("G21 G90\nG0 X150 Y150 Z5\nG1 X160 F600\nM2\n")
    centre = ",".join(f"{v:.6f}" for v in Machine.default().cube_centre)
    code, out = run(p, "--no-sim", "--check", "--origin", centre)
    assert code == 1 and "OUT_OF_WORKSPACE" in out
    code, out = run(p, "--no-sim", "--check", "--origin", "auto")
    assert code == 0 and "program zero placed at machine" in out
    code, out = run(p, "--no-sim", "--check")       # program zero not stated: placed, and said
    assert code == 0 and "ORIGIN_ASSUMED" in out and "program zero placed at machine" in out


@pytest.mark.parametrize("args,needle", [
    (["nope.nc"], "nope.nc: error: Unable to open file"),
    (["{small}", "--origin", "1,2"], "--origin"),
    (["{small}", "--rate", "0"], "--rate"),
    (["{small}", "--machine", "missing.toml"], "missing.toml: error: cannot read machine file"),
    (["{small}", "--stock", "1,2,3"], "--stock"),
    (["{small}", "--tool", "1:spoon:3"], "error"),
    (["{bad}"], "bad.nc:2: error:"),
])
def test_input_errors_exit_2_without_traceback(small, tmp_path, args, needle):
    bad = tmp_path / "bad.nc"
    bad.write_text("G21\nG1 X10 Y#<_undefined>\nM2\n")
    args = [a.format(small=small, bad=bad) for a in args]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2, r.output
    assert needle in r.output
    assert "Traceback" not in r.output


def test_several_programs_in_parallel(tmp_path):
    a, b = tmp_path / "a.nc", tmp_path / "b.nc"
    a.write_text(SMALL)
    b.write_text("G21 G90\nG0 X-150 Y0 Z5\nG0 X150\nM2\n")      # 300 mm: fits nowhere
    r = subprocess.run([sys.executable, "-m", "orthoglide_cam", str(a), str(b), "--no-sim", "--check",
                        "--json"], capture_output=True, text=True, timeout=300)
    reps = json.loads(r.stdout)
    assert r.returncode == 1
    assert [x["ok"] for x in reps] == [True, False]


def _wait_for(pred, timeout):
    return wait_until(pred, timeout, 0.02)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_export_keeps_previous_output(tmp_path, sig):
    prog = SAMPLES / "surface-finish.nc"
    out = tmp_path / "out"
    out.mkdir()
    final = out / "surface-finish.nc.setpoints.csv"
    final.write_text("t,rho1,rho2,rho3,line\nprevious good output\n")
    before = final.read_bytes()
    # 200 kHz: ~21 million samples, long enough to interrupt midway (TOPP-RA's stream: the jerk
    # filter would check each of them several times before the export starts)
    p = subprocess.Popen([sys.executable, "-m", "orthoglide_cam", str(prog), "--no-sim", "-o", str(out),
                          "--rate", "200000", "--no-jerk-limit", "-q"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    try:
        def partial_growing():
            parts = [f for f in out.iterdir() if f.name.endswith(".part")]
            return parts and parts[0].stat().st_size > 1_000_000
        if not _wait_for(partial_growing, 240):
            p.kill()
            out_, err_ = p.communicate(timeout=30)
            pytest.fail(f"export never started: exit {p.returncode}, files {sorted(f.name for f in out.iterdir())}, "
                        f"stderr {err_.decode()[-2000:]!r}")
        p.send_signal(sig)
        p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert final.read_bytes() == before
    leftovers = [f.name for f in out.iterdir() if f != final]
    if sig == signal.SIGINT:
        assert leftovers == [] and p.returncode == 130
    else:   # a killed process cannot clean up; its temporary file never has the final name
        assert all(n.endswith(".part") and n.startswith(".") for n in leftovers)


OPTION_VALUES = {
    "--origin": st.one_of(st.just("auto"), st.text(max_size=8),
                          st.tuples(*[st.floats(-300, 300)] * 3).map(lambda v: ",".join(f"{x:g}" for x in v))),
    "--rate": st.one_of(st.floats(-10, 1e5).map(lambda v: f"{v:g}"), st.text(max_size=4)),
    "--format": st.sampled_from(["csv", "hal", "npz", "xml", ""]),
    "--stock": st.one_of(st.just("auto"), st.text(max_size=10),
                         st.tuples(*[st.floats(-120, 120)] * 6).map(lambda v: ",".join(f"{x:g}" for x in v))),
    "--tool": st.one_of(st.text(max_size=10), st.builds(
        lambda n, s, d: f"{n}:{s}:{d:g}", st.integers(-1, 5), st.sampled_from(["flat", "ball", "vee", "x"]),
        st.floats(-1, 20))),
    "--machine": st.sampled_from(["prototype", "paper", "nothere.toml"]),
    "--warn-code": st.sampled_from(["M100", "G12", "x"]),
    "--tool-tolerance": st.one_of(st.floats(-1, 2).map(lambda v: f"{v:g}"), st.text(max_size=3)),
}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(sorted(OPTION_VALUES)), st.none(), max_size=4).flatmap(
    lambda keys: st.fixed_dictionaries({k: OPTION_VALUES[k] for k in keys})))
def test_random_cli_options(small, tmp_path, opts):
    args = [str(small), "--no-sim", "--check"]
    for k, v in opts.items():
        args += [k, v]
    r = CliRunner().invoke(main, args)
    assert r.exit_code in (0, 1, 2), (args, r.output)
    assert r.exception is None or isinstance(r.exception, SystemExit), (args, repr(r.exception))
    assert "Traceback" not in r.output


@pytest.mark.nightly
@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                    HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(sorted(OPTION_VALUES)), st.none(), max_size=6).flatmap(
    lambda keys: st.fixed_dictionaries({k: OPTION_VALUES[k] for k in keys})))
def test_random_cli_options_nightly(small, tmp_path, opts):
    test_random_cli_options.hypothesis.inner_test(small, tmp_path, opts)


def test_progress_bars_on_a_terminal_only(small, tmp_path):
    import pty
    master, slave = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "orthoglide_cam", str(small), "-o", str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=slave, text=False)
    os.close(slave)
    out, _ = p.communicate(timeout=300)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    tty_err = b"".join(chunks).decode(errors="replace")
    assert p.returncode == 0
    assert "plan" in tty_err and "%" in tty_err          # a bar per long stage, on the terminal
    assert "parse" in tty_err
    assert "jerk 1" in tty_err                           # the jerk stage: a bar per round
    quiet = subprocess.run([sys.executable, "-m", "orthoglide_cam", str(small), "-o", str(tmp_path)],
                           capture_output=True, text=True, timeout=300)
    assert quiet.returncode == 0 and quiet.stderr == ""  # not a terminal: no bars


@pytest.mark.slow
def test_machine_report_for_a_new_design(tmp_path):
    out = tmp_path / "design.html"
    code, text = run("machine", "--design", "180", "--psi", "0.4,2.5", "--report", out, "--resolution", "8")
    assert code == 0 and out.exists()
    page = out.read_text()
    assert "data:image/png;base64," in page
    assert f"{180:.0f}" in page and "Orthoglide prototype" in page      # the new design beside the prototype


def test_per_program_outputs_need_name_placeholder(tmp_path):
    a, b = tmp_path / "a.nc", tmp_path / "b.nc"
    a.write_text(SMALL)
    b.write_text(SMALL)
    code, out = run(a, b, "--no-sim", "--check", "--json", tmp_path / "r.json")
    assert code == 2 and "{name}" in out
    code, out = run(a, b, "--no-sim", "--check", "--json", str(tmp_path / "{name}.json"))
    assert code == 0
    assert json.loads((tmp_path / "a.nc.json").read_text())["program"].endswith("a.nc")
    assert json.loads((tmp_path / "b.nc.json").read_text())["program"].endswith("b.nc")


def test_console_script_flushes_everything_and_passes_exit_codes(tmp_path):
    """The console script ends the process with os._exit: every byte must still arrive, and the
    exit codes must be click's and ours."""
    from orthoglide_cam.gcode.canon_text import format_canon
    from orthoglide_cam.gcode import interpret
    prog = tmp_path / "long.nc"
    prog.write_text("G21 G90 F900\n" + "".join(f"G1 X{i % 97} Y{i % 13}.5\n" for i in range(20000))
                    + "M2\n")
    cmd = [sys.executable, "-m", "orthoglide_cam"]
    r = subprocess.run(cmd + [str(prog), "--canon"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout == "\n".join(format_canon(interpret(prog))) + "\n"
    missing = subprocess.run(cmd + [str(tmp_path / "none.nc")], capture_output=True, text=True,
                             timeout=120)
    assert missing.returncode == 2 and "none.nc: error: Unable to open file" in missing.stderr
    usage = subprocess.run(cmd + ["--no-such-option", str(prog)], capture_output=True, text=True,
                           timeout=120)
    assert usage.returncode == 2 and "No such option" in usage.stderr


def test_a_program_the_retiming_cannot_time_is_a_finding_not_an_input_error(tmp_path, monkeypatch):
    """toppra failing on every window (injected here; seen on real rasters before the rescaled
    re-solve) must give an error finding naming the line, exit 1, and no setpoints: an earlier
    run's setpoint file of that name is removed (it would be taken for this program's), and the
    finding says so."""
    from orthoglide_cam.timing import plan
    from orthoglide_cam.job import JobOptions, run_job
    prog = tmp_path / "part.nc"
    prog.write_text(SMALL)
    old = tmp_path / "part.nc.setpoints.csv"
    old.write_text("from an earlier run\n")
    from orthoglide_cam.timing import topp_kernel
    monkeypatch.setattr(plan, "_solve_range_robust", lambda *a, with_data=False: (None, None) if with_data else None)
    # the short stretches solved together fail too (the compiled passes, once numba is loaded)
    monkeypatch.setattr(topp_kernel, "solve_stretches",
                        lambda *a: (np.full(len(a[3]), np.nan), np.zeros(len(a[6]), bool)))
    res = run_job(prog, JobOptions(simulate=False))
    [f] = [f for f in res.findings if f.code == "NOT_RETIMED"]
    assert f.severity == "error" and f.line == 2 and f.file == str(prog)
    assert "no feasible timing" in f.message
    [e] = [f for f in res.findings if f.code == "EARLIER_OUTPUT"]
    assert f"an earlier run's {old} (no setpoints for a verdict NOT OK)" in e.message and e.severity == "info"
    assert not res.ok and res.plan is None and "setpoints" not in res.outputs
    assert not old.exists()
    r = CliRunner().invoke(main, [str(prog), "--no-sim"])
    assert r.exit_code == 1 and "NOT_RETIMED" in r.output and "Traceback" not in r.output


def test_canon_streams_motions_before_an_error(tmp_path):
    """--canon prints block by block as the interpreter goes (memory does not grow with the
    program), and an error late in a long program comes after all the motions before it, as in
    rs274."""
    prog = tmp_path / "late.nc"
    n = 70000     # more than one interpreter chunk (65536 motions)
    prog.write_text("G21 G90 F600\n" + "".join(f"G1 X{i % 50} Y{i % 7}\n" for i in range(n))
                    + "G1 X1 Q\nM2\n")
    r = subprocess.run([sys.executable, "-m", "orthoglide_cam", str(prog), "--canon"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert f"late.nc:{n + 2}: error:" in r.stderr and "Traceback" not in r.stderr
    assert r.stdout.count("STRAIGHT_FEED(") == n     # every motion before the error


def test_not_ok_program_gets_no_setpoints_unless_forced(tmp_path):
    """A program judged NOT OK (here its stock cannot fit the cube) is retimed but gets no setpoint
    file, and an earlier run's file of that name is removed, saying so; --force writes the stream
    with the verdict and its error codes in the file's header (CSV, HAL) or metadata (NPZ)."""
    from orthoglide_cam.output import setpoints
    prog = SAMPLES / "stock-too-big.nc"
    old = tmp_path / "stock-too-big.nc.setpoints.csv"
    old.write_text("t,rho1,rho2,rho3,line\n0,1,2,3,4\n")
    code, out = run(prog, "--no-sim", "-o", tmp_path, "--json", tmp_path / "r.json")
    assert code == 1 and not old.exists(), out
    rep = json.loads((tmp_path / "r.json").read_text())
    [f] = [f for f in rep["findings"] if f["code"] == "SETPOINTS_WITHHELD"]
    assert "STOCK_OUTSIDE_CUBE" in f["message"]
    [e] = [f for f in rep["findings"] if f["code"] == "EARLIER_OUTPUT"]
    assert f"an earlier run's {old} (no setpoints for a verdict NOT OK)" in e["message"]
    assert "setpoints" not in rep["outputs"] and "SETPOINTS_WITHHELD" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]
    for fmt in ("csv", "hal", "npz"):
        code, out = run(prog, "--no-sim", "-o", tmp_path, "--force", "--format", fmt)
        f = tmp_path / f"stock-too-big.nc.setpoints.{fmt}"
        assert code == 1 and f.exists(), out
        assert "SETPOINTS_FORCED" in out and "(the verdict is NOT OK: written with --force)" in out
        if fmt == "npz":
            with np.load(f) as z:
                meta = json.loads(str(z["metadata"]))
            assert meta["verdict"] == "NOT OK" and meta["error_codes"] == ["STOCK_OUTSIDE_CUBE"]
        else:
            head = f.read_text().splitlines()[0]
            assert head == "# NOT OK: written with --force although the verification found errors: STOCK_OUTSIDE_CUBE"
        t, rho, _ = setpoints.read(f)
        assert len(rho) > 1000
    ok = tmp_path / "ok.nc"
    ok.write_text(SMALL)
    run(ok, "--no-sim", "-o", tmp_path, "--format", "npz")
    with np.load(tmp_path / "ok.nc.setpoints.npz") as z:
        assert json.loads(str(z["metadata"]))["verdict"] == "OK"
    assert (tmp_path / "ok.nc.setpoints.npz").exists()


def test_a_default_job_imports_neither_toppra_nor_matplotlib(tmp_path):
    """toppra's import brings matplotlib.pyplot and scipy.interpolate (0.75-1.3 s measured, most
    of a short job's start): the compiled passes plan without it, so the default run (retimed,
    simulated, the setpoints written) never imports it; ``solver="toppra"`` does."""
    p = tmp_path / "p.nc"
    p.write_text("G21 G90 G64 P0.01\nG0 X0 Y0 Z5\nG1 Z0 F600\nG1 X20 F1200\nG2 X30 Y10 I0 J10\nG1 Y20\nG0 Z5\nM2\n")
    from conftest import modules_a_command_imports
    assert modules_a_command_imports([p, "-o", tmp_path], ("toppra", "matplotlib", "scipy.interpolate"))[0] == []
    assert list(tmp_path.glob("p.nc.setpoints.*"))
