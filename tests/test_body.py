"""The machine's own body: legs, carriages, platform and spindle housing against the stock, the
fixture, the table and each other (checks/body.py, kinematics/body.py)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import invoke_in
from orthoglide_cam.checks import body
from orthoglide_cam.job import JobOptions, run_job
from orthoglide_cam.machine import Machine

ROOT = Path(__file__).resolve().parents[1]
PROTO = Machine.preset("prototype")
L = PROTO.kinematics.leg_length_mm
BAR_R = 8.0          # the default bars' radius: 16 mm diameter

# every [body] key stated (the defaults' values), a tall fixture near the cube's +y face, the table
# at the cube's bottom face, program zero at the cube centre, a tool of stated length 40 mm
STATED_BODY = """
[body]
bar_diameter_mm = 16
bar_spacing_mm = 60
bar_spacing_axes = "yzx"
platform_size_mm = 80
spindle_diameter_mm = 70
spindle_length_mm = 120
carriage_size_mm = [120, 100, 50]
table_z_mm = -126.795
"""
MACHINE = """
[program]
origin_mm = [-26.795, -26.795, -26.795]
[stock]
box_mm = [-40, -40, -20, 40, 40, 0]
fixture_box_mm = [-30, 66, -99, 30, 96, 80]
[[tools]]
number = 1
shape = "flat"
diameter_mm = 6
gauge_length_mm = 40
"""


def _bar(pose, name):
    c = pose.capsule_names.index(name)
    return pose.capsule_a[:, c], pose.capsule_b[:, c]


def _distance(pose, part, obstacle):
    return {(p, o): d for p, o, d in body.part_distances(pose, [obstacle], prune=False)}[(part, obstacle.name)]


def _box(lo, hi, name="fixture"):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return body.Obstacle(name, 0.5 * (lo + hi), np.eye(3), 0.5 * (hi - lo))


# ------------------------------------------------------------------- hand-built poses
def test_a_leg_bar_at_the_isotropic_point_clears_a_box_by_what_the_geometry_says():
    """At P = 0 (gauge line there) the platform centre is 120 mm above, leg y's lower bar runs along
    +y from (0, 40, 90): its underside is at z = 82. A box under it whose top is at 81.5 clears it
    by 0.5 mm; raised 1 mm it overlaps by 0.5 mm."""
    P = np.zeros((1, 3))
    pose = PROTO.kinematics.body_pose(P, P)
    a, b = _bar(pose, "leg y bar 1")
    assert np.allclose(a, [[0, 40, 90]]) and np.allclose(b, [[0, 40 + L, 90]])
    box = _box([-10, 100, 60], [10, 120, 81.5])
    assert _distance(pose, "leg y bar 1", box)[0] == pytest.approx(0.5, abs=0.01)
    box = _box([-10, 100, 60], [10, 120, 82.5])
    assert _distance(pose, "leg y bar 1", box)[0] == pytest.approx(-0.5, abs=0.01)
    # the whole body's clearance is the bar's (nothing else comes closer)
    assert body.clearance(PROTO.kinematics, P, [_box([-10, 100, 60], [10, 120, 81.5])])[0] == \
        pytest.approx(0.5, abs=0.01)


def test_an_inclined_leg_bar_clears_a_box_corner_by_its_perpendicular_distance():
    """P = (50, -30, 20): leg y runs from a = (50, 10, 110) along (-p_x, r_y, -p_z). A box whose
    nearest point is a corner q = m + 20 n (m the bar's midpoint, n a unit normal to the bar, the
    box extending away from it) clears the bar's axis by 20 mm: the bar by 12."""
    P = np.array([[50.0, -30.0, 20.0]])
    pose = PROTO.kinematics.body_pose(P, P)
    a, b = _bar(pose, "leg y bar 1")
    r_y = math.sqrt(L ** 2 - 50 ** 2 - 20 ** 2)
    assert np.allclose(a, [[50, 10, 110]]) and np.allclose(b - a, [[-50, r_y, -20]])
    d = (b - a)[0] / np.linalg.norm(b - a)
    n = np.cross(d, [1.0, 0.0, 0.0])
    n /= np.linalg.norm(n)
    if n[2] > 0:
        n = -n                               # below the bar: away from the rest of the body
    q = 0.5 * (a[0] + b[0]) + 20.0 * n
    s = np.sign(n)
    far = q + 50.0 * s                       # the box spans from the corner q away from the bar
    box = _box(np.minimum(q, far), np.maximum(q, far))
    assert _distance(pose, "leg y bar 1", box)[0] == pytest.approx(20.0 - BAR_R, abs=0.01)


