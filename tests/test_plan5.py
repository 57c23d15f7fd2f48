"""5-axis planning on the Orthoglide with a rotary table (issue #16): the tool path in the
controlled coordinates (part-frame x, y, z and the angles), TOPP-RA in n_joints dimensions, the
reach check along the machine-frame arc a rotation sweeps, the streams with angle columns and the
job end to end. The stream is checked from the file, re-read, in every format: finite
differences per joint against that joint's limits, FK back to the programmed path."""
import math
import re
from pathlib import Path

import numpy as np
import pytest

from orthoglide_cam import canon, job
from orthoglide_cam.timing import jerk, plan as planning
from orthoglide_cam.checks import reach as reachmod
from orthoglide_cam.output import setpoints
from orthoglide_cam.path import toolpath
from orthoglide_cam.checks.findings import ERROR
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine

from conftest import hal_play_and_sample, table_machine

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "machine-5axis.toml"
IMPELLER = Path("/usr/share/doc/linuxcnc/examples/sample-configs/sim/axis/vismach/5axis/"
                "table-rotary-tilting/demos/impeller-7bl-xyzac.ngc")
RATE = 1000.0
M5 = Machine.from_toml(SAMPLE)


def wide_a(m=M5, lo=-120.0, hi=120.0, c=1080.0):
    """The sample machine with a wider A travel (the impeller demo tilts to -72 deg) and C
    travel (it turns C past -360 deg over its seven blades)."""
    from dataclasses import replace
    k = m.kinematics
    a, cc = k.axes
    return m.replace(kinematics=replace(k, axes=(replace(a, range_deg=(lo, hi)),
                                                 replace(cc, range_deg=(-c, c)))))


def moves(rows, mode=canon.EXACT_STOP):
    """Canon records from (kind, xyz start, xyz end, abc start, abc end, feed [, duration])."""
    a = canon.empty(len(rows))
    for i, r in enumerate(rows):
        kind, p0, p1, a0, a1, f = r[:6]
        a["kind"][i], a["start"][i], a["end"][i] = kind, p0, p1
        a["start_abc"][i], a["end_abc"][i] = a0, a1
        a["feed_mm_s"][i] = np.nan if kind == canon.RAPID else f
        if len(r) > 6:
            a["duration_s"][i], a["feed_mm_s"][i] = r[6], np.nan
        a["line"][i] = i + 1
        a["path_mode"][i] = mode
    return a


def pure_rotary():
    """A rapid to the part, a rotation of A and C alone at F 60 deg/s, back at 20 deg/s."""
    p = (10.0, 5.0, 0.0)
    return moves([(canon.RAPID, (0, 0, 20), p, (0, 0, 0), (0, 0, 0), 0),
                  (canon.FEED, p, p, (0, 0, 0), (40, 0, 120), 60.0),
                  (canon.FEED, p, p, (40, 0, 120), (0, 0, 0), 20.0)])


def simultaneous():
    """Lines moving x, y, z and A, C together, with fixed-angle moves around them (blended)."""
    return moves([(canon.RAPID, (0, 0, 20), (20, 0, 5), (0, 0, 0), (0, 0, 0), 0),
                  (canon.FEED, (20, 0, 5), (20, 10, 0), (0, 0, 0), (0, 0, 0), 50.0),
                  (canon.FEED, (20, 10, 0), (0, 20, -5), (0, 0, 0), (30, 0, 90), 40.0),
                  (canon.FEED, (0, 20, -5), (-20, 0, 0), (30, 0, 90), (60, 0, 45), 80.0),
                  (canon.FEED, (-20, 0, 0), (-20, -10, 0), (60, 0, 45), (60, 0, 45), 50.0),
                  (canon.FEED, (-20, -10, 0), (0, -10, 0), (60, 0, 45), (60, 0, 45), 50.0),
                  (canon.RAPID, (0, -10, 0), (0, 0, 30), (60, 0, 45), (0, 0, 0), 0)],
                 mode=canon.BLEND)


def impeller(max_moves=None):
    """The G0/G1 moves of LinuxCNC's impeller demo (G93 inverse time, XYZ and A, C) as canon
    records, read by a small parser of its lines (the file is not copied into the repo)."""
    if not IMPELLER.exists():
        pytest.skip("LinuxCNC's impeller demo is not installed")
    rows, pos, abc, g, f = [], None, None, None, None
    for text in IMPELLER.read_text().splitlines():
        text = re.sub(r"\(.*?\)|;.*", "", text).upper()
        words = dict((w[0], float(w[1:].replace(" ", ""))) for w in re.findall(r"[GXYZACF]\s*-?[\d.]+", text))
        if "G" in words and words["G"] in (0, 1):
            g = int(words["G"])
        f = words.get("F", f)
        if not any(k in words for k in "XYZAC"):
            continue
        new = tuple(words.get(k, (pos or (0, 0, 0))["XYZ".index(k)]) for k in "XYZ")
        new_abc = (words.get("A", (abc or (0, 0, 0))[0]), 0.0, words.get("C", (abc or (0, 0, 0))[2]))
        if pos is not None:
            rows.append((canon.RAPID if g == 0 else canon.FEED, pos, new, abc, new_abc, 0.0,
                         *(() if g == 0 else (60.0 / f,))))
        pos, abc = new, new_abc
        if max_moves and len(rows) >= max_moves:
            break
    return moves(rows, mode=canon.BLEND)


