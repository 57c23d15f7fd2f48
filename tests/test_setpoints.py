"""Setpoint streams: exact sampling, the three formats, chunking, atomic output, the printer."""
import json
import math
from functools import partial

import numpy as np
import pytest

from orthoglide_cam import canon
from orthoglide_cam.timing import plan
from orthoglide_cam.output import setpoints
from orthoglide_cam.timing import jerk as jerklib
from orthoglide_cam.machine import Machine
from motions import moves as _moves

moves = partial(_moves, feed=60.0)

M = Machine.default()


@pytest.fixture(scope="module")
def small_plan():
    r = moves([[0, 0, 0], [40, 0, 0]], kind=canon.RAPID)
    f = moves([[40, 0, 0], [40, 10, -5], [0, 10, -5], [0, 0, 0]])
    m = np.concatenate([r, f])
    m["line"] = [3, 4, 5, 6]
    return plan.plan(m, M)


def test_csv_header_exact_times_and_end(small_plan, tmp_path):
    p = small_plan
    path = tmp_path / "out.csv"
    meta = setpoints.write(p, path, rate_hz=1000)
    text = path.read_text()
    lines = text.splitlines()
    assert lines[0] == "t,rho1,rho2,rho3,line"
    rows = [r.split(",") for r in lines[1:]]
    assert len(rows) == meta["samples"] == setpoints.sample_count(p.cycle_time_s, 1000)
    # every t printed exactly k/1000 (no float drift), from 0 to the first sample past the end
    assert all(r[0] == f"{k / 1000:.3f}" for k, r in enumerate(rows))
    t_last = float(rows[-1][0])
    assert t_last >= p.cycle_time_s > t_last - 1e-3
    a = np.array([[float(x) for x in r] for r in rows])
    st = p.state(a[:, 0])
    assert np.allclose(a[:, 1:4], st.rho, atol=5e-7)
    assert set(a[:, 4].astype(int)) == {3, 4, 5, 6}
    assert np.all(np.diff(a[:, 4]) >= 0)          # the lines run in order here
    # the final sample holds the end position
    assert np.allclose(a[-1, 1:4], M.ik(M.to_machine(np.zeros((1, 3))))[0], atol=5e-7)


def test_extra_columns_are_the_derivatives(small_plan, tmp_path):
    path = tmp_path / "x.csv"
    setpoints.write(small_plan, path, extra_columns=True, rate_hz=2000)
    head = path.read_text().splitlines()[0].split(",")
    assert head[:5] == ["t", "rho1", "rho2", "rho3", "line"] and len(head) == 11
    a = np.loadtxt(path, delimiter=",", skiprows=1)
    v_num = np.gradient(a[:, 1:4], a[:, 0], axis=0)
    inner = slice(5, -5)
    assert np.allclose(a[inner, 5:8], v_num[inner], atol=0.02 * M.joint_velocity_mm_s[0])


def test_hal_stream(small_plan, tmp_path):
    path = tmp_path / "out.hal"
    meta = setpoints.write(small_plan, path, fmt="hal", rate_hz=1000, program_name="part.ngc")
    lines = path.read_text().splitlines()
    header = [x for x in lines if x.startswith("#")]
    body = [x for x in lines if not x.startswith("#")]
    assert any("1000 Hz" in h for h in header) and any(M.name in h for h in header)
    assert any("part.ngc" in h for h in header)
    assert len(body) == meta["samples"]
    assert all(len(x.split(" ")) == 3 for x in body)
    _, rho_csv, _ = setpoints.read(_csv(small_plan, tmp_path))
    assert np.allclose(np.loadtxt(path, comments="#"), rho_csv, atol=1e-9)


def _csv(p, tmp_path):
    path = tmp_path / "ref.csv"
    setpoints.write(p, path)
    return path


def test_npz_stream_and_chunking(small_plan, tmp_path):
    path = tmp_path / "out.npz"
    meta = setpoints.write(small_plan, path, fmt="npz", rate_hz=1000, chunk_samples=97)
    with np.load(path) as d:
        assert set(d.files) == {"t", "rho", "line", "metadata"}
        t, rho, line = d["t"], d["rho"], d["line"]
        md = json.loads(str(d["metadata"]))
    assert md["samples"] == len(t) == meta["samples"] and md["rate_hz"] == 1000
    assert rho.shape == (len(t), 3) and np.all(np.diff(t) > 0)
    assert np.allclose(np.diff(t), 1e-3, atol=1e-12) and t[0] == 0.0
    st = small_plan.state(t)
    assert np.allclose(rho, st.rho, atol=1e-12) and np.array_equal(line, st.line)
    # chunk size does not change the text output
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    setpoints.write(small_plan, a, chunk_samples=101)
    setpoints.write(small_plan, b, chunk_samples=1 << 20)
    assert a.read_bytes() == b.read_bytes()


