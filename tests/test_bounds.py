"""Bounds on the work and clean refusals (issue 17): stream size, option ranges, side files,
subcommand names, machine-file checks, small wrong outputs (time drift, tools, holders, links)."""
import json
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam.output import setpoints
from orthoglide_cam.errors import MachineFileError
from orthoglide_cam.job import JobOptions, cycle_time_lower_bound_s, interpret, run_job
from orthoglide_cam.machine import Machine
from conftest import invoke_in

ROOT = Path(__file__).resolve().parents[1]

SMALL = "G21 G90 G17\nG0 X0 Y0 Z5\nM3 S10000\nG1 Z-1 F300\nG1 X10 F1200\nG0 Z5\nM2\n"


def run(*args, cwd=None):
    r = invoke_in(cwd, *args)
    assert "Traceback" not in r.output, r.output
    return r.exit_code, r.output


@pytest.fixture
def small(tmp_path):
    p = tmp_path / "small.nc"
    p.write_text(SMALL)
    return p


# ----------------------------------------------------------------------------- resource bounds
def test_long_dwell_is_refused_before_any_work_with_the_estimate(tmp_path):
    """A 10,000-hour dwell: refused from the motions alone (the planner never runs), the message
    gives the estimated size; with --check it is verified (the plan holds a dwell as one interval)."""
    p = tmp_path / "dwell.nc"
    p.write_text("G21 G90\nG0 X0 Y0 Z5\nM3 S1000\nG1 Z-1 F100\nG4 P36000000\nG1 X10\nM30\n")
    import orthoglide_cam.timing.plan as planning
    calls = []
    orig = planning.plan
    planning.plan = lambda *a, **k: calls.append(1) or orig(*a, **k)
    try:
        code, out = run(p, "--no-sim")
    finally:
        planning.plan = orig
    assert code == 2 and not calls, out
    assert "the setpoint stream would be 1836 GB (3.6e+10 samples at 1000 Hz" in out
    assert "over the 10 GB limit" in out and "--max-stream-gb" in out
    assert not list(tmp_path.glob("*.setpoints*")) and not list(tmp_path.glob(".*part*"))
    code, out = run(p, "--no-sim", "--check")
    assert code == 0 and "10000 h" in out


def test_slow_feed_and_small_limit(tmp_path, small):
    p = tmp_path / "slow.nc"
    p.write_text("G21 G90\nG0 X0 Y0 Z5\nM3 S1000\nG1 X10 F0.0001\nM30\n")   # 6e6 s
    assert cycle_time_lower_bound_s(interpret(p, JobOptions()).motions) == pytest.approx(6e6)
    code, out = run(p, "--no-sim")
    assert code == 2 and "at least 6e+06 s" in out
    # a small limit refuses a small job after the plan, from its exact cycle time
    code, out = run(small, "--no-sim", "--max-stream-gb", "0.00001", "--format", "npz")
    assert code == 2 and "over the 1e-05 GB limit" in out and "NPZ" in out
    assert not list(tmp_path.glob("*.setpoints*"))


@pytest.mark.parametrize("fmt", ["csv", "hal", "npz"])
def test_stream_estimate_bounds_the_file(small, tmp_path, fmt):
    """The estimate is an upper bound of the file written, and close to it."""
    res = run_job(small, JobOptions(fmt=fmt, simulate=False, out_dir=str(tmp_path / "o"), rate_hz=999))
    n, est = setpoints.stream_size(fmt, res.machine, 999.0, res.plan.cycle_time_s,
                                   int(res.program.motions["line"].max()))
    size = Path(res.outputs["setpoints"]).stat().st_size
    assert size <= est <= 1.25 * size + 4096, (size, est)