def controlled_path(motions, m):
    """The programmed path in the controlled coordinates at fine steps (part-frame x, y, z and
    the angles, linear along each line): reach's own pieces, a point per piece end."""
    seg = reachmod.table_segments(motions, m, 1e-4, 0.01)
    return np.concatenate([seg.start, seg.start_angles], 1), np.concatenate([seg.end, seg.end_angles], 1)


def distance_to_path(X, motions, m):
    """Per sample: the nearest point of the programmed path (a polyline in x, y, z and the
    angles, the angles weighed 1 mm per degree) -> (x, y, z distance mm, angle distance deg)."""
    from scipy.spatial import cKDTree
    A, B = controlled_path(motions, m)
    mid = 0.5 * (A + B)
    tree = cKDTree(mid)
    half = 0.5 * float(np.max(np.linalg.norm(B - A, axis=1)))
    best_xyz = np.full(len(X), np.inf)
    best_ang = np.full(len(X), np.inf)
    d0, _ = tree.query(X)
    for i, cand in enumerate(tree.query_ball_point(X, d0 + half + 1e-9)):
        c = np.asarray(cand)
        a, b = A[c], B[c]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", X[i] - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
        q = a + t[:, None] * ab
        d = np.linalg.norm(q - X[i], axis=1)
        j = int(np.argmin(d))
        best_xyz[i] = np.linalg.norm(q[j, :3] - X[i, :3])
        best_ang[i] = np.max(np.abs(q[j, 3:] - X[i, 3:]))
    return best_xyz, best_ang


def check_stream5(p, motions, m, tmp_path, name, tolerance_mm=0.0, fmts=setpoints.FORMATS,
                  angle_columns=(0, 2)):
    """Write the plan in each format, re-read it, and check it as a drive and the part see it."""
    out = {}
    names, units = setpoints.joint_columns(m)
    assert names == ["rho1", "rho2", "rho3"] + list(m.kinematics.coordinate_names[3:])
    for fmt in fmts:
        path = tmp_path / f"{name}.setpoints.{fmt}"
        meta = setpoints.write(p, path, fmt=fmt, rate_hz=RATE, program_name=name)
        assert meta["columns"] == ["t", *names, "line"]
        t, rho, line = setpoints.read(path)
        assert rho.shape[1] == m.kinematics.n_joints == 3 + len(m.kinematics.axes)
        r = setpoints.finite_difference_ratios(rho, RATE, m)
        assert np.all(r["joint_velocity_ratio"] <= 1.005), (fmt, r["joint_velocity_ratio"])
        assert np.all(r["joint_acceleration_ratio"] <= 1.01), (fmt, r["joint_acceleration_ratio"])
        if p.jerk_limited:
            assert np.all(r["joint_jerk_ratio"] <= 1.01), (fmt, r["joint_jerk_ratio"])
        X = m.kinematics.fk(rho)
        dx, da = distance_to_path(X[::7], motions, m)
        assert dx.max() <= tolerance_mm + 1e-3, (fmt, dx.max())
        assert da.max() <= 1e-3, (fmt, da.max())
        # the stream starts and ends where the program does
        ac = list(angle_columns)
        first = np.concatenate([motions["start"][0], motions["start_abc"][0][ac]])
        last = np.concatenate([motions["end"][-1], motions["end_abc"][-1][ac]])
        assert np.allclose(X[0], first, atol=1e-5) and np.allclose(X[-1], last, atol=1e-5)
        out[fmt] = (t, rho, line, r, path)
    return out


# ------------------------------------------------------------------------------- tool path
def test_tool_path_carries_the_angles_linear_along_each_move():
    mo = simultaneous()
    tp = toolpath.build(mo, M5)
    assert tp.n_angles == 2
    # the simultaneous move (line 3): x, y, z and A, C linear in the x, y, z arc length
    k = int(np.flatnonzero(tp.line == 3)[0])
    s = np.linspace(tp.s0[k], tp.s0[k + 1], 7)
    X, dX, ddX = tp.evaluate(s, np.full(7, k))
    u = (s - tp.s0[k]) / (tp.s0[k + 1] - tp.s0[k])
    want = np.concatenate([mo["start"][2], mo["start_abc"][2][[0, 2]]]) + u[:, None] * np.concatenate(
        [mo["end"][2] - mo["start"][2], (mo["end_abc"][2] - mo["start_abc"][2])[[0, 2]]])
    assert np.allclose(X, want, atol=1e-12)
    assert np.allclose(ddX[:, 3:], 0) and np.allclose(np.linalg.norm(dX[:, :3], axis=1), 1)
    # stops where an angle turns on either side; the fixed-angle corner (lines 5-6) is blended
    turning_ends = [int(np.flatnonzero(tp.line == ln)[-1]) for ln in (2, 3, 4, 6)]
    assert tp.stop_after[turning_ends].all()
    assert tp.blend[tp.line == 6].any()


def test_a_move_of_the_angles_alone_is_parametrised_by_its_angle_length():
    tp = toolpath.build(pure_rotary(), M5)
    rot = np.flatnonzero(tp.rotary_only)
    assert len(rot) == 2
    assert np.allclose(tp.length[rot], np.hypot(40, 120))
    assert np.allclose(np.linalg.norm(tp.da[rot], axis=1), 1.0)
    assert np.allclose(tp.feed_mm_s[rot], [60.0, 20.0])