def test_a_carriage_clears_a_box_beyond_its_face():
    """Carriage x at P = 0: centred on (40 + L, 0, 120), 120 long on its rail, 100 along its bars'
    spacing (y), 50 across (z). A box starting 3 mm beyond its +x face clears it by 3; one
    beside its +y face and 2 mm off by 2 (both along the machine's axes, and turned by 0.01 deg:
    the edge method gives the same)."""
    P = np.zeros((1, 3))
    pose = PROTO.kinematics.body_pose(P, P)
    x_face = 40 + L + 60
    assert _distance(pose, "carriage x", _box([x_face + 3, -10, 100], [x_face + 20, 10, 140]))[0] == \
        pytest.approx(3.0, abs=0.01)
    assert _distance(pose, "carriage x", _box([x_face - 30, 52, 100], [x_face, 80, 140]))[0] == \
        pytest.approx(2.0, abs=0.01)
    from scipy.spatial.transform import Rotation
    R = Rotation.from_euler("z", 0.01, degrees=True).as_matrix()
    turned = body.Obstacle("fixture", np.array([x_face + 3 + 8.5, 0, 120]), R.T, np.array([8.5, 10, 20]))
    assert _distance(pose, "carriage x", turned)[0] == pytest.approx(3.0, abs=0.01)


def test_two_legs_bars_are_as_far_apart_as_the_geometry_says():
    """At P = 0, leg x's bar 2 starts at (40, 30, 120) along +x and leg y's bar 1 at (0, 40, 90)
    along +y: their nearest points are the two starts, sqrt(40^2 + 10^2 + 30^2) apart."""
    P = np.zeros((1, 3))
    pose = PROTO.kinematics.body_pose(P, P)
    d = body.segment_segment_distance(*_bar(pose, "leg x bar 2"), *_bar(pose, "leg y bar 1"))
    assert d[0] == pytest.approx(math.sqrt(40 ** 2 + 10 ** 2 + 30 ** 2), abs=1e-9)


def test_the_distance_primitives_against_dense_sampling():
    """Segment to box (turned) and segment to segment, on random cases, never above a dense
    sampling's least distance and within its step of it."""
    rng = np.random.default_rng(4)
    from scipy.spatial.transform import Rotation
    R = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    centre, half = np.array([1.0, 2.0, 3.0]), np.array([10.0, 4.0, 6.0])
    a, b = rng.uniform(-40, 40, (200, 3)), rng.uniform(-40, 40, (200, 3))
    got = body.segment_box_distance(a, b, centre, R.T, half)
    t = np.linspace(0, 1, 4001)
    for i in range(60):
        pts = a[i] + t[:, None] * (b[i] - a[i])
        ref = body.box_sdf((pts - centre) @ R, half).min()
        assert got[i] <= ref + 1e-9 and got[i] >= ref - 0.05
    p2, q2 = rng.uniform(-40, 40, (200, 3)), rng.uniform(-40, 40, (200, 3))
    got = body.segment_segment_distance(a, b, p2, q2)
    s = np.linspace(0, 1, 401)
    for i in range(40):
        A = a[i] + s[:, None] * (b[i] - a[i])
        B = p2[i] + s[:, None] * (q2[i] - p2[i])
        ref = np.linalg.norm(A[:, None] - B[None], axis=2).min()
        assert got[i] <= ref + 1e-9 and got[i] >= ref - 0.5


# ------------------------------------------------------------------- programs
def _program(folder: Path, z: float, name: str) -> Path:
    p = folder / name
    p.write_text(f"G21 G90 G17\nT1 M6\nG0 Z30\nG0 X0 Y-93\nG0 Z{z}\nG0 Z30\nM2\n")
    return p


def _run(folder, program, machine_text):
    mf = folder / "m.toml"
    mf.write_text(machine_text)
    return run_job(program, JobOptions(machine=Machine.from_toml(mf), write_setpoints=False))