def test_machine_rate_is_bounded_like_the_option(tmp_path, small):
    m = tmp_path / "m.toml"
    m.write_text("[planning]\nservo_rate_hz = 1e12\n")
    code, out = run(small, "--machine", m)
    assert code == 2 and "planning.servo_rate_hz must be in [1, 1e+06] Hz, got 1e+12" in out
    for bad in ("1e-20", "nan", "2e6"):
        code, out = run(small, "--rate", bad)
        assert code == 2 and "error: --rate must be in [1, 1e+06] Hz" in out
    m.write_text("[joints]\nvelocity_mm_s = 1e-6\n")   # tiny limits: refused after the plan
    code, out = run(small, "--machine", m, "--no-sim")
    # from TOPP-RA's cycle time, before the jerk filter samples 2.7e10 s of stream
    assert code == 2 and "the setpoint stream would be" in out and "of at least the retimed 2.697e+07 s" in out
    code, out = run(small, "--machine", m, "--no-sim", "--no-jerk-limit")
    assert code == 2 and "the setpoint stream would be" in out and "at least" not in out
    # --check writes no stream: verified, retimed for velocity and acceleration only, and said
    code, out = run(small, "--machine", m, "--no-sim", "--check")
    assert code == 0 and "JERK_LIMIT_NOT_APPLIED" in out, out


def test_jerk_check_skips_dwells_and_agrees_with_every_sample(tmp_path):
    """The stream check samples only where the stream moves (a dwell holds one position), and
    finds the same peak third difference as every sample of the stream."""
    from orthoglide_cam.timing import jerk
    p = tmp_path / "d.nc"
    p.write_text("G21 G90\nG0 X0 Y0 Z5\nG1 X10 F600\nG4 P2.5\nG1 Y10\nG4 P1\nG0 Z20\nM30\n")
    res = run_job(p, JobOptions(simulate=False, write_setpoints=False))
    plan, rate = res.plan, 1000.0
    assert isinstance(plan, jerk.JerkLimitedPlan)
    n = setpoints.sample_count(plan.cycle_time_s, rate)
    rho, _ = plan.joint_positions(np.minimum(np.arange(n) / rate, plan.cycle_time_s))
    every = np.abs(np.diff(rho, 3, axis=0)).max(axis=0) * rate ** 3 / plan.machine.jerk_limit_mm_s3
    np.testing.assert_allclose(jerk.check_stream(plan, rate, chunk=700)["jerk"], every, rtol=1e-9)
    assert len(jerk.moving_samples(plan, rate, n)) < n - 3000     # the 3.5 s of dwell are skipped


# ---------------------------------------------------------------------------- options, side files
def test_json_file_not_ending_in_json_is_the_output(small, tmp_path):
    out_txt = tmp_path / "out.txt"
    code, out = run(small, "--json", out_txt, "--check", "--no-sim")
    assert code == 0 and json.loads(out_txt.read_text())["ok"] is True
    # a G-code name after a bare --json is a program, the JSON goes to stdout
    code, out = run("--json", small, "--check", "--no-sim")
    assert code == 0 and json.loads(out)["program"] == str(small)


def test_nan_and_out_of_range_option_values(small):
    for args, msg in ((("--tool-tolerance", "nan"), "--tool-tolerance must be in [0.001, 1] mm, got nan"),
                      (("--max-stream-gb", "nan"), "--max-stream-gb must be in"),
                      (("--no-sim", "--stl", "x.stl"), "--stl needs the simulation"),
                      (("--no-sim", "--design", "x.stl"), "--design needs the simulation")):
        code, out = run(small, *args)
        assert code == 2 and msg in out and len(out.strip().splitlines()) == 1, out


@pytest.mark.parametrize("content,msg", [(b"[]", "must be a JSON object {...}, got list"),
                                         (b"\xff\xfe\x00", "not UTF-8, UTF-16 or UTF-32 text"),
                                         (b'{"a": "\xe9"}', "not UTF-8, UTF-16 or UTF-32 text")])
def test_bad_sidecar_is_an_input_error(small, content, msg):
    side = small.with_name("small.camotics.json")
    side.write_bytes(content)
    code, out = run(small, "--check")
    assert code == 2 and "small.camotics.json: error: " in out and msg in out


def test_utf16_sidecar_is_read(tmp_path):
    src = ROOT / "samples" / "pocket-helical"
    prog = tmp_path / "p.nc"
    prog.write_text(src.with_suffix(".nc").read_text())
    text = src.with_suffix(".camotics.json").read_text()
    (tmp_path / "p.camotics.json").write_bytes(text.encode("utf-16"))
    a = run_job(prog, JobOptions(write_setpoints=False, simulate=False))
    assert a.stock.source.endswith("p.camotics.json") and a.tools