# ---------------------------------------------------------------------------------- reach
def test_a_rotation_that_leaves_the_cube_mid_move_is_found():
    """C turns a point 120 mm from its axis, towards a cube corner, a quarter turn: at C = 0 and
    C = 90 the point is near two corners, inside the cube; at C = 45 the machine-frame tool point
    passes 20 mm outside the cube's -Y face."""
    k = M5.kinematics
    p = (-85.0, -85.0, 0.0)
    # the end points are inside, the midpoint is not
    X = np.array([[*p, 0, 0], [*p, 0, 45], [*p, 0, 90]], float)
    margin = M5.cube_margin(X)
    assert margin[0] > 0 and margin[2] > 0 and margin[1] < 0, margin
    mo = moves([(canon.FEED, p, p, (0, 0, 0), (0, 0, 90), 30.0)])
    r = reachmod.check(mo, M5)
    assert not r.inside
    f = [x for x in r.findings if x.code == "OUT_OF_WORKSPACE"]
    assert f and f[0].severity == ERROR and f[0].line == 1
    assert re.search(r"A0\.000 C\d+\.\d{3} \(part frame\)", f[0].message), f[0].message
    c = float(re.search(r"C(\d+\.\d+)", f[0].message).group(1))
    assert 0 < c < 90 and k.cube_margin(np.array([[*p, 0, c]]))[0] < 0
    assert r.first_outside.angles_deg[1] == pytest.approx(c, abs=5e-4)


def test_reach_samples_the_swept_arc_within_its_sagitta():
    mo = moves([(canon.FEED, (30, 0, 0), (30, 0, 0), (0, 0, 0), (0, 0, 90), 30.0)])
    seg = reachmod.table_segments(mo, M5)
    Q0 = M5.kinematics.tool_point(np.concatenate([seg.start, seg.start_angles], 1))
    Q1 = M5.kinematics.tool_point(np.concatenate([seg.end, seg.end_angles], 1))
    mid = M5.kinematics.tool_point(np.concatenate([0.5 * (seg.start + seg.end),
                                                   0.5 * (seg.start_angles + seg.end_angles)], 1))
    sag = np.linalg.norm(mid - 0.5 * (Q0 + Q1), axis=1)
    assert sag.max() <= reachmod.ARC_SAGITTA_MM and np.linalg.norm(Q1 - Q0, axis=1).max() <= reachmod.STEP_MM


# ------------------------------------------------------------------------ retiming, streams
@pytest.mark.parametrize("case", ["pure_rotary", "simultaneous"])
def test_the_stream_keeps_every_joint_within_its_limits_and_on_the_path(case, tmp_path):
    mo = {"pure_rotary": pure_rotary, "simultaneous": simultaneous}[case]()
    p = planning.plan(mo, M5)
    assert p.machine.kinematics.n_joints == 5
    assert p.peak_joint_velocity_ratio <= 1 + 1e-6 and p.peak_joint_acceleration_ratio <= 1 + 1e-6
    assert p.peak_feed_ratio <= 1 + 1e-6
    out = check_stream5(p, mo, M5, tmp_path, case, tolerance_mm=M5.blend_tolerance_mm)
    t, rho, line, r, _ = out["csv"]
    if case == "pure_rotary":
        # the rotation's speed: sqrt(dA^2 + dC^2) per second within F = 60 deg/s on line 2
        on = line == 2
        rate = np.linalg.norm(np.diff(rho[:, 3:], axis=0), axis=1) * RATE
        assert rate[on[1:]].max() <= 60.0 * 1.005
        # a rotation of the part alone moves the Orthoglide's joints too (the tool point swings)
        assert np.ptp(rho[on, :3], axis=0).max() > 10.0


def test_the_feed_along_a_simultaneous_move_is_the_part_frame_tip_speed():
    mo = simultaneous()
    p = planning.plan(mo, M5)
    t = np.arange(0, p.cycle_time_s, 1e-3)
    st = p.state(t)
    on = st.line == 3
    # tip speed in the part frame (x, y, z of the controlled coordinates) within F = 40
    assert st.speed_mm_s[on].max() <= 40.0 * (1 + 1e-6)
    assert st.speed_mm_s[on].max() >= 40.0 * 0.99
    # the angles follow in step: C turns 3 deg per mm of x, y, z
    k = int(np.flatnonzero(p.toolpath.line == 3)[0])
    assert np.allclose(p.toolpath.da[k], np.array([30.0, 90.0]) / np.sqrt(20 ** 2 + 10 ** 2 + 5 ** 2))


def test_a_rotary_move_is_gridded_as_finely_as_the_swept_arc_needs():
    p = planning.plan(pure_rotary(), M5)
    tp = p.toolpath
    s, seg_l, seg_r, _ = planning.gridpoints(tp, machine=M5)
    rot = np.flatnonzero(tp.rotary_only)
    for k in rot:
        on = s[(seg_r == k)]
        turn = np.diff(np.append(on, tp.s0[k + 1])) * np.linalg.norm(tp.da[k]) * planning.DEG
        assert turn.max() <= planning.ARC_STEP_RAD + 1e-12