def test_a_leg_driven_into_a_tall_fixture_is_flagged_at_its_line(tmp_path):
    """The gauge line 70 mm below machine zero at y = -120: leg y's lower bar rises over the tall
    fixture near the +y face and passes through it. With the body, the fixture, the table,
    program zero and the tool length all stated, an error at the plunge (line 5); the summary and
    the JSON say the leg's clearance is negative; no setpoints would be written."""
    res = _run(tmp_path, _program(tmp_path, -83.2, "into.nc"), MACHINE + STATED_BODY)
    hits = [f for f in res.findings if f.code == "BODY_COLLISION"]
    assert len(hits) == 1 and hits[0].severity == "error" and hits[0].line == 5
    assert "leg y bar 1 meets the fixture" in hits[0].message and "rests on" not in hits[0].message
    closest = {p["part"]: p for p in res.report["body"]["closest"]}
    assert closest["leg y"]["clearance_mm"] < -10 and closest["leg y"]["against"] == "fixture"
    assert res.report["body"]["collisions"] == 1 and not res.ok
    assert "leg y -12.5 (fixture)" in res.summary
    # the HTML report's summary reads the same figures
    from orthoglide_cam.report.job_report import render_html
    page = render_html(res, res.report)
    assert closest["leg y"]["line"] in (5, 6)        # the plunge's bottom: the end of 5, the start of 6
    assert (f"clearance: leg y</td><td>{closest['leg y']['clearance_mm']:.2f} mm to the fixture "
            f"(line {closest['leg y']['line']})") in page


def test_the_same_move_staying_clear_is_not_flagged(tmp_path):
    """30 mm higher the bar passes 4.2 mm over the fixture: no finding; the clearance reported."""
    res = _run(tmp_path, _program(tmp_path, -53.2, "clear.nc"), MACHINE + STATED_BODY)
    assert not [f for f in res.findings if f.code == "BODY_COLLISION"] and res.ok
    closest = {p["part"]: p for p in res.report["body"]["closest"]}
    assert 3.5 < closest["leg y"]["clearance_mm"] < 5.0 and closest["leg y"]["against"] == "fixture"
    assert res.report["body"]["max_step_mm"] <= body.MAX_STEP_MM
    assert res.report["body"]["geometry_assumed"] == []


def test_assumed_geometry_gives_warnings_only(tmp_path):
    """The same collision with the body's geometry not in the machine file (the ASSUMED defaults,
    the same numbers): a warning naming the assumption, and the verdict stays OK."""
    res = _run(tmp_path, _program(tmp_path, -83.2, "into.nc"), MACHINE + "[body]\ntable_z_mm = -126.795\n")
    hits = [f for f in res.findings if f.code == "BODY_COLLISION"]
    assert len(hits) == 1 and hits[0].severity == "warning" and hits[0].line == 5
    assert "ASSUMED" in hits[0].message and res.ok
    assert "geometry ASSUMED" in res.summary


def test_material_inside_the_spindle_housing_is_an_error_material_cut_away_before_is_not(tmp_path):
    """A short tool (10 mm from tip to gauge line) plunged 15 mm: the housing's bottom sits 5 mm
    into material still there (an error, beside the tool's own crash). After the top 10 mm has
    been faced away, the same housing depth is only inside the stock's starting box: the material
    is gone by then, so no finding; the JSON still shows the housing inside the box."""
    no_fixture = "fixture_box_mm = [-30, 66, -99, 30, 96, 80]\n"
    machine = (MACHINE.replace("gauge_length_mm = 40", "gauge_length_mm = 10\nflute_length_mm = 20\n"
                               "stick_out_mm = 10") + STATED_BODY).replace(no_fixture, "")
    p = tmp_path / "deep.nc"
    p.write_text("G21 G90 G17\nT1 M6 S10000 M3\nG0 X0 Y0 Z5\nG1 Z-15 F100\nG0 Z30\nM2\n")
    res = _run(tmp_path, p, machine)
    hits = [f for f in res.findings if f.code == "BODY_COLLISION"]
    assert len(hits) == 1 and hits[0].severity == "error" and hits[0].line == 4
    assert "spindle housing meets the stock" in hits[0].message and "of material still there" in hits[0].message

    machine = (MACHINE.replace('number = 1\nshape = "flat"\ndiameter_mm = 6\ngauge_length_mm = 40',
                               'number = 1\nshape = "flat"\ndiameter_mm = 20\ngauge_length_mm = 60\n'
                               'flute_length_mm = 15\n[[tools]]\nnumber = 2\nshape = "flat"\ndiameter_mm = 6\n'
                               'gauge_length_mm = 5\nflute_length_mm = 4\nstick_out_mm = 5')
               + STATED_BODY).replace(no_fixture, "")
    rows = [f"G1 X{x} Y{y}" for i, y in enumerate(range(-45, 50, 10)) for x in ((-55, 55) if i % 2 == 0 else (55, -55))]
    p = tmp_path / "faced.nc"
    p.write_text("G21 G90 G17\nT1 M6 S10000 M3\nG0 X-55 Y-45 Z5\nG1 Z-10 F600\n" + "\n".join(rows)
                 + "\nG0 Z30\nT2 M6 S10000 M3\nG0 X0 Y0 Z5\nG1 Z-13 F100\nG0 Z30\nM2\n")
    res = _run(tmp_path, p, machine)
    assert not [f for f in res.findings if f.code == "BODY_COLLISION"]
    closest = {c["part"]: c for c in res.report["body"]["closest"]}
    assert closest["spindle housing"]["against"] == "stock" and closest["spindle housing"]["clearance_mm"] < -5
    # without the simulation the stock is not judged at all
    res = run_job(p, JobOptions(machine=Machine.from_toml(tmp_path / "m.toml"), write_setpoints=False, simulate=False))
    assert not [f for f in res.findings if f.code == "BODY_COLLISION"]
    assert "the machine's body against it" in next(f.message for f in res.findings if f.code == "NOT_SIMULATED")