def test_subcommand_names_win_and_dot_slash_runs_the_program(tmp_path):
    (tmp_path / "machine").write_text(SMALL)
    code, out = run("machine", cwd=tmp_path)
    assert code == 0 and "note: 'machine' is the subcommand" in out and "leg length" in out
    for args in (("./machine", "--check"), ("--check", "--", "machine"), ("run", "machine", "--check")):
        code, out = run(*args, "--no-sim", cwd=tmp_path) if args[-1] == "--check" else \
            run(*args, cwd=tmp_path)
        assert code == 0 and "machine: OK" in out, (args, out)


def test_report_of_a_program_without_cutting_moves(tmp_path):
    p = tmp_path / "rapids.nc"
    p.write_text("G21 G90\nG0 X0 Y0 Z5\nG0 X10\nM30\n")
    code, out = run(p, "--check", "--report", tmp_path / "r.html")
    assert code == 0 and (tmp_path / "r.html").stat().st_size > 10000
    p.write_text("G21 G90\nM30\n")
    code, out = run(p, "--check", "--report", tmp_path / "r2.html")
    assert code == 0 and (tmp_path / "r2.html").exists()


# ------------------------------------------------------------------------------ machine file
@pytest.mark.parametrize("toml,msg", [
    ('[[tools]]\nnumber = 1\n[[tools]]\nnumber = 1\ndiameter_mm = 3\n', "tools[1]: tool number 1 is given twice"),
    ('[[tools]]\nnumber = 1\nholder_diameter_mm = 20\nholder_length_mm = -5\n',
     "tools[0] (T1): holder_length_mm must be >= 0, got -5.0"),
    ('[[tools]]\nnumber = 1\nstick_out_mm = -1\n', "stick_out_mm must be >= 0"),
    ('[[tools]]\nnumber = 1\nshank_diameter_mm = 0\n', "shank_diameter_mm must be > 0"),
    ("[planning]\nservo_rate_hz = 0.5\n", "servo_rate_hz must be in [1, 1e+06] Hz, got 0.5"),
])
def test_machine_file_tool_and_rate_checks(tmp_path, toml, msg):
    m = tmp_path / "m.toml"
    m.write_text(toml)
    with pytest.raises(MachineFileError, match=msg.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")
                       .replace("+", r"\+").replace(".", r"\.")):
        Machine.from_toml(m)


# ------------------------------------------------------------------------------ small outputs
@pytest.mark.parametrize("rate", [999.0, 37.0, 1001.0, 1000.0, 400.0, 3.0])
def test_printed_times_do_not_drift(rate):
    """k / rate to the printed decimals, exactly, at 1000 s and 10^5 s."""
    d = setpoints.time_decimals(rate)
    for t in (1000.0, 1e5):
        k = int(t * rate)
        _, ts = setpoints._times(k, k + 3, rate, d)
        want = [round(kk * 10 ** d / rate) for kk in range(k, k + 3)]   # exact integers in Python
        assert ts.tolist() == want


def test_tool_without_diameter_is_assumed_and_said(tmp_path):
    tbl = tmp_path / "t.tbl"
    tbl.write_text("T1 P1 D3 Z0\nT2 P2 D0 Z0\n")
    p = tmp_path / "t2.nc"
    p.write_text("G21 G90\nT2 M6\nG0 X0 Y0 Z5\nM3 S1000\nG1 Z-1 F100\nG1 X10\nG0 Z5\nM30\n")
    res = run_job(p, JobOptions(tool_table=str(tbl), write_setpoints=False))
    f = [f for f in res.findings if f.code == "TOOL_ASSUMED"]
    assert len(f) == 1 and "T2 (its diameter in" in f[0].message and "is 0)" in f[0].message
    assert "the only tool known, T1" in f[0].message