def test_inverse_time_moves_take_their_duration(tmp_path):
    mo = moves([(canon.RAPID, (0, 0, 20), (10, 0, 0), (0, 0, 0), (0, 0, 0), 0),
                (canon.FEED, (10, 0, 0), (10, 0, 0), (0, 0, 0), (0, 0, 90), 0.0, 4.0),
                (canon.FEED, (10, 0, 0), (0, 10, 0), (0, 0, 90), (20, 0, 90), 0.0, 2.5)])
    p = planning.plan(mo, M5)
    starts = p.line_start_times_s
    # each inverse-time move lasts at least its duration, and not much more (it starts and ends
    # at rest, at the joints' acceleration)
    for ln, dur in ((2, 4.0), (3, 2.5)):
        nxt = starts.get(ln + 1, p.cycle_time_s)
        assert dur * (1 - 1e-6) <= nxt - starts[ln] <= dur * 1.1


@pytest.mark.parametrize("case", ["pure_rotary", "simultaneous", "arc_turning"])
def test_the_jerk_limited_stream_keeps_every_joint_within_v_a_and_jerk(case, tmp_path):
    mo = {"pure_rotary": pure_rotary, "simultaneous": simultaneous, "arc_turning": arc_turning}[case]()
    p = jerk.plan(mo, M5, rate_hz=RATE)
    assert p.ok and p.jerk_limited
    check_stream5(p, mo, M5, tmp_path, case, tolerance_mm=M5.blend_tolerance_mm)


def test_the_first_impeller_moves_jerk_limited(tmp_path):
    mo = impeller(max_moves=120)
    m = wide_a()
    p = jerk.plan(mo, m, rate_hz=RATE)
    assert p.ok
    check_stream5(p, mo, m, tmp_path, "impeller120j", tolerance_mm=m.blend_tolerance_mm)


@pytest.mark.nightly      # about 90 s (TOPP-RA and the jerk filter on 4,491 moves); its first 120 moves run by default
def test_the_impeller_demo_streams_within_every_limit(tmp_path):
    mo = impeller()
    m = wide_a()
    r = reachmod.check(mo, m)
    assert r.inside, r.findings[:3]
    p = planning.plan(mo, m, reach=r)
    check_stream5(p, mo, m, tmp_path, "impeller", tolerance_mm=m.blend_tolerance_mm, fmts=("npz",))
    pj = jerk.plan(mo, m, reach=r, toolpath=p.toolpath, unlimited=p, rate_hz=RATE)
    assert pj.ok
    check_stream5(pj, mo, m, tmp_path, "impellerj", tolerance_mm=m.blend_tolerance_mm, fmts=("npz",))


def test_the_first_impeller_moves_stream_within_every_limit(tmp_path):
    mo = impeller(max_moves=120)
    m = wide_a()
    r = reachmod.check(mo, m)
    assert r.inside, r.findings[:3]
    p = planning.plan(mo, m, reach=r)
    check_stream5(p, mo, m, tmp_path, "impeller120", tolerance_mm=m.blend_tolerance_mm)


def test_the_hal_file_names_its_columns_and_units(tmp_path):
    p = planning.plan(pure_rotary(), M5)
    path = tmp_path / "r.setpoints.hal"
    setpoints.write(p, path, fmt="hal", rate_hz=RATE)
    head = [ln for ln in path.read_text().splitlines() if ln.startswith("#")]
    assert "cfg=fffff" in head[0]
    assert "# columns: rho1 rho2 rho3 (mm), a c (deg)" in head
    assert any("a 90 deg/s" in ln and "c 180 deg/s" in ln for ln in head)


# -------------------------------------------------------------------------------------- job
def _fake_interpreter(monkeypatch, motions):
    """The job given hand-built records as the parsed program: exactly the paths the planning
    tests above check (the interpreter's own A/B/C records are tests/test_gcode_rotary.py's; the
    sample program end to end is tests/test_stock_table.py's)."""
    end = canon.empty(1)
    end["kind"], end["line"] = canon.END, len(motions) + 1
    prog = canon.Program(motions=np.concatenate([motions, end]), files=["fake.ngc"])
    monkeypatch.setattr(job, "interpret_file", lambda path, options, progress=None: prog)


@pytest.fixture(scope="module")
def table_job(tmp_path_factory):
    """The simultaneous 5-axis path through the whole job once (its simulation in the part frame
    is the costly part, about a minute): the tests below read the one result."""
    tmp = tmp_path_factory.mktemp("five")
    part = tmp / "five.ngc"
    part.write_text("M2\n")
    with pytest.MonkeyPatch.context() as mp:
        _fake_interpreter(mp, simultaneous())
        return run_job(part, JobOptions(machine=M5, out_dir=str(tmp), fmt="csv"))


