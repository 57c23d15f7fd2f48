"""The one reach check: findings and figures from one pass, and everyone reading that pass (the
job's decision to retime, the planner's guard, the summary, the JSON, the HTML report)."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from orthoglide_cam import canon, gcode
from orthoglide_cam.checks import reach
from orthoglide_cam.output import setpoints
from orthoglide_cam import kinematics as kin
from orthoglide_cam.timing import plan as planning
from orthoglide_cam.report import job_report as rep
from orthoglide_cam.cli import main
from orthoglide_cam.errors import UnreachableError
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine

ROOT = Path(__file__).resolve().parents[1]
M = Machine.default()


def path_moves(points, kind=canon.FEED, tool=1, first_line=1):
    """Motions along a polyline of tool-tip points (program frame, mm)."""
    p = np.asarray(points, float)
    m = canon.empty(len(p) - 1)
    m["kind"], m["start"], m["end"] = kind, p[:-1], p[1:]
    m["spindle_rpm"], m["tool"] = 10000.0, tool
    m["line"] = np.arange(len(m)) + first_line
    m["feed_mm_s"] = np.where(kind == canon.RAPID, np.nan, 10.0)
    return m


def codes(findings):
    return sorted({f.code for f in findings})


def test_line_and_arc_bulge():
    clean = path_moves([[0, 0, 10], [50, 0, -20], [-50, 40, -20]])
    r = reach.check(clean, M)
    assert r.findings == [] and r.inside and r.motions_outside == 0 and r.first_outside is None
    line = path_moves([[0, 0, 0], [150, 0, 0], [0, 0, 0]], first_line=7)
    r = reach.check(line, M)
    assert codes(r.findings) == ["OUT_OF_WORKSPACE"] and r.findings[0].line == 7 and len(r.findings) == 2
    assert not r.inside and r.motions_outside == 2 and r.first_outside.line == 7
    # an arc whose end points are inside but whose middle bulges 3.08 mm past +X
    arc = canon.empty(1)
    arc["kind"], arc["plane"], arc["turns"], arc["line"] = canon.ARC, 17, 1, 12
    arc["start"], arc["end"], arc["center"] = [95, -40, 0], [95, 40, 0], [0, 0, 0]
    r = reach.check(arc, M)
    f = r.findings
    assert [x.line for x in f] == [12] and kin.REASON_TEXT[kin.OUTSIDE_CUBE] in f[0].message
    over = float(f[0].message.split("by ")[1].split(" mm")[0])
    bulge = math.hypot(95, 40) - (M.cube_max[0] - M.cube_centre[0])
    assert 0 < over <= bulge + 1e-6
    # the figures come from the same points: the deepest point is the arc's middle, within a chord
    assert r.min_margin_mm == pytest.approx(-bulge, abs=1e-3)
    assert r.where["min_margin_mm"].line == 12
    assert r.where["min_margin_mm"].program_mm[1] == pytest.approx(0.0, abs=0.5)
    # the same arc clockwise goes the long way round, through -X
    arc["turns"] = -1
    assert codes(reach.check(arc, M).findings) == ["OUT_OF_WORKSPACE"]


def test_gauge_length_moves_the_controlled_point():
    top = M.cube_max[2] - M.cube_centre[2]
    p = path_moves([[0, 0, top - 10], [10, 0, top - 10]])
    assert reach.check(p, M).inside
    r = reach.check(p, M, gauge_lengths={1: 15.0})
    assert codes(r.findings) == ["OUT_OF_WORKSPACE"] and r.min_margin_mm == pytest.approx(-5.0)


def test_figures_are_the_extremes_over_the_path():
    """psi, kappa and the margin against a dense brute-force evaluation of the same path: the
    pass's points are a subset of it, so its figures lie within the brute-force range and agree to
    the 0.5 mm spacing."""
    pts = [[-60, -50, -30], [40, -20, 10], [40, 60, 50], [-80, 30, -60]]
    r = reach.check(path_moves(pts), M)
    dense = np.concatenate([np.linspace(a, b, 20001) for a, b in zip(pts[:-1], pts[1:])])
    P = M.to_machine(dense, 0.0)
    psi = M.velocity_factors(P)
    margin = M.cube_margin(P)
    assert r.inside and r.points >= sum(np.linalg.norm(np.subtract(b, a)) / 0.5 for a, b in zip(pts[:-1], pts[1:]))
    assert r.psi_min == pytest.approx(psi[:, 2].min(), abs=2e-3) and r.psi_min >= psi[:, 2].min() - 1e-12
    assert r.psi_max == pytest.approx(psi[:, 0].max(), abs=2e-3) and r.psi_max <= psi[:, 0].max() + 1e-12
    assert r.kappa_max == pytest.approx((psi[:, 0] / psi[:, 2]).max(), abs=2e-3)
    assert r.min_margin_mm == pytest.approx(margin.min(), abs=0.5)
    w = r.where["psi_max"]
    assert M.velocity_factors(np.array([w.machine_mm]))[0, 0] == pytest.approx(r.psi_max)
    assert np.allclose(M.to_machine(np.array([w.program_mm]), 0.0), w.machine_mm)


def test_chunks_say_the_same():
    """Chunked checking (bounded memory on huge programs) gives the same findings, figures and
    drawing."""
    prog = gcode.interpret(ROOT / "samples" / "leaves-workspace.nc")
    whole = reach.check(prog.motions, M, files=prog.files)
    assert len(whole.findings) == 6 and all(f.code == "OUT_OF_WORKSPACE" for f in whole.findings)
    for chunk in (1, 2, 3, 5):
        part = reach.check(prog.motions, M, files=prog.files, chunk_motions=chunk)
        assert [str(f) for f in part.findings] == [str(f) for f in whole.findings]
        assert part.to_json() == whole.to_json()
        assert np.array_equal(part.pieces_mm, whole.pieces_mm)
        assert np.array_equal(part.piece_outside, whole.piece_outside)


def test_no_motion_is_inside_with_no_figures():
    r = reach.check(canon.empty(0), M)
    assert r.inside and r.findings == [] and r.min_margin_mm is None and r.psi_min is None
    assert r.to_json()["first_outside"] is None


def test_many_offending_motions_are_counted_once_named_fifty_times():
    zig = [[0, 0, 0]] + [[150 if i % 2 else 0, i, 0] for i in range(1, 121)]
    r = reach.check(path_moves(zig), M)
    named = [f for f in r.findings if f.line is not None]
    assert len(named) == reach.MAX_FINDINGS and r.motions_outside == 120
    assert r.findings[-1].line is None and "70 more motions" in r.findings[-1].message


def test_planner_reads_the_reach_result():
    """The planner's domain guard is the reach result: given one that says a point is outside the
    IK domain it refuses, naming that line, without sampling the path itself."""
    m = path_moves([[0, 0, 0], [10, 0, 0], [20, 0, 0]], first_line=4)
    ok = reach.check(m, M)
    fake = reach.Reach(inside=False, flags_met=kin.OUTSIDE_IK_DOMAIN,
                       first_by_flag={kin.OUTSIDE_IK_DOMAIN: reach.Where(5, None, (1, 2, 3), (4, 5, 6))})
    with pytest.raises(UnreachableError) as e:
        planning.plan(m, M, reach=fake)
    assert e.value.line == 5 and "[4. 5. 6.]" in e.value.message
    assert planning.plan(m, M, reach=ok).cycle_time_s > 0


def test_job_plans_on_the_reach_result_and_json_reads_it():
    res = run_job(ROOT / "samples" / "leaves-workspace.nc", JobOptions(write_setpoints=False, simulate=False))
    assert res.reach is not None and not res.reach.inside and res.plan is None
    assert "NOT_PLANNED" in {f.code for f in res.findings}
    assert [f for f in res.findings if f.code == "OUT_OF_WORKSPACE"] == res.reach.findings
    assert rep.build_json(res)["workspace"] == res.reach.to_json()
    clean = run_job(ROOT / "samples" / "engrave.nc", JobOptions(write_setpoints=False, simulate=False))
    assert clean.reach.inside and clean.plan is not None
    assert rep.build_json(clean)["workspace"] == clean.reach.to_json()


def _numbers(text):
    return [float(v) for v in re.findall(r"-?\d+\.\d+", text)]


def test_out_of_workspace_program_says_outside_everywhere(tmp_path):
    """#12 defect 3: the summary, the JSON and the HTML report of one out-of-workspace program all
    say outside, with the same figures (to each one's printed precision)."""
    js, html = tmp_path / "r.json", tmp_path / "r.html"
    r = CliRunner().invoke(main, [str(ROOT / "samples" / "leaves-workspace.nc"), "--check", "--no-sim",
                                  "--json", str(js), "--report", str(html)], catch_exceptions=False)
    assert r.exit_code == 1
    ws = json.loads(js.read_text())["workspace"]
    assert ws["inside"] is False and ws["motions_outside"] == 6 and ws["first_outside"]["line"] == 7
    for key in ("min_margin_mm", "psi_min", "psi_max", "kappa_max"):
        assert ws[key] is not None
    assert ws["min_margin_mm"] == pytest.approx(-15.0)
    # the summary
    outside = [ln for ln in r.output.splitlines() if "OUTSIDE the workspace" in ln]
    assert len(outside) == 1 and "6 motion(s)" in outside[0] and "line 7" in outside[0]
    assert _numbers(outside[0])[-1] == pytest.approx(-ws["min_margin_mm"], abs=0.05)
    psi_line = next(ln for ln in r.output.splitlines() if "psi met" in ln)
    assert _numbers(psi_line) == pytest.approx([ws["psi_min"], ws["psi_max"], ws["kappa_max"],
                                                ws["min_margin_mm"]], abs=5e-3)
    # the HTML report
    text = html.read_text()
    row = re.search(r"<td>workspace</td><td>([^<]*)</td>", text).group(1)
    assert row.startswith("OUTSIDE") and "6 motion(s)" in row and "line 7" in row
    cells = {k: re.search(rf"<td>{k}</td><td>([^<]*)</td>", text).group(1)
             for k in ("psi met", "kappa max", "closest approach to the cube faces")}
    assert _numbers(cells["psi met"]) == pytest.approx([ws["psi_min"], ws["psi_max"]], abs=5e-4)
    assert _numbers(cells["kappa max"]) == pytest.approx([ws["kappa_max"]], abs=5e-4)
    assert _numbers(cells["closest approach to the cube faces"]) == pytest.approx([ws["min_margin_mm"]], abs=5e-3)
    assert "OUT_OF_WORKSPACE" in text


# ------------------------------------------------------------------------ placement advice (#12 defect 7)
def _advice(res):
    found = [f for f in res.findings if f.code == "PLACEMENT_ADVICE"]
    assert len(found) == 1 and found[0].severity == "info"
    return found[0].message


def _origin_in(message):
    return tuple(float(v) for v in re.search(r"program zero at machine \(([^)]*)\) mm", message).group(1).split(","))


# a facing pass 160 mm long that runs 20 mm past the cube's +X face with program zero at the
# cube centre, and fits elsewhere
OVERRUN = ("G21 G17 G90 G94\nT1 M6\nS10000 M3\nG0 Z10\nG0 X-40 Y-20\nG1 Z-0.5 F400\n"
           "G1 X120 F1200\nG1 Y-10\nG1 X-40\nG0 Z10\nM5\nM2\n")


def test_a_program_that_fits_elsewhere_is_told_where_and_then_runs_clean(tmp_path):
    part = tmp_path / "overrun.nc"
    part.write_text(OVERRUN)
    centre = tuple(M.cube_centre)           # program zero stated: the error is a fact
    res = run_job(part, JobOptions(write_setpoints=False, simulate=False, origin=centre))
    assert not res.ok and "OUT_OF_WORKSPACE" in {f.code for f in res.findings}
    msg = _advice(res)
    assert "--origin auto" in msg and "fit the cube and every joint stays in its stroke" in msg
    origin = _origin_in(msg)
    again = run_job(part, JobOptions(write_setpoints=False, simulate=False, origin=origin))
    assert again.ok and again.reach.inside and again.plan is not None
    assert not [f for f in again.findings if f.code == "PLACEMENT_ADVICE"]
    auto = run_job(part, JobOptions(write_setpoints=False, simulate=False, origin="auto"))
    assert auto.ok and np.allclose(auto.machine.program_origin, origin, atol=5e-4)


def test_an_unstated_program_zero_is_no_ground_for_an_error(tmp_path):
    """Neither --origin nor the machine file says where program zero is: the cube centre is our
    default, so a program that leaves the cube there but fits elsewhere is placed where it fits
    (as --origin auto would), planned and streamed, with an ORIGIN_ASSUMED warning that names the
    line and the placement; the JSON and the summary give that origin."""
    part = tmp_path / "overrun.nc"
    part.write_text(OVERRUN)
    res = run_job(part, JobOptions(write_setpoints=False, simulate=False))
    assert res.ok and res.reach.inside and res.plan is not None
    (w,) = [f for f in res.findings if f.code == "ORIGIN_ASSUMED"]
    assert w.severity == "warning" and w.line == 7 and "OUT_OF_WORKSPACE" in w.message
    auto = run_job(part, JobOptions(write_setpoints=False, simulate=False, origin="auto"))
    assert np.allclose(res.machine.program_origin, auto.machine.program_origin)
    assert _origin_in(w.message) == pytest.approx(tuple(auto.machine.program_origin), abs=5e-4)
    assert rep.build_json(res)["machine"]["origin_mm"] == pytest.approx(list(auto.machine.program_origin))
    assert "ORIGIN_ASSUMED" in res.origin_note
    assert not [f for f in res.findings if f.code in ("OUT_OF_WORKSPACE", "PLACEMENT_ADVICE")]
    # the stream holds for the part fixtured there only: its header and metadata say so
    for fmt in ("csv", "hal", "npz"):
        out = tmp_path / fmt
        streamed = run_job(part, JobOptions(simulate=False, fmt=fmt, out_dir=str(out)))
        (f,) = out.iterdir()
        if fmt == "npz":
            meta = json.loads(np.load(f)["metadata"].item())
            assert meta["origin_assumed"] is True
            assert meta["origin_mm"] == pytest.approx(list(streamed.machine.program_origin))
        else:
            head = [ln for ln in f.read_text().splitlines()[:8] if ln.startswith("# program zero ASSUMED")]
            assert len(head) == 1 and "ORIGIN_ASSUMED" in head[0]
            assert _origin_in(head[0].replace("ASSUMED at", "at")) == pytest.approx(
                tuple(streamed.machine.program_origin), abs=5e-4)
            t, rho, _ = setpoints.read(f)
            assert len(rho) > 100
    # stated in the machine file, the same origin is a fact again
    mfile = tmp_path / "m.toml"
    mfile.write_text("[program]\norigin_mm = [%s]\n" % ", ".join(map(str, M.cube_centre)))
    stated = run_job(part, JobOptions(machine=Machine.from_toml(mfile), write_setpoints=False,
                                      simulate=False))
    assert not stated.ok and "ORIGIN_ASSUMED" not in {f.code for f in stated.findings}
    # a program that fits nowhere keeps its error
    wide = run_job(ROOT / "samples" / "leaves-workspace.nc", JobOptions(write_setpoints=False, simulate=False))
    assert not wide.ok and "ORIGIN_ASSUMED" not in {f.code for f in wide.findings}


def test_a_guessed_stock_does_not_keep_a_program_from_its_placement(tmp_path):
    """A 194 mm pass fits the 200 mm cube, its guessed stock (5 mm margins) does not:
    the guess must not make the placement fail and the path's error stay; the program is placed
    for its path, and the guessed stock's overhang is the warning it always is."""
    part = tmp_path / "long.nc"
    part.write_text("G21 G90\nT1 M6\nM3 S10000\nG0 Z5\nG0 X0 Y0\nG1 Z-1 F300\nG1 X194 F600\nG0 Z5\nM2\n")
    res = run_job(part, JobOptions(write_setpoints=False, simulate=False))
    assert res.ok and res.reach.inside, [str(f) for f in res.findings]
    by_code = {f.code: f for f in res.findings}
    assert by_code["ORIGIN_ASSUMED"].severity == "warning"
    assert "where the path fits (the guessed stock does not)" in by_code["ORIGIN_ASSUMED"].message
    assert by_code["STOCK_OUTSIDE_CUBE"].severity == "warning"
    # program zero stated there: the path's error is a fact, and the advice is about the path
    stated = run_job(part, JobOptions(write_setpoints=False, simulate=False, origin=tuple(M.cube_centre)))
    assert not stated.ok
    assert _advice(stated).startswith("with --origin auto") and "the path fits the cube" in _advice(stated)


def test_a_computed_origin_when_centring_the_path_pushes_the_stock_out(tmp_path):
    """A short path at one end of a long plate: --origin auto centres the path and pushes the plate
    out; the computed origin keeps both inside, and that origin runs clean."""
    part = tmp_path / "edge.nc"
    part.write_text("G21 G90 G17\nG0 Z5\nG0 X0 Y0\nG1 Z-1 F300\nG1 X20 F600\nG0 Z5\nM2\n")
    opts = JobOptions(write_setpoints=False, simulate=False, stock="-150,-10,-10,20,10,0",
                      origin=tuple(M.cube_centre))
    res = run_job(part, opts)
    assert "STOCK_OUTSIDE_CUBE" in {f.code for f in res.findings} and res.reach.inside
    msg = _advice(res)
    assert "--origin auto" in msg and msg.endswith("--origin auto, which centres the path, does not")
    origin = _origin_in(msg)
    assert re.search(r"with --origin (\S+) ", msg).group(1) == ",".join(f"{v:.3f}" for v in origin)
    again = run_job(part, JobOptions(write_setpoints=False, simulate=False, stock=opts.stock, origin=origin))
    assert again.ok, [str(f) for f in again.findings]
    auto = run_job(part, JobOptions(write_setpoints=False, simulate=False, stock=opts.stock, origin="auto"))
    assert "STOCK_OUTSIDE_CUBE" in {f.code for f in auto.findings}
    # program zero not stated: placed at that computed origin, with the warning
    unstated = run_job(part, JobOptions(write_setpoints=False, simulate=False, stock=opts.stock))
    (w,) = [f for f in unstated.findings if f.code == "ORIGIN_ASSUMED"]
    assert unstated.ok and "STOCK_OUTSIDE_CUBE" in w.message and "middle of the placements" in w.message
    assert np.allclose(unstated.machine.program_origin, origin)


def test_a_program_that_fits_nowhere_says_so(tmp_path):
    res = run_job(ROOT / "samples" / "stock-too-big.nc", JobOptions(write_setpoints=False, simulate=False))
    msg = _advice(res)
    assert msg.startswith("no placement of program zero fits") and "re-program" in msg
    assert "along machine X the path and the stock span 260.000 mm" in msg and "the cube 200.000 mm" in msg
    long_path = tmp_path / "long.nc"
    long_path.write_text("G21 G90\nG0 Z5\nG0 X-125 Y0\nG1 Z-1 F300\nG1 X125 F600\nG0 Z5\nM2\n")
    res = run_job(long_path, JobOptions(write_setpoints=False, simulate=False, stock="-130,-5,-5,130,5,0"))
    msg = _advice(res)
    assert "no placement of program zero fits" in msg and "(the path alone 250.000 mm)" in msg
    assert "along machine Y" not in msg


def test_no_advice_for_a_program_that_fits():
    res = run_job(ROOT / "samples" / "engrave.nc", JobOptions(write_setpoints=False, simulate=False))
    assert "PLACEMENT_ADVICE" not in {f.code for f in res.findings}


def test_strokes_narrower_than_the_cube_are_honoured(tmp_path):
    """A machine whose strokes do not cover its cube: a path inside the cube's extent but past a
    stroke everywhere is told that no placement was found, with the reason at the best one."""
    from dataclasses import replace
    narrow = replace(M, joint_max_mm=M.joint_min_mm + 5.0)
    part = tmp_path / "p.nc"
    part.write_text("G21 G90\nG0 Z5\nG0 X0 Y0\nG1 Z-1 F300\nG1 X60 F600\nG0 Z5\nM2\n")
    res = run_job(part, JobOptions(machine=narrow, write_setpoints=False, simulate=False, stock="-5,-5,-5,65,5,0"))
    assert not res.reach.inside
    msg = _advice(res)
    assert msg.startswith("no placement found") and kin.REASON_TEXT[kin.OUTSIDE_STROKE] in msg


def test_the_velocity_factors_are_computed_once_for_the_flags_and_the_extremes(monkeypatch):
    """The reach check evaluates psi once per point and hands it to the flags (psi's bounds):
    the same flags and extremes as the flags computing their own (the 1M-line job has 2 M
    points)."""
    from orthoglide_cam.kinematics.orthoglide import Orthoglide
    pts = [[0, 0, 0], [40, 0, 0], [40, 30, -10], [-60, 20, 5], [-120, -150, 0], [-400, -400, -400]]
    m = canon.empty(len(pts) - 1)
    m["kind"], m["line"], m["feed_mm_s"] = canon.FEED, np.arange(1, len(pts)), 20.0
    m["start"], m["end"] = pts[:-1], pts[1:]
    calls = []
    real = Orthoglide.velocity_factors
    monkeypatch.setattr(Orthoglide, "velocity_factors", lambda self, P: calls.append(len(P)) or real(self, P))
    once = reach.check(m, M)
    assert len(calls) == 1
    monkeypatch.setattr(type(M), "reachability", lambda self, P, tol=1e-6, psi=None: self.kinematics.reachability(P, tol))
    twice = reach.check(m, M)
    assert len(calls) == 2          # the extremes' psi; the flags computed their own (not through the method)
    assert once.flags_met == twice.flags_met and once.flags_met & kin.OUTSIDE_IK_DOMAIN
    for k in ("psi_min", "psi_max", "kappa_max"):
        assert getattr(once, k) == getattr(twice, k), k