@pytest.fixture(scope="module")
def small_jerk_plan(small_plan):
    return jerklib.plan(small_plan.toolpath.motions, M, toolpath=small_plan.toolpath, unlimited=small_plan,
                        rate_hz=1000.0)


def _same_file(a, b, fmt):
    if fmt == "npz":
        with np.load(a) as x, np.load(b) as y:
            assert x.files == y.files
            for k in x.files:
                assert np.array_equal(x[k], y[k]), k
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize("fmt", setpoints.FORMATS)
@pytest.mark.parametrize("kind, compiled", [("jerk", False), ("jerk", True), ("topp", True)])
def test_the_export_on_every_core_writes_the_same_file(small_plan, small_jerk_plan, tmp_path, monkeypatch, fmt,
                                                       kind, compiled):
    """Blocks of the stream computed and formatted on two cores: the numpy forms of a jerk-limited
    stream in forked workers (blocks of 8 x 50 samples), the compiled kernels of either stream in
    threads (a chunk of 50 each). The file is byte for byte the one the numpy forms write here."""
    p = small_jerk_plan if kind == "jerk" else small_plan
    assert setpoints.sample_count(p.cycle_time_s, 1000.0) > 8 * 50 * 2
    here, pool = tmp_path / f"here.{fmt}", tmp_path / f"pool.{fmt}"
    setpoints.write(p, here, fmt=fmt, chunk_samples=50, compiled=False)
    used = []
    with monkeypatch.context() as mp:
        mp.setattr(setpoints, "PARALLEL_EXPORT_SAMPLES", 0)
        mp.setattr(setpoints, "PARALLEL_THREADS_SAMPLES", 0)
        mp.setattr(setpoints, "cores", lambda: 2)
        for name in ("forked_map", "threaded_map"):
            real = getattr(setpoints, name)
            mp.setattr(setpoints, name, lambda *a, real=real, name=name: used.append((name, a[3])) or real(*a))
        setpoints.write(p, pool, fmt=fmt, chunk_samples=50, compiled=compiled)
    assert used == [("threaded_map" if compiled else "forked_map", 2)]
    _same_file(here, pool, fmt)


@pytest.mark.parametrize("fmt", setpoints.FORMATS)
def test_the_compiled_export_writes_the_numpy_forms_bytes(small_plan, small_jerk_plan, tmp_path, fmt):
    """One core, chunks of 97 samples: the compiled kernels' file is the numpy forms' file, for
    TOPP-RA's stream and the jerk-limited one, extra CSV columns included."""
    for p in (small_plan, small_jerk_plan):
        for extra in ((False, True) if fmt == "csv" else (False,)):
            a, b = tmp_path / f"numpy.{fmt}", tmp_path / f"compiled.{fmt}"
            setpoints.write(p, a, fmt=fmt, chunk_samples=97, compiled=False, extra_columns=extra)
            setpoints.write(p, b, fmt=fmt, chunk_samples=97, compiled=True, extra_columns=extra)
            _same_file(a, b, fmt)
    with pytest.raises(ValueError):
        setpoints.write(small_plan, tmp_path / "x.csv", compiled="yes")