# -m nightly: the fixture's simulation in the part frame is 80-90 s of the default suite (the
# sample's 5-axis job end to end stays there: tests/test_stock_table.py)
@pytest.mark.nightly
@pytest.mark.xdist_group("table_job")      # one worker computes the fixture (pytest --dist loadgroup)
@pytest.mark.parametrize("fmt", setpoints.FORMATS)
def test_the_job_runs_a_table_machine_end_to_end(fmt, table_job, tmp_path):
    res = table_job
    codes = {f.code: f for f in res.findings}
    assert res.ok, res.findings
    assert res.sim is not None          # the stock removal in the part frame (stock_table)
    # the jerk-limited stream, checked by the job (STREAM_WITHIN_LIMITS) and here from the file
    assert codes["STREAM_WITHIN_LIMITS"].severity == "info" and "JERK_LIMIT_NOT_APPLIED" not in codes
    assert res.plan.jerk_limited
    path = Path(res.outputs["setpoints"])
    if fmt != "csv":        # the job's own export in the other formats, from the same plan
        path = tmp_path / ("five.ngc" + job.SETPOINT_SUFFIX[fmt])
        setpoints.write(res.plan, path, fmt=fmt, rate_hz=res.machine.servo_rate_hz, program_name="five.ngc")
    t, rho, line = setpoints.read(path)
    assert rho.shape[1] == 5
    r = setpoints.finite_difference_ratios(rho, M5.servo_rate_hz, res.machine)
    assert r["peak_joint_velocity_ratio"] <= 1.005 and r["peak_joint_acceleration_ratio"] <= 1.01
    assert r["peak_joint_jerk_ratio"] <= 1.01


def test_a_table_stream_the_filter_cannot_time_is_toppras_with_a_warning(tmp_path, monkeypatch):
    """Where the jerk-limited timing does not converge on a table machine, the job writes
    TOPP-RA's stream and says the jerk limit was not applied (a warning, never an error)."""
    _fake_interpreter(monkeypatch, simultaneous())
    part = tmp_path / "five.ngc"
    part.write_text("M2\n")
    real = jerk.plan

    def not_converged(*a, **k):
        p = real(*a, **k)
        p.ok = False         # as when the rounds run out
        return p
    monkeypatch.setattr(jerk, "plan", not_converged)
    res = run_job(part, JobOptions(machine=M5, out_dir=str(tmp_path), simulate=False))
    f = {x.code: x for x in res.findings}
    assert f["JERK_LIMIT_NOT_MET"].severity == "warning"
    assert "jerk limit was not applied" in f["JERK_LIMIT_NOT_MET"].message
    assert res.ok and not res.plan.jerk_limited and "setpoints" in res.outputs


def test_the_job_on_a_table_machine_runs_an_xyz_program(tmp_path):
    part = tmp_path / "p.ngc"
    part.write_text("G21 G90\nG0 X0 Y0 Z10\nG1 X10 Y5 Z0 F600\nG1 X-10\nM2\n")
    res = run_job(part, JobOptions(machine=M5, out_dir=str(tmp_path), simulate=False))
    assert res.ok, res.findings
    t, rho, line = setpoints.read(res.outputs["setpoints"])
    assert rho.shape[1] == 5 and np.all(rho[:, 3:] == 0)


def test_the_reach_error_rests_on_the_stated_part_offset(tmp_path, monkeypatch):
    p = (-85.0, -85.0, 0.0)
    _fake_interpreter(monkeypatch, moves([(canon.FEED, p, p, (0, 0, 0), (0, 0, 90), 30.0)]))
    part = tmp_path / "out.ngc"
    part.write_text("M2\n")
    res = run_job(part, JobOptions(machine=M5, out_dir=str(tmp_path)))
    f = [x for x in res.findings if x.code == "OUT_OF_WORKSPACE"]
    assert f and f[0].severity == ERROR and not res.ok
    assert "setpoints" not in res.outputs
    from dataclasses import replace
    assumed = M5.replace(kinematics=replace(M5.kinematics, part_offset_assumed=True))
    res = run_job(part, JobOptions(machine=assumed, out_dir=str(tmp_path)))
    f = [x for x in res.findings if x.code == "OUT_OF_WORKSPACE"]
    assert f and f[0].severity == "warning" and "table.part_offset_mm" in f[0].message


def test_tools_of_different_gauge_lengths_are_not_planned_on_a_table(tmp_path, monkeypatch):
    from orthoglide_cam.machine import Tool
    mo = simultaneous()
    mo["tool"][:3], mo["tool"][3:] = 1, 2
    _fake_interpreter(monkeypatch, mo)
    part = tmp_path / "two.ngc"
    part.write_text("M2\n")
    m = M5.replace(tools={1: Tool(1, gauge_length_mm=0.0), 2: Tool(2, gauge_length_mm=20.0)})
    res = run_job(part, JobOptions(machine=m, out_dir=str(tmp_path), simulate=False))
    assert any(f.code == "TABLE_NOT_PLANNED" and f.severity == "warning" for f in res.findings)
    assert res.plan is None and "setpoints" not in res.outputs


def test_a_gauge_length_moves_the_orthoglide_along_the_tool_axis():
    from orthoglide_cam.machine import Tool
    mo = simultaneous()
    mo["tool"] = 1
    m = M5.replace(tools={1: Tool(1, gauge_length_mm=20.0)}).for_tool_length(20.0)
    p0, p1 = planning.plan(mo, M5), planning.plan(mo, m)
    t = np.linspace(0, min(p0.cycle_time_s, p1.cycle_time_s), 50)
    X = p1.state(t).position
    # the same tool point, the Orthoglide 20 mm higher along the machine's tool axis
    Q = m.kinematics.tool_point(X)
    Q0 = M5.kinematics.tool_point(X)
    assert np.allclose(Q - Q0, [0, 0, 20.0])
    rho = m.ik(X)
    assert np.allclose(m.kinematics.orthoglide.fk(rho[:, :3]), Q, atol=1e-9)