def test_the_body_is_not_modelled_on_the_cartesian_machine():
    res = run_job(ROOT / "samples" / "engrave.nc", JobOptions(machine=Machine.preset("cartesian"),
                                                              write_setpoints=False, simulate=False))
    assert res.report["body"] == {"modelled": False, "note": "the cartesian kinematics has no model of its body"}
    assert not [f for f in res.findings if f.code == "BODY_COLLISION"]


@pytest.mark.parametrize("name", ["pocket-helical.nc", "engrave.nc", "drill-canned.nc"])
def test_ordinary_samples_keep_the_body_clear(name):
    """The samples' ordinary work: no body finding, every part's clearance positive (the golden
    outputs hold every sample's and corpus program's figures too)."""
    res = run_job(ROOT / "samples" / name, JobOptions(write_setpoints=False))
    assert not [f for f in res.findings if f.code == "BODY_COLLISION"]
    assert all(p["clearance_mm"] > 0 for p in res.report["body"]["closest"])


# ------------------------------------------------------------------- the obstacle workspace
def test_the_obstacle_workspace_volume_agrees_with_monte_carlo():
    """A box obstacle (the tall fixture) and the table: the octree's volume bracket holds the
    Monte Carlo estimate of the same region (within 4 standard errors), and the region is smaller
    than the free workspace by more than both errors."""
    m = PROTO
    obstacles = [body.program_box(m, [-30, 66, -99, 30, 96, 80], "fixture"), body.table(-126.795)]
    ow = body.obstacle_workspace(m, obstacles, resolution_mm=8.0, monte_carlo_points=200_000)
    v, s = ow.monte_carlo_mm3
    w = ow.workspace
    assert s < 0.01 * v
    assert abs(v - w.volume_mm3) <= w.volume_error_mm3 + 4 * s and ow.agrees
    assert w.volume_mm3 + w.volume_error_mm3 < ow.free.volume_mm3 - ow.free.volume_error_mm3
    # the octree's cells are sound: points of cells it calls clear are clear, of blocked ones not
    cells = body.obstacle_cells(m, obstacles)
    rng = np.random.default_rng(1)
    corners, depth = w.inside_corner_mm, w.inside_depth
    pick = rng.choice(len(corners), 300, replace=False)
    size = w.root_side_mm / 2.0 ** depth[pick]
    pts = corners[pick] + rng.random((300, 3)) * size[:, None]
    assert cells.reachable(pts).all()


def test_machine_command_with_a_fixture(tmp_path):
    r = invoke_in(tmp_path, "machine", "--fixture=-30,66,-99,30,96,80", "--resolution", "8", "--json")
    assert r.exit_code == 0, r.output
    ow = json.loads(r.output)["obstacle_workspace"]
    assert ow["agrees"] and ow["volume_mm3"] < ow["free_volume_mm3"]
    assert [o["name"] for o in ow["obstacles"]] == ["fixture", "table"] and ow["obstacles"][1]["assumed"]
    r = invoke_in(tmp_path, "machine", "--fixture=1,2,3", "--json")
    assert r.exit_code != 0 and "--fixture must be X0,Y0,Z0,X1,Y1,Z1" in r.output
    r = invoke_in(tmp_path, "machine", "--machine", "cartesian", "--fixture=-30,66,-99,30,96,80")
    assert r.exit_code != 0 and "no model of its body" in r.output
    r = invoke_in(tmp_path, "machine", "--machine", ROOT / "samples" / "machine-5axis.toml", "--fixture=0,0,0,1,1,1")
    assert r.exit_code != 0 and "turn with the table" in r.output