def test_tool_sunk_whole_below_the_stock_top_is_a_holder_collision(tmp_path):
    """A tool with no shank or holder modelled (stick-out = flute length) plunged 30 mm into the
    stock, 20 mm deeper than its whole length: what holds it goes into the material."""
    m = tmp_path / "m.toml"
    m.write_text('[[tools]]\nnumber = 1\nshape = "flat"\ndiameter_mm = 6\nflute_length_mm = 10\n'
                 'stick_out_mm = 10\n')
    p = tmp_path / "deep.nc"
    p.write_text("G21 G90\nT1 M6\nG0 X0 Y0 Z5\nM3 S1000\nG1 Z-30 F10\nG1 X10\nG1 Z5\nM30\n")
    res = run_job(p, JobOptions(machine=Machine.from_toml(m), stock="-20,-20,-80,40,20,0",
                                write_setpoints=False))
    hc = [f for f in res.findings if f.code == "HOLDER_COLLISION"]
    assert len(hc) == 1 and hc[0].line == 5 and "spindle side" in hc[0].message
    p.write_text("G21 G90\nT1 M6\nG0 X0 Y0 Z5\nM3 S1000\nG1 Z-8 F10\nG1 X10\nG1 Z5\nM30\n")
    res = run_job(p, JobOptions(machine=Machine.from_toml(m), stock="-20,-20,-80,40,20,0",
                                write_setpoints=False))
    assert not [f for f in res.findings if f.code == "HOLDER_COLLISION"]


def test_symlinked_output_is_written_through_the_link(small, tmp_path):
    target_dir = tmp_path / "store"
    target_dir.mkdir()
    target = target_dir / "real.json"
    target.write_text("old")
    link = tmp_path / "out.json"
    link.symlink_to(target)
    code, out = run(small, "--check", "--no-sim", "--json", link)
    assert code == 0 and link.is_symlink() and json.loads(target.read_text())["ok"] is True
    assert not [p for p in target_dir.iterdir() if p.name != "real.json"]


HELIX = "G21 G90 G17\nG0 X0 Y0 Z5\nM3 S10000\nG1 X5 F600\nG2 X5 Y0 Z-5 I-5 J0 P{turns} F600\nM30\n"


def test_helix_of_many_turns_is_refused_before_any_work(tmp_path, monkeypatch):
    """1e5 turns: refused from the motions (no check, plan or simulation runs), with the estimate."""
    p = tmp_path / "helix.nc"
    p.write_text(HELIX.format(turns=100000))
    import orthoglide_cam.timing.plan as planning
    import orthoglide_cam.checks.reach as reach
    monkeypatch.setattr(planning, "plan", lambda *a, **k: pytest.fail("planned"))
    monkeypatch.setattr(reach, "check", lambda *a, **k: pytest.fail("checked"))
    code, out = run(p)
    assert code == 2 and f"{p}:5: error: the arcs make 99,999 full turns beyond their first" in out
    assert "over the limit of 1,000 (--max-arc-turns)" in out and "6.28e+06 planner gridpoints" in out
    # a small documented limit refuses a small helix; within it the program runs
    p.write_text(HELIX.format(turns=5))
    code, out = run(p, "--max-arc-turns", "3", "--check")
    assert code == 2 and "the arcs make 4 full turns" in out
    monkeypatch.undo()
    code, out = run(p, "--max-arc-turns", "4", "--check", "--no-sim")
    assert code == 0, out


def test_reach_check_memory_is_bounded_at_the_turn_limit(tmp_path):
    """The reach check runs 65,536 motions at a time; a helix is one motion, and its turns are
    bounded by --max-arc-turns before any check: at the limit (1000 turns) the check's peak
    traced memory stays small (about 64 segments a turn)."""
    import tracemalloc
    from orthoglide_cam.checks import reach
    from orthoglide_cam.job import MAX_ARC_TURNS
    p = tmp_path / "h.nc"
    p.write_text(HELIX.format(turns=MAX_ARC_TURNS))
    prog = interpret(p, JobOptions())
    tracemalloc.start()
    assert reach.check(prog.motions, Machine.default()).findings == []
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 150e6, peak


def test_jerk_limited_stream_is_checked(tmp_path, small):
    m = tmp_path / "m.toml"
    m.write_text("[joints]\njerk_mm_s3 = 1e5\n")
    mach = Machine.from_toml(m)
    res = run_job(small, JobOptions(machine=mach, write_setpoints=False, simulate=False))
    assert [f.code for f in res.findings if f.code.startswith("STREAM")] == ["STREAM_WITHIN_LIMITS"]