def arc_turning():
    """A quarter circle in G17 while C turns 45 deg, between fixed-angle lines."""
    a = moves([(canon.RAPID, (0, 0, 20), (30, 0, 0), (0, 0, 0), (0, 0, 0), 0),
               (canon.ARC, (30, 0, 0), (0, 30, -5), (0, 0, 0), (0, 0, 45), 40.0),
               (canon.FEED, (0, 30, -5), (-10, 30, -5), (0, 0, 45), (0, 0, 45), 40.0)], mode=canon.BLEND)
    a["center"][1], a["plane"][1], a["turns"][1] = (0, 0, 0), 17, 1
    return a


def test_an_arc_with_a_turning_angle_streams_within_the_limits_on_the_path(tmp_path):
    mo = arc_turning()
    tp = toolpath.build(mo, M5)
    k = int(np.flatnonzero(tp.line == 2)[0])
    assert tp.kind[k] == toolpath.ARC and np.allclose(tp.da[k], [0.0, 45.0 / tp.length[k]])
    p = planning.plan(mo, M5)
    check_stream5(p, mo, M5, tmp_path, "arc", tolerance_mm=M5.blend_tolerance_mm)


@pytest.mark.skipif(__import__("shutil").which("halrun") is None, reason="LinuxCNC's halrun is not installed")
def test_linuxcnc_streamer_plays_the_five_column_hal_file(tmp_path):
    """halstreamer loads the 5-column file into streamer cfg=fffff and the thread plays it: the
    positions sampled back are the file's, angles included."""
    p = planning.plan(simultaneous(), M5)
    path = tmp_path / "five.setpoints.hal"
    setpoints.write(p, path, fmt="hal", rate_hz=RATE, program_name="five")
    path.chmod(0o644)
    rho_file = setpoints.read(path)[1]
    n = len(rho_file)
    rec = hal_play_and_sample(path, n, tmp_path, stream_pins=5, sampled=5,
                              nets=[f"net j{i} streamer.0.pin.{i} => sampler.0.pin.{i}" for i in range(5)])
    assert len(rec) == n
    assert np.allclose(rec, rho_file, rtol=0, atol=5.01e-7)
    assert np.ptp(rec[:, 3:], axis=0).min() > 10       # the angles moved


def test_a_rotary_axis_the_machine_does_not_have_is_an_input_error(tmp_path, monkeypatch):
    from orthoglide_cam.errors import OrthoglideError
    mo = simultaneous()
    mo["end_abc"][2, 1] = 5.0            # a B angle on an AC table
    _fake_interpreter(monkeypatch, mo)
    part = tmp_path / "b.ngc"
    part.write_text("M2\n")
    with pytest.raises(OrthoglideError, match="moves the B axis"):
        run_job(part, JobOptions(machine=M5, out_dir=str(tmp_path), simulate=False))
    with pytest.raises(OrthoglideError, match="moves the A/B/C axis"):     # no table at all
        run_job(part, JobOptions(machine=Machine.default(), out_dir=str(tmp_path), simulate=False))
    assert not list(tmp_path.glob("*.setpoints.*"))


def test_the_report_of_a_table_job_draws_the_table_axes(tmp_path, monkeypatch):
    """The report of the simultaneous path's job (without its simulation, which the report's
    table rows do not read: the nightly fixture's costly part)."""
    from orthoglide_cam.report import job_report as report
    part = tmp_path / "five.ngc"
    part.write_text("M2\n")
    _fake_interpreter(monkeypatch, simultaneous())
    res = run_job(part, JobOptions(machine=M5, out_dir=str(tmp_path), simulate=False, write_setpoints=False))
    rep = res.report
    assert rep == report.build_json(res, accounting=False)       # no JSON or HTML file: no accounting
    rep = report.build_json(res)
    assert rep["time_accounting"]["causes"]
    assert rep["workspace"]["where"]["min_margin_mm"]["angles_deg"]
    assert rep["machine"]["origin_mm"] is None
    assert rep["machine"]["table"]["axes"]["c"]["velocity_deg_s"] == 180.0
    assert rep["machine"]["table"]["part_offset_mm"] == [0.0, 0.0, 30.0]
    assert "Table axes: angle, rate and acceleration" in report.render_html(res, rep)


def test_origin_does_not_apply_to_a_table_machine(tmp_path):
    from orthoglide_cam.errors import OrthoglideError
    part = tmp_path / "p.ngc"
    part.write_text("G21 G90\nG0 X0 Y0 Z10\nG1 X10 F600\nM2\n")
    with pytest.raises(OrthoglideError, match="table.part_offset_mm places program zero"):
        run_job(part, JobOptions(machine=M5, origin="auto", out_dir=str(tmp_path), simulate=False))