def test_origin_best_keeps_the_body_clear(tmp_path):
    """--origin best with a tall fixture near the +y face: the origin the conditioning alone
    would choose drives leg y into the fixture; the placement chosen is the best conditioned one
    where the body stays clear, better than the centre's, and the job finds no body collision."""
    from orthoglide_cam.checks import placement, reach
    from orthoglide_cam.path import toolpath as tpmod
    machine_text = MACHINE.replace("[-30, 66, -99, 30, 96, 80]", "[-30, 66, -40, 30, 96, 70]") + STATED_BODY
    mf = tmp_path / "m.toml"
    mf.write_text(machine_text)
    m = Machine.from_toml(mf)
    p = _program(tmp_path, -68.2, "into.nc")
    res = run_job(p, JobOptions(machine=m, write_setpoints=False, origin="best"))
    pl = res.placement
    assert pl["best"]["fits"] and pl["best"]["body_clearance_mm"] > 0
    assert pl["best"]["kappa_max"] < pl["centre"]["kappa_max"]
    assert not [f for f in res.findings if f.code in ("BODY_COLLISION", "PLACEMENT_ADVICE")]
    assert "body" in res.report["origin_note"]
    # the conditioning's own choice: the body meets the fixture there
    centre = res.machine.with_origin(np.asarray(pl["centre"]["origin_mm"]))
    r0 = reach.check(res.program.motions, centre)
    o = placement.search(centre, placement.path_points(r0, centre), placement.origin_box(r0, centre, res.stock))[0]
    there = centre.with_origin(o)
    assert placement.kappa_max(there, placement.path_points(r0, centre), o)[0] < pl["best"]["kappa_max"]
    b = body.check_path(tpmod.build(res.program.motions, there, program=res.program), 0.0, there, res.stock, res.tools)
    assert any(f.code == "BODY_COLLISION" and "fixture" in f.message for f in b.findings)


def test_the_shipped_sample_drives_a_leg_into_its_clamp():
    """samples/body/leg-into-fixture.nc on samples/machine-fixture.toml, as samples/README.md says."""
    res = run_job(ROOT / "samples" / "body" / "leg-into-fixture.nc",
                  JobOptions(machine=Machine.from_toml(ROOT / "samples" / "machine-fixture.toml"), write_setpoints=False))
    hits = [f for f in res.findings if f.code == "BODY_COLLISION"]
    assert [(f.severity, f.line) for f in hits] == [("error", 9)] and "12.52 mm deep" in hits[0].message
    assert "leg y -12.5 (fixture)" in res.summary and not res.ok
    assert "leg-into-fixture.nc" in (ROOT / "samples" / "README.md").read_text()


def test_on_the_table_machine_the_part_frame_distances_are_the_turned_obstacle_s():
    """On a rotary-table machine the obstacles stay in the part frame the table turns: at table
    angles A the part-frame distances (body carried into the part frame per sample) equal the
    machine-frame ones against the obstacle turned by A (an oriented box), for the bars and the
    boxes alike; and the shipped 5-axis sample keeps the body clear."""
    tm = Machine.from_toml(ROOT / "samples" / "machine-5axis.toml")
    kin = tm.kinematics
    rng = np.random.default_rng(3)
    P = rng.uniform(-90, 50, (40, 3))
    pose = kin.body_pose(P, P)
    box = body.Obstacle("fixture", np.array([10.0, -20.0, 40.0]), np.eye(3), np.array([30.0, 15.0, 60.0]))
    for A in ([0.0, 0.0], [35.0, 20.0], [90.0, -120.0]):
        angles = np.tile(A, (len(P), 1))
        got = {p: d for p, _, d in body.part_frame_distances(pose, kin, angles, [box], prune=False)}
        c = kin.machine_point(box.centre[None], np.array([A]))[0]
        axes = np.array([kin.machine_point((box.centre + e)[None], np.array([A]))[0] - c for e in np.eye(3)])
        turned = body.Obstacle("fixture", c, axes, box.half)
        want = {p: d for p, _, d in body.part_distances(pose, [turned], prune=False)}
        for part in pose.parts:
            apart = want[part] > 0      # overlaps: both negative (the boxes' depth measures differ)
            assert np.allclose(got[part][apart], want[part][apart], atol=0.01), (A, part)
            assert np.all((got[part] <= 0) == (want[part] <= 0)), (A, part)
    res = run_job(ROOT / "samples" / "5axis" / "indexed-ac.nc", JobOptions(machine=tm, write_setpoints=False))
    assert res.report["body"]["modelled"] and not [f for f in res.findings if f.code == "BODY_COLLISION"]
    assert all(p["clearance_mm"] > 0 for p in res.report["body"]["closest"])
