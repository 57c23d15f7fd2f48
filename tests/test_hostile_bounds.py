"""Nothing unbounded (issue #29, items 11-13): every input is a regular file read up to a limit
of its kind, a long native call never holds Ctrl-C or SIGTERM, and every bound on the work is
checked before the work from the sizes it implies, naming the option to change.

The refusals are timed with ``time.process_time`` around the in-process call: under a second of
CPU, where before the work itself ran (minutes, gigabytes) first."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from orthoglide_cam import Machine, inputs
from orthoglide_cam.cli import main
from orthoglide_cam.errors import GCodeError, OrthoglideError
from orthoglide_cam.job import JobOptions, check_arc_turns, interpret, run_job
from orthoglide_cam.sim import toolcomments

ROOT = Path(__file__).resolve().parents[1]
MACHINE_5AXIS = ROOT / "samples" / "machine-5axis.toml"
SMALL = "G21 G90 G17\nG0 X0 Y0 Z5\nM3 S10000\nG1 Z-1 F300\nG1 X10 F1200\nG0 Z5\nM2\n"


def run(*args):
    """The command in-process: (exit code, output, CPU seconds)."""
    t0 = time.process_time()
    r = CliRunner().invoke(main, [str(a) for a in args])
    cpu = time.process_time() - t0
    assert "Traceback" not in r.output and "internal error" not in r.output, r.output
    return r.exit_code, r.output, cpu


def one_error_line(out: str, name) -> str:
    lines = [ln for ln in out.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{name}: error: "), out
    return lines[0]


@pytest.fixture
def small(tmp_path):
    p = tmp_path / "small.nc"
    p.write_text(SMALL)
    return p


def sparse(path: Path, size: int, head: bytes = b"") -> Path:
    """A file of ``size`` bytes that takes no disk (a hole after ``head``)."""
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(size)
    return path


# ------------------------------------------------------------------ item 11: inputs, bounded
def test_a_fifo_as_the_program_is_refused_without_being_opened(tmp_path):
    """A named pipe as the program hung for ever (read whole by the tool-comment scan, then
    opened again by the interpreter); now refused from its stat, never opened: a writer that
    waits for a reader stays waiting, and the command ends at once."""
    fifo = tmp_path / "p.nc"
    os.mkfifo(fifo)
    r = subprocess.run([sys.executable, "-m", "orthoglide_cam", str(fifo), "--check", "--no-sim"],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert one_error_line(r.stderr, fifo).endswith("Unable to open file: it is a named pipe (FIFO), not a "
                                                   "regular file (save the program to a file and give that)")
    with pytest.raises(OSError):        # nobody holds it open for reading
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))


@pytest.mark.parametrize("option", ["--machine", "--tool-table", "--stock", "--design"])
def test_a_fifo_as_a_side_input_is_refused_without_blocking(tmp_path, small, option):
    fifo = tmp_path / ("side.stl" if option in ("--stock", "--design") else "side.toml")
    os.mkfifo(fifo)
    done = []
    t = threading.Thread(target=lambda: done.append(run(small, option, fifo, "--check")), daemon=True)
    t.start()
    t.join(30)
    if t.is_alive():        # unblock the open the command is stuck in, then fail
        with contextlib.suppress(OSError):
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        pytest.fail(f"{option} FIFO: the command blocked")
    code, out, cpu = done[0]
    assert code == 2 and "it is a named pipe (FIFO), not a regular file" in one_error_line(out, fifo)


@pytest.mark.parametrize("option,what", [(None, "Unable to open file"), ("--machine", "machine file"),
                                         ("--tool-table", "tool table"), ("--stock", "stock mesh"),
                                         ("--design", "design model")])
def test_dev_zero_anywhere_is_refused_at_once(tmp_path, small, option, what):
    """/dev/zero grew to 23.6 GB as the program (the tool-comment scan read it whole) and ended in
    MemoryError or a traceback as a machine file or tool table (a mesh by its name: a link)."""
    zero = "/dev/zero"
    if option in ("--stock", "--design"):
        zero = tmp_path / "zero.stl"
        zero.symlink_to("/dev/zero")
    args = [zero, "--check", "--no-sim"] if option is None else [small, option, zero, "--check"]
    code, out, cpu = run(*args)
    line = one_error_line(out, zero)
    assert code == 2 and what in line and "it is a character device, not a regular file" in line, out
    assert cpu < 1.0


def test_a_side_file_linked_to_dev_zero_is_refused(tmp_path):
    p = tmp_path / "part.nc"
    p.write_text(SMALL)
    (tmp_path / "part.camotics.json").symlink_to("/dev/zero")
    code, out, cpu = run(p, "--check")
    line = one_error_line(out, tmp_path / "part.camotics.json")
    assert code == 2 and "cannot read CAMotics project: it is a character device" in line and cpu < 1.0


@pytest.mark.parametrize("option,name,kind", [("--machine", "m.toml", "machine file"),
                                              ("--tool-table", "t.tbl", "tool table"),
                                              ("--stock", "s.camotics.json", "CAMotics project"),
                                              ("--stock", "s.stl", "mesh"),
                                              ("--design", "d.stl", "mesh")])
def test_an_input_over_its_kind_s_limit_is_refused_unread(tmp_path, small, option, name, kind):
    """Each kind of input has a byte limit (``inputs.MAX_BYTES``); a larger file is refused from
    its size, before a byte of it is read (here holes: they take no disk)."""
    big = sparse(tmp_path / name, inputs.MAX_BYTES[kind] + 1)
    code, out, cpu = run(small, option, big, "--check")
    line = one_error_line(out, big)
    assert code == 2 and f"limit on a {kind}" in line and "over the" in line, out
    assert cpu < 1.0
    # at the limit it is read (and then judged for what it holds)
    sparse(big, inputs.MAX_BYTES[kind]) if kind != "mesh" else None
    if kind != "mesh":
        code, out, _ = run(small, option, big, "--check")
        assert code == 2 and "limit on a" not in out


def test_a_huge_program_is_never_read_whole(tmp_path):
    """A 4 GB program of NUL bytes (a hole): refused at its first line, and the tool-comment scan
    before the interpreter reads two blocks of it, not 4 GB."""
    p = sparse(tmp_path / "huge.nc", 4 << 30)
    code, out, cpu = run(p, "--check", "--no-sim")
    assert code == 2 and "huge.nc:1: error: Binary data (NUL byte)" in out and cpu < 1.0, out


def test_the_tool_comment_scan_reads_blocks_and_stops_at_max_lines(tmp_path, monkeypatch):
    """The scan gives what it gave on the whole text, block by block (a description before the
    program's units read again in them, line numbers across blocks), and reads no line past
    --max-lines: no later line can run."""
    text = ("(T1 D=0.25 CR=0. - flat end mill)\n" + "G0 X1\n" * 50 + "G20\nT1 M6\n"
            + "G1 X2 F10\n" * 50 + "(T2 D=3 - ball end mill)\nT2 M6\nG1 X3\nM2\n")
    p = tmp_path / "c.nc"
    p.write_text(text)
    whole = toolcomments.read_tool_comments(text)
    monkeypatch.setattr(inputs, "BLOCK_BYTES", 64)
    blocks = list(inputs.text_blocks(p))
    assert len(blocks) > 10 and "".join(blocks) == text
    assert toolcomments.read_tool_comments(blocks) == whole
    assert whole[1].diameter_mm == pytest.approx(6.35) and whole[2].line == 104
    first = "".join(inputs.text_blocks(p, max_lines=52))
    assert first.count("\n") == 52 and 2 not in toolcomments.read_tool_comments(first)
    # a line longer than the interpreter takes ends the scan there
    p.write_bytes(b"(T3 D=2)\n" + b"G0" * 100_000 + b"\n(T4 D=2)\n")
    assert "".join(inputs.text_blocks(p, max_line_bytes=1 << 16)) == "(T3 D=2)\n"


# --------------------------------------------- item 12: signals on the table machine, rotary turns
def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with contextlib.suppress(OSError):
                if (d / "stat").read_text().rsplit(")", 1)[1].split()[1] == str(pid):
                    out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_sigterm_mid_simulation_on_the_table_machine_ends_the_run(tmp_path):
    """``G1 C3600`` on the 5-axis sample with --check outlived SIGTERM by minutes (the removal's
    booleans ran in the main thread, where no signal handler runs until they return): the command
    now only waits on its simulation workers, and ends with 130 at once, nothing written, no
    worker left."""
    p = tmp_path / "turn.nc"
    p.write_text("G21 G90\nT1 M6\nM3 S10000\nG0 X0 Y0 Z5\nG1 F100 C3600\nM2\n")
    proc = subprocess.Popen([sys.executable, "-m", "orthoglide_cam", str(p), "--machine", str(MACHINE_5AXIS),
                             "--check", "--json", str(tmp_path / "turn.json")], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        workers = []
        while not workers and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            workers = _children(proc.pid)
        assert workers, "the simulation never started its workers"
        time.sleep(3.0)                      # inside the removal
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        out, err = proc.communicate(timeout=30)
        waited = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and waited < 5.0, (proc.returncode, waited, err)
    assert err.strip().splitlines() == ["interrupted (SIGTERM): no output written"], err
    assert sorted(os.listdir(tmp_path)) == ["turn.nc"]
    time.sleep(0.5)
    assert not [w for w in workers if _alive(w)]


def test_the_removal_runs_no_boolean_in_the_main_thread(monkeypatch):
    """With workers, the unions and the subtraction from the stock both run in the worker
    processes: a boolean in the main thread (here made to fail) would hold a signal until it
    returns, for minutes on a turning table."""
    import manifold3d as mf
    from orthoglide_cam.sim import workers
    stock = workers.box_manifold([0, 0, 0], [10, 10, 10])
    pts = np.array([[x, y, z] for x in (2, 4) for y in (2, 4) for z in (8, 12)], float)
    job = (pts, np.array([0, len(pts)]), np.array([-1, -1, -1.0]), np.array([11, 11, 11.0]))
    expected, _ = workers.subtract_unions(stock, workers.union_hulls, [job], workers=1)

    def refused(*a, **k):
        raise AssertionError("a boolean in the main thread")
    monkeypatch.setattr(mf.Manifold, "batch_boolean", refused)
    part, peak = workers.subtract_unions(stock, workers.union_hulls, [job], workers=2)
    assert part.volume() == pytest.approx(expected.volume(), rel=1e-12) == pytest.approx(1000 - 8)
    assert peak > 0


def test_rotary_turns_count_against_max_arc_turns(tmp_path):
    """Full turns of a rotary axis are work per turn, as an arc's P turns are: beyond their first
    they count against --max-arc-turns, refused before any work."""
    p = tmp_path / "spin.nc"
    p.write_text("G21 G90\nT1 M6\nM3 S10000\nG0 X0 Y0 Z5\nG1 F100 C3600000\nM2\n")
    code, out, cpu = run(p, "--machine", MACHINE_5AXIS, "--check")
    line = one_error_line(out, f"{p}:5")
    assert code == 2 and "the rotary axes make 9,999 full turns beyond their first" in line
    assert "C 3,600,000 deg" in line and "(--max-arc-turns)" in line and cpu < 1.0
    m = interpret(p, JobOptions(machine=Machine.from_toml(MACHINE_5AXIS))).motions
    check_arc_turns(p, 9999, m)                 # at the limit: accepted
    with pytest.raises(OrthoglideError, match="9,999 full turns"):
        check_arc_turns(p, 9998, m)
    one = m.copy()
    one["end_abc"][:, 2] = np.minimum(one["end_abc"][:, 2], 720.0)      # C720: one turn beyond the first
    check_arc_turns(p, 1, one)
    with pytest.raises(OrthoglideError, match="1 full turns"):
        check_arc_turns(p, 0, one)


# -------------------------------------------------- item 13: option values bounded before the work
def test_cycle_repeats_count_against_max_lines(tmp_path):
    """``G81 ... L1000000`` made three million moves (3.7 GB) from one line: each repeat counts as
    a line run against --max-lines, checked before the first is made."""
    p = tmp_path / "holes.nc"
    p.write_text("G21 G90 G17\nG0 X0 Y0 Z5\nM3 S1000\nG91 G81 X0.01 Z-1 R1 F100 L1000000\nG90 G80\nM2\n")
    code, out, cpu = run(p, "--check", "--no-sim", "--max-lines", "100000")
    line = one_error_line(out, f"{p}:4")
    assert code == 2 and "Canned cycle G81 with L1000000 repeats would run 1,000,000 holes and pecks" in line
    assert "past the 100,000 lines" in line and "--max-lines" in line and cpu < 1.0
    # counted as lines: 6 lines and 9 more repeats fit in 15, not in 14
    p.write_text("G21 G90 G17\nG0 X0 Y0 Z5\nM3 S1000\nG91 G81 X1 Z-1 R1 F100 L10\nG90 G80\nM2\n")
    assert len(interpret(p, JobOptions(max_lines=15)).motions)
    with pytest.raises(GCodeError, match="see --max-lines"):
        interpret(p, JobOptions(max_lines=14))
    with pytest.raises(GCodeError, match="L10 repeats would run 10 holes") as e:
        interpret(p, JobOptions(max_lines=12))
    assert e.value.line == 4


def test_peck_counts_against_max_lines(tmp_path):
    """A G83 of a tiny Q pecks depth / Q times from one line."""
    p = tmp_path / "peck.nc"
    p.write_text("G21 G90 G17\nG0 X0 Y0 Z5\nM3 S1000\nG83 X1 Z-10 R1 Q0.0000001 F100\nG80\nM2\n")
    code, out, cpu = run(p, "--check", "--no-sim")
    line = one_error_line(out, f"{p}:4")
    assert code == 2 and "G83 with L1 repeats of 110,000,000 pecks each (Q1e-07)" in line
    assert "past the 10,000,000 lines" in line and cpu < 1.0


def _machine_file(tmp_path, **joints) -> Path:
    m = tmp_path / "m.toml"
    m.write_text("[joints]\n" + "".join(f"{k} = {v}\n" for k, v in joints.items()))
    return m


def test_a_high_rate_is_bounded_by_the_filter_samples(tmp_path):
    """``--rate 1e6`` on a sample reached 5 GB and a MemoryError after minutes: the jerk filter
    checks every moving sample each round. The samples are known from TOPP-RA's plan before it
    runs: refused when the stream would be written, retimed without the jerk limit (said) with
    --check."""
    p = tmp_path / "long.nc"
    p.write_text("G21 G90\nG0 X0 Y0 Z5\nM3 S1000\nG1 X50 F100\nM2\n")      # 30 s of motion
    code, out, cpu = run(p, "--rate", "1e6", "--no-sim")
    line = one_error_line(out, p)
    assert code == 2 and "samples at 1e+06 Hz, over the 20,000,000 samples the filter checks each round" in line
    assert "(--max-filter-samples)" in line and "lower --rate" in line and cpu < 1.0
    assert not list(tmp_path.glob("*.setpoints*"))
    code, out, cpu = run(p, "--rate", "1e6", "--no-sim", "--check")
    assert code == 0 and "JERK_LIMIT_NOT_APPLIED" in out and "(--max-filter-samples)" in out and cpu < 1.0
    code, out, _ = run(p, "--no-sim", "--check", "--max-filter-samples", "1000")
    assert code == 0 and "over the 1,000 samples" in out


def test_a_tiny_jerk_limit_is_bounded_by_the_filter_widths(tmp_path, small):
    """``jerk_mm_s3 = 1e-9``: the filter widens each stop-to-stop run by 2 a / j (2e13 s), which,
    not the motion, is the stream; counted before the filter."""
    m = _machine_file(tmp_path, jerk_mm_s3="1e-9")
    code, out, cpu = run(small, "--machine", m, "--no-sim")
    line = one_error_line(out, small)
    assert code == 2 and "the jerk filter widens its" in line and "(--max-stream-gb)" in line and cpu < 1.0
    code, out, cpu = run(small, "--machine", m, "--no-sim", "--check")
    assert code == 0 and "JERK_LIMIT_NOT_APPLIED" in out and cpu < 1.0


def test_a_tiny_acceleration_limit_is_bounded(tmp_path, small):
    """``acceleration_mm_s2 = 1e-6``: hours of stream from TOPP-RA's plan, refused (or, with
    --check, not jerk-limited) before the filter samples it."""
    m = _machine_file(tmp_path, acceleration_mm_s2="1e-6")
    code, out, cpu = run(small, "--machine", m, "--no-sim")
    line = one_error_line(out, small)
    assert code == 2 and "the program moves for 2.043e+04 s" in line and "(--max-filter-samples)" in line
    assert cpu < 1.0
    code, out, cpu = run(small, "--machine", m, "--no-sim", "--max-filter-samples", "1000000000",
                         "--max-stream-gb", "0.5")
    assert code == 2 and "the setpoint stream would be" in one_error_line(out, small) and cpu < 1.0
    code, out, cpu = run(small, "--machine", m, "--no-sim", "--check")
    assert code == 0 and "JERK_LIMIT_NOT_APPLIED" in out and cpu < 1.0


def test_the_filter_s_memory_does_not_grow_with_its_samples(small):
    """The sample indices are ranges, taken a chunk at a time (8 bytes a sample, all of them,
    were 1.4 GB at the stream bound), the same samples as before; the limit passes of one check
    are merged past ``MAX_OVER_ROWS`` rows, keeping each limit's extremes."""
    from orthoglide_cam.timing import jerk
    res = run_job(small, JobOptions(simulate=False, write_setpoints=False, rate_hz=5000))
    p, rate = res.plan, 5000.0
    n = int(np.ceil(p.cycle_time_s * rate - 1e-9)) + 1
    lo = np.maximum(np.floor(p.out_t0 * rate).astype(np.int64) - 3, 0)
    hi = np.minimum(np.ceil(p.out_t1 * rate).astype(np.int64) + 3, n - 1)
    every = np.unique(np.concatenate([np.arange(a, b + 1) for a, b in zip(lo, hi)]))
    np.testing.assert_array_equal(jerk.moving_samples(p, rate, n), every)
    lo_m, cum = jerk.moving_ranges(p, rate, n)
    np.testing.assert_array_equal(jerk._moving_slice(lo_m, cum, 5, 40), every[5:40])
    rows = np.column_stack([np.arange(3e6), np.arange(3e6) + 1, np.ones(3_000_000), np.linspace(1, 2, 3_000_000),
                            np.full(3_000_000, 3.0), np.full(3_000_000, np.nan)])
    rows[-1, 5] = 7.0
    c = jerk._compact_over(rows)
    assert len(c) == jerk.MAX_OVER_ROWS // 8 and c[:, 0].min() == 0 and c[:, 1].max() == 3e6
    assert c[:, 3].max() == 2.0 and np.nanmin(c[:, 5]) == 7.0


def test_a_huge_stock_is_refused_before_its_solid_is_built(small):
    """``--stock cylinder:z:1e10:10`` took 6 GB (a polygon of millions of sides, fine enough for
    the tolerance at that radius): stocks are bounded to +-1e6 mm, checked before the solid."""
    code, out, cpu = run(small, "--stock", "cylinder:z:1e10:10", "--check")
    line = one_error_line(out, small)
    assert code == 2 and "--stock cylinder:z:1e10:10" in line and "at most 1e+06" in line and cpu < 1.0