@pytest.mark.parametrize("layout", ["BC", "A"])
def test_other_table_layouts_plan_and_stream_in_their_joints(layout, tmp_path):
    """The same stages on LinuxCNC's xyzbc-trt layout (B tilts about Y) and on a one-axis table
    (4 joints): nothing is written for five columns or an AC table."""
    m = table_machine(layout, rot=(-26.795, -26.795, -66.795), z_offset_mm=-25.0,
                      part_offset_mm=[0.0, 0.0, 30.0])
    tilt = "abc".index(layout[0].lower())
    a0, a1, a2 = np.zeros(3), np.zeros(3), np.zeros(3)
    a1[tilt], a2[tilt] = -25.0, 20.0
    if len(layout) == 2:
        a1[2], a2[2] = 90.0, -45.0
    mo = moves([(canon.RAPID, (0, 0, 20), (15, 5, 0), a0, a0, 0),
                (canon.FEED, (15, 5, 0), (15, 5, 0), a0, a1, 40.0),
                (canon.FEED, (15, 5, 0), (-10, 0, -5), a1, a2, 30.0)])
    assert m.kinematics.n_joints == 3 + len(layout)
    p = jerk.plan(mo, m, rate_hz=RATE)
    assert p.ok
    out = check_stream5(p, mo, m, tmp_path, layout, fmts=("csv",),
                        angle_columns=["abc".index(c) for c in m.kinematics.coordinate_names[3:]])
    assert out["csv"][1].shape[1] == 3 + len(layout)


def test_a_table_axis_past_its_travel_is_found_with_the_angle():
    """A tilts past its +110 deg travel mid-move (the move goes on to 120): the joint leaves its
    range, named with the line and the angles."""
    p = (0.0, 0.0, 0.0)
    mo = moves([(canon.FEED, p, p, (0, 0, 0), (120, 0, 0), 30.0)])
    r = reachmod.check(mo, M5)
    assert not r.inside
    f = next(x for x in r.findings if x.code == "OUT_OF_WORKSPACE")
    assert "a joint leaves its stroke" in f.message and f.line == 1
    a = float(re.search(r"A(\d+\.\d+)", f.message).group(1))
    assert 110.0 < a <= 120.0
    assert f"(A {a:.3f} deg is past its travel -30 .. 110 deg)" in f.message


def test_reach_takes_each_tools_gauge_length_on_a_table():
    """The cube test applies to the Orthoglide's controlled point: a 60 mm gauge length lifts it
    past the cube's top where the tool point alone is inside."""
    from orthoglide_cam.machine import Tool
    p = (0.0, 0.0, 60.0)           # tool point 60 mm above program zero: machine z 23.2 mm
    mo = moves([(canon.FEED, p, (10.0, 0.0, 60.0), (0, 0, 0), (0, 0, 0), 30.0)] * 2)
    mo["tool"][0], mo["tool"][1] = 1, 2
    m = M5.replace(tools={1: Tool(1, gauge_length_mm=0.0), 2: Tool(2, gauge_length_mm=60.0)})
    r = reachmod.check(mo, m)
    f = [x for x in r.findings if x.code == "OUT_OF_WORKSPACE"]
    assert [x.line for x in f] == [2] and "outside the workspace cube" in f[0].message
    tip_z = M5.kinematics.tool_point(np.array([[*p, 0, 0]]))[0, 2]
    assert tip_z + 1.0 < M5.cube_max[2] < tip_z + 60.0
    assert r.first_outside.machine_mm[2] == pytest.approx(tip_z + 60.0, abs=1e-9)


def test_a_program_that_only_turns_the_table_is_motion_and_its_length_is_in_degrees(tmp_path):
    """G1 A30 C90 with x, y, z still: a motion (retimed, streamed), not NO_MOTION; the summary
    gives its 0 mm of path and its sqrt(30^2 + 90^2) = 94.9 deg of turning apart."""
    from orthoglide_cam.report.job_report import build_json, summary_text
    part = tmp_path / "turn.ngc"
    part.write_text("G21 G90 G0 X0 Y0 Z0 A0 C0\nG1 A30 C90 F900\nM2\n")
    res = run_job(part, JobOptions(machine=M5, out_dir=str(tmp_path), simulate=False))
    assert "NO_MOTION" not in {f.code for f in res.findings} and res.ok, res.findings
    assert res.plan.path_length_mm == 0.0
    assert res.plan.toolpath.rotary_only_deg == pytest.approx(math.hypot(30.0, 90.0), rel=1e-12)
    # F 900 deg/min along the angle length: 94.9 deg at 15 deg/s takes at least 6.32 s
    assert res.plan.cycle_time_s >= math.hypot(30.0, 90.0) / 15.0
    report = build_json(res)
    assert report["motion"]["rotary_only_deg"] == pytest.approx(94.868, abs=1e-3)
    assert "path 0.0 mm and 94.9 deg of turns alone" in summary_text(res, report)


DEMOS = IMPELLER.parent