def test_the_stream_kernels_give_the_numpy_forms_samples_at_times_in_any_order(small_plan, small_jerk_plan):
    """The kernels search the runs, intervals and line marks on from the last sample's (the
    export's times come in order); times backwards, shuffled and repeated give the numpy forms'
    positions and lines to the bit too."""
    rng = np.random.default_rng(3)
    # 40 square turns (each a stop: 40 runs) on 4 lines each: the searches step and bisect
    pts = [[0, 0, 0]] + [[5.0 * ((k + 1) // 2), 5.0 * (k // 2), -0.1 * k] for k in range(40)]
    m = moves(pts)
    m["line"] = np.arange(len(m)) // 4 + 10
    zigzag = jerklib.plan(m, M, rate_hz=1000.0)
    assert len(zigzag.T) > 16
    for p in (small_plan, small_jerk_plan, zigzag, zigzag.raw):
        t = np.linspace(0.0, p.cycle_time_s, 4001)
        for order in (t, t[::-1], rng.permutation(t), np.repeat(t[::50], 3)):
            rho_c, line_c = p.joint_positions(order, compiled=True)
            rho_n, line_n = p.joint_positions(order, compiled=False)
            assert np.array_equal(rho_c, rho_n) and np.array_equal(line_c, line_n)


def test_other_rates_are_exact(small_plan, tmp_path):
    for rate, dec in ((4000, 5), (250, 3), (3000, 9)):
        assert setpoints.time_decimals(rate) == dec
    path = tmp_path / "r.csv"
    setpoints.write(small_plan, path, rate_hz=4000)
    t = [r.split(",")[0] for r in path.read_text().splitlines()[1:]]
    assert t[:4] == ["0.00000", "0.00025", "0.00050", "0.00075"]
    assert t[-1] == f"{(len(t) - 1) / 4000:.5f}"


def test_failed_write_leaves_nothing_and_keeps_the_old_file(small_plan, tmp_path):
    for fmt in setpoints.FORMATS:
        path = tmp_path / f"keep.{fmt}"
        path.write_bytes(b"previous good output")

        def boom(done, total):
            if done > 0:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            setpoints.write(small_plan, path, fmt=fmt, chunk_samples=50, progress=boom)
        assert path.read_bytes() == b"previous good output"
        assert [x.name for x in tmp_path.iterdir() if x.name.startswith(".")] == []
        fresh = tmp_path / f"new.{fmt}"
        with pytest.raises(KeyboardInterrupt):
            setpoints.write(small_plan, fresh, fmt=fmt, chunk_samples=50, progress=boom)
        assert not fresh.exists()


def test_progress_reaches_total(small_plan, tmp_path):
    seen = []
    setpoints.write(small_plan, tmp_path / "p.csv", chunk_samples=100,
                    progress=lambda d, n: seen.append((d, n)))
    assert seen[-1][0] == seen[-1][1] and len(seen) > 3


def test_bad_arguments(small_plan, tmp_path):
    with pytest.raises(ValueError):
        setpoints.write(small_plan, tmp_path / "x", fmt="xml")
    with pytest.raises(ValueError):
        setpoints.write(small_plan, tmp_path / "x", rate_hz=0)


@pytest.mark.parametrize("compiled", [False, True])
def test_fixed_point_printer_matches_python_formatting(compiled):
    rng = np.random.default_rng(1)
    v = np.concatenate([rng.uniform(-1000, 1000, 2000), [0.0, -0.0, 1e-9, -1e-9, 0.5e-6, 999.9999996,
                                                         -5e-7, 123456.25]])
    i = rng.integers(-10 ** 6, 10 ** 6, len(v))
    out = setpoints.format_rows([v, v, i], [6, 2, 0], compiled=compiled).decode().splitlines()
    for k, row in enumerate(out):
        a, b, c = row.split(",")
        assert float(a) == pytest.approx(float(f"{v[k]:.6f}"), abs=1.1e-6)
        assert a == f"{v[k]:.6f}".replace("-0.000000", "0.000000")
        assert b == f"{v[k]:.2f}".replace("-0.00", "0.00")
        assert c == str(i[k])


@pytest.mark.parametrize("rows_per_layout", [1, 10 ** 9])   # block by block; through the mask
def test_fixed_point_printer_both_ways_match_python(monkeypatch, rows_per_layout):
    """Columns whose digit count and sign change now and then (a joint crossing 100 mm and 0, the
    line number passing 9, 99, 999), printed both ways, equal Python's formatting."""
    monkeypatch.setattr(setpoints, "_ROWS_PER_LAYOUT", rows_per_layout)
    v = np.r_[np.linspace(99.9999, 100.0001, 400), np.linspace(0.002, -0.002, 300),
              [-0.0000004, 4294.967295, 4294.967296, 1e7 + 0.5e-6]]
    line = np.r_[np.arange(5, 1005), np.arange(1e5 - 3, 1e5 + 3)][:len(v)].astype(np.int64)
    t = np.arange(len(v), dtype=np.int64) * 997      # scaled by 10**3
    out = setpoints.format_rows([t, v, line], [3, 6, 0]).decode().splitlines()
    want = [f"{a / 1000:.3f},{b:.6f},{c}".replace("-0.000000", "0.000000")
            for a, b, c in zip(t, v, line)]
    assert out == want


def test_the_compiled_printer_prints_the_numpy_printers_bytes():
    """``format_kernel.rows`` against the numpy printer, both of its ways: every decimal count
    0..12, signs, zeros, values whose rounding carries into a new digit, integers up to 18
    digits, one column and several, both separators. (A column of small values at 10 or more
    decimals used to stop the numpy printer: it divided 32-bit integers by 10**decimals.)"""
    rng = np.random.default_rng(7)
    n = 3000
    cols = [rng.uniform(-1e4, 1e4, n), rng.normal(0, 1e-3, n), np.round(rng.uniform(-1, 1, n), 3),
            rng.choice([0.0, -0.0, 9.9999995, -9.9999995, 99.5, 1e-13, -4e-7, 5e5], n),
            rng.integers(-10 ** 18, 10 ** 18, n), rng.integers(0, 10, n)]
    for decimals in range(13):
        for sep in (b",", b" "):
            for k in (1, len(cols)):
                c, d = cols[:k], [decimals] * k
                want = setpoints.format_rows(c, d, sep=sep)
                assert setpoints.format_rows(c, d, sep=sep, compiled=True) == want
    for rows_per_layout in (1, 10 ** 9):
        setpoints._ROWS_PER_LAYOUT, keep = rows_per_layout, setpoints._ROWS_PER_LAYOUT
        try:
            assert setpoints.format_rows(cols, [7, 7, 3, 9, 0, 0], compiled=True) == \
                setpoints.format_rows(cols, [7, 7, 3, 9, 0, 0])
        finally:
            setpoints._ROWS_PER_LAYOUT = keep
    assert setpoints.format_rows([np.zeros(0)], [3], compiled=True) == b""
    small = [np.array([1e-4, -3e-5, 0.0])]
    for compiled in (False, True):
        assert setpoints.format_rows(small, [12], compiled=compiled) == b"0.000100000000\n-0.000030000000\n0.000000000000\n"


def test_finite_difference_ratios():
    t = np.arange(0, 1, 1e-3)
    rho = np.c_[500 * t ** 2, 100 * t, np.zeros_like(t)]      # a = 1000, v <= 1000
    r = setpoints.finite_difference_ratios(rho, 1000, M)
    assert math.isclose(r["joint_acceleration_ratio"][0], 1000 / M.joint_acceleration_mm_s2[0], rel_tol=1e-6)
    assert math.isclose(r["peak_joint_velocity_ratio"], 999 / M.joint_velocity_mm_s[0], rel_tol=1e-3)


def test_fixed_point_printer_uniform_width_columns():
    v = np.linspace(126.795, 383.788, 1000)          # every value has three integer digits
    w = -np.linspace(1.5, 9.5, 1000)                 # one digit, all negative
    out = setpoints.format_rows([v, w], [6, 3], sep=b" ").decode().splitlines()
    assert out == [f"{a:.6f} {b:.3f}" for a, b in zip(v, w)]


def test_topp_ra_stream_has_a_bang_bang_jerk(small_plan, tmp_path):
    """TOPP-RA's stream (--no-jerk-limit): accelerations constant per grid interval jump by up to
    2 a_max between samples, so the third difference is of order 2 a_max x rate."""
    path = tmp_path / "out.npz"
    setpoints.write(small_plan, path, fmt="npz", rate_hz=1000)
    with np.load(path) as z:
        rho = z["rho"]
    direct = np.abs(np.diff(rho, 3, axis=0)).max(axis=0) * 1e9
    assert 1e6 < direct.max() <= 2.01 * M.joint_acceleration_mm_s2.max() * 1000


def test_a_jerk_limit_is_honoured_and_the_stream_checked(tmp_path):
    """With joints.jerk_mm_s3 the job plans jerk-limited and checks the written stream against
    every limit (STREAM_WITHIN_LIMITS); the file's third differences stay within the limit."""
    from dataclasses import replace
    from orthoglide_cam.job import JobOptions, run_job
    prog = tmp_path / "p.nc"
    prog.write_text("G21 G90 G0 X0 Y0 Z0\nG1 X40 F3000\nY20\nX0\nM2\n")
    for jerk in (2e5, 1e6):
        m = replace(M, joint_jerk_mm_s3=np.full(3, jerk))
        res = run_job(prog, JobOptions(machine=m, write_setpoints=True, simulate=False, fmt="csv",
                                       out_dir=tmp_path))
        [f] = [f for f in res.findings if f.code.startswith("STREAM")]
        assert f.code == "STREAM_WITHIN_LIMITS" and f.severity == "info", f
        assert "jerk" in f.message and "without the jerk limit" in f.message
        _, rho, _ = setpoints.read(res.outputs["setpoints"])
        r = setpoints.finite_difference_ratios(rho, m.servo_rate_hz, m)
        assert r["peak_joint_jerk_ratio"] <= 1.01 and r["peak_joint_acceleration_ratio"] <= 1.01
        assert res.plan.cycle_time_s > res.plan.cycle_time_s_without_jerk_limit
    # --no-jerk-limit: TOPP-RA's stream, no jerk finding about our own output
    res = run_job(prog, JobOptions(machine=M, write_setpoints=False, simulate=False, jerk_limit=False))
    assert not [f for f in res.findings if f.code.startswith(("JERK", "STREAM"))]
    assert not isinstance(res.plan, jerklib.JerkLimitedPlan)


def test_the_default_stream_is_jerk_limited_at_an_assumed_limit_that_says_so(tmp_path):
    """No joints.jerk_mm_s3 in the machine file: the stream still honours a jerk limit, the
    assumed 50 x the acceleration per second, and every place that shows it says it is assumed
    (the finding, the summary, the JSON, the CSV/HAL header and the NPZ metadata); with
    --no-jerk-limit the command writes TOPP-RA's stream, whose third differences pass it."""
    import json
    from click.testing import CliRunner
    from orthoglide_cam.cli import main
    prog = tmp_path / "p.nc"
    prog.write_text("G21 G90 G0 X0 Y0 Z0\nG1 X40 F3000\nY20\nG0 X-30 Y-30 Z20\nM2\n")
    assert M.jerk_assumed and np.allclose(M.jerk_limit_mm_s3, 50 * M.joint_acceleration_mm_s2)
    runner = CliRunner()
    ratios = {}
    for fmt in ("csv", "hal", "npz"):
        out = tmp_path / fmt
        r = runner.invoke(main, [str(prog), "--no-sim", "--format", fmt, "-o", str(out),
                                 "--json", str(tmp_path / f"{fmt}.json")])
        assert r.exit_code == 0, r.output
        assert "jerk limited to 5e+05 mm/s^3 (assumed)" in r.output
        rep = json.loads((tmp_path / f"{fmt}.json").read_text())
        assert rep["machine"]["jerk_limit_assumed"] is True
        assert rep["machine"]["joint_jerk_mm_s3"] == [5e5] * 3
        [f] = [f for f in rep["findings"] if f["code"] == "STREAM_WITHIN_LIMITS"]
        assert "ASSUMED: 50 x the acceleration limit per second" in f["message"]
        assert rep["motion"]["peak_joint_jerk_ratio"] <= 1.0
        sp = out / f"p.nc.setpoints.{fmt}"
        if fmt == "npz":
            with np.load(sp) as d:
                meta = json.loads(str(d["metadata"]))
            assert meta["joint_jerk_mm_s3"] == [5e5] * 3 and meta["jerk_limit_assumed"] is True
        elif fmt == "hal":
            head = [ln for ln in sp.read_text().splitlines() if ln.startswith("#")]
            assert any("jerk limit 500000, 500000, 500000 mm/s^3 ASSUMED" in ln for ln in head), head
        _, rho, _ = setpoints.read(sp)
        ratios[fmt] = setpoints.finite_difference_ratios(rho, M.servo_rate_hz, M)
        assert ratios[fmt]["peak_joint_jerk_ratio"] <= 1.01, ratios[fmt]
        assert ratios[fmt]["peak_joint_acceleration_ratio"] <= 1.01
        assert ratios[fmt]["peak_joint_velocity_ratio"] <= 1.005
    out = tmp_path / "topp"
    r = runner.invoke(main, [str(prog), "--no-sim", "--no-jerk-limit", "-o", str(out), "--json",
                             str(tmp_path / "t.json")])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "t.json").read_text())
    assert rep["machine"]["joint_jerk_mm_s3"] is None and rep["motion"]["peak_joint_jerk_ratio"] is None
    assert "STREAM_WITHIN_LIMITS" not in {f["code"] for f in rep["findings"]}
    _, rho, _ = setpoints.read(out / "p.nc.setpoints.csv")
    topp = setpoints.finite_difference_ratios(rho, M.servo_rate_hz, M)
    assert topp["peak_joint_jerk_ratio"] > 10, topp      # bang-bang acceleration: jerk ~ 2 a rate
    assert rep["motion"]["cycle_time_s"] < json.loads((tmp_path / "csv.json").read_text())["motion"]["cycle_time_s"]


def test_an_assumed_jerk_limit_not_met_is_a_warning_and_a_stated_one_an_error(tmp_path, monkeypatch):
    """When the jerk-limited timing does not converge (injected: the stream check reports every
    sample 50 % over the jerk limit), an assumed jerk limit gives the warning JERK_LIMIT_NOT_MET and
    TOPP-RA's stream, within every limit that was stated; the machine file's own jerk limit gives
    the error STREAM_OVER_LIMITS and no setpoint file."""
    from dataclasses import replace
    from orthoglide_cam.job import JobOptions, run_job
    prog = tmp_path / "p.nc"
    prog.write_text("G21 G90 G0 X0 Y0 Z0\nG1 X40 F3000\nY20\nX0\nM2\n")
    real = jerklib.check_stream

    def over_the_jerk_limit(p, *a, **k):
        chk = real(p, *a, **k)
        chk["jerk"] = np.maximum(chk["jerk"], 1.5)
        # over the whole path at 20 mm/s: each round caps the raw speed further below the feed
        chk["over"] = np.vstack([chk["over"], [[0.0, p.toolpath.s0[-1], 20.0, 1.5, 3, np.nan]]])
        return chk
    monkeypatch.setattr(jerklib, "check_stream", over_the_jerk_limit)
    res = run_job(prog, JobOptions(machine=M, simulate=False, out_dir=tmp_path / "a"))
    codes = ("STREAM_WITHIN_LIMITS", "STREAM_OVER_LIMITS", "JERK_LIMIT_NOT_MET")
    [f] = [f for f in res.findings if f.code in codes]
    assert (f.code, f.severity) == ("JERK_LIMIT_NOT_MET", "warning"), f
    assert "ASSUMED" in f.message and "TOPP-RA" in f.message
    assert res.ok and not isinstance(res.plan, jerklib.JerkLimitedPlan) and not res.jerk_limited
    # TOPP-RA's plan at the full limits, not the capped one the last attempt filtered
    assert f", {res.plan.cycle_time_s:.2f} s without the jerk limit" in f.message
    assert res.plan.peak_feed_ratio > 0.999
    _, rho, _ = setpoints.read(res.outputs["setpoints"])
    r = setpoints.finite_difference_ratios(rho, M.servo_rate_hz, M)
    assert r["peak_joint_velocity_ratio"] <= 1.005 and r["peak_joint_acceleration_ratio"] <= 1.01
    stated = replace(M, joint_jerk_mm_s3=M.jerk_limit_mm_s3)
    res = run_job(prog, JobOptions(machine=stated, simulate=False, out_dir=tmp_path / "b"))
    [f] = [f for f in res.findings if f.code in codes]
    assert (f.code, f.severity) == ("STREAM_OVER_LIMITS", "error"), f
    assert not res.ok and "setpoints" not in res.outputs
    assert not (tmp_path / "b" / "p.nc.setpoints.csv").exists()


def test_the_export_threads_give_the_blocks_in_order_and_stop_when_left():
    """``processes.threaded_map``: results in the items' order whatever order the threads finish
    in (with more items than it keeps ahead), at most two results a thread computed ahead of the
    one taken, nothing more once the loop is left, and a block's error raised to the writer."""
    import time
    from orthoglide_cam.processes import threaded_map
    seen = []

    def fn(ctx, item):
        time.sleep(0.0005 * ((item * 7) % 5))          # finish out of order
        if item == ctx:
            raise RuntimeError(f"block {item}")
        seen.append(item)
        return item
    assert list(threaded_map(fn, -1, range(40), 2)) == list(range(40))
    assert sorted(seen) == list(range(40))
    seen.clear()
    g = threaded_map(fn, -1, range(1000), 2)
    assert [next(g) for _ in range(3)] == [0, 1, 2]
    g.close()
    assert len(seen) <= 3 + 2 * 2
    with pytest.raises(RuntimeError, match="block 5"):
        list(threaded_map(fn, 5, range(20), 2))
    assert list(threaded_map(fn, -1, range(3), 1)) == [0, 1, 2]