@pytest.mark.parametrize("name,layout", [("boat-xyzac.ngc", "AC"), ("boat-xyzbc.ngc", "BC")])
def test_linuxcncs_boat_demos_run_end_to_end(name, layout, tmp_path):
    """LinuxCNC's 5-axis boat demos, G-code as shipped (G93 inverse time, A/C or B/C words,
    indexed and simultaneous moves), through the whole job on an AC or BC table with LinuxCNC's
    own demo travel for the tilt (A -100 .. 50 deg in its xyzac-trt.ini; wider here, as the
    boat tilts A to -75 deg) and C without end. M428 / M429 are LinuxCNC's kinematics-switch
    remaps, not G-code (rs274 stops at them): downgraded to warnings, the machine file is in
    tool centre point mode throughout. Checked: it runs (exit 0 verdict), every joint of the
    re-read stream within its limits, the stream's FK within the tolerance of the path. TOPP-RA's
    stream (the jerk-limited one is the sample's test) and no simulation, for the suite's time."""
    demo = DEMOS / name
    if not demo.exists():
        pytest.skip("LinuxCNC's 5-axis demos absent (linuxcnc-uspace installs them)")
    m = wide_a()
    if layout == "BC":
        k = Machine.from_dict({"machine": {"kinematics": "orthoglide-table"},
                               "table": {"layout": "BC", "b_range_deg": [-120.0, 120.0], "b_velocity_deg_s": 90.0,
                                         "b_acceleration_deg_s2": 900.0, "c_range_deg": [-1080.0, 1080.0],
                                         "c_velocity_deg_s": 180.0, "c_acceleration_deg_s2": 1800.0,
                                         "x_rot_point_mm": -26.795, "y_rot_point_mm": -26.795,
                                         "z_rot_point_mm": -66.795, "x_offset_mm": 0.0, "z_offset_mm": -25.0,
                                         "part_offset_mm": [0.0, 0.0, 30.0]}}).kinematics
        m = m.replace(kinematics=k)
    res = run_job(demo, JobOptions(machine=m, out_dir=str(tmp_path), simulate=False, jerk_limit=False,
                                   warn_codes=("M428", "M429")))
    assert res.ok, [f for f in res.findings if f.severity == ERROR]
    codes = {f.code for f in res.findings}
    assert "GCODE_WARNING" in codes          # M428 and M429, downgraded
    assert res.program.moves["end_abc"].any()                  # it does turn the table
    t, rho, line = setpoints.read(res.outputs["setpoints"])
    assert rho.shape[1] == 5
    r = setpoints.finite_difference_ratios(rho, m.servo_rate_hz, res.machine)
    assert r["peak_joint_velocity_ratio"] <= 1.005 and r["peak_joint_acceleration_ratio"] <= 1.01
    X = res.machine.kinematics.fk(rho[:: max(1, len(rho) // 5000)])
    d_xyz, d_ang = distance_to_path(X, res.program.moves, res.machine)
    assert d_xyz.max() <= res.machine.blend_tolerance_mm + 1e-3 and d_ang.max() <= 1e-3


INDEXED = ROOT / "samples" / "5axis" / "indexed-ac.nc"


def _indexed_head(tmp_path, n_lines, name):
    """The first n_lines of the indexed sample, ended by M30, with its tool project beside it."""
    import shutil
    part = tmp_path / f"{name}.nc"
    part.write_text("\n".join(INDEXED.read_text().splitlines()[:n_lines]) + "\nM30\n")
    shutil.copy(INDEXED.with_suffix(".camotics.json"), tmp_path / f"{name}.camotics.json")
    return part


def test_a_turning_move_after_fixed_angle_lines_leaves_their_filter_as_it_was(tmp_path):
    """Issue #16: the filter width T of a run is its own: its joints' acceleration, the run's
    end taken from inside it. The fixed-angle lines 8-12 end where the turning move of line 13
    starts at the A axis' full 900 deg/s^2; taken at the end time itself, that acceleration
    widened the run before it 16-fold, pulled its blends 3 x the tolerance off the path and took
    3 rounds of speed caps (8.9 -> 27.0 s). (Its corners turn by 90 degrees: the jerk-limited
    stream stops there, each line its own run.)"""
    plans = {}
    for n, name in ((12, "fixed"), (13, "turned")):
        res = run_job(_indexed_head(tmp_path, n, name),
                      JobOptions(machine=M5, out_dir=str(tmp_path), write_setpoints=False, simulate=False))
        assert res.ok and res.plan.jerk_limited, res.findings
        plans[name] = res.plan
    fixed, turned = plans["fixed"], plans["turned"]
    assert turned.deviation_ratio == pytest.approx(fixed.deviation_ratio, abs=1e-6)
    assert fixed.deviation_ratio < 1.0
    # the fixed-angle runs keep their widths; the turning move gets its own (the A axis' A / j to
    # 2 A / j: it cruises between its ramps, so the narrower)
    assert len(turned.T) == len(fixed.T) + 1
    np.testing.assert_allclose(turned.T[:-1], fixed.T, rtol=1e-9)
    a_acc, a_jerk = M5.joint_acceleration_limits[3], M5.joint_jerk_limits[3]
    assert 2.0 * a_acc / a_jerk / 0.99 >= turned.T[-1] >= a_acc / a_jerk
    assert turned.cycle_time_s < fixed.cycle_time_s + 2.0


def test_the_indexed_sample_is_jerk_limited_within_a_fifth_of_toppras_cycle(tmp_path):
    """The whole 3+2 sample: its jerk-limited cycle was 131.1 s (4 rounds) against TOPP-RA's
    44.6 s; with each run's width its own, 52.2 s in 2 rounds (the second a 0.2 % derating of a
    joint's acceleration, as on the 3-axis machines); with the planner of #25, a few rounds
    across its candidate corner shares."""
    res = run_job(INDEXED, JobOptions(machine=M5, out_dir=str(tmp_path), write_setpoints=False, simulate=False))
    assert res.ok and res.plan.jerk_limited, res.findings
    p = res.plan
    assert p.rounds <= 3 and p.deviation_ratio <= 1.0
    assert p.cycle_time_s <= 1.2 * p.cycle_time_s_without_jerk_limit
